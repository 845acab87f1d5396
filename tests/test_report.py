"""The run report: figures and the self-contained HTML page of a real results bundle,
rendered in headless Chromium."""

from __future__ import annotations

import base64
import json
import re
import shutil
import struct
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.image import imread

from aidnav.errors import DataError
from aidnav.io.results import RUN_METRICS
from aidnav.report import write_report
from aidnav import frames
from aidnav.analysis.consistency import chi2_band
from aidnav.report.html import metric_label
from aidnav.report.plots import (
    NIS_WINDOW,
    Series,
    attitude_errors,
    errors_figure,
    innovations_figure,
    position_errors_figure,
    states_figure,
)

REPO = Path(__file__).resolve().parents[1]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
CHROMIUM = shutil.which("chromium")
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="chromium is not on PATH (`make test` installs Debian's chromium package)"
)


def _run(scenario: str, out: Path, duration_s: float) -> Path:
    cmd = [sys.executable, "-m", "aidnav.cli", "run", f"scenarios/{scenario}.toml", "--out", str(out),
           "--set", f"scenario.duration_s={duration_s}"]  # fmt: skip
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"{' '.join(cmd)} failed:\n{proc.stderr[-3000:]}"
    return out


@pytest.fixture(scope="module")
def bundles(tmp_path_factory) -> dict[str, Path]:
    """Real bundles, made by the CLI: free inertial (three INS runs) and the aided cruise (two EKFs)."""
    root = tmp_path_factory.mktemp("report")
    out = {"free": _run("free-inertial", root / "free", 120.0), "ekf": _run("cruise-fixes", root / "ekf", 150.0)}
    for path in out.values():
        write_report(path)
    return out


# --------------------------------------------------------------------------- reading the page


class _Page(HTMLParser):
    """The structure the tests look at: images and their figures, table cells, links, scripts."""

    def __init__(self):
        super().__init__()
        self.images: list[dict] = []
        self.figure_depth = 0
        self.figures = 0
        self.captions = 0
        self.rows: list[list[str]] = []
        self._cell: list[str] | None = None
        self.tags: set[str] = set()
        self.urls: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.add(tag)
        self.urls += [v for k, v in attrs if k in ("src", "href") and v]
        if tag == "figure":
            self.figure_depth += 1
            self.figures += 1
        elif tag == "figcaption" and self.figure_depth:
            self.captions += 1
        elif tag == "img":
            self.images.append({**a, "in_figure": self.figure_depth > 0})
        elif tag == "tr":
            self.rows.append([])
        elif tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag):
        if tag == "figure":
            self.figure_depth -= 1
        elif tag in ("td", "th") and self._cell is not None:
            self.rows[-1].append("".join(self._cell).strip())
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def _page(out: Path) -> tuple[str, _Page]:
    text = (out / "report.html").read_text(encoding="utf-8")
    page = _Page()
    page.feed(text)
    return text, page


def _png_size(data: bytes) -> tuple[int, int]:
    """Width and height from the IHDR chunk (PNG specification, section 11.2.2)."""
    assert data[:8] == PNG_SIGNATURE, "not a PNG signature"
    length, kind = struct.unpack(">I4s", data[8:16])
    assert kind == b"IHDR" and length == 13, f"first chunk {kind!r} of length {length}, expected IHDR of 13"
    return struct.unpack(">II", data[16:24])


def _flatten(run: dict, prefix: str = "") -> dict[str, float]:
    out = {}
    for k, v in run.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[f"{prefix}{k}"] = v
    return out


def _expected_figures(out: Path) -> set[str]:
    """What the bundle calls for, from its own files: the map and the vertical channel; per run its
    position, velocity and attitude errors, its sensor-error states and its innovations where its
    arrays hold them; the overlays of every quantity two runs have; the gravity products."""
    summary = json.loads((out / "summary.json").read_text())
    names = {"track.png", "vertical.png"}
    have: dict[str, int] = {}
    for n in summary["runs"]:
        with np.load(out / "arrays" / f"{n}.npz") as z:
            files = set(z.files)
            inn = "innov_t_s" in files and len(z["innov_t_s"]) > 0
        for quantity, key, stem in (("position", "dr_n_m", "errors"), ("velocity", "dv_n_mps", "velocity"), ("attitude", "psi_n_rad", "attitude")):
            if key in files:
                names.add(f"{stem}-{n}.png")
                have[quantity] = have.get(quantity, 0) + 1
        if files & {"x_hat", "accel_bias_b_mps2"}:
            names.add(f"states-{n}.png")
        if inn:
            names.add(f"innovations-{n}.png")
        if "gravity_t_s" in files:
            names.add("gravity.png")
    names |= {f"{q}-all.png" for q, count in have.items() if count >= 2}
    return names


