"""Truth: flight profiles chained from segments, with exact kinematics.

Build a profile with :func:`build_profile` from a :class:`Start` and a sequence of
:class:`Level`, :class:`Turn`, :class:`Climb` and :class:`Accelerate` segments, then ask
:meth:`Profile.motion` for an :class:`aidnav.records.Motion` at any times.
"""

from aidnav.truth.profiles import Profile, build_profile
from aidnav.truth.segments import MAX_BANK_RAD, Accelerate, Climb, Level, Segment, Start, Turn

__all__ = ["MAX_BANK_RAD", "Accelerate", "Climb", "Level", "Profile", "Segment", "Start", "Turn", "build_profile"]
