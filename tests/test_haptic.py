"""Tests of the `haptic` FMU: a Phantom Premium 1.5 class master held by a human arm."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from cosim.build import build_fmu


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
        self.t = 0.0

    def set(self, name: str, value: float | int) -> None:
        v = self.vars[name]
        if v.type == "Real":
            self.fmu.setReal([v.valueReference], [float(value)])
        else:
            self.fmu.setInteger([v.valueReference], [int(value)])

    def get(self, name: str) -> float:
        v = self.vars[name]
        if v.type == "Real":
            return self.fmu.getReal([v.valueReference])[0]
        return self.fmu.getInteger([v.valueReference])[0]

    def step(self, h: float, k: int) -> None:
        self.fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)

    def free(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def run(dev: Slave, *, h: float, steps: int, F_fb: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Step the device; rows t, p[1..3], x_d[1..3], F_applied[1..3]."""
    for k in range(3):
        dev.set(f"F_fb[{k + 1}]", F_fb[k])
    names = [f"p[{k}]" for k in (1, 2, 3)] + [f"x_d[{k}]" for k in (1, 2, 3)] + [f"F_applied[{k}]" for k in (1, 2, 3)]
    out = np.empty((steps + 1, 10))
    for k in range(steps + 1):
        out[k, 0] = k * h
        out[k, 1:] = [dev.get(n) for n in names]
        if k < steps:
            dev.step(h, k)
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
    dev = Slave("haptic", "master", {"intent": 2, "radius": r, "period": T, "F_c": 0.0})
    out = run(dev, h=h, steps=int(6.0 / h))
    dev.free()
    m = dev_default(dev, "m_d") + dev_default(dev, "m_h")
    b, B, K = dev_default(dev, "b_d"), dev_default(dev, "B_h"), dev_default(dev, "K_h")
    s = 2j * math.pi / T
    e_expected = r * abs((m * s * s + b * s) / (m * s * s + (B + b) * s + K))
    last = out[:, 0] >= 6.0 - T
    err = np.linalg.norm(out[last, 1:4] - out[last, 4:7], axis=1)
    assert err.max() == pytest.approx(e_expected, rel=0.02)
    assert err.max() < 0.5e-3
    # it did move on the circle: the tip spans the diameter in x and y
    assert np.ptp(out[last, 1]) == pytest.approx(2 * r, rel=0.01)
    assert np.ptp(out[last, 2]) == pytest.approx(2 * r, rel=0.01)


def dev_default(dev: Slave, name: str) -> float:
    return float(dev.vars[name].start)


def test_force_saturates_at_the_peak_force() -> None:
    """|F_applied| <= F_max = 8.5 N (Phantom Premium 1.5 peak), direction kept."""
    dev = Slave("haptic", "master", {"intent": 0})
    for F, expected in [((3.0, 4.0, 0.0), (3.0, 4.0, 0.0)),
                        ((30.0, 40.0, 0.0), (5.1, 6.8, 0.0)),
                        ((0.0, 0.0, -100.0), (0.0, 0.0, -8.5))]:
        for k in range(3):
            dev.set(f"F_fb[{k + 1}]", F[k])
        got = [dev.get(f"F_applied[{k}]") for k in (1, 2, 3)]
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
        assert dev.get("saturated") == (np.linalg.norm(F) > 8.5)
    # and the tip moves as if pushed by 8.5 N: hold intent, steady offset F_max / K_h
    out = run(dev, h=1e-3, steps=2000, F_fb=(0.0, 0.0, -100.0))
    assert out[-1, 3] == pytest.approx(-8.5 / dev_default(dev, "K_h"), rel=1e-3)
    dev.free()


def test_workspace_bounds_stop_the_tip() -> None:
    """An intent 20 cm past the +x bound (x = 0.0975 m), reached at 0.4 m/s: the stop
    holds the tip at the bound plus the static compliance K_h (x_d - bound) / (K_h + K_ws),
    3.9 mm here. On impact the tip may pass that by at most the undamped spring
    overshoot v sqrt(m / K_ws) (2.1 mm); damping only makes it less."""
    bound = 0.195 / 2
    x_goal = bound + 0.2
    dev = Slave("haptic", "master", {"intent": 1, "n_wp": 2, "wp_t[1]": 0.0, "wp_t[2]": 0.5,
                                     "wp2[1]": x_goal})
    out = run(dev, h=1e-3, steps=2000)
    dev.free()
    K_h, K_ws = dev_default(dev, "K_h"), dev_default(dev, "K_ws")
    assert out[-1, 4] == pytest.approx(x_goal)
    m = dev_default(dev, "m_d") + dev_default(dev, "m_h")
    static = K_h * 0.2 / (K_h + K_ws)
    assert out[:, 1].max() < bound + static + 0.4 * math.sqrt(m / K_ws)
    assert np.all(np.abs(out[:, 2:4]) < 1e-9)  # y and z stay put
    assert out[-1, 1] == pytest.approx(bound + static, rel=1e-3)


def test_every_variable_is_documented() -> None:
    """docs/fmus_environments.md's table for haptic lists every variable of the FMU."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "fmus_environments.md").read_text()
    section = text.split("### haptic\n", 1)[1].split("\n### ", 1)[0]
    for v in read_model_description(str(build_fmu("haptic").fmu_path)).modelVariables:
        base = re.sub(r"\[\d+\]$", "", re.sub(r"^wp[1-4]\[", "wp<w>[", re.sub(r"^s[1-4]_", "s<n>_", v.name)))
        assert f"| `{base}" in section, f"{v.name} is not documented"
