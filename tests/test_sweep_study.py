"""Sweeps a study can rely on: link fields, ranges, seeded samples, --resume, metadata, Parquet.

Real sweeps of teleop_1dof (its master-slave connections are written with `delay:` in the
file) whose traces are read back with the mcap library (`cosim.trace`).
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from cosim.cli import main
from cosim.errors import CosimError
from cosim.metrics import read_series
from cosim.scenario import load_scenario
from cosim.sweep import Range, parse_vary, sample_points, sweep
from cosim.trace import trace_info

TELEOP = "scenarios/teleop_1dof.yaml"
SHORT = ["run.stop_time=0.5"]
X_LINK = "/links/master/x/coupling_s/x_m"


def test_ranges_lists_and_bounds():
    assert parse_vary("a=0:0.05:0.01") == (("a",), [0.0, 0.01, 0.02, 0.03, 0.04, 0.05])
    assert parse_vary("a,b=1:2:0.3") == (("a", "b"), [1.0, 1.3, 1.6, 1.9])
    assert parse_vary("a=0.005:0.02") == (("a",), Range(0.005, 0.02))
    assert parse_vary("a=1,2") == (("a",), [1, 2])
    for bad in ("a=0:1:0", "a=1:0:0.1", "a=1:1"):
        with pytest.raises(CosimError):
            parse_vary(bad)
    with pytest.raises(CosimError, match="for --samples"):
        sweep(TELEOP, vary=[parse_vary("run.seed=0:5")], overrides=SHORT)


@pytest.mark.parametrize("args, fragment", [
    # found by a CLI fuzz: a bound of 1e999 is inf (OverflowError in the count of values); --samples of 30
    # digits went to scipy's Latin hypercube, which tried to allocate it
    (["--vary", "connections[0].delay=0:1e999:1"], "'0:1e999:1' is not a range of finite numbers"),
    (["--vary", "connections[0].delay=0:1", "--samples", "9" * 30], f"{'9' * 30} runs, more than one sweep makes "
                                                                     "(100000)"),
    (["--vary", "connections[0].delay=0:0.5:0.001", "--vary", "connections[1].delay=0:0.5:0.001"],
     "the grid of the --vary lists: 251001 runs, more than one sweep makes (100000)"),
])
def test_a_sweep_too_large_or_not_finite_is_refused_before_anything_runs(tmp_path, capsys, args, fragment):
    out = tmp_path / "sweep"
    assert main(["sweep", TELEOP, *args, "--out-dir", str(out)]) == 2
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err and "fix:" in err, err
    assert not out.exists()


def test_a_latin_hypercube_sample_is_seeded_and_has_one_point_per_stratum():
    vary = [parse_vary("a=0:1"), parse_vary("b=10:20"), parse_vary("c=x,y")]
    points = sample_points(vary, n=8, seed=5)
    assert points == sample_points(vary, n=8, seed=5) != sample_points(vary, n=8, seed=6)
    for d, (lo, hi) in enumerate([(0, 1), (10, 20)]):
        strata = sorted(int((p[d] - lo) / (hi - lo) * 8) for p in points)
        assert strata == list(range(8))              # every eighth of the range holds exactly one point
    assert sorted(p[2] for p in points) == ["x"] * 4 + ["y"] * 4
    rnd = sample_points(vary, n=50, seed=1, method="random")
    assert all(0 <= p[0] < 1 and 10 <= p[1] < 20 for p in rnd)


def test_link_fields_reach_the_runs_and_the_effective_scenario_is_in_each_trace(tmp_path):
    rows = sweep(TELEOP, overrides=SHORT, out_dir=str(tmp_path), jobs=2,
                 vary=[parse_vary("connections[0].link.jitter=0.0,0.002"),
                       parse_vary("connections[0].link.loss.p=0.0,0.3")])
    assert [r.status for r in rows] == ["complete"] * 4
    for r in rows:
        jitter, p = r.values["connections[0].link.jitter"], r.values["connections[0].link.loss.p"]
        meta = trace_info(r.trace).metadata["cosim"]
        sc = load_scenario(TELEOP, overrides=json.loads(meta["overrides"]))
        assert sc.effective == meta["effective_scenario"]      # the run's own scenario, rebuilt from its trace
        link = sc.connections[0].link
        assert (link.delay_ns, link.jitter_ns, link.loss_p) == (5_000_000, round(jitter * 1e9), p)
        _, delay = read_series(r.trace, X_LINK, "delay_ns")
        assert (np.ptp(delay[delay >= 0]) > 0) == (jitter > 0)   # jitter shows in the delays delivered
        if p:
            _, lost = read_series(r.trace, X_LINK, "n_dropped")
            assert 0.15 < lost[-1] / 501 < 0.45
        else:
            assert "n_dropped" not in trace_info(r.trace).channels[X_LINK].fields


def test_samples_resume_progress_and_parquet(tmp_path, capsys):
    import pyarrow.parquet as pq

    argv = ["sweep", TELEOP, "--set", SHORT[0], "--out-dir", str(tmp_path), "--signal", "slave.x",
            "--vary", "connections[0].delay,connections[1].delay=0.004:0.012", "--samples", "3",
            "--sample-seed", "7", "--jobs", "2"]
    assert main(argv) == 0
    out, err = capsys.readouterr()
    assert "sweep: 3/3 runs done (100 %)" in err and "ETA" in err     # not a terminal: lines, not \r
    first = list(csv.DictReader(open(tmp_path / "summary.csv")))
    drawn = [p[0] for p in sample_points([parse_vary("a=0.004:0.012")], n=3, seed=7)]
    assert [float(r["connections[0].delay,connections[1].delay"]) for r in first] == drawn
    table = pq.read_table(tmp_path / "summary.parquet").to_pydict()
    assert list(table) == list(first[0])
    assert table["slave.x rms"] == [float(r["slave.x rms"]) for r in first]
    assert table["status"] == ["complete"] * 3 and table["run"] == [0, 1, 2]
    # resume: a finished trace is taken as it is; a deleted one and a cut one are run again
    traces = sorted(tmp_path.glob("run*.mcap"))
    traces[0].unlink()
    data = traces[1].read_bytes()
    traces[1].write_bytes(data[:len(data) // 2])      # a killed run: `unfinished`
    kept = traces[2].stat().st_mtime_ns
    assert main(argv + ["--resume"]) == 0
    out, err = capsys.readouterr()
    assert "(1 of 3 runs resumed from earlier traces)" in out
    assert traces[2].stat().st_mtime_ns == kept and traces[0].exists()
    assert trace_info(traces[1]).status == "complete"
    again = list(csv.DictReader(open(tmp_path / "summary.csv")))
    assert [r["slave.x rms"] for r in again] == [r["slave.x rms"] for r in first]
