"""Wall-clock time per solver stage (seconds), accumulated between resets."""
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
