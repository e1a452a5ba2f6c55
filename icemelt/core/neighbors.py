"""Uniform-grid neighbour search by counting sort (Green 2010, "Particle simulation using CUDA").

Every step: each particle gets the key of its grid cell (cell edge h / m, m =
``cells_per_h``, x the fastest axis), a counting sort with a blocked prefix sum gives
each cell a contiguous range, and all particle arrays are reordered by cell so
neighbours sit close in memory. Because x is the fastest axis, the 2m + 1 cells
(cx-m .. cx+m, cy, cz) are one contiguous range: a query walks (2m+1)^2 rows instead
of (2m+1)^3 cells. (The row loop is deliberately not unrolled: ``ti.static`` rows
inlined every pass 25 times and took compile time from 0.5 s to 7.5 s per simulation
for no speed-up we could measure.)

Two loops, one layered on the other:
  * :meth:`NeighborGrid.gather` finds each particle's neighbours and stores them as its
    list for this step (the density pass calls it, computing density on the way);
  * :meth:`NeighborGrid.for_each_neighbor` iterates the stored list: every later pass
    (boundary pressure aside, which :meth:`scan` serves) passes it a small
    ``@ti.func`` task.

With a ``skin`` (Verlet 1967's neighbour list with a margin; Allen & Tildesley,
"Computer Simulation of Liquids", sec. 5.3) the sort and the cell walk do not run every
step. :meth:`NeighborGrid.collect` walks the cells for the candidates within h + skin and
notes every particle's position; ``gather`` then only filters that candidate list
for the pairs within h. While no two particles' displacements since differ by more
than the skin, every pair now closer than h was closer than h + skin then, so the
filtered list is exact: the caller bounds the displacements (:meth:`moved`, by their
largest length and by the box that holds them and d = 0,
:func:`icemelt.core.candidates.lists_stale`) and refreshes when the bound passes the skin.
No particle has then moved more than the skin, and cells are (h + skin) / m wide, so
:meth:`scan` stays exact over the grid binned at the last refresh. Walking the cells costs far more than filtering a list
once the particles have left their starting lattice (cells then hold 0 to 3 particles
and the row loops' trip counts stop being predictable), so the skin pays for its
longer candidate lists.

The candidate lists, the lists lent to particles without one and the bound on the
displacements since are in :mod:`icemelt.core.candidates`.
"""

import math
from typing import Optional

import numpy as np
import taichi as ti

from icemelt import runtime
from icemelt.core.candidates import CandidateLists
from icemelt.core.scan import SCAN_BLOCK, block_offsets, block_ranks, scan_blocks



def lattice_neighbor_count(ratio: float) -> int:
    """Points of the unit cubic lattice closer than ``ratio`` to one of them (itself
    included): a particle's neighbours at rest for h = ratio x spacing."""
    n = int(math.ceil(ratio))
    g = np.arange(-n, n + 1)
    r2 = g[:, None, None] ** 2 + g[None, :, None] ** 2 + g[None, None, :] ** 2
    return int((r2 < ratio * ratio - 1e-9).sum())


def neighbor_capacity(ratio: float, at_two: int = 64) -> int:
    """Neighbour-list length for h = ratio x spacing: the lattice neighbours at rest
    times the margin a list of ``at_two`` entries has at ratio 2 (for compressed and
    disordered neighbourhoods), in multiples of 8, and never below ``at_two``."""
    margin = at_two / lattice_neighbor_count(2.0)
    return max(int(at_two), 8 * int(math.ceil(margin * lattice_neighbor_count(ratio) / 8.0)))


#: Neighbour-list skin, as a fraction of h (module docstring): the cells are sorted and
#: walked only when two particles' displacements since the last walk may differ by more
#: than the skin (about every 5 steps of the developed dam break), for candidate lists
#: (1 + skin)^3 (1.33x) as long as the neighbour lists. docs/performance.md has the
#: measurements behind it.
NEIGHBOR_SKIN = 0.1


def candidate_capacity(ratio: float, skin: float) -> int:
    """Candidate-list length for h = ratio x spacing and a skin (fraction of h): a
    neighbour list's capacity at radius h (1 + skin); 0 without a skin."""
    return neighbor_capacity(ratio * (1.0 + skin)) if skin > 0 else 0


