"""MCAP traces: writing while the run goes, reading back, summaries, CSV export.

Index: `TraceWriter`, `StepRecorder`, `read_trace`, `trace_info`, `export_csv`, `merge_traces`,
`TraceInfo`, `STATUS_TOPIC`, `REALTIME_STATUS_KEYS`.

One JSON channel per plant (``/plants/<name>``), controller
(``/controllers/<name>``) and delayed link (``/links/<src>/<port>/<dst>/<port>``), each with
a JSON Schema listing its fields and their units, so Foxglove plots a trace
without set-up. Log time is simulation time in ns, publish time the wall
clock. A metadata record ``cosim`` holds the scenario text, seed and package
versions; ``cosim.status`` (written when the writer closes) holds how the run
ended: complete, diverged, interrupted or incomplete. A run killed before it
closes leaves no status record; readers report it as ``unfinished``.

Messages are formatted from a per-channel template (``'{"x":%r,"v":%r}'``)
over Python floats: valid JSON for finite values, which the orchestrator
checks before it records. Chunks are zstd-compressed and closed at 32 KiB or every
couple of seconds, so a run that crashes leaves a readable prefix. A realtime run
writes its trace in each step's slack (`StepRecorder` deferred), not in the step.
"""

from __future__ import annotations

import collections
import contextlib
import csv
import json
import os
import platform
import signal
import time
from dataclasses import dataclass, field
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
from mcap.stream_reader import StreamReader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from .errors import CosimError

STATUS_TOPIC = "cosim.status"
#: the entries a realtime process adds to the status record, each as ``<node>.<entry>``
REALTIME_STATUS_KEYS = ("lateness_p50_s", "lateness_p99_s", "lateness_max_s", "deadline_misses")
_FLUSH_EVERY_S = 2.0
# Close a chunk at 32 KiB of message data. The mcap writer's default, 1 MiB, took 15 ms to
# compress and index inside one step: a realtime run stalled 10-19 ms every 2048 steps.
# 32 KiB takes 0.5 ms, inside a 1 ms step's slack, with no larger file (docs/BENCHMARKS.md).
_CHUNK_BYTES = 1 << 15


@contextlib.contextmanager
def _sigint_deferred():
    """Hold a Ctrl-C back while a chunk (or the summary) goes to the file.

    A KeyboardInterrupt raised between the writes of one chunk left a partial record,
    after which readers saw the file end mid-record and never reached the status
    written at close. The signal stays pending and is raised right after the block.
    """
    mask = getattr(signal, "pthread_sigmask", None)
    if mask is None:          # no POSIX signal masks (Windows): write unguarded
        yield
        return
    old = mask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        mask(signal.SIG_SETMASK, old)


def package_versions() -> dict[str, str]:
    """Versions of the packages a trace depends on."""
    out = {"python": platform.python_version()}
    for pkg in ("cosim", "fmpy", "numpy", "scipy", "control", "mcap", "eclipse-zenoh", "pin"):
        try:
            out[pkg] = importlib_metadata.version(pkg)
        except importlib_metadata.PackageNotFoundError:
            pass
    return out


def json_schema(title: str, fields: Sequence[str], sizes: Sequence[int], units: Sequence[str]) -> bytes:
    props = {}
    for name, size, unit in zip(fields, sizes, units):
        desc = f"unit: {unit}" if unit else "dimensionless"
        if size == 1:
            props[name] = {"type": "number", "description": desc}
        else:
            props[name] = {"type": "array", "items": {"type": "number"}, "minItems": size, "maxItems": size,
                           "description": desc}
    return json.dumps({"title": title, "type": "object", "properties": props,
                       "required": list(fields)}).encode()


def message_template(fields: Sequence[str], sizes: Sequence[int]) -> str:
    """A %-template that formats a flat tuple of floats as the channel's JSON."""
    parts = []
    for name, size in zip(fields, sizes):
        key = json.dumps(name).replace("%", "%%")
        parts.append(f"{key}:%r" if size == 1 else f"{key}:[" + ",".join(["%r"] * size) + "]")
    return "{" + ",".join(parts) + "}"


