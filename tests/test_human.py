"""Tests of controllers.human: the human arm impedance holding the master."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.human import HumanArm


def test_defaults_by_hand():
    arm = HumanArm()
    arm.reset({"center": 0.05}, dt=1e-3)
    out = arm.step(0.3, {"x_m": 0.02, "v_m": 0.5})
    # F_h = 200 (0.05 - 0.02) - 8 * 0.5 = 6 - 4 = 2 N
    assert isinstance(out["F"], float)
    assert out["F"] == pytest.approx(2.0, abs=1e-12)
    assert out["x_i"] == pytest.approx(0.05, abs=1e-15)


def test_sine_intent_per_axis():
    arm = HumanArm()
    arm.reset(
        {"n": 2, "K_h": 100.0, "D_h": 0.0, "center": [0.0, 1.0], "amplitude": [0.1, 0.2],
         "frequency": [1.0, 0.5], "phase": [0.0, np.pi / 2]},
        dt=1e-3,
    )
    assert [(p.name, p.size, p.unit) for p in arm.outputs] == [("F", 2, "N"), ("x_i", 2, "m")]
    out = arm.step(0.25, {"x_m": np.zeros(2), "v_m": np.zeros(2)})
    # axis 1: 0.1 sin(2 pi 0.25) = 0.1; axis 2: 1 + 0.2 sin(pi 0.25 + pi / 2) = 1 + 0.2 cos(pi / 4)
    x_i = np.array([0.1, 1.0 + 0.2 * np.cos(np.pi / 4)])
    np.testing.assert_allclose(out["x_i"], x_i, atol=1e-15)
    np.testing.assert_allclose(out["F"], 100.0 * x_i, atol=1e-12)


def test_waypoints_interpolate_linearly_and_hold_at_the_ends():
    arm = HumanArm()
    arm.reset({"waypoints": [[0.0, 0.0], [1.0, 0.1], [3.0, -0.1]], "amplitude": 5.0, "frequency": 1.0}, dt=1e-3)
    intents = [arm.step(t, {"x_m": 0.0, "v_m": 0.0})["x_i"] for t in (-1.0, 0.5, 2.0, 2.5, 9.0)]
    np.testing.assert_allclose(intents, [0.0, 0.05, 0.0, -0.05, -0.1], atol=1e-15)  # sine ignored


def test_bad_waypoints_are_named():
    with pytest.raises(ValueError, match="strictly increasing"):
        HumanArm().reset({"waypoints": [[0.0, 0.0], [0.0, 1.0]]}, dt=1e-3)
    with pytest.raises(ValueError, match=r"expected rows \[t, x_1 .. x_n\] with n = 2"):
        HumanArm().reset({"n": 2, "waypoints": [[0.0, 0.0]]}, dt=1e-3)
    with pytest.raises(ValueError, match="amplitude has 3 values"):
        HumanArm().reset({"n": 2, "amplitude": [1.0, 2.0, 3.0]}, dt=1e-3)


@pytest.mark.parametrize("band", [(1e-300, 1e-300), (1e-300, 1e300), (1e300, 1e300), (0.2, 1.0)])
def test_the_multisine_design_keeps_its_rms_for_any_band_without_a_warning(band):
    """Amplitudes fall as 1/omega and give sqrt(sum a^2 / 2) = rms per axis (the design's
    definition), for a band of 1e-300 Hz too, where 1/omega squared overflowed to inf and the
    amplitudes became 0 with numpy's overflow warning."""
    import warnings

    from controllers.human import multisine_design

    rms = np.array([0.01, 0.02, 0.005])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        omega, _, amplitude = multisine_design(n=3, rms=rms, band=band, components=7, seed=4)
    np.testing.assert_allclose(np.sqrt(0.5 * np.sum(amplitude**2, axis=1)), rms, rtol=1e-12)
    if band[1] / band[0] < 1e100:    # (over 600 decades the highest sines' amplitudes underflow to 0)
        ratio = amplitude * omega    # a constant per axis: a ~ 1/omega
        np.testing.assert_allclose(ratio, ratio[:, :1] * np.ones((1, 7)), rtol=1e-12)
