"""What cosim promises when a run is stopped or one of its processes dies (issue 12 item 1).

docs/faults.md lists the promises and names these tests. Real `cosim run` and `cosim
node` processes over Zenoh on loopback, real signals, real MCAP files read back with the
mcap library. The deadlines allow a loaded machine (2 cores, two CPU hogs); every wait is
for an event (a file growing, a process gone), never a fixed sleep.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT
from cosim.cli import main
from cosim.trace import TraceWriter, trace_info
from cosim.trace_merge import merge_parts, part_end_ns, parts_dir
from test_distributed import _run_with_a_remote_slave, node_pids, wait_for

TELEOP = ROOT / "scenarios" / "teleop_1dof.yaml"
SEED001 = ROOT / "scenarios" / "seed001_teleop_trocar.yaml"
ADMITTANCE = ROOT / "scenarios" / "admittance_1dof.yaml"
#: admittance_1dof with its controller in a process of its own
SEPARATE = ["--set", "controllers[0].process=separate"]


def messages(path) -> list[tuple[str, int, bytes]]:
    """(topic, log time, data) of every message, in log-time order, read with the mcap library."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=True)]


def write_part(path: Path, process: str, id_base: int, steps: int, *,
               compression: str = "zstd") -> list[tuple[str, int, bytes]]:
    """A part as a process of a run writes it: its own channel ids, chunks closed as it goes
    (a realtime process's are not compressed: `compression` "")."""
    w = TraceWriter(path, metadata={"h_ns": "1000000", "process": process}, id_base=id_base)
    w.compression = compression
    cid, layout = w.add_channel(f"/plants/{process}", ["x", "v"], [1, 1], ["m", "m/s"])
    written = []
    for k in range(steps):
        data = layout.pack((k * 1e-3, -k / 7))
        w.write(cid, k * 1_000_000, data, 0)
        written.append((f"/plants/{process}", k * 1_000_000, data))
    w.set_status("complete", steps=str(steps))
    w.close()
    return written


def private_tmp(out: Path) -> Path:
    """The temp folder of the run writing `out` (its TMPDIR): other runs on the machine do not write there.

    Earlier versions left each node's part in a temp folder ``cosim-<process>-*``.
    """
    return out.parent / "tmp"


def assert_kept(out: Path, status: str, topics, *, more_than: int = 200) -> None:
    """The trace reads to its end with this status and `more_than` messages on each topic; nothing left."""
    info = trace_info(out)
    assert info.status == status and info.readable_to_end
    for topic in topics:
        assert info.channels[topic].count > more_than, topic
    assert not parts_dir(out).exists()
    assert list(private_tmp(out).iterdir()) == [], "a process of the run left a temp file"


# ---------------------------------------------------------------------------
# merging and recovering parts (no processes)


def test_parts_are_merged_by_copying_their_chunks_and_read_back_whole(tmp_path):
    a = write_part(tmp_path / "p" / "orchestrator.mcap", "orchestrator", 0, 6000)
    b = write_part(tmp_path / "p" / "slave.mcap", "slave", 1000, 5000)
    status, parts = merge_parts({"orchestrator": tmp_path / "p" / "orchestrator.mcap",
                                 "slave": tmp_path / "p" / "slave.mcap"}, out=tmp_path / "m.mcap")
    assert status == "complete"
    assert sorted(messages(tmp_path / "m.mcap")) == sorted(a + b)
    got = messages(tmp_path / "m.mcap")
    assert [t for _, t, _ in got] == sorted(t for _, t, _ in got)     # mcap's reader merges the chunks in order
    # the chunks are the parts' own bytes: the merged file is their size plus one summary
    size = sum(os.path.getsize(tmp_path / "p" / f) for f in ("orchestrator.mcap", "slave.mcap"))
    assert os.path.getsize(tmp_path / "m.mcap") < size + 4096
    info = trace_info(tmp_path / "m.mcap")
    assert info.readable_to_end and info.channels["/plants/slave"].count == 5000


