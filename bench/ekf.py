"""Benchmark of the closed-loop EKF (aidnav.estimation.ekf) on one hour of 100 Hz IMU data.

Run from the repository root::

    .venv/bin/python bench/ekf.py --case pyins33
    .venv/bin/python bench/ekf.py --case cruise-gradiometer

Cases
-----
``pyins33``
    The work pyins 1.0.1 does in 670 s on this machine: 1 h of 100 Hz navigation-grade IMU
    data, 33 states (position, velocity, attitude, accelerometer and gyro bias, full 3x3
    scale/misalignment matrix of each triad), 0.1 s covariance step, 1 Hz position fixes
    (cruise-fixes trajectory, the true gravity field in the mechanization as in a pyins
    simulation, so that the 33 states are the complete error model; no baro). Targets: 15 s, 1 GB.
``cruise-gradiometer``
    ``scenarios/cruise-gradiometer.toml`` with all its states (ekf-gradiometer: 48, with
    gravity-error and gradiometer-bias states; ekf-normal-gravity: 43). Target: 20 s each.

Prints one JSON object: ``wall_s`` (the slowest estimator of the case: the filter only, after
a short warm-up run that loads the compiled kernels), ``wall_by_estimator_s``, ``states``,
``measurements``, ``simulate_s`` (truth and sensor simulation, not part of ``wall_s``),
``peak_mb`` (peak resident set size of the process, ``ru_maxrss``, simulation included), the
position RMS of each estimator against the truth, and ``breakdown_s``: per estimator the wall time
of the filter's parts (``aidnav.estimation.ekf.TIMING_PARTS``: ``mechanization``, the INS with its
compensation; ``phi_qd``, ``F, G, Qc`` and their discretisation; ``covariance``, the propagation of
``P`` and the nodes' records; ``updates``, gate, update and closed-loop reset) and ``other``, the
rest of ``wall_by_estimator_s`` (set-up, results, scoring).
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import numpy as np

from aidnav.io.scenario import load_scenario
from aidnav.pipeline import build_truth, rngs, run_ekf_estimator, simulate_sensors

PYINS33_STATES = '["pos", "vel", "att", "accel_bias", "gyro_bias", "accel_scale", "gyro_scale", "accel_misalignment", "gyro_misalignment"]'

CASES = {
    "pyins33": (
        "scenarios/cruise-fixes.toml",
        [
            "sensors.fixes.interval_s=1",
            "sensors.baro.enabled=false",
            "sensors.gradiometer.enabled=false",
            f'estimators={{ekf33 = {{ kind = "ekf", gravity = "truth", aids = ["fixes"], states = {PYINS33_STATES}, covariance_step_s = 0.1 }}}}',
        ],
    ),
    "cruise-gradiometer": ("scenarios/cruise-gradiometer.toml", []),
}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", choices=sorted(CASES), required=True)
    args = parser.parse_args(argv)
    scenario, overrides = CASES[args.case]

    warm = load_scenario(scenario, [*overrides, "scenario.duration_s=20"])
    warm_truth = build_truth(warm)
    warm_data = simulate_sensors(warm, warm_truth)
    for est in warm.estimators.values():
        run_ekf_estimator(est, warm, warm_truth, warm_data, np.zeros(9))

    cfg = load_scenario(scenario, overrides)
    t0 = time.perf_counter()
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    simulate_s = time.perf_counter() - t0
    z_init = rngs(cfg.scenario.seed)["init"].standard_normal(9)
    wall, states, pos_rms, meas, breakdown = {}, {}, {}, {}, {}
    for name, est in cfg.estimators.items():
        t1 = time.perf_counter()
        _, figures, run = run_ekf_estimator(est, cfg, truth, data, z_init)
        wall[name] = time.perf_counter() - t1
        breakdown[name] = {**run.result.timing_s, "other": wall[name] - sum(run.result.timing_s.values())}
        states[name] = len(figures["states"])
        pos_rms[name] = figures["pos_rms_m"]
        meas[name] = figures["measurements"]
    print(
        json.dumps(
            {
                "case": args.case,
                "wall_s": max(wall.values()),
                "wall_by_estimator_s": wall,
                "states": states,
                "imu_samples": len(data.imu),
                "measurements": meas,
                "simulate_s": simulate_s,
                "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
                "pos_rms_m": pos_rms,
                "breakdown_s": breakdown,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
