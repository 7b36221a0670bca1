"""Tests of cosim.transport: codec round trips, keys, real Zenoh sessions on loopback, liveliness."""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from cosim import transport as T
from cosim.errors import PeerError

ROOT = Path(__file__).resolve().parents[1]
LEASE_MS = 500      # short lease: a silent peer is gone after 0.5 s


# ------------------------------------------------------------------------------ codec

@pytest.mark.parametrize("value", [np.zeros(0), np.array([1.5]), np.linspace(-1, 1, 7),
                                   np.array([np.nan, np.inf, -0.0, 1e-300])])
@pytest.mark.parametrize("dropped", [False, True])
def test_sample_round_trip(value, dropped):
    data = T.encode_sample("run-1", k=123, t_ns=123 * 700_000, seq=99, value=value,
                           wall_ns=1_700_000_000_123_456_789, dropped=dropped)
    msg = T.decode_sample(data, run="run-1")
    assert (msg.run, msg.k, msg.t_ns, msg.seq) == ("run-1", 123, 86_100_000, 99)
    assert msg.wall_ns == 1_700_000_000_123_456_789 and msg.dropped is dropped
    assert msg.value.dtype == np.float64
    np.testing.assert_array_equal(msg.value, value)
    again = T.decode(data, run="run-1")
    assert isinstance(again, T.SampleMsg) and again.seq == 99
    np.testing.assert_array_equal(again.value, value)


def test_sample_of_64_bytes_is_compact():
    data = T.encode_sample("r", k=0, t_ns=0, seq=0, value=np.zeros(8))
    # 4 header + 2 run id + 37 body + 64 payload.
    assert len(data) == 4 + 2 + 37 + 64


@pytest.mark.parametrize("kind", list(T.ControlKind))
def test_control_round_trip(kind):
    msg = T.ControlMsg("run-1", kind, "slave_station", k=5_000, t_ns=5_000_000_000,
                       text="peer 'master' vanished — stopping")
    data = T.encode_control(msg)
    assert T.decode_control(data, run="run-1") == msg
    assert T.decode(data, run="run-1") == msg


def test_messages_of_another_run_decode_to_none():
    sample = T.encode_sample("run-A", k=1, t_ns=1, seq=1, value=np.ones(2))
    control = T.encode_control(T.ControlMsg("run-A", T.ControlKind.START, "orch"))
    assert T.decode_sample(sample, run="run-B") is None
    assert T.decode_control(control, run="run-B") is None
    assert T.decode(sample, run="run-AA") is None


@pytest.mark.parametrize("data, match", [
    (b"xx\x01\x01\x01r", "magic b'xx'"),
    (b"cz\x01", "too short"),
    (T.encode_sample("r", k=1, t_ns=1, seq=1, value=np.ones(3))[:-8], "3 values announced, 16"),
    (T.encode_control(T.ControlMsg("r", T.ControlKind.STOP, "n"))[:-3], "malformed"),
])
def test_malformed_messages_raise_peer_error(data, match):
    with pytest.raises(PeerError, match=match):
        T.decode(data, run="r")


def test_a_batch_of_samples_decodes_in_order_and_a_single_sample_is_a_batch_of_one():
    parts = [T.encode_sample("r", k=k, t_ns=k, seq=k, value=np.full(k % 3, float(k))) for k in range(5)]
    batch = T.decode_samples(b"".join(parts), run="r")
    assert [(m.k, m.value.tolist()) for m in batch] == [(k, [float(k)] * (k % 3)) for k in range(5)]
    one, single = T.decode_samples(parts[2], run="r"), T.decode_sample(parts[2], run="r")
    assert len(one) == 1 and (one[0].k, one[0].value.tolist()) == (single.k, single.value.tolist())
    assert T.decode_samples(b"".join(parts), run="other") == []
    assert T.decode_samples(b"", run="r") == []        # a SampleQueue wake-up
    with pytest.raises(PeerError, match="bytes after the sample"):
        T.decode_sample(b"".join(parts[:2]), run="r")
    with pytest.raises(PeerError, match="values announced"):
        T.decode_samples(b"".join(parts)[:-4], run="r")


def test_decoding_the_wrong_type_raises():
    with pytest.raises(PeerError, match="message type 1, expected 2"):
        T.decode_control(T.encode_sample("r", k=1, t_ns=1, seq=1, value=np.ones(1)), run="r")


# ------------------------------------------------------------------------------- keys

