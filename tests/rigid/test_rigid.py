"""Rigid ice (Tanaka, Sakai & Koshizuka 2007 style bodies) against numbers."""
import numpy as np
import pytest

from icemelt.scene import scene_from_dict
from icemelt.sim.solver import Simulation
from icemelt.core.state import KIND_ICE, KIND_WATER

G = 9.81
S = 0.025


def _sim(objects, hi, gravity=(0.0, 0.0, -G), heat=False, rigid=None, **extra):
    sc = {"domain": {"lo": [0, 0, 0], "hi": list(hi)}, "spacing": S, "gravity": list(gravity),
          "objects": objects, "heat": {"enabled": heat},
          "rigid": {"enabled": True, **(rigid or {})}, **extra}
    return Simulation(scene_from_dict(sc))


def _box(size, pos, kind="ice", **kw):
    return {"kind": kind, "primitive": {"type": "box", "size": list(size)}, "position": list(pos), **kw}


def _run(sim, duration):
    t = 0.0
    while t < duration - 1e-9:
        dt = min(sim.dt, duration - t)
        sim.step(dt)
        t += dt


def _ice(sim):
    p = sim.particles.to_numpy()
    return p, p["kind"] == KIND_ICE


def _melt(sim, mask, steps):
    """Give the particles in ``mask`` just over their latent heat, then take ``steps``
    steps of 1e-4 s (they turn to water in the first)."""
    h = sim.particles.state.enthalpy.to_numpy()
    h[mask] = 1.01 * 334e3
    sim.particles.state.enthalpy.from_numpy(h.astype(np.float32))
    for _ in range(steps):
        sim.step(1e-4)


def _momenta(sim, mask):
    """Linear and angular (about the origin) momentum of the particles in ``mask``."""
    p = sim.particles.to_numpy()
    m = p["m"][mask, None].astype(np.float64)
    x, v = p["x"][mask].astype(np.float64), p["v"][mask].astype(np.float64)
    return (m * v).sum(0), (m * np.cross(x, v)).sum(0)


def test_free_fall():
    """A body with no contact falls g t^2 / 2 in 0.5 s, to 1%."""
    sim = _sim([_box([0.1, 0.1, 0.1], [0.1, 0.1, 1.45])], [0.2, 0.2, 1.6])
    sim.step(0.0)  # builds the bodies
    d = sim.diagnostics()
    assert d["bodies"] == 1
    z0 = d["body_positions"][0][2]
    _run(sim, 0.5)
    drop = z0 - sim.diagnostics()["body_positions"][0][2]
    assert abs(drop / (0.5 * G * 0.25) - 1.0) < 0.01


def _euler_reference(I0, L, t_end):
    """World angular velocity at t_end of a torque-free body with body-frame inertia I0
    and angular momentum L (world, constant), starting at the identity: Euler's
    equations as dR/dt = [w]x R, w = R I0^-1 R^T L, to rtol 1e-10 (scipy DOP853)."""
    from scipy.integrate import solve_ivp

    I0_inv = np.linalg.inv(I0)

    def rhs(_, y):
        R = y.reshape(3, 3)
        w = R @ I0_inv @ R.T @ L
        W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        return (W @ R).ravel()

    sol = solve_ivp(rhs, (0.0, t_end), np.eye(3).ravel(), method="DOP853", rtol=1e-10, atol=1e-12)
    R = sol.y[:, -1].reshape(3, 3)
    return R @ I0_inv @ R.T @ L


