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
eq. 18 is its n = 1, J = 1 case). The Cartesian step evaluates both, with the
rest of its algebra, in compiled code (controllers/_admittance_step.c);
tests/test_admittance_fast_step.py compares it with these.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pinocchio as pin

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
    is not called: it would bring python-control (1-2 s) and scipy.signal
    (0.9 s) onto every run's import path. The Cartesian admittance's step does
    the same integration in compiled code (controllers/_admittance_step.c).
    """
    from scipy.linalg import expm  # lazy: scipy.linalg is 0.2 s of start-up for those that only load a model

    Ma, Da, K = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (Ma, Da, K))
    n = Ma.shape[0]
    Minv = np.linalg.inv(Ma)
    block = np.zeros((3 * n, 3 * n))
    block[:n, n : 2 * n] = np.eye(n) * dt
    block[n : 2 * n, :n] = -Minv @ K * dt
    block[n : 2 * n, n : 2 * n] = -Minv @ Da * dt
    block[n : 2 * n, 2 * n :] = Minv * dt
    E = expm(block)
    return E[: 2 * n, : 2 * n].copy(), E[: 2 * n, 2 * n :].copy()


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
    S = P - J.T @ Kd @ J
    if np.min(np.linalg.eigvalsh(0.5 * (S + S.T))) <= 0.0:
        raise ValueError(
            "P - J^T Kd J is not positive definite: the position loop's gain P must exceed the "
            "desired stiffness Kd seen in joint space (eq. 27-28 of seed 002)"
        )
    return Kd + Kd @ J @ np.linalg.solve(S, J.T @ Kd)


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
        Param("M", None, "kg", "mass the controller assumes for the robot (eq. 8)", at_least=0),
        Param("Md", None, "kg", "desired inertia", above=0),
        Param("Dd", None, "N.s/m", "desired damping", at_least=0),
        Param("Kd", None, "N/m", "desired stiffness", at_least=0),
        Param("P", None, "N/m", "PD position gain", at_least=0),
        Param("D", None, "N.s/m", "PD velocity gain", at_least=0),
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
    seed 002 as the outer loop, integrated as `admittance_zoh` does with the
    matrices frozen over one period, and eq. (25) (joint PD with gravity
    compensation; D from the double-diagonalisation design with damping
    factor ``zeta``) as the inner loop. q_d = f^-1(x_d) by Newton steps from
    the previous q_d. Lambda_c, mu_1 and g_b of eq. (21) are the terms of the
    base wrench (`base_wrench`): M_c and C_1 q_d' from pinocchio's centroidal
    map and its time variation, g_b from RNEA's gravity forces (the step's
    algebra is compiled, controllers/_admittance_step.c). The task must have
    as many coordinates as the robot has joints (the paper's non-redundant case).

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
        Param("Md", (5.0, 5.0, 5.0), "kg | kg.m2", "desired inertia, diagonal (Table III of seed 002)", above=0),
        Param("Dd", (31.3, 31.3, 9.9), "N.s/m | N.m.s/rad", "desired damping, diagonal (Table III)", at_least=0),
        Param("Kd", (100.0, 100.0, 10.0), "N/m | N.m/rad", "desired stiffness, diagonal (Table III)", at_least=0),
        Param("P", (5.0e3, 5.0e3, 1.0e3), "N.m/rad", "joint PD stiffness, diagonal (Table II set L)", above=0),
        Param("zeta", 0.7, "", "damping factor of the double-diagonalisation design of D", above=0),
        Param("x0", (), "m | rad", "virtual equilibrium (empty: the task pose at the first step)"),
        Param("corrected", False, "", "use law (28) instead of (24)"),
        Param("g_b_at", "q", "", "evaluate the gravity base wrench g_b at 'q' (measured) or 'q_d' (eq. 24)"),
        Param("ik_iterations", 2, "", "Newton steps per period for q_d = f^-1(x_d)", integer=True, at_least=1,
              at_most=100),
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
        self.s = self._s  # the compiled step's state, (x_d - x0, x_d')

    def _prepare_step(self) -> None:
        """The compiled step's context: parameters, and where pinocchio's outputs and the step's buffers live."""
        model, data, n = self.model, self.data, self.n
        if n > _NMAX or sum(model.parents[i] == 0 for i in range(1, model.njoints)) > _RMAX:
            raise ValueError(f"the Cartesian admittance handles up to {_NMAX} joints and {_RMAX} root joints")
        self._lib = _step_library()
        c = self._ctx = _StepContext()
        c.n, c.task = n, ("planar_xz", "planar_xy", "position").index(self.task)
        for k, r in enumerate(self.rows):
            c.rows[k] = r
        c.corrected, c.g_b_at_q_d, c.dt, c.two_zeta = self.corrected, self.g_b_at_q_d, self.dt, 2.0 * self.zeta
        for k in range(n):
            c.Md[k * n + k], c.Dd[k], c.Kd[k], c.P[k] = self.Md[k, k], self.Dd[k, k], self.Kd[k, k], self.P[k, k]
        # pinocchio's own memory (each a view of its Data, valid while self.data lives) and the step's buffers
        placement = data.oMf[self.fid]
        self._views = [data.M, data.g, placement.rotation, placement.translation, data.Ag, data.dAg, data.com[0]]
        for name, array in zip(("M", "g", "R_ee", "t_ee", "Ag", "dAg", "com"), self._views):
            setattr(c, name, _view(array))
        roots = [i for i in range(1, model.njoints) if model.parents[i] == 0]
        c.nroots = len(roots)
        for k, i in enumerate(roots):
            R, t, f = data.liMi[i].rotation, data.liMi[i].translation, data.f[i].vector
            self._views += [R, t, f]
            c.liMi_R[k], c.liMi_t[k], c.f[k] = _view(R), _view(t), _view(f)
        joint = model.frames[self.fid].parentJoint
        self._views += [data.v[joint].vector, data.a[joint].vector, data.oMi[joint].rotation]
        c.v_j, c.a_j, c.R_j = (_view(a) for a in self._views[-3:])
        for k, p_k in enumerate(model.frames[self.fid].placement.translation):
            c.p_jf[k] = p_k
        buffers = {name: np.zeros(size) for name, size in (("q", n), ("dq", n), ("F_b", 6), ("J6", 6 * n),
                                                           ("q_d", n), ("qd_dot", n), ("s", 2 * n),
                                                           ("x0", n))}
        self._out = np.zeros(3 * n)  # the outputs' (tau, x, x_d), one copy a step
        buffers.update(tau=self._out[:n], x=self._out[n : 2 * n], x_d=self._out[2 * n :])
        for name, array in buffers.items():
            setattr(c, name, array.ctypes.data)
        k = 2 if self.planar else 3
        self._out_slices = (slice(0, n), slice(n, n + k), slice(2 * n, 2 * n + k))
        b = buffers
        self._q, self._dq, self._F_b, self._J6 = b["q"], b["dq"], b["F_b"], b["J6"].reshape(6, n)
        self._q_d, self._qd_dot, self._s, self._x0 = b["q_d"], b["qd_dot"], b["s"], b["x0"]
        if self.x0 is not None:
            self._x0[:] = self.x0
            c.have_x0 = 1
        self._ctx_ref = ctypes.byref(c)
        self._sources: tuple = (None, None, None)  # the input arrays the context points at (`_take_inputs`)

    def _take_inputs(self, q: Any, dq: Any, F_b: Any) -> np.ndarray:
        """Point the compiled step at this step's inputs; the q that pinocchio is given.

        The loop hands a controller the same arrays every step (views of its gather buffer,
        refilled in place): float64 contiguous arrays of the ports' sizes are read where they
        are, from this step on, with no copy. Anything else is copied into the step's own
        buffers, this step only.
        """
        c, n = self._ctx, self.n
        arrays = (q, dq, F_b)
        if all(type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous and a.size == size
               for a, size in zip(arrays, (n, n, 6))):
            c.q, c.dq, c.F_b = (a.ctypes.data for a in arrays)
            self._sources = arrays
            return q
        for own, a, size in zip((self._q, self._dq, self._F_b), arrays, (n, n, 6)):
            own[:] = np.asarray(a, dtype=float).reshape(size)
        c.q, c.dq, c.F_b = self._q.ctypes.data, self._dq.ctypes.data, self._F_b.ctypes.data
        self._sources = (None, None, None)
        return self._q

    # -- kinematics ---------------------------------------------------------
    def task_pose(self, q: np.ndarray) -> np.ndarray:
        """Task coordinates f(q): (x, z, phi_y), (x, y, phi_z) or (x, y, z), eq. (19)."""
        pin.forwardKinematics(self.model, self.data, q)
        M = pin.updateFramePlacement(self.model, self.data, self.fid)
        R, t = M.rotation, M.translation
        if self.task == "planar_xz":
            return np.array([t[0], t[2], np.arctan2(R[0, 2], R[0, 0])])
        if self.task == "planar_xy":
            return np.array([t[0], t[1], np.arctan2(R[1, 0], R[0, 0])])
        return t.copy()

    def task_jacobian(self, q: np.ndarray) -> np.ndarray:
        """Task Jacobian J(q) = df/dq, shape (n, n); pinocchio also places the frame at q."""
        J6 = pin.computeFrameJacobian(self.model, self.data, q, self.fid, pin.LOCAL_WORLD_ALIGNED)
        return J6[self.rows, :]

    # -- control ------------------------------------------------------------
    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        """One period of eq. (25) and (24)/(28): pinocchio's kinematics, controllers/_admittance_step.c's algebra.

        The straightforward step (tests/reference_controllers.py's RefCartesianAdmittance) took
        M_c and C_1 q_d' from six RNEA base wrenches, and D, the corrected stiffness and the
        exponential from numpy's, LAPACK's and scipy's routines; this one takes M_c and C_1 q_d'
        from pinocchio's centroidal map and its time variation (the momentum about the world
        origin and its rate), g_b(q) from the gravity torque's RNEA forces, and does the algebra
        in compiled code on pinocchio's own memory: equal to the reference to rounding
        (tests/test_admittance_fast_step.py).
        """
        model, data, fid, lib, ctx = self.model, self.data, self.fid, self._lib, self._ctx_ref
        q, dq, F_b = inputs["q"], inputs["dq"], inputs["F_b"]
        if q is not self._sources[0] or dq is not self._sources[1] or F_b is not self._sources[2]:
            q = self._take_inputs(q, dq, F_b)
        q_d, J6 = self._q_d, self._J6
        # at the measured q: the frame's placement, M(q), g(q) and RNEA's gravity forces
        pin.framesForwardKinematics(model, data, q)
        pin.crba(model, data, q)
        pin.computeGeneralizedGravity(model, data, q)
        # q_d = f^-1(x_d): Newton steps from the last q_d, the first from the J and f(q_d) the last
        # step left (in adm_begin, unless it is the first step)
        for _ in range(self.ik_iterations - lib.adm_begin(ctx, self.ik_iterations)):
            J6[:] = pin.computeFrameJacobian(model, data, q_d, fid, pin.LOCAL_WORLD_ALIGNED)
            lib.adm_newton(ctx)
        J6[:] = pin.computeFrameJacobian(model, data, q_d, fid, pin.LOCAL_WORLD_ALIGNED)
        lib.adm_inner(ctx)  # q_d' and tau, eq. (25)
        qd_dot = self._qd_dot
        # at q_d: M_c and C_1 q_d' (the centroidal map and its rate), RNEA's gravity forces for g_b(q_d),
        # the joints' velocities and accelerations at zero q_d'' for J' q_d' (last: it sets data.v, data.a)
        pin.computeCentroidalMapTimeVariation(model, data, q_d, qd_dot)
        if self.g_b_at_q_d:
            pin.computeGeneralizedGravity(model, data, q_d)
        pin.forwardKinematics(model, data, q_d, qd_dot, self._zero)
        if lib.adm_outer(ctx):
            raise ValueError(
                "P - J^T Kd J is not positive definite: the position loop's gain P must exceed the "
                "desired stiffness Kd seen in joint space (eq. 27-28 of seed 002)")
        self.q_d = q_d
        out = self._out.copy()  # (tau, x, x_d): the ports are views of this step's own copy
        tau, p, p_d = self._out_slices
        if self.planar:
            return {"tau": out[tau], "p": out[p], "p_d": out[p_d], "phi": float(out[p.stop]),
                    "phi_d": float(out[p_d.stop])}
        return {"tau": out[tau], "p": out[p], "p_d": out[p_d]}


