"""Stability analysis of AOB force loops under a stiffness mismatch (seed 000).

Index: `MarginRow`, `PLANTS`, `design_from_params`, `loop_transfer_function`,
`closed_loop_matrix`, `closed_loop_system`, `spectral_radius`, `aob_margins`,
`critical_mismatch`, `format_margins_table`, `OCR_READINGS`,
`PAPER_CRITICAL_DKS`, `readings_margins`, `plot_margins`,
`with_input_delay`, `MarginMap`, `margin_map`, `format_margin_map`,
`plot_margin_map`, `aob_params_from_scenario`.

The AOB of `controllers.aob` is designed for a stiffness Ks; the real
environment has Ks + dKs. Breaking the loop at the plant input gives the loop
transfer function of seed 000 eq. (47)-(57); its gain and phase margins (by
`control.stability_margins`) say up to which dKs the loop stays stable (Fig. 4
of seed 000). `closed_loop_system` builds the same loop a second way, from the
controller's step equations and a true plant (eq. 13, or the variants of
`PLANTS`), without the LTF; its spectral radius crossing 1 is the ground truth
the margins must agree with (docs/controllers_aob.md).

It lives with the AOB, not in the framework: cosim/ imports nothing from
controllers/ but through the controller registry, and `cosim analyze
aob-margins` (cosim/cli.py) imports this module when it runs. CLI::

    params = aob_params_from_scenario(path)
    rows = aob_margins(params, np.arange(0, 2000 + 50, 50))
    text = format_margins_table(rows); plot_margins(rows, png_path)
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import control
import numpy as np

from controllers.aob import AOB, AxisDesign, deadtime_discretization, design_axis
from cosim.errors import CosimError


@dataclass(frozen=True)
class MarginRow:
    """One line of the margin table.

    Attributes
    ----------
    dKs : float
        Stiffness mismatch (N/m): the plant has Ks + dKs.
    gain_margin : float
        Gain margin (ratio, not dB; inf if the phase never crosses -180 deg).
    phase_margin : float
        Phase margin (deg; inf if the gain never crosses 1).
    stable : bool
        All closed-loop eigenvalues strictly inside the unit circle.
    """

    dKs: float
    gain_margin: float
    phase_margin: float
    stable: bool


_DESIGN_KEYS = ("Ks", "K2", "tau", "Td", "Q11", "Qii", "Qp", "R")


def design_from_params(params: Mapping[str, Any], *, axis: int = 0) -> AxisDesign:
    """The AOB design of one axis from controller parameters plus ``h``.

    Parameters
    ----------
    params : Mapping
        AOB parameters (see `controllers.aob.AOB.parameters`) and ``h``, the
        sampling time (s); per-axis lists are allowed.
    axis : int
        Which axis of per-axis lists to use.

    Returns
    -------
    AxisDesign
    """
    missing = [k for k in ("h",) + _DESIGN_KEYS if k not in params and k != "Ks"]
    if missing:
        raise CosimError(f"AOB parameters lack {', '.join(missing)}", fix="give every AOB design parameter and h")

    def value(name: str, default: float | None = None) -> float:
        v = params.get(name, default)
        arr = np.atleast_1d(np.asarray(v, dtype=float))
        return float(arr[axis] if arr.size > 1 else arr[0])

    return design_axis(
        Ks=_design_Ks(params), K2=value("K2"), tau=value("tau"), h=value("h"), Td=value("Td"),
        Q11=value("Q11"), Qii=value("Qii"), Qp=value("Qp"), R=value("R"),
    )


def _design_Ks(params: Mapping[str, Any], axis: int = 0) -> float:
    """Ks of the design: the parameter (default 100 N/m), or 1 for the 1/s^2 position plant."""
    if params.get("mode", "force") == "position":
        return 1.0
    arr = np.atleast_1d(np.asarray(params.get("Ks", 100.0), dtype=float))
    return float(arr[axis] if arr.size > 1 else arr[0])


def _true_plant(design: AxisDesign, ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """Phi_r and Gamma_r of the real plant with stiffness ratio (Ks + dKs) / Ks (eq. 61-62)."""
    nc = design.n_core
    Phi = design.Phi_r.copy()
    Gamma = design.Gamma_r.copy()
    Phi[:nc, nc:nc + (2 if design.d >= 2 else 1)] *= ratio  # Gamma_1, Gamma_0
    Gamma[:nc] *= ratio  # Gamma_0 when d = 1 (zero otherwise)
    return Phi, Gamma


def loop_transfer_function(design: AxisDesign, *, dKs: float, Ks: float) -> control.StateSpace:
    """Loop transfer function of the AOB loop broken at the plant input.

    Parameters
    ----------
    design : AxisDesign
        The nominal design (for stiffness Ks).
    dKs : float
        Stiffness mismatch (N/m); Ks + dKs must be > 0.
    Ks : float
        The design stiffness (N/m).

    Returns
    -------
    control.StateSpace
        Discrete system (dt = True: frequencies in rad/sample) from the plant
        input u_k to the fed-back signal v_k = [L_r 1] x_hat_k; the loop
        closes with u = -v.

    Notes
    -----
    Implements eq. (47)-(57) of seed 000, term by term: the real plant is
    eq. (47)-(50) with dPhi of eq. (61)-(63) (only Gamma_1, and Gamma_0 if
    tau' < h, scale by (Ks + dKs)/Ks); the AOB is eq. (51) with r = 0, its
    prediction Phi_c = Phi_n - Gamma [L_r 1] (it assumes its own command was
    applied, so the test input reaches it only through y) and the steady
    filter gain K of eq. (34) (Section 8.1's "steady-state Kalman gains");
    the output is eq. (56), v_k = [L_r 1] x_hat_k. States are (x_k,
    x_hat_k-1) instead of the paper's (x_hat_k, e_k) of eq. (53): a
    similarity transform, without the real plant's p, which no input
    reaches (a cancelled pole at z = 1). tests/test_analysis.py rebuilds eq.
    (53)-(57) literally and finds the same frequency response to 1e-9.
    The literal 12-state form should not be handed to
    `control.stability_margins`: the near-cancellation at z = 1 makes it
    report a spurious phase crossover near 1e-4 rad/sample.
    """
    ratio = (Ks + dKs) / Ks
    if not ratio > 0:
        raise ValueError(f"Ks + dKs must be > 0 N/m, found {Ks + dKs}")
    Phi, Gamma = _true_plant(design, ratio)
    m = Phi.shape[0]
    L = np.append(design.L_r, 1.0)
    Phi_c = design.Phi_n - np.outer(design.Gamma_n, L)
    K = design.K.reshape(-1, 1)
    IKC = np.eye(m + 1) - K @ design.C_a.reshape(1, -1)
    A = np.block([[Phi, np.zeros((m, m + 1))], [K @ design.C_r.reshape(1, -1), IKC @ Phi_c]])
    B = np.concatenate([Gamma, np.zeros(m + 1)]).reshape(-1, 1)
    C = np.hstack([(L @ K) * design.C_r, L @ IKC @ Phi_c]).reshape(1, -1)
    return control.ss(A, B, C, np.zeros((1, 1)), True)


def closed_loop_matrix(lti: control.StateSpace) -> np.ndarray:
    """State matrix of the loop closed with u = -v (eq. 53 with the loop closed)."""
    return lti.A - lti.B @ lti.C


#: True plants `closed_loop_system` can put under the AOB (the design is always eq. 13's):
#: ``eq13``: Ks e^(-s Td) / (s (s + K2)), the design model with Ks + dKs (seed 000 eq. 13-14,
#: the plant of the paper's analysis, eq. 47-50); ``eq12``: Ks e^(-s Td) / (s (s + K2 e^(-s Td))),
#: the damping delayed too (eq. 12; the AOB's output ``a = u - K2 v`` through the deadtime);
#: ``spring_on_mass``: a mass M on the spring, M x'' = F(t - Td) - (Ks + dKs) x, driven by the
#: output ``F = M a + f_hat`` (what scenarios/aob_margins.yaml wires: the spring acts at once,
#: its compensation f_hat after Td).
PLANTS = ("eq13", "eq12", "spring_on_mass")


def closed_loop_system(
    params: Mapping[str, Any], *, dKs: float, plant: str = "eq13", design: AxisDesign | None = None
) -> np.ndarray:
    """State matrix of the closed loop: a true plant with Ks + dKs under the AOB designed for Ks.

    Parameters
    ----------
    params : Mapping
        AOB parameters plus ``h`` (s) (uses Ks, K2, Td, h, mass).
    dKs : float
        Stiffness mismatch (N/m); Ks + dKs must be > 0.
    plant : str
        One of `PLANTS`.
    design : AxisDesign, optional
        The nominal design, if already made (else `design_from_params`).

    Returns
    -------
    ndarray, shape (n_p + m + 1, n_p + m + 1)
        Transition matrix of (s_k, x_hat_k-1): s_k the true plant's state (2 states plus
        d deadtime states of its input), x_hat_k-1 the AOB estimate of the last step.

    Notes
    -----
    Built from the equations `controllers.aob.AOB.step` runs with steady gains
    (seed 000 eq. 28-31 with r = 0): prediction Phi_n x_hat_k-1 + Gamma_n u_k-1
    with the AOB's own last command, so Phi_c = Phi_n - Gamma_n [L_r 1];
    x_hat_k = (I - K C_a) Phi_c x_hat_k-1 + K f_k; u_k = -[L_r 1] x_hat_k. The
    true plant is discretised exactly (zero-order hold, deadtime Td as input
    states, `controllers.aob.deadtime_discretization`) and knows nothing of the
    design. No loop transfer function is involved: this is the cross-check of
    eq. (53)-(57). The true plant's active state p (a constant no input
    reaches, an eigenvalue at exactly 1) is left out.
    """
    if plant not in PLANTS:
        raise CosimError(f"unknown plant {plant!r}", fix=f"use one of {', '.join(PLANTS)}")
    design = design_from_params(params) if design is None else design
    Ks = _design_Ks(params)
    Ks_true = Ks + float(dKs)
    if not Ks_true > 0:
        raise ValueError(f"Ks + dKs must be > 0 N/m, found {Ks_true}")
    h, Td = float(params["h"]), float(params["Td"])
    K2 = float(np.atleast_1d(np.asarray(params["K2"], dtype=float))[0])
    M = float(np.atleast_1d(np.asarray(params.get("mass", 1.0), dtype=float))[0])
    if plant == "eq13":
        # force states (y, y'), input u
        A, B = np.array([[0.0, 1.0], [0.0, -K2]]), np.array([0.0, Ks_true])
        c_f, c_v = np.array([1.0, 0.0]), np.zeros(2)
        g_u, g_v, g_f = 1.0, 0.0, 0.0
    elif plant == "eq12":
        # position states (x, x'), input a = u - K2 v, force Ks x
        A, B = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([0.0, 1.0])
        c_f, c_v = np.array([Ks_true, 0.0]), np.array([0.0, 1.0])
        g_u, g_v, g_f = 1.0, -K2, 0.0
    else:
        # position states (x, x') of a mass on the spring, input F = M (u - K2 v) + f_hat
        A, B = np.array([[0.0, 1.0], [-Ks_true / M, 0.0]]), np.array([0.0, 1.0 / M])
        c_f, c_v = np.array([Ks_true, 0.0]), np.array([0.0, 1.0])
        g_u, g_v, g_f = M, -M * K2, 1.0
    Phi_p, Gamma_p, _ = deadtime_discretization(A, B.reshape(2, 1), h=h, Td=Td)
    n_p = Phi_p.shape[0]
    C_f = np.concatenate([c_f, np.zeros(n_p - 2)])
    C_v = np.concatenate([c_v, np.zeros(n_p - 2)])
    L = np.append(design.L_r, 1.0)
    n_a = L.size
    Phi_c = design.Phi_n - np.outer(design.Gamma_n, L)
    Mx = (np.eye(n_a) - np.outer(design.K, design.C_a)) @ Phi_c  # x_hat_k from x_hat_k-1
    W = -g_u * L
    W[0] += g_f  # plant input w_k = W x_hat_k + g_v v_k
    top = np.hstack([Phi_p + np.outer(Gamma_p, (W @ design.K) * C_f + g_v * C_v), np.outer(Gamma_p, W @ Mx)])
    bottom = np.hstack([np.outer(design.K, C_f), Mx])
    return np.vstack([top, bottom])


def spectral_radius(A: np.ndarray) -> float:
    """Largest eigenvalue modulus of a square matrix (the loop is stable if < 1)."""
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def _margins(lti: control.StateSpace) -> tuple[float, float, bool]:
    """Gain margin (ratio), phase margin (deg), closed-loop stability by eigenvalues."""
    with warnings.catch_warnings():
        # The loop has 11 states; stability_margins' 'poly' method finds its polynomial badly
        # conditioned, says so and falls back to its 'frd' method by itself. The result agrees
        # with the eigenvalue test to 0.1 N/m in dKs (tests/test_analysis.py).
        warnings.filterwarnings("ignore", message=".*stability_margins.*")
        warnings.filterwarnings("ignore", message=".*Badly conditioned filter coefficients.*")
        gm, pm, *_ = control.stability_margins(lti)
    stable = bool(np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(lti)))) < 1.0)
    gm = float(gm) if gm is not None and np.isfinite(gm) else math.inf
    pm = float(pm) if pm is not None and np.isfinite(pm) else math.inf
    return gm, pm, stable


def aob_margins(params: Mapping[str, Any], dks: np.ndarray) -> list[MarginRow]:
    """Gain and phase margins of the AOB loop for each stiffness mismatch.

    Parameters
    ----------
    params : Mapping
        AOB controller parameters plus ``h`` (s), as returned by
        `aob_params_from_scenario`.
    dks : ndarray, shape (k,)
        Stiffness mismatches dKs (N/m).

    Returns
    -------
    list of MarginRow
        One row per dKs: (dKs, gain margin (ratio), phase margin (deg),
        stable by the closed-loop eigenvalues).

    Notes
    -----
    Implements the analysis of seed 000 Section 8.2 (Fig. 4) on eq. (57).
    Per-axis parameter lists: the first axis is analysed. In position mode
    (plant 1/s^2, Ks = 1) dKs is a relative plant-gain error times 1 N/m.
    """
    design = design_from_params(params)
    Ks = _design_Ks(params)
    rows = []
    for dk in np.asarray(dks, dtype=float):
        gm, pm, stable = _margins(loop_transfer_function(design, dKs=float(dk), Ks=Ks))
        rows.append(MarginRow(float(dk), gm, pm, stable))
    return rows


def critical_mismatch(
    params: Mapping[str, Any], *, plant: str = "eq13", dks_max: float = 1e5, tol: float = 0.1
) -> dict[str, float]:
    """The smallest dKs > 0 at which the loop goes unstable, two independent ways.

    Parameters
    ----------
    params : Mapping
        AOB parameters plus ``h``.
    plant : str
        True plant under the AOB, one of `PLANTS` (the margins always use eq. 13's).
    dks_max : float
        Upper end of the search (N/m).
    tol : float
        Bisection tolerance (N/m).

    Returns
    -------
    dict
        ``gm0``: gain margin (ratio) of the LTF of eq. (57) at dKs = 0;
        ``from_margin``: Ks (gm0 - 1), where the gain margin reaches 1 (in
        eq. 61-63 only Gamma_1 depends on Ks + dKs, so the loop gain scales by
        (Ks + dKs)/Ks and nothing else changes); ``from_eigenvalues``:
        bisection on the spectral radius of `closed_loop_system` (nan if the
        loop is stable up to dks_max or already unstable at dKs = 0).
        ``from_margin`` describes the ``eq13`` plant only.

    Notes
    -----
    Implements the stability analysis of seed 000 Section 8.2 (eq. 61-63,
    Fig. 4). The two ways share only the design (L_r, K); the closed loop is
    not derived from the LTF. The search assumes one crossing on [0, dks_max].
    """
    design = design_from_params(params)
    Ks = _design_Ks(params)

    def stable(dk: float) -> bool:
        return spectral_radius(closed_loop_system(params, dKs=dk, plant=plant, design=design)) < 1.0

    gm0, _, _ = _margins(loop_transfer_function(design, dKs=0.0, Ks=Ks))
    lo, hi = 0.0, float(dks_max)
    if stable(hi) or not stable(lo):
        crit = math.nan
    else:
        while hi - lo > tol:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if stable(mid) else (lo, mid)
        crit = 0.5 * (lo + hi)
    return {"gm0": gm0, "from_margin": Ks * (gm0 - 1.0), "from_eigenvalues": crit}


def format_margins_table(rows: Sequence[MarginRow]) -> str:
    """The margin table as aligned text, gain margin in dB.

    Parameters
    ----------
    rows : sequence of MarginRow

    Returns
    -------
    str
        Columns dKs (N/m), GM (dB), PM (deg), stable; one line per row.
    """
    lines = [f"{'dKs [N/m]':>10} {'GM [dB]':>9} {'PM [deg]':>9}  stable"]
    for r in rows:
        gm_db = 20 * math.log10(r.gain_margin) if math.isfinite(r.gain_margin) and r.gain_margin > 0 else math.inf
        lines.append(f"{r.dKs:10.1f} {gm_db:9.2f} {r.phase_margin:9.2f}  {'yes' if r.stable else 'NO'}")
    return "\n".join(lines)


#: The plausible readings of seed 000's OCR for the two parameters Fig. 4 depends on
#: (docs/controllers_aob.md, Readings): K2 (not printed; eq. 11 gives 2/tau_p = 80 1/s, the
#: plant-pole reading of tau_p 40 1/s) and the last Q entry of eq. 59 (OCR `1075`: 1e-3, as
#: eq. 60's gain ratios fix it; 1e-5, the literal digits; 1e5, the minus sign dropped).
#: The first is the adopted one.
OCR_READINGS = ((80.0, 1e-3), (80.0, 1e-5), (80.0, 1e5), (40.0, 1e-3), (40.0, 1e-5), (40.0, 1e5))

#: Seed 000 Section 8.2: "stable up to dKs ~ 800 N/m" for Ks = 100 N/m (Fig. 4).
PAPER_CRITICAL_DKS = 800.0


def readings_margins(params: Mapping[str, Any], dks: np.ndarray,
                     readings: Sequence[tuple[float, float]] = OCR_READINGS) -> dict[str, list[MarginRow]]:
    """`aob_margins` for each reading (K2, Qp) of seed 000's OCR, the other parameters as given.

    Returns
    -------
    dict
        Label ``"K2 = .., Qp = .."`` -> rows, in the order of ``readings``.
    """
    return {f"K2 = {K2:g} 1/s, Qp = {Qp:g}": aob_margins(dict(params, K2=K2, Qp=Qp), dks) for K2, Qp in readings}


def plot_margins(rows: Sequence[MarginRow] | Mapping[str, Sequence[MarginRow]], path: str | Path, *,
                 mark_dks: float | None = None) -> Path:
    """Write a PNG of gain margin (dB) and phase margin (deg) against dKs, like Fig. 4.

    Parameters
    ----------
    rows : sequence of MarginRow, or a mapping label -> rows
        One curve, or one per label (the readings of `readings_margins`).
    path : str or Path
        Output PNG file.
    mark_dks : float, optional
        A dKs to mark with a vertical line (the paper's ~800 N/m).

    Returns
    -------
    Path
        The file written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = dict(rows) if isinstance(rows, Mapping) else {"": rows}
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(7, 6.5))
    for label, rr in curves.items():
        dks = [r.dKs for r in rr]
        gm = [20 * math.log10(r.gain_margin) if math.isfinite(r.gain_margin) else np.nan for r in rr]
        pm = [r.phase_margin if math.isfinite(r.phase_margin) else np.nan for r in rr]
        ax1.plot(dks, gm, label=label or None)
        ax2.plot(dks, pm, label=label or None)
    for ax in (ax1, ax2):
        ax.axhline(0.0, color="k", lw=0.8)
        if mark_dks is not None:
            ax.axvline(mark_dks, color="k", ls="--", lw=1.0, label=f"paper: stable up to ~{mark_dks:g} N/m")
    ax1.set_ylabel("gain margin [dB]")
    ax1.set_title("(a) Gain margin")
    ax2.set_ylabel("phase margin [deg]")
    ax2.set_xlabel("stiffness mismatch dKs [N/m]")
    ax2.set_title("(b) Phase margin")
    if len(curves) > 1 or mark_dks is not None:
        ax1.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def with_input_delay(lti: control.StateSpace, steps: int) -> control.StateSpace:
    """The loop with ``steps`` more samples of dead time at the plant input.

    Parameters
    ----------
    lti : control.StateSpace
        A discrete loop transfer function (`loop_transfer_function`).
    steps : int
        Extra delay, in samples, >= 0: the plant sees u_k-steps.

    Returns
    -------
    control.StateSpace
        ``lti`` times z^-steps: a shift register of ``steps`` states in front
        of the plant input. The design (the AOB's Td) is unchanged, so this
        is dead time the AOB does not know of, as a network delay on the
        command link adds.
    """
    steps = int(steps)
    if steps < 0:
        raise ValueError(f"the extra delay must be >= 0 steps, found {steps}")
    if steps == 0:
        return lti
    n = lti.A.shape[0]
    A = np.zeros((n + steps, n + steps))
    A[:n, :n] = lti.A
    A[:n, n] = np.asarray(lti.B).ravel()  # the oldest held input drives the plant
    for i in range(steps - 1):
        A[n + i, n + i + 1] = 1.0
    B = np.zeros((n + steps, 1))
    B[-1, 0] = 1.0
    C = np.hstack([np.asarray(lti.C), np.zeros((1, steps))])
    return control.ss(A, B, C, np.zeros((1, 1)), True)


@dataclass(frozen=True)
class MarginMap:
    """Gain/phase margins of the AOB loop over extra delay x stiffness mismatch.

    Attributes
    ----------
    delays : ndarray of int, shape (a,)
        Extra dead time at the plant input, in samples (beyond the design's Td).
    h : float
        Sampling time (s): delay d steps is d h seconds.
    dks : ndarray, shape (b,)
        Stiffness mismatches (N/m).
    gain_margin, phase_margin : ndarray, shape (a, b)
        Ratio and degrees (inf where there is no crossover).
    stable : ndarray of bool, shape (a, b)
        Closed-loop eigenvalues inside the unit circle.
    critical : ndarray, shape (a,)
        dKs where the loop goes unstable for each delay: Ks (GM(0) - 1) (the
        loop gain scales by (Ks + dKs)/Ks, eq. 61-63; nan if GM(0) < 1).
    Ks : float
        The design stiffness (N/m).
    """

    delays: np.ndarray
    h: float
    dks: np.ndarray
    gain_margin: np.ndarray
    phase_margin: np.ndarray
    stable: np.ndarray
    critical: np.ndarray
    Ks: float


def margin_map(params: Mapping[str, Any], delays: Sequence[int], dks: np.ndarray) -> MarginMap:
    """Margins of the AOB loop for each (extra delay, stiffness mismatch) pair, from the model.

    Parameters
    ----------
    params : Mapping
        AOB parameters plus ``h`` (s), as `aob_params_from_scenario` returns.
    delays : sequence of int
        Extra dead time at the plant input, in samples (0: the design's own Td).
    dks : ndarray
        Stiffness mismatches dKs (N/m).

    Returns
    -------
    MarginMap

    Notes
    -----
    The loop transfer function of seed 000 eq. (57) (`loop_transfer_function`)
    in series with z^-delay (`with_input_delay`): the plant's dead time is
    Td + delay h while the AOB is designed for Td. Stability is judged by
    the eigenvalues of the closed loop, the margins by
    `control.stability_margins`, as `aob_margins` does.
    """
    design = design_from_params(params)
    Ks = _design_Ks(params)
    delays = np.asarray([int(d) for d in delays], dtype=int)
    dks = np.asarray(dks, dtype=float)
    gm = np.empty((delays.size, dks.size))
    pm = np.empty_like(gm)
    stable = np.zeros(gm.shape, dtype=bool)
    critical = np.empty(delays.size)
    for i, d in enumerate(delays):
        for j, dk in enumerate(dks):
            gm[i, j], pm[i, j], stable[i, j] = _margins(
                with_input_delay(loop_transfer_function(design, dKs=float(dk), Ks=Ks), int(d)))
        zero = np.flatnonzero(dks == 0.0)
        gm0, _, stable0 = ((gm[i, zero[0]], None, stable[i, zero[0]]) if zero.size else
                           _margins(with_input_delay(loop_transfer_function(design, dKs=0.0, Ks=Ks), int(d))))
        critical[i] = Ks * (gm0 - 1.0) if stable0 and gm0 > 1.0 else math.nan
    return MarginMap(delays, float(params["h"]), dks, gm, pm, stable, critical, Ks)


def format_margin_map(mm: MarginMap) -> str:
    """The margin map as text: one line per delay, the critical dKs and a stable/unstable row.

    Parameters
    ----------
    mm : MarginMap

    Returns
    -------
    str
        Columns: extra delay (steps and ms), critical dKs (N/m), GM and PM at
        dKs = the first grid value, then one mark per grid value ('+' stable,
        'x' unstable), the grid's dKs named in the header.
    """
    lines = [f"stability over dKs = {mm.dks[0]:g} .. {mm.dks[-1]:g} N/m ({mm.dks.size} values; + stable, x unstable)",
             f"{'delay':>5} {'[ms]':>6} {'crit dKs [N/m]':>15} {'GM [dB]':>8} {'PM [deg]':>8}  map"]
    for i, d in enumerate(mm.delays):
        g = mm.gain_margin[i, 0]
        gm_db = 20 * math.log10(g) if math.isfinite(g) and g > 0 else math.inf
        marks = "".join("+" if s else "x" for s in mm.stable[i])
        crit = f"{mm.critical[i]:15.1f}" if math.isfinite(mm.critical[i]) else f"{'unstable':>15}"
        lines.append(f"{d:5d} {d * mm.h * 1e3:6.1f} {crit} {gm_db:8.2f} {mm.phase_margin[i, 0]:8.2f}  {marks}")
    return "\n".join(lines)


def plot_margin_map(mm: MarginMap, path: str | Path) -> Path:
    """Write a PNG: gain margin (dB) over extra delay x dKs, the stability boundary drawn.

    Parameters
    ----------
    mm : MarginMap
    path : str or Path
        Output PNG file.

    Returns
    -------
    Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gm_db = np.where(np.isfinite(mm.gain_margin) & (mm.gain_margin > 0),
                     20 * np.log10(np.where(mm.gain_margin > 0, mm.gain_margin, 1.0)), np.nan)
    delay_ms = mm.delays * mm.h * 1e3
    fig, ax = plt.subplots(figsize=(7, 4.5))
    lim = np.nanmax(np.abs(gm_db)) if np.any(np.isfinite(gm_db)) else 1.0
    mesh = ax.pcolormesh(mm.dks, delay_ms, gm_db, shading="nearest", cmap="RdBu", vmin=-lim, vmax=lim)
    fig.colorbar(mesh, ax=ax, label="gain margin [dB]")
    ax.plot(mm.critical, delay_ms, "k-", lw=1.5, label="stability boundary (GM = 0 dB)")
    unstable = ~mm.stable
    if np.any(unstable):
        jj, ii = np.meshgrid(mm.dks, delay_ms)
        ax.plot(jj[unstable], ii[unstable], "kx", ms=3, label="unstable (closed-loop eigenvalues)")
    ax.set_xlabel("stiffness mismatch dKs [N/m]")
    ax.set_ylabel("dead time beyond the design's Td [ms]")
    ax.set_xlim(mm.dks[0], mm.dks[-1])
    ax.set_title(f"AOB loop margins, Ks = {mm.Ks:g} N/m, h = {mm.h * 1e3:g} ms")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def aob_params_from_scenario(path: str, controller: str | None = None) -> dict[str, Any]:
    """Parameters of the ``type: aob`` controller in a scenario, plus ``h``.

    Parameters
    ----------
    path : str
        Scenario YAML file.
    controller : str, optional
        Name of the controller; None: the only one of type aob.

    Returns
    -------
    dict
        The controller's parameters with the defaults merged, and ``h`` (s),
        its period: ``period`` (steps) times ``run.step``.

    Raises
    ------
    CosimError
        The file is missing or invalid (a ScenarioError with file:line), has
        no aob controller, several and none chosen, or bad parameters.
    """
    from cosim.scenario import load_scenario  # lazy: the analysis functions need no scenario

    scenario = load_scenario(path)
    aobs = {c.name: c for c in scenario.controllers if c.type == "aob"}
    if controller is not None:
        if controller not in aobs:
            raise CosimError(f"no controller {controller!r} of type aob (found: {', '.join(aobs) or 'none'})",
                             where=str(path), fix="name a controller with type: aob")
        spec = aobs[controller]
    elif len(aobs) == 1:
        spec = next(iter(aobs.values()))
    elif not aobs:
        raise CosimError("the scenario has no controller of type aob", where=str(path),
                         fix="add a controller with type: aob, or pick another scenario")
    else:
        raise CosimError(f"several controllers of type aob: {', '.join(aobs)}", where=str(path),
                         fix="choose one with --controller NAME")
    try:
        params = AOB.merged_params(spec.params())
    except (KeyError, ValueError) as exc:
        raise CosimError(f"controller {spec.name!r}: {exc.args[0]}", where=spec.where)
    params["h"] = spec.period * scenario.run.h_ns * 1e-9
    return params
