r"""Error budget: the EKF's covariance split by error source.

``aidnav budget SCENARIO.toml --out DIR`` answers "which error source costs how much
position accuracy" for one ``[estimators.<name>]`` table of kind ``"ekf"``.

Method
------
The budget *is* the filter: it runs :func:`aidnav.estimation.ekf.run_ekf` as ``aidnav run``
does (same data, start, schedule, propagation, aids, gates and resets) with a
:class:`SourceSplit` observer (:class:`~aidnav.estimation.ekf.CovarianceObserver`) that
carries one covariance per error source through the filter's own linear maps:

* each propagation step ``P_j = Phi P_j Phi^T + Qd_j`` with the filter's ``Phi`` and
  ``Qd_j`` the same discretisation (:func:`~aidnav.estimation.ekf.discretize_steps`) of the
  source's white-noise columns of ``G``;
* each accepted measurement ``P_j = (I - K H) P_j (I - K H)^T (+ K R K^T)`` with the filter's
  gain ``K = P H^T S^-1`` (``K R K^T`` goes to the aid's own source); a rejected measurement
  changes nothing, as in the filter;
* the gate re-open rule's inflation ``P_bb (1 + beta)`` of each navigation block.

The sources are

* ``initial:<block>``: ``P0`` restricted to one block of the layout. Blocks that ``P0``
  correlates (the shared mounting misalignment of
  :func:`~aidnav.estimation.ekf.mounting_cross_covariance` couples ``accel_misalignment``
  and ``gyro_misalignment``) form one source ``initial:<a>+<b>`` that carries their
  blocks and cross terms, so every source covariance stays positive semi-definite;
* ``noise:<group>``: the white-noise columns of ``G`` whose
  :attr:`~aidnav.estimation.error_model.ErrorModel.noise_labels` share the prefix before
  the dot: ``noise:acc`` (accelerometer white noise, VRW), ``noise:gyro`` (ARW),
  ``noise:gradiometer`` (gradiometer output noise), and ``noise:<block>`` for the
  drive of each driven block (bias random walks, bias-instability and Gauss-Markov
  drives, the normal-gravity anomaly, ``baro_bias_instability``);
* ``measurement:<aid>``: the noise ``R`` of each aid (``fixes``, ``baro``, ``gradient_map``, ...).

``P0``, ``Qd`` (linear in ``Qc``) and ``R`` are the sums of their parts, and every map is
linear in them for the filter's ``Phi``, ``K`` and ``beta``, so ``sum_j P_j`` is the filter's
``P``. This is checked on the whole matrix at every node (:data:`SUM_RTOL`, relative to
``sqrt(P_ii P_jj)``), and a failure raises.

The filter linearises along its own estimate, so the budget depends (weakly) on the
simulated sensor errors of the scenario's seed, and it is the covariance of the filter that
``aidnav run`` reports. Variances add; sigmas do not. The budget reports, per source, the
north, east, down and 3-D (trace) position variance at the end and its time average
(trapezoid over the nodes), and their shares of the total 3-D variance; the local axes are
those at the estimated position.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from aidnav import frames
from aidnav.errors import DataError, field_error
from aidnav.estimation.ekf import CovarianceObserver, discretize_steps, run_ekf
from aidnav.pipeline import build_truth, rngs, run_ekf_estimator, simulate_sensors
from aidnav.studies.result import StudyResult

SUM_RTOL = 1e-6
"""Largest ``|sum_j P_j - P| / sqrt(P_ii P_jj)`` accepted by the additivity check.

