"""The heat stages of a step: conduction (eq. 1) with emitters, then the phase change.

Per-kind constants come from the simulation's materials table
(:class:`icemelt.materials.MaterialFields`): conductivity k (W/(m K)), heat capacity
c (J/(kg K)), rest density of the momentum equation (kg/m^3, used for particle
volumes) and the thermal-mass factor (thermal mass / mass: 1, except for air whose
particles are heavier in the momentum equation only).
"""
from dataclasses import dataclass
import taichi as ti

from icemelt.sph.kernels import cubic_grad, lap_factor
from icemelt.state import FLAG_FIXED_T, FLAG_INSULATED, KIND_AIR, KIND_ICE, KIND_WATER
from icemelt.sph.air import air_rest_density
from icemelt.thermal.conduction import harmonic_mean, pair_heat_flow
from icemelt.thermal.phase import next_kind, temperature_of

HeatAcc = ti.types.struct(q=ti.f32, T=ti.f32, k=ti.f32, vol=ti.f32)


@dataclass(frozen=True)
class ThermalParams:
    """Constants of the heat stages (SI units, degC)."""

    enabled: bool
    latent_heat: float
    melting_point: float
    refreezing: bool
    time_scale: float
    air_theta: float                                      # eq. (5) (1/degC)
    rigid_ice: bool = False   # refrozen water keeps its velocity (it joins a rigid body)


@ti.data_oriented
class HeatSolver:
    """Conduction and phase change over :class:`~icemelt.state.Particles`; uses the
    neighbour lists gathered by the density pass of the same step."""

    def __init__(self, particles, grid, h: float, params: ThermalParams, materials, guard):
        self.P = particles
        self.grid = grid
        self.h = float(h)
        self.prm = params
        self.mat = materials
        self.guard = guard   # particles with a NaN/inf enthalpy go into guard.stats
        self._make_tasks()

    def _make_tasks(self):
        h = self.h
        P = self.P

        @ti.func
        def conduction_task(i, j, r_vec, r2, acc: ti.template()):
            if r2 > 0.0:
                k_ij = harmonic_mean(acc.k, P.kth[j])
                if k_ij > 0.0:
                    grad = cubic_grad(r_vec, ti.sqrt(r2), h)
                    acc.q += pair_heat_flow(acc.vol, P.vth[j], k_ij, acc.T, P.state.T[j],
                                            lap_factor(r_vec, r2, grad, h))

        self._conduction_task = conduction_task

    @ti.func
    def volume(self, i):
        """Rest volume m / rho0 of particle i (m^3); air's follows eq. (5)."""
        kind = self.P.model.kind[i]
        rho0 = self.mat.rho0[kind]
        if kind == KIND_AIR:
            rho0 = air_rest_density(rho0, self.P.state.T[i], self.prm.air_theta)
        return self.P.model.m[i] / rho0

    @ti.func
    def prepare(self, i):
        """Per-particle conduction inputs vth, kth of particle i, for its neighbours
        (called by the density pass, after the reorder and before conduction)."""
        k = self.mat.k[self.P.model.kind[i]]
        if self.P.model.flags[i] & FLAG_INSULATED:
            k = 0.0
        self.P.kth[i] = k
        self.P.vth[i] = self.volume(i)

    @ti.kernel
    def conduct(self, n: ti.i32, dt: ti.f32):
        """h += dt * time_scale * P_i / (thermal mass) for every particle that has a
        neighbour list and neither a fixed temperature nor insulation."""
        scale = self.prm.time_scale
        for i in range(n):
            flags = self.P.model.flags[i]
            if self.P.model.obj[i] >= 0 and flags & (FLAG_FIXED_T | FLAG_INSULATED) == 0:
                kind = self.P.model.kind[i]
                acc = HeatAcc(q=0.0, T=self.P.state.T[i], k=self.P.kth[i], vol=self.P.vth[i])
                self.grid.for_each_neighbor(i, self.P.state.x, self._conduction_task, acc)
                self.P.state.h[i] += (dt * scale) * acc.q / (self.P.model.m[i] * self.mat.tmf[kind])

    @ti.kernel
    def change_phase(self, n: ti.i32):
        """New kind (melting / freezing) and temperature from h, every particle."""
        L = self.prm.latent_heat
        tm = self.prm.melting_point
        for i in range(n):
            if self.P.model.flags[i] & FLAG_FIXED_T == 0:
                kind = self.P.model.kind[i]
                h = self.P.state.h[i]
                if (ti.bit_cast(h, ti.i32) & 0x7F800000) == 0x7F800000:
                    self.guard.count_bad_enthalpy()
                new = next_kind(kind, h, L, self.prm.refreezing)
                if new != kind:
                    self.P.model.kind[i] = new
                    if new == KIND_ICE and ti.static(not self.prm.rigid_ice):
                        self.P.state.v[i] = ti.Vector([0.0, 0.0, 0.0])   # static ice
                self.P.state.T[i] = temperature_of(new, h, self.mat.c[KIND_ICE], self.mat.c[KIND_WATER],
                                                   self.mat.c[new], L, tm, self.prm.refreezing)
