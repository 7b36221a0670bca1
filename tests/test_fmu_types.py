"""FMUs of every FMI type, built from the tests' own C (tests/fmu_types.py), against fmpy (issue 15).

Item 2: an FMU's terminate request ends the run cleanly (status complete, exit 0);
Discard without one is an error with the FMU's log.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from cosim.errors import FMUError, ScenarioError
from cosim.runner import run
from cosim.scenario import parse_scenario
from cosim.trace import read_trace, trace_info
from fmu_types import build_typed


@pytest.fixture(scope="module")
def typed(tmp_path_factory):
    folder = tmp_path_factory.mktemp("typed")
    return {fmi: build_typed(folder, fmi=fmi) for fmi in (2, 3)}


def scenario_text(fmu, *, stop=0.5, step=0.1, params="", extra=""):
    return f"""
run: {{stop_time: {stop}, step: {step}}}
plants:
  - name: st
    fmu: {fmu}
    parameters: {{{params}}}
{extra}
"""


def load(text, fmu):
    return parse_scenario(text, file=str(fmu.parent / "s.yaml"))


def messages(path, topic="/plants/st"):
    return [(t, m) for _, t, m in read_trace(path, topics=[topic])]


@pytest.mark.parametrize("fmi, end_ns", [(2, 200_000_000), (3, 300_000_000)])
def test_terminate_request_ends_the_run_complete(typed, tmp_path, fmi, end_ns):
    # stop_at = 0.3: FMI 2.0 refuses the step 0.2 -> 0.3 (Discard, fmi2Terminated); FMI 3.0 does it and
    # sets terminateSimulation. fmpy ends at 0.2 and 0.3 respectively, and so does cosim.
    from fmpy import simulate_fmu

    fmu = typed[fmi]
    out = tmp_path / "t.mcap"
    result = run(load(scenario_text(fmu, params="stop_at: 0.3"), fmu), out=str(out))
    assert result.status == "complete"
    assert result.message == f"plant st requested termination at t = {end_ns / 1e9:g} s"
    info = trace_info(out)
    assert info.status == "complete" and info.metadata["cosim.status"]["t_end_ns"] == str(end_ns)
    got = messages(out)
    assert [t for t, _ in got] == list(range(0, end_ns + 1, 100_000_000))
    real = "y_Real" if fmi == 2 else "y_Float64"
    ref = simulate_fmu(str(fmu), stop_time=0.5, step_size=0.1, output_interval=0.1,
                       start_values={"stop_at": 0.3}, output=[real])
    times = sorted(set(ref["time"].round(9)))        # fmpy's FMI 2.0 loop samples the last time twice
    assert times == [t / 1e9 for t, _ in got]
    assert [m[real] for _, m in got] == [ref[real][list(ref["time"].round(9)).index(t)] for t in times]


@pytest.mark.parametrize("fmi", [2, 3])
def test_terminate_request_exits_0_from_the_command_line(typed, tmp_path, fmi):
    fmu = typed[fmi]
    path = tmp_path / "s.yaml"
    path.write_text(scenario_text(fmu, params="stop_at: 0.3"))
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(path), "--out", str(tmp_path / "t.mcap")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "complete (plant st requested termination at t = " in proc.stdout


@pytest.mark.parametrize("fmi", [2, 3])
def test_discard_without_terminate_request_is_an_error_with_the_fmu_log(typed, tmp_path, fmi):
    fmu = typed[fmi]
    with pytest.raises(FMUError) as info:
        run(load(scenario_text(fmu, params="discard_at: 0.3"), fmu), out=str(tmp_path / "d.mcap"))
    text = info.value.message()
    assert "plant 'st'" in text and "doStep returned Discard at t = 0.2" in text
    assert "step refused at t = 0.2 (discard_at)" in text     # the FMU's own log line
    assert trace_info(tmp_path / "d.mcap").status == "incomplete"


# -- item 1 and 3: every type, read, set, recorded with its own JSON type, against fmpy ---------------

def _outputs(fmu):
    from fmpy import read_model_description

    return [v.name for v in read_model_description(str(fmu)).modelVariables
            if v.causality == "output" and v.type not in ("String", "Binary")]


@pytest.mark.parametrize("fmi", [2, 3])
def test_every_type_matches_fmpy_sample_by_sample(typed, tmp_path, fmi):
    from fmpy import simulate_fmu

    fmu = typed[fmi]
    out = tmp_path / "t.mcap"
    # start values of every type, inputs included; label (a String) changes label_length
    params = "label: seven!!, " + ("u_Int16: -300, u_UInt64: 4000000000000, u_Float32: 0.125, u_Boolean: false"
                                   if fmi == 3 else "u_Integer: 41, u_Enumeration: 3, u_Boolean: false")
    run(load(scenario_text(fmu, stop=1.0, params=params), fmu), out=str(out))
    got = messages(out)
    start = dict(item.split(": ") for item in params.split(", "))
    ref = simulate_fmu(str(fmu), stop_time=1.0, step_size=0.1, output_interval=0.1,
                       start_values={k: (v == "true") if v in ("true", "false") else
                                     (v if k == "label" else float(v) if "." in v else int(v))
                                     for k, v in start.items()})
    assert len(got) == len(ref) == 11
    for name in _outputs(fmu):
        ours = [m[name] for _, m in got]
        assert ours == ref[name].tolist(), name          # exact, floats included (the same binary)
        kind = type(ref[name].tolist()[0])
        assert all(type(v) is kind for v in ours), (name, kind)   # JSON integer, boolean or number
    assert got[0][1]["label_length"] == 7
    info = trace_info(out)
    assert info.channels["/plants/st"].count == 11


@pytest.mark.parametrize("fmi", [2, 3])
def test_string_and_binary_outputs_are_recorded_when_they_change(typed, tmp_path, fmi):
    # the model (tests/fmu_types.py): text = "<label><tag> <n // 2>", data = bytes(n // 2, blob size)
    # after n steps; it changes every second step, so of 11 steps 6 are written, and once more
    # after the event sets the String input tag at t = 0.5 (the plant steps 0.5 -> 0.6 with it)
    fmu = typed[fmi]
    out = tmp_path / "t.mcap"
    events = "events:\n  - {at: 0.5, set: {st.tag: '!'}}"
    run(load(scenario_text(fmu, stop=1.0, params="label: h\u00e9" + (", blob: 0a0b0c0d0e" if fmi == 3 else ""),
                           extra=events), fmu), out=str(out))
    got = messages(out, "/plants/st/text")
    assert [t for t, _ in got] == [0, 200_000_000, 400_000_000, 600_000_000, 800_000_000, 1_000_000_000]
    for t_ns, msg in got:
        n = round(t_ns / 100_000_000)
        assert msg["text"] == f"h\u00e9{'!' if n > 5 else ''} {n // 2}"
        if fmi == 3:
            assert msg["data"] == bytes([n // 2, 5]).hex()
    info = trace_info(out)
    assert info.channels["/plants/st/text"].fields == (["text", "data"] if fmi == 3 else ["text"])
    # the readers take text fields: export writes them as they are, diff compares them for equality
    from cosim.metrics import compare_traces
    from cosim.trace import export_csv

    files = export_csv(out, tmp_path / "csv")
    rows = (tmp_path / "csv" / "plants__st__text.csv").read_text().splitlines()
    assert rows[1].split(",")[1] == "h\u00e9 0" and len(rows) == 7 and files
    same = [r for r in compare_traces(out, out) if r["topic"] == "/plants/st/text"]
    assert same and all(r["max_abs"] == 0.0 for r in same)


def test_text_outputs_of_a_station_in_lockstep_equal_the_inline_ones(typed, tmp_path, cosim_env):
    # the station's node records its plant's text channel into its part; the merged trace has it as inline
    fmu = typed[3]
    from cosim.scenario import load_scenario

    path = tmp_path / "s.yaml"       # every process of a distributed run loads the scenario's file
    path.write_text(scenario_text(fmu, stop=1.0, params="label: n", extra="stations: {s1: [st]}"))
    inline, lockstep = tmp_path / "i.mcap", tmp_path / "l.mcap"
    run(load_scenario(path), out=str(inline))
    run(load_scenario(path, overrides=["run.mode=lockstep"]), out=str(lockstep))
    assert messages(lockstep, "/plants/st/text") == messages(inline, "/plants/st/text")
    assert len(messages(inline, "/plants/st/text")) == 6


@pytest.mark.parametrize("event, problem", [
    ("{st.tag: 1.5}", "st.tag is a String variable; 1.5 is a number"),
    ("{st.u_Int8: 'x'}", "st.u_Int8 takes a number; 'x' is text"),
    ("{st.label: 'x'}", "st.label (parameter, fixed) cannot be set during the run"),
    ("{st.blob: 'zz'}", "st.blob is a Binary variable; 'zz' is not hex text"),
])
def test_bad_text_events_are_refused_at_their_line(typed, event, problem):
    fmu = typed[3]
    text = scenario_text(fmu, stop=1.0, extra=f"events:\n  - {{at: 0.5, set: {event}}}")
    with pytest.raises(ScenarioError) as info:
        run(load(text, fmu), out=None, record=False)
    assert problem in info.value.message() and "s.yaml:8" in info.value.message()


@pytest.mark.parametrize("fmi, param, problem", [
    (3, "u_Int8: 300", "st.u_Int8: 300 is outside u_Int8's range [-128, 127] (Int8)"),
    (3, "u_UInt64: -1", "st.u_UInt64: -1 is outside u_UInt64's range [0, 18446744073709551615] (UInt64)"),
    (2, "u_Integer: 3000000000", "st.u_Integer: 3e+09 is outside u_Integer's range [-2147483648, 2147483647]"),
    (2, "u_Integer: 2.5", "st.u_Integer: 2.5 is not a whole number"),
    (3, "u_Float64: .inf", "st.u_Float64: inf is not a finite number"),
    (3, "u_Float32: .nan", "st.u_Float32: nan is not a finite number"),
    (3, "u_Float64: true", "st.u_Float64: true is a boolean; u_Float64 is of type Float64"),
    (3, "u_Boolean: 2", "st.u_Boolean: 2 is not a boolean (true or false)"),
])
def test_a_start_value_its_type_cannot_hold_is_refused_at_its_line(typed, fmi, param, problem):
    # an integer beyond its C type would be wrapped by the FMI call (3e9 as an fmi2Integer is
    # -1294967296), not refused by the FMU: cosim refuses it before any FMU is instantiated
    fmu = typed[fmi]
    with pytest.raises(ScenarioError) as info:
        run(load(scenario_text(fmu, params=param), fmu), out=None, record=False)
    assert problem in info.value.message() and "s.yaml:6" in info.value.message()


@pytest.mark.parametrize("fmi", [2, 3])
def test_typed_connections_between_plants(typed, tmp_path, fmi):
    # b.u_T <- a.y_T for every type: at t_k (Jacobi) b.y = a.y(t_{k-1}) + k = a.u + 2k - 1
    fmu = typed[fmi]
    types = ["Real", "Integer", "Boolean", "Enumeration"] if fmi == 2 else \
        ["Float64", "Float32", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64", "Boolean"]
    text = f"""
