"""The inline orchestrator: time grid, delays, periods, Jacobi vs Gauss-Seidel, allocation, state."""

from __future__ import annotations

import dataclasses
import signal
import subprocess
import sys
import time
import tracemalloc

import numpy as np
import pytest

from conftest import ROOT
from cosim.errors import ControllerError
from cosim.runner import run
from cosim.scenario import load_scenario, parse_scenario
from cosim.trace import read_trace, trace_info


def channel(path, topic, field):
    return [(t, m[field]) for _, t, m in read_trace(path, topics=[topic])]


def test_delay_is_exact_on_a_0p7_ms_grid_and_log_times_are_multiples_of_h(tmp_path):
    # 35 ms at h = 0.7 ms is exactly 50 steps (ceil in integers), never 51
    text = """
run: {stop_time: 9.9995, step: 0.0007}
plants:
  - {name: mass, fmu: mass1d}
controllers:
  - {name: count, type: fixture_controllers:StepCounter}
  - {name: echo, type: fixture_controllers:Gain, parameters: {unit: N}}
connections:
  - {from: count.y, to: echo.u, delay: 0.035}
"""
    out = tmp_path / "d.mcap"
    run(parse_scenario(text), out=str(out))
    got = channel(out, "/controllers/echo", "y")
    assert len(got) == 14286  # 14285 steps of 0.7 ms (10 s is not on that grid) + 1
    for k, (t_ns, y) in enumerate(got):
        assert t_ns == k * 700_000  # habit 3: integer ns on the grid, no float drift
        # count sends k + 1 at step k; echo receives what was sent 50 steps ago,
        # and the first sample ever sent (1) before anything has arrived
        assert y == max(k - 49, 1), (k, y)
    # the link's own channel carries the delayed value too
    assert channel(out, "/links/count/y/echo/u", "value")[100][1] == 51


def test_constant_delay_links_in_c_give_the_python_links_trace(tmp_path, monkeypatch):
    # LinkBank (cosim/_links.c) takes over the constant links of a step or more from step 1:
    # plant -> controller, controller -> controller with the sender before and after its
    # receiver (their initial fills differ), a sender of period 3, controller -> plant; a
    # zero-delay and a jittered link stay Python's. The trace is the all-Python loop's, bit
    # for bit, and the bank really took the four delayed ones.
    from cosim import orchestrator

    text = """
run: {stop_time: 0.3, step: 0.001}
plants:
  - {name: mass, fmu: mass1d}
controllers:
  - {name: late, type: fixture_controllers:Gain, parameters: {k: 2.0, unit: N}}
  - {name: count, type: fixture_controllers:StepCounter, period: 3}
  - {name: early, type: fixture_controllers:Gain, parameters: {k: -0.5, unit: N}}
  - {name: pos, type: fixture_controllers:Gain, parameters: {k: 10.0, unit: m, out_unit: N}}
  - {name: jit, type: fixture_controllers:Gain, parameters: {k: 1.0, unit: N}}
  - {name: now, type: fixture_controllers:Gain, parameters: {k: 1.0, unit: N}}
connections:
  - {from: count.y, to: early.u, delay: 0.004}
  - {from: early.y, to: late.u, delay: 0.0025}
  - {from: late.y, to: mass.F, delay: 0.002}
  - {from: mass.x, to: pos.u, delay: 0.001}
  - {from: pos.y, to: jit.u, link: {delay: 0.005, jitter: 0.002}}
  - {from: jit.y, to: now.u}
"""
    sc = parse_scenario(text)
    banked = []
    build = orchestrator.StepPlan._bank_links

    def counting(plan, *args):
        build(plan, *args)
        banked.append(0 if plan.bank is None else len(plan.bank.links))

    monkeypatch.setattr(orchestrator.StepPlan, "_bank_links", counting)
    run(sc, out=str(tmp_path / "bank.mcap"))
    monkeypatch.setattr(orchestrator.StepPlan, "_bank_links", lambda plan, *args: None)
    run(sc, out=str(tmp_path / "python.mcap"))
    assert banked == [4]
    with_bank, python = list(read_trace(tmp_path / "bank.mcap")), list(read_trace(tmp_path / "python.mcap"))
    assert len(with_bank) == len(python) > 300
    assert with_bank == python


