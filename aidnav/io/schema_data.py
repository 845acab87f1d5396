"""The ``[data]`` section: recorded samples a scenario reads instead of simulating them.

With ``[data]`` the sensor sections still describe the instruments' error models (the
filter's noise densities and initial sigmas come from them); ``[data]`` says where the
samples come from and how to read them. ``[trajectory]`` is then not needed (the motion is
whatever was recorded) and ``[gravity]`` defaults to the normal field.

Tables
------
``[data.imu]`` (required)
    ``file``, ``format`` (``"imu-log"``: a plain CSV log read with the column/unit/rotation
    keys of :class:`aidnav.io.readers.ImuLogSpec`; ``"aidnav-csv"``: aidnav's own
    ``imu.csv``), ``tag_file`` (an RTKLIB time-tag file of the log), ``time_origin_s`` (the
    time of a zero counter), ``time_offset_s`` (added to the tags, ``t_true = t_tag + offset``),
    ``uniform_clock`` (replace jittered tags by the least-squares line through them, see
    :func:`aidnav.io.recorded.uniform_clock`), an optional ``start_s`` / ``end_s`` window in
    seconds from the first sample.
``[data.fixes]``
    ``file``, ``format`` (RTKLIB ``.pos``, UBX, NMEA, arrays or an aidnav file), ``quality``
    (statuses kept), ``lever_arm_b_m`` (antenna relative to the IMU, body axes), the sigma
    scaling and floor, ``time_offset_s``, ``velocity`` (the velocity the alignment uses:
    differenced fixes or the receiver's).
``[data.baro]``, ``[data.gradiometer]``, ``[data.odometer]``
    ``file`` and ``format`` (``"aidnav-csv"`` or ``"aidnav-hdf5"``; an odometer file:
    ``t_s, speed_mps``).
``[data.reference]``
    A track to score against: RTKLIB ``.pos`` or UBX (positions and velocities), arrays
    (positions, optionally velocities and attitude) or an aidnav truth file.
``[data.alignment]``
    Parameters of :func:`aidnav.ins.alignment.coarse_alignment`.

File names (``file``, ``tag_file``) are relative to the scenario file (absolute names are taken as they are):
:func:`resolve_data_paths` makes them absolute in the raw tables before validation (for the
scenario loader, which knows the file), and :func:`aidnav.io.recorded.resolve_data_file`
resolves a name against a folder and names the key of a missing file.
"""

from __future__ import annotations

import copy
import datetime as dt
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import ConfigDict, Field, model_validator

from aidnav.errors import field_error
from aidnav.io.base import StrictModel

DATA_FILE_TABLES = ("imu", "fixes", "baro", "gradiometer", "odometer", "reference")
"""The ``[data.*]`` tables that name a file."""
FILE_KEYS = ("file", "tag_file")
"""The keys of those tables that name a file."""


def resolve_data_paths(raw: dict, scenario_dir) -> dict:
    """A copy of raw scenario tables with every relative ``data.<table>.file`` made absolute.

    Parameters
    ----------
    raw : dict
        Scenario tables as read from TOML (not validated); not modified.
    scenario_dir : str or Path
        Folder of the scenario file.

    Returns
    -------
    dict
        The tables with ``file`` values ``str(scenario_dir / file)`` where they were relative;
        anything that is not a table with a text ``file`` is left for validation to report.
    """
    out = copy.deepcopy(raw)
    data = out.get("data")
    if not isinstance(data, dict):
        return out
    for key in DATA_FILE_TABLES:
        table = data.get(key)
        for name in FILE_KEYS:
            if isinstance(table, dict) and isinstance(table.get(name), str) and table[name] and not Path(table[name]).is_absolute():
                table[name] = str(Path(scenario_dir) / table[name])
    return out


Vector3 = Annotated[list[float], Field(min_length=3, max_length=3)]
"""Three numbers ``[x, y, z]`` (TOML arrays arrive as lists)."""
Columns3 = Annotated[list[str], Field(min_length=3, max_length=3)]
"""Three column names ``[x, y, z]``."""


class _Table(StrictModel):
    """A ``[data.*]`` table: unknown keys rejected, frozen, finite floats, strict types."""

    model_config = ConfigDict(allow_inf_nan=False, strict=True)


