"""`cosim trace plot` and `cosim trace info --signal`: real runs, real MCAP files, the figure's data."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from cosim.errors import CosimError
from cosim.metrics import read_series, signal_channel
from cosim.runner import run
from cosim.plot import plot_signals
from cosim.scenario import load_scenario
from cosim.trace import trace_info

QUICKSTART = ROOT / "scenarios" / "quickstart.yaml"
TELEOP = ROOT / "scenarios" / "teleop_1dof.yaml"
LINK = "/links/mass/F_b/adm/F_b"     # the quickstart's delayed force-sensor link


@pytest.fixture(scope="module")
def traces(tmp_path_factory):
    d = tmp_path_factory.mktemp("plot")
    soft, stiff = d / "kd100.mcap", d / "kd200.mcap"
    run(load_scenario(QUICKSTART), out=str(soft))
    run(load_scenario(QUICKSTART, overrides=["controllers.adm.parameters.Kd=200.0"]), out=str(stiff))
    return soft, stiff


@pytest.fixture(scope="module")
def teleop(tmp_path_factory):
    """2 s of teleop_1dof: master and slave masses, the wall's vector ports (p, F), 5 ms links."""
    out = tmp_path_factory.mktemp("teleop") / "teleop.mcap"
    run(load_scenario(TELEOP, overrides=["run.stop_time=2.0"]), out=str(out))
    return out


