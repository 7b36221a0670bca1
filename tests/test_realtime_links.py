"""Realtime receivers: what arrives is delivered after the injected delay, or, with
``compensate: true``, so that transport latency plus injected delay equals the link's delay."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
import zenoh

from cosim import transport as T
from cosim.links import Link, LinkSpec
from cosim.node import _Incoming, _Outgoing
from cosim.transport import SampleMsg

H_NS = 1_000_000


class _Net:
    """The parts of cosim.node.Network an _Incoming uses, over a real loopback session."""

    def __init__(self, session):
        self.session = session
        self.run_id = "rt-test"
        self.realtime = True
        self.cond = threading.Condition()
        self.n_steps = 1000           # the run's last step and macro step (the links' guards check them)
        self.t_ns_of_k = H_NS
        self.refused_errors: list = []
        self.refused = self.refused_errors.append   # what the links' guards refuse goes here


@pytest.fixture(scope="module")
def session():
    s = T.open_session()
    yield s
    s.close()


def deliveries(session, *, compensate: bool, sent_k: int, received_at_k: int, steps: int = 60):
    link = Link(LinkSpec(delay_ns=10 * H_NS, compensate=compensate), h_ns=H_NS, width=1, seed=0)
    inc = _Incoming(_Net(session), T.sample_key("rt-test", "a", "x"), link, lookahead=10, period=1,
                    source_node="a", name="a/x/b/x", capacity=64)
    out = np.zeros(1)
    got = {}
    for k in range(steps):
        if k == 0:  # a first sample, so the link is filled with 0.0
            inc.arrived([SampleMsg("rt-test", 0, 0, 0, 0, False, np.array([0.0]))], 0)
        if k == received_at_k:
            inc.arrived([SampleMsg("rt-test", sent_k, sent_k * H_NS, 1, 0, False, np.array([7.0]))], 0)
        if inc.release(k, out) and out[0] == 7.0:
            got.setdefault("k", k)
    return got.get("k")


def test_without_compensation_latency_adds_to_the_delay(session):
    # sent at step 20, arrives at step 25 (5 ms of transport): released 10 steps after arrival
    assert deliveries(session, compensate=False, sent_k=20, received_at_k=25) == 35


def test_with_compensation_the_total_is_the_links_delay(session):
    # the same message: released 10 steps after it was sent
    assert deliveries(session, compensate=True, sent_k=20, received_at_k=25) == 30


def test_with_compensation_a_message_later_than_the_delay_is_released_at_once(session):
    # 15 ms of transport for a 10 ms link: nothing left to inject
    assert deliveries(session, compensate=True, sent_k=20, received_at_k=35) == 35


@pytest.mark.parametrize("batch_steps, period, pushes, payloads", [
    (0, 1, 7, [1] * 7),          # realtime or a zero-delay link: every sample at once
    (1, 1, 7, [1] * 7),          # a 1-step delay leaves no slack to batch
    (5, 1, 7, [5, 2]),           # 5 steps: samples 0-4 leave with the push of step 4; flush sends 5-6
    (5, 2, 6, [3, 3]),           # a source of period 2: 0, 2, 4 leave at step 4, 6, 8, 10 at step 10
    (5, 5, 3, [1, 1, 1]),        # period 5 = the delay: the next push (k + 5) would be too late
])
def test_lockstep_sender_batches_a_delayed_links_samples_no_later_than_needed(session, batch_steps, period,
                                                                              pushes, payloads):
    key = T.sample_key("rt-test", "src", f"batch{batch_steps}p{period}")
    raw = session.declare_subscriber(key, zenoh.handlers.FifoChannel(64))
    out = _Outgoing(_Net(session), key, H_NS, batch_steps=batch_steps, period=period)
    got: list[list[int]] = []

    def receive() -> None:
        """Take what the sender published so far: up to a marker put after it on the same publisher."""
        out._pub.put(b"MARK")
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            sample = raw.try_recv()
            if sample is None:
                time.sleep(0.001)
            elif (data := sample.payload.to_bytes()) == b"MARK":
                return
            else:
                got.append([m.k for m in T.decode_samples(data, run="rt-test")])
        raise AssertionError("the marker never arrived")

    for k in range(0, pushes * period, period):
        out.push(k, float(k))
        receive()
        # every sample a receiver needs by step k + period (the next push) is out: s + d <= k + period
        sent = [s for batch in got for s in batch]
        assert all(s in sent for s in range(0, k + 1, period) if s + batch_steps <= k + period)
    out.flush()
    receive()
    assert [len(b) for b in got] == payloads
    assert [s for b in got for s in b] == list(range(0, pushes * period, period))
    raw.undeclare()


@pytest.mark.parametrize("text, expected", [("", 50), ("  ", 50), ("0", 0), ("1", 1), ("50", 50), ("99", 99),
                                            ("-1", None), ("100", None), ("-5", None), ("abc", None),
                                            ("inf", None), ("nan", None), ("1e300", None), ("50.5", None)])
def test_rt_priority_is_0_to_99_or_unset_for_50_and_anything_else_is_refused_naming_the_variable(monkeypatch, text,
                                                                                                 expected):
    from cosim.errors import CosimError
    from cosim.node import RT_PRIORITY_ENV, realtime_priority

    monkeypatch.setenv(RT_PRIORITY_ENV, text)
    if expected is not None:
        assert realtime_priority() == expected
        return
    with pytest.raises(CosimError) as err:
        realtime_priority()
    assert RT_PRIORITY_ENV in err.value.what and "1 to 99" in err.value.fix


# run in a child process (its threads' scheduling is changed, not the test process's): a helper
# thread stands for Zenoh's; each policy is read back from the kernel for every thread
_SCHEDULING_PROBE = r"""
import json, os, sys, threading
from cosim.node import realtime_scheduling
if sys.argv[1] == "nobody":
    os.setuid(65534)            # an unprivileged user: the kernel refuses SCHED_FIFO (RLIMIT_RTPRIO 0)
