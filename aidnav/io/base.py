"""Base class of every configuration model: strict, frozen, SI or unit-suffixed keys."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class StrictModel(BaseModel):
    """Pydantic model that rejects unknown keys and non-finite numbers, and cannot be changed after validation."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False)


RENAMED_KEYS = {
    "noise_E_per_sqrt_Hz": "noise_E_per_sqrt_hz",
    "density_kg_m3": "density_kg_per_m3",
}
"""Scenario keys under their former names: an unknown key of these names is told its new one."""


def renamed_key(key) -> str:
    """`` (renamed to 'new')`` for a key under its former name (:data:`RENAMED_KEYS`), else ``""``."""
    return f" (renamed to {RENAMED_KEYS[key]!r})" if key in RENAMED_KEYS else ""
