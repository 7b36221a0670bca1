"""Only the run's own processes take part in it (issue 12 item 3).

Real Zenoh sessions on loopback and real `cosim` subprocesses: a process without the run's
secret cannot connect to any process of a run (so it changes nothing: the trace is the
inline one); a process with the secret that sends a sample the link's sender would never
send (another width, a far-future step) or a control message on another process's key ends
the run with exit status 2, the message naming the link (or key) and the sender. Mutual TLS
between two hosts (network namespaces) is in `test_mutual_tls_across_two_hosts_...`.
"""

from __future__ import annotations

import os
import re
import shlex
import socket
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT
from cosim import transport as T
from cosim.errors import CosimError, PeerError
from cosim.node import _link_port, assign_nodes
from cosim.run_secret import (SECRET_ENV, TLS_ENV, check_tls_dir, make_certificates, new_secret, read_secret_file,
                              session_credentials, write_secret_file)
from cosim.runner import run
from cosim.scenario import load_scenario
from cosim.wiring import build_wiring, resolve_system
from test_distributed import payloads
from test_two_hosts import env, hosts, inline_trace  # noqa: F401  (env and hosts are fixtures)

TELEOP = ROOT / "scenarios" / "teleop_1dof.yaml"
COSIM = [sys.executable, "-m", "cosim.cli"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def refused(**kw) -> bool:
    """True if a session with these credentials cannot connect (Zenoh's timeout, 1 s here)."""
    try:
        T.open_session(connect_timeout_s=1.0, **kw).close()
    except PeerError:
        return True
    return False


# ------------------------------------------------------------------------ sessions

def test_a_session_without_the_run_secret_cannot_connect_and_the_admin_space_is_private():
    secret = new_secret()
    with T.open_session(secret=secret) as a:
        endpoints = T.listening_endpoints(a)       # its own admin space answers it
        assert refused(connect=endpoints)                          # no credentials
        assert refused(connect=endpoints, secret=new_secret())     # another run's
        with T.open_session(connect=endpoints, secret=secret) as b:
            assert str(a.zid()) in {str(z) for z in b.info.peers_zid()}
            # a process of the run sees nothing of another's admin space (locators, subscribers)
            assert [r for r in b.get(f"@/{a.zid()}/**", timeout=1.0) if r.ok is not None] == []
            assert T.listening_endpoints(b)        # but its own


def test_the_usrpwd_dictionary_is_private_and_removed_once_the_session_is_open(tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    seen = []
    original = T.session_config

    def spy(**kw):
        path = Path(kw["usrpwd"][2])
        seen.append((stat.S_IMODE(path.stat().st_mode), stat.S_IMODE(path.parent.stat().st_mode),
                     path.read_text()))
        return original(**kw)

    monkeypatch.setattr(T, "session_config", spy)
    secret = new_secret()
    T.open_session(secret=secret).close()
    (mode, folder_mode, text), = seen
    assert mode == 0o600 and folder_mode == 0o700
    assert secret not in text and text.startswith("cosim:")    # a password derived from it, not the secret
    assert list(tmp_path.iterdir()) == []                        # removed


def test_secret_files_are_0600_never_overwritten_and_refused_when_others_may_read(tmp_path):
    path = tmp_path / "run.secret"
    secret = write_secret_file(path)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and read_secret_file(path) == secret
    with pytest.raises(CosimError, match="exists"):
        write_secret_file(path)
    path.chmod(0o644)
    with pytest.raises(CosimError, match=r"readable by others \(mode 0644\)") as info:
        read_secret_file(path)
    assert "chmod 600" in info.value.fix
    bad = tmp_path / "bad.secret"
    bad.write_bytes(b"\xff\xfe not hex")
    bad.chmod(0o600)
    with pytest.raises(CosimError, match="not a cosim run secret"):
        read_secret_file(bad)
    # a node never makes one up; the orchestrator does, a new one per run
    with pytest.raises(CosimError, match="no run secret"):
        session_credentials(create=False, environ={})
    a, b = (session_credentials(create=True, environ={})["secret"] for _ in range(2))
    assert a != b and len(a) == 64


def test_cosim_secret_new_and_a_node_without_a_secret_exit_2_with_the_fix(tmp_path, cosim_env):
    path = tmp_path / "s"
    made = subprocess.run([*COSIM, "secret", "new", str(path)], capture_output=True, text=True, timeout=30)
    assert made.returncode == 0 and stat.S_IMODE(path.stat().st_mode) == 0o600, made.stderr
    assert f"--secret-file {path}" in made.stderr
    env = {k: v for k, v in cosim_env.items() if k != SECRET_ENV}
    node = subprocess.run([*COSIM, "node", str(TELEOP), "--station", "slave", "--run", "r", "--connect",
                           "tcp/127.0.0.1:1"], env=env, capture_output=True, text=True, timeout=30)
    assert node.returncode == 2 and "no run secret" in node.stderr and "--secret-file" in node.stderr
    assert "Traceback" not in node.stderr


# ------------------------------------------------------------------------ messages

def guard(**kw) -> T.LinkGuard:
    return T.LinkGuard(**{"link": "master/x/coupling_s/x_m", "sender": "master", "width": 2, "period": 1,
                          "n_steps": 100, "h_ns": 1_000_000, **kw})


def sample(k: int, *, seq: int | None = None, n: int = 2, t_ns: int | None = None) -> bytes:
    return T.encode_sample("r", k=k, t_ns=k * 1_000_000 if t_ns is None else t_ns, seq=k if seq is None else seq,
                           value=np.arange(n, dtype=float))


@pytest.mark.parametrize("payload, why", [
    (sample(0, n=3), "a sample of 3 value(s); the link carries 2"),
    (sample(10 ** 12, seq=0), "a sample of step 1000000000000; the next the sender sends is step 0"),
    (sample(0, seq=5), "sequence number 5; expected 0"),
    (sample(0, t_ns=7), "simulation time 7 ns for step 0; expected 0 ns"),
    (sample(0)[:-3], "malformed cosim message"),
    (T.encode_sample("other-run", k=0, t_ns=0, seq=0, value=np.zeros(2)), "a message of another run"),
])
def test_a_link_refuses_what_its_sender_would_never_send_naming_the_link_and_the_sender(payload, why):
    with pytest.raises(PeerError) as info:
        guard().decode(payload, run="r")
    msg = info.value.message()
    assert msg.startswith("link master/x/coupling_s/x_m: refused a message on the key of 'master': ")
    assert why in msg and "it was not applied" in msg


def test_a_link_accepts_its_senders_samples_in_order_and_nothing_after_the_last_step():
    g = guard(period=5, n_steps=10)
    batch = b"".join(sample(k, seq=i) for i, k in enumerate((0, 5, 10)))
    assert [m.k for m in g.decode(batch, run="r")] == [0, 5, 10]
    with pytest.raises(PeerError, match="none after the run's last step 10"):
        g.decode(sample(15, seq=3), run="r")
    with pytest.raises(PeerError, match="step 3; the next the sender sends is step 5"):   # a gap or a replay
        guard(period=5).decode(sample(0) + sample(3, seq=1), run="r")


def test_a_callback_subscriber_hands_a_refused_payload_to_on_refused_and_nothing_to_the_link():
    with T.open_session() as a, T.open_session(connect=T.listening_endpoints(a)) as b:
        key = T.sample_key("r", "master", "x")
        got, bad = [], []
        sub = T.subscribe_samples(a, key, run="r", on_sample=lambda k, m: got.append(m.k), guard=guard(),
                                  on_refused=bad.append)
        pub = T.declare_sample_publisher(b, key)
        assert T.wait_for_subscriber(pub, timeout_s=5)
        pub.put(sample(0))
        pub.put(sample(10 ** 9, seq=1))
        pub.put(sample(1))                 # after a refusal nothing more of the key is applied
        deadline = time.monotonic() + 5
        while not bad and time.monotonic() < deadline:
            time.sleep(0.01)
        sub.undeclare()
    assert got == [0] and len(bad) == 1 and "step 1000000000; the next the sender sends is step 1" in bad[0].what


def test_a_control_message_comes_from_the_key_it_was_put_on_and_from_a_process_of_the_run():
    with T.open_session() as a, T.open_session(connect=T.listening_endpoints(a)) as b:
        got, bad = [], []
        sub = T.subscribe_control(a, "r", on_control=got.append, senders={"orchestrator", "master"},
                                  on_refused=bad.append)
        pubs = {n: T.declare_sample_publisher(b, T.control_key("r", n)) for n in ("master", "evil")}
        assert all(T.wait_for_subscriber(p, timeout_s=5) for p in pubs.values())
        stop = T.ControlKind.STOP
        pubs["master"].put(T.encode_control(T.ControlMsg("r", stop, "orchestrator", text="forged")))
        pubs["evil"].put(T.encode_control(T.ControlMsg("r", stop, "evil")))
        pubs["master"].put(T.encode_control(T.ControlMsg("r", T.ControlKind.READY, "master")))
        deadline = time.monotonic() + 5
        while (len(bad) < 2 or not got) and time.monotonic() < deadline:
            time.sleep(0.01)
        sub.undeclare()
    assert [m.kind for m in got] == [T.ControlKind.READY]
    text = " | ".join(e.message() for e in bad)
    assert "STOP control message on the key of 'master' that claims to come from 'orchestrator'" in text
    assert "from 'evil', which is no process of this run" in text


# ------------------------------------------------------------------------ runs

def run_pids(root_pid: int) -> set[int]:
    """``root_pid`` and its children (a run's orchestrator and the nodes it spawned)."""
    pids = {root_pid}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == root_pid:
                    pids.add(int(d.name))
            except (OSError, ValueError, IndexError):
                continue
    return pids


def listening_ports(root_pid: int) -> set[int]:
    """The TCP ports the process ``root_pid`` and its children listen on (from /proc, as any local user can)."""
    inodes = set()
    for pid in run_pids(root_pid):
        try:
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                link = os.readlink(fd)
                if link.startswith("socket:["):
                    inodes.add(link[8:-1])
        except OSError:
            continue
    ports = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()
            if f[3] == "0A" and f[9] in inodes:       # LISTEN
                ports.add(int(f[1].rsplit(":", 1)[1], 16))
    return ports


def test_a_process_without_the_secret_cannot_join_a_lockstep_run_and_changes_nothing(tmp_path, cosim_env):
    # The run's processes listen on loopback ports any local user can list. This test process
    # (it has no secret) tries each port of the orchestrator and its nodes, without credentials
    # and with another secret, while the run waits for its slave and while it runs; had one
    # session connected it would have published forged samples and a STOP.
    sets = ["run.mode=lockstep", "run.stop_time=1"]
    out, run_id, port = tmp_path / "lockstep.mcap", f"sec-{os.getpid()}", free_port()
    orch = subprocess.Popen([*COSIM, "run", str(TELEOP), "--out", str(out), "--no-progress", "--run", run_id,
                             "--listen", f"tcp/127.0.0.1:{port}", "--remote", "slave",
                             *sum((["--set", s] for s in sets), [])],
                            env=cosim_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    tried: dict[int, int] = {}
    joined = []

    def attack() -> None:
        for p in sorted(listening_ports(orch.pid)):
            for creds in ({}, {"secret": new_secret()}):
                try:
                    s = T.open_session(connect=[f"tcp/127.0.0.1:{p}"], connect_timeout_s=0.3, **creds)
                except PeerError:
                    tried[p] = tried.get(p, 0) + 1
                    continue
                joined.append(p)
                with s:
                    s.put(T.sample_key(run_id, "master", "forged"), b"x")
                    s.put(T.control_key(run_id, "orchestrator"),
                          T.encode_control(T.ControlMsg(run_id, T.ControlKind.STOP, "orchestrator")))

    try:
        assert "waiting for node 'slave'" in orch.stderr.readline()
        cmd = shlex.split(orch.stderr.readline())
        deadline = time.monotonic() + 60           # the master node's session is up: it listens too
        while len(listening_ports(orch.pid)) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        attack()                                   # while the run waits for its slave
        before_start = set(tried)
        # the secret is on no command line: not the orchestrator's, nor its spawned master's
        cmdlines = [Path(f"/proc/{pid}/cmdline").read_bytes() for pid in run_pids(orch.pid)]
        assert len(cmdlines) >= 2 and not any(cosim_env[SECRET_ENV].encode() in c for c in cmdlines)
        node = subprocess.Popen([*COSIM, *cmd[1:]], env=cosim_env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
        while node.poll() is None:                 # and while it runs
            attack()
        _, err = orch.communicate(timeout=60)
    finally:
        for p in (orch, locals().get("node")):
            if p is not None and p.poll() is None:
                p.kill()
    assert node.returncode == 0 and orch.returncode == 0, err
    assert joined == [] and port in before_start and len(before_start) >= 2, (tried, before_start)
    ref = tmp_path / "inline.mcap"
    run(load_scenario(TELEOP, overrides=["run.stop_time=1"]), out=str(ref))
    assert payloads(ref) == payloads(out)          # the trace is the inline run's, bit for bit


def _link_key(run_id: str, sets: list[str], *, sender: str) -> tuple[str, str, int]:
    """(key, link name, width) of the first link ``sender`` sends to another process."""
    sc = load_scenario(TELEOP, overrides=sets)
    node_of = assign_nodes(sc)
    wiring = build_wiring(sc, resolve_system(sc), node_of=node_of)
    lw = next(lw for lw in wiring.links if node_of[lw.source] == sender and node_of[lw.consumer] != sender)
    return T.sample_key(run_id, sender, _link_port(lw.name)), lw.name, lw.width


def _forge(kind: str, run_id: str, key: str, width: int) -> tuple[str, bytes]:
    if kind == "wrong length":
        return key, T.encode_sample(run_id, k=0, t_ns=0, seq=0, value=np.zeros(width + 2))
    if kind == "far-future step":
        k = 10 ** 9
        return key, T.encode_sample(run_id, k=k, t_ns=k * 1_000_000, seq=0, value=np.full(width, 1e3))
    return (T.control_key(run_id, "master"),      # on master's key, claiming to be the orchestrator
            T.encode_control(T.ControlMsg(run_id, T.ControlKind.STOP, "orchestrator", text="forged")))


@pytest.mark.parametrize("kind", ["wrong length",
                                  pytest.param("far-future step", marks=pytest.mark.slow),
                                  pytest.param("control on another key", marks=pytest.mark.slow)])
def test_a_process_with_the_secret_sending_a_malformed_message_ends_the_run_with_exit_2(tmp_path, cosim_env, kind):
    sets = ["run.mode=lockstep", "run.stop_time=30"]
    out, run_id, port = tmp_path / "r.mcap", f"forged-{os.getpid()}", free_port()
    key, link, width = _link_key(run_id, sets, sender="master")
    orch = subprocess.Popen([*COSIM, "run", str(TELEOP), "--out", str(out), "--no-progress", "--run", run_id,
                             "--listen", f"tcp/127.0.0.1:{port}", *sum((["--set", s] for s in sets), [])],
                            env=cosim_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while True:          # the insider: the run's secret, connected to the orchestrator, then (gossip) to the nodes
            try:
                s = T.open_session(connect=[f"tcp/127.0.0.1:{port}"], connect_timeout_s=1.0,
                                   secret=cosim_env[SECRET_ENV])
                break
            except PeerError:
                assert time.monotonic() < deadline and orch.poll() is None, orch.stderr.read()
        with s:
            forged_key, payload = _forge(kind, run_id, key, width)
            pub = T.declare_sample_publisher(s, forged_key)
            assert T.wait_for_subscriber(pub, timeout_s=60)    # the receiver's subscriber reached it
            pub.put(payload)
            _, err = orch.communicate(timeout=90)
    finally:
        if orch.poll() is None:
            orch.kill()
    assert orch.returncode == 2, err
    assert "Traceback" not in err
    if kind == "control on another key":
        assert "refused a STOP control message on the key of 'master' that claims to come from 'orchestrator'" in err
    else:
        assert f"link {link}: refused a message on the key of 'master'" in err, err
        why = {"wrong length": f"a sample of {width + 2} value(s); the link carries {width}",
               "far-future step": "a sample of step 1000000000; the next the sender sends is step"}[kind]
        assert why in err, err
    assert "it was not applied" in err


# ------------------------------------------------------------------------ mutual TLS

def test_mutual_tls_refuses_a_peer_of_another_authority_or_without_certificates(tmp_path):
    run_certs = make_certificates(tmp_path / "run")[0].parent
    other = make_certificates(tmp_path / "other")[0].parent
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in run_certs.iterdir())
    secret = new_secret()
    with T.open_session(listen=["tls/127.0.0.1:0"], secret=secret, tls_dir=run_certs) as a:
        endpoints = T.listening_endpoints(a)
        assert endpoints[0].startswith("tls/127.0.0.1:")
        assert refused(connect=endpoints, secret=secret, tls_dir=other)
        assert refused(connect=endpoints, secret=secret)
        assert refused(connect=endpoints, tls_dir=run_certs)        # the certificate alone is not enough
        with T.open_session(connect=endpoints, secret=secret, tls_dir=run_certs) as b:
            # its own listener is TLS too (the default, with certificates)
            assert T.listening_endpoints(b)[0].startswith("tls/127.0.0.1:")


@pytest.mark.parametrize("change, file, message", [
    ("empty", "ca.pem", "ca.pem is not a PEM certificate"),
    ("bytes", "cert.pem", "cert.pem is not a PEM certificate"),
    ("bytes", "key.pem", "key.pem is not an unencrypted PEM private key"),
    ("other run's", "key.pem", "key.pem is not the key of cert.pem"),
    ("other run's", "cert.pem", "key.pem is not the key of cert.pem"),
    ("other run's", "ca.pem", "cert.pem was not issued by ca.pem"),
])
def test_a_certificate_folder_that_does_not_hold_a_runs_certificates_is_named_with_the_fix(
        tmp_path, capsys, change, file, message):
    # before, Zenoh refused such a folder with its own text (a Rust source path in it) and the fix
    # named the endpoints; now the folder is checked first, the file named, the fix how to make it again
    from cosim.cli import main

    certs = make_certificates(tmp_path / "run")[0].parent
    other = make_certificates(tmp_path / "other")[0].parent
    path = certs / file
    if change == "empty":
        path.write_bytes(b"")
    elif change == "bytes":
        data = bytearray(path.read_bytes())
        data[len(data) // 2] = ord("*")       # not base64: whatever the random file held there
        path.write_bytes(bytes(data))
    else:
        path.write_bytes((other / file).read_bytes())
    with pytest.raises(CosimError, match=message) as info:
        check_tls_dir(certs)
    # a file that does not load is named; a pair that does not belong together, the folder
    assert "cosim certs make" in info.value.fix and info.value.where == str(path if change != "other run's" else certs)
    code = main(["run", str(TELEOP), "--set", "run.mode=lockstep", "--set", "run.stop_time=0.05", "--no-record",
                 "--no-progress", "--tls", str(certs), "--listen", "tls/127.0.0.1:0"])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "cosim certs make" in err, err
    assert "Traceback" not in err and ".rs:" not in err


@pytest.mark.parametrize("kw, message", [({"days": -5}, "a validity of 1 to 3650 days"),
                                         ({"days": 10 ** 9}, "a validity of 1 to 3650 days"),
                                         ({"hosts": ["a b"]}, "neither an IP address nor a host name")])
def test_cosim_certs_make_refuses_bad_options_before_writing_anything(tmp_path, kw, message):
    with pytest.raises(CosimError, match=message):
        make_certificates(tmp_path / "certs", **kw)
    assert not (tmp_path / "certs").exists()
    make_certificates(tmp_path / "ok")
    with pytest.raises(CosimError, match="already holds certificates"):     # never overwritten
        make_certificates(tmp_path / "ok")


@pytest.mark.slow    # about 17 s: two namespaces, certificates, a run and its inline reference
def test_mutual_tls_across_two_hosts_gives_the_inline_trace(tmp_path, hosts, env):
    # host A (orchestrator, master) and host B (slave) are network namespaces joined by a veth
    # (tests/test_two_hosts.py); the certificates name both addresses
    h = hosts(2)
    certs, secret_file = tmp_path / "certs", tmp_path / "run.secret"
    made = subprocess.run([*COSIM, "certs", "make", str(certs), "--host", h.addresses[0], "--host",
                           h.addresses[1]], capture_output=True, text=True, timeout=60)
    assert made.returncode == 0, made.stderr
    subprocess.run([*COSIM, "secret", "new", str(secret_file)], check=True, capture_output=True, timeout=30)
    env = {k: v for k, v in env.items() if k not in (SECRET_ENV, TLS_ENV)}    # only the files
    sets = ["run.mode=lockstep", "run.stop_time=1"]
    out = tmp_path / "tls.mcap"
    orch = h.popen(0, [*COSIM, "run", str(TELEOP), "--out", str(out), "--no-progress",
                       "--listen", f"tls/{h.addresses[0]}:7447", "--remote", "slave", "--run", "tls-run",
                       "--secret-file", str(secret_file), "--tls", str(certs),
                       *sum((["--set", s] for s in sets), [])], env=env)
    try:
        orch.wait_for_line(r"waiting for node 'slave': start it with", seconds=60)
        cmd = shlex.split(orch.wait_for_line(r"^\s+cosim node ", seconds=5))
        assert cmd[cmd.index("--connect") + 1] == f"tls/{h.addresses[0]}:7447"
        assert cmd[cmd.index("--secret-file") + 1] == str(secret_file)
        assert cmd[cmd.index("--tls") + 1] == str(certs)
        node = h.popen(1, [*COSIM, *cmd[1:]], env=env)
        assert node.finish(seconds=90) == 0, node.stderr
        assert orch.finish(seconds=60) == 0, orch.stderr
    finally:
        orch.kill()
    # host B's node listened with TLS on its own address, towards host A
    assert re.search(rf"listening on tls/{re.escape(h.addresses[1])}:\d+", node.stderr), node.stderr
    assert inline_trace(tmp_path, sets) == payloads(out)
