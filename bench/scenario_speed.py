"""Real-time factor and where the time goes, for every scenario (issue: every run far faster than real time).

    python bench/scenario_speed.py [--runs 3] [--max-time 2.0] [--frames] [SCENARIO ...]

Runs each scenario in scenarios/ inline (``run.mode=inline``) for min(its stop time, 2 s)
of simulated time, each run in a fresh process (so start-up is measured as a user meets
it, FMUs cached), ``--runs`` times with the scenario's recording and as many with
``--no-record``, and prints per scenario the median real-time factor of both; then once
each under `cosim.profile` (as `cosim run --profile`), for the start-up (command to step 0,
the larger of the two) and the loop's phase shares of the recorded run. The real-time
factors are the plain runs': a profiled loop runs on timed wrappers, about half a
microsecond a call (until 2026-12-23 the factors were the profiled runs', which cost
teleop_1dof a third of its speed). Targets are printed beside the figures; the machine is noisy, so the
figures are medians and nothing here is a pass/fail test.

``--frames``: instead, for each scenario with a robot plant, the cost of Foxglove's frames
and scene (`cosim.foxglove`) at the default ``record.frames.rate`` (60 Hz): their
``foxglove frames`` phase (computed and written when the loop ends) per step and per
frame sample, and the ``recording`` phase per step with them and with
``record.frames.rate=0`` (the frames' taps run inside it), medians of runs alternating.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: real-time factor targets (with recording, without), from the issue
TARGETS = {"seed001_teleop_trocar": (5, 10), "seed001_teleop_figure8": (5, 10), "teleop_1dof": (30, 100)}
DEFAULT_TARGET = (5, None)
STARTUP_TARGET_S = 1.5


def _child(scenario: str, stop: str, record: bool, extra: list[str], *, profiled: bool) -> None:
    """One run in this process: print its figures as one JSON line. `profiled`: under `cosim.profile`
    (start-up phases and the loop's shares; the loop then runs on timed wrappers, which cost
    about half a microsecond a call: its real-time factor is not the plain run's)."""
    sys.path.insert(0, str(ROOT))
    from cosim.profile import Profile, activate, phase, process_age_s

    prof = None
    if profiled:
        prof = Profile()
        prof.add_startup("python start-up and imports", process_age_s())
        activate(prof)
    from cosim.runner import run
    from cosim.scenario import load_scenario

    with phase("load the scenario"):
        sc = load_scenario(scenario, overrides=[f"run.stop_time={stop}", "run.mode=inline", *extra])
    from cosim.errors import Diverged

    out = f"/tmp/cosim-bench-{Path(scenario).stem}.mcap"
    try:
        res = run(sc, out=out, record=record, profile=prof)
    except Diverged as exc:     # a scenario that diverges by design (seed003_sac_paper): timed up to there
        res = exc.result
    print(json.dumps({"rtf": res.real_time_factor, "sim": res.sim_time, "wall": res.wall_time, "steps": res.steps,
                      "status": res.status, "startup": sum(prof.startup.values()) if prof else None,
                      "profile": prof.as_dict() if prof else None}))


def _stop_time(path: Path, max_time: float) -> str:
    """min(stop time, max_time) as a whole number of steps, written exactly."""
    sys.path.insert(0, str(ROOT))
    from cosim.scenario import load_scenario

    sc = load_scenario(path)
    n = min(sc.run.n_steps, math.floor(max_time * 1e9 / sc.run.h_ns))
    return repr(n * sc.run.h_ns / 1e9)


def _one(path: Path, stop: str, record: bool, extra: tuple[str, ...] = (), *, profiled: bool = True) -> dict:
    cmd = [sys.executable, __file__, "--child", str(path), stop] + ([] if record else ["--no-record"])
    cmd += [] if profiled else ["--plain"]
    cmd += [f"--set={o}" for o in extra]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0:
        raise SystemExit(f"{path.name}: {proc.stderr.strip().splitlines()[-1] if proc.stderr else proc.returncode}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--max-time", type=float, default=2.0)
    ap.add_argument("--child", nargs=2, metavar=("SCENARIO", "STOP"), help=argparse.SUPPRESS)
    ap.add_argument("--no-record", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--plain", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--set", action="append", default=[], help=argparse.SUPPRESS)
    ap.add_argument("--frames", action="store_true", help="the cost of Foxglove's frames and scene instead")
    args = ap.parse_args()
    if args.child:
        _child(args.child[0], args.child[1], not args.no_record, args.set, profiled=not args.plain)
        return 0
    paths = [Path(s) for s in args.scenarios] or sorted((ROOT / "scenarios").glob("*.yaml"))
    if args.frames:
        return _frames(paths, args.runs, args.max_time)
    print(f"{'scenario':28s} {'sim s':>6s} {'rtf rec':>8s} {'target':>6s} {'rtf norec':>9s} {'target':>6s} "
          f"{'start s':>7s}  loop shares (recorded run)")
    for path in paths:
        stop = _stop_time(path, args.max_time)
        rec = [_one(path, stop, True, profiled=False) for _ in range(args.runs)]
        norec = [_one(path, stop, False, profiled=False) for _ in range(args.runs)]
        profiled = [_one(path, stop, True), _one(path, stop, False)]     # start-up and shares
        rtf_rec = statistics.median(r["rtf"] for r in rec)
        rtf_norec = statistics.median(r["rtf"] for r in norec)
        startup = max(r["startup"] for r in profiled)
        median_run = sorted(rec, key=lambda r: r["rtf"])[len(rec) // 2]
        loop, wall = profiled[0]["profile"]["loop"], profiled[0]["profile"]["loop_wall"] or 1.0
        shares = ", ".join(f"{name} {100 * s / wall:.0f}%" for name, s in sorted(loop.items(), key=lambda kv: -kv[1])
                           if s / wall >= 0.02)
        t_rec, t_norec = TARGETS.get(path.stem, DEFAULT_TARGET)
        ended = {r["status"] for r in rec + norec} - {"complete"}
        note = f" ({', '.join(sorted(ended))} at t = {median_run['sim']:.3g} s, timed up to there)" if ended else ""
        print(f"{path.stem:28s} {float(stop):6.3g} {rtf_rec:8.1f} {t_rec or '-':>6} {rtf_norec:9.1f} "
              f"{t_norec or '-':>6} {startup:7.2f}  {shares}{note}", flush=True)
    print(f"targets: real-time factor as listed (median of {args.runs}); start-up <= {STARTUP_TARGET_S} s")
    return 0


def _frames(paths: list[Path], runs: int, max_time: float) -> int:
    """``--frames``: the frames' own phase, and recording with and without them, per step."""
    sys.path.insert(0, str(ROOT))
    from cosim.scenario import load_scenario

    print(f"{'scenario':28s} {'steps':>6s} {'frames':>6s} {'fox us/step':>11s} {'us/frame':>8s} "
          f"{'rec us/step':>11s} {'rec, rate 0':>11s} {'loop us/step':>12s}")
    for path in paths:
        sc = load_scenario(path)
        if not any(p.fmu == "robot" for p in sc.plants):
            continue
        stop = _stop_time(path, max_time)
        with_, without = [], []
        for _ in range(runs):
            with_.append(_one(path, stop, True))
            without.append(_one(path, stop, True, ("record.frames.rate=0",)))
        steps = with_[0]["steps"] + 1
        samples = math.floor(float(stop) * sc.record.frames_rate + 1e-9) + 1

        def per_step(rows, key):
            return statistics.median(r["profile"]["loop"].get(key, 0.0) for r in rows) / steps * 1e6

        fox = per_step(with_, "foxglove frames")
        loop = statistics.median(r["profile"]["loop_wall"] for r in without) / steps * 1e6
        print(f"{path.stem:28s} {steps:6d} {samples:6d} {fox:11.2f} {fox * steps / samples:8.1f} "
              f"{per_step(with_, 'recording'):11.2f} {per_step(without, 'recording'):11.2f} {loop:12.1f}",
              flush=True)
    print(f"medians of {runs} runs each; loop us/step: the whole loop of the runs without frames")
    print(f"the frames' tap in the recorder: {_tap_us():.3f} us a recorded row (best of 5, 100 blocks of 256 rows)")
    return 0


def _tap_us() -> float:
    """`cosim.foxglove.FrameRecorder.take` alone, on seed001's row width (153 values), 60 Hz at h = 0.7 ms."""
    import time

    import numpy as np

    from cosim.foxglove import FrameRecorder, frame_grid
    from cosim.models import d2m2

    frames = FrameRecorder("robot", d2m2(), np.arange(40, 45), frame_grid(60.0, 10_000_000_000, 700_000))
    rows, walls, best = np.random.default_rng(0).random((256, 153)), np.zeros(256, dtype=np.int64), float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for b in range(100):
            frames.take((np.arange(256) + 256 * b) * 700_000, walls, rows)
        best = min(best, (time.perf_counter() - t0) / (100 * 256) * 1e6)
    return best


if __name__ == "__main__":
    sys.exit(main())
