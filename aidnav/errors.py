"""The project's exceptions: every bad input raises one of these at the boundary."""

from __future__ import annotations


class AidnavError(ValueError):
    """Base class: a clear, one-line message naming the field, expected and actual value."""


class ConfigError(AidnavError):
    """A scenario or sensor file is invalid (unknown key, wrong type, out-of-range value)."""


class DataError(AidnavError):
    """Input samples are unusable (non-finite values, time gaps, non-monotonic time)."""


class EstimationError(AidnavError):
    """An estimator could not produce a trustworthy solution (no convergence, contradictory input)."""


def field_error(field: str, expected: str, actual: object, cls: type[AidnavError] = ConfigError) -> AidnavError:
    """Build an error whose message names the field, the expected and the actual value.

    Parameters
    ----------
    field : str
        Dotted key or column name, e.g. ``"scenario.duration_s"``.
    expected : str
        What a valid value looks like, e.g. ``"> 0"``.
    actual : object
        The offending value.
    cls : type
        Exception class to instantiate.
    """
    return cls(f"{field}: expected {expected}, got {actual!r}")
