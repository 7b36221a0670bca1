"""Same results, faster (issue 10 item 3): does the current tree's run agree with a reference commit's?

    python bench/same_results.py [--base HEAD] [--candidate DIR] [--jobs 2] [--max-time S] [--keep DIR] SCENARIO ...

A run's trace is not a property of the code alone: the unchanged code's trace differs between
OpenBLAS kernels on one machine (``OPENBLAS_CORETYPE``), by 1e-12 of a field's range in
seed 001 and by 0.1 in seed003_sac, whose adaptive loop amplifies the last bit. So each
scenario is run (inline, ``OPENBLAS_NUM_THREADS=1``, each run a ``python -m cosim.cli run
... --out`` subprocess):

- by the reference code, a ``git worktree`` of ``--base`` (default HEAD), under the default
  kernel and under ``OPENBLAS_CORETYPE`` = Haswell, Sandybridge and Prescott;
- by the candidate, the current tree (or ``--candidate DIR``, e.g. a snapshot of it), under
  the default kernel.

Every field both traces share (`cosim.metrics.compare_traces`, the logic of ``cosim trace
diff --tol``) passes when the candidate's largest difference from the reference (default
kernel) is at most

    max(1e-12 x the field's largest |value|,  10 x the reference's own kernel difference),

the kernel difference being the larger of Haswell vs Sandybridge and Haswell vs Prescott.
The factor 10: a faster step injects a few ulp per step at other operations than a kernel
change does, so its amplified difference can be a small multiple of one kernel change's.
A scenario whose traces use no BLAS-sensitive code has an envelope of 0 and must meet
1e-12. A run that diverges (exit 3, e.g. seed003_sac_paper's law by design) is compared up to
where it stopped, and the candidate must diverge too. Prints per scenario and field the
candidate's difference, the envelope and the verdict (only the failing and the closest five fields unless ``--all``); exits 1 if any
field fails, 2 on bad input.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
KERNELS = ("Haswell", "Sandybridge", "Prescott")
REL = 1e-12      # the issue's bar: 1e-12 x a field's largest |value|
FACTOR = 10.0    # x the reference's own kernel difference


#: exit status of a run that diverged (cosim.errors): its trace up to that step is compared too
DIVERGED = 3


def _run(tree: Path, scenario: Path, out: Path, coretype: str | None, overrides: list[str]) -> int:
    """One inline run of `scenario` by the code in `tree`, its trace at `out`; its exit status (0 or DIVERGED)."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(tree))
    env.pop("OPENBLAS_CORETYPE", None)
    if coretype:
        env["OPENBLAS_CORETYPE"] = coretype
    cmd = [sys.executable, "-m", "cosim.cli", "run", str(scenario), "--out", str(out), "--no-progress",
           "--set", "run.mode=inline", *[a for o in overrides for a in ("--set", o)]]
    proc = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    if proc.returncode == DIVERGED and out.is_file():  # a scenario that diverges by design (seed003_sac_paper)
        return DIVERGED
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
        raise RuntimeError(f"{scenario.name} ({tree}, {coretype or 'default kernel'}): exit {proc.returncode}: "
                           + " | ".join(tail))
    return 0


def _series(path: Path) -> dict[tuple[str, str], tuple[np.ndarray, list]]:
    """Every field of a trace, read once with `cosim.trace.read_trace`: {(topic, field): (times ns, values)}."""
    from cosim.trace import read_trace, trace_info

    fields = {topic: ch.fields for topic, ch in trace_info(path).channels.items()}  # cosim's own channels
    cols: dict[tuple[str, str], tuple[list, list]] = {}
    for topic, t_ns, msg in read_trace(path, topics=sorted(fields)):
        for field in fields[topic]:
            if field in msg:
                times, values = cols.setdefault((topic, field), ([], []))
                times.append(t_ns)
                values.append(msg[field])
    out = {}
    for key, (times, values) in cols.items():  # one sample per time, the last (as compare_traces keeps it)
        last = {t: i for i, t in enumerate(times)}
        out[key] = (np.array(list(last), dtype=np.int64), [values[i] for i in last.values()])
    return out


def _diffs(a: dict, b: dict) -> dict[tuple[str, str], dict]:
    """`cosim.metrics.compare_traces`' figures (``cosim trace diff``) of two `_series`, field by field.

    ``max_abs``: the largest |a - b| over the common sample times and elements (NaN and a
    differing text field count as inf); ``scale``: the field's largest |value| there, in either
    trace; ``samples``: the number of common times.
    """
    out = {}
    for key in sorted(a.keys() & b.keys()):
        (ta, va), (tb, vb) = a[key], b[key]
        _, ia, ib = np.intersect1d(ta, tb, assume_unique=True, return_indices=True)
        if ia.size and isinstance(va[0], str):
            worst = 0.0 if all(va[i] == vb[j] for i, j in zip(ia, ib)) else float("inf")
            out[key] = {"max_abs": worst, "scale": 0.0, "samples": ia.size}
            continue
        xa = np.asarray([va[i] for i in ia], dtype=float)
        xb = np.asarray([vb[j] for j in ib], dtype=float)
        d = np.abs(xa - xb)
        worst = float("inf") if np.isnan(d).any() else float(np.max(d, initial=0.0))
        scale = max(float(np.max(np.abs(xa), initial=0.0)), float(np.max(np.abs(xb), initial=0.0)))
        out[key] = {"max_abs": worst, "scale": scale, "samples": ia.size}
    return out


