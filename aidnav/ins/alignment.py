r"""Coarse alignment and IMU-GNSS time offset for recorded land-vehicle data.

A recording does not come with its initial navigation state: it has to be found from the
data. This module does it in the way a car allows with a consumer IMU (whose gyros cannot
sense the Earth rate through their noise, so no gyrocompassing):

Static window
    The first span inside the IMU record in which the GNSS speed stays below
    ``max_static_speed_mps`` for at least ``min_static_s`` (:func:`detect_static_window`).
Levelling
    The mean specific force over that window is ``f_b = -C_bn g_n``, ``g_n = (0, 0, g)``, so
    ``roll = atan2(-f_y, -f_z)`` and ``pitch = atan2(f_x, hypot(f_y, f_z))`` (:func:`level`).
    A horizontal accelerometer bias ``b`` tilts the solution by ``b / g``, which no static
    data can tell apart; its sigma is an input (the sensor datasheet), the noise of the mean
    comes from the data.
Heading
    Once the vehicle moves, its body forward axis points along the velocity (a car does not
    slide sideways, up to a sideslip of a fraction of a degree). The heading of the GNSS
    velocity at the first fixes above ``min_course_speed_mps`` is carried back to the start
    instant through the attitude change the gyros measured (static mean removed), and
    averaged over ``course_fixes`` fixes (:func:`coarse_alignment`).
Start instant
    The filter starts at the last IMU sample of the static window: the vehicle is still at
    rest (velocity known to the scatter of the GNSS velocity at rest), the levelling is fresh,
    and the heading taken a few seconds later costs only the gyro drift over those seconds.
In motion
    A record that never stops is aligned while it moves (:func:`motion_alignment`), at the
    first moving GNSS epoch: over the next ``course_fixes`` epochs the velocity increments the
    GNSS measured, ``dv_n - g_n dt``, equal the specific force the accelerometers integrated,
    carried to the start body axes by the gyros; and the body forward axis points along the
    velocity. Both vector sets fix the attitude (Wahba's problem, solved by SVD), the gravity
    one the tilt and the forward one the heading. Coriolis and transport-rate terms (below
    1e-3 m/s^2 on land) are neglected.
Course speed
    The course of one GNSS velocity has the sigma ``sigma_v_h / speed``. Without a configured
    ``min_course_speed_mps`` the threshold is the speed at which that sigma is
    :data:`AUTO_COURSE_SIGMA_RAD` for the median horizontal velocity sigma of the record
    (:func:`course_speed_threshold`): 0.8 m/s for RTK positions differenced at 4 Hz (walking
    speed), several m/s for a single-point receiver.

Initial sigmas
--------------
* position: the GNSS sigma at the start plus the lever-arm transfer error ``|l| sigma_psi``;
* velocity: the scatter of the GNSS velocity over the static window (the vehicle is at rest);
* tilt: ``sqrt(sigma_f_mean^2 + sigma_b^2) / g``, with the noise of the mean from 1 s block
  means (engine vibration is coloured, so the sample scatter over sqrt(N) would be too
  small);
* heading: course noise ``sigma_v / speed`` averaged over the fixes used, the sideslip
  allowance and the residual gyro bias times the time from the start to the course fixes.

Time offset
-----------
IMU samples are tagged when logged, GNSS epochs when measured; :func:`estimate_time_offset`
finds ``offset_s`` with ``t_true = t_tag + offset_s`` for the IMU. It compares, over
non-overlapping windows of ``window_s``, the change of the GNSS course with the integrated
IMU rate about the vertical (for a land vehicle the course follows the yaw), and minimises
the least-squares misfit of ``d_course = s d_yaw(offset) + c dt`` over the offset (scale ``s``
and rate bias ``c`` solved for at each trial). The sigma follows from the curvature of the
misfit (Gauss-Newton), with the lag-one correlation of the residuals of windows that share
an epoch.

The offset is measured against the time base of the velocities given: a receiver whose
velocity comes out of a filter with dynamics (RTKLIB kinematic mode) may report it late
relative to its positions. Velocities differenced from the positions
(:func:`gnss_velocity` without receiver velocities; central differences, no lag) give the
offset relative to the positions, which is what a position-aided filter needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from aidnav import frames
from aidnav.errors import DataError, field_error
from aidnav.gravity import NormalField, gravity
from aidnav.records import GnssVelocity, ImuSamples, PositionFixes, Trajectory

__all__ = [
    "Alignment",
    "TimeOffset",
    "coarse_alignment",
    "course_speed_threshold",
    "detect_static_window",
    "given_attitude",
    "motion_alignment",
    "estimate_time_offset",
    "gnss_velocity",
    "level",
    "navigation_covariance_e",
]

AUTO_COURSE_SIGMA_RAD = 0.05
"""Course sigma of one GNSS epoch at the automatic course-speed threshold [rad] (2.9 deg)."""
MIN_SIGMA_V_MPS = 1e-3
"""Floor of the initial velocity sigma at rest [m/s]."""
DEFAULT_SIGMA_V_MPS = 0.1
"""Velocity sigma taken where a receiver gives velocities without sigmas [m/s]."""


# ----------------------------------------------------------------------------- GNSS velocity


def gnss_velocity(fixes: PositionFixes, v_n_mps=None, sigma_v_n_mps=None) -> GnssVelocity:
    """The antenna velocity: the receiver's (e.g. RTKLIB ``vn, ve, vu``) or differenced fixes.

    Parameters
    ----------
    fixes : PositionFixes
    v_n_mps, sigma_v_n_mps : (n, 3) array_like, optional
        Receiver velocities and sigmas at the fix epochs (NED); missing sigmas are
        :data:`DEFAULT_SIGMA_V_MPS`. Without velocities (or with a non-finite one) the velocity
        is the central difference of the positions (one-sided at the ends), its sigma
        ``sqrt(2) sigma_r / (t_{k+1} - t_{k-1})``.

    Raises
    ------
    DataError
        Fewer than two fixes, or velocities of the wrong shape.
    """
    n = len(fixes)
    if n < 2:
        raise field_error("fixes", "at least 2 fixes for a velocity", n, DataError)
    if v_n_mps is not None:
        v = np.asarray(v_n_mps, dtype=float)
        s = np.asarray(sigma_v_n_mps, dtype=float) if sigma_v_n_mps is not None else np.full_like(v, np.nan)
        if v.shape != (n, 3) or s.shape != (n, 3):
            raise field_error("v_n_mps", f"({n}, 3) velocities and sigmas at the fix epochs", (v.shape, s.shape), DataError)
        if np.isfinite(v).all():
            return GnssVelocity(fixes.t_s, v, np.where(np.isfinite(s), s, DEFAULT_SIGMA_V_MPS))
    C_ne = np.swapaxes(frames.C_en_at(fixes.r_e), 1, 2)
    t = fixes.t_s
    i0 = np.clip(np.arange(n) - 1, 0, n - 1)
    i1 = np.clip(np.arange(n) + 1, 0, n - 1)
    dt = (t[i1] - t[i0])[:, None]
    v = np.einsum("nij,nj->ni", C_ne, fixes.r_e[i1] - fixes.r_e[i0]) / dt
    sigma = np.sqrt(fixes.sigma_n_m[i0] ** 2 + fixes.sigma_n_m[i1] ** 2) / dt
    return GnssVelocity(t, v, sigma)


# ----------------------------------------------------------------------------- static window


def detect_static_window(t_s, speed_mps, *, max_speed_mps: float = 0.05, min_duration_s: float = 5.0) -> tuple[float, float]:
    """The first span in which the speed stays below ``max_speed_mps`` for ``min_duration_s``.

    Parameters
    ----------
    t_s : (n,) array_like
        Epochs of the speed samples [s].
    speed_mps : (n,) array_like
        Speed over ground [m/s] (e.g. :attr:`GnssVelocity.speed_mps`).
    max_speed_mps : float
        Largest speed counted as rest [m/s].
    min_duration_s : float
        Shortest accepted window [s].

    Returns
    -------
    (t_start_s, t_end_s) : the first and the last epoch of the window [s].

    Raises
    ------
    DataError
        No such window.
    """
    window = _static_window(t_s, speed_mps, max_speed_mps, min_duration_s)
    if window is not None:
        return window
    raise field_error(
        "static window", f"a span of >= {min_duration_s} s with the speed below {max_speed_mps} m/s", "none in the record", DataError
    )


def _static_window(t_s, speed_mps, max_speed_mps: float, min_duration_s: float) -> tuple[float, float] | None:
    t = np.asarray(t_s, dtype=float)
    still = np.asarray(speed_mps, dtype=float) < max_speed_mps
    edges = np.flatnonzero(np.diff(np.concatenate([[0], still.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2] - 1):
        if t[b] - t[a] >= min_duration_s:
            return float(t[a]), float(t[b])
    return None


def course_speed_threshold(velocity: GnssVelocity, max_static_speed_mps: float = 0.05) -> float:
    """Speed above which the GNSS course is the body heading [m/s] (module notes, "Course speed").

    ``median(sigma_v_h) / AUTO_COURSE_SIGMA_RAD``, at least twice ``max_static_speed_mps``.
    """
    sigma_h = np.hypot(velocity.sigma_v_n_mps[:, 0], velocity.sigma_v_n_mps[:, 1])
    return float(max(np.median(sigma_h) / AUTO_COURSE_SIGMA_RAD, 2.0 * max_static_speed_mps))


def level(f_b) -> tuple[float, float]:
    """Roll and pitch [rad] of a body at rest from its mean specific force ``f_b`` (3,) [m/s^2]."""
    f = np.asarray(f_b, dtype=float)
    return float(np.arctan2(-f[1], -f[2])), float(np.arctan2(f[0], np.hypot(f[1], f[2])))


def _block_mean_sigma(x: np.ndarray, t: np.ndarray, block_s: float = 1.0) -> np.ndarray:
    """Sigma of the mean of ``x`` (m, 3) from the scatter of its ``block_s`` block means."""
    edges = np.arange(t[0], t[-1] + 1e-9, block_s)
    idx = np.searchsorted(t, edges)
    means = np.array([x[a:b].mean(axis=0) for a, b in zip(idx[:-1], idx[1:]) if b > a])
    if len(means) < 2:
        return x.std(axis=0) / np.sqrt(max(len(x), 1))
    return means.std(axis=0, ddof=1) / np.sqrt(len(means))


def _relative_rotations(imu: ImuSamples, k0: int, k1: int, bias_b: np.ndarray) -> np.ndarray:
    """``C_b0_bk`` (k1 - k0 + 1, 3, 3): body attitude at samples k0..k1 relative to sample k0,
    from the bias-corrected gyro (trapezoidal rate per step, rotation-vector update)."""
    w = imu.omega_ib_b[k0 : k1 + 1] - bias_b
    dt = np.diff(imu.t_s[k0 : k1 + 1])[:, None]
    steps = Rotation.from_rotvec(0.5 * (w[1:] + w[:-1]) * dt).as_matrix()
    out = np.empty((len(w), 3, 3))
    out[0] = np.eye(3)
    for i, step in enumerate(steps):
        out[i + 1] = out[i] @ step
    return out


def navigation_covariance_e(r_e, sigma_pos_n_m, sigma_vel_n_mps, sigma_att_n_rad) -> np.ndarray:
    """(9, 9) covariance of ``(dr, dv, psi)`` in ECEF from independent NED sigmas at ``r_e``.

    The attitude sigmas are those of the NED components of the error angle ``psi`` (north
    and east tilt, down = heading).
    """
    C = frames.C_en_at(np.reshape(r_e, (1, 3)))[0]
    P = np.zeros((9, 9))
    for k, s in enumerate((sigma_pos_n_m, sigma_vel_n_mps, sigma_att_n_rad)):
        blk = slice(3 * k, 3 * k + 3)
        P[blk, blk] = C @ np.diag(np.square(np.broadcast_to(np.asarray(s, dtype=float), (3,)))) @ C.T
    return 0.5 * (P + P.T)


@dataclass(frozen=True, eq=False)
class Alignment:
    """Result of :func:`coarse_alignment`.

    Attributes
    ----------
    initial : Trajectory
        One record: the navigation state of the IMU at ``t_start_s``.
    P_nav : (9, 9) ndarray
        Covariance of ``(dr, dv, psi)`` [m, m/s, rad], ECEF (the EKF's navigation blocks).
    sigma_pos_n_m, sigma_vel_n_mps : (3,) ndarray
        One-sigma per NED axis [m], [m/s].
    sigma_att_n_rad : (3,) ndarray
        One-sigma of the error angle about north, east, down [rad] (tilts, heading).
    roll_rad, pitch_rad, heading_rad : float
        Attitude at the start instant [rad].
    static_window_s : (float, float) or None
        First and last GNSS epoch of the static window [s]; None for an alignment in motion or
        a given attitude.
    course_t_s : (m,) ndarray
        Epochs of the GNSS velocities the heading was taken from [s].
    gyro_static_mean_b_radps : (3,) ndarray
        Mean gyro output over the static window (bias plus Earth rate) [rad/s], body axes
        (zeros without a static window).
    f_static_mean_b_mps2 : (3,) ndarray
        Mean specific force over the static window [m/s^2], body axes (NaN without one).
    """

    initial: Trajectory
    P_nav: np.ndarray
    sigma_pos_n_m: np.ndarray
    sigma_vel_n_mps: np.ndarray
    sigma_att_n_rad: np.ndarray
    roll_rad: float
    pitch_rad: float
    heading_rad: float
    static_window_s: tuple[float, float] | None
    course_t_s: np.ndarray
    gyro_static_mean_b_radps: np.ndarray
    f_static_mean_b_mps2: np.ndarray

    @property
    def t_start_s(self) -> float:
        """Start instant of the navigation (an IMU sample time) [s]."""
        return float(self.initial.t_s[0])


def coarse_alignment(
    imu: ImuSamples,
    fixes: PositionFixes,
    velocity: GnssVelocity,
    *,
    lever_arm_b_m=(0.0, 0.0, 0.0),
    accel_bias_sigma_mps2: float = 0.0,
    gyro_bias_sigma_radps: float = 0.0,
    max_static_speed_mps: float = 0.05,
    min_static_s: float = 5.0,
    min_course_speed_mps: float | None = None,
    course_fixes: int = 8,
    sideslip_sigma_rad: float = 0.01,
) -> Alignment:
    """Initial state of a land vehicle from its first static window and its first motion, or
    (a record without a static window) from its motion alone (:func:`motion_alignment`).

    Parameters
    ----------
    imu : ImuSamples
        Body-frame samples (forward, right, down), on the GNSS time scale.
    fixes : PositionFixes
        Antenna positions.
    velocity : GnssVelocity
        Antenna velocities (:func:`gnss_velocity`).
    lever_arm_b_m : (3,) array_like
        Antenna position relative to the IMU, body axes [m].
    accel_bias_sigma_mps2 : float
        Sigma of a horizontal accelerometer bias [m/s^2]; it tilts the levelling by ``b / g``.
    gyro_bias_sigma_radps : float
        Sigma of the gyro bias [rad/s], for the heading drift of an alignment in motion.
    max_static_speed_mps, min_static_s : float
        Static-window detection (:func:`detect_static_window`).
    min_course_speed_mps : float, optional
        Speed above which the velocity heading is taken as the body heading [m/s]; None:
        :func:`course_speed_threshold`.
    course_fixes : int
        Number of velocity epochs above that speed averaged for the heading.
    sideslip_sigma_rad : float
        Sigma of the angle between the body forward axis and the velocity [rad].

    Returns
    -------
    Alignment
        The state at the last IMU sample of the static window (at the first moving epoch
        without one).

    Raises
    ------
    DataError
        The IMU not covering the static window, or too few moving epochs after it.
    """
    lever = np.asarray(lever_arm_b_m, dtype=float).reshape(3)
    t_imu = imu.t_s
    if min_course_speed_mps is None:
        min_course_speed_mps = course_speed_threshold(velocity, max_static_speed_mps)
    span = (velocity.t_s >= t_imu[0]) & (velocity.t_s <= t_imu[-1])
    window = _static_window(velocity.t_s[span], velocity.speed_mps[span], max_static_speed_mps, min_static_s)
    if window is None:
        return motion_alignment(
            imu, fixes, velocity, lever_arm_b_m=lever, accel_bias_sigma_mps2=accel_bias_sigma_mps2, gyro_bias_sigma_radps=gyro_bias_sigma_radps,
            min_course_speed_mps=min_course_speed_mps, course_fixes=course_fixes, sideslip_sigma_rad=sideslip_sigma_rad,
        )  # fmt: skip
    t_a, t_b = window
    static = (t_imu >= t_a) & (t_imu <= t_b)
    if static.sum() < 10 or t_imu[static][-1] - t_imu[static][0] < 0.5 * min_static_s:
        raise field_error(
            "imu.t_s", f"samples covering the static window [{t_a!r}, {t_b!r}] s", f"{int(static.sum())} samples", DataError
        )
    k0 = int(np.flatnonzero(static)[-1])
    t0 = float(t_imu[k0])

    # levelling and gyro mean over the static window
    f_mean = imu.f_b[static].mean(axis=0)
    w_mean = imu.omega_ib_b[static].mean(axis=0)
    sigma_f_mean = _block_mean_sigma(imu.f_b[static], t_imu[static])
    sigma_w_mean = _block_mean_sigma(imu.omega_ib_b[static], t_imu[static])
    roll, pitch = level(f_mean)
    C_lev = frames.C_nb_from_euler(roll, pitch, 0.0)[0]

    # heading: velocity course after the window, carried back through the gyros
    moving = np.flatnonzero((velocity.t_s > t_b) & (velocity.speed_mps > min_course_speed_mps) & (velocity.t_s < t_imu[-1]))
    if len(moving) < course_fixes:
        raise field_error(
            "velocity", f"{course_fixes} epochs above {min_course_speed_mps} m/s after the static window", len(moving), DataError
        )
    use = moving[:course_fixes]
    t_c = velocity.t_s[use]
    k_c = np.searchsorted(t_imu, t_c)
    C_rel = _relative_rotations(imu, k0, int(k_c.max()), w_mean)
    nearest = np.where(t_c - t_imu[k_c - 1] < t_imu[k_c] - t_c, k_c - 1, k_c) - k0
    C_zero = C_lev @ C_rel[nearest]  # C_nb at the course epochs for a zero start heading
    course = np.arctan2(velocity.v_n_mps[use, 1], velocity.v_n_mps[use, 0])
    # R_z(psi0) applied on the left adds psi0 to the heading of the forward axis exactly
    head = float(np.angle(np.mean(np.exp(1j * (course - np.arctan2(C_zero[:, 1, 0], C_zero[:, 0, 0]))))))  # circular mean
    v_h = velocity.speed_mps[use]
    sigma_course = np.sqrt(np.mean((np.hypot(velocity.sigma_v_n_mps[use, 0], velocity.sigma_v_n_mps[use, 1]) / v_h) ** 2) / len(use))
    sigma_drift = float(np.linalg.norm(sigma_w_mean)) * float(t_c.mean() - t0)
    sigma_head = float(np.sqrt(sigma_course**2 + sideslip_sigma_rad**2 + sigma_drift**2))

    # state at the start instant
    C_nb = frames.C_nb_from_euler(roll, pitch, head)[0]
    initial, v_n, sigma_pos = _state_at(t0, fixes, velocity, C_nb, lever)
    r_e = initial.r_e[0]

    # tilt about north and east: the horizontal body axes rotated by the heading (a small
    # tilt error about body x / y is the error of the mean f_y / f_x over g)
    g = float(np.linalg.norm(gravity(NormalField(), r_e[None])[0]))
    sigma_tilt_b = np.sqrt(sigma_f_mean[[1, 0]] ** 2 + accel_bias_sigma_mps2**2) / g
    c, s = np.cos(head), np.sin(head)
    sigma_tilt_n = np.sqrt(np.array([c * c, s * s]) * sigma_tilt_b[0] ** 2 + np.array([s * s, c * c]) * sigma_tilt_b[1] ** 2)
    sigma_att = np.array([sigma_tilt_n[0], sigma_tilt_n[1], sigma_head])
    sigma_pos = np.sqrt(sigma_pos**2 + (np.linalg.norm(lever[:2]) * sigma_head) ** 2)
    v_static = velocity.v_n_mps[(velocity.t_s >= t_a) & (velocity.t_s <= t_b)]
    sigma_vel = np.maximum(v_static.std(axis=0) if len(v_static) > 1 else np.abs(v_n), MIN_SIGMA_V_MPS)

    return Alignment(
        initial=initial,
        P_nav=navigation_covariance_e(r_e, sigma_pos, sigma_vel, sigma_att),
        sigma_pos_n_m=sigma_pos,
        sigma_vel_n_mps=sigma_vel,
        sigma_att_n_rad=sigma_att,
        roll_rad=roll,
        pitch_rad=pitch,
        heading_rad=head,
        static_window_s=(t_a, t_b),
        course_t_s=t_c,
        gyro_static_mean_b_radps=w_mean,
        f_static_mean_b_mps2=f_mean,
    )


def _state_at(t0: float, fixes: PositionFixes, velocity: GnssVelocity, C_nb: np.ndarray, lever: np.ndarray):
    """The IMU's state at ``t0`` from the antenna track and an attitude ``C_nb``; the NED
    velocity and the fix sigma there."""
    r_ant = np.array([np.interp(t0, fixes.t_s, fixes.r_e[:, j]) for j in range(3)])
    C_en = frames.C_en_at(r_ant[None])[0]
    C_eb = C_en @ C_nb
    v_n = np.array([np.interp(t0, velocity.t_s, velocity.v_n_mps[:, j]) for j in range(3)])
    sigma_pos = np.array([np.interp(t0, fixes.t_s, fixes.sigma_n_m[:, j]) for j in range(3)])
    return Trajectory(np.array([t0]), (r_ant - C_eb @ lever)[None], (C_en @ v_n)[None], C_eb[None]), v_n, sigma_pos


def _wahba(n_vectors: np.ndarray, b_vectors: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The rotation ``C`` minimising ``sum w |n - C b|^2`` over unit vector pairs (SVD solution)."""
    n = n_vectors / np.linalg.norm(n_vectors, axis=1, keepdims=True)
    b = b_vectors / np.linalg.norm(b_vectors, axis=1, keepdims=True)
    U, _, Vt = np.linalg.svd(np.einsum("k,ki,kj->ij", weights, n, b))
    return U @ np.diag([1.0, 1.0, np.linalg.det(U) * np.linalg.det(Vt)]) @ Vt


def motion_alignment(
    imu: ImuSamples,
    fixes: PositionFixes,
    velocity: GnssVelocity,
    *,
    lever_arm_b_m=(0.0, 0.0, 0.0),
    accel_bias_sigma_mps2: float = 0.0,
    gyro_bias_sigma_radps: float = 0.0,
    min_course_speed_mps: float | None = None,
    course_fixes: int = 8,
    sideslip_sigma_rad: float = 0.01,
) -> Alignment:
    """Initial state of a moving land vehicle or pedestrian from GNSS velocity (module notes, "In motion").

    Parameters
    ----------
    imu, fixes, velocity, lever_arm_b_m, accel_bias_sigma_mps2, sideslip_sigma_rad
        As :func:`coarse_alignment`.
    gyro_bias_sigma_radps : float
        Gyro bias sigma [rad/s]: the body rotation over the window drifts by it.
    min_course_speed_mps : float, optional
        Speed above which the forward axis is along the velocity [m/s]; None:
        :func:`course_speed_threshold`.
    course_fixes : int
        Consecutive GNSS epochs above that speed used (at least 2).

    Returns
    -------
    Alignment
        The state at the first IMU sample at or after the first of those epochs.

    Raises
    ------
    DataError
        No run of ``course_fixes`` consecutive epochs above the speed inside the IMU record.
    """
    lever = np.asarray(lever_arm_b_m, dtype=float).reshape(3)
    if min_course_speed_mps is None:
        min_course_speed_mps = course_speed_threshold(velocity)
    n_use = max(int(course_fixes), 2)
    t_v, t_imu = velocity.t_s, imu.t_s
    moving = (velocity.speed_mps > min_course_speed_mps) & (t_v >= t_imu[0]) & (t_v < t_imu[-1])
    dt_v = float(np.median(np.diff(t_v)))
    run = np.convolve(moving.astype(int), np.ones(n_use, int), mode="valid") == n_use
    gaps = np.concatenate([np.diff(t_v) > 1.5 * dt_v, [True]])
    ok = np.flatnonzero(run & ~np.array([gaps[j : j + n_use - 1].any() for j in range(len(run))]))
    if not len(ok):
        raise field_error("velocity", f"{n_use} consecutive epochs above {min_course_speed_mps:.3g} m/s inside the IMU record", "none", DataError)
    use = np.arange(ok[0], ok[0] + n_use)
    t_c = t_v[use]
    k0 = int(np.searchsorted(t_imu, t_c[0]))
    k1 = int(np.searchsorted(t_imu, t_c[-1]))
    t0 = float(t_imu[k0])
    C_rel = _relative_rotations(imu, k0, k1, np.zeros(3))  # C_b0_bk
    f_b0 = np.einsum("kij,kj->ki", C_rel, imu.f_b[k0 : k1 + 1])
    tt = t_imu[k0 : k1 + 1]
    dv_b0 = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (f_b0[1:] + f_b0[:-1]) * np.diff(tt)[:, None], axis=0)])
    g = float(np.linalg.norm(gravity(NormalField(), fixes.r_e[:1])[0]))
    span = t_c[-1] - t_c[0]
    # gravity pair: the velocity change less gravity = the integrated specific force (NED / b0)
    n_g = velocity.v_n_mps[use[-1]] - velocity.v_n_mps[use[0]] - np.array([0.0, 0.0, g]) * span
    b_g = np.array([np.interp(t_c[-1], tt, dv_b0[:, j]) - np.interp(t_c[0], tt, dv_b0[:, j]) for j in range(3)])
    sigma_v = velocity.sigma_v_n_mps[use]
    sigma_tilt = float(np.sqrt(np.sum(sigma_v[[0, -1], :2] ** 2) / 2.0 + (accel_bias_sigma_mps2 * span) ** 2) / (g * span))
    # forward pairs: the body x axis along the velocity
    k_c = np.clip(np.searchsorted(t_imu, t_c) - k0, 0, k1 - k0)
    b_f = C_rel[k_c][:, :, 0]
    v_h = velocity.speed_mps[use]
    sigma_course = np.hypot(sigma_v[:, 0], sigma_v[:, 1]) / v_h
    sigma_fwd = np.sqrt(sigma_course**2 + sideslip_sigma_rad**2)
    C_nb = _wahba(np.vstack([n_g, velocity.v_n_mps[use]]), np.vstack([b_g, b_f]), np.concatenate([[sigma_tilt**-2], sigma_fwd**-2]))
    roll, pitch, head = (float(np.ravel(a)[0]) for a in frames.euler_from_C_nb(C_nb[None]))
    sigma_head = float(np.sqrt(np.mean(sigma_course**2) / n_use + sideslip_sigma_rad**2 + (gyro_bias_sigma_radps * span) ** 2))
    initial, v_n, sigma_pos = _state_at(t0, fixes, velocity, C_nb, lever)
    sigma_att = np.array([sigma_tilt, sigma_tilt, sigma_head])
    sigma_pos = np.sqrt(sigma_pos**2 + (np.linalg.norm(lever[:2]) * sigma_head) ** 2)
    sigma_vel = np.maximum(np.array([np.interp(t0, t_v, velocity.sigma_v_n_mps[:, j]) for j in range(3)]), MIN_SIGMA_V_MPS)
    return Alignment(
        initial=initial, P_nav=navigation_covariance_e(initial.r_e[0], sigma_pos, sigma_vel, sigma_att), sigma_pos_n_m=sigma_pos,
        sigma_vel_n_mps=sigma_vel, sigma_att_n_rad=sigma_att, roll_rad=roll, pitch_rad=pitch, heading_rad=head, static_window_s=None,
        course_t_s=t_c, gyro_static_mean_b_radps=np.zeros(3), f_static_mean_b_mps2=np.full(3, np.nan),
    )  # fmt: skip


