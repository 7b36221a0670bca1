"""Every validation error exits 2 with a message naming file:line, the YAML path and the fix."""

from __future__ import annotations

import subprocess
import sys

import pytest

from conftest import ROOT
from cosim.cli import main

GOOD = """\
run: {stop_time: 0.1, step: 0.001}
plants:
  - name: mass
    fmu: mass1d
    parameters: {M: 2.0}
controllers:
  - name: gain
    type: fixture_controllers:Gain
    parameters: {k: -10.0, unit: m}
events:
  - {at: 0.05, set: {mass.F_ext: 1.0}}
connections:
  - {from: mass.x, to: gain.u}
"""


def check(write_scenario, capsys, text):
    path = write_scenario(text)
    code = main(["check", str(path)])
    err = capsys.readouterr().err
    return code, err, path


def test_good_scenario_passes(write_scenario, capsys):
    code, err, _ = check(write_scenario, capsys, GOOD)
    assert code == 0, err


@pytest.mark.parametrize("text, line, expected", [
    # unknown key, with the closest valid one offered
    (GOOD.replace("run: {", "runn: {"), 1, ["unknown key 'runn'", "did you mean 'run'"]),
    (GOOD.replace("fmu: mass1d", "fmu: mass1d\n    parameter: {}"), 5, ["unknown key 'parameter'",
                                                                        "did you mean 'parameters'"]),
    # unknown plant variable, listing the valid ones
    (GOOD.replace("{M: 2.0}", "{Mass: 2.0}"), 5, ["plants[0].parameters.Mass", "has no variable 'Mass'", "M"]),
    # unknown instance in a connection
    (GOOD.replace("from: mass.x", "from: mas.x"), 13, ["unknown instance 'mas'", "did you mean 'mass'"]),
    # unknown port
    (GOOD.replace("from: mass.x", "from: mass.xx"), 13, ["has no output 'xx'", "did you mean 'x'"]),
    # connecting from an input
    (GOOD.replace("from: mass.x", "from: mass.F"), 13, ["mass.F is an input", "from an output"]),
    # connecting into an output
    (GOOD + "  - {from: gain.y, to: mass.v}\n", 14, ["mass.v is an output", "into an input"]),
    # unit mismatch (gain works in m, mass.F is N)
    (GOOD + "  - {from: gain.y, to: mass.F}\n", 14, ["unit mismatch", "gain.y is in m", "mass.F expects N"]),
    # double wiring
    (GOOD + "  - {from: mass.x, to: gain.u}\n", 14, ["gain.u is already wired"]),
    # controller period not a whole number of steps
    (GOOD.replace("type: fixture_controllers:Gain", "type: fixture_controllers:Gain\n    period: 0.002"), 9,
     ["period: must be a whole number of macro steps", "period: 2"]),
    # event time off the step grid
    (GOOD.replace("at: 0.05", "at: 0.0505"), 11, ["not on the step grid", "0.05 or 0.051"]),
    # duplicate names
    (GOOD.replace("name: gain", "name: mass"), 7, ["duplicate name 'mass'"]),
    # missing FMU file
    (GOOD.replace("fmu: mass1d", "fmu: nowhere/model.fmu"), 4, ["does not exist"]),
    # unknown project FMU name
    (GOOD.replace("fmu: mass1d", "fmu: mass2d"), 4, ["no project FMU named 'mass2d'", "mass1d"]),
    # unknown controller type
    (GOOD.replace("type: fixture_controllers:Gain", "type: admitance"), 8, ["unknown controller type",
                                                                            "admittance"]),
    # unknown controller parameter
    (GOOD.replace("{k: -10.0, unit: m}", "{kk: 1.0}"), 9, ["unknown parameter(s) kk", "valid: k, out_unit, size, unit"]),
    # unconnected controller input
    (GOOD.replace("  - {from: mass.x, to: gain.u}\n", ""), 7, ["input gain.u", "is not connected"]),
    # stop time off the grid
    (GOOD.replace("stop_time: 0.1", "stop_time: 0.1005"), 1, ["not a whole number of steps"]),
    # events may not set a connected input
    (GOOD + "  - {from: mass.F_b, to: mass.F_ext}\n", 11, ["is connected"]),
    # bad algorithm
    (GOOD.replace("step: 0.001}", "step: 0.001, algorithm: gauss}"), 1, ["unknown algorithm 'gauss'",
                                                                         "gauss-seidel"]),
    # recording a variable the instance does not have
    (GOOD + "record: {variables: [mass.x, mass.q]}\n", 14, ["record.variables[1]", "'mass' records no variable 'q'",
                                                           "valid: F, F_b, F_ext, a, v, x"]),
    # a robot URDF that is not there (looked up beside the scenario, like fmu:)
    (GOOD.replace("fmu: mass1d", "fmu: robot\n    build: {urdf: arms/nowhere.urdf}"), 5,
     ["plants[0].build.urdf", "URDF file 'arms/nowhere.urdf' does not exist", "relative to the scenario file"]),
    # a parameter name in the wrong case
    (GOOD.replace("{k: -10.0, unit: m}", "{K: -10.0, unit: m}"), 9, ["unknown parameter(s) K", "did you mean 'k'?"]),
    # a numeric parameter given as a string
    (GOOD.replace("{k: -10.0, unit: m}", "{k: ten, unit: m}"), 9, ["parameter k: 'ten' is not a number"]),
    # a negative lockstep spin
    (GOOD.replace("step: 0.001}", "step: 0.001, spin: -0.001}"), 1, ["run.spin", "must be at least 0"]),
])
def test_validation_error(write_scenario, capsys, text, line, expected):
    code, err, path = check(write_scenario, capsys, text)
    assert code == 2
    assert f"{path}:{line}" in err, err
    for fragment in expected:
        assert fragment in err, f"{fragment!r} not in {err!r}"
    assert "Traceback" not in err


