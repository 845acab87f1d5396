r"""Error budget: linear covariance analysis of an EKF with each error source alone.

``aidnav budget SCENARIO.toml --out DIR`` answers "which error source costs how much
position accuracy" for one ``[estimators.<name>]`` table of kind ``"ekf"``.

Method
------
The error model of :mod:`aidnav.estimation.error_model` is evaluated along the *true*
trajectory (``truth_at_imu`` of :func:`aidnav.pipeline.simulate_sensors`, the error-free
specific force and angular rate of :func:`aidnav.sensors.ideal.ideal_imu`, the WGS84 normal
gravitation tensor for ``Gamma``) on the EKF's covariance nodes (every
``covariance_step_s`` plus the IMU sample nearest to each measurement, as in
:func:`aidnav.estimation.ekf.run_ekf`), with ``F, G, Qc`` at the middle IMU sample of each
step and ``Phi, Qd`` by the third-order Taylor series. No random numbers enter.

1. *Total.* ``P`` starts at ``P0`` of :func:`~aidnav.estimation.ekf.settings_from_config`,
   is propagated with ``P = Phi P Phi^T + Qd`` and updated at every fix and baro sample
   with the optimal gain ``K = P H^T (H P H^T + R)^-1`` (no gating: every measurement is
   used) in Joseph form.
2. *Sources.* A source ``j`` has its own ``P0_j``, ``Qd_j`` and ``R_j`` (all others zero)
   and is carried through the SAME ``Phi`` and gains ``K`` of the total:
   ``P_j^- = Phi P_j Phi^T + Qd_j``, ``P_j^+ = (I - K H) P_j^- (I - K H)^T + K R_j K^T``.
   The sources are

   * ``initial:<block>``: ``P0`` restricted to one block of the layout. Blocks that ``P0``
     correlates (the shared mounting misalignment of
     :func:`~aidnav.estimation.ekf.mounting_cross_covariance` couples ``acc_misalignment``
     and ``gyro_misalignment``) form one source ``initial:<a>+<b>`` that carries their
     blocks and cross terms, so every source covariance stays positive semi-definite;
   * ``noise:<group>``: the white-noise columns of ``G`` whose
     :attr:`~aidnav.estimation.error_model.ErrorModel.noise_labels` share the prefix before
     the dot: ``noise:acc`` (accelerometer white noise, VRW), ``noise:gyro`` (ARW),
     ``noise:gradiometer`` (gradiometer output noise), and ``noise:<block>`` for the
     drive of each driven block (bias random walks, bias-instability and Gauss-Markov
     drives, the normal-gravity anomaly, ``baro_bias``);
   * ``measurement:fix`` and ``measurement:baro``: the noise ``R`` of the aid.

   The total's ``Qd`` is that of :func:`~aidnav.estimation.error_model.discretize` (as in
   the EKF); a group's ``Qd_j`` is the same series on its columns of ``G`` in factored
   form (:func:`_qd_columns`). ``P0``, ``Qd`` (linear in ``Qc``) and ``R`` are the sums of their parts, and every
   step is linear in them for fixed ``Phi`` and ``K``, so ``sum_j P_j = P`` exactly; this is
   checked at every node on the 3-D position variance and at the end on the whole matrix
   (:data:`SUM_RTOL`, relative to ``sqrt(P_ii P_jj)``), and a failure raises.

Variances add; sigmas do not. The budget reports, per source, the north, east, down and
3-D (trace) position variance at the end and its time average (trapezoid over the nodes),
and their shares of the total 3-D variance.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from aidnav import frames
from aidnav.errors import DataError, field_error
from aidnav.estimation.ekf import measurement_events, settings_from_config
from aidnav.estimation.error_model import ErrorModel, discretize
from aidnav.estimation.measurements import baro_height, position_fix
from aidnav.gravity import NormalField
from aidnav.io.results import write_atomic, write_json_atomic
from aidnav.progress import progress
from aidnav.records import Motion
from aidnav.sensors.ideal import ideal_imu

SUM_RTOL = 1e-6
"""Largest ``|sum_j P_j - P| / sqrt(P_ii P_jj)`` accepted by the additivity check.

