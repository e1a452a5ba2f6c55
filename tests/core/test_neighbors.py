"""Neighbour grid: counting sort and neighbour lists against brute force."""
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import taichi as ti

from icemelt.core.candidates import lists_stale
from icemelt.core.neighbors import NeighborGrid
from icemelt.core.state import ParticleArrays, Particles

H = 0.05


def _particles(x):
    n = len(x)
    return Particles(ParticleArrays(
        x=x.astype(np.float32), v=np.zeros((n, 3), np.float32), m=np.ones(n, np.float32),
        kind=np.zeros(n, np.int32), obj=np.arange(n, dtype=np.int32)))


def _gather_lists(x, lo, hi, cells_per_h):
    particles = _particles(x)
    n = particles.n
    G = NeighborGrid(lo, hi, H, n, cells_per_h=cells_per_h, max_neighbors=256)
    G.build(particles.state.x, n)
    fields, scratch = particles.reordered
    G.reorder(fields, scratch, n)
    dens = ti.field(ti.f32, n)

    @ti.func
    def count_task(i, j, r_vec, r2, acc: ti.template()):
        acc += 1.0

    @ti.kernel
    def gather_k():
        for i in range(n):
            c = 0.0
            G.gather(i, particles.state.x, H, count_task, c)
            dens[i] = c

    gather_k()
    order = particles.attrs.obj.to_numpy()  # original index of each sorted particle
    counts = G.nbr_count.to_numpy()
    nbr = G.nbr.to_numpy().reshape(n, -1)
    lists = {}
    for i in range(n):
        lists[order[i]] = set(order[nbr[i, :counts[i]]].tolist())
    assert np.array_equal(dens.to_numpy(), counts.astype(np.float32))
    assert G.overflow[None] == 0
    return particles, G, order, lists


def _brute_force(x):
    x = x.astype(np.float32)
    d = x[:, None, :] - x[None, :, :]
    r2 = (d.astype(np.float64) ** 2).sum(-1)
    near = r2 < H * H
    ambiguous = np.abs(r2 - H * H) < 1e-5 * H * H  # float32 rounding at the rim
    return near, ambiguous


def _compare(x, lists):
    near, amb = _brute_force(x)
    for i in range(len(x)):
        want = set(np.nonzero(near[i])[0].tolist())
        got = lists[i]
        diff = want.symmetric_difference(got)
        assert all(amb[i, j] for j in diff), f"particle {i}: differs at {sorted(diff)[:5]}"
        assert i in got


@pytest.mark.parametrize("cells_per_h", [1, 2])
def test_random_particles_match_brute_force(cells_per_h):
    rng = np.random.default_rng(0)
    x = rng.uniform(0.0, 0.4, size=(1500, 3))
    particles, G, order, lists = _gather_lists(x, [0, 0, 0], [0.4, 0.4, 0.4], cells_per_h)
    _compare(x, lists)
    assert np.mean([len(v) for v in lists.values()]) > 3


def test_clustered_and_out_of_box_particles():
    rng = np.random.default_rng(1)
    blobs = [rng.normal(c, 0.02, size=(200, 3)) for c in ([0.05, 0.05, 0.05], [0.2, 0.3, 0.1])]
    edges = rng.uniform(-0.02, 0.42, size=(300, 3))  # straddling and past the box walls
    corner = np.array([[0.0, 0.0, 0.0], [0.4, 0.4, 0.4], [-1.0, 0.2, 0.2], [5.0, 5.0, 5.0]])
    x = np.concatenate(blobs + [edges, corner])
    particles, G, order, lists = _gather_lists(x, [0, 0, 0], [0.4, 0.4, 0.4], 2)
    _compare(x, lists)
    keys = G.key.to_numpy()
    assert keys.min() >= 0 and keys.max() < G.n_cells


