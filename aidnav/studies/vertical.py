"""Vertical-channel study: unaided, baro-damped loops and the Kalman baro-bias filter.

The linearised vertical error channel of a free inertial system is (DESIGN, "Vertical channel")

    δḣ = δv,    δv̇ = ω_v² δh + δa,    ω_v² = 2g/R,    τ_v = 1/ω_v ≈ 570 s,

with ``δh = h_INS − h_true`` [m], ``δv`` the vertical (up) velocity error [m/s] and ``δa`` the
vertical (up) acceleration error [m/s²]: the accelerometer's realised error projected on the
local up axis with the true attitude plus the error of the INS's gravitation model along the
true track (model − true, up component). The barometer measures ``h_true + e_b`` (bias,
white noise and scale error of :mod:`aidnav.sensors.baro`), so a loop sees ``z = δh − e_b``.

Methods (Widnall & Sinha 1980)
------------------------------
unaided
    The channel above; a height error grows as ``cosh(t/τ_v)``.
loop2
    ``δḣ = δv − k1 z``, ``δv̇ = ω_v² δh + δa − k2 z``; characteristic polynomial
    ``s² + k1 s + (k2 − ω_v²)``, a double pole at ``−1/τ`` for ``k1 = 2/τ, k2 = 1/τ² + ω_v²``.
loop3
    loop2 plus an integrator ``u̇ = k3 z`` fed back as ``δv̇ −= u``; polynomial
    ``s³ + k1 s² + (k2 − ω_v²) s + k3``, a triple pole at ``−1/τ`` for ``k1 = 3/τ,
    k2 = 3/τ² + ω_v², k3 = 1/τ³``. Without ω_v² in k2 the Routh condition ``k1 (k2 − ω_v²) > k3``
    fails above ``τ* = τ_v √(8/3)`` ≈ 931 s.
kalman
    A discrete Kalman filter (open loop on the linear channel, which is equivalent to a
    closed loop for a linear model) with states ``(δh, δv, b_a, b_b)``: height and velocity
    errors, a random-constant vertical accelerometer bias and a first-order Gauss-Markov baro
    bias; measurement ``z = δh − b_b + w``.

Steady state (final-value theorem) for a constant vertical accelerometer error ``b`` and a
constant baro bias ``e``: loop2 ``δh∞ = τ² b + (1 + ω_v² τ²) e``, loop3 ``δh∞ = e``.

Gravity sources (the forcing ``δγ_up`` along the true track)
------------------------------------------------------------
truth
    zero.
normal
    ``NormalField().gravitation(r) − field.gravitation(r)``, up component.
gradiometer
    :func:`aidnav.gravity.gradiometry.integrate_gradients` of the measured tensors, rotated to
    ECEF (``Γ_e = C_ei C_im G_m C_mi C_ie``, inertially stabilised mounting only), along the true
    positions at the gradiometer's sample instants from the true initial gravitation, minus the
    true gravitation; the error of what :class:`aidnav.ins.gravity_source.GradiometerGravity`
    computes, without the coupling to the INS's own position error.

The simulation is an exact zero-order-hold discretisation (``scipy.linalg.expm`` of the
augmented matrix) at ``dt_s``; inputs are averaged over each step.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np
from scipy.linalg import expm

from aidnav import frames, units
from aidnav.earth import MEAN_RADIUS_M
from aidnav.errors import field_error
from aidnav.gravity import NormalField
from aidnav.gravity.gradiometry import integrate_gradients
from aidnav.io.scenario import vary
from aidnav.pipeline import build_truth, rngs, simulate_sensors
from aidnav.progress import progress
from aidnav.records import BaroSamples
from aidnav.sensors.baro import BaroSpec, corrupt_baro
from aidnav.sensors.ideal import ideal_baro, ideal_imu
from aidnav.studies.result import StudyResult

OMEGA_V2_PER_S2 = 2.0 * units.G0 / MEAN_RADIUS_M
"""Vertical-channel instability ``ω_v² = 2g/R`` [1/s²] (standard gravity, mean Earth radius)."""

TAU_V_S = 1.0 / math.sqrt(OMEGA_V2_PER_S2)
"""Vertical-channel time constant ``τ_v = √(R/2g)`` ≈ 570 s [s]."""

METHODS = ("unaided", "loop2", "loop3", "kalman")
GRAVITY_SOURCES = ("normal", "gradiometer", "truth")


# ------------------------------------------------------------------ gains, poles, steady state


def loop_gains(order: int, tau_s: float, omega_v2: float = OMEGA_V2_PER_S2, compensate: bool = True) -> np.ndarray:
    """Gains of the baro loop with an ``order``-fold pole at ``−1/tau_s``.

    Parameters
    ----------
    order : {2, 3}
        Loop order.
    tau_s : float
        Designed time constant [s], > 0.
    omega_v2 : float
        ``2g/R`` [1/s²].
    compensate : bool
        Include ``ω_v²`` in ``k2`` (False reproduces the classical mistake).

    Returns
    -------
    ndarray
        ``(k1 [1/s], k2 [1/s²])`` or ``(k1, k2, k3 [1/s³])``.
    """
    if order not in (2, 3):
        raise field_error("order", "2 or 3", order)
    if not (tau_s > 0 and math.isfinite(tau_s)):
        raise field_error("tau_s", "a finite time constant > 0 s", tau_s)
    extra = omega_v2 if compensate else 0.0
    if order == 2:
        return np.array([2.0 / tau_s, 1.0 / tau_s**2 + extra])
    return np.array([3.0 / tau_s, 3.0 / tau_s**2 + extra, 1.0 / tau_s**3])


def characteristic_polynomial(gains: np.ndarray, omega_v2: float = OMEGA_V2_PER_S2) -> np.ndarray:
    """Coefficients (highest power first) of the closed loop's characteristic polynomial."""
    k = np.asarray(gains, dtype=float)
    if k.size == 2:
        return np.array([1.0, k[0], k[1] - omega_v2])
    return np.array([1.0, k[0], k[1] - omega_v2, k[2]])


