r"""Aids of a land vehicle: GNSS velocity, zero velocity and angular rate at stops, the
non-holonomic constraint and the odometer (plug-ins of :mod:`aidnav.estimation.aids`).

Velocity of a point at a lever arm
----------------------------------
The point ``l_b`` (body axes, from the navigation point: an antenna, the rear axle, a wheel)
moves with ``v_P = v + C_eb (omega_eb_b x l_b)`` (ECEF, relative to the Earth). With the
error conventions of :mod:`aidnav.estimation.states` (``C_hat = (I - [psi x]) C``, the
compensated rate ``omega_hat = omega + x_g`` with ``x_g`` the residual gyro bias, ``gyro_bias``
plus ``gyro_bias_instability``) its error is, to first order,

``v_hat_P - v_P = dv + [(C u) x] psi - C [l x] x_g``,   ``u = omega_hat_eb x l``,

and in body axes (``v_b = C_be v + omega_eb x l``)

``v_hat_b - v_b = C_hat^T dv - C_hat^T [v_hat x] psi - [l x] x_g``.

The Earth-rate term of ``omega_eb = omega_ib - C_be Omega_ie`` (7e-5 rad/s times ``psi``) and
the gyro scale and misalignment terms (``K omega`` against the bias) are left out.

Aids
----
``gnss_velocity``
    The receiver's antenna velocity (NED, RTKLIB ``vn ve vu`` or an aidnav file):
    ``z = v_hat_P(t) - C_en v_n``, ``R = C_en diag(sigma_n^2) C_ne``. ``latency_s``: the
    velocity's tag is that many seconds after the instant it describes (RTKLIB velocities
    lag the positions). The nominal velocity is carried to the measurement time with the
    nominal acceleration ``C f + gamma - 2 Omega x v - Omega x (Omega x r)``.
``zupt``
    At a detected stop (:mod:`aidnav.estimation.standstill`) ``v = 0``: ``z = v_hat``,
    ``H = [0 I 0 ...]``, ``R = sigma^2 I``.
``zaru``
    At a stop the body turns with the Earth: ``omega_ib_b = C_be Omega_ie``. With the
    compensated rate ``omega_hat`` (the gyros minus the fed-back bias)
    ``z = omega_hat - C_hat^T Omega_ie = x_g + C_hat^T [Omega_ie x] psi + w``, ``R = sigma^2 I``.
``nhc``
    A wheeled vehicle does not slide sideways or leave the road: the lateral and vertical
    velocity of the point ``l_b`` (the rear axle) in the vehicle frame v are zero,
    ``S C_vb v_b = 0`` (``S`` the rows y, z). The body-to-vehicle rotation ``C_vb`` is
    configured (mounting roll, pitch, yaw, :func:`vehicle_rotation`); with the ``nhc_mounting`` block its pitch and yaw
    errors ``x_m`` are estimated: the mounting is ``C_vb = Exp(-(0, m)) C_vb0`` (vehicle
    axes) with ``m = m_hat + x_m``, and ``z = S C_hat_vb v_hat_b``,
    ``H = S C_hat_vb H_b - S [v_v x] J_l(-(0, m_hat)) E_yz`` (``J_l`` the left Jacobian of
    SO(3), exact at any ``m_hat``).
``odometer``
    The wheel speed ``s = (1 + k) e_x^T C_vb v_b + w`` with the scale factor ``k`` of the
    ``odometer_scale`` block (``x_k = k - k_hat``):
    ``z = (1 + k_hat) e_x^T C_hat_vb v_hat_b - s``, ``H = (1 + k_hat) e_x^T C_hat_vb H_b - v_x e_k``.
"""

from __future__ import annotations

import numpy as np

from aidnav import frames
from aidnav.earth import OMEGA_IE_E
from aidnav.errors import DataError, field_error
from aidnav.estimation.aids import Aid, Nominal
from aidnav.estimation.kalman import ChiSquareGate
from aidnav.estimation.measurements import MIN_SIGMA_M, Measurement, _C_en
from aidnav.estimation.states import GYRO_BIAS_BLOCKS

_YZ = np.array([1, 2])


def _vector(field: str, value, size: int = 3) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape != (size,) or not np.isfinite(a).all():
        raise field_error(field, f"a finite ({size},) vector", value)
    return a


