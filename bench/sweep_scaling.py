"""Sweep scaling: the same 8-run sweep with one local job, two, and on a two-worker Dask cluster (issue 13).

    python bench/sweep_scaling.py [--runs 8] [--stop-time 10] [--repeat 1]

Runs one teleop_1dof sweep (``--runs`` link delays, 2-9 ms each way: all stable, so every
run steps the whole ``--stop-time``) three ways, one after the other, in this process's
`cosim.sweep.sweep`: ``jobs=1``, ``jobs=2`` (each a fresh local process pool, its start-up
included, as ``cosim sweep --jobs N`` meets it) and ``cluster=`` a `distributed.LocalCluster`
of two worker processes with one thread each (started before the clock runs: the cluster
exists already, as ``--cluster`` expects; its workers are fresh, so their first runs import
cosim, as a new worker's do). It checks that the three give the same summary table, and
prints the wall times, the speed-ups over ``jobs=1`` and the cluster's overhead per run:
``(T_cluster - T_jobs2) * 2 / runs`` (two lanes each), also as a share of one run's wall time
(``T_jobs1 / runs``, a 10 s teleop_1dof run by default). Targets: two local jobs >= 1.8x on an
idle machine (two cores), cluster overhead <= 5 % of a run. It also prints the round trip of
one task that takes and returns a trace's bytes (the dispatch and transfer alone, which the machine's
load moves far less than the sweeps' wall times). ``--repeat`` takes the median of that many
rounds. The machine's load average is printed first: the figures mean something
only on an idle machine.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SPEEDUP_TARGET = 1.8
OVERHEAD_TARGET = 0.05


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--stop-time", type=float, default=10.0, help="simulated s per run (teleop_1dof's own: 10)")
    ap.add_argument("--repeat", type=int, default=1, help="rounds; the figures are their medians")
    args = ap.parse_args()

    import distributed

    from cosim.sweep import parse_vary, summary_table, sweep

    delays = ",".join(f"{0.002 + 0.001 * i:.3f}" for i in range(args.runs))
    vary = [parse_vary(f"connections[0].delay,connections[1].delay={delays}")]
    common = dict(vary=vary, overrides=[f"run.stop_time={args.stop_time:g}"], signals=["slave.x"])
    scenario = str(ROOT / "scenarios" / "teleop_1dof.yaml")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; {args.runs} runs of teleop_1dof, "
          f"{args.stop_time:g} s simulated each")
    times: dict[str, list[float]] = {"jobs 1": [], "jobs 2": [], "cluster 2": []}
    round_trips: list[float] = []
    with tempfile.TemporaryDirectory(prefix="cosim-sweep-scaling-") as tmp:
        for r in range(args.repeat):
            tables = {}
            for name in times:
                out = os.path.join(tmp, f"{name.replace(' ', '')}-{r}")
                cluster = None
                if name.startswith("cluster"):
                    cluster = distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                                       dashboard_address=":0", silence_logs=50)
                try:
                    t0 = time.perf_counter()
                    rows = sweep(scenario, out_dir=out, jobs=None if cluster else int(name[-1]),
                                 cluster=cluster.scheduler_address if cluster else None, **common)
                    times[name].append(time.perf_counter() - t0)
                    if cluster is not None:
                        round_trips.append(_round_trip_s(cluster.scheduler_address, rows[0].trace))
                finally:
                    if cluster is not None:
                        cluster.close()
                bad = [row for row in rows if row.status != "complete"]
                if bad:
                    raise SystemExit(f"{name}: {bad[0].trace}: {bad[0].status}: {bad[0].message}")
                tables[name] = summary_table(rows, ["slave.x"])
                print(f"  round {r + 1}, {name}: {times[name][-1]:.2f} s (load average {os.getloadavg()[0]:.2f} "
                      "after it)", flush=True)
            same = all(t == tables["jobs 1"] for t in tables.values())
            print(f"  round {r + 1}: the three summary tables are {'the same' if same else 'NOT the same'}")
            if not same:
                return 1
    t1, t2, tc = (statistics.median(times[k]) for k in times)
    per_run = t1 / args.runs
    overhead = (tc - t2) * 2 / args.runs
    print(f"\none run (jobs 1 wall / runs): {per_run:.3f} s")
    print(f"jobs 1      {t1:7.2f} s")
    print(f"jobs 2      {t2:7.2f} s   speed-up {t1 / t2:.2f}x   (target >= {SPEEDUP_TARGET}x on an idle machine)")
    print(f"cluster 2   {tc:7.2f} s   speed-up {t1 / tc:.2f}x")
    print(f"cluster overhead per run {overhead:+.3f} s = {100 * overhead / per_run:+.1f} % of a run "
          f"(target <= {100 * OVERHEAD_TARGET:.0f} %)")
    rt = statistics.median(round_trips)
    print(f"a task's round trip on the cluster, a trace's bytes there and back: {1e3 * rt:.1f} ms = "
          f"{100 * rt / per_run:.2f} % of a run (the dispatch cost alone, little moved by the machine's load)")
    return 0


def _round_trip_s(address: str, trace: str, n: int = 20) -> float:
    """Median wall time of a task on the cluster that is sent a trace's bytes and returns them."""
    import distributed

    data = Path(trace).read_bytes()
    with distributed.Client(address, set_as_default=False) as client:
        walls = []
        for i in range(n):
            t0 = time.perf_counter()
            assert len(client.submit(bytes, data, pure=False).result()) == len(data)
            walls.append(time.perf_counter() - t0)
    return statistics.median(walls)


if __name__ == "__main__":
    sys.exit(main())
