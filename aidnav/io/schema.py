"""The scenario file schema: one pydantic model per TOML table, ``ScenarioConfig`` at the root.

Values are in the units named by their keys (degrees, metres, seconds, kilograms): the
datasheet-style units a scenario is written in. The conversion to SI and radians happens in
the stages that consume the configuration, never here.

A table that comes in several flavours (a trajectory segment, a gravity anomaly, an
estimator) carries a ``kind`` key that selects its model (a pydantic discriminated union).
Adding a flavour means writing one model class with ``kind: Literal["<name>"]`` and listing
it in the matching ``*_KINDS`` tuple.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import ConfigDict, Field, PrivateAttr, field_validator, model_validator

from aidnav.earth import radii_of_curvature
from aidnav.errors import ConfigError, field_error
from aidnav.ins.gravity_source import GravityKind
from aidnav.io.base import StrictModel, renamed_key
from aidnav.io.schema_aids import GnssVelocityAidConfig, NhcConfig, OdometerAidConfig, StandstillConfig, ZaruConfig, ZuptConfig
from aidnav.io.schema_data import DataConfig
from aidnav.truth.ride import NHC_INTERVAL_S, NHC_SIGMA_MPS, ZUPT_INTERVAL_S, ZUPT_SIGMA_MPS
from aidnav.truth.segments import REST_TOL_MPS
from aidnav.io.sensor_schema import SensorsConfig


class _Section(StrictModel):
    """A scenario table: unknown keys rejected, frozen, finite floats, strict types.

    Types are taken as TOML delivers them: an int is a valid float; text or a bool is not a number.
    """

    model_config = ConfigDict(allow_inf_nan=False, strict=True)


Latitude = Annotated[float, Field(ge=-90.0, le=90.0)]
"""Geodetic latitude [deg]."""
Longitude = Annotated[float, Field(ge=-180.0, le=180.0)]
"""Longitude [deg]."""
Duration = Annotated[float, Field(gt=0.0)]
"""Length of a time span [s]."""


# --------------------------------------------------------------------------- [scenario]


class ScenarioSection(_Section):
    """``[scenario]``: identity, length and random seed of a run.

    Attributes
    ----------
    name : str
        Short identifier, written into ``summary.json``.
    duration_s : float
        Length of the simulated run [s], > 0. Longer than the trajectory's segments, the
        vehicle goes on straight and level after them (at rest if it stopped), which the
        summary's ``notes`` say; longer than waypoints or a motion file, it is refused.
    seed : int
        Root seed of every random draw of the run (>= 0); the same seed gives the same
        numbers bit for bit.
    description : str
        Free text.
    """

    name: str = Field(min_length=1)
    duration_s: Duration
    seed: int = Field(ge=0)
    description: str = ""


# --------------------------------------------------------------------------- [trajectory]


class StartState(_Section):
    """``trajectory.start``: position, heading and speed at t = 0 (level, unaccelerated flight).

    Attributes
    ----------
    lat_deg, lon_deg : float
        Geodetic latitude in [-90, 90] and longitude in [-180, 180] [deg], WGS84.
    h_m : float
        Ellipsoidal height in [-500, 50000] [m].
    heading_deg : float
        True heading, clockwise from north, in [-360, 360] [deg].
    speed_mps : float
        Speed over ground, >= 0 [m/s].
    """

    lat_deg: Latitude
    lon_deg: Longitude
    h_m: float = Field(ge=-500.0, le=50_000.0)
    heading_deg: float = Field(ge=-360.0, le=360.0)
    speed_mps: float = Field(ge=0.0)


class LevelSegment(_Section):
    """Straight, level flight at constant speed for ``duration_s`` [s]."""

    kind: Literal["level"]
    duration_s: Duration


class TurnSegment(_Section):
    """Coordinated (balanced) turn: heading changes by ``heading_change_deg`` at bank ``bank_deg``.

    The duration follows from the turn rate ``g tan(bank) / speed``; the bank angle is rolled
    in and out over ``transition_s`` each.

    Attributes
    ----------
    heading_change_deg : float
        Signed heading change [deg], non-zero: positive turns right (clockwise seen from
        above), negative left; may exceed 360 for orbits.
    bank_deg : float
        Bank angle of the steady turn in (0, 80) [deg].
    transition_s : float
        Roll-in and roll-out time, > 0 [s].
    """

    kind: Literal["turn"]
    heading_change_deg: float
    bank_deg: float = Field(gt=0.0, lt=80.0)
    transition_s: float = Field(5.0, gt=0.0)

    @model_validator(mode="after")
    def _nonzero_turn(self) -> TurnSegment:
        if self.heading_change_deg == 0.0:
            raise field_error("heading_change_deg", "a non-zero heading change", self.heading_change_deg)
        return self


class ClimbSegment(_Section):
    """Climb (or descent, ``rate_mps`` < 0) at constant speed for ``duration_s`` [s].

    The vertical rate ramps from 0 to ``rate_mps`` over ``transition_s`` at the start and back
    to 0 over ``transition_s`` at the end, both inside ``duration_s``.

    Attributes
    ----------
    duration_s : float
        Length of the segment [s], at least ``2 * transition_s``.
    rate_mps : float
        Vertical rate of the steady part, positive up [m/s]; its magnitude must be below
        the speed.
    transition_s : float
        Pull-up and push-over time, > 0 [s].
    """

    kind: Literal["climb"]
    duration_s: Duration
    rate_mps: float
    transition_s: float = Field(10.0, gt=0.0)

    @model_validator(mode="after")
    def _transitions_fit(self) -> ClimbSegment:
        if 2.0 * self.transition_s > self.duration_s:
            raise field_error(
                "transition_s", f"<= duration_s / 2 = {self.duration_s / 2.0!r}", self.transition_s
            )
        return self


class AccelerateSegment(_Section):
    """Straight, level flight with constant along-track acceleration for ``duration_s`` [s].

    Attributes
    ----------
    duration_s : float
        Length of the segment [s].
    speed_change_mps : float
        Speed at the end minus speed at the start [m/s]; negative decelerates.
    """

    kind: Literal["accelerate"]
    duration_s: Duration
    speed_change_mps: float


class RoadTurnSegment(_Section):
    """Flat turn of a ground vehicle (no bank, no sideslip) at the speed it is entered with.

    The yaw rate ramps to ``speed / radius_m`` over ``transition_s``, holds, and ramps back;
    a heading change too small for both ramps is driven at a lower peak rate.

    Attributes
    ----------
    heading_change_deg : float
        Signed heading change [deg], non-zero: positive turns right.
    radius_m : float
        Turn radius of the steady part, > 0 [m].
    transition_s : float
        Ramp-in and ramp-out time of the yaw rate, > 0 [s].
    """

    kind: Literal["road_turn"]
    heading_change_deg: float
    radius_m: float = Field(gt=0.0)
    transition_s: float = Field(2.0, gt=0.0)

    @model_validator(mode="after")
    def _nonzero_turn(self) -> RoadTurnSegment:
        if self.heading_change_deg == 0.0:
            raise field_error("heading_change_deg", "a non-zero heading change", self.heading_change_deg)
        return self


class GradeSegment(_Section):
    """A hill driven at constant speed: the road grade ramps in over ``transition_s``, holds
    and ramps out over ``transition_s``, both inside ``duration_s``; the vehicle pitches with it.

    Attributes
    ----------
    duration_s : float
        Length of the segment [s], at least ``2 * transition_s``.
    grade_pct : float
        Grade of the steady part, rise over run in percent, in (-100, 100); positive uphill.
    transition_s : float
        Ramp time at each end, > 0 [s].
    """

    kind: Literal["grade"]
    duration_s: Duration
    grade_pct: float = Field(gt=-100.0, lt=100.0)
    transition_s: float = Field(5.0, gt=0.0)

    @model_validator(mode="after")
    def _transitions_fit(self) -> GradeSegment:
        if 2.0 * self.transition_s > self.duration_s:
            raise field_error("transition_s", f"<= duration_s / 2 = {self.duration_s / 2.0!r}", self.transition_s)
        return self


class StaticSegment(_Section):
    """Standing still for ``duration_s`` [s]: zero velocity and angular rate relative to the
    Earth. The speed must be zero when it begins (an ``accelerate`` to rest before it)."""

    kind: Literal["static"]
    duration_s: Duration


SEGMENT_KINDS = (LevelSegment, TurnSegment, ClimbSegment, AccelerateSegment, RoadTurnSegment, GradeSegment, StaticSegment)
"""Trajectory segment models, selected by their ``kind``: the aircraft's ``level``, ``turn``,
``climb`` and ``accelerate``; a ground vehicle's ``level``, ``accelerate``, ``road_turn``,
``grade`` and ``static``."""
Segment = Annotated[Union[SEGMENT_KINDS], Field(discriminator="kind")]


class Waypoint(_Section):
    """One entry of ``trajectory.waypoints``: where the vehicle is at a time.

    Attributes
    ----------
    t_s : float
        Time [s], >= 0, increasing along the list; the first waypoint is the start (t = 0 there).
    lat_deg, lon_deg : float
        Geodetic latitude and longitude [deg], WGS84.
    h_m : float
        Ellipsoidal height [m].
    """

    t_s: float = Field(ge=0.0)
    lat_deg: Latitude
    lon_deg: Longitude
    h_m: float = Field(ge=-500.0, le=50_000.0)


class RideConfig(_Section):
    """``trajectory.ride``: the sideslip and suspension of a car on the move and its creep at
    rest (:mod:`aidnav.truth.ride`), drawn from the scenario's seed. Its defaults are the
    statistics the ``nhc`` and ``zupt`` aids assume by default.

    Attributes
    ----------
    lateral_sigma_mps, vertical_sigma_mps : float
        Sigma of the body's lateral and vertical velocity on the move [m/s], white on knots
        ``interval_s`` apart.
    interval_s : float
        Knot spacing on the move [s].
    full_speed_mps : float
        Speed [m/s] from which the lateral and vertical sigmas are whole (below it they shrink
        in proportion, none at rest).
    creep_sigma_mps : float
        Sigma of the velocity at rest, per body axis [m/s], white on knots ``creep_interval_s`` apart.
    creep_interval_s : float
        Knot spacing at rest [s].
    """

    lateral_sigma_mps: float = Field(NHC_SIGMA_MPS, ge=0.0)
    vertical_sigma_mps: float = Field(NHC_SIGMA_MPS, ge=0.0)
    interval_s: float = Field(NHC_INTERVAL_S, gt=0.0)
    full_speed_mps: float = Field(1.0, gt=0.0)
    creep_sigma_mps: float = Field(ZUPT_SIGMA_MPS, ge=0.0)
    creep_interval_s: float = Field(ZUPT_INTERVAL_S, gt=0.0)


class TrajectoryConfig(_Section):
    """``[trajectory]``: the true motion, in one of three forms.

    * ``start`` and ``segments``: manoeuvres flown (or driven) one after the other, exact in
      closed form (:mod:`aidnav.truth.profiles`). The segments are checked against the speed
      they are flown at: the speed stays >= 0, a turn, a road turn and a grade need a speed
      > 0, a climb a vertical rate below the speed, and a static period a speed of 0. A run
      longer than the segments goes on steadily after them (straight and level at the final
      speed, at rest if it stopped); the run's summary and console output say so.
    * ``waypoints``: timed positions, at least 6, joined by a quintic spline
      (:mod:`aidnav.truth.tabulated`); the attitude follows the path (no roll).
    * ``file``: a CSV motion file of times and positions, optionally attitudes
      (:func:`aidnav.truth.tabulated.read_motion_file`; an aidnav ``truth.csv`` is one), splined
      the same way; or of times and rates (body angular rates and accelerations, from an
      initial state on the first row), integrated to such samples. A relative path is taken
      from the scenario file's folder.

    Waypoints and files end with their last sample: a run longer than that is refused.

    Attributes
    ----------
    start : table
        Start state of the segments (:class:`StartState`).
    segments : list of tables
        The segments, each selected by its ``kind``.
    path : {"rhumb", "geodesic"}
        What a straight leg of the segments is. ``rhumb``: it keeps its true heading (a rhumb
        line, the heading measured from north); the path must stay within 89.9 deg of the
        equator. ``geodesic``: it follows the ellipsoid's geodesic (a great circle on a
        sphere), the heading measured in a wander-azimuth frame that is north at the start
        and then carried along the path: a leg may cross the poles. Turns change the heading
        in that frame.
    waypoints : list of tables
        Timed positions (:class:`Waypoint`), instead of ``start`` and ``segments``.
    file : str
        Motion file, instead of ``start`` and ``segments``.
    ride : table, optional
        The ride of a car on the segments (:class:`RideConfig`): sideslip and suspension on
        the move, creep at rest. Without it the body velocity of every segment is ``(V, 0, 0)``
        and a stop is exactly still.
    """

    start: StartState | None = None
    segments: list[Segment] | None = Field(None, min_length=1)
    path: Literal["rhumb", "geodesic"] = "rhumb"
    waypoints: list[Waypoint] | None = Field(None, min_length=6)
    file: str | None = Field(None, min_length=1)
    ride: RideConfig | None = None

    @model_validator(mode="after")
    def _one_form(self) -> TrajectoryConfig:
        given = {"segments": self.segments is not None, "waypoints": self.waypoints is not None, "file": self.file is not None}
        if sum(given.values()) != 1 or (self.start is not None) != given["segments"]:
            raise field_error(
                "trajectory", "exactly one of start + segments, waypoints, file", [k for k, v in {"start": self.start is not None, **given}.items() if v]
            )
        if self.waypoints is not None:
            t = [w.t_s for w in self.waypoints]
            for i in range(1, len(t)):
                if not t[i] > t[i - 1]:
                    raise field_error(f"waypoints[{i}].t_s", f"> waypoints[{i - 1}].t_s = {t[i - 1]!r}", t[i])
        if self.ride is not None and self.segments is None:
            raise field_error("trajectory.ride", "a trajectory of start and segments", "waypoints" if self.file is None else "a motion file")
        return self

    @model_validator(mode="after")
    def _feasible_speed_profile(self) -> TrajectoryConfig:
        if self.segments is None:
            return self
        speed_mps = self.start.speed_mps
        for i, seg in enumerate(self.segments):
            where = f"segments[{i}]"
            if isinstance(seg, AccelerateSegment):
                if speed_mps + seg.speed_change_mps < -REST_TOL_MPS:
                    raise field_error(
                        f"{where}.speed_change_mps", f">= {-speed_mps!r} (the speed stays >= 0)", seg.speed_change_mps
                    )
                speed_mps += seg.speed_change_mps
                if abs(speed_mps) <= REST_TOL_MPS:  # to rest, as the truth builds it
                    speed_mps = 0.0
            elif isinstance(seg, (TurnSegment, RoadTurnSegment, GradeSegment)) and speed_mps <= 0.0:
                raise field_error(where, f"a speed > 0 m/s for a {seg.kind}", speed_mps)
            elif isinstance(seg, StaticSegment) and speed_mps != 0.0:
                raise field_error(where, "a speed of 0 m/s for a static period (an accelerate to rest before it)", speed_mps)
            elif isinstance(seg, ClimbSegment) and abs(seg.rate_mps) >= speed_mps:
                raise field_error(f"{where}.rate_mps", f"|rate_mps| < the speed {speed_mps!r} m/s", seg.rate_mps)
        return self


# --------------------------------------------------------------------------- [gravity]


class PointMassAnomaly(_Section):
    """Point mass below the ellipsoid: the anomalous field of a compact body.

    Attributes
    ----------
    lat_deg, lon_deg : float
        Position of the mass [deg].
    depth_m : float
        Depth below the ellipsoid (h = 0), >= 0 [m].
    mass_kg : float
        Anomalous mass [kg]; negative for a mass deficit.
    """

    kind: Literal["point_mass"]
    lat_deg: Latitude
    lon_deg: Longitude
    depth_m: float = Field(ge=0.0)
    mass_kg: float


class PrismAnomaly(_Section):
    """Right rectangular prism aligned with the local east and north at its centre.

    Attributes
    ----------
    lat_deg, lon_deg : float
        Horizontal centre of the prism [deg].
    size_east_m, size_north_m : float
        Horizontal edge lengths, > 0 [m].
    depth_top_m, depth_bottom_m : float
        Depths of the top (>= 0) and bottom (> top) faces below the ellipsoid [m].
    density_kg_per_m3 : float
        Density contrast [kg/m^3]; negative for a deficit.
    """

    kind: Literal["prism"]
    lat_deg: Latitude
    lon_deg: Longitude
    size_east_m: float = Field(gt=0.0)
    size_north_m: float = Field(gt=0.0)
    depth_top_m: float = Field(ge=0.0)
    depth_bottom_m: float
    density_kg_per_m3: float

    @model_validator(mode="after")
    def _bottom_below_top(self) -> PrismAnomaly:
        if not self.depth_bottom_m > self.depth_top_m:
            raise field_error("depth_bottom_m", f"> depth_top_m = {self.depth_top_m!r}", self.depth_bottom_m)
        return self


MAX_GRID_MASSES = 10_000
"""Largest number of masses of one ``point_mass_grid`` (a drawn field factors their ``n x n`` correlation)."""


def _centred_steps_deg(low_deg, high_deg, step_deg):
    """Points ``step_deg`` apart within ``[low_deg, high_deg]``, centred in it [deg]."""
    count = np.floor((high_deg - low_deg) / step_deg + 1e-9).astype(int) + 1
    return count, low_deg + 0.5 * (high_deg - low_deg - (count - 1) * step_deg)


class PointMassGridAnomaly(_Section):
    """Regular grid of equal point masses at one depth; with ``[gravity.draw]``, a random crust.

    Rows of constant latitude lie ``spacing_m`` apart along the meridian (the meridian radius
    of the box's mid-latitude), the masses of a row ``spacing_m`` apart along its parallel,
    rows and masses centred in the bounds: every mass stands for ``spacing_m**2`` of area. Under
    ``[gravity.draw]`` every mass gets its own weight, so the grid is a Gaussian crust of
    surface density ``mass_kg / spacing_m**2`` times a unit field correlated ``exp(-d / L)``.

    Attributes
    ----------
    lat_deg : [float, float]
        South and north bounds, south < north [deg].
    lon_deg : [float, float]
        West and east bounds, west < east [deg].
    spacing_m : float
        Distance between neighbouring masses, > 0 [m]; the grid holds at most 10 000 masses.
    depth_m : float
        Depth of every mass below the ellipsoid (h = 0), >= 0 [m].
    mass_kg : float
        Mass of each point [kg]; negative for deficits.
    """

    kind: Literal["point_mass_grid"]
    lat_deg: Annotated[list[Latitude], Field(min_length=2, max_length=2)]
    lon_deg: Annotated[list[Longitude], Field(min_length=2, max_length=2)]
    spacing_m: float = Field(gt=0.0)
    depth_m: float = Field(ge=0.0)
    mass_kg: float

    def _rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Latitude [deg], number of masses, first longitude and longitude step [deg] of each row."""
        (south, north), (west, east) = self.lat_deg, self.lon_deg
        r_meridian_m, _ = radii_of_curvature(np.radians(0.5 * (south + north)))
        n_rows, first = _centred_steps_deg(south, north, np.degrees(self.spacing_m / r_meridian_m))
        if n_rows > MAX_GRID_MASSES:  # at least one mass a row: too many before the rows are built
            raise field_error("spacing_m", f"a grid of at most {MAX_GRID_MASSES} masses", f"{n_rows} rows or more at {self.spacing_m!r} m")
        lat = first + np.arange(n_rows) * np.degrees(self.spacing_m / r_meridian_m)
        _, r_prime_m = radii_of_curvature(np.radians(lat))
        step = np.degrees(self.spacing_m / (r_prime_m * np.maximum(np.cos(np.radians(lat)), 1e-12)))
        counts, lon0 = _centred_steps_deg(west, east, step)
        return lat, counts, lon0, step

    @model_validator(mode="after")
    def _ordered_and_capped(self) -> PointMassGridAnomaly:
        for name, bounds, expected in (("lat_deg", self.lat_deg, "[south, north], south < north"), ("lon_deg", self.lon_deg, "[west, east], west < east")):
            if not bounds[0] < bounds[1]:
                raise field_error(name, expected, bounds)
        n = int(self._rows()[1].sum())
        if n > MAX_GRID_MASSES:
            raise field_error("spacing_m", f"a grid of at most {MAX_GRID_MASSES} masses", f"{n} masses at {self.spacing_m!r} m")
        return self

    def centres_deg(self) -> tuple[np.ndarray, np.ndarray]:
        """Latitudes and longitudes of the masses, (n,) each [deg], row by row from the south."""
        lat, counts, lon0, step = self._rows()
        lon = np.concatenate([x0 + np.arange(c) * s for c, x0, s in zip(counts, lon0, step)])
        return np.repeat(lat, counts), lon


ANOMALY_KINDS = (PointMassAnomaly, PrismAnomaly, PointMassGridAnomaly)
"""Gravity anomaly models, selected by their ``kind``."""
Anomaly = Annotated[Union[ANOMALY_KINDS], Field(discriminator="kind")]


class FieldDraw(_Section):
    """``[gravity.draw]``: a new anomalous field for every seed (a Monte Carlo over fields).

    Each anomaly's ``mass_kg`` (a prism's ``density_kg_per_m3``) is multiplied by a weight drawn
    from the scenario seed: the weights are Gaussian with zero mean and unit variance, and the
    weights of two anomalies whose centres are ``d`` apart are correlated ``exp(-d / L)``. The
    configured anomalies thus give the geometry and the RMS strength of a family of fields;
    every seed flies through another member. A filter that models the anomaly as a random
    process (normal gravity with a Gauss-Markov ``gravity`` block) is only consistent over
    such an ensemble: over one fixed field its errors share a deterministic part across seeds.

    Attributes
    ----------
    correlation_length_m : float
        ``L``, the distance over which the weights decorrelate, > 0 [m].
    """

    correlation_length_m: float = Field(gt=0.0)


class GravityConfig(_Section):
    """``[gravity]``: the true gravity field of the simulation.

    Attributes
    ----------
    normal : bool
        Include the WGS84 normal field (switch it off only for tests of the anomalies).
    anomalies : list
        Anomalous sources added to it.
    draw : table, optional
        Draw the anomalies' strengths from the seed (:class:`FieldDraw`); without it the
        configured field itself is the truth of every seed.
    """

    normal: bool = True
    anomalies: list[Anomaly] = []
    draw: FieldDraw | None = None


# --------------------------------------------------------------------------- [estimators]


class _EstimatorBase(_Section):
    """Keys common to every estimator."""

    gravity: GravityKind


class InsEstimator(_EstimatorBase):
    """Free (unaided) strapdown inertial navigation from the true initial state.

    Attributes
    ----------
    gravity : {"truth", "normal", "gradiometer"}
        Gravity model of the mechanization.
    gradient_rule : {"trapezoid", "first-order"}
        Integration rule of gradiometer-derived gravity: ``½(Γ_{i-1}+Γ_i)ΔR`` or the 1979
        report's ``Γ_{i-1}ΔR`` (eq. 5.2.4). Used only with ``gravity = "gradiometer"``.
    """

    kind: Literal["ins"]
    gradient_rule: Literal["trapezoid", "first-order"] = "trapezoid"


Components = Union[float, list[float]]
"""One value for every component of a state block, or one per component."""


class StateBlockConfig(_Section):
    """One entry of ``states``: a block name with overrides of its default process model.

    Values are in the SI block units of :mod:`aidnav.estimation.states` (m, m/s, rad,
    m/s^2, rad/s, 1/s^2, ...). Keys left out keep the defaults derived from the sensor
    sections (see :func:`aidnav.estimation.ekf.default_block`).
    """

    name: str = Field(description="block name, one of aidnav.estimation.states.BLOCK_COMPONENTS")
    sigma0: Components | None = None
    process: Literal["constant", "random_walk", "gauss_markov"] | None = Field(
        None, description="process model: constant, random walk (density) or first-order Gauss-Markov (sigma, tau_s or correlation_length_m)"
    )
    density: Components | None = None
    sigma: Components | None = None
    tau_s: Components | None = None
    correlation_length_m: Components | None = None


class GradientMapConfig(_Section):
    """``gradient_map`` of an EKF: the map the ``"gradient_map"`` aid matches the gradiometer against.

    Either ``{ file = "map.npz" }``, a map written by
    :meth:`aidnav.gravity.gradient_map.GradientMap.save` (a relative path is taken from the
    scenario file's directory), or ``{ from_truth = true, spacing_m = ..., margin_m = ... }``,
    the scenario's true field sampled over the bounding box of the track
    (:meth:`~aidnav.gravity.gradient_map.GradientMap.around_track`).

    Attributes
    ----------
    file : str, optional
        Path of the ``.npz`` map.
    from_truth : bool
        Build the map from the true field.
    spacing_m : float
        Grid spacing of a map built from the truth, > 0 [m] (default 1000).
    margin_m : float
        Margin around the track's box of a map built from the truth, >= 0 [m] (default 5000).
    error_E : float
        Map error sigma per independent component [E], >= 0: the filter's map error and, for a
        map built from the truth, the sigma of the independent error drawn at every node
        (so that the filter's assumption is what the simulated map has).
    window_s : float
        Averaging window of the gradiometer samples per measurement, in (0, 60] [s].
    """

    file: str | None = Field(None, min_length=1)
    from_truth: bool = False
    spacing_m: float | None = Field(None, gt=0.0)
    margin_m: float | None = Field(None, ge=0.0)
    error_E: float = Field(1.0, ge=0.0)
    window_s: float = Field(1.0, gt=0.0, le=60.0)

    @model_validator(mode="after")
    def _one_source(self) -> GradientMapConfig:
        if (self.file is not None) == self.from_truth:
            raise field_error("gradient_map", "exactly one of file = '...' and from_truth = true", {"file": self.file, "from_truth": self.from_truth})
        if self.file is not None:
            for key in ("spacing_m", "margin_m"):
                if getattr(self, key) is not None:
                    raise field_error(f"gradient_map.{key}", "no value with a map file (only with from_truth = true)", getattr(self, key))
        else:
            object.__setattr__(self, "spacing_m", 1000.0 if self.spacing_m is None else self.spacing_m)
            object.__setattr__(self, "margin_m", 5000.0 if self.margin_m is None else self.margin_m)
        return self


class _VehicleAidTables(_Section):
    """Parameters of the land-vehicle aids (:mod:`aidnav.io.schema_aids`), shared by the EKF
    and the factor-graph smoother; each is read only when ``aids`` names the aid."""

    gnss_velocity: GnssVelocityAidConfig = GnssVelocityAidConfig()
    standstill: StandstillConfig = StandstillConfig()
    zupt: ZuptConfig = ZuptConfig()
    zaru: ZaruConfig = ZaruConfig()
    nhc: NhcConfig = NhcConfig()
    odometer: OdometerAidConfig = OdometerAidConfig()


class EkfEstimator(_VehicleAidTables, _EstimatorBase):
    """Closed-loop error-state extended Kalman filter (:mod:`aidnav.estimation.ekf`).

    Attributes
    ----------
    gravity : {"truth", "normal", "gradiometer"}
        Gravity source of the mechanization (and meaning of the ``gravity`` block).
    gradient_rule : {"trapezoid", "first-order"}
        Integration rule of gradiometer-derived gravity (``gravity = "gradiometer"``).
    aids : list of {"baro", "fixes", "gradient_map", "gnss_velocity", "zupt", "zaru", "nhc", "odometer"}
        Measurements used (:mod:`aidnav.estimation.aids`, :mod:`aidnav.estimation.vehicle_aids`). An aid whose sensor section is disabled is skipped (and the
        ``baro_bias`` block dropped without baro), so ``--set sensors.baro.enabled=false``
        runs the same estimator unaided in height. ``"gradient_map"`` matches the
        gradiometer against ``gradient_map`` (and needs that table); the older spelling
        ``"gradient-map"`` is read as ``"gradient_map"``.
    gradient_map : GradientMapConfig, optional
        The map of the ``"gradient_map"`` aid.
    gnss_velocity, standstill, zupt, zaru, nhc, odometer : tables
        Parameters of those aids (:mod:`aidnav.io.schema_aids`); ``standstill`` is the
        detector of the stops for ``zupt`` and ``zaru``.
    states : list of str or table
        Error-state blocks in order, ``pos``, ``vel``, ``att`` first; a table
        ``{name = "...", sigma0 = ..., process = ..., ...}`` overrides the defaults.
    covariance_step_s : float
        Covariance (and error-model) step, > 0 [s]; the mechanization runs at the IMU rate.
    gate_probability : float
        Acceptance probability of the chi-square innovation gate, in (0, 1).
    gate_reopen_after : int
        After this many consecutive rejections of one aid, its next measurement is accepted,
        the navigation covariance first inflated to put it on the gate's edge (the filter has
        lost its way rather than the aid); 0: never. The default 10 recovers from a burst of
        bad fixes that would otherwise lock the filter out for good (on the real drive, ten
        seconds of fixes 4 m off: 111 m of error at 0, 9 cm after the burst at 10), and is not
        reached by the isolated outliers a gate is for.
    initial_error_scale : float
        The run starts from the truth plus ``initial_error_scale`` times an error drawn from
        the ``pos``, ``vel``, ``att`` sigma0 (the filter's ``P0`` is not changed); 0 starts
        from the truth, for studies in which one error source alone is to act.
    """

    kind: Literal["ekf"]
    gradient_rule: Literal["trapezoid", "first-order"] = "trapezoid"
    aids: list[Literal["baro", "fixes", "gradient_map", "gnss_velocity", "zupt", "zaru", "nhc", "odometer"]] = ["baro", "fixes"]
    gradient_map: GradientMapConfig | None = None
    states: list[Union[str, StateBlockConfig]] = ["pos", "vel", "att", "accel_bias", "gyro_bias"]
    covariance_step_s: float = Field(0.1, gt=0.0, le=10.0)
    gate_probability: float = Field(0.999, gt=0.0, lt=1.0)
    gate_reopen_after: int = Field(10, ge=0)
    initial_error_scale: float = Field(1.0, ge=0.0, le=10.0)

    @field_validator("aids", mode="before")
    @classmethod
    def _one_spelling(cls, value):
        return [("gradient_map" if a == "gradient-map" else a) for a in value] if isinstance(value, list) else value

    @model_validator(mode="after")
    def _known_blocks(self) -> EkfEstimator:
        from aidnav.estimation.states import BLOCK_COMPONENTS  # lazy: the estimation package loads numba

        names = [b if isinstance(b, str) else b.name for b in self.states]
        for name in names:
            if name not in BLOCK_COMPONENTS:
                raise field_error("states", f"block names among {sorted(BLOCK_COMPONENTS)}{renamed_key(name)}", name)
        if len(set(names)) != len(names):
            raise field_error("states", "each block once", names)
        if names[:3] != ["pos", "vel", "att"]:
            raise field_error("states", "['pos', 'vel', 'att'] first", names)
        if ("gradient_map" in self.aids) != (self.gradient_map is not None):
            raise field_error(
                "gradient_map", "a gradient_map table exactly when aids has 'gradient_map'", {"aids": self.aids, "gradient_map": self.gradient_map is not None}
            )
        return self


class RtsEstimator(_Section):
    """Rauch-Tung-Striebel smoother on the output of an EKF of the same scenario
    (:mod:`aidnav.estimation.rts`): the filter's record run backwards.

    Attributes
    ----------
    filter : str
        Name of the ``kind = "ekf"`` estimator it smooths, declared before it.
    """

    kind: Literal["rts"]
    filter: str


class SmootherEstimator(_VehicleAidTables, _EstimatorBase):
    """GTSAM factor-graph smoother of the whole record (:mod:`aidnav.estimation.smoother`).

    Attributes
    ----------
    gravity : {"truth", "normal", "gradiometer"}
        ``truth`` / ``normal``: each node interval's gravitation tied to that field;
        ``gradiometer``: gravitation variables linked by the measured gradients, known at the
        start and the end (from the true field).
    init : str
        Name of the ``kind = "ekf"`` estimator, declared before it, whose trajectory
        initialises the graph (and whose initial state and sigmas give the start prior).
    aids : list of {"baro", "fixes", "gnss_velocity", "zupt", "zaru", "nhc", "odometer"}
        Measurements used; an aid whose sensor section is disabled is skipped. The land-vehicle
        aids are factors at the nodes (:mod:`aidnav.estimation.smoother_aids`), with the
        parameters of the EKF's tables (``gnss_velocity``, ``standstill``, ``zupt``, ``zaru``,
        ``nhc``, ``odometer``); ``gradient_map`` is an EKF aid only.
    node_interval_s : float
        Node spacing [s].
    gravity_sigma_mgal : float
        Field mode: sigma of each interval's tie to the field [mGal] (the model's error:
        about the anomaly RMS for ``normal``; 1e-3 for ``truth``).
    gravity_correlation_length_m : float
        ``gravity = "normal"``: the model's error is an anomaly correlated along the track, a
        first-order Gauss-Markov process in distance of that correlation length [m] (the EKF's
        default for normal gravity); ``truth`` ties each interval independently.
    known_gravity_sigma_mgal : float
        Gradiometer mode: sigma of the gravitation known at the start and the end [mGal].
    max_iterations : int
        Gauss-Newton iterations before the run fails.
    imu_calibration : {"none", "init"}
        ``init``: the IMU samples are corrected by the last estimate of the ``init`` EKF's
        scale-factor, misalignment and constant-bias blocks
        (:func:`aidnav.pipeline.calibrated_imu`) before they are preintegrated; the smoother
        has no variables for scale factors and misalignments, and its bias variables take what
        is left. ``none``: the samples as recorded.
    """

    kind: Literal["smoother"]
    init: str
    aids: list[Literal["baro", "fixes", "gnss_velocity", "zupt", "zaru", "nhc", "odometer"]] = ["baro", "fixes"]
    node_interval_s: float = Field(1.0, ge=0.1, le=10.0)
    gravity_sigma_mgal: float = Field(30.0, gt=0.0, allow_inf_nan=False)
    gravity_correlation_length_m: float = Field(20.0e3, gt=0.0, allow_inf_nan=False)
    known_gravity_sigma_mgal: float = Field(0.1, gt=0.0, allow_inf_nan=False)
    max_iterations: int = Field(20, ge=1, le=200)
    imu_calibration: Literal["none", "init"] = "none"


ESTIMATOR_KINDS = (InsEstimator, EkfEstimator, RtsEstimator, SmootherEstimator)
"""Estimator models, selected by their ``kind``."""
Estimator = Annotated[Union[ESTIMATOR_KINDS], Field(discriminator="kind")]

ESTIMATOR_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")
"""An estimator name: it names the table, the results file ``arrays/<name>.npz`` and a
dotted ``--set`` key, so it has no dots, slashes or spaces."""
RESERVED_NAMES = frozenset({"truth"})
"""Names an estimator cannot take: ``arrays/truth.npz`` holds the reference trajectory."""


# --------------------------------------------------------------------------- [output], root


class OutputConfig(_Section):
    """``[output]``: what the results bundle keeps.

    Attributes
    ----------
    decimate_hz : float
        Sampling rate of the saved arrays, > 0 and at most the IMU rate [Hz].
    """

    decimate_hz: float = Field(1.0, gt=0.0)


class ScenarioConfig(_Section):
    """A whole scenario file, validated (the root model).

    A simulated scenario has a ``[trajectory]``; a recorded one a ``[data]`` section
    (:mod:`aidnav.io.schema_data`) instead, whose ``[gravity]`` then defaults to the normal
    field and is the model of the estimators (no truth field exists).
    """

    scenario: ScenarioSection
    trajectory: TrajectoryConfig | None = None
    data: DataConfig | None = None
    gravity: GravityConfig = GravityConfig()
    sensors: SensorsConfig = SensorsConfig()
    estimators: dict[str, Estimator] = Field(min_length=1)
    output: OutputConfig = OutputConfig()
    _source: Any = PrivateAttr(default=None)
    """How the configuration was made (:class:`aidnav.io.scenario.ScenarioSource`), for
    :func:`aidnav.io.scenario.vary`."""

    def __eq__(self, other: object) -> bool:
        """Equal configurations have equal values, however each was made."""
        return type(self) is type(other) and self.__dict__ == other.__dict__

    __hash__ = _Section.__hash__

    @model_validator(mode="after")
    def _consistent(self) -> ScenarioConfig:
        if self.trajectory is None and self.data is None:  # the message of a missing required table, as before [data]
            raise ConfigError("trajectory: expected a value (required key), got nothing")
        if self.trajectory is not None and self.data is not None:
            raise field_error("trajectory", "exactly one of [trajectory] (simulated) and [data] (recorded)", "both")
        if self.data is not None:
            for name, est in self.estimators.items():
                if getattr(est, "gravity", "normal") != "normal":
                    raise field_error(f"estimators.{name}.gravity", "'normal' with recorded [data] (no truth field)", est.gravity)
        names = list(self.estimators)
        for i, (name, est) in enumerate(self.estimators.items()):
            if not ESTIMATOR_NAME.fullmatch(name) or name in RESERVED_NAMES:
                raise field_error(
                    f"estimators.{name}", f"a name of letters, digits, '-' and '_' other than {sorted(RESERVED_NAMES)}", name
                )
            source = {"rts": "filter", "smoother": "init"}.get(est.kind)
            if source is not None:
                ekfs = [n for n in names[:i] if self.estimators[n].kind == "ekf"]
                if getattr(est, source) not in ekfs:
                    raise field_error(f"estimators.{name}.{source}", f"the name of an ekf estimator declared before it, one of {ekfs}", getattr(est, source))
            if getattr(est, "gravity", None) == "gradiometer" and not self.sensors.gradiometer.enabled:
                raise field_error(
                    f"estimators.{name}.gravity",
                    "a source whose sensor is enabled (sensors.gradiometer.enabled = false)",
                    est.gravity,
                )
        if self.output.decimate_hz > self.sensors.imu.rate_hz:
            raise field_error(
                "output.decimate_hz", f"<= sensors.imu.rate_hz = {self.sensors.imu.rate_hz!r}", self.output.decimate_hz
            )
        return self


class SimulationConfig(ScenarioConfig):
    """A scenario as ``aidnav simulate`` reads it: the world and the sensors only; an
    ``[estimators]`` table, if present, is dropped unread (it is neither needed nor validated)."""

    estimators: dict[str, Estimator] = Field(default_factory=dict)


def resolve_trajectory_file(raw: dict, scenario_dir) -> dict:
    """A copy of raw scenario tables with a relative ``trajectory.file`` taken from ``scenario_dir``."""
    traj = raw.get("trajectory")
    if not (isinstance(traj, dict) and isinstance(traj.get("file"), str) and traj["file"] and not Path(traj["file"]).is_absolute()):
        return raw
    return {**raw, "trajectory": {**traj, "file": str(Path(scenario_dir) / traj["file"])}}
