"""One trace from the parts the processes of a distributed run write as they go.

Index: `parts_dir`, `part_path`, `merge_parts`, `recover`, `list_parts`, `part_end_ns`, `PartSummary`,
`ID_SPAN`.

Every process of a lockstep or realtime run (the orchestrator, each station, each
separate controller) writes its own channels to ``<trace>.parts/<process>.mcap`` as the
run goes, like any trace: zstd chunks closed at 32 KiB or every couple of seconds, each
written whole in one system call, so a process killed at any instant leaves a file
readable up to its last closed chunk. At the end the orchestrator assembles the one
trace from the parts and removes the folder; ``cosim trace merge`` and ``cosim trace
recover`` do the same later, for the parts a killed run left.

Merging copies each part's chunks as they are, compressed, with their message indexes
(MCAP lets chunks overlap in time; readers that want log-time order merge them, as
mcap's own reader does), then writes one summary. That needs schema and channel ids no
two parts share: each process's `cosim.trace.TraceWriter` numbers its own from
``ID_SPAN * <its index>`` (`id_base`). The merge holds one chunk in memory at a time,
whatever the run's length. A part whose writer never finished (its process was killed)
is read record by record: each chunk is decompressed and checked, its message indexes
are rebuilt, and the file's cut tail is left out.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Footer, Metadata, Schema

from .errors import CosimError
from .trace import _MAGIC, STATUS_TOPIC, ChunkHead, TraceWriter, chunk_head, chunk_records

#: Ids each process's schemas and channels take (MCAP ids are 16-bit: 65 processes at most).
ID_SPAN = 1000
_HEAD = struct.Struct("<BQ")
_INDEX_HEAD = struct.Struct("<BQHI")
_MESSAGE_FIELDS = struct.Struct("<HIQ")     # channel id, sequence, log time (after the record head)
#: the merged file is written here first, then renamed: a merge stopped half-way leaves no trace file
_MERGING = "merging.tmp"


def parts_dir(trace: str | os.PathLike) -> Path:
    """The folder of a trace's parts: ``<trace>.parts`` beside it."""
    p = Path(trace)
    return p.with_name(p.name + ".parts")


def part_path(folder: str | os.PathLike, process: str) -> Path:
    """The part file of one process in a parts folder."""
    return Path(folder) / f"{process.replace('/', '_')}.mcap"


@dataclass
class PartSummary:
    """What one part holds, as the merge found it."""

    process: str
    path: Path
    finished: bool              # its writer closed it (status record and summary written)
    status: str                 # its status record's, ``unfinished`` if it has none
    info: dict[str, str] = field(default_factory=dict)   # its status record
    end_ns: int | None = None   # log time of its last message
    messages: int = 0
    cut_bytes: int = 0          # bytes past its last whole chunk (a killed process's file)
    damaged: bool = False       # finished, but a chunk failed its check: the part ends before it


def list_parts(folder: str | os.PathLike) -> dict[str, Path]:
    """Process name -> part file of every part in a parts folder (its ``process`` metadata, else its name)."""
    d = Path(folder)
    if not d.is_dir():
        raise CosimError(f"{d} is not a folder of trace parts", where=str(d),
                         fix="give the <trace>.parts folder a distributed run left (cosim trace recover TRACE "
                             "finds it from the trace's path)")
    found = {}
    for p in sorted(d.glob("*.mcap")):
        meta = _cosim_metadata(p)
        found[meta.get("process", p.stem)] = p
    if not found:
        raise CosimError(f"{d} holds no part (.mcap file)", where=str(d),
                         fix="a run that finished merged its parts and removed the folder: its trace is complete")
    return found


def _records(f, start: int, *, read_body=lambda op: True) -> Iterator[tuple[int, int, bytes | None]]:
    """(opcode, offset, whole record or None) of each complete top-level record from `start`.

    Stops at the file's end, at a record cut short, at the Data End record, or at the
    footer. `read_body(opcode)` False: the record is skipped, not read (None).
    """
    f.seek(0, os.SEEK_END)
    size = f.tell()
    at = start
    while at + _HEAD.size <= size:
        f.seek(at)
        head = f.read(_HEAD.size)
        op, n = _HEAD.unpack(head)
        end = at + _HEAD.size + n
        if end > size:
            return
        if op in (Opcode.DATA_END, Opcode.FOOTER):
            yield op, at, None
            return
        yield op, at, head + f.read(n) if read_body(op) else None
        at = end


