"""SSP (System Structure and Parameterization 1.0) in, over fmpy's SSP reader (out: `cosim.ssp_export`).

Index: `ssp_scenario_source`, `ssp_scenario_text`, `expand_ssp_plants`, `read_ssp`, `SspSystem`,
`SspTransform`.

`ssp_scenario_source("system.ssp")` (what `cosim.scenario.load_scenario` reads an .ssp with) validates the SSD against the SSP schemas and reads it
with `fmpy.ssp.ssd.read_ssd` (parameter sets and mappings included), checks what
cosim needs at the SSD element's line (components that are co-simulation FMUs,
connectors that are variables of the right causality, units and transformations),
and turns it into the text of an equivalent scenario, parsed like any other
(`cosim.scenario.parse_scenario`, `--set` included). Components become plants,
SSV/SSM bindings their parameters, connections connections; a connection with a
`LinearTransformation` or between connectors of different units (converted by the
SSD's `Units`: value in SI = factor * value + offset) goes through one
`SspTransform` controller, y = F u + O per element, in the same step (a zero-delay
buffer copy otherwise). SSP has no step size: an annotation of the
DefaultExperiment gives it (the Open Simulation Platform's
``osp:FixedStepAlgorithm baseStepSize``, which libcosim reads too) or
``--set run.step=...``; with neither, it is an error that says so. In a
scenario, ``plants: - ssp: system.ssp`` puts the SSP's system among the
scenario's own plants (`expand_ssp_plants`), under the scenario's ``run:``.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from .controller import Controller, Param, Port
from .errors import CosimError, ScenarioError, suggest
from .names import INSTANCE_NAME

NS = {
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
OSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
FMU_TYPE = "application/x-fmu-sharedlibrary"
_TRANSFORM = "ssp"       # the SspTransform controller's instance name



class SspTransform(Controller):
    """The SSD's connection transformations: y = F u + O per element (SSP 1.0, 5.3.2).

    Ports ``u`` and ``y`` of ``len(factor)`` elements, units ``units_in`` and
    ``units_out``. F and O fold a connection's ``LinearTransformation`` and the
    unit conversion between its connectors' units (`read_ssp`).
    """

    parameters = (Param("factor", None, "", "F of every element"), Param("offset", None, "", "O of every element"),
                  Param("units_in", None, "", "unit of every u element"),
                  Param("units_out", None, "", "unit of every y element"))

    def reset(self, params, *, dt):
        self.F = np.asarray(params["factor"], dtype=float)
        self.O = np.asarray(params["offset"], dtype=float)
        n = self.F.size
        self.scalar = n == 1
        self.inputs = (Port("u", n, tuple(params["units_in"]) if n > 1 else params["units_in"][0]),)
        self.outputs = (Port("y", n, tuple(params["units_out"]) if n > 1 else params["units_out"][0]),)
        self._y = np.zeros(n)

    def step(self, t, inputs):
        if self.scalar:
            return {"y": float(self.F[0] * inputs["u"] + self.O[0])}
        np.multiply(self.F, inputs["u"], out=self._y)
        self._y += self.O
        return {"y": self._y}


@dataclass(frozen=True)
class SspConnection:
    src: str                 # "component.connector"
    dst: str
    factor: float            # y = factor * u + offset, unit conversion included
    offset: float
    units: tuple[str, str]   # the source's and the destination's unit
    where: str


@dataclass(frozen=True)
class SspSystem:
    """What cosim takes from an SSP: plants, their start values, connections, the experiment."""

    path: str
    name: str
    components: tuple[tuple[str, str, tuple[tuple[str, Any], ...], str], ...]   # (name, fmu path, params, where)
    connections: tuple[SspConnection, ...]
    start_time: float | None
    stop_time: float | None
    step: float | None
    where_experiment: str


def _problem(probs: list, where: str, what: str, fix: str = "") -> None:
    probs.append(CosimError(what, where=where, fix=fix))


def _extract(path: Path) -> Path:
    """The SSP unzipped into a folder of its own, reused while the file is unchanged."""
    from .build import extract_archive
    from .errors import FMUError

    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    root = Path(os.environ.get("COSIM_CACHE") or Path(tempfile.gettempdir()) / "cosim-cache") / "ssp" / digest
    if not (root / "SystemStructure.ssd").is_file():
        root.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=root.parent))
        try:
            extract_archive(path.read_bytes(), tmp, what=str(path), fix="give an .ssp file: a zip holding "
                                                                     "SystemStructure.ssd")
        except FMUError as exc:
            shutil.rmtree(tmp, ignore_errors=True)
            raise ScenarioError([CosimError(exc.what, where=str(path), fix=exc.fix)]) from None
        try:
            os.replace(tmp, root)
        except OSError:          # another process extracted it meanwhile
            shutil.rmtree(tmp, ignore_errors=True)
    return root


def _number(probs: list, where: str, text, what: str, convert=float):
    """`text` (an attribute's value) as a number, or None with a problem at `where` saying so."""
    try:
        return convert(text)
    except (TypeError, ValueError):
        _problem(probs, where, f"{what} is {text!r}, not {'an integer' if convert is int else 'a number'}",
                 "give a number (an xs:double; an integer for a base unit's exponent)")
        return None


def _units(root, probs: list, at) -> dict[str, tuple[tuple[int, ...], float, float]]:
    """The SSD's Units: name -> (base-unit exponents, factor, offset); a value that is not a number is
    a problem at its Unit's line."""
    out = {}
    for u in root.findall("ssd:Units/ssc:Unit", NS):
        b = u.find("ssc:BaseUnit", NS)
        attrs = b.attrib if b is not None else {}
        what = f"unit {u.get('name')!r}: BaseUnit"
        exps = tuple(_number(probs, at(u), attrs.get(k, 0), f"{what} {k}", int)
                     for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"))
        factor = _number(probs, at(u), attrs.get("factor", 1.0), f"{what} factor")
        offset = _number(probs, at(u), attrs.get("offset", 0.0), f"{what} offset")
        if None not in exps and factor is not None and offset is not None:
            out[u.get("name")] = (exps, factor, offset)
    return out


def _parse_value(text: str | None, type_: str) -> Any:
    if type_ == "Real":
        return float(text)
    if type_ in ("Integer", "Enumeration"):
        return int(text)
    if type_ == "Boolean":
        return text in ("true", "1")
    return text if text is not None else ""


def read_ssp(path: str | os.PathLike) -> SspSystem:
    """Read and check an SSP; ScenarioError listing every problem, each at its SSD line."""
    from lxml import etree

    from fmpy.ssp.ssd import read_ssd

    from .fmu import read_info

    path = Path(path)
    where0 = f"{path}: SystemStructure.ssd"
    if not path.is_file():
        raise ScenarioError([CosimError(f"SSP file {path} does not exist", where=str(path), fix="check the path")])
    if not zipfile.is_zipfile(path):
        raise ScenarioError([CosimError(f"{path} is not an SSP (not a zip archive)", where=str(path),
                                        fix="give a .ssp file: a zip holding SystemStructure.ssd")])
    try:
        ssd = read_ssd(str(path), validate=True)        # the SSP schemas fmpy ships; SSV and SSM files too
    except Exception as exc:
        import re

        text = str(exc).replace("Failed to validate SystemStructure.ssd:\n", "")
        line = re.search(r"\(line (\d+), column", text)
        raise ScenarioError([CosimError(f"the SSD does not validate against the SSP 1.0 schemas: {text}",
                                        where=where0 + (f":{line.group(1)}" if line else ""),
                                        fix="fix the elements the schema names (line, column)")])
    root_dir = _extract(path)
    root = etree.parse(str(root_dir / "SystemStructure.ssd")).getroot()
    system_el = root.find("ssd:System", NS)

    def at(el) -> str:
        return f"{path}: SystemStructure.ssd:{el.sourceline}"

    probs: list[CosimError] = []
    units = _units(root, probs, at)
    system = ssd.system
    for el in system_el.findall("ssd:Elements/ssd:System", NS):
        _problem(probs, at(el), f"nested system {el.get('name')!r}: cosim reads one level of components",
                 "flatten the system: its components into the top-level system")
    for el in system_el.findall("ssd:Elements/ssd:SignalDictionaryReference", NS):
        _problem(probs, at(el), "signal dictionaries are not supported", "connect the components directly")

    # components: co-simulation FMUs, their variables and parameters
    comps, infos, comp_where, cunits = [], {}, {}, {}
    for comp, el in zip([e for e in system.elements if type(e).__name__ == "Component"],
                        system_el.findall("ssd:Elements/ssd:Component", NS)):
        w = at(el)
        comp_where[comp.name] = w
        if not INSTANCE_NAME.fullmatch(comp.name or ""):
            _problem(probs, w, f"component name {comp.name!r} is not a cosim instance name",
                     "use letters, digits and _ (not starting with a digit)")
            continue
        if (comp.type or FMU_TYPE) != FMU_TYPE:
            _problem(probs, w, f"component {comp.name!r} is of type {comp.type}, not an FMU",
                     "cosim runs FMU components (application/x-fmu-sharedlibrary) only")
            continue
        fmu = root_dir / (comp.source or "")
        if not comp.source or not fmu.is_file():
            _problem(probs, w, f"component {comp.name!r}: its source {comp.source!r} is not in the SSP",
                     "put the FMU in the archive (resources/<name>.fmu) and name it in source=")
            continue
        try:
            from . import build

            info = read_info(build.extract_fmu(fmu), source=str(fmu))
        except CosimError as exc:
            _problem(probs, w, f"component {comp.name!r}: {exc.what}", exc.fix)
            continue
        infos[comp.name] = info
        params: dict[str, Any] = {}
        cunits[comp.name] = {c.get("name"): _connector_unit(system_el, comp.name, c.get("name"))
                             for c in el.findall("ssd:Connectors/ssd:Connector", NS)}
        for binding, bel in zip(comp.parameterBindings, el.findall("ssd:ParameterBindings/ssd:ParameterBinding",
                                                                   NS)):
            _bind(probs, at(bel), info, comp.name, binding, params, units, prefix=binding.prefix or "",
                  connector_units=cunits[comp.name])
        for conn, cel in zip(comp.connectors, el.findall("ssd:Connectors/ssd:Connector", NS)):
            var = info.variable(conn.name)
            if var is None:
                names = [v.name for v in info.variables]
                _problem(probs, at(cel), f"component {comp.name!r} ({Path(comp.source).name}) has no variable "
                         f"{conn.name!r}", suggest(conn.name, names))
            elif conn.kind in ("input", "output", "parameter") and var.causality != conn.kind:
                _problem(probs, at(cel), f"connector {comp.name}.{conn.name} is declared {conn.kind}, the FMU's "
                         f"variable is {var.causality}", f"declare it kind=\"{var.causality}\"")
        comps.append([comp.name, str(fmu), params, w])
    # system-level parameter bindings name "component.variable"
    for binding, bel in zip(system.parameterBindings, system_el.findall("ssd:ParameterBindings/ssd:ParameterBinding",
                                                                        NS)):
        for comp in comps:
            _bind(probs, at(bel), infos[comp[0]], comp[0], binding, comp[2], units,
                  prefix=(binding.prefix or "") + comp[0] + ".", connector_units=cunits[comp[0]], only_prefixed=True)

    # connections
    conns = []
    for c, el in zip(system.connections, system_el.findall("ssd:Connections/ssd:Connection", NS)):
        w = at(el)
        if c.startElement is None or c.endElement is None:
            _problem(probs, w, "a connection to the system's own connector: cosim has no system inputs or outputs",
                     "connect a component's output to a component's input")
            continue
        ends = []
        for elem, name, causality in ((c.startElement, c.startConnector, "output"),
                                      (c.endElement, c.endConnector, "input")):
            info = infos.get(elem)
            if info is None:
                if elem not in comp_where:
                    _problem(probs, w, f"no component {elem!r}", suggest(elem, list(comp_where)))
                ends.append(None)
                continue
            var = info.variable(name)
            if var is None or var.causality != causality:
                what = (f"{elem}.{name} is {var.causality if var else 'not a variable'}; a connection goes from an "
                        f"output to an input") if var is not None else f"component {elem!r} has no variable {name!r}"
                _problem(probs, w, what, suggest(name, [v.name for v in info.variables if v.causality == causality]))
                ends.append(None)
                continue
            ends.append((var, _connector_unit(system_el, elem, name) or var.unit))
        if None in ends:
            continue
        (src, su), (dst, du) = ends
        # read from the element: fmpy 0.3's reader looks for ssd:LinearTransformation, the schema's is ssc:
        lt = el.find("ssc:LinearTransformation", NS)
        factor, offset = ((_number(probs, w, lt.get("factor", 1.0), "LinearTransformation factor"),
                           _number(probs, w, lt.get("offset", 0.0), "LinearTransformation offset"))
                          if lt is not None else (1.0, 0.0))
        if factor is None or offset is None:
            continue
        if el.find("ssc:BooleanMappingTransformation", NS) is not None or \
                el.find("ssc:IntegerMappingTransformation", NS) is not None or \
                el.find("ssc:EnumerationMappingTransformation", NS) is not None:
            _problem(probs, w, "mapping transformations are not supported", "map the values inside the FMU")
            continue
        if su != du and su and du and el.get("suppressUnitConversion") != "true":
            conv = _conversion(su, du, units)
            if isinstance(conv, str):
                _problem(probs, w, conv, "define both units in the SSD's <ssd:Units>, with the same base unit")
                continue
            fa, oa = conv
            factor, offset = factor * fa, offset * fa + oa
        if (factor, offset) != (1.0, 0.0) and src.type not in ("Real", "Float64", "Float32"):
            _problem(probs, w, f"a transformation of {c.startElement}.{c.startConnector} ({src.type}): cosim "
                     "transforms float signals only", "transform inside the FMU")
            continue
        conns.append(SspConnection(f"{c.startElement}.{c.startConnector}", f"{c.endElement}.{c.endConnector}",
                                   factor, offset, (src.unit, dst.unit), w))

    # the default experiment and the step
    exp = root.find("ssd:DefaultExperiment", NS)
    start = stop = step = None
    w_exp = at(exp) if exp is not None else where0
    if exp is not None:
        start = _number(probs, w_exp, exp.get("startTime"), "startTime") if exp.get("startTime") is not None else None
        stop = _number(probs, w_exp, exp.get("stopTime"), "stopTime") if exp.get("stopTime") is not None else None
        for alg in exp.iter(f"{{{OSP_NS}}}FixedStepAlgorithm"):
            step = _number(probs, at(alg), alg.get("baseStepSize"), "osp:FixedStepAlgorithm baseStepSize")
    if start not in (None, 0.0):
        _problem(probs, w_exp, f"the default experiment starts at {start:g} s; cosim runs from t = 0",
                 "set startTime=\"0\"")
    if probs:
        raise ScenarioError(probs)
    return SspSystem(str(path), ssd.name or path.stem,
                     tuple((n, f, tuple(p.items()), w) for n, f, p, w in comps), tuple(conns), start, stop, step,
                     w_exp)


def _connector_unit(system_el, elem: str, name: str) -> str:
    el = system_el.find(f"ssd:Elements/ssd:Component[@name='{elem}']/ssd:Connectors/ssd:Connector[@name='{name}']",
                        NS)
    real = el.find("ssc:Real", NS) if el is not None else None
    return (real.get("unit") or "") if real is not None else ""


def _conversion(a: str, b: str, units: dict) -> tuple[float, float] | str:
    """(F, O) taking a value in unit a to unit b, or why not."""
    if a not in units or b not in units:
        missing = [u for u in (a, b) if u not in units]
        return f"unit {missing[0]!r} is not defined in the SSD's Units, so {a} -> {b} cannot be converted"
    (ea, fa, oa), (eb, fb, ob) = units[a], units[b]
    if ea != eb:
        return f"units {a} and {b} have different base units: no conversion between them"
    return fa / fb, (oa - ob) / fb


def _bind(probs, where: str, info, comp: str, binding, params: dict, units: dict, *, prefix: str,
          connector_units: dict[str, str], only_prefixed: bool = False) -> None:
    """Apply one ParameterBinding's SSV values (through its SSM mapping) to a component's parameters.

    A Real value with a unit is converted to the unit of the variable's connector, or else of the
    variable itself.
    """
    mapping = {}
    for pm in binding.parameterMapping:
        for entry in pm.mappingEntries:
            mapping[entry.source] = (entry.target, entry.transformation)
    for pset in binding.parameterValues:
        for p in pset.parameters:
            name = p.name
            if name.startswith(prefix):
                name = name[len(prefix):]
            elif only_prefixed:
                continue
            value = _number(probs, where, p.value, f"parameter {p.name!r} of component {comp!r}: its {p.type} value",
                            lambda text: _parse_value(text, p.type))
            if value is None and p.type in ("Real", "Integer", "Enumeration"):
                continue
            if name in mapping:
                name, t = mapping[name]
                if t is not None and p.type == "Real":
                    factor = _number(probs, where, t.factor, f"parameter {p.name!r}: its mapping's factor")
                    offset = _number(probs, where, t.offset, f"parameter {p.name!r}: its mapping's offset")
                    if factor is None or offset is None:
                        continue
                    value = factor * value + offset
            var = info.variable(name)
            if var is None:
                _problem(probs, where, f"parameter {p.name!r} of component {comp!r}: the FMU has no variable "
                         f"{name!r}", suggest(name, [v.name for v in info.variables]))
                continue
            unit = connector_units.get(name) or var.unit
            if p.type == "Real" and p.unit and unit and p.unit != unit:
                conv = _conversion(p.unit, unit, units)
                if isinstance(conv, str):
                    _problem(probs, where, f"parameter {p.name!r}: {conv}", "give it in the variable's unit")
                    continue
                value = conv[0] * value + conv[1]
            params[name] = value


def _scenario_parts(system: SspSystem, transform: str) -> tuple[list, list, list]:
    """The SSP's plants, controllers (the `SspTransform` named `transform`, if any) and connections,
    as scenario items."""
    plants = [{"name": n, "fmu": f, **({"parameters": dict(p)} if p else {})} for n, f, p, _ in system.components]
    direct = [c for c in system.connections if (c.factor, c.offset) == (1.0, 0.0)]
    transformed = [c for c in system.connections if (c.factor, c.offset) != (1.0, 0.0)]
    conns = [{"from": c.src, "to": c.dst} for c in direct]
    ctrls = []
    if transformed:
        n = len(transformed)
        ctrls = [{"name": transform, "type": "cosim.ssp:SspTransform", "parameters": {
            "factor": [c.factor for c in transformed], "offset": [c.offset for c in transformed],
            "units_in": [c.units[0] for c in transformed], "units_out": [c.units[1] for c in transformed]}}]
        for i, c in enumerate(transformed):
            el = f"[{i + 1}]" if n > 1 else ""
            conns += [{"from": c.src, "to": f"{transform}.u{el}"}, {"from": f"{transform}.y{el}", "to": c.dst}]
    return plants, ctrls, conns


def ssp_scenario_text(system: SspSystem) -> str:
    """The scenario (YAML) equivalent to an SSP: its plants, parameters, connections and experiment."""
    import yaml

    run: dict[str, Any] = {}
    if system.stop_time is not None:
        run["stop_time"] = system.stop_time
    if system.step is not None:
        run["step"] = system.step
    plants, ctrls, conns = _scenario_parts(system, _TRANSFORM)
    doc: dict[str, Any] = {"run": run, "plants": plants}
    if ctrls:
        doc["controllers"] = ctrls
    if conns:
        doc["connections"] = conns
    return f"# from {system.path} (cosim.ssp)\n" + yaml.safe_dump(doc, sort_keys=False)


def expand_ssp_plants(data: Any, lines: dict, *, file: str, base_dir: str) -> list[CosimError]:
    """Replace every ``plants: - ssp: system.ssp`` item of a scenario by the SSP's system, in place.

    The item becomes the SSP's components (plants, with their SSV/SSM parameters),
    its connections are appended to ``connections:`` and its transformations make a
    controller ``ssp<i>`` (i: the item's index); all of them are located at the
    item's line. The SSP's DefaultExperiment is not used: the scenario's ``run:``
    holds. Returns the SSP's problems (`read_ssp`), each at its SSD line.
    """
    plants = data.get("plants") if isinstance(data, dict) else None
    if not isinstance(plants, list) or not any(isinstance(p, dict) and "ssp" in p for p in plants):
        return []
    problems: list[CosimError] = []
    new_plants: list = []
    new_lines = {k: v for k, v in lines.items() if not (len(k) >= 2 and k[0] == "plants" and isinstance(k[1], int))}
    added: dict[str, list] = {"controllers": [], "connections": []}
    for i, item in enumerate(plants):
        if not (isinstance(item, dict) and "ssp" in item):
            for k, v in lines.items():
                if k[:2] == ("plants", i):
                    new_lines[("plants", len(new_plants)) + k[2:]] = v
            new_plants.append(item)
            continue
        line = lines.get(("plants", i), lines.get(("plants",), 1))
        where = f"{file}:{line}: plants[{i}].ssp"
        if set(item) != {"ssp"}:
            others = ", ".join(sorted(set(item) - {"ssp"}))
            problems.append(CosimError(f"an ssp: item takes no other keys (got {others})", where=where,
                                       fix="give the components' parameters in the SSP, or with --set"))
        try:
            system = read_ssp(Path(base_dir) / str(item["ssp"]))
        except ScenarioError as exc:
            problems += exc.problems
            continue
        items, ctrls, conns = _scenario_parts(system, f"ssp{i}")
        for plant in items:
            new_lines[("plants", len(new_plants))] = line
            new_plants.append(plant)
        added["controllers"] += ctrls
        added["connections"] += conns
    data["plants"] = new_plants
    for key, items in added.items():
        if not items:
            continue
        if not isinstance(data.get(key), list):
            data[key] = []
        for item in items:
            new_lines[(key, len(data[key]))] = line
            data[key].append(item)
    lines.clear()
    lines.update(new_lines)
    return problems


def ssp_scenario_source(path: str | os.PathLike, *, overrides: Iterable[str] = ()) -> str:
    """The scenario text of an SSP file (`read_ssp`, `ssp_scenario_text`), checked for what the
    `--set` overrides (their paths) must give: `cosim.scenario.load_scenario` parses it with them."""
    system = read_ssp(path)
    overrides = tuple(overrides)
    given = {o.split("=", 1)[0].strip() for o in overrides}
    missing = []
    if system.step is None and "run.step" not in given:
        missing.append(("step", "SSP has no step size, and this SSP's DefaultExperiment has no annotation "
                        "giving one", "give --set run.step=0.001 (s), or annotate the DefaultExperiment with "
                        f'<ssc:Annotation type="com.opensimulationplatform"><osp:Algorithm xmlns:osp="{OSP_NS}">'
                        '<osp:FixedStepAlgorithm baseStepSize="0.001"/></osp:Algorithm></ssc:Annotation>'))
    if system.stop_time is None and "run.stop_time" not in given:
        missing.append(("stop", "the SSP's DefaultExperiment has no stopTime",
                        "give --set run.stop_time=10 (s), or stopTime= in <ssd:DefaultExperiment>"))
    if missing:
        raise ScenarioError([CosimError(what, where=system.where_experiment, fix=fix) for _, what, fix in missing])
    if any(n == _TRANSFORM for n, *_ in system.components) and any(
            (c.factor, c.offset) != (1.0, 0.0) for c in system.connections):
        raise ScenarioError([CosimError(f"a component is named {_TRANSFORM!r}, the name of cosim's transformation "
                                        "controller", where=system.path, fix="rename the component")])
    return ssp_scenario_text(system)
