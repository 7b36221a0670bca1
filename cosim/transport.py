"""Zenoh transport: session configuration, key names, message codec, liveliness.

Index:

- Session: `open_session`, `session_config`, `default_listen`, `listening_endpoints`,
  `declare_sample_publisher`, `wait_for_subscriber`.
- Clocks: `clock_key`, `declare_clock`, `measure_clock_offset`, `clock_offset` (NTP's estimate).
- Keys: `sample_key`, `sample_pattern`, `control_key`, `alive_key`, `alive_pattern`, `check_name`.
- Codec (encode and decode side by side): `SampleMsg` / `encode_sample` /
  `decode_sample` / `decode_samples` (a batch), `ControlMsg` / `ControlKind` / `encode_control` /
  `decode_control`, `decode` (either kind). A message of another run decodes to
  None, so a subscriber ignores it.
- Checking: `LinkGuard` (a link's receiver accepts exactly the samples its sender
  sends: width, step, sequence), `control_sender` (a control message comes from
  the key it was put on, not from what it says).
- Subscribing: `subscribe_samples` (a callback, for readers outside a step loop),
  `SampleQueue` (read by the step loop, lockstep and realtime), both checked by a
  `LinkGuard`; `subscribe_control`
  (decode, filter by run, check the sender).
- Liveliness: `declare_alive`, `AliveWatcher` (reports a node's disappearance).

The embedded default is a Zenoh peer listening on ``tcp/127.0.0.1:0`` (a port
the OS chooses, so two runs on one host never collide; `listening_endpoints`
tells which), multicast scouting off, and a lease of `DEFAULT_LEASE_MS` instead
of Zenoh's 10 s, so a hung peer is noticed quickly (a killed one is noticed at
once: its TCP connection closes). ``listen``/``connect`` endpoints reach other
hosts or a router. A session that connects to another host listens, unless told
otherwise, on the address this host reaches that one from (`default_listen`):
Zenoh peers do not route for one another, so every process must listen where
its peers can reach it; Zenoh's gossip tells them where. Every session of a
distributed run authenticates with the run's secret (``secret``: Zenoh's
user/password extension, `cosim.run_secret`), optionally over mutual TLS
(``tls_dir``), and its admin space answers its own process only. See
docs/links.md, docs/architecture.md (Distributed runs) and docs/distributed.md
(Security).
"""

from __future__ import annotations

import contextlib
import enum
import functools
import json
import logging
import os
import re
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import zenoh

from cosim.errors import PeerError

log = logging.getLogger("cosim.transport")

__all__ = [
    "DEFAULT_LISTEN", "DEFAULT_LEASE_MS", "open_session", "session_config", "default_listen",
    "listening_endpoints", "clock_key", "declare_clock", "measure_clock_offset", "clock_offset",
    "declare_sample_publisher", "wait_for_subscriber",
    "check_name", "sample_key", "sample_pattern", "control_key", "alive_key", "alive_pattern",
    "SampleMsg", "encode_sample", "decode_sample", "decode_samples", "ControlKind", "ControlMsg",
    "encode_control", "decode_control", "decode", "subscribe_samples", "SampleQueue",
    "subscribe_control", "declare_alive", "AliveWatcher", "LinkGuard", "control_sender",
]

#: Where a session listens when no ``listen`` endpoint is given.
DEFAULT_LISTEN = "tcp/127.0.0.1:0"
#: Lease of a Zenoh link, ms: a peer silent this long is declared gone (Zenoh's
#: default is 10 000 ms). Keep-alives go out every lease / 4.
DEFAULT_LEASE_MS = 1000
#: How long `open_session` tries to reach its ``connect`` endpoints, s.
DEFAULT_CONNECT_TIMEOUT_S = 5.0

KEY_ROOT = "cosim"

#: Zenoh access control of every cosim session: the admin space (``@/**``: locators,
#: subscribers, links) answers this process only; every other message is allowed (who
#: may connect at all is the user/password authentication's business).
_ADMIN_SPACE_LOCAL = {
    "enabled": True, "default_permission": "allow",
    "rules": [{"id": "admin-space-local", "permission": "deny", "flows": ["ingress", "egress"],
               "messages": ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                            "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"],
               "key_exprs": ["@/**"]}],
    "subjects": [{"id": "every-peer"}],
    "policies": [{"id": "admin-space-local", "rules": ["admin-space-local"], "subjects": ["every-peer"]}],
}
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\-]*")


# --------------------------------------------------------------------------- session

