"""The Cartesian admittance's fast step against its straightforward reference (issue 10, seed 002).

`controllers.admittance.CartesianAdmittance.step` (pinocchio's kinematics, the algebra in
controllers/_admittance_step.c) and `RefCartesianAdmittance.step` (tests/reference_controllers.py,
the step as it was: six RNEA base wrenches, numpy/LAPACK/scipy) are driven with the same random
joint states and base wrenches. Before each step the fast controller is given the reference's
state (s, q_d), so each comparison is one step's error, not an accumulated one.

Tolerance: each output and the new state within 1e-11 of that field's largest magnitude over
the run. The two steps compute the same quantities by different floating-point operations
(LU and Cholesky in C against LAPACK's dgesv and dsygvd, Jacobi rotations against dsygvd's
tridiagonal QR, a Pade approximant chosen by the 1-norm against scipy's Al-Mohy-Higham
choice, M_c and C_1 q_d' from the centroidal map against RNEA differences), each good to a
few ulp times the problem's conditioning; measured, the largest one-step difference is 3e-13 of
max |tau| (the `position` case, whose P is set L with a 3-D task) and about 1e-14 elsewhere.
1e-11 leaves a margin of 30 over that and is far below what a wrong term gives (the
c x l' term of C_1 q_d' dropped from the moment row the x-z task uses: 2e-4 of max |s|; checked). Over whole runs the difference is judged by bench/same_results.py against the
reference's own OpenBLAS-kernel spread (docs/architecture.md, "The same run").

Periods of 0.5 ms (the scenarios'), 10 ms, 50 ms and 0.5 s take the exponential through Pade
orders 3 to 13 and through scaling and squaring.
"""

from __future__ import annotations

import numpy as np
import pytest

from controllers.admittance import CartesianAdmittance
from reference_controllers import RefCartesianAdmittance
from test_admittance_cartesian import GAINS_L, TABLE_III, planar3, planar3_spatial

Q0_XZ = np.array([-np.pi / 2, np.pi / 2, 0.0])  # seed002_planar3_fig6.yaml's q0
Q0_XY = np.array([np.pi / 2, -np.pi / 2, 0.0])  # test_admittance_cartesian's Q0
CASES = {
    # seed002_planar3_fig6.yaml's adm: law (24), set L
    "fig6": ({"model": "planar3", "task": "planar_xz", **TABLE_III, "P": GAINS_L}, Q0_XZ),
    # seed002_planar3_fig8.yaml's: law (28), set H
    "fig8": ({"model": "planar3", "task": "planar_xz", **TABLE_III, "P": (5e4, 5e4, 1e4), "corrected": True}, Q0_XZ),
    "g_b_at_q_d": ({"model": "planar3", "task": "planar_xz", **TABLE_III, "g_b_at": "q_d", "ik_iterations": 3},
                   Q0_XZ),
    # rows (0, 1, 5) of the frame Jacobian, gravity along -y
    "planar_xy": ({"model": planar3(), "frame": "ee", "task": "planar_xy", **TABLE_III, "P": GAINS_L,
                   "corrected": True}, Q0_XY),
    "position": ({"model": planar3_spatial(), "frame": "ee", "task": "position", "Md": (5.0, 5.0, 5.0),
                  "Dd": (31.3, 31.3, 31.3), "Kd": (100.0, 100.0, 100.0), "x0": (0.5, 0.1, 0.2)},
                 np.array([0.3, -0.6, 1.2])),
}
RTOL = 1e-11  # of a field's largest magnitude over the run (module docstring)