class _Damaged(Exception):
    """A record of a part that does not parse as the record its opcode names."""


def _parse(record_type, record: bytes):
    try:
        return record_type.read(ReadDataStream(io.BytesIO(record[_HEAD.size:])))
    except Exception as exc:     # any bytes: a field cut short, a string that is not UTF-8, ...
        raise _Damaged(f"a {record_type.__name__} record that does not parse ({type(exc).__name__})") from None


@contextlib.contextmanager
def _reading(path: Path, at: list[int]):
    """Turn a damaged record of part `path` (at byte ``at[0]``) into one CosimError naming both."""
    try:
        yield
    except _Damaged as exc:
        raise CosimError(f"{path} is damaged: {exc} at byte {at[0]}", where=str(path),
                         fix="the part was changed after its process wrote it: get it again from that "
                             "process's host, or move it out of the parts folder to merge the others") from None


def _cosim_metadata(path: Path) -> dict[str, str]:
    """A trace's ``cosim`` metadata record (written right after its header), {} if it has none."""
    at = [0]
    try:
        with open(path, "rb") as f, _reading(path, at):
            if not _mcap_start(f, path):
                return {}
            for op, at[0], record in _records(f, len(_MAGIC)):
                if op == Opcode.METADATA:
                    meta = _parse(Metadata, record)
                    if meta.name == "cosim":
                        return dict(meta.metadata)
                elif op == Opcode.CHUNK:
                    break
    except OSError as exc:
        raise CosimError(f"cannot read {path}: {exc.strerror}", where=str(path), fix="check the file") from None
    return {}


def _mcap_start(f, path: Path) -> bool:
    """True if the file starts with the MCAP magic, False if it is shorter (a process killed at once)."""
    start = f.read(len(_MAGIC))
    if start == _MAGIC:
        return True
    if _MAGIC.startswith(start):
        return False
    raise CosimError(f"{path} is not an MCAP file (it does not start with the MCAP magic)", where=str(path),
                     fix="a parts folder holds the .mcap parts cosim's processes wrote; move other files away")


def _summary_channels(f) -> tuple[list[Schema], list[Channel]] | None:
    """The schemas and channels of a finished trace's summary section (None if it has none).

    Raises `_Damaged` if one of its records does not parse.
    """
    f.seek(-(len(_MAGIC) + 29), os.SEEK_END)
    footer = f.read(29)
    if footer[0] != Opcode.FOOTER:
        return None
    summary_start = _parse(Footer, footer).summary_start
    if not summary_start:
        return None
    schemas, channels = [], []
    wanted = (Opcode.SCHEMA, Opcode.CHANNEL)
    for op, _, record in _records(f, summary_start, read_body=lambda op: op in wanted):
        if op == Opcode.SCHEMA:
            schemas.append(_parse(Schema, record))
        elif op == Opcode.CHANNEL:
            channels.append(_parse(Channel, record))
    return schemas, channels


def _chunk_head(record: bytes) -> ChunkHead:
    """`cosim.trace.chunk_head`, its ValueError a `_Damaged`."""
    try:
        return chunk_head(record)
    except ValueError as exc:
        raise _Damaged(str(exc)) from None


def _rebuilt_indexes(records: bytes, found: dict) -> list[tuple[int, bytes]]:
    """The Message Index records of a chunk's uncompressed records; its schemas and channels go to `found`.

    Raises `_Damaged` for records that do not parse (a CRC proves no more than that the
    chunk is the one its writer wrote).
    """
    entries: dict[int, list[tuple[int, int]]] = {}
    at, n = 0, len(records)
    while at + _HEAD.size <= n:
        op, length = _HEAD.unpack_from(records, at)
        body = at + _HEAD.size
        if body + length > n:
            raise _Damaged("a chunk whose last record ends past the chunk")
        if op == Opcode.MESSAGE:
            if length < _MESSAGE_FIELDS.size:
                raise _Damaged("a Message record shorter than its fields")
            cid, _, t = _MESSAGE_FIELDS.unpack_from(records, body)
            entries.setdefault(cid, []).append((t, at))
        elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
            found.setdefault((op, struct.unpack_from("<H", records, body)[0]),
                             _parse(Schema if op == Opcode.SCHEMA else Channel, records[at:body + length]))
        at = body + length
    out = []
    for cid in sorted(entries):
        data = b"".join(struct.pack("<QQ", t, off) for t, off in entries[cid])
        out.append((cid, _INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + len(data), cid, len(data)) + data))
    return out


