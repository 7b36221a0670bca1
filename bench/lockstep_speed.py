"""Benchmark: teleop_1dof with master and slave in two processes (lockstep) against inline.

For a master-slave link delay of 0, 1 and 5 steps (h = 1 ms), runs
scenarios/teleop_1dof.yaml inline and in lockstep with the master and slave
stations as separate node processes over Zenoh on loopback, both in this run,
and prints the wall time of each (lockstep: from START to the last step, the
processes' start-up reported apart) and the speed ratio inline_wall /
lockstep_wall (target >= 0.5 at a 5-step delay). Recording is on in both, as
a user would run them.

    python bench/lockstep_speed.py [--stop-time 5]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.node import run_distributed  # noqa: E402
from cosim.orchestrator import run  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402

TELEOP = Path(__file__).resolve().parents[1] / "scenarios" / "teleop_1dof.yaml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--stop-time", type=float, default=5.0)
    args = parser.parse_args()
    print(f"teleop_1dof, {args.stop_time:g} s at h = 1 ms, master and slave stations as two processes")
    print(f"{'delay':>12} {'inline s':>9} {'lockstep s':>11} {'set-up s':>9} {'speed ratio':>12}  (target >= 0.5 at 5)")
    with tempfile.TemporaryDirectory() as tmp:
        for steps in (0, 1, 5):
            d = steps * 0.001
            sets = [f"run.stop_time={args.stop_time}", f"connections[0].delay={d}", f"connections[1].delay={d}"]
            inline = run(load_scenario(TELEOP, overrides=sets), out=f"{tmp}/i.mcap")
            dist = run_distributed(load_scenario(TELEOP, overrides=[*sets, "run.mode=lockstep"]),
                                   out=f"{tmp}/l.mcap")
            print(f"{steps:>6} steps {inline.wall_time:>9.3f} {dist.wall_time:>11.3f} "
                  f"{float(dist.info['setup_s']):>9.2f} {inline.wall_time / dist.wall_time:>12.2f}")


if __name__ == "__main__":
    main()
