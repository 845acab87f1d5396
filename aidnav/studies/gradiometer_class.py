"""Gradiometer class: how good a gradiometer must be for gradiometer-derived gravity to beat normal gravity.

``aidnav studies gradiometer-class SCENARIO.toml --out DIR`` runs the scenario with gravity the
only error source and the gradiometer's errors scaled, and compares the EKF that integrates
gravity from the gradiometer with the one that takes the WGS84 normal field.

Configurations
--------------
Every configuration is derived from the resolved scenario (presets expanded):

* ``sensors.imu`` the ``perfect`` preset (error-free IMU, same rate);
* ``initial_error_scale = 0`` for every EKF (each starts from the truth);
* the gradiometer's error terms (:data:`ERROR_GROUPS`) multiplied by a factor; its rate,
  mounting, Gauss-Markov time constant and medium density are kept.

The scale runs multiply every term by ``s`` (``s = 1``: the scenario's instrument; ``s = 0``:
an error-free one; what remains then comes from the other aids, the barometer's bias reaching
the horizontal through the filter's correlations, and from the integration rule). The group runs keep one
group at ``s = 1`` and zero the others, to show which term dominates; they are compared with the
``s = 1`` run, which is therefore always made. The filters derive their gradiometer noise density
and ``gradiometer_bias`` block from ``sensors.gradiometer``
(:func:`aidnav.estimation.ekf.default_block`, :func:`~aidnav.estimation.ekf.settings_from_config`),
so they stay matched to the scaled instrument, unless a scenario fixes that block's values in
its ``states`` table (listed under ``fixed_filter_blocks``).

Seeds
-----
Seed 0 is the scenario's ``scenario.seed`` (one seed reproduces ``aidnav run`` with the same
overrides); seed ``k >= 1`` is :func:`aidnav.studies.montecarlo.run_seeds` ``(seed, N)[k]``.
Every configuration runs on the same seeds, so the scales share their random draws (the sensor
errors are the unit draws times the scaled sigmas).

Execution and scores
--------------------
Each run is :func:`aidnav.studies.montecarlo.run_one` (the ``aidnav run`` pipeline, bundle in
``DIR/runs/s<scale>-<k>`` or ``DIR/runs/<group>-<k>``) on a dask ``LocalCluster`` of single-threaded worker processes or on
the scheduler at ``scheduler``. Per estimator and configuration: ``pos_rms_m`` and
``hpos_rms_m``, the RMS over the seeds of each run's 3-D and horizontal position RMS (the RMS
over all epochs of all seeds). ``ratio`` = normal / gradiometer of the 3-D figure (``ratio_h``
of the horizontal one). ``s_star``: the largest scale at which ``ratio`` reaches ``target``,
interpolated linearly in ``log s`` between the bracketing positive scales
(:func:`scale_at_ratio`).

Output
------
``DIR/gradiometer_class.json``: ``scenario, duration_s, target, seeds, estimators`` (the
``normal`` and ``gradiometer`` names), ``instrument`` (the resolved error terms at ``s = 1``),
``scales`` and ``groups`` (one row each: ``label, scale`` or ``group``, ``figures`` per
estimator, ``normal, gradiometer`` figures, ``ratio, ratio_h``), ``s_star`` (``value``,
``status``, ``bracket``), ``runs`` (every run with its seed, folder, status and figures),
``cluster``, ``wall_s``. ``DIR/gradiometer_class.png``: the RMS against the scale.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from aidnav.errors import ConfigError, DataError, field_error
from aidnav.estimation.states import GRADIOMETER_BIAS_BLOCKS
from aidnav.io.results import write_atomic, write_json_atomic
from aidnav.io.scenario import vary
from aidnav.studies.montecarlo import run_on_cluster, run_seeds

__all__ = ["ERROR_GROUPS", "RESULT_FILE", "derive_config", "gradiometer_class_study", "gradiometer_class_table", "scale_at_ratio"]

RESULT_FILE = "gradiometer_class.json"
"""Name of the study file inside the output folder."""

ERROR_GROUPS = {
    "noise": ("noise_E_per_sqrt_hz",),
    "bias": ("bias_E", "gm_sigma_E"),
    "calibration": ("scale_factor_ppm", "theta_arcsec", "psi_arcsec", "xi_arcsec"),
}
"""The error terms of ``sensors.gradiometer`` by group: white noise; constant and
Gauss-Markov bias; scale factor and the three angle sets."""

ERROR_FIELDS = tuple(f for fields in ERROR_GROUPS.values() for f in fields)
"""Every scaled key of ``sensors.gradiometer``."""

DEFAULT_SCALES = (1.0, 0.3, 0.1, 0.03, 0.0)
"""Scales of the gradiometer's error terms run by default."""