def _with_and_without_stretches(tmp_path, monkeypatch, sc, name):
    """Run `sc` as the loop runs it (stretches of plant-only steps in one C call) and with the
    stretches turned off (every step in Python): both results and traces, and the steps the
    stretches made."""
    from cosim import orchestrator
    from cosim.errors import Diverged

    made = []
    find = orchestrator.StepPlan._find_stretches

    def counting(plan, *args):
        find(plan, *args)
        if plan.stretch is not None:
            inner = plan.stretch

            def stretch(ref, k, n, h):
                made.append(n)
                return inner(ref, k, n, h)

            plan.stretch = stretch

    def one(out):
        try:
            return run(sc, out=str(out))
        except Diverged as exc:
            return exc.result

    monkeypatch.setattr(orchestrator.StepPlan, "_find_stretches", counting)
    a = one(tmp_path / f"{name}_stretch.mcap")
    monkeypatch.setattr(orchestrator.StepPlan, "_find_stretches", lambda plan, *args: None)
    b = one(tmp_path / f"{name}_python.mcap")
    return (a, list(read_trace(tmp_path / f"{name}_stretch.mcap")), b,
            list(read_trace(tmp_path / f"{name}_python.mcap")), sum(made))


MULTI_RATE = """
run: {{stop_time: 0.6, step: 0.001{limits}}}
plants:
  - {{name: mass, fmu: mass1d, parameters: {{M: 2.0}}}}
controllers:
  - name: adm
    type: admittance
    period: 10
    parameters: {{M: 2.0, Md: 5.0, Dd: 31.3, Kd: 100.0, P: 5000.0, D: 150.0}}
connections:
  - {{from: mass.x, to: adm.x}}
  - {{from: mass.v, to: adm.v}}
  - {{from: mass.F_b, to: adm.F_b}}
  - {{from: adm.F, to: mass.F}}
events:
  - {{at: 0.103, set: {{mass.F_ext: 1.0}}}}
  - {{at: 0.251, set: {{mass.M: 2.5}}}}
record: {{every: 4}}
"""


@pytest.mark.parametrize("limits, status", [("", "complete"), (", limits: {mass.x: 0.003}", "diverged")])
def test_stretches_of_plant_only_steps_give_the_step_by_step_trace(tmp_path, monkeypatch, limits, status):
    # A controller every 10 steps and a record every 4: the steps between (and not at an input
    # event, step 103, or a parameter event, step 251) are made by one C call each
    # (cosim_step_stretch). The run and its trace are the step-by-step loop's, bit for bit, also
    # when a limit is crossed inside a stretch (the same step, the same message)
    sc = parse_scenario(MULTI_RATE.format(limits=limits))
    a, trace_a, b, trace_b, made = _with_and_without_stretches(tmp_path, monkeypatch, sc, "adm")
    assert (a.status, a.steps, a.message) == (b.status, b.steps, b.message)
    assert a.status == status and (status == "complete" or a.steps % 4 not in (0, 3))   # inside a stretch
    assert len(trace_a) == len(trace_b) > 100 and trace_a == trace_b
    assert made > a.steps // 2        # the stretches made most of the steps


@pytest.mark.parametrize("fmi", [2, 3])
def test_a_terminate_request_inside_a_stretch_ends_the_run_as_step_by_step(tmp_path, monkeypatch, fmi):
    # an FMU asks to end the run at t = 0.3 s, between two records (every 5 steps of 0.1 s)
    from fmu_types import build_typed

    fmu = build_typed(tmp_path, fmi=fmi)
    sc = parse_scenario(f"run: {{stop_time: 1.0, step: 0.1}}\nplants:\n  - {{name: st, fmu: {fmu}, parameters: "
                        f"{{stop_at: 0.3}}}}\nrecord: {{every: 5}}\n", file=str(tmp_path / "s.yaml"))
    a, trace_a, b, trace_b, made = _with_and_without_stretches(tmp_path, monkeypatch, sc, f"st{fmi}")
    assert (a.status, a.steps, a.message) == (b.status, b.steps, b.message)
    assert a.status == "complete" and "requested termination" in a.message and made > 0
    assert trace_a == trace_b


def test_a_ctrl_c_during_a_stretch_reports_the_steps_the_stretch_made(tmp_path, monkeypatch):
    # SIGINT arriving while cosim_step_stretch runs in C raises in the loop as the call returns,
    # before the loop keeps its result: the run's t and steps must still be those of the plants
    # (the stretch's last step), not the step before the stretch
    from cosim import orchestrator

    find = orchestrator.StepPlan._find_stretches
    made = []

    def interrupting(plan, *args):
        find(plan, *args)
        inner = plan.stretch

        def stretch(ref, k, n, h):
            result = inner(ref, k, n, h)
            if k > 300 and not made:
                made.append(k + n - 1)
                signal.raise_signal(signal.SIGINT)   # the handler runs here, as after the C call
            return result

        plan.stretch = stretch

    monkeypatch.setattr(orchestrator.StepPlan, "_find_stretches", interrupting)
    out = tmp_path / "i.mcap"
    with pytest.raises(KeyboardInterrupt):
        run(parse_scenario(MULTI_RATE.format(limits="")), out=str(out))
    last = made[0]
    assert (last + 1) % 4 == 0 or (last + 1) % 10 == 0     # a stretch ends before a record or controller step
    info = trace_info(out)
    assert info.status == "interrupted"
    status = info.metadata["cosim.status"]
    assert status["steps"] == str(last) and f"at t = {last * 0.001:.9g} s" in status["message"], status


