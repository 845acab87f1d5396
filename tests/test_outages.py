"""The fix-outage study: gap placement, scoring, and the drift of an EKF through the gaps."""

from __future__ import annotations

import json

import numpy as np
import pytest

from aidnav.studies.outages import RECOVERY_MIN_S, outage_windows, outages_study, score_gaps, without_fixes
from aidnav.errors import ConfigError
from aidnav.io.scenario import load_scenario
from aidnav.records import PositionFixes
from aidnav.report.studies import outages_figure


@pytest.mark.parametrize("length_s", [15.0, 30.0, 60.0])
def test_windows_fit_settle_and_recover(length_s):
    t0, t1 = 31.0, 549.0
    w = np.array(outage_windows(t0, t1, length_s))
    assert np.allclose(w[:, 1] - w[:, 0], length_s)
    assert w[0, 0] >= t0 + 60.0 - 1e-9 and w[-1, 1] <= t1 - 20.0 + 1e-9
    assert np.all(w[1:, 0] - w[:-1, 1] >= max(length_s, RECOVERY_MIN_S) - 1e-9)
    assert 1 <= len(w) <= 8
    # centred: the same slack before the first and after the last
    assert abs((w[0, 0] - (t0 + 60.0)) - ((t1 - 20.0) - w[-1, 1])) < 1e-9


def test_window_longer_than_record_is_an_error():
    with pytest.raises(ConfigError, match="outages.length_s"):
        outage_windows(0.0, 100.0, 60.0)


def test_without_fixes_drops_exactly_the_windows():
    t = np.arange(0.0, 100.0, 0.25)
    fixes = PositionFixes(t, np.zeros((len(t), 3)) + 6.4e6, np.ones((len(t), 3)))
    left = without_fixes(fixes, [(10.0, 20.0), (50.0, 65.0)])
    assert len(left) == len(t) - 40 - 60
    assert not np.any((left.t_s >= 10.0) & (left.t_s < 20.0)) and 20.0 in left.t_s and 9.75 in left.t_s


def test_score_gaps_takes_the_largest_horizontal_error_per_gap():
    t = np.arange(0.0, 100.0, 1.0)
    dr = np.zeros((len(t), 3))
    dr[:, 2] = 50.0  # vertical errors do not count
    dr[15, 0], dr[55, 1] = 3.0, -4.0
    sig = np.full((len(t), 3), 1.0)
    out = score_gaps(t, dr, sig, [(10.0, 20.0), (50.0, 60.0)])
    assert out["per_gap_m"] == [3.0, 4.0] and out["median_m"] == 3.5 and out["max_m"] == 4.0
    # 3 sigma_h = 3 sqrt(2) = 4.24: every epoch covered
    assert out["covered"] == 1.0 and np.allclose(out["sigma_h_at_max_m"], np.sqrt(2.0))


def test_ekf_drifts_more_in_longer_gaps_and_its_sigma_covers(tmp_path):
    """A navigation-grade EKF with a fix every second over 10 min: the error inside a gap grows
    with its length, and the filter's 3-sigma envelope covers it."""
    cfg = load_scenario(
        "scenarios/cruise-fixes.toml",
        ["scenario.duration_s=600", "sensors.fixes.interval_s=1", "estimators.ekf-normal-gravity.covariance_step_s=1.0"],
    )
    cfg = cfg.model_copy(update={"estimators": {"ekf": cfg.estimators["ekf-normal-gravity"]}})
    result = outages_study(cfg, tmp_path, lengths_s=(15.0, 60.0))
    assert json.loads((tmp_path / "outages.json").read_text()) == result
    short, long = result["15"]["ekf"], result["60"]["ekf"]
    assert long["median_m"] > 1.5 * short["median_m"]
    assert short["covered"] >= 0.9 and long["covered"] >= 0.9


def test_real_drive_smoothers_cut_the_gap_error_and_the_ekf_sigma_covers(tmp_path):
    """The rtklibexplorer car drive (consumer MEMS IMU, RTK fixes), fixes removed in 15, 30 and
    60 s windows and scored against the RTK track: RTS and the factor graph cut the EKF's
    median gap error at least 3x, and the EKF's 3-sigma envelope covers its errors."""
    cfg = load_scenario("scenarios/real-drive.toml")
    result = outages_study(cfg, tmp_path)
    assert set(result) == {"15", "30", "60"}
    for length, entry in result.items():
        ekf = entry["ekf"]
        assert len(ekf["per_gap_m"]) >= 4, length
        assert ekf["covered"] >= 0.95, (length, ekf["covered"])
        for smoother in ("rts", "smoother"):
            assert entry[smoother]["median_m"] * 3.0 <= ekf["median_m"], (length, smoother, entry[smoother]["median_m"], ekf["median_m"])
    # longer gaps, larger drift
    assert result["15"]["ekf"]["median_m"] < result["30"]["ekf"]["median_m"] < result["60"]["ekf"]["median_m"]


