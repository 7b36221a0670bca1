"""The `cosim` command.

Index: `main`, and one ``_cmd_<name>(args) -> int`` per subcommand.

Only this module prints, configures logging and maps errors to exit codes:
0 success, 1 a claim of `cosim report` failed, 2 a user error (`CosimError`: bad scenario, unknown variable,
missing FMU, vanished peer), 3 a diverged run, 128 + the signal for a stopped one (130 Ctrl-C,
143 SIGTERM, 129 SIGHUP).
Tracebacks only with --debug.
Heavy imports (fmpy, zenoh, pinocchio) happen inside the commands that need
them, so ``cosim --help`` is instant.

Examples::

    cosim run scenarios/admittance_1dof.yaml
    cosim run scenarios/admittance_1dof.yaml --set controllers.adm.parameters.corrected=true
    cosim check scenarios/admittance_1dof.yaml
    cosim run system.ssp --set run.step=0.001
    cosim export scenarios/admittance_1dof.yaml --ssp plants.ssp
    cosim fmu list
    cosim controllers
    cosim controllers admittance
    cosim fmu build mass1d --out mass1d.fmu
    cosim fmu info mass1d
    cosim trace info traces/admittance_1dof.mcap
    cosim trace export traces/admittance_1dof.mcap --csv out/
    cosim trace info traces/quickstart.mcap --signal mass.x --signal adm.F
    cosim trace plot traces/quickstart.mcap --signal mass.x --signal mass.F_b --png x.png
    cosim trace diff inline.mcap lockstep.mcap
    cosim plot traces/sweep/summary.csv --x 'connections[0].delay,connections[1].delay' --y 'track rms'
    cosim trace recover traces/teleop_1dof.mcap
    cosim report scenarios/seed00*.yaml --out docs/reproduction/
    cosim sweep scenarios/teleop_1dof.yaml --signal slave.x \\
        --vary 'connections[0].delay,connections[1].delay=0.005,0.02,0.05'
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys
import time
from pathlib import Path

from . import __version__, stops
from .errors import CosimError, os_problem, percent

# One BLAS thread per process unless the user says otherwise: cosim's matrices are at most
# about 6 x 6, and OpenBLAS's threads only contend with the run's own processes for the
# cores (scipy's expm in seed 002 ran 6 x slower with both cores busy). Set before any
# command imports numpy; node processes inherit it.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def _progress_printer():
    """A one-line progress bar on stderr, shown for runs longer than a second."""
    t0 = time.perf_counter()
    shown = [False]

    def show(k: int, n: int) -> None:
        elapsed = time.perf_counter() - t0
        if not sys.stderr.isatty() or (elapsed < 1.0 and not shown[0]):
            return
        shown[0] = True
        frac = k / n if n else 1.0
        bar = "#" * int(30 * frac)
        eta = elapsed / frac - elapsed if frac > 0 else 0.0
        sys.stderr.write(f"\r[{bar:<30}] {100 * frac:5.1f}%  step {k}/{n}  eta {eta:5.1f} s ")
        if k >= n:
            sys.stderr.write("\n")
        sys.stderr.flush()

    def done() -> None:
        if shown[0]:
            sys.stderr.write("\n")

    show.done = done
    return show


def _print_summary(result, extra: str = "") -> None:
    print(f"status:           {result.status}" + (f" ({result.message})" if result.message else ""))
    print(f"steps:            {result.steps}")
    print(f"simulated time:   {result.sim_time:.6g} s")
    print(f"wall time:        {result.wall_time:.3f} s")
    print(f"real-time factor: {result.real_time_factor:.1f}")
    print(f"trace:            {result.trace_path or '(not recorded)'}")
    for line in _realtime_lines(getattr(result, "info", {}), result.steps):
        print(line)
    if extra:
        print(extra)


def _realtime_lines(info: dict[str, str], steps: int) -> list[str]:
    """One line per process of a realtime run: its step lateness and deadline misses.

    A process's miss share is its misses over its own paced steps (traces written before
    ``paced_steps`` was recorded: over the run's steps).
    """
    def us(key: str) -> str:
        value = float(info[key])
        return f"{value * 1e6:.0f} us" if value < 1e-3 else f"{value * 1e3:.3g} ms"

    lines = []
    for node in sorted({k.rpartition(".")[0] for k in info if k.endswith(".deadline_misses")}):
        misses = int(info[f"{node}.deadline_misses"])
        paced = int(info.get(f"{node}.paced_steps", steps))
        lines.append(f"realtime {node + ':':9s} step lateness p50 {us(f'{node}.lateness_p50_s')}, "
                     f"p99 {us(f'{node}.lateness_p99_s')}, max {us(f'{node}.lateness_max_s')}; "
                     f"{misses} deadline miss{'' if misses == 1 else 'es'} in {paced} steps "
                     f"({percent(misses / max(paced, 1))})"
                     + (f"; {info[f'{node}.scheduling']}" if info.get(f"{node}.scheduling", "normal") != "normal"
                        else ""))
    return lines


def _print_metrics(verdict) -> None:
    """`cosim run`'s lines of a scenario's metrics (`cosim.metrics.Verdict`), one per value."""
    if verdict is None:
        return
    print("metrics:")
    for key, value in verdict.values.items():
        unit = verdict.units.get(key, "")
        print(f"  {key:34s} {value:12.6g}" + (f" {unit}" if unit else ""))
    for note in verdict.notes:
        print(f"  {note}")


def _cmd_run(args) -> int:
    from .errors import Diverged, status_info
    from .metrics import judge_run
    from .profile import Profile, activate, format_profile, phase, process_age_s
    from .runner import run
    from .scenario import check_output_path, load_scenario

    profile = None
    if args.profile:
        profile = Profile()
        profile.add_startup("python start-up and imports", process_age_s())
        activate(profile)
    _use_credentials(args, node=False)
    with phase("load the scenario"):
        scenario = load_scenario(args.scenario, overrides=args.set)
    if not args.no_record:   # before anything is built: a trace that cannot be written is a message now
        check_output_path(args.out or scenario.record.path,
                          where="--out" if args.out else scenario.where("record", "path"))
    progress = None if args.no_progress else _progress_printer()

    def show_profile(result) -> None:
        if profile is None:
            return
        profiles = {"orchestrator": profile.as_dict(), **(getattr(result, "profiles", None) or {})}
        for node, prof in profiles.items():
            for line in format_profile(node, prof):
                print(line)

    try:
        result = run(scenario, out=args.out, record=not args.no_record, progress=progress, profile=profile,
                     connect=args.connect, listen=args.listen, remote=args.remote, run_id=args.run,
                     announce=lambda text: print(text, file=sys.stderr, flush=True))
    except Diverged as exc:
        if progress:
            progress.done()
        print(f"error: {exc.message()}", file=sys.stderr)
        if getattr(exc, "result", None):
            _print_summary(exc.result)
            _print_metrics(judge_run(scenario, exc.result))
            show_profile(exc.result)
        return exc.exit_code
    except KeyboardInterrupt:
        if progress:
            progress.done()
        trace = "" if args.no_record else f"; the trace so far is {args.out or scenario.record.path}, " \
                                             "marked interrupted"
        print(f"interrupted by {stops.stopped_by()}{trace}", file=sys.stderr)
        return stops.exit_code()
    if progress:
        progress.done()
    verdict = judge_run(scenario, result)      # a growing run becomes `unstable`
    _print_summary(result)
    _print_metrics(verdict)
    if scenario.metrics and args.no_record:
        print("metrics:          (not judged: --no-record leaves no trace to judge)")
    show_profile(result)
    if result.status == "late" and args.strict_realtime:
        return 4
    return status_info(result.status).exit_code


def _cmd_node(args) -> int:
    from .node import run_node
    from .scenario import load_scenario

    _use_credentials(args, node=True)
    scenario = load_scenario(args.scenario, overrides=args.set)

    def report(text: str) -> None:   # a node on another host is never silent: what it does, as it does it
        print(f"cosim node {args.station}: {text}", file=sys.stderr, flush=True)

    return run_node(scenario, node=args.station, run_id=args.run, connect=args.connect, listen=args.listen,
                    record=not args.no_record, profile=args.profile, part_dir=args.part_dir, report=report)


def _cmd_export(args) -> int:
    from .scenario import load_scenario
    from .ssp_export import export_ssp

    scenario = load_scenario(args.scenario, overrides=args.set)
    left = export_ssp(scenario, args.ssp)
    print(f"{args.ssp}: {len(scenario.plants)} plant(s) as SSP components")
    for item in left:
        print(f"  left out: {item}")
    return 0


def _cmd_check(args) -> int:
    from .scenario import check_output_path, load_scenario

    scenario = load_scenario(args.scenario, overrides=args.set)
    check_output_path(scenario.record.path, where=scenario.where("record", "path"), writable=False)
    from .wiring import build_wiring, check_start_values, resolve_system   # after the file's own checks

    system = resolve_system(scenario)
    wiring = build_wiring(scenario, system)
    check_start_values(scenario, system, wiring)
    print(f"{args.scenario}: ok")
    print(f"  {len(scenario.plants)} plant(s), {len(scenario.controllers)} controller(s), "
          f"{len(scenario.connections)} connection(s) of which {len(wiring.links)} with a link")
    print(f"  {scenario.run.n_steps} steps of {scenario.run.h_ns / 1e6:g} ms, {scenario.run.algorithm}, "
          f"mode {scenario.run.mode}, seed {scenario.run.seed}")
    for lw in wiring.links:
        print(f"  link {lw.name}: lookahead {lw.lookahead} step(s)")
    set_by_event = {str(ev.target) for ev in scenario.events}
    for cw in wiring.controllers:
        ctrl = system.controllers[cw.name]
        print(f"  controller {cw.name}: in {_ports_text(ctrl.inputs)}; out {_ports_text(ctrl.outputs)}")
        # elements of a partly connected vector input read 0: say so, the user can see if that is meant
        unfed = [wiring.slot_names[i] for port, idx, _ in cw.inputs for i in idx
                 if wiring.slot_names[i].startswith(f"{cw.name}.{port}")]
        unfed = [n for n in unfed if n not in set_by_event and n.partition("[")[0] not in set_by_event]
        if unfed:
            print(f"    note: {', '.join(unfed)} fed by no connection or event (read 0)")
    return 0


def _ports_text(ports) -> str:
    """``x [m], F[3] [N]``: each port with its size (if not 1) and unit."""
    return ", ".join(f"{p.name}{f'[{p.size}]' if p.size > 1 else ''} [{'/'.join(dict.fromkeys(p.units())) or '-'}]"
                     for p in ports) or "-"


def _build_options(args) -> dict[str, str]:
    opts = {}
    if getattr(args, "model", None):
        opts["model"] = args.model
    if getattr(args, "urdf", None):
        opts["urdf"] = args.urdf
    for item in getattr(args, "option", None) or []:
        k, sep, v = item.partition("=")
        if not sep:
            raise CosimError(f"--option {item!r} is not KEY=VALUE", fix="for example --option model=puma560")
        opts[k] = v
    return opts


def _cmd_fmu_list(args) -> int:
    from fmpy import read_model_description

    from .build import fmu_source_dir, project_fmus

    for name in project_fmus():
        md = read_model_description(str(fmu_source_dir(name) / "modelDescription.xml"))
        print(f"{name:20s} {md.description or ''}")
    return 0


def _cmd_fmu_build(args) -> int:
    from fmpy.validation import validate_fmu

    from .build import build_fmu

    built = build_fmu(args.name, options=_build_options(args), out=args.out)
    target = args.out or built.fmu_path
    problems = validate_fmu(str(target))
    print(f"built {args.name} -> {target}")
    if problems:
        print("fmpy.validation found problems:", *problems, sep="\n  ")
        return 2
    print("fmpy.validation: no problems")
    return 0


def _cmd_fmu_info(args) -> int:
    from .fmu import locate

    info = locate(args.fmu, options=_build_options(args))
    print(f"{info.model_name} (FMI {info.fmi_version}, co-simulation, identifier {info.model_identifier})")
    print(f"source: {info.source}")
    rows = [("name", "causality", "variability", "type", "unit", "start", "description")]
    for v in info.variables:
        rows.append((v.name, v.causality, v.variability, v.type, v.unit or "-", v.start if v.start is not None
                     else "-", v.description))
    widths = [max(len(str(r[i])) for r in rows) for i in range(6)]
    for r in rows:
        print("  " + "  ".join(str(c).ljust(w) for c, w in zip(r[:6], widths)) + "  " + r[6])
    return 0


def _cmd_controllers(args) -> int:
    from .controller import ControllerTypeError, registered, resolve_controller

    names = registered()
    if args.name is None:
        for name, target in sorted(names.items()):
            try:
                doc = (resolve_controller(name).__doc__ or "").strip().splitlines()
                first = doc[0] if doc else ""
            except ControllerTypeError as exc:   # a missing optional dependency: list the others
                first = f"(unavailable: {exc})"
            print(f"  {name:22s} {first}  ({target})")
        print("details: cosim controllers NAME; a class of your own: type: module:Class")
        return 0
    try:
        cls = resolve_controller(args.name)
    except ControllerTypeError as exc:
        raise CosimError(str(exc), fix=exc.fix) from None
    doc = (cls.__doc__ or "").strip().splitlines()
    target = names.get(args.name, args.name)
    print(f"{args.name}{'' if target == args.name else f' ({target})'}: {doc[0] if doc else ''}")
    print("parameters:")
    for p in cls.parameters:
        default = "required" if p.default is None else f"default {p.default!r}"
        limits = f" (range: {p.range_text()})" if p.range_text() else ""
        print(f"  {p.name:22s} {default:34s} [{p.unit or '-'}]  {p.description}{limits}")
    return 0


def _cmd_trace_info(args) -> int:
    from .errors import REALTIME_STATUS_KEYS
    from .metrics import judge_trace
    from .trace import trace_info

    info = trace_info(args.file)
    print(f"{'trace:':15s}{info.path}")
    print(f"{'status:':15s}{info.status}" + ("" if info.readable_to_end else " (part of the file cannot be read: it ends mid-record, "
                                                                 "or a chunk is damaged)"))
    st = info.metadata.get("cosim.status", {})
    if st.get("message"):
        print(f"{'message:':15s}{st['message']}")
    if info.start_ns is not None:
        print(f"{'span:':15s}{info.start_ns / 1e9:.6g} s .. {info.end_ns / 1e9:.6g} s")
    # the rest of the status record: steps, run id and nodes of a distributed run, realtime figures
    for key, value in st.items():
        if key not in ("status", "message", "messages") and not key.endswith(REALTIME_STATUS_KEYS):
            print(f"{key + ':':15s}{value}" if len(key) < 14 else f"{key}: {value}")
    for line in _realtime_lines(st, int(st.get("steps", 0))):
        print(line)
    meta = info.metadata.get("cosim", {})
    for key in ("scenario_file", "overrides", "seed", "h_ns", "stop_ns", "algorithm", "mode", "started",
                "versions"):
        if key in meta:
            print(f"{key + ':':15s}{meta[key]}")
    print("channels:")
    for topic, ch in sorted(info.channels.items()):
        print(f"  {topic:40s} {ch.count:8d} messages  " + (ch.foxglove or f"fields: {', '.join(ch.fields)}"))
    for line in _link_lines(args.file, info):
        print(line)
    verdict = judge_trace(args.file, info=info)
    if verdict is not None and verdict.unstable and info.status in ("complete", "late"):
        print(f"{'verdict:':15s}unstable ({verdict.unstable})")
    _print_metrics(verdict)
    if args.signal:
        from .metrics import summarize

        print("signals (vectors by their norm):")
        for sig, stats in summarize(args.file, args.signal, info=info).items():
            print(f"  {sig:30s} final {stats['final']:12.6g}  peak |.| {stats['peak']:12.6g}  "
                  f"rms {stats['rms']:12.6g}  {stats['unit']}")
    return 0


def _link_lines(path: str, info) -> list[str]:
    """`cosim trace info`'s lines on what each link did (`cosim.metrics.link_report`)."""
    from .metrics import link_report

    def ms(ns) -> str:
        return "-" if ns is None else f"{ns * 1e-6:.4g}"

    lines = []
    for r in link_report(path, info=info):
        if "delivered" in r:
            text = (f"  {r['topic']}: {r['delivered']} samples delivered, delay min/p50/p99/max "
                    + "/".join(ms(r[f"delay_{q}_ns"]) for q in ("min", "p50", "p99", "max")) + " ms")
            if "loss_share" in r:
                text += f"; lost {100 * r['loss_share']:.3g} %, longest burst {r['longest_burst']}"
        else:
            text = (f"  {r['topic']}: {r['messages']} messages, latency from step 1 p50/p99/max "
                    + "/".join(ms(r[f"latency_{q}_ns"]) for q in ("p50", "p99", "max")) + " ms")
        lines.append(text)
    return ["links:"] + lines if lines else []