run: {{stop_time: 0.3, step: 0.1}}
plants:
  - {{name: a, fmu: {fmu}}}
  - {{name: b, fmu: {fmu}}}
connections:
""" + "".join(f"  - {{from: a.y_{t}, to: b.u_{t}}}\n" for t in types)
    out = tmp_path / "c.mcap"
    run(load(text, fmu), out=str(out))
    a = [m for _, m in messages(out, "/plants/a")]
    b = [m for _, m in messages(out, "/plants/b")]
    for k in range(1, 4):
        for t in types:
            if t == "Boolean":
                assert b[k]["y_Boolean"] is (a[k - 1]["y_Boolean"] ^ bool(k & 1))
            elif t == "Enumeration":
                assert b[k][f"y_{t}"] == (a[k - 1][f"y_{t}"] - 1 + k) % 3 + 1
            else:
                step = 0.5 if t in ("Real", "Float64") else 0.25 if t == "Float32" else 1
                assert b[k][f"y_{t}"] == a[k - 1][f"y_{t}"] + step * k, (t, k)
            assert b[k][f"u_{t}"] == a[k][f"y_{t}"]      # the record shows what b steps on next


def _check_problems(text, fmu):
    from cosim.errors import ScenarioError
    from cosim.wiring import build_wiring, resolve_system

    sc = load(text, fmu)
    with pytest.raises(ScenarioError) as info:
        build_wiring(sc, resolve_system(sc))
    return info.value.message()


def test_type_rules_of_connections_are_checked_at_file_line(typed):
    fmu = typed[3]
    text = f"""run: {{stop_time: 0.3, step: 0.1}}
