"""Monte Carlo consistency of the EKFs of a scenario: NEES and NIS against chi-square bands.

Run from the repository root::

    .venv/bin/python bench/ekf_consistency.py --seeds 50 [--scenario scenarios/cruise-fixes.toml]
        [--workers 2] [--set KEY=VALUE ...]

Every seed simulates new sensor errors (IMU, gradiometer, baro, fixes) and a new initial
navigation error over the same trajectory, and runs every ``ekf`` estimator of the scenario.
The gravity field is the same for every seed unless the scenario draws it
(``--set gravity.draw.correlation_length_m=1e5``: a new field per seed, needed for the
filters that model the anomaly as a random process, ``ekf-normal-gravity``). Prints one JSON object::

    {"scenario", "seeds", "wall_s",
     "estimators": {name: {"nees": report, "nis": {aid: report}}}}

with ``report`` the :class:`aidnav.analysis.consistency.ConsistencyReport` fields: the mean
over seeds and epochs, the 95 % band of a ``seeds``-run average of chi-square(dof) values,
whether the mean is inside and the fraction of epochs whose seed average is inside. NEES is
that of the nine navigation states at the output epochs (``output.decimate_hz``); NIS that
of every fix (3 dof) and baro sample (1 dof).
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from aidnav.analysis.consistency import monte_carlo_consistency
from aidnav.estimation.aids import AID_CODES
from aidnav.io.scenario import load_scenario
from aidnav.pipeline import build_truth, rngs, run_ekf_estimator, simulate_sensors

_TRUTH = {}


def one_seed(scenario: str, overrides: tuple[str, ...], seed: int) -> dict:
    """NEES and NIS arrays of every EKF of the scenario for one seed."""
    cfg = load_scenario(scenario, [*overrides, f"scenario.seed={seed}"])
    key = seed if cfg.gravity.draw is not None else None  # without [gravity.draw] the truth does not depend on the seed
    if key not in _TRUTH:
        _TRUTH.clear()
        _TRUTH[key] = build_truth(cfg)
    truth = _TRUTH[key]
    data = simulate_sensors(cfg, truth)
    z_init = rngs(seed)["init"].standard_normal(9)
    out = {}
    for name, est in cfg.estimators.items():
        if est.kind != "ekf":
            continue
        arrays, figures, _ = run_ekf_estimator(est, cfg, truth, data, z_init)
        out[name] = {
            "nees": arrays["nees"],
            "nis": {kind: arrays["nis"][arrays["innov_aid"] == code] for kind, code in AID_CODES.items()},
            "pos_rms_m": figures["pos_rms_m"],
        }
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="scenarios/cruise-fixes.toml")
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--first-seed", type=int, default=1)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    overrides = tuple(args.set)
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        runs = list(pool.map(one_seed, [args.scenario] * len(seeds), [overrides] * len(seeds), seeds))
    result = {"scenario": str(Path(args.scenario)), "overrides": list(overrides), "seeds": len(seeds), "estimators": {}}
    for name in runs[0]:
        nees = np.array([r[name]["nees"] for r in runs])
        nis = {}
        for kind, dof in (("fixes", 3), ("baro", 1)):
            values = [r[name]["nis"][kind] for r in runs]
            if len(values[0]) and all(len(v) == len(values[0]) for v in values):
                nis[kind] = monte_carlo_consistency(np.array(values), dof).as_dict()
        result["estimators"][name] = {
            "nees": monte_carlo_consistency(nees, 9).as_dict(),
            "nis": nis,
            "pos_rms_m_mean": float(np.mean([r[name]["pos_rms_m"] for r in runs])),
        }
    result["wall_s"] = time.perf_counter() - t0
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