def _tolerance(text: str) -> float:
    """--tol: a finite, non-negative number."""
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not (0.0 <= value < float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r} is not a relative tolerance (a number >= 0, e.g. 1e-12)")
    return value


def _cmd_trace_diff(args) -> int:
    from .metrics import compare_traces
    from .trace import trace_info

    rows = compare_traces(args.a, args.b, args.signal)
    if not rows:
        raise CosimError(f"{args.a} and {args.b} share no channel field: nothing to compare",
                         fix="compare two runs of one scenario (cosim trace info lists a trace's channels)")
    tol = args.tol

    def differs(r) -> bool:     # beyond --tol times the field's largest magnitude (NaN always differs)
        return not r["max_abs"] <= tol * r["scale"]

    unpaired = [r for r in rows if r["samples"] == 0]
    differing = [r for r in rows if r["samples"] and differs(r)]
    for r in rows:
        if r["samples"] == 0:
            print(f"  {r['topic'] + '.' + r['field']:50s} no common sample times")
        elif args.all or differs(r) or (r["max_abs"] != 0.0 and not tol):
            where = f"at t = {r['t']:.6g} s" if r["t"] is not None else ""
            rel = f", {r['max_abs'] / r['scale']:.3g} of its largest |value|" if r["scale"] > 0 else ""
            print(f"  {r['topic'] + '.' + r['field']:50s} max |a - b| {r['max_abs']:12.6g} {r['unit']:8s} "
                  f"{where}{rel}  ({r['samples']} common samples)")
    agreeing = len(rows) - len(differing) - len(unpaired)
    spans = [trace_info(f) for f in (args.a, args.b)]
    if (spans[0].start_ns, spans[0].end_ns) != (spans[1].start_ns, spans[1].end_ns):
        a, b = ("-" if i.start_ns is None else f"{i.start_ns / 1e9:.6g} .. {i.end_ns / 1e9:.6g} s" for i in spans)
        print(f"note: A spans {a}, B {b}: compared at their common sample times only")
    within = f"within {tol:g} x their largest |value|" if tol else "identical"
    print(f"{agreeing} of {len(rows)} fields {within} at the common sample times"
          + ("" if differing or unpaired else ": the traces agree"))
    if len(unpaired) == len(rows):
        raise CosimError(f"{args.a} and {args.b} have no sample time in common",
                         fix="compare runs with the same step (run.step) and record.every")
    return 1 if (differing or unpaired) and args.exit_code else 0


