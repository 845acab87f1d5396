"""Simulation I (report section 5): the point-3 parameter sweeps and the space traverses.

Point-3 study (section 5.3). The report evaluates :math:`\\Sigma_Y = J^T \\Sigma_X J` (5.2.12)
once per sweep value with the 19 parameters of Table 2. Its punched derivative matrix is not in
the report; the printed sweeps pin it down entry by entry (see ``docs/studies/grafarend-1979.md``):

* the A and G rows are 1, not dt^2 = 0.01 (the sigma^2_G sweeps rise 1:1);
* the dt row is 2 f with f = (0.99985, 0.999925, 10.000302) m s^-2, i.e. ``2 dt (A + G + ...)``
  evaluated with dt = 1 s and A = (0.5, 0.5, 1.0) m s^-2 instead of Table 2's 0.1 s and 0.1 m s^-2
  (the sigma^2_Delta-t sweep; the sweep the report labels sigma^2_AX moves A_X in this row);
* each gradient enters with an effective weight whose square is 1e-5 m^2 per E^2, G_ZZ with the
  variance sigma_XX^2 + sigma_YY^2 (5.2.10c), the Z row carries half the weight of XX and YY,
  and an off-diagonal gradient counts as an independent parameter in each row (no covariance
  between the channels from it);
* the coordinate rows are -1 and 2, the (1 + dt^2 G_ii) factors being numerically 1.

``correct`` evaluates the same equations with Table 2's dt, dt^2 everywhere, 1 E^2 = 1e-18 s^-4
and the Laplace constraint. The traverses use :mod:`.grafarend1979_model`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from aidnav.studies.grafarend1979_model import (
    THREE_POINT,
    GroundValues,
    check_mode,
    inputs_sim1,
    point3_covariance,
    traverse_exact,
    traverse_variance_only,
)
from aidnav.errors import ConfigError

__all__ = [
    "REPORT_DT_ROW_F_MS2",
    "REPORT_GRADIENT_WEIGHT2_M2_PER_E2",
    "SWEEPS",
    "report_point3_covariance",
    "sweep",
    "sweep_covariance",
    "table3",
    "contribution_traverse",
]

REPORT_DT_ROW_F_MS2 = (0.99985, 0.999925, 10.000302)
"""``f`` of the report's dt row ``2 f`` [m s^-2], identified from the printed sigma^2_Delta-t sweep."""
REPORT_GRADIENT_WEIGHT2_M2_PER_E2 = 1e-5
"""Squared effective weight of one gradient in the report's point-3 runs [m^2 per E^2]."""
_REPORT_A_X_IN_DT_ROW = 0.5
"""A_X inside the report's dt row [m s^-2]; its "sigma^2_AX" sweep replaces it by the swept number."""

SWEEPS: dict[str, tuple[float, ...]] = {
    "var_Gx_m2s4": (0.02, 0.05, 0.10, 0.20, 0.50),
    "var_Gz_m2s4": (0.02, 0.05, 0.10, 0.20, 0.50),
    "var_X1_m2": (0.01, 0.05, 0.10, 0.50, 2.00, 5.00),
    "var_X2_m2": (0.01, 0.05, 0.10, 0.50, 2.00, 5.00),
    "var_Z1_m2": (0.01, 0.05, 0.10, 0.50, 2.00, 5.00),
    "var_Z2_m2": (0.01, 0.05, 0.10, 0.50, 2.00, 5.00),
    "var_P12_m2": (0.01, 0.10, 0.50, 2.00),
    "var_Gyy_E2": (10.0, 50.0, 100.0, 1000.0),
    "var_dt_s2": (0.001, 0.05, 0.1, 0.5),
    "Ax_ms2": (0.01, 0.02, 0.05, 0.10),
}
"""The sweeps printed in section 5.3: parameter -> values (units in the name).

``var_P12_m2`` sets all six coordinate variances of points 1 and 2; ``var_Gyy_E2`` is the
sweep headed "sigma_G (E)" whose rows move Y and Z only; ``Ax_ms2`` is headed sigma^2_AX but its
rows follow a change of A_X in the dt derivative."""


