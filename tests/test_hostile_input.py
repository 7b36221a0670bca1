"""Malformed scenarios and --set values: exit 2, one message with its place and fix, never a traceback.

Issue 12's classes (non-UTF-8 and binary files, alias bombs, huge or deeply nested files,
inf/nan/1e300 times, --set values that are not YAML and malformed --set paths, output
paths that cannot be written, delay buffers of terabytes, non-ASCII names, merge keys,
!!python tags, parameters the FMU refuses) and about a hundred more, as data. Each case is
a scenario (text or bytes) with --set overrides, the place the message must name (a
line of the file, ``--set``, or the file itself) and fragments of the message.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from cosim.cli import main
from cosim.scenario import MAX_DEPTH, MAX_FILE_BYTES, MAX_NODES
from test_scenario_errors import GOOD   # the one good scenario both files edit
# the lines of GOOD: 1 run, 3 plants[0], 5 its parameters, 7 controllers[0], 11 events[0], 13 connections[0]


def edit(old: str, new: str, text: str = GOOD) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def laughs(levels: int = 9, width: int = 10) -> str:
    """The billion laughs: each anchor repeats the one before `width` times (width ** levels values)."""
    rows = ["a0: &a0 lol"] + [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * width)}]" for i in range(1, levels + 1)]
    return GOOD + "\n".join(rows) + "\n"


#: (id, scenario text or bytes, --set overrides, place, fragments). place: a line of the
#: file (int), "--set", or "file" (the file's path, no line).
CASES = [
    # -- bytes that are not a YAML text
    ("latin1", GOOD.replace("# x", "").encode() + "# caf\xe9\n".encode("latin-1"), [], 14,
     ["not UTF-8 text", "0xe9", "offset"]),
    ("latin1_mid", edit("run:", "# d\xe9lai\nrun:").encode("latin-1"), [], 1, ["not UTF-8 text", "0xe9"]),
    ("binary", b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x00\x10", [], 1, ["not UTF-8", "binary"]),
    ("zip", b"PK\x03\x04\x14\x00\x00\x00\x08\x00\xa1\xb2", [], 1, ["not UTF-8"]),
    ("utf16", GOOD.encode("utf-16"), [], 1, ["not UTF-8", "0xff"]),
    ("nul_char", edit("    fmu: mass1d", "    fmu: mass\x001d"), [], 4, ["U+0000", "line 4"]),
    ("bell_char", edit("name: gain", "name: ga\x07in"), [], 7, ["U+0007"]),
    ("escape_char", GOOD + "description: \x1b[31mred\n", [], 14, ["U+001B"]),
    ("utf8_bom_is_fine_but_bad_key", "\ufeff" + edit("run:", "rn:"), [], 1, ["unknown key 'rn'"]),
    # -- size, nesting and aliases
    ("alias_bomb", laughs(), [], 19, ["more than 20 000 keys and values", "aliases"]),
    ("alias_bomb_in_set", GOOD, ["plants.mass.parameters.M=[" + ",".join(["x"] * 5) + "]"], "--set",
     ["takes one"]),
    ("too_large", GOOD + "#" + "x" * MAX_FILE_BYTES + "\n", [], "file", ["MiB", "at most 1 MiB"]),
    ("deep_flow", GOOD + "description: " + "[" * 10_000 + "]" * 10_000 + "\n", [], 14,
     [f"nested more than {MAX_DEPTH} deep"]),
    ("deep_flow_unclosed", GOOD + "description: " + "{a: " * 5000 + "\n", [], 14, [f"more than {MAX_DEPTH}"]),
    ("deep_block", GOOD + "".join(f"{'  ' * i}k{i}:\n" for i in range(40)) + "  " * 40 + "x: 1\n", [], 46,
     [f"nested more than {MAX_DEPTH} deep"]),
    ("many_values", GOOD + "description: [" + ",".join(["1"] * (MAX_NODES + 10)) + "]\n", [], 14,
     ["more than 20 000 keys and values"]),
    ("unknown_alias", edit("{M: 2.0}", "{M: *mass}"), [], 5, ["alias *mass names no anchor"]),
    ("recursive_alias", GOOD + "x: &a [1, *a]\n", [], 14, ["alias *a names no anchor"]),
    # -- tags
    ("python_object", edit("{M: 2.0}", "{M: !!python/object:os.system echo}"), [], 5,
     ["tag !!python/object:os.system is not allowed"]),
    ("python_name", GOOD + "description: !!python/name:os.system\n", [], 14, ["!!python/name:os.system"]),
    ("python_apply_map", edit("{M: 2.0}", "!!python/object/apply:os.system {args: [ls]}"), [], 5,
     ["!!python/object/apply:os.system"]),
    ("binary_tag", GOOD + "description: !!binary aGVsbG8=\n", [], 14, ["!!binary is not allowed"]),
    ("local_tag", edit("fmu: mass1d", "fmu: !include other.yaml"), [], 4, ["tag !include is not allowed"]),
    ("tag_on_list", edit("connections:\n", "connections: !!set\n"), [], 12, ["!!set is not allowed"]),
    ("bad_int_tag", edit("stop_time: 0.1", "stop_time: !!int abc"), [], 1, ["'abc' is not a valid !!int"]),
    ("bad_float_tag", edit("stop_time: 0.1", "stop_time: !!float [1]"), [], 1, ["!!float is not allowed"]),
    ("huge_int_literal", edit("{stop_time: 0.1, ", "{seed: " + "9" * 5000 + ", stop_time: 0.1, "), [], 1,
     ["is not a valid !!int"]),
    # -- YAML structure
    ("tab_indent", edit("    fmu: mass1d", "\tfmu: mass1d"), [], 4, ["invalid YAML", "tabs"]),
    ("unclosed_flow", edit("{M: 2.0}", "{M: 2.0"), [], 5, ["invalid YAML"]),
    ("two_documents", GOOD + "---\nrun: {}\n", [], 14, ["a second YAML document"]),
    ("duplicate_key", edit("{M: 2.0}", "{M: 2.0, M: 3.0}"), [], 5, ["duplicate key 'M'"]),
    ("complex_key", GOOD + "? [a, b]\n: 1\n", [], 14, ["a mapping key must be a name or number"]),
    ("flow_list_key", GOOD + "description: {[a]: 1}\n", [], 14, ["a mapping key must be"]),
    ("top_list", "- 1\n- 2\n", [], 1, ["a scenario is a mapping"]),
    ("top_scalar", "just text\n", [], 1, ["a scenario is a mapping"]),
    ("empty", "", [], 1, ["the scenario file is empty"]),
    ("duplicate_top_key", GOOD + "run: {stop_time: 1}\n", [], 14, ["duplicate key 'run'"]),
    ("merge_scalar", edit("{stop_time: 0.1, step: 0.001}", "{<<: 5, stop_time: 0.1}"), [], 1,
     ["a merge key << takes a mapping"]),
    # -- times: finite, in range, on the grid
    ("stop_inf", edit("stop_time: 0.1", "stop_time: .inf"), [], 1, ["run.stop_time", "finite", "inf"]),
    ("stop_neg_inf", edit("stop_time: 0.1", "stop_time: -.inf"), [], 1, ["finite"]),
    ("stop_nan", edit("stop_time: 0.1", "stop_time: .nan"), [], 1, ["finite", "nan"]),
    ("stop_1e300", edit("stop_time: 0.1", "stop_time: 1e300"), [], 1, ["at most 1000000 s", "1e+300"]),
    ("stop_1e400", edit("stop_time: 0.1", "stop_time: 1e400"), [], 1, ["finite"]),
    ("stop_zero", edit("stop_time: 0.1", "stop_time: 0"), [], 1, ["must be positive"]),
    ("stop_text", edit("stop_time: 0.1", "stop_time: soon"), [], 1, ["must be a number, got 'soon'"]),
    ("stop_bool", edit("stop_time: 0.1", "stop_time: yes"), [], 1, ["must be a number, got True"]),
    ("stop_date", edit("stop_time: 0.1", "stop_time: 2024-01-01"), [], 1, ["must be a number, got '2024-01-01'"]),
    ("stop_bad_date", edit("stop_time: 0.1", "stop_time: 2001-13-45"), [], 1, ["must be a number"]),
    ("stop_list", edit("stop_time: 0.1", "stop_time: [1]"), [], 1, ["must be a number"]),
    ("stop_off_grid", edit("stop_time: 0.1", "stop_time: 0.1005"), [], 1, ["not a whole number of steps"]),
    ("step_inf", edit("step: 0.001", "step: .inf"), [], 1, ["run.step", "finite"]),
    ("step_nan", edit("step: 0.001", "step: .nan"), [], 1, ["finite"]),
    ("step_negative", edit("step: 0.001", "step: -0.001"), [], 1, ["must be positive"]),
    ("step_tiny", edit("step: 0.001", "step: 1e-12"), [], 1, ["below 1 ns"]),
    ("step_1e300", edit("step: 0.001", "step: 1e300"), [], 1, ["at most 1000 s"]),
    ("timeout_nan", edit("step: 0.001", "step: 0.001, timeout: .nan"), [], 1, ["run.timeout", "finite"]),
    ("startup_inf", edit("step: 0.001", "step: 0.001, startup_timeout: .inf"), [], 1, ["finite"]),
    ("spin_inf", edit("step: 0.001", "step: 0.001, spin: .inf"), [], 1, ["run.spin", "finite"]),
    ("spin_huge", edit("step: 0.001", "step: 0.001, spin: 1e9"), [], 1, ["run.spin", "at most 60 s"]),
    ("miss_share_nan", edit("step: 0.001", "step: 0.001, max_miss_share: .nan"), [], 1, ["finite"]),
    ("miss_share_2", edit("step: 0.001", "step: 0.001, max_miss_share: 2"), [], 1, ["must be at most 1"]),
    ("event_at_inf", edit("at: 0.05", "at: .inf"), [], 11, ["events[0].at", "finite"]),
    ("event_at_nan", edit("at: 0.05", "at: .nan"), [], 11, ["finite"]),
    ("event_at_1e300", edit("at: 0.05", "at: 1e300"), [], 11, ["at most 1000000 s"]),
    ("event_at_negative", edit("at: 0.05", "at: -1"), [], 11, ["must be at least 0"]),
    ("event_after_stop", edit("at: 0.05", "at: 0.5"), [], 11, ["after run.stop_time"]),
    ("event_off_grid", edit("at: 0.05", "at: 0.0505"), [], 11, ["not on the step grid"]),
    ("event_value_inf", edit("F_ext: 1.0", "F_ext: .inf"), [], 11, ["must be a finite number"]),
    ("event_value_text", edit("F_ext: 1.0", "F_ext: push"), [], 11, ["mass.F_ext takes a number; 'push' is text"]),
    ("event_value_text_controller", edit("mass.F_ext: 1.0", "gain.u: push"), [], 11,
     ["is a controller input; 'push' is text"]),
    ("event_no_set", edit("{at: 0.05, set: {mass.F_ext: 1.0}}", "{at: 0.05}"), [], 11, ["needs set:"]),
    ("event_empty_set", edit("{mass.F_ext: 1.0}", "{}"), [], 11, ["set must map"]),
    ("event_no_at", edit("at: 0.05, ", ""), [], 11, ["needs at:"]),
    ("events_mapping", edit("events:\n  - {at", "events:\n  x: {at"), [], 10, ["events must be a list"]),
    # -- delays: finite, and buffers that fit the budget
    ("delay_inf", edit("to: gain.u}", "to: gain.u, delay: .inf}"), [], 13, ["connections[0].delay", "finite"]),
    ("delay_nan", edit("to: gain.u}", "to: gain.u, delay: .nan}"), [], 13, ["finite"]),
    ("delay_1e300", edit("to: gain.u}", "to: gain.u, delay: 1e300}"), [], 13, ["at most 1000000 s"]),
    ("delay_negative", edit("to: gain.u}", "to: gain.u, delay: -0.01}"), [], 13, ["must be at least 0"]),
    ("delay_text", edit("to: gain.u}", "to: gain.u, delay: 2ms}"), [], 13, ["must be a number, got '2ms'"]),
    ("delay_terabytes", edit("step: 0.001}", "step: 0.000001}").replace("to: gain.u}", "to: gain.u, delay: 100000}"),
     [], 13, ["buffer needs", "memory budget of 1 GiB", "mass.x -> gain.u"]),
    ("jitter_terabytes", edit("to: gain.u}", "to: gain.u, link: {delay: 0.01, jitter: 300000, "
                                             "distribution: normal}}"), [], 13, ["memory budget"]),
    ("link_delay_1e300", edit("to: gain.u}", "to: gain.u, link: {delay: 1e300}}"), [], 13,
     ["too large: more than 1000000 s"]),
    ("link_delay_inf", edit("to: gain.u}", "to: gain.u, link: {delay: .inf}}"), [], 13, ["not finite"]),
    ("link_jitter_nan", edit("to: gain.u}", "to: gain.u, link: {delay: 0.01, jitter: .nan}}"), [], 13,
     ["not finite"]),
    ("link_profile_inf", edit("to: gain.u}", "to: gain.u, link: {profile: [[0, .inf]]}}"), [], 13, ["not finite"]),
    ("link_unknown_field", edit("to: gain.u}", "to: gain.u, link: {dealy: 0.01}}"), [], 13,
     ["unknown link field"]),
    ("link_loss_percent", edit("to: gain.u}", "to: gain.u, link: {delay: 0.01, loss: 5}}"), [], 13,
     ["not a probability"]),
    ("link_list", edit("to: gain.u}", "to: gain.u, link: [1, 2]}"), [], 13, ["connections[0].link"]),
    ("replay_dev_zero", edit("to: gain.u}", "to: gain.u, link: {delay: 0.01, replay: /dev/zero}}"), [], 13,
     ["connections[0].link.replay", "'/dev/zero' is not a regular file"]),
    ("replay_directory", edit("to: gain.u}", "to: gain.u, link: {replay: /}}"), [], 13, ["not a regular file"]),
    ("replay_missing", edit("to: gain.u}", "to: gain.u, link: {replay: nowhere.csv}}"), [], 13, ["cannot read"]),
    ("delay_and_link", edit("to: gain.u}", "to: gain.u, delay: 0.01, link: {delay: 0.01}}"), [], 13,
     ["delay or link, not both"]),
    ("realtime_days", edit("{stop_time: 0.1, step: 0.001}", "{stop_time: 900000, step: 0.00001, mode: realtime}"),
     [], 1, ["per-step records", "memory budget"]),
    # -- names: one rule for every mode
    ("name_non_ascii", edit("name: mass", "name: mäss").replace("mass.", "mäss."), [], 3, ["'mäss' is not a name"]),
    ("name_digit_first", edit("name: gain", "name: 2gain"), [], 7, ["'2gain' is not a name"]),
    ("name_space", edit("name: gain", "name: my gain"), [], 7, ["'my gain' is not a name"]),
    ("name_slash", edit("name: gain", "name: a/b"), [], 7, ["not a name"]),
    ("name_number", edit("name: gain", "name: 5"), [], 7, ["5 is not a name"]),
    ("name_missing", edit("  - name: gain\n    type", "  - type"), [], 7, ["controllers[0] needs name:"]),
    ("name_duplicate", edit("name: gain", "name: mass"), [], 7, ["duplicate name 'mass'"]),
    ("station_non_ascii", GOOD + "stations: {stätion: [mass]}\n", [], 14, ["not an identifier"]),
    ("station_reserved", GOOD + "stations: {orchestrator: [mass]}\n", [], 14, ["reserved"]),
    ("station_unknown_member", GOOD + "stations: {a: [mas]}\n", [], 14, ["unknown instance 'mas'", "mass"]),
    ("station_member_list", GOOD + "stations: {a: [[mass]]}\n", [], 14, ["unknown instance [['mass']]"[:18]]),
    ("station_twice", GOOD + "stations: {a: [mass], b: [mass]}\n", [], 14, ["is in stations 'a' and 'b'"]),
    ("station_not_list", GOOD + "stations: {a: mass}\n", [], 14, ["must list plant and controller names"]),
    ("stations_list", GOOD + "stations: [mass]\n", [], 14, ["stations: must be a mapping"]),
    # -- types of the other keys
    ("seed_negative", edit("step: 0.001", "step: 0.001, seed: -1"), [], 1, ["run.seed", "at least 0"]),
    ("seed_float", edit("step: 0.001", "step: 0.001, seed: 1.5"), [], 1, ["must be a whole number, got 1.5"]),
    ("seed_bool", edit("step: 0.001", "step: 0.001, seed: true"), [], 1, ["whole number, got True"]),
    ("seed_huge", edit("step: 0.001", "step: 0.001, seed: 100000000000000000000000"), [], 1, ["at most"]),
    ("period_zero", edit("    parameters: {k", "    period: 0\n    parameters: {k"), [], 9, ["at least 1"]),
    ("period_text", edit("    parameters: {k", "    period: '2'\n    parameters: {k"), [], 9,
     ["whole number of macro steps, got '2'"]),
    ("period_float", edit("    parameters: {k", "    period: 2.0\n    parameters: {k"), [], 9, ["whole number"]),
    ("period_1e300", edit("    parameters: {k", "    period: 1e300\n    parameters: {k"), [], 9, ["whole number"]),
    ("process_unknown", edit("    parameters: {k", "    process: remote\n    parameters: {k"), [], 9,
     ["unknown process 'remote'", "inline, separate"]),
    ("algorithm_list", edit("step: 0.001", "step: 0.001, algorithm: [jacobi]"), [], 1, ["unknown algorithm"]),
    ("mode_typo", edit("step: 0.001", "step: 0.001, mode: lockstpe"), [], 1, ["unknown mode", "lockstep"]),
    ("order_unknown", edit("step: 0.001", "step: 0.001, order: [mas]"), [], 1, ["unknown plant 'mas'"]),
    ("order_numbers", edit("step: 0.001", "step: 0.001, order: [1, 2]"), [], 1, ["list of plant names"]),
    ("order_mapping", edit("step: 0.001", "step: 0.001, order: {a: 1}"), [], 1, ["must be a list"]),
    ("run_list", edit("run: {stop_time: 0.1, step: 0.001}", "run: [1, 2]"), [], 1, ["run must be a mapping"]),
    ("run_text", edit("run: {stop_time: 0.1, step: 0.001}", "run: fast"), [], 1, ["run must be a mapping"]),
    ("plants_mapping", edit("plants:\n  - name: mass\n    fmu: mass1d\n    parameters: {M: 2.0}\n",
                            "plants: {mass: mass1d}\n"), [], 2,
     ["plants must be a list"]),
    ("plant_text", edit("plants:\n", "plants:\n  - mass1d\n"), [], 3, ["plants[0] must be a mapping"]),
    ("plant_no_fmu", edit("    fmu: mass1d\n", ""), [], 3, ["plants[0] needs fmu:"]),
    ("plant_fmu_null", edit("fmu: mass1d", "fmu: ~"), [], 4, ["needs fmu:"]),
    ("plant_fmu_list", edit("fmu: mass1d", "fmu: [mass1d]"), [], 4, ["must be text"]),
    ("plant_params_list", edit("{M: 2.0}", "[M, 2.0]"), [], 5, ["must be a mapping"]),
    ("plant_build_text", edit("    fmu: mass1d", "    fmu: mass1d\n    build: fast"), [], 5, ["must be a mapping"]),
    ("no_plants", "run: {stop_time: 1}\n", [], 1, ["at least one plant"]),
    ("connection_text", edit("  - {from: mass.x, to: gain.u}", "  - mass.x -> gain.u"), [], 13,
     ["connections[0] must be a mapping"]),
    ("connection_no_dot", edit("from: mass.x", "from: mass"), [], 13, ["must be 'instance.port'"]),
    ("connection_number", edit("from: mass.x", "from: 5"), [], 13, ["must be 'instance.port', got 5"]),
    ("connection_unknown_key", edit("to: gain.u}", "to: gain.u, dely: 1}"), [], 13, ["unknown key 'dely'",
                                                                                     "delay"]),
    ("connections_mapping", edit("connections:\n  - {", "connections:\n  a: {"), [], 12, ["must be a list"]),
    ("limit_text", edit("step: 0.001", "step: 0.001, limits: {mass.x: big}"), [], 1, ["limit 'big'"]),
    ("limit_reversed", edit("step: 0.001", "step: 0.001, limits: {mass.x: [1, -1]}"), [], 1, ["[low, high]"]),
    ("limit_nan", edit("step: 0.001", "step: 0.001, limits: {mass.x: [.nan, 1]}"), [], 1, ["[low, high]"]),
    ("limit_unknown_port", edit("step: 0.001", "step: 0.001, limits: {mass.q: 1}"), [], 1,
     ["run.limits.mass.q: 'mass' has no output 'q'"]),
    ("limit_unknown_port_in_set", GOOD, ["run.limits={mass.q: 1}"], "--set",
     ["run.limits.mass.q: 'mass' has no output 'q'"]),
    ("limits_list", edit("step: 0.001", "step: 0.001, limits: [mass.x]"), [], 1, ["run.limits: must be a mapping"]),
    ("record_every_zero", GOOD + "record: {every: 0}\n", [], 14, ["record.every", "at least 1"]),
    ("record_every_text", GOOD + "record: {every: often}\n", [], 14, ["whole number of steps"]),
    ("record_vars_number", GOOD + "record: {variables: 5}\n", [], 14, ["'all' or a list"]),
    ("record_var_number", GOOD + "record: {variables: [5]}\n", [], 14, ["must be 'instance.port'"]),
    ("record_path_list", GOOD + "record: {path: [a]}\n", [], 14, ["record.path: must be text"]),
    ("record_list", GOOD + "record: [a]\n", [], 14, ["record must be a mapping"]),
    ("description_mapping", GOOD + "description: {a: 1}\n", [], 14, ["must be text"]),
    # -- --set: malformed paths and values
    ("set_no_equals", GOOD, ["run.stop_time"], "--set", ["is not PATH=VALUE"]),
    ("set_empty_path", GOOD, ["=1"], "--set", ["is not PATH=VALUE"]),
    ("set_double_dot", GOOD, ["run..stop_time=2"], "--set", ["'run..stop_time' is not a path"]),
    ("set_leading_dot", GOOD, [".run.stop_time=2"], "--set", ["is not a path"]),
    ("set_trailing_dot", GOOD, ["run.=2"], "--set", ["is not a path"]),
    ("set_name_in_brackets", GOOD, ["plants[mass].parameters.M=3"], "--set", ["'plants[mass].parameters.M' is not"]),
    ("set_unbalanced_open", GOOD, ["connections[0.delay=0.1"], "--set", ["is not a path"]),
    ("set_unbalanced_close", GOOD, ["connections0].delay=0.1"], "--set", ["is not a path"]),
    ("set_empty_brackets", GOOD, ["connections[].delay=0.1"], "--set", ["is not a path"]),
    ("set_index_out_of_range", GOOD, ["plants[99].fmu=x"], "--set", ["index 99 out of range", "0 to 0"]),
    ("set_unknown_item", GOOD, ["controllers.gian.period=2"], "--set", ["no item named 'gian'", "gain"]),
    ("set_into_scalar", GOOD, ["run.stop_time.x=1"], "--set", ["run.stop_time is not a mapping"]),
    ("set_unknown_key", GOOD, ["run.stop_tim=2"], "--set", ["unknown key 'stop_tim'", "stop_time"]),
    ("set_value_unclosed_list", GOOD, ["run.stop_time=[1,"], "--set", ["not valid YAML", "quote"]),
    ("set_value_unclosed_map", GOOD, ["plants.mass.parameters={M: 2"], "--set", ["not valid YAML"]),
    ("set_value_colon", GOOD, ["plants.mass.fmu=a: b: c"], "--set", ["not valid YAML"]),
    ("set_value_tab", GOOD, ["plants.mass.fmu=\t- x\n\t- y"], "--set", ["not valid YAML"]),
    ("set_value_two_docs", GOOD, ["run.stop_time=1\n---\n2"], "--set", ["a second YAML document"]),
    ("set_value_tag", GOOD, ["plants.mass.parameters.M=!!python/object:os.system x"], "--set",
     ["!!python/object:os.system is not allowed"]),
    ("set_value_nul", GOOD, ["run.stop_time=1\x00"], "--set", ["U+0000"]),
    ("set_value_inf", GOOD, ["run.stop_time=.inf"], "--set", ["run.stop_time", "finite"]),
    ("set_value_1e300", GOOD, ["connections[0].delay=1e300"], "--set", ["at most 1000000 s"]),
    ("set_value_text", GOOD, ["run.stop_time=abc"], "--set", ["must be a number, got 'abc'"]),
    ("set_name_non_ascii", GOOD, ["plants.mass.name=mäss"], "--set", ["'mäss' is not a name"]),
    ("set_run_scalar", GOOD, ["run=5"], "--set", ["run must be a mapping"]),
    ("set_plants_scalar", GOOD, ["plants=5"], "--set", ["plants must be a list"]),
    ("set_path_nul_escape", GOOD, ['record.path="a\\0b"'], "--set", ["holds the control character U+0000"]),
    ("fmu_nul_escape", edit("fmu: mass1d", 'fmu: "mass\\x001d"'), [], 4, ["U+0000"]),
    # found by a --set fuzz: a YAML integer of hundreds of digits overflowed a float (OverflowError), a
    # path of 300 characters made the system's stat fail (OSError: File name too long)
    ("set_int_400_digits_time", GOOD, ["run.stop_time=" + "9" * 400], "--set",
     ["must be a finite number, got 999999999999999999999999... (400 characters)"]),
    ("set_int_30_digits_time", GOOD, ["run.stop_time=" + "9" * 30], "--set", ["must be at most 1000000 s"]),
    ("set_int_400_digits_seed", GOOD, ["run.seed=" + "9" * 400], "--set",
     ["must be at most 9223372036854775807, got 999999999999999999999999... (400 characters)"]),
    ("set_int_400_digits_period", GOOD, ["controllers[0].period=" + "9" * 400], "--set",
     ["must be at most 2147483647, got 999999999999999999999999... (400 characters)"]),
    ("set_fmu_name_too_long", GOOD, ["plants[0].fmu=" + "a" * 300], "--set",
     ["plants[0].fmu: cannot read the FMU", "File name too long", "a file or folder name has at most 255 bytes"]),
    ("set_trace_name_too_long", GOOD, ["record.path=" + "a" * 300 + ".mcap"], "--set",
     ["record.path: cannot write the trace", "(305 characters): File name too long"]),
    ("set_alias_bomb", GOOD, ["description={" + laughs()[len(GOOD):].strip().replace("\n", ", ") + "}"], "--set",
     ["more than 20 000 keys and values"]),
]


def _write(tmp_path, content) -> str:
    path = tmp_path / "s.yaml"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    return str(path)


def _place(path: str, place) -> str:
    return "--set" if place == "--set" else path if place == "file" else f"{path}:{place}"


@pytest.mark.parametrize("content, sets, place, fragments", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_a_malformed_input_is_one_message_with_its_place(tmp_path, capsys, content, sets, place, fragments):
    path = _write(tmp_path, content)
    args = ["check", path] + [a for s in sets for a in ("--set", s)]
    t0 = time.perf_counter()
    code = main(args)
    elapsed = time.perf_counter() - t0
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    assert f"error: {_place(path, place)}" in err, err
    for fragment in fragments:
        assert fragment in err, f"{fragment!r} not in {err!r}"
    assert "fix:" in err
    assert elapsed < 5.0, f"{elapsed:.2f} s"


@pytest.mark.parametrize("command", [
    ["trace", "info", "{long}.mcap"], ["trace", "diff", "{long}.mcap", "{long}.mcap"], ["trace", "recover", "{long}.mcap"],
    ["trace", "export", "{long}.mcap", "--csv", "{tmp}"], ["fmu", "info", "{long}.fmu"], ["plot", "{long}.csv", "--x", "a",
    "--y", "b"], ["run", "{good}", "--out", "{long}.mcap"],
])
def test_a_path_the_system_refuses_is_one_message_in_every_command(tmp_path, capsys, command):
    # found: a name longer than 255 bytes raised OSError (File name too long) out of pathlib's stat
    # in every command that takes a file: a traceback, exit 1. Now one message naming the path (cut),
    # what the system said and the fix, exit 2
    good = tmp_path / "s.yaml"
    good.write_text(GOOD)
    args = [a.format(long=str(tmp_path / ("a" * 300)), tmp=str(tmp_path), good=str(good)) for a in command]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "File name too long" in err and "characters)" in err, err
    assert "fix: give a shorter path: a file or folder name has at most 255 bytes" in err


def test_the_corpus_is_large():
    assert len(CASES) >= 100
    assert len({c[0] for c in CASES}) == len(CASES)


TWO_PLANTS = edit("    parameters: {M: 2.0}\n", """\
    parameters: &defaults {M: 2.0, c: 0.5}
  - name: mass2
    fmu: mass1d
    parameters: {<<: *defaults, M: 3.0}
