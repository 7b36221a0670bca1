"""Distributed runs over Zenoh on loopback with real node processes (issue 4)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from conftest import ROOT
from cosim.errors import PeerError
from cosim.node import _START_MARGIN_NS
from cosim.run_secret import SECRET_ENV, new_secret
from cosim.runner import run
from cosim.scenario import load_scenario
from cosim.trace import message_decoder, read_trace, trace_info

TELEOP = ROOT / "scenarios" / "teleop_1dof.yaml"
ADMITTANCE = ROOT / "scenarios" / "admittance_1dof.yaml"


def payloads(path):
    """topic -> [(log time, raw message bytes, the message decoded)], read with the mcap library."""
    from mcap.reader import make_reader

    out = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            out.setdefault(channel.topic, []).append((message.log_time, message.data,
                                                      message_decoder(schema, channel)(message.data)))
    return out


def inline_and_lockstep(tmp_path, scenario_file, overrides):
    inline = tmp_path / "inline.mcap"
    lockstep = tmp_path / "lockstep.mcap"
    run(load_scenario(scenario_file, overrides=overrides), out=str(inline))
    res = run(load_scenario(scenario_file, overrides=[*overrides, "run.mode=lockstep"]),
                          out=str(lockstep))
    return payloads(inline), payloads(lockstep), res


def test_lockstep_stations_give_the_inline_trace(tmp_path):
    # master and slave stations in two processes, 5 ms each way: every message payload and
    # log time equal the inline run's, bit for bit
    a, b, res = inline_and_lockstep(tmp_path, TELEOP, ["run.stop_time=2.0"])
    assert res.status == "complete" and res.steps == 2000
    assert sorted(a) == sorted(b)
    for topic in a:
        assert a[topic] == b[topic], topic
    meta = trace_info(tmp_path / "lockstep.mcap").metadata["cosim.status"]
    assert meta["status"] == "complete" and meta["nodes_recorded"] == '["master", "slave"]'


@pytest.mark.parametrize("spin", ["0.001", "0"])   # poll before blocking (the default), or block at once
def test_lockstep_separate_controller_with_zero_delay_links(tmp_path, spin):
    # the admittance controller in its own process: zero-delay links both ways, one round
    # trip per step, and still the inline trace
    a, b, res = inline_and_lockstep(tmp_path, ADMITTANCE, ["run.stop_time=1.0", f"run.spin={spin}",
                                                           "controllers.adm.process=separate"])
    assert res.status == "complete"
    assert a == b


def test_lockstep_with_a_slow_controller_behind_delayed_links(tmp_path):
    # a controller of period 5 steps in its own process, 3-step delays both ways: the
    # controller's samples are batched across its pushes (cosim.node._Outgoing), and the
    # trace is still the inline one
    a, b, res = inline_and_lockstep(tmp_path, ADMITTANCE, [
        "run.stop_time=1.0", "controllers.adm.process=separate", "controllers.adm.period=5",
        "connections[0].delay=0.003", "connections[1].delay=0.003", "connections[2].delay=0.003",
        "connections[3].delay=0.003"])
    assert res.status == "complete" and res.steps == 1000
    assert a == b


def test_a_delayed_link_starts_from_the_senders_first_value_even_when_the_sender_is_late(
        tmp_path, write_scenario, nodes_import_tests):
    # Inline, a delayed link holds the sender's first sample until the delay has passed
    # (cosim.links.Link.release). Here the sender's first step takes 0.5 s, so the plant's
    # process, free to run 3 steps ahead, must still wait for that first sample at step 0.
    path = write_scenario("""
run: {stop_time: 0.2, step: 0.001, mode: lockstep}
plants:
  - {name: mass, fmu: mass1d}
controllers:
  - {name: slow, type: fixture_controllers:SlowStart, process: separate, parameters: {y0: 2.0}}
connections:
  - {from: mass.x, to: slow.u, delay: 0.003}
  - {from: slow.y, to: mass.F, delay: 0.003}
""")
    a, b, res = inline_and_lockstep(tmp_path, path, [])
    assert res.status == "complete"
    first = [m for t, _, m in a["/plants/mass"] if t == 0][0]
    assert first["F"] == 2.0                                       # the first value, at t = 0
    assert a == b


def test_a_link_from_a_controller_that_steps_later_gives_the_inline_trace(tmp_path, write_scenario,
                                                                         nodes_import_tests):
    # b runs after a in the step loop, so inline a sees b's first sample only from step 1
    # on (the link's lag, cosim.node._Incoming); two separate processes, delayed links
    path = write_scenario("""
run: {stop_time: 0.2, step: 0.001, mode: lockstep}
plants:
  - {name: mass, fmu: mass1d, parameters: {x0: 0.1}}
controllers:
  - {name: a, type: fixture_controllers:SlowStart, process: separate, parameters: {y0: 0.0, k: 10.0, first_step_s: 0.0}}
  - {name: b, type: fixture_controllers:Gain, process: separate, parameters: {k: 1.0, unit: m}}
