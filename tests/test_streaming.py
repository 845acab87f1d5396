"""Long runs stream: the sensor stage in chunks, the EKF scored part by part; a short run in tiny
chunks is the run in one, and the memory check follows that layout."""

from __future__ import annotations

import json

import numpy as np
import pytest

import aidnav.estimation.ekf as ekf
import aidnav.pipeline as pipeline
from aidnav.errors import ConfigError
from aidnav.io.scenario import load_scenario
from aidnav.records import ImuSamples
from aidnav.sensors.fixes import simulate_fixes
from aidnav.sensors.imu import ImuErrorStream, corrupt_imu
from aidnav.sensors.processes import gauss_markov, quantize, random_walk

SCENARIO = "scenarios/cruise-fixes.toml"
SHORT = [
    "scenario.duration_s=60", "sensors.fixes.interval_s=5", "output.decimate_hz=2",
    "sensors.clock.enabled=true", "sensors.clock.interval_jitter_s=1e-5",
    "sensors.imu.accel_quantization_mps2=1e-4", "sensors.imu.gyro_quantization_radps=1e-7",
]  # fmt: skip


def test_error_processes_drawn_in_chunks_are_the_whole_process():
    n, sizes = 1000, [1, 6, 250, 743]
    for make in (
        lambda rng, m, prev: gauss_markov(rng, m, [1.0, 2.0, 3.0], 5.0, 0.01, x_prev=prev),
        lambda rng, m, prev: random_walk(rng, m, [1.0, 2.0, 3.0], 0.01, x_prev=prev),
    ):
        whole = make(np.random.default_rng(4), n, None)
        rng, prev, parts = np.random.default_rng(4), None, []
        for m in sizes:
            parts.append(make(rng, m, prev))
            prev = parts[-1][-1]
        np.testing.assert_array_equal(np.vstack(parts), whole)
    x = np.random.default_rng(5).standard_normal((n, 3))
    carry = np.zeros(3)
    chunked = np.vstack([quantize(x[a : a + 7], 0.3, carry) for a in range(0, n, 7)])
    np.testing.assert_array_equal(chunked, quantize(x, 0.3))


def test_the_imu_error_model_in_chunks_is_the_record_corrupted_whole():
    cfg = load_scenario(SCENARIO, SHORT)
    params = cfg.sensors.imu.spec
    n = 2001
    t = np.arange(n) * params.dt_s
    rng = np.random.default_rng(1)
    f, w = rng.standard_normal((n, 3)), 0.01 * rng.standard_normal((n, 3))
    whole, errors = corrupt_imu(ImuSamples(t, f, w), params, np.random.default_rng(9))
    stream = ImuErrorStream(params, np.random.default_rng(9), n)
    parts = [stream.corrupt(f[a : a + 13], w[a : a + 13]) for a in range(0, n, 13)]
    np.testing.assert_array_equal(np.vstack([p[0] for p in parts]), whole.f_b)
    np.testing.assert_array_equal(np.vstack([p[1] for p in parts]), whole.omega_ib_b)
    np.testing.assert_array_equal(stream.errors(t).gyro.bias, errors.gyro.bias)
    assert not np.array_equal(whole.f_b, f)  # the model did corrupt the samples


