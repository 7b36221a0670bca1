"""The project's error types.

Index: `CosimError`, `ScenarioError`, `FMUError`, `ControllerError`, `Diverged`, `PeerError`,
`Interrupted`, `suggest` (the "did you mean" fix of a misspelt name).

Every error a user can cause is a `CosimError` carrying ``where`` (file:line and
YAML path, or instance and simulation time), ``what`` went wrong and the ``fix``.
Only `cosim.cli` prints them and maps them to exit codes (2 user error, 3
diverged, 130 interrupted).
"""

from __future__ import annotations

import difflib
from typing import Iterable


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
    """The user stopped a distributed run (Ctrl-C); its trace is kept, marked interrupted."""

    exit_code = 130


def suggest(name: object, valid: Iterable[str]) -> str:
    """The fix line for a misspelt name: the closest valid one (case aside), then all of them."""
    valid = list(valid)
    name = str(name)
    same_case = [v for v in valid if v.lower() == name.lower()]
    close = same_case or difflib.get_close_matches(name, valid, n=1)
    return (f"did you mean {close[0]!r}? " if close else "") + f"valid: {', '.join(valid) or 'none'}"