def loop_matrices(gains: np.ndarray | None, omega_v2: float = OMEGA_V2_PER_S2) -> tuple[np.ndarray, np.ndarray]:
    """Continuous closed-loop model ``ẋ = A x + B [δa, e_b]``.

    ``x = (δh, δv)`` unaided (``gains=None``) and for loop2, ``(δh, δv, u)`` for loop3.
    """
    if gains is None:
        return np.array([[0.0, 1.0], [omega_v2, 0.0]]), np.array([[0.0, 0.0], [1.0, 0.0]])
    k = np.asarray(gains, dtype=float)
    if k.size == 2:
        A = np.array([[-k[0], 1.0], [omega_v2 - k[1], 0.0]])
        B = np.array([[0.0, k[0]], [1.0, k[1]]])
        return A, B
    A = np.array([[-k[0], 1.0, 0.0], [omega_v2 - k[1], 0.0, -1.0], [k[2], 0.0, 0.0]])
    B = np.array([[0.0, k[0]], [1.0, k[1]], [0.0, -k[2]]])
    return A, B


def closed_loop_poles(gains: np.ndarray, omega_v2: float = OMEGA_V2_PER_S2) -> np.ndarray:
    """Roots of the characteristic polynomial [1/s], sorted by real part."""
    roots = np.roots(characteristic_polynomial(gains, omega_v2))
    return roots[np.argsort(roots.real)]


def steady_state_height_m(order: int, tau_s: float, accel_bias_mps2: float, baro_bias_m: float, omega_v2: float = OMEGA_V2_PER_S2) -> float:
    """Final-value height error of the designed loop for constant inputs [m] (module notes)."""
    if order == 2:
        return tau_s**2 * accel_bias_mps2 + (1.0 + omega_v2 * tau_s**2) * baro_bias_m
    if order == 3:
        return float(baro_bias_m)
    raise field_error("order", "2 or 3", order)


