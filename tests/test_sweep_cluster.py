"""Sweeps on a Dask distributed cluster (`cosim sweep --cluster`, cosim/cluster.py).

A real `distributed.LocalCluster` with two worker processes on loopback runs the same
teleop_1dof sweep as the local process pool; the summaries and the traces (read back with
the mcap library, `cosim.trace`) must be the same. Workers are killed for real (SIGKILL) to
show that a lost run is a row with its error, not a hang.
"""

from __future__ import annotations

import csv
import importlib.metadata
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

distributed = pytest.importorskip("distributed", reason="dask's distributed is not installed "
                                                         "(pip install -e '.[cluster]')")

import cosim  # noqa: E402
import dask  # noqa: E402
from cosim import cluster as cosim_cluster  # noqa: E402
from cosim.cli import main  # noqa: E402
from cosim.errors import CosimError  # noqa: E402
from cosim.sweep import parse_vary, sweep  # noqa: E402
from cosim.trace import read_trace, trace_info  # noqa: E402

TELEOP = "scenarios/teleop_1dof.yaml"
DELAYS = "connections[0].delay,connections[1].delay=0.004,0.008,0.012,0.016"
SWEEP = ["sweep", TELEOP, "--set", "run.stop_time=0.5", "--vary", DELAYS, "--signal", "slave.x", "--no-progress"]


def local_cluster(**config):
    """A two-worker, one-thread-each LocalCluster (worker processes), with scheduler `config`."""
    with dask.config.set(config):
        return distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                        dashboard_address=":0", silence_logs=50)


@pytest.fixture(scope="module")
def two_workers():
    cl = local_cluster()
    yield cl
    cl.close()


def same_traces(a, b) -> None:
    """Every message equal, and the metadata but the start time and the scenario path (absolute on a cluster)."""
    assert list(read_trace(a)) == list(read_trace(b))
    ma, mb = trace_info(a).metadata, trace_info(b).metadata
    assert ma.keys() == mb.keys()
    for name in ma:
        skip = {"started", "scenario_file"}
        assert {k: v for k, v in ma[name].items() if k not in skip} == \
            {k: v for k, v in mb[name].items() if k not in skip}
    assert os.path.abspath(ma["cosim"]["scenario_file"]) == mb["cosim"]["scenario_file"]


def test_a_sweep_on_a_cluster_gives_the_local_sweeps_table_and_traces(two_workers, tmp_path, capsys):
    import pyarrow.parquet as pq

    addr = two_workers.scheduler_address
    assert main(SWEEP + ["--jobs", "2", "--out-dir", str(tmp_path / "local")]) == 0
    capsys.readouterr()
    with_progress = [a for a in SWEEP if a != "--no-progress"]
    assert main(with_progress + ["--cluster", addr, "--out-dir", str(tmp_path / "shared")]) == 0
    err = capsys.readouterr().err
    assert "sweep: 4/4 runs done (100 %)" in err and "ETA" in err          # the local sweep's progress lines
    assert main(SWEEP + ["--cluster", addr, "--cluster-send-traces", "--out-dir", str(tmp_path / "sent")]) == 0
    capsys.readouterr()
    local = (tmp_path / "local" / "summary.csv").read_text()
    rows = list(csv.DictReader(local.splitlines()))
    assert [r["status"] for r in rows] == ["complete"] * 4
    for mode in ("shared", "sent"):
        out = tmp_path / mode
        assert (out / "summary.csv").read_text() == local         # every digit of every column
        assert pq.read_table(out / "summary.parquet").equals(pq.read_table(tmp_path / "local" / "summary.parquet"))
        assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in (tmp_path / "local").iterdir())
        for r in rows:
            same_traces(tmp_path / "local" / r["trace"], out / r["trace"])


