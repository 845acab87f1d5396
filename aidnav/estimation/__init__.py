"""Estimation: error-state layout, ECEF error model and its discretisation, Kalman core.

:mod:`~aidnav.estimation.states` defines the named error-state blocks,
:mod:`~aidnav.estimation.error_model` the continuous model ``F, G, Qc`` and its Van Loan
discretisation, :mod:`~aidnav.estimation.kalman` the filterpy-based predict/update with
chi-square gating (the package's only filterpy import).
"""

from aidnav.estimation.error_model import ErrorModel, ErrorModelParams, continuous_model, discretize
from aidnav.estimation.kalman import ChiSquareGate, UpdateResult, predict, update
from aidnav.estimation.states import BlockSpec, StateLayout

__all__ = [
    "BlockSpec",
    "ChiSquareGate",
    "ErrorModel",
    "ErrorModelParams",
    "StateLayout",
    "UpdateResult",
    "continuous_model",
    "discretize",
    "predict",
    "update",
]