The sum and the filter's ``P`` are equal in exact arithmetic; in floating point the
per-source discretisations and gains round differently from the filter's, and the
difference grows with the number of steps (about 1e-12 after 300 s at 0.1 s). A real break
of additivity (a source left out, a map applied to one side only) is of order one."""


@dataclasses.dataclass(frozen=True, eq=False)
class Budget:
    """Result of :func:`error_budget`.

    Attributes
    ----------
    t_s : (N,) node times [s]
    sources : tuple of str
        Source names (see the module docstring), in the order of the ``S`` axis.
    var_ned_m2 : (N, S, 3) position variance contribution of each source, local north,
        east, down at the estimated position [m^2]
    total_ned_m2 : (N, 3) position variance of the filter [m^2]
    P_total : (n, n) the filter's covariance at the last node [block units squared]
    P_sources : (S, n, n) source covariances at the last node
    sum_minus_total_rel : float
        ``max |sum_j P_j - P| / sqrt(P_ii P_jj)`` over every node.
    """

    t_s: np.ndarray
    sources: tuple[str, ...]
    var_ned_m2: np.ndarray
    total_ned_m2: np.ndarray
    P_total: np.ndarray
    P_sources: np.ndarray
    sum_minus_total_rel: float


def _initial_sources(layout, P0: np.ndarray) -> tuple[list[str], list[np.ndarray]]:
    """Split ``P0`` into blocks, merging the blocks it correlates (connected components)."""
    blocks = [b.name for b in layout.blocks]
    parent = list(range(len(blocks)))

    def root(i):
        while parent[i] != i:
            i = parent[i]
        return i

    for a in range(len(blocks)):
        for b in range(a + 1, len(blocks)):
            if np.any(P0[layout.slice(blocks[a]), layout.slice(blocks[b])] != 0.0):
                parent[root(b)] = root(a)
    groups: dict[int, list[int]] = {}
    for i in range(len(blocks)):
        groups.setdefault(root(i), []).append(i)
    names, mats = [], []
    for members in groups.values():
        idx = np.concatenate([np.arange(layout.slice(blocks[i]).start, layout.slice(blocks[i]).stop) for i in members])
        P = np.zeros_like(P0)
        P[np.ix_(idx, idx)] = P0[np.ix_(idx, idx)]
        if P.any():
            names.append("initial:" + "+".join(blocks[i] for i in members))
            mats.append(P)
    return names, mats


def _noise_groups(noise_labels: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Noise columns per group, the prefix of the label before the first dot."""
    groups: dict[str, list[int]] = {}
    for j, label in enumerate(noise_labels):
        groups.setdefault(label.split(".")[0], []).append(j)
    return {f"noise:{g}": np.array(cols) for g, cols in groups.items()}


class SourceSplit(CovarianceObserver):
    """The filter's covariance carried as one covariance per error source (see the module docstring)."""

    def start(self, model, P0, aids) -> None:
        layout = model.layout
        init_names, init_mats = _initial_sources(layout, P0)
        self.noise = _noise_groups(model.noise_labels)
        meas = [f"measurement:{a.name}" for a in aids]
        self.sources = tuple(init_names + list(self.noise) + meas)
        n = layout.size
        self.P = np.zeros((len(self.sources), n, n))
        self.P[: len(init_names)] = init_mats
        self.i_noise = len(init_names) + np.arange(len(self.noise))
        self.i_meas = {a.name: self.sources.index(f"measurement:{a.name}") for a in aids}
        self.sp = layout.slice("pos")
        self.pos: list[np.ndarray] = []  # (S, 3, 3) ECEF position covariances per node
        self.worst = 0.0

    def prepare(self, Phi, F, G, Qc, dts, scale) -> None:
        if np.any(Qc[:, ~np.eye(Qc.shape[1], dtype=bool)] != 0.0):
            raise DataError("budget: expected a diagonal Qc (independent white noises), got off-diagonal terms")
        self.Phi = Phi
        self.Qd = np.stack([discretize_steps(F, G[:, :, c], Qc[:, c][:, :, c], dts, scale)[1] for c in self.noise.values()], axis=1)

    def step(self, s: int) -> None:
        Phi = self.Phi[s]
        self.P = Phi @ self.P @ Phi.T
        self.P[self.i_noise] += self.Qd[s]

    def inflate(self, beta, blocks) -> None:
        for b in blocks:
            self.P[:, b, b] *= 1.0 + beta

    def update(self, aid, H, R, P_prior) -> None:
        PHt = P_prior @ H.T
        K = np.linalg.solve(H @ PHt + R, PHt.T).T
        A = np.eye(len(P_prior)) - K @ H
        self.P = A @ self.P @ A.T
        self.P[self.i_meas[aid]] += K @ R @ K.T

    def node(self, P) -> None:
        d = np.sqrt(np.maximum(np.diag(P), 1e-300))
        rel = float(np.max(np.abs(self.P.sum(axis=0) - P) / np.outer(d, d)))
        if not rel <= SUM_RTOL:
            raise DataError(f"budget: expected the source covariances to add up to the filter's within {SUM_RTOL:g}, got a relative difference {rel:.3g}")
        self.worst = max(self.worst, rel)
        self.pos.append(self.P[:, self.sp, self.sp].copy())
        self.P_last = P


