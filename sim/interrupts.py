"""SIGINT (Ctrl-C) and SIGTERM (what a batch scheduler sends before its time limit).

Before a run's outputs exist (set-up), a signal abandons the command at once: nothing has
been written.  While the run steps (``deferred``), the first signal only asks it to stop:
the current step finishes, a checkpoint is written, every output is flushed and published,
and the command exits 128 + the signal's number (130 for SIGINT, 143 for SIGTERM).  A
second signal exits at once, still in one line: what was published before stays whole
(every file is written under a temporary name and renamed), and the last checkpoint
resumes the run.  Under MPI the ranks agree at the end of each step on whether any of them
was signalled, so all stop at the same step and write one checkpoint together.
"""

from __future__ import annotations

import os
import signal
import sys
from contextlib import contextmanager

SIGNALS = (signal.SIGINT, signal.SIGTERM)
# set in the environment of a command that must stop when the process that started it is
# gone (a sweep's run, whose Dask worker was lost): it then stops as on SIGTERM
STOP_WITH_PARENT = "PLANETSIM_STOP_WITH_PARENT"


class Interrupted(Exception):
    """The command was stopped by a signal; ``exit_code`` is 128 + its number."""

    def __init__(self, signum: int, message: str = ""):
        self.signum = signum
        self.exit_code = 128 + signum
        super().__init__(message or f"interrupted by {signal.Signals(signum).name}")


class _State:
    pending: int | None = None  # the signal a deferred run was asked to stop by
    deferring: bool = False


_state = _State()


def _handle(signum, frame) -> None:
    if not _state.deferring:
        raise Interrupted(signum, f"interrupted by {signal.Signals(signum).name} during set-up; nothing written")
    if _state.pending is None:
        _state.pending = signum
        if sys.stderr.isatty():  # someone at a terminal, who would otherwise press again
            print(
                f"planetsim: {signal.Signals(signum).name}: stopping after this step and writing a checkpoint "
                "(send it again to stop at once)",
                file=sys.stderr,
                flush=True,
            )
        return
    print(
        f"planetsim: {signal.Signals(signum).name} again: stopped at once, without a new checkpoint",
        file=sys.stderr,
        flush=True,
    )
    os._exit(128 + signum)


@contextmanager
def handling():
    """Within it SIGINT and SIGTERM are handled as the module says (the command line runs
    inside it); the previous handlers come back after.  Off the main thread (a notebook's
    worker, say) signals cannot be handled and it does nothing."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signum: signal.signal(signum, _handle) for signum in SIGNALS}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


@contextmanager
def deferred():
    """Within it a signal asks the run to stop at the end of its step (``requested``);
    nested, the outermost one counts."""
    if _state.deferring:
        yield
        return
    _state.deferring, _state.pending = True, None
    try:
        yield
    finally:
        _state.deferring = False


def requested(comm=None) -> int | None:
    """The signal that asked the run to stop, or None; under MPI (``comm``), agreed by all
    ranks: every rank must call it at the same point of every step."""
    pending = _state.pending or 0
    if comm is not None:
        pending = comm.allreduce(pending, op=_max_op())
    return pending or None


def _max_op():
    from mpi4py import MPI

    return MPI.MAX


def stop_with_parent(poll_s: float = 0.5) -> None:
    """Send this process SIGTERM once its parent has gone (it is then adopted by another
    process): a run left behind by a lost worker checkpoints and stops at the end of its
    step instead of writing on beside the run that replaces it."""
    import threading
    import time

    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll_s)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="planetsim-parent-watch", daemon=True).start()
