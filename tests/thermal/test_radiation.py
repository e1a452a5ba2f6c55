"""Thermal radiation (icemelt.thermal.radiation) against the Stefan-Boltzmann law with
the bodies' geometric areas, an energy budget and the view factor of a hot sphere."""
import math

import numpy as np
import pytest

from icemelt.core.state import KIND_ICE
from icemelt.scene import scene_from_dict
from icemelt.sim.solver import Simulation
from icemelt.thermal.radiation import KELVIN, SIGMA

EPS_ICE = 0.97


def _scene(objects, spacing, ambient=20.0, **extra):
    return scene_from_dict({
        "domain": {"lo": [0, 0, 0], "hi": [0.3, 0.3, 0.3]}, "spacing": spacing,
        "gravity": [0, 0, 0],
        "radiation": {"enabled": True, "ambient_temperature": ambient},
        "objects": list(objects), **extra})


def _ice(primitive, temperature=0.0, position=(0.15, 0.15, 0.15)):
    return {"kind": "ice", "temperature": temperature, "primitive": primitive,
            "position": list(position)}


def _absorbed_power(sim, t_end):
    """Mean power the particles took in over [0, t_end] (W), from their thermal energy."""
    e0 = sim.diagnostics()["thermal_energy"]
    sim.run_until(t_end)
    return (sim.diagnostics()["thermal_energy"] - e0) / sim.time


@pytest.mark.parametrize("spacing", [0.01, 0.00625])
def test_ice_cube_absorbs_stefan_boltzmann_power_of_its_area(spacing):
    """A 10 cm cube of ice at 0 degC in a 20 degC room, no air: while it melts its
    surface stays at 0 degC, so it takes in eps sigma (T_a^4 - T^4) 6 L^2."""
    L = 0.1
    sim = Simulation(_scene([_ice({"type": "box", "size": [L, L, L]})], spacing))
    assert sim.built.counts["ice"] == round(L / spacing) ** 3
    power = _absorbed_power(sim, 0.05)
    exact = EPS_ICE * SIGMA * (293.15 ** 4 - KELVIN ** 4) * 6 * L * L
    assert power == pytest.approx(exact, rel=0.05), (power, exact)
    assert abs(power / exact - 1) < 0.01   # measured: exact to 1e-4 on the lattice


@pytest.mark.parametrize("spacing,radius", [(0.01, 0.05), (0.00625, 0.05)])
def test_sphere_gets_its_own_area_not_the_cube_s(spacing, radius):
    """The sphere's particles add up to 4 pi R^2 (R from their volume), not to the
    1.5 x of the faces of their lattice cells, nor to the enclosing cube's 24 R^2."""
    sim = Simulation(_scene([_ice({"type": "sphere", "radius": radius})], spacing))
    n = sim.built.counts["ice"]
    r_eff = (3 * n * spacing ** 3 / (4 * math.pi)) ** (1 / 3)
    power = _absorbed_power(sim, 0.02)
    area = float(sim.heat.radiation.area.to_numpy().sum())
    sphere = 4 * math.pi * r_eff ** 2
    assert area == pytest.approx(sphere, rel=0.05), (area, sphere)
    exact = EPS_ICE * SIGMA * (293.15 ** 4 - KELVIN ** 4) * sphere
    assert power == pytest.approx(exact, rel=0.05), (power, exact)


def test_radiation_energy_budget_closes():
    """Ice warming and melting (its melt water radiating as water) under a hot plate
    held at 150 degC, no air: the thermal energy changes by the time integral of the
    radiation the particles took in (every step's ``total_power``), to 1 %. (A free solid is
    left out: its float32 enthalpy, c T of a few 1e4 J/kg, cannot hold the 1e-2 J/kg
    a step of radiation adds.)"""
    objects = [
        _ice({"type": "box", "size": [0.06, 0.06, 0.06]}, temperature=-10.0,
             position=(0.1, 0.15, 0.15)),
        {"kind": "solid", "temperature": 150.0, "fixed_temperature": True,
         "primitive": {"type": "box", "size": [0.2, 0.2, 0.02]}, "position": [0.15, 0.15, 0.03]},
    ]
    sim = Simulation(_scene(objects, 0.01, heat={"melt_speedup": 50000.0}))
    d0 = sim.diagnostics()
    paid = 0.0
    while sim.time < 0.3:
        dt = sim.step()
        paid += dt * sim.heat.radiation.total_power(sim.n)
    d1 = sim.diagnostics()
    assert d1["melted_fraction"] > 0.05          # the ice did melt
    gained = d1["thermal_energy"] - d0["thermal_energy"]
    assert paid > 0 and gained == pytest.approx(paid, rel=0.01), (gained, paid)


def test_hot_sphere_irradiates_the_face_that_sees_it():
    """A room at 0 degC, ice at 0 degC, and a sphere held at 500 degC in front of a
    6 cm cube: the facing side takes in eps_i eps_k sigma (T_k^4 - T_a^4) F per unit
    area, F = (r / d)^2 cos theta the exact view factor of a sphere from a surface
    element that sees all of it (summed over the face's particles, each at its own d
    and theta), and the far side nothing."""
    r = 0.05
    centre = np.array([0.06, 0.15, 0.15])
    sphere_at = centre + [0.03 + 0.125, 0.0, 0.0]
    objects = [
        _ice({"type": "box", "size": [0.06, 0.06, 0.06]}, position=tuple(centre)),
        {"kind": "solid", "temperature": 500.0, "fixed_temperature": True,
         "primitive": {"type": "sphere", "radius": r}, "position": list(sphere_at)},
    ]
    sim = Simulation(_scene(objects, 0.01, ambient=0.0))
    sim.step()                         # the first step sorts the particles
    p0 = sim.particles.to_numpy()
    dt = sim.step()
    p1 = sim.particles.to_numpy()
    assert np.array_equal(p0["x"], p1["x"])   # same order, nothing moved
    ice = p0["kind"] == KIND_ICE
    power = p0["m"] * (p1["h"] - p0["h"]) / dt
    x = p0["x"]
    front = ice & (x[:, 0] > x[ice, 0].max() - 1e-6)
    back = ice & (x[:, 0] < x[ice, 0].min() + 1e-6)
    assert front.sum() == back.sum() == 36
    # the face's elements lie half a spacing beyond the particles
    to = sphere_at - (x[front] + [0.005, 0.0, 0.0])
    dist = np.linalg.norm(to, axis=1)
    view = (r / dist) ** 2 * (to[:, 0] / dist)
    t_k, t_a = 500.0 + KELVIN, KELVIN
    exact = EPS_ICE * 0.9 * SIGMA * (t_k ** 4 - t_a ** 4) * (view * 0.01 ** 2).sum()
    got = power[front].sum()
    assert got == pytest.approx(exact, rel=0.05), (got, exact)
    assert abs(power[back].sum()) < 1e-3 * got
