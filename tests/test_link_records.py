"""Links record what they did: each delivered sample's delay and send step, losses, transport times.

Real runs of teleop_1dof (mass1d FMUs built from the project's sources), read back from the
MCAP with the mcap library (`cosim.trace.read_trace`); the records are checked against the
link's own model and state.
"""

from __future__ import annotations

import numpy as np
import pytest

from cosim.cli import main
from cosim.links import Link, link_spec_from_yaml, record_fields, transport_messages, write_transport_channel
from cosim.metrics import link_report, read_series
from cosim.runner import run
from cosim.scenario import load_scenario

TELEOP = "scenarios/teleop_1dof.yaml"
X_LINK = "/links/master/x/coupling_s/x_m"
LOSSY = "{delay: 0.008, jitter: 0.003, loss: {model: gilbert_elliott, p: 0.05, r: 0.3}}"


def _run(tmp_path, *sets: str, stop: float = 2.0) -> str:
    out = str(tmp_path / "t.mcap")
    sc = load_scenario(TELEOP, overrides=[f"run.stop_time={stop}", *sets])
    run(sc, out=out)
    return out


def test_a_constant_delay_link_records_its_delay_and_send_step_every_step(tmp_path):
    trace = _run(tmp_path)
    t, sent = read_series(trace, X_LINK, "sent_step")
    _, delay = read_series(trace, X_LINK, "delay_ns")
    k = np.rint(t * 1000).astype(int)
    # 5 ms at 1 ms: the sample sent at step k - 5 arrives at step k; before that, the initial fill (-1)
    assert np.array_equal(sent[k >= 5], k[k >= 5] - 5)
    assert np.all(delay[k >= 5] == 5_000_000) and np.all(sent[k < 5] == -1) and np.all(delay[k < 5] == -1)
    (row, ) = [r for r in link_report(trace) if r["topic"] == X_LINK]
    assert row["delivered"] == 2001 - 5 and row["delay_min_ns"] == row["delay_max_ns"] == 5_000_000
    assert "loss_share" not in row      # no loss modelled, no loss fields recorded


def test_a_jittered_lossy_link_records_the_delay_each_sample_really_had_and_every_loss(tmp_path):
    trace = _run(tmp_path, f"connections[0].link={LOSSY}", stop=3.0)
    t, value = read_series(trace, X_LINK, "value")
    _, sent = read_series(trace, X_LINK, "sent_step")
    _, delay = read_series(trace, X_LINK, "delay_ns")
    k = np.rint(t * 1000).astype(int)
    ts, x = read_series(trace, "/plants/master", "x")
    got = sent >= 0
    # the value delivered is master.x at its send step, and it arrived delay_ns after it was sent
    assert np.array_equal(value[got], x[sent[got].astype(int)])
    arrived = np.flatnonzero(np.diff(sent) != 0) + 1
    arrived = arrived[sent[arrived] >= 0]
    assert np.array_equal(delay[arrived], (k[arrived] - sent[arrived]) * 1_000_000)
    # within the model's bounds: 8 ms +- 3 ms, whole steps, in send order (reorder: false)
    assert delay[got].min() >= 5_000_000 and delay[got].max() <= 11_000_000
    assert np.all(np.diff(sent[got]) >= 0)
    # the loss counters against the same link model run alone with the same seed
    sc = load_scenario(TELEOP, overrides=[f"connections[0].link={LOSSY}"])
    from cosim.wiring import build_wiring, resolve_system

    lw = build_wiring(sc, resolve_system(sc)).links[0]
    twin, lost = Link(lw.spec, h_ns=1_000_000, width=1, seed=lw.seed), []
    for step in range(3001):
        twin.push(step, 0.0)
        lost.append(twin.dropped)
    _, n_dropped = read_series(trace, X_LINK, "n_dropped")
    _, n_sent = read_series(trace, X_LINK, "n_sent")
    _, dropped = read_series(trace, X_LINK, "dropped")
    assert np.array_equal(n_dropped, np.cumsum(lost)) and np.array_equal(n_sent, k + 1)
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, lost, 0]) != 0))[::2]   # lengths of runs of losses
    (row, ) = [r for r in link_report(trace) if r["topic"] == X_LINK]
    assert row["longest_burst"] == runs.max() == dropped.max() > 1
    assert row["loss_share"] == pytest.approx(sum(lost) / 3001, abs=1e-12)
    assert 0.05 < row["loss_share"] < 0.3        # Gilbert-Elliott p/(p + r) = 0.14


