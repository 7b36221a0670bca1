"""Tests of controllers.aob: the AOB-1 design equations and the controller.

Seed 000 design as read in docs/controllers_aob.md: h = 2 ms, Td = 3h, Ks = 100
N/m, tau = 0.075 s (5 tau = 0.375 s), K2 = 80 1/s (eq. 11, K2 = 2/tau_p with
tau_c = 3 tau_p), Q = diag(1e-9, 1e-12, ..., 1e-12, 1e-3), R = 85 (eq. 59; the
last entry, OCR `1075`, read as 10^-3 because eq. 60's printed gain ratios say
so, see test_printed_gain_ratios_pin_K2_and_Qp).

Until the plant FMUs land, the plant is the test's own: a unit-mass axis
x'' = u(t - Td) - K2 x' (eq. 14: the inner velocity loop K2 acts without
delay) or x'' = a(t - Td) with a = u - K2 v computed by the controller
(eq. 12: the damping is delayed too), pressed on a spring f = Ks x. Between
samples the input is held (zero-order hold), so one matrix exponential per
step integrates it exactly; the deadtime of 3 samples is a 3-sample FIFO on
the command. That is exactly the discrete model the AOB is designed on (for
eq. 14), so a matched plant must give the reference model's response.
"""

from __future__ import annotations

from pathlib import Path

import control
import numpy as np
import pytest
from scipy.linalg import expm

from controllers.aob import (
    AOB,
    StiffnessRLS,
    adapt_feedback_gain,
    deadtime_discretization,
    design_axis,
    force_axis_model,
    kalman_gain_table,
    position_axis_model,
    reference_poles,
    riccati_step,
    state_feedback_gain,
)

H = 0.002
SEED000 = dict(Ks=100.0, K2=80.0, tau=0.075, Td=3 * H, Q11=1e-9, Qii=1e-12, Qp=1e-3, R=85.0)


def zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = A * h, B.reshape(n, 1) * h
    E = expm(M)
    return E[:n, :n], E[:n, n]


def simulate_axis(params: dict, *, Ks_true: float, T: float, h: float = H, delay: int = 3,
                  delayed_damping: bool = False, x_wall: float = 0.0,
                  Ks_of_t=None) -> tuple[np.ndarray, list[dict]]:
    """Closed loop of one AOB axis on the test plant; returns forces and outputs."""
    ctrl = AOB()
    ctrl.reset(params, dt=h)
    K2 = float(params["K2"])
    A = np.array([[0.0, 1.0], [0.0, 0.0 if delayed_damping else -K2]])
    Phi, Gam = zoh(A, np.array([0.0, 1.0]), h)
    s = np.array([x_wall, 0.0])
    fifo = [0.0] * delay
    forces, outs = [], []
    for k in range(int(round(T / h))):
        Ks = Ks_true if Ks_of_t is None else Ks_of_t(k * h)
        f = Ks * max(s[0] - x_wall, 0.0)
        out = ctrl.step(k * h, {"f": f, "v": s[1], "x": s[0]})
        forces.append(f)
        outs.append(out)
        fifo.append(out["a"] if delayed_damping else out["u"])
        s = Phi @ s + Gam * fifo.pop(0)
    return np.array(forces), outs


def overshoot_and_settling(y: np.ndarray, target: float, h: float, band: float = 0.05) -> tuple[float, float]:
    out = np.nonzero(np.abs(y - target) > band * abs(target))[0]
    return (y.max() - target) / target, (out.max() + 1) * h


# --- discretisation (seed 000 eq. 17-27) ---------------------------------------------------