The sum and the total are equal in exact arithmetic; in floating point the per-group series
of :func:`_qd_columns` and the total's series round differently, and the difference grows with
the number of steps (up to 1.2e-8 after 1 h of ``cruise-gradiometer`` at 0.1 s). A real break of
additivity (a source left out, a gain applied to one side only) is of order one."""

CHUNK_STEPS = 200
"""Covariance steps whose ``F, G, Phi, Qd`` are built in one batch (bounds the memory)."""


@dataclasses.dataclass(frozen=True, eq=False)
class Budget:
    """Result of :func:`error_budget`.

    Attributes
    ----------
    t_s : (N,) node times [s]
    sources : tuple of str
        Source names (see the module docstring), in the order of the ``S`` axis.
    var_ned_m2 : (N, S, 3) position variance contribution of each source, local north,
        east, down at the true position [m^2]
    total_ned_m2 : (N, 3) position variance of the total [m^2]
    P_total : (n, n) total covariance at the last node [block units squared]
    P_sources : (S, n, n) source covariances at the last node
    sum_minus_total_rel : float
        ``max |sum_j P_j - P| / sqrt(P_ii P_jj)`` at the last node.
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


def _qd_columns(F: np.ndarray, B: np.ndarray, q: np.ndarray, dt_s: float) -> np.ndarray:
    """``Qd`` of the white noises ``B`` (k, n, r) with densities ``q`` (k, r) over one step.

    The third-order Taylor series of :func:`~aidnav.estimation.error_model.discretize`,
    ``Qd = dt (Q + (A Q + Q A^T) / 2 + (A^2 Q + 2 A Q A^T + Q A^2T) / 6)`` with ``A = F dt``
    and ``Q = B diag(q) B^T``, evaluated in factored form ``M0 = B``, ``M1 = A B``,
    ``M2 = A M1`` (n x r products instead of n x n ones: a noise group drives a few states).
    """
    A = F * dt_s
    M0 = B
    M1 = A @ M0
    M2 = A @ M1
    w = q[:, None, :]
    M0t, M1t, M2t = (np.swapaxes(M, -1, -2) for M in (M0, M1, M2))
    X = (M0 * w) @ M0t + 0.5 * ((M1 * w) @ M0t + (M0 * w) @ M1t) + ((M2 * w) @ M0t + 2.0 * (M1 * w) @ M1t + (M0 * w) @ M2t) / 6.0
    return 0.5 * (X + np.swapaxes(X, -1, -2)) * dt_s


