"""Benchmark: read and run a recorded scenario of 2 h at 200 Hz (1.44 M IMU rows).

Run from the repository root::

    .venv/bin/python bench/long_record.py [--hours H] [--rate HZ]

It writes, in a temporary folder, an IMU CSV log of a vehicle at rest (specific force against
normal gravity, the Earth rate, white noise; columns ``t_s, ax_mps2, ... , gz_radps``), 1 Hz
fixes of its position (aidnav CSV) and a scenario reading them with a given attitude, then
reads the log and runs the scenario's EKF. Prints one JSON object:

``rows``, ``file_mb``
    IMU rows and the size of the log.
``read_s``
    :func:`aidnav.io.readers.read_imu_log` of the whole log.
``read_traced_peak_mb``
    Peak of the memory traced by :mod:`tracemalloc` during that read.
``load_s``
    :func:`aidnav.pipeline.load_recorded` (read, clock checks, initial state).
``run_s``
    :func:`aidnav.pipeline.run_scenario` end to end (read, EKF, results bundle; no report).
``peak_rss_mb``
    Peak resident set size of the process (``ru_maxrss``).
``horiz_err_max_m``
    Largest horizontal error of the EKF against the fixes' true position (a check that it ran).
"""

from __future__ import annotations

import argparse
import json
import resource
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from aidnav import earth, frames
from aidnav.gravity import NormalField, gravity
from aidnav.io.export import write_sensor_csv
from aidnav.io.readers import ImuLogSpec, read_imu_log
from aidnav.pipeline import load_recorded
from aidnav.io.scenario import load_scenario
from aidnav.pipeline import run_scenario
from aidnav.records import PositionFixes

LAT, LON, H = np.radians(40.0), np.radians(-105.2), 1600.0

SCENARIO = """
[scenario]
name = "long-record"
duration_s = {duration}
seed = 1

[data.imu]
file = "imu.csv"
format = "imu-log"
time_column = "t_s"
accel_columns = ["ax_mps2", "ay_mps2", "az_mps2"]
gyro_columns = ["gx_radps", "gy_radps", "gz_radps"]

[data.fixes]
file = "fixes.csv"
format = "aidnav-csv"

[data.initial]
source = "attitude"
rpy_deg = [0.0, 0.0, 0.0]
sigma_att_deg = [0.1, 0.1, 1.0]

[sensors.imu]
preset = "tactical-grade"
rate_hz = {rate}

[gravity]
normal = true

[estimators.ekf]
kind = "ekf"
gravity = "normal"
aids = ["fixes"]
covariance_step_s = 1.0

[output]
decimate_hz = 0.1
"""


def write_inputs(folder: Path, hours: float, rate_hz: float) -> int:
    """The IMU log, the fixes and the scenario of a vehicle at rest, levelled, heading north."""
    rng = np.random.default_rng(1)
    n = int(round(hours * 3600.0 * rate_hz)) + 1
    t = 1.75e9 + np.arange(n) / rate_hz
    r_e = frames.geodetic_to_ecef(np.array([LAT]), np.array([LON]), np.array([H]))[0]
    C_ne = frames.C_en(np.array([LAT]), np.array([LON]))[0].T
    g_n = C_ne @ gravity(NormalField(), r_e[None])[0] + C_ne @ np.cross(earth.OMEGA_IE_E, np.cross(earth.OMEGA_IE_E, r_e))
    f_b = -g_n  # at rest, level, heading north: body = NED; centripetal acceleration in the plumb line
    w_b = C_ne @ earth.OMEGA_IE_E
    with (folder / "imu.csv").open("w") as fh:
        fh.write("t_s,ax_mps2,ay_mps2,az_mps2,gx_radps,gy_radps,gz_radps\n")
        for a in range(0, n, 200_000):
            b = min(n, a + 200_000)
            block = np.column_stack([t[a:b], f_b + 1e-3 * rng.standard_normal((b - a, 3)), w_b + 1e-5 * rng.standard_normal((b - a, 3))])
            np.savetxt(fh, block, delimiter=",", fmt=["%.4f"] + ["%.7e"] * 6)
    tf = t[:: int(rate_hz)]
    write_sensor_csv(folder / "fixes.csv", PositionFixes(tf, np.tile(r_e, (len(tf), 1)), np.full((len(tf), 3), 0.5)))
    (folder / "scenario.toml").write_text(SCENARIO.format(duration=hours * 3600.0 + 10.0, rate=rate_hz))
    return n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hours", type=float, default=2.0)
    ap.add_argument("--rate", type=float, default=200.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        rows = write_inputs(folder, args.hours, args.rate)
        spec = ImuLogSpec("t_s", ("ax_mps2", "ay_mps2", "az_mps2"), ("gx_radps", "gy_radps", "gz_radps"))
        tracemalloc.start()
        t0 = time.perf_counter()
        imu, _ = read_imu_log(folder / "imu.csv", spec)
        read_s = time.perf_counter() - t0
        traced_peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        del imu
        cfg = load_scenario(folder / "scenario.toml")
        t0 = time.perf_counter()
        load_recorded(cfg)
        load_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        run_scenario(cfg, folder / "out", report=False)
        run_s = time.perf_counter() - t0
        with np.load(folder / "out" / "arrays" / "ekf.npz") as z:
            r_hat = z["r_e"]
        r_true = frames.geodetic_to_ecef(np.array([LAT]), np.array([LON]), np.array([H]))[0]
        e_n = (frames.C_en(np.array([LAT]), np.array([LON]))[0].T @ (r_hat - r_true).T).T
        print(json.dumps({
            "rows": rows,
            "file_mb": round((folder / "imu.csv").stat().st_size / 1e6, 1),
            "read_s": round(read_s, 2),
            "read_traced_peak_mb": round(traced_peak / 1e6, 1),
            "load_s": round(load_s, 2),
            "run_s": round(run_s, 2),
            "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
            "horiz_err_max_m": round(float(np.hypot(e_n[:, 0], e_n[:, 1]).max()), 3),
        }))  # fmt: skip


if __name__ == "__main__":
    main()
