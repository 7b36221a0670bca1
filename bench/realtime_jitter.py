"""Benchmark: pacing accuracy of realtime mode against the bare paced loop, same h, same run.

Runs a scenario (default scenarios/teleop_1dof.yaml; ``--scenario`` for another, e.g.
scenarios/seed001_teleop_trocar.yaml at h = 0.7 ms) in realtime mode (its stations as
processes over Zenoh on loopback, each paced to the wall clock from a common start instant
by sleeping, no busy-wait) and prints, per process, the p50 / p99 / max lateness of step
starts as a fraction of h and the deadline misses per minute (a step that starts a whole
h or more late).

The baseline is a bare Python loop paced the same way (same sleep, same timer slack) at the
scenario's h, doing 30 us of arithmetic per step, no cosim, no Zenoh: what the machine itself
allows. It is measured just before and just after the scenario, for the same time, and the
worse of the two is the reference (the machine's noise drifts over minutes). Targets:
each process's misses per minute <= max(1.5 x the bare loop's, the bare loop's + 10), and
its p99 lateness <= 1.5 x the bare loop's. bench/cpu_gaps.c measures the floor under that:
how often the machine takes the CPU from a program that never sleeps. The CPU time the
hypervisor stole is printed for each phase; where the scenario's phase lost far more than
either bare loop's (twice as much and 0.3 s more), the bare loop did not measure the floor
the stations ran on, and the run is reported as not comparable instead of judged.

``--stall-ms S`` stalls the machine the same way in every phase: one process per CPU, at
SCHED_FIFO 99, spins S ms at the same instants every ``--stall-every`` s (2 by default), so
nothing else runs meanwhile, as when the hypervisor takes both virtual CPUs. The misses
then come mostly from these stalls, the same in the bare loop and in the stations, and the
table adds each one's misses per stall and its ratio to the bare loop's: what the software
adds to a stall it cannot avoid (a stall of S costs the bare loop about (S - h) / h misses,
a station whose steps take w about (S - h) / (h - w): docs/BENCHMARKS.md, "Injected stalls").
The natural stalls of the machine fall in one minute and not in another; these do not.

``--pair-work-us W`` adds an informative row, not a target: two such loops at once, in two
processes, each spinning W us a step (give the stations' work a step, printed last), for the
same time after the scenario: the floor of two stations on this host without cosim or Zenoh;
``--pair-zenoh`` adds a Zenoh poll and a sample put a step between them (docs/BENCHMARKS.md, "Where
the misses come from").

The stations' step loops run SCHED_FIFO where the kernel allows it (root, CAP_SYS_NICE or an
rtprio limit; priority 50, or ``$COSIM_RT_PRIORITY``), as a realtime run does, and so does the
bare loop, so the two stay comparable; ``COSIM_RT_PRIORITY=0`` runs them all with normal
scheduling. The first line says which scheduling they got.

    python bench/realtime_jitter.py [--scenario S.yaml] [--stop-time 60] [--pair-work-us 200 [--pair-zenoh]]
    python bench/realtime_jitter.py --scenario scenarios/seed001_teleop_trocar.yaml --stall-ms 20
    COSIM_RT_PRIORITY=0 python bench/realtime_jitter.py --scenario scenarios/seed001_teleop_trocar.yaml
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.node import RT_PRIORITY_ENV, realtime_priority, realtime_priority_asked  # noqa: E402
from cosim.runner import run  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402
from cosim.trace import read_columns  # noqa: E402

TELEOP = Path(__file__).resolve().parents[1] / "scenarios" / "teleop_1dof.yaml"


def bare_loop(seconds: float, h_ns: int = 1_000_000, *, work_ns: int = 0, t0_ns: int | None = None,
              mid_step=None) -> tuple[np.ndarray, bool]:
    """Lateness (s) of a plain paced loop, the machine's own floor, and whether it ran SCHED_FIFO.

    Each step does about 30 us of arithmetic, or with `work_ns` spins that long, calling
    `mid_step()` (if given) halfway; `t0_ns` (time.monotonic_ns) is the first step's
    instant, 10 ms from now by default.
    """
    import time

    from cosim.node import _reduce_timer_slack, realtime_priority, realtime_priority_asked, realtime_scheduling

    _reduce_timer_slack()
    n = int(seconds * 1e9 / h_ns)
    lat = np.zeros(n)
    with realtime_scheduling(realtime_priority(), warn_refusal=realtime_priority_asked()) as fifo:
        t0 = time.monotonic_ns() + 10_000_000 if t0_ns is None else t0_ns
        for k in range(n):
            target = t0 + k * h_ns
            now = time.monotonic_ns()
            if now < target:
                time.sleep((target - now) * 1e-9)
                now = time.monotonic_ns()
            lat[k] = (now - target) * 1e-9
            if not work_ns:
                sum(range(2000))  # about 30 us of work
                continue
            while time.monotonic_ns() - now < work_ns // 2:
                pass
            if mid_step is not None:
                mid_step()
            while time.monotonic_ns() - now < work_ns:
                pass
    return lat, fifo


def _pair_member(args: tuple[int, float, int, int, int, str]) -> np.ndarray:
    """One loop of `bare_pair`; with an endpoint, a Zenoh session connected to it that each step
    reads what the other loop sent and sends it a 3-value sample (cosim's transport and message
    codec, a station's QoS: what a seed 001 station sends a step)."""
    me, seconds, h_ns, work_ns, t0_ns, endpoint = args
    if not endpoint:
        return bare_loop(seconds, h_ns, work_ns=work_ns, t0_ns=t0_ns)[0]
    from cosim import transport as T

    session = T.open_session(connect=[endpoint])
    pub = T.declare_sample_publisher(session, f"cosim/pair/{me}")
    inbox = T.SampleQueue(session, f"cosim/pair/{1 - me}", run="pair", capacity=64)
    value, sent, got = np.zeros(3), [0], [0]

    def mid_step() -> None:
        import time

        got[0] += len(inbox.poll())
        k = sent[0]
        pub.put(T.encode_sample("pair", k=k, t_ns=k * h_ns, seq=k, value=value, wall_ns=time.time_ns()))
        sent[0] = k + 1

    try:
        lat = bare_loop(seconds, h_ns, work_ns=work_ns, t0_ns=t0_ns, mid_step=mid_step)[0]
    finally:
        session.close()
    if got[0] < len(lat) // 2:      # the two never met: the row would measure no transport at all
        raise RuntimeError(f"pair loop {me} received {got[0]} of the other's {len(lat)} samples")
    return lat


def bare_pair(seconds: float, h_ns: int, work_ns: int, *, zenoh: bool = False) -> list[np.ndarray]:
    """Lateness (s) of two bare loops run at once in two processes, steps due at the same instants;
    with `zenoh`, each also polls and puts a sample a step to the other (`_pair_member`)."""
    import multiprocessing
    import time

    hub = endpoint = None
    if zenoh:                    # the loops' sessions meet through this one, as the stations through the orchestrator's
        from cosim import transport as T

        hub = T.open_session()
        endpoint = T.listening_endpoints(hub)[0]
    t0 = time.monotonic_ns() + 3_000_000_000      # both processes started, imported and connected by then
    try:
        with multiprocessing.get_context("spawn").Pool(2) as pool:
            return pool.map(_pair_member, [(me, seconds, h_ns, work_ns, t0, endpoint or "") for me in (0, 1)])
    finally:
        if hub is not None:
            hub.close()


_STALLER = """
import os, sys, time
cpu, first_ns, every_ns, stall_ns = (int(a) for a in sys.argv[1:])
os.sched_setaffinity(0, {cpu})
os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(99))
print("ready", flush=True)
parent, k = os.getppid(), 0
while os.getppid() == parent:      # ends with the benchmark, however it ends
    start = first_ns + k * every_ns
    k += 1
    now = time.monotonic_ns()
    if now >= start:
        continue
    time.sleep((start - now) * 1e-9)
    while time.monotonic_ns() < start + stall_ns:
        pass
"""


@contextlib.contextmanager
def stalls(stall_ms: float, every_s: float):
    """While in the block, every CPU of this process's set is taken for `stall_ms` ms every
    `every_s` s, all at the same instants: one child per CPU, SCHED_FIFO 99, spinning."""
    import subprocess
    import time

    first = time.monotonic_ns() + 1_000_000_000
    args = [str(first), str(int(every_s * 1e9)), str(int(stall_ms * 1e6))]
    children = [subprocess.Popen([sys.executable, "-c", _STALLER, str(cpu), *args], stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True) for cpu in sorted(os.sched_getaffinity(0))]
    try:
        for child in children:
            if child.stdout.readline().strip() != "ready":
                raise SystemExit("error: --stall-ms needs SCHED_FIFO 99 (root, or CAP_SYS_NICE): "
                                 + child.communicate()[1].strip().splitlines()[-1])
        yield
    finally:
        for child in children:
            child.kill()
            child.wait()


def _stall_count(lat: np.ndarray, stall_s: float) -> int:
    """How many stalls of about `stall_s` a loop met: its lateness jumps by half a stall or more."""
    jumps = np.diff(lat, prepend=0.0)
    return int((jumps >= 0.5 * stall_s).sum())


def _realtime_channels(trace: str, nodes: list[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """node -> lateness and own work (s) of its paced steps (`/realtime/<node>`)."""
    columns = read_columns(trace, {f"/realtime/{n}": ["lateness", "work"] for n in nodes})
    return {node: (values["lateness"][1:], values["work"][2:])
            for node, (times, values) in ((n, columns[f"/realtime/{n}"]) for n in nodes) if len(times) > 2}


def _steal_s() -> float:
    """CPU time (s, all CPUs) the hypervisor has given other guests since boot (/proc/stat's
    steal; 0 where there is none): what a virtual machine's loops lose, which no scheduling
    of the guest's can win back."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def _machine_changed(stolen: dict[str, float]) -> bool:
    """Whether the hypervisor took far more CPU from the scenario's phase than from either bare
    loop's (more than twice as much and 0.3 s more): the bare loop then did not measure the floor
    the stations ran on. One such minute (0.85 s against 0.03 and 0.15 s) cost both stations
    hundreds of misses; in comparable runs the scenario's phase lost at most 0.05 s more than
    the larger bare phase (docs/BENCHMARKS.md)."""
    bare = max(stolen["bare before"], stolen["bare after"])
    return stolen["scenario"] > max(2.0 * bare, bare + 0.3)


def _figures(lat: np.ndarray, h: float, seconds: float) -> tuple[float, float, float, float]:
    """p50/h, p99/h, max/h and misses per minute."""
    return (np.percentile(lat, 50) / h, np.percentile(lat, 99) / h, lat.max() / h,
            (lat >= h).sum() * 60.0 / seconds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default=str(TELEOP))
    parser.add_argument("--stop-time", type=float, default=60.0)
    parser.add_argument("--stall-ms", type=float, default=None,
                        help="stall every CPU this long at the same instants in every phase (SCHED_FIFO 99)")
    parser.add_argument("--stall-every", type=float, default=2.0, help="s between two stalls (default 2)")
    parser.add_argument("--pair-work-us", type=float, default=None,
                        help="also two bare loops at once, each spinning this long a step (informative)")
    parser.add_argument("--pair-zenoh", action="store_true",
                        help="the pair's loops also poll and put a sample a step to each other over Zenoh")
    args = parser.parse_args()
    base_sc = load_scenario(args.scenario)
    h_ns = base_sc.run.h_ns
    h = h_ns * 1e-9
    stop = math.floor(args.stop_time * 1e9 / h_ns) * h_ns / 1e9
    seconds = stop
    stall_s = args.stall_ms * 1e-3 if args.stall_ms else None
    if stall_s is not None and not h < stall_s < args.stall_every:
        parser.error(f"--stall-ms {args.stall_ms:g}: give more than h = {h * 1e3:g} ms and less than "
                     f"--stall-every ({args.stall_every:g} s)")

    with stalls(args.stall_ms, args.stall_every) if stall_s else contextlib.nullcontext():
        steal = [_steal_s()]
        lat_before, fifo = bare_loop(seconds, h_ns)
        steal.append(_steal_s())
        with tempfile.TemporaryDirectory() as tmp:
            res = run(load_scenario(args.scenario, overrides=[f"run.stop_time={stop!r}", "run.mode=realtime"]),
                      out=f"{tmp}/rt.mcap")
            steal.append(_steal_s())
            nodes = sorted({k.rpartition(".")[0] for k in res.info if k.endswith(".deadline_misses")})
            channels = _realtime_channels(f"{tmp}/rt.mcap", nodes)
        steal.append(_steal_s())
        lat_after, fifo_after = bare_loop(seconds, h_ns)
        steal.append(_steal_s())
    before, after = _figures(lat_before, h, seconds), _figures(lat_after, h, seconds)
    stolen = {"bare before": steal[1] - steal[0], "scenario": steal[2] - steal[1], "bare after": steal[4] - steal[3]}
    pair = None
    if args.pair_work_us is not None:
        pair = [_figures(p, h, seconds)
                for p in bare_pair(seconds, h_ns, int(args.pair_work_us * 1e3), zenoh=args.pair_zenoh)]
    ref = tuple(max(a, b) for a, b in zip(before, after))
    name = Path(args.scenario).stem
    source = f"${RT_PRIORITY_ENV}" if realtime_priority_asked() else "the default"
    sched = (f"SCHED_FIFO {realtime_priority()} ({source})" if fifo and fifo_after else
             f"normal scheduling{' (SCHED_FIFO refused by the kernel)' if realtime_priority() else ''}")
    print(f"{name} realtime, {seconds:g} s at h = {h * 1e3:g} ms, {res.steps} steps, status {res.status}; "
          f"{sched}, load average {os.getloadavg()[0]:.1f}")
    print("CPU time stolen by the hypervisor (both CPUs): "
          + ", ".join(f"{phase} {s:.2f} s" for phase, s in stolen.items())
          + " (a phase that lost far more than the others is not comparable with them)")
    floor_changed = _machine_changed(stolen)
    if floor_changed:
        print(f"not comparable: the hypervisor stole {stolen['scenario']:.2f} s of CPU in the scenario's "
              f"phase, at most {max(stolen['bare before'], stolen['bare after']):.2f} s in the bare loop's; "
              "run it again")
    per_stall, stalls_met = {}, {}
    if stall_s is not None:
        print(f"stalls injected: {args.stall_ms:g} ms on every CPU every {args.stall_every:g} s")
        for label, lat in (("bare before", lat_before), ("bare after", lat_after),
                           *((node, channels[node][0]) for node in channels)):
            stalls_met[label] = _stall_count(lat, stall_s)
            per_stall[label] = (lat >= h).sum() / max(stalls_met[label], 1)
        stall_ref = max(per_stall["bare before"], per_stall["bare after"])
    print(f"{'process':>14} {'p50/h':>7} {'p99/h':>7} {'max/h':>7} {'miss/min':>9}  p99 ratio  misses target"
          "  (work a step p50/p99)")
    for label, fig in (("bare before", before), ("bare after", after)):
        print(f"{label:>14} {fig[0]:>7.3f} {fig[1]:>7.3f} {fig[2]:>7.3f} {fig[3]:>9.1f}"
              + (f"  {per_stall[label]:.1f} misses a stall ({stalls_met[label]} stalls)" if per_stall else ""))
    if pair is not None:
        for k, fig in enumerate(pair):
            print(f"{'bare pair ' + str(k + 1):>14} {fig[0]:>7.3f} {fig[1]:>7.3f} {fig[2]:>7.3f} {fig[3]:>9.1f}"
                  f"  (two at once, {args.pair_work_us:g} us a step each{', a Zenoh put and poll' if args.pair_zenoh else ''}"
                  ": informative)")
    miss_limit = max(1.5 * ref[3], ref[3] + 10)
    i = res.info
    for node in nodes:
        paced = max(int(i.get(f"{node}.paced_steps", res.steps)), 1)
        fig = (float(i[f"{node}.lateness_p50_s"]) / h, float(i[f"{node}.lateness_p99_s"]) / h,
               float(i[f"{node}.lateness_max_s"]) / h, int(i[f"{node}.deadline_misses"]) * 60.0 / (paced * h))
        ratio = fig[1] / ref[1] if ref[1] > 0 else float("inf")
        work = channels[node][1] if node in channels else None
        verdict = ("(the stalls' misses and p99: judged per stall, below)" if per_stall else
                   "(not judged: not comparable)" if floor_changed else
                   f"<= {miss_limit:.1f}/min {'met' if fig[3] <= miss_limit else 'NOT met'}; "
                   f"p99 <= 1.5 x bare {'met' if ratio <= 1.5 else 'NOT met'}")
        print(f"{node:>14} {fig[0]:>7.3f} {fig[1]:>7.3f} {fig[2]:>7.3f} {fig[3]:>9.1f}  {ratio:9.2f}  {verdict}"
              + (f"  ({np.percentile(work, 50) * 1e6:.0f}/{np.percentile(work, 99) * 1e6:.0f} us)"
                 if work is not None and work.size else ""))
        if node in per_stall:
            amp = per_stall[node] / stall_ref if stall_ref > 0 else float("inf")
            print(f"{'':>14} {per_stall[node]:.1f} misses a stall ({stalls_met[node]} "
                  f"stalls), {amp:.2f} x the bare loop's: <= 1.5 x {'met' if amp <= 1.5 else 'NOT met'}")


if __name__ == "__main__":
    main()
