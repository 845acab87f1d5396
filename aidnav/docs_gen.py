"""The two generated pages of the documentation site: the scenario file and the command line.

Both are built from the code they describe, so they cannot drift from it; the site's hook
(``docs/hooks.py``) adds them to the mkdocs build as ``reference/scenario.md`` and
``reference/cli.md`` (nothing is written into the source tree). The other reference pages
render the docstrings with mkdocstrings.

* :func:`scenario_markdown`: every table and key of a scenario file (type, default, bounds,
  description) from the pydantic models of :mod:`aidnav.io.schema` (root
  :class:`~aidnav.io.schema.ScenarioConfig`), and the sensor presets of
  ``aidnav/presets/<section>/*.toml``;
* :func:`cli_markdown`: every subcommand, argument and option of :func:`aidnav.cli.build_parser`.

Key descriptions are taken, in this order, from the field's ``Field(description=...)``, the
``Attributes`` (or ``Parameters``) section of the model's numpydoc docstring, a key list
``* ``key``: text`` in the docstring of the model or of its module, and finally the sentence
of those docstrings (or of the modules they reference with ``:mod:``) that names the key in
a code span. A key none of them describes is listed on stderr; with ``strict`` it is an error.
"""

from __future__ import annotations

import argparse
import ast
import importlib.util
import inspect
import json
import math
import re
import sys
import tomllib
import types
import typing
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from annotated_types import Ge, Gt, Le, Lt, MaxLen, MinLen
from pydantic import BaseModel

from aidnav.errors import ConfigError

# --------------------------------------------------------------------------- docstring text

_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`([^`]+)`")
_LITERAL = re.compile(r"``(.+?)``")
_TITLE_RULE = re.compile(r"^([-=~^\"'`#*+])\1{2,}\s*$")


def _code(text: str) -> str:
    """A Markdown code span holding ``text`` (doubled backticks if it holds one)."""
    return f"`` {text} ``" if "`" in text else f"`{text}`"


def _role_target(target: str) -> str:
    """Shown text of a Sphinx role target: ``~a.b.c`` -> ``c``, ``text <a.b>`` -> ``text``."""
    m = re.fullmatch(r"(.*?)\s*<[^>]+>", target)
    if m and m.group(1):
        return m.group(1)
    return target[1:].rsplit(".", 1)[-1] if target.startswith("~") else target


def inline_markdown(text: str) -> str:
    """Markdown of one docstring line for a table cell: literals and roles as code spans,
    ``<``, ``|``, ``[`` and backslashes escaped outside code (``[-90, 90] [deg]`` is no link)."""
    spans: list[str] = []

    def keep(code: str) -> str:
        spans.append(_code(code))
        return f"\x00{len(spans) - 1}\x00"

    text = _LITERAL.sub(lambda m: keep(m.group(1)), text)
    text = _ROLE.sub(lambda m: keep(_role_target(m.group(1))), text)
    text = re.sub(r"(?<![`\w])`([^`]+)`(?![`\w])", lambda m: keep(m.group(1)), text)  # interpreted text
    text = text.replace("\\", "\\\\").replace("<", "&lt;").replace("|", "\\|").replace("[", "\\[")
    return re.sub(r"\x00(\d+)\x00", lambda m: spans[int(m.group(1))], text)


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


def _block(lines: list[str], i: int, base: int) -> tuple[list[str], int]:
    """The lines from ``i`` indented deeper than ``base`` (blank lines inside kept), dedented; and the next index."""
    while i < len(lines) and not lines[i].strip():
        i += 1
    j = i
    while j < len(lines) and (not lines[j].strip() or _indent(lines[j]) > base):
        j += 1
    while j > i and not lines[j - 1].strip():
        j -= 1
    body = lines[i:j]
    cut = min((_indent(ln) for ln in body if ln.strip()), default=0)
    return [ln[cut:] for ln in body], j


def text_markdown(doc: str) -> str:
    """Markdown of a docstring's prose (no literal blocks or tables): :func:`inline_markdown` on
    every line, a ``>`` that starts a line kept as text."""
    lines = [inline_markdown(line) for line in inspect.cleandoc(doc).splitlines()]
    return "\n".join(re.sub(r"^(\s*)>", r"\1\\>", line) for line in lines).strip() + "\n"


