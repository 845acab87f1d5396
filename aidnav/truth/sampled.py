"""The truth at a sensor's sample instants, evaluated where a stage needs it.

A day at 100 Hz is 8.6 million instants; the truth there (position, velocity, attitude and
their derivatives, 25 floats an instant) would take 1.7 GB. :class:`SampledMotion` keeps the
instants and the trajectory and evaluates the motion at the samples a stage needs
(:meth:`SampledMotion.take`). The trajectory's motion at a sample does not depend on which
other samples are evaluated with it, so this gives the whole record's values bit for bit.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from aidnav.records import Motion


class SampledMotion:
    """The motion of ``trajectory`` at the instants ``t_s``, evaluated on demand.

    Parameters
    ----------
    trajectory : Profile or TabulatedMotion
        Anything with ``motion(t_s) -> Motion``.
    t_s : (n,) ndarray
        Strictly increasing instants [s].

    Attributes
    ----------
    motion : Motion
        The whole record, evaluated once on first use (short runs, analyses);
        the other attributes of a :class:`Motion` (``r_e``, ``v_e``, ...) are read from it.
    """

    def __init__(self, trajectory, t_s: np.ndarray):
        self.trajectory = trajectory
        self.t_s = t_s

    def __len__(self) -> int:
        return len(self.t_s)

    def take(self, sel) -> Motion:
        """The motion at the samples ``sel`` (increasing indices, a slice or a boolean mask)."""
        return self.trajectory.motion(self.t_s[sel])

    def around(self, t_s: np.ndarray) -> Motion:
        """The motion at the samples on both sides of each of the times ``t_s`` (inside the
        record): what interpolating the record at ``t_s`` reads of it."""
        t = np.asarray(t_s, dtype=float)
        k = np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, max(len(self) - 2, 0))
        return self.take(np.unique(np.concatenate([k, np.minimum(k + 1, len(self) - 1)])))

    @cached_property
    def motion(self) -> Motion:
        return self.take(slice(None))

    def __getattr__(self, name: str):
        if name in _FIELDS:
            return getattr(self.motion, name)
        raise AttributeError(name)


_FIELDS = ("r_e", "v_e", "C_eb", "a_e", "omega_eb_b", "omega_dot_eb_b")
