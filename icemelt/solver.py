"""Simulation: owns the particle state and runs the stages of DESIGN.md section 3.

One step, always in this order:
  1. neighbours  grid keys, counting sort, reorder particle arrays by cell
  2. density     rho, V and p of every particle (eq. 2 / eq. 4 equations of state),
                 then the boundary particles' pressure from the fluid next to them
  3. forces      pressure (eq. 2), pair-mean viscosity (eq. 3), gravity, air buoyancy (eq. 6)
  4. heat        conduction between all kinds (eq. 1, Cleary & Monaghan 1999), emitters
  5. phase       enthalpy -> temperature; ice that absorbed its latent heat becomes water
  6. rigid       (rigid.enabled) melted particles leave their bodies, bodies split into
                 connected pieces, force and torque per body (fluid, gravity, contacts),
                 integrate the bodies and place their particles
  7. integrate   symplectic Euler for fluid particles, domain backstop
  8. dt          next step from the CFL, force, viscosity, heat-diffusion and contact limits
With sph.frozen only 1, 2 (for the neighbour lists), 4, 5 and 8 run.
"""
import logging
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
import taichi as ti

from icemelt import runtime
from icemelt.neighbors import NeighborGrid
from icemelt.scene.build import (BuiltScene, available_memory_bytes, build_particles,
                                 memory_estimate_bytes, particle_upper_bound,
                                 sound_speed_default)
from icemelt.sph.kernels import lattice_kernel_sum
from icemelt.sph.viscosity import effective_viscosity
from icemelt.sph.wcsph import SPHParams, WCSPH
from icemelt.emitters import Emitters
from icemelt.rigid.bodies import RigidBodies
from icemelt.rigid.contact import RigidParams, damping_ratio, default_stiffness
from icemelt.state import KIND_AIR, KIND_ICE, KIND_NAMES, KIND_SOLID, KIND_WATER, Particles
from icemelt.thermal.heat import HeatSolver, ThermalParams
from icemelt.timing import StageTimers

log = logging.getLogger(__name__)

#: Grid cells per support radius: 2 walks 25 rows of 5 cells (125 candidate lattice
#: sites), 1 walks 9 rows of 3 cells (216 sites).
CELLS_PER_H = 2
#: Heat-diffusion step limit dt <= HEAT_DT_COEFF s^2 / alpha. The explicit conduction
#: scheme's fastest (checkerboard) mode on the lattice decays at 5.8 alpha / s^2, so
#: stability ends at 0.34; 0.25 keeps a margin.
HEAT_DT_COEFF = 0.25
#: Length of a particle's neighbour list; about 33 at rest with h = 2 spacings.
MAX_NEIGHBORS = 64


class SimulationBlowUp(RuntimeError):
    """The state went bad (NaN/inf, particles lost, dt collapsed)."""

    def __init__(self, message: str, stage: str, frame: int, n_bad: int):
        super().__init__(message)
        self.stage, self.frame, self.n_bad = stage, frame, n_bad


@dataclass
class Plan:
    """Everything decided before any simulation field is allocated.

    ``built`` holds the particles (numpy), ``params`` the SPH constants, ``dt0`` the
    first time step (s), ``memory_bytes`` the estimated device memory.
    """

    built: BuiltScene
    params: SPHParams
    thermal: ThermalParams
    wall_layers: int
    dt0: float
    alpha_heat: float
    memory_bytes: int
    grid_cells: int
    rigid: Optional[RigidParams] = None


