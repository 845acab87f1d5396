"""Scoring of an estimate: its errors against what the run is scored against (the truth of a
simulation, or the reference track of recorded data), the NEES, the NED sigmas, and the arrays
and summary figures of a bundle, decimated to ``output.decimate_hz``.

``data`` is the run's :class:`aidnav.pipeline.SensorData` (``recorded``, ``truth_at_imu``,
``reference``); ``cfg`` its scenario (``output.decimate_hz``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aidnav import frames
from aidnav.analysis.consistency import nees
from aidnav.analysis.metrics import ErrorMoments, NavErrors, nav_errors, track_errors
from aidnav.estimation.aids import AID_CODES
from aidnav.estimation.ekf import EkfResult
from aidnav.records import Trajectory


def decimation_step(rate_hz: float, t_s: np.ndarray) -> int:
    """The sample step that keeps about ``rate_hz`` samples per second of the times ``t_s`` (their median interval)."""
    return max(1, int(round(1.0 / (rate_hz * np.median(np.diff(t_s)))))) if len(t_s) > 1 else 1


def decimate(n: int, rate_hz: float, t_s: np.ndarray) -> np.ndarray:
    """Indices of about ``rate_hz`` samples per second, always including the last one."""
    step = decimation_step(rate_hz, t_s) if n > 1 else 1
    idx = np.arange(0, n, step)
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)


MAX_REPORTED_REJECTIONS = 100
"""Rejected measurements listed one by one in ``summary.json`` (all are in the arrays)."""


@dataclass(frozen=True)
class Scored:
    """Errors of an estimate at its nodes against what the run is scored against.

    Attributes
    ----------
    sel : (m,) int
        The nodes the reference covers (all of them against the truth).
    err : NavErrors
        Errors at those nodes; against a reference track ``psi_n_rad`` is None (it has no attitude).
    e_nav : (m, d) ndarray
        ECEF error vector for the NEES: ``(dr, dv, psi)`` against the truth (d = 9), ``dr``
        against a reference track (d = 3: a GNSS track's velocities are smoothed and lag).
    """

    sel: np.ndarray
    err: NavErrors
    e_nav: np.ndarray


def score(data, est: Trajectory, k: np.ndarray, wander_start=None) -> Scored | None:
    """Errors of the estimate ``est`` at the IMU samples ``k`` (None without truth or reference),
    the wander frame going on from ``wander_start`` (a previous part's ``wander_end``).

    Against a reference track the estimated point is carried to the reference point,
    ``r_hat + C_hat_eb l_b`` (the track's lever arm ``l_b``).
    """
    if not data.recorded:
        ref_n = data.truth_at_imu.take(k)
        err = nav_errors(est, ref_n, wander_start)
        psi_e = -frames.dcm_to_rotvec(est.C_eb @ np.swapaxes(ref_n.C_eb, 1, 2))
        return Scored(np.arange(len(k)), err, np.hstack([est.r_e - ref_n.r_e, est.v_e - ref_n.v_e, psi_e]))
    ref = data.reference
    if ref is None:
        return None
    j = np.clip(np.searchsorted(ref.k, k), 0, len(ref.k) - 1)
    sel = np.flatnonzero(ref.k[j] == k)
    j = j[sel]
    r_point_e = est.r_e[sel] + est.C_eb[sel] @ ref.lever_arm_b_m
    err = track_errors(ref.t_s[j], r_point_e, est.v_e[sel], ref.r_e[j], ref.v_e[j], wander_start)
    return Scored(sel, err, r_point_e - ref.r_e[j])


def trajectory_arrays(est: Trajectory, err, idx: np.ndarray) -> dict[str, np.ndarray]:
    """The saved arrays every estimator shares: the estimate and (with ``err``) its errors at the indices ``idx``."""
    out = dict(t_s=est.t_s[idx], r_e=est.r_e[idx], v_e=est.v_e[idx], C_eb=est.C_eb[idx])
    if err is not None:
        out.update(dr_n_m=err.dr_n_m[idx], dv_n_mps=err.dv_n_mps[idx], dh_m=err.dh_m[idx])
        out.update(dr_w_m=err.dr_w_m[idx], dv_w_mps=err.dv_w_mps[idx], wander_rad=err.wander_rad[idx])  # pole-safe frame
        if err.psi_n_rad is not None:
            out.update(psi_n_rad=err.psi_n_rad[idx], psi_w_rad=err.psi_w_rad[idx])
    return out


def sigma_summary(sigma_r_n_m: np.ndarray) -> dict[str, float]:
    """Summary figures of the position sigmas [m]: the largest horizontal and vertical ones."""
    return {
        "sigma_hpos_max_m": float(np.hypot(sigma_r_n_m[:, 0], sigma_r_n_m[:, 1]).max()),
        "sigma_h_max_m": float(sigma_r_n_m[:, 2].max()),
    }


def scored_nodes(data, est: Trajectory, k: np.ndarray, wander_start=None) -> tuple[Scored | None, np.ndarray]:
    """:func:`score` and the nodes kept in the arrays: those the reference covers (all without one)."""
    sc = score(data, est, k, wander_start)
    return sc, (sc.sel if sc is not None else np.arange(len(est)))


def sigma_ned(C_en: np.ndarray, P_e: np.ndarray) -> np.ndarray:
    """Square roots of the NED diagonal of ECEF covariances ``P_e`` (N, 3, 3) at ``C_en`` (N, 3, 3)."""
    P_n = np.swapaxes(C_en, 1, 2) @ P_e @ C_en
    return np.sqrt(np.maximum(np.einsum("nii->ni", P_n), 0.0))


class FilterScore:
    """Arrays and summary figures of a filter or RTS result (:class:`aidnav.estimation.ekf.EkfResult`),
    built part by part as the filter hands its nodes on (the whole result is one part).

    Sigmas and the NIS of every measurement; errors and the NEES (:func:`score`: of the nine
    navigation states against the truth, of the position against a reference track)
    when the run has either. The arrays keep the nodes at ``output.decimate_hz``
    (:func:`decimate` over the whole run, its step set by the first part's node times); the
    summary figures are over every node. Without ``innovation_arrays`` the innovations stay
    out of the arrays (an RTS result: they are its filter's, saved with the filter).
    """

    def __init__(self, cfg, data, innovation_arrays: bool = True):
        self.cfg, self.data, self.innovation_arrays = cfg, data, innovation_arrays
        self.step = None
        self.seen = 0  # scored nodes so far
        self.rows: list[dict] = []  # the kept rows of each part
        self.last: dict | None = None  # the last scored node (always kept)
        self.errors: ErrorMoments | None = None
        self.nees_sum, self.sigma_max = 0.0, {"hpos": -np.inf, "h": -np.inf}
        self.innovations, self.labels, self.aids, self.nees_dof = [], (), (), 0
        self.wander = None  # where the wander frame goes on from (the last part's end)

    def add(self, res) -> FilterScore:
        """Score one part (consecutive nodes and their measurements)."""
        self.innovations.append(res.innovations)
        self.labels, self.aids = res.labels, res.aids
        sc, keep = scored_nodes(self.data, res.trajectory, res.k, self.wander)
        if not len(keep):
            return self
        if sc is not None:
            self.wander = sc.err.wander_end
        est, P_nav = res.trajectory.take(keep), res.P_nav[keep]
        C_en = frames.C_en_at(est.r_e)
        sig_r, sig_v, sig_psi = (sigma_ned(C_en, P_nav[:, b, b]) for b in (slice(0, 3), slice(3, 6), slice(6, 9)))
        if self.step is None:
            self.step = decimation_step(self.cfg.output.decimate_hz, est.t_s)
        rows = dict(
            **trajectory_arrays(est, sc.err if sc is not None else None, slice(None)),
            sigma_r_n_m=sig_r, sigma_h_m=sig_r[:, 2], sigma_v_n_mps=sig_v, sigma_psi_n_rad=sig_psi,
            x_hat=res.estimate[keep], sigma_x=res.sigma[keep],
        )  # fmt: skip
        sigma_max = sigma_summary(sig_r)
        self.sigma_max = {k: max(v, sigma_max[f"sigma_{k}_max_m"]) for k, v in self.sigma_max.items()}
        if sc is not None:
            d = sc.e_nav.shape[1]
            rows["nees"] = nees(sc.e_nav, P_nav[:, :d, :d])
            self.nees_dof, self.nees_sum = d, self.nees_sum + float(np.sum(rows["nees"]))
            moments = ErrorMoments.of(sc.err)
            self.errors = moments if self.errors is None else self.errors + moments
        sel = np.flatnonzero((self.seen + np.arange(len(est))) % self.step == 0)
        self.rows.append({name: a[sel] for name, a in rows.items()})
        self.last = None if (self.seen + len(est) - 1) % self.step == 0 else {name: a[-1:] for name, a in rows.items()}
        self.seen += len(est)
        return self

    def finish(self, wall_s: float) -> tuple[dict, dict]:
        """The arrays and summary figures of the whole run."""
        parts = self.rows + ([self.last] if self.last is not None else [])
        arrays = {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
        inn = EkfResult.joined_innovations(self.innovations)
        if self.innovation_arrays:
            arrays.update(
                innov_t_s=inn.t_s, innov_aid=inn.aid, innov_dim=inn.dim, innovation=inn.innovation,
                innov_sigma=inn.sigma, nis=inn.nis, nis_threshold=inn.threshold, accepted=inn.accepted,
            )  # fmt: skip
        figures = {"wall_s": wall_s, "sigma_hpos_max_m": self.sigma_max["hpos"], "sigma_h_max_m": self.sigma_max["h"]}
        if self.errors is not None:
            figures.update(self.errors.summary(), nees_mean=self.nees_sum / self.seen, nees_dof=self.nees_dof)
        names = {code: kind for kind, code in AID_CODES.items()}
        rejected = np.flatnonzero(~inn.accepted)
        figures |= {
            "nis_mean": float(inn.nis.mean()) if len(inn.nis) else 0.0,
            "measurements": {kind: int(np.sum(inn.aid == AID_CODES[kind])) for kind in self.aids},
            "rejected": {kind: int(np.sum(~inn.accepted & (inn.aid == AID_CODES[kind]))) for kind in self.aids},
            "reopened": {kind: int(np.sum(inn.reopened & (inn.aid == AID_CODES[kind]))) for kind in self.aids},
            "rejected_list": [
                {"t_s": float(inn.t_s[j]), "aid": names[int(inn.aid[j])], "nis": float(inn.nis[j]), "threshold": float(inn.threshold[j])}
                for j in rejected[:MAX_REPORTED_REJECTIONS]
            ],
            "states": list(self.labels),
        }
        return arrays, figures


def score_filter(res, cfg, data, wall_s: float, innovation_arrays: bool = True) -> tuple[dict, dict]:
    """Arrays and summary figures of a whole filter or RTS result (:class:`FilterScore` of one part)."""
    return FilterScore(cfg, data, innovation_arrays).add(res).finish(wall_s)