def derive_config(cfg, factors: dict[str, float]):
    """The study's configuration of a scenario: perfect IMU, EKFs from the truth, gradiometer terms scaled.

    Parameters
    ----------
    cfg : aidnav.io.schema.ScenarioConfig
        The resolved scenario.
    factors : dict
        Factor (>= 0) of each key of :data:`ERROR_FIELDS`; a key left out is multiplied by 1.

    Returns
    -------
    ScenarioConfig

    Raises
    ------
    ConfigError
        A scaled value out of its range (an angle beyond the small-angle limit), as one line.
    """
    grad = cfg.sensors.gradiometer
    items = ["sensors.imu.preset=perfect", f"sensors.imu.rate_hz={cfg.sensors.imu.rate_hz!r}"]
    items += [f"sensors.gradiometer.{key}={(np.asarray(getattr(grad, key), dtype=float) * factors.get(key, 1.0)).tolist()!r}" for key in ERROR_FIELDS]
    items += [f"estimators.{name}.initial_error_scale=0.0" for name, est in cfg.estimators.items() if est.kind == "ekf"]
    try:
        return vary(cfg, *items)
    except ConfigError as exc:
        raise ConfigError(f"{exc} (gradiometer error factors {factors})") from None


def scale_at_ratio(scales: Sequence[float], ratios: Sequence[float], target: float) -> dict:
    """The largest scale at which the ratio reaches ``target``, interpolated linearly in ``log s``.

    Parameters
    ----------
    scales : sequence of float
        Scales >= 0 (any order; 0 may be among them).
    ratios : sequence of float
        Normal / gradiometer position RMS at each scale.
    target : float

    Returns
    -------
    dict
        ``value`` (the scale ``s*``, or None), ``bracket`` (``[s_lo, s_hi]`` around the
        crossing, or None) and ``status``: ``"reached"`` (crossing between two positive
        scales), ``"always"`` (the largest scale reaches it already), ``"never"`` (no scale
        does), ``"below"`` (only ``s = 0`` does: ``s*`` lies below the smallest positive scale).
    """
    order = np.argsort(scales)
    s = np.asarray(scales, dtype=float)[order]
    r = np.asarray(ratios, dtype=float)[order]
    ok = np.flatnonzero(r >= target)
    if not len(ok):
        return {"value": None, "bracket": None, "status": "never"}
    i = int(ok[-1])
    if i == len(s) - 1:
        return {"value": None, "bracket": None, "status": "always"}
    lo, hi = float(s[i]), float(s[i + 1])
    if lo == 0.0:
        return {"value": None, "bracket": [lo, hi], "status": "below"}
    frac = (target - r[i]) / (r[i + 1] - r[i])
    return {"value": float(math.exp(math.log(lo) + frac * math.log(hi / lo))), "bracket": [lo, hi], "status": "reached"}


def _pair(cfg) -> dict[str, str]:
    """The names of the normal-gravity and the gradiometer-gravity EKF (module notes)."""
    if not cfg.sensors.gradiometer.enabled:
        raise field_error("sensors.gradiometer.enabled", "true (the study scales the gradiometer's errors)", False)
    out = {}
    for source in ("normal", "gradiometer"):
        names = [n for n, e in cfg.estimators.items() if e.kind == "ekf" and e.gravity == source]
        if len(names) != 1:
            raise field_error("estimators", f"exactly one estimator of kind 'ekf' with gravity = '{source}'", names)
        out[source] = names[0]
    return out


def _fixed_blocks(cfg, names: Sequence[str]) -> list[str]:
    """``estimators.<name>.states.<block>`` of gradiometer blocks whose values the scenario fixes."""

    out = []
    for name in names:
        for entry in cfg.estimators[name].states:
            if not isinstance(entry, str) and entry.name in GRADIOMETER_BIAS_BLOCKS and any(
                getattr(entry, k) is not None for k in ("sigma0", "sigma", "density")
            ):
                out.append(f"estimators.{name}.states.{entry.name}")
    return out


