"""The boundary-value scenario end to end: EKF, RTS over it, factor-graph smoother from it."""

from __future__ import annotations

import json

import numpy as np
import pytest

import aidnav

from aidnav.studies.montecarlo import montecarlo_study
from aidnav.errors import ConfigError
from aidnav.io.scenario import load_scenario

SCENARIO = "scenarios/boundary-value.toml"
SHORT = ["scenario.duration_s=600", "sensors.fixes.interval_s=600"]  # 10 min, fixes at both ends


@pytest.fixture(scope="module")
def short_run():
    return aidnav.run(SCENARIO, SHORT)


def test_smoothers_beat_the_filter_and_their_sigma_peaks_mid_mission(short_run):
    runs = short_run.summary["runs"]
    assert set(runs) == {"ekf", "rts", "smoother"}
    assert runs["rts"]["pos_rms_m"] < 0.5 * runs["ekf"]["pos_rms_m"]
    assert runs["smoother"]["pos_rms_m"] < 0.5 * runs["ekf"]["pos_rms_m"]
    for name in ("rts", "smoother"):
        a = short_run.arrays[name]
        s_h = np.hypot(a["sigma_r_n_m"][:, 0], a["sigma_r_n_m"][:, 1])
        k = int(np.argmax(s_h))
        assert 0.25 < a["t_s"][k] / a["t_s"][-1] < 0.75, name
        assert s_h[k] > 2.0 * max(s_h[0], s_h[-1]), name  # the ends: the fixes (1 m per axis)
    # the filter's sigma only grows between the two fixes; the RTS sigma never exceeds it
    ekf, rts = short_run.arrays["ekf"], short_run.arrays["rts"]
    assert np.all(rts["sigma_r_n_m"] <= ekf["sigma_r_n_m"] * (1 + 1e-9) + 1e-12)


def test_smoother_recovers_gravity_along_the_track(short_run):
    """The report's geodetic outputs: disturbance and deflections along the track."""
    g = short_run.summary["runs"]["smoother"]["gravity"]
    assert g["disturbance_rms_mgal"] > 10.0  # there is an anomaly to recover
    assert g["disturbance_rms_error_mgal"] < 0.25 * g["disturbance_rms_mgal"]
    assert max(g["xi_rms_error_arcsec"], g["eta_rms_error_arcsec"]) < 0.25 * g["deflection_rms_arcsec"]
    a = short_run.arrays["smoother"]
    err = a["dg_est_mgal"] - a["dg_true_mgal"]
    assert np.isclose(np.sqrt(np.mean(err**2)), g["disturbance_rms_error_mgal"])


def test_rts_and_smoother_must_follow_an_ekf():
    with pytest.raises(ConfigError, match="estimators.rts.filter"):
        load_scenario(SCENARIO, ['estimators.rts.filter="smoother"'])
    with pytest.raises(ConfigError, match="estimators.smoother.init"):
        load_scenario(SCENARIO, ['estimators.smoother.init="nothing"'])


@pytest.mark.slow
def test_smoother_nees_is_consistent_over_20_seeds(tmp_path):
    """1 h, 20 seeds: the smoother's position NEES (3 dof), summed over the seeds at every saved
    epoch, is chi-square with 60 dof; its mean over the epochs is inside the 95 % band of the mean
    and at least 90 % of the epochs are inside the 95 % per-epoch band (the criterion for the
    filter)."""
    report = montecarlo_study(load_scenario(SCENARIO), 20, tmp_path, workers=2)
    assert report["runs_ok"] == 20
    assert json.loads((tmp_path / "montecarlo.json").read_text())["runs_ok"] == 20
    consistency = report["consistency"]
    print(json.dumps({k: consistency[k].get("nees") for k in ("ekf", "rts", "smoother")}))
    nees = consistency["smoother"]["nees"]
    assert nees["dof"] == 3 and nees["n_runs"] == 20
    assert nees["mean_inside"], nees
    assert nees["fraction_inside"] >= 0.9, nees
