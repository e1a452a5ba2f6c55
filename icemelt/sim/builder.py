"""The model builder: from a validated scene to everything the solver allocates.

:class:`ModelBuilder` (after Warp's ``ModelBuilder``) loads and transforms each mesh
once, lays the particle lattice, checks memory before anything is allocated, and fixes
the constants: SPH parameters, the per-kind :class:`~icemelt.sim.materials.MaterialTable`,
heat and rigid-contact parameters and the first time step. :meth:`ModelBuilder.finalize`
returns a :class:`Model` (numpy arrays and frozen parameters, no Taichi fields);
:class:`icemelt.sim.solver.Simulation` turns it into fields once.

The lattice point of integer index (i, j, k) sits at lo + s (i + 0.5, j + 0.5, k + 0.5),
lo the domain's lower corner and s the spacing. The domain interior holds indices
0 .. n_d - 1 per axis with n_d = floor((hi - lo) / s); a domain edge that is not a
whole number of spacings is rounded down (and logged). Domain walls are
``wall_layers`` lattice layers just outside the interior, enough to give fluid
particles at the wall a full kernel support.

Where sources overlap, the first source wins in this order: solid objects, ice
objects, water objects, air objects, water blocks (then scene order inside each
group); with ``air.enabled`` every lattice point left over becomes air at the
ambient temperature. Parts of objects outside the domain interior are cut off.
"""
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Tuple, Union

import numpy as np

from icemelt import runtime
from icemelt.geometry.lattice import Lattice, block_indices, make_lattice, wall_indices
from icemelt.sim.limits import (available_memory_bytes, gib, lattice_points, memory_estimate_bytes,
                            overlaps_domain, surface_bytes, voxelize_bytes, warn_emitters)
from icemelt.sim.materials import HeatDiffusivity, MaterialTable, heat_capacities
from icemelt.sim.scene_constants import (air_diffusivity, air_reference_density, rest_density,
                                         sound_speed_default)
from icemelt.core.neighbors import NEIGHBOR_SKIN, candidate_capacity, neighbor_capacity
from icemelt.core.phase import PhaseModel
from icemelt.rigid.contact import RigidParams, damping_ratio, default_stiffness
from icemelt.sph.kernels import lattice_kernel_sum
from icemelt.sph.wcsph import SPHParams
from icemelt.core.state import (FLAG_FIXED_T, FLAG_INSULATED, KIND_AIR,
                           KIND_BY_NAME, KIND_ICE, KIND_NAMES, KIND_SOLID, KIND_WATER,
                           ParticleArrays)
from icemelt.core.terms import TermContext
from icemelt.thermal.heat import ThermalParams
from icemelt.core.timestep import step_limits
from icemelt.geometry.meshio import load_mesh
from icemelt.geometry.primitives import primitive_mesh, transform_mesh
from icemelt.geometry.voxelize import voxelize
from icemelt.scene.load import SceneError

log = logging.getLogger(__name__)

_PRIORITY = {"solid": 0, "ice": 1, "water": 2, "air": 3}
#: Grid cells per support radius: 2 walks 25 rows of 5 cells (125 candidate lattice
#: sites), 1 walks 9 rows of 3 cells (216 sites).
CELLS_PER_H = 2


def neighbor_skin(scene) -> float:
    """The neighbour-list skin (fraction of h) for ``scene``: none with sph.frozen,
    whose particles never move (the grid is then sorted every step, as without a skin)."""
    return 0.0 if scene.sph.frozen else NEIGHBOR_SKIN


@dataclass
class BuiltScene:
    """Particles of a scene plus what the solver and the logs need to know about them."""

    particles: ParticleArrays
    lattice: Lattice
    object_names: List[str]
    counts: Dict[str, int] = field(default_factory=dict)
    n_wall: int = 0
    overlaps: List["Overlap"] = field(default_factory=list)

    @property
    def n(self) -> int:
        return self.particles.n