def plan(loaded) -> Plan:
    """Voxelize ``loaded`` (a LoadedScene) and fix the SPH constants; allocates no fields."""
    runtime.ensure()
    scene = loaded.scene
    s = float(scene.spacing)
    h = s * float(scene.sph.smoothing_ratio)
    wall_layers = int(math.ceil(h / s - 1e-9))
    check_memory(loaded, wall_layers, h)
    built = build_particles(loaded, s ** 3, wall_layers)
    lat = built.lattice
    c0 = float(scene.sph.sound_speed or sound_speed_default(scene, built))
    mats = scene.materials
    scale = tuple(float(scene.air.mass_scale) if k == "air" else 1.0 for k in KIND_NAMES)
    rest = tuple(float(getattr(mats, k).density) * f for k, f in zip(KIND_NAMES, scale))
    alpha = float(scene.sph.artificial_viscosity)
    visc = tuple(effective_viscosity(getattr(mats, k).viscosity, r, alpha, c0, s)
                 for k, r in zip(KIND_NAMES, rest))
    thermal = ThermalParams(
        enabled=bool(scene.heat.enabled), latent_heat=float(scene.heat.latent_heat),
        melting_point=float(scene.heat.melting_point), refreezing=bool(scene.heat.refreezing),
        time_scale=float(scene.heat.time_scale),
        conductivity=tuple(float(getattr(mats, k).conductivity) for k in KIND_NAMES),
        heat_capacity=tuple(float(getattr(mats, k).heat_capacity) for k in KIND_NAMES),
        thermal_mass_factor=tuple(1.0 / f for f in scale), air_theta=float(scene.air.theta))
    params = SPHParams(
        spacing=s, h=h, kappa=1.0 / (s ** 3 * lattice_kernel_sum(s, h)), sound_speed=c0,
        rest_density=rest, viscosity=visc, gravity=tuple(float(g) for g in scene.gravity),
        clamp_negative_pressure=bool(scene.sph.clamp_negative_pressure),
        box_lo=tuple(float(c) for c in lat.origin),
        box_hi=tuple(float(c) for c in lat.inner_hi), air_theta=float(scene.air.theta),
        buoyancy_sigma=float(scene.air.buoyancy_sigma),
        buoyancy_t_max=float(scene.air.buoyancy_t_max),
        gather_static=thermal.enabled or rigid_on(scene), rigid=rigid_on(scene))
    rigid = rigid_params(scene, rest[KIND_ICE] * s ** 3, params.box_lo,
                         params.box_hi) if rigid_on(scene) else None
    pad = wall_layers * s
    dims = np.ceil((lat.inner_hi - lat.origin + 2 * pad) / h) + 2
    cells = int(np.prod(dims))
    kinds = [k for k, name in enumerate(KIND_NAMES) if built.counts[name] > 0]
    if scene.domain.wall_temperature is not None and KIND_SOLID not in kinds:
        kinds.append(KIND_SOLID)
    alpha_heat = thermal.diffusivity_limit(rest, kinds) * thermal.time_scale if thermal.enabled else 0.0
    limits = step_limits(params, scene, alpha_heat, a_max=float(np.linalg.norm(scene.gravity)),
                         v_max=float(np.max(np.linalg.norm(built.particles.v, axis=1))),
                         rigid=rigid)
    return Plan(built=built, params=params, thermal=thermal, wall_layers=wall_layers,
                dt0=limits.dt, alpha_heat=alpha_heat,
                memory_bytes=memory_estimate_bytes(built.n, cells), grid_cells=cells,
                rigid=rigid)


def rigid_on(scene) -> bool:
    """Whether ice moves as rigid bodies (rigid.enabled and the particles move)."""
    return bool(scene.rigid.enabled) and not scene.sph.frozen


def rigid_params(scene, m_particle: float, box_lo, box_hi) -> RigidParams:
    """Contact constants of ``scene.rigid`` for ice particles of mass ``m_particle`` (kg);
    box_lo, box_hi: inner faces of the domain walls (m)."""
    r = scene.rigid
    s = float(scene.spacing)
    k = float(r.stiffness) if r.stiffness is not None else default_stiffness(
        m_particle, float(np.linalg.norm(scene.gravity)), s)
    return RigidParams(diameter=s, stiffness=k, zeta=damping_ratio(float(r.restitution)),
                       mu_solid=float(r.friction_solid), mu_ice=float(r.friction_ice),
                       split_every=int(r.split_every), m_particle=float(m_particle),
                       box_lo=tuple(box_lo), box_hi=tuple(box_hi))


def check_memory(loaded, wall_layers: int, h: float) -> int:
    """Refuse, before allocating anything, a scene that will not fit in memory.

    Returns the estimated bytes; raises SceneError (one line, naming the file) when the
    estimate exceeds 90% of the memory the system has available.
    """
    from icemelt.scene.load import SceneError

    scene = loaded.scene
    n = particle_upper_bound(loaded, wall_layers)
    ext = np.asarray(scene.domain.hi) - np.asarray(scene.domain.lo) + 2 * wall_layers * scene.spacing
    cells = int(np.prod(np.ceil(ext / (h / CELLS_PER_H)) + 2))
    # device fields, plus the host-side set-up arrays (about 100 bytes per particle)
    need = memory_estimate_bytes(n, cells) + 100 * n
    have = available_memory_bytes()
    if have and need > 0.9 * have:
        raise SceneError(str(loaded.path), "spacing",
                         f"the scene needs about {need / 2**30:.1f} GiB ({n} particles at spacing "
                         f"{scene.spacing:g} m) but only {have / 2**30:.1f} GiB is available; "
                         f"use a larger spacing or a smaller domain")
    return need


