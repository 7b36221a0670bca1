"""The robot FMU against pinocchio: dynamics, sensors, energy, noise, other importers."""

from __future__ import annotations


import numpy as np
import pinocchio as pin
import pytest

from conftest import urdf_file
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from cosim import models
from cosim.build import build_fmu

MODEL_NAMES = sorted(models.MODELS)

# A serial URDF with a prismatic joint in the middle and a fixed tool link.
URDF = """<?xml version="1.0"?>
<robot name="rpr">
  <link name="base"/>
  <link name="l1">
    <inertial><origin xyz="0.1 0 0.05" rpy="0 0 0"/><mass value="2.0"/>
      <inertia ixx="0.02" ixy="0.001" ixz="0" iyy="0.03" iyz="0.002" izz="0.01"/></inertial>
  </link>
  <link name="l2">
    <inertial><origin xyz="0 0.05 0.1" rpy="0.1 0.2 0.3"/><mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.005"/></inertial>
  </link>
  <link name="l3">
    <inertial><origin xyz="0.05 0 0" rpy="0 0 0"/><mass value="0.5"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.002"/></inertial>
  </link>
  <link name="tool_link"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit effort="40" velocity="3" lower="-3" upper="3"/><dynamics damping="0.5" friction="0.2"/></joint>
  <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.2 0 0" rpy="0.3 0 0"/><axis xyz="0 0.6 0.8"/>
    <limit effort="100" velocity="1" lower="-0.5" upper="0.5"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0 0.1 0.2" rpy="0 0.5 0"/><axis xyz="1 0 0"/>
    <limit effort="10" velocity="3" lower="-3" upper="3"/></joint>
  <joint name="tool_joint" type="fixed"><parent link="l3"/><child link="tool_link"/>
    <origin xyz="0.1 0 0.02" rpy="0 0 0.4"/></joint>
</robot>
"""


@pytest.fixture(scope="module")
def urdf_path():
    return urdf_file(URDF, "rpr.urdf")


class Robot:
    """One robot FMU instance over fmpy's FMU2Slave, addressed by variable name."""

    def __init__(self, built, **start):
        self.md = read_model_description(str(built.unzipdir))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.n = sum(1 for v in self.md.modelVariables if v.name.startswith("q["))
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=str(built.unzipdir),
                             modelIdentifier="robot", instanceName="robot")
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.set(**start)
        self.fmu.exitInitializationMode()

    def refs(self, name):
        if name in self.vr:
            return [self.vr[name]]
        return [self.vr[k] for k in sorted((k for k in self.vr if k.startswith(name + "[")),
                                           key=lambda k: int(k[len(name) + 1:-1]))]

    def set(self, **values):
        for name, value in values.items():
            if name in ("substeps", "seed"):
                self.fmu.setInteger(self.refs(name), [int(value)])
            else:
                self.fmu.setReal(self.refs(name), list(np.atleast_1d(np.asarray(value, float))))

    def get(self, name):
        return np.array(self.fmu.getReal(self.refs(name)))

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def reference(model, tool_id, q, v, tau, F_ext, m_p, c_p):
    """pinocchio's answers for the FMU's outputs at one state.

    The payload (point mass m_p at c_p in the tool frame) is added to the last
    body; F_ext (base frame, about the end-effector point) becomes a spatial
    force on the last joint.
    """
    n = model.nv
    mod = model.copy()
    tool = mod.frames[tool_id].placement
    payload = pin.Inertia(m_p, tool.act(np.asarray(c_p, float)), np.zeros((3, 3)))
    mod.inertias[n] = mod.inertias[n] + payload
    d = mod.createData()
    pin.framesForwardKinematics(mod, d, q)
    p_ee = d.oMf[tool_id].translation
    fext = [pin.Force.Zero() for _ in range(mod.njoints)]
    fext[n] = d.oMi[n].actInv(pin.Force(F_ext[:3], F_ext[3:] + np.cross(p_ee, F_ext[:3])))
    qdd = pin.aba(mod, d, q, v, tau, fext)
    pin.rnea(mod, d, q, v, qdd, fext)
    F_base = -d.oMi[1].act(d.f[1]).vector  # seed 002 eq. 5: the robot's wrench on its mounting
    pin.forwardKinematics(mod, d, q, v, qdd)
    pin.updateFramePlacements(mod, d)
    twist = pin.getFrameVelocity(mod, d, tool_id, pin.LOCAL_WORLD_ALIGNED)
    a_n = d.a[n] + d.oMi[n].actInv(pin.Motion(-mod.gravity.linear, np.zeros(3)))  # with the fictitious -g
    f_payload = payload * a_n + d.v[n].cross(payload * d.v[n])
    F_wrist = tool.actInv(fext[n] - f_payload).vector
    return {
        "qdd": qdd, "F_base": F_base, "F_wrist": F_wrist,
        "p": d.oMf[tool_id].translation, "R": d.oMf[tool_id].rotation.ravel(),
        "v": twist.linear, "w": twist.angular,
    }


