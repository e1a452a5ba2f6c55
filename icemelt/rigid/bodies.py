"""Particle-based rigid bodies of ice (Tanaka, Sakai & Koshizuka 2007; docs/model.md).

Each ice object, and each connected piece of one, is a rigid body made of its
particles. A body keeps its index for life: the ice objects start as bodies 0, 1, ...
(their object index), and when a body splits its largest piece keeps the index and
the others take new ones (``next_id`` up). Melted particles never rejoin a body, so a
body of k particles yields at most k - 1 new ones, and fields of length ``capacity``
= 2 x the particles that can be ice (the ice at the start, and the water when it can
refreeze; plus the object indices and one slot for refrozen ice) hold every body ever
made.

Refrozen water joins the body it touches (an ice particle of a body within 1.5
spacings; the lowest index when several) on the step it freezes, with its momentum.
Refrozen water that touches no body waits, still, for the next connected-piece search
(at most ``rigid.split_every`` steps), where its connected pieces become new bodies.
Per body:

  mass   f32 (kg)          sum_i m_i
  com    vec3 (m)          centre of mass c
  q      vec4              orientation (w, x, y, z); identity at the start, kept when
                           the body is rebuilt (a new piece takes its parent's), so
                           the body frame is the lattice of its particles
  lin    vec3 (kg m/s)     linear momentum P
  ang    vec3 (kg m^2/s)   angular momentum L about c
  I0_inv mat3 (1/(kg m^2)) inverse body-frame inertia,
                           I0 = sum_i m_i (|r_i|^2 1 - r_i r_i^T + 1e-3 s^2 1)
                           (point masses, so the particles' own sum_i m_i r_i x v_i
                           is L; the tiny isotropic term keeps one particle or a
                           row of them invertible)
  R, w, vel                rotation, angular velocity (rad/s), velocity (m/s) after the step
  (the sub-step fields are listed in :mod:`icemelt.rigid.substeps`)

Particles carry ``body`` and the body-frame offset ``r0`` in the model struct (they
travel with the reorder) and are placed rigidly every sub-step:
x_i = c + R r0_i, v_i = v + w x (x_i - c).

(Re)building a body from its particles sums P = sum m_i v_i and
L = sum m_i (x_i - c) x v_i from the particles' rigid velocities, so a particle that
melts away or a split leaves every piece with exactly the momentum it carried.
"""
import logging

import numpy as np
import taichi as ti

from icemelt.rigid.contact import RigidParams, face_bit
from icemelt.rigid.integrate import angular_velocity, quat_to_matrix
from icemelt.rigid.pieces import DETACHED, LIVE_BODIES, N_PIECES, NEXT_ID, Pieces
from icemelt.rigid.substeps import BodyMotion
from icemelt.rigid.sums import BodySums
from icemelt.core.state import KIND_ICE, KIND_SOLID

log = logging.getLogger(__name__)

MarkAcc = ti.types.struct(stamp=ti.i32, occupied=ti.i32, b=ti.i32, r0=ti.math.vec3, touch=ti.i32)


