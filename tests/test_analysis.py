"""Tests of controllers.aob_analysis: the AOB loop transfer function and its margins (seed 000 Fig. 4).

The critical stiffness mismatch is found three independent ways and the tests hold them
together: (1) the gain margin of the LTF of eq. (57), also rebuilt here from the paper's
equations with the test's own discretisation, Ackermann and Riccati code; (2) the spectral
radius of the closed loop assembled from the controller's step equations and a true plant
(`closed_loop_system`, no LTF involved); (3) the controller class itself, stepped on the
test's own exact discrete plant, whose oscillation grows or decays at the rate the
eigenvalues say.
"""

from __future__ import annotations

from pathlib import Path

import control
import numpy as np
import pytest
from scipy.linalg import expm, solve_discrete_are
from scipy.optimize import brentq

from controllers.aob import AOB
from controllers.aob_analysis import (
    aob_margins,
    aob_params_from_scenario,
    closed_loop_matrix,
    closed_loop_system,
    critical_mismatch,
    design_from_params,
    format_margins_table,
    loop_transfer_function,
    plot_margins,
)
from cosim.errors import CosimError

ROOT = Path(__file__).resolve().parents[1]
H = 0.002
#: the adopted reading of seed 000 (docs/controllers_aob.md): K2 = 2 / tau_p (eq. 11), the last
#: Q entry (OCR `1075`) 1e-3, as eq. (60)'s printed gain ratios say (tests/test_aob.py)
ADOPTED = dict(Ks=100.0, K2=80.0, tau=0.075, Td=3 * H, Q11=1e-9, Qii=1e-12, Qp=1e-3, R=85.0, h=H)


def test_stable_at_zero_mismatch_with_positive_margins():
    """Seed 000 Fig. 4: the matched loop (dKs = 0) is stable with positive margins."""
    (row,) = aob_margins(ADOPTED, np.array([0.0]))
    assert row.stable
    assert row.gain_margin > 1.0 and row.phase_margin > 0.0


def test_regression_margins_at_zero_mismatch():
    """Adopted reading: 21.8 dB and 51.3 deg (the code's own output, 0.1 dB / 0.1 deg; the
    paper prints no margin at dKs = 0, only the curves of Fig. 4)."""
    (row,) = aob_margins(ADOPTED, np.array([0.0]))
    assert 20 * np.log10(row.gain_margin) == pytest.approx(21.76, abs=0.1)
    assert row.phase_margin == pytest.approx(51.31, abs=0.1)


def test_robustness_grows_with_the_nominal_stiffness():
    """Seed 000 Section 8.2 and Conclusions: "robustness increases with the nominal value of Ks".
    The claim is qualitative: the critical dKs must grow with Ks (1124, 2002, 3977 N/m found for
    Ks = 100, 300, 1000 N/m)."""
    crit = [critical_mismatch(dict(ADOPTED, Ks=Ks), tol=1.0)["from_eigenvalues"] for Ks in (100.0, 300.0, 1000.0)]
    assert crit[0] < crit[1] < crit[2]


def test_gain_margin_scales_with_the_plant_gain():
    """Only the plant's Gamma depends on Ks + dKs (eq. 61), so GM(dKs) = GM(0) Ks / (Ks + dKs)."""
    rows = aob_margins(ADOPTED, np.array([0.0, 500.0, 1500.0]))
    for r in rows[1:]:
        assert r.gain_margin == pytest.approx(rows[0].gain_margin * 100.0 / (100.0 + r.dKs), rel=1e-4)


#: dKs (N/m) at which the loop goes unstable for Ks = 100 N/m, per reading of the ambiguous
#: parameters (K2 from eq. 11 / the text; last Q entry of eq. 59). Q11 = 1e-9; Q11 = 1e-6
#: moves these by < 0.3 %. Regression values with rtol 0.5 %; the paper's Fig. 4 says ~800.
READINGS = [
    (80.0, 1e-3, 1124.4),  # adopted
    (80.0, 1e-5, 3516.8),  # the literal OCR digit, contradicted by eq. 60's K_1 / K_3
    (80.0, 1e5, 257.8),
    (40.0, 1e-3, 806.2),  # contradicted by eq. 60's K_2 / K_3 (2.5 instead of 1.22)
    (40.0, 1e-5, 2488.0),
    (40.0, 1e5, 167.8),
]


