"""Foxglove's 3D panel in robot traces (cosim/foxglove.py): frames, scene, layout.

Real runs of the project's robot scenarios, read back with the mcap library. Every
Foxglove message is checked against the published Foxglove schemas: parsed into the
``foxglove-schemas-protobuf`` classes (unknown fields and wrong types refused, every field
of the published message present), and validated with ``jsonschema`` against the JSON
Schema the trace carries. The transforms are checked against pinocchio's forward
kinematics of the model built in this test from `cosim.models` (cosim writes them from
the robot FMU's model text), and the tool frame against the FMU's own end-effector
outputs ``p`` and ``R`` (computed in C).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from mcap.reader import make_reader

from cosim.cli import main
from cosim.models import MODELS
from cosim.runner import run
from cosim.scenario import load_scenario
from cosim.trace import message_decoder

jsonschema = pytest.importorskip("jsonschema", reason="the foxglove extra: pip install -e '.[foxglove]'")
json_format = pytest.importorskip("google.protobuf.json_format")
FrameTransform = pytest.importorskip("foxglove_schemas_protobuf.FrameTransform_pb2").FrameTransform
SceneUpdate = pytest.importorskip("foxglove_schemas_protobuf.SceneUpdate_pb2").SceneUpdate

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
PUMA = SCENARIOS / "seed000_puma_force_step.yaml"      # PUMA 560 on a contact surface, h = 2 ms
PUMA_STOP = 0.2                                         # s: 100 steps
# |translation| and rotation-matrix elements: the same double-precision products in another
# order (pinocchio's aligned joints here, cosim's unaligned joints from the model text) differ by
# a few ulp of the ~1 m lever arms
TOL = 1e-12
# the FMU's p and R (C code, its own order of operations) against pinocchio's tool frame
TOL_FMU = 1e-10


def _messages(path: Path) -> list[tuple[str, str, int, dict, bytes]]:
    """(topic, schema name, log time, message, schema data) of every message, in log-time order."""
    with open(path, "rb") as f:
        return [(c.topic, s.name, m.log_time, message_decoder(s, c)(m.data), s.data)   # JSON frames, CDR signals
                for s, c, m in make_reader(f).iter_messages(log_time_order=True)]


def _run(tmp_path: Path, scenario: Path, *overrides: str) -> Path:
    out = tmp_path / f"{scenario.stem}.mcap"
    run(load_scenario(scenario, overrides=list(overrides)), out=str(out))
    return out


@pytest.fixture(scope="module")
def puma(tmp_path_factory) -> Path:
    return _run(tmp_path_factory.mktemp("puma"), PUMA, f"run.stop_time={PUMA_STOP}")


def _protobuf_json(message: dict, descriptor) -> dict:
    """Foxglove's JSON encoding of a message as protobuf's JSON mapping reads it.

    Foxglove's JSON messages write a time or duration as ``{"sec", "nsec"}``, protobuf's
    JSON mapping as a text (RFC 3339, "1.5s"); everything else is protobuf's mapping with the
    original (snake_case) field names. Also asserts that the message has every field of the
    published message, at every level.
    """
    from google.protobuf import duration_pb2, timestamp_pb2

    assert set(message) == {f.name for f in descriptor.fields}, (descriptor.full_name, sorted(message))
    out = {}
    for f in descriptor.fields:
        value = message[f.name]
        if f.message_type is None:
            out[f.name] = value
            continue
        name = f.message_type.full_name
        items = value if f.is_repeated else [value]
        if name in ("google.protobuf.Timestamp", "google.protobuf.Duration"):
            cls = timestamp_pb2.Timestamp if name.endswith("Timestamp") else duration_pb2.Duration
            converted = [cls(seconds=v["sec"], nanos=v["nsec"]).ToJsonString() for v in items]
        else:
            converted = [_protobuf_json(v, f.message_type) for v in items]
        out[f.name] = converted if f.is_repeated else converted[0]
    return out


def _check_published(message: dict, cls, schema: bytes) -> object:
    """Parse `message` into the published protobuf class (refusing unknown fields and wrong types),
    validate it against the trace's JSON Schema; return the protobuf message."""
    jsonschema.Draft202012Validator(json.loads(schema)).validate(message)
    parsed = json_format.ParseDict(_protobuf_json(message, cls.DESCRIPTOR), cls(), ignore_unknown_fields=False)
    return parsed