def test_a_worker_of_another_cosim_version_is_refused(two_workers, tmp_path, monkeypatch, capsys):
    # the workers import the installed cosim (0.1.0); this client says it is another version
    monkeypatch.setattr(cosim, "__version__", "0.0.0+client")
    assert main(SWEEP + ["--cluster", two_workers.scheduler_address, "--out-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    installed = importlib.metadata.version("cosim")
    assert f"2 of 2 Dask workers run cosim {installed}, this client 0.0.0+client" in err
    assert "fix: install cosim 0.0.0+client on every worker machine" in err
    assert not list(tmp_path.glob("*.mcap"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Server:
    """A loopback TCP server that is not Dask's: it answers `reply` (None: says nothing) to a connection."""

    def __init__(self, reply: bytes | None):
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.reply = reply
        self.conns = []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(conn)
            if self.reply is not None:
                conn.sendall(self.reply)

    def close(self) -> None:
        self.sock.close()
        for c in self.conns:
            c.close()


@pytest.mark.parametrize("case", ["refused", "no such host", "scheme", "no port", "http server", "silent server"])
def test_a_bad_cluster_address_is_one_message_within_the_deadline(case, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(cosim_cluster, "CONNECT_TIMEOUT_S", 1.5)
    server = None
    if case in ("http server", "silent server"):
        server = _Server(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n" if case == "http server" else None)
    address, expect = {
        "refused": (f"tcp://127.0.0.1:{_free_port()}", "cannot connect to a Dask scheduler (Connection refused"),
        "no such host": ("tcp://no-such-host.invalid:8786", "no such host 'no-such-host.invalid'"),
        "scheme": ("udp://127.0.0.1:8786", "the scheme 'udp' is not tcp:// or tls://"),
        "no port": ("tcp://127.0.0.1", "is not SCHEME://HOST:PORT"),
        "http server": (f"tcp://127.0.0.1:{server.port if server else 0}",
                        "not a Dask scheduler (its reply is not Dask's protocol)"),
        "silent server": (f"tcp://127.0.0.1:{server.port if server else 0}",
                          "not a Dask scheduler (no answer to Dask's identity request within 1.5 s)"),
    }[case]
    t0 = time.monotonic()
    try:
        assert main(SWEEP + ["--cluster", address, "--out-dir", str(tmp_path)]) == 2
    finally:
        if server:
            server.close()
    assert time.monotonic() - t0 < 1.5 + 3.0           # the deadline, and the scenario's loading
    err = capsys.readouterr().err
    assert expect in err and "fix: " in err and "Traceback" not in err
    assert not list(tmp_path.glob("*.mcap"))


def test_the_cosim_command_with_a_dead_address_exits_2_without_a_traceback(tmp_path, cosim_env):
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", *SWEEP, "--cluster", f"tcp://127.0.0.1:{_free_port()}",
                           "--out-dir", str(tmp_path)], env=cosim_env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.startswith("error: --cluster tcp://127.0.0.1:") and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 2            # the message and its fix, nothing else


def test_without_distributed_the_message_says_what_to_install(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)        # `import distributed` raises ImportError
    assert main(SWEEP + ["--cluster", "tcp://127.0.0.1:8786", "--out-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--cluster needs dask's distributed package" in err and "pip install -e '.[cluster]'" in err


def test_cluster_options_alone_are_refused(tmp_path, capsys):
    assert main(SWEEP + ["--cluster-send-traces", "--out-dir", str(tmp_path)]) == 2
    assert "--cluster-send-traces is for a sweep on a cluster" in capsys.readouterr().err
    assert main(SWEEP + ["--cluster", "tcp://127.0.0.1:8786", "--jobs", "2", "--out-dir", str(tmp_path)]) == 2
    assert "--jobs is for a sweep on this machine" in capsys.readouterr().err


def _wait_for_running_traces(folder, n: int, deadline_s: float = 60.0) -> None:
    """Until `n` traces in `folder` have grown past their first chunk (their runs are stepping)."""
    deadline = time.monotonic() + deadline_s
    first: dict = {}
    while time.monotonic() < deadline:
        for p in folder.glob("*.mcap"):
            first.setdefault(p, p.stat().st_size)
        if len(first) >= n and sum(p.stat().st_size > size for p, size in first.items()) >= n:
            return
        time.sleep(0.05)
    raise AssertionError(f"no {n} runs stepping in {folder} within {deadline_s} s")


def _sweep_in_thread(**kwargs):
    """Start `sweep(TELEOP, ...)` in a thread; a dict that gets its ``rows`` or ``error``."""
    result: dict = {}

    def go():
        try:
            result["rows"] = sweep(TELEOP, **kwargs)
        except BaseException as exc:       # noqa: BLE001 - handed to the test
            result["error"] = exc

    t = threading.Thread(target=go, daemon=True)
    t.start()
    result["thread"] = t
    return result


@pytest.mark.slow
def test_a_worker_killed_mid_run_gives_an_error_row_and_the_sweep_goes_on(tmp_path):
    # the scheduler gives a run up when its worker dies under it (allowed-failures 0: no
    # re-run elsewhere); the nanny starts a new worker process, which runs the rest
    cl = local_cluster(**{"distributed.scheduler.allowed-failures": 0})
    try:
        client = distributed.Client(cl.scheduler_address, set_as_default=False)
        pids = client.run(os.getpid)
        # delays below the 13.1 ms limit: every run that is not killed completes (not unstable)
        result = _sweep_in_thread(vary=[parse_vary("connections[0].delay,connections[1].delay=0.004,0.006,0.008,0.01")],
                                  overrides=["run.stop_time=6"], signals=["slave.x"],
                                  out_dir=str(tmp_path), cluster=client)
        _wait_for_running_traces(tmp_path, 2)
        os.kill(next(iter(pids.values())), signal.SIGKILL)
        result["thread"].join(timeout=120)
        assert not result["thread"].is_alive(), "the sweep hung after a worker died"
        rows = result["rows"]
        client.close()
    finally:
        cl.close()
    failed = [r for r in rows if r.status == "error"]
    assert 1 <= len(failed) <= 2 and all(r.status == "complete" for r in rows if r not in failed)
    assert all("KilledWorker" in r.message for r in failed), [r.message for r in failed]
    for r in rows:
        if r.status == "complete":
            assert trace_info(r.trace).status == "complete"


@pytest.mark.slow
def test_a_cluster_left_without_workers_ends_the_runs_as_errors(tmp_path, monkeypatch):
    monkeypatch.setattr(cosim_cluster, "NO_WORKER_TIMEOUT_S", 3.0)
    cl = distributed.LocalCluster(n_workers=0, processes=True, dashboard_address=":0", silence_logs=50)
    workers = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", cl.scheduler_address,
                                 "--no-nanny", "--nthreads", "1"], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL) for _ in range(2)]
    try:
        client = distributed.Client(cl.scheduler_address, set_as_default=False)
        client.wait_for_workers(2, timeout=60)
        result = _sweep_in_thread(vary=[parse_vary(DELAYS)], overrides=["run.stop_time=30"], out_dir=str(tmp_path),
                                  cluster=client)
        _wait_for_running_traces(tmp_path, 2)
        t0 = time.monotonic()
        for w in workers:              # no nanny: they stay dead
            w.kill()
        result["thread"].join(timeout=60)
        assert not result["thread"].is_alive(), "the sweep hung on a cluster without workers"
        rows = result["rows"]
        assert time.monotonic() - t0 < 3.0 + 15.0
        client.close()
    finally:
        for w in workers:
            w.kill()
            w.wait()
        cl.close()
    assert [r.status for r in rows] == ["error"] * 4
    assert all("KilledWorker" in r.message or "no worker on the cluster for 3 s" in r.message for r in rows)
    assert any("no worker on the cluster for 3 s" in r.message for r in rows)


@pytest.mark.slow
def test_a_lost_scheduler_ends_the_runs_as_error_rows(tmp_path):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    scheduler = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--port", str(port),
                                  "--dashboard-address", ":0"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nworkers", "2",
                               "--nthreads", "1"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while True:                   # until the scheduler answers and has both workers
            try:
                with distributed.Client(address, timeout=2, set_as_default=False) as client:
                    client.wait_for_workers(2, timeout=60)
                break
            except OSError:
                assert time.monotonic() < deadline, "the scheduler did not start"
        result = _sweep_in_thread(vary=[parse_vary(DELAYS)], overrides=["run.stop_time=30"], out_dir=str(tmp_path),
                                  cluster=address)
        _wait_for_running_traces(tmp_path, 2)
        scheduler.kill()
        result["thread"].join(timeout=60)
        assert not result["thread"].is_alive(), "the sweep hung after its scheduler was lost"
    finally:
        for p in (scheduler, worker):
            p.kill()
            p.wait()
    rows = result["rows"]
    assert [r.status for r in rows] == ["error"] * 4
    assert all(r.message.startswith("the run's task was cancelled on the cluster: Client lost the connection")
               for r in rows), rows[0].message


def test_connect_refuses_a_scheduler_without_workers():
    cl = distributed.LocalCluster(n_workers=0, processes=True, dashboard_address=":0", silence_logs=50)
    try:
        with pytest.raises(CosimError, match="has no workers"):
            cosim_cluster.connect(cl.scheduler_address)
    finally:
        cl.close()


@pytest.mark.slow
def test_a_worker_that_cannot_import_cosim_is_named(tmp_path):
    # a worker whose `import cosim` finds another package: the sweep must not start there
    fake = tmp_path / "elsewhere" / "cosim"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ImportError('not the cosim project')\n")
    cl = distributed.LocalCluster(n_workers=0, processes=True, dashboard_address=":0", silence_logs=50)
    env = dict(os.environ, PYTHONPATH=str(fake.parent))
    worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", cl.scheduler_address,
                               "--nthreads", "1"], env=env, cwd=tmp_path, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        with distributed.Client(cl.scheduler_address, set_as_default=False) as client:
            client.wait_for_workers(1, timeout=60)
        with pytest.raises(CosimError, match="1 of 1 Dask workers cannot run cosim") as err:
            cosim_cluster.connect(cl.scheduler_address)
        assert "not the cosim project" in err.value.what and "install cosim" in err.value.fix
    finally:
        worker.kill()
        worker.wait()
        cl.close()
