"""Decentralized control of a hydraulic manipulator with payload estimation (seed 004).

Index: `Actuator`, `HYDRAULIC6_ACTUATORS`, `free_subsystem`, `local_gains`,
`triangular_profile`, `payload_sensitivity`, `estimator_update`,
`GainSchedule`, `Decentralized`.

Every joint i is one subsystem: an order-3 servovalve actuator (eq. 1), state
x_i = (q_i, q_i', p_i), driving the mechanism (eq. 2-3). The constant part of
the joint's own inertia H_ii and the gravity stiffness dg_i/dq_i are moved
into the subsystem (eq. 5-9), which gives the free subsystem (eq. 10-11). A
local LQ regulator with prescribed degree of stability Pi stabilises it about
the nominal programmed control (eq. 12-15). The payload mass is estimated from
the driving torques with the sensitivity model (eq. 16-19) and the local gains
are scheduled on the estimate from gains pre-computed for a set of payloads
(as Table 2 of seed 004).

Actuator states and parameters are in joint coordinates: a cylinder driving a
revolute joint through a lever arm r appears with displacement A_p r (m3/rad).
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pinocchio as pin

from controllers import riccati
from controllers._linalg import solve
from controllers.admittance import load_robot_model
from cosim.controller import Controller, Param, Port
from cosim.design_cache import cached_design


@dataclass(frozen=True)
class Actuator:
    """An order-3 servovalve actuator in joint coordinates (eq. 1 of seed 004).

    disp: displacement, m2 (prismatic) or m3/rad (revolute); M: own moving
    inertia, kg or kg.m2; B: viscous friction, N.s/m or N.m.s/rad; beta: oil
    bulk modulus, Pa; V_t: oil volume, m3; K_q: valve flow gain, m3/(s.A);
    K_ce: flow-pressure coefficient, m3/(s.Pa); u_max: current limit of N(u), A.
    """

    disp: float
    M: float
    B: float
    beta: float
    V_t: float
    K_q: float
    K_ce: float
    u_max: float

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, b, f) of x' = A x + b N(u) + f P for x = (q, q', p), eq. (1)."""
        c = 4.0 * self.beta / self.V_t
        A = np.array([[0.0, 1.0, 0.0],
                      [0.0, -self.B / self.M, self.disp / self.M],
                      [0.0, -c * self.disp, -c * self.K_ce]])
        b = np.array([0.0, 0.0, c * self.K_q])
        f = np.array([0.0, -1.0 / self.M, 0.0])
        return A, b, f


# OUR CHOICE (seed 004 gives no actuator data): joints 1-2 revolute, driven by
# cylinders of 5 cm2 on 0.1 m lever arms; joint 3 a 5 cm2 cylinder acting along
# the arm; joints 4-6 vane motors. Valve, oil and vane numbers are the defaults
# of fmus/hydraulic_cylinder and fmus/hydraulic_vane; the moving inertias are
# the actuators' own (piston 5 kg, vane 0.005 kg.m2), the links' come from the
# mechanism model.
_CYL_ON_LEVER = Actuator(disp=5e-4 * 0.1, M=5.0 * 0.1**2, B=2000.0 * 0.1**2, beta=1e9, V_t=2.5e-4,
                         K_q=0.0333, K_ce=2e-12, u_max=0.01)
_CYL = Actuator(disp=5e-4, M=5.0, B=2000.0, beta=1e9, V_t=2.5e-4, K_q=0.0333, K_ce=2e-12, u_max=0.01)
_VANE = Actuator(disp=2e-6, M=0.005, B=0.5, beta=1e9, V_t=1e-5, K_q=0.00333, K_ce=1e-13, u_max=0.01)
HYDRAULIC6_ACTUATORS: tuple[Actuator, ...] = (_CYL_ON_LEVER, _CYL_ON_LEVER, _CYL, _VANE, _VANE, _VANE)

_T_POS = np.array([1.0, 0.0, 0.0])  # q_i = T_i x_i, eq. (4)
_T_ACC = np.array([0.0, 1.0, 0.0])  # q_i'' = T^_i x_i', eq. (5)


