"""Wiring: a Scenario checked against its FMUs and controllers, as index tables.

Index: `System`, `Wiring`, `PlantWiring`, `ControllerWiring`, `LinkWiring`,
`Channel`, `resolve_system`, `build_wiring`.

Every signal of a run lives in one float64 vector Y (the run state's). Each
plant output, controller output, link output and each unconnected plant input
(a constant an event may change) has a slot in Y. A plant's inputs are
gathered from Y by an index array, so a zero-delay connection is a plain
buffer copy; a connection with a link reads the link's output slot. Everything
here is built and checked once before step 0, then frozen (like a Drake
diagram): existence of every instance and port (closest name offered),
direction (into an input, out of an output), size, unit, type, double wiring
and zero-delay cycles between controllers.

Plant variables of every numeric FMI type are ports (issue 15): fmi2Real and
Float64 by the C stepper's fast path, the others (Float32, the integers,
Boolean, Enumeration) as `PlantWiring.typed` groups it converts in the same
call. In Y they are float64, exact for integers up to +-2^53 (a 64-bit output
beyond that stops the run). The type rules of a connection (`_type_problem`):
anything goes into a float input; an integer input takes an integer or
boolean output, a float only with ``convert: round`` (half away from zero); a
boolean input takes only a boolean output; a link carrying an integer or
boolean may delay, jitter and lose samples (a delivered value is a sent one)
but not add noise. String and Binary variables take start values and, as
outputs, are recorded (`TextChannel`), but are no ports.
"""

from __future__ import annotations

import difflib
import graphlib
import inspect
import numbers
import re
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from .controller import Controller, ParameterError, Port, exception_text, resolve_controller, user_frame
from .errors import CacheError, CosimError, ScenarioError, cut, suggest
from .fmu import FLOAT64_TYPES, FMUInfo, Variable, kind_of, locate, parse_start, value_problem
from .links import LinkSpec, link_seed, record_fields
from .native import crash_marked
from .profile import phase
from .scenario import MEMORY_BUDGET_BYTES, Endpoint, Scenario, link_buffer_bytes

#: the units of a link channel's record fields (`cosim.links.record_fields`)
_RECORD_UNITS = {"delay_ns": "ns", "sent_step": "", "dropped": "", "n_dropped": "", "n_sent": ""}


@dataclass(frozen=True)
class System:
    """The instances a scenario names: FMU descriptions and reset controllers."""

    plants: dict[str, FMUInfo]
    controllers: dict[str, Controller]


def resolve_system(scenario: Scenario) -> System:
    """Build or locate every FMU and reset every controller; ScenarioError if any fails.

    A controller whose `reset` raises, or leaves `inputs`/`outputs` that are not
    tuples of `Port` with distinct names, is reported with the scenario's
    location and the file:line in the controller's code; the first such
    exception is the ScenarioError's cause (``cosim --debug`` shows its traceback).
    """
    problems: list[CosimError] = []
    cause: BaseException | None = None
    with phase("FMUs (build or cache)"):
        plants = _locate_plants(scenario, problems)
    controllers: dict[str, Controller] = {}
    for ci, c in enumerate(scenario.controllers):
        with phase(f"controller {c.name} (import, reset)"):
            try:
                cls = resolve_controller(c.type)
            except ValueError as exc:
                problems.append(CosimError(str(exc), where=scenario.where("controllers", ci, "type"),
                                           fix=getattr(exc, "fix",
                                                       "see docs/controllers.md for the registered types")))
                cause = cause or exc.__cause__
                continue
            listing = _parameter_listing(cls, c.type)
            params, problem = _merged_parameters(scenario, ci, cls)
            if problem:
                problems.append(problem)
                continue
            # a fatal signal in the user's code names the controller; outside the try, so that a failure to
            # set the mark (the step helper's build) is not reported as the reset's
            with crash_marked(c.name, "reset", controller=True):
                try:
                    ctrl = cls()
                    _reset(ctrl, params, dt=c.period * scenario.h)
                except Exception as exc:   # the user's reset(): name it, its line, and the parameters that may be why
                    cause = cause or exc
                    try:
                        source = inspect.getsourcefile(cls) or ""
                    except TypeError:
                        source = ""
                    problems.append(CosimError(f"controller {c.name!r} ({c.type}): reset() raised "
                                               f"{user_frame(exc, prefer=source)}{exception_text(exc)}",
                                               where=scenario.where("controllers", ci, "parameters"),
                                               fix=_reset_fix(cls, c.params(), listing, exc)))
                    continue
            bad = _port_problem(ctrl) or _unused_ports(scenario, c.name, ctrl)
            if bad:
                problems.append(CosimError(f"controller {c.name!r} ({c.type}): {bad}",
                                           where=scenario.where("controllers", ci, "type"),
                                           fix="in reset(), set self.inputs = (Port(name, size, unit), ...) and "
                                               "self.outputs = (...) (docs/controllers.md, Writing your own)"))
                continue
            controllers[c.name] = ctrl
    if problems:
        raise ScenarioError(problems) from cause
    return System(plants, controllers)


def _parameter_listing(cls: type[Controller], type_name: str) -> str:
    return f"parameters of {type_name}: " + ", ".join(f"{q.name} [{q.unit or '-'}]" for q in cls.parameters)


def _merged_parameters(scenario: Scenario, ci: int, cls: type[Controller]) -> tuple[dict | None, CosimError | None]:
    """Controller `ci`'s parameters merged with its class's defaults, or the problem (unknown, missing,
    of the wrong kind, out of range) at the parameter's line."""
    c = scenario.controllers[ci]
    try:
        return cls.merged_params(c.params()), None
    except (KeyError, ValueError) as exc:
        msg = exc.args[0] if exc.args else str(exc)
        named = re.match(r"(?:unknown parameter\(s\)|parameter) (\w+)", msg)
        path = ("controllers", ci, "parameters") + ((named.group(1),) if named else ())
        return None, CosimError(f"controller {c.name!r} ({c.type}): {msg}", where=scenario.where(*path),
                                fix=getattr(exc, "fix", _parameter_listing(cls, c.type)))


def check_controller_parameters(scenario: Scenario) -> None:
    """Check every controller's parameters against its class (`Controller.merged_params`) without
    calling `reset`: what `resolve_system` checks first, cheap enough for each point of a sweep.
    ScenarioError with every problem; a type that cannot be resolved is left to `resolve_system`."""
    problems = []
    for ci, c in enumerate(scenario.controllers):
        try:
            cls = resolve_controller(c.type)
        except ValueError:
            continue
        problem = _merged_parameters(scenario, ci, cls)[1]
        if problem:
            problems.append(problem)
    if problems:
        raise ScenarioError(problems)


