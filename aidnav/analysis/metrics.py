"""Navigation errors against a reference trajectory and their summary statistics.

The errors are given in two local-level frames of the reference: NED (``*_n_*``), whose
north and east swap within seconds near a pole, and a pole-safe wander-azimuth frame
(``*_w_*``, :func:`wander_frames`): z down along the ellipsoid normal, x north at the first
epoch and then carried along the track without rotation about the vertical. Its azimuth
from north, the wander angle, is kept with the errors, so ``dr_n = R_z(wander) dr_w``
wherever north is defined. Norms and down components are the same in both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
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
    dr_w_m, dv_w_mps, psi_w_rad : (n, 3) or None
        The same errors in the reference's wander-azimuth frame (:func:`wander_frames`).
    wander_rad : (n,) or None
        Azimuth of the wander frame's x axis, clockwise from north [rad].
    wander_end : (down_e, x_e) or None
        The ellipsoid normal and the wander frame's x axis at the last epoch (ECEF): where the
        wander frame of the track's next part goes on from (``wander_start``).
    """

    t_s: np.ndarray
    dr_n_m: np.ndarray
    dv_n_mps: np.ndarray
    dh_m: np.ndarray
    psi_n_rad: np.ndarray | None
    dr_w_m: np.ndarray | None = None
    dv_w_mps: np.ndarray | None = None
    psi_w_rad: np.ndarray | None = None
    wander_rad: np.ndarray | None = None
    wander_end: tuple | None = None


@numba.njit(cache=True)
def _transport(x0, down):
    """Carry the unit vector ``x0`` (normal to ``down[0]``) along the normals ``down`` (n, 3),
    each step by the smallest rotation taking one normal to the next."""
    n = down.shape[0]
    x = np.empty((n, 3))
    x[0] = x0
    for k in range(1, n):
        a, b = down[k - 1], down[k]
        c = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]  # cos of the step angle
        axb = np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])
        v = x[k - 1]
        # Rodrigues about a x b: v cos + (k x v) sin + k (k.v)(1 - cos), with k sin = a x b
        kxv = np.array([axb[1] * v[2] - axb[2] * v[1], axb[2] * v[0] - axb[0] * v[2], axb[0] * v[1] - axb[1] * v[0]])
        kv = axb[0] * v[0] + axb[1] * v[1] + axb[2] * v[2]
        w = c * v + kxv + axb * kv / (1.0 + c)
        w -= (w[0] * b[0] + w[1] * b[1] + w[2] * b[2]) * b  # stay exactly in the tangent plane
        x[k] = w / np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    return x


