"""Tests of cosim.analysis: the AOB loop transfer function and its margins (seed 000 Fig. 4)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

from controllers.aob import AOB
from cosim.analysis import (
    aob_margins,
    aob_params_from_scenario,
    closed_loop_matrix,
    critical_mismatch,
    design_from_params,
    format_margins_table,
    loop_transfer_function,
    plot_margins,
)
from cosim.errors import CosimError

ROOT = Path(__file__).resolve().parents[1]
H = 0.002
#: the adopted reading of seed 000 (docs/controllers_aob.md)
ADOPTED = dict(Ks=100.0, K2=80.0, tau=0.075, Td=3 * H, Q11=1e-9, Qii=1e-12, Qp=1e-5, R=85.0, h=H)


def test_stable_at_zero_mismatch_with_positive_margins():
    (row,) = aob_margins(ADOPTED, np.array([0.0]))
    assert row.stable
    assert row.gain_margin > 1.0 and row.phase_margin > 0.0
    # adopted reading: 31.2 dB and 59.8 deg (regression values, 0.1 dB / 0.1 deg)
    assert 20 * np.log10(row.gain_margin) == pytest.approx(31.17, abs=0.1)
    assert row.phase_margin == pytest.approx(59.82, abs=0.1)


def test_gain_margin_scales_with_the_plant_gain():
    """Only the plant's Gamma depends on Ks + dKs (eq. 61), so GM(dKs) = GM(0) Ks / (Ks + dKs)."""
    rows = aob_margins(ADOPTED, np.array([0.0, 500.0, 1500.0]))
    for r in rows[1:]:
        assert r.gain_margin == pytest.approx(rows[0].gain_margin * 100.0 / (100.0 + r.dKs), rel=1e-4)


def test_critical_mismatch_from_margins_and_eigenvalues_agree():
    crit = critical_mismatch(ADOPTED)
    # where the gain margin reaches 1 and where an eigenvalue leaves the unit circle: the same
    # dKs to the bisection tolerance (0.1 N/m) plus the margin routine's accuracy
    assert crit["from_eigenvalues"] == pytest.approx(crit["from_margin"], abs=1.0)
    c = crit["from_eigenvalues"]
    rows = aob_margins(ADOPTED, np.array([c - 5.0, c + 5.0]))
    assert rows[0].stable and rows[0].gain_margin > 1.0
    assert not rows[1].stable and rows[1].gain_margin < 1.0


#: dKs (N/m) at which the loop goes unstable for Ks = 100 N/m, per reading of the ambiguous
#: parameters (K2 from eq. 11 / the text; last Q entry of eq. 59). Q11 = 1e-9; Q11 = 1e-6
#: moves these by < 0.3 %. Regression values with rtol 0.5 %; the paper's Fig. 4 says ~800.
READINGS = [
    (80.0, 1e-5, 3517.0),  # adopted
    (80.0, 1e-3, 1124.4),
    (80.0, 1e5, 257.8),
    (40.0, 1e-5, 2488.0),
    (40.0, 1e-3, 806.2),
    (40.0, 1e5, 167.8),
]


@pytest.mark.parametrize("K2, Qp, expected", READINGS)
def test_critical_mismatch_per_reading(K2, Qp, expected):
    crit = critical_mismatch(dict(ADOPTED, K2=K2, Qp=Qp))
    assert crit["from_eigenvalues"] == pytest.approx(expected, rel=5e-3)
    assert crit["from_margin"] == pytest.approx(crit["from_eigenvalues"], abs=1.0)


