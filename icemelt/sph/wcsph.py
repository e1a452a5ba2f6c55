"""The SPH passes: density + pressure, then forces (Domaradzki et al. 2014, eq. 2-4).

Density uses the number-density form of Solenthaler & Pajarola 2008:
delta_i = sum_j W_ij over neighbours of every kind, rho_i = m_i delta_i,
V_i = 1 / delta_i. For one fluid this is the usual sum_j m_j W_ij; across fluids of
very different rest density (water/air) it keeps each particle's density near its
own rest density at interfaces, where a mass sum would mix them.

Boundaries (domain walls, solid objects and ice) are
particles on the same lattice (Akinci et al. 2012): they count in delta, carry a
pressure extrapolated from the fluid around them with the hydrostatic correction of
Adami, Hu & Adams 2012, and act with no-slip viscosity at zero velocity (rigid ice,
``rigid``: at its rigid-body velocity, and the same pair forces act back on it). (Mirroring
the fluid particle's own pressure onto the wall, p_b = p_i, is not a field and so not
conservative: a hydrostatic tank gained kinetic energy; one-sided p_i alone is stable
but doubles the pressure of the first layer.) The kernels are normalised on the particle lattice (factor kappa), so a
block of particles on the lattice has exactly its rest density.

The terms of the force pass live in their own files (:mod:`icemelt.core.terms`):
the pressure pair force (:mod:`icemelt.sph.pressure`, eq. 2), viscosity
(:mod:`icemelt.sph.viscosity`, eq. 3), the reference air's weight of the pressure
split and eq. (6) (:mod:`icemelt.sph.air`, which also explains the split and heavy
air). This module holds the passes: density and pressure, the boundary pressure, the
force walk and integration.

The force walk also carries the heat pass (``conduct``: every scene whose fluid moves),
so each neighbour list is read once per step for both (docs/architecture.md, "The
step"). Every pair task is written without branches on the neighbour (selects on its
kind, the kernel gradient's branch-free form), so the compiler vectorises the walk;
the heat terms' conductivities that depend on the step are published per particle
before it (``Term.publish``). Integration is :mod:`icemelt.sph.integrate`.
"""
from dataclasses import dataclass
from typing import Tuple

import taichi as ti

from icemelt.core.guard import A2_FLUID
from icemelt.core.state import KIND_AIR, KIND_ICE
from icemelt.core.terms import Term, TermContext, accumulator
from icemelt.sph.air import Buoyancy, ReferenceWeight, air_rest_density, buoyancy_acceleration, reference_lift
from icemelt.sph.integrate import Integration
from icemelt.sph.kernels import cubic, cubic_grad_masked, cubic_masked
from icemelt.sph.pressure import Pressure, linear_eos
from icemelt.sph.viscosity import Viscosity

WallAcc = ti.types.struct(w=ti.f32, pw=ti.f32, rw=ti.math.vec3, bw=ti.f32)

#: The force pass's terms, in the order they add (:mod:`icemelt.core.terms`): pair terms
#: (pair / ice_pair) and per-particle accelerations (finish). One line adds a term.
FORCE_TERMS = (Pressure, Viscosity, ReferenceWeight, Buoyancy)

#: The force pass's own per-particle fields: i's force sum, velocity, pressure, volume,
#: viscosity, heavy-air scale and kind; what its terms read of j (kind, volume, gradient).
FORCE_FIELDS = {"f": ti.math.vec3, "v": ti.math.vec3, "p": ti.f32, "vol": ti.f32, "mu": ti.f32,
                "s_air": ti.f32, "kind": ti.i32, "kind_j": ti.i32, "vol_j": ti.f32,
                "grad": ti.math.vec3}


