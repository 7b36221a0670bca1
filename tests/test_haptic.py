"""Tests of the `haptic` FMU: a Phantom Premium 1.5 class master held by a human arm."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from cosim.build import build_fmu
from cosim.fmu import FMUInstance
from fmu_helpers import open_fmu, start


def run(dev: FMUInstance, *, h: float, steps: int, F_fb: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Step the device; rows t, p[1..3], x_d[1..3], F_applied[1..3]."""
    for k in range(3):
        dev.set_value(f"F_fb[{k + 1}]", F_fb[k])
    names = [f"p[{k}]" for k in (1, 2, 3)] + [f"x_d[{k}]" for k in (1, 2, 3)] + [f"F_applied[{k}]" for k in (1, 2, 3)]
    out = np.empty((steps + 1, 10))
    for k in range(steps + 1):
        out[k, 0] = k * h
        out[k, 1:] = [dev.get_value(n) for n in names]
        if k < steps:
            dev.do_step(k * h, h)
    return out


def test_haptic_fmu_validates() -> None:
    assert validate_fmu(str(build_fmu("haptic").fmu_path)) == []


def test_free_tip_follows_a_slow_circle() -> None:
    """Zero feedback force, circle r = 5 cm, T = 4 s: the tip lags the intent by the
    arm's impedance only.

    With friction off the model is linear and the tracking error is
    E / X_d = (m s^2 + b_d s) / (m s^2 + (B_h + b_d) s + K_h), m = m_d + m_h, at
    s = j 2 pi / T; its amplitude times r is the expected steady error (0.18 mm with
    the defaults). The run starts on the intent, so the transient is only the
    acceleration step; it decays as exp(-B t / 2m), e^-35 after 2 s. Asserted: the
    last period's error is the predicted amplitude within 2 % (RK4 and sampling),
    and below the stated tolerance of 0.5 mm.
    """
    r, T, h = 0.05, 4.0, 1e-3
    dev = open_fmu("haptic", "master", {"intent": 2, "radius": r, "period": T, "F_c": 0.0})
    out = run(dev, h=h, steps=int(6.0 / h))
    dev.close()
    m = start(dev, "m_d") + start(dev, "m_h")
    b, B, K = start(dev, "b_d"), start(dev, "B_h"), start(dev, "K_h")
    s = 2j * math.pi / T
    e_expected = r * abs((m * s * s + b * s) / (m * s * s + (B + b) * s + K))
    last = out[:, 0] >= 6.0 - T
    err = np.linalg.norm(out[last, 1:4] - out[last, 4:7], axis=1)
    assert err.max() == pytest.approx(e_expected, rel=0.02)
    assert err.max() < 0.5e-3
    # it did move on the circle: the tip spans the diameter in x and y
    assert np.ptp(out[last, 1]) == pytest.approx(2 * r, rel=0.01)
    assert np.ptp(out[last, 2]) == pytest.approx(2 * r, rel=0.01)


def test_force_saturates_at_the_peak_force() -> None:
    """|F_applied| <= F_max = 8.5 N (Phantom Premium 1.5 peak), direction kept."""
    dev = open_fmu("haptic", "master", {"intent": 0})
    for F, expected in [((3.0, 4.0, 0.0), (3.0, 4.0, 0.0)),
                        ((30.0, 40.0, 0.0), (5.1, 6.8, 0.0)),
                        ((0.0, 0.0, -100.0), (0.0, 0.0, -8.5))]:
        for k in range(3):
            dev.set_value(f"F_fb[{k + 1}]", F[k])
        got = [dev.get_value(f"F_applied[{k}]") for k in (1, 2, 3)]
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
        assert dev.get_value("saturated") == (np.linalg.norm(F) > 8.5)
    # and the tip moves as if pushed by 8.5 N: hold intent, steady offset F_max / K_h
    out = run(dev, h=1e-3, steps=2000, F_fb=(0.0, 0.0, -100.0))
    assert out[-1, 3] == pytest.approx(-8.5 / start(dev, "K_h"), rel=1e-3)
    dev.close()


