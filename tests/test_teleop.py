"""Tests of controllers.teleop: the virtual coupling of seed 001 Fig. 3."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave

from controllers.human import HumanArm
from controllers.teleop import TeleopMaster, TeleopSlave, coupling_force
from cosim.build import build_fmu

PAPER = {"Kv": 1000.0, "beta_p": 0.7}  # seed 001 Sec. V
TELEOP = Path(__file__).resolve().parents[1] / "scenarios" / "teleop_1dof.yaml"


def test_coupling_force_by_hand():
    # f = Kv (beta_p x_m - x_s) = 1000 (0.7 * 0.1 - 0.05) = 20 N
    assert coupling_force(0.1, 0.05, **PAPER) == pytest.approx(20.0, abs=1e-12)


def test_master_and_slave_forces_by_hand():
    master, slave = TeleopMaster(), TeleopSlave()
    master.reset({**PAPER, "beta_f": 0.5}, dt=1e-3)
    slave.reset({**PAPER, "B_s": 60.0}, dt=1e-3)
    F_m = master.step(0.0, {"x_m": 0.1, "x_s": 0.05})["F"]
    out = slave.step(0.0, {"x_m": 0.1, "x_s": 0.05, "v_s": 0.1})
    assert isinstance(F_m, float) and isinstance(out["F"], float)
    assert F_m == pytest.approx(-0.5 * 20.0, abs=1e-12)  # -beta_f f pulls the master back
    assert out["f"] == pytest.approx(20.0, abs=1e-12)
    assert out["F"] == pytest.approx(20.0 - 60.0 * 0.1, abs=1e-12)  # f - B_s v_s


def test_several_axes_at_once():
    master, slave = TeleopMaster(), TeleopSlave()
    master.reset({"n": 3, "Kv": 100.0, "beta_p": 2.0, "beta_f": 0.25}, dt=1e-3)
    slave.reset({"n": 3, "Kv": 100.0, "beta_p": 2.0, "B_s": 10.0}, dt=1e-3)
    assert [(p.name, p.size, p.unit) for p in master.inputs] == [("x_m", 3, "m"), ("x_s", 3, "m")]
    assert [(p.name, p.size, p.unit) for p in slave.outputs] == [("F", 3, "N"), ("f", 3, "N"), ("x_ref", 3, "m")]
    x_m, x_s, v_s = np.array([0.1, 0.0, -0.1]), np.array([0.1, 0.1, 0.0]), np.array([1.0, 0.0, -1.0])
    f = 100.0 * (2.0 * x_m - x_s)  # (10, -10, -20) N
    np.testing.assert_allclose(master.step(0.0, {"x_m": x_m, "x_s": x_s})["F"], -0.25 * f, atol=1e-12)
    np.testing.assert_allclose(slave.step(0.0, {"x_m": x_m, "x_s": x_s, "v_s": v_s})["F"], f - 10.0 * v_s, atol=1e-12)


def test_reflecting_master_feels_the_received_slave_force():
    master = TeleopMaster()
    master.reset({"beta_f": 0.5, "reflect": True}, dt=1e-3)
    assert [(p.name, p.size, p.unit) for p in master.inputs] == [("f_s", 1, "N")]
    assert master.step(0.0, {"f_s": 20.0})["F"] == pytest.approx(-10.0, abs=1e-12)
    master.reset({"n": 2, "beta_f": 0.25, "reflect": True}, dt=1e-3)
    np.testing.assert_allclose(master.step(0.0, {"f_s": np.array([4.0, -8.0])})["F"], [-1.0, 2.0], atol=1e-12)
    with pytest.raises(ValueError, match="parameter reflect: 'yes'; expected true or false"):
        master.reset({"reflect": "yes"}, dt=1e-3)


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match=r"parameter n: 0 is out of range: it must be an integer in \[1, 100\]"):
        TeleopMaster().reset({"n": 0}, dt=1e-3)
    with pytest.raises(ValueError, match=r"parameter n: 1.5 is out of range: it must be an integer in \[1, 100\]"):
        TeleopSlave().reset({"n": 1.5}, dt=1e-3)       # int(1.5) would have run one axis
    with pytest.raises(ValueError, match=r"parameter Kv: -1.0 is out of range: it must be >= 0 \(in N/m\)"):
        TeleopSlave().reset({"Kv": -1.0}, dt=1e-3)
    with pytest.raises(KeyError, match="unknown parameter"):
        TeleopSlave().reset({"beta_f": 0.5}, dt=1e-3)


class Mass:
    """One mass1d FMU instance (real FMU, fmpy's raw FMI 2.0 calls)."""

    def __init__(self, built, md, name, M):
        vrs = {v.name: v.valueReference for v in md.modelVariables}
        self.vr = vrs
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(built.unzipdir),
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.setReal([vrs["M"]], [M])
        self.fmu.exitInitializationMode()

    def state(self):
        return self.fmu.getReal([self.vr["x"], self.vr["v"]])

    def step(self, t, h, F, F_ext=0.0):
        self.fmu.setReal([self.vr["F"], self.vr["F_ext"]], [F, F_ext])
        self.fmu.doStep(t, h)

    def free(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def test_in_contact_the_hand_feels_beta_f_times_the_slave_force():
    # The lead's 1-DOF scenario without delay: master mass1d 0.2 kg held by the arm, slave mass1d
    # 2 kg pushed by the coupling into a wall (K_e = 5000 N/m at x = 0.02 m), Kv = 1000 N/m,
    # beta_p = 0.7, beta_f = 0.5, B_s = 60 N.s/m; the hand intends x_i = 0.1 m, beyond the wall.
    # At rest F_h = -F_master = beta_f f and the wall force is f: the force scaling of Fig. 3.
    built = build_fmu("mass1d")
    md = read_model_description(str(built.fmu_path))
    master_plant, slave_plant = Mass(built, md, "master", 0.2), Mass(built, md, "slave", 2.0)
    arm, master, slave = HumanArm(), TeleopMaster(), TeleopSlave()
    arm.reset({"center": 0.1}, dt=1e-3)  # K_h = 200 N/m, D_h = 8 N.s/m
    master.reset({**PAPER, "beta_f": 0.5}, dt=1e-3)
    slave.reset({**PAPER, "B_s": 60.0}, dt=1e-3)
    K_e, x_w, h = 5000.0, 0.02, 1e-3
    try:
        for k in range(4000):  # 4 s; the slowest mode decays as exp(-15 t) (B_s / 2 m_s)
            t = k * h
            (x_m, v_m), (x_s, v_s) = master_plant.state(), slave_plant.state()
            F_h = arm.step(t, {"x_m": x_m, "v_m": v_m})["F"]
            F_m = master.step(t, {"x_m": x_m, "x_s": x_s})["F"]
            out = slave.step(t, {"x_m": x_m, "x_s": x_s, "v_s": v_s})
            F_wall = -K_e * (x_s - x_w) if x_s > x_w else 0.0
            master_plant.step(t, h, F_m, F_h)
            slave_plant.step(t, h, out["F"], F_wall)
        assert abs(v_m) < 1e-9 and abs(v_s) < 1e-9  # at rest
        assert F_wall < -10.0  # in contact, pushing
        # 1e-9 relative: the equilibrium is exact once the transients have died out (exp(-60))
        assert F_h == pytest.approx(-0.5 * F_wall, rel=1e-9)
        # the equilibrium by hand: K_h (x_i - x_m) = beta_f f, f = Kv (beta_p x_m - x_s) = K_e (x_s - x_w)
        A = np.array([[200.0 + 0.5 * 1000.0 * 0.7, -0.5 * 1000.0], [1000.0 * 0.7, -(1000.0 + K_e)]])
        b = np.array([200.0 * 0.1, -K_e * x_w])
        np.testing.assert_allclose([x_m, x_s], np.linalg.solve(A, b), rtol=1e-9)
    finally:
        master_plant.free()
        slave_plant.free()


def _free_motion_critical_delay() -> float:
    """Smallest one-way delay T that destabilises teleop_1dof with force reflection, free motion.

    The slave's coupling force, as the master receives it, is f = Kv beta_p x_m e^{-2sT}
    (P_s - Kv) / P_s with P_s = m_s s^2 + B_s s + Kv, and the master feels -beta_f f:
    the loop gain over the round trip is L(s) e^{-2sT}, L = beta_f beta_p Kv (P_s - Kv) /
    (P_s P_m), P_m = m_m s^2 + D_h s + K_h. Where |L(jw)| = 1, the delay that brings the
    phase to -180 deg is (pi + angle L) / (2 w); the smallest over the crossings.
    """
    from scipy.optimize import brentq

    m_m, D_h, K_h, m_s, B_s, Kv, bp, bf = 0.2, 8.0, 200.0, 2.0, 60.0, 1000.0, 0.7, 0.5

    def loop(w):
        s = 1j * w
        P_s = m_s * s**2 + B_s * s + Kv
        return bf * bp * Kv * (P_s - Kv) / (P_s * (m_m * s**2 + D_h * s + K_h))

    w = np.logspace(-1, 4, 20000)
    gain = np.abs(loop(w)) - 1.0
    crossings = [brentq(lambda x: abs(loop(x)) - 1.0, w[i], w[i + 1])
                 for i in np.flatnonzero(np.diff(np.sign(gain)))]
    return min(((np.pi + np.angle(loop(wc))) % (2 * np.pi)) / (2 * wc) for wc in crossings)


def _teleop_status(tmp_path, delay: float) -> str:
    from cosim.errors import Diverged
    from cosim.runner import run
    from cosim.scenario import load_scenario

    scenario = load_scenario(str(TELEOP), overrides=(f"connections[0].delay={delay}",
                                                     f"connections[1].delay={delay}"))
    try:
        return run(scenario, out=str(tmp_path / f"teleop_{delay}.mcap")).status
    except Diverged:
        return "diverged"


def test_teleop_1dof_is_unstable_beyond_the_delay_the_loop_analysis_gives(tmp_path):
    # Issue 4: "stable at 10 ms each way, unstable at 20 ms". The free-motion loop analysis
    # (above, independent of the simulation) puts the limit at 13.1 ms (in contact: 21 ms).
    T_crit = _free_motion_critical_delay()
    assert 0.010 < T_crit < 0.020
    assert T_crit == pytest.approx(0.0131, abs=5e-4)
    # The co-simulation agrees to within a few 1 ms steps: the sampled loop adds up to a
    # step of delay (zero-order hold, one-step links), and near the limit the oscillation
    # grows or decays too slowly to tell in 10 s, so the runs sit 2-3 steps either side.
    assert _teleop_status(tmp_path, 0.010) == "complete"
    assert _teleop_status(tmp_path, round(T_crit - 0.002, 3)) == "complete"
    assert _teleop_status(tmp_path, round(T_crit + 0.003, 3)) == "diverged"
    assert _teleop_status(tmp_path, 0.020) == "diverged"
