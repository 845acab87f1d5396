"""Monte Carlo runs of a scenario on dask.distributed: ``aidnav montecarlo``.

A Monte Carlo study runs one scenario ``N`` times, changing nothing but the seed, and
aggregates the summary figures of every estimator over the runs.

Seeds
-----
Run ``k`` (``k = 0 .. N-1``) uses the scenario seed
``SeedSequence(base_seed, spawn_key=(k,)).generate_state(2, uint32)`` joined into one
63-bit integer (:func:`run_seeds`): the seed of run ``k`` depends on the base seed and
``k`` only, not on ``N``, on the worker count or on the order in which the runs finish, and
the streams of different runs are independent (the same construction as
:meth:`numpy.random.SeedSequence.spawn`). The base seed is the scenario's
``scenario.seed`` unless given.

Execution
---------
Each run is ``run_scenario(vary(cfg, "scenario.seed=<s>"), DIR/runs/<k:04d>)``: the
configuration is derived and validated in the calling process (bad scenarios fail before any
worker starts) and shipped to a worker, which simulates,
estimates and writes the run's results bundle. Without a scheduler address a
``LocalCluster`` of single-threaded worker *processes* is started (numba and numpy hold the
GIL for most of a run, so threads would not scale); with one, the runs go to that cluster,
whose workers must see ``DIR`` and the aidnav package at the same paths. Results are
gathered as they complete (progress bar on stderr) and ordered by run index before any
statistic is computed, so the aggregates are bit for bit the same whatever the worker count.

Output ``DIR/montecarlo.json`` (written atomically)
---------------------------------------------------
``scenario, base_seed, runs_requested, runs_ok, runs_failed``;
``statistics.<estimator>.<metric>``: ``n, mean, std`` (sample, ``ddof = 1``; null for one
run), ``median, min, max, rms`` over the successful runs, for every numeric figure of the
run summaries (nested counts such as ``measurements.fix`` flattened with dots) except the
timing ``wall_s``, which is in ``timing.<estimator>`` (it varies from run to run of the
same seed); ``consistency.<estimator>``: the NEES of the navigation states per epoch over
the runs (:func:`aidnav.analysis.consistency.monte_carlo_consistency`: mean, chi-square band
of the run average, fraction of epochs inside it) and the NIS of all measurements of all
runs pooled (``sum NIS / sum dim``; for a consistent filter the innovations are white, so
``sum NIS ~ chi2(sum dim)`` and its band is exact), when the runs record them;
``timing.run``: wall and CPU time of whole runs in their worker [s];
``table``: one row per run (``run, seed, status, error, dir, wall_s, cpu_s, worker,
worker_peak_mb, worker_rss_mb`` and its figures; ``worker`` names the worker process
(``host:pid``), ``worker_peak_mb`` is its peak resident memory so far and ``worker_rss_mb`` its
resident memory after the run: both stay flat over a long study when a run's memory is
bounded and nothing is kept from run to run);
``failures``: the failed runs with their error (their bundle holds ``FAILED.json``);
``cluster``: scheduler (``"local"`` or its address), worker count, ``startup_s`` (cluster
start and connection) and ``runs_s`` (submission to the last result) wall times [s].
"""

from __future__ import annotations

import os
import resource
import secrets
import socket
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import psutil

from aidnav.analysis.consistency import chi2_band, monte_carlo_consistency
from aidnav.errors import ConfigError, DataError, field_error
from aidnav.io.results import write_json_atomic
from aidnav.io.scenario import vary
from aidnav.pipeline import run_scenario

__all__ = ["RESULT_FILE", "TIMING_METRICS", "aggregate", "montecarlo_study", "run_on_cluster", "run_one", "run_seeds"]

RESULT_FILE = "montecarlo.json"
"""Name of the aggregate file inside the output folder."""

TIMING_METRICS = ("wall_s",)
"""Summary figures that measure the computer, not the navigation: aggregated apart."""

_CONSTANT_METRICS = ("nees_dof",)
"""Numeric summary entries that describe the estimator rather than the run."""

CONNECT_TIMEOUT_S = 60
"""How long to wait for a scheduler to answer and for its first worker [s]."""

BAND_PROBABILITY = 0.95
"""Probability of the chi-square bands."""


