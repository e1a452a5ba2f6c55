"""Connected pieces of rigid ice bodies and their body indices (the rigid stage of
docs/architecture.md, "The step"; docs/model.md).

Two ice particles of one body are connected when they are face or edge neighbours on
the lattice (closer than 1.5 spacings). Labels start as each particle's own index and
fall to the smallest index of the piece by min-label sweeps over the neighbour lists
(with a pointer jump per sweep), so a piece's root is its lowest particle index. A
sweep updates the labels in place, so each thread's share of the particles carries a
label along every path that runs the way it walks in one sweep; the sweeps alternate
between rising and falling index, so paths either way need few of them (the dinosaur's
first 6 frames: 4.0 sweeps per search instead of 14.8). Every order ends at the same labels.

Body indices are kept for life: the largest piece of a body (ties: the lowest root)
keeps the body's index, every other piece takes the next free index, in root order.
The last body slot (``capacity - 1``) collects refrozen ice that touches no body: all of
its pieces take new indices.
That order comes from a blocked exclusive prefix sum over the particles
(:mod:`icemelt.core.scan`), so no kernel walks all particles on one thread.
"""
import taichi as ti

from icemelt.core.scan import SCAN_BLOCK, block_offsets, block_ranks, scan_blocks
from icemelt.core.state import KIND_ICE

LabelAcc = ti.types.struct(l=ti.i32, b=ti.i32)
#: Slots of Pieces.counter.
SWEEP_CHANGED, N_PIECES, DETACHED, NEXT_ID, LIVE_BODIES = range(5)


@ti.data_oriented
class Pieces:
    """Labelling scratch for ``n`` particles and ``capacity`` bodies."""

    def __init__(self, particles, grid, diameter: float, capacity: int):
        self.particles = particles
        self.grid = grid
        n = particles.n
        self.capacity = capacity
        self.orphan = capacity - 1
        self.label = ti.field(ti.i32, n)     # connected-component label
        self.new_id = ti.field(ti.i32, n)    # body index of a root label
        self.piece = ti.field(ti.i32, n)     # particles of the piece rooted here
        self.rank = ti.field(ti.i32, n)      # new pieces before this root (prefix sum)
        self.block_sum = ti.field(ti.i32, scan_blocks(n) + 1)
        self.best = ti.field(ti.i32, capacity)    # largest piece of a body
        self.winner = ti.field(ti.i32, capacity)  # its root; it keeps the body index
        self.counter = ti.field(ti.i32, 8)        # slots above
        self.sweeps = 0                           # label sweeps so far (all finds)
        link2 = (1.5 * diameter) ** 2
        particles = self.particles

        @ti.func
        def label_task(i, j, r_vec, r2, acc: ti.template()):
            if r2 < link2 and particles.attrs.body[j] == acc.b and particles.attrs.kind[j] == KIND_ICE:
                acc.l = ti.min(acc.l, self.label[j])

        self._label_task = label_task

    @ti.kernel
    def _label_init(self, n: ti.i32):
        for i in range(n):
            self.label[i] = -1
            if self.particles.attrs.body[i] >= 0:
                self.label[i] = i

    @ti.kernel
    def _label_sweep(self, n: ti.i32, down: ti.i32):
        """One sweep of min-label propagation within bodies (plus a pointer jump),
        ``down``: from the highest index to the lowest (module docstring)."""
        self.counter[SWEEP_CHANGED] = 0
        for k in range(n):
            i = ti.select(down != 0, n - 1 - k, k)
            l0 = self.label[i]
            if l0 >= 0:
                acc = LabelAcc(l=l0, b=self.particles.attrs.body[i])
                self.grid.for_each_neighbor(i, self.particles.state.x, self._label_task, acc)
                lj = self.label[acc.l]
                if lj >= 0:
                    acc.l = ti.min(acc.l, lj)
                if acc.l < l0:
                    self.label[i] = acc.l
                    self.counter[SWEEP_CHANGED] += 1

    @ti.kernel
    def _clear(self, n: ti.i32):
        for b in range(self.capacity):
            self.best[b] = 0
            self.winner[b] = n

    @ti.kernel
    def _piece_sizes(self, n: ti.i32):
        for i in range(n):
            self.piece[i] = 0

    @ti.kernel
    def _count_members(self, n: ti.i32):
        for i in range(n):
            if self.label[i] >= 0:
                ti.atomic_add(self.piece[self.label[i]], 1)

    @ti.kernel
    def _largest(self, n: ti.i32):
        for i in range(n):
            if self.label[i] == i:
                ti.atomic_max(self.best[self.particles.attrs.body[i]], self.piece[i])

    @ti.kernel
    def _winners(self, n: ti.i32):
        for i in range(n):
            if self.label[i] == i and self.piece[i] == self.best[self.particles.attrs.body[i]]:
                ti.atomic_min(self.winner[self.particles.attrs.body[i]], i)

    @ti.func
    def _is_new_root(self, i):
        """1 when particle i roots a piece that does not keep its body's index."""
        new = 0
        b = self.particles.attrs.body[i]
        if self.label[i] == i and (self.winner[b] != i or b == ti.static(self.orphan)):
            new = 1
        return new

    @ti.kernel
    def _scan(self, n: ti.i32, next_id: ti.i32):
        """The new pieces before each root (rank and block_sum); counter[NEXT_ID] the
        first index free after them."""
        block_ranks(n, self._is_new_root, self.rank, self.block_sum)
        block_offsets(n, self.block_sum)
        self.counter[NEXT_ID] = next_id + self.block_sum[(n + SCAN_BLOCK - 1) // SCAN_BLOCK]

    @ti.kernel
    def _ids(self, n: ti.i32, next_id: ti.i32):
        """counter[N_PIECES] = pieces; new_id of every root."""
        self.counter[N_PIECES] = 0
        for i in range(n):
            if self.label[i] == i:
                ti.atomic_add(self.counter[N_PIECES], 1)
                b = self.particles.attrs.body[i]
                if self.winner[b] == i and b != ti.static(self.orphan):
                    self.new_id[i] = b
                else:
                    self.new_id[i] = next_id + self.block_sum[i // SCAN_BLOCK] + self.rank[i]

    @ti.kernel
    def relabel(self, n: ti.i32):
        """Every particle of a piece takes the piece's body index."""
        for i in range(n):
            if self.label[i] >= 0:
                self.particles.attrs.body[i] = self.new_id[self.label[i]]

    def find(self, n: int, next_id: int) -> None:
        """Label the pieces of every body and give them indices from ``next_id`` on;
        counter[N_PIECES] and counter[NEXT_ID] hold the results (read them on the
        host). Reads one value per sweep back to the host (pieces are looked for
        every ``rigid.split_every`` steps, not every step)."""
        self._label_init(n)
        for sweep in range(n):
            self._label_sweep(n, sweep % 2)
            self.sweeps += 1
            if int(self.counter[SWEEP_CHANGED]) == 0:
                break
        self._clear(n)
        self._piece_sizes(n)
        self._count_members(n)
        self._largest(n)
        self._winners(n)
        self._scan(n, next_id)
        self._ids(n, next_id)
