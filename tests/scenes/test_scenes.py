"""Every shipped scene validates and runs a few steps (after Warp's test_examples)."""
from pathlib import Path

import numpy as np
import pytest

from icemelt.scene import load_scene
from icemelt.sim.builder import build_model
from icemelt.sim.solver import Simulation

SCENES = sorted((Path(__file__).resolve().parents[2] / "scenes").glob("*.yaml"))


def test_there_are_scenes():
    assert len(SCENES) >= 2


@pytest.mark.parametrize("path", SCENES, ids=[p.stem for p in SCENES])
def test_scene_runs_a_few_steps(path):
    loaded = load_scene(path)
    pl = build_model(loaded)
    assert pl.built.counts["water"] + pl.built.counts["ice"] > 0
    sim = Simulation(loaded, pl)
    m0 = sim.diagnostics()["total_mass"]
    for _ in range(5):
        sim.step()
    p = sim.particles.to_numpy()
    assert np.isfinite(p["x"]).all() and np.isfinite(p["v"]).all()
    assert sim.diagnostics()["total_mass"] == m0
    assert sim.time > 0