def session_config(*, listen: Iterable[str] = (), connect: Iterable[str] = (),
                   lease_ms: int = DEFAULT_LEASE_MS,
                   connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
                   low_latency: bool = False, usrpwd: tuple[str, str, str] | None = None,
                   tls_dir: str | os.PathLike | None = None) -> zenoh.Config:
    """Build the Zenoh configuration of a cosim session.

    Parameters
    ----------
    listen : iterable of str
        Endpoints to listen on, e.g. ``"tcp/0.0.0.0:7447"``; empty means
        `default_listen` of ``connect`` (loopback, OS-chosen port, unless a
        ``connect`` endpoint is on another host).
    connect : iterable of str
        Endpoints of peers or a router to connect to, e.g. ``"tcp/10.0.0.2:7447"``.
    lease_ms : int
        Link lease, ms; a peer silent for this long is considered gone.
    connect_timeout_s : float
        How long opening the session tries the ``connect`` endpoints, s,
        before it fails.
    low_latency : bool
        Zenoh's low-latency unicast transport (no batching, no QoS lanes, no
        fragmentation of messages above 64 KiB). Every peer of the run, and a
        router if any, must use the same setting, or they cannot connect.
    usrpwd : (str, str, str), optional
        ``(user, password, dictionary_file)``: Zenoh's user/password
        authentication; a peer is accepted only if it presents a pair the
        dictionary holds, and this session presents ``user``/``password``
        (`cosim.run_secret`). None: no authentication (tests of the transport only).
    tls_dir : path, optional
        A folder of `cosim.run_secret.make_certificates`: ``tls/`` endpoints
        use mutual TLS, each side presenting ``cert.pem`` and checking the
        other's against ``ca.pem`` (and its name against the address dialled).

    Returns
    -------
    zenoh.Config
        Peer mode, multicast scouting off, admin space on for this process only
        (`listening_endpoints` reads it; an access-control rule refuses every
        ``@/**`` message to or from another process, so no peer lists this
        one's subscribers or locators).
    """
    connect = list(connect)
    listen = list(listen) or default_listen(connect)
    if lease_ms <= 0:
        raise ValueError(f"lease_ms: {lease_ms} is not positive; give a lease in ms, e.g. 1000")
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps("peer"))
    config.insert_json5("scouting/multicast/enabled", "false")
    # of two peers that learn of each other (gossip), only the one with the greater Zenoh id
    # connects: with user/password authentication two simultaneous connections between the same
    # pair are both refused on eclipse-zenoh 1.10 (its issue 2577), and the two stay apart
    config.insert_json5("scouting/gossip/autoconnect_strategy",
                        json.dumps({"peer": {"to_router": "always", "to_peer": "greater-zid"}}))
    config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("connect/endpoints", json.dumps(connect))
    if connect:
        config.insert_json5("connect/timeout_ms", json.dumps({"peer": int(connect_timeout_s * 1000)}))
        config.insert_json5("connect/exit_on_failure", json.dumps({"peer": True}))
    config.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
    config.insert_json5("transport/link/tx/keep_alive", "4")
    config.insert_json5("adminspace/enabled", "true")
    config.insert_json5("access_control", json.dumps(_ADMIN_SPACE_LOCAL))
    if usrpwd is not None:
        user, password, dictionary = usrpwd
        config.insert_json5("transport/auth/usrpwd", json.dumps(
            {"user": user, "password": password, "dictionary_file": str(dictionary)}))
    if tls_dir is not None:
        folder = os.fspath(tls_dir)
        cert, key = os.path.join(folder, "cert.pem"), os.path.join(folder, "key.pem")
        config.insert_json5("transport/link/tls", json.dumps(
            {"root_ca_certificate": os.path.join(folder, "ca.pem"), "listen_certificate": cert,
             "listen_private_key": key, "connect_certificate": cert, "connect_private_key": key,
             "enable_mtls": True, "verify_name_on_connect": True}))
    if low_latency:
        config.insert_json5("transport/unicast/lowlatency", "true")
        config.insert_json5("transport/unicast/qos/enabled", "false")
    return config


def open_session(*, listen: Iterable[str] = (), connect: Iterable[str] = (),
                 lease_ms: int = DEFAULT_LEASE_MS,
                 connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
                 low_latency: bool = False, secret: str | None = None,
                 tls_dir: str | os.PathLike | None = None) -> zenoh.Session:
    """Open a Zenoh session configured by `session_config`.

    Parameters
    ----------
    listen, connect, lease_ms, connect_timeout_s, low_latency, tls_dir
        See `session_config`.
    secret : str, optional
        The run's secret (`cosim.run_secret`): the session authenticates with
        the password derived from it and accepts only peers that do. Every
        session of a distributed run gives it; None (no authentication) is
        for tests of the transport alone.

    Returns
    -------
    zenoh.Session
        Close it with ``session.close()`` (or use it as a context manager).

    Raises
    ------
    PeerError
        An endpoint is malformed, cannot be bound, or no ``connect`` endpoint
        answered within ``connect_timeout_s``.
    """
    connect = tuple(connect)
    listen = tuple(listen)
    if not listen:
        listen = tuple(default_listen(connect))
        if tls_dir is not None:      # with certificates the default listener is TLS too
            listen = tuple("tls/" + e[4:] if e.startswith("tcp/") else e for e in listen)
    from .run_secret import ZENOH_USER, usrpwd_dictionary, zenoh_password

    with (usrpwd_dictionary(secret) if secret is not None else contextlib.nullcontext()) as dictionary:
        config = session_config(listen=listen, connect=connect, lease_ms=lease_ms,
                                connect_timeout_s=connect_timeout_s, low_latency=low_latency, tls_dir=tls_dir,
                                usrpwd=None if secret is None else (ZENOH_USER, zenoh_password(secret), dictionary))
        try:
            return zenoh.open(config)    # Zenoh has read the dictionary: it is removed on return
        except zenoh.ZError as exc:
            raise PeerError(f"cannot open a Zenoh session: {exc}",
                            where=f"listen={list(listen)} connect={list(connect)}",
                            fix="check the endpoints (e.g. tcp/127.0.0.1:7447), that the peer or router you "
                                "connect to is running, and that it is a process of this run: it accepts only "
                                "sessions with the run's secret (--secret-file)") from None


_ENDPOINT = re.compile(r"(?P<proto>[a-z]+)/(?:\[(?P<ip6>[^\]]+)\]|(?P<host>[^:/\[\]]+)):(?P<port>\d+)")


