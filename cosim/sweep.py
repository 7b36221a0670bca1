"""Parameter sweeps: run a scenario over a grid of overrides and compare.

Index: `parse_vary`, `sweep`, `SweepRow`, `format_table`.

A sweep varies one or more scenario fields (any ``--set`` path; several paths
joined by commas take the same value, e.g. both directions of a master-slave
link). Every combination of the values runs as its own scenario, in parallel
processes, each leaving its trace; the result is one row per run with its
status (complete or diverged, and when) and summary metrics of chosen signals.
"""

from __future__ import annotations

import itertools
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import yaml

from .errors import CosimError


@dataclass
class SweepRow:
    values: dict[str, object]
    status: str
    sim_time: float
    trace: str
    message: str = ""
    metrics: dict[str, dict[str, float]] = field(default_factory=dict)


def parse_vary(text: str) -> tuple[tuple[str, ...], list[object]]:
    """``"a.b,c.d=1,2,3"`` -> (("a.b", "c.d"), [1, 2, 3]); values parsed as YAML."""
    paths, sep, values = text.partition("=")
    if not sep or not paths or not values:
        raise CosimError(f"--vary {text!r} is not PATH[,PATH...]=V1,V2,...",
                         fix="for example --vary 'connections[0].delay,connections[1].delay=0.005,0.01,0.02'")
    return tuple(p.strip() for p in paths.split(",")), [yaml.safe_load(v) for v in values.split(",")]


def _run_one(args) -> SweepRow:
    scenario_path, overrides, values, trace, signals = args
    from .errors import Diverged
    from .metrics import summarize
    from .orchestrator import run
    from .scenario import load_scenario

    scenario = load_scenario(scenario_path, overrides=overrides)
    try:
        result = run(scenario, out=trace)
    except Diverged as exc:
        res = exc.result
        return SweepRow(values, "diverged", res.sim_time, trace, exc.what)
    return SweepRow(values, result.status, result.sim_time, trace, "", summarize(trace, signals))


def sweep(scenario_path: str, *, vary: Sequence[tuple[tuple[str, ...], list[object]]],
          overrides: Sequence[str] = (), signals: Sequence[str] = (), out_dir: str = "traces/sweep",
          jobs: int | None = None) -> list[SweepRow]:
    """Run every combination of the varied values; return one row per run, in grid order."""
    from .scenario import load_scenario
    from .wiring import build_wiring, resolve_system

    # check the base scenario and every override path once, before starting anything
    grid = list(itertools.product(*[values for _, values in vary]))
    jobs_args = []
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    for i, combo in enumerate(grid):
        sets = list(overrides)
        values = {}
        for (paths, _), v in zip(vary, combo):
            values[",".join(paths)] = v
            sets += [f"{p}={yaml.safe_dump(v, default_flow_style=True).strip().removesuffix('...').strip()}"
                     for p in paths]
        if i == 0:
            sc = load_scenario(scenario_path, overrides=sets)
            _check_signals(build_wiring(sc, resolve_system(sc)), signals, where=scenario_path)
        jobs_args.append((scenario_path, tuple(sets), values, os.path.join(out_dir, f"run{i:03d}.mcap"),
                          tuple(signals)))
    with ProcessPoolExecutor(max_workers=jobs or os.cpu_count() or 1) as pool:
        return list(pool.map(_run_one, jobs_args))


def _check_signals(wiring, signals: Sequence[str], *, where: str) -> None:
    """Raise the CosimError a trace would, before any run, for a signal the runs will not record."""
    from .metrics import signal_channel
    from .trace import ChannelInfo, TraceInfo

    recorded = TraceInfo(where, {ch.topic: ChannelInfo(ch.topic, fields=list(ch.fields)) for ch in wiring.channels},
                         {}, "", True)
    for sig in signals:
        signal_channel(recorded, sig)


def format_table(rows: Sequence[SweepRow], signals: Sequence[str]) -> str:
    """A text table: the varied values, status, and final/peak of every signal."""
    if not rows:
        return "(no runs)"
    keys = list(rows[0].values)
    header = keys + ["status", "t_end"] + [f"{s} {m}" for s in signals for m in ("final", "peak")]
    lines = [header]
    for r in rows:
        cells = [f"{r.values[k]:g}" if isinstance(r.values[k], float) else str(r.values[k]) for k in keys]
        cells += [r.status, f"{r.sim_time:g}"]
        for s in signals:
            m = r.metrics.get(s)
            cells += [f"{m['final']:.4g}", f"{m['peak']:.4g}"] if m else ["-", "-"]
        lines.append(cells)
    widths = [max(len(str(line[i])) for line in lines) for i in range(len(header))]
    return "\n".join("  ".join(str(c).rjust(w) for c, w in zip(line, widths)) for line in lines)
