"""Seed 004 scenarios: decentralized control with payload estimation of the 6-DOF hydraulic arm.

Plant: the robot FMU (hydraulic6) driven through its joint torques by six actuator FMUs in
mode 1 (order-3 servovalve actuators of eq. 1, integrating their load pressures), macro step
0.1 ms (one RK4 step of the robot each); controller `decentralized` every 1 ms. Motion: the
tool along the straight line A = (0, 1.14, 1.342) m -> B = (-0.31, 1.14, 1.65) m in T = 0.8 s,
triangular velocity profile, then 0.2 s of hold. Four scenarios: adaptive with 10 kg and with 0 kg (estimate
starting at 0 kg), fixed gains and nominal control for 0 kg carrying 10 kg, fixed for 10 kg
carrying 0 kg. Each run is 10000 steps, about 1 s with the controller's gain design.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
NAMES = ("seed004_adaptive_10kg", "seed004_adaptive_0kg", "seed004_fixed0_carry10kg", "seed004_fixed10_carry0kg")
REVOLUTE = [0, 1, 3, 4, 5]  # joint 3 (index 2) is prismatic (m)


def _run(name: str, tmp_path: Path) -> dict[str, np.ndarray]:
    """Run a scenario; return t (s), q, q_nom (rad or m), theta (kg), the tool position (m), the scenario,
    its trace and status."""
    from cosim.runner import run
    from cosim.scenario import load_scenario
    from cosim.trace import read_trace

    scenario = load_scenario(str(SCENARIOS / f"{name}.yaml"))
    out = tmp_path / f"{name}.mcap"
    status = run(scenario, out=str(out)).status
    assert status == "complete"
    rows: dict[int, dict[str, dict]] = {}
    for topic, log_ns, msg in read_trace(out, topics=["/plants/robot", "/controllers/dec"]):
        rows.setdefault(log_ns, {})[topic] = msg
    ts = sorted(k for k, v in rows.items() if len(v) == 2)
    robot = [rows[k]["/plants/robot"] for k in ts]
    dec = [rows[k]["/controllers/dec"] for k in ts]
    return {"t": np.array(ts) * 1e-9, "q": np.array([m["q"] for m in robot]),
            "q_nom": np.array([m["q_nom"] for m in dec]), "theta": np.array([m["theta"] for m in dec]),
            "p": np.array([m["p"] for m in robot]), "scenario": scenario, "trace": out, "status": status}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("seed004")
    return {name: _run(name, folder) for name in NAMES}


def _max_error(r: dict[str, np.ndarray]) -> np.ndarray:
    return np.abs(r["q"] - r["q_nom"]).max(axis=0)


@pytest.mark.parametrize("name", NAMES)
def test_scenario_checks(name):
    """Each scenario passes the scenario and wiring checks (`cosim check`)."""
    from cosim.scenario import load_scenario
    from cosim.wiring import build_wiring, resolve_system

    scenario = load_scenario(str(SCENARIOS / f"{name}.yaml"))
    wiring = build_wiring(scenario, resolve_system(scenario))
    assert len(wiring.plants) == 7
    assert scenario.run.h_ns == 100_000


@pytest.mark.parametrize("name", ["seed004_adaptive_10kg", "seed004_adaptive_0kg"])
def test_adaptive_control_tracks_the_line(runs, name):
    # Adaptive gains and estimated payload. Bounds from the paper: its Fig. 3-4 show tracking
    # errors of the order of 1e-3 rad with adaptation (its plots are not readable to more than
    # that), so 2 mrad on every revolute joint; joint 3 (prismatic, 1.2 m links) 0.1 mm; the tool
    # at B to 0.1 mm after the 0.2 s hold. The values found are test_regression_seed004_errors's.
    r = runs[name]
    err = _max_error(r)
    assert err[REVOLUTE].max() < 2e-3
    assert err[2] < 1e-4
    np.testing.assert_allclose(r["p"][-1], [-0.31, 1.14, 1.65], atol=1e-4)


def test_fixed_gains_for_the_wrong_payload_miss(runs):
    # Fig. 3: fixed gains and nominal control for the wrong payload track "poorly". Read as an
    # order of magnitude worse than adaptation: both miss by more than 10 mrad (10 x the
    # paper's 1e-3 rad order with adaptation) and by at least 10 x the adaptive runs' own
    # error. The values found are test_regression_seed004_errors's.
    for fixed, adaptive in (("seed004_fixed0_carry10kg", "seed004_adaptive_10kg"),
                            ("seed004_fixed10_carry0kg", "seed004_adaptive_0kg")):
        worst_fixed = _max_error(runs[fixed])[REVOLUTE].max()
        assert worst_fixed > 1e-2
        assert worst_fixed > 10.0 * _max_error(runs[adaptive])[REVOLUTE].max()


def test_payload_estimate_converges(runs):
    # Eq. (18)-(19) with a = 1 from theta = 0: at rest the scalar Kaczmarz step solves the static
    # torque balance at once (the design, eq. 19 with a = 1: one step projects onto the exact
    # solution), so within 1 % of 10 kg by 0.1 s and at the end (the hold); the paper reports a
    # disturbance of "about 10 %" at the acceleration reversal (0.4 s): within 10 % from 0.1 s
    # on (found: a dip to 9.35 kg, 6.5 %). With no payload the estimate must stay near zero:
    # below 0.5 kg, 5 % of the 10 kg range (found 0.06 kg).
    r = runs["seed004_adaptive_10kg"]
    after = r["t"] >= 0.1
    assert abs(r["theta"][np.searchsorted(r["t"], 0.1)] - 10.0) < 0.1
    assert np.all(np.abs(r["theta"][after] - 10.0) < 1.0)
    assert abs(r["theta"][-1] - 10.0) < 0.1
    assert np.abs(runs["seed004_adaptive_0kg"]["theta"]).max() < 0.5


def test_tool_acceleration_is_the_triangle_profiles(runs):
    # The paper: "at t ~ 0.4 s the end-effector acceleration changes from 3.8 to -3.8 m/s^2".
    # Its own A, B (m, reference frame) and T = 0.8 s with a triangular velocity profile give
    # +-4 |AB| / T^2 = +-4 (0.437 m) / (0.8 s)^2 = +-2.73 m/s^2, switching at T/2 = 0.4 s; no
    # reading of the text gives 3.8 (docs/reproduction/notes/seed004.md), so the 3.8
    # is NOT asserted. Measured here (second differences of the recorded tool position along
    # A-B, 1 ms samples, 10 kg adaptive): median +2.714 m/s^2 over 0.1-0.35 s (the tail of the
    # start-up transient, which peaks at 3.85 m/s^2 at 0.019 s while the actuators catch up),
    # -2.731 over 0.45-0.75 s (-2.92 at 0.412 s just after the switch), peak speed 1.092 m/s
    # at 0.401 s (2 |AB| / T = 1.0925).
    # Bounds: 2 % on the accelerations and peak speed (the tracking error is below 1 mrad), the
    # speed peak within 5 ms of T/2.
    r = runs["seed004_adaptive_10kg"]
    A, B, T = np.array([0.0, 1.14, 1.342]), np.array([-0.31, 1.14, 1.65]), 0.8
    length = np.linalg.norm(B - A)
    s = (r["p"] - A) @ ((B - A) / length)           # m, position along the line
    h = np.diff(r["t"]).mean()
    acc = (s[2:] - 2.0 * s[1:-1] + s[:-2]) / h**2   # m/s^2
    speed = (s[2:] - s[:-2]) / (2.0 * h)             # m/s
    tc = r["t"][1:-1]
    nominal = 4.0 * length / T**2
    assert nominal == pytest.approx(2.731, abs=1e-3)
    first, second = (tc >= 0.1) & (tc <= 0.35), (tc >= 0.45) & (tc <= 0.75)
    assert np.median(acc[first]) == pytest.approx(nominal, rel=0.02)
    assert np.median(acc[second]) == pytest.approx(-nominal, rel=0.02)
    assert speed.max() == pytest.approx(2.0 * length / T, rel=0.02)
    assert abs(tc[np.argmax(speed)] - T / 2) < 5e-3


@pytest.mark.parametrize("name", NAMES)
def test_report_claims_hold(runs, name):
    """The scenario's report: claims hold on its run (the bounds and their reasons are in the scenario)."""
    from cosim.metrics import evaluate_metrics
    from cosim.report import judge_claim

    r = runs[name]
    verdict = evaluate_metrics(r["scenario"], r["trace"])
    rows = [judge_claim(c, scenario=name, status=r["status"], verdict=verdict) for c in r["scenario"].report.claims]
    assert "fail" not in {row.verdict for row in rows}, [(row.claim, row.reason) for row in rows]
    assert sum(row.verdict == "pass" for row in rows) >= 2


