"""The optimised controller steps against their straightforward references (issue 10).

Each test builds a fast controller and its reference from tests/reference_controllers.py
with the same parameters, drives both for many steps with the same random inputs, and
compares every output after every step.

Tolerance. The steps checked by `assert_agree` do the reference's floating-point operations
in the same order, so they must agree bit for bit (any difference is a bug). The
operational-space step with a null robot, the AOB step and the decentralized step do not:
opspace shares one M^-1 between the task and the null robot and inverts the 3 x 3 task inertia
by its adjugate in plain floats, the AOB runs its prediction and command as two matrix
products over all axes, the decentralized step (C) does its own kinematics and Newton-Euler
recursion in world coordinates instead of pinocchio's; all round differently from numpy's
solve/inv, the reference's einsums and pinocchio's spatial algebra. They are held to `REL_STEP` =
1e-12 of each output's largest |value| over the run, at every step (`assert_close`). Why
that is the right bar: one reordered double operation errs by 1.1e-16 relative, and a step
is a few hundred of them through matrices of condition number up to ~1e3 on these random
states (a random q is no worse than the scenarios' arms), so an honest reordering gives
1e-14-1e-13 (measured: up to ~4e-14); a wrong term (a missing f_hat row, a Lambda in
the wrong place) gives 1e-3 or more. Over a closed-loop run the scenarios amplify rounding
differently (seed003_sac's adaptive loop turns 1e-16 into O(1) in 2 s); that is checked
on the scenarios' traces by bench/same_results.py, against the reference code's own
difference between two OpenBLAS kernels.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from controllers.aob import AOB
from controllers.decentralized import Decentralized
from controllers.human import HumanArm
from controllers.opspace import OpSpace
from controllers.teleop import TeleopMaster, TeleopSlave
from reference_controllers import (RefAOB, RefDecentralized, RefHumanArm, RefOpSpace, RefTeleopMaster,
                                   RefTeleopSlave)

REL = 1e-12       # bit-for-bit steps: also within the 1e-12 (a clearer message first)
REL_STEP = 1e-12  # reordered steps (opspace, aob, decentralized): per step, of the output's largest |value| (docstring)


def run_both(fast, ref, inputs_at, steps, dt):
    """Step `fast` and `ref` on the same inputs; return {output: (fast values, reference values)}."""
    got: dict[str, tuple[list, list]] = {}
    for k in range(steps):
        inputs = inputs_at(k)
        a = fast.step(k * dt, {name: np.copy(v) if isinstance(v, np.ndarray) else v for name, v in inputs.items()})
        b = ref.step(k * dt, inputs)
        assert a.keys() == b.keys()
        for name in a:
            assert isinstance(a[name], float) == isinstance(b[name], float), name  # size-1 ports are floats
            fa, fb = got.setdefault(name, ([], []))
            fa.append(np.array(a[name], dtype=float))  # copied: a fast step reuses its output arrays
            fb.append(np.array(b[name], dtype=float))
    return got


def assert_agree(got):
    for name, (a, b) in got.items():
        a, b = np.array(a), np.array(b)
        scale = max(np.max(np.abs(b)), 1e-300)
        err = np.max(np.abs(a - b)) / scale
        assert err <= REL, f"{name}: fast and reference differ by {err:.3g} of max |{name}| = {scale:.3g}"
        assert np.array_equal(a, b), f"{name}: fast and reference differ in the last bits ({err:.3g} relative)"


def assert_close(got, rel=REL_STEP):
    """Every output at every step within `rel` of its largest |value| over the run (reference's)."""
    for name, (a, b) in got.items():
        a, b = np.array(a), np.array(b)
        assert np.all(np.isfinite(b)), name
        scale = max(np.max(np.abs(b)), 1e-300)
        err = np.max(np.abs(a - b)) / scale
        assert err <= rel, f"{name}: fast and reference differ by {err:.3g} of max |{name}| = {scale:.3g}"


def pair(cls, ref_cls, params, dt):
    fast, ref = cls(), ref_cls()
    fast.reset(params, dt=dt)
    ref.reset(params, dt=dt)
    return fast, ref


# ------------------------------------------------------------------ opspace

#: per-step bar of the cases with ``null_inertia: projected``: (J_n M^-1 N^T J_n^T) is the small
#: difference of two large terms on these random states (entries ~0.003-0.02 from terms ~33: four
#: digits cancel), so the reference's own Lambda_null errs by ~6e-12 and the fast one's by ~2e-12
#: of its size (both measured against a 40-digit mpmath evaluation at the first state); the torque
#: difference of the two steps, up to ~5e-11 of max |tau|, is that error, not a wrong term
REL_PROJECTED = 1e-10


OPSPACE_CASES = {
    # seed001_teleop_trocar.yaml's ops: d2m2, f_star, trocar, no gravity
    "trocar": ({"model": "d2m2", "command": "f_star", "gravity": False,
                "trocar": [0.438791281, 0.0, 0.1], "instrument_base": [0.0, 0.0, 0.4]}, "f_star", False),
    # seed000's and seed003's ops: puma560, f_star, f_hat, gravity
    "puma": ({"model": "puma560", "command": "f_star", "use_f_hat": True, "gravity": True}, "f_star", True),
    # the target / circle command, a null robot on one axis, joint damping, no induced-force term
    "circle": ({"model": "d2m2", "circle_radius": 0.02, "circle_frequency": 0.5, "joint_damping": 0.3,
                "trocar": [0.4, 0.05, 0.1], "null_axes": [1], "compensate_induced": False,
                "use_f_hat": True}, "target", True),
    "x_des": ({"model": "puma560", "command": "x_des", "joint_damping": 0.1}, "x_des", False),
    # seed001_paper_rig.yaml's ops: the null robot's AOB (Fig. 5, Table I) and a model 15 % heavy
    "null_aob": ({"model": "d2m2", "command": "f_star", "gravity": False, "trocar": [0.438791281, 0.0, 0.1],
                  "instrument_base": [0.0, 0.0, 0.4], "null_control": "aob", "null_inertia": "projected",
                  "inertia_scale": 1.15},
                 "f_star", False),
    "null_aob_one_axis": ({"model": "d2m2", "trocar": [0.4, 0.05, 0.1], "null_axes": [1], "null_control": "aob",
                           "null_inertia": "projected", "inertia_scale": [1.1, 0.9, 1.2, 0.85, 1.15]}, "target", True),
    # a tool frame that the C trocar step must place itself: rotated and offset in its joint, and
    # carried by joint 4 of 6 (joints 5 and 6 do not move it: zero columns in its Jacobian)
    "rotated_tool": ({"model": "probe_on_joint_4", "tool": "probe", "trocar": [0.3, -0.1, 0.5],
                      "instrument_base": [0.05, -0.02, 0.3], "joint_damping": 0.2}, "target", False),
}


def _probe_model() -> pin.Model:
    """puma560 with a frame "probe" on joint 4, rotated (0.3, -0.5, 0.8 rad) and 0.1 m off its origin."""
    from cosim.models import load_model

    model = load_model("puma560")
    placement = pin.SE3(pin.rpy.rpyToMatrix(0.3, -0.5, 0.8), np.array([0.1, -0.05, 0.08]))
    model.addFrame(pin.Frame("probe", 4, 0, placement, pin.FrameType.OP_FRAME))
    return model


def test_the_trocar_step_refuses_copies_of_pinocchio_data():
    # the C step reads pinocchio's Data in place: an array that is a copy (owns its memory) is refused
    from controllers.opspace import _pinocchio_address

    with pytest.raises(ValueError, match="returns copies of its Data arrays"):
        _pinocchio_address(lambda: np.zeros(3))


@pytest.mark.parametrize("case", sorted(OPSPACE_CASES))
def test_opspace_fast_step_matches_the_reference(case):
    params, command, use_f_hat = OPSPACE_CASES[case]
    if params["model"] == "probe_on_joint_4":
        params = {**params, "model": _probe_model()}
    fast, ref = pair(OpSpace, RefOpSpace, params, 1e-3)
    model = fast.model
    rng = np.random.default_rng(10)
    q0 = pin.neutral(model) + rng.uniform(-0.3, 0.3, model.nq)

    def inputs_at(k):
        q = q0 + 0.1 * np.sin(0.01 * k + np.arange(model.nq))  # a smooth path through random states
        ins = {"q": q, "qd": rng.normal(size=model.nv)}
        if command == "f_star":
            ins["f_star"] = rng.normal(size=3)
        if command == "x_des":
            ins["x_des"], ins["v_des"] = rng.normal(size=3), rng.normal(size=3)
        if use_f_hat:
            ins["f_hat"] = rng.normal(size=3)
        return ins

    got = run_both(fast, ref, inputs_at, 300, 1e-3)
    if "trocar" not in params:  # the task alone keeps the reference's operations (OpSpace._task_step)
        assert_agree(got)
    else:
        assert_close(got, REL_PROJECTED if params.get("null_inertia") == "projected" else REL_STEP)


# ------------------------------------------------------------------ aob


AOB_TABLE_I = {"Ks": 300.0, "K2": 5.0, "tau": 0.05, "Td": 0.0035, "Q11": 1e-9, "Qii": 1e-12, "Qp": 1e-3, "R": 100.0}
AOB_CASES = {
    # seed001_teleop_trocar.yaml's aob: 3 axes, online Kalman, f_d from a port
    "seed001": ({"axes": 3, **AOB_TABLE_I, "kalman": "online", "f_d_input": True}, 7e-4),
    # aob_margins.yaml / seed 000: one axis, size-1 ports as floats
    "one_axis": ({"axes": 1, "Ks": 100.0, "K2": 20.0, "tau": 0.05, "Td": 0.006, "Q11": 1e-9, "Qii": 1e-9,
                  "Qp": 1e-2, "R": 1e-3, "f_d": 1.0}, 2e-3),
    "steady": ({"axes": 2, **AOB_TABLE_I, "kalman": "steady", "f_d": [1.0, -2.0]}, 7e-4),
    "position": ({"axes": 2, "mode": "position", "K2": 0.0, "tau": 0.0035, "Td": 0.0021, "Q11": 1e-9,
                  "Qii": 1e-12, "Qp": 1e-3, "R": 1e-6, "f_d_input": True}, 7e-4),
    # seed000_puma_adaptation.yaml's: stiffness adaptation (eq. 61, 65) changes Phi_n and L on the way
    "adapt": ({"axes": 1, "Ks": 100.0, "K2": 20.0, "tau": 0.05, "Td": 0.006, "Q11": 1e-9, "Qii": 1e-9,
               "Qp": 1e-2, "R": 1e-3, "f_d": 5.0, "adapt": True, "adapt_tol": 0.01}, 2e-3),
    # seed000_puma_adaptation.yaml's aob: 3 axes, adapted one at a time (the others' K_k from the table)
    "adapt3": ({"axes": 3, "Ks": 100.0, "K2": 80.0, "tau": 0.075, "Td": 0.006, "Q11": 1e-9, "Qii": 1e-12,
                "Qp": 1e-3, "R": 85.0, "f_d": [1.0, 0.0, 0.0], "adapt": True}, 2e-3),
}


@pytest.mark.parametrize("case", sorted(AOB_CASES))
def test_aob_fast_step_matches_the_reference(case):
    params, dt = AOB_CASES[case]
    fast, ref = pair(AOB, RefAOB, params, dt)
    n = fast.n
    rng = np.random.default_rng(11)
    ports = {p.name for p in fast.inputs}

    def value(v):
        return float(v[0]) if n == 1 else v

    def inputs_at(k):
        ins = {}
        if "f" in ports:
            # in and out of contact (|f| > f_contact), so that adaptation has something to fit
            x = 0.01 * np.sin(0.003 * k + np.arange(n)) + 1e-4 * rng.normal(size=n)
            ins["x"] = value(x)
            ins["f"] = value(np.where(x > 0, 800.0 * x, 0.0) + 0.01 * rng.normal(size=n))
        else:
            ins["x"] = value(0.01 * rng.normal(size=n))
        if "v" in ports:
            ins["v"] = value(rng.normal(size=n))
        for ref_port in ("f_d", "x_d"):
            if ref_port in ports:
                ins[ref_port] = value(rng.normal(size=n))
        return ins

    # 3000 steps: past the Kalman recursion's convergence, where the fast step stops re-solving it
    assert_close(run_both(fast, ref, inputs_at, 3000, dt))


# ------------------------------------------------------------------ teleop and human arm


@pytest.mark.parametrize("n", [1, 3])
@pytest.mark.parametrize("reflect", [False, True])
def test_teleop_master_fast_step_matches_the_reference(n, reflect):
    fast, ref = pair(TeleopMaster, RefTeleopMaster, {"n": n, "reflect": reflect, "Kv": 800.0, "beta_f": 0.4}, 1e-3)
    rng = np.random.default_rng(12)
    value = (lambda v: float(v[0])) if n == 1 else (lambda v: v)
    names = ("f_s",) if reflect else ("x_m", "x_s")
    assert_agree(run_both(fast, ref, lambda k: {m: value(rng.normal(size=n)) for m in names}, 200, 1e-3))


@pytest.mark.parametrize("n", [1, 3])
def test_teleop_slave_fast_step_matches_the_reference(n):
    fast, ref = pair(TeleopSlave, RefTeleopSlave, {"n": n, "Kv": 800.0, "beta_p": 0.6, "B_s": 30.0}, 1e-3)
    rng = np.random.default_rng(13)
    value = (lambda v: float(v[0])) if n == 1 else (lambda v: v)
    assert_agree(run_both(fast, ref, lambda k: {m: value(rng.normal(size=n)) for m in ("x_m", "x_s", "v_s")},
                          200, 1e-3))


HUMAN_CASES = {
    "sine1": {"n": 1, "center": 0.1, "amplitude": 0.05, "frequency": 0.5, "phase": 0.3},
    "sine3": {"n": 3, "center": [0.1, 0.0, -0.1], "amplitude": [0.05, 0.02, 0.0], "frequency": 0.25},
    "waypoints2": {"n": 2, "waypoints": [[0.0, 0.0, 0.0], [0.05, 0.1, -0.1], [0.2, 0.0, 0.3]]},
    "waypoints1": {"n": 1, "waypoints": [[0.01, 0.0], [0.1, 0.2]]},
    # seed001_paper_rig.yaml's hand: the band-limited intent, fading in over the 300 steps
    "multisine3": {"n": 3, "multisine_rms": [0.01, 0.01, 0.007], "center": [0.1, 0.0, -0.1], "fade_in": 0.2},
    "multisine1": {"n": 1, "multisine_rms": 0.01, "seed": 4, "fade_in": 0.0},
}


@pytest.mark.parametrize("case", sorted(HUMAN_CASES))
def test_human_arm_fast_step_matches_the_reference(case):
    params = {"K_h": 150.0, "D_h": 5.0, **HUMAN_CASES[case]}
    fast, ref = pair(HumanArm, RefHumanArm, params, 1e-3)
    n = fast.n
    rng = np.random.default_rng(14)
    value = (lambda v: float(v[0])) if n == 1 else (lambda v: v)
    got = run_both(fast, ref, lambda k: {m: value(rng.normal(size=n)) for m in ("x_m", "v_m")}, 300, 1e-3)
    if "multisine_rms" in HUMAN_CASES[case]:
        # math.sin/cos for np.sin/cos: the same bits where numpy calls libm (here), an ulp apart
        # where it has its own SIMD sine; the rest in the reference's order
        assert_close(got)
    else:
        assert_agree(got)


# ------------------------------------------------------------------ decentralized (seed 004)


@pytest.mark.parametrize("adaptive, payload_com", [(True, (0.0, 0.0, 0.0)), (False, (0.0, 0.0, 0.0)),
                                                  (True, (0.03, -0.02, 0.05))])
def test_decentralized_fast_step_matches_the_reference(adaptive, payload_com):
    # seed004's controller: h = 0.1 ms, period 10; times k h as the orchestrator makes them (the
    # look-ahead of the fast step is used when t_k + dt is the same float as t_k+1, not always).
    # The C step's kinematics and dynamics are its own (not pinocchio's): held to REL_STEP per
    # step (module docstring; measured: u within 9e-14 of its largest |value|, theta 3e-15, q_nom
    # bit for bit: Newton and the Jacobian are pinocchio's operations, the solves numpy's dgesv). A
    # payload off the tool point puts the sensitivity's and the pressures' payload term off the
    # last joint's axes.
    h, period = 1e-4, 10
    params = {"adaptive": adaptive, "payload_design": 0.0 if adaptive else 10.0, "payload_com": payload_com}
    fast, ref = pair(Decentralized, RefDecentralized, params, period * h)
    n = fast.n
    rng = np.random.default_rng(15)
    nominal = Decentralized()
    nominal.reset(params, dt=period * h)

    def inputs_at(k):
        # near the nominal motion, with the torques of a 4 kg payload (so that the estimate moves)
        q0, v0, a0 = nominal.nominal(k * period * h)
        q, dq = q0 + 1e-3 * rng.normal(size=n), v0 + 1e-2 * rng.normal(size=n)
        nominal.set_payload(4.0)
        P = pin.rnea(nominal.model, nominal.data, q, dq, a0) + 0.5 * rng.normal(size=n)
        nominal.set_payload(0.0)
        return {"q": q, "dq": dq, "p": 1e6 * rng.normal(size=n), "P": P}

    got = {}
    for k in range(1000):  # the whole motion (T = 0.8 s) and some hold
        ins = inputs_at(k)
        t = (k * period) * h
        a, b = fast.step(t, {m: v.copy() for m, v in ins.items()}), ref.step(t, ins)
        for name in a:
            fa, fb = got.setdefault(name, ([], []))
            fa.append(np.array(a[name], dtype=float))
            fb.append(np.array(b[name], dtype=float))
    assert_close(got)
    u = np.array(got["u"][1])
    assert np.any(np.abs(u) < 0.0099)  # not every command saturated: the arithmetic is compared
    if adaptive:
        assert len(set(np.array(got["theta"][1]).tolist())) > 10  # the estimate moved: the look-ahead was re-keyed


def test_decentralized_step_far_from_the_nominal_state_matches_the_reference():
    # random joint states anywhere in +-1 rad (+-0.3 m for the prismatic joint), rates of +-2,
    # a random payload estimate in [0, 11] kg (the grid is 0-10; a negative one would bring the
    # last body's mass, 0.26 kg, near 0, where pinocchio's inertia sum divides by it): the kinematics, the
    # Newton-Euler torques and the sensitivity away from the nominal line
    fast, ref = pair(Decentralized, RefDecentralized, {"payload_com": (0.01, 0.02, -0.03)}, 1e-3)
    n = fast.n
    rng = np.random.default_rng(21)
    scale = np.array([1.0, 1.0, 0.3, 1.0, 1.0, 1.0])

    def inputs_at(k):
        fast.theta = ref.theta = fast._ctx.theta = float(rng.uniform(0.0, 11.0))  # the step's estimate
        return {"q": fast.q_A + scale * rng.uniform(-1, 1, n), "dq": 2.0 * rng.uniform(-1, 1, n),
                "p": 1e6 * rng.normal(size=n), "P": 200.0 * rng.normal(size=n)}

    got = run_both(fast, ref, inputs_at, 200, 4e-3)  # t = k 4 ms: never the look-ahead's t + 1 ms
    assert_close(got)
    assert np.mean(np.abs(np.array(got["u"][1])) < 0.0099) > 0.04  # some commands not saturated (measured: 8 %)
    assert len(set(np.array(got["theta"][1]).tolist())) > 10  # the estimator moved the estimate (often to a bound)