@pytest.mark.parametrize("cut", [False, True])
def test_a_realtime_parts_uncompressed_chunks_are_compressed_by_the_merge(tmp_path, cut):
    # a realtime station writes its chunks uncompressed (zstd did not fit its steps' slack);
    # the merged trace has every message of them, in zstd chunks, whether the part finished
    # or was cut by a kill (then indexed from its records)
    from mcap.reader import make_reader

    part = tmp_path / "p" / "slave.mcap"
    written = write_part(part, "slave", 1000, 6000, compression="")
    with open(part, "rb") as f:
        assert {c.compression for c in make_reader(f).get_summary().chunk_indexes} == {""}
    if cut:
        data = part.read_bytes()
        part.write_bytes(data[:len(data) // 2])
    status, _ = merge_parts({"slave": part}, out=tmp_path / "m.mcap")
    got = messages(tmp_path / "m.mcap")
    if cut:
        assert status != "complete" and 0 < len(got) < 6000 and got == sorted(written)[:len(got)]
    else:
        assert status == "complete" and got == sorted(written)
    with open(tmp_path / "m.mcap", "rb") as f:
        assert {c.compression for c in make_reader(f).get_summary().chunk_indexes} == {"zstd"}
    assert os.path.getsize(tmp_path / "m.mcap") < part.stat().st_size / 2    # compressed: not a copy
    assert trace_info(tmp_path / "m.mcap").readable_to_end


def test_the_chunk_index_records_the_writer_packs_are_mcaps_own(tmp_path):
    # TraceWriter packs each chunk's index as bytes (an object each would hold 110 MB for an hour)
    from mcap.records import ChunkIndex

    from cosim.trace import _record

    w = TraceWriter(tmp_path / "x.mcap", metadata={})
    w._index_chunk(5, 9, 100, 2000, {1: 2100, 1003: 2200}, 48, "zstd", 1900, 32768)
    assert bytes(w._chunk_index_records) == _record(ChunkIndex(
        message_start_time=5, message_end_time=9, chunk_start_offset=100, chunk_length=2000,
        message_index_offsets={1: 2100, 1003: 2200}, message_index_length=48, compression="zstd",
        compressed_size=1900, uncompressed_size=32768))
    w.close()


def test_parts_that_share_channel_ids_are_refused(tmp_path):
    write_part(tmp_path / "a.mcap", "a", 0, 10)
    write_part(tmp_path / "b.mcap", "b", 0, 10)
    from cosim.errors import CosimError

    with pytest.raises(CosimError, match="both have channel id 1"):
        merge_parts({"a": tmp_path / "a.mcap", "b": tmp_path / "b.mcap"}, out=tmp_path / "m.mcap")
    assert not (tmp_path / "m.mcap").exists() and not list(tmp_path.glob("*.tmp"))


def test_a_part_cut_at_any_byte_is_recovered_up_to_its_last_whole_chunk(tmp_path, capsys):
    # a process killed by SIGKILL leaves its file cut wherever its last write stopped; the
    # recovered trace holds exactly the messages of the chunks before the cut, and is marked
    # incomplete: `cosim trace recover` never makes a killed run look complete
    src = tmp_path / "whole.mcap"
    written = write_part(src, "slave", 1000, 8000)
    data = src.read_bytes()
    other = write_part(tmp_path / "orch.mcap", "orchestrator", 0, 500)
    for cut in (len(data) // 3, len(data) // 2 + 17, len(data) - 40, 20):
        trace = tmp_path / f"cut{cut}.mcap"
        folder = parts_dir(trace)
        folder.mkdir()
        (folder / "slave.mcap").write_bytes(data[:cut])
        (folder / "orchestrator.mcap").write_bytes((tmp_path / "orch.mcap").read_bytes())
        assert main(["trace", "recover", str(trace)]) == 0
        out = capsys.readouterr().out
        assert "(incomplete)" in out and "unfinished (its process was killed)" in out
        assert not folder.exists()
        info = trace_info(trace)
        assert info.status == "incomplete" and info.readable_to_end
        assert "recovered from the parts a run left" in info.metadata["cosim.status"]["message"]
        merged = messages(trace)
        got = [m for m in merged if m[0] == "/plants/slave"]
        assert got == written[:len(got)]                      # a prefix, every message whole
        assert [m for m in merged if m[0] == "/plants/orchestrator"] == other
        if cut > len(data) // 3:
            assert len(got) > 1000


def test_trace_merge_and_recover_say_what_is_wrong_and_exit_2(tmp_path, capsys):
    assert main(["trace", "recover", str(tmp_path / "none.mcap")]) == 2
    assert "no parts of" in capsys.readouterr().err
    (tmp_path / "p").mkdir()
    assert main(["trace", "merge", str(tmp_path / "p"), "-o", str(tmp_path / "m.mcap")]) == 2
    assert "holds no part" in capsys.readouterr().err
    (tmp_path / "p" / "x.mcap").write_text("not a trace")
    assert main(["trace", "merge", str(tmp_path / "p"), "-o", str(tmp_path / "m.mcap")]) == 2
    err = capsys.readouterr().err
    assert "x.mcap is not an MCAP file" in err and "Traceback" not in err
    write_part(tmp_path / "q" / "orchestrator.mcap", "orchestrator", 0, 100)
    assert main(["trace", "merge", str(tmp_path / "q"), "-o", str(tmp_path / "m.mcap")]) == 0
    assert trace_info(tmp_path / "m.mcap").status == "complete"
    assert (tmp_path / "q").is_dir()            # merge keeps the parts; recover removes them


def _merge_cli(folder: Path, out: Path, capsys) -> tuple[int, str]:
    rc = main(["trace", "merge", str(folder), "-o", str(out)])
    captured = capsys.readouterr()
    return rc, captured.out + captured.err


def test_a_part_whose_summary_does_not_parse_is_read_chunk_by_chunk_checked(tmp_path, capsys):
    # a part comes from another process, maybe another host: its bytes are checked, not trusted.
    # The summary's Channel record gets a topic that is not UTF-8: the chunks, each checked against
    # its CRC, still give every message, so nothing is lost
    written = write_part(tmp_path / "src.mcap", "slave", 1000, 3000)
    data = bytearray((tmp_path / "src.mcap").read_bytes())
    at = data.rindex(b"/plants/slave")            # the summary's copy of the Channel record
    data[at] = 0xff
    (tmp_path / "p").mkdir()
    (tmp_path / "p" / "slave.mcap").write_bytes(bytes(data))
    rc, text = _merge_cli(tmp_path / "p", tmp_path / "m.mcap", capsys)
    assert rc == 0 and "Traceback" not in text, text
    assert messages(tmp_path / "m.mcap") == written
    assert trace_info(tmp_path / "m.mcap").readable_to_end


def test_a_part_chunk_without_a_crc_is_taken_as_the_mcap_spec_says(tmp_path, capsys):
    # a Chunk's uncompressed_crc of 0 means "no CRC" (MCAP spec): a part read chunk by chunk (its
    # summary damaged) with every chunk's CRC zeroed still gives every message; before the merge
    # shared the readers' chunk check (`cosim.trace.chunk_records`) it called such a part damaged
    from mcap.reader import make_reader

    written = write_part(tmp_path / "src.mcap", "slave", 1000, 3000)
    with open(tmp_path / "src.mcap", "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    data = bytearray((tmp_path / "src.mcap").read_bytes())
    for ci in chunks:       # opcode, record length, start, end and uncompressed size come first
        data[ci.chunk_start_offset + 33:ci.chunk_start_offset + 37] = bytes(4)
    data[data.rindex(b"/plants/slave")] = 0xff
    (tmp_path / "p").mkdir()
    (tmp_path / "p" / "slave.mcap").write_bytes(bytes(data))
    rc, text = _merge_cli(tmp_path / "p", tmp_path / "m.mcap", capsys)
    assert rc == 0 and "damaged" not in text, text
    assert messages(tmp_path / "m.mcap") == written


def test_a_finished_part_with_a_bad_chunk_is_kept_up_to_it_and_never_complete(tmp_path, capsys):
    # summary damaged and a chunk's compressed bytes changed: the part is read chunk by chunk and
    # ends before the chunk that fails its check; the merged trace says so and is not complete
    from mcap.reader import make_reader

    written = write_part(tmp_path / "src.mcap", "slave", 1000, 3000)
    with open(tmp_path / "src.mcap", "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) >= 2
    last = chunks[-1]
    data = bytearray((tmp_path / "src.mcap").read_bytes())
    data[data.rindex(b"/plants/slave")] = 0xff
    data[last.chunk_start_offset + last.chunk_length - 10] ^= 0x55     # the last chunk's compressed data
    (tmp_path / "p").mkdir()
    (tmp_path / "p" / "slave.mcap").write_bytes(bytes(data))
    rc, text = _merge_cli(tmp_path / "p", tmp_path / "m.mcap", capsys)
    assert rc == 0 and "damaged (a chunk fails its check" in text, text
    got = messages(tmp_path / "m.mcap")
    assert 0 < len(got) < len(written) and got == written[:len(got)]      # a prefix, every message whole
    info = trace_info(tmp_path / "m.mcap")
    assert info.status == "incomplete" and "damaged" in info.metadata["cosim.status"]["message"]


@pytest.mark.parametrize("find, replace, fragment", [
    (b"cosim.status", None, "a Metadata record that does not parse"),      # the status record's name
    (b"1000000", b"1000(00", "h_ns = '1000(00', not a whole number"),     # the cosim record's step
])
def test_a_part_record_that_does_not_parse_is_one_message_and_no_trace(tmp_path, capsys, find, replace,
                                                                        fragment):
    write_part(tmp_path / "src.mcap", "orchestrator", 0, 500)
    data = bytearray((tmp_path / "src.mcap").read_bytes())
    at = data.index(find)
    if replace is None:
        data[at] = 0xff                           # not UTF-8
    else:
        data[at:at + len(find)] = replace
    (tmp_path / "p").mkdir()
    (tmp_path / "p" / "orchestrator.mcap").write_bytes(bytes(data))
    rc, text = _merge_cli(tmp_path / "p", tmp_path / "m.mcap", capsys)
    assert rc == 2 and fragment in text and "Traceback" not in text, text
    assert not (tmp_path / "m.mcap").exists() and not list(tmp_path.glob("*.tmp"))
    assert (tmp_path / "p" / "orchestrator.mcap").read_bytes() == data    # the part is left as it was


def test_a_part_of_any_changed_bytes_merges_or_is_refused_in_one_message(tmp_path, capsys):
    from byte_mutations import mutations

    write_part(tmp_path / "src.mcap", "slave", 1000, 3000)
    outcomes = set()
    for trial, d in enumerate(mutations((tmp_path / "src.mcap").read_bytes(), 60, seed=7)):
        folder = tmp_path / f"p{trial}"
        folder.mkdir()
        (folder / "slave.mcap").write_bytes(d)
        out = tmp_path / f"m{trial}.mcap"
        rc, text = _merge_cli(folder, out, capsys)
        assert rc in (0, 2) and "Traceback" not in text, (trial, text)
        outcomes.add(rc)
        if rc == 0:
            rc, text = main(["trace", "info", str(out)]), capsys.readouterr()
            assert rc in (0, 2) and "Traceback" not in text.err, (trial, text)
        else:
            assert not out.exists()
    assert outcomes == {0, 2}       # both kinds occurred: the corpus reaches the refusing paths too


def test_a_part_written_on_another_host_is_fetched_in_slices_and_removed_there(tmp_path, cosim_env):
    # host B is simulated by a --part-dir the orchestrator does not see as its own folder:
    # the part goes over Zenoh, 1 MiB a reply, and host B's copy is removed once sent
    out, elsewhere = tmp_path / "r.mcap", tmp_path / "host_b" / "parts"
    node, returncode, stderr = _run_with_a_remote_slave(out, cosim_env, ["--part-dir", str(elsewhere)])
    assert node.returncode == 0 and returncode == 0, node.stderr + stderr
    assert re.search(r"sent its part of the trace \(\d+ bytes\) to the orchestrator; this host's copy removed",
                     node.stderr), node.stderr
    info = trace_info(out)
    assert info.status == "complete" and info.channels["/plants/slave"].count == 501
    assert not elsewhere.exists() and not parts_dir(out).exists()


# ---------------------------------------------------------------------------
# a node's start-up


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_node_given_an_address_where_nobody_answers_says_so_and_fails_after_the_startup_timeout(cosim_env):
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    t0 = time.time()
    node = subprocess.run([sys.executable, "-m", "cosim.cli", "node", str(TELEOP), "--station", "slave",
                           "--run", "nobody", "--connect", endpoint, "--set", "run.mode=lockstep",
                           "--set", "run.startup_timeout=2"], env=cosim_env, capture_output=True, text=True,
                          timeout=120)
    err = node.stderr
    assert node.returncode == 2, err
    assert f"cosim node slave: waiting for the orchestrator of run 'nobody' at {endpoint}: nobody answers" in err
    assert f"nobody answered at {endpoint} within 2 s (run.startup_timeout)" in err
    assert "Zenoh" not in err and "Traceback" not in err
    assert time.time() - t0 < 60     # 2 s and the interpreter's start-up, on a loaded machine


@pytest.mark.slow
def test_a_node_started_before_its_orchestrator_waits_for_it_and_joins(tmp_path, cosim_env):
    port = _free_port()
    run_id = f"early-{os.getpid()}"
    out = tmp_path / "e.mcap"
    common = ["--set", "run.mode=lockstep", "--set", "run.stop_time=0.5"]
    node = subprocess.Popen([sys.executable, "-m", "cosim.cli", "node", str(TELEOP), "--station", "slave",
                             "--run", run_id, "--connect", f"tcp/127.0.0.1:{port}", *common,
                             "--part-dir", str(parts_dir(out))],
                            env=cosim_env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        line = node.stderr.readline()      # the node says what it waits for before the orchestrator exists
        assert "waiting for the orchestrator of run" in line and "nobody answers there yet" in line, line
        orch = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(TELEOP), "--out", str(out), *common,
                               "--listen", f"tcp/127.0.0.1:{port}", "--remote", "slave", "--run", run_id,
                               "--no-progress"], env=cosim_env, capture_output=True, text=True, timeout=120)
        rest = node.communicate(timeout=60)[1]
    finally:
        if node.poll() is None:
            node.kill()
    assert orch.returncode == 0, orch.stderr
    assert node.returncode == 0, rest
    phases = [ln.split(": ", 1)[1].split(" ")[0] for ln in rest.splitlines() if ln.startswith("cosim node slave:")]
    assert {"connected", "ready;", "running", "finished:", "its"} <= set(phases), rest
    info = trace_info(out)
    assert info.status == "complete" and info.channels["/plants/slave"].count == 501
    assert not parts_dir(out).exists()


# ---------------------------------------------------------------------------
# kill -9 and signals, each process kind


def start_run(out: Path, run_id: str, cosim_env, *, scenario=TELEOP, mode="lockstep", extra=()) -> subprocess.Popen:
    """A long `cosim run` (600 s of simulated time), its parts growing in ``<out>.parts``, its TMPDIR its own."""
    private_tmp(out).mkdir(exist_ok=True)
    return subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(scenario), "--out", str(out),
                             "--set", f"run.mode={mode}", "--set", "run.stop_time=600", "--run", run_id,
                             "--no-progress", *extra], env={**cosim_env, "TMPDIR": str(private_tmp(out))},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_recording(out: Path, processes, proc: subprocess.Popen, *, seconds: float = 120,
                   past_ns: int = 200_000_000) -> None:
    """Wait until each process's part holds a closed chunk past `past_ns` (the run is under way)."""
    def recording():
        ends = [part_end_ns(parts_dir(out) / f"{p}.mcap") for p in processes]
        return all(e is not None and e >= past_ns for e in ends)

    if not wait_for(lambda: recording() or proc.poll() is not None, seconds=seconds) or proc.poll() is not None:
        proc.kill()
        raise AssertionError(f"the run recorded nothing in time: {proc.communicate()[1] if proc.poll() is not None else ''}")


def pid_of(run_id: str, station: str) -> int:
    pids = [p for p in node_pids(run_id) if station.encode() in Path(f"/proc/{p}/cmdline").read_bytes().split(b"\0")]
    assert pids, f"no {station} node process"
    return pids[0]


@pytest.mark.slow
def test_kill_9_of_the_orchestrator_leaves_readable_parts_that_recover_assembles(tmp_path, cosim_env):
    out = tmp_path / "k.mcap"
    run_id = f"kill-orch-{os.getpid()}"
    proc = start_run(out, run_id, cosim_env)
    wait_recording(out, ["master", "slave"], proc)
    proc.send_signal(signal.SIGKILL)
    t_kill = time.time()
    proc.wait(timeout=30)
    assert wait_for(lambda: node_pids(run_id) == [], seconds=10), "nodes outlived the orchestrator"
    gone_s = time.time() - t_kill
    assert gone_s < 5.0      # 2 s on an idle machine (the nodes watch its liveliness token)
    ends = {p: part_end_ns(parts_dir(out) / f"{p}.mcap") for p in ("master", "slave")}
    assert all(e is not None and e > 200_000_000 for e in ends.values()), ends
    assert not out.exists()
    r = subprocess.run([sys.executable, "-m", "cosim.cli", "trace", "recover", str(out)], env=cosim_env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert_kept(out, "incomplete", ("/plants/master", "/plants/slave"))


@pytest.mark.slow
@pytest.mark.parametrize("kind, station, scenario, extra, when", [
    # the orchestrator steps nothing of the teleop's two stations: the slave's part says how far it got;
    # it steps the admittance's plants itself: its own step is when the controller's node was lost
    ("station", "slave", TELEOP, (), r"\("),
    ("separate controller", "adm", ADMITTANCE, SEPARATE, r"at t = [0-9.]+ s \("),
])
def test_kill_9_of_a_node_names_it_with_the_time_and_merges_its_part(tmp_path, cosim_env, kind, station,
                                                                      scenario, extra, when):
    out = tmp_path / "n.mcap"
    run_id = f"kill-node-{os.getpid()}-{station}"
    proc = start_run(out, run_id, cosim_env, scenario=scenario, extra=extra)
    wait_recording(out, [station], proc)
    os.kill(pid_of(run_id, station), signal.SIGKILL)
    t_kill = time.time()
    stderr = proc.communicate(timeout=60)[1]
    elapsed = time.time() - t_kill
    assert proc.returncode == 2, stderr
    assert re.search(rf"node '{station}' vanished {when}.*its part of the trace up to t = [0-9.]+ s "
                     "is kept", stderr), stderr
    assert "Traceback" not in stderr and ".parts" not in stderr     # no message names a removed path
    assert elapsed < 15.0          # detected within 2 s; then the others' grace and the merge
    assert wait_for(lambda: node_pids(run_id) == [], seconds=10)
    info = trace_info(out)
    assert info.status == "incomplete" and info.readable_to_end
    assert any(t.endswith(f"/{station}") and c.count > 200 for t, c in info.channels.items()), \
        "the killed node's part up to its death is merged"
    assert not parts_dir(out).exists() and list(private_tmp(out).iterdir()) == []


@pytest.mark.slow
def test_kill_9_of_a_realtime_station_keeps_its_part_up_to_the_kill(tmp_path, cosim_env):
    # seed 001's slave at h = 0.7 ms never had the slack to compress a chunk, so until 2974bb0
    # it closed none before the run's end: killed, its whole part was lost (no /plants/robot)
    out = tmp_path / "rt.mcap"
    run_id = f"kill-rt-{os.getpid()}"
    proc = start_run(out, run_id, cosim_env, scenario=SEED001, mode="realtime",
                     extra=("--set", "run.stop_time=600.0001"))    # a whole number of 0.7 ms steps
    wait_recording(out, ["slave"], proc, past_ns=1_000_000_000)
    os.kill(pid_of(run_id, "slave"), signal.SIGKILL)
    stderr = proc.communicate(timeout=60)[1]
    assert proc.returncode == 2, stderr
    assert "node 'slave' vanished" in stderr and "is kept" in stderr, stderr
    info = trace_info(out)
    assert info.status == "incomplete" and info.readable_to_end
    assert info.channels["/plants/robot"].count > 1000          # the slave's steps up to its kill
    assert not parts_dir(out).exists()


def _mass1d_with_a_bug(tmp_path, private_mass1d, function: str, condition: str = "1") -> Path:
    """mass1d with a bug on purpose, a NULL write at the start of `function` (the line that opens it)
    when `condition` holds: a third-party FMU's crash."""
    import shutil

    import cosim.build as build

    model = private_mass1d / "mass1d" / "sources" / "model.c"
    text = model.read_text()
    assert function in text
    model.write_text(text.replace(function, function + f"\n    if ({condition}) {{ volatile int *bad = 0; *bad = 1; }}",
                                  1))
    fmu = tmp_path / "crashy.fmu"
    shutil.copy(build.build_fmu("mass1d").fmu_path, fmu)
    return fmu


@pytest.fixture
def crashy_fmu(tmp_path, private_mass1d):
    """mass1d that crashes in doStep from t = 3 s."""
    return _mass1d_with_a_bug(tmp_path, private_mass1d, "int model_step(ModelInstance *m, double h) {",
                              "m->time >= 3.0")


CRASH_REPORT = ("plant 'crashy' crashed (SIGSEGV) in its FMU, doStep, in the step from t = 3 s: the process "
                "ends here")


def test_a_plant_fmu_that_crashes_is_named_with_its_call_and_time_and_the_trace_kept(tmp_path, cosim_env,
                                                                                      crashy_fmu):
    # a third-party FMU may crash: the process cannot go on, but the user is told which plant, in which
    # call and when (cosim/_crash.c), and where what was recorded is; the trace reads up to its last
    # closed chunk and says unfinished, not complete
    from cosim.trace import read_trace

    scenario = tmp_path / "c.yaml"
    scenario.write_text("run: {stop_time: 60.0, step: 0.001}\nplants:\n  - {name: crashy, fmu: crashy.fmu}\n")
    out = tmp_path / "c.mcap"
    r = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(scenario), "--out", str(out), "--no-progress"],
                       env=cosim_env, capture_output=True, text=True, timeout=120)
    assert r.returncode == -signal.SIGSEGV, r.stderr      # it ends by its signal, as it would have
    assert (f"error: {CRASH_REPORT}; its trace up to the last closed chunk is kept: cosim trace info {out}"
            in r.stderr), r.stderr
    assert "fix: the FMU has a bug" in r.stderr
    assert trace_info(out).status == "unfinished"
    times = [t for _, t, _ in read_trace(out, topics=["/plants/crashy"])]
    assert 100 < len(times) <= 3001 and times == [k * 1_000_000 for k in range(len(times))]    # a prefix


def test_a_plant_fmu_that_crashes_in_a_node_is_named_by_the_orchestrator(tmp_path, cosim_env, crashy_fmu):
    # the same crash in a station's process: the orchestrator sees its token go, and the message (and the
    # trace's status record) adds how the process ended and its crash report
    scenario = tmp_path / "c.yaml"
    scenario.write_text("run: {stop_time: 60.0, step: 0.001}\nplants:\n  - {name: crashy, fmu: crashy.fmu}\n"
                        "  - {name: other, fmu: mass1d}\nstations: {a: [crashy], b: [other]}\n")
    out = tmp_path / "c.mcap"
    r = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(scenario), "--out", str(out), "--no-progress",
                        "--set", "run.mode=lockstep"], env=cosim_env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "node 'a' vanished" in r.stderr and f"the process ended by SIGSEGV: {CRASH_REPORT}" in r.stderr, r.stderr
    info = trace_info(out)
    assert info.status == "incomplete" and CRASH_REPORT in info.metadata["cosim.status"]["message"]


def _run_crashing_controller(tmp_path, cosim_env, parameters: str):
    """`cosim run` of a mass with controller 'boom' (fixture CrashAt with `parameters`), 60 s: the result
    and the trace path."""
    scenario = tmp_path / "c.yaml"
    scenario.write_text("run: {stop_time: 60.0, step: 0.001}\nplants:\n  - {name: m, fmu: mass1d}\n"
                        "controllers:\n  - {name: boom, type: 'fixture_controllers:CrashAt', "
                        f"parameters: {parameters}}}\n")
    out = tmp_path / "c.mcap"
    r = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(scenario), "--out", str(out), "--no-progress"],
                       env=cosim_env, capture_output=True, text=True, timeout=120)
    assert r.returncode == -signal.SIGSEGV, r.stderr
    return r, out