stop = threading.Event()
helper = threading.Thread(target=stop.wait)
helper.start()
def policies():
    return [(os.sched_getscheduler(t), os.sched_getparam(t).sched_priority)
            for t in (threading.get_native_id(), helper.native_id)]
with realtime_scheduling(int(sys.argv[2]), warn_refusal=sys.argv[3] == "asked") as on:
    inside = policies()
after = policies()
stop.set()
print(json.dumps({"on": on, "inside": inside, "after": after}))
"""


@pytest.mark.parametrize("user,priority,asked", [("self", 20, "asked"), ("nobody", 20, "asked"),
                                                 ("nobody", 50, "default"), ("self", 0, "asked"),
                                                 ("nobody", 0, "asked")])
def test_realtime_scheduling_puts_the_loop_before_its_helpers_then_restores(user, priority, asked):
    import json
    import os
    import subprocess
    import sys

    if user == "nobody" and os.geteuid() != 0:
        pytest.skip("dropping to an unprivileged user needs root")
    if user == "self" and priority and os.geteuid() != 0:
        pytest.skip("SCHED_FIFO needs root (or CAP_SYS_NICE) here")
    proc = subprocess.run([sys.executable, "-c", _SCHEDULING_PROBE, user, str(priority), asked],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout)
    normal = [[os.SCHED_OTHER, 0], [os.SCHED_OTHER, 0]]
    helpers_batch = [[os.SCHED_OTHER, 0], [os.SCHED_BATCH, 0]]
    assert got["after"] == normal
    if user == "self" and priority:      # root: the step loop's thread at 20, every other thread at 19
        if not got["on"]:
            pytest.skip("the kernel refuses SCHED_FIFO to root here (a container without real-time bandwidth)")
        assert got["inside"] == [[os.SCHED_FIFO, 20], [os.SCHED_FIFO, 19]]
    else:    # normal scheduling, asked for or FIFO refused: the helpers SCHED_BATCH (no privilege needed)
        assert not got["on"] and got["inside"] == helpers_batch
    if user == "nobody" and asked == "asked" and priority:    # refused: said once, and the run goes on
        assert "refused SCHED_FIFO" in proc.stderr and "COSIM_RT_PRIORITY=20" in proc.stderr
    if asked == "default":      # the default priority, refused: no warning (the summary says "refused")
        assert "refused" not in proc.stderr, proc.stderr


def test_the_watchdog_of_a_realtime_process_ends_once_no_wait_is_left_and_comes_back_for_the_next():
    # realtime waits only for each link's first sample; a watchdog left running woke 20 times a
    # second for the whole run, taking the GIL from the step loop
    import threading

    from cosim.node import Network

    class Samples:                      # what the watchdog calls on a wait's link
        def __init__(self) -> None:
            self.woken = threading.Event()

        def wake(self) -> None:
            self.woken.set()

    class Waiting:
        def __init__(self) -> None:
            self.samples = Samples()

    net = Network.__new__(Network)      # the watchdog's state alone: no session
    net.realtime, net._waiting, net._watchdog = True, None, None
    net._watchdog_lock, net._closed = threading.Lock(), threading.Event()
    for _ in range(2):                  # the second wait starts it again
        link = Waiting()
        net._waiting = (0.0, link)      # a wait, as wait_for_sample sets it before starting the watchdog
        net._start_watchdog()
        thread = net._watchdog
        assert link.samples.woken.wait(10.0)     # a wait that lasts is woken (after 50-100 ms)
        net._waiting = None
        thread.join(timeout=10.0)
        assert not thread.is_alive() and net._watchdog is None
    net._closed.set()
