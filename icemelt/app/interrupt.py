"""Signals outside the run loop: SIGINT (Ctrl-C), SIGTERM and SIGHUP raise
:class:`Interrupted`, so the command line can say so in one line and exit with
128 + the signal's number instead of printing a traceback (SIGINT) or dying
silently (SIGTERM, SIGHUP: the default action ends the process at once).

Inside the frame loop :class:`icemelt.app.run.StopSignals` takes over and lets the run
finish its frame and save a checkpoint first. This module imports only the standard
library, so ``python -m icemelt`` can install the handlers before the heavy imports.
"""
from __future__ import annotations

import contextlib
import signal
import threading
from typing import Iterator

#: Signals that interrupt a command (those a terminal, ``kill`` and batch schedulers send).
SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
                if hasattr(signal, name))


class Interrupted(KeyboardInterrupt):
    """A stop signal arrived; ``signum`` says which. A KeyboardInterrupt, so code that
    cleans up after Ctrl-C cleans up after SIGTERM too."""

    def __init__(self, signum: int):
        super().__init__(int(signum))
        self.signum = int(signum)

    @property
    def name(self) -> str:
        return signal_name(self.signum)

    @property
    def exit_code(self) -> int:
        """128 + the signal number, as a shell reports a process ended by it."""
        return 128 + self.signum


def signal_name(signum: int) -> str:
    """``SIGTERM`` for 15, and so on."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def exit_code(err: BaseException) -> int:
    """128 + signal of an Interrupted; 130 (SIGINT) for a plain KeyboardInterrupt."""
    return getattr(err, "exit_code", 128 + int(signal.SIGINT))


class _Raise:
    """Handler: raise Interrupted on the first signal, ignore the ones after it (a
    second SIGTERM must not break the one-line message of the first)."""

    def __init__(self):
        self.fired = False

    def __call__(self, signum, frame):
        if not self.fired:
            self.fired = True
            raise Interrupted(signum)


@contextlib.contextmanager
def signals_raise() -> Iterator[None]:
    """While active, the first SIGINT, SIGTERM or SIGHUP raises :class:`Interrupted`
    in the main thread; the previous handlers come back on exit. Outside the main
    thread it changes nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    handler = _Raise()
    old = {}
    try:
        for s in SIGNALS:
            old[s] = signal.signal(s, handler)
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
