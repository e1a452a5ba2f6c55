"""The command line's progress bar before the first frame: what the process is doing
(compiling kernels on a first run, loading them from the cache after) and for how
long, so a first run never shows a frozen bar.

Taichi compiles a kernel at its first call while holding the interpreter lock, so a
thread can only redraw the bar between two kernels; each kernel compiles in seconds
(docs/performance.md, "Cold start"), which keeps the elapsed time moving.
"""
from __future__ import annotations

import threading
from pathlib import Path

from icemelt import runtime
from icemelt.core.timing import process_seconds

#: Seconds between redraws of the bar while the first frame is on its way.
TICK_S = 0.5


def cache_is_cold(cache) -> bool:
    """Whether the offline cache folder holds no compiled kernel yet (a first run on
    this machine, or one with a new cache folder)."""
    if cache is None:
        return True
    try:
        return not any(Path(cache).glob("*.tic"))
    except OSError:
        return True


class StartTicker:
    """Redraws ``bar`` (a tqdm bar) every TICK_S with the seconds since the process
    started and what it does meanwhile, until :meth:`stop` (call it once the first
    frame is done). Does nothing for a disabled bar (not a terminal)."""

    def __init__(self, bar, cold: bool):
        self.bar = bar
        self.cold = cold
        self._compile0 = runtime.compile_seconds() if runtime.current() else 0.0
        self._done = threading.Event()
        self._thread = None

    def text(self) -> str:
        """What the bar says now."""
        elapsed = process_seconds()
        compiling = (runtime.current() is not None
                     and runtime.compile_seconds() > self._compile0 + 0.05)
        if self.cold:
            return f"compiling kernels (first run on this machine), {elapsed:.0f} s"
        if compiling:
            return f"compiling kernels, {elapsed:.0f} s"
        return f"starting, {elapsed:.0f} s"

    def _loop(self) -> None:
        while not self._done.wait(TICK_S):
            self.bar.set_postfix_str(self.text(), refresh=False)
            self.bar.refresh()

    def start(self) -> "StartTicker":
        if not getattr(self.bar, "disable", True):
            self.bar.set_postfix_str(self.text(), refresh=True)
            self._thread = threading.Thread(target=self._loop, name="icemelt-start-ticker",
                                            daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._done.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
