"""Distributed runs: stations and separate controllers as processes over Zenoh.

Index: `assign_nodes`, `run_distributed`, `run_node`, `Network`, `ORCHESTRATOR`,
`scenario_digest`, `differing_fields`, `CLOCK_WARN_NS`.

Every process loads the same scenario and builds the same wiring (the same
signal slots, links and seeds), then runs `cosim.orchestrator.run_loop` over
its own `Part`. A link whose source and receiver run in different processes
lives with its receiver: the sender publishes each sample it would have pushed
(``cosim/<run>/<node>/<link>``), the receiver pushes what arrives into its
`cosim.links.Link` just before it releases, so loss, jitter and noise are
drawn by the same generator as inline. A zero-delay connection between
processes becomes a zero-delay link.

Modes:

- ``lockstep``: before releasing link l at step k the receiver waits until it
  has every sample sent at or before step k - d_l (d_l: the link's minimum
  delay in steps, its lookahead), so the trace is the inline one, and a
  process waits only where a link with a small lookahead crosses processes. A
  sample that the link loses is still sent (the receiver's link drops it), so
  nobody waits for a null message.
- ``realtime``: every process paces its steps to the wall clock from a common
  start instant and never waits for samples; what has arrived is pushed as
  sent at the receiver's current step (``compensate: true``: at its send step,
  so the measured transport latency counts towards the link's delay).
  Per-step lateness, deadline misses and per-message latencies go in the trace.

`cosim run` (`run_distributed`) is the orchestrator process: it runs the
instances of no station, spawns a `cosim node` process per station and
separate controller (except those named ``--remote``, started by hand on other
hosts), waits for their READY, starts them, watches their liveliness tokens,
and merges every process's part of the trace into one MCAP.

Across hosts every process exchanges samples with its peers directly (Zenoh
peers do not route for one another): each listens where they reach it
(`cosim.transport.default_listen`), and READY says which peers it has not
reached yet, the digest of its effective scenario and its clock offset.
"""

from __future__ import annotations

import array
import collections
import contextlib
import ctypes
import gc
import hashlib
import json
import logging
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from . import stops
from .errors import REALTIME_STATUS_KEYS, CosimError, Diverged, Interrupted, PeerError, percent
from .links import Link, make_link, write_transport_channel
from .orchestrator import Part, RunResult, make_run_state, run_loop, trace_metadata
from .profile import Profile, activate, phase, process_age_s
from .profile import active as profile_active
from .run_secret import child_environment, remote_node_args, session_credentials
from .scenario import Scenario, key_safe
from .trace import TraceWriter
from .trace_merge import ID_SPAN, merge_parts, part_end_ns, part_path, parts_dir
from .wiring import System, Wiring, build_wiring, resolve_system

log = logging.getLogger("cosim.node")

#: The interpreter's thread switch interval in node processes (Python's default is 5 ms):
#: Zenoh runs the control and liveliness callbacks on its own threads, which must get the GIL
#: from the step loop (the samples the step loop reads itself, `cosim.transport.SampleQueue`).
_SWITCH_INTERVAL_S = 0.0002

#: After a fault, how long the orchestrator waits for the nodes still alive to stop and report
#: (their parts of the trace up to where they stopped are then merged).
_STOP_GRACE_S = 3.0

#: Realtime: the common start instant is this long after START (ns). Every process sets up
#: its part and runs step 0 in it (about 0.1 s at load 7); a longer margin only delays the start.
_START_MARGIN_NS = 500_000_000

#: The node name of the `cosim run` process (the instances of no station).
ORCHESTRATOR = "orchestrator"


def assign_nodes(scenario: Scenario) -> dict[str, str]:
    """Instance -> process: its station, its own name (``process: separate``), or ORCHESTRATOR."""
    node_of = {m: st for st, members in scenario.stations for m in members}
    for c in scenario.controllers:
        if c.process == "separate" and c.name not in node_of:
            node_of[c.name] = c.name
    for name in [p.name for p in scenario.plants] + [c.name for c in scenario.controllers]:
        node_of.setdefault(name, ORCHESTRATOR)
    return node_of


def part_of(scenario: Scenario, node_of: dict[str, str], node: str) -> Part:
    return Part(node, frozenset(p.name for p in scenario.plants if node_of[p.name] == node),
                frozenset(c.name for c in scenario.controllers if node_of[c.name] == node))


def _link_port(name: str) -> str:
    """A link's name as one chunk of its Zenoh key, the same for any port name an FMU may use.

    ``/`` becomes ``.``; ASCII letters, digits and ``-`` stay; every other character
    (``_`` included, so that the mapping is one-to-one) becomes ``_xx`` per UTF-8 byte:
    ``master/x/coupling_s/x_m`` -> ``master.x.coupling_5fs.x_5fm``, ``p/der(x)/c/u`` ->
    ``p.der_28x_29.c.u``. Two links never share a key, and a name valid inline is valid here.
    """
    return "".join("." if c == "/" else c if c.isascii() and (c.isalnum() or c == "-")
                   else "".join(f"_{b:02x}" for b in c.encode()) for c in name)


def new_run_id(scenario: Scenario) -> str:
    base = key_safe(scenario.name)[:40] or "run"    # a name that is not ASCII is one in every mode
    return f"{base}-{uuid.uuid4().hex[:8]}"


# ---------------------------------------------------------------------------
# links between processes


class _Outgoing:
    """Sender side of a link whose receiver runs elsewhere: push publishes.

    In lockstep a link with a delay of d >= 2 steps sends its samples in
    batches: the sample of step s leaves with the last push of its source at
    or before step s + d - 1 (the source pushes every `period` steps), before
    its receiver needs it (at step s + d), so nobody waits longer than without
    batching, and the process publishes one message per d steps instead of
    one per step (a Zenoh put costs 20-50 µs here). Realtime sends every
    sample at once.
    """

    profile_push = "transport send"     # the loop phase of `push` in `cosim run --profile`

    def __init__(self, net: "Network", key: str, h_ns: int, *, batch_steps: int, period: int = 1) -> None:
        from . import transport as T

        self._pub = T.declare_sample_publisher(net.session, key)
        self._encode = T.encode_sample
        self._run = net.run_id
        self._h_ns = h_ns
        self._span = max(batch_steps - 1, 0)
        self._period = period
        self._batch: list[bytes] = []
        self._first_k = 0
        self.seq = 0

    def push(self, k: int, value) -> None:
        if not self._batch:
            self._first_k = k
        self._batch.append(self._encode(self._run, k=k, t_ns=k * self._h_ns, seq=self.seq,
                                        value=np.atleast_1d(value), wall_ns=time.time_ns()))
        self.seq += 1
        if k + self._period > self._first_k + self._span:   # the next push would be too late
            self.flush()

    def flush(self) -> None:
        """Publish the samples not sent yet, as one message.

        The batch is emptied before the put: a stop (SIGTERM, Ctrl-C) raised between the
        two would otherwise leave a sent batch to be sent again by the next flush, which
        its receiver refuses as a repeated step (`cosim.transport.LinkGuard`).
        """
        if self._batch:
            data = b"".join(self._batch)
            self._batch.clear()
            self._pub.put(data)


