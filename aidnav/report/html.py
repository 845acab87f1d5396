"""The self-contained HTML page of the run report.

One file, no external resources and no JavaScript: the CSS is inline and every figure is a
PNG embedded as a ``data:image/png;base64`` URI, so the page can be mailed, archived or opened
offline and always shows the run it was written for.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from aidnav.io.results import RUN_METRICS

__all__ = ["ReportFigure", "METRIC_LABELS", "format_number", "metric_label", "numeric_fields", "render_document", "render_html"]

METRIC_LABELS = {
    "pos_rms_m": "3-D position error, RMS [m]",
    "pos_max_m": "3-D position error, maximum [m]",
    "pos_final_m": "3-D position error at the end [m]",
    "hpos_rms_m": "horizontal position error, RMS [m]",
    "hpos_max_m": "horizontal position error, maximum [m]",
    "h_rms_m": "height error, RMS [m]",
    "h_max_m": "height error, maximum [m]",
    "wall_s": "wall-clock time of the estimator [s]",
    "sigma_hpos_max_m": "largest horizontal position σ the estimator claims, sqrt(σ_N² + σ_E²) [m]",
    "sigma_h_max_m": "largest height σ the estimator claims [m]",
    "nees_mean": "mean NEES of the navigation states [-]",
    "nees_dof": "degrees of freedom of the NEES [-]",
    "nis_mean": "mean NIS of all measurements [-]",
    "chi2_per_dof": "χ² of the smoother's solution per degree of freedom [-]",
    "iterations": "iterations of the smoother's solver [-]",
    "gravity.disturbance_rms_error_mgal": "gravity disturbance recovered along the track, RMS error [mGal]",
    "gravity.xi_rms_error_arcsec": "north-south deflection of the vertical ξ recovered, RMS error [arcsec]",
    "gravity.eta_rms_error_arcsec": "east-west deflection of the vertical η recovered, RMS error [arcsec]",
    "gravity.disturbance_rms_mgal": "true gravity disturbance along the track, RMS [mGal]",
    "gravity.deflection_rms_arcsec": "true deflection of the vertical along the track, RMS of its magnitude [arcsec]",
    "gravity.resolution_m": "along-track spacing of the gravity products, one value per node (interval) [m]",
    "gravity.disturbance_sigma_rms_mgal": "σ the estimator gives its gravity disturbance, RMS along the track [mGal]",
    "gravity.xi_sigma_rms_arcsec": "σ the estimator gives its deflection ξ, RMS along the track [arcsec]",
    "gravity.eta_sigma_rms_arcsec": "σ the estimator gives its deflection η, RMS along the track [arcsec]",
}
"""Plain-language names of the summary figures (nested tables by dotted key)."""

_GROUP_LABELS = {
    "measurements": "measurements processed",
    "rejected": "measurements rejected by the gate",
    "reopened": "measurements accepted by re-opening the gate",
}
_TIMING_LABELS = {
    "preintegration_s": "IMU preintegration",
    "build_s": "building the factor graph",
    "optimize_s": "optimisation",
    "covariance_s": "marginal covariances",
}

_CSS = """
body { font-family: "DejaVu Sans", Helvetica, Arial, sans-serif; margin: 2em auto; max-width: 1100px;
       padding: 0 1em; color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; }