def assert_close(name, got, want):
    # Tolerance of the brief: |diff|_inf <= 1e-9 (1 + |want|_inf); both sides do the same
    # recursions in double precision, so only round-off separates them.
    err = np.max(np.abs(got - want))
    assert err <= 1e-9 * (1 + np.max(np.abs(want))), f"{name}: {got} vs pinocchio {want} (err {err:.3g})"


def check_against_pinocchio(built, model, tool_id, rng, trials):
    n = model.nv
    for _ in range(trials):
        q = rng.uniform(-1.5, 1.5, n)
        v = rng.normal(0.0, 1.0, n)
        tau_in = rng.normal(0.0, 20.0, n)
        tau_max = rng.uniform(5.0, 30.0, n)           # some inputs saturate
        b = rng.uniform(0.0, 2.0, n)
        fc = rng.uniform(0.0, 1.0, n)
        v_c = rng.uniform(0.02, 0.1, n)                # per joint
        F = rng.normal(0.0, 10.0, 6)
        m_p, c_p = rng.uniform(0.0, 3.0), rng.normal(0.0, 0.05, 3)
        g = np.array([0.3, -0.2, -9.81])
        robot = Robot(built, q0=q, qd0=v, tau=tau_in, tau_max=tau_max, b_visc=b, f_coulomb=fc,
                      v_coulomb=v_c, F_ext=F, m_payload=m_p, c_payload=c_p, g=g)
        got = {k: robot.get(k) for k in ("qdd", "F_base", "F_wrist", "p", "R", "v", "w")}
        robot.close()
        tau = np.clip(tau_in, -tau_max, tau_max) - b * v - fc * np.tanh(v / v_c)
        mod = model.copy()
        mod.gravity = pin.Motion(g, np.zeros(3))
        want = reference(mod, tool_id, q, v, tau, F, m_p, c_p)
        for key in got:
            assert_close(key, got[key], want[key])


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_dynamics_and_sensors_match_pinocchio(name):
    built = build_fmu("robot", options={"model": name})
    model = models.load_model(name)
    check_against_pinocchio(built, model, models.tool_frame_id(model), np.random.default_rng(7), trials=5)


def test_urdf_robot_matches_pinocchio(urdf_path):
    built = build_fmu("robot", options={"urdf": urdf_path, "tool": "tool_link"})
    model = pin.buildModelFromUrdf(urdf_path)
    assert [j.shortname() for j in model.joints[1:]] == [
        "JointModelRZ", "JointModelPrismaticUnaligned", "JointModelRX"]
    check_against_pinocchio(built, model, model.getFrameId("tool_link"), np.random.default_rng(3), trials=5)
    # URDF effort limits and dynamics become the parameters' start values
    robot = Robot(built)
    assert list(robot.get("tau_max")) == [40.0, 100.0, 10.0]
    assert list(robot.get("b_visc")) == [0.5, 0.0, 0.0]
    assert list(robot.get("f_coulomb")) == [0.2, 0.0, 0.0]
    robot.close()
    units = {v.name: v.unit for v in read_model_description(str(built.unzipdir)).modelVariables}
    assert (units["tau[1]"], units["tau[2]"], units["q[2]"], units["qd[3]"]) == ("N.m", "N", "m", "rad/s")


