"""Operational-space task control and the trocar null-space robot (seed 001, seed 000).

Index: `OpSpaceTerms`, `operational_space`, `task_space_torque`,
`null_space_projector`, `trocar_projection`, `trocar_distance`,
`critically_damped_gains`, `scale_inertias`, `wrist_force_in_base`, `OpSpace`,
`WristForceSensor`.

The task is the 3-D position of a point of the robot (the instrument tip).
With the dynamically consistent pseudo-inverse J+ = M^-1 J^T Lambda
(seed 001 eq. 9) the joint dynamics M qdd + v + g = tau (eq. 2) read, in
task space, Lambda Xdd + V + g_t = F (eq. 3-8), and the command
F = -F_e + V + g_t + Lambda f* (eq. 12; seed 000 eq. 10) leaves each
Cartesian axis a unit mass, Xdd = f* (eq. 11; seed 000 eq. 9). The algebra
is `controllers.feedback_linearization` (shared with the aob controller);
this module feeds it M, J, Jdot qd, v and g from pinocchio
(`operational_space`, `task_space_torque`).

A second, virtual robot lives in the task's null space (seed 001 Sec. IV): its
end-effector P_null is the point of the instrument closest to the trocar
(eq. 41-42), controlled in x and y towards the trocar, so the instrument
pivots about it; the distance d_tr (eq. 43) measures how well it does. Its
torque (eq. 47), with the task's induced force removed (eq. 48), is projected
into the task's null space and added to the task torque (eq. 49). The null
robot's command f*_null comes from a critically damped PD or, as in the
paper's Fig. 5, from a position-mode AOB per axis (`controllers.aob.AOB`).

The controller's model may differ from the plant's (`scale_inertias`: every
body's mass and rotational inertia scaled), and `WristForceSensor` turns a
wrist force/torque sensor's reading into the base-frame force the AOB tracks
("y_k is computed from force sensor measures projected into the base frame",
seed 001 Sec. III), quantised to the sensor's resolution.
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pinocchio as pin

from controllers.feedback_linearization import linearizing_force, operational_space_terms
from cosim.controller import Controller, Param, Port

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass
class OpSpaceTerms:
    """Operational-space terms of one point at one (q, qd); shapes for m task rows, n joints.

    Attributes
    ----------
    x : numpy.ndarray, shape (3,)
        Position of the point in the base frame, m.
    xd : numpy.ndarray, shape (m,)
        Task velocity J qd, m/s.
    J : numpy.ndarray, shape (m, n)
        Task Jacobian (linear rows, base-frame axes).
    Jdot_qd : numpy.ndarray, shape (m,)
        Jdot qd, m/s^2 (the task acceleration at qdd = 0).
    Lambda : numpy.ndarray, shape (m, m)
        Task inertia (J+)^T M J+ = (J M^-1 J^T)^-1, kg (eq. 5 of seed 001).
    Jpinv : numpy.ndarray, shape (n, m)
        Dynamically consistent pseudo-inverse M^-1 J^T Lambda (eq. 9).
    V : numpy.ndarray, shape (m,)
        Task Coriolis/centripetal force Jpinv^T v - Lambda Jdot qd, N (eq. 6).
    g : numpy.ndarray, shape (m,)
        Task gravity force Jpinv^T g(q), N (eq. 8); zero without gravity.
    g_q : numpy.ndarray, shape (n,)
        Joint gravity torque g(q), N.m or N; zero without gravity.
    """

    x: np.ndarray
    xd: np.ndarray
    J: np.ndarray
    Jdot_qd: np.ndarray
    Lambda: np.ndarray
    Jpinv: np.ndarray
    V: np.ndarray
    g: np.ndarray
    g_q: np.ndarray


def _skew(r: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def _joint_space(model: pin.Model, data: pin.Data, q: np.ndarray, qd: np.ndarray, gravity: bool):
    """M, v and g from pinocchio, then the kinematics at (q, qd, qdd = 0)."""
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle
    nle = pin.nonLinearEffects(model, data, q, qd).copy()
    g_q = pin.computeGeneralizedGravity(model, data, q).copy()
    v = nle - g_q
    g = g_q if gravity else np.zeros(model.nv)
    # kinematics last: the dynamics calls above overwrite data.v and data.a
    pin.forwardKinematics(model, data, q, qd, np.zeros(model.nv))
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    return M, v, g


def _point_terms(
    model: pin.Model,
    data: pin.Data,
    M: np.ndarray,
    v: np.ndarray,
    g: np.ndarray,
    qd: np.ndarray,
    *,
    frame_id: int,
    offset: np.ndarray,
    axes: Sequence[int],
) -> OpSpaceTerms:
    """Operational-space terms of the point fixed to `frame_id`'s body at `offset`
    (base-frame axes, m) from the frame origin; kinematics at (q, qd) must be up to date."""
    J6 = pin.getFrameJacobian(model, data, frame_id, _LWA)
    vel = pin.getFrameVelocity(model, data, frame_id, _LWA)
    acc = pin.getFrameClassicalAcceleration(model, data, frame_id, _LWA)
    w = vel.angular
    # body-fixed point p = o + r:  v_p = v_o + w x r,  a_p = a_o + alpha x r + w x (w x r)
    J3 = J6[:3] - _skew(offset) @ J6[3:]
    a3 = acc.linear + np.cross(acc.angular, offset) + np.cross(w, np.cross(w, offset))
    rows = list(axes)
    J, Jdot_qd = J3[rows], a3[rows]
    Lambda, V, g_x, Jpinv = operational_space_terms(M, J, Jdot_qd, v, g)
    return OpSpaceTerms(
        x=data.oMf[frame_id].translation + offset,
        xd=J @ qd,
        J=J,
        Jdot_qd=Jdot_qd,
        Lambda=Lambda,
        Jpinv=Jpinv,
        V=V,
        g=g_x,
        g_q=g,
    )


def operational_space(
    model: pin.Model,
    data: pin.Data,
    q: np.ndarray,
    qd: np.ndarray,
    *,
    frame_id: int,
    axes: Sequence[int] = (0, 1, 2),
    offset: np.ndarray | None = None,
    gravity: bool = True,
) -> OpSpaceTerms:
    """Operational-space terms (J, Lambda, J+, V, g_t) of a point of the robot.

    Parameters
    ----------
    model, data : pin.Model, pin.Data
        The controller's robot model and its workspace.
    q : numpy.ndarray, shape (model.nq,)
        Joint positions, rad or m.
    qd : numpy.ndarray, shape (model.nv,)
        Joint velocities, rad/s or m/s.
    frame_id : int
        Frame whose body carries the point.
    axes : sequence of int
        Task rows among the base-frame x, y, z (0, 1, 2).
    offset : numpy.ndarray, shape (3,), optional
        The point minus the frame origin, base-frame axes, m; default zero.
    gravity : bool
        Include g(q) of the model (False: g = 0, as for seed 001's
        mechanically compensated D2M2 when the plant has no gravity).

    Returns
    -------
    OpSpaceTerms
        The terms at (q, qd); `data` holds the kinematics at (q, qd, qdd = 0).

    Notes
    -----
    Implements eq. (4)-(9) of seed 001 (eq. 4-7 of seed 000): M (crba), v and
    g (nonLinearEffects, computeGeneralizedGravity), J and Jdot qd (frame
    Jacobian and classical acceleration at qdd = 0) from pinocchio, the
    algebra from `controllers.feedback_linearization.operational_space_terms`.
    """
    M, v, g = _joint_space(model, data, q, qd, gravity)
    r = np.zeros(3) if offset is None else np.asarray(offset, dtype=float)
    return _point_terms(model, data, M, v, g, np.asarray(qd, dtype=float), frame_id=frame_id, offset=r, axes=axes)


def task_space_torque(
    model: pin.Model,
    data: pin.Data,
    q: np.ndarray,
    qd: np.ndarray,
    a_task: np.ndarray,
    *,
    frame_id: int,
    axes: Sequence[int] = (0, 1, 2),
    F_e_hat: np.ndarray | None = None,
    gravity: bool = True,
) -> np.ndarray:
    """Joint torque that makes each task axis a unit mass: Xdd = a_task.

    Parameters
    ----------
    model, data : pin.Model, pin.Data
        The controller's robot model and its workspace.
    q, qd : numpy.ndarray, shape (n,)
        Joint positions (rad or m) and velocities (rad/s or m/s).
    a_task : numpy.ndarray, shape (len(axes),)
        Desired task acceleration f*, m/s^2.
    frame_id : int
        End-effector frame (its origin is the task point).
    axes : sequence of int
        Task rows among the base-frame x, y, z.
    F_e_hat : numpy.ndarray, shape (len(axes),), optional
        Estimate of the force the environment applies to the tool, N, base
        frame (the sign of `linearizing_force`); cancelled so that it does
        not disturb the unit mass. Default: none.
    gravity : bool
        Compensate the model's gravity.

    Returns
    -------
    numpy.ndarray, shape (n,)
        tau = J^T F_c + (I - J^T J+^T) g(q), N.m or N per joint, with
        F_c = -F_e_hat + V + g_t + Lambda a_task.

    Notes
    -----
    Implements eq. (12) with eq. (7) of seed 001 (eq. 10 of seed 000), the
    feedback linearisation behind eq. (40). The second term adds the part of
    gravity the task does not see, so that the whole of g(q) is compensated
    (J^T g_t + N^T g = g): without it a redundant arm's null-space motions
    sag (seed 001's D2M2 compensates all of g mechanically). It causes no
    task acceleration, so Xdd = a_task either way.

    Examples
    --------
    >>> from cosim.models import load_model, tool_frame_id
    >>> model = load_model("d2m2"); data = model.createData()
    >>> q = np.array([0.0, -0.5, 1.0, 0.0, 0.0]); qd = np.zeros(5)
    >>> tau = task_space_torque(model, data, q, qd, np.zeros(3), frame_id=tool_frame_id(model))
    >>> tau.shape
    (5,)
    """
    terms = operational_space(model, data, q, qd, frame_id=frame_id, axes=axes, gravity=gravity)
    F_c = linearizing_force(terms.Lambda, terms.V, terms.g, np.asarray(a_task, dtype=float), F_e_hat=F_e_hat)
    return terms.J.T @ F_c + null_space_projector(terms) @ terms.g_q


def null_space_projector(terms: OpSpaceTerms) -> np.ndarray:
    """Projector I - J^T J+^T of joint torques into the task's null space.

    Parameters
    ----------
    terms : OpSpaceTerms
        The task's terms (J and the dynamically consistent J+).

    Returns
    -------
    numpy.ndarray, shape (n, n)
        N^T; a torque N^T tau_0 causes no task acceleration.

    Notes
    -----
    Implements the projection of eq. (49) of seed 001.
    """
    return np.eye(terms.J.shape[1]) - terms.J.T @ terms.Jpinv.T


def trocar_projection(p_tool: Any, p_init: Any, p_trocar: Any) -> tuple[np.ndarray, float]:
    """The trocar's projection P_null onto the instrument line, and rho.

    Parameters
    ----------
    p_tool : array_like, shape (3,)
        Instrument tip (task end-effector), m.
    p_init : array_like, shape (3,)
        Starting point of the instrument (where it leaves the robot), m.
    p_trocar : array_like, shape (3,)
        Trocar point, m.

    Returns
    -------
    p_null : numpy.ndarray, shape (3,)
        P_tool + (P_init - P_tool) rho, m.
    rho : float
        -(P_tool - P_trocar).(P_init - P_tool) / |P_init - P_tool|^2: 0 at the
        tip, 1 at the instrument's start.

    Notes
    -----
    Implements eq. (41)-(42) of seed 001.
    """
    p_tool, p_init, p_trocar = (np.asarray(p, dtype=float) for p in (p_tool, p_init, p_trocar))
    u = p_init - p_tool
    rho = -float(np.dot(p_tool - p_trocar, u)) / float(np.dot(u, u))
    return p_tool + u * rho, rho


def trocar_distance(p_tool: Any, p_init: Any, p_trocar: Any) -> float:
    """Shortest distance d_tr between the instrument line and the trocar, m.

    Parameters
    ----------
    p_tool, p_init, p_trocar : array_like, shape (3,)
        Instrument tip, instrument start and trocar point, m.

    Returns
    -------
    float
        |(P_init - P_tool) x (P_tool - P_trocar)| / |P_init - P_tool|, m.

    Notes
    -----
    Implements eq. (43) of seed 001.
    """
    p_tool, p_init, p_trocar = (np.asarray(p, dtype=float) for p in (p_tool, p_init, p_trocar))
    u = p_init - p_tool
    return float(np.linalg.norm(np.cross(u, p_tool - p_trocar)) / np.linalg.norm(u))


def critically_damped_gains(tau: float) -> tuple[float, float]:
    """Gains K1 = 1/tau^2 (1/s^2), K2 = 2/tau (1/s) of a critically damped unit mass.

    Parameters
    ----------
    tau : float
        Desired time constant, s (> 0).

    Returns
    -------
    tuple of float
        (K1, K2): f* = K1 (x_d - x) + K2 (v_d - v) + a_d gives the double pole -1/tau.

    Notes
    -----
    Implements eq. (11) of seed 000.
    """
    if not tau > 0.0:
        raise ValueError(f"time constant tau = {tau} s; expected > 0")
    return 1.0 / tau**2, 2.0 / tau


def scale_inertias(model: pin.Model, scale: Any) -> pin.Model:
    """A copy of `model` whose bodies' masses and rotational inertias are scaled.

    Parameters
    ----------
    model : pin.Model
        The robot model.
    scale : float or sequence of float
        One factor for every body, or one per joint (model.njoints - 1), > 0.

    Returns
    -------
    pin.Model
        The copy: body i has mass s_i m_i and inertia s_i I_i about the same
        centre of mass, so M(q) and v(q, qd) of a controller built on it are
        those of a robot whose link data are off by the factors (the plant
        keeps the true ones).
    """
    factors = np.asarray(scale, dtype=float).reshape(-1)
    n = model.njoints - 1
    if factors.size == 1:
        factors = np.full(n, float(factors[0]))
    if factors.size != n or not np.all(np.isfinite(factors)) or np.any(factors <= 0.0):
        raise ValueError(f"OpSpace: inertia_scale {factors.tolist()}; expected one factor > 0 or {n}, one per joint")
    out = model.copy()
    for i, s in enumerate(factors, start=1):
        body = out.inertias[i]
        out.inertias[i] = pin.Inertia(body.mass * s, body.lever, body.inertia * s)
    return out


def wrist_force_in_base(F_wrist: Any, R: Any, *, resolution: float = 0.0) -> np.ndarray:
    """The force the tool applies to the environment, base frame, from a wrist F/T reading.

    Parameters
    ----------
    F_wrist : array_like, shape (3,)
        Force the tool side exerts on the last link, tool frame, N (the robot
        FMU's F_wrist[1..3]).
    R : array_like, shape (9,) or (3, 3)
        Rotation of the tool frame in the base frame (row-major if flat).
    resolution : float
        The sensor's force resolution, N: each channel is rounded to a
        multiple of it before the rotation (0: none).

    Returns
    -------
    numpy.ndarray, shape (3,)
        -R q(F_wrist): positive along a base axis when the tool pushes the
        environment that way (the sign of `controllers.aob.AOB`'s input f).

    Notes
    -----
    Seed 001 Sec. III: "y_k is computed from force sensor measures projected
    into the base frame". Quantisation acts on the sensor's own channels (its
    ADC), hence before the projection.
    """
    return np.array(_wrist_force(F_wrist, R, resolution))


def _wrist_force(F_wrist: Any, R: Any, resolution: float) -> list:
    """`wrist_force_in_base` in plain floats: round half to even (np.round's) and -R F row by row.

    A quarter of the numpy form's cost; the rotation's sums round as written here (r0 F0 + r1 F1) + r2 F2,
    where numpy's 3 x 3 product may fuse them (BLAS): an ulp apart.
    """
    F = np.asarray(F_wrist, dtype=float).reshape(-1).tolist()
    r = np.asarray(R, dtype=float).reshape(-1).tolist()
    if len(F) != 3 or len(r) != 9:
        raise ValueError(f"wrist_force_in_base: F_wrist has {len(F)} values and R {len(r)}; expected 3 and 9")
    if resolution > 0.0:
        F = [resolution * (round(q) if math.isfinite(q) else q) for q in (f / resolution for f in F)]
    f0, f1, f2 = F
    return [-(r[0] * f0 + r[1] * f1 + r[2] * f2), -(r[3] * f0 + r[4] * f1 + r[5] * f2),
            -(r[6] * f0 + r[7] * f1 + r[8] * f2)]


def _vector(name: str, value: Any, size: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size != size:
        raise ValueError(f"OpSpace: {name} has {arr.size} values; expected {size}")
    return arr


def _load(model: Any) -> pin.Model:
    if isinstance(model, pin.Model):
        return model
    from cosim.models import load_model  # lazy: robot data only when a name is given

    return load_model(str(model))


def _tool_id(model: pin.Model, tool: str) -> int:
    from cosim.models import tool_frame_id

    return tool_frame_id(model, tool or None)


def _joint_unit(model: pin.Model) -> str:
    """'rad' or 'm' if all joints agree, '' (rad or m per joint) otherwise.

    A port has one unit; a mixed chain (the d2m2) gets '' and the per-joint
    units stay with the robot FMU's q[i] variables.
    """
    kinds = {"m" if j.shortname().startswith("JointModelP") else "rad" for j in model.joints[1:]}
    return kinds.pop() if len(kinds) == 1 else ""


_NMAX, _KMAX = 8, 6  # controllers/_opspace_step.c's NMAX (joints) and KMAX (rows of A)
_STEP_SOURCE = Path(__file__).with_name("_opspace_step.c")


class _TrocarContext(ctypes.Structure):
    """controllers/_opspace_step.c's `ops_ctx`, field for field (its size checked at load)."""

    _D = ctypes.c_double
    _fields_ = [
        ("n", ctypes.c_long), ("k", ctypes.c_long), ("nn", ctypes.c_long), ("axes", ctypes.c_long * 3),
        ("gravity", ctypes.c_long), ("null_pd", ctypes.c_long), ("projected", ctypes.c_long),
        ("compensate", ctypes.c_long),
        ("joint_damping", _D), ("K1_null", _D), ("K2_null", _D), ("trocar", _D * 3),
        ("t_p", _D * 3), ("R_p", _D * 9), ("base", _D * 3), ("support", ctypes.c_long * _NMAX),
        ("Minv", ctypes.c_void_p), ("v", ctypes.c_void_p), ("g", ctypes.c_void_p), ("J", ctypes.c_void_p),
        ("oMi", ctypes.c_void_p), ("vj", ctypes.c_void_p), ("aj", ctypes.c_void_p),
        ("qd", _D * _NMAX),
        ("J6", _D * (6 * _NMAX)), ("acc", _D * 6), ("w", _D * 3), ("X", _D * 3), ("p_init", _D * 3),
        ("f_t", _D * 3), ("f_hat", _D * 3), ("f_null", _D * 3),
        ("tau", _D * _NMAX), ("xd_all", _D * _KMAX), ("p_null", _D * 3), ("e", _D * 3), ("d_tr", _D),
        ("A", _D * (_KMAX * _NMAX)), ("G", _D * (_KMAX * (_KMAX + 3))), ("tau0", _D * _NMAX), ("a_p", _D * 3),
    ]


def _trocar_library() -> ctypes.CDLL:
    """controllers/_opspace_step.c compiled into the cache on first use (`cosim.native.checked_library`)."""
    from cosim.native import checked_library

    ctx = ctypes.POINTER(_TrocarContext)
    return checked_library("opspace-step", _STEP_SOURCE,
                           (("ops_begin", (ctx,), None), ("ops_end", (ctx,), None), ("ops_step", (ctx,), None)),
                           layout=("ops_ctx_size", _TrocarContext))


def _pinocchio_address(get, order: str = "F") -> int:
    """The address of the array `get()` returns from a pinocchio Data, checked to be a view of Data's own
    memory (the same address on every call, not a copy) in the memory order `order` (Eigen's column-major
    "F"; data.Minv is row-major, "C"), which the trocar step reads in place."""
    a, b = get(), get()
    if a.flags["OWNDATA"] or a.ctypes.data != b.ctypes.data or not a.flags[f"{order}_CONTIGUOUS"]:
        raise ValueError(f"OpSpace: this pinocchio ({pin.__version__}) returns copies of its Data arrays; "
                         "the trocar step reads them in place (pin 3 and 4 return views)")
    return a.ctypes.data


class OpSpace(Controller):
    """Operational-space position control of the tool with the trocar null-space robot.

    Ports
    -----
    inputs: q (n, rad or m), qd (n, rad/s or m/s): joint state;
    with ``command: x_des``: x_des (3, m), v_des (3, m/s);
    with ``command: f_star``: f_star (3, m/s^2), the task acceleration f*_t
    itself (the output ``a`` of `controllers.aob.AOB`, which already holds
    eq. 40's -K2 Xdot);
    with ``use_f_hat: true``: f_hat (3, N), the estimated contact force,
    positive when the tool pushes into the environment (the aob's ``f_hat``,
    eq. 40's F_e_hat), base frame.
    outputs: tau (n, N.m or N): joint torques; x (3, m), xd (3, m/s): task
    position and velocity; x_des (3, m): the reference (not with f_star);
    with a trocar: P_null (3, m), the null robot's end-effector (eq. 41), and
    d_tr (m), the instrument-trocar distance (eq. 43).

    Notes
    -----
    Implements eq. (40) of seed 001 with the task acceleration f*_t of a
    critically damped PD (seed 000 eq. 11) or given from outside, and the
    null-space robot of eq. (41)-(49): tau = tau_t + (I - J^T J+^T) tau_null,
    tau_t = J^T (f_hat + V_t + g_t + Lambda_t f*_t),
    tau_null = J_null^T (f_hat,null + V_null - F_i,null + Lambda_null f*_null) + g(q),
    F_i,null = the x, y rows of Lambda_t f*_t (eq. 48), f*_null the
    critically damped PD (time constant tau_null) of P_null's x, y towards
    the trocar's, at rest. V_null and Lambda_null are those of the virtual
    robot (its point P_null fixed on the instrument, Jacobian J_null),
    footnote 7's reading of eq. (47). The joint gravity g(q) in tau_null
    replaces eq. (47)'s g_null: projected, it is the part of gravity the task
    does not compensate, so that all of g(q) is (J^T g_t + N^T g = g),
    standing in for the D2M2's mechanical compensation. ``joint_damping``
    adds -D qd to tau_null (it damps what neither robot controls, e.g. the
    PUMA's sixth joint). Xdot is not low-pass filtered (the paper filters
    it; the controller sees the plant's exact qd).

    With ``null_control: aob`` f*_null is the command a of a position-mode
    AOB per null axis (seed 001 Fig. 5, eq. 44-46: plant 1/s^2 with the
    deadtime ``null_Td``, time constant ``tau_null``, Table I's null rows
    ``null_Q11``, ``null_Qii``, ``null_Qp``, ``null_R``), measuring P_null's
    x, y and holding them at the trocar's (it measures P_null - trocar, with
    set-point 0, so that its state estimate starts where the robot is).
    ``null_inertia: projected`` replaces Lambda_null by the inertia the null
    robot has inside the task's null space, (J_null M^-1 N^T J_null^T)^-1:
    with it the projected null robot is eq. 44's unit double integrator; with
    the virtual robot's own Lambda_null (eq. 47 as printed) only a few per cent
    of f*_null reaches P_null on the d2m2 model. ``inertia_scale`` builds the
    controller on `scale_inertias` of the model: the plant is then not the
    controller's model.
    """

    parameters = (
        Param("model", "d2m2", "", "robot model of the controller: built-in name or .urdf path"),
        Param("tool", "", "", "end-effector frame ('' = the model's tool frame)"),
        Param("command", "target", "", "'target' (x_target, optional circle), 'x_des' or 'f_star' inputs"),
        Param("x_target", (), "m", "task target (3); empty: hold the first measured position"),
        Param("circle_radius", 0.0, "m", "radius of a circle in the x-y plane starting at x_target", at_least=0),
        Param("circle_frequency", 0.0, "Hz", "revolutions per second on the circle"),
        Param("tau_task", 0.05, "s", "task time constant: K1 = 1/tau^2, K2 = 2/tau (seed 000 eq. 11)", above=0),
        Param("gravity", True, "", "compensate the model's gravity (seed 001's D2M2 does it mechanically)"),
        Param("use_f_hat", False, "", "add the contact force estimate f_hat (input port) to the command"),
        Param("trocar", (), "m", "trocar point (3); empty: no null-space robot"),
        Param("instrument_base", (0.0, 0.0, 0.4), "m", "P_init, the instrument start, in the tool frame"),
        Param("null_axes", (0, 1), "", "base-frame rows the null robot controls (seed 001: x, y)",
              integer=True, at_least=0, at_most=2),
        Param("tau_null", 0.0035, "s", "null-space time constant (seed 001 Table I: 0.0035)", above=0),
        Param("compensate_induced", True, "", "remove the induced force F_i,null of eq. 48"),
        Param("joint_damping", 0.0, "N.m.s/rad", "joint damping added to the null-space torque", at_least=0),
        Param("null_control", "pd", "", "null robot command: 'pd' (critically damped, tau_null) or 'aob' (Fig. 5)"),
        Param("null_Td", 0.0035, "s", "null AOB: deadtime of its design (seed 001 eq. 1: 5h)", above=0),
        Param("null_Q11", 0.7, "", "null AOB: Q entry of the position state (Table I)", at_least=0),
        Param("null_Qii", 1e-12, "", "null AOB: Q entries of the other states (Table I)", at_least=0),
        Param("null_Qp", 3500.0, "", "null AOB: Q entry of the active state (Table I Q_8,8)", at_least=0),
        Param("null_R", 100.0, "", "null AOB: measurement noise (Table I R_k)", above=0),
        Param("null_inertia", "virtual", "", "Lambda_null of eq. 47: 'virtual' (the null robot's own) or "
                                             "'projected' ((J_null M^-1 N^T J_null^T)^-1, docs/seed001_rig.md)"),
        Param("inertia_scale", 1.0, "", "factor on every body's mass and inertia in the controller's model "
                                        "(scalar or one per joint); 1: the model as loaded", above=0),
    )

    def reset(self, params: Mapping[str, Any], *, dt: float) -> None:
        p = self.merged_params(params)
        self.model = _load(p["model"])
        if np.any(np.asarray(p["inertia_scale"], dtype=float) != 1.0):
            self.model = scale_inertias(self.model, p["inertia_scale"])
        self.data = self.model.createData()
        self.frame_id = _tool_id(self.model, str(p["tool"]))
        n = self.model.nv
        self.command = str(p["command"])
        if self.command not in ("target", "x_des", "f_star"):
            raise ValueError(f"OpSpace: command {self.command!r}; expected 'target', 'x_des' or 'f_star'")
        xt = p["x_target"]
        self._x_target = _vector("x_target", xt, 3) if len(xt) else None
        self.radius, self.omega = float(p["circle_radius"]), 2.0 * np.pi * float(p["circle_frequency"])
        self.K1, self.K2 = critically_damped_gains(float(p["tau_task"]))
        self.gravity, self.use_f_hat = bool(p["gravity"]), bool(p["use_f_hat"])
        self.trocar = _vector("trocar", p["trocar"], 3) if len(p["trocar"]) else None
        self.instrument_base = _vector("instrument_base", p["instrument_base"], 3)
        if self.trocar is not None and not np.linalg.norm(self.instrument_base) > 0.0:
            raise ValueError("OpSpace: instrument_base is the tool point itself; the instrument needs a length")
        self.null_axes = [int(a) for a in p["null_axes"]]
        if not set(self.null_axes) <= {0, 1, 2} or len(set(self.null_axes)) != len(self.null_axes):
            raise ValueError(f"OpSpace: null_axes {self.null_axes}; expected distinct rows among 0, 1, 2")
        self.K1_null, self.K2_null = critically_damped_gains(float(p["tau_null"]))
        self.compensate_induced = bool(p["compensate_induced"])
        self.joint_damping = float(p["joint_damping"])
        self.null_control = str(p["null_control"])
        if self.null_control not in ("pd", "aob"):
            raise ValueError(f"OpSpace: null_control {self.null_control!r}; expected 'pd' or 'aob'")
        self.null_inertia = str(p["null_inertia"])
        if self.null_inertia not in ("virtual", "projected"):
            raise ValueError(f"OpSpace: null_inertia {self.null_inertia!r}; expected 'virtual' or 'projected'")
        self._null_aob = None
        if self.null_control == "aob" and self.trocar is not None:
            self._null_aob_params = {
                "axes": len(self.null_axes), "mode": "position", "K2": 0.0, "tau": float(p["tau_null"]),
                "Td": float(p["null_Td"]), "Q11": float(p["null_Q11"]), "Qii": float(p["null_Qii"]),
                "Qp": float(p["null_Qp"]), "R": float(p["null_R"]), "kalman": "online",
                "f_d": 0.0,  # it measures P_null - trocar: x_hat starts at the true 0, not at 0 m from the base
            }
            self._null_aob = self._new_null_aob(dt)
        unit = _joint_unit(self.model)
        rate = f"{unit}/s" if unit else ""
        inputs = [Port("q", n, unit, "joint positions"), Port("qd", n, rate, "joint velocities")]
        if self.command == "x_des":
            inputs += [Port("x_des", 3, "m"), Port("v_des", 3, "m/s")]
        elif self.command == "f_star":
            inputs += [Port("f_star", 3, "m/s2")]
        if self.use_f_hat:
            inputs.append(Port("f_hat", 3, "N", "contact force estimate, positive into the environment"))
        self.inputs = tuple(inputs)
        effort = {"rad": "N.m", "m": "N"}.get(unit, "")
        outputs = [Port("tau", n, effort, "joint torques (N.m or N)"), Port("x", 3, "m"), Port("xd", 3, "m/s")]
        if self.command != "f_star":
            outputs.append(Port("x_des", 3, "m", "task reference"))
        if self.trocar is not None:
            outputs += [Port("P_null", 3, "m"), Port("d_tr", 1, "m")]
        self.outputs = tuple(outputs)
        # the step's buffers
        self._zero_n, self._zero3, self._eye, self._M = np.zeros(n), np.zeros(3), np.eye(n), np.empty((n, n))
        self._lower = np.tril(np.ones((n, n), dtype=bool), -1)
        self._x, self._xd, self._x_des = np.empty(3), np.empty(3), np.empty(3)
        self._tau = np.empty(n)
        self._out: dict[str, Any] = {"x": self._x, "xd": self._xd, "tau": self._tau}
        if self.trocar is not None:
            self._reset_trocar_step()

    def _reset_trocar_step(self) -> None:
        """The trocar step's context for controllers/_opspace_step.c (`_trocar_library`) and its numpy views."""
        n = self.model.nv
        if n > _NMAX:
            raise ValueError(f"OpSpace: a trocar step for {n} joints; it handles up to {_NMAX}")
        self._model_g0 = self.model.copy()  # v(q, qd) = nle without gravity
        self._model_g0.gravity = pin.Motion.Zero()
        self._data_g0 = self._model_g0.createData()
        self._lib = _trocar_library()
        c = self._ctx = _TrocarContext()
        nn = len(self.null_axes)
        c.n, c.k, c.nn = n, 3 + nn, nn
        for i, a in enumerate(self.null_axes):
            c.axes[i] = a
        c.gravity, c.null_pd = int(self.gravity), int(self._null_aob is None)
        c.projected, c.compensate = int(self.null_inertia == "projected"), int(self.compensate_induced)
        c.joint_damping, c.K1_null, c.K2_null = self.joint_damping, self.K1_null, self.K2_null
        c.trocar[:] = self.trocar.tolist()
        # pinocchio's results, read in place by the C step: M^-1, nle of the g = 0 model, g, the joint
        # Jacobians, and the placement, velocity and acceleration of the tool's joint
        data, j = self.data, self.model.frames[self.frame_id].parentJoint
        c.Minv = _pinocchio_address(lambda: data.Minv, "C")
        c.v = _pinocchio_address(lambda: self._data_g0.nle)
        c.g = _pinocchio_address(lambda: data.g)
        c.J = _pinocchio_address(lambda: data.J)
        c.oMi = _pinocchio_address(lambda: data.oMi[j].rotation)
        if _pinocchio_address(lambda: data.oMi[j].translation) != c.oMi + 9 * 8:
            raise ValueError("OpSpace: pinocchio's SE3 is not a rotation followed by its translation")
        c.vj = _pinocchio_address(lambda: data.v[j].vector)
        c.aj = _pinocchio_address(lambda: data.a[j].vector)
        placement = self.model.frames[self.frame_id].placement
        c.t_p[:] = placement.translation.tolist()
        c.R_p[:] = placement.rotation.reshape(-1).tolist()  # row-major
        c.base[:] = self.instrument_base.tolist()
        supports = set(self.model.supports[j])
        for i, joint in enumerate(self.model.joints[1:], start=1):
            if joint.nv != 1:
                raise ValueError(f"OpSpace: joint {self.model.names[i]} has {joint.nv} velocities; the trocar step "
                                 "takes one-velocity joints")
            c.support[joint.idx_v] = int(i in supports)
        view = lambda name, *shape: np.ctypeslib.as_array(getattr(c, name))[:math.prod(shape)].reshape(shape)  # noqa: E731
        self._c = {name: view(name, *shape) for name, shape in (
            ("qd", (n,)), ("X", (3,)), ("f_t", (3,)), ("f_hat", (3,)), ("f_null", (nn,)), ("tau", (n,)),
            ("xd_all", (3 + nn,)), ("p_null", (3,)), ("e", (nn,)))}
        # outputs are the context's own memory (overwritten by the next step)
        self._tau, self._p_null, self._xd = self._c["tau"], self._c["p_null"], self._c["xd_all"][:3]
        self._out = {"x": self._c["X"], "xd": self._xd, "tau": self._tau, "P_null": self._p_null}
        ref = ctypes.byref(c)
        lib = self._lib
        self._begin, self._end, self._whole = (lambda: lib.ops_begin(ref)), (lambda: lib.ops_end(ref)), (
            lambda: lib.ops_step(ref))

    def _new_null_aob(self, dt: float) -> Controller:
        """The null robot's position AOB (seed 001 Fig. 5), reset with ``_null_aob_params``."""
        from controllers.aob import AOB

        aob = AOB()
        try:
            aob.reset(self._null_aob_params, dt=dt)
        except ValueError as exc:
            raise ValueError(f"OpSpace: the null robot's AOB (tau_null, null_Td, null_Q11 .. null_R): {exc}") from None
        return aob

    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        """Eq. (40)-(49) of seed 001 with one M^-1 for both robots (see the class Notes).

        Without a trocar: `_task_step`. With A = [J; J_n] the task's rows and the null robot's, everything the
        step needs is G = A M^-1 [A^T, v, g, tau_0] (one M^-1 from pinocchio's
        computeMinverse, two small matrix products): Lambda = (J M^-1 J^T)^-1
        (eq. 5), J+^T y = Lambda J M^-1 y (eq. 9), so V + g_t = Lambda (J M^-1
        (v + g) - Jdot qd) (eq. 6, 8), the projector of eq. (49) is N^T y =
        y - J^T Lambda J M^-1 y, and the projected Lambda_null is (G_nn - G_nt
        Lambda G_tn)^-1. The 3 x 3 (and null-robot) algebra is plain floats;
        the torque is one product A^T coef + tau_0. The result equals the
        straightforward step (tests/reference_controllers.py) up to rounding
        (a few ulp per step, not bit for bit: tests/test_controller_fast_paths.py).
        Vector outputs are this controller's own arrays, overwritten by the next
        step (copy what you keep).
        """
        q = np.asarray(inputs["q"], dtype=float)
        qd = np.asarray(inputs["qd"], dtype=float)
        if q.ndim != 1 or qd.ndim != 1:
            q, qd = q.reshape(-1), qd.reshape(-1)
        if self.trocar is None:
            return self._task_step(t, inputs, q, qd)
        model, data, c = self.model, self.data, self._c
        # joint space (eq. 2): M^-1, v from the model without gravity, g; then the kinematics at
        # (q, qd, qdd = 0) and the joint Jacobians from them. The C step reads the results in
        # pinocchio's Data (`_reset_trocar_step`)
        pin.computeMinverse(model, data, q)
        pin.nonLinearEffects(self._model_g0, self._data_g0, q, qd)
        if self.gravity:
            pin.computeGeneralizedGravity(model, data, q)
        pin.forwardKinematics(model, data, q, qd, self._zero_n)
        pin.computeJointJacobians(model, data)  # from data.oMi of forwardKinematics
        c["qd"][:] = qd
        if self.use_f_hat:
            c["f_hat"][:] = inputs["f_hat"]
        if self.command == "f_star" and self._null_aob is None:
            c["f_t"][:] = inputs["f_star"]
            self._whole()
        else:
            self._begin()
            if self._null_aob is not None:  # Fig. 5: a position AOB per null axis, measuring P_null - trocar
                e = c["e"]  # read before the aob returns (it copies its input)
                c["f_null"][:] = self._null_aob.step(t, {"x": e if len(e) > 1 else float(e[0])})["a"]
            if self.command == "f_star":
                c["f_t"][:] = inputs["f_star"]
            else:
                c["f_t"][:] = self._task_command(t, inputs, c["X"].tolist(), self._xd.tolist())
            self._end()
        out = self._out
        out["d_tr"] = self._ctx.d_tr
        return out

    def _task_step(self, t: float, inputs: Mapping[str, Any], q: np.ndarray, qd: np.ndarray) -> dict[str, Any]:
        """The step without a null robot (seed 000's and seed 003's arms): eq. (40), (49).

        The operations of the straightforward step (`operational_space`,
        tests/reference_controllers.py) in its order, bit for bit, minus what
        allocates: seed003_sac_paper's diverging law amplifies a change of
        rounding beyond 10 x the reference's own spread across OpenBLAS kernels
        (docs/BENCHMARKS.md), so here the shared M^-1 is not used.
        """
        model, data, fid = self.model, self.data, self.frame_id
        M = self._M
        U = pin.crba(model, data, q)  # crba fills the upper triangle
        np.copyto(M, U)
        np.copyto(M, U.T, where=self._lower)
        nle = pin.nonLinearEffects(model, data, q, qd)
        g_q = pin.computeGeneralizedGravity(model, data, q)
        v = nle - g_q
        g = g_q.copy() if self.gravity else self._zero_n
        # kinematics at (q, qd, qdd = 0), after the dynamics (which overwrite data.v and data.a)
        pin.forwardKinematics(model, data, q, qd, self._zero_n)
        pin.computeJointJacobians(model, data, q)
        oMf = pin.updateFramePlacement(model, data, fid)
        J = pin.getFrameJacobian(model, data, fid, _LWA)[:3].copy()
        acc = pin.getFrameClassicalAcceleration(model, data, fid, _LWA)
        Lam, V, g_t, Jpinv = operational_space_terms(M, J, acc.linear, v, g)  # eq. (4)-(9)
        x, xd, out = self._x, self._xd, self._out
        x[:] = oMf.translation
        np.matmul(J, qd, out=xd)
        if self.command == "f_star":
            f_t = np.asarray(inputs["f_star"], dtype=float)
        else:
            f_t = np.array(self._task_command(t, inputs, x.tolist(), xd.tolist()))
        f_hat = np.asarray(inputs["f_hat"], dtype=float) if self.use_f_hat else self._zero3
        # eq. (12), (7): F_t = Lambda f* + V + g_t + f_hat; eq. (49): tau = tau_t + (I - J^T J+^T) tau_0
        tau = J.T @ (Lam @ f_t + V + g_t + f_hat)
        np.add(tau, (self._eye - J.T @ Jpinv.T) @ (g - self.joint_damping * qd), out=self._tau)
        return out

    def _task_command(self, t: float, inputs: Mapping[str, Any], X: list, xd: list) -> list:
        """f*_t = a_d + K2 (v_d - xd) + K1 (x_d - x) (seed 000 eq. 11), on the x_des inputs or the target's circle."""
        K1, K2 = self.K1, self.K2
        if self.command == "x_des":
            x_d, v_d = np.asarray(inputs["x_des"], dtype=float).tolist(), np.asarray(inputs["v_des"], dtype=float).tolist()
            a_d = (0.0, 0.0, 0.0)
        else:
            if self._x_target is None:
                self._x_target = np.array(X)
            r, w = self.radius, self.omega
            c, s = math.cos(w * t), math.sin(w * t)
            x0, x1, x2 = self._x_target.tolist()
            x_d = [x0 + r * (c - 1.0), x1 + r * s, x2 + r * 0.0]
            rw, rww = r * w, -r * w * w
            v_d = [rw * -s, rw * c, rw * 0.0]
            a_d = (rww * c, rww * s, rww * 0.0)
        self._x_des[:] = x_d
        self._out["x_des"] = self._x_des
        return [a_d[i] + K2 * (v_d[i] - xd[i]) + K1 * (x_d[i] - X[i]) for i in range(3)]


class WristForceSensor(Controller):
    """A wrist force sensor read into the base frame: f = -R q(F_wrist) (`wrist_force_in_base`).

    Ports
    -----
    inputs: F_wrist (3, N): the tool side's force on the last link, tool
    frame (the robot FMU's F_wrist[1..3], with its own Gaussian noise_force);
    R (9): the tool frame's rotation in the base frame, row-major (the robot
    FMU's R[1..9]).
    outputs: f (3, N): the force the tool applies to the environment, base
    frame, positive into it (the aob's input f).

    Notes
    -----
    Seed 001 Sec. III ("y_k is computed from force sensor measures projected
    into the base frame"); ``resolution`` is the sensor's quantum per
    channel, applied before the projection.
    """

    parameters = (
        Param("resolution", 0.0, "N", "force resolution of each sensor channel (0: not quantised)", at_least=0),
    )

    def reset(self, params: Mapping[str, Any], *, dt: float) -> None:
        p = self.merged_params(params)
        self.resolution = float(p["resolution"])
        self.inputs = (Port("F_wrist", 3, "N", "tool side's force on the last link, tool frame"),
                       Port("R", 9, "", "tool frame rotation in the base frame, row-major"))
        self.outputs = (Port("f", 3, "N", "force into the environment, base frame"),)
        self._f = np.zeros(3)
        self._out = {"f": self._f}

    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        """f = -R q(F_wrist), into the reused output array (`wrist_force_in_base`)."""
        self._f[:] = _wrist_force(inputs["F_wrist"], inputs["R"], self.resolution)
        return self._out
