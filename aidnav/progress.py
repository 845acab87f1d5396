"""Progress bars of the long stages, on stderr, drawn only on a terminal.

One function, :func:`progress`, wraps :class:`tqdm.tqdm`: a piped or redirected stderr (a
log file, a test, a batch job) gets nothing, so output stays clean; a terminal sees what is
running and how far it is. Bars of inner stages vanish when done (``leave=False``).
"""

from __future__ import annotations

import sys
from collections.abc import Iterable

from tqdm import tqdm

__all__ = ["progress"]


def progress(iterable: Iterable | None = None, desc: str = "", total: int | None = None, unit: str = "step") -> tqdm:
    """A progress bar over ``iterable`` (or updated by hand, ``total`` steps) on stderr.

    Silent unless stderr is a terminal.

    Examples
    --------
    >>> [k for k in progress(range(3), "demo")]
    [0, 1, 2]
    """
    return tqdm(iterable, desc=desc, total=total, unit=unit, file=sys.stderr, disable=not sys.stderr.isatty(), leave=False, dynamic_ncols=True)
