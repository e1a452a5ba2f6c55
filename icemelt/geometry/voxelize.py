"""Solid voxelization of closed triangle meshes onto the particle lattice.

Method: parity/winding counting along +z rays, one ray per lattice column, in the
lineage of Schwarz & Seidel 2010, "Fast parallel surface and solid voxelization on
GPUs" (ACM TOG 29(6), 2010: each triangle is rasterised onto the xy grid of
columns and flips the state of the voxels above its crossing, then a scan along z
resolves inside/outside).  Instead of flipping bits we add the signed crossing
(+1 entering, -1 leaving, from the sign of the triangle normal's z component) and
prefix-sum along z, which gives the winding number of every lattice point.  Inside
is ``winding >= 1``, so a mesh made of several overlapping closed shells yields the
union of the shells, and an inward-facing inner shell carves a cavity.

Lattice convention (shared by the project): the point of integer index ``(i, j, k)``
is at ``origin + spacing * ((i, j, k) + 0.5)``; indices may be negative.

Ties: a column that passes exactly through a triangle edge or vertex is decided by
symbolic perturbation: the column is treated as shifted by ``(eps, eps**2)`` in
lattice units, ``eps -> 0+``.  Every edge function is evaluated with the edge's end
points in a canonical (lexicographic) order, so two triangles sharing an edge see
exactly opposite signs and the column is counted by exactly one of them.  A point
whose z equals a crossing counts as below that crossing (a crossing at ``z``
affects the lattice points with ``k > z``).

Three kernels (scatter crossings, scan columns, emit indices) take ``ti.ndarray``
arguments, so they compile once per float dtype and are reused for any mesh.
Memory is bounded by the mesh's bounding box on the lattice: one int32 per lattice
point of the box.
"""
# No "from __future__ import annotations": Taichi reads kernel annotations as objects.

import logging

import numpy as np
import taichi as ti
import trimesh

from icemelt import runtime
from icemelt.geometry.meshio import prepare_mesh

log = logging.getLogger(__name__)

_INT32_LIMIT = 2**31 - 1
# Backends with fast, exact IEEE f64; elsewhere (vulkan, metal) the kernels run in f32.
_F64_ARCHES = ("x64", "arm64", "cuda")


# --------------------------------------------------------------------------- taichi

@ti.func
def _edge_sign(ax, ay, bx, by, px, py) -> ti.i32:
    """Sign (+1/-1, or 0 for a degenerate edge) of ``cross(b - a, p' - a)``.

    ``p'`` is the column ``(px, py)`` perturbed by ``(eps, eps**2)``.  The edge is
    evaluated from its lexicographically smaller end point so the result is exactly
    antisymmetric in ``a`` and ``b``.  Products are compared, not subtracted, so that
    ``p`` equal to an end point gives an exact tie even under FMA contraction.
    """
    flip = 1
    if bx < ax or (bx == ax and by < ay):
        ax, ay, bx, by = bx, by, ax, ay
        flip = -1
    ex = bx - ax
    ey = by - ay
    t1 = ex * (py - ay)
    t2 = ey * (px - ax)
    s = 0
    if t1 > t2:
        s = 1
    elif t1 < t2:
        s = -1
    elif ey != 0:
        s = 1 if ey < 0 else -1  # d/d(eps) of the edge function is -ey
    elif ex != 0:
        s = 1 if ex > 0 else -1  # d/d(eps^2) is +ex
    return s * flip


@ti.func
def _find_triangle(offsets: ti.template(), n_tri, q) -> ti.i32:
    """Largest ``t`` with ``offsets[t] <= q`` (binary search; offsets has n_tri+1 entries)."""
    lo = 0
    hi = n_tri
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if offsets[mid] <= q:
            lo = mid
        else:
            hi = mid
    return lo


