"""``aidnav studies grafarend1979``: the 1979 report's studies, reproduced and corrected.

Runs every study of the report in its two modes (``report``: the report's procedure with its
mistakes; ``correct``: exact linear propagation, all covariances, correct units) and, with
``modern=True``, asks the report's questions of aidnav's real simulation pipeline. Writes
``DIR/grafarend1979.json`` and the nomographs as PNG figures.

The studies live in

* :mod:`.grafarend1979_model` -- the simulated navigation equations and their propagation,
* :mod:`.grafarend1979_sim1` -- Simulation I (section 5): sweeps, Table 3, contribution traverses,
* :mod:`.grafarend1979_quant` -- quantization (section 6, eq. 6.1.15),
* :mod:`.grafarend1979_sim2` -- Simulation II (section 7): dt, covariance and multipoint studies,
* :mod:`.grafarend1979_modern` -- the same questions with aidnav's models.

``docs/studies/grafarend-1979.md`` sets each printed table beside the two modes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aidnav.studies import grafarend1979_quant as quant
from aidnav.studies import grafarend1979_sim1 as sim1
from aidnav.studies import grafarend1979_sim2 as sim2
from aidnav.studies.grafarend1979_modern import modern_study, plot_modern
from aidnav.errors import ConfigError
from aidnav.io.results import write_atomic, write_json_atomic
from aidnav.progress import progress

__all__ = ["run_studies", "write_figures", "studies_grafarend1979_command"]

JSON_NAME = "grafarend1979.json"
FIGURES = ("sim1_sweeps.png", "sim1_traverses.png", "quantization.png", "sim2_studies.png")


def run_studies(*, modern: bool = True, modern_out_dir: Path | None = None) -> dict:
    """All studies, as the content of ``grafarend1979.json``.

    Parameters
    ----------
    modern : bool
        Also run :func:`.grafarend1979_modern.modern_study` (several 1 h pipeline runs, about
        half a minute); ``False`` leaves ``"modern"`` as ``{"skipped": true}``.
    modern_out_dir : Path, optional
        Folder for the pipeline's results bundles (required when ``modern``).
    """
    parts = {
        "sim1": lambda: {
            "table3": {mode: sim1.table3(mode) for mode in ("report", "correct")},
            "accel_only": {
                "report": sim1.contribution_traverse("acc", "report"),
                "correct": sim1.contribution_traverse("acc", "correct"),
            },
            "grad_only": {
                "report": sim1.contribution_traverse("grad", "report", units="report"),
                "correct": sim1.contribution_traverse("grad", "correct", units="correct"),
                "report_recursion_correct_units": sim1.contribution_traverse("grad", "report", units="correct"),
                "exact_propagation_report_units": sim1.contribution_traverse("grad", "correct", units="report"),
            },
            "sweeps": {p: sim1.sweep(p, "report") for p in sim1.SWEEPS},
            "sweeps_correct": {p: sim1.sweep(p, "correct") for p in sim1.SWEEPS},
        },
        "quantization": lambda: {
            "report": quant.grid_rows("report"),
            "correct": quant.grid_rows("correct"),
            "covariance": {mode: quant.covariance_matrix(mode) for mode in ("report", "correct")},
            "insensitivity_at_60s": {mode: quant.insensitivity_rows(mode) for mode in ("report", "correct")},
        },
        "sim2": lambda: {
            "dt_study": sim2.dt_study(),
            "covariance_study": sim2.covariance_study(),
            "multipoint": sim2.multipoint_study(),
        },
        "modern": lambda: {"skipped": True},
    }
    if modern:
        if modern_out_dir is None:
            raise ConfigError("modern_out_dir: expected a folder when modern=True, got None")

        parts["modern"] = lambda: modern_study(Path(modern_out_dir))
    out = {}
    with progress(desc="grafarend1979", total=len(parts), unit="part") as bar:
        for name, compute in parts.items():
            bar.set_postfix_str(name, refresh=False)
            out[name] = compute()
            bar.update(1)
    return out


def _semilogy_rows(ax, rows, label, style, cols=(1, 2, 3), names=("X", "Y", "Z")):
    a = np.asarray(rows, dtype=float)
    for c, n, color in zip(cols, names, ("C0", "C1", "C2")):
        if n == "Y" and np.allclose(a[:, 2], a[:, 1], rtol=1e-6):
            continue  # Y duplicates X in these studies
        ax.semilogy(a[:, 0], np.maximum(a[:, c], 1e-30), style, color=color, label=f"{label} {n}")


def _subplots(nrows: int = 1, ncols: int = 1, **kw):
    """A figure on matplotlib's object API (no global backend) and its axes."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=kw.pop("figsize"))
    return fig, fig.subplots(nrows, ncols, **kw)


def _save(fig, path: Path) -> Path:
    """Lay out and write a figure (PNG, 110 dpi, atomically); return its path."""
    fig.tight_layout()
    write_atomic(path, lambda fh: fig.savefig(fh, format="png", dpi=110))
    return path


