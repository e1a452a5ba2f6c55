"""A linear BVH over triangles, built on the device (Karras 2012).

Build, every frame, in four passes:

1. ``_morton_codes`` (kernel): 30-bit Morton code of each triangle centroid,
   quantised on a 1024^3 grid over the box of all centroids;
2. sort by code: ``numpy.argsort`` on the host (stable). The codes are 4 bytes per
   triangle, so the round trip is small next to the build; a device radix sort
   can replace it without changing anything else;
3. ``_gather`` + ``_build_hierarchy`` (kernels): triangles reordered by code, then
   the binary radix tree of Karras 2012 ("Maximizing parallelism in the
   construction of BVHs, octrees, and k-d trees", HPG 2012), one thread per
   internal node; equal codes are told apart by their index (the paper's
   tie-break, section 4);
4. bottom-up refit: ``_node_depth`` (kernel) gives each internal node its depth,
   the host buckets the nodes by depth (``numpy.argsort``, 4 bytes per node), then
   ``_leaf_boxes`` and one ``_refit_level`` launch per level, deepest first, write
   each node's box as the union of its children's. Karras' single-pass scheme
   (the second thread to reach a node, told by an atomic counter, refits it) needs
   a memory fence between the box stores and the counter that Taichi does not
   offer on every backend: on Vulkan (lavapipe) it read stale boxes. The level
   passes need none, cost about 30-60 launches, and give the same tree.

Node layout, for ``n`` triangles: internal nodes ``0 .. n-2`` (the root is 0),
leaves ``n-1 .. 2n-2``; leaf ``n-1+i`` holds sorted triangle ``i``. With one
triangle the root is that leaf. Arrays are Taichi ndarrays that grow by half
when a frame has more triangles than any before, so the kernels compile once per
process whatever the triangle count.

Triangle storage (sorted): ``tri`` (n, 6) vec3 f32 -- corners 0..2 (m) then the
shading normal at each corner; ``tri_mat`` (n,) i32 material index; ``tri_id``
(n,) i32 index of the triangle in the caller's input.
"""

import logging
import time
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np
import taichi as ti

from icemelt.render.pathtracer.traversal import (  # noqa: F401  (re-exported)
    INF, STACK_SIZE, _query_brute, _query_bvh, closest_hit, intersect_triangle)

log = logging.getLogger(__name__)

vec3 = ti.math.vec3
ivec2 = ti.math.ivec2
_GROWTH = 1.5


# ----------------------------------------------------------------- build kernels


@ti.func
def _expand_bits(v: ti.u32) -> ti.u32:
    """Spread the low 10 bits of ``v`` to every third bit (bit i -> bit 3i)."""
    v = (v * ti.u32(0x00010001)) & ti.u32(0xFF0000FF)
    v = (v * ti.u32(0x00000101)) & ti.u32(0x0F00F00F)
    v = (v * ti.u32(0x00000011)) & ti.u32(0xC30C30C3)
    v = (v * ti.u32(0x00000005)) & ti.u32(0x49249249)
    return v


@ti.kernel
def _morton_codes(tri: ti.types.ndarray(dtype=vec3, ndim=2), n: ti.i32, lo: vec3,
                  inv_extent: vec3, codes: ti.types.ndarray(dtype=ti.i32, ndim=1)):
    for i in range(n):
        c = (tri[i, 0] + tri[i, 1] + tri[i, 2]) / 3.0
        q = ti.math.clamp((c - lo) * inv_extent * 1024.0, 0.0, 1023.0)
        code = (_expand_bits(ti.cast(q.x, ti.u32)) << ti.u32(2)) \
            | (_expand_bits(ti.cast(q.y, ti.u32)) << ti.u32(1)) \
            | _expand_bits(ti.cast(q.z, ti.u32))
        codes[i] = ti.cast(code, ti.i32)


