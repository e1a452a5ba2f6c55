"""Rigid ice floating in water (Archimedes) against numbers."""
import numpy as np

from icemelt.scene import scene_from_dict
from icemelt.sim.solver import Simulation
from icemelt.core.state import KIND_WATER

S = 0.02          # spacing (m)
N_CUBE = 10       # cube edge in particles
N_TANK = 18       # tank width in particles: 4 spacings of water between cube and walls
RHO_ICE = 916.7   # the scene's default materials (kg/m^3)
RHO_WATER = 999.84


def _floating_cube():
    # water 13 layers deep; the cube's bottom face 5 spacings above the floor, so it starts
    # submerged by 8 of its 10 layers (fraction 0.8) and has to sink about 0.8 spacings
    edge = N_CUBE * S
    mid = N_TANK * S / 2
    sc = {"domain": {"lo": [0, 0, 0], "hi": [N_TANK * S, N_TANK * S, 18 * S]}, "spacing": S,
          "heat": {"enabled": False},
          # the cube never touches a wall; softer contact springs (default ~3600 N/m) only
          # lift the contact step limit above the acoustic one
          "rigid": {"enabled": True, "stiffness": 200.0},
          "sph": {"artificial_viscosity": 0.05},
          "water_blocks": [{"lo": [0, 0, 0], "hi": [N_TANK * S, N_TANK * S, 13 * S]}],
          "objects": [{"kind": "ice", "primitive": {"type": "box", "size": [edge] * 3},
                       "position": [mid, mid, 5 * S + edge / 2], "temperature": -5.0}]}
    return Simulation(scene_from_dict(sc))


def _submerged_fraction(sim):
    """Submerged fraction of the cube from its centre height and the water volume."""
    p = sim.particles.to_numpy()
    w = p["kind"] == KIND_WATER
    # water volume: m / rho, with rho floored at rest density (free-surface particles have
    # a truncated kernel sum, not a lower density); the bulk is ~0.3% compressed
    vol = float((p["m"][w] / np.maximum(p["rho"][w], RHO_WATER)).sum())
    edge = N_CUBE * S
    bottom = sim.diagnostics()["body_positions"][0][2] - edge / 2
    a_tank, a_cube = (N_TANK * S) ** 2, edge ** 2
    # water fills the tank up to level L around the cube: a_tank L - a_cube (L - bottom) = vol
    level = (vol - a_cube * bottom) / (a_tank - a_cube)
    return (level - bottom) / edge


def test_floating_cube_submerged_fraction():
    """An ice cube (rigid body, no heat) released 0.8 submerged in still water settles at
    the submerged volume fraction rho_ice / rho_water = 0.917, within 0.02.

    The cube is 10 particles across, so 0.02 of fraction is 0.2 spacings. The fraction
    is (L - z_bottom) / edge, with z_bottom the body's centre of mass minus half its edge
    and L the water level that holds the counted water volume (sum of m / rho) in the
    tank around the cube, both faces of the water taken half a spacing beyond the
    boundary particles' centres (the fluid-wall and fluid-ice standoff settles at about
    one spacing, centre to centre). Averaged over the last second of 2.5 s, sampled
    every 10 steps, after the heave has died down. (The top water particles' centres
    plus half a spacing are not a usable level: the surface layers sit closer than a
    spacing, which puts that level about 0.3 spacings low and the fraction 0.03 low.)
    """
    sim = _floating_cube()
    samples = []
    while sim.time < 2.5:
        sim.step()
        if sim.time > 1.5 and sim.steps % 10 == 0:
            samples.append(_submerged_fraction(sim))
    fraction = float(np.mean(samples))
    assert sim.diagnostics()["bodies"] == 1
    assert abs(fraction - RHO_ICE / RHO_WATER) < 0.02, (fraction, np.std(samples))
