"""The only place that knows the order of the stages.

config -> truth (trajectory + gravity field) -> sensors (ideal outputs -> error models)
-> estimators -> analysis -> results bundle.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aidnav import frames
from aidnav.analysis.consistency import nees
from aidnav.analysis.metrics import error_summary
from aidnav.analysis.scoring import FilterScore, decimate, score_filter, scored_nodes, sigma_ned, sigma_summary, trajectory_arrays
from aidnav.errors import ConfigError, field_error
from aidnav.estimation.ekf import DEFAULT_AID_BLOCKS, EkfResult, default_block, run_ekf, settings_from_config
from aidnav.estimation.gravity_products import filter_gravity_products
from aidnav.estimation.rts import rts_smooth
from aidnav.estimation.smoother import ImuNoise, KnownGravity, SmootherParams, StatePrior, gravity_products, smooth
from aidnav.estimation.standstill import StandstillDetector, confirmed, epochs_in
from aidnav.estimation.vehicle_aids import GnssVelocityAid, NhcAid, OdometerAid, ZaruAid, ZuptAid
from aidnav.gravity import FieldSum, NormalField, PointMasses, Prisms, disturbance
from aidnav.gravity.anomalies import correlated_weights
from aidnav.gravity.gradient_map import GradientMap
from aidnav.gravity.gradiometer_floats import CALIBRATION_OBSERVABLE
from aidnav.ins import make_gravity_source, mechanize
from aidnav.ins.alignment import Alignment, coarse_alignment, given_attitude
from aidnav.io.export import write_sensor_csvs, write_sensor_hdf5
from aidnav.io.recorded import RecordedData, RecordedFiles, initial_covariance, read_recorded, recorded_data
from aidnav.io.results import ResultsBundle
from aidnav.io.schema import PointMassAnomaly
from aidnav.io.scenario import scenario_to_dict
from aidnav.progress import progress
from aidnav.records import BaroSamples, GnssVelocity, GradiometerSamples, ImuSamples, Motion, PositionFixes, Trajectory, WheelSpeeds, nearest_sample
from aidnav.sensors.baro import corrupt_baro
from aidnav.sensors.clock import sample_times
from aidnav.sensors.fixes import fix_times, simulate_fixes, simulate_gnss_velocity
from aidnav.sensors.gradiometer import corrupt_gradients
from aidnav.sensors.ideal import ideal_baro, ideal_gradients, ideal_imu
from aidnav.sensors.imu import ImuErrorStream, check_imu_rate
from aidnav.sensors.odometer import simulate_odometer
from aidnav.truth import Accelerate, Climb, Grade, Level, RoadTurn, Start, Static, TabulatedMotion, Turn, build_profile, read_motion_file
from aidnav.truth.ride import Ride, RiddenProfile
from aidnav.truth.sampled import SampledMotion
from aidnav.units import ARCSEC, DEG, EOTVOS, MGAL

STREAMS = ("clock", "imu", "gradiometer", "baro", "fixes", "init", "map", "field", "known_gravity", "gnss_velocity", "odometer", "ride")
"""Random streams, one per stage, spawned in this order from the scenario seed.

New stages are appended, so adding one never changes the numbers of the others. ``init``
draws the standard-normal vector that scales every EKF's initial navigation error (the
same draw for every estimator of a run, so that they start from comparable errors); ``map``
the errors of a gradient map built from the true field (the same map for every estimator);
``field`` the anomaly weights of ``[gravity.draw]``; ``gnss_velocity`` the noise of the
simulated receiver velocities; ``ride`` the knots of ``trajectory.ride``.
"""


@dataclass(frozen=True)
class Truth:
    """The simulated world: the vehicle's motion, the true gravitation field and its
    anomalous part (the field minus the WGS84 normal field, when that is part of it), and
    notes a user must read about it (the run going on after the trajectory's segments)."""

    profile: object
    field: object
    anomaly: object
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class SensorData:
    """What the instruments delivered (time-tagged by their clocks) and what the estimates
    are scored against.

    Simulated runs carry the truth at the IMU's tagged times and the realised sensor errors;
    recorded runs (``[data]``) carry no truth but the reference track of the data, if any, the
    initial state from the alignment with its covariance, and the fix antenna's lever arm.
    """

    imu: ImuSamples
    gradiometer: GradiometerSamples | None
    baro: BaroSamples | None
    fixes: PositionFixes | None
    truth_at_imu: Motion | None
    errors: dict
    reference: object | None = None
    initial: Trajectory | None = None
    P_nav: np.ndarray | None = None
    fix_lever_arm_b_m: tuple | np.ndarray = (0.0, 0.0, 0.0)
    notes: tuple[str, ...] = ()
    gnss_velocity: object | None = None
    odometer: WheelSpeeds | None = None

    @property
    def recorded(self) -> bool:
        """Whether the data were read from files (no truth)."""
        return self.truth_at_imu is None


def rngs(seed: int) -> dict[str, np.random.Generator]:
    """One independent generator per stage of :data:`STREAMS`."""
    children = np.random.SeedSequence(seed).spawn(len(STREAMS))
    return {name: np.random.default_rng(child) for name, child in zip(STREAMS, children)}


def point_masses_of_grids(anomalies) -> list:
    """The anomalies with every ``point_mass_grid`` replaced by its point masses, in grid order."""
    out = []
    for a in anomalies:
        if a.kind != "point_mass_grid":
            out.append(a)
            continue
        lat_deg, lon_deg = a.centres_deg()
        out += [
            PointMassAnomaly(kind="point_mass", lat_deg=float(lat), lon_deg=float(lon), depth_m=a.depth_m, mass_kg=a.mass_kg)
            for lat, lon in zip(lat_deg, lon_deg)
        ]
    return out


def build_anomalies(gravity_cfg) -> FieldSum:
    """The configured anomalous masses alone (point masses, their grids, prisms)."""
    parts = []
    anomalies = point_masses_of_grids(gravity_cfg.anomalies)
    masses = [a for a in anomalies if a.kind == "point_mass"]
    prisms = [a for a in anomalies if a.kind == "prism"]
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
                np.array([p.density_kg_per_m3 for p in prisms]),
            )
        )
    return FieldSum(*parts)