def test_controller_period_holds_outputs_between_calls(tmp_path):
    text = """
run: {stop_time: 0.01, step: 0.001}
plants:
  - {name: mass, fmu: mass1d}
controllers:
  - {name: count, type: fixture_controllers:StepCounter, period: 3}
"""
    out = tmp_path / "p.mcap"
    run(parse_scenario(text), out=str(out))
    ys = [y for _, y in channel(out, "/controllers/count", "y")]
    assert ys == [1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4]


def test_a_size_1_output_given_as_a_1_element_array_is_stored(tmp_path):
    # the output check accepts shape () and (1,) for a size-1 port; both must be stored, every step
    text = """
run: {stop_time: 0.005, step: 0.001}
plants:
  - {name: mass, fmu: mass1d}
controllers:
  - {name: arr, type: fixture_controllers:OneElementArray, parameters: {k: 2.0}}
"""
    out = tmp_path / "a.mcap"
    assert run(parse_scenario(text), out=str(out)).status == "complete"
    assert [y for _, y in channel(out, "/controllers/arr", "y")] == pytest.approx([2.0 * k * 0.001 for k in range(6)],
                                                                                 rel=1e-15, abs=0)


def test_every_accepted_output_form_is_stored_every_step_and_a_later_bad_result_is_named(tmp_path):
    # the loop stores outputs in C (cosim/_fast.c's controller_call) and hands what it cannot store
    # (a float32 or int array, a missing port) to Python's checked store: each form, at every step,
    # must reach the trace as the number it is, and an output missing after the first call is
    # still an error naming it
    text = """
run: {stop_time: 0.03, step: 0.001}
plants:
  - {name: mass, fmu: mass1d}
controllers:
  - {name: forms, type: fixture_controllers:OutputForms}
"""
    out = tmp_path / "f.mcap"
    assert run(parse_scenario(text), out=str(out)).status == "complete"
    got = [m for _, _, m in read_trace(out, topics=["/controllers/forms"])]
    assert len(got) == 31
    assert [m["y"] for m in got] == [float(k) for k in range(31)]
    assert [m["v"] for m in got] == [[k, k + 1.0, k + 2.0] for k in range(31)]
    with pytest.raises(ControllerError, match=r"controller 'forms': step\(\) returned no output 'v' .* at t = 0.017 s"):
        run(parse_scenario(text.replace("OutputForms}", "OutputForms, parameters: {bad_from: 0.017}}")),
            out=str(tmp_path / "bad.mcap"))


@pytest.fixture(scope="module")
def integrator3(tmp_path_factory):
    from fmi3_integrator import build_integrator3

    return build_integrator3(tmp_path_factory.mktemp("fmi3"))


def mass_then_integrator(algorithm, fmu):
    # a: mass1d pushed by 1 N, v_a(t) = t / 2 exactly; b: y_b' = k v_a (explicit Euler)
    return parse_scenario(f"""
run: {{stop_time: 0.5, step: 0.01, algorithm: {algorithm}, order: [a, b]}}
plants:
  - {{name: a, fmu: mass1d, parameters: {{M: 2.0, F_ext: 1.0}}}}
  - {{name: b, fmu: {fmu}, parameters: {{k: 3.0}}}}
connections:
  - {{from: a.v, to: b.u}}
""")


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_jacobi_and_gauss_seidel_read_what_they_should(tmp_path, integrator3, algorithm):
    out = tmp_path / f"{algorithm}.mcap"
    run(mass_then_integrator(algorithm, integrator3), out=str(out))
    yb = np.array([y for _, y in channel(out, "/plants/b", "y")])
    # reference: Jacobi feeds b the v_a of t_k, Gauss-Seidel (a stepped first) the v_a of t_{k+1}
    h, n, k = 0.01, 50, 3.0
    va = np.arange(n + 1) * h / 2
    y, ref = 0.0, [0.0]
    for i in range(n):
        y += h * k * (va[i + 1] if algorithm == "gauss-seidel" else va[i])
        ref.append(y)
    np.testing.assert_allclose(yb, ref, rtol=1e-12, atol=1e-15)


def test_scenario_is_frozen():
    sc = load_scenario(ROOT / "scenarios" / "admittance_1dof.yaml")
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.name = "other"
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.run.h_ns = 1