class _Incoming:
    """Receiver side of a link whose source runs elsewhere: fills its Link, then releases.

    Both modes read the link's `SampleQueue` from the step loop: Zenoh's thread only
    puts each payload in its channel, and no Python runs there, so no thread takes the
    GIL from a step (realtime took samples in a Python callback until 2026-12-23: a
    delivery then stalled the step, or the wake-up after a short sleep). Realtime
    stamps each sample with the wall time the step loop took it, for the latency
    record.
    """

    profile_release = "transport wait"  # the loop phase of `release` in `cosim run --profile`

    def __init__(self, net: "Network", key: str, link: Link, *, lookahead: int, period: int,
                 source_node: str, name: str, capacity: int, lag: int = 0) -> None:
        from . import transport as T

        self.net = net
        self.link = link
        self.lookahead = lookahead
        self.lag = lag
        self.period = period
        self.source_node = source_node
        self.name = name
        # arrived, not yet pushed: (k, value) in lockstep, (k, value, send wall, receive wall) in realtime
        self.queue: collections.deque = collections.deque()
        self.newest_k = -1
        # realtime: k at receipt, sent step, send wall, receive wall (ns) of every message, flat
        # (32 bytes a message, not a tuple's 150: an hour at 1 kHz is 3.6 million); written as
        # /transport/<link> by links.write_transport_channel
        self.latencies = array.array("q")
        self._last_push = -1
        self._held = None        # realtime: the newest sample not pushed yet
        # every arriving payload is checked against the link: its sender from the key, then width and step
        guard = T.LinkGuard(link=name, sender=source_node, width=link.width, period=period,
                            n_steps=net.n_steps, h_ns=net.t_ns_of_k)
        self.samples = T.SampleQueue(net.session, key, run=net.run_id, capacity=capacity, guard=guard)

    def take(self, msgs) -> None:
        """Queue messages read from `samples` (realtime: stamped with the wall time now)."""
        if self.net.realtime:
            self.arrived(msgs, time.time_ns())
            return
        for msg in msgs:
            self.queue.append((msg.k, msg.value))
            self.newest_k = msg.k

    def arrived(self, msgs, received_ns: int) -> None:
        """Realtime: queue messages that the step loop took at wall time `received_ns`."""
        for msg in msgs:
            self.queue.append((msg.k, msg.value, msg.wall_ns, received_ns))
            self.newest_k = msg.k

    def push(self, k: int, value) -> None:  # never called: the source is elsewhere
        raise AssertionError(f"link {self.name} has its source in another process")

    def release(self, k: int, out: np.ndarray) -> bool:
        if self.net.realtime:
            self._drain_realtime(k)
        else:
            self._drain_lockstep(k)
        return self.link.release(k, out)

    def _drain_lockstep(self, k: int) -> None:
        """Give the link exactly what the inline run's link holds at its release of step k.

        Inline, the source has pushed its samples of steps <= k - lag by then
        (lag 1: a controller that runs after this consumer in the step loop).
        Beyond the lookahead, sample 0 matters from step `lag` on even before
        it is due: the link starts from the source's first value (`Link.release`).
        """
        self.take(self.samples.poll())
        s = k - self.lookahead
        needed = (s // self.period) * self.period if s >= 0 else -1
        if self.link.seq == 0 and k >= self.lag:
            needed = max(needed, 0)
        if needed >= 0 and self.newest_k < needed:
            self.net.wait_for_sample(self, needed, k=k)
        queue, limit = self.queue, k - self.lag
        while queue and queue[0][0] <= limit:
            sk, value = queue.popleft()
            self.link.push(sk, value)

    def _drain_realtime(self, k: int) -> None:
        """Push what has arrived, as sent at step k (`compensate`: at its send step, if later).

        The link starts as inline does, from the sender's step-0 sample: the receiver
        waits for it at step `lag` (every process runs step 0 before the paced start,
        `Pacer`), pushes it first, and from then on only the newest arrival matters.
        """
        self.take(self.samples.poll())
        if self._last_push < 0:
            if k < self.lag:     # inline, the sender's step-0 sample reaches this link only at step `lag`
                return
            if self.newest_k < 0:
                self.net.wait_for_sample(self, 0, k=k)
        arrived = list(self.queue)
        self.queue.clear()
        for item in arrived:     # each message's latency once, at the step that first sees it
            self.latencies.extend((k, item[0], item[2], item[3]))
        if arrived and self._last_push < 0:
            self._push_arrived(k, arrived.pop(0))   # the sender's step-0 sample: the inline link's first
        if arrived:
            self._held = arrived[-1]          # only the newest can still matter
        if self._held is not None and self._push_arrived(k, self._held):
            self._held = None

    def _push_arrived(self, k: int, item) -> bool:
        """Push one arrived sample at step k or earlier; False if step k already has one."""
        sk, value = item[0], item[1]
        k_push = min(k, max(sk, k - self.lookahead)) if self.link.spec.compensate else k
        k_push = max(k_push, self._last_push + 1)
        if k_push > k:           # this step already has its sample: the next step takes it
            return False
        self.link.push(k_push, value)
        self._last_push = k_push
        return True


class Network:
    """One process's Zenoh side of a run: its links to other processes, control and faults."""

    def __init__(self, session, *, run_id: str, node: str, scenario: Scenario, wiring: Wiring,
                 node_of: dict[str, str], timeout_s: float) -> None:
        from . import transport as T

        self.session = session
        self.run_id = run_id
        self.node = node
        self.realtime = scenario.run.mode == "realtime"
        self.timeout_s = timeout_s
        self.spin_s = scenario.run.spin_s
        self.cond = threading.Condition()
        self.fault: str | None = None
        self.fault_exc: type[CosimError] = PeerError
        self.fault_fix = ""     # the fix the failing process gave, if any
        self.t_ns_of_k = scenario.run.h_ns
        self.n_steps = scenario.run.n_steps
        self.k = -1             # the step this process's loop is at (-1: none runs here)
        self.lost_peer = ""     # the process whose vanishing stopped this one, if that was the fault
        #: node -> how far its wall clock is ahead of the orchestrator's, ns (measured at READY)
        self.clock_offsets_ns: dict[str, int] = {}
        self._waiting: tuple[float, _Incoming] | None = None   # (deadline, link) of a lockstep wait
        self._watchdog: threading.Thread | None = None
        self._watchdog_lock = threading.Lock()   # the watchdog's start and its end in realtime
        self._closed = threading.Event()
        h_ns = scenario.run.h_ns
        periods = {c.name: c.period for c in scenario.controllers}
        step_order = [cw.name for cw in wiring.controllers]   # the step loop's controller order
        self.links: list = []
        self.incoming: list[_Incoming] = []
        self.outgoing: list[_Outgoing] = []
        for lw in wiring.links:
            src, dst = node_of[lw.source], node_of[lw.consumer]
            key = T.sample_key(run_id, src, _link_port(lw.name))
            if dst == node:
                link = make_link(lw, h_ns)
                if src == node:
                    self.links.append(link)
                else:
                    later = (lw.source in step_order and lw.consumer in step_order
                             and step_order.index(lw.source) > step_order.index(lw.consumer))
                    inc = _Incoming(self, key, link, lookahead=lw.lookahead,
                                    period=periods.get(lw.source, 1), source_node=src, name=lw.name,
                                    capacity=scenario.run.n_steps + 2, lag=int(later))
                    self.incoming.append(inc)
                    self.links.append(inc)
            elif src == node:
                out = _Outgoing(self, key, h_ns, period=periods.get(lw.source, 1),
                                batch_steps=0 if self.realtime else lw.lookahead)
                self.outgoing.append(out)
                self.links.append(out)
            else:
                self.links.append(None)

    def flush(self) -> None:
        """Send every sample not sent yet and stop the watchdog (at the end of the part's run)."""
        self._closed.set()
        for out in self.outgoing:
            out.flush()

    def set_fault(self, why: str, exc: type[CosimError] = PeerError, *, fix: str = "") -> None:
        with self.cond:
            if self.fault is None:
                self.fault, self.fault_exc, self.fault_fix = why, exc, fix
            self.cond.notify_all()
        self._wake_all()

    def refused(self, exc: PeerError) -> None:
        """A message a `cosim.transport.LinkGuard` or the control check refused: the run fails with it."""
        self.set_fault(f"{exc.where + ': ' if exc.where else ''}{exc.what}", PeerError, fix=exc.fix)

    def check(self, k: int) -> None:
        """Raise the pending fault, if any (called every step)."""
        self.k = k
        if self.fault is not None:
            raise self.fault_exc(self.fault, where=f"node {self.node!r} at t = {k * self.t_ns_of_k / 1e9:.6g} s")

    def wait_for_sample(self, inc: _Incoming, needed: int, *, k: int) -> None:
        """Block until link ``inc`` has the sample of step ``needed``.

        Raises the pending fault (a node lost, an error elsewhere: `set_fault`
        wakes the blocked read) or a PeerError after `timeout_s` (checked
        whenever `_watch` wakes the read).
        """
        for out in self.outgoing:   # never wait with samples held back: a peer may wait for them
            out.flush()
        deadline = time.monotonic() + self.timeout_s
        self._waiting = (deadline, inc)     # a new tuple per wait: `_watch` tells waits apart
        self._start_watchdog()
        try:
            while inc.newest_k < needed:
                self.check(k)
                if time.monotonic() >= deadline:
                    raise PeerError(f"waited {self.timeout_s:g} s for the sample of step {needed} on link "
                                    f"{inc.name} from {inc.source_node!r}: node {inc.source_node!r} is alive "
                                    f"but stuck",
                                    where=f"node {self.node!r} at t = {k * self.t_ns_of_k / 1e9:.6g} s",
                                    fix="see the node's own error output; raise run.timeout for slow nodes")
                inc.take(inc.samples.wait(spin_s=self.spin_s))
        finally:
            self._waiting = None

    def _start_watchdog(self) -> None:
        with self._watchdog_lock:
            if self._watchdog is None:
                self._watchdog = threading.Thread(target=self._watch, name="cosim-watchdog", daemon=True)
                self._watchdog.start()

    def _watch(self) -> None:
        """Wake a lockstep wait every 50-100 ms while it lasts.

        The woken loop re-checks the fault and the deadline, and Python gets
        the chance to raise a pending KeyboardInterrupt, which it cannot do
        while blocked in Zenoh's ``recv``. Short waits (most) are never woken.
        In realtime the only waits are for each link's first sample, before the
        paced steps: the watchdog ends once none is waiting (a later wait starts
        it again), so that for the rest of the run no thread of this process
        wakes 20 times a second to take the GIL from the step loop.
        """
        seen = None
        while not self._closed.wait(0.05):
            with self._watchdog_lock:
                waiting = self._waiting
                if waiting is None and self.realtime:
                    self._watchdog = None
                    return
            if waiting is not None and waiting is seen:
                waiting[1].samples.wake()
            seen = waiting

    def _wake_all(self) -> None:
        for inc in self.incoming:
            inc.samples.wake()


# ---------------------------------------------------------------------------
# realtime pacing


def _reduce_timer_slack() -> None:
    """Ask Linux for 1 ns timer slack, so sleeps end close to their deadline (no busy-wait)."""
    try:
        libc = ctypes.CDLL(None)
        libc.prctl(29, 1, 0, 0, 0)  # PR_SET_TIMERSLACK
    except (OSError, AttributeError):
        pass


#: The environment variable that sets a realtime process's SCHED_FIFO priority, or 0 for
#: normal scheduling (`realtime_priority`).
RT_PRIORITY_ENV = "COSIM_RT_PRIORITY"

#: The SCHED_FIFO priority a realtime step loop asks for when ``$COSIM_RT_PRIORITY`` is unset:
#: ros2_control's controller manager asks for the same, on any kernel.
DEFAULT_RT_PRIORITY = 50


def realtime_priority() -> int:
    """The SCHED_FIFO priority of a realtime step loop: ``$COSIM_RT_PRIORITY`` (1..99), 0 for
    normal scheduling (``COSIM_RT_PRIORITY=0``), `DEFAULT_RT_PRIORITY` when it is unset.

    Raises a CosimError naming the variable for anything else (text, -1, 100, inf, nan).
    """
    text = _rt_priority_text()
    if not text:
        return DEFAULT_RT_PRIORITY
    try:
        prio = int(text)
    except ValueError:
        prio = -1
    if not 0 <= prio <= 99:
        raise CosimError(f"${RT_PRIORITY_ENV} = {text!r} is not a SCHED_FIFO priority",
                         where=f"the environment of process {os.getpid()}",
                         fix=f"give an integer from 1 to 99 (e.g. {RT_PRIORITY_ENV}=50), 0 for normal "
                             f"scheduling, or unset it for the default ({DEFAULT_RT_PRIORITY} where the "
                             "kernel allows it)")
    return prio


def _rt_priority_text() -> str:
    """``$COSIM_RT_PRIORITY`` as given, without surrounding blanks ("" if unset)."""
    return os.environ.get(RT_PRIORITY_ENV, "").strip()


def realtime_priority_asked() -> bool:
    """Whether ``$COSIM_RT_PRIORITY`` names the priority (a refusal is then worth a warning)."""
    return bool(_rt_priority_text())


def _other_threads() -> list[int]:
    """The thread ids of this process but the calling thread's ([] if /proc cannot say)."""
    me = threading.get_native_id()
    try:
        return sorted(int(t) for t in os.listdir("/proc/self/task") if int(t) != me)
    except OSError:
        return []


def _set_threads_policy(policy: int, main_priority: int) -> bool:
    """Give this process's threads a scheduling policy: the calling thread `main_priority`,
    every other thread (Zenoh's runtime, its callbacks) one less, so no helper thread of
    either station preempts a step loop. False if the kernel refused (not root, no
    CAP_SYS_NICE, or a container without real-time bandwidth): nothing is changed then.
    """
    me = threading.get_native_id()
    done = []
    try:
        for tid in [me] + _other_threads():
            prio = main_priority if tid == me or policy != os.SCHED_FIFO else max(main_priority - 1, 1)
            try:
                os.sched_setscheduler(tid, policy, os.sched_param(prio))
            except ProcessLookupError:     # a thread that ended meanwhile
                continue
            done.append(tid)
    except (PermissionError, OSError):
        for tid in done:
            with contextlib.suppress(OSError):
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        return False
    return True


def _set_own_policy(policy: int, priority: int) -> bool:
    """Give the calling thread `policy` at `priority`; False if the kernel refused."""
    try:
        os.sched_setscheduler(0, policy, os.sched_param(priority))
    except OSError:
        return False
    return True


def _set_helper_threads_policy(policy: int) -> list[int]:
    """Give every thread of this process but the calling one `policy` (SCHED_BATCH or
    SCHED_OTHER, priority 0: no privilege needed); the threads changed."""
    done = []
    for tid in _other_threads():
        with contextlib.suppress(OSError):      # a thread that ended meanwhile
            os.sched_setscheduler(tid, policy, os.sched_param(0))
            done.append(tid)
    return done


@contextlib.contextmanager
def realtime_scheduling(priority: int, *, warn_refusal: bool = True):
    """While in the block, this process's step loop (the calling thread) comes before its
    helper threads (Zenoh's runtime, its callbacks) on a CPU; back to SCHED_OTHER on exit.
    Yields whether SCHED_FIFO took effect.

    - `priority` > 0 (`realtime_priority`: by default `DEFAULT_RT_PRIORITY`) and the kernel
      allows it (root, CAP_SYS_NICE, or an rtprio limit of at least `priority`): every thread
      runs SCHED_FIFO (`_set_threads_policy`), the step loop at `priority`, the others one
      less. A FIFO step loop preempts whatever else runs when its step is due, other
      programs' CPU-bound work included (docs/distributed.md, "Realtime"). Linux's real-time
      throttling (95 % of each second by default) keeps a runaway FIFO thread from locking a
      CPU. A refusal is logged once if `warn_refusal` (the priority was asked for), and the
      run goes on as below.
    - Otherwise (normal scheduling, no privilege needed): the helper threads run SCHED_BATCH,
      which Linux never lets preempt a running thread when it wakes. A Zenoh put wakes the
      session's tx thread, which otherwise took the CPU from the step loop that woke it:
      seed 001's master spent a median 89 us in a put that took 28 us of CPU (docs/
      BENCHMARKS.md, "realtime_jitter with seed001"). The helpers keep their share of the
      CPU (SCHED_BATCH has normal weight), so samples and liveliness still flow on a
      loaded machine.
    """
    on = priority > 0 and _set_threads_policy(os.SCHED_FIFO, priority)
    if priority > 0 and not on:
        (log.warning if warn_refusal else log.debug)(
            "%s=%d: the kernel refused SCHED_FIFO (run as root, with CAP_SYS_NICE or an rtprio limit); "
            "running with normal scheduling", RT_PRIORITY_ENV, priority)
    batch = not on and bool(_set_helper_threads_policy(os.SCHED_BATCH))
    try:
        yield on
    finally:
        if on:
            _set_threads_policy(os.SCHED_OTHER, 0)
        if batch:
            _set_helper_threads_policy(os.SCHED_OTHER)


def settle_heap() -> None:
    """Collect the garbage and freeze what is left (modules, models, FMUs): kept for the run.

    Without it a full collection walks it all, a pause of tens of ms in the middle of
    the run. A process of a realtime run does it before READY (100-160 ms at load 7,
    which after START ate the margin before the paced start); `Pacer` does it again
    for what the set-up after START allocated, which takes microseconds then.
    """
    gc.collect()
    gc.freeze()


#: idle work (writing the trace) stops this long before the next step's wall time
_IDLE_MARGIN_NS = 150_000
#: A SCHED_FIFO step loop that has not slept for this long (it is behind: each step starts
#: when the last ends) goes to normal scheduling until it has caught up and sleeps again
#: (`Pacer`). Its helper threads, one priority lower, otherwise never ran: Zenoh's
#: keep-alives stopped and the peers declared the process gone once the lease (1 s) ran out;
#: and two such loops on two CPUs left every other program on the host 5 % of a CPU.
#: Long enough that the catch-up after a stall of the machine stays at FIFO (after a stall
#: S the loop is behind about S h / (h - w): 140 ms for 100 ms at seed 001's slave). At
#: 50 ms (until 2026-12-25) the slave went to normal scheduling right after such a stall,
#: its helpers and the master then came first, and it missed 8-28 % more steps (docs/
#: BENCHMARKS.md, "Injected stalls"). Short enough that a keep-alive (every lease / 4 =
#: 250 ms) goes out within half the lease.
_FIFO_MAX_BUSY_NS = 250_000_000


class Pacer:
    """Sleeps until each step's wall time; records lateness (s) per step.

    Step 0 is not paced: it runs as soon as START arrives, in the margin before the
    common start instant t0, so that every process has sent its step-0 samples (each
    link's first value) before the paced steps begin; step k >= 1 is due at
    t0 + k h. Before it sleeps it runs `idle_work(until_ns)` (set by the step loop: the
    trace writing of a deferred `cosim.trace.StepRecorder`) up to `_IDLE_MARGIN_NS`
    before the step's wall time, so that work fills the step's slack instead of the
    step. `work` is the step's own work, without that. A SCHED_FIFO loop (`fifo_priority`)
    that has run `_FIFO_MAX_BUSY_NS` without sleeping is behind: it runs with normal
    scheduling until it sleeps again, then at `fifo_priority` again. `start_wait_s` is
    what step 1's call waited of the margin before t0 (set-up, not a step's pacing).
    """

    idle_work = None

    def __init__(self, *, t0_wall_ns: int, h_ns: int, n_steps: int, net: Network | None,
                 scheduling: str = "normal", fifo_priority: int = 0) -> None:
        _reduce_timer_slack()
        settle_heap()       # cheap here: the process did it before READY (`settle_heap`)
        self.t0 = time.monotonic_ns() + (t0_wall_ns - time.time_ns())
        self.h_ns = h_ns
        self.lateness = np.zeros(n_steps + 1)
        self.work = np.zeros(n_steps + 1)     # s the previous step's work took
        self._done = None
        self.net = net
        self.scheduling = scheduling     # the step loop's: "normal", "SCHED_FIFO <priority>" or refused
        self._fifo_priority = fifo_priority     # the step loop's SCHED_FIFO priority (0: normal scheduling)
        self._behind = False     # a FIFO loop that stopped sleeping: normal scheduling until it sleeps
        self._slept = 0          # time.monotonic_ns() after the loop's last sleep
        self._step0_ns = 0       # time.monotonic_ns() at step 0's call

    def __call__(self, k: int) -> None:
        now = time.monotonic_ns()
        if k == 0:               # before the paced start: nothing to wait for, nobody is late
            self._done = self._slept = self._step0_ns = now
            if self.net is not None:
                self.net.check(k)
            return
        target = self.t0 + k * self.h_ns
        self.work[k] = (now - self._done) * 1e-9
        if self.idle_work is not None and now < target - _IDLE_MARGIN_NS:
            self.idle_work(target - _IDLE_MARGIN_NS)
            now = time.monotonic_ns()
        if now < target:
            if self._behind:     # caught up: back before the helpers
                self._behind = not _set_own_policy(os.SCHED_FIFO, self._fifo_priority)
            time.sleep((target - now) * 1e-9)
            now = self._slept = time.monotonic_ns()
        elif self._fifo_priority and not self._behind and now - self._slept > _FIFO_MAX_BUSY_NS:
            self._behind = _set_own_policy(os.SCHED_OTHER, 0)
        self.lateness[k] = (now - target) * 1e-9
        self._done = now
        if self.net is not None:
            self.net.check(k)

    def start_wait_s(self, steps: int) -> float:
        """s that step 1's call waited before t0, once `steps` >= 1 steps ran (step 1 was
        called at step 0's call plus step 0's work, `work[1]`)."""
        if steps < 1:
            return 0.0
        return max(self.t0 - self._step0_ns - self.work[1] * 1e9, 0.0) * 1e-9

    def summary(self, steps: int) -> dict[str, str]:
        """Lateness percentiles and deadline misses over the paced steps 1..`steps`."""
        lat = self.lateness[1:steps + 1]
        if lat.size == 0:
            lat = np.zeros(1)
        h = self.h_ns * 1e-9
        return {"lateness_p50_s": f"{np.percentile(lat, 50):.3e}", "lateness_p99_s": f"{np.percentile(lat, 99):.3e}",
                "lateness_max_s": f"{lat.max():.3e}", "deadline_misses": str(int((lat >= h).sum())),
                "paced_steps": str(steps), "scheduling": self.scheduling}


def _write_realtime_channels(writer: TraceWriter, node: str, pacer: Pacer, net: Network, steps: int,
                             h_ns: int) -> None:
    cid, layout = writer.add_channel(f"/realtime/{node}", ["lateness", "miss", "work"], [1, 1, 1],
                                     ["s", "", "s"])
    h = h_ns * 1e-9
    for k in range(steps + 1):
        lat = float(pacer.lateness[k])
        writer.write(cid, k * h_ns, layout.pack((lat, 1.0 if lat >= h else 0.0, float(pacer.work[k]))), 0)
    for inc in net.incoming:
        # both wall times on the orchestrator's clock: each host's offset measured at READY removed
        write_transport_channel(writer, inc.name, inc.latencies, h_ns=h_ns,
                                sent_offset_ns=net.clock_offsets_ns.get(inc.source_node, 0),
                                received_offset_ns=net.clock_offsets_ns.get(node, 0))


# ---------------------------------------------------------------------------
# one process's part


@dataclass
class PartResult:
    result: RunResult | None
    trace: Path | None      # its part of the trace (`cosim.trace_merge`)
    error: CosimError | None
    realtime: dict[str, str]
    steps: int      # steps completed (also when the part failed)


def _located(exc: CosimError) -> str:
    """An error's where and what, without its fix (sent to the orchestrator apart)."""
    return f"{exc.where}: {exc.what}" if exc.where else exc.what


def _id_base(node_of: dict[str, str], node: str) -> int:
    """Where the schema and channel ids of ``node``'s part start (`cosim.trace_merge.ID_SPAN` apart)."""
    nodes = sorted(set(node_of.values()))
    if len(nodes) * ID_SPAN > 0xFFFF:
        raise CosimError(f"{len(nodes)} processes: a distributed run has {0xFFFF // ID_SPAN} at most",
                         fix="put more instances in each station")
    return nodes.index(node) * ID_SPAN


def _run_part(scenario: Scenario, system: System, wiring: Wiring, part: Part, net: Network, *, t0_wall_ns: int,
              trace_file: Path | None, id_base: int = 0, progress=None) -> PartResult:
    """Run this process's part of the loop, writing its part of the trace to `trace_file` as it goes.

    Never raises a CosimError (it is returned). The error's fix names no part file
    (merged into the run's trace, then removed).
    """
    # realtime: the step loop before its helper threads from START to the last step (SCHED_FIFO
    # where the kernel allows it and $COSIM_RT_PRIORITY is not 0, else the helpers SCHED_BATCH:
    # `realtime_scheduling`)
    fifo = contextlib.ExitStack()
    priority = realtime_priority() if net.realtime else 0
    fifo_on = (fifo.enter_context(realtime_scheduling(priority, warn_refusal=realtime_priority_asked()))
               if net.realtime else False)
    state = writer = None
    result, error = None, None
    try:
        state = make_run_state(scenario, system, wiring, part=part, links=net.links)
        pacer = (Pacer(t0_wall_ns=t0_wall_ns, h_ns=scenario.run.h_ns, n_steps=scenario.run.n_steps, net=net,
                       scheduling=f"SCHED_FIFO {priority}" if fifo_on else
                       f"normal (SCHED_FIFO {priority} refused)" if priority else "normal",
                       fifo_priority=priority if fifo_on else 0)
                 if net.realtime else None)
        pace = pacer if pacer is not None else net.check
        writer = (TraceWriter(trace_file, metadata={**trace_metadata(scenario), "process": part.node,
                                                    "run_id": net.run_id}, id_base=id_base)
                  if trace_file else None)
        try:
            with fifo:
                result = run_loop(scenario, wiring, state, writer=writer, progress=progress, part=part, pace=pace)
        except KeyboardInterrupt:   # run_loop has marked this part's trace interrupted
            error = Interrupted(f"interrupted by {stops.stopped_by()}",
                                where=f"node {part.node!r} at t = {state.k * scenario.h:.6g} s")
        except CosimError as exc:
            error = exc
            result = getattr(exc, "result", None)
            if writer is not None:
                writer.set_status("diverged" if isinstance(exc, Diverged) else "incomplete",
                                  message=_located(exc))
        net.flush()
        rt = pacer.summary(state.k) if pacer is not None else {}
        prof = profile_active()
        if pacer is not None and prof is not None:    # the margin before t0 is set-up
            prof.move_to_startup("pace", "realtime: wait for the common start t0", pacer.start_wait_s(state.k))
        if writer is not None and pacer is not None:
            _write_realtime_channels(writer, part.node, pacer, net, state.k, scenario.run.h_ns)
    finally:
        fifo.close()
        if writer is not None:
            writer.close()
        for inst in state.plants if state is not None else ():
            inst.close()
    if error is not None and trace_file is not None and str(trace_file) in error.fix:
        error.fix = "; ".join(f for f in error.fix.split("; ") if str(trace_file) not in f)
    return PartResult(result, trace_file, error, rt, result.steps if result is not None else state.k)


# ---------------------------------------------------------------------------
# the node process (cosim node)


def run_node(scenario: Scenario, *, node: str, run_id: str, connect: Sequence[str] = (),
             listen: Sequence[str] = (), record: bool = True, profile: bool = False,
             part_dir: str | os.PathLike | None = None, report: Callable[[str], None] | None = None) -> int:
    """Run one station (or separate controller) of a distributed run; return an exit status.

    ``report(text)`` receives what the node does, one line per phase, as it does it
    (connected to whom, listening where, waiting for what, running, finished, its part
    of the trace handed over); `cosim node` prints it. An orchestrator that does not
    answer at ``connect`` yet is waited for until ``run.startup_timeout``. The node
    writes its part of the trace to ``part_dir`` (default: the parts folder of the
    scenario's ``record.path``, `cosim.trace_merge.parts_dir`) as it goes; an
    orchestrator on another host fetches it, and the node removes its copy then. A
    failure of the run raises its `CosimError` once the orchestrator has its part.
    With `profile`, the node's wall time per phase goes back to the orchestrator in
    its result (`cosim run --profile` prints it).
    """
    from . import transport as T

    say = report or log.info
    prof = Profile() if profile else None
    if prof is not None:
        prof.add_startup("python start-up and imports", process_age_s())
        activate(prof)
    sys.setswitchinterval(_SWITCH_INTERVAL_S)
    if scenario.run.mode == "realtime":
        realtime_priority()     # a malformed $COSIM_RT_PRIORITY is refused before anything starts
    node_of = assign_nodes(scenario)
    nodes = sorted(set(node_of.values()))
    if node not in nodes or node == ORCHESTRATOR:
        raise CosimError(f"the scenario has no station or separate controller {node!r}",
                         where=f"{scenario.file}: stations",
                         fix=f"use one of {', '.join(n for n in nodes if n != ORCHESTRATOR) or 'none'}")
    system = resolve_system(scenario)
    wiring = build_wiring(scenario, system, node_of=node_of)
    deadline = time.monotonic() + scenario.run.startup_timeout_s
    with phase("transport: open the session"):
        session = _open_node_session(listen, connect, deadline=deadline, say=say, run_id=run_id,
                                     startup_timeout_s=scenario.run.startup_timeout_s, node=node)
    control = T.declare_sample_publisher(session, T.control_key(run_id, node))
    mine: Path | None = None
    made: list[Path] = []       # the folders this node created for its part
    started = threading.Event()
    start_msg: list = []
    stop_heard: list[str] = []      # the orchestrator's STOP texts (why the run stopped)
    orchestrator_lost = threading.Event()
    try:
        endpoints = T.listening_endpoints(session)
        say(f"connected to {', '.join(connect) or 'nobody (no --connect)'}; listening on "
            f"{', '.join(endpoints)} for the other processes of run {run_id!r}")
        net = Network(session, run_id=run_id, node=node, scenario=scenario, wiring=wiring, node_of=node_of,
                      timeout_s=scenario.run.timeout_s)

        def on_control(msg) -> None:
            if msg.node != ORCHESTRATOR:
                return
            if msg.kind == T.ControlKind.START:
                start_msg.append(msg)
                started.set()
            elif msg.kind in (T.ControlKind.STOP, T.ControlKind.ERROR):
                stop_heard.append(msg.text)
                net.set_fault(f"stopped by the orchestrator: {msg.text}")
                started.set()

        def on_lost(peer: str) -> None:
            if peer == ORCHESTRATOR:
                orchestrator_lost.set()
            if peer != node:
                if net.fault is None:
                    net.lost_peer = peer    # the orchestrator names it with its time and part
                net.set_fault(f"node {peer!r} vanished (its liveliness token is gone)")
                started.set()

        ctl_sub = T.subscribe_control(session, run_id, on_control=on_control, senders={ORCHESTRATOR, *nodes},
                                      on_refused=net.refused)
        watcher = T.AliveWatcher(session, run=run_id, on_lost=on_lost)
        token = T.declare_alive(session, run=run_id, node=node)
        scenario_queryable = session.declare_queryable(       # what the orchestrator compares, on a mismatch
            T.sample_key(run_id, node, "scenario"), lambda query: query.reply(query.key_expr, scenario.effective))
        # this node's part of the trace: served from now on, so that an orchestrator on another host
        # fetches it as it grows (`_PartFetcher`); the marker tells one on this host that it is in place
        folder = Path(part_dir) if part_dir else parts_dir(scenario.record.path)
        mine = part_path(folder, node) if record else None
        handed = _PartServer(mine)
        trace_queryable = session.declare_queryable(T.sample_key(run_id, node, "trace"), handed.serve)
        if mine is not None:
            made = [d for d in (folder, *folder.parents) if not d.exists()]    # removed again if left empty
            marker = _mark_part_folder(folder, node, run_id)
        else:
            marker = None
        where = {"path": str(mine.resolve()), "host": socket.gethostname()} if mine is not None else None
        with phase("transport: READY until START"), _removed(marker):
            if not watcher.wait_alive([ORCHESTRATOR], timeout_s=1.0):
                say(f"waiting for the orchestrator of run {run_id!r} (cosim run ... --run {run_id})")
                if not watcher.wait_alive([ORCHESTRATOR], timeout_s=max(deadline - time.monotonic(), 0.0)):
                    raise PeerError(f"no orchestrator of run {run_id!r} appeared within "
                                    f"{scenario.run.startup_timeout_s:g} s", where=f"node {node!r}",
                                    fix="start `cosim run ... --remote " + node + "` first and pass its run id "
                                        "with --run and its endpoint with --connect")
            clock = T.measure_clock_offset(session, run=run_id)
            if clock is not None:
                say(f"clock: {clock[0] / 1e6:+.3f} ms against the orchestrator's (round trip "
                    f"{clock[1] / 1e6:.3f} ms)")
            peers = _peers_of(node, wiring, node_of)
            if scenario.run.mode == "realtime":
                settle_heap()     # not in the margin between START and the paced start
            say(f"ready; waiting for START (samples to and from {', '.join(sorted(peers)) or 'nobody'})")
            _announce_ready(node, control, started, watcher, peers, endpoints, clock, deadline, say,
                            ready=dict(scenario=scenario_digest(scenario), listen=list(endpoints),
                                       zid=str(session.zid()), **({"part": where} if where else {})),
                            run_id=run_id, startup_timeout_s=scenario.run.startup_timeout_s)
        if not start_msg:      # stopped (or the orchestrator vanished) before the start
            raise net.fault_exc(_why_stopped_before_start(net, stop_heard, orchestrator_lost),
                                where=f"node {node!r}", fix=net.fault_fix or "see the orchestrator's message")
        start = _json_dict(start_msg[0].text)
        net.clock_offsets_ns = start.get("clock_offsets_ns", {})
        # the common start instant is on the orchestrator's clock; this host's is offset from it
        t0 = int(start.get("t0_ns", 0)) + int(net.clock_offsets_ns.get(node, 0)) or time.time_ns()
        say(f"running {scenario.run.n_steps} steps ({scenario.run.mode})"
            + (", writing its part of the trace as it goes" if mine else ""))
        t_run = time.perf_counter()
        res = _run_part(scenario, system, wiring, part_of(scenario, node_of, node), net, t0_wall_ns=t0,
                        trace_file=mine, id_base=_id_base(node_of, node))
        say(f"finished: {res.steps} steps in {time.perf_counter() - t_run:.3f} s"
            + (f", stopped by: {_located(res.error)}" if res.error else ""))
        handed.closed = True    # its writer has closed it: a fetch that reaches its end has it whole
        summary = {"status": res.result.status if res.result and not res.error else
                   ("diverged" if isinstance(res.error, Diverged) else
                    "interrupted" if isinstance(res.error, Interrupted) else "incomplete"),
                   "message": _located(res.error) if res.error else "",
                   "fix": res.error.fix if res.error else "",
                   "steps": res.steps, **res.realtime}
        if isinstance(res.error, Interrupted):
            summary["signal"] = stops.stop_signal()
        if res.error is not None and net.lost_peer:
            summary["vanished"] = net.lost_peer
        if prof is not None:
            summary["profile"] = prof.as_dict()
        kind = T.ControlKind.ERROR if res.error else T.ControlKind.STEP_DONE
        control.put(T.encode_control(T.ControlMsg(run_id, kind, node, k=summary["steps"],
                                                  text=json.dumps(summary))))
        # stay until the orchestrator has this part of the trace (fetched, or found in its own
        # parts folder): a reply is acknowledged by the query's end, unlike a put
        if mine is not None:
            until = time.monotonic() + scenario.run.startup_timeout_s
            while not handed.done.wait(0.1) and not orchestrator_lost.is_set() and time.monotonic() < until:
                pass
            if handed.done.is_set():
                say(f"sent its part of the trace ({handed.sent} bytes) to the orchestrator; this host's copy removed"
                    if handed.sent else f"its part of the trace ({mine.stat().st_size} bytes) is in the "
                                        "orchestrator's parts folder")
                if handed.sent:
                    mine.unlink(missing_ok=True)
                    _remove_empty(made)
            else:
                fetched = handed.sent > 0 or not folder.name.endswith(".parts")    # not in its folder
                say("the orchestrator never took this node's part of the trace "
                    + ("(it vanished)" if orchestrator_lost.is_set() else
                       f"(within {scenario.run.startup_timeout_s:g} s)")
                    + (f": it stays in {mine} (the orchestrator holds it as far as it fetched it, "
                       f"{handed.sent} bytes; `cosim trace info {mine}` shows how far this copy goes)" if fetched else
                       f": it stays in {mine}; `cosim trace recover {_trace_of(folder)}` assembles the run's "
                       "trace from its parts folder"))
        time.sleep(0.1)
        del token, watcher, ctl_sub, trace_queryable, scenario_queryable
        if res.error is not None:
            raise res.error
        return 0
    finally:
        session.close()
        if mine is not None and not mine.exists():      # stopped before its part began: no empty folder left
            _remove_empty(made)


#: A part of the trace goes to an orchestrator on another host in replies of this many bytes at most.
_PART_SLICE = 1 << 20


#: How long a node that saw a peer vanish before START waits for the orchestrator's STOP, s
_STOP_REASON_WAIT_S = 1.0


def _why_stopped_before_start(net: Network, stop_heard: list[str], orchestrator_lost: threading.Event) -> str:
    """What stopped a node before START: the orchestrator's STOP text when there is one.

    A peer node seen to vanish first was most likely stopped by the orchestrator (it stops its
    own nodes when a remote one loaded another scenario, say), and the STOP that says why
    comes by another path than the peer's liveliness token: it may arrive after it. So the node
    waits for it up to `_STOP_REASON_WAIT_S` (the orchestrator waits up to 2 s for its nodes
    to go), or until the orchestrator vanishes too, and then prefers the orchestrator's reason.
    """
    if net.lost_peer not in (None, ORCHESTRATOR):    # `set_fault` notifies after either
        with net.cond:
            net.cond.wait_for(lambda: stop_heard or orchestrator_lost.is_set(), timeout=_STOP_REASON_WAIT_S)
    if stop_heard:
        return f"stopped by the orchestrator: {stop_heard[0]}"
    return net.fault or "stopped before the start"


class _PartServer:
    """A node's part of the trace, handed to its orchestrator by a Zenoh queryable, as it grows.

    A query ``?offset=N`` gets the part's bytes from N on as they are on disk now,
    `_PART_SLICE` at most, with the attachment ``{"offset": N, "size": <bytes on disk>,
    "closed": <its writer has closed it>}`` (`_PartFetcher` checks each); ``?in_place=1``
    says the orchestrator found the file itself (the same host and folder). `done` is set
    once it has the part either way: an in-place query, or a fetch that reached the end
    of the closed part. Runs in Zenoh's threads: one read of 1 MiB at most, never waited
    for by the step loop.
    """

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self.done = threading.Event()
        self.closed = path is None      # set by the node once its writer is closed
        self.sent = 0

    def serve(self, query) -> None:
        params = query.parameters
        if params.get("in_place"):
            query.reply(query.key_expr, b"")
            self.done.set()
            return
        try:
            offset = max(int(params.get("offset") or 0), 0)
        except ValueError:
            offset = 0
        closed = self.closed    # read first: a part closed after this read is not called closed
        data, size = b"", 0
        if self.path is not None:
            try:
                with open(self.path, "rb") as f:
                    size = os.fstat(f.fileno()).st_size
                    f.seek(offset)
                    data = f.read(min(_PART_SLICE, max(size - offset, 0)))
            except FileNotFoundError:     # its writer has not opened it yet
                pass
        query.reply(query.key_expr, data,
                    attachment=json.dumps({"offset": offset, "size": size, "closed": closed}).encode())
        self.sent = max(self.sent, offset + len(data))
        if closed and offset + len(data) >= size:
            self.done.set()


def _mark_part_folder(folder: Path, node: str, run_id: str) -> Path:
    """Create ``folder`` and this node's marker in it (`_marker`); return the marker.

    A part of an earlier run in the folder (a node killed there keeps its copy) is
    refused, not overwritten: it may hold more than that run's trace merged.
    """
    marker, mine = _marker(folder, node, run_id), part_path(folder, node)
    if mine.exists():
        raise CosimError(f"{mine} is this node's part of an earlier run's trace (its node was killed or lost: "
                         "its orchestrator merged it up to its last fetch, this copy may hold a few seconds more)",
                         where=f"node {node!r}",
                         fix=f"move it away or delete it (`cosim trace info {mine}` shows how far it goes), "
                             "or give another --part-dir")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        marker.touch()
    except OSError as exc:
        raise CosimError(f"cannot write this node's part of the trace in {folder}: {exc.strerror}",
                         where=f"node {node!r}", fix="give cosim node a --part-dir it can write") from None
    return marker


def _marker(folder: Path, node: str, run_id: str) -> Path:
    """The file by which a node tells an orchestrator that its part folder is the orchestrator's own.

    A node creates it before READY and removes it at START; the orchestrator looks for it
    in its own parts folder: found, the node writes its part in place; not found, the
    node's folder is another (another host's) and the part is fetched as the run goes.
    Neither a path nor a host name can say that (the same path on two hosts, one file
    system shared under two paths or host names).
    """
    return Path(folder) / f".{part_path(folder, node).name}.{run_id}.ready"


def _remove_empty(folders: Sequence[Path]) -> None:
    """Remove each of ``folders`` (deepest first) that is empty; one that is not (the orchestrator's) stays."""
    for d in folders:
        with contextlib.suppress(OSError):
            d.rmdir()


@contextlib.contextmanager
def _removed(path: Path | None):
    """Remove ``path`` (if any) when the block ends, however it ends."""
    try:
        yield
    finally:
        if path is not None:
            path.unlink(missing_ok=True)


def _trace_of(folder: Path) -> Path:
    """The trace a parts folder is of (``x.mcap.parts`` -> ``x.mcap``)."""
    return folder.with_name(folder.name.removesuffix(".parts"))


def _open_node_session(listen: Sequence[str], connect: Sequence[str], *, deadline: float,
                       say: Callable[[str], None], run_id: str, startup_timeout_s: float, node: str):
    """A node's Zenoh session, retried until `deadline` while nobody answers at ``connect`` yet.

    A node may be started before its orchestrator (another host, a script): it says
    what it waits for once, and tries again every few seconds, instead of failing at
    the first attempt's timeout.
    """
    from . import transport as T

    told = False
    while True:
        left = deadline - time.monotonic()
        patience = T.DEFAULT_CONNECT_TIMEOUT_S if told else 1.0   # a first answer comes within 1 s, or it is waited for
        try:
            return T.open_session(listen=listen, connect=connect, lease_ms=T.DEFAULT_LEASE_MS,
                                  connect_timeout_s=max(min(left, patience), 0.5),
                                  **session_credentials(create=False))
        except PeerError as exc:
            if "Unable to connect" not in exc.what:
                raise
            if time.monotonic() >= deadline and told:
                raise PeerError(f"nobody answered at {', '.join(connect)} within {startup_timeout_s:g} s "
                                f"(run.startup_timeout)", where=f"node {node!r}",
                                fix=f"start `cosim run ... --remote {node}` first and give this node the endpoint "
                                    f"it prints (--connect) and its secret file (--secret-file: a peer refuses "
                                    f"a session without the run's secret), or raise run.startup_timeout") from None
        if not told:
            say(f"waiting for the orchestrator of run {run_id!r} at {', '.join(connect)}: nobody answers there "
                f"yet; trying again until run.startup_timeout ({startup_timeout_s:g} s)")
            told = True
        time.sleep(min(0.5, max(deadline - time.monotonic(), 0.0)))


def _peers_of(node: str, wiring: Wiring, node_of: dict[str, str]) -> set[str]:
    """The other processes ``node`` exchanges samples with (each must reach it or be reached)."""
    peers = set()
    for lw in wiring.links:
        src, dst = node_of[lw.source], node_of[lw.consumer]
        if node in (src, dst) and src != dst:
            peers.add(dst if src == node else src)
    return peers


#: How long a node waits for a peer's connection before it says so (s); the
#: orchestrator gives up after `_REACH_TIMEOUT_S` with both nodes' addresses (5 s was
#: too short for two nodes on loopback on a loaded machine: Zenoh's gossip took longer).
_REACH_WARN_S = 2.0
_REACH_TIMEOUT_S = 15.0


def _announce_ready(node: str, control, started: threading.Event, watcher, peers: set[str],
                    endpoints: Sequence[str], clock, deadline: float, say: Callable[[str], None], *,
                    ready: dict, run_id: str, startup_timeout_s: float) -> None:
    """Send READY every 0.1 s until START (or a STOP), with the peers not reached yet.

    A peer is reached when its liveliness token is seen: Zenoh peers do not route
    for one another, so a token arrives only over a direct connection, the one the
    samples take.
    """
    from . import transport as T

    if clock is not None:
        ready.update(clock_offset_ns=clock[0], clock_rtt_ns=clock[1])
    t_ready, told, reached = time.monotonic(), set(), set()
    while True:
        alive = watcher.alive
        missing = sorted(peers - alive)
        if new := sorted((peers & alive) - reached):
            say(f"connected to node(s) {', '.join(map(repr, new))} (directly: their samples come this way)")
            reached.update(new)
        control.put(T.encode_control(T.ControlMsg(run_id, T.ControlKind.READY, node,
                                                  text=json.dumps({**ready, "missing": missing}))))
        if started.wait(0.1):
            return
        late = set(missing) - told
        if late and time.monotonic() - t_ready > _REACH_WARN_S:
            say(f"waiting for node(s) {', '.join(sorted(late))} to connect: this node listens on "
                f"{', '.join(endpoints)}, which their host must reach (a 127.x address only from this host; "
                f"give cosim node --listen tcp/<an address of this host they reach>:0)")
            told |= late
        if time.monotonic() > deadline:
            raise PeerError(f"the orchestrator of run {run_id!r} did not start this node within "
                            f"{startup_timeout_s:g} s", where=f"node {node!r}",
                            fix="start `cosim run` first and pass its endpoint with --connect")


def _json_dict(text: str) -> dict:
    """A READY or START message's JSON object ({} if it is not one).

    READY: ``scenario`` (`scenario_digest`), ``listen``, ``missing`` (peers not
    reached), ``clock_offset_ns``, ``clock_rtt_ns``, ``zid`` (the node's Zenoh session,
    the only one whose replies with its part are taken) and ``part`` (``path`` and
    ``host`` of its part of the trace, if it records one). START: ``t0_ns`` (0 in
    lockstep) and ``clock_offsets_ns`` per node.
    """
    try:
        info = json.loads(text or "{}")
    except ValueError:
        return {}
    return info if isinstance(info, dict) else {}


def scenario_digest(scenario: Scenario) -> str:
    """SHA-256 of the effective scenario (the document after its ``--set`` overrides) and cosim's version.

    Every process of a run compares it at READY: a node that loaded another file, or
    was given other overrides, would build other wiring or stop at another time.
    """
    from . import __version__

    return hashlib.sha256(f"cosim {__version__}\n{scenario.effective}".encode()).hexdigest()


def differing_fields(mine: str, theirs: str) -> list[str]:
    """The paths at which two effective scenarios (YAML texts) differ, with both values.

    Examples
    --------
    >>> differing_fields("run: {stop_time: 5}", "run: {stop_time: 3}")
    ['run.stop_time: 5 here, 3 there']
    """
    import yaml

    from .scenario import format_path

    def flat(value, path=()):
        if isinstance(value, dict):
            for key, v in value.items():
                yield from flat(v, (*path, key))
        elif isinstance(value, list):
            for i, v in enumerate(value):
                yield from flat(v, (*path, i))
        else:
            yield format_path(path), value

    a, b = dict(flat(yaml.safe_load(mine))), dict(flat(yaml.safe_load(theirs)))
    missing = "(not set)"
    return [f"{p}: {a.get(p, missing)} here, {b.get(p, missing)} there"
            for p in sorted(set(a) | set(b), key=str) if a.get(p, missing) != b.get(p, missing)]


# ---------------------------------------------------------------------------
# the orchestrator process (cosim run, distributed modes)


def run_distributed(scenario: Scenario, *, out: str | None = None, record: bool = True,
                    progress=None, connect: Sequence[str] = (), listen: Sequence[str] = (),
                    remote: Sequence[str] = (), run_id: str | None = None,
                    announce: Callable[[str], None] | None = None, profile: bool = False) -> RunResult:
    """Run a scenario with its stations and separate controllers as processes over Zenoh.

    ``announce(text)`` receives, for each ``remote`` station, the command that starts
    it on its host, and the warnings of the start (a node's clock off by more than
    `CLOCK_WARN_NS` in realtime); the CLI prints them; without it they are logged.
    Every node's READY is checked before START: the same effective scenario
    (`scenario_digest`; a mismatch names the fields), its peers reached (Zenoh peers
    connect directly), its clock offset (recorded, and in realtime corrected). With
    `profile`, every node measures its phases and the result's ``profiles`` maps node
    to `cosim.profile.Profile.as_dict` (this process's own goes to the active profile).
    A realtime run whose processes kept their step deadlines less well than
    ``run.max_miss_share`` ends with status ``late`` (`cosim.errors.STATUSES`).
    """
    from . import transport as T

    sys.setswitchinterval(_SWITCH_INTERVAL_S)
    if scenario.run.mode == "realtime":
        realtime_priority()     # a malformed $COSIM_RT_PRIORITY is refused before any node starts
    node_of = assign_nodes(scenario)
    others = sorted(set(node_of.values()) - {ORCHESTRATOR})
    if not others:
        raise CosimError(f"run.mode {scenario.run.mode} needs stations or separate controllers",
                         where=f"{scenario.file}: run.mode",
                         fix="add stations: {name: [instances]} or process: separate, or use run.mode: inline")
    bad = sorted(set(remote) - set(others))
    if bad:
        raise CosimError(f"--remote {', '.join(bad)}: no such station", fix=f"stations: {', '.join(others)}")
    if not Path(scenario.file).is_file():
        raise CosimError("a distributed run needs its scenario as a file (every process loads it)",
                         where=str(scenario.file), fix="save the scenario to a .yaml file and run that")
    system = resolve_system(scenario)
    wiring = build_wiring(scenario, system, node_of=node_of)
    run_id = run_id or new_run_id(scenario)
    trace_path = out or scenario.record.path
    folder = parts_dir(trace_path)
    if record:
        _check_no_parts_left(folder, trace_path)
    credentials = session_credentials(create=True)    # this run's secret: the nodes get it in their environment
    remote_args = remote_node_args(remote=remote) if remote else []
    with phase("transport: open the session"):
        session = T.open_session(listen=listen, connect=connect, lease_ms=T.DEFAULT_LEASE_MS, **credentials)
    procs: dict[str, subprocess.Popen] = {}
    t_setup = time.perf_counter()
    try:
        endpoints = T.listening_endpoints(session)
        net = Network(session, run_id=run_id, node=ORCHESTRATOR, scenario=scenario, wiring=wiring,
                      node_of=node_of, timeout_s=scenario.run.timeout_s)
        ready: dict[str, dict] = {}      # node -> its latest READY (scenario digest, endpoints, peers missing)
        ready_since: dict[str, float] = {}
        done: dict[str, dict] = {}
        parts: dict[str, Path] = {}
        fetchers: dict[str, _PartFetcher] = {}  # node -> the fetch of its part from another host, as it grows

        def on_control(msg) -> None:
            with net.cond:
                if msg.kind == T.ControlKind.READY:
                    ready[msg.node] = _json_dict(msg.text)
                    ready_since.setdefault(msg.node, time.monotonic())
                elif msg.kind in (T.ControlKind.STEP_DONE, T.ControlKind.ERROR):
                    done[msg.node] = json.loads(msg.text or "{}")
                    if msg.kind == T.ControlKind.ERROR:
                        exc = {"diverged": Diverged, "interrupted": Interrupted}.get(done[msg.node].get("status"),
                                                                                     PeerError)
                        # a node stopped by a signal before anything else stopped the run: the run exits 128 +
                        # its number (one stopped after, by `_stop`'s SIGTERM say, does not change the exit)
                        if exc is Interrupted and net.fault is None:
                            stops.note(done[msg.node].get("signal"))
                        lost = done[msg.node].get("vanished")
                        if lost in others and lost not in done:     # a peer's death, seen first by this node
                            lost_node(lost, f" (seen first by {msg.node!r})")
                        net.set_fault(f"node {msg.node!r}: {done[msg.node].get('message', 'failed')}", exc,
                                      fix=done[msg.node].get("fix", ""))
                net.cond.notify_all()

        def lost_node(node: str, seen: str = "") -> None:
            """The fault of a node whose token went; `net.lost_peer` says whose, if it is the run's fault."""
            why = _vanished(node, net, part_path(folder, node) if record else None, fetchers.get(node)) + seen
            with net.cond:
                if net.fault is None:
                    net.lost_peer = node
                net.set_fault(why)

        def on_lost(node: str) -> None:
            if node in others and node not in done:
                lost_node(node)

        # kept referenced until the run ends: Zenoh undeclares a collected subscriber or token
        subs = [T.subscribe_control(session, run_id, on_control=on_control, senders={ORCHESTRATOR, *node_of.values()},
                                    on_refused=net.refused)]
        watcher = T.AliveWatcher(session, run=run_id, on_lost=on_lost)
        token = T.declare_alive(session, run=run_id, node=ORCHESTRATOR)
        clock = T.declare_clock(session, run=run_id)
        control = T.declare_sample_publisher(session, T.control_key(run_id, ORCHESTRATOR))
        # the endpoint printed for another host: not a loopback one if there is another
        reachable = sorted(endpoints, key=lambda e: "/127." in e or "/[::1]" in e)[:1]
        for node in others:
            if node in remote:   # started by hand on its host: one endpoint to reach us
                # the node's own default is the parts folder of the scenario's record.path there
                shown = "" if folder.resolve() == parts_dir(scenario.record.path).resolve() else _shown_path(folder)
                cmd = ["cosim", *_node_args(scenario, node, run_id, reachable, record=record, profile=profile,
                                            part_dir=shown), *remote_args]
                (announce or log.warning)(f"waiting for node {node!r}: start it with\n  {shlex.join(cmd)}")
                continue
            cmd = [sys.executable, "-m", "cosim.cli", *_node_args(scenario, node, run_id, endpoints, record=record,
                                                                  profile=profile, part_dir=str(folder.resolve()))]
            err = tempfile.TemporaryFile(mode="w+")
            procs[node] = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
                                           text=True, env=child_environment(credentials))
            procs[node].err_file = err

        def all_ready() -> bool:
            dead = [n for n, p in procs.items() if p.poll() is not None]
            if dead:
                raise PeerError(f"node {dead[0]!r} exited before it was ready (status {procs[dead[0]].returncode}):"
                                f"\n{_tail(procs[dead[0]])}", where=f"run {run_id}")
            return set(others) <= set(ready)

        deadline = time.monotonic() + scenario.run.startup_timeout_s
        digest, agreed = scenario_digest(scenario), set()
        try:
            with phase("transport: wait for the nodes' READY"):
                while True:
                    with net.cond:
                        if all_ready() and not any(ready[n].get("missing") for n in others):
                            break
                        if time.monotonic() > deadline:
                            missing = sorted(set(others) - set(ready))
                            if not missing:     # every node came, but two have not reached each other
                                _check_reach(ready, ready_since, run_id, deadline=deadline)
                            raise PeerError(f"node(s) {', '.join(missing)} did not appear within "
                                            f"{scenario.run.startup_timeout_s:g} s",
                                            where=f"run {run_id}",
                                            fix="start them with cosim node ... --connect " + reachable[0]
                                                + "; or raise run.startup_timeout")
                        net.cond.wait(0.05)
                        seen = {n: dict(i) for n, i in ready.items()}
                    for node in sorted(set(seen) - agreed):
                        if seen[node].get("scenario") != digest:
                            raise _scenario_mismatch(scenario, session, run_id, node)
                        agreed.add(node)
                    _check_reach(seen, ready_since, run_id, deadline=deadline)
        except CosimError as exc:   # the nodes that are up stop now and say why, not after their timeout
            control.put(T.encode_control(T.ControlMsg(run_id, T.ControlKind.STOP, ORCHESTRATOR,
                                                      text=exc.message())))
            # stay until they have stopped (a put may still be queued when the session closes, and a
            # node that saw this process vanish instead would not know why), 2 s at most
            until = time.monotonic() + 2.0
            for node in sorted(watcher.alive - {ORCHESTRATOR}):
                watcher.wait_lost(node, timeout_s=max(until - time.monotonic(), 0.0))
            raise
        clocks, offsets = _clock_offsets(scenario, {n: ready[n] for n in others}, warn=announce or log.warning)
        net.clock_offsets_ns = offsets
        if record:      # a part not in this host's folder is fetched as the run goes, from START on
            for node in others:
                if not _marker(folder, node, run_id).is_file():
                    fetchers[node] = _PartFetcher(session, run_id, node, part_path(folder, node),
                                                  ready[node], on_refused=net.refused)
                    fetchers[node].start()
        t0 = time.time_ns() + _START_MARGIN_NS if scenario.run.mode == "realtime" else 0
        t_start = time.perf_counter()
        setup_s = t_start - t_setup
        # the run's wall time counts from START, or in realtime from the common start instant t0
        # (step k is due at t0 + k h), so that a realtime run that kept time has a real-time
        # factor of 1; set-up and the margin before t0 are reported apart
        t_wall0 = t_start + (_START_MARGIN_NS * 1e-9 if t0 else 0.0)
        own: PartResult | None = None
        try:    # from START on, a stop signal is a fault: the wait below sends STOP and the parts are merged
            control.put(T.encode_control(T.ControlMsg(run_id, T.ControlKind.START, ORCHESTRATOR,
                                                      text=json.dumps({"t0_ns": t0, "clock_offsets_ns": offsets}))))
            mine = part_of(scenario, node_of, ORCHESTRATOR)
            if mine.plants or mine.controllers:
                own = _run_part(scenario, system, wiring, mine, net, t0_wall_ns=t0 or time.time_ns(),
                                trace_file=part_path(folder, ORCHESTRATOR) if record else None,
                                id_base=_id_base(node_of, ORCHESTRATOR), progress=progress)
                if own.error is not None:
                    net.set_fault(_located(own.error), type(own.error), fix=own.error.fix)
                    control.put(T.encode_control(T.ControlMsg(run_id, T.ControlKind.STOP, ORCHESTRATOR,
                                                              text=own.error.message())))
        except KeyboardInterrupt:
            net.set_fault(f"interrupted by {stops.stopped_by()}", Interrupted)
        # wait for every node's result (and its part of the trace). After a fault (an error, a
        # lost node, a stop signal) STOP goes out at once, and the nodes still alive get
        # _STOP_GRACE_S to stop and report, so their parts up to where they stopped are merged
        # (a node that hangs is caught by its peers' timeouts, one that dies by its token)
        grace_until = None
        stop_sent = False
        with net.cond:
            while not all(n in done for n in others):
                try:    # a stop signal lands anywhere in this loop, mostly in the wait, never in between
                    now = time.monotonic()
                    exited = [n for n, p in procs.items() if p.poll() is not None and n not in done]
                    if net.fault is not None and not stop_sent:
                        control.put(T.encode_control(T.ControlMsg(run_id, T.ControlKind.STOP, ORCHESTRATOR,
                                                                  text=net.fault)))
                        stop_sent = True
                        grace_until = now + _STOP_GRACE_S
                    if exited and net.fault is None and grace_until is None:
                        grace_until = now + 1.0  # its last messages may still be on their way
                    waiting_for = [n for n in others if n not in done and n in watcher.alive and n not in exited]
                    if grace_until is not None and (now > grace_until or not waiting_for):
                        if net.fault is None:
                            net.set_fault(f"node {exited[0]!r} exited (status {procs[exited[0]].returncode}) "
                                          f"without reporting:\n{_tail(procs[exited[0]])}")
                        break
                    net.cond.wait(0.05)
                except KeyboardInterrupt:   # stop the nodes, keep their parts of the trace
                    if net.fault is not None and stop_sent:
                        break               # a second signal: stop waiting
                    net.set_fault(f"interrupted by {stops.stopped_by()}", Interrupted)
        if net.fault is not None and not stop_sent:
            control.put(T.encode_control(T.ControlMsg(run_id, T.ControlKind.STOP, ORCHESTRATOR,
                                                      text=net.fault)))
        if net.lost_peer in procs:     # a node of this host that vanished: how its process ended
            net.fault += _how_it_ended(procs[net.lost_peer])
        wall = max(time.perf_counter() - t_wall0, 0.0)    # 0 for a run stopped before t0
        info_fetched: dict[str, dict[str, str]] = {}     # node -> how its part came from another host
        missing = []     # nodes that finished but whose part of the trace never arrived whole
        if record:
            for node in others:
                dest, fetcher = part_path(folder, node), fetchers.get(node)
                if node in done and node in watcher.alive and _take_part(session, run_id, node, dest, fetcher):
                    parts[node] = dest
                    continue
                if fetcher is not None:
                    fetcher.halt()
                if node in done:
                    missing.append(node)
                if dest.is_file():     # a node that died: its part up to its last closed chunk (fetched)
                    parts[node] = dest
            for node, fetcher in fetchers.items():
                info_fetched[node] = fetcher.figures()
        status, message, exc_type = "complete", "", None
        late = _late_processes(scenario, done, own)
        if late:
            status, message = "late", late
        if net.fault is not None:
            status = {Diverged: "diverged", Interrupted: "interrupted"}.get(net.fault_exc, "incomplete")
            message, exc_type = net.fault, net.fault_exc
        elif missing:
            status, exc_type = "incomplete", PeerError
            kept = [f"{n!r}'s up to t = {end / 1e9:.6g} s is kept" for n in missing
                    if n in parts and (end := part_end_ns(parts[n])) is not None]
            message = (f"the run finished, but {' and '.join(map(repr, missing))} did not send "
                       f"{'its' if len(missing) == 1 else 'their'} part of the trace whole (no answer within 30 s): "
                       + ("; ".join(kept) if kept else "the trace lacks those channels"))
        # the steps every process completed (a node that never reported counts for nothing)
        steps = min(([own.steps] if own else []) + [int(d.get("steps", 0)) for d in done.values()], default=0)
        info = {"message": message, "steps": str(steps), "run_id": run_id, "nodes": json.dumps(others),
                "setup_s": f"{setup_s:.3f}"}
        for node, (offset, rtt) in clocks.items():
            info[f"{node}.clock_offset_s"] = f"{offset * 1e-9:.3e}"
            info[f"{node}.clock_rtt_s"] = f"{rtt * 1e-9:.3e}"
        for node, figures in info_fetched.items():
            info.update({f"{node}.{k}": v for k, v in figures.items()})
        for node, d in done.items():
            for key in REALTIME_STATUS_KEYS:
                if key in d:
                    info[f"{node}.{key}"] = str(d[key])
        if own is not None:
            info.update({f"{ORCHESTRATOR}.{k}": v for k, v in own.realtime.items()})
        if record:
            if own is not None and own.trace is not None and own.trace.is_file():
                parts[ORCHESTRATOR] = own.trace
            merge_parts(parts, out=trace_path, metadata=trace_metadata(scenario), status=status, info=info)
            shutil.rmtree(folder, ignore_errors=True)
        result = RunResult(status, steps, steps * scenario.h, wall, trace_path if record else None, message)
        result.info = info
        result.profiles = {n: d["profile"] for n, d in done.items() if isinstance(d.get("profile"), dict)}
        if exc_type is not None:
            kept = f"the trace is marked {status}: {trace_path}" if record else ""
            fix = "; ".join(f for f in (net.fault_fix or ("see the message" if kept else ""), kept) if f)
            exc = exc_type(message, where=f"run {run_id}", fix=fix)
            exc.result = result
            raise exc
        return result
    finally:
        for fetcher in fetchers.values():
            fetcher.halt()
        _stop(procs)
        session.close()