class _FileTable(_Table):
    """A table naming one file (relative to the scenario file)."""

    file: str = Field(min_length=1)


class _TrackTable(_FileTable):
    """A table naming a track file, which may hold arrays (``format = "arrays"``).

    Attributes
    ----------
    time_column, position_columns, position_frame
        Arrays of ``format = "arrays"`` (:func:`aidnav.io.readers.read_track_arrays`): the
        time [s] and the position (``"llh-deg"``: latitude and longitude [deg], ellipsoidal
        height [m]; ``"ecef-m"``: ECEF [m]).
    """

    format: str
    time_column: str | None = None
    position_columns: Columns3 | None = None
    position_frame: Literal["llh-deg", "ecef-m"] = "llh-deg"

    _array_keys: tuple[str, ...] = ("time_column", "position_columns")
    """The keys that name arrays (given exactly with ``format = "arrays"``)."""

    def _check_arrays(self, table: str) -> None:
        """Raise when ``format = "arrays"`` lacks a column key, or another format has one."""
        for key in ("time_column", "position_columns"):
            if self.format == "arrays" and getattr(self, key) is None:
                raise field_error(f"{table}.{key}", "a value (format = 'arrays')", None)
        if self.format != "arrays":
            for key in self._array_keys:
                if getattr(self, key) is not None:
                    raise field_error(f"{table}.{key}", f"no array columns with format = {self.format!r}", getattr(self, key))


class ImuDataConfig(_FileTable):
    """``[data.imu]``: the recorded IMU samples.

    Attributes
    ----------
    file : str
        The log, relative to the scenario file.
    format : {"imu-log", "arrays", "aidnav-csv", "aidnav-hdf5"}
        A plain IMU log with declared columns, units and axes; NumPy or HDF5 arrays with the
        same keys, the columns naming arrays (``*.npz`` keys, HDF5 dataset paths, ``name[k]``
        for column ``k`` of a 2-D array, or the ``column_names`` of a ``*.npy`` table,
        :func:`aidnav.io.readers.array_columns`); or the files ``aidnav simulate`` writes
        (CSV, or the ``imu`` group of an HDF5 file).
    time_column, accel_columns, gyro_columns, accel_unit, gyro_unit, time_unit,
    seconds_per_count, sensor_to_body_rpy_deg, column_names, max_gap_factor
        The :class:`aidnav.io.readers.ImuLogSpec` fields (``imu-log`` and ``arrays`` only; ``accel_columns``
        and ``gyro_columns`` required there, ``time_column`` unless ``tag_file``).
    tag_file : str, optional
        RTKLIB time-tag file of the log (``imu-log`` only), relative to the scenario file: with
        a counter column the counter is fitted to the tags' write times, without one each line
        takes its write time.
    time_origin_s : float
        Time of a zero in the time column [s], any magnitude: the GPST (seconds since 1970) of
        a counter's zero. Not with ``tag_file``.
    time_offset_s : float
        Added to the sample times [s]: ``t_true = t_tag + time_offset_s`` (a latency, within
        +-10 s; an epoch goes in ``time_origin_s``).
    uniform_clock : bool
        Replace the tags by the least-squares line through them (a sensor sampling on its
        own clock, logged with jittered or quantised tags).
    start_s, end_s : float, optional
        Window kept, in seconds from the first sample (after the offset).
    """

    format: Literal["imu-log", "arrays", "aidnav-csv", "aidnav-hdf5"]
    time_column: str | None = None
    accel_columns: Columns3 | None = None
    gyro_columns: Columns3 | None = None
    accel_unit: Literal["g", "m/s^2"] = "m/s^2"
    gyro_unit: Literal["deg/s", "rad/s"] = "rad/s"
    time_unit: Literal["s", "ms", "us", "ns", "count"] = "s"
    seconds_per_count: float | None = Field(None, gt=0.0)
    sensor_to_body_rpy_deg: Vector3 = [0.0, 0.0, 0.0]
    column_names: list[str] | None = None
    max_gap_factor: float = Field(5.0, gt=1.0)
    tag_file: str | None = Field(None, min_length=1)
    time_origin_s: float = 0.0
    time_offset_s: float = Field(0.0, ge=-10.0, le=10.0)
    uniform_clock: bool = False
    start_s: float | None = Field(None, ge=0.0)
    end_s: float | None = Field(None, gt=0.0)

    @model_validator(mode="after")
    def _consistent(self) -> ImuDataConfig:
        log_keys = ("time_column", "accel_columns", "gyro_columns")
        if self.format in ("imu-log", "arrays"):
            for key in log_keys:
                if getattr(self, key) is None and not (key == "time_column" and self.tag_file is not None):
                    raise field_error(f"imu.{key}", f"a value (format = {self.format!r})", None)
            if (self.time_unit == "count") != (self.seconds_per_count is not None):
                raise field_error("imu.seconds_per_count", "a tick > 0 exactly when time_unit = 'count'", self.seconds_per_count)
        else:
            given = [k for k in (*log_keys, "seconds_per_count", "column_names", "tag_file") if getattr(self, k) is not None]
            if given:
                raise field_error(f"imu.{given[0]}", f"no log-reader keys with format = {self.format!r}", getattr(self, given[0]))
        if self.tag_file is not None and self.time_origin_s != 0.0:
            raise field_error("imu.time_origin_s", "0 with a tag_file (the tags give the origin)", self.time_origin_s)
        if self.start_s is not None and self.end_s is not None and not self.end_s > self.start_s:
            raise field_error("imu.end_s", f"> start_s = {self.start_s!r}", self.end_s)
        return self


