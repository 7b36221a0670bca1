"""Parameter sweeps: run a scenario over a grid of overrides and compare.

Index: `parse_vary`, `Range`, `sample_points`, `sweep`, `SweepRow`, `format_table`,
`write_summary_csv`, `write_summary_parquet`, `summary_table`, `verdict_columns`, `run_label`,
`realtime_figures`, `REALTIME_COLUMNS`, `REUSABLE`.

A sweep varies one or more scenario fields (any ``--set`` path; several paths
joined by commas take the same value, e.g. both directions of a master-slave
link). Every combination of the values runs as its own scenario, in parallel
processes or on a Dask cluster's workers (`cosim.cluster`), each leaving its trace; the result is one row per run with its
status (a run status of `cosim.errors.STATUSES` and when it stopped, or error: a
run that could not start or failed, with its message; the sweep goes on) and
summary metrics of chosen
signals. `write_summary_csv` writes the rows next to the traces (one line per
run), for pandas or MATLAB, and `write_summary_parquet` the same table typed.

Values are lists, ranges ``a:b:step`` or, with ``samples``, bounds ``a:b`` drawn from by
a seeded Latin hypercube or uniform random sample (`sample_points`). Every run's trace
holds its effective scenario (the document after its overrides) and the overrides;
with ``resume`` a point whose effective scenario already has a trace that ended by
itself (`REUSABLE`) in the folder is not run again.
"""

from __future__ import annotations

import csv
import itertools
import multiprocessing
import math
import os
import re
import signal
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import yaml

from .errors import CosimError, Interrupted, percent


@dataclass
class SweepRow:
    """One run of a sweep.

    Attributes
    ----------
    values : dict
        The varied values, keyed by the ``--vary`` paths as given (comma-joined).
    status : str
        ``complete``, ``diverged``, ``error`` (the run failed to start or run),
        ``interrupted`` (Ctrl-C) or ``not run`` (Ctrl-C before it started).
    sim_time : float
        Simulated time at which the run stopped, s.
    trace : str
        The run's trace path (absent for ``error`` before the run and ``not run``).
    message : str
        Why it diverged, failed or stopped; "" for a complete run.
    metrics : dict
        `cosim.metrics.summarize` of the sweep's signals, also for a diverged run.
    realtime : dict
        Realtime runs: the worst process's ``lateness_p99_s`` and ``miss_share`` (deadline
        misses over its paced steps) and the ``deadline_misses`` of all processes; {} otherwise.
    verdict : dict
        The scenario's ``metrics:`` (`cosim.metrics.Verdict.values`: ``"<metric> <quantity>"``
        -> value); {} if it has none. A growing run's status is ``unstable``.
    resumed : bool
        True if the row was read from an earlier sweep's trace (``resume``), not run.
    """

    values: dict[str, object]
    status: str
    sim_time: float
    trace: str
    message: str = ""
    metrics: dict[str, dict[str, float]] = field(default_factory=dict)
    realtime: dict[str, float] = field(default_factory=dict)
    verdict: dict[str, float] = field(default_factory=dict)
    resumed: bool = False


#: the realtime columns of a sweep's table and summary.csv, in order
REALTIME_COLUMNS = ("lateness_p99_s", "deadline_misses", "miss_share")


def realtime_figures(info: dict[str, str]) -> dict[str, float]:
    """The worst lateness and miss share over a realtime run's processes (its status-record ``info``)."""
    nodes = {k.rpartition(".")[0] for k in info if k.endswith(".deadline_misses")}
    if not nodes:
        return {}
    misses = {n: int(info[f"{n}.deadline_misses"]) for n in nodes}
    paced = {n: max(int(info.get(f"{n}.paced_steps", 1)), 1) for n in nodes}
    return {"lateness_p99_s": max(float(info[f"{n}.lateness_p99_s"]) for n in nodes),
            "deadline_misses": float(sum(misses.values())),
            "miss_share": max(misses[n] / paced[n] for n in nodes)}


@dataclass(frozen=True)
class Range:
    """``--vary PATH=LOW:HIGH``: the bounds a sample draws from (``--samples``)."""

    low: float
    high: float


#: the most runs one sweep makes: a grid's points (the product of its --vary lists) or --samples
MAX_RUNS = 100_000

_RANGE = re.compile(r"^\s*([-+.\deE]+)\s*:\s*([-+.\deE]+)\s*(?::\s*([-+.\deE]+)\s*)?$")


