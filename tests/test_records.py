"""Records between stages: validation at construction, read-only arrays."""

import numpy as np
import pytest

from aidnav.errors import DataError
from aidnav.records import GradiometerSamples, ImuSamples, Trajectory


def imu(n=5, t=None):
    t = np.arange(n, dtype=float) if t is None else np.asarray(t, dtype=float)
    return ImuSamples(t, np.zeros((len(t), 3)), np.zeros((len(t), 3)))


def test_arrays_are_read_only_copies():
    f = np.zeros((3, 3))
    rec = ImuSamples(np.arange(3.0), f, np.zeros((3, 3)))
    f[0, 0] = 1.0
    assert rec.f_b[0, 0] == 0.0
    with pytest.raises(ValueError):
        rec.f_b[0, 0] = 2.0


def test_empty_record_is_valid():
    assert len(imu(0)) == 0


@pytest.mark.parametrize("t", [[0.0, 1.0, 1.0], [0.0, 2.0, 1.0]])
def test_time_must_increase_strictly_and_the_error_names_the_sample(t):
    with pytest.raises(DataError, match=r"t_s: expected strictly increasing time, got t\[2\]"):
        imu(t=t)


def test_non_finite_sample_is_named():
    f = np.zeros((4, 3))
    f[2, 1] = np.inf
    with pytest.raises(DataError, match="f_b: expected finite values, got a non-finite sample at index 2"):
        ImuSamples(np.arange(4.0), f, np.zeros((4, 3)))


def test_shape_and_length_are_checked():
    with pytest.raises(DataError, match=r"expected shape \(n, 3\)"):
        ImuSamples(np.arange(3.0), np.zeros((3, 2)), np.zeros((3, 3)))
    with pytest.raises(DataError, match="expected 3 samples"):
        Trajectory(np.arange(3.0), np.zeros((4, 3)), np.zeros((3, 3)), np.zeros((3, 3, 3)))


def test_gradiometer_rotations_must_be_orthonormal():
    with pytest.raises(DataError, match="C_bm: expected a 3x3 rotation"):
        GradiometerSamples(np.arange(2.0), np.zeros((2, 3, 3)), "body", C_bm=2 * np.eye(3))
    with pytest.raises(DataError, match="mounting"):
        GradiometerSamples(np.arange(2.0), np.zeros((2, 3, 3)), "gimbal")
