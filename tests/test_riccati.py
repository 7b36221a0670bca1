"""The controllers' Riccati designs are checked in their equations (controllers/riccati.py).

A solver that returns a wrong answer without an error is refused with one message that names
the design and its parameters. Before, seed 000's AOB filter ran on such a gain, and cosim
printed only a numpy warning from inside scipy.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from controllers import riccati
from controllers.aob import design_axis, steady_kalman_gain
from cosim.cli import main
from cosim.controller import DesignError

# seed 000's AOB force axis as scenarios/aob_margins.yaml designs it, but for the parameter varied
AOB = dict(Ks=100.0, K2=80.0, tau=0.075, h=0.002, Td=0.006, Q11=1e-9, Qii=1e-12, Qp=1e-3, R=85.0)


def _kalman_fixed_point(Phi, C, Q, R, P, steps):
    """The a-priori covariance P = Phi P Phi^T - Phi P C^T (C P C^T + R)^-1 C P Phi^T + Q, iterated
    from P: a computation independent of the solvers (the recursion of seed 000, eq. 35-36)."""
    C = C.reshape(1, -1)
    for _ in range(steps):
        PC = P @ C.T
        P = Phi @ (P - PC @ PC.T / ((C @ PC).item() + R)) @ Phi.T + Q
        P = 0.5 * (P + P.T)
    return P


def test_the_double_integrator_lqr_gain_is_the_closed_form_one():
    # m x'' = u, Q = I, R = r: the 2 x 2 equation by hand gives S_12 = m sqrt(r),
    # S_22 = m sqrt(r (2 m sqrt(r) + 1)), so K = B^T S / r = (1 / sqrt(r), sqrt(2 m / sqrt(r) + 1 / r))
    m, r = 2.0, 0.5
    K, S = riccati.lqr([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0 / m]], np.eye(2), [[r]],
                       what="test", named={"m": m}, fix="-")
    k1 = 1.0 / math.sqrt(r)
    k2 = math.sqrt(2.0 * m * k1 + 1.0 / r)
    assert K.ravel() == pytest.approx([k1, k2], rel=1e-12)


@pytest.mark.parametrize("residual", [riccati.care_residual, riccati.dare_residual])
def test_a_residual_is_rounding_for_the_solution_and_large_for_a_perturbed_one(residual):
    import control

    rng = np.random.default_rng(3)
    A = rng.normal(size=(4, 4)) * (0.3 if residual is riccati.dare_residual else 1.0)
    B = rng.normal(size=(4, 2))
    Q, R = np.diag(rng.uniform(0.5, 2.0, 4)), np.diag(rng.uniform(0.5, 2.0, 2))
    _, S, _ = (control.lqr if residual is riccati.care_residual else control.dlqr)(A, B, Q, R)
    assert residual(A, B, Q, R, S) < 1e-12
    assert residual(A, B, Q, R, S * (1 + 1e-6)) > 1e-8
    assert residual(A, B, Q, R, S * np.nan) == math.inf


def test_the_steady_kalman_gain_of_a_good_design_is_the_recursions_fixed_point():
    d = design_axis.__wrapped__(**AOB)
    P = _kalman_fixed_point(d.Phi_n, d.C_a, d.Q, d.R, d.Q.copy(), 20000)
    K = (P @ d.C_a) / (d.C_a @ P @ d.C_a + d.R)
    assert d.K == pytest.approx(K, rel=1e-9)


@pytest.mark.parametrize("change", [{"Q11": 1e10}, {"Td": 1e-150}])
def test_a_kalman_gain_the_solver_got_wrong_is_refused_naming_the_parameters(change):
    import control

    params = {**AOB, **change}
    from controllers.aob import aob_noise_matrix, augment, deadtime_discretization, force_axis_model

    Phi_r, Gamma_r, C_r = deadtime_discretization(*force_axis_model(params["Ks"], params["K2"]),
                                                  h=params["h"], Td=params["Td"])
    Phi_n, _, C_a = augment(Phi_r, Gamma_r, C_r)
    Q = aob_noise_matrix(Q11=params["Q11"], Qii=params["Qii"], Qp=params["Qp"], n=Phi_n.shape[0])
    with np.errstate(all="ignore"):
        _, P_solver, _ = control.dlqe(Phi_n, np.eye(len(C_a)), C_a.reshape(1, -1), Q, [[params["R"]]])
    P = _kalman_fixed_point(Phi_n, C_a, Q, params["R"], np.asarray(P_solver), 200000)
    K_true = (P @ C_a) / (C_a @ P @ C_a + params["R"])
    K_solver = (np.asarray(P_solver) @ C_a) / (C_a @ np.asarray(P_solver) @ C_a + params["R"])
    assert np.max(np.abs(K_solver - K_true)) > 0.1 * np.max(np.abs(K_true))   # the solver's answer is wrong
    with pytest.raises(DesignError) as info:
        design_axis.__wrapped__(**params)
    text = str(info.value)
    assert "the steady Kalman gain (eq. 34-36) was not solved" in text and "residual" in text
    name = next(iter(change))
    assert f"{name} = {change[name]:g}" in text
    with pytest.raises(DesignError):
        steady_kalman_gain(Phi_n, C_a, Q, params["R"])


def test_a_solver_failure_is_one_design_error():
    with pytest.raises(DesignError) as info:
        riccati.lqr([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1e100]], np.eye(2), [[1.0]],
                    what="the position loop", named={"m1": 1e-100}, fix="bring them nearer")
    assert "the position loop has no solution for m1 = 1e-100: the solver said" in str(info.value)
    assert info.value.fix == "bring them nearer"


@pytest.mark.parametrize("scenario, setting, name", [
    ("scenarios/aob_margins.yaml", "controllers.aob.parameters.Q11=1e10", "Q11 = 1e+10"),
    ("scenarios/aob_margins.yaml", "controllers.aob.parameters.Td=1e-150", "Td = 1e-150"),
    # f_d is a list there, which the check's guesses used to offer as the cause
    ("scenarios/seed000_puma_approach.yaml", "controllers.aob.parameters.Q11=1e150", "Q11 = 1e+150"),
    ("scenarios/seed003_sac.yaml", "controllers.hyb.parameters.m1=1e-100", "m1 = 1e-100"),
    ("scenarios/seed003_conventional.yaml", "controllers.hyb.parameters.m1=1e300", "m1 = 1e+300"),  # LinAlgWarning
    ("scenarios/seed004_adaptive_0kg.yaml", "controllers.dec.parameters.Pi=1e20", "Pi = 1e+20"),   # exp(-Pi dt) = 0
])
def test_a_scenario_whose_design_fails_is_refused_at_its_controller_without_a_warning(
        scenario, setting, name, capsys):
    with warnings.catch_warnings(record=True) as caught:    # pytest would keep them from stderr
        warnings.simplefilter("always")
        assert main(["check", scenario, "--set", setting]) == 2
    assert [str(w.message) for w in caught] == []
    err = capsys.readouterr().err
    assert name in err and "DesignError" in err
    assert "fix: " in err and "nearer" in err
    assert "Warning" not in err and "is given" not in err and "Traceback" not in err


def test_a_residual_that_overflows_or_meets_a_singular_matrix_is_a_design_error_without_a_warning():
    B, Q = np.eye(2)[:, :1], np.eye(2)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for A, R, S in ((np.eye(2), [[0.0]], np.zeros((2, 2))),           # R + B^T S B singular
                        (1e10 * np.eye(2), [[1.0]], np.full((2, 2), 1e300))):   # A^T S A overflows
            with pytest.raises(DesignError, match="residual of inf"):
                riccati._Design("t", {}, "-").check(riccati.dare_residual, A, B, Q, np.array(R), S)
    assert [str(w.message) for w in caught] == []