@dataclass
class StepLimits:
    """Time-step limits (s): CFL (sound + flow), force, viscous, heat, rigid contact;
    ``dt`` the smallest."""

    cfl: float
    force: float
    viscous: float
    heat: float
    dt: float
    contact: float = math.inf


def step_limits(params: SPHParams, scene, alpha_heat: float, a_max: float, v_max: float,
                rigid: Optional[RigidParams] = None) -> StepLimits:
    """dt <= cfl s / (c0 + v_max), 0.25 sqrt(s / a_max), 0.125 s^2 / nu_max (Monaghan 1992;
    Morris et al. 1997), 0.25 s^2 / alpha (see HEAT_DT_COEFF) and time.max_dt, with s
    the spacing (= smoothing length) and alpha the largest pair diffusivity times
    heat.time_scale; with rigid ice also 0.1 sqrt(m_p / k) (contact springs).
    With sph.frozen only the heat limit and heat.max_dt apply."""
    s = params.spacing
    heat = HEAT_DT_COEFF * s * s / alpha_heat if alpha_heat > 0 else math.inf
    if scene.sph.frozen:
        return StepLimits(cfl=math.inf, force=math.inf, viscous=math.inf, heat=heat,
                          dt=min(scene.heat.max_dt, heat))
    nu = max(params.viscosity[k] / params.rest_density[k] for k in (KIND_WATER, KIND_AIR))
    cfl = scene.time.cfl * s / (params.sound_speed + v_max)
    force = 0.25 * math.sqrt(s / a_max) if a_max > 0 else math.inf
    viscous = 0.125 * s * s / nu if nu > 0 else math.inf
    contact = rigid.dt_limit if rigid is not None else math.inf
    return StepLimits(cfl=cfl, force=force, viscous=viscous, heat=heat, contact=contact,
                      dt=min(scene.time.max_dt, cfl, force, viscous, heat, contact))


