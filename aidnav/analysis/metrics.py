"""Navigation errors against a reference trajectory and their summary statistics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aidnav import frames
from aidnav.errors import DataError
from aidnav.records import Trajectory


@dataclass(frozen=True, eq=False)
class NavErrors:
    """Estimate minus reference at common epochs.

    Attributes
    ----------
    t_s : (n,) epochs [s]
    dr_n_m : (n, 3) position error in the reference's local NED frame [m]
    dv_n_mps : (n, 3) velocity error in local NED [m/s]
    dh_m : (n,) ellipsoidal height error [m] (estimate minus reference)
    psi_n_rad : (n, 3) or None
        Attitude error, rotation vector of ``C_nb_est C_nb_ref^T`` in NED [rad]; None against
        a track without attitude (:func:`track_errors`).
    """

    t_s: np.ndarray
    dr_n_m: np.ndarray
    dv_n_mps: np.ndarray
    dh_m: np.ndarray
    psi_n_rad: np.ndarray | None


def _ned_errors(r_est_e, v_est_e, r_ref_e, v_ref_e) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Position and velocity errors in the reference's NED frame, the height error, and ``C_ne`` there."""
    lat, lon, h_ref = frames.ecef_to_geodetic(r_ref_e)
    C_ne = np.swapaxes(frames.C_en(lat, lon), 1, 2)
    _, _, h_est = frames.ecef_to_geodetic(r_est_e)
    dr_n = np.einsum("nij,nj->ni", C_ne, r_est_e - r_ref_e)
    dv_n = np.einsum("nij,nj->ni", C_ne, v_est_e - v_ref_e)
    return dr_n, dv_n, h_est - h_ref, C_ne


def track_errors(t_s, r_est_e, v_est_e, r_ref_e, v_ref_e) -> NavErrors:
    """Errors of estimated positions and velocities (n, 3) [m, m/s], ECEF, against a
    reference track without attitude (a GNSS track) at the same epochs ``t_s``."""
    dr_n, dv_n, dh, _ = _ned_errors(r_est_e, v_est_e, r_ref_e, v_ref_e)
    return NavErrors(np.asarray(t_s, dtype=float), dr_n, dv_n, dh, None)


def nav_errors(estimate: Trajectory, reference: Trajectory) -> NavErrors:
    """Errors of ``estimate`` against ``reference`` sampled at the same epochs.

    Raises
    ------
    DataError
        The two trajectories are not sampled at the same epochs.
    """
    if len(estimate) != len(reference) or not np.allclose(estimate.t_s, reference.t_s, rtol=0.0, atol=1e-9):
        raise DataError(
            f"nav_errors: expected the reference at the estimate's {len(estimate)} epochs, got {len(reference)} epochs"
        )
    dr_n, dv_n, dh, C_ne = _ned_errors(estimate.r_e, estimate.v_e, reference.r_e, reference.v_e)
    dC_e = estimate.C_eb @ np.swapaxes(reference.C_eb, 1, 2)
    psi_n = np.einsum("nij,nj->ni", C_ne, frames.dcm_to_rotvec(dC_e))
    return NavErrors(reference.t_s, dr_n, dv_n, dh, psi_n)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def error_summary(err: NavErrors) -> dict[str, float]:
    """The ``summary.json`` error figures of one run.

    Returns
    -------
    dict
        ``pos_*`` from the 3-D position error, ``hpos_*`` from its horizontal (north, east) part,
        ``h_*`` from the ellipsoidal height error; ``_rms`` over all epochs, ``_max`` of the
        magnitude, ``_final`` at the last epoch [m].
    """
    pos = np.linalg.norm(err.dr_n_m, axis=1)
    hpos = np.linalg.norm(err.dr_n_m[:, :2], axis=1)
    h = np.abs(err.dh_m)
    return {
        "pos_rms_m": _rms(pos),
        "pos_max_m": float(pos.max()),
        "pos_final_m": float(pos[-1]),
        "hpos_rms_m": _rms(hpos),
        "hpos_max_m": float(hpos.max()),
        "h_rms_m": _rms(h),
        "h_max_m": float(h.max()),
    }
