"""The ``[sensors.imu]`` section: strapdown IMU error model in datasheet units."""

from __future__ import annotations

from pydantic import Field

from aidnav.io.base import StrictModel


class ImuConfig(StrictModel):
    """Strapdown IMU."""

    preset: str = "perfect"
    rate_hz: float = Field(100.0, gt=0.0)
