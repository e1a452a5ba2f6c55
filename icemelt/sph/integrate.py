"""Time integration of the fluid: symplectic Euler (docs/model.md, "Time step and
integration"), the guard's per-step maxima, and the displacements since the neighbour
candidates were collected (:func:`icemelt.core.candidates.lists_stale`). A part of
:class:`icemelt.sph.wcsph.WCSPH`, which it reads (particles, grid, params, guard)."""
import taichi as ti

from icemelt.core.guard import BAD_FLUID, D2_MOVED, D_NEG, D_POS, V2_FLUID
from icemelt.core.state import KIND_AIR, KIND_SOLID, KIND_WATER


@ti.data_oriented
class Integration:
    """The integrate pass of :class:`~icemelt.sph.wcsph.WCSPH` (a base class of it)."""

    @ti.func
    def _moves(self, kind):
        return kind == KIND_WATER or kind == KIND_AIR

    @ti.kernel
    def integrate(self, n: ti.i32, dt: ti.f32):
        """Symplectic Euler for fluid particles; walls are a backstop, not the boundary.
        With a neighbour skin, also bounds the displacements of all particles (rigid ice
        included, placed by the rigid stage before this) since the neighbour candidates
        were collected: their largest length and the box they lie in (guard slots
        D2_MOVED, D_POS, D_NEG; :func:`icemelt.core.candidates.lists_stale`)."""
        self.guard.reset(V2_FLUID)
        self.guard.reset(BAD_FLUID)
        if ti.static(self.grid.max_candidates > 0):
            self.guard.reset(D2_MOVED)
            for c in ti.static(range(3)):
                self.guard.reset(D_POS + c)
                self.guard.reset(D_NEG + c)
        lo = ti.Vector(ti.static(self.params.box_lo))
        hi = ti.Vector(ti.static(self.params.box_hi))
        for i in range(n):
            if self._moves(self.particles.attrs.kind[i]):
                v = self.particles.state.v[i] + dt * self.particles.a[i]
                x = self.particles.state.x[i] + dt * v
                bad = 0
                for d in ti.static(range(3)):
                    # exponent bits all set = inf or NaN; immune to fast-math folding
                    if (ti.bit_cast(x[d], ti.i32) & 0x7F800000) == 0x7F800000:
                        bad = 1
                    if (ti.bit_cast(v[d], ti.i32) & 0x7F800000) == 0x7F800000:
                        bad = 1
                    if x[d] < lo[d]:
                        x[d] = lo[d]
                        v[d] = ti.max(v[d], 0.0)
                    if x[d] > hi[d]:
                        x[d] = hi[d]
                        v[d] = ti.min(v[d], 0.0)
                if bad:
                    self.guard.count(BAD_FLUID)
                self.particles.state.v[i] = v
                self.particles.state.x[i] = x
                self.guard.max_bits(V2_FLUID, v.dot(v))
            # every particle but solids (which never move; rigid ice moves, and water
            # that froze keeps the displacement it had)
            if ti.static(self.grid.max_candidates > 0) and self.particles.attrs.kind[i] != KIND_SOLID:
                d = self.grid.moved(i, self.particles.state.x[i])
                self.guard.max_bits(D2_MOVED, d.dot(d))
                for c in ti.static(range(3)):
                    self.guard.max_bits(D_POS + c, ti.max(d[c], 0.0))
                    self.guard.max_bits(D_NEG + c, ti.max(-d[c], 0.0))