def check(scenario: Path, base_tree: Path, cand_tree: Path, work: Path, jobs: int, overrides: list[str]
          ) -> list[dict]:
    """The per-field verdicts of one scenario (see the module docstring)."""
    stem = scenario.stem
    runs = {"ref": (base_tree, None), "cand": (cand_tree, None)}
    runs.update({k: (base_tree, k) for k in KERNELS})
    paths = {name: work / f"{stem}.{name}.mcap" for name in runs}
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = {name: pool.submit(_run, tree, scenario, paths[name], core, overrides)
                   for name, (tree, core) in runs.items()}
        status = {name: f.result() for name, f in futures.items()}
    if status["cand"] != status["ref"]:
        raise RuntimeError(f"{scenario.name}: the candidate's run ended with exit {status['cand']}, "
                           f"the reference's with {status['ref']}")
    series = {name: _series(path) for name, path in paths.items()}
    cand = _diffs(series["ref"], series["cand"])
    kernel = [_diffs(series["Haswell"], series[k]) for k in KERNELS[1:]]
    rows = []
    for key, r in sorted(cand.items()):
        env_kernel = max((d[key]["max_abs"] for d in kernel if key in d), default=0.0)
        envelope = max(REL * r["scale"], FACTOR * env_kernel)
        rows.append({"field": f"{key[0]}.{key[1]}", "diff": r["max_abs"], "scale": r["scale"],
                     "kernel": env_kernel, "envelope": envelope,
                     "ok": r["samples"] > 0 and r["max_abs"] <= envelope})
    return rows


def _print(stem: str, rows: list[dict], show_all: bool) -> None:
    failing = [r for r in rows if not r["ok"]]
    closest = sorted((r for r in rows if r["ok"]), key=lambda r: -(r["diff"] / r["envelope"] if r["envelope"]
                                                                     else float(r["diff"] > 0)))
    shown = rows if show_all else failing + closest[:5]
    print(f"{stem}: {len(rows) - len(failing)} of {len(rows)} fields within the envelope"
          + ("" if failing else ": same results"))
    print(f"  {'field':36s} {'candidate diff':>14s} {'kernel diff':>12s} {'envelope':>10s} "
          f"{'diff/|max|':>10s}  verdict")
    for r in shown:
        rel = r["diff"] / r["scale"] if r["scale"] else 0.0
        print(f"  {r['field']:36s} {r['diff']:14.3g} {r['kernel']:12.3g} {r['envelope']:10.3g} {rel:10.2g}  "
              + ("ok" if r["ok"] else "FAIL"))


def base_commit(base: str, tool: str) -> str | None:
    """The commit `base` names in this repository, or None (said on stderr)."""
    rev = subprocess.run(["git", "rev-parse", "--verify", f"{base}^{{commit}}"], cwd=ROOT,
                         capture_output=True, text=True)
    if rev.returncode != 0:
        print(f"{tool}: --base {base}: not a commit of {ROOT}", file=sys.stderr)
        return None
    return rev.stdout.strip()


@contextlib.contextmanager
def reference_tree(commit: str):
    """A `git worktree` of `commit` in a temporary folder (its path), removed afterwards, also on SIGTERM."""
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    with tempfile.TemporaryDirectory(prefix="cosim-base-") as tmp:
        tree = Path(tmp) / "base"
        subprocess.run(["git", "worktree", "add", "--detach", "--quiet", str(tree), commit], cwd=ROOT, check=True)
        try:
            yield tree
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, check=False)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="+", type=Path)
    ap.add_argument("--base", default="HEAD", help="reference commit (default HEAD)")
    ap.add_argument("--candidate", type=Path, default=ROOT,
                    help="the candidate's source tree (default: this working tree)")
    ap.add_argument("--jobs", type=int, default=2, help="runs at once (default 2)")
    ap.add_argument("--max-time", type=float, default=None,
                    help="simulate min(stop time, this) s (default: the scenario's stop time)")
    ap.add_argument("--keep", type=Path, default=None, help="keep the traces in this folder")
    ap.add_argument("--all", action="store_true", help="print every field")
    args = ap.parse_args(argv)
    for s in args.scenarios:
        if not s.is_file():
            print(f"same_results: {s}: no such scenario file", file=sys.stderr)
            return 2
    if not (args.candidate / "cosim" / "cli.py").is_file():
        print(f"same_results: --candidate {args.candidate}: not a cosim source tree (no cosim/cli.py)",
              file=sys.stderr)
        return 2
    if args.jobs < 1:
        print(f"same_results: --jobs {args.jobs}: expected >= 1", file=sys.stderr)
        return 2
    sys.path.insert(0, str(ROOT))
    commit = base_commit(args.base, "same_results")
    if commit is None:
        return 2
    failed = False
    with reference_tree(commit) as base_tree:
        work = args.keep or base_tree.parent
        work.mkdir(parents=True, exist_ok=True)
        print(f"reference: {args.base} ({commit[:10]}) in a worktree; candidate: {args.candidate.resolve()}")
        for s in args.scenarios:
            overrides = []
            if args.max_time is not None:
                from cosim.scenario import load_scenario

                sc = load_scenario(s)
                n = min(sc.run.n_steps, int(args.max_time * 1e9 // sc.run.h_ns))
                overrides = [f"run.stop_time={n * sc.run.h_ns / 1e9!r}"]
            try:
                rows = check(s.resolve(), base_tree, args.candidate.resolve(), work, args.jobs, overrides)
            except RuntimeError as exc:
                print(f"{s.stem}: {exc}")
                failed = True
                continue
            _print(s.stem, rows, args.all)
            failed |= not all(r["ok"] for r in rows)
    print("verdict: " + ("FAIL: some field differs beyond its envelope" if failed else "same results"))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