#: controllers/_admittance_step.c's limits: joints, and joints whose parent is the universe
_NMAX, _RMAX = 6, 4
_STEP_SOURCE = Path(__file__).with_name("_admittance_step.c")


class _View(ctypes.Structure):
    """A strided float64 array in pinocchio's memory (the C file's `view`)."""

    _fields_ = [("p", ctypes.c_void_p), ("rs", ctypes.c_long), ("cs", ctypes.c_long)]


def _view(array: np.ndarray) -> _View:
    """The `_View` of a float64 numpy array of one or two dimensions (a column vector for one)."""
    if array.dtype != np.float64:
        raise TypeError(f"expected float64, found {array.dtype}")
    strides = [s // 8 for s in array.strides] + [0]
    return _View(array.ctypes.data, strides[0], strides[1])


class _StepContext(ctypes.Structure):
    """controllers/_admittance_step.c's `adm_ctx`, field for field (its size checked at load)."""

    _D = ctypes.c_double
    _fields_ = [
        ("n", ctypes.c_long), ("nroots", ctypes.c_long), ("task", ctypes.c_long), ("rows", ctypes.c_long * _NMAX),
        ("corrected", ctypes.c_long), ("g_b_at_q_d", ctypes.c_long),
        ("dt", _D), ("two_zeta", _D),
        ("Md", _D * (_NMAX * _NMAX)), ("Dd", _D * _NMAX), ("Kd", _D * _NMAX), ("P", _D * _NMAX),
        *[(name, _View) for name in ("M", "g", "R_ee", "t_ee", "Ag", "dAg", "com")],
        ("liMi_R", _View * _RMAX), ("liMi_t", _View * _RMAX), ("f", _View * _RMAX),
        ("v_j", _View), ("a_j", _View), ("R_j", _View), ("p_jf", _D * 3),
        *[(name, ctypes.c_void_p) for name in ("q", "dq", "F_b", "J6", "q_d", "qd_dot", "s", "x0", "x",
                                               "x_d", "tau")],
        ("started", ctypes.c_long), ("have_x0", ctypes.c_long), ("J_valid", ctypes.c_long),
        ("J", _D * (_NMAX * _NMAX)), ("pose", _D * _NMAX), ("D", _D * (_NMAX * _NMAX)), ("g_q", _D * _NMAX),
        ("g_b_q", _D * 6), ("p_ee", _D * 3),
    ]


def _step_library() -> ctypes.CDLL:
    """controllers/_admittance_step.c compiled into the cache on first use (`cosim.native.checked_library`)."""
    from cosim.native import checked_library

    ctx = ctypes.POINTER(_StepContext)
    return checked_library("admittance-step", _STEP_SOURCE,
                           (("adm_begin", (ctx, ctypes.c_long), ctypes.c_long), ("adm_newton", (ctx,), None),
                            ("adm_inner", (ctx,), None), ("adm_outer", (ctx,), ctypes.c_long)),
                           layout=("adm_ctx_size", _StepContext))