@pytest.mark.parametrize("K2, Qp, expected", READINGS)
def test_regression_critical_mismatch_per_reading(K2, Qp, expected):
    crit = critical_mismatch(dict(ADOPTED, K2=K2, Qp=Qp))
    assert crit["from_eigenvalues"] == pytest.approx(expected, rel=5e-3)
    assert crit["from_margin"] == pytest.approx(crit["from_eigenvalues"], abs=1.0)


# --- an independent derivation of eq. (12)-(57) from the paper, sharing no code with aob.py -----


def _paper_design(*, Ks, K2, tau, h, d, Q11, Qii, Qp, R):
    """Eq. (14)-(43) rebuilt: c2d for eq. (24)-(26) with tau' = h, Ackermann by its polynomial."""
    sysd = control.c2d(control.ss([[0.0, 1.0], [0.0, -K2]], [[0.0], [Ks]], [[1.0, 0.0]], [[0.0]]), h, "zoh")
    m = 2 + d
    Phi_r = np.zeros((m, m))
    Phi_r[:2, :2] = sysd.A
    Phi_r[:2, 2] = np.asarray(sysd.B).ravel()  # Gamma_1 on u_k-1-d; Gamma_0 = 0 (tau' = h, eq. 25)
    Phi_r[2:-1, 3:] = np.eye(d - 1)  # eq. (21)
    Gamma_r = np.eye(m)[-1]  # eq. (22)
    z = np.exp(-h / tau)
    coeffs = np.poly(np.r_[z, z, np.zeros(d)])  # eq. (41)-(43) times z^d
    W = np.column_stack([np.linalg.matrix_power(Phi_r, i) @ Gamma_r for i in range(m)])  # eq. (40)
    P_phi = sum(c * np.linalg.matrix_power(Phi_r, m - i) for i, c in enumerate(coeffs))
    L_r = np.linalg.solve(W, P_phi)[-1]  # eq. (39): [0 ... 1] W^-1 P(Phi_r)
    Phi_n = np.block([[Phi_r, Gamma_r[:, None]], [np.zeros((1, m)), np.ones((1, 1))]])  # eq. (37)
    C_a = np.eye(m + 1)[0]  # eq. (33)
    Q = np.diag(np.r_[Q11, [Qii] * (m - 1), Qp])  # eq. (38), (59)
    P1 = solve_discrete_are(Phi_n.T, C_a[:, None], Q, np.array([[R]]))  # fixed point of eq. (35)-(36)
    K = P1 @ C_a / (C_a @ P1 @ C_a + R)  # eq. (34)
    return Phi_n, np.r_[Gamma_r, 0.0], C_a, np.r_[L_r, 1.0], K


def _paper_ltf(Phi_n, Gamma, C, L, K, *, ratio):
    """Eq. (53)-(57) literally: states (x_hat_e, e) of 2 (m + 1), dPhi of eq. (61)-(63)."""
    n = Phi_n.shape[0]
    dPhi = np.zeros_like(Phi_n)
    dPhi[:2, 2] = (ratio - 1.0) * Phi_n[:2, 2]  # dGamma_1 = dKs / Ks Gamma_1
    Phi = Phi_n + dPhi  # eq. (50)
    Phi_c = Phi_n - np.outer(Gamma, L)
    KC, I = np.outer(K, C), np.eye(n)
    M11 = Phi_c + KC @ (dPhi + np.outer(Gamma, L))  # eq. (54)
    M21 = (I - KC) @ (dPhi + np.outer(Gamma, L))  # eq. (55)
    A = np.block([[M11, KC @ Phi], [M21, (I - KC) @ Phi]])
    B = np.r_[KC @ Gamma, (I - KC) @ Gamma].reshape(-1, 1)
    return A, B, np.r_[L, np.zeros(n)].reshape(1, -1)  # eq. (56)


