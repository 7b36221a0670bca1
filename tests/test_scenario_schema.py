"""The scenario schema is one table: docs/scenarios.md shows it verbatim, and the checks follow it."""

from __future__ import annotations

import math
import re

import pytest

from conftest import ROOT
from cosim.errors import ScenarioError
from cosim.scenario import SCHEMA, parse_scenario, schema_reference

DOC = (ROOT / "docs" / "scenarios.md").read_text()
BASE = "run: {stop_time: 0.1, step: 0.001}\nplants: [{name: mass, fmu: mass1d}]\n"


def test_the_reference_in_docs_is_the_generated_one():
    block = re.search(r"<!-- schema reference: begin -->\n(.*?)<!-- schema reference: end -->", DOC, re.S)
    assert block, "docs/scenarios.md lost its generated reference block"
    assert block.group(1) == schema_reference(), "regenerate it: python -c 'from cosim.scenario import " \
                                                 "schema_reference; print(schema_reference())'"


def test_every_key_of_the_yaml_example_is_in_the_table():
    example = re.search(r"```yaml\n(.*?)```", DOC, re.S).group(1)
    paths = {k.path for k in SCHEMA}
    section = ""
    for line in example.splitlines():
        m = re.match(r"^( *)(- )?(\w+):", line)
        if not m or len(m.group(1)) > 4:
            continue
        if not m.group(1):
            section = m.group(3)
            assert section in paths, section
        elif section != "stations":
            item = "[]" if section in ("plants", "controllers", "connections", "events") else ""
            assert f"{section}{item}.{m.group(3)}" in paths, line


def _set(path: str, value: str) -> list[str]:
    return [f"{path}={value}"]


def _problems(overrides: list[str], *, extra: str = "") -> str:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(BASE + extra, overrides=overrides)
    return info.value.message()


@pytest.mark.parametrize("key", [k for k in SCHEMA if k.type in ("seconds", "number", "integer")
                                 and not k.path.startswith(("connections", "events", "controllers", "metrics", "report"))],
                         ids=lambda k: k.path)
def test_every_numeric_key_refuses_what_is_outside_its_range(key):
    """The table's range is the check's: a value just outside each bound, inf and nan are refused."""
    assert key.low is not None and key.high is not None, f"{key.path}: give numbers a range"
    outside = [str(key.high * 1.5 + 1)] + ([] if key.type == "integer" else [".inf", ".nan"])
    outside.append(str(key.low - 1) if not key.low_open else str(key.low))
    for value in outside:
        text = _problems(_set(key.path, value))
        assert f"--set: {key.path}: must be" in text, (value, text)
    if key.type == "integer":
        assert "whole number" in _problems(_set(key.path, "1.5"))
    inside = (key.low + key.high) / 2 if key.type != "integer" else int(key.low) + 1
    if key.path not in ("run.stop_time", "run.step"):   # those two must also fit the step grid
        parse_scenario(BASE, overrides=_set(key.path, str(inside)))


def test_every_integer_key_has_a_high_bound_a_c_long_holds():
    # an integer field's value becomes a C long (a period, a count, a seed): the high bound is what
    # refuses one of hundreds of digits, so every integer key has one, within int64
    for key in SCHEMA:
        if key.type == "integer":
            assert key.high is not None and key.high <= 2 ** 63 - 1, key.path


@pytest.mark.parametrize("key", [k for k in SCHEMA if k.type == "choice"], ids=lambda k: k.path)
def test_every_choice_key_offers_its_choices(key):
    path = key.path.replace("controllers[]", "controllers.c").replace("metrics[]", "metrics[0]").replace(
        "connections[]", "connections[0]")
    text = _problems(_set(path, key.choices[0] + "x"), extra="controllers: [{name: c, type: x}]\n"
                     "metrics: [{name: m, kind: peak, signal: mass.x}]\n"
                     "connections: [{from: mass.x, to: c.y}]\n")
    assert f"unknown {key.leaf} '{key.choices[0]}x'" in text and f"did you mean '{key.choices[0]}'" in text


def test_the_defaults_are_the_table_s():
    scenario = parse_scenario(BASE)
    run = {k.leaf: k.default for k in SCHEMA if k.path.startswith("run.")}
    assert scenario.run.stop_ns == 100_000_000 and scenario.run.h_ns == 1_000_000
    assert (scenario.run.algorithm, scenario.run.mode, scenario.run.seed) == (run["algorithm"], run["mode"],
                                                                              run["seed"])
    assert (scenario.run.timeout_s, scenario.run.startup_timeout_s, scenario.run.spin_s,
            scenario.run.max_miss_share) == (run["timeout"], run["startup_timeout"], run["spin"],
                                             run["max_miss_share"])
    assert scenario.record.every == 1 and scenario.record.variables is None
    assert isinstance(scenario.run.seed, int) and all(math.isfinite(x) for x in (scenario.run.timeout_s,
                                                                                  scenario.run.spin_s))


def test_an_unknown_key_anywhere_is_offered_the_table_s_keys():
    text = _problems(_set("run.stop_tme", "1"))
    assert "unknown key 'stop_tme'" in text and "did you mean 'stop_time'" in text
    with pytest.raises(ScenarioError, match="unknown key 'perod'"):
        parse_scenario(BASE + "controllers: [{name: c, type: x, perod: 2}]\n")


def test_the_limits_in_docs_are_the_code_s():
    from cosim.scenario import MAX_DEPTH, MAX_FILE_BYTES, MAX_NODES, MAX_REPLAY_BYTES, MEMORY_BUDGET_BYTES

    limits = DOC.split("## Limits", 1)[1].split("\n## ", 1)[0]
    for text in (f"{MAX_FILE_BYTES // 2**20} MiB (`MAX_FILE_BYTES`)", f"{MAX_NODES:,} (`MAX_NODES`)".replace(",", " "),
                 f"{MAX_DEPTH} levels (`MAX_DEPTH`)", f"{MAX_REPLAY_BYTES // 2**20} MiB, a regular file",
                 f"{MEMORY_BUDGET_BYTES // 2**30} GiB (`MEMORY_BUDGET_BYTES`)"):
        assert text in limits, text
