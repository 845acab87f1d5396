"""Estimation: error-state layout, ECEF error model and its discretisation, Kalman core.

:mod:`~aidnav.estimation.states` defines the named error-state blocks,
:mod:`~aidnav.estimation.error_model` the continuous model ``F, G, Qc`` and its Van Loan
discretisation, :mod:`~aidnav.estimation.kalman` the compiled predict and Joseph update (equal
to filterpy's to rounding) with chi-square gating.
"""

import importlib

_HOME = {
    "ErrorModel": "error_model",
    "ErrorModelParams": "error_model",
    "continuous_model": "error_model",
    "discretize": "error_model",
    "ChiSquareGate": "kalman",
    "UpdateResult": "kalman",
    "predict": "kalman",
    "update": "kalman",
    "BlockSpec": "states",
    "StateLayout": "states",
}
"""Module of each name the package exports: loaded on first use, so that importing the package
(the scenario schema needs only the states) does not load the numba kernels and scipy.stats."""

__all__ = sorted(_HOME)


def __getattr__(name: str):
    if name not in _HOME:
        raise AttributeError(f"module 'aidnav.estimation' has no attribute {name!r}")
    return getattr(importlib.import_module(f"aidnav.estimation.{_HOME[name]}"), name)
