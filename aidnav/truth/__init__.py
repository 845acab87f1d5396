"""Truth: profiles chained from segments, with exact kinematics.

Build a profile with :func:`build_profile` from a :class:`Start` and a sequence of
segments (aircraft: :class:`Level`, :class:`Turn`, :class:`Climb`, :class:`Accelerate`;
ground vehicle: :class:`Level`, :class:`Accelerate`, :class:`RoadTurn`, :class:`Grade`,
:class:`Static`), then ask :meth:`Profile.motion` for an :class:`aidnav.records.Motion`
at any times.
"""

from aidnav.truth.profiles import PATHS, Profile, build_profile
from aidnav.truth.segments import MAX_BANK_RAD, Accelerate, Climb, Grade, Level, RoadTurn, Segment, Start, Static, Turn

__all__ = [
    "MAX_BANK_RAD", "PATHS", "Accelerate", "Climb", "Grade", "Level", "Profile", "RoadTurn", "Segment", "Start", "Static", "Turn",
    "build_profile",
]  # fmt: skip
