"""Speed-up of ``aidnav montecarlo`` with 2 local dask workers against 1.

Run from the repository root::

    .venv/bin/python bench/montecarlo.py [--runs 8] [--duration 600]
        [--scenario scenarios/cruise-fixes.toml] [--workers 1 2] [--set KEY=VALUE ...]

The same study (same seeds) runs on a ``LocalCluster`` of each worker count, into a
temporary folder. Prints one JSON object::

    {"scenario", "runs", "duration_s", "cpu_count", "load_before", "load_after",
     "workers": {"1": {"startup_s", "runs_s", "total_s", "cpu_s", "cpu_share", "runs_failed"}, "2": {...}},
     "speedup_runs": runs_s(1) / runs_s(2), "speedup_total": total_s(1) / total_s(2),
     "same_statistics": bool}

``runs_s`` is the wall time from submitting the runs to the last result, ``startup_s`` that
of starting the cluster, ``cpu_s`` the CPU time the runs took in their workers and
``cpu_share = cpu_s / (workers * runs_s)`` the fraction of its cores the study got (1 on an
idle machine); ``load_*`` are the 1, 5 and 15 min load averages (``os.getloadavg``), since
other work on the machine takes cores away from the workers. ``same_statistics``
checks that the worker count did not change a single aggregated number.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from aidnav.analysis.montecarlo import montecarlo_command


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(Path(__file__).resolve().parents[1] / "scenarios" / "cruise-fixes.toml"))
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--duration", type=float, default=600.0, help="scenario.duration_s of every run [s]")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()

    overrides = [f"scenario.duration_s={args.duration}", *args.overrides]
    load_before = os.getloadavg()
    timings, stats = {}, {}
    with tempfile.TemporaryDirectory(prefix="aidnav-bench-mc-") as tmp:
        for w in args.workers:
            t0 = time.perf_counter()
            report = montecarlo_command(args.scenario, args.runs, Path(tmp) / f"w{w}", workers=w, overrides=overrides)
            total = time.perf_counter() - t0
            cpu = sum(row["cpu_s"] for row in report["table"])
            timings[str(w)] = {
                **{k: report["cluster"][k] for k in ("startup_s", "runs_s")},
                "total_s": total,
                "cpu_s": cpu,
                "cpu_share": cpu / (w * report["cluster"]["runs_s"]),
                "runs_failed": report["runs_failed"],
            }
            stats[w] = (report["statistics"], report["consistency"])
    out = {
        "scenario": args.scenario,
        "runs": args.runs,
        "duration_s": args.duration,
        "cpu_count": os.cpu_count(),
        "load_before": load_before,
        "load_after": os.getloadavg(),
        "workers": timings,
        "same_statistics": all(v == stats[args.workers[0]] for v in stats.values()),
    }
    if "1" in timings and "2" in timings:
        out["speedup_runs"] = timings["1"]["runs_s"] / timings["2"]["runs_s"]
        out["speedup_total"] = timings["1"]["total_s"] / timings["2"]["total_s"]
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
