"""A newcomer's walk: their own controller and scenario, and the mistakes they make on the way.

Every mistake must give one message naming the file:line (the scenario's, and the user's
own code where the fault is there), the YAML field and the fix, exit status 2, no
traceback, and no trace that looks complete. The user's controller lives in a package
written into tmp_path (a fresh package name per test, so that Python's module cache
never hands one test another's code); in-process runs go through `cosim.cli.main`, runs
whose exit status and stderr are the point are `cosim` subprocesses.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.trace import read_trace, trace_info

#: The user's controller, as docs/controllers.md "Writing your own" shows one: a PD
#: position loop with a force feed-forward and a first-order velocity filter (state).
PDFF = '''\
import math
from cosim.controller import Controller, Param, Port


class PDFF(Controller):
    """F = Kp (x_d - x) - Kd v_f + F_ff, v_f a first-order low-pass of v."""
    parameters = (
        Param("Kp", 400.0, "N/m", "position gain"),
        Param("Kd", 40.0, "N.s/m", "velocity gain"),
        Param("F_ff", 0.0, "N", "force feed-forward"),
        Param("tau_v", 0.005, "s", "velocity filter time constant"),
    )

    def reset(self, params, *, dt):
        self.Kp, self.Kd, self.F_ff = float(params["Kp"]), float(params["Kd"]), float(params["F_ff"])
        self.alpha = 1.0 - math.exp(-dt / float(params["tau_v"]))
        self.v_f = 0.0
        self.inputs = (Port("x", 1, "m"), Port("v", 1, "m/s"), Port("x_d", 1, "m"))
        self.outputs = (Port("F", 1, "N"), Port("v_f", 1, "m/s"))

    def step(self, t, inputs):
        self.v_f += self.alpha * (inputs["v"] - self.v_f)
        F = self.Kp * (inputs["x_d"] - inputs["x"]) - self.Kd * self.v_f + self.F_ff
        return {"F": F, "v_f": self.v_f}
'''

#: mass1d against the contact wall (x = 0.02 m), PD set-point stepped to 3 cm at 0.5 s by an
#: event on the controller's unconnected input x_d, position read over a delayed, noisy link.
SCENARIO = """\
run: {stop_time: 1.0, step: 0.001}
plants:
  - name: mass
    fmu: mass1d
    parameters: {M: 2.0}
  - name: wall
    fmu: contact
    parameters: {s1_K: 3000.0}
controllers:
  - name: pd
    type: PKG.pd:PDFF
    parameters: {Kp: 400.0, Kd: 40.0}
connections:
  - {from: mass.x, to: pd.x, link: {delay: 0.002, noise: 0.0001}}
  - {from: mass.v, to: pd.v}
  - {from: pd.F, to: mass.F}
  - {from: mass.x, to: "wall.p[1]"}
  - {from: mass.v, to: "wall.v[1]"}
  - {from: "wall.F[1]", to: mass.F_ext}
events:
  - {at: 0.5, set: {pd.x_d: 0.03}}
record:
  path: TRACE
"""

_count = [0]


@pytest.fixture
def user(tmp_path, monkeypatch, write_scenario):
    """Write the user's package (PDFF, or edited source) and a scenario using it; return helpers."""
    monkeypatch.syspath_prepend(str(tmp_path))

    class User:
        def __init__(self):
            self.trace = tmp_path / "t.mcap"

        def write(self, source: str = PDFF, scenario: str = SCENARIO) -> Path:
            _count[0] += 1   # a new package name per write: Python's module cache never serves an old one
            self.pkg = f"walk_user_{_count[0]}"
            pkg = tmp_path / self.pkg
            pkg.mkdir(exist_ok=True)
            (pkg / "__init__.py").write_text("")
            (pkg / "pd.py").write_text(source)
            self.module = pkg / "pd.py"
            return write_scenario(scenario.replace("PKG", self.pkg).replace("TRACE", str(self.trace)))

        def env(self, cosim_env: dict) -> dict:
            env = dict(cosim_env)
            env["PYTHONPATH"] = str(tmp_path) + ":" + env["PYTHONPATH"]
            return env

    return User()


def edit(old: str, new: str, text: str = PDFF) -> str:
    assert old in text, old
    return text.replace(old, new)


def cosim(args: list[str], env: dict) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], capture_output=True, text=True, env=env)


