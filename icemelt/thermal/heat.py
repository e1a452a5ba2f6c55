"""The heat stages of a step: conduction (eq. 1) with emitters, then the phase change.

Air against ice, water and solids (``air.interface: penetration``). At the spacings a
scene can afford (1-2 cm) the thermal boundary layer of air on a cold body (a few mm)
is not resolved: the pair conduction sees the air particle's mean temperature one
half-spacing from the surface and underestimates the flux. The model gives each air
particle the age t_c of its contact with other kinds (the time since it last came
within a kernel radius of them) and takes the flux of Higbie's penetration theory
(Higbie 1935; the semi-infinite solid, Carslaw & Jaeger 1959, section 2.4): an element
of air brought against a surface at time 0 gives it q = k dT / sqrt(pi alpha t). Over
a step [t_c, t_c + dt] the mean of that flux equals conduction across an effective
layer delta with

    1 / delta = 2 (sqrt(t_c + dt) - sqrt(t_c)) / (dt sqrt(pi alpha)),

and the air's half of the pair (half a spacing, s / 2) conducts as that layer: the
air's conductivity in the pair is k_air E with E = max(1, (s / 2) / delta). Once
the layer has grown past half a spacing (t_c > s^2 / (4 pi alpha), 1.5 s at 2 cm) E is
1 and the conduction is resolved; air that flows along the surface keeps its age, so
the layer thickens downstream as a boundary layer does, and air that leaves the surface
comes back fresh. E is a property of the air particle, the same from either side of the
pair, so heat is still exchanged pairwise and conserved. E is capped where the step
would be unstable for the air (HEAT_DT_COEFF s^2 / (2 alpha_air dt), never reached at
the steps of a moving flow).

Air against air conducts on a slower clock (multi-rate): its pairs run every
``AIR_HEAT_EVERY`` steps, over the time since they last ran, and at least every
``AIR_LAG_SHARE`` of air's own diffusion limit HEAT_DT_COEFF s^2 / alpha_air (23 ms at
1.3 cm, where the step is 0.3-0.5 ms), and on the last step of every frame. Air's own
diffusion time over a spacing, s^2 / alpha_air, is about 9 s at 1.3 cm: over a few
steps its pairs change by nothing the flow notices, and they make most of the heat
pass's work. A pair's two sides run on the same step with the same time, so the heat
air gives air is still exchanged pairwise and conserved. Every pair with another kind
(the interface, ice, water, solids) runs every step.

Per-kind constants come from the simulation's materials table
(:class:`icemelt.sim.materials.MaterialFields`): conductivity k (W/(m K)), heat capacity
c (J/(kg K)), rest density of the momentum equation (kg/m^3, used for particle
volumes) and the thermal-mass factor (thermal mass / mass: 1, except for air whose
particles are heavier in the momentum equation only).
"""
from dataclasses import dataclass, replace
from typing import Any, Tuple

import taichi as ti

from icemelt.core.phase import PhaseModel
from icemelt.core.state import FLAG_FIXED_T, FLAG_INSULATED, KIND_AIR, KIND_ICE, KIND_WATER
from icemelt.core.terms import TermContext, accumulator, term_params
from icemelt.core.timestep import HEAT_DT_COEFF
from icemelt.sph.air import air_rest_density
from icemelt.thermal.conduction import Conduction
from icemelt.thermal.radiation import Radiation

#: The heat pass's terms, in the order their powers add (:mod:`icemelt.core.terms`):
#: adding a term to the pass is one line here.
HEAT_TERMS = (Conduction, Radiation)

#: The heat pass's own per-particle fields; every term adds its own. ``air``: the time
#: of this step's air-air pairs over dt (0 on the steps that skip them).
HEAT_FIELDS = {"T": ti.f32, "vol": ti.f32, "kind": ti.i32, "dt": ti.f32, "air": ti.f32}

#: Air-air conduction runs every this many steps (module docstring) ...
AIR_HEAT_EVERY = 8
#: ... and at least every this share of air's own diffusion limit.
AIR_LAG_SHARE = 0.01


