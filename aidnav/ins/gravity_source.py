"""Gravity sources for the strapdown mechanization.

A source tells the mechanization which gravitation ``gamma_e(r_e)`` to use:

* ``FieldGravity`` evaluates a field at the INS's own position: the true field
    ("truth") or ``aidnav.gravity.NormalField`` ("normal").
* ``GradiometerGravity`` integrates measured gravitation gradients along the INS's own
    computed path from a known initial gravitation (the report's eq. 5.2.4, trapezoid rule by
    default), so its gravity error grows with the INS position error (``delta gamma = Gamma delta r``).

Both are frozen dataclasses. ``bind`` prepares the arrays the numba kernel needs for one
IMU record; it is called by ``aidnav.ins.Strapdown``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple, get_args

import numpy as np

from aidnav.errors import ConfigError, DataError
from aidnav.frames import skew
from aidnav.gravity import NormalField, PackedField, make_packed
from aidnav.gravity.gradiometry import FIRST_ORDER, TRAPEZOID
from aidnav.gravity.packed import gravitation_at
from aidnav.ins import _kernel
from aidnav.records import GradiometerSamples, ImuSamples

RULES = {"trapezoid": TRAPEZOID, "first-order": FIRST_ORDER}
"""Gradient integration rules by name (see :func:`aidnav.gravity.gradiometry.integrate_step`)."""


class BoundGravity(NamedTuple):
    """Kernel arguments of a gravity source bound to one IMU record.

    For a body-fixed gradiometer also the two parts of its body tensors ``grad_T``:
    ``grad_D = C_bm dev(sym G_m) C_mb`` and the gyro rates ``grad_omega`` [rad/s] at
    ``grad_t_s`` that ``dev(Omega_ib_b^2)`` is restored from (None otherwise).
    """

    kind: int
    packed: Any
    grad_t_s: np.ndarray
    grad_T: np.ndarray
    grad_frame: int
    rule_code: int
    grad_D: np.ndarray | None = None
    grad_omega: np.ndarray | None = None

    def restore_rotation(self, t0_s: float, t1_s: float, compensate: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> None:
        """Restore ``Omega_ib_b^2`` of a body-fixed gradiometer from compensated rates over ``[t0_s, t1_s]``.

        Rewrites ``grad_T`` in place for the samples the kernel interpolates between on
        that span (those inside and one on either side):
        ``grad_T = grad_D + dev(W W)``, ``W = [compensate(grad_omega, grad_t_s) x]``. An
        estimator that compensates the gyro errors (``compensate``: rates (m, 3) and their
        times (m,) -> compensated rates (m, 3)) calls it before each propagation, so that
        only the residual gyro errors enter the restoration.
        """
        if self.grad_D is None:
            raise DataError("BoundGravity.restore_rotation: expected the bound arrays of a body-fixed gradiometer, got another source's")
        t = self.grad_t_s
        j0 = min(max(int(np.searchsorted(t, t0_s, side="right")) - 1, 0), len(t) - 2)
        j1 = max(int(np.searchsorted(t, t1_s, side="left")) + 1, j0 + 2)
        j = slice(j0, j1)
        self.grad_T[j] = _body_tensors(self.grad_D[j], compensate(self.grad_omega[j], t[j]))


_NO_TENSORS = (np.zeros(2), np.zeros((2, 3, 3)))


@dataclass(frozen=True)
class FieldGravity:
    """Gravitation of ``field`` evaluated at the INS position.

    Parameters
    ----------
    field : gravity field
        Any :mod:`aidnav.gravity` field (``gravitation``, ``gradient``, ``packed``), e.g. the
        true field or ``NormalField()``.
    """

    field: Any

    def bind(self, imu: ImuSamples) -> BoundGravity:
        """Kernel arguments for ``imu`` (the field does not depend on the record)."""
        return BoundGravity(_kernel.KIND_FIELD, _writable(self.field.packed()), *_NO_TENSORS, _kernel.FRAME_BODY, TRAPEZOID)

    def initial(self, r_e: np.ndarray, t_s: float, C_eb: np.ndarray, bound: BoundGravity) -> tuple[np.ndarray, np.ndarray]:
        """Gravitation [m/s^2] at ``r_e`` and the tensor carried in the state (zeros: unused)."""
        return gravitation_at(np.ascontiguousarray(r_e, dtype=float), bound.packed), np.zeros((3, 3))


@dataclass(frozen=True)
class GradiometerGravity:
    """Gravitation integrated from gradiometer tensors along the INS's own path.

    At each IMU step the sensed tensors are turned into the gravitation tensor ``Gamma_e`` at
    the IMU time and ``gamma`` is advanced with
    :func:`aidnav.gravity.gradiometry.integrate_step` over the INS position increment.

    * ``mounting == "stabilised"``: ``Gamma_e = C_ie(t)^T C_im sym(G_m) C_mi C_ie(t)``.
    * ``mounting == "body"``: the sensed tensor is ``Gamma_m - (dOmega_im/dt + Omega_im^2)``
      (:class:`aidnav.records.GradiometerSamples`). ``dOmega_im/dt`` is antisymmetric and
      ``Gamma_m`` symmetric, so the symmetric part removes it exactly (a difference of gyro
      samples would add ``h^2/6 d3omega/dt3``, hundreds of E in a roll manoeuvre).
      The floats sense only the trace-free part; the record's trace is the Laplace
      condition of the rebuild, which for a body-fixed unit holds a rate of its own
      (``2 |omega|^2``, :func:`aidnav.sensors.gradiometer.laplace_trace`). Both are
      replaced by the trace of the gravitation in free air, zero (the truth fields are
      harmonic), so that only the trace-free part ``dev(Omega_im^2)`` is restored:
      ``Gamma_b = C_bm dev(sym G_m) C_mb + dev(Omega_ib_b^2)``, rotated with the INS
      attitude ``C_eb`` at the IMU time. The rates are point values at the gradiometer
      instants (cubic Lagrange interpolation of the IMU samples, exact at common instants):
      a mean over the gradiometer interval would carry the gyro noise as the error model's
      continuous white noise, but it misses the point value by ``h^2/24 d2omega/dt2``
      (40 mGal of integrated gravity after two banked turns with 10 Hz samples, still
      0.1 mGal when deconvolved from the neighbouring means), so the error model
      carries the extra noise of point samples instead
      (:func:`aidnav.estimation.error_model.sampled_rate_noise_density`). The rates are those
      of the record given to :meth:`bind`; an estimator that compensates gyro errors
      restores them from its compensated rates with :meth:`BoundGravity.restore_rotation`
      (``2 omega delta_omega`` is ~1000 E for 1 deg/h in a 0.1 rad/s turn).

    The compensated tensors are interpolated linearly in time in the body frame (body) or ECI
    (stabilised) frame: the rotation terms (up to ~1e7 E in a turn) are removed before the
    interpolation, so the gradiometer may run slower than the IMU (e.g. 10 Hz).

    Parameters
    ----------
    samples : GradiometerSamples
        Must span the IMU record to within one sample interval at either end (a sampling
        clock can drop the last sample); that last interval is extrapolated linearly.
    gamma0_e : (3,) array_like
        Known gravitation [m/s^2], ECEF, at the start point and the first IMU time: its
        difference from the gravitation at the true start point is the initial error of the
        error model's ``gravity`` state (known at the true start, independent of the initial
        position error; evaluated at the INS's initial position, ``Gamma dr_0``).
    rule : {"trapezoid", "first-order"}
        ``"first-order"`` is the report's ``Gamma_{i-1} dR`` (biased), for report studies.
    """

    samples: GradiometerSamples
    gamma0_e: np.ndarray
    rule: str = "trapezoid"

    def __post_init__(self):
        g = np.asarray(self.gamma0_e, dtype=float)
        if g.shape != (3,) or not np.isfinite(g).all():
            raise DataError(f"GradiometerGravity.gamma0_e: expected a finite (3,) vector [m/s^2], got {self.gamma0_e!r}")
        g = g.copy()
        g.setflags(write=False)
        object.__setattr__(self, "gamma0_e", g)
        if self.rule not in RULES:
            raise ConfigError(f"GradiometerGravity.rule: expected one of {sorted(RULES)}, got {self.rule!r}")
        if len(self.samples) < 2:
            raise DataError(f"GradiometerGravity.samples: expected at least 2 samples, got {len(self.samples)}")

    def bind(self, imu: ImuSamples) -> BoundGravity:
        """Compensate, symmetrise and rotate the tensors for the kernel; check the time span."""
        s = self.samples
        t_g = s.t_s
        dt_g = float(np.median(np.diff(t_g)))
        if t_g[0] > imu.t_s[0] + dt_g or t_g[-1] < imu.t_s[-1] - dt_g:
            raise DataError(
                f"GradiometerGravity.samples.t_s: expected to span the IMU record [{float(imu.t_s[0])!r}, {float(imu.t_s[-1])!r}] s "
                f"to within one sample interval ({dt_g:.6g} s), got [{float(t_g[0])!r}, {float(t_g[-1])!r}] s"
            )
        # keep the samples that bracket the IMU record (at most one interval is extrapolated linearly)
        j0 = max(int(np.searchsorted(t_g, imu.t_s[0], side="right")) - 1, 0)
        j1 = max(int(np.searchsorted(t_g, imu.t_s[-1], side="left")) + 1, j0 + 2)
        t_g = t_g[j0:j1]
        G_sym = 0.5 * (s.G_m[j0:j1] + np.swapaxes(s.G_m[j0:j1], 1, 2))
        packed = _writable(NormalField().packed())  # unused by the gradiometer branch
        if s.mounting == "body":
            D = s.C_bm @ _deviator(G_sym) @ s.C_bm.T
            omega = _lagrange_cubic(imu.t_s, imu.omega_ib_b, t_g)
            T = _body_tensors(D, omega)
            return BoundGravity(_kernel.KIND_GRADIOMETER, packed, np.array(t_g), T, _kernel.FRAME_BODY, RULES[self.rule], D, omega)
        T = s.C_im @ G_sym @ s.C_im.T
        return BoundGravity(_kernel.KIND_GRADIOMETER, packed, np.array(t_g), np.array(T, order="C"), _kernel.FRAME_INERTIAL, RULES[self.rule])

    def initial(self, r_e: np.ndarray, t_s: float, C_eb: np.ndarray, bound: BoundGravity) -> tuple[np.ndarray, np.ndarray]:
        """The known initial gravitation and the gravitation tensor at ``t_s`` in ECEF."""
        Gamma = _kernel.gradient_e(float(t_s), np.ascontiguousarray(C_eb, dtype=float), bound.grad_t_s, bound.grad_T, bound.grad_frame)
        return np.array(self.gamma0_e), Gamma


GravityKind = Literal["truth", "normal", "gradiometer"]
"""Where an estimator takes gravity from: the true field (an oracle, for reference runs), the
WGS84 normal field, or the integration of measured gradients along the estimated path (the
``gravity`` key of an estimator, :func:`make_gravity_source`)."""
GRAVITY_KINDS: tuple[str, ...] = get_args(GravityKind)
"""The values of :data:`GravityKind`."""

GravitySource = FieldGravity | GradiometerGravity
"""What the mechanization takes gravity from (:func:`make_gravity_source` builds one of a :data:`GravityKind`)."""


def make_gravity_source(
    kind: GravityKind,
    *,
    field: Any = None,
    samples: GradiometerSamples | None = None,
    gamma0_e: np.ndarray | None = None,
    rule: str = "trapezoid",
) -> GravitySource:
    """Build a gravity source by name.

    Parameters
    ----------
    kind : {"truth", "normal", "gradiometer"}
        ``"truth"`` needs ``field`` (the true field); ``"normal"`` uses ``NormalField()``;
        ``"gradiometer"`` needs ``samples`` and ``gamma0_e`` (and takes ``rule``).
    """
    if kind == "truth":
        if field is None:
            raise ConfigError("gravity.field: expected the true field for kind 'truth', got None")
        return FieldGravity(field)
    if kind == "normal":
        return FieldGravity(NormalField())
    if kind == "gradiometer":
        if samples is None or gamma0_e is None:
            raise ConfigError(
                f"gravity: expected samples and gamma0_e for kind 'gradiometer', got samples={type(samples).__name__}, gamma0_e={gamma0_e!r}"
            )
        return GradiometerGravity(samples, gamma0_e, rule)
    raise ConfigError(f"gravity.kind: expected 'truth', 'normal' or 'gradiometer', got {kind!r}")


def _writable(p: PackedField) -> PackedField:
    """Writable C-contiguous copies, so that every source reaches the kernel with one numba signature."""
    return make_packed(p.normal, np.array(p.point_masses), np.array(p.prisms))


def _deviator(A: np.ndarray) -> np.ndarray:
    """Trace-free part ``A - tr(A)/3 I`` of tensors ``A (..., 3, 3)``."""
    return A - np.trace(A, axis1=-2, axis2=-1)[..., None, None] / 3.0 * np.eye(3)


def _body_tensors(D_b: np.ndarray, omega_ib_b: np.ndarray) -> np.ndarray:
    """``D_b + dev(W W)``, ``W = [omega_ib_b x]``, for tensors (m, 3, 3) and rates (m, 3); C-contiguous."""
    W = skew(omega_ib_b)
    return np.ascontiguousarray(D_b + _deviator(W @ W))


def _lagrange_cubic(t_s: np.ndarray, y: np.ndarray, t_q: np.ndarray) -> np.ndarray:
    """Cubic Lagrange interpolation of samples ``y (n, 3)`` at ``t_q``: 4 nodes around each point.

    Exact at the nodes; at most one node interval of extrapolation is expected at the ends.
    """
    n = len(t_s)
    if n < 4:
        return np.stack([np.interp(t_q, t_s, y[:, i]) for i in range(3)], axis=1)
    i0 = np.clip(np.searchsorted(t_s, t_q) - 2, 0, n - 4)
    nodes = i0[:, None] + np.arange(4)
    tn = t_s[nodes]  # (m, 4)
    w = np.ones_like(tn)
    for a in range(4):
        for b in range(4):
            if a != b:
                w[:, a] *= (t_q - tn[:, b]) / (tn[:, a] - tn[:, b])
    return np.einsum("ma,mai->mi", w, y[nodes])
