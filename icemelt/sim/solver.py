"""Simulation: owns the particle state and runs the stages of docs/architecture.md, "The step".

One step, always in this order (each a call of a stage object; a stage the scene
switches off is an :class:`Off` that does nothing):
  1. neighbours  grid keys, counting sort, reorder particle arrays by cell
  2. density     rho, V and p of every particle (eq. 2 / eq. 4 equations of state)
  3. boundary    the boundary particles' pressure from the fluid next to them
  4. forces      pressure (eq. 2), pair-mean viscosity (eq. 3), gravity, air buoyancy (eq. 6)
  5. heat        conduction between all kinds (eq. 1, Cleary & Monaghan 1999), emitters
  6. phase       enthalpy -> temperature; ice that absorbed its latent heat becomes water
  7. rigid       (rigid.enabled) melted particles leave their bodies, refrozen ones join
                 them, bodies split into connected pieces; force and torque of fluid and
                 gravity per body, then sub-steps of contacts, body integration and
                 rigid placement (:mod:`icemelt.rigid.substeps`)
  8. integrate   symplectic Euler for fluid particles, domain backstop
  9. guard + dt  the step's one host read (:class:`~icemelt.core.guard.StepGuard`): blow-up
                 checks, then the next step from the CFL, force, viscosity and
                 heat-diffusion limits (:mod:`icemelt.core.timestep`)
With sph.frozen only 1, 2 (for the neighbour lists), 5, 6 and 9 run.

Stage timers synchronise the device only when ``profile`` is set (``--profile``, the
benchmarks); on the CPU backend kernels are synchronous, so the per-stage seconds of
log.jsonl are right there either way.
"""
import logging
from typing import Optional

import numpy as np
import taichi as ti

from icemelt import runtime
from icemelt.sim.builder import CELLS_PER_H, Model, ModelBuilder, build_model
from icemelt.thermal.emitters import Emitters
from icemelt.core.guard import SimulationBlowUp, StepGuard
from icemelt.sim.materials import MaterialFields
from icemelt.core.candidates import lists_stale
from icemelt.core.neighbors import NeighborGrid, candidate_capacity, neighbor_capacity
from icemelt.rigid.bodies import RigidBodies
from icemelt.sph.wcsph import WCSPH
from icemelt.core.state import (FLAG_FIXED_T, FLAG_INSULATED, KIND_AIR, KIND_ICE, KIND_NAMES,
                                KIND_SOLID, KIND_WATER, Particles)
from icemelt.thermal.heat import HeatSolver
from icemelt.core.timestep import LIMIT_NAMES, StepLimits, step_limits
from icemelt.core.timing import StageTimers

log = logging.getLogger(__name__)

#: Particles per block of the diagnostics sums (one thread sums a block in order).
REDUCE_BLOCK = 1024
#: Length of a particle's neighbour list at h = 2 spacings (about 33 at rest); larger
#: smoothing ratios get longer lists (:func:`icemelt.core.neighbors.neighbor_capacity`).
MAX_NEIGHBORS = 64


__all__ = ["MAX_NEIGHBORS", "Model", "ModelBuilder", "Off", "Simulation", "SimulationBlowUp",
           "Stage", "StepLimits", "build_model", "neighbor_capacity"]


class Stage:
    """One enabled stage: ``stage(*args)`` runs ``fn`` under the stage timer ``name``."""

    def __init__(self, name: str, fn, timers: StageTimers):
        self.name, self.fn, self.timers = name, fn, timers

    def __call__(self, *args):
        return self.timers.run(self.name, self.fn, *args)


class Off:
    """A stage the scene switches off: calling it does nothing (and times nothing)."""

    name = None

    def __call__(self, *args):
        return None