def test_a_controller_that_crashes_is_named_with_its_time_and_the_trace_kept(tmp_path, cosim_env):
    # a crash in a controller's step (its C helper, or a library it calls) ends the process as a
    # plant's does, and is named the same way: which controller, when, and where the trace is
    r, out = _run_crashing_controller(tmp_path, cosim_env, "{t_crash: 2.5}")
    assert ("error: controller 'boom' crashed (SIGSEGV) in its step at t = 2.5 s: the process ends here; its trace "
            f"up to the last closed chunk is kept: cosim trace info {out}") in r.stderr, r.stderr
    assert "fix: the controller, or a library it calls, has a bug" in r.stderr
    assert trace_info(out).status == "unfinished"


def test_a_controller_that_crashes_in_its_reset_is_named(tmp_path, cosim_env):
    # reset runs before the loop (a design, a library's solver): a crash there names the controller
    # and its reset, and leaves no trace that looks complete
    r, out = _run_crashing_controller(tmp_path, cosim_env, "{in_reset: true}")
    assert "error: controller 'boom' crashed (SIGSEGV) in its reset: the process ends here\n" in r.stderr, r.stderr
    assert "fix: the controller, or a library it calls, has a bug" in r.stderr
    assert not out.exists() or trace_info(out).status != "complete"


