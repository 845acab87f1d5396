"""The only place that knows the order of the stages.

config -> truth (trajectory + gravity field) -> sensors (ideal outputs -> error models)
-> estimators -> analysis -> results bundle.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aidnav import frames
from aidnav.analysis.consistency import nees
from aidnav.analysis.metrics import error_summary, nav_errors
from aidnav.gravity import FieldSum, NormalField, PointMasses, Prisms
from aidnav.ins import make_gravity_source, mechanize
from aidnav.io.export import write_sensor_csvs
from aidnav.io.results import ResultsBundle
from aidnav.report import write_report
from aidnav.io.scenario import scenario_to_dict
from aidnav.records import BaroSamples, GradiometerSamples, ImuSamples, Motion, PositionFixes, Trajectory
from aidnav.sensors.baro import corrupt_baro
from aidnav.sensors.clock import sample_times
from aidnav.sensors.fixes import simulate_fixes
from aidnav.sensors.gradiometer import corrupt_gradients
from aidnav.sensors.ideal import ideal_baro, ideal_gradients, ideal_imu
from aidnav.sensors.imu import corrupt_imu, imu_params
from aidnav.truth import Accelerate, Climb, Level, Start, Turn, build_profile
from aidnav.units import DEG

STREAMS = ("clock", "imu", "gradiometer", "baro", "fixes", "init")
"""Random streams, one per stage, spawned in this order from the scenario seed.

New stages are appended, so adding one never changes the numbers of the others. ``init``
draws the standard-normal vector that scales every EKF's initial navigation error (the
same draw for every estimator of a run, so that they start from comparable errors).
"""


@dataclass(frozen=True)
class Truth:
    """The simulated world: the vehicle's motion and the true gravitation field."""

    profile: object
    field: object


@dataclass(frozen=True)
class SensorData:
    """What the instruments delivered (time-tagged by their clocks), their realised errors,
    and the truth at the IMU's tagged times for scoring the estimates."""

    imu: ImuSamples
    gradiometer: GradiometerSamples | None
    baro: BaroSamples | None
    fixes: PositionFixes | None
    truth_at_imu: Motion
    errors: dict


def rngs(seed: int) -> dict[str, np.random.Generator]:
    """One independent generator per stage of :data:`STREAMS`."""
    children = np.random.SeedSequence(seed).spawn(len(STREAMS))
    return {name: np.random.default_rng(child) for name, child in zip(STREAMS, children)}


def build_field(gravity_cfg):
    """The true gravitation field: WGS84 normal field plus the configured anomalies."""
    parts = [NormalField()] if gravity_cfg.normal else []
    masses = [a for a in gravity_cfg.anomalies if a.kind == "point_mass"]
    prisms = [a for a in gravity_cfg.anomalies if a.kind == "prism"]
    if masses:
        parts.append(
            PointMasses(
                np.array([m.lat_deg for m in masses]) * DEG,
                np.array([m.lon_deg for m in masses]) * DEG,
                -np.array([m.depth_m for m in masses]),
                np.array([m.mass_kg for m in masses]),
            )
        )
    if prisms:
        bounds = np.array(
            [[-p.size_east_m / 2, p.size_east_m / 2, -p.size_north_m / 2, p.size_north_m / 2, -p.depth_bottom_m, -p.depth_top_m] for p in prisms]
        )
        parts.append(
            Prisms(
                np.array([p.lat_deg for p in prisms]) * DEG,
                np.array([p.lon_deg for p in prisms]) * DEG,
                bounds,
                np.array([p.density_kg_m3 for p in prisms]),
            )
        )
    return FieldSum(*parts)


def build_profile_from_config(traj_cfg):
    """Truth trajectory profile from the ``[trajectory]`` section (degrees -> radians)."""
    s = traj_cfg.start
    start = Start(s.lat_deg * DEG, s.lon_deg * DEG, s.h_m, s.heading_deg * DEG, s.speed_mps)
    makers = {
        "level": lambda g: Level(g.duration_s),
        "turn": lambda g: Turn(g.heading_change_deg * DEG, g.bank_deg * DEG, g.transition_s),
        "climb": lambda g: Climb(g.duration_s, g.rate_mps, g.transition_s),
        "accelerate": lambda g: Accelerate(g.duration_s, g.speed_change_mps),
    }
    return build_profile(start, [makers[g.kind](g) for g in traj_cfg.segments])


