"""The neighbour skin in a running simulation: the lists of every step equal brute force
at the positions of that step's density pass, the grid is sorted only when a particle
has moved more than half the skin (and at every frame's first step), and the flow
is the flow of a run that sorts every step."""
import dataclasses

import numpy as np

from icemelt.bench import dam_break
from icemelt.builder import build_model
from icemelt.scene import scene_from_dict
from icemelt.solver import Simulation
from icemelt.state import KIND_AIR, KIND_WATER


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
                      sim.particles.model.kind.to_numpy()))

    sim.stage_density = density_and_snapshot
    rng = np.random.default_rng(0)
    steps = 120
    for _ in range(steps):
        sim.step()
    refreshes = [s[3] for s in snaps]
    # sorted at the first step (step() alone never starts a frame), then again only
    # when the falling column had moved half the skin: more than once, not every step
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
