"""Blocked exclusive prefix sums for kernels (the grid's counting sort, the rigid
stage's members and runs, the ids of new rigid pieces).

Serial inside blocks of ``SCAN_BLOCK`` entries and parallel over the blocks, then one
short serial pass over the blocks' totals, so no loop walks all entries on one thread:
the exclusive prefix of entry i is ``block_sum[i // SCAN_BLOCK] + rank[i]``. Both
functions are loops for the top level of a kernel (each runs as a pass of its own).
"""
import taichi as ti

#: Entries each thread of a blocked prefix sum walks serially.
SCAN_BLOCK = 1024


def scan_blocks(n: int) -> int:
    """Blocks of a scan over ``n`` entries (``block_sum`` needs one slot more)."""
    return max(1, (int(n) + SCAN_BLOCK - 1) // SCAN_BLOCK)


@ti.func
def block_ranks(n, count: ti.template(), rank: ti.template(), block_sum: ti.template()):
    """rank[i] = sum of count(k) over the k < i of i's block; block_sum[b] = block b's
    sum, for the n entries (blocks in parallel)."""
    for blk in range((n + SCAN_BLOCK - 1) // SCAN_BLOCK):
        s = 0
        for i in range(blk * SCAN_BLOCK, ti.min((blk + 1) * SCAN_BLOCK, n)):
            rank[i] = s
            s += count(i)
        block_sum[blk] = s


@ti.func
def block_offsets(n, block_sum: ti.template()):
    """block_sum of n entries' blocks made exclusive in place, on one thread; their
    total into the slot after the last block."""
    ti.loop_config(serialize=True)
    for _ in range(1):
        s = 0
        blocks = (n + SCAN_BLOCK - 1) // SCAN_BLOCK
        for blk in range(blocks):
            t = block_sum[blk]
            block_sum[blk] = s
            s += t
        block_sum[blocks] = s