def build_truth(cfg) -> Truth:
    """Stage 1: the simulated world."""
    return Truth(build_profile_from_config(cfg.trajectory), build_field(cfg.gravity))


def _sampled(truth: Truth, clock_cfg, rate_hz: float, duration_s: float, rng) -> tuple[np.ndarray, Motion]:
    """Tagged sample times of one sensor and the truth at its true sampling instants."""
    times = sample_times(0.0, duration_s, rate_hz, clock_cfg, rng)
    return times.t_tag_s, truth.profile.motion(times.t_true_s)


def simulate_sensors(cfg, truth: Truth) -> SensorData:
    """Stage 2: ideal instrument outputs at the true sampling instants, tagged with the
    sensors' clock times, then corrupted by their error models.

    Each sensor draws from its own stream of :data:`STREAMS`; the clock stream draws the
    IMU's, then the gradiometer's, then the barometer's sample instants.
    """
    rng = rngs(cfg.scenario.seed)
    s = cfg.sensors
    duration = cfg.scenario.duration_s
    t_imu, motion = _sampled(truth, s.clock, s.imu.rate_hz, duration, rng["clock"])
    ideal = ideal_imu(motion, truth.field)
    imu, imu_errors = corrupt_imu(ImuSamples(t_imu, ideal.f_b, ideal.omega_ib_b), imu_params(s.imu), rng["imu"])
    errors = {"imu": imu_errors}
    truth_at_imu = truth.profile.motion(t_imu) if s.clock.enabled else motion
    gradiometer = baro = fixes = None
    if s.gradiometer.enabled:
        t_g, motion_g = _sampled(truth, s.clock, s.gradiometer.rate_hz, duration, rng["clock"])
        ideal_g = ideal_gradients(motion_g, truth.field, s.gradiometer.mounting)
        omega_im_m = None
        if s.gradiometer.mounting == "body":  # the Laplace condition of a body-fixed unit uses the gyros
            omega_im_m = np.column_stack([np.interp(t_g, imu.t_s, imu.omega_ib_b[:, j]) for j in range(3)]) @ ideal_g.C_bm
        gradiometer, errors["gradiometer"] = corrupt_gradients(
            GradiometerSamples(t_g, ideal_g.G_m, ideal_g.mounting, ideal_g.C_bm, ideal_g.C_im), s.gradiometer, rng["gradiometer"], omega_im_m
        )
    if s.baro.enabled:
        t_b, motion_b = _sampled(truth, s.clock, s.baro.rate_hz, duration, rng["clock"])
        baro, errors["baro"] = corrupt_baro(BaroSamples(t_b, ideal_baro(motion_b).h_m), s.baro, rng["baro"])
    if s.fixes.enabled:
        fixes, errors["fix_outliers"] = simulate_fixes(truth_at_imu, s.fixes, rng["fixes"])
    return SensorData(imu, gradiometer, baro, fixes, truth_at_imu, errors)


def initial_state(motion: Motion) -> Trajectory:
    """The known initial navigation state: the truth at the first IMU instant."""
    return Trajectory(motion.t_s[:1], motion.r_e[:1], motion.v_e[:1], motion.C_eb[:1])


def gravity_source(est_cfg, truth: Truth, data: SensorData, r0_e: np.ndarray | None = None):
    """The INS gravity model an estimator asked for.

    ``truth`` is the true field; ``normal`` the WGS84 normal field; ``gradiometer``
    integrates the measured gradients from the gravitation known at the start point
    ``r0_e`` (the INS's initial position; the true one by default).
    """
    r0 = data.truth_at_imu.r_e[:1] if r0_e is None else np.reshape(r0_e, (1, 3))
    gamma0_e = truth.field.gravitation(r0)[0] if est_cfg.gravity == "gradiometer" else None
    return make_gravity_source(est_cfg.gravity, field=truth.field, samples=data.gradiometer, gamma0_e=gamma0_e, rule=est_cfg.gradient_rule)


def decimate(n: int, rate_hz: float, t_s: np.ndarray) -> np.ndarray:
    """Indices of about ``rate_hz`` samples per second, always including the last one."""
    step = max(1, int(round(1.0 / (rate_hz * np.median(np.diff(t_s)))))) if n > 1 else 1
    idx = np.arange(0, n, step)
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)


def _ned(r_e: np.ndarray) -> np.ndarray:
    """``C_en`` (n, 3, 3) at the positions ``r_e`` (n, 3)."""
    lat, lon, _ = frames.ecef_to_geodetic(r_e)
    return frames.C_en(lat, lon)


