"""Cartesian admittance with a base F/T sensor (seed 002, eq. 19-28) and its shared one-DOF core.

The planar 3-DOF robot of seed 002 Fig. 5 has no published link data; the test builds its own
(lengths 0.5, 0.4, 0.3 m; masses 1.5, 1.0, 0.5 kg; uniform rods; gravity along -y), light
enough that Lambda_d - J_b^-T Lambda_c stays positive definite with Table III's 5 kg (the
Cartesian form of the paper's condition M_d > M, eq. 12). The plant is pin.aba integrated with
semi-implicit Euler at 0.5 ms; the base wrench it reports is pin.rnea's root force with the
external force included, i.e. eq. (5).
"""

from __future__ import annotations


import control
import numpy as np
import pinocchio as pin
import pytest

from conftest import urdf_file

from controllers.admittance import (
    Admittance,
    CartesianAdmittance,
    admittance_zoh,
    base_wrench,
    corrected_stiffness,
    corrected_stiffness_matrix,
)

TABLE_III = {"Md": (5.0, 5.0, 5.0), "Dd": (31.3, 31.3, 9.9), "Kd": (100.0, 100.0, 10.0)}
GAINS_L = (5.0e3, 5.0e3, 1.0e3)  # Table II set "L", N.m/rad


def planar3(lengths=(0.5, 0.4, 0.3), masses=(1.5, 1.0, 0.5)) -> pin.Model:
    model = pin.Model()
    model.gravity = pin.Motion(np.array([0.0, -9.81, 0.0, 0.0, 0.0, 0.0]))
    parent, place = 0, pin.SE3.Identity()
    for i, (l, m) in enumerate(zip(lengths, masses)):
        j = model.addJoint(parent, pin.JointModelRZ(), place, f"joint{i + 1}")
        rod = np.diag([1e-5, m * l**2 / 12, m * l**2 / 12])
        model.appendBodyToJoint(j, pin.Inertia(m, np.array([l / 2, 0.0, 0.0]), rod), pin.SE3.Identity())
        parent, place = j, pin.SE3(np.eye(3), np.array([l, 0.0, 0.0]))
    model.addFrame(pin.Frame("ee", parent, 0, place, pin.FrameType.OP_FRAME))
    return model


Q0 = np.array([np.pi / 2, -np.pi / 2, 0.0])  # elbow configuration, tool pointing along +x


def simulate(params, *, T, dt=1e-3, substeps=2, Fx=1.0, t_step=0.1):
    """Closed loop: controller every dt, plant (pin.aba) every dt/substeps; 1 N step in x at t_step."""
    model = planar3()
    data = model.createData()
    ctrl = CartesianAdmittance()
    ctrl.reset({"model": model, "frame": "ee", "task": "planar_xy", **TABLE_III, "P": GAINS_L, **params}, dt=dt)
    fid = model.getFrameId("ee")
    jee = model.frames[fid].parentJoint
    q, v, a = Q0.copy(), np.zeros(3), np.zeros(3)
    fext = [pin.Force.Zero() for _ in range(model.njoints)]
    rows = []
    for k in range(int(round(T / dt))):
        t = k * dt
        F = np.array([Fx if t >= t_step else 0.0, 0.0, 0.0])
        pin.forwardKinematics(model, data, q)
        p = pin.updateFramePlacement(model, data, fid).translation
        fext[jee] = data.oMi[jee].actInv(pin.Force(F, np.cross(p, F)))
        W = base_wrench(model, data, q, v, a, fext=fext)
        out = ctrl.step(t, {"q": q, "dq": v, "F_b": W})
        for _ in range(substeps):
            a = pin.aba(model, data, q, v, out["tau"], fext)
            v = v + a * dt / substeps
            q = q + v * dt / substeps
        rows.append(np.concatenate([[t], out["p"], [out["phi"]], out["p_d"], [out["phi_d"]]]))
    return np.array(rows), ctrl


