"""Realtime receivers: what arrives is delivered after the injected delay, or, with
``compensate: true``, so that transport latency plus injected delay equals the link's delay."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from cosim import transport as T
from cosim.links import Link, LinkSpec
from cosim.node import _Incoming
from cosim.transport import SampleMsg

H_NS = 1_000_000


class _Net:
    """The parts of cosim.node.Network an _Incoming uses, over a real loopback session."""

    def __init__(self, session):
        self.session = session
        self.run_id = "rt-test"
        self.realtime = True
        self.cond = threading.Condition()


@pytest.fixture(scope="module")
def session():
    s = T.open_session()
    yield s
    s.close()


def deliveries(session, *, compensate: bool, sent_k: int, received_at_k: int, steps: int = 60):
    link = Link(LinkSpec(delay_ns=10 * H_NS, compensate=compensate), h_ns=H_NS, width=1, seed=0)
    inc = _Incoming(_Net(session), T.sample_key("rt-test", "a", "x"), link, lookahead=10, period=1,
                    source_node="a", name="a/x/b/x")
    out = np.zeros(1)
    got = {}
    for k in range(steps):
        if k == 0:  # a first sample, so the link is filled with 0.0
            inc._on_sample("", SampleMsg("rt-test", 0, 0, 0, 0, False, np.array([0.0])))
        if k == received_at_k:
            inc._on_sample("", SampleMsg("rt-test", sent_k, sent_k * H_NS, 1, 0, False, np.array([7.0])))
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