def rk4_reference(model, tool_id, q, v, tau, F_ext, m_p, c_p, h, substeps):
    """The FMU's integrator written over pinocchio: RK4 on (q, qd) with pin.aba, inputs held."""
    def qdd(q, v):
        return reference(model, tool_id, q, v, tau, F_ext, m_p, c_p)["qdd"]
    dt = h / substeps
    for _ in range(substeps):
        k1v = qdd(q, v)
        q2, v2 = q + 0.5 * dt * v, v + 0.5 * dt * k1v
        k2v = qdd(q2, v2)
        q3, v3 = q + 0.5 * dt * v2, v + 0.5 * dt * k2v
        k3v = qdd(q3, v3)
        q4, v4 = q + dt * v3, v + dt * k3v
        k4v = qdd(q4, v4)
        q, v = q + dt / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4), v + dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
    return q, v


@pytest.mark.parametrize("name", ["puma560", "hydraulic6", "d2m2"])
def test_steps_with_changing_inputs_and_payload_match_pinocchio(name):
    """Steps whose inputs change between them the way a run changes them: the joint forces
    every step, F_ext zero on some steps and not on others, the payload's mass and centre
    of mass now and then. The FMU skips work on unchanged inputs (the payload inertias,
    the first RK4 evaluation's (q, qd) passes, the wrench pass for a zero F_ext): each
    step's state must still be RK4 over pin.aba with that step's inputs, and the outputs
    pinocchio's at that state. Tolerance as assert_close: 1e-9 (1 + |reference|), round-off
    of the two double-precision recursions only (a stale payload gives 1e-3 or more)."""
    built = build_fmu("robot", options={"model": name})
    model = models.load_model(name)
    tool_id = models.tool_frame_id(model)
    n, h, substeps = model.nv, 1e-3, 2
    rng = np.random.default_rng(11)
    q, v = rng.uniform(-1.0, 1.0, n), rng.normal(0.0, 0.5, n)
    m_p, c_p = 1.0, np.array([0.0, 0.0, 0.02])
    robot = Robot(built, q0=q, qd0=v, m_payload=m_p, c_payload=c_p, substeps=substeps,
                  tau_max=np.full(n, 1e6), b_visc=np.zeros(n), f_coulomb=np.zeros(n))
    for k in range(12):
        tau = rng.normal(0.0, 5.0, n)
        F = np.zeros(6) if k % 3 else rng.normal(0.0, 5.0, 6)
        if k in (4, 9):
            m_p = float(rng.uniform(0.5, 3.0))
        if k == 7:
            c_p = rng.normal(0.0, 0.05, 3)
        robot.set(tau=tau, F_ext=F, m_payload=m_p, c_payload=c_p)
        if k == 5:
            robot.get("qdd")  # a read between the inputs and the step (the outputs refreshed there)
        robot.fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
        q, v = rk4_reference(model, tool_id, q, v, tau, F, m_p, c_p, h, substeps)
        assert_close(f"q after step {k}", robot.get("q"), q)
        assert_close(f"qd after step {k}", robot.get("qd"), v)
        q, v = robot.get("q"), robot.get("qd")  # the next step starts from the FMU's state
        want = reference(model, tool_id, q, v, tau, F, m_p, c_p)
        for key in ("qdd", "F_base", "F_wrist", "v"):
            assert_close(f"{key} after step {k}", robot.get(key), want[key])
    robot.close()