def stability_threshold_tau_s(omega_v2: float = OMEGA_V2_PER_S2) -> float:
    """Largest τ [s] for which the third-order loop without ``ω_v²`` in k2 is stable (Routh)."""
    return math.sqrt(8.0 / (3.0 * omega_v2))


# ------------------------------------------------------------------ simulation


def _zoh(A: np.ndarray, B: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * dt_s)
    return E[:n, :n], E[:n, n:]


def simulate_loop(
    gains: np.ndarray | None,
    dt_s: float,
    da_mps2: np.ndarray,
    e_baro_m: np.ndarray,
    dh0_m: float = 0.0,
    dv0_mps: float = 0.0,
    omega_v2: float = OMEGA_V2_PER_S2,
) -> np.ndarray:
    """Height error [m] at ``k dt_s``, k = 0..n, of a loop driven by step-held inputs.

    Parameters
    ----------
    gains : ndarray or None
        :func:`loop_gains` output, or None for the unaided channel.
    dt_s : float
        Step [s].
    da_mps2, e_baro_m : (n,) arrays
        Vertical acceleration error [m/s²] and baro error [m] held over step k.
    dh0_m, dv0_mps : float
        Initial height [m] and vertical-velocity [m/s] errors.
    """
    A, B = loop_matrices(gains, omega_v2)
    Phi, Gam = _zoh(A, B, dt_s)
    u = np.column_stack([np.asarray(da_mps2, float), np.asarray(e_baro_m, float)])
    x = np.zeros(A.shape[0])
    x[0], x[1] = dh0_m, dv0_mps
    out = np.empty(len(u) + 1)
    out[0] = x[0]
    for k in range(len(u)):
        x = Phi @ x + Gam @ u[k]
        out[k + 1] = x[0]
    return out


@dataclasses.dataclass(frozen=True)
class KalmanTuning:
    """Statistics of the Kalman baro-bias filter (SI).

    Attributes
    ----------
    sigma_h0_m, sigma_v0_mps : initial height and vertical-velocity sigmas
    sigma_accel_bias_mps2 : initial vertical accelerometer bias sigma
    q_accel_bias_m2ps5 : random-walk PSD of the bias (bias random walk and instability) [m²/s⁵]
    q_v_m2ps3 : white vertical-acceleration PSD (accelerometer noise plus gravity error) [m²/s³]
    sigma_baro_bias_m, tau_baro_bias_s : Gauss-Markov baro bias
    sigma_baro_noise_m : white measurement noise of one step-averaged baro reading
    """

    sigma_h0_m: float
    sigma_v0_mps: float
    sigma_accel_bias_mps2: float
    q_accel_bias_m2ps5: float
    q_v_m2ps3: float
    sigma_baro_bias_m: float
    tau_baro_bias_s: float
    sigma_baro_noise_m: float


