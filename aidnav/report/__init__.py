"""The run report: figures and a self-contained HTML page written into a results bundle.

:func:`write_report` reads a finished bundle (``summary.json`` present; see
:mod:`aidnav.io.results`) and writes::

    <out_dir>/
        figures/track.png                     truth and estimated tracks on a local metric grid
        figures/vertical.png                  height and height errors, ±3σ where σ exists
        figures/<quantity>-all.png            position, velocity, attitude errors of every estimator
        figures/gravity.png                   disturbance and deflections, estimates against truth
        figures/errors-<estimator>.png        NED position errors, ±3σ where the run has σ
        figures/velocity-<estimator>.png      NED velocity errors, ±3σ
        figures/attitude-<estimator>.png      roll, pitch and heading errors, ±3σ
        figures/states-<estimator>.png        bias, scale-factor and other sensor-error estimates, ±3σ
        figures/innovations-<estimator>.png   normalised innovations and NIS (filters only)
        report.html                           summary table and every figure, embedded

A Monte Carlo or study folder gets its own page (:mod:`aidnav.report.studies`).

Every file is written atomically; PNGs left in ``figures/`` by an earlier run that the new
report does not draw are removed, so the folder always matches ``report.html``.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from aidnav.errors import DataError
from aidnav.io.results import ResultsBundle, validate_summary, write_atomic, write_text_atomic
from aidnav.progress import progress
from aidnav.report.html import ReportFigure, render_html
from aidnav.report.plots import (
    NIS_WINDOW,
    QUANTITIES,
    Series,
    errors_figure,
    figure_png,
    gravity_figure,
    innovations_figure,
    overlay_figure,
    states_figure,
    track_figure,
    vertical_figure,
)
from aidnav.report.studies import bundle_kind, read_json, write_study_report

__all__ = ["FIGURES", "REPORT", "write_report", "read_arrays", "run_series"]

FIGURES = "figures"
REPORT = "report.html"
_FILE_STEM = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")
"""Estimator names that are safe file stems (the rule of :meth:`ResultsBundle.arrays_path`)."""


def read_arrays(out_dir: Path, name: str) -> dict[str, np.ndarray]:
    """Read ``arrays/<name>.npz`` of the bundle in ``out_dir``.

    Raises
    ------
    DataError
        The file is missing or not an ``.npz`` archive.
    """
    if not _FILE_STEM.fullmatch(name):
        raise DataError(f"summary.runs: expected estimator names of letters, digits, '-' and '_', got {name!r}")
    path = Path(out_dir) / ResultsBundle.ARRAYS / f"{name}.npz"
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise DataError(f"{path}: expected the arrays of estimator {name!r}, got nothing") from None
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: expected an .npz archive, got an unreadable file ({exc})") from None


def run_series(summary: Mapping, config: Mapping, arrays_of: Callable[[str], Mapping[str, np.ndarray]]) -> tuple[Series, list[Series]]:
    """The truth's and every run's :class:`Series`, in the order of ``summary["runs"]``, with
    their times counted from the start of the reference (recorded data carry GPST seconds
    since 1970).

    Parameters
    ----------
    summary, config : Mapping
        The run's ``summary.json`` and ``config.json`` contents.
    arrays_of : callable
        ``arrays_of(name)``: the arrays of ``"truth"`` or of an estimator (from a bundle,
        :func:`read_arrays`, or from memory).
    """
    names = list(summary["runs"])
    states = {n: summary["runs"][n].get("states", ()) if isinstance(summary["runs"][n], dict) else () for n in names}
    truth = Series("truth", arrays_of("truth"))
    runs = [Series(n, arrays_of(n), _kind(config, n), tuple(states[n])) for n in names]
    t0 = float(truth.arrays["t_s"][0]) if "t_s" in truth.arrays and len(truth.arrays["t_s"]) else 0.0
    truth, *runs = (_shifted(s, t0) for s in (truth, *runs))
    return truth, runs


def _shifted(series: Series, t0_s: float) -> Series:
    """``series`` with its time columns counted from ``t0_s``."""
    shift = ("t_s", "innov_t_s", "gravity_t_s")
    return dataclasses.replace(series, arrays={k: (v - t0_s if k in shift else v) for k, v in series.arrays.items()})


_CAPTIONS = {
    "position": "north, east and down position errors [m]",
    "velocity": "north, east and down velocity errors [m/s]",
    "attitude": "roll, pitch and heading errors [arcmin] (the ±3σ of roll and pitch rotates the NED tilt σ by the heading)",
}
_FILES = {"position": "errors", "velocity": "velocity", "attitude": "attitude"}


def _kind(config: dict, name: str) -> str:
    est = config.get("estimators", {}).get(name, {}) if isinstance(config.get("estimators"), dict) else {}
    return str(est.get("kind", "")) if isinstance(est, dict) else ""


def _figures(truth: Series, runs: list[Series]) -> list[ReportFigure]:
    """Draw every figure of a run (:func:`run_series`), in report order."""
    scored = [s for s in runs if "dr_n_m" in s.arrays]
    out = []

    def add(fig, file_name: str, caption: str) -> None:
        if fig is not None:
            out.append(ReportFigure(file_name, figure_png(fig), caption))

    add(track_figure(truth, runs), "track.png",
        "Track map: the true trajectory and every estimate, north and east of the start on its tangent plane [km].")  # fmt: skip
    add(vertical_figure(truth, scored), "vertical.png",
        "Vertical channel: the true ellipsoidal height and each estimator's height error [m], ±3σ where the "
        "estimator carries a covariance.")  # fmt: skip
    for quantity in QUANTITIES:
        add(overlay_figure(scored, quantity), f"{quantity}-all.png",
            f"Every estimator: {_CAPTIONS[quantity]}, each with its own ±3σ dashed.")  # fmt: skip
    add(gravity_figure(runs), "gravity.png",
        "Gravity products along the track: the gravity disturbance [mGal] and the deflections of the vertical "
        "[arcsec] each estimator recovers (±σ shaded where it gives σ), against the true field's.")  # fmt: skip
    for s in progress(runs, "report", unit="estimator"):
        for quantity in QUANTITIES:
            has_sigma = QUANTITIES[quantity].sigma in s.arrays
            add(errors_figure(s, quantity), f"{_FILES[quantity]}-{s.name}.png",
                f"{s.name} ({s.source}): {_CAPTIONS[quantity]}"
                + (f", with the ±3σ envelope of the {s.source}." if has_sigma else " (no covariance)."))  # fmt: skip
        add(states_figure(s), f"states-{s.name}.png",
            f"{s.name} ({s.source}): the estimated sensor errors (biases, scale factors, misalignments) and gravity "
            "states, each component with estimate ±3σ dashed where the estimator has σ. The true values are not in the bundle.")  # fmt: skip
        add(innovations_figure(s), f"innovations-{s.name}.png",
            f"{s.name} ({s.source}): innovations divided by their σ (±3 dashed); NIS of every measurement with its "
            f"running mean over {NIS_WINDOW} accepted measurements and the χ² 95 % band of that mean for a consistent "
            "filter, and the gate threshold; red crosses are rejected measurements.")  # fmt: skip
    return out


def write_report(out_dir: Path) -> Path:
    """Write the figures and ``report.html`` of the finished results bundle in ``out_dir``.

    Parameters
    ----------
    out_dir : Path
        A results folder with ``config.json``, ``summary.json`` and ``arrays/`` (truth and one
        file per run of the summary); or the folder of a Monte Carlo or a study, whose report
        :func:`aidnav.report.studies.write_study_report` writes.

    Returns
    -------
    Path
        ``out_dir / "report.html"``.

    Raises
    ------
    DataError
        A missing or malformed file of the bundle, naming it.
    """
    out_dir = Path(out_dir)
    kind = bundle_kind(out_dir) if not (out_dir / ResultsBundle.SUMMARY).exists() else "run"
    if kind != "run":
        return write_study_report(out_dir, kind)
    summary = read_json(out_dir / ResultsBundle.SUMMARY)
    validate_summary(summary)
    config = read_json(out_dir / ResultsBundle.CONFIG)
    if not isinstance(config, dict):
        raise DataError(f"{out_dir / ResultsBundle.CONFIG}: expected a table, got {type(config).__name__}")
    figures = _figures(*run_series(summary, config, lambda name: read_arrays(out_dir, name)))
    fig_dir = out_dir / FIGURES
    fig_dir.mkdir(exist_ok=True)
    for f in figures:
        write_atomic(fig_dir / f.file_name, lambda fh, png=f.png: fh.write(png))
    keep = {f.file_name for f in figures}
    for stale in fig_dir.glob("*.png"):
        if stale.name not in keep:
            stale.unlink()
    page = render_html(summary, config, figures)
    report = out_dir / REPORT
    write_text_atomic(report, lambda fh: fh.write(page))
    return report
