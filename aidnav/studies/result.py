"""What a study returns: its document and its figures, written to files only when asked."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from aidnav.io.results import write_atomic, write_json_atomic

__all__ = ["StudyResult"]


@dataclass(frozen=True, eq=False)
class StudyResult:
    """The result of a study (``study(cfg, ...) -> StudyResult``).

    Attributes
    ----------
    name : str
        The file stem of the study's document (``<name>.json``).
    document : Mapping
        What ``<name>.json`` holds (the study's figures, JSON-ready).
    figures : Mapping of str to callable
        File name (``*.png``) to a function drawing its :class:`matplotlib.figure.Figure`
        (drawn only when written).
    dpi : int
        Resolution of the written figures.
    """

    name: str
    document: Mapping
    figures: Mapping[str, Callable[[], object]] = field(default_factory=dict)
    dpi: int = 120

    def write(self, out_dir: str | Path) -> Path:
        """Write ``<name>.json`` and the figures into ``out_dir`` (created), each file atomically;
        returns the path of the document."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        path = out / f"{self.name}.json"
        write_json_atomic(path, self.document)
        for file_name, draw in self.figures.items():
            fig = draw()
            write_atomic(out / file_name, lambda fh, fig=fig: fig.savefig(fh, format="png", dpi=self.dpi))
        return path
