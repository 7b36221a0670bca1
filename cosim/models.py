"""Built-in robot models as pinocchio models, and the robot FMU's build resources.

Index: `MODELS`, `TOOL_FRAME`, `load_model`, `tool_frame_id`, `puma560`, `d2m2`,
`planar3`, `hydraulic6`, `robot_resources`, `robot_model_description`,
`model_text`.

Every built-in model is a serial chain returned as a `pin.Model` with an
operational frame named ``"tool"`` (`TOOL_FRAME`) on the last joint: the
end-effector point and the frame of the wrist force/torque sensor of the
``robot`` FMU (docs/fmus.md). Every number carries its source; where a paper
gives none (D2M2, the planar 3-DOF arm) the chosen values sit in one table
at the top of the function and are marked as our choice.

Controllers load their own model through `load_model`, so a scenario can give
the plant FMU one model and the controller another (the papers' model
mismatch) just by naming two models or two URDF files.

The ``robot`` FMU gets its model at build time: `robot_resources` (called by
`cosim.build.build_fmu("robot", options=...)`) writes ``resources/model.txt``
(`model_text`) and a ``modelDescription.xml`` sized for the model's n joints
(`robot_model_description`).
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import sys
import tempfile
import threading
import uuid
from xml.sax.saxutils import quoteattr
from pathlib import Path
from typing import Callable, Mapping

import numpy as np
import pinocchio as pin

#: Name of the end-effector (tool) frame of every built-in model.
TOOL_FRAME = "tool"

_GRAVITY = 9.81  # m/s^2, standard gravity rounded as in the papers' simulations


# --------------------------------------------------------------------------- helpers


def _rot_x(alpha: float) -> np.ndarray:
    return pin.utils.rotate("x", alpha)


def _inertia(mass: float, com, diag) -> pin.Inertia:
    """Spatial inertia from mass (kg), centre of mass (m) and principal moments
    about the centre of mass (kg m^2, axes of the link frame)."""
    return pin.Inertia(float(mass), np.asarray(com, float), np.diag(np.asarray(diag, float)))


def _rod(mass: float, length: float, axis: int, radius: float = 0.02) -> pin.Inertia:
    """A uniform solid cylinder of `length` along link axis `axis` (0, 1, 2),
    its centre of mass at mid length: I_axial = m r^2 / 2,
    I_transverse = m (3 r^2 + L^2) / 12."""
    com = np.zeros(3)
    com[axis] = length / 2
    transverse = mass * (3 * radius**2 + length**2) / 12
    diag = np.full(3, transverse)
    diag[axis] = mass * radius**2 / 2
    return _inertia(mass, com, diag)


def _chain(name: str, joints, tool: pin.SE3) -> pin.Model:
    """A serial pin.Model from (joint_model, placement, inertia) triples and
    the tool frame's placement on the last joint."""
    model = pin.Model()
    model.name = name
    parent, frame = 0, 0
    for k, (jmodel, placement, inertia) in enumerate(joints, start=1):
        parent = model.addJoint(parent, jmodel, placement, f"joint{k}")
        frame = model.addJointFrame(parent, frame)
        model.appendBodyToJoint(parent, inertia, pin.SE3.Identity())
        frame = model.addBodyFrame(f"link{k}", parent, pin.SE3.Identity(), frame)
    model.addFrame(pin.Frame(TOOL_FRAME, parent, frame, tool, pin.FrameType.OP_FRAME))
    model.gravity = pin.Motion(np.array([0, 0, -_GRAVITY, 0, 0, 0]))
    return model


# --------------------------------------------------------------------------- models


