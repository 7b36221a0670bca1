"""The master algorithm: build the run state, step plants and controllers, record.

Index: `run_inline`, `run_loop`, `StepPlan`, `RunResult`, `RunState`, `make_run_state`, `Part`.

`run_inline(scenario)` reads as DESIGN.md's data flow. Before step 0 it resolves the
FMUs and controllers, checks the wiring, instantiates everything and opens the
trace. Then, for each macro step k (t_k = k h, integer ns, never summed):

1. events due at k set unconnected plant inputs (their Y slots) and tunable
   parameters;
2. links whose source is a plant take the plant outputs at t_k (push);
3. controllers, in topological order over zero-delay connections: links into
   the controller release what is due at t_k, the controller steps if k is a
   multiple of its period (else its outputs hold), links out of it push;
4. links into plants release; the divergence check (NaN, inf, scenario
   limits) and the record at t_k;
5. plants step from t_k to t_k + h: Jacobi
   (every plant reads the outputs of t_k) or Gauss-Seidel (in order, each
   reading the outputs its predecessors just produced).

A zero-delay connection is a buffer copy (an index into Y); a link with a
delay of d steps gives a value sent at t_{k-d}. Everything a run changes lives
in `RunState`; the Scenario and the Wiring are never modified.
"""

from __future__ import annotations

import functools
import inspect
import json
import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from . import stops
from .controller import exception_text, user_frame
from .errors import ControllerError, Diverged, FMUError, cut
from .fmu import FMUInstance
from .links import LinkBank, make_links
from .native import fast_module
from .profile import Profile, phase
from .profile import active as profile_active
from .scenario import Scenario
from .stepper import PlantStepper
from .trace import StepRecorder, TextRecorder, TraceWriter
from .wiring import ControllerWiring, System, Wiring, build_wiring, check_start_values, resolve_system

log = logging.getLogger("cosim.run")


@dataclass
class RunResult:
    """How a run ended."""

    status: str               # complete | diverged | interrupted
    steps: int                # macro steps taken
    sim_time: float           # s
    wall_time: float          # s
    trace_path: str | None
    message: str = ""

    @property
    def real_time_factor(self) -> float:
        return self.sim_time / self.wall_time if self.wall_time > 0 else float("inf")


@dataclass(frozen=True)
class Part:
    """The instances one process runs: everything inline, one station in a node."""

    node: str
    plants: frozenset[str]
    controllers: frozenset[str]

    @classmethod
    def everything(cls, scenario: Scenario) -> "Part":
        return cls("main", frozenset(p.name for p in scenario.plants),
                   frozenset(c.name for c in scenario.controllers))

    def has(self, instance: str) -> bool:
        return instance in self.plants or instance in self.controllers


@dataclass
class RunState:
    """Everything that changes during a run (the Scenario never does).

    `links[i]` is the run state of link i of the wiring as this process sees it:
    a `cosim.links.Link` where the link's receiver runs (in-process, or fed from
    the network), a sender stub where only its source runs, None elsewhere.
    """

    Y: np.ndarray
    k: int = 0
    links: list = field(default_factory=list)
    plants: list[FMUInstance] = field(default_factory=list)
    controllers: list = field(default_factory=list)


def make_run_state(scenario: Scenario, system: System, wiring: Wiring, *, part: Part | None = None,
                   links: list | None = None) -> RunState:
    """Size every buffer and instantiate this part's FMUs and links, before step 0."""
    part = part or Part.everything(scenario)
    state = RunState(Y=wiring.initial.copy())
    h_ns = scenario.run.h_ns
    state.links = links if links is not None else make_links(wiring, h_ns)
    stop = scenario.run.stop_ns * 1e-9
    try:
        with phase("instantiate FMUs"):
            for pw in wiring.plants:
                if pw.name not in part.plants:
                    continue
                inst = FMUInstance(system.plants[pw.name], pw.name)
                state.plants.append(inst)
                inst.setup(dict(pw.start_values), start_time=0.0, stop_time=stop)
                # outputs are written straight into Y by the FMU
                inst.bind(pw.in_vrs, pw.out_vrs, y=state.Y[pw.out_start:pw.out_start + len(pw.out_vrs)],
                          typed=pw.typed, Y=state.Y)
            _propagate_initial_outputs(state, wiring, [pw for pw in wiring.plants if pw.name in part.plants])
    except BaseException as exc:
        for inst in state.plants:
            inst.close()
        if isinstance(exc, FMUError):   # an FMU refused a start value: name the parameter at its file:line
            check_start_values(scenario, system, wiring)
        raise
    state.controllers = [system.controllers[cw.name] for cw in wiring.controllers if cw.name in part.controllers]
    return state


