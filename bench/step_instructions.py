"""Benchmark: machine instructions per step of an inline run, counted by valgrind's callgrind.

    python bench/step_instructions.py SCENARIO [--steps 1000] [--no-record] [--tree DIR ...]

A count of instructions does not move with the machine's load (the same binary, inputs and
environment give the same total), so two trees can be compared on a busy machine where
wall times cannot. Each tree (``--tree``, default this checkout; give several to compare)
runs the scenario inline twice under ``valgrind --tool=callgrind``: for a few steps and
for ``--steps`` more; the difference over the extra steps is the loop's cost per step,
start-up and the end of the run cancelling out. Both threads count (the trace writer's
compression too), and instructions are not time (a cache miss costs more than an add),
so this is a yardstick for changes, not a real-time factor. Needs valgrind on PATH; each
run is about 50 times slower than without it. Prints per tree the two totals and the
instructions per step.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _instructions(tree: Path, scenario: Path, n_steps: int, h_ns: int, extra: list[str], tmp: str, *,
                  counted: bool = True) -> int:
    """Instructions of one run of `n_steps` steps by the code in `tree` (callgrind's total; 0 with
    `counted` false: a plain run, which builds what the cache lacks)."""
    out = Path(tmp) / "callgrind.out"
    stop = repr(n_steps * h_ns / 1e9)
    env = dict(os.environ, PYTHONPATH=str(tree), OPENBLAS_NUM_THREADS="1")
    grind = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}"] if counted else []
    cmd = [*grind, sys.executable, "-m", "cosim.cli", "run", str(scenario), "--set", f"run.stop_time={stop}", "--set", "run.mode=inline", "--no-progress",
           "--out", str(Path(tmp) / "run.mcap"), *extra]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tree)
    found = re.search(r"Collected : ([\d,]+)", proc.stderr) if counted else "plain"
    if proc.returncode not in (0, 3) or found is None:     # 3: diverged by design, counted up to there
        raise SystemExit(f"{tree}: {scenario.name} failed under valgrind:\n{proc.stderr[-1500:]}")
    return int(found.group(1).replace(",", "")) if counted else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", type=Path)
    ap.add_argument("--steps", type=int, default=1000, help="the steps counted (default 1000)")
    ap.add_argument("--no-record", action="store_true")
    ap.add_argument("--tree", action="append", type=Path, default=[], help="a checkout to run (default: this one)")
    args = ap.parse_args()
    if shutil.which("valgrind") is None:
        print("valgrind is not on PATH (Debian: apt install valgrind)", file=sys.stderr)
        return 2
    if args.steps < 1:
        print("--steps: give a positive number of steps", file=sys.stderr)
        return 2
    sys.path.insert(0, str(ROOT))
    from cosim.errors import CosimError
    from cosim.scenario import load_scenario

    try:
        h_ns = load_scenario(args.scenario).run.h_ns
    except CosimError as exc:
        print(exc, file=sys.stderr)
        return 2
    extra = ["--no-record"] if args.no_record else []
    scenario = args.scenario.resolve()
    print(f"{scenario.name}{' --no-record' if extra else ''}: instructions per step over {args.steps} steps")
    for tree in [t.resolve() for t in args.tree] or [ROOT]:
        with tempfile.TemporaryDirectory() as tmp:
            _instructions(tree, scenario, 10, h_ns, extra, tmp, counted=False)   # builds what the cache lacks
            short = _instructions(tree, scenario, 10, h_ns, extra, tmp)
            long = _instructions(tree, scenario, 10 + args.steps, h_ns, extra, tmp)
        print(f"  {str(tree):40s} {short:>14,d} {long:>14,d}  {(long - short) / args.steps:>10,.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
