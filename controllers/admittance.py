"""Admittance control with a force/torque sensor at the robot's base (seed 002).

Index: `admittance_zoh`, `corrected_stiffness_matrix`, `corrected_stiffness`,
`load_robot_model`, `base_wrench`, `Admittance`, `CartesianAdmittance`.

The outer admittance loop turns the base force F_b into a set-point x_d; an
inner position loop tracks it. Law (13) / (24) uses the desired stiffness K_d
directly and ends with K_d in series with the position loop's stiffness
(eq. 17, eq. 26); law (18) / (28) replaces K_d by a corrected stiffness so that
the series combination is K_d (exactly for one DOF, to first order for the
Cartesian case).

The one-DOF `Admittance` and the Cartesian `CartesianAdmittance` share the two
pieces of the design: `admittance_zoh` (exact zero-order-hold integration of
M_a e'' + D_a e' + K e = F over one period) and `corrected_stiffness_matrix`
(the first-order solution of eq. 27; the scalar `corrected_stiffness` of
eq. 18 is its n = 1, J = 1 case).
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np
import pinocchio as pin

from controllers._linalg import eigh_generalized, eigvalsh, expm, inv, solve
from cosim.controller import WRENCH_UNITS, Controller, Param, Port


def admittance_zoh(Ma: np.ndarray, Da: np.ndarray, K: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of an n-DOF admittance.

    Parameters
    ----------
    Ma, Da, K : ndarray, shape (n, n)
        Inertia (kg or kg.m2), damping (N.s/m or N.m.s/rad) and stiffness
        (N/m or N.m/rad) of Ma e'' + Da e' + K e = F, with e = x_d - x_0.
    dt : float
        Period, s.

    Returns
    -------
    Ad : ndarray, shape (2n, 2n)
    Bd : ndarray, shape (2n, n)
        s[k+1] = Ad s[k] + Bd F[k] for the state s = (e, e') and F held over the
        period.

    Notes
    -----
    Implements the integration of eq. (13), (18), (24) and (28) of seed 002;
    the matrix exponential makes it exact for frozen matrices and any `dt`.
    It is the block exponential that ``control.c2d(sys, dt, "zoh")`` computes
    (through scipy.signal.cont2discrete), to the bit for 1- and 3-DOF
    admittances (tests/test_admittance_cartesian.py compares them). c2d itself
    is not called: the Cartesian admittance discretises a new Ma every step,
    which no design cache can hold, and c2d would bring python-control (1-2 s)
    and scipy.signal (0.9 s) onto every run's import path at three times the
    cost per call. `AdmittanceZOH` is the same computation on a workspace
    kept between calls.
    """
    Ma, Da, K = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (Ma, Da, K))
    Ad, Bd = AdmittanceZOH(Ma.shape[0], dt).discretise(Ma, Da, K)
    return Ad.copy(), Bd.copy()


