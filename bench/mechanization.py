"""Benchmark: ECEF strapdown mechanization of 1 h of 100 Hz IMU data.

Run from the repository root::

    .venv/bin/python bench/mechanization.py

Prints one JSON object:

``jit_s``
    First call on a short record (numba compilation, or loading it from the cache).
``wall_s``
    Median of three whole-record mechanizations (truth gravity: normal field plus point
    masses) after the warm-up; ``wall_runs_s`` lists the three.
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
from aidnav.gravity import NormalField, PointMasses
from aidnav.ins import FieldGravity, GradiometerGravity, mechanize
from aidnav.records import ImuSamples, Trajectory
from aidnav.sensors.ideal import ideal_gradients, ideal_imu
from aidnav.truth import Climb, Level, Start, Turn, build_profile
from aidnav.units import DEG

DURATION_S = 3600.0
RATE_HZ = 100.0
GRADIOMETER_DECIMATION = 10  # 10 Hz


def scenario():
    """1 h cruise at 250 m/s, 3000 m, with banked turns and climbs, over three point masses."""
    start = Start(lat_rad=48.08 * DEG, lon_rad=11.64 * DEG, h_m=3000.0, heading_rad=90.0 * DEG, speed_mps=250.0)
    segments = (
        Level(300.0),
        Turn(heading_change_rad=180.0 * DEG, bank_rad=25.0 * DEG),
        Climb(duration_s=300.0, rate_mps=5.0),
        Level(600.0),
        Turn(heading_change_rad=-90.0 * DEG, bank_rad=30.0 * DEG),
        Climb(duration_s=200.0, rate_mps=-5.0),
        Level(600.0),
        Turn(heading_change_rad=270.0 * DEG, bank_rad=20.0 * DEG),
        Level(3600.0),
    )
    profile = build_profile(start, segments)
    lat, lon, _ = profile.geodetic(np.array([100.0, 900.0, 2000.0]))
    field = NormalField() + PointMasses(lat, lon, np.full(3, -5000.0), np.array([3e14, -2e14, 2.5e14]))
    t = np.arange(int(round(DURATION_S * RATE_HZ)) + 1) / RATE_HZ
    motion = profile.motion(t)
    grads = ideal_gradients(profile.motion(t[::GRADIOMETER_DECIMATION]), field, "stabilised")
    return field, motion, ideal_imu(motion, field), grads


def first(tr: Trajectory) -> Trajectory:
    return Trajectory(tr.t_s[:1], tr.r_e[:1], tr.v_e[:1], tr.C_eb[:1])


def main() -> None:
    t0 = time.perf_counter()
    field, motion, imu, grads = scenario()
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
                "rate_hz": RATE_HZ,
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
