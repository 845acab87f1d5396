"""The run report: figures and a self-contained HTML page written into a results bundle.

:func:`write_report` reads a finished bundle (``summary.json`` present; see
:mod:`aidnav.io.results`) and writes::

    <out_dir>/
        figures/errors-<estimator>.png        NED position errors, ±3σ where the run has σ
        figures/innovations-<estimator>.png   normalised innovations and NIS (filters only)
        figures/track.png                     truth and estimated tracks on a local metric grid
        figures/vertical.png                  height and height errors, ±3σ where σ exists
        report.html                           summary table and every figure, embedded

Every file is written atomically; PNGs left in ``figures/`` by an earlier run that the new
report does not draw are removed, so the folder always matches ``report.html``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from aidnav.errors import DataError
from aidnav.io.results import ResultsBundle, validate_summary, write_atomic, write_text_atomic
from aidnav.report.html import ReportFigure, render_html
from aidnav.report.plots import (
    Series,
    figure_png,
    innovations_figure,
    position_errors_figure,
    track_figure,
    vertical_figure,
)

__all__ = ["FIGURES", "REPORT", "write_report", "load_series"]

FIGURES = "figures"
REPORT = "report.html"
_FILE_STEM = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")
"""Estimator names that are safe file stems (the rule of :meth:`ResultsBundle.arrays_path`)."""


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DataError(f"{path}: expected a file of a finished results bundle, got nothing") from None
    except json.JSONDecodeError as exc:
        raise DataError(f"{path}: expected JSON, got a syntax error at line {exc.lineno} ({exc.msg})") from None


def load_series(out_dir: Path, name: str) -> Series:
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
            return Series(name, {k: z[k] for k in z.files})
    except FileNotFoundError:
        raise DataError(f"{path}: expected the arrays of estimator {name!r}, got nothing") from None
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: expected an .npz archive, got an unreadable file ({exc})") from None


def _shifted(series: Series, t0_s: float) -> Series:
    """``series`` with its time columns counted from ``t0_s``."""
    return Series(series.name, {k: (v - t0_s if k in ("t_s", "innov_t_s") else v) for k, v in series.arrays.items()})


def _figures(summary: dict, out_dir: Path) -> list[ReportFigure]:
    """Draw every figure of the bundle, in report order."""
    names = list(summary["runs"])
    truth = load_series(out_dir, "truth")
    runs = [load_series(out_dir, n) for n in names]
    # time from the start of the reference (recorded data carry GPST seconds since 1970)
    t0 = float(truth.arrays["t_s"][0]) if "t_s" in truth.arrays and len(truth.arrays["t_s"]) else 0.0
    truth, *runs = (_shifted(s, t0) for s in (truth, *runs))
    scored = [s for s in runs if "dr_n_m" in s.arrays]
    out = []

    def add(fig, file_name: str, caption: str) -> None:
        out.append(ReportFigure(file_name, figure_png(fig), caption))

    add(track_figure(truth, runs), "track.png",
        "Track map: the true trajectory and every estimate, north and east of the start on its tangent plane [km].")  # fmt: skip
    add(vertical_figure(truth, scored), "vertical.png",
        "Vertical channel: the true ellipsoidal height and each estimator's height error [m], ±3σ where the "
        "estimator carries a covariance.")  # fmt: skip
    for s in runs:
        has_sigma = "sigma_r_n_m" in s.arrays
        if "dr_n_m" in s.arrays:
            add(position_errors_figure(s), f"errors-{s.name}.png",
                f"{s.name}: north, east and down position errors [m]"
                + (" with the filter's ±3σ envelope." if has_sigma else " (no covariance: free inertial navigation)."))  # fmt: skip
        fig = innovations_figure(s)
        if fig is not None:
            add(fig, f"innovations-{s.name}.png",
                f"{s.name}: innovations divided by their σ (±3 dashed) and NIS per epoch against the gate threshold "
                "and the χ² 95 % band of the measurement's dimension; red crosses are rejected measurements.")  # fmt: skip
    return out


def write_report(out_dir: Path) -> Path:
    """Write the figures and ``report.html`` of the finished results bundle in ``out_dir``.

    Parameters
    ----------
    out_dir : Path
        A results folder with ``config.json``, ``summary.json`` and ``arrays/`` (truth and one
        file per run of the summary).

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
    summary = _read_json(out_dir / ResultsBundle.SUMMARY)
    validate_summary(summary)
    config = _read_json(out_dir / ResultsBundle.CONFIG)
    if not isinstance(config, dict):
        raise DataError(f"{out_dir / ResultsBundle.CONFIG}: expected a table, got {type(config).__name__}")
    figures = _figures(summary, out_dir)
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
