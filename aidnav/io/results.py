"""The results bundle of a run: one folder, written atomically, file by file.

Layout::

    <out_dir>/
        config.json          the resolved scenario (presets expanded, defaults filled)
        arrays/<name>.npz    time series of estimator <name>, at the output rate
        summary.json         figures of every run; written last, so its presence means success
        FAILED.json          instead of summary.json when the run failed: the reason

Every file is written to a temporary file in the same folder, flushed to disk and renamed
over the target (:func:`os.replace`), so a reader never sees half a file and a failed
serialisation leaves the previous file (or none) in place.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import secrets
import traceback
from collections.abc import Callable, Mapping
from datetime import datetime, timezone
from pathlib import Path
from typing import IO, Any

import numpy as np

from aidnav.errors import ConfigError, DataError

__all__ = [
    "RUN_METRICS",
    "ResultsBundle",
    "validate_summary",
    "write_atomic",
    "write_json_atomic",
    "write_text_atomic",
    "write_npz_atomic",
]

RUN_METRICS = (
    "pos_rms_m",
    "pos_max_m",
    "pos_final_m",
    "hpos_rms_m",
    "hpos_max_m",
    "h_rms_m",
    "h_max_m",
    "wall_s",
)
"""Keys every entry of ``summary["runs"]`` carries (finite, >= 0); later issues add more."""

_ARRAY_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_FILE_STEM = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")


# --------------------------------------------------------------------------- atomic writes


def write_atomic(path: Path, write: Callable[[IO[bytes]], None]) -> None:
    """Write through ``write(fh)`` into a temporary sibling of ``path``, fsync, rename over ``path``."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(8)}.tmp")
    # O_EXCL: never write into a file someone else holds; mode 0o666 minus the umask, like open()
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    try:  # make the rename itself durable; not every platform can open a folder
        dir_fd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)



def write_text_atomic(path: Path, write: Callable[[IO[str]], None]) -> None:
    """:func:`write_atomic` for text: ``write(fh)`` gets a UTF-8 text handle with ``\\n`` line ends."""

    def write_bytes(fh: IO[bytes]) -> None:
        text = io.TextIOWrapper(fh, encoding="utf-8", newline="\n")
        write(text)
        text.flush()
        text.detach()

    write_atomic(path, write_bytes)

def _jsonable(obj: Any, key: str) -> Any:
    """Plain JSON value of ``obj`` (numpy scalars and arrays, tuples, paths converted).

    Raises
    ------
    DataError
        A non-finite number, a non-string key or an unsupported type, naming its key.
    """
    if isinstance(obj, Mapping):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise DataError(f"{key or '<root>'}: expected string keys, got {k!r}")
            out[k] = _jsonable(v, f"{key}.{k}" if key else k)
        return out
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist(), key)
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v, f"{key}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, np.generic):
        return _jsonable(obj.item(), key)
    if isinstance(obj, float):
        if not math.isfinite(obj):
            raise DataError(f"{key or '<root>'}: expected a finite number, got {obj!r}")
        return obj
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    if isinstance(obj, Path):
        return str(obj)
    raise DataError(f"{key or '<root>'}: expected a JSON value (number, string, bool, list, table), got {type(obj).__name__}")


