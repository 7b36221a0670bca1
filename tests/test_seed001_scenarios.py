"""Seed 001 scenarios: haptic teleoperation of the D2M2 with AOB task control and the trocar.

Paper (Section V, eq. 50): RMS task errors 0.87 / 0.79 / 0.49 mm in x / y / z, mean d_tr
2.62 mm; conclusions: "tracking errors below 1 mm", "null space position errors below
3 mm", on the real D2M2 with a surgeon at the Phantom.

Two kinds of scenario (docs/seed001_rig.md):

- ``seed001_paper_rig.yaml`` runs the paper's rig as far as the paper describes it: a
  band-limited 3-D hand, the Phantom's 3-R kinematics, Td = 5h on the slave's torque
  command (the whole loop, eq. 1), the null robot's AOB (Fig. 5, Table I), a controller
  model 10-20 % off the plant, joint friction it does not know, a quantised, noisy force
  sensor. Its full run is judged against the paper's numbers (slow tests); short runs check
  the set-up: lockstep equals inline, Td sits on the torque, the sensor's noise and
  quantum are the stated ones, the hand's motion is the stated one.
- ``seed001_teleop_trocar.yaml`` / ``seed001_teleop_figure8.yaml``: the easier experiment
  (a planar intent, exact model, no friction, Td on the observer's inputs, a PD null
  robot), kept as a comparison and checked by regression values only.

Metrics: `read_series` pulls one field of one trace topic, `rms_error` is the per-axis RMS
of reference minus measurement, `trocar_distances` is eq. 43 computed from the robot FMU's
own tip position and orientation (independent of the controller's d_tr output).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.metrics import read_series, rms_error, trocar_distances
from cosim.wiring import resolve_system
from test_two_hosts import env, hosts  # noqa: F401  (fixtures of the two-host test)

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
H = 0.0007
BETA_P = 0.7
INSTRUMENT_BASE = np.array([0.0, 0.0, 0.4])  # m, P_init in the tool frame (the scenarios' value)
T_SKIP = 0.5  # s: the start transient of the planar scenarios (the hand starts moving, the slave at rest)
T_FADE = 1.0  # s: the rig's hand fades in over its first second; metrics start after it
PAPER_RMS = np.array([0.87e-3, 0.79e-3, 0.49e-3])  # m, eq. 50
PAPER_D_TR = 2.62e-3  # m, Section V


# --- running the scenarios ---------------------------------------------------------------------


def _load(name: str, overrides: tuple[str, ...] = ()):
    from cosim.scenario import load_scenario

    return load_scenario(str(SCENARIOS / f"{name}.yaml"), overrides=overrides)


def _run(name: str, tmp_path: Path, overrides: tuple[str, ...] = (), skip: float = T_SKIP) -> dict:
    """Run a scenario; return the metrics of Section V and the signals they come from."""
    from cosim.runner import run

    scenario = _load(name, overrides)
    out = tmp_path / f"{name}.mcap"
    result = run(scenario, out=str(out))
    assert result.status == "complete"
    start = int(round(skip / H)) * int(round(H * 1e9))
    _, x_s = read_series(out, "/plants/robot", "p", start_ns=start)
    _, R = read_series(out, "/plants/robot", "R", start_ns=start)
    _, x_m = read_series(out, "/plants/dev", "p", start_ns=start)
    # the master position as the slave received it (after the network delay)
    _, x_m_recv = read_series(out, "/links/dev/p/ts/x_m", "value", start_ns=start)
    if x_m_recv.size == 0:  # delay 0: a plain buffer copy, no link in the trace
        x_m_recv = x_m
    _, d_tr_ctrl = read_series(out, "/controllers/ops", "d_tr", start_ns=start)
    trocar = dict(next(c for c in scenario.controllers if c.name == "ops").params())["trocar"]
    d_tr = trocar_distances(x_s, R, trocar, INSTRUMENT_BASE)
    return {
        "rms": rms_error(BETA_P * x_m_recv, x_s),        # what the slave's coupling sees
        "rms_master": rms_error(BETA_P * x_m, x_s),      # against the master now (adds the delay)
        "d_tr": d_tr, "d_tr_ctrl": d_tr_ctrl, "x_s": x_s, "x_m": x_m, "trace": out, "scenario": scenario,
    }


# --- set-up --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["seed001_teleop_trocar", "seed001_teleop_figure8"])
def test_planar_scenarios_wire_with_td_on_the_observer_inputs(name):
    """The easier experiment: network 8 steps each way, Td = 5h on every link into the aob."""
    from cosim.wiring import build_wiring

    scenario = _load(name)
    build_wiring(scenario, resolve_system(scenario))
    delays = {(str(c.src), str(c.dst)): c.link.min_delay_steps(scenario.run.h_ns)
              for c in scenario.connections if c.link is not None}
    assert delays[("dev.p", "ts.x_m")] == 8 and delays[("robot.p", "tm.x_s")] == 8
    assert [v for (s, d), v in delays.items() if d.startswith("aob.")] == [5, 5, 5]
    stations = dict(scenario.stations)
    assert set(stations["master"]) == {"dev", "tm"}
    assert {"robot", "ts", "aob", "ops"} <= set(stations["slave"])


def test_the_rig_puts_td_on_the_torque_and_runs_the_paper_s_design():
    """seed001_paper_rig: Td = 5h only on ops.tau -> robot.tau (eq. 1: the whole slave loop),
    the network 8 steps each way between the stations, nothing else delayed; Table I's
    task row in the aob, its null rows in the null robot's AOB, and the plant's friction on."""
    from cosim.wiring import build_wiring

    scenario = _load("seed001_paper_rig")
    build_wiring(scenario, resolve_system(scenario))
    delays = {(str(c.src), str(c.dst)): c.link.min_delay_steps(scenario.run.h_ns)
              for c in scenario.connections if c.link is not None}
    assert delays == {("dev.p", "ts.x_m"): 8, ("robot.p", "tm.x_s"): 8, ("ops.tau", "robot.tau"): 5}
    stations = dict(scenario.stations)
    assert set(stations["master"]) == {"dev", "hand", "tm"}
    assert set(stations["slave"]) == {"robot", "env", "ts", "fs", "aob", "ops"}
    params = {c.name: dict(c.params()) for c in scenario.controllers}
    aob, ops = params["aob"], params["ops"]
    assert (aob["K2"], aob["Ks"], aob["tau"], aob["Q11"], aob["Qii"], aob["Qp"], aob["R"]) == (
        5.0, 300.0, 0.05, 1e-9, 1e-12, 1e-3, 100.0)
    assert ops["null_control"] == "aob"
    assert (ops["tau_null"], ops["null_Q11"], ops["null_Qii"], ops["null_Qp"], ops["null_R"]) == (
        0.0035, 0.7, 1e-12, 3500.0, 100.0)
    assert aob["Td"] == ops["null_Td"] == pytest.approx(5 * H)
    scale = np.asarray(ops["inertia_scale"])
    assert np.all(np.abs(scale - 1.0) >= 0.1 - 1e-12) and np.all(np.abs(scale - 1.0) <= 0.2 + 1e-12)
    robot = dict(next(p for p in scenario.plants if p.name == "robot").parameters)
    assert np.all(np.asarray(robot["f_coulomb"]) > 0) and np.all(np.asarray(robot["b_visc"]) > 0)


def test_cosim_check_passes_unpatched():
    from cosim.cli import main

    for name in ("seed001_teleop_trocar", "seed001_paper_rig"):
        assert main(["check", str(SCENARIOS / f"{name}.yaml")]) == 0


def test_the_rig_hand_is_band_limited_in_all_three_axes():
    """The rig's intent (controllers.human, band-limited): over 200 s, 10 mm RMS per axis
    (within 3 %: the sines' beat over a finite window), 99 % of its power in 0.2-1.0 Hz (the
    fade-in's 1 s spreads a little outside), the three axes uncorrelated (|r| < 0.2), and an
    RMS speed equal to sqrt(sum (a w)^2 / 2) of the design (3 %, as the position)."""
    from controllers.human import intent_multisine, multisine_design

    params = dict(next(c for c in _load("seed001_paper_rig").controllers if c.name == "hand").params())
    n, rms = 3, np.asarray(params["multisine_rms"], dtype=float)
    omega, phase, amplitude = multisine_design(n=n, rms=rms, band=tuple(params["band"]),
                                               components=params["components"], seed=params["seed"])
    center = np.asarray(params["center"])
    dt, T = 0.01, 200.0
    t = np.arange(0.0, T, dt)
    xv = [intent_multisine(tk, center=center, omega=omega, phase=phase, amplitude=amplitude,
                           fade_in=params["fade_in"]) for tk in t]
    x = np.array([a for a, _ in xv]) - center
    v = np.array([b for _, b in xv])
    steady = t >= params["fade_in"]
    xs = x[steady] - x[steady].mean(axis=0)
    np.testing.assert_allclose(np.sqrt(np.mean(xs**2, axis=0)), rms, rtol=0.03)
    spectrum = np.abs(np.fft.rfft(x, axis=0)) ** 2
    f = np.fft.rfftfreq(len(t), dt)
    inside = (f >= 0.2 - 2 / T) & (f <= 1.0 + 2 / T)
    assert np.all(spectrum[inside].sum(axis=0) > 0.99 * spectrum[1:].sum(axis=0))
    r = np.corrcoef(xs.T)
    assert np.all(np.abs(r[np.triu_indices(3, 1)]) < 0.2)
    speed_design = np.sqrt(np.sum((amplitude * omega) ** 2, axis=1) / 2)
    np.testing.assert_allclose(np.sqrt(np.mean(v[steady] ** 2, axis=0)), speed_design, rtol=0.03)


@pytest.fixture(scope="module")
def rig_short(tmp_path_factory):
    """The rig for 2.1 s (3000 steps): the hand fades in and moves for 1.1 s."""
    return _run("seed001_paper_rig", tmp_path_factory.mktemp("rig"), ("run.stop_time=2.1",), skip=T_FADE)


def test_the_rig_short_run_has_td_on_the_torque_and_the_stated_sensor(rig_short):
    """From the trace of a 2.1 s run:

    - the torque the robot receives is ops.tau of 5 steps before, bit for bit (Td = 5h on the
      loop);
    - the force the aob tracks, rotated back into the sensor's frame (-R^T f, R the plant's
      orientation), is a multiple of the 0.025 N quantum on every channel (to 1e-12 N), and
      its standard deviation is sqrt(0.02^2 + 0.025^2 / 12) = 0.0213 N (Gaussian noise plus
      the quantiser's uniform error; 5 %: the estimate's spread for 3000 samples is 1.3 %) in
      free space, where the true force is 0;
    - eq. 43 from the plant's R equals the controller's d_tr output to 1 um;
    - the Phantom's tip moves in all three axes (over 3 mm each in 1.1 s of motion)."""
    out = rig_short["trace"]
    t_ops, tau = read_series(out, "/controllers/ops", "tau")
    t_link, tau_recv = read_series(out, "/links/ops/tau/robot/tau", "value")
    assert np.array_equal(t_ops, t_link)
    assert np.array_equal(tau_recv[5:], tau[:-5])
    _, f = read_series(out, "/controllers/fs", "f")
    _, R = read_series(out, "/plants/robot", "R")
    F = -np.einsum("kji,kj->ki", R.reshape(-1, 3, 3), f)  # -R^T f: the quantised sensor channels
    q = F / 0.025
    assert np.max(np.abs(q - np.round(q))) * 0.025 < 1e-12
    assert np.std(F, axis=0) == pytest.approx(np.full(3, np.hypot(0.02, 0.025 / np.sqrt(12))), rel=0.05)
    np.testing.assert_allclose(rig_short["d_tr"], rig_short["d_tr_ctrl"], atol=1e-6)
    assert np.all(np.ptp(rig_short["x_m"], axis=0) > 3e-3)


