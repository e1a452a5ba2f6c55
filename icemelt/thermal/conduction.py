"""Heat conduction between particles of every kind: eq. (1) of Domaradzki et al. 2014 in
the multi-material form of Cleary & Monaghan 1999.

Eq. (1), dT_i/dt = alpha sum_j m_j (T_j - T_i) / rho_j lap W_ij, assumes one material.
Between materials the flux needs the conductivities of both sides: Cleary & Monaghan
combine them by the harmonic mean and write the Laplacian with the kernel gradient,

    P_i = V_i sum_j V_j k_ij (T_i - T_j) F_ij,    k_ij = 2 k_i k_j / (k_i + k_j),
    F_ij = 2 (r_ij . grad W_ij) / (r_ij^2 + 0.01 h^2)   (negative),

P_i the heat flowing into particle i (W). The pair term is antisymmetric in i and j,
evaluated by the same operations from either side, so the heat one particle gains is
bit for bit the heat its neighbour loses: total energy changes only by the rounding of
each particle's sum. The harmonic mean is the series conductance of two half-spacings
of different materials, and it is zero when either side is insulated (k = 0).
"""
import math

import taichi as ti

from icemelt.core.state import KIND_AIR
from icemelt.core.terms import Term
from icemelt.core.timestep import HEAT_DT_COEFF
from icemelt.sph.kernels import lap_factor_of


def enhancement_bound(dt: float, spacing: float, alpha: float) -> float:
    """The largest E that :meth:`Conduction.enhancement` gives at a step ``dt`` (s), over
    every contact age: the fresh contact's (t_c = 0), s / sqrt(pi alpha dt), within the
    same cap (-). Infinite for dt <= 0: an air particle can then raise a pair to any
    conductance its other side allows (the step limits' bound at any step)."""
    if dt <= 0.0:
        return math.inf
    alpha = max(float(alpha), 1e-30)
    fresh = max(1.0, spacing / math.sqrt(math.pi * alpha * dt))
    return min(fresh, max(HEAT_DT_COEFF * spacing * spacing / (2.0 * alpha * dt), 1.0))


@ti.func
def harmonic_mean(k_i, k_j):
    """2 k_i k_j / (k_i + k_j) (W/(m K)); 0 when either is 0. Without a branch (a
    select), so the pair loops that call it vectorise."""
    return ti.select(k_i > 0.0 and k_j > 0.0, 2.0 * k_i * k_j / (k_i + k_j), 0.0)


@ti.func
def pair_heat_flow(vol_i, vol_j, k_ij, T_i, T_j, lap_f):
    """Heat flowing into i from j (W): V_i V_j k_ij (T_i - T_j) F_ij."""
    return (vol_i * vol_j) * k_ij * (T_i - T_j) * lap_f


@ti.data_oriented
class Conduction(Term, name="conduction", stage="heat",
                 citation="Domaradzki et al. 2014, eq. (1); Cleary & Monaghan 1999; Higbie 1935",
                 docs="docs/model.md#heat-conduction-eq-1-cleary--monaghan-1999"):
    """Eq. (1) in the pair form of the module docstring, with the penetration model
    of air against other kinds (:mod:`icemelt.thermal.heat`, ``air.interface``): a term
    of the heat pass (:mod:`icemelt.core.terms`). Always on when heat is; its
    time-step limit is the heat-diffusion one of :mod:`icemelt.core.timestep`."""
    fields = {"q": ti.f32, "q_air": ti.f32, "k": ti.f32, "k_face": ti.f32, "touch": ti.i32}

    @classmethod
    def params_of(cls, scene, ctx):
        return ctx.stage_params   # the heat pass's own ThermalParams

    def __init__(self, heat, params):
        super().__init__(heat, params)
        self.mat = heat.mat
        self.h = heat.h
        alpha = max(float(params.air_alpha), 1e-30)
        self._half_s = 0.5 * float(params.spacing)
        self._sqrt_pi_alpha = math.sqrt(math.pi * alpha)
        self._cap_dt = HEAT_DT_COEFF * float(params.spacing) ** 2 / (2.0 * alpha)  # E dt <= this
        if params.interface:
            # each particle's conductivity against another kind this step: k E for air,
            # k for the rest (:meth:`publish`)
            self.k_face = ti.field(ti.f32, heat.particles.n)

    @ti.func
    def enhancement(self, tc, dt):
        """E of :mod:`icemelt.thermal.heat` for an air particle in contact for tc (s)
        over a step dt (s): conductivity factor of its pairs with other kinds (-); at
        most :func:`enhancement_bound` (the step limits use it)."""
        inv_delta = 2.0 * (ti.sqrt(tc + dt) - ti.sqrt(tc)) / (dt * self._sqrt_pi_alpha)
        return ti.min(ti.max(1.0, self._half_s * inv_delta), ti.max(self._cap_dt / dt, 1.0))

    @property
    def publishes(self) -> bool:
        return bool(self.params.interface)

    @ti.func
    def publish(self, i, dt):
        if ti.static(self.params.interface):
            k = self.particles.k_cond[i]
            if self.particles.attrs.kind[i] == KIND_AIR:
                k *= self.enhancement(self.particles.state.contact_age[i], dt)
            self.k_face[i] = k

    @ti.func
    def start(self, i, acc: ti.template()):
        acc.k = self.particles.k_cond[i]
        acc.k_face = acc.k
        if ti.static(self.params.interface):
            acc.k_face = self.k_face[i]

    @ti.func
    def pair(self, i, j, r_vec, r2, acc: ti.template()):
        # no branch: the pair's kinds choose the conductivities and the sum (the loop
        # vectorises); air against air goes to q_air, on the slower clock
        # (icemelt.thermal.heat), every other pair to q
        kind_j = self.particles.attrs.kind[j]
        both_air = acc.kind == KIND_AIR and kind_j == KIND_AIR
        k_i = acc.k
        k_j = self.particles.k_cond[j]
        if ti.static(self.params.interface):   # k E on the air's side against other kinds
            k_i = ti.select(both_air, k_i, acc.k_face)
            k_j = ti.select(both_air, k_j, self.k_face[j])
            acc.touch |= ti.cast(acc.kind == KIND_AIR and kind_j != KIND_AIR and r2 > 0.0, ti.i32)
        flow = pair_heat_flow(acc.vol, self.particles.vol[j], harmonic_mean(k_i, k_j), acc.T,
                              self.particles.state.T[j], lap_factor_of(r2, ti.static(self.h)))
        if ti.static(self.params.air_every > 1):
            acc.q_air += ti.select(both_air, flow, 0.0)
            acc.q += ti.select(both_air, 0.0, flow)
        else:
            acc.q += flow

    @ti.func
    def finish(self, i, acc: ti.template()):
        if ti.static(self.params.interface):
            self.particles.contact[i] = acc.touch
        return acc.q + acc.q_air * acc.air   # the air-air pairs' heat over this step

    @ti.func
    def idle(self, i):
        if ti.static(self.params.interface):
            self.particles.contact[i] = 0
