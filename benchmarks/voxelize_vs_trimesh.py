"""Compare icemelt's Taichi solid voxelizer with trimesh's ``voxelized(pitch).fill()``.

Prints, per mesh: lattice point counts, voxel volume against the analytic solid, and
wall time in milliseconds (ours: first call including JIT compile, then the mean of
repeated calls).  Usage::

    python benchmarks/voxelize_vs_trimesh.py --pitch 0.02 --arch cpu
"""
import argparse
import math
import time

import numpy as np
import trimesh

from icemelt import runtime
from icemelt.app.bench import time_ms as _ms
from icemelt.geometry.voxelize import voxelize


def _meshes() -> list:
    """(name, mesh, analytic volume m^3) for a unit sphere and a torus R=1, r=0.4."""
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    torus = trimesh.creation.torus(1.0, 0.4, major_sections=128, minor_sections=64)
    return [("icosphere(4) r=1", sphere, 4.0 / 3.0 * math.pi),
            ("torus R=1 r=0.4", torus, 2.0 * math.pi**2 * 1.0 * 0.4**2)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pitch", type=float, default=0.02, help="lattice spacing (m)")
    parser.add_argument("--arch", default="cpu", choices=runtime.ARCHES, help="Taichi backend")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls of ours after the first")
    args = parser.parse_args()

    info = runtime.init(args.arch)
    print(f"backend: {info.arch} ({info.threads} CPU threads), pitch {args.pitch}")
    print(f"{'mesh':18s} {'method':8s} {'count':>9s} {'vol/exact-1':>12s} {'ms':>10s}")
    for name, mesh, exact in _meshes():
        t0 = time.perf_counter()
        ours = voxelize(mesh, args.pitch, (0.0, 0.0, 0.0))
        first_ms = (time.perf_counter() - t0) * 1e3
        ours, ours_ms = _ms(lambda: voxelize(mesh, args.pitch, (0.0, 0.0, 0.0)), args.repeats)
        theirs, theirs_ms = _ms(lambda: mesh.voxelized(args.pitch).fill(), 1)
        n_theirs = int(np.count_nonzero(theirs.matrix))
        for method, n, ms in (("icemelt", len(ours), ours_ms), ("trimesh", n_theirs, theirs_ms)):
            err = n * args.pitch**3 / exact - 1.0
            print(f"{name:18s} {method:8s} {n:9d} {err:+12.4%} {ms:10.1f}")
        print(f"{name:18s} icemelt first call incl. compile: {first_ms:.1f} ms")


if __name__ == "__main__":
    main()
