"""From a validated scene to particles on one lattice.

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
from typing import Dict, List, Optional

import numpy as np

from icemelt.state import (BYTES_PER_PARTICLE, FLAG_FIXED_T, FLAG_INSULATED, KIND_AIR,
                           KIND_BY_NAME, KIND_ICE, KIND_NAMES, KIND_SOLID, KIND_WATER,
                           ParticleArrays)
from icemelt.thermal.phase import enthalpy_np

log = logging.getLogger(__name__)

_PRIORITY = {"solid": 0, "ice": 1, "water": 2, "air": 3}


@dataclass
class Lattice:
    """The scene's particle lattice: origin (m), spacing (m), interior dims."""

    origin: np.ndarray
    spacing: float
    dims: np.ndarray
    wall_layers: int

    def points(self, idx: np.ndarray) -> np.ndarray:
        return (self.origin + self.spacing * (idx.astype(np.float64) + 0.5)).astype(np.float32)

    @property
    def inner_hi(self) -> np.ndarray:
        return self.origin + self.spacing * self.dims

    def inside(self, idx: np.ndarray) -> np.ndarray:
        return np.all((idx >= 0) & (idx < self.dims), axis=1)


@dataclass
class BuiltScene:
    """Particles of a scene plus what the solver and the logs need to know about them."""

    particles: ParticleArrays
    lattice: Lattice
    object_names: List[str]
    counts: Dict[str, int] = field(default_factory=dict)
    n_wall: int = 0

    @property
    def n(self) -> int:
        return self.particles.n


def make_lattice(scene, wall_layers: int) -> Lattice:
    lo = np.asarray(scene.domain.lo, dtype=np.float64)
    hi = np.asarray(scene.domain.hi, dtype=np.float64)
    s = float(scene.spacing)
    dims = np.floor((hi - lo) / s + 1e-6).astype(np.int64)
    snapped = lo + dims * s
    if np.any(np.abs(snapped - hi) > 1e-6 * max(1.0, float(np.max(np.abs(hi))))):
        log.info("domain.hi %s rounded down to %s (a whole number of spacings)",
                 tuple(hi), tuple(np.round(snapped, 9)))
    return Lattice(origin=lo, spacing=s, dims=dims, wall_layers=int(wall_layers))


def particle_upper_bound(loaded, wall_layers: int) -> int:
    """Most particles the scene can have, from bounding boxes only (no voxelization):
    walls exactly, the whole interior with air, else the objects' bounding boxes and the
    water blocks (each clipped to the domain)."""
    scene = loaded.scene
    lat = make_lattice(scene, wall_layers)
    interior = int(np.prod(lat.dims))
    walls = int(np.prod(lat.dims + 2 * wall_layers)) - interior
    if scene.air.enabled:
        return interior + walls
    total = 0
    boxes = [(wb.lo, wb.hi) for wb in scene.water_blocks]
    mesh_paths = loaded.mesh_paths()
    for o, path in zip(scene.objects, mesh_paths):
        boxes.append(tuple(object_mesh(o, path).bounds))
    lo_d = lat.origin
    hi_d = lat.inner_hi
    for lo, hi in boxes:
        ext = np.clip(np.minimum(hi, hi_d) - np.maximum(lo, lo_d), 0.0, None)
        total += int(np.prod(np.ceil(ext / lat.spacing) + 1))
    return min(total, interior) + walls


def available_memory_bytes() -> int:
    """Memory the system can still give (MemAvailable), or 0 when unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def wall_indices(lat: Lattice) -> np.ndarray:
    """Lattice indices of the wall layers around the interior, (M, 3) int32."""
    w = lat.wall_layers
    d = lat.dims
    out = []
    # slabs: full in x/y for z-walls, then y-walls without z-wall rows, then x-walls
    rng = [np.arange(-w, d[a] + w) for a in range(3)]
    for a in range(3):
        for side in (np.arange(-w, 0), np.arange(d[a], d[a] + w)):
            axes = []
            for b in range(3):
                if b == a:
                    axes.append(side)
                elif b < a:
                    axes.append(np.arange(0, d[b]))  # already covered by the lower-axis walls
                else:
                    axes.append(rng[b])
            g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
            out.append(g)
    return np.concatenate(out).astype(np.int32)


def _block_indices(lat: Lattice, lo, hi) -> np.ndarray:
    """Interior lattice indices whose points lie in the box [lo, hi)."""
    lo_i = np.ceil((np.asarray(lo) - lat.origin) / lat.spacing - 0.5 - 1e-9).astype(np.int64)
    hi_i = np.ceil((np.asarray(hi) - lat.origin) / lat.spacing - 0.5 - 1e-9).astype(np.int64)
    lo_i = np.maximum(lo_i, 0)
    hi_i = np.minimum(hi_i, lat.dims)
    if np.any(hi_i <= lo_i):
        return np.zeros((0, 3), np.int32)
    axes = [np.arange(lo_i[a], hi_i[a]) for a in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3).astype(np.int32)


def object_mesh(obj, mesh_path: Optional[Path]):
    """The object's triangle mesh in world coordinates (trimesh.Trimesh)."""
    from icemelt.geometry.meshio import load_mesh
    from icemelt.geometry.primitives import primitive_mesh, transform_mesh

    mesh = load_mesh(mesh_path) if obj.mesh is not None else primitive_mesh(obj.primitive)
    return transform_mesh(mesh, obj.scale, obj.rotation, obj.position)


