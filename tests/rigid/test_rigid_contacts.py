"""Contacts of rigid ice see the whole body (docs/model.md, "Rigid ice"), against numbers."""
import numpy as np
import pytest

from icemelt.scene import scene_from_dict
from icemelt.sim.solver import Simulation
from icemelt.core.state import KIND_ICE

G = 9.81
S = 0.025


def _sim(objects, hi, gravity=(0.0, 0.0, -G), rigid=None, **extra):
    sc = {"domain": {"lo": [0, 0, 0], "hi": list(hi)}, "spacing": S, "gravity": list(gravity),
          "objects": objects, "heat": {"enabled": False},
          "rigid": {"enabled": True, **(rigid or {})}, **extra}
    return Simulation(scene_from_dict(sc))


def _box(size, pos, kind="ice", **kw):
    return {"kind": kind, "primitive": {"type": "box", "size": list(size)}, "position": list(pos), **kw}



def _positions(sim):
    d = sim.diagnostics()
    return dict(zip(d["body_ids"], (np.array(c) for c in d["body_positions"])))


def _tilted(tan_angle):
    th = np.arctan(tan_angle)
    return th, (G * np.sin(th), 0.0, -G * np.cos(th))


def _drop_cube(e, h=2 * S, n=4, dt=1e-4, t_end=0.25):
    """A cube of n x n x n particles dropped from h above its resting height onto the
    floor, stepped at dt: (times, centre heights, vertical velocities, resting height).

    The resting height comes from the geometry: a bottom particle touches the floor's
    face when its centre is d/2 above it (d = the spacing), and under the body's weight
    M g the n x n bottom contacts (tent weights summing to 1 each) compress by
    M g / (k n^2), with k the default contact stiffness."""
    from icemelt.rigid.contact import default_stiffness

    edge = n * S
    sim = _sim([_box([edge] * 3, [0.15, 0.15, edge / 2 + h])], [0.3, 0.3, 0.3],
               rigid={"restitution": e}, time={"max_dt": dt})
    m_p = float(sim.particles.to_numpy()["m"][0])
    k = default_stiffness(m_p, G, S)
    z_rest = edge / 2 - n ** 3 * m_p * G / (k * n ** 2)
    t, z, v = [], [], []
    while sim.time < t_end - 1e-9:
        sim.step(dt)
        m, com, lin, *_ = sim.rigid.bodies()
        t.append(sim.time)
        z.append(float(com[0][2]))
        v.append(float(lin[0][2] / m[0]))
    return np.array(t), np.array(z), np.array(v), z_rest


def _contact(v, dt):
    """(first, last) step of the first contact: the steps whose acceleration is not
    free fall's -g (within 5 %)."""
    away = np.abs(np.diff(v) / dt + G) > 0.05 * G
    first = int(np.argmax(away))
    last = first
    while last + 1 < len(away) and away[last + 1]:
        last += 1
    return first, last + 1


@pytest.mark.parametrize("e", [0.3, 0.5, 0.8])
def test_cube_leaves_the_floor_at_e_times_its_impact_speed(e):
    """The ratio of the speeds as the first contact begins and ends is the scene's
    restitution within 0.05 (measured 0.299, 0.501, 0.800). (Its apex is not e^2 h
    above the resting height: the no-adhesion contact lets go while the springs are
    still compressed, below that height; measured 0.81 e^2 h for e = 0.3.) With one
    particle's mass in the dashpot the body had a fraction of the damping it should (e
    near 1 for any setting); with the unclipped formula for zeta, e came out high at
    low settings."""
    dt = 1e-4
    t, z, v, z_rest = _drop_cube(e, dt=dt)
    first, last = _contact(v, dt)
    v_in, v_out = v[first], v[last]
    assert v_in < -0.9 * np.sqrt(2 * G * 2 * S)  # it fell freely from h
    assert abs(-v_out / v_in - e) < 0.05, (v_in, v_out)
    assert z[last:].max() > z_rest + 0.5 * e ** 2 * 2 * S  # it left the floor


def test_cube_with_low_restitution_stays_on_the_floor():
    """e = 0.1: after the impact the cube rises less than 0.05 h above its resting
    height and comes to rest there, within 0.05 spacing of the height the geometry and
    the contact stiffness give."""
    t, z, v, z_rest = _drop_cube(0.1, dt=2e-4, t_end=0.35)
    first, last = _contact(v, 2e-4)
    assert (z[last:].max() - z_rest) / (2 * S) < 0.05, (z[last:].max(), z_rest)
    assert abs(z[-1] - z_rest) < 0.05 * S and abs(v[-1]) < 0.01, (z[-1], z_rest, v[-1])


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
    sim.run_until(0.1)
    x0 = _bottom_x(sim)
    sim.run_until(1.1)
    assert abs(_bottom_x(sim) - x0) < 0.05 * S, (_bottom_x(sim) - x0) / S


def _stack(tan_angle, duration):
    """Two 4 x 4 x 4 cubes stacked on the floor under gravity tilted by tan_angle: the
    top cube's x offset from the lower one over ``duration`` after 0.1 s, the lower
    cube's x displacement, and the Coulomb distance of the top one on ice."""
    th, g = _tilted(tan_angle)
    sim = _sim([_box([0.1, 0.1, 0.1], [0.2, 0.125, 0.05]), _box([0.1, 0.1, 0.1], [0.2, 0.125, 0.15])],
               [0.6, 0.25, 0.3], gravity=g)
    sim.run_until(0.1)
    p0 = _positions(sim)
    sim.run_until(0.1 + duration)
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
    on it over 0.1 s is its weight within 1e-4 (measured +6.3e-6: the air's pair pressure
    is its deviation from the hydrostatic reference, so ice feels no hydrostatic lift or
    load from still air, docs/validation.md). With the heavy air's pressure on the ice
    that pressure alone was about 20% of the weight."""
    sc_objects = [_box([0.1, 0.1, 0.1], [0.15, 0.15, 0.15]),
                  _box([0.15, 0.15, 0.1], [0.15, 0.15, 0.05], kind="solid")]
    sim = _sim(sc_objects, [0.3, 0.3, 0.35], air={"enabled": True, "temperature": 0.0})
    sim.run_until(0.3)
    forces = []
    while sim.time < 0.4:
        sim.step()
        forces.append(sim.rigid.contact_forces()[0])
    # the weight from the geometry: 4 x 4 x 4 particles of rho s^3 each (the scene's
    # ice density), not from the body mass the rigid stage sums
    m = 64 * float(sim.loaded.scene.materials.ice.density) * S ** 3
    assert int((sim.particles.to_numpy()["kind"] == KIND_ICE).sum()) == 64
    ratio = float(np.mean(forces, axis=0)[2] / (m * G))
    assert abs(ratio - 1.0) < 1e-4, ratio


def test_turned_body_keeps_its_lattice_across_a_checkpoint():
    """Zero gravity, a 4 x 4 x 4 cube turned by spinning: its particles' faces in the
    body frame are the cube's 96 outer faces, and after a checkpoint round trip too
    (body orientations are saved; rebuilt in the world frame, the turned particles would
    find no lattice neighbour and show all 384 faces)."""
    def new_sim():
        return _sim([_box([0.1, 0.1, 0.1], [0.15, 0.15, 0.15])], [0.3, 0.3, 0.3],
                    gravity=(0.0, 0.0, 0.0))

    def exposed_faces(sim):
        body = sim.particles.attrs.body.to_numpy()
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