connections:
  - {from: mass.x, to: b.u, delay: 0.002}
  - {from: b.y, to: a.u, delay: 0.002}
  - {from: a.y, to: mass.F, delay: 0.002}
""")
    a, b, res = inline_and_lockstep(tmp_path, path, [])
    assert res.status == "complete"
    force = [m for _, _, m in a["/controllers/a"]]
    assert force[0]["y"] == 0.0 and force[1]["y"] == 1.0    # inline: b's first value reaches a at step 1
    assert a == b


def test_port_names_that_are_no_zenoh_key_give_the_inline_trace_in_lockstep(tmp_path, write_scenario,
                                                                             nodes_import_tests):
    # an FMU may name a variable der(x) or with spaces and non-ASCII letters: a name valid inline is
    # valid in every mode (the link's key encodes it, one-to-one: cosim.node._link_port)
    path = write_scenario("""
run: {stop_time: 0.05, step: 0.001, mode: lockstep}
plants:
  - {name: mass, fmu: mass1d, parameters: {x0: 0.1}}
controllers:
  - {name: odd, type: fixture_controllers:Renamed, process: separate,
     parameters: {k: -5.0, u_name: "der(x)[a]", y_name: "F ü_1"}}
connections:
  - {from: mass.x, to: "odd.der(x)[a]", delay: 0.002}
  - {from: "odd.F ü_1", to: mass.F, delay: 0.002}