def test_workspace_bounds_stop_the_tip() -> None:
    """An intent 20 cm past the +x bound (x = 0.0975 m), reached at 0.4 m/s: the stop
    holds the tip at the bound plus the static compliance K_h (x_d - bound) / (K_h + K_ws),
    3.9 mm here. On impact the tip may pass that by at most the undamped spring
    overshoot v sqrt(m / K_ws) (2.1 mm); damping only makes it less."""
    bound = 0.195 / 2
    x_goal = bound + 0.2
    dev = open_fmu("haptic", "master", {"intent": 1, "n_wp": 2, "wp_t[1]": 0.0, "wp_t[2]": 0.5,
                                     "wp2[1]": x_goal})
    out = run(dev, h=1e-3, steps=2000)
    dev.close()
    K_h, K_ws = start(dev, "K_h"), start(dev, "K_ws")
    assert out[-1, 4] == pytest.approx(x_goal)
    m = start(dev, "m_d") + start(dev, "m_h")
    static = K_h * 0.2 / (K_h + K_ws)
    assert out[:, 1].max() < bound + static + 0.4 * math.sqrt(m / K_ws)
    assert np.all(np.abs(out[:, 2:4]) < 1e-9)  # y and z stay put
    assert out[-1, 1] == pytest.approx(bound + static, rel=1e-3)


def test_every_variable_is_documented() -> None:
    """docs/fmus.md's table for haptic lists every variable of the FMU."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "fmus.md").read_text()
    section = text.split("### haptic\n", 1)[1].split("\n### ", 1)[0]
    for v in read_model_description(str(build_fmu("haptic").fmu_path)).modelVariables:
        base = re.sub(r"\[\d+\]$", "", re.sub(r"^wp[1-4]\[", "wp<w>[", re.sub(r"^s[1-4]_", "s<n>_", v.name)))
        assert f"| `{base}" in section, f"{v.name} is not documented"


@pytest.mark.parametrize("plane, a, b", [(0, 1, 2), (1, 2, 3), (2, 3, 1)])
def test_figure_eight_intent(plane: int, a: int, b: int) -> None:
    """intent 3: x_d = center + (r sin wt) e_a + (r/2 sin 2wt) e_b in the chosen plane."""
    r, T, h = 0.04, 2.0, 1e-3
    c = (0.01, -0.02, 0.03)
    params = {"intent": 3, "radius": r, "period": T, "plane": plane}
    params.update({f"center[{k + 1}]": c[k] for k in range(3)})
    dev = open_fmu("haptic", "master", params)
    for k in range(1500):
        t = k * h
        w = 2.0 * math.pi / T
        expected = list(c)
        expected[a - 1] += r * math.sin(w * t)
        expected[b - 1] += 0.5 * r * math.sin(2.0 * w * t)
        got = [dev.get_value(f"x_d[{j}]") for j in (1, 2, 3)]
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
        dev.do_step(t, h)
    dev.close()


# ------------------------------------------------------------------ phantom: the 3-R device


def _phantom(params: dict | None = None, q0: np.ndarray | None = None) -> FMUInstance:
    flat = dict(params or {})
    if q0 is not None:
        flat.update({f"q0[{k + 1}]": float(q0[k]) for k in range(3)})
    return open_fmu("phantom", "phantom", flat)


def _vec(dev: FMUInstance, name: str) -> np.ndarray:
    return np.array([dev.get_value(f"{name}[{k}]") for k in (1, 2, 3)])


def _tip(q: np.ndarray) -> np.ndarray:
    """The tip of a phantom FMU started at q (its own forward kinematics, read back)."""
    dev = _phantom(q0=q)
    p = _vec(dev, "p")
    dev.close()
    return p


def test_phantom_fmu_validates() -> None:
    assert validate_fmu(str(build_fmu("phantom").fmu_path)) == []


def test_phantom_home_pose_and_the_published_kinematics() -> None:
    """q = 0 is the home pose at the origin; a pure q1, q2 or q3 rotation moves the tip as the
    3-R geometry says: q1 swings the arm of reach l1 about the vertical (x = l1 sin q1,
    z = l1 (cos q1 - 1)), q2 lifts the upper arm (y = l1 sin q2, z = l1 (cos q2 - 1)), q3
    the forearm (y = l2 (1 - cos q3), z = l2 sin q3). These are the arm's circles, written
    from the geometry, not from the FMU's formula; to 1e-12 m."""
    l1 = l2 = 0.215
    assert np.allclose(_tip(np.zeros(3)), 0.0, atol=1e-15)
    a = 0.3
    np.testing.assert_allclose(_tip(np.array([a, 0, 0])), [l1 * math.sin(a), 0.0, l1 * (math.cos(a) - 1)], atol=1e-12)
    np.testing.assert_allclose(_tip(np.array([0, a, 0])), [0.0, l1 * math.sin(a), l1 * (math.cos(a) - 1)], atol=1e-12)
    np.testing.assert_allclose(_tip(np.array([0, 0, a])), [0.0, l2 * (1 - math.cos(a)), l2 * math.sin(a)], atol=1e-12)