def test_regression_seed004_errors(runs):
    # Regression values, the code's own output on 2026-12-23 (docs/reproduction/notes/seed004.md
    # quotes them): max |q - q_nom| of joints 2 and 5 (mrad), 10 % either way, so a change of
    # the controller, the actuators or the robot that moves them is seen even inside the paper's
    # loose bounds above.
    found = {"seed004_adaptive_10kg": (0.65, 0.86), "seed004_adaptive_0kg": (0.087, 0.162),
             "seed004_fixed0_carry10kg": (15.6, 33.6), "seed004_fixed10_carry0kg": (13.3, 15.4)}
    for name, (q2, q5) in found.items():
        err = _max_error(runs[name]) * 1e3
        assert err[1] == pytest.approx(q2, rel=0.1) and err[4] == pytest.approx(q5, rel=0.1), (name, err)


def test_one_robot_substep_is_converged(tmp_path):
    # The seed 004 scenarios step the robot with one RK4 step per 0.1 ms (substeps: 1), where the
    # robot FMU's default is 4. The step is set by the actuators' hydraulic stiffness, which
    # lives in their own FMUs; under torques held over the step the arm alone has no stiff
    # mode, and RK4's local error ~ (h / T)^5 with T ~ 0.1 s is ~1e-15 of the state. So 1, 2 and
    # 4 sub-steps must give the same run to round-off. Measured over the full 1 s (10 kg,
    # adaptive): 1 vs 4 and 2 vs 4 both differ by at most 3.1e-12 of a field's largest |value|
    # (the wrist joint 6, which moves 1.5e-6 rad), and 1 vs 2 by 2.1e-12: the same size, which
    # is the round-off of a changed order of operations. A visible truncation error would grow
    # 16 x from 2 to 1 sub-steps. Bound: 1e-10 of every field's largest |value| over 0.3 s.
    from cosim.metrics import compare_traces
    from cosim.runner import run
    from cosim.scenario import load_scenario

    traces = {}
    for n in (1, 4):
        scenario = load_scenario(str(SCENARIOS / "seed004_adaptive_10kg.yaml"),
                                 overrides=["run.stop_time=0.3", f"plants.robot.parameters.substeps={n}"])
        traces[n] = tmp_path / f"n{n}.mcap"
        assert run(scenario, out=str(traces[n])).status == "complete"
    rows = [r for r in compare_traces(traces[1], traces[4]) if r["topic"].startswith(("/plants/", "/controllers/"))]
    assert len(rows) > 50
    worst = {f"{r['topic']}.{r['field']}": r["max_abs"] / max(r["scale"], 1e-300) for r in rows}
    assert max(worst.values()) < 1e-10, sorted(worst.items(), key=lambda kv: -kv[1])[:3]
    assert any(r["max_abs"] > 0.0 for r in rows)  # the parameter reached the FMU
