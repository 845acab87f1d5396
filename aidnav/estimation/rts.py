r"""Rauch-Tung-Striebel fixed-interval smoother on the output of the closed-loop EKF.

:func:`rts_backward` is the backward pass of a linear-Gaussian sequence given its filtered
and one-step predicted moments; :func:`rts_smooth` applies it to the
:class:`~aidnav.estimation.ekf.SmoothingRecord` of :func:`~aidnav.estimation.ekf.run_ekf`
(``store_smoothing=True``) and returns an :class:`~aidnav.estimation.ekf.EkfResult` with
the same meaning as the filter's, so both are scored by the same code.

The closed loop as a linear system with a known input
-----------------------------------------------------
Let ``e_j`` be the true error state at node ``j`` (signs of :mod:`aidnav.estimation.states`)
relative to the nominal state *after* the node's updates and resets, the nominal behind
``EkfResult.trajectory[j]``. The INS carries that nominal to node ``j + 1``, where, to first
order in the error, the error relative to the propagated nominal is

.. math:: e^-_{j+1} = \Phi_j e_j + w_j, \qquad w_j \sim N(0, Q_{d,j}).

The resets at node ``j + 1`` move the total correction ``c_{j+1}``
(``SmoothingRecord.reset``) from the error state into the nominal state and the
compensation: ``r_hat -= c_r``, ``v_hat -= c_v``, ``b_hat += c_b``, ... so that
``e_{j+1} = e^-_{j+1} - c_{j+1}``, exactly for every additive block and to first order for
the attitude (``Exp(c_psi) Exp(-psi) = Exp(-(psi - c_psi)) + O(|psi| |c_psi|)``, the identity
reset Jacobian the filter uses for ``P``). ``c`` is a function of the measurements, hence
known once they are, and the sequence of post-reset errors is linear-Gaussian with a known
input,

.. math:: e_{j+1} = \Phi_j e_j - c_{j+1} + w_j,

observed by measurements linear in the error (the sequential updates of one node see the
error relative to the partly reset nominal: another known shift). The EKF is the Kalman
filter of this system: filtered ``x_j, P_j`` (``SmoothingRecord.x``, :meth:`~SmoothingRecord.stretch`), predicted
``x_bar_{j+1} = Phi_j x_j - c_{j+1}`` (``x_prior - reset``) and ``P_bar_{j+1} = Phi_j P_j
Phi_j^T + Q_{d,j}`` (:meth:`~SmoothingRecord.prior`); at a node without measurements ``x_bar = x``,
``P_bar = P``. A known input drops out of the RTS recursion except through ``x_bar``:

.. math::

    G_j = P_j \Phi_j^T \bar P_{j+1}^{-1}, \quad
    x^s_j = x_j + G_j (x^s_{j+1} - \bar x_{j+1}), \quad
    P^s_j = P_j + G_j (P^s_{j+1} - \bar P_{j+1}) G_j^T,

from ``x^s_{N-1} = x_{N-1}``, ``P^s_{N-1} = P_{N-1}``. ``x^s_j`` is the smoothed error
relative to the nominal of node ``j``: the smoothed trajectory is that nominal corrected by
its navigation part (``r_hat - dr^s``, ``v_hat - dv^s``, ``Exp(psi^s) C_hat``), the
sensor blocks are the node's compensation plus ``x^s_j``. The nominal is recovered from the
filter output (``C_hat = Exp(psi_j)^T C_filter``), so the smoother needs no INS state.
The smoother does not relinearise: it is exact for the filter's linearisation (the nominal
each ``Phi_j`` was evaluated on), whose neglected terms are second order in errors of
metres against the Earth radius and of microradians.

Memory
------
:func:`rts_smooth` runs the recursion stretch by stretch between the nodes whose covariance
the record keeps (:mod:`aidnav.estimation.smoothing_record`), the last stretch first; the
covariances inside a stretch are recomputed from the kept one exactly as the filter computed
them, so the smoothed result is that of the dense recursion (:func:`rts_backward`) while at
most one stretch (``CHECKPOINT_NODES`` nodes) is dense in memory.

Numerics
--------
The gain is formed as ``G^T = P_bar^-1 (Phi P)`` by a Cholesky solve on the correlation
form ``D^-1 P_bar D^-1`` (``D`` its standard deviations: the blocks span some fifteen
orders of magnitude in their units), never by an inverse; components of zero predicted
variance get zero gain (their rows of ``Phi P`` vanish) and a prior that is only
semi-definite (a Cholesky pivot below ``sqrt(n eps)``) falls back to the pseudo-inverse
(eigen-decomposition, relative cutoff ``n eps``). ``P^s`` is symmetrised at each step.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.blas import dtrsm
from threadpoolctl import threadpool_limits

from aidnav import frames
from aidnav.errors import DataError, EstimationError
from aidnav.estimation.ekf import EkfResult
from aidnav.records import Trajectory

_POS, _VEL, _ATT, _NAV = slice(0, 3), slice(3, 6), slice(6, 9), slice(0, 9)
"""Navigation blocks, first in every layout (:data:`aidnav.estimation.states.NAV_BLOCKS`)."""


def rts_backward(x_filt, P_filt, Phi, x_pred, P_pred, pred_nodes=None, *, cov_block: slice = slice(None)):
    """Rauch-Tung-Striebel backward pass of a linear-Gaussian sequence.

    For ``x_{j+1} = Phi_j x_j + u_j + w_j`` with a known input ``u_j`` and measurements
    at some nodes, given the filtered moments at every node and the one-step predictions
    (``Phi_j x_j + u_j``, ``Phi_j P_j Phi_j^T + Q_j``) at the nodes with measurements.

    Parameters
    ----------
    x_filt : (N, n) array_like
        Filtered means.
    P_filt : (N, n, n) array_like
        Filtered covariances.
    Phi : (N - 1, n, n) array_like
        Transition from node ``j`` to ``j + 1``.
    x_pred : (M, n) array_like
        Predicted means at the nodes ``pred_nodes``, in the coordinates of ``x_filt``
        at the same node (with the input).
    P_pred : (M, n, n) array_like
        Predicted covariances at the nodes ``pred_nodes``.
    pred_nodes : (M,) array_like of int, optional
        Strictly increasing node indices of the predictions (default: ``1 .. N - 1``, then
        ``M = N - 1``). At a node not listed the prediction is the filtered value (no
        measurement there); a prediction at node 0 is not used.
    cov_block : slice
        Rows and columns of the smoothed covariances to return (default: all).

    Returns
    -------
    x_smooth : (N, n) ndarray
        Smoothed means.
    P_smooth : (N, b, b) ndarray
        Block ``cov_block`` of the smoothed covariances.
    var_smooth : (N, n) ndarray
        Diagonal of the smoothed covariances.

    Raises
    ------
    DataError
        Inconsistent shapes, non-finite values or bad node indices.
    """
    x_filt, P_filt, Phi = (np.asarray(a, dtype=float) for a in (x_filt, P_filt, Phi))
    x_pred, P_pred = np.asarray(x_pred, dtype=float), np.asarray(P_pred, dtype=float)
    if x_filt.ndim != 2:
        raise DataError(f"rts.x_filt: expected shape (N, n), got {x_filt.shape}")
    N, n = x_filt.shape
    nodes = np.arange(1, N) if pred_nodes is None else np.asarray(pred_nodes)
    M = len(nodes)
    for name, a, shape in (("P_filt", P_filt, (N, n, n)), ("Phi", Phi, (N - 1, n, n)), ("x_pred", x_pred, (M, n)), ("P_pred", P_pred, (M, n, n))):
        if a.shape != shape:
            raise DataError(f"rts.{name}: expected shape {shape}, got {a.shape}")
    if nodes.ndim != 1 or not np.issubdtype(nodes.dtype, np.integer) or (M and (nodes[0] < 0 or nodes[-1] >= N or (np.diff(nodes) <= 0).any())):
        raise DataError(f"rts.pred_nodes: expected strictly increasing integer node indices in [0, {N}), got {nodes!r}")
    b = len(range(n)[cov_block])
    x_s, P_s, var_s = np.empty((N, n)), np.empty((N, b, b)), np.empty((N, n))
    x_s[-1], P_s[-1], var_s[-1] = x_filt[-1], P_filt[-1][cov_block, cov_block], np.diag(P_filt[-1])
    with threadpool_limits(1):  # 9 ... 50 states: threaded BLAS only adds overhead
        _sweep(x_filt, P_filt, Phi, dict(zip(nodes.tolist(), zip(x_pred, P_pred))), x_filt[-1], P_filt[-1], cov_block, x_s, P_s, var_s)
    if not (np.isfinite(x_s).all() and np.isfinite(var_s).all()):
        raise DataError("rts: expected finite smoothed moments, got non-finite values (non-finite input)")
    return x_s, P_s, var_s


def _sweep(x_filt, P_filt, Phi, pred, x_next, P_next, cov_block, x_s, P_s, var_s):
    """The backward recursion over a stretch of ``L + 1`` nodes whose last node is smoothed.

    ``x_filt, P_filt`` (L + 1 nodes) and ``Phi`` (L steps) are the stretch's; ``pred`` maps a
    node of the stretch with measurements to its prediction ``(x_bar, P_bar)``; ``x_next,
    P_next`` are the smoothed moments of its last node. Rows ``0 .. L - 1`` of ``x_s, P_s,
    var_s`` receive the smoothed moments of the other nodes; returns those of node 0.
    """
    for j in range(len(Phi) - 1, -1, -1):
        x_bar, P_bar = pred.get(j + 1, (x_filt[j + 1], P_filt[j + 1]))
        Gt = _solve_psd(P_bar, Phi[j] @ P_filt[j])  # G^T = P_bar^-1 Phi P
        x_next = x_filt[j] + (x_next - x_bar) @ Gt
        P_next = P_filt[j] + Gt.T @ (P_next - P_bar) @ Gt
        P_next = 0.5 * (P_next + P_next.T)
        x_s[j], P_s[j], var_s[j] = x_next, _block(P_next, cov_block), np.diag(P_next)
    return x_next, P_next


def _block(P: np.ndarray, rows) -> np.ndarray:
    """The rows and columns ``rows`` (a slice or an index array) of ``P``."""
    return P[rows, rows] if isinstance(rows, slice) else P[np.ix_(rows, rows)]


def _solve_psd(S: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``S^-1 B`` for a symmetric positive semi-definite ``S`` (the pseudo-inverse on its
    null space; ``B`` in the range of ``S``)."""
    var = np.diag(S)
    live = var > 0.0
    out = np.zeros_like(B)
    if not live.any():
        return out
    every = live.all()
    d = np.sqrt(var[live])
    C = (S if every else S[np.ix_(live, live)]) / np.outer(d, d)  # correlation form
    rhs = (B if every else B[live]) / d[:, None]
    cutoff = len(d) * np.finfo(float).eps  # relative to the unit diagonal of C
    try:
        L = np.linalg.cholesky(C)
        definite = L.diagonal().min() ** 2 > cutoff
    except np.linalg.LinAlgError:
        definite = False
    if definite:  # two triangular solves (BLAS trsm: a third of the time of cho_solve at 50 states)
        L = np.asfortranarray(L)
        y = dtrsm(1.0, L, dtrsm(1.0, L, np.asfortranarray(rhs), lower=1), lower=1, trans_a=1)
    else:
        w, V = np.linalg.eigh(C)
        keep = w > cutoff * w.max()
        y = V[:, keep] @ ((V[:, keep].T @ rhs) / w[keep, None])
    out[live] = y / d[:, None]
    return out


