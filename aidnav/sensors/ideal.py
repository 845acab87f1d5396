"""Ideal (error-free) sensor outputs computed from truth kinematics and a gravity field.

The field is any object with ``gravitation(r_e) -> (n, 3)`` [m/s^2] and
``gradient(r_e) -> (n, 3, 3)`` [1/s^2], both in ECEF (for example the fields of
:mod:`aidnav.gravity`). Times ``t_s`` of the motion are seconds after the epoch at which
ECI and ECEF coincide (:func:`aidnav.frames.C_ie`).
"""

from __future__ import annotations

from typing import Literal, Protocol

import numpy as np

from aidnav import earth, frames
from aidnav.errors import DataError, field_error
from aidnav.records import BaroSamples, GradiometerSamples, ImuSamples, Motion


class FieldLike(Protocol):
    """Structural type of a gravitation field in ECEF."""

    def gravitation(self, r_e: np.ndarray) -> np.ndarray: ...

    def gradient(self, r_e: np.ndarray) -> np.ndarray: ...


def _evaluate(field: FieldLike, method: str, r_e: np.ndarray, tail: tuple[int, ...]) -> np.ndarray:
    out = np.asarray(getattr(field, method)(r_e), dtype=float)
    if out.shape != (r_e.shape[0], *tail):
        raise DataError(f"field.{method}: expected shape {(r_e.shape[0], *tail)}, got {out.shape}")
    if not np.isfinite(out).all():
        raise DataError(f"field.{method}: expected finite values, got a non-finite sample at index {int(np.argmax(~np.isfinite(out.reshape(out.shape[0], -1)).all(axis=1)))}")
    return out


def _rotation(C, name: str) -> np.ndarray:
    C = np.asarray(C, dtype=float)
    if C.shape != (3, 3) or not np.allclose(C @ C.T, np.eye(3), atol=1e-9) or np.linalg.det(C) <= 0.0:
        raise field_error(name, "a proper 3x3 rotation matrix", C.tolist())
    return C


def ideal_imu(motion: Motion, field: FieldLike) -> ImuSamples:
    """Error-free strapdown IMU output.

    ``f_b = C_be (a_e + 2 Omega_ie v_e + Omega_ie Omega_ie r_e - gamma(r_e))`` (the
    report's eq. 2.11 in ECEF with constant Earth rate) and
    ``omega_ib_b = omega_eb_b + C_be omega_ie_e``.

    Parameters
    ----------
    motion : Motion
        Truth kinematics.
    field : FieldLike
        Gravitation field (mass attraction, not plumb-line gravity).

    Returns
    -------
    ImuSamples
        Specific force [m/s^2] and inertial angular rate [rad/s] in body axes at ``motion.t_s``.
    """
    w = earth.OMEGA_IE_E
    gamma_e = _evaluate(field, "gravitation", motion.r_e, (3,))
    f_e = motion.a_e + 2.0 * np.cross(w, motion.v_e) + np.cross(w, np.cross(w, motion.r_e)) - gamma_e
    return ImuSamples(
        t_s=motion.t_s,
        f_b=np.einsum("nji,nj->ni", motion.C_eb, f_e),
        omega_ib_b=motion.omega_eb_b + np.einsum("nji,j->ni", motion.C_eb, w),
    )


def ideal_gradients(
    motion: Motion,
    field: FieldLike,
    mounting: Literal["body", "stabilised"] = "body",
    C_bm: np.ndarray | None = None,
    C_im: np.ndarray | None = None,
) -> GradiometerSamples:
    """Error-free gravity-gradiometer output, the sensed tensor in instrument axes m.

    ``G_m = C_me Gamma_e C_em - (dOmega_im/dt + Omega_im Omega_im)``, where ``Omega_im``
    is the skew matrix of ``omega_im_m`` (``dC_im/dt = C_im Omega_im``). It is the
    negative gradient of the specific force sensed across the instrument:
    two proof masses at ``+-d`` (m axes) read ``f_m(+d) - f_m(-d) = -2 G_m d``.

    Relation to the report (section 4): its ``Omega_jk = A_ik dA_ij/dt`` with ``X = A x``
    (moving to inertial, our ``A = C_im``) is the transpose of ours, i.e.
    ``Omega_report = -Omega_im``; so its ``Omega_ik Omega_jk`` (that is
    ``Omega_report Omega_report^T``) is ``-Omega_im Omega_im`` and its ``dOmega_ij/dt`` is
    ``-dOmega_im/dt``. Its eq. 4.8, ``V_ij = dA_i/dx_j - (dOmega_ij/dt + Omega_ik Omega_jk)``,
    therefore reads ``Gamma_m = dA_m/dx + dOmega_im/dt + Omega_im Omega_im`` in our
    symbols, with the sensed gradient ``dA/dx = G_m``: the same equation as above.

    Parameters
    ----------
    motion : Motion
        Truth kinematics; ``t_s`` counts from the epoch where ECI and ECEF coincide.
    field : FieldLike
        Gravitation field.
    mounting : {"body", "stabilised"}
        ``"body"``: the unit is fixed to the body, ``C_em = C_eb C_bm``,
        ``omega_im_m = C_mb omega_ib_b`` and
        ``d omega_im_m/dt = C_mb (d omega_eb_b/dt - omega_eb_b x C_be omega_ie_e)``.
        ``"stabilised"``: the unit is held fixed in ECI, ``C_em(t) = C_ie(t)^T C_im``, and
        senses no rotation terms.
    C_bm : (3, 3) array_like, optional
        Instrument-to-body rotation (identity by default), for ``"body"``.
    C_im : (3, 3) array_like, optional
        Instrument-to-ECI rotation (identity by default), for ``"stabilised"``.

    Returns
    -------
    GradiometerSamples
        ``G_m`` [1/s^2] at ``motion.t_s``.
    """
    C_bm = _rotation(np.eye(3) if C_bm is None else C_bm, "C_bm")
    C_im = _rotation(np.eye(3) if C_im is None else C_im, "C_im")
    Gamma_e = _evaluate(field, "gradient", motion.r_e, (3, 3))
    if mounting == "body":
        C_em = motion.C_eb @ C_bm
        omega_ie_b = np.einsum("nji,j->ni", motion.C_eb, earth.OMEGA_IE_E)
        omega_ib_b = motion.omega_eb_b + omega_ie_b
        omega_dot_ib_b = motion.omega_dot_eb_b - np.cross(motion.omega_eb_b, omega_ie_b)
        W = frames.skew(omega_ib_b @ C_bm)  # rows: C_mb omega_ib_b
        W_dot = frames.skew(omega_dot_ib_b @ C_bm)
        rotation_m = W_dot + W @ W
    elif mounting == "stabilised":
        C_em = np.swapaxes(frames.C_ie(motion.t_s), 1, 2) @ C_im
        rotation_m = 0.0
    else:
        raise field_error("mounting", "'body' or 'stabilised'", mounting)
    G_m = np.swapaxes(C_em, 1, 2) @ Gamma_e @ C_em - rotation_m
    return GradiometerSamples(t_s=motion.t_s, G_m=G_m, mounting=mounting, C_bm=C_bm, C_im=C_im)


def ideal_baro(motion: Motion) -> BaroSamples:
    """Error-free barometric altimeter: the ellipsoidal height of ``motion.r_e``.

    Parameters
    ----------
    motion : Motion

    Returns
    -------
    BaroSamples
        ``h_m`` [m] above the WGS84 ellipsoid at ``motion.t_s``.
    """
    return BaroSamples(t_s=motion.t_s, h_m=frames.ecef_to_geodetic(motion.r_e)[2])