def _range_values(text: str, low: float, high: float, step: float) -> list[float]:
    """``a:b:step`` -> a, a + step, ..., b (b included when it is on the grid), each rounded to 12 digits."""
    if not step > 0 or high < low:
        raise CosimError(f"--vary {text!r}: a range is START:STOP:STEP with STEP > 0 and STOP >= START",
                         fix="for example --vary 'connections[0].delay=0:0.05:0.005'")
    n = int((high - low) / step * (1 + 1e-12) + 1e-9)
    if n >= MAX_RUNS:
        raise CosimError(f"--vary {text!r}: {n + 1} values", fix=f"give a larger STEP (at most {MAX_RUNS} runs)")
    return [float(f"{low + i * step:.12g}") for i in range(n + 1)]


def parse_vary(text: str) -> tuple[tuple[str, ...], list[object] | Range]:
    """``"a.b,c.d=1,2,3"`` -> (("a.b", "c.d"), [1, 2, 3]); ``=0:0.05:0.01`` a range, ``=0:0.05`` bounds.

    The values are read as the items of one YAML flow sequence, so a value may be
    a mapping or a list with commas of its own:
    ``connections[0].link.loss={model: bernoulli, p: 0.1},{model: gilbert_elliott, p: 0.01, r: 0.25}``.
    ``START:STOP:STEP`` is START, START + STEP, ... up to STOP (included when on the grid);
    ``LOW:HIGH`` is a `Range` for ``--samples``.
    """
    paths, sep, values = text.partition("=")
    fix = "for example --vary 'connections[0].delay,connections[1].delay=0.005,0.01,0.02'"
    if not sep or not paths.strip() or not values.strip():
        raise CosimError(f"--vary {text!r} is not PATH[,PATH...]=V1,V2,...", fix=fix)
    names = tuple(p.strip() for p in paths.split(","))
    if m := _RANGE.match(values):
        try:
            low, high, step = (float(g) if g is not None else None for g in m.groups())
            if not all(math.isfinite(x) for x in (low, high, step) if x is not None):
                raise ValueError
        except ValueError:
            raise CosimError(f"--vary {text!r}: {values!r} is not a range of finite numbers",
                             fix="START:STOP:STEP, e.g. 0:0.05:0.005, or LOW:HIGH with --samples") from None
        if step is None:
            if not high > low:
                raise CosimError(f"--vary {text!r}: LOW:HIGH with HIGH > LOW", fix="for example 0.005:0.02")
            return names, Range(low, high)
        return names, _range_values(text, low, high, step)
    from .scenario import yaml_value    # the loader --set uses: 1e-05 is a float, as in a scenario file

    try:
        parsed = yaml_value(f"[{values}]")
    except yaml.YAMLError as exc:
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise CosimError(f"--vary {text!r}: the values are not a comma-separated YAML list ({problem})",
                         fix="quote the whole option and close every {...} and [...]; " + fix) from None
    if not isinstance(parsed, list) or not parsed or any(v is None for v in parsed):
        raise CosimError(f"--vary {text!r}: an empty value", fix=fix)
    return names, parsed


def sample_points(vary: Sequence[tuple[tuple[str, ...], list[object] | Range]], *, n: int, seed: int,
                  method: str = "lhs") -> list[tuple[object, ...]]:
    """`n` points drawn over the varied fields: a `Range` uniformly in [low, high), a list one of its values.

    Parameters
    ----------
    vary : sequence of (paths, values)
        `parse_vary` results.
    n : int
        Number of points (>= 1).
    seed : int
        The sample's seed (not the scenario's ``run.seed``): the same seed, the same points.
    method : str
        ``"lhs"``: a Latin hypercube (scipy.stats.qmc.LatinHypercube: each field's range cut
        into n equal strata, one point in each); ``"random"``: independent uniform draws.

    Returns
    -------
    list of tuple
        One value per varied field, per point.
    """
    if method == "lhs":
        from scipy.stats import qmc

        u = qmc.LatinHypercube(d=len(vary), seed=seed).random(n)
    else:
        import numpy as np

        u = np.random.default_rng(seed).random((n, len(vary)))
    points = []
    for row in u:
        point = []
        for (_, values), x in zip(vary, row):
            if isinstance(values, Range):
                point.append(float(values.low + x * (values.high - values.low)))
            else:
                point.append(values[min(int(x * len(values)), len(values) - 1)])
        points.append(tuple(point))
    return points


