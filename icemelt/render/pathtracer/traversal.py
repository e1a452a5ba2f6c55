"""Ray traversal of the :class:`~icemelt.render.pathtracer.bvh.BVH`: ray-triangle and
ray-box tests, the closest hit by a stack walk of the 8-wide tree (nearest child
first) and an any-hit walk for shadow rays.

The walks use the wide nodes of :mod:`.bvh_wide` (``nodes``: 8 rows of 8 f32
lanes a node, lo x, hi x, lo y, hi y, lo z, hi z, ref bits, the node's own box, node
k at row 8 k of a 1-D array), 8 boxes per visit, and its leaf blocks (``blocks``: 10
rows a block, corner 0, edge 1, edge 2 by component, then the sorted triangle index
bits, block b at row 10 b), 8 triangles per leaf. The binary records the build
makes (kept for checks and the collapse) are ``(m, 4)`` ivec4, one 64-byte record
per internal node holding both children::

    nodes[k, 0] = (lo of child a, ref a)     nodes[k, 2] = (lo of child b, ref b)
    nodes[k, 1] = (hi of child a, 0)         nodes[k, 3] = (hi of child b, 0)

Box corners are f32 stored as their bits (``ti.bit_cast``). In both trees a ref >= 0
is the index of an internal node; a binary ref < 0 is a leaf, ``~ref = 8 * first +
(count - 1)``: sorted triangles ``first .. first + count - 1`` (at most 8); a wide
ref < 0 is the leaf's block, ``~ref``. Node 0 is the root; binary nodes are in
depth-first order, child a right after its parent.

Triangle storage (sorted by leaf): ``tri`` (n, 3) vec3 -- corner 0 and the edges
corner 1 - corner 0, corner 2 - corner 0 (m), what the Moeller-Trumbore test needs
(the blocks hold the same numbers side by side for the walks; ``tri`` gives a hit's
normal and serves the brute-force query).
The brute-force query is the reference the tests compare the tree against.
"""
import taichi as ti

from icemelt.runtime import lean

vec3 = ti.math.vec3
vec8 = ti.types.vector(8, ti.f32)
#: Traversal stack depth. The build splits by the median once a branch is
#: DEPTH_CAP deep, so a binary tree is at most DEPTH_CAP + log2(n) levels deep, the
#: wide tree no deeper, and a walk keeps at most one stack entry per wide level.
STACK_SIZE = 64
DEPTH_CAP = 36
LEAF_BITS = 3  # count - 1 in the low bits of ~ref
#: Rows of 8 lanes per wide node and per leaf block. The arrays are 1-D (row k * rows
#: + r): a constant row count makes a row's address a shift and an add, where a 2-D
#: ndarray's runtime row stride costs a multiply on the walk's critical path.
NODE_ROWS = 8
BLOCK_ROWS = 10
INF = 3.0e38
#: Key of a lane whose box the ray misses (the bits of the largest finite f32).
KEY_INF = 0x7F7FFFFF
#: A ray set up for a walk (:func:`_begin`) and the walk's state (:func:`_step`).
Ray = ti.types.struct(o=vec3, d=vec3, inv=vec3, oi=vec3, rows=ti.types.vector(7, ti.i32),
                      enters=ti.i32)
Walk = ti.types.struct(k=ti.i32, sp=ti.i32, best=ti.i32, best_t=ti.f32, bu=ti.f32, bv=ti.f32)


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
def _min(a, b):
    return a if a < b else b


@ti.func
def _max(a, b):
    return a if a > b else b


@ti.func
def _min8(v):
    """Least of the 8 lanes of ``v`` (a tree of selects: 3 steps, vectorizable)."""
    return _min(_min(_min(v[0], v[1]), _min(v[2], v[3])), _min(_min(v[4], v[5]), _min(v[6], v[7])))


