"""A bounding volume hierarchy over triangles, rebuilt per frame (binned SAH).

Build, every frame (:meth:`BVH.build`):

1. upload the triangles; ``_prepare`` (kernel) gives each its box and box centre;
2. top down, one ``_split_level`` launch per tree level (see
   :mod:`icemelt.render.pathtracer.bvh_build`): every range of triangles of the
   level is split where the surface area heuristic over 12 centroid bins per axis
   is least, or becomes a leaf of at most ``leaf_max`` (default 8) triangles (one
   8-lane block of the walks) unless its halves lie apart; the host reads one
   counter per level (how many ranges the next level has);
3. the host renumbers the nodes depth first (``numpy``, a few vector operations per
   level: subtree sizes bottom up, then offsets top down), so child a follows its
   parent in memory and the tree does not depend on thread timing;
4. ``_gather`` (kernel) stores the triangles in leaf order;
5. the host collapses the binary tree into the 8-wide one the walks use and packs
   its leaf blocks (:mod:`.bvh_wide`, numpy).

About 14 ms for 5 120 triangles, 40 ms for 20 480 and 98 ms for 81 920 on 2 CPU
cores (icospheres; the collapse and leaf blocks 4, 12 and 28 ms of it). Node records
(both children's boxes in the parent) and triangle storage are described in
:mod:`icemelt.render.pathtracer.traversal`. Arrays are Taichi ndarrays that grow by
half when a frame has more triangles than any before, so the kernels compile once
per process whatever the triangle count.

Per-triangle data after a build (leaf order): ``tri`` (n, 3) vec3 -- corner 0 and
the two edges from it (m); ``tri_nrm`` (n, 3) vec3 the shading normal at each
corner; ``tri_mat`` (n,) i32 material index; ``tri_id`` (n,) i32 index of the
triangle in the caller's input.
"""

import logging
import time
from dataclasses import dataclass
from typing import Dict, Optional, Tuple

import numpy as np
import taichi as ti

from icemelt import runtime
from icemelt.render.pathtracer.bvh_build import _gather, _prepare, _split_level
from icemelt.render.pathtracer.bvh_wide import BLOCK_ROWS, NODE_ROWS, WIDTH, collapse, leaf_blocks
from icemelt.render.pathtracer.traversal import (  # noqa: F401  (re-exported)
    DEPTH_CAP, INF, LEAF_BITS, STACK_SIZE, _query as _query_rays, any_hit, closest_hit,
    intersect_triangle)

log = logging.getLogger(__name__)

vec3 = ti.math.vec3
ivec4 = ti.math.ivec4
_GROWTH = 1.5
_MAX_LEVELS = 128  # > DEPTH_CAP + log2(any triangle count)


@dataclass(frozen=True)
class BuildStats:
    """Timings of one build (ms) and its size."""

    n_triangles: int
    upload_ms: float
    split_ms: float
    order_ms: float
    n_nodes: int = 0
    levels: int = 0

    @property
    def total_ms(self) -> float:
        return self.upload_ms + self.split_ms + self.order_ms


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


