"""Figures of the run report, drawn with matplotlib's object API on the Agg canvas.

Every function takes arrays read from a results bundle (:mod:`aidnav.io.results`) and returns
a :class:`matplotlib.figure.Figure`; nothing touches ``pyplot`` or a global backend, so the
functions are safe in worker processes and threads. Arrays are optional wherever the bundle
may lack them (free inertial runs have no covariance and no innovations): what is present is
drawn, an envelope without its sigma is left out.
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from scipy.stats import chi2

from aidnav import frames
from aidnav.errors import DataError
from aidnav.estimation.measurements import AID_CODES

__all__ = [
    "Series",
    "NED_LABELS",
    "aid_name",
    "chi2_band",
    "figure_png",
    "position_errors_figure",
    "track_figure",
    "innovations_figure",
    "vertical_figure",
]

NED_LABELS = ("north", "east", "down")
SIGMA_SCALE = 3.0
"""Half-width of the envelopes, in standard deviations."""
CHI2_BAND = (0.025, 0.975)
"""Two-sided 95 % probability band of the NIS of a consistent filter."""
COMPONENT_LABELS = {"fix": ("x_e", "y_e", "z_e"), "baro": ("h",)}
"""Innovation component names per aid: fixes in ECEF (:func:`~aidnav.estimation.measurements.position_fix`)."""
DPI = 110
_AID_NAMES = {code: kind for kind, code in AID_CODES.items()}
MIN_HEIGHT_PAD_M = 5.0
"""Smallest margin above and below the true height [m], so that level flight reads as level."""
_LEGEND = dict(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", borderaxespad=0.0)
"""Legends outside the axes, to the right: they never hide data."""


@dataclass(frozen=True, eq=False)
class Series:
    """The arrays of one estimator (or the truth) read from ``arrays/<name>.npz``.

    Attributes
    ----------
    name : str
        Estimator name (the file stem).
    arrays : Mapping[str, numpy.ndarray]
        Every array of the file, by key.
    """

    name: str
    arrays: Mapping[str, np.ndarray]

    def get(self, key: str, tail: tuple[int | None, ...] = (), rows: str = "t_s") -> np.ndarray | None:
        """Array ``key``, one row per element of the time array ``rows``, trailing shape ``tail``.

        ``None`` in ``tail`` accepts any size on that axis. A missing key gives ``None``.

        Raises
        ------
        DataError
            The array exists with another shape.
        """
        if key not in self.arrays:
            return None
        a = np.asarray(self.arrays[key])
        n = len(self.arrays[rows]) if rows in self.arrays and key != rows else None
        ok = a.ndim == 1 + len(tail) and (n is None or a.shape[0] == n)
        ok = ok and all(want is None or have == want for have, want in zip(a.shape[1:], tail))
        if not ok:
            want = ", ".join(["n" if n is None else str(n)] + ["*" if d is None else str(d) for d in tail])
            raise DataError(f"arrays/{self.name}.npz:{key}: expected shape ({want}), got {a.shape}")
        return a

    def need(self, key: str, tail: tuple[int | None, ...] = (), rows: str = "t_s") -> np.ndarray:
        """:meth:`get` for an array every bundle carries; a missing one raises :class:`DataError`."""
        a = self.get(key, tail, rows)
        if a is None:
            raise DataError(f"arrays/{self.name}.npz:{key}: expected an array (required key), got nothing")
        return a


def aid_name(code: int) -> str:
    """Name of measurement code ``code`` (:data:`aidnav.estimation.measurements.AID_CODES`)."""
    return _AID_NAMES.get(int(code), f"aid {int(code)}")


def figure_png(fig: Figure) -> bytes:
    """Render ``fig`` on an Agg canvas and return the PNG bytes."""
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


def _time_axis(t_s: np.ndarray) -> tuple[float, str]:
    """Divisor and label of the time axis: seconds up to 20 min, minutes beyond."""
    span = float(np.ptp(t_s)) if len(t_s) else 0.0
    return (60.0, "time [min]") if span > 1200.0 else (1.0, "time [s]")


def _new_figure(rows: int, height_per_row: float = 2.2) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=(10.5, 1.2 + height_per_row * rows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0])
    return fig, axes


def _envelope(ax, t, sigma: np.ndarray | None, color: str = "tab:gray") -> None:
    if sigma is not None:
        ax.fill_between(t, -SIGMA_SCALE * sigma, SIGMA_SCALE * sigma, color=color, alpha=0.25, lw=0, label="±3σ")


def position_errors_figure(series: Series) -> Figure:
    """North, east and down position errors of one estimator [m], with ±3σ where σ exists."""
    t_s = series.need("t_s")
    dr_n = series.need("dr_n_m", (3,))
    sigma_n = series.get("sigma_r_n_m", (3,))
    div, xlabel = _time_axis(t_s)
    fig, axes = _new_figure(3)
    for i, ax in enumerate(axes):
        _envelope(ax, t_s / div, None if sigma_n is None else sigma_n[:, i])
        ax.plot(t_s / div, dr_n[:, i], color="tab:blue", lw=1.0, label="error")
        ax.set_ylabel(f"{NED_LABELS[i]} error [m]")
        ax.grid(True, alpha=0.3)
        ax.legend(**_LEGEND)
    axes[-1].set_xlabel(xlabel)
    what = "with ±3σ of the filter" if sigma_n is not None else "(no covariance: free inertial)"
    fig.suptitle(f"{series.name}: position error, estimate − truth, local NED {what}")
    return fig


def _local_ne_km(r_e: np.ndarray, r0_e: np.ndarray, C_en0: np.ndarray) -> np.ndarray:
    """North and east of ``r_e`` in the tangent plane at ``r0_e`` [km]."""
    return ((r_e - r0_e) @ C_en0)[:, :2] / 1e3


def track_figure(truth: Series, estimates: list[Series]) -> Figure:
    """Map of the truth and the estimated tracks on the tangent plane at the start [km]."""
    r_t = truth.need("r_e", (3,))
    lat = truth.need("lat_rad")
    lon = truth.need("lon_rad")
    r0_e, C_en0 = r_t[0], frames.C_en(lat[0], lon[0])[0]
    fig = Figure(figsize=(8.0, 7.0), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    ne = _local_ne_km(r_t, r0_e, C_en0)
    ax.plot(ne[:, 1], ne[:, 0], color="black", lw=2.5, label="truth")
    ax.plot(ne[0, 1], ne[0, 0], "o", color="black", ms=7, label="start")
    ax.plot(ne[-1, 1], ne[-1, 0], "s", color="black", ms=7, label="end")
    for s in estimates:
        ne_s = _local_ne_km(s.need("r_e", (3,)), r0_e, C_en0)
        ax.plot(ne_s[:, 1], ne_s[:, 0], lw=1.0, ls="--", label=s.name)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east [km]")
    ax.set_ylabel("north [km]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    fig.suptitle(
        f"Track on the tangent plane at the start ({np.degrees(lat[0]):.4f}° N, {np.degrees(lon[0]):.4f}° E)"
    )
    return fig


def chi2_band(dim: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bound of the 95 % band of a χ² variable with ``dim`` degrees of freedom."""
    dim = np.asarray(dim)
    return chi2.ppf(CHI2_BAND[0], dim), chi2.ppf(CHI2_BAND[1], dim)


