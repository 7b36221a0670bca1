"""Seed 004 scenarios: decentralized control with payload estimation of the 6-DOF hydraulic arm.

Plant: the robot FMU (hydraulic6) driven through its joint torques by six actuator FMUs in
mode 1 (order-3 servovalve actuators of eq. 1, integrating their load pressures), macro step
0.1 ms; controller `decentralized` every 1 ms. Motion: the tool along the straight line
A = (0, 1.14, 1.342) m -> B = (-0.31, 1.14, 1.65) m in T = 0.8 s, triangular velocity
profile, then 0.2 s of hold. Four scenarios: adaptive with 10 kg and with 0 kg (estimate
starting at 0 kg), fixed gains and nominal control for 0 kg carrying 10 kg, fixed for 10 kg
carrying 0 kg. Each run is 10000 steps, 3-5 s with the controller's gain design.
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
    """Run a scenario; return t (s), q, q_nom (rad or m), theta (kg) and the tool position (m)."""
    from cosim.orchestrator import run
    from cosim.scenario import load_scenario
    from cosim.trace import read_trace

    scenario = load_scenario(str(SCENARIOS / f"{name}.yaml"))
    out = tmp_path / f"{name}.mcap"
    assert run(scenario, out=str(out)).status == "complete"
    rows: dict[int, dict[str, dict]] = {}
    for topic, log_ns, msg in read_trace(out, topics=["/plants/robot", "/controllers/dec"]):
        rows.setdefault(log_ns, {})[topic] = msg
    ts = sorted(k for k, v in rows.items() if len(v) == 2)
    robot = [rows[k]["/plants/robot"] for k in ts]
    dec = [rows[k]["/controllers/dec"] for k in ts]
    return {"t": np.array(ts) * 1e-9, "q": np.array([m["q"] for m in robot]),
            "q_nom": np.array([m["q_nom"] for m in dec]), "theta": np.array([m["theta"] for m in dec]),
            "p": np.array([m["p"] for m in robot])}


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
    # Adaptive gains and estimated payload: found max |q - q_nom| over the 1 s run 0.86 mrad
    # (joint 5, 10 kg) and 0.16 mrad (0 kg); joint 3 0.02 mm; the tool ends within 0.02 mm of B.
    # Bounds: 2 mrad and 0.1 mm for the joints, 0.1 mm for the tool at B (the paper's Fig. 3-4
    # show tracking errors of the order of 1e-3 rad with adaptation; its plots are not
    # readable to more than that).
    r = runs[name]
    err = _max_error(r)
    assert err[REVOLUTE].max() < 2e-3
    assert err[2] < 1e-4
    np.testing.assert_allclose(r["p"][-1], [-0.31, 1.14, 1.65], atol=1e-4)


def test_fixed_gains_for_the_wrong_payload_miss(runs):
    # Fixed gains and nominal control designed for 0 kg carrying 10 kg: found 33.6 mrad (joint 5)
    # and 15.6 mrad (joint 2) over the 1 s run, the tool 17 mm below B at the end; designed for
    # 10 kg carrying nothing: 15.4 mrad (joint 5), 14 mm above B. Asserted: both miss by more than 10 mrad, at least 10x the adaptive runs' error.
    for fixed, adaptive in (("seed004_fixed0_carry10kg", "seed004_adaptive_10kg"),
                            ("seed004_fixed10_carry0kg", "seed004_adaptive_0kg")):
        worst_fixed = _max_error(runs[fixed])[REVOLUTE].max()
        assert worst_fixed > 1e-2
        assert worst_fixed > 10.0 * _max_error(runs[adaptive])[REVOLUTE].max()


def test_payload_estimate_converges(runs):
    # Eq. (18)-(19) with a = 1 from theta = 0: at rest the scalar Kaczmarz step solves the static
    # torque balance at once (theta = 10.0 kg at the first sample); it dips to 9.35 kg (6.5 %)
    # for a few ms after the acceleration reversal at 0.4 s, where the nominal acceleration
    # jumps, and is 10.0 at 1 s. The paper reports about 10 % at the reversal.
    # Asserted: within 1 % of 10 kg by 0.1 s; within 10 % from then on; within 1 % at the end.
    # With no payload the estimate must stay near zero (found at most 0.06 kg): below 0.5 kg.
    r = runs["seed004_adaptive_10kg"]
    after = r["t"] >= 0.1
    assert abs(r["theta"][np.searchsorted(r["t"], 0.1)] - 10.0) < 0.1
    assert np.all(np.abs(r["theta"][after] - 10.0) < 1.0)
    assert abs(r["theta"][-1] - 10.0) < 0.1
    assert np.abs(runs["seed004_adaptive_0kg"]["theta"]).max() < 0.5