def _check_arguments(scales, target, seeds, workers) -> list[float]:
    try:
        values = [float(s) for s in scales]
    except (TypeError, ValueError):
        raise field_error("scales", "finite numbers >= 0", scales) from None
    if not values or not all(math.isfinite(s) and s >= 0.0 for s in values):
        raise field_error("scales", "finite numbers >= 0", values)
    if not (isinstance(target, (int, float)) and math.isfinite(target) and target > 1.0):
        raise field_error("target", "a finite number > 1 (normal / gradiometer RMS)", target)
    if not (isinstance(seeds, int) and not isinstance(seeds, bool) and seeds >= 1):
        raise field_error("seeds", "an integer >= 1", seeds)
    if workers is not None and not (isinstance(workers, int) and not isinstance(workers, bool) and workers >= 1):
        raise field_error("workers", "an integer >= 1", workers)
    return sorted(set(values) | {1.0}, reverse=True)


def _row(runs: list[dict], pair: dict[str, str]) -> dict:
    """Figures of one configuration over its seeds (module notes)."""
    figures = {}
    for est in runs[0]["figures"]:
        figures[est] = {m: float(np.sqrt(np.mean([r["figures"][est][m] ** 2 for r in runs]))) for m in ("pos_rms_m", "hpos_rms_m")}
    normal, grad = figures[pair["normal"]], figures[pair["gradiometer"]]

    def ratio(m):
        return normal[m] / grad[m] if grad[m] > 0 else None

    return {"figures": figures, "normal": normal, "gradiometer": grad, "ratio": ratio("pos_rms_m"), "ratio_h": ratio("hpos_rms_m")}


def gradiometer_class_table(report: dict) -> str:
    """The result of :func:`gradiometer_class_study` as a text table, with its s*."""
    names = report["estimators"]
    head = f"{'run':<13} {'normal 3-D':>11} {'grad 3-D':>11} {'normal hor':>11} {'grad hor':>11} {'ratio':>7} {'ratio_h':>7}"
    lines = [f"{report['scenario']}, {report['duration_s']:g} s, {len(report['seeds'])} seed(s): {names['normal']} / {names['gradiometer']} position RMS [m]", head]
    for row in [*report["scales"], *report["groups"]]:
        n, g = row["normal"], row["gradiometer"]
        ratios = [f"{x:7.3g}" if x is not None else f"{'-':>7}" for x in (row["ratio"], row["ratio_h"])]
        lines.append(f"{row['label']:<13} {n['pos_rms_m']:11.4g} {g['pos_rms_m']:11.4g} {n['hpos_rms_m']:11.4g} {g['hpos_rms_m']:11.4g} {' '.join(ratios)}")
    s = report["s_star"]
    if s["status"] == "reached":
        what = f"s* = {s['value']:.3g} (between s = {s['bracket'][0]:g} and {s['bracket'][1]:g})"
    elif s["status"] == "below":
        what = f"only at s = 0 (s* < {s['bracket'][1]:g})"
    else:
        what = {"always": "at every scale", "never": "at no scale"}[s["status"]]
    lines.append(f"ratio >= {report['target']:g}: {what}")
    return "\n".join(lines)


