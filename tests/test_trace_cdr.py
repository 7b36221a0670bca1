"""CDR channels and the traces written before them: every reader of cosim's reads both alike.

The JSON trace is written here the way cosim wrote traces before CDR (mcap's own Writer, a
JSON Schema per channel with each field's unit in its description, each message the JSON
of a dict of floats, ints and booleans), so no cosim code is in its writing. The CDR trace
of the same values is cosim's (`TraceWriter`, `StepRecorder`). Doubles, int64s and
booleans round-trip exactly in both, so the readers must give identical values.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from cosim.cli import main
from cosim.trace import (MessageLayout, StepRecorder, TraceWriter, _ros2_names, export_csv, read_trace,
                         trace_info)

#: (topic, fields, sizes, kinds, units): numbers, vectors, an integer, booleans, names ROS 2 forbids
LAYOUT = [
    ("/plants/mass", ["x", "v", "F_b", "n", "hit"], [1, 3, 1, 1, 2],
     ["number", "number", "number", "integer", "boolean"], ["m", "m/s", "N", "", ""]),
    ("/controllers/arm", ["F", "f", "x_ref"], [1, 1, 3], ["number"] * 3, ["N", "N", "m"]),
]
STEPS = 600                  # more than a block of 256 steps, in several chunks
H_NS = 1_000_000


def values(seed: int = 0) -> np.ndarray:
    """One row a step: every channel's values in order (integers and booleans as whole floats)."""
    rng = np.random.default_rng(seed)
    cols = []
    for _, _, sizes, kinds, _ in LAYOUT:
        for size, kind in zip(sizes, kinds):
            if kind == "integer":
                cols.append(rng.integers(-2 ** 53, 2 ** 53, size=(STEPS, size)).astype(np.float64))
            elif kind == "boolean":
                cols.append(rng.integers(0, 2, size=(STEPS, size)).astype(np.float64))
            else:
                cols.append(rng.normal(size=(STEPS, size)) * 10.0 ** rng.integers(-12, 12, size=(STEPS, size)))
    return np.hstack(cols)


def as_message(fields, sizes, kinds, row) -> dict:
    out, at = {}, 0
    cast = {"number": float, "integer": int, "boolean": bool}
    for name, size, kind in zip(fields, sizes, kinds):
        vals = [cast[kind](v) for v in row[at:at + size]]
        out[name] = vals[0] if size == 1 else vals
        at += size
    return out