def _format_value(v: object) -> str:
    """A varied value as a table cell and a file name part: 0.02, true, {model: bernoulli, p: 0.1}."""
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, str)):
        return str(v)
    return _yaml_text(v)


def _yaml_text(v: object) -> str:
    """A varied value as exact YAML for ``--set`` (floats keep every digit: 1e-05, 1000.0)."""
    return yaml.safe_dump(v, default_flow_style=True, width=10 ** 6).strip().removesuffix("...").strip()


def _short(paths: str) -> str:
    """The last name of the first of comma-joined paths: ``connections[0].link.jitter,...`` -> ``jitter``."""
    return re.split(r"[.\[\]]+", paths.split(",")[0].strip().strip("]"))[-1]


def run_label(row: SweepRow) -> str:
    """A legend label for a run: ``Md=1, Kd=100`` (and its status if not complete)."""
    text = ", ".join(f"{_short(k)}={_format_value(v)}" for k, v in row.values.items())
    return text + ("" if row.status == "complete" else f" ({row.status})")


def _trace_name(i: int, vary, combo) -> str:
    """``run003_delay-0.02_Kv-20000.mcap``: the index, then each varied field's last name and value."""
    parts = [f"run{i:03d}"]
    for (paths, _), v in zip(vary, combo):
        name = _short(paths[0])
        parts.append(re.sub(r"[^A-Za-z0-9.+-]+", "-", f"{name}-{_format_value(v)}").strip("-")[:40])
    return "_".join(parts) + ".mcap"


_STOPPED = False   # in a worker: Ctrl-C was pressed, start no further run


def _worker_init() -> None:
    """In each worker: remember a Ctrl-C, so that a run already queued to it is not started."""
    def on_sigint(signum, frame):
        global _STOPPED
        _STOPPED = True
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, on_sigint)


def _run_one(args) -> SweepRow:
    """Run one grid point in a worker; never raises for what the run itself does."""
    scenario_path, overrides, values, trace, signals = args
    from .errors import CosimError, Diverged
    from .metrics import judge_run, summarize
    from .runner import run
    from .scenario import load_scenario

    if _STOPPED:
        return SweepRow(values, "not run", 0.0, trace, "")
    try:
        scenario = load_scenario(scenario_path, overrides=overrides)
        result = run(scenario, out=trace)
    except Diverged as exc:
        res = getattr(exc, "result", None)
        row = SweepRow(values, "diverged", res.sim_time if res else 0.0, trace, exc.what)
        result = res
    except KeyboardInterrupt:      # Ctrl-C: the orchestrator marked the trace interrupted
        from .trace import trace_info

        try:
            status = trace_info(trace).metadata.get("cosim.status", {})
        except CosimError:
            status = {}
        # no metrics: reading the trace back would hold up the Ctrl-C
        return SweepRow(values, "interrupted", int(status.get("t_end_ns", 0)) * 1e-9, trace,
                        status.get("message") or "interrupted by the user")
    except CosimError as exc:     # e.g. an FMU that refuses this grid point's parameters
        # only the text crosses the process boundary (not every CosimError pickles)
        return SweepRow(values, "error", 0.0, trace, exc.message())
    else:
        row = SweepRow(values, result.status, result.sim_time, trace, result.message,
                       realtime=realtime_figures(getattr(result, "info", {})))
    try:                           # a diverged run's trace up to the step it stopped is summarised too
        row.metrics = summarize(trace, signals)
        verdict = judge_run(scenario, result) if result is not None else None
        if verdict is not None:
            row.verdict = verdict.values
            if result.status == "unstable":
                row.status, row.message = result.status, result.message
    except (CosimError, OSError, ValueError, IndexError) as exc:
        row.message = (row.message + "; " if row.message else "") + f"no metrics: {exc}"
    return row


#: Trace statuses a run ended by itself with: ``resume`` takes such a trace as the run's result
#: (a diverged run diverges again; ``unstable`` is a ``complete`` trace judged by its metrics).
REUSABLE = ("complete", "late", "diverged")


def _finished_traces(out_dir: str) -> dict[str, str]:
    """Effective-scenario SHA-256 -> path of every trace in `out_dir` that ended by itself (`REUSABLE`)."""
    import hashlib

    from .trace import trace_info

    found: dict[str, str] = {}
    for path in sorted(Path(out_dir).glob("*.mcap")):
        try:
            info = trace_info(path)
        except CosimError:
            continue
        effective = info.metadata.get("cosim", {}).get("effective_scenario")
        if effective and info.status in REUSABLE:
            found.setdefault(hashlib.sha256(effective.encode()).hexdigest(), str(path))
    return found