def _checked_chunk(record: bytes, decompress, found: dict) -> tuple[tuple | None, list]:
    """((record, head), rebuilt message indexes) of a chunk whose data decompress to their size and CRC
    (`cosim.trace.chunk_records`) and parse; (None, []) for one that does not (its schemas and
    channels go to `found`)."""
    seen: dict = {}
    try:
        c = _chunk_head(record)
        indexes = _rebuilt_indexes(chunk_records(record, decompress), seen)
    except (_Damaged, ValueError):
        return None, []
    for key, value in seen.items():
        found.setdefault(key, value)
    return (record, c), indexes


def _copy_part(writer: TraceWriter, process: str, path: Path, ids: dict) -> PartSummary:
    """Copy one part's chunks into `writer`; register its schemas and channels; what it held.

    A finished part's chunks are copied with the message indexes its writer wrote. An
    unfinished one's (or one whose summary does not parse) are each decompressed and
    checked against their CRC, and indexed from their records; the first that fails
    ends the part there, as a cut would. Any other record that does not parse (a
    Metadata record, a finished part's chunk head) is a CosimError naming the part.
    """
    part = PartSummary(process, path, finished=False, status="unfinished")
    at = [0]
    with open(path, "rb") as f, _reading(path, at):
        if not _mcap_start(f, path):
            return part         # its process died before it wrote its header: nothing recorded
        f.seek(-len(_MAGIC), os.SEEK_END)
        part.finished = f.tell() > len(_MAGIC) and f.read(len(_MAGIC)) == _MAGIC
        try:
            listed = _summary_channels(f) if part.finished else None
        except _Damaged:
            listed = None       # read it as an unfinished part is read: every chunk checked
        found: dict = {}
        decompress = zstandard.ZstdDecompressor().decompress
        chunk, indexes, end = None, [], len(_MAGIC)

        def copy() -> None:
            if chunk is not None:
                raw, c = chunk
                writer.copy_chunk(raw, indexes, start_ns=c.message_start_time, end_ns=c.message_end_time,
                                  compression=c.compression, compressed_size=c.data_size,
                                  uncompressed_size=c.uncompressed_size)
                part.messages += sum((len(i) - 15) // 16 for _, i in indexes)
                if indexes:
                    part.end_ns = max(part.end_ns or 0, c.message_end_time)

        for op, at[0], record in _records(f, len(_MAGIC)):
            if op == Opcode.CHUNK:
                copy()
                if listed is not None:
                    chunk, indexes = (record, _chunk_head(record)), []
                else:                   # check the chunk, index it from its records
                    chunk, indexes = _checked_chunk(record, decompress, found)
                    if chunk is None:
                        part.damaged = part.finished
                        break
            elif op == Opcode.MESSAGE_INDEX and listed is not None:
                if len(record) < _HEAD.size + 2:
                    raise _Damaged("a Message Index record shorter than its channel id")
                indexes.append((struct.unpack_from("<H", record, _HEAD.size)[0], record))
            elif op == Opcode.METADATA:
                meta = _parse(Metadata, record)
                if meta.name == STATUS_TOPIC:
                    part.info = dict(meta.metadata)
            end = at[0] + (len(record) if record is not None else 0)
        copy()
        f.seek(0, os.SEEK_END)
        part.cut_bytes = max(f.tell() - end, 0) if part.damaged or not part.finished else 0
    if listed is not None:
        schemas, channels = listed
    else:
        schemas = [v for (op, _), v in sorted(found.items()) if op == Opcode.SCHEMA]
        channels = [v for (op, _), v in sorted(found.items()) if op == Opcode.CHANNEL]
    by_id = {s.id: s for s in schemas}
    for ch in channels:
        if ch.id in ids:
            raise CosimError(f"parts {ids[ch.id]!r} and {process!r} both have channel id {ch.id} "
                             f"({ch.topic})", where=str(path),
                             fix="merge the parts of one run only (each process of a run has its own ids)")
        ids[ch.id] = process
        if ch.schema_id in by_id:
            writer.adopt(by_id[ch.schema_id], ch)
    part.status = "damaged" if part.damaged else part.info.get("status", "unfinished") if part.finished \
        else "unfinished"
    return part


def merge_parts(parts: dict[str, Path], *, out: str | os.PathLike, metadata: dict[str, str] | None = None,
                status: str | None = None, info: dict[str, str] | None = None,
                recovered: bool = False) -> tuple[str, list[PartSummary]]:
    """Assemble one trace from processes' parts; return its status and what each part held.

    Parameters
    ----------
    parts : mapping of process name to part file
    out : path
        The merged trace (written beside, then renamed: never half a file).
    metadata : mapping or None
        Its ``cosim`` record; None: the orchestrator's part's (or the first part's).
    status, info : str, mapping or None
        Its status record (the orchestrator knows how the run ended). None: from the
        parts (`parts_status`); ``recovered`` marks a run that did not merge its own
        parts, which is never ``complete``.
    """
    out = Path(out)
    if metadata is None:
        first = parts.get("orchestrator", next(iter(parts.values()), None))
        metadata = {k: v for k, v in _cosim_metadata(first).items() if k not in ("versions", "started", "process")} \
            if first is not None else {}
    tmp = out.with_name(out.name + "." + _MERGING)
    summaries: list[PartSummary] = []
    try:
        with TraceWriter(tmp, metadata=metadata) as writer:
            ids: dict[int, str] = {}
            for process, path in sorted(parts.items()):
                summaries.append(_copy_part(writer, process, path, ids))
            if status is None:
                status, derived = parts_status(summaries, metadata, recovered=recovered)
                info = {**derived, **(info or {})}
            writer.set_status(status, **(info or {}), nodes_recorded=json.dumps(sorted(parts)))
        os.replace(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return status, summaries


def parts_status(parts: list[PartSummary], metadata: dict[str, str], *,
                 recovered: bool) -> tuple[str, dict[str, str]]:
    """The status and status fields of a trace assembled from `parts` by `merge_parts` alone.

    ``complete`` only if every part finished complete and the run merged them
    (`recovered` False); else the gravest of the parts' (diverged, interrupted,
    incomplete), ``incomplete`` at least. ``steps``: the steps every part recorded.
    """
    try:
        h_ns = int(metadata.get("h_ns", 0) or 0)
    except ValueError:
        raise CosimError(f"the parts' cosim metadata give h_ns = {metadata.get('h_ns')!r}, not a whole number "
                         f"of nanoseconds", fix="the part holding the cosim record (the orchestrator's) was "
                         "changed after it was written: get it again, or merge the others") from None
    statuses = {p.status for p in parts}
    status = next((s for s in ("diverged", "interrupted") if s in statuses), "incomplete")
    if statuses == {"complete"} and not recovered:
        status = "complete"
    ends = [p.end_ns for p in parts if p.end_ns is not None]
    lines = []
    for p in parts:
        what = ("damaged: its chunks from the first that fails its check on are left out" if p.damaged
                else (p.info.get("message") or p.status) if p.finished
                else "unfinished (its process was killed or lost)")
        lines.append(f"{p.process}: {what}, recorded to t = {(p.end_ns or 0) / 1e9:.6g} s")
    head = "recovered from the parts a run left" if recovered else "merged from parts"
    info = {"message": f"{head}: " + "; ".join(lines)}
    if ends and h_ns:
        info["steps"] = str(min(ends) // h_ns)
    return status, info


def recover(trace: str | os.PathLike) -> tuple[str, list[PartSummary]]:
    """Assemble the trace a killed run left in ``<trace>.parts`` into `trace`; remove the parts once merged.

    The status is the parts' (`parts_status`), never ``complete``: the run did not
    finish its trace itself.
    """
    folder = parts_dir(trace)
    if not folder.is_dir():
        raise CosimError(f"no parts of {trace} to recover: {folder} does not exist", where=str(trace),
                         fix="an inline run writes its trace itself (a killed one reads up to its last closed "
                             "chunk), and a distributed run that merged its trace removed its parts: cosim trace "
                             "info shows the trace's status")
    status, parts = merge_parts(list_parts(folder), out=trace, recovered=True)
    shutil.rmtree(folder, ignore_errors=True)
    return status, parts


def part_end_ns(path: str | os.PathLike) -> int | None:
    """Log time of the last message of a part's last whole chunk (the chunks' headers only), None if none."""
    end = None
    try:
        with open(path, "rb") as f:
            for op, at, _ in _records(f, len(_MAGIC), read_body=lambda op: False):
                if op == Opcode.CHUNK:
                    f.seek(at + _HEAD.size + 8)
                    field = f.read(8)
                    if len(field) == 8:
                        end = max(end or 0, struct.unpack("<Q", field)[0])
    except OSError:
        return None
    return end