""")


def test_a_merge_key_is_supported_and_explicit_keys_win(tmp_path):
    from cosim.scenario import load_scenario

    path = _write(tmp_path, TWO_PLANTS)
    scenario = load_scenario(path)
    assert scenario.plants[1].params() == {"M": 3.0, "c": 0.5}
    assert scenario.where("plants", 1, "parameters", "c") == f"{path}:5: plants[1].parameters.c"  # the anchor's
    assert scenario.where("plants", 1, "parameters", "M") == f"{path}:8: plants[1].parameters.M"


def test_an_alias_is_a_copy_that_set_changes_alone(tmp_path):
    from cosim.scenario import load_scenario

    text = TWO_PLANTS.replace("{<<: *defaults, M: 3.0}", "*defaults")
    path = _write(tmp_path, text)
    scenario = load_scenario(path, overrides=["plants.mass.parameters.M=5"])
    assert scenario.plants[0].params() == {"M": 5, "c": 0.5}
    assert scenario.plants[1].params() == {"M": 2.0, "c": 0.5}
    assert scenario.where("plants", 1, "parameters", "M") == f"{path}:5: plants[1].parameters.M"


def test_a_replay_file_too_large_to_read_quickly_is_refused_unread(tmp_path, capsys):
    from cosim.scenario import MAX_REPLAY_BYTES

    with open(tmp_path / "huge.csv", "wb") as f:
        f.truncate(MAX_REPLAY_BYTES + 1)        # sparse: nothing to write, and reading it would take long
    path = _write(tmp_path, edit("to: gain.u}", "to: gain.u, link: {replay: huge.csv}}"))
    t0 = time.perf_counter()
    assert main(["check", path]) == 2
    err = capsys.readouterr().err
    assert f"error: {path}:13: connections[0].link.replay: replay 'huge.csv' is 8.0 MiB" in err, err
    assert time.perf_counter() - t0 < 1.0


@pytest.mark.parametrize("content, problem", [
    (b"t,delay\n0,0.0\xe9\n", "is not UTF-8 text"),
    (bytes(range(256)) * 4, "is not UTF-8 text"),
    (b"t,delay\n0,0.001\x00\n", "is not two numbers"),
])
def test_a_replay_file_of_any_bytes_is_one_message(tmp_path, capsys, content, problem):
    (tmp_path / "bytes.csv").write_bytes(content)
    path = _write(tmp_path, edit("to: gain.u}", "to: gain.u, link: {replay: bytes.csv}}"))
    assert main(["check", path]) == 2
    err = capsys.readouterr().err
    assert f"error: {path}:13: connections[0].link" in err and problem in err and "Traceback" not in err, err


def test_a_vector_link_whose_buffer_exceeds_the_budget_is_refused_with_its_width(tmp_path, capsys):
    # 6e6 slots of 8 B a float and 3 x 40 B of stamps: 0.72 GiB counted as one element a slot (the
    # scenario's check passes it), 1.03 GiB for the 8 floats a slot of this 6-element port needs (6
    # values and two record fields): over the 1 GiB budget
    text = """\
