"""SSP in and out (issue 15 items 4, 5), on the tests' own typed FMI 2.0 FMU (tests/fmu_types.py).

In: an SSP written here (components, SSV parameters through an SSM mapping, a
unit conversion and a linear transformation, the OSP step annotation) runs in
cosim, and without transformations gives what `fmpy.ssp.simulation.simulate_ssp`
gives. Out: `cosim export --ssp` of a scenario whose plants connect only to each
other validates, runs in libcosim and in fmpy.ssp with cosim's results.
"""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.errors import ScenarioError
from cosim.runner import run
from cosim.scenario import load_scenario
from cosim.trace import read_trace
from fmu_types import build_typed

SSD_HEAD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
    xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping"
    xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations" version="1.0" name="{name}">
"""


def component(name, connectors, bindings=""):
    rows = "".join(f'<ssd:Connector name="{c}" kind="{k}"><ssc:{t}{f" unit={chr(34)}{u}{chr(34)}" if u else ""}/>'
                   f"</ssd:Connector>" for c, k, t, u in connectors)
    return (f'<ssd:Component name="{name}" type="application/x-fmu-sharedlibrary" source="resources/typed2.fmu">'
            f"<ssd:Connectors>{rows}</ssd:Connectors>{bindings}</ssd:Component>")


def experiment(stop=1.0, step=0.1):
    ann = ("" if step is None else
           '<ssd:Annotations><ssc:Annotation type="com.opensimulationplatform"><osp:Algorithm>'
           f'<osp:FixedStepAlgorithm baseStepSize="{step}"/></osp:Algorithm></ssc:Annotation></ssd:Annotations>')
    return f'<ssd:DefaultExperiment startTime="0" stopTime="{stop}">{ann}</ssd:DefaultExperiment>'


def write_ssp(path: Path, fmu: Path, body: str, *, units="", exp=None, files=None) -> Path:
    ssd = SSD_HEAD.format(name=path.stem) + body + units + (exp if exp is not None else experiment()) + \
        "</ssd:SystemStructureDescription>\n"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("SystemStructure.ssd", ssd)
        zf.write(fmu, "resources/typed2.fmu")
        for name, text in (files or {}).items():
            zf.writestr(name, text)
    return path


@pytest.fixture(scope="module")
def fmu2(tmp_path_factory):
    return build_typed(tmp_path_factory.mktemp("typed"), fmi=2)


def plain_system(fmu2, path):
    """a -> b on Real and Integer; a's inputs 0 (the initial coupling fmpy.ssp assumes), and no
    unconnected input connectors (fmpy.ssp wants every input connector connected)."""
    body = ('<ssd:System name="plain"><ssd:Elements>'
            + component("a", [("y_Real", "output", "Real", ""), ("y_Integer", "output", "Integer", "")],
                        '<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>'
                        '<ssv:ParameterSet version="1.0" name="p"><ssv:Parameters>'
                        '<ssv:Parameter name="u_Real"><ssv:Real value="0"/></ssv:Parameter>'
                        '<ssv:Parameter name="u_Integer"><ssv:Integer value="0"/></ssv:Parameter>'
                        '</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding>'
                        '</ssd:ParameterBindings>')
            + component("b", [("u_Real", "input", "Real", ""), ("u_Integer", "input", "Integer", ""),
                              ("y_Real", "output", "Real", ""), ("y_Integer", "output", "Integer", "")])
            + '</ssd:Elements><ssd:Connections>'
            '<ssd:Connection startElement="a" startConnector="y_Real" endElement="b" endConnector="u_Real"/>'
            '<ssd:Connection startElement="a" startConnector="y_Integer" endElement="b" endConnector="u_Integer"/>'
            '</ssd:Connections></ssd:System>')
    return write_ssp(path, fmu2, body)


def fmpy_ssp(path, parameters):
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet

    pset = ParameterSet(parameters=[Parameter(name=n, type=t, value=v) for n, t, v in parameters])
    return simulate_ssp(str(path), stop_time=1.0, step_size=0.1, parameter_set=pset)


def trace(path, topic):
    return [m for _, _, m in read_trace(path, topics=[topic])]


def test_an_ssp_runs_as_fmpy_ssp_runs_it(fmu2, tmp_path):
    ssp = plain_system(fmu2, tmp_path / "plain.ssp")
    out = tmp_path / "p.mcap"
    run(load_scenario(ssp), out=str(out))
    a, b = trace(out, "/plants/a"), trace(out, "/plants/b")
    assert len(a) == len(b) == 11
    # fmpy.ssp: every connector starts at 0, u_Integer included; it does not read the SSD's bindings
    ref = fmpy_ssp(ssp, [("a.u_Real", "Real", "0"), ("a.u_Integer", "Integer", "0")])
    # fmpy's row k holds the outputs after the step from t_k, cosim's sample k + 1
    for k in range(10):
        for comp, ours in (("a", a), ("b", b)):
            assert ours[k + 1]["y_Real"] == ref[f"{comp}.y_Real"][k], (comp, k)
            assert ours[k + 1]["y_Integer"] == ref[f"{comp}.y_Integer"][k], (comp, k)


def test_units_transformations_ssv_and_ssm(fmu2, tmp_path):
    ssv = ('<?xml version="1.0" encoding="UTF-8"?><ssv:ParameterSet '
           'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="set">'
           '<ssv:Parameters><ssv:Parameter name="offset_mm"><ssv:Real value="500" unit="mm"/></ssv:Parameter>'
           '<ssv:Parameter name="u_Integer"><ssv:Integer value="4"/></ssv:Parameter>'
           '</ssv:Parameters></ssv:ParameterSet>')
    ssm = ('<?xml version="1.0" encoding="UTF-8"?><ssm:ParameterMapping '
           'xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping" '
           'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" version="1.0">'
           '<ssm:MappingEntry source="offset_mm" target="u_Real"/></ssm:ParameterMapping>')
    binding = ('<ssd:ParameterBindings><ssd:ParameterBinding source="resources/a.ssv">'
               '<ssd:ParameterMapping source="resources/a.ssm"/></ssd:ParameterBinding></ssd:ParameterBindings>')
    body = ('<ssd:System name="units"><ssd:Elements>'
            + component("a", [("u_Real", "input", "Real", "m"), ("y_Real", "output", "Real", "mm")], binding)
            + component("b", [("u_Real", "input", "Real", "m")])
            + component("c", [("u_Real", "input", "Real", "")])
            + '</ssd:Elements><ssd:Connections>'
            '<ssd:Connection startElement="a" startConnector="y_Real" endElement="b" endConnector="u_Real"/>'
            '<ssd:Connection startElement="a" startConnector="y_Real" endElement="c" endConnector="u_Real">'
            '<ssc:LinearTransformation factor="2" offset="1"/></ssd:Connection>'
            '</ssd:Connections></ssd:System>')
    units = ('<ssd:Units><ssc:Unit name="m"><ssc:BaseUnit m="1"/></ssc:Unit>'
             '<ssc:Unit name="mm"><ssc:BaseUnit m="1" factor="0.001"/></ssc:Unit></ssd:Units>')
    ssp = write_ssp(tmp_path / "units.ssp", fmu2, body, units=units,
                    files={"resources/a.ssv": ssv, "resources/a.ssm": ssm})
    out = tmp_path / "u.mcap"
    run(load_scenario(ssp), out=str(out))
    a, b, c = (trace(out, f"/plants/{n}") for n in "abc")
    # offset_mm = 500 mm, mapped onto a.u_Real (in m): 0.5; u_Integer from the SSV
    assert a[0]["u_Real"] == 0.5 and a[0]["u_Integer"] == 4
    for k in range(1, 11):
        # a.y_Real is in mm by its connector, b.u_Real in m: b sees a.y / 1000; c sees 2 a.y + 1
        assert b[k]["y_Real"] == pytest.approx(a[k - 1]["y_Real"] * 1e-3 + 0.5 * k, rel=1e-15)
        assert c[k]["y_Real"] == pytest.approx(2 * a[k - 1]["y_Real"] + 1 + 0.5 * k, rel=1e-15)


def test_ssp_errors_name_the_ssd_line(fmu2, tmp_path):
    body = ('<ssd:System name="bad"><ssd:Elements>'
            + component("a", [("y_Rael", "output", "Real", "")])
            + component("b", [("u_Real", "input", "Real", "")])
            + '</ssd:Elements><ssd:Connections>\n'
            '<ssd:Connection startElement="a" startConnector="y_Real" endElement="b" endConnector="u_Reall"/>\n'
            '<ssd:Connection startElement="a" startConnector="u_Real" endElement="x" endConnector="u_Real"/>\n'
            '</ssd:Connections></ssd:System>')
    ssp = write_ssp(tmp_path / "bad.ssp", fmu2, body)
    with pytest.raises(ScenarioError) as info:
        load_scenario(ssp)
    text = info.value.message()
    assert "SystemStructure.ssd:7" in text and "has no variable 'y_Rael'" in text and "did you mean 'y_Real'" in text
    assert "SystemStructure.ssd:8" in text and "has no variable 'u_Reall'" in text
    assert "SystemStructure.ssd:9" in text and "no component 'x'" in text


@pytest.mark.parametrize("old, new, fragment", [
    ('<ssv:Real value="0"/>', '<ssv:Real value="abc"/>',
     "parameter 'u_Real' of component 'a': its Real value is 'abc'"),
    ('<ssv:Integer value="0"/>', '<ssv:Integer value="1,5"/>', "its Integer value is '1,5'"),
    ('baseStepSize="0.1"', 'baseStepSize="0,1"', "baseStepSize is '0,1', not a number"),
])
def test_an_ssp_value_that_is_not_a_number_is_named_at_its_line(fmu2, tmp_path, old, new, fragment):
    # values the SSP schemas leave as text (SSV values read by fmpy, the OSP annotation) are checked
    # here: one message at the SSD line, not a ValueError
    ssp = plain_system(fmu2, tmp_path / "plain.ssp")
    with zipfile.ZipFile(ssp) as zf:
        files = {n: zf.read(n) for n in zf.namelist()}
    text = files["SystemStructure.ssd"].decode()
    assert old in text
    files["SystemStructure.ssd"] = text.replace(old, new, 1).encode()
    bad = tmp_path / "bad.ssp"
    with zipfile.ZipFile(bad, "w") as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    with pytest.raises(ScenarioError) as info:
        load_scenario(bad)
    assert fragment in info.value.message() and "SystemStructure.ssd:" in info.value.message()


def test_an_ssp_without_a_step_is_a_clear_error_unless_set(fmu2, tmp_path):
    ssp = tmp_path / "nostep.ssp"
    plain = plain_system(fmu2, tmp_path / "plain.ssp")
    with zipfile.ZipFile(plain) as zf:
        ssd = zf.read("SystemStructure.ssd").decode()
    write_ssp(ssp, fmu2, ssd[ssd.index("<ssd:System "):ssd.index("<ssd:DefaultExperiment")], exp=experiment(step=None))
    with pytest.raises(ScenarioError) as info:
        load_scenario(ssp)
    assert "SSP has no step size" in info.value.message() and "--set run.step=" in info.value.message()
    assert load_scenario(ssp, overrides=["run.step=0.05"]).run.h_ns == 50_000_000


def test_an_invalid_ssd_is_refused_with_the_schema_s_line(fmu2, tmp_path):
    ssp = write_ssp(tmp_path / "invalid.ssp", fmu2, '<ssd:System name="x"><ssd:Nonsense/></ssd:System>')
    with pytest.raises(ScenarioError) as info:
        load_scenario(ssp)
    assert "does not validate against the SSP 1.0 schemas" in info.value.message()
    assert "SystemStructure.ssd:7" in info.value.message() and "Nonsense" in info.value.message()


def test_cosim_run_takes_an_ssp(fmu2, tmp_path):
    ssp = plain_system(fmu2, tmp_path / "plain.ssp")
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(ssp), "--out", str(tmp_path / "r.mcap")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "complete" in proc.stdout


# -- out -----------------------------------------------------------------------------------------


def plants_only_scenario(fmu2, folder: Path) -> Path:
    """A scenario whose plants connect only to each other. a's outputs start at 0 (false): fmpy.ssp
    couples every connector from 0 in its first step, cosim from the outputs after initialisation."""
    path = folder / "plants.yaml"
    path.write_text(f"""
