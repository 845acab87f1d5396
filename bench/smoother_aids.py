"""Cost of the land-vehicle aid factors of the factor-graph smoother on ``scenarios/ground-vehicle.toml``.

Run from the repository root::

    .venv/bin/python bench/smoother_aids.py [--repeat 20] [--mounting-sigma-deg 1.0]

The aids of the scenario's detector and vehicle (ZUPT, ZARU, NHC, odometer; the fixes' GNSS
velocity when simulated) are put on the nodes of a 1 s smoother at the truth, and their
linear factors are rebuilt ``--repeat`` times, as each Gauss-Newton iteration does. Prints
one JSON object: ``nodes``, ``factors`` (rows blocks of each aid), ``build_ms`` (one rebuild
of all the aids' factors), ``us_per_factor`` (that over the factors), ``add_ms`` (putting
them into a gtsam ``GaussianFactorGraph``) and ``us_per_factor_add``. ``--mounting-sigma-deg``
adds the mounting variable (the NHC factors then take its key; with a lever arm, four keys).
"""

from __future__ import annotations

import argparse
import json
import time

import gtsam
import numpy as np

from aidnav.estimation.smoother import _State, node_indices
from aidnav.estimation.smoother_aids import NodeAids
from aidnav.io.scenario import load_scenario
from aidnav.pipeline import build_truth, simulate_sensors, vehicle_aids


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--mounting-sigma-deg", type=float, default=None)
    ap.add_argument("--set", action="append", default=[], help="scenario overrides, e.g. estimators.ekf.nhc.lever_arm_b_m=[-1,0,0.3]")
    args = ap.parse_args()
    cfg = load_scenario("scenarios/ground-vehicle.toml", ['estimators.ekf.aids=["fixes", "zupt", "zaru", "nhc", "odometer"]', *args.set])
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    aids, _ = vehicle_aids(cfg.estimators["ekf"], data)
    ref = data.truth_at_imu
    nodes = node_indices(ref.t_s, 1.0, np.zeros(0))
    n = len(nodes)
    keys = {s: np.array([getattr(gtsam.symbol_shorthand, s)(k) for k in range(n)], dtype=np.int64) for s in ("X", "V", "B")}
    sigma = None if args.mounting_sigma_deg is None else np.radians(args.mounting_sigma_deg)
    node_aids = NodeAids(aids, data.imu, ref.t_s[nodes], keys, 0.02, mounting_sigma=sigma)
    state = _State(ref.r_e[nodes], ref.v_e[nodes], ref.C_eb[nodes], np.zeros((n, 6)), np.zeros((n - 1, 3)), None)
    accel = np.gradient(state.v, ref.t_s[nodes], axis=0)
    linear = node_aids.linear(state, accel)
    factors = sum(len(x.b) for x in linear) + len(node_aids.nonlinear())
    t0 = time.perf_counter()
    for _ in range(args.repeat):
        linear = node_aids.linear(state, accel)
    build = (time.perf_counter() - t0) / args.repeat
    t0 = time.perf_counter()
    for _ in range(args.repeat):
        gfg = gtsam.GaussianFactorGraph()
        for x in linear:
            x.add_to(gfg)
    add = (time.perf_counter() - t0) / args.repeat
    print(json.dumps({
        "nodes": n, "factors": factors, "mounting": node_aids.has_mounting,
        "by_aid": {a.name: len(node_aids.epochs[a.name][0]) for a in aids},
        "build_ms": 1e3 * build, "us_per_factor": 1e6 * build / factors,
        "add_ms": 1e3 * add, "us_per_factor_add": 1e6 * add / factors,
    }))  # fmt: skip


if __name__ == "__main__":
    main()