def _resumed_row(scenario, values: dict, trace: str, signals: Sequence[str]) -> SweepRow:
    """The row of a run an earlier sweep did: its status, end, metrics and verdict read from its trace."""
    from .metrics import evaluate_metrics, summarize
    from .trace import trace_info

    info = trace_info(trace)
    st = info.metadata.get("cosim.status", {})
    t_end = int(st["t_end_ns"]) * 1e-9 if "t_end_ns" in st else int(st.get("steps", 0)) * scenario.h
    row = SweepRow(values, info.status, t_end, trace, st.get("message", ""), realtime=realtime_figures(st),
                   resumed=True)
    row.metrics = summarize(trace, signals, info=info)
    if scenario.metrics:
        verdict = evaluate_metrics(scenario, trace, info=info)
        row.verdict = verdict.values
        if verdict.unstable and row.status in ("complete", "late"):
            row.status = "unstable"
            row.message = "; ".join(filter(None, [row.message, verdict.unstable]))
    return row


def sweep(scenario_path: str, *, vary: Sequence[tuple[tuple[str, ...], list[object] | Range]],
          overrides: Sequence[str] = (), signals: Sequence[str] = (), out_dir: str = "traces/sweep",
          jobs: int | None = None, samples: int | None = None, sample_seed: int = 0, sampling: str = "lhs",
          resume: bool = False, progress: Callable[[int, int, SweepRow], None] | None = None,
          cluster=None, send_traces: bool = False) -> list[SweepRow]:
    """Run every combination of the varied values, or `samples` points; return one row per run, in order.

    Parameters
    ----------
    scenario_path : str
        The scenario file.
    vary : sequence of (paths, values)
        `parse_vary` results; the grid is their product, the last one varying fastest.
    overrides : sequence of str
        Fixed ``PATH=VALUE`` overrides, applied before the varied ones.
    signals : sequence of str
        Signals to summarise per run (`cosim.metrics.signal_channel` names).
    out_dir : str
        Folder of the traces (created).
    jobs : int, optional
        Parallel runs (default: the number of CPUs; one at a time for realtime runs, which
        would otherwise compete for the CPUs whose timing they measure).
    samples : int, optional
        Instead of the grid, this many points drawn by `sample_points` (`Range` bounds or lists).
    sample_seed : int
        The sample's seed (apart from the scenario's ``run.seed``).
    sampling : str
        ``"lhs"`` (Latin hypercube) or ``"random"``.
    resume : bool
        Skip a point whose effective scenario (its SHA-256) already has a trace in `out_dir`
        that ended by itself (`REUSABLE`); its row is read from that trace (``resumed``).
    progress : callable, optional
        ``progress(done, total, row)`` as each run finishes (resumed ones first), in this process.
    cluster : str or distributed.Client, optional
        Run on this Dask cluster (a scheduler address, `cosim.cluster.connect`, or a connected
        client) instead of local processes (`jobs` is then unused); the same runs, rows and traces.
    send_traces : bool
        On a cluster: each worker sends its trace back to be written in `out_dir` (for workers
        that do not share the folder); otherwise the workers write into `out_dir` (absolute) itself.

    Every point's scenario is loaded (and so checked), and its controllers' and plants'
    parameters checked (`cosim.wiring.check_controller_parameters`,
    `cosim.wiring.check_plant_parameters`: each FMU is located once), before any run starts,
    so a value the scenario, a controller or an FMU's declared range rejects fails at once.
    A run that diverges, or that fails in its worker (a controller's `reset` refusing its
    parameters, an FMU refusing a value mid-run), is a row with status ``diverged`` or
    ``error`` and its message; the other runs go on. Traces are
    ``<out_dir>/run<i>_<field>-<value>....mcap``.

    Raises
    ------
    CosimError
        The scenario, an override or a grid point is invalid, or a signal is not recorded.
    """
    client = None
    if isinstance(cluster, str):       # a wrong address fails at once, before the points are loaded
        from .cluster import connect

        client = cluster = connect(cluster)
    try:
        jobs_args, scenarios = _points(scenario_path, vary, overrides, signals, out_dir,
                                       samples=samples, sample_seed=sample_seed, sampling=sampling)
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        rows: list[SweepRow | None] = [None] * len(jobs_args)
        done = 0
        if resume:
            finished = _finished_traces(out_dir)
            for i, (sc, args) in enumerate(zip(scenarios, jobs_args)):
                if sc.effective_sha256 in finished:
                    rows[i] = _resumed_row(sc, args[2], finished[sc.effective_sha256], signals)
                    done += 1
                    if progress is not None:
                        progress(done, len(rows), rows[i])
        todo = [i for i, r in enumerate(rows) if r is None]
        if not todo:
            return rows
        if cluster is None:
            if jobs is None:
                realtime = any(sc.run.mode == "realtime" for sc in scenarios)
                jobs = 1 if realtime else os.cpu_count() or 1
            pool = _LocalPool(min(jobs, len(todo)))
        else:
            from .cluster import ClusterPool, check_workers

            check_workers(cluster, scenario_path=os.path.abspath(scenario_path),
                          out_dir=None if send_traces else os.path.abspath(out_dir))
            pool = ClusterPool(cluster, _run_one, send_traces=send_traces)
        return _run_points(pool, jobs_args, todo, rows, done, progress, where=scenario_path, out_dir=out_dir)
    finally:
        if client is not None:
            client.close()


