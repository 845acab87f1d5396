"""Base class of every configuration model: strict, frozen, SI or unit-suffixed keys."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class StrictModel(BaseModel):
    """Pydantic model that rejects unknown keys and non-finite numbers, and cannot be changed after validation."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False)


RENAMED_KEYS = {
    "noise_E_per_sqrt_Hz": "noise_E_per_sqrt_hz",
    "density_kg_m3": "density_kg_per_m3",
    "acc_bias": "accel_bias",  # state blocks
    "acc_bias_instability": "accel_bias_instability",
    "acc_scale": "accel_scale",
    "acc_misalignment": "accel_misalignment",
}
"""Scenario keys and state-block names under their former names: an unknown one is told its new name."""


def renamed_key(key) -> str:
    """`` (renamed to 'new')`` for a key or block under its former name (:data:`RENAMED_KEYS`), else ``""``."""
    return f" (renamed to {RENAMED_KEYS[key]!r})" if key in RENAMED_KEYS else ""
