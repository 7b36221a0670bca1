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

import math
from dataclasses import dataclass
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


def _inv3(r0: Sequence[float], r1: Sequence[float], r2: Sequence[float]) -> list:
    """Inverse of the 3 x 3 matrix of rows r0[:3], r1[:3], r2[:3] by its adjugate, in plain floats (nested lists).

    A tenth of numpy.linalg.inv's cost on a 3 x 3; the matrices here are
    Lambda^-1 = J M^-1 J^T, symmetric positive definite (well away from singular
    where the task is).
    """
    (a, b, c), (d, e, f), (g, h, i) = r0[:3], r1[:3], r2[:3]
    c00, c01, c02 = e * i - f * h, f * g - d * i, d * h - e * g
    s = 1.0 / (a * c00 + b * c01 + c * c02)
    return [[c00 * s, (c * h - b * i) * s, (b * f - c * e) * s],
            [c01 * s, (a * i - c * g) * s, (c * d - a * f) * s],
            [c02 * s, (b * g - a * h) * s, (a * e - b * d) * s]]


def _inv_small(A: Sequence[Sequence[float]]) -> list:
    """Inverse of a 1 x 1, 2 x 2 or 3 x 3 matrix (nested lists) in closed form."""
    if len(A) == 1:
        return [[1.0 / A[0][0]]]
    if len(A) == 2:
        (a, b), (c, d) = A
        s = 1.0 / (a * d - b * c)
        return [[d * s, -b * s], [-c * s, a * s]]
    return _inv3(*A)


def _dot3(u: Sequence[float], v: Sequence[float]) -> float:
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _point_acc(a_o: Sequence[float], w: Sequence[float], alpha: Sequence[float], r: Sequence[float]) -> tuple:
    """a_p = a_o + alpha x r + w x (w x r), m/s^2: the acceleration of the body-fixed point o + r.

    Plain floats, numpy.cross's products (a1 b2 - a2 b1, ...) in `_point_terms`' order,
    at a tenth of the cost.
    """
    (o0, o1, o2), (w0, w1, w2), (a0, a1, a2), (r0, r1, r2) = a_o, w, alpha, r
    c0, c1, c2 = w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0
    return (o0 + (a1 * r2 - a2 * r1) + (w1 * c2 - w2 * c1),
            o1 + (a2 * r0 - a0 * r2) + (w2 * c0 - w0 * c2),
            o2 + (a0 * r1 - a1 * r0) + (w0 * c1 - w1 * c0))


