"""MCAP traces: writing while the run goes, reading back, summaries, CSV export.

Index: `TraceWriter`, `StepRecorder`, `read_columns`, `MessageLayout`, `read_trace`, `message_decoder`,
`trace_info`, `export_csv`, `TraceInfo`, `STATUS_TOPIC`, `REALTIME_STATUS_KEYS`.

One channel per plant (``/plants/<name>``), controller (``/controllers/<name>``) and
delayed link (``/links/<src>/<port>/<dst>/<port>``). A channel of numbers, integers and
booleans (all of these) is a ros2msg schema with CDR messages (`MessageLayout`: the
4-byte CDR header, then float64, int64 and bool values, CDR-aligned), which Foxglove
decodes and plots without set-up; each field's cosim name, kind and unit are in the
channel's metadata and in the schema's comments. A plant's String and Binary outputs
(`TextRecorder`) and Foxglove's frames and scene are JSON channels with a JSON Schema.
Traces written before CDR have JSON channels only; every reader takes both
(`message_decoder`). Log time is simulation time in ns, publish time the wall clock. A
metadata record ``cosim`` holds the scenario text, seed and package versions;
``cosim.status`` (written when the writer closes) holds how the run ended (a status of
`cosim.errors.STATUSES`, with a message). A run killed before it closes leaves no status
record; readers report it as ``unfinished``.

`StepRecorder` builds the Message records of many steps at a time (`_CdrRecords`: a
few numpy copies a block of steps into a buffer whose every other byte is fixed before
step 0) and adds them to the open chunk as one block; `TraceWriter` builds the chunks,
their message indexes (cosim/_trace_format.c) and the summary itself, as mcap's writer
would. Chunks are zstd-compressed (by the writer's thread, beside the step loop) and
closed at 32 KiB or every couple of seconds, so a run that crashes leaves a readable
prefix. A realtime run writes its trace in each step's slack (`StepRecorder` deferred),
not in the step.
"""

from __future__ import annotations

import bisect
import collections
import contextlib
import csv
import functools
import json
import os
import platform
import re
import signal
import struct
import time
import zlib
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (Channel, DataEnd, Header, Metadata, MetadataIndex, Schema, Statistics,
                          SummaryOffset)
from mcap.stream_reader import StreamReader
from mcap.well_known import MessageEncoding, SchemaEncoding

from . import stops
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
    """Hold a Ctrl-C back while a chunk (or the summary, or a block of messages) is written.

    A KeyboardInterrupt raised between the writes of one chunk left a partial record,
    after which readers saw the file end mid-record and never reached the status
    written at close. Meanwhile a SIGINT is only noted, and raised again right after
    the block. (Masking SIGINT in this thread was not enough: the kernel hands the
    signal to another thread, numpy's or zenoh's, and Python raises it here anyway.)
    A block inside another is the outer one's.
    """
    global _holding
    if _holding:                 # inside another block (checked first: `stops.installed` costs microseconds)
        yield
        return
    if stops.installed():        # the cosim command: SIGINT, SIGTERM and SIGHUP held back alike
        _holding = True
        try:
            with stops.held():
                yield
        finally:
            _holding = False
        return
    caught = []
    try:
        old = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    except ValueError:        # not the main thread, where Python never raises it
        yield
        return
    _holding = True
    try:
        yield
    finally:
        _holding = False
        signal.signal(signal.SIGINT, old)
        if caught:
            signal.raise_signal(signal.SIGINT)


_holding = False      # a `_sigint_deferred` block is open (in the main thread)


def package_versions() -> dict[str, str]:
    """Versions of the packages a trace depends on."""
    return dict(_package_versions())


@functools.cache
def _package_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in ("cosim", "fmpy", "numpy", "scipy", "control", "mcap", "orjson", "eclipse-zenoh", "pin"):
        try:
            out[pkg] = importlib_metadata.version(pkg)
        except importlib_metadata.PackageNotFoundError:
            pass
    return out


#: The kinds of a channel's fields: a float, an FMU's integer (Int8..UInt64, Integer,
#: Enumeration) or boolean, and each one's ros2msg type in a CDR channel (`MessageLayout`).
ROS2_TYPES = {"number": "float64", "integer": "int64", "boolean": "bool"}
#: The channel metadata key of a CDR channel's fields: a JSON list of [name, size, kind, unit, ros2 name].
FIELDS_KEY = "cosim.fields"


def json_schema(title: str, fields: Sequence[str], sizes: Sequence[int], units: Sequence[str],
                kinds: Sequence[str] = ()) -> bytes:
    """The JSON Schema of a channel: each field a number, integer or boolean (`kinds`, default numbers).

    The kinds ``string`` (an FMU's String output) and ``binary`` (a Binary output, as
    lowercase hex text: ``contentEncoding: base16``) are scalar text fields. Cosim writes
    JSON channels only for those (`TextRecorder`); traces written before CDR (docs/traces.md)
    have every channel so, and `read_trace` reads them.
    """
    props = {}
    for name, size, unit, kind in zip(fields, sizes, units, kinds or ["number"] * len(fields)):
        desc = f"unit: {unit}" if unit else "dimensionless"
        if kind in ("string", "binary"):
            props[name] = {"type": "string", "description": f"FMU {kind.capitalize()} output"}
            if kind == "binary":
                props[name]["contentEncoding"] = "base16"
        elif size == 1:
            props[name] = {"type": kind, "description": desc}
        else:
            props[name] = {"type": "array", "items": {"type": kind}, "minItems": size, "maxItems": size,
                           "description": desc}
    return json.dumps({"title": title, "type": "object", "properties": props,
                       "required": list(fields)}).encode()


_ROS2_NAME = re.compile(r"(?!.*__)(?!.*_$)[a-z][a-z0-9_]*")
#: a CDR message's first 4 bytes: the encapsulation kind CDR_LE (0x0001, big-endian) and 2 option bytes
CDR_LE_HEADER = b"\x00\x01\x00\x00"
_ALIGN = {"number": 8, "integer": 8, "boolean": 1}
_STRUCT_CODE = {"number": "d", "integer": "q", "boolean": "?"}


def _ros2_names(fields: Sequence[str]) -> list[str]:
    """A ROS 2 field name for each of `fields`, all distinct: lowercase letters, digits and single
    underscores inside (the rosidl rule, which mcap-ros2-support's parser enforces).

    A name is lowered, any other character becomes ``_``, runs of ``_`` one, a trailing one
    dropped, a leading digit or ``_`` prefixed with ``f``; a name another field took gets
    ``_2``, ``_3``... Valid names keep theirs and are served first (``F, f`` give ``f_2, f``).
    """
    out: list[str | None] = [f if _ROS2_NAME.fullmatch(f) else None for f in fields]
    taken = {n for n in out if n}
    for i, f in enumerate(fields):
        if out[i] is not None:
            continue
        base = re.sub("_+", "_", re.sub("[^a-z0-9_]", "_", f.lower())).strip("_") or "field"
        if not base[0].isalpha():
            base = "f" + base if base[0].isdigit() else "f"
        name, k = base, 1
        while name in taken:
            k += 1
            name = f"{base}_{k}"
        taken.add(name)
        out[i] = name
    return out


def _schema_name(topic: str) -> str:
    """A ros2msg type name of a channel: ``cosim/msg/`` and its topic in CamelCase (/plants/mass: PlantsMass)."""
    words = [w for w in re.split("[^A-Za-z0-9]+", topic) if w]
    return "cosim/msg/" + ("".join(w[0].upper() + w[1:] for w in words) or "Channel")


