r"""Aiding measurements as plug-ins of the error-state filter.

An *aid* is one source of measurements. It knows

* its epochs ``t_s`` (the filter processes each at the IMU sample nearest to it),
* the states it uses besides the navigation blocks (``states``: its own bias or scale
  factor, used when the layout has them),
* its lever arm, its averaging window and its gate (``gate``; ``None`` takes the filter's),

and linearises its measurement ``i`` at the nominal state::

    aid.measure(i, nominal) -> Measurement(z, H, R)

with ``z = predicted - measured`` (:mod:`aidnav.estimation.kalman`), ``H`` over the whole
error state of ``nominal.layout`` and ``R`` evaluated at the nominal state. Unlike a
``compute_matrices(time, pva, error_model)`` that returns arrays for all epochs at once,
an aid is asked for one epoch at a time, at the nominal state *of that epoch after the
resets of earlier measurements*, so that a closed-loop filter linearises every measurement
at its best estimate; the EKF, its RTS pass and the error budget all go through the same
call (:func:`schedule` puts the epochs on the filter's nodes).

Each aid has one name, spelled the same in a scenario's ``aids`` list, the results arrays
(``innov_aid`` holds :data:`AID_CODES`), the summary (``measurements``, ``rejected``) and the
report. The measurement models are those of :mod:`aidnav.estimation.measurements`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from aidnav.earth import OMEGA_IE_E
from aidnav.errors import DataError, field_error
from aidnav.estimation.kalman import ChiSquareGate
from aidnav.estimation.measurements import (
    GyroAttitude,
    Measurement,
    baro_height,
    fix_covariance_e,
    fix_measurement,
    gradient_map_match,
    gradient_windows,
)
from aidnav.estimation.states import BARO_BIAS_BLOCKS, GRADIOMETER_BLOCKS, GYRO_BIAS_BLOCKS, StateLayout
from aidnav.ins import GradiometerGravity
from aidnav.ins.mechanization import StrapdownState
from aidnav.records import nearest_sample

AID_CODES = {"fixes": 0, "baro": 1, "gradient_map": 2, "gnss_velocity": 3, "zupt": 4, "zaru": 5, "nhc": 6, "odometer": 7}
"""Integer code of each aid in the results arrays (``innov_aid``)."""


@dataclass(frozen=True, eq=False)
class Nominal:
    """The filter's nominal state at the IMU sample that processes a measurement.

    Attributes
    ----------
    layout : StateLayout
    ins : aidnav.ins.StrapdownState
        The INS state there (after the resets of earlier measurements at the sample):
        ``t_s``, ``r_e``, ``v_e``, ``C_eb`` and the compensated ``f_b``, ``omega_ib_b``.
    compensation : callable ``(block, t_s) -> (size,) ndarray``
        The nominal value the filter has fed back into a sensor block (``baro_bias``, an
        odometer scale factor) at time ``t_s``; zeros for a block without one.
    compensate : callable ``(triad, raw, t_s) -> ndarray``, optional
        The filter's IMU compensation ``(I + K_hat)^-1 (y_tilde - b_hat)`` of raw samples
        (``triad`` ``"accel"`` or ``"gyro"``, samples (m, 3) at times (m,)); None: the raw samples.
    """

    layout: StateLayout
    ins: StrapdownState
    compensation: Callable[[str, float], np.ndarray]
    compensate: Callable[[str, np.ndarray, np.ndarray], np.ndarray] | None = None

    @property
    def omega_eb_b(self) -> np.ndarray:
        """Body rate relative to ECEF [rad/s], body axes."""
        return self.ins.omega_ib_b - self.ins.C_eb.T @ OMEGA_IE_E


class Aid(ABC):
    """One source of aiding measurements (see the module docstring).

    Attributes
    ----------
    name : str
        The aid's name (a key of :data:`AID_CODES`).
    dim : int
        Dimension of one measurement.
    states : tuple of str
        Blocks of the error state the measurement involves besides ``pos``, ``vel``, ``att``
        when the layout has them.
    t_s : (m,) ndarray
        Measurement epochs [s], increasing.
    gate : ChiSquareGate or None
        The aid's innovation gate; ``None``: the filter's.
    reopens : bool
        Whether a run of rejections re-opens the gate (``EkfSettings.gate_reopen_after``):
        True when such a run means the filter has lost its way, False when it means the aid
        does not hold (a ZUPT at a detected "stop" that is a drive at constant velocity).
    """

    name: ClassVar[str]
    dim: ClassVar[int]
    states: ClassVar[tuple[str, ...]] = ()
    reopens: ClassVar[bool] = True
    t_s: np.ndarray
    gate: ChiSquareGate | None = None

    @abstractmethod
    def measure(self, i: int, nominal: Nominal) -> Measurement:
        """Linearised measurement ``i`` at ``nominal`` (``z``, ``H`` over the whole error state, ``R``)."""

    @property
    def code(self) -> int:
        """The aid's integer code in the results arrays."""
        return AID_CODES[self.name]


