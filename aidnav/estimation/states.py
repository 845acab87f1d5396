"""Error-state layout of the EKF: named blocks, their process models and initial sigmas.

A scenario chooses the blocks by name; ``StateLayout`` stacks them in the given
order (``pos``, ``vel``, ``att`` first and always present) and answers slices by name,
the total size, component labels and the initial covariance.

### Blocks

| name | size | state (components) [unit] |
|---|---|---|
| ``pos`` | 3 | ``dr_e = r_hat - r`` (x, y, z), ECEF [m] |
| ``vel`` | 3 | ``dv_e = v_hat - v`` (x, y, z), ECEF [m/s] |
| ``att`` | 3 | ``psi_e``, ``C_hat_eb = (I - [psi x]) C_eb``, ECEF [rad] |
| ``accel_bias`` | 3 | residual accelerometer bias, body axes [m/s^2] |
| ``gyro_bias`` | 3 | residual gyro bias, body axes [rad/s] |
| ``accel_bias_instability`` | 3 | second accelerometer bias term, body axes [m/s^2] |
| ``gyro_bias_instability`` | 3 | second gyro bias term, body axes [rad/s] |
| ``accel_scale`` | 3 | residual accelerometer scale factors [-] |
| ``gyro_scale`` | 3 | residual gyro scale factors [-] |
| ``accel_misalignment`` | 6 | off-diagonal accelerometer matrix terms [rad] |
| ``gyro_misalignment`` | 6 | off-diagonal gyro matrix terms [rad] |
| ``gravity`` | 3 | gravitation error, ECEF [m/s^2]: normal gravity the anomaly beside ``Gamma dr``, gradiometer gravity the whole ``gamma_hat - gamma(r)`` |
| ``gradiometer_bias`` | 5 | trace-free gradient bias, instrument axes [1/s^2] |
| ``gradiometer_bias_instability`` | 5 | second gradient bias term, instrument axes [1/s^2] |
| ``gradiometer_calibration`` | 15 | gradiometer scale factors of the six outputs [-], non-orthogonality ``theta`` (six) and rotation ``rho`` (three) of its floats [rad] |
| ``baro_bias`` | 1 | barometric height bias [m] |
| ``baro_bias_instability`` | 1 | second barometric bias term [m] |
| ``nhc_mounting`` | 2 | pitch, yaw error of the body-to-vehicle mounting [rad] |
| ``odometer_scale`` | 1 | odometer scale-factor error [-] |

Sensor error model (``aidnav.estimation.error_model`` derives the dynamics from it).
Each triad measures ``y_tilde = (I + K) y + b + w`` with ``K = diag(s) + M``: the scale
factors ``s`` on the diagonal and the misalignment ``M`` off the diagonal, a general
(non-symmetric) matrix that holds both the non-orthogonality of the sensitive axes and
the mounting misalignment (the six small angles of Grafarend 1979, eq. 7.1.4; the
scale factors are its eq. 7.1.13). ``M`` is stored row-major without its diagonal,
components ``xy, xz, yx, yz, zx, zy`` where ``M_xy`` is the response of the x sensor to
the y axis. The full 3x3 matrix ``K`` of a triad is therefore the pair
``*_scale`` + ``*_misalignment`` (3 + 6 = 9 states); there is no separate "full matrix"
block, so no state can be declared twice. The 33-state pyins-like layout is:

```text
pos vel att accel_bias gyro_bias accel_scale gyro_scale accel_misalignment gyro_misalignment
 3   3   3     3         3         3         3             6                 6
```

A bias that is the sum of a turn-on constant, a random walk and a Gauss-Markov
instability (as ``aidnav.sensors.imu`` draws it) takes two blocks: ``*_bias`` with
``random_walk`` (``sigma0`` = turn-on sigma) and ``*_bias_instability`` with
``gauss_markov``; both enter the model exactly like one bias. The gradiometer and baro
biases (a constant plus a Gauss-Markov drift in ``aidnav.sensors``) take the pair
``*_bias`` (``constant``) and ``*_bias_instability`` (``gauss_markov``) the same way: a
single Gauss-Markov block would let the constant part decay.

The ``gradiometer_calibration`` errors (:data:`aidnav.gravity.gradiometer_floats.COMMON_CALIBRATION_NAMES`)
act on the whole sensed tensor, rotation terms of a body-fixed unit included
(:func:`aidnav.gravity.gradiometer_floats.common_calibration_sensitivity`).

The gradiometer bias is the trace-free symmetric tensor (the instrument's output is
rebuilt with the Laplace condition) with the independent components
``xx, xy, xz, yy, yz``; ``zz = -xx - yy``.

### Sign conventions and closed-loop reset

Navigation blocks are *estimate minus truth*; sensor blocks are the sensor error the
INS has not yet compensated (*truth minus compensation*). After a correction ``dx`` is
applied the error state is zeroed (closed loop) and the nominal state takes it up:

```text
r_hat -= dr           v_hat -= dv           C_hat_eb = Exp(psi) C_hat_eb  (= (I + [psi x]) C_hat_eb)
b_hat += db           s_hat += ds           M_hat += dM
gravity_hat -= dgamma gradient_bias_hat += dB   baro_bias_hat += db_baro
```

The nominal compensation of a ``gauss_markov`` block must decay like the process,
``b_hat(t + dt) = exp(-dt / tau) b_hat(t)`` between corrections, so that the residual
``b - b_hat`` keeps the model's dynamics ``x' = -x / tau + w`` (a constant ``b_hat``
would add ``-b_hat / tau`` to it); ``constant`` and ``random_walk`` compensations are
held.

### Process models

``constant``
:   ``x' = 0`` (a random constant: only ``sigma0``).

``random_walk``
:   ``x' = w`` with white noise of density ``density`` [unit/sqrt(s)].

``gauss_markov``
:   ``x' = -x / tau + w``, stationary standard deviation ``sigma`` and correlation time
    ``tau_s`` [s], or a correlation *length* ``correlation_length_m`` [m] for a spatial
    process sampled along the track (``tau = L / |v|``, computed at each step from the
    speed; a process at rest stays constant). Driving density ``sqrt(2 sigma^2 / tau)``.

The navigation blocks (``pos``, ``vel``, ``att``) take only ``constant``: their dynamics
are the navigation error equations, driven by the sensor noises of
``aidnav.estimation.error_model.ErrorModelParams``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Literal

import numpy as np

from aidnav.errors import field_error
from aidnav.gravity.gradiometer_floats import COMMON_CALIBRATION_NAMES

_XYZ = ("x", "y", "z")
MISALIGNMENT_PAIRS: tuple[tuple[int, int], ...] = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))
"""(row, column) of the misalignment components ``xy, xz, yx, yz, zx, zy`` in ``K``."""
GRADIENT_COMPONENTS: tuple[tuple[int, int], ...] = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2))
"""(row, column) of the independent trace-free tensor components ``xx, xy, xz, yy, yz``."""

NAV_BLOCKS = ("pos", "vel", "att")
"""The blocks every layout starts with, in this order."""

BLOCK_COMPONENTS: dict[str, tuple[str, ...]] = {
    "pos": _XYZ,
    "vel": _XYZ,
    "att": _XYZ,
    "accel_bias": _XYZ,
    "gyro_bias": _XYZ,
    "accel_bias_instability": _XYZ,
    "gyro_bias_instability": _XYZ,
    "accel_scale": _XYZ,
    "gyro_scale": _XYZ,
    "accel_misalignment": tuple(_XYZ[i] + _XYZ[j] for i, j in MISALIGNMENT_PAIRS),
    "gyro_misalignment": tuple(_XYZ[i] + _XYZ[j] for i, j in MISALIGNMENT_PAIRS),
    "gravity": _XYZ,
    "gradiometer_bias": tuple(_XYZ[i] + _XYZ[j] for i, j in GRADIENT_COMPONENTS),
    "gradiometer_bias_instability": tuple(_XYZ[i] + _XYZ[j] for i, j in GRADIENT_COMPONENTS),
    "gradiometer_calibration": COMMON_CALIBRATION_NAMES,
    "baro_bias": ("h",),
    "baro_bias_instability": ("h",),
    "nhc_mounting": ("pitch", "yaw"),
    "odometer_scale": ("s",),
}
"""Every known block and the names of its components (the block size is their count)."""

GRADIOMETER_BIAS_BLOCKS = ("gradiometer_bias", "gradiometer_bias_instability")
"""The blocks whose sum is the gradiometer output bias (instrument axes)."""
GRADIOMETER_BLOCKS = (*GRADIOMETER_BIAS_BLOCKS, "gradiometer_calibration")
"""The gradiometer's error blocks, which act through the gravity error."""
BARO_BIAS_BLOCKS = ("baro_bias", "baro_bias_instability")
"""The blocks whose sum is the barometric height bias."""

