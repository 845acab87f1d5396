"""Benchmark: ECEF strapdown mechanization of 1 h of 100 Hz IMU data.

Run from the repository root::

    .venv/bin/python bench/mechanization.py

Prints one JSON object:

``jit_s``
    First call on a short record (numba compilation, or loading it from the cache).
``wall_s``
    Median of three whole-record mechanizations (truth gravity: the normal field plus the 72
    point masses of ``scenarios/free-inertial.toml``) after the warm-up; ``wall_runs_s``
    lists the three.
``wall_gradiometer_s``
    One whole-record mechanization with gravitation integrated from 10 Hz stabilised
    gradiometer data.
``peak_mb``
    Peak resident set size of the process (``ru_maxrss``, includes the truth data).
``traced_peak_mb``
    Peak of the memory traced by :mod:`tracemalloc` during one mechanization (the arrays it
    allocates; numba's internal scratch is not traced).
``h_err_1h_m``, ``horiz_err_max_m``
    Final height error and largest horizontal error against the truth (noise-free data).
"""

from __future__ import annotations

import json
import resource
import statistics
import time
import tracemalloc

import numpy as np

from aidnav import frames
from aidnav.ins import FieldGravity, GradiometerGravity, mechanize
from aidnav.io.scenario import load_scenario
from aidnav.pipeline import build_truth, simulate_sensors
from aidnav.records import ImuSamples, Trajectory

SCENARIO = "scenarios/free-inertial.toml"
"""The default scenario: 1 h at 100 Hz, turns and climbs, 72 buried point masses."""


def scenario():
    """Truth field, truth motion at the IMU instants, ideal IMU and 10 Hz stabilised gradients."""
    cfg = load_scenario(SCENARIO, ["sensors.imu.preset=perfect", "sensors.gradiometer.preset=perfect"])
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    return truth.field, data.truth_at_imu, data.imu, data.gradiometer, cfg.sensors.imu.rate_hz


def first(tr: Trajectory) -> Trajectory:
    return Trajectory(tr.t_s[:1], tr.r_e[:1], tr.v_e[:1], tr.C_eb[:1])


def main() -> None:
    t0 = time.perf_counter()
    field, motion, imu, grads, rate_hz = scenario()
    build_s = time.perf_counter() - t0
    initial = first(motion)
    gravity = FieldGravity(field)
    gamma0 = field.gravitation(initial.r_e)[0]

    short = ImuSamples(imu.t_s[:100], imu.f_b[:100], imu.omega_ib_b[:100])
    t0 = time.perf_counter()
    mechanize(short, initial, gravity)
    mechanize(short, initial, GradiometerGravity(grads, gamma0))
    jit_s = time.perf_counter() - t0

    runs = []
    for _ in range(3):
        t0 = time.perf_counter()
        nav = mechanize(imu, initial, gravity)
        runs.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    mechanize(imu, initial, GradiometerGravity(grads, gamma0))
    wall_gradiometer_s = time.perf_counter() - t0

    tracemalloc.start()
    mechanize(imu, initial, gravity)
    traced_peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()

    lat, lon, _ = frames.ecef_to_geodetic(motion.r_e)
    ned = np.einsum("nji,nj->ni", frames.C_en(lat, lon), nav.r_e - motion.r_e)
    print(
        json.dumps(
            {
                "samples": len(imu),
                "rate_hz": rate_hz,
                "build_truth_s": round(build_s, 3),
                "jit_s": round(jit_s, 3),
                "wall_s": round(statistics.median(runs), 3),
                "wall_runs_s": [round(r, 3) for r in runs],
                "wall_gradiometer_s": round(wall_gradiometer_s, 3),
                "peak_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
                "traced_peak_mb": round(traced_peak / 2**20, 1),
                "h_err_1h_m": float(-ned[-1, 2]),
                "horiz_err_max_m": float(np.linalg.norm(ned[:, :2], axis=1).max()),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