def kalman_vertical(
    tuning: KalmanTuning,
    dt_s: float,
    dh_true_m: np.ndarray,
    e_baro_m: np.ndarray,
    dq_accel_bias_m2ps4: np.ndarray | None = None,
    omega_v2: float = OMEGA_V2_PER_S2,
) -> tuple[np.ndarray, np.ndarray]:
    """Kalman estimate of the unaided height error from ``z_k = δh_k − e_k``.

    Parameters
    ----------
    dh_true_m : (n + 1,) unaided height error [m] at ``k dt_s``
    e_baro_m : (n,) baro error [m] of the reading at ``(k + 1) dt_s``
    dq_accel_bias_m2ps4 : (n,) array, optional
        Extra bias variance added in step k [m²/s⁴] (specific-force-proportional errors that
        change in manoeuvres, :func:`manoeuvre_bias_variance`).

    Returns
    -------
    error_m : (n + 1,) height error after correction, ``δh − δĥ`` [m]
    sigma_m : (n + 1,) its filter sigma [m]
    """
    t = tuning
    F = np.array([[0.0, 1.0, 0.0, 0.0], [omega_v2, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, -1.0 / t.tau_baro_bias_s]])
    Qc = np.diag([0.0, t.q_v_m2ps3, t.q_accel_bias_m2ps5, 2.0 * t.sigma_baro_bias_m**2 / t.tau_baro_bias_s])
    # Van Loan
    M = np.zeros((8, 8))
    M[:4, :4], M[:4, 4:], M[4:, 4:] = -F, Qc, F.T
    E = expm(M * dt_s)
    Phi = E[4:, 4:].T
    Qd = Phi @ E[:4, 4:]
    Qd = 0.5 * (Qd + Qd.T)
    H = np.array([1.0, 0.0, 0.0, -1.0])
    R = t.sigma_baro_noise_m**2
    x = np.zeros(4)
    P = np.diag([t.sigma_h0_m**2, t.sigma_v0_mps**2, t.sigma_accel_bias_mps2**2, t.sigma_baro_bias_m**2])
    n = len(e_baro_m)
    dq = np.zeros(n) if dq_accel_bias_m2ps4 is None else np.asarray(dq_accel_bias_m2ps4, float)
    err = np.empty(n + 1)
    sig = np.empty(n + 1)
    err[0], sig[0] = dh_true_m[0] - x[0], math.sqrt(P[0, 0])
    I4 = np.eye(4)
    for k in range(n):
        x = Phi @ x
        P = Phi @ P @ Phi.T + Qd
        P[2, 2] += dq[k]
        z = dh_true_m[k + 1] - e_baro_m[k]
        PH = P @ H
        S = H @ PH + R
        K = PH / S
        x = x + K * (z - H @ x)
        IKH = I4 - np.outer(K, H)
        P = IKH @ P @ IKH.T + R * np.outer(K, K)
        err[k + 1], sig[k + 1] = dh_true_m[k + 1] - x[0], math.sqrt(P[0, 0])
    return err, sig


# ------------------------------------------------------------------ inputs from the pipeline


def _step_mean(t_s: np.ndarray, y: np.ndarray, dt_s: float, n_steps: int) -> np.ndarray:
    """Mean of ``y`` over each step ``[k dt, (k+1) dt)``; empty steps take the nearest sample."""
    k = np.clip(np.floor((t_s - t_s[0]) / dt_s).astype(int), 0, n_steps - 1)
    count = np.bincount(k, minlength=n_steps)
    total = np.bincount(k, weights=y, minlength=n_steps)
    out = np.full(n_steps, np.nan)
    full = count > 0
    out[full] = total[full] / count[full]
    if not full.all():
        centres = (np.arange(n_steps) + 0.5) * dt_s
        out[~full] = np.interp(centres[~full], (np.arange(n_steps) + 0.5)[full] * dt_s, out[full])
    return out


def _up_e(r_e: np.ndarray) -> np.ndarray:
    return -frames.C_en_at(r_e)[:, :, 2]


def gravity_error_up(kind: str, truth, data, t_s: np.ndarray) -> np.ndarray:
    """Up component of (model − true) gravitation along the true track at ``t_s`` [m/s²]."""
    if kind == "truth":
        return np.zeros(len(t_s))
    if kind == "normal":
        r = truth.profile.motion(t_s).r_e
        d = NormalField().gravitation(r) - truth.field.gravitation(r)
        return np.einsum("ij,ij->i", d, _up_e(r))
    if kind == "gradiometer":
        g = data.gradiometer
        if g is None:
            raise field_error("sensors.gradiometer.enabled", "true for the gradiometer gravity source", False)
        if g.mounting != "stabilised":
            raise field_error("sensors.gradiometer.mounting", "'stabilised' for the vertical study", g.mounting)
        r = truth.profile.motion(g.t_s).r_e
        C_ie = frames.C_ie(g.t_s)
        C_em = np.einsum("nji,jk->nik", C_ie, g.C_im)
        Gamma_e = C_em @ g.G_m @ np.swapaxes(C_em, 1, 2)
        gamma0 = truth.field.gravitation(r[:1])[0]
        d = integrate_gradients(r, Gamma_e, gamma0) - truth.field.gravitation(r)
        d_up = np.einsum("ij,ij->i", d, _up_e(r))
        return np.interp(t_s, g.t_s, d_up)
    raise field_error("gravity", "'normal', 'gradiometer' or 'truth'", kind)


