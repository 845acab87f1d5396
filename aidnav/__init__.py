"""aidnav: gravity-aware aided inertial navigation.

### Conventions (used everywhere in the package)

Units
:   SI and radians inside. Non-SI values appear only at the edges (scenario files,
    reports) in suffixed names (``heading_deg``, ``gyro_bias_deg_per_h``) and are
    converted once with the factors of ``aidnav.units``.

Frames
:   ``i`` ECI, ``e`` ECEF (WGS84), ``n`` local NED, ``b`` body (forward, right, down),
    ``m`` gradiometer unit. A vector carries its frame as a suffix: ``r_e``, ``v_e``,
    ``f_b``, ``omega_ib_b`` (rate of b relative to i, coordinated in b).

Rotations
:   A direction-cosine matrix ``C_ab`` maps b-coordinates to a-coordinates:
    ``v_a = C_ab @ v_b`` and ``C_ab @ C_bc == C_ac``.

Gravity words
:   *gravitation* ``gamma`` is the mass attraction (gradient of the potential V);
    *gravity* ``g = gamma - Omega(Omega r)`` is the plumb line in the rotating frame.
    The gravitation tensor ``Gamma = d gamma / d r`` is symmetric with trace
    ``-4 pi G rho`` (0 in free air); the gravity tensor is ``Gamma - Omega^2`` with
    trace ``2 omega^2`` in free air.

Arrays
:   Time first: ``(n,)``, ``(n, 3)``, ``(n, 3, 3)``; a single sample is ``n = 1``.

Randomness
:   One scenario seed; each stage draws its own ``numpy.random.Generator``
    from ``numpy.random.SeedSequence`` children, so the same seed gives the
    same numbers bit for bit.

Errors
:   Bad input raises ``aidnav.errors.AidnavError`` (a ``ValueError``) naming
    the field, the expected and the actual value.

### Python API

``load`` a scenario, ``vary`` it, ``run`` it in memory, look at the ``Run`` (summary,
arrays, ``Run.plot``) and ``Run.write`` its bundle (``aidnav.api``).
"""

from aidnav._version import __version__

__all__ = ["load", "vary", "run", "Run", "__version__"]


def __getattr__(name: str):
    """The API of :mod:`aidnav.api`, imported on first use (``import aidnav`` stays light)."""
    if name in ("load", "vary", "run", "Run"):
        from aidnav import api

        return getattr(api, name)
    raise AttributeError(f"module 'aidnav' has no attribute {name!r}")