GYRO_BIAS_BLOCKS = ("gyro_bias", "gyro_bias_instability")
"""The blocks whose sum is the residual gyro bias ``x_bg``."""

def triad_matrix(scale=None, misalignment=None) -> np.ndarray:
    """``K = diag(s) + M`` (3, 3) of a triad from its scale factors ``s`` (3,) and its misalignment
    components (6,) in the order of :data:`MISALIGNMENT_PAIRS`; a part given as None is zero."""
    K = np.zeros((3, 3))
    if scale is not None:
        K[np.diag_indices(3)] = scale
    if misalignment is not None:
        for c, (i, j) in enumerate(MISALIGNMENT_PAIRS):
            K[i, j] = misalignment[c]
    return K


Process = Literal["constant", "random_walk", "gauss_markov"]
_PROCESSES = ("constant", "random_walk", "gauss_markov")


def per_component(field: str, value, size: int, *, positive: bool = False) -> np.ndarray:
    """Broadcast a scalar or per-component value to ``(size,)``, validated and read-only.

    Raises
    ------
    ConfigError
        Not broadcastable to ``size`` components, non-finite, negative, or (with
        ``positive``) zero; the message names ``field``.
    """
    try:
        a = np.broadcast_to(np.asarray(value, dtype=float), (size,)).copy()
    except (TypeError, ValueError):
        raise field_error(field, f"a number or {size} numbers", value) from None
    out_of_range = (a <= 0).any() if positive else (a < 0).any()
    if not np.isfinite(a).all() or out_of_range:
        raise field_error(field, "finite values > 0" if positive else "finite values >= 0", value)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class BlockSpec:
    """One named block of the error state with its process model.

    Parameters
    ----------
    name : str
        One of :data:`BLOCK_COMPONENTS`.
    sigma0 : float or (size,) array_like
        Initial standard deviation per component [block unit].
    process : {"constant", "random_walk", "gauss_markov"}
        Process model (see the module docstring).
    density : float or (size,) array_like, optional
        Random-walk driving density [unit/sqrt(s)]; only for ``random_walk``.
    sigma : float or (size,) array_like, optional
        Stationary standard deviation [unit]; only for ``gauss_markov``.
    tau_s : float or (size,) array_like, optional
        Correlation time [s]; ``gauss_markov`` needs exactly one of ``tau_s`` and
        ``correlation_length_m``.
    correlation_length_m : float or (size,) array_like, optional
        Correlation length [m] of a spatial process; ``tau = L / |v|``.

    Raises
    ------
    ConfigError
        Unknown block or process, a parameter that does not belong to the process,
        a missing one, or a value out of range; the message names the block.
    """

    name: str
    sigma0: np.ndarray
    process: Process = "constant"
    density: np.ndarray | None = None
    sigma: np.ndarray | None = None
    tau_s: np.ndarray | None = None
    correlation_length_m: np.ndarray | None = None

    def __post_init__(self):
        if self.name not in BLOCK_COMPONENTS:
            raise field_error("states", f"a block name in {sorted(BLOCK_COMPONENTS)}", self.name)
        if self.process not in _PROCESSES:
            raise field_error(f"states.{self.name}.process", f"one of {list(_PROCESSES)}", self.process)
        if self.name in NAV_BLOCKS and self.process != "constant":
            raise field_error(
                f"states.{self.name}.process", "'constant' (navigation errors follow the error model)", self.process
            )
        needed = {
            "constant": (),
            "random_walk": ("density",),
            "gauss_markov": ("sigma",),
        }[self.process]
        allowed = needed + (("tau_s", "correlation_length_m") if self.process == "gauss_markov" else ())
        for key in ("density", "sigma", "tau_s", "correlation_length_m"):
            value = getattr(self, key)
            if value is not None and key not in allowed:
                raise field_error(f"states.{self.name}.{key}", f"no {key} for process {self.process!r}", value)
            if value is None and key in needed:
                raise field_error(f"states.{self.name}.{key}", f"a value for process {self.process!r}", None)
        if self.process == "gauss_markov" and (self.tau_s is None) == (self.correlation_length_m is None):
            raise field_error(
                f"states.{self.name}.tau_s",
                "exactly one of tau_s and correlation_length_m for 'gauss_markov'",
                (self.tau_s, self.correlation_length_m),
            )
        size = self.size
        object.__setattr__(self, "sigma0", per_component(f"states.{self.name}.sigma0", self.sigma0, size))
        for key in ("density", "sigma", "tau_s", "correlation_length_m"):
            value = getattr(self, key)
            if value is not None:
                positive = key in ("tau_s", "correlation_length_m")
                object.__setattr__(self, key, per_component(f"states.{self.name}.{key}", value, size, positive=positive))

    @property
    def size(self) -> int:
        """Number of states in the block."""
        return len(BLOCK_COMPONENTS[self.name])

    @property
    def driven(self) -> bool:
        """Whether the block has its own white driving noise (random walk or Gauss-Markov)."""
        return self.process != "constant"

    @classmethod
    def from_mapping(cls, table: Mapping) -> BlockSpec:
        """Build a block from a scenario table such as ``{"name": "baro_bias", "sigma0": 5.0}``.

        Raises
        ------
        ConfigError
            A key that is not a :class:`BlockSpec` field, or a missing ``name``/``sigma0``.
        """
        known = {f.name for f in fields(cls)}
        name = table.get("name", "?")
        for key in table:
            if key not in known:
                raise field_error(f"states.{name}", f"keys among {sorted(known)}", key)
        for key in ("name", "sigma0"):
            if key not in table:
                raise field_error(f"states.{name}.{key}", "a value", None)
        return cls(**table)