# --------------------------------------------------------------------------- docstrings


def module_docstring(module: str) -> str:
    """Docstring of a module of the package, read from its source without importing it."""
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None:
        raise ConfigError(f"module: expected an importable module, got {module!r}")
    return ast.get_docstring(ast.parse(Path(spec.origin).read_text(encoding="utf-8"))) or ""


def _sections(doc: str) -> list[tuple[str, list[str]]]:
    """A docstring cut at its numpydoc section titles: ``[(title, lines), ...]``, the first title ``""``."""
    lines = inspect.cleandoc(doc).splitlines()
    out: list[tuple[str, list[str]]] = [("", [])]
    i = 0
    while i < len(lines):
        if i + 1 < len(lines) and lines[i].strip() and _TITLE_RULE.match(lines[i + 1]) and _indent(lines[i]) == 0:
            out.append((lines[i].strip(), []))
            i += 2
            continue
        out[-1][1].append(lines[i])
        i += 1
    return out


_ENTRY_SECTIONS = ("Attributes", "Parameters")


def entry_descriptions(doc: str) -> dict[str, str]:
    """Entries of the numpydoc ``Attributes``/``Parameters`` sections: ``name -> description``.

    ``a, b : type`` describes both names (the list of names may run over several lines ending
    in a comma); the description is the indented text below. Entries without text are left out.
    """
    out: dict[str, str] = {}
    for title, lines in _sections(doc):
        if title not in _ENTRY_SECTIONS:
            continue
        i = 0
        while i < len(lines):
            line = lines[i]
            if line.strip() and _indent(line) == 0:
                names = line.split(" : ", 1)[0].strip()
                while names.endswith(",") and i + 1 < len(lines) and lines[i + 1].strip() and _indent(lines[i + 1]) == 0:
                    i += 1  # the list of names runs on
                    names += " " + lines[i].split(" : ", 1)[0].strip()
                body, i = _block(lines, i + 1, 0)
                text = " ".join(b.strip() for b in body if b.strip())
                for name in re.split(r"\s*,\s*", names):
                    if text:
                        out[name] = text
                continue
            i += 1
    return out


def definitions(doc: str) -> dict[str, str]:
    """Definition-list items of a docstring (a line followed by indented text): ``term -> text``."""
    lines = inspect.cleandoc(doc).splitlines()
    out: dict[str, str] = {}
    for i, line in enumerate(lines[:-1]):
        if line.strip() and _indent(line) == 0 and lines[i + 1].strip() and _indent(lines[i + 1]) > 0:
            body, _ = _block(lines, i + 1, 0)
            out[line.strip()] = " ".join(b.strip() for b in body if b.strip())
    return out


def doc_without_entries(doc: str) -> str:
    """The docstring without its ``Attributes``/``Parameters`` sections (those become the key table)."""
    parts = []
    for title, lines in _sections(doc):
        if title in _ENTRY_SECTIONS:
            continue
        if title:
            parts += [title, "-" * len(title)]
        parts += lines
    return "\n".join(parts).strip()


_SENTENCE_END = re.compile(r"(?<!e\.g\.)(?<!i\.e\.)(?<!eq\.)(?<!cf\.)(?<=[.;])\s+(?=[A-Z`*])")
_KEY_ITEM = re.compile(r"^[*-]\s+((?:``\w+``(?:,\s*|\s*/\s*)?)+)\s*:\s+(.*)$")


def key_list_descriptions(doc: str) -> dict[str, str]:
    """Bullet items ``* ``key``: text`` (or ````a``, ``b``: text``) of a docstring: ``key -> text``."""
    out: dict[str, str] = {}
    lines = inspect.cleandoc(doc).splitlines()
    for i, line in enumerate(lines):
        m = _KEY_ITEM.match(line.strip())
        if not m or _indent(line) != 0:
            continue
        text = [m.group(2)]
        for follow in lines[i + 1 :]:
            if not follow.strip() or _indent(follow) == 0:
                break
            text.append(follow.strip())
        for key in re.findall(r"``(\w+)``", m.group(1)):
            out[key] = " ".join(text)
    return out


