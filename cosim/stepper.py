"""The plant phase of the step loop in C: one call steps every plant.

Index: `PlantStepper`, `Termination`, `load_stepper`, `check_layout`.

`load_stepper()` compiles cosim/_stepper.c with the C compiler the FMUs are
built with, against the FMI 2.0 and 3.0 headers fmpy ships, into the cache
(keyed by the hash of the source and the headers, under a file lock), loads it
and checks with `check_layout` that the ctypes structs here have the sizes of
their C twins. `PlantStepper` describes the bound FMU instances to it once, in a
ctypes array of structs pointing at the FMUs' own C functions, value
references and buffers; each step then costs one foreign call for all plants,
plus one for the divergence check (NaN, inf, `run.limits`) of the signal vector
when a record comes between the check and the step.
"""

from __future__ import annotations

import ctypes
import os
from dataclasses import dataclass
from ctypes import POINTER, c_double, c_int, c_long, c_size_t, c_uint, c_void_p
from typing import Sequence

import numpy as np

from .errors import FMUError
from .native import fast_module

_lib = None


class _Typed(ctypes.Structure):
    _fields_ = [("fn", c_void_p), ("type", c_int), ("output", c_int), ("vr", POINTER(c_uint)), ("n", c_size_t),
                ("idx", POINTER(c_long)), ("buf", c_void_p)]


class _Plant(ctypes.Structure):
    _fields_ = [
        ("component", c_void_p), ("set_real", c_void_p), ("get_real", c_void_p), ("do_step", c_void_p),
        ("fmi3", c_int), ("vr_in", POINTER(c_uint)), ("n_in", c_size_t), ("in_idx", POINTER(c_long)),
        ("u", POINTER(c_double)), ("vr_out", POINTER(c_uint)), ("n_out", c_size_t), ("y", POINTER(c_double)),
        ("terminate", c_int), ("early", c_int), ("events", c_long),
        ("typed", POINTER(_Typed)), ("n_typed", c_size_t), ("inexact", c_long),
    ]


class _Step(ctypes.Structure):
    _fields_ = [("plants", POINTER(_Plant)), ("order", POINTER(c_long)), ("n", c_size_t),
                ("Y", POINTER(c_double)), ("nY", c_size_t), ("gauss_seidel", c_int), ("check_first", c_int),
                ("phase", c_int), ("status", c_int), ("lim_idx", POINTER(c_long)), ("lim_lo", POINTER(c_double)),
                ("lim_hi", POINTER(c_double)), ("n_lim", c_size_t), ("stretched", c_long)]


#: Each ctypes struct with the C function returning the size of its twin in _stepper.c.
_LAYOUT = (("cosim_sizeof_plant", _Plant), ("cosim_sizeof_step", _Step), ("cosim_sizeof_typed", _Typed))


def check_layout(lib, *, layout: Sequence[tuple[str, type]] = _LAYOUT) -> None:
    """Raise FMUError unless every ctypes struct has the size of its C struct.

    Parameters
    ----------
    lib : ctypes.CDLL
        The loaded stepper library.
    layout : sequence of (str, ctypes.Structure subclass)
        The name of a ``size_t f(void)`` in `lib` returning ``sizeof`` of a C
        struct, and the ctypes struct that mirrors it.
    """
    wrong = []
    for name, struct in layout:
        sizeof = getattr(lib, name)
        sizeof.argtypes, sizeof.restype = [], c_size_t
        if sizeof() != ctypes.sizeof(struct):
            wrong.append(f"{struct.__name__} is {ctypes.sizeof(struct)} bytes in ctypes, {sizeof()} in C ({name})")
    if wrong:
        raise FMUError("the step loop's C structs and their ctypes mirrors differ: " + "; ".join(wrong),
                       where="cosim/stepper.py",
                       fix="make the _fields_ in cosim/stepper.py list the fields of the structs in cosim/_stepper.c")


def load_stepper():
    """The compiled stepper library (built into the cache on first use), its layout checked."""
    global _lib
    if _lib is not None:
        return _lib
    lib = ctypes.CDLL(fast_module().__file__)     # _stepper.c is compiled into cosim/_fast.c's module
    check_layout(lib)
    lib.cosim_step_plants.argtypes = [POINTER(_Plant), POINTER(c_long), c_size_t, POINTER(c_double), c_int,
                                      POINTER(c_int), POINTER(c_int), c_double, c_double]
    lib.cosim_step_plants.restype = c_int
    lib.cosim_step.argtypes = [POINTER(_Step), c_double, c_double]
    lib.cosim_step.restype = c_long
    lib.cosim_check.argtypes = [POINTER(_Step)]
    lib.cosim_check.restype = c_long
    lib.cosim_crash_context.argtypes = [POINTER(ctypes.c_char_p), c_size_t, ctypes.c_char_p]
    lib.cosim_crash_context.restype = c_int
    _lib = lib
    return lib


