r"""The land-vehicle aids of ``aidnav.estimation.vehicle_aids`` as factors of the factor-graph smoother.

The aids are the EKF's objects (their epochs, data, lever arms, mountings and sigmas); here
each becomes factors at the smoother's nodes (``aidnav.estimation.smoother``: pose ``X_k``
with ``C_eb`` and ``r_e``, ECEF velocity ``V_k``, IMU bias ``B_k`` with ``f_meas = f + b_a``
and ``omega_meas = omega_ib + b_g``). An epoch belongs to the node nearest it (``dt`` from the
node to the epoch). ``omega_eb = omega_meas - b_g - C_be Omega_ie`` is the Earth-relative body
rate with the raw gyro sample nearest the epoch. Pose perturbations are gtsam's: ``C_eb exp([phi
x])``, ``r_e + C_eb dr`` (the retraction's first order).

``zupt``
    gtsam's ``PriorFactorVector`` on ``V_k`` at zero, one per epoch (sigmas of ``R``), with
    gtsam's Tukey m-estimator at the chi-square gate (``gate_probability``, 3 dof): the
    detector also finds stretches at constant velocity (``aidnav.estimation.standstill``),
    where the EKF's gate rejects the ZUPT and this factor then weighs nothing.
``zaru``
    ``omega_meas - b_g - C_be Omega_ie = 0`` per epoch, keys ``X_k, B_k``.
``gnss_velocity``
    ``v_k + a_k dt + C_eb (omega_eb x l) - C_en v_n``, whitened by ``diag(1 / sigma_n) C_ne``, keys
    ``X_k, V_k, B_k`` (``a_k`` the node acceleration from the current velocities, held fixed in
    the linearisation as for the fixes; ``C_en`` at the node, its position derivative ``|v| / R``
    left out).
``nhc``
    ``S C_vb (C_be v_k + omega_eb x l) = 0`` at each node, keys ``X_k, V_k, B_k``, whitened by
    ``sqrt(n_k) / sigma``: the ``n_k`` epochs nearest the node taken at the node (the constraint
    holds all along; the body turns with the velocity, so it is evaluated at the node, not
    shifted).
``odometer``
    ``(1 + k) e_x^T C_vb (C_be (v_k + a_k d_k) + omega_eb x l) - s_k`` at each node with the mean
    ``s_k`` of the speeds of its ``n_k`` epochs and their mean offset ``d_k`` (the forward speed
    changes with the forward acceleration; the body's turn changes it to second order),
    whitened by ``sqrt(n_k) / sigma``, keys ``X_k, V_k, O`` with the scale factor ``k`` a
    constant variable ``O`` of prior ``SmootherParams.odometer_scale_sigma``. Three keys are what
    gtsam's Python ``JacobianFactor`` takes: the gyro-bias column ``(1 + k) e_x^T C_vb [l x]``
    is left out (a lever of 1 m and a gyro bias error of 0.01 deg/s: 2e-4 m/s against
    centimetres of odometer noise).

The mounting ``C_vb = Exp(-(0, m)) C_vb0`` (``aidnav.estimation.vehicle_aids.vehicle_rotation``)
is the configured ``C_vb0`` or, with ``mounting_sigma``, has its pitch and yaw errors ``m`` as one
constant variable ``M`` (prior zero, that sigma; the EKF's ``nhc_mounting`` block): the NHC factor
then has the column ``[v_v x] J_l(-(0, m)) E_yz`` of ``M`` (rows y, z), its key after the others
(four keys with a lever arm; a zero lever arm leaves out the gyro-bias key, whose column is then
zero). The odometer factor uses the current ``m`` and leaves out its column, the forward row
``(0, -v_z, v_y)`` of ``[v_v x]``: second order where the NHC holds. Every factor is a linear factor relinearised at each
Gauss-Newton iteration, with arrays over all epochs at once (no Python factor inside gtsam).
"""

from __future__ import annotations

import gtsam
import numpy as np
from scipy.stats import chi2

from aidnav import frames
from aidnav.earth import OMEGA_IE_E
from aidnav.errors import field_error
from aidnav.estimation.measurements import MIN_SIGMA_M
from aidnav.estimation.smoother import _Linear, _State
from aidnav.estimation.vehicle_aids import _left_jacobian, vehicle_rotation
from aidnav.records import nearest_sample

SMOOTHER_AIDS = ("gnss_velocity", "nhc", "odometer", "zaru", "zupt")
"""Aids the smoother takes as factors (besides its own ``fixes`` and ``baro`` arguments)."""

