"""Seed 003 scenarios: hybrid position/force control of the PUMA 560 on the flexible beam FMU.

scenarios/seed003_conventional.yaml: conventional hybrid control (eq. 6 decoupling, LQR
position loop, PI force loop), started in contact at the 20 N static equilibrium, contact
damping 1000 N s/m, ki = 0.5 1/s (below the Routh bound 4 c_b / m_eff = 0.83 1/s of the beam's
own damping). scenarios/seed003_sac.yaml: the adaptive (SAC) case on the bonded contact of the
paper's eq. 16-17 plant, with a parallel feed-forward compensator (D_p = 2, washout 1 s; not in
the paper; a departure). scenarios/seed003_sac_paper.yaml: eq. 24-25 exactly as printed, which
diverge. scenarios/seed003_sac_speed.yaml: the compensated law with a 1 cm position step, for
the claim that the force loop is faster than the position loop. All at h = 2 ms, x_c = 0.2 m,
f_d = 20 N. Why, and what was tried: docs/seed003_hybrid.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
NAMES = ("seed003_conventional", "seed003_sac", "seed003_sac_paper", "seed003_sac_speed")
F_D, X_C = 20.0, 0.2  # N, m (seed 003)


def _run(name: str, tmp_path: Path, overrides: tuple[str, ...] = (), *, gains: bool = False
         ) -> tuple[str, dict[str, np.ndarray]]:
    """Run a scenario; return its status and t (s), f_n (N), x_c (m) (and k) as hyb saw them."""
    from cosim.errors import Diverged
    from cosim.runner import run
    from cosim.scenario import load_scenario
    from cosim.trace import read_trace

    scenario = load_scenario(str(SCENARIOS / f"{name}.yaml"), overrides=overrides)
    out = tmp_path / f"{name}.mcap"
    try:
        status = run(scenario, out=str(out)).status
    except Diverged:
        status = "diverged"
    t, f, xc, k = [], [], [], []
    for _, log_ns, msg in read_trace(out, topics=["/controllers/hyb"]):
        t.append(log_ns * 1e-9)
        f.append(msg["f_n"])
        xc.append(msg["x_c"])
        if gains:
            k.append(msg["k"])
    out_ = {"t": np.array(t), "f": np.array(f), "x_c": np.array(xc)}
    if gains:
        out_["k"] = np.array(k, dtype=float).reshape(-1, 4)
    return status, out_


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


@pytest.fixture(scope="module")
def sac_run(tmp_path_factory):
    """The shipped SAC scenario, 30 s (15 000 steps, about 10 s of wall time), run once."""
    return _run("seed003_sac", tmp_path_factory.mktemp("sac"), gains=True)


def test_sac_force_rises_smoothly_to_20_newton(sac_run):
    # Fig. 6(b), adaptive case: "the force response reaches its desired value smoothly".
    # Found: 19.11 N at 10 s, 19.97 N at 20 s, mean over 25-30 s 19.997 N (max deviation
    # 0.006 N), maximum 19.999 N (no overshoot), never more than 0.04 N below its running
    # maximum (the rise is monotonic up to that ripple), x_c within 2e-6 m of 0.2 m.
    # Asserted: the mean over the last 5 s within 0.05 N (0.25 %) of 20 N and every sample
    # there within 0.1 N; no sample above 20.1 N; no dip of more than 0.2 N below the running
    # maximum (a ringing force, as the conventional controller's, dips by several newtons);
    # the force follows y_m / x_c in the mean: above 19 N from 10 s on, delayed by the PFC's
    # tau_p (1 + D_p) = 3 s; x_c within 1e-4 m of 0.2 m throughout.
    status, r = sac_run
    assert status == "complete" and r["t"][-1] == pytest.approx(30.0)
    late = _window(r, 25.0, 30.0)
    assert abs(r["f"][late].mean() - F_D) < 0.05
    assert np.abs(r["f"][late] - F_D).max() < 0.1
    assert r["f"].max() < F_D + 0.1
    assert (np.maximum.accumulate(r["f"]) - r["f"]).max() < 0.2
    assert r["f"][_window(r, 10.0, 30.0)].min() > 19.0
    assert np.abs(r["x_c"] - X_C).max() < 1e-4


def test_sac_gains_converge(sac_run):
    # Fig. 7: the adaptive gains converge. Found: k = (-0.476, 0.762, 0.498, 0.238) at 30 s,
    # k_e and k_x2 constant after 10 s, k_x1 and k_u moving by 1.3e-3 and 2.6e-4 over the
    # last 10 s. In steady state eq. 16-17 has DC gain 1 (torque = u2) and x_m = (u_m, 0),
    # so the ideal gains satisfy k_x1 + k_u = 1 (found 0.99994). Asserted: every gain
    # bounded by 2 over the run, changes over the last 10 s below 5e-3, k_x1 + k_u within
    # 1 % of 1, and k_e < 0 (negative error feedback, eq. 25 with e_y = y_a - y_m).
    _, r = sac_run
    k = r["k"]
    assert np.abs(k).max() < 2.0
    late = k[_window(r, 20.0, 30.0)]
    assert np.abs(late[-1] - late[0]).max() < 5e-3
    assert k[-1, 1] + k[-1, 3] == pytest.approx(1.0, abs=0.01)
    assert k[-1, 0] < 0.0


def test_the_papers_law_as_printed_diverges(tmp_path):
    """Eq. 24-25 exactly (scenarios/seed003_sac_paper.yaml: D_p = tau_p = sigma = 0) diverge.

    The reason, checked here and in test_frozen_gains_bound_of_the_sampled_chain: eq. 25 makes
    k_e' = -Gamma_e e_y^2 <= 0, so k_e only grows in magnitude (asserted: it never increases,
    to rounding); the sampled chain with a constant k_e is stable only above a bound (between
    -2 and -4 with the scenario's Jacobi plant coupling); k_e passes it (found: -3 at 0.34 s)
    and the run leaves the 500 N bound soon after (found: 0.458 s, k_e = -39 at 0.44 s).
    Asserted: diverged within 1 s, k_e monotone, below -4 before the end.
    """
    status, r = _run("seed003_sac_paper", tmp_path, gains=True)
    assert status == "diverged"
    assert r["t"][-1] < 1.0
    k_e = r["k"][:, 0]
    assert np.all(np.diff(k_e) <= 1e-12)
    assert k_e.min() < -4.0


@pytest.mark.slow
def test_frozen_gains_bound_of_the_sampled_chain(tmp_path):
    """Constant gains (Gamma ~ 0, k = (k_e, 0, 0, 1)) on the paper's chain, 5 s each: where does
    a fixed k_e stop being stable? (What eq. 25 drives k_e through; docs/seed003_hybrid.md.)

    Jacobi coupling (the scenario's): k_e = -2 decays (force range 15.2 N over 1-2 s, 9.1 N over
    4-5 s found), -4 grows (20.0 -> 112 N). Gauss-Seidel (the robot's new position reaches the
    beam within the step): -12 decays (6.8 -> 0.6 N), -30 diverges at 0.25 s. So the explicit
    coupling of the stiff bonded contact (50 kN/m) over one 2 ms step moves the bound from
    between -20 and -30 to between -2 and -4. Asserted: the range over 4-5 s below / above the
    one over 1-2 s, as found, and Gauss-Seidel at -30 diverged.
    """
    p = "controllers.hyb.parameters."

    def ranges(k_e, algorithm):
        status, r = _run("seed003_sac_paper", tmp_path, ("run.stop_time=5", f"run.algorithm={algorithm}",
                         f"{p}Gamma=[1e-12, 1e-12, 1e-12, 1e-12]", f"{p}k0=[{k_e}, 0.0, 0.0, 1.0]"))
        if status == "diverged":
            return status, np.inf
        return status, np.ptp(r["f"][_window(r, 4.0, 5.0)]) / np.ptp(r["f"][_window(r, 1.0, 2.0)])

    assert ranges(-2.0, "jacobi")[1] < 1.0
    assert ranges(-4.0, "jacobi")[1] > 1.0
    assert ranges(-12.0, "gauss-seidel")[1] < 1.0
    assert ranges(-30.0, "gauss-seidel")[0] == "diverged"


@pytest.mark.slow
def test_the_force_loop_is_not_faster_than_the_position_loop(tmp_path):
    """Seed 003 Fig. 6: "the contact force responses faster than the relative position". The
    claim FAILS in this reproduction (the report says fail), and this test asserts that finding.

    scenarios/seed003_sac_speed.yaml (the compensated law, a departure) steps x_c^d by 1 cm and
    drives the force from 0 to 20 N in the same 30 s run. Position: its 2 % settling time is the
    LQR loop's, 1 / (s^2 + sqrt(3) s + 1) (eq. 9-15), computed here with python-control's
    step_info, to 5 % (the decoupling of eq. 6 is exact up to the one-period-late force term;
    4.26 s found against 4.35 s). Force: its 2 % settling time, by step_info on the trace,
    exceeds the position's (12.4 s found: the force follows the reference model, which is the
    position loop itself (eq. 21), and the PFC's washout adds about tau_p (1 + D_p) = 3 s).
    """
    import control

    status, r = _run("seed003_sac_speed", tmp_path)
    assert status == "complete"
    closed_form = control.step_info(control.tf([1.0], [1.0, np.sqrt(3.0), 1.0]), SettlingTimeThreshold=0.02)
    pos = control.step_info(r["x_c"] - X_C, r["t"], yfinal=0.01, SettlingTimeThreshold=0.02)
    force = control.step_info(r["f"], r["t"], yfinal=F_D, SettlingTimeThreshold=0.02)
    assert pos["SettlingTime"] == pytest.approx(closed_form["SettlingTime"], rel=0.05)
    assert force["SettlingTime"] > pos["SettlingTime"]
    assert force["RiseTime"] > pos["RiseTime"]
    # the scenario's report states the closed form it is judged against
    import yaml

    claims = yaml.safe_load((SCENARIOS / "seed003_sac_speed.yaml").read_text())["report"]["claims"]
    assert claims[0]["expected"]["value"] == pytest.approx(closed_form["SettlingTime"], rel=1e-3)
    assert claims[1]["tolerance"]["max"] == pytest.approx(closed_form["SettlingTime"], rel=1e-3)


def test_regression_the_sampled_chain_is_unstable_at_the_soft_end(tmp_path):
    # Records a limit found (docs/reproduction/notes.md): moved so that x_c = 0.45 m, the
    # decoupled tool's effective mass m2 / x_c^2 is 2.5 kg (12.5 kg at 0.2 m) and the one-period-
    # late force feedback of eq. 8's decoupling through the contact damper destabilises the loop
    # even with FIXED gains (k = (0, 0, 0, 1): u2 = u_m, Gamma ~ 0), i.e. without any adaptation.
    # Found: diverged at 2.2 s. Asserted: diverged within 5 s. If this starts to pass to the end,
    # the chain has changed: rerun the soft-end cases of the docs.
    origin = f"[{0.3922143 - 0.45:.7f}, 0.1501, 0.5607056]"
    p = "controllers.hyb.parameters."
    status, r = _run("seed003_sac", tmp_path, (
        "run.stop_time=5", f"plants.beam.parameters.origin={origin}", f"{p}origin={origin}", f"{p}x_c_d=0.45",
        f"{p}Gamma=[1e-12, 1e-12, 1e-12, 1e-12]", f"{p}k0=[0.0, 0.0, 0.0, 1.0]"))
    assert status == "diverged"
    assert r["t"][-1] < 5.0
    assert abs(r["x_c"][0] - 0.45) < 1e-6
