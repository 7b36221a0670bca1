"""Seed 000 scenarios on the PUMA 560: AOB force step, stiffness mismatch, adaptation.


Numbers (docs/reproduction/notes.md): h = 2 ms, Td = 3h on the links
from robot and sensor to the aob, 1 N step at t = 0, AOB designed for 100 N/m,
Q = diag(1e-9, 1e-12 x4, Qp = 1e-3), R = 85 (the readings of docs/controllers_aob.md;
every number below was measured again after Qp went from 1e-5 to 1e-3).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import control

from cosim.wiring import resolve_system

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
H = 0.002
F_D = 1.0  # N
NAMES = ("seed000_puma_force_step", "seed000_puma_mismatch", "seed000_puma_adaptation", "seed000_puma_approach",
         "seed000_puma_measured_cancel")


def _run(name: str, tmp_path: Path, overrides: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Run a scenario; return the contact force f_n[1] (N), wrist position p (m) and aob outputs."""
    from cosim import trace
    from cosim.runner import run
    from cosim.scenario import load_scenario

    scenario = load_scenario(str(SCENARIOS / f"{name}.yaml"), overrides=overrides)
    out = tmp_path / f"{name}.mcap"
    result = run(scenario, out=str(out))
    assert result.status == "complete"
    f, p, ks = [], [], []
    for topic, _, msg in trace.read_trace(out, topics=["/plants/env", "/plants/robot", "/controllers/aob"]):
        if topic == "/plants/env":
            f.append(msg["f_n"][0])
        elif topic == "/plants/robot":
            p.append(msg["p"])
        else:
            ks.append(msg["Ks_hat"][0])
    return {"f": np.array(f), "p": np.array(p), "Ks_hat": np.array(ks)}


def settling_time(y: np.ndarray, target: float, h: float, band: float = 0.05) -> float:
    """Time (s) after which y (sampled every h from t = 0, a step from 0) stays within band * |target|.

    python-control's step_info on the recorded samples, not cosim.metrics (which wraps it for
    the scenarios' metrics: the test measures with the library, not with the code under test).
    """
    t = np.arange(len(y)) * h
    return float(control.step_info(y, t, yfinal=target, SettlingTimeThreshold=band)["SettlingTime"])


@pytest.mark.parametrize("name", NAMES)
def test_scenario_wires_and_checks(name):
    """Every scenario passes the scenario and wiring checks (with the unit spelling patched)."""
    from cosim.scenario import load_scenario
    from cosim.wiring import build_wiring

    scenario = load_scenario(str(SCENARIOS / f"{name}.yaml"))
    wiring = build_wiring(scenario, resolve_system(scenario))
    # the three Td links of the force loop: 3 steps of 2 ms each
    delays = [c.link.min_delay_steps(scenario.run.h_ns) for c in scenario.connections if c.link is not None]
    assert delays == [3, 3, 3]
    assert len(wiring.controllers) == 2


def test_cosim_check_passes_unpatched():
    from cosim.cli import main

    assert main(["check", str(SCENARIOS / "seed000_puma_force_step.yaml")]) == 0


def test_matched_force_step_settles_in_five_tau(tmp_path):
    """Matched plant (100 N/m): no overshoot, 5 % settling about 5 tau = 0.375 s (Section 6).

    Tolerance 10 % of 0.375 s: the design model (eq. 13) neglects that the spring acts on
    the robot at once while the command that cancels it (F = Lambda a + f_hat) arrives Td
    later, and the AOB's online Kalman gains start from P0 = Q; the unit-mass test of
    tests/test_aob.py finds 0.358-0.362 s, this run 0.364 s (the same with Qp = 1e-5: on
    the matched plant the observer error stays near zero, so Q barely matters). Steady
    state: within 1 % of 1 N at 1 s (the response is critically damped, so it creeps
    in; 0.997 N is found, peak = final value, no overshoot).
    """
    r = _run("seed000_puma_force_step", tmp_path)
    f = r["f"]
    assert f.max() < F_D * 1.01
    ts = settling_time(f, F_D, H)
    assert abs(ts - 0.375) < 0.1 * 0.375, ts
    assert abs(f[-1] - F_D) < 0.01 * F_D
    # y and z are force-controlled at 0 N in free space: they barely move (< 0.1 mm)
    assert np.max(np.abs(r["p"][:, 1:] - r["p"][0, 1:])) < 1e-4


