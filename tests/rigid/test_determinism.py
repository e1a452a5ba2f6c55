"""The per-body sums of rigid ice (icemelt.rigid.sums) in a fixed order: a rigid scene
gives the same numbers run after run on several threads, and the sums are right."""
import numpy as np

from icemelt.core.state import KIND_ICE
from icemelt.scene import scene_from_dict
from icemelt.sim.solver import Simulation

S = 0.02


def _scene():
    # two ice blocks side by side in a water tank, the right one tilted onto the left:
    # fluid force on both bodies, contacts with the floor and between the bodies
    box = lambda size, pos, kind, **kw: {"kind": kind, "primitive": {"type": "box", "size": size},
                                         "position": pos, **kw}
    return scene_from_dict({
        "domain": {"lo": [0, 0, 0], "hi": [0.4, 0.24, 0.3]}, "spacing": S,
        "objects": [box([0.4, 0.24, 0.1], [0.2, 0.12, 0.05], "water"),
                    box([0.12, 0.12, 0.12], [0.12, 0.12, 0.07], "ice"),
                    box([0.1, 0.12, 0.14], [0.25, 0.12, 0.09], "ice", rotation=[0, -20, 0])],
        "heat": {"enabled": False}, "rigid": {"enabled": True}})


def _run(steps):
    sim = Simulation(_scene())
    for _ in range(steps):
        sim.step(2e-4)
    return sim


def test_rigid_run_is_bit_for_bit_reproducible():
    """Two runs of 60 steps agree to the bit: positions, velocities and the bodies'
    momenta (the sums were atomics in thread order before: the runs drifted apart)."""
    a, b = _run(60), _run(60)
    pa, pb = a.particles.to_numpy(), b.particles.to_numpy()
    assert a.diagnostics()["bodies"] == 2
    for k in ("x", "v"):
        assert np.array_equal(pa[k], pb[k]), k
    for qa, qb in zip(a.rigid.bodies(), b.rigid.bodies()):
        assert np.array_equal(qa, qb)


def test_body_sums_match_the_particles():
    """Mass, centre of mass and linear momentum of each body equal the float64 sums over
    its particles to float32 rounding (after a rebuild: the bodies are summed from
    their particles). One particle missed or counted twice is 1 part in ~200."""
    sim = _run(20)
    sim.rigid.reset()          # rebuild at the next step, from the particles
    sim.step(0.0)
    p = sim.particles.to_numpy()
    mass, com, lin, _ = sim.rigid.bodies()
    for k, b in enumerate(sim.rigid.ids()):
        sel = (p["body"] == b) & (p["kind"] == KIND_ICE)
        m = p["m"][sel].astype(np.float64)
        assert abs(mass[k] / m.sum() - 1) < 1e-5
        c = (m[:, None] * p["x"][sel]).sum(0) / m.sum()
        assert np.abs(com[k] - c).max() < 1e-5 * S
        P = (m[:, None] * p["v"][sel]).sum(0)
        assert np.abs(lin[k] - P).max() <= 1e-5 * max(np.abs(P).max(), 1e-9) + 1e-9