def build_profile_from_config(traj_cfg):
    """Truth trajectory from the ``[trajectory]`` section (degrees -> radians): a
    :class:`~aidnav.truth.Profile` of segments, or a :class:`~aidnav.truth.TabulatedMotion`
    through waypoints or a motion file."""
    if traj_cfg.file is not None:
        return read_motion_file(traj_cfg.file)
    if traj_cfg.waypoints is not None:
        w = traj_cfg.waypoints
        r_e = frames.geodetic_to_ecef(np.array([p.lat_deg for p in w]) * DEG, np.array([p.lon_deg for p in w]) * DEG, np.array([p.h_m for p in w]))
        return TabulatedMotion([p.t_s for p in w], r_e, source="trajectory.waypoints")
    s = traj_cfg.start
    start = Start(s.lat_deg * DEG, s.lon_deg * DEG, s.h_m, s.heading_deg * DEG, s.speed_mps)
    makers = {
        "level": lambda g: Level(g.duration_s),
        "turn": lambda g: Turn(g.heading_change_deg * DEG, g.bank_deg * DEG, g.transition_s),
        "climb": lambda g: Climb(g.duration_s, g.rate_mps, g.transition_s),
        "accelerate": lambda g: Accelerate(g.duration_s, g.speed_change_mps),
        "road_turn": lambda g: RoadTurn(g.heading_change_deg * DEG, g.radius_m, g.transition_s),
        "grade": lambda g: Grade(g.duration_s, g.grade_pct / 100.0, g.transition_s),
        "static": lambda g: Static(g.duration_s),
    }
    return build_profile(start, [makers[g.kind](g) for g in traj_cfg.segments], path=traj_cfg.path)


def drawn_gravity(gravity_cfg, seed: int):
    """The ``[gravity]`` section with this seed's anomaly strengths (``[gravity.draw]``).

    The weights of :func:`aidnav.gravity.anomalies.correlated_weights` (drawn from the
    ``field`` stream) multiply each anomaly's mass or density; every mass of a
    ``point_mass_grid`` is an anomaly of its own (the drawn section lists them as point masses).
    Without a ``draw`` table the section is returned as it is.
    """
    draw = gravity_cfg.draw
    if draw is None or not gravity_cfg.anomalies:
        return gravity_cfg
    anomalies = point_masses_of_grids(gravity_cfg.anomalies)
    depth_m = np.array([a.depth_m if a.kind == "point_mass" else 0.5 * (a.depth_top_m + a.depth_bottom_m) for a in anomalies])
    r_e = frames.geodetic_to_ecef(np.array([a.lat_deg for a in anomalies]) * DEG, np.array([a.lon_deg for a in anomalies]) * DEG, -depth_m)
    w = correlated_weights(r_e, draw.correlation_length_m, rngs(seed)["field"])
    key = {"point_mass": "mass_kg", "prism": "density_kg_per_m3"}
    drawn = [a.model_copy(update={key[a.kind]: float(wi * getattr(a, key[a.kind]))}) for a, wi in zip(anomalies, w)]
    return gravity_cfg.model_copy(update={"anomalies": drawn})


def build_truth(cfg) -> Truth:
    """Stage 1: the simulated world (its field drawn from the seed under ``[gravity.draw]``).

    A run longer than the trajectory's segments goes on straight and level (at rest if the
    vehicle stopped) and says so in :attr:`Truth.notes`; one longer than waypoints or a
    motion file is refused.

    Raises
    ------
    ConfigError
        The scenario reads recorded data (``[data]``): it has no world to simulate; or it
        lasts longer than its waypoints or motion file.
    """
    if cfg.trajectory is None:
        raise field_error("trajectory", "a [trajectory] section: this command simulates the scenario", "a recorded scenario ([data])")
    profile = build_profile_from_config(cfg.trajectory)
    duration_s, notes = cfg.scenario.duration_s, ()
    if duration_s > profile.duration_s:
        if isinstance(profile, TabulatedMotion):
            where = "trajectory.file" if cfg.trajectory.file is not None else "trajectory.waypoints"
            raise field_error("scenario.duration_s", f"<= the span of {where}, {profile.duration_s!r} s", duration_s)
        notes = (
            f"trajectory: the segments end at {profile.duration_s:.6g} s, the run at {duration_s:.6g} s: for the last "
            f"{duration_s - profile.duration_s:.6g} s the vehicle goes on straight and level at its final speed",
        )
    if cfg.trajectory.ride is not None:
        profile = RiddenProfile(profile, Ride(**cfg.trajectory.ride.model_dump()), rngs(cfg.scenario.seed)["ride"])
    gravity = drawn_gravity(cfg.gravity, cfg.scenario.seed)
    anomaly = build_anomalies(gravity)
    field = FieldSum(*([NormalField()] if gravity.normal else []), anomaly)  # WGS84 normal field (unless switched off) + anomalies
    return Truth(profile, field, anomaly, notes)


def _sampled(truth: Truth, clock_cfg, rate_hz: float, duration_s: float, rng) -> tuple[np.ndarray, Motion]:
    """Tagged sample times of one sensor and the truth at its true sampling instants."""
    times = sample_times(0.0, duration_s, rate_hz, clock_cfg, rng)
    return times.t_tag_s, truth.profile.motion(times.t_true_s)


CHUNK_SAMPLES = 60_000
"""IMU samples the sensor stage makes at once (ten minutes at 100 Hz)."""
BYTES_PER_IMU_SAMPLE = 8 * 15
"""Memory one IMU sample holds for the whole run [B]: its record (7 floats), the realised IMU
biases (6) and its two time tags. The truth and the ideal and error series are evaluated in
chunks of :data:`CHUNK_SAMPLES` (about 60 MB, whatever the duration)."""
BYTES_PER_CHUNK_SAMPLE = 1000
"""Working memory of one sample of a chunk [B]: its motion (25 floats) and the intermediate
arrays of its evaluation, ideal outputs and error series (measured with tracemalloc)."""


def _kept_node_bytes(est_cfg, sensors, rts: bool) -> float:
    """Memory of one node of an EKF whose whole result is kept [B] (its record, about twice over
    while it is joined) and, for an RTS pass, of its smoothing record (about ``n^2 / 3`` floats
    a node at 1 Hz measurements, :mod:`aidnav.estimation.smoothing_record`)."""

    n = settings_from_config(est_cfg, sensors).layout.size
    return 2 * 8 * (15 + 81 + 2 * n) + 1000 + (8 * n * n / 3 if rts else 0.0)


def _installed_memory_b() -> float:
    """Physical memory of the machine [B]; infinite where the platform does not say."""
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return math.inf