def test_sort_is_a_permutation_into_cell_ranges():
    rng = np.random.default_rng(2)
    x = rng.uniform(0.0, 0.3, size=(4000, 3))
    particles = _particles(x)
    G = NeighborGrid([0, 0, 0], [0.3, 0.3, 0.3], H, particles.n, cells_per_h=2, max_neighbors=0)
    G.build(particles.state.x, particles.n)
    fields, scratch = particles.reordered
    G.reorder(fields, scratch, particles.n)
    order = particles.attrs.obj.to_numpy()
    assert np.array_equal(np.sort(order), np.arange(particles.n))
    xs = particles.state.x.to_numpy()
    assert np.array_equal(xs, x.astype(np.float32)[order])
    start = G.cell_start.to_numpy()
    assert np.all(np.diff(start) >= 0) and start[-1] == particles.n
    # every sorted particle lies in the cell whose range holds it
    cell = np.clip(((xs - G.origin) / G.cell_size).astype(int), 0, np.array(G.dims) - 1)
    key = (cell[:, 2] * G.dims[1] + cell[:, 1]) * G.dims[0] + cell[:, 0]
    idx = np.arange(particles.n)
    assert np.all((start[key] <= idx) & (idx < start[key + 1]))


SKIN = 0.3 * H


def _gather_kernel(G, particles, task, masked_task):
    """Kernel run(masked, out): out[i] = the sum of ``task`` over i's neighbours found by
    G.gather, or of ``masked_task`` over its candidates by G.gather_masked; stores the lists."""

    @ti.kernel
    def run(masked: ti.template(), out: ti.template()):
        for i in range(particles.n):
            c = 0.0
            if ti.static(masked):
                G.gather_masked(i, particles.state.x, H, masked_task, c)
            else:
                G.gather(i, particles.state.x, H, task, c)
            out[i] = c

    return run


def _skin_grid(x, masked):
    """Particles at x, sorted into a grid with a skin, their candidates collected."""
    particles = _particles(x)
    n = particles.n
    G = NeighborGrid([0, 0, 0], [0.4, 0.4, 0.4], H, n, cells_per_h=2, max_neighbors=128,
                     skin=SKIN, max_candidates=256)
    G.build(particles.state.x, n)
    fields, scratch = particles.reordered
    G.reorder(fields, scratch, n)

    @ti.func
    def everyone(i):
        return True

    G.collect(particles.state.x, n, everyone)
    dens = ti.field(ti.f32, n)

    @ti.func
    def count_task(i, j, r_vec, r2, acc: ti.template()):
        acc += 1.0

    @ti.func
    def masked_count_task(i, j, r_vec, r2, acc: ti.template()):
        acc += ti.select(r2 < H * H, 1.0, 0.0)

    gather_k = _gather_kernel(G, particles, count_task, masked_count_task)

    def lists():
        gather_k(masked, dens)
        order = particles.attrs.obj.to_numpy()
        counts = G.nbr_count.to_numpy()
        nbr = G.nbr.to_numpy().reshape(n, -1)
        assert np.array_equal(dens.to_numpy(), counts.astype(np.float32))
        assert G.overflow[None] == 0
        return {order[i]: set(order[nbr[i, :counts[i]]].tolist()) for i in range(n)}

    return particles, G, lists


@pytest.mark.parametrize("masked", [False, True])
def test_skin_lists_stay_exact_while_particles_move_less_than_half_the_skin(masked):
    """Candidates collected once; the particles then move (each by up to 0.49 skin,
    in random directions, so pairs approach by up to 0.98 skin) without a new sort:
    the filtered lists equal brute force at the new positions. A filter that read the
    positions of the collect, or candidates collected at h rather than h + skin,
    would miss the pairs that came closer."""
    rng = np.random.default_rng(5)
    x0 = rng.uniform(0.02, 0.38, size=(2000, 3))
    particles, G, lists = _skin_grid(x0, masked)
    order = particles.attrs.obj.to_numpy()
    _compare(x0, lists())
    step = rng.normal(size=x0.shape)
    step *= (0.49 * SKIN * rng.uniform(0.5, 1.0, size=(len(x0), 1))
             / np.linalg.norm(step, axis=1, keepdims=True))
    x1 = x0 + step
    particles.state.x.from_numpy(x1[order].astype(np.float32))
    got = lists()
    _compare(x1, got)
    # the motion changed the lists, so the test saw pairs that entered the support
    _, _, before = _skin_grid(x0, masked)
    assert sum(len(got[i] - before()[i]) for i in range(0, 2000, 50)) > 0

    @ti.kernel
    def moved(out: ti.types.ndarray()):
        for i in range(particles.n):
            out[i] = G.moved_sq(i, particles.state.x[i])

    d2 = np.zeros(particles.n, np.float32)
    moved(d2)
    assert np.allclose(np.sqrt(d2), np.linalg.norm(step[order], axis=1), rtol=1e-4, atol=1e-7)


