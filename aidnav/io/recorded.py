"""Recorded scenarios: read the ``[data]`` files, fix the IMU time base, cut at the alignment.

:func:`read_recorded` reads the files of the ``[data]`` section of a scenario
(:mod:`aidnav.io.schema_data`); the pipeline aligns them (:func:`aidnav.pipeline.load_recorded`:
:func:`aidnav.ins.alignment.coarse_alignment` or :func:`~aidnav.ins.alignment.given_attitude`)
and :func:`recorded_data` turns them into a :class:`RecordedData`: the records the
estimators take (IMU, fixes, baro, gradiometer), the reference track to score against, the
fix lever arm and the initial navigation state with its covariance.

Steps
-----
1. Resolve every file relative to the scenario folder (:func:`resolve_data_file`).
2. Read the IMU (:func:`aidnav.io.readers.read_imu_log` or
   :func:`aidnav.io.export.read_sensor_csv`), add ``time_offset_s``, optionally replace
   the tags by a uniform clock (:func:`uniform_clock`) and keep the ``start_s`` / ``end_s``
   window.
3. Read the fixes (RTKLIB ``.pos`` or aidnav CSV), scale their sigmas; their velocity (for
   the alignment) is differenced from the positions or, with ``velocity = "receiver"``,
   the file's own.
4. Align: the static window, levelling and GNSS-course heading give the state at the end
   of the static window; the IMU record is cut to start there (an estimator's initial
   state is at ``imu.t_s[0]``) and to last at most ``scenario.duration_s``. With
   ``remove_static_gyro_bias`` the static mean gyro output is subtracted from every sample.
   With ``[data.initial] source = "reference"`` the initial state is instead the reference
   truth's at the first IMU sample (the files of ``aidnav simulate``), without a covariance.
5. Read the reference and interpolate it (cubic Hermite in position with its velocities)
   to the IMU times it covers.

Times stay on the recording's scale (GPST seconds since 1970 for RTKLIB files);
``RecordedData.t0_s`` is the first IMU time, for plots in seconds from the start.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import ValidationError
from scipy.interpolate import CubicHermiteSpline
from scipy.spatial.transform import Rotation, Slerp

from aidnav import frames, units
from aidnav.errors import ConfigError, DataError, field_error
from aidnav.ins.alignment import Alignment, gnss_velocity
from aidnav.io.export import read_fix_velocity, read_sensor_file
from aidnav.io.readers import ImuLogSpec, read_fix_arrays, read_imu_arrays, read_imu_log, read_rtklib_pos, read_track_arrays
from aidnav.io.receivers import read_nmea, read_ubx_nav_pvt
from aidnav.io.scenario import format_validation_error
from aidnav.io.schema_data import QUALITY_NAMES, ImuDataConfig
from aidnav.records import BaroSamples, GnssVelocity, GradiometerSamples, ImuSamples, PositionFixes, Trajectory, WheelSpeeds

__all__ = [
    "RecordedData",
    "RecordedFiles",
    "ReferenceTrack",
    "initial_covariance",
    "interpolate_track",
    "read_recorded",
    "recorded_data",
    "resolve_data_file",
    "uniform_clock",
]

MAX_CLOCK_RESIDUAL_STEPS = 0.5
"""Largest tag residual from the uniform clock accepted by :func:`uniform_clock` [median steps]."""
REFERENCE_GAP_STEPS = 1.5
"""A reference gap longer than this many median epochs is not interpolated across."""


@dataclass(frozen=True, eq=False)
class ReferenceTrack:
    """A reference trajectory at the IMU times it covers (read-only arrays).

    Attributes
    ----------
    t_s : (m,) IMU times covered [s]
    k : (m,) int, their IMU sample indices
    r_e : (m, 3) position of the reference point [m], ECEF
    v_e : (m, 3) its velocity relative to the Earth [m/s], ECEF
    lever_arm_b_m : (3,) reference point relative to the IMU, body axes [m]: an estimate is
        compared as ``r_hat_e + C_hat_eb @ lever_arm_b_m`` (the velocity lever term
        ``C_eb (omega_eb_b x l)`` is below 1 cm/s for a lever of decimetres)
    """

    t_s: np.ndarray
    k: np.ndarray
    r_e: np.ndarray
    v_e: np.ndarray
    lever_arm_b_m: np.ndarray

    def __post_init__(self):
        for name in ("t_s", "k", "r_e", "v_e", "lever_arm_b_m"):
            a = np.array(getattr(self, name), dtype=np.int64 if name == "k" else float)
            a.setflags(write=False)
            object.__setattr__(self, name, a)


@dataclass(frozen=True, eq=False)
class RecordedData:
    """The records of a recorded scenario, ready for the estimators.

    Attributes
    ----------
    imu : ImuSamples
        Starting at the alignment instant (``initial.t_s[0] == imu.t_s[0]``), static gyro
        mean removed if so configured.
    fixes : PositionFixes or None
        Antenna positions with their (scaled) sigmas, without those inside the
        ``sensors.fixes.outages_s`` windows (seconds from ``imu.t_s[0]``).
    baro, gradiometer : optional records
    reference : ReferenceTrack or None
    fix_lever_arm_b_m : (3,) ndarray
        Antenna relative to the IMU, body axes [m] (``EkfSettings.fix_lever_arm_b_m``).
    initial : Trajectory
        Initial navigation state of the IMU at ``imu.t_s[0]``.
    P_nav : (9, 9) ndarray or None
        Its covariance, ``(dr, dv, psi)`` in ECEF [m, m/s, rad]; None when the state is the
        reference's (``[data.initial] source = "reference"``: the filters keep their own ``P0``).
    alignment : Alignment or None
        The full alignment result (static window, angles, sigmas); None without alignment.
    gyro_bias_removed_b_radps : (3,) ndarray
        Subtracted from every gyro sample [rad/s], body axes (zeros if none).
    time_offset_s : float
        Offset added to the IMU tags [s].
    t0_s : float
        First IMU time [s].
    velocity : GnssVelocity or None
        Antenna velocities of the fix source (from the receiver or differenced).
    notes : tuple of str
        What the readers skipped (partial lines), one line each.
    receiver_velocity : GnssVelocity or None
        The receiver's own antenna velocities (RTKLIB ``vn, ve, vu``, or the velocity columns
        of an aidnav fixes file), whatever the alignment uses; None when the fix file has none
        (the ``gnss_velocity`` aid).
    odometer : WheelSpeeds or None
        The ``[data.odometer]`` record (the ``odometer`` aid).
    """

    imu: ImuSamples
    fixes: PositionFixes | None
    baro: BaroSamples | None
    gradiometer: GradiometerSamples | None
    reference: ReferenceTrack | None
    fix_lever_arm_b_m: np.ndarray
    initial: Trajectory
    P_nav: np.ndarray
    alignment: Alignment | None
    gyro_bias_removed_b_radps: np.ndarray
    time_offset_s: float
    t0_s: float
    velocity: GnssVelocity | None = None
    notes: tuple[str, ...] = ()
    receiver_velocity: GnssVelocity | None = None
    odometer: WheelSpeeds | None = None

    def __post_init__(self):
        for name in ("fix_lever_arm_b_m", "P_nav", "gyro_bias_removed_b_radps"):
            if getattr(self, name) is None:
                continue
            a = np.array(getattr(self, name), dtype=float)
            a.setflags(write=False)
            object.__setattr__(self, name, a)


def resolve_data_file(key: str, file: str, base_dir) -> Path:
    """The file of a ``[data.*]`` table: absolute as given, else relative to ``base_dir``.

    Raises
    ------
    ConfigError
        No such file, or a directory; the message names the key and the resolved path.
    """
    p = Path(file)
    path = p if p.is_absolute() else Path(base_dir) / p
    if not path.is_file():
        what = "a directory" if path.is_dir() else "no such file"
        raise ConfigError(f"data.{key}.file: expected an existing file, got {file!r} (resolved to {str(path.resolve())!r}: {what})")
    return path


def uniform_clock(t_s) -> np.ndarray:
    """Replace jittered sample tags by the least-squares straight line through them.

    A sensor sampling on its own clock and logged with quantised or jittered tags has its
    true sample instants on a line ``t = a + b n``; integrating with the jittered steps
    would turn every step error ``d dt`` into a velocity error ``f d dt`` (1 cm/s for 1 ms
    against gravity). Each step is counted as ``round(dt / mean step)`` sample periods (so a
    dropped sample keeps its slot; the median of steps quantised to 1 ms can be a whole
    millisecond off the period), and the line is fitted to the tags. A clock whose rate
    drifts is not one line: keep its tags (``uniform_clock = false``, the integration takes
    the actual steps).

    Parameters
    ----------
    t_s : (n,) array_like
        Strictly increasing tags [s].

    Returns
    -------
    (n,) ndarray
        The fitted instants [s].

    Raises
    ------
    DataError
        A tag further than :data:`MAX_CLOCK_RESIDUAL_STEPS` mean steps from the line (the
        tags do not come from one uniform clock); the message gives the range of the rate
        over ten equal stretches of the record.
    """
    t = np.asarray(t_s, dtype=float)
    dt = np.diff(t)
    step = float(t[-1] - t[0]) / (len(t) - 1)
    n = np.concatenate([[0.0], np.cumsum(np.maximum(np.round(dt / step), 1.0))])
    t_rel = t - t[0]
    b, a = np.polyfit(n, t_rel, 1)
    resid = t_rel - (a + b * n)
    k = int(np.argmax(np.abs(resid)))
    if abs(resid[k]) > MAX_CLOCK_RESIDUAL_STEPS * step:
        edges = np.linspace(0, len(t) - 1, 11).astype(int)
        rates = np.diff(n[edges]) / np.diff(t[edges])
        raise field_error(
            "data.imu.uniform_clock",
            f"tags within {MAX_CLOCK_RESIDUAL_STEPS} steps ({MAX_CLOCK_RESIDUAL_STEPS * step:.3g} s) of one uniform clock",
            f"sample {k} off by {resid[k]:.3g} s; the rate drifts between {rates.min():.4g} and {rates.max():.4g} Hz over tenths "
            "of the record (keep the tags: uniform_clock = false)",
            DataError,
        )
    return t[0] + a + b * n


def initial_covariance(P0, P_nav) -> np.ndarray:
    """``P0`` of a filter with its navigation block (the first 9 states) replaced by ``P_nav``.

    The cross-covariances of the navigation states with the others are set to zero.
    """
    P = np.array(P0, dtype=float, copy=True)
    P[:9, :] = 0.0
    P[:, :9] = 0.0
    P[:9, :9] = P_nav
    return P


# ----------------------------------------------------------------------------- readers


def _read_imu(cfg, base_dir) -> tuple[ImuSamples, tuple[str, ...]]:
    """The IMU record of ``[data.imu]`` and notes on what was skipped."""
    path = resolve_data_file("imu", cfg.file, base_dir)
    notes: tuple[str, ...] = ()
    if cfg.format in ("imu-log", "arrays"):
        spec = ImuLogSpec(
            time_column=cfg.time_column,
            accel_columns=cfg.accel_columns,
            gyro_columns=cfg.gyro_columns,
            accel_unit=cfg.accel_unit,
            gyro_unit=cfg.gyro_unit,
            time_unit=cfg.time_unit,
            seconds_per_count=cfg.seconds_per_count,
            time_origin_s=cfg.time_origin_s,
            time_offset_s=cfg.time_offset_s,
            tag_file=None if cfg.tag_file is None else resolve_data_file("imu", cfg.tag_file, base_dir),
            sensor_to_body_rpy_deg=cfg.sensor_to_body_rpy_deg,
            column_names=cfg.column_names,
            max_gap_factor=cfg.max_gap_factor,
        )
        imu, info = (read_imu_log if cfg.format == "imu-log" else read_imu_arrays)(path, spec)
        if info.skipped_lines:
            notes = (f"data.imu: skipped {len(info.skipped_lines)} partial line(s) of {path.name}: {list(info.skipped_lines)}",)
    else:
        raw = read_sensor_file(path, "imu")
        imu = ImuSamples(raw.t_s + cfg.time_offset_s, raw.f_b, raw.omega_ib_b)
    t = uniform_clock(imu.t_s) if cfg.uniform_clock else imu.t_s
    keep = np.ones(len(t), bool)
    if cfg.start_s is not None:
        keep &= t - t[0] >= cfg.start_s
    if cfg.end_s is not None:
        keep &= t - t[0] <= cfg.end_s
    if keep.sum() < 2:
        raise field_error("data.imu.start_s", f"a window holding IMU samples (record of {t[-1] - t[0]:.6g} s)", (cfg.start_s, cfg.end_s))
    return ImuSamples(t[keep], imu.f_b[keep], imu.omega_ib_b[keep]), notes


def read_imu_table(cfg, base_dir) -> ImuSamples:
    """The IMU record of one ``[data.imu]`` table (:class:`aidnav.io.schema_data.ImuDataConfig`),
    its ``file`` relative to ``base_dir``."""
    return _read_imu(cfg, base_dir)[0]


def read_imu_options(path, options: dict | None = None) -> ImuSamples:
    """The IMU log at ``path`` (as given: absolute or from the working folder) read through a
    ``[data.imu]`` table of ``options``.

    Without ``format``: ``imu-log`` when ``time_column`` is given, else ``aidnav-csv`` (the
    files of ``aidnav simulate``).

    Raises
    ------
    ConfigError
        An option ``[data.imu]`` does not accept, named ``imu.<key>``.
    DataError
        What the reader rejects (naming the file, line and column).
    """
    opts = dict(options or {})
    opts.setdefault("format", "imu-log" if "time_column" in opts else "aidnav-csv")
    try:
        cfg = ImuDataConfig.model_validate({"file": str(path), **opts})
    except ValidationError as exc:
        raise ConfigError("imu." + format_validation_error(exc)) from None
    return read_imu_table(cfg, Path.cwd())


def _solution(key: str, cfg, path: Path):
    """The fixes and solution info of a receiver's file, the statuses of ``cfg.quality`` kept."""
    if cfg.format == "rtklib-pos":
        return read_rtklib_pos(path, quality=tuple(cfg.quality))
    fixes, info = read_ubx_nav_pvt(path) if cfg.format == "ubx" else read_nmea(path, cfg.sigma_m, cfg.date)
    keep = np.isin(info.quality, cfg.quality)
    if not keep.any():
        raise field_error(f"data.{key}.quality", f"statuses with epochs in {path.name} ({sorted(set(info.quality.astype(int).tolist()))})", list(cfg.quality), DataError)
    return fixes.take(keep), info.take(keep)