def memory_need_b(cfg) -> float:
    """A lower bound of the memory a simulated run holds [B]: its IMU record and one chunk of
    the sensor stage (:data:`BYTES_PER_IMU_SAMPLE`, :data:`BYTES_PER_CHUNK_SAMPLE`), and the
    whole node record of every EKF a later estimator needs (the filter of an RTS pass, with
    its smoothing record; a smoother's start); any other EKF is scored as it goes and keeps
    only its decimated arrays."""
    duration_s = cfg.scenario.duration_s
    n = duration_s * cfg.sensors.imu.rate_hz
    need_b = n * BYTES_PER_IMU_SAMPLE + min(n, CHUNK_SAMPLES) * BYTES_PER_CHUNK_SAMPLE
    smoothed = {e.filter for e in cfg.estimators.values() if e.kind == "rts"}
    needed = smoothed | {e.init for e in cfg.estimators.values() if e.kind == "smoother"}
    for name in needed:
        est_cfg = cfg.estimators[name]
        need_b += duration_s / est_cfg.covariance_step_s * _kept_node_bytes(est_cfg, cfg.sensors, name in smoothed)
    return need_b


def check_memory(cfg) -> None:
    """Refuse, before any allocation, a scenario whose records cannot fit in memory (:func:`memory_need_b`).

    Raises
    ------
    ConfigError
        ``scenario.duration_s`` needs more than the installed memory.
    """
    n = cfg.scenario.duration_s * cfg.sensors.imu.rate_hz
    need_b, have_b = memory_need_b(cfg), _installed_memory_b()
    if need_b > have_b:
        raise field_error(
            "scenario.duration_s",
            f"a duration whose {n:.3g} IMU samples at {cfg.sensors.imu.rate_hz:g} Hz (and the node record of "
            f"every EKF an RTS pass or a smoother needs) fit in memory "
            f"(they need at least {need_b / 2**30:.3g} GiB, the machine has {have_b / 2**30:.3g} GiB)",
            cfg.scenario.duration_s,
        )


def simulate_imu(truth: Truth, times, params, rng, chunk: int | None = None) -> tuple[ImuSamples, object]:
    """The IMU record, ``chunk`` samples at a time (:data:`CHUNK_SAMPLES` by default): the truth at the true sampling instants
    ``times.t_true_s``, its ideal outputs, corrupted by the error model
    (:class:`aidnav.sensors.imu.ImuErrorStream`, whose processes and random draws go on from
    chunk to chunk: any ``chunk`` gives the same record bit for bit), tagged ``times.t_tag_s``.

    Returns
    -------
    imu : ImuSamples
    errors : aidnav.sensors.imu.ImuErrors
    """
    t_tag, t_true = times.t_tag_s, times.t_true_s
    check_imu_rate(t_tag, params)
    n, chunk = len(t_tag), chunk or CHUNK_SAMPLES
    stream = ImuErrorStream(params, rng, n)
    f_b, omega_ib_b = np.empty((n, 3)), np.empty((n, 3))
    for a in range(0, n, chunk):
        k = slice(a, min(a + chunk, n))
        ideal = ideal_imu(truth.profile.motion(t_true[k]), truth.field)
        f_b[k], omega_ib_b[k] = stream.corrupt(ideal.f_b, ideal.omega_ib_b)
    imu = ImuSamples(t_tag, f_b, omega_ib_b)  # read-only copies: the working arrays go before the errors are copied
    del f_b, omega_ib_b
    return imu, stream.errors(t_tag)


def simulate_sensors(cfg, truth: Truth) -> SensorData:
    """Stage 2: ideal instrument outputs at the true sampling instants, tagged with the
    sensors' clock times, then corrupted by their error models.

    Each sensor draws from its own stream of :data:`STREAMS`; the clock stream draws the
    IMU's, then the gradiometer's, then the barometer's sample instants.

    Raises
    ------
    ConfigError
        The IMU record would not fit in memory (:func:`check_memory`).
    """
    check_memory(cfg)
    rng = rngs(cfg.scenario.seed)
    s = cfg.sensors
    duration = cfg.scenario.duration_s
    times = sample_times(0.0, duration, s.imu.rate_hz, s.clock, rng["clock"])
    imu, imu_errors = simulate_imu(truth, times, s.imu.spec, rng["imu"])
    errors = {"imu": imu_errors}
    truth_at_imu = SampledMotion(truth.profile, imu.t_s)
    gradiometer = baro = fixes = None
    if s.gradiometer.enabled:
        t_g, motion_g = _sampled(truth, s.clock, s.gradiometer.rate_hz, duration, rng["clock"])
        ideal_g = ideal_gradients(motion_g, truth.field, s.gradiometer.mounting)
        omega_im_m = None
        if s.gradiometer.mounting == "body":  # the Laplace condition of a body-fixed unit uses the gyros
            omega_im_m = np.column_stack([np.interp(t_g, imu.t_s, imu.omega_ib_b[:, j]) for j in range(3)]) @ ideal_g.C_bm
        gradiometer, errors["gradiometer"] = corrupt_gradients(
            GradiometerSamples(t_g, ideal_g.G_m, ideal_g.mounting, ideal_g.C_bm, ideal_g.C_im), s.gradiometer.spec, rng["gradiometer"], omega_im_m
        )
    if s.baro.enabled:
        t_b, motion_b = _sampled(truth, s.clock, s.baro.rate_hz, duration, rng["clock"])
        baro, errors["baro"] = corrupt_baro(BaroSamples(t_b, ideal_baro(motion_b).h_m), s.baro.spec, rng["baro"])
    velocity = None
    if s.fixes.enabled:
        span_s = (float(imu.t_s[0]), float(imu.t_s[-1]))
        around = truth_at_imu.around(fix_times(*span_s, s.fixes))
        fixes, errors["fix_outliers"] = simulate_fixes(around, s.fixes, rng["fixes"], span_s)
        if any(s.fixes.velocity_sigma_mps):
            velocity = simulate_gnss_velocity(around, fixes.t_s, s.fixes.velocity_sigma_mps, rng["gnss_velocity"])
    odometer = simulate_odometer(truth_at_imu, s.odometer, rng["odometer"]) if s.odometer.enabled else None
    return SensorData(imu, gradiometer, baro, fixes, truth_at_imu, errors, gnss_velocity=velocity, odometer=odometer)