def _rotation(q: dict) -> np.ndarray:
    return pin.Quaternion(q["w"], q["x"], q["y"], q["z"]).toRotationMatrix()


def test_frames_validate_and_are_pinocchio_forward_kinematics(puma):
    messages = _messages(puma)
    frames = [(t, m, schema) for topic, name, t, m, schema in messages if topic == "/frames/robot"]
    assert frames and all(name == "foxglove.FrameTransform" for topic, name, *_ in messages
                          if topic == "/frames/robot")
    for t, m, schema in frames:
        parsed = _check_published(m, FrameTransform, schema)
        assert parsed.timestamp.ToNanoseconds() == t            # the message's time is its log time
        assert parsed.translation.x == m["translation"]["x"] and parsed.rotation.w == m["rotation"]["w"]
    # the independent computation: cosim.models' PUMA 560 in pinocchio, at the recorded q
    model = MODELS["puma560"]()
    data = model.createData()
    robot = {t: m for topic, _, t, m, _ in messages if topic == "/plants/robot"}
    names = [f"robot/link{k}" for k in range(1, model.njoints)] + ["robot/tool"]
    by_time: dict[int, dict[str, dict]] = {}
    for t, m, _ in frames:
        assert m["parent_frame_id"] == "world"
        by_time.setdefault(t, {})[m["child_frame_id"]] = m
    tool = model.getFrameId("tool")
    for t, transforms in by_time.items():
        assert sorted(transforms) == sorted(names)              # every body frame and the tool, once
        pin.framesForwardKinematics(model, data, np.array(robot[t]["q"]))
        expected = {f"robot/link{k}": data.oMi[k] for k in range(1, model.njoints)}
        expected["robot/tool"] = data.oMf[tool]
        for name, pose in expected.items():
            tr = transforms[name]["translation"]
            np.testing.assert_allclose([tr["x"], tr["y"], tr["z"]], pose.translation, rtol=0, atol=TOL)
            np.testing.assert_allclose(_rotation(transforms[name]["rotation"]), pose.rotation, rtol=0, atol=TOL)
        tr = transforms["robot/tool"]["translation"]      # the FMU's own forward kinematics (C)
        np.testing.assert_allclose([tr["x"], tr["y"], tr["z"]], robot[t]["p"], rtol=0, atol=TOL_FMU)
        np.testing.assert_allclose(_rotation(transforms["robot/tool"]["rotation"]),
                                   np.reshape(robot[t]["R"], (3, 3)), rtol=0, atol=TOL_FMU)


def _nearest_recorded(rate: float, stop_s: float, record_s: float) -> list[int]:
    """The recorded step nearest each multiple of 1 / rate, in ns (this test's own arithmetic)."""
    n_rec = round(stop_s / record_s)
    times = {min(round(i / rate / record_s), n_rec) for i in range(int(stop_s * rate + 1e-9) + 1)}
    return [round(k * record_s * 1e9) for k in sorted(times)]


def test_quaternions_of_many_rotations_are_pinocchios_rotations():
    # cosim.foxglove.quaternions converts every frame's rotation in one array call; each branch of
    # Shepperd's method is taken (small angles: the trace; angles near pi about each axis: that
    # axis's diagonal entry), and each quaternion gives back its matrix through pinocchio's own
    # conversion (a quaternion's sign is free: q and -q are one rotation)
    from cosim.foxglove import quaternions

    rng = np.random.default_rng(3)
    axes = rng.normal(size=(400, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0.0, 0.5, 100), rng.uniform(0.5, 3.0, 100), np.pi - rng.uniform(0, 1e-3, 200)])
    rotations = np.array([pin.exp3(a * w) for a, w in zip(angles, axes)] + [np.diag(d) for d in
                         ([1.0, -1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, -1.0, 1.0], [1.0, 1.0, 1.0])])
    q = quaternions(rotations.reshape(2, -1, 3, 3)).reshape(-1, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, rtol=0, atol=1e-15)
    for (x, y, z, w), R in zip(q, rotations):
        np.testing.assert_allclose(pin.Quaternion(w, x, y, z).toRotationMatrix(), R, rtol=0, atol=1e-14)


