"""Reports of the bundles that are not a single run: Monte Carlo and the studies.

:func:`bundle_kind` tells a folder's kind from the file its command writes; :func:`write_study_report`
writes ``report.html`` for every kind but a run (that is :func:`aidnav.report.write_report`):

* Monte Carlo (``montecarlo.json``, ``runs/<k>/``): per estimator the ensemble RMS error of every
  epoch against the RMS of the filter σ, their ratio, the mean NEES of every epoch in the χ²
  band of the run average, the NIS per degree of freedom with its band, a table per run and the
  statistics of every figure;
* a study (``outages.json``, ``vertical.json``, ``budget.json``, ``gradiometer_class.json``,
  ``grafarend1979.json``): every number of its JSON in a table, its figures, and for the
  outages study a figure of the drift in the gaps, drawn here.

Figures are written into ``figures/`` (the study's own PNGs copied there) and embedded in
the page, which needs nothing else to be read.
"""

from __future__ import annotations

import html
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from aidnav.analysis.consistency import chi2_band
from aidnav.errors import DataError
from aidnav.io.results import write_atomic, write_text_atomic
from aidnav.progress import progress
from aidnav.report.html import ReportFigure, format_number, numeric_fields, render_document
from aidnav.report.plots import NED_LABELS, SIGMA_SCALE, figure_png

__all__ = ["BUNDLE_FILES", "bundle_kind", "read_json", "write_study_report"]

