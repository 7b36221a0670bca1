"""Tests of controllers.opspace: operational-space control and the trocar null-space robot (seed 001)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from controllers.opspace import (
    OpSpace,
    null_space_projector,
    operational_space,
    task_space_torque,
    trocar_distance,
    trocar_projection,
)
from cosim.models import load_model, tool_frame_id

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
Q0 = np.array([0.05, -0.8, 1.6, 0.0, 0.0])  # d2m2: elbow bent (q3 = 1.6 rad), instrument vertical
# the trocar 0.20 m above the tip of the d2m2 at Q0, on the (vertical) instrument
TROCAR = np.array([0.25 * np.cos(-0.8) + 0.25 * np.cos(0.8), 0.0, 0.15])


def task_acceleration(model, q, qd, tau, frame_id):
    """Xdd = J qdd + Jdot qd of the frame origin, qdd from pinocchio's ABA."""
    data = model.createData()
    qdd = pin.aba(model, data, q, qd, tau)
    pin.forwardKinematics(model, data, q, qd, qdd)
    pin.updateFramePlacements(model, data)
    return pin.getFrameClassicalAcceleration(model, data, frame_id, LWA).linear


def random_state(model, rng):
    return pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq)), rng.normal(size=model.nv)


# ---------------------------------------------------------------- geometry (eq. 41-43)


def test_trocar_projection_vertical_instrument_by_hand():
    # instrument from P_init = (0, 0, 1) down to the tip at the origin; trocar at (0.3, 0.4, 0.5):
    # rho = -((0,0,0) - (0.3,0.4,0.5)) . (0,0,1) / 1 = 0.5, P_null = (0, 0, 0.5),
    # d_tr = |(0,0,1) x (-0.3,-0.4,-0.5)| / 1 = |(0.4, -0.3, 0)| = 0.5
    p_null, rho = trocar_projection([0, 0, 0], [0, 0, 1], [0.3, 0.4, 0.5])
    assert rho == pytest.approx(0.5, abs=1e-15)
    np.testing.assert_allclose(p_null, [0.0, 0.0, 0.5], atol=1e-15)
    assert trocar_distance([0, 0, 0], [0, 0, 1], [0.3, 0.4, 0.5]) == pytest.approx(0.5, abs=1e-15)


def test_trocar_projection_diagonal_instrument_by_hand():
    # instrument along (1, 1, 0) from the tip at the origin, trocar at (1, 0, 0): rho = 1/2,
    # P_null = (0.5, 0.5, 0), and the distance from (1, 0, 0) to the line y = x is 1/sqrt(2)
    p_null, rho = trocar_projection([0, 0, 0], [1, 1, 0], [1, 0, 0])
    assert rho == pytest.approx(0.5, abs=1e-15)
    np.testing.assert_allclose(p_null, [0.5, 0.5, 0.0], atol=1e-15)
    assert trocar_distance([0, 0, 0], [1, 1, 0], [1, 0, 0]) == pytest.approx(2**-0.5, abs=1e-15)


def test_d_tr_is_the_distance_from_the_trocar_to_P_null():
    rng = np.random.default_rng(3)
    for _ in range(20):
        tool, init, trocar = rng.normal(size=(3, 3))
        p_null, _ = trocar_projection(tool, init, trocar)
        assert trocar_distance(tool, init, trocar) == pytest.approx(np.linalg.norm(p_null - trocar), rel=1e-12)


def test_controller_P_null_and_d_tr_on_the_d2m2_by_hand():
    # wrist joints at 0: the 0.40 m instrument hangs vertically below the wrist, so P_null is the
    # tip's (x, y) at the trocar's height and d_tr the horizontal tip-trocar distance.
    # Tip by hand: x = 0.25 cos(q2) + 0.25 cos(q2 + q3), y = 0.25 sin(q2) + 0.25 sin(q2 + q3),
    # z = 0.30 (column) + q1 - 0.40 (instrument).
    q = np.array([0.05, -0.8, 1.6, 0.0, 0.0])
    tip = np.array([0.25 * np.cos(-0.8) + 0.25 * np.cos(0.8), 0.25 * np.sin(-0.8) + 0.25 * np.sin(0.8), -0.05])
    trocar = np.array([0.36, 0.01, 0.12])
    ctrl = OpSpace()
    ctrl.reset({"model": "d2m2", "trocar": trocar.tolist()}, dt=1e-3)
    out = ctrl.step(0.0, {"q": q, "qd": np.zeros(5)})
    np.testing.assert_allclose(out["x"], tip, atol=1e-12)
    np.testing.assert_allclose(out["P_null"], [tip[0], tip[1], 0.12], atol=1e-12)
    assert out["d_tr"] == pytest.approx(np.hypot(tip[0] - 0.36, tip[1] - 0.01), abs=1e-12)


