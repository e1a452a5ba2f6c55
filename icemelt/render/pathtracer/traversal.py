"""Ray traversal of the :class:`~icemelt.render.pathtracer.bvh.BVH`: ray-triangle and
ray-box tests, the closest hit by a stack walk of the tree (nearer child first) and an
any-hit walk for shadow rays.

Node layout: ``nodes`` (m, 4) ivec4, one 64-byte record per internal node holding
both children, so one visit reads one record and tests two boxes::

    nodes[k, 0] = (lo of child a, ref a)     nodes[k, 2] = (lo of child b, ref b)
    nodes[k, 1] = (hi of child a, 0)         nodes[k, 3] = (hi of child b, 0)

Box corners are f32 stored as their bits (``ti.bit_cast``). A ref >= 0 is the index
of an internal node; a ref < 0 is a leaf, ``~ref = 8 * first + (count - 1)``:
sorted triangles ``first .. first + count - 1`` (at most 8). Node 0 is the root;
nodes are in depth-first order, child a right after its parent.

Triangle storage (sorted by leaf): ``tri`` (n, 3) vec3 -- corner 0 and the edges
corner 1 - corner 0, corner 2 - corner 0 (m), what the Moeller-Trumbore test needs.
The brute-force query is the reference the tests compare the tree against.
"""
import taichi as ti

vec3 = ti.math.vec3
ivec4 = ti.math.ivec4
#: Traversal stack depth. The build splits by the median once a branch is
#: DEPTH_CAP deep, so a tree is at most DEPTH_CAP + log2(n) levels deep.
STACK_SIZE = 64
DEPTH_CAP = 36
LEAF_BITS = 3  # count - 1 in the low bits of ~ref
INF = 3.0e38


@ti.func
def leaf_ref(first: ti.i32, count: ti.i32) -> ti.i32:
    return -((first << LEAF_BITS) + (count - 1)) - 1


@ti.func
def intersect_triangle(tri: ti.template(), i: ti.i32, o, d, t_max: ti.f32):
    """Moeller-Trumbore test of ray o + t d against sorted triangle ``i``.

    Returns (t, u, v): t in (0, t_max) on a hit, else INF; u, v barycentrics of
    corners 1 and 2.
    """
    e1 = tri[i, 1]
    e2 = tri[i, 2]
    p = d.cross(e2)
    det = e1.dot(p)
    t_hit = INF
    u = 0.0
    v = 0.0
    if ti.abs(det) > 1e-30:
        inv = 1.0 / det
        s = o - tri[i, 0]
        u = s.dot(p) * inv
        if 0.0 <= u <= 1.0:
            q = s.cross(e1)
            v = d.dot(q) * inv
            if v >= 0.0 and u + v <= 1.0:
                t = e2.dot(q) * inv
                if 0.0 < t < t_max:
                    t_hit = t
    return t_hit, u, v


@ti.func
def _safe_inverse(d):
    tiny = 1e-20
    out = ti.Vector([0.0, 0.0, 0.0])
    for k in ti.static(range(3)):
        c = d[k]
        if ti.abs(c) < tiny:
            c = tiny if c >= 0.0 else -tiny
        out[k] = 1.0 / c
    return out


@ti.func
def _bits(r):
    return ti.Vector([ti.bit_cast(r.x, ti.f32), ti.bit_cast(r.y, ti.f32),
                      ti.bit_cast(r.z, ti.f32)])


@ti.func
def _ray_box(lo_bits, hi_bits, inv_d, o_inv, t_max: ti.f32) -> ti.f32:
    """Entry distance of the ray into the box, or INF if it misses before t_max.
    o_inv = o * inv_d, so each slab is one multiply-add."""
    t0 = _bits(lo_bits) * inv_d - o_inv
    t1 = _bits(hi_bits) * inv_d - o_inv
    t_near = ti.select(t0 < t1, t0, t1)
    t_far = ti.select(t0 < t1, t1, t0)
    enter = _max(_max(t_near.x, t_near.y), _max(t_near.z, 0.0))
    leave = _min(_min(t_far.x, t_far.y), _min(t_far.z, t_max))
    return enter if enter <= leave else INF


@ti.func
def _min(a, b):
    return a if a < b else b


@ti.func
def _max(a, b):
    return a if a > b else b


@ti.func
def _leaf_closest(tri: ti.template(), ref: ti.i32, o, d, best: ti.i32, best_t: ti.f32,
                  bu: ti.f32, bv: ti.f32):
    v = -ref - 1
    first = v >> LEAF_BITS
    for i in range(first, first + (v & ((1 << LEAF_BITS) - 1)) + 1):
        t, u, w = intersect_triangle(tri, i, o, d, best_t)
        if t < best_t:
            best, best_t, bu, bv = i, t, u, w
    return best, best_t, bu, bv


