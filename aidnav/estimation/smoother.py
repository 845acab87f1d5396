"""Post-mission factor-graph smoother in ECEF (GTSAM 4.3): the boundary-value problem of inertial navigation.

Given the whole IMU record, aiding where it exists (position fixes, for instance only at the
start and the end; barometric height; gravity gradients) and an initial trajectory from any
source (free INS, EKF), estimate the trajectory, the sensor biases and the gravitation along
the track, with covariances for every node. This module is the package's only gtsam import.

### Graph

Nodes every ``node_interval_s`` (at IMU sample instants; a fix time moves the nearest node onto
the IMU sample nearest to it). Variables of node ``k``: pose ``X_k`` (``C_eb``, ``r_e``: a
``Pose3`` in ECEF), Earth-relative velocity ``V_k`` (ECEF), IMU bias ``B_k`` (accelerometer,
gyro; body axes) and, with a barometer, its height bias ``H_k`` [m]. Interval ``k`` between
nodes ``k`` and ``k + 1`` carries a gravitation variable ``G_k`` [m/s^2], ECEF, the
gravitation at the interval midpoint.

* IMU: ``CombinedImuFactorWithGravityVector(X_k, V_k, X_{k+1}, V_{k+1}, B_k, B_{k+1}, G_k)``
    with ``omegaCoriolis`` = Earth rate; gtsam then applies ``-2 Omega v`` and ``-Omega Omega r``,
    so ``G_k`` is the *gravitation* (not the plumb-line gravity). The bias random walk of the
    combined factor is the IMU noise model's: random-walk density plus the Gauss-Markov
    instability as its short-term random walk ``2 sigma^2 / tau``. Instantaneous samples are
    turned into piecewise-constant steps by the mean of consecutive samples, the accelerometer
    mean rotated by half the step's rotation ``exp([omega dt / 2 x])`` (gtsam rotates it with the
    attitude at the start of the step; without this a stationary 100 Hz IMU on the rotating
    Earth gains about 0.25 mGal, and on the manoeuvring free-inertial track the one-interval
    velocity error of 1 s nodes is 4e-4 m/s instead of 7e-7 m/s). The gravitation enters
    through ``G_k`` only (the factor ignores ``n_gravity`` of the params), so one params
    object serves all intervals.
* Gravitation, field mode: ``G_k = gamma(r_mid,k)``, ``r_mid,k = (r_k + r_{k+1}) / 2``,
    linearized with the field's tensor (tie of sigma ``gravity_sigma_mps2``): a gravitation held
    fixed per interval would drop the coupling ``delta gamma = Gamma delta r``, hence the
    Schuler and vertical-channel error dynamics and the covariances; this tie keeps them. With
    ``gravity_correlation_length_m`` the model's error is an anomaly correlated along the track
    (first-order Gauss-Markov in distance, as the EKF's gravity block): ``G_k = gamma(r_mid,k) + A_k`` with an anomaly variable ``A_k`` per interval and the chain ``A_{k+1} = phi_k A_k + w_k``
    (white per interval over an anomaly correlated along 20-60 km is overconfident).
* Gravitation, gradiometer mode: ``G_{k+1} - G_k = Gamma_k (r_mid,k+1 - r_mid,k)`` with
    ``Gamma_k`` the measured tensor averaged over the link's time span ``[t_mid,k, t_mid,k+1]``
    (the report's eq. 5.2.4 with the mean tensor; ``LinkTensors``); the
    midpoint difference is evaluated from the current positions and linearized through
    ``(r_mid,k+1 - r_mid,k) ~ v_{k+1} (t_mid,k+1 - t_mid,k)`` (three variables per factor). Its
    covariance (3 x 3) is what the mean carries: the float-output noise of every sample in
    the span rebuilt into the tensor and rotated to ECEF, for a body-fixed unit also the gyro
    noise of the restored rotation terms, plus a floor. Gravitation known at some instants
    (``KnownGravity``, e.g. at the start and the end) is tied to the adjacent interval
    through the mean tensor over the half interval between the node and the midpoint, the
    noise of that mean added to the known value's. A body-fixed unit's rotation terms are
    restored from the gyro rates less the current gyro-bias estimate at every linearization
    (as the EKF restores them from its compensated rates), and each link and tie gains the key
    ``B`` of the node inside its window with the Jacobian of its mean with respect to that
    bias (:meth:`LinkTensors.gyro_bias_jacobian`; a navigation-grade turn-on bias moves the
    gravitation integrated through a 90 deg turn by about 0.7 mGal).
* Gradiometer bias (``SmootherParams.gradiometer_bias_sigma``): the measured tensor is
    ``Gamma + B_e``, ``B_e = C_em B_m C_me`` with the trace-free ``B_m`` (components ``xx, xy, xz, yy, yz``, instrument axes; ``C_em = C_eb C_bm`` with the current attitude for a
    body-fixed unit, ``C_ei(t) C_im`` for a stabilised one, the rotations of
    ``node_gradients``), so a link reads ``G_{k+1} - G_k = (Gamma_{k+1} - B_e,k+1) dr_mid``:
    four variables, one more than gtsam's Python ``JacobianFactor`` takes. Each link is split
    through an increment ``U_k``: ``G_{k+1} - G_k - U_k = 0`` (keys ``G_k, G_{k+1}, U_k``) and
    ``U_k - (Gamma_{k+1} - B_e,k+1) dr_mid = 0`` (keys ``U_k, V_{k+1}`` and the bias), each of
    sigma ``sigma_link / sqrt(2)``. ``U_k`` is in these two factors only, so eliminating it gives
    back the one link of sigma ``sigma_link`` exactly (Gaussians in series: the variances add):
    the same cost, estimate and covariances as a four-key factor, with no stiff constraint and
    nothing rebuilt over the record (a reparametrisation ``G_k = G~_k - S_k d`` needs stiff ties
    and the cumulative ``S_k`` of every interval before ``k``). The known-gravity ties are split
    the same way through ``W_i = Gamma_j (r_mid - r_j)``. The bias is ``B_m,k = c + x_k``: a
    constant ``c`` (variable ``C``, prior ``sqrt(sigma^2 - sigma_gm^2)``) plus, with
    ``gradiometer_bias_gm_sigma``, a first-order Gauss-Markov ``x`` held constant over
    ``gradiometer_bias_interval_s`` (variables ``D_i``, prior ``D_0 - c`` of ``sigma_gm`` and the
    chain ``D_{i+1} - c = phi (D_i - c) + w`` on the keys ``D_i, D_{i+1}, C``): the model of
    ``aidnav.sensors.gradiometer`` (constant plus Gauss-Markov output biases), not the EKF's
    single Gauss-Markov block that forgets the constant part. Dropped in the linearisation of
    the known-gravity ties: the position Jacobian of ``B_e (r_mid - r_j)`` (about 1e-3 of the
    tie's sigma per metre and E). Cost on the 1 h boundary-value record (3600 nodes): about
    +30 % run time (the constant alone, or with the Gauss-Markov part every 10 s).
* Gradiometer calibration (``SmootherParams.gradiometer_calibration_sigma``): the output scale
    factors and the unit's angles (``aidnav.gravity.gradiometer_floats.CALIBRATION_NAMES``) change
    the rebuilt tensor by ``sum_p S_p(G_m) c_p``, linear in the sensed tensor ``G_m`` (for a
    body-fixed unit ``Gamma - Omega^2``: in a turn the rotation terms are 1e5-1e6 E, so 100 ppm
    and 10 arcsec make tens of E, and a bias sized on a typical gradient does not carry them).
    One variable ``K`` holds the errors that act on the tensor, with a prior of the configured
    sigmas; each link and known-gravity tie reads ``(Gamma_k - B_e - sum_p S_p,k c_p) dr`` with
    ``S_p,k`` the sensitivity (``aidnav.gravity.gradiometer_floats.calibration_sensitivity``)
    of the recorded tensors averaged over the link's window like the tensors themselves, so
    its factor gains the key ``K`` (four keys: built through a ``CustomFactor`` linearized
    once). The sensitivity is evaluated on the measured tensors (its error is second order, 1e-4 of the tens of E).
* Fixes: ``r_fix = r_k + v_k dt + a_k dt^2 / 2`` at the node nearest the fix (``dt`` within
    half an IMU step when fixes are node anchors), full NED covariance.
* Baro: ``h_baro = h(r_k + v_k dt + a_k dt^2 / 2) + b_k``: only the local up direction (the
    ellipsoid normal) is constrained; the bias is a Gauss-Markov chain over the nodes.
* Land-vehicle aids (``aids``: GNSS velocity, ZUPT, ZARU, NHC, odometer, the objects of
    ``aidnav.estimation.vehicle_aids``): factors at the nodes, ``aidnav.estimation.smoother_aids``.
* Priors (``StatePrior``) at any node (the start, the end): position, velocity and
    attitude with NED sigmas; the IMU bias prior at the first node from the IMU noise model.

Accuracy: with ideal data on the manoeuvring free-inertial track the solution equals the truth
within 5 mm over 10 min with 1 s nodes (25 mm with 2 s, 0.16 m with 5 s) and 0.6 m over 1 h
(the position sigma is then 180 m), a small part of the noise at any IMU grade.

### Solver

An own Gauss-Newton loop (no Python factor inside gtsam's optimizers): gtsam linearizes the
IMU factors, the linear factors above are appended as ``JacobianFactor`` s and the system is
solved by multifrontal QR (``EliminateQR``: navigation-grade noise spans about 1e17 in the
Hessian, where Cholesky fails); a step that raises the cost is halved (up to 8 times).
Converged when the step is below ``tolerance_m`` or, in the system's own metric, below
``tolerance_sigma``: on long records the first steps leave centimetres that one more
iteration would only confirm. Covariances: read from the Bayes tree of the last Gauss-Newton
step (linearized one converged step from the solution) in one pass from the root, each clique's joint
marginal in square-root information form (:class:`TreeMarginals`): linear in the record's
length, where gtsam's marginal queries grow faster (each walks the tree to the root).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from itertools import accumulate
from typing import Any, Sequence

import gtsam
import numpy as np
import scipy.sparse as sp
from scipy.linalg.lapack import dgeqrf, dtrtri
from scipy.spatial.transform import Rotation, Slerp

from aidnav import frames
from aidnav.earth import OMEGA_IE_E
from aidnav.errors import ConfigError, DataError, EstimationError
from aidnav.estimation.gravity_products import GravityProducts, anomaly_products
from aidnav.estimation.states import GRADIENT_COMPONENTS, per_component
from aidnav.gravity import NormalField
from aidnav.gravity.gradiometer_floats import CALIBRATION_OBSERVABLE, REBUILD, calibration_sensitivity
from aidnav.ins import GradiometerGravity, check_imu_steps
from aidnav.records import BaroSamples, GradiometerSamples, ImuSamples, PositionFixes, Trajectory, nearest_sample

_X, _V, _B, _G, _H = (gtsam.symbol_shorthand.X, gtsam.symbol_shorthand.V, gtsam.symbol_shorthand.B,
                      gtsam.symbol_shorthand.G, gtsam.symbol_shorthand.H)  # fmt: skip
# with a gradiometer bias: link increments U, known-gravity levers W, the bias's constant C and Gauss-Markov D
_U, _W, _C, _D = gtsam.symbol_shorthand.U, gtsam.symbol_shorthand.W, gtsam.symbol_shorthand.C, gtsam.symbol_shorthand.D
_A = gtsam.symbol_shorthand.A  # field mode with a correlated anomaly: the anomaly of each interval
_K = gtsam.symbol_shorthand.K  # the gradiometer's calibration errors (one variable)


# --------------------------------------------------------------------------------------------
# inputs
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ImuNoise:
    """Stochastic IMU model used by the smoother, SI.

    Attributes
    ----------
    accel_white_mps2_sqrt_s, gyro_white_rad_sqrt_s : float
        White-noise densities (VRW [m/s/sqrt(s)], ARW [rad/sqrt(s)]).
    accel_bias_mps2, gyro_bias_radps : float
        Prior sigma of the bias at the first node (turn-on plus instability).
    accel_bias_rw_mps2_sqrt_s, gyro_bias_rw_radps_sqrt_s : float
        Bias random-walk densities (random walk plus ``sqrt(2/tau)`` times the Gauss-Markov sigma).
    """

    accel_white_mps2_sqrt_s: float
    gyro_white_rad_sqrt_s: float
    accel_bias_mps2: float
    gyro_bias_radps: float
    accel_bias_rw_mps2_sqrt_s: float
    gyro_bias_rw_radps_sqrt_s: float

    def __post_init__(self):
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"ImuNoise.{name}: expected a finite value >= 0, got {value!r}")
        for name in ("accel_white_mps2_sqrt_s", "gyro_white_rad_sqrt_s"):
            if getattr(self, name) <= 0.0:
                raise ConfigError(f"ImuNoise.{name}: expected > 0 (the preintegrated covariance must be regular), got {getattr(self, name)!r}")

    @classmethod
    def from_imu_params(cls, p: Any) -> ImuNoise:
        """From an :class:`aidnav.sensors.imu.ImuSpec` (or anything with its ``accel``/``gyro`` triads).

        The largest axis of each figure is used; the scale-factor, non-orthogonality and
        misalignment terms are not states of the smoother.
        """

        def rw(t):
            return float(np.sqrt(np.max(np.asarray(t.bias_random_walk) ** 2 + 2.0 * np.asarray(t.bias_instability) ** 2 / np.asarray(t.bias_instability_tau_s))))

        def b0(t):
            return float(np.sqrt(np.max(np.asarray(t.bias) ** 2 + np.asarray(t.bias_instability) ** 2)))

        return cls(
            float(np.max(p.accel.white_noise)), float(np.max(p.gyro.white_noise)), b0(p.accel), b0(p.gyro), rw(p.accel), rw(p.gyro)
        )


@dataclass(frozen=True, eq=False)
class StatePrior:
    """Prior knowledge of the state at one instant (e.g. the known start or end point).

    Attributes
    ----------
    t_s : float
        Time [s]; attached to the nearest node (which must be within half an IMU step when
        the prior is used as a node anchor).
    r_e : (3,) position [m], ECEF; ``sigma_r_n_m`` (3,) its NED sigma [m]
    v_e, sigma_v_n_mps : optional velocity [m/s], ECEF, and NED sigma [m/s]
    C_eb, sigma_psi_n_rad : optional attitude and NED sigma of the attitude error [rad]
    """

    t_s: float
    r_e: np.ndarray
    sigma_r_n_m: np.ndarray
    v_e: np.ndarray | None = None
    sigma_v_n_mps: np.ndarray | None = None
    C_eb: np.ndarray | None = None
    sigma_psi_n_rad: np.ndarray | None = None

    def __post_init__(self):
        pairs = (("r_e", "sigma_r_n_m"), ("v_e", "sigma_v_n_mps"), ("C_eb", "sigma_psi_n_rad"))
        for value_name, sigma_name in pairs:
            value, sigma = getattr(self, value_name), getattr(self, sigma_name)
            if (value is None) != (sigma is None):
                raise ConfigError(f"StatePrior.{sigma_name}: expected it together with {value_name}, got {sigma!r}")
            if value is None:
                continue
            shape = (3, 3) if value_name == "C_eb" else (3,)
            a = np.array(value, dtype=float)
            s = np.array(sigma, dtype=float)
            if a.shape != shape or not np.isfinite(a).all():
                raise DataError(f"StatePrior.{value_name}: expected a finite array of shape {shape}, got {value!r}")
            if s.shape != (3,) or not (np.isfinite(s).all() and (s > 0).all()):
                raise ConfigError(f"StatePrior.{sigma_name}: expected 3 finite sigmas > 0, got {sigma!r}")
            a.setflags(write=False)
            s.setflags(write=False)
            object.__setattr__(self, value_name, a)
            object.__setattr__(self, sigma_name, s)


@dataclass(frozen=True, eq=False)
class KnownGravity:
    """Gravitation known at some instants (gradiometer mode: at least one, e.g. start and end).

    Attributes
    ----------
    t_s : (m,) times [s], each attached to its nearest node
    gamma_e : (m, 3) gravitation [m/s^2], ECEF, at the vehicle's position at ``t_s``
    sigma_mps2 : (m,) sigma per component [m/s^2]
    """

    t_s: np.ndarray
    gamma_e: np.ndarray
    sigma_mps2: np.ndarray

    def __post_init__(self):
        t = np.atleast_1d(np.array(self.t_s, dtype=float))
        g = np.atleast_2d(np.array(self.gamma_e, dtype=float))
        s = np.broadcast_to(np.array(self.sigma_mps2, dtype=float), t.shape).copy()
        if g.shape != (len(t), 3) or not (np.isfinite(t).all() and np.isfinite(g).all()):
            raise DataError(f"KnownGravity.gamma_e: expected a finite array of shape ({len(t)}, 3), got shape {g.shape}")
        if not (np.isfinite(s).all() and (s > 0).all()):
            raise ConfigError(f"KnownGravity.sigma_mps2: expected sigmas > 0, got {self.sigma_mps2!r}")
        for name, a in (("t_s", t), ("gamma_e", g), ("sigma_mps2", s)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)


@dataclass(frozen=True, eq=False)
class SmootherParams:
    """Settings of :func:`smooth`.

    Attributes
    ----------
    imu : ImuNoise
        Stochastic IMU model (``ImuNoise.from_imu_params(sensors.imu.spec)``).
    priors : sequence of StatePrior
        At least one; the first fixes the state at the start.
    node_interval_s : float
        Nominal node spacing [s] (1-2 s: 60 s intervals are metres off).
    gravity_field : Field, optional
        Field mode (no gradiometer): the gravitation model tied to each interval, e.g.
        ``NormalField()`` or the true field.
    gravity_sigma_mps2 : float
        Field mode: sigma of each interval's tie to the model [m/s^2] (the model's error;
        ``1e-8`` for an exact field).
    gravity_correlation_length_m : float, optional
        Field mode: the model's error (the anomaly) is a first-order Gauss-Markov process in
        along-track distance of sigma ``gravity_sigma_mps2`` and this correlation length [m],
        as the EKF's gravity block for normal gravity; None: white per interval (an exact
        field). The tie ``G_k = f(r_mid,k) + A_k`` is stiff (sigma ``gravity_link_sigma_mps2``).
    gradient_noise_density : float or (6,) array_like
        Gradiometer mode: white noise of each float output [1/s^2 * sqrt(s)] (``q`` in
        E/sqrt(Hz) times 1e-9), rebuilt into the tensor's noise by :class:`LinkTensors`.
    gravity_link_sigma_mps2 : float
        Gradiometer mode: floor of each link's sigma [m/s^2] (discretization).
    gradiometer_bias_sigma : (5,) array_like or float, optional
        Gradiometer mode: prior sigma [1/s^2] of the gradiometer bias ``B_m`` (constant plus
        Gauss-Markov part, scale-factor and angle errors folded in on a typical gradient, as
        ``default_block("gradiometer_bias", ...).sigma0`` of the EKF), trace-free components
        ``xx, xy, xz, yy, yz`` in instrument axes (a zero: that component is known to be
        zero). None: no bias variable (the graph of an ideal gradiometer).
    gradiometer_bias_gm_sigma : (5,) array_like or float
        Gradiometer mode: the Gauss-Markov part of ``gradiometer_bias_sigma`` [1/s^2] (at most
        it; the rest is a constant); 0 for a constant bias.
    gradiometer_bias_tau_s : float
        Correlation time of that Gauss-Markov part [s].
    gradiometer_bias_interval_s : float
        Spacing of the Gauss-Markov bias variables [s] (held constant in between; a small
        fraction of ``gradiometer_bias_tau_s``).
    gradiometer_calibration_sigma : (36,) array_like, optional
        Gradiometer mode: prior sigma of the unit's calibration errors, in the order of
        :data:`aidnav.gravity.gradiometer_floats.CALIBRATION_NAMES` (output scale factors [-], angles
        [rad]; a zero: known to be zero). None: no calibration variable.
    baro_noise_m, baro_bias_sigma_m, baro_bias_tau_s : float
        Baro white noise [m], Gauss-Markov bias sigma [m] and correlation time [s].
    integration_noise_m2_per_s : float
        gtsam's integration covariance density [m^2/s] (position discretization of the preintegration).
    max_iterations : int
        Gauss-Newton iterations before :class:`EstimationError`.
    tolerance_m : float
        Convergence: the largest position step [m] (and velocity step [m/s]) of the last
        iteration; Gauss-Newton converges quadratically here, so the solution is then much
        better than that (on the 1 h benchmark a 3 m step was followed by one of 0.6 mm).
    tolerance_sigma : float
        Convergence also when the last full step's Mahalanobis length ``sqrt(dx^T H dx)`` (``H``
        the Gauss-Newton information) is below this: no state, nor any combination of states,
        then moved by more than this fraction of its own sigma (``|a^T dx| <= sqrt(dx^T H dx)
        sqrt(a^T H^-1 a)``); on the 10 h benchmark a 2.8 cm step of 0.06 sigma, followed by one
        of 0.4 mm.
    contradiction_chi2 : float
        Two position priors/fixes at one node whose difference exceeds this chi-square (3 dof) raise.
    odometer_scale_sigma : float
        Prior sigma of the odometer's scale factor (with an odometer aid).
    nhc_mounting_sigma : float or (2,) array_like, optional
        Prior sigmas of the mounting's pitch and yaw errors [rad] (with an NHC aid): a mounting
        variable, as the EKF's ``nhc_mounting`` block; None: the configured mounting.
    covariances : bool
        Compute the per-node covariances (:class:`TreeMarginals`).
    """

    imu: ImuNoise
    priors: Sequence[StatePrior]
    node_interval_s: float = 1.0
    gravity_field: Any = None
    gravity_sigma_mps2: float = 1e-8
    gravity_correlation_length_m: float | None = None
    gradient_noise_density: float = 0.0
    gravity_link_sigma_mps2: float = 1e-8
    gradiometer_bias_sigma: Any = None
    gradiometer_bias_gm_sigma: Any = 0.0
    gradiometer_bias_tau_s: float = 3600.0
    gradiometer_bias_interval_s: float = 10.0
    gradiometer_calibration_sigma: Any = None
    baro_noise_m: float = 0.1
    baro_bias_sigma_m: float = 2.0
    baro_bias_tau_s: float = 3600.0
    integration_noise_m2_per_s: float = 1e-10
    max_iterations: int = 20
    tolerance_m: float = 1e-2
    tolerance_sigma: float = 0.1
    contradiction_chi2: float = 30.0
    odometer_scale_sigma: float = 0.02
    nhc_mounting_sigma: Any = None
    covariances: bool = True

    def __post_init__(self):
        object.__setattr__(self, "priors", tuple(self.priors))
        if not self.priors:
            raise ConfigError("SmootherParams.priors: expected at least one StatePrior (the start), got none")
        if self.gravity_correlation_length_m is not None and not (math.isfinite(self.gravity_correlation_length_m) and self.gravity_correlation_length_m > 0):
            raise ConfigError(f"SmootherParams.gravity_correlation_length_m: expected a finite length > 0 [m] or None, got {self.gravity_correlation_length_m!r}")
        positive = ("node_interval_s", "gravity_sigma_mps2", "gravity_link_sigma_mps2", "baro_noise_m", "baro_bias_sigma_m",
                    "baro_bias_tau_s", "integration_noise_m2_per_s", "tolerance_m", "tolerance_sigma", "contradiction_chi2", "gradiometer_bias_tau_s",
                    "gradiometer_bias_interval_s", "odometer_scale_sigma")  # fmt: skip
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"SmootherParams.{name}: expected a finite value > 0, got {value!r}")
        object.__setattr__(self, "gradient_noise_density", per_component("SmootherParams.gradient_noise_density", self.gradient_noise_density, 6))
        if int(self.max_iterations) != self.max_iterations or self.max_iterations < 1:
            raise ConfigError(f"SmootherParams.max_iterations: expected an integer >= 1, got {self.max_iterations!r}")
        gm = per_component("SmootherParams.gradiometer_bias_gm_sigma", self.gradiometer_bias_gm_sigma, 5)
        object.__setattr__(self, "gradiometer_bias_gm_sigma", gm)
        if self.gradiometer_bias_sigma is not None:
            sigma = per_component("SmootherParams.gradiometer_bias_sigma", self.gradiometer_bias_sigma, 5)
            if not sigma.any():
                raise ConfigError(f"SmootherParams.gradiometer_bias_sigma: expected a sigma > 0 (or None: no bias), got {sigma.tolist()!r}")
            object.__setattr__(self, "gradiometer_bias_sigma", sigma)
            if (gm > sigma).any():
                raise ConfigError(f"SmootherParams.gradiometer_bias_gm_sigma: expected at most gradiometer_bias_sigma {sigma.tolist()!r}, got {gm.tolist()!r}")
        if self.gradiometer_calibration_sigma is not None:
            sigma = per_component("SmootherParams.gradiometer_calibration_sigma", self.gradiometer_calibration_sigma, len(CALIBRATION_OBSERVABLE))
            if not (sigma * CALIBRATION_OBSERVABLE).any():
                raise ConfigError(f"SmootherParams.gradiometer_calibration_sigma: expected a sigma > 0 of an error that acts on the tensor (or None), got {sigma.tolist()!r}")
            object.__setattr__(self, "gradiometer_calibration_sigma", sigma)


# --------------------------------------------------------------------------------------------
# result
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SmootherResult:
    """Output of :func:`smooth` (arrays read-only).

    Attributes
    ----------
    trajectory : Trajectory
        Estimated states at the node times.
    accel_bias_b : (n, 3) accelerometer bias [m/s^2], body axes (the IMU reads ``f + b``)
    gyro_bias_b : (n, 3) gyro bias [rad/s], body axes
    baro_bias_m : (n,) barometer bias [m] (``h_baro = h + b``), or None without baro
    t_gravity_s : (n - 1,) interval midpoint times [s]
    r_gravity_e : (n - 1, 3) estimated midpoint positions [m], ECEF
    gamma_e : (n - 1, 3) estimated gravitation at the midpoints [m/s^2], ECEF
    P_r_n_m2 : (n, 3, 3) position covariance, local NED [m^2] (None without covariances)
    sigma_r_n_m : (n, 3) position sigma, NED [m]
    sigma_v_n_mps : (n, 3) velocity sigma, NED [m/s]
    sigma_psi_n_rad : (n, 3) attitude-error sigma, NED [rad]
    sigma_gamma_n_mps2 : (n - 1, 3) gravitation sigma, NED at the midpoints [m/s^2] (gradiometer mode)
    iterations : int
        Gauss-Newton iterations done.
    chi2 : float
        Sum of squared whitened residuals at the solution.
    dof : int
        Residual rows minus unknowns (``chi2 / dof`` near 1 for a consistent model).
    timings_s : dict
        ``preintegration_s``, ``build_s``, ``optimize_s``, ``covariance_s`` [s]; the last split into
        ``covariance_marginals_s`` (:class:`TreeMarginals` on the last Gauss-Newton step's tree) and
        ``covariance_products_s`` (NED covariances, the anomaly's).
    gradiometer_bias_m : (n, 5) or None
        Gradiometer mode with ``params.gradiometer_bias_sigma``: estimated bias ``B_m`` of the
        measured tensor [1/s^2] at the nodes (``Gamma_measured = Gamma + B``), trace-free
        components ``xx, xy, xz, yy, yz``, instrument axes (one value repeated for a constant bias).
    sigma_gradiometer_bias_m : (n, 5) or None
        Its sigma [1/s^2] (None without covariances).
    P_gamma_n_mps2 : (n - 1, 3, 3) or None
        Gradiometer mode: covariance of ``gamma_e`` [m^2/s^4], NED at the midpoints, of its
        error against the gravitation at the true midpoint.
    gradiometer_calibration : (36,) or None
        Gradiometer mode with ``params.gradiometer_calibration_sigma``: estimated calibration
        errors (:data:`aidnav.gravity.gradiometer_floats.CALIBRATION_NAMES`; zero where not estimated).
    sigma_gradiometer_calibration : (36,) or None
        Their sigma (the prior's for the errors that do not act on the tensor; None without covariances).
    P_anomaly_n_mps2 : (n - 1, 3, 3) or None
        Gradiometer mode: covariance of the anomalous gravitation ``gamma_e - gamma_normal(r_gravity_e)`` at the
        estimated midpoints [m^2/s^4], NED: ``gamma_e``'s error less ``Gamma_normal`` times the
        midpoint's position error (that of the interval's first node; the anomaly's own
        gradient, tens of E against 3000 E, neglected). The covariance of the gravity products
        (:func:`gravity_products`).
    aid_states : dict
        With an odometer aid: ``odometer_scale`` (the estimated scale factor) and, with
        covariances, ``sigma_odometer_scale``.
    """

    trajectory: Trajectory
    accel_bias_b: np.ndarray
    gyro_bias_b: np.ndarray
    baro_bias_m: np.ndarray | None
    t_gravity_s: np.ndarray
    r_gravity_e: np.ndarray
    gamma_e: np.ndarray
    P_r_n_m2: np.ndarray | None
    sigma_r_n_m: np.ndarray | None
    sigma_v_n_mps: np.ndarray | None
    sigma_psi_n_rad: np.ndarray | None
    sigma_gamma_n_mps2: np.ndarray | None
    iterations: int
    chi2: float
    dof: int
    timings_s: dict = field(default_factory=dict)
    gradiometer_bias_m: np.ndarray | None = None
    sigma_gradiometer_bias_m: np.ndarray | None = None
    P_gamma_n_mps2: np.ndarray | None = None
    P_anomaly_n_mps2: np.ndarray | None = None
    gradiometer_calibration: np.ndarray | None = None
    sigma_gradiometer_calibration: np.ndarray | None = None
    aid_states: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if isinstance(value, np.ndarray):
                value.setflags(write=False)


def estimated_disturbance(result: SmootherResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Deflections of the vertical and gravity disturbance of the estimated gravitation.

    The anomalous gravitation ``gamma_est - gamma_normal`` at the estimated midpoints, with the
    sign conventions of :func:`aidnav.gravity.disturbance`.

    Returns
    -------
    xi_rad, eta_rad : (n - 1,) north and east deflections [rad]
    dg_mps2 : (n - 1,) gravity disturbance, positive down [m/s^2]
    """
    gp = gravity_products(result)
    return gp.xi_rad, gp.eta_rad, gp.dg_mps2


def gravity_products(result: SmootherResult) -> GravityProducts:
    """The geodetic products of a smoother run, one per node interval at its estimated midpoint
    (the along-track resolution is the node spacing), with their sigmas (None without
    ``P_anomaly_n_mps2``: field mode, or no covariances)."""
    return anomaly_products(result.t_gravity_s, result.r_gravity_e, result.gamma_e, result.P_anomaly_n_mps2)


# --------------------------------------------------------------------------------------------
# node layout and the initial trajectory
# --------------------------------------------------------------------------------------------


def node_indices(imu_t_s: np.ndarray, interval_s: float, anchors_s: np.ndarray) -> np.ndarray:
    """IMU sample indices of the nodes: a regular grid plus the samples nearest ``anchors_s``.

    Grid nodes closer than half an interval to an anchor node are dropped, so the spacing
    stays within about ``[interval/2, 3 interval/2]``; the first and the last samples are nodes.
    """
    dt = float(np.median(np.diff(imu_t_s)))
    step = max(1, int(round(interval_s / dt)))
    n = len(imu_t_s)
    grid = np.arange(0, n, step)
    if grid[-1] != n - 1:
        grid = np.append(grid, n - 1)
    if len(anchors_s) == 0:
        return grid
    anchor = nearest_sample(imu_t_s, anchors_s)
    anchor = np.unique(anchor)
    keep = np.abs(grid[:, None] - anchor[None, :]).min(axis=1) >= 0.5 * step
    keep[0] = keep[-1] = True
    return np.unique(np.concatenate([grid[keep], anchor]))


def interpolate_trajectory(traj: Trajectory, t_s: np.ndarray) -> Trajectory:
    """``traj`` at ``t_s`` (inside its span): cubic Hermite position, linear velocity, slerp attitude.

    Exact at the samples of ``traj``.
    """
    t = traj.t_s
    if t_s[0] < t[0] - 1e-9 or t_s[-1] > t[-1] + 1e-9:
        raise DataError(f"initial.t_s: expected to span [{float(t_s[0])!r}, {float(t_s[-1])!r}] s, got [{float(t[0])!r}, {float(t[-1])!r}] s")
    j = np.clip(np.searchsorted(t, t_s, side="right") - 1, 0, len(t) - 2)
    h = t[j + 1] - t[j]
    s = ((t_s - t[j]) / h)[:, None]
    h = h[:, None]
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    r = h00 * traj.r_e[j] + h10 * h * traj.v_e[j] + h01 * traj.r_e[j + 1] + h11 * h * traj.v_e[j + 1]
    v = (1 - s) * traj.v_e[j] + s * traj.v_e[j + 1]
    used = np.unique(np.concatenate([j, j + 1]))  # slerp over the bracketing samples only
    C = Slerp(t[used], Rotation.from_matrix(traj.C_eb[used]))(np.clip(t_s, t[0], t[-1])).as_matrix()
    return Trajectory(np.array(t_s), r, v, C)


def window_weights(t_s: np.ndarray, a_s: np.ndarray, b_s: np.ndarray) -> sp.csr_matrix:
    """Weights ``c (m, n)`` of the mean over ``[a_s[k], b_s[k]]`` of the linear interpolant of samples at ``t_s``.

    ``(c @ y)[k]`` is the time average over window ``k`` of the piecewise-linear function through
    ``(t_s, y)`` (extrapolated linearly beyond the first and the last sample); rows sum to one.
    """
    n = len(t_s)
    seg = lambda x: np.clip(np.searchsorted(t_s, x, side="right") - 1, 0, n - 2)  # noqa: E731
    sa, sb = seg(a_s), seg(b_s)
    h = np.diff(t_s)
    rows, cols, vals = [], [], []

    def partial(s, x, sign):  # integral over [t_s[s], x] of the two hats of segment s
        tau = x - t_s[s]
        q = tau**2 / (2.0 * h[s])
        k = np.arange(len(x))
        rows.extend([k, k])
        cols.extend([s, s + 1])
        vals.extend([sign * (tau - q), sign * q])

    partial(sb, b_s, 1.0)
    partial(sa, a_s, -1.0)
    count = sb - sa  # whole segments between
    k = np.repeat(np.arange(len(a_s)), count)
    s = np.repeat(sa, count) + (np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count))
    rows.extend([k, k])
    cols.extend([s, s + 1])
    vals.extend([0.5 * h[s], 0.5 * h[s]])
    c = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(len(a_s), n))
    c.sum_duplicates()
    return sp.csr_matrix(sp.diags(1.0 / (b_s - a_s)) @ c)


