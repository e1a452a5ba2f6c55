"""Taichi kernels of the BVH build: binned SAH, top down, one launch per tree level.

A *task* is a range ``start .. start + count - 1`` of the triangle permutation
``idx`` that becomes one child slot (``side`` 0 = a, 1 = b) of node ``parent``.
:func:`_split_level` runs every task of a level in parallel; each one

1. takes the box of its triangles and the box of their centroids (box centres);
2. bins the centroids into ``N_BINS`` slabs along each axis and sweeps the bins
   for the split of least surface area heuristic cost
   ``nl Al + nr Ar`` (Wald 2007, "On fast construction of SAH-based
   bounding volume hierarchies");
3. becomes a leaf when it has at most ``leaf_max`` triangles (default 8, one leaf
   block of the walks, tested 8 lanes at once, so a leaf costs the same whatever
   its count), unless the best split's halves have boxes whose areas sum to less
   than 1 / LEAF_SPLIT_GAIN of its own (triangles in separate places); else a new
   internal node whose two halves (``idx`` partitioned in place) are tasks of the
   next level. When no bin boundary separates the centroids, or the branch is
   ``DEPTH_CAP`` deep, the range is halved by position instead (which bounds the
   depth);
4. writes its box and its ref (leaf or node) into its slot of the parent record.

Node numbers come from an atomic counter, so they depend on thread timing; the
host renumbers the nodes depth first afterwards, which makes the tree the same on
every run. The layout of node records and leaf refs is in
:mod:`icemelt.render.pathtracer.traversal`.
"""
import taichi as ti

from icemelt.render.pathtracer.traversal import DEPTH_CAP, INF, leaf_ref
from icemelt.runtime import lean

vec3 = ti.math.vec3
ivec4 = ti.math.ivec4
N_BINS = 12
#: A range of at most leaf_max triangles is split in two leaves only where the
#: halves' areas sum to less than 1 / LEAF_SPLIT_GAIN of its own. Measured on a
#: 20 480-triangle sphere (benchmarks/bvh_traversal.py): 1.5 keeps 5.9 triangles a
#: leaf and walks 1.6x faster than the linear leaf cost (count x area, 1.7 a leaf);
#: 1.0 splits to 4.2 a leaf and walks 12 % slower.
LEAF_SPLIT_GAIN = 1.5
#: Cost of visiting a node (two box tests) relative to one triangle test.


@lean
@ti.kernel
def _prepare(tri_in: ti.types.ndarray(dtype=vec3, ndim=2), n: ti.i32,
             cen: ti.types.ndarray(dtype=vec3, ndim=1),
             box_lo: ti.types.ndarray(dtype=vec3, ndim=1),
             box_hi: ti.types.ndarray(dtype=vec3, ndim=1),
             idx: ti.types.ndarray(dtype=ti.i32, ndim=1)):
    for i in range(n):
        lo = ti.min(tri_in[i, 0], tri_in[i, 1], tri_in[i, 2])
        hi = ti.max(tri_in[i, 0], tri_in[i, 1], tri_in[i, 2])
        box_lo[i] = lo
        box_hi[i] = hi
        cen[i] = 0.5 * (lo + hi)
        idx[i] = i


@ti.func
def _half_area(lo, hi) -> ti.f32:
    e = ti.max(hi - lo, 0.0)
    return e.x * e.y + e.y * e.z + e.z * e.x


@ti.func
def _bin(c: ti.f32, lo: ti.f32, scale: ti.f32) -> ti.i32:
    return ti.min(ti.cast((c - lo) * scale, ti.i32), N_BINS - 1)


@ti.func
def _as_bits(v, w: ti.i32):
    return ti.Vector([ti.bit_cast(v.x, ti.i32), ti.bit_cast(v.y, ti.i32),
                      ti.bit_cast(v.z, ti.i32), w])