class TraceWriter:
    """Writes one run's MCAP; a context manager that always finishes the file.

    Parameters
    ----------
    path : path
        The .mcap to write (its folder is created).
    metadata : mapping of str to str
        Written as the ``cosim`` metadata record (scenario text, seed, ...).
    """

    def __init__(self, path: str | os.PathLike, *, metadata: dict[str, str]) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        # the mcap writer would close a chunk inside add_message once it reached its
        # chunk_size, writing to the file where a Ctrl-C can cut the chunk in two; we close
        # chunks ourselves (write, maybe_flush), with Ctrl-C held back (_sigint_deferred)
        self._writer = Writer(self._file, compression=CompressionType.ZSTD, chunk_size=2 ** 62)
        self._pending = 0
        self._writer.start(profile="", library=f"cosim {package_versions().get('cosim', '')}")
        meta = {"versions": json.dumps(package_versions()), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        meta.update(metadata)
        self._writer.add_metadata("cosim", meta)
        self.status = "interrupted"
        self.status_info: dict[str, str] = {}
        self._next_flush = time.monotonic() + _FLUSH_EVERY_S
        self.n_messages = 0
        self._closed = False

    def add_channel(self, topic: str, fields: Sequence[str], sizes: Sequence[int], units: Sequence[str]):
        """Register a channel; return (channel id, message template)."""
        schema_id = self._writer.register_schema(
            name=topic.strip("/").replace("/", "."), encoding=SchemaEncoding.JSONSchema,
            data=json_schema(topic, fields, sizes, units))
        channel_id = self._writer.register_channel(topic=topic, message_encoding=MessageEncoding.JSON,
                                                   schema_id=schema_id)
        return channel_id, message_template(fields, sizes)

    #: `write` closes a chunk at this many bytes of message data
    chunk_bytes = _CHUNK_BYTES

    def write(self, channel_id: int, log_time_ns: int, data: bytes, publish_time_ns: int) -> None:
        """Add one message; close the chunk once it holds `chunk_bytes`."""
        self.add(channel_id, log_time_ns, data, publish_time_ns)
        if self._pending >= self.chunk_bytes:
            self.flush()

    def add(self, channel_id: int, log_time_ns: int, data: bytes, publish_time_ns: int) -> None:
        """Add one message to the open chunk and never close it: the caller does (`flush`)."""
        self._writer.add_message(channel_id, log_time_ns, data, publish_time_ns)
        self.n_messages += 1
        self._pending += len(data)

    @property
    def pending_bytes(self) -> int:
        """Message bytes in the open chunk."""
        return self._pending

    def flush_due(self, chunk_bytes: int) -> bool:
        """True once the open chunk holds `chunk_bytes` or is a couple of seconds old."""
        return self._pending >= chunk_bytes or (self._pending > 0 and time.monotonic() >= self._next_flush)

    def flush(self) -> None:
        """Close the open chunk (compress and write it), with Ctrl-C held back meanwhile."""
        with _sigint_deferred():
            self._writer.flush()
        self._pending = 0
        self._next_flush = time.monotonic() + _FLUSH_EVERY_S

    def maybe_flush(self) -> None:
        """Close the current chunk if a couple of seconds passed (keeps a killed run readable)."""
        if time.monotonic() >= self._next_flush:
            self.flush()

    def set_status(self, status: str, **info: str) -> None:
        self.status = status
        self.status_info = {k: str(v) for k, v in info.items()}

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with _sigint_deferred():
            try:
                self._writer.add_metadata(STATUS_TOPIC, {"status": self.status, **self.status_info,
                                                         "messages": str(self.n_messages)})
                self._writer.finish()
            finally:
                self._file.close()

    def __enter__(self) -> "TraceWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        # an exception left the run: keep the status and message the run set (a run
        # loop that catches Ctrl-C writes "interrupted by the user at t = ..." and
        # re-raises), else say what stopped it: the user (interrupted) or an error (incomplete)
        if exc_type is not None and (self.status == "complete" or not self.status_info.get("message")):
            if issubclass(exc_type, KeyboardInterrupt):
                status, what = "interrupted", "interrupted by the user"
            else:
                status, what = "incomplete", f"{exc_type.__name__}: {exc}"
            self.set_status(status, **{**self.status_info, "message": what})
        self.close()


#: A deferred recorder closes chunks at 16 KiB, starting a flush only with this much
#: slack left (16 KiB take about 0.3 ms to compress and index), and writes rows at once
#: rather than let more than this many steps wait (an overloaded realtime run: memory
#: stays bounded).
_DEFERRED_CHUNK_BYTES = 1 << 14
_FLUSH_BUDGET_NS = 400_000
_MAX_BACKLOG = 4096


class StepRecorder:
    """Writes the recorded channels of each step: at once, or later, in the loop's slack.

    Parameters
    ----------
    writer : TraceWriter
        The trace.
    channels : list of (channel id, template, Y indices)
        What `TraceWriter.add_channel` returned for each recorded channel, with the
        signal-vector slots its fields hold.
    deferred : bool
        False: `record` formats and writes every message (inline and lockstep runs),
        closing a chunk every 32 KiB and every couple of seconds. True (realtime):
        `record` only copies the step's values (about 1 us) and `drain` writes them when
        the step loop would otherwise sleep, chunk flushes included, so a step never
        pays for compression (a 1 MiB chunk took 15 ms).
    """

    def __init__(self, writer: TraceWriter, channels: list, *, deferred: bool = False) -> None:
        self.writer = writer
        self.deferred = deferred
        idx = [np.asarray(i, dtype=np.intp) for _, _, i in channels]
        self._all = np.concatenate(idx) if idx else np.zeros(0, dtype=np.intp)
        bounds = np.cumsum([0] + [len(i) for i in idx])
        self._layout = [(cid, template, int(a), int(b))
                        for (cid, template, _), a, b in zip(channels, bounds[:-1], bounds[1:])]
        # deferred: the messages go into the open chunk, which `drain` closes when it has the time
        self._put = writer.add if deferred else writer.write
        self._rows: collections.deque = collections.deque()
        self._n = 0

    def record(self, t_ns: int, Y: np.ndarray, wall_ns: int) -> None:
        """Record the channels' values of the step at simulation time `t_ns`."""
        values = Y[self._all]      # fancy indexing: a copy
        if not self.deferred:
            self._write(t_ns, wall_ns, values)
            self._n += 1
            if self._n & 255 == 0:
                self.writer.maybe_flush()
            return
        self._rows.append((t_ns, wall_ns, values))
        if len(self._rows) > _MAX_BACKLOG:
            self._write(*self._rows.popleft())
            if self.writer.pending_bytes >= 4 * _DEFERRED_CHUNK_BYTES:
                self.writer.flush()

    def _write(self, t_ns: int, wall_ns: int, row: np.ndarray) -> None:
        values = row.tolist()
        put = self._put
        for cid, template, a, b in self._layout:
            put(cid, t_ns, (template % tuple(values[a:b])).encode(), wall_ns)

    def drain(self, until_ns: int) -> None:
        """Write waiting steps, and close a due chunk, until `time.monotonic_ns()` reaches `until_ns`."""
        clock = time.monotonic_ns
        rows = self._rows
        while rows and clock() < until_ns:
            self._write(*rows.popleft())
        if self.writer.flush_due(_DEFERRED_CHUNK_BYTES) and until_ns - clock() >= _FLUSH_BUDGET_NS:
            self.writer.flush()

    def finish(self) -> None:
        """Write every waiting step (the run ended or stopped)."""
        while self._rows:
            self._write(*self._rows.popleft())
        self.writer.maybe_flush()


# ---------------------------------------------------------------------------
# reading


@dataclass
class ChannelInfo:
    topic: str
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    fields: list[str] = field(default_factory=list)
    units: dict[str, str] = field(default_factory=dict)   # field -> unit ("" dimensionless)


@dataclass
class TraceInfo:
    path: str
    channels: dict[str, ChannelInfo]
    metadata: dict[str, dict[str, str]]
    status: str
    readable_to_end: bool

    @property
    def start_ns(self) -> int | None:
        starts = [c.first_ns for c in self.channels.values() if c.first_ns is not None]
        return min(starts) if starts else None

    @property
    def end_ns(self) -> int | None:
        ends = [c.last_ns for c in self.channels.values() if c.last_ns is not None]
        return max(ends) if ends else None


_MAGIC = b"\x89MCAP0\r\n"


def _open(path: str | os.PathLike):
    p = Path(path)
    if not p.is_file():
        raise CosimError(f"trace {p} does not exist", where=str(p), fix="give the path of an .mcap file")
    f = open(p, "rb")
    if f.read(len(_MAGIC)) != _MAGIC:
        f.close()
        raise CosimError(f"{p} is not an MCAP file (it does not start with the MCAP magic)", where=str(p),
                         fix="give a trace written by cosim run (.mcap)")
    f.seek(0)
    return f


def _finished(f) -> bool:
    """True if the file ends with the MCAP magic (its writer called finish)."""
    f.seek(0, os.SEEK_END)
    size = f.tell()
    if size < 2 * len(_MAGIC):
        f.seek(0)
        return False
    f.seek(size - len(_MAGIC))
    ok = f.read(len(_MAGIC)) == _MAGIC
    f.seek(0)
    return ok


def read_trace(path: str | os.PathLike, *, topics: Sequence[str] | None = None,
               start_ns: int | None = None, end_ns: int | None = None) -> Iterator[tuple[str, int, dict]]:
    """Yield (topic, log time ns, decoded JSON) over the half-open range [start_ns, end_ns).

    A finished trace is read through its index in log-time order. A trace
    whose writer never finished (a killed run) is read record by record, in
    file order, up to its last complete record.
    """
    from mcap.reader import make_reader
    from mcap.records import Channel as McapChannel
    from mcap.records import Message

    wanted = set(topics) if topics is not None else None
    with _open(path) as f:
        if _finished(f):
            for _, channel, message in make_reader(f).iter_messages(topics=topics, starting_at=start_ns,
                                                                     ending_before=end_ns):
                yield channel.topic, message.log_time, json.loads(message.data)
            return
        names: dict[int, str] = {}
        records = StreamReader(f).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except Exception:  # the file ends mid-record
                return
            if isinstance(record, McapChannel):
                names[record.id] = record.topic
            elif isinstance(record, Message):
                topic = names[record.channel_id]
                t = record.log_time
                if ((wanted is None or topic in wanted) and (start_ns is None or t >= start_ns)
                        and (end_ns is None or t < end_ns)):
                    yield topic, t, json.loads(record.data)


def trace_info(path: str | os.PathLike) -> TraceInfo:
    """Channels, counts, time span, metadata and status of a trace."""
    from mcap.records import Channel as McapChannel
    from mcap.records import Message, Metadata, Schema

    channels: dict[int, ChannelInfo] = {}
    meta: dict[str, dict[str, str]] = {}
    schemas: dict[int, bytes] = {}
    to_end = True
    with _open(path) as f:
        try:
            for record in StreamReader(f).records:  # every record, chunk contents included
                if isinstance(record, Schema):
                    schemas[record.id] = record.data
                elif isinstance(record, McapChannel):
                    ch = ChannelInfo(record.topic)
                    try:
                        props = json.loads(schemas.get(record.schema_id, b"{}")).get("properties", {})
                    except ValueError:
                        props = {}
                    ch.fields = list(props)
                    ch.units = {name: str(prop.get("description", "")).removeprefix("unit: ")
                                .replace("dimensionless", "") for name, prop in props.items()}
                    channels.setdefault(record.id, ch)
                elif isinstance(record, Message):
                    ch = channels[record.channel_id]
                    ch.count += 1
                    t = record.log_time
                    ch.first_ns = t if ch.first_ns is None else min(ch.first_ns, t)
                    ch.last_ns = t if ch.last_ns is None else max(ch.last_ns, t)
                elif isinstance(record, Metadata):
                    meta[record.name] = dict(record.metadata)
        except Exception:
            to_end = False
    status = meta.get(STATUS_TOPIC, {}).get("status", "unfinished")
    return TraceInfo(str(path), {c.topic: c for c in channels.values()}, meta, status, to_end)


def merge_traces(parts: dict[str, bytes], *, out: str | os.PathLike, metadata: dict[str, str], status: str,
                 info: dict[str, str]) -> None:
    """Merge the traces several processes recorded into one MCAP, in log-time order.

    Parameters
    ----------
    parts : mapping of node name to MCAP bytes
        Each process's part (its own channels). A part that does not read to
        its end contributes what it holds.
    out : path
        The merged trace.
    metadata : mapping
        The run's ``cosim`` metadata record.
    status : str
        complete, diverged, interrupted or incomplete; written as ``cosim.status``.
    info : mapping
        More fields of the status record (message, steps, realtime figures).
    """
    import heapq
    import io

    from mcap.reader import make_reader

    streams = []
    channels: dict[tuple[str, int], tuple[str, str, bytes]] = {}
    for node, data in sorted(parts.items()):
        def messages(node=node, data=data):
            reader = make_reader(io.BytesIO(data))
            try:
                for schema, channel, message in reader.iter_messages(log_time_order=True):
                    channels.setdefault((node, channel.id), (channel.topic, schema.name, schema.data))
                    yield message.log_time, node, channel.id, message.data, message.publish_time
            except Exception:  # a part cut short: keep what it holds
                return
        streams.append(messages())
    with TraceWriter(out, metadata=metadata) as writer:
        ids: dict[tuple[str, int], int] = {}
        for t, node, cid, data, publish in heapq.merge(*streams, key=lambda m: m[0]):
            key = (node, cid)
            if key not in ids:
                topic, schema_name, schema_data = channels[key]
                sid = writer._writer.register_schema(name=schema_name, encoding=SchemaEncoding.JSONSchema,
                                                     data=schema_data)
                ids[key] = writer._writer.register_channel(topic=topic, message_encoding=MessageEncoding.JSON,
                                                           schema_id=sid)
            writer.write(ids[key], t, data, publish)
        writer.set_status(status, **info, nodes_recorded=json.dumps(sorted(parts)))


def export_csv(path: str | os.PathLike, out_dir: str | os.PathLike) -> list[Path]:
    """Write one CSV per channel, and ``units.csv``; return the files written.

    A channel's CSV has a header line, then one line per message: ``t`` (simulated
    time, s), then one column per scalar (a vector field ``q`` of size n gives
    ``q[1]``..``q[n]``), numbers in full precision (repr), in the field's SI unit.
    ``units.csv`` has the columns ``file, column, unit`` for every column of every
    CSV written (``""``: dimensionless), since the channel CSVs hold numbers only
    (``pandas.read_csv`` and MATLAB's ``readtable`` take them as they are).
    """
    info = trace_info(path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, tuple] = {}
    written = []
    unit_rows: list[tuple[str, str, str]] = []
    try:
        for topic, t_ns, msg in read_trace(path):
            if topic not in files:
                name = topic.strip("/").replace("/", "__").replace(">", "").replace("-", "_") + ".csv"
                fh = open(out / name, "w", newline="")
                w = csv.writer(fh)
                header = ["t"]
                units = info.channels[topic].units if topic in info.channels else {}
                unit_rows.append((name, "t", "s"))
                for k, v in msg.items():
                    cols = [f"{k}[{i + 1}]" for i in range(len(v))] if isinstance(v, list) else [k]
                    header += cols
                    unit_rows += [(name, c, units.get(k, "")) for c in cols]
                w.writerow(header)
                files[topic] = (fh, w)
                written.append(out / name)
            row = [repr(t_ns / 1e9)]
            for v in msg.values():
                row += [repr(x) for x in v] if isinstance(v, list) else [repr(v)]
            files[topic][1].writerow(row)
    finally:
        for fh, _ in files.values():
            fh.close()
    if written:
        with open(out / "units.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["file", "column", "unit"])
            w.writerows(unit_rows)
        written.append(out / "units.csv")
    return written
