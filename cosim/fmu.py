"""One FMU instance over fmpy, FMI 2.0 and 3.0 co-simulation, with a fast step path.

Index: `Variable`, `FMUInfo`, `read_info`, `locate`, `FMUInstance`.

`read_info` turns fmpy's model description into frozen data (variables by
name, with causality, variability, type, unit and start). `FMUInstance` runs
the FMI state machine in the order of fmpy's ``simulateCS``: instantiate,
setup/enter initialization, start values, exit initialization, then the step
loop. Names are resolved to value references and ctypes arrays are allocated
once in `bind`; each step then makes three raw C calls (set inputs, doStep,
get outputs) on preallocated numpy buffers, with no per-call wrappers. Every
call's status goes through one check (`_check`), which raises `FMUError`
naming the instance, the simulation time and the FMU's last log lines.
"""

from __future__ import annotations

import collections
import ctypes
import logging
import os
import weakref
from ctypes import POINTER, byref, c_double, c_int, c_size_t, c_uint, c_void_p
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .errors import FMUError, os_problem
from .native import crash_marked

log = logging.getLogger("cosim.fmu")

_STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}
#: The variable types the step loop carries in the float64 signal vector: fmi2Real and fmi3Float64
#: by the fast Float64 path, the others through their own get/set calls (`TYPED`).
FLOAT64_TYPES = ("Real", "Float64")
#: type -> (trace kind, the C stepper's type code (cosim/_stepper.c, TYPE_*), the FMI 3.0 call's type)
TYPED = {
    "Float32": ("number", 1, "Float32"),
    "Int8": ("integer", 2, "Int8"), "UInt8": ("integer", 3, "UInt8"),
    "Int16": ("integer", 4, "Int16"), "UInt16": ("integer", 5, "UInt16"),
    "Int32": ("integer", 6, "Int32"), "UInt32": ("integer", 7, "UInt32"),
    "Int64": ("integer", 8, "Int64"), "UInt64": ("integer", 9, "UInt64"),
    "Boolean": ("boolean", 10, "Boolean"),
    "Enumeration": ("integer", 8, "Int64"),      # FMI 3.0 gets and sets an enumeration as Int64
    "Integer": ("integer", 11, None),            # FMI 2.0 fmi2Integer (Enumeration too)
}
_FMI2_TYPED = {"Integer": ("integer", 11, "Integer"), "Enumeration": ("integer", 11, "Integer"),
               "Boolean": ("boolean", 12, "Boolean")}
_BYTES = {"Float32": 4, "Int8": 1, "UInt8": 1, "Int16": 2, "UInt16": 2, "Int32": 4, "UInt32": 4, "Int64": 8,
          "UInt64": 8, "Boolean": 1, "Integer": 4}


#: The values an integer type holds: (low, high), both included. An FMI 2.0 Integer and
#: Enumeration are fmi2Integer (int); FMI 3.0 gets and sets an Enumeration as Int64.
INTEGER_RANGES = {
    "Int8": (-2 ** 7, 2 ** 7 - 1), "UInt8": (0, 2 ** 8 - 1), "Int16": (-2 ** 15, 2 ** 15 - 1),
    "UInt16": (0, 2 ** 16 - 1), "Int32": (-2 ** 31, 2 ** 31 - 1), "UInt32": (0, 2 ** 32 - 1),
    "Int64": (-2 ** 63, 2 ** 63 - 1), "UInt64": (0, 2 ** 64 - 1), "Integer": (-2 ** 31, 2 ** 31 - 1),
}