@pytest.mark.parametrize("push", [True, False])
def test_lent_lists_are_the_lenders_within_reach_sorted(push):
    """Particles without a list of their own get, as candidates, every lender within
    h + skin of them, in index order, and nothing else: missing lenders, non-lenders or
    an unsorted list (appends in thread order) fail here. Both ways of making them:
    pushed by the lenders (the CPU's and CUDA's) and pulled from the cells (where
    atomics in loops are not exact, e.g. Vulkan)."""
    rng = np.random.default_rng(8)
    # dense enough that lenders on both CPU threads append to the same lists
    x = rng.uniform(0.0, 0.4, size=(20000, 3))
    particles = _particles(x)
    n = particles.n
    G = NeighborGrid([0, 0, 0], [0.4, 0.4, 0.4], H, n, cells_per_h=2, max_neighbors=256,
                     skin=SKIN, max_candidates=768, push_lending=push)
    G.build(particles.state.x, n)
    fields, scratch = particles.reordered
    G.reorder(fields, scratch, n)

    @ti.func
    def wanted(i):   # by the particle's identity (obj), not its sorted place
        return particles.attrs.obj[i] % 3 != 0

    @ti.func
    def lends(i):
        return particles.attrs.obj[i] % 3 == 1

    G.collect(particles.state.x, n, wanted, lends)
    assert G.overflow[None] == 0
    ident = particles.attrs.obj.to_numpy()
    xs = particles.state.x.to_numpy().astype(np.float64)
    cand = G.cand.to_numpy().reshape(n, -1)
    count = G.cand_count.to_numpy()
    reach = H + SKIN
    lenders = np.nonzero(ident % 3 == 1)[0]
    checked = 0
    for i in np.nonzero(ident % 3 == 0)[0][::11]:
        r2 = ((xs[lenders] - xs[i]) ** 2).sum(axis=1)
        want = lenders[r2 < reach * reach]
        rim = set(lenders[np.abs(r2 - reach * reach) < 1e-5 * reach * reach].tolist())
        got = cand[i, :count[i]]
        assert np.all(np.diff(got) > 0), f"lent list of {i} is not sorted"
        assert not set(want.tolist()) ^ set(got.tolist()) - rim, f"particle {i}"
        checked += len(want)
    assert checked > 10000
    # a particle with a list keeps its own candidates (every kind within reach)
    i = np.nonzero(ident % 3 == 2)[0][0]
    r2 = ((xs - xs[i]) ** 2).sum(axis=1)
    assert count[i] == int((r2 < reach * reach).sum())


def test_lists_stale_bounds_the_change_of_every_distance():
    """Lists collected with skin s stay exact while |d_i - d_j| <= s for every pair: the
    bound is the smaller of 2 max |d| and the diagonal of the box of all d (and 0)."""
    s = 1.0
    # everything moving together by 0.6 s (walls at d = 0: box diagonal 0.6 s)
    assert not lists_stale(0.6, 0.6, s)
    # two particles moving apart by 0.6 s each: they separated by 1.2 s
    assert lists_stale(0.6, 1.2, s)
    # displacements in all directions, none over s / 2: 2 max |d| bounds them
    assert not lists_stale(0.49, 0.49 * 2 * 3 ** 0.5, s)
    assert lists_stale(0.51, 0.51 * 2 * 3 ** 0.5, s)
    assert not lists_stale(5.0, 5.0, 0.0)   # no skin: nothing to refresh