@ti.kernel
def _scatter_crossings(u: ti.types.ndarray(ndim=2), faces: ti.types.ndarray(ndim=2),
                       boxes: ti.types.ndarray(ndim=2), offsets: ti.types.ndarray(ndim=1),
                       n_tri: ti.i32, n_pairs: ti.i32, base_i: ti.i32, base_j: ti.i32,
                       base_k: ti.i32, delta: ti.types.ndarray(ndim=3)):
    """One pass over (triangle, column) pairs: add each signed crossing into ``delta``.

    u: (V, 3) float, vertices in lattice units (lattice point (i,j,k) at u == (i,j,k)).
    faces: (T, 3) int32. boxes: (T, 4) int32 grid-local column box (i0, j0, ni, nj).
    offsets: (T+1,) int32 exclusive prefix sum of ni*nj.
    delta: (nx, ny, nz) int32, grid-local; lattice index = grid index + base.
    """
    nz = delta.shape[2]
    for q in range(n_pairs):
        t = _find_triangle(offsets, n_tri, q)
        r = q - offsets[t]
        nj = boxes[t, 3]
        gi = boxes[t, 0] + r // nj
        gj = boxes[t, 1] + r % nj
        px = ti.cast(gi + base_i, ti.f32)  # integers below 2**24 are exact in f32
        py = ti.cast(gj + base_j, ti.f32)
        a = faces[t, 0]
        b = faces[t, 1]
        c = faces[t, 2]
        s_ab = _edge_sign(u[a, 0], u[a, 1], u[b, 0], u[b, 1], px, py)
        s_bc = _edge_sign(u[b, 0], u[b, 1], u[c, 0], u[c, 1], px, py)
        s_ca = _edge_sign(u[c, 0], u[c, 1], u[a, 0], u[a, 1], px, py)
        if s_ab != 0 and s_ab == s_bc and s_bc == s_ca:
            # barycentric weights from oriented (non-canonical) edge functions
            w_a = (u[c, 0] - u[b, 0]) * (py - u[b, 1]) - (u[c, 1] - u[b, 1]) * (px - u[b, 0])
            w_b = (u[a, 0] - u[c, 0]) * (py - u[c, 1]) - (u[a, 1] - u[c, 1]) * (px - u[c, 0])
            w_c = (u[b, 0] - u[a, 0]) * (py - u[a, 1]) - (u[b, 1] - u[a, 1]) * (px - u[a, 0])
            den = w_a + w_b + w_c
            if den != 0:
                z = (w_a * u[a, 2] + w_b * u[b, 2] + w_c * u[c, 2]) / den
                z = ti.min(ti.max(z, ti.min(u[a, 2], u[b, 2], u[c, 2])),
                           ti.max(u[a, 2], u[b, 2], u[c, 2]))
                gk = ti.cast(ti.floor(z), ti.i32) + 1 - base_k
                gk = ti.max(gk, 0)
                if gk < nz:
                    # counter-clockwise in xy <=> normal points up <=> the ray leaves
                    delta[gi, gj, gk] += -s_ab


@ti.kernel
def _scan_columns(delta: ti.types.ndarray(ndim=3), counts: ti.types.ndarray(ndim=1)):
    """Prefix-sum ``delta`` along z in place (-> winding number) and count inside points.

    delta: (nx, ny, nz) int32. counts: (nx*ny,) int32, inside points per column.
    """
    ny = delta.shape[1]
    nz = delta.shape[2]
    for gi, gj in ti.ndrange(delta.shape[0], ny):
        winding = 0
        n_in = 0
        for gk in range(nz):
            winding += delta[gi, gj, gk]
            delta[gi, gj, gk] = winding
            if winding >= 1:
                n_in += 1
        counts[gi * ny + gj] = n_in


@ti.kernel
def _emit_indices(winding: ti.types.ndarray(ndim=3), starts: ti.types.ndarray(ndim=1),
                  base_i: ti.i32, base_j: ti.i32, base_k: ti.i32,
                  out: ti.types.ndarray(ndim=2)):
    """Write lattice indices of inside points; columns in (i, j) order, k ascending.

    winding: (nx, ny, nz) int32. starts: (nx*ny,) int32 exclusive prefix sum of counts.
    out: (M, 3) int32 lattice indices.
    """
    ny = winding.shape[1]
    nz = winding.shape[2]
    for gi, gj in ti.ndrange(winding.shape[0], ny):
        n = starts[gi * ny + gj]
        for gk in range(nz):
            if winding[gi, gj, gk] >= 1:
                out[n, 0] = gi + base_i
                out[n, 1] = gj + base_j
                out[n, 2] = gk + base_k
                n += 1


# --------------------------------------------------------------------------- host

def _float_dtype() -> np.dtype:
    arch = runtime.ensure().arch
    return np.dtype(np.float64) if arch in _F64_ARCHES else np.dtype(np.float32)


def _lattice_coords(vertices: np.ndarray, spacing: float, origin, dtype) -> np.ndarray:
    """(V, 3) vertices (m) -> (V, 3) lattice units, lattice point (i,j,k) at (i,j,k).

    Independent of the mesh's bounding box, so the same triangle gives the same
    crossings whatever mesh it belongs to.
    """
    u = (np.asarray(vertices, dtype=np.float64) - origin) / spacing - 0.5
    return np.ascontiguousarray(u.astype(dtype))


