"""The Controller interface: named, sized, united ports and parameters.

Index: `Port`, `Param`, `Controller`, `WRENCH_UNITS`, `registered`, `resolve_controller`,
`ControllerTypeError`, `ParameterError`, `ParameterRangeError`, `DesignError`, `user_frame`,
`exception_text`.

A controller declares its ports and parameters, gets ``reset(params, dt=...)``
once before step 0 and ``step(t, inputs) -> outputs`` every period, and keeps
all of its state inside itself. It never imports transport or orchestrator
code, so the same object runs inline, in a node process or in a unit test::

    ctrl = Admittance()
    ctrl.reset({"Md": 5.0, "Dd": 31.3, "Kd": 100.0, "P": 5000.0, "D": 150.0, "M": 2.0}, dt=1e-3)
    out = ctrl.step(0.0, {"x": 0.0, "v": 0.0, "F_b": 0.0})

Ports of size 1 carry Python floats; larger ports carry 1-D numpy arrays of
that size (the orchestrator reuses the arrays it passes in: copy what you keep).
Port sizes may depend on parameters, so `inputs` and `outputs` are read after
`reset`.
"""

from __future__ import annotations

import importlib
import math
import os
import traceback
from pathlib import Path
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping

from .errors import suggest


_COSIM_DIR = str(Path(__file__).resolve().parent) + os.sep

#: The unit of a 6-D wrench port: force (N) then moment (N.m).
WRENCH_UNITS = ("N", "N", "N", "N.m", "N.m", "N.m")


@dataclass(frozen=True)
class Port:
    """A controller port: name, number of scalars, SI unit ("" if unchecked).

    `unit` is one unit for every element, or a tuple of one per element (a wrench:
    `WRENCH_UNITS`).
    """

    name: str
    size: int = 1
    unit: str | tuple[str, ...] = ""
    description: str = ""

    def units(self) -> tuple[str, ...]:
        """The unit of every element."""
        if isinstance(self.unit, tuple):
            if len(self.unit) != self.size:
                raise ValueError(f"port {self.name}: {len(self.unit)} units for {self.size} elements")
            return self.unit
        return (self.unit,) * self.size


@dataclass(frozen=True)
class Param:
    """A controller parameter: name, default (None: required), SI unit, meaning, and its range.

    The range holds for the value and for every element of a list: `above` (strictly
    greater), `at_least`, `at_most`, and `integer` (a whole number, such as a count of
    axes). `Controller.merged_params` refuses a value outside it, naming the parameter,
    before `reset` runs. Declare only what makes the law undefined or the value
    meaningless (a mass <= 0, a time constant <= 0, a fractional count); a negative gain
    that is merely unstable is a study, not an error.
    """

    name: str
    default: Any = None
    unit: str = ""
    description: str = ""
    above: float | None = None
    at_least: float | None = None
    at_most: float | None = None
    integer: bool = False

    def range_text(self) -> str:
        """The range in words, '' if there is none: ``> 0``, ``in (0, 1]``, ``an integer >= 1``."""
        low = (f"({self.above:g}" if self.above is not None
               else f"[{self.at_least:g}" if self.at_least is not None else None)
        if low is not None and self.at_most is not None:
            text = f"in {low}, {self.at_most:g}]"
        elif low is not None:
            text = (f"> {self.above:g}" if self.above is not None else f">= {self.at_least:g}")
        elif self.at_most is not None:
            text = f"<= {self.at_most:g}"
        else:
            text = ""
        if self.integer:
            return f"an integer {text}".rstrip()
        return text

    def out_of_range(self, value: Any) -> Any:
        """The first number of `value` (a number or nested list of numbers) outside the range, or None."""
        for x in _flat(value):
            if ((self.integer and x != int(x)) or (self.above is not None and not x > self.above)
                    or (self.at_least is not None and not x >= self.at_least)
                    or (self.at_most is not None and not x <= self.at_most)):
                return x
        return None


class ParameterError(ValueError):
    """A controller's parameters refused with their own fix: ``args[0]`` says what is wrong, `fix`
    what to give. The scenario's check prints that fix, not its guesses."""

    def __init__(self, what: str, fix: str) -> None:
        super().__init__(what)
        self.fix = fix


class ParameterRangeError(ParameterError):
    """A parameter's value outside its declared range."""


class DesignError(ParameterError):
    """A design in `reset` (a Riccati equation, a pole placement) with no usable solution for the
    parameters given (controllers/riccati.py)."""