def value_problem(var: "Variable", value: Any, *, fmi3: bool) -> str | None:
    """What is wrong with `value` as `var`'s start or event value, before any FMU sees it; None if nothing.

    A Boolean takes true/false (or 0/1); a float type a finite number within its
    declared min/max (FMI keeps a variable's value within them, and an FMU that does not
    check would simulate on); an integer type a whole number within its C type and its
    declared min/max (a value beyond would be wrapped by the FMI call, not refused: 3e9 as
    an fmi2Integer arrives as -1294967296).
    """
    kind = kind_of(var.type)
    if kind is None:
        return None
    if kind == "boolean":
        return None if isinstance(value, bool) or value in (0, 1) else f"{value!r} is not a boolean (true or false)"
    if isinstance(value, bool):
        return f"{str(value).lower()} is a boolean; {var.name} is of type {var.type}"
    if not isinstance(value, (int, float)) or value != value or value in (float("inf"), float("-inf")):
        return f"{value!r} is not a finite number"
    if kind == "number":
        return _outside_declared(var, float(value))
    if value != int(value):
        return f"{value!r} is not a whole number"
    type_ = var.type if var.type != "Enumeration" else ("Int64" if fmi3 else "Integer")
    low, high = INTEGER_RANGES[type_]
    for bound, text in ((0, var.min), (1, var.max)):
        try:
            declared = int(text) if text is not None else None
        except ValueError:
            declared = None
        if declared is not None:
            low, high = (max(low, declared), high) if bound == 0 else (low, min(high, declared))
    if not low <= int(value) <= high:
        return f"{value:g} is outside {var.name}'s range [{low}, {high}] ({var.type})"
    return None


def _outside_declared(var: "Variable", value: float) -> str | None:
    """A float value beyond its variable's declared min or max (FMI: a value stays within them), or None."""
    unit = f" {var.unit}" if var.unit else ""
    low, high = _declared(var.min), _declared(var.max)
    if low is not None and value < low:
        return f"{value:g}{unit} is below {var.name}'s declared min {low:g}{unit}"
    if high is not None and value > high:
        return f"{value:g}{unit} is above {var.name}'s declared max {high:g}{unit}"
    return None


def _declared(text: str | None) -> float | None:
    """A declared float bound; None if there is none or it does not read as a number."""
    try:
        return float(text) if text is not None else None
    except ValueError:
        return None


def kind_of(type_: str) -> str | None:
    """The trace kind of a variable type: number, integer or boolean; None for String, Binary, Clock."""
    if type_ in FLOAT64_TYPES:
        return "number"
    return TYPED[type_][0] if type_ in TYPED else None


def typed_call(type_: str, *, fmi3: bool) -> tuple[int, str] | None:
    """(C stepper type code, the get/set call's type name) of a non-Float64 numeric type, else None."""
    table = TYPED if fmi3 else _FMI2_TYPED
    entry = table.get(type_)
    if entry is None or entry[2] is None:
        return None
    return entry[1], entry[2]


def parse_start(var: "Variable") -> float | None:
    """A numeric variable's start value as a float (true/false as 1/0); None if it has none."""
    if var.start is None:
        return None
    text = var.start.strip()
    if text.lower() in ("true", "false"):
        return 1.0 if text.lower() == "true" else 0.0
    try:
        return float(int(text)) if kind_of(var.type) in ("integer", "boolean") else float(text)
    except ValueError:
        return float(text)


@dataclass(frozen=True)
class Variable:
    """One model variable as the model description declares it."""

    name: str
    vr: int
    type: str
    causality: str
    variability: str
    initial: str | None
    unit: str
    start: str | None
    description: str
    min: str | None = None      # the declared range (text, as the model description has it)
    max: str | None = None


@dataclass(frozen=True)
class FMUInfo:
    """What an FMU is: where it lives, its FMI version and its variables."""

    source: str
    unzipdir: Path
    fmi_version: str
    model_name: str
    model_identifier: str
    guid: str
    variables: tuple[Variable, ...]

    def variable(self, name: str) -> Variable | None:
        for v in self.variables:
            if v.name == name:
                return v
        return None

    def port(self, name: str) -> tuple[Variable, ...]:
        """The variables of port `name`: the scalar itself, or name[1]..name[n]."""
        v = self.variable(name)
        if v is not None:
            return (v,)
        group = []
        while (v := self.variable(f"{name}[{len(group) + 1}]")) is not None:
            group.append(v)
        return tuple(group)

    def port_names(self, causalities: Sequence[str]) -> list[str]:
        """Port names (vector groups collapsed to their base name) of these causalities."""
        names: list[str] = []
        for v in self.variables:
            if v.causality not in causalities:
                continue
            base = v.name.split("[", 1)[0] if v.name.endswith("]") else v.name
            if base not in names:
                names.append(base)
        return names