@pytest.mark.parametrize("preset, K, peak_min, ts2_max", [(1, 300.0, 1.5, 3.5), (2, 3000.0, 4.0, 1.6),
                                                            (3, 6000.0, 4.0, 1.45)])
def test_regression_table1_objects_converge_when_f_hat_cancels_the_contact(tmp_path, preset, K, peak_min, ts2_max):
    """Sponge, book and desk with the 100 N/m design, the shipped chain: the force overshoots
    but converges. NOT the paper's claim (Fig. 4: book and desk unstable without adaptation),
    and not asserted as if it were: a regression test of the shipped scenario, whose robot is
    commanded F = Lambda a + f_hat with the AOB's estimate f_hat. Under a mismatch that estimate
    is the 100 N/m model's, not the measured force, so part of the real spring acts on the
    robot uncancelled and stiffens the loop. With the sensor's reading in its place (eq. 10's
    cancellation, the plant of the paper's analysis) book and desk bounce:
    test_with_the_measured_force_cancelled_the_loop_breaks_near_the_model_limit and
    docs/seed000_aob.md, which varies one difference at a time. Run for 5 s instead of the scenario's 3 s: the
    sponge creeps in slowly (2 % settling 3.16 s found; book 1.44 s, desk 1.28 s;
    with Qp = 1e-5 it was 1.94 / 0.70 / 0.67 s). ts2_max is the measured 2 % settling
    time plus about 10 %, a regression bound. The peak grows with the mismatch (2.15 /
    6.11 / 6.71 N found); peak_min states that the mismatch is visible.
    """
    r = _run("seed000_puma_mismatch", tmp_path, (f"plants.env.parameters.s1_preset={preset}", "run.stop_time=5.0"))
    f = r["f"]
    assert f.max() > peak_min * F_D
    assert settling_time(f, F_D, H, band=0.02) < ts2_max
    tail = f[-int(0.25 / H):]
    assert np.all(np.abs(tail - F_D) < 0.02 * F_D), (tail.min(), tail.max())
    # the penetration matches the object's stiffness: x = f / K
    x = r["p"][-1, 0] - r["p"][0, 0]
    assert abs(x - F_D / K) < 0.03 * F_D / K


def test_regression_far_beyond_the_desk_the_contact_is_lost(tmp_path):
    """At 30 000 N/m (dKs = 300 Ks) the force loop no longer holds contact: the tool bounces.

    The first contact overshoots and the contact force drops to 0 (loss of contact) more
    than once in 1 s (22 times found, 69 in 3 s; the same picture as with Qp = 1e-5); at
    20 000 N/m it still converges in the scenario's 3 s (not asserted here: see the docs).
    This limit is partly the explicit plant coupling at h = 2 ms (the contact force held
    over a macro step): with the plants stepped at 0.5 ms and the controllers every 4
    steps, 30 000 N/m holds and 60 000 N/m bounces (docs/reproduction/notes.md).
    """
    r = _run("seed000_puma_mismatch", tmp_path, ("plants.env.parameters.s1_preset=0",
                                                "plants.env.parameters.s1_K=30000.0", "run.stop_time=1.0"))
    f = r["f"]
    touching = f > 0.0
    lost = np.count_nonzero(touching[:-1] & ~touching[1:])  # contact -> free transitions
    assert lost >= 2
    assert np.max(np.abs(f[-int(0.25 / H):] - F_D)) > 0.2 * F_D