QUALITY_NAMES = {"fix": 1, "float": 2, "sbas": 3, "dgps": 4, "single": 5, "ppp": 6}
"""Names of the RTKLIB solution statuses Q (UBX and NMEA statuses are mapped onto them)."""


class FixesDataConfig(_TrackTable):
    """``[data.fixes]``: recorded position fixes (GNSS).

    The sigma of a fix is ``max(sigma_floor_m, sigma * sigma_scale * quality_sigma_scale[Q])``
    per NED axis, with ``sigma`` the file's (or ``sigma_m``).

    Attributes
    ----------
    file : str
    format : {"rtklib-pos", "ubx", "nmea", "aidnav-csv", "aidnav-hdf5"}
        RTKLIB solution, u-blox UBX (``NAV-PVT``), NMEA (``GGA`` with ``RMC``/``VTG``), or the
        files of ``aidnav simulate`` (:mod:`aidnav.io.receivers`, :mod:`aidnav.io.readers`).
    quality : list of int
        Solution statuses kept (RTKLIB Q: 1 fix, 2 float, 3 SBAS, 4 DGPS, 5 single, 6 PPP);
        not for the aidnav formats.
    time_offset_s : float
        Added to the fix times [s], ``t_true = t_tag + time_offset_s`` (a receiver that tags its
        fixes 0.12 s late needs -0.12), within +-10 s.
    lever_arm_b_m : (3,) float
        Antenna position relative to the IMU, body axes (forward, right, down) [m].
    sigma_m : float or (3,) float, optional
        One-sigma of every fix per NED axis [m], in place of the file's; required for NMEA
        (``GGA`` has none).
    sigma_scale : float
        Factor on the sigmas, > 0.
    quality_sigma_scale : table of float
        Factor on the sigmas per status name (``fix``, ``float``, ``sbas``, ``dgps``,
        ``single``, ``ppp``); statuses not named keep 1.
    sigma_floor_m : float
        Smallest sigma per axis [m] (an RTK filter's formal sigma of a few millimetres is
        optimistic for a car's antenna).
    date : str, optional
        UTC date ``YYYY-MM-DD`` of an NMEA log without ``RMC`` sentences.
    time_column, position_columns, position_frame
        The arrays of ``format = "arrays"`` (:class:`_TrackTable`).
    sigma_columns : (3,) str, optional
        Arrays of the NED sigmas [m] (``format = "arrays"``; else ``sigma_m``).
    velocity : {"positions", "receiver"}
        Velocity the alignment takes its static window and heading from: central
        differences of the fixes (no lag), or the receiver's own (RTKLIB ``vn, ve, vu``;
        on the rtklibexplorer drive these lag the positions by about 0.14 s).
    """

    format: Literal["rtklib-pos", "ubx", "nmea", "arrays", "aidnav-csv", "aidnav-hdf5"]
    quality: list[int] = [1]
    sigma_columns: Columns3 | None = None
    time_offset_s: float = Field(0.0, ge=-10.0, le=10.0)
    lever_arm_b_m: Vector3 = [0.0, 0.0, 0.0]
    sigma_m: float | Vector3 | None = None
    sigma_scale: float = Field(1.0, gt=0.0, le=1000.0)
    quality_sigma_scale: dict[str, float] = {}
    sigma_floor_m: float = Field(0.0, ge=0.0, le=1000.0)
    date: str | None = None
    velocity: Literal["positions", "receiver"] = "positions"

    _array_keys = ("time_column", "position_columns", "sigma_columns")

    @model_validator(mode="after")
    def _quality(self) -> FixesDataConfig:
        if not self.quality or any(q not in range(1, 7) for q in self.quality):
            raise field_error("fixes.quality", "RTKLIB statuses among 1..6", list(self.quality))
        for name, k in self.quality_sigma_scale.items():
            if name not in QUALITY_NAMES or not 0.0 < k <= 1000.0:
                raise field_error(f"fixes.quality_sigma_scale.{name}", f"a factor in (0, 1000] for one of {list(QUALITY_NAMES)}", k)
        if self.sigma_m is not None and not all(0.0 < x <= 1000.0 for x in np.atleast_1d(self.sigma_m)):
            raise field_error("fixes.sigma_m", "sigmas in (0, 1000] m", self.sigma_m)
        if self.format == "nmea" and self.sigma_m is None:
            raise field_error("fixes.sigma_m", "the fixes' sigma (NMEA GGA gives none)", None)
        self._check_arrays("fixes")
        if self.format == "arrays":
            if self.sigma_columns is None and self.sigma_m is None:
                raise field_error("fixes.sigma_m", "sigma_columns or sigma_m with format = 'arrays'", None)
        if self.date is not None:
            try:
                dt.date.fromisoformat(self.date)
            except ValueError:
                raise field_error("fixes.date", "a date YYYY-MM-DD", self.date) from None
        if any(abs(x) > 100.0 for x in self.lever_arm_b_m):
            raise field_error("fixes.lever_arm_b_m", "components within +-100 m", list(self.lever_arm_b_m))
        return self