def puma560() -> pin.Model:
    """Unimation PUMA 560, Armstrong-Khatib-Burdick (1986) parameters.

    Returns
    -------
    pin.Model
        6 revolute joints, SI units, tool frame at the wrist centre (the
        origin of link frame 6).

    Notes
    -----
    Kinematics (modified DH: alpha_{i-1}, a_{i-1}, d_i) and inertial data
    (mass, centre of mass in link frame i, principal moments about the centre
    of mass) as in Corke's Robotics Toolbox ``mdl_puma560akb`` / ``puma560akb.py``,
    which transcribes B. Armstrong, O. Khatib, J. Burdick, "The explicit
    dynamic model and inertial parameters of the PUMA 560 arm", ICRA 1986.
    Link 1's mass is 0 there (AKB give only its inertia about axis 1, 0.35
    kg m^2). Motor armature inertia, gear ratios and friction are left out:
    the FMU's joint friction parameters stand in for the latter. The base
    frame is AKB's frame 0, whose origin is on axis 1 at the height of the
    shoulder (not the floor). The robot of seeds 000 and 003.
    """
    # alpha_{i-1} [rad], a_{i-1} [m], d_i [m]   (mdl_puma560akb)
    dh = [
        (0.0, 0.0, 0.0),
        (-math.pi / 2, 0.0, 0.2435),
        (0.0, 0.4318, -0.0934),
        (math.pi / 2, -0.0203, 0.4331),
        (-math.pi / 2, 0.0, 0.0),
        (math.pi / 2, 0.0, 0.0),
    ]
    mass = [0.0, 17.4, 4.8, 0.82, 0.34, 0.09]  # kg
    com = [  # m, in link frame i
        (0.0, 0.0, 0.0),
        (0.068, 0.006, -0.016),
        (0.0, -0.070, 0.014),
        (0.0, 0.0, -0.019),
        (0.0, 0.0, 0.0),
        (0.0, 0.0, 0.032),
    ]
    inertia = [  # Ixx, Iyy, Izz about the centre of mass, kg m^2
        (0.0, 0.0, 0.35),
        (0.13, 0.524, 0.539),
        (0.066, 0.0125, 0.066),
        (1.8e-3, 1.8e-3, 1.3e-3),
        (0.3e-3, 0.3e-3, 0.4e-3),
        (0.15e-3, 0.15e-3, 0.04e-3),
    ]
    joints = []
    for (alpha, a, d), m, c, i in zip(dh, mass, com, inertia):
        placement = pin.SE3(_rot_x(alpha), np.array([a, 0.0, 0.0]) + _rot_x(alpha) @ np.array([0.0, 0.0, d]))
        joints.append((pin.JointModelRZ(), placement, _inertia(m, c, i)))
    return _chain("puma560", joints, pin.SE3.Identity())


def d2m2() -> pin.Model:
    """D2M2 surgical slave (seed 001, Fig. 2): one prismatic, four revolute joints.

    Returns
    -------
    pin.Model
        Joint 1 prismatic along the vertical z axis; joints 2 and 3 revolute
        about z (SCARA-like); joints 4 and 5 a wrist (about x, then y) holding
        the 0.40 m medical instrument, whose tip is the tool frame.

    Notes
    -----
    Seed 001 gives the structure ("the first joint is prismatic and the
    others are revolute with scara-like disposition", direct drive, low
    friction, gravity mechanically compensated) and the instrument's 40 cm
    height, but no link data (they are in its ref. [10]). Every number in
    the table below except the instrument length is OUR CHOICE: plausible
    values for a light direct-drive table-top arm. The virtual parallelogram
    of Fig. 2 is not modelled: the chain is a plain serial one. Gravity is
    pinocchio's default; the paper's robot compensates it mechanically, which
    a controller does by gravity compensation from this model.
    """
    # ---- our choice (no numbers in seed 001), except L_TOOL -------------------
    column_height = 0.30          # m, base to the SCARA plane at q1 = 0
    l2, l3 = 0.25, 0.25           # m, the two SCARA links
    m1, m2, m3 = 4.0, 1.5, 1.0    # kg, carriage on the prismatic axis, SCARA links
    m4, m5 = 0.3, 0.2             # kg, wrist bodies
    l_tool = 0.40                 # m, medical instrument height (seed 001, Fig. 1 caption)
    m_tool = 0.1                  # kg, instrument ("the weight of the medical instrument is small")
    # ---------------------------------------------------------------------------
    carriage = _inertia(m1, (0, 0, 0), (0.02, 0.02, 0.02))
    wrist5 = _rod(m_tool, -l_tool, 2, radius=0.004) + _inertia(m5, (0, 0, 0), (1e-4, 1e-4, 1e-4))
    joints = [
        (pin.JointModelPZ(), pin.SE3(np.eye(3), np.array([0, 0, column_height])), carriage),
        (pin.JointModelRZ(), pin.SE3.Identity(), _rod(m2, l2, 0)),
        (pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([l2, 0, 0])), _rod(m3, l3, 0)),
        (pin.JointModelRX(), pin.SE3(np.eye(3), np.array([l3, 0, 0])), _inertia(m4, (0, 0, 0), (1e-4, 1e-4, 1e-4))),
        (pin.JointModelRY(), pin.SE3.Identity(), wrist5),
    ]
    return _chain("d2m2", joints, pin.SE3(np.eye(3), np.array([0, 0, -l_tool])))