def accel_error_up(truth, data) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Realised accelerometer error and true specific force, up components with the true
    attitude [m/s²], at the IMU times: ``(t_s, df_up, f_up)``."""
    motion = data.truth_at_imu
    ideal = ideal_imu(motion, truth.field)
    up = _up_e(motion.r_e)
    df_e = np.einsum("nij,nj->ni", motion.C_eb, data.imu.f_b - ideal.f_b)
    f_e = np.einsum("nij,nj->ni", motion.C_eb, ideal.f_b)
    return data.imu.t_s, np.einsum("ij,ij->i", df_e, up), np.einsum("ij,ij->i", f_e, up)


def manoeuvre_bias_variance(f_up_mps2: np.ndarray, sigma_gain: float) -> np.ndarray:
    """Bias variance increments [m²/s⁴] for errors proportional to the specific force.

    A gain error ``s ~ N(0, σ²)`` on the vertical specific force changes the vertical bias by
    ``s Δf``; the increments ``σ² |Δf_k| (max f − min f)`` sum to ``σ² (Δf)²`` over one monotone
    change of the whole range, and bound it for any profile.
    """
    f = np.asarray(f_up_mps2, float)
    return sigma_gain**2 * np.abs(np.diff(f)) * (f.max() - f.min())


def baro_error(cfg, truth, level: str | None) -> tuple[np.ndarray, np.ndarray, BaroSpec]:
    """Baro errors (time [s], total error [m], BaroSpec) of the scenario with a baro preset
    (None: the scenario's own baro section), drawn from the scenario's baro stream."""
    if level is not None:
        cfg = vary(cfg, f"sensors.baro.preset={level}", "sensors.baro.enabled=true")
    b = cfg.sensors.baro.spec
    n = int(math.floor(cfg.scenario.duration_s * b.rate_hz)) + 1
    t = np.arange(n) / b.rate_hz
    ideal = ideal_baro(truth.profile.motion(t))
    _, err = corrupt_baro(BaroSamples(t, ideal.h_m), b, rngs(cfg.scenario.seed)["baro"])
    return t, err.bias_m + err.white_m + err.scale_m, b


def _rms_max(e: np.ndarray) -> dict:
    return {"h_rms_m": float(np.sqrt(np.mean(e**2))), "h_max_m": float(np.max(np.abs(e)))}


def _gravity_tuning(dg: np.ndarray, dt_s: float) -> float:
    """White PSD [m²/s³] equivalent to the forcing seen as a Gauss-Markov process (σ, 1/e time)."""
    if not np.any(dg):
        return 0.0
    x = dg - dg.mean()
    var = float(np.mean(dg**2))
    ac = np.correlate(x, x, "full")[len(x) - 1 :]
    below = np.nonzero(ac < ac[0] / math.e)[0]
    tau = (below[0] if below.size else len(x)) * dt_s
    return 2.0 * var * tau


# ------------------------------------------------------------------ the study


def vertical_study(
    cfg,
    tau_s: float = 100.0,
    baro_levels: Sequence[str] = ("precise", "baro"),
    gravity_sources: Sequence[str] = GRAVITY_SOURCES,
    dt_s: float = 1.0,
    sigma_h0_m: float = 1.0,
) -> dict:
    """The vertical-channel study: its document ``vertical.json`` and its figure ``vertical.png``.

    Parameters
    ----------
    cfg : aidnav.io.schema.ScenarioConfig
        The scenario; its IMU, gravity field, trajectory and seed are used, and its baro is
        varied over ``baro_levels`` (:func:`aidnav.io.scenario.vary`).
    tau_s : float
        Designed loop time constant [s].
    baro_levels : sequence of str
        Baro presets (``aidnav/presets/baro``) for the cases.
    gravity_sources : sequence of str
        Subset of ``("normal", "gradiometer", "truth")``; ``gradiometer`` is skipped when the
        scenario has no gradiometer.
    dt_s : float
        Simulation step [s].
    sigma_h0_m : float
        The Kalman filter's initial height sigma [m] (an initial fix); the simulated channels
        start from zero error.

    Returns
    -------
    StudyResult
        ``vertical``: its document holds ``methods`` (the scenario's own baro and its first
        gravity source: gradiometer if present, else normal), ``cases``, ``analytic``; its
        figure the height errors of that case.
    """
    if not (dt_s > 0 and math.isfinite(dt_s)):
        raise field_error("dt_s", "a finite step > 0 s", dt_s)
    for g in gravity_sources:
        if g not in GRAVITY_SOURCES:
            raise field_error("gravity_sources", "'normal', 'gradiometer' or 'truth'", g)
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    n = int(math.floor(cfg.scenario.duration_s / dt_s))
    if n < 2:
        raise field_error("scenario.duration_s", f"at least 2 steps of {dt_s} s", cfg.scenario.duration_s)
    t_grid = np.arange(n + 1) * dt_s
    centres = (np.arange(n) + 0.5) * dt_s
    t_imu, df_up, f_up = accel_error_up(truth, data)
    da_accel = _step_mean(t_imu, df_up, dt_s, n)
    f_step = _step_mean(t_imu, f_up, dt_s, n)
    sources = [g for g in gravity_sources if g != "gradiometer" or data.gradiometer is not None]
    if not sources:
        raise field_error("gravity_sources", "at least one usable source", list(gravity_sources))
    dg = {g: gravity_error_up(g, truth, data, centres) for g in sources}

    ip = cfg.sensors.imu.spec
    acc = ip.accel
    # specific-force-proportional errors: scale factor, non-orthogonality, mounting misalignment
    sigma_gain = float(np.sqrt(np.mean(acc.scale_factor**2) + np.mean(acc.nonorthogonality_rad**2) + np.mean(ip.mounting_misalignment_rad**2)))
    sigma_ba = float(np.sqrt(np.mean(acc.bias**2 + acc.bias_instability**2) + (sigma_gain * f_step[0]) ** 2))
    q_ba = float(np.mean(acc.bias_random_walk**2 + 2.0 * acc.bias_instability**2 / acc.bias_instability_tau_s))
    dq_ba = np.concatenate([[0.0], manoeuvre_bias_variance(f_step, sigma_gain)])
    q_acc = float(np.mean(acc.white_noise**2))
    g2, g3 = loop_gains(2, tau_s), loop_gains(3, tau_s)

    own = cfg.sensors.baro.preset if cfg.sensors.baro.enabled else None
    levels: list[str | None] = [None] + [lv for lv in dict.fromkeys(baro_levels) if lv != own]
    cases, series = [], {}
    for level in progress(levels, "vertical", unit="baro level"):
        t_b, e_b, baro = baro_error(cfg, truth, level)
        # the loops see the reading at the end of each step, the filter its update value
        e_step = np.interp(t_grid[1:], t_b, e_b)
        noise_step = baro.noise_m
        for g in sources:
            da = da_accel + dg[g]
            res = {
                "unaided": simulate_loop(None, dt_s, da, e_step),
                "loop2": simulate_loop(g2, dt_s, da, e_step),
                "loop3": simulate_loop(g3, dt_s, da, e_step),
            }
            tuning = KalmanTuning(
                sigma_h0_m=sigma_h0_m,
                sigma_v0_mps=0.01,
                sigma_accel_bias_mps2=max(sigma_ba, 1e-9),
                q_accel_bias_m2ps5=q_ba,
                q_v_m2ps3=q_acc + _gravity_tuning(dg[g], dt_s),
                sigma_baro_bias_m=max(baro.bias_prior_sigma_m, 1e-6),
                tau_baro_bias_s=baro.bias_tau_s,
                sigma_baro_noise_m=max(noise_step, 1e-6),
            )
            err_k, sig_k = kalman_vertical(tuning, dt_s, res["unaided"], e_step, dq_ba)
            res["kalman"] = err_k
            case = {
                "baro": level or own or "scenario",
                "baro_is_scenario": level is None,
                "gravity": g,
                "methods": {m: _rms_max(res[m]) for m in METHODS},
                "kalman_fraction_within_3sigma": float(np.mean(np.abs(err_k) <= 3.0 * sig_k)),
            }
            cases.append(case)
            series[(level, g)] = (res, sig_k)

    primary_g = "gradiometer" if "gradiometer" in sources else sources[0]
    primary = next(c for c in cases if c["baro_is_scenario"] and c["gravity"] == primary_g)
    res, sig_k = series[(None, primary_g)]
    tau_bad = stability_threshold_tau_s()
    analytic = {
        "omega_v2_per_s2": OMEGA_V2_PER_S2,
        "tau_v_s": TAU_V_S,
        "tau_s": tau_s,
        "gains": {"loop2": g2.tolist(), "loop3": g3.tolist()},
        "poles": {
            "designed_per_s": -1.0 / tau_s,
            "loop2": [[p.real, p.imag] for p in closed_loop_poles(g2)],
            "loop3": [[p.real, p.imag] for p in closed_loop_poles(g3)],
            "unaided": [-math.sqrt(OMEGA_V2_PER_S2), math.sqrt(OMEGA_V2_PER_S2)],
        },
        "uncompensated_loop3_unstable_above_tau_s": tau_bad,
        "steady_state": {
            "per_accel_bias_m_per_mps2": {"loop2": steady_state_height_m(2, tau_s, 1.0, 0.0), "loop3": steady_state_height_m(3, tau_s, 1.0, 0.0)},
            "per_baro_bias_m_per_m": {"loop2": steady_state_height_m(2, tau_s, 0.0, 1.0), "loop3": steady_state_height_m(3, tau_s, 0.0, 1.0)},
        },
    }
    doc = {
        "scenario": cfg.scenario.name,
        "duration_s": float(n * dt_s),
        "dt_s": dt_s,
        "primary": {"baro": primary["baro"], "gravity": primary_g},
        "methods": primary["methods"],
        "cases": cases,
        "analytic": analytic,
    }
    title = f"{cfg.scenario.name}: baro {primary['baro']}, gravity {primary_g}, τ = {tau_s:g} s"
    return StudyResult("vertical", doc, {"vertical.png": lambda: _plot(t_grid, res, sig_k, title)}, dpi=110)


def _plot(t_s: np.ndarray, res: dict, sig_k: np.ndarray, title: str):
    """The height errors of the primary case: unaided, and the two loops and the filter (a Figure)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 7), layout="tight")
    ax0, ax1 = fig.subplots(2, 1, sharex=True)
    t_min = t_s / 60.0
    ax0.plot(t_min, res["unaided"], color="k", label="unaided")
    ax0.set_ylabel("δh [m]")
    ax0.legend()
    ax0.grid(True, alpha=0.3)
    for m, c in (("loop2", "C0"), ("loop3", "C1"), ("kalman", "C2")):
        ax1.plot(t_min, res[m], color=c, label=m)
    ax1.fill_between(t_min, -3 * sig_k, 3 * sig_k, color="C2", alpha=0.15, label="kalman ±3σ")
    ax1.set_xlabel("t [min]")
    ax1.set_ylabel("δh [m]")
    ax1.legend()
    ax1.grid(True, alpha=0.3)
    fig.suptitle(title)
    return fig


__all__ = [
    "GRAVITY_SOURCES",
    "KalmanTuning",
    "METHODS",
    "OMEGA_V2_PER_S2",
    "TAU_V_S",
    "characteristic_polynomial",
    "closed_loop_poles",
    "kalman_vertical",
    "loop_gains",
    "loop_matrices",
    "manoeuvre_bias_variance",
    "simulate_loop",
    "stability_threshold_tau_s",
    "steady_state_height_m",
    "vertical_study",
]