#: Logger of the overlap warnings (``--strict`` makes them errors and silences it).
OVERLAP_LOGGER = "icemelt.overlaps"


@dataclass(frozen=True)
class Overlap:
    """Two sources of particles that claim the same lattice points: ``loser`` (a
    source of ``of`` points) gives ``lost`` of them to ``winner``, which keeps all of
    its own (solids win over ice, water objects, air objects and water blocks, in that
    order). Two objects overlapping is logged as a warning on the ``icemelt.overlaps``
    logger; an object in a water block (the way to put ice in a pool: it displaces
    the water) only at INFO."""

    winner: str
    loser: str
    lost: int
    of: int
    in_water_block: bool = False  # the loser is a water block

    def describe(self) -> str:
        if self.in_water_block:
            return (f"{self.winner} displaces {self.lost} of the {self.of} particles of "
                    f"{self.loser}")
        return (f"{self.loser} overlaps {self.winner}: {self.loser} loses {self.lost} of its "
                f"{self.of} particles there, {self.winner} none (solids win over ice, water "
                f"objects, air objects and water blocks)")


@dataclass
class Model:
    """Everything decided before any simulation field is allocated.

    ``built`` holds the particles (numpy), ``params`` the SPH constants, ``materials``
    the per-kind table, ``dt0`` the first time step (s), ``neighbor_skin`` the
    neighbour-list skin (fraction of h, :func:`neighbor_skin`), ``memory_bytes`` the
    estimated device memory, ``object_meshes`` every scene object's world mesh
    (trimesh.Trimesh, in scene order; the renderer takes the solids from here).
    """

    built: BuiltScene
    params: SPHParams
    materials: MaterialTable
    thermal: ThermalParams
    wall_layers: int
    dt0: float
    alpha_heat: Union[HeatDiffusivity, float]   # alpha(dt) of the heat limit, 0 without heat
    memory_bytes: int
    grid_cells: int
    neighbor_skin: float = 0.0
    rigid: Optional[RigidParams] = None
    object_meshes: Tuple = ()


def object_mesh(obj, mesh_path: Optional[Path]):
    """The object's triangle mesh in world coordinates (trimesh.Trimesh)."""

    mesh = load_mesh(mesh_path) if obj.mesh is not None else primitive_mesh(obj.primitive)
    return transform_mesh(mesh, obj.scale, obj.rotation, obj.position)


def object_meshes(loaded) -> List:
    """World meshes of every object of ``loaded``, in scene order (each file read once)."""
    return [object_mesh(o, p) for o, p in zip(loaded.scene.objects, loaded.mesh_paths())]