def wander_frames(r_e, start: tuple | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Pole-safe local-level frames along a track: ``C_ew`` and the wander angle.

    Parameters
    ----------
    r_e : (n, 3) array_like
        ECEF positions of the track, in time order [m].
    start : (down_e, x_e), optional
        The normal and the x axis at the epoch before the first (the ``wander_end`` of the
        track's previous part): the frame goes on from there, as over the whole track.

    Returns
    -------
    C_ew : (n, 3, 3) ndarray
        Wander-to-ECEF rotations: z down along the ellipsoid normal, x north at the first
        epoch, then carried from epoch to epoch by the smallest rotation that takes one
        normal to the next (no rotation about the vertical).
    wander_rad : (n,) ndarray
        Azimuth of x clockwise from north [rad] (arbitrary exactly at a pole).
    """
    C_en = frames.C_en_at(np.atleast_2d(np.asarray(r_e, dtype=float)))
    down = np.ascontiguousarray(C_en[:, :, 2])
    if start is None:
        x = _transport(np.ascontiguousarray(C_en[0, :, 0]), down)
    else:
        x = _transport(np.asarray(start[1], dtype=float), np.vstack([start[0], down]))[1:]
    C_ew = np.stack([x, np.cross(down, x), down], axis=-1)
    wander = np.arctan2(np.einsum("ni,ni->n", x, C_en[:, :, 1]), np.einsum("ni,ni->n", x, C_en[:, :, 0]))
    return C_ew, wander


def _ned_errors(r_est_e, v_est_e, r_ref_e, v_ref_e) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Position and velocity errors in the reference's NED frame, the height error, and ``C_ne`` there."""
    lat, lon, h_ref = frames.ecef_to_geodetic(r_ref_e)
    C_ne = np.swapaxes(frames.C_en(lat, lon), 1, 2)
    _, _, h_est = frames.ecef_to_geodetic(r_est_e)
    dr_n = np.einsum("nij,nj->ni", C_ne, r_est_e - r_ref_e)
    dv_n = np.einsum("nij,nj->ni", C_ne, v_est_e - v_ref_e)
    return dr_n, dv_n, h_est - h_ref, C_ne


def _errors(t_s, r_est_e, v_est_e, r_ref_e, v_ref_e, psi_e=None, wander_start=None) -> NavErrors:
    """Errors in NED and in the wander frame (going on from ``wander_start``); ``psi_e`` the ECEF attitude error rotation vector."""
    dr_n, dv_n, dh, C_ne = _ned_errors(r_est_e, v_est_e, r_ref_e, v_ref_e)
    C_ew, wander = wander_frames(r_ref_e, wander_start)
    to_w = lambda x_e: np.einsum("nji,nj->ni", C_ew, x_e)  # noqa: E731
    psi = (None, None) if psi_e is None else (np.einsum("nij,nj->ni", C_ne, psi_e), to_w(psi_e))
    return NavErrors(
        np.asarray(t_s, dtype=float), dr_n, dv_n, dh, psi[0],
        to_w(r_est_e - r_ref_e), to_w(v_est_e - v_ref_e), psi[1], wander, (C_ew[-1, :, 2].copy(), C_ew[-1, :, 0].copy()),
    )  # fmt: skip


def track_errors(t_s, r_est_e, v_est_e, r_ref_e, v_ref_e, wander_start=None) -> NavErrors:
    """Errors of estimated positions and velocities (n, 3) [m, m/s], ECEF, against a
    reference track without attitude (a GNSS track) at the same epochs ``t_s``; the wander
    frame goes on from ``wander_start`` (:func:`wander_frames`)."""
    return _errors(t_s, r_est_e, v_est_e, r_ref_e, v_ref_e, wander_start=wander_start)


def nav_errors(estimate: Trajectory, reference: Trajectory, wander_start=None) -> NavErrors:
    """Errors of ``estimate`` against ``reference`` sampled at the same epochs (the wander
    frame going on from ``wander_start``, :func:`wander_frames`).

    Raises
    ------
    DataError
        The two trajectories are not sampled at the same epochs.
    """
    if len(estimate) != len(reference) or not np.allclose(estimate.t_s, reference.t_s, rtol=0.0, atol=1e-9):
        raise DataError(
            f"nav_errors: expected the reference at the estimate's {len(estimate)} epochs, got {len(reference)} epochs"
        )
    dC_e = estimate.C_eb @ np.swapaxes(reference.C_eb, 1, 2)
    return _errors(reference.t_s, estimate.r_e, estimate.v_e, reference.r_e, reference.v_e, frames.dcm_to_rotvec(dC_e), wander_start)


@dataclass(frozen=True)
class ErrorMoments:
    """What the summary error figures are made of, for consecutive parts of a run to be added
    (``a + b``): per magnitude (``pos``, ``hpos``, ``h``) the sum of squares, the maximum and
    the last value, and the number of epochs."""

    n: int
    sum_sq: dict
    max: dict
    final: dict

    @classmethod
    def of(cls, err: NavErrors) -> ErrorMoments:
        mags = {"pos": np.linalg.norm(err.dr_n_m, axis=1), "hpos": np.linalg.norm(err.dr_n_m[:, :2], axis=1), "h": np.abs(err.dh_m)}
        return cls(
            len(err.t_s), {k: float(np.sum(np.square(x))) for k, x in mags.items()},
            {k: float(x.max()) for k, x in mags.items()}, {k: float(x[-1]) for k, x in mags.items()},
        )  # fmt: skip

    def __add__(self, later: ErrorMoments) -> ErrorMoments:
        return ErrorMoments(
            self.n + later.n, {k: v + later.sum_sq[k] for k, v in self.sum_sq.items()},
            {k: max(v, later.max[k]) for k, v in self.max.items()}, later.final,
        )  # fmt: skip

    def summary(self) -> dict[str, float]:
        """The figures of :func:`error_summary`."""
        rms = {k: float(np.sqrt(v / self.n)) for k, v in self.sum_sq.items()}
        return {
            "pos_rms_m": rms["pos"], "pos_max_m": self.max["pos"], "pos_final_m": self.final["pos"],
            "hpos_rms_m": rms["hpos"], "hpos_max_m": self.max["hpos"], "h_rms_m": rms["h"], "h_max_m": self.max["h"],
        }  # fmt: skip


def error_summary(err: NavErrors) -> dict[str, float]:
    """The ``summary.json`` error figures of one run.

    Returns
    -------
    dict
        ``pos_*`` from the 3-D position error, ``hpos_*`` from its horizontal (north, east) part,
        ``h_*`` from the ellipsoidal height error; ``_rms`` over all epochs, ``_max`` of the
        magnitude, ``_final`` at the last epoch [m].
    """
    return ErrorMoments.of(err).summary()