def initial_state(motion: Motion) -> Trajectory:
    """The known initial navigation state: the truth at the first IMU instant."""
    return Trajectory(motion.t_s[:1], motion.r_e[:1], motion.v_e[:1], motion.C_eb[:1])


def gravity_source(est_cfg, truth: Truth, data: SensorData):
    """The INS gravity model an estimator asked for.

    ``truth`` is the true field; ``normal`` the WGS84 normal field; ``gradiometer``
    integrates the measured gradients from the gravitation known at the true start point (a
    property of the place, whatever the INS's initial position error: the error model's
    ``gravity`` block then starts independent of the position error; known at the INS's
    initial position instead it would start at ``Gamma dr_0``, 0.15 mGal horizontally and
    0.3 mGal vertically for 1 m).
    """
    if truth is None:  # recorded data: the schema allows only normal gravity
        return make_gravity_source(est_cfg.gravity)
    gamma0_e = truth.field.gravitation(data.truth_at_imu.take(slice(0, 1)).r_e)[0] if est_cfg.gravity == "gradiometer" else None
    return make_gravity_source(est_cfg.gravity, field=truth.field, samples=data.gradiometer, gamma0_e=gamma0_e, rule=est_cfg.gradient_rule)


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


def run_ins_estimator(est_cfg, cfg, truth: Truth, data: SensorData) -> tuple[dict, dict]:
    """Free inertial navigation from the known initial state (the truth's, or the alignment's);
    returns (arrays, summary figures)."""
    initial = data.initial if data.recorded else initial_state(data.truth_at_imu.take(slice(0, 1)))
    t0 = time.perf_counter()
    est = mechanize(data.imu, initial, gravity_source(est_cfg, truth, data))
    wall = time.perf_counter() - t0
    sc, keep = scored_nodes(data, est, np.arange(len(est)))
    est = est.take(keep)
    idx = decimate(len(est), cfg.output.decimate_hz, est.t_s)
    err = sc.err if sc is not None else None
    return trajectory_arrays(est, err, idx), {**(error_summary(err) if err is not None else {}), "wall_s": wall}


def build_gradient_map(est_cfg, truth: Truth | None, data: SensorData, seed: int):
    """The map of an EKF's ``"gradient_map"`` aid (:class:`aidnav.gravity.gradient_map.GradientMap`);
    None without that aid or without gradiometer data.

    ``{file = ...}`` reads a map (a relative path from the working directory);
    ``{from_truth = true, ...}`` samples the true field around the true track, with the map
    error drawn from the ``map`` stream.
    """
    if "gradient_map" not in est_cfg.aids or data.gradiometer is None:
        return None

    m = est_cfg.gradient_map
    if m.file is not None:
        return GradientMap.load(Path(m.file))
    if truth is None:
        raise ConfigError("gradient_map.from_truth: expected a simulated scenario (recorded data have no true field), got [data]")
    return GradientMap.around_track(truth.field, data.truth_at_imu.r_e, m.spacing_m, m.margin_m, error_sigma=m.error_E * EOTVOS, rng=rngs(seed)["map"])


def used_aids(est_cfg, data: SensorData) -> tuple[PositionFixes | None, BaroSamples | None]:
    """The fixes and baro records an estimator uses: those its ``aids`` name and whose sensor delivered data."""
    return (data.fixes if "fixes" in est_cfg.aids else None), (data.baro if "baro" in est_cfg.aids else None)


def vehicle_aids(est_cfg, data: SensorData) -> tuple[list, np.ndarray | None]:
    """The land-vehicle aids an EKF's ``aids`` names (:mod:`aidnav.estimation.vehicle_aids`),
    and the stops (k, 2) [s] its standstill detector found on the IMU, less the times at which the
    odometer or the receiver's velocity, if any, says the vehicle moves (None without ZUPT/ZARU).

    Raises
    ------
    ConfigError
        ``gnss_velocity`` without receiver velocities in the data, ``odometer`` without speeds.
    """
    names, imu = est_cfg.aids, data.imu
    t = imu.t_s
    aids, stops = [], None
    if "gnss_velocity" in names:
        v = data.gnss_velocity
        if v is None:
            raise ConfigError("aids: expected receiver velocities for 'gnss_velocity' (an RTKLIB .pos with vn, ve, vu or simulated fixes), got none")
        c = est_cfg.gnss_velocity
        aids.append(GnssVelocityAid(GnssVelocity(v.t_s, v.v_n_mps, v.sigma_v_n_mps * c.sigma_scale), data.fix_lever_arm_b_m, c.latency_s))
    if "zupt" in names or "zaru" in names:
        s = est_cfg.standstill
        detector = StandstillDetector(s.sigma_f_mps2, s.sigma_w_dps * DEG, s.window_s, s.threshold, s.min_duration_s, s.margin_s)
        speeds = []  # a speed sensor's "moving" overrules the IMU's "at rest"
        if data.odometer is not None:
            speeds.append((data.odometer.t_s, data.odometer.speed_mps, est_cfg.odometer.sigma_mps))
        if data.gnss_velocity is not None:
            v = data.gnss_velocity
            speeds.append((v.t_s, v.v_n_mps, np.maximum(v.sigma_v_n_mps * est_cfg.gnss_velocity.sigma_scale, 1e-3)))
        stops = confirmed(detector.stops(t, imu.f_b, imu.omega_ib_b), speeds, s.speed_gate_probability, s.min_duration_s)
        epochs = epochs_in(stops, t, s.interval_s)
        if "zupt" in names:
            aids.append(ZuptAid(epochs, est_cfg.zupt.sigma_mps))
        if "zaru" in names:
            aids.append(ZaruAid(epochs, est_cfg.zaru.sigma_dps * DEG))
    if "nhc" in names:
        n = est_cfg.nhc
        aids.append(NhcAid(np.arange(t[0], t[-1], n.interval_s), n.sigma_mps, n.lever_arm_b_m, np.radians(n.mounting_rpy_deg)))
    if "odometer" in names:
        w = data.odometer
        if w is None:
            raise ConfigError("aids: expected wheel speeds for 'odometer' ([sensors.odometer] enabled or a [data.odometer] file), got none")
        o = est_cfg.odometer
        aids.append(OdometerAid(w.t_s, w.speed_mps, o.sigma_mps, o.lever_arm_b_m, np.radians(est_cfg.nhc.mounting_rpy_deg)))
    return aids, stops


@dataclass(frozen=True)
class FilterRun:
    """What later estimators of a run take from an EKF: its result, the initial state it
    started from and its settings."""

    result: object
    initial: Trajectory
    settings: object