@ti.data_oriented
class NeighborGrid(CandidateLists):
    """Dense cell grid over the box [lo, hi] padded by one cell on every side.

    Fields (allocated once):
      cell_start: i32 (n_cells + 1,)  first sorted particle index of each cell
      cell_count: i32 (n_cells,)      particles per cell (scratch of the sort)
      key:        i32 (capacity,)     cell of each particle before reordering
      slot:       i32 (capacity,)     rank of the particle inside its cell (from an atomic)
      perm:       i32 (capacity,)     old index of the particle at each sorted position;
                                      cells are ordered by old index, so the sort is
                                      deterministic (bit-for-bit reruns and resumes)
    Particles outside the box are clamped into the border cells, so indexes stay
    in range for any position (including inf; NaN lands in cell 0).
    """

    def __init__(self, lo, hi, h: float, capacity: int, cells_per_h: int = 2,
                 max_neighbors: int = 0, skin: float = 0.0, max_candidates: int = 0,
                 push_lending: Optional[bool] = None):
        lo = np.asarray(lo, dtype=np.float64)
        hi = np.asarray(hi, dtype=np.float64)
        if h <= 0:
            raise ValueError("h must be positive")
        if skin < 0:
            raise ValueError("skin must not be negative")
        self.cells_per_h = int(cells_per_h)
        self.h = float(h)
        self.skin = float(skin)
        cell_size = (self.h + self.skin) / self.cells_per_h * (1.0 + 1e-6)
        self.cell_size = cell_size
        self.max_neighbors = int(max_neighbors)
        dims = np.maximum(np.ceil((hi - lo) / cell_size).astype(np.int64), 1) + 2
        self.origin = lo - cell_size  # one padding cell below lo
        self.dims = tuple(int(d) for d in dims)
        self.n_cells = int(np.prod(dims))
        if self.n_cells > 2**31 - 2:
            raise ValueError(f"neighbour grid of {self.n_cells} cells is too large")
        self.capacity = int(capacity)
        self.n_blocks = scan_blocks(self.n_cells)
        self.cell_start = ti.field(ti.i32, self.n_cells + 1)
        self.cell_count = ti.field(ti.i32, self.n_cells)
        self.block_sum = ti.field(ti.i32, self.n_blocks + 1)
        self.key = ti.field(ti.i32, self.capacity)
        self.slot = ti.field(ti.i32, self.capacity)
        self.perm = ti.field(ti.i32, self.capacity)  # sorted position -> old index
        self.overflow = ti.field(ti.i32, ())
        if self.max_neighbors > 0:
            self.nbr = ti.field(ti.i32, self.capacity * self.max_neighbors)
            self.nbr_count = ti.field(ti.i32, self.capacity)
        self.max_candidates = 0
        if self.skin > 0 and self.max_neighbors > 0:
            self.max_candidates = int(max(max_candidates, max_neighbors))
            self.cand = ti.field(ti.i32, self.capacity * self.max_candidates)
            self.cand_count = ti.field(ti.i32, self.capacity)
            self.x_ref = ti.Vector.field(3, ti.f32, self.capacity)
        self._inv = 1.0 / self.cell_size
        self._o = tuple(float(c) for c in self.origin)
        # how lent lists are made (collect): pushed by the lenders where the backend's
        # atomics allow it, else pulled by walking the cells; None: by the backend
        self.push_lending = (runtime.divergent_atomics_safe() if push_lending is None
                             else bool(push_lending))

    # -- cell arithmetic -----------------------------------------------------------
    @ti.func
    def cell_of(self, x):
        """Integer cell coordinates of position x, clamped into the grid."""
        c = ti.Vector([0, 0, 0])
        for d in ti.static(range(3)):
            f = (x[d] - ti.static(self._o[d])) * ti.static(self._inv)
            f = ti.math.clamp(f, 0.0, ti.static(float(self.dims[d] - 1)))
            c[d] = ti.cast(f, ti.i32)  # NaN casts to an arbitrary int: clamp again
            c[d] = ti.math.clamp(c[d], 0, ti.static(self.dims[d] - 1))
        return c

    @ti.func
    def key_of(self, c):
        return (c[2] * ti.static(self.dims[1]) + c[1]) * ti.static(self.dims[0]) + c[0]

    # -- counting sort -------------------------------------------------------------
    @ti.kernel
    def _count(self, x: ti.template(), n: ti.i32):
        for c in range(self.n_cells):
            self.cell_count[c] = 0
        for i in range(n):
            k = self.key_of(self.cell_of(x[i]))
            self.key[i] = k
            self.slot[i] = ti.atomic_add(self.cell_count[k], 1)

    @ti.func
    def _cell_count(self, c):
        return self.cell_count[c]

    @ti.kernel
    def _scan(self):
        # blocked exclusive prefix sum of the cell counts (icemelt.core.scan)
        block_ranks(self.n_cells, self._cell_count, self.cell_start, self.block_sum)
        block_offsets(self.n_cells, self.block_sum)
        self.cell_start[self.n_cells] = self.block_sum[self.n_blocks]
        for c in range(self.n_cells):
            self.cell_start[c] += self.block_sum[c // SCAN_BLOCK]

    @ti.kernel
    def _place(self, n: ti.i32):
        # where each particle goes; the rank from the atomic counter depends on thread
        # timing, so each cell's range is then sorted by the particles' old index:
        # the order (and every sum over neighbours) is the same run after run
        for i in range(n):
            self.perm[self.cell_start[self.key[i]] + self.slot[i]] = i
        for c in range(self.n_cells):
            lo = self.cell_start[c]
            hi = self.cell_start[c + 1]
            for a in range(lo + 1, hi):
                v = self.perm[a]
                b = a - 1
                while b >= lo and self.perm[b] > v:
                    self.perm[b + 1] = self.perm[b]
                    b -= 1
                self.perm[b + 1] = v

    @ti.kernel
    def _gather_fields(self, src: ti.template(), dst: ti.template(), n: ti.i32):
        for k in range(n):
            i = self.perm[k]
            for f in ti.static(range(len(src))):
                dst[f][k] = src[f][i]

    @ti.kernel
    def _copy(self, src: ti.template(), dst: ti.template(), n: ti.i32):
        for i in range(n):
            for f in ti.static(range(len(src))):
                dst[f][i] = src[f][i]

    def build(self, x, n: int):
        """Bin ``n`` particles at positions ``x`` (vec3 field) without moving them."""
        self._count(x, n)
        self._scan()

    def reorder(self, fields, scratch, n: int):
        """Permute each field in ``fields`` by cell, using the same-typed ``scratch``.

        ``fields`` and ``scratch`` are sequences of equal-typed Taichi (struct) fields.
        Call after :meth:`build` with the same ``n``; afterwards cell c holds
        particles cell_start[c] .. cell_start[c+1]-1.
        """
        fields, scratch = tuple(fields), tuple(scratch)
        self._place(n)
        self._gather_fields(fields, scratch, n)
        self._copy(scratch, fields, n)

    # -- neighbour loops ---------------------------------------------------------------
    @ti.func
    def _visit(self, i, j, xi, x: ti.template(), h: ti.template(), task: ti.template(),
               ret: ti.template(), store: ti.template(), masked: ti.template(), count):
        """One candidate j of i: the task, and j appended to the stored list when closer
        than h. store: 0 nothing, 1 the neighbour list (nbr), 2 the candidate list
        (cand); masked: the task is called for every candidate and weighs it itself
        (zero at r >= h), and the list append has no branch: a candidate's inside/outside
        test is a coin toss once particles are disordered, so branches on it mispredict."""
        r_vec = xi - x[j]
        r2 = r_vec.dot(r_vec)
        inside = r2 < h * h
        if ti.static(masked):
            if ti.static(store == 1):
                self.nbr[i * ti.static(self.max_neighbors)
                         + ti.min(count, ti.static(self.max_neighbors - 1))] = j
                count += ti.cast(inside, ti.i32)
            if ti.static(store == 2):
                self.cand[i * ti.static(self.max_candidates)
                          + ti.min(count, ti.static(self.max_candidates - 1))] = j
                count += ti.cast(inside, ti.i32)
            task(i, j, r_vec, r2, ret)
        else:
            if inside:
                if ti.static(store == 1):
                    if count < ti.static(self.max_neighbors):
                        self.nbr[i * ti.static(self.max_neighbors) + count] = j
                    count += 1
                if ti.static(store == 2):
                    if count < ti.static(self.max_candidates):
                        self.cand[i * ti.static(self.max_candidates) + count] = j
                    count += 1
                task(i, j, r_vec, r2, ret)
        return count

    @ti.func
    def _finish(self, i, count, store: ti.template()):
        if ti.static(store == 1):
            self.nbr_count[i] = count
            if count > ti.static(self.max_neighbors):
                ti.atomic_add(self.overflow[None], 1)
        if ti.static(store == 2):
            self.cand_count[i] = count
            if count > ti.static(self.max_candidates):
                ti.atomic_add(self.overflow[None], 1)

    @ti.func
    def _walk(self, i, x: ti.template(), h: ti.template(), task: ti.template(), ret: ti.template(),
              store: ti.template(), masked: ti.template()):
        xi = x[i]
        c = self.cell_of(xi)
        m = ti.static(self.cells_per_h)
        x0 = ti.max(c[0] - m, 0)
        x1 = ti.min(c[0] + m, ti.static(self.dims[0] - 1))
        count = 0
        for row in range((2 * m + 1) ** 2):
            cy = c[1] + (row % (2 * m + 1) - m)
            cz = c[2] + (row // (2 * m + 1) - m)
            if 0 <= cy < ti.static(self.dims[1]) and 0 <= cz < ti.static(self.dims[2]):
                base = (cz * ti.static(self.dims[1]) + cy) * ti.static(self.dims[0])
                for j in range(self.cell_start[base + x0], self.cell_start[base + x1 + 1]):
                    count = self._visit(i, j, xi, x, h, task, ret, store, masked, count)
        self._finish(i, count, store)

    @ti.func
    def _filter(self, i, x: ti.template(), h: ti.template(), task: ti.template(),
                ret: ti.template(), store: ti.template(), masked: ti.template()):
        # i's candidates, 32 at a time: first a loop with no store, the task and one
        # bit per candidate inside h, which the compiler vectorises (8 candidates per
        # instruction), then, for store 1, the appends to the neighbour list from the
        # bits. Appending inside the first loop keeps it scalar: the developed 100k dam
        # break's density pass took 12.7 ms that way, 11.0 ms this way.
        xi = x[i]
        base = i * ti.static(self.max_candidates)
        n_c = ti.min(self.cand_count[i], ti.static(self.max_candidates))
        count = 0
        for w in range((n_c + 31) >> 5):
            word = ti.u32(0)
            for k in range(w * 32, ti.min(w * 32 + 32, n_c)):
                j = self.cand[base + k]
                r_vec = xi - x[j]
                r2 = r_vec.dot(r_vec)
                if ti.static(store == 1):
                    word |= ti.cast(r2 < h * h, ti.u32) << ti.cast(k & 31, ti.u32)
                if ti.static(masked):
                    task(i, j, r_vec, r2, ret)
                else:
                    if r2 < h * h:
                        task(i, j, r_vec, r2, ret)
            if ti.static(store == 1):
                for k in range(w * 32, ti.min(w * 32 + 32, n_c)):
                    self.nbr[i * ti.static(self.max_neighbors)
                             + ti.min(count, ti.static(self.max_neighbors - 1))] = self.cand[base + k]
                    count += ti.cast((word >> ti.cast(k & 31, ti.u32)) & ti.u32(1), ti.i32)
        self._finish(i, count, store)

    @ti.func
    def scan(self, i, x: ti.template(), h: ti.template(), task: ti.template(), ret: ti.template()):
        """Call ``task(i, j, r_vec, r2, ret)`` for every j with |x_i - x_j| < h, j == i included,
        found by walking the grid cells around x_i.

        ``r_vec = x[i] - x[j]``; ``ret`` is passed by reference for accumulation.
        Requires the particles to be sorted (``build`` then ``reorder``) and
        h <= cell_size * cells_per_h.
        """
        self._walk(i, x, h, task, ret, 0, False)

    @ti.func
    def gather(self, i, x: ti.template(), h: ti.template(), task: ti.template(), ret: ti.template()):
        """:meth:`scan` that also stores i's neighbour list for :meth:`for_each_neighbor`.

        With a skin the neighbours come from i's candidate list (:meth:`collect`), which
        must be fresh (:func:`icemelt.core.candidates.lists_stale` false since; module docstring),
        else from the cells. A list holds at most ``max_neighbors``; particles with more
        are counted in ``overflow`` (the solver stops with a message).
        """
        if ti.static(self.max_candidates > 0):
            self._filter(i, x, h, task, ret, 1, False)
        else:
            self._walk(i, x, h, task, ret, 1, False)

    @ti.func
    def gather_masked(self, i, x: ti.template(), h: ti.template(), task: ti.template(),
                      ret: ti.template()):
        """:meth:`gather` that calls ``task`` for every candidate, also those at r >= h
        (up to h + skin, or the cells' reach without a skin): the task must give them
        zero weight without a branch on r (e.g. :func:`icemelt.sph.kernels.cubic_masked`).
        The list stored is the same as :meth:`gather`'s."""
        if ti.static(self.max_candidates > 0):
            self._filter(i, x, h, task, ret, 1, True)
        else:
            self._walk(i, x, h, task, ret, 1, True)

    @ti.func
    def for_each_neighbor(self, i, x: ti.template(), task: ti.template(), ret: ti.template()):
        """Call ``task(i, j, r_vec, r2, ret)`` for every j in i's gathered list (this step).

        The neighbour loop of every pass after the list was gathered. A plain loop over
        an index list, which the compiler vectorises for tasks without stores (the force
        pass runs 8 neighbours per instruction on the CPU); a loop over bits of the
        candidate list instead took twice as long there.
        """
        xi = x[i]
        base = i * ti.static(self.max_neighbors)
        for k in range(ti.min(self.nbr_count[i], ti.static(self.max_neighbors))):
            j = self.nbr[base + k]
            r_vec = xi - x[j]
            task(i, j, r_vec, r_vec.dot(r_vec), ret)
