"""Speed-up of ``aidnav montecarlo`` with 2 local dask workers against 1.

Run from the repository root::

    .venv/bin/python bench/montecarlo.py [--runs 8] [--duration 600]
        [--scenario scenarios/cruise-fixes.toml] [--workers 1 2] [--external 2] [--set KEY=VALUE ...]

The same study (same seeds) runs on a ``LocalCluster`` of each worker count, into a
temporary folder; with ``--external W`` also through a separately started ``dask scheduler``
with ``W`` single-threaded ``dask worker`` processes on 127.0.0.1 (the path a multi-machine
cluster takes). Prints one JSON object::

    {"scenario", "runs", "duration_s", "cpu_count", "load_before", "load_after",
     "workers": {"1": {"startup_s", "runs_s", "total_s", "cpu_s", "cpu_share", "runs_failed", "worker_peak_mb",
                       "worker_peak_growth_mb", "worker_memory"}, "2": {...}, "external-2": {...}},
     "speedup_runs": runs_s(1) / runs_s(2), "speedup_total": total_s(1) / total_s(2),
     "same_statistics": bool}

``runs_s`` is the wall time from submitting the runs to the last result, ``startup_s`` that
of starting the cluster, ``cpu_s`` the CPU time the runs took in their workers and
``cpu_share = cpu_s / (workers * runs_s)`` the fraction of its cores the study got (1 on an
idle machine); ``worker_memory`` gives per worker process its runs and its peak and resident
memory after its first and its last run [MB] (in the order of the run index), and
``worker_peak_growth_mb`` the largest growth of a worker's peak from its first run to its last
(about zero when a run's memory is bounded and a worker keeps nothing from run to run); ``load_*`` are the 1, 5 and 15 min load averages (``os.getloadavg``), since
other work on the machine takes cores away from the workers. ``same_statistics``
checks that the worker count did not change a single aggregated number.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from aidnav.studies.montecarlo import montecarlo_study
from aidnav.io.scenario import load_scenario


WORKER_ENV = {**os.environ, "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False"}
"""The workers' environment: dask's statistical profiler off (as on aidnav's local cluster)."""


@contextlib.contextmanager
def external_cluster(workers: int, folder: Path):
    """A ``dask scheduler`` and ``workers`` ``dask worker`` processes on 127.0.0.1; yields the address."""
    from dask.distributed import Client

    dask = Path(sys.executable).with_name("dask")
    sched_file = folder / "scheduler.json"
    procs = [subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file", str(sched_file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() or not sched_file.read_text().strip():
            if time.monotonic() > deadline or procs[0].poll() is not None:
                raise RuntimeError("dask scheduler did not start")
            time.sleep(0.2)
        time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        for _ in range(workers):
            procs.append(subprocess.Popen([str(dask), "worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--nworkers", "1", "--no-dashboard"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=WORKER_ENV))  # fmt: skip
        with Client(address) as client:
            client.wait_for_workers(workers, timeout=120)
        yield address
        with Client(address) as client:
            client.shutdown()
    finally:
        for p in reversed(procs):
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def worker_memory(table: list[dict]) -> dict:
    """Per worker: runs, peak and resident memory after its first and last run [MB]; the largest growth of a peak."""
    rows: dict[str, list] = {}
    for row in sorted(table, key=lambda r: r["run"]):
        rows.setdefault(row["worker"], []).append(row)
    memory = {
        w: {"runs": len(r), "peak_first_mb": r[0]["worker_peak_mb"], "peak_last_mb": r[-1]["worker_peak_mb"],
            "rss_first_mb": r[0]["worker_rss_mb"], "rss_last_mb": r[-1]["worker_rss_mb"]}
        for w, r in rows.items()
    }  # fmt: skip
    growth = max(m["peak_last_mb"] - m["peak_first_mb"] for m in memory.values())
    return {"worker_peak_growth_mb": growth, "worker_memory": memory}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(Path(__file__).resolve().parents[1] / "scenarios" / "cruise-fixes.toml"))
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--duration", type=float, default=600.0, help="scenario.duration_s of every run [s]")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--external", type=int, default=0, metavar="W", help="also through a dask scheduler with W workers on 127.0.0.1")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()

    overrides = [f"scenario.duration_s={args.duration}", *args.overrides]
    load_before = os.getloadavg()
    timings, stats = {}, {}
    with tempfile.TemporaryDirectory(prefix="aidnav-bench-mc-") as tmp:

        def study(name: str, w: int, **where) -> None:
            t0 = time.perf_counter()
            report = montecarlo_study(load_scenario(args.scenario, overrides), args.runs, Path(tmp) / name, **where)
            total = time.perf_counter() - t0
            cpu = sum(row["cpu_s"] for row in report["table"])
            timings[name] = {
                **{k: report["cluster"][k] for k in ("startup_s", "runs_s")},
                "total_s": total,
                "cpu_s": cpu,
                "cpu_share": cpu / (w * report["cluster"]["runs_s"]),
                "runs_failed": report["runs_failed"],
                "worker_peak_mb": max(row["worker_peak_mb"] for row in report["table"]),
                **worker_memory(report["table"]),
            }
            stats[name] = (report["statistics"], report["consistency"])

        for w in args.workers:
            study(str(w), w, workers=w)
        if args.external:
            with external_cluster(args.external, Path(tmp)) as address:
                study(f"external-{args.external}", args.external, scheduler=address)
    out = {
        "scenario": args.scenario,
        "runs": args.runs,
        "duration_s": args.duration,
        "cpu_count": os.cpu_count(),
        "load_before": load_before,
        "load_after": os.getloadavg(),
        "workers": timings,
        "same_statistics": all(v == next(iter(stats.values())) for v in stats.values()),
    }
    if "1" in timings and "2" in timings:
        out["speedup_runs"] = timings["1"]["runs_s"] / timings["2"]["runs_s"]
        out["speedup_total"] = timings["1"]["total_s"] / timings["2"]["total_s"]
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
