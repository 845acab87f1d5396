"""The ``[sensors]`` section: composition of the per-sensor models and preset resolution.

A sensor section may name a preset, ``preset = "navigation-grade"``: the preset file
``<preset dir>/<section>/<name>.toml`` (e.g. ``aidnav/presets/imu/navigation-grade.toml``)
supplies the values, and every key given in the scenario overrides the preset's. A preset
file is a flat table of that section's keys.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from collections.abc import Sequence
from pathlib import Path

from aidnav.errors import ConfigError
from aidnav.io.base import StrictModel
from aidnav.io.schema_aiding import BaroConfig, ClockConfig, FixesConfig, GradiometerConfig, OdometerConfig
from aidnav.io.schema_imu import ImuConfig

PRESET_DIR = Path(str(resources.files("aidnav") / "presets"))
"""The shipped presets (package data, ``aidnav/presets``), searched after ``<scenario dir>/sensors``."""


class SensorsConfig(StrictModel):
    """All sensors of a scenario."""

    imu: ImuConfig = ImuConfig()
    gradiometer: GradiometerConfig = GradiometerConfig()
    baro: BaroConfig = BaroConfig()
    fixes: FixesConfig = FixesConfig()
    clock: ClockConfig = ClockConfig()
    odometer: OdometerConfig = OdometerConfig()


def resolve_presets(sensors: dict, preset_dirs: Sequence[Path]) -> dict:
    """Return a copy of the raw ``[sensors]`` table with every ``preset`` expanded.

    Parameters
    ----------
    sensors : dict
        Raw ``[sensors]`` table as read from TOML (after ``--set`` overrides).
    preset_dirs : sequence of Path
        Folders searched in order for ``<section>/<preset>.toml``.

    Raises
    ------
    ConfigError
        Unknown preset.
    """
    out = {}
    for section, table in sensors.items():
        if not isinstance(table, dict) or table.get("preset") is None:
            out[section] = table
            continue
        name = table["preset"]
        candidates = [Path(d) / section / f"{name}.toml" for d in preset_dirs]
        path = next((p for p in candidates if p.is_file()), None)
        if path is None:
            known = sorted({p.stem for d in preset_dirs for p in (Path(d) / section).glob("*.toml")})
            raise ConfigError(f"sensors.{section}.preset: expected one of {known}, got {name!r}")
        with path.open("rb") as fh:
            preset = tomllib.load(fh)
        out[section] = {**preset, **table}
    return out
