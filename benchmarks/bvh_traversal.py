"""Rays per second of the path tracer's BVH walks on the 20 480-triangle icosphere.

    python benchmarks/bvh_traversal.py [--rays 400000] [--threads 1] [--dump DIR]

Random rays from a sphere of radius 3 towards random points of [-1.2, 1.2]^3 (about
60 % hit the unit icosphere), traced by ``traversal.closest_hit`` and
``traversal.any_hit`` in one kernel launch each (best of --repeat after a warm-up).
Prints milliseconds, rays per second, node visits and leaf visits per closest-hit
ray (by a copy of the walk that counts, below) and nanoseconds per visit; the hits
are checked against ``BVH.closest_hits`` (the same walk through the query kernel).

``--dump DIR`` writes the node records, triangles, rays and closest-hit distances as
raw little-endian files (nodes.bin, tri.bin, o.bin, d.bin, ref_t.bin) for
``benchmarks/bvh_traversal.c``, the same walk in plain C, to compare the code Taichi
generates with a C compiler's on the same tree and rays.
"""
import argparse
import os
import sys
import time

import numpy as np

from icemelt import runtime


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rays", type=int, default=400_000)
    ap.add_argument("--threads", type=int, default=None, help="CPU threads (default: all)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--dump", default=None, help="folder for the raw files of the C walk")
    args = ap.parse_args(argv)
    info = runtime.init("cpu", threads=args.threads)

    import taichi as ti
    import trimesh

    from icemelt.render.pathtracer import traversal as tv
    from icemelt.render.pathtracer.bvh import BVH

    vec3, ivec4 = ti.math.vec3, ti.math.ivec4
    mesh = trimesh.creation.icosphere(5, radius=1.0)
    corners = np.asarray(mesh.vertices, np.float32)[np.asarray(mesh.faces)]
    bvh = BVH(capacity=len(corners))
    bvh.build(corners)
    n = args.rays
    rng = np.random.default_rng(1)
    o = rng.normal(size=(n, 3))
    o = 3.0 * o / np.linalg.norm(o, axis=1, keepdims=True)
    d = rng.uniform(-1.2, 1.2, size=(n, 3)) - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o, d = o.astype(np.float32), d.astype(np.float32)
    O, D, out = ti.ndarray(vec3, n), ti.ndarray(vec3, n), ti.ndarray(ti.f32, n)
    O.from_numpy(o)
    D.from_numpy(d)
    nodes_t = ti.types.ndarray(dtype=ivec4, ndim=2)
    tri_t = ti.types.ndarray(dtype=vec3, ndim=2)
    rays_t = ti.types.ndarray(dtype=vec3, ndim=1)
    f32_t = ti.types.ndarray(dtype=ti.f32, ndim=1)
    i32_t = ti.types.ndarray(dtype=ti.i32, ndim=1)

    @ti.kernel
    def closest(nodes: nodes_t, tri: tri_t, m: ti.i32, O: rays_t, D: rays_t, out: f32_t):
        for r in range(O.shape[0]):
            i, t, _u, _v = tv.closest_hit(nodes, tri, m, O[r], D[r], tv.INF)
            out[r] = t if i >= 0 else -1.0

    @ti.kernel
    def any_(nodes: nodes_t, tri: tri_t, m: ti.i32, O: rays_t, D: rays_t, out: f32_t):
        for r in range(O.shape[0]):
            out[r] = ti.cast(tv.any_hit(nodes, tri, m, O[r], D[r], tv.INF), ti.f32)

    @ti.kernel
    def count(nodes: nodes_t, tri: tri_t, O: rays_t, D: rays_t, vis: i32_t, lv: i32_t):
        # closest_hit's walk, counting node and leaf visits
        for r in range(O.shape[0]):
            o, d = O[r], D[r]
            best, best_t, bu, bv = -1, tv.INF, 0.0, 0.0
            inv_d = tv._safe_inverse(d)
            o_inv = o * inv_d
            stack = ti.Vector([0] * tv.STACK_SIZE, dt=ti.i32)
            stack_t = ti.Vector([0.0] * tv.STACK_SIZE, dt=ti.f32)
            sp, k, visits, leaves = 0, 0, 0, 0
            while k >= 0:
                visits += 1
                ra, rb = nodes[k, 0], nodes[k, 2]
                ta = tv._ray_box(ra, nodes[k, 1], inv_d, o_inv, best_t)
                tb = tv._ray_box(rb, nodes[k, 3], inv_d, o_inv, best_t)
                a, b = ra.w, rb.w
                if tb < ta:
                    a, b, ta, tb = b, a, tb, ta
                k = -1
                if ta < tv.INF:
                    if a < 0:
                        leaves += 1
                        best, best_t, bu, bv = tv._leaf_closest(tri, a, o, d, best, best_t, bu, bv)
                    else:
                        k = a
                if tb < best_t:
                    if b < 0:
                        leaves += 1
                        best, best_t, bu, bv = tv._leaf_closest(tri, b, o, d, best, best_t, bu, bv)
                    elif k < 0:
                        k = b
                    elif sp < tv.STACK_SIZE:
                        stack[sp] = b
                        stack_t[sp] = tb
                        sp += 1
                while k < 0 and sp > 0:
                    sp -= 1
                    if stack_t[sp] < best_t:
                        k = stack[sp]
            vis[r] = visits
            lv[r] = leaves

    def best_of(kernel):
        kernel(bvh.nodes, bvh.tri, bvh.n, O, D, out)
        ti.sync()
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            kernel(bvh.nodes, bvh.tri, bvh.n, O, D, out)
            ti.sync()
            times.append(time.perf_counter() - t0)
        return min(times), out.to_numpy()

    t_closest, t_hit = best_of(closest)
    t_any, any_hit = best_of(any_)
    vis, lv = ti.ndarray(ti.i32, n), ti.ndarray(ti.i32, n)
    count(bvh.nodes, bvh.tri, O, D, vis, lv)
    visits, leaves = vis.to_numpy().mean(), lv.to_numpy().mean()
    hid, ht = bvh.closest_hits(o, d)
    ref = np.where(hid >= 0, ht, -1.0).astype(np.float32)
    bad = int((np.abs(ref - t_hit) > 1e-4).sum()) + int(((any_hit > 0) != (ref >= 0)).sum())
    print(f"icosphere: {bvh.n} triangles, {bvh.n_nodes} nodes; {n} rays, {(ref >= 0).mean():.0%} "
          f"hit; {info.threads} CPU thread(s) on {info.arch}")
    print(f"closest hit: {1e3 * t_closest:7.1f} ms  {n / t_closest / 1e6:5.2f} M rays/s  "
          f"{visits:.1f} visits, {leaves:.1f} leaves per ray  "
          f"{1e9 * t_closest * info.threads / n / visits:.1f} ns per visit (thread time)")
    print(f"any hit:     {1e3 * t_any:7.1f} ms  {n / t_any / 1e6:5.2f} M rays/s")
    if bad:
        print(f"{bad} rays disagree with BVH.closest_hits", file=sys.stderr)
    if args.dump:
        os.makedirs(args.dump, exist_ok=True)
        bvh.nodes.to_numpy()[:bvh.n_nodes].astype("<i4").tofile(os.path.join(args.dump, "nodes.bin"))
        bvh.tri.to_numpy()[:bvh.n].astype("<f4").tofile(os.path.join(args.dump, "tri.bin"))
        o.astype("<f4").tofile(os.path.join(args.dump, "o.bin"))
        d.astype("<f4").tofile(os.path.join(args.dump, "d.bin"))
        ref.astype("<f4").tofile(os.path.join(args.dump, "ref_t.bin"))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
