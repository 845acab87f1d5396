"""Memory and time of the RTS smoother's record on one EKF of ``scenarios/cruise-gradiometer.toml``.

Run from the repository root::

    .venv/bin/python bench/rts.py [--hours 1] [--estimator ekf-gradiometer] [--save smoothed.npz]

The EKF (48 states, 0.1 s nodes, 1 Hz baro) runs with ``store_smoothing=True``; the record's
size is the sum of its arrays. Prints one JSON object: ``record_mb``, ``record_gb_per_h``,
``dense_gb_per_h`` (``2 N n^2`` floats: every node's covariance and transition), ``nodes``,
``states``, ``filter_s``, ``rts_s`` and ``peak_mb`` (``ru_maxrss``, simulation included).
``--save`` writes the smoothed ``r_e, v_e, P_nav, sigma, estimate`` for comparison with
another checkout.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import resource
import time

import numpy as np

from aidnav.estimation.rts import rts_smooth
from aidnav.io.scenario import load_scenario
from aidnav.pipeline import build_truth, rngs, run_ekf_estimator, simulate_sensors


def record_bytes(rec) -> int:
    if hasattr(rec, "nbytes"):
        return int(rec.nbytes)
    return sum(getattr(rec, f.name).nbytes for f in dataclasses.fields(rec))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--estimator", default="ekf-gradiometer")
    ap.add_argument("--save", default=None)
    args = ap.parse_args()
    cfg = load_scenario("scenarios/cruise-gradiometer.toml", [f"scenario.duration_s={3600.0 * args.hours}"])
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    est = cfg.estimators[args.estimator]
    z_init = rngs(cfg.scenario.seed)["init"].standard_normal(9)
    t0 = time.perf_counter()
    _, _, run = run_ekf_estimator(est, cfg, truth, data, z_init, store_smoothing=True)
    t1 = time.perf_counter()
    res = run.result
    smooth = rts_smooth(res)
    t2 = time.perf_counter()
    N, n = res.smoothing.x.shape
    size = record_bytes(res.smoothing)
    if args.save:
        tr = smooth.trajectory
        np.savez(args.save, r_e=tr.r_e, v_e=tr.v_e, P_nav=smooth.P_nav, sigma=smooth.sigma, estimate=smooth.estimate)
    print(
        json.dumps(
            {
                "hours": args.hours,
                "estimator": args.estimator,
                "nodes": N,
                "states": n,
                "record_mb": size / 2**20,
                "record_gb_per_h": size / 1e9 / args.hours,
                "dense_gb_per_h": 2 * N * n * n * 8 / 1e9 / args.hours,
                "filter_s": t1 - t0,
                "rts_s": t2 - t1,
                "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