class CsvDataConfig(_FileTable):
    """``[data.baro]`` / ``[data.gradiometer]`` / ``[data.odometer]``: a record in aidnav's CSV or HDF5 format."""

    format: Literal["aidnav-csv", "aidnav-hdf5"] = "aidnav-csv"


class ReferenceDataConfig(_TrackTable):
    """``[data.reference]``: the track the estimates are scored against.

    Attributes
    ----------
    file : str
    format : {"rtklib-pos", "ubx", "arrays", "aidnav-csv", "aidnav-hdf5"}
        An RTKLIB solution or a u-blox ``NAV-PVT`` log (positions and velocities; the attitude
        is not scored), NumPy or HDF5 arrays (a reference INS/GNSS solution), or an aidnav
        truth file.
    quality : list of int
        Statuses kept (``rtklib-pos`` and ``ubx``).
    lever_arm_b_m : (3,) float
        Reference point relative to the IMU, body axes [m] (the antenna of an RTK track).
    time_column, position_columns, position_frame
        The arrays of ``format = "arrays"`` (:class:`_TrackTable`).
    velocity_columns : (3,) str, optional
        Arrays of the velocity north, east, down [m/s] (``format = "arrays"``); without them
        the velocity is the central difference of the positions.
    rpy_columns : (3,) str, optional
        Arrays of roll, pitch and heading [deg] of the body (``format = "arrays"``); needed
        for ``[data.initial] source = "reference"``.
    """

    format: Literal["rtklib-pos", "ubx", "arrays", "aidnav-csv", "aidnav-hdf5"]
    quality: list[int] = [1]
    lever_arm_b_m: Vector3 = [0.0, 0.0, 0.0]
    velocity_columns: Columns3 | None = None
    rpy_columns: Columns3 | None = None

    _array_keys = ("time_column", "position_columns", "velocity_columns", "rpy_columns")

    @model_validator(mode="after")
    def _arrays(self) -> ReferenceDataConfig:
        self._check_arrays("reference")
        return self

    @property
    def has_attitude(self) -> bool:
        """Whether the track carries the body attitude (an aidnav truth file, or ``rpy_columns``)."""
        return self.format in ("aidnav-csv", "aidnav-hdf5") or self.rpy_columns is not None


