"""Seed 002 scenarios: base-sensor Cartesian admittance on the planar 3-DOF robot FMU (Fig. 6-8).

The scenarios (scenarios/seed002_planar3_fig{6,7,8}.yaml) run cosim.models' planar3 (link data
our choice, see cosim.models.planar3) in the robot FMU, its base F/T sensor F_base feeding
`cartesian_admittance`; a 1 N force step along +x at the tool at t = 0; Table III's impedance;
Table II's joint gains L (Fig. 6, 7) or H (Fig. 8); law (24) (Fig. 6) or (28) (Fig. 7, 8);
h = 0.5 ms for all three. Results and readings: docs/reproduction/notes/seed002.md.

Every scenario passes the checks; 0.3 s runs of Fig. 7 and Fig. 8 show the transient ordering
of L and H; full 3 s runs of Fig. 6 and Fig. 7 (6000 steps: about 3 s each on an idle machine,
25 s when both cores are busy) give the steady states.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
NAMES = ("seed002_planar3_fig6", "seed002_planar3_fig7", "seed002_planar3_fig8")
Q0 = np.array([-np.pi / 2, np.pi / 2, 0.0])        # the scenarios' start pose
KD = np.diag([100.0, 100.0, 10.0])                 # Table III stiffness (x, z, phi)
P_L = np.diag([5.0e3, 5.0e3, 1.0e3])               # Table II set "L", N.m/rad


def _series(path: Path, topic: str) -> dict[str, np.ndarray]:
    """Every field of one trace topic as arrays, and its times ``t`` (s)."""
    from cosim.trace import read_trace

    out: dict[str, list] = {"t": []}
    for _, log_ns, msg in read_trace(path, topics=[topic]):
        out["t"].append(log_ns * 1e-9)
        for k, v in msg.items():
            out.setdefault(k, []).append(v)
    return {k: np.array(v, dtype=float) for k, v in out.items()}


def _run(name: str, tmp_path: Path, overrides: tuple[str, ...] = ()) -> dict:
    """Run a scenario; t (s), the task pose (x, z, phi) from the start ``d`` and its error to the set-point
    ``e``, and the scenario, trace path and status."""
    from cosim.runner import run
    from cosim.scenario import load_scenario

    scenario = load_scenario(str(SCENARIOS / f"{name}.yaml"), overrides=overrides)
    out = tmp_path / f"{name}.mcap"
    result = run(scenario, out=str(out))
    assert result.status == "complete"
    return _poses(scenario, out, result.status)


def _poses(scenario, out: Path, status: str) -> dict:
    """`_run`'s dict from a scenario's trace."""
    adm = _series(out, "/controllers/adm")
    pose = np.column_stack([adm["p"], adm["phi"]])
    pose_d = np.column_stack([adm["p_d"], adm["phi_d"]])
    return {"t": adm["t"], "d": pose - pose[0], "e": pose - pose_d, "scenario": scenario, "trace": out,
            "status": status}


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """The full 3 s runs of Fig. 6 and Fig. 7, shared by the tests below (Fig. 8's is in the report's slow test).

    Fig. 6 runs in a `cosim run` process while Fig. 7 runs in this one: one run on each core.
    """
    import subprocess
    import sys

    from cosim.scenario import load_scenario
    from cosim.trace import trace_info

    folder = tmp_path_factory.mktemp("seed002")
    fig6 = SCENARIOS / "seed002_planar3_fig6.yaml"
    out6 = folder / "seed002_planar3_fig6.mcap"
    with (folder / "fig6.err").open("w+") as err:
        proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(fig6), "--out", str(out6),
                                 "--no-progress"], cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=err)
        try:
            runs = {"seed002_planar3_fig7": _run("seed002_planar3_fig7", folder)}
            code = proc.wait(timeout=600)
        finally:
            proc.kill()
            proc.wait()
        err.seek(0)
        assert code == 0, err.read()
    status = trace_info(out6).status
    assert status == "complete"
    runs["seed002_planar3_fig6"] = _poses(load_scenario(str(fig6)), out6, status)
    return runs


def eq26_displacement(P: np.ndarray) -> np.ndarray:
    """Steady displacement of law (24) for 1 N along x: Kd^-1 F + J P^-1 J^T F (eq. 26, first order)."""
    from cosim.models import planar3, tool_frame_id

    model = planar3()
    data = model.createData()
    pin.computeJointJacobians(model, data, Q0)
    pin.framesForwardKinematics(model, data, Q0)
    J = pin.getFrameJacobian(model, data, tool_frame_id(model), pin.LOCAL_WORLD_ALIGNED)[[0, 2, 4]]
    F = np.array([1.0, 0.0, 0.0])
    return np.linalg.solve(KD, F) + J @ np.linalg.solve(P, J.T @ F)


@pytest.mark.parametrize("name", NAMES)
def test_scenario_checks(name):
    """Each scenario passes the scenario and wiring checks (`cosim check`)."""
    from cosim.scenario import load_scenario
    from cosim.wiring import build_wiring, resolve_system

    scenario = load_scenario(str(SCENARIOS / f"{name}.yaml"))
    wiring = build_wiring(scenario, resolve_system(scenario))
    assert len(wiring.controllers) == 1
    assert scenario.run.h_ns == 500_000


def test_higher_joint_gains_shrink_the_transient_in_z_and_phi_fig_8(tmp_path):
    # Fig. 7 vs Fig. 8 (law 28): the z and phi motion during the x step comes from the non-ideal
    # joint loop. Expected from the design, not from a run: the joint loop's error is the torque
    # it must produce over its stiffness P, and set H is 10 x set L (Table II), so z, phi and
    # |pose - set-point| shrink about 10 x (found 5.8e-5 -> 5.8e-6 m, 1.06e-4 -> 1.07e-5 rad).
    # Asserted: at least 5 x (the loop's damping D grows only with sqrt(P), so the ratio is not
    # exactly 10). Over the first 0.3 s (z peaks at about 0.22 s). x itself follows the desired
    # response in both: the two x differ by less than 5 % of the 1 cm step at 0.3 s.
    low = _run("seed002_planar3_fig7", tmp_path, ("run.stop_time=0.3",))
    high = _run("seed002_planar3_fig8", tmp_path, ("run.stop_time=0.3",))
    dev_low, dev_high = (np.abs(r["d"][:, 1:]).max(axis=0) for r in (low, high))
    err_low, err_high = (np.abs(r["e"][:, 1:]).max(axis=0) for r in (low, high))
    assert np.all(dev_high < dev_low / 5.0)
    assert np.all(err_high < err_low / 5.0)
    assert abs(low["d"][-1, 0] - high["d"][-1, 0]) < 5e-4


def test_law_24_ends_at_eq_26_fig_6(full):
    # Law (24) with set L: the tool ends at Kd^-1 F + J P^-1 J^T F = (10.050e-3 m, -6.0e-5 m,
    # 1.0e-4 rad) (eq. 26), not at the 1 cm of Kd^-1 F. Found at 3 s: (10.051e-3, -6.10e-5,
    # 9.34e-5). Tolerances: x 2e-6 m (the joint springs add 5e-5 m, so the test tells the laws
    # apart 25 times over); z 3e-6 m; phi 1e-5 rad (phi's desired mode, e^-t, still has 5 % of its
    # excursion at 3 s, and g_b is taken at q, not q_d: second-order differences of ~7 %).
    r = full["seed002_planar3_fig6"]
    expected = eq26_displacement(P_L)
    assert np.all(np.abs(r["d"][-1] - expected) < [2e-6, 3e-6, 1e-5]), (r["d"][-1], expected)
    assert r["d"][-1, 0] - 0.01 > 4e-5  # the steady-state error the correction removes


def test_law_28_ends_at_one_centimetre_fig_7(full):
    # Law (28) (K' from eq. 27 to first order): 1 N / 100 N/m = 1 cm in x, z and phi back to
    # zero. Found at 3 s: (10.001e-3 m, -5e-8 m, -1.07e-5 rad). Tolerances: x 2e-6 m (law 24 is
    # 5e-5 m off), z 1e-6 m (law 24: 6e-5 m), phi 2e-5 rad (law 24: 9e-5 rad; the residual is
    # second order: J_b^-T(q_d) puts the force's lever arm at the set-point, not at the tool).
    r = full["seed002_planar3_fig7"]
    assert np.all(np.abs(r["d"][-1] - [0.01, 0.0, 0.0]) < [2e-6, 1e-6, 2e-5]), r["d"][-1]


# ---- the report's claims (scenarios' report: sections) and where their expected values come from

ROBOT = ("seed002_planar3_fig6", "seed002_planar3_fig7", "seed002_planar3_fig8")
MD, DD = 5.0, 31.3          # Table III, x axis: kg, N s/m (KD[0, 0] the stiffness)


def desired_step_info(band: float = 0.02) -> dict:
    """python-control's step_info of the desired impedance x / F = 1 / (Md s^2 + Dd s + Kd) (Table III)."""
    import control

    return control.step_info(control.tf([1.0], [MD, DD, KD[0, 0]]), SettlingTimeThreshold=band)