def _locate_plants(scenario: Scenario, problems: list[CosimError],
                   located: dict[tuple, FMUInfo] | None = None) -> dict[str, FMUInfo]:
    """Each plant's FMU, built or from the cache (`cosim.fmu.locate`), by plant name; one that
    fails is a problem at its ``fmu:`` line (a CacheError, nobody's plant, is raised).
    `located`, kept by the caller, holds what was located by (fmu, folder, build options)."""
    plants: dict[str, FMUInfo] = {}
    for pi, p in enumerate(scenario.plants):
        key = (p.fmu, scenario.base_dir, p.build)
        try:
            info = located[key] if located is not None and key in located else \
                locate(p.fmu, base_dir=scenario.base_dir, options=dict(p.build))
        except CacheError:      # not this plant's: one message for the run
            raise
        except CosimError as exc:
            problems.append(CosimError(exc.what, where=scenario.where("plants", pi, "fmu"), fix=exc.fix))
            continue
        if located is not None:
            located[key] = info
        plants[p.name] = info
    return plants


def check_plant_parameters(scenario: Scenario, *, located: dict[tuple, FMUInfo] | None = None) -> None:
    """Check every plant's parameters against its FMU's variables (`cosim.fmu.value_problem`:
    the name, the type, the declared min/max) without instantiating anything: what
    `build_wiring` checks of them, cheap enough for each point of a sweep, which passes one
    `located` dict for all its points so that each FMU is located once (`_locate_plants`).
    ScenarioError with every problem."""
    problems: list[CosimError] = []
    plants = _locate_plants(scenario, problems, located)
    b = _Builder(scenario, System(plants=plants, controllers={}))
    for pi, p in enumerate(scenario.plants):
        if p.name in plants:
            _start_values(b, plants[p.name], p, scenario.where, pi)
    if problems or b.problems:
        raise ScenarioError(problems + b.problems)


def _reset(ctrl: Controller, params: dict[str, Any], *, dt: float) -> None:
    """`ctrl.reset(params, dt=dt)`, with the warnings it raised shown only if it accepted them.

    Huge parameters overflow numpy's and scipy's arithmetic on the way to a refusal (a norm
    of a 1e165 vector, a matrix exponential), and each overflow warned on stderr before the
    one message that names the field ("RuntimeWarning: overflow encountered in dot"). A reset
    that raises has said what is wrong: its warnings are dropped. One that returns gets them
    back as they were, for the user's own warnings filters to judge.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ctrl.reset(params, dt=dt)
    for w in caught:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)


def _reset_fix(cls: type[Controller], given: dict[str, Any], listing: str, exc: Exception) -> str:
    """The fix line of a failed reset: the controller's own (a `ParameterError`'s), a wrong signature,
    or a list given where the default is one number."""
    if isinstance(exc, ParameterError):
        return exc.fix
    if isinstance(exc, TypeError) and not user_frame(exc):   # the call itself failed: the signature
        return "define it as def reset(self, params, *, dt): (dt is keyword-only)"
    # a parameter the controller's own message names is its message's business: many take one
    # number or a list ("scalar or per axis"), so "its default is one number" would mislead there
    named = set(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", str(exc)))
    suspects = [f"{q.name} is given {given[q.name]!r} but its default is one number ({q.default!r})"
                for q in cls.parameters
                if q.name not in named and isinstance(given.get(q.name), list)
                and isinstance(q.default, (int, float)) and not isinstance(q.default, bool)]
    suspects += [f"{q.name} is given the text {given[q.name]!r}" for q in cls.parameters
                 if q.name not in named and isinstance(given.get(q.name), str) and (q.default is None or (
                     isinstance(q.default, (int, float)) and not isinstance(q.default, bool)))]
    return "; ".join(suspects) + ("; " if suspects else "") + listing


def _closest(name: str, valid: list[str]) -> str:
    """The valid name `suggest` would offer for a misspelt one ('' if none)."""
    same_case = [v for v in valid if v.lower() == name.lower()]
    close = same_case or difflib.get_close_matches(name, valid, n=1)
    return close[0] if close else ""


def _unused_ports(scenario: Scenario, name: str, ctrl: Controller) -> str:
    """Connections into (or out of) a controller that declares no inputs (outputs): reset() forgot them."""
    for attr, ends in (("inputs", [str(cn.dst) for cn in scenario.connections if cn.dst.instance == name]
                        + [str(ev.target) for ev in scenario.events if ev.target.instance == name]),
                       ("outputs", [str(cn.src) for cn in scenario.connections if cn.src.instance == name])):
        if ends and not getattr(ctrl, attr):
            return f"self.{attr} is empty after reset() (the scenario uses {', '.join(dict.fromkeys(ends))})"
    return ""


def _port_problem(ctrl: Controller) -> str:
    """What is wrong with a reset controller's declared ports ('' if nothing)."""
    for attr in ("inputs", "outputs"):
        ports = getattr(ctrl, attr, None)
        if not isinstance(ports, (tuple, list)) or not all(isinstance(q, Port) for q in ports):
            comma = " (a one-element tuple needs a trailing comma: (Port(...),))" if isinstance(ports, Port) else ""
            return f"self.{attr} is {cut(repr(ports), 80)} after reset(), not a tuple of cosim.controller.Port{comma}"
        names = [q.name for q in ports]
        dup = next((n for n in names if names.count(n) > 1), None)
        if dup is not None:
            return f"self.{attr} names the port {dup!r} twice"
        for q in ports:
            if isinstance(q.size, bool) or not isinstance(q.size, numbers.Integral) or q.size < 1:
                return f"port {q.name!r} has size {q.size!r}, not a whole number >= 1"
            try:
                q.units()
            except ValueError as exc:
                return str(exc)
    if not ctrl.inputs and not ctrl.outputs:
        return "self.inputs and self.outputs are empty after reset()"
    return ""


@dataclass(frozen=True)
class PlantWiring:
    name: str
    in_vrs: tuple[int, ...]
    in_idx: np.ndarray        # Y index of each Float64 (fmi2Real) input
    out_vrs: tuple[int, ...]
    out_start: int            # Float64 outputs occupy Y[out_start : out_start + len(out_vrs)]
    start_values: tuple[tuple[str, Any], ...]
    typed: tuple[tuple[str, bool, tuple[int, ...], np.ndarray], ...] = ()   # (type, output?, vrs, Y slots)


@dataclass(frozen=True)
class ControllerWiring:
    name: str
    period: int
    inputs: tuple[tuple[str, np.ndarray, bool], ...]    # (port, Y indices, is_scalar)
    outputs: tuple[tuple[str, int, int], ...]           # (port, start, size)
    in_links: tuple[int, ...]                           # links released before it reads
    out_links: tuple[int, ...]                          # links pushed after it runs


@dataclass(frozen=True)
class LinkWiring:
    name: str                 # "src->dst", the trace topic's tail
    spec: LinkSpec
    seed: int
    src_idx: np.ndarray
    out_start: int
    width: int
    source: str               # instance whose outputs it carries
    unit: str
    consumer: str = ""        # instance that reads it (the link lives where it runs)
    record: bool = True       # False: a zero-delay hop between processes, not a modelled link
    lookahead: int = 0        # the smallest delay in whole steps (LinkSpec.min_delay_steps), computed once
    record_fields: tuple[str, ...] = ()   # written by Link.release in the Y slots after the value (links.py)

    @property
    def out_stop(self) -> int:
        """The end of the link's Y slots: its value, then its `record_fields`."""
        return self.out_start + self.width + len(self.record_fields)