run: {stop_time: 0.01, step: 0.001}
plants:
  - name: wall
    fmu: contact
controllers:
  - name: gain
    type: fixture_controllers:Gain
    parameters: {size: 6}
connections:
  - {from: wall.F, to: gain.u, delay: 6000}
"""
    path = _write(tmp_path, text)
    assert main(["check", path]) == 2
    err = capsys.readouterr().err
    assert f"error: {path}:10: connections[0]" in err and "carries 6 elements" in err, err
    assert "memory budget of 1 GiB" in err and "Traceback" not in err


def test_a_parameter_the_fmu_refuses_is_reported_at_its_line(tmp_path, capsys, monkeypatch):
    # the FMU's own refusal, as from an FMU that checks a range it does not declare: mass1d
    # declares M >= 1e-9 kg, which cosim checks first, so that check is taken away here
    import cosim.fmu

    monkeypatch.setattr(cosim.fmu, "_outside_declared", lambda var, value: None)
    path = _write(tmp_path, edit("{M: 2.0}", "{M: -2.0}"))
    assert main(["check", path]) == 2
    err = capsys.readouterr().err
    assert f"error: {path}:5: plants[0].parameters.M: " in err, err
    assert err.count("M must be positive") == 1 and "Traceback" not in err    # the FMU's log once, in the message
    # cosim run says the same (it was "plant 'mass': exitInitializationMode failed", no line)
    assert main(["run", path, "--no-progress", "--no-record"]) == 2
    err = capsys.readouterr().err
    assert f"error: {path}:5: plants[0].parameters.M: " in err, err
    assert err.count("M must be positive") == 1 and "Traceback" not in err


@pytest.mark.parametrize("make_out, fragment", [
    (lambda tmp: tmp, "is a directory"),
    (lambda tmp: tmp / "file.txt" / "t.mcap", "is a file, not a folder"),
    (lambda tmp: tmp / "locked" / "t.mcap", "is not writable"),
])
def test_an_output_path_that_cannot_be_written_stops_before_the_run(tmp_path, capsys, make_out, fragment):
    (tmp_path / "file.txt").write_text("x")
    (tmp_path / "locked").mkdir()
    os.chmod(tmp_path / "locked", 0o500)
    try:
        if fragment == "is not writable" and os.access(tmp_path / "locked", os.W_OK):
            pytest.skip("running as a user who can write anywhere (root)")
        path = _write(tmp_path, GOOD)
        out = str(make_out(tmp_path))
        t0 = time.perf_counter()
        assert main(["run", path, "--out", out, "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert "error: --out: " in err and fragment in err and "Traceback" not in err, err
        assert time.perf_counter() - t0 < 5.0
        # record.path in the file is checked by cosim check too, at its line (but not this machine's permissions)
        if fragment == "is not writable":
            return
        text = GOOD + f"record: {{path: {json.dumps(out)}}}\n"
        path = _write(tmp_path, text)
        assert main(["check", path]) == 2
        err = capsys.readouterr().err
        assert f"error: {path}:14: record.path: " in err and fragment in err, err
    finally:
        os.chmod(tmp_path / "locked", 0o700)


_PROBE = r"""
import json, resource, sys, time
import cosim.cli
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t0, c0 = time.perf_counter(), time.process_time()
code = cosim.cli.main(sys.argv[1:])
print(json.dumps({"code": code, "s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
                  "mb": (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base) / 1024,
                  "loaded": sorted(m for m in ("fmpy", "cosim.fmu", "cosim.wiring", "controllers")
                                   if m in sys.modules)}))