def independent_expected(name: str, metric: str) -> float:
    """The value a claim of scenario `name` on `metric` must be near, computed here without cosim's run."""
    zeta = DD / (2.0 * np.sqrt(MD * KD[0, 0]))
    if metric == "step_x overshoot":                      # closed form of the 2nd-order step
        return float(np.exp(-np.pi * zeta / np.sqrt(1.0 - zeta ** 2)))
    if metric == "step_x settling_time":
        return float(desired_step_info()["SettlingTime"])
    if name == "seed002_planar3_fig6":                    # law (24): eq. 26
        return float(eq26_displacement(P_L)[{"moved_x change": 0, "moved_z change": 1}[metric]])
    return {"moved_x change": 1.0 / KD[0, 0], "moved_z change": 0.0}[metric]   # law (28): Kd^-1 F


def test_desired_model_closed_form_is_python_control_s():
    # The two independent routes to the desired response agree: the closed-form overshoot of a
    # damped 2nd-order system and python-control's step_info (its Overshoot is in per cent).
    zeta = DD / (2.0 * np.sqrt(MD * KD[0, 0]))
    assert zeta == pytest.approx(0.70, abs=1e-3)     # Table III's zeta = 0.70 checks the reading
    assert desired_step_info()["Overshoot"] / 100.0 == pytest.approx(independent_expected("", "step_x overshoot"),
                                                                     rel=1e-3)