@dataclass(frozen=True)
class Channel:
    """One trace channel: fields (a vector port is one array field) over Y slots."""

    topic: str
    owner: str                  # the instance whose process records it
    fields: tuple[str, ...]
    sizes: tuple[int, ...]      # 1: a number; n > 1: an array of n numbers
    units: tuple[str, ...]
    idx: np.ndarray             # Y slots, concatenated in field order
    kinds: tuple[str, ...] = ()  # per field: number, integer or boolean (the trace's JSON types); () all numbers


@dataclass(frozen=True)
class TextChannel:
    """A plant's String and Binary outputs: one trace channel, read by the FMU's own get calls.

    They are no ports (the signal vector Y carries numbers only), so the recorder reads
    them once per recorded step and writes a message when one of them changed.
    """

    topic: str
    owner: str                  # the plant
    fields: tuple[str, ...]     # the variables' names
    types: tuple[str, ...]      # "String" or "Binary" (recorded as hex text)


def _is_port(v: Variable) -> bool:
    """A variable of a numeric FMI type (Y carries it); String, Binary and Clock are not."""
    return kind_of(v.type) is not None


def _channel(topic: str, owner: str, entries: list[tuple[str, str, int]], kinds: list[str]) -> Channel:
    """Group (scalar name, unit, slot) entries; name[1..n] runs become one array field.

    `kinds` is the kind of every Y slot; a field has its first element's.
    """
    fields, sizes, units, idx, field_kinds = [], [], [], [], []
    for name, unit, slot in entries:
        base, _, rest = name.partition("[")
        element = rest[:-1] if rest.endswith("]") else ""
        if element.isdigit() and fields and fields[-1] == base and int(element) == sizes[-1] + 1:
            sizes[-1] += 1
            if unit not in units[-1].split(", "):
                units[-1] += f", {unit}"
        else:
            fields.append(base if element == "1" else name)
            sizes.append(1)
            units.append(unit)
            field_kinds.append(kinds[slot])
        idx.append(slot)
    return Channel(topic, owner, tuple(fields), tuple(sizes), tuple(units), np.array(idx, dtype=np.intp),
                   tuple(field_kinds))


@dataclass(frozen=True)
class Wiring:
    """Index tables of one scenario: sizes, slots, order. Frozen before step 0."""

    n_slots: int
    slot_names: tuple[str, ...]
    initial: np.ndarray                                  # Y at step 0 before anything runs
    plants: tuple[PlantWiring, ...]
    plant_order: tuple[int, ...]                         # Gauss-Seidel order (indices into plants)
    controllers: tuple[ControllerWiring, ...]            # topological order
    links: tuple[LinkWiring, ...]
    plant_links: tuple[int, ...]                         # links whose source is a plant (pushed at step start)
    plant_in_links: tuple[int, ...]                      # links released before plants step
    const_events: tuple[tuple[int, int, float], ...]     # (step, slot, value), sorted
    param_events: tuple[tuple[int, str, str, float | str], ...]  # (step, plant, variable, value), sorted
    limit_idx: np.ndarray
    limit_lo: np.ndarray
    limit_hi: np.ndarray
    channels: tuple[Channel, ...]
    record_every: int
    text_channels: tuple[TextChannel, ...] = ()


class _Builder:
    def __init__(self, scenario: Scenario, system: System) -> None:
        self.sc = scenario
        self.sys = system
        self.problems: list[CosimError] = []
        self.slot_names: list[str] = []
        self.units: list[str] = []
        self.initial: list[float] = []
        self.kinds: list[str] = []           # per slot: number, integer or boolean
        self.out_slots: dict[str, dict[str, tuple[int, int]]] = {}   # instance -> port -> (start, size)

    def err(self, where: str, what: str, fix: str = "") -> None:
        self.problems.append(CosimError(what, where=where, fix=fix))

    def new_slots(self, names: list[str], units: list[str], values: list[float],
                  kinds: list[str] | None = None) -> int:
        start = len(self.slot_names)
        self.slot_names += names
        self.units += units
        self.initial += values
        self.kinds += kinds if kinds is not None else ["number"] * len(names)
        return start

    # -- ports -------------------------------------------------------------
    def plant_port(self, name: str, port: str, *, outputs: bool) -> tuple[Variable, ...]:
        info = self.sys.plants[name]
        vars_ = tuple(v for v in info.port(port) if _is_port(v))
        return vars_

    def not_a_port(self, ep: Endpoint) -> tuple[str, str] | None:
        """(what, fix) if `ep` names a plant variable of a type that is no port (String, Binary, Clock)."""
        info = self.sys.plants.get(ep.instance)
        vars_ = info.port(ep.port) if info is not None else ()
        if vars_ and not _is_port(vars_[0]):
            return (f"{ep} is a {vars_[0].type} variable: connections carry numeric types only",
                    "a String or Binary variable takes a start value (parameters:); docs/fmus.md, Types")
        return None

    def port_names(self, inst: str, *, outputs: bool) -> list[str]:
        if inst in self.sys.plants:
            return self.sys.plants[inst].port_names(["output"] if outputs else ["input"])
        ctrl = self.sys.controllers[inst]
        return [p.name for p in (ctrl.outputs if outputs else ctrl.inputs)]

    def instance_exists(self, ep: Endpoint, where: str) -> bool:
        names = list(self.sys.plants) + list(self.sys.controllers)
        if ep.instance not in names:
            self.err(where, f"unknown instance {ep.instance!r} in {ep}", suggest(ep.instance, names))
            return False
        return True

    def source(self, ep: Endpoint, where: str) -> tuple[np.ndarray, str] | None:
        """Y indices and unit of an output endpoint."""
        if not self.instance_exists(ep, where):
            return None
        ports = self.out_slots[ep.instance]
        if ep.port not in ports:
            inputs = self.port_names(ep.instance, outputs=False)
            if ep.port in inputs:
                self.err(where, f"{ep} is an input; a connection goes from an output",
                         f"outputs of {ep.instance}: {', '.join(ports)}")
            elif (other := self.not_a_port(ep)) is not None:
                self.err(where, *other)
            else:
                self.err(where, f"{ep.instance!r} has no output {ep.port!r}", suggest(ep.port, list(ports)))
            return None
        start, size = ports[ep.port]
        if ep.element is not None:
            if ep.element > size:
                self.err(where, f"{ep}: element {ep.element} of a port of size {size}", f"use 1..{size}")
                return None
            start, size = start + ep.element - 1, 1
        return np.arange(start, start + size), tuple(self.units[start:start + size])

    def sink(self, ep: Endpoint, where: str) -> tuple[int, tuple[str, ...]] | None:
        """Size and per-element units of an input endpoint (one element if one is selected)."""
        if not self.instance_exists(ep, where):
            return None
        if ep.instance in self.sys.plants:
            inputs = self.port_names(ep.instance, outputs=False)
            vars_ = self.plant_port(ep.instance, ep.port, outputs=False)
            ok = bool(vars_) and all(v.causality == "input" for v in vars_)
            size = len(vars_)
            units = tuple(v.unit for v in vars_)
        else:
            ctrl = self.sys.controllers[ep.instance]
            inputs = [p.name for p in ctrl.inputs]
            port = next((p for p in ctrl.inputs if p.name == ep.port), None)
            ok = port is not None
            size, units = (port.size, port.units()) if port else (0, ())
        if not ok:
            if (other := self.not_a_port(ep)) is not None:
                self.err(where, *other)
            elif ep.port in self.port_names(ep.instance, outputs=True):
                self.err(where, f"{ep} is an output; a connection goes into an input",
                         f"inputs of {ep.instance}: {', '.join(inputs) or 'none'}")
            else:
                self.err(where, f"{ep.instance!r} has no input {ep.port!r}", suggest(ep.port, inputs))
            return None
        if ep.element is not None:
            if ep.element > size:
                self.err(where, f"{ep}: element {ep.element} of a port of size {size}", f"use 1..{size}")
                return None
            return 1, (units[ep.element - 1],)
        return size, units


