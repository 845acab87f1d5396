"""The documentation site, built strictly with mkdocs as ``make docs`` builds it, and read back.

The build runs the reduced studies behind the study pages' figures (minutes), hence slow. The
rendered pages are checked in headless Chromium: the maths typeset by the offline MathJax, the
code blocks wrapped within their width, every figure decoded.
"""

from __future__ import annotations

import ast
import html
import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from test_report import _chromium, _console, _png_size, needs_chromium

REPO = Path(__file__).resolve().parents[1]

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(importlib.util.find_spec("mkdocstrings_handlers") is None, reason="the docs extra is not installed (`make docs` installs it)"),
]


def _tree(folder: Path) -> dict[str, int]:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("site")
    before = _tree(REPO / "docs")
    env = {**os.environ, "PYTHONPATH": str(REPO), "NO_MKDOCS_2_WARNING": "1"}
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=1800)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert _tree(REPO / "docs") == before, "the build wrote into docs/"
    return out


def _text(page: Path) -> str:
    return html.unescape(re.sub(r"<[^>]+>", "", page.read_text(encoding="utf-8")))


def test_the_models_page_renders_every_module_docstring(site):
    source = (REPO / "docs" / "reference" / "models.md").read_text(encoding="utf-8")
    modules = re.findall(r"^::: ([\w.]+)$", source, flags=re.M)
    assert len(modules) > 15
    page = (site / "reference" / "models.html").read_text(encoding="utf-8")
    text = _text(site / "reference" / "models.html")
    for module in modules:
        assert f'id="{module}"' in page, module
        origin = importlib.util.find_spec(module).origin
        summary = ast.get_docstring(ast.parse(Path(origin).read_text(encoding="utf-8"))).splitlines()[0]
        assert re.sub(r"`+", "", summary) in text, module


def test_the_generated_and_quoted_pages_are_in_the_site(site):
    scenario = _text(site / "reference" / "scenario.html")
    assert "Scenario file reference" in scenario and "gate_probability" in scenario
    assert "aidnav studies grafarend1979" in _text(site / "reference" / "cli.html")
    design = (REPO / "docs" / "design.md").read_text(encoding="utf-8")
    signs = design.split("[start:error-state-signs] -->", 1)[1].split("<!--", 1)[0]
    conventions = _text(site / "reference" / "conventions.html")
    assert re.sub(r"`", "", signs.split(". ", 1)[1].split(".", 1)[0]) in conventions  # the quoted design notes
    assert "C_ab maps b-coordinates to a-coordinates" in conventions


_PROBE = (
    "<script>window.addEventListener('load',function(){setTimeout(function(){"
    "var q=function(s){return Array.prototype.slice.call(document.querySelectorAll(s))};"
    "var r={errors:q('.MathJax_Error,.merror').map(function(e){return e.textContent}),"
    "math:q('.MathJax_Display,.MathJax').length,spans:q('.arithmatex').length,"
    "code:q('pre > code').map(function(c){return [c.scrollWidth,c.clientWidth]}),"
    "images:q('article img').map(function(m){return [m.getAttribute('src'),m.complete,m.naturalWidth,m.naturalHeight]})};"
    "var p=document.createElement('pre');p.id='probe';p.textContent=JSON.stringify(r);"
    "document.body.appendChild(p)},1000)});</script>"
)


def _probe(page: Path, tmp_path: Path) -> dict:
    probed = page.with_name(f"probe-{page.name}")
    probed.write_text(page.read_text(encoding="utf-8").replace("</body>", _PROBE + "</body>"), encoding="utf-8")
    proc = _chromium(probed.as_uri(), tmp_path / "chromium", "--dump-dom")
    probed.unlink()
    assert proc.returncode == 0, proc.stderr[-3000:]
    # MathJax probes web-font support with a font at about:blank, which a file:// page may not load
    console = [line for line in _console(proc.stderr) if "Access to font at 'about:blank'" not in line]
    assert not console, console
    m = re.search(r'<pre id="probe">(.*?)</pre>', proc.stdout, re.S)
    assert m, "the probe did not run"
    return json.loads(html.unescape(m.group(1)))


@needs_chromium
@pytest.mark.parametrize("page", ["reference/models.html", "reference/conventions.html", "studies/ekf-cruise.html"])
def test_chromium_typesets_the_maths_offline_and_wraps_the_code(site, page, tmp_path):
    result = _probe(site / page, tmp_path)
    assert result["errors"] == []
    assert result["math"] >= result["spans"]  # every span typeset (one element each, inline or display)
    assert result["code"], "no code block on the page"
    for scroll_w, client_w in result["code"]:
        assert scroll_w <= client_w, f"a code block {scroll_w} px wide in {client_w} px"


@needs_chromium
@pytest.mark.parametrize("page", sorted(p.stem for p in (REPO / "docs" / "studies").glob("*.md")))
def test_chromium_shows_every_figure_of_the_study_pages(site, page, tmp_path):
    source = (REPO / "docs" / "studies" / f"{page}.md").read_text(encoding="utf-8")
    linked = re.findall(r"!\[[^\]]*\]\((figures/[\w.-]+\.png)\)", source)
    assert linked, f"{page}: no figure"
    result = _probe(site / "studies" / f"{page}.html", tmp_path)
    shown = {src: (ok, w, h) for src, ok, w, h in result["images"]}
    assert set(shown) == set(linked)
    for src, (ok, w, h) in shown.items():
        assert ok and (w, h) == _png_size((site / "studies" / src).read_bytes()), src


def test_models_page_has_maths(site):
    assert (site / "reference" / "models.html").read_text(encoding="utf-8").count('class="arithmatex"') >= 5