def run_ekf_estimator(
    est_cfg, cfg, truth: Truth, data: SensorData, z_init: np.ndarray, store_smoothing: bool = False, observer=None, keep_result: bool = True
):
    """The error-state EKF of one ``[estimators.<name>]`` table.

    Aids whose sensor is disabled are skipped. The filter starts from the truth perturbed
    by :func:`perturbed_initial` (recorded data: from the alignment, with its covariance as the
    navigation block of ``P0``) and is scored by :class:`FilterScore` part by part as it
    goes. With ``store_smoothing`` it keeps what an RTS pass over it needs; an ``observer``
    (:class:`aidnav.estimation.ekf.CovarianceObserver`) follows its covariance. Without
    ``keep_result`` the filter's parts are dropped once scored (a long run's memory stays
    flat) and the returned run holds no result.

    Returns
    -------
    arrays, figures : dict
    run : FilterRun
    """
    fixes, baro = used_aids(est_cfg, data)
    settings = settings_from_config(est_cfg, cfg.sensors, baro=baro is not None)
    if data.recorded:  # the recorded start (the alignment's covariance, if any); fixes at the antenna
        P0 = settings.initial_covariance if data.P_nav is None else initial_covariance(settings.initial_covariance, data.P_nav)
        settings = dataclasses.replace(settings, initial_covariance=P0, fix_lever_arm_b_m=data.fix_lever_arm_b_m)
        initial = data.initial
    else:
        initial = perturbed_initial(data.truth_at_imu.take(slice(0, 1)), settings.initial_covariance[:9, :9], est_cfg.initial_error_scale * z_init)
    gradient_map = build_gradient_map(est_cfg, truth, data, cfg.scenario.seed)
    extra, stops = vehicle_aids(est_cfg, data)
    scored, parts, scoring_s = FilterScore(cfg, data), [], [0.0]

    def sink(part) -> None:  # score each part as the filter hands it on (timed apart from the filter)
        t = time.perf_counter()
        scored.add(part)
        if keep_result:
            parts.append(part)
        scoring_s[0] += time.perf_counter() - t

    t0 = time.perf_counter()
    run_ekf(
        data.imu, initial, gravity_source(est_cfg, truth, data), settings,
        fixes=fixes, baro=baro, gradiometer=data.gradiometer,
        gradient_map=gradient_map, store_smoothing=store_smoothing, observer=observer, aids=extra, sink=sink,
    )  # fmt: skip
    wall = time.perf_counter() - t0 - scoring_s[0]
    arrays, figures = scored.finish(wall)
    res = EkfResult.joined(parts) if keep_result else None
    if stops is not None:
        figures["stops_s"] = stops.tolist()
    return arrays, figures, FilterRun(res, initial, settings)


def run_rts_estimator(cfg, truth: Truth | None, data: SensorData, filtered: FilterRun) -> tuple[dict, dict]:
    """The RTS smoother over an EKF's stored record, scored like the filter.

    Its arrays leave out the innovations (they are the filter's, in the filter's file); its
    summary figures keep the filter's measurement counts and NIS for reference. Where the
    filter carries a ``gravity`` block, the gravity products along the track at its nodes
    (:func:`aidnav.estimation.gravity_products.filter_gravity_products`), as the smoother's.
    """
    t0 = time.perf_counter()
    res = rts_smooth(filtered.result)
    arrays, figures = score_filter(res, cfg, data, time.perf_counter() - t0, innovation_arrays=False)
    gp = filter_gravity_products(res)
    if gp is not None:
        g_arrays, figures["gravity"] = _gravity_recovery(gp, truth)
        arrays.update(g_arrays)
    return arrays, figures


def _block_sigma0(settings, block: str) -> np.ndarray | None:
    """Initial sigmas of a block of an EKF's state (None if its layout has not the block)."""
    if block not in settings.layout:
        return None
    return np.sqrt(np.diag(settings.initial_covariance)[settings.layout.slice(block)])


def smoother_params(est_cfg, cfg, filtered: FilterRun, truth: Truth):
    """:class:`aidnav.estimation.smoother.SmootherParams` of a ``kind = "smoother"`` table.

    The start prior is the EKF's initial state with the NED sigmas of its ``P0``; the IMU,
    barometer and gradiometer noise models come from the sensor sections. A body-fixed
    gradiometer's scale factors and angles get a calibration variable (their configured values
    as sigmas) and leave the bias prior; a stabilised unit's are folded into it. An EKF that
    estimates the NHC mounting (``nhc_mounting``) gives the smoother a mounting variable of
    that block's initial sigmas.
    """
    s = cfg.sensors
    init = filtered.initial
    C_en = frames.C_en_at(init.r_e)
    P0 = filtered.settings.initial_covariance
    sig_r, sig_v, sig_psi = (sigma_ned(C_en, P0[None, b, b])[0] for b in (slice(0, 3), slice(3, 6), slice(6, 9)))
    floor = 1e-9  # a prior sigma of zero (a state known exactly) as a very stiff prior
    prior = StatePrior(
        float(init.t_s[0]), init.r_e[0], np.maximum(sig_r, floor), init.v_e[0], np.maximum(sig_v, floor),
        init.C_eb[0], np.maximum(sig_psi, floor),
    )  # fmt: skip
    field = NormalField() if est_cfg.gravity == "normal" else (truth.field if est_cfg.gravity == "truth" else None)
    bias = {}
    if est_cfg.gravity == "gradiometer":
        # a body-fixed unit's scale factors and angles act on the rotation terms: a variable of their own
        calibration = np.abs(s.gradiometer.spec.calibration)
        if s.gradiometer.mounting == "body" and (calibration * CALIBRATION_OBSERVABLE).any():
            bias = dict(gradiometer_calibration_sigma=calibration)
            zero = dict(scale_factor_ppm=0.0, theta_arcsec=0.0, psi_arcsec=0.0, xi_arcsec=0.0)
            s = s.model_copy(update=dict(gradiometer=s.gradiometer.model_copy(update=zero)))
        # the output biases as the EKF models them: constant plus Gauss-Markov (else with the calibration folded in)
        const, gm = (default_block(name, "gradiometer", s) for name in ("gradiometer_bias", "gradiometer_bias_instability"))
        if const.sigma0.any() or gm.sigma.any():
            bias.update(gradiometer_bias_sigma=np.hypot(const.sigma0, gm.sigma))
            if gm.sigma.any():
                bias.update(gradiometer_bias_gm_sigma=gm.sigma, gradiometer_bias_tau_s=float(np.max(gm.tau_s)))
    return SmootherParams(
        ImuNoise.from_imu_params(s.imu.spec), [prior],
        node_interval_s=est_cfg.node_interval_s,
        gravity_field=field,
        gravity_sigma_mps2=est_cfg.gravity_sigma_mgal * MGAL,
        gravity_correlation_length_m=est_cfg.gravity_correlation_length_m if est_cfg.gravity == "normal" else None,
        gradient_noise_density=s.gradiometer.spec.noise_density if est_cfg.gravity == "gradiometer" else 0.0,
        baro_noise_m=max(s.baro.spec.noise_m, 1e-3),
        baro_bias_sigma_m=max(s.baro.spec.bias_prior_sigma_m, 1e-3),
        baro_bias_tau_s=s.baro.spec.bias_tau_s,
        odometer_scale_sigma=DEFAULT_AID_BLOCKS["odometer_scale"],
        nhc_mounting_sigma=_block_sigma0(filtered.settings, "nhc_mounting"),
        max_iterations=est_cfg.max_iterations,
        **bias,
    )  # fmt: skip