def _start_values(b: "_Builder", info: FMUInfo, p, where_of, pi: int) -> dict[str, Any]:
    """A plant's parameters as scalar start values; a list fills a vector name[1..n]."""
    settable = [v.name for v in info.variables
                if v.variability != "constant" and (v.causality in ("parameter", "input")
                                                    or v.initial in ("exact", "approx"))]
    out: dict[str, Any] = {}
    for name, value in p.parameters:
        where = where_of("plants", pi, "parameters", name)
        group = info.port(name)
        if isinstance(value, tuple) and len(group) > 1 and group[0].name != name:
            if len(value) != len(group):
                b.err(where, f"{p.name}.{name} has {len(group)} elements, got {len(value)} values",
                      f"give a list of {len(group)} numbers")
                continue
            pairs = [(v.name, x) for v, x in zip(group, value)]
        else:
            pairs = [(name, value)]
        for vname, x in pairs:
            var = info.variable(vname)
            if var is None:
                bases = sorted({n.split("[", 1)[0] + ("[..]" if "[" in n else "") for n in settable})
                b.err(where, f"plant {p.name!r} ({p.fmu}) has no variable {vname!r}", suggest(vname, bases))
            elif vname not in settable:
                b.err(where, f"{p.name}.{vname} ({var.causality}, {var.variability}) cannot be set before the run",
                      f"settable: {', '.join(settable)}")
            elif var.type == "Binary" and not _is_hex(x):
                b.err(where, f"{p.name}.{vname} is a Binary variable; {x!r} is not hex text",
                      f"give its bytes as hex digits, two a byte, e.g. {vname}: \"0a0b0c\"")
            elif isinstance(x, tuple) or (isinstance(x, str) and var.type not in ("String", "Binary")):
                shown = list(x) if isinstance(x, tuple) else x
                b.err(where, f"{p.name}.{vname} takes one {var.type} value, got {shown!r}",
                      f"give one number{' in ' + var.unit if var.unit else ''}, e.g. {vname}: "
                      f"{var.start if var.start is not None else 1.0}")
            elif (problem := value_problem(var, x, fmi3=info.fmi_version.startswith("3"))) is not None:
                b.err(where, f"{p.name}.{vname}: {problem}", _value_fix(var, vname) + f", e.g. {vname}: "
                      f"{var.start if var.start is not None else 1}")
            else:
                out[vname] = x
    return out


def _value_fix(var: Variable, vname: str) -> str:
    """'give NAME a value of type T[ within its declared range][ in UNIT]': the fix for a refused value."""
    bounds = "" if var.min is None and var.max is None else \
        f" within [{var.min if var.min is not None else '-inf'}, {var.max if var.max is not None else 'inf'}]"
    return f"give {vname} a value of type {var.type}{bounds}{' in ' + var.unit if var.unit else ''}"


def _controller_event(b: "_Builder", ev, ctrl: Controller, input_slot: dict[str, int],
                      const_events: list[tuple[int, int, float]]) -> None:
    """An event on a controller: it sets an input port that no connection feeds (a set-point)."""
    inst, port_name = ev.target.instance, ev.target.port
    port = next((p for p in ctrl.inputs if p.name == port_name), None)
    if port is None:
        outputs = [p.name for p in ctrl.outputs]
        what = (f"{ev.target} is an output; events set inputs" if port_name in outputs
                else f"controller {inst!r} has no input {port_name!r}")
        b.err(ev.where, what + " (a controller's parameters are fixed for the run)",
              suggest(port_name, [p.name for p in ctrl.inputs]) + "; an event sets an unconnected input")
        return
    if ev.target.element is not None and ev.target.element > port.size:
        b.err(ev.where, f"{ev.target}: element {ev.target.element} of a port of size {port.size}",
              f"use 1..{port.size}")
        return
    elements = [ev.target.element] if ev.target.element else list(range(1, port.size + 1))
    for e in elements:
        key = f"{inst}.{port_name}" + (f"[{e}]" if port.size > 1 else "")
        slot = input_slot.get(key)
        if slot is None:
            return   # the port's own error (a failed connection) is reported
        if b.slot_names[slot] != key:
            b.err(ev.where, f"{ev.target} is connected, so an event cannot set it",
                  "an event sets a controller input that no connection feeds")
            return
        const_events.append((ev.step, slot, ev.value))


def _link_topic(src: Endpoint, dst: Endpoint) -> str:
    """Trace topic tail of a link: src_instance/src_port/dst_instance/dst_port.

    No dots or brackets, so Foxglove message paths need no quoting.
    """
    def part(ep: Endpoint) -> str:
        return f"{ep.instance}/{ep.port}" + (f"_{ep.element}" if ep.element else "")

    return f"{part(src)}/{part(dst)}"


def _controller_order(names: list[str], edges: set[tuple[str, str]]) -> tuple[list[str], list[str]]:
    """Topological order of controllers over zero-delay edges (`graphlib`), and a cycle.

    Returns (order, []) for an acyclic graph, each controller after those that feed it and
    otherwise in declaration order; ([], cycle) if the edges form a loop, the cycle's nodes
    in order starting at the first declared one.
    """
    graph = graphlib.TopologicalSorter({n: set() for n in names})
    for a, b in edges:
        graph.add(b, a)
    rank = {n: i for i, n in enumerate(names)}
    try:
        graph.prepare()
    except graphlib.CycleError as exc:
        cycle = list(exc.args[1][:-1])  # [a, b, ..., a]: each node precedes the next
        first = min(range(len(cycle)), key=lambda i: rank[cycle[i]])
        return [], cycle[first:] + cycle[:first]
    order: list[str] = []
    while graph.is_active():
        ready = sorted(graph.get_ready(), key=rank.__getitem__)
        order.extend(ready)
        graph.done(*ready)
    return order, []


