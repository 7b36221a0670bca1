"""Foxglove's 3D panel: robot body frames, the scene, and a layout.

Index: `attach`, `FrameRecorder`, `robot_model`, `body_frames`, `frame_grid`, `scene_update`,
`layout`, `FRAME_TRANSFORM_SCHEMA`, `SCENE_UPDATE_SCHEMA`, `WORLD`.

A trace of a scenario with a robot plant carries, beside its JSON channels:

- ``/frames/<robot>``: one ``foxglove.FrameTransform`` per body frame of the robot
  (``<robot>/link1`` .. ``<robot>/link<n>``, ``<robot>/tool``) in the frame ``world`` (the
  robot's base frame, in which the contact and beam FMUs take positions), at
  ``record.frames.rate`` (60 Hz by default): pinocchio's forward kinematics at the recorded
  joint positions ``q`` of the recorded step nearest to each multiple of 1 / rate.
- ``/scene/<plant>``: ``foxglove.SceneUpdate`` entities: each link of a robot as a line
  from its joint to the next (locked to the link's frame, so the frames move it), each
  active surface of a ``contact`` plant as a thin box whose top face is the surface's
  plane, a ``beam`` plant as the box of its undeflected beam; again at a tunable
  geometry event.

The messages are JSON (cosim's numeric channels are CDR: `cosim.trace.MessageLayout`),
with a JSON Schema of what cosim writes titled with Foxglove's schema name (the 3D panel recognises the name). Their
fields are Foxglove's: the tests parse every message into the published
``foxglove-schemas-protobuf`` classes. The frames are taken from the recorder's blocks of
rows as they are written (`cosim.trace.StepRecorder.taps`: no work in the step) and
computed and written when the step loop ends, before the trace is closed (so a run
killed with -9 has none). The robot's model is the one its FMU steps:
the FMU's ``resources/model.txt`` (`cosim.models.model_text`), as a pinocchio model.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np
import orjson

if TYPE_CHECKING:       # imported where used: a run without a robot does not load pinocchio (0.3 s)
    import pinocchio as pin

log = logging.getLogger("cosim.foxglove")

#: the frame every pose is given in: the robots' base frame, the contact and beam FMUs' world
WORLD = "world"
FRAMES_TOPIC = "/frames/{}"
SCENE_TOPIC = "/scene/{}"
#: a contact surface is an infinite plane: drawn as a square of this side (m), this thick (m)
SURFACE_SIDE = 1.0
SURFACE_THICKNESS = 0.005
_LINK_THICKNESS = 0.02       # m, the lines that draw a robot's links
_SURFACES = 4                # the contact FMU's surfaces (docs/fmus.md, contact)
_COLORS = {"link": (1.0, 0.55, 0.1, 1.0), "surface": (0.55, 0.6, 0.7, 0.5), "beam": (0.78, 0.8, 0.83, 1.0)}


# --------------------------------------------------------------------------- schemas

def _object(props: Mapping[str, Any], title: str = "") -> dict:
    out = {"type": "object", "properties": dict(props), "required": list(props)}
    return {"title": title, **out} if title else out


_NUMBER = {"type": "number"}
_TIME = _object({"sec": {"type": "integer", "minimum": 0},
                 "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}, "time")
_VECTOR3 = _object({"x": _NUMBER, "y": _NUMBER, "z": _NUMBER}, "foxglove.Vector3")
_POINT3 = _object({"x": _NUMBER, "y": _NUMBER, "z": _NUMBER}, "foxglove.Point3")
_QUATERNION = _object({"x": _NUMBER, "y": _NUMBER, "z": _NUMBER, "w": _NUMBER}, "foxglove.Quaternion")
_COLOR = _object({"r": _NUMBER, "g": _NUMBER, "b": _NUMBER, "a": _NUMBER}, "foxglove.Color")
_POSE = _object({"position": _VECTOR3, "orientation": _QUATERNION}, "foxglove.Pose")
_ARRAY = {"type": "array", "items": {"type": "object"}}

#: The JSON Schema of the ``foxglove.FrameTransform`` messages cosim writes.
FRAME_TRANSFORM_SCHEMA = _object({
    "timestamp": _TIME, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
    "translation": _VECTOR3, "rotation": _QUATERNION}, "foxglove.FrameTransform")

_CUBE = _object({"pose": _POSE, "size": _VECTOR3, "color": _COLOR}, "foxglove.CubePrimitive")
_LINE = _object({"type": {"type": "integer", "description": "0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST"},
                 "pose": _POSE, "thickness": _NUMBER, "scale_invariant": {"type": "boolean"},
                 "points": {"type": "array", "items": _POINT3}, "color": _COLOR,
                 "colors": {"type": "array", "items": _COLOR}, "indices": {"type": "array",
                                                                          "items": {"type": "integer"}}},
                "foxglove.LinePrimitive")
_ENTITY = _object({
    "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
    "lifetime": _object({"sec": {"type": "integer"}, "nsec": {"type": "integer"}}, "duration"),
    "frame_locked": {"type": "boolean"},
    "metadata": {"type": "array", "items": _object({"key": {"type": "string"}, "value": {"type": "string"}},
                                                   "foxglove.KeyValuePair")},
    "arrows": _ARRAY, "cubes": {"type": "array", "items": _CUBE}, "spheres": _ARRAY, "cylinders": _ARRAY,
    "lines": {"type": "array", "items": _LINE}, "triangles": _ARRAY, "texts": _ARRAY, "models": _ARRAY},
    "foxglove.SceneEntity")

#: The JSON Schema of the ``foxglove.SceneUpdate`` messages cosim writes.
SCENE_UPDATE_SCHEMA = _object({"deletions": _ARRAY, "entities": {"type": "array", "items": _ENTITY}},
                              "foxglove.SceneUpdate")


# --------------------------------------------------------------------------- the robot's model

def robot_model(fmu_dir: str | Path) -> pin.Model | None:
    """The kinematic chain a ``robot`` FMU steps, from its ``resources/model.txt``; None if it has none.

    The text is `cosim.models.model_text`'s: per joint its kind (R or P), axis, placement
    in the parent joint's frame and inertia; then the tool frame on the last joint. The
    model has, for joint k, a body frame ``link<k>`` at the joint's frame (as
    `cosim.models` builds its chains) and the operational frame ``tool``.
    """
    import pinocchio as pin

    path = Path(fmu_dir) / "resources" / "model.txt"
    if not path.is_file():
        return None
    lines = [line.split() for line in path.read_text().splitlines() if line.strip()]
    if not lines or lines[0][0] != "cosim-robot-model":
        return None
    model = pin.Model()
    parent, frame, k = 0, 0, 0
    for words in lines:
        if words[0] == "name":
            model.name = " ".join(words[1:])
        elif words[0] == "joint":
            v = np.array(words[2:], dtype=float)
            axis, rotation, translation = v[0:3], v[3:12].reshape(3, 3), v[12:15]
            inertia = pin.Inertia(float(v[15]), v[16:19], _symmetric(v[19:25]))
            joint = (pin.JointModelRevoluteUnaligned(axis) if words[1] == "R"
                     else pin.JointModelPrismaticUnaligned(axis))
            k += 1
            parent = model.addJoint(parent, joint, pin.SE3(rotation, translation), f"joint{k}")
            frame = model.addJointFrame(parent, frame)
            model.appendBodyToJoint(parent, inertia, pin.SE3.Identity())
            frame = model.addBodyFrame(f"link{k}", parent, pin.SE3.Identity(), frame)
        elif words[0] == "tool":
            v = np.array(words[1:], dtype=float)
            model.addFrame(pin.Frame("tool", parent, frame, pin.SE3(v[0:9].reshape(3, 3), v[9:12]),
                                     pin.FrameType.OP_FRAME))
    return model if k else None


def _symmetric(xx_xy_xz_yy_yz_zz: np.ndarray) -> np.ndarray:
    xx, xy, xz, yy, yz, zz = xx_xy_xz_yy_yz_zz
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


def body_frames(model: pin.Model) -> list[tuple[int, str]]:
    """(frame id, name) of every body frame and operational frame (the tool) of a model."""
    import pinocchio as pin

    kinds = (pin.FrameType.BODY, pin.FrameType.OP_FRAME)
    return [(i, f.name) for i, f in enumerate(model.frames) if f.type in kinds]


# --------------------------------------------------------------------------- frames

def frame_grid(rate_hz: float, stop_ns: int, record_ns: int) -> np.ndarray:
    """Log times (ns) of the frames: the recorded step nearest each multiple of 1 / `rate_hz`.

    Recorded steps are the multiples of `record_ns` (``run.step`` times ``record.every``) up to
    `stop_ns`; a rate above the recording's gives each recorded step once.
    """
    n = int(np.floor(stop_ns * 1e-9 * rate_hz + 1e-9)) + 1
    steps = np.rint(np.arange(n) * (1e9 / rate_hz) / record_ns).astype(np.int64)
    return np.unique(np.minimum(steps, stop_ns // record_ns)) * record_ns


def _time(t_ns: int) -> dict:
    return {"sec": int(t_ns // 1_000_000_000), "nsec": int(t_ns % 1_000_000_000)}


def quaternions(rotations: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w) of rotation matrices (..., 3, 3), one array call for all.

    Shepperd's method, as Eigen's ``Quaternion(Matrix3)`` (pinocchio's): from the largest of
    the trace and the three diagonal entries, so no square root is of a small difference
    (Shepperd, "Quaternion from rotation matrix", J. Guidance and Control 1(3), 1978)."""
    R = np.asarray(rotations, dtype=float)
    shape = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    d = np.stack([R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2], R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    pick = np.argmax(d, axis=1)
    q = np.empty((len(R), 4))
    w = pick == 0        # w largest: s = 4 w
    s = 2.0 * np.sqrt(np.maximum(1.0 + d[w, 0], 0.0))
    q[w] = np.stack([(R[w, 2, 1] - R[w, 1, 2]) / s, (R[w, 0, 2] - R[w, 2, 0]) / s,
                     (R[w, 1, 0] - R[w, 0, 1]) / s, 0.25 * s], axis=1)
    for i in range(3):   # e_i's component largest: s = 4 q_i
        j, k = (i + 1) % 3, (i + 2) % 3
        m = pick == i + 1
        s = 2.0 * np.sqrt(np.maximum(1.0 + R[m, i, i] - R[m, j, j] - R[m, k, k], 0.0))
        q[m, i] = 0.25 * s
        q[m, j] = (R[m, j, i] + R[m, i, j]) / s
        q[m, k] = (R[m, k, i] + R[m, i, k]) / s
        q[m, 3] = (R[m, k, j] - R[m, j, k]) / s
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(*shape, 4)


def _quaternion(rotation: np.ndarray) -> dict:
    x, y, z, w = quaternions(rotation).tolist()
    return {"x": x, "y": y, "z": z, "w": w}


def _vector(v) -> dict:
    x, y, z = (float(c) for c in v)
    return {"x": x, "y": y, "z": z}


class FrameRecorder:
    """Takes a robot's recorded joint positions at the frame grid; writes its FrameTransforms.

    Parameters
    ----------
    plant : str
        The robot plant's name (frame ids ``<plant>/<frame>``).
    model : pin.Model
        Its model (`robot_model`).
    columns : int array
        Where its ``q[1..n]`` are in the recorder's rows (`StepRecorder.columns`).
    grid : int64 array
        The frames' log times (`frame_grid`).
    """

    def __init__(self, plant: str, model: pin.Model, columns: np.ndarray, grid: np.ndarray) -> None:
        self.plant, self.model, self.columns, self.grid = plant, model, np.asarray(columns), grid
        self.frames = body_frames(model)
        self._times: list[np.ndarray] = []
        self._walls: list[np.ndarray] = []
        self._q: list[np.ndarray] = []

    def take(self, times: np.ndarray, walls: np.ndarray, rows: np.ndarray) -> None:
        """A block of recorded rows (`StepRecorder.taps`): keep those on the grid."""
        if not len(times):
            return
        i = np.minimum(np.searchsorted(self.grid, times), len(self.grid) - 1)
        hit = np.flatnonzero(self.grid[i] == times)
        if len(hit):
            self._times.append(times[hit].copy())
            self._walls.append(walls[hit].copy())
            self._q.append(rows[np.ix_(hit, self.columns)])

    def messages(self) -> list[tuple[int, int, bytes]]:
        """(log time ns, publish time ns, JSON) of every FrameTransform, in time order."""
        if not self._times:
            return []
        import pinocchio as pin

        times, walls, qs = (np.concatenate(x) for x in (self._times, self._walls, self._q))
        data = self.model.createData()
        n, f = len(times), len(self.frames)
        position, rotation = np.empty((n, f, 3)), np.empty((n, f, 3, 3))
        for i, q in enumerate(qs):
            pin.framesForwardKinematics(self.model, data, q)
            for j, (fid, _) in enumerate(self.frames):
                pose = data.oMf[fid]
                position[i, j], rotation[i, j] = pose.translation, pose.rotation
        children = [f"{self.plant}/{name}" for _, name in self.frames]
        out = []
        for t, wall, ps, qs_ in zip(times.tolist(), walls.tolist(), position.tolist(), quaternions(rotation).tolist()):
            stamp = _time(t)
            for child, (x, y, z), (qx, qy, qz, qw) in zip(children, ps, qs_):
                out.append((t, wall, orjson.dumps({
                    "timestamp": stamp, "parent_frame_id": WORLD, "child_frame_id": child,
                    "translation": {"x": x, "y": y, "z": z}, "rotation": {"x": qx, "y": qy, "z": qz, "w": qw}})))
        return out


# --------------------------------------------------------------------------- scene

def _entity(t_ns: int, frame_id: str, entity_id: str, *, cubes=(), lines=(), locked: bool = False,
            metadata: Mapping[str, str] | None = None) -> dict:
    return {"timestamp": _time(t_ns), "frame_id": frame_id, "id": entity_id, "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": locked, "metadata": [{"key": k, "value": str(v)} for k, v in (metadata or {}).items()],
            "arrows": [], "cubes": list(cubes), "spheres": [], "cylinders": [], "lines": list(lines),
            "triangles": [], "texts": [], "models": []}


def _color(kind: str) -> dict:
    r, g, b, a = _COLORS[kind]
    return {"r": r, "g": g, "b": b, "a": a}


def _pose(position, rotation: np.ndarray | None = None) -> dict:
    return {"position": _vector(position),
            "orientation": _quaternion(np.eye(3) if rotation is None else rotation)}


def _contact_cubes(params: Mapping[str, float]) -> list[tuple[str, dict, dict]]:
    """(entity id, cube, metadata) of each active surface of a contact FMU (docs/fmus.md, contact).

    Surface n is the plane through ``s<n>_point`` with outward normal ``s<n>_normal``: a
    `SURFACE_SIDE` square, `SURFACE_THICKNESS` thick, centred on the point, its top face in
    the plane, its z axis the normal.
    """
    import pinocchio as pin

    out = []
    for n in range(1, min(int(params.get("n_surfaces", 1)), _SURFACES) + 1):
        point = np.array([params.get(f"s{n}_point[{i}]", 0.0) for i in (1, 2, 3)], dtype=float)
        normal = np.array([params.get(f"s{n}_normal[{i}]", 0.0) for i in (1, 2, 3)], dtype=float)
        length = np.linalg.norm(normal)
        if not length > 0:
            continue
        normal /= length
        rotation = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), normal).toRotationMatrix()
        cube = {"pose": _pose(point - normal * SURFACE_THICKNESS / 2, rotation),
                "size": {"x": SURFACE_SIDE, "y": SURFACE_SIDE, "z": SURFACE_THICKNESS}, "color": _color("surface")}
        out.append((f"surface{n}", cube, {"point": json.dumps(point.tolist()), "normal": json.dumps(normal.tolist())}))
    return out