def test_admittance_zoh_matches_python_control_c2d():
    Ma, Da, K, dt = np.diag([2.0, 3.0]), np.array([[10.0, 1.0], [1.0, 5.0]]), np.diag([100.0, 40.0]), 2e-3
    Minv = np.linalg.inv(Ma)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Minv @ K, -Minv @ Da]])
    B = np.vstack([np.zeros((2, 2)), Minv])
    sysd = control.c2d(control.ss(A, B, np.eye(4), np.zeros((4, 2))), dt, method="zoh")
    Ad, Bd = admittance_zoh(Ma, Da, K, dt)
    np.testing.assert_allclose(Ad, sysd.A, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(Bd, sysd.B, rtol=1e-10, atol=1e-12)


def test_scalar_correction_is_the_matrix_correction_with_unit_jacobian():
    # eq. (18): K' = Kd P / (P - Kd); the Cartesian first-order form reduces to it exactly.
    assert corrected_stiffness(100.0, 5000.0) == pytest.approx(100.0 * 5000.0 / 4900.0, rel=1e-12)
    with pytest.raises(ValueError, match="must be below P"):
        corrected_stiffness(6000.0, 5000.0)


def test_matrix_correction_gives_springs_in_series():
    rng = np.random.default_rng(2)
    J = rng.normal(size=(3, 3))
    Kd, P = np.diag([100.0, 100.0, 10.0]), np.diag(GAINS_L)
    Kc = corrected_stiffness_matrix(Kd, P, J)
    # K'^-1 + J P^-1 J^T = Kd^-1: the corrected outer spring in series with the joint springs is Kd.
    np.testing.assert_allclose(np.linalg.inv(Kc) + J @ np.linalg.inv(P) @ J.T, np.linalg.inv(Kd), rtol=1e-9, atol=1e-15)
    with pytest.raises(ValueError, match="not positive definite"):
        corrected_stiffness_matrix(np.diag([1e4, 1e4, 1e4]), P, np.eye(3))


def test_one_dof_admittance_uses_the_shared_discretisation():
    ctrl = Admittance()
    ctrl.reset({"M": 2.0, "Md": 5.0, "Dd": 31.3, "Kd": 100.0, "P": 5000.0, "D": 150.0, "corrected": True}, dt=1e-3)
    Ad, Bd = admittance_zoh([[3.0]], [[31.3]], [[corrected_stiffness(100.0, 5000.0)]], 1e-3)
    np.testing.assert_array_equal(ctrl.Ad, Ad)
    np.testing.assert_array_equal(ctrl.Bd, Bd[:, 0])


def test_base_wrench_at_rest_is_minus_gravity():
    model = planar3()
    data = model.createData()
    z = np.zeros(3)
    W = base_wrench(model, data, Q0, z, z)
    # the robot pushes down on its base with its weight, 3 kg * 9.81 m/s2
    assert W[1] == pytest.approx(-3.0 * 9.81, rel=1e-12)
    assert W[0] == pytest.approx(0.0, abs=1e-12)


def _steady_state(corrected: bool) -> tuple[np.ndarray, ...]:
    """x - x0 and x_d - x0 after 8 s (slowest desired mode, phi: 1/(zeta w) = 1 s) of a 1 N step in
    x, h = 2 ms; the task Jacobian at the end's q_d, and the controller's P and Kd."""
    rows, ctrl = simulate({"corrected": corrected}, T=8.0, dt=2e-3, substeps=4)
    J = ctrl.task_jacobian(ctrl.q_d)
    return rows[-1, 1:4] - rows[0, 1:4], rows[-1, 4:7] - rows[0, 1:4], J, np.array(ctrl.P), np.array(ctrl.Kd)


@pytest.fixture(scope="module")
def steady_states():
    """`_steady_state` of law (24) and of law (28): (28)'s in a forked process while (24)'s runs here."""
    import multiprocessing

    with multiprocessing.get_context("fork").Pool(1) as pool:
        corrected = pool.apply_async(_steady_state, (True,))
        return {False: _steady_state(False), True: corrected.get(timeout=600)}


def test_law_24_ends_with_kd_in_series_with_the_joint_loop(steady_states):
    dx, dx_d, J, P, Kd = steady_states[False]
    F = np.array([1.0, 0.0, 0.0])
    joint_compliance = J @ np.linalg.inv(P) @ J.T @ F  # eq. (26) to first order: (5e-5, -7e-5, -1e-4)
    expected = np.linalg.solve(Kd, F) + joint_compliance
    # Tolerance 10 % of the position loop's own deflection: what is left is second order
    # (J_b^-T evaluated at q_d instead of q moves the force's lever arm by that deflection).
    assert np.linalg.norm(dx - expected) < 0.1 * np.linalg.norm(joint_compliance)
    # and the set-point itself obeys (19): x_d - x0 = Kd^-1 F
    np.testing.assert_allclose(dx_d[:2], [0.01, 0.0], atol=1e-6)


def test_law_28_removes_the_position_loops_static_error_to_first_order(steady_states):
    dx, dx_d, J, P, Kd = steady_states[True]
    F = np.array([1.0, 0.0, 0.0])
    joint_compliance = J @ np.linalg.inv(P) @ J.T @ F
    # eq. (26-28) solved to first order: the robot (not x_d) ends at Kd^-1 F = (0.01, 0, 0).
    # Same 10 % tolerance as above; the uncorrected law misses by 100 % of joint_compliance.
    assert np.linalg.norm(dx - np.linalg.solve(Kd, F)) < 0.1 * np.linalg.norm(joint_compliance)
    # x_d is offset by minus the joint loop's deflection instead
    np.testing.assert_allclose(dx_d, np.linalg.solve(Kd, F) - joint_compliance, atol=2e-5)


def test_transient_follows_the_desired_impedance_in_x():
    # Desired x response of (19): 5 x'' + 31.3 x' + 100 x = 1 N step. The closed loop with set L
    # must stay within 5 % of the 1 cm step of it over the first 1.5 s (paper Fig. 6-7: "similar").
    rows, _ = simulate({"corrected": True}, T=1.6)
    t = rows[:, 0]
    sys = control.tf([1.0], [5.0, 31.3, 100.0])
    mask = t >= 0.1
    _, y = control.step_response(sys, T=t[mask] - 0.1)
    dx = rows[mask, 1] - rows[0, 1]
    assert np.max(np.abs(dx - y)) < 0.05 * 0.01


def test_rejects_gains_of_the_wrong_size():
    ctrl = CartesianAdmittance()
    with pytest.raises(ValueError, match="P needs 3 diagonal values"):
        ctrl.reset({"model": planar3(), "frame": "ee", "task": "planar_xy", **TABLE_III, "P": (5e3, 5e3)}, dt=1e-3)


@pytest.mark.parametrize("task", ["planar_xz", "position"])
def test_task_jacobian_is_the_derivative_of_the_task_pose(task):
    # cosim.models' planar3 lives in the x-z plane (joints about y); planar_xz is its task.
    model = "planar3" if task == "planar_xz" else planar3_spatial()
    ctrl = CartesianAdmittance()
    ctrl.reset({"model": model, "task": task, "frame": "tool" if task == "planar_xz" else "ee"}, dt=1e-3)
    q = np.array([-0.9, 1.4, 0.4])
    J = ctrl.task_jacobian(q)
    eps = 1e-7
    Jfd = np.column_stack([(ctrl.task_pose(q + eps * e) - ctrl.task_pose(q - eps * e)) / (2 * eps) for e in np.eye(3)])
    np.testing.assert_allclose(J, Jfd, atol=1e-6)


def planar3_spatial() -> pin.Model:
    """A 3-DOF arm whose tip moves in 3-D (joint 1 about z, joints 2-3 about y), for task 'position'."""
    model = pin.Model()
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "j1")
    model.appendBodyToJoint(j1, pin.Inertia(1.0, np.zeros(3), np.eye(3) * 1e-2), pin.SE3.Identity())
    j2 = model.addJoint(j1, pin.JointModelRY(), pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.3])), "j2")
    model.appendBodyToJoint(j2, pin.Inertia(1.0, np.array([0.2, 0, 0]), np.eye(3) * 1e-2), pin.SE3.Identity())
    j3 = model.addJoint(j2, pin.JointModelRY(), pin.SE3(np.eye(3), np.array([0.4, 0.0, 0.0])), "j3")
    model.appendBodyToJoint(j3, pin.Inertia(0.5, np.array([0.15, 0, 0]), np.eye(3) * 1e-2), pin.SE3.Identity())
    model.addFrame(pin.Frame("ee", j3, 0, pin.SE3(np.eye(3), np.array([0.3, 0.0, 0.0])), pin.FrameType.OP_FRAME))
    return model