def test_fixes_from_the_truth_around_them_are_the_fixes_from_the_whole_truth():
    cfg = load_scenario(SCENARIO, [*SHORT, "sensors.fixes.interval_s=0.333"])  # fixes between IMU samples
    truth = pipeline.build_truth(cfg)
    sampled = pipeline.SampledMotion(truth.profile, np.arange(6001) * 0.01)
    span = (0.0, 60.0)
    around, _ = simulate_fixes(sampled.around(np.arange(0.0, 60.0, 0.333)), cfg.sensors.fixes, np.random.default_rng(2), span)
    whole, _ = simulate_fixes(sampled.motion, cfg.sensors.fixes, np.random.default_rng(2))
    np.testing.assert_array_equal(around.t_s, whole.t_s)
    np.testing.assert_array_equal(around.r_e, whole.r_e)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The short scenario run as it is and in chunks of 7 IMU samples and parts of 7 filter nodes."""
    out = {}
    for name, sizes in (("whole", None), ("tiny", 7)):
        path = tmp_path_factory.mktemp(name)
        with pytest.MonkeyPatch.context() as mp:
            if sizes:
                mp.setattr(pipeline, "CHUNK_SAMPLES", sizes)
                mp.setattr(ekf, "NODES_PER_PART", sizes)
            pipeline.run_scenario(load_scenario(SCENARIO, SHORT), path, report=False)
        out[name] = path
    return out


def test_a_short_run_in_tiny_chunks_is_the_run_in_one(runs):
    """Arrays bit for bit; summary sums (RMS, NEES mean) to rounding: the parts' sums are added in another order."""
    a, b = runs["whole"], runs["tiny"]
    for f in sorted((a / "arrays").glob("*.npz")):
        with np.load(f) as x, np.load(b / "arrays" / f.name) as y:
            assert set(x.files) == set(y.files)
            for key in x.files:
                np.testing.assert_array_equal(x[key], y[key], err_msg=f"{f.name}:{key}")
    sa, sb = (json.loads((p / "summary.json").read_text()) for p in (a, b))
    for name, fa in sa["runs"].items():
        fb = sb["runs"][name]
        assert set(fa) == set(fb)
        for key, value in fa.items():
            if key == "wall_s":
                continue
            if isinstance(value, float):
                assert fb[key] == pytest.approx(value, rel=1e-12, abs=0.0), key
            else:
                assert fb[key] == value, key


def test_the_memory_check_allows_a_day_of_ekf_and_refuses_a_too_long_rts_with_its_size(monkeypatch):
    monkeypatch.setattr(pipeline, "_installed_memory_b", lambda: 8.0 * 2**30)
    ekf33 = 'estimators={ekf = { kind = "ekf", gravity = "truth", aids = ["fixes"], covariance_step_s = 0.1 }}'
    day = load_scenario(SCENARIO, ["scenario.duration_s=86400", ekf33])
    pipeline.check_memory(day)
    assert pipeline.memory_need_b(day) < 2.0 * 2**30  # the IMU record and one chunk: no truth, no EKF record
    rts = ekf33[:-1] + ', rts = { kind = "rts", filter = "ekf" }}'
    assert pipeline.memory_need_b(load_scenario(SCENARIO, ["scenario.duration_s=86400", rts])) > 2 * pipeline.memory_need_b(day)
    with pytest.raises(ConfigError, match=r"scenario.duration_s: expected a duration whose 2.59e\+08 IMU samples .* need at least [0-9.]+ GiB"):
        pipeline.check_memory(load_scenario(SCENARIO, ["scenario.duration_s=2592000", rts]))


def test_the_parts_of_a_filter_join_to_its_whole_result(monkeypatch):
    cfg = load_scenario(SCENARIO, [*SHORT, "scenario.duration_s=20"])
    truth = pipeline.build_truth(cfg)
    data = pipeline.simulate_sensors(cfg, truth)
    est = cfg.estimators["ekf-normal-gravity"]
    z = pipeline.rngs(cfg.scenario.seed)["init"].standard_normal(9)
    whole = pipeline.run_ekf_estimator(est, cfg, truth, data, z)[2].result
    monkeypatch.setattr(ekf, "NODES_PER_PART", 7)
    joined = pipeline.run_ekf_estimator(est, cfg, truth, data, z)[2].result
    for name in ("k", "P_nav", "sigma", "estimate"):
        np.testing.assert_array_equal(getattr(joined, name), getattr(whole, name), err_msg=name)
    for name in ("t_s", "r_e", "v_e", "C_eb"):
        np.testing.assert_array_equal(getattr(joined.trajectory, name), getattr(whole.trajectory, name), err_msg=name)
    for name in ("t_s", "innovation", "nis", "accepted"):
        np.testing.assert_array_equal(getattr(joined.innovations, name), getattr(whole.innovations, name), err_msg=name)
    assert len(whole.k) > 5 * 7 and len(whole.innovations.t_s) > 3