def _endpoint_host(endpoint: str) -> tuple[str, str] | None:
    """(protocol, host) of ``proto/host:port`` (IPv6 in brackets), None if it has another form."""
    m = _ENDPOINT.fullmatch(endpoint.split("#", 1)[0])
    return (m["proto"], m["ip6"] or m["host"]) if m else None


def _is_loopback(host: str) -> bool:
    return host in ("localhost", "::1") or host.startswith("127.")


def default_listen(connect: Iterable[str]) -> list[str]:
    """Where a session listens when it is not told: loopback, or the address its peers reach.

    Parameters
    ----------
    connect : iterable of str
        The endpoints the session connects to.

    Returns
    -------
    list of str
        ``[DEFAULT_LISTEN]`` if every endpoint is on this host (loopback) or
        none is given; else ``["<proto>/<address>:0"]`` with the address this
        host sends from towards the first endpoint on another host (the
        kernel's route, asked with an unconnected UDP socket: nothing is sent),
        so that the processes on that host, which Zenoh's gossip tells about
        this session, can connect back to it.
    """
    for endpoint in connect:
        parsed = _endpoint_host(endpoint)
        if parsed is None or _is_loopback(parsed[1]):
            continue
        proto, host = parsed
        try:
            family, _, _, _, addr = socket.getaddrinfo(host, 7447, type=socket.SOCK_DGRAM)[0]
            with socket.socket(family, socket.SOCK_DGRAM) as probe:
                probe.connect(addr[:2] if family == socket.AF_INET else addr)
                local = probe.getsockname()[0]
        except OSError:
            continue           # no route from here: opening the session says so
        return [f"{proto}/[{local}]:0" if ":" in local else f"{proto}/{local}:0"]
    return [DEFAULT_LISTEN]


def listening_endpoints(session: zenoh.Session, *, timeout_s: float = 2.0) -> tuple[str, ...]:
    """Return the endpoints a session actually listens on (with the OS-chosen ports).

    Parameters
    ----------
    session : zenoh.Session
        A session opened by `open_session` (admin space on).
    timeout_s : float
        How long to wait for the admin space's answer, s.

    Returns
    -------
    tuple of str
        E.g. ``("tcp/127.0.0.1:36061",)``: what another process passes as ``connect``.
    """
    zid = str(session.zid())
    for reply in session.get(f"@/{zid}/peer", timeout=timeout_s):
        if reply.ok is not None:
            return tuple(json.loads(reply.ok.payload.to_bytes())["locators"])
    raise PeerError("the Zenoh admin space did not report the session's locators",
                    where=f"session {zid}", fix="open the session with cosim.transport.open_session")


def declare_sample_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """Declare a publisher with the QoS of a step-loop signal.

    Parameters
    ----------
    session : zenoh.Session
        The session.
    key : str
        Its key, from `sample_key` or `control_key`.

    Returns
    -------
    zenoh.Publisher
        Express (sent at once, not batched), reliable, blocking on congestion
        (a sample is never dropped by the transport; loss is the link model's).
    """
    return session.declare_publisher(key, express=True,
                                     congestion_control=zenoh.CongestionControl.BLOCK,
                                     reliability=zenoh.Reliability.RELIABLE,
                                     priority=zenoh.Priority.REAL_TIME)


def wait_for_subscriber(publisher: zenoh.Publisher, *, timeout_s: float) -> bool:
    """Wait until some subscriber matches a publisher.

    Parameters
    ----------
    publisher : zenoh.Publisher
        The publisher.
    timeout_s : float
        The longest wait, s.

    Returns
    -------
    bool
        True if a subscriber matched within the timeout.
    """
    matched = threading.Event()
    listener = publisher.declare_matching_listener(
        lambda status: matched.set() if status.matching else None)
    try:
        return publisher.matching_status.matching or matched.wait(timeout_s)
    finally:
        listener.undeclare()


# ------------------------------------------------------------------------------- keys

def check_name(name: str, *, what: str) -> str:
    """Return ``name`` if it can be one chunk of a cosim key, else raise ValueError.

    Parameters
    ----------
    name : str
        A run id, node name or port name.
    what : str
        What it names, for the message ("run", "node", "port").

    Returns
    -------
    str
        The name, unchanged: letters, digits, ``_``, ``.``, ``-``; not
        starting with ``.``/``-``; so no ``/``, wildcard or ``@``.
    """
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ValueError(f"{what}: {name!r} cannot be part of a Zenoh key; use letters, digits, "
                         f"'_', '.' and '-' (not first), e.g. 'master_1'")
    return name


def sample_key(run: str, node: str, port: str) -> str:
    """Return the key of a node's port: ``cosim/<run>/<node>/<port>``."""
    return "/".join((KEY_ROOT, check_name(run, what="run"), check_name(node, what="node"),
                     check_name(port, what="port")))


def sample_pattern(run: str, *, node: str | None = None) -> str:
    """Return the key expression of every port of ``node`` (or of every node) of a run."""
    node_chunk = "*" if node is None else check_name(node, what="node")
    return f"{KEY_ROOT}/{check_name(run, what='run')}/{node_chunk}/*"


def control_key(run: str, node: str) -> str:
    """Return the key a node sends control messages on: ``cosim/<run>/@control/<node>``.

    ``@control`` is a verbatim chunk: ``cosim/<run>/**`` does not match it,
    so sample subscribers never see control traffic.
    """
    return f"{KEY_ROOT}/{check_name(run, what='run')}/@control/{check_name(node, what='node')}"