def innovations_figure(series: Series) -> Figure | None:
    """Normalised innovations and NIS of one filter, one pair of panels per aid.

    Top of each pair: every innovation component divided by its σ (``sqrt`` of the diagonal of
    ``S``), with the ±3 lines. Bottom: the NIS of every epoch against its gate threshold and the
    χ² 95 % band of its dimension (epoch by epoch, so mixed dimensions are drawn correctly).
    Rejected measurements are marked with red crosses in both. ``None`` when the arrays carry
    no innovations (a free inertial run) or none was processed.
    """
    t = series.get("innov_t_s", rows="innov_t_s")
    if t is None or len(t) == 0:
        return None
    rows = "innov_t_s"
    aid = series.need("innov_aid", rows=rows)
    dim = series.need("innov_dim", rows=rows).astype(int)
    nu = series.need("innovation", (None,), rows)
    sig = series.need("innov_sigma", (None,), rows)
    nis = series.need("nis", rows=rows)
    thr = series.get("nis_threshold", rows=rows)
    accepted = series.get("accepted", rows=rows)
    accepted = np.ones(len(t), bool) if accepted is None else accepted.astype(bool)
    if sig.shape != nu.shape:
        raise DataError(f"arrays/{series.name}.npz:innov_sigma: expected the shape of innovation {nu.shape}, got {sig.shape}")
    if (dim < 1).any() or (dim > nu.shape[1]).any():
        raise DataError(f"arrays/{series.name}.npz:innov_dim: expected 1..{nu.shape[1]}, got {dim.min()}..{dim.max()}")
    div, xlabel = _time_axis(t)
    codes = list(dict.fromkeys(int(c) for c in aid))
    fig, axes = _new_figure(2 * len(codes), height_per_row=2.0)
    for j, code in enumerate(codes):
        kind = aid_name(code)
        sel = aid == code
        ts, ok = t[sel] / div, accepted[sel]
        ax_nu, ax_nis = axes[2 * j], axes[2 * j + 1]
        labels = COMPONENT_LABELS.get(kind, ())
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(sig[sel] > 0, nu[sel] / sig[sel], np.nan)
        for c in range(int(dim[sel].max())):
            has = dim[sel] > c
            name = labels[c] if c < len(labels) else f"component {c}"
            ax_nu.plot(ts[has & ok], z[has & ok, c], ".", ms=3, label=name)
            ax_nu.plot(ts[has & ~ok], z[has & ~ok, c], "x", color="red", ms=7, mew=1.5)
        for level in (-SIGMA_SCALE, SIGMA_SCALE):
            ax_nu.axhline(level, color="tab:gray", ls="--", lw=1.0)
        ax_nu.set_ylabel(f"{kind} ν / σ [-]")
        ax_nu.legend(**_LEGEND)
        lo, hi = chi2_band(dim[sel])
        ax_nis.vlines(ts, lo, hi, color="tab:green", alpha=0.35, lw=2.0, label="χ² 95 % band")
        if thr is not None:
            ax_nis.plot(ts, thr[sel], "_", color="tab:orange", ms=6, label="gate threshold")
        ax_nis.plot(ts[ok], nis[sel][ok], ".", color="tab:blue", ms=3, label="NIS, accepted")
        if (~ok).any():
            ax_nis.plot(ts[~ok], nis[sel][~ok], "x", color="red", ms=7, mew=1.5, label=f"rejected ({int((~ok).sum())})")
        ax_nis.set_yscale("log")
        ax_nis.set_ylabel(f"{kind} NIS [-]")
        ax_nis.legend(**_LEGEND)
        for ax in (ax_nu, ax_nis):
            ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel(xlabel)
    fig.suptitle(f"{series.name}: innovations normalised by σ, and NIS (red crosses: rejected)")
    return fig


