"""Sweeps over scenario fields, and the metrics that summarise runs."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import ROOT
from cosim import metrics
from cosim.cli import main
from cosim.errors import CosimError
from cosim.sweep import format_table, parse_vary, sweep

ADMITTANCE = str(ROOT / "scenarios" / "admittance_1dof.yaml")


def test_sweep_runs_the_grid_and_reports_divergence(tmp_path):
    rows = sweep(ADMITTANCE, vary=[parse_vary("controllers.adm.parameters.Md=1.0,5.0"),
                                   parse_vary("controllers.adm.parameters.corrected=false,true")],
                 signals=["mass.x"], out_dir=str(tmp_path), jobs=2)
    assert [(r.values["controllers.adm.parameters.Md"], r.values["controllers.adm.parameters.corrected"])
            for r in rows] == [(1.0, False), (1.0, True), (5.0, False), (5.0, True)]
    assert [r.status for r in rows] == ["diverged", "diverged", "complete", "complete"]
    assert rows[0].sim_time < 5.0 and "mass.x" in rows[0].message
    # the completed runs end at eq. (17) and eq. (18)'s steady states
    assert rows[2].metrics["mass.x"]["final"] == pytest.approx(1.0 * 5100 / 500000, rel=5e-3)
    assert rows[3].metrics["mass.x"]["final"] == pytest.approx(0.01, rel=5e-3)
    table = format_table(rows, ["mass.x"])
    assert "diverged" in table and "0.0102" in table


def test_paths_joined_by_commas_take_the_same_value(tmp_path):
    rows = sweep(str(ROOT / "scenarios" / "teleop_1dof.yaml"),
                 vary=[parse_vary("connections[0].delay,connections[1].delay=0.0,0.02")],
                 overrides=["run.stop_time=0.3"], signals=["slave.x"], out_dir=str(tmp_path), jobs=2)
    from cosim.trace import trace_info

    scenario_text = trace_info(rows[1].trace).metadata["cosim"]["scenario"]
    assert scenario_text  # the trace carries the scenario; the overrides are in the run's metadata
    assert all(r.status == "complete" for r in rows)
    # a 20 ms link delays the slave's motion: it has moved less after 0.3 s (0.0121 vs 0.0130 m;
    # later the 20 ms run's growing oscillation, docs/reproduction/notes.md, overtakes it)
    assert rows[1].metrics["slave.x"]["peak"] < rows[0].metrics["slave.x"]["peak"]


def test_a_signal_the_runs_do_not_record_fails_before_any_run(tmp_path, capsys):
    out = tmp_path / "none"
    assert main(["sweep", ADMITTANCE, "--vary", "controllers.adm.parameters.Kd=100.0,200.0",
                 "--signal", "mass.xx", "--out-dir", str(out)]) == 2
    err = capsys.readouterr().err
    assert "/plants/mass has no field 'xx'" in err and "x, v, a, F_b, F, F_ext" in err
    assert not list(out.glob("*.mcap"))


def test_bad_vary_is_a_clear_error(capsys):
    with pytest.raises(CosimError):
        parse_vary("controllers.adm.parameters.Md")
    assert main(["sweep", ADMITTANCE, "--vary", "controllers.adm.parameters.Mdd=1,2"]) == 2
    assert "unknown parameter(s) Mdd" in capsys.readouterr().err


def test_overshoot_and_settling_time_of_a_known_response():
    # second-order step response, zeta = 0.5: overshoot exp(-pi zeta / sqrt(1 - zeta^2)) = 16.3 %
    zeta, wn = 0.5, 10.0
    t = np.linspace(0, 5, 50001)
    wd = wn * np.sqrt(1 - zeta ** 2)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / np.sqrt(1 - zeta ** 2) * np.sin(wd * t))
    assert metrics.overshoot(y, initial=0.0, final=1.0) == pytest.approx(
        np.exp(-np.pi * zeta / np.sqrt(1 - zeta ** 2)), rel=1e-4)
    ts = metrics.settling_time(t, y, t_step=0.0, initial=0.0, final=1.0, band=0.05)
    # the envelope bound 3/(zeta wn) = 0.6 s is an upper bound of the 5 % settling time
    assert 0.4 < ts <= 0.6
    assert metrics.settling_time(t, y + 1, t_step=0.0, initial=0.0, final=1.0) == float("inf")


def test_step_info_is_python_controls_on_random_responses():
    # cosim.metrics computes step_info's Overshoot and SettlingTime itself (no 1.5-2.5 s import
    # after a run): python-control's own step_info is the oracle, on damped, overdamped, noisy
    # and negative steps, responses that end outside the band and ones that never leave it
    control = pytest.importorskip("control")
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 3.0, 3001)
    compared = 0
    for case in range(60):
        zeta, wn = rng.uniform(0.05, 2.0), rng.uniform(2.0, 30.0)
        initial, final = rng.uniform(-2, 2), rng.choice([-1, 1]) * rng.uniform(0.1, 5)
        sys2 = control.tf([wn ** 2], [1.0, 2 * zeta * wn, wn ** 2])
        _, unit = control.step_response(sys2, t)
        y = initial + (final - initial) * (unit + rng.normal(0, rng.choice([0.0, 1e-3, 0.03]), t.size))
        if case % 10 == 9:
            y = y + 0.2 * (final - initial) * (t > 2.5)        # ends outside the band
        band = float(rng.choice([0.02, 0.05]))
        mine = metrics._step_info(t, y, initial=initial, final=final, band=band)
        rel = (y - initial) / (final - initial)
        if not np.any(rel >= 0.9):
            continue                                            # no rise: step_info has no answer
        ref = control.step_info(rel, timepts=t, final_output=1.0, SettlingTimeThreshold=band)
        assert mine["Overshoot"] == ref["Overshoot"], case      # the same arithmetic: equal
        ends_out = abs(rel[-1] - 1.0) >= band
        assert mine["SettlingTime"] == (float("inf") if ends_out else ref["SettlingTime"]), case
        compared += 1
    assert compared >= 50, compared


def test_trocar_distance_by_hand():
    # instrument along the tool's z axis; trocar 3 cm off the line -> 0.03 m
    p = np.array([[0.0, 0.0, 0.0]])
    R = np.eye(3).reshape(1, 9)
    assert metrics.trocar_distances(p, R, [0.03, 0.0, 0.2], [0.0, 0.0, 0.4]) == pytest.approx([0.03])


def test_sweep_plot_draws_one_labelled_line_per_run(tmp_path, capsys):
    out = tmp_path / "sw"
    assert main(["sweep", ADMITTANCE, "--vary", "controllers.adm.parameters.Kd=100.0,200.0",
                 "--set", "run.stop_time=1.0", "--signal", "mass.x", "--out-dir", str(out),
                 "--jobs", "2", "--plot"]) == 0
    assert f"wrote {out / 'sweep.png'}" in capsys.readouterr().out
    assert (out / "sweep.png").read_bytes()[:4] == b"\x89PNG"
    # the same call as the command makes, to look at the lines
    from cosim.plot import plot_signals

    fig = plot_signals([out / "run000_Kd-100.mcap", out / "run001_Kd-200.mcap"], ["mass.x"], out=tmp_path / "again.png",
                       labels=["Kd=100", "Kd=200"])
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == ["Kd=100", "Kd=200"]
    assert main(["sweep", ADMITTANCE, "--vary", "controllers.adm.parameters.Kd=100.0", "--plot"]) == 2
    assert "--plot needs a signal" in capsys.readouterr().err


def test_a_realtime_sweep_runs_one_at_a_time_with_lateness_columns(tmp_path):
    # realtime runs would compete for the CPUs whose timing they measure: without --jobs the
    # sweep runs them one after the other (the wall-clock spans of the traces do not overlap)
    from cosim.sweep import write_summary_csv

    rows = sweep(str(ROOT / "scenarios" / "teleop_1dof.yaml"),
                 vary=[parse_vary("connections[0].delay,connections[1].delay=0.005,0.01")],
                 overrides=["run.stop_time=0.3", "run.mode=realtime"], signals=["slave.x"], out_dir=str(tmp_path))
    assert [r.status in ("complete", "late") for r in rows] == [True, True]
    spans = []
    for r in rows:
        assert set(r.realtime) == {"lateness_p99_s", "deadline_misses", "miss_share"}
        assert 0.0 <= r.realtime["miss_share"] <= 1.0
        walls = [m.publish_time for _, m in _raw_messages(r.trace, "/plants/slave")]
        spans.append((min(walls), max(walls)))
    assert spans[0][1] < spans[1][0], spans
    header = (write_summary_csv(rows, ["slave.x"], tmp_path / "summary.csv").read_text().splitlines()[0]
              .split(","))
    assert header[-5:] == ["lateness_p99_s", "deadline_misses", "miss_share", "trace", "message"]
    assert "lateness p99" in format_table(rows, ["slave.x"])


def _raw_messages(path, topic):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=[topic]):
            yield channel, message