@dataclass(frozen=True, eq=False)
class LinkTensors:
    """Compensated gravitation tensors of a gradiometer record averaged over time windows, and
    the covariance of what those means carry into a gradient link.

    The sensed tensors are compensated as :class:`aidnav.ins.GradiometerGravity` does
    (symmetric part; for a body-fixed unit its trace-free part plus ``dev(Omega_ib_b^2)``,
    restored from the gyro rates less a gyro bias, as
    :meth:`aidnav.ins.gravity_source.BoundGravity.restore_rotation`), rotated to ECEF sample
    by sample (the attitude of the initial trajectory or the Earth rotation angle) and
    averaged over each window as the mean of their linear interpolant (:func:`window_weights`).

    Noise (:meth:`link_covariance`): white float-output noise of density ``q`` is a sample
    of standard deviation ``q / sqrt(h)`` per output (``h`` the sample interval), rebuilt
    into the tensor by the instrument's least squares
    (:func:`aidnav.gravity.gradiometer_floats.tensor_from_float_outputs`); for a body-fixed unit
    the restored ``dev(Omega^2)`` adds the white gyro noise of the point-sampled rate
    (``N / sqrt(h_imu)`` per axis, to first order: ``dev(dW dW)`` is ``N^2 / h_imu``, 0.01 E
    at 1e-6 rad/sqrt(s) and 100 Hz; the correlation of that noise with the attitude the IMU
    factors integrate is neglected). A sample shared by two adjacent windows (a window edge
    between samples) is counted with its whole weight in each: the covariance of a sum of
    links, what the gravitation's random walk integrates, is then exact, and a single
    link's is overstated by about ``1 / (4 N)`` for ``N`` samples per window (2.5 % at
    1 s with 10 Hz samples).

    Attributes
    ----------
    weights : (m, n_g) sparse window weights (rows: windows, columns: samples)
    span_s : (m,) window lengths [s]
    bound : BoundGravity
        The compensated samples (``grad_t_s``, ``grad_T`` in the body or ECI frame; for a
        body-fixed unit ``grad_omega`` and :meth:`~aidnav.ins.gravity_source.BoundGravity.restore_rotation`).
    R_ef : (n_g, 3, 3) sample-frame-to-ECEF rotations; C_fm : (3, 3) instrument-to-sample-frame rotation
    sigma_out : (6,) standard deviation of a float-output sample [1/s^2]
    sigma_rate : standard deviation of a sampled gyro rate [rad/s] (0 for a stabilised unit)
    """

    weights: Any
    span_s: np.ndarray
    bound: Any
    R_ef: np.ndarray
    C_fm: np.ndarray
    sigma_out: np.ndarray
    sigma_rate: float

    @classmethod
    def build(cls, imu: ImuSamples, gradiometer: GradiometerSamples, attitude: Trajectory, a_s, b_s,
              output_noise_density, gyro_noise_density: float = 0.0) -> LinkTensors:  # fmt: skip
        """Windows ``[a_s[k], b_s[k]]`` [s] of ``gradiometer`` (mounting of the record) over ``imu``.

        ``attitude`` spans the record (body-fixed unit: its ``C_eb`` rotates the samples);
        ``output_noise_density`` [1/s^2 sqrt(s)], one or six (float outputs), and
        ``gyro_noise_density`` [rad/sqrt(s)] are white-noise densities.
        """
        bound = GradiometerGravity(gradiometer, np.zeros(3)).bind(imu)
        t = bound.grad_t_s
        body = gradiometer.mounting == "body"
        R_ef = interpolate_trajectory(attitude, np.clip(t, attitude.t_s[0], attitude.t_s[-1])).C_eb if body else np.swapaxes(frames.C_ie(t), 1, 2)
        C_fm = gradiometer.C_bm if body else gradiometer.C_im
        h_g = float(np.median(np.diff(gradiometer.t_s)))
        q = np.broadcast_to(np.asarray(output_noise_density, dtype=float), (6,))
        h_imu = float(np.median(np.diff(imu.t_s)))
        a, b = np.asarray(a_s, dtype=float), np.asarray(b_s, dtype=float)
        return cls(window_weights(t, a, b), b - a, bound, R_ef, C_fm, q / math.sqrt(h_g), gyro_noise_density / math.sqrt(h_imu) if body else 0.0)

    def mean_e(self, t_s: np.ndarray | None = None, gyro_bias_b: np.ndarray | None = None) -> np.ndarray:
        """Window means of the tensor [1/s^2], ECEF (m, 3, 3).

        A body-fixed unit with ``gyro_bias_b`` (k, 3) [rad/s] at the times ``t_s`` (k,): its
        rotation terms first restored from the rates less that bias (interpolated linearly).
        """
        b = self.bound
        if b.grad_omega is not None and gyro_bias_b is not None:
            bias = lambda t: np.stack([np.interp(t, t_s, gyro_bias_b[:, i]) for i in range(3)], axis=1)  # noqa: E731
            b.restore_rotation(b.grad_t_s[0], b.grad_t_s[-1], lambda w, t: w - bias(t))
        T_e = self.R_ef @ b.grad_T @ np.swapaxes(self.R_ef, 1, 2)
        return np.asarray(self.weights @ T_e.reshape(-1, 9)).reshape(-1, 3, 3)

    def calibration_mean_e(self, gradiometer: GradiometerSamples, errors: np.ndarray) -> np.ndarray:
        """Window means of the tensor's sensitivity to the calibration errors ``errors`` (indices
        into :data:`aidnav.gravity.gradiometer_floats.CALIBRATION_NAMES`), ECEF (m, p, 3, 3) [1/s^2 per
        unit]: :func:`aidnav.gravity.gradiometer_floats.calibration_sensitivity` of the recorded sensed
        tensors (``gradiometer``, the record of :meth:`build`), rotated like the tensors."""
        t = self.bound.grad_t_s
        j0 = int(np.searchsorted(gradiometer.t_s, t[0] - 1e-9))
        S = calibration_sensitivity(gradiometer.G_m[j0 : j0 + len(t)])[:, errors]
        R = (self.R_ef @ self.C_fm)[:, None]
        S_e = R @ S @ np.swapaxes(R, -1, -2)
        return np.asarray(self.weights @ S_e.reshape(len(t), -1)).reshape(-1, len(errors), 3, 3)

    def link_covariance(self, dr_e: np.ndarray) -> np.ndarray:
        """Covariance (m, 3, 3) [m^2/s^4] of the noise of ``mean_e()[k] @ dr_e[k]`` (``dr_e`` (m, 3) [m], ECEF)."""
        c = self.weights.tocoo()
        k, s = c.row, c.col
        # a sample counted with its whole weight over the windows, in the units of window k
        whole = np.asarray((sp.diags(self.span_s) @ self.weights).sum(axis=0)).ravel()
        p = c.data * whole[s] / self.span_s[k]
        R_em = self.R_ef[s] @ self.C_fm
        u_m = np.einsum("nji,nj->ni", R_em, dr_e[k])
        Eu = np.einsum("jab,nb->nja", REBUILD, u_m)  # (nnz, 6, 3): the link noise of a unit sample of each output
        Q = np.einsum("nja,j,njb->nab", Eu, self.sigma_out**2, Eu)
        Q = R_em @ Q @ np.swapaxes(R_em, 1, 2)
        if self.sigma_rate > 0.0:
            M = self._rate_sensitivity(k, s, dr_e)
            Q = Q + self.sigma_rate**2 * M @ np.swapaxes(M, 1, 2)
        out = np.zeros((len(self.span_s), 3, 3))
        np.add.at(out, k, p[:, None, None] * Q)
        return out

    def gyro_bias_jacobian(self, dr_e: np.ndarray) -> np.ndarray:
        """Body-fixed unit: ``d(mean_e(t, b)[k] @ dr_e[k]) / d b`` (m, 3, 3) [1/s^2 m per rad/s],
        ECEF rows, for a gyro bias ``b`` (body axes) constant over each window: the rotation terms
        are restored from ``omega - b``, so minus the window mean of ``d(dev(W W) dr) / d omega``."""
        c = self.weights.tocoo()
        M = self._rate_sensitivity(c.row, c.col, dr_e)
        out = np.zeros((len(self.span_s), 3, 3))
        np.add.at(out, c.row, -c.data[:, None, None] * M)
        return out

    def _rate_sensitivity(self, k: np.ndarray, s: np.ndarray, dr_e: np.ndarray) -> np.ndarray:
        """``d(R dev(W W) R^T dr_e[k]) / d omega`` at the samples ``s`` (nnz, 3, 3), ``W = [omega x]``
        (the sampled rates; ``R`` their body-to-ECEF rotations)."""
        R = self.R_ef[s]
        u_b = np.einsum("nji,nj->ni", R, dr_e[k])
        W = frames.skew(self.bound.grad_omega[s])
        K = np.einsum("nab,ibc->inac", W, _SKEW_BASIS)
        return R @ np.einsum("inab,nb->nai", _trace_free(K + np.swapaxes(K, -1, -2)), u_b)