def planar3() -> pin.Model:
    """Planar 3-DOF arm in the vertical x-z plane (seed 002, Fig. 5).

    Returns
    -------
    pin.Model
        3 revolute joints about y; at q = 0 the arm points along +x; the tool
        frame is at the tip of link 3.

    Notes
    -----
    Seed 002 shows the arm (Fig. 5: three links, the external force along x)
    but gives no link lengths or masses in its text. The table below is OUR
    CHOICE: uniform rods of 0.5, 0.4 and 0.2 m and 1.5, 1.0 and 0.5 kg. Gravity
    acts in the plane (-z), as the paper's PD with gravity compensation implies.
    The rotation about +y turns +x towards -z, so a positive q lowers the arm.

    Why these masses: the paper's simulation (Table III, 5 kg and 5 kg m^2
    desired inertia) is stable, and law (24) is stable only if the desired
    inertia exceeds the robot's apparent inertia (eq. 12's M_d > M; in
    Cartesian form Lambda_d - J_b^-T Lambda_c positive definite). Links of
    5, 3 and 1 kg violate it (an eigenvalue of about -1.5 kg at elbow poses)
    and (24) diverges; 1.5, 1.0 and 0.5 kg satisfy it with margin. This is a
    physical constraint the paper's arm must meet, not a fit to a printed
    number.
    """
    # ---- our choice (no numbers in seed 002) ----------------------------------
    lengths = (0.5, 0.4, 0.2)   # m
    masses = (1.5, 1.0, 0.5)    # kg: light enough that Table III's Md exceeds the apparent inertia
    # ---------------------------------------------------------------------------
    joints, offset = [], 0.0
    for length, mass in zip(lengths, masses):
        joints.append((pin.JointModelRY(), pin.SE3(np.eye(3), np.array([offset, 0, 0])), _rod(mass, length, 0)))
        offset = length
    return _chain("planar3", joints, pin.SE3(np.eye(3), np.array([lengths[-1], 0, 0])))


def hydraulic6() -> pin.Model:
    """6-DOF hydraulic manipulator of seed 004 (Table 1, Fig. 2).

    Returns
    -------
    pin.Model
        Joint 1 revolute about the vertical z axis (the column), joint 2
        revolute about x (shoulder), joint 3 prismatic along the arm
        (telescopic, hydraulic cylinder, along y at q = 0), joints 4-6 a
        revolute wrist (vane actuators): roll about the arm axis y, pitch
        about x, roll about y; tool frame at the tip of link 6.

    Notes
    -----
    The paper says the first three joints are driven by hydraulic cylinders
    and that "the first two d.o.f. are revolute, but driven by linear
    actuators" with a non-linear relation to the joint angle, which reads as:
    joint 3 is prismatic (a cylinder acting directly). Table 1 (mass m_i,
    length l_i, J_ix, J_iy, J_iz) is badly garbled by OCR; the readable
    numbers are 1.2, 0.322, 27.8, 22.34, "OOS" (0.05), 2.33, 0.33, 0.26,
    1.142, 0.14, 2.98, 2.98, 0.004, .0007, 0.004, .0009, 0.004, .0009, 3.701,
    1.21. OUR READING (one plausible assignment, not certain):

    - l1 = 1.2 m (column), l2 = 0.322 m (shoulder offset), l3 = 1.142 m
      (arm; the task's y = 1.14 m matches it), l4 = 0.14 m, l5 = 0.05 m
      (the "OOS"), l6 = 0.05 m (not readable; set equal to l5);
    - m2 = 27.8 kg, m3 = 22.34 kg, m4 = 2.33 kg, m5 = 0.33 kg, m6 = 0.26 kg;
      m1 does not matter for the dynamics (link 1 only turns about its own
      vertical axis), only J1z = 3.701 kg m^2 does;
    - link 3: J3x = J3z = 2.98 kg m^2 (about the centre of mass, transverse;
      a 22.34 kg, 1.142 m rod gives 2.4, so the reading is consistent); its
      axial moment is not readable: 0.298 kg m^2 (a tenth, our choice);
      link 2: J2x = 1.21 kg m^2 (about its joint axis), J2y = J2z = 1.21;
    - links 4-6: J = (0.004, 0.004, 0.0007), (0.004, 0.004, 0.0009),
      (0.004, 0.004, 0.0009) kg m^2 (transverse, transverse, axial).

    Centres of mass are at mid length of each link (our choice). Actuator
    dynamics (order-3 cylinder and vane models, eq. 1) are not part of the
    rigid-body model; the payload of seed 004 is the FMU's payload parameter.
    """
    # ---- our reading of Table 1 (see Notes) -----------------------------------
    l1, l2, l3, l4, l5, l6 = 1.2, 0.322, 1.142, 0.14, 0.05, 0.05   # m
    m1, m2, m3, m4, m5, m6 = 0.0, 27.8, 22.34, 2.33, 0.33, 0.26    # kg
    j1z = 3.701                                                     # kg m^2
    j2 = 1.21                                                       # kg m^2
    j3 = 2.98                                                       # kg m^2
    j4, j5, j6 = (0.004, 0.004, 0.0007), (0.004, 0.004, 0.0009), (0.004, 0.004, 0.0009)
    # ---------------------------------------------------------------------------
    y = np.array([0.0, 1.0, 0.0])
    joints = [
        (pin.JointModelRZ(), pin.SE3.Identity(), _inertia(m1, (0, 0, l1 / 2), (0.0, 0.0, j1z))),
        (pin.JointModelRX(), pin.SE3(np.eye(3), np.array([0, 0, l1])), _inertia(m2, l2 / 2 * y, (j2, j2, j2))),
        (pin.JointModelPY(), pin.SE3(np.eye(3), l2 * y), _inertia(m3, l3 / 2 * y, (j3, 0.1 * j3, j3))),
        (pin.JointModelRY(), pin.SE3(np.eye(3), l3 * y), _inertia(m4, l4 / 2 * y, (j4[0], j4[2], j4[1]))),
        (pin.JointModelRX(), pin.SE3(np.eye(3), l4 * y), _inertia(m5, l5 / 2 * y, (j5[0], j5[2], j5[1]))),
        (pin.JointModelRY(), pin.SE3(np.eye(3), l5 * y), _inertia(m6, l6 / 2 * y, (j6[0], j6[2], j6[1]))),
    ]
    return _chain("hydraulic6", joints, pin.SE3(np.eye(3), l6 * y))


