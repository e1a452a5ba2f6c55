"""Every smoothing ratio the schema allows runs, and every material constant it accepts
is used."""
import pytest

from icemelt.core.neighbors import lattice_neighbor_count, neighbor_capacity
from icemelt.scene import scene_from_dict
from icemelt.scene.load import SceneError
from icemelt.sim.solver import MAX_NEIGHBORS, Simulation


def test_capacity_covers_the_lattice_neighbourhood():
    """Lists hold the rest neighbourhood with the margin of 64 at ratio 2 (27 lattice
    neighbours closer than 2 spacings): from 2.45 on the neighbourhood (81) no longer
    fits in 64 entries."""
    assert neighbor_capacity(2.0, MAX_NEIGHBORS) == MAX_NEIGHBORS
    assert lattice_neighbor_count(2.0) == 27 and lattice_neighbor_count(2.45) == 81
    for ratio in (1.5, 2.0, 2.45, 2.7, 3.0):
        cap = neighbor_capacity(ratio, MAX_NEIGHBORS)
        assert cap % 8 == 0 and cap >= 2.3 * lattice_neighbor_count(ratio)


@pytest.mark.parametrize("ratio", [2.45, 3.0])
def test_large_smoothing_ratio_runs_a_frame(ratio):
    """A settling water block at smoothing_ratio 2.45 and 3.0 (the schema's largest) runs
    a frame: no neighbour list overflows (the run stopped at frame 1 with lists of 64)."""
    sc = {"domain": {"lo": [0, 0, 0], "hi": [0.2, 0.2, 0.2]}, "spacing": 0.02,
          "time": {"fps": 200}, "heat": {"enabled": False}, "sph": {"smoothing_ratio": ratio},
          "water_blocks": [{"lo": [0, 0, 0], "hi": [0.2, 0.2, 0.1]}]}
    sim = Simulation(scene_from_dict(sc))
    sim.advance_frame()
    assert int(sim.grid.overflow[None]) == 0
    assert sim.max_neighbors == neighbor_capacity(ratio, MAX_NEIGHBORS)


@pytest.mark.parametrize("kind", ["ice", "solid"])
def test_boundary_viscosity_is_refused(kind):
    """Ice and solids are boundaries of the fluid (its own viscosity acts at them), so a
    viscosity for them, which nothing would use, is refused with the key's path."""
    sc = {"domain": {"lo": [0, 0, 0], "hi": [0.2, 0.2, 0.2]}, "spacing": 0.02,
          "materials": {kind: {"density": 900.0, "viscosity": 0.5}}}
    with pytest.raises(SceneError, match=f"{kind}.viscosity is not used"):
        scene_from_dict(sc)
    sc["materials"][kind]["viscosity"] = 0.0
    scene_from_dict(sc)
