"""Results bundle: atomic JSON/NPZ writes, strict JSON, the summary.json contract, FAILED.json."""

from __future__ import annotations

import json
import os
import stat

import numpy as np
import pytest

from aidnav.errors import ConfigError, DataError
from aidnav.io import results
from aidnav.io.results import RUN_METRICS, ResultsBundle, validate_summary, write_json_atomic, write_npz_atomic


def summary(**runs_override) -> dict:
    run = {m: float(i + 1) for i, m in enumerate(RUN_METRICS)}
    return {"scenario": "s", "seed": 3, "duration_s": 60.0, "runs": {"ins": run, **runs_override}}


def leftovers(folder) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


# --------------------------------------------------------------------------- JSON


def test_json_round_trip_converts_numpy(tmp_path):
    path = tmp_path / "a.json"
    write_json_atomic(path, {"x": np.float64(1.5), "n": np.int64(2), "v": np.arange(3.0), "t": (1, "b"), "ok": np.bool_(True)})
    assert json.loads(path.read_text()) == {"x": 1.5, "n": 2, "v": [0.0, 1.0, 2.0], "t": [1, "b"], "ok": True}
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize(
    "obj,key",
    [
        ({"runs": {"a": {"pos_rms_m": float("nan")}}}, "runs.a.pos_rms_m"),
        ({"v": [1.0, np.inf]}, "v[1]"),
        ({"v": np.array([[0.0, 1.0], [np.nan, 2.0]])}, "v[1][0]"),
        ({"x": {1: 2}}, "x"),
        ({"x": object()}, "x"),
    ],
)
def test_json_rejects_non_json_values_naming_the_key(tmp_path, obj, key):
    path = tmp_path / "a.json"
    write_json_atomic(path, {"previous": 1})
    with pytest.raises(DataError) as info:
        write_json_atomic(path, obj)
    assert str(info.value).startswith(f"{key}: expected")
    assert json.loads(path.read_text()) == {"previous": 1}  # the old file is untouched
    assert leftovers(tmp_path) == []


def test_failure_while_writing_leaves_no_partial_file(tmp_path, monkeypatch):
    path = tmp_path / "a.npz"

    def broken_savez(fh, **arrays):
        fh.write(b"PK\x03\x04 half a zip")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(results.np, "savez", broken_savez)
    with pytest.raises(OSError):
        write_npz_atomic(path, t_s=np.arange(3.0))
    assert not path.exists()
    assert list(tmp_path.iterdir()) == []


def test_files_get_the_usual_permissions(tmp_path):
    old = os.umask(0o022)
    try:
        write_json_atomic(tmp_path / "a.json", {})
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.json").stat().st_mode) == 0o644


# --------------------------------------------------------------------------- NPZ


def test_npz_round_trip(tmp_path):
    path = tmp_path / "a.npz"
    t = np.linspace(0.0, 1.0, 11)
    r = np.random.default_rng(1).normal(size=(11, 3))
    write_npz_atomic(path, t_s=t, r_e=r, flag=np.ones(11, bool), n=np.arange(11))
    with np.load(path, allow_pickle=False) as z:
        assert sorted(z.files) == ["flag", "n", "r_e", "t_s"]
        np.testing.assert_array_equal(z["r_e"], r)
        np.testing.assert_array_equal(z["t_s"], t)


@pytest.mark.parametrize(
    "arrays,message",
    [
        ({"dr_n_m": np.array([[0.0, 1.0, 2.0], [3.0, np.nan, 5.0]])}, "dr_n_m: expected finite values, got nan at index (1, 1)"),
        ({"x": np.array([1, "a"], dtype=object)}, "x: expected a numeric array, got dtype object"),
        ({"bad-key": np.zeros(2)}, "bad-key: expected an identifier"),
    ],
)
def test_npz_rejects_bad_arrays(tmp_path, arrays, message):
    with pytest.raises(DataError) as info:
        write_npz_atomic(tmp_path / "a.npz", **arrays)
    assert str(info.value).startswith(message)
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- summary contract