class MessageLayout:
    """The CDR message of a channel of numbers, integers and booleans, and its ros2msg schema.

    A message is `CDR_LE_HEADER` then each field's values in order, little-endian: a
    number a float64, an integer an int64, a boolean one byte (0 or 1); a float64 or
    int64 starts at a multiple of 8 bytes from the end of the header (zero bytes pad
    it), as CDR aligns them. A vector field of size n is n values (``float64[3] p``), no
    length. So every message of a channel has the same size. The schema lists the fields
    under their ROS 2 names (`_ros2_names`), each with a comment giving its cosim name
    and unit; the channel's metadata (`metadata`, key `FIELDS_KEY`) holds the same, which
    the readers take.

    Parameters
    ----------
    fields, sizes, units, kinds
        As `TraceWriter.add_channel` takes them (kinds: number, integer, boolean).
    """

    def __init__(self, fields: Sequence[str], sizes: Sequence[int], units: Sequence[str],
                 kinds: Sequence[str] = ()) -> None:
        self.fields, self.sizes, self.units = tuple(fields), tuple(int(s) for s in sizes), tuple(units)
        self.kinds = tuple(kinds) or ("number",) * len(self.fields)
        if not len(self.fields) == len(self.sizes) == len(self.units) == len(self.kinds):
            raise ValueError(f"{len(self.fields)} fields, {len(self.sizes)} sizes, {len(self.units)} units, "
                             f"{len(self.kinds)} kinds")
        self.ros2_names = tuple(_ros2_names(self.fields))
        #: each value's kind and its offset in the message (header included), in order
        self.value_kinds: list[str] = []
        self.value_offsets: list[int] = []
        code, pos = ["<"], 0
        for size, kind in zip(self.sizes, self.kinds):
            pad = -pos % _ALIGN[kind]
            code.append("x" * pad)
            pos += pad
            for _ in range(size):
                self.value_kinds.append(kind)
                self.value_offsets.append(len(CDR_LE_HEADER) + pos)
                pos += _ALIGN[kind]
            code.append(_STRUCT_CODE[kind] * size)
        self._struct = struct.Struct("".join(code))
        #: the bytes of every message (header included)
        self.size = len(CDR_LE_HEADER) + self._struct.size
        self._ints = [i for i, k in enumerate(self.value_kinds) if k == "integer"]
        self._bools = [i for i, k in enumerate(self.value_kinds) if k == "boolean"]
        self._cuts = np.cumsum([0, *self.sizes]).tolist()

    @classmethod
    def from_metadata(cls, metadata: dict[str, str]) -> "MessageLayout":
        """The layout a CDR channel's metadata (`metadata`) describes."""
        rows = json.loads(metadata[FIELDS_KEY])
        return cls([r[0] for r in rows], [r[1] for r in rows], [r[3] for r in rows], [r[2] for r in rows])

    def metadata(self) -> dict[str, str]:
        """The channel metadata that describes the layout to cosim's readers."""
        return {FIELDS_KEY: json.dumps([[f, s, k, u, r] for f, s, k, u, r in
                                        zip(self.fields, self.sizes, self.kinds, self.units, self.ros2_names)])}

    def schema_text(self, topic: str) -> bytes:
        """The ros2msg schema (``float64[3] p  # p, unit: m``), one line a field."""
        lines = [f"# cosim channel {topic}: each field's cosim name and SI unit in its comment"]
        for name, ros2, size, unit, kind in zip(self.fields, self.ros2_names, self.sizes, self.units, self.kinds):
            typ = ROS2_TYPES[kind] + ("" if size == 1 else f"[{size}]")
            lines.append(f"{typ} {ros2}  # {name}, " + (f"unit: {unit}" if unit else "dimensionless"))
        return ("\n".join(lines) + "\n").encode()

    def pack(self, values: Sequence[float]) -> bytes:
        """The message of one step's values (flat, fields in order): integers truncated, booleans v != 0."""
        vals = list(values)
        for i in self._ints:
            vals[i] = int(vals[i])
        for i in self._bools:
            vals[i] = bool(vals[i])
        return CDR_LE_HEADER + self._struct.pack(*vals)

    def decode(self, data: bytes) -> dict:
        """The fields of a message: {name: value, or list of values for a vector}."""
        if len(data) != self.size or data[:2] != CDR_LE_HEADER[:2]:
            raise ValueError(f"a CDR message of {len(data)} bytes, header {bytes(data[:4]).hex()}: "
                             f"this channel's are {self.size} bytes, header {CDR_LE_HEADER.hex()}")
        flat, cuts = self._struct.unpack_from(data, len(CDR_LE_HEADER)), self._cuts
        return {name: flat[cuts[i]] if size == 1 else list(flat[cuts[i]:cuts[i + 1]])
                for i, (name, size) in enumerate(zip(self.fields, self.sizes))}


# MCAP records cosim builds itself (the MCAP spec, "Records"): a Message is opcode 0x05, its
# length, channel id u16, sequence u32, log time u64, publish time u64, then the data
_HEAD_BYTES = 31
_pack_message_head = struct.Struct("<BQHIQQ").pack
_MAGIC = b"\x89MCAP0\r\n"
_COMPRESSION = "zstd"
# a Chunk record's head: opcode 0x06, its length, message start and end time, uncompressed
# size and CRC, the compression's name, the compressed size (then the compressed records);
# by compression: zstd, or none (a realtime process's part, `StepRecorder`)
_CHUNK_HEADS = {name: struct.Struct(f"<BQQQQII{len(name)}sQ") for name in (_COMPRESSION, "")}


def _pack_chunk_head(compression: str, first: int, last: int, raw_size: int, crc: int, data_size: int) -> bytes:
    """The head of a Chunk record whose data (`data_size` bytes, compressed with `compression`) follow."""
    return _CHUNK_HEADS[compression].pack(Opcode.CHUNK, 40 + len(compression) + data_size, first, last, raw_size,
                                          crc, len(compression), compression.encode(), data_size)
# level 1: as small as level 3 on cosim's chunks, in 45 to 70 % of its time (measured on JSON
# numbers; on CDR docs/BENCHMARKS.md gives the sizes)
_ZSTD_LEVEL = 1
_C_FORMAT = Path(__file__).with_name("_trace_format.c")


@functools.cache
def _format_library():
    """cosim/_trace_format.c, compiled into the cache on first use (`cosim.native.compiled_library`)."""
    from ctypes import c_long, c_void_p

    from .native import compiled_library

    lib = compiled_library("trace-format", _C_FORMAT)
    lib.cosim_crc32_many.argtypes = [c_void_p, c_void_p, c_void_p, c_long, c_void_p]
    lib.cosim_crc32_many.restype = None
    lib.cosim_message_indexes.argtypes = [c_void_p, c_long, c_void_p, c_void_p, c_void_p, c_void_p]
    lib.cosim_message_indexes.restype = c_long
    return lib


@functools.cache
def _crc_library():
    """(`_format_library`, the address of libz's crc32), or None where either is missing (no C
    compiler: a host that only merges traces)."""
    import ctypes
    import ctypes.util

    try:
        lib = _format_library()
        libz = ctypes.CDLL(ctypes.util.find_library("z") or "libz.so.1")
        return lib, ctypes.cast(libz.crc32, ctypes.c_void_p).value
    except (CosimError, OSError, AttributeError):
        return None


#: up to this many buffers, `_crc32s` calls zlib.crc32 and `TraceWriter._compress` zstd on each
_FEW_BUFFERS = 4


def _crc32s(buffers: Sequence[bytearray]) -> list[int]:
    """zlib.crc32 of each buffer, in one foreign call (which releases the GIL once, not once a buffer).

    A few buffers go to zlib.crc32 itself: the foreign call's set-up (ctypes views, address
    arrays) costs 60 us, ten times zlib's CRC of a 16 KiB chunk.
    """
    import ctypes

    found = _crc_library() if len(buffers) > _FEW_BUFFERS else None
    if found is None:
        return [zlib.crc32(b) for b in buffers]
    lib, crc32 = found
    views = [(ctypes.c_char * len(b)).from_buffer(b) for b in buffers]
    addresses = np.array([ctypes.addressof(v) for v in views], dtype=np.uintp)
    sizes = np.array([len(b) for b in buffers], dtype=np.int64)
    crcs = np.zeros(len(buffers), dtype=np.uint32)
    lib.cosim_crc32_many(crc32, addresses.ctypes.data, sizes.ctypes.data, len(buffers), crcs.ctypes.data)
    return crcs.tolist()


class _CdrRecords:
    """The Message records of `channels` for blocks of rows of a ring of values: CDR messages
    (`MessageLayout`) built with numpy, a block of rows at a time, no value formatted alone.

    Parameters
    ----------
    channels : list of (channel id, MessageLayout, number of values)
    values : float64 array, shape (R, n values), C-contiguous
        The rows (steps), each the channels' values in order; with `log_times` and
        `publish_times` (int64, shape (R,)), kept and read where `records` says.
    rows : int
        The most rows `records` builds at once.

    Notes
    -----
    Every message of a channel has the same size, so a row of records (one step: every
    channel's record) does too, and every byte of the block buffer has its place fixed
    before step 0: the records' heads (opcode, length, channel id, sequence 0) and the CDR
    headers are written once, here; a block then copies each channel's two times and each
    run of same-kind values (one copy of all rows for each: numpy views with the row's
    stride into the buffer), casting integers (truncating, as astype does) and booleans
    (v != 0) on the way.
    """

    def __init__(self, channels: Sequence[tuple[int, MessageLayout, int]], values: np.ndarray,
                 log_times: np.ndarray, publish_times: np.ndarray, *, rows: int) -> None:
        n_values = sum(n for _, _, n in channels)
        for _, layout, n in channels:
            if len(layout.value_kinds) != n:
                raise ValueError(f"a layout of {len(layout.value_kinds)} values for {n} values")
        if (values.dtype != np.float64 or values.shape[1:] != (n_values,) or not values.flags.c_contiguous
                or log_times.dtype != np.int64 or publish_times.dtype != np.int64
                or not len(values) == len(log_times) == len(publish_times)):
            raise ValueError(f"a ring of {values.shape} {values.dtype} for {n_values} values a row")
        self.n_values, self.n_channels, self.rows = n_values, len(channels), rows
        self._values, self._t, self._wall = values, log_times, publish_times
        row_bytes = sum(_HEAD_BYTES + layout.size for _, layout, _ in channels)
        self.row_bytes = row_bytes
        self._out = np.zeros(rows * row_bytes, dtype=np.uint8)
        self.lengths = np.tile(np.array([layout.size for _, layout, _ in channels], dtype=np.int64), (rows, 1))

        def view(offset: int, dtype: str, width: int | None = None) -> np.ndarray:
            itemsize = np.dtype(dtype).itemsize
            shape, strides = ((rows,), (row_bytes,)) if width is None else ((rows, width), (row_bytes, itemsize))
            return np.ndarray(shape, dtype=dtype, buffer=self._out, offset=offset, strides=strides)

        self._times: list[tuple[np.ndarray, np.ndarray]] = []
        #: (values' first column, columns, view, kind) of each run of same-kind values adjacent in the message
        self._runs: list[tuple[int, int, np.ndarray, str]] = []
        at, col = 0, 0
        row = bytearray(row_bytes)              # one step's records, the times and values left zero
        for cid, layout, n in channels:
            head = _pack_message_head(Opcode.MESSAGE, 22 + layout.size, cid, 0, 0, 0) + CDR_LE_HEADER
            row[at:at + len(head)] = head
            self._times.append((view(at + 15, "<i8"), view(at + 23, "<i8")))   # after opcode, length, id, sequence
            data = at + _HEAD_BYTES
            i = 0
            while i < n:
                kind, j = layout.value_kinds[i], i + 1
                step = _ALIGN[kind]
                while (j < n and layout.value_kinds[j] == kind
                       and layout.value_offsets[j] == layout.value_offsets[j - 1] + step):
                    j += 1
                dtype = {"number": "<f8", "integer": "<i8", "boolean": "u1"}[kind]
                self._runs.append((col + i, j - i, view(data + layout.value_offsets[i], dtype, j - i), kind))
                i = j
            at += _HEAD_BYTES + layout.size
            col += n
        self._out[:] = np.tile(np.frombuffer(bytes(row), dtype=np.uint8), rows)

    def records(self, a: int, b: int) -> memoryview:
        """The records of rows a..b of the ring (at most `rows`); `lengths` holds each message's data size."""
        m = b - a
        if not 0 < m <= self.rows or b > len(self._values):
            raise ValueError(f"rows {a}..{b}: {self.rows} at most, of {len(self._values)}")
        t, wall = self._t[a:b], self._wall[a:b]
        for log_view, wall_view in self._times:
            log_view[:m] = t
            wall_view[:m] = wall
        values = self._values[a:b]
        for first, width, out, kind in self._runs:
            src = values[:, first:first + width]
            if kind == "boolean":
                np.not_equal(src, 0.0, out=out[:m], casting="unsafe")
            else:
                np.copyto(out[:m], src, casting="unsafe")
        return memoryview(self._out)[:m * self.row_bytes]