@pytest.mark.parametrize("function, call, status", [
    ("int model_init(ModelInstance *m) {", "exitInitializationMode", None),  # the common FMI layer's model_init
    ("void model_free(ModelInstance *m) {", "freeInstance", "complete"),      # after the trace was finished
])
def test_a_plant_fmu_that_crashes_outside_the_step_loop_is_named_with_its_call(tmp_path, cosim_env,
                                                                             private_mass1d, function, call, status):
    # the calls made through fmpy (instantiation, initialisation, start values, terminate, free) are
    # named as the step loop's are: which plant, which call; the process still ends by its signal
    _mass1d_with_a_bug(tmp_path, private_mass1d, function)
    scenario = tmp_path / "c.yaml"
    scenario.write_text("run: {stop_time: 0.05, step: 0.001}\nplants:\n  - {name: crashy, fmu: crashy.fmu}\n")
    out = tmp_path / "c.mcap"
    r = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(scenario), "--out", str(out), "--no-progress"],
                       env=cosim_env, capture_output=True, text=True, timeout=120)
    assert r.returncode == -signal.SIGSEGV, r.stderr
    assert f"error: plant 'crashy' crashed (SIGSEGV) in its FMU, {call}: the process ends here\n" in r.stderr, r.stderr
    assert "fix: the FMU has a bug" in r.stderr
    if status is None:        # before step 0: no trace, or none that looks complete
        assert not out.exists() or trace_info(out).status != "complete"
    else:
        assert trace_info(out).status == status


