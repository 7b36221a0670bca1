"""Where a run's wall time goes (`cosim run --profile`).

Index: `Profile`, `phase`, `activate`, `active`, `process_age_s`, `format_profile`.

A `Profile` holds two tables of one process: start-up phases (seconds, in the
order they happened: interpreter and imports, scenario, FMUs, controllers' designs,
wiring, instantiation, trace) and loop phases (plants, each controller by name, links,
recording, transport send and wait). The step loop is not changed to measure it:
with a profile active, `cosim.orchestrator` hands the loop timed wrappers of the
callables it would call (`timed`, `TimedLink`), so a run without ``--profile`` pays
nothing. Each wrapper costs about 0.2 us a call, which counts towards its phase; the
loop's own bookkeeping (events, input gathering, output stores, the divergence check)
is what remains of the loop's wall time, reported as ``loop``.

`phase(name)` is a no-op context manager unless a profile is active in this process
(`activate`), so library code can mark its start-up phases unconditionally.
"""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass, field
from typing import Callable, Iterator

_active: "Profile | None" = None


@dataclass
class Profile:
    """Wall time per phase of one process (s)."""

    startup: dict[str, float] = field(default_factory=dict)
    loop: dict[str, float] = field(default_factory=dict)
    loop_wall: float = 0.0          # the step loop's whole wall time
    steps: int = 0
    _inner: list = field(default_factory=lambda: [0.0], repr=False)   # time spent in nested timed calls

    def add_startup(self, name: str, seconds: float) -> None:
        self.startup[name] = self.startup.get(name, 0.0) + seconds

    def timed(self, key: str, fn: Callable) -> Callable:
        """`fn` with its wall time added to loop phase `key` at every call.

        Exclusive time: what a timed call spends inside another timed call (a
        pacer's idle work writing the trace) counts to the inner phase only.
        """
        loop, clock, inner = self.loop, time.perf_counter, self._inner
        loop.setdefault(key, 0.0)

        def wrapper(*args):
            outer = inner[0]
            inner[0] = 0.0
            t = clock()
            try:
                return fn(*args)
            finally:
                dt = clock() - t
                loop[key] += dt - inner[0]
                inner[0] = outer + dt

        return wrapper

    def move_to_startup(self, loop_key: str, name: str, seconds: float) -> None:
        """Count `seconds` of loop phase `loop_key` (and of the loop's wall time) as start-up
        phase `name` instead: a realtime loop's first wait, until the common start instant."""
        seconds = min(seconds, self.loop.get(loop_key, 0.0))
        if seconds > 0:
            self.loop[loop_key] -= seconds
            self.loop_wall -= seconds
            self.add_startup(name, seconds)

    def loop_table(self) -> dict[str, float]:
        """The loop phases with the remainder as ``loop`` (s)."""
        table = dict(self.loop)
        table["loop"] = max(self.loop_wall - sum(self.loop.values()), 0.0)
        return table

    def as_dict(self) -> dict:
        return {"startup": self.startup, "loop": self.loop_table(), "loop_wall": self.loop_wall,
                "steps": self.steps}


class TimedLink:
    """A link (or a network end of one) whose push and release are timed into loop phases."""

    def __init__(self, link, profile: Profile, *, push_key: str, release_key: str) -> None:
        self.link = link
        self.push = profile.timed(push_key, link.push)
        self.release = profile.timed(release_key, link.release)

    def __getattr__(self, name):
        return getattr(self.link, name)


def activate(profile: Profile | None) -> None:
    """Make `profile` the one `phase` adds to in this process (None: none)."""
    global _active
    _active = profile


def active() -> Profile | None:
    return _active


@contextlib.contextmanager
def phase(name: str) -> Iterator[None]:
    """Add the block's wall time to start-up phase `name` of the active profile, if any."""
    if _active is None:
        yield
        return
    t = time.perf_counter()
    try:
        yield
    finally:
        _active.add_startup(name, time.perf_counter() - t)


def process_age_s() -> float:
    """Seconds since this process started (Linux: /proc/self/stat), 0.0 where unknown.

    Measured at the first line of `cosim.cli.main`, it is the interpreter's start-up and the
    imports before it.
    """
    try:
        with open("/proc/self/stat", "rb") as f:
            fields = f.read().rpartition(b")")[2].split()
        start_ticks = int(fields[19])          # field 22 of proc(5), counted after "pid (comm)"
        with open("/proc/uptime", "rb") as f:
            uptime = float(f.read().split()[0])
        return max(uptime - start_ticks / os.sysconf("SC_CLK_TCK"), 0.0)
    except (OSError, ValueError, IndexError):
        return 0.0


def format_profile(node: str, prof: dict) -> list[str]:
    """The lines `cosim run --profile` prints for one process (``prof`` from `Profile.as_dict`)."""
    lines = []
    startup = prof.get("startup", {})
    total = sum(startup.values())
    lines.append(f"profile {node}: start-up {total:.3f} s")
    for name, s in startup.items():
        lines.append(f"  {name:40s} {s:8.3f} s")
    loop, wall = prof.get("loop", {}), prof.get("loop_wall", 0.0) or 0.0
    if wall <= 0 and not any(loop.values()):
        lines.append(f"profile {node}: no step loop (this process runs no plant or controller)")
        return lines
    steps = max(int(prof.get("steps", 0)), 1)
    lines.append(f"profile {node}: step loop {wall:.3f} s, {steps} steps, {1e6 * wall / steps:.1f} us a step")
    for name, s in sorted(loop.items(), key=lambda kv: -kv[1]):
        share = 100 * s / wall if wall > 0 else 0.0
        lines.append(f"  {name:40s} {s:8.3f} s {share:5.1f} %  {1e6 * s / steps:7.2f} us a step")
    return lines