@pytest.mark.parametrize("scenario, setting, fragment", [
    # a fuzz of the shipped controllers' parameters: these ran (exit 0) with the value taken for what it
    # was not: a flag given 'x' or [] is truthy, a mass of -inf, a gain of inf, an empty list for a number
    ("seed003_sac.yaml", "controllers.ops.parameters.gravity=x", "parameter gravity: 'x'; expected true or false"),
    ("seed003_sac.yaml", "controllers.ops.parameters.use_f_hat=[]", "parameter use_f_hat: []; expected true or false"),
    ("seed003_conventional.yaml", "controllers.hyb.parameters.m2=-.inf", "parameter m2: -inf is not finite"),
    ("seed004_adaptive_0kg.yaml", "controllers.dec.parameters.estimator_gain=.inf",
     "parameter estimator_gain: inf is not finite"),
    ("seed004_adaptive_0kg.yaml", "controllers.dec.parameters.adaptive=-.inf", "parameter adaptive: -inf; expected"),
    ("seed001_paper_rig.yaml", "controllers.ops.parameters.inertia_scale=[]", "parameter inertia_scale: [] is not a "
                                                                              "number"),
    ("seed001_teleop_trocar.yaml", "controllers.ops.parameters.trocar=[0.1, .nan, 0.0]",
     "parameter trocar: [0.1, nan, 0.0] is not finite"),
])
def test_a_shipped_controllers_parameter_of_the_wrong_kind_is_refused_at_its_line(capsys, scenario, setting,
                                                                                   fragment):
    assert main(["check", str(ROOT / "scenarios" / scenario), "--set", setting]) == 2
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err, err


@pytest.mark.parametrize("scenario, setting, fragment", [
    # a fuzz of the shipped controllers' parameters: each of these ran to exit 0 with a value that has no
    # physical meaning (a mass or inertia <= 0, a negative stiffness, a fractional count of axes)
    ("admittance_1dof.yaml", "controllers.adm.parameters.M=-1", "parameter M: -1 is out of range: it must be >= 0 "
                                                                "(in kg)"),
    ("admittance_1dof.yaml", "controllers.adm.parameters.Md=0", "parameter Md: 0 is out of range: it must be > 0"),
    ("seed003_conventional.yaml", "controllers.hyb.parameters.m1=-1", "parameter m1: -1 is out of range: it must be "
                                                                      "> 0 (in kg)"),
    ("teleop_1dof.yaml", "controllers.hand.parameters.K_h=-200", "parameter K_h: -200 is out of range: it must be "
                                                                 ">= 0 (in N/m)"),
    ("teleop_1dof.yaml", "controllers.coupling_s.parameters.n=1.5", "parameter n: 1.5 is out of range: it must be "
                                                                    "an integer in [1, 100]"),
    ("seed000_free_space.yaml", "controllers.aob.parameters.R=0", "parameter R: 0 is out of range: it must be > 0"),
    # a whole number, but one the run would loop over for ever (Newton steps per period): it hung
    ("seed002_planar3_fig6.yaml", "controllers.adm.parameters.ik_iterations=1e300",
     "parameter ik_iterations: 1e+300 is out of range: it must be an integer in [1, 100]"),
    ("seed004_adaptive_0kg.yaml", "controllers.dec.parameters.payloads=[0, -5, 10]",
     "parameter payloads: [0, -5, 10] has -5, which is out of range: it must be >= 0 (in kg)"),
])
def test_a_shipped_controllers_parameter_out_of_its_range_is_refused_at_its_line(capsys, scenario, setting,
                                                                                 fragment):
    path = ROOT / "scenarios" / scenario
    assert main(["check", str(path), "--set", setting]) == 2
    err = capsys.readouterr().err
    name = setting.split("=")[0].rsplit(".", 1)[1]
    assert fragment in err and "Traceback" not in err, err
    assert f".parameters.{name}" in err, err     # the field is named, not only the controller