def test_phantom_motor_torque_is_the_jacobian_transpose_of_finite_differences() -> None:
    """tau = J^T F_applied with J from central differences of the tip position over
    perturbed start poses (independent of the FMU's analytic Jacobian); 1e-7 relative
    (the differences' truncation error, eps = 1e-5 rad). The force is above F_max = 8.5 N, so
    F_applied is F_fb scaled to 8.5 N with the direction kept."""
    q = np.array([0.2, -0.3, 0.4])
    eps = 1e-5
    J = np.column_stack([(_tip(q + eps * e) - _tip(q - eps * e)) / (2 * eps) for e in np.eye(3)])
    dev = _phantom(q0=q)
    F = np.array([6.0, -8.0, 3.0])
    for k in range(3):
        dev.set_value(f"F_fb[{k + 1}]", F[k])
    F_app, tau = _vec(dev, "F_applied"), _vec(dev, "tau")
    dev.close()
    np.testing.assert_allclose(F_app, F * 8.5 / np.linalg.norm(F), rtol=1e-12)
    np.testing.assert_allclose(tau, J.T @ F_app, rtol=1e-7, atol=1e-9)


def test_phantom_swing_keeps_its_energy_and_the_velocity_is_the_tip_rate() -> None:
    """Friction off: a hand push of (3, 2, -1) N for 0.2 s, then nothing. The push's work
    integral F . v dt equals the kinetic energy 1/2 m |v|^2 + 1/2 I_j |qd|^2 it leaves (to 1e-4
    relative, trapezoidal rule on a 0.1 ms grid), and the energy stays constant during the
    free swing after it (to 1e-6 relative over 0.5 s: a wrong Coriolis term m J^T Jdot qd
    would pump or drain it). The output v equals the central difference of p (1e-4
    relative, the difference's h^2 error; the sample at the push's end left out), so the
    Jacobian the dynamics use is the kinematics'."""
    h = 1e-4
    dev = _phantom({"F_c": 0.0, "b_j": 0.0}, q0=np.array([0.1, 0.2, -0.1]))
    m, I_j = start(dev, "m_tip") + start(dev, "m_h"), start(dev, "I_j")
    F = np.array([3.0, 2.0, -1.0])
    P, V, E = [], [], []
    work, prev = 0.0, None
    for k in range(int(0.7 / h) + 1):
        push = k * h < 0.2 - 1e-12
        for i in range(3):
            dev.set_value(f"F_h[{i + 1}]", F[i] if push else 0.0)
        p, v, qd = _vec(dev, "p"), _vec(dev, "v"), _vec(dev, "qd")
        P.append(p)
        V.append(v)
        E.append(0.5 * m * v @ v + 0.5 * I_j * qd @ qd)
        if prev is not None and prev[0]:
            work += 0.5 * h * (F @ prev[1] + F @ v)
        prev = (push, v)
        dev.do_step(k * h, h)
    dev.close()
    P, V, E = np.array(P), np.array(V), np.array(E)
    k_free = int(round(0.2 / h))
    assert E[k_free] == pytest.approx(work, rel=1e-4)
    assert np.ptp(E[k_free:]) < 1e-6 * E[k_free]
    assert np.linalg.norm(P[-1] - P[k_free]) > 0.05  # it really swung
    dp = (P[2:] - P[:-2]) / (2 * h)
    smooth = np.abs(np.arange(1, len(P) - 1) - k_free) > 1  # the push's end is a jump in acceleration
    np.testing.assert_allclose(V[1:-1][smooth], dp[smooth], rtol=1e-4, atol=1e-4 * np.abs(V).max())
