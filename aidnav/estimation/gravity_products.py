"""Gravity products along the track: the gravity disturbance and the deflections of the vertical.

An estimator that estimates the gravitation along its track (the factor-graph smoother in
gradiometer mode, an EKF or its RTS pass with a ``gravity`` block) gives the anomalous
gravitation ``gamma_est - gamma_normal(r_est)`` at its estimated points ``r_est``, read with the
sign conventions of :func:`aidnav.gravity.disturbance`; its covariance gives their sigmas.

The EKF's estimate (:func:`filter_gravity_products`; signs of :mod:`aidnav.estimation.states`):

* gradiometer gravity: ``gamma_est = gamma_hat - x_g`` estimates the gravitation at the
  true position and ``r_est = r_hat - dr_hat`` that position, so the error of the anomaly at
  ``r_est`` is ``e_g - Gamma_normal e_r`` (``e = x - x_hat``; the anomaly's own gradient, tens
  of E against 3000 E, neglected), of covariance ``A P A^T`` with ``A = [-Gamma_normal, I]`` on
  ``(dr, x_g)``;
* normal gravity: the block is the anomaly, ``x_g = -dg(r)``, so the anomaly estimate is
  ``-x_g_hat`` and its error covariance the block's (the anomaly's change over the position
  error neglected likewise).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aidnav import frames
from aidnav.gravity import NormalField
from aidnav.gravity.field import gravity


@dataclass(frozen=True, eq=False)
class GravityProducts:
    """Gravity disturbance and deflections of the vertical along the track, with their sigmas.

    One value per estimator epoch (a smoother's node interval, at its estimated midpoint; a
    filter's node): the along-track resolution is their spacing (``spacing_m``, 250 m at
    250 m/s and 1 s). The sigmas are of the anomalous gravitation at the estimated point, so
    they include the error of the location through the normal gradient.

    Attributes
    ----------
    t_s : (m,) times [s]; r_e : (m, 3) estimated points [m], ECEF
    xi_rad, eta_rad : (m,) north and east deflections [rad]; dg_mps2 : (m,) disturbance, positive down [m/s^2]
    sigma_xi_rad, sigma_eta_rad, sigma_dg_mps2 : (m,) their sigmas (None without a covariance)
    spacing_m : float
        Median along-track distance between the values [m].
    """

    t_s: np.ndarray
    r_e: np.ndarray
    xi_rad: np.ndarray
    eta_rad: np.ndarray
    dg_mps2: np.ndarray
    sigma_xi_rad: np.ndarray | None
    sigma_eta_rad: np.ndarray | None
    sigma_dg_mps2: np.ndarray | None
    spacing_m: float


def anomaly_products(t_s, r_e, gamma_e, P_anomaly_n_mps2=None) -> GravityProducts:
    """The products of estimated gravitations ``gamma_e`` (m, 3) [m/s^2, ECEF] at the estimated
    points ``r_e`` (m, 3) [m, ECEF], with the covariance ``P_anomaly_n_mps2`` (m, 3, 3) [m^2/s^4,
    NED] of the anomalous gravitation there, if given."""
    r = np.asarray(r_e, dtype=float)
    normal = NormalField()
    d_n = np.einsum("nji,nj->ni", frames.C_en_at(r), np.asarray(gamma_e) - normal.gravitation(r))
    g = np.linalg.norm(gravity(normal, r), axis=1)
    spacing = float(np.median(np.linalg.norm(np.diff(r, axis=0), axis=1))) if len(r) > 1 else 0.0
    if P_anomaly_n_mps2 is None:
        return GravityProducts(t_s, r, -d_n[:, 0] / g, -d_n[:, 1] / g, d_n[:, 2], None, None, None, spacing)
    s = np.sqrt(np.maximum(np.einsum("nii->ni", P_anomaly_n_mps2), 0.0))
    return GravityProducts(t_s, r, -d_n[:, 0] / g, -d_n[:, 1] / g, d_n[:, 2], s[:, 0] / g, s[:, 1] / g, s[:, 2], spacing)


def filter_gravity_products(result) -> GravityProducts | None:
    """The products of an EKF or RTS result (:class:`aidnav.estimation.ekf.EkfResult`) at its
    nodes, with their sigmas; ``None`` without a ``gravity`` block (module docstring)."""
    if result.P_gravity is None:
        return None
    r = result.trajectory.r_e
    x_g = result.estimate[:, [result.labels.index(f"gravity.{c}") for c in "xyz"]]
    P = result.P_gravity
    if result.gamma_e is None:  # normal gravity: the block is minus the anomaly
        gamma, P_e = NormalField().gravitation(r) - x_g, P[:, 3:, 3:]
    else:
        A = np.concatenate([-NormalField().gradient(r), np.broadcast_to(np.eye(3), (len(r), 3, 3))], axis=2)
        gamma, P_e = result.gamma_e - x_g, A @ P @ np.swapaxes(A, 1, 2)
    C_en = frames.C_en_at(r)
    return anomaly_products(result.trajectory.t_s, r, gamma, np.swapaxes(C_en, 1, 2) @ P_e @ C_en)
