"""ECEF strapdown inertial navigation with a pluggable gravity source.

``mechanize(imu, initial, gravity) -> Trajectory`` is the free-inertial solution over a whole
record; ``Strapdown`` is the chunked engine that an estimator drives (carried
``StrapdownState``, ``Strapdown.propagate`` over index ranges, by-products ``f_e`` and
the gravitation used). Gravity sources: ``FieldGravity`` (truth or normal field at the
INS position) and ``GradiometerGravity`` (gradients integrated along the INS path).
"""

from aidnav.ins.gravity_source import (
    FieldGravity,
    GradiometerGravity,
    GravityKind,
    GravitySource,
    make_gravity_source,
)
from aidnav.ins.mechanization import (
    Propagation,
    Strapdown,
    StrapdownState,
    check_imu_steps,
    mechanize,
)

__all__ = [
    "FieldGravity",
    "GradiometerGravity",
    "GravityKind",
    "GravitySource",
    "Propagation",
    "Strapdown",
    "StrapdownState",
    "check_imu_steps",
    "make_gravity_source",
    "mechanize",
]
