"""Per-body sums over the particles of rigid bodies, in parallel and in a fixed order
(the rigid stage of docs/architecture.md, "The step").

A body's mass, momenta and inertia (when it is rebuilt), the force and torque of the
fluid on it (every step) and of its contacts (every sub-step) are sums over its
particles. Adding them with atomics into the few bodies had every thread of the pass
contend for the same addresses, and the order of the additions, so the rounding,
followed the threads' timing: two runs of a rigid scene on two threads drifted apart.

Here the sums have an order of their own, the same on any number of threads:

  1. ``members``: the particles of bodies in index order (a blocked exclusive prefix
     sum, :mod:`icemelt.core.scan`);
  2. runs: the members cut where the body changes and every ``RUN`` members, so a run
     is a stretch of one body (a body's particles sit together, sorted by cell);
  3. each run is summed serially in member order, the runs in parallel (``part``);
  4. one serial loop over the runs, in order, adds each run's sum to its body.

Step 4 adds as many values as there are runs (a few per body), not per particle.
The functions are ``ti.func`` loops meant for the top level of a kernel: each loop
runs as its own parallel pass (step 4 serially), so one kernel holds all of them.
"""
import taichi as ti

from icemelt.core.scan import SCAN_BLOCK, block_offsets, block_ranks, scan_blocks

#: Most members in one run: small enough that a body of a few thousand particles gives
#: the threads tens of runs, large enough that the serial pass over the runs is short.
RUN = 256
#: Width of a run's partial sum (the widest sum: angular momentum and inertia).
WIDTH = 12


@ti.data_oriented
class BodySums:
    """Members, runs and run sums for ``n`` particles of which at most ``most`` can
    belong to bodies at once (the particles that can be ice)."""

    def __init__(self, particles, n: int, most: int):
        self.particles = particles
        most = max(1, min(int(most), int(n)))
        self.members = ti.field(ti.i32, max(1, n))
        self.n_members = ti.field(ti.i32, ())
        self.n_runs = ti.field(ti.i32, ())
        self.rank = ti.field(ti.i32, max(1, n))    # scratch of the prefix sums
        self.block_sum = ti.field(ti.i32, scan_blocks(n) + 1)
        runs = most + most // RUN + 2
        self.run_start = ti.field(ti.i32, runs + 1)
        self.part = ti.Vector.field(WIDTH, ti.f32, runs)

    @ti.func
    def _body(self, i):
        return self.particles.attrs.body[i]

    @ti.func
    def _is_member(self, i):
        return ti.select(self._body(i) >= 0, 1, 0)

    @ti.func
    def _starts_run(self, k):
        """1 when member k begins a run."""
        start = 1
        if k % RUN != 0:
            start = ti.select(self._body(self.members[k]) != self._body(self.members[k - 1]), 1, 0)
        return start

    @ti.func
    def list_members(self, n):
        """``members`` and the runs of the particles i < n with body >= 0."""
        block_ranks(n, self._is_member, self.rank, self.block_sum)
        block_offsets(n, self.block_sum)
        self.n_members[None] = self.block_sum[(n + SCAN_BLOCK - 1) // SCAN_BLOCK]
        for i in range(n):
            if self._body(i) >= 0:
                self.members[self.block_sum[i // SCAN_BLOCK] + self.rank[i]] = i
        m = self.n_members[None]
        block_ranks(m, self._starts_run, self.rank, self.block_sum)
        block_offsets(m, self.block_sum)
        self.n_runs[None] = self.block_sum[(m + SCAN_BLOCK - 1) // SCAN_BLOCK]
        for k in range(m):
            if self._starts_run(k):
                self.run_start[self.block_sum[k // SCAN_BLOCK] + self.rank[k]] = k
        self.run_start[self.n_runs[None]] = self.n_members[None]

    @ti.func
    def body_of_run(self, r):
        return self._body(self.members[self.run_start[r]])

    @ti.func
    def sum_runs(self, value: ti.template(), runs, arg):
        """part[r] = the sum of ``value(i, b, arg)`` (a WIDTH-vector) over run r's members
        in order, for r < ``runs`` (0 skips the pass), the runs in parallel."""
        for r in range(runs):
            b = self.body_of_run(r)
            acc = ti.Vector.zero(ti.f32, WIDTH)
            for k in range(self.run_start[r], self.run_start[r + 1]):
                acc += value(self.members[k], b, arg)
            self.part[r] = acc

    @ti.func
    def add_runs(self, add: ti.template(), runs):
        """``add(b, part[r])`` for r < ``runs`` in order, on one thread."""
        ti.loop_config(serialize=True)
        for r in range(runs):
            add(self.body_of_run(r), self.part[r])