def test_frames_come_at_the_default_60_hz(puma):
    times = sorted({t for topic, _, t, _, _ in _messages(puma) if topic == "/frames/robot"})
    assert times == _nearest_recorded(60.0, PUMA_STOP, 0.002)   # 0, 16, 34, 50 ms, ...: 13 in 0.2 s
    assert len(times) == 13


def test_a_stated_rate_with_record_every(tmp_path):
    # seed 002's planar arm: h = 0.5 ms, recorded every 4 steps (2 ms); 25 Hz gives every 40 ms exactly
    trace = _run(tmp_path, SCENARIOS / "seed002_planar3_fig6.yaml", "run.stop_time=0.3",
                 "record.frames.rate=25")
    messages = _messages(trace)
    times = sorted({t for topic, _, t, _, _ in messages if topic == "/frames/robot"})
    assert times == [k * 40_000_000 for k in range(8)]
    frames = {m["child_frame_id"] for topic, _, _, m, _ in messages if topic == "/frames/robot"}
    assert frames == {"robot/link1", "robot/link2", "robot/link3", "robot/tool"}
    off = _run(tmp_path, SCENARIOS / "seed002_planar3_fig6.yaml", "run.stop_time=0.01", "record.frames.rate=0")
    assert not {topic for topic, *_ in _messages(off)} & {"/frames/robot", "/scene/robot"}


def test_scene_has_the_contact_surface_at_its_parameters(puma):
    sc = load_scenario(PUMA)
    params = dict(sc.plants[[p.name for p in sc.plants].index("env")].parameters)
    point, normal = np.array(params["s1_point"]), np.array(params["s1_normal"])
    scenes = [(t, m, schema) for topic, name, t, m, schema in _messages(puma) if topic == "/scene/env"]
    assert [t for t, _, _ in scenes] == [0]               # no geometry event: one update at t = 0
    _, update, schema = scenes[0]
    _check_published(update, SceneUpdate, schema)
    entities = {e["id"]: e for e in update["entities"]}
    # n_surfaces = 1: surface 1 drawn, 2-4 empty (an event that switches them off replaces them)
    assert sorted(entities) == ["env/surface1", "env/surface2", "env/surface3", "env/surface4"]
    assert all(not entities[f"env/surface{n}"]["cubes"] for n in (2, 3, 4))
    surface = entities["env/surface1"]
    assert surface["frame_id"] == "world" and len(surface["cubes"]) == 1
    cube = surface["cubes"][0]
    rotation = _rotation(cube["pose"]["orientation"])
    centre = np.array([cube["pose"]["position"][a] for a in "xyz"])
    half = cube["size"]["z"] / 2
    # the cube's top face is the plane: its centre is the scenario's point, its z axis the normal
    np.testing.assert_allclose(centre + rotation[:, 2] * half, point, atol=1e-12)
    np.testing.assert_allclose(rotation[:, 2], normal / np.linalg.norm(normal), atol=1e-12)
    # the robot's links: lines locked to the link frames
    robot = next(m for topic, _, _, m, _ in _messages(puma) if topic == "/scene/robot")
    assert [e["frame_id"] for e in robot["entities"]] == [f"robot/link{k}" for k in range(1, 7)]
    assert all(e["frame_locked"] and len(e["lines"]) == 1 for e in robot["entities"])