class PositionFixAid(Aid):
    """Position fixes of an antenna at a lever arm (:func:`~aidnav.estimation.measurements.position_fix`; each
    fix's covariance formed once, :func:`~aidnav.estimation.measurements.fix_covariance_e`).

    Parameters
    ----------
    fixes : aidnav.records.PositionFixes
    lever_arm_b_m : (3,) array_like
        Antenna relative to the navigation point [m], body axes.
    gate : ChiSquareGate, optional
    """

    name = "fixes"
    dim = 3

    def __init__(self, fixes, lever_arm_b_m=(0.0, 0.0, 0.0), gate: ChiSquareGate | None = None):
        self.fixes, self.t_s, self.gate = fixes, fixes.t_s, gate
        self.lever_arm_b_m = np.asarray(lever_arm_b_m, dtype=float)
        if self.lever_arm_b_m.shape != (3,) or not np.isfinite(self.lever_arm_b_m).all():
            raise field_error("fixes.lever_arm_b_m", "a finite (3,) lever arm [m]", lever_arm_b_m, DataError)
        if (fixes.sigma_n_m < 0).any():
            raise field_error("fixes.sigma_n_m", "sigmas >= 0 [m]", fixes.sigma_n_m[np.any(fixes.sigma_n_m < 0, axis=1)][0], DataError)
        self.R_e = fix_covariance_e(fixes.r_e, fixes.sigma_n_m)  # each fix's, once

    def measure(self, i: int, nominal: Nominal) -> Measurement:
        f, s = self.fixes, nominal.ins
        t = float(f.t_s[i])
        return fix_measurement(nominal.layout, t, s.r_e + s.v_e * (t - s.t_s), f.r_e[i], self.R_e[i], s.C_eb, self.lever_arm_b_m)


class BaroAid(Aid):
    """Barometric heights (:func:`~aidnav.estimation.measurements.baro_height`), with the baro bias states.

    Parameters
    ----------
    baro : aidnav.records.BaroSamples
    sigma_m : float
        White-noise sigma of one sample [m].
    gate : ChiSquareGate, optional
    """

    name = "baro"
    dim = 1
    states = BARO_BIAS_BLOCKS

    def __init__(self, baro, sigma_m: float, gate: ChiSquareGate | None = None):
        self.baro, self.t_s, self.sigma_m, self.gate = baro, baro.t_s, float(sigma_m), gate

    def measure(self, i: int, nominal: Nominal) -> Measurement:
        b = self.baro
        t = float(b.t_s[i])
        bias = sum(float(nominal.compensation(name, t)[0]) for name in BARO_BIAS_BLOCKS if name in nominal.layout)
        s = nominal.ins
        return baro_height(nominal.layout, t, s.r_e, s.v_e, t - s.t_s, b.h_m[i], self.sigma_m, bias)


