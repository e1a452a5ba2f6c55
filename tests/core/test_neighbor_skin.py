"""The neighbour skin in a running simulation: the lists of every step equal brute force
at the positions of that step's density pass, the walls' pressures from their lent lists
equal the brute-force extrapolation, the grid is sorted only when two particles'
displacements may differ by more than the skin (and at every frame's first step), and
the flow is the flow of a run that sorts every step."""
import dataclasses

import numpy as np

from icemelt.app.bench import dam_break
from icemelt.sim.builder import build_model
from icemelt.scene import scene_from_dict
from icemelt.sim.solver import Simulation
from icemelt.sph.kernels import cubic_np
from icemelt.core.state import KIND_AIR, KIND_SOLID, KIND_WATER


def _dam(n=1000):
    sc = dam_break(n)
    sc["time"] = {"fps": 50}
    return scene_from_dict(sc, source="<dam>")


def _brute_lists(x, h, rows):
    out = {}
    for i in rows:
        r2 = ((x - x[i]) ** 2).sum(axis=1, dtype=np.float64)
        out[i] = (set(np.nonzero(r2 < h * h)[0].tolist()),
                  set(np.nonzero(np.abs(r2 - h * h) < 1e-4 * h * h)[0].tolist()))
    return out


def test_lists_are_exact_every_step_and_the_grid_is_sorted_only_when_needed():
    loaded = _dam()
    sim = Simulation(loaded)
    assert sim.grid.skin > 0
    h = sim.params.h
    snaps = []
    density = sim.stage_density

    def density_and_snapshot(n):
        density(n)
        snaps.append((sim.particles.state.x.to_numpy(), sim.grid.nbr.to_numpy(),
                      sim.grid.nbr_count.to_numpy(), sim.refreshes,
                      sim.particles.attrs.kind.to_numpy()))

    sim.stage_density = density_and_snapshot
    rng = np.random.default_rng(0)
    steps = 120
    for _ in range(steps):
        sim.step()
    refreshes = [s[3] for s in snaps]
    # sorted at the first step (step() alone never starts a frame), then again only
    # when the falling column had moved far enough: more than once, not every step
    assert refreshes[0] == 1
    assert 3 <= sim.refreshes <= steps // 2
    for k in range(0, steps, 7):
        x, nbr, count, _, kind = snaps[k]
        fluid = np.nonzero((kind == KIND_WATER) | (kind == KIND_AIR))[0]
        nbr = nbr.reshape(sim.n, -1)
        rows = rng.choice(fluid, 60, replace=False)
        for i, (want, rim) in _brute_lists(x, h, rows).items():
            got = set(nbr[i, :count[i]].tolist())
            assert not (want ^ got) - rim, f"step {k}, particle {i}"



def test_a_frame_starts_from_fresh_lists():
    sim = Simulation(_dam(500))
    sim.advance_frame()
    first = sim.refreshes
    sim.step()
    sim.refresh_due = False
    sim.advance_frame()   # its first step sorts whatever the particles did
    assert sim.refreshes >= first + 1


def test_flow_with_the_skin_is_the_flow_that_sorts_every_step():
    """Same dam break, same steps, with the skin and without: the two differ only in
    the order of the sums (and so in the last bits)."""
    loaded = _dam()
    model = build_model(loaded)
    a = Simulation(loaded, model)
    b = Simulation(loaded, dataclasses.replace(model, neighbor_skin=0.0))
    assert b.grid.skin == 0
    for _ in range(150):
        dt = a.dt
        a.step(dt)
        b.step(dt)
    assert a.refreshes < 0.5 * b.refreshes
    da, db = a.diagnostics(), b.diagnostics()
    assert da["kinetic_energy"] > 1e-3   # the column is falling
    assert abs(da["kinetic_energy"] / db["kinetic_energy"] - 1.0) < 1e-4
    xa = np.sort(a.particles.state.x.to_numpy()[:, 2])
    xb = np.sort(b.particles.state.x.to_numpy()[:, 2])
    assert np.abs(xa - xb).max() < 1e-5 * a.params.h / 0.02 * 0.02 + 1e-6


