"""Contacts of rigid ice see the whole body (docs/model.md, "Rigid ice"), against numbers."""
import numpy as np
import pytest

from icemelt.scene import scene_from_dict
from icemelt.solver import Simulation
from icemelt.state import KIND_ICE

G = 9.81
S = 0.025


def _sim(objects, hi, gravity=(0.0, 0.0, -G), rigid=None, **extra):
    sc = {"domain": {"lo": [0, 0, 0], "hi": list(hi)}, "spacing": S, "gravity": list(gravity),
          "objects": objects, "heat": {"enabled": False},
          "rigid": {"enabled": True, **(rigid or {})}, **extra}
    return Simulation(scene_from_dict(sc))


def _box(size, pos, kind="ice", **kw):
    return {"kind": kind, "primitive": {"type": "box", "size": list(size)}, "position": list(pos), **kw}


def _run_to(sim, t_end):
    while sim.time < t_end - 1e-9:
        sim.step(min(sim.dt, t_end - sim.time))


def _positions(sim):
    d = sim.diagnostics()
    return dict(zip(d["body_ids"], (np.array(c) for c in d["body_positions"])))


def _tilted(tan_angle):
    th = np.arctan(tan_angle)
    return th, (G * np.sin(th), 0.0, -G * np.cos(th))


@pytest.mark.parametrize("e", [0.5, 0.1])
def test_cube_rebounds_to_e_squared_of_its_drop(e):
    """A cube of 4 x 4 x 4 particles dropped from h = 2 spacings onto the floor: its centre
    rebounds to e^2 h within 25% for e = 0.5 and below 0.05 h for
    e = 0.1 (it does not leave the floor; measured 0.99 e^2 h and no rebound). With one
    particle's mass in the dashpot the body had a fraction of the damping it should."""
    h = 2 * S
    sim = _sim([_box([0.1, 0.1, 0.1], [0.15, 0.15, 0.05 + h])], [0.3, 0.3, 0.3],
               rigid={"restitution": e})
    z_rest = 0.05   # centre at rest: bottom particle centres half a spacing above the floor
    z, falling = [], True
    while sim.time < 0.35:
        sim.step()
        z.append(_positions(sim)[0][2])
        if falling and len(z) > 1 and z[-1] > z[-2]:
            falling = False
            first_up = len(z) - 1
    rebound = (max(z[first_up:]) - z_rest) / h
    if e == 0.5:
        assert abs(rebound / e ** 2 - 1.0) < 0.25, rebound
    else:
        assert rebound < 0.05, rebound


def _bottom_x(sim):
    """Mean x of the lowest layer of ice particles (m): where the block meets the floor."""
    p = sim.particles.to_numpy()
    ice = p["kind"] == KIND_ICE
    z = p["x"][ice, 2]
    return float(p["x"][ice][z < z.min() + 0.5 * S, 0].mean())


def test_tall_block_held_by_friction_does_not_creep():
    """A block 20 layers high (6 x 4 footprint) on an incline with tan = 0.15 < mu = 0.3
    (tilted gravity over the flat floor): its bottom layer slides less than 0.05 spacing
    in 1 s (measured 0.009). (The centre rocks by about 0.1 spacing on the springs; a
    footprint of 4 particles tips, its bottom particles' centres being 0.15 of the
    centre's height apart.) With one particle's mass in the friction cap the stopping
    force was 20 times too small for the body."""
    _, g = _tilted(0.15)
    sim = _sim([_box([0.15, 0.1, 0.5], [0.2, 0.15, 0.25])], [0.4, 0.3, 0.55], gravity=g,
               rigid={"friction_solid": 0.3})
    _run_to(sim, 0.1)
    x0 = _bottom_x(sim)
    _run_to(sim, 1.1)
    assert abs(_bottom_x(sim) - x0) < 0.05 * S, (_bottom_x(sim) - x0) / S


