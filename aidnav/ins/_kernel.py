"""Numba kernel of the ECEF strapdown mechanization (see :mod:`aidnav.ins.mechanization`).

One step from IMU sample ``k`` to ``k + 1`` (``h = t_{k+1} - t_k``) is written in the
inertial frame ``i_k`` that coincides with ECEF at ``t_k``. In that frame the navigation
equation is ``d2 r_i / dt2 = C_ib f_b + gamma_i``: Coriolis and centrifugal terms vanish and
the transformation back to ECEF (a rotation by ``-omega_ie h`` about z and
``v_e = C_ei v_i - Omega_ie r_e``) is exact, so the Earth rate costs no approximation.

The IMU samples are instantaneous values. Within a step, rates and specific forces are
modelled as the quadratic through the samples ``k - 1, k, k + 1`` (causal, no look-ahead; the
first step of a record is linear). A linear model leaves an ``h^2``-order attitude residual
after every roll manoeuvre (``h^2/12 int omega x d omega/dt``: 4e-8 rad per 25 deg roll-in at
100 Hz, i.e. decimetres per hour); the quadratic one leaves ~1e-11 rad. The body rotation over
``[t_k, t_k + tau]`` is the rotation vector of that rate to second order (Bortz,
``phi = alpha + 1/2 int alpha x omega``, coning integral in closed form). The specific force in
``i_k`` is integrated with Simpson's rule from its values at ``t_k``, ``t_k + h/2`` and
``t_{k+1}`` (each rotated with the body attitude at that instant: the sculling-corrected
velocity increment); the position uses the matching weights of ``int (h - tau) a dtau``.
Gravitation enters linearly in ``i_k`` between its values at both ends (trapezoid); the value
at the far end is evaluated at a predicted position (predictor-corrector; the predictor's
position differs from the final one by ~1e-10 m, a gravitation change of ~1e-15 m/s^2).

Position, velocity and attitude are advanced by small increments (``r + dr``, ``C + dC`` with
the Earth and body rotations formed without their identity parts), so that an ECEF quantity
such as ``Omega r`` (465 m/s) is never rounded, and a vehicle at rest stays at rest to
rounding. ``C_eb`` is re-orthonormalised when ``|C^T C - I|`` exceeds 1e-13.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from aidnav.earth import OMEGA_IE_RAD_PER_S
from aidnav.gravity.gradiometry import integrate_step
from aidnav.gravity.packed import gravitation_at

KIND_FIELD = 0
"""Gravity source code: gravitation evaluated from a packed field at the INS position."""
KIND_GRADIOMETER = 1
"""Gravity source code: gravitation integrated from gradiometer tensors along the INS path."""
FRAME_BODY = 0
"""Gradient-tensor frame code: tensors are in body axes (rotated with the INS attitude)."""
FRAME_INERTIAL = 1
"""Gradient-tensor frame code: tensors are in ECI axes (rotated with ``C_ei(t)``)."""


@njit(cache=True)
def _cross_into(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True)
def _matvec_into(A, x, out):
    for i in range(3):
        out[i] = A[i, 0] * x[0] + A[i, 1] * x[1] + A[i, 2] * x[2]


@njit(cache=True)
def _matmul_into(A, B, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@njit(cache=True)
def _rotvec_delta_into(phi, out):
    """Rodrigues minus identity, ``exp([phi x]) - I`` for a rotation vector [rad], series-safe near zero.

    The identity is left out so that small rotations compose without rounding ``1 + tiny``.
    """
    x2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    if x2 < 1e-8:
        a = 1.0 - x2 / 6.0 * (1.0 - x2 / 20.0)
        b = 0.5 - x2 / 24.0 * (1.0 - x2 / 30.0)
    else:
        x = np.sqrt(x2)
        a = np.sin(x) / x
        b = (1.0 - np.cos(x)) / x2
    # a K + b K K with K = [phi x], K K = phi phi^T - |phi|^2 I
    for i in range(3):
        for j in range(3):
            out[i, j] = b * phi[i] * phi[j]
        out[i, i] -= b * x2
    out[0, 1] -= a * phi[2]
    out[0, 2] += a * phi[1]
    out[1, 0] += a * phi[2]
    out[1, 2] -= a * phi[0]
    out[2, 0] -= a * phi[1]
    out[2, 1] += a * phi[0]


@njit(cache=True)
def _quadratic_into(y_km1, y_k, y_kp1, h0, h, b, c):
    """Coefficients of ``y(tau) = y_k + b tau + c tau^2`` through ``(-h0, y_km1), (0, y_k), (h, y_kp1)``.

    ``h0 <= 0`` means no earlier sample: the line through the last two (``c = 0``).
    """
    for i in range(3):
        d1 = (y_kp1[i] - y_k[i]) / h
        if h0 > 0.0:
            c[i] = (d1 - (y_k[i] - y_km1[i]) / h0) / (h + h0)
        else:
            c[i] = 0.0
        b[i] = d1 - c[i] * h


@njit(cache=True)
def _rotvec_into(a, b, c, T, tmp, tmp2, phi):
    """Rotation vector over ``[0, T]`` of the rate ``omega(tau) = a + b tau + c tau^2`` (body axes).

    Bortz to second order, ``phi = alpha + 1/2 int alpha x omega``, with the coning integral in
    closed form: ``a x b T^3/12 + a x c T^4/12 + b x c T^5/60`` (``a x b`` gives the classical
    ``h^2/12 omega_k x omega_{k+1}`` of a linear rate).
    """
    T2 = T * T
    _cross_into(a, b, tmp)
    _cross_into(a, c, tmp2)
    for i in range(3):
        phi[i] = T * (a[i] + T * (b[i] / 2.0 + T * c[i] / 3.0)) + T2 * T / 12.0 * (tmp[i] + T * tmp2[i])
    _cross_into(b, c, tmp)
    for i in range(3):
        phi[i] += T2 * T2 * T / 60.0 * tmp[i]


@njit(cache=True)
def _rz(angle):
    """``R_z(angle)``: ``C_ie(t) = R_z(omega t)`` maps ECEF to ECI coordinates."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.eye(3)
    R[0, 0] = c
    R[0, 1] = -s
    R[1, 0] = s
    R[1, 1] = c
    return R