def _address(dll, name: str) -> int:
    """Address of an exported C function, to wrap in a prototype of our own."""
    return ctypes.cast(getattr(dll, name), c_void_p).value


def _unit_of(var) -> str:
    if getattr(var, "unit", None):
        return var.unit
    declared = getattr(var, "declaredType", None)
    return getattr(declared, "unit", None) or ""


def read_info(unzipdir: str | os.PathLike, *, source: str = "") -> FMUInfo:
    """Read an extracted FMU's model description; FMUError if it cannot co-simulate."""
    from fmpy import read_model_description

    unzipdir = Path(unzipdir)
    try:
        md = read_model_description(str(unzipdir))
    except Exception as exc:  # fmpy raises bare Exception for invalid XML
        raise FMUError(f"cannot read the model description of {source or unzipdir}: {exc}")
    if md.coSimulation is None:
        raise FMUError(
            f"{source or unzipdir} has no co-simulation interface (model exchange only)",
            fix="export the FMU for co-simulation",
        )
    variables = tuple(
        Variable(
            name=v.name,
            vr=int(v.valueReference),
            type=v.type,
            causality=v.causality or "local",
            variability=v.variability or "continuous",
            initial=v.initial,
            unit=_unit_of(v),
            start=None if v.start is None else str(v.start),
            description=v.description or "",
            min=None if getattr(v, "min", None) is None else str(v.min),
            max=None if getattr(v, "max", None) is None else str(v.max),
        )
        for v in md.modelVariables
    )
    return FMUInfo(
        source=source or str(unzipdir),
        unzipdir=unzipdir,
        fmi_version=md.fmiVersion,
        model_name=md.modelName,
        model_identifier=md.coSimulation.modelIdentifier,
        guid=md.guid,
        variables=variables,
    )


def locate(fmu: str, *, base_dir: str | os.PathLike = ".", options: Mapping[str, str] | None = None) -> FMUInfo:
    """An FMU by project name (built from fmus/) or by path (relative to `base_dir`)."""
    from . import build

    path = Path(base_dir) / fmu
    try:
        is_file = path.is_file()
    except OSError as exc:          # a name too long, a folder that cannot be read
        raise os_problem(exc, what="cannot read the FMU") from None
    if fmu.endswith(".fmu") or is_file:
        if not is_file:
            raise FMUError(f"FMU file {path} does not exist", fix="check the path (relative to the scenario file)")
        return read_info(build.extract_fmu(path), source=str(path))
    built = build.build_fmu(fmu, options=options)
    return read_info(built.unzipdir, source=fmu)


#: instance name -> FMUInstance, for the one FMI 2.0 logger (fmpy's C proxy that formats
#: the variadic message keeps a single, process-wide Python logger).
_LOG_TARGETS: dict[str, "weakref.ref[FMUInstance]"] = {}
_FMI2_CALLBACKS = None


def _fmi2_log(env, instance, status, category, message) -> None:
    name = (instance or b"").decode(errors="replace")
    ref = _LOG_TARGETS.get(name)
    target = ref() if ref is not None else None
    text = (message or b"").decode(errors="replace")
    cat = (category or b"").decode(errors="replace")
    if target is not None:
        target._on_log(status, cat, text)
    else:
        log.log(logging.WARNING if status >= 1 else logging.DEBUG, "%s [%s] %s: %s", name,
                _STATUS.get(status, status), cat, text)