class AdmittanceZOH:
    """`admittance_zoh` for one n and dt, on arrays kept between calls (a control step's).

    Parameters
    ----------
    n : int
        Degrees of freedom.
    dt : float
        Period, s.

    Notes
    -----
    The exponential of the block matrix [[0, I, 0], [-Ma^-1 K, -Ma^-1 Da, Ma^-1], [0, 0, 0]] dt
    (seed 002 eq. 13, 18, 24, 28 integrated over one period with F held), as
    scipy.linalg.expm evaluates it (`controllers._linalg.expm`, its kernels without their
    wrapper), bit for bit the straightforward evaluation.
    """

    def __init__(self, n: int, dt: float) -> None:
        self.n, self.dt = n, float(dt)
        self.block = np.zeros((3 * n, 3 * n))
        self.block[:n, n : 2 * n] = np.eye(n) * dt
        self._lower = self.block[n : 2 * n, :n]   # -Ma^-1 K dt
        self._middle = self.block[n : 2 * n, n : 2 * n]  # -Ma^-1 Da dt
        self._lower_middle = self.block[n : 2 * n, : 2 * n]
        self._right = self.block[n : 2 * n, 2 * n :]  # Ma^-1 dt
        self._Minv = np.empty((n, n))
        self._Minv_rows = self._Minv[:, None, :]  # (n, 1, n): times a (2, n) of diagonals K, Da
        self._product = np.empty((n, n))
        self._products = np.empty((n, 2, n))  # Minv diag(K), Minv diag(Da), row by row
        self._diagonals: tuple = (None, None, None)  # the last (K, Da) given as diagonals, and stacked
        self._work = np.empty((5, 3 * n, 3 * n))

    def discretise(self, Ma: np.ndarray, Da: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Ad, Bd) of `admittance_zoh`; views valid until the next call.

        Ma is a float64 (n, n); Da and K are (n, n), or (n,) for a diagonal matrix: Minv @ diag(k)
        is then Minv * k, the same bits (the product's other terms are exact zeros).
        """
        n, dt, product = self.n, self.dt, self._product
        Minv = inv(Ma, out=self._Minv)
        # (-Minv @ K) * dt, as (Minv @ K) * -dt: a negation is exact, so the same bits
        if K.ndim == 1 and Da.ndim == 1:
            if self._diagonals[0] is not K or self._diagonals[1] is not Da:
                self._diagonals = (K, Da, np.stack([K, Da]))
            np.multiply(self._Minv_rows, self._diagonals[2], out=self._products)
            np.multiply(self._products.reshape(n, 2 * n), -dt, out=self._lower_middle)
        else:
            for X, block in ((K, self._lower), (Da, self._middle)):
                (np.multiply if X.ndim == 1 else np.matmul)(Minv, X, out=product)
                np.multiply(product, -dt, out=block)
        np.multiply(Minv, dt, out=self._right)
        # dt I above the diagonal; below it -Minv K dt (scipy's generic case unless K = 0 and
        # -Minv Da dt is upper triangular: then scipy.linalg.expm itself)
        lower = self._lower
        generic = lower[-1, 0] != 0.0 or bool(lower.any()) or bool(np.tril(self._middle, -1).any())
        E = expm(self.block, self._work, generic=generic)
        return E[: 2 * n, : 2 * n], E[: 2 * n, 2 * n :]


def corrected_stiffness_matrix(Kd: np.ndarray, P: np.ndarray, J: np.ndarray) -> np.ndarray:
    """Outer-loop stiffness that makes the closed loop's stiffness Kd to first order.

    Parameters
    ----------
    Kd : ndarray, shape (m, m)
        Desired Cartesian stiffness (N/m, N.m/rad).
    P : ndarray, shape (n, n)
        Joint stiffness of the inner PD position loop (N.m/rad).
    J : ndarray, shape (m, n)
        Task Jacobian at the set-point q_d.

    Returns
    -------
    ndarray, shape (m, m)
        K' = Kd + Kd J (P - J^T Kd J)^-1 J^T Kd, so that
        Kd (f(q) - x0) = K' (x_d - x0) with q the first-order solution of
        eq. (27) about q_d; equivalently K'^-1 + J P^-1 J^T = Kd^-1 (springs
        in series).

    Notes
    -----
    Implements the first-order solution of eq. (27) used in eq. (28) of seed
    002; requires J^T Kd J < P (the paper's condition below eq. 28).
    """
    Kd, P, J = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (Kd, P, J))
    return _corrected_stiffness(Kd, P, J)


def _corrected_stiffness(Kd: np.ndarray, P: np.ndarray, J: np.ndarray) -> np.ndarray:
    """`corrected_stiffness_matrix` for float64 (m, m), (n, n), (m, n) arrays (a control step's)."""
    JtKd = J.T @ Kd
    S = P - JtKd @ J
    if eigvalsh(0.5 * (S + S.T)).min() <= 0.0:
        raise ValueError(
            "P - J^T Kd J is not positive definite: the position loop's gain P must exceed the "
            "desired stiffness Kd seen in joint space (eq. 27-28 of seed 002)"
        )
    return Kd + Kd @ J @ solve(S, JtKd)


def corrected_stiffness(Kd: float, P: float) -> float:
    """Outer-loop stiffness that makes the closed loop's stiffness exactly Kd.

    Parameters
    ----------
    Kd : float
        Desired stiffness, N/m; must be below P.
    P : float
        Proportional gain of the inner PD position loop, N/m.

    Returns
    -------
    float
        K' = Kd P / (P - Kd), N/m, so that K' P / (K' + P) = Kd.

    Notes
    -----
    Implements the stiffness term of eq. (18) of seed 002, as the n = 1,
    J = 1 case of `corrected_stiffness_matrix` (exact for one DOF).
    """
    if not Kd < P:
        raise ValueError(f"Kd = {Kd} N/m must be below P = {P} N/m for the corrected law (18)")
    return float(corrected_stiffness_matrix([[Kd]], [[P]], [[1.0]])[0, 0])


class Admittance(Controller):
    """One-DOF admittance control on a PD position loop, seed 002 Fig. 3.

    Ports
    -----
    inputs: x (m), v (m/s): measured position and velocity; F_b (N): base force.
    outputs: F (N): actuator force; x_d (m), v_d (m/s): admittance set-point.

    Notes
    -----
    Implements eq. (7) (PD with velocity feed-forward), eq. (13) (admittance
    (M_d - M) x_d'' + D_d x_d' + K_d (x_d - x_0) = F_b) and, with
    ``corrected: true``, eq. (18) of seed 002. The admittance ODE is
    discretised exactly for a zero-order-hold F_b (`admittance_zoh`), so it
    holds for any period. The paper requires M_d > M (eq. 12); M_d < M is
    accepted and gives the unstable loop the paper warns of.
    """

    parameters = (
        Param("M", None, "kg", "mass the controller assumes for the robot (eq. 8)"),
        Param("Md", None, "kg", "desired inertia"),
        Param("Dd", None, "N.s/m", "desired damping"),
        Param("Kd", None, "N/m", "desired stiffness"),
        Param("P", None, "N/m", "PD position gain"),
        Param("D", None, "N.s/m", "PD velocity gain"),
        Param("x0", 0.0, "m", "virtual equilibrium position"),
        Param("corrected", False, "", "use the corrected law (18) instead of (13)"),
    )

    def reset(self, params: Mapping[str, Any], *, dt: float) -> None:
        p = self.merged_params(params)
        m_a = float(p["Md"]) - float(p["M"])
        if m_a == 0.0:
            raise ValueError("Md must differ from M: the admittance inertia Md - M is zero (eq. 13)")
        Kd, P = float(p["Kd"]), float(p["P"])
        K = corrected_stiffness(Kd, P) if p["corrected"] else Kd
        self.P, self.D, self.x0 = P, float(p["D"]), float(p["x0"])
        # state (e, v_d) with e = x_d - x0:  m_a v_d' + Dd v_d + K e = F_b
        Ad, Bd = admittance_zoh([[m_a]], [[float(p["Dd"])]], [[K]], dt)
        self.Ad, self.Bd = Ad, Bd[:, 0]
        self.state = np.zeros(2)
        self.inputs = (Port("x", 1, "m"), Port("v", 1, "m/s"), Port("F_b", 1, "N"))
        self.outputs = (Port("F", 1, "N"), Port("x_d", 1, "m"), Port("v_d", 1, "m/s"))

    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, float]:
        e, v_d = self.state
        x_d = self.x0 + e
        F = -self.P * (inputs["x"] - x_d) - self.D * (inputs["v"] - v_d)
        self.state = self.Ad @ self.state + self.Bd * inputs["F_b"]
        return {"F": F, "x_d": x_d, "v_d": v_d}


def load_robot_model(model: Any) -> pin.Model:
    """A pinocchio model from a `cosim.models` name, a URDF path or a model.

    Parameters
    ----------
    model : str or pinocchio.Model
        A name or URDF path understood by ``cosim.models.load_model``, or a
        ready `pinocchio.Model` (returned as is; tests and scripts use this).

    Returns
    -------
    pinocchio.Model
    """
    if isinstance(model, pin.Model):
        return model
    from cosim.models import load_model  # lazy: only controllers given a name need it

    return load_model(str(model))


def base_wrench(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, a: np.ndarray, *,
                fext: Sequence[pin.Force] | None = None) -> np.ndarray:
    """Wrench the robot exerts on its base sensor, world frame at the root.

    Parameters
    ----------
    model, data : pinocchio.Model, pinocchio.Data
    q, v, a : ndarray, shape (model.nq,), (model.nv,), (model.nv,)
        Joint positions (rad), velocities (rad/s), accelerations (rad/s2).
    fext : sequence of pinocchio.Force, optional
        External forces on each joint's body, in the joint's frame.

    Returns
    -------
    ndarray, shape (6,)
        (force N, moment N.m) about the world origin: F_b of eq. (5) of seed
        002, so that F_b = -g_b at rest without external force.
    """
    if fext is None:
        pin.rnea(model, data, q, v, a)
    else:
        pin.rnea(model, data, q, v, a, fext)
    total = np.zeros(6)
    for i in range(1, model.njoints):
        if model.parents[i] == 0:
            total -= data.liMi[i].act(data.f[i]).vector
    return total


#: Task name -> rows of the 6-D (linear, angular) frame Jacobian, LOCAL_WORLD_ALIGNED.
_TASKS = {"planar_xz": (0, 2, 4), "planar_xy": (0, 1, 5), "position": (0, 1, 2)}


class CartesianAdmittance(Controller):
    """Cartesian admittance from a base F/T sensor on a joint PD loop, seed 002 Fig. 4.

    Ports
    -----
    inputs: q (n, rad), dq (n, rad/s): joint state; F_b (6, N then N.m): the
    wrench the robot exerts on its base sensor, base frame, about the base
    origin (the robot FMU's ``F_base``).
    outputs: tau (n, N.m): joint torques (eq. 25); p, p_d (m): end-effector
    position and its admittance set-point in the task plane ((x, z) for
    ``task: planar_xz``, (x, y) for ``planar_xy``, (x, y, z) for
    ``position``); phi, phi_d (rad): orientation about the plane's normal
    (+y for planar_xz, +z for planar_xy) and its set-point (planar tasks).

    Notes
    -----
    Implements eq. (24) (``corrected: false``) or eq. (28) (``corrected:
    true``, eq. 27 solved to first order by `corrected_stiffness_matrix`) of
    seed 002 as the outer loop, integrated by `admittance_zoh` with the
    matrices frozen over one period, and eq. (25) (joint PD with gravity
    compensation; D from the double-diagonalisation design with damping
    factor ``zeta``) as the inner loop. q_d = f^-1(x_d) by Newton steps from
    the previous q_d. Lambda_c, mu_1 and g_b of eq. (21) come from pinocchio's
    RNEA base wrench. The task must have as many coordinates as the robot has
    joints (the paper's non-redundant case).

    Departure: g_b is evaluated at the measured q by default (``g_b_at: q``,
    as in eq. 23); eq. (24) writes g_b(q_d), which leaves a static moment
    error of the weight's lever arm times the joint loop's deflection
    (1e-3 N.m, 1e-4 rad in phi on the test arm); ``g_b_at: q_d`` restores
    the literal form.

    The outer loop is stable only while M_a = Lambda_d - J_b^-T Lambda_c(q_d)
    stays positive definite (the Cartesian form of eq. 12's M_d > M): with
    Table III's 5 kg the arm must be light (cosim.models' planar3, 5 + 3 +
    1 kg, gives an eigenvalue of -1.5 kg and diverges).

    Seed 002's simulation values, the defaults here:

    - Table III (desired impedance, diagonal, x / y / phi): inertia 5 kg,
      5 kg, 5 kg.m2; stiffness 100 N/m, 100 N/m, 10 N.m/rad; damping
      31.3 N.s/m, 31.3 N.s/m, 9.9 N.m.s/rad (damping ratio 0.70 in every
      direction, the check that the three columns are read right).
    - Table II (joint stiffness P, N.m/rad), OCR "510> 510 103" and
      "510 5107 10?", read as set L = (5e3, 5e3, 1e3) (the default) and set
      H = (5e4, 5e4, 1e4); D by double diagonalisation with zeta = 0.7.
      Set H needs a period of 0.5 ms or less.
    """

    parameters = (
        Param("model", "planar3", "", "robot model: cosim.models name, URDF path or pinocchio.Model"),
        Param("frame", "tool", "", "end-effector frame (cosim.models' tool frame)"),
        Param("task", "planar_xz", "", "'planar_xz': (x, z, phi about y); 'planar_xy': (x, y, phi about z); "
              "'position': (x, y, z)"),
        Param("Md", (5.0, 5.0, 5.0), "kg | kg.m2", "desired inertia, diagonal (Table III of seed 002)"),
        Param("Dd", (31.3, 31.3, 9.9), "N.s/m | N.m.s/rad", "desired damping, diagonal (Table III)"),
        Param("Kd", (100.0, 100.0, 10.0), "N/m | N.m/rad", "desired stiffness, diagonal (Table III)"),
        Param("P", (5.0e3, 5.0e3, 1.0e3), "N.m/rad", "joint PD stiffness, diagonal (Table II set L)"),
        Param("zeta", 0.7, "", "damping factor of the double-diagonalisation design of D"),
        Param("x0", (), "m | rad", "virtual equilibrium (empty: the task pose at the first step)"),
        Param("corrected", False, "", "use law (28) instead of (24)"),
        Param("g_b_at", "q", "", "evaluate the gravity base wrench g_b at 'q' (measured) or 'q_d' (eq. 24)"),
        Param("ik_iterations", 2, "", "Newton steps per period for q_d = f^-1(x_d)"),
    )

    def reset(self, params: Mapping[str, Any], *, dt: float) -> None:
        p = self.merged_params(params)
        self.model = load_robot_model(p["model"])
        self.data = self.model.createData()
        self.n = self.model.nv
        if p["task"] not in _TASKS:
            raise ValueError(f"task {p['task']!r} unknown; valid: {', '.join(_TASKS)}")
        self.task = p["task"]
        self.rows = list(_TASKS[self.task])
        if len(self.rows) != self.n:
            raise ValueError(f"task {self.task!r} has {len(self.rows)} coordinates but the model has "
                             f"{self.n} joints; seed 002 eq. (19-28) is for the non-redundant case")
        frame = str(p["frame"])
        if not self.model.existFrame(frame):
            raise ValueError(f"frame {frame!r} not in the model; frames: "
                             + ", ".join(f.name for f in self.model.frames))
        self.fid = self.model.getFrameId(frame)
        diag = {}
        for name in ("Md", "Dd", "Kd", "P"):
            vals = np.asarray(p[name], dtype=float)
            if vals.shape != (self.n,):
                raise ValueError(f"{name} needs {self.n} diagonal values, found {vals.shape}")
            diag[name] = np.diag(vals)
        self.Md, self.Dd, self.Kd, self.P = diag["Md"], diag["Dd"], diag["Kd"], diag["P"]
        self.zeta, self.corrected, self.dt = float(p["zeta"]), bool(p["corrected"]), dt
        self.ik_iterations = int(p["ik_iterations"])
        if p["g_b_at"] not in ("q", "q_d"):
            raise ValueError(f"g_b_at must be 'q' or 'q_d', found {p['g_b_at']!r}")
        self.g_b_at_q_d = p["g_b_at"] == "q_d"
        self.x0 = np.asarray(p["x0"], dtype=float) if len(p["x0"]) else None
        self.q_d = None
        self.s = np.zeros(2 * self.n)  # (x_d - x0, x_d')
        self._zero = np.zeros(self.n)
        self.planar = self.task != "position"
        k = 2 if self.planar else 3
        self.inputs = (Port("q", self.n, "rad"), Port("dq", self.n, "rad/s"),
                       Port("F_b", 6, WRENCH_UNITS, "base wrench: force (N) then moment (N.m)"))
        outs = [Port("tau", self.n, "N.m"), Port("p", k, "m"), Port("p_d", k, "m")]
        if self.planar:
            outs += [Port("phi", 1, "rad"), Port("phi_d", 1, "rad")]
        self.outputs = tuple(outs)
        self._prepare_step()
        self._J_pose_at_q_d: tuple = (None, None)  # J(q_d) and f(q_d) at the last step's q_d

    def _prepare_step(self) -> None:
        """What the step reuses: live views of pinocchio's data, the transport's fixed entries, workspaces."""
        model, data, n = self.model, self.data, self.n
        frame_placement = data.oMf[self.fid]  # pinocchio's own element: its views follow every update
        self._p_ee, self._R_ee = frame_placement.translation, frame_placement.rotation
        self._roots = [(data.liMi[i], data.f[i]) for i in range(1, model.njoints) if model.parents[i] == 0]
        self._units = [np.eye(n)[j] for j in range(n)]
        self._Dd_diag, self._Kd_diag = np.diag(self.Dd).copy(), np.diag(self.Kd).copy()
        self._P_diag = np.diag(self.P).copy()
        self._two_zeta = 2.0 * self.zeta
        rows = self.rows
        step = rows[1] - rows[0]
        self._J_rows = (slice(rows[0], rows[-1] + 1, step)
                        if all(b - a == step for a, b in zip(rows, rows[1:])) else rows)
        # J_b^-T of _transport: rows of [[I, 0], [-[p]x, I]]; the moment rows' first three
        # entries follow p each step, the rest (the identity, the -0.0 of -[p]x's diagonal) is fixed
        T = np.eye(6)
        T[3:, :3] = -np.zeros((3, 3))
        self._Tb = np.ascontiguousarray(T[rows, :])
        self._Tb_moment_rows = [(k, r - 3) for k, r in enumerate(rows) if r >= 3]
        self._Mc = np.empty((6, n))
        self._Mc_columns = [self._Mc[:, j] for j in range(n)]
        self._zoh = AdmittanceZOH(n, self.dt)
        self._pose_items = {"planar_xz": (0, 2, (0, 2), (0, 0)), "planar_xy": (0, 1, (1, 0), (0, 0))}.get(self.task)

    # -- kinematics ---------------------------------------------------------
    def _frame_pose(self) -> np.ndarray:
        """Task coordinates of the frame where pinocchio last placed it (eq. 19)."""
        t = self._p_ee
        if self._pose_items is None:
            return t.copy()
        a, b, sin_at, cos_at = self._pose_items
        R = self._R_ee
        # numpy's arctan2, not math.atan2: with AVX-512 numpy may take its own (SVML) loop
        return np.array([t[a], t[b], np.arctan2(R[sin_at], R[cos_at])])

    def task_pose(self, q: np.ndarray) -> np.ndarray:
        """Task coordinates f(q): (x, z, phi_y), (x, y, phi_z) or (x, y, z), eq. (19).

        The frame placed by computeFrameJacobian (one call from Python): the same bits as
        forwardKinematics and updateFramePlacement.
        """
        pin.computeFrameJacobian(self.model, self.data, q, self.fid, pin.LOCAL_WORLD_ALIGNED)
        return self._frame_pose()

    def task_jacobian(self, q: np.ndarray) -> np.ndarray:
        """Task Jacobian J(q) = df/dq, shape (n, n); pinocchio also places the frame at q."""
        J6 = pin.computeFrameJacobian(self.model, self.data, q, self.fid, pin.LOCAL_WORLD_ALIGNED)
        return J6[self.rows, :]

    def _root_wrench(self) -> np.ndarray:
        """-base_wrench of pinocchio's last pass (its data.f): the forces the root joints carry.

        A new array (each act() is a new pinocchio Force, its vector kept alive with it).
        """
        liMi, f = self._roots[0]
        total = liMi.act(f).vector
        for liMi, f in self._roots[1:]:
            total += liMi.act(f).vector
        return total

    # -- control ------------------------------------------------------------
    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        """One period of eq. (25) and (24)/(28), bit for bit the straightforward evaluation.

        That one (tests/reference_controllers.py's RefCartesianAdmittance) called RNEA for
        each base wrench from the start, placed the frame three times more, and went through
        scipy's and numpy's wrappers; this step reuses what pinocchio computed last (the
        frame's placement from computeFrameJacobian, the gravity torque's forces for g_b)
        and calls the same LAPACK and scipy kernels directly, in the same order.
        """
        model, data, n, fid = self.model, self.data, self.n, self.fid
        q = np.asarray(inputs["q"], dtype=float).reshape(n)  # read, never kept
        dq = np.asarray(inputs["dq"], dtype=float).reshape(n)
        F_b = np.asarray(inputs["F_b"], dtype=float).reshape(6)
        x = self.task_pose(q)
        s = self.s
        if self.q_d is None:
            self.q_d = q.copy()
            if self.x0 is None:
                self.x0 = x.copy()
            s[:n] = x - self.x0
        x_d = self.x0 + s[:n]
        # q_d = f^-1(x_d): Newton steps from the last q_d, whose J and f(q_d) the last step left
        # (computeFrameJacobian places the frame too)
        q_d, rows = self.q_d, self._J_rows
        J, pose = self._J_pose_at_q_d
        for _ in range(self.ik_iterations):
            if J is None:
                J = pin.computeFrameJacobian(model, data, q_d, fid, pin.LOCAL_WORLD_ALIGNED)[rows, :]
                pose = self._frame_pose()
            q_d = q_d + solve(J, x_d - pose)
            J = None
        self.q_d = q_d
        J = np.ascontiguousarray(pin.computeFrameJacobian(model, data, q_d, fid, pin.LOCAL_WORLD_ALIGNED)[rows, :])
        px, py, pz = self._p_ee.tolist()  # the end-effector at q_d
        self._J_pose_at_q_d = (J, self._frame_pose())
        qd_dot = solve(J, s[n:])

        # inner loop, eq. (25): tau = P (q_d - q) + D (q_d' - q') + g(q); D = Q diag(2 zeta w) Q^T
        Mq = pin.crba(model, data, q)  # pinocchio's binding copies the upper triangle to the lower
        Mq += 0.0  # and so does triu(M) + triu(M, 1).T, which also makes -0.0 0.0
        w2, V = eigh_generalized(self.P, Mq)  # V^T M V = I, V^T P V = diag(w2)
        Q = Mq @ V
        D = (Q * (self._two_zeta * np.sqrt(w2))) @ Q.T
        g = pin.computeGeneralizedGravity(model, data, q)
        g_b_q = self._root_wrench()  # its forces: g_b(q) = -base_wrench(q, 0, 0)
        tau = self._P_diag * (q_d - q) + D @ (qd_dot - dq) + g

        # outer loop, eq. (24)/(28) at (q_d, q_d'), from the root forces (-base_wrench) of RNEA
        pin.computeGeneralizedGravity(model, data, q_d)
        g_b_qd = self._root_wrench()                              # g_b(q_d)
        pin.rnea(model, data, q_d, qd_dot, self._zero)
        C1_qdot = self._root_wrench() - g_b_qd                    # C_1 q_d'
        for e, column in zip(self._units, self._Mc_columns):     # M_c, column by column
            pin.rnea(model, data, q_d, self._zero, e)
            np.subtract(self._root_wrench(), g_b_qd, out=column)
        Jinv = inv(J)
        Lc = self._Mc @ Jinv  # Lambda_c = M_c J^-1, eq. (21)
        pin.forwardKinematics(model, data, q_d, qd_dot, self._zero)
        Jdot_qdot = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED).vector[rows]
        mu1_xdot = C1_qdot - Lc @ Jdot_qdot  # mu_1 x_d' = (C_1 - M_c J^-1 J') q_d'
        Tb = self._Tb
        for k, r in self._Tb_moment_rows:  # row r of -[p]x: m_p = m - p x f
            Tb[k, :3] = ((-0.0, pz, -py), (-pz, -0.0, px), (py, -px, -0.0))[r]
        Ma = self.Md - Tb @ Lc
        rhs = Tb @ (F_b + (g_b_qd if self.g_b_at_q_d else g_b_q) + mu1_xdot)
        K = _corrected_stiffness(self.Kd, self.P, J) if self.corrected else self._Kd_diag
        Ad, Bd = self._zoh.discretise(Ma, self._Dd_diag, K)
        self.s = Ad @ s + Bd @ rhs

        k = 2 if self.planar else 3
        out = {"tau": tau, "p": x[:k], "p_d": x_d[:k]}
        if self.planar:
            out["phi"], out["phi_d"] = float(x[2]), float(x_d[2])
        return out