h2 { font-size: 1.25em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
p.meta { color: #555; margin-top: 0; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; }
th { background: #f0f0f0; text-align: left; }
td.num { text-align: right; font-variant-numeric: tabular-nums; font-family: "DejaVu Sans Mono", monospace; }
td.key { font-family: "DejaVu Sans Mono", monospace; }
figure { margin: 1.2em 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #444; margin-top: 0.3em; }
"""


@dataclass(frozen=True)
class ReportFigure:
    """One figure of the report.

    Attributes
    ----------
    file_name : str
        Name of the PNG in ``figures/`` (also the ``id`` anchor of its ``<figure>``).
    png : bytes
        The image.
    caption : str
        Plain-text caption.
    """

    file_name: str
    png: bytes
    caption: str


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def numeric_fields(run: Mapping[str, Any], prefix: str = "") -> dict[str, int | float]:
    """The numbers of one ``summary["runs"]`` entry, nested tables flattened to dotted keys.

    Lists (``rejected_list``, ``states``) are not numbers of the run and are left out.
    """
    out: dict[str, int | float] = {}
    for key, value in run.items():
        name = f"{prefix}{key}"
        if _is_number(value):
            out[name] = value
        elif isinstance(value, Mapping):
            out.update(numeric_fields(value, f"{name}."))
    return out


def metric_label(key: str) -> str:
    """Plain-language name of summary field ``key`` (dotted for nested tables); ``""`` if unknown."""
    group, _, item = key.partition(".")
    if item and group in _GROUP_LABELS:
        return f"{_GROUP_LABELS[group]}: {item} [-]"
    if item and group == "timings_s":
        return f"wall-clock time of the smoother: {_TIMING_LABELS.get(item, item.removesuffix('_s'))} [s]"
    return METRIC_LABELS.get(key, "")


def format_number(value: int | float) -> str:
    """Integers exactly, other numbers to four significant digits."""
    if isinstance(value, int):
        return str(value)
    return f"{value:.4g}" if math.isfinite(value) else str(value)


def _summary_table(runs: Mapping[str, Mapping[str, Any]]) -> str:
    fields = {name: numeric_fields(run) for name, run in runs.items()}
    keys = list(RUN_METRICS) + [k for f in fields.values() for k in f if k not in RUN_METRICS]
    keys = list(dict.fromkeys(keys))
    head = "".join(f"<th>{html.escape(name)}</th>" for name in runs)
    rows = []
    for key in keys:
        cells = "".join(
            f'<td class="num">{format_number(f[key])}</td>' if key in f else '<td class="num">–</td>'
            for f in fields.values()
        )
        label = html.escape(metric_label(key))
        rows.append(f'<tr><td class="key">{html.escape(key)}</td><td>{label}</td>{cells}</tr>')
    return (
        '<table class="summary">\n<thead><tr><th>field</th><th>meaning</th>'
        f"{head}</tr></thead>\n<tbody>\n" + "\n".join(rows) + "\n</tbody>\n</table>"
    )


def _rejections_table(runs: Mapping[str, Mapping[str, Any]]) -> str:
    rows = []
    for name, run in runs.items():
        for item in run.get("rejected_list", []) or []:
            if not isinstance(item, Mapping):
                continue
            cells = "".join(
                f'<td class="num">{format_number(item[k])}</td>' if _is_number(item.get(k)) else f"<td>{html.escape(str(item.get(k, '–')))}</td>"
                for k in ("t_s", "aid", "nis", "threshold")
            )
            rows.append(f"<tr><td>{html.escape(name)}</td>{cells}</tr>")
    if not rows:
        return "<p>No measurement was rejected by the innovation gates.</p>"
    return (
        '<table class="rejections">\n<thead><tr><th>estimator</th><th>t [s]</th><th>aid</th><th>NIS</th>'
        "<th>gate threshold</th></tr></thead>\n<tbody>\n" + "\n".join(rows) + "\n</tbody>\n</table>"
    )


def _figure(fig: ReportFigure) -> str:
    data = base64.b64encode(fig.png).decode("ascii")
    caption = html.escape(fig.caption)
    anchor = html.escape(fig.file_name.rsplit(".", 1)[0])
    return (
        f'<figure id="{anchor}">\n<img src="data:image/png;base64,{data}" alt="{caption}" '
        f'data-file="figures/{html.escape(fig.file_name)}">\n'
        f"<figcaption>{caption} (<code>figures/{html.escape(fig.file_name)}</code>)</figcaption>\n</figure>"
    )


def render_html(summary: Mapping[str, Any], config: Mapping[str, Any], figures: Sequence[ReportFigure]) -> str:
    """The report page of one run.

    Parameters
    ----------
    summary : Mapping
        Content of ``summary.json`` (validated by the caller).
    config : Mapping
        Content of ``config.json``, the resolved scenario; its ``scenario.description`` is shown.
    figures : sequence of ReportFigure
        In the order they appear.

    Returns
    -------
    str
        The complete HTML5 document.
    """
    scenario = config.get("scenario", {}) if isinstance(config.get("scenario"), Mapping) else {}
    description = html.escape(str(scenario.get("description", "") or "(no description)"))
    estimators = ", ".join(html.escape(n) for n in summary["runs"])
    body = [
        f'<p class="meta">seed {int(summary["seed"])} · duration {format_number(float(summary["duration_s"]))} s · '
        f"estimators: {estimators}</p>",
        f"<p>{description}</p>",
        "<h2>Summary</h2>",
        _summary_table(summary["runs"]),
        "<h2>Rejected measurements</h2>",
        _rejections_table(summary["runs"]),
        "<h2>Figures</h2>",
    ]
    return render_document(f"aidnav run report: {summary['scenario']}", body, figures)


def render_document(title: str, body: Sequence[str], figures: Sequence[ReportFigure] = ()) -> str:
    """A complete self-contained HTML5 page: ``title`` (plain text) as heading, the HTML
    fragments of ``body``, then every figure embedded."""
    name = html.escape(title)
    parts = [f"<h1>{name}</h1>", *(b for b in body if b), *(_figure(f) for f in figures)]
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{name}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        + "\n".join(parts)
        + "\n</body>\n</html>\n"
    )