class InitialConfig(_Table):
    """``[data.initial]``: where the estimators' initial state comes from.

    Attributes
    ----------
    source : {"alignment", "reference", "attitude"}
        ``alignment``: the coarse alignment of ``[data.alignment]`` (a land vehicle or a
        pedestrian: at rest, then moving, or moving only), with its covariance as the
        navigation block of the filters' ``P0``; ``reference``: the ``[data.reference]``
        truth (an aidnav truth file, with attitude) interpolated to the first IMU sample, with
        the filters' own ``P0`` -- the start of a simulated run, for re-running a simulation
        from its exported files; ``attitude``: ``rpy_deg`` at the first IMU sample inside the
        fixes, position and velocity from the fixes.
    rpy_deg : (3,) float, optional
        Roll, pitch, heading [deg] (``source = "attitude"``).
    sigma_att_deg : (3,) float
        Sigma of the attitude error about north, east, down [deg] (``source = "attitude"``).
    """

    source: Literal["alignment", "reference", "attitude"] = "alignment"
    rpy_deg: Vector3 | None = None
    sigma_att_deg: Vector3 = [1.0, 1.0, 5.0]

    @model_validator(mode="after")
    def _attitude(self) -> InitialConfig:
        if (self.source == "attitude") != (self.rpy_deg is not None):
            raise field_error("initial.rpy_deg", "roll, pitch, heading exactly when source = 'attitude'", self.rpy_deg)
        if not all(0.0 < x <= 180.0 for x in self.sigma_att_deg):
            raise field_error("initial.sigma_att_deg", "sigmas in (0, 180] deg", list(self.sigma_att_deg))
        return self


class AlignmentConfig(_Table):
    """``[data.alignment]``: coarse alignment of a land vehicle (:mod:`aidnav.ins.alignment`).

    Attributes
    ----------
    max_static_speed_mps : float
        GNSS speed below which the vehicle is at rest [m/s].
    min_static_s : float
        Shortest static window [s].
    min_course_speed_mps : float, optional
        Speed above which the GNSS course is the body heading [m/s]; not given: the speed at
        which one epoch's course sigma is 0.05 rad
        (:func:`aidnav.ins.alignment.course_speed_threshold`; 0.8 m/s for RTK at 4 Hz). A
        record without a static window is aligned in motion above it.
    course_fixes : int
        GNSS epochs averaged for the heading.
    sideslip_deg : float
        Sigma of the angle between the body forward axis and the velocity [deg].
    remove_static_gyro_bias : bool
        Subtract the mean gyro output of the static window (bias; the Earth rate, below the
        noise of a MEMS gyro, is removed with it) from every IMU sample.
    """

    max_static_speed_mps: float = Field(0.05, gt=0.0, le=1.0)
    min_static_s: float = Field(5.0, gt=0.0)
    min_course_speed_mps: float | None = Field(None, gt=0.0)
    course_fixes: int = Field(8, ge=1)
    sideslip_deg: float = Field(0.5, ge=0.0, le=10.0)
    remove_static_gyro_bias: bool = True


class DataConfig(_Table):
    """``[data]``: where the samples of a recorded scenario come from."""

    imu: ImuDataConfig
    fixes: FixesDataConfig | None = None
    baro: CsvDataConfig | None = None
    gradiometer: CsvDataConfig | None = None
    odometer: CsvDataConfig | None = None
    reference: ReferenceDataConfig | None = None
    alignment: AlignmentConfig = AlignmentConfig()
    initial: InitialConfig = InitialConfig()

    @model_validator(mode="after")
    def _initialisable(self) -> DataConfig:
        if self.initial.source in ("alignment", "attitude") and self.fixes is None:
            raise field_error("fixes", "a [data.fixes] table (the alignment needs the GNSS track)", None)
        if self.initial.source == "reference" and (self.reference is None or not self.reference.has_attitude):
            raise field_error(
                "reference.format", "an aidnav truth file or arrays with rpy_columns (a track with attitude) with initial.source = 'reference'",
                None if self.reference is None else self.reference.format,
            )  # fmt: skip
        return self
