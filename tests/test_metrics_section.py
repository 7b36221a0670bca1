"""A scenario's `metrics:` judge its runs: values against closed forms, and the growth test.

Real runs (mass1d and the teleop FMUs built from the project's sources), judged from their
MCAP traces. The free response of a mass on the human_arm impedance (a spring-damper to
x_i = 0) is a second-order step from x0 to 0, whose overshoot and settling time follow
from zeta and w_n by hand; teleop_1dof's delayed loop is stable up to 13.1 ms each way
(docs/reproduction/notes.md), so at 14 ms its oscillation grows and at 10 ms it does not.
"""

from __future__ import annotations

import csv
import re

import numpy as np
import pytest

from cosim.cli import main
from cosim.metrics import evaluate_metrics, passivity_observer, read_series
from cosim.runner import run
from cosim.scenario import load_scenario

M, K, D, X0, H = 1.0, 100.0, 10.0, 0.1, 1e-4         # w_n = 10 rad/s, zeta = 0.5
SPRING = f"""
run: {{stop_time: 2.0, step: {H}}}
plants:
  - {{name: mass, fmu: mass1d, parameters: {{M: {M}, x0: {X0}}}}}
controllers:
  - {{name: arm, type: human_arm, parameters: {{K_h: {K}, D_h: {D}, amplitude: 0.0, frequency: 0.5}}}}
connections:
  - {{from: mass.x, to: arm.x_m}}
  - {{from: mass.v, to: arm.v_m}}
  - {{from: arm.F, to: mass.F}}
metrics:
  - {{name: step, kind: step, signal: mass.x, target: 0.0, band: 0.02}}
  - {{name: err, kind: tracking, signal: mass.x, reference: arm.x_i}}
  - {{name: x, kind: peak, signal: mass.x}}
  - {{name: rest, kind: steady_state, signal: mass.x, window: 0.5}}
  - {{name: port, kind: passivity, force: arm.F, velocity: mass.v}}
"""


def _free_response(t):
    zeta, wn = D / (2 * np.sqrt(K * M)), np.sqrt(K / M)
    wd = wn * np.sqrt(1 - zeta ** 2)
    return X0 * np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / np.sqrt(1 - zeta ** 2) * np.sin(wd * t))


@pytest.fixture(scope="module")
def spring_run(tmp_path_factory):
    """SPRING's scenario and its trace, run once for the tests that judge the same free response."""
    folder = tmp_path_factory.mktemp("spring")
    (folder / "s.yaml").write_text(SPRING.lstrip())
    sc = load_scenario(folder / "s.yaml")
    trace = str(folder / "spring.mcap")
    run(sc, out=trace)
    return sc, trace


def test_step_tracking_peak_and_steady_state_metrics_match_the_closed_forms(spring_run):
    sc, trace = spring_run
    v = evaluate_metrics(sc, trace).values
    zeta = D / (2 * np.sqrt(K * M))
    # overshoot of a second-order step: exp(-pi zeta / sqrt(1 - zeta^2)) = 16.3 % (here past 0, of the 0.1 m step)
    assert v["step overshoot"] == pytest.approx(np.exp(-np.pi * zeta / np.sqrt(1 - zeta ** 2)), rel=0.01)
    # 2 % settling time: the last time the closed form is 2 % of the step or more away from 0
    fine = np.arange(0, 2.0, 1e-6)
    ts = fine[np.flatnonzero(np.abs(_free_response(fine)) >= 0.02 * X0)[-1]]
    assert v["step settling_time"] == pytest.approx(ts, abs=2e-3)
    # tracking x_i = 0: the RMS and the largest |error| of the closed form at the recorded steps
    t = np.arange(0, 2.0 + H / 2, H)
    assert v["err rms"] == pytest.approx(np.sqrt(np.mean(_free_response(t) ** 2)), rel=0.01)
    assert v["err max"] == v["x peak"] == pytest.approx(X0, rel=1e-12)
    assert abs(v["rest error"]) < 1e-4 * X0          # it has come to rest at 0 after 2 s (e^-10 of x0)


