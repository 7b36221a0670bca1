"""cosim's batched MCAP writer writes what mcap's own Writer writes, message for message.

The reference is the straightforward recording path, kept here: each channel's CDR message
packed value by value with struct (`reference_message`: the 4-byte CDR_LE header, float64,
int64 and bool values each aligned to its size from the header's end), handed to mcap's
`Writer.add_message`, a chunk closed at 32 KiB of message data. Both files are read back
with the mcap library, and the messages are decoded by mcap-ros2-support's CDR decoder
(independent of cosim's) from the schema alone.
"""

from __future__ import annotations

import numpy as np
import pytest
from mcap.reader import NonSeekingReader, SeekingReader, make_reader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from cosim import trace
from cosim.trace import MessageLayout, StepRecorder, TraceWriter, read_trace, trace_info

#: (topic, fields, sizes): scalars, vectors, a channel of one value, names ROS 2 does not allow
LAYOUT = [
    ("/plants/robot", ["q", "qd", "p", "R"], [6, 6, 3, 9]),
    ("/plants/mass", ["x", "v", "a", "F_b", "F", "F_ext"], [1] * 6),
    ("/controllers/c", ['odd "%r" key', "u"], [1, 2]),
    ("/links/mass/x/c/x", ["value"], [1]),
]
N_VALUES = sum(sum(sizes) for _, _, sizes in LAYOUT)


def rows(steps: int, *, seed: int = 0) -> np.ndarray:
    """Values of every kind a run records: full precision, tiny, huge, zeros, -0.0, integers."""
    rng = np.random.default_rng(seed)
    out = rng.normal(size=(steps, N_VALUES)) * 10.0 ** rng.integers(-12, 18, size=(steps, N_VALUES))
    out[:, 0] = 0.0
    out[:, 1] = -0.0
    out[:, 2] = 3000.0
    out[::3, 3] = np.round(out[::3, 3], 2)
    return out


def reference_message(sizes, kinds, values) -> bytes:
    """A channel's CDR message as a straightforward packer writes it, value by value: the CDR_LE
    header, then a float64 (struct "<d"), an int64 (int(v), "<q") or a bool (v != 0, one byte),
    each float64 and int64 preceded by zero bytes up to a multiple of 8 from the header's end."""
    import struct

    out, at = bytearray(b"\x00\x01\x00\x00"), 0
    for size, kind in zip(sizes, kinds):
        for v in values[at:at + size]:
            if kind == "boolean":
                out += b"\x01" if v != 0 else b"\x00"
                continue
            out += b"\x00" * (-(len(out) - 4) % 8)
            out += struct.pack("<d", v) if kind == "number" else struct.pack("<q", int(v))
        at += size
    return bytes(out)


def write_reference(path, data: np.ndarray) -> None:
    """The straightforward path: each message packed alone, Writer.add_message, a flush at 32 KiB."""
    with open(path, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD, chunk_size=2 ** 62)
        writer.start()
        channels, a = [], 0
        for topic, fields, sizes in LAYOUT:
            layout = MessageLayout(fields, sizes, ["m"] * len(fields))     # its schema text and metadata
            sid = writer.register_schema(trace._schema_name(topic), SchemaEncoding.ROS2, layout.schema_text(topic))
            channels.append((writer.register_channel(topic, MessageEncoding.CDR, sid, metadata=layout.metadata()),
                             sizes, a, a + sum(sizes)))
            a += sum(sizes)
        pending = 0
        for k, row in enumerate(data):
            values = row.tolist()
            for cid, sizes, a, b in channels:
                message = reference_message(sizes, ["number"] * len(sizes), values[a:b])
                writer.add_message(cid, k * 700_000, message, 10 ** 18 + 17 * k)
                pending += len(message)
                if pending >= 1 << 15:
                    writer.flush()
                    pending = 0
        writer.finish()


def write_cosim(path, data: np.ndarray, *, deferred: bool = False) -> None:
    with TraceWriter(path, metadata={"scenario": "test"}) as writer:
        channels, a = [], 0
        for topic, fields, sizes in LAYOUT:
            cid, layout = writer.add_channel(topic, fields, sizes, ["m"] * len(fields))
            channels.append((cid, layout, N_VALUES - 1 - np.arange(a, a + sum(sizes))))   # Y holds them reversed
            a += sum(sizes)
        recorder = StepRecorder(writer, channels, deferred=deferred)
        Y = np.empty(N_VALUES)
        for k, row in enumerate(data):
            Y[::-1] = row
            recorder.record(k * 700_000, Y, 10 ** 18 + 17 * k)
        recorder.finish()
        writer.set_status("complete")