def test_adaptation_on_the_desk_lowers_the_peak_and_settles_sooner(tmp_path):
    """Eq. 61, 64-65 with the RLS estimate, desk (6000 N/m): compared with the same run
    without adaptation, the peak force is at most 70 % (3.75 N at 34 ms against 6.71 N at
    88 ms found: the first contact happens with the 100 N/m gains, before the estimate
    has data) and the 2 % settling time shorter (0.53 s against 1.28 s found); Ks_hat
    ends within 10 % of 6000 N/m (5543 N/m found: the RLS fits f = Ks x + c on samples
    delayed by Td). The adaptive run is the same as with Qp = 1e-5 to the digits shown;
    the run without adaptation settles later than it did (0.67 s then).
    """
    with_ = _run("seed000_puma_adaptation", tmp_path)
    without = _run("seed000_puma_adaptation", tmp_path, ("controllers.aob.parameters.adapt=false",))
    assert with_["f"].max() < 0.7 * without["f"].max()
    ts_with = settling_time(with_["f"], F_D, H, band=0.02)
    ts_without = settling_time(without["f"], F_D, H, band=0.02)
    assert ts_with < ts_without
    assert abs(with_["Ks_hat"][-1] - 6000.0) < 0.1 * 6000.0
    assert np.all(without["Ks_hat"] == 100.0)


def test_regression_free_space_approach_makes_contact_without_switching(tmp_path):
    """From 5 mm in front of the book, one controller for free space and contact (Section 6.1, 9).

    Found: contact at 0.118 s at 45 mm/s, a 4.15 N impact peak, no loss of contact after
    it, 2 % settling at 1.30 s (0.70 s with Qp = 1e-5). Asserted: contact within 0.3 s,
    never lost once made, and the force within 2 % of 1 N from 1.45 s on (the measured
    settling time plus about 10 %, a regression bound) to the end of the 2 s run.
    """
    r = _run("seed000_puma_approach", tmp_path)
    f = r["f"]
    first = int(np.argmax(f > 0.0))
    assert f[first] > 0.0 and first * H < 0.3
    assert np.all(f[first + 1:] > 0.0)
    assert settling_time(f, F_D, H, band=0.02) < 1.45


def test_ltf_splits_table1_as_the_paper_says():
    """Seed 000 Section 8.2: without adaptation the loop is stable on the sponge and unstable
    on the book and the desk (Table 1's 300, 3000, 6000 N/m against the design's 100 N/m).
    Checked on the eq. 13 model with the scenario's own AOB design (the readings of
    docs/controllers_aob.md): the critical mismatch from the closed-loop eigenvalues lies
    between the sponge's dKs (200 N/m) and the book's (2900 N/m). The paper's own number,
    ~800 N/m, is not reached (1124 N/m: test_regression_ltf_critical_mismatch; the report
    shows it as a fail)."""
    from controllers.aob_analysis import aob_params_from_scenario, critical_mismatch

    params = aob_params_from_scenario(str(SCENARIOS / "seed000_puma_mismatch.yaml"))
    crit = critical_mismatch(params)["from_eigenvalues"]
    assert 300.0 - 100.0 < crit < 3000.0 - 100.0


def test_regression_ltf_critical_mismatch():
    """The analysis of seed 000 eq. 47-57 on the scenario's own aob design: 1124 N/m.

    The code's own output (adopted reading, Qp = 1e-3; 3517 N/m with Qp = 1e-5); the paper
    prints ~800 N/m. Tolerance 0.5 %: the bisection resolves 0.1 N/m, and 0.5 % leaves room for
    rounding in the library design calls (acker, dlqe) while any change of reading or design
    (the neighbouring readings are 806, 2488 and 3517 N/m) fails it.
    """
    from controllers.aob_analysis import aob_params_from_scenario, critical_mismatch

    params = aob_params_from_scenario(str(SCENARIOS / "seed000_puma_mismatch.yaml"))
    assert params["Qp"] == pytest.approx(1e-3)  # the reading of docs/controllers_aob.md
    crit = critical_mismatch(params)["from_eigenvalues"]
    assert abs(crit - 1124.0) < 0.005 * 1124.0, crit


def _bounces(f: np.ndarray) -> int:
    """How often the contact was lost (contact -> free transitions of the force)."""
    touching = f > 0.0
    return int(np.count_nonzero(touching[:-1] & ~touching[1:]))


