"""A grid field whose zero level set is the surface of a set of particles.

Method: Zhu & Bridson 2005, "Animating sand as a fluid" (ACM TOG 24(3)), section 6.3,

    phi(x) = |x - xbar(x)| - r,      xbar(x) = sum_i w_i x_i / sum_i w_i,

with one radius ``r`` for all particles and iso value 0: inside is ``phi < 0``;
phi is in metres. A lone particle gives a sphere of radius ``r``. Zhu & Bridson
weight by a radial kernel; here the weight is the tensor product of cubic
B-splines of scale ``dx`` (the particle spacing),

    w_i = B(u_x) B(u_y) B(u_z),   u = (x - x_i) / dx,   support |u| < 2 per axis,

because B-splines on a unit lattice form a partition of unity and reproduce
linear functions (sum_k B(u - k) = 1, sum_k k B(u - k) = u). Hence, over an
axis-aligned face of lattice particles, ``xbar`` has exactly the tangential
coordinates of ``x`` and phi depends on the distance ``s`` (in dx) from the last
layer only: the face comes out flat, with no bumps at the lattice period. There
two layers weigh in, ``phi = (s + beta(s)) dx - r`` with
``beta(s) = B(s + 1) / (B(s) + B(s + 1))``; the default ``r = (1/2 + beta(1/2)) dx
= 13/24 dx`` puts the face at ``s = 1/2``, where the particles' voxel cells end,
so a lattice block keeps its volume.

Weight floor: between two particles 2-3 spacings apart, ``xbar`` falls near the
midpoint and phi there is ``-r``, a spurious blob (the artefact Zhu & Bridson
note in concave regions). Where the weight sum ``W = sum_i w_i`` is below
``min_weight`` (default 0.1; W is about 0.2 on a lone particle's sphere, 0.5 on a
flat face, 0.125 at a block's corner) phi is raised to at least
``r (1 - W / min_weight)``. That removes the blobs between particles 2.5 or more
spacings apart and keeps phi continuous wherever W > 0; where W = 0, phi = r.

Grid: nodes ``origin + cell * (i, j, k)``, covering the particles' bounding box
plus a margin of the kernel support (2 dx) and 1.5 cells, so the outermost nodes
are always outside and the surface is closed. The extra half cell keeps the
nodes off the faces of lattice blocks, where phi is 0 up to rounding and
marching cubes would make (nearly) zero-area triangles; linear interpolation
then places such a face 0.017 dx inside its exact position (still flat) for the
default cell of dx / 2.

The field is gathered per grid column (one thread per (i, j), particles binned
by column on the host), so no atomics are needed and the sums run in a fixed
order: the result is the same for any thread count.
"""
# No "from __future__ import annotations": Taichi reads kernel annotations as objects.

import logging
import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

from icemelt.surface.marching_cubes import empty_array, kernel_array, to_numpy

log = logging.getLogger(__name__)

#: Support half-width of the cubic B-spline, in particle spacings.
SUPPORT = 2.0
#: Default particle radius, in particle spacings: 1/2 + B(3/2) / (B(1/2) + B(3/2)) = 13/24, see
#: the module docstring.
RADIUS = 13.0 / 24.0
#: Default weight floor (see the module docstring), dimensionless.
MIN_WEIGHT = 0.1
_MAX_NODES = 2**31 - 1


@dataclass
class GridField:
    """A scalar field on a regular grid.

    values: (nx, ny, nz) float32, phi (m), inside where ``values < iso``;
    origin: (3,) float64, position of node (0, 0, 0) (m); cell: node spacing (m);
    iso: the surface level (m), 0 for :func:`particle_field`.
    """

    values: np.ndarray
    origin: np.ndarray
    cell: float
    iso: float


# --------------------------------------------------------------------------- taichi

@ti.func
def _bspline3(u):
    """Cubic B-spline of ``u`` (in spacings), support |u| < 2, integral 1."""
    a = ti.abs(u)
    w = 0.0
    if a < 1.0:
        w = 2.0 / 3.0 - a * a + 0.5 * a * a * a
    elif a < 2.0:
        w = (2.0 - a) * (2.0 - a) * (2.0 - a) / 6.0
    return w


