"""How a run is stopped from outside: SIGINT, SIGTERM and SIGHUP, all as a Ctrl-C.

Index: `install`, `installed`, `held`, `stop_signal`, `stopped_by`, `note`, `exit_code`, `STOP_SIGNALS`.

`timeout`, systemd, Slurm and docker stop a program with SIGTERM, a closed terminal sends
SIGHUP, and ``kill -INT PID`` (or Ctrl-C) SIGINT. `install` (called by `cosim.cli` only)
makes each of them raise KeyboardInterrupt in the main thread, as Python does for SIGINT,
so every path that keeps a trace on Ctrl-C (the step loop marks it interrupted, the
writer finishes it, a distributed run stops its nodes and merges their parts) keeps it for
the other two as well; `stopped_by` says which signal it was, for the messages, and
`exit_code` gives the shell's convention, 128 + the signal's number (130, 143, 129).

The first stop signal this process receives is the one `stopped_by` names and
`exit_code` returns: a second one (a SIGTERM after a Ctrl-C) does not change it, and a
node's signal the orchestrator hears of (`note`) counts only if it received none itself.

A SIGINT or SIGTERM the parent set to be ignored is handled anyway (a script's
``cosim run ... &`` ignores SIGINT, and its ``kill -INT`` means stop); a SIGHUP the parent
ignores stays ignored (``nohup cosim run ...`` asks to survive the terminal).
"""

from __future__ import annotations

import contextlib
import signal
from typing import Iterator

#: The signals that stop a run, in the order `cosim.trace` holds them back while it writes.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

_stopped_by = [signal.SIGINT]
_received = [False]     # this process received a stop signal: the first it received is the one that counts
_holding = [0]          # open `held` blocks
_pending = [False]      # a stop signal arrived during one


def _raise(signum, frame) -> None:
    if not _received[0]:        # a second signal (a SIGTERM after the Ctrl-C, say) does not change why it stopped
        _stopped_by[0] = signum
        _received[0] = True
    if _holding[0]:
        _pending[0] = True
        return
    raise KeyboardInterrupt


def installed() -> bool:
    """True once `install` made SIGINT this module's (the `cosim` command)."""
    return signal.getsignal(signal.SIGINT) is _raise


@contextlib.contextmanager
def held() -> Iterator[None]:
    """Hold a stop signal back during the block (a chunk being written) and raise it after.

    Costs two integer updates: the handlers stay installed. Blocks nest.
    """
    _holding[0] += 1
    try:
        yield
    finally:
        _holding[0] -= 1
        if not _holding[0] and _pending[0]:
            _pending[0] = False
            raise KeyboardInterrupt


def install() -> None:
    """Make SIGINT, SIGTERM and SIGHUP stop a run as Ctrl-C does (main thread only)."""
    for sig in STOP_SIGNALS:
        if sig == signal.SIGHUP and signal.getsignal(sig) == signal.SIG_IGN:
            continue
        signal.signal(sig, _raise)


def stop_signal() -> int:
    """The number of the signal that stopped the run (SIGINT if none was seen)."""
    return int(_stopped_by[0])


def stopped_by() -> str:
    """``the user (Ctrl-C)`` for SIGINT, else the signal's name: how a trace's message says it."""
    sig = stop_signal()
    return "the user" if sig == signal.SIGINT else signal.Signals(sig).name


def note(signum) -> None:
    """Take `signum` as the signal that stopped the run, one another process of it received (a node's),
    unless this process received one itself: its own comes first."""
    if not _received[0] and signum in [int(s) for s in STOP_SIGNALS]:
        _stopped_by[0] = signal.Signals(signum)


def exit_code() -> int:
    """128 + the stopping signal's number: 130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP."""
    return 128 + stop_signal()