""")
    a, b, res = inline_and_lockstep(tmp_path, path, [])
    assert res.status == "complete", res.message
    assert a == b


def test_realtime_run_records_lateness_and_latency(tmp_path, capsys):
    out = tmp_path / "rt.mcap"
    res = run(load_scenario(TELEOP, overrides=["run.stop_time=1.0", "run.mode=realtime"]), out=str(out))
    assert res.status in ("complete", "late")     # late: a loaded machine missed deadlines (reported)
    # paced to the wall clock: 1 s of simulated time takes at least about 1 s, counted from the
    # common start instant t0, not from START: counted from START it is the margin before t0,
    # the paced second and the tail, so always more than the bound below
    assert res.wall_time > 0.9
    if res.status == "complete":
        assert res.wall_time < res.sim_time + _START_MARGIN_NS * 1e-9, res.wall_time
    lateness = [m["lateness"] for _, _, m in read_trace(out, topics=["/realtime/slave"])]
    assert len(lateness) == 1001 and min(lateness) >= 0.0
    # realtime writes the trace in each step's slack (StepRecorder deferred): every step is there
    steps = [t for _, t, _ in read_trace(out, topics=["/plants/slave"])]
    assert steps == [k * 1_000_000 for k in range(1001)]
    latencies = [m["latency_ns"] * 1e-9 for _, _, m in read_trace(out, topics=["/transport/master/x/coupling_s/x_m"])]
    assert latencies and 0 < sorted(latencies)[len(latencies) // 2] < 0.05  # loopback: well under 50 ms
    assert "slave.deadline_misses" in res.info
    # cosim run's summary: one line per station
    from cosim.cli import _realtime_lines

    lines = _realtime_lines(res.info, res.steps)
    assert [line.split()[1] for line in lines] == ["master:", "slave:"], lines
    assert all("step lateness p50 " in line and "deadline miss" in line for line in lines), lines
    from cosim.cli import main

    assert main(["trace", "info", str(out)]) == 0     # the trace's status record gives the same lines
    printed = capsys.readouterr().out
    assert all(line in printed for line in lines), printed


def _fifo_allowed(priority: int) -> bool:
    """Whether the kernel grants a process of this user SCHED_FIFO at `priority` (root, CAP_SYS_NICE;
    not in a container without real-time bandwidth): asked in a child, so this one stays as it is."""
    probe = subprocess.run([sys.executable, "-c", "import os; os.sched_setscheduler(0, os.SCHED_FIFO, "
                            f"os.sched_param({priority}))"], capture_output=True, timeout=30)
    return probe.returncode == 0


@pytest.mark.parametrize("env, priority", [(None, 50), ("20", 20), ("0", 0)])
def test_realtime_runs_its_loops_fifo_by_default_where_allowed_at_rt_priority_or_normal_at_0(tmp_path, monkeypatch,
                                                                                           env, priority):
    if env is None:
        monkeypatch.delenv("COSIM_RT_PRIORITY", raising=False)
    else:
        monkeypatch.setenv("COSIM_RT_PRIORITY", env)
    res = run(load_scenario(TELEOP, overrides=["run.stop_time=0.3", "run.mode=realtime"]), out=str(tmp_path / "rt.mcap"))
    assert res.status in ("complete", "late")     # late: a loaded machine missed deadlines (reported)
    # where the kernel grants SCHED_FIFO (root, CAP_SYS_NICE; not in a container without real-time
    # bandwidth) each station's step loop ran so; else the run went on with normal scheduling
    expected = ("normal" if not priority else f"SCHED_FIFO {priority}" if _fifo_allowed(priority) else
                f"normal (SCHED_FIFO {priority} refused)")
    assert res.info["master.scheduling"] == res.info["slave.scheduling"] == expected


def test_a_bad_rt_priority_is_refused_before_the_run_starts(tmp_path, monkeypatch, capsys):
    from cosim.cli import main

    for bad in ("abc", "-1", "100", "nan"):
        monkeypatch.setenv("COSIM_RT_PRIORITY", bad)
        assert main(["run", str(TELEOP), "--no-progress", "--set", "run.mode=realtime", "--set", "run.stop_time=0.1",
                     "--out", str(tmp_path / "bad.mcap")]) == 2
        err = capsys.readouterr().err
        assert "$COSIM_RT_PRIORITY" in err and "1 to 99" in err and "Traceback" not in err
    assert not (tmp_path / "bad.mcap").exists()


@pytest.mark.slow
def test_two_fifo_stations_that_cannot_keep_up_end_late_and_are_not_lost(tmp_path, write_scenario, cosim_env):
    # each station's controller keeps its CPU busy 1.5 ms of a 1 ms step, so the step loops run
    # without a pause, SCHED_FIFO. Their helper threads (one priority lower) ran only when a loop
    # slept: Zenoh's keep-alives stopped, and after the 1 s lease the orchestrator declared a
    # station vanished (status incomplete). A loop that has not slept for 250 ms now runs with
    # normal scheduling until it sleeps again (`cosim.node._FIFO_MAX_BUSY_NS`).
    # The run is pinned to one CPU (its processes inherit it), so that the tests beside it keep
    # the others: two such loops on two CPUs starve everything else on the machine.
    if not _fifo_allowed(50):
        pytest.skip("the kernel refuses SCHED_FIFO here (not root, no CAP_SYS_NICE)")
    path = write_scenario(f"""
        run: {{stop_time: 1.5, step: 0.001, mode: realtime}}
        plants:
          - {{name: m, fmu: mass1d}}
          - {{name: n, fmu: mass1d}}
        controllers:
          - {{name: busy_s, type: "fixture_controllers:Busy", parameters: {{busy: 0.0015}}}}
          - {{name: busy_t, type: "fixture_controllers:Busy", parameters: {{busy: 0.0015}}}}
          - {{name: g, type: "fixture_controllers:Gain", parameters: {{k: -1.0, unit: m, out_unit: N}}}}
        connections:
          - {{from: m.x, to: g.u, delay: 0.002}}
          - {{from: g.y, to: m.F}}
        stations:
          s: [busy_s, m]
          t: [busy_t, n]
        record: {{path: {tmp_path / "busy.mcap"}}}
        """)
    cpu = max(os.sched_getaffinity(0))
    env = {k: v for k, v in cosim_env.items() if k != "COSIM_RT_PRIORITY"}
    r = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(path), "--no-progress"], env=env,
                       capture_output=True, text=True, timeout=240, preexec_fn=lambda: os.sched_setaffinity(0, {cpu}))
    assert r.returncode == 0, r.stderr
    info = trace_info(tmp_path / "busy.mcap")
    status = info.metadata["cosim.status"]
    assert info.status == "late", status
    assert status["s.scheduling"] == status["t.scheduling"] == "SCHED_FIFO 50", status
    assert int(status["s.deadline_misses"]) > 1400 and int(status["t.deadline_misses"]) > 1400


_STALLED_PACER = """
import os, sys, time
from cosim.node import Pacer
stall_s = float(sys.argv[1])
os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
h_ns = 1_000_000
pacer = Pacer(t0_wall_ns=time.time_ns() + 5 * h_ns, h_ns=h_ns, n_steps=2000, net=None, fifo_priority=50)
policies = []
for k in range(2000):
    pacer(k)
    if k == 20:
        time.sleep(stall_s)    # the loop stalls: its steps after it start late, back to back
    if k > 20:
        late = pacer.lateness[k] >= h_ns * 1e-9
        policies.append((late, os.sched_getscheduler(0) == os.SCHED_FIFO))