def alive_key(run: str, node: str) -> str:
    """Return a node's liveliness token key: ``cosim/<run>/@alive/<node>``."""
    return f"{KEY_ROOT}/{check_name(run, what='run')}/@alive/{check_name(node, what='node')}"


def alive_pattern(run: str) -> str:
    """Return the key expression matching every liveliness token of a run."""
    return f"{KEY_ROOT}/{check_name(run, what='run')}/@alive/*"


# ------------------------------------------------------------------------------ codec
#
# Every message: header <2sBB = magic b"cz", codec version, message type; then the
# run id as u8 length + UTF-8; then the body of its type. Little-endian throughout.

_MAGIC = b"cz"
_VERSION = 1
_HEADER = struct.Struct("<2sBB")
_TYPE_SAMPLE = 1
_TYPE_CONTROL = 2
_SAMPLE_BODY = struct.Struct("<qqqqBI")    # k, t_ns, seq, wall_ns, flags, n
_CONTROL_BODY = struct.Struct("<Bqq")      # kind, k, t_ns
_FLAG_DROPPED = 1


def _encode_run(run: str) -> bytes:
    raw = run.encode()
    if len(raw) > 255:
        raise ValueError(f"run: id of {len(raw)} bytes; keep it under 256")
    return bytes((len(raw),)) + raw


@functools.lru_cache(maxsize=64)
def _prefix(run: str, mtype: int) -> bytes:
    """Return the first bytes of every message of this run and type."""
    return _HEADER.pack(_MAGIC, _VERSION, mtype) + _encode_run(run)


def _decode_header(data: bytes, expected_type: int) -> tuple[str, int]:
    """Return (run id, offset of the body); raise PeerError if malformed."""
    if len(data) < _HEADER.size + 1:
        raise _malformed(data, "too short")
    magic, version, mtype = _HEADER.unpack_from(data, 0)
    if magic != _MAGIC or version != _VERSION:
        raise _malformed(data, f"magic {magic!r} version {version}, expected {_MAGIC!r} "
                               f"version {_VERSION}")
    if mtype != expected_type:
        raise _malformed(data, f"message type {mtype}, expected {expected_type}")
    n = data[_HEADER.size]
    start = _HEADER.size + 1
    return bytes(data[start:start + n]).decode(), start + n


def _malformed(data: bytes, why: str) -> PeerError:
    return PeerError(f"malformed cosim message ({why}, {len(data)} bytes)",
                     fix="run the same cosim version on every host of the run")


def _message_type(data: bytes) -> int:
    if len(data) < _HEADER.size:
        raise _malformed(data, "too short")
    return _HEADER.unpack_from(data, 0)[2]


class SampleMsg(NamedTuple):
    """A port's sample on the wire.

    Attributes
    ----------
    run : str
        Run id.
    k : int
        Step at which it was sent.
    t_ns : int
        Simulation send time, ns (``k * h_ns``).
    seq : int
        The link's sequence number.
    wall_ns : int
        Sender's wall clock at send (``time.time_ns()``), ns; realtime
        compensation uses it; 0 if not set.
    dropped : bool
        A null message: the link lost this sample, only the clock advances.
    value : numpy.ndarray, shape (n,)
        The payload, float64 (read-only view onto the received bytes).
    recv_wall_ns : int
        Receiver's wall clock on arrival, ns (set by `subscribe_samples`; not
        on the wire); 0 if not set. A realtime run's step loop stamps its own
        instead (`cosim.node`), when it takes the sample from its `SampleQueue`.
    """

    run: str
    k: int
    t_ns: int
    seq: int
    wall_ns: int
    dropped: bool
    value: np.ndarray
    recv_wall_ns: int = 0

    @property
    def latency_ns(self) -> int:
        """Measured transport latency, ns: ``recv_wall_ns - wall_ns`` (realtime mode)."""
        return self.recv_wall_ns - self.wall_ns


def encode_sample(run: str, *, k: int, t_ns: int, seq: int, value: np.ndarray,
                  wall_ns: int = 0, dropped: bool = False) -> bytes:
    """Encode a sample message (see `SampleMsg` for the fields).

    Returns
    -------
    bytes
        Header, run id, ``<qqqqBI`` body, then ``n`` float64 values.
    """
    payload = np.ascontiguousarray(value, dtype="<f8").reshape(-1)
    body = _SAMPLE_BODY.pack(k, t_ns, seq, wall_ns, _FLAG_DROPPED if dropped else 0, payload.size)
    return b"".join((_prefix(run, _TYPE_SAMPLE), body, payload.tobytes()))


def decode_sample(data: bytes, *, run: str, recv_wall_ns: int = 0) -> SampleMsg | None:
    """Decode a sample message; None if it belongs to another run.

    Parameters
    ----------
    data : bytes
        What `encode_sample` produced.
    run : str
        The receiver's run id.
    recv_wall_ns : int
        The receiver's wall clock on arrival, ns, kept in the message.

    Returns
    -------
    SampleMsg or None

    Raises
    ------
    PeerError
        The bytes are not one cosim sample message of this codec version.
    """
    msg, end = _decode_sample_at(data, 0, run=run, recv_wall_ns=recv_wall_ns)
    if end != len(data):
        raise _malformed(data, f"{len(data) - end} bytes after the sample")
    return msg


