"""The float outputs of the spherical gradiometer of the 1979 report (section 7.2): which gradient
combinations its floats sense, the tensor rebuilt from them, and their first-order sensitivity to
the unit's calibration errors.

This is the instrument's geometry, shared by its error model (:mod:`aidnav.sensors.gradiometer`)
and the estimators that model the rebuilt tensor's errors.

### Instrument

Three spherical floats, named after the plane of their principal axes (XY, YZ, ZX), each
restore their float with torques about three electronic axes. In its own frame a float
senses (eq. 7.2.6-7.2.7, the restoring torques scaled by ``2 / Delta I`` so that an ideal
channel reads the gradient combination itself, the sign of eq. 7.2.10 absorbed):

| float | channel X | channel Y | channel Z |
|---|---|---|---|
| XY | ``G_zx + G_zy`` | ``-(G_zx + G_zy)`` (unused) | ``G_yy - G_xx`` |
| YZ | ``G_zz - G_yy`` | ``G_xy + G_xz`` | ``-(G_xy + G_xz)`` (unused) |
| ZX | ``-(G_yx + G_yz)`` | ``G_xx - G_zz`` | ``G_yx + G_yz`` (unused) |

The six used channels (eq. 7.2.14a,c,d,e,g,h; b,f,i repeat a combination) are the *float
outputs* ``y`` in the order of ``OUTPUT_NAMES``. The three diagonal differences sum
to zero: that sum is the redundant "closure" the report mentions, a check on the unit.

### Rebuilding the tensor (eq. 7.2.15-7.2.17)

Six outputs of rank five plus the Laplace condition ``tr G = T`` give the symmetric tensor
by least squares (the trace-free part from the pseudo-inverse, the trace from ``T``):

```text
G_xy = (y3 - y4 - y0) / 2    G_xz = (y0 + y3 + y4) / 2    G_yz = (y0 - y3 - y4) / 2
G_xx = T/3 + (y5 - y1) / 3   G_yy = T/3 + (y1 - y2) / 3   G_zz = T/3 + (y2 - y5) / 3
```

so white output noise of standard deviation ``sigma`` gives ``sigma sqrt(3)/2`` on an
off-diagonal and ``sigma sqrt(2)/3`` on a diagonal component. (The report's solution,
eq. 7.2.16-7.2.18, survives only as a damaged scan whose diagonal entries read
``-8/3 pi k rho + 4/3 omega^2``; the split ``T/3`` per diagonal used here is the one that
returns an error-free tensor exactly, which the tests check.)

"""

from __future__ import annotations

import numpy as np

from aidnav.errors import DataError
from aidnav.frames import rotvec_to_dcm


OUTPUT_NAMES = ("XY.x", "XY.z", "YZ.x", "YZ.y", "ZX.x", "ZX.y")
"""Float outputs, ``<float>.<channel>``: ``G_zx+G_zy, G_yy-G_xx, G_zz-G_yy, G_xy+G_xz, -(G_yx+G_yz), G_xx-G_zz``."""

_USED_CHANNELS = ((0, 2), (0, 1), (0, 1))
"""Channels of the XY, YZ and ZX float that form the outputs (eq. 7.2.14a,c / d,e / g,h)."""


def _float_torques(G: np.ndarray, k: int) -> np.ndarray:
    """All three channel readings ``(2/Delta I) M`` of float ``k`` (0 XY, 1 YZ, 2 ZX), eq. 7.2.7."""
    if k == 0:
        a = G[:, 2, 0] + G[:, 2, 1]
        return np.stack([a, -a, G[:, 1, 1] - G[:, 0, 0]], axis=1)
    if k == 1:
        a = G[:, 0, 1] + G[:, 0, 2]
        return np.stack([G[:, 2, 2] - G[:, 1, 1], a, -a], axis=1)
    a = G[:, 1, 0] + G[:, 1, 2]
    return np.stack([-a, G[:, 0, 0] - G[:, 2, 2], a], axis=1)


