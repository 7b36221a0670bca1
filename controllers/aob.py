"""Active Observer (AOB-1) force control per Cartesian axis (seeds 000 and 001).

Index: `force_axis_model`, `position_axis_model`, `deadtime_discretization`,
`reference_poles`, `state_feedback_gain`, `augment`, `steady_kalman_gain`,
`riccati_step`, `adapt_feedback_gain`, `kalman_gain_table`, `AxisDesign`, `design_axis`,
`StiffnessRLS`, `AOB`.

Each axis is the unit mass of `controllers.feedback_linearization` with a
velocity feedback K2; in contact with a spring Ks the force y obeys
``y'' + K2 y' = Ks u(t - Td)`` (seed 000 eq. 14, seed 001 eq. 15). The
deadtime Td = (d-1) h + tau' adds d delayed-input states (seed 000 eq. 18-27).
An AOB-1 Kalman filter estimates those states and the active state p, an
equivalent input disturbance (eq. 28-38), and the command is
``u = r - [L_r 1] [x_r_hat; p_hat]`` with ``r = L_r1 f_d`` (eq. 30, Fig. 2);
L_r places a critically damped pair with time constant tau and the deadtime
poles at z = 0 (eq. 39-43). With ``mode: position`` the same class runs seed
001's null-space position loop on the plant 1/s^2 (eq. 44-46).

The design functions return arrays for one axis; `AOB` stacks axes along a
leading dimension and steps them all with array operations.
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from cosim.controller import Controller, Param, Port
from cosim.design_cache import cached_design
from controllers import riccati


def force_axis_model(Ks: float, K2: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous force model of one axis: states (y, y'), input u.

    Parameters
    ----------
    Ks : float
        System stiffness used in the design, Ks,n (N/m), > 0.
    K2 : float
        Velocity feedback of the unit-mass axis (1/s), >= 0.

    Returns
    -------
    A : ndarray, shape (2, 2)
    B : ndarray, shape (2, 1)
        ``x' = A x + B u(t - Td)`` with x = (force N, force rate N/s) and u
        the commanded acceleration (m/s^2).

    Notes
    -----
    Implements eq. (15) of seed 000 (eq. (16) of seed 001).
    """
    if not Ks > 0:
        raise ValueError(f"Ks must be > 0 N/m, found {Ks}")
    if not K2 >= 0:
        raise ValueError(f"K2 must be >= 0 1/s, found {K2}")
    return np.array([[0.0, 1.0], [0.0, -float(K2)]]), np.array([[0.0], [float(Ks)]])


def position_axis_model() -> tuple[np.ndarray, np.ndarray]:
    """Continuous model of one null-space position axis, the plant 1/s^2.

    Returns
    -------
    A : ndarray, shape (2, 2)
    B : ndarray, shape (2, 1)
        States (x m, x' m/s), input f_star (m/s^2).

    Notes
    -----
    Implements eq. (46) of seed 001; it is `force_axis_model` with Ks = 1
    and K2 = 0.
    """
    return force_axis_model(1.0, 0.0)