# The same light arm as `planar3`, in the x-z plane (joints about y, gravity -z) as a URDF, for the
# project's robot FMU (its base F/T sensor output F_base is eq. 5's F_b).
URDF = """<?xml version="1.0"?>
<robot name="planar3_light">
  <link name="base"/>
""" + "".join(f"""  <link name="l{i}">
    <inertial><origin xyz="{l / 2} 0 0" rpy="0 0 0"/><mass value="{m}"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="{m * l * l / 12}" iyz="0" izz="{m * l * l / 12}"/></inertial>
  </link>
  <joint name="j{i}" type="revolute"><parent link="{'base' if i == 1 else f'l{i - 1}'}"/><child link="l{i}"/>
    <origin xyz="{0.0 if i == 1 else (0.5, 0.4)[i - 2]} 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit effort="1e6" velocity="10" lower="-6" upper="6"/></joint>
""" for i, (l, m) in enumerate(zip((0.5, 0.4, 0.3), (1.5, 1.0, 0.5)), start=1)) + """  <link name="tool_link"/>
  <joint name="tool_joint" type="fixed"><parent link="l3"/><child link="tool_link"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/></joint>
</robot>
"""


@pytest.fixture(scope="module")
def urdf_path():
    return urdf_file(URDF, "planar3_light.urdf")