@pytest.mark.parametrize("low, high, value, problem", [
    ("1e-9", None, -1.0, "-1 kg is below M's declared min 1e-09 kg"),
    ("0", "10", 10.5, "10.5 kg is above M's declared max 10 kg"),
    ("0", "10", 10.0, None),                      # the bounds themselves are in range
    (None, None, -1e300, None),                   # no declared range: any finite number
    ("not a number", None, -5.0, None),           # an unreadable bound is no bound
])
def test_a_float_value_is_held_to_its_variables_declared_range(low, high, value, problem):
    from cosim.fmu import Variable, value_problem

    var = Variable(name="M", vr=0, type="Real", causality="parameter", variability="tunable", initial=None,
                   unit="kg", start="2", description="", min=low, max=high)
    assert value_problem(var, value, fmi3=False) == problem


@pytest.mark.parametrize("where, line, fix", [
    ("plants", 5, "give M a value of type Real within [1e-9, inf] in kg, e.g. M: 2"),
    ("events", 11, "give M a value of type Real within [1e-9, inf] in kg"),
])
def test_a_plant_value_below_its_declared_min_is_refused_at_its_line(write_scenario, capsys, where, line, fix):
    # mass1d declares M >= 1e-9 kg: a start value or an event's value below it is refused before any
    # FMU sees it (an FMU need not check its range, and one that does not would simulate on)
    text = (GOOD.replace("{M: 2.0}", "{M: -1.0}") if where == "plants"
            else GOOD.replace("events:\n", "events:\n  - {at: 0.02, set: {mass.M: -3.0}}\n"))
    code, err, path = check(write_scenario, capsys, text)
    assert code == 2 and f"{path}:{line}:" in err, err
    assert "is below M's declared min 1e-09 kg" in err and f"fix: {fix}" in err, err


def test_all_problems_reported_at_once(write_scenario, capsys):
    text = GOOD.replace("run: {", "runn: {").replace("name: gain", "name: mass")
    code, err, path = check(write_scenario, capsys, text)
    assert code == 2
    assert "unknown key 'runn'" in err and "duplicate name 'mass'" in err


def test_missing_scenario_file(tmp_path, capsys):
    assert main(["check", str(tmp_path / "none.yaml")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_bad_yaml_names_the_line(write_scenario, capsys):
    code, err, path = check(write_scenario, capsys, "run: {stop_time: 1\nplants: [")
    assert code == 2 and "invalid YAML" in err and f"{path}:" in err


def test_set_override_and_its_errors(write_scenario, capsys):
    path = write_scenario(GOOD)
    assert main(["check", str(path), "--set", "plants.mass.parameters.M=3"]) == 0
    capsys.readouterr()
    assert main(["check", str(path), "--set", "plants.mas.parameters.M=3"]) == 2
    err = capsys.readouterr().err
    assert "no item named 'mas'" in err and "use one of mass" in err
    assert main(["check", str(path), "--set", "run.stop_time=abc"]) == 2
    assert "--set: run.stop_time: must be a number" in capsys.readouterr().err


def test_exit_status_2_without_traceback_from_the_command(write_scenario, cosim_env):
    path = write_scenario(GOOD.replace("from: mass.x", "from: mass.xx"))
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(path)], capture_output=True,
                          text=True, env=cosim_env)
    assert proc.returncode == 2
    assert "has no output 'xx'" in proc.stderr and "Traceback" not in proc.stderr


def test_a_rejected_connection_is_not_also_reported_as_missing(write_scenario, capsys):
    code, err, path = check(write_scenario, capsys, GOOD.replace("{from: mass.x, to: gain.u}",
                                                                 "{from: mass.v, to: gain.u}"))
    assert code == 2 and "unit mismatch: mass.v is in m/s, gain.u expects m" in err
    assert "is not connected" not in err