_SKEW_BASIS = frames.skew(np.eye(3))


def _trace_free(A: np.ndarray) -> np.ndarray:
    """``A - tr(A)/3 I`` of tensors ``A (..., 3, 3)``."""
    return A - np.trace(A, axis1=-2, axis2=-1)[..., None, None] / 3.0 * np.eye(3)


# --------------------------------------------------------------------------------------------
# preintegration
# --------------------------------------------------------------------------------------------


def _preintegration_params(noise: ImuNoise, integration: float) -> gtsam.PreintegrationCombinedParams:
    p = gtsam.PreintegrationCombinedParams.MakeSharedU(0.0)  # gravity comes from the G variables
    p.setAccelerometerCovariance(np.eye(3) * noise.accel_white_mps2_sqrt_s**2)
    p.setGyroscopeCovariance(np.eye(3) * noise.gyro_white_rad_sqrt_s**2)
    p.setIntegrationCovariance(np.eye(3) * integration)
    # a tiny floor keeps the 15 x 15 covariance regular when a random walk is zero
    p.setBiasAccCovariance(np.eye(3) * max(noise.accel_bias_rw_mps2_sqrt_s**2, 1e-30))
    p.setBiasOmegaCovariance(np.eye(3) * max(noise.gyro_bias_rw_radps_sqrt_s**2, 1e-34))
    p.setOmegaCoriolis(np.array(OMEGA_IE_E))
    return p