def _plot(path: Path, report: dict) -> None:
    from matplotlib.figure import Figure

    names = report["estimators"]
    rows = [r for r in report["scales"] if r["scale"] > 0]
    s = [r["scale"] for r in rows]
    fig = Figure(figsize=(7.5, 4.8), layout="tight")
    ax = fig.subplots()
    ax.plot(s, [r["normal"]["pos_rms_m"] for r in rows], "o-", color="C0", label=f"{names['normal']} (normal gravity)")
    ax.plot(s, [r["gradiometer"]["pos_rms_m"] for r in rows], "s-", color="C1", label=f"{names['gradiometer']} (gradiometer gravity)")
    zero = [r for r in report["scales"] if r["scale"] == 0]
    if zero:
        ax.axhline(zero[0]["gradiometer"]["pos_rms_m"], color="C1", ls=":", label="gradiometer gravity, error-free gradiometer (s = 0)")
    normal_1 = next(r for r in report["scales"] if r["scale"] == 1.0)["normal"]["pos_rms_m"]
    ax.axhline(normal_1 / report["target"], color="k", ls="--", lw=1, label=f"target: normal / {report['target']:g}")
    for k, row in enumerate(report["groups"]):
        ax.plot([1.0], [row["gradiometer"]["pos_rms_m"]], "v^<"[k % 3], color=f"C{k + 2}", ls="none", label=f"{row['group']} alone (s = 1)")
    if report["s_star"]["value"] is not None:
        ax.axvline(report["s_star"]["value"], color="0.5", lw=1, label=f"s* = {report['s_star']['value']:.3g}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("scale s of every gradiometer error term")
    ax.set_ylabel("3-D position RMS [m]")
    ax.set_title(f"{report['scenario']}: {report['duration_s']:g} s, perfect IMU, {len(report['seeds'])} seed(s)", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    write_atomic(path, lambda fh: fig.savefig(fh, format="png", dpi=120))


def gradiometer_class_study(
    cfg,
    out_dir,
    *,
    scales: Sequence[float] = DEFAULT_SCALES,
    target: float = 5.0,
    seeds: int = 1,
    workers: int | None = None,
    scheduler: str | None = None,
) -> dict:
    """Run the study on a scenario and write ``gradiometer_class.json`` and ``gradiometer_class.png``.

    Parameters
    ----------
    cfg : aidnav.io.schema.ScenarioConfig
        A simulated scenario with ``sensors.gradiometer`` enabled and one EKF each with
        ``gravity = "normal"`` and ``gravity = "gradiometer"``.
    out_dir : str or Path
        Output folder (created): the two files and a results bundle per run in ``runs/``.
    scales : sequence of float
        Factors (>= 0) of every gradiometer error term; 1 is always run.
    target : float
        Ratio normal / gradiometer 3-D position RMS asked for (> 1).
    seeds : int
        Seeds per configuration (>= 1; module notes).
    workers : int, optional
        Worker processes of the local cluster (default: the CPU count).
    scheduler : str, optional
        Address of a running dask scheduler instead of a local cluster.

    Returns
    -------
    dict
        The content of ``gradiometer_class.json`` (module notes).

    Raises
    ------
    ConfigError
        Bad arguments or a scenario the study does not apply to (before anything runs).
    DataError
        A run failed (the JSON is written first, with the runs and their errors).
    """
    t0 = time.perf_counter()
    scales = _check_arguments(scales, target, seeds, workers)
    pair = _pair(cfg)
    base = cfg.scenario.seed
    seed_list = [base, *run_seeds(base, seeds)[1:]]
    configs = [(f"s={s:g}", {"scale": s}, {f: s for f in ERROR_FIELDS}) for s in scales]
    configs += [
        (group, {"group": group}, {f: float(f in fields) for f in ERROR_FIELDS}) for group, fields in ERROR_GROUPS.items()
    ]  # fmt: skip
    out = Path(out_dir).resolve()
    try:
        (out / "runs").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"out_dir: expected a writable folder, got {str(out)!r} ({exc.strerror})") from None
    tasks, meta = [], []
    for label, key, factors in configs:
        derived = derive_config(cfg, factors)
        for k, seed in enumerate(seed_list):
            run_dir = str(out / "runs" / f"{label.replace('=', '')}-{k}")
            tasks.append((derived.model_copy(update={"scenario": derived.scenario.model_copy(update={"seed": seed})}), run_dir, len(tasks), seed))
            meta.append({"label": label, **key})
    results, cluster = run_on_cluster(tasks, workers=workers, scheduler=scheduler, desc="gradiometer-class")
    results = sorted(results, key=lambda r: r["run"])
    runs = [{**m, "seed": r["seed"], "dir": r["dir"], "status": r["status"], "error": r["error"],
             "figures": {e: {k: f[k] for k in ("pos_rms_m", "hpos_rms_m")} for e, f in r["figures"].items()}}
            for m, r in zip(meta, results)]  # fmt: skip
    report: dict[str, Any] = {
        "scenario": cfg.scenario.name,
        "duration_s": float(cfg.scenario.duration_s),
        "target": float(target),
        "seeds": seed_list,
        "estimators": pair,
        "instrument": {f: getattr(cfg.sensors.gradiometer, f) for f in ERROR_FIELDS},
        "fixed_filter_blocks": _fixed_blocks(cfg, [pair["gradiometer"]]),
    }
    failed = [r for r in runs if r["status"] != "ok"]
    if failed:
        write_json_atomic(out / RESULT_FILE, {**report, "runs": runs, "cluster": cluster})
        raise DataError(f"{out / RESULT_FILE}: expected every run to succeed, got {len(failed)} failure(s) ({failed[0]['dir']}: {failed[0]['error']})")
    rows = []
    for label, key, _ in configs:
        rows.append({"label": label, **key, **_row([r for r in runs if r["label"] == label], pair)})
    report["scales"] = [r for r in rows if "scale" in r]
    report["groups"] = [r for r in rows if "group" in r]
    report["s_star"] = scale_at_ratio([r["scale"] for r in report["scales"]], [math.inf if r["ratio"] is None else r["ratio"] for r in report["scales"]], target)
    report.update(runs=runs, cluster=cluster, wall_s=time.perf_counter() - t0)
    write_json_atomic(out / RESULT_FILE, report)
    _plot(out / "gradiometer_class.png", report)
    return report
