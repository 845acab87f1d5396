"""Odometer or wheel speed: the truth's forward speed at a point of the body, scaled, with white noise.

Model
-----
At every ``round(imu_rate / rate_hz)``-th IMU instant ``t_k`` (the truth's exact kinematics there)

``s_k = (1 + k) e_x^T (C_be v_e + omega_eb_b x l_b) + w_k``,  ``w_k ~ N(0, noise_mps^2)``,

the speed along the forward body axis of the point ``l_b`` (the rear axle's centre), ``k`` the
scale factor (``scale_factor_ppm``). The vehicle axes are the body axes (a simulated truth has
no mounting angles).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from aidnav.records import Motion, WheelSpeeds

if TYPE_CHECKING:  # annotations only: the model reads the section's fields
    from aidnav.io.schema_aiding import OdometerConfig


def simulate_odometer(truth: Motion, params: OdometerConfig, rng: np.random.Generator) -> WheelSpeeds:
    """Odometer speeds on the truth's instants (the IMU's), see the module docstring.

    Parameters
    ----------
    truth : Motion
        The truth at the IMU instants (``omega_eb_b`` for the lever-arm term).
    params : OdometerConfig
    rng : numpy.random.Generator

    Returns
    -------
    WheelSpeeds
    """
    dt = float(np.median(np.diff(truth.t_s)))
    k = np.arange(0, len(truth), max(1, int(round(1.0 / (params.rate_hz * dt)))))
    v_b = np.einsum("nji,nj->ni", truth.C_eb[k], truth.v_e[k]) + np.cross(truth.omega_eb_b[k], np.asarray(params.lever_arm_b_m, dtype=float))
    speed = (1.0 + params.scale_factor_ppm * 1e-6) * v_b[:, 0] + params.noise_mps * rng.standard_normal(len(k))
    return WheelSpeeds(truth.t_s[k], speed)
