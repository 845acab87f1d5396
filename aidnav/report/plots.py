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

from aidnav import frames, units
from aidnav.analysis.consistency import chi2_band
from aidnav.errors import DataError
from aidnav.estimation.aids import AID_CODES

__all__ = [
    "Series",
    "NED_LABELS",
    "aid_name",
    "figure_png",
    "QUANTITIES",
    "attitude_errors",
    "errors_figure",
    "position_errors_figure",
    "overlay_figure",
    "states_figure",
    "gravity_figure",
    "track_figure",
    "innovations_figure",
    "vertical_figure",
]

NED_LABELS = ("north", "east", "down")
ATTITUDE_LABELS = ("roll", "pitch", "heading")
KIND_WORDS = {"ins": "free inertial navigation", "ekf": "filter", "rts": "RTS smoother", "smoother": "factor-graph smoother"}
"""What each estimator kind is called in titles: whose σ an envelope is."""
NIS_WINDOW = 20
"""Measurements per running mean of the NIS."""
SIGMA_SCALE = 3.0
"""Half-width of the envelopes, in standard deviations."""
NIS_PROBABILITY = 0.95
"""Probability of the band drawn around the running mean of the NIS."""
COMPONENT_LABELS = {"fixes": ("x_e", "y_e", "z_e"), "baro": ("h",)}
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
    kind : str
        The estimator's ``kind`` (``ins``, ``ekf``, ``rts``, ``smoother``); ``""`` for the truth.
    states : tuple of str
        Labels of the columns of ``x_hat`` and ``sigma_x`` (``block.component``), if it has them.
    """

    name: str
    arrays: Mapping[str, np.ndarray]
    kind: str = ""
    states: tuple[str, ...] = ()

    @property
    def source(self) -> str:
        """What produced the curves and their σ: ``filter``, ``RTS smoother``, ... (titles and captions)."""
        return KIND_WORDS.get(self.kind, "estimator")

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
    """Name of measurement code ``code`` (:data:`aidnav.estimation.aids.AID_CODES`)."""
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


def _envelope(ax, t, sigma: np.ndarray | None, color: str = "tab:gray", label: str = "±3σ") -> None:
    if sigma is not None:
        ax.fill_between(t, -SIGMA_SCALE * sigma, SIGMA_SCALE * sigma, color=color, alpha=0.25, lw=0, label=label)


@dataclass(frozen=True)
class Quantity:
    """One error quantity of the report: its arrays, components and display unit."""

    title: str
    error: str
    sigma: str
    labels: tuple[str, str, str]
    unit: str
    factor: float
    """SI value of one display unit."""


QUANTITIES = {
    "position": Quantity("position", "dr_n_m", "sigma_r_n_m", NED_LABELS, "m", 1.0),
    "velocity": Quantity("velocity", "dv_n_mps", "sigma_v_n_mps", NED_LABELS, "m/s", 1.0),
    "attitude": Quantity("attitude", "psi_n_rad", "sigma_psi_n_rad", ATTITUDE_LABELS, "arcmin", np.radians(1.0 / 60.0)),
}
"""The error quantities drawn per estimator and overlaid across estimators."""


def attitude_errors(series: Series) -> tuple[np.ndarray, np.ndarray | None] | None:
    """Roll, pitch and heading errors, estimate − truth [rad], and their σ [rad].

    From the estimated attitude ``C_eb`` and the misorientation ``psi_n_rad`` (the estimate is
    the truth rotated by ``psi`` in NED): the Euler angles of both, differenced, heading wrapped
    to ±π. The σ rotates the NED tilt σ into the roll and pitch axes by the heading (their
    correlation is not in the bundle and is neglected); the heading σ is the down one.
    ``None`` without ``psi_n_rad``.
    """
    psi_n = series.get("psi_n_rad", (3,))
    if psi_n is None:
        return None
    C_eb = series.need("C_eb", (3, 3))
    C_nb_hat = np.swapaxes(frames.C_en_at(series.need("r_e", (3,))), 1, 2) @ C_eb
    C_nb = frames.rotvec_to_dcm(-psi_n) @ C_nb_hat
    est, true = np.column_stack(frames.euler_from_C_nb(C_nb_hat)), np.column_stack(frames.euler_from_C_nb(C_nb))
    err = est - true
    err[:, 2] = np.angle(np.exp(1j * err[:, 2]))
    sig_n = series.get("sigma_psi_n_rad", (3,))
    if sig_n is None:
        return err, None
    c, s = np.cos(est[:, 2]), np.sin(est[:, 2])
    sigma = np.column_stack([np.hypot(c * sig_n[:, 0], s * sig_n[:, 1]), np.hypot(s * sig_n[:, 0], c * sig_n[:, 1]), sig_n[:, 2]])
    return err, sigma


def _errors(series: Series, q: Quantity) -> tuple[np.ndarray, np.ndarray | None] | None:
    """Errors and σ of quantity ``q`` in display units, ``None`` where the bundle lacks them."""
    if q.error == "psi_n_rad":
        pair = attitude_errors(series)
    else:
        err = series.get(q.error, (3,))
        pair = None if err is None else (err, series.get(q.sigma, (3,)))
    if pair is None:
        return None
    err, sigma = pair
    return err / q.factor, None if sigma is None else sigma / q.factor


def errors_figure(series: Series, quantity: str) -> Figure | None:
    """Errors of one quantity of one estimator (``position``, ``velocity``, ``attitude``),
    with ±3σ of the estimator that produced them where it has σ; ``None`` without the errors."""
    q = QUANTITIES[quantity]
    pair = _errors(series, q)
    if pair is None:
        return None
    err, sigma = pair
    t_s = series.need("t_s")
    div, xlabel = _time_axis(t_s)
    fig, axes = _new_figure(3)
    for i, ax in enumerate(axes):
        _envelope(ax, t_s / div, None if sigma is None else sigma[:, i], label=f"±3σ of the {series.source}")
        ax.plot(t_s / div, err[:, i], color="tab:blue", lw=1.0, label="error")
        ax.set_ylabel(f"{q.labels[i]} [{q.unit}]")
        ax.grid(True, alpha=0.3)
        ax.legend(**_LEGEND)
    axes[-1].set_xlabel(xlabel)
    frame = ", local NED" if q.labels == NED_LABELS else ""
    what = f"with ±3σ of the {series.source}" if sigma is not None else f"({series.source}: no covariance)"
    fig.suptitle(f"{series.name}: {q.title} error, estimate − truth{frame}, {what}")
    return fig


def position_errors_figure(series: Series) -> Figure:
    """North, east and down position errors of one estimator [m], with ±3σ where σ exists."""
    series.need("dr_n_m", (3,))
    return errors_figure(series, "position")


def overlay_figure(estimates: list[Series], quantity: str) -> Figure | None:
    """Errors of one quantity of every estimator on the same axes, each with its ±3σ dashed;
    ``None`` unless at least two estimators have the errors."""
    q = QUANTITIES[quantity]
    drawn = [(s, pair) for s in estimates if (pair := _errors(s, q)) is not None]
    if len(drawn) < 2:
        return None
    div, xlabel = _time_axis(drawn[0][0].need("t_s"))
    fig, axes = _new_figure(3)
    for j, (s, (err, sigma)) in enumerate(drawn):
        t, color = s.need("t_s") / div, f"C{j % 10}"
        for i, ax in enumerate(axes):
            ax.plot(t, err[:, i], color=color, lw=1.0, label=f"{s.name} ({s.source})")
            if sigma is not None:
                ax.plot(t, SIGMA_SCALE * sigma[:, i], color=color, lw=0.7, ls="--", label=f"{s.name} ±3σ")
                ax.plot(t, -SIGMA_SCALE * sigma[:, i], color=color, lw=0.7, ls="--")
    for i, ax in enumerate(axes):
        ax.set_ylabel(f"{q.labels[i]} [{q.unit}]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(**_LEGEND)
    axes[-1].set_xlabel(xlabel)
    fig.suptitle(f"{q.title.capitalize()} error of every estimator, estimate − truth (dashed: each one's ±3σ)")
    return fig


STATE_UNITS = {
    # block: (display unit, SI value of one display unit)
    "accel_bias": ("µg", units.MICRO_G),
    "accel_bias_instability": ("µg", units.MICRO_G),
    "gyro_bias": ("°/h", units.DEG_PER_H),
    "gyro_bias_instability": ("°/h", units.DEG_PER_H),
    "accel_scale": ("ppm", 1e-6),
    "gyro_scale": ("ppm", 1e-6),
    "accel_misalignment": ("µrad", 1e-6),
    "gyro_misalignment": ("µrad", 1e-6),
    "gravity": ("mGal", units.MGAL),
    "gradiometer_bias": ("E", units.EOTVOS),
    "gradiometer_bias_instability": ("E", units.EOTVOS),
    "baro_bias": ("m", 1.0),
    "baro_bias_instability": ("m", 1.0),
}
"""Display units of the sensor-error and gravity blocks of the EKF state."""


def _state_panels(series: Series) -> list[tuple[str, str, list[str], np.ndarray, np.ndarray | None]]:
    """(block, unit, component names, estimate, σ) of every non-navigation block, in display units."""
    panels = []
    x, sx = series.get("x_hat", (None,)), series.get("sigma_x", (None,))
    if x is not None and len(series.states) == x.shape[1]:
        blocks = list(dict.fromkeys(label.split(".")[0] for label in series.states))
        for block in blocks:
            if block not in STATE_UNITS:
                continue
            cols = [i for i, label in enumerate(series.states) if label.split(".")[0] == block]
            unit, factor = STATE_UNITS[block]
            comps = [series.states[i].split(".", 1)[1] for i in cols]
            panels.append((block, unit, comps, x[:, cols] / factor, None if sx is None else sx[:, cols] / factor))
    for key, block in (("accel_bias_b_mps2", "accel_bias"), ("gyro_bias_b_radps", "gyro_bias")):  # the smoother's
        b = series.get(key, (3,))
        if b is not None:
            unit, factor = STATE_UNITS[block]
            panels.append((block, unit, list("xyz"), b / factor, None))
    g = series.get("gradiometer_bias_m_E", (None,))
    if g is not None:
        sg = series.get("sigma_gradiometer_bias_m_E", (g.shape[1],))
        panels.append(("gradiometer_bias", "E", [f"{k}" for k in range(g.shape[1])], g, sg))
    return panels


def states_figure(series: Series) -> Figure | None:
    """The sensor-error and gravity states of one estimator (biases, scale factors, ...): each
    component's estimate with its ±3σ band where σ exists; ``None`` if it estimates none."""
    panels = _state_panels(series)
    if not panels:
        return None
    t_s = series.need("t_s")
    div, xlabel = _time_axis(t_s)
    fig, axes = _new_figure(len(panels), height_per_row=1.9)
    for ax, (block, unit, comps, x, sx) in zip(axes, panels):
        for c, name in enumerate(comps):
            color = f"C{c % 10}"
            ax.plot(t_s / div, x[:, c], color=color, lw=1.0, label=name)
            if sx is not None:
                for sign in (-1.0, 1.0):
                    ax.plot(t_s / div, x[:, c] + sign * SIGMA_SCALE * sx[:, c], color=color, lw=0.6, ls="--")
        ax.set_ylabel(f"{block} [{unit}]", fontsize="small")
        ax.grid(True, alpha=0.3)
        ax.legend(ncols=2 if len(comps) > 3 else 1, **_LEGEND)
    axes[-1].set_xlabel(xlabel)
    band = f"dashed: estimate ±3σ of the {series.source}" if any(p[4] is not None for p in panels) else f"{series.source}: no σ of these states"
    fig.suptitle(f"{series.name}: estimated sensor-error and gravity states ({band})")
    return fig


