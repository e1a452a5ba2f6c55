"""Which limit set each step's dt: StepLimits.limited_by, and the per-frame counts the
run log keeps (``dt_limited_by``), which a resumed run gives the same as a straight one
(tests/io/test_checkpoint.py compares the logs)."""
import math

from icemelt.core.timestep import LIMIT_NAMES, StepLimits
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