@pytest.mark.parametrize("name", ROBOT)
def test_report_expected_values_are_computed_independently(name):
    """Every expected value in the scenario's report: is the one computed here (to its printed digits)."""
    from cosim.scenario import load_scenario

    claims = [c for c in load_scenario(str(SCENARIOS / f"{name}.yaml")).report.claims if c.expected]
    assert len(claims) >= 3
    for c in claims:
        want = independent_expected(name, c.metric)
        assert c.expected[1] == pytest.approx(want, rel=1e-3, abs=1e-7), (c.metric, c.expected, want)


@pytest.mark.parametrize("name", ["seed002_planar3_fig6", "seed002_planar3_fig7"])
def test_report_claims_hold(full, name):
    # The report's table for Fig. 6 and 7 from the shared full runs: each claim's tolerance is
    # in its scenario with its reason (the transient: 10 % of the desired model's overshoot and
    # settling time; the end values: tolerances of the order of eq. 26's correction / 25).
    # Found: overshoot 0.0459 / 0.0466 (desired 0.0460), settling 1.336 / 1.334 s (1.3375 s).
    from cosim.metrics import evaluate_metrics
    from cosim.report import judge_claim

    r = full[name]
    verdict = evaluate_metrics(r["scenario"], r["trace"])
    rows = [judge_claim(c, scenario=name, status=r["status"], verdict=verdict) for c in r["scenario"].report.claims]
    assert {row.verdict for row in rows} <= {"pass", "shown"}, [(row.claim, row.reason) for row in rows]
    assert sum(row.verdict == "pass" for row in rows) == 4


