"""Sweeps on a Dask distributed cluster: ``cosim sweep --cluster tcp://HOST:8786``.

Index: `connect`, `check_workers`, `ClusterPool`, `worker_facts`, `run_and_send`, `CONNECT_TIMEOUT_S`,
`NO_WORKER_TIMEOUT_S`.

`connect` reaches a running scheduler (``dask scheduler``) within `CONNECT_TIMEOUT_S`, and
checks that it has workers and that each imports the client's cosim version. `check_workers`
checks, before any run, that every worker reads the same scenario file at the client's
absolute path and, unless traces are sent back, sees the sweep's output folder (a shared
path). `ClusterPool` is what `cosim.sweep.sweep` hands its points to instead of its local
process pool: each point runs `cosim.sweep._run_one` on a worker, the same function the local
sweep runs, so the rows, summary.csv and traces are the local sweep's. A run's task is
submitted without retries; a worker that dies under a run is a row ``error`` with Dask's
KilledWorker message once the scheduler gives up on it (``distributed.scheduler.allowed-failures``,
Dask's default 3: the run is retried on other workers before that), and a cluster left with
no worker for `NO_WORKER_TIMEOUT_S`, or a lost scheduler, ends the runs not done as ``error``
rows, not a hang. docs/cluster.md has the set-up on several machines.
"""

from __future__ import annotations

import asyncio
import hashlib
import logging
import os
import socket
import tempfile
import time
import uuid
from concurrent.futures import CancelledError
from pathlib import Path
from typing import Callable, Iterable, Iterator

from .errors import CosimError

#: Seconds `connect` waits for the scheduler before it gives up.
CONNECT_TIMEOUT_S = 5.0
#: Seconds a sweep waits on a cluster without any worker before its runs not done are errors.
NO_WORKER_TIMEOUT_S = 30.0



def _distributed():
    """The ``distributed`` module, or the CosimError that says how to install it."""
    try:
        import distributed
    except ImportError:
        raise CosimError("--cluster needs dask's distributed package",
                         fix="pip install -e '.[cluster]', here and on every worker machine") from None
    return distributed


def _parse_address(address: str) -> tuple[str, str, int]:
    """``tcp://HOST:PORT`` (or ``HOST:PORT``, tcp) -> (scheme, host, port); CosimError if it is not one."""
    fix = "give the address `dask scheduler` prints, e.g. --cluster tcp://10.0.0.5:8786"
    scheme, sep, rest = address.strip().partition("://")
    if not sep:
        scheme, rest = "tcp", address.strip()
    if scheme not in ("tcp", "tls"):
        raise CosimError(f"--cluster {address!r}: the scheme {scheme!r} is not tcp:// or tls://", fix=fix)
    host, colon, port = rest.rpartition(":")
    host = host.strip("[]")
    if not colon or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise CosimError(f"--cluster {address!r} is not SCHEME://HOST:PORT (a port 1-65535)", fix=fix)
    return scheme, host, int(port)


async def _identity(address: str, timeout_s: float) -> dict:
    """The scheduler's answer to Dask's ``identity`` request, within `timeout_s` in all."""
    from distributed.comm import connect as comm_connect

    async def ask() -> dict:
        comm = await comm_connect(address, timeout=timeout_s)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    return await asyncio.wait_for(ask(), timeout_s)


def connect(address: str, *, timeout_s: float | None = None):
    """A `distributed.Client` of the scheduler at `address`, checked, within `timeout_s` seconds.

    `timeout_s` defaults to `CONNECT_TIMEOUT_S`.

    The address is checked first (a TCP connection, then Dask's ``identity`` request), so a
    wrong one fails in a few seconds with what was wrong, and the client is only made for a
    scheduler that answers; then `check_workers`' version check runs.

    Raises
    ------
    CosimError
        distributed is not installed, the address is malformed, nothing answers there in time,
        what answers is not a Dask scheduler, it has no workers, or a worker's cosim differs.
    """
    distributed = _distributed()
    timeout_s = CONNECT_TIMEOUT_S if timeout_s is None else timeout_s
    scheme, host, port = _parse_address(address)
    address = f"{scheme}://{host}:{port}" if ":" not in host else f"{scheme}://[{host}]:{port}"
    fix = (f"start the scheduler on {host} (`dask scheduler --port {port}`) and check the address and "
           "that the port is open between the machines")
    deadline = time.monotonic() + timeout_s
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except socket.gaierror as exc:
        raise CosimError(f"--cluster {address}: no such host {host!r} ({exc.strerror})",
                         fix="check the host name, or give its IP address") from None
    except OSError as exc:
        why = "no answer" if isinstance(exc, TimeoutError) else (exc.strerror or type(exc).__name__)
        raise CosimError(f"--cluster {address}: cannot connect to a Dask scheduler ({why} within "
                         f"{timeout_s:g} s)", fix=fix) from None
    try:
        ident = asyncio.run(_identity(address, max(deadline - time.monotonic(), 0.5)))
    except (TimeoutError, asyncio.TimeoutError):
        raise CosimError(f"--cluster {address}: what answers there is not a Dask scheduler (no answer to "
                         f"Dask's identity request within {timeout_s:g} s)", fix=fix) from None
    except Exception:         # what answers may send anything: it is not Dask's protocol
        raise CosimError(f"--cluster {address}: what answers there is not a Dask scheduler (its reply is not "
                         "Dask's protocol)", fix=fix) from None
    if not isinstance(ident, dict) or ident.get("type") != "Scheduler":
        raise CosimError(f"--cluster {address}: what answers there is not a Dask scheduler "
                         f"(it says it is {ident.get('type') if isinstance(ident, dict) else ident!r})", fix=fix)
    try:
        client = distributed.Client(address, timeout=max(deadline - time.monotonic(), 1.0),
                                    set_as_default=False)
    except Exception as exc:
        raise CosimError(f"--cluster {address}: the scheduler answered but the client could not connect "
                         f"({type(exc).__name__}: {exc})", fix=fix) from None
    # the client logs a lost scheduler with a traceback of its own; the sweep's rows say it
    logging.getLogger("distributed.client").setLevel(logging.CRITICAL)
    try:
        check_workers(client)
    except BaseException:
        client.close()
        raise
    return client


