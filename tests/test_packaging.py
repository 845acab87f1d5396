"""The installed package carries its sensor presets: a wheel in a fresh venv runs a scenario by preset name."""

from __future__ import annotations

import site
import subprocess
import sys
import textwrap
import tomllib
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_a_wheel_in_a_fresh_venv_finds_the_presets(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path / "dist"), str(REPO)], check=True)
    wheel = next((tmp_path / "dist").glob("aidnav-*.whl"))
    with zipfile.ZipFile(wheel) as z:
        assert "aidnav/presets/imu/navigation-grade.toml" in z.namelist()
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    venv_site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], check=True, capture_output=True, text=True).stdout.strip())
    # the dependencies from this interpreter's site-packages, appended after the venv's own
    # (a plain path line: the editable-install hooks there are not run)
    (venv_site / "deps.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(venv_site), str(wheel)], check=True)
    scenario = tmp_path / "elsewhere" / "s.toml"  # no sensors/ folder beside it: the presets must come from the package
    scenario.parent.mkdir()
    text = (REPO / "scenarios" / "free-inertial.toml").read_text()
    scenario.write_text(text)
    code = textwrap.dedent(
        f"""
        import aidnav, pathlib
        from aidnav.io.scenario import load_scenario
        assert pathlib.Path(aidnav.__file__).is_relative_to({str(venv_site)!r}), aidnav.__file__
        cfg = load_scenario({str(scenario)!r}, ["sensors.imu.preset=navigation-grade", "scenario.duration_s=20"])
        print(cfg.sensors.imu.gyro_arw_deg_per_sqrt_h)
        """
    )
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    out = subprocess.run([str(py), "-c", code], check=True, capture_output=True, text=True, cwd=tmp_path, env=env)
    assert float(out.stdout) == tomllib.loads((REPO / "aidnav" / "presets" / "imu" / "navigation-grade.toml").read_text())["gyro_arw_deg_per_sqrt_h"]
    run = subprocess.run([str(venv / "bin" / "python"), "-m", "aidnav.cli", "run", str(scenario), "--set", "sensors.imu.preset=navigation-grade",
                          "--set", "scenario.duration_s=20", "--out", str(tmp_path / "out")], capture_output=True, text=True, cwd=tmp_path, env=env)  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert (tmp_path / "out" / "summary.json").is_file()