@ti.kernel
def _gather(n: ti.i32, order: ti.types.ndarray(dtype=ti.i32, ndim=1),
            tri_in: ti.types.ndarray(dtype=vec3, ndim=2),
            mat_in: ti.types.ndarray(dtype=ti.i32, ndim=1),
            codes_in: ti.types.ndarray(dtype=ti.i32, ndim=1),
            tri: ti.types.ndarray(dtype=vec3, ndim=2),
            tri_mat: ti.types.ndarray(dtype=ti.i32, ndim=1),
            tri_id: ti.types.ndarray(dtype=ti.i32, ndim=1),
            codes: ti.types.ndarray(dtype=ti.i32, ndim=1)):
    for i in range(n):
        src = order[i]
        for k in ti.static(range(6)):
            tri[i, k] = tri_in[src, k]
        tri_mat[i] = mat_in[src]
        tri_id[i] = src
        codes[i] = codes_in[src]


@ti.func
def _delta(codes: ti.template(), n: ti.i32, i: ti.i32, j: ti.i32) -> ti.i32:
    """Length of the common prefix of keys i and j; -1 when j is out of range."""
    r = -1
    if 0 <= j < n:
        ci = codes[i]
        cj = codes[j]
        if ci == cj:
            r = 32 + ti.math.clz(i ^ j)
        else:
            r = ti.math.clz(ci ^ cj)
    return r


@ti.kernel
def _build_hierarchy(codes: ti.types.ndarray(dtype=ti.i32, ndim=1), n: ti.i32,
                     child: ti.types.ndarray(dtype=ivec2, ndim=1),
                     parent: ti.types.ndarray(dtype=ti.i32, ndim=1)):
    parent[0] = -1
    for i in range(n - 1):
        # Direction of the range: towards the neighbour with the longer prefix.
        d = 1 if _delta(codes, n, i, i + 1) > _delta(codes, n, i, i - 1) else -1
        d_min = _delta(codes, n, i, i - d)
        l_max = 2
        while _delta(codes, n, i, i + l_max * d) > d_min:
            l_max *= 2
        l = 0
        t = l_max // 2
        while t >= 1:
            if _delta(codes, n, i, i + (l + t) * d) > d_min:
                l += t
            t //= 2
        j = i + l * d
        d_node = _delta(codes, n, i, j)
        # Binary search for the split: t = ceil(l/2), ceil(l/4), ..., 1.
        s = 0
        t = l
        while t > 1:
            t = (t + 1) // 2
            if _delta(codes, n, i, i + (s + t) * d) > d_node:
                s += t
        gamma = i + s * d + ti.min(d, 0)
        left = gamma + n - 1 if ti.min(i, j) == gamma else gamma
        right = gamma + n if ti.max(i, j) == gamma + 1 else gamma + 1
        child[i] = ivec2(left, right)
        parent[left] = i
        parent[right] = i


@ti.kernel
def _node_depth(parent: ti.types.ndarray(dtype=ti.i32, ndim=1), n: ti.i32,
                depth: ti.types.ndarray(dtype=ti.i32, ndim=1)):
    for i in range(n - 1):
        d = 0
        p = parent[i]
        while p >= 0:
            d += 1
            p = parent[p]
        depth[i] = d


@ti.kernel
def _leaf_boxes(tri: ti.types.ndarray(dtype=vec3, ndim=2), n: ti.i32,
                box_lo: ti.types.ndarray(dtype=vec3, ndim=1),
                box_hi: ti.types.ndarray(dtype=vec3, ndim=1)):
    for i in range(n):
        box_lo[i + n - 1] = ti.min(tri[i, 0], tri[i, 1], tri[i, 2])
        box_hi[i + n - 1] = ti.max(tri[i, 0], tri[i, 1], tri[i, 2])


@ti.kernel
def _refit_level(nodes: ti.types.ndarray(dtype=ti.i32, ndim=1), start: ti.i32, count: ti.i32,
                 child: ti.types.ndarray(dtype=ivec2, ndim=1),
                 box_lo: ti.types.ndarray(dtype=vec3, ndim=1),
                 box_hi: ti.types.ndarray(dtype=vec3, ndim=1)):
    for k in range(count):
        i = nodes[start + k]
        c = child[i]
        box_lo[i] = ti.min(box_lo[c.x], box_lo[c.y])
        box_hi[i] = ti.max(box_hi[c.x], box_hi[c.y])