def _record(*records) -> bytes:
    """The bytes of mcap record objects (`mcap.records`), for the records written once."""
    builder = RecordBuilder()
    for r in records:
        r.write(builder)
    return builder.end()


class TraceWriter:
    """Writes one run's MCAP; a context manager that always finishes the file.

    Parameters
    ----------
    path : path
        The .mcap to write (its folder is created).
    metadata : mapping of str to str
        Written as the ``cosim`` metadata record (scenario text, seed, ...).
    id_base : int
        Schema and channel ids start after it: each process of a distributed run has
        its own range, so its part's chunks are copied into the merged trace as they
        are (`cosim.trace_merge`).

    Notes
    -----
    The file is what mcap's own `Writer` writes (header, metadata, zstd chunks each
    followed by one message index per channel, then the summary: schemas, channels,
    statistics, chunk and metadata indexes, summary offsets and footer), built here
    so that many steps' messages go into the open chunk as one block (`add_block`,
    from `StepRecorder`) rather than one record object each. A chunk is closed at
    `chunk_bytes` (`write`, `add_block`), after a couple of seconds (`maybe_flush`)
    or when the caller says (`flush`), with Ctrl-C held back meanwhile.

    With `background` (the default) the closed chunks are compressed and written by
    the writer's own thread, which zstd and the file's write let run beside the step
    loop (they release the GIL): the loop goes on with the next steps meanwhile, and
    waits for it only when it closes the next chunks, writes another record or
    closes the file. A chunk is written whole, with its indexes, in one write, as
    before; a killed run loses at most the chunks in that thread's hands.
    """

    #: compress and write closed chunks in the writer's thread (False: in the caller's, at once)
    background = True
    #: the chunks' compression: zstd, or "" (none: a realtime process's part, whose chunks
    #: `copy_chunk` compresses when the parts are merged)
    compression = _COMPRESSION

    def __init__(self, path: str | os.PathLike, *, metadata: dict[str, str], id_base: int = 0) -> None:
        self.path = Path(path)
        self.id_base = id_base
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        self._zstd = zstandard.ZstdCompressor(level=_ZSTD_LEVEL)
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        # the summary's Chunk Index records, packed as they go (an object each took 650 bytes:
        # 110 MB for the 170 000 chunks of an hour's merged teleop_1dof trace)
        self._chunk_index_records = bytearray()
        self._chunk_count = 0
        self._span: tuple[int, int] | None = None      # log time span of the chunks
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}        # messages per channel id
        self._closed_chunks: list[tuple] = []   # closed, not yet given to be compressed and written
        self._index_scratch: tuple | None = None   # `_message_indexes`' buffers and their addresses
        self._worker: ThreadPoolExecutor | None = None
        self._inflight: Future | None = None     # the chunks the worker is writing
        self._new_chunk()
        self._file.write(_MAGIC + _record(Header(profile="", library=f"cosim {package_versions().get('cosim', '')}")))
        meta = {"versions": json.dumps(package_versions()), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        meta.update(metadata)
        self._add_metadata("cosim", meta)
        self.status = "interrupted"
        self.status_info: dict[str, str] = {}
        self._next_flush = time.monotonic() + _FLUSH_EVERY_S
        self.n_messages = 0
        self._closed = False

    def _new_chunk(self) -> None:
        self._records = bytearray()      # the open chunk's records, uncompressed
        # where its messages are: a (messages, 3) int64 array (channel id, log time, offset)
        # of each block added, and (channel id, log time, offset) of each message added alone
        self._blocks: list[np.ndarray] = []
        self._singles: list[tuple[int, int, int]] = []
        self._pending = 0                # message data bytes in the open chunk

    def add_channel(self, topic: str, fields: Sequence[str], sizes: Sequence[int], units: Sequence[str], *,
                    kinds: Sequence[str] = ()) -> tuple[int, "MessageLayout | None"]:
        """Register a channel (its fields numbers unless `kinds` says integer, boolean, string or binary).

        Returns (channel id, its `MessageLayout`): a channel of numbers, integers and booleans
        is a ros2msg schema with CDR messages, which `StepRecorder` builds and `write` takes
        as ``layout.pack(values)``. A channel with a string or binary field is JSON (its JSON
        Schema, `json_schema`): the layout is None, `TextRecorder` writes its messages.
        """
        if {"string", "binary"} & set(kinds):
            return self._register(topic, topic.strip("/").replace("/", "."),
                                  json_schema(topic, fields, sizes, units, kinds)), None
        layout = MessageLayout(fields, sizes, units, kinds)
        cid = self._register(topic, _schema_name(topic), layout.schema_text(topic), encoding="cdr",
                             metadata=layout.metadata())
        return cid, layout

    def add_json_channel(self, topic: str, schema_name: str, schema: dict) -> int:
        """Register a channel of JSON messages written with `write` (Foxglove's, `cosim.foxglove`); return its id."""
        return self._register(topic, schema_name, json.dumps(schema).encode())

    def _register(self, topic: str, schema_name: str, schema: bytes, *, encoding: str = "json",
                  metadata: dict[str, str] | None = None) -> int:
        """Register a channel with its schema (JSON: a JSON Schema; cdr: ros2msg text); return its id."""
        schema_encoding, message_encoding = ((SchemaEncoding.JSONSchema, MessageEncoding.JSON) if encoding == "json"
                                             else (SchemaEncoding.ROS2, MessageEncoding.CDR))
        s = Schema(id=self.id_base + len(self._schemas) + 1, data=schema, encoding=schema_encoding,
                   name=schema_name)
        c = Channel(id=self.id_base + len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                    metadata=metadata or {}, schema_id=s.id)
        self._schemas.append(s)
        self._channels.append(c)
        self._records += _record(s, c)    # in the open chunk, before the channel's first message
        return c.id

    #: `write` closes a chunk at this many bytes of message data
    chunk_bytes = _CHUNK_BYTES

    def write(self, channel_id: int, log_time_ns: int, data: bytes, publish_time_ns: int) -> None:
        """Add one message; close the chunk once it holds `chunk_bytes`."""
        self.add(channel_id, log_time_ns, data, publish_time_ns)
        if self._pending >= self.chunk_bytes:
            self.flush()

    def add(self, channel_id: int, log_time_ns: int, data: bytes, publish_time_ns: int) -> None:
        """Add one message to the open chunk and never close it: the caller does (`flush`)."""
        records = self._records
        offset = len(records)
        records += _pack_message_head(Opcode.MESSAGE, 22 + len(data), channel_id, 0, log_time_ns, publish_time_ns)
        records += data                  # then its index entry: a Ctrl-C between leaves it unindexed, no more
        self._singles.append((channel_id, log_time_ns, offset))
        self.n_messages += 1
        self._pending += len(data)

    def add_block(self, data, channel_ids: np.ndarray, log_times: np.ndarray, lengths: np.ndarray, *,
                  chunk_bytes: int | None) -> None:
        """Add the messages of several steps at once, in step-major order.

        Parameters
        ----------
        data : bytes-like
            For every step then every channel, its Message record: the 31-byte head
            (opcode, length, channel id, sequence, log and publish time), then its data.
        channel_ids : int array, shape (C,)
        log_times : int64 array, shape (m,)
            Each step's log time (ns).
        lengths : int64 array, shape (m, C)
            Each message's data bytes.
        chunk_bytes : int or None
            Close the chunk right after the message that brings it to this many
            bytes of data, as `write` does (None: never; the caller does, `flush`).
        """
        lengths = lengths.reshape(-1)
        total = len(lengths)
        messages = np.empty((total, 3), dtype=np.int64)      # channel id, log time, offset in `data`
        messages[:, 0] = np.tile(channel_ids, len(log_times))
        messages[:, 1] = np.repeat(log_times, len(channel_ids))
        data_ends = np.cumsum(lengths)                   # message data bytes up to each message's end
        ends = data_ends + _HEAD_BYTES * np.arange(1, total + 1)       # each record's end in `data`
        messages[:, 2] = ends - lengths - _HEAD_BYTES
        data_ends, ends = data_ends.tolist(), ends.tolist()
        start = 0
        # a Ctrl-C leaves each chunk and its index as they were, or both updated
        with _sigint_deferred():
            while start < total:
                end = total
                if chunk_bytes is not None:              # the first message that brings the chunk to chunk_bytes
                    before = data_ends[start - 1] if start else 0
                    end = min(total, max(start, bisect.bisect_left(data_ends, chunk_bytes - self._pending + before))
                              + 1)
                first = ends[start - 1] if start else 0
                part = messages[start:end]
                part[:, 2] += len(self._records) - first
                block = data[first:ends[end - 1]]
                self._records += block
                self._blocks.append(part)
                self.n_messages += end - start
                self._pending += len(block) - _HEAD_BYTES * (end - start)
                if chunk_bytes is not None and self._pending >= chunk_bytes:
                    self._close_chunk()
                start = end
            if self._closed_chunks:             # the chunks this block filled, written together
                self._write_closed()
                self._next_flush = time.monotonic() + _FLUSH_EVERY_S

    @property
    def pending_bytes(self) -> int:
        """Message bytes in the open chunk."""
        return self._pending

    def flush_due(self, chunk_bytes: int) -> bool:
        """True once the open chunk holds `chunk_bytes` or is a couple of seconds old."""
        return self._pending >= chunk_bytes or (self._pending > 0 and time.monotonic() >= self._next_flush)

    def flush(self) -> None:
        """Close the open chunk and have it compressed and written with its message indexes (`background`:
        by the writer's thread), Ctrl-C held back meanwhile."""
        with _sigint_deferred():
            self._close_chunk()
            self._write_closed()
        self._next_flush = time.monotonic() + _FLUSH_EVERY_S

    def _close_chunk(self) -> None:
        """Put the open chunk, with its Message Index records, among the closed ones; open a new one.

        A chunk without messages is not closed (its records, schemas and channels, wait for a message).
        """
        if self._blocks or self._singles:
            self._closed_chunks.append((self._records, *self._message_indexes()))
            self._new_chunk()

    def _write_closed(self) -> None:
        """Compress and write the closed chunks: by the writer's thread (`background`), else now."""
        chunks, self._closed_chunks = self._closed_chunks, []
        if not chunks:
            return
        if not self.background:
            self._write_chunks(chunks)
            return
        self._wait()
        if self._worker is None:
            self._worker = ThreadPoolExecutor(1, thread_name_prefix=f"cosim-trace-{self.path.name}")
        self._inflight = self._worker.submit(self._write_chunks, chunks)

    def _wait(self) -> None:
        """Return once the writer's thread has written the chunks it was given (raising its error, if any)."""
        if self._inflight is not None:
            inflight, self._inflight = self._inflight, None
            inflight.result()

    def _message_indexes(self) -> tuple[bytes, list[int], list[int], int, int]:
        """The open chunk's Message Index records (built by cosim/_trace_format.c), one per channel by
        id, as one bytes object, with each record's channel id and size, and the log time span of its
        messages."""
        parts = self._blocks + ([np.array(self._singles, dtype=np.int64)] if self._singles else [])
        messages = np.concatenate(parts) if len(parts) > 1 else parts[0]      # C-contiguous (n, 3) rows
        n = len(messages)
        if self._index_scratch is None or len(self._index_scratch[1]) < n:
            out, cids, sizes = (np.empty(31 * 2 * n, dtype=np.uint8), np.empty(2 * n, dtype=np.int64),
                                np.empty(2 * n + 2, dtype=np.int64))
            self._index_scratch = (out, cids, sizes, out.ctypes.data, cids.ctypes.data, sizes.ctypes.data)
        out, cids, sizes, out_at, cids_at, sizes_at = self._index_scratch
        k = _format_library().cosim_message_indexes(messages.ctypes.data, n, out_at, cids_at, sizes_at + 16,
                                                    sizes_at)
        first, last, *record_sizes = sizes[:k + 2].tolist()
        return out[:sum(record_sizes)].tobytes(), cids[:k].tolist(), record_sizes, first, last

    def _write_chunks(self, chunks: list[tuple]) -> None:
        """Compress closed chunks and write each with its Message Index records, all in one write.

        The CRCs and the compression are one foreign call each for all the chunks, so
        that the writer's thread takes the GIL back a few times per batch, not per chunk.
        """
        out = []
        records = [chunk[0] for chunk in chunks]
        crcs = _crc32s(records)
        name = self.compression
        compressed_all = self._compress(records) if name else records
        start = self._file.tell()
        for (data, indexes, cids, sizes, first, last), crc, compressed in zip(chunks, crcs, compressed_all):
            size = len(compressed)
            head = _pack_chunk_head(name, first, last, len(data), crc, size)
            at = start + len(head) + size
            offsets = {}
            for cid, record_size in zip(cids, sizes):
                offsets[cid] = at
                at += record_size
                self._counts[cid] = self._counts.get(cid, 0) + (record_size - 15) // 16
            out += [head, compressed, indexes]
            self._index_chunk(first, last, start, len(head) + size, offsets, len(indexes), name, size, len(data))
            start = at
        # one write (one system call, the file unbuffered past 8 KiB): a killed run's file
        # ends at a record's end, after whole chunks and their indexes
        self._file.write(b"".join(out))
        self._file.flush()

    def _compress(self, buffers: list[bytearray]) -> list:
        """zstd frames of the buffers: one call for all (zstandard's C backend), else one each.

        A few buffers are compressed one by one: multi_compress_to_buffer's own set-up took
        100 us of the 145 us it spent on one 8 KiB chunk.
        """
        if len(buffers) <= _FEW_BUFFERS:
            return [self._zstd.compress(b) for b in buffers]
        try:
            return list(self._zstd.multi_compress_to_buffer(buffers))
        except (AttributeError, NotImplementedError):      # zstandard's cffi backend
            return [self._zstd.compress(b) for b in buffers]

    def _index_chunk(self, first: int, last: int, start: int, length: int, offsets: dict[int, int],
                     index_length: int, compression: str, compressed_size: int, uncompressed_size: int) -> None:
        """Add the Chunk Index record of a chunk written at `start` (MCAP spec, "Chunk Index")."""
        pairs = b"".join(struct.pack("<HQ", cid, off) for cid, off in offsets.items())
        name = compression.encode()
        body = (struct.pack("<QQQQI", first, last, start, length, len(pairs)) + pairs
                + struct.pack("<QI", index_length, len(name)) + name + struct.pack("<QQ", compressed_size,
                                                                                 uncompressed_size))
        self._chunk_index_records += struct.pack("<BQ", Opcode.CHUNK_INDEX, len(body)) + body
        self._chunk_count += 1
        self._span = (first, last) if self._span is None else (min(self._span[0], first), max(self._span[1], last))

    def copy_chunk(self, record: bytes, indexes: Sequence[tuple[int, bytes]], *, start_ns: int, end_ns: int,
                   compression: str, compressed_size: int, uncompressed_size: int) -> None:
        """Append a closed chunk of another trace as it is, with its Message Index records.

        `record` is the whole Chunk record (opcode to data), `indexes` each channel's
        Message Index record as (channel id, record bytes). The schemas and channels its
        messages use are registered with `adopt`; their ids must be this file's. An
        uncompressed chunk (a realtime process's part) is compressed on the way, as this
        writer's own are (the Message Index records point into the records, unchanged).
        """
        self._wait()
        if not compression and self.compression:
            head = chunk_head(record)
            packed = self._compress([record[head.data_at:head.data_at + head.data_size]])[0]
            record = _pack_chunk_head(self.compression, start_ns, end_ns, uncompressed_size, head.uncompressed_crc,
                                      len(packed)) + bytes(packed)
            compression, compressed_size = self.compression, len(packed)
        start = self._file.tell()
        at, offsets = start + len(record), {}
        for cid, index in indexes:
            offsets[cid] = at
            at += len(index)
            self._counts[cid] = self._counts.get(cid, 0) + (len(index) - 15) // 16
        self._file.write(b"".join([record] + [index for _, index in indexes]))
        self.n_messages += sum((len(index) - 15) // 16 for _, index in indexes)
        self._index_chunk(start_ns, end_ns, start, len(record), offsets, at - start - len(record), compression,
                          compressed_size, uncompressed_size)

    def adopt(self, schema: Schema, channel: Channel) -> None:
        """List another trace's schema and channel in the summary (their records are in copied chunks)."""
        if all(s.id != schema.id for s in self._schemas):
            self._schemas.append(schema)
        self._channels.append(channel)

    def _add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._wait()
        record = _record(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=self._file.tell(), length=len(record), name=name))
        self._file.write(record)

    def maybe_flush(self) -> None:
        """Close the current chunk if a couple of seconds passed (keeps a killed run readable)."""
        if time.monotonic() >= self._next_flush:
            self.flush()

    def set_status(self, status: str, **info: str) -> None:
        self.status = status
        self.status_info = {k: str(v) for k, v in info.items()}

    def close(self) -> None:
        """Write the last chunk, the ``cosim.status`` record and the summary; close the file."""
        if self._closed:
            return
        self._closed = True
        with _sigint_deferred():
            try:
                self.flush()
                self._add_metadata(STATUS_TOPIC, {"status": self.status, **self.status_info,
                                                  "messages": str(self.n_messages)})
                self._write_summary()
            finally:
                if self._worker is not None:
                    self._worker.shutdown()          # after its chunks, if an error came first
                self._file.close()

    def _write_summary(self) -> None:
        """DataEnd, the summary section, its offsets, the footer and the closing magic (MCAP spec, "Summary")."""
        self._file.write(_record(DataEnd(data_section_crc=0)))
        summary_start = self._file.tell()
        first, last = self._span or (0, 0)
        statistics = Statistics(
            message_count=self.n_messages, schema_count=len(self._schemas), channel_count=len(self._channels),
            attachment_count=0, metadata_count=len(self._metadata_indexes), chunk_count=self._chunk_count,
            message_start_time=first, message_end_time=last, channel_message_counts=dict(self._counts))
        offsets = []
        at, crc = summary_start, 0
        for opcode, records in ((Opcode.SCHEMA, self._schemas), (Opcode.CHANNEL, self._channels),
                                (Opcode.STATISTICS, [statistics]), (Opcode.CHUNK_INDEX, None),
                                (Opcode.METADATA_INDEX, self._metadata_indexes)):
            # each group written as it is made: the chunk indexes (17 MB for an hour's merged
            # teleop_1dof trace) are never copied
            group = self._chunk_index_records if records is None else _record(*records)
            self._file.write(group)
            crc = zlib.crc32(group, crc)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=at, group_length=len(group)))
            at += len(group)
        offset_records = _record(*offsets)
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, at)
        self._file.write(offset_records)
        self._file.write(footer_head + struct.pack("<I", zlib.crc32(footer_head, zlib.crc32(offset_records, crc)))
                         + _MAGIC)

    def __enter__(self) -> "TraceWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        # an exception left the run: keep the status and message the run set (a run
        # loop that catches Ctrl-C writes "interrupted by the user at t = ..." and
        # re-raises), else say what stopped it: the user (interrupted) or an error (incomplete)
        if exc_type is not None and (self.status == "complete" or not self.status_info.get("message")):
            if issubclass(exc_type, KeyboardInterrupt):
                status, what = "interrupted", f"interrupted by {stops.stopped_by()}"
            else:
                status, what = "incomplete", f"{exc_type.__name__}: {exc}"
            self.set_status(status, **{**self.status_info, "message": what})
        self.close()


