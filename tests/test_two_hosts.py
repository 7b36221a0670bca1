"""Distributed runs across hosts that share nothing but a network (issue 11).

Each host is a Linux network namespace with its own loopback, joined to the others by
veth pairs (two hosts) or through a bridge (three); every test creates its namespaces
and removes them, even when it fails, and skips where ``ip netns`` is not permitted.
Addresses exist only inside the namespaces (10.77.0.0/24).
"""

from __future__ import annotations

import itertools
import os
import queue
import re
import shlex
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest
from mcap.reader import make_reader

from conftest import ROOT
from cosim.run_secret import SECRET_ENV, new_secret
from cosim.runner import run
from cosim.scenario import load_scenario
from cosim.trace import message_decoder, trace_info
from cosim.trace_merge import merge_parts, part_end_ns, parts_dir
from test_distributed import node_pids, payloads, wait_for

TELEOP = ROOT / "scenarios" / "teleop_1dof.yaml"
_COUNTER = itertools.count()


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=10)


class Hosts:
    """Namespaces ``hosts[i]`` with addresses ``10.77.0.<i+1>``, joined by veths (and a bridge for 3+)."""

    def __init__(self, n: int) -> None:
        # random, not the pid: pytest's workers (xdist) make namespaces at once, and the veths'
        # temporary names in the root namespace are cut from these (15 characters at most)
        tag = uuid.uuid4().hex[:6]
        self.names = [f"cosim{tag}{chr(97 + i)}" for i in range(n)]
        self.addresses = [f"10.77.0.{i + 1}" for i in range(n)]
        self.devices: list[str] = []
        self.switch = f"cosim{tag}sw" if n > 2 else None
        self._made: list[str] = []

    def create(self) -> None:
        for ns in self.names + ([self.switch] if self.switch else []):
            _ip("netns", "add", ns)
            self._made.append(ns)
            _ip("-n", ns, "link", "set", "lo", "up")
        if self.switch is None:             # two hosts: one veth pair between them
            self._wire(self.names[0], "eth0", self.names[1], "eth0")
            self.devices = ["eth0", "eth0"]
        else:                               # a bridge in a namespace of its own, a veth to each host
            _ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
            _ip("-n", self.switch, "link", "set", "br0", "up")
            for i, ns in enumerate(self.names):
                self._wire(ns, "eth0", self.switch, f"port{i}")
                _ip("-n", self.switch, "link", "set", f"port{i}", "master", "br0")
            self.devices = ["eth0"] * len(self.names)
        for ns, address in zip(self.names, self.addresses):
            _ip("-n", ns, "addr", "add", f"{address}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")

    def _wire(self, ns_a: str, dev_a: str, ns_b: str, dev_b: str) -> None:
        tmp_a, tmp_b = f"v{ns_a[-6:]}{dev_a[-1]}", f"v{ns_b[-6:]}{dev_b[-1]}x"
        _ip("link", "add", tmp_a, "type", "veth", "peer", "name", tmp_b)
        _ip("link", "set", tmp_a, "netns", ns_a)
        _ip("link", "set", tmp_b, "netns", ns_b)
        _ip("-n", ns_a, "link", "set", tmp_a, "name", dev_a)
        _ip("-n", ns_b, "link", "set", tmp_b, "name", dev_b)
        _ip("-n", ns_b, "link", "set", dev_b, "up")

    def remove(self) -> None:
        for ns in self._made:               # deleting a namespace deletes its veth ends too
            _ip("netns", "del", ns, check=False)

    def popen(self, i: int, argv: list[str], *, env: dict, cwd: Path | str = ROOT) -> "Process":
        return Process(["ip", "netns", "exec", self.names[i], *argv], env=env, cwd=cwd)


