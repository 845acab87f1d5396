"""Allan analysis: recovery of simulated noise figures, the CSV reader's row-naming errors, the command."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from aidnav import units
from aidnav import cli
from aidnav.studies.allan import FLICKER_FACTOR, allan_study, analyse_imu, gauss_markov_avar, model_avar, readings
from aidnav.errors import ConfigError, DataError
from aidnav.io.export import write_sensor_csv
from aidnav.io.recorded import read_imu_options
from aidnav.io.schema_imu import ImuConfig
from aidnav.records import ImuSamples
from aidnav.sensors.imu import corrupt_imu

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
    out, _ = corrupt_imu(ideal, ImuConfig(rate_hz=rate_hz, **keys).spec, np.random.default_rng(seed))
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


def _known(result):
    """(reading, true value) of every channel: the configured white noise and random walk, and
    the analytic minimum of the model's Allan curve over 0.664 for the bias instability."""
    triads = (
        (result.accel, units.MICRO_G_PER_SQRT_HZ, units.MICRO_G, units.MICRO_G / math.sqrt(units.HOUR), "accel_vrw_ug_per_sqrt_hz", "accel_bias_instability_ug", "accel_bias_random_walk_ug_per_sqrt_h"),
        (result.gyro, units.DEG_PER_SQRT_H, units.DEG_PER_H, units.DEG_PER_H_PER_SQRT_H, "gyro_arw_deg_per_sqrt_h", "gyro_bias_instability_deg_per_h", "gyro_rrw_deg_per_h_per_sqrt_h"),
    )  # fmt: skip
    out = []
    for axes, fw, fb, fr, kw, kb, kr in triads:
        N, S, K = RECOVERY[kw] * fw, RECOVERY[kb] * fb, RECOVERY[kr] * fr
        for a in axes:
            B = np.sqrt(model_avar(a.tau_s, N, S, 3.0, K)).min() / FLICKER_FACTOR
            out.append(((a.white, N), (a.bias_instability, B), (a.rrw, K), (a.gm_sigma, S)))
    return out


def test_three_hour_static_log_each_reading_within_its_interval():
    """3 h at 10 Hz of white noise, a Gauss-Markov bias and a random walk (hump at 5.7 s, +1/2
    slope from ~50 s): on all six channels the white noise, bias instability and random walk
    each lie inside their 95 % interval, and the intervals are informative (white ±1 %,
    bias instability ±7 %, random walk ±30 % where flagged ok). Over seeds 1-7 (126 readings) 5
    fell outside, 4.0 %, as a 95 % interval should; this seed has none outside."""
    result = analyse_imu(static_log(3 * 3600.0, 10.0, seed=5, **RECOVERY))
    for white, bi, rrw, (gm_sigma, S) in _known(result):
        for (r, true), width in ((white, 0.01), (bi, 0.07), (rrw, 0.3)):
            assert r.quality in ("ok", "weak"), r
            assert r.low <= true <= r.high, (r, true)
            assert r.quality == "weak" or (r.high - r.low) / 2.0 < width * r.value, r
        assert white[0].quality == "ok" and bi[0].quality == "ok"
        assert abs(gm_sigma / S - 1.0) < 0.25  # the model fit behind the snippet's Gauss-Markov keys
    assert not [w for w in result.warnings if "need hours" in w]


@pytest.mark.slow
def test_interval_coverage_over_seeds():
    """Over 8 seeds (144 readings) at least 90 % of the readings lie inside their 95 % intervals."""
    inside = [r.low <= true <= r.high for seed in range(8) for channel in _known(analyse_imu(static_log(3 * 3600.0, 10.0, seed=seed, **RECOVERY)))
              for r, true in channel[:3]]  # fmt: skip
    assert np.mean(inside) >= 0.90


def test_a_short_log_warns_and_reads_the_random_walk_as_a_bound():
    """10 minutes: white noise is read; the random walk (K = 50 deg/h/sqrt(h), visible from
    ~50 s only above the hump) has no +1/2 region: an upper bound that holds."""
    result = analyse_imu(static_log(600.0, 10.0, seed=2, gyro_arw_deg_per_sqrt_h=0.1, gyro_rrw_deg_per_h_per_sqrt_h=0.05))
    assert any("need hours" in w for w in result.warnings)
    for a in result.gyro:
        assert a.rrw.quality == "bound" and a.rrw.low == 0.0
        assert a.rrw.value >= 0.05 * units.DEG_PER_H_PER_SQRT_H
        assert a.white.low <= 0.1 * units.DEG_PER_SQRT_H <= a.white.high


def test_a_moving_log_is_rejected():
    """The flight log a user might feed it: a 3 deg/s turn for a minute of a 10-minute log."""
    log = static_log(600.0, 10.0, seed=1, gyro_arw_deg_per_sqrt_h=0.1)
    omega = log.omega_ib_b.copy()
    omega[2000:2600, 2] += math.radians(3.0)
    with pytest.raises(DataError, match=r"imu.csv: expected a static log .*omega_z.*the log moves"):
        analyse_imu(ImuSamples(log.t_s, log.f_b, omega), source="imu.csv")
    f = log.f_b.copy()
    f[:, 0] += np.where(np.arange(len(f)) > 3000, 2.0, 0.0)  # an acceleration of 2 m/s^2 halfway
    with pytest.raises(DataError, match=r"f_x.*the log moves"):
        analyse_imu(ImuSamples(log.t_s, f, log.omega_ib_b))


