"""Rays per second of the path tracer's BVH walks on the 20 480-triangle icosphere.

    python benchmarks/bvh_traversal.py [--rays 400000] [--threads 1] [--leaf-max 8] [--dump DIR]

Three sets of rays against the unit icosphere, each traced by
``traversal.closest_hit`` and ``traversal.any_hit`` (the 8-wide walks) in one
kernel launch (best of --repeat after a warm-up; one walk stack per 64 rays, as the
path tracer keeps one per pixel):

* ``outside``: from a sphere of radius 3 towards random points of [-1.2, 1.2]^3
  (about 60 % hit);
* ``inside``: from just inside the surface (radius 0.999) inwards, as refracted
  rays inside ice (all hit the far side);
* ``miss``: from radius 3 outwards (none enters the root box).

Closest hits are also timed two rays at a time (``traversal.closest_hit_pair``,
as the path tracer walks them), and must give the same hits.

Prints milliseconds, M rays/s and ns per ray for each, the tree sizes, and checks
the closest hits against the brute-force query (``BVH.closest_hits_brute``) on a
subset.

``--dump DIR`` writes, as raw little-endian files for ``benchmarks/bvh_traversal.c``:
the ``outside`` rays (o.bin, d.bin: n x 3 f32) and the closest-hit distances of
Taichi's 8-wide walk of them (ref_t.bin: n f32, -1 on a miss); the 8-wide tree the
path tracer walks (wide.bin: a header of 8 i32, ``IMW8``, version 1, width 8, rows
per node 8, rows per leaf block 10, wide nodes, leaf blocks, triangles; then the
nodes' rows and the leaf blocks' rows as the walks read them, 8 f32 lanes a row,
:mod:`icemelt.render.pathtracer.bvh_wide`); and the binary tree it was collapsed
from (nodes.bin: 64-byte records, tri.bin: sorted corner 0 and edges, 9 f32 each).
The C program walks both trees in plain scalar C, the 8-wide one with this walk's
order rules and leaf tests, so its 8-wide timing is the like-for-like reference for
what a C compiler makes of the same walk; its binary timing walks a different tree.
Use ``--threads 1`` to compare the C program with one Taichi thread.
"""
import argparse
import os
import struct
import sys
import time

import numpy as np

from icemelt import runtime

CHUNK = 64  # rays per walk stack
#: Header of wide.bin (--dump): magic, version, then the sizes the C walk checks.
WIDE_MAGIC = b"IMW8"
WIDE_VERSION = 1


def dump(folder: str, bvh, o, d, t_hit) -> None:
    """The raw files of ``--dump`` (module docstring) in ``folder``."""
    from icemelt.render.pathtracer.bvh_wide import BLOCK_ROWS, NODE_ROWS, WIDTH

    os.makedirs(folder, exist_ok=True)
    path = lambda name: os.path.join(folder, name)  # noqa: E731
    bvh.nodes.to_numpy()[:bvh.n_nodes].astype("<i4").tofile(path("nodes.bin"))
    bvh.tri.to_numpy()[:bvh.n].astype("<f4").tofile(path("tri.bin"))
    o.astype("<f4").tofile(path("o.bin"))
    d.astype("<f4").tofile(path("d.bin"))
    t_hit.astype("<f4").tofile(path("ref_t.bin"))
    wide = bvh.wide.to_numpy()[:bvh.n_wide * NODE_ROWS].astype("<f4")
    blocks = bvh.blocks.to_numpy()[:bvh.n_blocks * BLOCK_ROWS].astype("<f4")
    with open(path("wide.bin"), "wb") as f:
        f.write(WIDE_MAGIC + struct.pack("<7i", WIDE_VERSION, WIDTH, NODE_ROWS, BLOCK_ROWS,
                                         bvh.n_wide, bvh.n_blocks, bvh.n))
        f.write(wide.tobytes())
        f.write(blocks.tobytes())