def _cmd_trace_plot(args) -> int:
    from .plot import plot_signals

    out = args.png or str(Path(args.files[0]).with_suffix(".png"))
    plot_signals(args.files, args.signal, out=out, start_s=args.t_from, end_s=args.t_to, overlay=args.overlay,
                 xy=[_pair(text, "--xy") for text in args.xy])
    print(f"wrote {out}")
    return 0


def _pair(text: str, option: str) -> tuple[str, str]:
    """``A,B`` -> (A, B) for --xy."""
    a, sep, b = text.partition(",")
    if not sep or not a.strip() or not b.strip() or "," in b:
        raise CosimError(f"{option} {text!r} is not A,B", fix=f"for example {option} robot.p[1],robot.p[2]")
    return a.strip(), b.strip()


def _mark(text: str) -> tuple[float, str]:
    """--mark X[=LABEL]: a finite number and its legend label."""
    value, _, label = text.partition("=")
    try:
        x = float(value)
    except ValueError:
        x = float("nan")
    if not math.isfinite(x):
        raise CosimError(f"--mark {text!r}: {value!r} is not a finite number", fix="for example --mark '0.0131=limit'")
    return x, label or f"x = {x:g}"


def _cmd_plot(args) -> int:
    from .plot import plot_map, plot_summary, read_summary, split_pair, summary_metrics

    summary = read_summary(args.summary)
    out = args.png or str(Path(args.summary).with_name(Path(args.summary).stem + "_plot.png"))
    if args.map:
        if not args.z:
            raise CosimError("--map needs --z METRIC", fix="for example --map 'connections[0].delay,Kv' --z 'track rms'")
        x, y = split_pair(summary, args.map, option="--map")
        plot_map(summary, x, y, args.z, out=out, where=args.where)
    else:
        if args.z:
            raise CosimError("--z is for --map X,Y", fix="give --map X,Y too, or --y METRIC for a line plot")
        x = args.x or (summary.varied[0] if summary.varied else None)
        if x is None:
            raise CosimError(f"{args.summary} has no varied field", fix="give --x COLUMN")
        plot_summary(summary, x, args.y or summary_metrics(summary), out=out, hue=args.hue, where=args.where,
                     marks=[_mark(m) for m in args.mark], logy=args.log_y)
    print(f"wrote {out}")
    return 0