def test_eq9_equals_eq10_on_the_robot_fmu(tmp_path):
    # Eq. 9 and 10 of the one-DOF model (F_b = F_ext - M x'' = -F) in the multi-body case, on the
    # robot FMU's base sensor along 0.3 s of Fig. 6 (every step recorded):
    # - eq. 9's form: F_b = F_ext + m g - m a_c, moments about the base origin with the rate of the
    #   centroidal angular momentum: Newton-Euler of the whole arm, computed here by pinocchio's
    #   centroidal functions from the FMU's q, qd, qdd (the FMU itself runs a recursive RNEA);
    # - eq. 10's form: the base moment about joint 1's axis (y, through the origin) is the
    #   reaction -tau_1 of the first actuator (no joint friction in these scenarios).
    # A trace sample k holds the outputs at t_k and the inputs applied from t_k on, so F_base[k]
    # goes with tau[k-1] and F_ext[k-1]. Tolerance 1e-9 of the 29 N largest component: the two
    # computations differ only by rounding (found 1.4e-14 N and 2.7e-15 N m).
    from cosim.models import planar3

    r = _run("seed002_planar3_fig6", tmp_path, ("run.stop_time=0.3", "record.every=1"))
    robot = _series(r["trace"], "/plants/robot")
    model = planar3()
    data = model.createData()
    mass, g = pin.computeTotalMass(model), model.gravity.linear
    worst9 = worst10 = 0.0
    for k in range(1, len(robot["t"])):
        q, v, a = robot["q"][k], robot["qd"][k], robot["qdd"][k]
        f_ext, tau, f_base = robot["F_ext"][k - 1], robot["tau"][k - 1], robot["F_base"][k]
        c = pin.centerOfMass(model, data, q, v, a).copy()
        a_c = data.acom[0].copy()
        pin.computeCentroidalMomentumTimeVariation(model, data, q, v, a)
        force = f_ext[:3] + mass * g - mass * a_c
        moment = (np.cross(robot["p"][k], f_ext[:3]) + f_ext[3:] + np.cross(c, mass * (g - a_c))
                  - data.dhg.angular)
        worst9 = max(worst9, float(np.abs(f_base - np.r_[force, moment]).max()))
        worst10 = max(worst10, abs(f_base[4] + tau[0]))
    scale = float(np.abs(robot["F_base"]).max())
    assert scale > 20.0                      # the arm's weight, 3 kg * 9.81: the check is not of zeros
    assert worst9 < 1e-9 * scale and worst10 < 1e-9 * scale, (worst9, worst10)


@pytest.fixture(scope="module")
def one_dof(tmp_path_factory):
    """The one-DOF model of Section III pushed and pulled (scenarios/seed002_1dof_passivity.yaml)."""
    from cosim.runner import run
    from cosim.scenario import load_scenario

    scenario = load_scenario(str(SCENARIOS / "seed002_1dof_passivity.yaml"))
    out = tmp_path_factory.mktemp("seed002_1dof") / "run.mcap"
    result = run(scenario, out=str(out))
    assert result.status == "complete"
    params = dict(scenario.controllers[0].parameters)
    return {"scenario": scenario, "trace": out, "status": result.status, "mass": _series(out, "/plants/mass"),
            "adm": _series(out, "/controllers/adm"), "p": {k: params[k] for k in ("M", "Md", "Dd", "Kd", "P", "D")}}


