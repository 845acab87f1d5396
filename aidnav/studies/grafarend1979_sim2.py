"""Simulation II (report section 7): the 36-parameter model (eq. 7.3.6) and the investigations of 7.4.

Eq. 7.3.6 extends the simulated navigation equation with the accelerometer error model
(7.1.13) and the first-order platform matrix T (7.3.2):

.. math::

    X_3 = \\Delta t^2 \\bigl((1+a_X) A_X + b_X + u_X - (\\varepsilon_{XZ} + m_Z) A_Y
          + (\\varepsilon_{XY} + m_Y) A_Z + G_X + \\Gamma_{X\\cdot}(P_2 - P_1)\\bigr) + 2X_2 - X_1

and likewise for Y and Z (report: ``eps_XZ`` in place of ``eps_XY``, 36 parameters).

Investigations (7.4):

a) the sampling interval dt = 0.1, 0.05, 0.01 s, sigma_dt^2 kept at 0.001 s^2;
b) the omitted covariances, eq. 7.3.7: the report propagates the full covariance of the last two
   points, but with the recursion as it prints it, ``X_i = dt^2 (...) + 2 X_{i-2} - X_{i-1}``;
c) the four-point rule, eq. 7.3.8:
   ``X_i = 2 dt^2 (A + G + Gamma (P_{i-1} - P_{i-2})) + 4 X_{i-2} - 4 X_{i-3} + X_{i-4}``.
"""

from __future__ import annotations

import numpy as np

from aidnav.studies.grafarend1979_model import (
    FOUR_POINT_7_3_8,
    THREE_POINT,
    THREE_POINT_AS_PRINTED_7_3_7,
    GroundValues,
    Recursion,
    inputs_sim2,
    traverse_exact,
    traverse_variance_only,
)

__all__ = ["DT_STUDY_S", "BREAK_VAR_Z_M2", "dt_study", "covariance_study", "multipoint_study", "break_point"]

DT_STUDY_S = (0.1, 0.05, 0.01)
"""Sampling intervals of investigation a) [s]."""
BREAK_VAR_Z_M2 = 50.0
"""var_Z [m^2] past which a traverse has "broken down" (sigma_Z about 7 m). The report names points
10, 11 and 13 for dt = 0.1, 0.05, 0.01 s; its variances there (100.6, 106.5, 76.1 m^2, the points
before at most 25.1 m^2) place its notion between 25.1 and 76.1 m^2."""


def _ground(dt_s: float = 0.1) -> GroundValues:
    return GroundValues(var_P1_m2=(0.0, 0.0, 0.0), var_P2_m2=(0.0, 0.0, 0.0)).with_dt(dt_s)


def _run(mode: str, rule: Recursion, last_point: int, dt_s: float = 0.1, *, exact_report: bool = False) -> np.ndarray:
    """Variances (points, 3) [m^2]: report variance-only (or exact if ``exact_report``), correct exact."""
    g = _ground(dt_s)
    if mode == "report" and not exact_report:
        return traverse_variance_only(g, inputs_sim2(g, "report"), rule, last_point, printed=True)
    return np.einsum("kii->ki", traverse_exact(g, inputs_sim2(g, mode), rule, last_point))


def _rows(var: np.ndarray, first: int, *lead: float) -> list[list[float]]:
    return [[*lead, i + 1, *map(float, var[i])] for i in range(first - 1, var.shape[0])]


def break_point(rows: list[list[float]]) -> int | None:
    """First point whose var_Z exceeds :data:`BREAK_VAR_Z_M2`, or None."""
    for row in rows:
        if row[-1] > BREAK_VAR_Z_M2:
            return int(row[-4])
    return None


def dt_study(last_point: int = 15) -> dict:
    """Investigation a): ``{"report"|"correct": [[dt_s, point, var_X, var_Y, var_Z], ...], "break_point": ...}``."""
    out: dict = {"dt_s": list(DT_STUDY_S)}
    for mode in ("report", "correct"):
        out[mode] = [r for dt in DT_STUDY_S for r in _rows(_run(mode, THREE_POINT, last_point, dt), 3, dt)]
    out["break_point"] = {
        mode: {str(dt): break_point([r for r in out[mode] if r[0] == dt]) for dt in DT_STUDY_S} for mode in ("report", "correct")
    }
    return out


def covariance_study(last_point: int = 13) -> dict:
    """Investigation b): the traverse with the covariances kept.

    ``report``: exact propagation of eq. 7.3.7 as printed (indices swapped);
    ``report_variance_only``: the same printed recursion without covariances;
    ``correct``: exact propagation of eq. 7.3.6 with persistent instrument errors.
    Rows ``[point, var_X, var_Y, var_Z]``.
    """
    return {
        "report": _rows(_run("report", THREE_POINT_AS_PRINTED_7_3_7, last_point, exact_report=True), 3),
        "report_variance_only": _rows(_run("report", THREE_POINT_AS_PRINTED_7_3_7, last_point), 3),
        "correct": _rows(_run("correct", THREE_POINT, last_point), 3),
    }


def multipoint_study(last_point: int = 13) -> dict:
    """Investigation c), eq. 7.3.8, points 1-4 known: rows ``[point, var_X, var_Y, var_Z]`` from point 5.

    ``report``: variance-only recursion ``16 var_{i-2} + 16 var_{i-3} + var_{i-4} + q``;
    ``correct``: exact propagation (the rule's parasitic root -1 - sqrt 2 then shows).
    """
    return {mode: _rows(_run(mode, FOUR_POINT_7_3_8, last_point), 5) for mode in ("report", "correct")}
