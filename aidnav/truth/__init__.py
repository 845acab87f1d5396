"""Truth: profiles chained from segments, with exact kinematics.

Build a profile with ``build_profile`` from a ``Start`` and a sequence of
segments (aircraft: ``Level``, ``Turn``, ``Climb``, ``Accelerate``;
ground vehicle: ``Level``, ``Accelerate``, ``RoadTurn``, ``Grade``,
``Static``), then ask ``Profile.motion`` for an ``aidnav.records.Motion``
at any times. A ``TabulatedMotion`` (waypoints, or a motion file read by
``read_motion_file``) offers the same ``motion``. ``ride.RiddenProfile`` adds the sideslip,
suspension and creep of a real car (``ride.Ride``) to a profile. ``sampled.SampledMotion`` is the truth at
a sensor's instants, evaluated only where a stage needs it (a long run never holds it whole).
"""

from aidnav.truth.profiles import PATHS, Profile, build_profile
from aidnav.truth.segments import MAX_BANK_RAD, Accelerate, Climb, Grade, Level, RoadTurn, Segment, Start, Static, Turn
from aidnav.truth.tabulated import TabulatedMotion, read_motion_file

__all__ = [
    "MAX_BANK_RAD", "PATHS", "Accelerate", "Climb", "Grade", "Level", "Profile", "RoadTurn", "Segment", "Start", "Static",
    "TabulatedMotion", "Turn", "build_profile", "read_motion_file",
]  # fmt: skip
