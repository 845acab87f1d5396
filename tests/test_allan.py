"""Allan analysis: recovery of simulated noise figures, the CSV reader's row-naming errors, the command."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from aidnav import units
from aidnav.analysis.allan import FLICKER_FACTOR, allan_command, analyse_imu, gauss_markov_avar, model_avar
from aidnav.errors import DataError
from aidnav.io.export import write_sensor_csv
from aidnav.io.schema_imu import ImuConfig
from aidnav.records import ImuSamples
from aidnav.sensors.imu import corrupt_imu, imu_params

OMEGA_E = 7.292115e-5  # WGS84 Earth rate [rad/s]


def static_log(duration_s: float, rate_hz: float, seed: int, **keys) -> ImuSamples:
    """A level IMU at rest at 48 deg N (body = NED) corrupted by the configured errors."""
    n = int(round(duration_s * rate_hz))
    lat = math.radians(48.0)
    ideal = ImuSamples(
        t_s=np.arange(n) / rate_hz,
        f_b=np.tile([0.0, 0.0, -9.81], (n, 1)),
        omega_ib_b=np.tile([OMEGA_E * math.cos(lat), 0.0, -OMEGA_E * math.sin(lat)], (n, 1)),
    )
    out, _ = corrupt_imu(ideal, imu_params(ImuConfig(rate_hz=rate_hz, **keys)), np.random.default_rng(seed))
    return out


# ----------------------------------------------------------------------------- the analytic oracle


def test_gauss_markov_allan_variance_asymptotes_and_peak():
    sigma, T = 2.0, 10.0
    small = np.array([1e-4, 1e-3]) * T  # tau << T: a random walk of density sigma sqrt(2/T)
    np.testing.assert_allclose(gauss_markov_avar(small, sigma, T), 2 * sigma**2 * small / (3 * T), rtol=1e-3)
    large = np.array([1e3, 1e4]) * T  # tau >> T: white noise of density sigma sqrt(2 T)
    np.testing.assert_allclose(gauss_markov_avar(large, sigma, T), 2 * sigma**2 * T / large, rtol=2e-3)
    tau = np.geomspace(0.1, 100.0, 20001) * T
    adev = np.sqrt(gauss_markov_avar(tau, sigma, T))
    assert abs(tau[adev.argmax()] / T - 1.893) < 2e-3
    assert abs(adev.max() / sigma - 0.6174) < 1e-4


# ----------------------------------------------------------------------------- recovery

RECOVERY = dict(  # the same Allan-curve shape on both triads: hump at 5.7 s, +1/2 slope from ~50 s
    accel_vrw_ug_per_sqrt_hz=60.0,
    accel_bias_instability_ug=40.0,
    accel_bias_instability_tau_s=3.0,
    accel_bias_random_walk_ug_per_sqrt_h=500.0,
    gyro_arw_deg_per_sqrt_h=0.1,
    gyro_bias_instability_deg_per_h=4.0,
    gyro_bias_instability_tau_s=3.0,
    gyro_rrw_deg_per_h_per_sqrt_h=50.0,
)


def test_three_hour_static_log_recovers_arw_bias_instability_and_rrw():
    """3 h at 100 Hz. Scatter measured over seeds 0-5 (36 channels), 1-sigma per channel: white
    noise at tau = 1 s against the analytic curve 0.6 %, fitted Gauss-Markov sigma 3.6 %, RRW
    6.9 %, sigma_min/0.664 against the analytic minimum 2.5 %. The six-channel means scatter by
    0.25 %, 2.0 % and 2.1 % (GM sigma, RRW), so each 10 % bound is >= 4 standard errors."""
    result = analyse_imu(static_log(3 * 3600.0, 100.0, seed=11, **RECOVERY))
    triads = (
        (result.accel, units.MICRO_G_PER_SQRT_HZ, units.MICRO_G, units.MICRO_G / math.sqrt(units.HOUR), "accel_vrw_ug_per_sqrt_hz", "accel_bias_instability_ug", "accel_bias_random_walk_ug_per_sqrt_h"),
        (result.gyro, units.DEG_PER_SQRT_H, units.DEG_PER_H, units.DEG_PER_H_PER_SQRT_H, "gyro_arw_deg_per_sqrt_h", "gyro_bias_instability_deg_per_h", "gyro_rrw_deg_per_h_per_sqrt_h"),
    )
    ratios = {"white": [], "gm_sigma": [], "rrw": []}
    for axes, fw, fb, fr, kw, kb, kr in triads:
        N, S, K = RECOVERY[kw] * fw, RECOVERY[kb] * fb, RECOVERY[kr] * fr
        T = 3.0
        for a in axes:
            # the tau = 1 s reading contains the Gauss-Markov and random-walk terms of the
            # model (here +4 %): it matches the analytic curve to its sampling error ...
            oracle_1s = math.sqrt(model_avar(1.0, N, S, T, K))
            assert abs(a.white / oracle_1s - 1.0) < 0.03
            # ... and the configured white noise within 10 %
            ratios["white"].append(a.white / N)
            ratios["gm_sigma"].append(a.gm_sigma / S)
            ratios["rrw"].append(a.rrw / K)
            # the datasheet reading sigma_min / 0.664 against the analytic curve's minimum
            oracle_b = np.sqrt(model_avar(a.tau_s, N, S, T, K)).min() / FLICKER_FACTOR
            assert abs(a.bias_instability / oracle_b - 1.0) < 0.10
    assert np.all(np.abs(np.array(ratios["white"]) - 1.0) < 0.10)
    for name in ("white", "gm_sigma", "rrw"):
        assert abs(np.mean(ratios[name]) - 1.0) < 0.10, (name, ratios[name])


def test_ten_minute_log_recovers_vrw_and_arw_through_the_command(tmp_path, capsys):
    """Fast variant: white noise only matters at tau = 1 s; 600 s give a sampling error of ~2 %."""
    keys = dict(accel_vrw_ug_per_sqrt_hz=[50.0, 60.0, 70.0], gyro_arw_deg_per_sqrt_h=[0.1, 0.2, 0.3])
    log = static_log(600.0, 100.0, seed=3, accel_bias_ug=100.0, gyro_bias_deg_per_h=1.0, **keys)
    csv_path = write_sensor_csv(tmp_path / "imu.csv", log)  # the format of `aidnav simulate`
    out = allan_command(csv_path, tmp_path / "allan")
    np.testing.assert_allclose(out["accel"]["white"], keys["accel_vrw_ug_per_sqrt_hz"], rtol=0.10)
    np.testing.assert_allclose(out["gyro"]["white"], keys["gyro_arw_deg_per_sqrt_h"], rtol=0.10)
    assert abs(out["rate_hz"] - 100.0) < 1e-6
    printed = capsys.readouterr().out
    assert "ARW" in printed and "VRW" in printed and "bias instability" in printed and "RRW" in printed
    with open(out["plot"], "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    with open(out["toml"], "rb") as fh:
        snippet = tomllib.load(fh)
    cfg = ImuConfig(**snippet)  # the snippet is a valid [sensors.imu] table
    assert cfg.rate_hz == pytest.approx(100.0)
    np.testing.assert_allclose(cfg.gyro_arw_deg_per_sqrt_h, keys["gyro_arw_deg_per_sqrt_h"], rtol=0.10)


def test_noiseless_channels_read_zero():
    result = analyse_imu(static_log(60.0, 100.0, seed=0, gyro_arw_deg_per_sqrt_h=0.1))
    assert all(a.white == 0.0 and a.rrw == 0.0 for a in result.accel)
    assert all(a.white > 0.0 for a in result.gyro)


# ----------------------------------------------------------------------------- CSV errors

HEADER = "t_s,f_x_mps2,f_y_mps2,f_z_mps2,omega_x_radps,omega_y_radps,omega_z_radps"


def _csv(tmp_path, edit=None, row=None) -> str:
    """A 200 s static log at 10 Hz (one comment line, the header, data rows 1..2000), one row edited."""
    noise = np.random.default_rng(0).normal(0.0, 1e-5, 2000)
    lines = ["# @kind=imu", HEADER]
    lines += [f"{0.1 * k:.1f},0,0,-9.81,{noise[k]:.17g},0,-5e-5" for k in range(2000)]
    if edit is not None:
        lines[row + 1] = edit(lines[row + 1])  # data row r is file line r + 2
    path = tmp_path / "imu.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_well_formed_csv_is_analysed(tmp_path):
    out = allan_command(_csv(tmp_path), tmp_path / "out")
    assert out["rate_hz"] == pytest.approx(10.0)
    # omega_x: white noise of 1e-5 rad/s per 0.1 s sample, i.e. a density of 1e-5 sqrt(0.1) rad/sqrt(s)
    assert out["gyro"]["white"][0] * units.DEG_PER_SQRT_H == pytest.approx(1e-5 * math.sqrt(0.1), rel=0.2)  # ~4 % sampling error
    assert out["gyro"]["white"][1:] == [0.0, 0.0]  # a zero and a constant channel are noiseless


def test_missing_column_is_named(tmp_path):
    path = _csv(tmp_path)
    path.write_text(path.read_text().replace("omega_y_radps", "omega_y_dps"))
    with pytest.raises(DataError, match="omega_y_radps"):
        allan_command(path, tmp_path / "out")


@pytest.mark.parametrize(
    ("row", "edit", "match"),
    [
        (3, lambda s: s.replace("-9.81", "nan"), r"line 5: expected a finite f_z_mps2"),
        (4, lambda s: "0.1" + s[3:], r"line 6: expected t_s > 0.2"),
        (5, lambda s: "0.3" + s[3:], r"line 7: expected t_s > 0.3"),
        (2000, lambda s: "250.0" + s[5:], r"data row 2000, t_s: expected a step <= 2 x the median"),
    ],
)
def test_bad_rows_are_named(tmp_path, row, edit, match):
    with pytest.raises(DataError, match=match):
        allan_command(_csv(tmp_path, edit, row), tmp_path / "out")


def test_unparsable_number_names_the_line(tmp_path):
    with pytest.raises(DataError, match=r"line 4, column f_z_mps2: expected a number, got 'abc'"):
        allan_command(_csv(tmp_path, lambda s: s.replace("-9.81", "abc"), 2), tmp_path / "out")


def test_a_row_with_too_many_fields_names_the_line(tmp_path):
    with pytest.raises(DataError, match=r"line 4: expected 7 fields .*, got 8"):
        allan_command(_csv(tmp_path, lambda s: s + ",1.0", 2), tmp_path / "out")