@dataclass(frozen=True)
class SPHParams:
    """Constants of the SPH passes (SI units)."""

    spacing: float                 # particle spacing s (m)
    h: float                       # kernel support radius (m)
    kappa: float                   # lattice normalisation of W (-)
    sound_speed: float             # c0 (m/s)
    gravity: Tuple[float, float, float]               # (m/s^2)
    clamp_negative_pressure: bool
    box_lo: Tuple[float, float, float]   # inner faces of the walls (m)
    box_hi: Tuple[float, float, float]
    air_theta: float = 0.0               # eq. (5) (1/degC)
    buoyancy_sigma: float = 0.0          # eq. (6) (m/s^2 degC)
    buoyancy_t_max: float = 200.0        # eq. (6) (degC)
    gather_static: bool = False          # lists for ice/solid objects too (heat, rigid need them)
    rigid: bool = False                  # ice moves as rigid bodies (icemelt.rigid)
    air_force_scale: float = 1.0         # 1 / air.mass_scale: air's pair force on water, ice
    air_reference_density: float = 0.0   # rho_ref of air's pressure split (kg/m^3, mass_scale
                                         # included; 0: air's pressure is absolute)
    air_reference_temperature: float = 0.0   # T_ref of the split, the fill temperature (degC)
    listless_objects: bool = True        # solid objects without neighbour lists (the
                                         # fluid anywhere may lend its lists to them)

    @property
    def stiffness(self) -> float:
        """k of p = k (rho - rho0) (Pa m^3/kg) = c0^2."""
        return self.sound_speed ** 2

    @property
    def up(self) -> Tuple[float, float, float]:
        """Unit vector against gravity; zero without gravity (eq. 6 then acts nowhere)."""
        norm = sum(c * c for c in self.gravity) ** 0.5
        return tuple(-c / norm for c in self.gravity) if norm > 0 else (0.0, 0.0, 0.0)

    @property
    def lattice_volume(self) -> float:
        """Volume of a boundary particle, 1/delta on a full lattice (m^3)."""
        return self.spacing ** 3