GRAVITY_PRODUCTS = (
    ("dg", "disturbance δg [mGal]"),
    ("xi", "deflection ξ, north-south [arcsec]"),
    ("eta", "deflection η, east-west [arcsec]"),
)
_GRAVITY_KEYS = {"dg": ("dg_est_mgal", "dg_true_mgal"), "xi": ("xi_est_arcsec", "xi_true_arcsec"), "eta": ("eta_est_arcsec", "eta_true_arcsec")}
_GRAVITY_SIGMA_KEYS = {"dg": "sigma_dg_mgal", "xi": "sigma_xi_arcsec", "eta": "sigma_eta_arcsec"}
"""Sigma of each product, where the estimator gives one (the gradiometer-mode smoother, an RTS pass with a ``gravity`` block)."""


def gravity_figure(estimates: list[Series]) -> Figure | None:
    """The gravity products along the track: disturbance and deflections of the vertical,
    every estimator's estimate (±σ where it has one) against the truth; ``None`` if no
    estimator recovers them."""
    drawn = [s for s in estimates if s.get("gravity_t_s", rows="gravity_t_s") is not None]
    if not drawn:
        return None
    t0 = drawn[0].need("gravity_t_s", rows="gravity_t_s")
    div, xlabel = _time_axis(t0)
    fig, axes = _new_figure(len(GRAVITY_PRODUCTS))
    for ax, (key, label) in zip(axes, GRAVITY_PRODUCTS):
        est_key, true_key = _GRAVITY_KEYS[key]
        truth_drawn = False
        for j, s in enumerate(drawn):
            t = s.need("gravity_t_s", rows="gravity_t_s") / div
            true = s.get(true_key, rows="gravity_t_s")  # None for recorded data
            if not truth_drawn and true is not None:
                ax.plot(t, true, color="black", lw=2.0, label="truth")
                truth_drawn = True
            est = s.need(est_key, rows="gravity_t_s")
            ax.plot(t, est, color=f"C{j % 10}", lw=1.0, label=f"{s.name} ({s.source})")
            sigma = s.get(_GRAVITY_SIGMA_KEYS[key], rows="gravity_t_s")
            if sigma is not None:
                ax.fill_between(t, est - sigma, est + sigma, color=f"C{j % 10}", alpha=0.2, lw=0, label=f"{s.name} ±σ")
        ax.set_ylabel(label, fontsize="small")
        ax.grid(True, alpha=0.3)
    axes[0].legend(**_LEGEND)
    axes[-1].set_xlabel(xlabel)
    fig.suptitle("Gravity products along the track: estimate against truth")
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