class ModelBuilder:
    """Builds the :class:`Model` of one LoadedScene; each mesh is loaded once."""

    def __init__(self, loaded):
        self.loaded = loaded
        self.scene = loaded.scene
        self._meshes: Optional[List] = None

    @property
    def meshes(self) -> List:
        """World meshes of the scene's objects, loaded on first use."""
        if self._meshes is None:
            self._meshes = object_meshes(self.loaded)
        return self._meshes

    def particle_upper_bound(self, wall_layers: int) -> int:
        """Most particles the scene can have, from bounding boxes only (no voxelization):
        walls exactly, the whole interior with air, else the objects' bounding boxes and
        the water blocks (each clipped to the domain)."""
        # Python ints throughout: a large domain overflows int64 products.
        scene = self.scene
        lat = make_lattice(scene, wall_layers)
        interior = math.prod(int(d) for d in lat.dims)
        walls = math.prod(int(d) + 2 * wall_layers for d in lat.dims) - interior
        if scene.air.enabled:
            return interior + walls
        total = 0
        boxes = [(wb.lo, wb.hi) for wb in scene.water_blocks]
        boxes += [tuple(m.bounds) for m in self.meshes]
        lo_d = lat.origin
        hi_d = lat.inner_hi
        for lo, hi in boxes:
            ext = np.clip(np.minimum(hi, hi_d) - np.maximum(lo, lo_d), 0.0, None)
            total += lattice_points(ext, lat.spacing)
        return min(total, interior) + walls

    def check_memory(self, wall_layers: int, h: float) -> int:
        """Refuse, before allocating anything, a scene that will not fit in memory.

        Returns the estimated bytes; raises SceneError (one line, naming the file) when
        the estimate exceeds 90% of the memory the system has available.
        """

        scene = self.scene
        file = str(self.loaded.path)
        n = self.particle_upper_bound(wall_layers)
        ext = (np.asarray(scene.domain.hi) - np.asarray(scene.domain.lo)
               + 2 * wall_layers * scene.spacing)
        skin = neighbor_skin(scene)
        cells = math.prod(int(c) + 2 for c in np.ceil(ext / (h * (1.0 + skin) / CELLS_PER_H)))
        lists = (neighbor_capacity(h / scene.spacing),
                 candidate_capacity(h / scene.spacing, skin))
        # device fields, plus the host-side set-up arrays (about 100 bytes per particle)
        need = memory_estimate_bytes(n, cells, *lists) + 100 * n
        # host memory of a step of set-up or output: voxelizing, one frame's surfaces
        extra = max(voxelize_bytes(scene, self.meshes, file), surface_bytes(scene, file))
        have = available_memory_bytes()
        if have and need + extra > 0.9 * have:
            raise SceneError(file, "spacing",
                             f"the scene needs about {gib(need + extra)} GiB ({n} particles at "
                             f"spacing {scene.spacing:g} m) but only {have / 2**30:.1f} GiB is "
                             f"available; use a larger spacing or a smaller domain")
        return need

    def finalize(self) -> Model:
        """Voxelize the scene and fix every constant; allocates no fields."""
        runtime.ensure()
        scene = self.scene
        s = float(scene.spacing)
        h = s * float(scene.sph.smoothing_ratio)
        wall_layers = int(math.ceil(h / s - 1e-9))
        self.check_memory(wall_layers, h)
        warn_emitters(scene)
        built = build_particles(self.loaded, s ** 3, wall_layers, meshes=self.meshes)
        lat = built.lattice
        c0 = float(scene.sph.sound_speed or sound_speed_default(scene, built))
        mats = MaterialTable.from_scene(scene, c0)
        interface = built.counts["air"] > 0 and scene.air.interface == "penetration"
        thermal = ThermalParams(
            enabled=bool(scene.heat.enabled), phase=PhaseModel.of_scene(scene),
            air_theta=float(scene.air.theta), rigid_ice=rigid_on(scene),
            interface=interface, spacing=s, air_alpha=air_diffusivity(scene))
        thermal = thermal.with_air_clock(built.counts["air"] > 0)
        if thermal.enabled:
            thermal = thermal.with_terms(TermContext(scene=scene, h=h, meshes=tuple(self.meshes),
                                                     materials=mats, rigid=rigid_on(scene)))
        gather_static = thermal.enabled or rigid_on(scene)   # lists for objects too
        params = SPHParams(
            spacing=s, h=h, kappa=1.0 / (s ** 3 * lattice_kernel_sum(s, h)), sound_speed=c0,
            gravity=tuple(float(g) for g in scene.gravity),
            clamp_negative_pressure=bool(scene.sph.clamp_negative_pressure),
            box_lo=tuple(float(c) for c in lat.origin),
            box_hi=tuple(float(c) for c in lat.inner_hi), air_theta=float(scene.air.theta),
            buoyancy_sigma=float(scene.air.buoyancy_sigma),
            buoyancy_t_max=float(scene.air.buoyancy_t_max),
            gather_static=gather_static, rigid=rigid_on(scene),
            air_force_scale=1.0 / float(scene.air.mass_scale),
            air_reference_density=air_reference_density(scene),
            air_reference_temperature=float(scene.air.temperature),
            listless_objects=not gather_static and bool(
                ((built.particles.obj >= 0) & np.isin(built.particles.kind, (KIND_SOLID, KIND_ICE))).any()))
        rigid = rigid_params(scene, mats.rest_density[KIND_ICE] * s ** 3, params.box_lo,
                             params.box_hi) if rigid_on(scene) else None
        pad = wall_layers * s
        skin = neighbor_skin(scene)
        dims = np.ceil((lat.inner_hi - lat.origin + 2 * pad) / (h * (1.0 + skin) / CELLS_PER_H)) + 2
        cells = int(np.prod(dims))
        lists = (neighbor_capacity(h / s), candidate_capacity(h / s, skin))
        kinds = [k for k, name in enumerate(KIND_NAMES) if built.counts[name] > 0]
        if scene.domain.wall_temperature is not None and KIND_SOLID not in kinds:
            kinds.append(KIND_SOLID)
        alpha_heat = (HeatDiffusivity(mats, tuple(kinds), thermal.interface, s,
                                      air_diffusivity(scene)) if thermal.enabled else 0.0)
        limits = step_limits(params, mats, scene, alpha_heat,
                             a_max=float(np.linalg.norm(scene.gravity)),
                             v_max=float(np.max(np.linalg.norm(built.particles.v, axis=1))),
                             rigid=rigid, terms=thermal.term_limits())
        return Model(built=built, params=params, materials=mats, thermal=thermal,
                     wall_layers=wall_layers, dt0=limits.dt, alpha_heat=alpha_heat,
                     memory_bytes=memory_estimate_bytes(built.n, cells, *lists),
                     grid_cells=cells, neighbor_skin=skin,
                     rigid=rigid, object_meshes=tuple(self.meshes))