behind = [fifo for late, fifo in policies if late]
print(len(behind), sum(behind), int(policies[-1][1]))
"""


def _stalled_pacer(stall_s: float) -> tuple[int, int, bool]:
    """(steps late after the stall, how many of them at FIFO, FIFO again at the end) of a
    SCHED_FIFO `Pacer` loop at h = 1 ms whose step 20 stalls `stall_s`, in a child process."""
    r = subprocess.run([sys.executable, "-c", _STALLED_PACER, str(stall_s)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    late, at_fifo, fifo_at_end = (int(x) for x in r.stdout.split())
    return late, at_fifo, bool(fifo_at_end)


def test_a_fifo_loop_catches_up_after_a_100_ms_stall_at_fifo_and_gives_way_only_after_250_ms():
    # After a stall of the machine the loop runs its late steps back to back. Until 2026-12-25 it
    # went to normal scheduling after 50 ms without a sleep, so right after a 100 ms stall, and
    # caught up behind its own helper threads and the other station (8-28 % more misses at seed
    # 001's slave). Now that takes 250 ms; after a longer stall it still gives way, and goes back
    # to FIFO once it has caught up and sleeps.
    if not _fifo_allowed(50):
        pytest.skip("the kernel refuses SCHED_FIFO here (not root, no CAP_SYS_NICE)")
    late, at_fifo, fifo_at_end = _stalled_pacer(0.1)
    assert late >= 90 and at_fifo == late, (late, at_fifo)    # every late step at FIFO
    late, at_fifo, fifo_at_end = _stalled_pacer(0.4)
    assert late >= 390 and at_fifo < late, (late, at_fifo)    # gave way while behind
    assert fifo_at_end


def test_a_late_run_says_how_to_get_sched_fifo_only_when_a_late_process_ran_without_it():
    from types import SimpleNamespace

    from cosim.node import _late_processes

    sc = SimpleNamespace(run=SimpleNamespace(max_miss_share=0.01))

    def message(scheduling: str, misses: int = 50) -> str:
        return _late_processes(sc, {"slave": {"deadline_misses": str(misses), "paced_steps": "1000",
                                              "scheduling": scheduling},
                                    "master": {"deadline_misses": "0", "paced_steps": "1000",
                                               "scheduling": "normal (SCHED_FIFO 50 refused)"}}, None)

    assert message("SCHED_FIFO 50").endswith("did not keep real time")       # nothing more to ask for
    refused = message("normal (SCHED_FIFO 50 refused)")
    assert "'slave' missed 50 of 1000" in refused and "root, with CAP_SYS_NICE or an rtprio limit" in refused
    assert "unset it for SCHED_FIFO" in message("normal")
    assert message("normal (SCHED_FIFO 50 refused)", misses=10) == ""     # 1 %: not late; the master never is


def _first_link_values(path: Path, steps: int) -> dict[str, list]:
    """The first `steps` values every link channel of a trace delivered."""
    out: dict[str, list] = {}
    for topic, _, msg in read_trace(path):
        if topic.startswith("/links/") and len(out.setdefault(topic, [])) < steps:
            out[topic].append(msg["value"])
    return out


def test_realtime_links_start_from_the_senders_step_0_sample_as_inline(tmp_path):
    # the master starts 1 cm away from the slave: a link that started from 0 instead of the
    # sender's first value (realtime did, before every process ran step 0 ahead of the paced
    # start) shows x_m = 0 at the slave, and a coupling force of 0 instead of 7 N at the master.
    # master.x -> coupling_s.x_m is taken at step 0; coupling_s.f -> coupling_m.f_s at step 1
    # (coupling_s steps after coupling_m: the link's lag)
    sets = ["run.stop_time=0.3", "plants[0].parameters.x0=0.01"]
    inline = run(load_scenario(TELEOP, overrides=sets), out=str(tmp_path / "in.mcap"))
    realtime = run(load_scenario(TELEOP, overrides=[*sets, "run.mode=realtime"]), out=str(tmp_path / "rt.mcap"))
    assert inline.status == "complete" and realtime.status in ("complete", "late")
    a = _first_link_values(tmp_path / "in.mcap", 3)
    b = _first_link_values(tmp_path / "rt.mcap", 3)
    assert a["/links/master/x/coupling_s/x_m"] == [0.01, 0.01, 0.01]
    assert a["/links/coupling_s/f/coupling_m/f_s"][1] == pytest.approx(1000.0 * 0.7 * 0.01)  # Kv beta_p x_m
    assert b == a


def test_a_realtime_run_that_misses_deadlines_ends_late(tmp_path, write_scenario, nodes_import_tests, monkeypatch):
    # a station whose controller takes 1.5 ms of a 1 ms step misses nearly every deadline; normal
    # scheduling asked for, so the message says how to get SCHED_FIFO
    monkeypatch.setenv("COSIM_RT_PRIORITY", "0")
    path = write_scenario(f"""
        run: {{stop_time: 0.2, step: 0.001, mode: realtime, max_miss_share: 0.05}}
        plants:
          - {{name: m, fmu: mass1d}}
        controllers:
          - {{name: slow, type: "fixture_controllers:Sleepy", parameters: {{sleep: 0.0015}}}}
          - {{name: g, type: "fixture_controllers:Gain", parameters: {{k: -1.0, unit: m, out_unit: N}}}}
        connections:
          - {{from: m.x, to: g.u, delay: 0.002}}
          - {{from: g.y, to: m.F}}
        stations:
          s: [slow]
        record: {{path: {tmp_path / "late.mcap"}}}
        """)
    from cosim.cli import main

    res = run(load_scenario(path))
    assert res.status == "late"
    assert "'s' missed" in res.message and "run.max_miss_share = 0.05" in res.message
    # the share to 3 digits (.2g printed every deadline missed as '1e+02 %'), and, with normal
    # scheduling, what to do about it
    share = re.search(r"'s' missed (\d+) of (\d+) step deadlines \((\S+) %\)", res.message)
    assert share and float(share[3]) == pytest.approx(100 * int(share[1]) / int(share[2]), rel=5e-3), res.message
    assert "e+" not in share[3]
    assert "COSIM_RT_PRIORITY=0 ran the step loops with normal scheduling" in res.message
    assert trace_info(tmp_path / "late.mcap").status == "late"
    assert main(["run", str(path), "--no-progress"]) == 0
    assert main(["run", str(path), "--no-progress", "--strict-realtime"]) == 4


def node_pids(run_id: str) -> list[int]:
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"node" in cmd and run_id.encode() in cmd:
                pids.append(int(d.name))
    return pids


def wait_for(condition, *, seconds: float) -> bool:
    """Poll `condition` until it holds or `seconds` pass; its last value."""
    deadline = time.time() + seconds
    while not condition() and time.time() < deadline:
        time.sleep(0.05)
    return condition()


def wait_until_recording(pid: int, *, deadline: float, min_bytes: int = 40_000) -> None:
    """Wait until node `pid` has written `min_bytes` of its part of the trace (it is stepping)."""
    while time.time() < deadline:
        try:
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                target = os.readlink(fd)
                if ".mcap.parts/" in target and os.path.getsize(target) >= min_bytes:
                    return
        except OSError:
            pass
        time.sleep(0.05)
    raise AssertionError(f"node {pid} wrote no trace before the deadline")


def _long_lockstep_run(out: Path, run_id: str, cosim_env) -> tuple[subprocess.Popen, list[int]]:
    """Start a 600 s lockstep teleop_1dof `cosim run`; return it and the slave's PID once the slave records."""
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(TELEOP), "--out", str(out),
                             "--set", "run.mode=lockstep", "--set", "run.stop_time=600", "--run", run_id,
                             "--no-progress"], env=cosim_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and len(node_pids(run_id)) < 2:
            time.sleep(0.2)
        slave = [p for p in node_pids(run_id) if b"slave" in Path(f"/proc/{p}/cmdline").read_bytes().split(b"\0")]
        assert slave, "no slave node process found"
        wait_until_recording(slave[0], deadline=time.time() + 120)   # the run is under way
    except BaseException:
        proc.kill()
        raise
    return proc, slave