def _object_indices(obj, mesh_path, lat: Lattice) -> np.ndarray:
    from icemelt.geometry.voxelize import voxelize

    idx = voxelize(object_mesh(obj, mesh_path), lat.spacing, lat.origin)
    return idx


def build_particles(loaded, mass_volume: float, wall_layers: int) -> BuiltScene:
    """Voxelize every source of ``loaded`` (a LoadedScene), fill air, lay the walls.

    ``mass_volume`` is the volume (m^3) that one particle's mass represents:
    m = rest_density(kind) * mass_volume, with air at its own temperature (eq. 5)
    and ``air.mass_scale`` times heavier. Initial enthalpies follow each source's
    temperature (see :mod:`icemelt.thermal.phase`).
    """
    scene = loaded.scene
    lat = make_lattice(scene, wall_layers)
    mesh_paths = loaded.mesh_paths()
    names = [o.name or f"object{i}" for i, o in enumerate(scene.objects)]
    names += [f"water_block{b}" for b in range(len(scene.water_blocks))]
    air_fill_id = len(names)
    names.append("air")

    sources = []  # (priority, obj id, idx, kind, velocity, temperature, flags)
    for i, o in enumerate(scene.objects):
        idx = _object_indices(o, mesh_paths[i], lat)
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
        idx = _block_indices(lat, wb.lo, wb.hi)
        oid = len(scene.objects) + b
        sources.append((4, oid, idx, KIND_WATER, wb.velocity, wb.temperature, 0))
    sources.sort(key=lambda s: (s[0], s[1]))

    taken = np.zeros(tuple(int(d) for d in lat.dims), dtype=bool)
    parts = []
    for _, oid, idx, kind, vel, temp, flags in sources:
        if len(idx) == 0:
            continue
        free = ~taken[idx[:, 0], idx[:, 1], idx[:, 2]]
        idx = idx[free]
        taken[idx[:, 0], idx[:, 1], idx[:, 2]] = True
        parts.append((idx, kind, oid, vel, temp, flags))
    if scene.air.enabled:
        idx = np.argwhere(~taken).astype(np.int32)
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
    mats = scene.materials
    c = np.array([getattr(mats, k).heat_capacity for k in KIND_NAMES])
    rest = np.array([_rest_density(scene, k) for k in range(len(KIND_NAMES))], np.float64)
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
        h=enthalpy_np(kind, T, c, scene.heat.latent_heat, tm), T=T, flags=rep(5, np.int32))
    counts = {name: int((kind == k).sum()) for k, name in enumerate(KIND_NAMES)}
    counts["wall"] = int(len(walls))
    counts["solid"] -= counts["wall"]
    return BuiltScene(particles=arrays, lattice=lat, object_names=names, counts=counts,
                      n_wall=int(len(walls)))


def _rest_density(scene, kind: int) -> float:
    return float(getattr(scene.materials, KIND_NAMES[kind]).density)


def memory_estimate_bytes(n_particles: int, n_cells: int) -> int:
    """Device memory of a simulation of ``n_particles`` on a grid of ``n_cells`` (bytes)."""
    return int(n_particles * BYTES_PER_PARTICLE + n_cells * 12 + (1 << 20))


def sound_speed_default(scene, built: BuiltScene) -> float:
    """10 sqrt(2 |g| H) with H the height of the highest fluid (water, or air when the
    scene has air) above the floor (m/s), and at least ten times the fastest initial
    speed (Monaghan 1994)."""
    g = float(np.linalg.norm(scene.gravity))
    p = built.particles
    water = (p.kind == KIND_WATER) | (p.kind == KIND_AIR)
    if g > 0:
        gdir = -np.asarray(scene.gravity, np.float64) / g
        floor = min(float(np.dot(c, gdir)) for c in _corners(scene))
        height = (float(np.max(p.x[water] @ gdir)) - floor + lattice_half(built)) if water.any() else 0.0
        c = 10.0 * math.sqrt(2.0 * g * max(height, built.lattice.spacing))
    else:
        c = 1.0
    vmax = float(np.max(np.linalg.norm(p.v, axis=1))) if p.n else 0.0
    return max(c, 10.0 * vmax, 1.0)


def lattice_half(built: BuiltScene) -> float:
    return 0.5 * built.lattice.spacing


def _corners(scene):
    lo, hi = scene.domain.lo, scene.domain.hi
    return [np.array([(lo, hi)[a][0], (lo, hi)[b][1], (lo, hi)[c][2]])
            for a in (0, 1) for b in (0, 1) for c in (0, 1)]