def build_model(loaded) -> Model:
    """``ModelBuilder(loaded).finalize()``: the scene voxelized, every constant fixed."""
    return ModelBuilder(loaded).finalize()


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


def build_particles(loaded, mass_volume: float, wall_layers: int, meshes=None) -> BuiltScene:
    """Voxelize every source of ``loaded`` (a LoadedScene), fill air, lay the walls.

    ``mass_volume`` is the volume (m^3) that one particle's mass represents:
    m = rest_density(kind) * mass_volume, with air at its own temperature (eq. 5)
    and ``air.mass_scale`` times heavier. Initial enthalpies follow each source's
    temperature (see :mod:`icemelt.core.phase`). ``meshes``: the objects' world
    meshes (:func:`object_meshes`), loaded here when not given.
    """
    scene = loaded.scene
    lat = make_lattice(scene, wall_layers)
    if meshes is None:
        meshes = object_meshes(loaded)
    names = [o.name or f"object{i}" for i, o in enumerate(scene.objects)]
    names += [f"water_block{b}" for b in range(len(scene.water_blocks))]
    air_fill_id = len(names)
    names.append("air")


    sources = []  # (priority, obj id, idx, kind, velocity, temperature, flags)
    for i, o in enumerate(scene.objects):
        idx = voxelize(meshes[i], lat.spacing, lat.origin)
        keep = lat.inside(idx)
        if not keep.all():
            log.warning("object %s: %d of %d particles lie outside the domain and are dropped",
                        names[i], int((~keep).sum()), len(idx))
        idx = idx[keep]
        if len(idx) == 0:
            log.warning("object %s has no particle inside the domain at spacing %g",
                        names[i], lat.spacing)
        flags = (FLAG_FIXED_T if o.fixed_temperature else 0) | (FLAG_INSULATED if o.insulated else 0)
        sources.append((_PRIORITY[o.kind], i, idx, KIND_BY_NAME[o.kind], o.velocity,
                        o.temperature, flags))
    for b, wb in enumerate(scene.water_blocks):
        idx = block_indices(lat, wb.lo, wb.hi)
        if len(idx) == 0:
            where = ("lies wholly outside the domain" if not overlaps_domain(scene, wb.lo, wb.hi)
                     else f"holds no lattice point at spacing {lat.spacing:g} m")
            log.warning("water_blocks[%d] %s; it adds no water", b, where)
        oid = len(scene.objects) + b
        sources.append((4, oid, idx, KIND_WATER, wb.velocity, wb.temperature, 0))
    sources.sort(key=lambda s: (s[0], s[1]))

    # the source that took each lattice point, -1 where none did yet
    owner = np.full(tuple(int(d) for d in lat.dims), -1,
                    dtype=np.int16 if len(names) < 2**15 else np.int32)
    parts, overlaps = [], []
    for _, oid, idx, kind, vel, temp, flags in sources:
        if len(idx) == 0:
            continue
        had = owner[idx[:, 0], idx[:, 1], idx[:, 2]]
        free = had < 0
        if not free.all():
            for winner, lost in zip(*np.unique(had[~free], return_counts=True)):
                ov = Overlap(winner=names[int(winner)], loser=names[oid], lost=int(lost),
                             of=int(len(idx)), in_water_block=oid >= len(scene.objects))
                overlaps.append(ov)
                logging.getLogger(OVERLAP_LOGGER).log(
                    logging.INFO if ov.in_water_block else logging.WARNING, "%s", ov.describe())
        idx = idx[free]
        owner[idx[:, 0], idx[:, 1], idx[:, 2]] = oid
        parts.append((idx, kind, oid, vel, temp, flags))
    if scene.air.enabled:
        idx = np.argwhere(owner < 0).astype(np.int32)
        parts.append((idx, KIND_AIR, air_fill_id, (0.0, 0.0, 0.0), scene.air.temperature, 0))

    walls = wall_indices(lat)
    if scene.domain.wall_temperature is None:
        parts.append((walls, KIND_SOLID, -1, (0.0, 0.0, 0.0), 0.0, FLAG_INSULATED))
    else:
        parts.append((walls, KIND_SOLID, -1, (0.0, 0.0, 0.0), scene.domain.wall_temperature,
                      FLAG_FIXED_T))

    idx = np.concatenate([p[0] for p in parts])
    rep = lambda col, dtype: np.concatenate(  # noqa: E731  one value per source, repeated
        [np.full(len(p[0]), p[col], dtype) for p in parts])
    kind = rep(1, np.int32)
    T = rep(4, np.float32)
    c = np.array(heat_capacities(scene))
    rest = np.array([rest_density(scene, k) for k in range(len(KIND_NAMES))], np.float64)
    rest[KIND_AIR] *= scene.air.mass_scale
    rho0 = rest[kind]
    air = kind == KIND_AIR
    rho0[air] = rho0[air] / (1.0 + T[air].astype(np.float64) * scene.air.theta)
    ice = kind == KIND_ICE
    tm = scene.heat.melting_point
    if np.any(T[ice] > tm):
        log.warning("ice above the melting point (%g degC) starts at %g degC", tm, tm)
        T[ice] = np.minimum(T[ice], tm)
    arrays = ParticleArrays(
        x=lat.points(idx),
        v=np.concatenate([np.tile(np.asarray(p[3], np.float32), (len(p[0]), 1)) for p in parts]),
        m=(rho0 * mass_volume).astype(np.float32), kind=kind, obj=rep(2, np.int32),
        h=PhaseModel.of_scene(scene).enthalpy(kind, T, c), T=T, flags=rep(5, np.int32))
    counts = {name: int((kind == k).sum()) for k, name in enumerate(KIND_NAMES)}
    counts["wall"] = int(len(walls))
    counts["solid"] -= counts["wall"]
    return BuiltScene(particles=arrays, lattice=lat, object_names=names, counts=counts,
                      n_wall=int(len(walls)), overlaps=overlaps)