def _freqresp(A, B, C, w):
    n = A.shape[0]
    return np.array([(C @ np.linalg.solve(np.exp(1j * x) * np.eye(n) - A, B)).item() for x in w])


@pytest.mark.parametrize("K2, Qp", [(80.0, 1e-3), (80.0, 1e-5), (40.0, 1e-3)])
def test_loop_transfer_function_equals_the_paper_equations_rebuilt(K2, Qp):
    """analysis.loop_transfer_function against eq. (53)-(57) rebuilt from the paper."""
    params = dict(ADOPTED, K2=K2, Qp=Qp)
    design = design_from_params(params)
    Phi_n, Gamma, C, L, K = _paper_design(Ks=100.0, K2=K2, tau=0.075, h=H, d=3, Q11=1e-9, Qii=1e-12,
                                          Qp=Qp, R=85.0)
    # the design itself: Ackermann by control.acker vs by the polynomial of eq. (39) (found 5e-15);
    # K from dlqe's covariance vs this test's filter gain on solve_discrete_are (dlqe calls the same
    # solver, so the covariances agree to the bit; the filter-gain formula is what is checked)
    np.testing.assert_allclose(design.L_r, L[:-1], rtol=1e-7)
    np.testing.assert_allclose(design.K, K, rtol=1e-7)
    w = np.geomspace(1e-4, np.pi, 400)
    for dKs in (0.0, 1000.0, 5000.0):
        lti = loop_transfer_function(design, dKs=dKs, Ks=100.0)
        ours = _freqresp(lti.A, lti.B, lti.C, w)
        paper = _freqresp(*_paper_ltf(Phi_n, Gamma, C, L, K, ratio=(100.0 + dKs) / 100.0), w)
        # (x, x_hat_k-1) with the real p left out vs the paper's (x_hat, e): the same transfer
        # function (they differ by a similarity transform and an uncontrollable mode at z = 1), so
        # the frequency responses agree to rounding (found 5e-10 at most: the 12 x 12 solve is ill
        # conditioned near z = 1, where the loop has a double pole)
        np.testing.assert_allclose(ours, paper, rtol=1e-6)
    # the gain margin from a dense sweep of the rebuilt LTF: first phase crossover (Im H = 0, Re H < 0)
    H0 = _freqresp(*_paper_ltf(Phi_n, Gamma, C, L, K, ratio=1.0), w)
    i = np.nonzero((np.sign(H0.imag[:-1]) != np.sign(H0.imag[1:])) & (H0.real[:-1] < 0))[0][0]
    wc = brentq(lambda x: _freqresp(*_paper_ltf(Phi_n, Gamma, C, L, K, ratio=1.0), [x])[0].imag, w[i], w[i + 1])
    gm_sweep = -1.0 / _freqresp(*_paper_ltf(Phi_n, Gamma, C, L, K, ratio=1.0), [wc])[0].real
    (row,) = aob_margins(params, np.array([0.0]))
    assert row.gain_margin == pytest.approx(gm_sweep, rel=1e-4)  # stability_margins' frd method vs brentq


def test_closed_loop_from_the_controller_equations_has_the_ltf_poles():
    """closed_loop_system (no LTF) and the LTF closed with u = -v: one set of poles."""
    design = design_from_params(ADOPTED)
    for dKs in (0.0, 1000.0, 3000.0):
        direct = np.linalg.eigvals(closed_loop_system(ADOPTED, dKs=dKs, design=design))
        via_ltf = np.linalg.eigvals(closed_loop_matrix(loop_transfer_function(design, dKs=dKs, Ks=100.0)))
        # both hold three eigenvalues at 0 (deadbeat deadtime poles), which rounding spreads by
        # eps^(1/3) ~ 1e-5; the others agree far better. Compare sorted moduli to 1e-4.
        np.testing.assert_allclose(np.sort(np.abs(direct)), np.sort(np.abs(via_ltf)), atol=1e-4)