@ti.func
def _leaf(blocks: ti.template(), b: ti.i32, o, d, w: ti.template(), lane0: ti.i32):
    """Test the (up to 8) triangles of leaf block ``b`` at once, Moeller-Trumbore in
    8-wide vector arithmetic; keeps the nearest hit in the walk state ``w``.

    As in the walk, each lane's hit is an integer key (distance bits, lane in the low
    3 bits) and one minimum over the lanes picks the nearest: written this way the
    compiler keeps the 8 tests in vector registers (about 18 ns for 8 triangles
    against 67 ns for 8 scalar tests with early exits). The hit's t, u, v are read
    from its lane."""
    best_t = w.best_t
    r = b * BLOCK_ROWS
    v0x, v0y, v0z = blocks[r], blocks[r + 1], blocks[r + 2]
    e1x, e1y, e1z = blocks[r + 3], blocks[r + 4], blocks[r + 5]
    e2x, e2y, e2z = blocks[r + 6], blocks[r + 7], blocks[r + 8]
    key = ti.Vector([0] * 8, dt=ti.i32)
    tt = ti.Vector([0.0] * 8)
    uu = ti.Vector([0.0] * 8)
    vv = ti.Vector([0.0] * 8)
    for j in ti.static(range(8)):
        px = d.y * e2z[j] - d.z * e2y[j]
        py = d.z * e2x[j] - d.x * e2z[j]
        pz = d.x * e2y[j] - d.y * e2x[j]
        det = e1x[j] * px + e1y[j] * py + e1z[j] * pz
        live = ti.abs(det) > 1e-30
        inv = 1.0 / (det if live else 1.0)
        sx = o.x - v0x[j]
        sy = o.y - v0y[j]
        sz = o.z - v0z[j]
        u = (sx * px + sy * py + sz * pz) * inv
        qx = sy * e1z[j] - sz * e1y[j]
        qy = sz * e1x[j] - sx * e1z[j]
        qz = sx * e1y[j] - sy * e1x[j]
        v = (d.x * qx + d.y * qy + d.z * qz) * inv
        t = (e2x[j] * qx + e2y[j] * qy + e2z[j] * qz) * inv
        ok = live & (u >= 0.0) & (v >= 0.0) & (u + v <= 1.0) & (t > 0.0) & (t < best_t)
        key[j] = ((ti.bit_cast(t, ti.i32) & ~7) | (lane0 + j)) if ok else KEY_INF
        tt[j] = t
        uu[j] = u
        vv[j] = v
    near = _min8(key)
    if near != KEY_INF:
        lane = near & 7
        w.best = ti.bit_cast(blocks[r + 9][lane], ti.i32)
        w.best_t, w.bu, w.bv = tt[lane], uu[lane], vv[lane]


@ti.func
def walk_stack():
    """A stack (keys, entries) for :func:`closest_hit` and :func:`any_hit`: make one
    per thread and pass it to every walk (zeroing it per walk would cost a sixth of a
    short walk). An entry is a node's 8 child keys and (its first row, nearest key left)."""
    return (ti.Matrix([[0] * 8 for _ in ti.static(range(STACK_SIZE))], dt=ti.i32),
            ti.Matrix([[0] * 2 for _ in ti.static(range(STACK_SIZE))], dt=ti.i32))


@ti.func
def _begin(nodes: ti.template(), o, d, t_max: ti.f32):
    """Set-up of a walk along o + t d: the :data:`Ray` (1 / d, o / d, the rows of the
    near and far planes of each axis (lo or hi by the direction's sign) and the lane
    base, ``enters`` 1 if the ray enters the root's own box before t_max else 0)."""
    inv = _safe_inverse(d)
    oi = o * inv
    nx = 0 if inv.x >= 0.0 else 1
    ny = 2 if inv.y >= 0.0 else 3
    nz = 4 if inv.z >= 0.0 else 5
    # The root's own box first: most rays of a frame miss the objects altogether.
    own = nodes[7]
    # Lane numbers of the keys as lane0 + j, lane0 = 0 read from the tree (lanes 6, 7
    # of the own-box row): with literal j the compiler folds `| 0` and `(x & ~7) | 7`
    # and rebuilds the key vector by shuffles, about 12 more instructions a visit.
    lane0 = ti.bit_cast(own[6], ti.i32)
    t0 = (ti.Vector([own[0], own[1], own[2]]) * inv - oi)
    t1 = (ti.Vector([own[3], own[4], own[5]]) * inv - oi)
    t_in = _max(_max(_max(_min(t0.x, t1.x), _min(t0.y, t1.y)), _min(t0.z, t1.z)), 0.0)
    t_out = _min(_min(_min(_max(t0.x, t1.x), _max(t0.y, t1.y)), _max(t0.z, t1.z)), t_max)
    rows = ti.Vector([nx, ny, nz, 1 - nx, 5 - ny, 9 - nz, lane0], dt=ti.i32)
    return Ray(o=o, d=d, inv=inv, oi=oi, rows=rows, enters=1 if t_in <= t_out else 0)