#: Built-in model name -> function returning a fresh pin.Model.
MODELS: dict[str, Callable[[], pin.Model]] = {
    "puma560": puma560,
    "d2m2": d2m2,
    "planar3": planar3,
    "hydraulic6": hydraulic6,
}


def load_model(name_or_urdf: str) -> pin.Model:
    """A built-in model by name, or a robot from a URDF file.

    Parameters
    ----------
    name_or_urdf : str
        A key of `MODELS` (``"puma560"``, ``"d2m2"``, ``"planar3"``,
        ``"hydraulic6"``) or the path of a file ending in ``.urdf``, parsed by
        `pin.buildModelFromUrdf` (fixed base).

    Returns
    -------
    pin.Model
        A new model; the caller may change it.

    Raises
    ------
    ValueError
        For an unknown name or a URDF file that does not exist.
    """
    if name_or_urdf.endswith(".urdf"):
        path = Path(name_or_urdf)
        if not path.is_file():
            raise ValueError(f"URDF file {name_or_urdf!r} not found")
        return _parse_urdf(path)
    try:
        return MODELS[name_or_urdf]()
    except KeyError:
        raise ValueError(
            f"unknown robot model {name_or_urdf!r}: use one of {', '.join(MODELS)} or a path ending in .urdf"
        ) from None


_URDF_LOCK = threading.Lock()      # the parse borrows the process's stderr (fd 2)
log = logging.getLogger(__name__)


def _parse_urdf(path: Path) -> pin.Model:
    """`pin.buildModelFromUrdf`, with what its parser (urdfdom) prints taken for what it is.

    urdfdom reports a value it cannot read (``iyy="-inf"``, ``xyz="1 x 0"``) on stderr and
    goes on: pinocchio then returns a model with, for instance, that link's rotational
    inertia all zeros, and a run simulated another robot than the file's. So stderr is
    taken during the parse: an ``Error:`` line of urdfdom's makes the file refused (a
    ValueError with its first errors); its warnings are logged; anything else is written
    back to stderr.
    """
    with _URDF_LOCK, tempfile.TemporaryFile() as captured:
        sys.stderr.flush()
        saved = os.dup(2)
        failure: Exception | None = None
        try:
            os.dup2(captured.fileno(), 2)
            try:
                model = pin.buildModelFromUrdf(str(path))
            except (ValueError, RuntimeError) as exc:
                failure = exc
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        captured.seek(0)
        text = captured.read(1 << 20).decode(errors="replace")
    errors, other = [], []
    for line in text.splitlines():
        head = line.strip()
        if head.startswith("Error:"):
            errors.append(head[len("Error:"):].strip())
        elif head.startswith("Warning:"):
            log.warning("URDF %s: %s", path, head[len("Warning:"):].strip())
        elif head and not head.startswith("at line "):       # urdfdom's second line: its own source file
            other.append(line)
    if other:
        sys.stderr.write("\n".join(other) + "\n")
    if errors or failure is not None:
        raise ValueError(f"URDF file {str(path)!r} does not parse: " + "; ".join(errors[:3] or [str(failure)]))
    _check_physical(model, path)
    return model