def test_outputs_read_before_a_step_change_nothing():
    """fmi2DoStep does not compute the robot's outputs at new inputs before the step
    (outputs_before_step = 0 in model_init): whatever model_outputs leaves behind must not
    matter to the step. Two instances get the same inputs (joint forces every step, F_ext and
    the payload now and then); one has its outputs read between the inputs and each step (the
    glue computes them there), the other not: every output equal to the last bit after every
    step. Checked to fail if model_step's first evaluation reused poses from before a payload
    change (motion_at_state not cleared by update_inertias)."""
    name = "hydraulic6"
    built = build_fmu("robot", options={"model": name})
    n = models.load_model(name).nv
    rng = np.random.default_rng(12)
    start = dict(q0=rng.uniform(-1.0, 1.0, n), qd0=rng.normal(0.0, 0.5, n), m_payload=1.0, substeps=4)
    read, unread = Robot(built, **start), Robot(built, **start)
    outputs = ("q", "qd", "qdd", "F_base", "F_wrist", "p", "R", "v", "w")
    for k in range(20):
        inputs = {"tau": rng.normal(0.0, 50.0, n), "F_ext": np.zeros(6) if k % 4 else rng.normal(0.0, 5.0, 6)}
        if k in (6, 13):
            inputs["m_payload"] = float(rng.uniform(0.0, 5.0))
        for robot in (read, unread):
            robot.set(**inputs)
        for key in outputs:
            read.get(key)
        for robot in (read, unread):
            robot.fmu.doStep(currentCommunicationPoint=k * 1e-4, communicationStepSize=1e-4)
        for key in outputs:
            np.testing.assert_array_equal(read.get(key), unread.get(key), err_msg=f"{key} after step {k}")
    read.close()
    unread.close()


@pytest.mark.parametrize("options", [{}, {"model": "d2m2"}, {"model": "planar3"}, {"model": "hydraulic6"}])
def test_fmu_validates(options):
    built = build_fmu("robot", options=options)
    assert validate_fmu(str(built.fmu_path)) == []


def total_energy(model, data, q, v):
    return pin.computeKineticEnergy(model, data, q, v) + pin.computePotentialEnergy(model, data, q)


def test_energy_drift_free_swing_puma560():
    """No friction, no torque: RK4 (4 sub-steps of 0.25 ms) keeps the total energy to
    < 1e-6 of the peak kinetic energy over 10 s (measured: about 3e-13)."""
    model = models.load_model("puma560")
    data = model.createData()
    robot = Robot(build_fmu("robot"), q0=np.linspace(0.3, 1.2, 6))
    h, e0 = 1e-3, None
    peak_ke, drift = 0.0, 0.0
    for k in range(10_000):
        if k:
            robot.fmu.doStep(currentCommunicationPoint=(k - 1) * h, communicationStepSize=h)
        q, v = robot.get("q"), robot.get("qd")
        e = total_energy(model, data, q, v)
        e0 = e if e0 is None else e0
        peak_ke = max(peak_ke, pin.computeKineticEnergy(model, data, q, v))
        drift = max(drift, abs(e - e0))
    robot.close()
    assert peak_ke > 10.0  # it really swung (about 31 J)
    assert drift < 1e-6 * peak_ke


def test_static_sensors_read_weights():
    """Held still by its gravity torques, the wrist sensor reads the payload's weight
    and the base sensor the whole robot's weight (physics, not pinocchio)."""
    model = models.load_model("puma560")
    tool_id = models.tool_frame_id(model)
    q = np.array([0.2, -0.5, 0.8, 0.3, 0.6, -0.4])
    m_p, c_p = 2.0, np.array([0.0, 0.0, 0.1])
    mod = model.copy()
    mod.inertias[6] = mod.inertias[6] + pin.Inertia(
        m_p, mod.frames[tool_id].placement.act(c_p), np.zeros((3, 3)))
    tau_g = pin.rnea(mod, mod.createData(), q, np.zeros(6), np.zeros(6))
    robot = Robot(build_fmu("robot"), q0=q, tau=tau_g, m_payload=m_p, c_payload=c_p)
    assert np.max(np.abs(robot.get("qdd"))) < 1e-9
    R = robot.get("R").reshape(3, 3)
    g = 9.81
    np.testing.assert_allclose(R @ robot.get("F_wrist")[:3], [0, 0, -m_p * g], atol=1e-9)
    total = sum(i.mass for i in model.inertias) + m_p
    np.testing.assert_allclose(robot.get("F_base")[:3], [0, 0, -total * g], atol=1e-9)
    robot.close()