def write_json_atomic(path: str | Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON, atomically.

    Parameters
    ----------
    path : str or Path
        Target file; its folder must exist.
    obj : object
        Tables, lists, str, int, finite float, bool, None; numpy scalars and arrays and
        tuples are converted.

    Raises
    ------
    DataError
        NaN or infinity (strict JSON has neither) or an unsupported value, naming its
        dotted key. Nothing is written then.
    """
    text = json.dumps(_jsonable(obj, ""), indent=2, allow_nan=False) + "\n"
    write_atomic(Path(path), lambda fh: fh.write(text.encode("utf-8")))


def write_npz_atomic(path: str | Path, **arrays: Any) -> None:
    """Write named numeric arrays into an ``.npz`` file, atomically.

    Parameters
    ----------
    path : str or Path
        Target file (conventionally ``*.npz``); its folder must exist.
    **arrays : array_like
        Numeric arrays, time first, keyed by identifiers carrying frame and unit
        (``t_s``, ``r_e_m``, ``dr_n_m``).

    Raises
    ------
    DataError
        A key that is not an identifier, a non-numeric array, or a non-finite value (naming
        the key and the first bad index). Nothing is written then.
    """
    clean = {}
    for key, value in arrays.items():
        if not _ARRAY_KEY.fullmatch(key):
            raise DataError(f"{key}: expected an identifier as array name, got {key!r}")
        a = np.asarray(value)
        if not (np.issubdtype(a.dtype, np.number) or a.dtype == np.bool_):
            raise DataError(f"{key}: expected a numeric array, got dtype {a.dtype}")
        if np.issubdtype(a.dtype, np.inexact) and not np.isfinite(a).all():
            first = np.unravel_index(int(np.argmin(np.isfinite(a).ravel())), a.shape)
            raise DataError(f"{key}: expected finite values, got {a[first].item()!r} at index {tuple(int(i) for i in first)}")
        clean[key] = a
    write_atomic(Path(path), lambda fh: np.savez(fh, allow_pickle=False, **clean))


# --------------------------------------------------------------------------- summary contract


def _check_number(value: Any, key: str, minimum: float | None = None) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise DataError(f"{key}: expected a finite number, got {value!r}")
    if minimum is not None and value < minimum:
        raise DataError(f"{key}: expected >= {minimum!r}, got {value!r}")


def validate_summary(summary: Mapping[str, Any]) -> None:
    """Check a summary against the ``summary.json`` contract; extra keys are allowed.

    The contract::

        {"scenario": str, "seed": int >= 0, "duration_s": float > 0,
         "runs": {"<estimator>": {"pos_rms_m", "pos_max_m", "pos_final_m", "hpos_rms_m",
                                  "hpos_max_m", "h_rms_m", "h_max_m", "wall_s"}}}

    with every run figure a finite number >= 0 (metres or seconds) and at least one run. A
    summary with ``"reference": "none"`` (recorded data scored against nothing) needs only
    ``wall_s`` of the run figures.

    Raises
    ------
    DataError
        The first violation, naming its dotted key (``summary.runs.<name>.pos_rms_m``).
    """
    if not isinstance(summary, Mapping):
        raise DataError(f"summary: expected a table, got {type(summary).__name__}")
    for key in ("scenario", "seed", "duration_s", "runs"):
        if key not in summary:
            raise DataError(f"summary.{key}: expected a value (required key), got nothing")
    if not isinstance(summary["scenario"], str) or not summary["scenario"]:
        raise DataError(f"summary.scenario: expected a non-empty string, got {summary['scenario']!r}")
    seed = summary["seed"]
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise DataError(f"summary.seed: expected an integer >= 0, got {seed!r}")
    _check_number(summary["duration_s"], "summary.duration_s")
    if summary["duration_s"] <= 0:
        raise DataError(f"summary.duration_s: expected > 0, got {summary['duration_s']!r}")
    unscored = summary.get("reference") == "none"  # recorded data without a reference: no errors
    runs = summary["runs"]
    if not isinstance(runs, Mapping) or not runs:
        raise DataError(f"summary.runs: expected a table of at least one run, got {runs!r}")
    for name, run in runs.items():
        where = f"summary.runs.{name}"
        if not isinstance(run, Mapping):
            raise DataError(f"{where}: expected a table, got {run!r}")
        for metric in RUN_METRICS:
            if metric not in run:
                if unscored and metric != "wall_s":
                    continue
                raise DataError(f"{where}.{metric}: expected a value (required key), got nothing")
            _check_number(run[metric], f"{where}.{metric}", minimum=0.0)


# --------------------------------------------------------------------------- the bundle


class ResultsBundle:
    """The results folder of one run.

    Creating the bundle creates the folder and removes a ``summary.json`` and ``FAILED.json``
    left by an earlier run into it, so that the folder's state always describes the latest
    run: ``summary.json`` present means it completed, ``FAILED.json`` that it failed. Other
    files are left alone (``arrays/`` of an estimator the new run does not have stays).

    Parameters
    ----------
    out_dir : str or Path
        Results folder; created with its parents if missing.

    Raises
    ------
    ConfigError
        ``out_dir`` exists but is not a folder, or cannot be created.
    """

    CONFIG = "config.json"
    SUMMARY = "summary.json"
    FAILED = "FAILED.json"
    ARRAYS = "arrays"

    def __init__(self, out_dir: str | Path):
        self.out_dir = Path(out_dir)
        try:
            (self.out_dir / self.ARRAYS).mkdir(parents=True, exist_ok=True)
            for stale in (self.SUMMARY, self.FAILED):
                (self.out_dir / stale).unlink(missing_ok=True)
        except OSError as exc:
            raise ConfigError(
                f"out_dir: expected a writable folder, got {str(self.out_dir)!r} ({exc.strerror})"
            ) from None

    @property
    def config_path(self) -> Path:
        return self.out_dir / self.CONFIG

    @property
    def summary_path(self) -> Path:
        return self.out_dir / self.SUMMARY

    @property
    def failed_path(self) -> Path:
        return self.out_dir / self.FAILED

    def arrays_path(self, name: str) -> Path:
        """Path of the arrays file of estimator ``name``."""
        if not _FILE_STEM.fullmatch(name):
            raise DataError(f"arrays name: expected letters, digits, '-' and '_', got {name!r}")
        return self.out_dir / self.ARRAYS / f"{name}.npz"

    def write_config(self, config: Mapping[str, Any]) -> Path:
        """Write the resolved configuration (``scenario_to_dict(cfg)``) as ``config.json``."""
        write_json_atomic(self.config_path, config)
        return self.config_path

    def write_arrays(self, name: str, **arrays: Any) -> Path:
        """Write the time series of estimator ``name`` as ``arrays/<name>.npz``."""
        path = self.arrays_path(name)
        write_npz_atomic(path, **arrays)
        return path

    def write_summary(self, summary: Mapping[str, Any]) -> Path:
        """Validate ``summary`` against the contract (:func:`validate_summary`) and write it."""
        validate_summary(summary)
        write_json_atomic(self.summary_path, summary)
        return self.summary_path

    def fail(self, exc: BaseException) -> Path:
        """Record a failed run in ``FAILED.json`` (error type, message, time, traceback).

        A ``summary.json`` already written by the failed run is removed.
        """
        self.summary_path.unlink(missing_ok=True)
        record = {
            "error": type(exc).__name__,
            "message": str(exc),
            "time_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "traceback": "".join(traceback.format_exception(exc)),
        }
        write_json_atomic(self.failed_path, record)
        return self.failed_path
