"""Hybrid position/force control on a flexible environment (seed 003).

Index: `position_loop`, `torque_plant`, `reference_model`, `reference_model_matrices`, `sac_gain_update`,
`decoupling_acceleration`, `decoupling_force`, `SACHybrid`, `ConventionalHybrid`.

The end-effector slides along a flexible beam whose dynamics, seen from the
robot, is a position-varying rotational inertia/damping/stiffness about the
beam's root (eq. 1). With the contact coordinates x_c (distance along the
beam) and theta (beam angle), x = x_c (cos theta, sin theta) (eq. 3), the
nonlinear feedback of eq. (6) turns the robot into

    m1 x_c'' = u1                          (eq. 7)
    m2 theta'' = u2 - x_c f_int_yc         (eq. 8)

`position_loop` designs u1 by LQR (eq. 9-15); the torque x_c f_int_yc is then
controlled through u2, either by simple adaptive control following a
reference model equal to the position loop (`SACHybrid`, eq. 16-25) or by the
conventional PI force loop (`ConventionalHybrid`).

The robot is modelled at the end-effector as a point mass (A(x) = mass I,
p = 0 in eq. 2): output F. For a joint-space robot, the output a (the
commanded tool acceleration) and f_hat feed an operational-space layer
(controllers.opspace with command f_star and use_f_hat), which supplies
A(x), p(x, x') and the F_int term of eq. (6) from the robot's own model.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from cosim.controller import Controller, Param, Port
from cosim.design_cache import cached_design
from controllers import riccati

if TYPE_CHECKING:       # annotations only: the design functions import python-control themselves
    import control


@cached_design("controllers.hybrid.position_loop", version="2")
def position_loop(*, m1: float = 1.0, Q: np.ndarray | None = None, R: float = 1.0
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """LQR state feedback of the position loop m1 x_c'' = u1.

    Parameters
    ----------
    m1 : float
        Desired inertia along the beam, kg (the paper sets 1).
    Q : ndarray, shape (2, 2), optional
        State weight (default identity, as in the paper).
    R : float
        Input weight (default 1, as in the paper).

    Returns
    -------
    K : ndarray, shape (2,)
        u1 = -K (x_x - x_x^d), x_x = (x_c, x_c').
    P : ndarray, shape (2, 2)
        Solution of the Riccati equation (13).
    A, b : ndarray, shapes (2, 2), (2,)
        The loop's model (eq. 10).

    Notes
    -----
    Implements eq. (9)-(14) of seed 003 through `control.lqr`, the solution
    checked in its equation (`controllers.riccati.lqr`). Cached on disk by
    its arguments (`cosim.design_cache`).
    """
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([[0.0], [1.0 / m1]])
    Q = np.eye(2) if Q is None else np.asarray(Q, dtype=float)
    K, P = riccati.lqr(A, b, Q, np.array([[R]]), what="the position loop's LQR gain (eq. 13)",
                       named={"m1": float(m1), "Q": Q.tolist(), "R": float(R)},
                       fix="m1, Q and R span too many decades for double precision: bring them nearer each other")
    return np.asarray(K).ravel(), np.asarray(P), A, b.ravel()


def torque_plant(*, I: float, d: float, k: float, m2: float) -> control.StateSpace:
    """The torque loop from u2 to y_a = x_c f_int_yc, for frozen beam parameters.

    Parameters
    ----------
    I, d, k : float
        Beam inertia (kg.m2), damping (N.m.s/rad), stiffness (N.m/rad) at x_c.
    m2 : float
        Desired rotational inertia of the decoupled robot, kg.m2.

    Returns
    -------
    control.StateSpace
        State (theta, theta'); A = [[0, 1], [-k, -d]]/(m2+I) below the first
        row, b = (0, 1/(m2+I)), c = m2 (k, d)/(m2+I), d = I/(m2+I).

    Notes
    -----
    Implements eq. (16)-(17) of seed 003 (eq. 1 and 8 combined).
    """
    import control

    s = m2 + I
    A = np.array([[0.0, 1.0], [-k / s, -d / s]])
    return control.ss(A, [[0.0], [1.0 / s]], [[m2 * k / s, m2 * d / s]], [[I / s]])


def reference_model(K: np.ndarray, A: np.ndarray, b: np.ndarray, *, dt: float) -> control.StateSpace:
    """The SAC reference model: the closed position loop, discretised (ZOH).

    Parameters
    ----------
    K, A, b : ndarray
        From `position_loop`.
    dt : float
        Period, s.

    Returns
    -------
    control.StateSpace
        Discrete x_m[k+1] = A_m x_m[k] + b_m u_m, y_m = c_m x_m, whose
        transfer function equals the position loop's G_x (eq. 15) from
        x_c^d to x_c.

    Notes
    -----
    Implements eq. (19)-(21) of seed 003.
    """
    import control

    b = b.reshape(2, 1)
    Acl = A - b @ K.reshape(1, 2)
    cont = control.ss(Acl, b * K[0], [[1.0, 0.0]], [[0.0]])
    return control.c2d(cont, dt, method="zoh")


@cached_design("controllers.hybrid.reference_model_matrices", version="1")
def reference_model_matrices(K: np.ndarray, A: np.ndarray, b: np.ndarray, *, dt: float
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`reference_model` as arrays (A_m, b_m, c_m), cached on disk by its arguments.

    Parameters
    ----------
    K, A, b : ndarray
        From `position_loop`.
    dt : float
        Period, s.

    Returns
    -------
    A_m : ndarray, shape (2, 2)
    b_m, c_m : ndarray, shape (2,)
        x_m[k+1] = A_m x_m[k] + b_m u_m, y_m = c_m x_m.

    Notes
    -----
    Implements eq. (19)-(21) of seed 003; a run whose reference model is
    cached does not import python-control (`cosim.design_cache`).
    """
    ref = reference_model(K, A, b, dt=dt)
    return np.asarray(ref.A, dtype=float), np.asarray(ref.B, dtype=float).ravel(), np.asarray(ref.C, dtype=float).ravel()


def sac_gain_update(k: np.ndarray, e_y: float, omega: np.ndarray, Gamma: np.ndarray, dt: float, *,
                    sigma: float = 0.0) -> np.ndarray:
    """One period of the adaptive gain law k' = -Gamma e_y omega - sigma k.

    Parameters
    ----------
    k : ndarray, shape (4,)
        Adaptive gains (k_e, k_x1, k_x2, k_u).
    e_y : float
        Output error y_a - y_m, N.m.
    omega : ndarray, shape (4,)
        (e_y, x_m1, x_m2, u_m): N.m, N.m, N.m/s, N.m.
    Gamma : ndarray, shape (4, 4)
        Positive definite adaptation weights.
    dt : float
        Period, s (forward Euler).
    sigma : float
        Leakage (sigma-modification), 1/s. 0 gives eq. (25) exactly; seed 003
        has none.

    Returns
    -------
    ndarray, shape (4,)

    Notes
    -----
    Implements eq. (25) of seed 003; the sigma term is the standard SAC
    leakage (Kaufman, Bar-Kana and Sobel 1994), not in the paper.
    """
    return k - dt * (e_y * (Gamma @ omega) + sigma * k)


def decoupling_acceleration(x_c: float, theta: float, xc_dot: float, theta_dot: float, u: np.ndarray,
                            f_yc: float, *, m1: float, m2: float) -> np.ndarray:
    """End-effector acceleration that decouples the robot into eq. (7)-(8).

    Parameters
    ----------
    x_c, theta : float
        Contact distance along the beam (m) and beam angle (rad).
    xc_dot, theta_dot : float
        Their rates, m/s and rad/s.
    u : ndarray, shape (2,)
        New inputs (u1 in N, u2 in N.m).
    f_yc : float
        Normal contact force the robot exerts on the beam, N.
    m1, m2 : float
        Desired inertias (kg, kg.m2).

    Returns
    -------
    ndarray, shape (2,)
        a = J_theta M_d^-1 (u - (0, x_c f_yc)) + J_theta' (x_c', theta'), m/s2,
        in the beam plane (along the beam, pressing direction).

    Notes
    -----
    Implements the bracket of eq. (6) of seed 003, with eq. (4)-(5).
    """
    e = np.array([np.cos(theta), np.sin(theta)])
    n = np.array([-np.sin(theta), np.cos(theta)])
    acc = np.array([u[0] / m1, (u[1] - x_c * f_yc) / m2])
    J = np.column_stack([e, x_c * n])
    Jdot_qdot = 2.0 * xc_dot * theta_dot * n - x_c * theta_dot**2 * e
    return J @ acc + Jdot_qdot


def decoupling_force(x_c: float, theta: float, xc_dot: float, theta_dot: float, u: np.ndarray,
                     f_yc: float, F_int: np.ndarray, *, mass: float, m1: float, m2: float) -> np.ndarray:
    """Cartesian driving force that decouples the robot into eq. (7)-(8).

    Parameters
    ----------
    x_c, theta, xc_dot, theta_dot, u, f_yc, m1, m2
        As `decoupling_acceleration`.
    F_int : ndarray, shape (2,)
        Force the robot exerts on the environment, beam plane, N.
    mass : float
        End-effector mass, kg: A(x) = mass I, p = 0.

    Returns
    -------
    ndarray, shape (2,)
        F = A(x) a + p(x, x') + F_int, N (eq. 6 of seed 003).
    """
    return mass * decoupling_acceleration(x_c, theta, xc_dot, theta_dot, u, f_yc, m1=m1, m2=m2) + F_int


class _Hybrid(Controller):
    """Shared part of seed 003's hybrid controllers: ports, eq. (6) and the LQR position loop."""

    common = (
        Param("mass", 5.0, "kg", "end-effector mass assumed by the decoupling (A(x) = mass I)", above=0),
        Param("m1", 1.0, "kg", "desired inertia along the beam (the paper sets 1)", above=0),
        Param("m2", 0.5, "kg.m2", "desired rotational inertia about the beam root (not in the paper; see docs)",
              above=0),
        Param("x_c_d", 0.2, "m", "desired contact position along the beam"),
        Param("f_d", 20.0, "N", "desired normal contact force"),
        Param("origin", (0.0, 0.0, 0.0), "m", "beam root (the rotation centre of eq. 1-3), world frame"),
        Param("along", (1.0, 0.0, 0.0), "", "unit vector along the undeflected beam, world frame"),
        Param("press", (0.0, 1.0, 0.0), "", "unit vector in which the robot presses on the beam, world frame"),
    )

    def reset(self, params: Mapping[str, Any], *, dt: float) -> None:
        p = self.merged_params(params)
        self.mass, self.m1, self.m2 = float(p["mass"]), float(p["m1"]), float(p["m2"])
        self.x_c_d, self.f_d, self.dt = float(p["x_c_d"]), float(p["f_d"]), dt
        self.K, self.P_riccati, self.A_x, self.b_x = position_loop(m1=self.m1)
        self.origin = np.asarray(p["origin"], dtype=float).reshape(3)
        along, press = (np.asarray(p[k], dtype=float).reshape(3) for k in ("along", "press"))
        if abs(np.linalg.norm(along) - 1) > 1e-9 or abs(np.linalg.norm(press) - 1) > 1e-9 or abs(along @ press) > 1e-9:
            raise ValueError(f"along {along.tolist()} and press {press.tolist()} must be orthonormal")
        self.R = np.vstack([along, press, np.cross(along, press)])  # world -> (beam, press, normal)
        self.z_hold = None
        self.inputs = (Port("x", 3, "m"), Port("v", 3, "m/s"),
                       Port("F_env", 3, "N", "force of the environment on the tool, world frame"))
        self.outputs = (Port("F", 3, "N"), Port("a", 3, "m/s2"), Port("f_hat", 3, "N"), Port("x_c", 1, "m"),
                        Port("f_n", 1, "N"), Port("torque", 1, "N.m"))
        self._reset_force_loop(p)

    def _reset_force_loop(self, p: Mapping[str, Any]) -> None:
        raise NotImplementedError

    def _u2(self, y_a: float, x_c: float, f_n: float) -> float:
        raise NotImplementedError

    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        R = self.R
        r = R @ (np.asarray(inputs["x"], dtype=float).reshape(3) - self.origin)
        w = R @ np.asarray(inputs["v"], dtype=float).reshape(3)
        F_env = np.asarray(inputs["F_env"], dtype=float).reshape(3)
        F_int = -(R @ F_env)[:2]  # force the robot exerts on the beam, beam plane
        x_c, theta = float(np.hypot(r[0], r[1])), float(np.arctan2(r[1], r[0]))
        e = np.array([np.cos(theta), np.sin(theta)])
        n = np.array([-np.sin(theta), np.cos(theta)])
        xc_dot, theta_dot = float(e @ w[:2]), float(n @ w[:2]) / x_c
        f_n = float(n @ F_int)  # f_int_yc
        y_a = x_c * f_n
        u1 = -float(self.K @ (np.array([x_c, xc_dot]) - np.array([self.x_c_d, 0.0])))  # eq. (11)
        u2 = self._u2(y_a, x_c, f_n)
        a_plane = decoupling_acceleration(x_c, theta, xc_dot, theta_dot, np.array([u1, u2]), f_n,
                                          m1=self.m1, m2=self.m2)
        if self.z_hold is None:
            self.z_hold = r[2]
        a_normal = -float(self.K @ np.array([r[2] - self.z_hold, w[2]]))  # out of the plane: hold (ours)
        a = R.T @ np.array([a_plane[0], a_plane[1], a_normal])
        out = {"F": self.mass * a - F_env, "a": a, "f_hat": -F_env, "x_c": x_c, "f_n": f_n, "torque": y_a}
        out.update(self._extra_outputs())
        return out

    def _extra_outputs(self) -> dict[str, Any]:
        return {}


class SACHybrid(_Hybrid):
    """Adaptive hybrid control: LQR position loop and SAC torque loop, seed 003 Fig. 3-4.

    Ports
    -----
    inputs: x (3, m), v (3, m/s): tool position and velocity, world frame;
    F_env (3, N): force of the environment on the tool, world frame (the
    beam FMU's F[1..3]).
    outputs: F (3, N): driving force of eq. (6) for a point-mass tool
    (F = mass a - F_env); a (3, m/s2): the commanded tool acceleration, for
    an operational-space layer that linearises the robot (opspace's f_star);
    f_hat (3, N): -F_env, the contact force into the environment (opspace's
    f_hat, so that the layer cancels it as eq. 6's F_int term does); x_c (m),
    f_n (N), torque (N.m): contact position, normal force and y_a = x_c f_n;
    y_m (N.m): reference model output; k (4): adaptive gains (k_e, k_x1,
    k_x2 [s], k_u).

    Notes
    -----
    Implements eq. (6) (decoupling), (9)-(15) (LQR, Q = I, R = I), (19)-(21)
    (reference model = the closed position loop), (24) u2 = k^T omega with
    omega = (e_y, x_m, u_m) and (25) k' = -Gamma e_y omega of seed 003, with
    u_m = x_c^d f^d. The adaptive law is integrated by forward Euler at the
    period; e_y uses the measured torque of the current sample. The beam
    plane is given by `origin`, `along` and `press`; out of that plane the
    tool is held where it started by the position loop's gains (our
    addition: the paper's task is planar).

    Two standard SAC robustness terms are available, both off by default
    (the paper has neither): `sigma`, a leakage k' = -Gamma e omega - sigma k,
    and a parallel feed-forward compensator (PFC, Bar-Kana and Kaufman): the
    error adapted on and fed back is e = y_a - y_m + D_p (u2 - v), v = u2
    low-passed with `tau_p` (washout: the PFC adds nothing in steady state,
    so y_a still tends to y_m). u2 = k_e e + k_r (x_m, u_m) is then implicit
    in u2 and solved exactly: u2 = (k_e (e_y - D_p v) + k_r r) / (1 - k_e D_p),
    so the effective feedback gain on e_y stays below 1 / D_p however far
    k_e winds up. Why seed 003's scenario needs the PFC on the sampled loop:
    docs/seed003_hybrid.md.
    """

    parameters = _Hybrid.common + (
        Param("Gamma", (150.0, 50.0, 100.0, 10.0), "", "adaptation weights, diagonal (seed 003)", above=0),
        Param("k0", (0.0, 0.0, 0.0, 0.0), "", "initial adaptive gains (k_e, k_x1, k_x2, k_u)"),
        Param("sigma", 0.0, "1/s", "leakage of the gain law, k' = -Gamma e omega - sigma k (0: eq. 25; not in the paper)",
              at_least=0),
        Param("D_p", 0.0, "", "parallel feed-forward gain: e = y_a - y_m + D_p (u2 - u2_lowpass) (0: the paper's e_y)",
              at_least=0),
        Param("tau_p", 0.0, "s", "time constant of the PFC's low-pass (its DC part is removed); 0: a static PFC",
              at_least=0),
    )

    def _reset_force_loop(self, p: Mapping[str, Any]) -> None:
        Gamma = np.asarray(p["Gamma"], dtype=float)
        if Gamma.shape != (4,):
            raise ValueError(f"Gamma needs 4 diagonal values, found {p['Gamma']!r}")
        self.Gamma = np.diag(Gamma)
        self.k = np.asarray(p["k0"], dtype=float).reshape(4).copy()
        self.sigma, self.D_p, self.tau_p = float(p["sigma"]), float(p["D_p"]), float(p["tau_p"])
        if self.k[0] * self.D_p >= 1.0:
            raise ValueError(f"k0[0] D_p = {self.k[0] * self.D_p} must be < 1 (k_e is meant to be <= 0)")
        self.v_p = 0.0  # low-passed u2 of the PFC
        self.Am, self.bm, self.cm = reference_model_matrices(self.K, self.A_x, self.b_x, dt=self.dt)
        self.x_m = np.zeros(2)
        self.y_m = 0.0
        self.outputs = self.outputs + (Port("y_m", 1, "N.m"), Port("k", 4, ""))

    def _u2(self, y_a: float, x_c: float, f_n: float) -> float:
        u_m = self.x_c_d * self.f_d
        self.y_m = float(self.cm @ self.x_m)
        r = np.array([self.x_m[0], self.x_m[1], u_m])
        # eq. (24) u2 = k_e e + k_r r with e = y_a - y_m + D_p (u2 - v_p): solved for u2
        # (with D_p = 0, e = e_y and u2 = k^T omega exactly as in the paper)
        k_e = self.k[0]
        u2 = (k_e * (y_a - self.y_m - self.D_p * self.v_p) + float(self.k[1:] @ r)) / (1.0 - k_e * self.D_p)
        e = y_a - self.y_m + self.D_p * (u2 - self.v_p)
        omega = np.array([e, *r])
        self.k = sac_gain_update(self.k, e, omega, self.Gamma, self.dt, sigma=self.sigma)  # eq. (25)
        if self.tau_p > 0.0:
            self.v_p += self.dt / self.tau_p * (u2 - self.v_p)
        self.x_m = self.Am @ self.x_m + self.bm * u_m
        return u2

    def _extra_outputs(self) -> dict[str, Any]:
        return {"y_m": self.y_m, "k": self.k.copy()}


class ConventionalHybrid(_Hybrid):
    """Conventional hybrid control: the same position loop, a PI normal-force loop.

    Ports
    -----
    As `SACHybrid` without y_m and k.

    Notes
    -----
    Seed 003 compares its controller with "conventional hybrid control" whose
    force law is lost in the OCR. This one keeps eq. (6) and the LQR loop of
    eq. (9)-(15) and closes the force loop without a beam model:
    u2 = x_c (f_d + kp (f_d - f_n) + ki integral(f_d - f_n) dt) (Raibert and
    Craig's force PI with feed-forward, the paper's reference [Raibert 1985]).
    """

    parameters = _Hybrid.common + (
        Param("kp", 1.0, "", "proportional force gain", at_least=0),
        Param("ki", 5.0, "1/s", "integral force gain", at_least=0),
    )

    def _reset_force_loop(self, p: Mapping[str, Any]) -> None:
        self.kp, self.ki = float(p["kp"]), float(p["ki"])
        self.integral = 0.0

    def _u2(self, y_a: float, x_c: float, f_n: float) -> float:
        err = self.f_d - f_n
        u2 = x_c * (self.f_d + self.kp * err + self.ki * self.integral)
        self.integral += err * self.dt
        return u2
