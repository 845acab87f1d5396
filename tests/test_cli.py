"""The aidnav command: one error line and exit status 2 for bad input, overrides reach the run."""

from __future__ import annotations

import fcntl
import json
import os
import struct
import subprocess
import sys
import termios
import types
from pathlib import Path

import numpy as np
import pytest

from aidnav import cli
from aidnav.errors import DataError
from aidnav.io.results import RUN_METRICS, validate_summary
from aidnav.io.scenario import load_scenario, scenario_to_dict

REPO = Path(__file__).resolve().parents[1]
DEFAULT = REPO / "scenarios" / "free-inertial.toml"


def run(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_error_line(code: int, out: str, err: str, *fragments: str) -> None:
    assert code == 2
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("aidnav: error: ") and "Traceback" not in err
    for f in fragments:
        assert f in lines[0], lines[0]


@pytest.fixture
def fake_pipeline(monkeypatch):
    """Stand-in for aidnav.pipeline that records the configuration it was given."""
    calls = []

    def run_scenario(cfg, out_dir):
        calls.append((cfg, Path(out_dir)))
        if cfg.scenario.name == "explode":
            raise DataError("ImuSamples.t_s: expected strictly increasing time, got t[5]=0.04 after t[4]=0.04")
        return {
            "scenario": cfg.scenario.name,
            "seed": cfg.scenario.seed,
            "duration_s": cfg.scenario.duration_s,
            "runs": {name: {m: 0.5 for m in RUN_METRICS} for name in cfg.estimators},
        }

    monkeypatch.setitem(sys.modules, "aidnav.pipeline", types.SimpleNamespace(run_scenario=run_scenario))
    return calls


def scenario_copy(tmp_path: Path, old: str = "", new: str = "") -> Path:
    text = DEFAULT.read_text()
    assert old in text
    path = tmp_path / "s.toml"
    path.write_text(text.replace(old, new, 1))
    return path


# --------------------------------------------------------------------------- bad input


def test_unknown_key(capsys, tmp_path):
    path = scenario_copy(tmp_path, "seed = 42", "seed = 42\nsede = 43")
    assert_one_error_line(*run(capsys, "run", path, "--out", tmp_path / "o"), "scenario.sede", "unknown key 'sede'")


def test_negative_duration(capsys, tmp_path):
    result = run(capsys, "run", DEFAULT, "--out", tmp_path / "o", "--set", "scenario.duration_s=-60")
    assert_one_error_line(*result, "scenario.duration_s: expected > 0", "got -60")


def test_latitude_95(capsys, tmp_path):
    path = scenario_copy(tmp_path, "lat_deg = 48.08", "lat_deg = 95.0")
    assert_one_error_line(*run(capsys, "run", path, "--out", tmp_path / "o"), "trajectory.start.lat_deg: expected <= 90", "got 95.0")


def test_set_on_a_missing_key(capsys, tmp_path):
    result = run(capsys, "run", DEFAULT, "--out", tmp_path / "o", "--set", "sensors.imu.gyro_drift=1")
    assert_one_error_line(*result, "sensors.imu.gyro_drift: expected a key of [sensors.imu]", "unknown key 'gyro_drift'")


def test_missing_file(capsys, tmp_path):
    missing = tmp_path / "missing.toml"
    assert_one_error_line(*run(capsys, "run", missing, "--out", tmp_path / "o"), str(missing), "no such file")


def test_bad_toml(capsys, tmp_path):
    path = scenario_copy(tmp_path, 'name = "free-inertial"', 'name = "free-inertial')
    assert_one_error_line(*run(capsys, "run", path, "--out", tmp_path / "o"), f"{path}:", "TOML")


def test_unknown_preset(capsys, tmp_path):
    result = run(capsys, "run", DEFAULT, "--out", tmp_path / "o", "--set", "sensors.gradiometer.preset=superconducting")
    assert_one_error_line(*result, "sensors.gradiometer.preset: expected one of [", "'perfect'", "got 'superconducting'")


def test_output_folder_is_a_file(capsys, tmp_path):
    target = tmp_path / "taken"
    target.write_text("")
    assert_one_error_line(*run(capsys, "run", DEFAULT, "--out", target), "out_dir: expected a writable folder", str(target))


def test_duration_too_long_for_memory_is_refused_with_its_size(capsys, tmp_path):
    """A 31-year simulation at 100 Hz needs tens of TiB: refused before any allocation, with the size."""
    result = run(capsys, "run", DEFAULT, "--out", tmp_path / "o", "--set", "scenario.duration_s=1e9")
    assert_one_error_line(*result, "scenario.duration_s: expected a duration whose 1e+11 IMU samples", "GiB", "got 1000000000.0")


@pytest.mark.parametrize("value", ["[" * 3000 + "]" * 3000, "{a=" * 1000 + "1" + "}" * 1000])
def test_deeply_nested_toml(capsys, tmp_path, value):
    path = scenario_copy(tmp_path)
    path.write_text(path.read_text() + f"\nx = {value}\n")
    assert_one_error_line(*run(capsys, "run", path, "--out", tmp_path / "o"), str(path), "nesting too deep")


def test_deeply_nested_override_is_text(capsys, tmp_path):
    """A --set value too deep to parse as TOML is kept as text, and that text is then refused by the schema."""
    result = run(capsys, "run", DEFAULT, "--out", tmp_path / "o", "--set", "scenario.duration_s=" + "[" * 3000)
    assert_one_error_line(*result, "scenario.duration_s")


def test_a_directory_where_a_file_is_expected(capsys, tmp_path):
    folder = tmp_path / "folder"
    folder.mkdir()
    assert_one_error_line(*run(capsys, "run", folder, "--out", tmp_path / "o"), str(folder), "Is a directory")
    assert_one_error_line(*run(capsys, "allan", folder, "--out", tmp_path / "o"), str(folder), "a directory")
    assert_one_error_line(*run(capsys, "report", folder), str(folder))
    real = REPO / "scenarios" / "real-drive.toml"
    result = run(capsys, "run", real, "--out", tmp_path / "o", "--set", f'data.imu.file="{folder}"')
    assert_one_error_line(*result, "data.imu.file: expected an existing file", "a directory")
    assert "no such file" not in result[2]


def test_error_through_a_real_process(tmp_path):
    """The module entry point: exit status 2, one stderr line, no traceback."""
    proc = subprocess.run(
        [sys.executable, "-m", "aidnav.cli", "run", str(DEFAULT), "--out", str(tmp_path / "o"), "--set", "trajectory.start.lat_deg=95"],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.splitlines() == ["aidnav: error: trajectory.start.lat_deg: expected <= 90.0, got 95"]
    assert not (tmp_path / "o").exists()  # nothing is written for an invalid scenario


def test_progress_on_a_terminal_and_nothing_off_it(tmp_path):
    """A run shows a progress bar when stderr is a terminal; piped, stderr stays empty."""
    cmd = [sys.executable, "-m", "aidnav.cli", "run", str(DEFAULT), "--set", "scenario.duration_s=20", "--out"]
    piped = subprocess.run([*cmd, str(tmp_path / "a")], capture_output=True, text=True, cwd=REPO, timeout=600)
    assert piped.returncode == 0 and piped.stderr == ""
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a terminal of 100 columns
    tty = subprocess.Popen([*cmd, str(tmp_path / "b")], stdout=subprocess.DEVNULL, stderr=slave, cwd=REPO)
    os.close(slave)
    chunks = []
    while True:  # read while it runs: the terminal keeps little
        try:
            chunk = os.read(master, 4096)
        except OSError:  # the terminal closed with the process: everything is read
            break
        if not chunk:
            break
        chunks.append(chunk)
    os.close(master)
    tty.wait(timeout=600)
    assert tty.returncode == 0
    assert "free-inertial" in b"".join(chunks).decode(errors="replace")  # the bar of the estimators


def test_usage_errors_and_help(capsys):
    assert cli.main([]) == 2
    assert cli.main(["run", str(DEFAULT)]) == 2  # --out is required
    assert "--out" in capsys.readouterr().err
    assert cli.main(["run", "--help"]) == 0
    assert "--set KEY=VALUE" in capsys.readouterr().out


# --------------------------------------------------------------------------- runs


def test_contract_overrides_reach_the_pipeline(capsys, tmp_path, fake_pipeline):
    code, out, err = run(
        capsys, "run", DEFAULT, "--out", tmp_path / "o",
        "--set", "scenario.duration_s=600",
        "--set", "scenario.seed=7",
        "--set", "sensors.imu.preset=tactical-grade",
        "--set", "estimators.ins-gradiometer.gravity=normal",
    )  # fmt: skip
    assert (code, err) == (0, "")
    (cfg, out_dir), = fake_pipeline
    assert out_dir == tmp_path / "o"
    assert cfg.scenario.duration_s == 600.0 and cfg.scenario.seed == 7
    assert cfg.sensors.imu.preset == "tactical-grade" and cfg.sensors.imu.gyro_bias_deg_per_h > 0.0
    assert cfg.estimators["ins-gradiometer"].gravity == "normal"
    assert f"results: {tmp_path / 'o'}" in out
    table = out.splitlines()
    assert table[2].split()[0] == "estimator" and table[2].split()[1:] == list(RUN_METRICS)
    assert [row.split()[0] for row in table[3:]] == ["ins-truth-gravity", "ins-normal-gravity", "ins-gradiometer"]


def test_failed_run_is_one_line(capsys, tmp_path, fake_pipeline):
    result = run(capsys, "run", DEFAULT, "--out", tmp_path / "o", "--set", "scenario.name=explode")
    assert_one_error_line(*result, "ImuSamples.t_s: expected strictly increasing time")


def test_end_to_end_run_writes_the_bundle(capsys, tmp_path):
    """The real pipeline on 20 s of the default scenario: bundle complete, perfect INS errors tiny."""
    out_dir = tmp_path / "o"
    overrides = ["--set", "scenario.duration_s=20"]
    code, out, err = run(capsys, "run", DEFAULT, "--out", out_dir, *overrides)
    assert code == 0, err
    summary = json.loads((out_dir / "summary.json").read_text())
    validate_summary(summary)
    assert summary["duration_s"] == 20.0 and set(summary["runs"]) == {"ins-truth-gravity", "ins-normal-gravity", "ins-gradiometer"}
    config = json.loads((out_dir / "config.json").read_text())
    assert config == json.loads(json.dumps(scenario_to_dict(load_scenario(DEFAULT, ["scenario.duration_s=20"]))))
    with np.load(out_dir / "arrays" / "ins-truth-gravity.npz") as z:
        assert z["t_s"][0] == 0.0 and z["t_s"][-1] == pytest.approx(20.0)
        assert np.all(np.diff(z["t_s"]) == pytest.approx(1.0))  # [output] decimate_hz = 1
    # error-free IMU and the true field: only integration error, far below a millimetre in 20 s
    assert summary["runs"]["ins-truth-gravity"]["pos_max_m"] < 1e-4
    assert not (out_dir / "FAILED.json").exists()


def test_studies_grafarend1979_writes_the_contract_json(tmp_path):
    from aidnav.cli import main as aidnav_main

    assert aidnav_main(["studies", "grafarend1979", "--out", str(tmp_path), "--no-modern"]) == 0
    d = json.loads((tmp_path / "grafarend1979.json").read_text())
    assert set(d) >= {"sim1", "quantization", "sim2", "modern"}
    for part in ("table3", "accel_only", "grad_only"):
        rows = d["sim1"][part]["report"]
        assert [r[0] for r in rows][:2] == [3, 4] and all(len(r) == 4 for r in rows)
    assert (tmp_path / "sim1_traverses.png").stat().st_size > 10_000


def test_run_writes_the_report_and_report_redraws_it(tmp_path, capsys):
    from aidnav.cli import main as aidnav_main

    out = tmp_path / "run"
    assert aidnav_main(["run", "scenarios/free-inertial.toml", "--out", str(out), "--set", "scenario.duration_s=30"]) == 0
    html = (out / "report.html").read_text()
    assert html.count("<figure") == len(list((out / "figures").glob("*.png"))) >= 3
    (out / "report.html").unlink()
    assert aidnav_main(["report", str(out)]) == 0
    assert (out / "report.html").exists() and "report:" in capsys.readouterr().out


def test_montecarlo_command_line(tmp_path, capsys):
    from aidnav.cli import main as aidnav_main

    args = ["montecarlo", "scenarios/free-inertial.toml", "--runs", "2", "--workers", "1", "--out", str(tmp_path), "--set", "scenario.duration_s=20"]
    assert aidnav_main(args) == 0
    d = json.loads((tmp_path / "montecarlo.json").read_text())
    assert d["runs_ok"] == 2 and "ins-normal-gravity" in d["statistics"]
    assert "2 runs ok, 0 failed" in capsys.readouterr().out
    assert aidnav_main(["montecarlo", "scenarios/free-inertial.toml", "--runs", "0", "--out", str(tmp_path)]) == 2


def test_allan_command_line_reports_a_bad_row_in_one_line(tmp_path, capsys):
    from aidnav.cli import main as aidnav_main

    assert aidnav_main(["simulate", "scenarios/free-inertial.toml", "--out", str(tmp_path), "--set", "scenario.duration_s=20"]) == 0
    good = tmp_path / "imu.csv"
    assert aidnav_main(["allan", str(good), "--out", str(tmp_path / "allan")]) == 0
    assert (tmp_path / "allan" / "allan.png").exists() and (tmp_path / "allan" / "imu_allan.toml").exists()
    lines = good.read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if line and line[0].isdigit()) + 5  # the sixth data row
    lines[k] = lines[k].replace(lines[k].split(",")[3], "nan", 1)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    capsys.readouterr()
    assert aidnav_main(["allan", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"line {k + 1}" in err[0] and "expected a finite" in err[0]


def test_budget_command_line(tmp_path, capsys):
    from aidnav.cli import main as aidnav_main

    args = ["budget", "scenarios/cruise-fixes.toml", "--out", str(tmp_path), "--estimator", "ekf-gradiometer", "--set", "scenario.duration_s=120"]
    assert aidnav_main(args) == 0
    d = json.loads((tmp_path / "budget.json").read_text())
    assert abs(d["check"]["sum_minus_total_rel"]) < 1e-9 and (tmp_path / "budget.png").exists()
    assert aidnav_main(["budget", "scenarios/free-inertial.toml", "--out", str(tmp_path)]) == 2
    assert "estimators: expected at least one estimator of kind 'ekf'" in capsys.readouterr().err


def test_studies_vertical_command_line(tmp_path):
    from aidnav.cli import main as aidnav_main

    args = ["studies", "vertical", "scenarios/cruise-gradiometer.toml", "--out", str(tmp_path), "--tau", "150", "--set", "scenario.duration_s=300"]
    assert aidnav_main(args) == 0
    d = json.loads((tmp_path / "vertical.json").read_text())
    assert set(d["methods"]) == {"unaided", "loop2", "loop3", "kalman"}
    assert all({"h_rms_m", "h_max_m"} <= set(m) for m in d["methods"].values())
    assert (tmp_path / "vertical.png").exists()
    assert aidnav_main(["studies", "vertical", "scenarios/cruise-gradiometer.toml", "--out", str(tmp_path), "--tau", "-1"]) == 2