def _check_sweep(param: str, mode: str) -> None:
    check_mode(mode)
    if param not in SWEEPS:
        raise ConfigError(f"sweep parameter: expected one of {sorted(SWEEPS)}, got {param!r}")


def _apply(g: GroundValues, param: str, value: float) -> tuple[GroundValues, float | None]:
    """Ground values with one parameter set; the second item is the report's A_X override."""
    v3 = lambda t, k: tuple(value if i == k else x for i, x in enumerate(t))  # noqa: E731
    if param == "var_Gx_m2s4":
        return replace(g, var_G_m2s4=v3(g.var_G_m2s4, 0)), None
    if param == "var_Gz_m2s4":
        return replace(g, var_G_m2s4=v3(g.var_G_m2s4, 2)), None
    if param in ("var_X1_m2", "var_Z1_m2"):
        return replace(g, var_P1_m2=v3(g.var_P1_m2, "XYZ".index(param[4]))), None
    if param in ("var_X2_m2", "var_Z2_m2"):
        return replace(g, var_P2_m2=v3(g.var_P2_m2, "XYZ".index(param[4]))), None
    if param == "var_P12_m2":
        return replace(g, var_P1_m2=(value,) * 3, var_P2_m2=(value,) * 3), None
    if param == "var_Gyy_E2":
        return replace(g, var_gradient_E2=tuple(value if i == 3 else x for i, x in enumerate(g.var_gradient_E2))), None
    if param == "var_dt_s2":
        return replace(g, var_dt_s2=value), None
    assert param == "Ax_ms2", param  # the callers check param against SWEEPS
    return replace(g, A_ms2=v3(g.A_ms2, 0)), value


def report_point3_covariance(g: GroundValues, *, a_x_in_dt_row: float | None = None) -> np.ndarray:
    """Covariance of point 3 as the report's point-3 programme computed it, 3x3 [m^2].

    ``Sigma_3 = J_r^T Sigma_X J_r`` (5.2.12) with the report's derivative matrix ``J_r`` (see the
    module docstring): rows dt ``2 f``, A and G ``1``, gradients ``w`` (``w^2`` =
    :data:`REPORT_GRADIENT_WEIGHT2_M2_PER_E2` per E^2; ``w/2`` of XX and YY also in the Z row;
    ZZ with variance ``sigma_XX^2 + sigma_YY^2``), X1 ``-1``, X2 ``2``. Sigma_X is diagonal.
    """
    f = np.array(REPORT_DT_ROW_F_MS2, dtype=float)
    if a_x_in_dt_row is not None:
        f[0] += a_x_in_dt_row - _REPORT_A_X_IN_DT_ROW
    w = np.sqrt(REPORT_GRADIENT_WEIGHT2_M2_PER_E2)
    vg = np.asarray(g.var_gradient_E2, dtype=float)  # XX, XY, XZ, YY, YZ [E^2]
    rows = [2.0 * f]
    var = [g.var_dt_s2]
    for k in range(3):
        rows.append(np.eye(3)[k])
        var.append(g.var_A_m2s4[k])
        rows.append(np.eye(3)[k])
        var.append(g.var_G_m2s4[k])
    grad_rows = {  # an off-diagonal gradient is a separate parameter in each row it enters
        "XX": (np.array([w, 0.0, w / 2]), vg[0]),
        "XY": (np.array([w, 0.0, 0.0]), vg[1]),
        "YX": (np.array([0.0, w, 0.0]), vg[1]),
        "XZ": (np.array([w, 0.0, 0.0]), vg[2]),
        "ZX": (np.array([0.0, 0.0, w]), vg[2]),
        "YY": (np.array([0.0, w, w / 2]), vg[3]),
        "YZ": (np.array([0.0, w, 0.0]), vg[4]),
        "ZY": (np.array([0.0, 0.0, w]), vg[4]),
        "ZZ": (np.array([0.0, 0.0, w]), vg[0] + vg[3]),
    }
    for row, v in grad_rows.values():
        rows.append(row)
        var.append(v)
    for k in range(3):
        rows.append(-np.eye(3)[k])
        var.append(g.var_P1_m2[k])
        rows.append(2.0 * np.eye(3)[k])
        var.append(g.var_P2_m2[k])
    J = np.array(rows)
    return J.T @ np.diag(var) @ J


