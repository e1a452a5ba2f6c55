"""Seconds per path-traced frame: an ice block standing in a pool of water, with sun.

    python benchmarks/render_frame.py [--resolution 960 540] [--spp 64] [--arch cpu]

The ice block (0.2 m cube) and the water pool (0.6 x 0.5 x 0.08 m) are particle
lattices at --spacing, turned into meshes by the marching cubes of
``icemelt.surface.surfaces_by_kind`` (trimesh boxes with --boxes, or when that
module is missing). Prints the backend, the triangle count, the surface and BVH
build times (best of --repeat after one warm-up) and the frame time (one frame
after a warm-up render that compiles the kernels), with paths per second.
"""
import argparse
import sys
import time

import numpy as np

from icemelt import runtime
from icemelt.core.state import KIND_ICE, KIND_WATER

ICE_LO, ICE_HI = (0.15, 0.15, 0.03), (0.35, 0.35, 0.23)
POOL_LO, POOL_HI = (-0.05, -0.0, 0.0), (0.55, 0.5, 0.08)
CAMERA = {"position": [0.95, -0.75, 0.6], "look_at": [0.25, 0.25, 0.07], "fov": 40.0}


def _lattice(lo, hi, spacing):
    axes = [np.arange(l + spacing / 2, h, spacing) for l, h in zip(lo, hi)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3).astype(np.float32)


def particle_frame(spacing):
    """One frame's arrays (as Particles.to_numpy()): ice block and water pool, no overlap."""
    ice = _lattice(ICE_LO, ICE_HI, spacing)
    water = _lattice(POOL_LO, POOL_HI, spacing)
    inside = np.all((water >= np.array(ICE_LO) - spacing) & (water <= np.array(ICE_HI) + spacing), axis=1)
    water = water[~inside]
    x = np.concatenate([ice, water])
    kind = np.concatenate([np.full(len(ice), KIND_ICE), np.full(len(water), KIND_WATER)]).astype(np.int32)
    return {"x": x, "kind": kind, "obj": np.zeros(len(x), np.int32)}


def box_meshes():
    import trimesh

    def box(lo, hi):
        m = trimesh.creation.box(np.subtract(hi, lo))
        m.apply_translation(np.add(lo, hi) / 2)
        return m

    return {"ice": box(ICE_LO, ICE_HI), "water": box(POOL_LO, POOL_HI)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, nargs=2, default=[960, 540], metavar=("W", "H"))
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--spacing", type=float, default=0.01, help="particle spacing (m)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--boxes", action="store_true", help="trimesh boxes instead of marching cubes")
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("--out", default=None, help="write the frame to this PNG")
    args = ap.parse_args(argv)
    info = runtime.init(args.arch)
    from icemelt.render.pathtracer import PathTracer
    from icemelt.scene.render_schema import Render

    frame = particle_frame(args.spacing)
    surface_ms = None
    source = "trimesh boxes"
    if not args.boxes:
        try:
            from icemelt.surface import surfaces_by_kind
        except ImportError:
            surfaces_by_kind = None
        if surfaces_by_kind is not None:
            surfaces_by_kind(frame, args.spacing)  # compile
            best = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                meshes = surfaces_by_kind(frame, args.spacing)
                best.append(time.perf_counter() - t0)
            surface_ms = 1e3 * min(best)
            source = f"marching cubes of {len(frame['x'])} particles at {args.spacing:g} m"
    if surface_ms is None:
        meshes = box_meshes()
    settings = Render.model_validate({"resolution": args.resolution, "spp": args.spp,
                                      "camera": CAMERA, "ground": {"height": 0.0},
                                      "materials": {"ice": {"absorption": [2.0, 0.5, 0.2]},
                                                    "water": {"absorption": [1.0, 0.2, 0.05]}}})
    pt = PathTracer(settings, bounds=((-0.1, -0.1, 0.0), (0.6, 0.6, 0.3)))
    pairs = [(m, k) for k, m in meshes.items()]
    pt.set_meshes(pairs)
    builds = []
    for _ in range(args.repeat):
        builds.append(pt.set_meshes(pairs))
    best = min(builds, key=lambda s: s.total_ms)
    w, h = args.resolution
    pt.render(1)  # compile the trace kernel
    t0 = time.perf_counter()
    hdr = pt.render(args.spp)
    seconds = time.perf_counter() - t0
    print(f"backend {info.arch}, {info.threads or 'n/a'} CPU threads")
    print(f"geometry: {source}; {pt.n_triangles} triangles "
          f"({', '.join(f'{k} {len(m.faces)}' for k, m in meshes.items())})")
    if surface_ms is not None:
        print(f"surfaces: {surface_ms:.1f} ms per frame (both kinds)")
    print(f"BVH build: {best.total_ms:.1f} ms (upload {best.upload_ms:.1f}, SAH splits "
          f"{best.split_ms:.1f} over {best.levels} levels, order and gather {best.order_ms:.1f}; "
          f"{best.n_nodes} nodes)")
    print(f"frame {w}x{h} at {args.spp} spp: {seconds:.2f} s "
          f"({w * h * args.spp / seconds / 1e6:.2f} M paths/s)")
    if args.out:
        from icemelt.render import write_png

        write_png(args.out, pt.to_srgb8(hdr))
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