def test_eq9_equals_eq10_on_the_one_dof_model(one_dof):
    # Eq. 9, F_b = F_ext - M x'', equals eq. 10, F_b = -F (the actuator force the controller
    # sent), on mass1d. x'' here is not the FMU's own a: it is (v[k+1] - v[k]) / h from the
    # recorded velocity, which is exact for a point mass whose forces are held over the step, and
    # F_b at t_{k+1} is computed with the inputs of step k. Tolerance 1e-9 N (rounding of the
    # difference: found 1.7e-13 N for eq. 9, 1e-16 N for eq. 10) against forces of 1 N.
    m, adm, M = one_dof["mass"], one_dof["adm"], one_dof["p"]["M"]
    x_dd = np.diff(m["v"]) / np.diff(m["t"])
    assert np.abs(m["F_b"][1:] - (m["F_ext"][:-1] - M * x_dd)).max() < 1e-9
    assert np.abs(m["F_b"][1:] + adm["F"][:-1]).max() < 1e-9
    assert np.abs(m["F_b"]).max() > 0.5


def test_passivity_storage_function_one_dof(one_dof):
    # Section III's storage function V = 1/2 M v^2 + 1/2 (Md - M) v_d^2 + 1/2 P (x - x_d)^2
    # + 1/2 Kd (x_d - x0)^2 and its derivative dV/dt = -Dd v_d^2 - D (v - v_d)^2 + v F_ext,
    # integrated along the recorded run (trapezoid, 1 ms): V(t) - V(0) = E(t) - Diss(t), with
    # E = integral of F_ext v (energy in) and Diss >= 0. Checked:
    # - the balance to 2 % of the largest E: the controller is sampled (1 ms, F held), and the
    #   first-order effect of that on the position loop's energy is omega h / 2 with
    #   omega = sqrt(P / M) = 50 rad/s: 2.5 % (found 0.11 %);
    # - passivity: V(t) - V(0) <= E(t) at every sample, to 1e-6 J (rounding, against E's 32 mJ);
    # - the user giving way (1 N -> 0.5 N at 2 s) really takes energy out: statically, the springs
    #   (Kd in series with P) return 0.5 N * (1 - 0.5) N / K = 2.5 mJ of the 10 mJ put in, so E
    #   falls by more than a fifth of its peak, and the inequality is tested where an active
    #   loop would break it.
    m, adm, p = one_dof["mass"], one_dof["adm"], one_dof["p"]
    x, v, f_ext, x_d, v_d = m["x"], m["v"], m["F_ext"], adm["x_d"], adm["v_d"]
    V = (0.5 * p["M"] * v ** 2 + 0.5 * (p["Md"] - p["M"]) * v_d ** 2 + 0.5 * p["P"] * (x - x_d) ** 2
         + 0.5 * p["Kd"] * x_d ** 2)
    h = float(np.diff(m["t"]).mean())

    def integral(y):
        return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * h)])

    E = integral(np.r_[0.0, f_ext[:-1]] * v)        # F_ext[k - 1] acted up to t_k
    diss = integral(p["Dd"] * v_d ** 2 + p["D"] * (v - v_d) ** 2)
    assert np.abs(V - V[0] - E + diss).max() < 0.02 * E.max()
    assert np.all(V - V[0] <= E + 1e-6)
    assert E.max() - E[-1] > E.max() / 5


def test_report_claims_hold_one_dof(one_dof):
    """The one-DOF scenario's report claims (the passivity bound) hold on its full run."""
    from cosim.metrics import evaluate_metrics
    from cosim.report import judge_claim

    verdict = evaluate_metrics(one_dof["scenario"], one_dof["trace"])
    rows = [judge_claim(c, scenario="seed002_1dof_passivity", status=one_dof["status"], verdict=verdict)
            for c in one_dof["scenario"].report.claims]
    assert "fail" not in {row.verdict for row in rows}, [(row.claim, row.reason) for row in rows]
