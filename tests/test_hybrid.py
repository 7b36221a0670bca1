"""Hybrid position/force control on a flexible beam (seed 003): LQR loop, SAC torque loop, conventional PI.

The test's environment is the paper's lumped model (eq. 1): a 1 m aluminium cantilever,
40 mm x 5 mm (E = 70 GPa, rho = 2700 kg/m3; the paper gives no dimensions), pressed at x_c
from its root. Seen as a rotation theta = w(x_c)/x_c about the root it has k(x_c) = 3 EI / x_c,
I(x_c) = m_eff(x_c) x_c^2 with m_eff from the static deflection shape, and d(x_c) for a damping
ratio of 0.1 (our choice: clamp, roller and air, none given in the paper). The robot is a 5 kg
point mass whose tip stays on the beam (rigid, frictionless contact), integrated at 0.5 ms.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

from controllers.hybrid import (
    ConventionalHybrid,
    SACHybrid,
    decoupling_force,
    position_loop,
    reference_model,
    sac_gain_update,
    torque_plant,
)

E, RHO, WIDTH, THICK, LENGTH, ZETA = 70e9, 2700.0, 0.04, 0.005, 1.0, 0.1
EI, RHO_A = E * WIDTH * THICK**3 / 12, RHO * WIDTH * THICK
_S = np.linspace(0.0, LENGTH, 2001)
MASS = 5.0
H = 2e-3  # seed 003: sampling time 2 ms


def beam(x_c: float) -> tuple[float, float, float]:
    """(I, d, k) of eq. (1) at contact distance x_c, kg.m2, N.m.s/rad, N.m/rad."""
    shape = np.where(_S <= x_c, _S**2 * (3 * x_c - _S) / (2 * x_c**3), (3 * _S - x_c) / (2 * x_c))
    I = RHO_A * np.trapezoid(shape**2, _S) * x_c**2
    k = 3 * EI / x_c
    return I, 2 * ZETA * np.sqrt(k * I), k


def plant_accelerations(x_c, th, xc_dot, th_dot, F):
    """Point mass on the beam: returns (x_c'', theta'', f) for a driving force F (world frame)."""
    I, d, k = beam(x_c)
    e, n = np.array([np.cos(th), np.sin(th)]), np.array([-np.sin(th), np.cos(th)])
    xc_dd = F @ e / MASS + x_c * th_dot**2
    th_dd = (F @ n - 2 * MASS * xc_dot * th_dot - (d * th_dot + k * th) / x_c) / (MASS * x_c + I / x_c)
    return xc_dd, th_dd, (I * th_dd + d * th_dot + k * th) / x_c


def simulate(ctrl, *, T=10.0, substeps=4, xc0=0.3):
    xc, th, xcd, thd, f = xc0, 0.0, 0.0, 0.0, 0.0
    rows = []
    for kk in range(int(round(T / H))):
        e, n = np.array([np.cos(th), np.sin(th)]), np.array([-np.sin(th), np.cos(th)])
        x, v = xc * e, xcd * e + xc * thd * n
        out = ctrl.step(kk * H, {"x": np.append(x, 0.0), "v": np.append(v, 0.0), "F_env": np.append(-f * n, 0.0)})
        for _ in range(substeps):
            xcdd, thdd, f = plant_accelerations(xc, th, xcd, thd, out["F"][:2])
            xcd += H / substeps * xcdd
            thd += H / substeps * thdd
            xc += H / substeps * xcd
            th += H / substeps * thd
        rows.append((kk * H, xc, f))
    return np.array(rows)


def test_position_loop_solves_the_riccati_equation_13():
    K, P, A, b = position_loop(m1=1.0)
    X, _, G = control.care(A, b.reshape(2, 1), np.eye(2), np.eye(1))
    np.testing.assert_allclose(P, X, rtol=1e-10)
    # residual of eq. (13), P A + A^T P - P b R^-1 b^T P + Q = 0
    res = P @ A + A.T @ P - P @ np.outer(b, b) @ P + np.eye(2)
    np.testing.assert_allclose(res, 0.0, atol=1e-12)
    # closed form for the unit double integrator with Q = I, R = 1: K = (1, sqrt(3))
    np.testing.assert_allclose(K, [1.0, np.sqrt(3.0)], rtol=1e-12)


def test_reference_model_is_the_closed_position_loop_eq_21():
    K, _, A, b = position_loop()
    ref = reference_model(K, A, b, dt=H)
    Gx = control.ss(A - np.outer(b, K), (b * K[0]).reshape(2, 1), [[1.0, 0.0]], [[0.0]])  # eq. (15)
    np.testing.assert_allclose(np.sort_complex(control.poles(ref)),
                               np.sort_complex(np.exp(control.poles(Gx) * H)), rtol=1e-12)
    assert control.dcgain(ref) == pytest.approx(control.dcgain(Gx), rel=1e-9) == pytest.approx(1.0)


def test_torque_plant_is_almost_strictly_passive_shaped():
    # eq. (16-17): positive feedthrough I/(m2+I), zeros of I s^2 + d s + k in the left half plane
    I, d, k = beam(0.2)
    G = control.ss2tf(torque_plant(I=I, d=d, k=k, m2=0.5))
    assert np.asarray(G.num[0][0])[0] > 0
    assert np.all(np.real(control.zeros(G)) < 0)
    np.testing.assert_allclose(np.sort_complex(control.zeros(G)), np.sort_complex(np.roots([I, d, k])), rtol=1e-8)
    assert control.dcgain(G) == pytest.approx(1.0)  # static torque = u2


def test_decoupling_force_gives_eq_7_and_8():
    x_c, th, xcd, thd = 0.25, 0.01, -0.03, 0.2
    # the contact force is the one the plant would produce: iterate F(f) and f(F) to the fixed point
    u = np.array([0.7, 3.0])
    f = 0.0
    for _ in range(100):
        n = np.array([-np.sin(th), np.cos(th)])
        F = decoupling_force(x_c, th, xcd, thd, u, f, f * n, mass=MASS, m1=1.0, m2=0.5)
        xcdd, thdd, f = plant_accelerations(x_c, th, xcd, thd, F)
    assert xcdd == pytest.approx(u[0] / 1.0, rel=1e-9)
    assert thdd == pytest.approx((u[1] - x_c * f) / 0.5, rel=1e-9)


def test_sac_gains_follow_eq_25_on_a_fixed_input():
    ctrl = SACHybrid()
    ctrl.reset({}, dt=H)
    f_fixed, x = 12.0, np.array([0.2, 0.0])  # torque y_a = 2.4 N.m, constant
    ref = reference_model(ctrl.K, ctrl.A_x, ctrl.b_x, dt=H)
    N = 500
    u_m = 0.2 * 20.0
    _, ym, xm = control.forced_response(ref, T=np.arange(N) * H, U=np.full(N, u_m), return_x=True)
    Gamma = np.diag([150.0, 50.0, 100.0, 10.0])
    k = np.zeros(4)
    u2_expected = []
    for j in range(N):
        out = ctrl.step(j * H, {"x": np.append(x, 0.0), "v": np.zeros(3), "F_env": np.array([0.0, -f_fixed, 0.0])})
        e_y = 0.2 * f_fixed - ym[j]
        omega = np.array([e_y, xm[0, j], xm[1, j], u_m])
        u2_expected.append(k @ omega)  # eq. (24), with the gains before this period's update
        k = k - H * e_y * (Gamma @ omega)  # eq. (25), forward Euler
        assert out["y_m"] == pytest.approx(ym[j], abs=1e-9)
    np.testing.assert_allclose(ctrl.k, k, rtol=1e-9)
    assert ctrl.k[0] < 0 and ctrl.k[3] < 0  # torque above the model: negative error gains grow


@pytest.fixture(scope="module")
def runs():
    out = {}
    for cls in (SACHybrid, ConventionalHybrid):
        ctrl = cls()
        ctrl.reset({}, dt=H)
        out[cls.__name__] = simulate(ctrl)
    return out


def test_sac_reaches_the_desired_position_and_force(runs):
    t, x_c, f = runs["SACHybrid"].T
    # after 10 s (position loop: w_n = 1 rad/s, zeta = 0.87): x_c within 1 mm of 0.2 m, force within 2 %
    assert abs(x_c[-1] - 0.2) < 1e-3
    assert abs(f[-1] - 20.0) < 0.4
    # the force follows the reference model: no overshoot beyond 5 % of 20 N
    assert f.max() < 21.0


def test_conventional_hybrid_overshoots_more_than_sac(runs):
    # seed 003 Fig. 6(b): the conventional controller's force oscillates, SAC's does not.
    f_sac, f_conv = runs["SACHybrid"][:, 2], runs["ConventionalHybrid"][:, 2]
    assert abs(f_conv[-1] - 20.0) < 1.0  # it does converge (PI), but ...
    assert f_conv.max() - 20.0 > 5.0 * max(f_sac.max() - 20.0, 0.1)


def test_rejects_a_bad_gamma():
    with pytest.raises(ValueError, match="Gamma needs 4 diagonal values"):
        SACHybrid().reset({"Gamma": (1.0, 2.0)}, dt=H)
    with pytest.raises(ValueError, match=r"parameter Gamma: .* has 0.0, which is out of range: it must be > 0"):
        SACHybrid().reset({"Gamma": (1.0, 2.0, 0.0, 1.0)}, dt=H)


def test_the_beam_plane_can_lie_anywhere():
    # The same state seen in the paper's x-y plane and in the beam FMU's geometry (beam along +x
    # from a clamp at (0.1, 0, 0.5), robot pressing down, -z) gives the same contact variables
    # and the same force, rotated; out of the plane (world y here) the tool is held.
    xy, xz = SACHybrid(), SACHybrid()
    xy.reset({}, dt=H)
    origin = np.array([0.1, 0.0, 0.5])
    xz.reset({"origin": origin.tolist(), "along": [1.0, 0.0, 0.0], "press": [0.0, 0.0, -1.0]}, dt=H)
    th, xc = 0.01, 0.27
    e, n = np.array([np.cos(th), np.sin(th)]), np.array([-np.sin(th), np.cos(th)])
    x, v, F_env = xc * e, 0.02 * e + 0.1 * n, -15.0 * n
    to_xz = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, -1.0]])  # plane (along, press) -> world (x, y, z)
    for k in range(3):
        a = xy.step(k * H, {"x": np.append(x, 0.0), "v": np.append(v, 0.0), "F_env": np.append(F_env, 0.0)})
        b = xz.step(k * H, {"x": origin + to_xz @ x, "v": to_xz @ v, "F_env": to_xz @ F_env})
    assert b["x_c"] == pytest.approx(xc) and b["f_n"] == pytest.approx(15.0)
    np.testing.assert_allclose(b["F"], to_xz @ a["F"][:2], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(b["k"], a["k"], rtol=1e-12)
    # the outputs for an operational-space layer: F = mass a - F_env, f_hat = -F_env
    np.testing.assert_allclose(a["F"], 5.0 * a["a"] - np.append(F_env, 0.0), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a["f_hat"], -np.append(F_env, 0.0))
    # a tool pushed out of the plane is pulled back
    c = SACHybrid()
    c.reset({}, dt=H)
    c.step(0.0, {"x": [0.27, 0.0, 0.0], "v": [0.0, 0.0, 0.0], "F_env": [0.0, 0.0, 0.0]})
    assert c.step(H, {"x": [0.27, 0.0, 0.01], "v": [0.0, 0.0, 0.0], "F_env": [0.0, 0.0, 0.0]})["a"][2] < 0


def test_rejects_a_plane_that_is_not_orthonormal():
    with pytest.raises(ValueError, match="orthonormal"):
        SACHybrid().reset({"along": [1.0, 0.0, 0.0], "press": [0.5, 0.5, 0.0]}, dt=H)


def test_sigma_leakage_and_pfc_are_the_stated_laws():
    # sigma: one period of k' = -Gamma e omega - sigma k, exactly (forward Euler)
    k0, omega, Gamma = np.array([-1.0, 0.5, 0.2, 0.3]), np.array([0.4, 2.0, 1.0, 4.0]), np.diag([150.0, 50.0, 100.0, 10.0])
    np.testing.assert_allclose(sac_gain_update(k0, 0.4, omega, Gamma, H, sigma=0.5),
                               k0 - H * (0.4 * Gamma @ omega + 0.5 * k0), rtol=1e-14)
    # PFC: u2 solves u2 = k_e e + k_r r with e = y_a - y_m + D_p (u2 - v) (implicit, exact);
    # with D_p = 2 and k_e = -1 the effective gain on e_y is k_e / (1 - k_e D_p) = -1/3
    ctrl = SACHybrid()
    ctrl.reset({"k0": (-1.0, 0.0, 0.0, 0.0), "D_p": 2.0, "tau_p": 1.0}, dt=H)
    y_a = 0.2 * 12.0
    out = ctrl.step(0.0, {"x": [0.2, 0.0, 0.0], "v": [0.0, 0.0, 0.0], "F_env": [0.0, -12.0, 0.0]})
    u2 = ((out["a"][1] * 0.5 / 0.2) + y_a)  # eq. 8 inverted: theta'' = (u2 - y_a) / m2, a_n = x_c theta''
    assert out["y_m"] == 0.0
    assert u2 == pytest.approx(-1.0 / 3.0 * y_a, rel=1e-9)
    e = y_a + 2.0 * u2  # v = 0 at the first period
    np.testing.assert_allclose(ctrl.k, [-1.0, 0.0, 0.0, 0.0] - H * e * Gamma @ np.array([e, 0.0, 0.0, 4.0]), rtol=1e-12)
    with pytest.raises(ValueError, match="must be >= 0"):
        SACHybrid().reset({"D_p": -1.0}, dt=H)
    with pytest.raises(ValueError, match="must be < 1"):
        SACHybrid().reset({"k0": (1.0, 0.0, 0.0, 0.0), "D_p": 2.0}, dt=H)


def test_one_period_late_force_feedback_bounds_k_e():
    # docs/seed003_hybrid.md, why the paper's law diverges when sampled: the force
    # sampled at t_k sets the acceleration held over [t_k, t_k + h] (eq. 8's decoupling plus
    # u2 = k_e y_a), while eq. 17 feeds the acceleration straight through to the torque,
    # y_a = I theta'' + d theta' + k theta. With state (theta, theta', theta''_held) the fast
    # eigenvalue is close to -I (1 - k_e) / m2, so the loop is unstable once k_e < 1 - m2 / I,
    # whatever h. Checked with the beam FMU's own lumped I, d, k at x_c = 0.2 m (-8.77 for
    # m2 = 0.5) at h = 2 ms and 0.2 ms: stable at 0.95 of the bound, unstable at 1.05.
    from fmu_helpers import open_fmu

    beam_fmu = open_fmu("beam", "beam")
    beam_fmu.set_value("p[1]", 0.2)
    I, d, k = (beam_fmu.get_value(n) for n in ("I_eq", "d_eq", "k_eq"))
    beam_fmu.close()
    m2 = 0.5
    bound = 1.0 - m2 / I
    assert bound == pytest.approx(-8.77, abs=0.05)

    def spectral_radius(k_e, h):
        A = np.array([[1.0, h, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
        A = A + np.outer([h * h / 2, h, 1.0], (k_e - 1.0) / m2 * np.array([k, d, I]))
        return np.abs(np.linalg.eigvals(A)).max()

    for h in (2e-3, 2e-4):
        assert spectral_radius(0.95 * bound, h) < 1.0 < spectral_radius(1.05 * bound, h)