def error_budget(imu, initial, gravity, settings, **aiding) -> tuple[Budget, object]:
    """The error budget of one EKF run: :func:`~aidnav.estimation.ekf.run_ekf` with a :class:`SourceSplit`.

    Parameters
    ----------
    imu, initial, gravity, settings
        As :func:`~aidnav.estimation.ekf.run_ekf`.
    **aiding
        Its keyword arguments (``fixes``, ``baro``, ``gradiometer``, ``gradient_map``, ``aids``).

    Returns
    -------
    Budget
    aidnav.estimation.ekf.EkfResult
        The filter's result.

    Raises
    ------
    DataError
        As the filter, or the contributions not adding up to the filter's covariance.
    """
    split = SourceSplit()
    res = run_ekf(imu, initial, gravity, settings, observer=split, **aiding)
    return _budget(split, res), res


def _budget(split: SourceSplit, res) -> Budget:
    C = frames.C_en_at(res.trajectory.r_e)
    pos = np.array(split.pos)
    var_ned = np.einsum("nji,nsjk,nki->nsi", C, pos, C)
    total = np.einsum("nji,njk,nki->ni", C, res.P_nav[:, :3, :3], C)
    return Budget(res.trajectory.t_s, split.sources, var_ned, total, split.P_last, split.P, split.worst)


def _figures(var_ned: np.ndarray, total_ned: np.ndarray, t_s: np.ndarray) -> tuple[dict, list[dict]]:
    """Final and time-mean variances (total and per source) as JSON-ready dictionaries."""
    span = max(float(t_s[-1] - t_s[0]), 1e-300)

    def mean(a):
        return np.trapezoid(a, t_s, axis=0) / span if len(t_s) > 1 else a[0]

    def entry(final, avg, tot_final, tot_avg):
        out = {f"var_{c}_m2": float(final[i]) for i, c in enumerate("ned")}
        out["var_3d_m2"] = float(final.sum())
        out.update({f"mean_var_{c}_m2": float(avg[i]) for i, c in enumerate("ned")})
        out["mean_var_3d_m2"] = float(avg.sum())
        if tot_final is not None:
            out["share_3d"] = float(final.sum() / tot_final) if tot_final > 0 else 0.0
            out["mean_share_3d"] = float(avg.sum() / tot_avg) if tot_avg > 0 else 0.0
        return out

    tot_f, tot_a = total_ned[-1], mean(total_ned)
    total = entry(tot_f, tot_a, None, None)
    total["sigma_3d_m"] = float(np.sqrt(tot_f.sum()))
    total["rms_sigma_3d_m"] = float(np.sqrt(tot_a.sum()))
    src_a = mean(var_ned)
    return total, [entry(var_ned[-1, j], src_a[j], tot_f.sum(), tot_a.sum()) for j in range(var_ned.shape[1])]


def budget_table(summary: dict) -> str:
    """The budget of :func:`budget_study` as a fixed-width text table."""
    rows = sorted(summary["sources"].items(), key=lambda kv: -kv[1]["var_3d_m2"])
    head = f"{'source':<44} {'var_n':>10} {'var_e':>10} {'var_d':>10} {'var_3d':>10} {'share':>7} {'mean':>7}"
    lines = [
        f"error budget of {summary['estimator']} on {summary['scenario']} ({summary['duration_s']:.0f} s), "
        f"position variance [m^2] at the end; share of the 3-D variance at the end and averaged over time",
        head,
        "-" * len(head),
    ]
    for name, e in rows:
        lines.append(
            f"{name:<44} {e['var_n_m2']:10.3e} {e['var_e_m2']:10.3e} {e['var_d_m2']:10.3e} {e['var_3d_m2']:10.3e} "
            f"{100 * e['share_3d']:6.2f}% {100 * e['mean_share_3d']:6.2f}%"
        )
    t = summary["total"]
    lines.append("-" * len(head))
    lines.append(f"{'total':<44} {t['var_n_m2']:10.3e} {t['var_e_m2']:10.3e} {t['var_d_m2']:10.3e} {t['var_3d_m2']:10.3e}"
                 f"  sigma_3d = {t['sigma_3d_m']:.3f} m, RMS over time {t['rms_sigma_3d_m']:.3f} m")
    lines.append(f"check: max |sum - total| / sqrt(P_ii P_jj) = {summary['check']['sum_minus_total_rel']:.2e}")
    return "\n".join(lines)