@dataclass(frozen=True, eq=False)
class StateLayout:
    """The error state: blocks stacked in order, ``pos``, ``vel``, ``att`` first.

    Parameters
    ----------
    blocks : sequence of BlockSpec or mapping
        The blocks in state order; mappings go through :meth:`BlockSpec.from_mapping`.

    Attributes
    ----------
    blocks : tuple of BlockSpec
    size : int
        Total number of states.
    labels : tuple of str
        ``"<block>.<component>"`` for every state, e.g. ``"accel_misalignment.yz"``.

    Raises
    ------
    ConfigError
        Navigation blocks missing or not first, a block given twice, or
        a gradiometer bias block without ``gravity`` (the bias acts through the gravity error).
    """

    blocks: tuple[BlockSpec, ...]

    def __post_init__(self):
        blocks = tuple(b if isinstance(b, BlockSpec) else BlockSpec.from_mapping(b) for b in self.blocks)
        names = tuple(b.name for b in blocks)
        if names[:3] != NAV_BLOCKS:
            raise field_error("states", f"{list(NAV_BLOCKS)} first", list(names))
        seen = set()
        for name in names:
            if name in seen:
                raise field_error("states", "each block once", name)
            seen.add(name)
        for name in GRADIOMETER_BLOCKS:
            if name in seen and "gravity" not in seen:
                raise field_error(f"states.{name}", "a 'gravity' block beside it", list(names))
        slices, start = {}, 0
        for b in blocks:
            slices[b.name] = slice(start, start + b.size)
            start += b.size
        object.__setattr__(self, "blocks", blocks)
        object.__setattr__(self, "_slices", slices)
        object.__setattr__(self, "size", start)
        object.__setattr__(self, "labels", tuple(f"{b.name}.{c}" for b in blocks for c in BLOCK_COMPONENTS[b.name]))

    @property
    def names(self) -> tuple[str, ...]:
        """Block names in state order."""
        return tuple(self._slices)

    def __contains__(self, name: object) -> bool:
        return name in self._slices

    def __getitem__(self, name: str) -> BlockSpec:
        """The :class:`BlockSpec` of block ``name``."""
        return self.blocks[self.names.index(self._check(name))]

    def slice(self, name: str) -> slice:
        """State indices of block ``name``: ``x[layout.slice("accel_bias")]``."""
        return self._slices[self._check(name)]

    def _check(self, name: str) -> str:
        if name not in self._slices:
            raise field_error("states", f"a block of this layout {list(self._slices)}", name)
        return name

    def initial_covariance(self) -> np.ndarray:
        """Initial covariance ``diag(sigma0**2)``, shape ``(size, size)`` (a new array)."""
        return np.diag(np.concatenate([b.sigma0 for b in self.blocks]) ** 2)

