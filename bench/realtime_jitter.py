"""Benchmark: pacing accuracy of realtime mode, 60 s at 1 kHz.

Runs scenarios/teleop_1dof.yaml in realtime mode (master and slave stations
as two processes over Zenoh on loopback, each paced to the wall clock from a
common start instant by sleeping, no busy-wait) and prints, per process, the
p50 / p99 / max lateness of step starts as a fraction of h and the number of
deadline misses (a step that starts a whole h or more late). Target: p99 <=
10 % of h and no misses on an idle machine.

Baseline, measured first in the same run: a bare Python loop paced the same
way (same sleep, same timer slack) doing 30 µs of arithmetic per step, no
cosim, no Zenoh: what the machine itself allows. bench/cpu_gaps.c measures
the floor under that: how often the machine takes the CPU from a program
that never sleeps.

    python bench/realtime_jitter.py [--stop-time 60]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.node import run_distributed  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402

TELEOP = Path(__file__).resolve().parents[1] / "scenarios" / "teleop_1dof.yaml"


def bare_loop(seconds: float, h_ns: int = 1_000_000):
    """Lateness (s) of a plain paced loop: the machine's own floor."""
    import time

    import numpy as np

    from cosim.node import _reduce_timer_slack

    _reduce_timer_slack()
    n = int(seconds * 1e9 / h_ns)
    t0 = time.monotonic_ns() + 10_000_000
    lat = np.zeros(n)
    for k in range(n):
        target = t0 + k * h_ns
        now = time.monotonic_ns()
        if now < target:
            time.sleep((target - now) * 1e-9)
            now = time.monotonic_ns()
        lat[k] = (now - target) * 1e-9
        sum(range(2000))  # about 30 us of work
    return lat


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--stop-time", type=float, default=60.0)
    args = parser.parse_args()
    h = 0.001
    import numpy as np

    base = bare_loop(args.stop_time)
    print(f"baseline: a bare paced Python loop, {args.stop_time:g} s at 1 kHz: p50/h "
          f"{np.percentile(base, 50) / h:.3f}, p99/h {np.percentile(base, 99) / h:.3f}, "
          f"max/h {base.max() / h:.3f}, misses {(base >= h).sum()}")
    with tempfile.TemporaryDirectory() as tmp:
        res = run_distributed(load_scenario(TELEOP, overrides=[f"run.stop_time={args.stop_time}",
                                                               "run.mode=realtime"]), out=f"{tmp}/rt.mcap")
    print(f"teleop_1dof realtime, {args.stop_time:g} s at 1 kHz, {res.steps} steps")
    print(f"{'process':>10} {'p50/h':>7} {'p99/h':>7} {'max/h':>7} {'misses':>7}  (target p99/h <= 0.10, 0 misses)")
    for node in ("master", "slave"):
        i = res.info
        print(f"{node:>10} {float(i[f'{node}.lateness_p50_s']) / h:>7.3f} {float(i[f'{node}.lateness_p99_s']) / h:>7.3f} "
              f"{float(i[f'{node}.lateness_max_s']) / h:>7.3f} {int(i[f'{node}.deadline_misses']):>7d}")


if __name__ == "__main__":
    main()