def nonorthogonality_matrix(theta_rad) -> np.ndarray:
    """Matrix ``T`` of eq. 7.2.8, ``M_F = T M_E``, from ``[theta_XY, XZ, YX, YZ, ZX, ZY]`` [rad]."""
    t_xy, t_xz, t_yx, t_yz, t_zx, t_zy = np.asarray(theta_rad, dtype=float)
    return np.array([[1.0, -t_yz, t_zy], [t_xz, 1.0, -t_zx], [-t_xy, t_yx, 1.0]])


def _congruence(C: np.ndarray, S: np.ndarray) -> np.ndarray:
    """``C^T S[k] C`` for every sample of ``S`` (n, 3, 3), as two (3n, 3) x (3, 3) products."""
    n = S.shape[0]
    SC = (S.reshape(-1, 3) @ C).reshape(n, 3, 3)
    return (np.swapaxes(SC, 1, 2).reshape(-1, 3) @ C).reshape(n, 3, 3).swapaxes(1, 2)


def _angles(value, shape: tuple[int, ...], name: str) -> np.ndarray:
    a = np.zeros(shape) if value is None else np.array(np.broadcast_to(np.asarray(value, dtype=float), shape))
    if not np.isfinite(a).all():
        raise DataError(f"{name}: expected finite angles [rad], got {value!r}")
    return a


def float_outputs(G_m, theta_rad=None, psi_rad=None, xi_rad=None) -> np.ndarray:
    """Six float outputs sensed from the tensor ``G_m``, with the unit's angular errors.

    Parameters
    ----------
    G_m : (n, 3, 3) array_like
        Sensed tensor in the instrument frame m [1/s^2]; only its symmetric part is sensed.
    theta_rad : (6,) or (3, 6) array_like, optional
        Electronic non-orthogonality ``[theta_XY, XZ, YX, YZ, ZX, ZY]`` (eq. 7.2.8) [rad], the
        same for every float or one row per float (XY, YZ, ZX).
    psi_rad : (3,) or (3, 3) array_like, optional
        Float misalignment ``[psi_1, psi_2, psi_3]`` about the unit axes (eq. 7.2.11) [rad].
    xi_rad : (3,) array_like, optional
        Unit misalignment ``[xi_X, xi_Y, xi_Z]`` (eq. 7.2.21) [rad].

    Returns
    -------
    (n, 6) ndarray
        Outputs in the order of :data:`OUTPUT_NAMES` [1/s^2].
    """
    G = np.asarray(G_m, dtype=float)
    if G.ndim != 3 or G.shape[1:] != (3, 3):
        raise DataError(f"G_m: expected shape (n, 3, 3), got {G.shape}")
    theta = _angles(theta_rad, (3, 6), "theta_rad")
    psi = _angles(psi_rad, (3, 3), "psi_rad")
    xi = _angles(xi_rad, (3,), "xi_rad")
    S = 0.5 * (G + np.swapaxes(G, 1, 2))
    C_mG = rotvec_to_dcm(-xi)[0]
    G_G = _congruence(C_mG, S)
    out = np.empty((G.shape[0], 6))
    for k in range(3):
        C_GF = rotvec_to_dcm(psi[k])[0]
        G_F = _congruence(C_GF, G_G)
        M_E = _float_torques(G_F, k) @ np.linalg.inv(nonorthogonality_matrix(theta[k])).T
        out[:, 2 * k : 2 * k + 2] = M_E[:, _USED_CHANNELS[k]]
    return out