def _grid_box(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lattice index range covering the mesh: (base (3,) int, shape (3,) int, may be <= 0)."""
    lo = np.ceil(u.min(axis=0).astype(np.float64)).astype(np.int64)
    hi = np.floor(u.max(axis=0).astype(np.float64)).astype(np.int64)
    return lo, hi - lo + 1


def _column_boxes(u: np.ndarray, faces: np.ndarray, base: np.ndarray,
                  shape: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-triangle grid-local column boxes (T, 4) int32 (i0, j0, ni, nj) and (T+1,) offsets."""
    xy = u[faces][:, :, :2].astype(np.float64)  # (T, 3, 2)
    lo = np.ceil(xy.min(axis=1)).astype(np.int64) - base[:2]
    hi = np.floor(xy.max(axis=1)).astype(np.int64) - base[:2]
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, shape[:2] - 1)
    n = np.maximum(hi - lo + 1, 0)
    n[(n == 0).any(axis=1)] = 0
    counts = n[:, 0] * n[:, 1]
    offsets = np.zeros(len(faces) + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    if offsets[-1] > _INT32_LIMIT:
        raise ValueError(f"voxelize: {offsets[-1]} triangle-column pairs exceed int32; "
                         "use a coarser spacing or split the mesh")
    n = np.maximum(n, 1)  # nj is a divisor in the kernel; empty boxes get no pairs anyway
    boxes = np.column_stack([lo, n]).astype(np.int32)
    return np.ascontiguousarray(boxes), offsets.astype(np.int32)


def _to_ndarray(a: np.ndarray, dtype) -> ti.Ndarray:
    nd = ti.ndarray(dtype=dtype, shape=a.shape)
    nd.from_numpy(np.ascontiguousarray(a))
    return nd


def _winding_grid(u: np.ndarray, faces: np.ndarray, base: np.ndarray,
                  shape: np.ndarray) -> tuple[ti.Ndarray, np.ndarray]:
    """Run scatter + scan; return the (nx, ny, nz) int32 winding ndarray and (nx*ny,) counts."""
    boxes, offsets = _column_boxes(u, faces, base, shape)
    fdt = ti.f64 if u.dtype == np.float64 else ti.f32
    u_nd = _to_ndarray(u, fdt)
    faces_nd = _to_ndarray(faces.astype(np.int32), ti.i32)
    boxes_nd = _to_ndarray(boxes, ti.i32)
    offsets_nd = _to_ndarray(offsets, ti.i32)
    delta = ti.ndarray(dtype=ti.i32, shape=tuple(int(s) for s in shape))
    delta.fill(0)
    bi, bj, bk = (int(b) for b in base)
    _scatter_crossings(u_nd, faces_nd, boxes_nd, offsets_nd, len(faces), int(offsets[-1]),
                       bi, bj, bk, delta)
    counts = ti.ndarray(dtype=ti.i32, shape=(int(shape[0] * shape[1]),))
    _scan_columns(delta, counts)
    return delta, counts.to_numpy()


def voxelize(mesh: trimesh.Trimesh, spacing: float, origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Lattice indices of the lattice points inside a closed mesh.

    mesh: closed triangle mesh (m); several overlapping shells give their union.
        Open meshes are repaired if possible (see :func:`meshio.prepare_mesh`),
        otherwise :class:`~icemelt.geometry.meshio.MeshError` is raised.
    spacing: lattice spacing (m), > 0.
    origin: (3,) lattice origin (m); point (i,j,k) is at origin + spacing*((i,j,k)+0.5).
    Returns (M, 3) int32 lattice indices, unique, sorted lexicographically.
    """
    spacing = float(spacing)
    if not (np.isfinite(spacing) and spacing > 0):
        raise ValueError(f"voxelize: spacing must be a positive finite number, got {spacing}")
    origin = np.asarray(origin, dtype=np.float64).reshape(3)
    mesh = prepare_mesh(mesh)
    u = _lattice_coords(mesh.vertices, spacing, origin, _float_dtype())
    base, shape = _grid_box(u)
    if (shape <= 0).any():
        log.info("voxelize: mesh is thinner than the lattice spacing; no points inside")
        return np.zeros((0, 3), dtype=np.int32)
    if int(np.prod(shape)) > _INT32_LIMIT:
        raise ValueError(f"voxelize: lattice box {tuple(shape)} has more than 2**31 points; "
                         "use a coarser spacing")
    winding, counts = _winding_grid(u, np.asarray(mesh.faces), base, shape)
    starts = np.zeros(len(counts), dtype=np.int64)
    np.cumsum(counts[:-1], out=starts[1:])
    n_inside = int(starts[-1] + counts[-1])
    log.debug("voxelize: %d faces, lattice box %s, %d points inside",
              len(mesh.faces), tuple(int(s) for s in shape), n_inside)
    if n_inside == 0:
        return np.zeros((0, 3), dtype=np.int32)
    out = ti.ndarray(dtype=ti.i32, shape=(n_inside, 3))
    _emit_indices(winding, _to_ndarray(starts.astype(np.int32), ti.i32),
                  *(int(b) for b in base), out)
    return out.to_numpy()


def lattice_points(idx: np.ndarray, spacing: float, origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Positions of lattice indices.

    idx: (M, 3) integer lattice indices. spacing: lattice spacing (m).
    origin: (3,) lattice origin (m).
    Returns (M, 3) float32 positions origin + spacing*(idx + 0.5) (m).
    """
    idx = np.asarray(idx, dtype=np.float64).reshape(-1, 3)
    origin = np.asarray(origin, dtype=np.float64).reshape(3)
    return (origin + float(spacing) * (idx + 0.5)).astype(np.float32)