def test_kill_9_of_a_node_is_detected_named_and_cleaned_up(tmp_path, cosim_env):
    out = tmp_path / "k.mcap"
    run_id = f"killtest-{os.getpid()}"
    proc, slave = _long_lockstep_run(out, run_id, cosim_env)
    try:
        t_kill = time.time()
        os.kill(slave[0], signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=30)
        elapsed = time.time() - t_kill
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 2, stderr
    assert "node 'slave' vanished" in stderr and "Traceback" not in stderr
    assert elapsed < 6.0  # detected within a second; the rest is shutdown and the trace merge
    assert wait_for(lambda: node_pids(run_id) == [], seconds=10)  # no process left behind
    info = trace_info(out)
    assert info.status == "incomplete" and info.readable_to_end
    assert info.channels["/plants/master"].count > 100


def stalling_scenario(write_scenario, *, stop_time: float, timeout: float, marker: str = ""):
    """A mass and, in its own process, a controller that hangs at t = 0.3 s (zero-delay links)."""
    return write_scenario(f"""
run: {{stop_time: {stop_time}, step: 0.001, mode: lockstep, timeout: {timeout}}}
plants:
  - {{name: mass, fmu: mass1d}}
controllers:
  - {{name: stall, type: fixture_controllers:StallAt, process: separate,
     parameters: {{t_stall: 0.3, unit: N, marker: "{marker}"}}}}
connections:
  - {{from: mass.F_b, to: stall.u}}
  - {{from: stall.y, to: mass.F}}
""")


@pytest.mark.slow    # about 9 s: it waits out the peers' timeout
def test_a_stuck_node_is_named_after_the_timeout(tmp_path, write_scenario, nodes_import_tests):
    path = stalling_scenario(write_scenario, stop_time=5.0, timeout=1.0)
    t0 = time.time()
    with pytest.raises(PeerError) as info:
        run(load_scenario(path), out=str(path.with_suffix(".mcap")))
    assert "'stall' is alive but stuck" in info.value.message()
    assert "t = 0.3" in info.value.message()
    assert time.time() - t0 < 20
    assert trace_info(path.with_suffix(".mcap")).status == "incomplete"