def test_the_passivity_observer_sums_the_energy_into_the_port(spring_run):
    # the arm's force is the only force on the mass: the energy through the port (arm.F, mass.v)
    # is the mass's kinetic energy, E_obs(n) = 1/2 M v(n)^2 - 1/2 M v(0)^2 (Hannaford and Ryu 2002)
    sc, trace = spring_run
    t, f = read_series(trace, "/controllers/arm", "F")
    _, vel = read_series(trace, "/plants/mass", "v")
    e = passivity_observer(t, f, vel)
    kinetic = 0.5 * M * vel ** 2
    assert np.max(np.abs(e - kinetic)) < 0.01 * kinetic.max()
    verdict = evaluate_metrics(sc, trace)
    assert verdict.values["port energy"] == e[-1] and verdict.units["port energy"] == "J"
    assert verdict.values["port energy_min"] >= -0.01 * kinetic.max()   # a spring-damper never gives energy back


GROWTH = "metrics=[{name: growth, kind: growth, signal: master.x, window: 2.0, cycles: 3, ratio: 2.0}]"


@pytest.mark.parametrize("delay, status, code", [(0.014, "unstable", 3), (0.010, "complete", 0)])
def test_the_growth_test_calls_teleop_unstable_beyond_its_analytic_limit(tmp_path, capsys, delay, status, code):
    trace = tmp_path / "teleop.mcap"
    argv = ["run", "scenarios/teleop_1dof.yaml", "--no-progress", "--out", str(trace), "--set", GROWTH,
            "--set", f"connections[0].delay={delay}", "--set", f"connections[1].delay={delay}"]
    assert main(argv) == code
    out = capsys.readouterr().out
    assert f"status:           {status}" in out
    assert "growth envelope_ratio" in out and "growth grows" in out
    _, x = read_series(trace, "/plants/master", "x")
    assert np.abs(x).max() < 1.0             # no run.limits bound was hit: only the growth test tells
    if status == "unstable":
        assert "grew in 3 windows of 2 s in a row" in out
    # the trace's status record says how the loop ended; trace info judges it by its recorded scenario
    assert main(["trace", "info", str(trace)]) == 0
    info = capsys.readouterr().out
    assert "status:        complete" in info and "growth envelope_ratio" in info
    assert ("verdict:       unstable" in info) == (status == "unstable")


def test_a_sweep_has_the_metrics_as_columns_and_unstable_rows(tmp_path, capsys):
    out_dir = tmp_path / "sweep"
    both = GROWTH[:-1] + ", {name: track, kind: tracking, signal: slave.x, reference: master.x}]"
    code = main(["sweep", "scenarios/teleop_1dof.yaml", "--out-dir", str(out_dir), "--jobs", "2", "--set", both,
                 "--vary", "connections[0].delay,connections[1].delay=0.010,0.014"])
    assert code == 0                         # as with diverged runs: a sweep is there to find them
    rows = list(csv.DictReader(open(out_dir / "summary.csv")))
    assert [r["status"] for r in rows] == ["complete", "unstable"]
    assert float(rows[1]["growth envelope_ratio"]) > 2.0 > float(rows[0]["growth envelope_ratio"])
    assert float(rows[1]["track rms"]) > 5 * float(rows[0]["track rms"])
    assert "growth grows" in capsys.readouterr().out


def test_metrics_are_checked_before_the_run(capsys):
    code = main(["check", "scenarios/teleop_1dof.yaml", "--set",
                 "metrics=[{name: a, kind: tracking, signal: slave.x}, {name: b, kind: peak, signal: slave.xx}]"])
    err = capsys.readouterr().err
    assert code == 2 and "a tracking metric needs reference:" in err
    assert main(["check", "scenarios/teleop_1dof.yaml", "--set",
                 "metrics=[{name: b, kind: peak, signal: slave.xx}]"]) == 2
    err = capsys.readouterr().err
    assert "records no field 'xx'" in err and "did you mean 'x'?" in err



