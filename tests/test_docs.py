"""Generated documentation pages: complete against the schema and the parser they are generated from.

The oracles walk the pydantic models and the argparse parser independently of the generator and
read the generated Markdown back (TOML literals parsed with tomllib); mkdocs is not needed.
"""

from __future__ import annotations

import argparse
import re
import tomllib
import typing
from pathlib import Path

import pytest
from annotated_types import Ge, Gt, Le, Lt
from pydantic import BaseModel, Field

from aidnav.cli import build_parser
from aidnav.docs_gen import cli_markdown, inline_markdown, scenario_markdown, text_markdown
from aidnav.errors import ConfigError
from aidnav.io.schema import ScenarioConfig
from aidnav.io.sensor_schema import PRESET_DIR

REPO = Path(__file__).resolve().parents[1]


def all_models(root: type[BaseModel]) -> list[type[BaseModel]]:
    """Every model reachable from ``root`` through field annotations (the test's own walk)."""
    seen: list[type[BaseModel]] = []

    def visit(tp):
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            if tp not in seen:
                seen.append(tp)
                for f in tp.model_fields.values():
                    visit(f.annotation)
            return
        for arg in typing.get_args(tp):
            visit(arg)

    visit(root)
    return seen


def sections_by_model(md: str) -> dict[str, str]:
    """The page cut at its ``Model: `module.Class``` lines: qualified name -> section text."""
    parts = re.split(r"^Model: `([\w.]+)`$", md, flags=re.M)
    return {parts[k]: parts[k + 1].split("\n## ", 1)[0] for k in range(1, len(parts), 2)}


def rows(section: str) -> dict[str, list[str]]:
    """Key rows of a section's table: key -> [type, default, bounds, description] (cells as written)."""
    out = {}
    for line in section.splitlines():
        m = re.match(r"^\| `(\w+)` \| (.*) \|$", line)
        if m:
            out[m.group(1)] = m.group(2).split(" | ", 3)
    return out


def plain(value):
    """A default as tomllib returns it: tuples as lists, recursively."""
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return value


@pytest.fixture(scope="module")
def scenario_md() -> str:
    return scenario_markdown()


def test_every_schema_key_appears_with_its_default_bounds_and_type(scenario_md):
    sections = sections_by_model(scenario_md)
    models = all_models(ScenarioConfig)
    assert len(models) > 20  # the walk reaches the nested tables, not just the root
    for model in models:
        section = sections[f"{model.__module__}.{model.__qualname__}"]
        table = rows(section)
        assert list(table) == list(model.model_fields), model.__name__
        for name, field in model.model_fields.items():
            type_cell, default_cell, bounds_cell, _ = table[name]
            assert type_cell.strip(), f"{model.__name__}.{name}: no type"
            m = re.fullmatch(r"`(.*)`", default_cell)
            assert m, f"{model.__name__}.{name}: default cell {default_cell!r}"
            shown = m.group(1)
            if field.is_required():
                assert shown == "required", name
            elif field.default is None:
                assert shown == "unset", name
            elif isinstance(field.default, BaseModel):
                assert field.default == type(field.default)() and shown == "{}", name
            else:
                assert tomllib.loads(f"v = {shown}")["v"] == plain(field.default), f"{model.__name__}.{name}: {shown}"
            for item in field.metadata:
                for cls, attr, word in ((Gt, "gt", ">"), (Ge, "ge", ">="), (Lt, "lt", "<"), (Le, "le", "<=")):
                    if isinstance(item, cls):
                        assert f"{word} {getattr(item, attr):g}" in bounds_cell, f"{model.__name__}.{name}"


def test_known_keys_read_as_the_scenario_files_write_them(scenario_md):
    sections = sections_by_model(scenario_md)
    turn = rows(sections["aidnav.io.schema.TurnSegment"])
    assert turn["transition_s"][1:3] == ["`5.0`", "> 0"]
    assert turn["bank_deg"][1:3] == ["`required`", "> 0, < 80"]
    assert "Bank angle of the steady turn" in turn["bank_deg"][3]
    ekf = rows(sections["aidnav.io.schema.EkfEstimator"])
    assert ekf["gate_probability"][1] == "`0.999`"
    assert ekf["kind"][1] == "`required`" and 'kind = "ekf"' in ekf["kind"][3]
    imu = rows(sections["aidnav.io.schema_imu.ImuConfig"])
    assert imu["gyro_arw_deg_per_sqrt_h"][0] == "float or list of 3 float"
    assert "angle random walk" in imu["gyro_arw_deg_per_sqrt_h"][3]  # from the module's key list
    baro = rows(sections["aidnav.io.schema_aiding.BaroConfig"])
    assert baro["enabled"][1] == "`false`" and baro["preset"][1] == '`"perfect"`'
    assert "noise_m" in baro["noise_m"][3]  # the sentence of the docstring that names the key


