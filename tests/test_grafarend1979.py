"""The 1979 report's studies: report mode against the printed numbers, correct mode against
independent computations (complex-step Jacobians of the navigation recursion, brute-force
double sums, a Monte Carlo), and the JSON contract of ``aidnav studies grafarend1979``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from aidnav.studies import grafarend1979_quant as quant
from aidnav.studies import grafarend1979_sim1 as sim1
from aidnav.studies import grafarend1979_sim2 as sim2
from aidnav.studies.grafarend1979 import JSON_NAME, run_studies, studies_grafarend1979_command
from aidnav.studies.grafarend1979_model import (
    FOUR_POINT_7_3_8,
    THREE_POINT,
    THREE_POINT_AS_PRINTED_7_3_7,
    GroundValues,
    inputs_sim1,
    inputs_sim2,
    point3_covariance,
    traverse_exact,
    traverse_variance_only,
)
from aidnav.errors import ConfigError

# --------------------------------------------------------------------------- the report's printed values
# Typed by hand from shared/reference/grafarend-1979-report.txt (section 5.3, Table 3).

TABLE3 = [  # point, sigma_X^2, sigma_Y^2, sigma_Z^2 [m^2]
    (3, "0.000016", "0.000016", "0.003314"),
    (4, "0.000080", "0.000080", "0.016570"),
    (5, "0.000352", "0.000352", "0.072908"),
    (6, "0.001504", "0.001504", "0.3115"),
    (7, "0.006384", "0.006384", "1.3222"),
    (8, "0.02706", "0.02706", "5.6036"),
    (9, "0.1146", "0.1146", "23.7399"),
    (10, "0.4855", "0.4855", "100.5665"),
    (11, "2.0566", "2.0566", "426.0092"),
    (12, "8.7095", "8.7095", "1804.6066"),
    (13, "36.8966", "36.8965", "7644.4123"),
]
# Entries the report's hand-fed chain got from mistyped inputs (see the study document):
TABLE3_SLIPS = {(12, 1), (12, 2), (13, 1), (13, 2), (13, 3)}

# Section 5.3 sweeps: value -> (var X, cov XY, var Y, cov XZ, cov YZ, var Z), the report's print order.
BASE = ("5.0240", "0.0040", "5.0240", "0.0400", "0.0400", "5.4201")
SWEEPS_PRINTED = {
    "var_Gx_m2s4": {
        0.02: ("5.0340",) + BASE[1:],
        0.05: ("5.0640",) + BASE[1:],
        0.10: ("5.1140",) + BASE[1:],
        0.20: ("5.2104",) + BASE[1:],
        0.50: ("5.5140",) + BASE[1:],
    },
    "var_Gz_m2s4": {
        0.02: BASE[:5] + ("5.4301",),
        0.05: BASE[:5] + ("5.4601",),
        0.10: BASE[:5] + ("5.5101",),
        0.20: BASE[:5] + ("5.6101",),
        0.50: BASE[:5] + ("5.9101",),
    },
    "var_X1_m2": {v: (x,) + BASE[1:] for v, x in ((0.01, "4.0340"), (0.05, "4.0740"), (0.10, "4.1240"), (0.50, "4.5240"), (2.0, "6.0240"), (5.0, "9.0240"))},
    "var_X2_m2": {v: (x,) + BASE[1:] for v, x in ((0.01, "1.0640"), (0.05, "1.2240"), (0.10, "1.4240"), (0.50, "3.0240"), (2.0, "9.0240"), (5.0, "21.0240"))},
    "var_Z1_m2": {v: BASE[:5] + (z,) for v, z in ((0.01, "4.4301"), (0.05, "4.4701"), (0.10, "4.5201"), (0.50, "4.9201"), (2.0, "6.4201"), (5.0, "9.4201"))},
    "var_Z2_m2": {v: BASE[:5] + (z,) for v, z in ((0.01, "1.4601"), (0.05, "1.6201"), (0.10, "1.8201"), (0.50, "3.4201"), (2.0, "9.4201"), (5.0, "21.4201"))},
    "var_P12_m2": {
        0.01: ("0.0740", "0.0040", "0.0740", "0.0400", "0.0400", "0.4701"),
        0.10: ("0.5240", "0.0040", "0.5240", "0.0400", "0.0400", "0.9201"),
        0.50: ("2.5240", "0.0040", "2.5240", "0.0400", "0.0400", "2.9201"),
        2.00: ("10.0240", "0.0040", "10.0240", "244.0042", "244.0225", "4882.5818"),
    },
    "var_Gyy_E2": {
        10.0: ("5.0241", "0.0040", "5.0241", "0.0400", "0.0400", "5.4202"),
        50.0: ("5.0240", "0.0040", "5.0245", "0.0400", "0.0402", "5.4207"),
        100.0: ("5.0240", "0.0040", "5.0250", "0.0400", "0.0405", "5.4213"),
        1000.0: ("5.0240", "0.0040", "5.0340", "0.0400", "0.0450", "5.4326"),
    },
    "var_dt_s2": {
        0.001: BASE,
        0.05: ("5.2200", "0.2000", "5.2200", "1.9938", "1.9998", "25.0213"),
        0.1: ("5.4199", "0.3999", "5.4200", "3.9995", "3.9998", "45.0225"),
        0.5: ("7.0194", "1.9996", "7.0197", "19.9976", "19.9991", "205.0321"),
    },
    "Ax_ms2": {
        0.01: ("5.0211", "0.0020", "5.0240", "0.0204", "0.0400", "5.4201"),
        0.02: ("5.0211", "0.0021", "5.0240", "0.0208", "0.0400", "5.4201"),
        0.05: ("5.0212", "0.0022", "5.0240", "0.0220", "0.0400", "5.4201"),
        0.10: ("5.0215", "0.0024", "5.0240", "0.0240", "0.0400", "5.4201"),
    },
}
# Printed entries that no consistent matrix gives, read as print/scan slips (study document, "sweeps"):
SWEEP_SLIPS = {
    ("var_Gx_m2s4", 0.20, 0),  # 5.2104 in a column rising 1:1 (5.2140)
    ("var_P12_m2", 2.00, 3), ("var_P12_m2", 2.00, 4), ("var_P12_m2", 2.00, 5),  # another run's numbers
    ("var_Gyy_E2", 10.0, 0),  # var X moves nowhere else in this sweep
    ("var_dt_s2", 0.05, 3),  # 1.9938 against 0.2000 and 1.9998 (D_X D_Z = 40.00)
    ("var_dt_s2", 0.05, 4),  # 1.9998: D_Y D_Z * 0.05 is 1.99991 by the same row's 0.1 and 0.5 entries
}  # fmt: skip


def _half_unit(text: str) -> float:
    """Half a unit of the last printed digit, plus a rounding allowance."""
    decimals = len(text.split(".")[1])
    return 0.5 * 10.0**-decimals * (1.0 + 1e-6) + 1e-12


# --------------------------------------------------------------------------- report mode vs the print


def test_table3_report_reproduces_the_printed_table():
    rows = sim1.table3("report")
    assert [r[0] for r in rows] == list(range(3, 14))
    for row, printed in zip(rows, TABLE3):
        for axis in (1, 2, 3):
            value, text = row[axis], printed[axis]
            if (printed[0], axis) in TABLE3_SLIPS:
                assert value == pytest.approx(float(text), rel=3e-4)
            else:
                assert abs(value - float(text)) <= _half_unit(text), (printed[0], axis, value, text)


def test_table3_follows_the_variance_only_law():
    """var_i = 4 var_{i-1} + var_{i-2} + q with the fed (printed) values, q = var_3."""
    rows = np.asarray(sim1.table3("report"))
    fed = np.vstack([np.zeros((2, 3)), np.where(rows[:, 1:] < 0.1, np.round(rows[:, 1:], 6), np.round(rows[:, 1:], 4))])
    q = rows[0, 1:]
    for k in range(1, len(rows)):
        np.testing.assert_allclose(rows[k, 1:], 4 * fed[k + 1] + fed[k] + q, rtol=1e-6)  # q drifts with the track


def test_report_point3_q_is_the_dt_and_sensor_terms():
    """Hand value: q_X = (2 dt f_X)^2 sigma_dt^2 + dt^4 (sigma_A^2 + sigma_G^2) + gradient terms."""
    g = GroundValues(var_P1_m2=(0, 0, 0), var_P2_m2=(0, 0, 0))
    var = traverse_variance_only(g, inputs_sim1(g, "report"), THREE_POINT, 3)
    fx = 0.1 + 0.5 + 30.0 * (-1500.0 - 0.2 - 15.0) * 1e-9  # A + G + Gamma (P2 - P1), "1 E" = 1e-9 s^-2
    fy = 0.1 + 0.5 + 30.0 * (-0.2 - 1500.0 + 0.05) * 1e-9
    fz = 0.1 + 9.0 + 30.0 * (-15.0 + 0.05 + 3000.0) * 1e-9
    grad = [(0.1**2 * 30.0) ** 2 * k * 1e-9 for k in (3, 3, 4)]  # XX XY XZ | XY YY YZ | XZ YZ ZZ(2 E^2)
    q = [(2 * 0.1 * f) ** 2 * 1e-3 + 0.1**4 * 0.02 + gq for f, gq in zip((fx, fy, fz), grad)]
    np.testing.assert_allclose(var[2], q, rtol=1e-6)


@pytest.mark.parametrize("param", sorted(SWEEPS_PRINTED))
def test_point3_sweeps_report_reproduce_the_printed_values(param):
    rows = {r[0]: r[1:] for r in sim1.sweep_covariance(param, "report")}
    assert sorted(rows) == sorted(SWEEPS_PRINTED[param])
    for value, printed in SWEEPS_PRINTED[param].items():
        for k, text in enumerate(printed):
            if (param, value, k) in SWEEP_SLIPS:
                continue
            assert abs(rows[value][k] - float(text)) <= _half_unit(text), (param, value, k, rows[value][k], text)


def test_contribution_traverses_report_by_hand():
    """Accelerometers only: q = dt^4 sigma_A^2 = 1e-6 m^2, growth by the 4-1 law; gradiometers only:
    q = (dt^2 * 30 m)^2 * n * 1e-9 s^-4 with n = 3 gradients in X (and 4 E^2 in Z: XZ, YZ, ZZ = XX+YY)."""
    acc = np.asarray(sim1.contribution_traverse("acc", "report"))
    law = [1.0, 5.0, 22.0, 94.0, 399.0, 1691.0, 7164.0, 30348.0]
    np.testing.assert_allclose(acc[:, 1], np.asarray(law) * 1e-6, rtol=1e-9)
    np.testing.assert_allclose(acc[:, 3], np.asarray(law) * 1e-6, rtol=1e-9)
    grad = np.asarray(sim1.contribution_traverse("grad", "report", units="report"))
    c2 = (0.1**2 * 30.0) ** 2
    np.testing.assert_allclose(grad[0, 1:], [3 * c2 * 1e-9, 3 * c2 * 1e-9, 4 * c2 * 1e-9], rtol=1e-9)
    grad_c = np.asarray(sim1.contribution_traverse("grad", "report", units="correct"))
    np.testing.assert_allclose(grad_c[:, 1:], grad[:, 1:] * 1e-9, rtol=1e-6)  # 1 E^2 = 1e-18, not 1e-9
    # the report's "about 7 %" at point 10: accelerometers against the whole budget, X channel
    total = np.asarray(sim1.table3("report"))
    assert acc[-1, 1] / total[7, 1] == pytest.approx(0.0625, abs=0.003)


def test_dt_study_break_points_are_the_reports():
    """7.4 a): break points at points 10, 11 and 13 for dt = 0.1, 0.05, 0.01 s."""
    assert sim2.dt_study()["break_point"]["report"] == {"0.1": 10, "0.05": 11, "0.01": 13}


def test_dt_study_first_traverse_is_table3():
    rows = [r for r in sim2.dt_study()["report"] if r[0] == 0.1]
    for row, printed in zip(rows, TABLE3[:9]):
        for axis in (1, 2, 3):
            assert abs(row[axis + 1] - float(printed[axis])) <= _half_unit(printed[axis])


def test_simulation2_parameter_counts():
    """Report: 36 parameters (30 per step + 6 coordinates), eps_XY absent; correct: 37."""
    g = GroundValues()
    rep, cor = inputs_sim2(g, "report"), inputs_sim2(g, "correct")
    assert len(rep.names) + 6 == 36 and "eXY" not in rep.names
    assert len(cor.names) + 6 == 37
    assert not rep.persistent.any()
    assert set(np.asarray(cor.names)[cor.persistent]) == {
        "aX", "aY", "aZ", "bX", "bY", "bZ", "eXY", "eXZ", "eYX", "eYZ", "eZX", "eZY", "mX", "mY", "mZ",
    }  # fmt: skip


def test_multipoint_report_follows_its_variance_law():
    """7.3.8 variance-only: var_i = 16 var_{i-2} + 16 var_{i-3} + var_{i-4} + q, points 1-4 known."""
    rows = np.asarray(sim2.multipoint_study()["report"])
    assert rows[0, 0] == 5
    var = np.vstack([np.zeros((4, 3)), rows[:, 1:]])
    fed = np.where(var < 0.1, np.round(var, 6), np.round(var, 4))  # chained as printed, like Table 3
    q = var[4]
    for i in range(5, var.shape[0]):
        np.testing.assert_allclose(var[i], 16 * fed[i - 2] + 16 * fed[i - 3] + fed[i - 4] + q, rtol=1e-6)
    # its first point carries four times the three-point q (2 dt^2 instead of dt^2)
    t3 = np.asarray(sim2.dt_study()["report"])
    np.testing.assert_allclose(q, 4 * t3[0, 2:], rtol=1e-3)


# --------------------------------------------------------------------------- correct mode vs independent oracles


def _sensed(A, a, b, u, e, m):
    """Sensed acceleration T diag(1+a) A + b + u, T of eq. 7.3.2 written as I + skew-like parts."""
    E = np.array([[0, -e["XZ"], e["XY"]], [e["YZ"], 0, -e["YX"]], [-e["ZY"], e["ZX"], 0]])
    M = np.array([[0, -m[2], m[1]], [m[2], 0, -m[0]], [-m[1], m[0], 0]])
    return (np.eye(3) + E + M) @ (A * (1 + a)) + b + u


def _simulate(x, g: GroundValues, rule, n_points, names, persistent):
    """Positions of points 1..n_points (origin at P1) from the stacked input perturbations ``x``.

    ``x`` = persistent inputs, then per step the white inputs; the recursion is evaluated
    directly, so complex ``x`` gives complex-step derivatives.
    """
    names = list(names)
    pers = [n for n, p in zip(names, persistent) if p]
    white = [n for n, p in zip(names, persistent) if not p]
    c = dict(zip(pers, x[: len(pers)]))
    P = [np.zeros(3, dtype=complex)]
    step = np.asarray(g.P2_m) - np.asarray(g.P1_m)
    for i in range(1, rule.n_known):
        P.append(P[-1] + step)
    k0 = len(pers)
    for _ in range(rule.n_known, n_points):
        w = dict(zip(white, x[k0 : k0 + len(white)]))
        k0 += len(white)
        v = {**c, **w}
        dt = g.dt_s + v["dt"]
        A = np.asarray(g.A_ms2) + np.array([v["AX"], v["AY"], v["AZ"]])
        G = np.asarray(g.G_ms2) + np.array([v["GX"], v["GY"], v["GZ"]])
        gam = dict(zip(("XX", "XY", "XZ", "YY", "YZ", "ZZ"), np.asarray(g.gradient_E) * 1e-9))
        gam = {k: gam[k] + v["G" + k] for k in gam}
        Gam = np.array([[gam["XX"], gam["XY"], gam["XZ"]], [gam["XY"], gam["YY"], gam["YZ"]], [gam["XZ"], gam["YZ"], gam["ZZ"]]])
        z = lambda key: v.get(key, 0.0)  # noqa: E731
        Aa = _sensed(
            A,
            np.array([z("aX"), z("aY"), z("aZ")]),
            np.array([z("bX"), z("bY"), z("bZ")]),
            np.array([z("uX"), z("uY"), z("uZ")]),
            {k: z("e" + (k if k != "XY" or "eXY" in names else "XZ")) for k in ("XY", "XZ", "YX", "YZ", "ZX", "ZY")},
            np.array([z("mX"), z("mY"), z("mZ")]),
        )
        new = rule.kappa * dt**2 * (Aa + G + Gam @ (P[-1] - P[-2]))
        for lag, K in enumerate(rule.lag_coeffs, start=1):
            new = new + K * P[-lag]
        P.append(new)
    return np.array(P)


def _batch_covariance(g, inputs, rule, n_points):
    """Sigma of every point by one big complex-step Jacobian of the whole traverse."""
    pers = inputs.persistent if inputs.persistent.size else np.zeros(len(inputs.names), dtype=bool)
    n_steps = n_points - rule.n_known
    n_in = int(pers.sum()) + n_steps * int((~pers).sum())
    J = np.zeros((n_points * 3, n_in))
    for k in range(n_in):
        x = np.zeros(n_in, dtype=complex)
        x[k] = 1e-30j
        J[:, k] = (_simulate(x, g, rule, n_points, inputs.names, pers).imag / 1e-30).ravel()
    cp = inputs.cov[np.ix_(pers, pers)]
    cw = inputs.cov[np.ix_(~pers, ~pers)]
    S_in = np.zeros((n_in, n_in))
    npers = int(pers.sum())
    S_in[:npers, :npers] = cp
    for s in range(n_steps):
        o = npers + s * cw.shape[0]
        S_in[o : o + cw.shape[0], o : o + cw.shape[0]] = cw
    S = J @ S_in @ J.T
    return np.array([S[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] for i in range(n_points)])


@pytest.mark.parametrize(
    ("sim", "rule", "n_points"),
    [("sim1", THREE_POINT, 13), ("sim2", THREE_POINT, 11), ("sim2", FOUR_POINT_7_3_8, 12), ("sim2", THREE_POINT_AS_PRINTED_7_3_7, 11)],
)
def test_exact_propagation_matches_batch_jacobian(sim, rule, n_points):
    g = GroundValues(var_P1_m2=(0, 0, 0), var_P2_m2=(0, 0, 0))
    inputs = inputs_sim1(g, "correct") if sim == "sim1" else inputs_sim2(g, "correct")
    if rule is THREE_POINT_AS_PRINTED_7_3_7:
        inputs = inputs_sim2(g, "report")  # the report's covariance study: its inputs, its recursion
    exact = traverse_exact(g, inputs, rule, n_points)
    batch = _batch_covariance(g, inputs, rule, n_points)
    for i in range(rule.n_known, n_points):
        scale = np.sqrt(np.outer(np.diag(batch[i]), np.diag(batch[i])))
        np.testing.assert_allclose(exact[i] / scale, batch[i] / scale, atol=1e-9)


def test_correct_point3_matches_complex_step_with_laplace():
    """Point 3 with 5 observed gradients and G_ZZ = -G_XX - G_YY, coordinates of points 1, 2 random."""
    g = GroundValues()
    names = ["dt", "AX", "AY", "AZ", "GX", "GY", "GZ", "XX", "XY", "XZ", "YY", "YZ", "X1", "Y1", "Z1", "X2", "Y2", "Z2"]
    var = [1e-3, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01] + [1e-18] * 5 + [1.0] * 6

    def point3(x):
        v = dict(zip(names, x))
        dt = 0.1 + v["dt"]
        P1 = np.array([v["X1"], v["Y1"], v["Z1"]])
        P2 = np.array([30.0, 30.0, 30.0]) + np.array([v["X2"], v["Y2"], v["Z2"]])
        xx, xy, xz, yy, yz = (np.array(g.gradient_E[:5]) * 1e-9 + np.array([v[k] for k in ("XX", "XY", "XZ", "YY", "YZ")]))
        Gam = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, -xx - yy]])
        A = 0.1 + np.array([v["AX"], v["AY"], v["AZ"]])
        G = np.array([0.5, 0.5, 9.0]) + np.array([v["GX"], v["GY"], v["GZ"]])
        return dt**2 * (A + G + Gam @ (P2 - P1)) + 2 * P2 - P1

    J = np.zeros((3, len(names)))
    for k in range(len(names)):
        x = np.zeros(len(names), dtype=complex)
        x[k] = 1e-30j
        J[:, k] = point3(x).imag / 1e-30
    np.testing.assert_allclose(point3_covariance(g, "correct"), J @ np.diag(var) @ J.T, rtol=1e-9, atol=1e-15)


def test_correct_traverse_monte_carlo():
    """Seeded draws of the sim I inputs through the nonlinear recursion: the variances within their
    sampling band. sigma_dt is 1e-4 s here: Table 2's 0.032 s on a 0.1 s interval is no longer a
    small perturbation (dt^2 is quadratic), and the linear propagation is the small-error limit."""
    g = GroundValues(var_P1_m2=(0, 0, 0), var_P2_m2=(0, 0, 0), var_dt_s2=1e-8)
    inputs = inputs_sim1(g, "correct")
    n_points, n_mc = 13, 4000
    rng = np.random.default_rng(1979)
    w, V = np.linalg.eigh(inputs.cov)  # singular: G_ZZ = -G_XX - G_YY
    L = V * np.sqrt(np.clip(w, 0.0, None))
    n_steps = n_points - 2
    draws = (L @ rng.standard_normal((inputs.cov.shape[0], n_steps * n_mc))).T.reshape(n_mc, n_steps * inputs.cov.shape[0])
    pers = np.zeros(len(inputs.names), dtype=bool)
    finals = np.array([_simulate(d.astype(complex), g, THREE_POINT, n_points, inputs.names, pers)[-1].real for d in draws[:, :]])
    nominal = _simulate(np.zeros(draws.shape[1], dtype=complex), g, THREE_POINT, n_points, inputs.names, pers)[-1].real
    err = finals - nominal
    exact = traverse_exact(g, inputs, THREE_POINT, n_points)[-1]
    sample = err.T @ err / n_mc  # zero-mean errors: the draws are zero-mean and the model nearly linear
    # chi-square band of a variance estimate from n_mc draws: +-5 sigma = 5 sqrt(2/n)
    np.testing.assert_allclose(np.diag(sample), np.diag(exact), rtol=5 * np.sqrt(2 / n_mc))
    # the report's variance-only Z at point 13 is thousands of times the exact one (Table 2 values)
    assert sim1.table3("report")[-1][3] > 1000 * sim1.table3("correct")[-1][3]


# --------------------------------------------------------------------------- quantization


def _twins1(nn, dt, sa, sg):
    """TWINS1 transcribed loop by loop, with FORTRAN-66 DO semantics (a loop runs at least once)
    and its unassigned INM (here 0, as an uninitialised integer): returns S for IN = 3..NN."""
    sa2, sg2 = sa**2, sg**2
    inm = 0
    out = {}
    for IN in range(3, nn + 1):
        x = 0.0
        for IM in range(2, max(inm, 2) + 1):
            for IR in range(2, max(inm, 2) + 1):
                x += (IN - IM) * (IN - IR) * np.exp(-abs(dt * (IM - IR)) / 1e-3)
        y = 0.0
        for IM in range(2, max(inm, 2) + 1):
            for IR in range(2, max(inm, 2) + 1):
                for IK in range(2, IM + 1):
                    for IP in range(2, IR + 1):
                        y += (IN - IM) * (IN - IR) * np.exp(-abs(dt * (IK - IP)) / 1e-3)
        out[IN] = dt**4 * (sa2 * x + sg2 * y)
    return out


def test_quantization_report_is_twins1():
    ref = _twins1(40, 0.1, 0.01, 1e-9)
    for n, s in ref.items():
        assert quant.variance("report", n, 0.1, 0.01) == pytest.approx(s, rel=1e-12)
    # and the DESIGN fact: dt^4 sigma^4 (n-2)^2
    assert quant.variance("report", 602, 0.1, 0.01) == pytest.approx(0.1**4 * 0.01**2 * 600**2, rel=1e-9)


def test_quantization_correct_matches_brute_force_double_sums():
    """Eq. 6.1.15 summed term by term with correlations that matter (tau comparable to dt)."""
    dt, va, vg, ta, tg, n, s = 0.1, 0.01, 1e6, 0.07, 0.13, 12, 9
    dP2 = 3 * (300.0 * dt) ** 2
    xa = sum((n - m) * (s - r) * np.exp(-abs(m - r) * dt / ta) for m in range(2, n) for r in range(2, s))
    xg = sum(
        (n - m) * (s - r) * np.exp(-abs((k - 1) - (p - 1)) * dt / tg)
        for m in range(2, n) for r in range(2, s) for k in range(2, m + 1) for p in range(2, r + 1)
    )  # fmt: skip
    want = dt**4 * (va * xa + vg * 1e-18 * dP2 * xg)
    assert quant.covariance("correct", n, s, dt, va, vg, ta, tg) == pytest.approx(want, rel=1e-12)
    # white limit: dt^4 sigma^2 sum_{j=1}^{n-2} j^2
    assert quant.variance("correct", 50, 0.1, 0.01, var_g_E2=0.0) == pytest.approx(1e-4 * 0.01 * 48 * 49 * 97 / 6, rel=1e-4)


def test_quantization_report_covariance_keeps_the_double_sums():
    """TWINS3 assigns its loop bounds: its diagonal is sigma^4 (not sigma^2) times the full sums."""
    r = quant.covariance("report", 20, 20, 0.1, 0.01)
    c = quant.covariance("correct", 20, 20, 0.1, 0.01, var_g_E2=0.0)
    assert r == pytest.approx(c * 0.01, rel=1e-6)


def test_quantization_bad_input():
    with pytest.raises(ConfigError, match="dt_s"):
        quant.variance("correct", 10, 0.0, 0.01)
    with pytest.raises(ConfigError, match="mode"):
        quant.variance("nominal", 10, 0.1, 0.01)


# --------------------------------------------------------------------------- the command and its JSON


def _is_rows(rows, width):
    return isinstance(rows, list) and rows and all(len(r) == width and all(np.isfinite(r)) for r in rows)


def test_json_contract_and_figures(tmp_path):
    out = studies_grafarend1979_command(tmp_path, modern=False)
    on_disk = json.loads((tmp_path / JSON_NAME).read_text())
    assert on_disk["sim1"]["table3"]["report"] == out["sim1"]["table3"]["report"]
    s1 = on_disk["sim1"]
    for key in ("table3", "accel_only", "grad_only"):
        for mode in ("report", "correct"):
            assert _is_rows(s1[key][mode], 4)
    assert [r[0] for r in s1["table3"]["report"]] == list(range(3, 14))
    assert [r[0] for r in s1["accel_only"]["report"]] == list(range(3, 11))
    assert set(s1["sweeps"]) == set(sim1.SWEEPS) and all(_is_rows(v, 4) for v in s1["sweeps"].values())
    q = on_disk["quantization"]
    for mode in ("report", "correct"):
        assert _is_rows(q[mode], 4)
        assert {r[0] for r in q[mode]} == set(quant.DT_GRID_S)
        assert len(q[mode]) == len(quant.DT_GRID_S) * len(quant.VAR_A_GRID_M2S4) * len(quant.TIME_GRID_S)
    s2 = on_disk["sim2"]
    assert set(s2) == {"dt_study", "covariance_study", "multipoint"}
    assert _is_rows(s2["dt_study"]["report"], 5) and _is_rows(s2["multipoint"]["correct"], 4)
    assert on_disk["modern"] == {"skipped": True}
    for name in on_disk["figures"]:
        assert (tmp_path / name).stat().st_size > 10_000


def test_bad_mode_and_parameter_are_config_errors():
    with pytest.raises(ConfigError, match="mode"):
        sim1.table3("nominal")
    with pytest.raises(ConfigError, match="sweep parameter"):
        sim1.sweep("var_Q_m2", "report")
    with pytest.raises(ConfigError, match="only"):
        inputs_sim1(GroundValues(), "correct", only="gyro")
    with pytest.raises(ConfigError, match="dt_s"):
        GroundValues(dt_s=0.0)


def test_run_studies_needs_a_folder_for_modern():
    with pytest.raises(ConfigError, match="modern_out_dir"):
        run_studies(modern=True)


@pytest.mark.slow
def test_modern_study_short_flights(tmp_path):
    from aidnav.studies.grafarend1979_modern import MODERN_CASES, ModernCase, modern_study

    picked = [c for c in MODERN_CASES if c.name in ("perfect-imu", "nav-grade", "nav-grade-clock-1us", "ekf-baro", "ekf-no-baro")]
    short = tuple(ModernCase(c.name, c.overrides + ("scenario.duration_s=300",), c.question, c.scenario) for c in picked)
    res = modern_study(tmp_path, short)
    assert set(res["cases"]) == {c.name for c in short}
    runs = res["cases"]["perfect-imu"]["runs"]
    # a perfect IMU with the true field drifts far less than with the normal field
    assert runs["ins-truth-gravity"]["hpos_rms_m"] < 0.1 * runs["ins-normal-gravity"]["hpos_rms_m"]
    # the barometer holds the EKF's vertical channel (5 min: metres without, decimetres with)
    assert res["cases"]["ekf-baro"]["runs"]["ekf-gradiometer"]["h_rms_m"] < res["cases"]["ekf-no-baro"]["runs"]["ekf-gradiometer"]["h_rms_m"]
    claims = {f["claim"][:30] for f in res["findings"]}
    assert any(c.startswith("Kalman filtering with height") for c in claims)


def test_modern_study_flies_the_shipped_scenarios():
    """The modern study's cases name scenario files that exist in the repository."""
    from aidnav.studies.grafarend1979_modern import EKF_SCENARIO, MODERN_CASES, SCENARIO

    assert SCENARIO.is_file() and EKF_SCENARIO.is_file()
    assert all(c.scenario.is_file() for c in MODERN_CASES)