def error_budget(settings, truth_at_imu: Motion, field, *, fixes=None, baro=None, gradiometer=None) -> Budget:
    """Linear covariance analysis of an EKF along the true trajectory, per error source.

    Parameters
    ----------
    settings : aidnav.estimation.ekf.EkfSettings
    truth_at_imu : Motion
        The truth at the IMU's sample times (the nodes are IMU samples).
    field : FieldLike
        True gravitation field (for the error-free specific force).
    fixes, baro : optional
        Aiding records whose times (and fix sigmas) are used; ``None`` for an unused aid.
    gradiometer : GradiometerSamples, optional
        Its mounting gives ``C_em`` when the model needs it.

    Returns
    -------
    Budget

    Raises
    ------
    DataError
        A non-finite covariance, or the contributions not adding up to the total.
    """
    layout = settings.layout
    model = ErrorModel(layout, settings.model)
    if model.needs_C_em and gradiometer is None:
        raise DataError("gradiometer: expected the GradiometerSamples of a gradiometer error model, got None")
    t = truth_at_imu.t_s
    n_imu, n = len(t), layout.size
    dt_imu = float(np.median(np.diff(t)))
    step = max(1, int(round(settings.covariance_step_s / dt_imu)))
    events = measurement_events(truth_at_imu, fixes, baro)  # uses only t_s of its first argument
    by_k: dict[int, list] = {}
    for e in events:
        by_k.setdefault(e[0], []).append(e)
    nodes = np.union1d(np.append(np.arange(0, n_imu, step), n_imu - 1), np.array(sorted(by_k), dtype=np.int64))
    sp = layout.slice("pos")

    P0 = np.array(settings.initial_covariance)
    init_names, init_mats = _initial_sources(layout, P0)
    noise = _noise_groups(model.noise_labels)
    meas_names = [f"measurement:{kind}" for kind, rec in (("fix", fixes), ("baro", baro)) if rec is not None]
    sources = tuple(init_names + list(noise) + meas_names)
    S = len(sources)
    i_noise = len(init_names) + np.arange(len(noise))
    i_meas = {name.split(":")[1]: sources.index(name) for name in meas_names}

    stack = np.zeros((1 + S, n, n))  # [total, sources...], propagated together
    stack[0] = P0
    stack[1 : 1 + len(init_names)] = init_mats
    P, Ps = stack[0], stack[1:]  # views
    C_en = frames.C_en_at(truth_at_imu.r_e[nodes])
    out_src = np.empty((len(nodes), S, 3))
    out_tot = np.empty((len(nodes), 3))
    eye = np.eye(n)
    normal = NormalField()

    def record(i):
        C = C_en[i]
        out_tot[i] = np.einsum("ji,jk,ki->i", C, P[sp, sp], C)
        out_src[i] = np.einsum("ji,sjk,ki->si", C, Ps[:, sp, sp], C)
        if abs(out_src[i].sum() - out_tot[i].sum()) > SUM_RTOL * out_tot[i].sum():
            raise DataError(
                f"budget: expected the sources to add up to the total position variance within {SUM_RTOL:g} (relative), "
                f"got {float(out_src[i].sum()):.9g} against {float(out_tot[i].sum()):.9g} m^2 at t = {float(t[nodes[i]]):.6g} s"
            )

    def measure(e):
        k, _, kind, j = e
        r, v = truth_at_imu.r_e[k], truth_at_imu.v_e[k]
        if kind == "fix":
            dt = float(fixes.t_s[j] - t[k])
            return position_fix(layout, fixes.t_s[j], r, v, dt, r + v * dt, fixes.sigma_n_m[j])
        dt = float(baro.t_s[j] - t[k])
        return baro_height(layout, baro.t_s[j], r, v, dt, 0.0, settings.baro_sigma_m)

    def process_events(k):
        for e in by_k.get(k, ()):
            m = measure(e)
            PHt = stack[0] @ m.H.T
            K = np.linalg.solve(m.H @ PHt + m.R, PHt.T).T
            A = eye - K @ m.H
            KRK = K @ m.R @ K.T
            stack[:] = A @ stack @ A.T
            stack[0] += KRK
            Ps[i_meas[e[2]]] += KRK

    process_events(0)
    record(0)
    for c0 in progress(range(0, len(nodes) - 1, CHUNK_STEPS), "budget", unit="chunk"):
        ka, kb = nodes[c0 : c0 + CHUNK_STEPS], nodes[c0 + 1 : c0 + CHUNK_STEPS + 1]
        ka = ka[: len(kb)]
        mid = (ka + kb) // 2
        motion = truth_at_imu.take(mid)
        ideal = ideal_imu(motion, field)
        C_em = None
        if model.needs_C_em:
            C_em = gradiometer.C_em_at(motion.t_s, motion.C_eb)
        F, G, Qc = model.continuous(motion.v_e, motion.C_eb, ideal.f_b, ideal.omega_ib_b, normal.gradient(motion.r_e), C_em)
        if np.any(Qc[:, ~np.eye(Qc.shape[1], dtype=bool)] != 0.0):
            raise DataError("budget: expected a diagonal Qc (independent white noises), got off-diagonal terms")
        qc = np.einsum("kii->ki", Qc)
        dts = t[kb] - t[ka]
        Phi = np.empty_like(F)
        Qd_total = np.empty_like(F)
        Qd = np.empty((len(noise), len(ka), n, n))
        for dt in np.unique(np.round(dts, 12)):
            sel = np.flatnonzero(np.abs(dts - dt) <= 1e-9)
            dt_s = float(dts[sel[0]])
            Phi[sel], Qd_total[sel] = discretize(F[sel], G[sel], Qc[sel], dt_s, method="taylor")
            for g, cols in enumerate(noise.values()):
                Qd[g, sel] = _qd_columns(F[sel], G[sel][:, :, cols], qc[sel][:, cols], dt_s)
        for s in range(len(ka)):
            stack[:] = Phi[s] @ stack @ Phi[s].T
            P += Qd_total[s]
            Ps[i_noise] += Qd[:, s]
            k = int(kb[s])
            process_events(k)
            record(c0 + s + 1)
        if not np.isfinite(P).all():
            raise DataError(f"budget.P: expected a finite covariance, got non-finite values at t = {float(t[kb[-1]])!r} s")

    d = np.sqrt(np.maximum(np.diag(P), 1e-300))
    rel = float(np.max(np.abs(Ps.sum(axis=0) - P) / np.outer(d, d)))
    if not rel <= SUM_RTOL:
        raise DataError(f"budget: expected sum of the source covariances = total within {SUM_RTOL}, got a relative difference {rel:.3g}")
    return Budget(t[nodes], sources, out_src, out_tot, P, Ps, rel)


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