def running_mean(x: np.ndarray, window: int) -> np.ndarray:
    """Means of ``window`` consecutive values of ``x``, one per full window (``len(x) - window + 1``)."""
    c = np.concatenate([[0.0], np.cumsum(x, dtype=float)])
    return (c[window:] - c[:-window]) / window


def _nis_panel(ax, t, nis, dim, ok, threshold) -> None:
    """NIS points, their running mean over :data:`NIS_WINDOW` accepted measurements and the 95 %
    band of that mean for a consistent filter, ``χ²(w d) / w`` at the commonest dimension ``d``."""
    d = int(np.bincount(dim).argmax())
    ax.plot(t[ok], nis[ok], ".", color="tab:blue", ms=2.5, alpha=0.5, label="NIS, accepted")
    if (~ok).any():
        ax.plot(t[~ok], nis[~ok], "x", color="red", ms=7, mew=1.5, label=f"rejected ({int((~ok).sum())})")
    w = min(NIS_WINDOW, int(ok.sum()))
    if w >= 1:
        lo, hi = chi2_band(d, w, NIS_PROBABILITY)
        ax.axhspan(lo, hi, color="tab:green", alpha=0.2, lw=0, label=f"95 % band of a {w}-point mean (χ², {d} dof)")
        ax.axhline(d, color="tab:green", lw=0.8, ls=":")
        tt = t[ok]
        ax.plot(running_mean(tt, w), running_mean(nis[ok], w), color="black", lw=1.4, label=f"running mean of {w}")
    if threshold is not None:
        ax.plot(t, threshold, color="tab:orange", lw=0.9, ls="--", label="gate threshold")


def innovations_figure(series: Series) -> Figure | None:
    """Normalised innovations and NIS of one filter, one pair of panels per aid.

    Top of each pair: every innovation component divided by its σ (``sqrt`` of the diagonal of
    ``S``), with the ±3 lines. Bottom: the NIS of every measurement, its running mean and the one
    χ² 95 % band that mean stays in for a consistent filter, and the gate threshold. Rejected
    measurements are marked with red crosses in both. ``None`` when the arrays carry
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
        _nis_panel(ax_nis, ts, nis[sel], dim[sel], ok, None if thr is None else thr[sel])
        ax_nis.set_yscale("log")
        ax_nis.set_ylabel(f"{kind} NIS [-]")
        ax_nis.legend(**_LEGEND)
        for ax in (ax_nu, ax_nis):
            ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel(xlabel)
    fig.suptitle(f"{series.name}: innovations of the {series.source} normalised by σ, and NIS (red crosses: rejected)")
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
