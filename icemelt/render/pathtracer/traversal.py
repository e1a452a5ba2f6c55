"""Ray traversal of the :class:`~icemelt.render.pathtracer.bvh.LBVH`: ray-triangle and
ray-box tests, and the closest hit by a stack walk of the tree (nearer child first).

Same node layout and triangle storage as :mod:`icemelt.render.pathtracer.bvh`. The
brute-force query is the reference the tests compare the tree against.
"""
import taichi as ti

vec3 = ti.math.vec3
ivec2 = ti.math.ivec2
#: Traversal stack depth; an LBVH over 30-bit codes with index tie-breaks is at most
#: about 30 + log2(n) deep.
STACK_SIZE = 64
INF = 3.0e38


@ti.func
def intersect_triangle(tri: ti.template(), i: ti.i32, o, d, t_max: ti.f32):
    """Moeller-Trumbore test of ray o + t d against sorted triangle ``i``.

    Returns (t, u, v): t in (0, t_max) on a hit, else INF; u, v barycentrics of
    corners 1 and 2.
    """
    v0 = tri[i, 0]
    e1 = tri[i, 1] - v0
    e2 = tri[i, 2] - v0
    p = d.cross(e2)
    det = e1.dot(p)
    t_hit = INF
    u = 0.0
    v = 0.0
    if ti.abs(det) > 1e-30:
        inv = 1.0 / det
        s = o - v0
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
def _ray_box(lo, hi, o, inv_d, t_max: ti.f32) -> ti.f32:
    """Entry distance of the ray into box [lo, hi], or INF if it misses before t_max."""
    t0 = (lo - o) * inv_d
    t1 = (hi - o) * inv_d
    t_near = ti.min(t0, t1)
    t_far = ti.max(t0, t1)
    enter = ti.max(t_near.x, t_near.y, t_near.z, 0.0)
    leave = ti.min(t_far.x, t_far.y, t_far.z, t_max)
    return enter if enter <= leave else INF


@ti.func
def closest_hit(tri: ti.template(), child: ti.template(), box_lo: ti.template(),
                box_hi: ti.template(), n: ti.i32, o, d, t_max: ti.f32):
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
        stack = ti.Vector([0] * STACK_SIZE, dt=ti.i32)
        sp = 1
        stack[0] = 0
        while sp > 0:
            sp -= 1
            k = stack[sp]
            if k >= n - 1:
                i = k - (n - 1)
                t, u, v = intersect_triangle(tri, i, o, d, best_t)
                if t < best_t:
                    best, best_t, bu, bv = i, t, u, v
            else:
                c = child[k]
                ta = _ray_box(box_lo[c.x], box_hi[c.x], o, inv_d, best_t)
                tb = _ray_box(box_lo[c.y], box_hi[c.y], o, inv_d, best_t)
                near, far, t_near, t_far = c.x, c.y, ta, tb
                if tb < ta:
                    near, far, t_near, t_far = c.y, c.x, tb, ta
                # Push the far child first so the near one is visited first.
                if t_far < INF and sp < STACK_SIZE:
                    stack[sp] = far
                    sp += 1
                if t_near < INF and sp < STACK_SIZE:
                    stack[sp] = near
                    sp += 1
    return best, best_t, bu, bv


# ---------------------------------------------------------------- query kernels


@ti.kernel
def _query_bvh(tri: ti.types.ndarray(dtype=vec3, ndim=2),
               tri_id: ti.types.ndarray(dtype=ti.i32, ndim=1),
               child: ti.types.ndarray(dtype=ivec2, ndim=1),
               box_lo: ti.types.ndarray(dtype=vec3, ndim=1),
               box_hi: ti.types.ndarray(dtype=vec3, ndim=1), n: ti.i32,
               origins: ti.types.ndarray(dtype=vec3, ndim=1),
               dirs: ti.types.ndarray(dtype=vec3, ndim=1),
               hit_id: ti.types.ndarray(dtype=ti.i32, ndim=1),
               hit_t: ti.types.ndarray(dtype=ti.f32, ndim=1)):
    for r in range(origins.shape[0]):
        i, t, _u, _v = closest_hit(tri, child, box_lo, box_hi, n, origins[r], dirs[r], INF)
        hit_id[r] = tri_id[i] if i >= 0 else -1
        hit_t[r] = t if i >= 0 else INF


@ti.kernel
def _query_brute(tri: ti.types.ndarray(dtype=vec3, ndim=2),
                 tri_id: ti.types.ndarray(dtype=ti.i32, ndim=1), n: ti.i32,
                 origins: ti.types.ndarray(dtype=vec3, ndim=1),
                 dirs: ti.types.ndarray(dtype=vec3, ndim=1),
                 hit_id: ti.types.ndarray(dtype=ti.i32, ndim=1),
                 hit_t: ti.types.ndarray(dtype=ti.f32, ndim=1)):
    for r in range(origins.shape[0]):
        best = -1
        best_t = INF
        for i in range(n):
            t, _u, _v = intersect_triangle(tri, i, origins[r], dirs[r], best_t)
            if t < best_t:
                best, best_t = i, t
        hit_id[r] = tri_id[best] if best >= 0 else -1
        hit_t[r] = best_t


# ------------------------------------------------------------------ host side