def _cmd_trace_layout(args) -> int:
    from .foxglove import layout_text
    from .scenario import load_scenario
    from .wiring import build_wiring, resolve_system

    scenario = load_scenario(args.scenario, overrides=args.set)
    system = resolve_system(scenario)
    text = layout_text(scenario, build_wiring(scenario, system), system)
    out = Path(args.out or f"{Path(args.scenario).stem}.layout.json")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
    except OSError as exc:
        raise CosimError(f"cannot write {out}: {exc.strerror}", where=str(out),
                         fix="give a writable path with -o") from None
    print(f"wrote {out} (Foxglove: Layouts, Import from file)")
    return 0


def _cmd_trace_export(args) -> int:
    from .trace import export_csv

    files = export_csv(args.file, args.csv)
    for f in files:
        print(f"wrote {f}")
    return 0


def _print_parts(status: str, out, parts) -> None:
    print(f"trace:  {out} ({status})")
    for part in parts:
        cut = f", {part.cut_bytes} bytes past its last whole chunk left out" if part.cut_bytes else ""
        state = ("damaged (a chunk fails its check: the part ends before it)" if part.damaged
                 else "finished " + part.status if part.finished else "unfinished (its process was killed)")
        print(f"  {part.process + ':':14s} {part.messages} messages to t = {(part.end_ns or 0) / 1e9:.6g} s, "
              f"{state}{cut}")


def _cmd_trace_merge(args) -> int:
    from .trace_merge import list_parts, merge_parts

    status, parts = merge_parts(list_parts(args.parts), out=args.out)
    _print_parts(status, args.out, parts)
    return 0


def _cmd_trace_recover(args) -> int:
    from .trace_merge import parts_dir, recover

    status, parts = recover(args.file)
    _print_parts(status, args.file, parts)
    print(f"(assembled from {parts_dir(args.file)}, now removed; a recovered trace is never marked complete)")
    return 0