def _propagate_initial_outputs(state: RunState, wiring: Wiring, plant_wiring: list) -> None:
    """Give every plant the outputs of the plants it reads before step 0.

    After initialisation a plant's direct-feedthrough outputs (a contact force
    from a position input) were computed from its inputs' start values. Its
    inputs fed by zero-delay connections from other plants are set to their
    sources' initial outputs, in as many passes as there are plants (a chain
    settles), so that step 0 starts consistent. Inputs fed by controllers or
    links keep their start values until the controllers and links first run.
    """
    from_plant = np.zeros(wiring.n_slots, dtype=bool)
    for pw in wiring.plants:
        from_plant[pw.out_start:pw.out_start + len(pw.out_vrs)] = True
    rows = [(inst, pw, np.flatnonzero(from_plant[pw.in_idx])) for inst, pw in zip(state.plants, plant_wiring)]
    rows = [(inst, pw, sel) for inst, pw, sel in rows if sel.size]
    for _ in range(len(state.plants)):
        for inst, pw, sel in rows:
            inst.read_inputs()
            inst.u[sel] = state.Y[pw.in_idx[sel]]
            inst.write_inputs()
            inst.read_outputs()


def trace_metadata(scenario: Scenario) -> dict[str, str]:
    """The ``cosim`` metadata record of a run's trace."""
    return {"scenario": scenario.text, "effective_scenario": scenario.effective,
            "overrides": json.dumps(list(scenario.overrides)), "scenario_file": str(scenario.file),
            "seed": str(scenario.run.seed),
            "h_ns": str(scenario.run.h_ns), "stop_ns": str(scenario.run.stop_ns),
            "algorithm": scenario.run.algorithm, "mode": scenario.run.mode}


def _divergence(slot: int, Y: np.ndarray, wiring: Wiring) -> str:
    """What the divergence check (cosim/_stepper.c) found at Y[slot], for the message."""
    name, value = wiring.slot_names[slot], float(Y[slot])
    if np.isfinite(value):
        i = int(np.flatnonzero(wiring.limit_idx == slot)[0])
        name += f" (limit [{wiring.limit_lo[i]:g}, {wiring.limit_hi[i]:g}])"
    return f"{name} = {value:g}"


def _controller_where(sc: Scenario, name: str) -> str:
    """file:line of a controller in the scenario."""
    index = next((i for i, c in enumerate(sc.controllers) if c.name == name), None)
    return sc.where("controllers", index) if index is not None else f"controller {name!r}"


def _step_raised(sc: Scenario, name: str, ctrl, t: float, exc: Exception) -> ControllerError:
    """The error for an exception in a controller's step(): controller, time, exception, the user's line."""
    try:
        source = inspect.getsourcefile(type(ctrl)) or ""
    except TypeError:
        source = ""
    ctype = next((c.type for c in sc.controllers if c.name == name), type(ctrl).__name__)
    frame = user_frame(exc, prefer=source).rstrip(": ")
    return ControllerError(f"controller {name!r} ({ctype}) raised {exception_text(exc)} in step() at "
                           f"t = {t:.9g} s" + (f" ({frame})" if frame else ""),
                           where=_controller_where(sc, name),
                           fix="define it as def step(self, t, inputs):" if isinstance(exc, TypeError) and not frame
                           else "fix the controller; cosim --debug run ... shows the full traceback")


def _bad_output(sc: Scenario, name: str, t: float, what: str) -> ControllerError:
    return ControllerError(f"controller {name!r}: {what} at t = {t:.9g} s", where=_controller_where(sc, name),
                           fix="step() returns a dict with one entry per output port: a float for a port of "
                               "size 1, a 1-D array of the port's size otherwise (docs/controllers.md)")


def _store_checked(sc: Scenario, row: "_ControllerRow", result, Y: np.ndarray, t: float) -> None:
    """Store a step's outputs the fast path could not: the values `_check_outputs` accepts (a size-1
    port may get a 1-element array), or raise ControllerError naming the output."""
    _check_outputs(sc, row.cw.name, row.outs, result, t)
    try:
        for name, start, size in row.outs:
            Y[start:start + size] = np.reshape(np.asarray(result[name], dtype=float), size)
    except Exception as exc:
        raise _bad_output(sc, row.cw.name, t, f"step() returned outputs cosim cannot store ({exc})") from exc