def _interrupted_lockstep_teleop(out: Path, fired: list, where: str):
    """Run the teleop in lockstep into `out` with an interrupt injected (`fired` gets its time when it
    fires); check that STOP went out and every part was merged into an `interrupted` trace; its info."""
    from cosim.errors import Interrupted
    from cosim.runner import run
    from cosim.scenario import load_scenario

    try:
        with pytest.raises(Interrupted, match="interrupted"):
            run(load_scenario(TELEOP, overrides=["run.mode=lockstep", "run.stop_time=600"]), out=str(out))
    except KeyboardInterrupt:       # not pytest's own: that would end the session
        pytest.fail(f"the interrupt {where} left the run: no STOP, no merge")
    assert fired, "the injected interrupt never fired"
    assert time.monotonic() - fired[0] < 30.0          # STOP went out: no node ran on to its timeout
    info = trace_info(out)
    assert info.status == "interrupted" and info.readable_to_end and not parts_dir(out).exists()
    return info


def test_a_stop_signal_between_the_orchestrators_waits_still_stops_the_nodes_and_merges(tmp_path, monkeypatch):
    # a signal lands in the orchestrator's wait loop mostly in its 50 ms waits, but now and then in the
    # few lines between them: there too it must send STOP and merge the parts. Injected: the loop's
    # check of its node processes (Popen.poll, in the main thread) raises the KeyboardInterrupt once,
    # when both stations have recorded past 0.2 s
    import threading

    out = tmp_path / "s.mcap"
    real_poll, fired = subprocess.Popen.poll, []

    def poll(self):
        if not fired and threading.current_thread() is threading.main_thread():
            ends = [part_end_ns(parts_dir(out) / f"{p}.mcap") for p in ("master", "slave")]
            if all(e is not None and e >= 200_000_000 for e in ends):
                fired.append(time.monotonic())
                raise KeyboardInterrupt
        return real_poll(self)

    monkeypatch.setattr(subprocess.Popen, "poll", poll)
    info = _interrupted_lockstep_teleop(out, fired, "in the orchestrator's wait loop")
    for topic in ("/plants/master", "/plants/slave"):
        assert info.channels[topic].count > 200, topic