# --------------------------------------------------------------------------- files and page


@pytest.mark.parametrize("kind", ["free", "ekf"])
def test_every_figure_is_a_png_embedded_in_its_own_figure(bundles, kind):
    out = bundles[kind]
    files = {p.name for p in (out / "figures").glob("*.png")}
    assert files == _expected_figures(out)
    text, page = _page(out)
    embedded = {}
    for img in page.images:
        assert img["in_figure"], f"<img> {img.get('data-file')} outside a <figure>"
        prefix = "data:image/png;base64,"
        assert img["src"].startswith(prefix)
        embedded[Path(img["data-file"]).name] = base64.b64decode(img["src"][len(prefix):], validate=True)
    assert set(embedded) == files
    assert page.figures == page.captions == len(files)
    for name in files:
        data = (out / "figures" / name).read_bytes()
        assert embedded[name] == data, f"{name}: embedded image differs from the file"
        width, height = _png_size(data)
        assert width >= 600 and height >= 400, f"{name}: {width}x{height} px is too small to read"
        assert imread(out / "figures" / name).shape[:2] == (height, width)


@pytest.mark.parametrize("kind", ["free", "ekf"])
def test_the_page_is_self_contained_and_names_the_run(bundles, kind):
    out = bundles[kind]
    text, page = _page(out)
    assert all(u.startswith("data:image/png;base64,") for u in page.urls), [u[:40] for u in page.urls]
    assert not page.tags & {"script", "link", "iframe", "object", "embed"}
    assert not re.search(r"https?://|url\(|@import", text)
    config = json.loads((out / "config.json").read_text())
    summary = json.loads((out / "summary.json").read_text())
    assert f"<h1>aidnav run report: {summary['scenario']}</h1>" in text
    assert f"seed {summary['seed']} " in text
    assert f"duration {summary['duration_s']:g} s" in text
    assert config["scenario"]["description"] in text


@pytest.mark.parametrize("kind", ["free", "ekf"])
def test_the_summary_table_shows_every_number_of_every_run(bundles, kind):
    out = bundles[kind]
    runs = json.loads((out / "summary.json").read_text())["runs"]
    _, page = _page(out)
    header = next(r for r in page.rows if r and r[0] == "field")
    cols = {name: header.index(name) for name in runs}
    table = {r[0]: r for r in page.rows if r and r[0] != "field"}
    for name, run in runs.items():
        fields = _flatten(run)
        assert set(RUN_METRICS) <= set(fields)
        for key, value in fields.items():
            shown = float(table[key][cols[name]])
            # four significant digits: a relative rounding error of at most 5e-4
            assert shown == pytest.approx(value, rel=5.01e-4, abs=1e-300), f"{name}.{key}"
    if kind == "ekf":
        assert {"nees_mean", "nis_mean", "measurements.fixes", "measurements.baro"} <= set(table)