class Controller:
    """Base class of every control law.

    Subclasses set `parameters` (a class attribute) and, in `reset`, the
    instance attributes `inputs` and `outputs` (tuples of `Port`).
    """

    parameters: ClassVar[tuple[Param, ...]] = ()
    inputs: tuple[Port, ...] = ()
    outputs: tuple[Port, ...] = ()

    def reset(self, params: Mapping[str, Any], *, dt: float) -> None:
        """Take parameters (defaults already merged) and the period `dt` in s."""
        raise NotImplementedError

    def step(self, t: float, inputs: Mapping[str, Any]) -> Mapping[str, Any]:
        """Compute outputs at simulation time `t` (s) from `inputs` by port name."""
        raise NotImplementedError

    @classmethod
    def merged_params(cls, given: Mapping[str, Any]) -> dict[str, Any]:
        """Defaults overlaid with `given`; raise KeyError/ValueError naming the problem."""
        names = {p.name for p in cls.parameters}
        unknown = sorted(set(given) - names)
        if unknown:
            raise KeyError(f"unknown parameter(s) {', '.join(unknown)}; {suggest(unknown[0], sorted(names))}")
        for p in cls.parameters:
            if p.name not in given:
                continue
            value = given[p.name]
            if isinstance(p.default, bool):
                if not (isinstance(value, bool) or _numpy_bool(value)):
                    raise ValueError(f"parameter {p.name}: {value!r}; expected true or false")
                continue
            numeric = (_numbers(p.default) if p.default is not None else p.unit not in ("", "-")) or bool(p.range_text())
            empty = isinstance(value, (list, tuple)) and not value
            if numeric and (not _numbers(value) or (_is_number(p.default) and empty)):
                raise ValueError(f"parameter {p.name}: {value!r} is not a number"
                                 + ("" if _is_number(p.default) else " or a list of numbers")
                                 + (f" (in {p.unit})" if p.unit else ""))
            if numeric and not _finite(value):
                raise ValueError(f"parameter {p.name}: {value!r} is not finite (nan and inf are no parameter's value)")
            if numeric and p.range_text():
                bad = p.out_of_range(value)
                if bad is not None:
                    what = f"{value!r}" if bad is value else f"{value!r} has {bad!r}, which"
                    unit = f" (in {p.unit})" if p.unit else ""
                    raise ParameterRangeError(
                        f"parameter {p.name}: {what} is out of range: it must be {p.range_text()}{unit}",
                        f"set {p.name} to {'' if p.integer else 'a value '}{p.range_text()}{unit}")
        merged = {p.name: p.default for p in cls.parameters}
        merged.update(given)
        missing = sorted(k for k, v in merged.items() if v is None)
        if missing:
            raise ValueError(f"missing required parameter(s) {', '.join(missing)}")
        return merged


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _numpy_bool(value: Any) -> bool:
    """A numpy boolean scalar (a parameter given from Python), told apart without importing numpy."""
    dtype = getattr(value, "dtype", None)
    return dtype is not None and dtype.kind == "b" and getattr(value, "ndim", 1) == 0


def _finite(value: Any) -> bool:
    """Every number of a number or (nested) sequence of numbers is finite."""
    return all(math.isfinite(x) for x in _flat(value))


def _flat(value: Any):
    """The numbers of a number or (nested) sequence of numbers, in order."""
    if isinstance(value, (list, tuple)):
        for v in value:
            yield from _flat(v)
    else:
        yield value


def _numbers(value: Any) -> bool:
    """A number, or a (nested) sequence of numbers: what a numeric parameter may be given as."""
    return all(_is_number(x) for x in _flat(value))


#: Short names usable as `type:` in a scenario.
_REGISTRY: dict[str, str] = {
    "admittance": "controllers.admittance:Admittance",
    "cartesian_admittance": "controllers.admittance:CartesianAdmittance",
    "human_arm": "controllers.human:HumanArm",
    "teleop_master": "controllers.teleop:TeleopMaster",
    "teleop_slave": "controllers.teleop:TeleopSlave",
    "aob": "controllers.aob:AOB",
    "opspace": "controllers.opspace:OpSpace",
    "sac_hybrid": "controllers.hybrid:SACHybrid",
    "conventional_hybrid": "controllers.hybrid:ConventionalHybrid",
    "decentralized": "controllers.decentralized:Decentralized",
}


class ControllerTypeError(ValueError):
    """A controller type that cannot be resolved: ``args[0]`` says why, `fix` what to do."""

    def __init__(self, what: str, fix: str) -> None:
        super().__init__(what)
        self.fix = fix