def fixes_at_imu(fixes: PositionFixes, lever_arm_b_m, attitude: Trajectory) -> PositionFixes:
    """Antenna fixes carried to the IMU, ``r_fix - C_eb l_b``, with the attitude of the node of
    ``attitude`` nearest each fix (a lever of decimetres: the attitude error matters below a mm)."""
    lever = np.asarray(lever_arm_b_m, dtype=float)
    if not lever.any():
        return fixes
    j = nearest_sample(attitude.t_s, fixes.t_s)
    return PositionFixes(fixes.t_s, fixes.r_e - attitude.C_eb[j] @ lever, fixes.sigma_n_m)


def within(record, t_s: np.ndarray):
    """The samples of a time-first record (fixes, baro) inside the span of the times ``t_s``."""
    return None if record is None else record.take((record.t_s >= t_s[0]) & (record.t_s <= t_s[-1]))


def _gravity_recovery(gp, truth: Truth | None) -> tuple[dict, dict]:
    """The gravity products along the track (:class:`aidnav.estimation.gravity_products.GravityProducts`:
    estimate and sigma, with a simulated truth also the true values) as arrays, and their summary figures."""
    arrays = dict(gravity_t_s=gp.t_s, dg_est_mgal=gp.dg_mps2 / MGAL, xi_est_arcsec=gp.xi_rad / ARCSEC, eta_est_arcsec=gp.eta_rad / ARCSEC)
    rms = lambda x: float(np.sqrt(np.mean(np.square(x))))  # noqa: E731
    figures = {"resolution_m": gp.spacing_m}
    if gp.sigma_dg_mps2 is not None:
        arrays.update(sigma_dg_mgal=gp.sigma_dg_mps2 / MGAL, sigma_xi_arcsec=gp.sigma_xi_rad / ARCSEC, sigma_eta_arcsec=gp.sigma_eta_rad / ARCSEC)
        figures.update(disturbance_sigma_rms_mgal=rms(gp.sigma_dg_mps2) / MGAL, xi_sigma_rms_arcsec=rms(gp.sigma_xi_rad) / ARCSEC,
                       eta_sigma_rms_arcsec=rms(gp.sigma_eta_rad) / ARCSEC)  # fmt: skip
    if truth is None:
        return arrays, figures
    xi, eta, dg = disturbance(truth.anomaly, gp.r_e)
    arrays.update(dg_true_mgal=dg / MGAL, xi_true_arcsec=xi / ARCSEC, eta_true_arcsec=eta / ARCSEC)
    figures.update({
        "disturbance_rms_error_mgal": rms(gp.dg_mps2 - dg) / MGAL,
        "xi_rms_error_arcsec": rms(gp.xi_rad - xi) / ARCSEC,
        "eta_rms_error_arcsec": rms(gp.eta_rad - eta) / ARCSEC,
        "disturbance_rms_mgal": rms(dg) / MGAL,
        "deflection_rms_arcsec": rms(np.hypot(xi, eta)) / ARCSEC,
    })  # fmt: skip
    return arrays, figures


def calibrated_imu(imu: ImuSamples, result) -> ImuSamples:
    """The IMU samples with an EKF's last estimate of the IMU's calibration applied,
    ``(I + K_hat)^-1 (y - b_hat)`` per triad: ``K_hat`` of its scale-factor and misalignment
    blocks (random constants: the last estimate is the smoothed one), ``b_hat`` of its
    ``accel_bias`` and ``gyro_bias`` blocks (estimated jointly with the scale factors: a
    vertical accelerometer's bias and scale factor are one error under gravity)."""
    from aidnav.estimation.states import BLOCK_COMPONENTS, triad_matrix

    est = dict(zip(result.labels, result.estimate[-1]))

    def block(name: str):
        values = [est.get(f"{name}.{c}") for c in BLOCK_COMPONENTS[name]]
        return None if values[0] is None else np.array(values)

    def triad(name: str, y: np.ndarray) -> np.ndarray:
        K = triad_matrix(block(f"{name}_scale"), block(f"{name}_misalignment"))
        b = block(f"{name}_bias")
        return (y - (0.0 if b is None else b)) @ np.linalg.inv(np.eye(3) + K).T

    return ImuSamples(imu.t_s, triad("accel", imu.f_b), triad("gyro", imu.omega_ib_b))