@dataclass(frozen=True)
class BuildStats:
    """Timings of one build (ms) and its size."""

    n_triangles: int
    upload_ms: float
    morton_ms: float
    sort_ms: float
    hierarchy_ms: float
    refit_ms: float

    @property
    def total_ms(self) -> float:
        return self.upload_ms + self.morton_ms + self.sort_ms + self.hierarchy_ms + self.refit_ms


def smooth_corner_normals(vertices: np.ndarray, faces: np.ndarray,
                          vertex_normals: Optional[np.ndarray],
                          crease_deg: float = 35.0) -> np.ndarray:
    """Shading normal per triangle corner, (F, 3, 3) float32, unit.

    A corner takes the mesh's vertex normal where it is within ``crease_deg`` of the
    face normal (smooth surfaces such as marching-cubes meshes), else the face
    normal (sharp edges such as the corners of a box stay sharp).
    """
    tri = vertices[faces].astype(np.float64)
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-30)
    corner = np.repeat(fn[:, None, :], 3, axis=1)
    if vertex_normals is not None and len(vertex_normals) == len(vertices):
        vn = np.asarray(vertex_normals, dtype=np.float64)[faces]
        vn /= np.maximum(np.linalg.norm(vn, axis=2, keepdims=True), 1e-30)
        ok = np.einsum("fkc,fc->fk", vn, fn) > np.cos(np.radians(crease_deg))
        corner[ok] = vn[ok]
    return corner.astype(np.float32)