def _check_physical(model: pin.Model, path: Path) -> None:
    """ValueError naming the link unless every body's mass, centre of mass and rotational inertia are
    finite, the mass not negative and the inertia positive semi-definite, and every joint's placement
    and axis finite: what a URDF's numbers can make that no robot has (a mass of -1, an inertia of 1e300
    beside a negative one)."""
    for j in range(1, model.njoints):
        body, name = model.inertias[j], model.names[j]
        inertia = np.asarray(body.inertia)
        if not (math.isfinite(body.mass) and body.mass >= 0.0):
            raise ValueError(f"URDF file {str(path)!r}: the body of joint {name!r} has a mass of {body.mass:g} kg "
                             "(the links' masses moved by it, summed): a mass is finite and not negative")
        if not (np.all(np.isfinite(body.lever)) and np.all(np.isfinite(inertia))):
            raise ValueError(f"URDF file {str(path)!r}: the body of joint {name!r} has a centre of mass "
                             f"{np.asarray(body.lever).tolist()} and inertia {inertia.tolist()}: not finite")
        scale = float(np.max(np.abs(inertia), initial=0.0))
        if np.min(np.linalg.eigvalsh(0.5 * (inertia + inertia.T)), initial=0.0) < -1e-9 * max(scale, 1e-300):
            raise ValueError(f"URDF file {str(path)!r}: the rotational inertia of the body of joint {name!r} is not "
                             f"positive semi-definite ({inertia.tolist()})")
        placement = model.jointPlacements[j]
        if not (np.all(np.isfinite(placement.translation)) and np.all(np.isfinite(placement.rotation))):
            raise ValueError(f"URDF file {str(path)!r}: the origin of joint {name!r} is not finite")


def tool_frame_id(model: pin.Model, tool: str | None = None) -> int:
    """Id of the end-effector frame: `tool` if given, else ``"tool"`` if the
    model has it, else the last frame attached to the last joint.

    Raises
    ------
    ValueError
        If `tool` names no frame of the model.
    """
    name = tool if tool is not None else TOOL_FRAME
    if model.existFrame(name):
        return model.getFrameId(name)
    if tool is not None:
        raise ValueError(f"model {model.name!r} has no frame {tool!r}")
    last = model.njoints - 1
    return max(k for k, f in enumerate(model.frames) if f.parentJoint == last)


# --------------------------------------------------------------------------- robot FMU resources

#: Format version of resources/model.txt, checked by fmus/robot/sources/model.c.
MODEL_TEXT_VERSION = 1

_NO_LIMIT = 1e10  # N m or N: the torque limit used when a model gives none


def _joint_axis(model: pin.Model, j: int) -> tuple[str, np.ndarray]:
    """("R" or "P", unit axis in the joint frame) of 1-DOF joint j, or ValueError."""
    jmodel = model.joints[j]
    name = model.names[j]
    if jmodel.nq != 1 or jmodel.nv != 1:
        raise ValueError(
            f"joint {name!r} ({jmodel.shortname()}) has nq={jmodel.nq}, nv={jmodel.nv}: the robot FMU "
            "takes 1-DOF revolute and prismatic joints only (a URDF 'continuous' joint becomes a "
            "2-coordinate joint in pinocchio: give it type 'revolute' with limits)"
        )
    jdata = jmodel.createData()
    jmodel.calc(jdata, np.zeros(1))
    s = np.asarray(jdata.S).reshape(6)
    lin, ang = s[:3], s[3:]
    if np.linalg.norm(ang) < 1e-12 and abs(np.linalg.norm(lin) - 1) < 1e-9:
        return "P", lin
    if np.linalg.norm(lin) < 1e-12 and abs(np.linalg.norm(ang) - 1) < 1e-9:
        return "R", ang
    raise ValueError(f"joint {name!r} ({jmodel.shortname()}) is neither revolute nor prismatic")