def _beam_cube(params: Mapping[str, float]) -> dict:
    """The undeflected beam of a beam FMU: clamped at ``origin`` (its top surface at the clamp,
    mid-width), along +x for ``L``, ``width`` along y, ``thickness`` below the top surface."""
    origin = np.array([params.get(f"origin[{i}]", 0.0) for i in (1, 2, 3)], dtype=float)
    length, width, thick = params.get("L", 0.5), params.get("width", 0.05), params.get("thickness", 0.005)
    return {"pose": _pose(origin + np.array([length / 2, 0.0, -thick / 2])),
            "size": {"x": length, "y": width, "z": thick}, "color": _color("beam")}


def _link_lines(plant: str, model: pin.Model) -> list[tuple[str, dict]]:
    """(frame id, line) per link: from its joint to the next joint (the last: to the tool), in its own frame."""
    n = model.njoints - 1
    tool = next((f for f in model.frames if f.name == "tool"), None)
    out = []
    for k in range(1, n + 1):
        end = (model.jointPlacements[k + 1].translation if k < n
               else tool.placement.translation if tool is not None else np.zeros(3))
        out.append((f"{plant}/link{k}", {
            "type": 0, "pose": _pose(np.zeros(3)), "thickness": _LINK_THICKNESS, "scale_invariant": False,
            "points": [_vector(np.zeros(3)), _vector(end)], "color": _color("link"), "colors": [], "indices": []}))
    return out


