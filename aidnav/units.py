"""Named unit factors: multiply a datasheet value by the factor to get SI.

``x_si = x_deg_per_h * DEG_PER_H``; divide to convert back.
"""

from __future__ import annotations

import math

G0 = 9.80665
"""Standard gravity [m/s^2], the conventional 'g' of datasheets."""

DEG = math.pi / 180.0
"""Degree [rad]."""
ARCSEC = DEG / 3600.0
"""Arc second [rad]."""
HOUR = 3600.0
"""Hour [s]."""
DEG_PER_H = DEG / HOUR
"""Degree per hour [rad/s]."""
DEG_PER_S = DEG
"""Degree per second [rad/s]."""
DEG_PER_SQRT_H = DEG / math.sqrt(HOUR)
"""Angle random walk, degree per root hour [rad/sqrt(s)]."""
DEG_PER_H_PER_SQRT_H = DEG_PER_H / math.sqrt(HOUR)
"""Rate random walk, degree per hour per root hour [rad/s/sqrt(s)]."""
MICRO_G = 1e-6 * G0
"""Micro-g [m/s^2]."""
MILLI_G = 1e-3 * G0
"""Milli-g [m/s^2]."""
MICRO_G_PER_SQRT_HZ = MICRO_G
"""Velocity random walk, micro-g per root hertz [m/s^2/sqrt(Hz)] = [m/s/sqrt(s)]."""
M_PER_S_PER_SQRT_H = 1.0 / math.sqrt(HOUR)
"""Velocity random walk, metre per second per root hour [m/s/sqrt(s)]."""
PPM = 1e-6
"""Part per million [-]."""
EOTVOS = 1e-9
"""Eotvos, unit of gravity gradient [1/s^2]."""
MGAL = 1e-5
"""Milligal [m/s^2]."""
MICROGAL = 1e-8
"""Microgal [m/s^2]."""
