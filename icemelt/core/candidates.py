"""Candidate lists of the neighbour grid (:class:`icemelt.core.neighbors.NeighborGrid`):
Verlet lists with a skin (Verlet 1967; Allen & Tildesley, "Computer Simulation of
Liquids", sec. 5.3), the lists lent to particles without one, and the bound on the
particles' displacements that says when the lists must be collected again.

After a sort, :meth:`CandidateLists.collect` walks the cells for every wanted
particle's candidates, the particles within h + skin, and notes the positions. Every
step then filters them (``NeighborGrid.gather``) for the pairs within h. A pair missing
from the candidates was farther apart than h + skin, and its distance has since
changed by at most |d_i - d_j|, d the displacements since the collect; while that is
within the skin the filtered lists are exact (:func:`lists_stale`).

Particles without a list of their own (the domain walls) can be lent the lists of
others (``collect``'s ``lends``): each gets the lenders that have it among their
candidates, which is the lenders within h + skin of it, as its candidate list
(:meth:`CandidateLists.for_each_candidate`), sorted by index.
"""
import taichi as ti


def lists_stale(moved_max: float, moved_spread: float, skin: float) -> bool:
    """Whether candidate lists collected with ``skin`` (m) can miss a pair now closer
    than h, given the particles' displacements d since: their largest length
    ``moved_max`` and the diagonal ``moved_spread`` of the box that holds them all (m).

    A pair missing from the lists was farther apart than h + skin, and its distance has
    changed by at most |d_i - d_j|, which is at most 2 moved_max and at most
    moved_spread (both points lie in the box). While the smaller bound is within the
    skin the lists are exact. The box counts where the flow moves together: in the
    developed dam break, whose front runs at 3 m/s, its diagonal is about 0.65 of
    2 max |d|, so the lists last about 1.5 times as many steps. The box must hold d = 0
    too (the guard's slots start at 0), so that moved_max <= moved_spread and no
    particle has moved more than the skin while the lists are kept (so that
    ``NeighborGrid.scan`` stays exact over the grid binned at the collect)."""
    return skin > 0 and min(2.0 * moved_max, moved_spread) > skin