def vertical_figure(truth: Series, estimates: list[Series]) -> Figure:
    """The vertical channel: true height, then the height error of every estimator, ±3σ where σ exists."""
    t_s = truth.need("t_s")
    h_m = truth.need("h_m")
    div, xlabel = _time_axis(t_s)
    fig, axes = _new_figure(1 + len(estimates), height_per_row=1.9)
    axes[0].plot(t_s / div, h_m, color="black", lw=1.2, label="truth")
    pad = max(0.05 * float(np.ptp(h_m)), MIN_HEIGHT_PAD_M)
    axes[0].set_ylim(float(h_m.min()) - pad, float(h_m.max()) + pad)
    axes[0].ticklabel_format(axis="y", useOffset=False, style="plain")
    axes[0].set_ylabel("height [m]")
    axes[0].legend(**_LEGEND)
    for ax, s in zip(axes[1:], estimates):
        t_e = s.need("t_s") / div
        _envelope(ax, t_e, s.get("sigma_h_m"))
        ax.plot(t_e, s.need("dh_m"), color="tab:blue", lw=1.0, label=f"{s.name}")
        ax.set_ylabel("height error [m]")
        ax.legend(**_LEGEND)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel(xlabel)
    fig.suptitle("Vertical channel: ellipsoidal height and height error, estimate − truth")
    return fig