def test_corrected_law_on_the_robot_fmu_with_its_base_sensor(urdf_path):
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    from cosim.build import build_fmu

    built = build_fmu("robot", options={"urdf": urdf_path, "tool": "tool_link"})
    md = read_model_description(str(built.unzipdir))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    refs = {name: [vr[f"{name}[{k}]"] for k in range(1, size + 1)]
            for name, size in (("tau", 3), ("F_ext", 6), ("q", 3), ("qd", 3), ("F_base", 6), ("q0", 3), ("p", 3))}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(built.unzipdir), modelIdentifier="robot", instanceName="robot")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    q0 = [-np.pi / 2, np.pi / 2, 0.0]  # link 1 up, links 2-3 along +x
    fmu.setReal(refs["q0"], q0)
    fmu.exitInitializationMode()
    dt = 2e-3
    ctrl = CartesianAdmittance()
    ctrl.reset({"model": urdf_path, "frame": "tool_link", "task": "planar_xz", **TABLE_III, "P": GAINS_L,
                "corrected": True}, dt=dt)
    p_start = None
    try:
        for k in range(int(round(8.0 / dt))):
            t = k * dt
            fmu.setReal(refs["F_ext"], [1.0 if t >= 0.1 else 0.0, 0, 0, 0, 0, 0])
            q, qd, F_base = (np.array(fmu.getReal(refs[n])) for n in ("q", "qd", "F_base"))
            out = ctrl.step(t, {"q": q, "dq": qd, "F_b": F_base})
            if p_start is None:
                p_start = (out["p"].copy(), out["phi"])
            fmu.setReal(refs["tau"], list(out["tau"]))
            fmu.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
        p_end = np.array(fmu.getReal(refs["p"]))
    finally:
        fmu.terminate()
        fmu.freeInstance()
    # law (28): the tool ends 1 cm further along x for 1 N, Kd = 100 N/m (Table III); without the
    # correction the joint springs (set L) add J P^-1 J^T F = 5e-5 m in x and -7e-5 m in z, so a
    # 1e-5 m tolerance tells the two laws apart; phi must come back to its start within 2e-5 rad
    # (uncorrected: 1e-4 rad).
    np.testing.assert_allclose(p_end[[0, 2]] - p_start[0], [0.01, 0.0], atol=1e-5)
    assert abs(out["phi"] - p_start[1]) < 2e-5