def test_regression_rig_short_run(rig_short):
    """Regression values of the 2.1 s rig run (metrics from t = 1 s; the code's own output of
    2026-12-23, not the paper's: the paper's claims are judged on the full run)."""
    np.testing.assert_allclose(rig_short["rms"], REGRESSION_RIG_SHORT_RMS, rtol=1e-3)
    assert rig_short["d_tr"].mean() == pytest.approx(REGRESSION_RIG_SHORT_D_TR, rel=1e-3)


REGRESSION_RIG_SHORT_RMS = np.array([1.51907e-3, 2.17530e-3, 0.780240e-3])
REGRESSION_RIG_SHORT_D_TR = 0.181445e-3


def test_the_rig_in_lockstep_gives_the_inline_trace(tmp_path):
    """Master and slave stations as two processes over Zenoh at h = 0.7 ms (run.mode lockstep):
    every message payload and log time of the trace is the inline run's, bit for bit
    (0.7 s, 1000 steps)."""
    from cosim.runner import run
    from test_distributed import payloads

    inline, lockstep = tmp_path / "inline.mcap", tmp_path / "lockstep.mcap"
    run(_load("seed001_paper_rig", ("run.stop_time=0.7",)), out=str(inline))
    res = run(_load("seed001_paper_rig", ("run.stop_time=0.7", "run.mode=lockstep")), out=str(lockstep))
    assert res.status == "complete" and res.steps == 1000
    a, b = payloads(inline), payloads(lockstep)
    assert sorted(a) == sorted(b)
    for topic in a:
        assert a[topic] == b[topic], topic