#: A deferred recorder closes a chunk at 16 KiB (or a couple of seconds old) in a slack that
#: holds the flush (`StepRecorder.drain`), and in any slack at 4 x that: its memory is bounded
#: and a killed run keeps all but the last chunk's steps
_DEFERRED_CHUNK_BYTES = 1 << 14
_FORCED_FLUSH_BYTES = 4 * _DEFERRED_CHUNK_BYTES
_MAX_BACKLOG = 4096
#: a direct recorder formats its steps this many at a time; a deferred one's blocks are at
#: most `_DRAIN_BATCH` rows, and it writes that many at once when its backlog is full
_BATCH = 256
_DRAIN_BATCH = 64
#: a deferred recorder's drain writes rows once this many bytes of them wait (seed 001's
#: master, rows of about 320 bytes: 13 at a time; its slave, 1.4 KB: 3), and only in a slack
#: that holds the block: a block's fixed cost in a realtime station was 0.2-0.3 ms of Python
#: (measured in the stations: the same code inline is several times faster), its rows a few
#: us each, so one row a call cost the slave 0.2 ms of every 0.7 ms step (docs/BENCHMARKS.md,
#: "realtime_jitter with seed001"). 4 KiB blocks once ran past the step's wall time when
#: started late in the slack; `drain` now starts one only where its measured cost fits
_DRAIN_MIN_BYTES = 4096
#: a block's and a flush's (an uncompressed 16 KiB chunk) cost estimates before the first is
#: measured, ns (`_SlackCost`)
_BLOCK_NS_FIRST = 250_000
_FLUSH_NS_FIRST = 150_000
#: how fast an estimate that no slack holds comes down (per slack it did not fit), so that one
#: slow block cannot stop the drain
_COST_DECAY = 0.98