def _scaled_sigmas(cfg, fixes: PositionFixes, quality) -> PositionFixes:
    """The fixes with ``max(floor, sigma * sigma_scale * quality_sigma_scale[Q])`` per axis,
    ``sigma`` the file's or ``sigma_m``, and ``time_offset_s`` added to the times."""
    sigma = fixes.sigma_n_m if cfg.sigma_m is None else np.broadcast_to(np.asarray(cfg.sigma_m, dtype=float), fixes.sigma_n_m.shape)
    factor = np.full(len(fixes), float(cfg.sigma_scale))
    if quality is not None:
        for name, k in cfg.quality_sigma_scale.items():
            factor[quality == QUALITY_NAMES[name]] *= k
    return PositionFixes(fixes.t_s + cfg.time_offset_s, fixes.r_e, np.maximum(sigma * factor[:, None], cfg.sigma_floor_m))


def _receiver_velocity(cfg, base_dir) -> GnssVelocity | None:
    """The receiver velocities of a ``[data.fixes]`` RTKLIB file (at the kept epochs) or aidnav
    fixes file (its velocity columns), with the fixes' ``time_offset_s``, or None."""
    if cfg is not None and cfg.format in ("aidnav-csv", "aidnav-hdf5"):
        v = read_fix_velocity(resolve_data_file("fixes", cfg.file, base_dir))
        return None if v is None else GnssVelocity(v.t_s + cfg.time_offset_s, v.v_n_mps, v.sigma_v_n_mps)
    if cfg is None or cfg.format != "rtklib-pos":
        return None
    fixes, info = _solution("fixes", cfg, resolve_data_file("fixes", cfg.file, base_dir))
    if not info.has_velocity or not np.isfinite(info.v_n_mps).all():
        return None
    fixes = PositionFixes(fixes.t_s + cfg.time_offset_s, fixes.r_e, fixes.sigma_n_m)
    return gnss_velocity(fixes, info.v_n_mps, info.sigma_v_n_mps)