def test_trace_info_prints_what_each_link_did(tmp_path, capsys):
    trace = _run(tmp_path, f"connections[0].link={LOSSY}")
    assert main(["trace", "info", trace]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.strip().startswith(X_LINK + ":"))
    assert "delay min/p50/p99/max" in line and "lost" in line and "longest burst" in line
    back = next(ln for ln in out.splitlines() if ln.strip().startswith("/links/coupling_s/f/coupling_m/f_s:"))
    assert "5/5/5/5 ms" in back and "lost" not in back


def test_record_fields_follow_the_link_model():
    const = link_spec_from_yaml(0.005, base_dir=".")
    lossy = link_spec_from_yaml({"delay": 0.005, "loss": 0.1}, base_dir=".")
    assert record_fields(const, record=True) == ("delay_ns", "sent_step")
    assert record_fields(lossy, record=True) == ("delay_ns", "sent_step", "dropped", "n_dropped", "n_sent")
    assert record_fields(lossy, record=False) == ()


def test_transport_messages_keep_every_nanosecond_of_the_wall_times():
    sent, received = 1_766_000_000_123_456_789, 1_766_000_000_124_000_001
    assert float(sent) != sent                     # a float of time.time_ns() loses the last digits
    (log, publish, fields), = transport_messages([7, 5, sent, received], h_ns=1_000_000)
    assert (log, publish) == (7_000_000, received)
    assert fields == (5, sent, received, received - sent) and all(type(v) is int for v in fields)


def test_the_transport_channel_reads_back_as_integers(tmp_path):
    from cosim.trace import TraceWriter, read_trace

    sent, received = 1_766_000_000_123_456_789, 1_766_000_000_124_000_001
    path = tmp_path / "rt.mcap"
    with TraceWriter(str(path), metadata={}) as writer:
        write_transport_channel(writer, "master/x/coupling_s/x_m", [7, 5, sent, received, 8, 6, sent + 10 ** 6,
                                                                    received + 10 ** 6], h_ns=1_000_000)
    msgs = [(t, m) for _, t, m in read_trace(path, topics=["/transport/master/x/coupling_s/x_m"])]
    assert [t for t, _ in msgs] == [7_000_000, 8_000_000]
    assert msgs[0][1] == {"sent_step": 5, "sent_wall_ns": sent, "received_wall_ns": received,
                          "latency_ns": received - sent}
    (row, ) = link_report(path)
    assert row["messages"] == 2 and row["latency_max_ns"] == received - sent


def test_transport_latency_leaves_out_step_0_sent_before_the_common_start(tmp_path):
    # a realtime run's step-0 sample is sent in the margin before t0 and taken at the receiver's
    # first paced step: its "latency" (here 474 ms) is the start margin's, not the transport's
    from cosim.trace import TraceWriter

    t, ms = 1_766_000_000_000_000_000, 1_000_000
    path = tmp_path / "rt.mcap"
    with TraceWriter(str(path), metadata={}) as writer:
        write_transport_channel(writer, "coupling_s/f/coupling_m/f_s",
                                [1, 0, t, t + 474 * ms, 2, 1, t + 475 * ms, t + 476 * ms, 3, 2, t + 476 * ms,
                                 t + 477 * ms + 500], h_ns=ms)
    (row, ) = link_report(path)
    assert row["messages"] == 3
    assert (row["latency_p50_ns"], row["latency_max_ns"]) == (1_000_250.0, 1_000_500.0)