def registered() -> dict[str, str]:
    """Registered short names and the `module:Class` each stands for."""
    return dict(_REGISTRY)


def resolve_controller(type_name: str) -> type[Controller]:
    """The class named by a short name or ``module:Class``; `ControllerTypeError` if none.

    The message says which of these went wrong: an unknown short name, a module
    that is not on the import path, an error while importing the module (with
    the file and line in the user's code: a SyntaxError, an ImportError, any
    exception at import time), a class the module does not have, or a class
    that is not a `Controller` subclass.
    """
    target = _REGISTRY.get(type_name, type_name)
    if ":" not in target:
        hint = ""
        if "." in type_name and type_name.rpartition(".")[2][:1].isupper():
            mod, _, cls_name = type_name.rpartition(".")
            hint = f"did you mean {mod + ':' + cls_name!r} (module:Class, with a colon)? "
        raise ControllerTypeError(f"unknown controller type {type_name!r}",
                                  f"{hint}{suggest(type_name, sorted(_REGISTRY))}, or give module:Class "
                                  "(cosim controllers lists the registered names)")
    module_name, _, cls_name = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and (module_name == exc.name or module_name.startswith(exc.name + ".")):
            raise ControllerTypeError(f"cannot import {module_name!r}: no module named {exc.name!r} on the "
                                      "import path", f"put the folder that holds {module_name.split('.')[0]!r} on "
                                      "PYTHONPATH (PYTHONPATH=. cosim ... from that folder), or install it; "
                                      "check the spelling") from None
        raise ControllerTypeError(f"cannot import {module_name!r}: {_user_error(exc)}",
                                  "fix the import in your module (cosim --debug ... shows the traceback)") from exc
    except Exception as exc:  # the user's module failed while importing: say where in their code
        raise ControllerTypeError(f"cannot import {module_name!r}: {_user_error(exc)}",
                                  "fix your module (cosim --debug ... shows the traceback)") from exc
    cls = getattr(module, cls_name, None)
    if cls is None:
        found = sorted(n for n, v in vars(module).items() if isinstance(v, type) and issubclass(v, Controller)
                       and v is not Controller)
        raise ControllerTypeError(f"module {module_name!r} ({getattr(module, '__file__', '?')}) has no "
                                  f"class {cls_name!r}", suggest(cls_name, found) + " (its Controller subclasses)")
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise ControllerTypeError(f"{target!r} is not a cosim.controller.Controller subclass",
                                  "derive it from cosim.controller.Controller (docs/controllers.md, "
                                  "Writing your own)")
    declared = cls.parameters
    if not isinstance(declared, (tuple, list)) or not all(isinstance(q, Param) for q in declared):
        comma = " (a one-element tuple needs a trailing comma: (Param(...),))" if isinstance(declared, Param) else ""
        text = repr(declared)
        raise ControllerTypeError(f"{target!r}: its class attribute parameters is "
                                  f"{text if len(text) <= 80 else text[:77] + '...'}, not a tuple of "
                                  f"cosim.controller.Param{comma}",
                                  "parameters = (Param(name, default, unit, description), ...)")
    return cls


def _user_error(exc: BaseException) -> str:
    """``file:line: Type: message`` of an exception, at the last frame in the user's code."""
    if isinstance(exc, SyntaxError) and exc.filename:
        text = (exc.text or "").strip()
        return f"{exc.filename}:{exc.lineno}: {type(exc).__name__}: {exc.msg}" + (f": {text}" if text else "")
    return f"{user_frame(exc)}{exception_text(exc)}"


def exception_text(exc: BaseException) -> str:
    """``Type: message``, or ``Type`` alone when the message is empty (a bare ``assert``)."""
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def user_frame(exc: BaseException, *, prefer: str = "") -> str:
    """``file:line: `` of the innermost frame of `exc` outside cosim and Python's import machinery ('' if none).

    With `prefer` (a source file), the innermost frame in that file, if there is one: the
    line of the user's controller rather than the numpy call it made.
    """
    frames = [f for f in traceback.extract_tb(exc.__traceback__)
              if not f.filename.startswith("<frozen") and "importlib" not in f.filename
              and not f.filename.startswith(_COSIM_DIR)]
    own = [f for f in frames if prefer and f.filename == prefer]
    frame = (own or frames or [None])[-1]
    return f"{frame.filename}:{frame.lineno}: " if frame else ""