def test_a_run_that_diverged_and_grew_is_diverged(tmp_path, capsys):
    from cosim.errors import STATUSES, worst_status

    assert worst_status("diverged", "unstable") == "diverged" and worst_status("late", "unstable") == "unstable"
    assert next(st for st in STATUSES if st.name == "unstable").exit_code == 3
    # 30 ms each way: the oscillation grows (in windows of 0.25 s) until master.x leaves its 1 m limit at 1.7 s
    metrics = GROWTH.replace("window: 2.0", "window: 0.25")[:-1] + ", {name: after, kind: peak, signal: master.x, " \
                                                                     "from: 5}]"
    argv = ["run", "scenarios/teleop_1dof.yaml", "--no-progress", "--out", str(tmp_path / "d.mcap"), "--set", metrics,
            "--set", "connections[0].delay=0.03", "--set", "connections[1].delay=0.03"]
    assert main(argv) == 3
    out = capsys.readouterr().out
    assert "status:           diverged" in out and re.search(r"growth grows +1\n", out)
    assert "unstable" not in out
    assert "metric 'after': no sample from t = 5 s on" in out      # not judged, and no error: it is still exit 3


def test_signals_of_processes_that_recorded_different_steps_are_judged_on_their_common_times(tmp_path):
    # a distributed run whose processes stopped at different steps (one diverged first) has channels
    # of different lengths; a tracking or passivity metric pairs the samples of the same times
    from cosim.scenario import parse_scenario
    from cosim.trace import TraceWriter

    text = SPRING.split("metrics:")[0] + """metrics:
  - {name: err, kind: tracking, signal: mass.x, reference: arm.x_i}
  - {name: port, kind: passivity, force: arm.F, velocity: mass.v}
"""
    sc = parse_scenario(text, file=str(tmp_path / "s.yaml"))
    out = tmp_path / "t.mcap"
    with TraceWriter(out, metadata={}) as w:
        mass, mass_layout = w.add_channel("/plants/mass", ["x", "v"], [1, 1], ["m", "m/s"])
        arm, arm_layout = w.add_channel("/controllers/arm", ["F", "x_i"], [1, 1], ["N", "m"])
        for k in range(10):                      # mass: steps 0..9; arm: steps 0..5
            w.write(mass, k * 1000, mass_layout.pack((0.1 * k, 1.0)), k * 1000)
            if k <= 5:
                w.write(arm, k * 1000, arm_layout.pack((2.0, 0.0)), k * 1000)
    verdict = evaluate_metrics(sc, out)
    x = 0.1 * np.arange(6)                       # the common times: steps 0..5
    assert verdict.values["err rms"] == pytest.approx(np.sqrt(np.mean(x ** 2)), rel=1e-12)
    assert verdict.values["err max"] == pytest.approx(0.5, rel=1e-12)
    # Hannaford and Ryu's E_obs = dt sum_{k <= n} F v over the six common samples, dt = 1 us
    assert verdict.values["port energy"] == pytest.approx(6 * 2.0 * 1.0 * 1e-6, rel=1e-9)


def test_read_fields_in_one_pass_equals_each_field_read_on_its_own(tmp_path):
    # evaluate_metrics reads every metric's fields in one pass (read_fields); the straightforward
    # reading, one read_trace of one topic for each field, must give the same arrays exactly
    from cosim.metrics import read_fields
    from cosim.trace import read_trace

    trace = tmp_path / "t.mcap"
    run(load_scenario("scenarios/teleop_1dof.yaml", overrides=["run.stop_time=0.3"]), out=str(trace))
    wanted = {"/plants/master": ["x", "v", "x"], "/plants/slave": ["x"], "/controllers/coupling_s": ["f"]}
    got = read_fields(trace, wanted, start_ns=5_000_000, end_ns=250_000_000)
    assert set(got) == {(topic, f) for topic, fields in wanted.items() for f in fields}
    for (topic, f), (t, y) in got.items():
        msgs = list(read_trace(trace, topics=[topic], start_ns=5_000_000, end_ns=250_000_000))
        assert len(msgs) == 245
        assert np.array_equal(t, np.array([t_ns * 1e-9 for _, t_ns, _ in msgs]))
        assert np.array_equal(y, np.array([m[f] for _, _, m in msgs], dtype=float)) and y.dtype == float
    with pytest.raises(KeyError, match="no field 'nope'"):
        read_fields(trace, {"/plants/slave": ["x", "nope"]})