def test_loop_transfer_function_predicts_the_controller_class():
    """The AOB class itself, on a plant 0.9 x and 1.1 x past the critical dKs, decays and grows.

    The LTF is built from the design matrices; this runs the controller's step() instead
    (steady Kalman gains, as the LTF assumes), on the exact discrete plant of eq. (14).
    """
    crit = critical_mismatch(ADOPTED)["from_eigenvalues"]
    K2 = ADOPTED["K2"]
    E = expm(np.block([[np.array([[0.0, 1.0], [0.0, -K2]]) * H, np.array([[0.0], [H]])], [np.zeros((1, 3))]]))
    Phi, Gam = E[:2, :2], E[:2, 2]
    params = {k: v for k, v in ADOPTED.items() if k != "h"} | {"kalman": "steady", "f_d": 1.0}
    envelopes = []
    for factor in (0.9, 1.1):
        Ks_true = 100.0 + factor * crit
        c = AOB()
        c.reset(params, dt=H)
        s, fifo, err = np.zeros(2), [0.0] * 3, []
        for k in range(3000):
            f = Ks_true * s[0]
            err.append(abs(f - 1.0))
            fifo.append(c.step(k * H, {"f": f, "v": s[1]})["u"])
            s = Phi @ s + Gam * fifo.pop(0)
        envelopes.append((max(err[1000:1500]), max(err[-500:])))
        # the closed-loop eigenvalue says by how much per second the envelope changes
        lti = loop_transfer_function(design_from_params(ADOPTED), dKs=factor * crit, Ks=100.0)
        rho = np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(lti))))
        assert (rho < 1.0) == (factor < 1.0)
    (early, late), (early_u, late_u) = envelopes
    assert late < 0.5 * early  # decays (rho^1500 = 0.42 predicted)
    assert late_u > 2.0 * early_u  # grows (rho^1500 = 2.25 predicted)


def test_params_from_the_shipped_scenario():
    params = aob_params_from_scenario(str(ROOT / "scenarios" / "aob_margins.yaml"))
    assert params["h"] == pytest.approx(0.002, abs=1e-15)
    for key in ("Ks", "K2", "tau", "Td", "Q11", "Qii", "Qp", "R"):
        assert params[key] == ADOPTED[key]
    assert params["adapt"] is False  # a default merged in


def test_scenario_without_aob_names_the_file():
    path = str(ROOT / "scenarios" / "quickstart.yaml")
    with pytest.raises(CosimError, match="no controller of type aob") as info:
        aob_params_from_scenario(path)
    assert info.value.where == path
    with pytest.raises(CosimError, match="no controller 'x' of type aob"):
        aob_params_from_scenario(str(ROOT / "scenarios" / "aob_margins.yaml"), controller="x")


def test_table_and_plot(tmp_path):
    rows = aob_margins(ADOPTED, np.arange(0.0, 4001.0, 1000.0))
    text = format_margins_table(rows)
    lines = text.splitlines()
    assert lines[0].split() == ["dKs", "[N/m]", "GM", "[dB]", "PM", "[deg]", "stable"]
    assert len(lines) == 6
    assert lines[1].split() == ["0.0", "31.17", "59.82", "yes"]
    assert lines[-1].split()[-1] == "NO"  # 4000 N/m is past 3517
    png = plot_margins(rows, tmp_path / "m.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("K2, expected", [(80.0, 3447.0), (40.0, 2810.0)])
def test_critical_mismatch_with_the_printed_gains_of_eq_60(K2, expected):
    """The LTF with eq. (60)'s printed K (read x 1e-3) in place of the computed one.

    A what-if for docs/controllers_aob.md: even the printed gains give ~3000 N/m, not 800.
    """
    import dataclasses

    design = design_from_params(dict(ADOPTED, K2=K2))
    design = dataclasses.replace(design, K=np.array([1.09, 1.1, 0.9, 0.9, 0.9, 0.9]) * 1e-3)
    lti = loop_transfer_function(design, dKs=0.0, Ks=100.0)
    from cosim.analysis import _margins

    gm, _, stable = _margins(lti)
    assert stable
    assert 100.0 * (gm - 1.0) == pytest.approx(expected, rel=5e-3)


def test_position_mode_is_analysed_on_the_unit_plant():
    """Seed 001 null space (1/s^2, Table I): Ks is 1 whatever the force default says."""
    h = 0.0007
    params = dict(mode="position", K2=0.0, tau=0.0035, Td=5 * h, Q11=0.7, Qii=1e-12, Qp=3500.0, R=100.0,
                  h=h, Ks=100.0)
    crit = critical_mismatch(params)
    # GM(0) = 3.68 (regression, 0.5 %): a plant-gain error of +268 % destabilises it
    assert crit["gm0"] == pytest.approx(3.677, rel=5e-3)
    assert crit["from_eigenvalues"] == pytest.approx(crit["gm0"] - 1.0, abs=0.1)  # bisection tol 0.1