def _check_outputs(sc: Scenario, name: str, outs: list[tuple[str, int, int]], result, t: float) -> None:
    """Raise ControllerError if `result` is not {port: value} for exactly the declared output ports."""
    if not isinstance(result, Mapping):
        raise _bad_output(sc, name, t, f"step() returned {cut(repr(result), 60)}, not a dict"
                          + (" (no return statement?)" if result is None else ""))
    declared = [n for n, _, _ in outs]
    missing = [n for n in declared if n not in result]
    extra = [str(n) for n in result if n not in declared]
    if missing or extra:
        raise _bad_output(sc, name, t, "step() returned "
                          + "; ".join(([f"no output {', '.join(map(repr, missing))}"] if missing else [])
                                      + ([f"undeclared output(s) {', '.join(map(repr, extra))}"] if extra else []))
                          + f" (declared outputs: {', '.join(declared) or 'none'})")
    for port, _, size in outs:
        value = result[port]
        if isinstance(value, (str, bytes, bool)) or value is None:
            raise _bad_output(sc, name, t, f"output {port!r} is {cut(repr(value), 60)}, not a number")
        shape = np.shape(value)
        if size == 1 and shape not in ((), (1,)):
            raise _bad_output(sc, name, t, f"output {port!r} has shape {shape}; the port has size 1 (a float)")
        if size > 1 and shape != (size,):
            raise _bad_output(sc, name, t, f"output {port!r} has shape {shape}; the port has size {size} "
                                           f"(a 1-D array of {size})")
        try:
            np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise _bad_output(sc, name, t, f"output {port!r} is {cut(repr(value), 60)}, not a number") from None


def run_inline(
    scenario: Scenario,
    *,
    out: str | None = None,
    record: bool = True,
    progress: Callable[[int, int], None] | None = None,
    system: System | None = None,
) -> RunResult:
    """Run a scenario in this one process and write its trace.

    The parameters are `cosim.runner.run`'s (the entry point that chooses the mode and
    calls this for inline runs); raises `Diverged` (after finishing the trace) if a
    signal diverged.
    """
    system = system or resolve_system(scenario)
    wiring = build_wiring(scenario, system)
    trace_path = out or scenario.record.path
    state = make_run_state(scenario, system, wiring)
    try:
        if not record:
            return run_loop(scenario, wiring, state, writer=None, progress=progress)
        with phase("open the trace"):
            writer = TraceWriter(trace_path, metadata=trace_metadata(scenario))
        with writer:
            return run_loop(scenario, wiring, state, writer=writer, progress=progress)
    finally:
        for inst in state.plants:
            inst.close()


def run_loop(sc: Scenario, wiring: Wiring, state: RunState, *, writer: TraceWriter | None,
             progress: Callable[[int, int], None] | None = None, part: Part | None = None,
             pace: Callable[[int], None] | None = None) -> RunResult:
    """The step loop over one part (inline: everything), from step 0 to the last.

    `pace(k)`, if given, is called at the start of every step (realtime mode
    sleeps there until the step's wall time and records its lateness). A pace
    with an ``idle_work`` attribute (`cosim.node.Pacer`) gets the trace writing
    to do while it waits: the loop records through a deferred `StepRecorder`
    and sets ``pace.idle_work`` to its ``drain``. With a `cosim.profile` active,
    the loop runs on timed wrappers of the same callables.
    """
    plan = StepPlan.build(sc, wiring, state, part=part or Part.everything(sc), writer=writer, pace=pace,
                          profile=profile_active())
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # divergence is reported, not warned
        return _run_loop(sc, wiring, state, plan, progress=progress)


@dataclass
class _ControllerRow:
    """What the step loop needs of one controller, resolved before step 0."""

    cw: ControllerWiring
    ctrl: object
    period: int                          # cw.period
    call: object                         # cosim/_fast.c's controller_call set-up: gathers the inputs
                                         # into the dict handed to step() (vector inputs are views of a
                                         # buffer), calls step (ctrl.step or its timed wrapper), stores
                                         # the outputs into Y
    outs: list                           # (port, Y start, size)
    releases: list                       # (link release, Y view): links into the controller
    pushes: list                         # (link push, sample view or buffer, Y indices or None): links out of it
    in_links: list                       # the link index of each of `releases`
    out_links: list                      # ... and of `pushes`