def test_K2_zero_discretisation_equals_double_integrator_c2d():
    A, B = position_axis_model()
    sys = control.ss(A, B, [[1.0, 0.0]], [[0.0]])
    full = control.c2d(sys, H, "zoh")
    # integer deadtime: Gamma_1 is the whole ZOH integral, Gamma_0 = 0
    Phi_r, Gamma_r, C_r = deadtime_discretization(A, B, h=H, Td=3 * H)
    np.testing.assert_allclose(Phi_r[:2, :2], full.A, rtol=0, atol=1e-15)
    np.testing.assert_allclose(Phi_r[:2, 2], full.B.ravel(), rtol=1e-12)
    np.testing.assert_array_equal(Phi_r[:2, 3], 0.0)
    np.testing.assert_array_equal(Gamma_r, [0, 0, 0, 0, 1])
    np.testing.assert_array_equal(Phi_r[2:, 2:], np.diag([1.0, 1.0], 1))
    np.testing.assert_array_equal(C_r, [1, 0, 0, 0, 0])
    # fractional deadtime Td = 2.4 h: d = 3, tau' = 0.4 h; Gamma_0 = c2d over h - tau',
    # Gamma_1 = Phi(h - tau') c2d over tau' (eq. 25-26), and they add up to the full ZOH
    tau_p = 0.4 * H
    Phi_r, Gamma_r, _ = deadtime_discretization(A, B, h=H, Td=2 * H + tau_p)
    part0 = control.c2d(sys, H - tau_p, "zoh")
    part1 = control.c2d(sys, tau_p, "zoh")
    np.testing.assert_allclose(Phi_r[:2, 3], part0.B.ravel(), rtol=1e-12)
    np.testing.assert_allclose(Phi_r[:2, 2], (part0.A @ part1.B).ravel(), rtol=1e-12)
    np.testing.assert_allclose(Phi_r[:2, 2] + Phi_r[:2, 3], full.B.ravel(), rtol=1e-12)


def test_force_discretisation_matches_closed_form_of_eq_27():
    Ks, K2 = 100.0, 80.0
    A, B = force_axis_model(Ks, K2)
    Phi_r, _, _ = deadtime_discretization(A, B, h=H, Td=3 * H)
    e = np.exp(-K2 * H)
    phi = np.array([[1.0, (1 - e) / K2], [0.0, e]])  # eq. (27)
    gamma = Ks * np.array([H / K2 - (1 - e) / K2**2, (1 - e) / K2])  # integral of phi B
    np.testing.assert_allclose(Phi_r[:2, :2], phi, rtol=1e-12)
    np.testing.assert_allclose(Phi_r[:2, 2], gamma, rtol=1e-9)


def test_deadtime_of_one_sample_puts_gamma0_on_the_input():
    A, B = position_axis_model()
    Phi_r, Gamma_r, _ = deadtime_discretization(A, B, h=H, Td=0.5 * H)
    part0 = control.c2d(control.ss(A, B, [[1, 0]], [[0]]), 0.5 * H, "zoh")
    assert Phi_r.shape == (3, 3)
    np.testing.assert_allclose(Gamma_r[:2], part0.B.ravel(), rtol=1e-12)
    assert Gamma_r[2] == 1.0


def test_bad_design_values_are_named():
    with pytest.raises(ValueError, match="Td must be > 0"):
        deadtime_discretization(*position_axis_model(), h=H, Td=0.0)
    with pytest.raises(ValueError, match="Ks must be > 0"):
        force_axis_model(0.0, 80.0)


# --- pole placement (eq. 39-43) ---------------------------------------------------------------


@pytest.mark.parametrize("K2", [0.0, 40.0, 80.0])
def test_ackermann_places_the_requested_poles(K2):
    A, B = force_axis_model(100.0, K2)
    Phi_r, Gamma_r, _ = deadtime_discretization(A, B, h=H, Td=3 * H)
    poles = reference_poles(tau=0.075, h=H, n_dead=3)
    np.testing.assert_allclose(poles, [np.exp(-H / 0.075)] * 2 + [0.0] * 3)
    L = state_feedback_gain(Phi_r, Gamma_r, poles)
    Acl = Phi_r - np.outer(Gamma_r, L)
    # the characteristic polynomial is well conditioned: compare it tightly (eq. 41) ...
    np.testing.assert_allclose(np.poly(Acl), np.poly(poles), atol=1e-10)
    # ... the eigenvalues of a triple root at 0 move by eps^(1/3) ~ 1e-5: compare loosely
    eig = np.sort_complex(np.linalg.eigvals(Acl))
    np.testing.assert_allclose(eig, np.sort_complex(poles.astype(complex)), atol=1e-4)