@njit(cache=True)
def gradient_e(t_s, C_eb, grad_t_s, grad_T, grad_frame):
    """Gravitation tensor in ECEF at ``t_s`` from tensors given at ``grad_t_s`` (linear in time).

    ``grad_T`` holds the compensated tensors in body axes (``grad_frame == FRAME_BODY``,
    rotated with ``C_eb``) or in ECI axes (``FRAME_INERTIAL``, rotated with ``C_ei(t_s)``).
    """
    j = np.searchsorted(grad_t_s, t_s)
    if j < 1:
        j = 1
    if j > grad_t_s.shape[0] - 1:
        j = grad_t_s.shape[0] - 1
    u = (t_s - grad_t_s[j - 1]) / (grad_t_s[j] - grad_t_s[j - 1])
    T = (1.0 - u) * grad_T[j - 1] + u * grad_T[j]
    if grad_frame == FRAME_BODY:
        R = C_eb
    else:
        R = _rz(-OMEGA_IE_RAD_PER_S * t_s)
    return R @ T @ R.T


@njit(cache=True)
def propagate(
    t0_s,
    r_e,
    v_e,
    C_eb,
    f_prev_b,
    w_prev_b,
    f_km1_b,
    w_km1_b,
    dt_km1,
    gamma_e,
    Gamma_e,
    t_s,
    f_b,
    omega_ib_b,
    kind,
    packed,
    grad_t_s,
    grad_T,
    grad_frame,
    rule_code,
    out_r_e,
    out_v_e,
    out_C_eb,
    out_f_e,
    out_gamma_e,
):
    """Propagate the carried state over the samples ``t_s, f_b, omega_ib_b`` (all after ``t0_s``).

    The state arrays ``r_e, v_e, C_eb`` (navigation), ``f_prev_b, w_prev_b`` (the IMU sample at
    ``t0_s``), ``gamma_e`` (gravitation at ``r_e``) and ``Gamma_e`` (gravitation tensor at
    ``t0_s``, gradiometer source only) are updated in place; the state at each sample is written
    to the ``out_*`` arrays (``out_f_e = C_eb f_b`` at the sample). ``f_km1_b, w_km1_b`` (updated
    in place) are the sample before, ``dt_km1`` its time step (``<= 0``: none, the first step is
    linear). Returns the new state time and ``dt_km1``.

    Position and velocity are advanced by increments (``r_new = r + dr``) so that no large
    inertial quantity (``Omega r`` is ~465 m/s) is formed and rounded.
    """
    w = OMEGA_IE_RAD_PER_S
    omega_ie = np.array([0.0, 0.0, w])
    v3 = np.empty((17, 3))  # scratch vectors
    bw, cw, bf, cf, tmp, phi, a0, am, a1 = v3[0], v3[1], v3[2], v3[3], v3[4], v3[5], v3[6], v3[7], v3[8]
    wr, dr, dv, g1, gm, r_pred, fm, tmp2 = v3[9], v3[10], v3[11], v3[12], v3[13], v3[14], v3[15], v3[16]
    m33 = np.empty((6, 3, 3))  # scratch matrices
    R, C_m, C_1, CtC, Gamma_new, dC = m33[0], m33[1], m33[2], m33[3], m33[4], m33[5]
    for n in range(t_s.shape[0]):
        t1 = t_s[n]
        h = t1 - t0_s
        w1 = omega_ib_b[n]
        f1 = f_b[n]
        # quadratic in tau = t - t_k through the samples k-1, k, k+1 (linear on a first step)
        _quadratic_into(w_km1_b, w_prev_b, w1, dt_km1, h, bw, cw)
        _quadratic_into(f_km1_b, f_prev_b, f1, dt_km1, h, bf, cf)
        for i in range(3):
            fm[i] = f_prev_b[i] + 0.5 * h * bf[i] + 0.25 * h * h * cf[i]
        # body rotation (inertial) to the mid point and the end
        _rotvec_into(w_prev_b, bw, cw, 0.5 * h, tmp, tmp2, phi)
        _rotvec_delta_into(phi, R)
        _matmul_into(C_eb, R, C_m)
        C_m += C_eb  # C_{i_k b}(t_k + h/2)
        _rotvec_into(w_prev_b, bw, cw, h, tmp, tmp2, phi)
        _rotvec_delta_into(phi, R)
        _matmul_into(C_eb, R, dC)  # body-rotation part of the attitude increment
        C_1[:, :] = C_eb
        C_1 += dC  # C_{i_k b}(t_{k+1})
        _matvec_into(C_eb, f_prev_b, a0)
        _matvec_into(C_m, fm, am)
        _matvec_into(C_1, f1, a1)
        # Earth rotation over the step: C_{e(t_{k+1}) i_k} = R_z(-w h) = I + E,
        # E = [[c - 1, s, 0], [-s, c - 1, 0], [0, 0, 0]], c - 1 formed without cancellation
        s = np.sin(w * h)
        c = np.cos(w * h)
        cm1 = -2.0 * np.sin(0.5 * w * h) ** 2
        for j in range(3):
            x, y = C_1[0, j], C_1[1, j]
            dC[0, j] += cm1 * x + s * y
            dC[1, j] += -s * x + cm1 * y
        # C_eb(t_{k+1}) = C_eb + dC: the two rotations cancel without rounding at rest
        C_eb += dC
        # re-orthonormalise (C <- C - C (C^T C - I) / 2) once the defect exceeds 1e-13
        defect = 0.0
        for i in range(3):
            for j in range(3):
                CtC[i, j] = C_eb[0, i] * C_eb[0, j] + C_eb[1, i] * C_eb[1, j] + C_eb[2, i] * C_eb[2, j]
            CtC[i, i] -= 1.0
            for j in range(3):
                defect = max(defect, abs(CtC[i, j]))
        if defect > 1e-13:
            _matmul_into(C_eb, CtC, dC)
            C_eb -= 0.5 * dC
        _cross_into(omega_ie, r_e, wr)
        # predictor: gravitation held at its start value; dr = r_i(t_{k+1}) - r_e(t_k) in i_k
        for i in range(3):
            dr[i] = h * (v_e[i] + wr[i]) + (h * h / 6.0) * (a0[i] + 2.0 * am[i] + 3.0 * gamma_e[i])
        r_pred[0] = r_e[0] + cm1 * r_e[0] + s * r_e[1] + c * dr[0] + s * dr[1]
        r_pred[1] = r_e[1] - s * r_e[0] + cm1 * r_e[1] - s * dr[0] + c * dr[1]
        r_pred[2] = r_e[2] + dr[2]
        if kind == KIND_FIELD:
            gamma_new = gravitation_at(r_pred, packed)
        else:
            Gamma_new[:, :] = gradient_e(t1, C_eb, grad_t_s, grad_T, grad_frame)
            for i in range(3):
                tmp[i] = r_pred[i] - r_e[i]
            gamma_new = integrate_step(gamma_e, Gamma_e, Gamma_new, tmp, rule_code)
        # gravitation at t_{k+1} in i_k coordinates, linear in time across the step
        g1[0] = c * gamma_new[0] - s * gamma_new[1]
        g1[1] = s * gamma_new[0] + c * gamma_new[1]
        g1[2] = gamma_new[2]
        for i in range(3):
            gm[i] = 0.5 * (gamma_e[i] + g1[i])
            dv[i] = (h / 6.0) * (a0[i] + 4.0 * am[i] + a1[i] + gamma_e[i] + 4.0 * gm[i] + g1[i])
            dr[i] = h * (v_e[i] + wr[i]) + (h * h / 6.0) * (a0[i] + 2.0 * am[i] + gamma_e[i] + 2.0 * gm[i])
        # back to ECEF at t_{k+1}: r = C_ei (r_e + dr), v = C_ei (v_e + dv - Omega dr)
        _cross_into(omega_ie, dr, tmp)
        for i in range(3):
            tmp[i] = v_e[i] + dv[i] - tmp[i]
        v_e[0] = c * tmp[0] + s * tmp[1]
        v_e[1] = -s * tmp[0] + c * tmp[1]
        v_e[2] = tmp[2]
        tmp[0] = cm1 * r_e[0] + s * r_e[1] + c * dr[0] + s * dr[1]
        tmp[1] = -s * r_e[0] + cm1 * r_e[1] - s * dr[0] + c * dr[1]
        tmp[2] = dr[2]
        if kind == KIND_GRADIOMETER:
            # the integrator steps with the final increment; Gamma_new does not depend on r
            gamma_new = integrate_step(gamma_e, Gamma_e, Gamma_new, tmp, rule_code)
            Gamma_e[:, :] = Gamma_new
        for i in range(3):
            r_e[i] += tmp[i]
            gamma_e[i] = gamma_new[i]
            f_km1_b[i] = f_prev_b[i]
            w_km1_b[i] = w_prev_b[i]
            f_prev_b[i] = f1[i]
            w_prev_b[i] = w1[i]
        dt_km1 = h
        t0_s = t1
        out_r_e[n] = r_e
        out_v_e[n] = v_e
        out_C_eb[n] = C_eb
        _matvec_into(C_eb, f1, out_f_e[n])
        out_gamma_e[n] = gamma_e
    return t0_s, dt_km1