def test_one_panel_per_signal_one_line_per_trace_with_the_traces_data(traces, tmp_path):
    out = tmp_path / "cmp.png"
    fig = plot_signals(traces, ["mass.x", f"{LINK}.value"], out=out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(fig.axes) == 2 and [len(ax.lines) for ax in fig.axes] == [2, 2]
    for trace, line in zip(traces, fig.axes[0].lines):
        t, x = read_series(trace, "/plants/mass", "x")
        assert np.array_equal(line.get_xdata(), t) and np.array_equal(line.get_ydata(), x)
    # the two runs differ where they should: 1 cm (Kd = 100 N/m) against 5 mm (200 N/m) at 1 N
    finals = [line.get_ydata()[-1] for line in fig.axes[0].lines]
    assert finals[0] == pytest.approx(0.01, rel=0.02) and finals[1] == pytest.approx(0.005, rel=0.02)
    assert fig.axes[0].get_ylabel() == "mass.x [m]" and fig.axes[1].get_ylabel() == f"{LINK}.value [N]"
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == ["kd100", "kd200"]


def test_a_time_window_plots_only_that_window(traces, tmp_path):
    fig = plot_signals(traces[:1], ["adm.F"], out=tmp_path / "w.png", start_s=0.5, end_s=1.0)
    t = fig.axes[0].lines[0].get_xdata()
    assert t[0] == pytest.approx(0.5) and t[-1] == pytest.approx(0.999) and len(t) == 500


def test_unknown_signals_name_what_the_trace_has(traces, tmp_path):
    info = trace_info(traces[0])
    with pytest.raises(CosimError, match="has no field 'xx'") as exc:
        signal_channel(info, "mass.xx")
    assert "x, v, a, F_b, F, F_ext" in exc.value.message()
    with pytest.raises(CosimError, match="no channel /plants/robot or /controllers/robot") as exc:
        plot_signals(traces, ["robot.q"], out=tmp_path / "n.png")
    assert "adm, mass" in exc.value.message()
    assert not (tmp_path / "n.png").exists()          # checked before anything is drawn
    with pytest.raises(CosimError, match="not INSTANCE.FIELD"):
        signal_channel(info, "mass")


def test_the_commands(traces, tmp_path, cosim_env):
    def cosim(*args):
        return subprocess.run([sys.executable, "-m", "cosim.cli", *map(str, args)], env=cosim_env,
                              capture_output=True, text=True, timeout=120)

    r = cosim("trace", "plot", *traces, "--signal", "mass.x", "--png", tmp_path / "c.png")
    assert r.returncode == 0 and (tmp_path / "c.png").is_file(), r.stderr
    r = cosim("trace", "info", traces[0], "--signal", "mass.x")
    line = next(ln for ln in r.stdout.splitlines() if ln.strip().startswith("mass.x"))
    assert float(line.split()[2]) == pytest.approx(0.01, rel=0.02) and line.rstrip().endswith(" m")
    r = cosim("trace", "plot", traces[0], "--signal", "mass.xx", "--png", tmp_path / "e.png")
    assert r.returncode == 2 and "has no field 'xx'" in r.stderr and str(traces[0]) in r.stderr
    assert "Traceback" not in r.stderr


def test_a_file_that_is_not_mcap_is_a_clear_error(tmp_path, cosim_env):
    fake = tmp_path / "notes.mcap"
    fake.write_text("not a trace\n")
    for args in (["trace", "info", fake], ["trace", "export", fake, "--csv", tmp_path / "csv"],
                 ["trace", "plot", fake, "--signal", "mass.x"]):
        r = subprocess.run([sys.executable, "-m", "cosim.cli", *map(str, args)], env=cosim_env,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and "is not an MCAP file" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "csv").exists() or not list((tmp_path / "csv").iterdir())


def test_diff_finds_where_two_runs_differ_and_that_a_run_equals_itself(traces, cosim_env):
    from cosim.metrics import compare_traces

    same = compare_traces(traces[0], traces[0])
    assert same and all(r["max_abs"] == 0.0 and r["t"] is None for r in same)
    rows = {(r["topic"], r["field"]): r for r in compare_traces(*traces)}
    x = rows[("/plants/mass", "x")]
    # 1 N on Kd = 100 against 200 N/m: the end positions differ by 1 cm - 5 mm, the peak gap is larger
    assert x["max_abs"] >= 0.005 * 0.98 and x["unit"] == "m" and x["samples"] == 2001
    assert rows[("/plants/mass", "F_ext")]["max_abs"] == 0.0            # the same push in both
    only = compare_traces(*traces, signals=["mass.x"])
    assert [(r["topic"], r["field"]) for r in only] == [("/plants/mass", "x")]
    r = subprocess.run([sys.executable, "-m", "cosim.cli", "trace", "diff", *map(str, traces), "--exit-code"],
                       env=cosim_env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "/plants/mass.x" in r.stdout
    r = subprocess.run([sys.executable, "-m", "cosim.cli", "trace", "diff", str(traces[0]), str(traces[0]),
                        "--exit-code"], env=cosim_env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "the traces agree" in r.stdout


def test_an_element_of_a_vector_is_one_line_with_its_unit(teleop, tmp_path):
    fig = plot_signals([teleop], ["wall.p[1]", "wall.F"], out=tmp_path / "e.png")
    p_line, = fig.axes[0].lines                         # one element, one line
    t, p = read_series(teleop, "/plants/wall", "p")
    assert p.shape[1] == 3 and np.array_equal(p_line.get_xdata(), t) and np.array_equal(p_line.get_ydata(), p[:, 0])
    # the wall's p[1] is wired from slave.x: the element drawn is the slave's position, not p[2] or p[3] (0)
    _, x_s = read_series(teleop, "/plants/slave", "x")
    assert np.array_equal(p_line.get_ydata(), x_s) and np.ptp(x_s) > 0.01
    assert fig.axes[0].get_ylabel() == "wall.p[1] [m]"
    _, F = read_series(teleop, "/plants/wall", "F")
    assert [line.get_label() for line in fig.axes[1].lines] == [f"wall.F[{i}]" for i in range(1, F.shape[1] + 1)]
    assert np.array_equal(fig.axes[1].lines[0].get_ydata(), F[:, 0])
    assert fig.axes[1].get_ylabel() == "wall.F [N, N.m]"       # the schema's units of F (forces, torques)


def test_overlay_draws_every_signal_in_one_panel_with_its_unit(teleop, tmp_path):
    fig = plot_signals([teleop], ["master.x", "coupling_s.f"], out=tmp_path / "o.png", overlay=True)
    ax, = fig.axes
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["master.x [m]", "coupling_s.f [N]"]
    assert ax.get_ylabel() == "value [m, N]" and ax.get_xlabel() == "simulated time [s]"
    _, x_m = read_series(teleop, "/plants/master", "x")
    _, f = read_series(teleop, "/controllers/coupling_s", "f")
    assert np.array_equal(ax.lines[0].get_ydata(), x_m) and np.array_equal(ax.lines[1].get_ydata(), f)


def test_xy_draws_one_signal_against_another_at_the_same_times(teleop, traces, tmp_path):
    fig = plot_signals([teleop], xy=[("master.x", "slave.x")], out=tmp_path / "xy.png")
    ax, = fig.axes
    _, x_m = read_series(teleop, "/plants/master", "x")
    _, x_s = read_series(teleop, "/plants/slave", "x")
    line, = ax.lines
    assert np.array_equal(line.get_xdata(), x_m) and np.array_equal(line.get_ydata(), x_s)
    assert ax.get_xlabel() == "master.x [m]" and ax.get_ylabel() == "slave.x [m]"
    assert ax.get_aspect() == 1.0                        # both in m: one scale
    # time panels and XY panels in one figure; a vector needs an element
    fig = plot_signals([teleop], ["slave.x"], xy=[("wall.p[1]", "wall.F[1]")], out=tmp_path / "both.png")
    assert len(fig.axes) == 2 and fig.axes[1].get_ylabel() == "wall.F[1] [N, N.m]"
    assert fig.axes[1].get_aspect() == "auto"           # m against N: no common scale
    with pytest.raises(CosimError, match="wall.p is a vector of 3 elements") as exc:
        plot_signals([teleop], xy=[("wall.p", "slave.x")], out=tmp_path / "n.png")
    assert "wall.p[1]" in exc.value.message()


def test_no_offset_notation_and_titles_that_name_the_traces(traces, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # 5 ms at the end of the run: x settles at 1 cm within 1e-6 m, which matplotlib's default
    # would label as "1e-7 + 9.995e-3" with ticks 0..10; the ticks are to read as metres
    fig = plot_signals(traces[:1], ["mass.x"], out=tmp_path / "w.png", start_s=1.9, end_s=1.905)
    ax = fig.axes[0]
    assert ax.xaxis.get_offset_text().get_text() == "" and ax.yaxis.get_offset_text().get_text() == ""
    ticks = [float(t.get_text().replace("\u2212", "-")) for t in ax.get_yticklabels() if t.get_text()]
    assert ticks and all(0.0099 <= v <= 0.0101 for v in ticks)
    with matplotlib.rc_context({"axes.formatter.useoffset": True}):   # the same data, matplotlib's default
        ref, rax = plt.subplots()
        rax.plot(ax.lines[0].get_xdata(), ax.lines[0].get_ydata())
        ref.canvas.draw()
        assert rax.yaxis.get_offset_text().get_text() != ""          # so the check above can fail
        plt.close(ref)
    fig = plot_signals(traces, ["mass.x"], out=tmp_path / "t.png")
    title = fig._suptitle.get_text().splitlines()
    assert title[0] == "kd100.mcap: quickstart (complete)"
    assert title[1] == "kd200.mcap: quickstart (complete), --set controllers.adm.parameters.Kd=200.0"


def test_bad_signals_exit_2_with_what_the_trace_has(teleop, tmp_path, capsys):
    from cosim.cli import main

    def cosim(*args) -> tuple[int, str]:
        code = main(["trace", "plot", str(teleop), *map(str, args)])
        return code, capsys.readouterr().err

    code, err = cosim("--signal", "wall.p[4]", "--png", tmp_path / "a.png")
    assert code == 2 and "has 3 elements" in err and "wall.p[1]..wall.p[3]" in err
    code, err = cosim("--signal", "wall.pp", "--png", tmp_path / "b.png")
    assert code == 2 and "fields of /plants/wall: F, delta, f_n, K_eff, p, v" in err
    code, err = cosim("--signal", "slave.x[1]", "--png", tmp_path / "c.png")     # a scalar has no elements
    assert code == 2 and "slave.x (a scalar)" in err
    code, err = cosim("--xy", "master.x", "--png", tmp_path / "d.png")
    assert code == 2 and "is not A,B" in err
    assert not any((tmp_path / f"{n}.png").exists() for n in "abcd")
    code, err = cosim("--signal", "master.x", "--signal", "wall.F[1]", "--overlay", "--xy", "master.x,slave.x",
                      "--png", tmp_path / "ok.png")
    assert code == 0 and (tmp_path / "ok.png").read_bytes()[:4] == b"\x89PNG", err


def test_a_diverged_trace_is_dashed_and_off_the_scale_of_the_others(traces, tmp_path):
    # Md = 1 < M = 2: the admittance's inertia Md - M is negative (seed 002 eq. 12), the run diverges
    from cosim.errors import Diverged

    bad = tmp_path / "md1.mcap"
    with pytest.raises(Diverged):
        run(load_scenario(ROOT / "scenarios" / "admittance_1dof.yaml",
                          overrides=["controllers.adm.parameters.Md=1.0", "run.stop_time=1.0"]), out=str(bad))
    fig = plot_signals([traces[0], bad], ["mass.x"], out=tmp_path / "d.png")
    ax = fig.axes[0]
    assert [line.get_linestyle() for line in ax.lines] == ["-", "--"]
    _, x = read_series(traces[0], "/plants/mass", "x")
    _, x_bad = read_series(bad, "/plants/mass", "x")
    lo, hi = ax.get_ylim()
    assert lo <= x.min() and x.max() <= hi and np.abs(x_bad).max() > 10 * (hi - lo)
