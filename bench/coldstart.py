"""Cold start of ``aidnav run``: seconds from process start to the first IMU sample.

Run from the repository root::

    .venv/bin/python bench/coldstart.py [--scenario scenarios/free-inertial.toml] [--duration 60] [--repeat 3]

Each run is a fresh ``python -m aidnav.cli run`` process; its first strapdown step (the first
call of :func:`aidnav.ins._kernel.propagate`) is timed against the wall clock read just before
the process was started. A first process runs with an empty numba cache (``NUMBA_CACHE_DIR``
set to a new temporary folder: every kernel is compiled and written there), the later ones with
the cache it left. ``cpu_to_first_imu_s`` is the CPU time of the process until then (the
wall time on an idle machine; on a loaded one the wall time is longer). Prints one JSON object::

    {"scenario", "duration_s", "first": {"to_first_imu_s", "cpu_to_first_imu_s", "total_s"},
     "cached": {"to_first_imu_s": [...], "cpu_to_first_imu_s": [...], "total_s": [...], "median_to_first_imu_s"},
     "load_before", "load_after"}
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CHILD = """
import sys, time
import aidnav.ins._kernel as kernel
from aidnav.cli import main
compiled = kernel.propagate
def first_call(*args):
    print("FIRST_IMU", time.time(), time.process_time(), flush=True)
    kernel.propagate = compiled
    return compiled(*args)
kernel.propagate = first_call
main(sys.argv[1:])
"""


def one_run(scenario: str, duration: float, cache_dir: str, out: str) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    cmd = [sys.executable, "-c", CHILD, "run", scenario, "--out", out, "--set", f"scenario.duration_s={duration}"]
    t0 = time.time()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    total = time.time() - t0
    first, cpu = next(map(float, line.split()[1:]) for line in proc.stdout.splitlines() if line.startswith("FIRST_IMU"))
    return {"to_first_imu_s": first - t0, "cpu_to_first_imu_s": cpu, "total_s": total}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(Path(__file__).resolve().parents[1] / "scenarios" / "free-inertial.toml"))
    ap.add_argument("--duration", type=float, default=60.0, help="scenario.duration_s [s]")
    ap.add_argument("--repeat", type=int, default=3, help="cached runs after the first")
    args = ap.parse_args()
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="aidnav-bench-cold-") as tmp:
        cache = str(Path(tmp) / "numba-cache")
        first = one_run(args.scenario, args.duration, cache, str(Path(tmp) / "out0"))
        cached = [one_run(args.scenario, args.duration, cache, str(Path(tmp) / f"out{i + 1}")) for i in range(args.repeat)]
    print(
        json.dumps(
            {
                "scenario": args.scenario,
                "duration_s": args.duration,
                "first": first,
                "cached": {
                    "to_first_imu_s": [c["to_first_imu_s"] for c in cached],
                    "cpu_to_first_imu_s": [c["cpu_to_first_imu_s"] for c in cached],
                    "total_s": [c["total_s"] for c in cached],
                    "median_to_first_imu_s": statistics.median(c["to_first_imu_s"] for c in cached),
                },
                "load_before": load_before,
                "load_after": os.getloadavg(),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
