"""StepRecorder: a deferred recorder (realtime) writes exactly what a direct one writes.

Real MCAP files, read back with the mcap library through `cosim.trace.read_trace`.
"""

from __future__ import annotations

import time

import numpy as np

from cosim.trace import StepRecorder, TraceWriter, read_trace


def _record(path, *, deferred: bool, n_steps: int = 3000, drain_every: int | None = 7) -> list[tuple[int, int]]:
    """Record n_steps of three channels; return (messages written, open chunk bytes) after each step."""
    with TraceWriter(path, metadata={}) as writer:
        channels = []
        for topic, fields, idx in (("/plants/a", ["x", "v"], [0, 1]), ("/controllers/c", ["F"], [2]),
                                   ("/links/a/x/c/x", ["value"], [0])):
            cid, template = writer.add_channel(topic, fields, [1] * len(fields), ["m"] * len(fields))
            channels.append((cid, template, np.array(idx)))
        recorder = StepRecorder(writer, channels, deferred=deferred)
        Y = np.zeros(3)
        after = []
        for k in range(n_steps):
            Y[:] = (np.sin(1e-3 * k), 1e-3 * k, -2.5 * k)
            recorder.record(k * 1_000_000, Y, 1_000 + k)
            if deferred and drain_every and k % drain_every == 0:   # the pacer's slack: now and then, a short one
                recorder.drain(time.monotonic_ns() + 50_000)
            after.append((writer.n_messages, writer.pending_bytes))
        recorder.finish()
        writer.set_status("complete")
    return after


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
        # all but a remainder smaller than a block (cosim.trace._DRAIN_MIN_BYTES), which waits for more
        assert 0 <= 500 - writer.n_messages < recorder._drain_rows
        recorder.record(500, Y, 0)
        recorder.finish()
        assert writer.n_messages == 501
        # after the run (a node then writes its /realtime channel), chunks close by themselves again
        assert writer.pending_bytes < writer.chunk_bytes
        for k in range(5000):
            writer.write(cid, 1000 + k, b'{"x":0.0}', 0)
        assert writer.pending_bytes < writer.chunk_bytes


def test_a_deferred_recorder_never_drained_keeps_a_bounded_backlog_and_loses_nothing(tmp_path):
    # an overloaded realtime run: no slack at all, so record itself writes the oldest steps
    _record(tmp_path / "direct.mcap", deferred=False, n_steps=12_000)
    after = _record(tmp_path / "deferred.mcap", deferred=True, n_steps=12_000, drain_every=None)
    assert after[4000][0] == 0                          # up to 4096 steps wait
    assert all(3 * (k + 1) - n <= 3 * 4096 for k, (n, _) in enumerate(after))
    assert max(pending for _, pending in after) < 4 * (1 << 14) + 64 * 3 * 30    # a chunk closes at 64 KiB
    direct = list(read_trace(tmp_path / "direct.mcap"))
    assert sorted(direct, key=lambda m: (m[0], m[1])) == \
        sorted(read_trace(tmp_path / "deferred.mcap"), key=lambda m: (m[0], m[1]))
    assert len(direct) == 3 * 12_000


def test_drain_writes_blocks_of_steps_and_closes_chunks_as_they_fill(tmp_path):
    # a realtime step's slack comes every step, one new row at a time: writing one row a call cost
    # seed 001's slave 0.2 ms of each 0.7 ms step (a block's fixed cost, for one row), so drain
    # writes once _DRAIN_MIN_BYTES of rows wait. And its chunks close as they fill, the writer's
    # thread compressing them: a version that compressed in the slack closed none of the slave's
    # chunks before the run's end (its slack never held a flush), 1.6 MB of memory a second and
    # nothing on disk for a killed run
    import cosim.trace as trace

    path = tmp_path / "t.mcap"
    with TraceWriter(path, metadata={}) as writer:
        cid, template = writer.add_channel("/plants/a", [f"x{i}" for i in range(40)], [1] * 40, ["m"] * 40)
        recorder = StepRecorder(writer, [(cid, template, np.arange(40))], deferred=True)
        block = recorder._drain_rows
        row_bytes = recorder._format_rows.row_bytes
        assert (block - 1) * row_bytes < trace._DRAIN_MIN_BYTES <= block * row_bytes   # the fewest rows of that many bytes
        assert 1 < block < trace._DRAIN_BATCH
        Y = np.zeros(40)
        written, pending = [], []
        for k in range(3000):
            recorder.record(k, Y, 0)
            before = writer.n_messages
            recorder.drain(time.monotonic_ns() + 10_000_000_000)
            written.append(writer.n_messages - before)
            pending.append(writer.pending_bytes)
        assert written[:block - 1] == [0] * (block - 1) and written[block - 1] == block
        assert set(written) == {0, block}                                  # blocks of one size, nothing else
        assert 3000 - writer.n_messages < block                            # every block was written
        assert max(pending) < trace._DEFERRED_CHUNK_BYTES + block * row_bytes     # chunks close as they fill
        writer._wait()                                   # the writer's thread has written what it was given
        on_disk = path.stat().st_size
        assert on_disk > 3000 * row_bytes // 20          # zstd of zeros: the chunks are there before the end
        recorder.finish()
        assert writer.n_messages == 3000
        writer.set_status("complete")
    assert len(list(read_trace(path))) == 3000


def test_drain_starts_no_block_its_slack_cannot_hold_and_tries_again_later(tmp_path):
    # the block estimate decides: a slack shorter than it writes nothing (a block started late in
    # the slack once ran past the step's wall time); each refusal lowers it a little, so an
    # estimate one slow block made too high for every slack is tried again
    with TraceWriter(tmp_path / "t.mcap", metadata={}) as writer:
        cid, template = writer.add_channel("/plants/a", [f"x{i}" for i in range(40)], [1] * 40, ["m"] * 40)
        recorder = StepRecorder(writer, [(cid, template, np.arange(40))], deferred=True)
        Y = np.zeros(40)
        for k in range(recorder._drain_rows):
            recorder.record(k, Y, 0)
        recorder._block.ns = 1e6
        tries = 0
        while writer.n_messages == 0:
            recorder.drain(time.monotonic_ns() + 500_000)      # 0.5 ms: less than the 1 ms estimate
            tries += 1
            assert tries < 300            # a loaded machine may eat some of the slack: more tries
        assert tries > 30                 # 0.98 a refusal: about 35 before 1 ms comes under 0.5 ms
        assert writer.n_messages == recorder._drain_rows
        recorder.finish()
