"""Seed 002's one-DOF admittance control, run as a scenario (issue 2, item 8)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from cosim.errors import Diverged
from cosim.runner import run
from cosim.scenario import load_scenario
from cosim.trace import message_decoder, read_trace

SCENARIO = ROOT / "scenarios" / "admittance_1dof.yaml"
F, KD, P, X0 = 1.0, 100.0, 5000.0, 0.0


def final_x(tmp_path, overrides=()):
    sc = load_scenario(SCENARIO, overrides=overrides)
    out = tmp_path / "t.mcap"
    run(sc, out=str(out))
    xs = [m["x"] for _, _, m in read_trace(out, topics=["/plants/mass"])]
    return xs


def test_law_13_settles_at_eq_17(tmp_path):
    # eq. (17): the PD loop's stiffness P in series with Kd
    expected = X0 + F * (KD + P) / (KD * P)
    xs = final_x(tmp_path)
    # 0.5 % as the issue asks; after 4.5 s the slowest mode (about 2.6 s^-1 decay)
    # has decayed by e^-11, far below it.
    assert xs[-1] == pytest.approx(expected, rel=5e-3)
    # and it is not the corrected value: the two differ by 2 %
    assert abs(xs[-1] - F / KD) / (F / KD) > 0.015


def test_law_18_settles_at_F_over_Kd(tmp_path):
    xs = final_x(tmp_path, ["controllers.adm.parameters.corrected=true"])
    assert xs[-1] == pytest.approx(X0 + F / KD, rel=5e-3)


def test_before_the_step_the_mass_rests(tmp_path):
    xs = final_x(tmp_path)
    assert max(abs(x) for x in xs[:500]) == 0.0  # t < 0.5 s: no force, no motion


def test_target_inertia_below_robot_mass_is_unstable(tmp_path):
    # eq. (12): Md must exceed M; with Md = 1 kg < M = 2 kg the admittance loop diverges
    sc = load_scenario(SCENARIO, overrides=["controllers.adm.parameters.Md=1.0"])
    with pytest.raises(Diverged) as info:
        run(sc, out=str(tmp_path / "u.mcap"))
    assert "mass.x" in info.value.what
    assert info.value.result.status == "diverged"
    assert info.value.result.sim_time < 5.0


def test_unstable_run_exits_3_and_leaves_a_valid_trace(tmp_path, cosim_env):
    out = tmp_path / "u.mcap"
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(SCENARIO), "--out", str(out),
                           "--set", "controllers.adm.parameters.Md=1.0", "--no-progress"],
                          capture_output=True, text=True, env=cosim_env)
    assert proc.returncode == 3, proc.stderr
    assert "diverged" in proc.stdout and "Traceback" not in proc.stderr
    from mcap.reader import make_reader

    with open(out, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        xs = [message_decoder(s, c)(m.data) for s, c, m in reader.iter_messages(topics=["/plants/mass"])]
    assert meta["cosim.status"]["status"] == "diverged"
    assert xs and all(np.isfinite(float(m["x"])) for m in xs)
