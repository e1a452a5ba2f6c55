"""The air-air pairs' slower clock (multi-rate conduction, icemelt.thermal.heat) against
the single clock, and its energy budget."""
from dataclasses import replace

import numpy as np
import pytest

from icemelt.core.state import KIND_AIR
from icemelt.scene import scene_from_dict
from icemelt.sim.builder import build_model
from icemelt.sim.solver import Simulation
from icemelt.thermal.heat import AIR_HEAT_EVERY


def _blob_and_ice():
    """A hot air blob rising beside an ice cube in still air, in a closed box whose walls
    take no heat. The air conducts 4 times better than real air, so that its own pairs
    cool the blob by a measurable amount in 0.3 s (while the slower clock still runs
    every AIR_HEAT_EVERY steps: its time cap, 1 % of air's own diffusion limit, is
    longer than that many steps)."""
    return scene_from_dict({
        "domain": {"lo": [0, 0, 0], "hi": [0.24, 0.2, 0.3]}, "spacing": 0.02,
        "heat": {"melt_speedup": 2e4},
        "materials": {"air": {"density": 1.293, "viscosity": 1.8e-5, "conductivity": 0.1,
                              "heat_capacity": 1005.0}},
        "air": {"enabled": True, "temperature": 20.0},
        "objects": [{"name": "blob", "kind": "air", "temperature": 80.0,
                     "primitive": {"type": "sphere", "radius": 0.05},
                     "position": [0.07, 0.1, 0.1]},
                    {"name": "ice", "kind": "ice", "temperature": -5.0,
                     "primitive": {"type": "box", "size": [0.06, 0.06, 0.06]},
                     "position": [0.18, 0.1, 0.05]}]})


def _run(single: bool):
    loaded = _blob_and_ice()
    model = build_model(loaded)
    if single:
        model = replace(model, thermal=replace(model.thermal, air_every=1))
    sim = Simulation(loaded, model)
    e0 = sim.diagnostics()["thermal_energy"]
    shares = []
    air_share = sim.heat.air_share

    def spy(dt, last=False):
        shares.append(air_share(dt, last))
        return shares[-1]

    sim.heat.air_share = spy
    sim.run_until(0.3)
    p = sim.particles.to_numpy()
    blob = (p["obj"] == 0) & (p["kind"] == KIND_AIR)
    return sim, e0, p["T"][blob].astype(np.float64).mean(), shares


@pytest.fixture(scope="module")
def runs():
    return _run(single=True), _run(single=False)


def test_slow_clock_runs_every_eighth_step_over_the_time_since(runs):
    (_, _, _, one), (sim, _, _, multi) = runs
    assert all(s == 1.0 for s in one)
    waits = [s for s in multi if s == 0.0]
    assert len(waits) > 0.8 * len(multi) * (AIR_HEAT_EVERY - 1) / AIR_HEAT_EVERY
    # each run covers the steps since the last: the shares add up to the step count
    assert sum(multi) == pytest.approx(len(multi), rel=0.02)
    assert multi[-1] > 0.0   # the run's last step brings the air up to date


def test_slow_clock_conserves_energy(runs):
    """The walls take no heat: the thermal energy (air, ice, melt water) is the same
    after 0.3 s to 1e-5 (measured 2e-8), with the air-air pairs on their slower clock;
    70 % of the ice melts meanwhile."""
    _, (sim, e0, _, _) = runs
    e1 = sim.diagnostics()["thermal_energy"]
    assert abs(e1 / e0 - 1.0) < 1e-5, e1 / e0
    assert sim.diagnostics()["melted_fraction"] > 0.5   # the interface did work


def test_slow_clock_matches_the_single_clock(runs):
    """The blob's particles lose heat only by conduction (their own temperatures move
    with them): over 0.3 s they cool by the same amount on either clock, within 1 % of
    that cooling (measured 0.13 %: 5.65 K against 5.66 K), and the ice melts the same
    to 0.1 % (measured 4e-5). (Never running the air-air pairs leaves the blob at
    80 degC; running them every eighth step over one step's time only loses 86 % of its
    cooling.)"""
    (s1, _, t1, _), (s8, _, t8, _) = runs
    cooled = 80.0 - t1
    assert cooled > 1.0, cooled   # the air's own pairs matter here
    assert abs(t8 - t1) < 0.01 * cooled, (t1, t8, cooled)
    m1 = s1.diagnostics()["melted_fraction"]
    m8 = s8.diagnostics()["melted_fraction"]
    assert m8 == pytest.approx(m1, rel=1e-3)
