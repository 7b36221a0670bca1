"""A finished trace read through its summary and message indexes (`trace_info`, `read_columns`) gives
what reading it record by record gives, and a file whose chunks do not hold what its indexes say is
read record by record."""

from __future__ import annotations

import numpy as np
import pytest

import cosim.trace as T
from cosim.errors import CosimError
from cosim.metrics import link_report, read_fields
from cosim.runner import run
from cosim.scenario import parse_scenario

SCENARIO = """
run: {stop_time: 0.6, step: 0.001}
plants:
  - {name: mass, fmu: mass1d}
controllers:
  - {name: count, type: fixture_controllers:StepCounter, period: 3}
  - {name: gain, type: fixture_controllers:Gain, parameters: {k: -2.0, unit: N}}
connections:
  - {from: count.y, to: gain.u, link: {delay: 0.005, jitter: 0.002, loss: 0.2}}
  - {from: gain.y, to: mass.F, delay: 0.002}
"""


@pytest.fixture(scope="module")
def trace(tmp_path_factory):
    path = tmp_path_factory.mktemp("index") / "t.mcap"
    assert run(parse_scenario(SCENARIO), out=str(path)).status == "complete"
    return path


def record_by_record(monkeypatch):
    monkeypatch.setattr(T._IndexedTrace, "of", classmethod(lambda cls, f: None))


def numeric_fields(info):
    return {tp: ch.fields for tp, ch in info.channels.items() if ch.encoding == "cdr"}


def test_the_indexed_reading_gives_what_the_records_give(trace, monkeypatch):
    fast = T.trace_info(trace)
    wanted = numeric_fields(fast)
    assert len(wanted) >= 5      # plant, two controllers, two links
    fields = read_fields(trace, wanted)
    window = read_fields(trace, wanted, start_ns=101_000_000, end_ns=303_000_000)
    links = link_report(trace)
    record_by_record(monkeypatch)
    slow = T.trace_info(trace)
    assert fast == slow
    assert slow.channels["/plants/mass"].count == 601
    for got, want in ((fields, read_fields(trace, wanted)),
                      (window, read_fields(trace, wanted, start_ns=101_000_000, end_ns=303_000_000))):
        assert got.keys() == want.keys()
        for key, (t, v) in want.items():
            assert np.array_equal(got[key][0], t) and np.array_equal(got[key][1], v), key
    assert len(window[("/plants/mass", "x")][0]) == 202
    assert links == link_report(trace) and any(row.get("loss_share", 0) > 0 for row in links)


def test_a_field_the_channel_lacks_is_named(trace):
    with pytest.raises(KeyError, match=r"/plants/mass has no field 'nope'; fields: .*x"):
        read_fields(trace, {"/plants/mass": ["nope"]})


def test_a_chunk_that_does_not_decompress_is_read_record_by_record_and_named(trace, tmp_path, monkeypatch):
    # one byte of the first chunk's compressed records changed: the indexes still point into it, the
    # indexed reading gives up on the file, and reading it record by record names the damage
    data = bytearray(trace.read_bytes())
    with open(trace, "rb") as f:
        first = T._IndexedTrace.of(f).chunks[0]
    data[first.chunk_start_offset + first.chunk_length - 20] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    calls = []
    message_columns = T._message_columns
    monkeypatch.setattr(T, "_message_columns", lambda *a: calls.append(a) or message_columns(*a))
    with pytest.raises(CosimError, match=r"the trace is damaged: ZstdError"):
        read_fields(bad, {"/plants/mass": ["x"]})
    assert calls, "the damaged chunk was not handed to the record-by-record reading"
    # trace_info still describes it from its indexes, and says it cannot be read to its end
    info = T.trace_info(bad)
    assert info.status == "complete" and not info.readable_to_end and info.channels["/plants/mass"].count == 601
    assert T.trace_info(trace).readable_to_end


def test_a_zstd_frame_that_claims_another_size_than_its_chunk_is_not_decompressed(trace, tmp_path, capsys):
    # a file's bytes never decide an allocation: a chunk whose zstd frame claims 1 TiB is refused by its
    # size (zstandard would try to allocate it: MemoryError), and the readers say the trace is damaged
    import struct

    from cosim.cli import main

    data = bytearray(trace.read_bytes())
    with open(trace, "rb") as f:
        first = T._IndexedTrace.of(f).chunks[0]
    at = first.chunk_start_offset
    record = bytes(data[at:at + first.chunk_length])
    (name_len,) = struct.unpack_from("<I", record, 37)
    (size,) = struct.unpack_from("<Q", record, 41 + name_len)
    payload = size - 16     # magic, a header with an 8-byte content size, one raw block's 3-byte header
    frame = (bytes.fromhex("28b52ffd") + bytes([0xE0]) + struct.pack("<Q", 1 << 40)
             + struct.pack("<I", 1 | payload << 3)[:3] + bytes(payload))
    data_at = at + 49 + name_len
    data[data_at:data_at + size] = frame
    with pytest.raises(ValueError, match="a zstd frame that claims another size than its chunk"):
        T.chunk_records(bytes(data[at:at + first.chunk_length]))
    assert T.chunk_records(record)[:1] != b""           # the record as written passes
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    assert not T.trace_info(bad).readable_to_end
    assert main(["trace", "export", str(bad), "--csv", str(tmp_path / "csv")]) == 2
    err = capsys.readouterr().err
    assert "the trace is damaged" in err and "Traceback" not in err


def test_a_metadata_record_that_is_not_utf8_is_one_message(trace, tmp_path, capsys):
    from cosim.cli import main

    data = bytearray(trace.read_bytes())
    data[data.index(b"cosim.status") + 2] = 0xFF      # the status record's name, in the data section
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(CosimError, match=r"the trace is damaged: a record does not parse .*\(UnicodeDecodeError"):
        T.trace_info(bad)
    assert main(["trace", "info", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.mcap" in err and "the trace is damaged" in err and "Traceback" not in err


def test_a_trace_of_any_changed_bytes_is_read_or_refused_in_one_message(trace, tmp_path, capsys):
    # a trace is any bytes until read: the readers behind trace info, export and diff either read it
    # or say in one message that it is damaged (exit 2), never a traceback
    from byte_mutations import mutations

    from cosim.cli import main

    codes = set()
    for trial, d in enumerate(mutations(trace.read_bytes(), 40, seed=11)):
        bad = tmp_path / f"t{trial}.mcap"
        bad.write_bytes(d)
        for args in (["trace", "info", str(bad)], ["trace", "export", str(bad), "--csv", str(tmp_path / "csv")],
                     ["trace", "diff", str(bad), str(trace)]):
            code = main(args)
            err = capsys.readouterr().err
            assert code in (0, 1, 2) and "Traceback" not in err, (trial, args[1], err)
            codes.add(code)
    assert 2 in codes       # the corpus reaches the refusals, not only bytes nobody reads


def test_two_traces_with_no_time_in_common_compare_nothing_rather_than_fail(tmp_path):
    from cosim.metrics import compare_traces

    for name, offset in (("a.mcap", 0), ("b.mcap", 500_000)):
        w = T.TraceWriter(tmp_path / name, metadata={"h_ns": "1000000"})
        cid, layout = w.add_channel("/plants/p", ["x"], [1], ["m"])
        for k in range(5):
            w.write(cid, k * 1_000_000 + offset, layout.pack((float(k),)), 0)
        w.set_status("complete")
        w.close()
    (row,) = compare_traces(tmp_path / "a.mcap", tmp_path / "b.mcap")
    assert (row["samples"], row["max_abs"], row["t"]) == (0, 0.0, None)