def scene_update(t_ns: int, plant: str, kind: str, params: Mapping[str, float],
                 model: pin.Model | None = None) -> dict | None:
    """The SceneUpdate of one plant at `t_ns`: a robot's links, a contact's surfaces, a beam; None for others."""
    if kind == "robot" and model is not None:
        entities = [_entity(t_ns, frame, f"{plant}/link{k}", lines=[line], locked=True)
                    for k, (frame, line) in enumerate(_link_lines(plant, model), start=1)]
    elif kind == "contact":
        surfaces = _contact_cubes(params)
        entities = [_entity(t_ns, WORLD, f"{plant}/{sid}", cubes=[cube], metadata=meta)
                    for sid, cube, meta in surfaces]
        # the others (inactive, or switched off by an event): an empty entity replaces each
        drawn = {sid for sid, _, _ in surfaces}
        entities += [_entity(t_ns, WORLD, f"{plant}/surface{n}") for n in range(1, _SURFACES + 1)
                     if f"surface{n}" not in drawn]
    elif kind == "beam":
        entities = [_entity(t_ns, WORLD, f"{plant}/beam", cubes=[_beam_cube(params)])]
    else:
        return None
    return {"deletions": [], "entities": entities}


def _geometry(kind: str, variable: str) -> bool:
    """True for a variable whose change (an event) draws the plant's scene again."""
    return kind == "contact" and (variable == "n_surfaces" or "_point[" in variable or "_normal[" in variable)