@pytest.mark.slow
def test_the_rig_across_two_hosts_gives_the_inline_trace(tmp_path, hosts, env):
    """The master station and the orchestrator on host A, the slave station on host B (two
    network namespaces joined by a veth, as tests/test_two_hosts.py makes them), lockstep at
    h = 0.7 ms for 0.7 s: the trace is the inline run's, bit for bit."""
    from cosim.runner import run
    from test_distributed import payloads
    from test_two_hosts import run_with_the_slave_on_host_b

    h = hosts(2)
    sets = ["run.mode=lockstep", "run.stop_time=0.7"]
    out = tmp_path / "two_hosts.mcap"
    run_with_the_slave_on_host_b(h, env, out, sets, scenario=SCENARIOS / "seed001_paper_rig.yaml")
    inline = tmp_path / "inline.mcap"
    run(_load("seed001_paper_rig", ("run.stop_time=0.7",)), out=str(inline))
    assert payloads(inline) == payloads(out)


# --- the paper's claims, on the full rig run -----------------------------------------------------


@pytest.fixture(scope="module")
def rig_full(tmp_path_factory):
    return _run("seed001_paper_rig", tmp_path_factory.mktemp("rig_full"), skip=T_FADE)


@pytest.mark.slow
def test_rig_rms_task_errors_have_the_paper_s_order_of_magnitude(rig_full):
    """Eq. 50: RMS task errors 0.87 / 0.79 / 0.49 mm. Reproduced: each axis within a factor 3
    of the paper's, either way. Why that tolerance: the paper gives neither the D2M2's link
    data and friction nor the hand's motion (Fig. 6 is a plot), so the simulated robot's
    masses, friction and hand are ours (docs/seed001_rig.md); a factor 3 is what 'the same
    order of magnitude' can mean with those unknown. Found 2.06 / 1.84 / 0.71 mm (ratios 2.4,
    2.3, 1.4). Not reproduced: the conclusions' "tracking errors below 1 mm" (x and y are
    about 2 mm); the report says so."""
    ratio = rig_full["rms"] / PAPER_RMS
    assert np.all((ratio > 1 / 3) & (ratio < 3)), ratio