def test_every_preset_file_is_listed_with_its_keys(scenario_md):
    presets = scenario_md.split("## Sensor presets", 1)[1]
    files = sorted(PRESET_DIR.glob("*/*.toml"))
    assert files
    for f in files:
        section = presets.split(f"### `sensors.{f.parent.name}` presets", 1)[1].split("\n### ", 1)[0]
        line = next(ln for ln in section.splitlines() if ln.startswith(f"| `{f.stem}` |"))
        with f.open("rb") as fh:
            for key in tomllib.load(fh):
                assert f"`{key} = " in line, f"{f}: {key}"


class Tiny(BaseModel):
    """A root model for the generator's own tests.

    Attributes
    ----------
    a_m : float
        Documented in the Attributes section [m].
    """

    a_m: float = 1.0
    b_s: float = Field(2.0, gt=0.0, description="Documented by Field [s].")
    c_hz: float = 3.0
    d: int = 4


def test_strict_generation_fails_on_a_key_without_description(capsys):
    with pytest.raises(ConfigError, match=r"schema: expected a description of every key, got none for c_hz, d$"):
        scenario_markdown(strict=True, root=Tiny)
    md = scenario_markdown(root=Tiny)
    assert "docs: warning: keys without a description: c_hz, d" in capsys.readouterr().err
    table = rows(sections_by_model(md)[f"{__name__}.Tiny"])
    assert table["a_m"][3] == "Documented in the Attributes section \\[m]."
    assert table["b_s"][2:] == ["> 0", "Documented by Field \\[s]."]
    assert table["c_hz"][3] == "" and table["d"][1] == "`4`"


def cli_actions(parser: argparse.ArgumentParser, prog: str):
    """``(command, parser)`` of the root and every nested subcommand (the test's own walk)."""
    yield prog, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from cli_actions(sub, f"{prog} {name}")


def test_cli_reference_lists_every_subcommand_and_option():
    md = cli_markdown()
    commands = list(cli_actions(build_parser(), "aidnav"))
    assert {"aidnav run", "aidnav simulate", "aidnav studies grafarend1979", "aidnav montecarlo"} <= {c for c, _ in commands}
    for command, parser in commands:
        heading = re.search(rf"^#+ `{re.escape(command)}`$", md, flags=re.M)
        assert heading, command
        section = re.split(r"^#+ `", md[heading.end() :], maxsplit=1, flags=re.M)[0]
        assert parser.format_usage().strip() in section, command
        for action in parser._actions:
            if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            for option in action.option_strings or [action.metavar or action.dest]:
                assert f"| `{option}`" in section or f", `{option}`" in section, f"{command}: {option}"
            for choice in action.choices or ():
                assert f"`{choice}`" in section, f"{command}: {choice}"
    simulate = md.split("## `aidnav simulate`", 1)[1].split("\n## ", 1)[0]
    assert "| `--format` `{csv,hdf5}` | `csv` | `csv`, `hdf5` |" in simulate


def test_docstring_text_reads_as_markdown_and_stays_inside_a_table_cell():
    assert inline_markdown("``a|b`` and :func:`~aidnav.frames.ned_to_ecef`, x | y, <tag>") == (
        "`a|b` and `ned_to_ecef`, x \\| y, &lt;tag>"
    )
    assert inline_markdown("in [-90, 90] [deg]") == "in \\[-90, 90] \\[deg]"  # not a reference link
    assert text_markdown("""A speed
        > 0 and :mod:`aidnav.truth`.""") == "A speed\n\\> 0 and `aidnav.truth`.\n"  # no block quote


def test_the_own_data_page_examples_are_valid_tables():
    """Every TOML example of "Your own data" parses and validates as the [data] table it shows."""
    import re
    import tomllib

    from aidnav.io.schema_data import DataConfig

    page = (REPO / "docs" / "your-own-data.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```toml\n(.*?)```", page, flags=re.S)
    assert len(blocks) >= 8
    seen = set()
    for block in blocks:
        tables = tomllib.loads(block)["data"]
        for key, table in tables.items():
            field = DataConfig.model_fields[key].annotation
            model = next(a for a in getattr(field, "__args__", (field,)) if a is not type(None))
            model.model_validate(table)
            seen.add((key, table.get("format", table.get("source"))))
    assert {("imu", "imu-log"), ("fixes", "rtklib-pos"), ("fixes", "ubx"), ("fixes", "nmea"), ("initial", "attitude")} <= seen


def test_the_docs_speak_of_the_project_not_of_its_development():
    """No issue numbers or requests in the pages or the docstrings the site renders."""
    pattern = re.compile(r"\b(issues? #?\d+|asks for|as requested|the helper)\b", re.I)
    sources = [*(REPO / "docs").rglob("*.md"), REPO / "README.md", *(REPO / "aidnav").rglob("*.py")]
    found = [f"{p.relative_to(REPO)}: {m.group(0)}" for p in sources for m in pattern.finditer(p.read_text(encoding="utf-8"))]
    assert found == []
