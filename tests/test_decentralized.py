"""Decentralized LQ control with payload estimation (seed 004, eq. 1-19) on the hydraulic6 model.

The closed-loop plant is cosim.models' hydraulic6 (our reading of Table 1) with a point payload
at the tool point, driven by the order-3 actuators of controllers.decentralized's table in
joint coordinates (our choice: the paper gives no actuator data), integrated in Python:
pin.aba with the actuators' own inertia as armature, pressures by semi-implicit Euler at 50 us.
"""

from __future__ import annotations

import control
import numpy as np
import pinocchio as pin
import pytest

from controllers.decentralized import (
    HYDRAULIC6_ACTUATORS,
    Decentralized,
    GainSchedule,
    estimator_update,
    free_subsystem,
    local_gains,
    payload_inertia,
    payload_sensitivity,
    triangular_profile,
)
from cosim.models import load_model

DT = 1e-3
PI = 5.0  # Table 2 of seed 004: Pi = 5


@pytest.fixture(scope="module")
def ctrl():
    c = Decentralized()
    c.reset({}, dt=DT)
    return c


def test_free_subsystem_moves_inertia_and_gravity_stiffness_into_eq_1():
    act = HYDRAULIC6_ACTUATORS[1]
    H, h = 31.0, -120.0
    A_hat, b_hat, f_hat = free_subsystem(act, H, h)
    A, b, f = act.matrices()
    rng = np.random.default_rng(4)
    x, u, Pt = rng.normal(size=3) * [0.1, 0.5, 1e6], 0.003, 7.0
    xdot = A_hat @ x + b_hat * u + f_hat * Pt
    # eq. (1) with the load of eq. (8), P = H q'' + h q + P~, must hold for the same derivative
    np.testing.assert_allclose(xdot, A @ x + b * u + f * (H * xdot[1] + h * x[0] + Pt), rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("joint", [0, 2, 4])
def test_continuous_local_regulator_has_degree_of_stability_pi(joint):
    A_hat, b_hat, _ = free_subsystem(HYDRAULIC6_ACTUATORS[joint], 2.0, 0.0)
    Q, r = np.diag([1e4, 1e2, 1e-12]), 1e4
    D = local_gains(A_hat, b_hat, Q, r, PI)
    assert np.max(np.linalg.eigvals(A_hat - np.outer(b_hat, D)).real) < -PI
    # D = r^-1 b^T K with K the Riccati solution of eq. (13) on A + Pi I (python-control's care)
    S = np.diag([1e-2, 1e-1, 1e6])  # the same unit-order scaling, so care is well conditioned
    K, _, _ = control.care(np.linalg.solve(S, (A_hat + PI * np.eye(3)) @ S), np.linalg.solve(S, b_hat[:, None]),
                           S @ Q @ S, np.array([[r]]))
    np.testing.assert_allclose(D, (b_hat[None, :] @ np.linalg.inv(S).T @ K @ np.linalg.inv(S) / r).ravel(), rtol=1e-6)


@pytest.mark.parametrize("joint", range(6))
def test_sampled_local_regulators_keep_poles_inside_exp_minus_pi_h(ctrl, joint):
    rho = np.exp(-PI * DT)
    for mass in (0.0, 10.0):
        A_hat, b_hat, _ = ctrl.free_subsystems(mass)[joint]
        D = ctrl.design_gains(mass)[joint]
        sysd = control.c2d(control.ss(A_hat, b_hat[:, None], np.eye(3), np.zeros((3, 1))), DT)
        z = np.linalg.eigvals(np.asarray(sysd.A) - np.asarray(sysd.B) @ D[None, :])
        assert np.max(np.abs(z)) < rho  # the sampled analogue of Re(s) < -Pi
        # and D is the gain of the discrete Riccati equation on (A_d / rho, B_d / rho) (control.dare),
        # in the unit-order state scaling (1 cm, 10 cm/s, 1 MPa) that keeps it well conditioned
        S = np.diag([1e-2, 1e-1, 1e6])
        Az, Bz = np.linalg.solve(S, np.asarray(sysd.A) @ S) / rho, np.linalg.solve(S, np.asarray(sysd.B)) / rho
        _, _, G = control.dare(Az, Bz, S @ ctrl.Q @ S * DT, np.array([[ctrl.r * DT]]))
        np.testing.assert_allclose((G @ np.linalg.inv(S)).ravel(), D, rtol=1e-9)


def test_gain_schedule_interpolates_precomputed_gains(ctrl):
    sched = ctrl.schedule
    np.testing.assert_allclose(sched(5.0), ctrl.design_gains(5.0), rtol=1e-9)
    np.testing.assert_allclose(sched(6.25), 0.5 * (ctrl.design_gains(5.0) + ctrl.design_gains(7.5)), rtol=1e-9)
    np.testing.assert_array_equal(sched(-1.0), sched(0.0))
    np.testing.assert_array_equal(sched(12.0), sched(10.0))
    # the payload raises the gains of the joints that carry it (shoulder), as in Table 2
    assert sched(10.0)[1, 0] > sched(0.0)[1, 0]
    with pytest.raises(ValueError, match="increase strictly"):
        GainSchedule([0.0, 5.0, 5.0], np.zeros((3, 6, 3)))


def test_triangular_profile():
    T = 0.8
    assert triangular_profile(T / 2, T) == pytest.approx((0.5, 2 / T, 4 / T**2))
    assert triangular_profile(T, T) == (1.0, 0.0, 0.0)
    s = [triangular_profile(t, T)[0] for t in np.linspace(0, T, 801)]
    assert np.all(np.diff(s) >= 0)


def test_payload_sensitivity_is_the_derivative_of_the_torques(ctrl):
    model = load_model("hydraulic6")
    data = model.createData()
    q, v, a = ctrl.nominal(0.3)
    com = ctrl.payload_com
    S = payload_sensitivity(model, data, q, v, a, com)
    tau0 = pin.rnea(model, data, q, v, a).copy()
    model.inertias[6] = model.inertias[6] + payload_inertia(3.0, com)
    np.testing.assert_allclose(pin.rnea(model, data, q, v, a) - tau0, 3.0 * S, rtol=1e-9, atol=1e-9)


def test_estimator_recovers_a_known_payload_on_the_nominal_trajectory(ctrl):
    # kinematic run: the robot is exactly on the nominal trajectory, torques from the model + 6.3 kg
    truth = load_model("hydraulic6")
    truth.inertias[6] = truth.inertias[6] + payload_inertia(6.3, ctrl.payload_com)
    td, nd = truth.createData(), ctrl.model.createData()
    theta = 0.0
    for t in np.arange(0.0, 0.8, 0.05):
        q, v, a = ctrl.nominal(t)
        S = payload_sensitivity(ctrl.model, nd, q, v, a, ctrl.payload_com)
        dP = pin.rnea(truth, td, q, v, a) - pin.rnea(ctrl.model, nd, q, v, a)
        theta = estimator_update(theta, dP, S, gain=1.0, eps=1e-6, bounds=(0.0, 10.0))
    assert theta == pytest.approx(6.3, abs=1e-6)  # eq. (19) with a = 1 is exact for an exact model
    # dead zone (18) and projection onto Theta = [0, 10] kg
    assert estimator_update(2.0, S * 2.0 + 0.1, S, gain=1.0, eps=1.0, bounds=(0, 10)) == 2.0
    assert estimator_update(0.0, S * 15.0, S, gain=1.0, eps=1e-6, bounds=(0, 10)) == 10.0


def simulate(payload, params, *, T=1.0, substeps=20):
    plant = load_model("hydraulic6")
    fid = plant.getFrameId("tool")
    plant.inertias[6] = plant.inertias[6] + payload_inertia(payload, plant.frames[fid].placement.translation)
    acts = HYDRAULIC6_ACTUATORS
    plant.armature = np.array([a.M for a in acts])
    disp, B = np.array([a.disp for a in acts]), np.array([a.B for a in acts])
    c = np.array([4 * a.beta / a.V_t for a in acts])
    Kq, Kce, umax = (np.array([getattr(a, k) for a in acts]) for k in ("K_q", "K_ce", "u_max"))
    data = plant.createData()
    ctrl = Decentralized()
    ctrl.reset(params, dt=DT)
    q, v, a = ctrl.q_A.copy(), np.zeros(6), np.zeros(6)
    p = pin.computeGeneralizedGravity(plant, data, q) / disp  # at rest, holding the true payload
    rows = []
    h = DT / substeps
    for k in range(int(round(T / DT))):
        out = ctrl.step(k * DT, {"q": q, "dq": v, "p": p, "P": disp * p - B * v - plant.armature * a})
        u = np.clip(out["u"], -umax, umax)
        for _ in range(substeps):
            a = pin.aba(plant, data, q, v, disp * p - B * v)
            p = p + h * c * (Kq * u - disp * v - Kce * p)
            v = v + h * a
            q = q + h * v
        rows.append(np.concatenate([[k * DT], q - out["q_nom"], [out["theta"]]]))
    return np.array(rows)


@pytest.fixture(scope="module")
def runs():
    return {
        "adaptive_10": simulate(10.0, {}),
        "adaptive_0": simulate(0.0, {}),
        "fixed0_10": simulate(10.0, {"adaptive": False, "payload_design": 0.0}),
    }


def test_adaptive_control_tracks_for_any_payload(runs):
    for name in ("adaptive_10", "adaptive_0"):
        err = np.abs(runs[name][:, 1:7]).max()
        # our actuators, Q and r: sub-mrad / sub-mm tracking (the paper's Fig. 3 shows ~0.01-0.08 rad for
        # fixed gains; it gives no number for adaptive, so the bound is ours: 2 mrad or 2 mm)
        assert err < 2e-3, name


def test_estimate_converges_to_the_payload(runs):
    t, theta = runs["adaptive_10"][:, 0], runs["adaptive_10"][:, 7]
    # Fig. 4 of seed 004: the estimate settles within a fraction of the 0.8 s motion. Ours: within
    # 0.1 kg after 0.3 s, except for 50 ms after the acceleration jumps at T/2 = 0.4 s and T = 0.8 s,
    # where the nominal acceleration q0'' used by eq. (17-18) jumps and the real one cannot; the paper
    # says the reversal moves its estimate "only about 10 %", so 1 kg (10 %) is the bound there.
    jumps = ((t >= 0.4) & (t < 0.45)) | ((t >= 0.8) & (t < 0.85))
    settled = (t >= 0.3) & ~jumps
    assert np.all(np.abs(theta[settled] - 10.0) < 0.1)
    assert np.all(np.abs(theta[t >= 0.3] - 10.0) < 1.0)
    assert np.all(np.abs(runs["adaptive_0"][:, 7][settled]) < 0.1)


def test_fixed_gains_for_the_wrong_payload_track_worse(runs):
    worst_adaptive = np.abs(runs["adaptive_10"][:, 1:7]).max()
    worst_fixed = np.abs(runs["fixed0_10"][:, 1:7]).max()
    assert worst_fixed > 5.0 * worst_adaptive


def test_a_joint_the_c_step_cannot_compute_is_refused_by_name():
    # a spherical wrist is not a revolute or prismatic joint: reset says which joint, before the design
    model = load_model("hydraulic6")
    bad = pin.Model()
    parent = 0
    for j in range(1, model.njoints):
        joint = pin.JointModelSpherical() if j == 5 else model.joints[j]
        parent = bad.addJoint(parent, joint, model.jointPlacements[j], model.names[j])
        bad.appendBodyToJoint(parent, model.inertias[j], pin.SE3.Identity())
    with pytest.raises(ValueError, match=r"joint 'joint5'.*JointModelSpherical.*revolute and prismatic"):
        Decentralized().reset({"model": bad}, dt=DT)


def test_an_unreachable_nominal_point_stops_the_step_with_the_point():
    c = Decentralized()
    c.reset({}, dt=DT)
    # the line now runs 1e300 m (the design's line was reachable; the telescopic arm reaches any
    # point of moderate size): at t + dt the nominal point is 3e294 m out
    c._ctx.d[:] = [1e300, 0.0, 0.0]
    ins = {"q": c.q_A, "dq": np.zeros(6), "p": np.zeros(6), "P": np.zeros(6)}
    with pytest.raises(ValueError, match=r"cannot reach \[3\.12\d*e\+294, 1\.14, 1\.342\] m with joints 1-3"):
        c.step(0.0, ins)


def test_the_c_step_without_numpys_dgesv_agrees_to_rounding():
    # another numpy build (no ILP64 dgesv to call): the C step's own elimination, to rounding
    from reference_controllers import RefDecentralized

    fast, ref = Decentralized(), RefDecentralized()
    fast.reset({}, dt=DT)
    ref.reset({}, dt=DT)
    # with the numpy this project installs (its scipy-openblas, ILP64) the dgesv is found
    assert fast._ctx.dgesv, "numpy.linalg.solve's dgesv not found: the C step would not match the reference's bits"
    fast._ctx.dgesv = None
    rng = np.random.default_rng(3)
    us, refs = [], []
    for k in range(300):
        ins = {"q": fast.q_A + 1e-3 * rng.normal(size=6), "dq": 1e-2 * rng.normal(size=6),
               "p": 1e5 * rng.normal(size=6), "P": 50.0 * rng.normal(size=6)}
        a, b = fast.step(k * DT, {m: v.copy() for m, v in ins.items()}), ref.step(k * DT, ins)
        us.append(np.r_[a["u"], a["q_nom"], a["theta"]])
        refs.append(np.r_[b["u"], b["q_nom"], b["theta"]])
    us, refs = np.array(us), np.array(refs)
    scale = np.max(np.abs(refs), axis=0).clip(1e-300)
    assert np.max(np.abs(us - refs) / scale) < 1e-12  # a few ulp a step (tests/test_controller_fast_paths.py)