def step_samples(imu: ImuSamples) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Piecewise-constant steps from instantaneous samples: means of consecutive samples, the
    accelerometer mean rotated by half the step's rotation (gtsam applies each step's specific
    force in the attitude at the start of the step).

    Returns
    -------
    f_b, omega_ib_b : (n - 1, 3) step values [m/s^2], [rad/s]
    dt_s : (n - 1,) step lengths [s]
    """
    dt = np.diff(imu.t_s)
    w = 0.5 * (imu.omega_ib_b[1:] + imu.omega_ib_b[:-1])
    f = 0.5 * (imu.f_b[1:] + imu.f_b[:-1])
    f = Rotation.from_rotvec(w * (0.5 * dt)[:, None]).apply(f)
    return f, w, dt


def preintegrate(imu: ImuSamples, nodes: np.ndarray, noise: ImuNoise, integration: float) -> list:
    """One ``PreintegratedCombinedMeasurements`` per node interval (zero bias linearization point)."""
    f, w, dt = step_samples(imu)
    params = _preintegration_params(noise, integration)
    zero = gtsam.imuBias.ConstantBias()
    pims = []
    dt = dt.tolist()
    for k0, k1 in zip(nodes[:-1], nodes[1:]):
        pim = gtsam.PreintegratedCombinedMeasurements(params, zero)
        integrate = pim.integrateMeasurement
        for fi, wi, di in zip(f[k0:k1], w[k0:k1], dt[k0:k1]):
            integrate(fi, wi, di)
        pims.append(pim)
    return pims


# --------------------------------------------------------------------------------------------
# linear factors (relinearized in the Gauss-Newton loop)
# --------------------------------------------------------------------------------------------


@dataclass
class _Linear:
    """A batch of whitened linear factors ``|| sum_j A_j dx_j - b ||^2`` of identical structure."""

    keys: list  # list of arrays of keys, one per term
    A: list  # list of (m, rows, dim) arrays
    b: np.ndarray  # (m, rows)

    def add_to(self, gfg: gtsam.GaussianFactorGraph) -> None:
        unit = gtsam.noiseModel.Unit.Create(self.b.shape[1])
        keys = [np.broadcast_to(k, self.b.shape[:1]).tolist() for k in self.keys]
        add = gfg.add
        if len(keys) > 3:
            for i, b in enumerate(self.b):
                gfg.push_back(_jacobian_factor([k[i] for k in keys], [A[i] for A in self.A], b, unit))
        elif len(keys) == 1:
            for k0, A0, b in zip(*keys, *self.A, self.b):
                add(k0, A0, b, unit)
        elif len(keys) == 2:
            for k0, k1, A0, A1, b in zip(*keys, *self.A, self.b):
                add(k0, A0, k1, A1, b, unit)
        else:
            for k0, k1, k2, A0, A1, A2, b in zip(*keys, *self.A, self.b):
                add(k0, A0, k1, A1, k2, A2, b, unit)

    @property
    def chi2(self) -> float:
        return float(np.sum(self.b**2))


def _jacobian_factor(keys: list, A: list, b: np.ndarray, unit) -> gtsam.JacobianFactor:
    """The linear factor ``|| sum_j A_j dx_j - b ||^2`` on any number of keys (gtsam's Python
    ``JacobianFactor`` takes at most three): a ``CustomFactor`` of that residual, linearized once."""

    def error(this, values, H):
        if H is not None:
            for j, a in enumerate(A):
                H[j] = a
        return -b

    return gtsam.CustomFactor(unit, keys, error).linearize(gtsam.Values())


def _apply(W: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``W[k] @ x[k]`` for matrices (m, 3, 3) and vectors (m, 3)."""
    return np.einsum("nij,nj->ni", W, x)


def _whitener(cov: np.ndarray) -> np.ndarray:
    """``W`` with ``W^T W = cov^-1`` (``W = L^-1``, ``L L^T = cov``) for covariances (m, 3, 3)."""
    return np.linalg.inv(np.linalg.cholesky(cov))


def _pose_jac_position(C: np.ndarray) -> np.ndarray:
    """d r_e / d xi of a Pose3 retraction ``xi = (rotation, translation)``: ``[0, C_eb]``, (n, 3, 6)."""
    J = np.zeros((len(C), 3, 6))
    J[:, :, 3:] = C
    return J


def _pose_jac_rotation(C: np.ndarray) -> np.ndarray:
    """d psi_e / d xi: ``[C_eb, 0]``, (n, 3, 6) (psi_e the ECEF rotation vector of ``C_est C_ref^T``)."""
    J = np.zeros((len(C), 3, 6))
    J[:, :, :3] = C
    return J


def _trace_free_basis() -> np.ndarray:
    """Basis tensors (5, 3, 3) of the components ``xx, xy, xz, yy, yz`` (``zz = -xx - yy``)."""
    E = np.zeros((5, 3, 3))
    for c, (i, j) in enumerate(GRADIENT_COMPONENTS):
        E[c, i, j] = E[c, j, i] = 1.0
        if i == j:
            E[c, 2, 2] = -1.0
    return E