@ti.func
def closest_hit(nodes: ti.template(), tri: ti.template(), n: ti.i32, o, d, t_max: ti.f32):
    """Closest triangle along o + t d, t in (0, t_max).

    Returns (i, t, u, v): sorted triangle index (-1 on a miss), distance (m for a
    unit d) and barycentrics.
    """
    best = -1
    best_t = t_max
    bu = 0.0
    bv = 0.0
    if n > 0:
        inv_d = _safe_inverse(d)
        o_inv = o * inv_d
        stack = ti.Vector([0] * STACK_SIZE, dt=ti.i32)
        stack_t = ti.Vector([0.0] * STACK_SIZE, dt=ti.f32)
        sp = 0
        k = 0
        while k >= 0:
            ra = nodes[k, 0]
            rb = nodes[k, 2]
            ta = _ray_box(ra, nodes[k, 1], inv_d, o_inv, best_t)
            tb = _ray_box(rb, nodes[k, 3], inv_d, o_inv, best_t)
            a = ra.w
            b = rb.w
            if tb < ta:
                a, b, ta, tb = b, a, tb, ta
            k = -1
            if ta < INF:
                if a < 0:
                    best, best_t, bu, bv = _leaf_closest(tri, a, o, d, best, best_t, bu, bv)
                else:
                    k = a
            if tb < best_t:
                if b < 0:
                    best, best_t, bu, bv = _leaf_closest(tri, b, o, d, best, best_t, bu, bv)
                elif k < 0:
                    k = b
                elif sp < STACK_SIZE:
                    stack[sp] = b
                    stack_t[sp] = tb
                    sp += 1
            # Next: the near child, else the nearest pushed node still before best_t.
            while k < 0 and sp > 0:
                sp -= 1
                if stack_t[sp] < best_t:
                    k = stack[sp]
    return best, best_t, bu, bv


@ti.func
def _leaf_any(tri: ti.template(), ref: ti.i32, o, d, t_max: ti.f32) -> ti.i32:
    v = -ref - 1
    first = v >> LEAF_BITS
    hit = 0
    for i in range(first, first + (v & ((1 << LEAF_BITS) - 1)) + 1):
        if hit == 0:
            t, _u, _w = intersect_triangle(tri, i, o, d, t_max)
            if t < t_max:
                hit = 1
    return hit


@ti.func
def any_hit(nodes: ti.template(), tri: ti.template(), n: ti.i32, o, d, t_max: ti.f32) -> ti.i32:
    """1 if some triangle lies along o + t d with t in (0, t_max), else 0; the walk
    stops at the first one found (shadow rays)."""
    hit = 0
    if n > 0:
        inv_d = _safe_inverse(d)
        o_inv = o * inv_d
        stack = ti.Vector([0] * STACK_SIZE, dt=ti.i32)
        sp = 0
        k = 0
        while k >= 0:
            ra = nodes[k, 0]
            rb = nodes[k, 2]
            ta = _ray_box(ra, nodes[k, 1], inv_d, o_inv, t_max)
            tb = _ray_box(rb, nodes[k, 3], inv_d, o_inv, t_max)
            a = ra.w
            b = rb.w
            k = -1
            if ta < INF:
                if a < 0:
                    hit = _leaf_any(tri, a, o, d, t_max)
                else:
                    k = a
            if tb < INF and hit == 0:
                if b < 0:
                    hit = _leaf_any(tri, b, o, d, t_max)
                elif k < 0:
                    k = b
                elif sp < STACK_SIZE:
                    stack[sp] = b
                    sp += 1
            if hit != 0:
                k = -1
            elif k < 0 and sp > 0:
                sp -= 1
                k = stack[sp]
    return hit


# ---------------------------------------------------------------- query kernels


@ti.kernel
def _query_bvh(nodes: ti.types.ndarray(dtype=ivec4, ndim=2),
               tri: ti.types.ndarray(dtype=vec3, ndim=2),
               tri_id: ti.types.ndarray(dtype=ti.i32, ndim=1), n: ti.i32,
               origins: ti.types.ndarray(dtype=vec3, ndim=1),
               dirs: ti.types.ndarray(dtype=vec3, ndim=1), t_max: ti.f32,
               hit_id: ti.types.ndarray(dtype=ti.i32, ndim=1),
               hit_t: ti.types.ndarray(dtype=ti.f32, ndim=1),
               hit_any: ti.types.ndarray(dtype=ti.i32, ndim=1)):
    for r in range(origins.shape[0]):
        i, t, _u, _v = closest_hit(nodes, tri, n, origins[r], dirs[r], t_max)
        hit_id[r] = tri_id[i] if i >= 0 else -1
        hit_t[r] = t if i >= 0 else INF
        hit_any[r] = any_hit(nodes, tri, n, origins[r], dirs[r], t_max)


@ti.kernel
def _query_brute(tri: ti.types.ndarray(dtype=vec3, ndim=2),
                 tri_id: ti.types.ndarray(dtype=ti.i32, ndim=1), n: ti.i32,
                 origins: ti.types.ndarray(dtype=vec3, ndim=1),
                 dirs: ti.types.ndarray(dtype=vec3, ndim=1), t_max: ti.f32,
                 hit_id: ti.types.ndarray(dtype=ti.i32, ndim=1),
                 hit_t: ti.types.ndarray(dtype=ti.f32, ndim=1),
                 hit_any: ti.types.ndarray(dtype=ti.i32, ndim=1)):
    for r in range(origins.shape[0]):
        best = -1
        best_t = t_max
        for i in range(n):
            t, _u, _v = intersect_triangle(tri, i, origins[r], dirs[r], best_t)
            if t < best_t:
                best, best_t = i, t
        hit_id[r] = tri_id[best] if best >= 0 else -1
        hit_t[r] = best_t if best >= 0 else INF
        hit_any[r] = 1 if best >= 0 else 0