def write_figures(results: dict, out_dir: Path) -> list[Path]:
    """The report's nomographs: sweeps, traverses, quantization curves, Simulation II studies."""
    from matplotlib.ticker import NullFormatter

    out_dir = Path(out_dir)
    paths = []
    s1 = results["sim1"]

    # sweeps: sigma^2 of the coordinates against each parameter (section 5.3 nomographs)
    names = list(s1["sweeps"])
    ncol = 4
    nrow = -(-len(names) // ncol)
    fig, axes = _subplots(nrow, ncol, figsize=(4 * ncol, 3.2 * nrow), squeeze=False)
    for ax, name in zip(axes.flat, names):
        for mode, style in (("sweeps", "-o"), ("sweeps_correct", "--s")):
            a = np.asarray(s1[mode][name])
            for c, n, color in zip((1, 2, 3), "XYZ", ("C0", "C1", "C2")):
                ax.plot(a[:, 0], a[:, c], style, color=color, ms=3, label=f"{'report' if mode == 'sweeps' else 'correct'} {n}")
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_title(name, fontsize=9)
        ax.set_ylabel("variance [m²]", fontsize=8)
    for ax in list(axes.flat)[len(names) :]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=6)
    fig.suptitle("Simulation I, point 3: parameter sweeps (section 5.3)")
    paths.append(_save(fig, out_dir / FIGURES[0]))

    # traverses: Table 3, accelerometer-only, gradiometer-only
    fig, axes = _subplots(1, 3, figsize=(15, 4.5))
    for ax, key, title in zip(axes, ("table3", "accel_only", "grad_only"), ("Table 3", "accelerometers only", "gradiometers only")):
        _semilogy_rows(ax, s1[key]["report"], "report", "-o")
        _semilogy_rows(ax, s1[key]["correct"], "correct", "--s")
        ax.set_xlabel("point")
        ax.set_ylabel("variance [m²]")
        ax.set_title(f"Simulation I traverse: {title}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    paths.append(_save(fig, out_dir / FIGURES[1]))

    # quantization curves (section 6 nomographs), sigma_a^2 at its ground value
    fig, ax = _subplots(figsize=(7, 5))
    for mode, style in (("report", "-"), ("correct", "--")):
        a = np.asarray(results["quantization"][mode], dtype=float)
        for k, dt in enumerate(quant.DT_GRID_S):
            sel = (a[:, 0] == dt) & (a[:, 1] == quant.QuantGround.var_a_m2s4) & (a[:, 3] > 0)
            ax.loglog(a[sel, 2], a[sel, 3], style, color=f"C{k}", label=f"{mode} dt={dt:g} s")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("quantization position variance [m²]")
    ax.set_title("Quantization error, eq. 6.1.15 (σa² = 0.01 m²/s⁴)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    paths.append(_save(fig, out_dir / FIGURES[2]))

    # Simulation II
    s2 = results["sim2"]
    fig, axes = _subplots(1, 3, figsize=(15, 4.5))
    for mode, style in (("report", "-o"), ("correct", "--s")):
        a = np.asarray(s2["dt_study"][mode], dtype=float)
        for k, dt in enumerate(sim2.DT_STUDY_S):
            sel = a[:, 0] == dt
            axes[0].semilogy(a[sel, 1], a[sel, 4], style, color=f"C{k}", ms=3, label=f"{mode} dt={dt:g} s")
    axes[0].axhline(sim2.BREAK_VAR_Z_M2, color="k", lw=0.8, ls=":")
    axes[0].set_title("Simulation II: dt study, var Z")
    for key, style in (("report", "-o"), ("report_variance_only", "-."), ("correct", "--s")):
        a = np.asarray(s2["covariance_study"][key], dtype=float)
        axes[1].semilogy(a[:, 0], a[:, 3], style, ms=3, label=key)
    axes[1].set_title("covariance study (eq. 7.3.7), var Z")
    for key, style in (("report", "-o"), ("correct", "--s")):
        a = np.asarray(s2["multipoint"][key], dtype=float)
        axes[2].semilogy(a[:, 0], a[:, 3], style, ms=3, label=f"four-point {key}")
    a = np.asarray(s1["table3"]["report"], dtype=float)
    axes[2].semilogy(a[:, 0], a[:, 3], ":", color="k", label="three-point report (Table 3)")
    axes[2].set_title("multipoint study (eq. 7.3.8), var Z")
    for ax in axes:
        ax.set_xlabel("point")
        ax.set_ylabel("variance [m²]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    paths.append(_save(fig, out_dir / FIGURES[3]))

    if isinstance(results.get("modern"), dict) and "cases" in results["modern"]:
        paths.append(plot_modern(results["modern"], out_dir))
    return paths


def studies_grafarend1979_command(out_dir: Path, modern: bool = True) -> dict:
    """Back end of ``aidnav studies grafarend1979 --out DIR``.

    Writes ``DIR/grafarend1979.json`` (atomically) and the figures; with ``modern`` the
    pipeline's bundles go to ``DIR/modern/<case>/``.

    Returns
    -------
    dict
        The JSON content.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results = run_studies(modern=modern, modern_out_dir=out_dir / "modern")
    results["figures"] = [p.name for p in write_figures(results, out_dir)]
    write_json_atomic(out_dir / JSON_NAME, results)
    return results