"""


@pytest.mark.parametrize("case", ["alias_bomb", "too_large", "deep_flow", "many_values", "binary", "stop_1e300",
                                  "delay_terabytes", "set_alias_bomb", "python_object"])
def test_a_file_error_is_found_fast_small_and_before_anything_is_loaded(tmp_path, cosim_env, case):
    _, content, sets, place, fragments = next(c for c in CASES if c[0] == case)
    path = _write(tmp_path, content)
    args = ["check", path] + [a for s in sets for a in ("--set", s)]
    proc = subprocess.run([sys.executable, "-c", _PROBE, *args], capture_output=True, text=True, env=cosim_env,
                          timeout=60)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert fragments[0] in proc.stderr
    probe = json.loads(proc.stdout.splitlines()[-1])
    assert probe["code"] == 2
    assert probe["loaded"] == [], f"loaded before the file was checked: {probe['loaded']}"
    # fast: under 1 s of CPU (the work done; wall time on a loaded machine is mostly waiting for a
    # core: 1.06 s with the machine's load at 11), and no blocking wait (the wall-time bound)
    assert probe["cpu_s"] < 1.0 and probe["s"] < 10.0, probe
    assert probe["mb"] < 100, probe


@pytest.mark.parametrize("args, fragment", [
    (["--run", ""], "argument --run: run id: '' cannot be part of a Zenoh key"),
    (["--run", "a/b*"], "argument --run: run id: 'a/b*' cannot be part of a Zenoh key"),
    (["--run", "r1", "--listen", "garbage"], "argument --listen: 'garbage' is not a Zenoh endpoint"),
    (["--run", "r1", "--connect", "tcp/"], "argument --connect: 'tcp/' is not a Zenoh endpoint"),
])
@pytest.mark.parametrize("command", ["run", "node"])
def test_a_run_id_or_endpoint_zenoh_cannot_take_is_one_message(tmp_path, capsys, command, args, fragment):
    scenario = _write(tmp_path, GOOD)
    argv = [command, str(scenario), *(["--station", "slave"] if command == "node" else []), *args]
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and fragment in err and "Traceback" not in err, err


def test_a_name_valid_inline_is_valid_in_every_mode():
    """Names are ASCII identifiers, which every Zenoh key chunk and MCAP topic accepts; a run id is key-safe."""
    from cosim.node import new_run_id
    from cosim.scenario import SCHEMA, key_safe, parse_scenario
    from cosim.transport import check_name

    for good in ("mass", "robot_2", "_x", "A9"):
        assert check_name(good, what="node") == good
    assert {k.type for k in SCHEMA if k.path.endswith("].name")} == {"name"}
    for name in ("mäss ü", "-x", "a/b.c", "日本"):
        assert check_name(key_safe(name) or "run", what="run")
        scenario = parse_scenario(GOOD + f"name: {json.dumps(name)}\n")
        assert check_name(new_run_id(scenario), what="run")


def test_the_cli_exits_2_without_traceback_from_a_subprocess(tmp_path, cosim_env):
    path = _write(tmp_path, b"\xff\xfe\x00\x01binary")
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "check", path], capture_output=True, text=True,
                          env=cosim_env, timeout=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "not UTF-8" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "check", str(tmp_path)], capture_output=True,
                          text=True, env=cosim_env, timeout=60)
    assert proc.returncode == 2 and "is a directory" in proc.stderr and "Traceback" not in proc.stderr


# ---------------------------------------------------------------------------
# The property: any mutation of any shipped scenario, and any --set string, makes
# `cosim check` exit 0 or 2 within the time bound, never a traceback.

from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

from conftest import ROOT  # noqa: E402

SCENARIOS = sorted((ROOT / "scenarios").glob("*.yaml"))
#: the default run mutates these (no robot models to import); the slow profile every scenario
QUICK = [p for p in SCENARIOS if p.name in ("quickstart.yaml", "admittance_1dof.yaml", "teleop_1dof.yaml",
                                            "seed003_sac.yaml")]
TIME_BOUND_S = 5.0
_warm: set = set()

_scalars = st.one_of(
    st.none(), st.booleans(), st.integers(), st.integers(min_value=10 ** 18, max_value=10 ** 40),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([1e300, -1e300, 1e-300, 0.0, -1.0, 0.5]),
    st.text(max_size=12), st.sampled_from(["mass.x", "mass", "robot.q[2]", "inline", "all", "~", "<<", "*a"]),
)
_values = st.recursive(_scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)), max_leaves=8)


def _paths(node, path=()):
    """Every path in a YAML value, except under build (a changed build option builds a new FMU)."""
    yield path
    if isinstance(node, dict):
        for k, v in node.items():
            if k not in ("build", "fmu"):
                yield from _paths(v, path + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, path + (i,))


def _mutate_tree(data, draw):
    import copy as copy_

    data = copy_.deepcopy(data)
    paths = [p for p in _paths(data) if p]
    path = draw(st.sampled_from(paths))
    parent = data
    for seg in path[:-1]:
        parent = parent[seg]
    op = draw(st.sampled_from(["delete", "replace", "replace", "rename", "wrap"]))
    if op == "delete":
        del parent[path[-1]]
    elif op == "replace":
        parent[path[-1]] = draw(_values)
    elif op == "rename" and isinstance(parent, dict):
        parent[draw(st.one_of(st.text(max_size=8), st.integers()))] = parent.pop(path[-1])
    else:
        parent[path[-1]] = [parent[path[-1]]]
    return data


def _mutate_text(text, draw):
    lines = text.splitlines(keepends=True)
    op = draw(st.sampled_from(["insert", "delete", "duplicate_line", "truncate", "char"]))
    pos = draw(st.integers(0, len(text)))
    if op == "insert":
        return text[:pos] + draw(st.one_of(st.text(max_size=10), st.sampled_from(
            ["\t", ": ", "- ", "[", "{", "&a ", "*a", "<<: *a\n", "!!python/object:os.system ", "\x00", "---\n",
             "\ufeff", "'", '"']))) + text[pos:]
    if op == "delete":
        return text[:pos] + text[pos + draw(st.integers(1, 40)):]
    if op == "duplicate_line" and lines:
        i = draw(st.integers(0, len(lines) - 1))
        return "".join(lines[:i + 1] + lines[i:])
    if op == "truncate":
        return text[:pos]
    return text[:pos] + chr(draw(st.integers(0, 0x10FFFF).filter(lambda c: not 0xD800 <= c < 0xE000))) + \
        text[pos + 1:]


def _check_in_process(path: str, sets: list[str]) -> tuple[int, str, float]:
    """`cosim check` in this process: its exit status, its stderr with the warnings it raised
    (as the shell shows them: "RuntimeWarning: overflow ..."), and its wall time."""
    import contextlib
    import io
    import warnings

    err, out = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out), \
            warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            code = main(["check", path] + [f"--set={s}" for s in sets])
        except SystemExit as exc:     # argparse: a usage error is exit 2 and one line, as from the shell
            code = exc.code
    shown = "".join(f"{w.filename}:{w.lineno}: {w.category.__name__}: {w.message}\n" for w in caught)
    for w in caught:                  # and to pytest's warnings summary, where a test lets them pass
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return code, shown + err.getvalue(), time.perf_counter() - t0


def _warm_up(scenario) -> None:
    """Import what checking the scenario needs (pinocchio, the FMUs) once, outside the time bound."""
    if scenario not in _warm:
        assert _check_in_process(str(scenario), [])[0] == 0
        _warm.add(scenario)


def _property(data, scenarios, tmp_path_factory):
    import yaml

    from cosim.scenario import _compose

    scenario = data.draw(st.sampled_from(scenarios))
    _warm_up(scenario)
    text = scenario.read_text()
    how = data.draw(st.sampled_from(["tree", "tree", "text", "set"]))
    sets: list[str] = []
    if how == "tree":
        tree = _mutate_tree(_compose(text, str(scenario))[0], data.draw)
        text = yaml.safe_dump(tree, allow_unicode=True, sort_keys=False)
    elif how == "text":
        text = _mutate_text(text, data.draw)
    else:
        sets = [data.draw(st.one_of(st.text(max_size=30), st.builds(
            lambda p, v: f"{p}={v}", st.sampled_from(["run.stop_time", "run.step", "plants[0].parameters",
                                                      "connections[0].delay", "connections[0]", "controllers",
                                                      "run..x", "plants[99].x", "a[b]", "run", "events[0].at",
                                                      "record.path", "stations", "connections[0].link.jitter",
                                                      "connections[0].link.loss.p", "connections[0].delay.x",
                                                      "connections[1].link"]),
            st.one_of(st.text(max_size=20), _values.map(lambda v: yaml.safe_dump(v, default_flow_style=True)
                                                        .strip())))))]
    folder = tmp_path_factory.mktemp("mut")
    path = folder / scenario.name
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    for extra in scenario.parent.glob("*.csv"):     # replay files beside the scenario
        (folder / extra.name).write_bytes(extra.read_bytes())
    code, err, elapsed = _check_in_process(str(path), sets)
    assert code in (0, 2), err
    assert "Traceback" not in err and "Warning: " not in err, err
    assert code == 0 or "error: " in err
    assert elapsed < TIME_BOUND_S, f"{elapsed:.2f} s: {err[:300]}"


@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(data=st.data())
def test_no_mutation_of_a_scenario_ends_in_a_traceback(data, tmp_path_factory):
    _property(data, QUICK, tmp_path_factory)     # nor prints a warning beside its message


@pytest.mark.slow
@settings(max_examples=2000, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_no_mutation_of_any_scenario_ends_in_a_traceback_long(data, tmp_path_factory):
    # nor prints a warning beside its message: before cosim.wiring._reset dropped a refusing
    # reset's warnings, one run of 2000 random draws in about five printed scipy's expm overflow
    # ("overflow encountered in matmul"); since, sixteen seeds (32 000 draws) printed none
    _property(data, SCENARIOS, tmp_path_factory)