@lean
@ti.kernel
def _split_level(tasks: ti.types.ndarray(dtype=ivec4, ndim=1), n_tasks: ti.i32, level: ti.i32,
                 out_tasks: ti.types.ndarray(dtype=ivec4, ndim=1),
                 counters: ti.types.ndarray(dtype=ti.i32, ndim=1),
                 cen: ti.types.ndarray(dtype=vec3, ndim=1),
                 box_lo: ti.types.ndarray(dtype=vec3, ndim=1),
                 box_hi: ti.types.ndarray(dtype=vec3, ndim=1),
                 idx: ti.types.ndarray(dtype=ti.i32, ndim=1),
                 nodes: ti.types.ndarray(dtype=ivec4, ndim=2),
                 node_level: ti.types.ndarray(dtype=ti.i32, ndim=1), leaf_max: ti.i32):
    """counters[0]: nodes allocated (1 before the first level: the root);
    counters[1 + level]: tasks written for the next level."""
    for t in range(n_tasks):
        task = tasks[t]
        parent = task.x
        side = task.y
        s = task.z
        c = task.w
        lo = ti.Vector([INF, INF, INF])
        hi = -lo
        clo = lo
        chi = hi
        for i in range(s, s + c):
            j = idx[i]
            lo = ti.min(lo, box_lo[j])
            hi = ti.max(hi, box_hi[j])
            clo = ti.min(clo, cen[j])
            chi = ti.max(chi, cen[j])
        best_cost = INF
        best_areas = INF  # Al + Ar of the best split
        best_axis = -1
        best_bin = 0
        if c > 1 and level < DEPTH_CAP:
            ext = chi - clo
            for axis in ti.static(range(3)):
                # Centroids closer than the float resolution cannot be told apart.
                if ext[axis] > 1e-6 * (ti.abs(clo[axis]) + ti.abs(chi[axis])) + 1e-30:
                    scale = N_BINS * (1.0 - 1e-6) / ext[axis]
                    cnt = ti.Vector([0] * N_BINS, dt=ti.i32)
                    blx = ti.Vector([INF] * N_BINS)
                    bly = ti.Vector([INF] * N_BINS)
                    blz = ti.Vector([INF] * N_BINS)
                    bhx = ti.Vector([-INF] * N_BINS)
                    bhy = ti.Vector([-INF] * N_BINS)
                    bhz = ti.Vector([-INF] * N_BINS)
                    for i in range(s, s + c):
                        j = idx[i]
                        b = _bin(cen[j][axis], clo[axis], scale)
                        cnt[b] += 1
                        l = box_lo[j]
                        h = box_hi[j]
                        blx[b] = ti.min(blx[b], l.x)
                        bly[b] = ti.min(bly[b], l.y)
                        blz[b] = ti.min(blz[b], l.z)
                        bhx[b] = ti.max(bhx[b], h.x)
                        bhy[b] = ti.max(bhy[b], h.y)
                        bhz[b] = ti.max(bhz[b], h.z)
                    # Right sweep: area and count of bins k .. N_BINS - 1.
                    r_area = ti.Vector([0.0] * N_BINS)
                    r_cnt = ti.Vector([0] * N_BINS, dt=ti.i32)
                    rl = ti.Vector([INF, INF, INF])
                    rh = -rl
                    rc = 0
                    for k in ti.static(range(N_BINS - 1, 0, -1)):
                        rl = ti.min(rl, ti.Vector([blx[k], bly[k], blz[k]]))
                        rh = ti.max(rh, ti.Vector([bhx[k], bhy[k], bhz[k]]))
                        rc += cnt[k]
                        r_area[k] = _half_area(rl, rh)
                        r_cnt[k] = rc
                    ll = ti.Vector([INF, INF, INF])
                    lh = -ll
                    lc = 0
                    for k in ti.static(range(1, N_BINS)):
                        ll = ti.min(ll, ti.Vector([blx[k - 1], bly[k - 1], blz[k - 1]]))
                        lh = ti.max(lh, ti.Vector([bhx[k - 1], bhy[k - 1], bhz[k - 1]]))
                        lc += cnt[k - 1]
                        if lc > 0 and r_cnt[k] > 0:
                            a_l = _half_area(ll, lh)
                            cost = lc * a_l + r_cnt[k] * r_area[k]
                            if cost < best_cost:
                                best_cost = cost
                                best_areas = a_l + r_area[k]
                                best_axis = axis
                                best_bin = k
        area = _half_area(lo, hi)
        leaf = c <= 1
        if parent >= 0 and c <= leaf_max:
            # A leaf is one 8-wide block test whatever its count, two leaves are two:
            # split only where the halves' boxes are smaller than the whole.
            leaf = best_axis < 0 or area <= LEAF_SPLIT_GAIN * best_areas
        ref = 0
        if leaf:
            ref = leaf_ref(s, c)
        else:
            node = 0
            if parent >= 0:
                node = ti.atomic_add(counters[0], 1)
            node_level[node] = level
            ref = node
            mid = s + c // 2
            if best_axis >= 0:
                axis_lo = clo[best_axis]
                scale = N_BINS * (1.0 - 1e-6) / (chi[best_axis] - axis_lo)
                i = s
                e = s + c - 1
                while i <= e:
                    j = idx[i]
                    if _bin(cen[j][best_axis], axis_lo, scale) < best_bin:
                        i += 1
                    else:
                        idx[i] = idx[e]
                        idx[e] = j
                        e -= 1
                mid = i
            out = ti.atomic_add(counters[1 + level], 2)
            out_tasks[out] = ti.Vector([node, 0, s, mid - s])
            out_tasks[out + 1] = ti.Vector([node, 1, mid, s + c - mid])
        if parent >= 0:
            nodes[parent, 2 * side] = _as_bits(lo, ref)
            nodes[parent, 2 * side + 1] = _as_bits(hi, 0)


@lean
@ti.kernel
def _gather(n: ti.i32, idx: ti.types.ndarray(dtype=ti.i32, ndim=1),
            tri_in: ti.types.ndarray(dtype=vec3, ndim=2),
            mat_in: ti.types.ndarray(dtype=ti.i32, ndim=1),
            tri: ti.types.ndarray(dtype=vec3, ndim=2),
            tri_nrm: ti.types.ndarray(dtype=vec3, ndim=2),
            tri_mat: ti.types.ndarray(dtype=ti.i32, ndim=1),
            tri_id: ti.types.ndarray(dtype=ti.i32, ndim=1)):
    for i in range(n):
        src = idx[i]
        v0 = tri_in[src, 0]
        tri[i, 0] = v0
        tri[i, 1] = tri_in[src, 1] - v0
        tri[i, 2] = tri_in[src, 2] - v0
        for k in ti.static(range(3)):
            tri_nrm[i, k] = tri_in[src, 3 + k]
        tri_mat[i] = mat_in[src]
        tri_id[i] = src