def test_keys():
    assert T.sample_key("run7", "master", "x") == "cosim/run7/master/x"
    assert T.sample_pattern("run7", node="master") == "cosim/run7/master/*"
    assert T.sample_pattern("run7") == "cosim/run7/*/*"
    assert T.control_key("run7", "orch") == "cosim/run7/@control/orch"
    assert T.alive_key("run7", "slave") == "cosim/run7/@alive/slave"
    assert T.alive_pattern("run7") == "cosim/run7/@alive/*"


@pytest.mark.parametrize("bad", ["", "a/b", "*", "@alive", "-x", "a b", "q[1]"])
def test_names_that_cannot_be_key_chunks_are_rejected(bad):
    with pytest.raises(ValueError, match="node: .* cannot be part of a Zenoh key"):
        T.sample_key("run", bad, "port")


def test_session_config_defaults():
    config = T.session_config()
    get = lambda key: json.loads(config.get_json(key))  # noqa: E731
    assert get("mode") == "peer"
    assert get("scouting/multicast/enabled") is False
    assert get("listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert get("transport/link/tx/lease") == T.DEFAULT_LEASE_MS
    assert get("connect/endpoints") == []
    with pytest.raises(ValueError, match="lease_ms: 0 is not positive"):
        T.session_config(lease_ms=0)


# --------------------------------------------------------------- sessions on loopback

@pytest.fixture
def pair():
    """Two sessions in this process; b connects to a's OS-chosen loopback port."""
    a = T.open_session(lease_ms=LEASE_MS)
    endpoints = T.listening_endpoints(a)
    b = T.open_session(connect=endpoints, lease_ms=LEASE_MS)
    yield a, b, endpoints
    b.close()
    a.close()


def test_two_sessions_get_different_os_chosen_ports(pair):
    a, b, endpoints = pair
    assert endpoints[0].startswith("tcp/127.0.0.1:") and not endpoints[0].endswith(":0")
    assert T.listening_endpoints(b) != endpoints


def test_sample_published_on_one_session_arrives_decoded_on_the_other(pair):
    a, b, _ = pair
    got: queue.Queue = queue.Queue()
    sub = T.subscribe_samples(b, T.sample_pattern("run1", node="plant"), run="run1",
                        on_sample=lambda key, msg: got.put((key, msg)))
    pub = T.declare_sample_publisher(a, T.sample_key("run1", "plant", "q"))
    assert T.wait_for_subscriber(pub, timeout_s=2.0)
    pub.put(T.encode_sample("other", k=1, t_ns=1, seq=1, value=np.full(3, -1.0)))
    sent_wall = time.time_ns()
    pub.put(T.encode_sample("run1", k=7, t_ns=7_000_000, seq=3, value=np.array([1.0, 2.0, 3.0]),
                            wall_ns=sent_wall))
    pub.put(T.encode_sample("other", k=2, t_ns=2, seq=2, value=np.full(3, -1.0)))
    pub.put(T.encode_sample("run1", k=8, t_ns=8_000_000, seq=4, value=np.array([4.0, 5.0, 6.0])))
    key, first = got.get(timeout=2.0)
    _, second = got.get(timeout=2.0)
    assert key == "cosim/run1/plant/q"
    assert (first.k, first.seq, first.value.tolist()) == (7, 3, [1.0, 2.0, 3.0])
    assert (second.k, second.seq, second.value.tolist()) == (8, 4, [4.0, 5.0, 6.0])
    # Realtime latency measurement: one wall clock here, so 0 < latency < 1 s.
    assert first.wall_ns == sent_wall and 0 < first.latency_ns < 1_000_000_000
    # one publisher's samples are handled in order: the other run's two came before k = 8, ignored
    assert got.empty()


def test_sample_queue_receives_without_a_callback_and_wakes_a_blocked_wait(pair):
    a, b, _ = pair
    key = T.sample_key("run1", "plant", "q")
    samples = T.SampleQueue(b, key, run="run1", capacity=64)
    pub = T.declare_sample_publisher(a, key)
    assert T.wait_for_subscriber(pub, timeout_s=2.0)
    assert samples.poll() == []
    pub.put(b"".join(T.encode_sample("run1", k=k, t_ns=k, seq=k, value=np.array([k * 1.0]))
                     for k in (3, 4)))
    pub.put(T.encode_sample("other", k=9, t_ns=9, seq=9, value=np.ones(1)))
    got = samples.wait()
    deadline = time.monotonic() + 2.0
    while len(got) < 2 and time.monotonic() < deadline:
        got += samples.poll()
    assert [(m.k, m.value[0]) for m in got] == [(3, 3.0), (4, 4.0)]
    pub.put(T.encode_sample("run1", k=99, t_ns=99, seq=99, value=np.ones(1)))   # after the other run's
    got, deadline = [], time.monotonic() + 2.0
    while not got and time.monotonic() < deadline:
        got = samples.poll()
    assert [m.k for m in got] == [99]                   # the other run's sample, before it, was skipped
    # a wait with nothing coming is ended by wake() from another thread
    threading.Timer(0.2, samples.wake).start()
    t0 = time.monotonic()
    assert samples.wait() == [] and 0.15 < time.monotonic() - t0 < 2.0
    # with spin_s it first polls (yielding the CPU between polls), then blocks until the wake;
    # the polls are counted, not the CPU they took (two CPU hogs beside it leave it little)
    polls, poll = [], samples.poll
    samples.poll = lambda: polls.append(1) or poll()
    threading.Timer(0.4, samples.wake).start()
    t0 = time.monotonic()
    assert samples.wait(spin_s=0.2) == []
    assert 0.35 < time.monotonic() - t0 < 2.0 and len(polls) > 1
    samples.poll = poll
    threading.Timer(0.05, lambda: pub.put(T.encode_sample("run1", k=5, t_ns=5, seq=5,
                                                          value=np.ones(1)))).start()
    assert [m.k for m in samples.wait(spin_s=2.0)] == [5]     # found by a poll, well before 2 s
    # wake() is session-local: the publishing session's own queue on the key sees nothing
    other = T.SampleQueue(a, key, run="run1", capacity=16)
    samples.wake()
    # b's own queue is closed first, so the publisher's match can only be a's queue (with it open,
    # the match was b's local subscriber and the put could beat a's subscription to b)
    samples.close()
    from_b = T.declare_sample_publisher(b, key)          # then a sample from b: a's queue sees only it
    assert T.wait_for_subscriber(from_b, timeout_s=2.0)
    from_b.put(T.encode_sample("run1", k=6, t_ns=6, seq=6, value=np.ones(1)))
    seen, deadline = [], time.monotonic() + 2.0
    while not seen and time.monotonic() < deadline:
        seen = other.poll()
    assert [m.k for m in seen] == [6]
    other.close()


def test_control_messages_are_filtered_by_run(pair):
    a, b, _ = pair
    got: queue.Queue = queue.Queue()
    sub = T.subscribe_control(b, "run1", on_control=got.put)
    pub = T.declare_sample_publisher(a, T.control_key("run1", "orch"))
    assert T.wait_for_subscriber(pub, timeout_s=2.0)
    pub.put(T.encode_control(T.ControlMsg("run2", T.ControlKind.STOP, "orch")))
    pub.put(T.encode_control(T.ControlMsg("run1", T.ControlKind.START, "orch", k=0)))
    assert got.get(timeout=2.0).kind == T.ControlKind.START
    assert got.empty()             # handled in publication order: run2's STOP, before START, was ignored


def test_liveliness_loss_is_seen_within_a_second_after_close():
    a = T.open_session(lease_ms=LEASE_MS)
    b = T.open_session(connect=T.listening_endpoints(a), lease_ms=LEASE_MS)
    lost: queue.Queue = queue.Queue()
    with T.AliveWatcher(a, run="run1", on_lost=lost.put) as watcher:
        # another run's token first: by the time "slave" is seen, the intruder's was handled, not seen
        tokens = [T.declare_alive(b, run="run2", node="intruder"),
                  T.declare_alive(b, run="run1", node="slave")]
        assert watcher.wait_alive(["slave"], timeout_s=2.0)
        assert watcher.alive == {"slave"} and not watcher.lost
        t0 = time.monotonic_ns()
        b.close()
        assert watcher.wait_lost("slave", timeout_s=1.0)
        assert (watcher.lost["slave"] - t0) < 1_000_000_000
        assert lost.get(timeout=1.0) == "slave" and watcher.alive == frozenset()
        del tokens
    a.close()


def test_connecting_to_nobody_raises_peer_error():
    with pytest.raises(PeerError, match="cannot open a Zenoh session") as err:
        T.open_session(connect=["tcp/127.0.0.1:1"], connect_timeout_s=0.3)
    assert "tcp/127.0.0.1:1" in err.value.where and "running" in err.value.fix


# ------------------------------------------------------------- a real second process

ECHO_PEER = textwrap.dedent("""
    import sys, threading
    import numpy as np
    from cosim import transport as T
    endpoint, run = sys.argv[1], sys.argv[2]
    s = T.open_session(connect=[endpoint], lease_ms=%d)
    pub = T.declare_sample_publisher(s, T.sample_key(run, "echo", "y"))
    def echo(key, msg):
        pub.put(T.encode_sample(run, k=msg.k, t_ns=msg.t_ns, seq=msg.seq + 1,
                                value=2.0 * msg.value))
    sub = T.subscribe_samples(s, T.sample_key(run, "orch", "u"), run=run, on_sample=echo)
    token = T.declare_alive(s, run=run, node="echo")
    threading.Event().wait()
""" % LEASE_MS)


def test_across_processes_samples_flow_and_sigkill_is_seen_within_a_second():
    a = T.open_session(lease_ms=LEASE_MS)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    child = subprocess.Popen([sys.executable, "-c", ECHO_PEER, T.listening_endpoints(a)[0],
                              "run9"], env=env)
    try:
        got: queue.Queue = queue.Queue()
        sub = T.subscribe_samples(a, T.sample_key("run9", "echo", "y"), run="run9",
                            on_sample=lambda key, msg: got.put(msg))
        with T.AliveWatcher(a, run="run9") as watcher:
            assert watcher.wait_alive(["echo"], timeout_s=20.0)
            pub = T.declare_sample_publisher(a, T.sample_key("run9", "orch", "u"))
            assert T.wait_for_subscriber(pub, timeout_s=5.0)
            pub.put(T.encode_sample("run9", k=4, t_ns=4_000, seq=10, value=np.arange(8.0)))
            msg = got.get(timeout=5.0)
            assert (msg.k, msg.seq) == (4, 11) and msg.value.tolist() == (2 * np.arange(8.0)).tolist()
            assert watcher.alive == {"echo"} and not watcher.lost
            t0 = time.monotonic_ns()
            child.send_signal(signal.SIGKILL)
            assert watcher.wait_lost("echo", timeout_s=1.0)
            assert watcher.lost["echo"] - t0 < 1_000_000_000
    finally:
        child.kill()
        child.wait()
        a.close()


def test_waking_a_sample_queue_after_its_session_closed_is_a_no_op():
    # a liveliness callback can set a fault (and wake every queue) while the run shuts down
    s = T.open_session()
    samples = T.SampleQueue(s, T.sample_key("run1", "plant", "q"), run="run1", capacity=16)
    s.close()
    samples.wake()


# ------------------------------------------------------------------- hosts and clocks

def test_a_session_listens_on_loopback_unless_it_connects_to_another_host():
    assert T.default_listen([]) == [T.DEFAULT_LISTEN]
    assert T.default_listen(["tcp/127.0.0.1:7447", "tcp/localhost:1"]) == [T.DEFAULT_LISTEN]
    # another host: the address the kernel sends from towards it (the first with a route)
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.connect(("192.0.2.1", 7447))    # TEST-NET-1: routed by a default route, never used
        except OSError:
            pytest.skip("no IPv4 route off this host")
        local = probe.getsockname()[0]
    assert T.default_listen(["tcp/192.0.2.1:7447"]) == [f"tcp/{local}:0"]
    config = T.session_config(connect=["tcp/192.0.2.1:7447"])
    assert json.loads(config.get_json("listen/endpoints")) == [f"tcp/{local}:0"]


def test_the_clock_offset_is_ntps_estimate_from_the_shortest_round_trip():
    # this clock 500 ns ahead: sent at 1000, the reference read 600 midway, back at 1200
    assert T.clock_offset([(1000, 600, 1200)]) == (500, 200)
    # a queued round trip (1 us) is ignored for the shortest (100 ns)
    assert T.clock_offset([(0, -9_000, 1_000), (2000, 1550, 2100)]) == (500, 100)
    assert T.clock_offset([(0, 10_050, 100)]) == (-10_000, 100)   # behind the reference


def test_measuring_against_a_clock_queryable_on_one_host_finds_no_offset(pair):
    a, b, _ = pair
    clock = T.declare_clock(a, run="run1")
    # the queryable reaches b's session a moment after it is declared: ask until it answers
    deadline, measured = time.monotonic() + 10.0, None
    while measured is None and time.monotonic() < deadline:
        measured = T.measure_clock_offset(b, run="run1")
    assert measured is not None, "the clock queryable never answered"
    offset, rtt = measured
    assert 0 < rtt < 50_000_000 and abs(offset) <= rtt   # one clock: the offset is within the round trip
    assert T.measure_clock_offset(b, run="other", rounds=2, timeout_s=0.2) is None
    clock.undeclare()