def test_force_torque_noise_is_seeded_gaussian():
    built = build_fmu("robot")
    runs = {}
    for label, seed, sigma in (("a", 5, 0.5), ("b", 5, 0.5), ("c", 6, 0.5), ("clean", 5, 0.0)):
        robot = Robot(built, seed=seed, noise_force=sigma, noise_torque=sigma / 10, substeps=1)
        rows = []
        for k in range(2000):
            robot.fmu.doStep(currentCommunicationPoint=k * 1e-3, communicationStepSize=1e-3)
            rows.append(np.concatenate([robot.get("F_wrist"), robot.get("F_base")]))
        runs[label] = np.array(rows)
        robot.close()
    assert np.array_equal(runs["a"], runs["b"])          # same seed, same noise
    assert not np.allclose(runs["a"], runs["c"])          # another seed, other noise
    noise = runs["a"] - runs["clean"]
    std = noise.std(axis=0)
    # 2000 samples: the sample std has a relative spread of 1/sqrt(2 * 2000) = 1.6 %,
    # so 8 % is five of those
    np.testing.assert_allclose(std, [0.5] * 3 + [0.05] * 3 + [0.5] * 3 + [0.05] * 3, rtol=0.08)
    assert np.max(np.abs(noise.mean(axis=0) / std)) < 0.12   # zero mean: 5 / sqrt(2000) = 0.11
    corr = np.corrcoef(noise.T)
    assert np.max(np.abs(corr - np.eye(12))) < 0.12      # independent channels


def test_bad_substeps_fails_initialisation():
    built = build_fmu("robot")
    md = read_model_description(str(built.unzipdir))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(built.unzipdir), modelIdentifier="robot", instanceName="r")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setInteger([vr["substeps"]], [0])
    with pytest.raises(Exception, match="fmi2ExitInitializationMode"):
        fmu.exitInitializationMode()
    fmu.freeInstance()


@pytest.mark.slow
def test_libcosim_gives_the_same_result_as_fmpy():
    """The FMU in libcosim (Open Simulation Platform, via libcosimpy) and in fmpy:
    same start values, 500 steps of 1 ms, the same joint positions and base wrench.

    Not bit-identical: both pass the step size as a difference of two
    communication points in seconds (fmpy (k + 1) * 1e-3 - k * 1e-3, libcosim
    its integer-ns clock converted), which differ from 1e-3 and from each other
    in the last bits (checked: fmpy's result is reproduced bit for bit by
    FMU2Slave with fmpy's h). Over 500 steps that leaves about 1e-12 relative,
    so rtol = 1e-9 still catches any difference in the model itself."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    built = build_fmu("robot")
    md = read_model_description(str(built.unzipdir))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    start = {f"q0[{k}]": 0.2 * k for k in range(1, 7)}
    start.update({f"tau[{k}]": 0.5 for k in range(1, 7)})
    start["m_payload"] = 1.0
    outputs = [f"q[{k}]" for k in range(1, 7)] + [f"F_base[{k}]" for k in range(1, 7)]

    execution = CosimExecution.from_step_size(step_size=1_000_000)
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(built.fmu_path), instance_name="robot"))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    for name, value in start.items():
        execution.real_initial_value(index, vr[name], value)
    assert execution.simulate_until(target_time=500_000_000)
    libcosim = np.array(observer.last_real_values(index, [vr[k] for k in outputs]))

    result = simulate_fmu(str(built.fmu_path), start_values=start, stop_time=0.5, output_interval=1e-3,
                          output=outputs)
    assert abs(result["time"][-1] - 0.5) < 1e-12
    fmpy_values = np.array([result[k][-1] for k in outputs])
    np.testing.assert_allclose(libcosim, fmpy_values, rtol=1e-9, atol=1e-9)
