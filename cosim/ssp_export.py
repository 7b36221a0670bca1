"""SSP out: a scenario's plant system written as an SSP file (`export_ssp`; in: `cosim.ssp`).

`export_ssp(scenario, "out.ssp")` writes the scenario's plants (their FMU
files under ``resources/``; a connector for every output and for every input a
connection feeds, since SSP tools set every input connector they see), their
parameters (an inline parameter set per component) and the zero-delay
connections between plants, with the step as the Open Simulation Platform's
``osp:FixedStepAlgorithm baseStepSize`` annotation (which `cosim.ssp` reads back);
what SSP cannot say (controllers, links, events, the connections that touch a
controller) is listed in a ``org.cosim.left-out``
annotation. The file validates against the schemas, runs in libcosim
(`libcosimpy.CosimExecution.from_ssp_file`) and, for FMI 2.0 plants, in
`fmpy.ssp.simulation.simulate_ssp`.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import Any

from .ssp import FMU_TYPE, NS, OSP_NS

#: base-unit exponents of the SI units the project's FMUs use, for an exported SSD's Units
SI_BASE = {"m": {"m": 1}, "s": {"s": 1}, "kg": {"kg": 1}, "rad": {"rad": 1}, "m/s": {"m": 1, "s": -1},
           "m/s2": {"m": 1, "s": -2}, "rad/s": {"rad": 1, "s": -1}, "rad/s2": {"rad": 1, "s": -2},
           "N": {"kg": 1, "m": 1, "s": -2}, "N.m": {"kg": 1, "m": 2, "s": -2}, "Pa": {"kg": 1, "m": -1, "s": -2},
           "N/m": {"kg": 1, "s": -2}, "N.s/m": {"kg": 1, "s": -1}, "m3/s": {"m": 3, "s": -1},
           "kg.m2": {"kg": 1, "m": 2}, "A": {"A": 1}, "V": {"kg": 1, "m": 2, "s": -3, "A": -1}}

def _fmu_file(scenario, plant) -> Path:
    """The .fmu file of a plant: its path, or the project FMU built from fmus/."""
    from . import build

    path = Path(scenario.file).resolve().parent / plant.fmu
    if plant.fmu.endswith(".fmu") or path.is_file():
        return path
    return Path(build.build_fmu(plant.fmu, options=dict(plant.build) if plant.build else None).fmu_path)


def _ssv_value(value: Any, var) -> tuple[str, dict[str, str]]:
    """The ssv element name and attributes of a parameter value for variable `var`."""
    t = var.type
    if t in ("Real", "Float64", "Float32"):
        return "Real", {"value": repr(float(value)), **({"unit": var.unit} if var.unit else {})}
    if t == "Boolean":
        return "Boolean", {"value": "true" if value else "false"}
    if t == "String":
        return "String", {"value": str(value)}
    if t == "Enumeration":
        return "Enumeration", {"value": str(int(value))}
    return "Integer", {"value": str(int(value))}


def export_ssp(scenario, out: str | os.PathLike, *, system=None) -> list[str]:
    """Write the scenario's plant system as an SSP; return what SSP could not hold (also in its annotation).

    Parameters
    ----------
    scenario : Scenario
        A validated scenario.
    out : path
        The .ssp file to write.
    system : cosim.wiring.System, optional
        Its resolved FMUs and controllers (`cosim.wiring.resolve_system`).
    """
    from lxml import etree

    from fmpy.ssp.ssd import validate_tree

    from .wiring import resolve_system

    system = system or resolve_system(scenario)
    plants = {p.name: p for p in scenario.plants}
    left: list[str] = []
    for c in scenario.controllers:
        left.append(f"controller {c.name} ({c.type}): a Python controller, not an FMU")
    for ev in scenario.events:
        left.append(f"event at step {ev.step}: {ev.target} = {ev.value:g}")
    conns = []
    for c in scenario.connections:
        if c.src.instance in plants and c.dst.instance in plants and c.link is None:
            conns.append(c)
        elif c.src.instance in plants and c.dst.instance in plants:
            left.append(f"connection {c.src} -> {c.dst}: its link (delay, jitter, loss) is not SSP's")
        else:
            left.append(f"connection {c.src} -> {c.dst}: it touches a controller")

    q = {k: (lambda tag, k=k: f"{{{NS[k]}}}{tag}") for k in NS}
    nsmap = {"ssc": NS["ssc"], "ssd": NS["ssd"], "ssv": NS["ssv"], "osp": OSP_NS}
    root = etree.Element(q["ssd"]("SystemStructureDescription"), nsmap=nsmap, version="1.0",
                         name=Path(out).stem, generationTool="cosim")
    sys_el = etree.SubElement(root, q["ssd"]("System"), name=Path(scenario.file).stem or "system")
    elements = etree.SubElement(sys_el, q["ssd"]("Elements"))
    files = {}
    for p in scenario.plants:
        info = system.plants[p.name]
        src = _fmu_file(scenario, p)
        files[p.name] = src
        comp = etree.SubElement(elements, q["ssd"]("Component"), name=p.name, type=FMU_TYPE,
                                source=f"resources/{p.name}.fmu")
        connectors = etree.SubElement(comp, q["ssd"]("Connectors"))
        fed = {c.dst.port for c in conns if c.dst.instance == p.name}
        for v in info.variables:   # every output, and the inputs a connection feeds (an SSP tool sets the others)
            if v.type not in ("Real", "Float64", "Integer", "Boolean", "Enumeration") or not (
                    v.causality == "output" or (v.causality == "input" and v.name.split("[", 1)[0] in fed)):
                continue
            el = etree.SubElement(connectors, q["ssd"]("Connector"), name=v.name, kind=v.causality)
            kind = {"Float64": "Real", "Enumeration": "Integer"}.get(v.type, v.type)
            etree.SubElement(el, q["ssc"](kind), **({"unit": v.unit} if kind == "Real" and v.unit else {}))
        start_values = {}
        for name, value in p.parameters:
            group = info.port(name)
            if isinstance(value, tuple) and len(group) > 1:
                start_values.update({v.name: x for v, x in zip(group, value)})
            else:
                start_values[name] = value
        if start_values:
            pbs = etree.SubElement(comp, q["ssd"]("ParameterBindings"))
            pb = etree.SubElement(pbs, q["ssd"]("ParameterBinding"))
            pv = etree.SubElement(pb, q["ssd"]("ParameterValues"))
            ps = etree.SubElement(pv, q["ssv"]("ParameterSet"), version="1.0", name=f"{p.name}_parameters")
            params = etree.SubElement(ps, q["ssv"]("Parameters"))
            for name, value in start_values.items():
                var = info.variable(name)
                tag, attrs = _ssv_value(value, var)
                pe = etree.SubElement(params, q["ssv"]("Parameter"), name=name)
                etree.SubElement(pe, q["ssv"](tag), **attrs)
    if conns:
        ce = etree.SubElement(sys_el, q["ssd"]("Connections"))
        for c in conns:
            etree.SubElement(ce, q["ssd"]("Connection"), startElement=c.src.instance, startConnector=c.src.port
                             + (f"[{c.src.element}]" if c.src.element else ""), endElement=c.dst.instance,
                             endConnector=c.dst.port + (f"[{c.dst.element}]" if c.dst.element else ""))
    units = sorted({v.unit for p in scenario.plants for v in system.plants[p.name].variables if v.unit})
    if units:
        ue = etree.SubElement(root, q["ssd"]("Units"))
        for u in units:
            etree.SubElement(etree.SubElement(ue, q["ssc"]("Unit"), name=u), q["ssc"]("BaseUnit"),
                             **{k: str(e) for k, e in SI_BASE.get(u, {}).items()})
    exp = etree.SubElement(root, q["ssd"]("DefaultExperiment"), startTime="0",
                           stopTime=repr(scenario.run.stop_ns * 1e-9))
    anns = etree.SubElement(exp, q["ssd"]("Annotations"))
    ann = etree.SubElement(anns, q["ssc"]("Annotation"), type="com.opensimulationplatform")
    etree.SubElement(etree.SubElement(ann, f"{{{OSP_NS}}}Algorithm"), f"{{{OSP_NS}}}FixedStepAlgorithm",
                     baseStepSize=repr(scenario.run.h_ns * 1e-9))
    if left:
        sys_anns = etree.SubElement(root, q["ssd"]("Annotations"))
        a = etree.SubElement(sys_anns, q["ssc"]("Annotation"), type="org.cosim.left-out")
        lo = etree.SubElement(a, "{https://cosim.invalid/ssp}LeftOut")
        for text in left:
            etree.SubElement(lo, "{https://cosim.invalid/ssp}Item").text = text
    validate_tree(root, "SystemStructureDescription.xsd")
    data = etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    out = Path(out)
    tmp = out.with_name(out.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", data)
        for name, src in files.items():
            zf.write(src, f"resources/{name}.fmu")
    os.replace(tmp, out)
    return left
