"""Checksums of every shipped scenario's results: a sha256 per output array and the summary figures.

Run from the repository root::

    .venv/bin/python bench/checksums.py                 # every scenarios/*.toml, in full
    .venv/bin/python bench/checksums.py scenarios/polar.toml

Each scenario is run in memory (:func:`aidnav.run`) as shipped, nothing shortened. Prints one
JSON object: per scenario, ``arrays`` (per bundle entry and array, the sha256 of its dtype,
shape and bytes) and ``summary`` (the summary's numbers, wall times left out since they vary
from run to run). Two commits give the same JSON exactly when they give the same results bit
for bit: a refactoring that preserves behaviour leaves it unchanged.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
from pathlib import Path

import numpy as np

import aidnav

UNTIMED = ("wall_s", "timings_s", "simulate_s")


def digest(a: np.ndarray) -> str:
    """The sha256 of an array's dtype, shape and bytes (C order)."""
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()


def figures(node):
    """The summary without its wall times; floats as their exact repr (NaN stays a string)."""
    if isinstance(node, dict):
        return {k: figures(v) for k, v in node.items() if k not in UNTIMED}
    if isinstance(node, (list, tuple)):
        return [figures(v) for v in node]
    if isinstance(node, float):
        return node if math.isfinite(node) else repr(node)
    return node


def checksums(path: Path) -> dict:
    """The checksums of one scenario file, run as shipped."""
    run = aidnav.run(path)
    arrays = {name: {key: digest(a) for key, a in sorted(entry.items())} for name, entry in sorted(run.arrays.items())}
    return {"arrays": arrays, "summary": figures(dict(run.summary))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", type=Path, help="scenario files (default: scenarios/*.toml)")
    args = parser.parse_args()
    paths = args.scenarios or sorted(Path("scenarios").glob("*.toml"))
    print(json.dumps({p.stem: checksums(p) for p in paths}, indent=1, sort_keys=True))


if __name__ == "__main__":
    main()