def deadtime_discretization(
    A: np.ndarray, B: np.ndarray, *, h: float, Td: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discretise ``x' = A x + B u(t - Td)`` with the delayed inputs as states.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, 1)
        Continuous model.
    h : float
        Sampling time (s), > 0.
    Td : float
        Deadtime (s), > 0; Td = (d-1) h + tau' with 0 < tau' <= h.

    Returns
    -------
    Phi_r : ndarray, shape (n + d, n + d)
    Gamma_r : ndarray, shape (n + d,)
    C_r : ndarray, shape (n + d,)
        ``x_r,k = Phi_r x_r,k-1 + Gamma_r u_k-1``, ``y_k = C_r x_r,k`` with
        ``x_r,k = [x_k, u_k-d, ..., u_k-1]``.

    Notes
    -----
    Implements eq. (17)-(26) of seed 000 (eq. (18)-(27) of seed 001). phi(t)
    and the integral of phi(s) B come from one matrix exponential of the
    block matrix [[A, B], [0, 0]] t, so the result holds for K2 = 0 (the
    closed form of eq. 27 divides by K2). For d = 1 the term Gamma_0 u_k-1
    multiplies the current input and goes into Gamma_r.
    """
    from scipy.linalg import expm  # lazy: a cached design needs no scipy.linalg

    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], 1)
    if not h > 0:
        raise ValueError(f"h must be > 0 s, found {h}")
    if not Td > 0:
        raise ValueError(f"Td must be > 0 s (0 < tau' <= h, eq. 19), found {Td}")
    n = A.shape[0]
    d = max(1, math.ceil(Td / h - 1e-9))
    tau_p = Td - (d - 1) * h

    def phi_gamma(t: float) -> tuple[np.ndarray, np.ndarray]:
        block = np.zeros((n + 1, n + 1))
        block[:n, :n], block[:n, n:] = A * t, B * t
        E = expm(block)
        return E[:n, :n], E[:n, n]

    Phi1, _ = phi_gamma(h)
    phi_rest, Gamma0 = phi_gamma(h - tau_p)
    _, int_tau = phi_gamma(tau_p)
    Gamma1 = phi_rest @ int_tau
    m = n + d
    Phi_r = np.zeros((m, m))
    Gamma_r = np.zeros(m)
    Phi_r[:n, :n] = Phi1
    Phi_r[:n, n] = Gamma1
    if d >= 2:
        Phi_r[:n, n + 1] = Gamma0
        for i in range(d - 1):
            Phi_r[n + i, n + i + 1] = 1.0
    else:
        Gamma_r[:n] = Gamma0
    Gamma_r[-1] = 1.0
    C_r = np.zeros(m)
    C_r[0] = 1.0
    return Phi_r, Gamma_r, C_r


def reference_poles(*, tau: float, h: float, n_dead: int) -> np.ndarray:
    """Closed-loop poles: a critically damped pair and n_dead poles at z = 0.

    Parameters
    ----------
    tau : float
        Closed-loop time constant (s), > 0.
    h : float
        Sampling time (s).
    n_dead : int
        Number of deadtime states (d).

    Returns
    -------
    ndarray, shape (2 + n_dead,)
        ``[exp(-h/tau), exp(-h/tau), 0, ..., 0]``.

    Notes
    -----
    Implements eq. (41)-(43) of seed 000 for zeta = 1, omega_n = 1/tau: the
    characteristic polynomial z^2 + a1 z + a2 with a1 = -2 exp(-h/tau),
    a2 = exp(-2 h/tau), times z^d.
    """
    if not tau > 0:
        raise ValueError(f"tau must be > 0 s, found {tau}")
    z = math.exp(-h / tau)
    return np.concatenate([[z, z], np.zeros(n_dead)])


def state_feedback_gain(Phi_r: np.ndarray, Gamma_r: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """State feedback L_r by Ackermann's formula.

    Parameters
    ----------
    Phi_r : ndarray, shape (m, m)
    Gamma_r : ndarray, shape (m,)
        Discrete model of `deadtime_discretization`.
    poles : ndarray, shape (m,)
        Desired eigenvalues of Phi_r - Gamma_r L_r.

    Returns
    -------
    ndarray, shape (m,)
        L_r.

    Notes
    -----
    Implements eq. (39)-(40) of seed 000 with `control.acker`.
    """
    import control  # lazy: a run whose designs are cached never imports python-control (1-2 s)

    Gamma_col = np.asarray(Gamma_r, dtype=float).reshape(-1, 1)
    W = control.ctrb(Phi_r, Gamma_col)
    if np.linalg.matrix_rank(W) < Phi_r.shape[0]:
        raise ValueError("the deadtime model (Phi_r, Gamma_r) is not reachable: check Ks > 0 and Td")
    return np.asarray(control.acker(Phi_r, Gamma_col, poles), dtype=float).ravel()


def augment(
    Phi_r: np.ndarray, Gamma_r: np.ndarray, C_r: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The AOB-1 model: x_r plus the active state p entering at the input.

    Parameters
    ----------
    Phi_r, Gamma_r, C_r : ndarray
        Shapes (m, m), (m,), (m,).

    Returns
    -------
    Phi_n : ndarray, shape (m + 1, m + 1)
        ``[[Phi_r, Gamma_r], [0, 1]]``.
    Gamma_n : ndarray, shape (m + 1,)
        ``[Gamma_r; 0]``.
    C_a : ndarray, shape (m + 1,)
        ``[C_r, 0]``.

    Notes
    -----
    Implements eq. (28), (33) and (37) of seed 000 (eq. (29), (34), (38) of
    seed 001).
    """
    m = Phi_r.shape[0]
    Phi_n = np.zeros((m + 1, m + 1))
    Phi_n[:m, :m], Phi_n[:m, m], Phi_n[m, m] = Phi_r, Gamma_r, 1.0
    return Phi_n, np.append(Gamma_r, 0.0), np.append(C_r, 0.0)


def steady_kalman_gain(
    Phi_n: np.ndarray, C_a: np.ndarray, Q: np.ndarray, R: float, *, named: Mapping[str, object] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state AOB filter gain K (eq. 34) and a-priori covariance P1.

    Parameters
    ----------
    Phi_n : ndarray, shape (m, m)
        Augmented open-loop matrix (eq. 37).
    C_a : ndarray, shape (m,)
        Output row (eq. 33).
    Q : ndarray, shape (m, m)
        System noise matrix Q_k (eq. 38).
    R : float
        Measurement noise R_k.
    named : mapping, optional
        The parameters the model came from, named in a DesignError (default: Q's diagonal and R).

    Returns
    -------
    K : ndarray, shape (m,)
        Filter gain ``P1 C^T (C P1 C^T + R)^-1`` of eq. (34).
    P1 : ndarray, shape (m, m)
        A-priori covariance, the fixed point of eq. (35)-(36).

    Notes
    -----
    Implements the steady state of eq. (34)-(36) of seed 000 with
    `control.dlqe`. python-control's dlqe returns the *predictor* gain
    ``L = Phi_n P1 C^T (C P1 C^T + R)^-1`` of the one-step estimator
    x_e[n+1] = A x_e[n] + L (y[n] - C x_e[n]) and the a-priori P1; the AOB
    update x_k = x_pred + K (y_k - C x_pred) needs the filter gain, computed
    here from P1 (so L = Phi_n K, which the tests check). The solution is
    checked in its Riccati equation (`controllers.riccati.dlqe`).
    """
    m = Phi_n.shape[0]
    C = np.asarray(C_a, dtype=float).reshape(1, m)
    if named is None:
        named = {"Q diagonal": np.diag(Q).tolist(), "R": float(R)}
    P1 = riccati.dlqe(Phi_n, C, Q, np.array([[float(R)]]), what="the steady Kalman gain (eq. 34-36)", named=named,
                      fix="the weights Q11, Qii, Qp and R, or a deadtime Td that is a vanishing fraction of the "
                          "period, span too many decades for double precision: bring them nearer each other")
    K = (P1 @ C.T).ravel() / ((C @ P1 @ C.T).item() + float(R))
    return K, P1


def riccati_step(
    P: np.ndarray, Phi_n: np.ndarray, C_a: np.ndarray, Q: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """One step of the AOB Kalman recursion, for a stack of axes.

    Parameters
    ----------
    P : ndarray, shape (..., m, m)
        Mean square error P_k-1 (a posteriori).
    Phi_n : ndarray, shape (..., m, m)
        Augmented open-loop matrix.
    C_a : ndarray, shape (m,)
        Output row, shared by the axes.
    Q : ndarray, shape (..., m, m)
        System noise matrix.
    R : ndarray, shape (...)
        Measurement noise.

    Returns
    -------
    K : ndarray, shape (..., m)
        Kalman gain K_k.
    P : ndarray, shape (..., m, m)
        P_k.

    Notes
    -----
    Implements eq. (34)-(36) of seed 000 (eq. (35)-(37) of seed 001) as the
    paper writes them: P1 = Phi P Phi^T + Q, K = P1 C^T (C P1 C^T + R)^-1,
    P = P1 - K C P1.
    """
    P1 = Phi_n @ P @ np.swapaxes(Phi_n, -1, -2) + Q
    P1C = P1 @ C_a
    K = P1C / (P1C @ C_a + R)[..., None]
    P_new = P1 - K[..., :, None] * (C_a @ P1)[..., None, :]
    return K, P_new


def adapt_feedback_gain(L_r: np.ndarray, *, Ks: np.ndarray, Ks_new: np.ndarray, n_core: int = 2) -> np.ndarray:
    """L_r for a new stiffness without re-running Ackermann.

    Parameters
    ----------
    L_r : ndarray, shape (..., m)
        Gain designed (or last adapted) for stiffness Ks.
    Ks, Ks_new : ndarray, shape (...)
        Old and new stiffness (N/m).
    n_core : int
        Number of core (non-deadtime) states.

    Returns
    -------
    ndarray, shape (..., m)
        The core gains times Ks / Ks_new; the deadtime gains unchanged.

    Notes
    -----
    Implements eq. (64)-(65) of seed 000. A stiffness change scales Gamma_0
    and Gamma_1 by Ks_new / Ks (eq. 61); in the coordinates x / (Ks_new/Ks)
    the model is the old one, so the closed-loop poles stay where they were.
    """
    ratio = np.asarray(Ks, dtype=float) / np.asarray(Ks_new, dtype=float)
    out = np.array(L_r, dtype=float)
    out[..., :n_core] *= np.asarray(ratio)[..., None]
    return out


#: steps of the Kalman recursion an AOB tabulates at most (`kalman_gain_table`)
KALMAN_TABLE_STEPS = 10000


@cached_design("controllers.aob.kalman_gain_table", version="1")
def kalman_gain_table(Phi_n: np.ndarray, C_a: np.ndarray, Q: np.ndarray, R: np.ndarray, *,
                      max_steps: int) -> tuple[np.ndarray, np.ndarray, bool]:
    """The gains K_0, K_1, ... of the AOB Kalman recursion from P0 = Q, until they settle.

    Parameters
    ----------
    Phi_n, C_a, Q, R : ndarray
        A stack of axes as for `riccati_step`: shapes (n, m, m), (m,), (n, m, m), (n,).
    max_steps : int
        Steps to run at most.

    Returns
    -------
    K : ndarray, shape (steps, n, m)
        K_k of step k (k = 0 is the first step's).
    P : ndarray, shape (n, m, m)
        The last P_k (to go on from when the recursion has not settled).
    settled : bool
        P_k repeated P_k-1 to the last bit: every later K_k is the last one.

    Notes
    -----
    Implements eq. (34)-(36) of seed 000 (eq. (35)-(37) of seed 001) by
    `riccati_step`, step after step as the straightforward AOB step runs it:
    the recursion depends on the design only, not on the measurements (P0 = Q,
    seed 000 Section 8.1). About 4 200 steps settle seed 001's Table I design
    at h = 0.7 ms; cached on disk by its arguments (`cosim.design_cache`).
    """
    P, gains = np.array(Q, dtype=float), []
    for _ in range(int(max_steps)):
        K, P_new = riccati_step(P, Phi_n, C_a, Q, R)
        gains.append(K)
        settled = bool(np.array_equal(P_new, P))
        P = P_new
        if settled:
            break
    return np.array(gains), P, settled


@dataclass(frozen=True)
class AxisDesign:
    """The design of one AOB axis (arrays are for one axis).

    Attributes: Phi_r (m, m), Gamma_r (m,), C_r (m,), L_r (m,), Phi_n,
    Gamma_n, C_a, Q (m+1 sized), R, K (steady filter gain, m+1), P1
    (steady a-priori covariance), n_core (2), d (deadtime states).
    """

    Phi_r: np.ndarray
    Gamma_r: np.ndarray
    C_r: np.ndarray
    L_r: np.ndarray
    Phi_n: np.ndarray
    Gamma_n: np.ndarray
    C_a: np.ndarray
    Q: np.ndarray
    R: float
    K: np.ndarray
    P1: np.ndarray
    n_core: int
    d: int


def aob_noise_matrix(*, Q11: float, Qii: float, Qp: float, n: int) -> np.ndarray:
    """Diagonal Q_k: Q11 for the first state, Qii for the others, Qp for p.

    Parameters
    ----------
    Q11, Qii, Qp : float
        Variances (units of the state squared), >= 0.
    n : int
        Size of the augmented state (m + 1).

    Returns
    -------
    ndarray, shape (n, n)

    Notes
    -----
    Implements eq. (38) and (59) of seed 000 (eq. (39) and Table I of seed 001).
    """
    q = np.full(n, float(Qii))
    q[0], q[-1] = float(Q11), float(Qp)
    if np.any(q < 0):
        raise ValueError(f"Q entries must be >= 0, found Q11={Q11}, Qii={Qii}, Qp={Qp}")
    return np.diag(q)


@cached_design("controllers.aob.design_axis", version="2", returns=AxisDesign)
def design_axis(
    *, Ks: float, K2: float, tau: float, h: float, Td: float, Q11: float, Qii: float, Qp: float, R: float
) -> AxisDesign:
    """Design one AOB axis: discretise, place poles, solve the Kalman gain.

    Parameters
    ----------
    Ks : float
        Design stiffness Ks,n (N/m); 1 for the position design.
    K2 : float
        Velocity feedback (1/s); 0 for the position design.
    tau : float
        Closed-loop time constant (s).
    h : float
        Sampling time (s).
    Td : float
        Deadtime (s).
    Q11, Qii, Qp : float
        Diagonal of the system noise matrix (eq. 38).
    R : float
        Measurement noise (eq. 34), > 0.

    Returns
    -------
    AxisDesign

    Notes
    -----
    Implements eq. (17)-(43) of seed 000: `deadtime_discretization`,
    `state_feedback_gain` for `reference_poles`, `augment`,
    `steady_kalman_gain`. The design is cached on disk by its arguments
    (`cosim.design_cache`); ``design_axis.__wrapped__`` always computes.
    """
    if not R > 0:
        raise ValueError(f"R must be > 0, found {R}")
    A, B = force_axis_model(Ks, K2)
    Phi_r, Gamma_r, C_r = deadtime_discretization(A, B, h=h, Td=Td)
    d = Phi_r.shape[0] - 2
    L_r = state_feedback_gain(Phi_r, Gamma_r, reference_poles(tau=tau, h=h, n_dead=d))
    Phi_n, Gamma_n, C_a = augment(Phi_r, Gamma_r, C_r)
    Q = aob_noise_matrix(Q11=Q11, Qii=Qii, Qp=Qp, n=Phi_n.shape[0])
    K, P1 = steady_kalman_gain(Phi_n, C_a, Q, R, named={"Td": f"{Td:g} s", "h": f"{h:g} s", "Q11": Q11,
                                                            "Qii": Qii, "Qp": Qp, "R": R})
    return AxisDesign(Phi_r, Gamma_r, C_r, L_r, Phi_n, Gamma_n, C_a, Q, float(R), K, P1, 2, d)


class StiffnessRLS:
    """Recursive least squares estimate of a spring, f = Ks x + c, per axis.

    Parameters
    ----------
    n : int
        Number of axes.
    forgetting : float
        Forgetting factor lambda in (0, 1].
    P0 : tuple of float
        Initial covariance diagonal for (Ks (N/m)^2, c N^2).
    P_max : float
        Bound on the trace of the covariance (keeps it from winding up when
        the position stops changing).
    Ks0 : float or ndarray
        Initial stiffness estimate (N/m).

    Notes
    -----
    Not an equation of the seeds: seed 000 Section 8.3 asks for an on-line
    stiffness estimate from force and position data ([6] of that paper) and
    leaves the method open. This is standard RLS with exponential forgetting
    on the regressor (x, 1); c = -Ks x_wall absorbs the unknown contact
    position. Only samples flagged as in contact update the estimate.
    """

    def __init__(
        self, n: int, *, forgetting: float = 0.995, P0: tuple[float, float] = (1e10, 1e6),
        P_max: float = 1e12, Ks0: float | np.ndarray = 0.0,
    ) -> None:
        if not 0 < forgetting <= 1:
            raise ValueError(f"forgetting must be in (0, 1], found {forgetting}")
        self.forgetting, self.P_max = float(forgetting), float(P_max)
        self.theta = np.zeros((n, 2))
        self.theta[:, 0] = Ks0
        self.P = np.zeros((n, 2, 2))
        self.P[:, 0, 0], self.P[:, 1, 1] = P0

    @property
    def Ks(self) -> np.ndarray:
        """Current stiffness estimates (N/m), shape (n,)."""
        return self.theta[:, 0]

    def update(self, f: np.ndarray, x: np.ndarray, in_contact: np.ndarray) -> np.ndarray:
        """Fold in one sample per axis; return the stiffness estimates (N/m).

        Parameters
        ----------
        f : ndarray, shape (n,)
            Measured force (N).
        x : ndarray, shape (n,)
            Measured position (m).
        in_contact : ndarray of bool, shape (n,)
            Axes whose sample is used.
        """
        for i, (fi, xi, use) in enumerate(zip(np.asarray(f, dtype=float).tolist(),
                                             np.asarray(x, dtype=float).tolist(),
                                             np.asarray(in_contact, dtype=bool).tolist())):
            if use:
                self.update_axis(i, fi, xi)
        return self.theta[:, 0]

    def update_axis(self, i: int, f: float, x: float) -> float:
        """Fold in one in-contact sample (f N, x m) of axis i, in plain floats; return its Ks estimate.

        The RLS step with regressor phi = (x, 1): P phi, gain = P phi / (lambda + phi' P phi),
        theta += gain (f - phi' theta), P = (P - gain (P phi)') / lambda, P scaled down to a
        trace of P_max at most. Each sum in the order of the vectorised form it replaced
        (tests/reference_controllers.py `ref_rls_update`), so the same bits.
        """
        P, th, lam = self.P[i], self.theta[i], self.forgetting
        (p00, p01), (p10, p11) = P.tolist()
        t0, t1 = th.tolist()
        q0, q1 = p00 * x + p01, p10 * x + p11  # P phi
        den = lam + (x * q0 + q1)
        g0, g1 = q0 / den, q1 / den
        err = f - (x * t0 + t1)
        Ks = t0 + g0 * err
        th[0], th[1] = Ks, t1 + g1 * err
        n00, n01 = (p00 - g0 * q0) / lam, (p01 - g0 * q1) / lam
        n10, n11 = (p10 - g1 * q0) / lam, (p11 - g1 * q1) / lam
        trace = n00 + n11
        scale = self.P_max / trace if trace > self.P_max else 1.0
        P[0, 0], P[0, 1], P[1, 0], P[1, 1] = n00 * scale, n01 * scale, n10 * scale, n11 * scale
        return Ks


_RICCATI_SOURCE = Path(__file__).with_name("_aob_riccati.c")
_RICCATI_MMAX = 16  # its MMAX: states of one axis (2 + d + 1)


class _StepContext(ctypes.Structure):
    """controllers/_aob_riccati.c's `aob_ctx`, field for field (its size checked at load)."""

    _fields_ = [("n", ctypes.c_long), ("m", ctypes.c_long), ("Wp", ctypes.c_void_p), ("Wo", ctypes.c_void_p),
                ("Z", ctypes.c_void_p), ("y", ctypes.c_void_p), ("pred", ctypes.c_void_p), ("O", ctypes.c_void_p)]


def _aob_library() -> ctypes.CDLL:
    """controllers/_aob_riccati.c compiled into the cache on first use (`cosim.native.checked_library`):
    aob_step (the step of every axis) and aob_riccati_step (`riccati_step` for one axis, in place)."""
    from cosim.native import checked_library

    p = ctypes.c_void_p
    return checked_library("aob-riccati", _RICCATI_SOURCE,
                           (("aob_riccati_step", (ctypes.c_long, p, p, p, p, ctypes.c_double, p), ctypes.c_long),
                            ("aob_step", (ctypes.POINTER(_StepContext), p), None)),
                           layout=("aob_ctx_size", _StepContext))


def _riccati_step_c():
    """controllers/_aob_riccati.c's aob_riccati_step (`riccati_step` for one axis, in place)."""
    return _aob_library().aob_riccati_step


def _axis_floats(value: Any, n: int) -> list[float]:
    """A port's value (a float or n values; one value for all n) as n plain floats."""
    if isinstance(value, float):
        return [value] * n
    out = np.asarray(value, dtype=float).reshape(-1).tolist()
    return out * n if len(out) == 1 else out


class AOB(Controller):
    """AOB-1 force (or position) control of ``axes`` unit-mass Cartesian axes.

    Ports (n = ``axes``; size-1 ports carry floats)
    -----
    mode ``force`` (seed 000, seed 001 task space):
      inputs: f (N, n) measured contact force, positive when the axis pushes
      into the environment; v (m/s, n) axis velocity, present if any K2 != 0;
      x (m, n) axis position, read only if ``adapt``; f_d (N, n) desired force,
      present if ``f_d_input`` (else the parameter ``f_d``).
      outputs: a (m/s^2, n) commanded acceleration f_star of the unit-mass
      axis, ``u - K2 v`` (seed 001 eq. 40), to feed
      `controllers.feedback_linearization.linearizing_force`; u (m/s^2, n)
      the AOB command of eq. (30) alone, for a plant whose own inner loop
      applies the damping K2 (eq. 14 exactly); F (N, n) the command force of
      an axis of inertia ``mass`` in contact, ``mass a + f_hat`` (seed 001
      eq. 12 for one mass with V = g = 0: the environment's push back, -f,
      is cancelled with its estimate), to drive a mass plant directly;
      f_hat (N, n) the AOB force estimate (the F_e_hat of seed 001 eq. 40);
      p_hat (m/s^2, n) the active state; Ks_hat (N/m, n) the stiffness in use.
    mode ``position`` (seed 001 null space, plant 1/s^2, eq. 44-46):
      inputs: x (m, n), x_d (m, n) if ``f_d_input`` (else parameter ``f_d`` is
      the position set-point, m); v (m/s, n) if K2 != 0.
      outputs: a (m/s^2, n), u (m/s^2, n), F = mass a (N, n), x_hat (m, n),
      p_hat (m/s^2, n).

    Notes
    -----
    Implements eq. (28)-(43) and (64)-(65) of seed 000 and eq. (29)-(40) and
    (44)-(46) of seed 001. Per step: prediction with the open-loop augmented
    model and the applied command (equal to the closed-loop prediction of
    eq. 31 when u is the AOB's own), correction with K_k from eq. (34)-(36)
    (``kalman: online``) or its steady state (``kalman: steady``), command
    ``u = L_r1 f_d - [L_r 1] x_hat``. The deadtime Td is not in the
    controller: the scenario must put it between controller and plant (links
    of Td/h steps on top of the zero-order hold). With ``adapt`` the
    stiffness comes from `StiffnessRLS` on (f, x) in contact (|f| >
    f_contact), clipped to [Ks, Ks_max]; the nominal Ks in free space. When
    it moves by more than ``adapt_tol`` (relative), L_r is rescaled by eq.
    (65) and Gamma_0, Gamma_1 in Phi_r by eq. (61); the controller never sees
    the environment's true stiffness. With ``kalman: steady`` the gains K are
    not re-solved on adaptation (use ``online`` for the paper's scheme).
    """

    parameters = (
        Param("axes", 1, "", "number of Cartesian axes n", integer=True, at_least=1, at_most=100),
        Param("mode", "force", "", "force (seed 000 plant Ks/(s(s+K2))) or position (seed 001 1/s^2)"),
        Param("Ks", 100.0, "N/m", "design (nominal, free-space) stiffness Ks,n; scalar or per axis", above=0),
        Param("K2", None, "1/s", "velocity feedback of the unit-mass axis; scalar or per axis", at_least=0),
        Param("tau", None, "s", "closed-loop time constant; scalar or per axis", above=0),
        Param("Td", None, "s", "deadtime between command and measurement, beyond the zero-order hold", above=0),
        Param("Q11", None, "", "Q entry of the first state (force N^2 or position m^2)", at_least=0),
        Param("Qii", None, "", "Q entries of the other x_r states", at_least=0),
        Param("Qp", None, "", "Q entry of the active state p", at_least=0),
        Param("R", None, "", "measurement noise variance (N^2 or m^2)", above=0),
        Param("kalman", "online", "", "online (eq. 34-36 every step, P0 = Q) or steady"),
        Param("f_d", 0.0, "N", "desired force (position mode: set-point, m); scalar or per axis"),
        Param("f_d_input", False, "", "take the desired force from the input port f_d (x_d)"),
        Param("adapt", False, "", "on-line stiffness estimation and adaptation (needs input x)"),
        Param("forgetting", 0.995, "", "RLS forgetting factor", above=0, at_most=1),
        Param("f_contact", 0.5, "N", "force above which an axis counts as in contact", at_least=0),
        Param("Ks_max", 1e5, "N/m", "upper clip of the stiffness estimate", above=0),
        Param("adapt_tol", 0.05, "", "relative stiffness change that triggers an eq. 65 update", at_least=0),
        Param("mass", 1.0, "kg", "axis inertia for the output F (the Lambda of a one-mass axis)", above=0),
    )

    def reset(self, params: Mapping[str, Any], *, dt: float) -> None:
        p = self.merged_params(params)
        n = int(p["axes"])
        mode = p["mode"]
        if mode not in ("force", "position"):
            raise ValueError(f"mode must be 'force' or 'position', found {mode!r}")
        if mode == "position":
            if "Ks" in params:
                raise ValueError("Ks has no meaning in position mode: the plant is 1/s^2 (seed 001 eq. 44)")
            if p["adapt"]:
                raise ValueError("adapt needs mode 'force': stiffness adaptation acts on the force loop")
            p["Ks"] = 1.0
        if p["kalman"] not in ("online", "steady"):
            raise ValueError(f"kalman must be 'online' or 'steady', found {p['kalman']!r}")

        def per_axis(name: str) -> np.ndarray:
            value = np.asarray(p[name], dtype=float)
            try:
                return np.array(np.broadcast_to(value, (n,)), dtype=float)
            except ValueError:
                raise ValueError(f"{name} must be a scalar or a list of {n} values, found {p[name]!r}")

        Ks, K2, tau = per_axis("Ks"), per_axis("K2"), per_axis("tau")
        Q11, Qii, Qp, R = per_axis("Q11"), per_axis("Qii"), per_axis("Qp"), per_axis("R")
        designs = [
            design_axis(Ks=Ks[i], K2=K2[i], tau=tau[i], h=dt, Td=float(p["Td"]),
                        Q11=Q11[i], Qii=Qii[i], Qp=Qp[i], R=R[i])
            for i in range(n)
        ]
        self.designs = tuple(designs)
        stack = lambda name: np.stack([getattr(d, name) for d in designs])  # noqa: E731
        self.Phi_n, self.Gamma_n = stack("Phi_n"), stack("Gamma_n")
        self.C_a = designs[0].C_a
        self.Q, self.R = stack("Q"), R
        self.L = np.concatenate([stack("L_r"), np.ones((n, 1))], axis=1)  # [L_r 1], eq. (30)
        self.K = stack("K")
        self.P = self.Q.copy()  # P0 = Q (seed 000 Section 8.1)
        self.m = self.Phi_n.shape[1]
        self.n_core = designs[0].n_core
        self.x_hat = np.zeros((n, self.m))
        self.u_prev = np.zeros(n)
        self.K2 = K2
        self.Ks_design = Ks.copy()
        self.Ks_now = Ks.copy()
        self.f_d = per_axis("f_d")
        self.online = p["kalman"] == "online"
        self.mode, self.n = mode, n
        self.f_d_input, self.adapt = bool(p["f_d_input"]), bool(p["adapt"])
        self.use_v = bool(np.any(K2 != 0))
        self.f_contact, self.Ks_max = float(p["f_contact"]), float(p["Ks_max"])
        self.adapt_tol = float(p["adapt_tol"])
        self.mass = per_axis("mass")
        self.rls = StiffnessRLS(n, forgetting=float(p["forgetting"]), Ks0=Ks) if self.adapt else None
        self._pred = np.zeros((n, self.m))  # the reference step's (tests/reference_controllers.py)
        self._K_settled = False  # P_k == P_k-1: K_k no longer changes (see step)

        y, yu = ("f", "N") if mode == "force" else ("x", "m")
        ref = "f_d" if mode == "force" else "x_d"
        inputs = [Port(y, n, yu)]
        if self.use_v:
            inputs.append(Port("v", n, "m/s"))
        if mode == "force":
            inputs.append(Port("x", n, "m"))
        if self.f_d_input:
            inputs.append(Port(ref, n, yu))
        self.inputs = tuple(inputs)
        self._y, self._ref = y, ref
        self._hat = "f_hat" if mode == "force" else "x_hat"
        outputs = [Port("a", n, "m/s2"), Port("u", n, "m/s2"), Port("F", n, "N"),
                   Port(self._hat, n, yu), Port("p_hat", n, "m/s2")]
        if mode == "force":
            outputs.append(Port("Ks_hat", n, "N/m"))
        self.outputs = tuple(outputs)
        # the fast step's state: Z = [x_hat (axis after axis) | u_prev | f_d | v]; x_hat and u_prev are
        # views of it (the reference step writes them in place)
        m, nm = self.m, n * self.m
        self._Z = np.zeros(nm + 3 * n)
        self.x_hat = self._Z[:nm].reshape(n, m)
        self.u_prev = self._Z[nm:nm + n]
        self._Z[nm + n:nm + 2 * n] = self.f_d
        self._fd, self._v = self._Z[nm + n:nm + 2 * n], self._Z[nm + 2 * n:]
        self._pred_flat = np.zeros(nm)
        self._O = np.zeros(3 * n)  # [u, a, F]
        self._step_k = 0
        self._K_table, self._P_after = np.zeros((0, n, m)), None
        if self.online:
            table, P_last, settled = kalman_gain_table(self.Phi_n, self.C_a, self.Q, self.R,
                                                       max_steps=KALMAN_TABLE_STEPS)
            self._K_table = np.ascontiguousarray(table, dtype=float)
            self._P_after = None if settled else P_last
        # axes whose recursion runs in the step (their Phi_n was adapted; all axes once an unsettled
        # table has run out): their rows of P are theirs, the other axes' K_k come from the table
        self._run: list[int] = []
        self._K_run = np.zeros((n, m))
        # the C step reads K_k at an address: the table's entry k, _K_run's or the steady K's
        self.K = np.ascontiguousarray(self.K, dtype=float)
        self._K_addr, self._K_run_addr = self.K.ctypes.data, self._K_run.ctypes.data
        self._table_addr, self._table_stride = self._K_table.ctypes.data, n * m * self._K_table.itemsize
        self._lib = _aob_library()
        self._y_in = np.zeros(n)
        c = self._step_ctx = _StepContext()
        c.n, c.m = n, m
        c.Z, c.y, c.pred, c.O = (a.ctypes.data for a in (self._Z, self._y_in, self._pred_flat, self._O))
        self._step_ref = ctypes.byref(c)
        self._riccati_args = None
        if self.online and self.adapt and m <= _RICCATI_MMAX:  # aob_riccati_step's arguments per axis (in place)
            self.P, self.Phi_n, self.Q = (np.ascontiguousarray(a) for a in (self.P, self.Phi_n, self.Q))
            self.C_a = np.ascontiguousarray(self.C_a, dtype=float)
            ptr = lambda a, i: a.ctypes.data + i * a.strides[0]  # noqa: E731
            self._riccati_args = [(m, ptr(self.P, i), ptr(self.Phi_n, i), self.C_a.ctypes.data, ptr(self.Q, i),
                                   float(R[i]), ptr(self._K_run, i)) for i in range(n)]
            self._riccati_c = _riccati_step_c()
        self._Ks_design_f, self._Ks_now_f = Ks.tolist(), Ks.tolist()
        self._build_maps()

    def _build_maps(self) -> None:
        """The fast step's matrices from Phi_n, Gamma_n, L, K2 and mass (reset, and after an adaptation).

        Wp: pred = Phi_n x_hat + Gamma_n u_prev (eq. 28/31) for all axes from Z's first n (m + 1).
        Wo: [u, a, F] from Z: u = L_r1 f_d - [L_r 1] x_hat (eq. 30), a = u - K2 v (seed 001 eq. 40),
        F = mass a (+ f_hat in force mode).
        """
        n, m = self.n, self.m
        nm = n * m
        Wp = np.zeros((nm, nm + n))
        Wo = np.zeros((3 * n, nm + 3 * n))
        for i in range(n):
            rows = slice(i * m, (i + 1) * m)
            Wp[rows, rows] = self.Phi_n[i]
            Wp[rows, nm + i] = self.Gamma_n[i]
            Wo[i, rows] = -self.L[i]
            Wo[i, nm + n + i] = self.L[i, 0]
            Wo[n + i] = Wo[i]
            Wo[n + i, nm + 2 * n + i] = -self.K2[i] if self.use_v else 0.0
            Wo[2 * n + i] = self.mass[i] * Wo[n + i]
            if self.mode == "force":
                Wo[2 * n + i, i * m] += 1.0
        self._Wp, self._Wo = Wp, Wo
        self._step_ctx.Wp, self._step_ctx.Wo = Wp.ctypes.data, Wo.ctypes.data
        O = self._O
        self._o = {"a": O[n:2 * n], "u": O[:n], "F": O[2 * n:], self._hat: self.x_hat[:, 0],
                   "p_hat": self.x_hat[:, -1]}
        if self.mode == "force":
            self._o["Ks_hat"] = self.Ks_now.copy()

    def _gain(self) -> np.ndarray:
        """K_k of this step: the design's (steady), the tabulated recursion's, or the recursion run now.

        The recursion (eq. 34-36) depends on Phi_n alone, not on the measurements: the axes whose
        Phi_n is still the design's take K_k from the table of reset (`kalman_gain_table`), the axes
        in ``_run`` (adapted, eq. 61) run the recursion on their own rows of P and K, in C
        (controllers/_aob_riccati.c, `riccati_step`'s operations in index order: equal to rounding).
        """
        if not self.online or self._K_settled:
            return self.K
        k = self._step_k
        self._step_k = k + 1
        table, run = self._K_table, self._run
        if k < len(table):
            base, base_addr = table[k], self._table_addr + k * self._table_stride
        elif self._P_after is not None and len(run) < self.n:  # the table ran out unsettled: all axes go on
            idle = [i for i in range(self.n) if i not in run]
            self.P[idle] = self._P_after[idle]
            run[:] = range(self.n)
            base = None
        else:
            base, base_addr = table[-1], self._table_addr + (len(table) - 1) * self._table_stride
        if not run:
            if k + 1 >= len(table) and self._P_after is None:
                self._K_settled = True
            self.K, self._K_addr = base, base_addr
            return base
        K = self._K_run
        if base is not None:
            K[:] = base
        settled = True
        if self._riccati_args is not None:
            step, args = self._riccati_c, self._riccati_args
            for i in run:  # one axis at a time, in place on its rows of P and K
                if step(*args[i]) != 1:
                    settled = False
        else:  # more states than the C step takes (Td beyond 13 h): numpy, the same products per axis
            P = self.P
            for i in run:
                K[i], P_i = riccati_step(P[i], self.Phi_n[i], self.C_a, self.Q[i], self.R[i])
                if settled and not np.array_equal(P_i, P[i]):
                    settled = False
                P[i] = P_i
        self._K_settled = settled and (base is None or (self._P_after is None and k + 1 >= len(table)))
        self.K, self._K_addr = K, self._K_run_addr
        return K

    def _recursion_state(self, i: int) -> np.ndarray:
        """P_k-1 of axis i at this step, by the design's recursion from P0 = Q (as the table's)."""
        P, Phi, Q, R = self.Q[i], self.Phi_n[i], self.Q[i], self.R[i]
        for _ in range(min(self._step_k, len(self._K_table))):
            _, P = riccati_step(P, Phi, self.C_a, Q, R)
        return P

    def _adapt_stiffness(self, f: list[float], x: list[float]) -> None:
        """Eq. (61) and (65) of seed 000 for axes whose stiffness estimate moved, in plain floats.

        f, x: the axes' measured force (N) and position (m). An axis is in contact when |f| >
        f_contact; its RLS estimate, clipped to [Ks, Ks_max], is the target stiffness, the design's
        Ks out of contact. An axis whose target is more than adapt_tol from the stiffness in use is
        rescaled (`_rescale`).
        """
        moved = []
        f_contact, tol, Ks_max, rls = self.f_contact, self.adapt_tol, self.Ks_max, self.rls
        for i, (fi, Ks_now, Ks_design) in enumerate(zip(f, self._Ks_now_f, self._Ks_design_f)):
            if abs(fi) > f_contact:
                target = min(max(rls.update_axis(i, fi, x[i]), Ks_design), Ks_max)  # np.clip's order
            else:
                target = Ks_design
            if abs(target - Ks_now) > tol * Ks_now:
                moved.append((i, target))
        if moved:
            self._rescale(moved)

    def _rescale(self, moved: list[tuple[int, float]]) -> None:
        """L_r by eq. (65) and Gamma_0, Gamma_1 in Phi_n by eq. (61) for the (axis, new Ks) in moved."""
        if self.online:
            for i, _ in moved:
                if i not in self._run:
                    self.P[i] = self._recursion_state(i)
                    self._run.append(i)
            self._run.sort()
        Ks_new = self.Ks_now.copy()
        for i, target in moved:
            Ks_new[i] = target
        self._rescale_design(Ks_new)
        self._Ks_now_f = Ks_new.tolist()
        self._K_settled = False  # the recursion goes on with the new Phi_n
        self._build_maps()

    def _rescale_design(self, Ks_new: np.ndarray) -> None:
        """The design for the stiffnesses `Ks_new`: eq. (61) and (64)-(65) of seed 000 (the gain
        `adapt_feedback_gain`, Gamma_1 and Gamma_0 scaled by Ks_new / Ks)."""
        self.L = adapt_feedback_gain(self.L, Ks=self.Ks_now, Ks_new=Ks_new, n_core=self.n_core)
        nc = self.n_core
        # Gamma_1 and Gamma_0 (columns nc, nc+1 of the core rows) scale with Ks (eq. 61)
        # (for d = 1 column nc+1 is the p column, whose core rows hold Gamma_0, as does Gamma_n)
        scale = Ks_new / self.Ks_now
        self.Phi_n[:, :nc, nc:nc + 2] *= scale[:, None, None]
        self.Gamma_n[:, :nc] *= scale[:, None]
        self.Ks_now = Ks_new

    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        """Eq. (28)-(40) of seed 000 for every axis at once (see the class Notes).

        Two matrix products over all axes (`_build_maps`) around the correction:
        pred = Wp [x_hat; u_prev], x_hat = pred + K_k (y - C pred) (eq. 32),
        [u, a, F] = Wo [x_hat; u_prev; f_d; v], in C (controllers/_aob_riccati.c's aob_step,
        on this controller's arrays in place). K_k comes from the recursion
        tabulated in reset (`kalman_gain_table`; with ``adapt`` an adapted axis runs it
        each step on its own rows of P, as an adaptation changes its Phi_n, `_gain`). The result equals
        the straightforward step (tests/reference_controllers.py) up to rounding:
        the products sum in another order (index order, not BLAS's). Vector outputs are this controller's
        own arrays, overwritten by the next step.
        """
        n = self.n
        y = inputs[self._y]
        if self.adapt:
            self._adapt_stiffness(_axis_floats(y, n), _axis_floats(inputs["x"], n))
        if self.f_d_input:
            self._fd[:] = inputs[self._ref]
        if self.use_v:
            self._v[:] = inputs["v"]
        self._y_in[:] = y
        self._gain()
        self._lib.aob_step(self._step_ref, self._K_addr)  # eq. (28/31), (32), (30), (40)
        O, x_hat = self._O, self.x_hat
        if n == 1:
            u, a, F = O.tolist()
            out = {"a": a, "u": u, "F": F, self._hat: float(x_hat[0, 0]), "p_hat": float(x_hat[0, -1])}
            if self.mode == "force":
                out["Ks_hat"] = float(self.Ks_now[0])
            return out
        return self._o