def given_attitude(imu: ImuSamples, fixes: PositionFixes, velocity: GnssVelocity, rpy_rad, sigma_att_n_rad, *, lever_arm_b_m=(0.0, 0.0, 0.0)) -> Alignment:
    """Initial state from a known attitude at the first IMU sample inside the GNSS track.

    Parameters
    ----------
    imu, fixes, velocity, lever_arm_b_m
        As :func:`coarse_alignment`.
    rpy_rad : (3,) array_like
        Roll, pitch, heading of the body [rad] at that sample.
    sigma_att_n_rad : (3,) array_like
        Sigma of the error angle about north, east, down [rad].

    Raises
    ------
    DataError
        No IMU sample inside the GNSS track.
    """
    k = np.flatnonzero((imu.t_s >= fixes.t_s[0]) & (imu.t_s <= fixes.t_s[-1]))
    if not len(k):
        raise field_error("fixes", f"a track overlapping the IMU record [{imu.t_s[0]!r}, {imu.t_s[-1]!r}] s", f"[{fixes.t_s[0]!r}, {fixes.t_s[-1]!r}] s", DataError)
    t0 = float(imu.t_s[k[0]])
    roll, pitch, head = (float(a) for a in rpy_rad)
    initial, _, sigma_pos = _state_at(t0, fixes, velocity, frames.C_nb_from_euler(roll, pitch, head)[0], np.asarray(lever_arm_b_m, dtype=float))
    sigma_att = np.asarray(sigma_att_n_rad, dtype=float)
    sigma_vel = np.maximum(np.array([np.interp(t0, velocity.t_s, velocity.sigma_v_n_mps[:, j]) for j in range(3)]), MIN_SIGMA_V_MPS)
    return Alignment(
        initial=initial, P_nav=navigation_covariance_e(initial.r_e[0], sigma_pos, sigma_vel, sigma_att), sigma_pos_n_m=sigma_pos,
        sigma_vel_n_mps=sigma_vel, sigma_att_n_rad=sigma_att, roll_rad=roll, pitch_rad=pitch, heading_rad=head, static_window_s=None,
        course_t_s=np.array([t0]), gyro_static_mean_b_radps=np.zeros(3), f_static_mean_b_mps2=np.full(3, np.nan),
    )  # fmt: skip


