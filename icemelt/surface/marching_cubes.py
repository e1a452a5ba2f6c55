"""Marching cubes (Lorensen & Cline 1987, "Marching cubes: a high resolution 3D
surface construction algorithm", SIGGRAPH '87) in three Taichi kernels.

Vertices are welded: there is exactly one vertex per grid edge whose end nodes lie
on opposite sides of the iso value, at the linearly interpolated crossing, so
neighbouring cells reference the same vertex and a closed level set gives a
watertight mesh. Normals are the field gradient (central differences at the
nodes, interpolated along the edge), pointing towards larger values: inside is
``values < iso``, so triangles wind outwards (right-hand rule).

Passes, each parallel over grid columns (i, j) and serial along k, so vertex and
triangle order are deterministic on every backend:

1. ``_count``: crossing edges and triangles per column, then an exclusive scan
   over columns (a serial loop) gives each column's first vertex and triangle;
2. ``_vertices``: writes the vertices and normals of a column and, at each node
   with a crossing edge, ``node_code = first vertex * 8 + crossing bits`` (one
   int32 per node; the vertex of edge ``a`` of a node is its first vertex plus
   the crossings among edges < a);
3. ``_triangles``: looks each cell's case up in :mod:`icemelt.surface.tables`.

Each pass walks a column keeping the inside bits of the four node columns around
it, so a node's value is read once per column that needs it. The kernels take
array arguments (numpy arrays in place on the CPU, ``ti.ndarray`` copies on GPU
backends), so each compiles once per process for any grid size.
"""
# No "from __future__ import annotations": Taichi reads kernel annotations as objects.

import logging
import math

import numpy as np
import taichi as ti
import trimesh

from icemelt import runtime
from icemelt.surface.tables import edge_nodes, tables

log = logging.getLogger(__name__)

_INT32_LIMIT = 2**31 - 1
# node_code packs a vertex index and three crossing bits into an int32.
_MAX_VERTICES = 2**28
# Nodes per column chunk scanned before any store (fits the bits of an int32).
_CHUNK = 16
_F3 = ti.types.ndarray(dtype=ti.f32, ndim=3)
_I1 = ti.types.ndarray(dtype=ti.i32, ndim=1)
_I2 = ti.types.ndarray(dtype=ti.i32, ndim=2)
_I3 = ti.types.ndarray(dtype=ti.i32, ndim=3)


# --------------------------------------------------------------------------- taichi

@ti.func
def _level_mask(f: ti.template(), iso: ti.f32, i, j, k) -> ti.i32:
    """Inside bits of nodes (i, j), (i+1, j), (i+1, j+1), (i, j+1) at level k.

    Bits 0-3 are corners 0-3 of cell (i, j, k) (tables.CORNERS). Indices past the
    grid are clamped, so an edge leaving the grid joins a node to itself and never
    crosses.
    """
    i1 = ti.min(i + 1, f.shape[0] - 1)
    j1 = ti.min(j + 1, f.shape[1] - 1)
    kk = ti.min(k, f.shape[2] - 1)
    m = 0
    if f[i, j, kk] < iso:
        m |= 1
    if f[i1, j, kk] < iso:
        m |= 2
    if f[i1, j1, kk] < iso:
        m |= 4
    if f[i, j1, kk] < iso:
        m |= 8
    return m


@ti.func
def _node_crossings(lower, upper) -> ti.i32:
    """Bits 0, 1, 2 set when the x, y, z grid edge from node (i, j, k) crosses the level.

    lower, upper: :func:`_level_mask` at k and k + 1.
    """
    b = lower & 1
    return (b ^ (lower >> 1 & 1)) | (b ^ (lower >> 3 & 1)) << 1 | (b ^ (upper & 1)) << 2


@ti.func
def _gradient(f: ti.template(), i, j, k):
    """Central-difference gradient of f at a node (one-sided on the border), per cell."""
    g = ti.Vector([0.0, 0.0, 0.0])
    idx = ti.Vector([i, j, k])
    for a in ti.static(range(3)):
        lo = idx
        hi = idx
        lo[a] = ti.max(idx[a] - 1, 0)
        hi[a] = ti.min(idx[a] + 1, f.shape[a] - 1)
        if hi[a] > lo[a]:
            g[a] = (f[hi[0], hi[1], hi[2]] - f[lo[0], lo[1], lo[2]]) / (hi[a] - lo[a])
    return g


@ti.kernel
def _count(f: _F3, iso: ti.f32, tri_count: _I1, col_verts: _I1, col_tris: _I1):
    """Crossing edges and triangles of column c = i * ny + j into entry c + 1, then scanned.

    col_verts, col_tris: (nx * ny + 1,) int32, entry 0 zero on entry; on exit entry c
    is the first vertex / triangle of column c and the last entry the total.
    """
    nx, ny, nz = f.shape[0], f.shape[1], f.shape[2]
    for i, j in ti.ndrange(nx, ny):
        n_v = 0
        n_t = 0
        lower = _level_mask(f, iso, i, j, 0)
        for k in range(nz):
            upper = _level_mask(f, iso, i, j, k + 1)
            c = _node_crossings(lower, upper)
            n_v += (c & 1) + (c >> 1 & 1) + (c >> 2)
            if i < nx - 1 and j < ny - 1 and k < nz - 1:
                n_t += tri_count[lower | upper << 4]
            lower = upper
        col_verts[i * ny + j + 1] = n_v
        col_tris[i * ny + j + 1] = n_t
    ti.loop_config(serialize=True)
    for c in range(nx * ny):
        col_verts[c + 1] += col_verts[c]
        col_tris[c + 1] += col_tris[c]


