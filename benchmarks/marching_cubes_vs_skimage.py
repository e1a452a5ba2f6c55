"""Time icemelt's Taichi marching cubes against ``skimage.measure.marching_cubes``.

Field: the signed distance of a torus (R = 0.3, r = 0.12 in a unit box) on an
``n^3`` grid, the same float32 array for both. Prints vertex/face counts, wall
time in milliseconds of our first call (JIT compile included) and of the mean
of repeated calls, skimage's mean, and the agreement of the two vertex sets
(largest nearest-neighbour distance in cells, both ways). Then times the particle
field (:func:`icemelt.surface.field.particle_field`) for about ``--particles``
lattice particles filling a sphere, and the whole ``extract_surface``. Usage::

    python benchmarks/marching_cubes_vs_skimage.py --n 256 --arch cpu
"""
import argparse

import numpy as np
from scipy.spatial import cKDTree
from skimage.measure import marching_cubes as skimage_marching_cubes

from icemelt import runtime
from icemelt.app.bench import time_ms as _ms
from icemelt.surface import extract_surface
from icemelt.surface.field import particle_field
from icemelt.surface.marching_cubes import marching_cubes


def _torus_sdf(n: int) -> tuple:
    """((n, n, n) float32 signed distance (m), origin (3,) m, cell m) of a torus."""
    cell = 1.0 / (n - 1)
    c = np.linspace(-0.5, 0.5, n, dtype=np.float32)
    x, y, z = np.meshgrid(c, c, c, indexing="ij")
    ring = np.sqrt(x * x + y * y) - np.float32(0.3)
    return np.sqrt(ring * ring + z * z) - np.float32(0.12), np.full(3, -0.5), cell


def _sphere_particles(n_target: int, spacing: float) -> np.ndarray:
    """(N, 3) float32 lattice points inside the sphere holding about n_target of them."""
    radius = spacing * (3.0 * n_target / (4.0 * np.pi)) ** (1.0 / 3.0)
    g = np.arange(-radius, radius + spacing, spacing)
    p = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    return p[np.linalg.norm(p, axis=1) < radius].astype(np.float32)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=256, help="grid nodes per axis")
    parser.add_argument("--particles", type=int, default=100_000, help="particles for the field timing")
    parser.add_argument("--arch", default="cpu", choices=runtime.ARCHES, help="Taichi backend")
    parser.add_argument("--repeats", type=int, default=3, help="timed calls after the first")
    args = parser.parse_args()

    info = runtime.init(args.arch)
    print(f"backend: {info.arch} ({info.threads} CPU threads)")
    values, origin, cell = _torus_sdf(args.n)
    _, first_ms = _ms(lambda: marching_cubes(values, origin, cell, 0.0), 1)
    ours, ours_ms = _ms(lambda: marching_cubes(values, origin, cell, 0.0), args.repeats)
    (v, f, _, _), sk_ms = _ms(lambda: skimage_marching_cubes(values, level=0.0), args.repeats)
    theirs = origin + cell * v
    d_ours = cKDTree(theirs).query(ours.vertices)[0].max() / cell
    d_theirs = cKDTree(ours.vertices).query(theirs)[0].max() / cell
    print(f"marching cubes, torus SDF on {args.n}^3 grid")
    print(f"  icemelt  {len(ours.vertices):9d} vertices {len(ours.faces):9d} faces "
          f"first call {first_ms:8.1f} ms, then {ours_ms:8.1f} ms  watertight={ours.is_watertight}")
    print(f"  skimage  {len(v):9d} vertices {len(f):9d} faces "
          f"{'':19s}{sk_ms:8.1f} ms")
    print(f"  vertex sets agree within {max(d_ours, d_theirs):.2e} cells")

    spacing = 0.01
    x = _sphere_particles(args.particles, spacing)
    _, first_ms = _ms(lambda: particle_field(x, spacing), 1)
    field, field_ms = _ms(lambda: particle_field(x, spacing), args.repeats)
    mesh, surf_ms = _ms(lambda: extract_surface(x, spacing), args.repeats)
    print(f"particle field, {len(x)} particles -> {field.values.shape} grid "
          f"(cell {field.cell:g} m): first call {first_ms:.1f} ms, then {field_ms:.1f} ms")
    print(f"extract_surface (field + marching cubes): {surf_ms:.1f} ms, "
          f"{len(mesh.faces)} faces, watertight={mesh.is_watertight}")


if __name__ == "__main__":
    main()