# ----------------------------------------------------------------------------- time offset


@dataclass(frozen=True)
class TimeOffset:
    """Result of :func:`estimate_time_offset`.

    Attributes
    ----------
    offset_s : float
        ``t_true = t_tag + offset_s`` for the IMU samples [s].
    sigma_s : float
        Its one-sigma [s].
    scale : float
        Fitted ratio of the course change to the integrated vertical rate [-].
    rate_bias_radps : float
        Fitted course-rate minus yaw-rate offset (gyro bias plus Earth rate) [rad/s].
    residual_rad : float
        RMS misfit per window at the optimum [rad].
    windows : int
        Number of windows used.
    """

    offset_s: float
    sigma_s: float
    scale: float
    rate_bias_radps: float
    residual_rad: float
    windows: int


def estimate_time_offset(
    imu: ImuSamples,
    velocity: GnssVelocity,
    *,
    min_speed_mps: float = 3.0,
    window_s: float = 0.5,
    search_s: tuple[float, float] = (-0.5, 0.5),
    grid_step_s: float = 0.005,
    max_sigma_s: float = 0.02,
) -> TimeOffset:
    """IMU-to-GNSS time offset from the GNSS course and the IMU yaw rate.

    Parameters
    ----------
    imu : ImuSamples
        Body-frame samples tagged on the GNSS time scale up to the unknown offset.
    velocity : GnssVelocity
        GNSS velocities (the course is their horizontal direction).
    min_speed_mps : float
        Both ends of a window must be faster than this [m/s] (the course is noise at rest).
    window_s : float
        Length of each window; consecutive windows do not overlap [s].
    search_s : (float, float)
        Offsets searched [s].
    grid_step_s : float
        Step of the grid search before the parabolic refinement [s].
    max_sigma_s : float
        Largest sigma of an offset that is returned [s]: a record whose turns do not resolve the
        offset better (a straight road) is refused.

    Returns
    -------
    TimeOffset

    Raises
    ------
    DataError
        The offset unobservable: fewer than 20 usable windows, the optimum on the edge of
        ``search_s``, a sigma above ``max_sigma_s``, or a second minimum of the misfit as deep
        within two sigma of the first's (the course and the yaw rate repeat themselves).

    Notes
    -----
    Windows whose residual at a first optimum exceeds 4 robust sigmas (1.4826 times the median
    absolute residual; a course error at low speed, a slip) are dropped and the fit repeated.
    """
    lo, hi = (float(search_s[0]), float(search_s[1]))
    if not hi > lo:
        raise field_error("search_s", "(low, high) with high > low [s]", search_s)
    # vertical axis of the body (down) from the mean specific force, which points up
    d_b = -imu.f_b.mean(axis=0)
    d_b /= np.linalg.norm(d_b)
    w_down = imu.omega_ib_b @ d_b
    dt = np.diff(imu.t_s)
    yaw = np.concatenate([[0.0], np.cumsum(0.5 * (w_down[1:] + w_down[:-1]) * dt)])

    t = velocity.t_s
    step = max(1, int(round(window_s / float(np.median(np.diff(t))))))
    a = np.arange(0, len(t) - step, step)
    b = a + step
    speed = velocity.speed_mps
    ok = (speed[a] > min_speed_mps) & (speed[b] > min_speed_mps) & (t[b] - t[a] < 1.5 * step * np.median(np.diff(t)))
    ok &= (t[a] - hi > imu.t_s[0]) & (t[b] - lo < imu.t_s[-1])
    a, b = a[ok], b[ok]
    if len(a) < 20:
        raise field_error("velocity", f">= 20 windows of {window_s} s above {min_speed_mps} m/s", len(a), DataError)
    va, vb = velocity.v_n_mps[a, :2], velocity.v_n_mps[b, :2]
    d_course = np.arctan2(va[:, 0] * vb[:, 1] - va[:, 1] * vb[:, 0], np.sum(va * vb, axis=1))
    span = t[b] - t[a]
    grid = np.arange(lo, hi + 0.5 * grid_step_s, grid_step_s)

    def fit(offset: float, use):
        d_yaw = np.interp(t[b] - offset, imu.t_s, yaw) - np.interp(t[a] - offset, imu.t_s, yaw)
        A = np.column_stack([d_yaw, span])[use]
        coef, *_ = np.linalg.lstsq(A, d_course[use], rcond=None)
        res = d_course[use] - A @ coef
        return float(res @ res), coef, res

    def optimum(use):
        cost = np.array([fit(o, use)[0] for o in grid])
        j = int(np.argmin(cost))
        if j == 0 or j == len(grid) - 1:
            raise field_error("search_s", "an interval with the misfit minimum inside", f"the minimum at its edge {grid[j]!r} s", DataError)
        c0, c1, c2 = cost[j - 1], cost[j], cost[j + 1]
        return float(grid[j] + 0.5 * grid_step_s * (c0 - c2) / (c0 - 2.0 * c1 + c2)), cost

    every = np.ones(len(a), bool)
    first, _ = optimum(every)
    res_all = d_course - np.column_stack([np.interp(t[b] - first, imu.t_s, yaw) - np.interp(t[a] - first, imu.t_s, yaw), span]) @ fit(first, every)[1]
    keep = np.abs(res_all) <= 4.0 * 1.4826 * float(np.median(np.abs(res_all)))
    a, b, d_course, span = a[keep], b[keep], d_course[keep], span[keep]
    if len(a) < 20:
        raise field_error("velocity", f">= 20 windows of {window_s} s above {min_speed_mps} m/s after dropping outliers", len(a), DataError)
    every = np.ones(len(a), bool)
    offset, cost = optimum(every)
    ss, coef, res = fit(offset, every)
    # Gauss-Newton sigma: d res / d offset = scale * (w_down(t_b - o) - w_down(t_a - o))
    # Consecutive windows share an epoch, so the course noise makes neighbouring residuals
    # anticorrelated (lag-one MA); the sandwich variance with the lag-0 and lag-1
    # autocovariances of the residuals accounts for it (the plain J^T J formula overstates
    # the sigma several times, the course noise of a shared epoch telescopes out).
    J = coef[0] * (np.interp(t[b] - offset, imu.t_s, w_down) - np.interp(t[a] - offset, imu.t_s, w_down))
    JJ = float(J @ J)
    chained = np.flatnonzero(b[:-1] == a[1:])
    gamma0 = ss / (len(a) - 3)
    gamma1 = float(np.sum(res[chained] * res[chained + 1])) / max(len(chained), 1)
    var = (gamma0 * JJ + 2.0 * gamma1 * float(np.sum(J[chained] * J[chained + 1]))) / JJ**2
    sigma = float(np.sqrt(max(var, 0.25 * gamma0 / JJ)))
    if not sigma <= max_sigma_s:
        raise field_error("time offset", f"a sigma <= {max_sigma_s!r} s (turns that resolve it)", f"{offset:.3f} +- {sigma:.3f} s over {len(a)} windows", DataError)
    # a second minimum within 2 sigma of the cost (chi-square 4 in units of the residual variance)
    local = np.flatnonzero((cost[1:-1] <= cost[:-2]) & (cost[1:-1] <= cost[2:])) + 1
    rival = [g for g in grid[local] if abs(g - offset) > 3.0 * sigma + 2.0 * grid_step_s and cost[np.searchsorted(grid, g)] - ss < 4.0 * gamma0]
    if rival:
        raise field_error("time offset", "one minimum of the misfit", f"minima at {offset:.3f} s and {rival[0]:.3f} s alike", DataError)
    return TimeOffset(offset, sigma, float(coef[0]), float(coef[1]), float(np.sqrt(ss / len(a))), int(len(a)))
