"""`cosim plot` and `cosim sweep --plot`: real sweeps, their summary.csv / .parquet, the figures' content.

The default sweep varies admittance_1dof's assumed robot mass M against the desired inertia
Md. Seed 002 requires Md > M (eq. 12): the admittance (Md - M) x_d'' + Dd x_d' + Kd x_d = F_b
(eq. 13) with Md < M has a negative inertia and a real pole in the right half plane, so a
run with M > Md diverges after the 1 N push and one with M < Md settles at F / Kd = 1 cm.
That criterion, not the code under test, says where the stability boundary must be drawn.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest

from conftest import ROOT
from cosim.cli import main
from cosim.errors import CosimError
from cosim.plot import plot_map, plot_summary, plot_sweep, read_summary

ADMITTANCE = ROOT / "scenarios" / "admittance_1dof.yaml"
TELEOP = ROOT / "scenarios" / "teleop_1dof.yaml"
M_COL, MD_COL = "controllers.adm.parameters.M", "controllers.adm.parameters.Md"
M_VALUES, MD_VALUES = [1.0, 2.5, 4.0, 5.5, 7.0], [3.0, 5.0]


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    # 1 s (the push at 0.5 s); |x| <= 0.1 m: a stable run stays near 1 cm, an unstable one leaves
    assert main(["sweep", str(ADMITTANCE), "--vary", f"{M_COL}=" + ",".join(map(str, M_VALUES)),
                 "--vary", f"{MD_COL}=" + ",".join(map(str, MD_VALUES)), "--set", "run.stop_time=1.0",
                 "--set", "run.limits={mass.x: 0.1}", "--signal", "mass.x", "--out-dir", str(out),
                 "--jobs", "2", "--no-progress", "--plot"]) == 0
    return out


def _rows(sweep_dir):
    with open(sweep_dir / "summary.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_the_runs_follow_eq_12(sweep_dir):
    # the premise of the boundary checks below: stable exactly where Md > M
    for r in _rows(sweep_dir):
        assert r["status"] == ("complete" if float(r[M_COL]) < float(r[MD_COL]) else "diverged"), r


def test_metric_against_parameter_lines_markers_and_the_boundary(sweep_dir, tmp_path):
    out = tmp_path / "p.png"
    fig = plot_summary(sweep_dir / "summary.csv", M_COL, ["mass.x peak"], hue=MD_COL, out=out)
    assert out.read_bytes()[:4] == b"\x89PNG"
    ax, = fig.axes
    rows = _rows(sweep_dir)
    lines = [ln for ln in ax.lines if ln.get_linestyle() == "-"]
    assert [ln.get_label() for ln in lines] == ["Md = 3 kg", "Md = 5 kg"]      # the controller's parameter unit
    for md, line in zip(MD_VALUES, lines):
        mine = sorted((float(r[M_COL]), float(r["mass.x peak"])) for r in rows if float(r[MD_COL]) == md)
        assert list(line.get_xdata()) == [m for m, _ in mine] and list(line.get_ydata()) == [p for _, p in mine]
    # every diverged run, and only those, carries the diverged marker
    marked = sorted((x, y) for ln in ax.lines if ln.get_gid() == "status-diverged"
                    for x, y in zip(ln.get_xdata(), ln.get_ydata()))
    assert marked == sorted((float(r[M_COL]), float(r["mass.x peak"])) for r in rows if r["status"] == "diverged")
    assert {ln.get_marker() for ln in ax.lines if ln.get_gid() == "status-diverged"} == {"X"}
    assert {ln.get_marker() for ln in ax.lines if ln.get_gid() == "status-complete"} == {"o"}
    # the boundary of each Md between the largest M below it and the smallest above it (eq. 12)
    boundaries = sorted(ln.get_xdata()[0] for ln in ax.lines if ln.get_gid() == "stability-boundary")
    assert len(boundaries) == 2
    for md, x in zip(MD_VALUES, boundaries):
        below, above = max(m for m in M_VALUES if m < md), min(m for m in M_VALUES if m > md)
        assert below < x < above
    assert sorted((b[2], b[3]) for b in fig.boundaries) == [(2.5, 4.0), (4.0, 5.5)]
    assert ax.get_xlabel() == f"{M_COL} [kg]" and ax.get_ylabel() == "mass.x peak [m]"
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "complete" in legend and "diverged" in legend
    assert any(t.startswith("stability boundary (Md = 3 kg): stable at 2.5, unstable at 4") for t in legend)


def test_sweep_plot_is_the_figure_of_cosim_plot(sweep_dir, tmp_path):
    # one code path: cosim sweep --plot wrote sweep.png as plot_sweep draws the summary
    again = tmp_path / "sweep.png"
    fig = plot_sweep(sweep_dir / "summary.csv", out=again)
    assert (sweep_dir / "sweep.png").read_bytes() == again.read_bytes()
    assert [ax.get_ylabel() for ax in fig.axes] == ["mass.x peak [m]"]        # admittance_1dof has no metrics:
    assert main(["plot", str(sweep_dir / "summary.csv"), "--png", str(tmp_path / "cli.png")]) == 0
    assert (tmp_path / "cli.png").read_bytes() == again.read_bytes()           # the same defaults


def test_heat_map_cells_are_the_runs_values_and_unstable_cells_are_marked(sweep_dir, tmp_path):
    fig = plot_map(sweep_dir / "summary.parquet", M_COL, MD_COL, "mass.x rms", out=tmp_path / "m.png")
    xs, ys, Z = fig.grid
    assert xs == M_VALUES and ys == MD_VALUES
    rows = _rows(sweep_dir)
    for r in rows:
        assert Z[ys.index(float(r[MD_COL])), xs.index(float(r[M_COL]))] == float(r["mass.x rms"])
    ax = fig.axes[0]
    mesh = ax.collections[0]
    assert np.array_equal(np.asarray(mesh.get_array()).reshape(Z.shape), Z)
    marked = sorted(zip(*[ln.get_data() for ln in ax.lines if ln.get_gid() == "status-diverged"][0]))
    assert marked == sorted((xs.index(float(r[M_COL])), ys.index(float(r[MD_COL]))) for r in rows
                            if r["status"] == "diverged")
    assert fig.axes[1].get_ylabel() == "mass.x rms [m]"                         # the colour bar
    assert ax.get_xlabel() == f"{M_COL} [kg]" and ax.get_ylabel() == f"{MD_COL} [kg]"


def test_parquet_and_csv_read_alike(sweep_dir):
    a, b = read_summary(sweep_dir / "summary.csv"), read_summary(sweep_dir / "summary.parquet")
    assert a.columns == b.columns and a.varied == b.varied == [M_COL, MD_COL]
    assert a.rows == b.rows


def test_bad_columns_and_files_exit_2_naming_what_there_is(sweep_dir, tmp_path, capsys):
    summary = str(sweep_dir / "summary.csv")

    def cosim(*args) -> tuple[int, str]:
        code = main(["plot", *map(str, args), "--png", str(tmp_path / "x.png")])
        return code, capsys.readouterr().err

    code, err = cosim(summary, "--x", "controllers.adm.parameters.Mx", "--y", "mass.x peak")
    assert code == 2 and f"did you mean '{M_COL}'" in err and "mass.x rms" in err
    code, err = cosim(summary, "--y", "status")
    assert code == 2 and "not a numeric column" in err
    code, err = cosim(summary, "--map", M_COL, "--z", "mass.x rms")
    assert code == 2 and "is not two columns X,Y" in err
    code, err = cosim(summary, "--map", f"{M_COL},{MD_COL}")
    assert code == 2 and "--map needs --z" in err
    code, err = cosim(summary, "--where", f"{MD_COL}=4", "--y", "mass.x peak")
    assert code == 2 and "no run has" in err and "3, 5" in err
    code, err = cosim(summary, "--mark", "inf")
    assert code == 2 and "not a finite number" in err
    code, err = cosim(tmp_path / "missing.csv")
    assert code == 2 and "does not exist" in err
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    code, err = cosim(tmp_path / "other.csv")
    assert code == 2 and "is not a sweep summary" in err
    assert not (tmp_path / "x.png").exists() and "Traceback" not in err
    # a filter that leaves one line: Md = 5 only
    code, _ = cosim(summary, "--where", f"{MD_COL}=5", "--y", "mass.x peak")
    assert code == 0
    with pytest.raises(CosimError, match="nothing to plot"):
        plot_summary(summary, M_COL, [], out=tmp_path / "n.png")


def test_a_heat_map_of_values_three_hundred_decades_apart_is_drawn(sweep_dir, tmp_path, capsys):
    # a summary is any numbers: one run's metric 1e300 beside 1e-3 (a colour bar matplotlib cannot
    # label on a log scale) is drawn on a linear one, not a traceback
    rows = _rows(sweep_dir)
    rows[0]["mass.x rms"] = "1e300"
    with open(tmp_path / "summary.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    code = main(["plot", str(tmp_path / "summary.csv"), "--map", f"{M_COL},{MD_COL}", "--z", "mass.x rms",
                 "--png", str(tmp_path / "map.png")])
    assert code == 0 and (tmp_path / "map.png").read_bytes()[:4] == b"\x89PNG", capsys.readouterr().err


def _teleop_delay_limit() -> float:
    """docs/figures/teleop_delay_limit.py's limit (python-control's margins; the docs' --mark)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("teleop_delay_limit", ROOT / "docs" / "figures" / "teleop_delay_limit.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.delay_limit()[0]