class _SlackCost:
    """A moving estimate (`ns`) of what one piece of a deferred recorder's idle work costs:
    `fits` says whether the time left holds it (lowering the estimate a little when not, so
    that it is tried again), `measured` takes in what it took (at most twice the estimate)."""

    __slots__ = ("ns",)

    def __init__(self, first_ns: float) -> None:
        self.ns = float(first_ns)

    def fits(self, left_ns: int) -> bool:
        if left_ns >= self.ns:
            return True
        self.ns *= _COST_DECAY
        return False

    def measured(self, took_ns: int) -> None:
        self.ns = 0.75 * self.ns + 0.25 * min(took_ns, 2.0 * self.ns)


class StepRecorder:
    """Writes the recorded channels of each step: at once, or later, in the loop's slack.

    Parameters
    ----------
    writer : TraceWriter
        The trace.
    channels : list of (channel id, MessageLayout, Y indices)
        What `TraceWriter.add_channel` returned for each recorded channel, with the
        signal-vector slots its fields hold.
    deferred : bool
        False: `record` copies the step's values and every `_BATCH` steps formats and
        writes their messages (inline and lockstep runs), closing a chunk every 32 KiB
        and every couple of seconds. True (realtime): `record` only copies the values
        (about 1 us) and `drain` writes them when the step loop would otherwise sleep,
        chunk flushes included, in the caller's thread (no `TraceWriter.background`:
        no other thread can then hold the GIL when a step is due), its chunks not
        compressed (`TraceWriter.compression`; the merge of the parts compresses them).

    Notes
    -----
    The messages are the bytes ``layout.pack(values)`` gives (`MessageLayout`: CDR),
    built for many steps at once (`_CdrRecords`: a few numpy copies a block, each
    record's head included). A Ctrl-C while a block is written waits for it (a few
    ms): every step recorded before it is written once and whole.
    """

    def __init__(self, writer: TraceWriter, channels: list, *, deferred: bool = False) -> None:
        self.writer = writer
        self.deferred = deferred
        if deferred:
            writer.background = False
            writer.compression = ""
        idx = [np.asarray(i, dtype=np.intp) for _, _, i in channels]
        self._all = np.concatenate(idx) if idx else np.zeros(0, dtype=np.intp)
        self._ids = np.array([cid for cid, _, _ in channels], dtype=np.int64)
        self._cap = _MAX_BACKLOG if deferred else _BATCH      # rows the ring holds
        self._values = np.zeros((self._cap, len(self._all)))
        self._slots = list(self._values)                       # one view per row, made once
        self._t = np.zeros(self._cap, dtype=np.int64)
        self._wall = np.zeros(self._cap, dtype=np.int64)
        self._format_rows = _CdrRecords([(cid, layout, len(i)) for (cid, layout, _), i in zip(channels, idx)],
                                        self._values, self._t, self._wall, rows=_BATCH)
        self._first = 0          # the oldest waiting row's slot
        self._waiting = 0
        self._block = _SlackCost(_BLOCK_NS_FIRST)   # drain's estimates of a block of _drain_rows rows
        self._flush = _SlackCost(_FLUSH_NS_FIRST)   # and of a flush
        row_bytes = self._format_rows.row_bytes
        self._drain_rows = min(-(-_DRAIN_MIN_BYTES // row_bytes), _DRAIN_BATCH) if row_bytes else 1
        #: callables given every block of rows as it is written: (log times, wall times, rows),
        #: the rows' columns as `columns` says (Foxglove's frames take their joint positions)
        self.taps: list = []
        _format_library()                # the C part's build (message indexes), if not cached, before step 0

    def columns(self, slots) -> np.ndarray:
        """Where the Y `slots` are in a recorded row (KeyError if one is not recorded)."""
        where = {int(s): i for i, s in enumerate(self._all.tolist())}
        return np.array([where[int(s)] for s in slots], dtype=np.intp)

    def record(self, t_ns: int, Y: np.ndarray, wall_ns: int) -> None:
        """Record the channels' values of the step at simulation time `t_ns`."""
        slot = (self._first + self._waiting) % self._cap
        Y.take(self._all, out=self._slots[slot], mode="clip")
        self._t[slot] = t_ns
        self._wall[slot] = wall_ns
        self._waiting += 1
        if self._waiting < self._cap:
            return
        if not self.deferred:
            self._write(self._cap, chunk_bytes=self.writer.chunk_bytes)
            self.writer.maybe_flush()
            return
        self._write(_DRAIN_BATCH, chunk_bytes=None)       # the backlog is full: write the oldest now
        if self.writer.pending_bytes >= _FORCED_FLUSH_BYTES:
            self.writer.flush()

    def _write(self, n: int, *, chunk_bytes: int | None) -> None:
        """Write the `n` oldest waiting rows."""
        while n > 0:
            a = self._first
            b = min(a + n, self._cap)            # the ring's rows a..b are contiguous
            with _sigint_deferred():             # a Ctrl-C waits the few ms: rows are written once, and whole
                self._first = b % self._cap
                self._waiting -= b - a
                self._format(a, b, chunk_bytes)
            n -= b - a

    def _format(self, a: int, b: int, chunk_bytes: int | None) -> None:
        """Format the messages of rows a..b of the ring and add them to the writer, `_BATCH` rows a block."""
        for tap in self.taps:
            tap(self._t[a:b], self._wall[a:b], self._values[a:b])
        fmt = self._format_rows
        for s in range(a, b, fmt.rows):
            e = min(b, s + fmt.rows)
            self.writer.add_block(fmt.records(s, e), self._ids, self._t[s:e], fmt.lengths[:e - s],
                                  chunk_bytes=chunk_bytes)

    def drain(self, until_ns: int) -> None:
        """Write waiting steps, and close a due chunk, in the time left before `until_ns`.

        Rows are written in blocks of `_DRAIN_MIN_BYTES` (`_drain_rows` rows), each only
        if the time left holds a block as measured so far (`_SlackCost`: a moving
        estimate, lowered a little each time no slack held it, so that it is tried
        again). A block's fixed cost (0.2-0.3 ms of Python in a realtime station) is
        then paid for several rows, not for each: one row a call cost seed 001's slave
        0.2 ms of each 0.7 ms step. A due chunk (`_DEFERRED_CHUNK_BYTES`, or a couple of
        seconds old) is closed the same way, and in any slack once it holds
        `_FORCED_FLUSH_BYTES`. Its chunks are not compressed (the merge of the parts
        compresses them, `TraceWriter.copy_chunk`): zstd and its bookkeeping took about
        0.5 ms a 16 KiB chunk here, which seed 001's slave never had, so until 2026-12-24
        it closed no chunk before the run's end (1.6 MB of memory a second, and nothing
        on disk for a killed run).
        """
        clock = time.monotonic_ns
        rows = self._drain_rows
        while self._waiting >= rows:
            now = clock()
            if not self._block.fits(until_ns - now):
                break
            self._write(rows, chunk_bytes=None)
            self._block.measured(clock() - now)
        writer = self.writer
        if writer.flush_due(_DEFERRED_CHUNK_BYTES):
            now = clock()
            if writer.pending_bytes >= _FORCED_FLUSH_BYTES or self._flush.fits(until_ns - now):
                writer.flush()
                self._flush.measured(clock() - now)

    def finish(self) -> None:
        """Write every waiting step (the run ended or stopped)."""
        self._write(self._waiting, chunk_bytes=self.writer.chunk_bytes)
        self.writer.maybe_flush()


class TextRecorder:
    """Records a plant's String and Binary outputs (`cosim.wiring.TextChannel`) when they change.

    `record(t_ns, wall_ns)` reads them through `read` (the FMU's own get calls, a
    Python call per recorded step for the plants that have such outputs) and adds a
    message at step 0 and whenever a value differs from the last one written. The
    message goes into the open chunk; the step recorder closes chunks.
    """

    def __init__(self, writer: TraceWriter, topic: str, fields: Sequence[str], types: Sequence[str],
                 read: Callable[[], list[str]]) -> None:
        self.writer, self.fields, self.read = writer, tuple(fields), read
        kinds = ["binary" if t == "Binary" else "string" for t in types]
        self.channel = writer.add_channel(topic, self.fields, [1] * len(self.fields), [""] * len(self.fields),
                                          kinds=kinds)[0]
        self._last: list[str] | None = None

    def record(self, t_ns: int, wall_ns: int) -> None:
        values = self.read()
        if values != self._last:
            self._last = values
            self.writer.add(self.channel, t_ns, json.dumps(dict(zip(self.fields, values))).encode(), wall_ns)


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
    #: field -> kind: number, integer, boolean (string, binary: a text channel's)
    kinds: dict[str, str] = field(default_factory=dict)
    #: the messages' encoding: "cdr" (numbers, integers, booleans) or "json"
    encoding: str = "json"
    #: a Foxglove schema name (``foxglove.FrameTransform``...): not a channel of signals, no `fields`
    foxglove: str = ""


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



#: what to do about a trace that does not read as cosim wrote it
DAMAGED_FIX = "the file changed after its run wrote it (cosim never edits a finished trace): run the scenario again"


@contextlib.contextmanager
def _open(path: str | os.PathLike):
    """The trace file at `path`, open for reading (``with _open(path) as f``).

    A record the mcap library or cosim's own readers cannot parse (a string that is not
    UTF-8, a field cut short, a chunk that does not decompress) leaves the block as one
    CosimError naming the file: a trace is any bytes until read.
    """
    p = Path(path)
    if not p.is_file():
        raise CosimError(f"trace {p} does not exist", where=str(p), fix="give the path of an .mcap file")
    with open(p, "rb") as f:
        if f.read(len(_MAGIC)) != _MAGIC:
            raise CosimError(f"{p} is not an MCAP file (it does not start with the MCAP magic)", where=str(p),
                             fix="give a trace written by cosim run (.mcap)")
        f.seek(0)
        try:
            yield f
        except (McapError, UnicodeDecodeError, struct.error, zstandard.ZstdError, OSError) as exc:
            # OSError: an index that points before the file's start (a seek to a negative offset)
            raise CosimError(f"the trace is damaged: a record does not parse or points outside the file "
                             f"({type(exc).__name__}: {exc})", where=str(p), fix=DAMAGED_FIX) from None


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


def message_decoder(schema, channel) -> Callable[[bytes], dict]:
    """The function that decodes a channel's messages into {field: value or list}: CDR by its
    `MessageLayout` (from the channel's metadata, else its ros2msg schema), JSON by json.loads.

    `schema` and `channel` are the mcap library's records (`schema` may be None). A channel
    in neither encoding raises a `CosimError` naming it.
    """
    if channel.message_encoding == MessageEncoding.JSON:
        return json.loads
    if channel.message_encoding == MessageEncoding.CDR:
        return _cdr_layout(schema, channel).decode
    raise CosimError(f"channel {channel.topic} has message encoding {channel.message_encoding!r}",
                     where=channel.topic, fix="give a trace written by cosim (JSON or CDR channels)")


def _cdr_layout(schema, channel) -> MessageLayout:
    """A CDR channel's `MessageLayout`: from its metadata (`FIELDS_KEY`), else its ros2msg schema."""
    try:
        return (MessageLayout.from_metadata(channel.metadata) if FIELDS_KEY in channel.metadata
                else layout_of_schema(schema.data if schema is not None else b""))
    except (ValueError, KeyError, IndexError, TypeError) as exc:     # json's errors are ValueErrors
        raise CosimError(f"channel {channel.topic}: its {FIELDS_KEY} metadata does not describe a cosim "
                         f"CDR layout ({exc})", where=channel.topic, fix="give a trace written by cosim") from None


_SCHEMA_LINE = re.compile(r"\s*(float64|int64|bool)(?:\[(\d+)\])?\s+(\w+)\s*(?:#\s*(.*))?")


def layout_of_schema(text: bytes) -> MessageLayout:
    """The `MessageLayout` a ros2msg schema of `MessageLayout.schema_text` describes (field names
    from each line's comment, else the ROS 2 name)."""
    kinds = {v: k for k, v in ROS2_TYPES.items()}
    fields, sizes, units, kind_list = [], [], [], []
    for line in text.decode(errors="replace").splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        m = _SCHEMA_LINE.fullmatch(line)
        if m is None:
            raise CosimError(f"a ros2msg schema line cosim does not read: {line!r}",
                             fix="give a trace written by cosim (fields float64, int64 or bool)")
        typ, size, name, comment = m.groups()
        cosim_name, _, unit = (comment or "").partition(", ")
        fields.append(cosim_name.strip() or name)
        sizes.append(int(size or 1))
        units.append(unit.removeprefix("unit: ").replace("dimensionless", "").strip())
        kind_list.append(kinds[typ])
    return MessageLayout(fields, sizes, units, kind_list)


def read_trace(path: str | os.PathLike, *, topics: Sequence[str] | None = None,
               start_ns: int | None = None, end_ns: int | None = None) -> Iterator[tuple[str, int, dict]]:
    """Yield (topic, log time ns, decoded message) over the half-open range [start_ns, end_ns).

    A message is decoded by its channel's encoding (`message_decoder`): CDR (cosim's
    numeric channels) or JSON (text and Foxglove channels, and every channel of a trace
    written before CDR). A finished trace is read through its index in log-time order.
    A trace whose writer never finished (a killed run) is read record by record, in
    file order, up to its last complete record.
    """
    from mcap.reader import make_reader
    from mcap.records import Channel as McapChannel
    from mcap.records import Message
    from mcap.records import Schema as McapSchema

    wanted = set(topics) if topics is not None else None
    decoders: dict[int, Callable[[bytes], dict]] = {}
    with _open(path) as f:
        if _finished(f):
            messages = make_reader(f).iter_messages(topics=topics, starting_at=start_ns, ending_before=end_ns)
            while True:
                try:
                    schema, channel, message = next(messages)
                except StopIteration:
                    return
                except CosimError:
                    raise
                except Exception as exc:    # a chunk that does not decompress, a record cut short
                    raise CosimError(f"the trace is damaged: {type(exc).__name__}: {exc}", where=str(path),
                                     fix=DAMAGED_FIX) from None
                decode = decoders.get(channel.id)
                if decode is None:
                    decode = decoders[channel.id] = message_decoder(schema, channel)
                try:
                    decoded = decode(message.data)
                except ValueError as exc:         # json's errors are ValueErrors too
                    raise _undecodable(path, channel, message.log_time, exc) from None
                yield channel.topic, _log_time(path, channel.topic, message.log_time), decoded
            return
        channels: dict[int, McapChannel] = {}
        schemas: dict[int, McapSchema] = {}
        records = StreamReader(f).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except Exception:  # the file ends mid-record
                return
            if isinstance(record, McapSchema):
                schemas[record.id] = record
            elif isinstance(record, McapChannel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    raise CosimError(f"the trace is damaged: a message of channel {record.channel_id}, which no "
                                     f"Channel record before it defines", where=str(path), fix=DAMAGED_FIX)
                t = _log_time(path, channel.topic, record.log_time)
                if ((wanted is None or channel.topic in wanted) and (start_ns is None or t >= start_ns)
                        and (end_ns is None or t < end_ns)):
                    decode = decoders.get(channel.id)
                    if decode is None:
                        decode = decoders[channel.id] = message_decoder(schemas.get(channel.schema_id), channel)
                    try:
                        decoded = decode(record.data)
                    except ValueError as exc:
                        raise _undecodable(path, channel, t, exc) from None
                    yield channel.topic, t, decoded


def _log_time(path, topic: str, t_ns: int) -> int:
    """A message's log time, checked to be one a run can write (below 2^63 ns: int64, about 292 years)."""
    if t_ns >= 1 << 63:
        raise CosimError(f"the trace is damaged: a message of {topic} has log time {t_ns} ns, past any run's",
                         where=str(path), fix=DAMAGED_FIX)
    return t_ns


def _undecodable(path, channel, t_ns: int, exc: Exception) -> CosimError:
    return CosimError(f"{path}: the message of {channel.topic} at t = {t_ns * 1e-9:.9g} s is not a "
                      f"{channel.message_encoding} message of its schema ({exc})", where=str(path),
                      fix="give a trace written by cosim; a damaged file can be cut to its last whole chunk")


def _json_fields(schema: bytes) -> tuple[list[str], dict[str, str], dict[str, str]]:
    """Fields, units and kinds of a JSON channel's schema (`json_schema`)."""
    try:
        props = json.loads(schema or b"{}").get("properties", {})
    except ValueError:
        props = {}
    units = {name: str(prop.get("description", "")).removeprefix("unit: ").replace("dimensionless", "")
             for name, prop in props.items()}
    kinds = {}
    for name, prop in props.items():
        kind = (prop.get("items", {}) if prop.get("type") == "array" else prop).get("type", "number")
        kinds[name] = ("binary" if prop.get("contentEncoding") == "base16" else kind) if kind == "string" else kind
    return list(props), units, kinds


def _channel_info(record, schema) -> ChannelInfo:
    """A `ChannelInfo` (no counts yet) of an mcap Channel record and its Schema record (or None)."""
    ch = ChannelInfo(record.topic)
    if schema is not None and schema.name.startswith("foxglove."):
        ch.foxglove = schema.name
    elif record.message_encoding == MessageEncoding.CDR:
        layout = _cdr_layout(schema, record)
        ch.fields = list(layout.fields)
        ch.units = dict(zip(layout.fields, layout.units))
        ch.kinds = dict(zip(layout.fields, layout.kinds))
        ch.encoding = "cdr"
    else:
        ch.fields, ch.units, ch.kinds = _json_fields(schema.data if schema is not None else b"")
    return ch


def trace_info(path: str | os.PathLike) -> TraceInfo:
    """Channels (fields, units and kinds, of CDR and JSON channels alike), counts, time span,
    metadata and status of a trace.

    A finished trace is described from its summary and message indexes (`_IndexedTrace`),
    without parsing a record; it is `readable_to_end` if every chunk decompresses to its
    size and CRC. One whose writer never finished is read record by record up to its last
    complete record.
    """
    from mcap.records import Channel as McapChannel
    from mcap.records import Message, Metadata, Schema

    with _open(path) as f:
        indexed = _IndexedTrace.of(f) if _finished(f) else None
        if indexed is not None:
            return indexed.info(str(path))
        channels: dict[int, ChannelInfo] = {}
        meta: dict[str, dict[str, str]] = {}
        schemas: dict[int, Schema] = {}
        to_end = True
        try:
            for record in StreamReader(f).records:  # every record, chunk contents included
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, McapChannel):
                    channels.setdefault(record.id, _channel_info(record, schemas.get(record.schema_id)))
                elif isinstance(record, Message):
                    ch = channels[record.channel_id]
                    ch.count += 1
                    t = record.log_time
                    ch.first_ns = t if ch.first_ns is None else min(ch.first_ns, t)
                    ch.last_ns = t if ch.last_ns is None else max(ch.last_ns, t)
                elif isinstance(record, Metadata):
                    meta[record.name] = dict(record.metadata)
        except CosimError:            # a channel cosim cannot describe: said, not taken for the file's end
            raise
        except Exception:
            to_end = False
    status = meta.get(STATUS_TOPIC, {}).get("status", "unfinished")
    return TraceInfo(str(path), {c.topic: c for c in channels.values()}, meta, status, to_end)


_MESSAGE_INDEX_HEAD = 15        # a Message Index record: opcode, length u64, channel id u16, records' length u32
_unpack_chunk_head = struct.Struct("<BQQQQI").unpack_from     # opcode, length, start, end, uncompressed size, CRC


class _IndexedTrace:
    """A finished trace read through its summary and message indexes (the MCAP spec's
    Summary section, Chunk Index and Message Index records), by `trace_info` and `read_columns`.

    `of` gives None for a file whose summary the mcap library cannot read, or whose
    message indexes do not agree with its chunk indexes: the callers then read it record
    by record. Every offset and length taken from the file is checked against the file
    before it is used.
    """

    def __init__(self, f, summary) -> None:
        self.f, self.summary = f, summary
        f.seek(0, os.SEEK_END)
        self.size = f.tell()
        self._decompress = zstandard.ZstdDecompressor().decompress
        self.chunks = sorted(summary.chunk_indexes, key=lambda ci: ci.chunk_start_offset)
        #: per chunk, {channel id: (log times, offsets in the chunk's records)} (uint64 arrays)
        self.indexes: list[dict[int, tuple[np.ndarray, np.ndarray]]] = [self._message_indexes(ci)
                                                                          for ci in self.chunks]

    @classmethod
    def of(cls, f) -> "_IndexedTrace | None":
        from mcap.reader import SeekingReader

        try:
            summary = SeekingReader(f).get_summary()
            return None if summary is None else cls(f, summary)
        except CosimError:
            raise
        except Exception:        # no summary, or one that does not describe the file
            return None

    def _message_indexes(self, ci) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        if not ci.message_index_offsets:
            return {}
        start = min(ci.message_index_offsets.values())
        if start < 0 or start + ci.message_index_length > self.size:
            raise ValueError("message indexes outside the file")
        self.f.seek(start)
        buf = self.f.read(ci.message_index_length)
        out = {}
        for cid, at in ci.message_index_offsets.items():
            rel = at - start
            if rel < 0 or rel + _MESSAGE_INDEX_HEAD > len(buf) or buf[rel] != Opcode.MESSAGE_INDEX:
                raise ValueError("a message index is not where its chunk index says")
            _, _, rec_cid, n_bytes = struct.unpack_from("<BQHI", buf, rel)
            if rec_cid != cid or n_bytes % 16 or rel + _MESSAGE_INDEX_HEAD + n_bytes > len(buf):
                raise ValueError("a message index of another channel, or cut short")
            pairs = np.frombuffer(buf, dtype="<u8", count=n_bytes // 8, offset=rel + _MESSAGE_INDEX_HEAD)
            out[cid] = (pairs[0::2], pairs[1::2])
        return out

    def intact(self) -> bool:
        """True if every chunk decompresses to its record's size and CRC (zstd and zlib in C: about
        10 ms for 10 MB of records): `info`'s `readable_to_end`."""
        try:
            for ci in self.chunks:
                self.records(ci)
        except Exception:
            return False
        return True

    def info(self, path: str) -> TraceInfo:
        """What `trace_info` reports, from the summary and the message indexes."""
        from mcap.reader import SeekingReader

        summary = self.summary
        channels = {cid: _channel_info(ch, summary.schemas.get(ch.schema_id)) for cid, ch in summary.channels.items()}
        for per_channel in self.indexes:
            for cid, (times, _) in per_channel.items():
                ch = channels.get(cid)
                if ch is None or not len(times):
                    continue
                first, last = int(times.min()), int(times.max())
                ch.count += len(times)
                ch.first_ns = first if ch.first_ns is None else min(ch.first_ns, first)
                ch.last_ns = last if ch.last_ns is None else max(ch.last_ns, last)
        self.f.seek(0)
        meta = {m.name: dict(m.metadata) for m in SeekingReader(self.f).iter_metadata()}
        status = meta.get(STATUS_TOPIC, {}).get("status", "unfinished")
        by_topic: dict[str, ChannelInfo] = {}
        for ch in channels.values():
            by_topic.setdefault(ch.topic, ch)
        return TraceInfo(path, by_topic, meta, status, self.intact())

    def records(self, ci) -> np.ndarray:
        """The uncompressed records of a chunk (uint8), checked by `chunk_records`."""
        start, length = ci.chunk_start_offset, ci.chunk_length
        if start < 0 or length < 40 or start + length > self.size:
            raise ValueError("a chunk outside the file")
        self.f.seek(start)
        return np.frombuffer(chunk_records(self.f.read(length), self._decompress), dtype=np.uint8)


@dataclass(frozen=True)
class ChunkHead:
    """The fields of a Chunk record before its data (MCAP spec, "Chunk"), and where its data is."""

    message_start_time: int
    message_end_time: int
    uncompressed_size: int
    uncompressed_crc: int
    compression: str
    data_at: int
    data_size: int


def chunk_head(record: bytes) -> ChunkHead:
    """The head of one MCAP Chunk record (opcode and length included); ValueError unless it parses
    and the data it announces lie inside the record."""
    try:
        opcode, _, start, end, raw_size, crc = _unpack_chunk_head(record, 0)
        (name_len,) = struct.unpack_from("<I", record, 37)
        name = record[41:41 + name_len].decode()
        (data_len,) = struct.unpack_from("<Q", record, 41 + name_len)
    except (struct.error, UnicodeDecodeError):
        raise ValueError("a Chunk record whose head does not parse") from None
    if opcode != Opcode.CHUNK or 49 + name_len + data_len > len(record):
        raise ValueError("not a whole Chunk record")
    return ChunkHead(start, end, raw_size, crc, name, 49 + name_len, data_len)


def chunk_records(record: bytes, decompress=None) -> bytes:
    """The uncompressed records of one MCAP Chunk record (opcode and length included), checked.

    Raises ValueError unless the record is a whole Chunk whose data decompress (zstd, lz4 or
    none) to the uncompressed size its head gives and, where it has one (not 0, the MCAP
    spec's "no CRC"), its CRC. A zstd or lz4 frame that claims another size than its chunk is not
    decompressed, so a file's bytes never decide an allocation. `decompress`: a
    ``ZstdDecompressor().decompress`` to reuse (one is made otherwise).
    """
    head = chunk_head(record)
    name, raw_size, crc = head.compression, head.uncompressed_size, head.uncompressed_crc
    data = record[head.data_at:head.data_at + head.data_size]
    try:
        if name == "zstd":
            if zstandard.frame_content_size(data) not in (raw_size, -1):
                raise ValueError("a zstd frame that claims another size than its chunk")
            raw = (decompress or zstandard.ZstdDecompressor().decompress)(data, max_output_size=raw_size)
        elif name == "lz4":
            import lz4.frame

            if lz4.frame.get_frame_info(data)["content_size"] not in (raw_size, 0):
                raise ValueError("an lz4 frame that claims another size than its chunk")
            raw = lz4.frame.decompress(data)
        elif name == "":
            raw = data
        else:
            raise ValueError(f"compression {name!r}")
    except (zstandard.ZstdError, RuntimeError, KeyError):      # lz4.frame raises RuntimeError for bad frames
        raise ValueError(f"a chunk whose {name} data do not decompress") from None
    if len(raw) != raw_size or (crc and zlib.crc32(raw) != crc):
        raise ValueError("a chunk whose size or CRC is not its record's")
    return raw


def _layout_dtype(layout: MessageLayout) -> np.dtype:
    """A numpy structured dtype of a CDR message's payload (after the 4-byte header): one field
    a cosim field, a vector as a subarray."""
    formats = {"number": "<f8", "integer": "<i8", "boolean": "u1"}
    names, fmts, offsets, at = [], [], [], 0
    for name, size, kind in zip(layout.fields, layout.sizes, layout.kinds):
        names.append(name)
        fmts.append(formats[kind] if size == 1 else (formats[kind], (size,)))
        offsets.append(layout.value_offsets[at] - len(CDR_LE_HEADER))
        at += size
    return np.dtype({"names": names, "formats": fmts, "offsets": offsets,
                     "itemsize": layout.size - len(CDR_LE_HEADER)})


def read_columns(path: str | os.PathLike, fields: dict[str, Sequence[str]], *, start_ns: int | None = None,
                 end_ns: int | None = None) -> dict[str, tuple[np.ndarray, dict[str, np.ndarray]]]:
    """Fields of topics as arrays: ``{topic: (log times ns (int64, N), {field: float64 (N,) or (N, n)})}``
    over [start_ns, end_ns), in log-time order.

    A finished trace's CDR channels are read a chunk at a time through the message indexes
    (a channel's messages all have one size: one numpy gather per chunk and channel, no
    per-message Python); a JSON channel, or a trace whose writer never finished, through
    `read_trace`, giving the same arrays. A topic the trace lacks gives empty arrays; a
    field its channel lacks raises KeyError naming the fields it has.
    """
    wanted = {topic: list(dict.fromkeys(names)) for topic, names in fields.items()}
    out: dict[str, tuple[np.ndarray, dict[str, np.ndarray]]] = {}
    slow = set(wanted)
    with _open(path) as f:
        indexed = _IndexedTrace.of(f) if _finished(f) else None
        if indexed is not None:
            try:
                out = _indexed_columns(indexed, wanted, start_ns, end_ns)
            except (KeyError, CosimError):      # a field the channel lacks; a channel cosim cannot read
                raise
            except Exception:     # the file does not hold what its indexes say (or a chunk does not
                out = {}          # decompress): read it record by record, which says what is wrong
            slow = set(wanted) - set(out)
    if slow:
        out.update(_message_columns(path, {tp: wanted[tp] for tp in slow}, start_ns, end_ns))
    return {topic: out[topic] for topic in wanted}


def _indexed_columns(indexed: _IndexedTrace, wanted: dict[str, list[str]], start_ns, end_ns) -> dict:
    """`read_columns` of the CDR channels of `wanted` in a finished trace (the others are left out)."""
    summary = indexed.summary
    channels_of = collections.Counter(ch.topic for ch in summary.channels.values())
    by_topic = {}
    for cid, ch in summary.channels.items():
        # a topic on several channels is left to read_trace, whose order decides between them
        if ch.topic in wanted and ch.message_encoding == MessageEncoding.CDR and channels_of[ch.topic] == 1:
            layout = _cdr_layout(summary.schemas.get(ch.schema_id), ch)
            missing = [name for name in wanted[ch.topic] if name not in layout.fields]
            if missing:
                raise KeyError(f"{ch.topic} has no field {missing[0]!r}; fields: {', '.join(layout.fields)}")
            by_topic[ch.topic] = (cid, layout, _layout_dtype(layout))
    lo, hi = (start_ns if start_ns is not None else 0), (end_ns if end_ns is not None else 1 << 64)
    parts: dict[str, list] = {topic: [] for topic in by_topic}
    cids = {cid: topic for topic, (cid, _, _) in by_topic.items()}
    for ci, per_channel in zip(indexed.chunks, indexed.indexes):
        present = [cid for cid in per_channel if cid in cids]
        if not present or ci.message_end_time < lo or ci.message_start_time >= hi:
            continue
        records = indexed.records(ci)
        for cid in present:
            topic = cids[cid]
            _, layout, dtype = by_topic[topic]
            times, offsets = per_channel[cid]
            keep = (times >= lo) & (times < hi)
            times, offsets = times[keep], offsets[keep]
            if not len(times):
                continue
            width = _HEAD_BYTES + layout.size
            if int(offsets.max()) + width > len(records):
                raise ValueError("a message beyond its chunk")
            rows = records[offsets.astype(np.intp)[:, None] + np.arange(width)]
            heads_ok = ((rows[:, 0] == Opcode.MESSAGE).all()
                        and (rows[:, 1:9].copy().view("<u8")[:, 0] == 22 + layout.size).all()
                        and (rows[:, 9:11].copy().view("<u2")[:, 0] == cid).all()
                        and (rows[:, 15:23].copy().view("<u8")[:, 0] == times).all()
                        and (rows[:, _HEAD_BYTES:_HEAD_BYTES + 2] == np.frombuffer(CDR_LE_HEADER[:2], np.uint8)).all())
            if not heads_ok:
                raise ValueError("a message index that points at no message of its channel")
            payload = np.ascontiguousarray(rows[:, _HEAD_BYTES + len(CDR_LE_HEADER):]).view(dtype)[:, 0]
            parts[topic].append((times.astype(np.int64), payload))
    out = {}
    for topic, chunks in parts.items():
        names = wanted[topic]
        if not chunks:          # as `_message_columns` gives them
            out[topic] = (np.zeros(0, dtype=np.int64), {n: np.zeros(0) for n in names})
            continue
        times = np.concatenate([t for t, _ in chunks])
        payload = np.concatenate([p for _, p in chunks])
        order = np.argsort(times, kind="stable")
        out[topic] = (times[order], {n: payload[n][order].astype(np.float64) for n in names})
    return out
def _message_columns(path, wanted: dict[str, list[str]], start_ns, end_ns) -> dict:
    """`read_columns` message by message (`read_trace`): JSON channels, unfinished traces."""
    times: dict[str, list[int]] = {topic: [] for topic in wanted}
    values: dict[str, dict[str, list]] = {topic: {n: [] for n in names} for topic, names in wanted.items()}
    for topic, t_ns, msg in read_trace(path, topics=list(wanted), start_ns=start_ns, end_ns=end_ns):
        for name, column in values[topic].items():
            if name not in msg:
                raise KeyError(f"{topic} has no field {name!r}; fields: {', '.join(msg)}")
            column.append(msg[name])
        times[topic].append(t_ns)
    return {topic: (np.array(times[topic], dtype=np.int64),
                    {n: np.array(v, dtype=float) for n, v in values[topic].items()}) for topic in wanted}


def export_csv(path: str | os.PathLike, out_dir: str | os.PathLike) -> list[Path]:
    """Write one CSV per channel, and ``units.csv``; return the files written.

    A channel's CSV has a header line, then one line per message: ``t`` (simulated
    time, s), then one column per scalar (a vector field ``q`` of size n gives
    ``q[1]``..``q[n]``), numbers in full precision (repr), in the field's SI unit.
    ``units.csv`` has the columns ``file, column, unit`` for every column of every
    CSV written (``""``: dimensionless), since the channel CSVs hold numbers only
    (``pandas.read_csv`` and MATLAB's ``readtable`` take them as they are).
    Foxglove's channels (``/frames/...``, ``/scene/...``: `cosim.foxglove`) are not exported.
    """
    info = trace_info(path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, tuple] = {}
    written = []
    unit_rows: list[tuple[str, str, str]] = []
    try:
        signals = [tp for tp, ch in info.channels.items() if not ch.foxglove]   # not Foxglove's frames, scene
        for topic, t_ns, msg in read_trace(path, topics=signals):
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
            for v in msg.values():     # a boolean field as 1 or 0, a number readers take; text as it is
                row += [x if isinstance(x, str) else repr(int(x) if isinstance(x, bool) else x)
                        for x in (v if isinstance(v, list) else [v])]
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