def run_seeds(base_seed: int, runs: int) -> list[int]:
    """Scenario seeds of runs ``0 .. runs-1`` derived from ``base_seed`` (see the module notes).

    Parameters
    ----------
    base_seed : int
        Root seed (>= 0).
    runs : int
        Number of runs (>= 1).

    Returns
    -------
    list of int
        One seed in ``[0, 2**63)`` per run; seed ``k`` does not depend on ``runs``.
    """
    if not (isinstance(base_seed, (int, np.integer)) and not isinstance(base_seed, bool) and base_seed >= 0):
        raise field_error("base_seed", "an integer >= 0", base_seed)
    if not (isinstance(runs, (int, np.integer)) and not isinstance(runs, bool) and runs >= 1):
        raise field_error("runs", "an integer >= 1", runs)
    seeds = []
    for k in range(int(runs)):
        hi, lo = np.random.SeedSequence(int(base_seed), spawn_key=(k,)).generate_state(2, np.uint32)
        seeds.append(((int(hi) << 32) | int(lo)) >> 1)
    return seeds


def _run_figures(summary: dict) -> dict[str, dict[str, float]]:
    """Numeric figures per estimator of one ``summary.json`` (nested tables flattened with dots)."""

    def flat(prefix: str, table: dict, out: dict) -> dict:
        for key, value in table.items():
            name = f"{prefix}{key}"
            if isinstance(value, dict):
                flat(f"{name}.", value, out)
            elif isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
                out[name] = float(value)
        return out

    return {est: {k: v for k, v in flat("", figs, {}).items() if k not in _CONSTANT_METRICS} for est, figs in summary["runs"].items()}


def _consistency_inputs(run_dir: Path, summary: dict) -> dict[str, dict]:
    """Per-epoch NEES and pooled NIS sums of each estimator of one run, from its arrays."""
    out = {}
    for est, figs in summary["runs"].items():
        path = run_dir / "arrays" / f"{est}.npz"
        if "nees_dof" not in figs or not path.exists():
            continue
        with np.load(path) as z:
            entry: dict[str, Any] = {"nees_dof": int(figs["nees_dof"])}
            if "nees" in z.files:
                entry["nees"] = np.asarray(z["nees"], dtype=float)
            if "nis" in z.files and "innov_dim" in z.files:
                entry["nis_sum"] = float(np.sum(z["nis"]))
                entry["nis_dim"] = int(np.sum(z["innov_dim"]))
        out[est] = entry
    return out