def test_a_stop_signal_just_after_start_still_stops_the_nodes_and_merges(tmp_path, monkeypatch):
    # the few lines between the orchestrator's START and its wait loop: a signal there is a fault like
    # one in the wait (STOP, parts merged), not a KeyboardInterrupt out of the run that leaves the nodes
    # to _stop's SIGTERM and the parts unmerged. Injected where the orchestrator takes its own part,
    # right after START
    import cosim.node as node

    real_part_of, fired = node.part_of, []

    def part_of(scenario, node_of, name):
        if name == node.ORCHESTRATOR and not fired:
            fired.append(time.monotonic())
            raise KeyboardInterrupt
        return real_part_of(scenario, node_of, name)

    monkeypatch.setattr(node, "part_of", part_of)
    _interrupted_lockstep_teleop(tmp_path / "s.mcap", fired, "after START")


def test_the_first_stop_signal_a_process_receives_is_the_one_it_exits_with():
    # the orchestrator stopped by Ctrl-C exits 130 whatever follows: a node's SIGTERM it hears of (a node
    # that `_stop` had to terminate), or a second signal of its own; a node's counts when it got none
    code = """
import os, signal
from cosim import stops
stops.install()
stops.note(signal.SIGHUP)
first = stops.stop_signal()
try:
    signal.raise_signal(signal.SIGINT)
except KeyboardInterrupt:
    pass
stops.note(signal.SIGTERM)
try:
    signal.raise_signal(signal.SIGTERM)
except KeyboardInterrupt:
    pass
print(int(first), stops.stop_signal(), stops.exit_code())
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.stdout.split() == [str(int(signal.SIGHUP)), str(int(signal.SIGINT)), "130"], out.stderr


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_signal_to_the_orchestrator_stops_the_run_with_every_part_kept(tmp_path, cosim_env, sig, mode):
    out = tmp_path / "s.mcap"
    run_id = f"sig-{os.getpid()}-{sig}-{mode}"
    proc = start_run(out, run_id, cosim_env, mode=mode)
    # realtime records in its steps' slack, seconds behind on a loaded machine, where
    # teleop_1dof diverges after a few seconds of missed deadlines: stop it at its first chunk
    realtime = mode == "realtime"
    wait_recording(out, ["master", "slave"], proc, past_ns=0 if realtime else 200_000_000)
    proc.send_signal(sig)
    t_sig = time.time()
    stderr = proc.communicate(timeout=60)[1]
    assert time.time() - t_sig < 10.0, stderr      # 1 s on an idle machine
    assert proc.returncode == 128 + sig, stderr
    assert "Traceback" not in stderr
    assert wait_for(lambda: node_pids(run_id) == [], seconds=10)
    assert_kept(out, "interrupted", ("/plants/master", "/plants/slave"), more_than=20 if realtime else 200)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_to_a_node_stops_the_run_naming_the_node_with_its_part_kept(tmp_path, cosim_env, sig):
    out = tmp_path / "s.mcap"
    run_id = f"signode-{os.getpid()}-{sig}"
    proc = start_run(out, run_id, cosim_env)
    wait_recording(out, ["slave"], proc)
    os.kill(pid_of(run_id, "slave"), sig)
    stderr = proc.communicate(timeout=60)[1]
    assert proc.returncode == 128 + sig, stderr
    assert re.search(rf"node 'slave': node 'slave' at t = [0-9.]+ s: interrupted by "
                     rf"{'the user' if sig == signal.SIGINT else 'SIGTERM'}", stderr), stderr
    assert wait_for(lambda: node_pids(run_id) == [], seconds=10)
    assert_kept(out, "interrupted", ("/plants/master", "/plants/slave"))


# ---------------------------------------------------------------------------
# a part fetched from another host as it grows (the replies are untrusted)


class _Answers:
    """A queryable on a node's trace key that answers each query with the next scripted reply."""

    def __init__(self, session, key: str, script) -> None:
        self.script = list(script)
        self.queryable = session.declare_queryable(key, self.answer)

    def answer(self, query) -> None:
        import json

        if query.parameters.get("probe"):       # seen by the asker: not one of the scripted replies
            query.reply(query.key_expr, b"")
            return
        data, head = self.script.pop(0) if self.script else (b"", None)
        query.reply(query.key_expr, data, attachment=None if head is None else json.dumps(head).encode())