def rts_smooth(result: EkfResult) -> EkfResult:
    """Fixed-interval RTS smoothing of a closed-loop EKF run (derivation: module docstring).

    Parameters
    ----------
    result : EkfResult
        Output of ``run_ekf(..., store_smoothing=True)``.

    Returns
    -------
    EkfResult
        At the filter's nodes (same ``k``, ``labels``): ``trajectory`` the nominal state of
        each node corrected by the smoothed navigation error, ``P_nav`` the smoothed
        covariance of ``(dr, dv, psi)`` [m, m/s, rad] (ECEF), ``sigma`` the smoothed sigmas,
        ``estimate`` the filter's compensation plus the smoothed error state (same meaning
        as the filter's), ``P_gravity`` the smoothed covariance of ``(dr, x_g)``,
        ``innovations`` and ``gamma_e`` the filter's; ``smoothing`` is None.

    Raises
    ------
    EstimationError
        The result carries no smoothing record.
    DataError
        The record does not match the result's nodes and states.
    """
    rec = result.smoothing
    if rec is None:
        raise EstimationError("result.smoothing: expected the SmoothingRecord of run_ekf(..., store_smoothing=True), got None")
    N, n = len(result.k), len(result.labels)
    if rec.x.shape != (N, n):
        raise DataError(f"result.smoothing.x: expected shape {(N, n)} (the result's nodes and states), got {rec.x.shape}")
    x_bar = rec.x_prior - rec.reset
    slot = {int(j): m for m, j in enumerate(rec.update_nodes)}
    grav = [] if result.P_gravity is None else [i for i, label in enumerate(result.labels) if label.startswith("gravity.")]
    kept_rows = np.r_[np.arange(9), grav].astype(np.int64)  # the navigation block, then the gravity block
    x_s, P_kept, var = np.empty((N, n)), np.empty((N, len(kept_rows), len(kept_rows))), np.empty((N, n))
    x_next, P_next = rec.x[-1], rec.posterior(N - 1)
    x_s[-1], P_kept[-1], var[-1] = x_next, _block(P_next, kept_rows), np.diag(P_next)
    kept = rec.kept_nodes.tolist()
    with threadpool_limits(1):  # 9 ... 50 states: threaded BLAS only adds overhead
        for a, b in zip(kept[-2::-1], kept[:0:-1]):  # stretch by stretch, the last first
            P, Phi = rec.stretch(a, b)
            pred = {b - a: (x_bar[slot[b]], rec.prior(slot[b]))} if b in slot else {}
            rows = slice(a, b)
            x_next, P_next = _sweep(rec.x[a : b + 1], P, Phi, pred, x_next, P_next, kept_rows, x_s[rows], P_kept[rows], var[rows])
    if not (np.isfinite(x_s).all() and np.isfinite(var).all()):
        raise DataError("rts: expected finite smoothed moments, got non-finite values (non-finite input)")
    dx = x_s - rec.x
    traj = result.trajectory
    C_nominal = np.swapaxes(frames.rotvec_to_dcm(rec.x[:, _ATT]), 1, 2) @ traj.C_eb
    smoothed = Trajectory(traj.t_s, traj.r_e - dx[:, _POS], traj.v_e - dx[:, _VEL], frames.rotvec_to_dcm(x_s[:, _ATT]) @ C_nominal)
    sigma = np.sqrt(np.maximum(var, 0.0))
    pos_gravity = np.r_[0:3, 9 : 9 + len(grav)]
    P_gravity = None if not grav else np.ascontiguousarray(P_kept[:, pos_gravity][:, :, pos_gravity])
    return EkfResult(
        smoothed, result.k, np.ascontiguousarray(P_kept[:, _NAV, _NAV]), sigma, result.estimate + dx, result.labels, result.innovations,
        aids=result.aids, gamma_e=result.gamma_e, P_gravity=P_gravity,
    )  # fmt: skip