def worker_facts(scenario_path: str | None = None, probe: str | None = None) -> dict[str, object]:
    """On a worker: its cosim version, host, BLAS threads, and what it sees of a sweep's files.

    `scenario_path`'s SHA-256 (None if the worker cannot read it) and whether the file
    `probe` exists (the client wrote it into the output folder).
    """
    import cosim

    facts: dict[str, object] = {"version": cosim.__version__, "host": socket.gethostname(),
                                "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS")}
    if scenario_path is not None:
        try:
            facts["scenario_sha256"] = hashlib.sha256(Path(scenario_path).read_bytes()).hexdigest()
        except OSError:
            facts["scenario_sha256"] = None
    if probe is not None:
        facts["sees_out_dir"] = os.path.exists(probe)
    return facts


def _refuse(failing: list[str], total: int, what: Callable[[str], str], fix: str) -> None:
    """CosimError ``<n> of <total> Dask workers <what(first failing worker)>``, if any worker failed a check."""
    if failing:
        raise CosimError(f"{len(failing)} of {total} Dask workers {what(failing[0])}", fix=fix)


def check_workers(client, *, scenario_path: str | None = None, out_dir: str | None = None) -> dict[str, dict]:
    """Check every worker of `client` before a sweep; return `worker_facts` per worker address.

    Every worker must import the client's cosim version; with `scenario_path` (absolute) read
    the same bytes there; with `out_dir` (absolute: traces written by the workers) see a file
    the client writes into it.

    Raises
    ------
    CosimError
        The scheduler has no workers, or naming the workers that fail a check and the fix.
    """
    import cosim

    probe = None
    if out_dir is not None:
        probe = os.path.join(out_dir, f".cosim-cluster-probe-{uuid.uuid4().hex}")
        Path(probe).write_text("written by the cosim sweep's client; workers check that they see it\n")
    try:
        facts = client.run(worker_facts, scenario_path, probe, on_error="return")
    finally:
        if probe is not None:
            os.unlink(probe)
    address = client.scheduler.address
    if not facts:
        raise CosimError(f"the Dask scheduler at {address} has no workers",
                         fix=f"start `dask worker {address}` on each machine (or wait until the batch system's "
                             "worker jobs run) and run the sweep again")
    ours = cosim.__version__
    _refuse([w for w, f in facts.items() if isinstance(f, BaseException)], len(facts),
            lambda w: f"cannot run cosim (e.g. {w}: {type(facts[w]).__name__}: {facts[w]})",
            fix=f"install cosim {ours} on every worker machine (the same commit, pip install -e '.[cluster]') "
                "and restart the workers")
    _refuse([w for w, f in facts.items() if f["version"] != ours], len(facts),
            lambda w: f"run cosim {facts[w]['version']}, this client {ours} (e.g. {w} on {facts[w]['host']})",
            fix=f"install cosim {ours} on every worker machine and restart the workers "
                "(or run the sweep from a client of their version)")
    if scenario_path is not None:
        digest = hashlib.sha256(Path(scenario_path).read_bytes()).hexdigest()
        _refuse([w for w, f in facts.items() if f["scenario_sha256"] != digest], len(facts),
                lambda w: f"do not have the scenario {scenario_path} (e.g. {w} on {facts[w]['host']} "
                          + ("cannot read it" if facts[w]["scenario_sha256"] is None else "reads a different file")
                          + " there)",
                fix="put the scenario (and the files it names) on a path every worker reads, the same on each "
                    "machine: a shared folder or the same checkout")
    if out_dir is not None:
        _refuse([w for w, f in facts.items() if not f["sees_out_dir"]], len(facts),
                lambda w: f"do not see the output folder {out_dir} (e.g. {w} on {facts[w]['host']})",
                fix="give an --out-dir on a folder the workers share with this machine, or add "
                    "--cluster-send-traces to have each trace sent back")
    return facts