def tensor_from_float_outputs(y, trace_per_s2) -> np.ndarray:
    """Symmetric tensor rebuilt from the six float outputs and the Laplace trace (eq. 7.2.15-7.2.17).

    Least-squares solution: the trace-free part from the outputs (the three diagonal
    differences are averaged), the trace from ``trace_per_s2``.

    Parameters
    ----------
    y : (n, 6) array_like
        Float outputs in the order of :data:`OUTPUT_NAMES` [1/s^2].
    trace_per_s2 : float or (n,) array_like
        Laplace condition ``G_xx + G_yy + G_zz`` [1/s^2].

    Returns
    -------
    (n, 3, 3) ndarray
        Symmetric tensor [1/s^2].
    """
    y = np.asarray(y, dtype=float)
    if y.ndim != 2 or y.shape[1] != 6:
        raise DataError(f"y: expected shape (n, 6), got {y.shape}")
    T3 = np.broadcast_to(np.asarray(trace_per_s2, dtype=float), (y.shape[0],)) / 3.0
    G = np.empty((y.shape[0], 3, 3))
    G[:, 0, 0] = T3 + (y[:, 5] - y[:, 1]) / 3.0
    G[:, 1, 1] = T3 + (y[:, 1] - y[:, 2]) / 3.0
    G[:, 2, 2] = T3 + (y[:, 2] - y[:, 5]) / 3.0
    G[:, 0, 1] = G[:, 1, 0] = 0.5 * (y[:, 3] - y[:, 4] - y[:, 0])
    G[:, 0, 2] = G[:, 2, 0] = 0.5 * (y[:, 0] + y[:, 3] + y[:, 4])
    G[:, 1, 2] = G[:, 2, 1] = 0.5 * (y[:, 0] - y[:, 3] - y[:, 4])
    return G


def closure(y) -> np.ndarray:
    """Sum of the three diagonal differences ``y1 + y2 + y5`` [1/s^2]: zero for an error-free unit."""
    y = np.asarray(y, dtype=float)
    return y[:, 1] + y[:, 2] + y[:, 5]


FLOAT_NAMES = ("XY", "YZ", "ZX")
"""The three floats, in the order of the rows of ``theta_arcsec`` and ``psi_arcsec``."""

CALIBRATION_NAMES = (
    *(f"scale.{o}" for o in OUTPUT_NAMES),
    *(f"theta.{f}.{a}" for f in FLOAT_NAMES for a in ("XY", "XZ", "YX", "YZ", "ZX", "ZY")),
    *(f"psi.{f}.{i}" for f in FLOAT_NAMES for i in (1, 2, 3)),
    "xi.X", "xi.Y", "xi.Z",
)
"""The unit's calibration errors: output scale factors [-], then the angles [rad] theta (per
float), psi (per float) and xi (:func:`float_outputs`)."""



def _sensitivity_basis(step_rad: float = 1e-4) -> np.ndarray:
    """``Q (36, 6, 3, 3)``: the rebuilt tensor's change per unit calibration error for each of
    the six symmetric unit tensors ``xx, yy, zz, xy + yx, xz + zx, yz + zy`` (outputs linear in
    the tensor; the angles by central differences of the exact rotations, error ``O(step^2)``)."""
    E = np.zeros((6, 3, 3))
    for a, (i, j) in enumerate(((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))):
        E[a, i, j] = E[a, j, i] = 1.0
    y0 = float_outputs(E)
    dy = np.zeros((len(CALIBRATION_NAMES), 6, 6))
    dy[np.arange(6), :, np.arange(6)] = y0.T  # a scale factor multiplies its own output
    splits = (slice(6, 24), slice(24, 33), slice(33, 36))
    for p in range(6, len(CALIBRATION_NAMES)):
        sides = []
        for sign in (1.0, -1.0):
            c = np.zeros(len(CALIBRATION_NAMES))
            c[p] = sign * step_rad
            theta, psi, xi = (c[s] for s in splits)
            sides.append(float_outputs(E, theta.reshape(3, 6), psi.reshape(3, 3), xi))
        dy[p] = (sides[0] - sides[1]) / (2.0 * step_rad)
    rebuild = tensor_from_float_outputs(np.eye(6), 0.0)  # (outputs, 3, 3)
    return np.einsum("paj,jkl->pakl", dy, rebuild)