def _check_serial(model: pin.Model) -> None:
    if model.njoints < 2:
        raise ValueError(f"model {model.name!r} has no joints")
    for j in range(1, model.njoints):
        if model.parents[j] != j - 1:
            raise ValueError(
                f"model {model.name!r} is not a serial chain: joint {model.names[j]!r} hangs on "
                f"{model.names[model.parents[j]]!r}, not on the joint before it"
            )


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in np.asarray(values, float).ravel())


def model_text(model: pin.Model, *, tool: str | None = None) -> str:
    """The robot FMU's resources/model.txt for a serial pinocchio model.

    Parameters
    ----------
    model : pin.Model
        A serial chain of 1-DOF revolute and prismatic joints.
    tool : str, optional
        Name of the end-effector frame (default: see `tool_frame_id`).

    Returns
    -------
    str
        Line-oriented text, numbers in SI units, printed to round-trip
        (``repr`` of the double)::

            cosim-robot-model 1
            name <model name>
            joints <n>
            joint <R|P> <axis 3> <placement R 9 row-major> <placement p 3> \
<mass> <com 3> <inertia about com: xx xy xz yy yz zz>
            ... (n joint lines, base to tip)
            tool <R 9 row-major> <p 3>
            gravity <g 3>

        A joint's placement is pinocchio's ``model.jointPlacements[j]`` (the
        joint frame in its parent joint's frame at q = 0), the inertia is
        ``model.inertias[j]`` in the joint frame, the tool placement is the
        end-effector frame in the last joint's frame.

    Raises
    ------
    ValueError
        If the model is not a serial chain of 1-DOF revolute or prismatic joints.
    """
    _check_serial(model)
    fid = tool_frame_id(model, tool)
    frame = model.frames[fid]
    last = model.njoints - 1
    if frame.parentJoint != last:
        raise ValueError(f"end-effector frame {frame.name!r} is not attached to the last joint {model.names[last]!r}")
    lines = [f"cosim-robot-model {MODEL_TEXT_VERSION}", f"name {model.name or 'robot'}", f"joints {last}"]
    for j in range(1, last + 1):
        kind, axis = _joint_axis(model, j)
        placement, inertia = model.jointPlacements[j], model.inertias[j]
        i3 = inertia.inertia
        lines.append(
            f"joint {kind} {_fmt(axis)} {_fmt(placement.rotation)} {_fmt(placement.translation)} "
            f"{_fmt([inertia.mass])} {_fmt(inertia.lever)} "
            f"{_fmt([i3[0, 0], i3[0, 1], i3[0, 2], i3[1, 1], i3[1, 2], i3[2, 2]])}"
        )
    lines.append(f"tool {_fmt(frame.placement.rotation)} {_fmt(frame.placement.translation)}")
    lines.append(f"gravity {_fmt(model.gravity.linear)}")
    return "\n".join(lines) + "\n"


_UNITS = {
    # name: BaseUnit attributes
    "rad": 'rad="1"',
    "rad/s": 'rad="1" s="-1"',
    "rad/s2": 'rad="1" s="-2"',
    "m": 'm="1"',
    "m/s": 'm="1" s="-1"',
    "m/s2": 'm="1" s="-2"',
    "N": 'kg="1" m="1" s="-2"',
    "N.m": 'kg="1" m="2" s="-2"',
    "N.m.s/rad": 'kg="1" m="2" s="-1" rad="-1"',
    "N.s/m": 'kg="1" s="-1"',
    "kg": 'kg="1"',
    "1": "",
}