run: {{stop_time: 1.0, step: 0.1}}
plants:
  - {{name: a, fmu: {fmu2}, parameters: {{u_Real: 0.0, u_Integer: 0, u_Boolean: false}}}}
  - {{name: b, fmu: {fmu2}, parameters: {{u_Real: 2.0}}}}
  - {{name: m, fmu: mass1d, parameters: {{M: 2.0, F_ext: 1.0}}}}
connections:
  - {{from: a.y_Real, to: b.u_Real}}
  - {{from: a.y_Integer, to: b.u_Integer}}
  - {{from: a.y_Boolean, to: b.u_Boolean}}
""")
    return path


def test_export_validates_and_round_trips_through_cosim(fmu2, tmp_path):
    from fmpy.ssp.ssd import read_ssd

    scenario = plants_only_scenario(fmu2, tmp_path)
    out = tmp_path / "plants.ssp"
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "export", str(scenario), "--ssp", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    ssd = read_ssd(str(out), validate=True)          # the SSP schemas
    assert [c.name for c in ssd.system.elements] == ["a", "b", "m"]
    run(load_scenario(scenario), out=str(tmp_path / "y.mcap"))
    run(load_scenario(out), out=str(tmp_path / "s.mcap"))
    for topic in ("/plants/a", "/plants/b", "/plants/m"):
        assert trace(tmp_path / "s.mcap", topic) == trace(tmp_path / "y.mcap", topic), topic


def test_export_says_what_it_left_out(fmu2, tmp_path):
    from cosim.ssp_export import export_ssp

    path = plants_only_scenario(fmu2, tmp_path)
    path.write_text(path.read_text() + """  - {from: m.x, to: hold.x}
  - {from: a.y_Real, to: m.F, delay: 0.2}