@pytest.mark.slow
def test_rig_trocar_distance_is_below_the_paper_s(rig_full):
    """Section V: mean d_tr 2.62 mm; conclusions: "null space position errors below 3 mm".
    Reproduced: the bound (max d_tr below 3 mm: 0.84 mm found) and a mean below the paper's;
    not reproduced: the paper's value, which is 10 times the 0.26 mm found (fail in the
    report, outside a factor 3). On the real robot the instrument's and the trocar's
    calibration, link flexibility and the virtual parallelogram add to d_tr; none of them
    is in the simulated D2M2 (docs/seed001_rig.md)."""
    d = rig_full["d_tr"]
    assert d.max() < 3e-3
    assert d.mean() < PAPER_D_TR
    np.testing.assert_allclose(d, rig_full["d_tr_ctrl"], atol=1e-6)


@pytest.mark.slow
def test_regression_rig_full_run(rig_full):
    """Regression values of the full 9.8 s rig run (the code's output of 2026-12-23)."""
    np.testing.assert_allclose(rig_full["rms"], REGRESSION_RIG_FULL_RMS, rtol=1e-3)
    assert rig_full["d_tr"].mean() == pytest.approx(REGRESSION_RIG_FULL_D_TR, rel=1e-3)


REGRESSION_RIG_FULL_RMS = np.array([2.05929e-3, 1.84003e-3, 0.707795e-3])
REGRESSION_RIG_FULL_D_TR = 0.258286e-3