@pytest.mark.slow
def test_teleop_delay_sweep_unstable_marked_and_the_boundary_at_the_analytic_limit(tmp_path):
    # 10 s runs (the growth metric needs four 2 s windows); the tied delay column named by one path
    out = tmp_path / "tele"
    assert main(["sweep", str(TELEOP), "--vary", "connections[0].delay,connections[1].delay=0.010,0.012,0.013,"
                 "0.014,0.016", "--out-dir", str(out), "--jobs", "2", "--no-progress"]) == 0
    T = _teleop_delay_limit()
    # tests/test_teleop.py finds the same limit by root-finding |L| = 1 (brentq): 13.1 ms each way
    assert T == pytest.approx(0.0131, abs=3e-4)
    fig = plot_summary(out / "summary.csv", "connections[0].delay", ["track rms", "growth envelope_ratio"],
                       marks=[(T, "analytic limit")], out=tmp_path / "t.png")
    assert fig.axes[-1].get_xlabel() == "connections[0].delay,connections[1].delay [s]"
    assert fig.axes[0].get_ylabel() == "track rms [m]" and fig.axes[1].get_ylabel() == "growth envelope_ratio"
    statuses = {float(r["connections[0].delay,connections[1].delay"]): r["status"] for r in _rows(out)}
    assert statuses[0.01] == statuses[0.012] == "complete" and statuses[0.014] in ("unstable", "diverged")
    (_, _, x_s, x_u), _ = fig.boundaries            # the same boundary in both panels
    assert x_s < T < x_u and x_u - x_s <= 0.0021
    mark, = [ln for ln in fig.axes[0].lines if ln.get_gid() == "mark"]
    assert mark.get_xdata()[0] == T