def perturbed_initial(ref: Motion, P_nav: np.ndarray, z: np.ndarray) -> Trajectory:
    """The truth at the first IMU instant with a navigation error drawn from ``P_nav``.

    ``(dr, dv, psi) = sqrt(P_nav) z`` (symmetric square root, so zero variances stay zero),
    ``r_hat = r + dr``, ``v_hat = v + dv``, ``C_hat_eb = Exp(-psi) C_eb`` (the error
    convention ``C_hat = (I - [psi x]) C`` of :mod:`aidnav.estimation.error_model`).
    """
    w, V = np.linalg.eigh(0.5 * (P_nav + P_nav.T))
    d = V @ (np.sqrt(np.maximum(w, 0.0)) * (V.T @ z))
    C = frames.rotvec_to_dcm(-d[6:9])[0] @ ref.C_eb[0]
    return Trajectory(ref.t_s[:1], ref.r_e[:1] + d[0:3], ref.v_e[:1] + d[3:6], C[None])


MAX_REPORTED_REJECTIONS = 100
"""Rejected measurements listed one by one in ``summary.json`` (all are in the arrays)."""


def _trajectory_arrays(est: Trajectory, err, idx: np.ndarray) -> dict[str, np.ndarray]:
    """The saved arrays every estimator shares: the estimate and its errors at the indices ``idx``."""
    return dict(
        t_s=est.t_s[idx], r_e=est.r_e[idx], v_e=est.v_e[idx], C_eb=est.C_eb[idx],
        dr_n_m=err.dr_n_m[idx], dv_n_mps=err.dv_n_mps[idx], dh_m=err.dh_m[idx], psi_n_rad=err.psi_n_rad[idx],
    )  # fmt: skip


def run_ins_estimator(est_cfg, truth: Truth, data: SensorData, idx: np.ndarray) -> tuple[dict, dict]:
    """Free inertial navigation; returns (arrays, summary figures)."""
    ref = data.truth_at_imu
    t0 = time.perf_counter()
    est = mechanize(data.imu, initial_state(ref), gravity_source(est_cfg, truth, data))
    wall = time.perf_counter() - t0
    err = nav_errors(est, ref)
    return _trajectory_arrays(est, err, idx), {**error_summary(err), "wall_s": wall}