@ti.func
def _step(nodes: ti.template(), blocks: ti.template(), ray, w: ti.template(),
          skey: ti.template(), snode: ti.template(), shadow: ti.template()):
    """One step of the walk of ``ray`` (a :data:`Ray`) in the walk state ``w`` (a
    :data:`Walk`, updated in place): visit node or leaf ``w.k``, then, unless it went
    down to a child, pop the next one. Returns going: 0 when the walk is over."""
    inv = ray.inv
    oi = ray.oi
    rows = ray.rows
    k = w.k
    sp = w.sp
    lane0 = rows[6]
    going = 1
    down = 0
    if k >= 0:
        row = k * NODE_ROWS
        lx = nodes[row + rows[0]]
        ly = nodes[row + rows[1]]
        lz = nodes[row + rows[2]]
        hx = nodes[row + rows[3]]
        hy = nodes[row + rows[4]]
        hz = nodes[row + rows[5]]
        key = ti.Vector([0] * 8, dt=ti.i32)
        for j in ti.static(range(8)):
            t_in = _max(_max(lx[j] * inv.x - oi.x, ly[j] * inv.y - oi.y),
                        _max(lz[j] * inv.z - oi.z, 0.0))
            t_out = _min(_min(hx[j] * inv.x - oi.x, hy[j] * inv.y - oi.y),
                         _min(hz[j] * inv.z - oi.z, w.best_t))
            key[j] = ((ti.bit_cast(t_in, ti.i32) & ~7) | (lane0 + j)) if t_in <= t_out else KEY_INF
        near = _min8(key)
        if near != KEY_INF:
            # Written always, kept when another child was hit (no branch to mispredict).
            rest = ti.Vector([0] * 8, dt=ti.i32)
            for j in ti.static(range(8)):
                rest[j] = KEY_INF if key[j] == near else key[j]
                skey[sp, j] = rest[j]
            second = _min8(rest)
            snode[sp, 0] = row
            snode[sp, 1] = second
            sp = _min(sp + (1 if second != KEY_INF else 0), STACK_SIZE - 1)
            k = ti.bit_cast(nodes[row + 6][near & 7], ti.i32)
            down = 1
    else:
        _leaf(blocks, ~k, ray.o, ray.d, w, lane0)
        if ti.static(shadow):
            if w.best >= 0:
                sp = 0
    if down == 0:
        going = 0
        limit = ti.bit_cast(w.best_t, ti.i32)
        while sp > 0:
            sp -= 1
            # The entry's nearest lane left is kept beside it: an entry beyond the hit
            # is dropped without reading its keys.
            near = snode[sp, 1]
            if (near & ~7) <= limit:
                lane = near & 7
                k = ti.bit_cast(nodes[snode[sp, 0] + 6][lane], ti.i32)
                skey[sp, lane] = KEY_INF
                left = ti.Vector([0] * 8, dt=ti.i32)
                for j in ti.static(range(8)):
                    left[j] = skey[sp, j]
                second = _min8(left)
                snode[sp, 1] = second
                sp += 1 if (second & ~7) <= limit else 0
                going = 1
                break
    w.k = k
    w.sp = sp
    return going


@ti.func
def _walk(nodes: ti.template(), blocks: ti.template(), o, d, t_max: ti.f32,
          skey: ti.template(), snode: ti.template(), shadow: ti.template()):
    """The walk of the 8-wide tree shared by :func:`closest_hit` and :func:`any_hit`.

    A visit tests the node's 8 boxes and goes on to the nearest child hit. Each
    child hit is a key: the bits of its entry distance (a float >= 0, so the bits
    order as integers) with the lane number in the low 3 bits, so one minimum over
    the 8 lanes gives the nearest child and its lane. The other children hit stay on
    the stack as one entry (its 8 keys, the lane taken set to KEY_INF, beside the
    node and the nearest key left); a pop takes the nearest child left in the top
    entry, so children are visited nearest first at every level without sorting, and
    an entry whose nearest child lies beyond the closest hit so far is dropped whole
    without reading its keys. The stack holds at most one entry per level of the
    tree. ``shadow``: stop at the first hit.
    """
    ray = _begin(nodes, o, d, t_max)
    w = Walk(k=0, sp=0, best=-1, best_t=t_max, bu=0.0, bv=0.0)
    going = ray.enters
    while going != 0:
        going = _step(nodes, blocks, ray, w, skey, snode, shadow)
    return w.best, w.best_t, w.bu, w.bv


