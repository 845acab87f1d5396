"""mkdocs hook: copy MathJax into the built site, so its maths renders without a network.

MathJax 2.7 comes from the ``jupyter-server-mathjax`` wheel (pinned in the ``docs`` extra);
its files are located through the package metadata, without importing the package.
"""

from __future__ import annotations

import importlib.metadata
import shutil
from pathlib import Path


def _mathjax_dir() -> Path:
    files = importlib.metadata.files("jupyter-server-mathjax") or []
    entry = next(f for f in files if str(f).endswith("static/MathJax.js"))
    return Path(entry.locate()).parent


def on_post_build(config, **kwargs) -> None:
    shutil.copytree(_mathjax_dir(), Path(config["site_dir"]) / "mathjax", dirs_exist_ok=True)