@pytest.mark.slow
def test_the_rig_in_realtime_runs_and_its_numbers_differ_from_lockstep(tmp_path):
    """run.mode realtime, 2.1 s: the two stations paced to the wall clock at h = 0.7 ms. The
    run completes, or ends 'late' when the slave misses more than 1 % of its deadlines (its
    step takes most of the 0.7 ms on the project's machine: docs/BENCHMARKS.md), with its
    results in the trace either way; the real transport latency adds to the injected
    5.6 ms, so the master position the slave receives is not the inline run's."""
    from cosim.runner import run

    res = run(_load("seed001_paper_rig", ("run.stop_time=2.1", "run.mode=realtime")), out=str(tmp_path / "rt.mcap"))
    assert res.status in ("complete", "late")
    inline = tmp_path / "inline.mcap"
    run(_load("seed001_paper_rig", ("run.stop_time=2.1",)), out=str(inline))
    _, a = read_series(inline, "/links/dev/p/ts/x_m", "value")
    _, b = read_series(tmp_path / "rt.mcap", "/links/dev/p/ts/x_m", "value")
    assert a.shape == b.shape and not np.array_equal(a, b)


# --- the easier experiment: regression values ----------------------------------------------------


def test_regression_circle_one_period(tmp_path):
    """seed001_teleop_trocar for one 4 s circle (4.2 s, metrics from 0.5 s): the code's values
    of 2026-12-23 (RMS per axis, mean d_tr), and two checks that do not depend on them: eq.
    43 from the plant's R equals the controller's d_tr output to 1 um, and the slave draws
    the scaled circle (x-y extent 2 beta_p r = 42 mm within 5 %)."""
    r = _run("seed001_teleop_trocar", tmp_path, ("run.stop_time=4.2",))
    np.testing.assert_allclose(r["rms"], REGRESSION_CIRCLE_RMS, rtol=1e-3, atol=1e-9)
    assert r["d_tr"].mean() == pytest.approx(REGRESSION_CIRCLE_D_TR, rel=1e-3)
    np.testing.assert_allclose(r["d_tr"], r["d_tr_ctrl"], atol=1e-6)
    extent = np.ptp(r["x_s"], axis=0)
    assert abs(extent[0] - 2 * BETA_P * 0.03) < 0.05 * 2 * BETA_P * 0.03
    assert abs(extent[1] - 2 * BETA_P * 0.03) < 0.05 * 2 * BETA_P * 0.03


