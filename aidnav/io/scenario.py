"""Load a scenario file: TOML, ``--set`` overrides, sensor presets, validation, one-line errors.

The steps, in this order:

1. read the TOML file (:mod:`tomllib`);
2. apply ``dotted.key=value`` overrides to the raw tables. The value is read as a TOML value
   (``600``, ``false``, ``[1, 2]``, ``"text"``) and falls back to the bare text, so
   ``sensors.imu.preset=navigation-grade`` needs no quotes; a key path must exist in the file
   or be a key of the schema at that place, so a typo is an error, not a silent new key;
3. expand sensor presets (:func:`aidnav.io.sensor_schema.resolve_presets`), searching
   ``<scenario dir>/sensors`` first and the shipped ``aidnav/presets`` (package data) second;
4. validate against :class:`aidnav.io.schema.ScenarioConfig`.

Every failure raises :class:`aidnav.errors.ConfigError` with a single line
``<dotted.key>: expected <what>, got <value>``.
"""

from __future__ import annotations

import copy
import re
import tomllib
import types
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel, Field, ValidationError
from pydantic.fields import FieldInfo

from aidnav.errors import AidnavError, ConfigError
from aidnav.io.base import renamed_key
from aidnav.io.schema import ScenarioConfig, SimulationConfig, resolve_trajectory_file
from aidnav.io.schema_data import resolve_data_paths
from aidnav.io.sensor_schema import PRESET_DIR, resolve_presets

__all__ = [
    "ScenarioSource",
    "apply_overrides",
    "format_validation_error",
    "load_scenario",
    "scenario_from_dict",
    "scenario_to_dict",
    "vary",
]


# --------------------------------------------------------------------------- schema walking
# A "schema position" is a type annotation as pydantic stores it: a model class, dict[str, X],
# list[X], a (discriminated) union, possibly wrapped in Annotated[...].


def _strip(tp: Any) -> tuple[Any, str | None]:
    """Remove ``Annotated`` wrappers; return the bare type and its discriminator, if any."""
    discriminator = None
    while get_origin(tp) is Annotated:
        tp, *meta = get_args(tp)
        for m in meta:
            if isinstance(m, FieldInfo) and isinstance(m.discriminator, str):
                discriminator = m.discriminator
    return tp, discriminator


def _members(tp: Any) -> list[Any]:
    """Members of a union without ``None``; ``[tp]`` for a non-union."""
    if get_origin(tp) in (Union, types.UnionType):
        return [a for a in get_args(tp) if a is not type(None)]
    return [tp]