def test_torque_free_spin_follows_euler_equations():
    """Zero gravity, an asymmetric box (3 different principal moments) spinning about a
    skew axis: after 0.3 s (3000 steps of 1e-4 s) its angular velocity matches a
    high-accuracy integration of Euler's equations for the same inertia and angular
    momentum, within 0.1% of |w| (measured 0.010%), while w itself has moved by 25% of
    |w| from where it started (a body turning at constant w would fail)."""
    sim = _sim([_box([0.15, 0.1, 0.05], [0.2, 0.2, 0.2])], [0.4, 0.4, 0.4], gravity=(0, 0, 0))
    p, ice = _ice(sim)
    r = p["x"][ice].astype(np.float64) - p["x"][ice].astype(np.float64).mean(0)
    w0 = np.array([1.0, 2.0, 6.0])
    v = p["v"].copy()
    v[ice] = np.cross(w0, r)
    sim.particles.state.v.from_numpy(v.astype(np.float32))
    # Inertia from the geometry, not from the simulation's particles: a 6 x 4 x 2
    # lattice of point masses rho s^3 (the body's model, bodies.py, adds 1e-3 s^2
    # isotropic per particle); along an axis of n points, sum x^2 = s^2 n (n^2 - 1) / 12.
    n = np.array([6, 4, 2])
    assert int(ice.sum()) == n.prod()
    M = n.prod() * float(sim.loaded.scene.materials.ice.density) * S ** 3
    second = M * S ** 2 * (n ** 2 - 1) / 12.0          # sum m x_a^2 per axis a
    I_points = np.diag([second[1] + second[2], second[0] + second[2], second[0] + second[1]])
    I0 = I_points + 1e-3 * S * S * M * np.eye(3)
    L = I_points @ w0   # the particles' own momentum: the isotropic term has none
    for _ in range(3000):
        sim.step(1e-4)
    w_sim = sim.rigid.w.to_numpy()[sim.rigid.ids()[0]].astype(np.float64)
    w_ref = _euler_reference(I0, L, 0.3)
    w_start = np.linalg.inv(I0) @ L
    assert np.linalg.norm(w_ref - w_start) > 0.2 * np.linalg.norm(w_ref)
    assert np.linalg.norm(w_sim - w_ref) < 1e-3 * np.linalg.norm(w_ref), (w_sim, w_ref)
    assert sim.diagnostics()["bodies"] == 1


def test_cube_comes_to_rest_on_floor():
    """Dropped 2.5 cm onto the floor: after settling it moves less than 0.1 spacing in 2 s
    and rests on the floor (bottom layer one spacing above the wall layer)."""
    sim = _sim([_box([0.1, 0.1, 0.1], [0.15, 0.15, 0.075])], [0.3, 0.3, 0.25])
    _run(sim, 0.5)
    p, ice = _ice(sim)
    x0 = p["x"][ice]
    _run(sim, 2.0)
    p, ice2 = _ice(sim)
    assert np.abs(p["x"][ice2] - x0).max() < 0.1 * S
    # the lowest ice particles sit half a spacing above the floor, give or take the
    # contact overlap of a few percent of a spacing
    assert abs(p["x"][ice2, 2].min() - 0.5 * S) < 0.1 * S


def test_soft_contact_rests_at_its_compression():
    """Springs soft enough that a 4-particle column compresses its floor contact by 0.35
    spacing: the cube rests at that depth (bottom centres at 0.5 - 0.35 spacing) instead
    of being drawn into the floor by the wall's outer layer, whose only exposed face
    looks down and which such a deep particle reaches (the bound g > -d/2 of a face)."""
    m_p = 916.7 * S ** 3
    k = 4 * m_p * G / (0.35 * S)
    sim = _sim([_box([0.1, 0.1, 0.1], [0.15, 0.15, 0.06])], [0.3, 0.3, 0.25],
               rigid={"stiffness": k, "restitution": 0.5})
    _run(sim, 1.0)
    p, ice = _ice(sim)
    z_bottom = p["x"][ice, 2].min()
    assert abs(z_bottom - (0.5 - 0.35) * S) < 0.03 * S, z_bottom / S
    _run(sim, 0.5)
    p, ice = _ice(sim)
    assert abs(p["x"][ice, 2].min() - z_bottom) < 0.02 * S


def _plank_end_drop(supports):
    plank = _box([0.3, 0.1, 0.05], [0.175, 0.1, 0.125])
    sim = _sim([plank] + supports, [0.4, 0.2, 0.3])
    sim.step(0.0)  # builds the body
    z0 = sim.diagnostics()["body_positions"][0][2]
    _run(sim, 0.6)
    return z0 - sim.diagnostics()["body_positions"][0][2]


def test_plank_on_one_support_tips_over():
    """A plank resting on one support under its near end tips: its centre of mass drops
    towards the floor (> 3 cm in 0.6 s)."""
    support = _box([0.05, 0.1, 0.1], [0.05, 0.1, 0.05], kind="solid")
    assert _plank_end_drop([support]) > 0.03


def test_plank_on_two_supports_stays():
    """The same plank on supports under both ends stays (centre moves < 0.1 spacing)."""
    a = _box([0.05, 0.1, 0.1], [0.05, 0.1, 0.05], kind="solid")
    b = _box([0.05, 0.1, 0.1], [0.3, 0.1, 0.05], kind="solid")
    assert abs(_plank_end_drop([a, b])) < 0.1 * S


