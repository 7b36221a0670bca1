"""The project's error types.

Index: `CosimError`, `ScenarioError`, `FMUError`, `CacheError`, `ControllerError`, `Diverged`, `PeerError`,
`Interrupted`, `suggest` (the "did you mean" fix of a misspelt name), `cut` (a long value as a message shows
it), `os_problem` (an OSError of a path the user gave, as a CosimError), `RunStatus`, `STATUSES`,
`status_info`, `worst_status`, `REALTIME_STATUS_KEYS`.

Every error a user can cause is a `CosimError` carrying ``where`` (file:line and
YAML path, or instance and simulation time), ``what`` went wrong and the ``fix``.
Only `cosim.cli` prints them and maps them to exit codes (`STATUSES`: 2 user error,
3 diverged or unstable, 130 interrupted, 4 late with ``--strict-realtime``).
"""

from __future__ import annotations

import difflib
import errno
from dataclasses import dataclass
from typing import Iterable


@dataclass(frozen=True)
class RunStatus:
    """One way a run can end: the word in its trace's status record and what follows from it."""

    name: str
    meaning: str
    exit_code: int
    finished: bool          # the run reached run.stop_time (a sweep counts it as a result over the whole time)


#: Every run status, in precedence order: when several apply, the first one listed is the
#: run's (a realtime run that a node's error stopped is incomplete, not late). docs/traces.md
#: shows this table; later statuses are added here.
STATUSES: tuple[RunStatus, ...] = (
    RunStatus("interrupted", "stopped by a signal: Ctrl-C or SIGINT (exit 130), SIGTERM (143), SIGHUP (129); "
                             "the trace holds the steps done", 130, False),
    RunStatus("incomplete", "an error stopped the run (a node failed or vanished, a controller raised, "
                            "a part of the trace never arrived)", 2, False),
    RunStatus("diverged", "a signal became NaN or inf or left its run.limits bound; the run stopped at that "
                          "step", 3, False),
    RunStatus("unstable", "the run reached its stop time without hitting a limit, but a growth metric of its "
                          "scenario found its oscillation growing (docs/scenarios.md, Metrics); exit 3 like "
                          "diverged, which takes precedence (a run that diverged and grew is diverged)", 3, True),
    RunStatus("late", "realtime: the run reached its stop time, but a process missed more than "
                      "run.max_miss_share of its step deadlines, so the timing it assumed did not hold "
                      "(exit 4 with --strict-realtime)", 0, True),
    RunStatus("complete", "the run reached its stop time, or a plant asked to end it there (an FMU's terminate "
                          "request; the message says which and when)", 0, True),
    RunStatus("unfinished", "no status record: the process was killed; the trace reads up to its last "
                            "closed chunk", 2, False),
)

#: The entries a realtime process adds to the status record, each as ``<node>.<entry>``.
REALTIME_STATUS_KEYS = ("lateness_p50_s", "lateness_p99_s", "lateness_max_s", "deadline_misses", "paced_steps",
                        "scheduling")


def percent(share: float) -> str:
    """A share as a percentage for messages, to 3 significant digits: '0.042 %', '100 %'
    (``.2g`` printed a process that missed every deadline as '1e+02 %')."""
    return f"{100 * share:.3g} %"


def status_info(name: str) -> RunStatus:
    """The `RunStatus` called `name` (KeyError for a word that is not a status)."""
    for st in STATUSES:
        if st.name == name:
            return st
    raise KeyError(name)


def worst_status(*names: str) -> str:
    """Of several statuses that apply to one run, the one that takes precedence (`STATUSES` order)."""
    order = [st.name for st in STATUSES]
    return min(names, key=order.index)


class CosimError(Exception):
    """A user-facing error: where it happened, what happened, how to fix it."""

    exit_code = 2

    def __init__(self, what: str, *, where: str = "", fix: str = "") -> None:
        self.what = what
        self.where = where
        self.fix = fix
        super().__init__(self.message())

    def message(self) -> str:
        text = f"{self.where}: {self.what}" if self.where else self.what
        if self.fix:
            text += f"\n  fix: {self.fix}"
        return text


class ScenarioError(CosimError):
    """One or more problems in a scenario file, all reported at once."""

    def __init__(self, problems: list[CosimError]) -> None:
        self.problems = list(problems)
        what = "\n".join(p.message() for p in self.problems)
        super().__init__(what)

    def message(self) -> str:
        return "\n".join(p.message() for p in self.problems)


class FMUError(CosimError):
    """An FMU call failed, or an FMU file is unusable."""


class CacheError(FMUError):
    """cosim's cache folder (FMUs, C helpers, designs) cannot be made or written: one problem for the whole run."""


class ControllerError(CosimError):
    """A controller's step() raised, or returned outputs that do not match its ports.

    Raised from the exception the user's code raised (``cosim --debug`` shows that
    traceback).
    """


class Diverged(CosimError):
    """A signal became NaN, inf or left its scenario limit; the run stopped."""

    exit_code = 3


class PeerError(CosimError):
    """A peer process vanished, hung or never appeared."""


class Interrupted(CosimError):
    """A signal stopped a distributed run (Ctrl-C, SIGTERM, SIGHUP); its trace is kept, marked interrupted.

    Its exit code is 128 + the signal's number (`cosim.stops.exit_code`).
    """

    @property
    def exit_code(self) -> int:
        from . import stops

        return stops.exit_code()


def suggest(name: object, valid: Iterable[str]) -> str:
    """The fix line for a misspelt name: the closest valid one (case aside), then all of them."""
    valid = list(valid)
    name = str(name)
    same_case = [v for v in valid if v.lower() == name.lower()]
    close = same_case or difflib.get_close_matches(name, valid, n=1)
    return (f"did you mean {close[0]!r}? " if close else "") + f"valid: {', '.join(valid) or 'none'}"


def cut(text: str, limit: int, *, keep: int | None = None) -> str:
    """`text` as a message shows it: whole up to `limit` characters; longer, its start and "..."
    (with `keep`: its first `keep` characters and its length, "999999... (400 characters)")."""
    if len(text) <= limit:
        return text
    return f"{text[:keep]}... ({len(text)} characters)" if keep is not None else text[:limit - 3] + "..."


#: the fix of an OSError, by its errno (`os_problem`)
_OS_FIXES = {
    errno.ENAMETOOLONG: "give a shorter path: a file or folder name has at most 255 bytes, a path 4096",
    errno.EACCES: "check the permissions of the file and of its folders",
    errno.EPERM: "check the permissions of the file and of its folders",
    errno.ENOSPC: "free space on that disk, or write somewhere else",
    errno.EROFS: "write somewhere else: that file system is read-only",
    errno.ENOENT: "check the path",
    errno.ENOTDIR: "check the path: a part of it that should be a folder is a file",
    errno.EISDIR: "give a file, not a folder",
    errno.ELOOP: "check the path: it has a loop of symbolic links",
}


def os_problem(exc: OSError, *, where: str = "", what: str = "") -> CosimError:
    """An OSError of a file the user named, as one message: the path (cut if very long), what the
    system said, and the fix for that errno."""
    said = exc.strerror or type(exc).__name__
    if exc.filename is None:
        return CosimError(f"{what or 'the system said'}: {said}", where=where,
                          fix=_OS_FIXES.get(exc.errno, "cosim --debug ... shows where it came from"))
    name = cut(str(exc.filename), 80, keep=60)
    return CosimError(f"{what + ' ' if what else ''}{name}: {said}", where=where,
                      fix=_OS_FIXES.get(exc.errno, "check the path and that the file system is there"))