def _stack(tan_angle, duration):
    """Two 4 x 4 x 4 cubes stacked on the floor under gravity tilted by tan_angle: the
    top cube's x offset from the lower one over ``duration`` after 0.1 s, the lower
    cube's x displacement, and the Coulomb distance of the top one on ice."""
    th, g = _tilted(tan_angle)
    sim = _sim([_box([0.1, 0.1, 0.1], [0.2, 0.125, 0.05]), _box([0.1, 0.1, 0.1], [0.2, 0.125, 0.15])],
               [0.6, 0.25, 0.3], gravity=g)
    _run_to(sim, 0.1)
    p0 = _positions(sim)
    _run_to(sim, 0.1 + duration)
    p1 = _positions(sim)
    rel = (p1[1] - p1[0])[0] - (p0[1] - p0[0])[0]
    mu = 0.1   # rigid.friction_ice default
    a = G * (np.sin(th) - mu * np.cos(th))
    coulomb = 0.5 * a * ((0.1 + duration) ** 2 - 0.1 ** 2)
    return rel, (p1[0] - p0[0])[0], coulomb


def test_stacked_cubes_rest_below_ice_friction_angle():
    """tan = 0.05 < friction_ice = 0.1: the top cube stays on the lower one (relative
    motion under 0.05 spacing in 0.5 s; measured 0.005) and the lower one on the floor."""
    rel, lower, _ = _stack(0.05, 0.5)
    assert abs(rel) < 0.05 * S and abs(lower) < 0.05 * S, (rel / S, lower / S)


def test_top_cube_slides_off_past_ice_friction_angle():
    """tan = 0.2: past the ice-ice friction angle (0.1) but below ice on the floor (0.3):
    the top cube slides on the lower one as g (sin - mu_ice cos), within 20% over 0.25 s
    (measured +10%), while the lower one stays (under 0.05 spacing). Spheres between the
    two bodies made an egg crate: the top cube sank into the hollows, caught and pushed
    the lower one off its place."""
    rel, lower, coulomb = _stack(0.2, 0.25)
    assert abs(rel / coulomb - 1.0) < 0.2, (rel, coulomb)
    assert abs(lower) < 0.05 * S, lower / S


def test_cube_on_support_in_air_presses_with_its_weight():
    """An ice cube on a solid support in still air (air.mass_scale 100): the contact force
    on it over 0.1 s is its weight within 1% (measured +0.26%: air's gauge pressure at its
    physical density on the top face, about 0.2%, the support sealing the bottom). With
    the heavy air's pressure on the ice that pressure alone was about 20% of the weight."""
    sc_objects = [_box([0.1, 0.1, 0.1], [0.15, 0.15, 0.15]),
                  _box([0.15, 0.15, 0.1], [0.15, 0.15, 0.05], kind="solid")]
    sim = _sim(sc_objects, [0.3, 0.3, 0.35], air={"enabled": True, "temperature": 0.0})
    _run_to(sim, 0.3)
    forces = []
    while sim.time < 0.4:
        sim.step()
        forces.append(sim.rigid.contact_forces()[0])
    m = sim.rigid.bodies()[0][0]
    ratio = float(np.mean(forces, axis=0)[2] / (m * G))
    assert abs(ratio - 1.0) < 0.01, ratio


def test_turned_body_keeps_its_lattice_across_a_checkpoint():
    """Zero gravity, a 4 x 4 x 4 cube turned by spinning: its particles' faces in the
    body frame are the cube's 96 outer faces, and after a checkpoint round trip too
    (body orientations are saved; rebuilt in the world frame, the turned particles would
    find no lattice neighbour and show all 384 faces)."""
    def new_sim():
        return _sim([_box([0.1, 0.1, 0.1], [0.15, 0.15, 0.15])], [0.3, 0.3, 0.3],
                    gravity=(0.0, 0.0, 0.0))

    def exposed_faces(sim):
        body = sim.particles.model.body.to_numpy()
        mask = sim.rigid.ice_exposed.to_numpy()[body >= 0]
        return int(sum(bin(int(m)).count("1") for m in mask))

    sim = new_sim()
    p = sim.particles.to_numpy()
    ice = p["kind"] == KIND_ICE
    v = p["v"].copy()
    v[ice] = np.cross([0.3, 0.5, 1.0], p["x"][ice] - p["x"][ice].mean(0))
    sim.particles.state.v.from_numpy(v.astype(np.float32))
    for _ in range(50):
        sim.step(1e-2)   # about 0.6 rad
    assert exposed_faces(sim) == 96
    resumed = new_sim()
    resumed.load_state_dict(sim.state_dict())
    resumed.step(1e-4)
    assert exposed_faces(resumed) == 96
