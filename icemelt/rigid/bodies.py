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

import taichi as ti

from icemelt.guard import BAD_RIGID, ESCAPED_RIGID, V2_RIGID
from icemelt.rigid.contact import (RigidParams, contact_force, face_bit, face_contact_force,
                                   face_normal)
from icemelt.rigid.integrate import advance_orientation, angular_velocity, quat_to_matrix
from icemelt.rigid.pieces import DETACHED, LIVE_BODIES, N_PIECES, NEXT_ID, Pieces
from icemelt.state import KIND_ICE, KIND_SOLID

log = logging.getLogger(__name__)

ContactAcc = ti.types.struct(f=ti.math.vec3, v=ti.math.vec3, m=ti.f32, b=ti.i32, dt=ti.f32)


@ti.data_oriented
class RigidBodies:
    """Rigid ice bodies over :class:`~icemelt.state.Particles`; uses the neighbour
    lists of the step (ice particles must gather them: ``SPHParams.gather_static``).
    Writes max |v|^2, NaN/inf and escaped particles into the step guard."""

    def __init__(self, particles, grid, params: RigidParams, n_ice: int, guard):
        self.P = particles
        self.grid = grid
        self.prm = params
        self.guard = guard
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
        self.pieces = Pieces(particles, grid, params.diameter, cap)
        self.counter = self.pieces.counter
        # solid particles near ice this step and their exposed faces (contact.py)
        self.stamp = ti.field(ti.i32, n)     # step + 1 when listed this step
        self.near = ti.field(ti.i32, n)      # listed solid particles
        self.n_near = ti.field(ti.i32, ())
        self.exposed = ti.field(ti.i32, n)  # 6-bit mask, valid for listed particles
        # an ice particle more than a spacing beyond a wall's inner face has escaped
        self._escape_lo = tuple(float(c) - params.diameter for c in params.box_lo)
        self._escape_hi = tuple(float(c) + params.diameter for c in params.box_hi)
        self.steps = 0
        self._built = False
        self._make_tasks()

    def _make_tasks(self):
        P = self.P
        d = self.prm.diameter
        k = self.prm.stiffness
        zeta = self.prm.zeta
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

        self._contact_task = contact_task
        self._mark_task = mark_task
        self._faces_task = faces_task

    # -- bodies from particles: each kernel one pass; a pass with nothing to do (no
    # -- particle melted, no split) returns at once, decided on the device ---------------
    @ti.kernel
    def _detach(self, n: ti.i32):
        """Particles that are no longer ice leave their body (they keep x and v)."""
        self.counter[DETACHED] = 0
        for i in range(n):
            if self.P.model.body[i] >= 0 and self.P.model.kind[i] != KIND_ICE:
                self.P.model.body[i] = -1
                self.counter[DETACHED] += 1

    @ti.func
    def _rebuilding(self, force):
        return force != 0 or self.counter[DETACHED] > 0

    @ti.kernel
    def _clear_sums(self, force: ti.i32):
        self.counter[LIVE_BODIES] = 0
        for b in range(self.capacity):
            if self._rebuilding(force):
                self.mass[b] = 0.0
                self._mx[b] = ti.Vector([0.0, 0.0, 0.0])
                self.lin[b] = ti.Vector([0.0, 0.0, 0.0])
                self.ang[b] = ti.Vector([0.0, 0.0, 0.0])
                self._inertia[b] = ti.Matrix.zero(ti.f32, 3, 3)

    @ti.kernel
    def _sum_mass(self, n: ti.i32, force: ti.i32):
        for i in range(n):
            b = self.P.model.body[i]
            if b >= 0 and self._rebuilding(force):
                m = self.P.model.m[i]
                self.mass[b] += m
                self._mx[b] += m * self.P.state.x[i]
                self.lin[b] += m * self.P.state.v[i]

    @ti.kernel
    def _centres(self, force: ti.i32):
        for b in range(self.capacity):
            if self.mass[b] > 0.0 and self._rebuilding(force):
                self.com[b] = self._mx[b] / self.mass[b]

    @ti.kernel
    def _sum_inertia(self, n: ti.i32, force: ti.i32):
        s2 = ti.static(1e-3 * self.prm.diameter ** 2)
        eye = ti.Matrix.identity(ti.f32, 3)
        for i in range(n):
            b = self.P.model.body[i]
            if b >= 0 and self._rebuilding(force):
                m = self.P.model.m[i]
                r = self.P.state.x[i] - self.com[b]
                self.P.model.r0[i] = r
                self.ang[b] += m * r.cross(self.P.state.v[i])
                self._inertia[b] += m * ((r.dot(r) + s2) * eye - r.outer_product(r))

    @ti.kernel
    def _finish_bodies(self, force: ti.i32):
        eye = ti.Matrix.identity(ti.f32, 3)
        for b in range(self.capacity):
            if self.mass[b] > 0.0:
                ti.atomic_add(self.counter[LIVE_BODIES], 1)
                if self._rebuilding(force):
                    self.q[b] = ti.Vector([1.0, 0.0, 0.0, 0.0])
                    self.R[b] = eye
                    self.I0_inv[b] = self._inertia[b].inverse()
                    self.vel[b] = self.lin[b] / self.mass[b]
                    self.w[b] = self.I0_inv[b] @ self.ang[b]

    def _rebuild(self, n: int, force: bool) -> None:
        """Mass, centre, inertia and momenta of every body from its particles, when
        ``force`` or when a particle left its body this step."""
        f = int(bool(force))
        self._clear_sums(f)
        self._sum_mass(n, f)
        self._centres(f)
        self._sum_inertia(n, f)
        self._finish_bodies(f)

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
        bodies means nothing split and the bodies are left as they are. Only the
        split steps read values back to the host."""
        self._detach(n)
        force = False
        if not self._built or self.steps % self.prm.split_every == 0:
            self.pieces.find(n, self.next_id)
            c = self.counter.to_numpy()
            # live bodies as the last step's rebuild pass counted them
            pieces, detached, live = int(c[N_PIECES]), int(c[DETACHED]), int(c[LIVE_BODIES])
            if not self._built or pieces != live or detached:
                if self._built and pieces != live:
                    log.info("rigid: %d bodies became %d", live, pieces)
                self.pieces.relabel(n)
                self.next_id = int(c[NEXT_ID])
                force = True
        self._rebuild(n, force)
        self._built = True

    @property
    def n_bodies(self) -> int:
        """Bodies that have particles (reads the count of the last step back)."""
        return int(self.counter[LIVE_BODIES])

    # -- one step ---------------------------------------------------------------------------
    @ti.kernel
    def _mark_near(self, n: ti.i32, stamp: ti.i32):
        """List the solid particles within reach of a body particle."""
        self.n_near[None] = 0
        for i in range(n):
            if self.P.model.body[i] >= 0:
                self.grid.for_each_neighbor(i, self.P.state.x, self._mark_task, stamp)

    @ti.kernel
    def _exposed_faces(self):
        """6-bit mask of the faces of every listed solid particle with no solid beside it."""
        for t in range(self.n_near[None]):
            j = self.near[t]
            occupied = 0
            self.grid.scan(j, self.P.state.x, ti.static(1.25 * self.prm.diameter),
                           self._faces_task, occupied)
            self.exposed[j] = ~occupied & 63

    @ti.kernel
    def _clear_forces(self):
        for b in range(self.capacity):
            self.F[b] = ti.Vector([0.0, 0.0, 0.0])
            self.tau[b] = ti.Vector([0.0, 0.0, 0.0])

    @ti.kernel
    def _sum_forces(self, n: ti.i32, dt: ti.f32):
        """Force and torque per body: m a of its particles (fluid + gravity) plus contacts."""
        for i in range(n):
            b = self.P.model.body[i]
            if b >= 0:
                m = self.P.model.m[i]
                acc = ContactAcc(f=ti.Vector([0.0, 0.0, 0.0]), v=self.P.state.v[i], m=m, b=b, dt=dt)
                self.grid.for_each_neighbor(i, self.P.state.x, self._contact_task, acc)
                f = m * self.P.a[i] + acc.f
                self.F[b] += f
                self.tau[b] += (self.P.state.x[i] - self.com[b]).cross(f)

    @ti.kernel
    def _integrate_bodies(self, dt: ti.f32):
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

    @ti.kernel
    def _place_particles(self, n: ti.i32):
        """x_i = c + R r0_i, v_i = v + w x (x_i - c); NaN/inf and escape checks."""
        self.guard.stats[V2_RIGID] = 0
        self.guard.stats[BAD_RIGID] = 0
        self.guard.stats[ESCAPED_RIGID] = 0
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
                    self.guard.count(BAD_RIGID)
                elif out:
                    self.guard.count(ESCAPED_RIGID)
                self.P.state.x[i] = x
                self.P.state.v[i] = v
                self.guard.max_bits(V2_RIGID, v.dot(v))

    def advance(self, n: int, dt: float, stamp: int) -> None:
        """Exposed faces of the solid particles near ice; sum force and torque per body,
        integrate the bodies, place their particles rigidly."""
        self._mark_near(n, stamp)
        self._exposed_faces()
        self._clear_forces()
        self._sum_forces(n, dt)
        self._integrate_bodies(dt)
        self._place_particles(n)

    def step(self, n: int, dt: float) -> None:
        """The rigid stage: topology changes, then one step of every body."""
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
        import numpy as np

        return np.flatnonzero(self.mass.to_numpy() > 0)
