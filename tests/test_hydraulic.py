"""Tests of the hydraulic actuator FMUs (seed 004, eq. 1): cylinder and vane."""

from __future__ import annotations

import control
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from cosim.build import build_fmu

KINDS = ("hydraulic_cylinder", "hydraulic_vane")


class Slave:
    """An FMI 2.0 co-simulation instance addressed by variable name."""

    def __init__(self, name: str, instance: str, params: dict[str, float | int] | None = None) -> None:
        built = build_fmu(name)
        md = read_model_description(str(built.fmu_path))
        self.vars = {v.name: v for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(built.unzipdir),
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=instance)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for k, val in (params or {}).items():
            self.set(k, val)
        self.fmu.exitInitializationMode()

    def set(self, name: str, value: float | int) -> None:
        v = self.vars[name]
        if v.type == "Real":
            self.fmu.setReal([v.valueReference], [float(value)])
        else:
            self.fmu.setInteger([v.valueReference], [int(value)])

    def get(self, name: str) -> float:
        return self.fmu.getReal([self.vars[name].valueReference])[0]

    def start(self, name: str) -> float:
        return float(self.vars[name].start)

    def step(self, h: float, k: int) -> None:
        self.fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)

    def free(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def eq1_matrices(act: Slave) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A, b, f of seed 004 eq. 1 from the FMU's default parameters (see model.c)."""
    disp, M, B, beta, V, Kq, Kce = (act.start(n) for n in ("disp", "M", "B", "beta", "V_t", "K_q", "K_ce"))
    c = 4.0 * beta / V
    A = np.array([[0.0, 1.0, 0.0], [0.0, -B / M, disp / M], [0.0, -c * disp, -c * Kce]])
    return A, np.array([[0.0], [0.0], [c * Kq]]), np.array([[0.0], [-1.0 / M], [0.0]])


def run(act: Slave, *, u: float, h: float, steps: int) -> np.ndarray:
    act.set("u", u)
    out = np.empty((steps + 1, 3))
    for k in range(steps + 1):
        out[k] = act.get("x"), act.get("v"), act.get("p")
        if k < steps:
            act.step(h, k)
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
    act = Slave(name, "act")
    h, steps = 1e-3, 200
    u = 0.2 * act.start("u_max")
    out = run(act, u=u, h=h, steps=steps)
    act.free()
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
    big, at_limit = Slave(name, "big"), Slave(name, "limit")
    um = big.start("u_max")
    a = run(big, u=10.0 * um, h=1e-3, steps=1000)
    assert big.get("u_sat") == um
    big.set("u", -10.0 * um)
    assert big.get("u_sat") == -um
    b = run(at_limit, u=um, h=1e-3, steps=1000)
    np.testing.assert_array_equal(a, b)
    disp, B, Kq, Kce = (big.start(n) for n in ("disp", "B", "K_q", "K_ce"))
    assert a[-1, 1] == pytest.approx(Kq * um / (disp + Kce * B / disp), rel=1e-6)
    big.free()
    at_limit.free()


def test_coupled_mode_drives_a_joint_like_the_standalone_model() -> None:
    """mode 1 (x, v from the joint, tau to the joint) on mass1d of the same mass
    reproduces mode 0's travel. Explicit coupling at h = 10 us: the force is held for
    one step, an error of order omega_h h = 0.004 in phase; 1 % of the peak is asserted.
    """
    h, steps = 1e-5, 5000
    ref_act = Slave("hydraulic_cylinder", "ref")
    u = 0.2 * ref_act.start("u_max")
    M = ref_act.start("M")
    ref = run(ref_act, u=u, h=h, steps=steps)
    ref_act.free()
    act = Slave("hydraulic_cylinder", "act", {"mode": 1})
    mass = Slave("mass1d", "joint", {"M": M})
    act.set("u", u)
    x = np.empty(steps + 1)
    for k in range(steps + 1):
        act.set("x_load", mass.get("x"))
        act.set("v_load", mass.get("v"))
        x[k] = act.get("x")
        if k == steps:
            break
        mass.set("F", act.get("tau"))
        mass.step(h, k)
        act.step(h, k)
    act.free()
    mass.free()
    np.testing.assert_allclose(x, ref[:, 0], rtol=0, atol=0.01 * np.abs(ref[:, 0]).max())


@pytest.mark.parametrize("name", KINDS)
def test_every_variable_is_documented(name: str) -> None:
    """docs/fmus_environments.md's table for the actuator lists every variable, unit included."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "fmus_environments.md").read_text()
    section = text.split(f"### {name}\n", 1)[1].split("\n### ", 1)[0]
    for v in read_model_description(str(build_fmu(name).fmu_path)).modelVariables:
        unit = v.unit if v.type == "Real" else "—"
        assert f"| `{v.name}` | {v.causality}" in section and f"| {unit} |" in section, v.name