def _event_inputs(b: "_Builder", cw: ControllerWiring) -> list[tuple[str, np.ndarray]]:
    """The inputs of a controller that no connection feeds (events set them): (port, Y slots)."""
    out = []
    for port, idx, _ in cw.inputs:
        names = [f"{cw.name}.{port}" + (f"[{i + 1}]" if len(idx) > 1 else "") for i in range(len(idx))]
        if [b.slot_names[i] for i in idx] == names:
            out.append((port, idx))
    return out


def _plant_outputs(info: FMUInfo) -> list[Variable]:
    """A plant's output ports in the order of their Y slots: the Float64 ones (one block the
    FMU's get call fills), then the other numeric types, each in declaration order."""
    outs = [v for v in info.variables if v.causality == "output" and _is_port(v)]
    return [v for v in outs if v.type in FLOAT64_TYPES] + [v for v in outs if v.type not in FLOAT64_TYPES]


def _text_event(b: "_Builder", ev, var: Variable | None, vname: str, tunable: list[str],
                param_events: list) -> None:
    """An event with a text value, or on a String or Binary variable: set through the FMU's own call."""
    key = f"{ev.target.instance}.{vname}"
    if var is None or var.type not in ("String", "Binary"):
        b.err(ev.where, f"{key} takes a number; {ev.value!r} is text", "give a number in SI units")
    elif not isinstance(ev.value, str):
        b.err(ev.where, f"{key} is a {var.type} variable; {ev.value!r} is a number",
              "give text" + (" (hex digits, two a byte)" if var.type == "Binary" else "") + " in quotes")
    elif var.type == "Binary" and not _is_hex(ev.value):
        b.err(ev.where, f"{key} is a Binary variable; {ev.value!r} is not hex text",
              "give its bytes as hex digits, two a byte, e.g. \"0a0b0c\"")
    elif var.causality != "input" and vname not in tunable:
        b.err(ev.where, f"{key} ({var.causality}, {var.variability}) cannot be set during the run",
              "an event sets an input or a tunable parameter")
    else:
        param_events.append((ev.step, ev.target.instance, vname, ev.value))


def _is_hex(x: object) -> bool:
    """Whether `x` is hex text (`bytes.fromhex` takes it): a Binary variable's start value."""
    if not isinstance(x, str):
        return False
    try:
        bytes.fromhex(x)
    except ValueError:
        return False
    return True


def _text_outputs(info: FMUInfo) -> list[Variable]:
    """A plant's String and Binary outputs, in declaration order (recorded, never ports)."""
    return [v for v in info.variables if v.causality == "output" and v.type in ("String", "Binary")]


def _sink_kinds(b: "_Builder", ep: Endpoint, size: int) -> list[str]:
    """The kind of each element an input endpoint takes (a controller takes numbers)."""
    if ep.instance not in b.sys.plants:
        return ["number"] * size
    kinds = [kind_of(v.type) for v in b.plant_port(ep.instance, ep.port, outputs=False)]
    return [kinds[ep.element - 1]] if ep.element is not None else kinds


def _type_problem(src: list[str], dst: list[str], conn) -> tuple[str, str] | None:
    """(what, fix) if a connection breaks the type rules of the module docstring, else None."""
    convert = getattr(conn, "convert", "exact")
    for i, (a, z) in enumerate(zip(src, dst)):
        at = f" (element {i + 1})" if len(src) > 1 else ""
        if z == "integer" and a == "number" and convert != "round":
            return (f"{conn.src} is a float and {conn.dst} an integer input{at}: cosim does not round silently",
                    "add convert: round to the connection (half away from zero), or connect an integer output")
        if z == "boolean" and a != "boolean":
            return (f"{conn.dst} is a boolean input{at}; {conn.src} is {'an' if a == 'integer' else 'a'} "
                    f"{'float' if a == 'number' else a}", "connect a boolean output")
    if conn.link is not None and getattr(conn.link, "noise_std", ()) and any(a != "number" for a in src):
        return (f"{conn.src} is {'a boolean' if 'boolean' in src else 'an integer'}: a link carrying it may "
                "delay, jitter and lose samples, not add noise", "remove noise: from the link")
    return None


def build_wiring(scenario: Scenario, system: System, *, node_of: dict[str, str] | None = None) -> Wiring:
    """Check every connection, event, limit and record entry; return the index tables.

    `node_of` (instance -> process) makes every zero-delay connection between
    processes a zero-delay link, so that it has a release point in the step.
    """
    with phase("wiring"):
        return _build_wiring(scenario, system, node_of)