REGRESSION_CIRCLE_RMS = np.array([0.140066e-3, 0.271000e-3, 8.96519e-8])
REGRESSION_CIRCLE_D_TR = 1.83502e-5


def test_regression_figure_eight_one_period(tmp_path):
    """seed001_teleop_figure8 for one figure-eight in y-z (4.2 s): the code's values of
    2026-12-23, and z (the prismatic column, task inertia 7.1 kg) really driven: over the
    second half the hand's z extent is over 20 mm and the slave's at least 90 % of beta_p
    times it."""
    r = _run("seed001_teleop_figure8", tmp_path, ("run.stop_time=4.2",))
    np.testing.assert_allclose(r["rms"], REGRESSION_FIGURE8_RMS, rtol=1e-3, atol=1e-9)
    assert r["d_tr"].mean() == pytest.approx(REGRESSION_FIGURE8_D_TR, rel=1e-3)
    half = len(r["x_s"]) // 2
    z_s, z_m = np.ptp(r["x_s"][half:, 2]), np.ptp(r["x_m"][half:, 2])
    assert z_m > 0.02
    assert z_s > 0.9 * BETA_P * z_m


REGRESSION_FIGURE8_RMS = np.array([1.44627e-8, 0.271306e-3, 0.438355e-3])
REGRESSION_FIGURE8_D_TR = 1.98112e-5


def test_adding_the_aob_force_estimate_diverges_on_the_light_d2m2_wrist(tmp_path):
    """Eq. 40 taken literally (use_f_hat: true) diverges within 0.5 s on this d2m2 model.

    In free space the AOB's force estimate is no real force; added to the command it
    accelerates the tip by f_hat / Lambda, and this model's task inertia is 0.034 kg in x
    and y (the light wrist swings the 0.4 m instrument). That is why the scenarios set
    use_f_hat: false (docs/seed001_rig.md).
    """
    from cosim.errors import CosimError
    from cosim.runner import run
    from cosim.scenario import parse_scenario

    path = SCENARIOS / "seed001_teleop_trocar.yaml"
    text = path.read_text()
    wire = "  - {from: aob.a, to: ops.f_star}\n"
    assert wire in text and "aob.f_hat" not in text
    text = text.replace(wire, wire + "  - {from: aob.f_hat, to: ops.f_hat}\n")
    scenario = parse_scenario(text, file=str(path),
                              overrides=("run.stop_time=0.7", "controllers.ops.parameters.use_f_hat=true"))
    with pytest.raises(CosimError, match="diverged"):
        run(scenario, out=str(tmp_path / "fhat.mcap"))


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.0, 0.021, 0.0504])
def test_network_delay_sweep_stays_stable(tmp_path, delay):
    """Master-slave delay 0 / 21 / 50.4 ms each way (0, 30, 72 steps) on the planar circle: the
    loop stays stable, the slave's own tracking (against the master as received) stays below
    1 mm, and the error against the master's current position grows with the delay (about v
    delay, v = 2 pi beta_p r / 4 s = 33 mm/s)."""
    r = _run("seed001_teleop_trocar", tmp_path, ("run.stop_time=4.2", f"connections[0].delay={delay}",
                                                 f"connections[1].delay={delay}"))
    assert np.all(r["rms"] < 1e-3)
    v = 2 * np.pi * BETA_P * 0.03 / 4.0
    # the lag adds a 90-degree-shifted error of amplitude v*delay per axis: RMS v*delay/sqrt(2)
    assert np.all(r["rms_master"][:2] < r["rms"][:2] + v * delay / np.sqrt(2) * 1.2 + 1e-5)