#: A node's clock further than this from the orchestrator's is warned about in realtime (ns):
#: a whole step at 1 kHz, and more than the transport latency a LAN adds.
CLOCK_WARN_NS = 1_000_000


def _clock_offsets(scenario: Scenario, ready: dict[str, dict], *,
                   warn: Callable[[str], None]) -> tuple[dict[str, tuple[int, int]], dict[str, int]]:
    """The nodes' clocks as their READY measured them, and the offsets the run corrects.

    Returns ``({node: (offset_ns, rtt_ns)}, {node: offset_ns})``: every measurement (for
    the trace), and the offsets beyond half their round trip (one within it is no
    evidence of an offset). In realtime, an offset above `CLOCK_WARN_NS` is warned about.
    """
    clocks = {node: (int(r["clock_offset_ns"]), int(r.get("clock_rtt_ns", 0)))
              for node, r in sorted(ready.items()) if "clock_offset_ns" in r}
    for node, (offset, rtt) in clocks.items():
        if scenario.run.mode == "realtime" and abs(offset) > CLOCK_WARN_NS:
            warn(f"warning: the clock of node {node!r} is {offset / 1e6:+.3g} ms off this host's (round trip "
                 f"{rtt / 1e6:.3g} ms): the start instant and the latency figures are corrected by it, to within "
                 f"half the round trip; synchronise the hosts' clocks (NTP or PTP) to within "
                 f"{CLOCK_WARN_NS / 1e6:g} ms")
    return clocks, {node: offset for node, (offset, rtt) in clocks.items() if abs(offset) > rtt // 2}


def _scenario_mismatch(scenario: Scenario, session, run_id: str, node: str) -> CosimError:
    """The error for a node whose effective scenario is not this one, naming the differing fields."""
    from . import transport as T

    theirs = None
    for reply in session.get(T.sample_key(run_id, node, "scenario"), timeout=5.0):
        if reply.ok is not None:
            theirs = reply.ok.payload.to_bytes().decode()
    fields = differing_fields(scenario.effective, theirs) if theirs is not None else []
    what = (f"node {node!r} loaded another scenario than this process (here: {scenario.file}): "
            + ("; ".join(fields[:10]).replace(" there", f" on {node!r}") + (" ..." if len(fields) > 10 else "")
               if fields else "the same fields, another cosim version"))
    return CosimError(what, where=f"run {run_id}",
                      fix="give cosim node the same scenario and the same --set overrides as cosim run "
                          "(copy the printed command whole), and install the same cosim version on every host")


def _check_reach(ready: dict[str, dict], since: dict[str, float], run_id: str, *, deadline: float) -> None:
    """Raise once two READY nodes have not connected to each other within `_REACH_TIMEOUT_S`, or
    by the start-up's `deadline` (``run.startup_timeout``) if that comes first."""
    now = time.monotonic()
    for node, info in sorted(ready.items()):
        for peer in info.get("missing", []):
            if peer not in ready:
                continue
            waited = now - max(since[node], since[peer])
            if waited > _REACH_TIMEOUT_S or now > deadline:
                where = {n: ", ".join(ready[n].get("listen", [])) or "?" for n in (node, peer)}
                raise PeerError(f"nodes {node!r} and {peer!r} exchange samples but cannot reach each other: "
                                f"{node!r} listens on {where[node]}, {peer!r} on {where[peer]}, and neither "
                                f"connected to the other in the {waited:.1f} s since both were ready",
                                where=f"run {run_id}",
                                fix="Zenoh peers connect directly (nobody routes for them): start each on an "
                                    "address the other's host reaches, e.g. cosim node ... --listen "
                                    "tcp/<an address of its host>:0 (127.x is reachable from its own host only), "
                                    "and let the firewall pass it")


def _late_processes(scenario: Scenario, done: dict[str, dict], own: "PartResult | None") -> str:
    """The message of a `late` realtime run ("" if every process kept its deadlines well enough).

    A process is late when its deadline misses exceed ``run.max_miss_share`` of its own
    paced steps.
    """
    figures = {n: d for n, d in done.items() if "deadline_misses" in d}
    if own is not None and own.realtime:
        figures[ORCHESTRATOR] = own.realtime
    late, refused, normal = [], False, False
    for node, d in sorted(figures.items()):
        misses, paced = int(d["deadline_misses"]), max(int(d.get("paced_steps", 0)), 1)
        if misses / paced > scenario.run.max_miss_share:
            late.append(f"{node!r} missed {misses} of {paced} step deadlines ({percent(misses / paced)})")
            scheduling = d.get("scheduling", "normal")
            refused = refused or "refused" in scheduling
            normal = normal or scheduling == "normal"
    if not late:
        return ""
    hint = ("; the kernel refused SCHED_FIFO, so the step loops ran with normal scheduling: run as root, with "
            "CAP_SYS_NICE or an rtprio limit (docs/distributed.md, \"Realtime\")" if refused else
            f"; {RT_PRIORITY_ENV}=0 ran the step loops with normal scheduling: unset it for SCHED_FIFO "
            "(docs/distributed.md)" if normal else "")
    return ("; ".join(late) + f": more than run.max_miss_share = {scenario.run.max_miss_share:g} "
            "of its steps, so the run did not keep real time" + hint)


def _node_args(scenario: Scenario, node: str, run_id: str, endpoints: Sequence[str], *,
               record: bool, profile: bool = False, part_dir: str = "") -> list[str]:
    """The arguments of the `cosim node` command that runs ``node`` of this run."""
    args = ["node", str(scenario.file), "--station", node, "--run", run_id]
    args += sum((["--connect", e] for e in endpoints), [])
    args += sum((["--set", o] for o in scenario.overrides), [])
    args += ["--part-dir", part_dir] if record and part_dir else []
    return args + ([] if record else ["--no-record"]) + (["--profile"] if profile else [])


def _check_no_parts_left(folder: Path, trace_path: str | os.PathLike) -> None:
    """Refuse to overwrite the parts an earlier run of the same trace left (it was killed)."""
    if folder.is_dir() and any(folder.glob("*.mcap")):
        raise CosimError(f"{folder} holds the parts of an earlier run of this trace that never merged them "
                         "(it was killed, or is still running)", where=str(trace_path),
                         fix=f"assemble them with `cosim trace recover {trace_path}` (or delete the folder), "
                             "then run again; or give another --out")


def _shown_path(folder: Path) -> str:
    """A parts folder as the printed `cosim node` command gives it: relative to here if it is below."""
    try:
        return str(folder.resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(folder.resolve())


def _vanished(node: str, net: Network, part: Path | None, fetcher: "_PartFetcher | None" = None) -> str:
    """The fault of a node whose liveliness token went: with the simulation time, and how much of its part is kept.

    A part fetched from another host (`fetcher`) is halted first, so the part merged is the
    one the message describes; the node's own copy stays on its host, where it was.
    """
    if fetcher is not None:
        fetcher.halt()
    end = part_end_ns(part) if part is not None and part.is_file() else None
    # this process's own step is when the node was lost; one that steps nothing knows only how far the
    # node's part of the trace got, which `kept` says (before, that was given as the time it was lost)
    when = f" at t = {net.k * net.t_ns_of_k / 1e9:.6g} s" if net.k >= 0 else ""
    kept = f"; its part of the trace up to t = {end / 1e9:.6g} s is kept" if end is not None else ""
    if fetcher is not None and end is not None:
        kept += (f" (fetched from host {fetcher.where.get('host', '?')!r} as the run went; the node's own copy "
                 f"there, {fetcher.where.get('path', '?')}, may hold its last seconds)")
    return (f"node {node!r} vanished{when} (its liveliness token is gone: the process died or stopped "
            f"answering){kept}")


def _take_part(session, run_id: str, node: str, dest: Path, fetcher: "_PartFetcher | None") -> bool:
    """Get a finished node's part of the trace into `dest`; False if it has none or it never came whole.

    A node on this host that wrote `dest` itself (no `fetcher`) is told so
    (``?in_place=1``); another's part is fetched to its end, `_PART_SLICE` bytes a reply
    from where the fetch during the run got to, never whole in memory.
    """
    from . import transport as T

    if fetcher is None:
        for _ in session.get(T.sample_key(run_id, node, "trace") + "?in_place=1", timeout=10.0):
            pass
        return dest.is_file()
    return fetcher.finish()


#: How often an orchestrator asks a node on another host for the new bytes of its part (s):
#: with chunks closed every 2 s, what it holds is at most about 2.5 s behind the node's.
_FETCH_PERIOD_S = 0.5


class _PartFetcher:
    """The part of a node on another host, pulled into this host's parts folder as it grows.

    One thread asks every `_FETCH_PERIOD_S` (at once after a full slice) for the bytes past
    what it holds (one query, one reply of `_PART_SLICE` bytes at most: the node's
    `_PartServer` answers it in Zenoh's threads, about 20 µs of reading for a poll's 80 kB,
    and its step loop never waits for it) and appends them to `dest`;
    once the node has finished, `finish` fetches the rest. The file is the part cut
    wherever the last reply ended, which `cosim.trace_merge` reads up to its last whole
    chunk; so when the node vanishes, `halt` stops the fetch and what it holds is merged.

    Every reply is checked before a byte is written (issue 12 item 3): one reply, from
    the session that sent the node's READY (its Zenoh id), on the node's own key; its
    bytes start where the fetch is (contiguous), are no more than the slice, and within a
    part that never shrinks. A reply that fails is a `PeerError` naming the node, given
    to `on_refused` (the run stops with it), and the fetch ends.
    """

    def __init__(self, session, run_id: str, node: str, dest: Path, ready: dict, *,
                 on_refused: Callable[[PeerError], None], period_s: float = _FETCH_PERIOD_S) -> None:
        from . import transport as T

        self.session = session
        self.node = node
        self.dest = dest
        self.key = T.sample_key(run_id, node, "trace")
        self.zid = ready.get("zid") if isinstance(ready.get("zid"), str) else None
        where = ready.get("part") if isinstance(ready.get("part"), dict) else {}
        #: where the node writes its part, as its READY said (named in a message, never opened)
        self.where = {k: where[k] for k in ("host", "path") if isinstance(where.get(k), str)}
        self.on_refused = on_refused
        self.period_s = period_s
        self.got = 0            # bytes written to dest
        self.size = 0           # the part's size as the node last said
        self.replies = 0
        self.during_run: int | None = None     # bytes fetched before `finish` (None: not finished)
        self.closed = False     # the node said its part is closed, and dest has all of it
        self.error: PeerError | None = None
        self._file = None
        self._lock = threading.Lock()
        self._halted = False
        self._behind = False    # the last reply was a full slice: more is there
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, name=f"cosim-fetch-{node}", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _poll(self) -> None:
        """Fetch every `period_s`, and at once after a full slice (a part written faster than 2 MiB/s)."""
        while not self._stop.wait(0 if self._behind else self.period_s) and not self.closed and self.error is None:
            self.fetch(timeout_s=5.0)

    def fetch(self, *, timeout_s: float) -> bool:
        """Ask for the bytes past `got` once and append them; False if nobody answered (or it is halted)."""
        import zenoh

        asked = self.got
        try:
            replies = [r for r in self.session.get(f"{self.key}?offset={asked}", timeout=timeout_s,
                                                   target=zenoh.QueryTarget.ALL,
                                                   consolidation=zenoh.ConsolidationMode.NONE)
                       if r.ok is not None]
        except zenoh.ZError:    # the session closed under the fetch (the run ends)
            return False
        if not replies:
            return False
        with self._lock:
            if self._halted or self.error is not None:
                return False
            try:
                data, size, closed = self._checked(replies, asked)
            except PeerError as exc:
                self.error = exc
            else:
                if data:
                    if self._file is None:
                        self.dest.parent.mkdir(parents=True, exist_ok=True)
                        self._file = open(self.dest, "ab")
                    self._file.write(data)
                    self._file.flush()
                self.size, self.replies = size, self.replies + 1
                self._behind = len(data) == _PART_SLICE
                self.got += len(data)
                self.closed = closed and self.got == size
                return True
        self.on_refused(self.error)
        return False

    def _checked(self, replies: list, asked: int) -> tuple[bytes, int, bool]:
        """The bytes, part size and closed flag of the one valid reply to ``?offset=<asked>``; else PeerError."""
        def refuse(why: str) -> PeerError:
            return PeerError(f"a reply for the part of the trace of node {self.node!r} {why}: refused, nothing "
                             "of it written", where=f"key {self.key}",
                             fix="only the run's own processes may answer on its keys: check who holds the run's "
                                 "secret")

        if len(replies) > 1:
            raise refuse(f"came {len(replies)} times (from {len({str(r.replier_id.zid) for r in replies})} "
                         "sessions): only the node's own session answers there")
        reply = replies[0]
        if self.zid is not None and str(reply.replier_id.zid) != self.zid:
            raise refuse(f"came from session {reply.replier_id.zid}, not from the node's ({self.zid}, its READY's)")
        sample = reply.ok
        if str(sample.key_expr) != self.key:
            raise refuse(f"is on key {sample.key_expr}, not the node's")
        try:
            head = json.loads(sample.attachment.to_bytes()) if sample.attachment is not None else None
        except ValueError:
            head = None
        fields = [head.get(k) for k in ("offset", "size", "closed")] if isinstance(head, dict) else []
        if len(fields) != 3 or not all(type(v) is int and v >= 0 for v in fields[:2]) or type(fields[2]) is not bool:
            raise refuse("has no valid offset, size and closed flag")
        offset, size, closed = fields
        data = sample.payload.to_bytes()
        if offset != asked:
            raise refuse(f"starts at byte {offset}, where {asked} was asked for: its bytes would not be contiguous")
        if len(data) > _PART_SLICE:
            raise refuse(f"holds {len(data)} bytes, more than the {_PART_SLICE} asked for")
        if size < max(self.size, asked + len(data)):
            raise refuse(f"says the part is {size} bytes, where {max(self.size, asked + len(data))} were seen: "
                         "a part only grows")
        return data, size, closed

    def finish(self, *, timeout_s: float = 30.0) -> bool:
        """Fetch the rest of a finished node's part; True once `dest` holds it whole."""
        self._stop.set()
        self._thread.join()
        self.during_run = self.got
        while not self.closed and self.error is None and not self._halted:
            got = self.got
            if not self.fetch(timeout_s=timeout_s) or self.got == got:     # no answer, or no progress
                break
        self.halt()
        return self.closed and self.got > 0

    def halt(self) -> None:
        """Stop fetching (the node vanished, or the run ends); what `dest` holds stays, closed."""
        self._stop.set()
        with self._lock:
            self._halted = True
            if self._file is not None:
                self._file.close()
                self._file = None

    def figures(self) -> dict[str, str]:
        """How the part came, for the trace's status record."""
        during = self.got if self.during_run is None else self.during_run
        return {"part_fetched_bytes": str(self.got), "part_fetched_during_run_bytes": str(during),
                "part_fetch_replies": str(self.replies)}


def _how_it_ended(proc: subprocess.Popen) -> str:
    """For a node process of this host whose token went: the signal it ended by and its last stderr
    lines (a crash report of cosim/_crash.c names the plant, the FMU call and the time), or ""."""
    try:
        code = proc.wait(timeout=2.0)
    except subprocess.TimeoutExpired:
        return ""
    if code >= 0:
        return ""
    try:
        name = signal.Signals(-code).name
    except ValueError:
        name = f"signal {-code}"
    lines = _tail(proc).splitlines()
    errors = [i for i, line in enumerate(lines) if line.startswith("error: ")]
    said = "\n".join(lines[errors[-1]:])[len("error: "):] if errors else ""     # its last error, with its fix
    return f"; the process ended by {name}" + (f": {said}" if said else "")


def _tail(proc: subprocess.Popen) -> str:
    """The last lines a node process wrote to stderr."""
    try:
        proc.err_file.seek(0)
        err = proc.err_file.read()
    except (OSError, ValueError, AttributeError):
        err = ""
    return "\n".join(err.strip().splitlines()[-10:])


def _stop(procs: dict[str, subprocess.Popen]) -> None:
    """Make sure no node process outlives the run."""
    for p in procs.values():
        if p.poll() is None:
            try:
                p.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                p.send_signal(signal.SIGTERM)
    for p in procs.values():
        try:
            p.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
