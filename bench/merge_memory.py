"""Peak memory and time of the orchestrator's merge of a lockstep teleop_1dof run (issue 12 item 1).

    python bench/merge_memory.py STOP_TIME [STOP_TIME ...]

Runs teleop_1dof in lockstep for each stop time (simulated seconds), in this process (the
orchestrator; its two stations are node processes), and prints one JSON line each: the
peak RSS during the run (``run_peak_mb``, the kernel's VmHWM when the merge starts), the
peak RSS during the merge alone (``merge_peak_mb``: VmHWM reset through
/proc/self/clear_refs at its start), the merge's wall time, and the trace's size. A merge
that streams has a ``merge_peak_mb`` that does not grow with the stop time. Linux only.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]


def peak_rss_mb() -> float:
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmHWM in /proc/self/status")


def measure(stop_time: float, out: str) -> dict:
    from cosim import node
    from cosim.runner import run
    from cosim.scenario import load_scenario

    figures: dict = {}
    merge = node.merge_parts

    def measured(*args, **kwargs):
        figures["run_peak_mb"] = peak_rss_mb()
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")                       # reset the peak: what follows is the merge's own
        t = time.perf_counter()
        result = merge(*args, **kwargs)
        figures["merge_s"] = time.perf_counter() - t
        figures["merge_peak_mb"] = peak_rss_mb()
        return result

    node.merge_parts = measured
    try:
        t = time.perf_counter()
        res = run(load_scenario(ROOT / "scenarios" / "teleop_1dof.yaml",
                                overrides=["run.mode=lockstep", f"run.stop_time={stop_time:g}"]), out=out)
    finally:
        node.merge_parts = merge
    figures.update(stop_time_s=stop_time, status=res.status, wall_s=time.perf_counter() - t,
                   trace_mb=os.path.getsize(out) / 2**20)
    figures["merge_s_per_simulated_s"] = figures["merge_s"] / stop_time
    figures["merge_above_run_mb"] = figures["merge_peak_mb"] - figures["run_peak_mb"]
    return {k: round(v, 4) if isinstance(v, float) else v for k, v in figures.items()}


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        for stop in map(float, sys.argv[1:] or ["120"]):
            out = os.path.join(tmp, "merge.mcap")
            print(json.dumps(measure(stop, out)), flush=True)
            os.unlink(out)


if __name__ == "__main__":
    main()