def write_json_trace(path, data: np.ndarray) -> None:
    """A trace as cosim wrote them before CDR: JSON Schemas, JSON messages, the status record."""
    with open(path, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start()
        writer.add_metadata("cosim", {"scenario": "test", "h_ns": str(H_NS)})
        channels, a = [], 0
        for topic, fields, sizes, kinds, units in LAYOUT:
            props = {}
            for name, size, kind, unit in zip(fields, sizes, kinds, units):
                desc = f"unit: {unit}" if unit else "dimensionless"
                props[name] = ({"type": kind, "description": desc} if size == 1 else
                               {"type": "array", "items": {"type": kind}, "minItems": size, "maxItems": size,
                                "description": desc})
            schema = json.dumps({"title": topic, "type": "object", "properties": props, "required": fields})
            sid = writer.register_schema(topic.strip("/").replace("/", "."), SchemaEncoding.JSONSchema,
                                         schema.encode())
            channels.append((writer.register_channel(topic, MessageEncoding.JSON, sid), fields, sizes, kinds, a))
            a += sum(sizes)
        for k, row in enumerate(data.tolist()):
            for cid, fields, sizes, kinds, a in channels:
                msg = as_message(fields, sizes, kinds, row[a:])
                writer.add_message(cid, k * H_NS, json.dumps(msg).encode(), k)
        writer.add_metadata("cosim.status", {"status": "complete"})
        writer.finish()


def write_cdr_trace(path, data: np.ndarray) -> None:
    with TraceWriter(path, metadata={"scenario": "test", "h_ns": str(H_NS)}) as writer:
        channels, a = [], 0
        for topic, fields, sizes, kinds, units in LAYOUT:
            cid, layout = writer.add_channel(topic, fields, sizes, units, kinds=kinds)
            channels.append((cid, layout, np.arange(a, a + sum(sizes))))
            a += sum(sizes)
        recorder = StepRecorder(writer, channels)
        for k, row in enumerate(data):
            recorder.record(k * H_NS, row, k)
        recorder.finish()
        writer.set_status("complete")


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cdr")
    data = values()
    write_json_trace(tmp / "old.mcap", data)
    write_cdr_trace(tmp / "new.mcap", data)
    return tmp / "old.mcap", tmp / "new.mcap", data


def typed(messages):
    """The messages with each value's type, so that 1 == 1.0 == True do not pass for each other."""
    return [(topic, t, {k: [(type(x), x) for x in (v if isinstance(v, list) else [v])] for k, v in msg.items()})
            for topic, t, msg in messages]


def test_read_trace_gives_the_same_values_and_types_from_both(both):
    old, new, data = both
    got_old, got_new = typed(read_trace(old)), typed(read_trace(new))
    assert got_new == got_old
    assert len(got_new) == STEPS * len(LAYOUT)
    # and they are the values recorded (the old trace's are, by construction)
    mass = [msg for topic, _, msg in read_trace(new, topics=["/plants/mass"])]
    assert [m["n"] for m in mass] == [int(v) for v in data[:, 5]]
    assert [m["hit"] for m in mass] == [[bool(a), bool(b)] for a, b in data[:, 6:8]]
    window = list(read_trace(new, topics=["/controllers/arm"], start_ns=100 * H_NS, end_ns=110 * H_NS))
    assert [t for _, t, _ in window] == [k * H_NS for k in range(100, 110)]


def test_trace_info_gives_the_same_fields_units_and_kinds(both):
    old, new, _ = both
    a, b = trace_info(old), trace_info(new)
    assert a.status == b.status == "complete"
    for topic, fields, sizes, kinds, units in LAYOUT:
        for info, encoding in ((a, "json"), (b, "cdr")):
            ch = info.channels[topic]
            assert ch.encoding == encoding and ch.count == STEPS
            assert ch.fields == fields
            assert ch.units == dict(zip(fields, units))
            assert ch.kinds == dict(zip(fields, kinds))


def test_csv_export_and_trace_diff_see_no_difference(both, tmp_path, capsys):
    old, new, _ = both
    files_old = export_csv(old, tmp_path / "old")
    files_new = export_csv(new, tmp_path / "new")
    assert [f.name for f in files_old] == [f.name for f in files_new]
    for fa, fb in zip(files_old, files_new):
        assert fa.read_bytes() == fb.read_bytes(), fa.name
    assert main(["trace", "diff", str(old), str(new), "--exit-code"]) == 0
    out = capsys.readouterr().out
    assert "of 8 fields identical" in out, out
    assert main(["trace", "info", str(new)]) == 0
    out = capsys.readouterr().out
    assert "/plants/mass" in out and "F_b" in out, out


def test_every_ros2_name_is_valid_and_distinct():
    # rosidl's rule for field names, which mcap-ros2-support's parser enforces
    rule = re.compile(r"(?!.*__)(?!.*_$)[a-z][a-z0-9_]*")
    fields = ["F", "f", "F_b", "f_b", "K_eff", "x", "a.b", "der(x)", "1x", "_", "x__y", "x_", "f_2", "",
              'odd "%r" key', "P_null"]
    names = _ros2_names(fields)
    assert all(rule.fullmatch(n) for n in names), names
    assert len(set(names)) == len(names)
    assert names[1] == "f" and names[5] == "x" and names[12] == "f_2"     # valid names keep theirs
    assert names[0] == "f_3"                      # F: f and f_2 are taken


def test_the_layout_aligns_as_cdr_does():
    # a bool then a float64: 7 bytes of padding, so that the float64 starts 8 bytes after the header
    layout = MessageLayout(["b", "x", "c", "n"], [1, 1, 3, 1], [""] * 4, ["boolean", "number", "boolean", "integer"])
    assert layout.value_offsets == [4, 4 + 8, 4 + 16, 4 + 17, 4 + 18, 4 + 24]
    assert layout.size == 4 + 32
    assert layout.decode(layout.pack([1.0, 2.5, 0.0, 3.0, 0.0, -7.9])) == {"b": True, "x": 2.5,
                                                                         "c": [False, True, False], "n": -7}


def test_a_damaged_message_is_named_with_exit_2(tmp_path, capsys):
    path = tmp_path / "bad.mcap"
    with TraceWriter(path, metadata={}) as writer:
        cid, layout = writer.add_channel("/plants/mass", ["x"], [1], ["m"])
        writer.write(cid, 0, layout.pack([1.0]), 0)
        writer.write(cid, H_NS, layout.pack([1.0])[:7], 0)          # a message cut short
        writer.set_status("complete")
    assert main(["trace", "export", str(path), "--csv", str(tmp_path / "csv")]) == 2
    err = capsys.readouterr().err
    assert "/plants/mass" in err and "t = 0.001 s" in err and "Traceback" not in err, err


def test_a_channel_whose_layout_metadata_is_damaged_is_named_with_exit_2(tmp_path, capsys):
    path = tmp_path / "bad.mcap"
    with TraceWriter(path, metadata={}) as writer:
        cid = writer._register("/plants/mass", "cosim/msg/PlantsMass", b"float64 x\n", encoding="cdr",
                               metadata={"cosim.fields": "[[\"x\", 1"})        # cut short
        writer.write(cid, 0, b"\x00\x01\x00\x00" + bytes(8), 0)
        writer.set_status("complete")
    assert main(["trace", "export", str(path), "--csv", str(tmp_path / "csv")]) == 2
    err = capsys.readouterr().err
    assert "/plants/mass" in err and "cosim.fields" in err and "Traceback" not in err, err