def _parameters(info, start_values: Sequence[tuple[str, Any]]) -> dict[str, float]:
    """Every numeric variable's start value (the FMU's), with the scenario's parameters over them."""
    from .fmu import parse_start

    out: dict[str, float] = {}
    for v in info.variables:
        try:
            value = parse_start(v)
        except ValueError:
            continue
        if value is not None:
            out[v.name] = value
    for name, value in start_values:
        if isinstance(value, (int, float)):
            out[name] = float(value)
    return out


# --------------------------------------------------------------------------- the run's hook

#: the FMUs (model identifiers) drawn in the 3D panel
DRAWN = ("robot", "contact", "beam")


def scene_plants(sc, kinds: Mapping[str, str]) -> dict[str, str]:
    """The plants of `kinds` (name -> FMU model identifier) whose frames or scene a trace gets: name -> kind.

    None unless the scenario has a robot plant (in this process or another) and
    ``record.frames.rate`` is above 0.
    """
    robot = any(kind == "robot" for kind in kinds.values()) or any(_is_robot_plant(p) for p in sc.plants)
    if not sc.record.frames_rate or not robot:
        return {}
    return {name: kind for name, kind in kinds.items() if kind in DRAWN}


def attach(sc, wiring, plants, writer, recorder) -> Callable[[], None] | None:
    """Register this part's Foxglove channels; return what writes their messages when the loop ends.

    Parameters
    ----------
    sc : Scenario
    wiring : Wiring
    plants : list of cosim.fmu.FMUInstance
        This process's plants.
    writer : cosim.trace.TraceWriter
    recorder : cosim.trace.StepRecorder

    Returns
    -------
    callable or None
        None when this process draws nothing (`scene_plants`).
    """
    by_name = {inst.name: inst for inst in plants}
    drawn = scene_plants(sc, {name: inst.info.model_identifier for name, inst in by_name.items()})
    if not drawn:
        return None
    grid = frame_grid(sc.record.frames_rate, sc.run.stop_ns, sc.run.h_ns * sc.record.every)
    frame_writers: list[tuple[int, FrameRecorder]] = []
    scenes: list[tuple[int, str, str, dict, pin.Model | None]] = []
    for pw in wiring.plants:
        if pw.name not in drawn:
            continue
        inst, kind, model = by_name[pw.name], drawn[pw.name], None
        if kind == "robot":
            model = robot_model(inst.info.unzipdir)
            channel = next((ch for ch in wiring.channels if ch.topic == f"/plants/{pw.name}"), None)
            if model is None or channel is None or "q" not in channel.fields:
                log.warning("plant %s: no frames for Foxglove (%s)", pw.name,
                            "its FMU has no resources/model.txt" if model is None else "robot.q is not recorded")
                continue
            at = channel.fields.index("q")
            first = sum(channel.sizes[:at])
            frames = FrameRecorder(pw.name, model, recorder.columns(channel.idx[first:first + channel.sizes[at]]),
                                   grid)
            recorder.taps.append(frames.take)
            frame_writers.append((writer.add_json_channel(FRAMES_TOPIC.format(pw.name), "foxglove.FrameTransform",
                                                          FRAME_TRANSFORM_SCHEMA), frames))
        cid = writer.add_json_channel(SCENE_TOPIC.format(pw.name), "foxglove.SceneUpdate", SCENE_UPDATE_SCHEMA)
        scenes.append((cid, pw.name, kind, _parameters(inst.info, pw.start_values), model))
    if not frame_writers and not scenes:
        return None
    events = [ev for ev in wiring.param_events if ev[1] in drawn]
    reached = [-1]          # the last recorded time: a scene event after it did not happen

    def seen(times: np.ndarray, walls: np.ndarray, rows: np.ndarray) -> None:
        if len(times):
            reached[0] = int(times[-1])

    recorder.taps.append(seen)

    def write() -> None:
        """Write the frames taken and the scenes (at t = 0 and at each geometry event the run reached)."""
        try:
            last_ns = reached[0]
            for cid, frames in frame_writers:
                for t, wall, data in frames.messages():
                    writer.write(cid, t, data, wall)
            for cid, name, kind, params, model in scenes:
                params = dict(params)
                updates = [(0, scene_update(0, name, kind, params, model))]
                for step, plant, variable, value in events:
                    t = step * sc.run.h_ns
                    if plant == name and _geometry(kind, variable) and 0 < t <= last_ns:
                        params[variable] = float(value)
                        updates.append((t, scene_update(t, name, kind, params, model)))
                for t, update in updates:
                    if update is not None:
                        writer.write(cid, t, orjson.dumps(update), 0)
        except Exception as exc:     # the frames are a view: a failure here must not lose the run's trace
            log.warning("the Foxglove frames and scene were not written: %s: %s", type(exc).__name__, exc)

    return write