def wait_answerers(session, key: str, n: int) -> None:
    """Wait until `n` queryables (of `_Answers`) answer on `key` as seen from `session`."""
    import zenoh

    def seen() -> int:
        return sum(r.ok is not None for r in session.get(key + "?probe=1", timeout=2.0, target=zenoh.QueryTarget.ALL,
                                                         consolidation=zenoh.ConsolidationMode.NONE))
    assert wait_for(lambda: seen() == n, seconds=30), f"{n} answerers never seen on {key}"


def _head(offset, size, closed=False) -> dict:
    return {"offset": offset, "size": size, "closed": closed}


@pytest.mark.parametrize("case, script, forger, why", [
    ("a reply larger than the slice", [(b"x" * ((1 << 20) + 1), _head(0, (1 << 20) + 1))], False,
     r"holds 1048577 bytes, more than the 1048576 asked for"),
    ("bytes that are not contiguous", [(b"a" * 100, _head(0, 300)), (b"b" * 100, _head(150, 300))], False,
     r"starts at byte 150, where 100 was asked for: its bytes would not be contiguous"),
    ("a part that shrinks", [(b"a" * 100, _head(0, 300)), (b"b" * 10, _head(100, 120))], False,
     r"says the part is 120 bytes, where 300 were seen: a part only grows"),
    ("no offset, size and closed flag", [(b"a" * 100, _head(0, 100)), (b"b" * 10, None)], False,
     r"has no valid offset, size and closed flag"),
    ("a second session answering on the node's key", [(b"a" * 100, _head(0, 300))], True,
     r"came 2 times \(from 2 sessions\)"),
])
def test_a_reply_for_a_remote_part_that_the_node_would_not_send_is_refused_and_never_written(
        tmp_path, case, script, forger, why):
    # real Zenoh sessions on loopback: the orchestrator's `_PartFetcher`, the node's session
    # answering as scripted, and for one case another session answering on the node's key
    from cosim import transport as T
    from cosim.errors import PeerError
    from cosim.node import _PartFetcher

    orchestrator = T.open_session(listen=["tcp/127.0.0.1:0"])
    sessions = [T.open_session(connect=T.listening_endpoints(orchestrator)) for _ in range(1 + forger)]
    try:
        key = T.sample_key("fetch-test", "slave", "trace")
        answers = [_Answers(s, key, script if i == 0 else [(b"f" * 100, _head(0, 100))])
                   for i, s in enumerate(sessions)]
        refused: list[PeerError] = []
        dest = tmp_path / "slave.mcap"
        fetcher = _PartFetcher(orchestrator, "fetch-test", "slave", dest, {"zid": str(sessions[0].zid())},
                               on_refused=refused.append)
        wait_answerers(orchestrator, key, 1 + forger)
        while not refused and fetcher.got < 1 << 21:
            assert fetcher.fetch(timeout_s=5.0) or refused, "no answer"
        fetcher.halt()
        assert len(refused) == 1, case
        err = refused[0]
        assert re.search(r"a reply for the part of the trace of node 'slave' " + why + ".*: refused, nothing of it "
                         "written", err.what), err.what
        assert "the run's secret" in err.fix
        valid = b"".join(d for d, h in script[:-1]) if not forger else b""
        assert (dest.read_bytes() if dest.exists() else b"") == valid     # only what came before, never the refused
        del answers
    finally:
        for s in [*sessions, orchestrator]:
            s.close()