def _drive(params, q0, dt, steps=200):
    """Largest difference / largest magnitude of each output and state field over `steps` synchronised steps."""
    fast, ref = CartesianAdmittance(), RefCartesianAdmittance()
    fast.reset(params, dt=dt)
    ref.reset(params, dt=dt)
    rng = np.random.default_rng(20)
    weight = np.array([0.0, 0.0, 88.3, 0.0, -30.0, 0.0])  # about the arm's own base wrench
    diff: dict = {}
    size: dict = {}
    for k in range(steps):
        inputs = {"q": q0 + 0.05 * np.sin(0.01 * k + np.arange(3)) + 1e-3 * rng.normal(size=3),
                  "dq": 0.1 * rng.normal(size=3), "F_b": weight + rng.normal(size=6)}
        if ref.q_d is not None:  # the reference's state, and no J(q_d) kept from the fast step's own q_d
            fast.s[:] = ref.s
            fast.q_d[:] = ref.q_d
            fast._ctx.J_valid = 0
        a = fast.step(k * dt, {name: v.copy() for name, v in inputs.items()})
        b = ref.step(k * dt, inputs)
        assert a.keys() == b.keys()
        for name, x, y in [(name, a[name], b[name]) for name in a] + [("s", fast.s, ref.s), ("q_d", fast.q_d, ref.q_d)]:
            assert np.all(np.isfinite(y)) and np.all(np.isfinite(x)), (k, name)
            diff[name] = max(diff.get(name, 0.0), float(np.max(np.abs(np.subtract(x, y)))))
            size[name] = max(size.get(name, 0.0), float(np.max(np.abs(y))))
    return {name: diff[name] / size[name] for name in diff}


@pytest.mark.parametrize("case", sorted(CASES))
def test_cartesian_admittance_fast_step_matches_the_reference(case):
    params, q0 = CASES[case]
    rel = _drive(params, q0, 5e-4)
    assert max(rel.values()) <= RTOL, {name: f"{v:.2g}" for name, v in rel.items()}


@pytest.mark.parametrize("dt", [1e-2, 5e-2, 0.5])
def test_fast_step_matches_the_reference_at_long_periods(dt):
    # the exponential of the block matrix at higher Pade orders and with squaring (norm ~ 20 dt)
    params, q0 = CASES["fig6"]
    rel = _drive(params, q0, dt, steps=3)  # longer, the random inputs drive x_d out of reach
    assert max(rel.values()) <= RTOL, {name: f"{v:.2g}" for name, v in rel.items()}


def test_fast_step_rejects_a_stiffness_beyond_the_joint_gains_as_the_reference_does():
    params, q0 = CASES["fig8"]
    ctrl = CartesianAdmittance()
    ctrl.reset({**params, "Kd": (1e6, 1e6, 1e5)}, dt=5e-4)
    with pytest.raises(ValueError, match="not positive definite"):
        ctrl.step(0.0, {"q": q0, "dq": np.zeros(3), "F_b": np.zeros(6)})


def test_inputs_refilled_in_place_are_read_where_they_are_as_copies_are():
    # the loop's way (the same arrays each step, refilled), against fresh arrays each step, and
    # a non-contiguous view and a list (copied): the same outputs, bit for bit
    params, q0 = CASES["fig8"]
    ctrls = [CartesianAdmittance() for _ in range(3)]
    for c in ctrls:
        c.reset(params, dt=5e-4)
    buf = np.zeros(12)
    same = {"q": buf[:3], "dq": buf[3:6], "F_b": buf[6:12]}
    rng = np.random.default_rng(24)
    for k in range(50):
        q, dq, F_b = q0 + 1e-3 * rng.normal(size=3), 1e-2 * rng.normal(size=3), rng.normal(size=6)
        same["q"][:], same["dq"][:], same["F_b"][:] = q, dq, F_b
        strided = np.zeros((3, 2))
        strided[:, 0] = dq
        outs = [ctrls[0].step(0.0, same), ctrls[1].step(0.0, {"q": q.copy(), "dq": dq.copy(), "F_b": F_b.copy()}),
                ctrls[2].step(0.0, {"q": list(q), "dq": strided[:, 0], "F_b": F_b})]
        for out in outs[1:]:
            assert all(np.array_equal(out[name], outs[0][name]) for name in out), k