class GradientMapAid(Aid):
    """Gradient-map matching of windowed gradiometer tensors (:func:`~aidnav.estimation.measurements.gradient_map_match`).

    The record's tensors are freed of the rotation terms as the gradiometer gravity source
    does it and averaged over windows of ``window_s`` (:func:`~aidnav.estimation.measurements.gradient_windows`).
    A body-fixed unit's window is rebuilt at its measurement from the rates the filter
    compensates (``Nominal.compensate``), as the INS restores them: ``dev(Omega_ib_b^2)``
    of each sample, and the samples carried to the window's body axes with the compensated
    gyros (:class:`~aidnav.estimation.measurements.GyroAttitude`); the residual gyro bias
    then enters through ``dT_c_dw``, the window mean of
    ``D (dw w^T + w dw^T) D^T`` per unit ``dw`` (``D`` the carriage to the window's axes; the
    trace-free part is what the measurement compares). The carriage's own error from the
    residual rate (its rotation over half a window acting on the tensor) is neglected.

    Parameters
    ----------
    imu : aidnav.records.ImuSamples
        The raw IMU record the filter runs on (its span and, body-fixed, its gyros).
    gradiometer : aidnav.records.GradiometerSamples
    gradient_map : aidnav.gravity.gradient_map.GradientMap
    window_s : float
        Averaging window [s].
    noise_density : (5, k) array_like
        Gradiometer white noise of the components [1/s^2 sqrt(s)], instrument axes.
    map_sigma : float
        Map error per independent component [1/s^2].
    gate : ChiSquareGate, optional
    """

    name = "gradient_map"
    dim = 5
    states = GRADIOMETER_BLOCKS + GYRO_BIAS_BLOCKS

    def __init__(self, imu, gradiometer, gradient_map, window_s: float, noise_density, map_sigma: float, gate: ChiSquareGate | None = None):
        self.imu, self.gradiometer, self.gradient_map, self.gate = imu, gradiometer, gradient_map, gate
        self.noise_density, self.map_sigma = noise_density, float(map_sigma)
        self.bound = GradiometerGravity(gradiometer, np.zeros(3)).bind(imu)
        t = imu.t_s
        carrier = GyroAttitude(t, imu.omega_ib_b) if gradiometer.mounting == "body" else None
        self.windows = w = gradient_windows(self.bound.grad_t_s, self.bound.grad_T, window_s, float(t[0]), float(t[-1]), carrier)
        self.t_s = w.t_s
        lo, hi = (np.searchsorted(gradiometer.t_s, w.t_s + sign * 0.5 * w.duration_s) for sign in (-1.0, 1.0))
        sums = np.concatenate([np.zeros((1, 3, 3)), np.cumsum(gradiometer.G_m, axis=0)])
        self.G_m = (sums[hi] - sums[lo]) / np.maximum(hi - lo, 1)[:, None, None]  # window means of the sensed tensor

    def body_window(self, i: int, compensate) -> tuple[np.ndarray, np.ndarray]:
        """Window ``i`` of a body-fixed unit from the rates ``compensate(raw, t_s)``: its mean
        tensor ``T_c`` (3, 3) and ``dT_c_dw`` (3, 3, 3), body axes at the window's mean time."""
        a, b = self.windows.samples[i]
        bound, t_imu = self.bound, self.imu.t_s
        t_g = bound.grad_t_s[a:b]
        bound.restore_rotation(float(t_g[0]), float(t_g[-1]), compensate)
        k = slice(max(int(np.searchsorted(t_imu, t_g[0], side="right")) - 1, 0), int(np.searchsorted(t_imu, t_g[-1])) + 1)
        carrier = GyroAttitude(t_imu[k], compensate(self.imu.omega_ib_b[k], t_imu[k]))
        D = carrier(self.windows.t_s[i : i + 1])[0].T @ carrier(t_g)
        w = compensate(bound.grad_omega[a:b], t_g)
        E = np.einsum("ka,nb->nkab", np.eye(3), w)  # e_k w^T per sample (n, 3, 3, 3)
        dT = D[:, None] @ (E + np.swapaxes(E, -1, -2)) @ np.swapaxes(D, 1, 2)[:, None]
        return np.mean(D @ bound.grad_T[a:b] @ np.swapaxes(D, 1, 2), axis=0), np.mean(dT, axis=0)

    def measure(self, i: int, nominal: Nominal) -> Measurement:
        w, s = self.windows, nominal.ins
        t_w = float(w.t_s[i])
        T_c, dT_c_dw = w.T_c[i], None
        if self.gradiometer.mounting == "body" and nominal.compensate is not None:
            T_c, dT_c_dw = self.body_window(i, lambda raw, t: nominal.compensate("gyro", raw, t))
        return gradient_map_match(
            nominal.layout, t_w, s.r_e, s.v_e, s.C_eb, nominal.omega_eb_b, t_w - s.t_s, T_c,
            float(w.duration_s[i]), self.gradiometer, self.gradient_map, self.noise_density, self.map_sigma, self.G_m[i], dT_c_dw,
        )  # fmt: skip


@dataclass(frozen=True)
class Event:
    """One measurement on the filter's schedule: aid ``aid`` (its index in the aid list), its measurement ``i``, processed at IMU sample ``k``."""

    k: int
    code: int
    aid: int
    i: int


def schedule(t_imu_s: np.ndarray, aids) -> list[Event]:
    """The measurements of ``aids`` inside the IMU span, each at its nearest IMU sample, sorted.

    Order: by sample, then by aid code, then by epoch (so the order does not depend on the
    order of ``aids``).

    Raises
    ------
    DataError
        Two aids of the same name.
    """
    names = [a.name for a in aids]
    for name in names:
        if names.count(name) > 1:
            raise field_error("aids", "each aid once", name, DataError)
        if name not in AID_CODES:
            raise field_error("aids", f"one of {sorted(AID_CODES)}", name, DataError)
    out = []
    t = np.asarray(t_imu_s, dtype=float)
    for j, a in enumerate(aids):
        t_rec = np.asarray(a.t_s, dtype=float)
        idx = np.flatnonzero((t_rec >= t[0] - 1e-9) & (t_rec <= t[-1] + 1e-9))
        k = nearest_sample(t, t_rec[idx])
        out += [Event(int(kk), a.code, j, int(i)) for kk, i in zip(k, idx)]
    out.sort(key=lambda e: (e.k, e.code, e.i))
    return out
