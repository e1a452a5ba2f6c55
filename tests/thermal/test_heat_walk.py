"""The heat pass inside the force walk (icemelt.sph.wcsph): particles that conduct but
feel no force get the heat terms' walk alone, and particles that feel a force but do
not conduct the force terms' walk alone, each compiled only where a scene can have
them."""
import numpy as np

from icemelt.core.state import KIND_SOLID
from icemelt.scene import scene_from_dict
from icemelt.sim.solver import Simulation
from icemelt.sph.wcsph import WCSPH


def _scene(fixed: bool, radiation: bool = False):
    return scene_from_dict({
        "radiation": {"enabled": radiation},
        "domain": {"lo": [0, 0, 0], "hi": [0.2, 0.2, 0.2]}, "spacing": 0.02,
        "heat": {"melt_speedup": 2e4}, "rigid": {"enabled": True},
        "materials": {"solid": {"density": 2700.0, "conductivity": 2.0, "heat_capacity": 90.0}},
        "air": {"enabled": True, "temperature": 20.0},
        "objects": [{"kind": "ice", "temperature": -5.0,
                     "primitive": {"type": "box", "size": [0.06, 0.06, 0.06]},
                     "position": [0.06, 0.1, 0.04]},
                    {"kind": "solid", "temperature": 60.0, "fixed_temperature": fixed,
                     "primitive": {"type": "box", "size": [0.06, 0.06, 0.06]},
                     "position": [0.15, 0.1, 0.04]}]})


def test_free_solid_conducts_inside_the_force_pass():
    """A 60 degC solid that is not held at its temperature (a tenth of granite's heat
    capacity), beside rigid ice in air: every particle of it cools (the heat walk runs
    for it although it feels no force; without, it stays at 60 degC to the bit), and the
    closed box keeps its thermal energy to 1e-5 while the ice melts. Held at its
    temperature, the same scene compiles no such walk (no particle would take it)."""
    sim = Simulation(_scene(fixed=False))
    assert sim.sph.conducts and sim.sph._heat_alone and not sim.sph._force_alone
    p0 = sim.particles.to_numpy()
    solid = (p0["kind"] == KIND_SOLID) & (p0["obj"] == 1)
    e0 = sim.diagnostics()["thermal_energy"]
    for _ in range(60):
        sim.step()
    p = sim.particles.to_numpy()
    solid_now = (p["kind"] == KIND_SOLID) & (p["obj"] == 1)
    assert solid_now.sum() == solid.sum()
    t = p["T"][solid_now].astype(np.float64)
    assert t.max() < 60.0 - 0.005 and t.mean() < 60.0 - 0.01, (t.max(), t.mean())
    assert abs(sim.diagnostics()["thermal_energy"] / e0 - 1.0) < 1e-5
    assert not Simulation(_scene(fixed=True)).sph._heat_alone


def _two_kernels(sim, make_other, fields):
    """After 10 steps of ``sim``: the scene's force kernel and ``make_other(sim)``'s
    (a WCSPH on the same particles), each from the same state (this step's density and
    boundary pressures, the same enthalpies); the numpy copies of ``fields(sim)``
    after each, and the enthalpies before."""
    for _ in range(10):
        sim.step()
    n, dt = sim.n, sim.dt
    sim.stage_density(n)
    sim.stage_boundary(n)
    p = sim.particles
    other = make_other(sim)
    h0 = p.state.enthalpy.to_numpy()
    out = []
    for sph in (sim.sph, other):
        p.state.enthalpy.from_numpy(h0)
        sph.forces(n, dt, 1.0)
        out.append(tuple(f.to_numpy() for f in fields(sim)))
    return out, h0


def _wcsph(sim, **kw):
    return WCSPH(sim.particles, sim.grid, sim.params, sim.materials, sim.guard, heat=sim.heat,
                 conduct=True, **kw)


def test_walk_with_both_alone_walks_compiled_gives_the_same_bits():
    """The kernel with the walks of the force terms alone and of the heat terms alone
    both compiled in (``force_alone``, ``heat_alone``: the scene has no particle that
    would take the first) gives, from the same state, the same accelerations and
    enthalpies to the bit as the scene's own kernel: every particle that moves also
    conducts, so the choice between the walks picks the same one."""
    out, h0 = _two_kernels(Simulation(_scene(fixed=False)),
                           lambda sim: _wcsph(sim, heat_alone=True, force_alone=True),
                           lambda sim: (sim.particles.a, sim.particles.state.enthalpy))
    assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])
    assert (out[0][1] != h0).sum() > 100


def test_air_walk_without_radiation_pairs_gives_the_same_numbers():
    """With radiation (whose pair acts between other kinds only, ``Term.air_pairs``)
    the air walks without its pair: from the same state the accelerations, enthalpies
    and radiated powers equal those of a kernel that walks every particle
    with every term, to float32 rounding (2e-6 of the largest value: the compiler sums
    a walk's pairs in an order of its own). A term left out of the air's walk that
    does act on air (the conduction term, say) fails it."""
    sim = Simulation(_scene(fixed=False, radiation=True))
    assert sim.sph._air_walk and sim.heat.air_differs

    def every_term(sim):
        every = _wcsph(sim, heat_alone=sim.sph._heat_alone)
        every._air_walk = False   # before its first call, which compiles it
        return every

    out, h0 = _two_kernels(sim, every_term, lambda sim: (
        sim.particles.a, sim.particles.state.enthalpy, sim.heat.radiation.power))
    for x, y in zip(*out):   # to float32 rounding: LLVM reassociates the pair sums by
        # what else the walk holds, so a walk with one term fewer rounds them otherwise
        assert np.abs(x - y).max() <= 2e-6 * np.abs(x).max(), np.abs(x - y).max()
    assert (out[0][1] != h0).sum() > 100 and np.abs(out[0][2]).max() > 0.0