@ti.data_oriented
class RigidBodies(BodyMotion):
    """Rigid ice bodies over :class:`~icemelt.core.state.Particles`; uses the neighbour
    lists of the step (ice particles must gather them: ``SPHParams.gather_static``).
    Writes max |v|^2, NaN/inf and escaped particles into the step guard. ``n_ice``: the
    particles that can be ice (see the module docstring)."""

    def __init__(self, particles, grid, params: RigidParams, n_ice: int, guard):
        self.particles = particles
        self.grid = grid
        self.params = params
        self.guard = guard
        n = particles.n
        first = int(particles.attrs.body.to_numpy().max(initial=-1)) + 1
        self.capacity = cap = max(1, 2 * int(n_ice) + first) + 1
        self.orphan = cap - 1   # refrozen ice that touches no body, at a piece search
        self.next_id = first
        self.mass = ti.field(ti.f32, cap)
        self.com = ti.Vector.field(3, ti.f32, cap)
        self.q = ti.Vector.field(4, ti.f32, cap)
        self.q.from_numpy(np.tile(np.array([1.0, 0.0, 0.0, 0.0], np.float32), (cap, 1)))
        self.lin = ti.Vector.field(3, ti.f32, cap)
        self.ang = ti.Vector.field(3, ti.f32, cap)
        self.I0_inv = ti.Matrix.field(3, 3, ti.f32, cap)
        self.R = ti.Matrix.field(3, 3, ti.f32, cap)
        self.w = ti.Vector.field(3, ti.f32, cap)
        self.vel = ti.Vector.field(3, ti.f32, cap)
        self.F = ti.Vector.field(3, ti.f32, cap)
        self.tau = ti.Vector.field(3, ti.f32, cap)
        self._mx = ti.Vector.field(3, ti.f32, cap)
        self._inertia = ti.Matrix.field(3, 3, ti.f32, cap)
        self._alloc_motion(cap, n)
        self.pieces = Pieces(particles, grid, params.diameter, cap)
        self.sums = BodySums(particles, n, n_ice)
        self.counter = self.pieces.counter
        # solid particles near ice this step and their exposed faces (contact.py)
        self.stamp = ti.field(ti.i32, n)     # step + 1 when listed this step
        self.near = ti.field(ti.i32, n)      # listed solid particles
        self.n_near = ti.field(ti.i32, ())
        self.exposed = ti.field(ti.i32, n)  # 6-bit mask, valid for listed particles
        self.ice_exposed = ti.field(ti.i32, n)  # the same in the body frame, body particles
        self.touch = ti.field(ti.i32, n)     # 1: a body particle with a contact candidate
        # an ice particle more than a spacing beyond a wall's inner face has escaped
        self._escape_lo = tuple(float(c) - params.diameter for c in params.box_lo)
        self._escape_hi = tuple(float(c) + params.diameter for c in params.box_hi)
        self.steps = 0
        self._built = False
        self._make_tasks()

    def _make_tasks(self):
        particles = self.particles
        d = self.params.diameter
        reach2 = 3.0 * d * d  # a face contact needs |r| < sqrt(3) d (gap and two tents < d)
        link2 = (1.5 * d) ** 2
        orphan = self.orphan

        @ti.func
        def mark_task(i, j, r_vec, r2, acc: ti.template()):
            kind_j = particles.attrs.kind[j]
            if kind_j == KIND_SOLID:
                acc.touch = 1
                if r2 < reach2:
                    # a plain store (every writer stores the same stamp), listed by a
                    # second loop: an atomic here, in the neighbour loop of a struct
                    # accumulator, lost the whole accumulator through SPIR-V (lavapipe)
                    self.stamp[j] = acc.stamp
            elif kind_j == KIND_ICE:
                if particles.attrs.body[j] != acc.b:
                    acc.touch = 1
                elif r2 > 0.0:
                    acc.occupied |= face_bit(acc.r0 - particles.attrs.r0[j], d)   # in the body frame

        @ti.func
        def faces_task(i, j, r_vec, r2, acc: ti.template()):
            if r2 > 0.0 and particles.attrs.kind[j] == KIND_SOLID:
                acc |= face_bit(r_vec, d)

        @ti.func
        def join_task(i, j, r_vec, r2, acc: ti.template()):
            b_j = particles.attrs.body[j]
            if r2 < link2 and b_j >= 0 and b_j != orphan and particles.attrs.kind[j] == KIND_ICE:
                if b_j < acc:
                    acc += b_j - acc

        self._mark_task = mark_task
        self._faces_task = faces_task
        self._join_task = join_task
        self._make_contact_task()

    # -- bodies from particles: each kernel one pass; a pass with nothing to do (no
    # -- particle melted, no split) returns at once, decided on the device ---------------
    @ti.kernel
    def _detach_join(self, n: ti.i32):
        """Particles that are no longer ice leave their body (they keep x and v);
        refrozen ice (ice outside bodies) joins the body it touches, if any."""
        self.counter[DETACHED] = 0
        for i in range(n):
            if self.particles.attrs.body[i] >= 0 and self.particles.attrs.kind[i] != KIND_ICE:
                self.particles.attrs.body[i] = -1
                self.counter[DETACHED] += 1
        for i in range(n):
            if self.particles.attrs.kind[i] == KIND_ICE and self.particles.attrs.body[i] < 0:
                b = self.capacity
                self.grid.for_each_neighbor(i, self.particles.state.x, self._join_task, b)
                if b < self.capacity:
                    self.particles.attrs.body[i] = b
                    self.counter[DETACHED] += 1   # topology changed: rebuild

    @ti.kernel
    def _adopt_orphans(self, n: ti.i32):
        """Refrozen ice that joined no body goes to the orphan slot, whose connected
        pieces the piece search turns into new bodies."""
        orphan = ti.static(self.orphan)
        for i in range(n):
            if self.particles.attrs.kind[i] == KIND_ICE and self.particles.attrs.body[i] < 0:
                self.particles.attrs.body[i] = orphan

    @ti.func
    def _rebuilding(self, force):
        return force != 0 or self.counter[DETACHED] > 0

    @ti.func
    def _rebuild_range(self, m, force):
        """m when the bodies are rebuilt this step, else 0: the sums' loops then run no
        iteration at all (steps where nothing detached)."""
        return ti.select(self._rebuilding(force), m, 0)

    @ti.func
    def _mass_value(self, i, b, unused):
        m = self.particles.attrs.m[i]
        x = m * self.particles.state.x[i]
        v = m * self.particles.state.v[i]
        return ti.Vector([m, x[0], x[1], x[2], v[0], v[1], v[2], 0.0, 0.0, 0.0, 0.0, 0.0])

    @ti.func
    def _add_mass(self, b, p):
        self.mass[b] += p[0]
        self._mx[b] += ti.Vector([p[1], p[2], p[3]])
        self.lin[b] += ti.Vector([p[4], p[5], p[6]])

    @ti.func
    def _inertia_value(self, i, b, unused):
        s2 = ti.static(1e-3 * self.params.diameter ** 2)
        m = self.particles.attrs.m[i]
        r = self.particles.state.x[i] - self.com[b]
        # the body keeps its orientation (a new piece its parent's), so the body frame
        # stays the lattice of its particles (their faces, substeps.py)
        r0 = quat_to_matrix(self.q[b]).transpose() @ r
        self.particles.attrs.r0[i] = r0
        L = m * r.cross(self.particles.state.v[i])
        I = m * ((r0.dot(r0) + s2) * ti.Matrix.identity(ti.f32, 3) - r0.outer_product(r0))
        return ti.Vector([L[0], L[1], L[2], I[0, 0], I[0, 1], I[0, 2], I[1, 0], I[1, 1], I[1, 2],
                          I[2, 0], I[2, 1], I[2, 2]])

    @ti.func
    def _add_inertia(self, b, p):
        self.ang[b] += ti.Vector([p[0], p[1], p[2]])
        self._inertia[b] += ti.Matrix([[p[3], p[4], p[5]], [p[6], p[7], p[8]], [p[9], p[10], p[11]]])

    @ti.kernel
    def _rebuild(self, n: ti.i32, force: ti.i32):
        """List the bodies' particles (``sums``: every step, the particles were
        reordered or left); with ``force`` or when a particle left its body this step,
        mass, centre, inertia and momenta of every body from its particles, summed in
        the order of :mod:`icemelt.rigid.sums`; the live bodies."""
        self.sums.list_members(n)
        self.counter[LIVE_BODIES] = 0
        for b in range(self._rebuild_range(self.capacity, force)):
            self.mass[b] = 0.0
            self._mx[b] = ti.Vector([0.0, 0.0, 0.0])
            self.lin[b] = ti.Vector([0.0, 0.0, 0.0])
            self.ang[b] = ti.Vector([0.0, 0.0, 0.0])
            self._inertia[b] = ti.Matrix.zero(ti.f32, 3, 3)
        runs = self._rebuild_range(self.sums.n_runs[None], force)
        self.sums.sum_runs(self._mass_value, runs, 0)
        self.sums.add_runs(self._add_mass, runs)
        for b in range(self._rebuild_range(self.capacity, force)):
            if self.mass[b] > 0.0:
                self.com[b] = self._mx[b] / self.mass[b]
        self.sums.sum_runs(self._inertia_value, runs, 0)
        self.sums.add_runs(self._add_inertia, runs)
        for b in range(self.capacity):
            if self.mass[b] > 0.0:
                self.live[ti.atomic_add(self.counter[LIVE_BODIES], 1)] = b
                if self._rebuilding(force):
                    self.R[b] = quat_to_matrix(self.q[b])
                    self.I0_inv[b] = self._inertia[b].inverse()
                    self.vel[b] = self.lin[b] / self.mass[b]
                    self.w[b] = angular_velocity(self.R[b], self.I0_inv[b], self.ang[b])

    @ti.kernel
    def _inherit_orientation(self, n: ti.i32):
        """A piece that takes a new index starts with its parent body's orientation;
        refrozen ice (the orphan slot) with the lattice's."""
        self.q[ti.static(self.orphan)] = ti.Vector([1.0, 0.0, 0.0, 0.0])
        for i in range(n):
            label = self.pieces.label[i]
            if label >= 0:
                new = self.pieces.new_id[label]
                if new != self.particles.attrs.body[i]:
                    self.q[new] = self.q[self.particles.attrs.body[i]]

    def reset(self, next_id: int = -1, q=None) -> None:
        """Rebuild every body from its particles at the next step (after a checkpoint
        was loaded: masses, centres, inertia and momenta follow from the particles;
        orientations from ``q``, (capacity, 4), when given). New pieces get indices
        from ``next_id`` on (at least one past the highest body index the particles
        carry), so indices stay unique across a resume."""
        if q is not None and np.shape(q) == (self.capacity, 4):
            self.q.from_numpy(np.asarray(q, np.float32))
        carried = int(self.particles.attrs.body.to_numpy().max(initial=-1)) + 1
        self.next_id = max(int(next_id), carried)
        self._built = False

    def update_topology(self, n: int) -> None:
        """Detach melted particles; every ``split_every`` steps (and at the first call)
        split bodies into connected pieces; rebuild the bodies when anything changed.

        Without a detached particle no body can vanish, so as many pieces as live
        bodies means nothing split and the bodies are left as they are. Only the
        split steps read values back to the host."""
        self._detach_join(n)
        force = False
        if not self._built or self.steps % self.params.split_every == 0:
            self._adopt_orphans(n)
            self.pieces.find(n, self.next_id)
            c = self.counter.to_numpy()
            # live bodies as the last step's rebuild pass counted them
            pieces, detached, live = int(c[N_PIECES]), int(c[DETACHED]), int(c[LIVE_BODIES])
            if not self._built or pieces != live or detached:
                if self._built and pieces != live:
                    log.info("rigid: %d bodies became %d", live, pieces)
                self._inherit_orientation(n)
                self.pieces.relabel(n)
                self.next_id = int(c[NEXT_ID])
                force = True
        self._rebuild(n, int(force))
        self._built = True

    # -- one step ---------------------------------------------------------------------------
    @ti.func
    def _mark_near(self, n, stamp):
        """List the solid particles within reach of a body particle; the exposed faces
        of every body particle in its body's frame (faces without a particle of the
        same body beside them); mark and list the body particles with a solid or other
        ice in their neighbour list (radius h, so they stay the only candidates for a
        contact while the body moves within the step). Loops for a kernel's top level."""
        self.n_near[None] = 0
        self.n_touching[None] = 0
        for k in range(self.sums.n_members[None]):
            i = self.sums.members[k]
            b = self.particles.attrs.body[i]
            acc = MarkAcc(stamp=stamp, occupied=0, b=b, r0=self.particles.attrs.r0[i], touch=0)
            self.grid.for_each_neighbor(i, self.particles.state.x, self._mark_task, acc)
            self.ice_exposed[i] = ~acc.occupied & 63
            self.touch[i] = acc.touch
            if acc.touch:
                self.touching[ti.atomic_add(self.n_touching[None], 1)] = i
        for j in range(n):
            if self.stamp[j] == stamp:
                self.near[ti.atomic_add(self.n_near[None], 1)] = j
        for t in range(self.n_near[None]):
            j = self.near[t]
            occupied = 0
            self.grid.scan(j, self.particles.state.x, ti.static(1.25 * self.params.diameter),
                           self._faces_task, occupied)
            self.exposed[j] = ~occupied & 63

    def step(self, n: int, dt: float) -> None:
        """The rigid stage: topology changes, then the sub-steps of every body."""
        self.update_topology(n)
        self.advance(n, dt, self.steps + 1)
        self.steps += 1

    def bodies(self):
        """(mass (kg), centre of mass (m), linear momentum, angular momentum) of the
        bodies that still have particles, numpy arrays."""
        m = self.mass.to_numpy()
        live = m > 0
        return (m[live], self.com.to_numpy()[live], self.lin.to_numpy()[live],
                self.ang.to_numpy()[live])

    def ids(self):
        """Indices of the bodies that still have particles, in the order of :meth:`bodies`
        (a body keeps its index for life; see the module docstring)."""
        return np.flatnonzero(self.mass.to_numpy() > 0)