def robot_model_description(model: pin.Model, *, tool: str | None = None, guid_source: str = "") -> str:
    """The robot FMU's modelDescription.xml for a model with n joints.

    Parameters
    ----------
    model : pin.Model
        A serial chain (see `model_text`); gives n, the units per joint
        (rad or m) and the default torque limits and friction.
    tool : str, optional
        End-effector frame name, as in `model_text`.
    guid_source : str
        Text hashed into the GUID (the model text), so two models never
        share a GUID.

    Returns
    -------
    str
        FMI 2.0 co-simulation model description; value references are
        contiguous per vector (``q[k]`` is ``vr(q[1]) + k - 1``), which the C
        model relies on. The variables are listed in docs/fmus.md.
    """
    _check_serial(model)
    tool_frame_id(model, tool)
    n = model.njoints - 1
    kinds = [_joint_axis(model, j)[0] for j in range(1, n + 1)]
    rev = [k == "R" for k in kinds]

    def per_joint(r_unit: str, p_unit: str) -> list[str]:
        return [r_unit if r else p_unit for r in rev]

    effort = np.asarray(model.effortLimit, float)
    tau_max = [float(e) if np.isfinite(e) and 0 < e < _NO_LIMIT else _NO_LIMIT for e in effort]
    damping = np.asarray(getattr(model, "damping", np.zeros(n)), float)
    friction = np.asarray(getattr(model, "friction", np.zeros(n)), float)
    g = model.gravity.linear

    variables = []  # (name, causality, variability, unit, start, description, kind)

    def vec(name, causality, variability, units, starts, description, kind="Real"):
        for k, (u, s) in enumerate(zip(units, starts), start=1):
            variables.append((f"{name}[{k}]", causality, variability, u, s, description, kind))

    none = [None] * max(n, 9)
    vec("tau", "input", "continuous", per_joint("N.m", "N"), [0.0] * n,
        "joint torque (revolute, N m) or force (prismatic, N) from the actuator")
    vec("F_ext", "input", "continuous", ["N"] * 3 + ["N.m"] * 3, [0.0] * 6,
        "external wrench on the end-effector: force then torque about the end-effector point, base frame")
    vec("q", "output", "continuous", per_joint("rad", "m"), none, "joint position")
    vec("qd", "output", "continuous", per_joint("rad/s", "m/s"), none, "joint velocity")
    vec("qdd", "output", "continuous", per_joint("rad/s2", "m/s2"), none, "joint acceleration (forward dynamics, ABA)")
    vec("p", "output", "continuous", ["m"] * 3, none, "end-effector position in the base frame")
    vec("R", "output", "continuous", ["1"] * 9, none, "end-effector orientation: rotation matrix of the tool frame in the base frame, row-major")
    vec("v", "output", "continuous", ["m/s"] * 3, none, "end-effector linear velocity, base frame")
    vec("w", "output", "continuous", ["rad/s"] * 3, none, "end-effector angular velocity, base frame")
    vec("F_wrist", "output", "continuous", ["N"] * 3 + ["N.m"] * 3, none,
        "wrist F/T sensor: wrench the tool side (payload, environment) exerts on the last link, tool frame, about the tool point")
    vec("F_base", "output", "continuous", ["N"] * 3 + ["N.m"] * 3, none,
        "base F/T sensor (seed 002 eq. 5-6): wrench the robot exerts on its mounting, base frame, about the base origin")
    vec("m_payload", "parameter", "tunable", ["kg"], [0.0], "payload point mass on the last link (seed 004)")
    vec("c_payload", "parameter", "tunable", ["m"] * 3, [0.0] * 3, "payload centre of mass in the tool frame")
    vec("b_visc", "parameter", "tunable", per_joint("N.m.s/rad", "N.s/m"), damping, "viscous joint friction coefficient")
    vec("f_coulomb", "parameter", "tunable", per_joint("N.m", "N"), friction, "Coulomb joint friction level")
    vec("v_coulomb", "parameter", "tunable", per_joint("rad/s", "m/s"), [1e-3] * n,
        "velocity scale of the smoothed Coulomb friction f_c tanh(qd / v_coulomb)")
    vec("tau_max", "parameter", "tunable", per_joint("N.m", "N"), tau_max, "actuator torque/force limit (symmetric)")
    vec("g", "parameter", "tunable", ["m/s2"] * 3, g, "gravity acceleration vector in the base frame")
    vec("noise_force", "parameter", "tunable", ["N"], [0.0], "standard deviation of Gaussian noise on the F/T force outputs")
    vec("noise_torque", "parameter", "tunable", ["N.m"], [0.0], "standard deviation of Gaussian noise on the F/T torque outputs")
    vec("q0", "parameter", "fixed", per_joint("rad", "m"), [0.0] * n, "initial joint position")
    vec("qd0", "parameter", "fixed", per_joint("rad/s", "m/s"), [0.0] * n, "initial joint velocity")
    vec("substeps", "parameter", "fixed", [None], [4], "RK4 sub-steps per communication step", kind="Integer")
    vec("seed", "parameter", "fixed", [None], [1], "seed of the F/T noise generator", kind="Integer")
    # scalars were registered as "name[1]": drop the index
    scalars = {"m_payload", "noise_force", "noise_torque", "substeps", "seed"}
    variables = [(v[0][:-3] if v[0][:-3] in scalars else v[0],) + v[1:] for v in variables]

    used_units = sorted({v[3] for v in variables if v[3]} | set(per_joint("N.m", "N")))
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        "<!-- Generated by cosim.models.robot_model_description: do not edit by hand. -->",
        "<fmiModelDescription",
        '  fmiVersion="2.0"',
        '  modelName="robot"',
        f'  guid="{{{_guid(guid_source or model_text(model, tool=tool))}}}"',
        f'  description="Serial rigid-body robot {model.name or "robot"} ({n} joints): ABA forward dynamics, '
        'RK4, wrist and base F/T sensors"',
        '  generationTool="cosim"',
        '  variableNamingConvention="structured"',
        '  numberOfEventIndicators="0">',
        "",
        '  <CoSimulation modelIdentifier="robot" canHandleVariableCommunicationStepSize="true"/>',
        "",
        "  <UnitDefinitions>",
    ]
    for u in used_units:
        out.append(f'    <Unit name="{u}"><BaseUnit {_UNITS[u]}/></Unit>'.replace("<BaseUnit />", "<BaseUnit/>"))
    out += [
        "  </UnitDefinitions>",
        "",
        '  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.001"/>',
        "",
        "  <ModelVariables>",
    ]
    index = {}
    for vr, (name, causality, variability, unit, start, description, kind) in enumerate(variables):
        index[name] = vr + 1
        initial = ' initial="calculated"' if causality == "output" else ""
        attrs = f' unit="{unit}"' if unit else ""
        if start is not None:
            attrs += f' start="{int(start)}"' if kind == "Integer" else f' start="{float(start)!r}"'
        if kind == "Integer":
            attrs += ' min="1"' if name == "substeps" else ""
        out += [
            f"    <!-- index {vr + 1} -->",
            f'    <ScalarVariable name="{name}" valueReference="{vr}" causality="{causality}" '
            f'variability="{variability}"{initial} description={quoteattr(description)}>',
            f"      <{kind}{attrs}/>",
            "    </ScalarVariable>",
        ]
    inputs = " ".join(str(index[v[0]]) for v in variables if v[1] == "input")
    outputs = [v[0] for v in variables if v[1] == "output"]
    feedthrough = ("qdd[", "F_wrist[", "F_base[")
    out += ["  </ModelVariables>", "", "  <ModelStructure>", "    <Outputs>"]
    for name in outputs:
        deps = inputs if name.startswith(feedthrough) else ""
        out.append(f'      <Unknown index="{index[name]}" dependencies="{deps}"/>')
    out += ["    </Outputs>", "    <InitialUnknowns>"]
    for name in outputs:
        out.append(f'      <Unknown index="{index[name]}"/>')
    out += ["    </InitialUnknowns>", "  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(out)


def _guid(text: str) -> str:
    """A GUID derived from the model text (SHA-256, first 16 bytes)."""
    return str(uuid.UUID(bytes=hashlib.sha256(text.encode()).digest()[:16]))


def robot_resources(options: Mapping[str, str]) -> dict[str, bytes]:
    """Generated files of the ``robot`` FMU for build options.

    Parameters
    ----------
    options : mapping of str to str
        ``{"model": name}`` with a name of `MODELS`, or ``{"urdf": path}``
        for a serial URDF; optionally ``"tool"``: the end-effector frame name.

    Returns
    -------
    dict of str to bytes
        ``"resources/model.txt"`` (`model_text`) and ``"modelDescription.xml"``
        (`robot_model_description`), relative to the FMU root.

    Raises
    ------
    ValueError
        For unknown or conflicting options, an unknown model, a missing URDF
        or a model the FMU cannot take (not serial, not 1-DOF joints).
    """
    unknown = sorted(set(options) - {"model", "urdf", "tool"})
    if unknown:
        raise ValueError(f"unknown robot option(s) {', '.join(unknown)}: use 'model' or 'urdf', and optionally 'tool'")
    if ("model" in options) == ("urdf" in options):
        raise ValueError("give exactly one of 'model' (one of " + ", ".join(MODELS) + ") and 'urdf' (a path)")
    source = options.get("model") or options["urdf"]
    if "urdf" in options and not source.endswith(".urdf"):
        raise ValueError(f"urdf option {source!r} does not end in .urdf")
    model = load_model(source)
    tool = options.get("tool")
    text = model_text(model, tool=tool)
    xml = robot_model_description(model, tool=tool, guid_source=text)
    return {"resources/model.txt": text.encode(), "modelDescription.xml": xml.encode()}