def test_rewriting_removes_stale_figures_and_a_missing_summary_is_an_error(bundles, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(bundles["free"], out)
    (out / "figures" / "errors-old-estimator.png").write_bytes(PNG_SIGNATURE)
    write_report(out)
    assert {p.name for p in (out / "figures").glob("*.png")} == _expected_figures(out)
    (out / "summary.json").unlink()
    with pytest.raises(DataError, match="summary.json"):
        write_report(out)


# --------------------------------------------------------------------------- figure content


def test_the_error_envelope_is_three_sigma_of_the_bundle(bundles):
    with np.load(bundles["ekf"] / "arrays" / "ekf-gradiometer.npz") as z:
        series = Series("ekf-gradiometer", {k: z[k] for k in z.files})
    fig = position_errors_figure(series)
    sigma = series.arrays["sigma_r_n_m"]
    for i, ax in enumerate(fig.axes):
        (band,) = [c for c in ax.collections if isinstance(c, PolyCollection)]
        y = np.concatenate([p.vertices[:, 1] for p in band.get_paths()])
        assert y.max() == pytest.approx(3.0 * sigma[:, i].max(), rel=1e-12)
        assert y.min() == pytest.approx(-3.0 * sigma[:, i].max(), rel=1e-12)


def _ekf_series(bundles, kind: str = "ekf") -> Series:
    summary = json.loads((bundles["ekf"] / "summary.json").read_text())
    with np.load(bundles["ekf"] / "arrays" / "ekf-gradiometer.npz") as z:
        return Series("ekf-gradiometer", {k: z[k] for k in z.files}, kind, tuple(summary["runs"]["ekf-gradiometer"]["states"]))


def test_the_nis_panel_draws_one_band_of_the_running_mean(bundles):
    """One horizontal band, the 95 % band of the mean of NIS_WINDOW chi-square values, instead of
    a band per epoch; the running mean is the mean of the accepted NIS over that window."""
    series = _ekf_series(bundles)
    fig = innovations_figure(series)
    baro = 1  # aid code of the barometer (AID_CODES)
    sel = (series.arrays["innov_aid"] == baro) & series.arrays["accepted"].astype(bool)
    ax = [a for a in fig.axes if a.get_ylabel() == "baro NIS [-]"][0]
    bands = [p for p in ax.patches]
    assert len(bands) == 1
    y = bands[0].get_path().transformed(bands[0].get_patch_transform()).vertices[:, 1]
    lo, hi = chi2_band(1, NIS_WINDOW, 0.95)
    assert (y.min(), y.max()) == pytest.approx((lo, hi), rel=1e-9)
    (mean,) = [line for line in ax.lines if line.get_label() == f"running mean of {NIS_WINDOW}"]
    nis = series.arrays["nis"][sel]
    assert mean.get_ydata()[0] == pytest.approx(nis[:NIS_WINDOW].mean(), rel=1e-12)
    assert mean.get_ydata()[-1] == pytest.approx(nis[-NIS_WINDOW:].mean(), rel=1e-12)
    assert len(ax.collections) == 0  # no per-epoch vertical bars


@pytest.mark.parametrize("kind, word", [("ekf", "filter"), ("rts", "RTS smoother"), ("smoother", "factor-graph smoother")])
def test_titles_say_whose_sigma_the_envelope_is(bundles, kind, word):
    series = _ekf_series(bundles, kind)
    for quantity in ("position", "velocity", "attitude"):
        title = errors_figure(series, quantity).get_suptitle()
        assert f"±3σ of the {word}" in title, title
        if kind != "ekf":
            assert "filter" not in title
    assert word in states_figure(series).get_suptitle()


def test_attitude_errors_are_the_euler_angle_differences():
    """A known roll, pitch and heading error is read back from C_eb and psi_n exactly as
    nav_errors defines psi_n (estimate = rotation by psi_n of the truth, in NED)."""
    rng = np.random.default_rng(3)
    n = 50
    roll, pitch, yaw = rng.uniform(-0.5, 0.5, n), rng.uniform(-0.3, 0.3, n), rng.uniform(-np.pi, np.pi, n)
    d = rng.normal(0.0, 1e-3, (n, 3))
    lat, lon = np.radians(48.0) + np.zeros(n), np.radians(11.0) + np.zeros(n)
    r_e = frames.geodetic_to_ecef(lat, lon, np.full(n, 3000.0))
    C_en = frames.C_en(lat, lon)
    C_nb = frames.C_nb_from_euler(roll, pitch, yaw)
    C_nb_hat = frames.C_nb_from_euler(roll + d[:, 0], pitch + d[:, 1], np.angle(np.exp(1j * (yaw + d[:, 2]))))
    C_eb_hat = C_en @ C_nb_hat
    dC_e = C_eb_hat @ np.swapaxes(C_en @ C_nb, 1, 2)
    psi_n = np.einsum("nji,nj->ni", C_en, frames.dcm_to_rotvec(dC_e))
    err, sigma = attitude_errors(Series("x", {"t_s": np.arange(n * 1.0), "r_e": r_e, "C_eb": C_eb_hat, "psi_n_rad": psi_n}))
    assert sigma is None
    np.testing.assert_allclose(err, d, atol=1e-12)


def test_every_summary_row_has_a_description(bundles):
    for out in bundles.values():
        _, page = _page(out)
        runs = json.loads((out / "summary.json").read_text())["runs"]
        keys = set().union(*(_flatten(run) for run in runs.values()))
        summary_rows = [r for r in page.rows if r and r[0] in keys]
        assert {r[0] for r in summary_rows} == keys
        for r in summary_rows:
            assert r[1], f"{out.name}: summary row {r[0]} has no description"
    for key in ("sigma_hpos_max_m", "sigma_h_max_m", "chi2_per_dof", "iterations", "timings_s.optimize_s", "gravity.xi_rms_error_arcsec"):
        assert metric_label(key), key


def test_a_filter_without_measurements_has_no_innovation_figure():
    assert innovations_figure(Series("ekf", {"t_s": np.arange(3.0), "innov_t_s": np.empty(0)})) is None
    assert innovations_figure(Series("ins", {"t_s": np.arange(3.0)})) is None


def test_malformed_arrays_are_rejected_naming_the_key():
    series = Series("ekf", {"t_s": np.arange(4.0), "dr_n_m": np.zeros((4, 2))})
    with pytest.raises(DataError, match=r"arrays/ekf.npz:dr_n_m: expected shape \(4, 3\), got \(4, 2\)"):
        position_errors_figure(series)


# --------------------------------------------------------------------------- headless Chromium

_PROBE = (
    "<script>var errs=[];window.addEventListener('error',function(e){errs.push(String(e.message||e.type))},true);"
    "window.addEventListener('load',function(){var r=[];for(var i=0;i<document.images.length;i++){"
    "var m=document.images[i];r.push([m.getAttribute('data-file'),m.complete,m.naturalWidth,m.naturalHeight,"
    "m.getBoundingClientRect().width])}var p=document.createElement('pre');p.id='probe';"
    "p.textContent=JSON.stringify({images:r,errors:errs});document.body.appendChild(p)});</script>"
)
"""Appended to a copy of the page: after ``load`` it writes every image's decoded size and every
error event into the DOM, which ``--dump-dom`` returns. The report itself has no script."""


def _chromium(url: str, user_dir: Path, *extra: str) -> subprocess.CompletedProcess:
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage",
           f"--user-data-dir={user_dir}", "--enable-logging=stderr", "--v=0", "--window-size=1280,900",
           "--virtual-time-budget=10000", *extra, url]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def _console(stderr: str) -> list[str]:
    """Lines of the page's console (``CONSOLE`` in Chromium's log) and uncaught errors."""
    return [line for line in stderr.splitlines() if ":CONSOLE" in line or "Uncaught" in line]