plants:
  - {{name: a, fmu: {fmu}}}
  - {{name: b, fmu: {fmu}}}
connections:
  - {{from: a.y_Float64, to: b.u_Int32}}
  - {{from: a.y_Int32, to: b.u_Boolean}}
  - {{from: a.y_Int8, to: b.u_Int16, link: {{delay: 0.1, noise: 0.1}}}}
  - {{from: a.y_UInt64, to: b.u_Float64}}
  - {{from: a.y_Boolean, to: b.u_UInt8, link: {{delay: 0.1, loss: 0.5}}}}
  - {{from: a.text, to: b.u_Int32}}
events:
  - {{at: 0.1, set: {{a.u_Int8: 2.5}}}}
"""
    msg = _check_problems(text, fmu)
    assert "s.yaml:6" in msg and "a.y_Float64 is a float and b.u_Int32 an integer input" in msg
    assert "convert: round" in msg
    assert "s.yaml:7" in msg and "b.u_Boolean is a boolean input; a.y_Int32 is an integer" in msg
    assert "s.yaml:8" in msg and "not add noise" in msg
    assert "s.yaml:9" not in msg and "s.yaml:10" not in msg   # integer into float, boolean into integer: fine
    assert "s.yaml:11" in msg and "a.text is a String variable: connections carry numeric types only" in msg
    assert "a.u_Int8 is a Int8 input; 2.5 is not a whole number" in msg


def test_a_float_into_an_integer_input_with_convert_round(typed, tmp_path):
    fmu = typed[3]
    text = f"""run: {{stop_time: 0.3, step: 0.1}}