def calibration_sensitivity(G_m) -> np.ndarray:
    """First-order change of the rebuilt tensor per unit of each calibration error.

    Parameters
    ----------
    G_m : (n, 3, 3) array_like
        Sensed tensor in the instrument frame [1/s^2] (for a body-fixed unit with its rotation
        terms, ``Gamma - Omega^2``: they are what the scale-factor and angle errors act on).

    Returns
    -------
    (n, 36, 3, 3) ndarray
        ``d Gamma_rebuilt / d c`` for the errors ``c`` of :data:`CALIBRATION_NAMES`
        [1/s^2 per unit, per rad], trace-free (the trace comes from the Laplace condition).
    """
    G = np.asarray(G_m, dtype=float)
    S = 0.5 * (G + np.swapaxes(G, 1, 2))
    g = np.stack([S[:, 0, 0], S[:, 1, 1], S[:, 2, 2], S[:, 0, 1], S[:, 0, 2], S[:, 1, 2]], axis=1)
    return np.einsum("na,pakl->npkl", g, _SENSITIVITY)


_SENSITIVITY = _sensitivity_basis()
"""The calibration sensitivity per symmetric unit tensor (:func:`calibration_sensitivity`)."""
CALIBRATION_OBSERVABLE = np.abs(_SENSITIVITY).max(axis=(1, 2, 3)) > 0.0
"""Which calibration errors act on the rebuilt tensor to first order (36,): six
non-orthogonality angles only couple a float's unused channel."""

COMMON_CALIBRATION_NAMES = (
    *(f"scale.{o}" for o in OUTPUT_NAMES),
    *(f"theta.{a}" for a in ("XY", "XZ", "YX", "YZ", "ZX", "ZY")),
    "rho.X", "rho.Y", "rho.Z",
)  # fmt: skip
"""The calibration errors common to the floats: the output scale factors [-], the
non-orthogonality ``theta`` of every float and the rotation ``rho = xi - psi`` of the floats
from the instrument frame [rad] (a float misalignment common to the floats acts as a unit
misalignment of the opposite sign, so to first order only the difference acts)."""


def common_calibration_sensitivity() -> np.ndarray:
    """First-order change of the rebuilt trace-free tensor per common calibration error, ``N`` (5, 15, 9).

    ``dD_c = sum_p,e N[c, p, e] x_p G_e`` for the errors ``x`` of
    :data:`COMMON_CALIBRATION_NAMES` and the sensed tensor ``G`` (row-major entries ``e``,
    instrument axes) [1/s^2]; ``c`` runs over ``xx, xy, xz, yy, yz``. The errors of
    :data:`CALIBRATION_NAMES` with ``theta`` and ``psi`` the same for every float and ``rho``
    as ``xi`` (:func:`calibration_sensitivity`).
    """
    M = np.zeros((len(CALIBRATION_NAMES), len(COMMON_CALIBRATION_NAMES)))
    M[:6, :6] = np.eye(6)
    for f in range(3):
        M[6 + 6 * f : 12 + 6 * f, 6:12] = np.eye(6)
    M[33:36, 12:15] = np.eye(3)
    Q = np.einsum("epkl,pq->qekl", calibration_sensitivity(np.eye(9).reshape(9, 3, 3)), M)
    return np.ascontiguousarray(np.stack([Q[:, :, i, j] for i, j in TRACE_FREE_COMPONENTS]))


TRACE_FREE_COMPONENTS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2))
"""The entries ``xx, xy, xz, yy, yz`` that hold the trace-free part of a symmetric tensor."""

REBUILD = tensor_from_float_outputs(np.eye(6), 0.0)
"""The rebuilt tensor per unit of each float output, trace-free (6, 3, 3) (:func:`tensor_from_float_outputs`)."""

GRADIENT_REBUILD = np.stack([REBUILD[:, i, j] for i, j in TRACE_FREE_COMPONENTS])
"""Map from the six float outputs to the trace-free components ``xx, xy, xz, yy, yz`` (5, 6)."""
