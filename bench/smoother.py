"""Benchmark of the factor-graph smoother: ``python bench/smoother.py --hours 1``.

A navigation-grade IMU at 100 Hz on the free-inertial scenario's track (repeated for more
than one hour), baro at 1 Hz, fixes at the start and the end only, the free INS (normal
field) as the initial trajectory, nodes every ``--node-interval`` s, field mode with the true
field, all node covariances.

Initial trajectory (``--init``): ``ins+baro`` (default) stands in for the EKF with baro and
the start fix: the INS with its height and vertical velocity reset to the baro's every 10 s
(horizontal channels free); ``ins`` is the raw free INS, whose vertical channel is tens of km
off after an hour with a navigation-grade IMU and diverges without bound after that (from
there the Gauss-Newton loop needs many more iterations, or fails beyond a few hours).

Prints one JSON line: the breakdown ``preintegration_s``, ``build_s``, ``optimize_s`` (the
Gauss-Newton loop), ``covariance_s`` (all node covariances; split into
``covariance_marginals_s``, ``covariance_products_s``), ``wall_s``
(the :func:`aidnav.estimation.smoother.smooth` call), ``peak_mb`` (peak resident memory during
that call, Linux ``clear_refs``; ``process_peak_mb`` includes the data simulation) and the
problem size. Targets (1 s nodes): ``peak_mb`` <= 1024 for 1 h, and a ``wall_s`` linear in the
record's length (10 h at most 11 times the 1 h).
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aidnav import frames  # noqa: E402
from aidnav.estimation.smoother import ImuNoise, SmootherParams, StatePrior, smooth  # noqa: E402
from aidnav.ins import Strapdown, make_gravity_source, mechanize  # noqa: E402
from aidnav.io.scenario import load_scenario  # noqa: E402
from aidnav.pipeline import build_truth, initial_state, simulate_sensors  # noqa: E402
from aidnav.records import PositionFixes, Trajectory  # noqa: E402

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "free-inertial.toml"


def _segments_for(hours: float) -> list[str]:
    """``--set`` overrides that repeat a level/turn pattern for missions longer than the scenario."""
    if hours <= 1.0:
        return []
    n = int(np.ceil(hours * 3600.0 / 1000.0))
    seg = ", ".join(
        '{ kind = "level", duration_s = 814.0 }, { kind = "turn", heading_change_deg = 180.0, bank_deg = 25.0 }' for _ in range(n)
    )
    return [f"trajectory.segments=[{seg}]"]


def _baro_reset_ins(imu, initial: Trajectory, baro, gravity, every_s: float = 10.0) -> Trajectory:
    """Free INS whose height and vertical velocity are reset to the baro's every ``every_s``:
    a crude stand-in for the EKF's output (horizontal channels free, vertical channel bounded)."""
    sd = Strapdown(imu, gravity)
    state = sd.initial_state(initial)
    h_baro = np.interp(imu.t_s, baro.t_s, baro.h_m)
    hdot = np.gradient(h_baro, imu.t_s)
    step = max(1, int(round(every_s / float(np.median(np.diff(imu.t_s))))))
    parts = [initial]
    for k_end in [*range(step, len(imu) - 1, step), len(imu) - 1]:
        parts.append(sd.propagate(state, k_end).trajectory)
        lat, lon, _ = frames.ecef_to_geodetic(state.r_e[None])
        up = -frames.C_en(lat, lon)[0, :, 2]
        state.r_e = frames.geodetic_to_ecef(lat, lon, h_baro[k_end : k_end + 1])[0]
        state.v_e = state.v_e + up * (hdot[k_end] - up @ state.v_e)
        sd.refresh_gravity(state)
    cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
    return Trajectory(cat("t_s"), cat("r_e"), cat("v_e"), cat("C_eb"))


def _status_mb(field: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return float(line.split()[1]) / 1024.0
    raise KeyError(field)


def _reset_peak_rss() -> float | None:
    """Reset the process's peak RSS (Linux) and return the current RSS [MB]; None where unsupported."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return _status_mb("VmRSS")
    except OSError:
        return None


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--node-interval", type=float, default=1.0)
    ap.add_argument("--init", choices=("ins+baro", "ins"), default="ins+baro")
    args = ap.parse_args(argv)
    duration = args.hours * 3600.0
    overrides = [f"scenario.duration_s={duration}", "sensors.imu.preset=navigation-grade", "sensors.baro.enabled=true",
                 "sensors.baro.bias_sigma_m=2.0", "sensors.baro.noise_m=0.1", "sensors.gradiometer.enabled=false",
                 "estimators.ins-gradiometer.gravity=normal"]  # fmt: skip
    cfg = load_scenario(SCENARIO, overrides + _segments_for(args.hours))
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    ref = data.truth_at_imu
    fixes = PositionFixes(ref.t_s[[0, -1]], ref.r_e[[0, -1]], np.full((2, 3), 0.5))
    start = StatePrior(float(ref.t_s[0]), ref.r_e[0], np.full(3, 0.5), ref.v_e[0], np.full(3, 0.01), ref.C_eb[0], np.full(3, 2e-5))
    if args.init == "ins+baro":
        ins = _baro_reset_ins(data.imu, initial_state(ref), data.baro, make_gravity_source("normal"))
    else:
        ins = mechanize(data.imu, initial_state(ref), make_gravity_source("normal"))
    rss_before = _reset_peak_rss()
    prm = SmootherParams(ImuNoise.from_imu_params(cfg.sensors.imu.spec), [start], node_interval_s=args.node_interval,
                         gravity_field=truth.field, baro_bias_sigma_m=2.0)  # fmt: skip
    t0 = time.perf_counter()
    res = smooth(data.imu, ins, fixes, data.baro, params=prm)
    wall = time.perf_counter() - t0
    out = {
        "hours": args.hours,
        "node_interval_s": args.node_interval,
        "imu_samples": len(data.imu),
        "nodes": len(res.trajectory),
        "iterations": res.iterations,
        **{k: round(v, 3) for k, v in res.timings_s.items()},
        "wall_s": round(wall, 3),
        "init": args.init,
        "peak_mb": round(_status_mb("VmHWM") if rss_before is not None else float("nan"), 1),
        "rss_before_mb": round(rss_before, 1) if rss_before is not None else None,
        "process_peak_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
    }
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