def test_scene_has_the_beam_at_its_parameters(tmp_path):
    from cosim.fmu import locate

    trace = _run(tmp_path, SCENARIOS / "seed003_sac.yaml", "run.stop_time=0.02")
    sc = load_scenario(SCENARIOS / "seed003_sac.yaml")
    origin = np.array(dict(sc.plants[1].parameters)["origin"])
    info = locate("beam")
    length, width, thick = (float(info.variable(n).start) for n in ("L", "width", "thickness"))
    (update, schema), = [(m, schema) for topic, _, _, m, schema in _messages(trace) if topic == "/scene/beam"]
    _check_published(update, SceneUpdate, schema)
    (entity,) = update["entities"]
    (cube,) = entity["cubes"]
    centre = np.array([cube["pose"]["position"][a] for a in "xyz"])
    size = np.array([cube["size"][a] for a in "xyz"])
    np.testing.assert_allclose(size, [length, width, thick])
    # clamped at origin (the top surface at the clamp, mid-width), along +x: the top face's
    # near edge is the origin
    np.testing.assert_allclose(centre + [-length / 2, 0.0, thick / 2], origin, atol=1e-12)
    np.testing.assert_allclose(_rotation(cube["pose"]["orientation"]), np.eye(3), atol=1e-15)


def test_trace_commands_handle_the_foxglove_channels(puma, tmp_path, capsys):
    assert main(["trace", "info", str(puma)]) == 0
    out = capsys.readouterr().out
    assert "/frames/robot" in out and "foxglove.FrameTransform" in out and "foxglove.SceneUpdate" in out
    assert main(["trace", "diff", str(puma), str(puma)]) == 0
    out = capsys.readouterr().out
    assert "the traces agree" in out and "/frames" not in out and "/scene" not in out
    png = tmp_path / "p.png"
    assert main(["trace", "plot", str(puma), "--signal", "robot.p", "--png", str(png)]) == 0
    assert png.stat().st_size > 0
    assert main(["trace", "export", str(puma), "--csv", str(tmp_path / "csv")]) == 0
    names = {p.name for p in (tmp_path / "csv").iterdir()}
    assert "plants__robot.csv" in names and not any(n.startswith(("frames", "scene")) for n in names)
    capsys.readouterr()
    # a Foxglove field is no signal: a clear message, exit 2
    assert main(["trace", "info", str(puma), "--signal", "/frames/robot.translation"]) == 2
    assert "has no field" in capsys.readouterr().err


def _layout(tmp_path: Path, scenario: Path) -> dict:
    out = tmp_path / f"{scenario.stem}.layout.json"
    assert main(["trace", "layout", str(scenario), "-o", str(out)]) == 0
    return json.loads(out.read_text())


def _panel_ids(tree) -> list[str]:
    if isinstance(tree, str):
        return [tree]
    assert tree["direction"] in ("row", "column") and 0 < tree["splitPercentage"] < 100
    return _panel_ids(tree["first"]) + _panel_ids(tree["second"])


def _path_exists(path: str, fields: dict[str, dict]) -> bool:
    """A Foxglove message path ``/topic.field`` or ``/topic.field[i]`` on a trace's first messages."""
    topic, _, rest = path.partition(".")
    name, _, index = rest.partition("[")
    if topic not in fields or name not in fields[topic]:
        return False
    value = fields[topic][name]
    return not index if not isinstance(value, list) else bool(index) and int(index[:-1]) < len(value)


def _first_messages(path: Path) -> dict[str, dict]:
    out = {}
    for topic, _, _, m, _ in _messages(path):
        out.setdefault(topic, m)
    return out