def run_one(cfg, run_dir: str, run: int, seed: int) -> dict:
    """One Monte Carlo run (the task a dask worker executes).

    Parameters
    ----------
    cfg : ScenarioConfig
        Resolved scenario with ``scenario.seed = seed``.
    run_dir : str
        Results folder of the run (absolute; seen by the worker).
    run, seed : int
        Run index and its seed (echoed in the result).

    Returns
    -------
    dict
        ``run, seed, dir, status`` (``"ok"`` or ``"failed"``), ``error`` (``"Type: message"``
        or None), ``figures`` (per estimator), ``consistency`` (per-epoch NEES and NIS sums
        of the filters). A failing run is returned, not raised, so that one bad draw does
        not cancel the study; its bundle holds ``FAILED.json`` with the traceback.
    """
    result: dict[str, Any] = {"run": run, "seed": seed, "dir": run_dir, "status": "ok", "error": None, "figures": {}, "consistency": {}}
    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        summary = run_scenario(cfg, Path(run_dir), report=False)
        result["figures"] = _run_figures(summary)
        result["consistency"] = _consistency_inputs(Path(run_dir), summary)
    except Exception as exc:  # reported in the table and in FAILED.json, never dropped
        result.update(status="failed", error=f"{type(exc).__name__}: {exc}")
    result["run_wall_s"] = time.perf_counter() - wall0
    result["run_cpu_s"] = time.process_time() - cpu0
    result["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    result["worker_peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    result["worker_rss_mb"] = psutil.Process().memory_info().rss / 2**20
    return result


def _stats(x: np.ndarray) -> dict[str, float | int | None]:
    return {
        "n": int(x.size),
        "mean": float(np.mean(x)),
        "std": float(np.std(x, ddof=1)) if x.size >= 2 else None,
        "median": float(np.median(x)),
        "min": float(np.min(x)),
        "max": float(np.max(x)),
        "rms": float(np.sqrt(np.mean(np.square(x)))),
    }


def _consistency(ok: list[dict]) -> dict[str, dict]:
    out: dict[str, dict] = {}
    estimators = sorted({est for r in ok for est in r["consistency"]})
    for est in estimators:
        entries = [r["consistency"][est] for r in ok if est in r["consistency"]]
        report: dict[str, Any] = {"runs": len(entries), "probability": BAND_PROBABILITY}
        series = [e["nees"] for e in entries if "nees" in e]
        if series and len(series) == len(entries) and len({len(s) for s in series}) == 1 and len(series[0]):
            report["nees"] = monte_carlo_consistency(np.vstack(series), entries[0]["nees_dof"], BAND_PROBABILITY).as_dict()
        elif series:
            report["nees"] = {"skipped": f"expected one NEES series of equal length per run, got lengths {sorted({len(s) for s in series})}"}
        dims = [e["nis_dim"] for e in entries if "nis_dim" in e]
        if dims and sum(dims) > 0:
            total_dim = int(sum(dims))
            mean = float(sum(e["nis_sum"] for e in entries if "nis_dim" in e) / total_dim)
            lo, hi = chi2_band(1, total_dim, BAND_PROBABILITY)
            report["nis"] = {"dof_total": total_dim, "mean_per_dof": mean, "band": [lo, hi], "mean_inside": bool(lo <= mean <= hi)}
        out[est] = report
    return out


def aggregate(results: Sequence[dict]) -> dict:
    """Statistics over the successful runs of a list of :func:`run_one` results.

    The results are ordered by run index first, so the statistics do not depend on the
    order in which the runs completed.

    Returns
    -------
    dict
        ``runs_ok, runs_failed, statistics, timing, consistency, table, failures`` (see the
        module notes).
    """
    results = sorted(results, key=lambda r: r["run"])
    ok = [r for r in results if r["status"] == "ok"]
    statistics: dict[str, dict] = {}
    timing: dict[str, dict] = {}
    for est in sorted({est for r in ok for est in r["figures"]}):
        metrics = sorted({m for r in ok for m in r["figures"].get(est, {})})
        for m in metrics:
            x = np.array([r["figures"][est][m] for r in ok if m in r["figures"].get(est, {})])
            (timing if m in TIMING_METRICS else statistics).setdefault(est, {})[m] = _stats(x)
    timed = [r for r in results if "run_wall_s" in r]
    if timed:
        timing["run"] = {m: _stats(np.array([r[f"run_{m}"] for r in timed])) for m in ("wall_s", "cpu_s")}
    table = [
        {"run": r["run"], "seed": r["seed"], "status": r["status"], "error": r["error"], "dir": r["dir"],
         "wall_s": r.get("run_wall_s"), "cpu_s": r.get("run_cpu_s"), "worker": r.get("worker"), "worker_peak_mb": r.get("worker_peak_mb"),
         "worker_rss_mb": r.get("worker_rss_mb"), "figures": r["figures"]}
        for r in results
    ]  # fmt: skip
    failures = [{"run": r["run"], "seed": r["seed"], "error": r["error"], "dir": r["dir"]} for r in results if r["status"] != "ok"]
    return {
        "runs_ok": len(ok),
        "runs_failed": len(failures),
        "statistics": statistics,
        "timing": timing,
        "consistency": _consistency(ok),
        "table": table,
        "failures": failures,
    }


def _gather(futures: dict, desc: str) -> list[dict]:
    """Results of the run futures as they complete, with a progress bar ``desc`` on stderr.

    ``futures`` maps each future to its ``(run, seed, dir)``; each is taken out of it and
    released once its result is here (held, each finished task and its result would stay on
    its worker until the study ends). A task that raises instead of
    returning (its worker died, the result could not be sent back) becomes a failed run.
    """
    from dask.distributed import as_completed
    from tqdm import tqdm

    results = []
    failed = 0
    with tqdm(total=len(futures), desc=desc, unit="run", file=sys.stderr, dynamic_ncols=True, disable=not sys.stderr.isatty()) as bar:
        for fut in as_completed(list(futures)):
            run, seed, run_dir = futures.pop(fut)
            try:
                res = fut.result()
            except Exception as exc:
                res = {"run": run, "seed": seed, "dir": run_dir, "status": "failed", "error": f"{type(exc).__name__}: {exc}", "figures": {}, "consistency": {}}
            fut.release()
            results.append(res)
            failed += res["status"] != "ok"
            bar.set_postfix(failed=failed, refresh=False)
            bar.update(1)
    return results


def run_on_cluster(
    tasks: Sequence[tuple[Any, str, int, int]], workers: int | None = None, scheduler: str | None = None, desc: str = "montecarlo"
) -> tuple[list[dict], dict]:
    """Run :func:`run_one` for every ``(cfg, run_dir, run, seed)`` of ``tasks`` on dask.distributed.

    Parameters
    ----------
    tasks : sequence of tuple
        The arguments of :func:`run_one`, one tuple per run (``run`` unique).
    workers : int, optional
        Worker processes of the local cluster (default: the CPU count). Ignored with
        ``scheduler``.
    scheduler : str, optional
        Address of a running dask scheduler; default: a ``LocalCluster`` of single-threaded
        worker processes, started and stopped here.
    desc : str
        Label of the progress bar on stderr.

    Returns
    -------
    results : list of dict
        The :func:`run_one` results, in the order they completed.
    cluster : dict
        ``scheduler`` (``"local"`` or its address), ``workers``, ``startup_s`` (cluster start
        and connection) and ``runs_s`` (submission to the last result) [s].

    Raises
    ------
    ConfigError
        The scheduler does not answer, or has no worker, within :data:`CONNECT_TIMEOUT_S`.
    """
    import dask
    from dask.distributed import Client, LocalCluster

    study = secrets.token_hex(4)  # task keys unique to this study on a shared scheduler
    t0 = time.perf_counter()
    if scheduler is None:
        n_workers = workers or os.cpu_count() or 1
        # the scheduler always serves HTTP; without an address it takes 8787 and warns when that
        # is taken: a free port on the loopback interface instead. The workers' statistical
        # profiler is off: its history of sampled call stacks grows with the study's wall time
        with dask.config.set({"distributed.worker.profile.enabled": False}):
            cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address="127.0.0.1:0")
        client = Client(cluster)
        where = {"scheduler": "local", "workers": n_workers}
    else:
        cluster = None
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"scheduler: expected the address of a running dask scheduler, got {scheduler!r} ({exc})") from None
        where = {"scheduler": scheduler, "workers": 0}
    try:
        try:
            client.wait_for_workers(1 if cluster is None else n_workers, timeout=CONNECT_TIMEOUT_S)
        except TimeoutError:
            raise ConfigError(f"scheduler: expected a cluster with workers, got none after {CONNECT_TIMEOUT_S} s at {scheduler!r}") from None
        where["workers"] = len(client.nthreads())
        t1 = time.perf_counter()
        futures = {
            client.submit(run_one, cfg, d, k, s, key=f"aidnav-{study}-run-{k:04d}", pure=False): (k, s, d) for cfg, d, k, s in tasks
        }
        results = _gather(futures, desc)
        t2 = time.perf_counter()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return results, {**where, "startup_s": t1 - t0, "runs_s": t2 - t1}