def test_a_reply_from_another_session_than_the_nodes_ready_is_refused(tmp_path):
    from cosim import transport as T
    from cosim.node import _PartFetcher

    orchestrator = T.open_session(listen=["tcp/127.0.0.1:0"])
    other = T.open_session(connect=T.listening_endpoints(orchestrator))
    try:
        answers = _Answers(other, T.sample_key("fetch-test", "slave", "trace"), [(b"a" * 10, _head(0, 10))])
        refused = []
        fetcher = _PartFetcher(orchestrator, "fetch-test", "slave", tmp_path / "slave.mcap",
                               {"zid": "0123456789abcdef"}, on_refused=refused.append)
        wait_answerers(orchestrator, T.sample_key("fetch-test", "slave", "trace"), 1)
        fetcher.fetch(timeout_s=5.0)
        fetcher.halt()
        assert refused and f"came from session {other.zid()}, not from the node's (0123456789abcdef" in refused[0].what
        assert not (tmp_path / "slave.mcap").exists()
        del answers
    finally:
        other.close()
        orchestrator.close()


def test_a_one_host_distributed_run_fetches_nothing_its_parts_are_in_place(tmp_path, nodes_import_tests):
    from cosim.runner import run
    from cosim.scenario import load_scenario

    res = run(load_scenario(TELEOP, overrides=["run.mode=lockstep", "run.stop_time=0.2"]), out=str(tmp_path / "o.mcap"))
    assert res.status == "complete", res.message
    assert not any("part_fetch" in k for k in res.info), res.info
    assert not any("part_fetch" in k for k in trace_info(tmp_path / "o.mcap").metadata["cosim.status"])
    assert not parts_dir(tmp_path / "o.mcap").exists()


def test_a_node_refuses_to_overwrite_its_part_of_an_earlier_run(tmp_path, cosim_env):
    # a node killed on its host keeps its copy there; the next node given that folder says so (exit 2)
    folder = tmp_path / "host_b"
    folder.mkdir()
    (folder / "slave.mcap").write_bytes(b"\x89MCAP0\r\n")
    node = subprocess.run([sys.executable, "-m", "cosim.cli", "node", str(TELEOP), "--station", "slave",
                           "--run", "earlier", "--set", "run.mode=lockstep", "--part-dir", str(folder)],
                          env=cosim_env, capture_output=True, text=True, timeout=120)
    assert node.returncode == 2, node.stderr
    assert f"{folder / 'slave.mcap'} is this node's part of an earlier run's trace" in node.stderr
    assert "fix: move it away or delete it" in node.stderr and "Traceback" not in node.stderr
    assert sorted(p.name for p in folder.iterdir()) == ["slave.mcap"]     # kept, and no marker left


def test_a_part_written_faster_than_a_slice_a_poll_is_fetched_without_waiting_between_full_slices(tmp_path):
    # 3.5 MiB already on disk, polls every 2 s: four replies, the last three at once after a
    # full slice (waiting a period for each would take 8 s), appended byte for byte
    from cosim import transport as T
    from cosim.node import _PartFetcher, _PartServer

    part = tmp_path / "node" / "slave.mcap"
    part.parent.mkdir()
    part.write_bytes(os.urandom(7 << 19))
    orchestrator = T.open_session(listen=["tcp/127.0.0.1:0"])
    node = T.open_session(connect=T.listening_endpoints(orchestrator))
    try:
        key = T.sample_key("fetch-test", "slave", "trace")
        server = _PartServer(part)
        queryable = node.declare_queryable(key, server.serve)
        dest = tmp_path / "orchestrator" / "slave.mcap"
        fetcher = _PartFetcher(orchestrator, "fetch-test", "slave", dest, {"zid": str(node.zid())},
                               on_refused=pytest.fail, period_s=2.0)
        t0 = time.monotonic()
        fetcher.start()
        assert wait_for(lambda: fetcher.got == 7 << 19, seconds=30)
        took = time.monotonic() - t0
        fetcher.halt()
        assert took < 6.0, took        # one period, then three replies at once (8 s: a period each)
        assert fetcher.replies == 4 and dest.read_bytes() == part.read_bytes()
        del queryable
    finally:
        node.close()
        orchestrator.close()
