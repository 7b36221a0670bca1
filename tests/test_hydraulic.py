"""Tests of the hydraulic actuator FMUs (seed 004, eq. 1): cylinder and vane."""

from __future__ import annotations

import control
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from cosim.build import build_fmu
from cosim.fmu import FMUInstance
from fmu_helpers import open_fmu, start

KINDS = ("hydraulic_cylinder", "hydraulic_vane")


def eq1_matrices(act: FMUInstance) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A, b, f of seed 004 eq. 1 from the FMU's default parameters (see model.c)."""
    disp, M, B, beta, V, Kq, Kce = (start(act, n) for n in ("disp", "M", "B", "beta", "V_t", "K_q", "K_ce"))
    c = 4.0 * beta / V
    A = np.array([[0.0, 1.0, 0.0], [0.0, -B / M, disp / M], [0.0, -c * disp, -c * Kce]])
    return A, np.array([[0.0], [0.0], [c * Kq]]), np.array([[0.0], [-1.0 / M], [0.0]])


def run(act: FMUInstance, *, u: float, h: float, steps: int) -> np.ndarray:
    act.set_value("u", u)
    out = np.empty((steps + 1, 3))
    for k in range(steps + 1):
        out[k] = act.get_value("x"), act.get_value("v"), act.get_value("p")
        if k < steps:
            act.do_step(k * h, h)
    return out


@pytest.mark.parametrize("name", KINDS)
def test_validates(name: str) -> None:
    assert validate_fmu(str(build_fmu(name).fmu_path)) == []


@pytest.mark.parametrize("name", KINDS)
def test_small_step_matches_linear_model(name: str) -> None:
    """u = 0.2 u_max (no saturation): x, v, p equal the exact response of eq. 1.

    The reference is python-control's forced_response of ss(A, b, I, 0), exact for a
    step input (matrix exponential). The FMU integrates with RK4 at dt |lambda| <= 0.1,
    whose phase error is below 1e-5 per radian; 1e-4 of each signal's peak is asserted.
    """
    act = open_fmu(name, "act")
    h, steps = 1e-3, 200
    u = 0.2 * start(act, "u_max")
    out = run(act, u=u, h=h, steps=steps)
    act.close()
    A, b, _ = eq1_matrices(act)
    t = np.arange(steps + 1) * h
    ref = control.forced_response(control.ss(A, b, np.eye(3), np.zeros((3, 1))), T=t, U=np.full_like(t, u)).y.T
    for j in range(3):
        peak = np.abs(ref[:, j]).max()
        assert peak > 0.0
        np.testing.assert_allclose(out[:, j], ref[:, j], rtol=0, atol=1e-4 * peak)
    # the third-order model is underdamped: the pressure overshoots its final value
    assert out[:, 2].max() > 1.1 * out[-1, 2]


@pytest.mark.parametrize("name", KINDS)
def test_saturation_limits_current_and_speed(name: str) -> None:
    """u = 10 u_max acts exactly as u = u_max; the speed settles at the saturated flow.

    Steady state of eq. 1 with P = 0: disp p = B v and K_q u_max = disp v + K_ce p, so
    v = K_q u_max / (disp + K_ce B / disp). After 1 s (over 20 time constants of the
    slowest pole of the (v, p) subsystem, 1/25 s for the vane) the residual transient
    is below 1e-6 of v.
    """
    big, at_limit = open_fmu(name, "big"), open_fmu(name, "limit")
    um = start(big, "u_max")
    a = run(big, u=10.0 * um, h=1e-3, steps=1000)
    assert big.get_value("u_sat") == um
    big.set_value("u", -10.0 * um)
    assert big.get_value("u_sat") == -um
    b = run(at_limit, u=um, h=1e-3, steps=1000)
    np.testing.assert_array_equal(a, b)
    disp, B, Kq, Kce = (start(big, n) for n in ("disp", "B", "K_q", "K_ce"))
    assert a[-1, 1] == pytest.approx(Kq * um / (disp + Kce * B / disp), rel=1e-6)
    big.close()
    at_limit.close()


def test_coupled_mode_drives_a_joint_like_the_standalone_model() -> None:
    """mode 1 (x, v from the joint, tau to the joint) on mass1d of the same mass
    reproduces mode 0's travel. Explicit coupling at h = 10 us: the force is held for
    one step, an error of order omega_h h = 0.004 in phase; 1 % of the peak is asserted.
    """
    h, steps = 1e-5, 5000
    ref_act = open_fmu("hydraulic_cylinder", "ref")
    u = 0.2 * start(ref_act, "u_max")
    M = start(ref_act, "M")
    ref = run(ref_act, u=u, h=h, steps=steps)
    ref_act.close()
    act = open_fmu("hydraulic_cylinder", "act", {"mode": 1})
    mass = open_fmu("mass1d", "joint", {"M": M})
    act.set_value("u", u)
    x = np.empty(steps + 1)
    for k in range(steps + 1):
        act.set_value("x_load", mass.get_value("x"))
        act.set_value("v_load", mass.get_value("v"))
        x[k] = act.get_value("x")
        if k == steps:
            break
        mass.set_value("F", act.get_value("tau"))
        mass.do_step(k * h, h)
        act.do_step(k * h, h)
    act.close()
    mass.close()
    np.testing.assert_allclose(x, ref[:, 0], rtol=0, atol=0.01 * np.abs(ref[:, 0]).max())


@pytest.mark.parametrize("name", KINDS)
def test_every_variable_is_documented(name: str) -> None:
    """docs/fmus.md's table for the actuator lists every variable, unit included."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "fmus.md").read_text()
    section = text.split(f"### {name}\n", 1)[1].split("\n### ", 1)[0]
    for v in read_model_description(str(build_fmu(name).fmu_path)).modelVariables:
        unit = v.unit if v.type == "Real" else "—"
        assert f"| `{v.name}` | {v.causality}" in section and f"| {unit} |" in section, v.name