def test_a_controller_that_raises_in_its_node_is_reported_once_with_its_steps(tmp_path, write_scenario,
                                                                             cosim_env):
    # the node's error reaches the user as the inline one does: one message, its own fix once
    # (not the node's and the orchestrator's), and the trace keeps the steps done before it
    path = write_scenario("""
run: {stop_time: 1.0, step: 0.001, mode: lockstep}
plants:
  - {name: mass, fmu: mass1d}
controllers:
  - {name: fail, type: fixture_controllers:FailAt, parameters: {t_fail: 0.5}, process: separate}
connections:
  - {from: fail.y, to: mass.F}
""")
    out = tmp_path / "f.mcap"
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(path), "--out", str(out),
                           "--no-progress"], env=cosim_env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "controller failed on purpose" in proc.stderr and "Traceback" not in proc.stderr
    assert proc.stderr.count("fix:") == 1, proc.stderr
    info = trace_info(out)
    status = info.metadata["cosim.status"]
    assert info.status == "incomplete" and "fix:" not in status["message"]
    # the node did steps 0 .. 499; "steps" is what every process completed, and the mass (in the
    # orchestrator, behind the source it waits for) stopped wherever the fault reached it
    assert info.channels["/controllers/fail"].count == 500
    assert 0 <= int(status["steps"]) <= 500


@pytest.mark.slow    # about 8 s: a stuck peer first, then the Ctrl-C
def test_ctrl_c_while_waiting_for_a_stuck_peer_stops_at_once(tmp_path, write_scenario, cosim_env):
    # run.timeout is long: only the watchdog's periodic wake lets the blocked wait see the SIGINT
    marker = tmp_path / "stalled"
    path = stalling_scenario(write_scenario, stop_time=600.0, timeout=120.0, marker=str(marker))
    out = tmp_path / "c.mcap"
    run_id = f"ctrlc-{os.getpid()}"
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(path), "--out", str(out),
                             "--run", run_id, "--no-progress"], env=cosim_env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not marker.exists():
            time.sleep(0.05)
        assert marker.exists(), "the controller never stalled"
        # the controller hangs at t = 0.3 s; the orchestrator waits for its next sample
        t_int = time.time()
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=30)
        elapsed = time.time() - t_int
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    assert elapsed < 8.0  # the wait wakes within 0.1 s; the rest is stopping the node and the merge
    assert wait_for(lambda: node_pids(run_id) == [], seconds=10)
    info = trace_info(out)     # kept, with what both processes recorded, and not looking complete
    assert info.status == "interrupted" and info.readable_to_end
    assert info.channels["/plants/mass"].count > 100


def _run_with_a_remote_slave(out: Path, cosim_env, node_extra: list[str] = ()):
    """cosim run --remote slave, then the printed cosim node command (plus node_extra); both results."""
    import shlex

    orch = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(TELEOP), "--out", str(out),
                             "--set", "run.mode=lockstep", "--set", "run.stop_time=0.5", "--remote", "slave",
                             "--no-progress"], env=cosim_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        assert "waiting for node 'slave'" in orch.stderr.readline()
        cmd = shlex.split(orch.stderr.readline())
        assert cmd[:2] == ["cosim", "node"] and "run.stop_time=0.5" in cmd and "--connect" in cmd
        node = subprocess.run([sys.executable, "-m", "cosim.cli", *cmd[1:], *node_extra], env=cosim_env,
                              capture_output=True, text=True, timeout=120)
        stdout, stderr = orch.communicate(timeout=90)
    finally:
        if orch.poll() is None:
            orch.kill()
    return node, orch.returncode, stderr


def test_a_remote_station_started_with_the_printed_command_joins_the_run(tmp_path, cosim_env):
    # the two-host set-up of docs/distributed.md on one host: cosim run --remote prints the
    # cosim node command (with the run's --set overrides), which is run as printed
    out = tmp_path / "r.mcap"
    node, returncode, stderr = _run_with_a_remote_slave(out, cosim_env)
    assert node.returncode == 0, node.stderr
    assert returncode == 0, stderr
    info = trace_info(out)
    assert info.status == "complete" and info.channels["/plants/slave"].count == 501


def test_a_node_whose_part_of_the_trace_never_arrives_leaves_it_incomplete(tmp_path, cosim_env):
    # Found: a node that recorded nothing (here started by hand with --no-record) left a
    # trace without its channels marked complete, with only a log warning.
    out = tmp_path / "r.mcap"
    node, returncode, stderr = _run_with_a_remote_slave(out, cosim_env, ["--no-record"])
    assert node.returncode == 0, node.stderr
    assert returncode == 2, stderr
    assert "'slave' did not send its part of the trace" in stderr and "Traceback" not in stderr, stderr
    info = trace_info(out)
    assert info.status == "incomplete" and "/plants/slave" not in info.channels
    assert info.channels["/plants/master"].count == 501


def test_a_peer_that_never_appears_fails_clearly(tmp_path, monkeypatch):
    monkeypatch.setenv(SECRET_ENV, new_secret())     # --remote needs the run's secret given
    sc = load_scenario(TELEOP, overrides=["run.mode=lockstep", "run.startup_timeout=2.0"])
    t0 = time.time()
    with pytest.raises(PeerError) as info:
        run(sc, out=str(tmp_path / "n.mcap"), remote=["slave"])
    # the remote slave is never started; the spawned master may not be ready within 2 s on a
    # loaded machine either, and is then named too
    assert re.search(r"node\(s\) (master, )?slave did not appear within 2 s", info.value.message())
    assert "cosim node" in info.value.message()
    assert time.time() - t0 < 30