def _sweep_progress(interval_s: float = 10.0):
    """Progress of a sweep on stderr: a line updated in place on a terminal, else a line each `interval_s`."""
    t0 = time.perf_counter()
    last = [t0]
    ran = [0]

    def show(done: int, total: int, row) -> None:
        now = time.perf_counter()
        if not row.resumed:
            ran[0] += 1
        elapsed = now - t0
        eta = elapsed / ran[0] * (total - done) if ran[0] else 0.0
        text = (f"sweep: {done}/{total} runs done ({100 * done / total:.0f} %), {elapsed:.0f} s elapsed, "
                f"ETA {eta:.0f} s; last: {os.path.basename(row.trace)} {row.status}")
        if sys.stderr.isatty():
            sys.stderr.write(f"\r{text}\033[K" + ("\n" if done == total else ""))
        elif now - last[0] >= interval_s or done == total:
            sys.stderr.write(text + "\n")
            last[0] = now
        sys.stderr.flush()

    return show


def _cmd_sweep(args) -> int:
    from .sweep import format_table, parse_vary, sweep, write_summary_csv, write_summary_parquet

    vary = [parse_vary(v) for v in args.vary]
    if not vary:
        raise CosimError("nothing to vary", fix="give at least one --vary PATH=V1,V2,...")
    if args.plot and not args.signal:
        from .scenario import load_scenario

        if not load_scenario(args.scenario, overrides=args.set).metrics:
            raise CosimError("--plot needs a signal (or a scenario with metrics:)",
                             fix="add --signal INSTANCE.FIELD (repeatable)")
    if args.jobs is not None and args.jobs < 1:
        raise CosimError(f"--jobs {args.jobs}: at least one run at a time", fix="give --jobs 1 or more, "
                         "or leave it out for one per CPU")
    if args.samples is not None and args.samples < 1:
        raise CosimError(f"--samples {args.samples}: at least one point", fix="give --samples 1 or more")
    if args.cluster is None and args.cluster_send_traces:
        raise CosimError("--cluster-send-traces is for a sweep on a cluster", fix="add --cluster tcp://HOST:8786")
    if args.cluster is not None and args.jobs is not None:
        raise CosimError("--jobs is for a sweep on this machine; on a cluster the workers' threads set how many "
                         "runs go at once", fix="leave out --jobs (or --cluster)")
    from .errors import Interrupted

    def write_tables(rows) -> None:
        print(f"wrote {write_summary_csv(rows, args.signal, Path(args.out_dir) / 'summary.csv')}")
        try:
            print(f"wrote {write_summary_parquet(rows, args.signal, Path(args.out_dir) / 'summary.parquet')}")
        except CosimError as exc:
            print(f"summary.parquet not written: {exc.what} ({exc.fix})")

    try:
        rows = sweep(args.scenario, vary=vary, overrides=args.set, signals=args.signal, out_dir=args.out_dir,
                     jobs=args.jobs, samples=args.samples, sample_seed=args.sample_seed, sampling=args.sampling,
                     resume=args.resume, progress=None if args.no_progress else _sweep_progress(),
                     cluster=args.cluster, send_traces=args.cluster_send_traces)
    except Interrupted as exc:     # Ctrl-C: the runs so far, in the table and summary.csv, then 128 + the signal
        print(format_table(exc.rows, args.signal))
        write_tables(exc.rows)
        raise
    print(format_table(rows, args.signal))
    print(f"traces in {args.out_dir}/" + (f" ({sum(r.resumed for r in rows)} of {len(rows)} runs resumed from "
                                          "earlier traces)" if args.resume else ""))
    write_tables(rows)
    if args.plot and any(r.metrics or r.verdict for r in rows):
        from .plot import plot_sweep

        out = Path(args.out_dir) / "sweep.png"      # the figure of cosim plot OUT_DIR/summary.csv
        plot_sweep(Path(args.out_dir) / "summary.csv", out=out)
        print(f"wrote {out}")
    failed = [r for r in rows if r.status == "error"]
    if failed:
        raise CosimError(f"{len(failed)} of {len(rows)} runs failed", where=args.scenario,
                         fix=f"their messages are above and in {Path(args.out_dir) / 'summary.csv'}")
    return 0


def _cmd_report(args) -> int:
    from .report import command_line, make_report

    argv = ["report", *args.scenarios, "--out", args.out] + (["--short"] if args.short else [])
    results = make_report(args.scenarios, out=args.out, short=args.short, traces=args.traces,
                          command=command_line(argv, args.scenarios),
                          progress=lambda line: print(line, file=sys.stderr, flush=True))
    failed = [f"{r.name}: {row.claim}" for r in results for row in r.rows if row.verdict == "fail"]
    for text in failed:
        print(f"{'short run, not judged' if args.short else 'FAIL'}: {text}", file=sys.stderr)
    return 1 if failed and not args.short else 0