def _read_track(key: str, cfg, base_dir, receiver_velocity: bool = True):
    """Positions (PositionFixes) and velocities (GnssVelocity) of a fixes or reference table:
    the receiver's velocities when asked for and present, else differenced positions. The
    sigmas and times of ``[data.fixes]`` are adjusted as it says (:func:`_scaled_sigmas`)."""
    path = resolve_data_file(key, cfg.file, base_dir)
    if cfg.format in ("rtklib-pos", "ubx", "nmea"):
        fixes, info = _solution(key, cfg, path)
        if key == "fixes":
            fixes = _scaled_sigmas(cfg, fixes, info.quality)
        v = info.v_n_mps if info.has_velocity and receiver_velocity else None
        return fixes, gnss_velocity(fixes, v, info.sigma_v_n_mps if v is not None else None)
    if cfg.format == "arrays":
        fixes = read_fix_arrays(path, cfg.time_column, cfg.position_columns, cfg.position_frame, cfg.sigma_columns, cfg.sigma_m)
        fixes = _scaled_sigmas(cfg, fixes, None)
        return fixes, gnss_velocity(fixes)
    fixes = _scaled_sigmas(cfg, read_sensor_file(path, "fixes"), None)
    v = read_fix_velocity(path) if receiver_velocity else None
    return fixes, gnss_velocity(fixes, *((v.v_n_mps, v.sigma_v_n_mps) if v is not None else ()))


