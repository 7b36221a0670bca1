"""A delay study as a researcher does it from README.md and docs/: sweep, compare, export, read back.

Real runs of the project's scenarios (admittance_1dof: 5 000 steps in about 0.1 s), real MCAP
files read back with the mcap library; each test names the finding it guards.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap_ros2.decoder import DecoderFactory

from conftest import ROOT
from cosim.cli import main
from cosim.errors import CosimError
from cosim.sweep import parse_vary
from cosim.trace import trace_info

ADMITTANCE = ROOT / "scenarios" / "admittance_1dof.yaml"
QUICKSTART = ROOT / "scenarios" / "quickstart.yaml"


def _summary(folder) -> list[dict[str, str]]:
    with open(folder / "summary.csv", newline="") as f:
        return list(csv.DictReader(f))


# ----------------------------------------------------------------------------- sweeps

def test_sweep_writes_a_summary_csv_and_goes_on_past_diverged_and_failed_runs(tmp_path, capsys):
    # Found: no machine-readable summary; a run that failed (then: an FMU refusing M = -1, now
    # refused before any run: the next test) killed the whole sweep; a diverged run had no
    # metrics though its trace up to the stop is there. A run that fails in its worker (here the
    # admittance's reset: Md = M leaves no admittance inertia, eq. 13) is an error row.
    out = tmp_path / "sw"
    rc = main(["sweep", str(ADMITTANCE), "--vary", "controllers.adm.parameters.Md=1.0,5.0,2.0", "--signal", "mass.x",
               "--out-dir", str(out), "--jobs", "2"])
    captured = capsys.readouterr()
    assert rc == 2 and "Traceback" not in captured.err
    assert "1 of 3 runs failed" in captured.err and "Md must differ from M" in captured.out
    rows = _summary(out)
    assert [(r["controllers.adm.parameters.Md"], r["status"]) for r in rows] == [
        ("1.0", "diverged"), ("5.0", "complete"), ("2.0", "error")]
    diverged, complete = rows[0], rows[1]
    assert 0 < float(diverged["t_end"]) < 5.0 and "mass.x" in diverged["message"]
    # summarised up to the step it stopped at: mass.x left its 10 m limit there
    assert float(diverged["mass.x peak"]) > 1.0
    # eq. (17) of seed 002 with law (13): x0 + F (Kd + P) / (Kd P) = 5100 / 500000 m, 0.5 % (the
    # step response has not quite settled at 5 s)
    assert float(complete["mass.x final"]) == pytest.approx(5100 / 500000, rel=5e-3)
    assert complete["mass.x unit"] == "m" and complete["message"] == ""
    assert float(complete["mass.x min"]) <= float(complete["mass.x final"]) <= float(complete["mass.x max"])
    # one trace per run that started, named so one can tell them apart, listed in the CSV and the table
    assert diverged["trace"] == "run000_Md-1.mcap" and complete["trace"] == "run001_Md-5.mcap"
    assert trace_info(out / complete["trace"]).status == "complete"
    assert trace_info(out / diverged["trace"]).status == "diverged"
    assert "run001_Md-5.mcap" in captured.out and f"wrote {out / 'summary.csv'}" in captured.out


def test_vary_values_may_be_mappings_with_commas(tmp_path, capsys):
    # Found: --vary 'link.loss={model: gilbert_elliott, p: 0.01, r: 0.25},...' was split at
    # every comma and ended in a yaml ParserError traceback.
    paths, values = parse_vary("connections[2].link.loss={model: bernoulli, p: 0.3},"
                               "{model: gilbert_elliott, p: 0.05, r: 0.25}")
    assert paths == ("connections[2].link.loss",)
    assert values == [{"model": "bernoulli", "p": 0.3}, {"model": "gilbert_elliott", "p": 0.05, "r": 0.25}]
    with pytest.raises(CosimError, match="not a comma-separated YAML list"):
        parse_vary("connections[2].link.loss={model: bernoulli, p: 0.3")
    out = tmp_path / "loss"
    assert main(["sweep", str(ADMITTANCE), "--set", "run.stop_time=1.0",
                 "--set", "connections[2].link={delay: 0.002, seed: 5}",
                 "--vary", "connections[2].link.loss={model: bernoulli, p: 0.3},"
                           "{model: gilbert_elliott, p: 0.05, r: 0.25}",
                 "--signal", "mass.x", "--out-dir", str(out), "--jobs", "2"]) == 0
    rows = _summary(out)
    assert [r["status"] for r in rows] == ["complete", "complete"]
    assert rows[1]["connections[2].link.loss"] == "{model: gilbert_elliott, p: 0.05, r: 0.25}"
    a, b = (trace_info(out / r["trace"]) for r in rows)
    assert a.path != b.path


def test_vary_reads_exponents_as_the_scenario_loader_does(tmp_path):
    # --vary read 1e-3 with PyYAML's YAML 1.1 rules, as the string '1e-3'; it reached the run as
    # a number only because PyYAML dumps that string unquoted into the --set. Now the values are
    # read as scenario files and --set read them: 1e-3 is the float 0.001, in the CSV too.
    out = tmp_path / "x0"
    assert main(["sweep", str(ADMITTANCE), "--vary", "controllers.adm.parameters.x0,plants.mass.parameters.x0=0.0,1e-3",
                 "--signal", "mass.x", "--out-dir", str(out), "--jobs", "2"]) == 0
    rows = _summary(out)
    assert rows[1]["controllers.adm.parameters.x0,plants.mass.parameters.x0"] == "0.001"
    # the whole response shifts by x0 (a linear loop started at rest at x0), to rounding
    assert float(rows[1]["mass.x final"]) - float(rows[0]["mass.x final"]) == pytest.approx(1e-3, abs=1e-9)


@pytest.mark.parametrize("vary, fragments", [
    # Found: a value off the step grid in the second grid point raised a ScenarioError in a
    # worker that did not unpickle: a BrokenProcessPool traceback.
    ("run.stop_time=1.0,0.0005", ["grid point 1 (run.stop_time=0.0005)", "not a whole number of steps"]),
    # Found: a controller parameter out of its range in the second grid point was checked only when
    # that run started: the first run ran, the second became an error row
    ("controllers.adm.parameters.Md=5.0,-5.0", ["grid point 1 (controllers.adm.parameters.Md=-5)",
                                                "parameter Md: -5.0 is out of range"]),
    # Found: a plant parameter beyond its FMU's declared range was checked before the runs only in
    # the first grid point (without naming it); in the second it became an error row
    ("plants.mass.parameters.M=2.0,-1.0", ["grid point 1 (plants.mass.parameters.M=-1)",
                                           "mass.M: -1 kg is below M's declared min 1e-09 kg"]),
])
def test_a_grid_point_the_scenario_a_controller_or_an_fmu_rejects_fails_before_any_run(tmp_path, capsys, vary, fragments):
    out = tmp_path / "grid"
    assert main(["sweep", str(ADMITTANCE), "--vary", vary, "--signal", "mass.x", "--out-dir", str(out)]) == 2
    err = capsys.readouterr().err
    assert all(f in err for f in fragments), err
    assert "Traceback" not in err and not list(out.glob("*.mcap"))


def test_ctrl_c_stops_a_sweep_at_once_and_keeps_what_ran(tmp_path, cosim_env):
    # Found: Ctrl-C stopped the running runs, but the pool then started the queued ones and ran
    # them to the end (a 4-run sweep of 300 s runs went on for half a minute), and no table or
    # summary was written. Now the workers start nothing after a Ctrl-C.
    out = tmp_path / "int"
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "sweep", str(ADMITTANCE), "--set", "run.stop_time=2000",
                             "--vary", "controllers.adm.parameters.Kd=100.0,200.0,300.0,400.0", "--signal", "mass.x",
                             "--jobs", "2", "--out-dir", str(out)], env=cosim_env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 30
    # both running runs are stepping once each trace has grown past its header (its first chunk)
    first: dict = {}
    while time.monotonic() < deadline:
        for p in out.glob("*.mcap"):
            first.setdefault(p, p.stat().st_size)
        if len(first) >= 2 and all(p.stat().st_size > size for p, size in first.items()):
            break
        time.sleep(0.1)
    t0 = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)       # what Ctrl-C in a terminal does: the whole process group
    _, err = proc.communicate(timeout=60)
    # the two running runs stop within a step and close their traces; nothing else starts
    assert time.monotonic() - t0 < 10.0
    assert proc.returncode == 130 and "the sweep was interrupted: 0 of 4 runs complete" in err, err
    assert "Traceback" not in err
    rows = _summary(out)
    assert [r["status"] for r in rows] == ["interrupted", "interrupted", "not run", "not run"]
    assert 0 < float(rows[0]["t_end"]) < 2000 and rows[0]["message"].startswith("interrupted by the user at t =")
    assert sorted(p.name for p in out.glob("*.mcap")) == [rows[0]["trace"], rows[1]["trace"]]
    assert trace_info(out / rows[0]["trace"]).status == "interrupted"


def test_jobs_below_one_is_a_message(capsys):
    # Found: --jobs -1 ended in concurrent.futures' ValueError traceback.
    assert main(["sweep", str(ADMITTANCE), "--vary", "controllers.adm.parameters.Kd=100.0", "--jobs", "-1"]) == 2
    assert "--jobs -1: at least one run at a time" in capsys.readouterr().err


# ------------------------------------------------------------------------- links

@pytest.mark.parametrize("content, line, what", [
    ("# recorded on the lab network\nt,delay\n0,0.005\n0.1,0.006\n0.2,0.007\n0.3,0.008\n0.5,abc\n",
     ":7: ", "is not two numbers"),
    ("", "", "no delays in the file"),
    ("0,0.005\n1,-0.01\n", ":2: ", "-0.01 s is negative"),
    ("t,delay\n0,0.005\n0,0.006\n", ":3: ", "does not increase"),
])
def test_a_malformed_replay_csv_names_the_file_and_line(tmp_path, capsys, content, line, what):
    # Found: errors counted data rows (not file lines) and named points by a 0-based index.
    (tmp_path / "delays.csv").write_text(content)
    scenario = tmp_path / "adm.yaml"
    shutil.copy(ADMITTANCE, scenario)
    assert main(["run", str(scenario), "--no-record", "--no-progress",
                 "--set", "connections[2].link={replay: delays.csv}"]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / 'delays.csv'}{line}" in err and what in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 2   # the message and its fix


def test_noise_of_the_wrong_size_is_a_message_not_a_traceback(capsys):
    # Found: noise: [0.01, 0.02] on the scalar F_b passed cosim check, then cosim run ended in
    # a ValueError traceback from Link.__init__.
    assert main(["run", str(ADMITTANCE), "--no-record", "--no-progress",
                 "--set", "connections[2].link={noise: [0.01, 0.02]}"]) == 2
    err = capsys.readouterr().err
    assert "2 standard deviations [0.01, 0.02] for a port of 1 element(s)" in err and "Traceback" not in err


def test_a_link_seed_fixes_the_noise(tmp_path, capsys):
    def run(seed, name):
        assert main(["run", str(ADMITTANCE), "--no-progress", "--set", "run.stop_time=0.5", "--out",
                     str(tmp_path / name), "--set", f"connections[2].link={{noise: 0.01, seed: {seed}}}"]) == 0
        return tmp_path / name

    a, b, c = run(7, "a.mcap"), run(7, "b.mcap"), run(8, "c.mcap")
    capsys.readouterr()
    assert main(["trace", "diff", str(a), str(b), "--exit-code"]) == 0
    assert "the traces agree" in capsys.readouterr().out
    assert main(["trace", "diff", str(a), str(c), "--exit-code"]) == 1
    assert "/links/mass/F_b/adm/F_b.value" in capsys.readouterr().out


# ------------------------------------------------------------------------ traces

def test_trace_diff_of_traces_that_share_nothing_is_an_error(tmp_path, capsys):
    # Found: quickstart against teleop said "0 of 0 fields identical ...: the traces agree".
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    assert main(["run", str(QUICKSTART), "--no-progress", "--set", "run.stop_time=0.1", "--out", str(a)]) == 0
    assert main(["run", str(ROOT / "scenarios" / "teleop_1dof.yaml"), "--no-progress", "--set", "run.stop_time=0.1",
                 "--out", str(b)]) == 0
    capsys.readouterr()
    assert main(["trace", "diff", str(a), str(b)]) == 2
    captured = capsys.readouterr()
    assert "share no channel field" in captured.err and "agree" not in captured.out


def test_trace_diff_says_when_it_compared_only_part_of_a_trace(tmp_path, capsys):
    # Found: a 0.3 s run against a 1 s run of one scenario said "the traces agree" with no
    # word that 70 % of the longer one was never compared.
    a, b = tmp_path / "short.mcap", tmp_path / "long.mcap"
    for path, stop in ((a, "0.3"), (b, "1.0")):
        assert main(["run", str(ADMITTANCE), "--no-progress", "--set", f"run.stop_time={stop}", "--out", str(path)]) == 0
    capsys.readouterr()
    assert main(["trace", "diff", str(a), str(b), "--exit-code"]) == 0
    out = capsys.readouterr().out
    assert "note: A spans 0 .. 0.3 s, B 0 .. 1 s: compared at their common sample times only" in out
    assert "the traces agree" in out


def test_a_plot_window_outside_the_traces_is_a_message(tmp_path, capsys):
    # Found: --from 2 --to 1 ended in mcap's ValueError traceback; a window past the end of
    # every trace wrote an empty plot.
    trace = tmp_path / "q.mcap"
    assert main(["run", str(QUICKSTART), "--no-progress", "--set", "run.stop_time=0.5", "--out", str(trace)]) == 0
    capsys.readouterr()
    assert main(["trace", "plot", str(trace), "--signal", "mass.x", "--from", "2", "--to", "1"]) == 2
    assert "the window --from 2 --to 1 s is empty" in capsys.readouterr().err
    assert main(["trace", "plot", str(trace), "--signal", "mass.x", "--from", "5", "--to", "6"]) == 2
    err = capsys.readouterr().err
    assert "no trace has samples in the window 5 .. 6 s" in err and "q.mcap 0 .. 0.5 s" in err
    assert not trace.with_suffix(".png").exists()
    assert main(["trace", "plot", str(trace), "--signal", "mass.x", "--from", "0.25"]) == 0
    assert trace.with_suffix(".png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("sig, code, by", [(signal.SIGINT, 130, "the user"), (signal.SIGTERM, 143, "SIGTERM"),
                                          (signal.SIGHUP, 129, "SIGHUP")])
def test_interrupted_run_keeps_its_message_and_trace_info_prints_the_status_record(tmp_path, cosim_env, sig, code,
                                                                                    by):
    # Found: Ctrl-C on cosim run printed "interrupted" only, and the trace's message was
    # "KeyboardInterrupt: " (TraceWriter.__exit__ overwrote the run's "interrupted by the user
    # at t = ..." and dropped its steps and t_end_ns). SIGTERM (timeout, systemd, Slurm, docker)
    # and SIGHUP left no trace at all: they stop it as Ctrl-C does, exit 128 + the signal.
    trace = tmp_path / "long.mcap"
    # the child starts with the signal's default action: under `nohup pytest` it would inherit
    # an ignored SIGHUP, which cosim keeps ignored by design (stops.install)
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(ADMITTANCE), "--no-progress",
                             "--set", "run.stop_time=2000", "--out", str(trace)], env=cosim_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(sig, signal.SIG_DFL))
    deadline = time.monotonic() + 60
    while not trace.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    size0 = trace.stat().st_size
    # the step loop is running once the writer flushed its first chunk (every 2 s)
    while trace.stat().st_size == size0 and time.monotonic() < deadline:
        time.sleep(0.1)
    t_sent = time.monotonic()
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == code, err
    assert time.monotonic() - t_sent < 5.0      # within 1 s on an idle machine; 5 s on a loaded one
    assert f"interrupted by {by}; the trace so far is {trace}" in err and "Traceback" not in err
    info = trace_info(trace)
    st = info.metadata["cosim.status"]
    assert info.status == "interrupted" and st["message"].startswith(f"interrupted by {by} at t = ")
    t_end = float(st["message"].rsplit("= ", 1)[1].removesuffix(" s"))
    assert int(st["t_end_ns"]) == round(t_end * 1e9) and int(st["steps"]) == round(t_end / 0.001)
    # every finished step is there: steps 0 .. t_end, or .. t_end - h when the signal came before its record
    assert info.readable_to_end and info.channels["/plants/mass"].count in (int(st["steps"]), int(st["steps"]) + 1)
    shown = subprocess.run([sys.executable, "-m", "cosim.cli", "trace", "info", str(trace)], env=cosim_env,
                           capture_output=True, text=True, check=True).stdout
    assert "status:        interrupted" in shown and f"steps:         {st['steps']}" in shown


def test_csv_export_loads_with_seconds_and_units(tmp_path, capsys):
    # Found: the CSVs carried no unit anywhere; units.csv now gives every column's unit.
    trace = tmp_path / "q.mcap"
    assert main(["run", str(QUICKSTART), "--no-progress", "--set", "run.stop_time=0.5", "--out", str(trace)]) == 0
    assert main(["trace", "export", str(trace), "--csv", str(tmp_path / "csv")]) == 0
    capsys.readouterr()
    with open(tmp_path / "csv" / "plants__mass.csv", newline="") as f:
        header = next(csv.reader(f))
    data = np.loadtxt(tmp_path / "csv" / "plants__mass.csv", delimiter=",", skiprows=1)
    assert header[0] == "t" and "x" in header and "F_b" in header
    assert data.shape == (501, len(header))
    np.testing.assert_array_equal(data[:, 0], np.arange(501) * 1_000_000 / 1e9)   # t_ns / 1e9, s, as written
    with open(tmp_path / "csv" / "units.csv", newline="") as f:
        units = {(r["file"], r["column"]): r["unit"] for r in csv.DictReader(f)}
    assert units[("plants__mass.csv", "t")] == "s" and units[("plants__mass.csv", "x")] == "m"
    assert units[("plants__mass.csv", "F_b")] == "N"
    assert {name for name, _ in units} == {p.name for p in (tmp_path / "csv").glob("*.csv")} - {"units.csv"}


def test_the_mcap_layout_is_what_docs_traces_md_says(tmp_path, capsys):
    trace = tmp_path / "q.mcap"
    assert main(["run", str(QUICKSTART), "--no-progress", "--set", "run.stop_time=0.2", "--out", str(trace)]) == 0
    capsys.readouterr()
    with open(trace, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        f.seek(0)
        # decoded by mcap-ros2-support from each channel's ros2msg schema (a decoder independent of cosim's)
        messages = [(ch.topic, msg.log_time, msg.publish_time, {k: getattr(decoded, k) for k in decoded.__slots__})
                    for _, ch, msg, decoded in make_reader(f, decoder_factories=[DecoderFactory()])
                    .iter_decoded_messages()]
    topics = {ch.topic for ch in summary.channels.values()}
    assert topics == {"/plants/mass", "/controllers/adm", "/links/mass/F_b/adm/F_b"}
    schemas = {}
    for ch in summary.channels.values():
        schema = summary.schemas[ch.schema_id]
        assert ch.message_encoding == MessageEncoding.CDR and schema.encoding == SchemaEncoding.ROS2
        lines = schema.data.decode().splitlines()
        assert lines[0].startswith(f"# cosim channel {ch.topic}:")
        assert all(line.endswith(", dimensionless") or ", unit: " in line for line in lines[1:])
        schemas[ch.topic] = lines[1:]
        assert [f[0] for f in json.loads(ch.metadata["cosim.fields"])] == [ln.split("# ")[1].split(",")[0]
                                                                           for ln in lines[1:]]
    assert "float64 x  # x, unit: m" in schemas["/plants/mass"]
    mass = {"properties": {ln.split()[1]: ln for ln in schemas["/plants/mass"]}}
    assert {"scenario", "scenario_file", "seed", "h_ns", "stop_ns", "algorithm", "mode", "versions",
            "started"} <= set(meta["cosim"])
    assert meta["cosim"]["scenario"] == QUICKSTART.read_text()
    assert {"status", "message", "steps", "messages", "t_end_ns"} <= set(meta["cosim.status"])
    assert meta["cosim.status"]["status"] == "complete" and int(meta["cosim.status"]["messages"]) == len(messages)
    # log time is k * h_ns (simulated), publish time the wall clock (ns since the epoch, now-ish)
    mass_times = [t for topic, t, _, _ in messages if topic == "/plants/mass"]
    assert mass_times == [k * 1_000_000 for k in range(201)]
    assert all(abs(pub * 1e-9 - time.time()) < 600 for _, _, pub, _ in messages)
    first_mass = next(msg for topic, _, _, msg in messages if topic == "/plants/mass")
    assert list(first_mass) == list(mass["properties"]) and all(isinstance(v, float) for v in first_mass.values())


def test_trace_info_shows_a_lockstep_runs_nodes(tmp_path, capsys):
    trace = tmp_path / "ls.mcap"
    assert main(["run", str(ROOT / "scenarios" / "teleop_1dof.yaml"), "--no-progress", "--set", "run.mode=lockstep",
                 "--set", "run.stop_time=0.2", "--out", str(trace)]) == 0
    capsys.readouterr()
    assert main(["trace", "info", str(trace)]) == 0
    out = capsys.readouterr().out
    assert "run_id:" in out and 'nodes:         ["master", "slave"]' in out and "mode:          lockstep" in out


def test_a_diverged_run_does_not_flatten_the_sweep_plot(tmp_path, capsys):
    # Found: in sweep.png the diverged run (mass.x to -10 m) set the y axis and the completed
    # runs (about 0.01 m) were a flat line at 0; now diverged runs are dashed and off the scale.
    from cosim.plot import plot_signals
    from cosim.sweep import SweepRow, run_label

    out = tmp_path / "sw"
    assert main(["sweep", str(ADMITTANCE), "--vary", "controllers.adm.parameters.Md=1.0,5.0", "--signal", "mass.x",
                 "--out-dir", str(out), "--jobs", "2", "--plot"]) == 0
    assert (out / "sweep.png").read_bytes()[:4] == b"\x89PNG"
    capsys.readouterr()
    rows = _summary(out)
    assert [r["status"] for r in rows] == ["diverged", "complete"]
    fig = plot_signals([out / r["trace"] for r in rows], ["mass.x"], out=tmp_path / "p.png",
                       labels=["a", "b"], focus=[False, True])
    ax = fig.axes[0]
    lo, hi = ax.get_ylim()
    assert float(rows[1]["mass.x min"]) >= lo and float(rows[1]["mass.x max"]) <= hi
    assert hi - lo < 0.1 * (float(rows[0]["mass.x peak"]))        # the 10 m excursion is off the panel
    assert [line.get_linestyle() for line in ax.get_lines()] == ["--", "-"]
    assert run_label(SweepRow({"controllers.adm.parameters.Md": 1.0, "connections[0].delay,connections[1].delay": 0.02},
                              "diverged", 0.6, "x.mcap")) == "Md=1, delay=0.02 (diverged)"


def test_trace_diff_tol_is_relative_to_each_fields_largest_value(tmp_path, capsys):
    # a mass 1e-13 heavier: after the push at 0.5 s every signal moves by about 1e-13 of its size, which
    # --tol (relative to the field's largest |value| over the run) accepts at 1e-9 and not at 1e-16
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    for path, mass in ((a, "2.0"), (b, repr(2.0 * (1 + 1e-13)))):
        assert main(["run", str(ADMITTANCE), "--no-progress", "--set", "run.stop_time=1.0", "--out", str(path),
                     "--set", f"plants[0].parameters.M={mass}"]) == 0
    capsys.readouterr()
    assert main(["trace", "diff", str(a), str(b), "--exit-code"]) == 1
    assert main(["trace", "diff", str(a), str(b), "--exit-code", "--tol", "1e-16"]) == 1
    capsys.readouterr()
    assert main(["trace", "diff", str(a), str(b), "--exit-code", "--tol", "1e-9"]) == 0
    assert "within 1e-09 x their largest |value|" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["trace", "diff", str(a), str(b), "--tol", "nan"])
    assert "not a relative tolerance" in capsys.readouterr().err
