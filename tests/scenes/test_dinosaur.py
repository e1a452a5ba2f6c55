"""The default scene's first event (the paper's Fig. 3 text): the thin parts melt first.

A reduced copy of scenes/dinosaur.yaml (spacing 2 cm instead of 1.3, everything else
as shipped) runs until an eighth of the ice has melted, before anything moves; each
ice particle is put into the part of scenes/meshes/make_dinosaur.py it lies deepest
in, and the arms, the legs and the thin end of the tail must have melted more than
the torso, and their median particle more than the torso's median particle (which has
barely started to melt).
"""
import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from icemelt.sim.materials import latent_heat
from icemelt.scene import load_scene
from icemelt.scene.schema import Scene
from icemelt.sim.builder import build_model
from icemelt.sim.solver import Simulation
from icemelt.core.state import KIND_ICE

ROOT = Path(__file__).resolve().parents[2]
SCENE = ROOT / "scenes" / "dinosaur.yaml"
#: Stop when this much of the ice has melted (the arms are not yet cut through).
MELTED = 0.12


def _layout():
    spec = importlib.util.spec_from_file_location(
        "make_dinosaur", ROOT / "scenes" / "meshes" / "make_dinosaur.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _reduced(spacing=0.02):
    loaded = load_scene(SCENE)
    data = loaded.scene.model_dump()
    data["spacing"] = spacing
    return dataclasses.replace(loaded, scene=Scene.model_validate(data))


@pytest.mark.slow
def test_thin_parts_melt_before_the_torso():
    layout = _layout()
    loaded = _reduced()
    names = [o.name for o in loaded.scene.objects]
    obj = names.index("dinosaur")
    offset = np.asarray(loaded.scene.objects[obj].position, np.float64)
    sim = Simulation(loaded, build_model(loaded))
    latent = latent_heat(loaded.scene)

    def ice(p):
        sel = (p["kind"] == KIND_ICE) & (p["obj"] == obj)
        return p["x"][sel].astype(np.float64), np.clip(p["h"][sel] / latent, 0.0, 1.0)

    x0, _ = ice(sim.particles.to_numpy())
    part0 = layout.part_of(x0 - offset)
    while sim.diagnostics()["melted_fraction"] < MELTED:
        assert sim.time < 3.0, "the ice melts far slower than the shipped scene's story needs"
        sim.advance_frame()
    x1, melted = ice(sim.particles.to_numpy())
    # nothing has moved yet: every ice particle is still within a quarter spacing of a
    # lattice site of frame 0 (the body settles a millimetre or two into its contacts)
    d = np.min(np.linalg.norm(x1[:, None, :] - x0[None, ::1, :], axis=2), axis=1)
    assert d.max() < 0.25 * loaded.scene.spacing
    part1 = layout.part_of(x1 - offset)
    part_names = [n for n, _, _ in layout.PARTS]

    def melted_fraction(name):
        i = part_names.index(name)
        return 1.0 - (1.0 - melted[part1 == i]).sum() / np.count_nonzero(part0 == i)

    torso = melted_fraction("body")
    torso_median = np.median(melted[part1 == part_names.index("body")])
    thin = {n: melted_fraction(n) for n in layout.THIN_PARTS}
    medians = {n: float(np.median(melted[part1 == part_names.index(n)])) for n in layout.THIN_PARTS}
    # measured at 12% melted: arms 0.40 / 0.38, legs 0.15 / 0.15, tail end 0.15, torso 0.05;
    # medians 0.26, 0.12, 0.15 against the torso's 0.005
    for name in layout.THIN_PARTS:
        assert thin[name] > 2.0 * torso, (name, thin, torso)
        assert medians[name] > 5.0 * torso_median + 0.05, (name, medians, torso_median)
