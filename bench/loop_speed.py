"""The step loop's wall time, this tree against a reference commit, run by run in turn.

    python bench/loop_speed.py [--base HEAD] [--rounds 4] [--runs 8] [--no-record] SCENARIO ...

For a change to the step loop (cosim/orchestrator.py, the C stepper) whose gain is a few
per cent: `bench/scenario_speed.py`'s real-time factors, one process a run, spread by more
than that on this machine. Here each round starts one process of the reference (a ``git
worktree`` of ``--base``) and one of this tree, in turn; each process loads the scenario
once and runs it inline ``--runs`` times (`cosim.runner.run`, warm: FMUs instantiated
afresh, imports and designs done), and reports its best loop wall time (`RunResult.wall_time`,
step 0 to the end). Printed per scenario: each side's best over the rounds, the median of
the rounds' bests, and the ratio of the best times (this tree / reference: below 1 is
faster). The best is the figure to compare: the machine's noise only ever adds time.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from same_results import ROOT, base_commit, reference_tree

#: runs one tree's loop `runs` times in a fresh process: its best and median wall time, s
_CHILD = """
import json, logging, os, sys
sys.path.insert(0, sys.argv[1])
logging.disable(logging.WARNING)
from cosim.runner import run
from cosim.scenario import load_scenario
sc = load_scenario(sys.argv[2])
walls = sorted(run(sc, out=sys.argv[3], record=sys.argv[5] == "1").wall_time for _ in range(int(sys.argv[4])))
print(json.dumps([walls[0], walls[len(walls) // 2]]))
"""


def _best(tree: Path, scenario: Path, runs: int, record: bool, out: Path) -> float:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-c", _CHILD, str(tree), str(scenario), str(out), str(runs),
                           "1" if record else "0"], cwd=tree, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{tree}: {proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else proc.returncode}")
    return json.loads(proc.stdout.strip().splitlines()[-1])[0]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="+", type=Path)
    ap.add_argument("--base", default="HEAD", help="reference commit (default HEAD)")
    ap.add_argument("--rounds", type=int, default=4, help="processes per side, in turn (default 4)")
    ap.add_argument("--runs", type=int, default=8, help="runs per process (default 8)")
    ap.add_argument("--no-record", action="store_true", help="run without recording")
    args = ap.parse_args(argv)
    bad = [s for s in args.scenarios if not s.is_file()]
    if bad or args.rounds < 1 or args.runs < 1:
        print(f"loop_speed: {bad[0]}: no such scenario file" if bad else "loop_speed: --rounds and --runs are >= 1",
              file=sys.stderr)
        return 2
    commit = base_commit(args.base, "loop_speed")
    if commit is None:
        return 2
    record = not args.no_record
    with reference_tree(commit) as base_tree, tempfile.TemporaryDirectory(prefix="loop-speed-") as tmp:
        print(f"reference: {args.base} ({commit[:10]}); this tree: {ROOT}; {args.rounds} rounds of {args.runs} runs, "
              f"recording {'on' if record else 'off'}")
        print(f"{'scenario':34s} {'reference best':>15s} {'this best':>10s} {'ref median':>11s} {'this median':>12s}"
              f" {'ratio':>6s}")
        for s in args.scenarios:
            ref, this = [], []
            for _ in range(args.rounds):
                ref.append(_best(base_tree, s.resolve(), args.runs, record, Path(tmp) / "ref.mcap"))
                this.append(_best(ROOT, s.resolve(), args.runs, record, Path(tmp) / "this.mcap"))
            print(f"{s.stem:34s} {min(ref) * 1e3:12.2f} ms {min(this) * 1e3:7.2f} ms "
                  f"{statistics.median(ref) * 1e3:8.2f} ms {statistics.median(this) * 1e3:9.2f} ms "
                  f"{min(this) / min(ref):6.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