def _sentences(doc: str) -> list[str]:
    """Sentences of a docstring's prose (code blocks, tables and titles left out)."""
    prose: list[str] = []
    for para in re.split(r"\n\s*\n", inspect.cleandoc(doc)):
        if para.lstrip().startswith(("..", "```", "|")):
            continue
        lines = para.splitlines()
        body = [
            ln.strip()
            for k, ln in enumerate(lines)
            if not _TITLE_RULE.match(ln.strip()) and not (k + 1 < len(lines) and _TITLE_RULE.match(lines[k + 1].strip()))
        ]
        prose += _SENTENCE_END.split(" ".join(body))
    return prose


def mention(docs: Iterable[str], key: str) -> str | None:
    """The first sentence of ``docs`` that names ``key`` inside a code span, else None."""
    word = re.compile(rf"(?<![\w.<\"']){re.escape(key)}(?![\w>\"'])")
    for doc in docs:
        for sentence in _sentences(doc):
            if any(word.search(code) for code in _LITERAL.findall(sentence)):
                return sentence
    return None


# --------------------------------------------------------------------------- scenario schema


@dataclass(frozen=True)
class KeyDoc:
    """One key of a scenario table, as documented.

    Attributes
    ----------
    key : str
        TOML key.
    type : str
        Accepted TOML value(s), in words.
    default : str
        TOML literal of the default, ``required`` or ``unset`` (None).
    bounds : str
        Bounds declared on the field (``> 0``, ``<= 90``, ``length >= 1``); further checks
        made by validators are in the description.
    description : str
        Markdown; empty when the schema describes nothing.
    """

    key: str
    type: str
    default: str
    bounds: str
    description: str


@dataclass(frozen=True)
class Place:
    """Where a table sits in a scenario file.

    Attributes
    ----------
    path : str
        Dotted TOML path; ``<name>`` stands for a table of named tables, a ``[]`` suffix for
        an entry of a list. ``""`` is the root.
    kind : str or None
        The ``kind`` value that selects the model, for one flavour of a tagged table.
    tables_only : bool
        For a list entry: the list holds tables only (written ``[[path]]``).
    """

    path: str
    kind: str | None = None
    tables_only: bool = True

    @property
    def title(self) -> str:
        """Markdown heading text."""
        if not self.path:
            return "Scenario file (root)"
        if self.path.endswith("[]"):
            shown = f"`[[{self.path[:-2]}]]`" if self.tables_only else f"`{self.path[:-2]}` entry in table form"
        else:
            shown = f"`[{self.path}]`"
        return f'{shown} with `kind = "{self.kind}"`' if self.kind else shown

    @property
    def anchor(self) -> str:
        """Stable HTML id of the table's section."""
        text = f"{self.path} {self.kind}" if self.kind else self.path
        return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "root"

    def key(self, name: str) -> str:
        """Dotted name of a key of this table, for messages."""
        where = f"{self.path} (kind={self.kind})" if self.kind else self.path
        return f"{where}.{name}" if where else name


@dataclass(frozen=True)
class TableDoc:
    """One scenario table: where it sits, the model validating it, its text and its keys."""

    place: Place
    model: type[BaseModel]
    intro: str
    keys: tuple[KeyDoc, ...]


def _strip_annotated(tp):
    while typing.get_origin(tp) is typing.Annotated:
        tp = typing.get_args(tp)[0]
    return tp


def _union_args(tp) -> tuple | None:
    tp = _strip_annotated(tp)
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return typing.get_args(tp)
    return None


def _models_in(tp) -> list[type[BaseModel]]:
    """Models a type annotation can hold (directly, in a union, list, tuple or dict value)."""
    tp = _strip_annotated(tp)
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return [tp]
    args = typing.get_args(tp)
    if typing.get_origin(tp) is dict:
        args = args[1:]
    if typing.get_origin(tp) is typing.Literal:
        return []
    return [m for a in args for m in _models_in(a)]