def montecarlo_study(
    cfg,
    runs: int,
    out_dir,
    workers: int | None = None,
    scheduler: str | None = None,
    base_seed: int | None = None,
) -> dict:
    """``aidnav montecarlo``: run a scenario ``runs`` times on dask.distributed and aggregate.

    Parameters
    ----------
    cfg : aidnav.io.schema.ScenarioConfig
        The scenario; run ``k`` is ``vary(cfg, "scenario.seed=<seed k>")``.
    runs : int
        Number of runs (>= 1).
    out_dir : str or Path
        Output folder: ``montecarlo.json`` and ``runs/<k:04d>/`` (one results bundle per run).
    workers : int, optional
        Worker processes of the local cluster (default: the CPU count). Ignored with
        ``scheduler``.
    scheduler : str, optional
        Address of a running dask scheduler (``tcp://host:port``); default: a
        ``LocalCluster`` started and stopped here.
    base_seed : int, optional
        Root of the run seeds (default: the scenario's ``scenario.seed``).

    Returns
    -------
    dict
        The content of ``montecarlo.json``.

    Raises
    ------
    ConfigError
        Bad run count or worker count (before anything runs).
    DataError
        Every run failed (``montecarlo.json`` is written first, with the errors).
    """
    if not (isinstance(runs, int) and not isinstance(runs, bool) and runs >= 1):
        raise field_error("runs", "an integer >= 1", runs)
    if workers is not None and not (isinstance(workers, int) and not isinstance(workers, bool) and workers >= 1):
        raise field_error("workers", "an integer >= 1", workers)
    seed0 = cfg.scenario.seed if base_seed is None else base_seed
    seeds = run_seeds(seed0, runs)
    out = Path(out_dir).resolve()
    try:
        (out / "runs").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"out_dir: expected a writable folder, got {str(out)!r} ({exc.strerror})") from None
    configs = [vary(cfg, f"scenario.seed={s}") for s in seeds]
    run_dirs = [str(out / "runs" / f"{k:04d}") for k in range(runs)]

    results, cluster = run_on_cluster(list(zip(configs, run_dirs, range(runs), seeds)), workers=workers, scheduler=scheduler)

    source = cfg._source
    report = {
        "scenario": cfg.scenario.name,
        "scenario_path": None if source is None or source.path is None else str(source.path),
        "overrides": [] if source is None else list(source.overrides),
        "base_seed": int(seed0),
        "seed_rule": "SeedSequence(base_seed, spawn_key=(k,)).generate_state(2, uint32) joined, >> 1",
        "runs_requested": runs,
        **aggregate(results),
        "cluster": cluster,
    }
    write_json_atomic(out / RESULT_FILE, report)
    if report["runs_ok"] == 0:
        first = report["failures"][0]
        raise DataError(f"{out / RESULT_FILE}: expected at least one successful run, got {runs} failures (run {first['run']}: {first['error']})")
    return report
