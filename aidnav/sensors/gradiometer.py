"""Gravity-gradiometer error model: the MIT spherical gradiometer of the 1979 report (section 7.2).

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

### Error chain (exact rotations; the report's equations are their first-order form)

1. Unit misalignment ``xi`` (eq. 7.2.19-7.2.22): the measurement-unit frame G is
    misaligned from the instrument frame m of the ideal samples. With the report's small-angle
    matrix ``a = C_mG = I - [xi x]`` (eq. 7.2.21), ``Gamma_m = a Gamma_G a^T`` (eq. 7.2.19),
    so the unit senses ``Gamma_G = a^T Gamma_m a``. Here ``a = exp(-[xi x])``.
2. Float misalignment ``psi`` (eq. 7.2.11): float ``k`` is turned from G by ``psi_k``
    (``psi_1, psi_2, psi_3`` about ``G_X, G_Y, G_Z``): ``Gamma_F = C_GF^T Gamma_G C_GF`` with
    ``C_GF = exp([psi x]) = I + [psi x] + ...``, which gives the report's first-order
    ``G^F_zx = G_zx - G_yx psi_1 + (G_xx - G_zz) psi_2 + G_zy psi_3`` (eq. 7.2.12-7.2.13).
3. Electronic non-orthogonality ``theta`` (eq. 7.2.8-7.2.9): the electronic torques follow
    from the float torques by ``M_E = T^-1 M_F`` with

    ``T = [[1, -theta_YZ, theta_ZY], [theta_XZ, 1, -theta_ZX], [-theta_XY, theta_YX, 1]]``,

    the accelerometer-like matrix of eq. 7.1.4 (solved exactly, not to first order).
4. Per output ``j``: ``y_j = (1 + s_j) y_j^E + b_j + x_j(t) + w_j(t)``, scale factor ``s``
    (error of the float's ``Delta I``), constant bias ``b``, first-order Gauss-Markov bias
    ``x`` (``sigma``, ``tau``), white noise ``w`` of density ``q``: a sample has standard
    deviation ``q sqrt(rate)`` (two-sided PSD ``q**2``, the convention of
    ``aidnav.sensors.processes.white_noise``).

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

Trace (eq. 7.2.15, written for the sensed tensor of ``aidnav.records.GradiometerSamples``)
:   ``tr G_m = tr Gamma - tr(dOmega/dt + Omega Omega) = -4 pi G rho + 2 |omega_im|^2``.
    A stabilised unit (``Omega_im = 0``) uses ``T = -4 pi G rho`` (``rho`` =
    ``medium_density_kg_per_m3``, 0 in free air). A body-fixed unit uses
    ``T = -4 pi G rho + 2 |omega_im|^2`` with the rate supplied by the caller (e.g. the gyro
    output, so that gyro errors enter the diagonal), or, without it, the exact trace of the
    ideal samples (an error-free rate). The report's ``2 omega^2`` with the Earth rate belongs to
    its Earth-fixed gravity tensor; a stabilised unit does not see it.

Antisymmetric part
:   The floats respond to the symmetric part of ``G_m`` only, so the measured record is the
    symmetric rebuilt tensor: the antisymmetric part ``-dOmega_im/dt`` of a body-fixed unit
    (eq. 4.8) is not sensed (the gravitation tensor, being symmetric, does not need it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aidnav import units
from aidnav.earth import G_NEWTON
from aidnav.errors import DataError
from aidnav.frames import rotvec_to_dcm
from aidnav.io.schema_aiding import GradiometerConfig
from aidnav.records import FrozenArrays, GradiometerSamples
from aidnav.sensors.processes import gauss_markov, sample_interval_s, white_noise

OUTPUT_NAMES = ("XY.x", "XY.z", "YZ.x", "YZ.y", "ZX.x", "ZX.y")
"""Float outputs, ``<float>.<channel>``: ``G_zx+G_zy, G_yy-G_xx, G_zz-G_yy, G_xy+G_xz, -(G_yx+G_yz), G_xx-G_zz``."""

_USED_CHANNELS = ((0, 2), (0, 1), (0, 1))
"""Channels of the XY, YZ and ZX float that form the outputs (eq. 7.2.14a,c / d,e / g,h)."""


@dataclass(frozen=True, eq=False)
class GradiometerErrors(FrozenArrays):
    """Realised gradiometer errors of one run (for error budgets and filter evaluation).

    Attributes
    ----------
    t_s : (n,) sample times [s]
    y_ideal_per_s2 : (n, 6) error-free float outputs [1/s^2]
    y_per_s2 : (n, 6) measured float outputs [1/s^2]
    bias_per_s2 : (n, 6) constant plus Gauss-Markov bias of each output [1/s^2]
    white_per_s2 : (n, 6) white noise of each output [1/s^2]
    trace_per_s2 : (n,) Laplace trace used to rebuild the tensor [1/s^2]
    closure_per_s2 : (n,) sum of the three measured diagonal differences (0 if error-free) [1/s^2]
    """

    t_s: np.ndarray
    y_ideal_per_s2: np.ndarray
    y_per_s2: np.ndarray
    bias_per_s2: np.ndarray
    white_per_s2: np.ndarray
    trace_per_s2: np.ndarray
    closure_per_s2: np.ndarray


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


def laplace_trace(ideal: GradiometerSamples, medium_density_kg_per_m3: float = 0.0, omega_im_m=None) -> np.ndarray:
    """Trace the rebuild imposes (eq. 7.2.15 for the sensed tensor), see the module notes.

    Parameters
    ----------
    ideal : GradiometerSamples
        Error-free samples (their trace is used for a body-fixed unit without ``omega_im_m``).
    medium_density_kg_per_m3 : float
        Density ``rho`` of the medium at the sensor [kg/m^3].
    omega_im_m : (n, 3) array_like, optional
        Inertial angular rate of the instrument frame, instrument axes [rad/s] (body mounting only).

    Returns
    -------
    (n,) ndarray [1/s^2]
    """
    rho_term = -4.0 * np.pi * G_NEWTON * medium_density_kg_per_m3
    n = len(ideal)
    if ideal.mounting == "stabilised":
        if omega_im_m is not None:
            raise DataError("omega_im_m: expected None for a stabilised unit (Omega_im = 0), got an array")
        return np.full(n, rho_term)
    if omega_im_m is None:
        return np.trace(ideal.G_m, axis1=1, axis2=2).copy()
    w = np.asarray(omega_im_m, dtype=float)
    if w.shape != (n, 3) or not np.isfinite(w).all():
        raise DataError(f"omega_im_m: expected finite values of shape ({n}, 3), got shape {w.shape}")
    return rho_term + 2.0 * np.einsum("ni,ni->n", w, w)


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


def calibration_errors(params: GradiometerConfig) -> np.ndarray:
    """The configured calibration errors (36,) in the order of :data:`CALIBRATION_NAMES` [-, rad]."""
    return np.concatenate([
        np.broadcast_to(np.asarray(params.scale_factor_ppm, dtype=float) * units.PPM, (6,)),
        np.broadcast_to(np.asarray(params.theta_arcsec, dtype=float) * units.ARCSEC, (3, 6)).ravel(),
        np.broadcast_to(np.asarray(params.psi_arcsec, dtype=float) * units.ARCSEC, (3, 3)).ravel(),
        np.broadcast_to(np.asarray(params.xi_arcsec, dtype=float) * units.ARCSEC, (3,)),
    ])  # fmt: skip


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


def corrupt_gradients(
    ideal: GradiometerSamples, params: GradiometerConfig, rng: np.random.Generator, omega_im_m=None
) -> tuple[GradiometerSamples, GradiometerErrors]:
    """Measured gradiometer samples from the ideal ones (module notes give the model).

    Parameters
    ----------
    ideal : GradiometerSamples
        Error-free sensed tensor at the sample instants, mounting and rotations set.
    params : GradiometerConfig
        Error model; ``params.mounting`` must equal ``ideal.mounting`` and ``params.rate_hz``
        the sample rate of ``ideal`` (within 1 %); the random processes use ``1 / rate_hz``.
    rng : numpy.random.Generator
        The stage's generator; draws are white noise (n, 6) then Gauss-Markov (n, 6).
    omega_im_m : (n, 3) array_like, optional
        Rate used in the Laplace condition of a body-fixed unit, see :func:`laplace_trace`.

    Returns
    -------
    samples : GradiometerSamples
        Rebuilt symmetric tensor, same times and mounting.
    errors : GradiometerErrors
    """
    if params.mounting != ideal.mounting:
        raise DataError(f"GradiometerSamples.mounting: expected {params.mounting!r} (sensors.gradiometer.mounting), got {ideal.mounting!r}")
    n = len(ideal)
    dt_s = sample_interval_s(ideal.t_s, params.rate_hz, "GradiometerSamples")
    y_ideal = float_outputs(ideal.G_m)
    y_e = float_outputs(
        ideal.G_m,
        theta_rad=np.asarray(params.theta_arcsec) * units.ARCSEC,
        psi_rad=np.asarray(params.psi_arcsec) * units.ARCSEC,
        xi_rad=np.asarray(params.xi_arcsec) * units.ARCSEC,
    )
    white = white_noise(rng, n, np.asarray(params.noise_E_per_sqrt_Hz) * units.EOTVOS, dt_s, shape=(6,))
    gm = gauss_markov(rng, n, np.asarray(params.gm_sigma_E) * units.EOTVOS, params.gm_tau_s, dt_s, shape=(6,))
    bias = np.asarray(params.bias_E) * units.EOTVOS + gm
    y = (1.0 + np.asarray(params.scale_factor_ppm) * units.PPM) * y_e + bias + white
    trace = laplace_trace(ideal, params.medium_density_kg_per_m3, omega_im_m)
    samples = GradiometerSamples(
        t_s=ideal.t_s,
        G_m=tensor_from_float_outputs(y, trace),
        mounting=ideal.mounting,
        C_bm=ideal.C_bm,
        C_im=ideal.C_im,
    )
    errors = GradiometerErrors(ideal.t_s, y_ideal, y, bias, white, trace, closure(y))
    return samples, errors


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
    return np.ascontiguousarray(np.stack([Q[:, :, i, j] for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2))]))