def test_valid_summary_and_extensions_pass():
    validate_summary(summary())
    extended = summary()
    extended["runs"]["ins"]["nees_mean"] = 3.1
    extended["studies"] = {"x": 1}
    validate_summary(extended)


@pytest.mark.parametrize(
    "mutate,message",
    [
        (lambda s: s.pop("seed"), "summary.seed: expected a value"),
        (lambda s: s.update(seed=True), "summary.seed: expected an integer >= 0, got True"),
        (lambda s: s.update(seed=-1), "summary.seed: expected an integer >= 0, got -1"),
        (lambda s: s.update(scenario=3), "summary.scenario: expected a non-empty string"),
        (lambda s: s.update(duration_s=0.0), "summary.duration_s: expected > 0"),
        (lambda s: s.update(runs={}), "summary.runs: expected a table of at least one run"),
        (lambda s: s["runs"]["ins"].pop("h_max_m"), "summary.runs.ins.h_max_m: expected a value"),
        (lambda s: s["runs"]["ins"].update(pos_rms_m=float("nan")), "summary.runs.ins.pos_rms_m: expected a finite number, got nan"),
        (lambda s: s["runs"]["ins"].update(wall_s=-0.1), "summary.runs.ins.wall_s: expected >= 0.0, got -0.1"),
        (lambda s: s["runs"]["ins"].update(hpos_max_m="1"), "summary.runs.ins.hpos_max_m: expected a finite number, got '1'"),
    ],
)
def test_summary_violations(mutate, message):
    s = summary()
    mutate(s)
    with pytest.raises(DataError) as info:
        validate_summary(s)
    assert str(info.value).startswith(message)


# --------------------------------------------------------------------------- the bundle


def test_bundle_layout(tmp_path):
    out = tmp_path / "deep" / "run"
    bundle = ResultsBundle(out)
    assert (out / "arrays").is_dir()
    bundle.write_config({"scenario": {"name": "s"}})
    path = bundle.write_arrays("ins-normal-gravity", t_s=np.arange(4.0))
    bundle.write_summary(summary())
    assert path == out / "arrays" / "ins-normal-gravity.npz" and path.is_file()
    assert json.loads((out / "config.json").read_text()) == {"scenario": {"name": "s"}}
    assert json.loads((out / "summary.json").read_text()) == summary()
    assert not (out / "FAILED.json").exists()


def test_invalid_summary_is_not_written(tmp_path):
    bundle = ResultsBundle(tmp_path)
    bad = summary()
    bad["runs"]["ins"]["pos_max_m"] = float("inf")
    with pytest.raises(DataError):
        bundle.write_summary(bad)
    assert not bundle.summary_path.exists()


def test_fail_records_the_reason_and_clears_the_summary(tmp_path):
    bundle = ResultsBundle(tmp_path)
    bundle.write_summary(summary())
    try:
        raise DataError("ImuSamples.f_b: expected finite values, got a non-finite sample at index 7")
    except DataError as exc:
        bundle.fail(exc)
    record = json.loads(bundle.failed_path.read_text())
    assert record["error"] == "DataError"
    assert record["message"].startswith("ImuSamples.f_b: expected finite values")
    assert "Traceback" in record["traceback"] and record["time_utc"].endswith("+00:00")
    assert not bundle.summary_path.exists()


def test_new_bundle_clears_the_state_of_an_earlier_run(tmp_path):
    ResultsBundle(tmp_path).fail(RuntimeError("boom"))
    (tmp_path / "summary.json").write_text("{}")
    (tmp_path / "notes.txt").write_text("mine")
    ResultsBundle(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arrays", "notes.txt"]


def test_bundle_errors(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(ConfigError, match="out_dir: expected a writable folder"):
        ResultsBundle(tmp_path / "file")
    with pytest.raises(DataError, match="arrays name"):
        ResultsBundle(tmp_path / "ok").write_arrays("../escape", t_s=np.zeros(1))