@ti.data_oriented
class CandidateLists:
    """The candidate-list half of :class:`icemelt.core.neighbors.NeighborGrid` (its fields
    cand, cand_count, x_ref, its cell walk and its filter live there)."""

    @ti.func
    def _no_task(self, i, j, r_vec, r2, acc: ti.template()):
        pass

    @ti.func
    def _nobody(self, i):
        return False

    @ti.func
    def _lend(self, i, wanted: ti.template(), lends: ti.template()):
        # push: lender i appends itself to the list of every list-less candidate
        C = ti.static(self.max_candidates)
        if lends(i):
            base = i * C
            for k in range(ti.min(self.cand_count[i], C)):
                j = self.cand[base + k]
                if not wanted(j):
                    slot = ti.atomic_add(self.cand_count[j], 1)
                    if slot < C:
                        self.cand[j * C + slot] = i

    @ti.func
    def _borrow(self, j, x: ti.template(), lends: ti.template()):
        # pull: list-less j walks the cells for the lenders within h + skin, in index
        # order, without atomics (runtime.divergent_atomics_safe)
        xj = x[j]
        c = self.cell_of(xj)
        m = ti.static(self.cells_per_h)
        x0 = ti.max(c[0] - m, 0)
        x1 = ti.min(c[0] + m, ti.static(self.dims[0] - 1))
        C = ti.static(self.max_candidates)
        reach2 = ti.static((self.h + self.skin) ** 2)
        count = 0
        for row in range((2 * m + 1) ** 2):
            cy = c[1] + (row % (2 * m + 1) - m)
            cz = c[2] + (row // (2 * m + 1) - m)
            if 0 <= cy < ti.static(self.dims[1]) and 0 <= cz < ti.static(self.dims[2]):
                base = (cz * ti.static(self.dims[1]) + cy) * ti.static(self.dims[0])
                for i in range(self.cell_start[base + x0], self.cell_start[base + x1 + 1]):
                    r_vec = xj - x[i]
                    self.cand[j * C + ti.min(count, C - 1)] = i
                    if r_vec.dot(r_vec) < reach2 and lends(i):
                        count += 1
        self._finish(j, count, 2)

    @ti.kernel
    def _collect(self, x: ti.template(), n: ti.i32, wanted: ti.template(), lends: ti.template(),
                 lending: ti.template()):
        # Lent lists: a particle without a list of its own gets every lender that has
        # it among its candidates (the radius is the same from both ends). Where atomics
        # inside loops are exact (runtime.divergent_atomics_safe) each lender pushes
        # itself onto its list-less candidates' lists, right after its own walk while
        # its list is in cache (a pass of its own reads the lists back from memory: 7 ms
        # per collect against 3.4 ms, the developed dam break with all its fluid
        # lending); elsewhere each list-less particle walks the cells for its lenders.
        C = ti.static(self.max_candidates)
        push = ti.static(self.push_lending)
        for i in range(n):
            if not wanted(i):
                self.cand_count[i] = 0
        for i in range(n):
            self.x_ref[i] = x[i]
            if wanted(i):
                unused = 0
                self._walk(i, x, ti.static(self.h + self.skin), self._no_task, unused, 2, True)
                if ti.static(push and lending):
                    self._lend(i, wanted, lends)
            elif ti.static(not push and lending):
                self._borrow(i, x, lends)
        # pushed appends come in thread order: sort each lent list by index, so sums
        # over it are the same run after run (and in the order of a walk over the cells)
        if ti.static(push and lending):
            for j in range(n):
                if not wanted(j):
                    count = self.cand_count[j]
                    if count > C:
                        ti.atomic_add(self.overflow[None], 1)
                    lo = j * C
                    hi = lo + ti.min(count, C)
                    for a in range(lo + 1, hi):
                        v = self.cand[a]
                        b = a - 1
                        while b >= lo:   # (no `and`: Taichi evaluates both sides)
                            if self.cand[b] <= v:
                                break
                            self.cand[b + 1] = self.cand[b]
                            b -= 1
                        self.cand[b + 1] = v

    def collect(self, x, n: int, wanted, lends=None) -> None:
        """Candidate lists (all j within h + skin) of the particles i < n for which the
        ``ti.func`` ``wanted(i)`` is true, and the positions they were taken at; call
        after :meth:`build` and :meth:`reorder`. Only with a skin.

        ``lends(i)`` (a ``ti.func``, optional) marks particles whose lists are lent:
        each particle without a list of its own then gets, as its candidate list, the
        lenders within h + skin of it (sorted by index), for :meth:`for_each_candidate`
        (the boundary pressure of walls: the fluid around them). Lenders must be
        wanted."""
        if self.max_candidates == 0:
            raise RuntimeError("collect needs a grid with a skin and neighbour lists")
        self._collect(x, n, wanted, self._nobody if lends is None else lends, lends is not None)

    @ti.func
    def candidate_count(self, i):
        """Length of i's candidate list (its own or lent)."""
        return self.cand_count[i]

    @ti.func
    def for_each_candidate(self, i, x: ti.template(), task: ti.template(), ret: ti.template()):
        """Call ``task(i, j, r_vec, r2, ret)`` for every j in i's candidate list (its own or
        lent), those at r >= h included: the task weighs them (zero beyond h, no branch
        on r, as for :meth:`gather_masked`). Fresh lists give every j within h."""
        self._filter(i, x, ti.static(self.h), task, ret, 0, True)

    @ti.func
    def moved(self, i, xi):
        """xi - x_i at the last :meth:`collect` (m); 0 without a skin."""
        d = ti.Vector([0.0, 0.0, 0.0])
        if ti.static(self.max_candidates > 0):
            d = xi - self.x_ref[i]
        return d

    @ti.func
    def moved_sq(self, i, xi):
        """|xi - x_i at the last :meth:`collect`|^2 (m^2); 0 without a skin."""
        d = self.moved(i, xi)
        return d.dot(d)