# ---------------------------------------------------------------- dynamics (eq. 3-12, 49)


@pytest.mark.parametrize("name", ["d2m2", "puma560"])
def test_null_space_torque_leaves_task_acceleration_unchanged(name):
    model = load_model(name)
    data = model.createData()
    fid = tool_frame_id(model)
    rng = np.random.default_rng(7)
    for _ in range(5):
        q, qd = random_state(model, rng)
        terms = operational_space(model, data, q, qd, frame_id=fid)
        tau_t, tau_0 = rng.normal(size=model.nv) * 5.0, rng.normal(size=model.nv) * 50.0
        a_without = task_acceleration(model, q, qd, tau_t, fid)
        a_with = task_acceleration(model, q, qd, tau_t + null_space_projector(terms) @ tau_0, fid)
        # 1e-9 m/s^2 on accelerations of order 1-1000 m/s^2: round-off only
        np.testing.assert_allclose(a_with, a_without, rtol=0, atol=1e-9)
        # and the null-space torque did change the joint motion (the test could fail)
        qdd_0 = pin.aba(model, model.createData(), q, qd, tau_t)
        qdd_1 = pin.aba(model, model.createData(), q, qd, tau_t + null_space_projector(terms) @ tau_0)
        assert np.linalg.norm(qdd_1 - qdd_0) > 1e-3


def test_pinocchio_terms_match_their_definitions():
    model = load_model("d2m2")
    data = model.createData()
    fid = tool_frame_id(model)
    q, qd = random_state(model, np.random.default_rng(11))
    terms = operational_space(model, data, q, qd, frame_id=fid)
    ref = model.createData()
    pin.computeJointJacobiansTimeVariation(model, ref, q, qd)
    pin.updateFramePlacements(model, ref)
    J = pin.getFrameJacobian(model, ref, fid, LWA)[:3]
    Jdot = pin.getFrameJacobianTimeVariation(model, ref, fid, LWA)[:3]
    np.testing.assert_allclose(terms.J, J, atol=1e-12)
    np.testing.assert_allclose(terms.Jdot_qd, Jdot @ qd, atol=1e-10)
    M = pin.crba(model, ref, q)
    M = np.triu(M) + np.triu(M, 1).T
    Minv = np.linalg.inv(M)
    np.testing.assert_allclose(np.linalg.inv(terms.Lambda), J @ Minv @ J.T, rtol=1e-10)  # eq. 5 / 9
    np.testing.assert_allclose(terms.J @ terms.Jpinv, np.eye(3), atol=1e-9)  # J J+ = I


@pytest.mark.parametrize("name", ["d2m2", "puma560"])
def test_task_space_torque_makes_each_axis_a_unit_mass(name):
    # seed 001 eq. 11: Xdd = f*, also with gravity on and a contact force F_e on the tool that
    # the torque cancels with its (here exact) estimate (eq. 10 and 12)
    model = load_model(name)
    data = model.createData()
    fid = tool_frame_id(model)
    rng = np.random.default_rng(5)
    for _ in range(5):
        q, qd = random_state(model, rng)
        a_task, F_e = rng.normal(size=3), rng.normal(size=3) * 10.0
        tau = task_space_torque(model, data, q, qd, a_task, frame_id=fid, F_e_hat=F_e)
        terms = operational_space(model, data, q, qd, frame_id=fid)
        tau_env = terms.J.T @ F_e
        np.testing.assert_allclose(task_acceleration(model, q, qd, tau + tau_env, fid), a_task, atol=1e-9)


