"""Tables of the land-vehicle aids of an EKF (:mod:`aidnav.estimation.vehicle_aids`).

Each table is read only when the estimator's ``aids`` list names the aid; every key has a
default. Units are in the key names.

``gnss_velocity``
    The GNSS receiver's velocity at the fixes' antenna (recorded ``.pos`` velocities or the
    simulated ``[sensors.fixes]`` velocity).
``zupt``, ``zaru``
    Zero velocity and zero angular rate relative to the Earth at the stops that the
    ``standstill`` detector finds on the IMU.
``nhc``
    Non-holonomic constraint of a wheeled vehicle (its mounting and rear-axle point).
``odometer``
    The wheel speeds of ``[sensors.odometer]`` or a recorded odometer file, in the vehicle
    axes of ``nhc.mounting_rpy_deg``.

The defaults of ``nhc.sigma_mps``, ``nhc.interval_s``, ``zupt.sigma_mps`` and
``standstill.interval_s`` are the statistics of a simulated car's ride
(:mod:`aidnav.truth.ride`, ``trajectory.ride``): one source for both.
"""

from __future__ import annotations

from pydantic import Field

from aidnav.io.base import StrictModel
from aidnav.truth.ride import NHC_INTERVAL_S, NHC_SIGMA_MPS, ZUPT_INTERVAL_S, ZUPT_SIGMA_MPS

Vector3 = tuple[float, float, float]


class GnssVelocityAidConfig(StrictModel):
    """``gnss_velocity`` of an EKF.

    Attributes
    ----------
    latency_s : float
        Age of the velocity at its tag [s]: the instant it describes is ``t - latency_s``
        (RTKLIB's velocities lag its positions).
    sigma_scale : float
        Factor on the velocity sigmas of the record, > 0.
    """

    latency_s: float = Field(0.0, ge=-1.0, le=1.0)
    sigma_scale: float = Field(1.0, gt=0.0)


class StandstillConfig(StrictModel):
    """``standstill``: the GLRT detector of the stops (:class:`aidnav.estimation.standstill.StandstillDetector`).

    Attributes
    ----------
    sigma_f_mps2 : float
        Specific-force noise per sample at rest [m/s^2] (vibration included), > 0.
    sigma_w_dps : float
        Angular-rate noise per sample at rest [deg/s], > 0.
    window_s : float
        Test window [s].
    threshold : float, optional
        Threshold on the statistic (default: the 0.999 chi-square quantile over the window).
    min_duration_s, margin_s : float
        Shortest stop [s]; time dropped at each end of a stop [s].
    interval_s : float
        Spacing of the ZUPT and ZARU epochs inside a stop [s].
    speed_gate_probability : float
        An odometer speed or a GNSS velocity outside the chi-square gate of this probability
        about zero (its own sigmas) says the vehicle moves: the detector's stop is cut there
        (:func:`aidnav.estimation.standstill.confirmed`).
    """

    sigma_f_mps2: float = Field(0.05, gt=0.0)
    sigma_w_dps: float = Field(0.5, gt=0.0)
    window_s: float = Field(0.5, gt=0.0)
    threshold: float | None = Field(None, gt=0.0)
    min_duration_s: float = Field(2.0, ge=0.0)
    margin_s: float = Field(0.5, ge=0.0)
    interval_s: float = Field(ZUPT_INTERVAL_S, gt=0.0)
    speed_gate_probability: float = Field(0.9999, gt=0.0, lt=1.0)


class ZuptConfig(StrictModel):
    """``zupt``: the zero-velocity update at the detected stops.

    Attributes
    ----------
    sigma_mps : float
        Sigma of the residual velocity at a stop (vibration, creep) per ECEF axis [m/s], > 0.
    """

    sigma_mps: float = Field(ZUPT_SIGMA_MPS, gt=0.0)


class ZaruConfig(StrictModel):
    """``zaru``: the zero-angular-rate update at the detected stops.

    Attributes
    ----------
    sigma_dps : float
        Sigma of one compensated gyro sample about the Earth rate at a stop, per axis [deg/s], > 0.
    """

    sigma_dps: float = Field(0.5, gt=0.0)


class NhcConfig(StrictModel):
    """``nhc``: the non-holonomic constraint.

    Attributes
    ----------
    sigma_mps : float or (2,) list
        Sigma of the lateral and vertical velocity [m/s] (sideslip, suspension), > 0.
    interval_s : float
        Spacing of the constraint's epochs [s].
    lever_arm_b_m : (3,) list
        Point where it holds (rear-axle centre) from the IMU [m], body axes.
    mounting_rpy_deg : (3,) list
        Roll, pitch, yaw of the body axes in the vehicle axes [deg]; the ``nhc_mounting``
        block, if in ``states``, estimates the pitch and yaw errors.
    """

    sigma_mps: float | tuple[float, float] = NHC_SIGMA_MPS
    interval_s: float = Field(NHC_INTERVAL_S, gt=0.0)
    lever_arm_b_m: Vector3 = (0.0, 0.0, 0.0)
    mounting_rpy_deg: Vector3 = (0.0, 0.0, 0.0)


class OdometerAidConfig(StrictModel):
    """``odometer``: the wheel-speed aid, with the ``odometer_scale`` state if in ``states``.

    Attributes
    ----------
    sigma_mps : float
        White-noise sigma of one speed [m/s], > 0.
    lever_arm_b_m : (3,) list
        The point whose speed the odometer measures (the rear axle's centre) from the IMU [m],
        body axes; the vehicle axes are those of ``nhc.mounting_rpy_deg``.
    """

    sigma_mps: float = Field(0.05, gt=0.0)
    lever_arm_b_m: Vector3 = (0.0, 0.0, 0.0)
