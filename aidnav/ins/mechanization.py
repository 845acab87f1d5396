"""ECEF strapdown mechanization at the IMU rate.

Navigation equation (the report's eq. 2.11, constant Earth rate):

```text
d2 r_e / dt2 = C_eb f_b + gamma(r_e) - 2 Omega_ie dr_e/dt - Omega_ie Omega_ie r_e
dC_eb / dt   = C_eb [omega_ib_b x] - [omega_ie_e x] C_eb
```

integrated between instantaneous IMU samples, the rates and specific forces modelled within each
step as the quadratic through the samples ``k - 1, k, k + 1`` (see ``aidnav.ins._kernel``:
exact Earth-rate handling in a per-step inertial frame, rotation vector with the coning
integral, Simpson specific-force and position integrals, trapezoidal gravitation with a
predictor-corrector). With ideal data at 100 Hz on a manoeuvring 250 m/s cruise the solution
stays within 1e-5 m of the truth for 10 min and 1e-3 m horizontally for 1 h.

``Strapdown`` is the re-usable engine: it carries a ``StrapdownState`` and propagates
it over index ranges of the record, so an estimator can correct the state (and the IMU samples)
between chunks. ``mechanize`` is the whole-record call on top.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aidnav.errors import DataError
from aidnav.ins import _kernel
from aidnav.ins.gravity_source import GravitySource
from aidnav.records import ImuSamples, Trajectory

MAX_STEP_RATIO = 1.5
"""Largest accepted IMU step as a multiple of the nominal (median) step."""


@dataclass(eq=False)
class StrapdownState:
    """Mutable state carried between :meth:`Strapdown.propagate` calls (updated in place).

    Attributes
    ----------
    k : int
        Index in the IMU record of the sample this state refers to.
    t_s : float
        Its time [s].
    r_e, v_e : (3,) ndarray
        Position [m] and Earth-relative velocity [m/s], ECEF.
    C_eb : (3, 3) ndarray
        Body-to-ECEF rotation.
    f_b, omega_ib_b : (3,) ndarray
        The IMU sample at ``k`` (the start of the next step); an estimator that compensates
        sensor errors replaces them with corrected values.
    f_b_km1, omega_ib_b_km1 : (3,) ndarray
        The sample at ``k - 1`` (the quadratic signal model of the next step uses it).
    dt_km1_s : float
        ``t_k - t_{k-1}`` [s]; ``0.0`` at the start of the record (the first step is linear).
    gamma_e : (3,) ndarray
        Gravitation [m/s^2] at ``r_e`` used by the next step, ECEF. For a field source it is
        the field at the (predicted) position; after an external position correction call
        :meth:`Strapdown.refresh_gravity`. For a gradiometer source it is the integrator
        state (an estimate: correct it with the estimated gravity error, not from the field).
    Gamma_e : (3, 3) ndarray
        Gravitation tensor [1/s^2] at ``t_s``, ECEF (gradiometer source; zeros otherwise).
    """

    k: int
    t_s: float
    r_e: np.ndarray
    v_e: np.ndarray
    C_eb: np.ndarray
    f_b: np.ndarray
    omega_ib_b: np.ndarray
    f_b_km1: np.ndarray
    omega_ib_b_km1: np.ndarray
    dt_km1_s: float
    gamma_e: np.ndarray
    Gamma_e: np.ndarray

    _ARRAYS = ("r_e", "v_e", "C_eb", "f_b", "omega_ib_b", "f_b_km1", "omega_ib_b_km1")

    def copy(self) -> StrapdownState:
        """An independent copy (arrays copied)."""
        return StrapdownState(
            self.k, self.t_s, *(np.array(getattr(self, n)) for n in self._ARRAYS), self.dt_km1_s, np.array(self.gamma_e), np.array(self.Gamma_e)
        )


@dataclass(frozen=True, eq=False)
class Propagation:
    """Output of a propagation: the navigation states and by-products at each IMU sample.

    Attributes
    ----------
    trajectory : Trajectory
        ``t_s, r_e, v_e, C_eb`` at the samples.
    f_e : (n, 3) ndarray
        Specific force in ECEF, ``C_eb f_b`` at each sample instant [m/s^2] (the error model's
        ``[f_e x]``).
    gamma_e : (n, 3) ndarray
        Gravitation used at each sample [m/s^2], ECEF.
    """

    trajectory: Trajectory
    f_e: np.ndarray
    gamma_e: np.ndarray


class Strapdown:
    """Strapdown mechanization engine for one IMU record and one gravity source.

    Parameters
    ----------
    imu : ImuSamples
        At least two samples; steps may vary but none may exceed ``1.5`` times the median step.
    gravity : FieldGravity or GradiometerGravity
        Source of the gravitation used by the navigation equation.

    Raises
    ------
    DataError
        On a time gap or too short a record.
    """

    def __init__(self, imu: ImuSamples, gravity: GravitySource):
        check_imu_steps(imu)
        self.imu = imu
        self.gravity = gravity
        self._bound = gravity.bind(imu)

    @property
    def bound(self):
        """The gravity source's kernel arguments for this record (:class:`~aidnav.ins.gravity_source.BoundGravity`);
        a body-fixed gradiometer's tensors in it may be restored in place
        (:meth:`~aidnav.ins.gravity_source.BoundGravity.restore_rotation`)."""
        return self._bound

    def initial_state(self, initial: Trajectory) -> StrapdownState:
        """State at ``imu.t_s[0]`` from a one-record trajectory at that time.

        Raises
        ------
        DataError
            If ``initial`` does not hold exactly one record at ``imu.t_s[0]`` or its
            ``C_eb`` is not a rotation.
        """
        if len(initial) != 1:
            raise DataError(f"initial: expected 1 record, got {len(initial)}")
        t0 = float(self.imu.t_s[0])
        tol = 1e-6 * float(self.imu.t_s[1] - self.imu.t_s[0])
        if abs(float(initial.t_s[0]) - t0) > tol:
            raise DataError(f"initial.t_s: expected [{t0!r}] (imu.t_s[0]), got [{float(initial.t_s[0])!r}]")
        C = np.array(initial.C_eb[0])
        if np.abs(C @ C.T - np.eye(3)).max() > 1e-9 or np.linalg.det(C) < 0:
            raise DataError(f"initial.C_eb: expected a rotation matrix, got {C.tolist()!r}")
        r = np.array(initial.r_e[0])
        gamma, Gamma = self.gravity.initial(r, t0, C, self._bound)
        f0, w0 = np.array(self.imu.f_b[0]), np.array(self.imu.omega_ib_b[0])
        return StrapdownState(0, t0, r, np.array(initial.v_e[0]), C, f0, w0, f0.copy(), w0.copy(), 0.0, gamma, Gamma)

    def refresh_gravity(self, state: StrapdownState) -> None:
        """Re-evaluate ``state.gamma_e`` at ``state.r_e`` for a field source (after a correction).

        A gradiometer source's gravitation is an integrator state and is left unchanged.
        """
        if self._bound.kind == _kernel.KIND_FIELD:
            state.gamma_e = self.gravity.initial(state.r_e, state.t_s, state.C_eb, self._bound)[0]

    def propagate(
        self, state: StrapdownState, k_end: int, f_b: np.ndarray | None = None, omega_ib_b: np.ndarray | None = None
    ) -> Propagation:
        """Propagate ``state`` in place from sample ``state.k`` to sample ``k_end``.

        Parameters
        ----------
        state : StrapdownState
            Updated in place to sample ``k_end``.
        k_end : int
            Last sample index to reach, ``state.k < k_end < len(imu)``.
        f_b, omega_ib_b : (k_end - state.k, 3) array_like, optional
            Replacement (e.g. error-compensated) samples ``state.k + 1 .. k_end``; the record's
            samples by default.

        Returns
        -------
        Propagation
            States at samples ``state.k + 1 .. k_end``.
        """
        k0 = state.k
        if not (k0 < k_end < len(self.imu)):
            raise DataError(f"k_end: expected {k0} < k_end < {len(self.imu)}, got {k_end}")
        out = _empty_outputs(k_end - k0)
        self.advance(state, k_end, f_b, omega_ib_b, out)
        return _propagation(np.array(self.imu.t_s[k0 + 1 : k_end + 1]), out)

    def advance(self, state: StrapdownState, k_end: int, f_b, omega_ib_b, out: tuple[np.ndarray, ...]) -> None:
        """:meth:`propagate` into the arrays ``out`` (``r_e, v_e`` (m, 3), ``C_eb`` (m, 3, 3),
        ``f_e, gamma_e`` (m, 3), ``m = k_end - state.k``, C-contiguous), without a record."""
        if not (state.k < k_end < len(self.imu)):
            raise DataError(f"k_end: expected {state.k} < k_end < {len(self.imu)}, got {k_end}")
        self._advance(state, k_end, f_b, omega_ib_b, out)

    def run(self, initial: Trajectory) -> Propagation:
        """Mechanize the whole record from ``initial``; the output includes the initial sample."""
        state = self.initial_state(initial)
        out = _empty_outputs(len(self.imu))
        for a, value in zip(out, (state.r_e, state.v_e, state.C_eb, state.C_eb @ state.f_b, state.gamma_e)):
            a[0] = value
        self._advance(state, len(self.imu) - 1, None, None, tuple(a[1:] for a in out))
        return _propagation(self.imu.t_s, out)

    def _advance(self, state: StrapdownState, k_end: int, f_b, omega_ib_b, out: tuple[np.ndarray, ...]) -> None:
        """Run the kernel from ``state.k`` to ``k_end`` writing into ``out`` (r, v, C, f_e, gamma)."""
        k0 = state.k
        m = k_end - k0
        t = np.array(self.imu.t_s[k0 + 1 : k_end + 1])
        f = _samples("f_b", f_b, self.imu.f_b[k0 + 1 : k_end + 1], m)
        w = _samples("omega_ib_b", omega_ib_b, self.imu.omega_ib_b[k0 + 1 : k_end + 1], m)
        names = (*StrapdownState._ARRAYS, "gamma_e", "Gamma_e")
        arrays = {n: np.array(getattr(state, n), dtype=float) for n in names}
        b = self._bound
        t_end, dt_km1 = _kernel.propagate(
            float(state.t_s), *(arrays[n] for n in StrapdownState._ARRAYS), float(state.dt_km1_s),
            arrays["gamma_e"], arrays["Gamma_e"], t, f, w,
            b.kind, b.packed, b.grad_t_s, b.grad_T, b.grad_frame, b.rule_code, *out,
        )  # fmt: skip
        for n, a in arrays.items():
            setattr(state, n, a)
        state.k, state.t_s, state.dt_km1_s = k_end, float(t_end), float(dt_km1)


def _empty_outputs(m: int) -> tuple[np.ndarray, ...]:
    """Output arrays of the kernel: r_e, v_e (m, 3), C_eb (m, 3, 3), f_e, gamma_e (m, 3)."""
    return np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3, 3)), np.empty((m, 3)), np.empty((m, 3))


def _propagation(t_s: np.ndarray, out: tuple[np.ndarray, ...]) -> Propagation:
    r, v, C, f_e, gamma = out
    for a in (f_e, gamma):
        a.setflags(write=False)
    return Propagation(Trajectory(t_s, r, v, C), f_e, gamma)


def mechanize(imu: ImuSamples, initial: Trajectory, gravity: GravitySource) -> Trajectory:
    """Free-inertial navigation over the whole IMU record.

    Parameters
    ----------
    imu : ImuSamples
        Instantaneous specific force and inertial rate samples, body axes.
    initial : Trajectory
        One record at ``imu.t_s[0]``: initial position, velocity and attitude.
    gravity : FieldGravity or GradiometerGravity
        Gravitation model (see :func:`aidnav.ins.make_gravity_source`).

    Returns
    -------
    Trajectory
        The navigation solution at every IMU sample time (``imu.t_s``). Use
        ``Strapdown(imu, gravity).run(initial)`` for ``f_e`` and the gravitation used as well.
    """
    return Strapdown(imu, gravity).run(initial).trajectory


def check_imu_steps(imu: ImuSamples) -> float:
    """Return the nominal (median) IMU step [s]; raise :class:`DataError` on a gap or < 2 samples."""
    if len(imu) < 2:
        raise DataError(f"imu.t_s: expected at least 2 samples, got {len(imu)}")
    dt = np.diff(imu.t_s)
    nominal = float(np.median(dt))
    k = int(np.argmax(dt))
    if dt[k] > MAX_STEP_RATIO * nominal:
        raise DataError(
            f"imu.t_s: expected steps <= {MAX_STEP_RATIO} x nominal {nominal:.6g} s, "
            f"got a {float(dt[k]):.6g} s gap between t[{k}]={float(imu.t_s[k])!r} and t[{k + 1}]={float(imu.t_s[k + 1])!r}"
        )
    return nominal


def _samples(name: str, given, default: np.ndarray, m: int) -> np.ndarray:
    # a writable C-contiguous copy: one numba signature whatever the caller passes
    a = np.array(default if given is None else given, dtype=float, order="C")
    if a.shape != (m, 3):
        raise DataError(f"{name}: expected shape ({m}, 3), got {a.shape}")
    if not np.isfinite(a).all():
        raise DataError(f"{name}: expected finite values, got a non-finite sample")
    return a