_TRACE_FREE = _trace_free_basis()


def trace_free_tensor(b: np.ndarray) -> np.ndarray:
    """Symmetric trace-free tensor (n, 3, 3) of its components ``b`` (n, 5) ``xx, xy, xz, yy, yz``."""
    return np.einsum("nc,cij->nij", b, _TRACE_FREE)


def trace_free_jacobian(u: np.ndarray) -> np.ndarray:
    """``E(u)`` (n, 3, 5) with ``trace_free_tensor(b) @ u == E(u) @ b`` for vectors ``u`` (n, 3)."""
    return np.einsum("cij,nj->nic", _TRACE_FREE, u)


@dataclass
class _State:
    """The current estimate as arrays (node-wise), extracted from gtsam Values."""

    r: np.ndarray
    v: np.ndarray
    C: np.ndarray
    bias: np.ndarray  # (n, 6) acc, gyro
    gamma: np.ndarray  # (n - 1, 3)
    baro_bias: np.ndarray | None
    dgamma: np.ndarray | None = None  # (n - 2, 3) link increments U_k (with a gradiometer bias)
    grad_c: np.ndarray | None = None  # (5,) constant part of B_m
    grad_b: np.ndarray | None = None  # (number of bias variables, 5) B_m (with a Gauss-Markov part)
    dgamma_known: np.ndarray | None = None  # (m, 3) W_i of the known-gravity ties (with a gradiometer bias)
    anomaly: np.ndarray | None = None  # (n - 1, 3) A_k, field mode with a correlation length
    calib: np.ndarray | None = None  # (p,) the estimated calibration errors (gradiometer mode)
    odometer_scale: float = 0.0  # the odometer's scale factor (with an odometer aid)
    nhc_mounting: np.ndarray = field(default_factory=lambda: np.zeros(2))  # the mounting's pitch and yaw errors [rad]