def _sigma(field: str, value, size: int) -> np.ndarray:
    a = np.broadcast_to(np.asarray(value, dtype=float), (size,))
    if not np.isfinite(a).all() or (a <= 0).any():
        raise field_error(field, f"{size} finite sigmas > 0", value)
    return a.copy()


def _gyro_bias_columns(H: np.ndarray, layout, M: np.ndarray) -> None:
    """Put the 3 x 3 sensitivity ``M`` to the residual gyro bias in every gyro-bias block of ``H``."""
    for b in GYRO_BIAS_BLOCKS:
        if b in layout:
            H[:, layout.slice(b)] = M


def body_velocity(nominal: Nominal, lever_arm_b_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nominal velocity of the point ``l_b`` in body axes [m/s] and its Jacobian ``H_b`` (3, n)."""
    s, layout = nominal.ins, nominal.layout
    C_be = s.C_eb.T
    v_b = C_be @ s.v_e + np.cross(nominal.omega_eb_b, lever_arm_b_m)
    H = np.zeros((3, layout.size))
    H[:, layout.slice("vel")] = C_be
    H[:, layout.slice("att")] = -C_be @ frames.skew(s.v_e)
    _gyro_bias_columns(H, layout, -frames.skew(lever_arm_b_m))
    return v_b, H


class GnssVelocityAid(Aid):
    """GNSS antenna velocity (see the module docstring).

    Parameters
    ----------
    velocity : aidnav.records.GnssVelocity
        Epochs, NED velocities and sigmas.
    lever_arm_b_m : (3,) array_like
        Antenna relative to the navigation point [m], body axes.
    latency_s : float
        Age of the velocity at its tag [s] (the instant described is ``t - latency_s``).
    gate : ChiSquareGate, optional
    """

    name = "gnss_velocity"
    dim = 3
    states = GYRO_BIAS_BLOCKS

    def __init__(self, velocity, lever_arm_b_m=(0.0, 0.0, 0.0), latency_s: float = 0.0, gate: ChiSquareGate | None = None):
        if not np.isfinite(latency_s):
            raise field_error("gnss_velocity.latency_s", "a finite latency [s]", latency_s)
        self.velocity, self.gate = velocity, gate
        self.t_s = np.asarray(velocity.t_s, dtype=float) - float(latency_s)
        self.lever_arm_b_m = _vector("gnss_velocity.lever_arm_b_m", lever_arm_b_m)

    def measure(self, i: int, nominal: Nominal) -> Measurement:
        s, layout, vel = nominal.ins, nominal.layout, self.velocity
        v_n, sigma = np.asarray(vel.v_n_mps[i], dtype=float), np.asarray(vel.sigma_v_n_mps[i], dtype=float)
        if not (np.isfinite(v_n).all() and np.isfinite(sigma).all() and (sigma >= 0).all()):
            raise field_error("gnss_velocity", "a finite velocity and sigmas >= 0 [m/s]", (v_n, sigma), DataError)
        dt = float(self.t_s[i]) - s.t_s
        a_e = s.C_eb @ s.f_b + s.gamma_e - 2.0 * np.cross(OMEGA_IE_E, s.v_e) - np.cross(OMEGA_IE_E, np.cross(OMEGA_IE_E, s.r_e))
        u_e = s.C_eb @ np.cross(nominal.omega_eb_b, self.lever_arm_b_m)
        C_en = _C_en(s.r_e)
        H = np.zeros((3, layout.size))
        H[:, layout.slice("vel")] = np.eye(3)
        H[:, layout.slice("att")] = frames.skew(u_e)
        _gyro_bias_columns(H, layout, -s.C_eb @ frames.skew(self.lever_arm_b_m))
        R = C_en @ np.diag(np.maximum(sigma, 1e-3 * MIN_SIGMA_M) ** 2) @ C_en.T
        z = s.v_e + a_e * dt + u_e - C_en @ v_n
        return Measurement(self.name, float(self.t_s[i]), z, H, 0.5 * (R + R.T))


class ZuptAid(Aid):
    """Zero velocity at the epochs ``t_s`` of detected stops (see the module docstring).

    Parameters
    ----------
    t_s : (m,) array_like
        Epochs inside stops [s].
    sigma_mps : float
        Sigma of the residual velocity (vibration, creep) per ECEF axis [m/s], > 0.
    gate : ChiSquareGate, optional
    """

    name = "zupt"
    dim = 3
    reopens = False  # rejected: the detector took a drive at constant velocity for a stop

    def __init__(self, t_s, sigma_mps: float, gate: ChiSquareGate | None = None):
        self.t_s, self.gate = np.asarray(t_s, dtype=float), gate
        self.R = np.diag(_sigma("zupt.sigma_mps", sigma_mps, 3) ** 2)

    def measure(self, i: int, nominal: Nominal) -> Measurement:
        layout = nominal.layout
        H = np.zeros((3, layout.size))
        H[:, layout.slice("vel")] = np.eye(3)
        return Measurement(self.name, float(self.t_s[i]), nominal.ins.v_e.copy(), H, self.R)


class ZaruAid(Aid):
    """Zero angular rate relative to the Earth at the epochs ``t_s`` of detected stops.

    Parameters
    ----------
    t_s : (m,) array_like
        Epochs inside stops [s].
    sigma_radps : float
        Sigma of one compensated gyro sample about the Earth rate, per axis [rad/s], > 0
        (white noise at the sample rate and vibration).
    gate : ChiSquareGate, optional
    """

    name = "zaru"
    dim = 3
    reopens = False
    states = GYRO_BIAS_BLOCKS

    def __init__(self, t_s, sigma_radps: float, gate: ChiSquareGate | None = None):
        self.t_s, self.gate = np.asarray(t_s, dtype=float), gate
        self.R = np.diag(_sigma("zaru.sigma_radps", sigma_radps, 3) ** 2)

    def measure(self, i: int, nominal: Nominal) -> Measurement:
        s, layout = nominal.ins, nominal.layout
        C_be = s.C_eb.T
        H = np.zeros((3, layout.size))
        H[:, layout.slice("att")] = C_be @ frames.skew(OMEGA_IE_E)
        _gyro_bias_columns(H, layout, np.eye(3))
        return Measurement(self.name, float(self.t_s[i]), s.omega_ib_b - C_be @ OMEGA_IE_E, H, self.R)


def vehicle_rotation(mounting_rpy_rad, x_m=(0.0, 0.0)) -> np.ndarray:
    """Body-to-vehicle rotation of the mounting and a pitch-yaw correction ``x_m`` [rad]: ``Exp(-(0, x_m)) C_vb``.

    ``mounting_rpy_rad`` are the roll, pitch, yaw of the body (IMU) axes in the vehicle axes
    (forward, right, down), ``C_vb = R_z(yaw) R_y(pitch) R_x(roll)`` as
    :func:`aidnav.frames.C_nb_from_euler`.
    """
    roll, pitch, yaw = (float(a) for a in mounting_rpy_rad)
    C_vb = np.asarray(frames.C_nb_from_euler(roll, pitch, yaw), dtype=float).reshape(3, 3)
    dm = np.array([0.0, x_m[0], x_m[1]])
    return frames.rotvec_to_dcm(-dm)[0] @ C_vb


def _left_jacobian(phi: np.ndarray) -> np.ndarray:
    """Left Jacobian of SO(3), ``Exp(phi + d) = Exp(J_l(phi) d) Exp(phi)`` to first order in ``d``."""
    theta = float(np.linalg.norm(phi))
    K = frames.skew(phi)
    if theta < 1e-8:
        return np.eye(3) + 0.5 * K
    return np.eye(3) + (1.0 - np.cos(theta)) / theta**2 * K + (theta - np.sin(theta)) / theta**3 * (K @ K)


class _VehicleVelocity(Aid):
    """The velocity of a point in the vehicle frame, shared by the constraint and the odometer."""

    def __init__(self, t_s, lever_arm_b_m, mounting_rpy_rad, gate):
        self.t_s, self.gate = np.asarray(t_s, dtype=float), gate
        self.lever_arm_b_m = _vector(f"{self.name}.lever_arm_b_m", lever_arm_b_m)
        self.mounting_rpy_rad = _vector(f"{self.name}.mounting_rpy_rad", mounting_rpy_rad)

    def vehicle_velocity(self, nominal: Nominal) -> tuple[np.ndarray, np.ndarray]:
        """``v_v`` (3,) [m/s] and its Jacobian (3, n), the mounting-error columns included."""
        layout = nominal.layout
        x_m = nominal.compensation("nhc_mounting", nominal.ins.t_s) if "nhc_mounting" in layout else np.zeros(2)
        C_vb = vehicle_rotation(self.mounting_rpy_rad, x_m)
        v_b, H_b = body_velocity(nominal, self.lever_arm_b_m)
        v_v = C_vb @ v_b
        H = C_vb @ H_b
        if "nhc_mounting" in layout:
            J = _left_jacobian(-np.array([0.0, x_m[0], x_m[1]]))
            H[:, layout.slice("nhc_mounting")] = -(frames.skew(v_v) @ J)[:, _YZ]
        return v_v, H


class NhcAid(_VehicleVelocity):
    """Non-holonomic constraint: zero lateral and vertical velocity of a wheeled vehicle.

    Parameters
    ----------
    t_s : (m,) array_like
        Epochs [s] (a fixed rate over the drive).
    sigma_mps : float or (2,) array_like
        Sigma of the lateral and vertical velocity [m/s] (sideslip, suspension), > 0.
    lever_arm_b_m : (3,) array_like
        Point where the constraint holds (the rear axle's centre) from the navigation point [m], body axes.
    mounting_rpy_rad : (3,) array_like
        Roll, pitch, yaw of the body axes in the vehicle axes [rad] (:func:`vehicle_rotation`).
    gate : ChiSquareGate, optional
    """

    name = "nhc"
    dim = 2
    states = GYRO_BIAS_BLOCKS + ("nhc_mounting",)

    def __init__(self, t_s, sigma_mps, lever_arm_b_m=(0.0, 0.0, 0.0), mounting_rpy_rad=(0.0, 0.0, 0.0), gate=None):
        super().__init__(t_s, lever_arm_b_m, mounting_rpy_rad, gate)
        self.R = np.diag(_sigma("nhc.sigma_mps", sigma_mps, 2) ** 2)

    def measure(self, i: int, nominal: Nominal) -> Measurement:
        v_v, H = self.vehicle_velocity(nominal)
        return Measurement(self.name, float(self.t_s[i]), v_v[_YZ], H[_YZ], self.R)


class OdometerAid(_VehicleVelocity):
    """Odometer or wheel speed along the vehicle's forward axis, with the ``odometer_scale`` state.

    Parameters
    ----------
    t_s : (m,) array_like
        Epochs [s].
    speed_mps : (m,) array_like
        Measured speed [m/s] (signed: negative reversing).
    sigma_mps : float
        White-noise sigma of one speed [m/s], > 0.
    lever_arm_b_m, mounting_rpy_rad, gate
        As :class:`NhcAid` (the wheel, or the axle centre of the averaged wheels).
    """

    name = "odometer"
    dim = 1
    states = GYRO_BIAS_BLOCKS + ("nhc_mounting", "odometer_scale")

    def __init__(self, t_s, speed_mps, sigma_mps: float, lever_arm_b_m=(0.0, 0.0, 0.0), mounting_rpy_rad=(0.0, 0.0, 0.0), gate=None):
        super().__init__(t_s, lever_arm_b_m, mounting_rpy_rad, gate)
        self.speed_mps = np.asarray(speed_mps, dtype=float)
        if self.speed_mps.shape != self.t_s.shape or not np.isfinite(self.speed_mps).all():
            raise field_error("odometer.speed_mps", f"finite speeds at the {len(self.t_s)} epochs", self.speed_mps.shape)
        self.R = np.diag(_sigma("odometer.sigma_mps", sigma_mps, 1) ** 2)

    def measure(self, i: int, nominal: Nominal) -> Measurement:
        layout = nominal.layout
        v_v, H = self.vehicle_velocity(nominal)
        k_hat = float(nominal.compensation("odometer_scale", nominal.ins.t_s)[0]) if "odometer_scale" in layout else 0.0
        row = (1.0 + k_hat) * H[:1]
        if "odometer_scale" in layout:
            row[0, layout.slice("odometer_scale")] = -v_v[0]
        z = np.array([(1.0 + k_hat) * v_v[0] - self.speed_mps[i]])
        return Measurement(self.name, float(self.t_s[i]), z, row, self.R)