def test_with_the_measured_force_cancelled_the_loop_breaks_near_the_model_limit(tmp_path):
    """The experiment of docs/seed000_aob.md: scenarios/seed000_puma_measured_cancel.yaml cancels
    the contact force with the sensor's reading (eq. 10, the plant of the paper's analysis) and
    uses the steady Kalman gains the LTF assumes. Where the eq. 13 model goes unstable, the
    robot does too, within the contact's nonlinearity:

    the LTF of this design says Ks + dKs = 1224 N/m (computed here). At 0.7 times that
    (857 N/m) the force oscillation decays (its range over 3-4 s below a quarter of that over
    1-2 s; found 0.03 against 1.5 N for 800 N/m with online gains); at 1.5 times (1836 N/m) it
    does not: a sustained bounce, contact lost at least 5 times in 4 s (found 14 at 1800 N/m) and
    a range over 3-4 s above 1 N. Found between: 1250 and 1300 N/m decay slowly (8 s runs),
    1400 N/m bounces. Not asserted closer than 0.7 / 1.5: the contact is one-sided (a growing
    oscillation turns into a bounce of bounded amplitude), the robot's Lambda is not the unit
    mass, and the plants are coupled explicitly over each 2 ms step.
    """
    from controllers.aob_analysis import aob_params_from_scenario, critical_mismatch

    params = aob_params_from_scenario(str(SCENARIOS / "seed000_puma_measured_cancel.yaml"))
    limit = 100.0 + critical_mismatch(params)["from_eigenvalues"]
    assert limit == pytest.approx(1224.0, rel=0.01)
    env = "plants.env.parameters."
    for factor, stable in ((0.7, True), (1.5, False)):
        r = _run("seed000_puma_measured_cancel", tmp_path, (f"{env}s1_preset=0", f"{env}s1_K={factor * limit}",
                                                             "run.stop_time=4.0"))
        f, t = r["f"], np.arange(len(r["f"])) * H
        early, late = np.ptp(f[(t >= 1.0) & (t < 2.0)]), np.ptp(f[(t >= 3.0) & (t < 4.0)])
        if stable:
            assert late < 0.25 * early, (early, late)
        else:
            assert _bounces(f) >= 5 and late > 1.0, (_bounces(f), late)


@pytest.mark.slow
@pytest.mark.parametrize("override", ["connections[2].delay=0.006", "controllers.aob.parameters.kalman=steady",
                                      "plants.env.parameters.s1_D=20.0"])
def test_other_differences_do_not_destabilise_the_desk(tmp_path, override):
    """The other candidates of docs/seed000_aob.md, one at a time on the shipped chain (the
    desk, 6000 N/m, no adaptation): Td also on the contact path (env.F -> robot.F_ext), steady
    Kalman gains, contact damping 20 N s/m. None of them makes the loop unstable: the force is
    within 10 % of 1 N over the last 0.5 s of 3 s (found within 6 %) and the contact is lost at
    most once."""
    r = _run("seed000_puma_mismatch", tmp_path, ("plants.env.parameters.s1_preset=3", override))
    f = r["f"]
    assert np.all(np.abs(f[-int(0.5 / H):] - F_D) < 0.1 * F_D)
    assert _bounces(f) <= 1