def sweep(param: str, mode: str, g: GroundValues | None = None) -> list[list[float]]:
    """One sweep of section 5.3: ``[[value, var_X, var_Y, var_Z], ...]`` [m^2] at point 3."""
    return [[r[0], r[1], r[3], r[6]] for r in sweep_covariance(param, mode, g)]


def sweep_covariance(param: str, mode: str, g: GroundValues | None = None) -> list[list[float]]:
    """As :func:`sweep` with the six distinct entries: ``[value, XX, XY, YY, XZ, YZ, ZZ]`` (the report's print order)."""
    _check_sweep(param, mode)
    g = GroundValues() if g is None else g
    rows = []
    for value in SWEEPS[param]:
        gv, ax = _apply(g, param, value)
        S = report_point3_covariance(gv, a_x_in_dt_row=ax) if mode == "report" else point3_covariance(gv, "correct")
        rows.append([float(value), *(float(S[i, j]) for i, j in ((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2)))])
    return rows


def _traverse_ground() -> GroundValues:
    """Table 2 with the first two points error-free (section 5.3, the traverse)."""
    return GroundValues(var_P1_m2=(0.0, 0.0, 0.0), var_P2_m2=(0.0, 0.0, 0.0))


def _rows(var: np.ndarray, first: int) -> list[list[float]]:
    return [[i + 1, *map(float, var[i])] for i in range(first - 1, var.shape[0])]


def table3(mode: str, last_point: int = 13) -> list[list[float]]:
    """Table 3, points 3..last_point: ``[[point, var_X, var_Y, var_Z], ...]`` [m^2].

    ``report``: the variance-only recursion, fed with the printed values as the report did.
    ``correct``: exact propagation, all covariances.
    """
    check_mode(mode)
    g = _traverse_ground()
    if mode == "report":
        var = traverse_variance_only(g, inputs_sim1(g, "report"), THREE_POINT, last_point, printed=True)
    else:
        var = np.einsum("kii->ki", traverse_exact(g, inputs_sim1(g, "correct"), THREE_POINT, last_point))
    return _rows(var, 3)


def contribution_traverse(
    only: str, mode: str, *, units: str | None = None, last_point: int = 10
) -> list[list[float]]:
    """The accelerometer-only or gradiometer-only traverse (section 5.4 d), points 3..last_point.

    Parameters
    ----------
    only : {"acc", "grad"}
    mode : {"report", "correct"}
        Variance-only recursion or exact propagation.
    units : {None, "report", "correct"}
        Value of 1 E^2 (1e-9 or 1e-18 s^-4); default the mode's own.
    """
    check_mode(mode)
    if units not in (None, "report", "correct"):
        raise ConfigError(f"units: expected None, 'report' or 'correct', got {units!r}")
    g = _traverse_ground()
    unit = None if units is None else {"report": 1e-9, "correct": 1e-18}[units]
    inputs = inputs_sim1(g, mode, only=only, gradient_unit_s4=unit)
    if mode == "report":
        var = traverse_variance_only(g, inputs, THREE_POINT, last_point)
    else:
        var = np.einsum("kii->ki", traverse_exact(g, inputs, THREE_POINT, last_point))
    return _rows(var, 3)