def test_step_loop_allocation_does_not_grow():
    # habit 2: with recording off, no allocation site in cosim/ or controllers/ grows
    # between step 1000 and step 10000. A leak of one object per step would add 9 000; a
    # site may differ by a few objects that are alive at one snapshot and not the other
    # (the step's own temporaries: t, an input dict's value, a return code), hence 10.
    from fixture_controllers import MemorySnapshots

    text = (ROOT / "scenarios" / "admittance_1dof.yaml").read_text()
    text = text.replace("stop_time: 5.0", "stop_time: 10.5").replace("controllers:\n", """controllers:
  - {name: snap, type: fixture_controllers:MemorySnapshots}
""", 1)
    sc = parse_scenario(text)
    tracemalloc.start(1)
    try:
        run(sc, record=False)
    finally:
        tracemalloc.stop()
    snaps = MemorySnapshots.snapshots
    keep = [tracemalloc.Filter(True, str(ROOT / "cosim") + "/*"),
            tracemalloc.Filter(True, str(ROOT / "controllers") + "/*")]
    diff = snaps[10000].filter_traces(keep).compare_to(snaps[1000].filter_traces(keep), "lineno")
    grown = [d for d in diff if d.count_diff > 10]
    assert not grown, "\n".join(str(d) for d in grown[:5])


def test_a_run_that_raises_leaves_an_incomplete_readable_trace(tmp_path):
    text = """
run: {stop_time: 1.0, step: 0.001}
plants:
  - {name: mass, fmu: mass1d}
controllers:
  - {name: fail, type: fixture_controllers:FailAt, parameters: {t_fail: 0.5}}
"""
    out = tmp_path / "i.mcap"
    with pytest.raises(ControllerError):
        run(parse_scenario(text), out=str(out))
    from mcap.reader import make_reader

    with open(out, "rb") as f:
        reader = make_reader(f)
        n = sum(1 for _ in reader.iter_messages(topics=["/plants/mass"]))
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert n == 500  # steps 0 .. 0.499 s recorded, then the controller raised
    assert meta["cosim.status"]["status"] == "incomplete"   # an error, not the user's Ctrl-C
    assert "controller failed on purpose" in meta["cosim.status"]["message"]


def test_a_killed_run_leaves_a_readable_prefix(tmp_path, cosim_env):
    path = tmp_path / "k.yaml"
    path.write_text("""
run: {stop_time: 60.0, step: 0.001}
plants:
  - {name: mass, fmu: mass1d}
controllers:
  - {name: slow, type: fixture_controllers:Sleepy, parameters: {sleep: 0.0005}}
""")
    out = tmp_path / "k.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(path), "--out", str(out),
                             "--no-progress"], env=cosim_env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 30
    while time.time() < deadline and (not out.exists() or out.stat().st_size < 20_000):
        time.sleep(0.2)  # wait for the first flushed chunks (every ~2 s)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    msgs = list(read_trace(out, topics=["/plants/mass"]))
    assert len(msgs) > 100
    assert [t for _, t, _ in msgs] == [k * 1_000_000 for k in range(len(msgs))]
    assert trace_info(out).status == "unfinished"


def test_profile_names_every_phase_and_leaves_the_run_unchanged(tmp_path, capsys):
    # --profile runs the same loop on timed wrappers of the same callables: the trace is the
    # unprofiled one message for message, and the phases cover the loop's wall time
    from cosim.cli import main
    from cosim.profile import Profile

    sc = load_scenario(ROOT / "scenarios" / "teleop_1dof.yaml", overrides=["run.stop_time=0.5"])
    plain = run(sc, out=str(tmp_path / "plain.mcap"))
    prof = Profile()
    profiled = run(sc, out=str(tmp_path / "prof.mcap"), profile=prof)
    assert plain.steps == profiled.steps == 500
    assert list(read_trace(tmp_path / "plain.mcap")) == list(read_trace(tmp_path / "prof.mcap"))
    table = prof.loop_table()
    assert {"plants", "links", "recording", "loop", "controller hand", "controller coupling_m",
            "controller coupling_s"} <= set(table)
    assert sum(table.values()) == pytest.approx(prof.loop_wall, rel=1e-6)
    assert all(v >= 0 for v in table.values())
    assert {"FMUs (build or cache)", "wiring", "instantiate FMUs", "open the trace"} <= set(prof.startup)
    assert main(["run", str(ROOT / "scenarios" / "teleop_1dof.yaml"), "--set", "run.stop_time=0.2", "--no-record",
                 "--no-progress", "--profile"]) == 0
    out = capsys.readouterr().out
    assert "profile orchestrator: start-up" in out and "python start-up and imports" in out
    assert "profile orchestrator: step loop" in out and "controller coupling_s" in out