def _toml(value) -> str:
    """TOML literal of a default value."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(float(value)) if isinstance(value, float) and math.isfinite(value) else repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items() if v is not None) + "}"
    if isinstance(value, BaseModel):  # {} when the default is the table of defaults
        defaults = type(value)().model_dump()
        return _toml({k: v for k, v in value.model_dump().items() if v != defaults.get(k)})
    raise ConfigError(f"default: expected a TOML value, got {value!r}")


def type_words(tp) -> str:
    """The accepted TOML values of an annotation, in words (``float``, ``"a" or "b"``, ``list of float``)."""
    tp = _strip_annotated(tp)
    union = _union_args(tp)
    if union is not None:
        parts = [type_words(a) for a in union if a is not type(None)]
        return " or ".join(dict.fromkeys(parts)) + (" (optional)" if type(None) in union else "")
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Literal:
        return " or ".join(_toml(a) for a in args)
    if origin in (list, tuple):
        if origin is tuple and args and args[-1] is not Ellipsis:
            inner = dict.fromkeys(type_words(a) for a in args)
            return f"[{', '.join(type_words(a) for a in args)}]" if len(inner) > 1 else f"list of {len(args)} {next(iter(inner))}"
        return f"list of {type_words(args[0])}" if args else "list"
    if origin is dict:
        return f"tables by name, each {type_words(args[1])}"
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return "table"
    return {float: "float", int: "integer", str: "string", bool: "boolean"}.get(tp, getattr(tp, "__name__", str(tp)))


_BOUND_WORDS = ((Gt, "gt", ">"), (Ge, "ge", ">="), (Lt, "lt", "<"), (Le, "le", "<="), (MinLen, "min_length", "length >="), (MaxLen, "max_length", "length <="))


def bound_words(metadata: Sequence) -> str:
    """Declared bounds of a field (pydantic ``annotated_types`` metadata) as ``> 0, <= 90``."""
    out = []
    for item in metadata:
        for cls, attr, word in _BOUND_WORDS:
            if isinstance(item, cls):
                out.append(f"{word} {getattr(item, attr):g}")
    return ", ".join(out)


def _referenced_modules(doc: str) -> list[str]:
    return re.findall(r":mod:`~?([\w.]+)`", doc)


def _describe(model: type[BaseModel], name: str, field, tables: dict[type[BaseModel], Place]) -> str:
    """Description of a field (see the module docstring for the order of the sources)."""
    subs = _models_in(field.annotation)
    links = ", ".join(f"[{tables[m].title}](#{tables[m].anchor})" for m in subs if m in tables)
    see = f" See {links}." if links else ""
    if field.description:
        return inline_markdown(field.description) + see
    chain = [c for c in model.__mro__ if issubclass(c, BaseModel) and c is not BaseModel]
    class_docs = [c.__doc__ or "" for c in chain]
    for doc in class_docs:
        entries = entry_descriptions(doc)
        if name in entries:
            return inline_markdown(entries[name]) + see
    module_doc = module_docstring(model.__module__)
    for doc in (*class_docs, module_doc):
        listed = key_list_descriptions(doc)
        if name in listed:
            return inline_markdown(listed[name]) + see
    if subs:
        summary = inspect.cleandoc(subs[0].__doc__ or "").split("\n\n")[0].replace("\n", " ") if len(subs) == 1 else ""
        return (inline_markdown(summary) + see).strip()
    annotation = _strip_annotated(field.annotation)
    if field.is_required() and typing.get_origin(annotation) is typing.Literal and len(typing.get_args(annotation)) == 1:
        return f"Selects this table's model: `{name} = {_toml(typing.get_args(annotation)[0])}`."
    own = tables[model].path
    scoped = [text for term, text in definitions(module_doc).items() if own and f"``[{own}]``" in term]
    referenced = [module_docstring(m) for d in class_docs for m in _referenced_modules(d) if importlib.util.find_spec(m)]
    parents = [module_docstring(m.__module__) for m in tables if any(model in _models_in(f.annotation) for f in m.model_fields.values())]
    sentence = mention((*scoped, *class_docs, module_doc, *referenced, *parents), name)
    return inline_markdown(sentence) if sentence else ""


def _child_path(parent: str, name: str, annotation) -> tuple[str, bool]:
    """TOML path of a field holding tables, and whether a list of it holds tables only."""
    tp = _strip_annotated(annotation)
    union = _union_args(tp)
    if union is not None and type(None) in union:
        tp = next(a for a in union if a is not type(None))
    origin = typing.get_origin(_strip_annotated(tp))
    base = f"{parent}.{name}" if parent else name
    if origin is dict:
        return f"{base}.<name>", True
    if origin is list:
        items = _union_args(typing.get_args(_strip_annotated(tp))[0]) or (typing.get_args(_strip_annotated(tp))[0],)
        return f"{base}[]", all(_models_in(a) for a in items)
    return base, True


def _collect(model: type[BaseModel], place: Place, tables: dict[type[BaseModel], Place]) -> None:
    """Assign a place to every model reachable from ``model`` (depth first, first place wins)."""
    if model in tables:
        return
    tables[model] = place
    for name, field in model.model_fields.items():
        subs = _models_in(field.annotation)
        child, tables_only = _child_path(place.path, name, field.annotation)
        for sub in subs:
            kind = sub.model_fields.get("kind")
            tagged = len(subs) > 1 and kind is not None and typing.get_origin(kind.annotation) is typing.Literal
            _collect(sub, Place(child, typing.get_args(kind.annotation)[0] if tagged else None, tables_only), tables)


def scenario_tables(root: type[BaseModel] | None = None) -> list[TableDoc]:
    """Every table of a scenario file with its keys, in reading order.

    Parameters
    ----------
    root : pydantic model class, optional
        Default :class:`aidnav.io.schema.ScenarioConfig`.
    """
    if root is None:
        from aidnav.io.schema import ScenarioConfig

        root = ScenarioConfig
    tables: dict[type[BaseModel], Place] = {}
    _collect(root, Place(""), tables)
    out = []
    for model, place in tables.items():
        keys = []
        for name, field in model.model_fields.items():
            if field.is_required():
                default = "required"
            elif field.default is None:
                default = "unset"
            else:
                default = _toml(field.get_default(call_default_factory=True))
            keys.append(KeyDoc(name, type_words(field.annotation), default, bound_words(field.metadata), _describe(model, name, field, tables)))
        out.append(TableDoc(place, model, text_markdown(doc_without_entries(model.__doc__ or "")), tuple(keys)))
    return out


def undocumented(tables: Iterable[TableDoc]) -> list[str]:
    """Dotted ``path.key`` of every key without a description."""
    return [t.place.key(k.key) for t in tables for k in t.keys if not k.description]


def preset_markdown(preset_dir: Path | None = None) -> str:
    """The sensor presets of ``preset_dir`` (default: the shipped ones), one table per section."""
    from aidnav.io.sensor_schema import PRESET_DIR

    preset_dir = Path(preset_dir or PRESET_DIR)
    out = []
    for section in sorted(p for p in preset_dir.iterdir() if p.is_dir()):
        files = sorted(section.glob("*.toml"))
        if not files:
            continue
        out += [f"### `sensors.{section.name}` presets", ""]
        out += ["| preset | keys |", "|---|---|"]
        for f in files:
            with f.open("rb") as fh:
                table = tomllib.load(fh)
            keys = ", ".join(f"`{k} = {_toml(v)}`" for k, v in table.items()) or "(all defaults)"
            out.append(f"| `{f.stem}` | {keys.replace('|', chr(92) + '|')} |")
        out.append("")
    return "\n".join(out)


_SCENARIO_INTRO = """\
# Scenario file reference