class LBVH:
    """Device triangle store and its BVH, rebuilt per frame with :meth:`build`.

    Attributes after a build: ``n`` (triangles), ``tri``, ``tri_mat``, ``tri_id``,
    ``child`` (n-1,) ivec2, ``box_lo``/``box_hi`` (2n-1,) vec3 m; ndarrays may be
    longer than needed (capacity).
    """

    def __init__(self, capacity: int = 1024):
        self.n = 0
        self.capacity = 0
        self.bounds = (np.zeros(3, np.float32), np.zeros(3, np.float32))
        self.depth = 0
        self._allocate(max(int(capacity), 2))

    def _allocate(self, cap: int) -> None:
        self.capacity = cap
        self._tri_in = ti.ndarray(vec3, (cap, 6))
        self._mat_in = ti.ndarray(ti.i32, cap)
        self._codes_in = ti.ndarray(ti.i32, cap)
        self._order = ti.ndarray(ti.i32, cap)
        self._codes = ti.ndarray(ti.i32, cap)
        self.tri = ti.ndarray(vec3, (cap, 6))
        self.tri_mat = ti.ndarray(ti.i32, cap)
        self.tri_id = ti.ndarray(ti.i32, cap)
        self.child = ti.ndarray(ivec2, cap)
        self._parent = ti.ndarray(ti.i32, 2 * cap)
        self._depth = ti.ndarray(ti.i32, cap)
        self._level_nodes = ti.ndarray(ti.i32, cap)
        self.box_lo = ti.ndarray(vec3, 2 * cap)
        self.box_hi = ti.ndarray(vec3, 2 * cap)

    def build(self, corners: np.ndarray, normals: Optional[np.ndarray] = None,
              materials: Optional[np.ndarray] = None) -> BuildStats:
        """Store triangles and build the tree.

        corners: (n, 3, 3) float, triangle corner positions (m); normals: (n, 3, 3)
        shading normal per corner (default: the face normal); materials: (n,) int
        material index per triangle (default 0). n may be 0 (nothing to hit).
        """
        t0 = time.perf_counter()
        corners = np.asarray(corners, dtype=np.float32).reshape(-1, 3, 3)
        n = corners.shape[0]
        if normals is None:
            fn = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
            fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-30)
            normals = np.repeat(fn[:, None, :], 3, axis=1)
        normals = np.asarray(normals, dtype=np.float32).reshape(n, 3, 3)
        mats = (np.zeros(n, np.int32) if materials is None
                else np.asarray(materials, dtype=np.int32).reshape(n))
        self.n = n
        if n == 0:
            return BuildStats(0, 0.0, 0.0, 0.0, 0.0, 0.0)
        if n > self.capacity:
            self._allocate(max(n, int(self.capacity * _GROWTH) + 1))
            log.debug("BVH capacity grown to %d triangles", self.capacity)
        packed = np.zeros((self.capacity, 6, 3), np.float32)
        packed[:n, :3] = corners
        packed[:n, 3:] = normals
        mat_pad = np.zeros(self.capacity, np.int32)
        mat_pad[:n] = mats
        self._tri_in.from_numpy(packed)
        self._mat_in.from_numpy(mat_pad)
        centroids = corners.mean(axis=1)
        lo = centroids.min(axis=0)
        ext = np.maximum(centroids.max(axis=0) - lo, 1e-12)
        self.bounds = (corners.reshape(-1, 3).min(axis=0), corners.reshape(-1, 3).max(axis=0))
        ti.sync()
        t1 = time.perf_counter()
        _morton_codes(self._tri_in, n, vec3(*lo), vec3(*(1.0 / ext)), self._codes_in)
        codes = self._codes_in.to_numpy()[:n]
        t2 = time.perf_counter()
        order = np.zeros(self.capacity, np.int32)
        order[:n] = np.argsort(codes, kind="stable")
        self._order.from_numpy(order)
        t3 = time.perf_counter()
        _gather(n, self._order, self._tri_in, self._mat_in, self._codes_in,
                self.tri, self.tri_mat, self.tri_id, self._codes)
        _build_hierarchy(self._codes, n, self.child, self._parent)
        ti.sync()
        t4 = time.perf_counter()
        self._refit(n)
        ti.sync()
        t5 = time.perf_counter()
        ms = lambda a, b: 1e3 * (b - a)  # noqa: E731
        stats = BuildStats(n, ms(t0, t1), ms(t1, t2), ms(t2, t3), ms(t3, t4), ms(t4, t5))
        log.debug("BVH over %d triangles built in %.1f ms", n, stats.total_ms)
        return stats

    def _refit(self, n: int) -> None:
        """Boxes of all nodes, level by level from the deepest (see the module docstring)."""
        _leaf_boxes(self.tri, n, self.box_lo, self.box_hi)
        if n < 2:
            return
        _node_depth(self._parent, n, self._depth)
        depth = self._depth.to_numpy()[:n - 1]
        order = np.zeros(self.capacity, np.int32)
        order[:n - 1] = np.argsort(-depth, kind="stable")
        self._level_nodes.from_numpy(order)
        per_level = np.bincount(depth)
        start = 0
        for d in range(len(per_level) - 1, -1, -1):
            count = int(per_level[d])
            if count:
                _refit_level(self._level_nodes, start, count, self.child, self.box_lo, self.box_hi)
            start += count
        self.depth = len(per_level)

    def _rays(self, origins, dirs) -> Tuple[ti.Ndarray, ti.Ndarray, ti.Ndarray, ti.Ndarray]:
        origins = np.ascontiguousarray(origins, dtype=np.float32).reshape(-1, 3)
        dirs = np.ascontiguousarray(dirs, dtype=np.float32).reshape(-1, 3)
        m = origins.shape[0]
        o = ti.ndarray(vec3, m)
        d = ti.ndarray(vec3, m)
        o.from_numpy(origins)
        d.from_numpy(dirs)
        return o, d, ti.ndarray(ti.i32, m), ti.ndarray(ti.f32, m)

    def closest_hits(self, origins: np.ndarray, dirs: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Closest hit per ray through the tree: (triangle index in the build input, -1 on a
        miss; t, inf on a miss). origins, dirs: (m, 3) float (m, and any length)."""
        o, d, hid, ht = self._rays(origins, dirs)
        _query_bvh(self.tri, self.tri_id, self.child, self.box_lo, self.box_hi, self.n,
                   o, d, hid, ht)
        return hid.to_numpy(), _inf(ht.to_numpy())

    def closest_hits_brute(self, origins: np.ndarray, dirs: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """As :meth:`closest_hits`, testing every triangle (the reference for the tree)."""
        o, d, hid, ht = self._rays(origins, dirs)
        _query_brute(self.tri, self.tri_id, self.n, o, d, hid, ht)
        return hid.to_numpy(), _inf(ht.to_numpy())


def _inf(t: np.ndarray) -> np.ndarray:
    t = t.astype(np.float64)
    t[t >= INF] = np.inf
    return t