class Process:
    """A process whose stderr lines are read as they come (wait for a line, with a deadline)."""

    def __init__(self, argv: list[str], *, env: dict, cwd) -> None:
        self.proc = subprocess.Popen(argv, env=env, cwd=cwd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self._queue: queue.Queue = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self.stdout = ""

    def _read(self) -> None:
        for line in self.proc.stderr:
            self._queue.put(line.rstrip("\n"))
        self._queue.put(None)

    def wait_for_line(self, pattern: str, *, seconds: float) -> str:
        """The first stderr line (from now on) matching ``pattern``; fails after ``seconds``."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self._queue.get(timeout=left)
            except queue.Empty:
                break
            if line is None:
                break
            self.lines.append(line)
            if re.search(pattern, line):
                return line
        raise AssertionError(f"no line matching {pattern!r} within {seconds} s:\n" + "\n".join(self.lines))

    def finish(self, *, seconds: float) -> int:
        try:
            self.stdout = self.proc.stdout.read() if self.proc.wait(timeout=seconds) is not None else ""
        finally:
            self.kill()
        self._reader.join(timeout=5)
        while (line := self._queue.get_nowait() if not self._queue.empty() else None) is not None:
            self.lines.append(line)
        return self.proc.returncode

    @property
    def stderr(self) -> str:
        return "\n".join(self.lines)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


@pytest.fixture
def hosts(request):
    """``hosts(n)``: n namespaces joined by a network, removed after the test whatever happens."""
    made: list[Hosts] = []

    def make(n: int) -> Hosts:
        h = Hosts(n)
        made.append(h)
        try:
            h.create()
        except (subprocess.CalledProcessError, FileNotFoundError) as exc:
            h.remove()
            reason = getattr(exc, "stderr", "") or str(exc)
            pytest.skip(f"network namespaces are not permitted here (`ip netns add` failed: {reason.strip()})")
        return h

    yield make
    for h in made:
        h.remove()


@pytest.fixture
def env(tmp_path):
    e = dict(os.environ)
    e["PYTHONPATH"] = os.pathsep.join([str(ROOT / "tests"), str(ROOT), e.get("PYTHONPATH", "")])
    e.setdefault(SECRET_ENV, new_secret())    # the run's secret, as exported on both hosts
    return e


COSIM = [sys.executable, "-m", "cosim.cli"]


def run_with_the_slave_on_host_b(hosts: Hosts, env, out: Path, sets: list[str], *, scenario: Path = TELEOP) -> None:
    """The orchestrator on host A, the slave started on host B with the command it prints; both exit 0."""
    orch, (cmd,) = start_remote_run(hosts, env, out, sets, remote=["slave"], scenario=scenario)
    try:
        node = hosts.popen(1, [*COSIM, *cmd[1:]], env=env)
        assert node.finish(seconds=90) == 0, node.stderr
        assert orch.finish(seconds=60) == 0, orch.stderr
    finally:
        orch.kill()


def start_remote_run(hosts: Hosts, env, out: Path, sets: list[str], *, remote: list[str],
                     scenario: Path = TELEOP) -> tuple[Process, list]:
    """`cosim run --listen <host A>:7447 --remote ...` on host A; the commands it prints, one per remote node."""
    argv = [*COSIM, "run", str(scenario), "--out", str(out), "--no-progress",
            "--listen", f"tcp/{hosts.addresses[0]}:7447", "--run", f"two-hosts-{next(_COUNTER)}"]
    for s in sets:
        argv += ["--set", s]
    for r in remote:
        argv += ["--remote", r]
    orch = hosts.popen(0, argv, env=env)
    commands = []
    for _ in remote:
        orch.wait_for_line(r"waiting for node '\w+': start it with", seconds=60)
        commands.append(shlex.split(orch.wait_for_line(r"^\s+cosim node ", seconds=5)))
    return orch, commands


def inline_trace(tmp_path, sets: list[str]) -> dict:
    ref = tmp_path / "inline.mcap"
    run(load_scenario(TELEOP, overrides=[s for s in sets if not s.startswith("run.mode=")]), out=str(ref))
    return payloads(ref)


def test_lockstep_across_two_hosts_gives_the_inline_trace_and_the_node_says_what_it_does(tmp_path, hosts, env):
    # host A: the orchestrator and the master station; host B: the slave, started by hand with
    # the printed command. No process of one host can reach the other's loopback.
    h = hosts(2)
    sets = ["run.mode=lockstep", "run.stop_time=1"]
    out = tmp_path / "lockstep.mcap"
    orch, (cmd,) = start_remote_run(h, env, out, sets, remote=["slave"])
    try:
        assert f"tcp/{h.addresses[0]}:7447" in cmd
        node = h.popen(1, [*COSIM, *cmd[1:]], env=env)
        assert node.finish(seconds=90) == 0, node.stderr
        assert orch.finish(seconds=60) == 0, orch.stderr
    finally:
        orch.kill()
    # the node said what it did, in order: connected, listening on host B's address, the
    # clock, ready, running, finished, its part of the trace handed over (the namespaces share
    # one file system: the node wrote it in the orchestrator's parts folder)
    said = node.stderr
    expected = [rf"connected to tcp/{h.addresses[0]}:7447; listening on tcp/{h.addresses[1]}:\d+",
                r"clock: [+-]\d+\.\d+ ms against the orchestrator's", r"ready; waiting for START \(samples to and "
                r"from master\)", r"connected to node\(s\) 'master' \(directly", r"running 1000 steps \(lockstep\)", r"finished: 1000 steps",
                r"its part of the trace \(\d+ bytes\) is in the orchestrator's parts folder"]
    positions = [re.search(p, said) for p in expected]
    assert all(positions), said
    assert [m.start() for m in positions] == sorted(m.start() for m in positions), said
    assert all(line.startswith("cosim node slave: ") for line in node.lines), said
    assert inline_trace(tmp_path, sets) == payloads(out)
    meta = trace_info(out).metadata["cosim.status"]
    assert meta["status"] == "complete" and abs(float(meta["slave.clock_offset_s"])) < 1e-3
    assert not any("part_fetch" in k for k in meta), meta     # in place: nothing was fetched


def test_a_part_in_the_other_hosts_own_folder_is_fetched_as_it_grows_and_gives_the_inline_trace(tmp_path, hosts,
                                                                                                env):
    # host B writes its part in a folder of its own (not the orchestrator's, though the namespaces
    # share one file system): the orchestrator pulls it over the veth as it grows and at the end,
    # the merged trace is the inline one, and host B's copy and folder are removed
    h = hosts(2)
    sets = ["run.mode=lockstep", "run.stop_time=1"]
    out, own = tmp_path / "fetched.mcap", tmp_path / "host_b" / "parts"
    orch, (cmd,) = start_remote_run(h, env, out, sets, remote=["slave"])
    try:
        node = h.popen(1, [*COSIM, *cmd[1:], "--part-dir", str(own)], env=env)
        assert node.finish(seconds=90) == 0, node.stderr
        assert orch.finish(seconds=60) == 0, orch.stderr
    finally:
        orch.kill()
    assert re.search(r"sent its part of the trace \((\d+) bytes\) to the orchestrator; this host's copy removed",
                     node.stderr), node.stderr
    assert inline_trace(tmp_path, sets) == payloads(out)
    meta = trace_info(out).metadata["cosim.status"]
    assert meta["status"] == "complete"
    assert int(meta["slave.part_fetched_bytes"]) > 0 and int(meta["slave.part_fetch_replies"]) >= 1, meta
    assert not own.exists() and not parts_dir(out).exists()


def _slave_messages(part: Path, tmp_path: Path) -> list[tuple[str, int, bytes]]:
    """(topic, log time, data) of a (possibly cut) part, read through the merge, in log-time order."""
    whole = tmp_path / f"{part.stem}-read.mcap"
    merge_parts({"slave": part}, out=whole)
    with open(whole, "rb") as f:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=True)
                if c.topic != "cosim.status"]


@pytest.mark.slow
@pytest.mark.parametrize("death", ["kill -9", "network cut"])
def test_kill_9_of_the_node_on_the_other_host_keeps_its_part_as_far_as_it_was_fetched(tmp_path, hosts, env, death):
    # host B's slave writes its part in its own folder; once that holds a closed chunk past
    # t = 0.5 s and the orchestrator's copy (fetched over the veth as the run goes) holds it
    # too, the slave is killed with SIGKILL, or host B drops off the network (its end of the
    # veth down: host A sees its token go after the 1 s lease, as for a host that died): the
    # run names it with its time, the trace holds its channels at least to that chunk, a
    # prefix of what it wrote, and nothing is left but host B's own copy of its part
    h = hosts(2)
    out, own_folder = tmp_path / "killed.mcap", tmp_path / "host_b" / "parts"
    orch, (cmd,) = start_remote_run(h, env, out, ["run.mode=lockstep", "run.stop_time=600"], remote=["slave"])
    run_id = cmd[cmd.index("--run") + 1]
    own, fetched = own_folder / "slave.mcap", parts_dir(out) / "slave.mcap"
    try:
        node = h.popen(1, [*COSIM, *cmd[1:], "--part-dir", str(own_folder)], env=env)
        assert wait_for(lambda: (part_end_ns(own) or 0) >= 500_000_000 or node.proc.poll() is not None,
                        seconds=120) and node.proc.poll() is None, node.stderr
        t_closed = part_end_ns(own)
        # fetched every 0.5 s: on an idle machine the orchestrator's copy has it within a second
        assert wait_for(lambda: (part_end_ns(fetched) or 0) >= t_closed, seconds=30), \
            "the orchestrator did not fetch the part as it grew"
        if death == "kill -9":
            assert b"cosim.cli" in Path(f"/proc/{node.proc.pid}/cmdline").read_bytes()   # ip netns exec exec'd it
            node.proc.kill()
        else:
            _ip("-n", h.names[1], "link", "set", "eth0", "down")
        t_kill = time.monotonic()
        code = orch.finish(seconds=60)
        stopped_s = time.monotonic() - t_kill
    finally:
        orch.kill()
    err = orch.stderr
    assert code == 2, err
    m = re.search(r"node 'slave' vanished \(.*\); its part of the trace up to t = ([0-9.]+) s is "
                  r"kept \(fetched from host '[^']+' as the run went; the node's own copy there, (\S+), may hold its "
                  r"last seconds\)", err)
    assert m, err
    assert float(m.group(1)) >= t_closed / 1e9 * (1 - 1e-6)      # the message's 6 significant digits
    assert m.group(2).rstrip(",") == str(own.resolve())
    assert "Traceback" not in err and stopped_s < 15.0, (stopped_s, err)
    if death == "network cut":      # the node sees the orchestrator go, and stops by itself
        assert node.finish(seconds=30) == 2, node.stderr
        assert re.search(rf"the orchestrator never took this node's part of the trace \(it vanished\): it stays in "
                         rf"{re.escape(str(own))} \(the orchestrator holds it as far as it fetched it, [1-9]\d* bytes;",
                         node.stderr), node.stderr
    assert wait_for(lambda: node_pids(run_id) == [], seconds=10), "a process of the run was left"
    info = trace_info(out)
    assert info.status == "incomplete" and info.readable_to_end
    assert info.channels["/plants/slave"].count > 0
    # the dead node's messages in the trace: on each of its channels, the first messages it wrote,
    # whole and in order (a prefix: its part as far as it was fetched), reaching the awaited chunk
    written = _slave_messages(own, tmp_path)
    topics = {t for t, _, _ in written}
    with open(out, "rb") as f:
        merged = [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=True)
                  if c.topic in topics]
    assert merged and max(t for _, t, _ in merged) >= t_closed
    for topic in topics:
        mine, theirs = [w for w in merged if w[0] == topic], [w for w in written if w[0] == topic]
        assert mine == theirs[:len(mine)], topic
    # the orchestrator's parts folder is gone; host B keeps the dead node's own copy (no marker)
    assert not parts_dir(out).exists()
    assert sorted(p.name for p in own_folder.iterdir()) == ["slave.mcap"]


def test_realtime_across_two_hosts_completes_with_clock_offsets_and_latencies(tmp_path, hosts, env):
    h = hosts(2)
    out = tmp_path / "realtime.mcap"
    run_with_the_slave_on_host_b(h, env, out, ["run.mode=realtime", "run.stop_time=1"])
    info = trace_info(out)
    meta = info.metadata["cosim.status"]
    assert meta["status"] in ("complete", "late") and meta["steps"] == "1000", meta   # reached its stop time
    # one clock here (namespaces share it): the measured offsets are within the round trip
    for n in ("master", "slave"):
        assert abs(float(meta[f"{n}.clock_offset_s"])) <= max(float(meta[f"{n}.clock_rtt_s"]), 1e-4), meta
    assert info.channels["/plants/slave"].count == 1001
    # the slave's received x_m crossed the veth: its latencies are there, positive and below 50 ms
    with open(out, "rb") as f:
        lat = [message_decoder(s, ch)(m.data)["latency_ns"] * 1e-9 for s, ch, m in make_reader(f).iter_messages()
               if ch.topic == "/transport/master/x/coupling_s/x_m"]
    assert len(lat) > 500 and 0 < sorted(lat)[len(lat) // 2] < 0.05


@pytest.mark.slow    # about 10 s: it waits out the nodes' startup timeout
def test_nodes_that_cannot_reach_each_other_say_so_naming_their_addresses(tmp_path, hosts, env):
    # master on host A and slave on host B, both started by hand and both told to listen on their
    # own loopback: each reaches the orchestrator, neither the other (Zenoh peers do not route).
    # The run gives up at its run.startup_timeout, 10 s (the 15 s after both are ready otherwise):
    # time for the two nodes to start and be ready and for the slave's 2 s warning, on a loaded machine
    h = hosts(2)
    orch, cmds = start_remote_run(h, env, tmp_path / "r.mcap",
                                  ["run.mode=lockstep", "run.stop_time=1", "run.startup_timeout=10"],
                                  remote=["master", "slave"])
    try:
        by_node = {c[c.index("--station") + 1]: c for c in cmds}
        nodes = {name: h.popen(i, [*COSIM, *by_node[name][1:], "--listen", "tcp/127.0.0.1:0"], env=env)
                 for i, name in enumerate(("master", "slave"))}
        slave = nodes["slave"]
        line = slave.wait_for_line(r"waiting for node\(s\) master to connect", seconds=60)
        assert re.search(r"this node listens on tcp/127\.0\.0\.1:\d+", line) and "--listen" in line, line
        codes = {name: n.finish(seconds=60) for name, n in nodes.items()}
        assert orch.finish(seconds=60) == 2, orch.stderr
    finally:
        orch.kill()
    err = orch.stderr
    assert re.search(r"nodes 'master' and 'slave' exchange samples but cannot reach each other: 'master' listens "
                     r"on tcp/127\.0\.0\.1:\d+, 'slave' on tcp/127\.0\.0\.1:\d+, and neither connected to the "
                     r"other in the \d+\.\d s since both were ready", err), err
    assert "fix: Zenoh peers connect directly" in err and "Traceback" not in err
    for name, n in nodes.items():   # each node stops at once and prints the reason and the fix
        assert codes[name] == 2, n.stderr
        assert "error: node" in n.stderr and "cannot reach each other" in n.stderr and "fix:" in n.stderr, n.stderr
        assert "Traceback" not in n.stderr


def test_three_hosts_master_slave_and_a_separate_controller_give_the_inline_trace(tmp_path, hosts, env):
    # host A: orchestrator and master; host B: the slave station (mass and wall); host C: the
    # slave's coupling controller in a process of its own, zero-delay links to B both ways
    h = hosts(3)
    sets = ["run.mode=lockstep", "run.stop_time=0.5", "stations.slave=[slave, wall]",
            "controllers[2].process=separate"]
    out = tmp_path / "three.mcap"
    orch, cmds = start_remote_run(h, env, out, sets, remote=["slave", "coupling_s"])
    try:
        by_node = {c[c.index("--station") + 1]: c for c in cmds}
        nodes = [h.popen(1, [*COSIM, *by_node["slave"][1:]], env=env),
                 h.popen(2, [*COSIM, *by_node["coupling_s"][1:]], env=env)]
        for n in nodes:
            assert n.finish(seconds=90) == 0, n.stderr
        assert orch.finish(seconds=60) == 0, orch.stderr
    finally:
        orch.kill()
    assert re.search(rf"listening on tcp/{h.addresses[2]}:\d+", nodes[1].stderr)
    assert inline_trace(tmp_path, sets) == payloads(out)


def _doc_section_commands(doc: Path, heading: str) -> list[str]:
    """The ``sh`` code blocks of one ``##`` section of a Markdown file, in order."""
    text = doc.read_text()
    section = text.split(f"\n{heading}\n", 1)[1].split("\n## ", 1)[0].split("\n### ", 1)[0]
    return re.findall(r"```sh\n(.*?)```", section, flags=re.S)


def test_the_two_hosts_recipe_of_the_docs_runs_verbatim(tmp_path, hosts, env):
    # docs/distributed.md "Two hosts": host A's command, then host B's, each as written, in a
    # folder where scenarios/ is the project's; the printed command is host B's, word for word
    host_a, host_b = _doc_section_commands(ROOT / "docs" / "distributed.md", "## Two hosts")[:2]
    h = hosts(2)
    assert "tcp/" + h.addresses[0] in host_a and "tcp/" + h.addresses[0] in host_b
    (tmp_path / "scenarios").symlink_to(ROOT / "scenarios")
    orch = h.popen(0, ["bash", "-c", host_a], env=env, cwd=tmp_path)
    try:
        orch.wait_for_line(r"waiting for node 'slave': start it with", seconds=60)
        printed = orch.wait_for_line(r"^\s+cosim node ", seconds=5)
        assert shlex.split(printed) == shlex.split(host_b.replace("\\\n", " "))
        node = h.popen(1, ["bash", "-c", host_b], env=env, cwd=tmp_path)
        assert node.finish(seconds=90) == 0, node.stderr
        assert orch.finish(seconds=60) == 0, orch.stderr
    finally:
        orch.kill()
    assert "status:           complete" in orch.stdout
    info = trace_info(tmp_path / "traces" / "teleop_1dof.mcap")
    assert info.status == "complete" and info.channels["/plants/slave"].count == 2001


def _netem(hosts: Hosts, i: int, action: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", "netns", "exec", hosts.names[i], "tc", "qdisc", action, "dev", "eth0", "root",
                           *args], capture_output=True, text=True, timeout=10)


