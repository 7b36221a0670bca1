"""StepRecorder: a deferred recorder (realtime) writes exactly what a direct one writes.

Real MCAP files, read back with the mcap library through `cosim.trace.read_trace`.
"""

from __future__ import annotations

import time

import numpy as np

from cosim.trace import StepRecorder, TraceWriter, read_trace


def _record(path, *, deferred: bool, n_steps: int = 3000) -> None:
    with TraceWriter(path, metadata={}) as writer:
        channels = []
        for topic, fields, idx in (("/plants/a", ["x", "v"], [0, 1]), ("/controllers/c", ["F"], [2]),
                                   ("/links/a/x/c/x", ["value"], [0])):
            cid, template = writer.add_channel(topic, fields, [1] * len(fields), ["m"] * len(fields))
            channels.append((cid, template, np.array(idx)))
        recorder = StepRecorder(writer, channels, deferred=deferred)
        Y = np.zeros(3)
        for k in range(n_steps):
            Y[:] = (np.sin(1e-3 * k), 1e-3 * k, -2.5 * k)
            recorder.record(k * 1_000_000, Y, 1_000 + k)
            if deferred and k % 7 == 0:       # the pacer's slack: now and then, a short one
                recorder.drain(time.monotonic_ns() + 50_000)
        recorder.finish()
        writer.set_status("complete")


def test_a_deferred_recorder_writes_the_same_messages_as_a_direct_one(tmp_path):
    _record(tmp_path / "direct.mcap", deferred=False)
    _record(tmp_path / "deferred.mcap", deferred=True)
    direct = list(read_trace(tmp_path / "direct.mcap"))
    deferred = list(read_trace(tmp_path / "deferred.mcap"))
    assert len(direct) == 3 * 3000
    # values copied at record time: later changes to Y do not leak into waiting rows
    assert sorted(direct, key=lambda m: (m[0], m[1])) == sorted(deferred, key=lambda m: (m[0], m[1]))


def test_drain_stops_at_its_deadline_and_finish_writes_the_rest(tmp_path):
    with TraceWriter(tmp_path / "t.mcap", metadata={}) as writer:
        cid, template = writer.add_channel("/plants/a", ["x"], [1], ["m"])
        recorder = StepRecorder(writer, [(cid, template, np.array([0]))], deferred=True)
        Y = np.zeros(1)
        for k in range(500):
            recorder.record(k, Y, 0)
        recorder.drain(time.monotonic_ns())          # no slack: nothing written
        assert writer.n_messages == 0
        recorder.drain(time.monotonic_ns() + 10_000_000_000)
        assert writer.n_messages == 500
        recorder.record(500, Y, 0)
        recorder.finish()
        assert writer.n_messages == 501
        # after the run (a node then writes its /realtime channel), chunks close by themselves again
        assert writer.pending_bytes < writer.chunk_bytes
        for k in range(5000):
            writer.write(cid, 1000 + k, b'{"x":0.0}', 0)
        assert writer.pending_bytes < writer.chunk_bytes