def _free_space_closed_form(n_steps: int) -> dict[str, np.ndarray]:
    """Seed 000 eq. (44)-(46) for y_k = 0, on the design rebuilt in tests/test_analysis.py.

    With y = 0 the AOB's x_r recursion does not see p (u_k-1 = r - L_r x_r - p cancels the
    Gamma_r p of the prediction): x_r,k = (I - K_r C_r) ((Phi_r - Gamma_r L_r) x_r,k-1 +
    Gamma_r r), whose fixed point is eq. (44); p_k = p_k-1 - K_p C_r x_pred,k (eq. 45), and
    u_k = r - L_r x_r,k - p_k (eq. 46). Stepped here from x = 0 and no previous command (as the
    controller starts: its first prediction is 0) with the steady gains; returns p_k, u_k, the
    eq. 44 fixed point and eq. 45's increment at it.
    """
    from test_analysis import _paper_design

    Phi_n, Gamma_n, C_a, L, K = _paper_design(Ks=100.0, K2=80.0, tau=0.075, h=H, d=3, Q11=1e-9, Qii=1e-12,
                                              Qp=1e-3, R=85.0)
    m = Phi_n.shape[0] - 1
    Phi_r, Gamma_r, C_r, L_r, K_r, K_p = Phi_n[:m, :m], Gamma_n[:m], C_a[:m], L[:m], K[:m], K[m]
    r = L_r[0] * F_D  # r = L_r1 f_d (Fig. 2)
    IKC = np.eye(m) - np.outer(K_r, C_r)
    x_ss = np.linalg.solve(np.eye(m) - IKC @ (Phi_r - np.outer(Gamma_r, L_r)), IKC @ Gamma_r * r)  # eq. (44)
    x, p = np.zeros(m), 0.0
    ps, us = np.empty(n_steps), np.empty(n_steps)
    for k in range(n_steps):
        pred = (Phi_r - np.outer(Gamma_r, L_r)) @ x + Gamma_r * r if k else np.zeros(m)
        x, p = IKC @ pred, p - K_p * (C_r @ pred)  # eq. (31) with y = 0, split as eq. (44)-(45)
        ps[k], us[k] = p, r - L_r @ x - p  # eq. (46)
    return {"p": ps, "u": us, "x_ss": x_ss, "dp": -K_p * (C_r @ ((Phi_r - np.outer(Gamma_r, L_r)) @ x_ss + Gamma_r * r))}


def test_free_space_motion_follows_eq_44_to_46(tmp_path):
    """Seed 000 Section 6.1 run as a scenario (scenarios/seed000_free_space.yaml, 1 s, no contact)
    against eq. (44)-(46) computed in this file from the design rebuilt in test_analysis.py.

    p_hat and u: the same linear recursion, so to 1e-6 relative (rounding in the two designs:
    acker vs Ackermann's polynomial, dlqe vs solve_discrete_are, found 1e-9). The force estimate
    ends at eq. 44's x_r[0] (1e-6). p falls by the same amount every step once x_r has settled
    (the increments over the last 0.2 s within 1e-4 of eq. 45's and approaching it). The axis: v' = u + f_hat - K2 v
    (a = u - K2 v, F = M a + f_hat, M = 1), so with u rising by du per step the velocity rises by
    du / (h K2) per second (eq. 46: it "follows the input"); asserted to 0.1 % over the last 0.2 s
    (the ZOH lag of the unit mass is a constant offset, not a slope error).
    """
    from cosim import trace
    from cosim.runner import run
    from cosim.scenario import load_scenario

    scenario = load_scenario(str(SCENARIOS / "seed000_free_space.yaml"))
    out = tmp_path / "fs.mcap"
    assert run(scenario, out=str(out)).status == "complete"
    p, u, fh, v = [], [], [], []
    for topic, _, msg in trace.read_trace(out, topics=["/controllers/aob", "/plants/axis"]):
        if topic == "/controllers/aob":
            p.append(msg["p_hat"]), u.append(msg["u"]), fh.append(msg["f_hat"])
        else:
            v.append(msg["v"])
    p, u, v = np.array(p), np.array(u), np.array(v)
    cf = _free_space_closed_form(len(p))
    np.testing.assert_allclose(p, cf["p"], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(u, cf["u"], rtol=1e-6, atol=1e-9)
    assert fh[-1] == pytest.approx(cf["x_ss"][0], rel=1e-6, abs=1e-12)
    tail = slice(-int(0.2 / H), None)
    # x_r's slowest pole leaves 3e-5 of its transient at 1 s: the increments approach eq. 45's
    dp = np.diff(p)[tail]
    np.testing.assert_allclose(dp, cf["dp"], rtol=1e-4)
    assert abs(dp[-1] - cf["dp"]) < abs(dp[0] - cf["dp"])
    slope_v = np.polyfit(np.arange(v.size)[tail] * H, v[tail], 1)[0]
    assert slope_v == pytest.approx(-cf["dp"] / (H * 80.0), rel=1e-3)
    # the report's expected value is this closed form's p at the end of the run
    import yaml

    claims = yaml.safe_load((SCENARIOS / "seed000_free_space.yaml").read_text())["report"]["claims"]
    assert claims[0]["expected"]["value"] == pytest.approx(cf["p"][-1], rel=1e-7)