@ti.data_oriented
class Simulation:
    """A scene's particles on Taichi and the step loop.

    ``Simulation(loaded)`` voxelizes the scene (see :func:`plan`); pass a ``plan`` made
    earlier to skip that. Taichi must be running (``runtime.init``); if it is not,
    the CPU backend is started.
    """

    def __init__(self, loaded, plan_: Optional[Plan] = None):
        runtime.ensure()
        if plan_ is None:
            plan_ = plan(loaded)
        self.loaded = loaded
        self.scene = loaded.scene
        self.plan = plan_
        self.built = plan_.built
        self.params = plan_.params
        self.wall_layers = plan_.wall_layers
        lat = self.built.lattice
        s = self.params.spacing
        self.n = self.built.n
        self.particles = Particles(self.built.particles)
        pad = self.wall_layers * s
        self.grid = NeighborGrid(lat.origin - pad, lat.inner_hi + pad, self.params.h, self.n,
                                 cells_per_h=CELLS_PER_H, max_neighbors=MAX_NEIGHBORS)
        self.heat = None
        self.emitters = None
        if plan_.thermal.enabled:
            self.heat = HeatSolver(self.particles, self.grid, self.params.h, plan_.thermal,
                                   self.params.rest_density)
        self.sph = WCSPH(self.particles, self.grid, self.params, heat=self.heat)
        self.rigid = None
        if plan_.rigid is not None:
            self.rigid = RigidBodies(self.particles, self.grid, plan_.rigid,
                                     n_ice=self.built.counts["ice"])
        if self.heat is not None:
            if self.scene.emitters:
                self.emitters = Emitters(
                    self.particles, self.heat, self.scene.emitters,
                    air_c=float(self.scene.materials.air.heat_capacity),
                    melting_point=plan_.thermal.melting_point, time_scale=plan_.thermal.time_scale)
        self._tmf = ti.field(ti.f32, len(KIND_NAMES))
        for k, f in enumerate(plan_.thermal.thermal_mass_factor):
            self._tmf[k] = f
        p0 = self.built.particles
        ice = p0.kind == KIND_ICE
        self.initial_ice_mass = float(p0.m[ice].astype(np.float64).sum())
        self._reduce_out = ti.field(ti.f64, (len(KIND_NAMES), 6))
        self.time = 0.0
        self.frame = 0
        self.steps = 0
        self.timers = StageTimers(sync=ti.sync)
        self.dt = plan_.dt0
        self.limits = None
        log.info("simulation: %d particles (%s), h=%.4g m, c0=%.3g m/s, dt=%.3g s", self.n,
                 self.built.counts, self.params.h, self.params.sound_speed, self.dt)

    # -- stages ------------------------------------------------------------------------
    def _neighbors(self):
        x = self.particles.state.x
        self.grid.build(x, self.n)
        fields, scratch = self.particles.reordered
        self.grid.reorder(fields, scratch, self.n)

    def _heat(self, dt: float):
        self.heat.conduct(self.n, dt)
        if self.emitters is not None:
            self.emitters.set_time(self.time)
            self.emitters.apply(self.n, dt)

    def _next_dt(self, a_max: float, v_max: float) -> float:
        self.limits = step_limits(self.params, self.scene, self.plan.alpha_heat, a_max, v_max,
                                  rigid=self.plan.rigid)
        return self.limits.dt

    def step(self, dt: Optional[float] = None) -> float:
        """Advance one step of ``dt`` (default: the adaptive dt). Returns the dt used."""
        dt = float(self.dt if dt is None else dt)
        T = self.timers
        moving = not self.scene.sph.frozen
        T.run("neighbors", self._neighbors)
        T.run("density", self.sph.density_pressure, self.n)
        if moving:
            T.run("boundary", self.sph.boundary_pressure, self.n)
            T.run("forces", self.sph.forces, self.n)
        if self.heat is not None:
            T.run("heat", self._heat, dt)
            T.run("phase", self.heat.change_phase, self.n)
            n_bad = int(self.heat.n_bad[None])
            if n_bad:
                raise SimulationBlowUp(
                    f"blow-up in stage 'phase' at frame {self.frame}, step {self.steps + 1}: "
                    f"{n_bad} particles with a NaN/inf enthalpy", "phase", self.frame, n_bad)
        if self.rigid is not None:
            T.run("rigid", self.rigid.step, self.n, dt)
        if moving:
            T.run("integrate", self.sph.integrate, self.n, dt)
            a_max, v_max, n_bad = self.sph.read_stats()
            if self.rigid is not None:
                v_rigid, bad_rigid, escaped = self.rigid.read_stats()
                v_max, n_bad = max(v_max, v_rigid), n_bad + bad_rigid
                if escaped and not n_bad:
                    raise SimulationBlowUp(
                        f"blow-up in stage 'rigid' at frame {self.frame}, step {self.steps + 1}: "
                        f"{escaped} ice particles left the domain (a rigid body passed "
                        f"through a wall)", "rigid", self.frame, escaped)
        else:
            a_max, v_max, n_bad = 0.0, 0.0, 0
        self.time += dt
        self.steps += 1
        if n_bad:
            raise SimulationBlowUp(
                f"blow-up in stage 'integrate' at frame {self.frame}, step {self.steps}: "
                f"{n_bad} particles with NaN/inf position or velocity", "integrate", self.frame, n_bad)
        self.dt = self._next_dt(a_max=a_max, v_max=v_max)
        if self.dt < self.scene.time.min_dt:
            raise SimulationBlowUp(
                f"blow-up at frame {self.frame}, step {self.steps}: time step {self.dt:.3g} s fell "
                f"below time.min_dt = {self.scene.time.min_dt:.3g} s (max |a| = {a_max:.3g} m/s^2)",
                "dt", self.frame, 0)
        return dt

    def advance_frame(self) -> int:
        """Step until the next output frame time; returns the number of steps taken."""
        t_end = (self.frame + 1) / self.scene.time.fps
        n = 0
        while self.time < t_end - 1e-12:
            remaining = t_end - self.time
            dt = self.dt
            if dt >= remaining:
                dt = remaining
            elif dt > 0.5 * remaining:
                dt = 0.5 * remaining  # two even steps instead of one sliver
            self.step(dt)
            n += 1
        self.time = t_end
        self.frame += 1
        overflow = int(self.grid.overflow[None])
        if overflow:
            raise SimulationBlowUp(
                f"blow-up at frame {self.frame}: {overflow} particle-steps had more than "
                f"{MAX_NEIGHBORS} neighbours (particles crushed together)", "neighbors",
                self.frame, overflow)
        return n

    # -- checkpoints -------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything needed to continue this run: per-particle arrays (model and state
        groups, in their current order) and the clock. numpy arrays and Python scalars.
        Rigid bodies are rebuilt from their particles on loading (their particles carry
        the rigid velocities, so the bodies' momenta are kept; body-frame offsets are
        recomputed)."""
        P = self.particles
        return {
            "x": P.state.x.to_numpy(), "v": P.state.v.to_numpy(), "h": P.state.h.to_numpy(),
            "T": P.state.T.to_numpy(), "m": P.model.m.to_numpy(), "kind": P.model.kind.to_numpy(),
            "obj": P.model.obj.to_numpy(), "flags": P.model.flags.to_numpy(),
            "body": P.model.body.to_numpy(),
            "time": float(self.time), "frame": int(self.frame), "steps": int(self.steps),
            "dt": float(self.dt), "initial_ice_mass": float(self.initial_ice_mass),
            **({"next_body_id": int(self.rigid.next_id)} if self.rigid is not None else {}),
        }

    def load_state_dict(self, d: dict) -> None:
        """Restore :meth:`state_dict` output into this simulation (same scene, same n)."""
        if len(d["x"]) != self.n:
            raise ValueError(f"checkpoint has {len(d['x'])} particles, the scene {self.n}")
        P = self.particles
        P.state.x.from_numpy(np.asarray(d["x"], np.float32))
        P.state.v.from_numpy(np.asarray(d["v"], np.float32))
        P.state.h.from_numpy(np.asarray(d["h"], np.float32))
        P.state.T.from_numpy(np.asarray(d["T"], np.float32))
        P.model.m.from_numpy(np.asarray(d["m"], np.float32))
        P.model.kind.from_numpy(np.asarray(d["kind"], np.int32))
        P.model.obj.from_numpy(np.asarray(d["obj"], np.int32))
        P.model.flags.from_numpy(np.asarray(d["flags"], np.int32))
        if "body" in d:
            P.model.body.from_numpy(np.asarray(d["body"], np.int32))
        if self.rigid is not None:
            # bodies follow from the particles' rigid velocities; new pieces continue
            # the body indices where the checkpointed run left them
            self.rigid.reset(int(d.get("next_body_id", -1)))
        self.time = float(d["time"])
        self.frame = int(d["frame"])
        self.steps = int(d["steps"])
        self.dt = float(d["dt"])
        self.initial_ice_mass = float(d["initial_ice_mass"])

    # -- diagnostics -------------------------------------------------------------------
    def mean_neighbors(self) -> float:
        """Mean neighbour-list length of moving particles at the last step (j = i included)."""
        counts = self.grid.nbr_count.to_numpy()
        kind = self.particles.model.kind.to_numpy()
        moving = (kind == KIND_WATER) | (kind == KIND_AIR)
        return float(counts[moving].mean()) if moving.any() else 0.0

    @ti.kernel
    def _reduce(self):
        for k, c in self._reduce_out:
            self._reduce_out[k, c] = 0.0
        L = self.plan.thermal.latent_heat
        for i in range(self.n):
            k = self.particles.model.kind[i]
            if self.particles.model.obj[i] >= 0:
                m = ti.cast(self.particles.model.m[i] * self._tmf[k], ti.f64)  # physical mass
                v = self.particles.state.v[i]
                h = self.particles.state.h[i]
                self._reduce_out[k, 0] += 1.0
                self._reduce_out[k, 1] += m
                self._reduce_out[k, 2] += 0.5 * m * ti.cast(v.dot(v), ti.f64)
                self._reduce_out[k, 3] += m * ti.cast(h, ti.f64)
                self._reduce_out[k, 4] += ti.cast(self.particles.state.T[i], ti.f64)
                if k == KIND_ICE:  # the part of an ice particle not yet melted
                    self._reduce_out[k, 5] += m * ti.cast(1.0 - ti.math.clamp(h / L, 0.0, 1.0), ti.f64)

    def diagnostics(self) -> dict:
        """Per kind (walls excluded): counts, mass (kg), mean temperature (degC); kinetic
        energy (J) of the fluids, thermal energy (J, enthalpy from ice at the melting
        point, walls and fixed-temperature solids included), melted fraction of the ice
        present at the start (by mass, partial melting counted)."""
        self._reduce()
        r = self._reduce_out.to_numpy()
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