def _cmd_analyze_aob_margins(args) -> int:
    import numpy as np

    from controllers import aob_analysis as analysis  # the AOB's own analysis, loaded only here

    try:
        lo, hi, step = (float(x) for x in args.dks.split(":"))
    except ValueError:
        raise CosimError(f"--dks {args.dks!r} is not START:STOP:STEP", fix="for example --dks 0:2000:50")
    if not step > 0 or hi < lo:
        raise CosimError(f"--dks {args.dks!r}: STEP must be positive and STOP >= START",
                         fix="for example --dks 0:2000:50")
    dks = np.arange(lo, hi + step / 2, step)
    delays = None
    if args.delays is not None:
        try:
            d_lo, d_hi, d_step = (int(x) for x in args.delays.split(":"))
        except ValueError:
            raise CosimError(f"--delays {args.delays!r} is not START:STOP:STEP in whole steps", fix="for example --delays 0:10:1")
        if d_step < 1 or d_lo < 0 or d_hi < d_lo or (d_hi - d_lo) // d_step > 1000:
            raise CosimError(f"--delays {args.delays!r}: 0 <= START <= STOP, STEP >= 1, at most 1000 values",
                             fix="for example --delays 0:10:1")
        delays = range(d_lo, d_hi + 1, d_step)
    params = analysis.aob_params_from_scenario(args.scenario, controller=args.controller)
    if args.readings:
        curves = analysis.readings_margins(params, dks)
        for label, rows in curves.items():
            print(f"{label}:\n{analysis.format_margins_table(rows)}\n")
        analysis.plot_margins(curves, args.png, mark_dks=analysis.PAPER_CRITICAL_DKS)
    elif delays is None:
        rows = analysis.aob_margins(params, dks)
        print(analysis.format_margins_table(rows))
        analysis.plot_margins(rows, args.png)
    else:
        mm = analysis.margin_map(params, delays, dks)
        print(analysis.format_margin_map(mm))
        analysis.plot_margin_map(mm, args.png)
    print(f"wrote {args.png}")
    return 0


def _run_id(text: str) -> str:
    """``--run``: a run id that can be part of a Zenoh key (`cosim.transport.check_name`)."""
    from .transport import check_name

    try:
        return check_name(text, what="run id")
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _endpoint(text: str) -> str:
    """``--listen`` / ``--connect``: an endpoint Zenoh's own parser takes."""
    import json

    import zenoh

    try:
        zenoh.Config().insert_json5("connect/endpoints", json.dumps([text]))
    except Exception:           # zenoh.ZError, with the Rust source location in its text
        raise argparse.ArgumentTypeError(f"{text!r} is not a Zenoh endpoint: give PROTOCOL/ADDRESS:PORT, "
                                         "e.g. tcp/10.0.0.2:7447") from None
    return text


def _network_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", type=_endpoint,
                   help="Zenoh endpoint of a peer or router, e.g. tcp/10.0.0.2:7447 (repeatable)")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", type=_endpoint,
                   help="Zenoh endpoint to listen on (default tcp/127.0.0.1:0, a free loopback port)")
    p.add_argument("--secret-file", metavar="FILE",
                   help="the run's secret (cosim secret new FILE; mode 0600): every process of a run started by "
                        "hand on another host is given the same file (default: a new secret per run, or "
                        "$COSIM_RUN_SECRET)")
    p.add_argument("--tls", metavar="DIR",
                   help="mutual TLS on tls/ endpoints with the certificates of cosim certs make DIR (copied to "
                        "every host)")


def _use_credentials(args, *, node: bool) -> None:
    """--secret-file and --tls: this process's (and its children's) credentials (`cosim.run_secret`)."""
    from . import run_secret

    if args.secret_file:
        run_secret.use_secret_file(args.secret_file)
    elif node:       # a node never makes up a secret: it would be refused by every peer
        run_secret.run_secret(create=False)
    if args.tls:
        run_secret.use_tls_dir(args.tls)


def _cmd_secret_new(args) -> int:
    from .run_secret import write_secret_file

    write_secret_file(args.file)
    print(f"wrote a new run secret to {args.file} (mode 0600): pass --secret-file {args.file} to cosim run and "
          "cosim node, and copy the file to every host of the run", file=sys.stderr)
    return 0


def _cmd_certs_make(args) -> int:
    from .run_secret import make_certificates

    paths = make_certificates(args.dir, hosts=args.host, days=args.days)
    print(f"wrote {', '.join(map(str, paths))}: copy {args.dir} to every host of the run and pass --tls "
          f"{args.dir} to cosim run and cosim node, with tls/ endpoints", file=sys.stderr)
    return 0