def _points(scenario_path: str, vary, overrides: Sequence[str], signals: Sequence[str], out_dir: str, *,
            samples: int | None, sample_seed: int, sampling: str) -> tuple[list[tuple], list]:
    """The sweep's points as `_run_one` arguments, and their loaded (so checked) scenarios."""
    from .scenario import load_scenario
    from .wiring import build_wiring, check_controller_parameters, check_plant_parameters, resolve_system

    ranges = [",".join(paths) for paths, values in vary if isinstance(values, Range)]
    if samples is not None:
        size, what = samples, f"--samples {samples}"
    else:
        size = math.prod(len(values) for _, values in vary if isinstance(values, list))
        what = "the grid of the --vary lists"
    if size > MAX_RUNS:
        raise CosimError(f"{what}: {size} runs, more than one sweep makes ({MAX_RUNS})",
                         fix="give fewer samples or values, or split the study into several sweeps")
    if samples is not None:
        grid = sample_points(vary, n=samples, seed=sample_seed, method=sampling)
    elif ranges:
        raise CosimError(f"--vary {ranges[0]}: LOW:HIGH bounds are for --samples N",
                         fix="give START:STOP:STEP or a list for a grid, or add --samples N")
    else:
        grid = list(itertools.product(*[values for _, values in vary]))
    jobs_args, scenarios = [], []
    located: dict = {}       # the FMUs located so far (`check_plant_parameters`): each once
    for i, combo in enumerate(grid):
        sets = list(overrides)
        values = {}
        for (paths, _), v in zip(vary, combo):
            values[",".join(paths)] = v
            sets += [f"{p}={_yaml_text(v)}" for p in paths]
        try:
            sc = load_scenario(scenario_path, overrides=sets)
            check_controller_parameters(sc)
            check_plant_parameters(sc, located=located)
        except CosimError as exc:
            if len(grid) == 1:
                raise
            point = ", ".join(f"{k}={_format_value(v)}" for k, v in values.items())
            raise CosimError(f"grid point {i} ({point}): {exc.message()}",
                             fix="change or drop that value of --vary") from None
        if i == 0:
            _check_signals(build_wiring(sc, resolve_system(sc)), signals, where=scenario_path)
        jobs_args.append((scenario_path, tuple(sets), values, os.path.join(out_dir, _trace_name(i, vary, combo)),
                          tuple(signals)))
        scenarios.append(sc)
    return jobs_args, scenarios


