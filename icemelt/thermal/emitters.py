"""Heat emitters (Domaradzki et al. 2014, Fig. 2b): a region that heats the air in it
and pushes it.

A temperature emitter drives the enthalpy of the air in its region toward that of its
temperature with time constant relax_time; a power emitter shares its power among the
air particles in its region by their volume (particle i receives P V_i / sum V_air in
the region), so exactly P goes into the air; with no air in the region it delivers
nothing. Both kinds act on the simulation's one clock, as every heat flow does.
A non-zero push velocity relaxes the air's velocity toward it with the same time
constant. Emitters switch on and off by their schedule.

The viewer (and any other front end) drives them through :meth:`Emitters.set_enabled`,
:meth:`Emitters.position`, :meth:`Emitters.move` and :meth:`Emitters.restore`, never
through their fields.
"""
import math

import numpy as np
import taichi as ti

from icemelt.core.state import KIND_AIR

MODE_TEMPERATURE = 0
MODE_POWER = 1


@ti.data_oriented
class Emitters:
    """All emitters of a scene in small fields; ``apply`` is one pass over particles."""

    def __init__(self, particles, heat, materials, emitters, melting_point: float):
        self.particles = particles
        self.heat = heat
        self.mat = materials
        self.enabled = True
        air_c = float(materials.table.heat_capacity[KIND_AIR])
        self.specs = list(emitters)
        self.n_em = len(self.specs)
        m = max(self.n_em, 1)
        self.shape = ti.field(ti.i32, m)        # 0 box, 1 sphere
        self.lo = ti.Vector.field(3, ti.f32, m)  # box lo, or sphere centre
        self.hi = ti.Vector.field(3, ti.f32, m)  # box hi, or (radius, 0, 0)
        self.mode = ti.field(ti.i32, m)
        self.value = ti.field(ti.f32, m)        # target h (J/kg) or power (W)
        self.inv_tau = ti.field(ti.f32, m)
        self.vel = ti.Vector.field(3, ti.f32, m)
        self.push = ti.field(ti.i32, m)
        self.active = ti.field(ti.i32, m)
        self.vsum = ti.field(ti.f32, m)         # air volume inside the region this step (m^3)
        self._active_host = [None] * m
        for e, spec in enumerate(self.specs):
            r = spec.region
            if r.type == "box":
                self.shape[e], self.lo[e], self.hi[e] = 0, r.lo, r.hi
            else:
                self.shape[e], self.lo[e], self.hi[e] = 1, r.center, (r.radius, 0.0, 0.0)
            if spec.temperature is not None:
                self.mode[e] = MODE_TEMPERATURE
                self.value[e] = air_c * (spec.temperature - melting_point)
            else:
                self.mode[e] = MODE_POWER
                self.value[e] = spec.power
            self.inv_tau[e] = 1.0 / spec.relax_time
            self.vel[e] = spec.velocity
            self.push[e] = int(math.sqrt(sum(c * c for c in spec.velocity)) > 0)
        self._regions0 = [(self.lo[e].to_numpy(), self.hi[e].to_numpy()) for e in range(self.n_em)]

    # -- front-end API ---------------------------------------------------------------
    def set_enabled(self, on: bool) -> None:
        """Switch every emitter on or off (their schedules still apply when on)."""
        self.enabled = bool(on)

    def position(self, e: int = 0) -> np.ndarray:
        """Centre of emitter ``e``'s region (m)."""
        lo = np.asarray(self.lo[e].to_numpy(), np.float64)
        return lo if int(self.shape[e]) == 1 else 0.5 * (lo + np.asarray(self.hi[e].to_numpy()))

    def move(self, delta, e: int = 0) -> None:
        """Shift emitter ``e``'s region by ``delta`` (m); a sphere keeps its radius."""
        d = np.asarray(delta, np.float64)
        self.lo[e] = tuple(np.asarray(self.lo[e].to_numpy(), np.float64) + d)
        if int(self.shape[e]) == 0:
            self.hi[e] = tuple(np.asarray(self.hi[e].to_numpy(), np.float64) + d)

    def restore(self) -> None:
        """Every region back where the scene put it, every emitter switched on."""
        for e, (lo, hi) in enumerate(self._regions0):
            self.lo[e] = tuple(float(c) for c in lo)
            self.hi[e] = tuple(float(c) for c in hi)
        self.enabled = True

    # -- the stage ---------------------------------------------------------------------

    def set_time(self, t: float) -> None:
        """Switch emitters by their schedules (writes only on a change)."""
        for e, spec in enumerate(self.specs):
            on = int(spec.active(t))
            if self._active_host[e] != on:
                self.active[e] = on
                self._active_host[e] = on

    @ti.func
    def _inside(self, e, x):
        inside = False
        if self.shape[e] == 0:
            inside = (x >= self.lo[e]).all() and (x <= self.hi[e]).all()
        else:
            d = x - self.lo[e]
            inside = d.dot(d) <= self.hi[e][0] * self.hi[e][0]
        return inside

    @ti.kernel
    def _measure(self, n: ti.i32):
        for e in range(self.n_em):
            self.vsum[e] = 0.0
        for i in range(n):
            if self.particles.attrs.kind[i] == KIND_AIR:
                x = self.particles.state.x[i]
                for e in ti.static(range(self.n_em)):
                    if self.mode[e] == MODE_POWER and self.active[e] and self._inside(e, x):
                        self.vsum[e] += self.heat.volume(i)

    def apply(self, n: int, dt: float) -> None:
        """Heat and push the air in every active emitter's region for one step."""
        if not self.enabled:
            return
        if any(s.power is not None for s in self.specs):
            self._measure(n)
        self._apply(n, dt)

    @ti.kernel
    def _apply(self, n: ti.i32, dt: ti.f32):
        for i in range(n):
            if self.particles.attrs.kind[i] == KIND_AIR:
                x = self.particles.state.x[i]
                for e in ti.static(range(self.n_em)):
                    if self.active[e] and self._inside(e, x):
                        w = ti.min(1.0, dt * self.inv_tau[e])
                        if self.mode[e] == MODE_TEMPERATURE:
                            h = self.particles.state.enthalpy[i]
                            self.particles.state.enthalpy[i] = h + (self.value[e] - h) * w
                        else:
                            m_th = self.particles.attrs.m[i] * self.mat.thermal_mass_factor[KIND_AIR]
                            share = self.heat.volume(i) / ti.max(self.vsum[e], 1e-30)
                            self.particles.state.enthalpy[i] += self.value[e] * share * dt / m_th
                        if self.push[e]:
                            v = self.particles.state.v[i]
                            self.particles.state.v[i] = v + (self.vel[e] - v) * w