def _build_wiring(scenario: Scenario, system: System, node_of: dict[str, str] | None) -> Wiring:
    sc, b = scenario, _Builder(scenario, system)

    # plant outputs and parameter checks
    start_values: dict[str, dict[str, Any]] = {}
    block_start: dict[str, int] = {}     # plant -> the Y slot of its first output (`_plant_outputs` order)
    for pi, p in enumerate(sc.plants):
        info = system.plants[p.name]
        outs = _plant_outputs(info)
        start = b.new_slots([f"{p.name}.{v.name}" for v in outs], [v.unit for v in outs], [0.0] * len(outs),
                            [kind_of(v.type) for v in outs])
        block_start[p.name] = start
        b.out_slots[p.name] = {}
        for port in info.port_names(["output"]):
            vars_ = b.plant_port(p.name, port, outputs=True)
            if vars_:
                first = outs.index(vars_[0])
                if [outs.index(v) for v in vars_] != list(range(first, first + len(vars_))):
                    b.err(p.where, f"{p.fmu}: the elements of output {port!r} are not listed in order",
                          f"list {port}[1]..{port}[{len(vars_)}] one after another in modelDescription.xml")
                b.out_slots[p.name][port] = (start + first, len(vars_))
        start_values[p.name] = _start_values(b, info, p, sc.where, pi)
    for c in sc.controllers:
        ctrl = system.controllers[c.name]
        b.out_slots[c.name] = {}
        for port in ctrl.outputs:
            start = b.new_slots([f"{c.name}.{port.name}" + (f"[{i + 1}]" if port.size > 1 else "")
                                 for i in range(port.size)], list(port.units()), [0.0] * port.size)
            b.out_slots[c.name][port.name] = (start, port.size)

    # connections
    wired: dict[tuple[str, str, int], str] = {}
    sources_of: dict[tuple[str, str], list[tuple[int | None, np.ndarray]]] = {}
    links: list[LinkWiring] = []
    zero_edges: set[tuple[str, str]] = set()
    link_consumer: list[str] = []
    ring_bytes: list[tuple[int, int, Any, int]] = []   # (its ring's bytes, connection index, connection, width)
    rejected: set[tuple[str, str]] = set()   # inputs whose connection failed a check: not "not connected"
    for ci, conn in enumerate(sc.connections):
        src = b.source(conn.src, sc.where("connections", ci, "from"))
        dst = b.sink(conn.dst, sc.where("connections", ci, "to"))
        if dst is not None:
            rejected.add((conn.dst.instance, conn.dst.port))
        elif conn.dst.instance in system.controllers:   # a misspelt input: its closest name is not "not connected"
            close = _closest(conn.dst.port, b.port_names(conn.dst.instance, outputs=False))
            if close:
                rejected.add((conn.dst.instance, close))
        if src is None or dst is None:
            continue
        idx, src_units = src
        size, dst_units = dst
        if len(idx) != size:
            b.err(conn.where, f"size mismatch: {conn.src} has {len(idx)} element(s), {conn.dst} takes {size}",
                  "connect ports of the same size, or pick one element with port[i]")
            continue
        clash = next(((i, a, z) for i, (a, z) in enumerate(zip(src_units, dst_units)) if a and z and a != z), None)
        if clash is not None:
            i, src_unit, dst_unit = clash
            at = f" (element {i + 1})" if len(src_units) > 1 else ""
            b.err(conn.where, f"unit mismatch{at}: {conn.src} is in {src_unit}, {conn.dst} expects {dst_unit}",
                  "connect ports of the same unit (SI everywhere)")
            continue
        problem = _type_problem([b.kinds[i] for i in idx], _sink_kinds(b, conn.dst, size), conn)
        if problem:
            b.err(conn.where, *problem)
            continue
        elements = [conn.dst.element] if conn.dst.element else list(range(1, size + 1))
        clash = False
        for e in elements:
            key = (conn.dst.instance, conn.dst.port, e)
            if key in wired:
                b.err(conn.where, f"{conn.dst} is already wired ({wired[key]})", "wire every input once")
                clash = True
            wired[key] = conn.where
        if clash:
            continue
        crosses = node_of is not None and node_of[conn.src.instance] != node_of[conn.dst.instance]
        link_spec = conn.link if conn.link is not None else (LinkSpec(delay_ns=0) if crosses else None)
        if crosses and sc.run.algorithm == "gauss-seidel" and conn.link is None and \
                conn.src.instance in system.plants and conn.dst.instance in system.plants:
            b.err(sc.where("connections", ci), f"{conn.src} -> {conn.dst} crosses processes without a delay; "
                  "Gauss-Seidel cannot order plants of different processes", "use run.algorithm: jacobi, "
                  "or give the connection a delay, or put both plants in one station")
        if link_spec is not None:
            label = f"link:{conn.src}->{conn.dst}"
            out_start = b.new_slots([label + (f"[{i + 1}]" if len(idx) > 1 else "") for i in range(len(idx))],
                                    list(src_units), [0.0] * len(idx), [b.kinds[i] for i in idx])
            rec = record_fields(link_spec, record=conn.link is not None)
            b.new_slots([f"{label}.{f}" for f in rec], [_RECORD_UNITS[f] for f in rec], [-1.0] * len(rec))
            own = getattr(link_spec, "seed", None)
            links.append(LinkWiring(_link_topic(conn.src, conn.dst), link_spec,
                                    link_seed(sc.run.seed, index=ci, own_seed=own), idx, out_start, len(idx),
                                    conn.src.instance, src_units[0] if len(set(src_units)) == 1 else "",
                                    conn.dst.instance, conn.link is not None,
                                    link_spec.min_delay_steps(sc.run.h_ns), rec))
            link_consumer.append(conn.dst.instance)
            ring_bytes.append((link_buffer_bytes(link_spec, sc.run.h_ns, width=len(idx) + 2), ci, conn, len(idx)))
            idx = np.arange(out_start, out_start + len(idx))
            if links[-1].lookahead == 0:
                zero_edges.add((conn.src.instance, conn.dst.instance))
        else:
            zero_edges.add((conn.src.instance, conn.dst.instance))
        sources_of.setdefault((conn.dst.instance, conn.dst.port), []).append((conn.dst.element, idx))
    if sum(r[0] for r in ring_bytes) > MEMORY_BUDGET_BYTES:   # the scenario's check counted one element a slot
        n, ci, conn, width = max(ring_bytes, key=lambda r: r[0])
        b.err(sc.where("connections", ci), f"the link {conn.src} -> {conn.dst} carries {width} "
              f"elements over {conn.link.max_delay_steps(sc.run.h_ns) + 1} slots: its buffer needs "
              f"{n / 2 ** 30:.3g} GiB, and all links {sum(r[0] for r in ring_bytes) / 2 ** 30:.3g} GiB, over "
              f"the run's memory budget of {MEMORY_BUDGET_BYTES / 2 ** 30:g} GiB",
              "give a shorter delay or jitter, a longer run.step, or connect fewer elements")

    def gathered(inst: str, port: str, size: int, defaults: list[float], label: str,
                 kinds: list[str] | None = None) -> np.ndarray:
        """Y indices feeding one input port; unconnected elements get a constant slot."""
        out = np.full(size, -1, dtype=np.intp)
        for element, idx in sources_of.get((inst, port), []):
            if element is None:
                out[:] = idx
            else:
                out[element - 1] = idx[0]
        for i in range(size):
            if out[i] < 0:
                out[i] = b.new_slots([f"{label}" + (f"[{i + 1}]" if size > 1 else "")], [""], [defaults[i]],
                                     [kinds[i] if kinds else "number"])
        return out

    # plant inputs
    plants: list[PlantWiring] = []
    input_slot: dict[str, int] = {}
    for p in sc.plants:
        info = system.plants[p.name]
        params = start_values[p.name]
        ins = [v for v in info.variables if v.causality == "input" and _is_port(v)]
        slot_of: dict[str, int] = {}
        for port in info.port_names(["input"]):
            vars_ = b.plant_port(p.name, port, outputs=False)
            if not vars_:
                continue
            defaults = [float(params.get(v.name, parse_start(v) or 0.0)) for v in vars_]
            idx = gathered(p.name, port, len(vars_), defaults, f"{p.name}.{port}", [kind_of(v.type) for v in vars_])
            for v, i in zip(vars_, idx):
                slot_of[v.name] = int(i)
                input_slot[f"{p.name}.{v.name}"] = int(i)
        ins = [v for v in ins if v.name in slot_of]
        outs = _plant_outputs(info)
        out_slot = {v.name: block_start[p.name] + j for j, v in enumerate(outs)}
        typed = []
        for output, group in ((False, ins), (True, outs)):
            slots = out_slot if output else slot_of
            for type_ in dict.fromkeys(v.type for v in group if v.type not in FLOAT64_TYPES):
                vs = [v for v in group if v.type == type_]
                typed.append((type_, output, tuple(v.vr for v in vs), np.array([slots[v.name] for v in vs],
                                                                                 dtype=np.intp)))
        ins_f = [v for v in ins if v.type in FLOAT64_TYPES]
        outs_f = [v for v in outs if v.type in FLOAT64_TYPES]
        plants.append(PlantWiring(p.name, tuple(v.vr for v in ins_f),
                                  np.array([slot_of[v.name] for v in ins_f], dtype=np.intp),
                                  tuple(v.vr for v in outs_f), block_start[p.name], tuple(params.items()),
                                  tuple(typed)))

    # controllers: inputs must all be wired
    ctrl_edges = {(a, z) for a, z in zero_edges if a in system.controllers and z in system.controllers}
    order, loop = _controller_order([c.name for c in sc.controllers], ctrl_edges)
    if loop:
        first = next((ci for ci, cn in enumerate(sc.connections)
                      if (cn.src.instance, cn.dst.instance) == (loop[0], loop[1 % len(loop)])), None)
        b.err(sc.where("connections", first) if first is not None else sc.file,
              f"the controllers form a zero-delay loop (an algebraic loop): {' -> '.join(loop + [loop[0]])}",
              "put a delay of at least one step on one connection of the loop, e.g. this one's delay: "
              f"{sc.h:g}")
        order = [c.name for c in sc.controllers]
    specs = {c.name: c for c in sc.controllers}
    # controller inputs no connection feeds but an event sets: a constant slot (0 until the first event)
    event_set = {(ev.target.instance, ev.target.port) for ev in sc.events if ev.target.instance in system.controllers}
    controllers: list[ControllerWiring] = []
    for name in order:
        ctrl, c = system.controllers[name], specs[name]
        inputs = []
        for port in ctrl.inputs:
            if (name, port.name) not in sources_of and (name, port.name) not in event_set:
                if (name, port.name) in rejected:
                    continue   # its connection's own error says what is wrong
                unit = ", ".join(dict.fromkeys(port.units())) or "no unit"
                b.err(c.where, f"input {name}.{port.name} ({unit}) is not connected",
                      f"add a connection: {{from: <instance>.<output>, to: {name}.{port.name}}}, or set it "
                      f"with an event ({{at: 0.0, set: {{{name}.{port.name}: <value>}}}})")
                continue
            idx = gathered(name, port.name, port.size, [0.0] * port.size, f"{name}.{port.name}")
            for i, slot in enumerate(idx):
                input_slot[f"{name}.{port.name}" + (f"[{i + 1}]" if port.size > 1 else "")] = int(slot)
            inputs.append((port.name, idx, port.size == 1))
        controllers.append(ControllerWiring(
            name, c.period, tuple(inputs),
            tuple((p.name, *b.out_slots[name][p.name]) for p in ctrl.outputs),
            tuple(i for i, cons in enumerate(link_consumer) if cons == name),
            tuple(i for i, lw in enumerate(links) if lw.source == name)))
    plant_links = tuple(i for i, lw in enumerate(links) if lw.source in system.plants)
    plant_in_links = tuple(i for i, cons in enumerate(link_consumer) if cons in system.plants)

    # events
    const_events, param_events = [], []
    for ev in sc.events:
        if ev.target.instance in system.controllers:
            if isinstance(ev.value, str):
                b.err(ev.where, f"{ev.target} is a controller input; {ev.value!r} is text", "give a number in SI units")
            else:
                _controller_event(b, ev, system.controllers[ev.target.instance], input_slot, const_events)
            continue
        if ev.target.instance not in system.plants:
            names = list(system.plants) + list(system.controllers)
            b.err(ev.where, f"unknown instance {ev.target.instance!r} in {ev.target}", suggest(ev.target.instance, names))
            continue
        info = system.plants[ev.target.instance]
        vname = ev.target.port + (f"[{ev.target.element}]" if ev.target.element else "")
        var = info.variable(vname)
        tunable = [v.name for v in info.variables if v.causality == "parameter" and v.variability == "tunable"]
        free_inputs = [n.split(".", 1)[1] for n in input_slot if n.startswith(ev.target.instance + ".")
                       and b.slot_names[input_slot[n]] == n]
        if isinstance(ev.value, str) or (var is not None and var.type in ("String", "Binary")):
            _text_event(b, ev, var, vname, tunable, param_events)
            continue
        if var is not None and var.causality == "input" and _is_port(var):
            key = f"{ev.target.instance}.{vname}"
            slot = input_slot[key]
            if b.slot_names[slot] != key:
                b.err(ev.where, f"{key} is connected, so an event cannot set it",
                      "set an unconnected input or a tunable parameter")
                continue
            kind = kind_of(var.type)
            if (kind == "integer" and ev.value != int(ev.value)) or (kind == "boolean" and ev.value not in (0, 1)):
                b.err(ev.where, f"{key} is a {var.type} input; {ev.value:g} is not "
                      + ("a whole number" if kind == "integer" else "a boolean (0 or 1, false or true)"),
                      "give a whole number" if kind == "integer" else "give true or false")
                continue
            const_events.append((ev.step, slot, ev.value))
        elif var is not None and vname in tunable:
            problem = value_problem(var, ev.value, fmi3=info.fmi_version.startswith("3"))
            if problem is not None:
                b.err(ev.where, f"{ev.target}: {problem}", _value_fix(var, vname))
                continue
            param_events.append((ev.step, ev.target.instance, vname, ev.value))
        else:
            b.err(ev.where, f"{ev.target} is neither an unconnected input nor a tunable parameter",
                  f"settable by events: {', '.join(free_inputs + tunable) or 'nothing'}")

    # limits
    limit_idx, lo, hi = [], [], []
    for ep, low, high in sc.run.limits:
        src = b.source(ep, sc.where("run", "limits", str(ep)))
        if src is not None:
            limit_idx += list(src[0])
            lo += [low] * len(src[0])
            hi += [high] * len(src[0])

    # record channels: one per plant, controller and link
    wanted = None
    if sc.record.variables is not None:
        wanted = {}
        for j, ep in enumerate(sc.record.variables):
            where = sc.where("record", "variables", j)
            if not b.instance_exists(ep, where):
                continue
            if ep.instance in system.plants:
                recordable = sorted({v.name.split("[", 1)[0] for v in system.plants[ep.instance].variables
                                     if v.causality in ("input", "output") and _is_port(v)}
                                    | {v.name for v in _text_outputs(system.plants[ep.instance])})
            else:
                cw_ = next(c for c in controllers if c.name == ep.instance)
                recordable = [port for port, _, _ in cw_.outputs] + [port for port, _ in _event_inputs(b, cw_)]
            if ep.port not in recordable:
                b.err(where, f"{ep.instance!r} records no variable {ep.port!r}", suggest(ep.port, recordable))
                continue
            wanted.setdefault(ep.instance, set()).add(ep.port)
    channels: list[Channel] = []
    text_channels: list[TextChannel] = []
    for pw in plants:
        info = system.plants[pw.name]
        outs = _plant_outputs(info)
        ins = [v for v in info.variables if v.causality == "input" and _is_port(v)]
        entries = []
        for v, i in [(v, pw.out_start + j) for j, v in enumerate(outs)] + [(v, input_slot[f"{pw.name}.{v.name}"])
                                                                           for v in ins]:
            base = v.name.split("[", 1)[0]
            if wanted is None or (pw.name in wanted and (v.name in wanted[pw.name] or base in wanted[pw.name])):
                entries.append((v.name, v.unit, int(i)))
        if entries:
            channels.append(_channel(f"/plants/{pw.name}", pw.name, entries, b.kinds))
        texts = [v for v in _text_outputs(info) if wanted is None or v.name in wanted.get(pw.name, ())]
        if texts:
            text_channels.append(TextChannel(f"/plants/{pw.name}/text", pw.name, tuple(v.name for v in texts),
                                             tuple(v.type for v in texts)))
    for cw in controllers:
        entries = []
        ctrl = system.controllers[cw.name]
        for port, start, size in cw.outputs:
            if wanted is not None and port not in wanted.get(cw.name, ()):
                continue
            units = next(p.units() for p in ctrl.outputs if p.name == port)
            entries += [(port + (f"[{i + 1}]" if size > 1 else ""), units[i], start + i) for i in range(size)]
        outputs = {port for port, _, _ in cw.outputs}
        for port, idx in _event_inputs(b, cw):   # a set-point an event sets: recorded with the outputs
            if port in outputs or (wanted is not None and port not in wanted.get(cw.name, ())):
                continue
            units = next(p.units() for p in ctrl.inputs if p.name == port)
            entries += [(port + (f"[{i + 1}]" if len(idx) > 1 else ""), units[i], int(j)) for i, j in enumerate(idx)]
        if entries:
            channels.append(_channel(f"/controllers/{cw.name}", cw.name, entries, b.kinds))
    for lw in links:
        if not lw.record or (wanted is not None and lw.source not in wanted):
            continue
        entries = [("value" + (f"[{i + 1}]" if lw.width > 1 else ""), lw.unit, lw.out_start + i)
                   for i in range(lw.width)]
        entries += [(f, _RECORD_UNITS[f], lw.out_start + lw.width + j) for j, f in enumerate(lw.record_fields)]
        channels.append(_channel(f"/links/{lw.name}", lw.consumer, entries, b.kinds))

    _check_metric_signals(b, sc, channels)

    # gauss-seidel order
    names = [p.name for p in sc.plants]
    plant_order = tuple(names.index(n) for n in sc.run.order) if sc.run.order else tuple(range(len(names)))

    if b.problems:
        raise ScenarioError(b.problems)
    return Wiring(
        n_slots=len(b.slot_names),
        slot_names=tuple(b.slot_names),
        initial=np.array(b.initial, dtype=float),
        plants=tuple(plants),
        plant_order=plant_order,
        controllers=tuple(controllers),
        links=tuple(links),
        plant_links=plant_links,
        plant_in_links=plant_in_links,
        const_events=tuple(sorted(const_events)),
        param_events=tuple(sorted(param_events)),
        limit_idx=np.array(limit_idx, dtype=np.intp),
        limit_lo=np.array(lo, dtype=float),
        limit_hi=np.array(hi, dtype=float),
        channels=tuple(channels),
        record_every=sc.record.every,
        text_channels=tuple(text_channels),
    )