def _run_points(pool, jobs_args: list[tuple], todo: list[int], rows: list, done: int, progress, *,
                where: str, out_dir: str) -> list[SweepRow]:
    """Run the points `todo` in `pool` (`_LocalPool` or `cosim.cluster.ClusterPool`) into `rows`."""
    futures = {pool.submit(i, jobs_args[i]): i for i in todo}
    try:
        for f in pool.completed(futures):
            i = futures[f]
            rows[i] = _finished_row(pool, f, jobs_args[i])
            done += 1
            if progress is not None:
                progress(done, len(rows), rows[i])
        return rows
    except KeyboardInterrupt:
        # locally, Ctrl-C reaches the workers too (one process group): the running runs stop
        # and mark their traces interrupted; the runs not started yet are dropped, not run
        pool.stop(futures)
        for f, i in futures.items():
            _, _, values, trace, _ = jobs_args[i]
            if f.done() and not f.cancelled() and f.exception() is None:
                rows[i] = _finished_row(pool, f, jobs_args[i])
            else:
                rows[i] = SweepRow(values, "not run" if f.cancelled() else "interrupted", 0.0, trace,
                                   pool.cancel_note if f.cancelled() else "interrupted by the user")
        exc = Interrupted(f"the sweep was interrupted: {sum(r.status == 'complete' for r in rows)} of "
                          f"{len(rows)} runs complete", where=where,
                          fix=f"the traces so far are in {out_dir}/; rerun with --resume to run only the rest")
        exc.rows = rows
        raise exc from None
    finally:
        pool.close()


def _finished_row(pool, future, args) -> SweepRow:
    """The row of a finished run; a run whose process failed or died, or that its pool gave up
    (`cosim.cluster.ClusterPool.lost`), is an ``error`` row with why."""
    _, _, values, trace, _ = args
    if (why := pool.lost(future)) is not None:
        return SweepRow(values, "error", 0.0, trace, why)
    try:
        return pool.row(future, args)
    except Exception as exc:       # the worker process died (BrokenProcessPool, KilledWorker), or a bug
        return SweepRow(values, "error", 0.0, trace, f"the run's worker failed: {type(exc).__name__}: {exc}")


class _LocalPool:
    """The runs in processes of this machine (`cosim.cluster.ClusterPool` is the same on a Dask cluster)."""

    cancel_note = ""

    def __init__(self, workers: int):
        # forkserver, not fork: a worker forked from a process that has used Zenoh (a distributed
        # run earlier in the same process) inherits a Zenoh runtime without its threads, and hangs
        self.pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_init,
                                        mp_context=multiprocessing.get_context("forkserver"))

    def submit(self, i: int, args):
        """Start run `i` (`_run_one`'s arguments); a future of its row."""
        return self.pool.submit(_run_one, args)

    def completed(self, futures):
        """The futures as they finish."""
        return as_completed(futures)

    def lost(self, future) -> None:
        """No local run is given up: its process's failure is the future's exception."""
        return None

    def row(self, future, args) -> SweepRow:
        """The finished run's row (raises what its process raised)."""
        return future.result()

    def stop(self, futures) -> None:
        """Ctrl-C: drop the runs not started and wait for the running ones to stop."""
        for f in futures:
            f.cancel()
        self.pool.shutdown(wait=True, cancel_futures=True)

    def close(self) -> None:
        """Wait for the processes to end."""
        self.pool.shutdown(wait=True)


def _check_signals(wiring, signals: Sequence[str], *, where: str) -> None:
    """Raise the CosimError a trace would, before any run, for a signal the runs will not record."""
    from .metrics import signal_channel
    from .trace import ChannelInfo, TraceInfo

    recorded = TraceInfo(where, {ch.topic: ChannelInfo(ch.topic, fields=list(ch.fields)) for ch in wiring.channels},
                         {}, "", True)
    for sig in signals:
        signal_channel(recorded, sig)


_METRICS = ("final", "peak", "rms", "min", "max")


def format_table(rows: Sequence[SweepRow], signals: Sequence[str]) -> str:
    """A text table: the varied values, status, t_end, final / peak |.| / RMS of every signal, the trace.

    Diverged and failed runs are listed under the table with their message.
    """
    if not rows:
        return "(no runs)"
    keys = list(rows[0].values)
    rt = any(r.realtime for r in rows)
    judged = verdict_columns(rows)
    header = keys + ["status", "t_end"] + [f"{s} {m}" for s in signals for m in ("final", "peak|.|", "rms")] \
        + judged + (["lateness p99", "misses", "miss share"] if rt else []) + ["trace"]
    lines = [header]
    for r in rows:
        cells = [_format_value(r.values[k]) for k in keys]
        cells += [r.status, f"{r.sim_time:g}"]
        for s in signals:
            m = r.metrics.get(s)
            cells += [f"{m[k]:.4g}" for k in ("final", "peak", "rms")] if m else ["-", "-", "-"]
        cells += [f"{r.verdict[c]:.4g}" if c in r.verdict else "-" for c in judged]
        if rt:
            f = r.realtime
            cells += ([f"{1e3 * f['lateness_p99_s']:.3g} ms", f"{f['deadline_misses']:.0f}",
                       percent(f['miss_share'])] if f else ["-", "-", "-"])
        cells.append(os.path.basename(r.trace))
        lines.append(cells)
    widths = [max(len(str(line[i])) for line in lines) for i in range(len(header))]
    text = "\n".join("  ".join(str(c).rjust(w) for c, w in zip(line, widths)) for line in lines)
    notes = [f"{os.path.basename(r.trace)}: {r.status}: {r.message}" for r in rows if r.message]
    return text + ("\n" + "\n".join(notes) if notes else "")