def test_layout_plots_the_metrics_signals(tmp_path):
    scenario = SCENARIOS / "teleop_1dof.yaml"
    layout = _layout(tmp_path, scenario)
    panels = _panel_ids(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"])
    assert panels[0].startswith("3D!") and layout["configById"][panels[0]]["followTf"] == "world"
    plots = [layout["configById"][p] for p in panels if p.startswith("Plot!")]
    sc = load_scenario(scenario)
    assert [p["title"] for p in plots] == [m.name for m in sc.metrics]      # one plot per metric
    trace = _first_messages(_run(tmp_path, scenario, "run.stop_time=0.05"))
    paths = [s["value"] for p in plots for s in p["paths"]]
    assert paths and all(_path_exists(path, trace) for path in paths), paths
    assert "/plants/slave.x" in paths and "/controllers/coupling_s.f" in paths


def test_layout_of_a_robot_scenario(puma, tmp_path):
    import dataclasses

    from cosim.foxglove import layout
    from cosim.wiring import build_wiring, resolve_system

    config = _layout(tmp_path, PUMA)["configById"]
    three_d = next(p for p in config if p.startswith("3D!"))
    trace = _first_messages(puma)
    assert sorted(config[three_d]["topics"]) == ["/scene/env", "/scene/robot"]
    assert all(topic in trace for topic in config[three_d]["topics"])
    plots = [config[p] for p in config if p.startswith("Plot!")]
    assert [p["title"] for p in plots] == [m.name for m in load_scenario(PUMA).metrics]
    assert all(_path_exists(s["value"], trace) for p in plots for s in p["paths"])
    # without metrics: the robot's tool position, one series per element, Foxglove's 0-based index
    sc = dataclasses.replace(load_scenario(PUMA), metrics=())
    system = resolve_system(sc)
    config = layout(sc, build_wiring(sc, system), system)["configById"]
    (plot,) = [config[p] for p in config if p.startswith("Plot!")]
    assert [s["value"] for s in plot["paths"]] == ["/plants/robot.p[0]", "/plants/robot.p[1]",
                                                   "/plants/robot.p[2]"]
    assert all(_path_exists(s["value"], trace) for s in plot["paths"])


@pytest.mark.slow
def test_lockstep_frames_equal_inline(tmp_path):
    # seed 001: the D2M2 slave robot runs in the slave station's process; its part of the trace
    # carries the frames, and the merged trace has exactly the inline run's
    scenario = SCENARIOS / "seed001_teleop_trocar.yaml"
    inline = _run(tmp_path, scenario, "run.stop_time=0.105")    # 150 steps of 0.7 ms
    lockstep = tmp_path / "lockstep.mcap"
    run(load_scenario(scenario, overrides=["run.stop_time=0.105", "run.mode=lockstep"]), out=str(lockstep))

    def foxglove(path):
        return sorted((topic, t, json.dumps(m, sort_keys=True)) for topic, name, t, m, _ in _messages(path)
                      if name.startswith("foxglove."))

    frames = foxglove(inline)
    assert {topic for topic, *_ in frames} == {"/frames/robot", "/scene/robot", "/scene/env"}
    assert foxglove(lockstep) == frames


@pytest.mark.parametrize("value, says", [("-1", "at least 0"), ("nan", "must be a number"), ("1e300", "at most"),
                                         ("fast", "must be a number")])
def test_a_bad_frame_rate_is_one_message(value, says, capsys):
    assert main(["check", str(PUMA), "--set", f"record.frames.rate={value}"]) == 2
    err = capsys.readouterr().err
    assert "record.frames.rate" in err and says in err and "Traceback" not in err


def test_a_geometry_event_draws_the_surface_again(tmp_path):
    # the wall moves 5 cm along +x at t = 0.1 s: a second SceneUpdate at that time, the cube there
    trace = _run(tmp_path, PUMA, "run.stop_time=0.2", "events=[{at: 0.1, set: {\"env.s1_point[1]\": 0.45}}]")
    scenes = [(t, m) for topic, _, t, m, _ in _messages(trace) if topic == "/scene/env"]
    assert [t for t, _ in scenes] == [0, 100_000_000]
    centres = []
    for _, update in scenes:
        (surface,) = [e for e in update["entities"] if e["id"] == "env/surface1"]
        centres.append(surface["cubes"][0]["pose"]["position"]["x"] - surface["cubes"][0]["size"]["z"] / 2)
    np.testing.assert_allclose(centres, [0.3922143, 0.45], atol=1e-12)   # the normal is -x: top face at x