@pytest.mark.slow    # about 6 s: two distributed runs side by side
def test_two_runs_at_once_do_not_mix(tmp_path, cosim_env):
    outs = [tmp_path / "a.mcap", tmp_path / "b.mcap"]
    delays = ["0.005", "0.02"]
    procs = [subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(TELEOP), "--out", str(o),
                               "--set", "run.mode=lockstep", "--set", "run.stop_time=1.0",
                               "--set", f"connections[0].delay={d}", "--set", f"connections[1].delay={d}",
                               "--no-progress"], env=cosim_env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True) for o, d in zip(outs, delays)]
    for p in procs:
        assert p.wait(timeout=120) == 0, p.stderr.read()
    for o, d in zip(outs, delays):
        ref = tmp_path / f"ref{d}.mcap"
        run(load_scenario(TELEOP, overrides=["run.stop_time=1.0", f"connections[0].delay={d}",
                                             f"connections[1].delay={d}"]), out=str(ref))
        assert payloads(o) == payloads(ref)


def test_profile_of_a_lockstep_run_has_every_node_and_its_transport(tmp_path):
    from cosim.profile import Profile, format_profile

    prof = Profile()
    res = run(load_scenario(TELEOP, overrides=["run.stop_time=0.2", "run.mode=lockstep"]),
              out=str(tmp_path / "p.mcap"), profile=prof)
    assert res.status == "complete" and set(res.profiles) == {"master", "slave"}
    for node, p in res.profiles.items():
        assert {"transport send", "transport wait", "plants", "recording"} <= set(p["loop"]), (node, p["loop"])
        assert p["steps"] == 200 and "transport: READY until START" in p["startup"]
        assert format_profile(node, p)[0].startswith(f"profile {node}: start-up")


def test_profile_of_a_realtime_run_counts_the_wait_for_t0_as_start_up(tmp_path):
    # step 0 runs at START, then each station waits for t0, 0.5 s after START: that wait is
    # set-up, not pacing (it made "pace" 1.1 ms a step of a 1 ms step, and the loop 2.5 s for 2 s)
    from cosim.profile import Profile, format_profile

    prof = Profile()
    res = run(load_scenario(TELEOP, overrides=["run.stop_time=0.2", "run.mode=realtime"]),
              out=str(tmp_path / "p.mcap"), profile=prof)
    assert res.status in ("complete", "late"), res.message
    margin = _START_MARGIN_NS * 1e-9
    for node, p in res.profiles.items():
        assert 0 < p["startup"]["realtime: wait for the common start t0"] < margin, (node, p["startup"])
        # the pacer sleeps at most until each step's due time, t0 + k h: at most the run's 0.2 s
        assert p["loop"]["pace"] < 0.2 + 0.05 and p["loop_wall"] < 0.2 + margin / 2, (node, p)
    assert format_profile("orchestrator", prof.as_dict())[-1] == (
        "profile orchestrator: no step loop (this process runs no plant or controller)")


def test_a_node_that_sees_a_peer_vanish_before_start_reports_the_orchestrators_stop_that_follows():
    """The orchestrator stops its own nodes when a remote one loaded another scenario; the remote
    node may see their liveliness tokens go before the STOP saying why arrives (another path):
    it waits for that STOP (up to 1 s) and reports it, not "node 'master' vanished"."""
    from cosim.node import ORCHESTRATOR, _why_stopped_before_start

    class Net:      # the three fields of cosim.node.Network the choice reads
        def __init__(self, lost_peer):
            self.cond, self.lost_peer = threading.Condition(), lost_peer
            self.fault = f"node {lost_peer!r} vanished (its liveliness token is gone)"

    def stop_arrives(net, heard):      # as run_node's on_control: the text, then set_fault's notify
        heard.append("node 'slave' loaded another scenario")
        with net.cond:
            net.cond.notify_all()

    heard, lost, net = [], threading.Event(), Net("master")
    threading.Timer(0.2, stop_arrives, args=(net, heard)).start()
    t0 = time.monotonic()
    assert _why_stopped_before_start(net, heard, lost) == \
        "stopped by the orchestrator: node 'slave' loaded another scenario"
    assert 0.15 < time.monotonic() - t0 < 1.0
    # no STOP comes: the vanishing is the reason, after the wait; the orchestrator itself lost: at once
    assert _why_stopped_before_start(Net("master"), [], lost) == "node 'master' vanished (its liveliness token is gone)"
    t0 = time.monotonic()
    assert "vanished" in _why_stopped_before_start(Net(ORCHESTRATOR), [], lost)
    lost.set()
    assert "vanished" in _why_stopped_before_start(Net("master"), [], lost)
    assert time.monotonic() - t0 < 0.5