def _trocar_point(p_tool: Sequence[float], p_init: Sequence[float], p_trocar: Sequence[float]
                  ) -> tuple[list, float]:
    """P_null (eq. 41-42) and d_tr (eq. 43) in plain floats: `trocar_projection`, `trocar_distance`."""
    (x0, x1, x2), (i0, i1, i2), (t0, t1, t2) = p_tool, p_init, p_trocar
    u0, u1, u2 = i0 - x0, i1 - x1, i2 - x2
    e0, e1, e2 = x0 - t0, x1 - t1, x2 - t2
    uu = u0 * u0 + u1 * u1 + u2 * u2
    rho = -(e0 * u0 + e1 * u1 + e2 * u2) / uu
    c0, c1, c2 = u1 * e2 - u2 * e1, u2 * e0 - u0 * e2, u0 * e1 - u1 * e0
    d_tr = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2) / math.sqrt(uu)
    return [x0 + u0 * rho, x1 + u1 * rho, x2 + u2 * rho], d_tr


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
    F = np.asarray(F_wrist, dtype=float)
    if resolution > 0.0:
        F = resolution * np.round(F / resolution)
    return -(np.asarray(R, dtype=float).reshape(3, 3) @ F)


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
        Param("circle_radius", 0.0, "m", "radius of a circle in the x-y plane starting at x_target"),
        Param("circle_frequency", 0.0, "Hz", "revolutions per second on the circle"),
        Param("tau_task", 0.05, "s", "task time constant: K1 = 1/tau^2, K2 = 2/tau (seed 000 eq. 11)"),
        Param("gravity", True, "", "compensate the model's gravity (seed 001's D2M2 does it mechanically)"),
        Param("use_f_hat", False, "", "add the contact force estimate f_hat (input port) to the command"),
        Param("trocar", (), "m", "trocar point (3); empty: no null-space robot"),
        Param("instrument_base", (0.0, 0.0, 0.4), "m", "P_init, the instrument start, in the tool frame"),
        Param("null_axes", (0, 1), "", "base-frame rows the null robot controls (seed 001: x, y)"),
        Param("tau_null", 0.0035, "s", "null-space time constant (seed 001 Table I: 0.0035)"),
        Param("compensate_induced", True, "", "remove the induced force F_i,null of eq. 48"),
        Param("joint_damping", 0.0, "N.m.s/rad", "joint damping added to the null-space torque"),
        Param("null_control", "pd", "", "null robot command: 'pd' (critically damped, tau_null) or 'aob' (Fig. 5)"),
        Param("null_Td", 0.0035, "s", "null AOB: deadtime of its design (seed 001 eq. 1: 5h)"),
        Param("null_Q11", 0.7, "", "null AOB: Q entry of the position state (Table I)"),
        Param("null_Qii", 1e-12, "", "null AOB: Q entries of the other states (Table I)"),
        Param("null_Qp", 3500.0, "", "null AOB: Q entry of the active state (Table I Q_8,8)"),
        Param("null_R", 100.0, "", "null AOB: measurement noise (Table I R_k)"),
        Param("null_inertia", "virtual", "", "Lambda_null of eq. 47: 'virtual' (the null robot's own) or "
                                             "'projected' ((J_null M^-1 N^T J_null^T)^-1, docs/seed001_rig.md)"),
        Param("inertia_scale", 1.0, "", "factor on every body's mass and inertia in the controller's model "
                                        "(scalar or one per joint); 1: the model as loaded"),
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
        n_null = len(self.null_axes) if self.trocar is not None else 0
        self._k = k = 3 + n_null  # rows of A = [J; J_n]
        self._zero_n, self._zero3, self._eye, self._M = np.zeros(n), np.zeros(3), np.eye(n), np.empty((n, n))
        self._Minv = np.empty((n, n))
        self._lower = np.tril(np.ones((n, n), dtype=bool), -1)
        self._B = np.zeros((n, k + 3), order="F")  # columns A^T, v, g, tau_0 (contiguous)
        self._AT, self._v_col, self._g_col, self._tau0_col = (self._B[:, :k], self._B[:, k], self._B[:, k + 1],
                                                              self._B[:, k + 2])
        self._model_g0 = self.model.copy()  # v(q, qd) = nle without gravity
        self._model_g0.gravity = pin.Motion.Zero()
        self._data_g0 = self._model_g0.createData()
        self._tau0_coef = [0.0, 0.0, 1.0]  # B @ (coef + this) = A^T coef + tau_0
        self._T = np.zeros((k, 6))  # A = T J6 (see step)
        self._T[:3, :3] = np.eye(3)
        for i, a in enumerate(self.null_axes[:n_null]):
            self._T[3 + i, a] = 1.0
        self._T_null, self._TT = self._T[3:, 3:], self._T.T
        self._trocar_list = self.trocar.tolist() if self.trocar is not None else None
        self._x, self._xd, self._x_des = np.empty(3), np.empty(3), np.empty(3)
        self._p_null, self._tau = np.empty(3), np.empty(n)
        self._out: dict[str, Any] = {"x": self._x, "xd": self._xd, "tau": self._tau}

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
        model, data, fid, k = self.model, self.data, self.frame_id, self._k
        B, AT = self._B, self._AT  # B: columns A^T (k), v, g (0 without gravity), tau_0 = g - D qd
        # joint space (eq. 2): M^-1 (pinocchio's Python binding returns it symmetric, both
        # triangles), v from the model without gravity, g
        Minv = pin.computeMinverse(model, data, q)
        self._v_col[:] = pin.nonLinearEffects(self._model_g0, self._data_g0, q, qd)
        if self.gravity:
            g_q = pin.computeGeneralizedGravity(model, data, q)
            self._g_col[:] = g_q
            if self.joint_damping:
                np.subtract(g_q, self.joint_damping * qd, out=self._tau0_col)
            else:
                self._tau0_col[:] = g_q
        elif self.joint_damping:
            np.multiply(qd, -self.joint_damping, out=self._tau0_col)
        # kinematics at (q, qd, qdd = 0)
        pin.forwardKinematics(model, data, q, qd, self._zero_n)
        pin.computeJointJacobians(model, data, q)
        oMf = pin.updateFramePlacement(model, data, fid)
        J6 = pin.getFrameJacobian(model, data, fid, _LWA)
        acc = pin.getFrameClassicalAcceleration(model, data, fid, _LWA)
        X = oMf.translation.tolist()
        a_t = acc.linear.tolist()  # the task point is the frame origin: J = J_v, Jdot qd = a_o
        out = self._out
        p_null, d_tr = _trocar_point(X, oMf.act(self.instrument_base).tolist(), self._trocar_list)
        r = [p_null[0] - X[0], p_null[1] - X[1], p_null[2] - X[2]]
        # the null robot's end-effector P_null = o + r on the same body (eq. 41-42, footnote 7):
        # J_p = J_v - [r]x J_w, so A = [J; J_n] = T J6 with T = [[I, 0], [rows of I, rows of -[r]x]]
        r0, r1, r2 = r
        minus_skew = ((0.0, r2, -r1), (-r2, 0.0, r0), (r1, -r0, 0.0))
        self._T_null[:] = [minus_skew[a] for a in self.null_axes]
        np.matmul(J6.T, self._TT, out=AT)
        a_p = _point_acc(a_t, pin.getFrameVelocity(model, data, fid, _LWA).angular.tolist(),
                         acc.angular.tolist(), r)
        G = (AT.T @ (Minv @ B)).tolist()  # A M^-1 [A^T, v, g, tau_0]: rows task (3) then null
        xd_all = (qd @ AT).tolist()       # A qd: task velocity, then the null point's
        self._xd[:] = xd_all[:3]
        self._x[:] = X
        if self.command == "f_star":
            f_t = np.asarray(inputs["f_star"], dtype=float).tolist()
        else:
            f_t = self._task_command(t, inputs, X, xd_all)
        f_hat = np.asarray(inputs["f_hat"], dtype=float).tolist() if self.use_f_hat else [0.0, 0.0, 0.0]
        # Lambda (eq. 5) and eq. (12) with (6), (8): F_t = Lambda (f_t + J M^-1 (v + g) - Jdot qd) + f_hat
        G0, G1, G2 = G[0], G[1], G[2]
        Lam = L0, L1, L2 = _inv3(G0, G1, G2)
        b = [f_t[0] + G0[k] + G0[k + 1] - a_t[0] - G0[k + 2], f_t[1] + G1[k] + G1[k + 1] - a_t[1] - G1[k + 2],
             f_t[2] + G2[k] + G2[k + 1] - a_t[2] - G2[k + 2]]
        axes, nn = self.null_axes, k - 3
        Gn = G[3:]
        if self._null_aob is None:  # critically damped PD of P_null's axes to the trocar's, at rest
            f_null = [self.K1_null * (self._trocar_list[a] - p_null[a]) - self.K2_null * xd_all[3 + i]
                      for i, a in enumerate(axes)]
        else:  # Fig. 5: a position AOB per null axis, measuring P_null - trocar
            e = [p_null[a] - self._trocar_list[a] for a in axes]
            a_cmd = self._null_aob.step(t, {"x": np.array(e) if nn > 1 else e[0]})["a"]
            f_null = list(a_cmd) if nn > 1 else [float(a_cmd)]
        # eq. (47): F_null = Lambda_null f*_null + V_null + f_hat, V_null = Lambda_n (J_n M^-1 v - Jdot_n qd)
        # with the virtual robot's own Lambda_n = (J_n M^-1 J_n^T)^-1 (footnote 7)
        Lam_n = _inv_small([row[3:k] for row in Gn])
        c_n = [Gn[i][k] - a_p[a] for i, a in enumerate(axes)]
        if self.null_inertia == "projected":  # (J_n M^-1 N^T J_n^T)^-1 = (G_nn - G_nt Lambda G_tn)^-1
            LG = [[_dot3(Lam[i], [G[0][3 + j], G[1][3 + j], G[2][3 + j]]) for j in range(nn)] for i in range(3)]
            Lam_p = _inv_small([[Gn[i][3 + j] - (Gn[i][0] * LG[0][j] + Gn[i][1] * LG[1][j] + Gn[i][2] * LG[2][j])
                                 for j in range(nn)] for i in range(nn)])
            F_null = [sum(Lam_p[i][j] * f_null[j] + Lam_n[i][j] * c_n[j] for j in range(nn)) + f_hat[a]
                      for i, a in enumerate(axes)]
        else:
            F_null = [sum(Lam_n[i][j] * (f_null[j] + c_n[j]) for j in range(nn)) + f_hat[a]
                      for i, a in enumerate(axes)]
        if self.compensate_induced:  # eq. (48): minus the rows of Lambda f_t
            F_null = [F_null[i] - _dot3(Lam[a], f_t) for i, a in enumerate(axes)]
        # tau_null = tau_0 + J_n^T F_null; tau = tau_null + J^T (Lambda (b - J M^-1 J_n^T F_null) + f_hat)
        c = [b[i] - sum(G[i][3 + j] * F_null[j] for j in range(nn)) for i in range(3)]
        coef = [f_hat[0] + _dot3(L0, c), f_hat[1] + _dot3(L1, c), f_hat[2] + _dot3(L2, c)] + F_null
        self._p_null[:] = p_null
        out["P_null"] = self._p_null
        out["d_tr"] = d_tr
        coef += self._tau0_coef
        np.matmul(B, coef, out=self._tau)  # tau = A^T coef + tau_0 (B's v and g columns get 0)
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
        Param("resolution", 0.0, "N", "force resolution of each sensor channel (0: not quantised)"),
    )

    def reset(self, params: Mapping[str, Any], *, dt: float) -> None:
        p = self.merged_params(params)
        self.resolution = float(p["resolution"])
        if not (self.resolution >= 0.0 and math.isfinite(self.resolution)):
            raise ValueError(f"WristForceSensor: resolution = {p['resolution']} N; expected a finite value >= 0")
        self.inputs = (Port("F_wrist", 3, "N", "tool side's force on the last link, tool frame"),
                       Port("R", 9, "", "tool frame rotation in the base frame, row-major"))
        self.outputs = (Port("f", 3, "N", "force into the environment, base frame"),)

    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        """f = -R q(F_wrist)."""
        return {"f": wrist_force_in_base(inputs["F_wrist"], inputs["R"], resolution=self.resolution)}
