"""Sections of the aiding sensors: gradiometer, barometer, position fixes, clock."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from aidnav.io.base import StrictModel


class GradiometerConfig(StrictModel):
    """Gravity gradiometer."""

    enabled: bool = True
    preset: str = "perfect"
    rate_hz: float = Field(10.0, gt=0.0)
    mounting: Literal["body", "stabilised"] = "stabilised"
