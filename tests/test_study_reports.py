"""Reports of the Monte Carlo and study folders: `aidnav report DIR` on every kind of bundle,
each page rendered in headless Chromium with every figure decoded."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_report import _page, _png_size, _probe, needs_chromium

from aidnav import cli
from aidnav.analysis.consistency import chi2_band
from aidnav.report import write_report
from aidnav.report.studies import BUNDLE_FILES, _mc_arrays, ensemble_figure, nees_figure

REPO = Path(__file__).resolve().parents[1]
STUDIES = {
    # kind: the command on a tiny configuration
    "montecarlo": ["montecarlo", "scenarios/cruise-fixes.toml", "--runs", "2", "--workers", "2", "--set", "scenario.duration_s=30"],
    "outages": ["studies", "outages", "scenarios/cruise-fixes.toml", "--lengths", "30", "--set", "scenario.duration_s=240"],
    "vertical": ["studies", "vertical", "scenarios/cruise-gradiometer.toml", "--set", "scenario.duration_s=60"],
    "budget": ["budget", "scenarios/cruise-fixes.toml", "--set", "scenario.duration_s=60"],
    "gradiometer-class": ["studies", "gradiometer-class", "scenarios/cruise-gradiometer.toml", "--scales", "1", "0",
                          "--workers", "2", "--set", "scenario.duration_s=30"],  # fmt: skip
    "grafarend1979": ["studies", "grafarend1979", "--no-modern"],
}


SLOW = {"grafarend1979", "gradiometer-class"}
"""Kinds whose command takes minutes even on a tiny configuration (the 1979 studies; a dask
cluster of runs): their tests are marked slow."""
FAST = [k for k in STUDIES if k not in SLOW]
ALL = [pytest.param(k, marks=pytest.mark.slow) if k in SLOW else k for k in STUDIES]


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """The folder of each kind but a run's (tests/test_report.py has those), made by the CLI
    when a test first asks for it."""
    root = tmp_path_factory.mktemp("studies")
    made: dict[str, Path] = {}

    def folder(kind: str) -> Path:
        if kind not in made:
            out = root / kind
            proc = subprocess.run([sys.executable, "-m", "aidnav.cli", *STUDIES[kind], "--out", str(out)], cwd=REPO,
                                  capture_output=True, text=True, timeout=1800)  # fmt: skip
            assert proc.returncode == 0, f"{kind}: {proc.stderr[-3000:]}"
            assert proc.stderr == "", f"{kind} wrote to stderr: {proc.stderr[-2000:]}"  # no stray warnings
            assert f"report: {out / 'report.html'}" in proc.stdout
            made[kind] = out
        return made[kind]

    return folder


@pytest.mark.parametrize("kind", ALL)
def test_every_command_writes_a_report_that_aidnav_report_rewrites(folders, kind, capsys):
    out = folders(kind)
    assert (out / BUNDLE_FILES[kind]).is_file()
    (out / "report.html").unlink()
    assert cli.main(["report", str(out)]) == 0
    text, page = _page(out)
    assert page.figures >= 1, kind
    assert "<script" not in text and "http" not in "".join(page.urls)
    for img in page.images:
        assert img["src"].startswith("data:image/png;base64,")
        assert (out / img["data-file"]).is_file(), img["data-file"]
    capsys.readouterr()


def test_the_monte_carlo_page_has_its_figures_and_tables(folders):
    out = folders("montecarlo")
    doc = json.loads((out / "montecarlo.json").read_text())
    text, page = _page(out)
    names = list(doc["statistics"])
    shown = {Path(i["data-file"]).name for i in page.images}
    assert shown == {f"mc-errors-{n}.png" for n in names} | {f"mc-nees-{n}.png" for n in names}
    for heading in ("Consistency", "Sample σ over filter σ", "Runs", "Statistics over the runs"):
        assert f"<h2>{heading}</h2>" in text
    runs = [r for r in page.rows if r and r[0] in {str(row["run"]) for row in doc["table"]}]
    assert len(runs) == len(doc["table"]) * len(names)  # a row per run and estimator


def test_the_ensemble_curves_are_the_statistics_of_the_run_arrays(folders):
    """The drawn sample RMS is the RMS over the runs' own arrays; the NEES band is that of the
    mean of n runs."""
    out = folders("montecarlo")
    doc = json.loads((out / "montecarlo.json").read_text())
    name = next(iter(doc["statistics"]))
    a = _mc_arrays(doc, out, name)
    stacked = np.stack([np.load(out / "runs" / f"{r['run']:04d}" / "arrays" / f"{name}.npz")["dr_n_m"] for r in doc["table"]])
    fig = ensemble_figure(name, a)
    np.testing.assert_allclose(fig.axes[0].lines[0].get_ydata(), np.sqrt(np.mean(stacked[:, :, 0] ** 2, axis=0)), rtol=1e-12)
    fig = nees_figure(name, a, 9, 0.95)
    y = fig.axes[0].patches[0].get_path().transformed(fig.axes[0].patches[0].get_patch_transform()).vertices[:, 1]
    assert (y.min(), y.max()) == pytest.approx(chi2_band(9, len(stacked), 0.95), rel=1e-9)


def test_the_outages_report_draws_the_drift_in_the_gaps(folders):
    out = folders("outages")
    _, page = _page(out)
    assert "outages.png" in {Path(i["data-file"]).name for i in page.images}


def test_a_folder_of_no_kind_is_one_error_line(tmp_path, capsys):
    assert cli.main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "expected a results folder with one of" in err[0]


@needs_chromium
@pytest.mark.parametrize("kind", ALL)
def test_chromium_shows_every_figure_of_every_kind(folders, kind, tmp_path):
    out = folders(kind)
    result = _probe(out / "report.html", tmp_path)
    assert result["errors"] == []
    _, page = _page(out)
    assert len(result["images"]) == len(page.images) >= 1
    for f, complete, w, h, css_w in result["images"]:
        assert complete and css_w > 0, f
        assert (w, h) == _png_size((out / f).read_bytes()), f
