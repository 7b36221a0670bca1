"""Benchmark: µs per recorded message of `cosim.trace.StepRecorder` against a straightforward JSON recording path.

Records the same rows through both, in this run, for the channel layouts of two
of the project's scenarios: ``teleop_1dof`` (8 channels, 48 values a step) and
``seed001`` (``seed001_teleop_trocar``: 12 channels, 167 values a step, one an
FMU integer). The rows are the scenario's own: each scenario is first run
inline for ``--steps`` steps (Foxglove frames off) and its trace read back, so
the values hold the zeros, the tiny values (printed with an exponent) and the
digit counts a run records.

The yardstick (`reference_recorder`, cosim's path before its batched writer,
kept here) formats each channel's JSON with a %-template over Python floats
and hands each message to mcap's `Writer.add_message`, closing zstd chunks at
32 KiB of message data. cosim's own path writes CDR messages (docs/traces.md). Both are timed from
their first message to the closed file (opening it and registering the
channels are left out). For cosim also: the wall time spent in its calls
(`record`, `finish`: what the step loop pays, the writer's thread compressing
beside it on another core) and the CPU time of the whole process (both
threads) per message. Prints the median of ``--repeat`` runs of each and the
ratio previous / cosim (the issue's target: <= 2 µs a message). Run under
another checkout's ``PYTHONPATH`` to time its StepRecorder against the same yardstick.

    python bench/recording.py [--steps 5000] [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
#: the scenarios whose channel layouts and values are recorded
SCENARIOS = {"teleop_1dof": "scenarios/teleop_1dof.yaml", "seed001": "scenarios/seed001_teleop_trocar.yaml"}


def recorded_rows(scenario: str, steps: int, tmp: str):
    """([(topic, fields, sizes, kinds)], rows (steps, values)) of the scenario's recorded channels, from a run.

    Read with cosim's reader (any checkout's: JSON or CDR traces); each field's kind is its
    first value's type (a float, an int, a bool).
    """
    from cosim.runner import run
    from cosim.scenario import load_scenario
    from cosim.trace import read_trace, trace_info

    sc = load_scenario(ROOT / scenario)
    stop = repr(min(steps - 1, sc.run.n_steps) * sc.run.h_ns / 1e9)
    sc = load_scenario(ROOT / scenario, overrides=[f"run.stop_time={stop}", "run.mode=inline",
                                                   "record.frames.rate=0"])
    path = f"{tmp}/{Path(scenario).stem}.mcap"
    run(sc, out=path, record=True)
    info = trace_info(path)
    topics = [t for t, ch in info.channels.items() if t.split("/")[1] in ("plants", "controllers", "links")]
    values: dict[str, list] = {}
    first: dict[str, dict] = {}
    for topic, _, msg in read_trace(path, topics=topics):
        if any(isinstance(v, str) for v in msg.values()):
            continue                     # a String or Binary output: TextRecorder's, not StepRecorder's
        first.setdefault(topic, msg)
        row = []
        for v in msg.values():
            row += v if isinstance(v, list) else [v]
        values.setdefault(topic, []).append(row)
    kind = {bool: "boolean", int: "integer", float: "number"}
    layout = [(topic, list(msg), [len(v) if isinstance(v, list) else 1 for v in msg.values()],
               [kind[type(v[0] if isinstance(v, list) else v)] for v in msg.values()])
              for topic, msg in sorted(first.items(), key=lambda item: topics.index(item[0]))]
    return layout, np.hstack([np.array(values[topic], dtype=float) for topic, _, _, _ in layout])


def json_template(fields, sizes, kinds) -> str:
    """A %-template of a channel's JSON message (``{"x":%r,"n":%d}``), as cosim formatted messages before CDR."""
    marks = {"number": "%r", "integer": "%d", "boolean": "%s"}
    parts = []
    for name, size, kind in zip(fields, sizes, kinds):
        key = json.dumps(name).replace("%", "%%")
        parts.append(f"{key}:{marks[kind]}" if size == 1 else f"{key}:[" + ",".join([marks[kind]] * size) + "]")
    return "{" + ",".join(parts) + "}"