controllers:
  - {name: hold, type: cosim.ssp:SspTransform, parameters: {factor: [1.0], offset: [0.0], units_in: [m],
                                                            units_out: [m]}}
events:
  - {at: 0.5, set: {b.u_Enumeration: 3}}
""")
    left = export_ssp(load_scenario(path), tmp_path / "left.ssp")
    assert any("controller hold" in x for x in left)
    assert any("a.y_Real -> m.F: its link" in x for x in left)
    assert any("m.x -> hold.x: it touches a controller" in x for x in left)
    assert any("b.u_Enumeration" in x for x in left)
    with zipfile.ZipFile(tmp_path / "left.ssp") as zf:
        ssd = zf.read("SystemStructure.ssd").decode()
    assert 'type="org.cosim.left-out"' in ssd and "controller hold" in ssd


@pytest.mark.slow
def test_exported_ssp_runs_in_libcosim_and_fmpy_ssp_as_in_cosim(fmu2, tmp_path):
    from fmpy import read_model_description
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    from cosim.ssp_export import export_ssp

    scenario = load_scenario(plants_only_scenario(fmu2, tmp_path))
    out = tmp_path / "plants.ssp"
    export_ssp(scenario, out)
    run(scenario, out=str(tmp_path / "c.mcap"))
    ours = {n: trace(tmp_path / "c.mcap", f"/plants/{n}") for n in "abm"}

    # libcosim: the step from the OSP annotation; its last values are cosim's at t = 1
    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_ssp_file(str(out))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    assert execution.simulate_until(target_time=1_000_000_000)
    index = {info.name.decode(): info.index for info in execution.slave_infos()}
    vr = {v.name: v.valueReference for v in read_model_description(str(fmu2)).modelVariables}
    assert observer.last_real_values(index["b"], [vr["y_Real"]])[0] == ours["b"][-1]["y_Real"]
    assert observer.last_integer_values(index["b"], [vr["y_Integer"]])[0] == ours["b"][-1]["y_Integer"]
    assert observer.last_boolean_values(index["b"], [vr["y_Boolean"]])[0] == ours["b"][-1]["y_Boolean"]
    m_vr = {v.name: v.valueReference for v in read_model_description(_fmu(scenario, "m")).modelVariables}
    np.testing.assert_allclose(observer.last_real_values(index["m"], [m_vr["x"]])[0], ours["m"][-1]["x"],
                               rtol=1e-12)

    # fmpy.ssp, given the SSD's parameters (it does not read bindings): row k is cosim's sample k + 1
    ref = fmpy_ssp(out, [("a.u_Real", "Real", "0"), ("a.u_Integer", "Integer", "0"),
                         ("a.u_Boolean", "Boolean", 0.0), ("b.u_Real", "Real", "2"), ("m.M", "Real", "2"),
                         ("m.F_ext", "Real", "1")])
    # (fmpy.ssp sets a Boolean as value != 0.0: the text "false" would be true)
    for k in range(10):
        for comp in "ab":
            for name in ("y_Real", "y_Integer", "y_Boolean"):
                assert ours[comp][k + 1][name] == ref[f"{comp}.{name}"][k], (comp, name, k)
        assert ours["m"][k + 1]["x"] == pytest.approx(ref["m.x"][k], rel=1e-12, abs=1e-15)


def _fmu(scenario, name):
    from cosim.ssp_export import _fmu_file

    return str(_fmu_file(scenario, next(p for p in scenario.plants if p.name == name)))


def test_a_scenario_takes_an_ssp_among_its_plants(fmu2, tmp_path):
    plain_system(fmu2, tmp_path / "plain.ssp")
    path = tmp_path / "with_ssp.yaml"
    path.write_text(f"""run: {{stop_time: 0.5, step: 0.1}}
plants:
  - {{name: c, fmu: {fmu2}}}
  - ssp: plain.ssp
connections:
  - {{from: b.y_Real, to: c.u_Real}}
""")
    scenario = load_scenario(path, overrides=["plants.a.parameters.u_Real=1.0"])
    assert [p.name for p in scenario.plants] == ["c", "a", "b"]
    out = tmp_path / "w.mcap"
    run(scenario, out=str(out))
    a, b, c = (trace(out, f"/plants/{n}") for n in "abc")
    assert a[0]["u_Real"] == 1.0                       # --set reaches an SSP component
    for k in range(1, 6):
        assert b[k]["u_Real"] == a[k]["y_Real"] and c[k]["u_Real"] == b[k]["y_Real"]
    bad = tmp_path / "bad.yaml"
    bad.write_text("run: {stop_time: 0.5, step: 0.1}\nplants:\n  - {ssp: missing.ssp}\n")
    with pytest.raises(ScenarioError, match="missing.ssp does not exist"):
        load_scenario(bad)