def contents(reader):
    """Each channel's schema, and every message in file order (one pass: a NonSeekingReader allows one)."""
    schemas, messages = {}, []
    for s, c, m in reader.iter_messages(log_time_order=False):
        schemas[c.topic] = (s.name, s.encoding, s.data)
        messages.append((c.topic, c.message_encoding, m.log_time, m.publish_time, m.data))
    return schemas, messages


@pytest.fixture(scope="module")
def traces(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fast")
    data = rows(3000)
    write_reference(tmp / "reference.mcap", data)
    write_cosim(tmp / "cosim.mcap", data)
    return tmp / "reference.mcap", tmp / "cosim.mcap"


def test_the_messages_are_those_of_the_previous_path(traces):
    reference, fast = traces
    with open(reference, "rb") as f:
        expected = contents(make_reader(f))
    with open(fast, "rb") as f:
        got = contents(SeekingReader(f))
    assert got == expected
    assert len(got[1]) == 3000 * len(LAYOUT)
    with open(fast, "rb") as f:       # record by record, chunk contents included
        assert contents(NonSeekingReader(f)) == expected


def test_the_summary_lets_readers_seek_by_topic_and_time(traces):
    def summary_and_window(path):
        with open(path, "rb") as f:
            reader = SeekingReader(f)
            return reader.get_summary(), [(c.topic, m.log_time, m.data) for _, c, m in reader.iter_messages(
                topics=["/plants/mass"], starting_at=1000 * 700_000, ending_before=1200 * 700_000)]

    reference, fast = traces
    ref_summary, ref_window = summary_and_window(reference)
    summary, window = summary_and_window(fast)
    assert window == ref_window
    assert [t for _, t, _ in window] == [k * 700_000 for k in range(1000, 1200)]
    stats, ref_stats = summary.statistics, ref_summary.statistics
    assert (stats.message_count, stats.channel_message_counts, stats.message_start_time, stats.message_end_time,
            stats.schema_count, stats.channel_count) == \
        (ref_stats.message_count, ref_stats.channel_message_counts, ref_stats.message_start_time,
         ref_stats.message_end_time, ref_stats.schema_count, ref_stats.channel_count)
    assert stats.chunk_count == len(summary.chunk_indexes) > 5
    assert [m.name for m in summary.metadata_indexes] == ["cosim", "cosim.status"]
    # a chunk closes at the message that brings it to 32 KiB of message data (or after 2 s)
    for data, indexes in chunks_and_indexes(fast):
        offsets = sorted(offset for index in indexes for _, offset in index.records)
        sizes = [int.from_bytes(data[offset + 1:offset + 9], "little") - 22 for offset in offsets]
        assert sum(sizes[:-1]) < 1 << 15


def chunks_and_indexes(path):
    """[(decompressed records of a chunk, its message indexes)] in file order."""
    import zstandard
    from mcap.records import Chunk, MessageIndex
    from mcap.stream_reader import StreamReader

    out = []
    with open(path, "rb") as f:
        for record in StreamReader(f, emit_chunks=True).records:
            if isinstance(record, Chunk):
                out.append((zstandard.decompress(record.data, max_output_size=record.uncompressed_size), []))
            elif isinstance(record, MessageIndex):
                out[-1][1].append(record)
    return out


def test_message_indexes_point_at_each_message(traces):
    _, fast = traces
    n = 0
    for data, indexes in chunks_and_indexes(fast):
        for index in indexes:
            for log_time, offset in index.records:
                assert data[offset] == 0x05     # a Message record starts there, of that channel and time
                assert int.from_bytes(data[offset + 9:offset + 11], "little") == index.channel_id
                assert int.from_bytes(data[offset + 15:offset + 23], "little") == log_time
                n += 1
    assert n == 3000 * len(LAYOUT)


def test_a_file_cut_after_any_chunk_reads_to_its_last_whole_chunk(traces, tmp_path):
    _, fast = traces
    expected = list(read_trace(fast))
    whole = fast.read_bytes()
    with open(fast, "rb") as f:
        chunk_indexes = make_reader(f).get_summary().chunk_indexes
    counts = np.cumsum([sum(len(i.records) for i in indexes) for _, indexes in chunks_and_indexes(fast)])
    rng = np.random.default_rng(1)
    for i in (0, 2, len(chunk_indexes) // 2, len(chunk_indexes) - 1):
        index = chunk_indexes[i]
        end = index.chunk_start_offset + index.chunk_length + index.message_index_length
        nxt = chunk_indexes[i + 1].chunk_start_offset + 40 if i + 1 < len(chunk_indexes) else len(whole) - 1
        for cut in {end, int(rng.integers(end, nxt))}:       # a SIGKILL at some byte after chunk i
            (tmp_path / "cut.mcap").write_bytes(whole[:cut])
            assert list(read_trace(tmp_path / "cut.mcap")) == expected[:counts[i]]


@pytest.mark.parametrize("after_steps", [300, 1279, 2559])     # 1279, 2559: as 256 steps are formatted
def test_a_ctrl_c_anywhere_in_the_recording_leaves_a_consistent_trace(tmp_path, after_steps):
    """SIGINT arrives wherever the recording is; the loop stops, finishes the recorder, closes the file."""
    import os
    import subprocess

    data = rows(20_000, seed=after_steps)
    # a process that sends the SIGINT when told: it needs no GIL, so it lands within ~0.1 ms,
    # inside the formatting of 256 steps where one is due
    sender = subprocess.Popen(["sh", "-c", f"read go && kill -INT {os.getpid()}"], stdin=subprocess.PIPE)
    path = tmp_path / "t.mcap"
    stopped_at = None
    with TraceWriter(path, metadata={}) as writer:
        channels, a = [], 0
        for topic, fields, sizes in LAYOUT:
            cid, layout = writer.add_channel(topic, fields, sizes, [""] * len(fields))
            channels.append((cid, layout, np.arange(a, a + sum(sizes))))
            a += sum(sizes)
        recorder = StepRecorder(writer, channels)
        try:
            for k, row in enumerate(data):
                if k == after_steps:
                    sender.stdin.write(b"go\n")
                    sender.stdin.flush()
                recorder.record(k * 1_000_000, row, k)
        except KeyboardInterrupt:     # as the step loop does: stop, write what waits
            stopped_at = k
        finally:
            recorder.finish()
            sender.stdin.close()
            sender.wait()
        writer.set_status("interrupted", message=f"at step {stopped_at}")
    assert stopped_at is not None and stopped_at < len(data)
    with open(path, "rb") as f:
        reader = SeekingReader(f)
        summary = reader.get_summary()
        messages = [(c.topic, m.log_time) for _, c, m in reader.iter_messages(log_time_order=False)]
    info = trace_info(path)
    assert info.status == "interrupted" and info.readable_to_end
    assert len(messages) == len(set(messages)) == summary.statistics.message_count      # none twice
    # every step before the one interrupted is there, and each message is where its index says
    for topic, _, _ in LAYOUT:
        assert {t for tp, t in messages if tp == topic} >= {k * 1_000_000 for k in range(stopped_at)}
    n = 0
    for chunk, indexes in chunks_and_indexes(path):
        for index in indexes:
            for log_time, offset in index.records:
                assert int.from_bytes(chunk[offset + 9:offset + 11], "little") == index.channel_id
                assert int.from_bytes(chunk[offset + 15:offset + 23], "little") == log_time
                n += 1
    assert n == len(messages)


def special_rows(steps: int, n: int, *, seed: int) -> np.ndarray:
    """Random float64 bit patterns (every exponent, subnormals, nan), with inf, -0.0, 1e300 and both
    notation switches (1e-4, 1e-5, 1e16) scattered in."""
    rng = np.random.default_rng(seed)
    out = rng.integers(0, 2 ** 64, size=(steps, n), dtype=np.uint64).view(np.float64)
    specials = np.array([np.inf, -np.inf, np.nan, 0.0, -0.0, 1e300, -1e300, 5e-324, 2.2250738585072014e-308,
                         1e-4, 1e-5, 2.5e-05, -1.5e-5, 9.999999999999999e-05, 1e16, 9999999999999998.0, 1e-7])
    where = rng.uniform(size=out.shape) < 0.3
    out[where] = rng.choice(specials, size=int(where.sum()))
    scale = rng.uniform(size=out.shape) < 0.4          # and plenty of ordinary magnitudes
    out[scale] = rng.normal(size=int(scale.sum())) * 10.0 ** rng.uniform(-8, 18, size=int(scale.sum()))
    return out


def test_each_block_built_message_is_the_straightforward_packers_and_decodes_to_its_values(tmp_path):
    from mcap_ros2.decoder import DecoderFactory

    layout = [("/plants/robot", ["q", "n", "flag", 'odd "%r" \\ key', "e"], [6, 1, 2, 1, 3],
               ["number", "integer", "boolean", "number", "number"]),
              ("/plants/counts", ["i"], [3], ["integer"]),
              ("/links/a/x/b/x", ["value", "delay_ns", "sent_step"], [1, 1, 1], ["number"] * 3)]
    n = sum(sum(sizes) for _, _, sizes, _ in layout)
    data = special_rows(3000, n, seed=3)      # several blocks of 256 steps and 32 KiB chunks
    starts = np.cumsum([0] + [sum(sizes) for _, _, sizes, _ in layout])
    ints = [at for (_, _, sizes, kinds), first in zip(layout, starts) for at in _kind_columns(sizes, kinds, first, "integer")]
    data[:, ints] = np.random.default_rng(4).integers(-2 ** 53, 2 ** 53, size=(len(data), len(ints)))
    path = tmp_path / "t.mcap"
    with TraceWriter(path, metadata={}) as writer:
        recorder = StepRecorder(writer, [
            (*writer.add_channel(topic, fields, sizes, [""] * len(fields), kinds=kinds), np.arange(a, a + sum(sizes)))
            for (topic, fields, sizes, kinds), a in zip(layout, starts)])
        for k, row in enumerate(data):
            recorder.record(k * 1000, row, 7 * k)
        recorder.finish()
        writer.set_status("complete")
    with open(path, "rb") as f:
        got = [(c.topic, m.log_time, m.publish_time, m.data) for _, c, m in make_reader(f).iter_messages()]
    expected = []
    for k, row in enumerate(data.tolist()):
        a = 0
        for topic, fields, sizes, kinds in layout:
            expected.append((topic, k * 1000, 7 * k, reference_message(sizes, kinds, row[a:a + sum(sizes)])))
            a += sum(sizes)
    assert len(got) == len(expected) == 3000 * len(layout)
    assert got == expected
    # mcap-ros2-support's decoder, from the schema text alone, gives back every value recorded:
    # float64s bit for bit (nan included), integers exactly, booleans as v != 0
    with open(path, "rb") as f:
        decoded = [(c.topic, d) for _, c, _, d in make_reader(f, decoder_factories=[DecoderFactory()])
                   .iter_decoded_messages(log_time_order=True)]
    for (topic, fields, sizes, kinds), a in zip(layout, starts):
        names = MessageLayout(fields, sizes, [""] * len(fields), kinds).ros2_names
        msgs = [d for tp, d in decoded if tp == topic]
        assert len(msgs) == len(data)
        at = a
        for name, size, kind in zip(names, sizes, kinds):
            got_values = np.array([np.atleast_1d(getattr(d, name)) for d in msgs], dtype=np.float64)
            want = data[:, at:at + size]
            if kind == "boolean":
                want = (want != 0).astype(np.float64)
            if kind == "integer":
                want = np.trunc(want)
            assert got_values.view(np.uint64).tolist() == np.ascontiguousarray(want).view(np.uint64).tolist()
            at += size


def _kind_columns(sizes, kinds, first, kind):
    at, out = first, []
    for size, k in zip(sizes, kinds):
        if k == kind:
            out += list(range(at, at + size))
        at += size
    return out


def test_the_chunk_crcs_are_zlibs(monkeypatch):
    import zlib

    rng = np.random.default_rng(5)
    buffers = [bytearray(rng.integers(0, 256, size=int(n), dtype=np.uint8).tobytes())
               for n in [0, 1, 7, 8, 9, 63, 4096, 32768 + 13, 100_003]]
    expected = [zlib.crc32(b) for b in buffers]
    assert trace._crc_library() is not None and trace._crc32s(buffers) == expected
    monkeypatch.setattr(trace, "_crc_library", lambda: None)      # a host without a C compiler
    assert trace._crc32s(buffers) == expected


def test_the_writers_thread_writes_what_the_caller_would(tmp_path, monkeypatch):
    data = rows(2000, seed=9)
    write_cosim(tmp_path / "background.mcap", data)
    monkeypatch.setattr(TraceWriter, "background", False)
    write_cosim(tmp_path / "inline.mcap", data)

    def chunks(path):
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        return [(c.message_start_time, c.message_end_time, c.uncompressed_size, c.compressed_size)
                for c in summary.chunk_indexes]

    with open(tmp_path / "background.mcap", "rb") as f:
        background = contents(NonSeekingReader(f))
    with open(tmp_path / "inline.mcap", "rb") as f:
        assert contents(NonSeekingReader(f)) == background
    assert chunks(tmp_path / "background.mcap") == chunks(tmp_path / "inline.mcap")


def test_an_error_in_the_writers_thread_reaches_the_caller(tmp_path):
    writer = TraceWriter(tmp_path / "t.mcap", metadata={})
    cid, layout = writer.add_channel("/plants/a", ["x"], [1], ["m"])
    recorder = StepRecorder(writer, [(cid, layout, np.array([0]))])
    writer._file.close()                 # the file goes away under the writer (a disk that failed)
    with pytest.raises(ValueError, match="closed file"):
        for k in range(20_000):          # chunks close and go to the thread; its error comes back
            recorder.record(k, np.array([1.0 * k]), 0)
        writer.flush()
        writer._wait()
    with pytest.raises(ValueError, match="closed file"):
        writer.close()