def _bar_chart(summary: dict):
    """The shares of the sources, at the end and averaged over time (a Figure)."""
    from matplotlib.figure import Figure

    rows = sorted(summary["sources"].items(), key=lambda kv: kv[1]["share_3d"])
    names = [r[0] for r in rows]
    y = np.arange(len(rows))
    fig = Figure(figsize=(8.0, 0.3 * len(rows) + 1.5), layout="tight")
    ax = fig.subplots()
    ax.barh(y + 0.2, [100 * r[1]["share_3d"] for r in rows], height=0.4, label="at the end")
    ax.barh(y - 0.2, [100 * r[1]["mean_share_3d"] for r in rows], height=0.4, label="averaged over time")
    ax.set_yticks(y, names, fontsize=8)
    ax.set_xlabel("share of the 3-D position variance [%]")
    ax.set_title(f"{summary['estimator']} on {summary['scenario']}: sigma_3d = {summary['total']['sigma_3d_m']:.3g} m at the end")
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(axis="x", alpha=0.3)
    return fig


def budget_study(cfg, estimator: str | None = None) -> StudyResult:
    """``aidnav budget``: the error budget of one EKF of a scenario.

    Parameters
    ----------
    cfg : aidnav.io.schema.ScenarioConfig
        A simulated scenario.
    estimator : str, optional
        Name of an ``[estimators.<name>]`` table of kind ``"ekf"``; the first such table
        by default.

    Returns
    -------
    StudyResult
        ``budget``: its document (``budget.json``) holds ``scenario``, ``estimator``, ``duration_s``,
        ``total`` and ``sources`` (``var_n_m2, var_e_m2, var_d_m2, var_3d_m2`` at the end,
        ``mean_var_*`` averaged over time, ``share_3d``, ``mean_share_3d``), ``check``
        (``sum_minus_total_rel``), ``sources_order``, ``wall_s``; its figure ``budget.png`` the
        shares; :func:`budget_table` is the document as a text table.

    Raises
    ------
    ConfigError
        ``estimator`` not an EKF of the scenario, or the scenario has none.
    """
    ekfs = [name for name, e in cfg.estimators.items() if e.kind == "ekf"]
    if estimator is None:
        if not ekfs:
            raise field_error("estimators", "at least one estimator of kind 'ekf'", sorted(cfg.estimators))
        estimator = ekfs[0]
    if estimator not in ekfs:
        raise field_error("estimator", f"one of the EKF estimators {ekfs}", estimator)
    t0 = time.perf_counter()
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    split = SourceSplit()
    z_init = rngs(cfg.scenario.seed)["init"].standard_normal(9)  # the start of `aidnav run`
    run = run_ekf_estimator(cfg.estimators[estimator], cfg, truth, data, z_init, observer=split)[2]
    budget = _budget(split, run.result)
    total, entries = _figures(budget.var_ned_m2, budget.total_ned_m2, budget.t_s)
    summary = {
        "scenario": cfg.scenario.name,
        "estimator": estimator,
        "duration_s": float(cfg.scenario.duration_s),
        "total": total,
        "sources": dict(zip(budget.sources, entries)),
        "sources_order": list(budget.sources),
        "check": {"sum_minus_total_rel": budget.sum_minus_total_rel},
        "wall_s": time.perf_counter() - t0,
    }
    return StudyResult("budget", summary, {"budget.png": lambda: _bar_chart(summary)})