@dataclass
class StepPlan:
    """Everything the step loop runs on, built once before step 0 (`StepPlan.build`).

    The loop itself only indexes these tables. Link pushes and releases, the plant
    step and the recorder are the callables the loop calls: the objects' own
    methods, or timed wrappers of them when a `cosim.profile.Profile` is active.
    """

    controllers: list[_ControllerRow]
    plant_pushes: list                   # (push, sample view or buffer, Y indices or None): from a plant
    plant_releases: list                 # (release, Y view): links into plants
    const_events: list                   # (step, slot, value), sorted
    param_events: list                   # (step, plant, variable, value), sorted
    plants_by_name: dict
    stepper: PlantStepper
    step_plants: Callable
    check: Callable
    step_ref: object
    check_in_step: bool                  # the divergence check runs inside the plant step call
    recorder: StepRecorder | None
    record: Callable | None
    record_texts: list                   # TextRecorder.record of each local plant with String/Binary outputs
    pace: Callable | None
    profile: Profile | None
    foxglove: Callable | None = None     # writes Foxglove's frames and scene when the loop ends (cosim.foxglove)
    bank: LinkBank | None = None         # the constant-delay links, from step 1 on (`start_bank`)
    banked: frozenset = frozenset()      # their link indices
    stretch: Callable | None = None      # PlantStepper.stretch where steps with nothing but the plants exist
    work_periods: tuple = ()             # a step that is a multiple of one of these has work (controllers, record)
    bank_push: Callable | None = None    # bank.push, or its timed wrapper
    bank_release: Callable | None = None
    plant_push_links: list = field(default_factory=list)      # the link index of each of `plant_pushes`
    plant_release_links: list = field(default_factory=list)   # ... and of `plant_releases`

    def start_bank(self) -> tuple[Callable, Callable]:
        """From this step on the bank's links are pushed and released in C: drop them from the Python
        tables and hand their state to the bank (`cosim.links.LinkBank`); its release and push calls."""
        def keep(entries, link_ids):
            return [e for e, li in zip(entries, link_ids) if li not in self.banked]

        for row in self.controllers:
            row.releases, row.pushes = keep(row.releases, row.in_links), keep(row.pushes, row.out_links)
        self.plant_pushes = keep(self.plant_pushes, self.plant_push_links)
        self.plant_releases = keep(self.plant_releases, self.plant_release_links)
        self.bank.adopt()
        return self.bank_release, self.bank_push

    def _bank_links(self, links: list, wiring: Wiring, Y: np.ndarray, profile: Profile | None) -> None:
        """The bank of the links this plan both pushes and releases that `LinkBank.eligible` takes."""
        senders = {li: 1 for li in self.plant_push_links}
        for row in self.controllers:
            senders.update({li: row.cw.period for li in row.out_links})
        released = set(self.plant_release_links).union(*(row.in_links for row in self.controllers))
        chosen = [li for li in sorted(senders) if li in released and LinkBank.eligible(links[li])]
        if not chosen:
            return
        lw = wiring.links
        self.banked = frozenset(chosen)
        self.bank = LinkBank([links[li] for li in chosen], [lw[li].src_idx for li in chosen],
                             [Y[lw[li].out_start:lw[li].out_stop] for li in chosen],
                             [senders[li] for li in chosen], Y)
        self.bank_push, self.bank_release = self.bank.push, self.bank.release
        if profile is not None:
            self.bank_push = profile.timed("links", self.bank_push)
            self.bank_release = profile.timed("links", self.bank_release)

    @classmethod
    def build(cls, sc: Scenario, wiring: Wiring, state: RunState, *, part: Part, writer: TraceWriter | None,
              pace, profile: Profile | None) -> "StepPlan":
        Y, links, link_w = state.Y, state.links, wiring.links

        def push(i: int):
            link = links[i]
            return link.push if profile is None else profile.timed(getattr(link, "profile_push", "links"), link.push)

        def release(i: int):
            link = links[i]
            return (link.release if profile is None
                    else profile.timed(getattr(link, "profile_release", "links"), link.release))

        def y_view(lw):
            return Y[lw.out_start:lw.out_stop]     # the value and its record fields (Link.release)

        def source(lw):
            """(sample, idx): a view of the link's Y slots, made once, where they are contiguous (idx None);
            else a buffer the loop gathers Y[idx] into before each push. A push copies its sample."""
            src = np.asarray(lw.src_idx)
            if src.size and np.array_equal(src, np.arange(src[0], src[0] + src.size)):
                return Y[int(src[0]):int(src[0]) + src.size], None
            return np.empty(src.size), src

        local_pw = [pw for pw in wiring.plants if pw.name in part.plants]
        local_index = {pw.name: i for i, pw in enumerate(local_pw)}
        order = [local_index[wiring.plants[i].name] for i in wiring.plant_order if wiring.plants[i].name in part.plants]
        stepper = PlantStepper(state.plants, [pw.in_idx for pw in local_pw], Y, order=order,
                               gauss_seidel=sc.run.algorithm == "gauss-seidel",
                               limits=(wiring.limit_idx, wiring.limit_lo, wiring.limit_hi),
                               trace=str(writer.path) if writer is not None and pace is None else None)
        # with nothing recorded between the check and the step, the C step call does the check
        check_in_step = writer is None
        step_plants, check, step_ref = stepper.fast_path(check_first=check_in_step)
        fast = fast_module()
        rows = []
        for cw, ctrl in zip([cw for cw in wiring.controllers if cw.name in part.controllers], state.controllers):
            idx = np.concatenate([np.asarray(i, dtype=np.intp) for _, i, _ in cw.inputs] or
                                 [np.zeros(0, dtype=np.intp)])
            buf = np.empty(len(idx))
            inputs, scalar_names, scalar_at, at = {}, [], [], 0
            only_scalars = all(scalar for *_, scalar in cw.inputs)
            for name, i, scalar in cw.inputs:      # a vector input is a view of buf: set once, here
                inputs[name] = 0.0 if scalar else buf[at:at + len(i)]
                if scalar:   # read from Y itself when there is nothing to gather, else from buf
                    scalar_names.append(name)
                    scalar_at.append(int(i[0]) if only_scalars else at)
                at += len(i)
            step = ctrl.step if profile is None else profile.timed(f"controller {cw.name}", ctrl.step)
            outs = list(cw.outputs)
            call = fast.controller_call_new(step, inputs, Y, None if only_scalars else idx, buf, tuple(scalar_names),
                                            tuple(scalar_at), tuple(n for n, _, _ in outs),
                                            tuple(int(start) for _, start, _ in outs),
                                            tuple(int(size) for _, _, size in outs), cw.name)
            rows.append(_ControllerRow(
                cw, ctrl, cw.period, call, outs,
                [(release(li), y_view(link_w[li])) for li in cw.in_links],
                [(push(li), *source(link_w[li])) for li in cw.out_links],
                list(cw.in_links), list(cw.out_links)))
        recorder = record = foxglove = None
        record_texts = []
        if writer is not None:
            channels = []
            for ch in wiring.channels:
                if part.has(ch.owner):
                    cid, template = writer.add_channel(ch.topic, ch.fields, ch.sizes, ch.units, kinds=ch.kinds)
                    channels.append((cid, template, ch.idx))
            for tc in wiring.text_channels:
                if part.has(tc.owner):
                    inst = next(p for p in state.plants if p.name == tc.owner)
                    rec = TextRecorder(writer, tc.topic, tc.fields, tc.types, functools.partial(inst.read_texts,
                                                                                                tc.fields))
                    record_texts.append(rec.record if profile is None else profile.timed("recording", rec.record))
            recorder = StepRecorder(writer, channels, deferred=hasattr(pace, "idle_work"))
            record = recorder.record if profile is None else profile.timed("recording", recorder.record)
            if recorder.deferred:
                pace.idle_work = recorder.drain if profile is None else profile.timed("recording", recorder.drain)
            if sc.record.frames_rate:
                from .foxglove import attach
                foxglove = attach(sc, wiring, state.plants, writer, recorder)
                if foxglove is not None and profile is not None:
                    foxglove = profile.timed("foxglove frames", foxglove)
        if profile is not None:
            step_plants = profile.timed("plants", step_plants)
            if pace is not None:
                pace = profile.timed("pace" if hasattr(pace, "idle_work") else "transport wait", pace)
        plant_push_links = [i for i in wiring.plant_links if link_w[i].source in part.plants]
        plant_release_links = [i for i in wiring.plant_in_links if link_w[i].consumer in part.plants]
        plan = cls(
            controllers=rows,
            plant_pushes=[(push(i), *source(link_w[i])) for i in plant_push_links],
            plant_releases=[(release(i), y_view(link_w[i])) for i in plant_release_links],
            plant_push_links=plant_push_links, plant_release_links=plant_release_links,
            const_events=list(wiring.const_events),
            param_events=[ev for ev in wiring.param_events if ev[1] in part.plants],
            plants_by_name={p.name: p for p in state.plants},
            stepper=stepper, step_plants=step_plants, check=check, step_ref=step_ref, check_in_step=check_in_step,
            recorder=recorder, record=record, record_texts=record_texts, pace=pace, profile=profile,
            foxglove=foxglove)
        plan._bank_links(links, wiring, Y, profile)
        plan._find_stretches(wiring, record is not None, profile)
        return plan

    def _find_stretches(self, wiring: Wiring, recording: bool, profile: Profile | None) -> None:
        """Whether the loop may hand stretches of steps at which only the plants step to C
        (`PlantStepper.stretch`): an inline run (no pace) whose links, if any, all act at
        controller steps; then every step but a multiple of a controller's period or the
        recording's, an event's and the last is one."""
        if (self.pace is not None or self.bank is not None or self.plant_pushes or self.plant_releases
                or any(row.releases for row in self.controllers)):
            return
        periods = {row.period for row in self.controllers} | ({wiring.record_every} if recording else set())
        if 1 in periods:        # every step has work
            return
        self.work_periods = tuple(sorted(periods))
        self.stretch = (self.stepper.stretch if profile is None
                        else profile.timed("plants", self.stepper.stretch))