def verdict_columns(rows: Sequence[SweepRow]) -> list[str]:
    """The ``"<metric> <quantity>"`` columns of the rows' verdicts, in the scenario's order."""
    return list(dict.fromkeys(c for r in rows for c in r.verdict))


def summary_table(rows: Sequence[SweepRow], signals: Sequence[str]) -> tuple[list[str], list[list[object]]]:
    """The header and one list of values per run of summary.csv and summary.parquet (`write_summary_csv`).

    Numbers are floats (None where a run has none), the varied values as given (a
    mapping or a list is its YAML text), the rest text.
    """
    keys = list(rows[0].values) if rows else []
    rt = any(r.realtime for r in rows)
    judged = verdict_columns(rows)
    header = ["run"] + keys + ["status", "t_end"]
    header += [f"{s} {m}" for s in signals for m in _METRICS + ("unit",)]
    header += judged
    header += list(REALTIME_COLUMNS) if rt else []
    header += ["trace", "message"]
    lines = []
    for i, r in enumerate(rows):
        line = [i] + [r.values[k] if isinstance(r.values[k], (int, float, str)) else _format_value(r.values[k])
                      for k in keys] + [r.status, float(r.sim_time)]
        for s in signals:
            m = r.metrics.get(s)
            line += ([m[k] for k in _METRICS] + [m["unit"]]) if m else [None] * len(_METRICS) + [""]
        line += [r.verdict.get(c) for c in judged]
        if rt:
            line += [r.realtime[c] if r.realtime else None for c in REALTIME_COLUMNS]
        line += [os.path.basename(r.trace), r.message.replace("\n", " ")]
        lines.append(line)
    return header, lines


def write_summary_csv(rows: Sequence[SweepRow], signals: Sequence[str], path: str | Path) -> Path:
    """One CSV line per run: the varied values, status, t_end (s), metrics, trace, message.

    Columns: ``run``, one per varied field (named as given to ``--vary``), ``status``
    (`cosim.errors.STATUSES`, or ``error``), ``t_end`` (simulated s at which the run stopped),
    then for every signal ``<signal> final``, ``peak`` (largest |value|), ``rms``,
    ``min``, ``max`` in the signal's unit (vectors: of the norm; empty if none), ``unit``,
    then the scenario's metrics, ``<metric> <quantity>`` (`verdict_columns`), for realtime
    runs `REALTIME_COLUMNS` (worst process's p99 lateness in s, all processes' deadline
    misses, worst miss share), then ``trace`` (the file name, in the CSV's folder) and
    ``message`` (why a run diverged, failed or ended late). Numbers are written with full
    precision (repr).
    """
    path = Path(path)
    header, lines = summary_table(rows, signals)

    def cell(v: object) -> object:
        if v is None:
            return ""
        return repr(v) if isinstance(v, float) else _format_value(v)

    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        for line in lines:
            w.writerow([cell(v) for v in line])
    return path


def write_summary_parquet(rows: Sequence[SweepRow], signals: Sequence[str], path: str | Path) -> Path:
    """`summary_table` as Parquet (pyarrow, the ``study`` extra): numeric columns float64, the others text.

    Raises
    ------
    CosimError
        pyarrow is not installed.
    """
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise CosimError("summary.parquet needs pyarrow", fix="pip install 'cosim[study]' (or pyarrow)") from None
    header, lines = summary_table(rows, signals)
    columns = {"run": pa.array([line[0] for line in lines], pa.int64())}
    for j, name in enumerate(header[1:], start=1):
        cells = [line[j] for line in lines]
        if all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in cells):
            columns[name] = pa.array([None if v is None else float(v) for v in cells], pa.float64())
        else:
            columns[name] = pa.array([None if v is None else _format_value(v) for v in cells], pa.string())
    path = Path(path)
    pq.write_table(pa.table(columns), path)
    return path
