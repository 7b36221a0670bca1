"""Tests of the `beam` FMU: seed 003's flexible aluminium cantilever (eq. 1-5)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from cosim.build import build_fmu
from cosim.fmu import FMUInstance
from fmu_helpers import open_fmu, start


E, RHO, L, WIDTH, THICK = 70e9, 2700.0, 0.5, 0.05, 0.005  # the FMU's defaults (docs/fmus.md)
EI = E * WIDTH * THICK**3 / 12.0


def test_beam_fmu_validates() -> None:
    assert validate_fmu(str(build_fmu("beam").fmu_path)) == []


def settle_probe(xi: float, depth: float, *, n_modes: int = 4, t_end: float = 1.0) -> FMUInstance:
    """A probe held still at xi along the beam, depth below the undeflected surface."""
    beam = open_fmu("beam", "beam", {"n_modes": n_modes, "zeta": 0.5})
    beam.set_value("p[1]", xi)
    beam.set_value("p[3]", -depth)
    h = 1e-3
    for k in range(int(t_end / h)):
        beam.do_step(k * h, h)
    return beam


def test_static_tip_deflection_is_FL3_over_3EI() -> None:
    """N = 4 modes, a probe pressing at the free end: w_tip / F = L^3 / (3 E I) within 1 %.

    The truncated modal series sum phi_i(L)^2 / w_i^2 holds 99.9 % of the exact
    compliance with 4 modes; zeta = 0.5 settles the transient (e^-50 after 1 s), and
    the probe being still, the held-input coupling adds no error. The slope at the
    tip, P L^2 / (2 E I), converges more slowly in the modes; 2 % is asserted for it.
    """
    beam = settle_probe(L, 0.01)
    F = beam.get_value("F[3]")
    assert beam.get_value("in_contact") == 1 and F > 1.0           # pressed with several newtons
    assert beam.get_value("w_c") == pytest.approx(beam.get_value("w_tip"))  # the contact is at the tip
    assert -beam.get_value("w_tip") / F == pytest.approx(L**3 / (3.0 * EI), rel=0.01)
    assert -math.tan(beam.get_value("theta")) / F == pytest.approx(L**2 / (2.0 * EI), rel=0.02)
    # the force on the tip is along the deflected surface normal (-sin theta, 0, cos theta)
    assert beam.get_value("F[1]") == pytest.approx(-beam.get_value("f_n") * math.sin(beam.get_value("theta")), rel=1e-9)
    beam.close()


def test_stiffness_seen_from_the_robot_varies_with_position() -> None:
    """Eq. 1's point: the beam is stiffer near the clamp. At xi = 0.2 m (seed 003's
    desired x_c) a static load sees 3 E I / xi^3 (cantilever loaded at xi): within
    1 % with 8 modes (the interior point converges more slowly than the tip)."""
    beam = settle_probe(0.2, 0.002, n_modes=8)
    F = beam.get_value("F[3]")
    assert -beam.get_value("w_c") / F == pytest.approx(0.2**3 / (3.0 * EI), rel=0.01)
    assert beam.get_value("k_point") == pytest.approx(3.0 * EI / 0.2**3, rel=0.01)
    assert beam.get_value("xi") == pytest.approx(0.2)
    assert beam.get_value("k_eq") == pytest.approx(0.2**2 * beam.get_value("k_point"), rel=1e-12)
    beam.close()


def test_first_natural_frequency_from_free_vibration() -> None:
    """Release a 1 mm tip deflection (N = 4, zeta = 0, probe far away) and time the
    tip's upward zero crossings over 1.5 s: the frequency is the Euler-Bernoulli
    f_1 = (1.8751^2 / 2 pi) sqrt(E I / (rho A L^4)) within 1 %.

    Zero crossings are found by linear interpolation between 0.2 ms samples (300
    samples a period); averaging over about 24 periods makes the interpolation
    error and the shift of single crossings by the higher modes (2.5 % of the
    amplitude in mode 2) far below 1 %.
    """
    beam = open_fmu("beam", "beam", {"n_modes": 4, "zeta": 0.0, "w0_tip": 1e-3})
    h, steps = 2e-4, 7500
    w = np.empty(steps + 1)
    for k in range(steps + 1):
        w[k] = beam.get_value("w_tip")
        if k < steps:
            beam.do_step(k * h, h)
    beam.close()
    assert w[0] == pytest.approx(1e-3)
    up = np.nonzero((w[:-1] < 0.0) & (w[1:] >= 0.0))[0]
    t_cross = (up + w[up] / (w[up] - w[up + 1])) * h
    assert len(t_cross) > 20
    f_measured = (len(t_cross) - 1) / (t_cross[-1] - t_cross[0])
    f_eb = 1.8751**2 / (2.0 * math.pi) * math.sqrt(EI / (RHO * WIDTH * THICK * L**4))
    assert f_measured == pytest.approx(f_eb, rel=0.01)
    # not damped and no energy drift: the amplitude after 24 periods is still 1 mm +- 3 %
    assert np.abs(w[-1500:]).max() == pytest.approx(1e-3, rel=0.03)


def test_no_contact_off_the_beam_and_never_pulls() -> None:
    beam = open_fmu("beam", "beam")
    for p, expect_contact in [((0.3, 0.0, -0.001), True), ((0.3, 0.03, -0.001), False),
                              ((0.6, 0.0, -0.001), False), ((-0.1, 0.0, -0.001), False),
                              ((0.3, 0.0, 0.001), False)]:
        for k in range(3):
            beam.set_value(f"p[{k + 1}]", p[k])
        # read a Real first: fmus/common's fmi2GetInteger does not refresh the outputs
        assert beam.get_value("F[3]") >= 0.0
        assert beam.get_value("in_contact") == int(expect_contact)
        assert (beam.get_value("F[3]") > 0.0) == expect_contact
    beam.set_value("p[3]", -0.001)
    beam.set_value("p[1]", 0.3)
    beam.set_value("v[3]", 10.0)  # leaving fast: the damping term would pull; clipped to 0
    assert beam.get_value("F[3]") == 0.0
    beam.close()


def test_every_variable_is_documented() -> None:
    """docs/fmus.md's table for beam lists every variable of the FMU."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "fmus.md").read_text()
    section = text.split("### beam\n", 1)[1].split("\n### ", 1)[0]
    for v in read_model_description(str(build_fmu("beam").fmu_path)).modelVariables:
        base = re.sub(r"\[\d+\]$", "", re.sub(r"^wp[1-4]\[", "wp<w>[", re.sub(r"^s[1-4]_", "s<n>_", v.name)))
        assert f"| `{base}" in section, f"{v.name} is not documented"