@ti.data_oriented
class Simulation:
    """A scene's particles on Taichi and the step loop.

    ``Simulation(loaded)`` builds the scene's model (:class:`~icemelt.sim.builder.ModelBuilder`);
    pass a ``model`` made earlier to skip that. Taichi must be running
    (``runtime.init``); if it is not, the CPU backend is started. ``profile``
    synchronises the device after every stage, for honest stage times on a GPU.
    """

    def __init__(self, loaded, model: Optional[Model] = None, *, profile: bool = False):
        runtime.ensure()
        if model is None:
            model = build_model(loaded)
        self.loaded = loaded
        self.scene = scene = loaded.scene
        self.model = model
        self.built = model.built
        self.params = model.params
        self.wall_layers = model.wall_layers
        lat = self.built.lattice
        s = self.params.spacing
        self.n = self.built.n
        self.particles = Particles(self.built.particles)
        pad = self.wall_layers * s
        self.max_neighbors = neighbor_capacity(self.params.h / s, MAX_NEIGHBORS)
        skin = model.neighbor_skin
        self.grid = NeighborGrid(lat.origin - pad, lat.inner_hi + pad, self.params.h, self.n,
                                 cells_per_h=CELLS_PER_H, max_neighbors=self.max_neighbors,
                                 skin=skin * self.params.h,
                                 max_candidates=candidate_capacity(self.params.h / s, skin))
        self.refresh_due = True   # sort and collect candidates at the next step
        self.refreshes = 0        # how often they were
        self.materials = MaterialFields(model.materials)
        self.guard = StepGuard()
        self.timers = T = StageTimers(sync=ti.sync if profile else None)
        self.heat = self.emitters = self.rigid = None
        self._term_limits = model.thermal.term_limits()
        if model.thermal.enabled:
            self.heat = HeatSolver(self.particles, self.grid, self.params.h, model.thermal,
                                   self.materials, self.guard)
            if scene.emitters:
                self.emitters = Emitters(self.particles, self.heat, self.materials,
                                         scene.emitters,
                                         melting_point=model.thermal.phase.t_melt)
        self.sph = WCSPH(self.particles, self.grid, self.params, self.materials, self.guard,
                         heat=self.heat, conduct=not scene.sph.frozen,
                         heat_alone=self._heat_alone(model), force_alone=self._force_alone(model))
        if model.rigid is not None:
            can_freeze = self.built.counts["water"] if model.thermal.phase.refreezing else 0
            self.rigid = RigidBodies(self.particles, self.grid, model.rigid,
                                     n_ice=self.built.counts["ice"] + can_freeze, guard=self.guard)
        moving = not scene.sph.frozen
        on = lambda cond, name, fn: Stage(name, fn, T) if cond else Off()  # noqa: E731
        self.stage_neighbors = Stage("neighbors", self._neighbors, T)
        self.stage_density = Stage("density", self.sph.density_pressure, T)
        self.stage_boundary = on(moving, "boundary", self.sph.boundary_pressure)
        self.stage_forces = on(moving, "forces", self.sph.forces)
        self.stage_heat = on(self.heat is not None, "heat", self._heat)
        self.stage_phase = on(self.heat is not None, "phase",
                              self.heat.change_phase if self.heat is not None else None)
        self.stage_rigid = on(self.rigid is not None, "rigid",
                              self.rigid.step if self.rigid is not None else None)
        self.stage_integrate = on(moving, "integrate", self.sph.integrate)
        p0 = self.built.particles
        ice = p0.kind == KIND_ICE
        self.initial_ice_mass = float(p0.m[ice].astype(np.float64).sum())
        self._acc_type = ti.f64 if runtime.has_f64_atomics() else ti.f32
        self._n_blocks = (self.n + REDUCE_BLOCK - 1) // REDUCE_BLOCK
        self._reduce_out = ti.field(self._acc_type, (self._n_blocks, len(KIND_NAMES), 6))
        self.time = 0.0
        self.frame = 0
        self.steps = 0
        self.dt = model.dt0
        self.limits = None
        self.dt_limited_by: dict = {}   # this frame's steps by what set their dt
        self.dt_why = "first step"      # what set self.dt (timestep.LIMIT_NAMES)
        self.air_share = 1.0            # the last step's HeatSolver.air_share
        log.info("simulation: %d particles (%s), h=%.4g m, c0=%.3g m/s, dt=%.3g s", self.n,
                 self.built.counts, self.params.h, self.params.sound_speed, self.dt)

    @staticmethod
    def _heat_alone(model) -> bool:
        """Whether a particle can conduct without feeling a force, so that the force
        pass needs its walk of the heat terms alone: a solid object neither held at its
        temperature nor insulated, ice that is not rigid, or water that can freeze
        (refrozen water may wait outside a body)."""
        p = model.built.particles
        free = (p.obj >= 0) & ((p.flags & (FLAG_FIXED_T | FLAG_INSULATED)) == 0)
        return bool((free & (p.kind == KIND_SOLID)).any() or model.rigid is None
                    or model.thermal.phase.refreezing)

    @staticmethod
    def _force_alone(model) -> bool:
        """Whether a particle can feel a force without conducting, so that the force
        pass needs its walk of the force terms alone: fluid or ice (which may melt, or
        be rigid) held at its temperature or insulated."""
        p = model.built.particles
        still = (p.obj < 0) | ((p.flags & (FLAG_FIXED_T | FLAG_INSULATED)) != 0)
        return bool((still & (p.kind != KIND_SOLID)).any())

    # -- stages ------------------------------------------------------------------------
    def _neighbors(self):
        """Sort the particles into the grid, and with a skin collect the candidate lists;
        with a skin only when due (:attr:`refresh_due`: the first step, every frame's
        first step, after loading a state, and when two particles' displacements since
        the last collect may differ by more than the skin, :func:`lists_stale`)."""
        if self.grid.skin > 0 and not self.refresh_due:
            return
        x = self.particles.state.x
        self.grid.build(x, self.n)
        fields, scratch = self.particles.reordered
        self.grid.reorder(fields, scratch, self.n)
        if self.grid.skin > 0:
            self.grid.collect(x, self.n, self.sph.needs_list, self.sph.lends_list)
        self.refresh_due = False
        self.refreshes += 1

    def _heat(self, dt: float, air: float):
        if not self.sph.conducts:   # else the force pass walked the heat terms
            self.heat.conduct(self.n, dt, air)
        if self.emitters is not None:
            self.emitters.set_time(self.time)
            self.emitters.apply(self.n, dt)

    def step(self, dt: Optional[float] = None, last: bool = False) -> float:
        """Advance one step of ``dt`` (default: the adaptive dt). Returns the dt used.
        ``last``: the step ends a frame or a run (the air-air heat that waits is
        brought up to date, ``HeatSolver.air_share``)."""
        dt = float(self.dt if dt is None else dt)
        n = self.n
        air = self.heat.air_share(dt, last) if self.heat is not None else 1.0
        self.air_share = air   # this step's air-air share (0: those pairs waited)
        self.stage_neighbors()
        self.stage_density(n)
        self.stage_boundary(n)
        self.stage_forces(n, dt, air)
        self.stage_heat(dt, air)
        self.stage_phase(n, dt)
        self.stage_rigid(n, dt)
        self.stage_integrate(n, dt)
        report = self.guard.read()   # the step's one read back from the device
        self.time += dt
        self.steps += 1
        self.guard.check(report, self.frame, self.steps)
        if lists_stale(report.moved_max, report.moved_spread, self.grid.skin):
            self.refresh_due = True
        self.limits = step_limits(self.params, self.model.materials, self.scene,
                                  self.model.alpha_heat, report.a_max, report.v_max,
                                  rigid=self.model.rigid, terms=self._term_limits)
        self.dt = self.limits.dt
        self.dt_why = self.limits.limited_by()
        self.guard.check_dt(self.dt, self.scene.time.min_dt, report.a_max, self.frame, self.steps)
        return dt

    def run_until(self, t_end: float) -> int:
        """Step with the adaptive dt, the last step shortened to land on ``t_end`` (s);
        returns the number of steps. For studies and tests that sample a run at times
        of their own (``advance_frame`` steps to the next output frame)."""
        n = 0
        while self.time < t_end - 1e-9:
            dt = min(self.dt, t_end - self.time)
            self.step(dt, last=self.time + dt >= t_end - 1e-9)
            n += 1
        return n

    def advance_frame(self) -> int:
        """Step until the next output frame time; returns the number of steps taken."""
        t_end = (self.frame + 1) / self.scene.time.fps
        n = 0
        # a frame starts from fresh lists, so a run resumed from a frame's checkpoint
        # takes the same steps as the run that wrote it
        self.refresh_due = True
        self.dt_limited_by = {}
        if self.heat is not None:
            self.heat.restart_air_clock()
        while self.time < t_end - 1e-12:
            remaining = t_end - self.time
            dt = self.dt
            why = self.dt_why
            last = dt >= remaining
            if last:
                dt, why = remaining, "frame end"
            elif dt > 0.5 * remaining:
                dt, why = 0.5 * remaining, "frame end"  # two even steps instead of one sliver
            self.dt_limited_by[why] = self.dt_limited_by.get(why, 0) + 1
            self.step(dt, last=last)
            n += 1
        self.time = t_end
        self.frame += 1
        self.guard.check_overflow(int(self.grid.overflow[None]), self.max_neighbors, self.frame)
        return n

    # -- checkpoints -------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything needed to continue this run: per-particle arrays (model and state
        groups, in their current order) and the clock. numpy arrays and Python scalars.
        Rigid bodies are rebuilt from their particles on loading (their particles carry
        the rigid velocities, so the bodies' momenta are kept; body-frame offsets are
        recomputed in the bodies' orientations, ``body_q``, so the body frames stay the
        lattices of their particles)."""
        particles = self.particles
        return {
            "x": particles.state.x.to_numpy(), "v": particles.state.v.to_numpy(), "h": particles.state.enthalpy.to_numpy(),
            "T": particles.state.T.to_numpy(), "tc": particles.state.contact_age.to_numpy(), "m": particles.attrs.m.to_numpy(), "kind": particles.attrs.kind.to_numpy(),
            "obj": particles.attrs.obj.to_numpy(), "flags": particles.attrs.flags.to_numpy(),
            "body": particles.attrs.body.to_numpy(),
            "time": float(self.time), "frame": int(self.frame), "steps": int(self.steps),
            "dt": float(self.dt), "dt_limit": LIMIT_NAMES.index(self.dt_why),
            "initial_ice_mass": float(self.initial_ice_mass),
            **({"next_body_id": int(self.rigid.next_id), "body_q": self.rigid.q.to_numpy()}
               if self.rigid is not None else {}),
        }

    def load_state_dict(self, d: dict) -> None:
        """Restore :meth:`state_dict` output into this simulation (same scene, same n)."""
        if len(d["x"]) != self.n:
            raise ValueError(f"checkpoint has {len(d['x'])} particles, the scene {self.n}")
        particles = self.particles
        particles.state.x.from_numpy(np.asarray(d["x"], np.float32))
        particles.state.v.from_numpy(np.asarray(d["v"], np.float32))
        particles.state.enthalpy.from_numpy(np.asarray(d["h"], np.float32))
        particles.state.T.from_numpy(np.asarray(d["T"], np.float32))
        particles.state.contact_age.from_numpy(np.asarray(d["tc"], np.float32) if "tc" in d
                              else np.zeros(self.n, np.float32))
        particles.attrs.m.from_numpy(np.asarray(d["m"], np.float32))
        particles.attrs.kind.from_numpy(np.asarray(d["kind"], np.int32))
        particles.attrs.obj.from_numpy(np.asarray(d["obj"], np.int32))
        particles.attrs.flags.from_numpy(np.asarray(d["flags"], np.int32))
        if "body" in d:
            particles.attrs.body.from_numpy(np.asarray(d["body"], np.int32))
        if self.rigid is not None:
            # bodies follow from the particles' rigid velocities; new pieces continue
            # the body indices where the checkpointed run left them
            self.rigid.reset(int(d.get("next_body_id", -1)), d.get("body_q"))
        self.time = float(d["time"])
        self.frame = int(d["frame"])
        self.steps = int(d["steps"])
        self.dt = float(d["dt"])
        limit = int(d.get("dt_limit", -1))
        self.dt_why = LIMIT_NAMES[limit] if 0 <= limit < len(LIMIT_NAMES) else "first step"
        self.initial_ice_mass = float(d["initial_ice_mass"])
        self.refresh_due = True
        if self.heat is not None:
            self.heat.restart_air_clock()

    # -- diagnostics -------------------------------------------------------------------
    def mean_neighbors(self) -> float:
        """Mean neighbour-list length of moving particles at the last step (j = i included)."""
        counts = self.grid.nbr_count.to_numpy()
        kind = self.particles.attrs.kind.to_numpy()
        moving = (kind == KIND_WATER) | (kind == KIND_AIR)
        return float(counts[moving].mean()) if moving.any() else 0.0

    @ti.kernel
    def _reduce(self):
        """Sums per kind and block of REDUCE_BLOCK particles into _reduce_out (cleared
        before), each block summed in particle order by one thread, so the totals do not
        depend on thread timing; f64 where the backend has f64 (runtime.has_f64_atomics),
        else f32."""
        for blk in range(self._n_blocks):
            for i in range(blk * REDUCE_BLOCK, ti.min((blk + 1) * REDUCE_BLOCK, self.n)):
                k = self.particles.attrs.kind[i]
                if self.particles.attrs.obj[i] >= 0:
                    m = ti.cast(self.particles.attrs.m[i] * self.materials.thermal_mass_factor[k],
                                self._acc_type)  # physical mass
                    v = self.particles.state.v[i]
                    h = self.particles.state.enthalpy[i]
                    self._reduce_out[blk, k, 0] += 1.0
                    self._reduce_out[blk, k, 1] += m
                    self._reduce_out[blk, k, 2] += 0.5 * m * ti.cast(v.dot(v), self._acc_type)
                    self._reduce_out[blk, k, 3] += m * ti.cast(h, self._acc_type)
                    self._reduce_out[blk, k, 4] += ti.cast(self.particles.state.T[i], self._acc_type)
                    if k == KIND_ICE:  # the part of an ice particle not yet melted
                        left = self.model.thermal.phase.unmelted(h)
                        self._reduce_out[blk, k, 5] += m * ti.cast(left, self._acc_type)

    def diagnostics(self) -> dict:
        """Per kind (walls excluded): counts, mass (kg), mean temperature (degC); kinetic
        energy (J) of the fluids, thermal energy (J, enthalpy from ice at the melting
        point, walls and fixed-temperature solids included), melted fraction of the ice
        present at the start (by mass, partial melting counted); the last frame's steps
        by the limit that set their dt (``dt_limited_by``: cfl, force, viscous, heat,
        max_dt, frame end, first step)."""
        self._reduce_out.fill(0)
        self._reduce()
        blocks = self._reduce_out.to_numpy().astype(np.float64)
        r = np.zeros(blocks.shape[1:])
        for b in blocks:   # in block order: the same totals run after run
            r += b
        counts = {k: int(r[i, 0]) for i, k in enumerate(KIND_NAMES)}
        mass = {k: float(r[i, 1]) for i, k in enumerate(KIND_NAMES)}
        fluid = [i for i, k in enumerate(KIND_NAMES) if k in ("water", "air")]
        melted = (1.0 - r[KIND_ICE, 5] / self.initial_ice_mass) if self.initial_ice_mass > 0 else 0.0
        return {
            "counts": counts,
            "mass": mass,
            "total_mass": float(sum(mass[k] for k in KIND_NAMES if k != "solid")),
            "kinetic_energy": float(sum(r[i, 2] for i in fluid)),
            "thermal_energy": float(r[:, 3].sum()),
            "mean_temperature": {k: (float(r[i, 4] / r[i, 0]) if r[i, 0] > 0 else None)
                                 for i, k in enumerate(KIND_NAMES)},
            "melted_fraction": float(melted),
            "dt_limited_by": dict(self.dt_limited_by),
            **self._body_diagnostics(),
        }

    def _body_diagnostics(self) -> dict:
        """With rigid ice: number of bodies, their indices (kept for life, a split's
        largest piece keeps its body's) and their centres of mass (m)."""
        if self.rigid is None:
            return {}
        m, com, _, _ = self.rigid.bodies()
        return {"bodies": int(len(m)), "body_ids": self.rigid.ids().tolist(),
                "body_positions": com.astype(float).tolist()}
