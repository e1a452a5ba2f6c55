"""Which limit set each step's dt: StepLimits.limited_by, and the per-frame counts the
run log keeps (``dt_limited_by``), which a resumed run gives the same as a straight one
(tests/io/test_checkpoint.py compares the logs)."""
import math

import numpy as np
import pytest

from icemelt.core.state import KIND_AIR, KIND_ICE
from icemelt.core.timestep import HEAT_DT_COEFF, LIMIT_NAMES, StepLimits, heat_limit
from icemelt.scene import scene_from_dict
from icemelt.sim.solver import Simulation


def test_limited_by_names_the_smallest_limit():
    base = dict(cfl=1e-3, force=2e-3, viscous=3e-3, heat=4e-3, max_dt=1.0)
    for name in ("cfl", "force", "viscous", "heat", "max_dt"):
        lim = {**base, name: 1e-4}
        assert StepLimits(dt=1e-4, **lim).limited_by() == name
    assert StepLimits(cfl=math.inf, force=math.inf, viscous=math.inf, heat=math.inf,
                      dt=0.01, max_dt=0.01).limited_by() == "max_dt"
    assert set(LIMIT_NAMES) >= {"cfl", "force", "viscous", "heat", "max_dt", "first step"}


def test_frame_counts_every_step_by_its_limit():
    """A water block collapsing: every step is counted once, by the limit of the step
    before it (the first by "first step"), and the sound speed sets most of them."""
    sim = Simulation(scene_from_dict({
        "domain": {"lo": [0, 0, 0], "hi": [0.3, 0.1, 0.2]}, "spacing": 0.01,
        "water_blocks": [{"lo": [0, 0, 0], "hi": [0.1, 0.1, 0.1]}], "time": {"fps": 50}}))
    for frame in range(2):
        steps = sim.advance_frame()
        counts = sim.diagnostics()["dt_limited_by"]
        assert sum(counts.values()) == steps, (counts, steps)
        assert set(counts) <= set(LIMIT_NAMES) | {"frame end"}
        assert ("first step" in counts) == (frame == 0)
        assert counts.get("cfl", 0) > 0.8 * steps, counts


def _cold_ice_in_air():
    """Two blocks of ice at -20 and -2 degC side by side in still air at -2 degC, the
    dinosaur's melt speed-up (ice's diffusivity 4 x 10^4 times the real one), only heat
    running: every temperature stays in [-20, -2] while the scheme is stable (nothing
    melts), and fresh air against the cold block takes the interface model's largest
    factor."""
    box = {"type": "box", "size": [0.04, 0.06, 0.06]}
    return scene_from_dict({
        "domain": {"lo": [0, 0, 0], "hi": [0.12, 0.1, 0.1], "wall_temperature": -2.0},
        "spacing": 0.01,
        "sph": {"frozen": True}, "heat": {"melt_speedup": 4e4, "max_dt": 1.0},
        "materials": {"solid": {"density": 2700.0, "conductivity": 0.2, "heat_capacity": 900.0}},
        "air": {"enabled": True, "temperature": -2.0},
        "objects": [{"kind": "ice", "primitive": box, "position": [0.04, 0.05, 0.05],
                     "temperature": -20.0},
                    {"kind": "ice", "primitive": box, "position": [0.08, 0.05, 0.05],
                     "temperature": -2.0}]})


def test_heat_limit_is_the_longest_step_stable_at_its_own_alpha():
    """heat_limit with alpha(dt): the step it gives is stable at its own alpha (dt
    alpha(dt) = HEAT_DT_COEFF s^2 at the fixed point), longer than the bound at any
    step (alpha(0), the interface factor unbounded), and a shorter step the other limits
    set is kept with the limit at that step."""
    sim = Simulation(_cold_ice_in_air())
    alpha, s = sim.model.alpha_heat, sim.params.spacing
    c = HEAT_DT_COEFF * s * s
    dt = heat_limit(s, alpha, math.inf)
    assert dt * alpha(dt) == pytest.approx(c, rel=1e-5)
    assert dt > 1.5 * c / alpha(0.0)   # fresh contact at this step: E well short of its bound
    assert sim.dt == pytest.approx(dt, rel=1e-9)
    short = 0.5 * c / alpha(0.0)
    assert heat_limit(s, alpha, short) == pytest.approx(c / alpha(short), rel=1e-12)
    assert heat_limit(s, 0.25, math.inf) == pytest.approx(c / 0.25)


def test_heat_limit_step_keeps_temperatures_within_their_bounds():
    """At the heat limit's own step (every step of the run), conduction with the
    interface model obeys the maximum principle: every temperature stays in the
    initial [-20, -2] degC while the cold block warms. The step is twice the bound at
    any step (alpha(0)); at twice the step itself the scheme is unstable here (the
    checkerboard mode grows, the blocks overshoot past -2 degC and melt); at 1.6 times
    it still holds. (The walls conduct little, so ice sets the limit.)"""
    sim = Simulation(_cold_ice_in_air())
    p0 = sim.particles.to_numpy()
    inside = np.isin(p0["kind"], (KIND_ICE, KIND_AIR))   # not the domain's walls
    lo, hi = math.inf, -math.inf
    for _ in range(40):
        sim.step()
        T = sim.particles.to_numpy()["T"][inside]
        lo, hi = min(lo, T.min()), max(hi, T.max())
    assert sim.dt_why == "heat"
    assert sim.dt * sim.model.alpha_heat(0.0) > 1.9 * HEAT_DT_COEFF * sim.params.spacing ** 2
    assert lo >= -20.0 - 1e-3 and hi <= -2.0 + 1e-3, (lo, hi)
    # the cold block did warm (a step too short to matter would pass the bounds too)
    cold = p0["T"][inside] < -10
    assert T[cold].mean() > -20.0 + 5.0, T[cold].mean()
