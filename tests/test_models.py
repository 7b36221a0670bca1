"""Built-in robot models (cosim.models) and the robot FMU's generated resources."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from fmpy import read_model_description

from cosim import models

FMU_DIR = Path(__file__).resolve().parent.parent / "fmus" / "robot"


def joint_kinds(model):
    return "".join(models._joint_axis(model, j)[0] for j in range(1, model.njoints))


@pytest.mark.parametrize(
    "name, kinds, total_mass",
    [
        ("puma560", "RRRRRR", 23.45),        # AKB link masses 0 + 17.4 + 4.8 + 0.82 + 0.34 + 0.09
        ("d2m2", "PRRRR", 7.1),              # seed 001: one prismatic, four revolute; our masses
        ("planar3", "RRR", 3.0),             # our choice 1.5 + 1.0 + 0.5 kg (see cosim.models.planar3)
        ("hydraulic6", "RRPRRR", 53.06),     # our reading of seed 004 Table 1
    ],
)
def test_models_are_serial_chains_with_a_tool_frame(name, kinds, total_mass):
    model = models.load_model(name)
    assert model.name == name
    assert joint_kinds(model) == kinds
    assert list(model.parents)[1:] == list(range(model.njoints - 1))  # joint j hangs on j - 1
    assert sum(i.mass for i in model.inertias) == pytest.approx(total_mass, abs=1e-12)
    frame = model.frames[models.tool_frame_id(model)]
    assert frame.name == models.TOOL_FRAME and frame.parentJoint == model.njoints - 1
    # every body's inertia is physical (positive definite 6x6 about its own frame, or
    # mass 0 with a rotational inertia about the joint axis, PUMA link 1)
    for inertia in model.inertias[1:]:
        assert np.all(np.linalg.eigvalsh(inertia.inertia) >= 0)
    assert np.allclose(model.gravity.linear, [0, 0, -9.81])


def test_puma560_zero_pose_is_the_modified_dh_sum():
    """At q = 0 the wrist centre of AKB's PUMA is at (a2 + a3, d2 + d3, d4):
    (0.4318 - 0.0203, 0.2435 - 0.0934, 0.4331) m (modified DH, mdl_puma560akb)."""
    model = models.puma560()
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.zeros(6))
    np.testing.assert_allclose(data.oMf[models.tool_frame_id(model)].translation,
                               [0.4115, 0.1501, 0.4331], atol=1e-15)


def test_planar3_moves_in_the_xz_plane():
    model = models.planar3()
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.array([0.3, -0.7, 1.1]))
    p = data.oMf[models.tool_frame_id(model)].translation
    assert p[1] == pytest.approx(0.0, abs=1e-15)
    assert np.hypot(p[0], p[2]) < 1.1  # shorter than the stretched arm 0.5 + 0.4 + 0.2


def test_d2m2_tool_is_the_instrument_tip():
    model = models.d2m2()
    data = model.createData()
    q = np.array([0.05, 0.0, 0.0, 0.0, 0.0])
    pin.framesForwardKinematics(model, data, q)
    # column 0.30 m + q1, two 0.25 m links along x, instrument 0.40 m pointing down
    np.testing.assert_allclose(data.oMf[models.tool_frame_id(model)].translation, [0.5, 0.0, -0.05], atol=1e-15)


def test_load_model_errors_name_the_choices(tmp_path):
    with pytest.raises(ValueError, match="unknown robot model 'puma'.*puma560, d2m2, planar3, hydraulic6"):
        models.load_model("puma")
    with pytest.raises(ValueError, match="not found"):
        models.load_model(str(tmp_path / "missing.urdf"))


def test_load_model_returns_a_fresh_model():
    a = models.load_model("puma560")
    a.inertias[2] = pin.Inertia.Zero()
    assert models.load_model("puma560").inertias[2].mass == 17.4


@pytest.mark.parametrize(
    "options, match",
    [
        ({}, "exactly one of 'model'"),
        ({"model": "puma560", "urdf": "x.urdf"}, "exactly one of 'model'"),
        ({"model": "puma560", "colour": "red"}, "unknown robot option"),
        ({"urdf": "robot.xml"}, "does not end in .urdf"),
        ({"model": "puma560", "tool": "flange"}, "no frame 'flange'"),
    ],
)
def test_robot_resources_rejects_bad_options(options, match):
    with pytest.raises(ValueError, match=match):
        models.robot_resources(options)


def test_robot_resources_rejects_branching_and_continuous_joints(tmp_path):
    link = '<link name="{0}"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'
    joint = ('<joint name="{0}" type="{3}"><parent link="{1}"/><child link="{2}"/><axis xyz="0 0 1"/>'
             '<limit effort="1" velocity="1" lower="-1" upper="1"/></joint>')
    tree = tmp_path / "tree.urdf"
    tree.write_text('<robot name="tree">' + link.format("b") + link.format("l1") + link.format("l2")
                    + joint.format("j1", "b", "l1", "revolute") + joint.format("j2", "b", "l2", "revolute")
                    + "</robot>")
    with pytest.raises(ValueError, match="not a serial chain: joint 'j2' hangs on 'universe'"):
        models.robot_resources({"urdf": str(tree)})
    cont = tmp_path / "cont.urdf"
    cont.write_text('<robot name="c">' + link.format("b") + link.format("l1")
                    + joint.format("j1", "b", "l1", "continuous") + "</robot>")
    with pytest.raises(ValueError, match="'j1'.*continuous"):
        models.robot_resources({"urdf": str(cont)})


_LINK = ('<link name="{0}"><inertial><mass value="{1}"/><inertia ixx="{2}" ixy="0" ixz="0" iyy="1" iyz="0" '
         'izz="1"/></inertial></link>')
_JOINT = ('<joint name="{0}" type="revolute"><parent link="{1}"/><child link="{2}"/><origin xyz="{3} 0 0"/>'
          '<axis xyz="0 0 1"/><limit effort="1" velocity="1" lower="-1" upper="1"/></joint>')


def _two_links(mass="1", ixx="1", x="0.5"):
    return ('<robot name="two">' + _LINK.format("b", "1", "1") + _LINK.format("l1", "1", "1")
            + _LINK.format("l2", mass, ixx) + _JOINT.format("j1", "b", "l1", "0") + _JOINT.format("j2", "l1", "l2", x)
            + "</robot>")


@pytest.mark.parametrize("change, match", [
    # urdfdom reads what it can, says the rest on stderr, and pinocchio gave a model with that link's
    # rotational inertia zero: the file is refused, with urdfdom's words
    ({"ixx": "-inf"}, r"does not parse: Inertial: inertia element ixx is not a valid double"),
    ({"x": "1 x"}, r"does not parse: .*Unable to parse component \[x\] to a double"),
    ({"mass": "-1"}, r"the body of joint 'j2' has a mass of -1 kg"),
    ({"ixx": "-5"}, r"the rotational inertia of the body of joint 'j2' is not positive semi-definite"),
])
def test_a_urdf_whose_numbers_make_no_robot_is_refused_not_half_read(tmp_path, capfd, change, match):
    good, bad = tmp_path / "good.urdf", tmp_path / "bad.urdf"
    good.write_text(_two_links())
    bad.write_text(_two_links(**change))
    model = models.load_model(str(good))
    assert model.nq == 2 and np.allclose(model.inertias[2].inertia, np.eye(3))
    with pytest.raises(ValueError, match=match):
        models.load_model(str(bad))
    err = capfd.readouterr().err
    assert "urdfdom" not in err and "Error:" not in err, err    # said in the message, not on the terminal


def test_folder_files_are_the_generated_puma560():
    """fmus/robot/ keeps the puma560 files so the FMU builds without options; they
    must be what the generator writes (regenerate with robot_resources otherwise)."""
    generated = models.robot_resources({"model": "puma560"})
    for rel, data in generated.items():
        assert (FMU_DIR / rel).read_bytes() == data, f"fmus/robot/{rel} is stale"


def test_model_text_round_trips_the_pinocchio_data():
    model = models.hydraulic6()
    lines = models.model_text(model).splitlines()
    assert lines[:3] == ["cosim-robot-model 1", "name hydraulic6", "joints 6"]
    for j, line in enumerate(lines[3:9], start=1):
        fields = line.split()
        kind, x = fields[1], np.array(fields[2:], float)
        assert kind == joint_kinds(model)[j - 1]
        placement, inertia = model.jointPlacements[j], model.inertias[j]
        np.testing.assert_array_equal(x[3:12].reshape(3, 3), placement.rotation)
        np.testing.assert_array_equal(x[12:15], placement.translation)
        assert x[15] == inertia.mass
        np.testing.assert_array_equal(x[16:19], inertia.lever)
        i3 = inertia.inertia
        np.testing.assert_array_equal(x[19:25], [i3[0, 0], i3[0, 1], i3[0, 2], i3[1, 1], i3[1, 2], i3[2, 2]])
    assert lines[9].startswith("tool ") and lines[10] == "gravity 0.0 0.0 -9.81"


@pytest.mark.parametrize("name", sorted(models.MODELS))
def test_model_description_is_sized_for_the_model(name, tmp_path):
    model = models.load_model(name)
    path = tmp_path / "modelDescription.xml"
    path.write_text(models.robot_model_description(model))
    md = read_model_description(str(path))
    names = [v.name for v in md.modelVariables]
    n = model.nv
    assert sum(1 for v in names if v.startswith("q[")) == n
    vr = {v.name: v.valueReference for v in md.modelVariables}
    for vec in ("tau", "q", "qd", "qdd", "b_visc", "tau_max", "q0", "qd0"):  # contiguous, as model.c assumes
        assert [vr[f"{vec}[{k}]"] for k in range(1, n + 1)] == list(range(vr[f"{vec}[1]"], vr[f"{vec}[1]"] + n))
    assert vr["qd[1]"] - vr["q[1]"] == n
    other = models.robot_model_description(models.load_model("planar3" if name != "planar3" else "puma560"))
    assert md.guid not in other


def test_hydraulic6_reaches_the_seed004_task_points():
    """Seed 004's straight-line task from A = (0, 1.14, 1.342) m to B = (-0.31, 1.14,
    1.65) m with q4 = 0, q5 = -1.57, q6 = 0 is inside our reading of Table 1's
    workspace (q1, q2, q3 solved by least squares to 1e-8 m)."""
    from scipy.optimize import least_squares

    model = models.hydraulic6()
    data = model.createData()
    tool = models.tool_frame_id(model)
    for target in ([0.0, 1.14, 1.342], [-0.31, 1.14, 1.65]):
        def residual(x):
            pin.framesForwardKinematics(model, data, np.array([x[0], x[1], x[2], 0.0, -1.57, 0.0]))
            return data.oMf[tool].translation - target

        sol = least_squares(residual, [0.0, 0.1, -0.3])
        assert np.max(np.abs(sol.fun)) < 1e-8
        assert -1.2 < sol.x[2] < 0.0  # the telescope retracted by less than the arm's length