def _slide(tan_angle, mu):
    # the incline as tilted gravity over a flat floor: the floor stays on the lattice
    # (a rotated box would be a voxel staircase)
    th = np.arctan(tan_angle)
    g = (G * np.sin(th), 0.0, -G * np.cos(th))
    sim = _sim([_box([0.1, 0.1, 0.1], [0.1, 0.15, 0.05])], [0.6, 0.3, 0.2], gravity=g,
               rigid={"friction_solid": mu})
    _run(sim, 0.1)  # contact settles
    x0 = np.array(sim.diagnostics()["body_positions"][0])
    _run(sim, 0.4)
    x1 = np.array(sim.diagnostics()["body_positions"][0])
    return x1[0] - x0[0], th, sim


def test_incline_slides_when_tan_exceeds_mu():
    """tan(angle) = 0.45 > mu = 0.3: slides on the flat face of the floor; the distance
    in 0.4 s matches a = g (sin - mu cos) from the velocity it had, within 5%
    (measured +0.1%)."""
    dx, th, sim = _slide(0.45, 0.3)
    a = G * (np.sin(th) - 0.3 * np.cos(th))
    # the body started sliding at t = 0: over [0.1, 0.5] s it covers a (0.5^2 - 0.1^2) / 2
    expect = 0.5 * a * (0.5 ** 2 - 0.1 ** 2)
    assert abs(dx / expect - 1.0) < 0.05


def test_incline_stays_when_tan_below_mu():
    """tan(angle) = 0.15 < mu = 0.3: creeps less than 0.1 spacing in 0.4 s."""
    dx, _, _ = _slide(0.15, 0.3)
    assert abs(dx) < 0.1 * S


def test_melted_neck_splits_dumbbell_conserving_momentum():
    """Two cubes joined by a neck, moving and spinning in zero gravity; the neck is given
    its latent heat, melts, and the body splits into two. Total linear and angular
    momentum (bodies plus the melted particles) are the same as before, to 1e-4 of each
    (angular measured 2e-5)."""
    objects = [_box([0.1, 0.1, 0.1], [0.1, 0.2, 0.2]), _box([0.1, 0.1, 0.1], [0.3, 0.2, 0.2]),
               _box([0.1, 0.05, 0.05], [0.2, 0.2, 0.2])]
    sim = _sim([{**o, "name": "dumbbell"} for o in objects], [0.4, 0.4, 0.4],
               gravity=(0, 0, 0), heat=True, rigid={"split_every": 5})
    # one object: relabel the three boxes as one body (object 0)
    p = sim.particles.to_numpy()
    ice = p["kind"] == KIND_ICE
    sim.particles.attrs.body.from_numpy(np.where(ice, 0, -1).astype(np.int32))
    c = p["x"][ice].mean(0)
    v = p["v"].copy()
    v[ice] = np.array([0.1, 0.05, 0.0]) + np.cross([0.0, 0.0, 1.0], p["x"][ice] - c)
    sim.particles.state.v.from_numpy(v.astype(np.float32))
    sim.step(1e-4)
    assert sim.diagnostics()["bodies"] == 1
    P0, L0 = _momenta(sim, sim.particles.to_numpy()["kind"] >= 0)
    p = sim.particles.to_numpy()
    c_now = p["x"][p["kind"] == KIND_ICE].mean(0)
    neck = (p["kind"] == KIND_ICE) & (np.abs(p["x"][:, 0] - c_now[0]) < 0.04)
    _melt(sim, neck, 20)
    d = sim.diagnostics()
    assert d["bodies"] == 2
    p = sim.particles.to_numpy()
    assert (p["kind"] == KIND_WATER).sum() == neck.sum()
    m, com, lin, ang = sim.rigid.bodies()
    water = p["kind"] == KIND_WATER
    Pw, Lw = _momenta(sim, water)
    P1 = lin.sum(0) + Pw
    assert np.linalg.norm(P1 - P0) < 1e-4 * np.linalg.norm(P0) + 1e-7
    # angular momentum about the origin: each body's spin about its centre plus the
    # orbital part of its centre, plus the melted particles'
    L1 = (ang + np.cross(com, lin)).sum(0) + Lw
    assert np.linalg.norm(L1 - L0) < 1e-4 * np.linalg.norm(L0), np.linalg.norm(L1 - L0) / np.linalg.norm(L0)


