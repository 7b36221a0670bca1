"""The Cartesian admittance's fast step against its straightforward reference (issue 10, seed 002).

`controllers.admittance.CartesianAdmittance.step` and `RefCartesianAdmittance.step`
(tests/reference_controllers.py, the step as it was) are driven with the same random
joint states and base wrenches; `admittance_zoh`, `corrected_stiffness_matrix` and the
`controllers._linalg` kernels they use are compared with the straightforward versions
on random matrices.

Tolerance: zero, every output bit for bit (np.array_equal; -0.0 and 0.0 count as
equal). The issue's 1e-12 x a field's largest magnitude cannot be kept any other way on
seed 002: the joint loop's tau = P (q_d - q) + ... turns one ulp of q_d (2.2e-16 rad at
pi/2) into P ulp = 1.1e-11 N.m with gain set H, 2.5e-12 of max |tau| (4.4 N.m), and
robot.qdd, whose largest value is small on this slow arm, further. A first fast step
that took M_c from pinocchio's centroidal map and mu_1 x_d' from one RNEA without
gravity (equal to the reference to 1e-16 of each quantity) ended seed002_planar3_fig8
with adm.tau 1.4e-11 and robot.qdd 1.8e-8 of their largest values from the reference
trace (fig6: qdd 6e-10): the rounding of x_d = x0 + s moves q_d by an ulp now and then.
So the fast step does the reference's floating-point operations in the same order.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from controllers import _linalg
from controllers.admittance import AdmittanceZOH, CartesianAdmittance, admittance_zoh, corrected_stiffness_matrix
from reference_controllers import RefCartesianAdmittance, ref_admittance_zoh, ref_corrected_stiffness_matrix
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
    # rows (0, 1, 5) of the frame Jacobian (not a slice), gravity along -y
    "planar_xy": ({"model": planar3(), "frame": "ee", "task": "planar_xy", **TABLE_III, "P": GAINS_L,
                   "corrected": True}, Q0_XY),
    "position": ({"model": planar3_spatial(), "frame": "ee", "task": "position", "Md": (5.0, 5.0, 5.0),
                  "Dd": (31.3, 31.3, 31.3), "Kd": (100.0, 100.0, 100.0), "x0": (0.5, 0.1, 0.2)},
                 np.array([0.3, -0.6, 1.2])),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_cartesian_admittance_fast_step_matches_the_reference(case):
    params, q0 = CASES[case]
    dt = 5e-4
    fast, ref = CartesianAdmittance(), RefCartesianAdmittance()
    fast.reset(params, dt=dt)
    ref.reset(params, dt=dt)
    rng = np.random.default_rng(20)
    weight = np.array([0.0, 0.0, 88.3, 0.0, -30.0, 0.0])  # about the arm's own base wrench
    for k in range(200):
        inputs = {"q": q0 + 0.05 * np.sin(0.01 * k + np.arange(3)) + 1e-3 * rng.normal(size=3),
                  "dq": 0.1 * rng.normal(size=3), "F_b": weight + rng.normal(size=6)}
        a = fast.step(k * dt, {name: v.copy() for name, v in inputs.items()})
        b = ref.step(k * dt, inputs)
        assert a.keys() == b.keys()
        for name in a:
            assert np.all(np.isfinite(b[name])), (k, name)
            assert np.array_equal(a[name], b[name]), (
                f"step {k}, {name}: fast and reference differ by {np.max(np.abs(np.subtract(a[name], b[name]))):.3g}")
        assert np.array_equal(fast.s, ref.s) and np.array_equal(fast.q_d, ref.q_d), k


def random_admittance(rng, n):
    Ma = np.diag(rng.uniform(1.0, 6.0, n)) + 0.3 * rng.normal(size=(n, n))  # not symmetric: J_b^-T Lambda_c
    Da = rng.uniform(5.0, 40.0, n)
    K = rng.uniform(10.0, 200.0, n)
    return Ma, Da, K


@pytest.mark.parametrize("n", [1, 3])
def test_admittance_zoh_is_the_straightforward_one_bit_for_bit(n):
    rng = np.random.default_rng(21)
    zoh = AdmittanceZOH(n, 5e-4)
    for _ in range(200):
        Ma, Da, K = random_admittance(rng, n)
        Kfull = np.diag(K) + 0.1 * rng.normal(size=(n, n))  # law (28)'s corrected stiffness is full
        for Kx in (np.diag(K), Kfull):
            expected = ref_admittance_zoh(Ma, np.diag(Da), Kx, 5e-4)
            for got in (admittance_zoh(Ma, np.diag(Da), Kx, 5e-4),
                        zoh.discretise(Ma, Da, K if Kx is not Kfull else Kfull),
                        zoh.discretise(Ma, np.diag(Da), Kx)):
                assert all(np.array_equal(g, e) for g, e in zip(got, expected))


def test_admittance_zoh_takes_scipys_other_branches_as_scipy_does():
    # a long period (the exponential needs squaring) and K = 0 with diagonal Ma, Da (the block
    # is upper triangular): _linalg.expm hands both to scipy.linalg.expm itself
    Ma, Da = np.diag([2.0, 3.0, 4.0]), np.diag([10.0, 1.0, 5.0])
    for K, dt in ((np.diag([100.0, 40.0, 5.0]), 2.0), (np.zeros((3, 3)), 5e-4)):
        got, expected = admittance_zoh(Ma, Da, K, dt), ref_admittance_zoh(Ma, Da, K, dt)
        assert all(np.array_equal(g, e) for g, e in zip(got, expected))


def test_corrected_stiffness_matrix_is_the_straightforward_one_bit_for_bit():
    rng = np.random.default_rng(22)
    Kd, P = np.diag([100.0, 100.0, 10.0]), np.diag([5e3, 5e3, 1e3])
    for _ in range(200):
        J = 0.5 * rng.normal(size=(3, 3))  # a task Jacobian of an arm of about 1 m
        assert np.array_equal(corrected_stiffness_matrix(Kd, P, J), ref_corrected_stiffness_matrix(Kd, P, J))
    with pytest.raises(ValueError, match="not positive definite"):
        corrected_stiffness_matrix(np.diag([1e4, 1e4, 1e4]), P, np.eye(3))


def test_linalg_kernels_are_scipys_and_numpys_bit_for_bit():
    rng = np.random.default_rng(23)
    work = np.empty((5, 9, 9))
    for scale in (1e-3, 0.1, 1.0, 3.0):  # norms that take Pade orders 3 to 13 with no squaring
        a = scale * rng.normal(size=(9, 9)) / 3.0
        assert np.array_equal(_linalg.expm(a, work), scipy.linalg.expm(a)), scale
    for _ in range(100):
        b = rng.normal(size=(3, 3))
        b = b @ b.T + 0.1 * np.eye(3)
        a = np.diag(rng.uniform(1e3, 5e4, 3))
        w, V = _linalg.eigh_generalized(a, b)
        w_s, V_s = scipy.linalg.eigh(a, b)
        assert np.array_equal(w, w_s) and np.array_equal(V, V_s)
        assert np.array_equal(_linalg.eigvalsh(b), np.linalg.eigvalsh(b))
        assert np.array_equal(_linalg.inv(b, out=np.empty((3, 3))), np.linalg.inv(b))
    with pytest.raises(np.linalg.LinAlgError):
        _linalg.eigh_generalized(np.eye(3), -np.eye(3))  # b not positive definite: scipy's own error