def _table(summary: dict) -> str:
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


def _bar_chart(path: Path, summary: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = sorted(summary["sources"].items(), key=lambda kv: kv[1]["share_3d"])
    names = [r[0] for r in rows]
    y = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(8.0, 0.3 * len(rows) + 1.5))
    ax.barh(y + 0.2, [100 * r[1]["share_3d"] for r in rows], height=0.4, label="at the end")
    ax.barh(y - 0.2, [100 * r[1]["mean_share_3d"] for r in rows], height=0.4, label="averaged over time")
    ax.set_yticks(y, names, fontsize=8)
    ax.set_xlabel("share of the 3-D position variance [%]")
    ax.set_title(f"{summary['estimator']} on {summary['scenario']}: sigma_3d = {summary['total']['sigma_3d_m']:.3g} m at the end")
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    write_atomic(path, lambda fh: fig.savefig(fh, format="png", dpi=120))
    plt.close(fig)


def budget_command(scenario_path, out_dir, overrides=(), estimator: str | None = None) -> dict:
    """``aidnav budget``: the error budget of one EKF of a scenario.

    Parameters
    ----------
    scenario_path : str or Path
    out_dir : str or Path
        Receives ``budget.json`` and ``budget.png``; the table is printed.
    overrides : iterable of str
        ``dotted.key=value`` overrides (:func:`aidnav.io.scenario.load_scenario`).
    estimator : str, optional
        Name of an ``[estimators.<name>]`` table of kind ``"ekf"``; the first such table
        by default.

    Returns
    -------
    dict
        The content of ``budget.json``: ``scenario``, ``estimator``, ``duration_s``,
        ``total`` and ``sources`` (``var_n_m2, var_e_m2, var_d_m2, var_3d_m2`` at the end,
        ``mean_var_*`` averaged over time, ``share_3d``, ``mean_share_3d``), ``check``
        (``sum_minus_total_rel``), ``sources_order``, ``wall_s``.

    Raises
    ------
    ConfigError
        ``estimator`` not an EKF of the scenario, or the scenario has none.
    """
    from aidnav.io.scenario import load_scenario
    from aidnav.pipeline import build_truth, simulate_sensors, used_aids

    cfg = load_scenario(scenario_path, overrides)
    ekfs = [name for name, e in cfg.estimators.items() if e.kind == "ekf"]
    if estimator is None:
        if not ekfs:
            raise field_error("estimators", "at least one estimator of kind 'ekf'", sorted(cfg.estimators))
        estimator = ekfs[0]
    if estimator not in ekfs:
        raise field_error("estimator", f"one of the EKF estimators {ekfs}", estimator)
    est_cfg = cfg.estimators[estimator]
    t0 = time.perf_counter()
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    fixes, baro = used_aids(est_cfg, data)
    settings = settings_from_config(est_cfg, cfg.sensors, baro=baro is not None)
    budget = error_budget(settings, data.truth_at_imu, truth.field, fixes=fixes, baro=baro, gradiometer=data.gradiometer)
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
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "budget.json", summary)
    _bar_chart(out / "budget.png", summary)
    print(_table(summary))
    return summary
