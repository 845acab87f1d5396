"""Long missions: wall time and memory of ``aidnav run`` on 1, 6 and 24 h of an EKF with fixes.

Run from the repository root::

    .venv/bin/python bench/long.py [--hours 1 6 24] [--set KEY=VALUE ...] [--out DIR]

Each duration is a fresh ``aidnav run`` process (report included) of the ``pyins33`` case of
``bench/ekf.py``: the cruise-fixes trajectory (beyond its hour the aircraft flies straight on),
100 Hz navigation-grade IMU, 33 states, 0.1 s covariance step, a position fix every second,
arrays saved at ``output.decimate_hz``. Flown straight on, the aircraft heads south and
reaches the South Pole after about 18 h: a day needs ``--set trajectory.path=geodesic`` (a
rhumb-line path is refused within 0.1 deg of a pole). A thread in the process samples its resident memory
(``/proc/self/statm``) every 0.5 s. Prints one JSON object, per duration: ``wall_s``,
``peak_mb`` (``ru_maxrss``), ``rss_mb_at`` (the peak of the resident memory by 10 %, 20 %, ... 100 % of
the run's wall time), ``rss_mb_now`` (the resident memory sampled last before each of those
instants: flat while a streaming filter runs), ``report`` (whether ``report.html`` was
written), ``arrays_mb`` (the size of the bundle's arrays) and ``status``; and
``load_before``/``load_after`` (``os.getloadavg``). The bundles are written to ``--out DIR``
(``DIR/<hours>h``, kept) or to a temporary folder removed afterwards.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ekf import CASES  # noqa: E402  (the pyins33 configuration)

CHILD = """
import json, os, resource, sys, threading, time
from aidnav.cli import main
page = os.sysconf("SC_PAGE_SIZE")
samples = []
def sample():
    while True:
        with open("/proc/self/statm") as f:
            samples.append((time.perf_counter(), int(f.read().split()[1]) * page / 2**20))
        time.sleep(0.5)
threading.Thread(target=sample, daemon=True).start()
t0 = time.perf_counter()
code = main(sys.argv[1:])
wall = time.perf_counter() - t0
fractions = [i / 10 for i in range(1, 11)]
at = [max([m for t, m in samples if t - t0 <= f * wall] or [0.0]) for f in fractions]
now = [([m for t, m in samples if t - t0 <= f * wall] or [0.0])[-1] for f in fractions]
print("LONG", json.dumps({"code": code, "wall_s": wall, "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, "rss_mb_at": at, "rss_mb_now": now}))
"""


def one(hours: float, overrides: list[str], out: Path) -> dict:
    scenario, base = CASES["pyins33"]
    sets = [f"scenario.duration_s={3600.0 * hours}", *base, *overrides]
    cmd = [sys.executable, "-c", CHILD, "run", scenario, "--out", str(out)]
    for s in sets:
        cmd += ["--set", s]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    line = next((ln for ln in proc.stdout.splitlines() if ln.startswith("LONG ")), None)
    if proc.returncode != 0 or line is None:
        return {"status": "failed", "error": proc.stderr.strip().splitlines()[-1:] or [f"exit {proc.returncode}"]}
    res = json.loads(line[5:])
    arrays_mb = sum(f.stat().st_size for f in (out / "arrays").glob("*.npz")) / 2**20
    return {"status": "ok", **res, "report": (out / "report.html").exists(), "arrays_mb": arrays_mb}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, nargs="+", default=[1.0, 6.0, 24.0])
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--out", type=Path, help="keep the bundles here (DIR/<hours>h)")
    args = ap.parse_args()
    load_before = os.getloadavg()
    runs = {}
    with tempfile.TemporaryDirectory(prefix="aidnav-bench-long-") as tmp:
        for h in args.hours:
            t0 = time.perf_counter()
            runs[f"{h:g}h"] = one(h, args.overrides, (args.out or Path(tmp)) / f"{h:g}h")
            runs[f"{h:g}h"]["process_s"] = time.perf_counter() - t0
    print(json.dumps({"case": "pyins33", "runs": runs, "load_before": load_before, "load_after": os.getloadavg()}, indent=2))


if __name__ == "__main__":
    main()