class BVH:
    """Device triangle store and its BVH, rebuilt per frame with :meth:`build`.

    Attributes after a build: ``n`` (triangles), ``n_nodes`` (internal nodes),
    ``depth`` (levels of internal nodes), ``nodes`` (binary records), ``wide`` and
    ``n_wide`` (the 8-wide nodes the walks take), ``blocks`` and ``n_blocks`` (their
    leaves, 8 triangles side by side), ``tri``, ``tri_nrm``, ``tri_mat``,
    ``tri_id``; ndarrays may be longer than needed (capacity).
    ``leaf_max`` (1 to 8): most triangles in a leaf.
    """

    def __init__(self, capacity: int = 1024, leaf_max: int = 8):
        if not 1 <= int(leaf_max) <= 1 << LEAF_BITS:
            raise ValueError(f"leaf_max must be 1 to {1 << LEAF_BITS}, not {leaf_max}")
        self.leaf_max = int(leaf_max)
        self.n = 0
        self.n_nodes = 0
        self.n_wide = 0
        self.capacity = 0
        self.bounds = (np.zeros(3, np.float32), np.zeros(3, np.float32))
        self.depth = 0
        self._allocate(max(int(capacity), 2))

    def _allocate(self, cap: int) -> None:
        self.capacity = cap
        self._tri_in = ti.ndarray(vec3, (cap, 6))
        self._mat_in = ti.ndarray(ti.i32, cap)
        self._cen = ti.ndarray(vec3, cap)
        self._box_lo = ti.ndarray(vec3, cap)
        self._box_hi = ti.ndarray(vec3, cap)
        self._idx = ti.ndarray(ti.i32, cap)
        self._tasks = (ti.ndarray(ivec4, cap), ti.ndarray(ivec4, cap))
        self._counters = ti.ndarray(ti.i32, _MAX_LEVELS + 1)
        self._node_level = ti.ndarray(ti.i32, cap)
        self._raw_nodes = ti.ndarray(ivec4, (cap, 4))
        self.nodes = ti.ndarray(ivec4, (cap, 4))
        self.tri = ti.ndarray(vec3, (cap, 3))
        self.tri_nrm = ti.ndarray(vec3, (cap, 3))
        self.tri_mat = ti.ndarray(ti.i32, cap)
        self.tri_id = ti.ndarray(ti.i32, cap)
        # The wide tree the walks use (about one wide node per 4-5 triangles; grown
        # in _widen when a tree needs more).
        self.wide = ti.ndarray(ti.types.vector(WIDTH, ti.f32), ((cap // 3 + 2) * NODE_ROWS,))
        self.blocks = ti.ndarray(ti.types.vector(WIDTH, ti.f32), ((cap // 2 + 2) * BLOCK_ROWS,))
        self.n_blocks = 0
        self._host_nodes = np.zeros((0, 4, 4), np.int32)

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
        self.n_nodes = 0
        self.depth = 0
        if n == 0:
            return BuildStats(0, 0.0, 0.0, 0.0)
        if n > self.capacity:
            self._allocate(max(n, int(self.capacity * _GROWTH) + 1))
            log.debug("BVH capacity grown to %d triangles", self.capacity)
        packed = np.empty((self.capacity, 6, 3), np.float32)
        packed[:n, :3] = corners
        packed[:n, 3:] = normals
        packed[n:] = 0.0
        mat_pad = np.zeros(self.capacity, np.int32)
        mat_pad[:n] = mats
        self._tri_in.from_numpy(packed)
        self._mat_in.from_numpy(mat_pad)
        flat = corners.reshape(-1, 3)
        self.bounds = (flat.min(axis=0), flat.max(axis=0))
        _prepare(self._tri_in, n, self._cen, self._box_lo, self._box_hi, self._idx)
        ti.sync()
        t1 = time.perf_counter()
        levels = self._split(n)
        t2 = time.perf_counter()
        self._order(n)
        _gather(n, self._idx, self._tri_in, self._mat_in, self.tri, self.tri_nrm,
                self.tri_mat, self.tri_id)
        self._widen()
        ti.sync()
        t3 = time.perf_counter()
        ms = lambda a, b: 1e3 * (b - a)  # noqa: E731
        stats = BuildStats(n, ms(t0, t1), ms(t1, t2), ms(t2, t3), self.n_nodes, levels)
        log.debug("BVH over %d triangles (%d nodes, %d levels) built in %.1f ms", n,
                  self.n_nodes, levels, stats.total_ms)
        return stats

    def _split(self, n: int) -> int:
        """Top-down SAH splits, one launch per level; returns the number of levels."""
        if n == 1:  # the root is a leaf: give node 0 the same leaf on both sides
            return 0
        counters = np.zeros(_MAX_LEVELS + 1, np.int32)
        counters[0] = 1  # node 0, the root, is taken
        self._counters.from_numpy(counters)
        tasks = np.zeros((self.capacity, 4), np.int32)
        tasks[0] = (-1, 0, 0, n)
        self._tasks[0].from_numpy(tasks)
        n_tasks, level = 1, 0
        while n_tasks > 0:
            if level >= _MAX_LEVELS:
                raise RuntimeError("BVH build did not finish")  # cannot happen (DEPTH_CAP)
            src, dst = self._tasks[level % 2], self._tasks[(level + 1) % 2]
            _split_level(src, n_tasks, level, dst, self._counters, self._cen, self._box_lo,
                         self._box_hi, self._idx, self._raw_nodes, self._node_level,
                         self.leaf_max)
            counters = self._counters.to_numpy()
            n_tasks = int(counters[1 + level])
            level += 1
        self.n_nodes = int(counters[0])
        self.depth = level - 1
        return level

    def _order(self, n: int) -> None:
        """Nodes depth first (child a right after its parent), refs renumbered to match."""
        if n == 1:
            lo, hi = self.bounds
            rec = np.zeros((self.capacity, 4, 4), np.int32)
            for side in (0, 2):
                rec[0, side, :3] = lo.view(np.int32)
                rec[0, side + 1, :3] = hi.view(np.int32)
                rec[0, side, 3] = -1  # leaf: first 0, count 1
            self.n_nodes, self.depth = 1, 1
            self.nodes.from_numpy(rec)
            self._host_nodes = rec
            return
        m = self.n_nodes
        raw = self._raw_nodes.to_numpy()
        level = self._node_level.to_numpy()[:m]
        a, b = raw[:m, 0, 3], raw[:m, 2, 3]
        self._check_records(a, b, n)
        by_level = np.argsort(level, kind="stable")
        bounds = np.searchsorted(level[by_level], np.arange(level.max() + 2))
        groups = [by_level[bounds[i]:bounds[i + 1]] for i in range(len(bounds) - 1)]
        size = np.ones(m, np.int64)  # internal nodes in each subtree
        for ks in reversed(groups):
            ka, kb = a[ks], b[ks]
            size[ks] += (np.where(ka >= 0, size[np.maximum(ka, 0)], 0)
                         + np.where(kb >= 0, size[np.maximum(kb, 0)], 0))
        dfs = np.zeros(m, np.int64)
        for ks in groups:
            ka, kb = a[ks], b[ks]
            ha, hb = ka >= 0, kb >= 0
            dfs[ka[ha]] = dfs[ks[ha]] + 1
            left = np.where(ha, size[np.maximum(ka, 0)], 0)
            dfs[kb[hb]] = (dfs[ks] + 1 + left)[hb]
        out = np.zeros_like(raw)
        out[dfs] = raw[:m]
        for side in (0, 2):
            r = out[:m, side, 3]
            out[:m, side, 3] = np.where(r >= 0, dfs[np.maximum(r, 0)], r)
        self.nodes.from_numpy(out)
        self._host_nodes = out

    def _check_records(self, a: np.ndarray, b: np.ndarray, n: int) -> None:
        """Raise BackendUnavailable unless the refs ``a``, ``b`` of the built records make
        a tree: every node but the root referenced once, leaves holding n triangles.

        (Seen on Vulkan, Mesa lavapipe, for a 20 480-triangle sphere while 3 000-triangle
        soups build exactly: the level kernels lose nodes there.)"""
        m = len(a)
        refs = np.concatenate([a, b])
        inner = refs[refs >= 0]
        leaves = ~refs[refs < 0]
        held = int(((leaves & ((1 << LEAF_BITS) - 1)) + 1).sum())
        parents = np.bincount(inner, minlength=m) if inner.size and inner.max() < m else None
        if (parents is None and m > 1) or held != n or (
                parents is not None and (parents[0] != 0 or np.any(parents[1:] != 1))):
            info = runtime.current()
            arch = info.arch if info is not None else "?"
            raise runtime.BackendUnavailable(
                f"the path tracer's BVH build gave an inconsistent tree on the {arch} backend "
                f"({m} nodes, {held} of {n} triangles in leaves); render on the cpu or cuda "
                "backend")

    def _widen(self) -> None:
        """The 8-wide tree the walks use (:mod:`.bvh_wide`), from the binary one."""
        t = _records(self._host_nodes[:self.n_nodes])
        nodes, first, count = collapse(t["lo"], t["hi"], t["ref"])
        blocks = leaf_blocks(self.tri.to_numpy()[:self.n], first, count)
        self.wide = _upload(self.wide, nodes)
        self.blocks = _upload(self.blocks, blocks)
        self.n_wide = len(nodes)
        self.n_blocks = len(blocks)

    def wide_tree(self) -> Dict[str, np.ndarray]:
        """The wide nodes as numpy arrays (for checks): ``lo``, ``hi`` (w, 8, 3) float32
        child boxes (inverted, lo > hi, in empty lanes), ``ref`` (w, 8) int32 child refs
        (wide node >= 0, leaf < 0 coded as in :meth:`tree`), ``used`` (w, 8) bool,
        ``own_lo``, ``own_hi`` (w, 3) each node's own box; ``block_tri`` (b, 8) int32 the
        sorted triangle of each lane of the leaf blocks (a leaf ref ``r`` is block
        ``~r``), ``block_rows`` (b, 9, 8) float32 their corner-0 and edge rows."""
        raw = self.wide.to_numpy()[:self.n_wide * NODE_ROWS].reshape(-1, NODE_ROWS, WIDTH)
        lo = np.ascontiguousarray(raw[:, 0:6:2].transpose(0, 2, 1))
        hi = np.ascontiguousarray(raw[:, 1:6:2].transpose(0, 2, 1))
        blk = self.blocks.to_numpy()[:self.n_blocks * BLOCK_ROWS].reshape(-1, BLOCK_ROWS, WIDTH)
        return {"lo": lo, "hi": hi, "ref": np.ascontiguousarray(raw[:, 6]).view(np.int32),
                "used": np.all(lo <= hi, axis=2), "own_lo": raw[:, 7, :3], "own_hi": raw[:, 7, 3:6],
                "block_tri": np.ascontiguousarray(blk[:, 9]).view(np.int32),
                "block_rows": blk[:, :9]}

    def tree(self) -> Dict[str, np.ndarray]:
        """The node records as numpy arrays (for checks): ``lo``, ``hi`` (m, 2, 3)
        float32 boxes of children a and b, ``ref`` (m, 2) int32 their refs; leaves
        as ``first``/``count`` (m, 2), -1/0 where the child is a node."""
        return _records(self.nodes.to_numpy()[:self.n_nodes])

    def _query(self, origins, dirs, t_max, brute: bool):
        origins = np.ascontiguousarray(origins, dtype=np.float32).reshape(-1, 3)
        dirs = np.ascontiguousarray(dirs, dtype=np.float32).reshape(-1, 3)
        m = origins.shape[0]
        o, d = ti.ndarray(vec3, m), ti.ndarray(vec3, m)
        o.from_numpy(origins)
        d.from_numpy(dirs)
        hid, ht, hany = ti.ndarray(ti.i32, m), ti.ndarray(ti.f32, m), ti.ndarray(ti.i32, m)
        huv = ti.ndarray(ti.math.vec2, m)
        t_max = float(min(t_max, INF))
        _query_rays(self.wide, self.blocks, self.tri, self.tri_id, self.n, o, d, t_max, hid, ht,
                    huv, hany, bool(brute))
        t = ht.to_numpy().astype(np.float64)
        t[t >= INF] = np.inf
        return hid.to_numpy(), t, hany.to_numpy().astype(bool), huv.to_numpy()

    def closest_hits(self, origins: np.ndarray, dirs: np.ndarray,
                     t_max: float = np.inf) -> Tuple[np.ndarray, np.ndarray]:
        """Closest hit per ray through the tree: (triangle index in the build input, -1 on a
        miss; t, inf on a miss). origins, dirs: (m, 3) float (m, and any length)."""
        return self._query(origins, dirs, t_max, False)[:2]

    def barycentrics(self, origins: np.ndarray, dirs: np.ndarray, t_max: float = np.inf,
                     brute: bool = False) -> np.ndarray:
        """(m, 2) float32 barycentrics (u, v) of corners 1 and 2 at each ray's closest hit
        (0 on a miss), as the path tracer interpolates shading normals with them."""
        return self._query(origins, dirs, t_max, brute)[3]

    def closest_hits_brute(self, origins: np.ndarray, dirs: np.ndarray,
                           t_max: float = np.inf) -> Tuple[np.ndarray, np.ndarray]:
        """As :meth:`closest_hits`, testing every triangle (the reference for the tree)."""
        return self._query(origins, dirs, t_max, True)[:2]

    def any_hits(self, origins: np.ndarray, dirs: np.ndarray, t_max: float = np.inf,
                 brute: bool = False) -> np.ndarray:
        """(m,) bool: whether each ray meets a triangle at t in (0, t_max), by the
        any-hit walk of shadow rays (``brute``: by testing every triangle)."""
        return self._query(origins, dirs, t_max, brute)[2]


def _upload(arr, rows: np.ndarray):
    """``rows`` (k, r, 8) into the 1-D vec8 ndarray ``arr`` as k r rows (grown by half
    when too short); returns the array that holds them."""
    flat = rows.reshape(-1, WIDTH)
    if len(flat) > arr.shape[0]:
        arr = ti.ndarray(ti.types.vector(WIDTH, ti.f32), ((int(len(rows) * _GROWTH) + 1)
                                                          * rows.shape[1],))
    full = np.zeros((arr.shape[0], WIDTH), np.float32)
    full[:len(flat)] = flat
    arr.from_numpy(full)
    return arr


def _records(raw: np.ndarray) -> Dict[str, np.ndarray]:
    """:meth:`BVH.tree` of binary records ``raw`` (m, 4, 4) int32."""
    rec = raw[:, [0, 2]]
    lo = np.ascontiguousarray(rec[..., :3]).view(np.float32)
    hi = np.ascontiguousarray(raw[:, [1, 3], :3]).view(np.float32)
    ref = rec[..., 3]
    code = np.where(ref < 0, ~ref, 0)
    leaf = ref < 0
    return {"lo": lo, "hi": hi, "ref": ref,
            "first": np.where(leaf, code >> LEAF_BITS, -1),
            "count": np.where(leaf, (code & ((1 << LEAF_BITS) - 1)) + 1, 0)}