def _signal_option(p: argparse.ArgumentParser, help_text: str) -> None:
    """The repeatable --signal INSTANCE.FIELD (named as cosim.metrics.signal_channel says)."""
    p.add_argument("--signal", action="append", default=[], metavar="INSTANCE.FIELD", help=help_text)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cosim",
        description="Co-simulation of robot force control and teleoperation: FMU plants, Python "
                    "controllers, delayed links, MCAP traces.\n\n" + __doc__.split("Examples::", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"cosim {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug logs")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("run", help="run a scenario and write its MCAP trace")
    p.add_argument("scenario", help="scenario YAML file")
    p.add_argument("--out", help="trace path (default: the scenario's record.path)")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                   help="override a scenario field, e.g. --set run.stop_time=2 (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-record", action="store_true", help="run without writing a trace")
    p.add_argument("--profile", action="store_true",
                   help="end with the wall time per phase: start-up, plants, each controller, links, recording, "
                        "transport (per process)")
    p.add_argument("--strict-realtime", action="store_true",
                   help="realtime: exit with status 4 if the run ends late (a process missed more than "
                        "run.max_miss_share of its step deadlines)")
    _network_options(p)
    p.add_argument("--remote", action="append", default=[], metavar="STATION",
                   help="lockstep/realtime: do not start this station; it is started by hand with cosim node")
    p.add_argument("--run", type=_run_id, help="run id (default: the scenario name and a random suffix)")
    p.set_defaults(execute=_cmd_run)

    p = sub.add_parser("node", help="run one station or separate controller of a distributed run")
    p.add_argument("scenario")
    p.add_argument("--station", required=True, help="the station (or separate controller) to run")
    p.add_argument("--run", required=True, type=_run_id, help="the run id the orchestrator printed")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                   help="the same overrides as the orchestrator's")
    p.add_argument("--no-record", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--profile", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--part-dir", metavar="DIR",
                   help="folder this node writes its part of the trace to as it runs (the orchestrator gives it; "
                        "default: <the scenario's record.path>.parts)")
    _network_options(p)
    p.set_defaults(execute=_cmd_node)

    secret = sub.add_parser("secret", help="a distributed run's secret").add_subparsers(
        dest="secret_command", metavar="COMMAND")
    p = secret.add_parser("new", help="write a new run secret to FILE (mode 0600), for --secret-file")
    p.add_argument("file")
    p.set_defaults(execute=_cmd_secret_new)

    certs = sub.add_parser("certs", help="certificates of mutual TLS between the hosts of a run").add_subparsers(
        dest="certs_command", metavar="COMMAND")
    p = certs.add_parser("make", help="write a run's CA, certificate and key to DIR (for --tls DIR)")
    p.add_argument("dir")
    p.add_argument("--host", action="append", default=[], metavar="ADDRESS",
                   help="an address or name the hosts are reached at (repeatable; 127.0.0.1 and localhost always)")
    p.add_argument("--days", type=int, default=30, help="validity in days (default 30)")
    p.set_defaults(execute=_cmd_certs_make)

    p = sub.add_parser("check", help="validate a scenario against its FMUs and controllers, run nothing")
    p.add_argument("scenario")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE")
    p.set_defaults(execute=_cmd_check)

    p = sub.add_parser("export", help="write a scenario's plants and their connections as an SSP")
    p.add_argument("scenario")
    p.add_argument("--ssp", required=True, metavar="OUT.ssp", help="the SSP file to write")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE")
    p.set_defaults(execute=_cmd_export)

    p = sub.add_parser("sweep", help="run a scenario over a grid of values and compare the runs")
    p.add_argument("scenario")
    p.add_argument("--vary", action="append", default=[], metavar="PATH[,PATH]=V1,V2,...",
                   help="a field (or several, taking the same value) and its values: a list, START:STOP:STEP, "
                        "or LOW:HIGH with --samples (repeatable: a grid)")
    _signal_option(p, "summarise this signal of every run (final, peak |.|, RMS; summary.csv adds min, max)")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE", help="fixed overrides")
    p.add_argument("--out-dir", default="traces/sweep",
                   help="folder for the runs' traces and summary.csv (one line per run)")
    p.add_argument("--jobs", type=int, default=None, help="parallel runs (default: the number of cores; one at a time for realtime runs)")
    p.add_argument("--plot", action="store_true",
                   help="also plot every --signal's peak and the scenario's metrics against the first --vary "
                        "(a line per value of the others), to OUT_DIR/sweep.png (as cosim plot draws it)")
    p.add_argument("--samples", type=int, default=None, metavar="N",
                   help="N points drawn over the --vary fields (LOW:HIGH bounds or lists) instead of the grid")
    p.add_argument("--sample-seed", type=int, default=0, metavar="S",
                   help="the seed of the --samples draw (apart from the scenario's run.seed; default 0)")
    p.add_argument("--sampling", choices=("lhs", "random"), default="lhs",
                   help="--samples: a Latin hypercube (default) or independent uniform draws")
    p.add_argument("--resume", action="store_true",
                   help="skip runs whose effective scenario already has a finished trace in OUT_DIR")
    p.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
    p.add_argument("--cluster", default=None, metavar="tcp://HOST:8786",
                   help="run on this Dask scheduler's workers (pip install -e '.[cluster]'; docs/cluster.md)")
    p.add_argument("--cluster-send-traces", action="store_true",
                   help="--cluster: each worker sends its trace back (workers without OUT_DIR on a shared path)")
    p.set_defaults(execute=_cmd_sweep)

    p = sub.add_parser("plot", help="plot a sweep's summary: metrics against a varied field, or a heat map")
    p.add_argument("summary", metavar="SUMMARY", help="a sweep's summary.csv or summary.parquet")
    p.add_argument("--x", default=None, metavar="FIELD", help="the x axis (default: the first varied field)")
    p.add_argument("--y", action="append", default=[], metavar="METRIC",
                   help="a metric column, one panel each (repeatable; default: what cosim sweep --plot draws)")
    p.add_argument("--hue", default=None, metavar="FIELD", help="one line per value of this field")
    p.add_argument("--map", default=None, metavar="X,Y", help="a heat map over two varied fields, with --z")
    p.add_argument("--z", default=None, metavar="METRIC", help="the heat map's colour")
    p.add_argument("--where", action="append", default=[], metavar="FIELD=VALUE",
                   help="only the runs with this value (repeatable)")
    p.add_argument("--mark", action="append", default=[], metavar="X[=LABEL]",
                   help="a reference line at x = X, e.g. an analytic limit (repeatable)")
    p.add_argument("--log-y", action="store_true", default=None,
                   help="logarithmic y axes (default: where the values span more than three decades)")
    p.add_argument("--png", default=None, help="output file (default: SUMMARY's folder, <stem>_plot.png)")
    p.set_defaults(execute=_cmd_plot)

    fmu = sub.add_parser("fmu", help="build, list and inspect FMUs").add_subparsers(dest="fmu_command",
                                                                                     metavar="ACTION")
    p = fmu.add_parser("list", help="list the project's source FMUs")
    p.set_defaults(execute=_cmd_fmu_list)
    for name, fn, helptext in (("build", _cmd_fmu_build, "build a project FMU into a standalone .fmu"),
                               ("info", _cmd_fmu_info, "print every variable of an FMU")):
        p = fmu.add_parser(name, help=helptext)
        if name == "build":
            p.add_argument("name", help="project FMU name (cosim fmu list)")
            p.add_argument("--out", help="write the .fmu here (default: only the cache)")
        else:
            p.add_argument("fmu", help="project FMU name or path to an .fmu")
        p.add_argument("--model", help="robot: a built-in model (puma560, d2m2, planar3, hydraulic6)")
        p.add_argument("--urdf", help="robot: a serial URDF file")
        p.add_argument("--option", action="append", metavar="KEY=VALUE", help="other build options")
        p.set_defaults(execute=fn)

    p = sub.add_parser("controllers", help="list the registered controllers, or one controller's parameters")
    p.add_argument("name", nargs="?", default=None, help="a registered name (or module:Class)")
    p.set_defaults(execute=_cmd_controllers)

    trace = sub.add_parser("trace", help="inspect and export MCAP traces").add_subparsers(dest="trace_command",
                                                                                         metavar="ACTION")
    p = trace.add_parser("info", help="channels, message counts, time span, metadata, status")
    p.add_argument("file")
    _signal_option(p, "also print this signal's final, peak and RMS value (repeatable)")
    p.set_defaults(execute=_cmd_trace_info)
    p = trace.add_parser("diff", help="largest difference of every field two traces share")
    p.add_argument("a", metavar="A")
    p.add_argument("b", metavar="B")
    _signal_option(p, "only these signals (repeatable; default: every shared field)")
    p.add_argument("--all", action="store_true", help="also list the identical fields")
    p.add_argument("--exit-code", action="store_true", help="exit with status 1 if any field differs")
    p.add_argument("--tol", type=_tolerance, default=0.0, metavar="REL",
                   help="a field agrees if max |a - b| <= REL x its largest |value| over the run "
                        "(default 0: identical), e.g. --tol 1e-12")
    p.set_defaults(execute=_cmd_trace_diff)
    p = trace.add_parser("plot", help="plot signals of one or more traces against time, to a PNG")
    p.add_argument("files", nargs="+", metavar="FILE", help="traces (several: one line each, to compare)")
    _signal_option(p, "a signal to plot, one panel each (repeatable), e.g. mass.x, dev.p[2] (an element, "
                      "1-based) or /links/master/x/coupling_s/x_m.value")
    p.add_argument("--overlay", action="store_true", help="all --signal in one panel")
    p.add_argument("--xy", action="append", default=[], metavar="A,B",
                   help="a panel of signal B against signal A (scalars or elements; repeatable)")
    p.add_argument("--png", default=None, help="output file (default: the first trace with .png)")
    p.add_argument("--from", dest="t_from", type=float, default=None, metavar="S",
                   help="start of the window, s of simulated time")
    p.add_argument("--to", dest="t_to", type=float, default=None, metavar="S",
                   help="end of the window, s of simulated time")
    p.set_defaults(execute=_cmd_trace_plot)
    p = trace.add_parser("export", help="export a trace, one CSV per channel")
    p.add_argument("file")
    p.add_argument("--csv", required=True, metavar="DIR", help="folder for the CSV files")
    p.set_defaults(execute=_cmd_trace_export)
    p = trace.add_parser("layout", help="write a Foxglove layout for a scenario's traces (3D panel, metric plots)")
    p.add_argument("scenario", help="the scenario whose traces the layout shows")
    p.add_argument("-o", "--out", default=None, metavar="FILE",
                   help="the layout file (default: <scenario stem>.layout.json)")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE", help="the runs' overrides")
    p.set_defaults(execute=_cmd_trace_layout)
    p = trace.add_parser("merge", help="assemble one trace from a distributed run's parts folder (<trace>.parts)")
    p.add_argument("parts", metavar="PARTS_DIR")
    p.add_argument("-o", "--out", required=True, help="the merged trace")
    p.set_defaults(execute=_cmd_trace_merge)
    p = trace.add_parser("recover", help="assemble the trace a killed distributed run left in <TRACE>.parts")
    p.add_argument("file", metavar="TRACE")
    p.set_defaults(execute=_cmd_trace_recover)

    p = sub.add_parser("report", help="run scenarios with a report: section and write the papers' claims "
                                      "against the runs, with figures, as Markdown and HTML")
    p.add_argument("scenarios", nargs="+", help="scenario YAML files, each with a report: section")
    p.add_argument("--out", default="docs/reproduction", help="directory of index.md, index.html and the PNGs")
    p.add_argument("--short", action="store_true",
                   help="shortened runs (each scenario's report.short): a check that the report runs, not of "
                        "the claims (exit 0 whatever they say)")
    p.add_argument("--traces", help="keep the runs' traces in this directory (default: a temporary one)")
    p.set_defaults(execute=_cmd_report)

    analyze = sub.add_parser("analyze", help="controller design analyses").add_subparsers(
        dest="analyze_command", metavar="ANALYSIS")
    p = analyze.add_parser("aob-margins", help="AOB gain/phase margins under a stiffness mismatch "
                                               "(seed 000 eq. 47-57, Fig. 4)")
    p.add_argument("scenario", help="scenario with an aob controller")
    p.add_argument("--dks", default="0:2000:50", help="stiffness mismatch range START:STOP:STEP in N/m")
    p.add_argument("--controller", help="which aob controller (default: the only one)")
    p.add_argument("--delays", metavar="START:STOP:STEP",
                   help="margin map: extra dead time at the plant input in steps of the AOB's period (beyond its "
                        "Td) x the --dks grid; a table and a heat map instead of Fig. 4's curves")
    p.add_argument("--readings", action="store_true",
                   help="Fig. 4's curves for every plausible reading of seed 000's OCR (K2, last Q entry), "
                        "the paper's ~800 N/m marked")
    p.add_argument("--png", default="aob_margins.png", help="plot file")
    p.set_defaults(execute=_cmd_analyze_aob_margins)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `cosim` console script; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.debug else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    execute = getattr(args, "execute", None)
    if execute is None:
        parser.parse_args((argv or sys.argv[1:]) + ["--help"])
        return 2
    try:
        stops.install()          # SIGTERM and SIGHUP stop a run as Ctrl-C does, trace kept
    except ValueError:           # not the main thread (cosim.cli.main called from a thread)
        pass
    try:
        return execute(args)
    except CosimError as exc:
        if args.debug:
            raise
        print(f"error: {exc.message()}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"interrupted by {stops.stopped_by()}", file=sys.stderr)
        return stops.exit_code()
    except BrokenPipeError:   # `cosim ... | head`: the reader is gone, so is the rest of the output
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:    # a path the user gave that the system refuses (a name too long, no permission)
        if args.debug:
            raise
        problem = os_problem(exc)
        print(f"error: {problem.message()}", file=sys.stderr)
        return problem.exit_code


if __name__ == "__main__":
    sys.exit(main())