def _fmi2_callbacks():
    """The process-wide FMI 2.0 callbacks, made once and never freed.

    fmpy's logger proxy (`fmpy.logging.addLoggerProxy`) stores one Python logger
    for the whole process, so per-instance callback objects would leave it
    pointing at freed memory once an instance goes away; one long-lived logger
    dispatches by instance name instead.
    """
    global _FMI2_CALLBACKS
    if _FMI2_CALLBACKS is None:
        from fmpy.fmi2 import (
            calloc,
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
            free,
        )
        from fmpy.logging import addLoggerProxy

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(_fmi2_log)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(cb))
        _FMI2_CALLBACKS = cb
    return _FMI2_CALLBACKS


class FMUInstance:
    """A running FMU: state machine, start values and a preallocated step path.

    Parameters
    ----------
    info : FMUInfo
        What to instantiate.
    instance_name : str
        The name used in messages and logs (the scenario's plant name).
    """

    def __init__(self, info: FMUInfo, instance_name: str) -> None:
        self.info = info
        self.name = instance_name
        self.t = 0.0
        self.log_lines: collections.deque[str] = collections.deque(maxlen=20)
        self._log = logging.getLogger(f"cosim.fmu.{instance_name}")
        self._fmi3 = info.fmi_version.startswith("3")
        self._slave = None
        self.failed = False      # a call returned Error or worse: close() must not terminate
        self._n_in = self._n_out = 0
        self.typed: list[dict] = []   # the typed groups of `bind`

    # -- logging -----------------------------------------------------------
    def _on_log(self, status: int, category: str, message: str) -> None:
        line = f"[{_STATUS.get(status, status)}] {category}: {message}"
        self.log_lines.append(line)
        # a warning is logged; an error's lines go into the FMUError that follows (said once, there)
        self._log.log(logging.WARNING if status == 1 else logging.DEBUG, "%s %s", self.name, line)

    def _check(self, status: int, call: str) -> None:
        """The single status check: Warning is logged, Discard or worse raises."""
        if status == 0:
            return
        if status == 1:
            self._log.warning("%s: %s returned Warning at t = %.9g s", self.name, call, self.t)
            return
        self.failed = True      # FMI 2.0 section 2.1.3: after Error only get, reset and free are allowed
        lines = "\n    ".join(self.log_lines) or "(the FMU logged nothing)"
        raise FMUError(
            f"{call} returned {_STATUS.get(status, status)} at t = {self.t:.9g} s; the FMU's log:\n    {lines}",
            where=f"plant {self.name!r}",
            fix="check the plant's parameters and inputs near that time",
        )

    # -- state machine -----------------------------------------------------
    def setup(self, start_values: Mapping[str, Any], *, start_time: float = 0.0, stop_time: float | None = None) -> None:
        """Instantiate, set start values and initialise, as fmpy's simulateCS does."""
        info = self.info
        kwargs = dict(
            guid=info.guid,
            unzipDirectory=str(info.unzipdir),
            modelIdentifier=info.model_identifier,
            instanceName=self.name,
        )
        if self._fmi3:
            from fmpy.fmi3 import FMU3Slave as Slave
        else:
            from fmpy.fmi2 import FMU2Slave as Slave
        try:
            with crash_marked(self.name, "loading its binary"):
                slave = Slave(**kwargs)
        except Exception as exc:
            raise FMUError(f"cannot load the FMU's binary: {exc}", where=f"plant {self.name!r}",
                           fix="rebuild the FMU for this platform")
        self._slave = slave
        self.t = start_time
        try:
            if self._fmi3:
                def log3(env, status, category, message):
                    self._on_log(status, (category or b"").decode(errors="replace"),
                                 (message or b"").decode(errors="replace"))

                with crash_marked(self.name, "instantiate"):
                    slave.instantiate(logMessage=log3, loggingOn=False)
                with crash_marked(self.name, "enterInitializationMode"):
                    slave.enterInitializationMode(startTime=start_time, stopTime=stop_time)
            else:
                _LOG_TARGETS[self.name] = weakref.ref(self)
                with crash_marked(self.name, "instantiate"):
                    slave.instantiate(callbacks=_fmi2_callbacks(), loggingOn=False)
                with crash_marked(self.name, "setupExperiment or enterInitializationMode"):
                    slave.setupExperiment(startTime=start_time, stopTime=stop_time)
                    slave.enterInitializationMode()
        except FMUError:
            raise
        except Exception as exc:
            self.failed = True
            raise FMUError(f"initialisation failed: {exc}\n    " + "\n    ".join(self.log_lines),
                           where=f"plant {self.name!r}", fix="check the plant's parameters")
        for name, value in start_values.items():
            self.set_value(name, value)
        try:
            with crash_marked(self.name, "exitInitializationMode"):
                slave.exitInitializationMode()
        except Exception as exc:
            self.failed = True
            raise FMUError(f"exitInitializationMode failed: {exc}\n    " + "\n    ".join(self.log_lines),
                           where=f"plant {self.name!r}", fix="check the plant's parameters and start values")

    def set_value(self, name: str, value: Any) -> None:
        """Set one variable by name, of any type (slow path: start values and events)."""
        var = self.info.variable(name)
        if var is None:
            raise FMUError(f"no variable {name!r}", where=f"plant {self.name!r}")
        s, t = self._slave, self._call_type(var)
        if t in ("Real", "Float64", "Float32"):
            v: Any = float(value)
        elif t == "Boolean":
            v = value if isinstance(value, bool) else bool(float(value))
        elif t == "String":
            v = str(value)
        elif t == "Binary":
            v = bytes.fromhex(value) if isinstance(value, str) else bytes(value)
        elif t is not None:
            v = int(value)
            if v != value and not isinstance(value, bool):
                raise FMUError(f"{name} is a {var.type}; {value!r} is not a whole number", where=f"plant {self.name!r}",
                               fix=f"give {name} an integer")
        else:
            raise FMUError(f"cannot set {name!r} of type {var.type}", where=f"plant {self.name!r}")
        try:
            with crash_marked(self.name, f"setting {name}"):
                getattr(s, f"set{t}")([var.vr], [v])
        except Exception as exc:    # fmpy's FMICallException: the FMU refused the value
            self.failed = True
            raise FMUError(f"the FMU refused {name} = {value!r} at t = {self.t:.9g} s ({exc})\n    "
                           + "\n    ".join(self.log_lines), where=f"plant {self.name!r}",
                           fix=f"give {name} a value the FMU accepts (cosim fmu info lists its range)") from None

    def get_value(self, name: str) -> Any:
        """One variable's value by name, of any type (slow path)."""
        var = self.info.variable(name)
        if var is None:
            raise FMUError(f"no variable {name!r}", where=f"plant {self.name!r}")
        t = self._call_type(var)
        if t is None:
            raise FMUError(f"cannot get {name!r} of type {var.type}", where=f"plant {self.name!r}")
        with crash_marked(self.name, f"getting {name}"):
            return getattr(self._slave, f"get{t}")([var.vr])[0]

    def _call_type(self, var: Variable) -> str | None:
        """The type in the name of fmpy's get/set call for `var` (getReal, getInt64, ...)."""
        if var.type in FLOAT64_TYPES:
            return "Float64" if self._fmi3 else "Real"
        if var.type in ("String", "Binary" if self._fmi3 else "String"):
            return var.type
        call = typed_call(var.type, fmi3=self._fmi3)
        return call[1] if call else None

    # -- fast path -----------------------------------------------------------
    def bind(self, inputs: Sequence[int], outputs: Sequence[int], *,
             y: np.ndarray | None = None, typed: Sequence[tuple[str, bool, Sequence[int], np.ndarray]] = (),
             Y: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Preallocate the step path for these Float64 (fmi2Real) value references, and typed groups.

        Returns the input and output buffers (numpy float64); write inputs into
        the first before `write_inputs`, read outputs from the second after
        `read_outputs`. `y`, if given, is a contiguous float64 array (for
        example a slice of the run's signal vector) the outputs are written to.
        `typed` lists the other numeric variables as (type, is_output, value
        references, slots of `Y`), one group per type and direction: the C
        stepper converts them between their own C type and Y's float64 in the
        step call itself (cosim/_stepper.c, `Typed`).
        """
        self.u = np.zeros(len(inputs))
        if y is None:
            y = np.zeros(len(outputs))
        if y.shape != (len(outputs),) or y.dtype != np.float64 or not y.flags.c_contiguous:
            raise ValueError("y must be a contiguous float64 array of one element per output")
        self.y = y
        self._n_in, self._n_out = len(inputs), len(outputs)
        self._vr_in = (c_uint * max(1, len(inputs)))(*inputs)
        self._vr_out = (c_uint * max(1, len(outputs)))(*outputs)
        self._p_u = self.u.ctypes.data_as(POINTER(c_double))
        self._p_y = self.y.ctypes.data_as(POINTER(c_double))
        dll = self._slave.dll
        comp = self._slave.component
        self._c = comp
        prefix = "fmi3" if self._fmi3 else "fmi2"
        set_name = f"{prefix}SetFloat64" if self._fmi3 else "fmi2SetReal"
        get_name = f"{prefix}GetFloat64" if self._fmi3 else "fmi2GetReal"
        # own function pointer objects, so fmpy's argtypes on the shared ones stay untouched
        value_io = ctypes.CFUNCTYPE(c_int, c_void_p, POINTER(c_uint), c_size_t, POINTER(c_double),
                                    *((c_size_t,) if self._fmi3 else ()))
        step_name = "fmi3DoStep" if self._fmi3 else "fmi2DoStep"
        self._addresses = {"set": _address(dll, set_name), "get": _address(dll, get_name),
                           "step": _address(dll, step_name)}
        self._raw_set = value_io(self._addresses["set"])
        self._raw_get = value_io(self._addresses["get"])
        if self._fmi3:
            self._raw_step = ctypes.CFUNCTYPE(c_int, c_void_p, c_double, c_double, ctypes.c_bool,
                                              POINTER(ctypes.c_bool), POINTER(ctypes.c_bool),
                                              POINTER(ctypes.c_bool), POINTER(c_double))(self._addresses["step"])
            self._ev, self._term, self._early = ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool()
            self._last = c_double()
            self._step_args = (byref(self._ev), byref(self._term), byref(self._early), byref(self._last))
        else:
            self._raw_step = ctypes.CFUNCTYPE(c_int, c_void_p, c_double, c_double, c_int)(self._addresses["step"])
        self.typed = []
        for type_, output, vrs, idx in typed:
            code, call = typed_call(type_, fmi3=self._fmi3)
            name = f"{prefix}{'Get' if output else 'Set'}{call}"
            self.typed.append(dict(type=type_, code=code, output=bool(output), call=call,
                                   vr=(c_uint * len(vrs))(*vrs), n=len(vrs),
                                   idx=np.ascontiguousarray(idx, dtype=np.int64),
                                   buf=np.zeros(len(vrs), dtype=np.uint64), fn=_address(dll, name)))
        self._Y = Y
        self.read_outputs()
        return self.u, self.y

    def raw_functions(self) -> dict:
        """Addresses of the component and of set/get/doStep, for the C stepper (after `bind`)."""
        comp = self._c.value if isinstance(self._c, c_void_p) else self._c
        return {"component": comp, "fmi3": self._fmi3, "typed": self.typed, **self._addresses}

    def read_inputs(self) -> None:
        """Read the FMU's current input values into the input buffer (one C call)."""
        if self._n_in:
            if self._fmi3:
                status = self._raw_get(self._c, self._vr_in, self._n_in, self._p_u, self._n_in)
            else:
                status = self._raw_get(self._c, self._vr_in, self._n_in, self._p_u)
            if status:
                self._check(status, "getReal")

    def write_inputs(self) -> None:
        """Push the input buffer into the FMU (one C call)."""
        if self._n_in:
            if self._fmi3:
                status = self._raw_set(self._c, self._vr_in, self._n_in, self._p_u, self._n_in)
            else:
                status = self._raw_set(self._c, self._vr_in, self._n_in, self._p_u)
            if status:
                self._check(status, "setReal")

    def read_texts(self, names: Sequence[str]) -> list[str]:
        """String outputs as text, Binary outputs as hex text, by name (one fmpy call a variable).

        The slow path of the variables that are no ports (`cosim.wiring.TextChannel`);
        a String that is not UTF-8 is read with U+FFFD for its bad bytes, an FMU
        that refuses the call is an `FMUError` with its log lines.
        """
        values = []
        for name in names:
            var = self.info.variable(name)
            try:
                value = getattr(self._slave, f"get{var.type}")([var.vr])[0]
            except Exception as exc:
                self.failed = True
                raise FMUError(f"get{var.type}({name}) failed at t = {self.t:.9g} s ({exc})\n    "
                               + "\n    ".join(self.log_lines), where=f"plant {self.name!r}") from None
            if var.type == "Binary":
                values.append(bytes(value or b"").hex())
            else:   # fmpy's FMI 3.0 getString decodes, its FMI 2.0 one returns bytes
                values.append(value.decode("utf-8", "replace") if isinstance(value, bytes) else str(value or ""))
        return values

    def read_outputs(self) -> None:
        """Pull the FMU's outputs into the output buffer (one C call), typed outputs into Y (slow path)."""
        for g in self.typed:
            if g["output"]:
                try:
                    values = getattr(self._slave, f"get{g['call']}")(list(g["vr"]))
                except Exception as exc:
                    self.failed = True
                    raise FMUError(f"get{g['call']} failed ({exc})\n    " + "\n    ".join(self.log_lines),
                                   where=f"plant {self.name!r}") from None
                if g["type"] in ("Int64", "UInt64", "Enumeration") and any(abs(v) > 2 ** 53 for v in values):
                    self.failed = True
                    raise FMUError(f"an {g['type']} output is {max(values, key=abs)}, beyond +-2^53, which the "
                                   "signal vector (float64) cannot carry exactly", where=f"plant {self.name!r}",
                                   fix="keep 64-bit integer outputs within +-2^53 (docs/fmus.md, Types)")
                self._Y[g["idx"]] = np.asarray(values, dtype=np.float64)
        if self._n_out:
            if self._fmi3:
                status = self._raw_get(self._c, self._vr_out, self._n_out, self._p_y, self._n_out)
            else:
                status = self._raw_get(self._c, self._vr_out, self._n_out, self._p_y)
            if status:
                self._check(status, "getReal")

    def do_step(self, t: float, h: float) -> bool:
        """doStep from `t` over `h` seconds; True if the FMU asks to end the run.

        Raises FMUError on Discard without a terminate request, Error or Fatal.
        """
        self.t = t
        if self._fmi3:
            status = self._raw_step(self._c, t, h, True, *self._step_args)
            if self._term.value and status <= 2:
                return True
            if self._early.value and status < 2:
                raise FMUError(f"doStep returned early at t = {t:.9g} s, which cosim does not allow",
                               where=f"plant {self.name!r}")
        else:
            status = self._raw_step(self._c, t, h, 1)
            if status == 2 and self.terminate_requested():
                return True
        if status:
            self._check(status, "doStep")
        return False

    def terminate_requested(self) -> bool:
        """FMI 2.0, after a doStep returned Discard: ``fmi2GetBooleanStatus(fmi2Terminated)``."""
        if self._fmi3:
            return bool(self._term.value)
        from fmpy.fmi2 import fmi2Terminated

        try:
            return self._slave.getBooleanStatus(fmi2Terminated)
        except Exception:      # the FMU does not implement the status call: not a request
            return False

    def close(self) -> None:
        """Terminate and free the instance (safe to call twice)."""
        s, self._slave = self._slave, None
        if s is None:
            return
        if not self.failed:     # terminate is not allowed in the error state (FMI 2.0 section 4.2.4)
            try:
                with crash_marked(self.name, "terminate"):
                    s.terminate()
            except Exception:
                pass
        try:
            with crash_marked(self.name, "freeInstance"):
                s.freeInstance()
        except Exception:
            pass