def _check_metric_signals(b: _Builder, sc: Scenario, channels: list[Channel]) -> None:
    """Every signal a metric reads (`cosim.scenario.MetricSpec`) is a recorded field (element), or a problem."""
    by_topic = {ch.topic: ch for ch in channels}
    for m in sc.metrics:
        for role, ep in m.signals:
            ch = by_topic.get(f"/plants/{ep.instance}") or by_topic.get(f"/controllers/{ep.instance}")
            where = f"{m.where}.{role}"
            if ch is None:
                names = sorted(c.topic.split("/", 2)[2] for c in channels if not c.topic.startswith("/links/"))
                b.err(where, f"metric {m.name!r}: {ep} is not recorded (no instance {ep.instance!r} in the trace)",
                      suggest(ep.instance, names) + "; record.variables must include what a metric reads")
                continue
            if ep.port not in ch.fields:
                b.err(where, f"metric {m.name!r}: {ch.topic} records no field {ep.port!r}",
                      suggest(ep.port, list(ch.fields)))
                continue
            size = ch.sizes[ch.fields.index(ep.port)]
            if ep.element is not None and ep.element > size:
                b.err(where, f"metric {m.name!r}: {ep}: element {ep.element} of a field of size {size}",
                      f"use 1..{size}")


def check_start_values(scenario: Scenario, system: System, wiring: Wiring) -> None:
    """Initialise every plant with its start values, as a run does; ScenarioError where an FMU refuses one.

    An FMU checks its parameters when it is initialised (mass1d refuses M <= 0 in
    exitInitializationMode), after the scenario and the wiring have passed. The
    parameter to blame is found by initialising the plant with each scenario
    parameter alone; if none fails alone, the message names the plant's
    parameters together. Each problem is located at the parameter's file:line.
    """
    problems: list[CosimError] = []
    for pi, (p, pw) in enumerate(zip(scenario.plants, wiring.plants)):
        info = system.plants[p.name]
        refused = _refusal(info, p.name, dict(pw.start_values), scenario.run.stop_ns * 1e-9)
        if refused is None:
            continue
        given = dict(p.parameters)
        by_parameter: dict[str, dict[str, Any]] = {}
        for vname, value in pw.start_values:
            by_parameter.setdefault(vname if vname in given else vname.partition("[")[0], {})[vname] = value
        culprits = [(name, why) for name, values in by_parameter.items()
                    if (why := _refusal(info, p.name, values, scenario.run.stop_ns * 1e-9))]
        for name, why in culprits or [(None, refused)]:
            what = (f"{name} = {cut(repr(_thaw_value(given[name])), 80)}" if name in given
                    else "these parameters together")
            problems.append(CosimError(f"plant {p.name!r} ({p.fmu}) refuses {what}: {why}",
                                       where=scenario.where("plants", pi, "parameters", *([name] if name else [])),
                                       fix=f"give a value the FMU accepts (cosim fmu info {p.fmu} lists its "
                                           f"variables; docs/fmus.md their ranges)"))
    if problems:
        raise ScenarioError(problems)


def _refusal(info: FMUInfo, name: str, start_values: dict[str, Any], stop_s: float) -> str | None:
    """Why the FMU refuses to initialise with these start values (its log), or None if it accepts them.

    The FMU's log goes into the answer, so its logger is quiet meanwhile (not each line twice,
    once per trial).
    """
    import logging

    from .fmu import FMUInstance

    log = logging.getLogger(f"cosim.fmu.{name}")     # FMUInstance's logger
    inst, quiet, log.disabled = FMUInstance(info, name), log.disabled, True
    try:
        inst.setup(start_values, start_time=0.0, stop_time=stop_s)
    except Exception as exc:      # FMUError, or fmpy's exception for a refused set call
        logged = [line.partition(": ")[2] or line for line in inst.log_lines]
        return "; ".join(logged) or str(getattr(exc, "what", exc)).splitlines()[0]
    finally:
        inst.close()
        log.disabled = quiet
    return None


def _thaw_value(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value