class PlantStepper:
    """Steps bound `FMUInstance`s through the C stepper.

    Parameters
    ----------
    instances : sequence of FMUInstance
        Bound instances (`FMUInstance.bind`), outputs already viewing `Y`.
    in_idx : sequence of numpy int arrays
        For each instance, the Y index of each of its inputs.
    Y : numpy.ndarray
        The run's signal vector (contiguous float64).
    order : sequence of int
        Gauss-Seidel order (indices into `instances`).
    gauss_seidel : bool
        Gauss-Seidel if true, else Jacobi.
    trace : str, optional
        The trace a crash report points at (cosim/_crash.c: a fatal signal in a plant's FMU
        call names the plant, the call and the time before the process ends); none for a
        part of a distributed run, whose orchestrator merges what was kept.
    """

    def __init__(self, instances: Sequence, in_idx: Sequence[np.ndarray], Y: np.ndarray, *,
                 order: Sequence[int], gauss_seidel: bool, limits: tuple[np.ndarray, np.ndarray, np.ndarray]
                 | None = None, trace: str | None = None) -> None:
        lib = load_stepper()
        self._step = lib.cosim_step_plants
        self.instances = list(instances)
        n = len(self.instances)
        self._plants = (_Plant * max(1, n))()
        self._keep = []
        for p, inst, idx in zip(self._plants, self.instances, in_idx):
            raw = inst.raw_functions()
            p.component = raw["component"]
            p.set_real, p.get_real, p.do_step = raw["set"], raw["get"], raw["step"]
            p.fmi3 = int(raw["fmi3"])
            p.vr_in, p.n_in = inst._vr_in, inst._n_in
            idx_arr = np.ascontiguousarray(idx, dtype=np.int64 if ctypes.sizeof(c_long) == 8 else np.int32)
            self._keep.append(idx_arr)
            p.in_idx = idx_arr.ctypes.data_as(POINTER(c_long))
            p.u = inst.u.ctypes.data_as(POINTER(c_double))
            p.vr_out, p.n_out = inst._vr_out, inst._n_out
            p.y = inst.y.ctypes.data_as(POINTER(c_double))
            groups = raw["typed"]
            if groups:
                typed = (_Typed * len(groups))()
                for t, g in zip(typed, groups):
                    idx_g = np.ascontiguousarray(g["idx"], dtype=idx_arr.dtype)
                    self._keep += [idx_g, g["buf"], g["vr"]]
                    t.fn, t.type, t.output = g["fn"], g["code"], int(g["output"])
                    t.vr, t.n = ctypes.cast(g["vr"], POINTER(c_uint)), g["n"]
                    t.idx = idx_g.ctypes.data_as(POINTER(c_long))
                    t.buf = g["buf"].ctypes.data
                self._keep.append(typed)
                p.typed, p.n_typed = ctypes.cast(typed, POINTER(_Typed)), len(groups)
            p.inexact = -1
        order_arr = np.ascontiguousarray(order, dtype=self._keep[0].dtype if self._keep else np.int64)
        self._keep.append(order_arr)
        self._order = order_arr.ctypes.data_as(POINTER(c_long))
        self._n = n
        self._Y = Y
        self._Y_ptr = Y.ctypes.data_as(POINTER(c_double))
        self._nY = Y.size
        self._gs = int(gauss_seidel)
        self._step_struct = _Step(ctypes.cast(self._plants, POINTER(_Plant)), self._order, n, self._Y_ptr, Y.size,
                                  self._gs, 0, 0, 0)
        if limits is not None and limits[0].size:
            lim_idx = np.ascontiguousarray(limits[0], dtype=self._keep[0].dtype if self._keep else np.int64)
            lo, hi = (np.ascontiguousarray(a, dtype=np.float64) for a in limits[1:])
            self._keep += [lim_idx, lo, hi]
            self._step_struct.lim_idx = lim_idx.ctypes.data_as(POINTER(c_long))
            self._step_struct.lim_lo = lo.ctypes.data_as(POINTER(c_double))
            self._step_struct.lim_hi = hi.ctypes.data_as(POINTER(c_double))
            self._step_struct.n_lim = lim_idx.size
        # the per-step calls take the struct's address (cosim/_fast.c: no ctypes conversion)
        self._step_ref = ctypes.addressof(self._step_struct)
        fast = fast_module()
        self._cosim_step = fast.step
        self._cosim_check = fast.check
        self.stretch = fast.stretch
        names = [inst.name.encode() for inst in self.instances]
        lib.cosim_crash_context((ctypes.c_char_p * max(1, n))(*names), n, os.fsencode(trace) if trace else None)

    def fast_path(self, *, check_first: bool) -> tuple:
        """(step function, divergence check, their argument) for the hot loop.

        ``step(arg, t, h)``: -1 is success, -2 - i a bad Y[i] (with
        `check_first`), anything else goes to `failed`. With `check_first`
        the step call checks Y (NaN, inf, limits) before stepping; use it when
        nothing is recorded between the check and the step. ``check(arg)``:
        -1 if Y is fine, else the index of the first bad signal.

        ``self.stretch(arg, k, n, h)`` makes the n steps from step k one C call (each: check,
        then step, from t = j h): -1, or (the step call's result, the step) of the first
        that did not go well. For steps at which the loop has nothing else to do.
        """
        self._step_struct.check_first = int(check_first)
        self._step_struct.stretched = -1
        return self._cosim_step, self._cosim_check, self._step_ref

    def stretched(self) -> int:
        """The last step a `stretch` call made (-1 if none has): what a stretch whose result an
        interrupt took had done."""
        return self._step_struct.stretched

    def step(self, t: float, h: float) -> "Termination | None":
        """Step every plant from `t` over `h` s; FMUError (from the failing instance) on failure."""
        bad = self._cosim_step(self._step_ref, t, h)
        return self.failed(bad, t, h) if bad != -1 else None

    def failed(self, bad: int, t: float, h: float) -> "Termination | None":
        """What a step that did not simply succeed means: raise, warn, or end the run.

        A plant's terminate request (FMI 2.0 doStep Discard with ``fmi2Terminated``
        true, FMI 3.0 ``terminateSimulation``) ends the run cleanly: the returned
        `Termination` says when. Discard without a request, Error and Fatal raise
        the instance's `FMUError` with the FMU's log lines; an FMI 3.0 early return
        (cosim instantiates with ``earlyReturnAllowed`` false) raises too.
        """
        if 0 <= bad < len(self.instances):
            inst = self.instances[bad]
            inst.t = t
            phase, status = self._step_struct.phase, self._step_struct.status
            if phase == 4:      # FMI 3.0 terminateSimulation: the step finished unless it was discarded
                return Termination(inst.name, t if status == 2 else t + h, stepped=status != 2)
            if phase == 5:
                raise FMUError(f"doStep returned early at t = {t:.9g} s, which cosim does not allow "
                               "(earlyReturnAllowed = false)", where=f"plant {inst.name!r}",
                               fix="export the FMU without early return, or give it a step it can complete")
            if phase == 6:
                var = next((v for v in inst.info.variables if v.vr == self._plants[bad].inexact
                            and v.type in ("Int64", "UInt64", "Enumeration")), None)
                raise FMUError(f"{var.name if var else 'a 64-bit integer output'} left +-2^53 at t = {t + h:.9g} s: "
                               "the signal vector (float64) cannot carry it exactly", where=f"plant {inst.name!r}",
                               fix="keep 64-bit integer outputs within +-2^53 (docs/fmus.md, Types)")
            if phase == 2 and status == 2 and inst.terminate_requested():
                return Termination(inst.name, t, stepped=False)
            calls = ({1: "setReal", 2: "doStep", 3: "getReal"} if not inst.typed else    # typed: which set/get
                     {1: "a set call of the inputs", 2: "doStep", 3: "a get call of the outputs"})  # is not kept
            inst._check(status, calls[phase])
        elif self._step_struct.status == 1:
            for inst in self.instances:
                inst.t = t
            self.instances[0]._check(1, "a step")
        return None

    def events(self) -> dict[str, int]:
        """FMI 3.0: how many doSteps of each plant set eventHandlingNeeded (cosim uses no event mode)."""
        return {inst.name: int(p.events) for p, inst in zip(self._plants, self.instances) if p.events}


@dataclass(frozen=True)
class Termination:
    """A plant asked to end the run (FMI 2.0 ``fmi2Terminated``, FMI 3.0 ``terminateSimulation``)."""

    plant: str
    t: float            # s: the time the run ends at
    stepped: bool       # the step of the request finished (FMI 3.0 with OK): its outputs at `t` are valid

    def message(self) -> str:
        return f"plant {self.plant} requested termination at t = {self.t:.9g} s"
