"""The IMU-GNSS time offset of a recorded scenario (``aidnav time-offset SCENARIO.toml``).

The scenario's records are read as a run reads them (its ``time_offset_s`` applied, the
uniform clock, the alignment cut), and :func:`aidnav.ins.alignment.estimate_time_offset`
compares the GNSS course with the IMU yaw rate. The result is the offset still left in the
data: ``data.imu.time_offset_s`` plus it is the value to configure. A record whose turns do not
resolve the offset is refused with its sigma.
"""

from __future__ import annotations

from aidnav.errors import ConfigError
from aidnav.ins.alignment import estimate_time_offset
from aidnav.pipeline import load_recorded

__all__ = ["time_offset_study"]


def time_offset_study(cfg, *, min_speed_mps: float = 3.0, window_s: float = 0.5, search_s=(-0.5, 0.5), max_sigma_s: float = 0.02) -> dict:
    """Estimate the IMU-GNSS time offset left in a recorded scenario.

    Parameters
    ----------
    cfg : aidnav.io.schema.ScenarioConfig
        A scenario with ``[data]`` and ``[data.fixes]``.
    min_speed_mps, window_s, search_s, max_sigma_s
        As :func:`aidnav.ins.alignment.estimate_time_offset`.

    Returns
    -------
    dict
        ``residual_s`` and ``sigma_s`` (the offset left, ``t_true = t_tag + residual_s`` for the
        IMU), ``time_offset_s`` (the configured value plus the residual), ``windows``,
        ``scale`` and ``residual_rad``.

    Raises
    ------
    ConfigError
        A simulated scenario, or no ``[data.fixes]``.
    DataError
        The offset unobservable (see :func:`aidnav.ins.alignment.estimate_time_offset`).
    """
    if cfg.data is None or cfg.data.fixes is None:
        raise ConfigError("data.fixes: expected a recorded scenario with GNSS fixes, got none")
    rec = load_recorded(cfg)
    est = estimate_time_offset(rec.imu, rec.velocity, min_speed_mps=min_speed_mps, window_s=window_s, search_s=tuple(search_s), max_sigma_s=max_sigma_s)
    return {
        "residual_s": est.offset_s,
        "sigma_s": est.sigma_s,
        "time_offset_s": float(cfg.data.imu.time_offset_s) + est.offset_s,
        "windows": est.windows,
        "scale": est.scale,
        "residual_rad": est.residual_rad,
    }
