"""Seed 003 scenarios: hybrid position/force control of the PUMA 560 on the flexible beam FMU.

scenarios/seed003_conventional.yaml: conventional hybrid control (eq. 6 decoupling, LQR
position loop, PI force loop), started in contact at the 20 N static equilibrium, contact
damping 1000 N s/m, ki = 0.5 1/s (below the Routh bound 4 c_b / m_eff = 0.83 1/s of the beam's
own damping). scenarios/seed003_sac.yaml: the adaptive (SAC) case, which diverges: NOT
reproduced. Both at h = 2 ms, x_c = 0.2 m, f_d = 20 N. Why, and what was tried:
docs/reproduction_seed002_004.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
NAMES = ("seed003_conventional", "seed003_sac")
F_D, X_C = 20.0, 0.2  # N, m (seed 003)


def _run(name: str, tmp_path: Path, overrides: tuple[str, ...] = ()) -> tuple[str, dict[str, np.ndarray]]:
    """Run a scenario; return its status and t (s), f_n (N), x_c (m) as hyb saw them."""
    from cosim.errors import Diverged
    from cosim.orchestrator import run
    from cosim.scenario import load_scenario
    from cosim.trace import read_trace

    scenario = load_scenario(str(SCENARIOS / f"{name}.yaml"), overrides=overrides)
    out = tmp_path / f"{name}.mcap"
    try:
        status = run(scenario, out=str(out)).status
    except Diverged:
        status = "diverged"
    t, f, xc = [], [], []
    for _, log_ns, msg in read_trace(out, topics=["/controllers/hyb"]):
        t.append(log_ns * 1e-9)
        f.append(msg["f_n"])
        xc.append(msg["x_c"])
    return status, {"t": np.array(t), "f": np.array(f), "x_c": np.array(xc)}


def _window(r: dict[str, np.ndarray], a: float, b: float) -> np.ndarray:
    return (r["t"] >= a) & (r["t"] <= b)


@pytest.mark.parametrize("name", NAMES)
def test_scenario_checks(name):
    """Each scenario passes the scenario and wiring checks (`cosim check`)."""
    from cosim.scenario import load_scenario
    from cosim.wiring import build_wiring, resolve_system

    scenario = load_scenario(str(SCENARIOS / f"{name}.yaml"))
    wiring = build_wiring(scenario, resolve_system(scenario))
    assert len(wiring.controllers) == 2
    assert scenario.run.h_ns == 2_000_000  # h = 2 ms (seed 003)


def test_conventional_hybrid_holds_20_newton_at_x_c_0_2(tmp_path):
    # 10 s (5000 steps, ~3 s). The force rings after the start (the free part of the beam is
    # released from a tip-load shape) and settles in a slowly decaying 0.5 Hz oscillation, the
    # conventional controller's "large oscillation" of Fig. 6(b). Found: mean over 8-10 s
    # 19.999 N, range 19.81-20.18 N; 2-4 s range 19.10-20.88 N; x_c within 1e-5 m of 0.2 m.
    # Asserted: the mean over the last 2 s within 0.05 N (0.25 %) of 20 N, every sample of the
    # last 2 s within 0.5 N, the oscillation's range at least halved from 2-4 s to 8-10 s, and
    # x_c within 1e-4 m of 0.2 m after 1 s (the position loop is decoupled from the force).
    status, r = _run("seed003_conventional", tmp_path)
    assert status == "complete"
    late, mid = _window(r, 8.0, 10.0), _window(r, 2.0, 4.0)
    assert abs(r["f"][late].mean() - F_D) < 0.05
    assert np.abs(r["f"][late] - F_D).max() < 0.5
    assert np.ptp(r["f"][late]) < 0.5 * np.ptp(r["f"][mid])
    assert np.abs(r["x_c"][_window(r, 1.0, 10.0)] - X_C).max() < 1e-4


def test_conventional_with_the_class_default_ki_is_unstable_on_the_beam(tmp_path):
    # The reason for ki = 0.5: with the tool moving with the beam, the PI force loop on the
    # decoupled tool (a pure inertia m_eff = m2 / x_c^2 = 12.5 kg) is stable only if the beam's
    # damping at x_c, c_b = 2 zeta k_point / w_1 = 2.6 N s/m, exceeds m_eff ki / 4 (Routh), i.e.
    # ki < 0.83 1/s. With ConventionalHybrid's default ki = 5 the 6.8 Hz mode must grow:
    # the force's range over 4-5 s is larger than over 1-2 s (found: about 4x after 5 s).
    status, r = _run("seed003_conventional", tmp_path, ("run.stop_time=5", "controllers.hyb.parameters.ki=5.0"))
    assert np.ptp(r["f"][_window(r, 4.0, 5.0)]) > 1.5 * np.ptp(r["f"][_window(r, 1.0, 2.0)])


def test_sac_hybrid_on_the_beam_is_not_reproduced(tmp_path):
    # Records the known failure (docs/reproduction_seed002_004.md): starting in touch with zero
    # force, SAC's torque loop is open at k = 0, the tool (a free inertia across the beam) leaves
    # the contact at 0.27 s, k_e winds up while it is open (-8.9 at 0.4 s) and the loop diverges
    # by 0.75 s. If this test fails because the run completes, the chain has been fixed: check
    # the force tracking and update the docs and this test.
    status, r = _run("seed003_sac", tmp_path)
    assert status == "diverged"
    assert r["t"][-1] < 1.5
    lost = np.nonzero((r["t"] > 0.05) & (r["f"] <= 0.0))[0]
    assert lost.size and r["t"][lost[0]] < 0.5  # the contact opens before the gains have adapted