def _probe(html_path: Path, tmp_path: Path) -> dict:
    probed = tmp_path / f"probe-{html_path.parent.name}.html"
    probed.write_text(html_path.read_text(encoding="utf-8").replace("</body>", _PROBE + "</body>"), encoding="utf-8")
    proc = _chromium(probed.as_uri(), tmp_path / "chromium-probe", "--dump-dom")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert not _console(proc.stderr), _console(proc.stderr)
    m = re.search(r'<pre id="probe">(.*?)</pre>', proc.stdout, re.S)
    assert m, "the probe did not run: the page did not finish loading"
    return json.loads(m.group(1).replace("&quot;", '"').replace("&amp;", "&"))


@needs_chromium
@pytest.mark.parametrize("kind", ["free", "ekf"])
def test_chromium_loads_the_page_without_console_errors_and_shows_every_figure(bundles, kind, tmp_path):
    out = bundles[kind]
    report = out / "report.html"
    shot = tmp_path / "screenshot.png"
    proc = _chromium(report.as_uri(), tmp_path / "chromium", f"--screenshot={shot}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert not _console(proc.stderr), _console(proc.stderr)
    assert _png_size(shot.read_bytes()) == (1280, 900)
    result = _probe(report, tmp_path)
    assert result["errors"] == []
    shown = {Path(f).name: (w, h, css_w) for f, complete, w, h, css_w in result["images"] if complete}
    assert set(shown) == _expected_figures(out)
    for name, (w, h, css_w) in shown.items():
        assert (w, h) == _png_size((out / "figures" / name).read_bytes()), f"{name} decoded at {w}x{h}"
        assert css_w > 0, f"{name} laid out with no width"


@needs_chromium
def test_the_chromium_checks_see_a_broken_image_and_a_console_error(bundles, tmp_path):
    """The checks above can fail: a corrupted data URI decodes to nothing, and a page's console
    error reaches the log."""
    noisy = tmp_path / "noisy.html"
    noisy.write_text("<!DOCTYPE html><html><body><script>console.error('deliberate');</script></body></html>")
    proc = _chromium(noisy.as_uri(), tmp_path / "chromium-noisy", "--dump-dom")
    assert any("deliberate" in line for line in _console(proc.stderr)), proc.stderr[-3000:]
    broken = tmp_path / "broken" / "report.html"
    broken.parent.mkdir()
    text = (bundles["free"] / "report.html").read_text(encoding="utf-8")
    broken.write_text(text.replace("data:image/png;base64,iVBOR", "data:image/png;base64,AAAAA", 1), encoding="utf-8")
    widths = [w for _, _, w, _, _ in _probe(broken, tmp_path)["images"]]
    assert widths.count(0) == 1 and len(widths) == len(_expected_figures(bundles["free"]))