def test_the_walk_runs_and_settles_where_the_wall_and_the_pd_balance(user, capsys, tmp_path):
    path = user.write()
    assert main(["check", str(path)]) == 0, capsys.readouterr().err
    assert main(["run", str(path), "--no-progress"]) == 0, capsys.readouterr().err
    rows = [(t_ns * 1e-9, m["x"]) for _, t_ns, m in read_trace(user.trace, topics=["/plants/mass"])]
    t, x = np.array(rows).T
    # before the step the set-point is 0 (an event-set input starts at 0): the mass stays near rest,
    # moved only by the sensor noise through Kp (0.1 mm std -> 0.04 N; ~1e-5 m seen), far from 3 cm
    assert abs(x[t < 0.5]).max() < 1e-4
    # after it, statics: Kp (x_d - x) = K (x - 0.02) -> x = (400 0.03 + 3000 0.02) / 3400 = 21.176 mm;
    # the noise (0.1 mm std through Kp) moves the final value by ~1e-5 m, hence the tolerance
    assert x[-1] == pytest.approx((400 * 0.03 + 3000 * 0.02) / 3400, abs=5e-5)
    assert trace_info(user.trace).status == "complete"
    out = tmp_path / "csv"
    assert main(["trace", "export", str(user.trace), "--csv", str(out)]) == 0
    # the event-set set-point is recorded next to the outputs: 0, then 3 cm from t = 0.5 s on
    assert (out / "controllers__pd.csv").read_text().startswith("t,F,v_f,x_d")
    x_d = {t_ns: m["x_d"] for _, t_ns, m in read_trace(user.trace, topics=["/controllers/pd"])}
    assert x_d[499_000_000] == 0.0 and x_d[500_000_000] == 0.03


def test_an_event_may_not_set_a_connected_controller_input_or_an_output(user, capsys):
    text = SCENARIO.replace("{at: 0.5, set: {pd.x_d: 0.03}}", "{at: 0.5, set: {pd.v: 0.03, pd.F: 1.0}}")
    path = user.write(scenario=text)
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert "pd.v is connected, so an event cannot set it" in err
    assert "pd.F is an output; events set inputs" in err
    assert "input pd.x_d (m) is not connected" in err and "or set it with an event" in err


def test_an_fmu_by_path_works_and_fmu_info_reads_it(user, capsys, tmp_path):
    fmu = tmp_path / "m.fmu"
    assert main(["fmu", "build", "mass1d", "--out", str(fmu)]) == 0
    assert main(["fmu", "info", str(fmu)]) == 0
    assert "F_b" in capsys.readouterr().out
    path = user.write(scenario=SCENARIO.replace("fmu: mass1d", "fmu: m.fmu"))   # relative to the scenario
    assert main(["check", str(path)]) == 0, capsys.readouterr().err


@pytest.mark.parametrize("old, new, expected", [
    # a wrong port name: ONE message (not also "pd.x is not connected")
    ("to: pd.x,", "to: pd.xx,", ["connections[0].to: 'pd' has no input 'xx'", "did you mean 'x'?"]),
    ("{from: mass.v, to: pd.v}", "{from: mass.a, to: pd.v}", ["unit mismatch: mass.a is in m/s2, pd.v expects m/s"]),
    ("  - {from: mass.v, to: pd.v}\n", "", ["input pd.v (m/s) is not connected"]),
    ("  - {from: mass.v, to: pd.v}\n", "  - {from: mass.v, to: pd.v}\n  - {from: pd.v_f, to: pd.v}\n",
     ["pd.v is already wired"]),
    ("{Kp: 400.0, Kd: 40.0}", "{Kp: 400.0, kd: 40.0}", ["unknown parameter(s) kd", "did you mean 'Kd'?"]),
    ("{Kp: 400.0, Kd: 40.0}", "{Kp: 400.0, Kd: fast}", ["parameter Kd: 'fast' is not a number (in N.s/m)"]),
    # a list where the user's reset() wants one float: their line, and which parameter
    ("{Kp: 400.0, Kd: 40.0}", "{Kp: 400.0, Kd: [40.0, 1.0]}",
     ["reset() raised", "pd.py:15: TypeError", "Kd is given [40.0, 1.0] but its default is one number"]),
    ("{Kp: 400.0, Kd: 40.0}", "{Kp: 400.0, Kd: 40.0, tau_v: [0.1]}",
     ["pd.py:16: TypeError", "tau_v is given [0.1] but its default is one number (0.005)"]),
    ("{M: 2.0}", "{M: [2.0, 1.0]}", ["mass.M takes one Real value, got [2.0, 1.0]", "give one number in kg"]),
    ("type: PKG.pd:PDFF", "type: PKG.pd:PDFF\n    period: 2.5",
     ["period: must be a whole number of macro steps, got 2.5\n"]),   # no "2.5 s would be 2500 steps" hint
    ("PKG.pd:PDFF", "PKG.pd:PDF", ["has no class 'PDF'", "did you mean 'PDFF'?"]),
    ("PKG.pd:PDFF", "PKG.pd.PDFF", ["did you mean", ".pd:PDFF' (module:Class, with a colon)"]),
    ("PKG.pd:PDFF", "PKG.pdd:PDFF", ["no module named", "on the import path", "PYTHONPATH"]),
])
def test_a_scenario_mistake_is_one_clear_message(user, capsys, old, new, expected):
    where = "plants" if "M: 2.0" in old else None
    path = user.write(scenario=edit(old, new, SCENARIO))
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err.replace(user.pkg, "PKG")
    for fragment in expected:
        assert fragment in err, f"{fragment!r} not in {err!r}"
    assert err.count("\nerror") == 0 and err.count("fix:") == 1, err   # one problem, one fix
    assert f"{path}:" in err and (where is None or where in err)
    assert "Traceback" not in err