def run_and_send(run_one, args) -> tuple[object, bytes | None]:
    """On a worker: `run_one` (`cosim.sweep._run_one`) into a temporary folder; its row and the trace's bytes.

    For workers that do not share the client's output folder (``--cluster-send-traces``):
    the client writes the bytes where the local sweep would have written the trace.
    """
    scenario_path, overrides, values, trace, signals = args
    with tempfile.TemporaryDirectory(prefix="cosim-sweep-") as tmp:
        local = os.path.join(tmp, os.path.basename(trace))
        row = run_one((scenario_path, overrides, values, local, signals))
        data = Path(local).read_bytes() if os.path.exists(local) else None
    return row, data


class ClusterPool:
    """A sweep's runs on a Dask cluster, with the local pool's interface (`cosim.sweep._LocalPool`).

    Parameters
    ----------
    client : distributed.Client
        A connected, checked client (`connect`).
    run_one : callable
        What runs one point on a worker, given its arguments, returning its row
        (`cosim.sweep._run_one`; importable there, so Dask sends it by name).
    send_traces : bool
        Each worker runs into a temporary folder of its own and sends the trace back
        (`run_and_send`); otherwise workers write the trace at the path they are given.
    no_worker_timeout_s : float, optional
        A cluster without workers this long ends the runs not done as errors (default
        `NO_WORKER_TIMEOUT_S`).
    """

    cancel_note = "cancelled on the cluster (a run already started on a worker finishes there)"

    def __init__(self, client, run_one, *, send_traces: bool = False, no_worker_timeout_s: float | None = None):
        self.client, self.run_one = client, run_one
        self.send_traces = send_traces
        self.no_worker_timeout_s = NO_WORKER_TIMEOUT_S if no_worker_timeout_s is None else no_worker_timeout_s
        self._token = uuid.uuid4().hex[:8]
        self._lost: dict[object, str] = {}      # future -> why it was given up

    def submit(self, i: int, args):
        """Start run `i` (`run_one`'s arguments); a future of its result.

        The worker is given the scenario's and the trace's absolute paths: its working
        folder is not the client's.
        """
        scenario_path, overrides, values, trace, signals = args
        remote = (os.path.abspath(scenario_path), overrides, values, os.path.abspath(trace), signals)
        key = f"cosim-run{i:03d}-{self._token}"
        if self.send_traces:
            return self.client.submit(run_and_send, self.run_one, remote, key=key, pure=False, retries=0)
        return self.client.submit(self.run_one, remote, key=key, pure=False, retries=0)

    def _workers(self) -> int:
        """Workers the scheduler has now (0 if the scheduler does not answer)."""
        try:
            return len(self.client.nthreads())
        except Exception:
            return 0

    def completed(self, futures: Iterable) -> Iterator:
        """The futures as they finish (done, failed or given up for want of a worker)."""
        distributed = _distributed()
        pending = set(futures)
        idle_since = None
        while pending:
            try:
                with self.client.as_current():      # wait() takes the current client (ours is not the default)
                    done, pending = distributed.wait(pending, timeout=2.0, return_when="FIRST_COMPLETED")
            except CancelledError as exc:           # not by this sweep: the scheduler was lost, another client
                why = {e.key: e.msg or e.reason for g in getattr(exc, "error_groups", ()) for e in g.errors}
                done = {f for f in pending if f.cancelled()}
                pending -= done
                for f in done:
                    self._lost[f] = "the run's task was cancelled on the cluster: " + why.get(
                        f.key, "by another client, or the scheduler restarted or was lost")
            except (TimeoutError, distributed.TimeoutError):
                if self._workers():
                    idle_since = None
                    continue
                idle_since = idle_since or time.monotonic()
                if time.monotonic() - idle_since < self.no_worker_timeout_s:
                    continue
                why = f"no worker on the cluster for {self.no_worker_timeout_s:g} s (all died or left)"
                for f in pending:
                    self._lost[f] = why
                try:
                    self.client.cancel(list(pending))
                except Exception:       # the scheduler is gone too: nothing to cancel there
                    pass
                done, pending = pending, set()
            yield from done

    def lost(self, future) -> str | None:
        """Why the run of `future` was given up (cancelled on the cluster, no worker left), or None."""
        return self._lost.get(future)

    def row(self, future, args):
        """The finished run's row (`run_one`'s), its trace written (sent back) or renamed to the local path.

        Raises what the task raised (the sweep makes it an ``error`` row); not for a run `lost`.
        """
        trace = args[3]
        result = future.result()
        future.release()
        if self.send_traces:
            row, data = result
            if data is not None:
                part = Path(trace).with_suffix(".part")
                part.write_bytes(data)
                os.replace(part, trace)
        else:
            row = result
        row.trace = trace          # the path the local sweep gives it (the workers were given it absolute)
        return row

    def stop(self, futures: Iterable) -> None:
        """Ctrl-C: cancel the runs not finished (a task already running on a worker runs on)."""
        self.client.cancel([f for f in futures if not f.done()])

    def close(self) -> None:
        """Nothing to shut down: the cluster is not ours (the caller closes the client)."""