@ti.func
def _scan(f: ti.template(), iso: ti.f32, i, j, k0, n, lower, cells: ti.template()):
    """Which of the n nodes (cells=False) or cells (cells=True) k0 .. k0+n-1 of a column
    have work: bit dk set when node (i, j, k0+dk) has a crossing edge, or when cell
    (i, j, k0+dk) is cut by the surface. lower: :func:`_level_mask` at k0.
    Returns (bits, level mask at k0 + n).

    The scan stores nothing: a store inside the column loop would make the compiler
    reload every array access (it cannot rule out aliasing), about 4x slower.
    """
    bits = 0
    for dk in range(n):
        upper = _level_mask(f, iso, i, j, k0 + dk + 1)
        if ti.static(cells):
            case = lower | upper << 4
            if case != 0 and case != 255:
                bits |= 1 << dk
        elif _node_crossings(lower, upper) != 0:
            bits |= 1 << dk
        lower = upper
    return ti.Vector([bits, lower])


@ti.kernel
def _vertices(f: _F3, iso: ti.f32, col_verts: _I1, node_code: _I3,
              verts: ti.types.ndarray(dtype=ti.math.vec3, ndim=1),
              normals: ti.types.ndarray(dtype=ti.math.vec3, ndim=1)):
    """Vertices (grid index units) and unit normals of every crossing edge.

    node_code[i, j, k] = (index of the node's first vertex) * 8 + its crossing bits,
    written only at nodes with a crossing edge (elsewhere it is left as it was).
    """
    nx, ny, nz = f.shape[0], f.shape[1], f.shape[2]
    for i, j in ti.ndrange(nx, ny):
        v = col_verts[i * ny + j]
        lower = _level_mask(f, iso, i, j, 0)
        for chunk in range((nz + _CHUNK - 1) // _CHUNK):
            k0 = chunk * _CHUNK
            scan = _scan(f, iso, i, j, k0, ti.min(_CHUNK, nz - k0), lower, False)
            lower = scan[1]
            if scan[0] != 0:
                for dk in range(_CHUNK):
                    if scan[0] >> dk & 1:
                        k = k0 + dk
                        c = _node_crossings(_level_mask(f, iso, i, j, k), _level_mask(f, iso, i, j, k + 1))
                        node_code[i, j, k] = v << 3 | c
                        for a in ti.static(range(3)):
                            if c >> a & 1:
                                n = ti.Vector([i, j, k])
                                n[a] += 1
                                f0 = f[i, j, k]
                                t = (iso - f0) / (f[n[0], n[1], n[2]] - f0)
                                p = ti.Vector([i, j, k], ti.f32)
                                p[a] += t
                                g = (1.0 - t) * _gradient(f, i, j, k) + t * _gradient(f, n[0], n[1], n[2])
                                length = g.norm()
                                if length > 0.0:
                                    g /= length
                                verts[v] = p
                                normals[v] = g
                                v += 1


@ti.kernel
def _triangles(f: _F3, iso: ti.f32, tri_table: _I2, cell_edges: _I2, col_tris: _I1,
               node_code: _I3, faces: ti.types.ndarray(dtype=ti.math.ivec3, ndim=1)):
    """Triangles (vertex index triples) of every cell, in the order of tri_table."""
    nx, ny, nz = f.shape[0], f.shape[1], f.shape[2]
    for i, j in ti.ndrange(nx - 1, ny - 1):
        t = col_tris[i * ny + j]
        lower = _level_mask(f, iso, i, j, 0)
        for chunk in range((nz - 1 + _CHUNK - 1) // _CHUNK):
            k0 = chunk * _CHUNK
            scan = _scan(f, iso, i, j, k0, ti.min(_CHUNK, nz - 1 - k0), lower, True)
            lower = scan[1]
            if scan[0] != 0:
                for dk in range(_CHUNK):
                    if scan[0] >> dk & 1:
                        k = k0 + dk
                        case = _level_mask(f, iso, i, j, k) | _level_mask(f, iso, i, j, k + 1) << 4
                        m = 0
                        while tri_table[case, m] >= 0:
                            tri = ti.Vector([0, 0, 0])
                            for q in ti.static(range(3)):
                                e = tri_table[case, m + q]
                                a = cell_edges[e, 3]
                                code = node_code[i + cell_edges[e, 0], j + cell_edges[e, 1],
                                                 k + cell_edges[e, 2]]
                                # A node's vertices are stored x, y, z: skip the crossings before axis a.
                                below = code & ((1 << a) - 1)
                                tri[q] = (code >> 3) + (below & 1) + (below >> 1 & 1)
                            faces[t] = tri
                            t += 1
                            m += 3


# --------------------------------------------------------------------------- python

def _on_host() -> bool:
    """True on CPU backends, where kernels read and write numpy arrays in place."""
    info = runtime.current()
    return info is not None and info.arch in ("x64", "arm64")


def kernel_array(a: np.ndarray, dtype=None):
    """``a`` as a kernel argument: the numpy array itself on the CPU, a device copy elsewhere.

    dtype: Taichi element type for the copy (a vector type for trailing axes of 3).
    """
    if _on_host():
        return np.ascontiguousarray(a)
    if dtype is None:
        nd = ti.ndarray(dtype={np.dtype(np.float32): ti.f32, np.dtype(np.int32): ti.i32}[a.dtype],
                        shape=a.shape)
    else:
        nd = ti.ndarray(dtype=dtype, shape=a.shape[:1] if a.ndim > 1 else a.shape)
    nd.from_numpy(np.ascontiguousarray(a))
    return nd


def empty_array(shape, np_dtype, ti_dtype, zero: bool = False):
    """An output array for a kernel: numpy on the CPU, ``ti.ndarray`` elsewhere.

    shape: numpy shape (trailing axis of 3 or 4 for vector types); ti_dtype: Taichi
    element type; zero: fill with zeros.
    """
    if _on_host():
        return (np.zeros if zero else np.empty)(shape, dtype=np_dtype)
    vector = not isinstance(ti_dtype, type(ti.f32))
    nd = ti.ndarray(dtype=ti_dtype, shape=tuple(shape[:-1]) if vector else tuple(shape))
    if zero:
        nd.fill(0)
    return nd


def to_numpy(a) -> np.ndarray:
    """A kernel array as numpy (no copy on the CPU)."""
    return a if isinstance(a, np.ndarray) else a.to_numpy()


def marching_cubes(values: np.ndarray, origin, cell: float, iso: float) -> trimesh.Trimesh:
    """The ``iso`` level set of a grid field as a welded, outward-wound triangle mesh.

    values: (nx, ny, nz) field at nodes ``origin + cell * (i, j, k)`` (converted to
    float32); origin: (3,) m; cell: node spacing (m); iso: level (same unit as values),
    inside is ``values < iso``. Returns a ``trimesh.Trimesh`` (process=False) with
    vertices (V, 3) float64 m, faces (F, 3) int64 and unit ``vertex_normals`` from the
    field gradient, pointing outwards; empty when nothing crosses ``iso``. The mesh is
    closed when no node on the grid's border is inside.
    """
    f = np.ascontiguousarray(values, dtype=np.float32)
    if f.ndim != 3:
        raise ValueError(f"values must be a 3-D array, got shape {f.shape}")
    origin = np.asarray(origin, dtype=np.float64).reshape(3)
    cell = float(cell)
    if not (math.isfinite(cell) and cell > 0):
        raise ValueError(f"cell must be a positive number, got {cell!r}")
    if min(f.shape) < 2:
        return trimesh.Trimesh()
    if f.size > _INT32_LIMIT:
        raise ValueError(f"grid {f.shape} has more than 2**31 nodes")
    nx, ny, nz = f.shape
    _, tri_table = tables()
    tri_count = ((tri_table >= 0).sum(axis=1) // 3).astype(np.int32)
    iso = float(iso)

    f_k = kernel_array(f)
    col_verts = empty_array((nx * ny + 1,), np.int32, ti.i32, zero=True)
    col_tris = empty_array((nx * ny + 1,), np.int32, ti.i32, zero=True)
    _count(f_k, iso, kernel_array(tri_count), col_verts, col_tris)
    n_verts = int(col_verts[nx * ny])
    n_tris = int(col_tris[nx * ny])
    log.debug("marching cubes on %s: %d vertices, %d triangles", f.shape, n_verts, n_tris)
    if n_tris == 0:
        return trimesh.Trimesh()
    if n_verts >= _MAX_VERTICES:
        raise ValueError(f"{n_verts} vertices: more than marching cubes can index; use a coarser grid")

    node_code = empty_array(f.shape, np.int32, ti.i32)
    verts = empty_array((n_verts, 3), np.float32, ti.math.vec3)
    normals = empty_array((n_verts, 3), np.float32, ti.math.vec3)
    _vertices(f_k, iso, col_verts, node_code, verts, normals)
    faces = empty_array((n_tris, 3), np.int32, ti.math.ivec3)
    _triangles(f_k, iso, kernel_array(tri_table), kernel_array(edge_nodes()),
               col_tris, node_code, faces)

    vertices = origin + cell * to_numpy(verts).astype(np.float64)
    return trimesh.Trimesh(vertices=vertices, faces=to_numpy(faces).astype(np.int64),
                           vertex_normals=to_numpy(normals).astype(np.float64), process=False)