BUNDLE_FILES = {
    "run": "summary.json",
    "montecarlo": "montecarlo.json",
    "outages": "outages.json",
    "vertical": "vertical.json",
    "budget": "budget.json",
    "gradiometer-class": "gradiometer_class.json",
    "grafarend1979": "grafarend1979.json",
}
"""The file each command writes into its folder, by bundle kind."""
TITLES = {
    "montecarlo": "Monte Carlo",
    "outages": "fix outages",
    "vertical": "the vertical channel",
    "budget": "error budget",
    "gradiometer-class": "gradiometer class",
    "grafarend1979": "the 1979 report's studies",
}
MAX_TABLE_ROWS = 400
"""Numbers of a study's JSON shown in its table; the rest are in the file."""
_LEGEND = dict(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", borderaxespad=0.0)


def bundle_kind(out_dir: Path) -> str:
    """The kind of the bundle in ``out_dir`` (a key of :data:`BUNDLE_FILES`).

    Raises
    ------
    DataError
        The folder holds none of the files; the message lists them.
    """
    for kind, name in BUNDLE_FILES.items():
        if (Path(out_dir) / name).is_file():
            return kind
    raise DataError(f"{out_dir}: expected a results folder with one of {sorted(BUNDLE_FILES.values())}, got none")


def read_json(path: Path) -> Any:
    """The JSON file of a bundle.

    Raises
    ------
    DataError
        The file is missing or not JSON, naming it.
    """
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DataError(f"{path}: expected a file of a finished results bundle, got nothing") from None
    except json.JSONDecodeError as exc:
        raise DataError(f"{path}: expected JSON, got a syntax error at line {exc.lineno} ({exc.msg})") from None


# --------------------------------------------------------------------------- Monte Carlo


def _mc_arrays(doc: Mapping, out_dir: Path, name: str) -> dict[str, np.ndarray] | None:
    """Per-epoch arrays of estimator ``name`` stacked over the successful runs (runs x epochs x ...)."""
    stacks: dict[str, list] = {}
    for row in doc.get("table", []):
        if row.get("status") != "ok":
            continue
        path = Path(out_dir) / "runs" / f"{int(row['run']):04d}" / "arrays" / f"{name}.npz"
        if not path.is_file():
            continue
        with np.load(path, allow_pickle=False) as z:
            for key in ("t_s", "dr_n_m", "sigma_r_n_m", "nees"):
                if key in z.files:
                    stacks.setdefault(key, []).append(z[key])
    if "dr_n_m" not in stacks or len({len(t) for t in stacks["t_s"]}) != 1:
        return None
    return {k: np.stack(v) for k, v in stacks.items()}


def ensemble_figure(name: str, a: Mapping[str, np.ndarray]) -> Figure:
    """Ensemble RMS position error per epoch against the RMS of the filter σ, and their ratio."""
    t = a["t_s"][0] - a["t_s"][0][0]
    err_rms = np.sqrt(np.mean(a["dr_n_m"] ** 2, axis=0))
    sig = np.sqrt(np.mean(a["sigma_r_n_m"] ** 2, axis=0)) if "sigma_r_n_m" in a else None
    fig = Figure(figsize=(10.5, 8.5), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    for i in range(3):
        axes[i].plot(t, err_rms[:, i], color="tab:blue", lw=1.2, label="sample RMS of the errors")
        if sig is not None:
            axes[i].plot(t, sig[:, i], color="black", lw=1.0, ls="--", label="filter σ (RMS over runs)")
        axes[i].set_ylabel(f"{NED_LABELS[i]} [m]")
        axes[i].grid(True, alpha=0.3)
    axes[0].legend(**_LEGEND)
    if sig is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            for i, color in zip(range(3), ("C0", "C1", "C2")):
                axes[3].plot(t, err_rms[:, i] / sig[:, i], color=color, lw=1.0, label=NED_LABELS[i])
        axes[3].axhline(1.0, color="black", lw=0.8, ls=":")
        axes[3].set_ylabel("sample / filter σ [-]")
        axes[3].legend(**_LEGEND)
    axes[3].grid(True, alpha=0.3)
    axes[3].set_xlabel("time [s]")
    n = a["dr_n_m"].shape[0]
    fig.suptitle(f"{name}: position error over {n} runs, sample RMS against the filter's σ")
    return fig


def nees_figure(name: str, a: Mapping[str, np.ndarray], dof: int, probability: float) -> Figure | None:
    """Mean NEES over the runs at every epoch, in the χ² band of the average of ``n`` runs."""
    if "nees" not in a:
        return None
    t = a["t_s"][0] - a["t_s"][0][0]
    n = a["nees"].shape[0]
    lo, hi = chi2_band(dof, n, probability)
    fig = Figure(figsize=(10.5, 3.6), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    ax.axhspan(lo, hi, color="tab:green", alpha=0.2, lw=0, label=f"{probability:.0%} band of the mean of {n} runs (χ², {dof} dof)")
    ax.axhline(dof, color="tab:green", lw=0.8, ls=":")
    ax.plot(t, a["nees"].mean(axis=0), color="tab:blue", lw=1.0, label="mean NEES over the runs")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("NEES [-]")
    ax.grid(True, alpha=0.3)
    ax.legend(**_LEGEND)
    fig.suptitle(f"{name}: NEES of the navigation states, averaged over the runs")
    return fig


def _table(header: list[str], rows: list[list[Any]]) -> str:
    def cell(v):
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return f'<td class="num">{format_number(v)}</td>'
        return f"<td>{html.escape(str(v))}</td>"

    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "\n".join("<tr>" + "".join(cell(v) for v in r) + "</tr>" for r in rows)
    return f"<table>\n<thead><tr>{head}</tr></thead>\n<tbody>\n{body}\n</tbody>\n</table>"


def _montecarlo(doc: Mapping, out_dir: Path) -> tuple[list[str], list[ReportFigure]]:
    names = list(doc.get("statistics", {}))
    figures: list[ReportFigure] = []
    ratio_rows = []
    for name in progress(names, "report", unit="estimator"):
        a = _mc_arrays(doc, out_dir, name)
        if a is None:
            continue
        figures.append(ReportFigure(f"mc-errors-{name}.png", figure_png(ensemble_figure(name, a)),
                                    f"{name}: sample RMS over the runs of the north, east and down position errors per epoch "
                                    "against the RMS of the filter's σ, and their ratio (1 for a consistent filter)."))  # fmt: skip
        cons = doc.get("consistency", {}).get(name, {})
        nees = cons.get("nees", {})
        fig = nees_figure(name, a, int(nees.get("dof", 3)), float(cons.get("probability", 0.95)))
        if fig is not None:
            figures.append(ReportFigure(f"mc-nees-{name}.png", figure_png(fig),
                                        f"{name}: the NEES of every epoch averaged over the runs, against the χ² band that "
                                        "average stays in for a consistent filter."))  # fmt: skip
        if "sigma_r_n_m" in a:
            ratio = np.sqrt(np.mean(a["dr_n_m"] ** 2, axis=(0, 1))) / np.sqrt(np.mean(a["sigma_r_n_m"] ** 2, axis=(0, 1)))
            ratio_rows.append([name, *(float(r) for r in ratio)])
    body = [f'<p class="meta">{int(doc.get("runs_ok", 0))} runs ok, {int(doc.get("runs_failed", 0))} failed · '
            f'base seed {html.escape(str(doc.get("base_seed")))}</p>']  # fmt: skip
    cons_rows = []
    for name, c in doc.get("consistency", {}).items():
        nees, nis = c.get("nees", {}), c.get("nis", {})
        cons_rows.append([name, nees.get("mean", "–"), f"{format_number(nees['band'][0])}–{format_number(nees['band'][1])}" if "band" in nees else "–",
                          nees.get("fraction_inside", "–"), nis.get("mean_per_dof", "–"),
                          f"{format_number(nis['band'][0])}–{format_number(nis['band'][1])}" if "band" in nis else "–"])  # fmt: skip
    body += ["<h2>Consistency</h2>",
             _table(["estimator", "mean NEES", "band of the mean", "epochs inside", "NIS per dof", "band"], cons_rows)]  # fmt: skip
    if ratio_rows:
        body += ["<h2>Sample σ over filter σ</h2>",
                 "<p>RMS of the position errors over all runs and epochs divided by the RMS of the filter's σ "
                 "(1 for a consistent filter).</p>",
                 _table(["estimator", *NED_LABELS], ratio_rows)]  # fmt: skip
    metrics = ("pos_rms_m", "hpos_rms_m", "h_rms_m", "nees_mean", "nis_mean")
    run_rows = []
    for row in doc.get("table", []):
        for name, figs in (row.get("figures") or {"–": {}}).items():
            run_rows.append([row.get("run"), row.get("seed"), row.get("status"), name, *(figs.get(m, "–") for m in metrics)])
    body += ["<h2>Runs</h2>", _table(["run", "seed", "status", "estimator", *metrics], run_rows)]
    stat_rows = [[name, key, *(s.get(k, "–") for k in ("mean", "std", "median", "min", "max"))]
                 for name, stats in doc.get("statistics", {}).items() for key, s in stats.items()]  # fmt: skip
    body += ["<h2>Statistics over the runs</h2>", _table(["estimator", "figure", "mean", "std", "median", "min", "max"], stat_rows)]
    return body, figures


# --------------------------------------------------------------------------- studies


def outages_figure(doc: Mapping) -> Figure:
    """Median and largest horizontal error inside the gaps against the gap length, per estimator.

    A length's entry maps each estimator to its scores; a skipped length (``{"skipped": why}``)
    draws nothing, and chosen gaps (``"chosen"``) sit at their mean length."""
    scored = {k: {n: v for n, v in entry.items() if isinstance(v, Mapping)} for k, entry in doc.items()}
    scored = {k: e for k, e in scored.items() if e}

    def length(key: str) -> float:
        try:
            return float(key)
        except ValueError:
            return float(np.mean([b - a for a, b in next(iter(scored[key].values()))["gaps_s"]]))

    lengths = sorted(scored, key=length)
    names = list(dict.fromkeys(n for k in lengths for n in scored[k]))
    fig = Figure(figsize=(10.5, 4.2), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    x = np.array([length(k) for k in lengths])
    for j, name in enumerate(names):
        color = f"C{j % 10}"
        med = [scored[k].get(name, {}).get("median_m", np.nan) for k in lengths]
        top = [scored[k].get(name, {}).get("max_m", np.nan) for k in lengths]
        ax.plot(x, med, "o-", color=color, label=f"{name}: median")
        ax.plot(x, top, "s--", color=color, lw=0.8, label=f"{name}: maximum")
    ax.set_xlabel("gap length [s]")
    ax.set_ylabel("largest horizontal error in a gap [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(**_LEGEND)
    fig.suptitle("Fix outages: the drift of every estimator inside the gaps")
    return fig


def _study(kind: str, doc: Any, out_dir: Path) -> tuple[list[str], list[ReportFigure]]:
    figures = []
    if kind == "outages" and isinstance(doc, Mapping) and doc:
        figures.append(ReportFigure("outages.png", figure_png(outages_figure(doc)),
                                    "The largest horizontal error inside each gap, its median and maximum over the gaps, "
                                    "against the gap length, for every estimator."))  # fmt: skip
    for png in sorted(Path(out_dir).glob("*.png")):
        figures.append(ReportFigure(png.name, png.read_bytes(), f"{png.stem.replace('_', ' ')}: figure written by the study."))
    numbers = numeric_fields(doc) if isinstance(doc, Mapping) else {}
    rows = [[k, v] for k, v in list(numbers.items())[:MAX_TABLE_ROWS]]
    more = len(numbers) - len(rows)
    body = ["<h2>Numbers</h2>",
            f"<p>Every number of <code>{html.escape(BUNDLE_FILES[kind])}</code>, by its dotted key"
            + (f" (the first {MAX_TABLE_ROWS}; {more} more in the file)." if more > 0 else ".") + "</p>",
            _table(["key", "value"], rows)]  # fmt: skip
    return body, figures


def write_study_report(out_dir: Path, kind: str | None = None) -> Path:
    """Write ``report.html`` (and the figures it draws into ``figures/``) for the Monte Carlo or
    study bundle in ``out_dir``.

    Returns
    -------
    Path
        ``out_dir / "report.html"``.

    Raises
    ------
    DataError
        No bundle file, or a malformed one, naming it.
    """
    out_dir = Path(out_dir)
    kind = kind or bundle_kind(out_dir)
    doc = read_json(out_dir / BUNDLE_FILES[kind])
    body, figures = _montecarlo(doc, out_dir) if kind == "montecarlo" else _study(kind, doc, out_dir)
    if figures:
        (out_dir / "figures").mkdir(exist_ok=True)
        for f in figures:
            write_atomic(out_dir / "figures" / f.file_name, lambda fh, png=f.png: fh.write(png))
    scenario = doc.get("scenario", "") if isinstance(doc, Mapping) else ""
    title = f"aidnav {TITLES[kind]}" + (f": {scenario}" if isinstance(scenario, str) and scenario else "")
    page = render_document(title, [*body, "<h2>Figures</h2>" if figures else ""], figures)
    report = out_dir / "report.html"
    write_text_atomic(report, lambda fh: fh.write(page))
    return report