def _is_model(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _tag_map(tp: Any, discriminator: str) -> dict[Any, type[BaseModel]]:
    """Map each ``kind`` tag of a discriminated union to its model."""
    return {tag: m for m in _members(tp) for tag in get_args(m.model_fields[discriminator].annotation)}


def _field_type(model: type[BaseModel], name: str) -> Any:
    """Annotation of a model field, with a field-level discriminator folded back in."""
    info = model.model_fields[name]
    if isinstance(info.discriminator, str):
        return Annotated[info.annotation, Field(discriminator=info.discriminator)]
    return info.annotation


def _child(tp: Any, key: str | int) -> Any | None:
    """Schema position of entry ``key`` inside the concrete position ``tp``; None if there is none."""
    if _is_model(tp):
        return _field_type(tp, key) if isinstance(key, str) and key in tp.model_fields else None
    origin = get_origin(tp)
    if origin is dict and isinstance(key, str):
        return get_args(tp)[1]
    if origin is list and isinstance(key, int):
        return get_args(tp)[0]
    return None


def _concrete(tp: Any | None, raw: Any) -> Any | None:
    """Resolve a schema position to one type, choosing a union member by the raw table's ``kind``."""
    if tp is None:
        return None
    tp, discriminator = _strip(tp)
    if discriminator is not None:
        return _tag_map(tp, discriminator).get(raw.get(discriminator)) if isinstance(raw, dict) else None
    members = _members(tp)
    return members[0] if len(members) == 1 else tp


def _is_text(tp: Any | None) -> bool:
    """True if a position holds text only (``str``, a literal of strings, or an optional of those)."""
    if tp is None:
        return False
    base, discriminator = _strip(tp)
    if discriminator is not None:
        return False
    return all(
        m is str or (get_origin(m) is Literal and all(isinstance(a, str) for a in get_args(m))) for m in _members(base)
    )


def _keys_of(tp: Any | None) -> str:
    """``" (a, b, c)"`` listing the keys of a model position, or ``""``."""
    return f" ({', '.join(tp.model_fields)})" if _is_model(tp) else ""


def _join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


# --------------------------------------------------------------------------- overrides

_KEY_PART = re.compile(r"([A-Za-z0-9_-]+)((?:\[\d+\])*)")


def _parse_key(dotted: str) -> list[str | int]:
    """Split ``a.b[2].c`` into ``["a", "b", 2, "c"]``."""
    parts: list[str | int] = []
    for piece in dotted.split("."):
        m = _KEY_PART.fullmatch(piece)
        if m is None:
            raise ConfigError(f"--set: expected a dotted key such as scenario.duration_s, got {dotted!r}")
        parts.append(m.group(1))
        parts.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    return parts


def _parse_value(text: str, as_text: bool) -> Any:
    """Read an override value as TOML, falling back to the bare text.

    A position that holds text only keeps the bare text unless it is quoted, so
    ``scenario.name=2024`` stays a name rather than becoming a number.
    """
    if as_text and not text.lstrip().startswith(('"', "'")):
        return text
    try:
        parsed = tomllib.loads(f"v = {text}")
    except (tomllib.TOMLDecodeError, RecursionError):
        return text
    return parsed["v"] if set(parsed) == {"v"} else text


def parse_assignments(items: Iterable[str], option: str) -> dict[str, Any]:
    """``KEY=VALUE`` strings of a command-line ``option`` as a table, each value read as TOML
    (else kept as text).

    Raises
    ------
    ConfigError
        An item without ``=`` or with an empty key.
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"{option}: expected key=value, got {item!r}")
        out[key.strip()] = _parse_value(value, as_text=False)
    return out


def _apply_override(raw: dict, item: str) -> None:
    """Apply one ``dotted.key=value`` to ``raw`` in place."""
    key_text, sep, value_text = item.partition("=")
    if not sep:
        raise ConfigError(f"--set: expected key=value, got {item!r}")
    keys = _parse_key(key_text.strip())
    node: Any = raw
    tp: Any | None = ScenarioConfig
    path = ""
    discriminator = None  # key selecting the model of the current table, if that is a union
    for depth, key in enumerate(keys):
        child_tp = str if tp is None and key == discriminator else _child(tp, key)
        here = _join(path, key)
        exists = key in node if isinstance(node, dict) else 0 <= key < len(node)
        if not exists and child_tp is None:
            where = f"[{path}]" if path else "the scenario"
            hint = f" (set its {discriminator} first)" if tp is None and discriminator else renamed_key(key)
            raise ConfigError(f"{here}: expected a key of {where}{_keys_of(tp)}{hint}, got unknown key {key!r} (--set)")
        if depth == len(keys) - 1:
            if isinstance(node, list) and not exists:
                raise ConfigError(f"{here}: expected an index below {len(node)}, got {key!r} (--set)")
            node[key] = _parse_value(value_text.strip(), _is_text(child_tp))
            return
        if not exists:
            if isinstance(node, list):
                raise ConfigError(f"{here}: expected an index below {len(node)}, got {key!r} (--set)")
            node[key] = {}
        nxt = keys[depth + 1]
        if not isinstance(node[key], (dict, list)) or isinstance(node[key], dict) is isinstance(nxt, int):
            shape = "an array" if isinstance(nxt, int) else "a table"
            raise ConfigError(f"{here}: expected {shape} to set {nxt!r} in, got {_show(node[key])} (--set)")
        discriminator = _strip(child_tp)[1] if child_tp is not None else None
        node, tp, path = node[key], _concrete(child_tp, node[key]), here


def apply_overrides(raw: dict, overrides: Iterable[str]) -> dict:
    """Return a copy of the raw scenario tables with ``dotted.key=value`` overrides applied.

    Parameters
    ----------
    raw : dict
        Tables as read from TOML (not validated).
    overrides : iterable of str
        ``"scenario.duration_s=600"``, ``"sensors.imu.preset=navigation-grade"``,
        ``"trajectory.segments[0].duration_s=60"``; applied in order.

    Raises
    ------
    ConfigError
        Malformed item, or a key that is neither in ``raw`` nor in the schema at that place.
    """
    out = copy.deepcopy(raw)
    for item in overrides:
        _apply_override(out, item)
    return out


# --------------------------------------------------------------------------- validation errors

_EXPECTED = {
    "greater_than": "> {gt}",
    "greater_than_equal": ">= {ge}",
    "less_than": "< {lt}",
    "less_than_equal": "<= {le}",
    "finite_number": "a finite number",
    "float_type": "a number",
    "float_parsing": "a number",
    "int_type": "an integer",
    "int_parsing": "an integer",
    "int_from_float": "an integer",
    "bool_type": "true or false",
    "bool_parsing": "true or false",
    "string_type": "a string (in quotes)",
    "string_too_short": "a non-empty string",
    "literal_error": "one of {expected}",
    "model_type": "a table",
    "model_attributes_type": "a table",
    "dict_type": "a table",
    "list_type": "an array",
    "too_short": "at least {min_length} item(s)",
    "too_long": "at most {max_length} item(s)",
    "union_tag_invalid": "one of {expected_tags}",
    "union_tag_not_found": "a table with a kind key",
    "missing": "a value (required key)",
}


def _dotted_loc(loc: Sequence[str | int]) -> tuple[str, Any | None]:
    """Dotted key of a pydantic error location, and the schema position it ends at.

    pydantic inserts the tag of a discriminated union (and the member label of a plain union)
    into the location; walking the schema alongside tells those apart from real keys.
    """
    path, tp, items = "", ScenarioConfig, list(loc)
    while items:
        key = items.pop(0)
        path = _join(path, key)
        tp = _child(tp, key) if tp is not None else None
        if tp is None:
            continue
        base, discriminator = _strip(tp)
        if discriminator is not None and items and isinstance(items[0], str):
            tp = _tag_map(base, discriminator).get(items.pop(0))
        elif len(_members(base)) > 1 and items and isinstance(items[0], str):
            items.pop(0)  # label of the member of a plain union
            tp = None
        else:
            tp = _members(base)[0] if len(_members(base)) == 1 else base
    return path, tp


def _merge_key(path: str, key: str) -> str:
    """Full dotted key from the error location ``path`` and the key a validator named.

    A validator names its key relative to the model it validates (``segments[0].rate_mps``
    under ``trajectory``) or with a tail of the location (``gradiometer.theta_arcsec`` at
    ``sensors.gradiometer.theta_arcsec``); the overlap is counted once.
    """
    if not path:
        return key
    loc_parts, key_parts = path.split("."), key.split(".")
    for n in range(min(len(loc_parts), len(key_parts)), 0, -1):
        if loc_parts[-n:] == key_parts[:n]:
            return ".".join(loc_parts + key_parts[n:])
    return f"{path}{key}" if key.startswith("[") else f"{path}.{key}"


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _one_error(err: dict) -> str:
    loc = tuple(err["loc"])
    cause = err.get("ctx", {}).get("error")
    if isinstance(cause, AidnavError):  # raised by a validator: "<key, relative or tail of loc>: ..."
        key, sep, rest = str(cause).partition(": ")
        return f"{_merge_key(_dotted_loc(loc)[0], key)}{sep}{rest}" if sep else str(cause)
    if err["type"] == "extra_forbidden":
        parent, tp = _dotted_loc(loc[:-1])
        where = f"[{parent}]" if parent else "the scenario"
        return f"{_join(parent, loc[-1])}: expected a key of {where}{_keys_of(tp)}{renamed_key(loc[-1])}, got unknown key {loc[-1]!r}"
    path, _ = _dotted_loc(loc)
    if err["type"].startswith("union_tag"):
        path = _join(path, "kind")
        got = _show(err["input"].get("kind")) if err["type"] == "union_tag_invalid" else "no kind"
    elif err["type"] == "missing":
        got = "nothing"
    else:
        got = _show(err["input"])
    template = _EXPECTED.get(err["type"])
    if template is not None:
        expected = template.format(**err.get("ctx", {}))
    elif cause is not None:  # a plain ValueError of a validator
        expected = str(cause)
    else:
        expected = err["msg"][0].lower() + err["msg"][1:]
    return f"{path or 'scenario file'}: expected {expected}, got {got}"


def format_validation_error(exc: ValidationError) -> str:
    """One line ``<dotted.key>: expected <what>, got <value>`` per error, joined by ``"; "``."""
    lines = list(dict.fromkeys(_one_error(e) for e in exc.errors()))  # de-duplicate, keep order
    return "; ".join(lines)


# --------------------------------------------------------------------------- loading


def scenario_from_dict(raw: dict, preset_dirs: Sequence[Path] = (PRESET_DIR,), simulate: bool = False) -> ScenarioConfig:
    """Expand the sensor presets of raw scenario tables and validate them.

    Parameters
    ----------
    raw : dict
        Scenario tables (e.g. read from TOML and overridden); not modified.
    preset_dirs : sequence of Path
        Folders searched in order for ``<sensor>/<preset>.toml``.
    simulate : bool
        Validate for ``aidnav simulate`` (:class:`~aidnav.io.schema.SimulationConfig`): the
        ``[estimators]`` table is dropped unread.

    Raises
    ------
    ConfigError
        Unknown preset or invalid value, as one line.
    """
    return _build(ScenarioSource(copy.deepcopy(raw), (), None, tuple(preset_dirs), simulate))


def _validate(raw: dict, preset_dirs: Sequence[Path], simulate: bool) -> ScenarioConfig:
    """Expand the presets of raw tables and validate them (the last step of :func:`_build`)."""
    raw = dict(raw)
    if simulate:
        raw.pop("estimators", None)
    if isinstance(raw.get("sensors"), dict):
        try:
            raw["sensors"] = resolve_presets(raw["sensors"], preset_dirs)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"sensors: expected valid TOML in the preset files, got {exc}") from None
    try:
        return (SimulationConfig if simulate else ScenarioConfig).model_validate(raw)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc)) from None


def _read_toml(path: Path) -> dict:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"scenario file: expected an existing file, got {str(path)!r} (no such file)") from None
    except RecursionError:
        raise ConfigError(f"{path}: expected TOML of reasonably nested tables and arrays, got nesting too deep to parse") from None
    except OSError as exc:
        raise ConfigError(f"scenario file: expected a readable file, got {str(path)!r} ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: expected UTF-8 text, got an undecodable byte at offset {exc.start}") from None
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\s*\(at line (\d+), column (\d+)\)$", msg)
        where = f"{path}:{m.group(1)}:{m.group(2)}" if m else str(path)
        what = msg[: m.start()] if m else msg
        raise ConfigError(f"{where}: expected valid TOML, got a syntax error: {what}") from None


@dataclass(frozen=True)
class ScenarioSource:
    """How a configuration was made: its tables as read, the overrides applied to them in order,
    and its file (absolute), from whose folder relative paths and local presets are taken."""

    tables: Mapping[str, Any]
    overrides: tuple[str, ...] = ()
    path: Path | None = None
    preset_dirs: tuple[Path, ...] = (PRESET_DIR,)
    simulate: bool = False


def _resolve_map_files(raw: dict, folder: Path) -> dict:
    """The tables with every relative ``estimators.<name>.gradient_map.file`` taken from ``folder``."""
    for est in raw.get("estimators", {}).values() if isinstance(raw.get("estimators"), dict) else ():
        table = est.get("gradient_map") if isinstance(est, dict) else None
        if isinstance(table, dict) and isinstance(table.get("file"), str) and table["file"] and not Path(table["file"]).is_absolute():
            table["file"] = str(folder / table["file"])
    return raw


def _build(source: ScenarioSource) -> ScenarioConfig:
    raw = apply_overrides(source.tables, source.overrides)
    if source.path is not None:
        folder = source.path.parent
        raw = _resolve_map_files(resolve_trajectory_file(resolve_data_paths(raw, folder), folder), folder)
    cfg = _validate(raw, source.preset_dirs, source.simulate)
    cfg._source = source
    return cfg


def load_scenario(path: str | Path, overrides: Iterable[str] = (), simulate: bool = False) -> ScenarioConfig:
    """Read, override, expand and validate a scenario file.

    Parameters
    ----------
    path : str or Path
        The scenario TOML file.
    overrides : iterable of str
        ``dotted.key=value`` items (the ``--set`` options), applied before validation.
    simulate : bool
        For ``aidnav simulate``: ``[estimators]`` is dropped unread (see :func:`scenario_from_dict`).

    Returns
    -------
    ScenarioConfig
        The validated, frozen configuration (values in the units of their keys); it remembers
        how it was made, so that :func:`vary` can derive others from it.

    Raises
    ------
    ConfigError
        Missing or unreadable file, TOML syntax error (with line and column), unknown key,
        unknown preset or invalid value; always one line naming the key and the value.

    Notes
    -----
    The ``file`` of every ``[data.*]`` table, ``trajectory.file`` and the ``gradient_map.file``
    of an estimator are taken relative to the scenario file's folder.

    Examples
    --------
    >>> cfg = load_scenario("scenarios/free-inertial.toml", ["scenario.duration_s=60"])
    >>> cfg.scenario.duration_s
    60.0
    """
    tables, path = _read_toml(Path(path)), Path(path).resolve()
    return _build(ScenarioSource(tables, tuple(overrides), path, (path.parent / "sensors", PRESET_DIR), simulate))


def vary(cfg: ScenarioConfig, *overrides: str) -> ScenarioConfig:
    """The scenario ``cfg`` with more ``dotted.key=value`` overrides: the one way to vary a scenario.

    The overrides follow the ones ``cfg`` was made with (``--set`` or earlier :func:`vary`
    calls), on the tables as read, so a changed ``preset`` is expanded afresh and a relative
    path still resolves from the scenario's folder: the result equals the configuration loaded
    with all the overrides at once.

    Parameters
    ----------
    cfg : ScenarioConfig
        A configuration from :func:`load_scenario`, :func:`scenario_from_dict` or :func:`vary`;
        one validated directly from a dict varies its resolved tables (presets expanded).
    *overrides : str
        ``dotted.key=value`` items, read as ``--set`` reads them.

    Returns
    -------
    ScenarioConfig

    Raises
    ------
    ConfigError
        As :func:`load_scenario`, for the key or value at fault.

    Examples
    --------
    >>> cfg = load_scenario("scenarios/free-inertial.toml")
    >>> vary(cfg, "scenario.seed=7", "scenario.duration_s=60").scenario.seed
    7
    """
    source = cfg._source or ScenarioSource(scenario_to_dict(cfg), simulate=isinstance(cfg, SimulationConfig))
    return _build(replace(source, overrides=source.overrides + tuple(overrides)))


def scenario_to_dict(cfg: ScenarioConfig) -> dict:
    """The resolved configuration as plain JSON-ready tables (presets expanded, defaults filled).

    ``scenario_from_dict(scenario_to_dict(cfg)) == cfg``.
    """
    return cfg.model_dump(mode="json")