#: the most steps one stretch call makes (cosim_step_stretch): a Ctrl-C and the progress line
#: wait for at most this many plant steps
_STRETCH_MAX = 64


def _next_work_step(k: int, last: int, periods: tuple, next_const: int, next_param: int) -> int:
    """The first step after k at which the loop has more to do than check Y and step the plants
    (a multiple of a controller's or the recording's period, an event's step, the last), or
    k + 1 + `_STRETCH_MAX`. Events: their next step, -1 if none."""
    w = min(last, k + 1 + _STRETCH_MAX)
    for p in periods:
        w = min(w, (k // p + 1) * p)
    for event in (next_const, next_param):
        if 0 <= event < w:
            w = event
    return w


def _run_loop(sc: Scenario, wiring: Wiring, state: RunState, plan: StepPlan, *, progress) -> RunResult:
    """docs/architecture.md, "One step", over the tables of `plan`."""
    recorder = plan.recorder
    trace_path = str(recorder.writer.path) if recorder is not None else None
    Y = state.Y
    n_steps, h_ns = sc.run.n_steps, sc.run.h_ns
    h = h_ns * 1e-9
    pace, record, every = plan.pace, plan.record, wiring.record_every
    step_plants, check, step_ref = plan.step_plants, plan.check, plan.step_ref
    check_in_step = plan.check_in_step
    const_events, param_events = plan.const_events, plan.param_events
    next_const = const_events[0][0] if const_events else -1
    next_param = param_events[0][0] if param_events else -1
    bad = -1  # the Y slot that failed the divergence check
    gather = Y.take          # the ndarray method itself: np.take adds two Python calls
    call_controller = fast_module().controller_call
    t_wall0 = time.perf_counter()
    next_progress = t_wall0 + 0.25
    status, message, k = "complete", "", 0
    last = n_steps           # the last step recorded (earlier if a plant requests termination)
    bank_from = 1 if plan.bank is not None else -1      # step 0 releases and pushes each link in Python
    bank_release = bank_push = None
    stretch, work_periods = plan.stretch, plan.work_periods
    k = -1
    try:
        while k < n_steps:
            k += 1
            t = k * h
            if pace is not None:
                pace(k)
            if k == bank_from:
                bank_release, bank_push = plan.start_bank()
            if bank_release is not None:    # the constant-delay links' arrivals of step k (LinkBank)
                bank_release(k)
            # 1. events
            while k == next_const:
                _, slot, value = const_events.pop(0)
                Y[slot] = value
                next_const = const_events[0][0] if const_events else -1
            # 2. plant-sourced links take the outputs of t_k
            for push, sample, idx in plan.plant_pushes:
                if idx is not None:
                    gather(idx, out=sample)
                push(k, sample)
            # 3. controllers
            for row in plan.controllers:
                for release, out_view in row.releases:
                    release(k, out_view)
                if k % row.period:
                    continue
                try:   # gather, step, store (cosim/_fast.c); the first result comes back to be checked
                    result = call_controller(row.call, t, k < row.period)
                except Exception as exc:
                    raise _step_raised(sc, row.cw.name, row.ctrl, t, exc) from exc
                if result is not row.call:   # the first call's result, or outputs C could not store
                    _store_checked(sc, row, result, Y, t)
                for push, sample, idx in row.pushes:
                    if idx is not None:
                        gather(idx, out=sample)
                    push(k, sample)
            if bank_push is not None:       # every sender's value of step k is in Y now
                bank_push(k)
            # links into plants release what is due at t_k (before the record, which shows it)
            for release, out_view in plan.plant_releases:
                release(k, out_view)
            # 4. divergence check and record
            if (not check_in_step or k == last) and (bad := check(step_ref)) >= 0:
                break
            if record is not None and k % every == 0:
                wall_ns = time.time_ns()
                record(k * h_ns, Y, wall_ns)
                for record_text in plan.record_texts:
                    record_text(k * h_ns, wall_ns)
            if progress is not None and k & 63 == 0:
                now_w = time.perf_counter()
                if now_w >= next_progress:
                    progress(k, n_steps)
                    next_progress = now_w + 0.25
            if k == last:
                break
            # 5. plants step from t_k to t_k + h
            while k == next_param:
                _, plant, var, value = param_events.pop(0)
                plan.plants_by_name[plant].set_value(var, value)
                next_param = param_events[0][0] if param_events else -1
            failed = step_plants(step_ref, t, h)
            if stretch is not None and failed == -1:
                # the steps after k that have only 4's check and 5, up to the next with work: one C call
                w = _next_work_step(k, last, work_periods, next_const, next_param)
                if w > k + 1:
                    done = stretch(step_ref, k + 1, w - k - 1, h)
                    if done == -1:
                        k = w - 1
                    else:
                        failed, k = done
                        t = k * h
                    if progress is not None and (now_w := time.perf_counter()) >= next_progress:
                        progress(k, n_steps)
                        next_progress = now_w + 0.25
            if failed != -1:
                if failed <= -2:
                    bad = -2 - failed
                    break
                ended = plan.stepper.failed(failed, t, h)
                if ended is not None:       # a plant asked to end the run: complete, up to its time
                    message = ended.message()
                    if not ended.stepped:
                        break
                    last = k + 1            # record the outputs of the finished step, then stop
    except KeyboardInterrupt:
        if stretch is not None:     # a Ctrl-C during a stretch raises as it returns, before k is set
            k = max(k, plan.stepper.stretched())
        status, message = "interrupted", f"interrupted by {stops.stopped_by()} at t = {k * h:.9g} s"
    finally:
        state.k = k     # the steps done, also when a step raised (a distributed part reports them)
        if plan.bank is not None:
            plan.bank.restore()
        if recorder is not None:
            recorder.finish()
        if plan.foxglove is not None:
            plan.foxglove()
    wall = time.perf_counter() - t_wall0
    for name, n in plan.stepper.events().items():   # FMI 3.0: detected and said, not acted on
        log.warning("plant %s set eventHandlingNeeded in %d doStep(s); cosim instantiates without event mode, "
                    "so the FMU handled its events inside doStep", name, n)
    if plan.profile is not None:
        plan.profile.loop_wall += wall
        plan.profile.steps += k
    if bad >= 0:
        status, message = "diverged", f"{_divergence(bad, Y, wiring)} at t = {k * h:.9g} s"
    if progress is not None:
        progress(k, n_steps)
    result = RunResult(status, k, k * h, wall, trace_path, message)
    if recorder is not None:
        recorder.writer.set_status(status, message=message, steps=str(k), t_end_ns=str(k * h_ns))
    if status == "diverged":
        exc = Diverged(f"the run diverged: {message}", where=sc.file,
                       fix="check gains, delays and limits" + (f"; the trace up to that step is {trace_path}"
                                                                 if trace_path else ""))
        exc.result = result
        raise exc
    if status == "interrupted":
        raise KeyboardInterrupt
    return result