AIDED_REAL_DRIVE = (
    'estimators.ekf.aids=["fixes","gnss_velocity","nhc","zupt","zaru"]', "estimators.ekf.gnss_velocity.latency_s=0.14",
    'estimators.ekf.states=["pos","vel","att","accel_bias","gyro_bias","accel_scale","gyro_scale","nhc_mounting"]',
    'estimators.smoother.aids=["fixes","gnss_velocity","nhc","zupt","zaru"]', "estimators.smoother.gnss_velocity.latency_s=0.14",
    'estimators.smoother.imu_calibration="init"',
)  # fmt: skip
"""The real drive with the land-vehicle aids (docs/aids.md, "On the recorded car drive")."""


@pytest.mark.slow
def test_the_aided_real_drive_meets_its_gap_goals(tmp_path):
    """With the receiver velocities, the NHC and ZUPT/ZARU: the EKF's median gap error is within
    2 m in the 15 s gaps and 30 m in the 60 s gaps, both smoothers' within 5 m in the 60 s gaps,
    and every estimator's 3-sigma envelope covers at least 95 % of its epochs inside the gaps.
    (The factor graph's largest 60 s gap, 5.95 m where its sigma is 4.5 m, is not held to 5 m.)"""
    result = outages_study(load_scenario("scenarios/real-drive.toml", list(AIDED_REAL_DRIVE)), tmp_path)
    print({length: {n: (round(v["median_m"], 2), round(v["max_m"], 2)) for n, v in entry.items()} for length, entry in result.items()})
    assert result["15"]["ekf"]["median_m"] <= 2.0 and result["60"]["ekf"]["median_m"] <= 30.0
    assert result["60"]["rts"]["median_m"] <= 5.0 and result["60"]["smoother"]["median_m"] <= 5.0
    for entry in result.values():
        assert all(v["covered"] >= 0.95 for v in entry.values())


def test_recorded_data_honours_the_configured_outages():
    """``sensors.fixes.outages_s`` removes the fixes of recorded data too, in seconds from the first IMU sample."""
    from aidnav.pipeline import load_recorded

    full = load_recorded(load_scenario("scenarios/real-drive.toml"))
    cut = load_recorded(load_scenario("scenarios/real-drive.toml", ["sensors.fixes.outages_s=[[100.0, 130.0], [300.0, 315.0]]"]))
    t = cut.fixes.t_s - cut.imu.t_s[0]
    assert not np.any(((t >= 100.0) & (t < 130.0)) | ((t >= 300.0) & (t < 315.0)))
    assert len(full.fixes) - len(cut.fixes) == 45 * 4  # 4 Hz
    np.testing.assert_array_equal(full.imu.t_s, cut.imu.t_s)


def test_a_length_that_does_not_fit_is_skipped_and_a_chosen_gap_is_scored(tmp_path):
    cfg = load_scenario("scenarios/cruise-fixes.toml", ["scenario.duration_s=400", "sensors.fixes.interval_s=1", "estimators.ekf-normal-gravity.covariance_step_s=1.0"])
    cfg = cfg.model_copy(update={"estimators": {"ekf": cfg.estimators["ekf-normal-gravity"]}})
    lines = []
    result = outages_study(cfg, tmp_path, lengths_s=(15.0, 600.0), progress=lines.append, settle_s=30.0)
    assert json.loads((tmp_path / "outages.json").read_text()) == result
    assert result["15"]["ekf"]["gaps_s"][0][0] >= 30.0  # the settle margin as given, relative times
    reason = result["600"]["skipped"]
    assert "fits between 30.0 s and" in reason and "600.0 s" in reason and any("skipped" in l for l in lines)
    chosen = outages_study(cfg, tmp_path, gaps_s=[(100.0, 130.0)])
    assert list(chosen) == ["chosen"] and chosen["chosen"]["ekf"]["gaps_s"] == [[100.0, 130.0]]
    for doc, x in ((result, [15.0]), (chosen, [30.0])):  # the report's figure: skipped lengths left out, a chosen gap at its length
        (median, _) = outages_figure(doc).axes[0].get_lines()
        assert median.get_xdata().tolist() == x
    with pytest.raises(ConfigError, match=r"outages\.gap: expected start < end within the fixes"):
        outages_study(cfg, tmp_path, gaps_s=[(390.0, 500.0)])