@dataclass(frozen=True)
class ThermalParams:
    """Constants of the heat stages (SI units, degC)."""

    enabled: bool
    phase: PhaseModel         # latent heat (the model's), melting point, refreezing
    air_theta: float                                      # eq. (5) (1/degC)
    rigid_ice: bool = False   # refrozen water keeps its velocity (it joins a rigid body)
    interface: bool = False   # the penetration model of air against other kinds
    spacing: float = 0.0      # particle spacing s (m), for the interface model
    air_alpha: float = 0.0    # the air's physical diffusivity k / (rho c) (m^2/s)
    air_every: int = 1        # air-air pairs every this many steps (module docstring)
    air_lag: float = 0.0      # and at least every this long (s)
    terms: Tuple[Tuple[str, Any], ...] = ()   # (name, params) of the enabled HEAT_TERMS

    def with_air_clock(self, has_air: bool) -> "ThermalParams":
        """These parameters with the air-air clock of the module docstring (when the
        scene has air that conducts)."""
        if not has_air or self.air_alpha <= 0.0 or self.spacing <= 0.0:
            return self
        lag = AIR_LAG_SHARE * HEAT_DT_COEFF * self.spacing ** 2 / self.air_alpha
        return replace(self, air_every=AIR_HEAT_EVERY, air_lag=lag)

    def with_terms(self, ctx: TermContext) -> "ThermalParams":
        """These parameters with the enabled terms' (:func:`term_params`)."""
        ctx = replace(ctx, stage_params=self)
        return replace(self, terms=term_params(HEAT_TERMS, ctx.scene, ctx))

    def term(self, name: str):
        """The params of the enabled term ``name``, or None."""
        return dict(self.terms).get(name)

    def term_limits(self) -> Tuple[Tuple[str, float], ...]:
        """(name, s) of the time-step limits of the enabled terms other than conduction
        (whose limit is the heat-diffusion one of :mod:`icemelt.core.timestep`); each
        term's params carry it as ``dt_max``."""
        if not self.enabled:
            return ()
        return tuple((name, float(p.dt_max)) for name, p in self.terms if name != "conduction")