def test_stiffness_adaptation_keeps_the_poles_of_a_fresh_ackermann():
    """Eq. (61) and (65): rescaled L_r and Phi_r give the poles a new acker would."""
    base = design_axis(**SEED000, h=H)
    poles = reference_poles(tau=0.075, h=H, n_dead=3)
    for Ks_new in (300.0, 3000.0, 6000.0):
        L_new = adapt_feedback_gain(base.L_r, Ks=100.0, Ks_new=Ks_new)
        Phi_new = base.Phi_r.copy()
        Phi_new[:2, 2:4] *= Ks_new / 100.0  # Gamma_1, Gamma_0 (eq. 61)
        fresh = design_axis(**dict(SEED000, Ks=Ks_new), h=H)
        np.testing.assert_allclose(Phi_new, fresh.Phi_r, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(L_new, fresh.L_r, rtol=1e-9)  # same as a fresh acker
        np.testing.assert_array_equal(L_new[2:], base.L_r[2:])  # deadtime gains unchanged
        np.testing.assert_allclose(np.poly(Phi_new - np.outer(base.Gamma_r, L_new)), np.poly(poles), atol=1e-10)


# --- Kalman filter (eq. 34-38) ----------------------------------------------------------------


def test_riccati_recursion_converges_to_the_library_steady_state():
    d = design_axis(**SEED000, h=H)
    P = d.Q.copy()  # P0 = Q (Section 8.1)
    for _ in range(20000):
        K, P = riccati_step(P, d.Phi_n, d.C_a, d.Q, np.float64(d.R))
    # after 20 000 steps (40 s) the recursion has converged to ~1e-11 relative
    np.testing.assert_allclose(K, d.K, rtol=1e-8)
    # dlqe's gain is the predictor gain Phi_n K, not the filter gain K of eq. (34)
    L, P1, _ = control.dlqe(d.Phi_n, np.eye(6), d.C_a.reshape(1, -1), d.Q, [[d.R]])
    np.testing.assert_allclose(np.asarray(L).ravel(), d.Phi_n @ d.K, rtol=1e-10)
    # the recursion's a-priori covariance Phi P Phi^T + Q is the library's P1
    np.testing.assert_allclose(d.Phi_n @ P @ d.Phi_n.T + d.Q, P1, rtol=1e-6, atol=1e-14)


def test_riccati_step_works_on_a_stack_of_axes():
    d1 = design_axis(**SEED000, h=H)
    d2 = design_axis(**dict(SEED000, Ks=300.0, R=10.0), h=H)
    Phi = np.stack([d1.Phi_n, d2.Phi_n])
    Q = np.stack([d1.Q, d2.Q])
    K, P = riccati_step(Q.copy(), Phi, d1.C_a, Q, np.array([d1.R, d2.R]))
    K2, P2 = riccati_step(d2.Q.copy(), d2.Phi_n, d2.C_a, d2.Q, np.float64(d2.R))
    np.testing.assert_allclose(K[1], K2, rtol=1e-14)
    np.testing.assert_allclose(P[1], P2, rtol=1e-14)


def test_the_compiled_one_axis_recursion_is_riccati_step_to_rounding_and_settles():
    # an adapted axis runs the recursion in C (controllers/_aob_riccati.c): every K_k and P_k within
    # a few ulp of numpy's riccati_step (sums in another order; condition of the products ~1, so
    # 1e-13 of each one's largest entry is ~500 ulp of room), and it settles to dlqe's steady gain
    from controllers.aob import _riccati_step_c

    step = _riccati_step_c()
    d = design_axis(**dict(SEED000, Ks=6000.0), h=H)
    P_ref, P, K = d.Q.copy(), d.Q.copy(), np.zeros(len(d.C_a))
    C, Q = np.ascontiguousarray(d.C_a), np.ascontiguousarray(d.Q)
    Phi = np.ascontiguousarray(d.Phi_n)
    for k in range(20000):
        K_ref, P_ref = riccati_step(P_ref, d.Phi_n, d.C_a, d.Q, np.float64(d.R))
        settled = step(len(C), P.ctypes.data, Phi.ctypes.data, C.ctypes.data, Q.ctypes.data, d.R, K.ctypes.data)
        if k % 97 == 0 or settled:
            assert np.max(np.abs(K - K_ref)) <= 1e-13 * np.max(np.abs(K_ref)), k
            assert np.max(np.abs(P - P_ref)) <= 1e-13 * np.max(np.abs(P_ref)), k
        if settled == 1:
            break
    assert settled == 1 and k > 100
    np.testing.assert_allclose(K, d.K, rtol=1e-8)
    assert step(99, P.ctypes.data, Phi.ctypes.data, C.ctypes.data, Q.ctypes.data, d.R, K.ctypes.data) == -1


def test_the_tabulated_recursion_is_the_step_by_step_one_and_ends_at_the_library_steady_gain():
    # the AOB tabulates K_k in reset (its fast step looks them up): the same K_k as riccati_step run
    # step by step, for a stack of axes, and its last gain is python-control's steady filter gain
    d1 = design_axis(**SEED000, h=H)
    d2 = design_axis(**dict(SEED000, Ks=300.0, R=10.0), h=H)
    Phi, Q, R = np.stack([d1.Phi_n, d2.Phi_n]), np.stack([d1.Q, d2.Q]), np.array([d1.R, d2.R])
    table, P_last, settled = kalman_gain_table.__wrapped__(Phi, d1.C_a, Q, R, max_steps=20000)
    assert settled and 100 < len(table) < 20000  # P_k repeats P_k-1 to the last bit, after a while
    P = Q.copy()
    for k in range(len(table)):
        K, P = riccati_step(P, Phi, d1.C_a, Q, R)
        assert np.array_equal(K, table[k]), k
    assert np.array_equal(P, P_last)
    # the fixed point is the steady state of eq. (34)-(36), which dlqe computes (design_axis's K)
    np.testing.assert_allclose(table[-1], np.stack([d1.K, d2.K]), rtol=1e-8)
    # not settled within max_steps: the P to go on from
    short, P_short, settled = kalman_gain_table.__wrapped__(Phi, d1.C_a, Q, R, max_steps=50)
    assert not settled and np.array_equal(short, table[:50])


#: eq. (60) as printed (OCR "K x 10^3 ~ [109 11 09 09 09 09]"), read as 1.09, 1.1, 0.9, ... x 1e-3
EQ60_PRINTED = np.array([1.09, 1.1, 0.9, 0.9, 0.9, 0.9]) * 1e-3


@pytest.mark.parametrize("K2", [40.0, 80.0])
@pytest.mark.parametrize("Qp", [1e-5, 1e-3])
def test_steady_kalman_gains_have_the_structure_of_eq_60(K2, Qp):
    """The structure eq. (59) implies, for either reading of the last Q entry."""
    d = design_axis(**dict(SEED000, K2=K2, Qp=Qp), h=H)
    K = d.K
    # Qii = 1e-12 leaves the delayed inputs no uncertainty of their own: all of it comes from p,
    # so the three deadtime states and p share one gain (eq. 60 prints 0.9 four times)
    np.testing.assert_allclose(K[2:], K[-1], rtol=1e-6)
    # a slowly varying input error dp drives the force rate to Ks dp / K2 (x2' = -K2 x2 + Ks u),
    # so the force-rate gain is Ks / K2 times the input gain, up to how fast the filter is against
    # the plant pole K2: found 0.01 % (K2 = 80, Qp = 1e-5) to 0.12 % (K2 = 40, Qp = 1e-3)
    np.testing.assert_allclose(K[1] / K[2], 100.0 / K2, rtol=5e-3)
    # the common gain is sqrt(Qp / R) (scalar random walk seen through the plant), to 1 %
    assert K[2] == pytest.approx(np.sqrt(Qp / 85.0), rel=1e-2)


def test_printed_gain_ratios_pin_K2_and_Qp():
    """Eq. (60)'s printed ratios against the two readings of each ambiguous number.

    K_2 / K_3 = 1.1 / 0.9 = 1.22 is Ks / K2 whatever Q is: K2 = 80 1/s (eq. 11) gives 1.25,
    2 % off; K2 = 40 gives 2.5. K_1 / K_3 = 1.09 / 0.9 = 1.21 depends on Qp / R only (Q11 small):
    Qp = 1e-3 gives 1.207 (0.3 % off), Qp = 1e-5 (the literal OCR digit) gives 3.82. A check of
    the readings against the paper's own stated consequence of eq. (59); nothing is adjusted.
    The overall scale is not matched by any reading: Qp = 1e-3 gives every gain 3.8 x the
    printed one (3.79 .. 3.89), Qp = 1e-5 gives 1.2 x for K_1 and 0.38 x for the rest.
    """
    adopted = design_axis(**SEED000, h=H).K
    assert abs(adopted[1] / adopted[2] / (EQ60_PRINTED[1] / EQ60_PRINTED[2]) - 1) < 0.03
    assert abs(adopted[0] / adopted[2] / (EQ60_PRINTED[0] / EQ60_PRINTED[2]) - 1) < 0.01
    np.testing.assert_allclose(adopted / EQ60_PRINTED, 3.8, rtol=0.03)
    literal = design_axis(**dict(SEED000, Qp=1e-5), h=H).K
    assert literal[0] / literal[2] > 3.0 * EQ60_PRINTED[0] / EQ60_PRINTED[2]
    other_K2 = design_axis(**dict(SEED000, K2=40.0), h=H).K
    assert other_K2[1] / other_K2[2] > 2.0 * EQ60_PRINTED[1] / EQ60_PRINTED[2]


# --- the controller ---------------------------------------------------------------------------


def test_ports_follow_the_parameters():
    c = AOB()
    c.reset(dict(SEED000, axes=3, adapt=True, f_d_input=True), dt=H)
    assert [(p.name, p.size, p.unit) for p in c.inputs] == [
        ("f", 3, "N"), ("v", 3, "m/s"), ("x", 3, "m"), ("f_d", 3, "N")]
    assert [(p.name, p.unit) for p in c.outputs] == [
        ("a", "m/s2"), ("u", "m/s2"), ("F", "N"), ("f_hat", "N"), ("p_hat", "m/s2"), ("Ks_hat", "N/m")]
    p = dict(SEED000, mode="position", K2=0.0)
    del p["Ks"]
    c.reset(p, dt=H)
    assert [(q.name, q.unit) for q in c.inputs] == [("x", "m")]
    c.reset(dict(SEED000, K2=0.0), dt=H)
    assert [(q.name, q.unit) for q in c.inputs] == [("f", "N"), ("x", "m")]
    with pytest.raises(ValueError, match="Ks has no meaning in position mode"):
        c.reset(dict(SEED000, mode="position", K2=0.0), dt=H)
    with pytest.raises(ValueError, match="K2 must be a scalar or a list of 3"):
        c.reset(dict(SEED000, axes=3, K2=[1.0, 2.0]), dt=H)


@pytest.mark.parametrize("kalman", ["online", "steady"])
def test_matched_force_step_is_critically_damped_and_settles_in_5_tau(kalman):
    """Fig. 2 loop with r = L_r1 f_d on the matched plant (eq. 14)."""
    f_d = 2.0
    y, _ = simulate_axis(dict(SEED000, f_d=f_d, kalman=kalman), Ks_true=100.0, T=1.0)
    os_, ts = overshoot_and_settling(y, f_d, H)
    assert os_ < 0.01
    # 5 % settling of a critically damped pair is 4.74 tau, plus Td: 0.362 s vs 5 tau = 0.375 s
    assert abs(ts - 0.375) < 0.1 * 0.375
    assert abs(y[-1] - f_d) < 1e-3 * f_d


def test_force_step_with_delayed_damping_is_still_critically_damped():
    """The controller applies K2 v itself (output a), so the damping is delayed too (eq. 12)."""
    y, outs = simulate_axis(dict(SEED000, f_d=2.0, kalman="steady"), Ks_true=100.0, T=1.5,
                            delayed_damping=True)
    os_, ts = overshoot_and_settling(y, 2.0, H)
    assert os_ < 0.01
    assert abs(ts - 0.375) < 0.1 * 0.375
    # the mismatch between eq. (12) and (13) goes to the active state p, not to the force
    assert abs(y[-1] - 2.0) < 1e-2


def test_three_axes_step_like_three_single_axes():
    f_d = np.array([1.0, 2.0, -0.5])
    params = dict(SEED000, axes=3, Ks=[100.0, 300.0, 100.0], K2=[80.0, 80.0, 40.0], f_d=list(f_d))
    many = AOB()
    many.reset(params, dt=H)
    singles = []
    for i in range(3):
        c = AOB()
        c.reset(dict(SEED000, Ks=params["Ks"][i], K2=params["K2"][i], f_d=f_d[i]), dt=H)
        singles.append(c)
    rng = np.random.default_rng(0)
    for k in range(200):
        f, v = rng.normal(size=3), rng.normal(size=3)
        out = many.step(k * H, {"f": f, "v": v})
        for i, c in enumerate(singles):
            o = c.step(k * H, {"f": f[i], "v": v[i]})
            assert o["a"] == pytest.approx(out["a"][i], rel=1e-12, abs=1e-12)
            assert o["p_hat"] == pytest.approx(out["p_hat"][i], rel=1e-12, abs=1e-12)


def test_position_mode_runs_seed_001_null_space_design():
    """Seed 001 Table I null-space row: 1/s^2 plant (eq. 44-46), h = 0.7 ms, Td = 5h."""
    h = 0.0007
    p = dict(mode="position", K2=0.0, tau=0.0035, Td=5 * h, Q11=0.7, Qii=1e-12, Qp=3500.0, R=100.0,
             f_d=0.01, kalman="steady")
    c = AOB()
    c.reset(p, dt=h)
    Phi, Gam = zoh(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([0.0, 1.0]), h)
    s, fifo, xs = np.zeros(2), [0.0] * 5, []
    for k in range(200):
        xs.append(s[0])
        fifo.append(c.step(k * h, {"x": s[0]})["a"])
        s = Phi @ s + Gam * fifo.pop(0)
    os_, ts = overshoot_and_settling(np.array(xs), 0.01, h)
    assert os_ < 0.01
    # 4.74 tau + Td = 20.1 ms, within 10 % of 5 tau + Td
    assert abs(ts - (5 * 0.0035 + 5 * h)) < 0.1 * (5 * 0.0035 + 5 * h)


# --- stiffness estimation and adaptation ------------------------------------------------------


def test_rls_converges_to_the_stiffness_of_a_simulated_spring():
    rng = np.random.default_rng(1)
    Ks = np.array([300.0, 3000.0, 6000.0])
    x_wall = np.array([0.1, -0.05, 0.0])
    rls = StiffnessRLS(3, forgetting=0.995, Ks0=100.0)
    for k in range(2000):
        x = x_wall + 0.002 + 0.001 * np.sin(2 * np.pi * 1.0 * k * H + np.arange(3))
        f = Ks * (x - x_wall) + rng.normal(scale=0.05, size=3)  # 0.05 N sensor noise
        est = rls.update(f, x, np.ones(3, dtype=bool))
    # noise sigma_n = 0.05 N, motion rms 1 mm / sqrt(2), forgetting 0.995 keeps about
    # (1 + lambda) / (1 - lambda) = 399 samples: sigma_Ks = 0.05 / (7.1e-4 sqrt(399)) = 3.5 N/m;
    # allow 4 sigma
    np.testing.assert_allclose(est, Ks, rtol=0, atol=15.0)
    # samples flagged out of contact leave the estimate alone
    frozen = rls.update(np.zeros(3), x_wall, np.zeros(3, dtype=bool)).copy()
    np.testing.assert_array_equal(frozen, est)


def test_adaptation_keeps_a_stiff_contact_stable_that_the_nominal_design_loses():
    """Ks = 6000 N/m (desk, Table 1) is beyond the nominal design's margin (docs)."""
    f_d = 5.0
    params = dict(SEED000, f_d=f_d, kalman="steady")
    # the fixed design bounces off the (one-sided) spring and does not come back within 1 s
    y_fixed, _ = simulate_axis(params, Ks_true=6000.0, T=1.0, x_wall=0.1)
    assert np.max(y_fixed) > 10 * f_d
    assert np.max(np.abs(y_fixed[-250:] - f_d)) >= 0.5 * f_d
    # adapted: the RLS estimate from (f, x) rescales L_r and Phi_r (eq. 61, 65); the force then
    # converges at the rate of the p estimate (its Kalman gain is 3.4e-3 per step)
    y, outs = simulate_axis(dict(params, adapt=True, kalman="online"), Ks_true=6000.0, T=4.0, x_wall=0.1)
    assert abs(outs[-1]["Ks_hat"] - 6000.0) < 0.1 * 6000.0
    assert np.max(np.abs(y[-250:] - f_d)) < 0.02 * f_d


def test_shipped_scenario_runs_the_matched_force_step_on_real_fmus(tmp_path):
    """scenarios/aob_margins.yaml through the orchestrator: mass1d (M = 1 kg) on the contact FMU.

    Here the surface's reaction acts on the mass at once while the compensation F = a + f_hat
    reaches it after Td, and the damping K2 v is delayed too (eq. 12): close to, not exactly,
    the design model, so the same 1 % / 10 % bounds as the exact test apply.
    """
    from cosim import trace
    from cosim.runner import run
    from cosim.scenario import load_scenario

    scenario = load_scenario(str(Path(__file__).resolve().parents[1] / "scenarios" / "aob_margins.yaml"))
    out = tmp_path / "aob.mcap"
    run(scenario, out=str(out))
    f = np.array([m[2]["f_n"][0] for m in trace.read_trace(out, topics=["/plants/env"])])
    os_, ts = overshoot_and_settling(f, 1.0, H)
    assert os_ < 0.01
    assert abs(ts - 0.375) < 0.1 * 0.375


# --- feedback linearisation (seed 001 eq. 3-12) ------------------------------------------------


@pytest.mark.parametrize("n_joints", [3, 5])
def test_linearizing_force_makes_each_task_axis_a_unit_mass(n_joints):
    """tau = J^T F_c on M q'' + v + g = tau + J^T F_e gives X'' = J q'' + J'q' = f_star (eq. 11)."""
    from controllers.feedback_linearization import (
        dynamically_consistent_pinv,
        linearizing_force,
        operational_space_terms,
    )

    rng = np.random.default_rng(3)
    a = rng.normal(size=(n_joints, n_joints))
    M = a @ a.T + n_joints * np.eye(n_joints)  # symmetric positive definite
    J = rng.normal(size=(3, n_joints))
    Jdot_qdot, v, g = rng.normal(size=3), rng.normal(size=n_joints), rng.normal(size=n_joints)
    F_e = rng.normal(size=3)
    f_star = np.array([0.3, -1.2, 2.0])
    Lambda, V_x, g_x, J_pinv = operational_space_terms(M, J, Jdot_qdot, v, g)
    np.testing.assert_allclose(J @ J_pinv, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(np.linalg.inv(Lambda), J @ np.linalg.solve(M, J.T), rtol=1e-10)
    if n_joints == 3:
        np.testing.assert_allclose(dynamically_consistent_pinv(J, M), np.linalg.inv(J), rtol=1e-10)
    F_c = linearizing_force(Lambda, V_x, g_x, f_star, F_e_hat=F_e)  # a perfect estimate of F_e
    qdd = np.linalg.solve(M, J.T @ F_c - v - g + J.T @ F_e)
    np.testing.assert_allclose(J @ qdd + Jdot_qdot, f_star, rtol=1e-9, atol=1e-12)