*Generated from the pydantic models of `aidnav.io.schema` when the site is built.*

A scenario is a TOML file validated by `aidnav.io.schema.ScenarioConfig`. Values are in the
units named by their keys (`_deg`, `_m`, `_s`, `_ug`, ...); unknown keys, wrong types and
values out of bounds are rejected with one line naming the key. A table that comes in several
flavours (trajectory segments, gravity anomalies, estimators) selects its model with `kind`.
Sensor sections may name a `preset` (listed [below](#sensor-presets)); any key of a scenario
can be overridden on the command line with `--set dotted.key=value`.
`scenarios/free-inertial.toml` is the commented example to start from.

Columns: **default** `required` means the key must be given, `unset` that it may be left out
(no value); **bounds** are the limits declared on the key; checks that involve several keys
are stated in the text of the table.
"""


def scenario_markdown(strict: bool = False, root: type[BaseModel] | None = None, preset_dir: Path | None = None) -> str:
    """The scenario reference page.

    Parameters
    ----------
    strict : bool
        Raise if a key has no description.
    root : pydantic model class, optional
        Root model (default :class:`aidnav.io.schema.ScenarioConfig`).
    preset_dir : Path, optional
        Preset folder (default the shipped ``aidnav/presets``).

    Raises
    ------
    ConfigError
        ``strict`` and a key without description (all such keys named).
    """
    tables = scenario_tables(root)
    missing = undocumented(tables)
    if missing and strict:
        raise ConfigError(f"schema: expected a description of every key, got none for {', '.join(missing)}")
    if missing:
        print(f"docs: warning: keys without a description: {', '.join(missing)}", file=sys.stderr)
    out = [_SCENARIO_INTRO, "## Tables", ""]
    out += [f"- [{t.place.title}](#{t.place.anchor})" for t in tables]
    for t in tables:
        out += ["", f"## {t.place.title} {{#{t.place.anchor}}}", "", f"Model: `{t.model.__module__}.{t.model.__qualname__}`", ""]
        out += [t.intro, "", "| key | type | default | bounds | description |", "|---|---|---|---|---|"]
        for k in t.keys:
            cells = (f"`{k.key}`", inline_markdown(k.type), _code(k.default), k.bounds, k.description.replace("\n", " "))
            out.append("| " + " | ".join(cells) + " |")
    out += ["", "## Sensor presets {#sensor-presets}", "", text_markdown(module_docstring("aidnav.io.sensor_schema")), ""]
    out.append(preset_markdown(preset_dir))
    return "\n".join(out).rstrip() + "\n"


# --------------------------------------------------------------------------- command line


def _subcommands(parser: argparse.ArgumentParser, prefix: str) -> list[tuple[str, argparse.ArgumentParser, str]]:
    """``(full name, parser, help)`` of every (nested) subcommand, in declaration order."""
    out = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help or "" for a in action._choices_actions}
            for name, sub in action.choices.items():
                full = f"{prefix} {name}"
                out.append((full, sub, helps.get(name, "")))
                out += _subcommands(sub, full)
    return out


def _argument_row(action: argparse.Action) -> str | None:
    if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
        return None
    name = ", ".join(f"`{o}`" for o in action.option_strings) or f"`{action.metavar or action.dest}`"
    if action.option_strings and action.nargs != 0:
        choices = "{" + ",".join(map(str, action.choices)) + "}" if action.choices else action.dest.upper()
        name += f" `{action.metavar or choices}`"
    if isinstance(action, argparse._VersionAction):
        default = ""
    elif not action.option_strings:
        default = "required"
    elif action.required:
        default = "required"
    elif isinstance(action, argparse._StoreTrueAction):
        default = "off"
    elif action.default in (None, []):
        default = ""
    else:
        default = _code(str(action.default))
    choices = ", ".join(_code(str(c)) for c in action.choices) if action.choices else ""
    repeat = " (repeatable)" if isinstance(action, argparse._AppendAction) and "repeatable" not in (action.help or "") else ""
    text = inline_markdown((action.help or "") + repeat)
    return f"| {name} | {default} | {choices} | {text} |"


def _parser_section(title: str, parser: argparse.ArgumentParser, summary: str, level: str) -> list[str]:
    out = [f"{level} `{title}`", ""]
    if summary:
        out += [inline_markdown(summary[0].upper() + summary[1:]) + ".", ""]
    out += ["```text", parser.format_usage().strip(), "```", ""]
    if parser.description:
        out += [inline_markdown(parser.description), ""]
    rows = [r for r in map(_argument_row, parser._actions) if r]
    if rows:
        out += ["| argument | default | choices | meaning |", "|---|---|---|---|", *rows, ""]
    return out


def cli_markdown(parser: argparse.ArgumentParser | None = None) -> str:
    """The command-line reference page: every subcommand with its usage, description and arguments.

    Parameters
    ----------
    parser : argparse.ArgumentParser, optional
        Default :func:`aidnav.cli.build_parser`.
    """
    if parser is None:
        from aidnav.cli import build_parser

        parser = build_parser()
    out = [
        "# Command-line reference",
        "",
        "*Generated from the argument parser of `aidnav.cli` when the site is built.*",
        "",
        module_docstring("aidnav.cli"),
        "",
    ]
    out += _parser_section(parser.prog, parser, "", "##")
    for full, sub, summary in _subcommands(parser, parser.prog):
        out += _parser_section(full, sub, summary, "###" if full.count(" ") > 1 else "##")
    return "\n".join(out).rstrip() + "\n"




# --------------------------------------------------------------------------- study figures

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
"""The shipped scenarios the study figures are drawn from."""
CRUISE_FIGURE_S = 300.0
"""Duration [s] of the cruise runs behind the figures (the studies fly 1 h)."""
GRADIOMETER_CLASS_SCALES = (1.0, 0.1, 0.0)
"""Gradiometer error scales of the figure's sweep (the study's default has five)."""
OUTAGE_FIGURE_LENGTHS_S = (15.0, 30.0)
"""Gap lengths [s] of the outages figure (the study adds 60 s)."""


def _pngs(folder: Path, names: Sequence[str], prefix: str = "") -> dict[str, bytes]:
    return {f"{prefix}{name}": (folder / name).read_bytes() for name in names}


def study_figures(work_dir: Path) -> dict[str, bytes]:
    """The figures of the study pages, drawn by the studies' and the report's own code.

    The 1979 report's nomographs are the full study; the pipeline figures come from shorter runs
    of the shipped scenarios (the pages say which): the cruise and gradiometer-class runs fly
    :data:`CRUISE_FIGURE_S`, the gradiometer sweep has :data:`GRADIOMETER_CLASS_SCALES`, the
    outages figure :data:`OUTAGE_FIGURE_LENGTHS_S`; the boundary-value run is the whole hour.

    Parameters
    ----------
    work_dir : Path
        Folder for the runs' bundles (created).

    Returns
    -------
    dict
        File name -> PNG bytes (``grafarend1979-sim1_sweeps.png``, ``ekf-cruise-position-all.png``, ...).
    """
    from aidnav.studies.gradiometer_class import gradiometer_class_study
    from aidnav.studies.outages import outages_study
    from aidnav.studies.grafarend1979 import run_studies, write_figures
    from aidnav.io.scenario import load_scenario
    from aidnav.pipeline import run_scenario
    from aidnav.report.plots import figure_png
    from aidnav.report.studies import outages_figure

    work_dir = Path(work_dir)
    out: dict[str, bytes] = {}
    report = work_dir / "grafarend1979"
    report.mkdir(parents=True, exist_ok=True)
    out.update({f"grafarend1979-{p.name}": p.read_bytes() for p in write_figures(run_studies(modern=False), report)})
    duration = [f"scenario.duration_s={CRUISE_FIGURE_S}"]
    run_scenario(load_scenario(SCENARIOS / "cruise-gradiometer.toml", duration), work_dir / "cruise")
    out.update(_pngs(work_dir / "cruise" / "figures", ["position-all.png", "vertical.png"], "ekf-cruise-"))
    run_scenario(load_scenario(SCENARIOS / "boundary-value.toml"), work_dir / "bv")
    out.update(_pngs(work_dir / "bv" / "figures", ["position-all.png", "gravity.png"], "boundary-value-"))
    gaps = outages_study(load_scenario(SCENARIOS / "real-drive.toml"), work_dir / "outages", OUTAGE_FIGURE_LENGTHS_S)
    out["outages.png"] = figure_png(outages_figure(gaps))
    cfg = load_scenario(SCENARIOS / "cruise-gradiometer.toml", duration)
    gradiometer_class_study(cfg, work_dir / "gradiometer-class", scales=GRADIOMETER_CLASS_SCALES, workers=2)
    out.update(_pngs(work_dir / "gradiometer-class", ["gradiometer_class.png"]))
    return out