def run_smoother_estimator(est_cfg, cfg, truth: Truth, data: SensorData, filtered: FilterRun) -> tuple[dict, dict]:
    """The factor-graph smoother of one ``[estimators.<name>]`` table, initialised from an EKF.

    Scored by :func:`score` at its nodes: errors, NED sigmas, the NEES of the position (3 dof:
    the smoother returns full covariances of the position only) and, with a simulated truth,
    the recovered gravity disturbance and deflections of the vertical along the track against
    the true field's.
    """
    fixes, baro = used_aids(est_cfg, data)
    params = smoother_params(est_cfg, cfg, filtered, truth)
    known = None
    if est_cfg.gravity == "gradiometer":
        ref = data.truth_at_imu
        ends = [0, len(ref) - 1]
        sigma = est_cfg.known_gravity_sigma_mgal * MGAL  # the true gravitation at both ends, drawn with its sigma
        gamma = truth.field.gravitation(ref.r_e[ends]) + rngs(cfg.scenario.seed)["known_gravity"].normal(0.0, sigma, (2, 3))
        known = KnownGravity(ref.t_s[ends], gamma, np.full(2, sigma))
    init = filtered.result.trajectory
    fixes = None if fixes is None else fixes_at_imu(within(fixes, data.imu.t_s), data.fix_lever_arm_b_m, init)
    extra, stops = vehicle_aids(est_cfg, data)
    imu = calibrated_imu(data.imu, filtered.result) if est_cfg.imu_calibration == "init" else data.imu
    t0 = time.perf_counter()
    res = smooth(
        imu, init, fixes, within(baro, data.imu.t_s),
        data.gradiometer if est_cfg.gravity == "gradiometer" else None, params, known, extra,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    sc, keep = scored_nodes(data, res.trajectory, np.searchsorted(data.imu.t_s, res.trajectory.t_s - 1e-9))
    est = res.trajectory.take(keep)
    idx = decimate(len(est), cfg.output.decimate_hz, est.t_s)
    sig_r = res.sigma_r_n_m[keep]
    arrays = dict(
        **trajectory_arrays(est, sc.err if sc is not None else None, idx),
        sigma_r_n_m=sig_r[idx], sigma_h_m=sig_r[idx, 2], sigma_v_n_mps=res.sigma_v_n_mps[keep][idx],
        sigma_psi_n_rad=res.sigma_psi_n_rad[keep][idx],
        accel_bias_b_mps2=res.accel_bias_b[keep][idx], gyro_bias_b_radps=res.gyro_bias_b[keep][idx],
    )  # fmt: skip
    if res.gradiometer_bias_m is not None:
        arrays.update(gradiometer_bias_m_E=res.gradiometer_bias_m[keep][idx] / EOTVOS,
                      sigma_gradiometer_bias_m_E=res.sigma_gradiometer_bias_m[keep][idx] / EOTVOS)  # fmt: skip
    figures = {
        "wall_s": wall,
        **sigma_summary(sig_r),
        "chi2_per_dof": float(res.chi2 / max(res.dof, 1)),
        "iterations": int(res.iterations),
        "timings_s": dict(res.timings_s),
        **res.aid_states,
    }
    if stops is not None:
        figures["stops_s"] = stops.tolist()
    if sc is not None:
        nees_k = nees(sc.err.dr_n_m, res.P_r_n_m2[keep])
        arrays["nees"] = nees_k[idx]
        figures.update(error_summary(sc.err), nees_mean=float(nees_k.mean()), nees_dof=3)
    g_arrays, figures["gravity"] = _gravity_recovery(gravity_products(res), truth)
    arrays.update(g_arrays)
    return arrays, figures


def align_recorded(cfg, files: RecordedFiles) -> Alignment | None:
    """The alignment of recorded data (``[data.initial]``, ``[data.alignment]``): the given
    attitude, or the static window, levelling and GNSS-course heading of
    :func:`aidnav.ins.alignment.coarse_alignment` with the IMU's turn-on bias sigmas; None
    with ``source = "reference"``."""
    data = cfg.data
    if data.initial.source == "reference":
        return None
    if data.initial.source == "attitude":
        return given_attitude(
            files.imu, files.fixes, files.velocity, np.asarray(data.initial.rpy_deg) * DEG, np.asarray(data.initial.sigma_att_deg) * DEG,
            lever_arm_b_m=data.fixes.lever_arm_b_m,
        )  # fmt: skip
    a, p = data.alignment, cfg.sensors.imu.spec
    return coarse_alignment(
        files.imu,
        files.fixes,
        files.velocity,
        lever_arm_b_m=data.fixes.lever_arm_b_m,
        accel_bias_sigma_mps2=float(np.max(np.asarray(p.accel.bias)[:2])),
        gyro_bias_sigma_radps=float(np.max(np.asarray(p.gyro.bias))),
        max_static_speed_mps=a.max_static_speed_mps,
        min_static_s=a.min_static_s,
        min_course_speed_mps=a.min_course_speed_mps,
        course_fixes=a.course_fixes,
        sideslip_sigma_rad=a.sideslip_deg * DEG,
    )


def load_recorded(cfg, base_dir=".") -> RecordedData:
    """Read, align and cut the records of a scenario with a ``[data]`` section.

    :func:`aidnav.io.recorded.read_recorded`, :func:`align_recorded`, then
    :func:`aidnav.io.recorded.recorded_data`; ``base_dir`` is the folder relative file names
    are taken from (not needed for a loaded scenario: its paths are absolute).

    Raises
    ------
    ConfigError
        No ``[data]`` section, a missing file (naming the key and the path), or a sensor
        rate that does not match the recording.
    DataError
        A file the readers reject (file, line and column named), no static window, too few
        moving epochs for the heading.
    """
    files = read_recorded(cfg, base_dir)
    return recorded_data(cfg, files, align_recorded(cfg, files), base_dir)


def build_inputs(cfg) -> tuple[Truth | None, SensorData]:
    """Stages 1 and 2: the simulated world and its sensor data, or (no truth) the data of the
    files a ``[data]`` section names (:func:`load_recorded`)."""
    if cfg.data is not None:
        rec = load_recorded(cfg)
        return None, SensorData(
            rec.imu, rec.gradiometer, rec.baro, rec.fixes, None, {},
            reference=rec.reference, initial=rec.initial, P_nav=rec.P_nav, fix_lever_arm_b_m=rec.fix_lever_arm_b_m,
            notes=rec.notes,
            gnss_velocity=rec.receiver_velocity, odometer=rec.odometer,
        )  # fmt: skip
    truth = build_truth(cfg)
    return truth, simulate_sensors(cfg, truth)


def run_estimators(cfg, truth: Truth, data: SensorData):
    """Run every estimator of the scenario on ``data`` in the order of the file.

    An RTS estimator smooths the stored record of its EKF and a smoother starts from its
    EKF's trajectory, so both come after that EKF (the schema checks the order).

    Yields
    ------
    name : str
    arrays : dict
        What ``arrays/<name>.npz`` keeps.
    figures : dict
        Its entry of ``summary.json``'s ``runs``.
    """
    z_init = rngs(cfg.scenario.seed)["init"].standard_normal(9)
    smoothed = {e.filter for e in cfg.estimators.values() if e.kind == "rts"}
    needed = smoothed | {e.init for e in cfg.estimators.values() if e.kind == "smoother"}
    filters = {}
    for name, est_cfg in cfg.estimators.items():
        if est_cfg.kind == "ekf":
            arrays, figures, filters[name] = run_ekf_estimator(est_cfg, cfg, truth, data, z_init, name in smoothed, keep_result=name in needed)
        elif est_cfg.kind == "rts":
            arrays, figures = run_rts_estimator(cfg, truth, data, filters[est_cfg.filter])
        elif est_cfg.kind == "smoother":
            arrays, figures = run_smoother_estimator(est_cfg, cfg, truth, data, filters[est_cfg.init])
        else:
            arrays, figures = run_ins_estimator(est_cfg, cfg, truth, data)
        yield name, arrays, figures


def reference_arrays(cfg, data: SensorData) -> dict[str, np.ndarray]:
    """``arrays/truth.npz``: what the run is scored against, decimated: the truth, the reference
    track of recorded data, or (recorded data without one) the position fixes, for the track map."""
    rate_hz = cfg.output.decimate_hz
    if not data.recorded:  # the truth evaluated at the kept samples only
        t_s = data.truth_at_imu.t_s
        idx = decimate(len(t_s), rate_hz, t_s)
        ref = data.truth_at_imu.take(idx)
        r_e, v_e = ref.r_e, ref.v_e
    else:
        if data.reference is not None:
            t_s, r_e, v_e = data.reference.t_s, data.reference.r_e, data.reference.v_e
        elif data.fixes is not None:
            t_s, r_e, v_e = data.fixes.t_s, data.fixes.r_e, np.gradient(data.fixes.r_e, data.fixes.t_s, axis=0)
        else:
            raise ConfigError("data: expected [data.reference] or [data.fixes] (something to draw the track from), got neither")
        idx = decimate(len(t_s), rate_hz, t_s)
        r_e, v_e = r_e[idx], v_e[idx]
    lat, lon, h = frames.ecef_to_geodetic(r_e)
    return dict(t_s=t_s[idx], r_e=r_e, v_e=v_e, lat_rad=lat, lon_rad=lon, h_m=h)


def execute(cfg, keep: Callable[[str, dict], object]) -> dict:
    """Run a scenario's stages: inputs, every estimator, the summary.

    Parameters
    ----------
    cfg : ScenarioConfig
    keep : callable
        ``keep(name, arrays)`` takes each set of arrays as soon as it exists: ``"truth"``
        (:func:`reference_arrays`), then one per estimator (:func:`run_estimators`).

    Returns
    -------
    dict
        The summary (the content of ``summary.json``).
    """
    truth, data = build_inputs(cfg)
    keep("truth", reference_arrays(cfg, data))
    runs = {}
    for name, arrays, figures in progress(run_estimators(cfg, truth, data), cfg.scenario.name, len(cfg.estimators), "estimator"):
        keep(name, arrays)
        runs[name] = figures
    t_imu = data.imu.t_s
    summary = {
        "scenario": cfg.scenario.name, "seed": cfg.scenario.seed, "duration_s": float(t_imu[-1] - t_imu[0]),
        "reference": "truth" if not data.recorded else ("track" if data.reference is not None else "none"),
        "runs": runs,
    }  # fmt: skip
    notes = [*(truth.notes if truth is not None else ()), *data.notes]
    if notes:
        summary["notes"] = notes
    return summary


def write_bundle(cfg, out_dir: Path, produce: Callable[[Callable[[str, dict], object]], dict], report: bool = True) -> dict:
    """Write a results bundle: ``config.json``, the arrays ``produce(keep)`` hands to ``keep``,
    ``summary.json`` from what it returns, and (with ``report``) the figures and
    ``report.html`` (:func:`aidnav.report.write_report`; a failed report fails the run). A
    failure leaves ``FAILED.json`` saying why (:meth:`ResultsBundle.fail`) and is raised.

    Returns
    -------
    dict
        The summary.
    """
    bundle = ResultsBundle(Path(out_dir))
    try:
        bundle.write_config(scenario_to_dict(cfg))
        summary = produce(lambda name, arrays: bundle.write_arrays(name, **arrays))
        bundle.write_summary(summary)
        if report:
            from aidnav.report import write_report  # matplotlib: loaded only to draw the report

            write_report(Path(out_dir))
        return summary
    except BaseException as exc:
        bundle.fail(exc)
        raise


def run_scenario(cfg, out_dir: Path, report: bool = True) -> dict:
    """Run a scenario end to end and write its results bundle (:func:`write_bundle`): each
    estimator's arrays are written as soon as it finishes.

    Returns
    -------
    dict
        The content of ``summary.json``.
    """
    return write_bundle(cfg, out_dir, lambda keep: execute(cfg, keep), report)


SIMULATE_FORMATS = ("csv", "hdf5")
"""File formats of ``aidnav simulate``: one CSV per record, or every record in ``sensors.h5``."""


def simulate_scenario(cfg, out_dir: Path, file_format: str = "csv") -> dict[str, Path]:
    """``aidnav simulate``: write the simulated sensor data and the truth as CSV files or one HDF5 file.

    The truth is written at the IMU's tagged times; see :mod:`aidnav.io.export` for the
    formats (read back by :func:`aidnav.io.export.read_sensor_file`).

    Parameters
    ----------
    cfg : ScenarioConfig
    out_dir : Path
        Output folder, created if missing.
    file_format : {"csv", "hdf5"}
        ``csv``: one file per record plus ``manifest.json`` and ``README.txt``;
        ``hdf5``: every record in ``out_dir/sensors.h5``.

    Returns
    -------
    written : dict
        ``kind -> path`` of every file written (``{"hdf5": path}`` for HDF5).
    notes : tuple of str
        :attr:`Truth.notes` of the simulated world.
    """
    if file_format not in SIMULATE_FORMATS:
        raise ConfigError(f"format: expected one of {list(SIMULATE_FORMATS)}, got {file_format!r}")
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    records = dict(truth=data.truth_at_imu.motion, imu=data.imu, gradiometer=data.gradiometer, baro=data.baro, fixes=data.fixes,
                   odometer=data.odometer, fix_velocity=data.gnss_velocity)  # fmt: skip
    if file_format == "hdf5":
        return {"hdf5": write_sensor_hdf5(Path(out_dir) / "sensors.h5", **records)}, truth.notes
    return write_sensor_csvs(out_dir, **records), truth.notes