def reference_recorder(path: str, layout, rows: np.ndarray) -> dict:
    """The yardstick: %-template over floats, `Writer.add_message`, a flush every 32 KiB."""
    from mcap.well_known import MessageEncoding, SchemaEncoding
    from mcap.writer import CompressionType, Writer

    from cosim.trace import json_schema

    with open(path, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD, chunk_size=2 ** 62)
        writer.start()
        channels, a = [], 0
        for topic, fields, sizes, kinds in layout:
            sid = writer.register_schema(topic, SchemaEncoding.JSONSchema,
                                         json_schema(topic, fields, sizes, [""] * len(fields), kinds))
            cid = writer.register_channel(topic, MessageEncoding.JSON, sid)
            channels.append((cid, json_template(fields, sizes, kinds), a, a + sum(sizes)))
            a += sum(sizes)
        pending = 0
        t0 = time.perf_counter()
        for k, row in enumerate(rows):
            values = row.tolist()
            wall = time.time_ns()
            for cid, template, a, b in channels:
                data = (template % tuple(values[a:b])).encode()
                writer.add_message(cid, k * 1_000_000, data, wall)
                pending += len(data)
                if pending >= 1 << 15:
                    writer.flush()
                    pending = 0
        writer.finish()
    return {"wall": time.perf_counter() - t0}


def cosim_recorder(path: str, layout, rows: np.ndarray) -> dict:
    """cosim's path as the step loop calls it: `StepRecorder.record` per step over a signal vector Y.

    Returns the seconds from the first message to the finished file (``wall``), spent in
    the recorder's calls (``calls``) and of CPU in the process (``cpu``).
    """
    from cosim.trace import StepRecorder, TraceWriter

    writer = TraceWriter(path, metadata={})
    with writer:
        channels, a = [], 0
        for topic, fields, sizes, kinds in layout:
            cid, layout_ = writer.add_channel(topic, fields, sizes, [""] * len(fields), kinds=kinds)
            channels.append((cid, layout_, np.arange(a, a + sum(sizes))))     # a checkout's template or CDR layout
            a += sum(sizes)
        recorder = StepRecorder(writer, channels)
        Y = np.empty(rows.shape[1])
        clock = time.perf_counter
        calls = 0.0
        t0, cpu0 = clock(), time.process_time()
        for k, row in enumerate(rows):
            Y[:] = row                      # the loop's signal vector at step k
            wall = time.time_ns()
            t = clock()
            recorder.record(k * 1_000_000, Y, wall)
            calls += clock() - t
        t = clock()
        recorder.finish()
        calls += clock() - t
        writer.set_status("complete")
    return {"wall": clock() - t0, "calls": calls, "cpu": time.process_time() - cpu0}


def time_us_per_message(fn, layout, rows: np.ndarray) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        return {k: v / (len(rows) * len(layout)) * 1e6 for k, v in fn(f"{tmp}/t.mcap", layout, rows).items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--repeat", type=int, default=5, help="median of this many runs of each")
    args = parser.parse_args()
    print(f"recording {args.steps} steps of each scenario's own rows, median of {args.repeat} runs "
          f"(us per message; target <= 2)")
    print(f"{'layout':>12} {'messages/step':>14} {'previous':>9} {'cosim':>7} {'in calls':>9} {'cpu':>6} "
          f"{'speed-up':>9}")
    for name, scenario in SCENARIOS.items():
        with tempfile.TemporaryDirectory() as tmp:
            layout, rows = recorded_rows(scenario, args.steps, tmp)
        ref, new = [], []
        for _ in range(args.repeat):       # interleaved, so both see the same machine load
            ref.append(time_us_per_message(reference_recorder, layout, rows)["wall"])
            new.append(time_us_per_message(cosim_recorder, layout, rows))
        r = statistics.median(ref)
        c, calls, cpu = (statistics.median(x[k] for x in new) for k in ("wall", "calls", "cpu"))
        print(f"{name:>12} {len(layout):>14} {r:>9.2f} {c:>7.2f} {calls:>9.2f} {cpu:>6.2f} {r / c:>8.1f}x")


if __name__ == "__main__":
    main()