def test_the_delay_study_page_shows_its_figures_with_the_commands_that_made_them():
    import re

    text = (ROOT / "docs" / "delay_study.md").read_text()
    figures = re.findall(r"\]\((figures/[^)]+\.png)\)", text)
    assert len(figures) == 4
    for fig in figures:
        png = ROOT / "docs" / fig
        assert png.read_bytes()[:4] == b"\x89PNG" and png.stat().st_size < 150_000, fig
        assert f"--png docs/{fig}" in text, f"{fig}: no command writes it"


def test_the_units_of_varied_fields():
    from cosim.plot import field_unit
    from cosim.scenario import load_scenario

    sc = load_scenario(str(TELEOP))
    expected = {
        "run.step": "s",                                            # the scenario schema
        "connections[0].delay,connections[1].delay": "s",          # tied paths: the first's
        "connections[0].link.jitter": "s",                         # the link model (docs/links.md)
        "connections[1].link.loss.p": "",                          # a probability
        "controllers.coupling_s.parameters.Kv": "N/m",             # the controller's parameter table
        "controllers[0].parameters.K_h": "N/m",                    # by index: hand (human_arm)
        "plants.master.parameters.M": "kg",                        # mass1d's variable M
        "plants.nobody.parameters.M": "",                          # unknown: no unit, no error
    }
    assert {path: field_unit(path, sc) for path in expected} == expected
