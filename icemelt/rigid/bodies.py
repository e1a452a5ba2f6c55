"""Particle-based rigid bodies of ice (Tanaka, Sakai & Koshizuka 2007; DESIGN.md stage 7).

Each ice object, and each connected piece of one, is a rigid body made of its
particles. A body keeps its index for life: the ice objects start as bodies 0, 1, ...
(their object index), and when a body splits its largest piece keeps the index and
the others take new ones (``next_id`` up). Melted particles never rejoin a body, so a
body of k particles yields at most k - 1 new ones, and fields of length ``capacity``
= 2 x the ice particles at the start (plus the object indices) hold every body ever
made. Per body:

  mass   f32 (kg)          sum_i m_i
  com    vec3 (m)          centre of mass c
  q      vec4              orientation (w, x, y, z); identity when the body is (re)built
  lin    vec3 (kg m/s)     linear momentum P
  ang    vec3 (kg m^2/s)   angular momentum L about c
  I0_inv mat3 (1/(kg m^2)) inverse body-frame inertia,
                           I0 = sum_i m_i (|r_i|^2 1 - r_i r_i^T + 1e-3 s^2 1)
                           (point masses, so the particles' own sum_i m_i r_i x v_i
                           is L; the tiny isotropic term keeps one particle or a
                           row of them invertible)
  R, w, vel                rotation, angular velocity (rad/s), velocity (m/s) after the step
  F, tau                   force (N) and torque (N m) of the step

Particles carry ``body`` and the body-frame offset ``r0`` in the model struct (they
travel with the reorder) and are placed rigidly every step:
x_i = c + R r0_i, v_i = v + w x (x_i - c).

(Re)building a body from its particles sums P = sum m_i v_i and
L = sum m_i (x_i - c) x v_i from the particles' rigid velocities, so a particle that
melts away or a split leaves every piece with exactly the momentum it carried.
"""
import logging

import numpy as np
import taichi as ti

from icemelt.rigid.contact import (RigidParams, contact_force, face_bit, face_contact_force,
                                   face_normal)
from icemelt.rigid.integrate import advance_orientation, angular_velocity, quat_to_matrix
from icemelt.state import KIND_ICE, KIND_SOLID

log = logging.getLogger(__name__)

ContactAcc = ti.types.struct(f=ti.math.vec3, v=ti.math.vec3, m=ti.f32, b=ti.i32, dt=ti.f32)
LabelAcc = ti.types.struct(l=ti.i32, b=ti.i32)