def test_controller_task_acceleration_is_the_pd_law_with_or_without_the_null_robot():
    # target mode: f* = K1 (x_d - x) - K2 xd with K1 = 1/tau^2, K2 = 2/tau (seed 000 eq. 11);
    # the null robot (eq. 47-49) must not change it
    model = load_model("d2m2")
    fid = tool_frame_id(model)
    q, qd = Q0 + 0.01, np.array([0.01, -0.2, 0.3, 0.1, -0.1])
    target = [0.36, 0.02, -0.04]
    accs = []
    for trocar in ([], [0.35, 0.0, 0.15]):
        ctrl = OpSpace()
        ctrl.reset({"x_target": target, "tau_task": 0.05, "trocar": trocar, "joint_damping": 0.5}, dt=1e-3)
        out = ctrl.step(0.0, {"q": q, "qd": qd})
        accs.append(task_acceleration(model, q, qd, out["tau"], fid))
        f_star = (np.array(target) - out["x"]) / 0.05**2 - 2.0 / 0.05 * out["xd"]
        np.testing.assert_allclose(accs[-1], f_star, atol=1e-9)
    assert not np.allclose(accs[0], 0.0)


def test_f_star_command_with_the_contact_estimate_is_a_unit_mass():
    # command f_star (an AOB's output a) with f_hat (positive into the environment, eq. 40's
    # F_e_hat): when the environment pushes the tool back with exactly -f_hat, Xdd = f_star,
    # also with the null robot on
    model = load_model("d2m2")
    fid = tool_frame_id(model)
    qd = np.array([0.0, 0.3, -0.2, 0.1, 0.2])
    ctrl = OpSpace()
    ctrl.reset({"command": "f_star", "use_f_hat": True, "trocar": TROCAR.tolist()}, dt=1e-3)
    assert [p.name for p in ctrl.inputs] == ["q", "qd", "f_star", "f_hat"]
    f_in, f_hat = np.array([0.5, -1.0, 2.0]), np.array([3.0, -2.0, 10.0])
    out = ctrl.step(0.0, {"q": Q0, "qd": qd, "f_star": f_in, "f_hat": f_hat})
    data = model.createData()
    pin.computeJointJacobians(model, data, Q0)
    pin.updateFramePlacements(model, data)
    tau_env = pin.getFrameJacobian(model, data, fid, LWA)[:3].T @ (-f_hat)
    np.testing.assert_allclose(task_acceleration(model, Q0, qd, out["tau"] + tau_env, fid), f_in, atol=1e-9)


def test_x_des_inputs_give_the_torque_of_the_same_fixed_target():
    q, qd = Q0 + 0.02, np.array([0.01, -0.2, 0.3, 0.1, -0.1])
    target = np.array([0.36, 0.02, -0.04])
    fixed, fed = OpSpace(), OpSpace()
    fixed.reset({"x_target": target.tolist(), "trocar": TROCAR.tolist()}, dt=1e-3)
    fed.reset({"command": "x_des", "trocar": TROCAR.tolist()}, dt=1e-3)
    tau_fixed = fixed.step(0.0, {"q": q, "qd": qd})["tau"]
    tau_fed = fed.step(0.0, {"q": q, "qd": qd, "x_des": target, "v_des": np.zeros(3)})["tau"]
    np.testing.assert_allclose(tau_fed, tau_fixed, rtol=0, atol=1e-12)


# ---------------------------------------------------------------- closed loop


def simulate(params, *, T, h=5e-4, plant="d2m2"):
    """Plant of the test's own: pinocchio ABA, semi-implicit Euler, torque held over h."""
    model = load_model(plant)
    data = model.createData()
    fid = tool_frame_id(model)
    ctrl = OpSpace()
    ctrl.reset(params, dt=h)
    q, qd = Q0.copy(), np.zeros(model.nv)
    err, d_tr = [], []
    for k in range(round(T / h)):
        out = ctrl.step(k * h, {"q": q, "qd": qd})
        err.append(out["x"] - out["x_des"])
        pin.framesForwardKinematics(model, data, q)
        oMf = data.oMf[fid]
        d_tr.append(trocar_distance(oMf.translation, oMf.act(np.array([0.0, 0.0, 0.4])), TROCAR))
        qd = qd + h * pin.aba(model, data, q, qd, out["tau"])
        q = q + h * qd
    return np.array(err), np.array(d_tr)