def decode_samples(data: bytes, *, run: str) -> list[SampleMsg]:
    """Decode the sample messages of one payload, in order ([] for another run's).

    A lockstep sender batches the samples of several steps into one payload
    (`encode_sample` results joined back to back); one sample is a batch of one.

    Raises
    ------
    PeerError
        The bytes are not cosim sample messages of this codec version.
    """
    out, offset = [], 0
    while offset < len(data):
        msg, offset = _decode_sample_at(data, offset, run=run)
        if msg is None:
            return []
        out.append(msg)
    return out


def _decode_sample_at(data: bytes, start: int, *, run: str,
                      recv_wall_ns: int = 0) -> tuple[SampleMsg | None, int]:
    """Decode the sample message at ``data[start:]``; return it and where it ends."""
    prefix = _prefix(run, _TYPE_SAMPLE)
    offset = start + len(prefix)
    if data[start:offset] != prefix:       # the fast path: this run's sample
        msg_run, offset = _decode_header(data[start:], _TYPE_SAMPLE)
        offset += start
        if msg_run != run:
            return None, len(data)
    if len(data) < offset + _SAMPLE_BODY.size:
        raise _malformed(data, "sample body cut short")
    k, t_ns, seq, wall_ns, flags, n = _SAMPLE_BODY.unpack_from(data, offset)
    offset += _SAMPLE_BODY.size
    if len(data) < offset + 8 * n:
        raise _malformed(data, f"{n} values announced, {len(data) - offset} payload bytes")
    value = np.frombuffer(data, dtype="<f8", count=n, offset=offset)
    return (SampleMsg(run, k, t_ns, seq, wall_ns, flags & _FLAG_DROPPED != 0, value, recv_wall_ns),
            offset + 8 * n)


class ControlKind(enum.IntEnum):
    """What a control message says."""

    READY = 1       #: a node is up, wired and waiting for START
    START = 2       #: the orchestrator starts the run (k = first step)
    STEP_DONE = 3   #: a node finished step k
    STOP = 4        #: stop at step k (text: why)
    ERROR = 5       #: a node failed (text: the error's message)


@dataclass(frozen=True)
class ControlMsg:
    """A control message: start/stop/ready/step-done/error of one node.

    Attributes
    ----------
    run : str
        Run id.
    kind : ControlKind
        What it says.
    node : str
        The node that sends it.
    k : int
        The step it refers to.
    t_ns : int
        Simulation time of that step, ns.
    text : str
        Free text (a STOP reason, an ERROR message), may be empty.
    """

    run: str
    kind: ControlKind
    node: str
    k: int = 0
    t_ns: int = 0
    text: str = ""


def encode_control(msg: ControlMsg) -> bytes:
    """Encode a control message.

    Returns
    -------
    bytes
        Header, run id, ``<Bqq`` (kind, k, t_ns), node (u8 length + UTF-8),
        text (u16 length + UTF-8).
    """
    node = msg.node.encode()
    text = msg.text.encode()[:65535]
    return b"".join((_HEADER.pack(_MAGIC, _VERSION, _TYPE_CONTROL), _encode_run(msg.run),
                     _CONTROL_BODY.pack(int(msg.kind), msg.k, msg.t_ns),
                     bytes((len(node),)), node, struct.pack("<H", len(text)), text))


def decode_control(data: bytes, *, run: str) -> ControlMsg | None:
    """Decode a control message; None if it belongs to another run.

    Raises
    ------
    PeerError
        The bytes are not a cosim control message of this codec version.
    """
    msg_run, offset = _decode_header(data, _TYPE_CONTROL)
    if msg_run != run:
        return None
    try:
        kind, k, t_ns = _CONTROL_BODY.unpack_from(data, offset)
        offset += _CONTROL_BODY.size
        n = data[offset]
        node = bytes(data[offset + 1:offset + 1 + n]).decode()
        offset += 1 + n
        (m,) = struct.unpack_from("<H", data, offset)
        text = bytes(data[offset + 2:offset + 2 + m]).decode()
        return ControlMsg(msg_run, ControlKind(kind), node, k, t_ns, text)
    except (struct.error, IndexError, ValueError) as exc:
        raise _malformed(data, str(exc)) from None


def decode(data: bytes, *, run: str) -> SampleMsg | ControlMsg | None:
    """Decode a sample or control message, whichever it is; None for another run."""
    mtype = _message_type(data)
    if mtype == _TYPE_SAMPLE:
        return decode_sample(data, run=run)
    return decode_control(data, run=run)


# ------------------------------------------------------------------------ checking