def free_subsystem(act: Actuator, H_ii: float, h_i: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The free subsystem of one joint: actuator plus its share of the mechanism.

    Parameters
    ----------
    act : Actuator
        The joint's actuator (eq. 1).
    H_ii : float
        Constant part of the joint's diagonal inertia, kg or kg.m2 (eq. 6).
    h_i : float
        Gravity stiffness of the joint, N/m or N.m/rad: h_i q_i is the part of
        the load linear in q_i (eq. 7).

    Returns
    -------
    A_hat : ndarray, shape (3, 3)
    b_hat, f_hat : ndarray, shape (3,)
        x' = A_hat x + b_hat N(u) + f_hat P~ with A_hat = C (A + f h_i T),
        b_hat = C b, f_hat = C f, C = (I - f H_ii T^)^-1.

    Notes
    -----
    Implements eq. (8)-(10) of seed 004.
    """
    A, b, f = act.matrices()
    C = np.linalg.inv(np.eye(3) - H_ii * np.outer(f, _T_ACC))
    return C @ (A + h_i * np.outer(f, _T_POS)), C @ b, C @ f


@cached_design("controllers.decentralized.local_gains", version="2")
def local_gains(A_hat: np.ndarray, b_hat: np.ndarray, Q: np.ndarray, r: float, Pi: float,
                *, dt: float | None = None) -> np.ndarray:
    """Local LQ gains with prescribed degree of stability Pi.

    Parameters
    ----------
    A_hat, b_hat : ndarray, shapes (3, 3), (3,)
        Free subsystem (eq. 11).
    Q : ndarray, shape (3, 3)
        State weight of eq. (13).
    r : float
        Input weight of eq. (13), 1/A2.
    Pi : float
        Degree of stability, 1/s.
    dt : float, optional
        Controller period, s. None: the continuous design of the paper.

    Returns
    -------
    ndarray, shape (3,)
        D_i with Delta u_i = -D_i Delta x_i = -r^-1 b^T K_i Delta x_i (eq. 14).

    Notes
    -----
    Implements eq. (13)-(14) of seed 004. Continuous (dt None): weighting the
    cost with exp(2 Pi t) is the ordinary LQR on A_hat + Pi I
    (`control.lqr`); every pole of A_hat - b_hat D lies left of -Pi.
    Discrete (dt given): the subsystem is sampled with a zero-order hold
    (`control.c2d`) and the weight exp(2 Pi t) becomes rho^-2k with
    rho = exp(-Pi dt): `control.dlqr` on (A_d / rho, B_d / rho), so every pole
    of A_d - B_d D has modulus below rho, the same degree of stability on the
    sampled loop. The continuous design puts the pressure pole at -5e3 to
    -1.3e4 1/s, which a 1 ms loop cannot realise; hence the discrete one.
    States are scaled to unit-order entries for the Riccati solve (pressures
    are 1e6-1e7 Pa) and the gains scaled back; the solution is checked in its
    equation (`controllers.riccati`). Cached on disk by its arguments
    (`cosim.design_cache`).
    """
    import control  # lazy: a run whose designs are cached never imports python-control (1-2 s)

    S = np.diag(1.0 / np.sqrt(np.maximum(np.diag(Q), 1e-300)))  # x = S z
    Az = solve(S, A_hat @ S)
    bz = solve(S, b_hat.reshape(3, 1))
    Qz = S.T @ Q @ S
    named = {"Q": np.diag(Q).tolist(), "r": float(r), "Pi": float(Pi)}
    what = "the local LQ gain with prescribed degree of stability (eq. 13-14)"
    fix = ("bring Q, r, Pi and the model's numbers (actuators, payloads) nearer the paper's (Table 2): weights "
           "that span too many decades, a Pi dt so large that exp(-Pi dt) is 0, or extreme masses or actuator "
           "numbers have no solution in double precision")
    if dt is None:
        K, _ = riccati.lqr(Az + Pi * np.eye(3), bz, Qz, np.array([[r]]), what=what, named=named, fix=fix)
    else:
        sysd = control.c2d(control.ss(Az, bz, np.eye(3), np.zeros((3, 1))), dt, method="zoh")
        rho = np.exp(-Pi * dt)
        with np.errstate(all="ignore"):     # rho = 0 (Pi dt > 745): the model is not finite, which dlqr refuses
            A_rho, B_rho = np.asarray(sysd.A) / rho, np.asarray(sysd.B) / rho
        K, _ = riccati.dlqr(A_rho, B_rho, Qz * dt, np.array([[r * dt]]), what=what,
                            named={**named, "dt": float(dt)}, fix=fix)
    return (np.asarray(K) @ np.linalg.inv(S)).ravel()


def triangular_profile(t: float, T: float) -> tuple[float, float, float]:
    """Path parameter s in [0, 1] of a triangular velocity profile, and s', s''.

    Notes
    -----
    The velocity rises linearly to 2/T at T/2 and falls back to 0 at T (seed
    004's example: "the triangular velocity profile ... T = 0.8 s").
    """
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t >= T:
        return 1.0, 0.0, 0.0
    a = 4.0 / T**2
    if t <= T / 2:
        return 0.5 * a * t**2, a * t, a
    tr = T - t
    return 1.0 - 0.5 * a * tr**2, a * tr, -a


def payload_inertia(mass: float, com: np.ndarray) -> pin.Inertia:
    """A point-mass payload of `mass` kg at `com` (m, last joint's frame)."""
    return pin.Inertia(float(mass), np.asarray(com, dtype=float), np.zeros((3, 3)))


def payload_sensitivity(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, a: np.ndarray,
                        com: np.ndarray, *, unit: np.ndarray | None = None) -> np.ndarray:
    """Sensitivity of the driving torques to the payload mass, S_n (eq. 17).

    Parameters
    ----------
    model, data : pinocchio.Model, pinocchio.Data
    q, v, a : ndarray, shape (model.nv,)
        Joint positions, velocities and (nominal) accelerations.
    com : ndarray, shape (3,)
        Payload centre of mass in the last joint's frame, m.
    unit : ndarray, shape (10,), optional
        ``payload_inertia(1.0, com).toDynamicParameters()``, for a caller that
        made it once (the same values: computed here when not given).

    Returns
    -------
    ndarray, shape (model.nv,)
        dP/dm_p, N.m/kg (N/kg for prismatic joints): P(m_p) = P(0) + S m_p.

    Notes
    -----
    Implements eq. (16)-(17) of seed 004 through pinocchio's joint torque
    regressor (torques are linear in the inertial parameters; a point mass
    changes the last body's parameters by m_p times those of a unit mass).
    """
    Y = pin.computeJointTorqueRegressor(model, data, q, v, a)
    last = model.njoints - 1
    dpi = payload_inertia(1.0, com).toDynamicParameters() if unit is None else unit
    return Y[:, 10 * (last - 1): 10 * last] @ dpi


def estimator_update(theta: float, dP: np.ndarray, S: np.ndarray, *, gain: float, eps: float,
                     bounds: tuple[float, float]) -> float:
    """One step of the payload estimator, eq. (19) with a scalar P_Theta.

    Parameters
    ----------
    theta : float
        Current estimate of the payload deviation, kg.
    dP : ndarray, shape (n,)
        Measured driving torques minus those of the nominal model, N.m or N.
    S : ndarray, shape (n,)
        Sensitivity `payload_sensitivity`.
    gain : float
        The scalar a that replaces P_Theta (seed 004 uses 1).
    eps : float
        Dead zone of eq. (18), same units as dP (Euclidean norm).
    bounds : (float, float)
        The set Theta of allowed values, kg; the result is projected onto it.

    Returns
    -------
    float
        The new estimate.

    Notes
    -----
    Implements eq. (18)-(19) of seed 004. The norm is numpy.linalg.norm's own
    sqrt(r . r) and the projection numpy.clip's max-then-min, in floats.
    """
    residual = dP - S * theta
    ss = float(S @ S)
    if math.sqrt(residual.dot(residual)) < eps or ss == 0.0:
        return theta
    theta = theta + gain * float(S @ residual) / ss
    return min(max(theta, bounds[0]), bounds[1])


class GainSchedule:
    """Local gains pre-computed on a payload grid, linearly interpolated.

    Parameters
    ----------
    payloads : sequence of float
        Increasing payload masses, kg (seed 004 Table 2 uses 0, 5, 10).
    gains : ndarray, shape (len(payloads), n, 3)
        D_i(theta) for every payload and joint.
    """

    def __init__(self, payloads: Sequence[float], gains: np.ndarray) -> None:
        self.payloads = np.asarray(payloads, dtype=float)
        self.gains = np.asarray(gains, dtype=float)
        if self.payloads.ndim != 1 or np.any(np.diff(self.payloads) <= 0):
            raise ValueError(f"payloads must increase strictly, found {list(payloads)}")
        if self.gains.shape[0] != self.payloads.size:
            raise ValueError("one gain set per payload is needed")

    def __call__(self, theta: float) -> np.ndarray:
        """Gains at payload `theta` (kg), shape (n, 3); clamped to the grid's ends."""
        p = self.payloads
        if theta <= p[0]:
            return self.gains[0]
        if theta >= p[-1]:
            return self.gains[-1]
        k = int(np.searchsorted(p, theta)) - 1
        w = (theta - p[k]) / (p[k + 1] - p[k])
        return (1.0 - w) * self.gains[k] + w * self.gains[k + 1]


_NMAX, _GMAX = 8, 16  # controllers/_decentralized_step.c's NMAX (joints) and GMAX (payload grid)
_STEP_SOURCE = Path(__file__).with_name("_decentralized_step.c")


class _StepContext(ctypes.Structure):
    """controllers/_decentralized_step.c's `dec_ctx`, field for field (its size checked at load)."""

    _D, _L = ctypes.c_double, ctypes.c_long
    _fields_ = [
        ("dgesv", ctypes.c_void_p), ("n", _L), ("prismatic", _L * _NMAX), ("axis", _D * (3 * _NMAX)), ("place_R", _D * (9 * _NMAX)),
        ("place_p", _D * (3 * _NMAX)), ("mass", _D * _NMAX), ("com", _D * (3 * _NMAX)), ("Ic", _D * (9 * _NMAX)),
        ("tool_R", _D * 9), ("tool_p", _D * 3), ("gravity", _D * 3), ("payload_com", _D * 3),
        ("A", _D * 3), ("d", _D * 3), ("T", _D), ("dt", _D),
        ("c", _D * _NMAX), ("disp", _D * _NMAX), ("M", _D * _NMAX), ("B", _D * _NMAX), ("K_ce", _D * _NMAX),
        ("K_q", _D * _NMAX), ("u_max", _D * _NMAX),
        ("adaptive", _L), ("ngrid", _L), ("grid", _D * _GMAX), ("gains", _D * (_GMAX * _NMAX * 3)),
        ("fixed_gains", _D * (_NMAX * 3)), ("est_gain", _D), ("est_eps", _D), ("lo", _D), ("hi", _D),
        ("theta", _D), ("q_ik", _D * _NMAX), ("have_ahead", _L), ("t_ahead", _D), ("theta_ahead", _D),
        ("q_ahead", _D * _NMAX), ("v_ahead", _D * _NMAX), ("a_ahead", _D * _NMAX), ("p_ahead", _D * _NMAX),
        ("q", _D * _NMAX), ("dq", _D * _NMAX), ("p", _D * _NMAX), ("P", _D * _NMAX),
        ("u", _D * _NMAX), ("q_nom", _D * _NMAX), ("target", _D * 3),
    ]


def _step_library() -> ctypes.CDLL:
    """controllers/_decentralized_step.c compiled into the cache on first use (`cosim.native.checked_library`)."""
    from cosim.native import checked_library

    ctx = ctypes.POINTER(_StepContext)
    return checked_library("decentralized-step", _STEP_SOURCE, (("dec_step", (ctx, ctypes.c_double), ctypes.c_int),),
                           layout=("dec_ctx_size", _StepContext))


def _numpy_dgesv() -> int | None:
    """The address of the LAPACK dgesv that numpy.linalg.solve calls (numpy's own OpenBLAS, ILP64), or None.

    Found through numpy.linalg._umath_linalg's own dependencies (dlsym searches them), so the C
    step solves its 3 x 3 systems with the routine, and so the bits, of the reference's
    numpy.linalg.solve; None (another numpy build) leaves the C step its own elimination.
    """
    from numpy.linalg import _umath_linalg

    for name in ("scipy_dgesv_64_", "dgesv_64_"):
        try:
            return ctypes.cast(getattr(ctypes.CDLL(_umath_linalg.__file__), name), ctypes.c_void_p).value
        except (AttributeError, OSError):
            continue
    return None


#: pinocchio joint types the C step handles: name -> (prismatic, axis or None for the joint's own .axis)
_JOINT_AXES = {
    "JointModelRX": (0, (1.0, 0.0, 0.0)), "JointModelRY": (0, (0.0, 1.0, 0.0)), "JointModelRZ": (0, (0.0, 0.0, 1.0)),
    "JointModelPX": (1, (1.0, 0.0, 0.0)), "JointModelPY": (1, (0.0, 1.0, 0.0)), "JointModelPZ": (1, (0.0, 0.0, 1.0)),
    "JointModelRevoluteUnaligned": (0, None), "JointModelPrismaticUnaligned": (1, None),
}


class Decentralized(Controller):
    """Decentralized LQ control with payload estimation and gain scheduling, seed 004 Fig. 1.

    Ports
    -----
    inputs: q (n, rad or m), dq (n, rad/s or m/s): joint state; p (n, Pa):
    actuator load pressures; P (n, N.m or N): driving torques/forces the
    actuators exert on the mechanism (force sensors).
    outputs: u (n, A): servovalve currents (N(u) saturated); q_nom (n, rad):
    nominal joint trajectory; theta (kg): payload estimate.

    Notes
    -----
    Implements eq. (1)-(15) (free subsystems, LQ with degree of stability Pi,
    u = u0 - D_i(theta) Delta x_i) and eq. (16)-(19) (payload estimator) of
    seed 004. The nominal trajectory is the straight tool line from A to B
    with a triangular velocity profile (joints 4-6 held), by Newton steps on
    joints 1-3. The nominal programmed control u0 is the actuator input that
    makes eq. (1) follow it under the load of the mechanism model with the
    current payload estimate (pinocchio RNEA), an assumption: the paper only
    says u0 satisfies the subsystem model and "can be generated on-line".
    H_ii and dg_i/dq_i of the free subsystems are averaged over the nominal
    trajectory (our choice; the paper calls them the "constant part").
    """

    parameters = (
        Param("model", "hydraulic6", "", "robot model: cosim.models name, URDF path or pinocchio.Model"),
        Param("frame", "tool", "", "end-effector frame whose origin follows the line A-B"),
        Param("actuators", "hydraulic6", "", "actuator table: 'hydraulic6' or a list of Actuator field maps"),
        Param("A", (0.0, 1.14, 1.342), "m", "start of the tool line (seed 004)"),
        Param("B", (-0.31, 1.14, 1.65), "m", "end of the tool line (seed 004)"),
        Param("T", 0.8, "s", "duration of the motion (seed 004)", above=0),
        Param("q_wrist", (0.0, -1.57, 0.0), "rad", "joints 4-6, held constant (seed 004)"),
        Param("q_guess", (0.0, 0.0, 0.0), "rad", "initial guess for joints 1-3 at A (Newton)"),
        Param("Pi", 5.0, "1/s", "prescribed degree of stability (Table 2 of seed 004: 5)", at_least=0),
        Param("Q", (1e4, 1e2, 1e-12), "", "state weights of eq. (13) for (q, q', p): Bryson, 1 cm, 10 cm/s, 1 MPa",
              at_least=0),
        Param("r", 1e4, "1/A2", "input weight of eq. (13): 1/u_max^2", above=0),
        Param("payloads", (0.0, 2.5, 5.0, 7.5, 10.0), "kg", "payload grid of the gain schedule (Table 2: 0, 5, 10)",
              at_least=0),
        Param("payload_com", (0.0, 0.0, 0.0), "m", "payload centre of mass in the tool frame"),
        Param("adaptive", True, "", "estimate the payload and schedule the gains; false: fixed design payload"),
        Param("payload_design", 0.0, "kg", "payload of the fixed design (adaptive: initial estimate)", at_least=0),
        Param("estimator_gain", 1.0, "", "the scalar a replacing P_Theta in eq. (19) (seed 004: 1)", at_least=0),
        Param("estimator_eps", 1.0, "N.m", "dead zone epsilon of eq. (18)", at_least=0),
    )

    def reset(self, params: Mapping[str, Any], *, dt: float) -> None:
        p = self.merged_params(params)
        self.model = load_robot_model(p["model"])
        n = self.n = self.model.nv
        self._joint_kinds = self._chain_joints(self.model)
        self.data = self.model.createData()
        self.actuators = self._actuators(p["actuators"], n)
        if not self.model.existFrame(str(p["frame"])):
            raise ValueError(f"frame {p['frame']!r} not in the model")
        self.fid = self.model.getFrameId(str(p["frame"]))
        last = self.model.njoints - 1
        if self.model.frames[self.fid].parentJoint != last:
            raise ValueError("the payload frame must be on the last joint")
        tool = self.model.frames[self.fid].placement
        self.payload_com = tool.act(np.asarray(p["payload_com"], dtype=float))
        self.base_inertia = self.model.inertias[last].copy()
        self._inertia_0 = self.base_inertia + payload_inertia(0.0, self.payload_com)
        self._inertia_last = (None, None)  # (mass, inertia) of the last set_payload with a mass
        self._unit_payload = payload_inertia(1.0, self.payload_com).toDynamicParameters()
        self.A, self.B = np.asarray(p["A"], dtype=float), np.asarray(p["B"], dtype=float)
        self._line = self.B - self.A
        self._zero_n = np.zeros(n)  # read only (pinocchio's zero acceleration)
        self.T, self.dt = float(p["T"]), dt
        self.q_wrist = np.asarray(p["q_wrist"], dtype=float)
        q = np.zeros(n)
        q[:3], q[3:] = np.asarray(p["q_guess"], dtype=float), self.q_wrist
        self.q_A = self._solve_ik(self.A, q, iterations=50)
        self._q_ik = self.q_A
        self.Pi, self.Q, self.r = float(p["Pi"]), np.diag(np.asarray(p["Q"], dtype=float)), float(p["r"])
        payloads = np.asarray(p["payloads"], dtype=float)
        self.bounds = (float(payloads[0]), float(payloads[-1]))
        self.schedule = GainSchedule(payloads, np.array([self.design_gains(m) for m in payloads]))
        self.adaptive = bool(p["adaptive"])
        self.theta = float(p["payload_design"])
        self.fixed_gains = None if self.adaptive else self.design_gains(self.theta)
        self.est_gain, self.est_eps = float(p["estimator_gain"]), float(p["estimator_eps"])
        self.data0 = self.model.createData()
        # a port has one unit: a chain with prismatic and revolute joints gets "" (unchecked)
        revolute = all(j.shortname().startswith(("JointModelR", "JointModelRevolute"))
                       for j in self.model.joints[1:])
        q_u, dq_u, tau_u = ("rad", "rad/s", "N.m") if revolute else ("", "", "")
        self.inputs = (Port("q", n, q_u), Port("dq", n, dq_u), Port("p", n, "Pa"), Port("P", n, tau_u))
        self.outputs = (Port("u", n, "A"), Port("q_nom", n, q_u), Port("theta", 1, "kg"))
        self._reset_step()

    def _reset_step(self) -> None:
        """The C step's context (controllers/_decentralized_step.c, `_step_library`) and its numpy views."""
        model, n = self.model, self.n
        if self.schedule.payloads.size > _GMAX:
            raise ValueError(f"Decentralized: {self.schedule.payloads.size} payloads; the step handles up to {_GMAX}")
        c = self._ctx = _StepContext()
        c.dgesv, c.n = _numpy_dgesv(), n
        last = model.njoints - 1
        for j, (prismatic, axis) in enumerate(self._joint_kinds, start=1):
            i = j - 1
            c.prismatic[i], c.axis[3 * i:3 * i + 3] = prismatic, axis
            place = model.jointPlacements[j]
            c.place_R[9 * i:9 * i + 9] = place.rotation.ravel().tolist()
            c.place_p[3 * i:3 * i + 3] = place.translation.tolist()
            inertia = self.base_inertia if j == last else model.inertias[j]
            c.mass[i] = inertia.mass
            c.com[3 * i:3 * i + 3] = inertia.lever.tolist()
            c.Ic[9 * i:9 * i + 9] = inertia.inertia.ravel().tolist()
        tool = model.frames[self.fid].placement
        c.tool_R[:], c.tool_p[:] = tool.rotation.ravel().tolist(), tool.translation.tolist()
        c.gravity[:] = model.gravity.linear.tolist()
        c.payload_com[:] = self.payload_com.tolist()
        c.A[:], c.d[:], c.T, c.dt = self.A.tolist(), self._line.tolist(), self.T, self.dt
        for i, act in enumerate(self.actuators):
            c.c[i] = 4.0 * act.beta / act.V_t  # eq. (1)'s 4 beta / V_t
            c.disp[i], c.M[i], c.B[i], c.K_ce[i], c.K_q[i], c.u_max[i] = (act.disp, act.M, act.B, act.K_ce, act.K_q,
                                                                          act.u_max)
        c.adaptive, c.ngrid = int(self.adaptive), self.schedule.payloads.size
        c.grid[:c.ngrid] = self.schedule.payloads.tolist()
        gains = np.zeros((_GMAX, _NMAX, 3))
        gains[:c.ngrid, :n] = self.schedule.gains
        c.gains[:] = gains.ravel().tolist()
        if self.fixed_gains is not None:
            c.fixed_gains[:3 * n] = np.asarray(self.fixed_gains, dtype=float).ravel().tolist()
        c.est_gain, c.est_eps, (c.lo, c.hi) = self.est_gain, self.est_eps, self.bounds
        c.theta = self.theta
        c.q_ik[:n] = self.q_A.tolist()
        view = lambda name: np.ctypeslib.as_array(getattr(c, name))[:n]  # noqa: E731
        self._in = tuple(view(name) for name in ("q", "dq", "p", "P"))
        self._u, self._q_nom = view("u"), view("q_nom")
        self._lib, self._ref = _step_library(), ctypes.byref(c)

    @staticmethod
    def _chain_joints(model: pin.Model) -> list[tuple[int, list[float]]]:
        """(1 if prismatic else 0, axis in the joint's frame) of every joint; ValueError unless a serial
        chain of at most 8 revolute and prismatic joints (what the C step computes)."""
        if model.nv > _NMAX:
            raise ValueError(f"Decentralized: the model has {model.nv} joints; the controller handles up to {_NMAX}")
        kinds = []
        for j in range(1, model.njoints):
            joint = model.joints[j]
            kind = _JOINT_AXES.get(joint.shortname())
            if kind is None or model.parents[j] != j - 1:
                raise ValueError(f"Decentralized: joint {model.names[j]!r} is a {joint.shortname()} (child of joint "
                                 f"{model.parents[j]}); the controller handles a serial chain of revolute and "
                                 "prismatic joints")
            axis = kind[1] if kind[1] is not None else np.asarray(joint.axis, dtype=float).tolist()
            kinds.append((kind[0], list(axis)))
        return kinds

    @staticmethod
    def _actuators(spec: Any, n: int) -> tuple[Actuator, ...]:
        acts = HYDRAULIC6_ACTUATORS if spec == "hydraulic6" else tuple(
            a if isinstance(a, Actuator) else Actuator(**dict(a)) for a in spec)
        if len(acts) != n:
            raise ValueError(f"{len(acts)} actuators given for a model with {n} joints")
        return acts

    # -- model with a payload --------------------------------------------------
    def set_payload(self, mass: float) -> None:
        """Put a point-mass payload of `mass` kg on the controller's model."""
        if mass == 0.0:  # made once in reset: the same sum every time
            self.model.inertias[self.model.njoints - 1] = self._inertia_0
            return
        if self._inertia_last[0] != mass:  # the same sum for the same mass: made once while it holds
            self._inertia_last = (mass, self.base_inertia + payload_inertia(mass, self.payload_com))
        self.model.inertias[self.model.njoints - 1] = self._inertia_last[1]

    def free_subsystems(self, mass: float) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Free subsystems (A_hat, b_hat, f_hat) of every joint for payload `mass` (kg).

        H_ii and the gravity stiffness dg_i/dq_i are averaged over nine points
        of the nominal trajectory (eq. 6-7's "constant part", our reading).
        """
        self.set_payload(mass)
        self._q_ik = self.q_A
        samples = [self.nominal(t)[0] for t in np.linspace(0.0, self.T, 9)]
        self._q_ik = self.q_A
        H = np.mean([np.diag(pin.crba(self.model, self.data, q)) for q in samples], axis=0)
        h = np.mean([self._gravity_stiffness(q) for q in samples], axis=0)
        self.set_payload(0.0)
        return [free_subsystem(act, H[i], h[i]) for i, act in enumerate(self.actuators)]

    def design_gains(self, mass: float) -> np.ndarray:
        """Local gains D_i for payload `mass` (kg), shape (n, 3): eq. (6)-(14)."""
        return np.array([local_gains(A_hat, b_hat, self.Q, self.r, self.Pi, dt=self.dt)
                         for A_hat, b_hat, _ in self.free_subsystems(mass)])

    def _gravity_stiffness(self, q: np.ndarray, eps: float = 1e-6) -> np.ndarray:
        out = np.empty(self.n)
        for i in range(self.n):
            dq = np.zeros(self.n)
            dq[i] = eps
            out[i] = (pin.computeGeneralizedGravity(self.model, self.data, q + dq)[i]
                      - pin.computeGeneralizedGravity(self.model, self.data, q - dq)[i]) / (2 * eps)
        return out

    # -- nominal trajectory ------------------------------------------------------
    def _tool(self, q: np.ndarray) -> np.ndarray:
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, self.fid).translation.copy()

    def _arm_jacobian(self, q: np.ndarray) -> np.ndarray:
        J = pin.computeFrameJacobian(self.model, self.data, q, self.fid, pin.LOCAL_WORLD_ALIGNED)
        return J[:3, :3]

    def _solve_ik(self, target: np.ndarray, q: np.ndarray, *, iterations: int = 10) -> np.ndarray:
        """Joints with the tool at target: Newton steps on joints 1-3 from q (`_solve_ik_jacobian`)."""
        return self._solve_ik_jacobian(target, q, iterations=iterations)[0]

    def _solve_ik_jacobian(self, target: np.ndarray, q: np.ndarray, *,
                           iterations: int = 10) -> tuple[np.ndarray, np.ndarray | None]:
        """Newton steps on joints 1-3 until the tool is within 1e-10 m of target; (q, arm Jacobian at q).

        The Jacobian is None when the iterations ran out (the tool then within
        1e-6 m, else ValueError). computeFrameJacobian places the tool frame
        too, bit for bit as forwardKinematics and updateFramePlacement do, so
        one kinematics pass per iterate serves the error and the Newton step;
        norms are numpy.linalg.norm's own sqrt(r . r).
        """
        q = q.copy()
        for _ in range(iterations):
            J = self._arm_jacobian(q)
            err = target - self.data.oMf[self.fid].translation
            if math.sqrt(err.dot(err)) < 1e-10:
                return q, J  # within 1e-10 m, so within 1e-6 m
            q[:3] += solve(J, err)
        err = target - self._tool(q)
        if math.sqrt(err.dot(err)) > 1e-6:
            raise ValueError(f"the tool cannot reach {target.tolist()} m with joints 1-3 (Newton did not converge)")
        return q, None

    def nominal(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nominal joint position, velocity and acceleration at time t (s), Newton warm-started from self._q_ik."""
        s, sd, sdd = triangular_profile(t, self.T)
        d = self._line
        q, J = self._solve_ik_jacobian(self.A + s * d, self._q_ik)
        self._q_ik = q
        if J is None:
            J = self._arm_jacobian(q)
        v = np.zeros(self.n)
        v[:3] = solve(J, sd * d)
        pin.forwardKinematics(self.model, self.data, q, v, self._zero_n)
        jdot_v = pin.getFrameClassicalAcceleration(self.model, self.data, self.fid, pin.LOCAL_WORLD_ALIGNED).linear
        a = np.zeros(self.n)
        a[:3] = solve(J, sdd * d - jdot_v)
        return q, v, a

    # -- control -------------------------------------------------------------------
    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        """Eq. (15) with N(u), and eq. (18)-(19), of seed 004: controllers/_decentralized_step.c's `dec_step`.

        The straightforward step (tests/reference_controllers.py's RefDecentralized)
        in C, with the mechanism's kinematics and Newton-Euler dynamics its own
        instead of pinocchio's calls: the nominal state at t and t + dt (the
        last step's look-ahead at t when t is the same float), their pressures
        under the payload estimate, the scheduled gains, u, and the estimator
        with the payload sensitivity. It agrees with the reference to rounding
        (a few ulp per step: tests/test_controller_fast_paths.py).
        """
        n = self.n
        for view, name in zip(self._in, ("q", "dq", "p", "P")):
            view[:] = np.reshape(inputs[name], n)
        if self._lib.dec_step(self._ref, t):
            target = [round(x, 6) for x in self._ctx.target]
            raise ValueError(f"the tool cannot reach {target} m with joints 1-3 (Newton did not converge)")
        self.theta = self._ctx.theta
        return {"u": self._u.copy(), "q_nom": self._q_nom.copy(), "theta": self.theta}
