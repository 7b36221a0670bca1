"""The fault matrix of docs/faults.md: each stop signal and kill -9, to each process kind, in each mode.

    python bench/fault_matrix.py > matrix.jsonl

For each row it starts a 600 s teleop_1dof run (admittance_1dof with its controller in
a process of its own for the controller rows) in its own session, waits until every
process has recorded a closed chunk past t = 0.3 s, sends the signal (to `cosim run`'s
PID, to its process group, or to one node), and prints one JSON line: the exit status, how
long `cosim run` took to exit and the last of its processes to go, the processes left
after 30 s, the trace's status (after `cosim trace recover` if the parts were left), the
messages per channel, and the parts or temp folders left. The machine's load shows in the
times: run it idle for the promise's figures.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, OPENBLAS_NUM_THREADS="1")


sys.path.insert(0, str(ROOT / "tests"))
from test_distributed import node_pids  # noqa: E402  (the tests' own: a run's node processes by command line)


def processes_of(run_id: str, orchestrator: subprocess.Popen) -> list[int]:
    """The run's processes still alive: its nodes, and `cosim run` itself."""
    return node_pids(run_id) + ([orchestrator.pid] if orchestrator.poll() is None else [])


def one(sig: int, kind: str, mode: str, folder: Path, n: int) -> dict:
    from cosim.trace import trace_info
    from cosim.trace_merge import part_end_ns, parts_dir

    separate = kind == "controller"
    scenario = ROOT / "scenarios" / ("admittance_1dof.yaml" if separate else "teleop_1dof.yaml")
    run_id = f"matrix{n}-{os.getpid()}"
    out = folder / f"m{n}.mcap"
    tmp = folder / f"tmp{n}"           # the run's own TMPDIR: what it leaves there is its own
    tmp.mkdir()
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(scenario), "--out", str(out),
                             "--set", f"run.mode={mode}", "--set", "run.stop_time=600", "--run", run_id,
                             "--no-progress", *(["--set", "controllers[0].process=separate"] if separate else [])],
                            env={**ENV, "TMPDIR": str(tmp)}, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_DFL))
    parts = ["orchestrator"] if mode == "inline" else (["orchestrator", "adm"] if separate else ["master", "slave"])
    deadline = time.time() + 180
    while time.time() < deadline and proc.poll() is None:
        if mode == "inline":
            if out.exists() and out.stat().st_size > 60_000:
                break
        elif all((e or 0) > 300_000_000 for e in (part_end_ns(parts_dir(out) / f"{p}.mcap") for p in parts)):
            break
        time.sleep(0.05)
    node = {"station": "slave", "controller": "adm"}.get(kind)
    target = proc.pid if node is None else next(
        p for p in node_pids(run_id) if node.encode() in Path(f"/proc/{p}/cmdline").read_bytes().split(b"\0"))
    t0 = time.time()
    (os.killpg if kind == "group" else os.kill)(target, sig)
    try:
        err = proc.communicate(timeout=120)[1]
    except subprocess.TimeoutExpired:
        proc.kill()
        err = proc.communicate()[1]
    stopped = time.time() - t0
    while processes_of(run_id, proc) and time.time() - t0 < 30:
        time.sleep(0.02)
    gone = time.time() - t0
    recovered = not out.exists() and parts_dir(out).is_dir()
    if recovered:
        subprocess.run([sys.executable, "-m", "cosim.cli", "trace", "recover", str(out)], env=ENV,
                       capture_output=True)
    info = trace_info(out)
    return dict(signal=signal.Signals(sig).name, to=kind, mode=mode, exit=proc.returncode,
                stopped_s=round(stopped, 2), all_gone_s=round(gone, 2), left=len(processes_of(run_id, proc)),
                status=info.status, readable=info.readable_to_end, recovered=recovered,
                channels={t: c.count for t, c in info.channels.items() if t.startswith(("/plants", "/controllers"))},
                parts_left=parts_dir(out).exists(), temp_left=sorted(p.name for p in tmp.iterdir()),
                message=[line for line in err.splitlines() if "error" in line or "interrupted" in line][:1])


def rows():
    for mode in ("inline", "lockstep", "realtime"):
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGKILL):
            yield sig, "orchestrator", mode
        yield signal.SIGINT, "group", mode
    for mode in ("lockstep", "realtime"):
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            yield sig, "station", mode
    for sig in (signal.SIGTERM, signal.SIGKILL):
        yield sig, "controller", "lockstep"


def main() -> None:
    with tempfile.TemporaryDirectory() as folder:
        for n, (sig, kind, mode) in enumerate(rows()):
            print(json.dumps(one(sig, kind, mode, Path(folder), n)), flush=True)


if __name__ == "__main__":
    main()
