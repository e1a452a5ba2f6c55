"""Marching-cubes case tables (Lorensen & Cline 1987), generated, not typed in.

Numbering (the common one of published tables): corner ``c`` of a cell sits at
offset :data:`CORNERS[c]` (in cells),

    0 (0,0,0)  1 (1,0,0)  2 (1,1,0)  3 (0,1,0)
    4 (0,0,1)  5 (1,0,1)  6 (1,1,1)  7 (0,1,1)

and edge ``e`` joins the corners :data:`EDGES[e]`: 0-3 go round the bottom face,
4-7 round the top face, 8-11 are the vertical edges. Bit ``c`` of a case index is
set when corner ``c`` is *inside* (field value below the iso value).

How the tables are built: on every face of the cube the crossing points (one per
edge whose corners differ) are joined by segments; on an ambiguous face (two
inside corners on a diagonal) each inside corner is cut off on its own, i.e.
inside corners are never joined across a face. That rule depends only on the
four corner signs of the face, so the two cells that share a face draw the same
segments and the mesh is closed (this is where tables built from Lorensen's 15
cases by complement symmetry can leave holes, Duerst 1988). Each segment is
directed so that, seen from outside the cell, the inside corners lie on its
left; the segments then chain into closed loops, and each loop is triangulated
(keeping the loop's order, so the right-hand normal points from inside to outside)
without a diagonal between two crossing points of one face: the cell across that
face could draw the same diagonal, and the mesh edge would have four triangles.
Among the admissible triangulations the one with the best worst triangle is kept.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

#: (8, 3) int, offset of each cell corner in cells.
CORNERS = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                    [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=np.int32)

#: (12, 2) int, the two corners of each cell edge, lower corner first.
EDGES = np.array([[0, 1], [1, 2], [3, 2], [0, 3],
                  [4, 5], [5, 6], [7, 6], [4, 7],
                  [0, 4], [1, 5], [2, 6], [3, 7]], dtype=np.int32)
CORNERS.setflags(write=False)
EDGES.setflags(write=False)

#: Most triangles one cell can produce with these tables; rows of the triangle
#: table are padded with -1 to ``3 * MAX_TRIANGLES + 1`` entries.
MAX_TRIANGLES = 5


def edge_nodes() -> np.ndarray:
    """(12, 4) int32: for each cell edge, (di, dj, dk, axis) of the grid edge it is.

    A grid edge is named by its lower node and the axis (0 x, 1 y, 2 z) it runs along,
    so the cells around an edge all find the same vertex.
    """
    out = np.zeros((12, 4), dtype=np.int32)
    for e, (a, b) in enumerate(EDGES):
        out[e, :3] = CORNERS[a]
        out[e, 3] = int(np.flatnonzero(CORNERS[b] - CORNERS[a])[0])
    return out


def _sub(p, q) -> tuple:
    return tuple(a - b for a, b in zip(p, q))


def _cross(u, v) -> tuple:
    return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])


def _dot(u, v) -> float:
    return sum(a * b for a, b in zip(u, v))


def _mean(points) -> tuple:
    points = list(points)
    return tuple(sum(c) / len(points) for c in zip(*points))


_CORNER_XYZ = tuple(tuple(float(c) for c in row) for row in CORNERS.tolist())
_EDGE_CORNERS = tuple(tuple(row) for row in EDGES.tolist())
_MIDPOINTS = tuple(_mean(_CORNER_XYZ[c] for c in pair) for pair in _EDGE_CORNERS)


@lru_cache(maxsize=None)
def _faces() -> tuple:
    """Six (outward normal, corner ids, edge ids) tuples of the unit cell."""
    faces = []
    for axis in range(3):
        for side in (0, 1):
            normal = tuple((1.0 if side else -1.0) if a == axis else 0.0 for a in range(3))
            corners = tuple(c for c in range(8) if _CORNER_XYZ[c][axis] == side)
            edges = tuple(e for e in range(12) if all(_CORNER_XYZ[c][axis] == side for c in _EDGE_CORNERS[e]))
            faces.append((normal, corners, edges))
    return tuple(faces)


def _face_segments(case: int, normal, corners, edges) -> list:
    """Directed segments (edge_from, edge_to) on one face for ``case``."""
    inside = {c: bool(case >> c & 1) for c in corners}
    crossing = [e for e in edges if inside[_EDGE_CORNERS[e][0]] != inside[_EDGE_CORNERS[e][1]]]

    def directed(p, q, towards_inside):
        # Inside on the left seen from outside: (q - p) x n points to the inside.
        if _dot(_cross(_sub(_MIDPOINTS[q], _MIDPOINTS[p]), normal), towards_inside) > 0:
            return (p, q)
        return (q, p)

    if len(crossing) == 2:
        c_in = _mean(_CORNER_XYZ[c] for c in corners if inside[c])
        c_out = _mean(_CORNER_XYZ[c] for c in corners if not inside[c])
        return [directed(crossing[0], crossing[1], _sub(c_in, c_out))]
    segments = []
    if len(crossing) == 4:  # ambiguous face: cut off each inside corner on its own
        for c in corners:
            if inside[c]:
                p, q = [e for e in edges if c in _EDGE_CORNERS[e]]
                middle = _mean((_MIDPOINTS[p], _MIDPOINTS[q]))
                segments.append(directed(p, q, _sub(_CORNER_XYZ[c], middle)))
    return segments


@lru_cache(maxsize=None)
def _triangulations(n: int) -> tuple:
    """Every triangulation of a polygon with vertices 0..n-1, as tuples of index triples
    in polygon order (so each triangle keeps the polygon's orientation)."""
    def between(lo: int, hi: int):
        if hi - lo < 2:
            yield ()
            return
        for k in range(lo + 1, hi):
            for left in between(lo, k):
                for right in between(k, hi):
                    yield left + ((lo, k, hi),) + right
    return tuple(between(0, n - 1))


@lru_cache(maxsize=None)
def _quality(triangle: tuple) -> float:
    """Area over the sum of squared side lengths, with edge midpoints as the vertices."""
    p, q, r = (_MIDPOINTS[e] for e in triangle)
    u, v, w = _sub(q, p), _sub(r, p), _sub(r, q)
    area = 0.5 * _dot(_cross(u, v), _cross(u, v)) ** 0.5
    return area / (_dot(u, u) + _dot(v, v) + _dot(w, w))


def _triangulate(loop: list, same_face: set) -> list:
    """The best-shaped triangulation of ``loop`` with no diagonal between two edges of a face.

    Such a diagonal could also be drawn by the cell across that face, and the mesh edge
    would then have four triangles (loops of up to 7 vertices: at most 42 candidates).
    """
    n = len(loop)
    best, best_quality = None, -1.0
    for pattern in _triangulations(n):
        triangles = [tuple(loop[i] for i in t) for t in pattern]
        # Pairs (i, k) of a triangle that are not neighbours on the loop are diagonals.
        if any(frozenset((loop[a], loop[b])) in same_face
               for t in pattern for a, b in ((t[0], t[1]), (t[1], t[2]), (t[0], t[2]))
               if (b - a) % n not in (1, n - 1)):
            continue
        quality = min(_quality(t) for t in triangles)
        if quality > best_quality + 1e-12:
            best, best_quality = triangles, quality
    if best is None:
        raise AssertionError(f"no admissible triangulation of loop {loop}")
    return best


@lru_cache(maxsize=None)
def _same_face_pairs() -> frozenset:
    """Pairs {e, f} of cell edges that lie on a common face."""
    return frozenset(frozenset((a, b)) for _, _, edges in _faces() for a in edges for b in edges if a != b)


def _case_triangles(case: int) -> list:
    """Triangles of one case as (e0, e1, e2) edge triples, outward winding."""
    faces = _faces()
    same_face = _same_face_pairs()
    following = {}
    for normal, corners, edges in faces:
        for p, q in _face_segments(case, normal, corners, edges):
            if p in following:
                raise AssertionError(f"case {case}: edge {p} starts two segments")
            following[p] = q
    triangles = []
    while following:
        start = min(following)
        loop = [start]
        while following[loop[-1]] != start:
            loop.append(following.pop(loop[-1]))
        following.pop(loop[-1])
        triangles += _triangulate(loop, same_face)
    return triangles


@lru_cache(maxsize=None)
def tables() -> tuple:
    """(edge_table (256,) int32 bit mask of crossed edges, tri_table (256, 16) int32).

    ``tri_table[case]`` lists edge ids, three per triangle, ended by -1.
    """
    edge_table = np.zeros(256, dtype=np.int32)
    tri_table = np.full((256, 3 * MAX_TRIANGLES + 1), -1, dtype=np.int32)
    for case in range(256):
        for e, (a, b) in enumerate(EDGES):
            if (case >> a & 1) != (case >> b & 1):
                edge_table[case] |= 1 << e
        flat = [e for tri in _case_triangles(case) for e in tri]
        if len(flat) > 3 * MAX_TRIANGLES:
            raise AssertionError(f"case {case} needs {len(flat) // 3} triangles")
        tri_table[case, :len(flat)] = flat
    edge_table.setflags(write=False)
    tri_table.setflags(write=False)
    return edge_table, tri_table