def test_masked_gather_matches_the_branching_one():
    """The branch-free list append and kernel give the lists and sums of the plain ones."""
    from icemelt.sph.kernels import cubic, cubic_masked

    rng = np.random.default_rng(6)
    x = rng.uniform(0.0, 0.4, size=(1500, 3))
    particles = _particles(x)
    n = particles.n
    G = NeighborGrid([0, 0, 0], [0.4, 0.4, 0.4], H, n, cells_per_h=2, max_neighbors=128)
    G.build(particles.state.x, n)
    fields, scratch = particles.reordered
    G.reorder(fields, scratch, n)
    plain, masked = ti.field(ti.f32, n), ti.field(ti.f32, n)

    @ti.func
    def w_task(i, j, r_vec, r2, acc: ti.template()):
        acc += cubic(r2, H)

    @ti.func
    def w_masked(i, j, r_vec, r2, acc: ti.template()):
        acc += cubic_masked(r2, H)

    run = _gather_kernel(G, particles, w_task, w_masked)
    run(False, plain)
    lists_plain = G.nbr.to_numpy().reshape(n, -1).copy(), G.nbr_count.to_numpy().copy()
    run(True, masked)
    counts = G.nbr_count.to_numpy()
    assert np.array_equal(counts, lists_plain[1])
    nbr = G.nbr.to_numpy().reshape(n, -1)
    for i in range(n):
        assert np.array_equal(nbr[i, :counts[i]], lists_plain[0][i, :counts[i]])
    assert np.allclose(masked.to_numpy(), plain.to_numpy(), rtol=1e-5, atol=0)
    assert plain.to_numpy().min() > 0


def test_no_out_of_range_access_in_debug_mode(tmp_path):
    """Bounds-checked run (Taichi debug mode) with particles at, past and far from the walls."""
    code = textwrap.dedent("""
        import numpy as np, taichi as ti
        from icemelt import runtime
        runtime.init("cpu", debug=True)
        from icemelt.core.neighbors import NeighborGrid
        from icemelt.core.state import ParticleArrays, Particles
        x = np.array([[0, 0, 0], [0.4, 0.4, 0.4], [-0.05, 0.2, 0.2], [0.45, 0.41, -0.3],
                      [1e6, -1e6, 0], [np.inf, 0, 0], [np.nan, 0.1, 0.1], [0.2, 0.2, 0.2]],
                     np.float32)
        n = len(x)
        particles = Particles(ParticleArrays(x=x, v=np.zeros_like(x), m=np.ones(n, np.float32),
                                     kind=np.zeros(n, np.int32), obj=np.arange(n, dtype=np.int32)))
        G = NeighborGrid([0, 0, 0], [0.4, 0.4, 0.4], 0.05, n, cells_per_h=2, max_neighbors=16)
        @ti.func
        def t(i, j, r, r2, acc: ti.template()):
            acc += 1
        @ti.kernel
        def k():
            for i in range(n):
                c = 0
                G.gather(i, particles.state.x, 0.05, t, c)
        G.build(particles.state.x, n)
        f, s = particles.reordered
        G.reorder(f, s, n)
        k()
        ti.sync()
        keys = G.key.to_numpy()
        assert keys.min() >= 0 and keys.max() < G.n_cells
        # candidate lists with a skin, lent to the odd particles both ways (the lists of
        # particle 0 and of the last one sit at the ends of the candidate array)
        @ti.func
        def even(i):
            return i % 2 == 0
        for push in (True, False):
            S = NeighborGrid([0, 0, 0], [0.4, 0.4, 0.4], 0.05, n, cells_per_h=2,
                             max_neighbors=16, skin=0.01, max_candidates=16, push_lending=push)
            S.build(particles.state.x, n)
            S.reorder(f, s, n)
            S.collect(particles.state.x, n, even, even)
            ti.sync()
        print("OK")
    """)
    script = tmp_path / "debug_grid.py"  # Taichi reads kernel source from a file
    script.write_text(code)
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "OK" in r.stdout