class LinkGuard:
    """What the receiver of one link accepts: exactly the samples its sender sends, in order.

    Parameters
    ----------
    link : str
        The link's name (for messages).
    sender : str
        The process that sends it: the one whose key the samples arrive on
        (``cosim/<run>/<sender>/<link>``), never a field of the payload.
    width : int
        Values per sample (the link's width).
    period : int
        Steps between two samples (the source's period; 1 for a plant).
    n_steps : int
        The run's last step.
    h_ns : int
        Macro step, ns.

    Notes
    -----
    A sender publishes every sample its source pushes (a sample the link loses
    included: the receiver's link model drops it), so the n-th sample of a link
    is the one of step n * period, with sequence number n and simulation time
    k * h_ns, and the last is at most the run's last step. Anything else (a
    far-future step, a replay, a gap, another width, a null-message flag no
    sender sets) did not come from the run's sender and is refused before it
    reaches the link: `accept` raises a PeerError naming the link and the sender.
    """

    __slots__ = ("link", "sender", "width", "period", "n_steps", "h_ns", "next_k", "next_seq")

    def __init__(self, *, link: str, sender: str, width: int, period: int, n_steps: int, h_ns: int) -> None:
        self.link, self.sender, self.width = link, sender, int(width)
        self.period, self.n_steps, self.h_ns = max(int(period), 1), int(n_steps), int(h_ns)
        self.next_k = 0
        self.next_seq = 0

    def accept(self, msgs: list[SampleMsg]) -> list[SampleMsg]:
        """Return ``msgs`` if each is the next sample of the link; else raise PeerError."""
        for msg in msgs:
            k = self.next_k
            if (msg.k != k or msg.seq != self.next_seq or msg.t_ns != k * self.h_ns or msg.dropped
                    or msg.value.size != self.width or k > self.n_steps):
                raise self.refuse(self._why(msg))
            self.next_k = k + self.period
            self.next_seq += 1
        return msgs

    def _why(self, msg: SampleMsg) -> str:
        if msg.value.size != self.width:
            return f"a sample of {msg.value.size} value(s); the link carries {self.width}"
        if msg.k != self.next_k or self.next_k > self.n_steps:
            expected = (f"step {self.next_k}" if self.next_k <= self.n_steps
                        else f"none after the run's last step {self.n_steps}")
            return f"a sample of step {msg.k}; the next the sender sends is {expected}"
        if msg.seq != self.next_seq:
            return f"sequence number {msg.seq}; expected {self.next_seq}"
        if msg.t_ns != msg.k * self.h_ns:
            return f"simulation time {msg.t_ns} ns for step {msg.k}; expected {msg.k * self.h_ns} ns"
        return "a null-message flag, which no cosim sender sets"

    def refuse(self, why: str) -> PeerError:
        """The error of a message that is not one of this link's (`why`: what is wrong with it)."""
        return PeerError(f"link {self.link}: refused a message on the key of {self.sender!r}: {why}; it was not "
                         "applied", fix=f"a process of this run other than {self.sender!r}, or a {self.sender!r} "
                                        "of another cosim version, sent it: run the same cosim version everywhere "
                                        "and keep the run's secret to the run's own processes")

    def decode(self, data: bytes, *, run: str, recv_wall_ns: int = 0) -> list[SampleMsg]:
        """Decode one payload of the link and `accept` it; a malformed one is refused the same way."""
        try:
            msgs = decode_samples(data, run=run)
        except PeerError as exc:
            raise self.refuse(exc.what) from None
        if not msgs and data:
            raise self.refuse("a message of another run")
        if recv_wall_ns:
            msgs = [m._replace(recv_wall_ns=recv_wall_ns) for m in msgs]
        return self.accept(msgs)


def control_sender(key: str, msg: ControlMsg) -> str:
    """The node a control message comes from: the last chunk of its key, which must be the one it names.

    Raises
    ------
    PeerError
        The message names another node than the key it was put on
        (`control_key`): it claims to come from a process it does not.
    """
    sender = key.rsplit("/", 1)[-1]
    if msg.node != sender:
        raise PeerError(f"refused a {msg.kind.name} control message on the key of {sender!r} that claims to come "
                        f"from {msg.node!r}; it was not applied",
                        fix="every process of a run sends control messages on its own key only: run the same "
                            "cosim version everywhere and keep the run's secret to the run's own processes")
    return sender


# ------------------------------------------------------------------------ subscribing

def subscribe_samples(session: zenoh.Session, key: str, *, run: str,
                      on_sample: Callable[[str, SampleMsg], None], guard: LinkGuard | None = None,
                      on_refused: Callable[[PeerError], None] | None = None) -> zenoh.Subscriber:
    """Subscribe to sample messages of one run.

    Parameters
    ----------
    session : zenoh.Session
        The session.
    key : str
        A key or key expression (e.g. ``sample_key(run, node, "*")``).
    run : str
        Only this run's messages reach ``on_sample``; others are ignored.
    on_sample : callable (key: str, msg: SampleMsg) -> None
        Called on Zenoh's thread for every message (keep it short; hand the
        message to the step loop, e.g. through a queue); ``msg.recv_wall_ns``
        is the wall clock at arrival, so ``msg.latency_ns`` is the measured
        transport latency when the sender set ``wall_ns``.
    guard : LinkGuard, optional
        Every payload is checked by it (`LinkGuard.decode`); one it refuses
        never reaches ``on_sample``: ``on_refused(error)`` is called instead,
        and every later payload of the key is dropped.
    on_refused : callable (error: PeerError) -> None, optional
        With ``guard``: told of the refused payload (called once).

    Returns
    -------
    zenoh.Subscriber
        Undeclare it (or close the session) to stop.

    Notes
    -----
    The callback stamps each message with its arrival wall time. It needs the
    GIL, and waits for it while a step loop computes, so runs (lockstep and
    realtime) read `SampleQueue` instead (docs/links.md).
    """
    if guard is not None:
        refused: list[PeerError] = []

        def checked(sample: zenoh.Sample) -> None:
            if refused:
                return
            try:
                msgs = guard.decode(sample.payload.to_bytes(), run=run, recv_wall_ns=time.time_ns())
            except PeerError as exc:
                refused.append(exc)
                if on_refused is not None:
                    on_refused(exc)
                return
            for msg in msgs:
                on_sample(str(sample.key_expr), msg)

        return session.declare_subscriber(key, checked)

    def callback(sample: zenoh.Sample) -> None:
        msg = decode_sample(sample.payload.to_bytes(), run=run, recv_wall_ns=time.time_ns())
        if msg is not None:
            on_sample(str(sample.key_expr), msg)

    return session.declare_subscriber(key, callback)