def test_closed_loop_circle_tracks_and_keeps_the_instrument_on_the_trocar():
    # tip on a 10 mm circle at 0.5 Hz about the trocar pivot, gravity on in plant and model.
    # Bounds: the paper's own results on the real D2M2 (RMS task errors up to 0.87 mm, eq. 50;
    # mean d_tr 2.62 mm) with a perfect model and no deadtime must be beaten by far: 10x.
    params = {"circle_radius": 0.01, "circle_frequency": 0.5, "trocar": TROCAR.tolist()}
    err, d_tr = simulate(params, T=2.0)
    rms = np.sqrt((err[400:] ** 2).mean(axis=0))  # after the first 0.2 s (start with v_d != 0)
    assert np.all(rms < 0.087e-3), rms
    assert d_tr.mean() < 0.262e-3, d_tr.mean()
    # without the null-space robot the instrument leaves the trocar (the test could fail)
    _, d_free = simulate({**params, "trocar": []}, T=2.0)
    assert d_free.max() > 10 * d_tr.max(), (d_free.max(), d_tr.max())


# ---------------------------------------------------------------- parameters


def test_ports_follow_the_parameters():
    ctrl = OpSpace()
    ctrl.reset({"command": "x_des", "use_f_hat": True, "trocar": [0.3, 0.0, 0.1]}, dt=1e-3)
    assert [(p.name, p.size) for p in ctrl.inputs] == [("q", 5), ("qd", 5), ("x_des", 3), ("v_des", 3), ("f_hat", 3)]
    assert [p.name for p in ctrl.outputs] == ["tau", "x", "xd", "x_des", "P_null", "d_tr"]
    ctrl.reset({"model": "puma560"}, dt=1e-3)
    assert ctrl.inputs[0].size == 6 and ctrl.inputs[0].unit == "rad" and ctrl.outputs[0].unit == "N.m"
    assert [p.name for p in ctrl.outputs] == ["tau", "x", "xd", "x_des"]


@pytest.mark.parametrize(
    "params, match",
    [
        ({"command": "force"}, "command 'force'"),
        ({"trocar": [0.1, 0.2]}, "trocar has 2 values; expected 3"),
        ({"null_axes": [0, 3]}, "null_axes"),
        ({"tau_null": 0.0}, r"parameter tau_null: 0.0 is out of range: it must be > 0 \(in s\)"),
        ({"model": "nope"}, "unknown robot model"),
    ],
)
def test_bad_parameters_are_named(params, match):
    with pytest.raises(ValueError, match=match):
        OpSpace().reset(params, dt=1e-3)


# ---------------------------------------------------------------- against the project's robot FMU


class RobotFMU:
    """The project's robot FMU (d2m2), driven through fmpy's raw FMI 2.0 calls."""

    def __init__(self, q0, name="robot"):
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave

        from cosim.build import build_fmu

        built = build_fmu("robot", options={"model": "d2m2"})
        md = read_model_description(str(built.fmu_path))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        n = len(q0)
        self.vq, self.vqd, self.vtau = ([vr[f"{s}[{i}]"] for i in range(1, n + 1)] for s in ("q", "qd", "tau"))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(built.unzipdir),
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.setReal([vr[f"q0[{i}]"] for i in range(1, n + 1)], list(q0))
        self.fmu.exitInitializationMode()

    def run(self, ctrl, *, T, h):
        outs = []
        try:
            for k in range(round(T / h)):
                q, qd = np.array(self.fmu.getReal(self.vq)), np.array(self.fmu.getReal(self.vqd))
                out = ctrl.step(k * h, {"q": q, "qd": qd})
                outs.append({key: np.copy(val) for key, val in out.items()})
                self.fmu.setReal(self.vtau, list(out["tau"]))
                self.fmu.doStep(k * h, h)
        finally:
            self.fmu.terminate()
            self.fmu.freeInstance()
        return outs


