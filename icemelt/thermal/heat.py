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

Per-kind constants come from the simulation's materials table
(:class:`icemelt.sim.materials.MaterialFields`): conductivity k (W/(m K)), heat capacity
c (J/(kg K)), rest density of the momentum equation (kg/m^3, used for particle
volumes) and the thermal-mass factor (thermal mass / mass: 1, except for air whose
particles are heavier in the momentum equation only).
"""
import math
from dataclasses import dataclass

import taichi as ti

from icemelt.sph.kernels import cubic_grad, lap_factor
from icemelt.core.state import FLAG_FIXED_T, FLAG_INSULATED, KIND_AIR, KIND_ICE, KIND_WATER
from icemelt.sph.air import air_rest_density
from icemelt.thermal.conduction import harmonic_mean, pair_heat_flow
from icemelt.core.phase import PhaseModel
from icemelt.core.timestep import HEAT_DT_COEFF

HeatAcc = ti.types.struct(q=ti.f32, T=ti.f32, k=ti.f32, vol=ti.f32, kind=ti.i32, e=ti.f32,
                          dt=ti.f32, touch=ti.i32)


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


@ti.data_oriented
class HeatSolver:
    """Conduction and phase change over :class:`~icemelt.core.state.Particles`; uses the
    neighbour lists gathered by the density pass of the same step."""

    def __init__(self, particles, grid, h: float, params: ThermalParams, materials, guard):
        self.P = particles
        self.grid = grid
        self.h = float(h)
        self.params = params
        self.mat = materials
        self.guard = guard   # particles with a NaN/inf enthalpy go into guard.stats
        alpha = max(float(params.air_alpha), 1e-30)
        self._half_s = 0.5 * float(params.spacing)
        self._sqrt_pi_alpha = math.sqrt(math.pi * alpha)
        self._cap_dt = HEAT_DT_COEFF * float(params.spacing) ** 2 / (2.0 * alpha)  # E dt <= this
        self._make_tasks()

    def _make_tasks(self):
        h = self.h
        P = self.P

        @ti.func
        def conduction_task(i, j, r_vec, r2, acc: ti.template()):
            if r2 > 0.0:
                k_i = acc.k
                k_j = P.k_cond[j]
                if ti.static(self.params.interface):
                    kind_j = P.model.kind[j]
                    if acc.kind == KIND_AIR and kind_j != KIND_AIR:
                        k_i *= acc.e
                        acc.touch = 1
                    elif kind_j == KIND_AIR and acc.kind != KIND_AIR:
                        k_j *= self.enhancement(P.state.tc[j], acc.dt)
                k_ij = harmonic_mean(k_i, k_j)
                if k_ij > 0.0:
                    grad = cubic_grad(r_vec, ti.sqrt(r2), h)
                    acc.q += pair_heat_flow(acc.vol, P.vol[j], k_ij, acc.T, P.state.T[j],
                                            lap_factor(r_vec, r2, grad, h))

        self._conduction_task = conduction_task

    @ti.func
    def enhancement(self, tc, dt):
        """E of the module docstring for an air particle in contact for tc (s) over a
        step dt (s): conductivity factor of its pairs with other kinds (-)."""
        inv_delta = 2.0 * (ti.sqrt(tc + dt) - ti.sqrt(tc)) / (dt * self._sqrt_pi_alpha)
        return ti.min(ti.max(1.0, self._half_s * inv_delta), ti.max(self._cap_dt / dt, 1.0))

    @ti.func
    def volume(self, i):
        """Rest volume m / rho0 of particle i (m^3); air's follows eq. (5)."""
        kind = self.P.model.kind[i]
        rho0 = self.mat.rho0[kind]
        if kind == KIND_AIR:
            rho0 = air_rest_density(rho0, self.P.state.T[i], self.params.air_theta)
        return self.P.model.m[i] / rho0

    @ti.func
    def prepare(self, i):
        """Per-particle conduction input k_cond of particle i, for its neighbours (called
        by the density pass, after the reorder and before conduction). The conduction
        volume is the particle's SPH volume 1 / sum_j W_ij of the same pass (the
        lattice volume for boundaries): the volume it occupies, whatever its rest
        density (melt water held on the ice's lattice fills s^3, not m / rho_water)."""
        k = self.mat.k[self.P.model.kind[i]]
        if self.P.model.flags[i] & FLAG_INSULATED:
            k = 0.0
        self.P.k_cond[i] = k

    @ti.kernel
    def conduct(self, n: ti.i32, dt: ti.f32):
        """h += dt P_i / (thermal mass) for every particle that has a neighbour list
        and neither a fixed temperature nor insulation; marks the air in contact with
        other kinds (``contact``) for the interface model."""
        for i in range(n):
            flags = self.P.model.flags[i]
            touch = 0
            if self.P.model.obj[i] >= 0 and flags & (FLAG_FIXED_T | FLAG_INSULATED) == 0:
                kind = self.P.model.kind[i]
                e = 1.0
                if ti.static(self.params.interface):
                    if kind == KIND_AIR:
                        e = self.enhancement(self.P.state.tc[i], dt)
                acc = HeatAcc(q=0.0, T=self.P.state.T[i], k=self.P.k_cond[i], vol=self.P.vol[i],
                              kind=kind, e=e, dt=dt, touch=0)
                self.grid.for_each_neighbor(i, self.P.state.x, self._conduction_task, acc)
                m_th = self.P.model.m[i] * self.mat.thermal_mass_factor[kind]
                self.P.state.h[i] += dt * acc.q / m_th
                touch = acc.touch
            if ti.static(self.params.interface):
                self.P.contact[i] = touch

    @ti.kernel
    def change_phase(self, n: ti.i32, dt: ti.f32):
        """New kind (melting / freezing) and temperature from h, every particle; the
        contact age of air (interface model)."""
        for i in range(n):
            if ti.static(self.params.interface):
                if self.P.model.kind[i] == KIND_AIR:
                    self.P.state.tc[i] = (self.P.state.tc[i] + dt) if self.P.contact[i] else 0.0
            if self.P.model.flags[i] & FLAG_FIXED_T == 0:
                kind = self.P.model.kind[i]
                h = self.P.state.h[i]
                if (ti.bit_cast(h, ti.i32) & 0x7F800000) == 0x7F800000:
                    self.guard.count_bad_enthalpy()
                new = self.params.phase.next_kind(kind, h)
                if new != kind:
                    self.P.model.kind[i] = new
                    if new == KIND_ICE and ti.static(not self.params.rigid_ice):
                        self.P.state.v[i] = ti.Vector([0.0, 0.0, 0.0])   # static ice
                self.P.state.T[i] = self.params.phase.temperature(new, h, self.mat.c[KIND_ICE],
                                                      self.mat.c[KIND_WATER], self.mat.c[new])