def test_a_node_with_other_overrides_stops_the_run_before_it_starts_naming_the_fields(tmp_path, cosim_env):
    # issue 11 item 4: host B given another run.stop_time and delay than host A. The digests differ
    # at READY: the run stops at once (not after run.timeout), both sides name both fields
    out = tmp_path / "r.mcap"
    t0 = time.monotonic()
    node, returncode, stderr = _run_with_a_remote_slave(
        out, cosim_env, ["--set", "run.stop_time=0.3", "--set", "connections[0].delay=0.01"])
    assert time.monotonic() - t0 < 60
    assert returncode == 2 and node.returncode == 2, (stderr, node.stderr)
    for text in (stderr, node.stderr):
        assert "node 'slave' loaded another scenario than this process" in text, text
        assert "run.stop_time: 0.5 here, 0.3 on 'slave'" in text, text
        assert "connections[0].delay: 0.005 here, 0.01 on 'slave'" in text, text
        assert "fix: give cosim node the same scenario and the same --set overrides" in text
        assert "Traceback" not in text


def test_a_node_says_what_it_waits_for_and_fails_with_the_fix(tmp_path, cosim_env):
    # a node given a run id nobody runs: it says it is connected and listening, that it waits
    # for that run's orchestrator, then fails after run.startup_timeout with the fix (exit 2)
    from cosim import transport as T

    session = T.open_session(secret=cosim_env[SECRET_ENV])     # a process of no run, with the node's secret
    try:
        node = subprocess.run([sys.executable, "-m", "cosim.cli", "node", str(TELEOP), "--station", "slave",
                               "--run", "nobody-runs-this", "--connect", T.listening_endpoints(session)[0],
                               "--set", "run.mode=lockstep", "--set", "run.startup_timeout=1"],
                              env=cosim_env, capture_output=True, text=True, timeout=60)
    finally:
        session.close()
    err = node.stderr
    assert node.returncode == 2, err
    assert re.search(r"cosim node slave: connected to tcp/127\.0\.0\.1:\d+; listening on tcp/127\.0\.0\.1:\d+", err)
    assert "cosim node slave: waiting for the orchestrator of run 'nobody-runs-this'" in err
    assert "error: node 'slave': no orchestrator of run 'nobody-runs-this' appeared within 1 s" in err
    assert "fix: start `cosim run ... --remote slave` first" in err and "Traceback" not in err


def test_differing_fields_names_every_path_with_both_values():
    from cosim.node import differing_fields

    a = "run: {stop_time: 5, step: 0.001}\nconnections:\n  - {from: a.x, to: b.u, delay: 0.005}\n"
    b = "run: {stop_time: 3, step: 0.001}\nconnections:\n  - {from: a.x, to: b.u}\n"
    assert differing_fields(a, b) == ["connections[0].delay: 0.005 here, (not set) there",
                                      "run.stop_time: 5 here, 3 there"]
    assert differing_fields(a, a) == []


def test_clock_offsets_beyond_half_the_round_trip_are_corrected_and_above_1_ms_warned_in_realtime():
    from cosim.node import CLOCK_WARN_NS, _clock_offsets

    ready = {"slave": {"clock_offset_ns": 3_000_000, "clock_rtt_ns": 400_000},     # 3 ms ahead
             "master": {"clock_offset_ns": -50_000, "clock_rtt_ns": 400_000},      # within its round trip
             "aob": {}}                                                            # never measured
    for mode, warned in (("realtime", True), ("lockstep", False)):
        said = []
        sc = load_scenario(TELEOP, overrides=[f"run.mode={mode}"])
        clocks, offsets = _clock_offsets(sc, ready, warn=said.append)
        assert clocks == {"master": (-50_000, 400_000), "slave": (3_000_000, 400_000)}
        assert offsets == {"slave": 3_000_000}
        assert CLOCK_WARN_NS == 1_000_000
        assert len(said) == int(warned)
        if warned:
            assert "the clock of node 'slave' is +3 ms off this host's" in said[0] and "NTP or PTP" in said[0]


def test_sigterm_to_the_orchestrator_stops_the_nodes_and_keeps_their_parts(tmp_path, cosim_env):
    # SIGTERM (timeout, systemd, Slurm, docker) to the cosim run PID alone: it used to end with
    # no trace at all, and a SIGINT to the PID with a trace without the nodes' channels (STOP
    # went out only after the grace period, so no node had reported). Now STOP goes out at
    # once, the nodes stop and report, and their parts up to where they stopped are merged.
    out = tmp_path / "t.mcap"
    run_id = f"sigterm-{os.getpid()}"
    proc, _ = _long_lockstep_run(out, run_id, cosim_env)
    try:
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, stderr
    assert "interrupted by SIGTERM" in stderr and "Traceback" not in stderr
    assert wait_for(lambda: node_pids(run_id) == [], seconds=10)
    info = trace_info(out)
    assert info.status == "interrupted" and info.readable_to_end
    assert info.metadata["cosim.status"]["message"] == "interrupted by SIGTERM"
    # both stations' channels, every step each finished
    for topic in ("/plants/master", "/plants/slave"):
        assert info.channels[topic].count > 100, topic
