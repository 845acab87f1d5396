r"""What the RTS pass needs from the closed-loop EKF, stored compactly.

The backward pass (:mod:`aidnav.estimation.rts`) needs, at each of the ``N`` nodes, the
filtered covariance ``P_j`` and the transition ``Phi_j`` to the next node: ``2 N n^2``
floats if kept as they are, 1.3 GB for an hour of 0.1 s nodes and 48 states. The record keeps
instead

* the transition ``Phi_j`` and the discrete process noise ``Qd_j`` of every step as their
  non-zero entries (the sensor blocks are constant or diagonal: 378 of 2304 entries of
  ``Phi`` and 187 of the upper triangle of ``Qd`` at 48 states), in the chunks the filter
  computed them in, each chunk with one pattern;
* ``P_j`` (its upper triangle) only at *kept* nodes: the first and last node, every node
  with measurements and every :data:`CHECKPOINT_NODES`-th node.

Between two kept nodes there are no measurements, so the filter's covariances there are
``P_{j+1} = Phi_j P_j Phi_j^T + Qd_j`` (:func:`aidnav.estimation.kalman.predict`): the
record recomputes them with the same operations on the same numbers, bit for bit
(:meth:`SmoothingRecord.stretch`), one stretch at a time. At 0.1 s nodes, 48 states and 1 Hz
measurements this is about 0.25 GB per hour.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass
from functools import lru_cache

import numba
import numpy as np

from aidnav.errors import DataError
from aidnav.estimation.kalman import propagate_into

CHECKPOINT_NODES = 100
"""Interval of the nodes whose covariance is kept even without measurements (bounds a stretch)."""


@dataclass(frozen=True, eq=False)
class SparseSteps:
    """A stack of ``(n, n)`` matrices, one per step, kept as their non-zero entries chunk by chunk.

    Attributes
    ----------
    n : int
    start : tuple of int, first step of each chunk (increasing, contiguous chunks from 0)
    index : tuple of (q,) int arrays, flat indices of the kept entries of each chunk (row-major;
        the upper triangle only for a symmetric chunk); chunks with the same pattern share it
    values : tuple of (L, q) arrays, the kept entries of each step of the chunk
    symmetric : tuple of bool, whether each chunk is kept as its upper triangle
    """

    n: int
    start: tuple
    index: tuple
    values: tuple
    symmetric: tuple

    @property
    def nbytes(self) -> int:
        return sum(v.nbytes for v in self.values) + sum(i.nbytes for i in {id(i): i for i in self.index}.values())

    def take(self, j0: int, j1: int) -> np.ndarray:
        """The matrices of steps ``j0 .. j1 - 1`` as ``(j1 - j0, n, n)``."""
        n = self.n
        out = np.zeros((j1 - j0, n * n))
        c = bisect_right(self.start, j0) - 1
        j = j0
        while j < j1:
            s0, idx, val = self.start[c], self.index[c], self.values[c]
            stop = min(j1, s0 + len(val))
            out[j - j0 : stop - j0, idx] = val[j - s0 : stop - s0]
            if self.symmetric[c]:
                rows, cols = np.divmod(idx, n)
                out[j - j0 : stop - j0, cols * n + rows] = val[j - s0 : stop - s0]
            j, c = stop, c + 1
        return out.reshape(j1 - j0, n, n)


class _StepLog:
    """Builder of a :class:`SparseSteps`, chunk by chunk."""

    def __init__(self, n: int):
        self.n = n
        self.parts: list[tuple[int, np.ndarray, np.ndarray, bool]] = []
        self._patterns: dict[bytes, np.ndarray] = {}
        self._upper = np.triu(np.ones((n, n), dtype=bool)).ravel()

    def add(self, j0: int, A: np.ndarray) -> None:
        flat = A.reshape(len(A), -1)
        symmetric = bool(np.array_equal(A, np.swapaxes(A, 1, 2)))
        live = (flat != 0.0).any(axis=0)
        if symmetric:
            live &= self._upper
        idx = np.flatnonzero(live)
        idx = self._patterns.setdefault(idx.tobytes(), idx)
        self.parts.append((j0, idx, flat[:, idx].copy(), symmetric))

    def freeze(self) -> SparseSteps:
        start, index, values, symmetric = zip(*self.parts) if self.parts else ((), (), (), ())
        return SparseSteps(self.n, tuple(start), tuple(index), tuple(values), tuple(symmetric))


@dataclass(frozen=True, eq=False)
class SmoothingRecord:
    """The filter's linear-Gaussian sequence at its ``N`` nodes, for the RTS backward pass.

    Every error state of node ``j`` is relative to the nominal state after the node's
    updates and resets (the nominal behind ``EkfResult.trajectory[j]``). At a node without
    measurements the prior equals the posterior and nothing is reset, so priors and resets
    are kept only at the nodes with measurements (``update_nodes``). Symmetric matrices are
    stored as their upper triangles (``n (n + 1) / 2`` values, row-major).

    Attributes
    ----------
    x : (N, n) posterior error state after the node's updates and resets [block units]
        (non-zero only in the open-loop blocks)
    kept_nodes : (K,) int, increasing: node 0, the last node, the ``update_nodes`` and every
        :data:`CHECKPOINT_NODES`-th node
    P_kept : (K, n (n + 1) / 2) posterior covariance at those nodes
    Phi, Qd : SparseSteps
        Transition of the error state and discrete process noise from node ``j`` to ``j + 1``
        (``N - 1`` steps).
    update_nodes : (M,) int, indices of the nodes with measurements, increasing
    x_prior : (M, n) ``Phi x`` at those nodes before their updates, relative to the
        propagated (not yet reset) nominal
    P_prior : (M, n (n + 1) / 2) its covariance, ``Phi P Phi^T + Qd`` plus any inflation of
        the gate's re-open rule
    reset : (M, n) total correction the node's resets moved from the error state into the
        nominal state and the compensation (``x_after = x_before - reset``, summed over the
        node's accepted measurements; first order in the attitude, as in the filter)
    """

    x: np.ndarray
    kept_nodes: np.ndarray
    P_kept: np.ndarray
    Phi: SparseSteps
    Qd: SparseSteps
    update_nodes: np.ndarray
    x_prior: np.ndarray
    P_prior: np.ndarray
    reset: np.ndarray

    def __post_init__(self):
        for name in ("x", "kept_nodes", "P_kept", "update_nodes", "x_prior", "P_prior", "reset"):
            getattr(self, name).setflags(write=False)  # owned arrays, made read-only without a copy

    @property
    def nbytes(self) -> int:
        """Memory of the record [bytes]."""
        arrays = (self.x, self.kept_nodes, self.P_kept, self.update_nodes, self.x_prior, self.P_prior, self.reset)
        return sum(a.nbytes for a in arrays) + self.Phi.nbytes + self.Qd.nbytes

    def posterior(self, j: int) -> np.ndarray:
        """Filtered covariance ``(n, n)`` of the kept node ``j``."""
        k = int(np.searchsorted(self.kept_nodes, j))
        if k == len(self.kept_nodes) or self.kept_nodes[k] != j:
            raise DataError(f"smoothing.posterior: expected a kept node (kept_nodes), got {j!r}")
        return unpack_symmetric(self.P_kept[k], self.x.shape[1])

    def prior(self, m: int) -> np.ndarray:
        """``P_prior`` of update node ``update_nodes[m]`` as ``(n, n)``."""
        return unpack_symmetric(self.P_prior[m], self.x.shape[1])

    def stretch(self, a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
        """Filtered covariances ``(b - a + 1, n, n)`` of nodes ``a .. b`` and transitions
        ``(b - a, n, n)`` of the steps between them, for consecutive kept nodes ``a < b``."""
        Phi, Qd = self.Phi.take(a, b), self.Qd.take(a, b)
        P = _propagate_each(self.posterior(a), Phi[:-1], Qd[:-1])
        P[-1] = self.posterior(b)
        return P, Phi


class SmoothingLog:
    """Builder of a :class:`SmoothingRecord`, filled node by node during the filter run."""

    def __init__(self, n_nodes: int, update_nodes: np.ndarray, n: int):
        self.n = n
        self.update_nodes = np.asarray(update_nodes, dtype=np.int64)
        every = np.arange(0, n_nodes, CHECKPOINT_NODES)
        self.kept_nodes = np.union1d(np.union1d(every, [n_nodes - 1]), self.update_nodes).astype(np.int64)
        self._kept_slot = {int(j): m for m, j in enumerate(self.kept_nodes)}
        self._upper = np.triu_indices(n)
        self.P_kept = np.empty((len(self.kept_nodes), len(self._upper[0])))
        self.Phi, self.Qd = _StepLog(n), _StepLog(n)
        self.x_prior = np.empty((len(update_nodes), n))
        self.P_prior = np.empty((len(update_nodes), len(self._upper[0])))
        self.reset = np.zeros((len(update_nodes), n))
        self._slot = {int(j): m for m, j in enumerate(self.update_nodes)}
        self._m = -1

    def keep(self, node: int, P: np.ndarray) -> None:
        """The posterior covariance of node ``node`` (stored if the node is kept)."""
        m = self._kept_slot.get(node)
        if m is not None:
            self.P_kept[m] = P[self._upper]

    def steps(self, j0: int, Phi: np.ndarray, Qd: np.ndarray) -> None:
        """Transitions and process noise ``(L, n, n)`` of the steps ``j0 .. j0 + L - 1``."""
        self.Phi.add(j0, Phi)
        self.Qd.add(j0, Qd)

    def before_updates(self, node: int, x: np.ndarray, P: np.ndarray) -> None:
        """Keep the prior of node ``node`` if it has measurements (before they are processed)."""
        m = self._slot.get(node)
        if m is not None:
            self._m = m
            self.x_prior[m] = x
            self.P_prior[m] = P[self._upper]

    def add_reset(self, correction: np.ndarray) -> None:
        """Add a reset ``x_after = x_before - correction`` to the node of the last prior."""
        self.reset[self._m] += correction

    def freeze(self, x: np.ndarray) -> SmoothingRecord:
        return SmoothingRecord(
            x, self.kept_nodes, self.P_kept, self.Phi.freeze(), self.Qd.freeze(), self.update_nodes, self.x_prior, self.P_prior, self.reset
        )


def unpack_symmetric(upper: np.ndarray, n: int) -> np.ndarray:
    """The ``(n, n)`` symmetric matrix of its row-major upper triangle ``upper``."""
    i, j = _triu_indices(n)
    out = np.empty((n, n))
    out[i, j] = upper
    out[j, i] = upper
    return out


@numba.njit(cache=True)
def _propagate_each(P, Phi, Qd):
    """``P`` and the covariances after each of the steps ``Phi, Qd`` (k, n, n), as (k + 2, n, n)
    with the last left empty: :func:`aidnav.estimation.kalman.predict`'s kernel, step by step."""
    out = np.empty((Phi.shape[0] + 2, P.shape[0], P.shape[1]))
    out[0] = P
    propagate_into(P, Phi, Qd, out[1:-1], False)
    return out


@lru_cache(maxsize=8)
def _triu_indices(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.triu_indices(n)
