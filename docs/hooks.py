"""mkdocs hooks: the pages generated from the code, and offline maths.

* ``on_files`` adds ``reference/scenario.md`` and ``reference/cli.md``, written by
  :mod:`aidnav.docs_gen` from the scenario schema and the argument parser (a scenario key
  without a description fails the build), and the figures of the study pages,
  ``studies/figures/*.png``, drawn by :func:`aidnav.docs_gen.study_figures` from runs in a
  temporary folder, to the build; nothing is written into ``docs/``.
* ``on_post_build`` copies MathJax 2.7 into the built site, so its maths renders without a
  network. MathJax comes from the ``jupyter-server-mathjax`` wheel (pinned in the ``docs``
  extra); its files are located through the package metadata, without importing the package.
"""

from __future__ import annotations

import importlib.metadata
import shutil
import tempfile
from pathlib import Path

from mkdocs.structure.files import File

from aidnav import docs_gen

GENERATED_PAGES = {
    "reference/scenario.md": lambda: docs_gen.scenario_markdown(strict=True),
    "reference/cli.md": docs_gen.cli_markdown,
}
"""Pages built from the code: site path -> function returning the Markdown."""


def on_files(files, config, **kwargs):
    for uri, make in GENERATED_PAGES.items():
        files.append(File.generated(config, uri, content=make()))
    with tempfile.TemporaryDirectory(prefix="aidnav-docs-") as work:
        for name, png in docs_gen.study_figures(Path(work)).items():
            files.append(File.generated(config, f"studies/figures/{name}", content=png))
    return files


def _mathjax_dir() -> Path:
    files = importlib.metadata.files("jupyter-server-mathjax") or []
    entry = next(f for f in files if str(f).endswith("static/MathJax.js"))
    return Path(entry.locate()).parent


def on_post_build(config, **kwargs) -> None:
    shutil.copytree(_mathjax_dir(), Path(config["site_dir"]) / "mathjax", dirs_exist_ok=True)