def test_critical_mismatch_from_margins_and_eigenvalues_agree():
    crit = critical_mismatch(ADOPTED)
    # where the gain margin reaches 1 and where an eigenvalue of the independently built closed
    # loop leaves the unit circle: the same dKs to the bisection tolerance (0.1 N/m) plus the
    # margin routine's accuracy (1e-4 relative on GM, 0.1 N/m here)
    assert crit["from_eigenvalues"] == pytest.approx(crit["from_margin"], abs=1.0)
    c = crit["from_eigenvalues"]
    rows = aob_margins(ADOPTED, np.array([c - 5.0, c + 5.0]))
    assert rows[0].stable and rows[0].gain_margin > 1.0
    assert not rows[1].stable and rows[1].gain_margin < 1.0


def _growth_per_step(params, *, Ks_true, n_steps=6000, skip=2000):
    """Run controllers.aob.AOB on the test's own plant; log growth per step of its oscillation.

    Plant: eq. (14) exactly, y'' + K2 y' = Ks_true u(t - Td), zero-order hold (one matrix
    exponential per step) and a 3-sample FIFO for Td = 3h. Steady Kalman gains, as the LTF
    assumes. The force is differenced, which keeps the oscillatory pair (|1 - e^jw| ~ 0.025) and
    damps the slow real mode of the p estimate (z = 0.998 or 0.9993, |1 - z| <= 0.002); the envelope is the maximum
    per period of the pair; the slope of its logarithm is the growth per step.
    """
    K2 = params["K2"]
    E = expm(np.block([[np.array([[0.0, 1.0], [0.0, -K2]]) * H, np.array([[0.0], [H]])], [np.zeros((1, 3))]]))
    Phi, Gam = E[:2, :2], E[:2, 2] * Ks_true
    c = AOB()
    c.reset({k: v for k, v in params.items() if k != "h"} | {"kalman": "steady", "f_d": 1.0}, dt=H)
    s, fifo, f = np.zeros(2), [0.0] * 3, np.empty(n_steps)
    for k in range(n_steps):
        f[k] = s[0]
        fifo.append(c.step(k * H, {"f": f[k], "v": s[1] / Ks_true})["u"])
        s = Phi @ s + Gam * fifo.pop(0)
    lam = np.linalg.eigvals(closed_loop_system(params, dKs=Ks_true - 100.0))
    pair = lam[np.argmax(np.where(np.abs(lam.imag) > 1e-3, np.abs(lam), 0.0))]
    period = int(round(2 * np.pi / abs(np.angle(pair))))
    de = np.abs(np.diff(f))[skip:]
    env = de[: len(de) // period * period].reshape(-1, period).max(axis=1)
    g = np.polyfit(np.arange(env.size) * period, np.log(env), 1)[0]
    return g, float(np.log(np.abs(pair)))


@pytest.mark.parametrize("Qp", [1e-3, 1e-5])
def test_the_controller_class_goes_unstable_where_the_eigenvalues_say(Qp):
    """Third method: time-domain runs of the AOB class 3 % either side of the critical dKs.

    The measured growth per step matches the log modulus of the closed loop's oscillatory pair
    (found within 0.2 %; asserted to 2 %, what remains of the slow mode after differencing and
    the sampling of each period's peak); the dKs where the measured growth crosses zero,
    interpolated between the two runs, matches the eigenvalue bisection (found within 0.03 %,
    asserted to 0.2 %: the growth is linear in dKs to 1 % over +-3 %).
    """
    params = dict(ADOPTED, Qp=Qp)
    crit = critical_mismatch(params)["from_eigenvalues"]
    g = []
    for factor in (0.97, 1.03):
        g_sim, g_eig = _growth_per_step(params, Ks_true=100.0 + factor * crit)
        assert (g_sim < 0) == (factor < 1)
        assert g_sim == pytest.approx(g_eig, rel=0.02)
        g.append(g_sim)
    crit_sim = crit * (0.97 + 0.06 * (-g[0]) / (g[1] - g[0]))
    assert crit_sim == pytest.approx(crit, rel=2e-3)


@pytest.mark.parametrize("plant, expected", [("eq12", 1332.9), ("spring_on_mass", 32898.0)])
def test_regression_critical_mismatch_of_other_true_plants(plant, expected):
    """The same design on the plant variants of docs/controllers_aob.md (regression, 0.5 %).

    eq12: the damping K2 v delayed with the command (eq. 12 instead of eq. 13): 19 % more.
    spring_on_mass: the spring acts on the mass at once and F = M a + f_hat cancels it after Td
    (scenarios/aob_margins.yaml): 29 times more, which is why the co-simulations hold the desk.
    """
    crit = critical_mismatch(ADOPTED, plant=plant)["from_eigenvalues"]
    assert crit == pytest.approx(expected, rel=5e-3)


def test_closed_loop_system_rejects_an_unknown_plant():
    with pytest.raises(CosimError, match="unknown plant 'eq14'"):
        closed_loop_system(ADOPTED, dKs=0.0, plant="eq14")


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
    assert lines[1].split() == ["0.0", f"{20 * np.log10(rows[0].gain_margin):.2f}", f"{rows[0].phase_margin:.2f}", "yes"]
    assert lines[2].split()[-1] == "yes" and lines[3].split()[-1] == "NO"  # 1124 N/m lies between
    png = plot_margins(rows, tmp_path / "m.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("K2, expected", [(80.0, 3447.3), (40.0, 2810.2)])
def test_regression_critical_mismatch_with_the_printed_gains_of_eq_60(K2, expected):
    """The LTF with eq. (60)'s printed K (read x 1e-3) in place of the computed one.

    A what-if for docs/controllers_aob.md: even the printed gains give ~3000 N/m, not 800.
    """
    import dataclasses

    design = design_from_params(dict(ADOPTED, K2=K2))
    design = dataclasses.replace(design, K=np.array([1.09, 1.1, 0.9, 0.9, 0.9, 0.9]) * 1e-3)
    lti = loop_transfer_function(design, dKs=0.0, Ks=100.0)
    from controllers.aob_analysis import _margins

    gm, _, stable = _margins(lti)
    assert stable
    assert 100.0 * (gm - 1.0) == pytest.approx(expected, rel=5e-3)


def test_regression_position_mode_is_analysed_on_the_unit_plant():
    """Seed 001 null space (1/s^2, Table I): Ks is 1 whatever the force default says."""
    h = 0.0007
    params = dict(mode="position", K2=0.0, tau=0.0035, Td=5 * h, Q11=0.7, Qii=1e-12, Qp=3500.0, R=100.0,
                  h=h, Ks=100.0)
    crit = critical_mismatch(params)
    # GM(0) = 3.68 (regression, 0.5 %): a plant-gain error of +268 % destabilises it
    assert crit["gm0"] == pytest.approx(3.677, rel=5e-3)
    assert crit["from_eigenvalues"] == pytest.approx(crit["gm0"] - 1.0, abs=0.1)  # bisection tol 0.1


def test_the_aob_margins_command_prints_the_table_and_writes_the_figure(tmp_path, capsys):
    from cosim.cli import main

    scenario = Path(__file__).resolve().parents[1] / "scenarios" / "aob_margins.yaml"
    png = tmp_path / "fig4.png"
    assert main(["analyze", "aob-margins", str(scenario), "--dks", "0:2000:500", "--png", str(png)]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines() if line.strip()[:1].isdigit()]
    assert [float(r[0]) for r in rows] == [0.0, 500.0, 1000.0, 1500.0, 2000.0]
    # stable up to the critical mismatch (1124 N/m for the adopted reading), unstable beyond
    assert [r[-1] for r in rows] == ["yes", "yes", "yes", "NO", "NO"]
    assert png.read_bytes()[:4] == b"\x89PNG"
    for bad in ("0:2000:0", "2000:0:50", "0-2000"):
        assert main(["analyze", "aob-margins", str(scenario), "--dks", bad, "--png", str(png)]) == 2
        assert "--dks" in capsys.readouterr().err


def test_the_framework_imports_no_controllers_module():
    """Layering (issue 14 item 8): cosim/ reaches controllers/ only through the registry's
    import by name, and `cosim analyze aob-margins` imports the AOB analysis inside its
    command function (never at module level)."""
    import ast

    found = []
    for path in sorted((ROOT / "cosim").glob("*.py")):
        text = path.read_text()
        if "controllers" not in text:        # no import of it can be there: not parsed (0.8 s for all)
            continue
        tree = ast.parse(text, str(path))
        top_level = set(map(id, tree.body))
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else [])
            if any(n == "controllers" or n.startswith("controllers.") for n in names):
                found.append((path.name, node.lineno, id(node) in top_level))
    assert [(name, top) for name, _, top in found] == [("cli.py", False)], found


# --- the margin map (issue 13 item 5): extra dead time x stiffness mismatch ---------------------


def _delayed_closed_loop(A, B, C, steps):
    """The test's own closed loop u_k = -y_k with u reaching the loop `steps` samples late."""
    n = A.shape[0]
    Acl = np.zeros((n + steps, n + steps))
    if steps == 0:
        return A - B @ C
    Acl[:n, :n], Acl[:n, n] = A, B.ravel()
    Acl[n:-1, n + 1:] = np.eye(steps - 1)
    Acl[-1, :n] = -C.ravel()
    return Acl


def _margins_by_sweep(A, B, C, steps):
    """GM (ratio) and PM (deg) of H(e^jw) e^(-jw steps) from a dense sweep refined by brentq."""
    def H(x):
        return _freqresp(A, B, C, [x])[0] * np.exp(-1j * x * steps)

    w = np.geomspace(1e-3, np.pi, 3000)
    Hw = _freqresp(A, B, C, w) * np.exp(-1j * w * steps)
    i = np.nonzero((np.sign(Hw.imag[:-1]) != np.sign(Hw.imag[1:])) & (Hw.real[:-1] < 0))[0][0]
    gm = -1.0 / H(brentq(lambda x: H(x).imag, w[i], w[i + 1])).real
    j = np.nonzero((np.abs(Hw[:-1]) - 1) * (np.abs(Hw[1:]) - 1) <= 0)[0][0]
    pm = 180.0 + np.degrees(np.angle(H(brentq(lambda x: abs(H(x)) - 1.0, w[j], w[j + 1]))))
    return gm, pm


def test_margin_map_against_the_paper_loop_rebuilt_with_its_own_delay():
    """margin_map at grid points against eq. (53)-(57) rebuilt in this file plus the test's own
    delay line: stability from the closed loop's eigenvalues, GM and PM from a frequency sweep
    of H(e^jw) e^(-jw d) refined by brentq (no python-control margins involved). Tolerances:
    1e-4 relative on GM and 0.05 deg on PM (stability_margins' frd interpolation, found within
    1e-6 and 2e-5 deg); the stable/unstable flags exactly, at points 20 N/m either side of
    each delay's boundary."""
    from controllers.aob_analysis import margin_map

    Phi_n, Gamma, C, L, K = _paper_design(Ks=100.0, K2=80.0, tau=0.075, h=H, d=3, Q11=1e-9, Qii=1e-12,
                                          Qp=1e-3, R=85.0)
    points = [(0, 0.0), (4, 500.0), (10, 300.0)]
    mm = margin_map(ADOPTED, [0, 4, 10], np.array([0.0, 300.0, 500.0]))
    for d, dk in points:
        A, B, Cm = _paper_ltf(Phi_n, Gamma, C, L, K, ratio=(100.0 + dk) / 100.0)
        gm, pm = _margins_by_sweep(A, B, Cm, d)
        i, j = list(mm.delays).index(d), list(mm.dks).index(dk)
        assert mm.gain_margin[i, j] == pytest.approx(gm, rel=1e-4)
        assert mm.phase_margin[i, j] == pytest.approx(pm, abs=0.05)
    for i, d in enumerate(mm.delays):
        crit = mm.critical[i]
        # the boundary moves inward with the delay (more dead time, less robustness)
        assert i == 0 or crit < mm.critical[i - 1]
        side = margin_map(ADOPTED, [int(d)], np.array([crit - 20.0, crit + 20.0]))
        for dk, flag in zip((crit - 20.0, crit + 20.0), side.stable[0]):
            A, B, Cm = _paper_ltf(Phi_n, Gamma, C, L, K, ratio=(100.0 + dk) / 100.0)
            # the rebuilt 12-state loop keeps the real p's pole at z = 1 (uncontrollable, eq. 53):
            # judge the other poles (the margin map's reduced loop leaves it out)
            lam = np.linalg.eigvals(_delayed_closed_loop(A, B, Cm, int(d)))
            lam = np.delete(lam, np.argmin(np.abs(lam - 1.0)))
            assert flag == bool(np.max(np.abs(lam)) < 1.0), (d, dk)
        assert side.stable[0].tolist() == [True, False]


def test_the_aob_margins_command_writes_a_margin_map(tmp_path, capsys):
    from cosim.cli import main

    scenario = ROOT / "scenarios" / "aob_margins.yaml"
    png = tmp_path / "map.png"
    assert main(["analyze", "aob-margins", str(scenario), "--dks", "0:2000:1000", "--delays", "0:10:5",
                 "--png", str(png)]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines() if line.strip()[:1].isdigit()]
    assert [int(r[0]) for r in rows] == [0, 5, 10]
    assert [float(r[1]) for r in rows] == [0.0, 10.0, 20.0]  # ms at h = 2 ms
    # 1000 N/m: inside the boundary with the design's Td alone (1124 N/m), beyond it once 10 ms more
    # dead time are added (899 N/m there, test_margin_map_against_the_paper_loop_rebuilt_with_its_own_delay)
    assert [r[-1] for r in rows] == ["++x", "+xx", "+xx"]
    assert png.read_bytes()[:4] == b"\x89PNG"
    for bad in ("0:x:1", "5:0:1", "0:10:0", "-1:3:1"):
        assert main(["analyze", "aob-margins", str(scenario), f"--delays={bad}", "--png", str(png)]) == 2
        assert "--delays" in capsys.readouterr().err


def test_the_aob_margins_command_draws_every_reading(tmp_path, capsys):
    """`--readings`: Fig. 4's curves for each reading of docs/controllers_aob.md, the paper's
    ~800 N/m marked; each reading's table agrees with aob_margins on that reading."""
    from controllers.aob_analysis import OCR_READINGS
    from cosim.cli import main

    png = tmp_path / "fig4.png"
    assert main(["analyze", "aob-margins", str(ROOT / "scenarios" / "aob_margins.yaml"), "--readings",
                 "--dks", "1000:1000:1", "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert out.count("K2 = ") == len(OCR_READINGS) == 6
    for K2, Qp in OCR_READINGS:
        (row,) = aob_margins(dict(ADOPTED, K2=K2, Qp=Qp), np.array([1000.0]))
        block = out.split(f"K2 = {K2:g} 1/s, Qp = {Qp:g}:")[1].split("\n\n")[0]
        assert block.splitlines()[-1].split()[-1] == ("yes" if row.stable else "NO")
    assert png.read_bytes()[:4] == b"\x89PNG"