@ti.data_oriented
class HeatSolver:
    """Conduction and phase change over :class:`~icemelt.core.state.Particles`; uses the
    neighbour lists gathered by the density pass of the same step. ``terms`` are the
    enabled terms of the pass (HEAT_TERMS), each by name as an attribute too
    (``heat.radiation``)."""

    def __init__(self, particles, grid, h: float, params: ThermalParams, materials, guard):
        self.particles = particles
        self.grid = grid
        self.h = float(h)
        self.params = params
        self.mat = materials
        self.guard = guard   # particles with a NaN/inf enthalpy go into guard.stats
        terms = params.terms or (("conduction", params),)
        by_name = {cls.name: cls for cls in HEAT_TERMS}
        self.terms = [by_name[name](self, p) for name, p in terms]
        for term in self.terms:
            setattr(self, term.name, term)
        self.pass_fields = HEAT_FIELDS
        self._air_time = 0.0   # since the air-air pairs last ran (s)
        self._air_steps = 0
        self.Acc = accumulator(HEAT_FIELDS, self.terms)

        @ti.func
        def pair_task(i, j, r_vec, r2, acc: ti.template()):
            for term in ti.static(self.terms):
                term.pair(i, j, r_vec, r2, acc)

        air_terms = [t for t in self.terms if t.air_pairs]

        @ti.func
        def air_pair_task(i, j, r_vec, r2, acc: ti.template()):
            for term in ti.static(air_terms):
                term.pair(i, j, r_vec, r2, acc)

        self.pair_task = pair_task   # for a walk to call (the force pass passes it)
        # the same for an air particle i: without the terms whose pair cannot act on air
        # (Term.air_pairs); ``air_differs``: some term is left out
        self.air_pair_task = air_pair_task
        self.air_differs = len(air_terms) != len(self.terms)
        # some term publishes per-particle values before the walks (Term.publish)
        self.publishes = any(t.publishes for t in self.terms)

    @ti.func
    def volume(self, i):
        """Rest volume m / rho0 of particle i (m^3); air's follows eq. (5)."""
        kind = self.particles.attrs.kind[i]
        rho0 = self.mat.rho0[kind]
        if kind == KIND_AIR:
            rho0 = air_rest_density(rho0, self.particles.state.T[i], self.params.air_theta)
        return self.particles.attrs.m[i] / rho0

    @ti.func
    def prepare(self, i):
        """Per-particle conduction input k_cond of particle i, for its neighbours (called
        by the density pass, after the reorder and before conduction). The conduction
        volume is the particle's SPH volume 1 / sum_j W_ij of the same pass (the
        lattice volume for boundaries): the volume it occupies, whatever its rest
        density (melt water held on the ice's lattice fills s^3, not m / rho_water)."""
        k = self.mat.k[self.particles.attrs.kind[i]]
        if self.particles.attrs.flags[i] & FLAG_INSULATED:
            k = 0.0
        self.particles.k_cond[i] = k

    def air_share(self, dt: float, last: bool = False) -> float:
        """The air-air pairs' time over ``dt`` for the step about to run (module
        docstring): 0 when they wait, else the time since they last ran over dt (1 with
        a single clock). ``last``: the step ends a frame (or a run), so they run."""
        if self.params.air_every <= 1:
            return 1.0
        self._air_time += dt
        self._air_steps += 1
        if (last or self._air_steps >= self.params.air_every
                or self._air_time + dt > self.params.air_lag):
            share = self._air_time / dt
            self.restart_air_clock()
            return share
        return 0.0

    def restart_air_clock(self) -> None:
        """Nothing of the air-air pairs is pending (a frame's start, a loaded state)."""
        self._air_time = 0.0
        self._air_steps = 0

    # -- the pass, as the functions a neighbour walk calls (here, or in the force pass) --
    @ti.func
    def takes(self, i):
        """Whether particle i conducts: it has a neighbour list (an object's particle)
        and neither a fixed temperature nor insulation (the others are ``idle``)."""
        return (self.particles.attrs.obj[i] >= 0
                and self.particles.attrs.flags[i] & (FLAG_FIXED_T | FLAG_INSULATED) == 0)

    @ti.func
    def publish(self, i, dt):
        """What particle i's neighbours read of it this step, every term's (a loop of its
        own before the walks)."""
        for term in ti.static(self.terms):
            term.publish(i, dt)

    @ti.func
    def reset(self):
        for term in ti.static(self.terms):
            term.reset()

    @ti.func
    def begin(self, i, acc: ti.template(), dt, air):
        """Fill the pass's fields of ``acc`` for particle i (``vol`` and ``kind`` as the
        force pass sets them too; ``air`` from :meth:`air_share`) and start every term."""
        acc.T = self.particles.state.T[i]
        acc.vol = self.particles.vol[i]
        acc.kind = self.particles.attrs.kind[i]
        acc.dt = dt
        acc.air = air
        for term in ti.static(self.terms):
            term.start(i, acc)

    @ti.func
    def end(self, i, acc: ti.template(), dt):
        """h += dt P_i / (thermal mass), P_i the sum of the terms' powers."""
        q = 0.0
        for term in ti.static(self.terms):
            q += term.finish(i, acc)
        m_th = self.particles.attrs.m[i] * self.mat.thermal_mass_factor[acc.kind]
        self.particles.state.enthalpy[i] += dt * q / m_th

    @ti.func
    def idle(self, i):
        for term in ti.static(self.terms):
            term.idle(i)

    @ti.func
    def pair(self, i, j, r_vec, r2, acc: ti.template()):
        """Every term's pair of i with its neighbour j."""
        self.pair_task(i, j, r_vec, r2, acc)

    @ti.kernel
    def conduct(self, n: ti.i32, dt: ti.f32, air: ti.f32):
        """The heat pass on its own (scenes whose fluid does not move, ``sph.frozen``;
        otherwise the force pass walks it, :mod:`icemelt.sph.wcsph`): for every particle
        that :meth:`takes` part, its terms over its neighbours."""
        self.reset()
        if ti.static(self.publishes):
            for i in range(n):
                self.publish(i, dt)
        for i in range(n):
            if self.takes(i):
                acc = self.Acc(T=0.0)
                self.begin(i, acc, dt, air)
                self.grid.for_each_neighbor(i, self.particles.state.x, self.pair_task, acc)
                self.end(i, acc, dt)
            else:
                self.idle(i)

    @ti.kernel
    def change_phase(self, n: ti.i32, dt: ti.f32):
        """New kind (melting / freezing) and temperature from h, every particle; the
        contact age of air (interface model)."""
        for i in range(n):
            if ti.static(self.params.interface):
                if self.particles.attrs.kind[i] == KIND_AIR:
                    self.particles.state.contact_age[i] = (self.particles.state.contact_age[i] + dt) if self.particles.contact[i] else 0.0
            if self.particles.attrs.flags[i] & FLAG_FIXED_T == 0:
                kind = self.particles.attrs.kind[i]
                h = self.particles.state.enthalpy[i]
                if (ti.bit_cast(h, ti.i32) & 0x7F800000) == 0x7F800000:
                    self.guard.count_bad_enthalpy()
                new = self.params.phase.next_kind(kind, h)
                if new != kind:
                    self.particles.attrs.kind[i] = new
                    if new == KIND_ICE and ti.static(not self.params.rigid_ice):
                        self.particles.state.v[i] = ti.Vector([0.0, 0.0, 0.0])   # static ice
                self.particles.state.T[i] = self.params.phase.temperature(new, h, self.mat.c[KIND_ICE],
                                                      self.mat.c[KIND_WATER], self.mat.c[new])