@pytest.mark.parametrize("compensate", [False, True])
def test_a_netem_delay_on_the_veth_shows_in_the_latencies_and_compensate_absorbs_it(tmp_path, hosts, env,
                                                                                   compensate):
    # 5 ms more on host B's side of the veth (slave -> master): the measured latency of
    # coupling_s.f -> coupling_m.f_s shows it; with compensate: true a 10 ms link still
    # delivers each sample 10 ms after it was sent (the link channel's recorded delay)
    h = hosts(2)
    added = _netem(h, 1, "add", "netem", "delay", "5ms")
    if added.returncode != 0:
        pytest.skip(f"`tc qdisc add dev eth0 root netem delay 5ms` fails here: {added.stderr.strip()} "
                    "(the kernel has no sch_netem)")
    sets = ["run.mode=realtime", "run.stop_time=1", "connections[1].delay=0.01",
            f"connections[1].link.compensate={'true' if compensate else 'false'}"]
    out = tmp_path / "netem.mcap"
    run_with_the_slave_on_host_b(h, env, out, sets)
    with open(out, "rb") as f:
        msgs = [(ch.topic, message_decoder(s, ch)(m.data)) for s, ch, m in make_reader(f).iter_messages()]
    lat = sorted(d["latency_ns"] * 1e-9 for t, d in msgs if t == "/transport/coupling_s/f/coupling_m/f_s")
    assert len(lat) > 500 and 0.005 <= lat[len(lat) // 2] < 0.010, lat[len(lat) // 2]
    delays = sorted(d["delay_ns"] * 1e-9 for t, d in msgs if t == "/links/coupling_s/f/coupling_m/f_s")
    if compensate:
        assert delays and delays[len(delays) // 2] == pytest.approx(0.01, abs=1e-3)
    else:
        assert delays and delays[len(delays) // 2] >= 0.014
