"""The motion of rigid ice bodies on sub-steps of the fluid step (the rigid stage of
docs/architecture.md, "The step"; docs/model.md).

Contact springs stiff enough to hold a body need steps of 0.1 sqrt(m_p / k); the fluid
needs far longer ones (the sound-speed limit). So the rigid stage takes
k = ceil(dt / dt_contact) sub-steps of dt / k inside one fluid step: the force and
torque of the fluid and gravity on each body are summed once per fluid step (from the
accelerations of the forces pass) and held fixed, while the contacts with the solids
and between bodies are evaluated again on every sub-step, with the particles placed
rigidly after each. The neighbour lists of the fluid step serve every sub-step: a body
moves less than a fraction of a spacing within one step (the CFL limit includes the
rigid speeds), well inside the list radius.

Between bodies the contact is the face contact of :mod:`icemelt.rigid.contact` in the
frame of one of the two bodies (the one of the higher index): a body's particles stay on
its own lattice, so each is a cube of edge d there, with the faces that have no particle
of its body beside them exposed (found every step from the body-frame offsets). Spheres
would make the same egg crate between two bodies as against a floor: a cube on a cube
sinks into the hollows between the particles below and catches there.

Contacts see the body's effective mass at the contact patch (:mod:`icemelt.rigid.contact`):
every sub-step sums, per body, the contact weights W and the moment arms
sum w (r x n), and the next sub-step turns them into the body's inverse mass per unit
contact weight, ``inv_share``. A body without contacts on the last sub-step meets its
first ones undamped for that one sub-step, each with the point effective mass.

Each pass loops over the particles of bodies only, listed once per fluid step
(``sums.members``, in index order; the placement between sub-steps over ``touching``,
those with a solid or the ice of another body in their neighbour list), or over the
bodies. Every per-body sum runs in the fixed order of :mod:`icemelt.rigid.sums`, so a
rigid scene gives the same numbers on any number of threads; a step launches one
kernel per sub-step and one before them.
"""
import taichi as ti

from icemelt.core.guard import BAD_RIGID, ESCAPED_RIGID, V2_RIGID
from icemelt.rigid.contact import (contact_force, face_contact_force, face_normal, face_weight,
                                   patch_inverse_mass, point_inverse_mass)
from icemelt.rigid.integrate import advance_orientation, angular_velocity, quat_to_matrix
from icemelt.rigid.pieces import LIVE_BODIES
from icemelt.core.state import KIND_ICE, KIND_SOLID
import numpy as np

ContactAcc = ti.types.struct(f=ti.math.vec3, v=ti.math.vec3, u=ti.math.vec3, r=ti.math.vec3,
                             arm=ti.math.vec3, w=ti.f32, inv=ti.f32, b=ti.i32, dt=ti.f32)