def rays(kind: str, n: int, rng):
    o = rng.normal(size=(n, 3))
    o /= np.linalg.norm(o, axis=1, keepdims=True)
    if kind == "outside":
        o *= 3.0
        d = rng.uniform(-1.2, 1.2, size=(n, 3)) - o
    elif kind == "inside":
        o *= 0.999
        r = rng.normal(size=(n, 3))
        d = -o + 0.8 * r / np.linalg.norm(r, axis=1, keepdims=True)
    else:
        o *= 3.0
        d = o + 0.3 * rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return o.astype(np.float32), d.astype(np.float32)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rays", type=int, default=400_000)
    ap.add_argument("--threads", type=int, default=None, help="CPU threads (default: all)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--dump", default=None, help="folder for the raw files of the C walk")
    ap.add_argument("--leaf-max", type=int, default=8, help="most triangles in a leaf (1-8)")
    args = ap.parse_args(argv)
    info = runtime.init("cpu", threads=args.threads)

    import taichi as ti
    import trimesh

    from icemelt.render.pathtracer import traversal as tv
    from icemelt.render.pathtracer.bvh import BVH

    vec3 = ti.math.vec3
    mesh = trimesh.creation.icosphere(5, radius=1.0)
    corners = np.asarray(mesh.vertices, np.float32)[np.asarray(mesh.faces)]
    bvh = BVH(capacity=len(corners), leaf_max=args.leaf_max)
    bvh.build(corners)
    n = (args.rays // CHUNK) * CHUNK
    rng = np.random.default_rng(1)
    O, D, out = ti.ndarray(vec3, n), ti.ndarray(vec3, n), ti.ndarray(ti.f32, n)
    wide_t = ti.types.ndarray(dtype=ti.types.vector(8, ti.f32), ndim=1)
    rays_t = ti.types.ndarray(dtype=vec3, ndim=1)
    f32_t = ti.types.ndarray(dtype=ti.f32, ndim=1)

    @ti.kernel
    def closest(nodes: wide_t, blocks: wide_t, m: ti.i32, O: rays_t, D: rays_t, out: f32_t):
        for c in range(O.shape[0] // CHUNK):
            skey, snode = tv.walk_stack()
            for j in range(CHUNK):
                r = c * CHUNK + j
                i, t, _u, _v = tv.closest_hit(nodes, blocks, m, O[r], D[r], tv.INF, skey, snode)
                out[r] = t if i >= 0 else -1.0

    @ti.kernel
    def pairs(nodes: wide_t, blocks: wide_t, m: ti.i32, O: rays_t, D: rays_t, out: f32_t):
        for c in range(O.shape[0] // CHUNK):
            ska, sna = tv.walk_stack()
            skb, snb = tv.walk_stack()
            for j in range(CHUNK // 2):
                r = c * CHUNK + j
                s = r + CHUNK // 2
                ia, ta, _ua, _va, ib, tb, _ub, _vb = tv.closest_hit_pair(
                    nodes, blocks, m, O[r], D[r], 1, O[s], D[s], 1, tv.INF, ska, sna, skb, snb)
                out[r] = ta if ia >= 0 else -1.0
                out[s] = tb if ib >= 0 else -1.0

    @ti.kernel
    def any_(nodes: wide_t, blocks: wide_t, m: ti.i32, O: rays_t, D: rays_t, out: f32_t):
        for c in range(O.shape[0] // CHUNK):
            skey, snode = tv.walk_stack()
            for j in range(CHUNK):
                r = c * CHUNK + j
                out[r] = ti.cast(tv.any_hit(nodes, blocks, m, O[r], D[r], tv.INF, skey, snode),
                                 ti.f32)

    def best_of(kernel):
        kernel(bvh.wide, bvh.blocks, bvh.n, O, D, out)
        ti.sync()
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            kernel(bvh.wide, bvh.blocks, bvh.n, O, D, out)
            ti.sync()
            times.append(time.perf_counter() - t0)
        return min(times), out.to_numpy()

    print(f"icosphere: {bvh.n} triangles, {bvh.n_nodes} binary nodes, {bvh.n_wide} wide nodes, "
          f"{bvh.n_blocks} leaves ({bvh.n / max(bvh.n_blocks, 1):.2f} triangles each); "
          f"{n} rays per set; {info.threads} CPU thread(s) on {info.arch}; "
          f"Taichi walks the 8-wide tree")
    bad = 0
    for kind in ("outside", "inside", "miss"):
        o, d = rays(kind, n, rng)
        O.from_numpy(o)
        D.from_numpy(d)
        t_closest, t_hit = best_of(closest)
        t_any, hit_any = best_of(any_)
        t_pair, t_hit2 = best_of(pairs)
        bad += int((t_hit2 != t_hit).sum())
        k = min(n, 20_000)
        _, ref = bvh.closest_hits_brute(o[:k], d[:k])
        ref = np.where(np.isfinite(ref), ref, -1.0).astype(np.float32)
        bad += int((np.abs(ref - t_hit[:k]) > 1e-4).sum()) + int(((hit_any[:k] > 0) != (ref >= 0)).sum())
        print(f"{kind:8s} ({(t_hit >= 0).mean():4.0%} hit)  closest hit {1e3 * t_closest:7.1f} ms "
              f"{n / t_closest / 1e6:5.2f} M rays/s {1e9 * t_closest * info.threads / n:5.0f} ns/ray "
              f"(thread time)   any hit {1e3 * t_any:7.1f} ms {n / t_any / 1e6:5.2f} M rays/s   "
              f"closest hits in pairs {1e3 * t_pair:7.1f} ms")
        if args.dump and kind == "outside":
            dump(args.dump, bvh, o, d, t_hit)
            print(f"wrote the 8-wide and binary trees, the {n} outside rays and Taichi's "
                  f"distances to {args.dump} for benchmarks/bvh_traversal.c")
    if bad:
        print(f"{bad} rays disagree with BVH.closest_hits_brute or the single walk", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