def test_ten_minute_log_through_the_command_line(tmp_path, capsys):
    """The files of `aidnav simulate`: white noise within its interval, and the TOML snippet
    carries exactly the lines printed on the console, with keys equal to the printed values."""
    keys = dict(accel_vrw_ug_per_sqrt_hz=[50.0, 60.0, 70.0], gyro_arw_deg_per_sqrt_h=[0.1, 0.2, 0.3])
    log = static_log(600.0, 100.0, seed=3, accel_bias_ug=100.0, gyro_bias_deg_per_h=1.0, **keys)
    csv_path = write_sensor_csv(tmp_path / "imu.csv", log)
    assert cli.main(["allan", str(csv_path), "--out", str(tmp_path / "allan")]) == 0
    printed = capsys.readouterr().out.splitlines()
    snippet_text = (tmp_path / "allan" / "imu_allan.toml").read_text()
    comments = [line.removeprefix("#   ") for line in snippet_text.splitlines() if line.startswith("#   ")]
    console = [line.strip() for line in printed if line.startswith("  accel") or line.startswith("  gyro")]
    assert comments == console and len(console) == 6
    assert any("ARW" in line for line in console) and any("VRW" in line for line in console)
    snippet = tomllib.loads(snippet_text)
    cfg = ImuConfig(**snippet)  # the snippet is a valid [sensors.imu] table
    assert cfg.rate_hz == pytest.approx(100.0)
    for j, axis in enumerate("xyz"):
        line = next(line for line in console if line.startswith(f"gyro {axis}:"))
        assert f"ARW {snippet['gyro_arw_deg_per_sqrt_h'][j]:.4g} (" in line
        assert abs(snippet["gyro_arw_deg_per_sqrt_h"][j] / keys["gyro_arw_deg_per_sqrt_h"][j] - 1.0) < 0.03
    with open(tmp_path / "allan" / "allan.png", "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_a_real_log_is_read_through_the_data_imu_keys(tmp_path, capsys):
    """A log in g and deg/s with its own column names, and a window, read through the keys of
    [data.imu]: the readings are those of the same samples in SI."""
    log = static_log(400.0, 10.0, seed=4, accel_vrw_ug_per_sqrt_hz=60.0, gyro_arw_deg_per_sqrt_h=0.2)
    path = tmp_path / "log.csv"
    rows = ["t,ax,ay,az,gx,gy,gz"] + [
        ",".join(f"{v:.17g}" for v in (t, *(f / units.G0), *np.degrees(w))) for t, f, w in zip(log.t_s, log.f_b, log.omega_ib_b)
    ]
    path.write_text("\n".join(rows) + "\n")
    opts = ["time_column='t'", "accel_columns=['ax','ay','az']", "gyro_columns=['gx','gy','gz']", "accel_unit='g'",
            "gyro_unit='deg/s'", "end_s=300.0"]  # fmt: skip
    assert cli.main(["allan", str(path), "--out", str(tmp_path / "a"), *(a for o in opts for a in ("--imu", o))]) == 0
    read = read_imu_options(path, {"time_column": "t", "accel_columns": ["ax", "ay", "az"], "gyro_columns": ["gx", "gy", "gz"],
                                   "accel_unit": "g", "gyro_unit": "deg/s", "end_s": 300.0})  # fmt: skip
    assert len(read) == 3001
    direct = analyse_imu(ImuSamples(log.t_s[:3001], log.f_b[:3001], log.omega_ib_b[:3001]))
    via = readings(analyse_imu(read))
    for triad in ("accel", "gyro"):
        for name in ("white", "bias_instability", "rrw"):
            np.testing.assert_allclose(via[triad][name]["value"], readings(direct)[triad][name]["value"], rtol=1e-9)
    with pytest.raises(ConfigError, match="imu.accel_unit"):
        read_imu_options(path, {"time_column": "t", "accel_columns": ["ax", "ay", "az"], "gyro_columns": ["gx", "gy", "gz"], "accel_unit": "mg"})


def test_noiseless_channels_read_zero():
    result = analyse_imu(static_log(60.0, 100.0, seed=0, gyro_arw_deg_per_sqrt_h=0.1))
    assert all(a.white.value == 0.0 and a.rrw.value == 0.0 for a in result.accel)
    assert all(a.white.value > 0.0 for a in result.gyro)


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


def _command(path, out):
    return allan_study(read_imu_options(path), str(path), out)


def test_well_formed_csv_is_analysed(tmp_path):
    out = _command(_csv(tmp_path), tmp_path / "out")
    assert out["rate_hz"] == pytest.approx(10.0)
    # omega_x: white noise of 1e-5 rad/s per 0.1 s sample, i.e. a density of 1e-5 sqrt(0.1) rad/sqrt(s)
    white = out["gyro"]["white"]
    true = 1e-5 * math.sqrt(0.1) / units.DEG_PER_SQRT_H
    assert white["low"][0] <= true <= white["high"][0]
    assert white["value"][1:] == [0.0, 0.0]  # a zero and a constant channel are noiseless


def test_missing_column_is_named(tmp_path):
    path = _csv(tmp_path)
    path.write_text(path.read_text().replace("omega_y_radps", "omega_y_dps"))
    with pytest.raises(DataError, match="omega_y_radps"):
        _command(path, tmp_path / "out")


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
        _command(_csv(tmp_path, edit, row), tmp_path / "out")


def test_unparsable_number_names_the_line(tmp_path):
    with pytest.raises(DataError, match=r"line 4, column f_z_mps2: expected a number, got 'abc'"):
        _command(_csv(tmp_path, lambda s: s.replace("-9.81", "abc"), 2), tmp_path / "out")


def test_a_row_with_too_many_fields_names_the_line(tmp_path):
    with pytest.raises(DataError, match=r"line 4: expected 7 fields .*, got 8"):
        _command(_csv(tmp_path, lambda s: s + ",1.0", 2), tmp_path / "out")