class SampleQueue:
    """Sample messages of one key, queued by Zenoh and read by the step loop itself.

    Parameters
    ----------
    session : zenoh.Session
        The session.
    key : str
        The key of one link's samples (`sample_key`).
    run : str
        Only this run's messages are returned; others are skipped.
    capacity : int
        Messages the queue holds before Zenoh's network thread waits; give at
        least the number the sender can send ahead, so that it never waits.
    guard : LinkGuard, optional
        Every payload is checked by it as it is read: `poll` and `wait` raise
        its PeerError for one it refuses, before anything of it is returned.

    Notes
    -----
    The step loop's receive path (lockstep and realtime). Zenoh's network
    thread puts each message into a channel of its own without taking the
    GIL, and the step loop takes it out (`poll`, or `wait` when it has to
    block, which releases the GIL).
    Against a Python callback this saves one thread hand-off and the
    callback's wait for the GIL while the step loop computes. `wake` puts an
    empty message on the key, visible in this session only, to end a `wait`
    early (a fault, a timeout).
    """

    def __init__(self, session: zenoh.Session, key: str, *, run: str, capacity: int,
                 guard: LinkGuard | None = None) -> None:
        self.run = run
        self.guard = guard
        self._sub = session.declare_subscriber(key, zenoh.handlers.FifoChannel(max(int(capacity), 16)))
        self._waker = session.declare_publisher(key, express=True,
                                                allowed_destination=zenoh.Locality.SESSION_LOCAL)

    def _decode(self, sample: zenoh.Sample) -> list[SampleMsg]:
        data = sample.payload.to_bytes()
        if self.guard is None:
            return decode_samples(data, run=self.run)
        return self.guard.decode(data, run=self.run) if data else []   # b"": a `wake`

    def poll(self) -> list[SampleMsg]:
        """Return the samples already here, oldest first, without blocking."""
        out = []
        while (sample := self._sub.try_recv()) is not None:
            out += self._decode(sample)
        return out

    def wait(self, *, spin_s: float = 0.0) -> list[SampleMsg]:
        """Wait for a payload or a `wake`; its samples ([] for a wake).

        Parameters
        ----------
        spin_s : float
            First poll for this long, s, yielding the CPU between polls
            (``os.sched_yield``: every runnable thread, Zenoh's and the
            peers', goes first), then block. On a VM, blocking costs a
            wake-up across virtual CPUs (50-100 µs, several per message);
            polling keeps this CPU awake (docs/BENCHMARKS.md, lockstep_speed).
        """
        if spin_s > 0.0:
            t_end = time.perf_counter() + spin_s
            while time.perf_counter() < t_end:
                os.sched_yield()
                if got := self.poll():
                    return got
        return self._decode(self._sub.recv())

    def wake(self) -> None:
        """End a `wait` in progress, or the next one (thread-safe; a no-op once the session is closed)."""
        try:
            self._waker.put(b"")
        except zenoh.ZError:   # the session closed (the run is over): nobody is waiting any more
            pass

    def close(self) -> None:
        """Undeclare the subscriber and the waker."""
        self._sub.undeclare()
        self._waker.undeclare()


