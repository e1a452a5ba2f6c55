"""Wall-clock time per solver stage (seconds), accumulated between resets, and the
process's age."""
import os
import time
from collections import OrderedDict


class StageTimers:
    """Accumulates seconds per named stage; ``sync`` makes GPU timings honest."""

    def __init__(self, sync=None):
        self._sync = sync
        self.total = OrderedDict()

    def run(self, name, fn, *args):
        t0 = time.perf_counter()
        out = fn(*args)
        if self._sync is not None:
            self._sync()
        self.total[name] = self.total.get(name, 0.0) + time.perf_counter() - t0
        return out

    def reset(self):
        snap = dict(self.total)
        self.total = OrderedDict((k, 0.0) for k in self.total)
        return snap


def process_seconds() -> float:
    """Wall seconds since this process started (from /proc on Linux; elsewhere since
    this module was imported, early in the command line's start)."""
    try:
        with open("/proc/self/stat", "rb") as f:
            # the fields after the command name (which may hold spaces) follow its ")"
            fields = f.read().rsplit(b")", 1)[1].split()
        with open("/proc/uptime", "rb") as f:
            uptime = float(f.read().split()[0])
        return max(uptime - int(fields[19]) / os.sysconf("SC_CLK_TCK"), 0.0)
    except (OSError, ValueError, IndexError):
        return time.perf_counter() - _IMPORTED


#: Origin of :func:`process_seconds` where /proc is missing.
_IMPORTED = time.perf_counter()