_O = gtsam.symbol_shorthand.O
"""Key of the odometer scale factor (one constant variable)."""
_M = gtsam.symbol_shorthand.M
"""Key of the mounting's pitch and yaw errors [rad] (one constant variable)."""

_YZ = np.array([1, 2])


def _skew(a: np.ndarray) -> np.ndarray:
    """``[a x]`` of vectors (m, 3) as (m, 3, 3)."""
    out = np.zeros((len(a), 3, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -a[:, 2], a[:, 1], -a[:, 0]
    return out - np.swapaxes(out, 1, 2)


def _pose(J_phi: np.ndarray) -> np.ndarray:
    """Pose3 columns ``[rotation, translation]`` of a Jacobian with respect to the rotation only."""
    return np.concatenate([J_phi, np.zeros_like(J_phi)], axis=2)


class NodeAids:
    """The factors of the land-vehicle aids at the smoother's nodes (see the module docstring).

    Parameters
    ----------
    aids : sequence of ``aidnav.estimation.aids.Aid``
        ``gnss_velocity``, ``zupt``, ``zaru``, ``nhc``, ``odometer`` aids (each at most once).
    imu : ImuSamples
        The raw record (its gyro samples give ``omega_meas``).
    t_node_s : (n,) ndarray
        Node times [s].
    keys : dict
        Key arrays ``"X"``, ``"V"``, ``"B"`` (n,) of the nodes.
    odometer_scale_sigma : float
        Prior sigma of the odometer scale factor.
    mounting_sigma : float or (2,) array_like, optional
        Prior sigmas of the mounting's pitch and yaw errors [rad] (with ``nhc``); None: the
        configured mounting.
    gate_probability : float
        The ZUPT's gate: the Tukey constant is the square root of the chi-square quantile (3 dof).

    Raises
    ------
    ConfigError
        An aid the smoother does not take, or one given twice.
    """

    def __init__(self, aids, imu, t_node_s: np.ndarray, keys: dict, odometer_scale_sigma: float, gate_probability: float = 0.999,
                 mounting_sigma: float | None = None):
        self.by_name = {}
        for aid in aids:
            if aid.name not in SMOOTHER_AIDS:
                raise field_error("aids", f"aids the factor-graph smoother takes, one of {list(SMOOTHER_AIDS)} (fixes and baro are its own arguments)", aid.name)
            if aid.name in self.by_name:
                raise field_error("aids", "each aid once", aid.name)
            self.by_name[aid.name] = aid
        self.t, self.kX, self.kV, self.kB = t_node_s, keys["X"], keys["V"], keys["B"]
        self.imu, self.scale_sigma = imu, float(odometer_scale_sigma)
        self.mounting_sigma = None
        if mounting_sigma is not None and "nhc" in self.by_name:
            sig = np.broadcast_to(np.asarray(mounting_sigma, dtype=float), (2,)).copy()
            if not (np.isfinite(sig).all() and (sig > 0).all()):
                raise field_error("nhc_mounting.sigma0", "pitch and yaw sigmas > 0 [rad]", mounting_sigma)
            self.mounting_sigma = sig
        self.tukey = float(np.sqrt(chi2.ppf(gate_probability, 3)))
        self.node_sample = nearest_sample(imu.t_s, t_node_s)
        self.epochs = {}  # name -> (epoch indices inside the record, their nodes, their IMU samples)
        for name, aid in self.by_name.items():
            t = np.asarray(aid.t_s, dtype=float)
            i = np.flatnonzero((t >= t_node_s[0]) & (t <= t_node_s[-1]))
            self.epochs[name] = (i, nearest_sample(t_node_s, t[i]), nearest_sample(imu.t_s, t[i]))

    @property
    def has_scale(self) -> bool:
        """Whether the graph carries the odometer scale variable."""
        return "odometer" in self.by_name

    @property
    def has_mounting(self) -> bool:
        """Whether the graph carries the mounting variable."""
        return self.mounting_sigma is not None

    # ---- variables
    def insert(self, vals: gtsam.Values, s: _State) -> None:
        if self.has_scale:
            vals.insert(_O(0), np.array([s.odometer_scale]))
        if self.has_mounting:
            vals.insert(_M(0), np.asarray(s.nhc_mounting, dtype=float))

    def extract(self, vals: gtsam.Values, s: _State) -> None:
        if self.has_scale:
            s.odometer_scale = float(vals.atVector(_O(0))[0])
        if self.has_mounting:
            s.nhc_mounting = np.array(vals.atVector(_M(0)))

    @property
    def unknowns(self) -> int:
        return int(self.has_scale) + 2 * int(self.has_mounting)

    def states(self, s: _State, sigmas: dict) -> dict:
        """The aids' own estimates (``odometer_scale``, ``nhc_mounting`` [rad]) and their ``sigma_`` entries."""
        out = {}
        if self.has_scale:
            out["odometer_scale"] = s.odometer_scale
        if self.has_mounting:
            out["nhc_mounting"] = np.asarray(s.nhc_mounting, dtype=float).tolist()
        return out | {f"sigma_{k}": v for k, v in sigmas.items()}

    # ---- factors
    def nonlinear(self) -> list:
        """gtsam's own factors: the ZUPT priors on the node velocities."""
        if "zupt" not in self.by_name:
            return []
        aid = self.by_name["zupt"]
        noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Tukey.Create(self.tukey),
                                               gtsam.noiseModel.Diagonal.Sigmas(np.sqrt(np.diag(aid.R))))  # fmt: skip
        _, node, _ = self.epochs["zupt"]
        return [gtsam.PriorFactorVector(int(self.kV[j]), np.zeros(3), noise) for j in node]

    def rows(self) -> int:
        """Residual rows of :meth:`nonlinear`."""
        return 3 * len(self.epochs["zupt"][0]) if "zupt" in self.by_name else 0

    def linear(self, s: _State, accel: np.ndarray) -> list[_Linear]:
        """The linear factors at the current state ``s`` (``accel`` (n, 3) the node accelerations [m/s^2])."""
        out = []
        for name, build in (("gnss_velocity", self._velocity), ("zaru", self._zaru), ("nhc", self._nhc), ("odometer", self._odometer)):
            if name in self.by_name and len(self.epochs[name][0]):
                out += build(s, accel)
        return out

    def _rates(self, s: _State, node: np.ndarray, sample: np.ndarray) -> np.ndarray:
        """``omega_eb`` (m, 3) [rad/s] of the gyro samples ``sample`` with the bias and attitude of ``node``."""
        return self.imu.omega_ib_b[sample] - s.bias[node, 3:] - np.einsum("nji,j->ni", s.C[node], OMEGA_IE_E)

    def _earth_term(self, s: _State, node: np.ndarray, lever: np.ndarray) -> np.ndarray:
        """``[l x][(C_be Omega_ie) x]`` (m, 3, 3): the attitude derivative of ``omega_eb x l``."""
        w = np.einsum("nji,j->ni", s.C[node], OMEGA_IE_E)
        return frames.skew(lever) @ _skew(w)

    def _velocity(self, s: _State, accel: np.ndarray) -> list[_Linear]:
        aid = self.by_name["gnss_velocity"]
        i, node, sample = self.epochs["gnss_velocity"]
        vel, l = aid.velocity, aid.lever_arm_b_m
        dt = aid.t_s[i] - self.t[node]
        C = s.C[node]
        u_b = np.cross(self._rates(s, node, sample), l)
        C_en = frames.C_en_at(s.r[node])
        v_n = np.asarray(vel.v_n_mps, dtype=float)[i]
        sigma = np.maximum(np.asarray(vel.sigma_v_n_mps, dtype=float)[i], 1e-3 * MIN_SIGMA_M)
        e = s.v[node] + accel[node] * dt[:, None] + np.einsum("nij,nj->ni", C, u_b) - np.einsum("nij,nj->ni", C_en, v_n)
        W = np.swapaxes(C_en, 1, 2) / sigma[:, :, None]
        J_phi = C @ (-_skew(u_b) + self._earth_term(s, node, l))
        J_b = np.zeros((len(i), 3, 6))
        J_b[:, :, 3:] = C @ frames.skew(l)
        return [_Linear([self.kX[node], self.kV[node], self.kB[node]], [W @ _pose(J_phi), W, W @ J_b], -np.einsum("nij,nj->ni", W, e))]

    def _zaru(self, s: _State, accel: np.ndarray) -> list[_Linear]:
        aid = self.by_name["zaru"]
        _, node, sample = self.epochs["zaru"]
        w = 1.0 / np.sqrt(np.diag(aid.R))
        e = self._rates(s, node, sample)
        C_be_Omega = np.einsum("nji,j->ni", s.C[node], OMEGA_IE_E)
        J_phi = -_skew(C_be_Omega)
        J_b = np.zeros((len(node), 3, 6))
        J_b[:, :, 3:] = -np.eye(3)
        return [_Linear([self.kX[node], self.kB[node]], [w[:, None] * _pose(J_phi), w[:, None] * J_b], -w * e)]

    def _per_node(self, name: str, values=None):
        """Nodes with epochs of ``name``, their epoch counts and, of ``values`` (m,), means and the mean offsets [s]."""
        aid = self.by_name[name]
        i, node, _ = self.epochs[name]
        nodes, inverse, count = np.unique(node, return_inverse=True, return_counts=True)
        if values is None:
            return nodes, count, None, None
        mean = np.bincount(inverse, weights=values[i]) / count
        offset = np.bincount(inverse, weights=aid.t_s[i] - self.t[node]) / count
        return nodes, count, mean, offset

    def _vehicle(self, s: _State, aid, nodes: np.ndarray, v_e: np.ndarray):
        """``v_v`` (m, 3) of the aid's point and its Jacobians: rotation (m, 3, 3), velocity (m, 3, 3), gyro bias (m, 3, 3)."""
        l = aid.lever_arm_b_m
        C_vb = vehicle_rotation(aid.mounting_rpy_rad, s.nhc_mounting if self.has_mounting else (0.0, 0.0))
        C = s.C[nodes]
        v_b = np.einsum("nji,nj->ni", C, v_e)
        v_v = (v_b + np.cross(self._rates(s, nodes, self.node_sample[nodes]), l)) @ C_vb.T
        J_phi = C_vb @ (_skew(v_b) + self._earth_term(s, nodes, l))
        return v_v, J_phi, C_vb @ np.swapaxes(C, 1, 2), np.broadcast_to(C_vb @ frames.skew(l), (len(nodes), 3, 3))

    def _nhc(self, s: _State, accel: np.ndarray) -> list[_Linear]:
        aid = self.by_name["nhc"]
        nodes, count, _, _ = self._per_node("nhc")
        v_v, J_phi, J_v, J_g = self._vehicle(s, aid, nodes, s.v[nodes])
        W = np.sqrt(count)[:, None] / np.sqrt(np.diag(aid.R))[None]  # (m, 2)
        keys, A = [self.kX[nodes], self.kV[nodes]], [W[:, :, None] * _pose(J_phi[:, _YZ]), W[:, :, None] * J_v[:, _YZ]]
        if aid.lever_arm_b_m.any() or not self.has_mounting:
            J_b = np.zeros((len(nodes), 2, 6))
            J_b[:, :, 3:] = J_g[:, _YZ]
            keys, A = keys + [self.kB[nodes]], A + [W[:, :, None] * J_b]
        out = []
        if self.has_mounting:
            J_l = _left_jacobian(-np.array([0.0, *s.nhc_mounting]))
            J_m = (_skew(v_v) @ J_l)[:, _YZ][:, :, _YZ]
            keys, A = keys + [np.full(len(nodes), _M(0), dtype=np.int64)], A + [W[:, :, None] * J_m]
            sig = self.mounting_sigma
            out.append(_Linear([np.array([_M(0)])], [np.diag(1.0 / sig)[None]], -np.asarray(s.nhc_mounting, dtype=float)[None] / sig))
        return [_Linear(keys, A, -W * v_v[:, _YZ])] + out

    def _odometer(self, s: _State, accel: np.ndarray) -> list[_Linear]:
        aid = self.by_name["odometer"]
        nodes, count, speed, offset = self._per_node("odometer", aid.speed_mps)
        v_v, J_phi, J_v, _ = self._vehicle(s, aid, nodes, s.v[nodes] + accel[nodes] * offset[:, None])
        k = s.odometer_scale
        w = (np.sqrt(count) / np.sqrt(aid.R[0, 0]))[:, None]
        key_o = np.full(len(nodes), _O(0), dtype=np.int64)
        meas = _Linear([self.kX[nodes], self.kV[nodes], key_o],
                       [(w * (1.0 + k))[:, :, None] * _pose(J_phi[:, :1]), (w * (1.0 + k))[:, :, None] * J_v[:, :1], (w * v_v[:, :1])[:, :, None]],
                       -w * ((1.0 + k) * v_v[:, :1] - speed[:, None]))  # fmt: skip
        prior = _Linear([np.array([_O(0)])], [np.array([[[1.0 / self.scale_sigma]]])], np.array([[-k / self.scale_sigma]]))
        return [meas, prior]

    def marginals(self, isam) -> dict:
        """Sigmas of the aids' own variables from the converged graph (``odometer_scale``, ``nhc_mounting`` [rad])."""
        out = {"odometer_scale": float(np.sqrt(isam.marginalCovariance(_O(0))[0, 0]))} if self.has_scale else {}
        if self.has_mounting:
            out["nhc_mounting"] = np.sqrt(np.diag(isam.marginalCovariance(_M(0)))).tolist()
        return out