def test_wall_pressures_from_lent_lists_equal_brute_force():
    """The walls keep no lists: the fluid lends its candidates at each sort. At every
    step, also those between sorts while the water moves along the walls, each wall's
    pressure is Adami's extrapolation over all the water within h, computed here by
    brute force (a lent list missing water that came within h since the sort, or
    holding walls, fails)."""
    sim = Simulation(_dam())
    h = sim.params.h
    g = np.asarray(sim.params.gravity)
    snaps = []
    boundary = sim.stage_boundary

    def boundary_and_snapshot(n):
        boundary(n)
        snaps.append((sim.particles.state.x.to_numpy().astype(np.float64),
                      sim.particles.p.to_numpy().astype(np.float64),
                      sim.particles.rho.to_numpy().astype(np.float64),
                      sim.particles.attrs.kind.to_numpy(), sim.refreshes))

    sim.stage_boundary = boundary_and_snapshot
    for _ in range(80):
        sim.step()
    between = 0
    for k in range(1, 80, 4):
        x, p, rho, kind, refreshes = snaps[k]
        between += refreshes == snaps[k - 1][4]
        water = np.nonzero(kind == KIND_WATER)[0]
        walls = np.nonzero(kind == KIND_SOLID)[0]
        r_vec = x[walls][:, None, :] - x[water][None, :, :]
        r = np.linalg.norm(r_vec, axis=2)
        w = cubic_np(r, h)
        wsum = w.sum(axis=1)
        num = (w * p[water]).sum(axis=1) + (w * rho[water] * (r_vec @ g)).sum(axis=1)
        want = np.where(wsum > 0, np.maximum(num / np.where(wsum > 0, wsum, 1.0), 0.0), 0.0)
        assert (want > 0).sum() > 100   # the floor under the column, at least
        # walls with water at h to float32 rounding may count it or not
        sure = ~(np.abs(r - h) < 1e-5 * h).any(axis=1)
        np.testing.assert_allclose(p[walls][sure], want[sure], rtol=1e-3,
                                   atol=1e-4 * want.max(), err_msg=f"step {k}")
    assert between >= 10   # most checks fell between sorts


def test_flow_moving_together_keeps_its_lists():
    """A block of water coasting at 0.5 m/s in zero gravity: the pairs' distances do not
    change, only those to the walls, so the lists must be refreshed once the block has
    moved a skin (the box of the displacements, which holds the walls' d = 0), not half
    a skin (twice the largest displacement), and they stay exact throughout."""
    a = 0.1
    loaded = scene_from_dict({
        "name": "coast", "domain": {"lo": [0, 0, 0], "hi": [4 * a, a, a]}, "spacing": 0.01,
        "gravity": [0, 0, 0], "heat": {"enabled": False}, "time": {"fps": 50},
        "water_blocks": [{"lo": [a, 0.2 * a, 0.2 * a], "hi": [2 * a, 0.8 * a, 0.8 * a],
                          "velocity": [0.5, 0, 0]}]}, source="<coast>")
    sim = Simulation(loaded)
    h, skin = sim.params.h, sim.grid.skin
    for step in range(60):
        sim.step()
        if step % 10 == 9:
            x = sim.particles.state.x.to_numpy()
            nbr = sim.grid.nbr.to_numpy().reshape(sim.n, -1)
            count = sim.grid.nbr_count.to_numpy()
            water = np.nonzero(sim.particles.attrs.kind.to_numpy() == KIND_WATER)[0]
            for i, (want, rim) in _brute_lists(x, h, water[::37]).items():
                assert not (want ^ set(nbr[i, :count[i]].tolist())) - rim
    moved, per_step = 0.5 * sim.time, 0.5 * sim.dt
    assert moved > 6 * skin
    # one sort at the start, then one per skin moved (the sort comes at the step after
    # the bound passes the skin); twice as many by 2 max |d|
    assert moved / (skin + per_step) - 1 <= sim.refreshes - 1 <= moved / skin + 1