def subscribe_control(session: zenoh.Session, run: str, *,
                      on_control: Callable[[ControlMsg], None], senders: Iterable[str] | None = None,
                      on_refused: Callable[[PeerError], None] | None = None) -> zenoh.Subscriber:
    """Subscribe to every control message of one run (others are ignored).

    Parameters
    ----------
    session : zenoh.Session
        The session.
    run : str
        The run id.
    on_control : callable (msg: ControlMsg) -> None
        Called on Zenoh's thread for every message that comes from the node it
        names (`control_sender`: the key it was put on) and, with ``senders``,
        from one of those.
    senders : iterable of str, optional
        The run's processes; a message on the key of another is refused.
    on_refused : callable (error: PeerError) -> None, optional
        Called instead of ``on_control`` for a refused or malformed message
        (without it such a message is logged and dropped).

    Returns
    -------
    zenoh.Subscriber
    """
    allowed = None if senders is None else frozenset(senders)

    def refuse(exc: PeerError) -> None:
        if on_refused is not None:
            on_refused(exc)
        else:
            log.warning("%s", exc.message())

    def callback(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        try:
            msg = decode_control(sample.payload.to_bytes(), run=run)
            if msg is None:
                return
            sender = control_sender(key, msg)
            if allowed is not None and sender not in allowed:
                raise PeerError(f"refused a {msg.kind.name} control message from {sender!r}, which is no process "
                                f"of this run ({', '.join(sorted(allowed))}); it was not applied",
                                fix="keep the run's secret to the run's own processes")
        except PeerError as exc:
            refuse(PeerError(exc.what, where=f"control key {key}", fix=exc.fix))
            return
        on_control(msg)

    return session.declare_subscriber(f"{KEY_ROOT}/{check_name(run, what='run')}/@control/*",
                                      callback)


# ------------------------------------------------------------------------- liveliness

def declare_alive(session: zenoh.Session, *, run: str, node: str) -> zenoh.LivelinessToken:
    """Declare a node's liveliness token ``cosim/<run>/@alive/<node>``.

    Returns
    -------
    zenoh.LivelinessToken
        Alive as long as it is referenced (Zenoh undeclares a token that is
        garbage-collected: keep it in a variable), not undeclared, and the
        session lives; peers see it vanish when the process dies or its
        lease expires.
    """
    return session.liveliness().declare_token(alive_key(run, node))


class AliveWatcher:
    """Track which nodes of a run are alive and report their disappearance.

    Parameters
    ----------
    session : zenoh.Session
        The session.
    run : str
        The run id.
    on_lost : callable (node: str) -> None, optional
        Called on Zenoh's thread when a node's token vanishes.

    Notes
    -----
    A killed process's token vanishes as soon as its TCP connection closes;
    a hung process's after the lease (`DEFAULT_LEASE_MS`).
    """

    def __init__(self, session: zenoh.Session, *, run: str,
                 on_lost: Callable[[str], None] | None = None) -> None:
        self._prefix = alive_pattern(run)[:-1]
        self._on_lost = on_lost
        self._cond = threading.Condition()
        self._alive: set[str] = set()
        #: node -> time.monotonic_ns() when its token vanished.
        self.lost: dict[str, int] = {}
        self._sub = session.liveliness().declare_subscriber(alive_pattern(run), self._event,
                                                            history=True)

    def _event(self, sample: zenoh.Sample) -> None:
        node = str(sample.key_expr)[len(self._prefix):]
        gone = sample.kind == zenoh.SampleKind.DELETE
        with self._cond:
            if gone:
                self._alive.discard(node)
                self.lost[node] = time.monotonic_ns()
            else:
                self._alive.add(node)
                self.lost.pop(node, None)
            self._cond.notify_all()
        if gone and self._on_lost is not None:
            self._on_lost(node)

    @property
    def alive(self) -> frozenset[str]:
        """The nodes whose token is present now."""
        with self._cond:
            return frozenset(self._alive)

    def wait_alive(self, nodes: Iterable[str], *, timeout_s: float) -> bool:
        """Wait until all ``nodes`` are alive; True if they are within ``timeout_s``."""
        wanted = set(nodes)
        with self._cond:
            return self._cond.wait_for(lambda: wanted <= self._alive, timeout_s)

    def wait_lost(self, node: str, *, timeout_s: float) -> bool:
        """Wait until ``node`` has vanished; True if it did within ``timeout_s``."""
        with self._cond:
            return self._cond.wait_for(lambda: node in self.lost, timeout_s)

    def close(self) -> None:
        """Stop watching."""
        self._sub.undeclare()

    def __enter__(self) -> AliveWatcher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ----------------------------------------------------------------------------- clocks

def clock_key(run: str) -> str:
    """Return the key of a run's reference clock (the orchestrator's): ``cosim/<run>/@clock``."""
    return f"{KEY_ROOT}/{check_name(run, what='run')}/@clock"


def declare_clock(session: zenoh.Session, *, run: str) -> zenoh.Queryable:
    """Answer every query on `clock_key` with this host's wall clock (``time.time_ns()``, 8 bytes).

    Returns
    -------
    zenoh.Queryable
        Keep it referenced for as long as others may measure against it.
    """
    def reply(query: zenoh.Query) -> None:
        query.reply(query.key_expr, struct.pack("<q", time.time_ns()))

    return session.declare_queryable(clock_key(run), reply)


def clock_offset(exchanges: Iterable[tuple[int, int, int]]) -> tuple[int, int]:
    """Estimate a clock's offset from round trips, as NTP does (RFC 5905, section 8).

    Parameters
    ----------
    exchanges : iterable of (int, int, int)
        ``(t_send, t_reference, t_receive)`` per round trip, ns: this host's
        clock when the query left, the reference's clock in its reply, this
        host's clock when the reply arrived.

    Returns
    -------
    (int, int)
        ``(offset_ns, rtt_ns)`` of the round trip with the shortest time
        ``t_receive - t_send`` (the least queued, hence the best bound):
        offset = (t_send + t_receive) / 2 - t_reference, how far this clock is
        ahead of the reference (negative: behind), uncertain by at most rtt / 2.

    Examples
    --------
    >>> clock_offset([(1000, 600, 1200), (2000, 1550, 2100)])
    (500, 100)
    """
    best = min(exchanges, key=lambda e: e[2] - e[0])
    t_send, t_ref, t_recv = best
    return (t_send + t_recv) // 2 - t_ref, t_recv - t_send


def measure_clock_offset(session: zenoh.Session, *, run: str, rounds: int = 8,
                         timeout_s: float = 2.0) -> tuple[int, int] | None:
    """Measure this host's clock against the run's reference clock (`declare_clock`).

    Parameters
    ----------
    session : zenoh.Session
        A session connected to the reference's.
    run : str
        The run id.
    rounds : int
        Round trips; the shortest one gives the estimate (`clock_offset`).
    timeout_s : float
        How long each query waits, s.

    Returns
    -------
    (int, int) or None
        ``(offset_ns, rtt_ns)``, or None if the reference never answered.
    """
    exchanges = []
    for _ in range(rounds):
        t_send = time.time_ns()
        for reply in session.get(clock_key(run), timeout=timeout_s):
            t_recv = time.time_ns()
            if reply.ok is not None:
                exchanges.append((t_send, struct.unpack("<q", reply.ok.payload.to_bytes())[0], t_recv))
                break
    return clock_offset(exchanges) if exchanges else None