@ti.kernel
def _field(x: ti.types.ndarray(dtype=ti.math.vec3, ndim=1),
           column_start: ti.types.ndarray(dtype=ti.i32, ndim=1),
           cell: ti.f32, dx: ti.f32, radius: ti.f32, min_weight: ti.f32,
           acc: ti.types.ndarray(dtype=ti.math.vec4, ndim=3), phi: ti.types.ndarray(dtype=ti.f32, ndim=3)):
    """phi at every node, gathered one grid column (i, j) per thread.

    x: (N,) vec3 positions relative to node (0, 0, 0) (m), sorted by the grid column
    (floor(x / cell), floor(y / cell)) they lie in; column_start: (nx * ny + 1,) int32,
    the particles of column c are x[column_start[c]:column_start[c + 1]]; acc: (nx, ny, nz)
    vec4 scratch, (sum w (x_i - x_node), sum w) after the gather; phi: (nx, ny, nz) m.
    A column only writes its own nodes, so no atomics are needed and the sums run in
    a fixed order (the result does not depend on the thread count).
    """
    nx, ny, nz = phi.shape[0], phi.shape[1], phi.shape[2]
    reach = SUPPORT * dx / cell  # support half-width in cells
    for i, j in ti.ndrange(nx, ny):
        for k in range(nz):
            acc[i, j, k] = ti.Vector([0.0, 0.0, 0.0, 0.0])
        for ci in range(ti.max(ti.cast(ti.floor(i - reach), ti.i32), 0),
                        ti.min(ti.cast(ti.floor(i + reach), ti.i32), nx - 1) + 1):
            for cj in range(ti.max(ti.cast(ti.floor(j - reach), ti.i32), 0),
                            ti.min(ti.cast(ti.floor(j + reach), ti.i32), ny - 1) + 1):
                c = ci * ny + cj
                for p in range(column_start[c], column_start[c + 1]):
                    g = x[p] / cell  # particle position in node units
                    wxy = _bspline3((i - g[0]) * cell / dx) * _bspline3((j - g[1]) * cell / dx)
                    if wxy > 0.0:
                        for k in range(ti.max(ti.cast(ti.ceil(g[2] - reach), ti.i32), 0),
                                       ti.min(ti.cast(ti.floor(g[2] + reach), ti.i32), nz - 1) + 1):
                            w = wxy * _bspline3((k - g[2]) * cell / dx)
                            rel = (g - ti.Vector([i, j, k], ti.f32)) * cell
                            acc[i, j, k] = acc[i, j, k] + ti.Vector([w * rel[0], w * rel[1], w * rel[2], w])
        for k in range(nz):
            a = acc[i, j, k]
            value = radius  # no particle in reach
            if a[3] > 0.0:
                offset = ti.Vector([a[0], a[1], a[2]]) / a[3]  # xbar - x_node
                value = ti.max(offset.norm() - radius, radius * (1.0 - a[3] / min_weight))
            phi[i, j, k] = value


# --------------------------------------------------------------------------- python

def grid_spacing_for(particle_spacing: float, grid_spacing=None) -> float:
    """The grid cell (m): ``grid_spacing`` if given, else half ``particle_spacing``."""
    cell = 0.5 * particle_spacing if grid_spacing is None else float(grid_spacing)
    if not (math.isfinite(cell) and cell > 0):
        raise ValueError(f"grid spacing must be a positive number, got {grid_spacing!r}")
    return cell


def particle_field(x: np.ndarray, particle_spacing: float, grid_spacing=None, *,
                   radius: float = RADIUS, min_weight: float = MIN_WEIGHT) -> GridField:
    """The Zhu-Bridson field of particles ``x`` on a grid around their bounds.

    x: (N, 3) float32 positions (m), N >= 1; particle_spacing: lattice spacing dx (m);
    grid_spacing: grid cell (m), default dx / 2; radius: particle radius in units
    of dx, default 13/24; min_weight: weight floor (-), default 0.1. Returns values
    (nx, ny, nz) float32 (m).
    """
    x = np.ascontiguousarray(x, dtype=np.float32).reshape(-1, 3)
    if x.shape[0] == 0:
        raise ValueError("particle_field needs at least one particle")
    if not np.isfinite(x).all():
        raise ValueError("particle positions must be finite")
    dx = float(particle_spacing)
    if not (math.isfinite(dx) and dx > 0):
        raise ValueError(f"particle spacing must be a positive number, got {particle_spacing!r}")
    cell = grid_spacing_for(dx, grid_spacing)
    if not (radius > 0 and min_weight > 0):
        raise ValueError(f"radius and min_weight must be positive, got {radius!r}, {min_weight!r}")
    # Half a cell more keeps the nodes off the faces of lattice blocks (module docstring).
    margin = SUPPORT * dx + 1.5 * cell
    lo = x.min(axis=0).astype(np.float64) - margin
    hi = x.max(axis=0).astype(np.float64) + margin
    shape = tuple(int(s) for s in np.ceil((hi - lo) / cell).astype(np.int64) + 1)
    if math.prod(shape) > _MAX_NODES:
        raise ValueError(f"surface grid {shape} is too large; use a coarser surface.grid_spacing")
    log.debug("particle field: %d particles on a %s grid, cell %g m", x.shape[0], shape, cell)

    # Positions relative to the grid origin keep float32 precision far from (0, 0, 0).
    rel = (x - lo).astype(np.float32)
    column = (np.floor(rel[:, 0] / cell).astype(np.int64) * shape[1]
              + np.floor(rel[:, 1] / cell).astype(np.int64))
    order = np.argsort(column, kind="stable")
    column_start = np.zeros(shape[0] * shape[1] + 1, dtype=np.int32)
    np.cumsum(np.bincount(column, minlength=shape[0] * shape[1]), out=column_start[1:])
    acc = empty_array(shape + (4,), np.float32, ti.math.vec4)
    phi = empty_array(shape, np.float32, ti.f32)
    _field(kernel_array(rel[order], ti.math.vec3), kernel_array(column_start), cell, dx,
           radius * dx, min_weight, acc, phi)
    return GridField(values=to_numpy(phi), origin=lo, cell=cell, iso=0.0)