class _Problem:
    """The graph of one smoothing run: nonlinear IMU factors and the relinearized linear factors."""

    def __init__(self, imu, init: Trajectory, nodes, fixes, baro, gradiometer, known_gravity, params: SmootherParams, attitude: Trajectory, aids=()):
        self.p = params
        self.t = np.array(imu.t_s[nodes])
        self.n = n = len(nodes)
        self.kX, self.kV, self.kH, self.kB = (np.array([sym(k) for k in range(n)], dtype=np.int64) for sym in (_X, _V, _H, _B))
        self.aids = None
        if aids:  # the land-vehicle aids as factors at the nodes
            from aidnav.estimation.smoother_aids import NodeAids

            self.aids = NodeAids(aids, imu, self.t, {"X": self.kX, "V": self.kV, "B": self.kB}, params.odometer_scale_sigma,
                                 mounting_sigma=params.nhc_mounting_sigma)
        self.kG = np.array([_G(k) for k in range(n - 1)], dtype=np.int64)
        self.t_mid = 0.5 * (self.t[1:] + self.t[:-1])
        self.fixes = fixes
        self.baro = baro
        self.gradiometer = gradiometer is not None
        imu_dt = float(np.median(np.diff(imu.t_s)))
        # measurement -> node attachments
        self.fix_node = nearest_sample(self.t, fixes.t_s) if fixes is not None else np.zeros(0, int)
        self.baro_node = nearest_sample(self.t, baro.t_s) if baro is not None else np.zeros(0, int)
        self.prior_node = self._anchored("StatePrior.t_s", np.array([pr.t_s for pr in params.priors]), imu_dt)
        # gravity model of each interval
        if self.gradiometer:
            if known_gravity is None:
                raise ConfigError("known_gravity: expected the gravitation known at some instants for the gradiometer mode, got None")
            self.known_node = self._anchored("KnownGravity.t_s", known_gravity.t_s, imu_dt)
            # the interval each is tied to (the one starting at the node, the last one at the end)
            self.known_interval = kk = np.minimum(self.known_node, n - 2)
            self.known_sign = np.where(kk == self.known_node, 0.5, -0.5)  # r_mid - r_j = +-(r_{k+1} - r_k) / 2
            self.known = known_gravity
            self.mounting, self.C_bm = gradiometer.mounting, gradiometer.C_bm
            # tensor windows: each link between interval midpoints, then each tie's node-to-midpoint half interval
            self.n_links = max(n - 2, 0)
            t_j, t_m = self.t[self.known_node], self.t_mid[kk]
            self.windows = LinkTensors.build(
                imu, gradiometer, attitude, np.concatenate([self.t_mid[:-1], np.minimum(t_j, t_m)]),
                np.concatenate([self.t_mid[1:], np.maximum(t_j, t_m)]), params.gradient_noise_density, params.imu.gyro_white_rad_sqrt_s,
            )  # fmt: skip
            G = self.windows.mean_e()
            self.Gamma_link, self.Gamma_known = G[: self.n_links], G[self.n_links :]
            # whitening of the links and ties, their noise evaluated on the initial trajectory
            r_mid0 = 0.5 * (init.r_e[1:] + init.r_e[:-1])
            cov = self.windows.link_covariance(np.concatenate([np.diff(r_mid0, axis=0), self.known_sign[:, None] * (init.r_e[kk + 1] - init.r_e[kk])]))
            cov[: self.n_links] += params.gravity_link_sigma_mps2**2 * np.eye(3)
            cov[self.n_links :] += known_gravity.sigma_mps2[:, None, None] ** 2 * np.eye(3)
            W = _whitener(cov)
            self.W_link, self.W_known = W[: self.n_links], W[self.n_links :]
            if self.mounting == "stabilised":
                self.C_em_node = np.swapaxes(frames.C_ie(self.t), 1, 2) @ gradiometer.C_im
            # calibration errors: one variable of the errors that act on the tensor, their
            # sensitivity averaged over the windows like the tensors (links, then ties)
            sig = params.gradiometer_calibration_sigma
            self.calib_errors = np.zeros(0, int) if sig is None else np.flatnonzero((sig > 0) & CALIBRATION_OBSERVABLE)
            if len(self.calib_errors):
                S = self.windows.calibration_mean_e(gradiometer, self.calib_errors)
                self.S_link, self.S_known = S[: self.n_links], S[self.n_links :]
        elif params.gravity_field is None:
            raise ConfigError("SmootherParams.gravity_field: expected a gravitation field without a gradiometer, got None")
        elif known_gravity is not None:
            raise ConfigError("known_gravity: expected None without a gradiometer (the field gives the gravitation), got KnownGravity")
        elif params.gradiometer_bias_sigma is not None:
            raise ConfigError("SmootherParams.gradiometer_bias_sigma: expected None without a gradiometer, got a sigma")
        elif params.gradiometer_calibration_sigma is not None:
            raise ConfigError("SmootherParams.gradiometer_calibration_sigma: expected None without a gradiometer, got a sigma")
        self.calibrated = self.gradiometer and len(self.calib_errors) > 0
        # field mode with a correlated anomaly: A_k per interval, correlation over the initial track's distances
        self.correlated = not self.gradiometer and params.gravity_correlation_length_m is not None
        if self.correlated:
            self.kA = np.array([_A(k) for k in range(n - 1)], dtype=np.int64)
            r_mid0 = 0.5 * (init.r_e[1:] + init.r_e[:-1])
            self.anomaly_phi = np.exp(-np.linalg.norm(np.diff(r_mid0, axis=0), axis=1) / params.gravity_correlation_length_m)
        # gradiometer bias: a constant C (one variable) plus, with a Gauss-Markov part, the bias D_i
        # every gradiometer_bias_interval_s (node k uses D of its group bias_group[k])
        self.grad_bias = self.gradiometer and params.gradiometer_bias_sigma is not None
        self.grad_gm = self.grad_bias and bool(params.gradiometer_bias_gm_sigma.any())
        if self.grad_bias:
            self.kU = np.array([_U(k) for k in range(max(n - 2, 0))], dtype=np.int64)
            self.kW = np.array([_W(i) for i in range(len(self.known_node))], dtype=np.int64)
            if self.grad_gm:
                _, first, self.bias_group = np.unique(np.floor((self.t - self.t[0]) / params.gradiometer_bias_interval_s), return_index=True, return_inverse=True)
                self.t_bias = self.t[first]
                self.kD = np.array([_D(i) for i in self.bias_group], dtype=np.int64)
            else:
                self.kD = np.full(n, _C(0), dtype=np.int64)
        self._check_contradictions()

    # ---- checks
    def _anchored(self, name: str, t_s: np.ndarray, imu_dt: float) -> np.ndarray:
        """Nodes of instants that must fall on a node (within half an IMU step)."""
        j = nearest_sample(self.t, t_s)
        off = np.abs(self.t[j] - t_s)
        if (off > 0.51 * imu_dt).any():
            i = int(np.argmax(off))
            raise DataError(f"{name}: expected within half an IMU step of a node, got {float(t_s[i])!r} s (nearest node {float(self.t[j[i]])!r} s)")
        return j

    def _check_contradictions(self) -> None:
        """Raise when two position priors/fixes attached to one node disagree beyond ``contradiction_chi2``."""
        items = [(j, pr.r_e, pr.sigma_r_n_m, f"prior at t={pr.t_s!r}") for pr, j in zip(self.p.priors, self.prior_node)]
        if self.fixes is not None:
            items += [(j, self.fixes.r_e[i], self.fixes.sigma_n_m[i], f"fix at t={float(self.fixes.t_s[i])!r}") for i, j in enumerate(self.fix_node)]
        by_node: dict[int, list] = {}
        for item in items:
            by_node.setdefault(int(item[0]), []).append(item)
        for group in by_node.values():
            for a in range(len(group)):
                for b in range(a + 1, len(group)):
                    _, ra, sa, na = group[a]
                    _, rb, sb, nb = group[b]
                    d_n = frames.C_en_at(ra[None])[0].T @ (ra - rb)
                    chi2 = float(np.sum(d_n**2 / (sa**2 + sb**2)))
                    if chi2 > self.p.contradiction_chi2:
                        raise EstimationError(
                            f"priors: expected the {na} and the {nb} to agree within chi2 {self.p.contradiction_chi2:g}, got chi2 {chi2:.4g} ({np.linalg.norm(d_n):.4g} m apart)"
                        )

    # ---- values
    def values(self, s: _State) -> gtsam.Values:
        vals = gtsam.Values()
        for k in range(self.n):  # the overload named: gtsam's Python insert tries its 47 in turn otherwise
            vals.insert(_X(k), pose3=gtsam.Pose3(gtsam.Rot3(s.C[k]), s.r[k]))
            vals.insert(_V(k), s.v[k])
            vals.insert(_B(k), constant_bias=gtsam.imuBias.ConstantBias(s.bias[k, :3], s.bias[k, 3:]))
            if s.baro_bias is not None:
                vals.insert(_H(k), np.array([s.baro_bias[k]]))
        for k in range(self.n - 1):
            vals.insert(_G(k), s.gamma[k])
            if s.anomaly is not None:
                vals.insert(_A(k), s.anomaly[k])
        if self.grad_bias:
            for keys, x in ((self.kU, s.dgamma), (self.kW, s.dgamma_known)):
                for key, xk in zip(keys, x):
                    vals.insert(int(key), xk)
            vals.insert(_C(0), s.grad_c)
            for i in range(self.n_bias_groups):
                vals.insert(_D(i), s.grad_b[i])
        if self.calibrated:
            vals.insert(_K(0), s.calib)
        if self.aids is not None:
            self.aids.insert(vals, s)
        return vals

    def state(self, vals: gtsam.Values) -> _State:
        s = self._nav_state(vals)
        if self.aids is not None:
            self.aids.extract(vals, s)
        return s

    def _nav_state(self, vals: gtsam.Values) -> _State:
        pose = gtsam.utilities.extractPose3(vals)  # (n, 12): the rotation matrix by rows, the translation
        r, C = pose[:, 9:], pose[:, :9].reshape(-1, 3, 3)
        vectors = lambda c, m, d: gtsam.utilities.extractVectors(vals, c) if m else np.zeros((0, d))  # noqa: E731 (keys c0 .. c(m-1))
        v = vectors("v", self.n, 3)
        bias = np.array([vals.atConstantBias(_B(k)).vector() for k in range(self.n)])
        gamma = vectors("g", self.n - 1, 3)
        hb = vectors("h", self.n, 1)[:, 0] if self.baro is not None else None
        if self.correlated:
            return _State(r, v, C, bias, gamma, hb, anomaly=vectors("a", self.n - 1, 3))
        calib = vals.atVector(_K(0)) if self.calibrated else None
        if not self.grad_bias:
            return _State(r, v, C, bias, gamma, hb, calib=calib)
        dgamma = vectors("u", len(self.kU), 3)
        grad_b = vectors("d", self.n_bias_groups, 5) if self.grad_gm else None
        dgamma_known = vectors("w", len(self.kW), 3)
        return _State(r, v, C, bias, gamma, hb, dgamma, vals.atVector(_C(0)), grad_b, dgamma_known, calib=calib)

    # ---- nonlinear part
    def imu_graph(self, pims) -> gtsam.NonlinearFactorGraph:
        g = gtsam.NonlinearFactorGraph()
        for k, pim in enumerate(pims):
            g.add(gtsam.CombinedImuFactorWithGravityVector(_X(k), _V(k), _X(k + 1), _V(k + 1), _B(k), _B(k + 1), _G(k), pim))
        if self.aids is not None:
            for f in self.aids.nonlinear():
                g.add(f)
        return g

    # ---- linear part
    def linear(self, s: _State) -> list[_Linear]:
        out = [*self._priors(s), self._bias_prior(s), *self._gravity(s)]
        if self.grad_bias:
            out += self._gradiometer_bias(s)
        if self.calibrated:
            sig = self.p.gradiometer_calibration_sigma[self.calib_errors]
            out.append(_Linear([np.array([_K(0)])], [np.diag(1.0 / sig)[None]], (-s.calib / sig)[None]))
        if self.fixes is not None and len(self.fixes):
            out.append(self._fixes(s))
        if self.baro is not None and len(self.baro):
            out += self._baro(s)
        if self.aids is not None:
            out += self.aids.linear(s, self._accel(s))
        return out

    def _accel(self, s: _State) -> np.ndarray:
        """Node accelerations [m/s^2] from the current velocities (central differences)."""
        return np.gradient(s.v, self.t, axis=0)

    def _shifted(self, s: _State, node: np.ndarray, t_meas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dt = t_meas - self.t[node]
        r = s.r[node] + s.v[node] * dt[:, None] + 0.5 * self._accel(s)[node] * (dt**2)[:, None]
        return r, dt

    def _priors(self, s: _State) -> list[_Linear]:
        """One factor per prior on ``X_j`` and ``V_j``: position, velocity and attitude rows present."""
        out = []
        for pr, j in zip(self.p.priors, self.prior_node):
            C_ne = frames.C_en_at(pr.r_e[None])[0].T
            W = C_ne / pr.sigma_r_n_m[:, None]
            A_pose, A_vel, b = [W @ _pose_jac_position(s.C[j : j + 1])[0]], [np.zeros((3, 3))], [-W @ (s.r[j] - pr.r_e)]
            if pr.v_e is not None:
                W = C_ne / pr.sigma_v_n_mps[:, None]
                A_pose.append(np.zeros((3, 6)))
                A_vel.append(W)
                b.append(-W @ (s.v[j] - pr.v_e))
            if pr.C_eb is not None:
                W = C_ne / pr.sigma_psi_n_rad[:, None]
                A_pose.append(W @ _pose_jac_rotation(s.C[j : j + 1])[0])
                A_vel.append(np.zeros((3, 3)))
                b.append(-W @ frames.dcm_to_rotvec(s.C[j] @ pr.C_eb.T)[0])
            out.append(_Linear([self.kX[j : j + 1], self.kV[j : j + 1]], [np.vstack(A_pose)[None], np.vstack(A_vel)[None]], np.concatenate(b)[None]))
        return out

    def _bias_prior(self, s: _State) -> _Linear:
        n = self.p.imu
        sig = np.r_[np.full(3, max(n.accel_bias_mps2, 1e-12)), np.full(3, max(n.gyro_bias_radps, 1e-15))]
        return _Linear([np.array([_B(0)])], [np.diag(1.0 / sig)[None]], (-s.bias[0] / sig)[None])

    def _fixes(self, s: _State) -> _Linear:
        fx = self.fixes
        node = self.fix_node
        r, dt = self._shifted(s, node, fx.t_s)
        W = np.swapaxes(frames.C_en_at(fx.r_e), 1, 2) / fx.sigma_n_m[:, :, None]
        A_pose = W @ _pose_jac_position(s.C[node])
        A_vel = W * dt[:, None, None]
        b = -np.einsum("nij,nj->ni", W, r - fx.r_e)
        return _Linear([self.kX[node], self.kV[node]], [A_pose, A_vel], b)

    def _baro(self, s: _State) -> list[_Linear]:
        p, bs = self.p, self.baro
        node = self.baro_node
        r, dt = self._shifted(s, node, bs.t_s)
        lat, lon, h = frames.ecef_to_geodetic(r)
        up = -frames.C_en(lat, lon)[:, :, 2]  # ellipsoid normal = d h / d r_e
        w = 1.0 / p.baro_noise_m
        A_pose = w * np.einsum("ni,nij->nj", up, _pose_jac_position(s.C[node]))[:, None, :]
        A_vel = (w * up * dt[:, None])[:, None, :]
        A_hb = np.full((len(node), 1, 1), w)
        b = (-w * (h + s.baro_bias[node] - bs.h_m))[:, None]
        meas = _Linear([self.kX[node], self.kV[node], self.kH[node]],
                       [A_pose, A_vel, A_hb], b)  # fmt: skip
        # Gauss-Markov bias chain b_{k+1} = phi b_k + w, and the prior of b_0
        phi = np.exp(-np.diff(self.t) / p.baro_bias_tau_s)
        q = p.baro_bias_sigma_m * np.sqrt(1.0 - phi**2)
        k = np.arange(self.n - 1)
        chain = _Linear(
            [self.kH[k], self.kH[k + 1]],
            [(-phi / q)[:, None, None], (1.0 / q)[:, None, None]],
            (-(s.baro_bias[1:] - phi * s.baro_bias[:-1]) / q)[:, None],
        )
        prior = _Linear([np.array([_H(0)])], [np.array([[[1.0 / p.baro_bias_sigma_m]]])], np.array([[-s.baro_bias[0] / p.baro_bias_sigma_m]]))
        return [meas, chain, prior]

    def _gravity(self, s: _State) -> list[_Linear]:
        n = self.n
        k = np.arange(n - 1)
        r_mid = 0.5 * (s.r[1:] + s.r[:-1])
        I3 = np.broadcast_to(np.eye(3), (n - 1, 3, 3))
        if self.correlated:
            return self._correlated_anomaly(s, r_mid)
        if not self.gradiometer:
            f = self.p.gravity_field
            w = 1.0 / self.p.gravity_sigma_mps2
            Gamma = f.gradient(r_mid)
            A0 = -0.5 * w * Gamma @ _pose_jac_position(s.C[:-1])
            A1 = -0.5 * w * Gamma @ _pose_jac_position(s.C[1:])
            b = -w * (s.gamma - f.gravitation(r_mid))
            return [_Linear([self.kG[k], self.kX[k], self.kX[k + 1]],
                            [w * I3, A0, A1], b)]  # fmt: skip
        out = []
        B_e = self._bias_e(s) if self.grad_bias else None
        split = 1.0 if B_e is None else math.sqrt(2.0)  # split factors: each half of the covariance (see the module docstring)
        Gamma_link, Gamma_known = self._tensors(s)
        dr_mid, dr = r_mid[1:] - r_mid[:-1], self.known_lever(s)
        # a body-fixed unit's window means move with the gyro bias they are restored with
        J_b = self.windows.gyro_bias_jacobian(np.concatenate([dr_mid, dr])) if self.mounting == "body" else None
        if n > 2:
            # links G_{k+1} - G_k = (Gamma_k - B_e,k+1) (r_mid,k+1 - r_mid,k), Gamma_k the window mean, through v_{k+1} for the Jacobian
            j = np.arange(n - 2)
            dt_mid = self.t_mid[1:] - self.t_mid[:-1]
            W = split * self.W_link
            K = self._calibration(s, self.S_link, dr_mid, W) if self.calibrated else ([], [], 0.0)
            Bg = self._gyro_bias(J_b, slice(None, self.n_links), j + 1, W)
            if B_e is None:
                res = s.gamma[1:] - s.gamma[:-1] - np.einsum("nij,nj->ni", Gamma_link, dr_mid) + K[2]
                out.append(_Linear([self.kG[j], self.kG[j + 1], self.kV[j + 1], *K[0], *Bg[0]],
                                   [-W, W, -W @ Gamma_link * dt_mid[:, None, None], *K[1], *Bg[1]], -_apply(W, res)))  # fmt: skip
            else:
                Gamma = Gamma_link - B_e[1:-1]
                C_em = self._C_em(s)[1:-1]
                A_D = C_em @ trace_free_jacobian(np.einsum("nji,nj->ni", C_em, dr_mid))
                res_a = s.gamma[1:] - s.gamma[:-1] - s.dgamma
                res_b = s.dgamma - np.einsum("nij,nj->ni", Gamma, dr_mid) + K[2]
                out.append(_Linear([self.kG[j], self.kG[j + 1], self.kU[j]], [-W, W, -W], -_apply(W, res_a)))
                out.append(_Linear([self.kU[j], self.kV[j + 1], self.kD[j + 1], *K[0], *Bg[0]],
                                   [W, -W @ Gamma * dt_mid[:, None, None], W @ A_D, *K[1], *Bg[1]], -_apply(W, res_b)))  # fmt: skip
        # known gravitation at nodes: tied to the adjacent interval, G_k = gamma_known + (Gamma - B_e) (r_mid,k - r_j),
        # Gamma the mean over the half interval between the node and the midpoint
        kg = self.known
        j, kk, sign = self.known_node, self.known_interval, self.known_sign
        W = split * self.W_known
        Gamma_dr = np.einsum("nij,nj->ni", Gamma_known, dr)
        A_k = sign[:, None, None] * W @ Gamma_known @ _pose_jac_position(s.C[kk])
        A_k1 = -sign[:, None, None] * W @ Gamma_known @ _pose_jac_position(s.C[kk + 1])
        K = self._calibration(s, self.S_known, dr, W) if self.calibrated else ([], [], 0.0)
        Bg = self._gyro_bias(J_b, slice(self.n_links, None), j, W)
        if B_e is None:
            res = s.gamma[kk] - kg.gamma_e - Gamma_dr + K[2]
            out.append(_Linear([self.kG[kk], self.kX[kk], self.kX[kk + 1], *K[0], *Bg[0]], [W, A_k, A_k1, *K[1], *Bg[1]], -_apply(W, res)))
            return out
        # with a bias: split like the links, through W_i = Gamma dr (the position Jacobian of B_e dr dropped, see the module docstring)
        C_em = self._C_em(s)[j]
        A_D = C_em @ trace_free_jacobian(np.einsum("nji,nj->ni", C_em, dr))
        res_a = s.dgamma_known - Gamma_dr
        res_b = s.gamma[kk] - kg.gamma_e - s.dgamma_known + np.einsum("nij,nj->ni", B_e[j], dr) + K[2]
        out.append(_Linear([self.kW, self.kX[kk], self.kX[kk + 1], *Bg[0]], [W, A_k, A_k1, *Bg[1]], -_apply(W, res_a)))
        out.append(_Linear([self.kG[kk], self.kW, self.kD[j], *K[0]], [W, -W, W @ A_D, *K[1]], -_apply(W, res_b)))
        return out

    def _calibration(self, s: _State, S_e: np.ndarray, dr: np.ndarray, W: np.ndarray) -> tuple[list, list, np.ndarray]:
        """The calibration term of links or ties over the levers ``dr`` (m, 3) [m]: the true tensor
        is the measured mean less ``sum_p S_e,p c_p``, so each residual gains ``J c`` with
        ``J = [S_e,p dr]_p`` (m, 3, p). Returns its key, whitened Jacobian ``W J`` and ``J c``."""
        J = np.einsum("npij,nj->nip", S_e, dr)
        return [np.full(len(dr), _K(0), dtype=np.int64)], [W @ J], np.einsum("nip,p->ni", J, s.calib)

    def _gyro_bias(self, J_b: np.ndarray | None, windows: slice, nodes: np.ndarray, W: np.ndarray) -> tuple[list, list]:
        """The gyro-bias term of links or ties (``windows`` of ``J_b``, the windows' Jacobian
        :meth:`LinkTensors.gyro_bias_jacobian` at their levers; None for a stabilised unit): the
        key ``B`` of the node inside each window and the whitened Jacobian of the residual
        ``... - Gamma(b) dr`` on the bias's gyro part (the bias taken constant over the window)."""
        if J_b is None:
            return [], []
        J = np.zeros((len(nodes), 3, 6))
        J[:, :, 3:] = -J_b[windows]
        return [self.kB[nodes]], [W @ J]

    def _correlated_anomaly(self, s: _State, r_mid: np.ndarray) -> list[_Linear]:
        """Field mode with a correlation length: ``G_k = f(r_mid,k) + A_k`` (a stiff tie, its position
        Jacobian through the interval's first node), ``A_0`` of sigma ``gravity_sigma_mps2`` and the
        chain ``A_{k+1} = phi_k A_k + w_k``, ``phi_k = exp(-ds_k / L)`` over the along-track distance."""
        p, f = self.p, self.p.gravity_field
        m = self.n - 1
        k = np.arange(m)
        I3 = np.broadcast_to(np.eye(3), (m, 3, 3))
        w = 1.0 / p.gravity_link_sigma_mps2
        A_x = -w * f.gradient(r_mid) @ _pose_jac_position(s.C[:-1])
        tie = _Linear([self.kG[k], self.kA[k], self.kX[k]], [w * I3, -w * I3, A_x], -w * (s.gamma - s.anomaly - f.gravitation(r_mid)))
        w0 = 1.0 / p.gravity_sigma_mps2
        out = [tie, _Linear([self.kA[:1]], [w0 * I3[:1]], -w0 * s.anomaly[:1])]
        if m > 1:
            phi = self.anomaly_phi[:, None, None]
            wq = (1.0 / (p.gravity_sigma_mps2 * np.sqrt(1.0 - self.anomaly_phi**2)))[:, None, None]
            res = s.anomaly[1:] - self.anomaly_phi[:, None] * s.anomaly[:-1]
            out.append(_Linear([self.kA[:-1], self.kA[1:]], [-wq * phi * I3[1:], wq * I3[1:]], -wq[:, :, 0] * res))
        return out

    def _tensors(self, s: _State) -> tuple[np.ndarray, np.ndarray]:
        """Window-mean tensors of the links and the known-gravity ties [1/s^2], ECEF; a body-fixed
        unit's rotation terms restored from the rates compensated with the current gyro bias."""
        if self.mounting == "body":
            G = self.windows.mean_e(self.t, s.bias[:, 3:])
            return G[: self.n_links], G[self.n_links :]
        return self.Gamma_link, self.Gamma_known

    def known_lever(self, s: _State) -> np.ndarray:
        """``r_mid,k - r_j`` of the known-gravity ties (m, 3) [m], ECEF."""
        kk = self.known_interval
        return self.known_sign[:, None] * (s.r[kk + 1] - s.r[kk])

    def _C_em(self, s: _State) -> np.ndarray:
        """Instrument-to-ECEF rotation at the nodes: ``C_eb C_bm`` (current attitude) or ``C_ei(t) C_im``."""
        return s.C @ self.C_bm if self.mounting == "body" else self.C_em_node

    def _bias_e(self, s: _State) -> np.ndarray:
        """Gradiometer bias at the nodes in ECEF, ``C_em B_m C_me`` (n, 3, 3) [1/s^2]."""
        C_em = self._C_em(s)
        return C_em @ trace_free_tensor(self.bias_nodes(s)) @ np.swapaxes(C_em, 1, 2)

    @property
    def n_bias_groups(self) -> int:
        """Number of Gauss-Markov bias variables ``D_i`` (0 for a constant bias)."""
        return len(self.t_bias) if self.grad_gm else 0

    def bias_nodes(self, s: _State) -> np.ndarray:
        """Gradiometer bias ``B_m`` at the nodes (n, 5) [1/s^2]."""
        return s.grad_b[self.bias_group] if self.grad_gm else np.broadcast_to(s.grad_c, (self.n, 5))

    def _gradiometer_bias(self, s: _State) -> list[_Linear]:
        """``B_k = c + x_k``: prior of the constant ``c`` and, with a Gauss-Markov part, of ``B_0 - c``
        and the chain ``B_{k+1} - c = phi (B_k - c) + w``."""
        p = self.p
        sig0, sig_gm = p.gradiometer_bias_sigma, p.gradiometer_bias_gm_sigma
        floor = 1e-6 * sig0.max()  # a component without that part: a very stiff factor
        sig_c = np.maximum(np.sqrt(sig0**2 - sig_gm**2), floor)
        kc = np.array([_C(0)])
        out = [_Linear([kc], [np.diag(1.0 / sig_c)[None]], (-s.grad_c / sig_c)[None])]
        if not self.grad_gm:
            return out
        I5 = np.eye(5)
        w0 = 1.0 / np.maximum(sig_gm, floor)
        out.append(_Linear([np.array([_D(0)]), kc], [np.diag(w0)[None], -np.diag(w0)[None]], (-(s.grad_b[0] - s.grad_c) * w0)[None]))
        m = self.n_bias_groups - 1
        if m == 0:
            return out
        kD = np.array([_D(i) for i in range(m + 1)], dtype=np.int64)
        phi = np.exp(-np.diff(self.t_bias) / p.gradiometer_bias_tau_s)[:, None]
        w = 1.0 / np.maximum(sig_gm * np.sqrt(1.0 - phi**2), floor)  # (m, 5)
        res = s.grad_b[1:] - s.grad_c - phi * (s.grad_b[:-1] - s.grad_c)
        out.append(_Linear([kD[:-1], kD[1:], np.full(m, kc[0])],
                           [-(phi * w)[:, :, None] * I5, w[:, :, None] * I5, -((1.0 - phi) * w)[:, :, None] * I5], -res * w))  # fmt: skip
        return out

    def unknowns(self) -> int:
        n_link = 3 * (max(self.n - 2, 0) + len(self.kW)) + 5 * (1 + self.n_bias_groups) if self.grad_bias else 0
        n_link += len(self.calib_errors) if self.calibrated else 0
        n_aid = self.aids.unknowns if self.aids is not None else 0
        return self.n * (15 + (1 if self.baro is not None else 0)) + 3 * (self.n - 1) * (2 if self.correlated else 1) + n_link + n_aid


def _initial_gravity(problem: _Problem, init: Trajectory, known: KnownGravity | None) -> np.ndarray:
    """Gravitation at the interval midpoints of the initial trajectory (field, or gradients integrated)."""
    r_mid = 0.5 * (init.r_e[1:] + init.r_e[:-1])
    if not problem.gradiometer:
        return problem.p.gravity_field.gravitation(r_mid)
    # the links' increments from the first known value, G_{k+1} = G_k + Gamma_k (r_mid,k+1 - r_mid,k)
    step = np.einsum("nij,nj->ni", problem.Gamma_link, np.diff(r_mid, axis=0))
    k0 = int(problem.known_interval[0])
    start = known.gamma_e[0] + problem.Gamma_known[0] @ (r_mid[k0] - init.r_e[problem.known_node[0]])
    path = np.concatenate([np.zeros((1, 3)), np.cumsum(step, axis=0)])
    return start + path - path[k0]


# --------------------------------------------------------------------------------------------
# the smoother
# --------------------------------------------------------------------------------------------


def smooth(
    imu: ImuSamples,
    initial: Trajectory,
    fixes: PositionFixes | None,
    baro: BaroSamples | None = None,
    gradiometer: GradiometerSamples | None = None,
    params: SmootherParams | None = None,
    known_gravity: KnownGravity | None = None,
    aids: Sequence = (),
) -> SmootherResult:
    """Smooth a whole record: the boundary-value problem of inertial navigation as a factor graph.

    Parameters
    ----------
    imu : ImuSamples
        Raw (uncompensated) instantaneous samples; no gaps (steps <= 1.5 x nominal).
    initial : Trajectory
        Initial guess spanning the IMU record (free INS, EKF ...), interpolated to the nodes.
    fixes : PositionFixes or None
        Position fixes inside the IMU record.
    baro : BaroSamples, optional
        Barometric heights inside the IMU record (constrain only the local up direction).
    gradiometer : GradiometerSamples, optional
        Gradiometer mode (needs ``known_gravity``); else ``params.gravity_field`` is used.
    params : SmootherParams
        Noise models, priors, solver settings.
    known_gravity : KnownGravity, optional
        Gradiometer mode: gravitation known at some instants (e.g. the start and the end).
    aids : sequence of :class:`aidnav.estimation.aids.Aid`
        Land-vehicle aids (``gnss_velocity``, ``zupt``, ``zaru``, ``nhc``, ``odometer`` of
        :mod:`aidnav.estimation.vehicle_aids`), factors at the nodes
        (:mod:`aidnav.estimation.smoother_aids`); their epochs outside the nodes' span are dropped.

    Returns
    -------
    SmootherResult

    Raises
    ------
    DataError
        IMU gap (naming a fix inside it), a measurement outside the record, an initial
        trajectory not spanning it.
    EstimationError
        Contradictory priors/fixes, or no convergence within ``params.max_iterations``.
    ConfigError
        An aid the smoother does not take (naming it).
    """
    if params is None:
        raise ConfigError("params: expected SmootherParams, got None")
    _check_span(imu, fixes, baro)
    t_start = time.perf_counter()
    problem, graph, state, preintegration_s = _setup(imu, initial, fixes, baro, gradiometer, params, known_gravity, aids)
    values = problem.values(state)
    t_opt = time.perf_counter()
    values, state, linear, iterations, tree = _gauss_newton(problem, graph, values, state)
    chi2 = 2.0 * graph.error(values) + sum(x.chi2 for x in linear)
    rows = 15 * (problem.n - 1) + sum(x.b.size for x in linear) + (problem.aids.rows() if problem.aids is not None else 0)
    t_cov = time.perf_counter()
    cov, cov_timings = _covariances(problem, tree, values, state) if params.covariances else ((None,) * 9 + ({},), {})
    t_end = time.perf_counter()
    timings = {
        "preintegration_s": preintegration_s,
        "build_s": t_opt - t_start - preintegration_s,
        "optimize_s": t_cov - t_opt,
        "covariance_s": t_end - t_cov,
        **cov_timings,
    }
    traj = Trajectory(problem.t, state.r, state.v, _orthonormal(state.C))
    grad_bias = np.array(problem.bias_nodes(state)) if problem.grad_bias else None
    calib = None
    if problem.calibrated:
        calib = np.zeros(len(CALIBRATION_OBSERVABLE))
        calib[problem.calib_errors] = state.calib
    return SmootherResult(
        traj, state.bias[:, :3].copy(), state.bias[:, 3:].copy(), state.baro_bias, problem.t_mid.copy(),
        0.5 * (state.r[1:] + state.r[:-1]), state.gamma, *cov[:5], iterations, float(chi2), int(rows - problem.unknowns()), timings,
        grad_bias, cov[7], cov[5], cov[6], calib, cov[8], _aid_states(problem, state, cov[9]),
    )  # fmt: skip


def _setup(imu, initial, fixes, baro, gradiometer, params, known_gravity, aids) -> tuple[_Problem, gtsam.NonlinearFactorGraph, _State, float]:
    """The problem of :func:`smooth`, its IMU graph, the initial state and the preintegration's time [s]."""
    anchors = np.concatenate([
        np.array([pr.t_s for pr in params.priors]),
        fixes.t_s if fixes is not None else np.zeros(0),
        known_gravity.t_s if known_gravity is not None else np.zeros(0),
    ])  # fmt: skip
    nodes = node_indices(imu.t_s, params.node_interval_s, anchors)
    init = interpolate_trajectory(initial, imu.t_s[nodes])
    problem = _Problem(imu, init, nodes, fixes, baro, gradiometer, known_gravity, params, initial, aids)
    t_pre = time.perf_counter()
    pims = preintegrate(imu, nodes, params.imu, params.integration_noise_m2_per_s)
    preintegration_s = time.perf_counter() - t_pre
    graph = problem.imu_graph(pims)
    gamma0 = _initial_gravity(problem, init, known_gravity)
    state = _State(init.r_e.copy(), init.v_e.copy(), init.C_eb.copy(), np.zeros((problem.n, 6)), gamma0,
                   np.zeros(problem.n) if baro is not None else None)  # fmt: skip
    if problem.correlated:
        state.anomaly = np.zeros_like(gamma0)
    if problem.grad_bias:
        state.dgamma, state.grad_c = np.diff(gamma0, axis=0), np.zeros(5)
        state.grad_b = np.zeros((problem.n_bias_groups, 5)) if problem.grad_gm else None
        state.dgamma_known = np.einsum("nij,nj->ni", problem.Gamma_known, problem.known_lever(state))
    if problem.calibrated:
        state.calib = np.zeros(len(problem.calib_errors))
    return problem, graph, state, preintegration_s


def _aid_states(problem: _Problem, state: _State, sigmas: dict) -> dict:
    """The aids' own estimates and their sigmas (``odometer_scale``, ``nhc_mounting``, their ``sigma_``)."""
    return {} if problem.aids is None else problem.aids.states(state, sigmas)


def _check_span(imu: ImuSamples, fixes, baro) -> None:
    dt = np.diff(imu.t_s)
    nominal = float(np.median(dt)) if len(dt) else 0.0
    gaps = np.flatnonzero(dt > 1.5 * nominal) if len(dt) else np.zeros(0, int)
    for name, rec in (("fixes", fixes), ("baro", baro)):
        if rec is None or len(rec) == 0:
            continue
        for g in gaps:
            inside = (rec.t_s > imu.t_s[g]) & (rec.t_s < imu.t_s[g + 1])
            if inside.any():
                t_bad = float(rec.t_s[np.argmax(inside)])
                raise DataError(f"{name}.t_s: expected times covered by IMU samples, got t={t_bad!r} s inside the IMU gap ({float(imu.t_s[g])!r}, {float(imu.t_s[g + 1])!r}) s")
        outside = (rec.t_s < imu.t_s[0]) | (rec.t_s > imu.t_s[-1])
        if outside.any():
            raise DataError(f"{name}.t_s: expected times inside the IMU record [{float(imu.t_s[0])!r}, {float(imu.t_s[-1])!r}] s, got {float(rec.t_s[np.argmax(outside)])!r} s")
    check_imu_steps(imu)


def _linearized(graph: gtsam.NonlinearFactorGraph, linear: list[_Linear], values: gtsam.Values) -> gtsam.GaussianFactorGraph:
    """The Gauss-Newton system at ``values``: gtsam's linearized IMU factors plus the linear factors."""
    gfg = graph.linearize(values)
    for x in linear:
        x.add_to(gfg)
    return gfg


def _solve(graph, values, linear: list[_Linear], ordering):
    """One Gauss-Newton step: gtsam's linearized IMU factors plus the linear factors, by
    multifrontal QR. Returns the step, the ordering (COLAMD when None) and the Bayes tree."""
    gfg = _linearized(graph, linear, values)
    if ordering is None:
        ordering = gtsam.Ordering.ColamdGaussianFactorGraph(gfg)
    tree = gfg.eliminateMultifrontal(ordering, gtsam.EliminateQR)
    return tree.optimize(), ordering, tree


def _cost(problem, graph, values, state) -> tuple[float, list]:
    """Sum of squared whitened residuals and the linear factors at ``values``."""
    linear = problem.linear(state)
    return 2.0 * graph.error(values) + sum(x.chi2 for x in linear), linear


def _gauss_newton(problem: _Problem, graph, values, state):
    """Gauss-Newton with step halving; raise :class:`EstimationError` when it does not converge.

    Converged when the largest position [m] and velocity [m/s] step is below ``tolerance_m``, or
    a full step's Mahalanobis length below ``tolerance_sigma``.
    Returns the solution (values, state, linear factors), the iterations and the Bayes tree of
    the last step.
    """
    p = problem.p
    cost, linear = _cost(problem, graph, values, state)
    ordering = None
    keys = np.stack([problem.kX, problem.kV], axis=1).ravel().tolist()  # X_0, V_0, X_1, ...: 9 rows per node
    for it in range(1, p.max_iterations + 1):
        delta, ordering, tree = _solve(graph, values, linear, ordering)
        step = float(np.abs(delta.vector(keys).reshape(-1, 9)[:, 3:]).max())  # position and velocity
        zero = gtsam.VectorValues(delta)
        zero.setZero()
        length = math.sqrt(2.0 * tree.error(zero))  # sqrt(dx^T H dx): the tree's R dx = d at zero leaves |d|^2 / 2
        scale = 1.0
        for _ in range(8):
            trial = values.retract(delta if scale == 1.0 else _scaled(delta, scale))
            trial_state = problem.state(trial)
            trial_cost, trial_linear = _cost(problem, graph, trial, trial_state)
            if trial_cost <= cost * (1.0 + 1e-9) or step * scale < p.tolerance_m or length * scale < p.tolerance_sigma:
                break
            scale *= 0.5
        else:
            raise EstimationError(f"smoother: expected the cost to decrease, got {trial_cost:.6g} >= {cost:.6g} after 8 step halvings at iteration {it}")
        values, state, cost, linear = trial, trial_state, trial_cost, trial_linear
        if step * scale < p.tolerance_m or (scale == 1.0 and length < p.tolerance_sigma):
            return values, state, linear, it, tree
    raise EstimationError(f"smoother: expected convergence (step < {p.tolerance_m:g} m or < {p.tolerance_sigma:g} sigma) within {p.max_iterations} iterations, "
                          f"got a last step of {step * scale:.4g} m ({length * scale:.3g} sigma)")  # fmt: skip


def _scaled(delta: gtsam.VectorValues, scale: float) -> gtsam.VectorValues:
    out = gtsam.VectorValues(delta)
    out.scaleInPlace(scale)
    return out


class TreeMarginals:
    """Marginal covariances of every variable, and of chosen pairs, from one Bayes tree.

    A clique of a multifrontal QR elimination holds the conditional ``R x_F + S x_S = d`` of
    its frontal variables ``F`` given its separator ``S`` (unit noise). The joint marginal of
    ``(F, S)`` has the square-root information ``T = [[R, S], [0, L]]``, ``L`` that of the
    separator's marginal. The separator is a part of the parent clique's variables (running
    intersection), so ``L`` follows from the parent's ``T`` by QR with the parent's other
    variables first (their elimination); a root has no separator. The covariances of a clique
    are ``T^-1 T^-T``. One pass from the roots, each clique once: linear in the record's
    length. Only square-root factors pass from clique to clique, by orthogonal
    transformations: a covariance handed down instead (``P_FS = -R^-1 S P_SS``) carries its
    rounding, of the order of its largest entry (the position's), into the small attitude and
    bias blocks below it, and on the ground-vehicle drive it left a dense inverse after a few
    hundred nodes. Two variables of one factor meet in the clique of the one eliminated first,
    so their cross-covariance is read there.

    Parameters
    ----------
    tree : gtsam.GaussianBayesTree
        From ``EliminateQR``.
    dims : dict
        Dimension of every variable (key -> int).
    pairs : iterable of (key, key)
        Pairs whose cross-covariance is kept; each two variables of a common factor.
    """

    def __init__(self, tree: gtsam.GaussianBayesTree, dims: dict, pairs=()):
        partners: dict[int, set] = {}
        for a, b in pairs:
            partners.setdefault(int(a), set()).add(int(b))
            partners.setdefault(int(b), set()).add(int(a))
        self._marginal: dict[int, np.ndarray] = {}
        self._cross: dict[tuple, np.ndarray] = {}
        upper: dict[int, np.ndarray] = {}  # 0/1 masks of the upper triangle by size
        stack = [(root, None, None) for root in tree.roots()]  # (clique, parent's T, offsets of the parent's variables in it)
        while stack:
            clique, T_parent, at_parent = stack.pop()
            c = clique.conditional()
            keys = c.keys()
            R = c.R()
            nf = R.shape[1]
            start = [0, *accumulate(dims[k] for k in keys)]
            n_frontal = start.index(nf)
            m = start[-1]
            T = np.zeros((m, m))
            T[:nf, :nf] = R
            if m > nf:
                T[:nf, nf:] = c.S()
                sep = [j for k in keys[n_frontal:] for j in range(at_parent[k], at_parent[k] + dims[k])]
                first = min(sep)  # the parent's variables before it are not in the separator: its T is cut there
                in_sep = set(sep)
                cols = [j for j in range(first, T_parent.shape[1]) if j not in in_sep] + sep
                ns = m - nf
                if ns not in upper:
                    upper[ns] = np.triu(np.ones((ns, ns)))
                T[nf:, nf:] = dgeqrf(T_parent[first:, cols])[0][-ns:, -ns:] * upper[ns]
            T_inv, info = dtrtri(T)
            if info != 0:
                raise EstimationError(f"smoother covariances: expected a regular clique, got a zero pivot at column {info} of the clique of key {gtsam.DefaultKeyFormatter(keys[0])}")
            at = dict(zip(keys, start))
            wanted = [b for k in keys[:n_frontal] for b in partners.get(k, ()) if b in at]
            P_F = T_inv[:nf] @ (T_inv if wanted else T_inv[:nf]).T  # frontal rows against the frontal (or all) variables
            for k, j0, j1 in zip(keys[:n_frontal], start, start[1:]):
                self._marginal[k] = P_F[j0:j1, j0:j1].copy()
                for b in partners.get(k, ()) if wanted else ():
                    if b in at:
                        self._cross[(k, b)] = P_F[j0:j1, at[b] : at[b] + dims[b]].copy()
            stack.extend((clique[i], T, at) for i in range(clique.nrChildren()))

    def marginalCovariance(self, key: int) -> np.ndarray:  # noqa: N802 (gtsam's name: the aids query either)
        """Marginal covariance of one variable (in its tangent space)."""
        return self._marginal[int(key)]

    def cross(self, a: int, b: int) -> np.ndarray:
        """Cross-covariance ``E[dx_a dx_b^T]`` of a pair given at construction."""
        a, b = int(a), int(b)
        return self._cross[(a, b)] if (a, b) in self._cross else self._cross[(b, a)].T


def _covariances(problem: _Problem, tree, values, state):
    """Per-node covariances from the Bayes tree of the last Gauss-Newton step (:class:`TreeMarginals`);
    in gradiometer mode also the joint of each interval's first pose and its gravitation
    (gravity products). Returns the covariances and the timings ``covariance_marginals_s``,
    ``covariance_products_s``."""
    t1 = time.perf_counter()
    marg = TreeMarginals(tree, values.dims(), zip(problem.kX[:-1], problem.kG) if problem.gradiometer else ())
    n = problem.n
    P_x = np.array([marg.marginalCovariance(k) for k in problem.kX])
    P_v = np.array([marg.marginalCovariance(k) for k in problem.kV])
    t2 = time.perf_counter()
    T = np.swapaxes(frames.C_en_at(state.r), 1, 2) @ state.C  # body to NED (the pose's tangent axes)
    P_r = T @ P_x[:, 3:, 3:] @ np.swapaxes(T, 1, 2)
    P_psi = T @ P_x[:, :3, :3] @ np.swapaxes(T, 1, 2)
    C_ne = np.swapaxes(frames.C_en_at(state.r), 1, 2)
    P_v = C_ne @ P_v @ np.swapaxes(C_ne, 1, 2)
    P_g = P_a = None
    if problem.gradiometer:
        # the anomaly at the estimated midpoint: gamma's error less Gamma_normal times the first node's position error
        C = state.C[:-1]
        P_gg = np.array([marg.marginalCovariance(k) for k in problem.kG])
        P_rg = C @ np.array([marg.cross(kx, kg)[3:] for kx, kg in zip(problem.kX[:-1], problem.kG)])
        P_rr = C @ P_x[:-1, 3:, 3:] @ np.swapaxes(C, 1, 2)
        r_mid = 0.5 * (state.r[1:] + state.r[:-1])
        Gamma_n = NormalField().gradient(r_mid)
        GP = Gamma_n @ P_rg
        C_ne_mid = np.swapaxes(frames.C_en_at(r_mid), 1, 2)
        to_ned = lambda P: C_ne_mid @ P @ np.swapaxes(C_ne_mid, 1, 2)  # noqa: E731
        P_g = to_ned(P_gg)
        P_a = to_ned(P_gg - GP - np.swapaxes(GP, 1, 2) + Gamma_n @ P_rr @ np.swapaxes(Gamma_n, 1, 2))
    diag = lambda P: np.sqrt(np.einsum("nii->ni", P))  # noqa: E731
    sig_bias = None
    if problem.grad_bias:
        if problem.grad_gm:
            sig_bias = diag(np.array([marg.marginalCovariance(_D(i)) for i in range(problem.n_bias_groups)]))[problem.bias_group]
        else:
            sig_bias = np.broadcast_to(diag(marg.marginalCovariance(_C(0))[None]), (n, 5)).copy()
    sig_calib = None
    if problem.calibrated:  # the errors without a variable keep their prior
        sig_calib = np.array(problem.p.gradiometer_calibration_sigma)
        sig_calib[problem.calib_errors] = diag(marg.marginalCovariance(_K(0))[None])[0]
    aid_sigmas = problem.aids.marginals(marg) if problem.aids is not None else {}
    timings = {"covariance_marginals_s": t2 - t1, "covariance_products_s": time.perf_counter() - t2}
    return (P_r, diag(P_r), diag(P_v), diag(P_psi), None if P_g is None else diag(P_g), P_g, P_a, sig_bias, sig_calib, aid_sigmas), timings


def _orthonormal(C: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(C)
    return u @ vt
