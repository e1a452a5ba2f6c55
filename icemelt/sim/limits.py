"""Sizes checked before anything is allocated, and warnings about sources that add
nothing to a scene.

The model builder's memory guard (:meth:`icemelt.sim.builder.ModelBuilder.check_memory`)
adds these to its particle and grid estimate. Every count here is a Python int, so a
huge domain or a tiny spacing gives a huge number, never a wrapped int64.
"""
import logging
import math

import numpy as np

from icemelt.core import state
from icemelt.scene.errors import SceneError
from icemelt.surface.field import SUPPORT, grid_spacing_for

log = logging.getLogger(__name__)

#: Lattice points the voxelizer can hold in one object's bounding box (int32 indices).
VOXELIZE_MAX_POINTS = 2**31 - 1
#: Nodes of the marching-cubes grid (int32 indices).
SURFACE_MAX_NODES = 2**31 - 1
#: Host bytes per marching-cubes node: accumulator vec4 and value, float32, plus sorting.
SURFACE_BYTES_PER_NODE = 24
#: Host bytes per lattice point of an object's box while it is voxelized (two int32).
VOXELIZE_BYTES_PER_POINT = 8


def lattice_points(extent, spacing: float) -> int:
    """Lattice points of a box of edge lengths ``extent`` (m) at ``spacing`` (m)."""
    return math.prod(int(math.ceil(float(e) / spacing)) + 1 for e in extent)


def gib(n_bytes: int) -> str:
    """``n_bytes`` in GiB, as text."""
    return f"{n_bytes / 2**30:.1f}" if n_bytes < 2**70 else f"{n_bytes / 2**30:.3g}"


def voxelize_bytes(scene, meshes, file: str) -> int:
    """Most host memory voxelizing one of ``meshes`` (world meshes, m) takes (bytes);
    raises SceneError for an object too large for the voxelizer at the spacing."""

    most = 0
    for i, mesh in enumerate(meshes):
        pts = lattice_points(mesh.extents, scene.spacing)
        if pts > VOXELIZE_MAX_POINTS:
            raise SceneError(file, f"objects[{i}]", f"spans {pts:.3g} lattice points at spacing "
                             f"{scene.spacing:g} m, more than the voxelizer's "
                             f"{VOXELIZE_MAX_POINTS}; make it smaller or the spacing larger")
        most = max(most, VOXELIZE_BYTES_PER_POINT * pts)
    return most


def surface_bytes(scene, file: str) -> int:
    """Host memory of one frame's marching-cubes grid over the whole domain (bytes); 0
    when the run makes no surfaces (no path tracing, no mesh or USD export). Raises
    SceneError when the grid cannot be made at all (too many nodes)."""

    if scene.render.mode != "path" and not set(scene.output.export) & {"mesh-ply", "obj", "usd"}:
        return 0
    s = float(scene.spacing)
    cell = grid_spacing_for(s, scene.surface.grid_spacing)
    ext = (np.asarray(scene.domain.hi) - np.asarray(scene.domain.lo)
           + 2 * (SUPPORT * s + 1.5 * cell))
    nodes = lattice_points(ext, cell)
    if nodes > SURFACE_MAX_NODES:
        raise SceneError(file, "surface.grid_spacing",
                         f"a surface grid of cell {cell:g} m over the domain has {nodes:.3g} "
                         f"nodes, more than {SURFACE_MAX_NODES}; use a larger "
                         f"surface.grid_spacing")
    return SURFACE_BYTES_PER_NODE * nodes


def overlaps_domain(scene, lo, hi) -> bool:
    """Whether the box [lo, hi] (m) overlaps the domain."""
    return all(l < dh and h > dl for l, h, dl, dh in zip(lo, hi, scene.domain.lo, scene.domain.hi))


def warn_emitters(scene) -> None:
    """Log a warning for each emitter that can do nothing: a region wholly outside the
    domain, or no air to act on (air.enabled false)."""
    for i, em in enumerate(scene.emitters):
        name = em.name or f"emitter{i}"
        r = em.region
        if r.type == "box":
            lo, hi = r.lo, r.hi
        else:
            lo = tuple(c - r.radius for c in r.center)
            hi = tuple(c + r.radius for c in r.center)
        if not overlaps_domain(scene, lo, hi):
            log.warning("emitter %s: its region lies wholly outside the domain; it does nothing",
                        name)
        elif not scene.air.enabled:
            log.warning("emitter %s acts on air, but air.enabled is false: it does nothing", name)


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


def memory_estimate_bytes(n_particles: int, n_cells: int, max_neighbors: int = 64,
                          max_candidates: int = 0) -> int:
    """Device memory of a simulation of ``n_particles`` on a grid of ``n_cells`` with
    neighbour lists of ``max_neighbors`` entries and candidate lists of
    ``max_candidates`` (plus a position each; none without a skin) (bytes)."""
    lists = 4 * (int(max_neighbors) - 64) * n_particles  # state.BYTES_PER_PARTICLE has 64
    if max_candidates > 0:
        lists += (4 * int(max_candidates) + 12) * n_particles
    return int(n_particles * state.BYTES_PER_PARTICLE + lists + n_cells * 12 + (1 << 20))


#: Resident memory of Python, numpy, Taichi and LLVM with the simulation's kernels
#: compiled, on the CPU backend (measured 210-230 MB on scenes of a few hundred
#: particles; docs/performance.md, "Cold start").
RUNTIME_BYTES = 230 * 2**20
#: What the path tracer adds on top: its kernels' compile at its peak (a first run;
#: loading them from the cache takes about half) and the denoiser's network.
PATH_TRACER_BYTES = 190 * 2**20
#: Host bytes per pixel of a path-traced picture: three accumulation buffers (vec3
#: f32) and their numpy copies, the denoiser's three inputs and its output (f32),
#: the 8-bit picture.
PIXEL_BYTES = 2 * 36 + 48 + 3
#: Bytes per surface triangle while a frame is traced: the triangle, corner normals,
#: material, leaf blocks and wide nodes, the build's scratch and the mesh on the host.
TRIANGLE_BYTES = 400
#: Surface triangles per ice or water particle, an upper figure (a block of 29 096
#: particles at 1 cm gives 85 480 triangles on the 1 cm surface grid, 2.9 each).
TRIANGLES_PER_PARTICLE = 4


def peak_memory_parts(scene, fields_bytes: int, n_particles: int, n_surface_particles: int,
                      set_up_bytes: int = 0):
    """The parts of a run's peak resident memory, as (what, bytes) pairs: the
    simulation's fields (``fields_bytes``) and host arrays, set-up or a frame's
    surfaces (``set_up_bytes``), the pictures of ``scene.render`` and the runtime.
    ``n_surface_particles``: ice and water particles (they make the surfaces)."""
    parts = [("simulation fields", int(fields_bytes)),
             ("host arrays, set-up and one frame's surfaces", 100 * n_particles + int(set_up_bytes))]
    r = scene.render
    if r.mode == "path":
        w, h = r.resolution
        parts.append((f"path-traced pictures {w} x {h}",
                      PIXEL_BYTES * w * h + PATH_TRACER_BYTES
                      + TRIANGLE_BYTES * TRIANGLES_PER_PARTICLE * n_surface_particles))
    parts.append(("Python, Taichi and the compiled kernels", RUNTIME_BYTES))
    return parts


#: What :func:`peak_memory_parts` leaves out, for ``icemelt check``.
PEAK_MEMORY_LEAVES_OUT = ("the raster preview's Vulkan device, the video encoder (a process "
                          "of its own), USD and VTK exports, and on GPU backends the device "
                          "memory, which the simulation fields' figure gives")