@pytest.mark.slow  # ~6000 controller steps: 3-15 s depending on the machine's load
def test_higher_joint_gains_shrink_the_transient_coupling_fig_8():
    # Seed 002 Fig. 7 vs Fig. 8: with law (28), the y and phi excursions during the x step come from
    # the non-ideal joint loop and shrink with gain set "H" (10x set "L", Table II). Our arm: both
    # shrink by about 10x (6.7e-5 -> 6.8e-6 m, 1.06e-4 -> 1.06e-5 rad); we assert at least 5x.
    # Set H needs h = 0.5 ms here: its stiffest joint mode, sqrt(1e4 / 0.015) = 800 rad/s, is too
    # fast for a 1 ms discrete PD.
    low, _ = simulate({"corrected": True}, T=1.0)
    high, _ = simulate({"corrected": True, "P": (5.0e4, 5.0e4, 1.0e4)}, T=1.0, dt=5e-4)
    dev_low = np.abs(low[:, 2:4] - low[0, 2:4]).max(axis=0)
    dev_high = np.abs(high[:, 2:4] - high[0, 2:4]).max(axis=0)
    assert np.all(dev_high < dev_low / 5.0)


def test_runs_in_a_scenario_on_the_robot_fmu(urdf_path, tmp_path):
    # Wiring check through the orchestrator: ports, sizes and units of cartesian_admittance
    # against the robot FMU (q, qd, F_base -> q, dq, F_b; tau -> tau). 1 s of a 1 N step in x:
    # the tool must move +x by more than half of the desired response of (19) at 1 s (1.05 cm),
    # and not beyond its 4.6 % overshoot by more than 10 %.
    from cosim.runner import run
    from cosim.scenario import load_scenario
    from cosim.trace import read_trace

    text = f"""
name: cartesian_admittance_smoke
run: {{stop_time: 1.0, step: 0.002, seed: 0}}
plants:
  - name: robot
    fmu: robot
    build: {{urdf: {urdf_path}, tool: tool_link}}
    parameters: {{q0: [-1.5707963, 1.5707963, 0.0]}}
controllers:
  - name: adm
    type: cartesian_admittance
    period: 1
    parameters: {{model: {urdf_path}, frame: tool_link, task: planar_xz, corrected: true}}
connections:
  - {{from: robot.q, to: adm.q}}
  - {{from: robot.qd, to: adm.dq}}
  - {{from: robot.F_base, to: adm.F_b}}
  - {{from: adm.tau, to: robot.tau}}
events:
  - {{at: 0.0, set: {{"robot.F_ext[1]": 1.0}}}}
record: {{path: {tmp_path / 'adm.mcap'}}}
"""
    path = tmp_path / "adm.yaml"
    path.write_text(text)
    run(load_scenario(path), out=str(tmp_path / "adm.mcap"))
    p = [msg["p"] for topic, _, msg in read_trace(tmp_path / "adm.mcap", topics=["/controllers/adm"])]
    assert 0.5 * 0.01046 < p[-1][0] - p[0][0] < 1.1 * 0.01046