def test_a_wrong_length_list_for_a_scalar_or_vector_parameter_is_not_blamed_on_its_default(tmp_path, capsys):
    # human_arm takes center as one number or n values: its own message says what is wrong, and the
    # fix does not add "its default is one number", which would send the user the wrong way
    path = tmp_path / "s.yaml"
    path.write_text("run: {stop_time: 0.01, step: 0.001}\nplants:\n  - {name: mass, fmu: mass1d}\n"
                    "controllers:\n  - {name: h, type: human_arm, parameters: {center: [1, 2, 3]}}\n")
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert "center has 3 values; expected 1 or n = 1" in err and "fix:" in err, err
    assert "its default is one number" not in err, err


@pytest.mark.parametrize("old, new, line, expected", [
    ("self.v_f = 0.0", "self.v_f = = 0.0", 17, "SyntaxError: invalid syntax"),
    ("import math", "import math\nimport numpyy", 2, "ModuleNotFoundError: No module named 'numpyy'"),
    ("import math", "from math import expp", 1, "ImportError: cannot import name 'expp'"),
    ("import math", "import math\nSCALE = 1 / 0", 2, "ZeroDivisionError"),
])
def test_an_error_in_the_users_module_shows_their_file_and_line(user, capsys, old, new, line, expected):
    path = user.write(edit(old, new))
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"{user.module}:{line}: {expected}" in err, err
    assert "controllers[0].type" in err and "Traceback" not in err


def test_a_reset_that_overflows_on_its_way_to_refusing_prints_only_its_refusal(user, cosim_env):
    # numpy warns "overflow encountered in dot" on the norm of a 1e165 vector; the reset then
    # refuses: its message is the one the user sees, not the warning before it too
    path = user.write(edit("self.v_f = 0.0", "import numpy as np\n"
                           "        if np.linalg.norm(np.full(3, self.Kp)) > 1e9:\n"
                           "            raise ValueError(f'Kp {self.Kp} is too large')\n"
                           "        self.v_f = 0.0"))
    proc = cosim(["check", str(path), "--set", "controllers[0].parameters.Kp=1e165"], user.env(cosim_env))
    assert proc.returncode == 2, proc.stderr
    assert "reset() raised" in proc.stderr and "ValueError: Kp 1e+165 is too large" in proc.stderr
    assert "Warning" not in proc.stderr and proc.stderr.startswith("error: "), proc.stderr


def test_a_reset_that_warns_and_accepts_keeps_its_warning(user, capsys):
    path = user.write(edit("self.v_f = 0.0", "self.v_f = 0.0\n"
                           "        import warnings; warnings.warn('tau_v is below dt', RuntimeWarning)"))
    with pytest.warns(RuntimeWarning, match="tau_v is below dt"):
        assert main(["check", str(path)]) == 0, capsys.readouterr().err


def test_reset_that_forgets_self_inputs_is_one_message(user, capsys):
    path = user.write(edit("self.inputs = (", "self.inputz = ("))
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert "self.inputs is empty after reset() (the scenario uses pd.x, pd.v, pd.x_d)" in err
    assert err.count("fix:") == 1 and "set self.inputs = (Port(" in err


def test_reset_raising_names_the_users_line(user, capsys):
    path = user.write(edit("self.v_f = 0.0", "self.v_f = params['v0']"))
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"reset() raised {user.module}:17: KeyError: 'v0'" in err and "controllers[0].parameters" in err


