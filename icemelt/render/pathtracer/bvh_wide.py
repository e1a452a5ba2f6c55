"""The 8-wide tree the path tracer walks, collapsed from the binary SAH tree (host, numpy).

The binary tree of :mod:`.bvh` is what the SAH build makes; the walks use a wider
one, as Embree and most CPU ray tracers do (Wald, Benthin, Boulos 2008, "Getting
rid of packets"; Dammertz et al. 2008, "Shallow bounding volume hierarchies"): each
node holds up to 8 children, and one visit tests all 8 boxes at once in 8-wide
vector arithmetic (the box rows below are laid out so the compiler loads each as
one vector). Leaves stay those of the binary tree (up to ``leaf_max`` sorted
triangles), each stored as one *block*: its triangles side by side in 8 lanes, so
one leaf visit tests all of them at once in 8-wide vector arithmetic as well. The
collapse is greedy: a wide node starts with its binary node's two children and repeatedly opens the internal child of largest
surface area until it has 8 children or only leaves (an SAH-optimal collapse,
Ylitie et al. 2017, would pack the small subtrees near the leaves better). The
wide nodes of a level are expanded together (numpy, a few operations per round, 6
rounds), from the root down, and numbered breadth first.

Layout: ``nodes[w]`` is 8 rows of 8 ``f32`` lanes, one lane per child (on the device
the rows of all nodes follow one another in a 1-D array, node w's at 8 w)::

    lo x, hi x, lo y, hi y, lo z, hi z, ref (i32 bits), own box

where the last row holds the node's own box (lo x, y, z, hi x, y, z, 0, 0; the
union of its lanes), which the walks test once for the root before anything else.

A ref >= 0 is a wide node (0 the root); a ref < 0 a leaf, ``~ref`` its block (see
:func:`leaf_blocks` for the block rows). An empty lane has an inverted box (lo 1 >
hi -1 on every axis): no ray enters it, and its slab distances stay finite for any
ray.
"""
import numpy as np

from icemelt.render.pathtracer.traversal import BLOCK_ROWS, LEAF_BITS, NODE_ROWS

WIDTH = 8
EXPAND_ROUNDS = WIDTH - 2


def _half_area(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    e = np.maximum(hi - lo, 0.0)
    return e[..., 0] * e[..., 1] + e[..., 1] * e[..., 2] + e[..., 2] * e[..., 0]


def collapse(lo: np.ndarray, hi: np.ndarray, ref: np.ndarray):
    """The wide nodes of a binary tree and their leaves: (nodes (w, 8, 8) float32,
    first (b,), count (b,)); leaf block k holds sorted triangles first[k] ..
    first[k] + count[k] - 1, blocks in triangle order.

    lo, hi: (m, 2, 3) child boxes of each binary node; ref: (m, 2) child refs
    (>= 0 node, < 0 leaf), as :meth:`BVH.tree` gives them.
    """
    rf = ref.reshape(-1).astype(np.int64)  # slot q = 2 k + side
    lo_f = lo.reshape(-1, 3)
    hi_f = hi.reshape(-1, 3)
    # A leaf slot is never opened: area -1 (a flat box has area 0 and still opens).
    area = np.where(rf >= 0, _half_area(lo_f, hi_f), -1.0)
    # Level by level from the root: expand the level's wide nodes, whose internal
    # lanes are the next level's.
    levels = []
    frontier = np.zeros(1, np.int64)
    while frontier.size:
        f = frontier.size
        slots = np.full((f, WIDTH), -1, np.int64)
        slots[:, 0] = 2 * frontier
        slots[:, 1] = 2 * frontier + 1
        used = np.full(f, 2, np.int64)
        for _ in range(EXPAND_ROUNDS):
            a = np.where(slots >= 0, area[np.maximum(slots, 0)], -1.0)
            j = np.argmax(a, axis=1)
            rows = np.flatnonzero(a[np.arange(f), j] >= 0.0)
            if rows.size == 0:
                break
            jr = j[rows]
            child = rf[slots[rows, jr]]
            slots[rows, jr] = 2 * child
            slots[rows, used[rows]] = 2 * child + 1
            used[rows] += 1
        levels.append((frontier, slots))
        nxt = rf[slots[slots >= 0]]
        frontier = nxt[nxt >= 0]
    order = np.concatenate([fr for fr, _ in levels])
    total = order.size
    wide_of = np.full(ref.shape[0], -1, np.int64)
    wide_of[order] = np.arange(total)
    s = np.concatenate([sl for _, sl in levels])  # (w, 8), in order
    valid = s >= 0
    q = np.maximum(s, 0)
    nodes = np.zeros((total, NODE_ROWS, WIDTH), np.float32)
    for axis in range(3):
        nodes[:, 2 * axis] = np.where(valid, lo_f[q, axis], 1.0)
        nodes[:, 2 * axis + 1] = np.where(valid, hi_f[q, axis], -1.0)
        nodes[:, 7, axis] = np.where(valid, lo_f[q, axis], np.inf).min(axis=1)
        nodes[:, 7, 3 + axis] = np.where(valid, hi_f[q, axis], -np.inf).max(axis=1)
    r = rf[q]
    code = ~r[valid & (r < 0)]
    first = np.unique(code >> LEAF_BITS)  # a leaf's first triangle names it
    count = np.zeros(first.size, np.int64)
    count[np.searchsorted(first, code >> LEAF_BITS)] = (code & ((1 << LEAF_BITS) - 1)) + 1
    block = np.searchsorted(first, np.where(r < 0, ~r, 0) >> LEAF_BITS)
    child = np.where(r >= 0, wide_of[np.maximum(r, 0)], ~block)
    nodes[:, 6] = np.where(valid, child, 0).astype(np.int32).view(np.float32)
    return nodes, first, count


def leaf_blocks(tri: np.ndarray, first: np.ndarray, count: np.ndarray) -> np.ndarray:
    """The leaf blocks the walks test, (b, 10, 8) float32, one lane per triangle.

    tri: (n, 3, 3) sorted triangle store (corner 0, edge 1, edge 2). Rows 3 r + a
    hold component a of vector r of the leaf's triangles; row 9 their sorted index
    (i32 bits). A leaf of fewer than 8 triangles repeats its first one in the
    spare lanes (the same hit, never a wrong one).
    """
    lane = np.arange(WIDTH)
    idx = first[:, None] + np.where(lane < count[:, None], lane, 0)
    out = np.empty((first.size, BLOCK_ROWS, WIDTH), np.float32)
    out[:, :9] = tri[idx].transpose(0, 2, 3, 1).reshape(-1, 9, WIDTH)
    out[:, 9] = idx.astype(np.int32).view(np.float32)
    return out
