"""Truth: profiles chained from segments, with exact kinematics.

Build a profile with :func:`build_profile` from a :class:`Start` and a sequence of
segments (aircraft: :class:`Level`, :class:`Turn`, :class:`Climb`, :class:`Accelerate`;
ground vehicle: :class:`Level`, :class:`Accelerate`, :class:`RoadTurn`, :class:`Grade`,
:class:`Static`), then ask :meth:`Profile.motion` for an :class:`aidnav.records.Motion`
at any times. A :class:`TabulatedMotion` (waypoints, or a motion file read by
:func:`read_motion_file`) offers the same :meth:`~TabulatedMotion.motion`.
"""

from aidnav.truth.profiles import PATHS, Profile, build_profile
from aidnav.truth.segments import MAX_BANK_RAD, Accelerate, Climb, Grade, Level, RoadTurn, Segment, Start, Static, Turn
from aidnav.truth.tabulated import TabulatedMotion, read_motion_file

__all__ = [
    "MAX_BANK_RAD", "PATHS", "Accelerate", "Climb", "Grade", "Level", "Profile", "RoadTurn", "Segment", "Start", "Static",
    "TabulatedMotion", "Turn", "build_profile", "read_motion_file",
]  # fmt: skip