def run_ekf_estimator(est_cfg, cfg, truth: Truth, data: SensorData, z_init: np.ndarray) -> tuple[dict, dict]:
    """The error-state EKF of one ``[estimators.<name>]`` table; returns (arrays, summary figures).

    Aids whose sensor is disabled are skipped. The filter starts from the truth perturbed
    by :func:`perturbed_initial` and is scored against the truth at its covariance nodes:
    errors, NEES of the nine navigation states (``dr, dv, psi`` in ECEF) and the NIS of
    every measurement.
    """
    from aidnav.estimation.ekf import run_ekf, settings_from_config
    from aidnav.estimation.measurements import AID_CODES

    use_baro = "baro" in est_cfg.aids and data.baro is not None
    use_fixes = "fixes" in est_cfg.aids and data.fixes is not None
    settings = settings_from_config(est_cfg, cfg.sensors, baro=use_baro)
    ref = data.truth_at_imu
    initial = perturbed_initial(ref, settings.initial_covariance[:9, :9], est_cfg.initial_error_scale * z_init)
    t0 = time.perf_counter()
    res = run_ekf(
        data.imu, initial, gravity_source(est_cfg, truth, data, initial.r_e[0]), settings,
        fixes=data.fixes if use_fixes else None, baro=data.baro if use_baro else None, gradiometer=data.gradiometer,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    est = res.trajectory
    k = res.k
    ref_n = Trajectory(ref.t_s[k], ref.r_e[k], ref.v_e[k], ref.C_eb[k])
    err = nav_errors(est, ref_n)
    psi_e = -frames.dcm_to_rotvec(est.C_eb @ np.swapaxes(ref_n.C_eb, 1, 2))
    e_nav = np.hstack([est.r_e - ref_n.r_e, est.v_e - ref_n.v_e, psi_e])
    nees_k = nees(e_nav, res.P_nav)
    C_en = _ned(ref_n.r_e)

    def sigma_ned(block: slice) -> np.ndarray:
        P_n = np.swapaxes(C_en, 1, 2) @ res.P_nav[:, block, block] @ C_en
        return np.sqrt(np.maximum(np.einsum("nii->ni", P_n), 0.0))

    sig_r, sig_v, sig_psi = sigma_ned(slice(0, 3)), sigma_ned(slice(3, 6)), sigma_ned(slice(6, 9))
    idx = decimate(len(est), cfg.output.decimate_hz, est.t_s)
    inn = res.innovations
    arrays = dict(
        **_trajectory_arrays(est, err, idx),
        sigma_r_n_m=sig_r[idx], sigma_h_m=sig_r[idx, 2], sigma_v_n_mps=sig_v[idx], sigma_psi_n_rad=sig_psi[idx],
        x_hat=res.estimate[idx], sigma_x=res.sigma[idx], nees=nees_k[idx],
        innov_t_s=inn.t_s, innov_aid=inn.aid, innov_dim=inn.dim, innovation=inn.innovation,
        innov_sigma=inn.sigma, nis=inn.nis, nis_threshold=inn.threshold, accepted=inn.accepted,
    )  # fmt: skip
    names = {code: kind for kind, code in AID_CODES.items()}
    rejected = np.flatnonzero(~inn.accepted)
    figures = {
        **error_summary(err),
        "wall_s": wall,
        "nees_mean": float(nees_k.mean()),
        "nees_dof": 9,
        "nis_mean": float(inn.nis.mean()) if len(inn.nis) else 0.0,
        "measurements": {kind: int(np.sum(inn.aid == code)) for kind, code in AID_CODES.items()},
        "rejected": {kind: int(np.sum(~inn.accepted & (inn.aid == code))) for kind, code in AID_CODES.items()},
        "rejected_list": [
            {"t_s": float(inn.t_s[j]), "aid": names[int(inn.aid[j])], "nis": float(inn.nis[j]), "threshold": float(inn.threshold[j])}
            for j in rejected[:MAX_REPORTED_REJECTIONS]
        ],
        "states": list(res.labels),
    }
    return arrays, figures


def run_scenario(cfg, out_dir: Path, report: bool = True) -> dict:
    """Run a scenario end to end and write its results bundle (with ``report``: its figures and
    ``report.html``, see :func:`aidnav.report.write_report`; a failed report fails the run).

    Returns
    -------
    dict
        The content of ``summary.json``.
    """
    bundle = ResultsBundle(Path(out_dir))
    try:
        bundle.write_config(scenario_to_dict(cfg))
        truth = build_truth(cfg)
        data = simulate_sensors(cfg, truth)
        ref = data.truth_at_imu
        idx = decimate(len(ref), cfg.output.decimate_hz, ref.t_s)
        lat, lon, h = frames.ecef_to_geodetic(ref.r_e[idx])
        bundle.write_arrays("truth", t_s=ref.t_s[idx], r_e=ref.r_e[idx], v_e=ref.v_e[idx], lat_rad=lat, lon_rad=lon, h_m=h)
        z_init = rngs(cfg.scenario.seed)["init"].standard_normal(9)
        runs = {}
        for name, est_cfg in cfg.estimators.items():
            if est_cfg.kind == "ekf":
                arrays, runs[name] = run_ekf_estimator(est_cfg, cfg, truth, data, z_init)
            else:
                arrays, runs[name] = run_ins_estimator(est_cfg, truth, data, idx)
            bundle.write_arrays(name, **arrays)
        summary = {"scenario": cfg.scenario.name, "seed": cfg.scenario.seed, "duration_s": float(cfg.scenario.duration_s), "runs": runs}
        bundle.write_summary(summary)
        if report:
            write_report(Path(out_dir))
        return summary
    except BaseException as exc:
        bundle.fail(exc)
        raise


def simulate_scenario(cfg, out_dir: Path) -> dict[str, Path]:
    """``aidnav simulate``: write the simulated sensor data and the truth as CSV files.

    The truth is written at the IMU's tagged times; see :mod:`aidnav.io.export` for the
    formats (also read back by :func:`aidnav.io.export.read_sensor_csv`).

    Returns
    -------
    dict
        ``kind -> path`` of every file written.
    """
    data = simulate_sensors(cfg, build_truth(cfg))
    return write_sensor_csvs(out_dir, truth=data.truth_at_imu, imu=data.imu, gradiometer=data.gradiometer, baro=data.baro, fixes=data.fixes)