def test_split_keeps_body_index_on_largest_piece():
    """A bar cut near one end: the larger piece keeps body index 0, the smaller one gets
    1; after a checkpoint round trip (state_dict into a new simulation) cutting the
    larger piece again makes body 2, and 0 stays on the largest piece."""
    bar = _box([0.3, 0.05, 0.05], [0.2, 0.1, 0.1])

    def new_sim():
        return _sim([bar], [0.4, 0.2, 0.2], gravity=(0, 0, 0), heat=True,
                    rigid={"split_every": 1})

    sim = new_sim()
    sim.step(1e-4)
    assert sim.diagnostics()["body_ids"] == [0]

    def cut(sim, x_lo, x_hi):
        p = sim.particles.to_numpy()
        _melt(sim, (p["kind"] == KIND_ICE) & (p["x"][:, 0] > x_lo) & (p["x"][:, 0] < x_hi), 3)
        d = sim.diagnostics()
        return dict(zip(d["body_ids"], (c[0] for c in d["body_positions"])))

    # the bar is 12 columns at x = 0.0625 + 0.025 k; melting the 3rd leaves 2 + 9
    x_of = cut(sim, 0.1, 0.125)
    assert sorted(x_of) == [0, 1]
    assert x_of[0] > 0.2 > x_of[1]    # the long piece (right) kept 0
    resumed = new_sim()
    resumed.load_state_dict(sim.state_dict())
    # melting the 10th (x 0.2875) cuts the long piece into 6 + 2 columns
    x_of = cut(resumed, 0.275, 0.3)
    assert sorted(x_of) == [0, 1, 2]
    assert x_of[0] < 0.25 < x_of[2]   # the 6 columns kept 0, the 2 at the end are new


def test_body_shot_through_wall_stops_the_run():
    """A cube thrown at a wall at 60 m/s overruns the contact springs (which store at
    most k d^2 / 2 a particle, enough for about 16 m/s here) and leaves the domain: the
    run stops with a blow-up naming the rigid stage instead of losing the body."""
    from icemelt.sim.solver import SimulationBlowUp

    sim = _sim([_box([0.1, 0.1, 0.1], [0.15, 0.15, 0.15])], [0.3, 0.3, 0.3], gravity=(0, 0, 0))
    p = sim.particles.to_numpy()
    v = p["v"].copy()
    v[p["kind"] == KIND_ICE] = [60.0, 0.0, 0.0]
    sim.particles.state.v.from_numpy(v.astype(np.float32))
    with pytest.raises(SimulationBlowUp) as e:
        _run(sim, 0.05)
    assert e.value.stage == "rigid" and "left the domain" in str(e.value)


def test_pieces_across_scan_blocks_get_ids_in_root_order():
    """One ice object made of four separate blocks, in a scene of more particles than a
    block of the id prefix sum (SCAN_BLOCK): the largest piece keeps index 0 and the
    others take 1, 2, 3 in the order of their lowest particle index; ids are unique.
    A wrong carry between blocks of the scan repeats or skips an index."""
    import trimesh

    from icemelt.rigid.pieces import SCAN_BLOCK

    sizes = [(0.10, 0.10, 0.10), (0.05, 0.05, 0.05), (0.075, 0.075, 0.05), (0.05, 0.05, 0.075)]
    centres = [(0.3, 0.3, 0.55), (0.1, 0.1, 0.1), (0.5, 0.1, 0.3), (0.1, 0.5, 0.8)]
    parts = [trimesh.creation.box(extents=s).apply_translation(c) for s, c in zip(sizes, centres)]
    sc = {"domain": {"lo": [0, 0, 0], "hi": [0.6, 0.6, 0.9]}, "spacing": S,
          "gravity": [0, 0, 0], "heat": {"enabled": False}, "rigid": {"enabled": True},
          "objects": [{"kind": "ice", "mesh": "blocks.obj"}]}
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        trimesh.util.concatenate(parts).export(Path(tmp) / "blocks.obj")
        sim = Simulation(scene_from_dict(sc, base_dir=Path(tmp)))
    assert sim.n > 4 * SCAN_BLOCK
    sim.step(1e-4)
    p = sim.particles.to_numpy()
    body = sim.particles.attrs.body.to_numpy()
    ice = p["kind"] == KIND_ICE
    ids = sorted(sim.diagnostics()["body_ids"])
    assert ids == [0, 1, 2, 3]
    sizes_by_id = {b: int((body[ice] == b).sum()) for b in ids}
    assert sizes_by_id[0] == max(sizes_by_id.values())          # largest keeps 0
    first = {b: int(np.flatnonzero(ice & (body == b))[0]) for b in ids[1:]}
    assert sorted(first, key=first.get) == [1, 2, 3]            # new ids in root order
    assert len(set(first.values())) == 3