@ti.data_oriented
class BodyMotion:
    """Sub-stepped motion of the bodies of :class:`~icemelt.rigid.bodies.RigidBodies`
    (which it is mixed into: it uses that class's body and particle fields).

    Fields (per body, capacity entries): F_ext, tau_ext (N, N m) fluid and gravity of the
    fluid step; F, tau contact force and torque of the sub-step; impulse (N s) contact
    impulse of the last fluid step; Iw_inv world inverse inertia; W, arm the contact
    weights and moment arms summed over the sub-step; inv_share (1/kg) see the module
    docstring. ``live`` the indices of the bodies with particles (counter[LIVE_BODIES] of
    them, listed by the rebuild pass every step). ``touching``, ``n_touching`` the
    contact candidates (``touch`` marks them); the particles of bodies are
    ``sums.members``.
    """

    def _alloc_motion(self, cap: int, n: int):
        self.F_ext = ti.Vector.field(3, ti.f32, cap)
        self.tau_ext = ti.Vector.field(3, ti.f32, cap)
        self.impulse = ti.Vector.field(3, ti.f32, cap)
        self.Iw_inv = ti.Matrix.field(3, 3, ti.f32, cap)
        self.W = ti.field(ti.f32, cap)
        self.arm = ti.Vector.field(3, ti.f32, cap)
        self.inv_share = ti.field(ti.f32, cap)
        self.live = ti.field(ti.i32, cap)   # indices of the bodies with particles
        self.touching = ti.field(ti.i32, n)   # contact candidates (bodies._mark_near)
        self.n_touching = ti.field(ti.i32, ())
        self.last_dt = 0.0

    def _make_contact_task(self):
        particles = self.particles
        d = self.params.diameter
        k = self.params.stiffness
        zeta = self.params.zeta
        reach2 = 3.0 * d * d  # a face contact needs |r| < sqrt(3) d (gap and two tents < d)

        @ti.func
        def share(b, inv, r, n):
            """Inverse effective mass of body b at a contact (1/kg) and whether the
            patch value (damped contact) was available."""
            damped = 1
            out = inv
            if inv <= 0.0:
                out = point_inverse_mass(self.mass[b], self.Iw_inv[b], r, n)
                damped = 0
            return out, damped

        @ti.func
        def contact_task(i, j, r_vec, r2, acc: ti.template()):
            kind_j = particles.attrs.kind[j]
            b_j = particles.attrs.body[j]
            if kind_j == KIND_SOLID:
                if r2 < reach2:
                    n_j = face_normal(r_vec, self.exposed[j])
                    w = face_weight(r_vec, n_j, d)
                    if w > 0.0:
                        inv, damped = share(acc.b, acc.inv, acc.r, n_j)
                        f = face_contact_force(r_vec, n_j, acc.v, acc.u, 1.0 / inv, acc.dt, d, k,
                                               zeta * damped, ti.static(self.params.mu_solid))
                        acc.f += f   # the patch counts every overlapping contact, so
                        acc.w += w   # a clipped one (f_n = 0) keeps its dashpot damped
                        acc.arm += w * acc.r.cross(n_j)
            elif r2 < reach2 and kind_j == KIND_ICE and b_j >= 0 and b_j != acc.b:
                # another body: the faces of the particle of the higher body index, in
                # that body's frame; both particles of the pair evaluate the same
                # expression, so the forces are equal and opposite
                v_j = particles.state.v[j]
                u_j = v_j + acc.dt * self.F_ext[b_j] / self.mass[b_j]
                r_j = particles.state.x[j] - self.com[b_j]
                sign = 1.0
                R = self.R[b_j]
                mask = self.ice_exposed[j]
                if acc.b > b_j:
                    sign = -1.0
                    R = self.R[acc.b]
                    mask = self.ice_exposed[i]
                Rt = R.transpose()
                r_loc = Rt @ (sign * r_vec)
                n_loc = face_normal(r_loc, mask)
                w = face_weight(r_loc, n_loc, d)
                if w > 0.0:
                    n = sign * (R @ n_loc)     # unit normal of the force on i
                    inv, damped = share(acc.b, acc.inv, acc.r, n)
                    inv_j, damped_j = share(b_j, self.inv_share[b_j], r_j, -n)
                    f_loc = face_contact_force(r_loc, n_loc, Rt @ (sign * (acc.v - v_j)),
                                               Rt @ (sign * (acc.u - u_j)), 1.0 / (inv + inv_j),
                                               acc.dt, d, k, zeta * damped * damped_j,
                                               ti.static(self.params.mu_ice))
                    acc.f += sign * (R @ f_loc)
                    acc.w += w
                    acc.arm += w * acc.r.cross(n)
            elif r2 > 0.0 and r2 < d * d and kind_j == KIND_ICE and b_j < 0:
                # ice outside bodies (refrozen, not yet a body) is still: sphere contact
                r = ti.sqrt(r2)
                n = r_vec / r
                inv, damped = share(acc.b, acc.inv, acc.r, n)
                acc.f += contact_force(r_vec, r, acc.v, acc.u, 1.0 / inv, acc.dt, d, k,
                                       zeta * damped, ti.static(self.params.mu_ice))
                acc.w += 1.0
                acc.arm += acc.r.cross(n)

        self._contact_task = contact_task

    @ti.func
    def _fluid_value(self, i, b, unused):
        f = self.particles.attrs.m[i] * self.particles.a[i]
        t = (self.particles.state.x[i] - self.com[b]).cross(f)
        return ti.Vector([f[0], f[1], f[2], t[0], t[1], t[2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])

    @ti.func
    def _add_fluid(self, b, p):
        self.F_ext[b] += ti.Vector([p[0], p[1], p[2]])
        self.tau_ext[b] += ti.Vector([p[3], p[4], p[5]])

    @ti.kernel
    def _prepare(self, n: ti.i32, stamp: ti.i32):
        """Clear the step's sums; the world inverse inertia of every body; the contact
        candidates and exposed faces (``_mark_near``); the force and torque of fluid and
        gravity per body (m a of its particles, from the forces pass)."""
        self.guard.reset(V2_RIGID)
        self.guard.reset(BAD_RIGID)
        self.guard.reset(ESCAPED_RIGID)
        for t in range(self.counter[LIVE_BODIES]):
            b = self.live[t]
            self.F_ext[b] = ti.Vector([0.0, 0.0, 0.0])
            self.tau_ext[b] = ti.Vector([0.0, 0.0, 0.0])
            self.F[b] = ti.Vector([0.0, 0.0, 0.0])
            self.tau[b] = ti.Vector([0.0, 0.0, 0.0])
            self.impulse[b] = ti.Vector([0.0, 0.0, 0.0])
            self.Iw_inv[b] = self.R[b] @ self.I0_inv[b] @ self.R[b].transpose()
        self._mark_near(n, stamp)
        runs = self.sums.n_runs[None]
        self.sums.sum_runs(self._fluid_value, runs, 0)
        self.sums.add_runs(self._add_fluid, runs)

    @ti.func
    def _contact_value(self, i, b, dt):
        """Contact force f on candidate i, its torque, weight and moment arm (zero for a
        particle that is not a candidate or meets no contact)."""
        out = ti.Vector.zero(ti.f32, 12)
        if self.touch[i]:
            v = self.particles.state.v[i]
            acc = ContactAcc(f=ti.Vector([0.0, 0.0, 0.0]), v=v,
                             u=v + dt * self.F_ext[b] / self.mass[b],
                             r=self.particles.state.x[i] - self.com[b], arm=ti.Vector([0.0, 0.0, 0.0]),
                             w=0.0, inv=self.inv_share[b], b=b, dt=dt)
            self.grid.for_each_neighbor(i, self.particles.state.x, self._contact_task, acc)
            if acc.w > 0.0:
                t = acc.r.cross(acc.f)
                out = ti.Vector([acc.f[0], acc.f[1], acc.f[2], t[0], t[1], t[2], acc.w,
                                 acc.arm[0], acc.arm[1], acc.arm[2], 0.0, 0.0])
        return out

    @ti.func
    def _add_contact(self, b, p):
        self.F[b] += ti.Vector([p[0], p[1], p[2]])
        self.tau[b] += ti.Vector([p[3], p[4], p[5]])
        self.W[b] += p[6]
        self.arm[b] += ti.Vector([p[7], p[8], p[9]])

    @ti.kernel
    def _substep(self, dt: ti.f32, last: ti.i32):
        """One sub-step: the contact force and torque per body, contact weights and
        moment arms (in the order of :mod:`icemelt.rigid.sums`); symplectic Euler of P
        and L with the held fluid force and the sub-step's contact force
        (:mod:`icemelt.rigid.integrate`) and the next sub-step's inv_share; then the
        rigid placement x_i = c + R r0_i, v_i = v + w x (x_i - c), on the last sub-step
        with the NaN/inf and escape checks and max |v|^2 for the step guard. Before the
        last sub-step only the contact candidates are placed: no other particle is read
        until then."""
        runs = self.sums.n_runs[None]
        self.sums.sum_runs(self._contact_value, runs, dt)
        self.sums.add_runs(self._add_contact, runs)
        for t in range(self.counter[LIVE_BODIES]):
            b = self.live[t]
            if self.mass[b] > 0.0:
                self.lin[b] += dt * (self.F_ext[b] + self.F[b])
                self.ang[b] += dt * (self.tau_ext[b] + self.tau[b])
                self.impulse[b] += dt * self.F[b]
                v = self.lin[b] / self.mass[b]
                self.com[b] += dt * v
                w = angular_velocity(self.R[b], self.I0_inv[b], self.ang[b])
                q = advance_orientation(self.q[b], w, dt)
                R = quat_to_matrix(q)
                self.q[b] = q
                self.R[b] = R
                self.vel[b] = v
                self.w[b] = angular_velocity(R, self.I0_inv[b], self.ang[b])
                self.Iw_inv[b] = R @ self.I0_inv[b] @ R.transpose()
                self.inv_share[b] = patch_inverse_mass(self.mass[b], self.Iw_inv[b], self.W[b],
                                                       self.arm[b])
            self.F[b] = ti.Vector([0.0, 0.0, 0.0])
            self.tau[b] = ti.Vector([0.0, 0.0, 0.0])
            self.W[b] = 0.0
            self.arm[b] = ti.Vector([0.0, 0.0, 0.0])
        lo = ti.Vector(ti.static(self._escape_lo))
        hi = ti.Vector(ti.static(self._escape_hi))
        count = self.n_touching[None]
        if last:
            count = self.sums.n_members[None]
        for t in range(count):
            i = self.touching[t]
            if last:
                i = self.sums.members[t]
            b = self.particles.attrs.body[i]
            c = self.com[b]
            x = c + self.R[b] @ self.particles.attrs.r0[i]
            v = self.vel[b] + self.w[b].cross(x - c)
            self.particles.state.x[i] = x
            self.particles.state.v[i] = v
            if last:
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
                self.guard.max_bits(V2_RIGID, v.dot(v))

    def advance(self, n: int, dt: float, stamp: int) -> None:
        """Contact candidates, exposed faces and the fluid force per body; then
        ``params.substeps(dt)`` sub-steps of contacts, body integration and rigid
        placement, a kernel each."""
        self._prepare(n, stamp)
        k = self.params.substeps(dt)
        h = dt / k
        for s in range(k):
            self._substep(h, int(s == k - 1))
        self.last_dt = dt

    def contact_forces(self):
        """Mean contact force on each live body over the last fluid step (N), numpy (B, 3),
        in the order of ``bodies()``."""

        J = self.impulse.to_numpy()[self.mass.to_numpy() > 0]
        return J / self.last_dt if self.last_dt > 0 else np.zeros_like(J)