@ti.data_oriented
class RigidBodies:
    """Rigid ice bodies over :class:`~icemelt.state.Particles`; uses the neighbour
    lists of the step (ice particles must gather them: ``SPHParams.gather_static``)."""

    def __init__(self, particles, grid, params: RigidParams, n_ice: int):
        self.P = particles
        self.grid = grid
        self.prm = params
        n = particles.n
        first = int(particles.model.body.to_numpy().max(initial=-1)) + 1
        self.capacity = cap = max(1, 2 * int(n_ice) + first)
        self.next_id = first
        self.mass = ti.field(ti.f32, cap)
        self.com = ti.Vector.field(3, ti.f32, cap)
        self.q = ti.Vector.field(4, ti.f32, cap)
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
        self.label = ti.field(ti.i32, n)     # connected-component label (scratch)
        self.new_id = ti.field(ti.i32, n)    # body index of a root label (scratch)
        self.piece = ti.field(ti.i32, n)     # particles of the piece rooted here (scratch)
        self.best = ti.field(ti.i32, cap)    # largest piece of a body (scratch)
        self.winner = ti.field(ti.i32, cap)  # its root; it keeps the body index (scratch)
        self.counter = ti.field(ti.i32, 4)   # [changed, pieces, detached, next id]
        self.stats = ti.field(ti.i32, 3)     # [max |v|^2 as float bits, NaN/inf, escaped]
        # solid particles near ice this step and their exposed faces (contact.py)
        self.stamp = ti.field(ti.i32, n)     # step + 1 when listed this step
        self.near = ti.field(ti.i32, n)      # listed solid particles
        self.n_near = ti.field(ti.i32, ())
        self.exposed = ti.field(ti.i32, n)  # 6-bit mask, valid for listed particles
        # an ice particle more than a spacing beyond a wall's inner face has escaped
        self._escape_lo = tuple(float(c) - params.diameter for c in params.box_lo)
        self._escape_hi = tuple(float(c) + params.diameter for c in params.box_hi)
        self.n_bodies = 0
        self.steps = 0
        self._built = False
        self._make_tasks()

    def _make_tasks(self):
        P = self.P
        d = self.prm.diameter
        k = self.prm.stiffness
        zeta = self.prm.zeta
        link2 = (1.5 * d) ** 2  # face and edge neighbours on the lattice are connected

        reach2 = 3.0 * d * d  # a face contact needs |r| < sqrt(3) d (gap and two tents < d)

        @ti.func
        def mark_task(i, j, r_vec, r2, stamp: ti.template()):
            if r2 < reach2 and P.model.kind[j] == KIND_SOLID:
                if ti.atomic_max(self.stamp[j], stamp) < stamp:
                    self.near[ti.atomic_add(self.n_near[None], 1)] = j

        @ti.func
        def faces_task(i, j, r_vec, r2, acc: ti.template()):
            if r2 > 0.0 and P.model.kind[j] == KIND_SOLID:
                acc |= face_bit(r_vec, d)

        @ti.func
        def contact_task(i, j, r_vec, r2, acc: ti.template()):
            kind_j = P.model.kind[j]
            b_j = P.model.body[j]
            if kind_j == KIND_SOLID:
                if r2 < reach2:
                    n_j = face_normal(r_vec, self.exposed[j])
                    acc.f += face_contact_force(r_vec, n_j, acc.v, acc.m, acc.dt, d, k, zeta,
                                                ti.static(self.prm.mu_solid))
            elif r2 > 0.0 and r2 < d * d and kind_j == KIND_ICE and b_j != acc.b:
                v_j = ti.Vector([0.0, 0.0, 0.0])
                m_eff = acc.m
                if b_j >= 0:   # another body; ice outside bodies (refrozen) is still
                    v_j = P.state.v[j]
                    m_eff = acc.m * P.model.m[j] / (acc.m + P.model.m[j])
                acc.f += contact_force(r_vec, ti.sqrt(r2), acc.v - v_j, m_eff, acc.dt,
                                       d, k, zeta, ti.static(self.prm.mu_ice))

        @ti.func
        def label_task(i, j, r_vec, r2, acc: ti.template()):
            if r2 < link2 and P.model.body[j] == acc.b and P.model.kind[j] == KIND_ICE:
                acc.l = ti.min(acc.l, self.label[j])

        self._contact_task = contact_task
        self._mark_task = mark_task
        self._faces_task = faces_task
        self._label_task = label_task

    # -- bodies from particles -----------------------------------------------------------
    @ti.kernel
    def _detach(self, n: ti.i32):
        """Particles that are no longer ice leave their body (they keep x and v)."""
        self.counter[2] = 0
        for i in range(n):
            if self.P.model.body[i] >= 0 and self.P.model.kind[i] != KIND_ICE:
                self.P.model.body[i] = -1
                self.counter[2] += 1

    @ti.kernel
    def _label_init(self, n: ti.i32):
        for i in range(n):
            self.label[i] = -1
            if self.P.model.body[i] >= 0:
                self.label[i] = i

    @ti.kernel
    def _label_sweep(self, n: ti.i32):
        """One sweep of min-label propagation within bodies (plus a pointer jump)."""
        self.counter[0] = 0
        for i in range(n):
            l0 = self.label[i]
            if l0 >= 0:
                acc = LabelAcc(l=l0, b=self.P.model.body[i])
                self.grid.for_each_neighbor(i, self.P.state.x, self._label_task, acc)
                lj = self.label[acc.l]
                if lj >= 0:
                    acc.l = ti.min(acc.l, lj)
                if acc.l < l0:
                    self.label[i] = acc.l
                    self.counter[0] += 1

    @ti.kernel
    def _assign_ids(self, n: ti.i32, next_id: ti.i32):
        """Body index of every piece (root: label == own index): the largest piece of a
        body (ties: the lowest root) keeps the body's index, the others get next_id,
        next_id + 1, ... in root order. counter[1] = pieces, counter[3] = next free id."""
        for b in range(self.capacity):
            self.best[b] = 0
            self.winner[b] = n
        for i in range(n):
            self.piece[i] = 0
        for i in range(n):
            if self.label[i] >= 0:
                ti.atomic_add(self.piece[self.label[i]], 1)
        for i in range(n):
            if self.label[i] == i:
                ti.atomic_max(self.best[self.P.model.body[i]], self.piece[i])
        for i in range(n):
            if self.label[i] == i and self.piece[i] == self.best[self.P.model.body[i]]:
                ti.atomic_min(self.winner[self.P.model.body[i]], i)
        self.counter[1] = 0
        self.counter[3] = next_id
        ti.loop_config(serialize=True)
        for i in range(n):
            if self.label[i] == i:
                self.counter[1] += 1
                b = self.P.model.body[i]
                if self.winner[b] == i:
                    self.new_id[i] = b
                else:
                    self.new_id[i] = self.counter[3]
                    self.counter[3] += 1

    @ti.kernel
    def _relabel(self, n: ti.i32):
        for i in range(n):
            if self.label[i] >= 0:
                self.P.model.body[i] = self.new_id[self.label[i]]

    @ti.kernel
    def _rebuild(self, n: ti.i32):
        """Mass, centre, inertia and momenta of every body from its particles."""
        s2 = ti.static(1e-3 * self.prm.diameter ** 2)
        eye = ti.Matrix.identity(ti.f32, 3)
        for b in range(self.capacity):
            self.mass[b] = 0.0
            self._mx[b] = ti.Vector([0.0, 0.0, 0.0])
            self.lin[b] = ti.Vector([0.0, 0.0, 0.0])
            self.ang[b] = ti.Vector([0.0, 0.0, 0.0])
            self._inertia[b] = ti.Matrix.zero(ti.f32, 3, 3)
        for i in range(n):
            b = self.P.model.body[i]
            if b >= 0:
                m = self.P.model.m[i]
                self.mass[b] += m
                self._mx[b] += m * self.P.state.x[i]
                self.lin[b] += m * self.P.state.v[i]
        for b in range(self.capacity):
            if self.mass[b] > 0.0:
                self.com[b] = self._mx[b] / self.mass[b]
        for i in range(n):
            b = self.P.model.body[i]
            if b >= 0:
                m = self.P.model.m[i]
                r = self.P.state.x[i] - self.com[b]
                self.P.model.r0[i] = r
                self.ang[b] += m * r.cross(self.P.state.v[i])
                self._inertia[b] += m * ((r.dot(r) + s2) * eye - r.outer_product(r))
        for b in range(self.capacity):
            if self.mass[b] > 0.0:
                self.q[b] = ti.Vector([1.0, 0.0, 0.0, 0.0])
                self.R[b] = eye
                self.I0_inv[b] = self._inertia[b].inverse()
                self.vel[b] = self.lin[b] / self.mass[b]
                self.w[b] = self.I0_inv[b] @ self.ang[b]

    def _components(self, n: int) -> int:
        """Connected pieces of every body (labels); returns their number."""
        self._label_init(n)
        for _ in range(n):
            self._label_sweep(n)
            if int(self.counter[0]) == 0:
                break
        self._assign_ids(n, self.next_id)
        return int(self.counter[1])

    def reset(self, next_id: int = -1) -> None:
        """Rebuild every body from its particles at the next step (after a checkpoint
        was loaded: masses, centres, inertia and momenta follow from the particles).
        New pieces get indices from ``next_id`` on (at least one past the highest body
        index the particles carry), so indices stay unique across a resume."""
        carried = int(self.P.model.body.to_numpy().max(initial=-1)) + 1
        self.next_id = max(int(next_id), carried)
        self._built = False

    def update_topology(self, n: int) -> None:
        """Detach melted particles; every ``split_every`` steps (and at the first call)
        split bodies into connected pieces; rebuild the bodies when anything changed.

        Without a detached particle no body can vanish, so as many pieces as live
        bodies means nothing split and the bodies are left as they are."""
        self._detach(n)
        detached = int(self.counter[2])
        changed = detached > 0
        if not self._built or self.steps % self.prm.split_every == 0:
            pieces = self._components(n)
            if not self._built or pieces != self.n_bodies or detached:
                if self._built and pieces != self.n_bodies:
                    log.info("rigid: %d bodies became %d", self.n_bodies, pieces)
                self._relabel(n)
                self.next_id = int(self.counter[3])
                self.n_bodies = pieces
                changed = True
        if changed:
            self._rebuild(n)
            self.n_bodies = int((self.mass.to_numpy() > 0).sum())
        self._built = True

    # -- one step ---------------------------------------------------------------------------
    @ti.kernel
    def advance(self, n: ti.i32, dt: ti.f32, stamp: ti.i32):
        """Exposed faces of the solid particles near ice; sum force and torque per body
        (m a of the particles: fluid + gravity, plus contacts), integrate the bodies,
        place their particles rigidly."""
        self.n_near[None] = 0
        for i in range(n):
            if self.P.model.body[i] >= 0:
                self.grid.for_each_neighbor(i, self.P.state.x, self._mark_task, stamp)
        for t in range(self.n_near[None]):
            j = self.near[t]
            occupied = 0
            self.grid.scan(j, self.P.state.x, ti.static(1.25 * self.prm.diameter),
                           self._faces_task, occupied)
            self.exposed[j] = ~occupied & 63
        for b in range(self.capacity):
            self.F[b] = ti.Vector([0.0, 0.0, 0.0])
            self.tau[b] = ti.Vector([0.0, 0.0, 0.0])
        for i in range(n):
            b = self.P.model.body[i]
            if b >= 0:
                m = self.P.model.m[i]
                acc = ContactAcc(f=ti.Vector([0.0, 0.0, 0.0]), v=self.P.state.v[i], m=m, b=b, dt=dt)
                self.grid.for_each_neighbor(i, self.P.state.x, self._contact_task, acc)
                f = m * self.P.a[i] + acc.f
                self.F[b] += f
                self.tau[b] += (self.P.state.x[i] - self.com[b]).cross(f)
        for b in range(self.capacity):
            if self.mass[b] > 0.0:
                self.lin[b] += dt * self.F[b]
                self.ang[b] += dt * self.tau[b]
                v = self.lin[b] / self.mass[b]
                self.com[b] += dt * v
                w = angular_velocity(self.R[b], self.I0_inv[b], self.ang[b])
                q = advance_orientation(self.q[b], w, dt)
                R = quat_to_matrix(q)
                self.q[b] = q
                self.R[b] = R
                self.vel[b] = v
                self.w[b] = angular_velocity(R, self.I0_inv[b], self.ang[b])
        self.stats[0] = 0
        self.stats[1] = 0
        self.stats[2] = 0
        lo = ti.Vector(ti.static(self._escape_lo))
        hi = ti.Vector(ti.static(self._escape_hi))
        for i in range(n):
            b = self.P.model.body[i]
            if b >= 0:
                c = self.com[b]
                x = c + self.R[b] @ self.P.model.r0[i]
                v = self.vel[b] + self.w[b].cross(x - c)
                bad = 0
                out = 0
                for d in ti.static(range(3)):
                    if (ti.bit_cast(x[d], ti.i32) & 0x7F800000) == 0x7F800000:
                        bad = 1
                    if x[d] < lo[d] or x[d] > hi[d]:
                        out = 1
                if bad:
                    ti.atomic_add(self.stats[1], 1)
                elif out:
                    ti.atomic_add(self.stats[2], 1)
                self.P.state.x[i] = x
                self.P.state.v[i] = v
                ti.atomic_max(self.stats[0], ti.bit_cast(v.dot(v), ti.i32))

    def step(self, n: int, dt: float) -> None:
        """The rigid stage: topology changes, then one step of every body."""
        self.update_topology(n)
        self.advance(n, dt, self.steps + 1)
        self.steps += 1

    def read_stats(self):
        """(max |v| of rigid particles in m/s, NaN/inf particles, particles more than a
        spacing beyond the domain walls' inner faces) of the last step."""
        raw = self.stats.to_numpy().astype(np.int32)
        return float(np.sqrt(raw[:1].view(np.float32)[0])), int(raw[1]), int(raw[2])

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