@ti.func
def closest_hit_pair(nodes: ti.template(), blocks: ti.template(), n: ti.i32, oa, da,
                     live_a: ti.i32, ob, db, live_b: ti.i32, t_max: ti.f32,
                     ska: ti.template(), sna: ti.template(), skb: ti.template(),
                     snb: ti.template()):
    """:func:`closest_hit` of two rays a and b (each only where live != 0) walked
    together, a step of one then a step of the other (each with its own stack): a
    walk is one chain of dependent loads and tests, and two independent chains keep
    the core busy where one leaves it waiting (15-18 % faster than one walk after
    the other). Returns (ia, ta, ua, va, ib, tb, ub, vb) as closest_hit's."""
    idle = Ray(o=oa, d=da, inv=ti.Vector([0.0] * 3), oi=ti.Vector([0.0] * 3),
               rows=ti.Vector([0] * 7), enters=0)
    ray_a = idle
    ray_b = idle
    if n > 0 and live_a != 0:
        ray_a = _begin(nodes, oa, da, t_max)
    if n > 0 and live_b != 0:
        ray_b = _begin(nodes, ob, db, t_max)
    ga = ray_a.enters
    gb = ray_b.enters
    wa = Walk(k=0, sp=0, best=-1, best_t=t_max, bu=0.0, bv=0.0)
    wb = Walk(k=0, sp=0, best=-1, best_t=t_max, bu=0.0, bv=0.0)
    while ga + gb != 0:
        if ga != 0:
            ga = _step(nodes, blocks, ray_a, wa, ska, sna, False)
        if gb != 0:
            gb = _step(nodes, blocks, ray_b, wb, skb, snb, False)
    ia, ta, ua, va = wa.best, wa.best_t, wa.bu, wa.bv
    ib, tb, ub, vb = wb.best, wb.best_t, wb.bu, wb.bv
    return ia, ta, ua, va, ib, tb, ub, vb


@ti.func
def closest_hit(nodes: ti.template(), blocks: ti.template(), n: ti.i32, o, d, t_max: ti.f32,
                skey: ti.template(), snode: ti.template()):
    """Closest triangle along o + t d, t in (0, t_max); skey, snode from :func:`walk_stack`.

    Returns (i, t, u, v): sorted triangle index (-1 on a miss), distance (m for a
    unit d) and barycentrics.
    """
    best = -1
    best_t = t_max
    bu = 0.0
    bv = 0.0
    if n > 0:
        best, best_t, bu, bv = _walk(nodes, blocks, o, d, t_max, skey, snode, False)
    return best, best_t, bu, bv


@ti.func
def any_hit(nodes: ti.template(), blocks: ti.template(), n: ti.i32, o, d, t_max: ti.f32,
            skey: ti.template(), snode: ti.template()) -> ti.i32:
    """1 if some triangle lies along o + t d with t in (0, t_max), else 0; the walk
    stops at the first one found (shadow rays)."""
    hit = 0
    if n > 0:
        best, _t, _u, _v = _walk(nodes, blocks, o, d, t_max, skey, snode, True)
        hit = 1 if best >= 0 else 0
    return hit


# ---------------------------------------------------------------- query kernels


@lean
@ti.kernel
def _query(nodes: ti.types.ndarray(dtype=vec8, ndim=1),
           blocks: ti.types.ndarray(dtype=vec8, ndim=1),
           tri: ti.types.ndarray(dtype=vec3, ndim=2),
           tri_id: ti.types.ndarray(dtype=ti.i32, ndim=1), n: ti.i32,
           origins: ti.types.ndarray(dtype=vec3, ndim=1),
           dirs: ti.types.ndarray(dtype=vec3, ndim=1), t_max: ti.f32,
           hit_id: ti.types.ndarray(dtype=ti.i32, ndim=1),
           hit_t: ti.types.ndarray(dtype=ti.f32, ndim=1),
           hit_uv: ti.types.ndarray(dtype=ti.math.vec2, ndim=1),
           hit_any: ti.types.ndarray(dtype=ti.i32, ndim=1), brute: ti.template()):
    """Closest and any hit of every ray: by the tree walks, or (``brute``) by testing
    every triangle, the reference the tests compare the tree against."""
    for r in range(origins.shape[0]):
        best = -1
        best_t = t_max
        bu = 0.0
        bv = 0.0
        found = 0
        if ti.static(brute):
            for i in range(n):
                t, u, v = intersect_triangle(tri, i, origins[r], dirs[r], best_t)
                if t < best_t:
                    best, best_t, bu, bv = i, t, u, v
            found = 1 if best >= 0 else 0
        else:
            skey, snode = walk_stack()
            best, best_t, bu, bv = closest_hit(nodes, blocks, n, origins[r], dirs[r], t_max,
                                               skey, snode)
            found = any_hit(nodes, blocks, n, origins[r], dirs[r], t_max, skey, snode)
        hit_id[r] = tri_id[best] if best >= 0 else -1
        hit_t[r] = best_t if best >= 0 else INF
        hit_uv[r] = ti.Vector([bu, bv])
        hit_any[r] = found