def _freeze(sim, mask):
    """Take the latent heat out of the water in ``mask`` (h just below 0: it has given
    it all up), so it freezes at the next step's phase change."""
    h = sim.particles.state.enthalpy.to_numpy()
    h[mask] = -100.0
    sim.particles.state.enthalpy.from_numpy(h.astype(np.float32))


def test_refrozen_drop_becomes_a_body_and_falls_with_g():
    """A 3 x 3 x 3 water drop at rest in mid-air, its latent heat taken out: it freezes on
    the next step, becomes a rigid body of its own and falls with g (a fit of its
    height over 0.2 s gives g within 1%, measured 1e-5). Before, refrozen water was
    static ice hanging in the air."""
    sc = {"domain": {"lo": [0, 0, 0], "hi": [0.2, 0.2, 0.6]}, "spacing": S,
          "gravity": [0.0, 0.0, -G], "heat": {"enabled": True, "refreezing": True},
          "rigid": {"enabled": True}, "objects": [],
          "water_blocks": [{"lo": [0.0625, 0.0625, 0.45], "hi": [0.1375, 0.1375, 0.525],
                            "temperature": 1.0}]}
    sim = Simulation(scene_from_dict(sc))
    p = sim.particles.to_numpy()
    _freeze(sim, p["kind"] == KIND_WATER)
    sim.step(1e-4)
    d = sim.diagnostics()
    assert d["bodies"] == 1 and d["counts"]["ice"] == 27 and d["counts"]["water"] == 0
    t, z = [], []
    while sim.time < 0.2:
        sim.step()
        t.append(sim.time)
        z.append(sim.diagnostics()["body_positions"][0][2])
    a = -2.0 * np.polyfit(t, z, 2)[0]
    assert abs(a / G - 1.0) < 0.01, a


def test_refrozen_water_joins_the_body_it_touches():
    """Zero gravity: an ice cube moving at 0.2 m/s with a layer of water on one face at
    rest. The water freezes and joins the cube's body (one body, every ice particle in
    it), and the body carries the momentum of both: m_ice v0 / (m_ice + m_water) (a
    perfectly inelastic merge), to 1%."""
    sc = {"domain": {"lo": [0, 0, 0], "hi": [0.4, 0.3, 0.3]}, "spacing": S,
          "gravity": [0.0, 0.0, 0.0], "heat": {"enabled": True, "refreezing": True},
          "rigid": {"enabled": True},
          "objects": [_box([0.1, 0.1, 0.1], [0.15, 0.15, 0.15], temperature=-1.0)],
          "water_blocks": [{"lo": [0.2, 0.1, 0.1], "hi": [0.225, 0.2, 0.2], "temperature": 1.0}]}
    sim = Simulation(scene_from_dict(sc))
    p = sim.particles.to_numpy()
    ice, water = p["kind"] == KIND_ICE, p["kind"] == KIND_WATER
    v = p["v"].copy()
    v[ice] = [0.2, 0.0, 0.0]
    sim.particles.state.v.from_numpy(v.astype(np.float32))
    m_ice, m_water = float(p["m"][ice].sum()), float(p["m"][water].sum())
    _freeze(sim, water)
    sim.step(1e-4)
    d = sim.diagnostics()
    assert d["bodies"] == 1 and d["counts"]["water"] == 0
    body = sim.particles.attrs.body.to_numpy()
    assert (body[sim.particles.attrs.kind.to_numpy() == KIND_ICE] == 0).all()
    m, _, lin, _ = sim.rigid.bodies()
    assert abs(m[0] / (m_ice + m_water) - 1.0) < 1e-5
    assert abs(lin[0][0] / (m_ice * 0.2) - 1.0) < 0.01, lin[0][0] / (m_ice * 0.2)