H_SEED001 = 0.7e-3  # s, seed 001's sampling time


def test_robot_fmu_circle_with_the_trocar():
    # the closed-loop case above on the robot FMU (RK4, gravity on), at seed 001's h = 0.7 ms
    ctrl = OpSpace()
    ctrl.reset({"circle_radius": 0.01, "circle_frequency": 0.5, "trocar": TROCAR.tolist()}, dt=H_SEED001)
    outs = RobotFMU(Q0).run(ctrl, T=2.0, h=H_SEED001)
    err = np.array([o["x"] - o["x_des"] for o in outs])[300:]  # after 0.21 s
    d_tr = np.array([o["d_tr"] for o in outs])
    assert np.all(np.sqrt((err**2).mean(axis=0)) < 0.087e-3)  # 10x below seed 001 eq. 50
    assert d_tr.mean() < 0.262e-3  # 10x below seed 001's 2.62 mm


def test_robot_fmu_model_mismatch_gives_the_static_offset_by_hand():
    # The controller's d2m2 is 30 % heavier (every mass and inertia) than the plant's. Holding
    # the start pose, the prismatic (z) axis over-compensates gravity by 0.3 m g (m = all 7.1 kg)
    # while its task inertia is 1.3 m, so the PD (K1 = 1/tau^2) settles with
    # e_z = x_z - x_d,z = 0.3 g tau^2 / 1.3 = 5.66 mm above the target.
    model = load_model("d2m2")
    for i in range(1, model.njoints):
        inertia = model.inertias[i]
        model.inertias[i] = pin.Inertia(1.3 * inertia.mass, inertia.lever, 1.3 * inertia.inertia)
    ctrl = OpSpace()
    ctrl.reset({"model": model, "tau_task": 0.05, "trocar": TROCAR.tolist()}, dt=H_SEED001)
    outs = RobotFMU(Q0, name="robot_mismatch").run(ctrl, T=1.5, h=H_SEED001)  # 30 time constants
    e_z = outs[-1]["x"][2] - outs[-1]["x_des"][2]
    # 1e-6: the instrument stays vertical on the trocar, so z is decoupled from the other rows
    # and the transient has decayed (exp(-30) times 30^2); what is left is RK4 / round-off
    assert e_z == pytest.approx(0.3 * 9.81 * 0.05**2 / 1.3, rel=1e-6)


def test_wrist_force_sensor_is_minus_R_times_the_quantised_reading():
    """WristForceSensor's plain-float step against the numpy form -R (res round(F / res)) (np.round:
    half to even) on random readings and rotations: equal to a few ulp (the float step sums each row
    as written, numpy's product may fuse them), the quantum's ties rounded to even, non-finite kept."""
    from controllers.opspace import WristForceSensor, wrist_force_in_base

    rng = np.random.default_rng(3)
    sensor = WristForceSensor()
    sensor.reset({"resolution": 0.025}, dt=1e-3)
    for _ in range(500):
        F, R = rng.normal(scale=5.0, size=3), pin.Quaternion(*rng.normal(size=4)).normalized().matrix()
        want = -(R @ (0.025 * np.round(F / 0.025)))
        got = sensor.step(0.0, {"F_wrist": F, "R": R.reshape(-1)})["f"]
        np.testing.assert_allclose(got, want, rtol=0, atol=4 * np.finfo(float).eps * np.max(np.abs(F) + 0.025))
        np.testing.assert_allclose(wrist_force_in_base(F, R, resolution=0.0), -(R @ F), rtol=0, atol=1e-14 * 15)
    # ties round to even as np.round does: 0.5 -> 0, 1.5 -> 2, -2.5 -> -2 quanta; inf and nan pass through
    # the quantiser as numpy's do (and 0 x inf makes every row nan, as in numpy's product)
    for F in (np.array([0.5, 1.5, -2.5]) * 0.025, np.array([np.inf, 1.0, 2.0]), np.array([1.0, np.nan, 2.0])):
        with np.errstate(invalid="ignore"):
            want = -(np.eye(3) @ (0.025 * np.round(F / 0.025)))
        np.testing.assert_array_equal(wrist_force_in_base(F, np.eye(3), resolution=0.025), want)