@pytest.mark.parametrize("ret, expected", [
    ('return {"F": F}', "step() returned no output 'v_f' (declared outputs: F, v_f) at t = 0 s"),
    ('return {"F": F, "v_f": self.v_f, "junk": 1.0}', "step() returned undeclared output(s) 'junk'"),
    ('return {"F": [F, F], "v_f": self.v_f}', "output 'F' has shape (2,); the port has size 1"),
    ('return {"F": "x", "v_f": self.v_f}', "output 'F' is 'x', not a number"),
    ("pass", "step() returned None, not a dict (no return statement?)"),
])
def test_step_returning_the_wrong_outputs(user, capsys, ret, expected):
    path = user.write(edit('return {"F": F, "v_f": self.v_f}', ret))
    assert main(["run", str(path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert expected in err, err
    assert f"{path}:10: controllers[0]" in err
    assert trace_info(user.trace).status != "complete"


def test_step_returning_nan_stops_the_run_as_diverged(user, capsys):
    path = user.write(edit('return {"F": F,', 'return {"F": F if t < 0.4 else float("nan"),'))
    assert main(["run", str(path), "--no-progress"]) == 3    # documented: diverged is 3, not 2
    assert "pd.F = nan at t = 0.4 s" in capsys.readouterr().err
    assert trace_info(user.trace).status == "diverged"


def test_step_raising_names_controller_time_and_line_and_debug_shows_the_traceback(user, cosim_env):
    path = user.write(edit("self.v_f += ", "if t >= 0.3:\n            raise RuntimeError('boom')\n"
                                           "        self.v_f += "))
    env = user.env(cosim_env)
    proc = cosim(["run", str(path), "--no-progress"], env)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert (f"controller 'pd' ({user.pkg}.pd:PDFF) raised RuntimeError: boom in step() at t = 0.3 s "
            f"({user.module}:23)") in proc.stderr, proc.stderr
    assert f"{path}:10: controllers[0]" in proc.stderr and "cosim --debug" in proc.stderr
    info = trace_info(user.trace)
    assert info.status != "complete" and "boom" in info.metadata["cosim.status"]["message"]
    proc = cosim(["--debug", "run", str(path), "--no-progress"], env)
    assert proc.returncode == 1
    # the user's own frame and line are in the traceback
    assert f'File "{user.module}", line 23, in step' in proc.stderr and "RuntimeError: boom" in proc.stderr


def test_a_syntax_error_in_the_users_module_from_the_command(user, cosim_env):
    path = user.write(edit("self.v_f = 0.0", "self.v_f = = 0.0"))
    proc = cosim(["run", str(path)], user.env(cosim_env))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert f"{user.module}:17: SyntaxError" in proc.stderr
    assert not user.trace.exists()


@pytest.mark.parametrize("text, line, expected, fix", [
    (SCENARIO.replace("{from: mass.v, to: pd.v}", "{from: mass.v, to: pd.v"), 15,
     "the {...} or [...] opened on this line is not closed (line 16", "close the brackets on line 15"),
    (SCENARIO.replace('to: "wall.p[1]"', "to: wall.p[1]"), 17, "expected ',' or '}', but got '['",
     "quote a name with an element index"),
    (SCENARIO.replace("    fmu: mass1d", "\tfmu: mass1d"), 4, "found character '\\t'", "indent with spaces"),
    (SCENARIO.replace("    parameters: {M: 2.0}", "   parameters: {M: 2.0}"), 5, "expected <block end>",
     "check the indentation of line 5"),
    ("", 1, "the scenario file is empty", "a scenario needs at least plants:"),
    ("# only a comment\n", 1, "the scenario file is empty", "a scenario needs at least plants:"),
])
def test_yaml_mistakes(user, capsys, text, line, expected, fix):
    path = user.write(scenario=text)
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"error: {path}:{line}: " in err and expected in err and f"fix: {fix}" in err, err
    assert err.count("fix:") == 1


def test_cosim_controllers_shows_a_user_class(user, capsys):
    user.write()
    assert main(["controllers", f"{user.pkg}.pd:PDFF"]) == 0
    out = capsys.readouterr().out
    assert "F = Kp (x_d - x)" in out and "tau_v" in out and "[N.s/m]" in out
    assert main(["controllers", f"{user.pkg}.pd:PDF"]) == 2
    assert "has no class 'PDF'" in capsys.readouterr().err


def test_the_controllers_md_example_runs_as_written(tmp_path, monkeypatch, capsys):
    """docs/controllers.md's PDFF and its scenario, verbatim, settle where the text says (21.2 mm)."""
    import re

    md = (Path(__file__).resolve().parents[1] / "docs" / "controllers.md").read_text()
    section = md[md.index("A controller with state"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    scenario = re.search(r"```yaml\n(.*?)```", section, re.S).group(1)
    pkg = tmp_path / "walk_docs_mylab"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "pd.py").write_text(code)
    monkeypatch.syspath_prepend(str(tmp_path))
    path = tmp_path / "docs.yaml"
    path.write_text(scenario.replace("mylab.pd:PDFF", "walk_docs_mylab.pd:PDFF"))
    out = tmp_path / "docs.mcap"
    assert main(["run", str(path), "--out", str(out), "--no-progress"]) == 0, capsys.readouterr().err
    x = [m["x"] for _, _, m in read_trace(out, topics=["/plants/mass"])]
    # 0.05 mm: the sensor noise (0.1 mm std through Kp) moves the final sample by ~1e-5 m
    assert x[-1] == pytest.approx(0.0212, abs=5e-5)


def test_an_event_sets_one_element_or_every_element_of_a_vector_controller_input(write_scenario, capsys,
                                                                                  tmp_path):
    text = """\
    run: {stop_time: 0.01, step: 0.001}
    plants:
      - {name: mass, fmu: mass1d}
    controllers:
      - {name: gain, type: fixture_controllers:Gain, parameters: {k: 2.0, size: 2, unit: m}}
    events:
      - {at: 0.003, set: {"gain.u[2]": 1.5}}
      - {at: 0.006, set: {gain.u: -1.0}}
    """
    path = write_scenario(text)
    out = tmp_path / "v.mcap"
    assert main(["run", str(path), "--out", str(out), "--no-progress"]) == 0, capsys.readouterr().err
    y = {round(t * 1e-6): m["y"] for _, t, m in read_trace(out, topics=["/controllers/gain"])}
    assert y[2] == [0.0, 0.0] and y[3] == [0.0, 3.0] and y[6] == [-2.0, -2.0]


@pytest.mark.parametrize("old, new, expected", [
    ("def reset(self, params, *, dt):", "def reset(self, params):\n        dt = 1e-3",
     ["reset() raised TypeError: PDFF.reset() got an unexpected keyword argument 'dt'",
      "fix: define it as def reset(self, params, *, dt):"]),
    ("class PDFF(Controller):", "class PDFF:", ["is not a cosim.controller.Controller subclass",
                                                "fix: derive it from cosim.controller.Controller"]),
    ('self.outputs = (Port("F", 1, "N"), Port("v_f", 1, "m/s"))', 'self.outputs = ("F", "v_f")',
     ["self.outputs is ('F', 'v_f') after reset(), not a tuple of cosim.controller.Port"]),
    ('Port("v_f", 1, "m/s"))', 'Port("F", 1, "m/s"))', ["self.outputs names the port 'F' twice"]),
    # the one-element tuple without its comma, in both places a newcomer writes one
    ('self.outputs = (Port("F", 1, "N"), Port("v_f", 1, "m/s"))', 'self.outputs = (Port("F", 1, "N"))',
     ["self.outputs is Port(name='F'", "a one-element tuple needs a trailing comma: (Port(...),)"]),
    ('    parameters = (\n        Param("Kp", 400.0, "N/m", "position gain"),',
     '    parameters = (Param("Kp", 400.0, "N/m", "position gain"))\n    unused = (',
     ["PDFF': its class attribute parameters is Param(name='Kp'", "a one-element tuple needs a trailing comma: (Param(...),)"]),
])
def test_a_controller_class_mistake_is_one_message_at_check(user, capsys, old, new, expected):
    path = user.write(edit(old, new))
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    for fragment in expected:
        assert fragment in err, err
    assert err.count("fix:") == 1 and "Traceback" not in err
    assert "cosim/wiring.py" not in err   # never cosim's own line where the user's is meant


@pytest.mark.parametrize("old, new, expected", [
    ("def step(self, t, inputs):", "def step(self, t, inputs, more):",
     ["missing 1 required positional argument: 'more' in step() at t = 0 s\n", "define it as def step(self, t, inputs):"]),
    # numpy raises, deep in numpy: the line shown is the user's call, not numpy's
    ("self.v_f += ", "__import__('numpy').linalg.inv(__import__('numpy').zeros((2, 2)))\n        self.v_f += ",
     ["LinAlgError: Singular matrix in step() at t = 0 s (MODULE:22)"]),
])
def test_step_call_mistakes_name_the_users_line_or_the_signature(user, capsys, old, new, expected):
    path = user.write(edit(old, new))
    assert main(["run", str(path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    for fragment in expected:
        assert fragment.replace("MODULE", str(user.module)) in err, err


def test_an_event_after_the_stop_time_is_an_error_unless_set_cut_the_run_short(user, capsys):
    path = user.write(scenario=SCENARIO.replace("{at: 0.5,", "{at: 2.0,"))
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"{path}:21: events[0].at: event time 2.0 s is after run.stop_time = 1.0 s, so it never happens" in err
    # a run cut short from the command line (a quick look, a sweep) keeps its later events quietly
    path = user.write()
    assert main(["check", str(path), "--set", "run.stop_time=0.2"]) == 0, capsys.readouterr().err


def test_a_zero_delay_loop_names_its_controllers_and_a_connection(write_scenario, capsys):
    text = """\
    plants:
      - {name: mass, fmu: mass1d}
    controllers:
      - {name: a, type: fixture_controllers:Gain, parameters: {unit: m}}
      - {name: b, type: fixture_controllers:Gain, parameters: {unit: m}}
    connections:
      - {from: b.y, to: a.u}
      - {from: a.y, to: b.u}
    """
    path = write_scenario(text)
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"{path}:8: connections[1]: the controllers form a zero-delay loop (an algebraic loop): a -> b -> a" in err


def test_cosim_controllers_on_a_class_whose_parameters_lack_the_comma(user, capsys):
    user.write(edit('''    parameters = (
        Param("Kp", 400.0, "N/m", "position gain"),''', '''    parameters = (Param("Kp", 400.0, "N/m", "position gain"))
    unused = ('''))
    assert main(["controllers", f"{user.pkg}.pd:PDFF"]) == 2
    assert "a one-element tuple needs a trailing comma" in capsys.readouterr().err


def test_a_bare_assert_in_the_users_code_reads_cleanly(user, capsys):
    path = user.write(edit("self.v_f = 0.0", "assert dt > 1.0"))
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"reset() raised {user.module}:17: AssertionError\n" in err, err
    path = user.write(edit("self.v_f += ", "assert t < 0.2\n        self.v_f += "))
    assert main(["run", str(path), "--no-progress"]) == 2
    assert f"raised AssertionError in step() at t = 0.2 s ({user.module}:22)" in capsys.readouterr().err


def test_a_bad_parameter_from_set_is_located_at_set(user, capsys):
    path = user.write()
    assert main(["check", str(path), "--set", "controllers.pd.parameters.Kp=abc"]) == 2
    err = capsys.readouterr().err
    assert "error: --set: controllers[0].parameters.Kp: controller 'pd'" in err and "'abc' is not a number" in err


def test_cosim_controllers_marks_required_parameters_and_gives_the_import_fix(user, capsys):
    user.write(edit('Param("Kp", 400.0, "N/m", "position gain")', 'Param("Kp", None, "N/m", "position gain")'))
    assert main(["controllers", f"{user.pkg}.pd:PDFF"]) == 0
    out = capsys.readouterr().out
    kp = next(line for line in out.splitlines() if line.strip().startswith("Kp "))
    assert "required" in kp and "None" not in kp, kp
    assert out.count(f"{user.pkg}.pd:PDFF") == 1, out     # the name, not the name again in brackets
    assert main(["controllers", "walk_no_such_pkg.pd:PDFF"]) == 2
    err = capsys.readouterr().err
    assert "no module named 'walk_no_such_pkg'" in err and "PYTHONPATH" in err, err


def test_cosim_check_lists_controller_ports_and_the_vector_elements_nothing_feeds(capsys):
    scenario = Path(__file__).resolve().parents[1] / "scenarios" / "seed000_puma_force_step.yaml"
    assert main(["check", str(scenario)]) == 0
    out = capsys.readouterr().out
    assert "controller aob: in " in out and "f[3] [N]" in out, out
    # the sensor feeds only f[1] (the normal force): the other two axes read 0, and check says so
    assert "note: aob.f[2], aob.f[3] fed by no connection or event (read 0)" in out, out
    scenario = Path(__file__).resolve().parents[1] / "scenarios" / "teleop_1dof.yaml"
    assert main(["check", str(scenario)]) == 0
    assert "note:" not in capsys.readouterr().out