def test_sliding_probe_feels_the_position_varying_stiffness() -> None:
    """A probe 2 mm below the undeflected surface slides from xi = 0.1 m to 0.45 m at
    0.05 m/s (8 modes, zeta = 0.3). Quasi-statically the force is depth times the
    contact spring in series with the cantilever loaded at xi: 1 / (1 / K_c + xi^3 / (3 E I)).
    The probe moves slowly against the beam's first period (0.06 s), so the dynamic
    part of the force is small (0.4 % at the free end, where the beam is softest);
    1 % is asserted at five points along the way.
    """
    beam = open_fmu("beam", "beam", {"n_modes": 8, "zeta": 0.3})
    depth, speed, h = 0.002, 0.05, 1e-3
    K_c = start(beam, "K_c")
    beam.set_value("p[3]", -depth)
    beam.set_value("v[1]", speed)
    steps = int(0.35 / speed / h)
    checks = {int(n * steps / 5) for n in range(1, 6)}
    for k in range(steps + 1):
        xi = 0.1 + speed * k * h
        beam.set_value("p[1]", xi)
        if k in checks:
            expected = depth / (1.0 / K_c + xi**3 / (3.0 * EI))
            assert beam.get_value("F[3]") == pytest.approx(expected, rel=0.01), f"xi = {xi:.3f} m"
            assert beam.get_value("xi") == pytest.approx(xi)
        beam.do_step(k * h, h)
    beam.close()


def test_bonded_contact_also_pulls() -> None:
    """`bonded = true` (seed 003's eq. 16-17 plant: the tool never leaves the beam): over the
    beam the spring and the damper act in tension too, with the same law as in compression.

    A tip 1 mm above the undeflected surface at xi = 0.3 m is pulled down with K_c 1 mm
    (50 N at the default K_c), exactly, before any step (the beam is at rest, undeflected);
    the unilateral default gives 0 there. Leaving at 10 mm/s adds the damper's D_c 0.01 N.
    Off the beam (xi > L) there is no force, bonded or not. After 0.2 s held there the
    beam has been pulled up towards the tip (w_c > 0), which only a pulling contact can do.
    """
    bonded = open_fmu("beam", "beam", {"bonded": True})
    free = open_fmu("beam", "free")
    K_c, D_c = start(bonded, "K_c"), start(bonded, "D_c")
    for fmu in (bonded, free):
        fmu.set_value("p[1]", 0.3)
        fmu.set_value("p[3]", 0.001)
    assert bonded.get_value("f_n") == pytest.approx(-K_c * 0.001, rel=1e-12)
    assert bonded.get_value("F[3]") == pytest.approx(-K_c * 0.001, rel=1e-12)  # theta = 0: F = f_n (0, 0, 1)
    assert bonded.get_value("delta") == pytest.approx(-0.001, rel=1e-12)
    assert bonded.get_value("in_contact") == 1
    assert free.get_value("F[3]") == 0.0 and free.get_value("in_contact") == 0
    bonded.set_value("v[3]", 0.01)
    assert bonded.get_value("f_n") == pytest.approx(-K_c * 0.001 - D_c * 0.01, rel=1e-12)
    bonded.set_value("v[3]", 0.0)
    h = 1e-3
    for k in range(200):
        bonded.do_step(k * h, h)
    assert bonded.get_value("w_c") > 0.0
    bonded.set_value("p[1]", 0.6)  # beyond the free end
    assert bonded.get_value("F[3]") == 0.0 and bonded.get_value("in_contact") == 0
    bonded.close()
    free.close()