def interpolate_track(t_ref_s, r_e, v_e, t_s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions and velocities of a track at the times ``t_s`` it covers.

    Cubic Hermite interpolation through the positions with the velocities as slopes (exact
    for a constant acceleration between epochs; linear interpolation would err by
    ``a dt^2 / 8``, 1.6 cm at 2 m/s^2 and 4 Hz). Times outside the track or inside one of its
    gaps (a step above :data:`REFERENCE_GAP_STEPS` median steps) are not covered.

    Parameters
    ----------
    t_ref_s : (m,) epochs of the track [s]
    r_e, v_e : (m, 3) its positions [m] and velocities [m/s]
    t_s : (n,) query times [s], increasing

    Returns
    -------
    index : (k,) int
        Indices into ``t_s`` of the covered times.
    r_e, v_e : (k, 3) ndarray
        Interpolated position and velocity there.

    Raises
    ------
    DataError
        Fewer than two epochs, or no covered time.
    """
    t_ref = np.asarray(t_ref_s, dtype=float)
    t = np.asarray(t_s, dtype=float)
    if len(t_ref) < 2:
        raise field_error("data.reference", "at least 2 epochs", len(t_ref), DataError)
    spline = CubicHermiteSpline(t_ref, np.asarray(r_e, dtype=float), np.asarray(v_e, dtype=float), axis=0)
    dt = np.diff(t_ref)
    covered = (t >= t_ref[0]) & (t <= t_ref[-1])
    for g in np.flatnonzero(dt > REFERENCE_GAP_STEPS * np.median(dt)):
        covered &= ~((t > t_ref[g]) & (t < t_ref[g + 1]))
    k = np.flatnonzero(covered)
    if len(k) == 0:
        raise field_error("data.reference", "a track overlapping the query times", f"[{t_ref[0]!r}, {t_ref[-1]!r}] s", DataError)
    return k, spline(t[k]), spline.derivative()(t[k])


def _reference_track(cfg, base_dir) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """The ``[data.reference]`` track at its epochs: time [s], ECEF position [m] and velocity
    [m/s], and the body-to-ECEF attitude (None for a track without one)."""
    if cfg.format in ("rtklib-pos", "ubx"):
        track, velocity = _read_track("reference", cfg, base_dir)
        return track.t_s, track.r_e, np.einsum("nij,nj->ni", frames.C_en_at(track.r_e), velocity.v_n_mps), None
    path = resolve_data_file("reference", cfg.file, base_dir)
    if cfg.format != "arrays":
        truth = read_sensor_file(path, "truth")
        return truth.t_s, truth.r_e, truth.v_e, truth.C_eb
    track = read_track_arrays(path, cfg.time_column, cfg.position_columns, cfg.position_frame, v_n_mps=cfg.velocity_columns, rpy_deg=cfg.rpy_columns)
    C_en = frames.C_en_at(track.r_e)
    v_n = track.columns["v_n_mps"]
    if v_n is None:
        v_n = gnss_velocity(PositionFixes(track.t_s, track.r_e, np.ones_like(track.r_e))).v_n_mps
    rpy = track.columns["rpy_deg"]
    C_eb = None if rpy is None else C_en @ frames.C_nb_from_euler(*(rpy * units.DEG).T)
    return track.t_s, track.r_e, np.einsum("nij,nj->ni", C_en, v_n), C_eb


def _reference(cfg, track, imu: ImuSamples) -> ReferenceTrack:
    """The ``[data.reference]`` track (:func:`_reference_track`) at the IMU times it covers."""
    t_ref, r_e, v_e, _ = track
    k, r, v = interpolate_track(t_ref, r_e, v_e, imu.t_s)
    return ReferenceTrack(imu.t_s[k], k, r, v, np.asarray(cfg.lever_arm_b_m, dtype=float))


def _reference_state(track, imu: ImuSamples) -> Trajectory:
    """The state of a reference track with attitude (:func:`_reference_track`) at the first IMU
    sample: position and velocity by cubic Hermite interpolation (:func:`interpolate_track`),
    attitude by spherical linear interpolation between the neighbouring epochs."""
    t_ref, r_e, v_e, C_eb = track
    t0 = float(imu.t_s[0])
    if not t_ref[0] <= t0 <= t_ref[-1]:
        raise field_error("data.reference", f"a track covering the first IMU sample t = {t0!r} s", f"[{t_ref[0]!r}, {t_ref[-1]!r}] s", DataError)
    _, r, v = interpolate_track(t_ref, r_e, v_e, np.array([t0]))
    j = int(np.clip(np.searchsorted(t_ref, t0), 1, len(t_ref) - 1))
    slerp = Slerp(t_ref[j - 1 : j + 1], Rotation.from_matrix(C_eb[j - 1 : j + 1]))
    return Trajectory(np.array([t0]), r, v, slerp([t0]).as_matrix())


def _read_optional(key: str, cfg, base_dir):
    """The ``baro``, ``gradiometer`` or ``odometer`` record of a ``[data.<key>]`` table (None without one)."""
    return read_sensor_file(resolve_data_file(key, cfg.file, base_dir), key) if cfg is not None else None


def _without_outages(fixes: PositionFixes | None, outages_s, t0_s: float) -> PositionFixes | None:
    """The fixes outside the ``sensors.fixes.outages_s`` windows ``[start_s, end_s)``, in seconds from ``t0_s``."""
    if fixes is None or not outages_s:
        return fixes
    t = fixes.t_s - t0_s
    keep = np.ones(len(fixes), bool)
    for start, end in outages_s:
        keep &= ~((t >= start) & (t < end))
    return fixes.take(keep)


def _cut(imu: ImuSamples, k0: int, duration_s: float) -> ImuSamples:
    """The samples from index ``k0`` on, at most ``duration_s`` of them."""
    k1 = int(np.searchsorted(imu.t_s, float(imu.t_s[k0]) + float(duration_s), side="right"))
    return imu.take(slice(k0, k1))


# ----------------------------------------------------------------------------- loader


@dataclass(frozen=True, eq=False)
class RecordedFiles:
    """What the IMU and fix files of a ``[data]`` section hold, read and time-tagged (:func:`read_recorded`).

    Attributes
    ----------
    imu : ImuSamples
        The whole IMU record (``time_offset_s`` added, the clock made uniform if configured,
        the ``start_s`` / ``end_s`` window kept).
    fixes : PositionFixes or None
        Every antenna position, sigmas scaled.
    velocity : GnssVelocity or None
        Antenna velocities of the fix source (the receiver's or differenced).
    fix_lever_arm_b_m : (3,) ndarray
        Antenna relative to the IMU, body axes [m].
    notes : tuple of str
        What the readers skipped.
    """

    imu: ImuSamples
    fixes: PositionFixes | None
    velocity: GnssVelocity | None
    fix_lever_arm_b_m: np.ndarray
    notes: tuple[str, ...]


def read_recorded(cfg, base_dir=".") -> RecordedFiles:
    """Read the IMU and fix files of a scenario with a ``[data]`` section (steps 1-3 of the module notes).

    Parameters
    ----------
    cfg : aidnav.io.schema.ScenarioConfig
        A validated scenario with ``cfg.data``.
    base_dir : str or Path
        The folder of the scenario file; relative file names are taken from there (not
        needed when the loader has made them absolute with
        :func:`aidnav.io.schema_data.resolve_data_paths`).

    Raises
    ------
    ConfigError
        No ``[data]`` section, a missing file (naming the key and the path), or a sensor
        rate that does not match the recording.
    DataError
        A file the readers reject (file, line and column named).
    """
    data = getattr(cfg, "data", None)
    if data is None:
        raise ConfigError("data: expected a [data] section (a recorded scenario), got none")
    imu, notes = _read_imu(data.imu, base_dir)
    rate = (len(imu) - 1) / float(imu.t_s[-1] - imu.t_s[0])
    if abs(rate / cfg.sensors.imu.rate_hz - 1.0) > 0.05:
        raise field_error("sensors.imu.rate_hz", f"the recorded mean rate {rate:.4g} Hz within 5 %", cfg.sensors.imu.rate_hz)
    fixes = velocity = None
    if data.fixes is not None:
        fixes, velocity = _read_track("fixes", data.fixes, base_dir, data.fixes.velocity == "receiver")
    lever = np.asarray(data.fixes.lever_arm_b_m if data.fixes is not None else (0.0, 0.0, 0.0), dtype=float)
    return RecordedFiles(imu, fixes, velocity, lever, notes)


def recorded_data(cfg, files: RecordedFiles, alignment: Alignment | None, base_dir=".") -> RecordedData:
    """The records the estimators take, from the alignment instant on (steps 4-5 of the module notes).

    Parameters
    ----------
    cfg : aidnav.io.schema.ScenarioConfig
    files : RecordedFiles
        What :func:`read_recorded` read.
    alignment : Alignment or None
        The alignment of ``files`` (:func:`aidnav.ins.alignment.coarse_alignment` or
        :func:`~aidnav.ins.alignment.given_attitude`); None with ``[data.initial] source =
        "reference"``: the initial state is the reference's at the first IMU sample.
    base_dir : str or Path
        As for :func:`read_recorded`.

    Raises
    ------
    ConfigError, DataError
        A missing or rejected baro, gradiometer, odometer or reference file; a reference that
        does not cover the first IMU sample.
    """
    data = cfg.data
    imu, fixes = files.imu, files.fixes
    outages = cfg.sensors.fixes.outages_s
    optional = dict(
        baro=_read_optional("baro", data.baro, base_dir), gradiometer=_read_optional("gradiometer", data.gradiometer, base_dir),
        fix_lever_arm_b_m=files.fix_lever_arm_b_m, time_offset_s=float(data.imu.time_offset_s), velocity=files.velocity, notes=files.notes,
        receiver_velocity=_receiver_velocity(data.fixes, base_dir), odometer=_read_optional("odometer", data.odometer, base_dir),
    )  # fmt: skip
    if alignment is None:
        imu = _cut(imu, 0, cfg.scenario.duration_s)
        track = _reference_track(data.reference, base_dir)
        return RecordedData(
            imu=imu, fixes=_without_outages(fixes, outages, float(imu.t_s[0])), reference=_reference(data.reference, track, imu),
            initial=_reference_state(track, imu), P_nav=None, alignment=None, gyro_bias_removed_b_radps=np.zeros(3),
            t0_s=float(imu.t_s[0]), **optional,
        )  # fmt: skip
    bias = alignment.gyro_static_mean_b_radps if data.alignment.remove_static_gyro_bias else np.zeros(3)
    imu = _cut(imu, int(np.searchsorted(imu.t_s, alignment.t_start_s)), cfg.scenario.duration_s)
    imu = ImuSamples(imu.t_s, imu.f_b, imu.omega_ib_b - bias)
    return RecordedData(
        imu=imu,
        fixes=_without_outages(fixes, outages, float(imu.t_s[0])),
        reference=_reference(data.reference, _reference_track(data.reference, base_dir), imu) if data.reference else None,
        initial=alignment.initial,
        P_nav=alignment.P_nav,
        alignment=alignment,
        gyro_bias_removed_b_radps=bias,
        t0_s=float(imu.t_s[0]),
        **optional,
    )