# --------------------------------------------------------------------------- layout

def _panel_id(kind: str, n: int) -> str:
    return f"{kind}!cosim{n}"


def layout(sc, wiring, system) -> dict:
    """A Foxglove layout for a scenario's traces: a 3D panel, one plot panel per metric.

    A metric's plot has its signals (``signal``, ``reference``, ``force``, ``velocity``),
    one series per element of a vector port (Foxglove's paths count from 0:
    ``robot.p[1]`` is ``/plants/robot.p[0]``). A scenario without metrics gets a plot
    of each robot's tool position ``p``. The 3D panel follows ``world`` and shows every
    ``/frames`` and ``/scene`` topic the scenario's traces have.
    """
    channels = {ch.topic: ch for ch in wiring.channels}
    plants = {p.name for p in sc.plants}

    def paths(instance: str, port: str, element: int | None) -> list[str]:
        topic = f"/plants/{instance}" if instance in plants else f"/controllers/{instance}"
        ch = channels.get(topic)
        if ch is None or port not in ch.fields:
            return []
        size = ch.sizes[ch.fields.index(port)]
        if element is not None:
            return [f"{topic}.{port}[{element - 1}]"]
        return [f"{topic}.{port}"] if size == 1 else [f"{topic}.{port}[{i}]" for i in range(size)]

    plots = [(m.name, [p for _, ep in m.signals for p in paths(ep.instance, ep.port, ep.element)])
             for m in sc.metrics]
    if not plots:
        robots = [p.name for p in sc.plants if _is_robot_plant(p)]
        plots = [(f"{name} tool position", paths(name, "p", None)) for name in robots]
    plots = [(title, series) for title, series in plots if series]
    drawn = scene_plants(sc, {name: info.model_identifier for name, info in system.plants.items()})
    topics = sorted(SCENE_TOPIC.format(name) for name in drawn)
    three_d = _panel_id("3D", 0)
    config: dict[str, Any] = {three_d: {
        "followTf": WORLD, "followMode": "follow-pose", "scene": {},
        "cameraState": {"perspective": True, "distance": 2.5, "phi": 60.0, "thetaOffset": 45.0,
                        "target": [0.0, 0.0, 0.0], "targetOffset": [0.0, 0.0, 0.0],
                        "targetOrientation": [0.0, 0.0, 0.0, 1.0], "fovy": 45.0, "near": 0.01, "far": 100.0},
        "topics": {t: {"visible": True} for t in topics},
        "transforms": {"labelSize": 0.02, "axisScale": 0.1},
        "layers": {"grid": {"visible": True, "layerId": "foxglove.Grid", "frameId": WORLD, "size": 2,
                            "divisions": 20, "lineWidth": 1, "color": "#248eff", "position": [0, 0, 0],
                            "rotation": [0, 0, 0], "order": 1}}}}
    plot_ids = []
    for n, (title, series) in enumerate(plots, start=1):
        pid = _panel_id("Plot", n)
        plot_ids.append(pid)
        config[pid] = {"title": title, "paths": [{"value": s, "enabled": True, "timestampMethod": "receiveTime"}
                                                 for s in series],
                       "showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True,
                       "legendDisplay": "floating", "isSynced": True, "xAxisVal": "timestamp"}
    return {"configById": config, "globalVariables": {}, "userNodes": {},
            "playbackConfig": {"speed": 1.0}, "layout": _split(three_d, plot_ids)}


def _split(first: str, rest: list[str]) -> Any:
    """The 3D panel left (60 %), the plots stacked on the right."""
    if not rest:
        return first
    column = rest[0]
    for n, pid in enumerate(rest[1:], start=2):
        column = {"first": column, "second": pid, "direction": "column", "splitPercentage": 100 * (n - 1) / n}
    return {"first": first, "second": column, "direction": "row", "splitPercentage": 60}


def _is_robot_plant(p) -> bool:
    """A scenario plant that is the project's robot FMU (another process may step it)."""
    return p.fmu == "robot" or bool(dict(p.build).get("model") or dict(p.build).get("urdf"))


def layout_text(sc, wiring, system) -> str:
    """`layout` as the JSON text `cosim trace layout` writes."""
    return json.dumps(layout(sc, wiring, system), indent=2) + "\n"