plants:
  - {{name: a, fmu: {fmu}}}
  - {{name: b, fmu: {fmu}}}
connections:
  - {{from: a.y_Float64, to: b.u_Int32, convert: round}}
"""
    out = tmp_path / "r.mcap"
    run(load(text, fmu), out=str(out))
    a = [m for _, m in messages(out, "/plants/a")]
    b = [m for _, m in messages(out, "/plants/b")]
    # b steps on a.y_Float64 = 0.25 + k/2 (0.25, 0.75, 1.25) rounded half away from zero (0, 1, 1):
    # b.y_Int32(t_k) = that + k; the record shows the input's slot, a's float
    assert [m["y_Float64"] for m in a[:-1]] == [0.25, 0.75, 1.25]
    assert [m["y_Int32"] for m in b[1:]] == [0 + 1, 1 + 2, 1 + 3]


def test_a_64_bit_output_beyond_2_53_is_an_error(typed, tmp_path):
    fmu = typed[3]
    with pytest.raises(FMUError) as info:
        run(load(scenario_text(fmu, params=f"u_Int64: {2 ** 60}"), fmu), out=str(tmp_path / "b.mcap"))
    assert "beyond +-2^53" in info.value.message() and "plant 'st'" in info.value.message()


def test_typed_trace_reads_in_every_reader(typed, tmp_path):
    from cosim.trace import export_csv

    fmu = typed[3]
    out = tmp_path / "t.mcap"
    run(load(scenario_text(fmu, stop=0.2), fmu), out=str(out))
    files = export_csv(out, tmp_path / "csv")
    text = next(f for f in files if f.name == "plants__st.csv").read_text().splitlines()
    header = text[0].split(",")
    row = dict(zip(header, text[1].split(",")))
    assert row["y_Int8"] == "120" and row["y_Boolean"] == "1" and row["y_Float32"] == "0.5"
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "trace", "diff", str(out), str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_cosim_check_reports_a_type_rule_at_its_line(typed, tmp_path):
    fmu = typed[2]
    path = tmp_path / "s.yaml"
    path.write_text(f"""run: {{stop_time: 0.3, step: 0.1}}
plants:
  - {{name: a, fmu: {fmu}}}
  - {{name: b, fmu: {fmu}}}
connections:
  - {{from: a.y_Real, to: b.u_Enumeration}}
""")
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "check", str(path)], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert f"{path}:6" in proc.stderr and "a.y_Real is a float and b.u_Enumeration an integer input" in proc.stderr


def test_fmi3_event_requests_are_reported_and_an_early_return_is_an_error(typed, tmp_path, caplog):
    import logging

    fmu = typed[3]
    with caplog.at_level(logging.WARNING, logger="cosim.run"):
        result = run(load(scenario_text(fmu, params="event_at: 0.3"), fmu), out=str(tmp_path / "e.mcap"))
    assert result.status == "complete"
    assert "plant st set eventHandlingNeeded in 3 doStep(s)" in caplog.text     # the steps ending at 0.3, 0.4, 0.5
    with pytest.raises(FMUError, match="doStep returned early at t = 0.2"):
        run(load(scenario_text(fmu, params="early_at: 0.3"), fmu), out=str(tmp_path / "r.mcap"))