@ti.data_oriented
class WCSPH(Integration):
    """Weakly compressible SPH over a :class:`~icemelt.core.state.Particles` set.

    Rest densities and viscosities come from the materials table
    (:class:`icemelt.sim.materials.MaterialFields`). The force and integration passes write
    max |a|^2, max |v|^2 and the count of NaN/inf particles into the step guard
    (:class:`icemelt.core.guard.StepGuard`), which the solver reads once per step.
    ``heat`` (optional): ``heat.prepare(i)`` in the density pass; with ``conduct`` the
    force walk walks its terms too (module docstring); ``heat_alone`` / ``force_alone``:
    a particle can conduct without feeling a force / feel a force without conducting,
    so the kernel holds a walk of the heat terms alone / of the force terms alone (each
    is compiled only where the scene can need it)."""

    def __init__(self, particles, grid, params: SPHParams, materials, guard, heat=None,
                 conduct: bool = False, heat_alone: bool = True, force_alone: bool = True):
        self.particles = particles
        self.heat = heat
        self._has_heat = heat is not None
        self.conducts = bool(conduct) and heat is not None   # the force kernel conducts too
        self._heat_alone = bool(heat_alone)
        self._force_alone = bool(force_alone) or not self.conducts
        # the air's own walk, without the heat terms that act between other kinds only
        self._air_walk = self.conducts and heat.air_differs
        self.grid = grid
        self.params = params
        self.mat = materials
        self.guard = guard
        self.active = ti.field(ti.i32, particles.n)
        # the reference air's hydrostatic pressure p_h = rho_ref |g| (top - x . up), zero
        # at the highest point of the domain (module docstring)
        gnorm = sum(c * c for c in params.gravity) ** 0.5
        corners = [(a, b, c) for a in (params.box_lo[0], params.box_hi[0])
                   for b in (params.box_lo[1], params.box_hi[1])
                   for c in (params.box_lo[2], params.box_hi[2])]
        self._top = max(sum(x * u for x, u in zip(cn, params.up)) for cn in corners)
        # eq. (6)'s lift on the reference air (m/s^2), part of its body force
        self._reference_lift = reference_lift(params)
        # d p_h / d depth = rho_ref |g + b_ref up| (Pa/m); 0 where the lift outweighs g
        self._p_ref_gradient = float(params.air_reference_density) * max(gnorm - self._reference_lift, 0.0)
        # with candidate lists (a neighbour skin) the fluid lends its lists to the
        # particles without one, the domain walls, whose pressure pass then filters them
        # (:meth:`lends_list`); without, the density pass marks the walls it meets and
        # the pressure pass walks the cells around them
        self._lent_lists = grid.max_candidates > 0
        ctx = TermContext(scene=None, h=params.h, stage_params=params)
        self.force_terms = [cls(self, p) for cls in FORCE_TERMS
                            if (p := cls.params_of(None, ctx)) is not None]
        for term in self.force_terms:
            setattr(self, term.name, term)
        # the terms with a per-particle acceleration (finish)
        self._accel_terms = [t for t in self.force_terms if type(t).finish is not Term.finish]
        fields, terms = dict(FORCE_FIELDS), list(self.force_terms)
        if self.conducts:
            for key, dtype in heat.pass_fields.items():   # vol, kind: the same in both
                if fields.setdefault(key, dtype) != dtype:
                    raise ValueError(f"the force and heat passes declare {key!r} differently")
            terms += heat.terms
        self.ForceAcc = accumulator(fields, terms)
        self._make_tasks()

    def _make_tasks(self):
        h = self.params.h
        particles = self.particles

        @ti.func
        def density_task(i, j, r_vec, r2, acc: ti.template()):
            # called for candidates beyond h too (grid.gather_masked): no branch on r
            acc += cubic_masked(r2, h)
            if ti.static(not self._lent_lists):   # else boundary_pressure reads lent lists
                if not self._moves(particles.attrs.kind[j]):   # rare in the bulk: well predicted
                    if r2 < h * h:
                        self.active[j] = 1  # this boundary particle needs a pressure this step

        @ti.func
        def wall_pressure_task(i, j, r_vec, r2, acc: ti.template()):
            if self._moves(particles.attrs.kind[j]):
                w = 0.0
                if ti.static(self._lent_lists):
                    w = cubic_masked(r2, h)   # called for candidates beyond h too
                else:
                    w = cubic(r2, h)
                acc.w += w
                acc.pw += particles.p[j] * w
                rho_j = particles.rho[j]
                if particles.attrs.kind[j] == KIND_AIR:   # air's body force is g (1 - rho_ref / rho)
                    rho_j -= ti.static(self.params.air_reference_density)
                acc.rw += (rho_j * w) * r_vec
                if ti.static(self.params.buoyancy_sigma > 0.0):
                    if particles.attrs.kind[j] == KIND_AIR:  # eq. (6) is part of air's body force
                        b = buoyancy_acceleration(particles.state.T[j], self.params.buoyancy_sigma,
                                                  self.params.buoyancy_t_max)
                        b_rho = particles.rho[j] * b - ti.static(
                            self.params.air_reference_density * self._reference_lift)
                        acc.bw += (b_rho * w) * r_vec.dot(ti.Vector(ti.static(self.params.up)))

        self._density_task = density_task
        self._wall_pressure_task = wall_pressure_task
        self._make_force_tasks()

    def _make_force_tasks(self):
        """The force pass's pair tasks: the quantities every pair term reads (kind_j,
        V_j, the kernel gradient with heavy air's scale), then each term's pair; the
        ice half (rigid ice) walks only the moving fluid, with each term's ice_pair."""
        kappa = self.params.kappa
        h = self.params.h
        particles = self.particles
        terms = [t for t in self.force_terms if type(t).pair is not Term.pair]
        ice_terms = [t for t in self.force_terms if hasattr(t, "ice_pair")]

        @ti.func
        def force_task(i, j, r_vec, r2, acc: ti.template()):
            # no branch (the loop vectorises): i itself (r = 0) has a zero gradient
            acc.kind_j = particles.attrs.kind[j]
            acc.vol_j = particles.vol[j]
            grad = kappa * cubic_grad_masked(r_vec, r2, h)
            acc.grad = ti.select(acc.kind_j == KIND_AIR, acc.s_air, 1.0) * grad   # heavy air
            for term in ti.static(terms):
                term.pair(i, j, r_vec, r2, acc)

        @ti.func
        def ice_force_task(i, j, r_vec, r2, acc: ti.template()):
            # the fluid -> ice half of force_task's boundary pair, with the signs of
            # r_vec and grad reversed, so the pair forces cancel (momentum conserved)
            # no branch: the gradient is zero for j = i and for j that does not move
            kind_j = particles.attrs.kind[j]
            acc.kind_j = kind_j
            acc.vol_j = particles.vol[j]
            grad = kappa * cubic_grad_masked(r_vec, r2, h)
            scale = ti.select(kind_j == KIND_AIR, acc.s_air, 1.0)   # heavy air on ice
            acc.grad = ti.select(self._moves(kind_j), scale, 0.0) * grad
            for term in ti.static(ice_terms):
                term.ice_pair(i, j, r_vec, r2, acc)

        @ti.func
        def force_heat_task(i, j, r_vec, r2, acc: ti.template()):
            force_task(i, j, r_vec, r2, acc)
            self.heat.pair_task(i, j, r_vec, r2, acc)

        @ti.func
        def force_heat_air_task(i, j, r_vec, r2, acc: ti.template()):
            force_task(i, j, r_vec, r2, acc)
            self.heat.air_pair_task(i, j, r_vec, r2, acc)

        @ti.func
        def ice_force_heat_task(i, j, r_vec, r2, acc: ti.template()):
            ice_force_task(i, j, r_vec, r2, acc)
            self.heat.pair_task(i, j, r_vec, r2, acc)

        self._force_task = force_task
        self._ice_force_task = ice_force_task
        self._force_heat_task = force_heat_task
        self._force_heat_air_task = force_heat_air_task
        self._ice_force_heat_task = ice_force_heat_task

    @ti.func
    def needs_list(self, i):
        """Whether particle i gathers a neighbour list in :meth:`density_pressure`, now
        or after a phase change (ice and water swap kinds, objects stay objects)."""
        keep = self._moves(self.particles.attrs.kind[i])
        if ti.static(self.params.gather_static):
            keep = keep or self.particles.attrs.obj[i] >= 0
        return keep

    @ti.func
    def lends_list(self, i):
        """Whether particle i's candidates are lent to the list-less particles among them
        (:meth:`icemelt.core.neighbors.NeighborGrid.collect`), so that each boundary particle
        without a list finds the fluid within h + skin for its pressure: the fluid's
        are, where such particles can be among its candidates. The domain walls lie
        beyond the box's inner faces, so without list-less objects only the fluid within
        h + skin of a face lends (a fifth of the developed dam break's; lending from all
        of it took 3.4 ms per collect there)."""
        lends = self._moves(self.particles.attrs.kind[i])
        if ti.static(not self.params.listless_objects):
            x = self.particles.state.x[i]
            reach = ti.static((self.grid.h + self.grid.skin) * (1.0 + 1e-5))
            lo = ti.Vector(ti.static(self.params.box_lo))
            hi = ti.Vector(ti.static(self.params.box_hi))
            gap = ti.min((x - lo).min(), (hi - x).min())
            lends = lends and gap < reach
        return lends

    @ti.kernel
    def density_pressure(self, n: ti.i32):
        """rho, V and p of every particle (one pass over neighbours)."""
        up = ti.Vector(ti.static(self.params.up))
        for i in range(n):
            if ti.static(self._has_heat):
                self.heat.prepare(i)
            kind = self.particles.attrs.kind[i]
            rho0 = self.mat.rho0[kind]
            if self._moves(kind):
                delta = 0.0
                self.grid.gather_masked(i, self.particles.state.x, ti.static(self.params.h),
                                        self._density_task, delta)
                delta *= ti.static(self.params.kappa)
                rho = self.particles.attrs.m[i] * delta
                self.particles.rho[i] = rho
                self.particles.vol[i] = 1.0 / delta
                if kind == KIND_AIR:  # eq. (5) rest density, eq. (4) clipped pressure
                    rho0 = air_rest_density(rho0, self.particles.state.T[i], self.params.air_theta)
                    # the absolute pressure p_h + p' is clipped at zero (module docstring)
                    p_air = linear_eos(rho, rho0, ti.static(self.params.stiffness), False)
                    depth = ti.static(self._top) - self.particles.state.x[i].dot(up)
                    self.particles.p[i] = ti.max(p_air, -ti.static(self._p_ref_gradient) * ti.max(depth, 0.0))
                else:
                    self.particles.p[i] = linear_eos(rho, rho0, ti.static(self.params.stiffness),
                                             ti.static(self.params.clamp_negative_pressure))
            else:
                if ti.static(self.params.gather_static):
                    if self.particles.attrs.obj[i] >= 0:
                        unused = 0.0
                        self.grid.gather_masked(i, self.particles.state.x, ti.static(self.params.h),
                                                self._density_task, unused)
                self.particles.rho[i] = rho0
                self.particles.vol[i] = 1.0 * self.params.lattice_volume
                self.particles.p[i] = 0.0

    @ti.kernel
    def boundary_pressure(self, n: ti.i32):
        """Pressure of boundary particles extrapolated from the fluid (Adami et al. 2012).

        p_b = (sum_f p_f W_bf + sum_f rho_f f_f . (x_b - x_f) W_bf) / sum_f W_bf

        with f_f the body force per mass on the fluid particle: g, plus eq. (6)'s lift
        sigma / (T_max - T_f) against gravity on air (Adami's g - a_w is the fluid's body
        force; with g alone a floor under air with eq. (6) held it up too hard and a
        ceiling too little: the layers next to them rose at ~half the lift).
        """
        g = ti.Vector(ti.static(self.params.gravity))
        for i in range(n):
            todo = False
            if ti.static(self._lent_lists):   # a boundary particle with fluid candidates
                todo = not self._moves(self.particles.attrs.kind[i]) and self.grid.candidate_count(i) > 0
            else:
                todo = self.active[i] != 0
            if todo:
                acc = WallAcc(w=0.0, pw=0.0, rw=ti.Vector([0.0, 0.0, 0.0]), bw=0.0)
                if ti.static(self._lent_lists):
                    self.grid.for_each_candidate(i, self.particles.state.x, self._wall_pressure_task, acc)
                else:
                    self.active[i] = 0
                    self.grid.scan(i, self.particles.state.x, ti.static(self.params.h),
                                   self._wall_pressure_task, acc)
                p = 0.0
                if acc.w > 0.0:
                    p = (acc.pw + g.dot(acc.rw) + acc.bw) / acc.w
                    if ti.static(self.params.clamp_negative_pressure):
                        p = ti.max(p, 0.0)
                self.particles.p[i] = p

    @ti.func
    def _walk(self, i, acc: ti.template(), hot, dt, air, alone: ti.template(), with_heat: ti.template()):
        """i's neighbour walk: with :attr:`conducts` and ``hot`` the task ``with_heat``
        between the heat pass's begin and end, else ``alone`` (compiled only where a
        particle can feel a force without conducting, ``force_alone``)."""
        if ti.static(self.conducts):
            if ti.static(self._force_alone):
                if hot:
                    self.heat.begin(i, acc, dt, air)
                    self.grid.for_each_neighbor(i, self.particles.state.x, with_heat, acc)
                    self.heat.end(i, acc, dt)
                else:
                    self.grid.for_each_neighbor(i, self.particles.state.x, alone, acc)
            else:
                self.heat.begin(i, acc, dt, air)
                self.grid.for_each_neighbor(i, self.particles.state.x, with_heat, acc)
                self.heat.end(i, acc, dt)
        else:
            self.grid.for_each_neighbor(i, self.particles.state.x, alone, acc)

    def forces(self, n: int, dt: float = 0.0, air: float = 1.0) -> None:
        """:meth:`_forces`; the heat pass's step ``dt`` (s) and air-air share ``air``."""
        self._forces(n, dt, air)

    @ti.kernel
    def _forces(self, n: ti.i32, dt: ti.f32, air: ti.f32):
        """Acceleration of every fluid particle: the force terms' pair sums over its mass,
        gravity and the per-particle terms' accelerations. With rigid ice, also of every
        ice particle in a body: the force of the fluid on it over its mass, plus gravity
        (the rigid stage sums m a per body). With :attr:`conducts`, the heat pass too,
        after a loop in which every particle publishes what its neighbours read of it."""
        self.guard.reset(A2_FLUID)
        if ti.static(self.conducts):
            self.heat.reset()
            if ti.static(self.heat.publishes):
                for i in range(n):
                    self.heat.publish(i, dt)
        g = ti.Vector(ti.static(self.params.gravity))
        for i in range(n):
            kind = self.particles.attrs.kind[i]
            a = ti.Vector([0.0, 0.0, 0.0])
            hot = False
            if ti.static(self.conducts):
                hot = self.heat.takes(i)
            walked = False
            if self._moves(kind):
                s_air = 1.0
                if kind != KIND_AIR:
                    s_air = ti.static(self.params.air_force_scale)
                acc = self.ForceAcc(v=self.particles.state.v[i], p=self.particles.p[i], vol=self.particles.vol[i],
                                    mu=self.mat.mu[kind], s_air=s_air, kind=kind)
                if ti.static(self._air_walk):
                    # air: without the heat terms that act between other kinds only
                    if kind == KIND_AIR:
                        self._walk(i, acc, hot, dt, air, self._force_task, self._force_heat_air_task)
                    else:
                        self._walk(i, acc, hot, dt, air, self._force_task, self._force_heat_task)
                else:
                    self._walk(i, acc, hot, dt, air, self._force_task, self._force_heat_task)
                a = acc.f / self.particles.attrs.m[i] + g
                for term in ti.static(self._accel_terms):
                    a += term.finish(i, acc)
                self.guard.max_bits(A2_FLUID, a.dot(a))
                walked = True
            elif ti.static(self.params.rigid):
                if kind == KIND_ICE and self.particles.attrs.body[i] >= 0:
                    acc = self.ForceAcc(v=self.particles.state.v[i], p=self.particles.p[i], vol=self.particles.vol[i],
                                        mu=0.0, s_air=ti.static(self.params.air_force_scale),
                                        kind=kind)
                    self._walk(i, acc, hot, dt, air, self._ice_force_task, self._ice_force_heat_task)
                    a = acc.f / self.particles.attrs.m[i] + g
                    walked = True
            if ti.static(self.conducts):
                if ti.static(self._heat_alone):   # conducts, feels no force
                    if hot and not walked:
                        acc = self.heat.Acc(T=0.0)
                        self.heat.begin(i, acc, dt, air)
                        self.grid.for_each_neighbor(i, self.particles.state.x, self.heat.pair_task, acc)
                        self.heat.end(i, acc, dt)
                if not hot:
                    self.heat.idle(i)
            self.particles.a[i] = a
