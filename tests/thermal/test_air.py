"""Air that moves and carries heat: buoyancy (eq. 5, 6), convection near ice and heaters,
forced convection past an ice sphere (docs/validation.md, "Air that moves and carries heat")."""
import math

import numpy as np
import pytest

from icemelt.scene import scene_from_dict
from icemelt.sim.solver import Simulation
from icemelt.core.state import KIND_AIR, KIND_ICE

G = 9.81
THETA = 1.0 / 273.15



# -- buoyancy, eq. (5) and (6) ----------------------------------------------------------

def _parcel(sigma=0.0, gravity=(0.0, 0.0, -G), T_p=60.0, T_a=20.0):
    """A warm sphere of air (radius 3 spacings) in the middle of cooler air at rest."""
    s, W, H = 0.025, 0.3, 0.4
    loaded = scene_from_dict({
        "domain": {"lo": [0, 0, 0], "hi": [W, W, H]}, "spacing": s, "gravity": list(gravity),
        "air": {"enabled": True, "temperature": T_a, "buoyancy_sigma": sigma},
        "objects": [{"name": "parcel", "kind": "air", "temperature": T_p,
                     "primitive": {"type": "sphere", "radius": 3 * s}, "position": [W / 2, W / 2, H / 2]}]})
    sim = Simulation(loaded)
    return sim


def _parcel_run(sim, n_steps):
    """Mean vertical velocity of the parcel after each of n_steps steps: (t, w) arrays,
    and the parcel's and the ambient's mean masses (kg)."""
    p = sim.particles.to_numpy()
    parcel, ambient = p["obj"] == 0, (p["kind"] == KIND_AIR) & (p["obj"] != 0)
    m_p, m_a = float(p["m"][parcel].mean()), float(p["m"][ambient].mean())
    t, w = [], []
    for _ in range(n_steps):
        sim.step()
        p = sim.particles.to_numpy()
        t.append(sim.time)
        w.append(float(p["v"][p["obj"] == 0, 2].mean()))
    return np.array(t), np.array(w), m_p, m_a


def _archimedes(m_p, m_a, sigma=0.0, T_p=60.0, T_a=20.0, t_max=200.0):
    """Acceleration (m/s^2) of a parcel in ambient air whose pressure is hydrostatic and
    not yet disturbed by the parcel: a = (rho_a / rho_p)(g - b_a) - g + b_p, b = eq. (6)'s
    sigma / (T_max - T). rho_a / rho_p = m_a / m_p: eq. (5)'s rest densities (the same
    lattice volume; the air starts in balance at its rest density, docs/model.md)."""
    b_a, b_p = (sigma / (t_max - T_a), sigma / (t_max - T_p)) if sigma > 0 else (0.0, 0.0)
    return (m_a / m_p) * (G - b_a) - G + b_p


def test_warm_parcel_starts_rising_with_eq5_acceleration():
    """Air at 60 degC in air at 20 degC. Over its first steps (t < R / c0: the pressure
    of the ambient has not yet felt the parcel) it accelerates with g (rho_a / rho_p - 1)
    = g theta dT / (1 + theta T_a) = 1.3386 m/s^2 (eq. 5). The Archimedes acceleration of
    the particles' masses equals eq. (5)'s to 1e-5 (measured 1.0e-6, float32 masses), the
    first step's to 5e-4 (measured -4.3e-5), the mean over the first two to 3 % (measured
    -1.45 %: the pressure starts to answer within the second step). Later (t ~ 1-3 R / c0) the pressure has
    adjusted and the surrounding air must move with it (added mass): the acceleration
    falls to about a sphere's g (rho_a - rho_p) / (rho_p + rho_a / 2) (measured 0.84 of
    it; the box walls add to the added mass)."""
    sim = _parcel()
    t, w, m_p, m_a = _parcel_run(sim, 25)
    a0 = _archimedes(m_p, m_a)
    eq5 = G * THETA * 40.0 / (1.0 + THETA * 20.0)
    assert abs(a0 / eq5 - 1.0) < 1e-5, (a0, eq5)
    assert abs(w[0] / t[0] / a0 - 1.0) < 5e-4, (w[0] / t[0], a0)
    a_first = w[1] / t[1]
    assert abs(a_first / a0 - 1.0) < 0.03, (a_first, a0)
    # added mass: between R / c0 and 3 R / c0 the acceleration is below the first one
    # and near a sphere's (measured 0.717 m/s^2 against 0.854)
    R_c0 = 3 * sim.params.spacing / sim.params.sound_speed
    late = (t > R_c0) & (t < 3 * R_c0)
    a_late = np.polyfit(t[late], w[late], 1)[0]
    a_am = G * (m_a - m_p) / (m_p + 0.5 * m_a)
    assert a_late < 0.9 * a_first, (a_late, a_first)
    assert 0.7 * a_am < a_late < 1.05 * a_am, (a_late, a_am)


def test_eq6_lift_adds_sigma_over_tmax_minus_t():
    """With eq. (6) (sigma = 1000 m/s^2 degC, T_max = 200 degC) every air particle gets
    sigma / (T_max - T) upward; the ambient's is held by its pressure, so the parcel
    gains (rho_a / rho_p)(g - b_a) - g + b_p - g (rho_a / rho_p - 1): +0.88 m/s^2 over
    eq. (5)'s 1.28 here. The first-step gain within 2e-5 of that (measured 1.5e-6); the
    ambient at rest, its mean acceleration under 0.02 m/s^2 (measured 0.0017), the floor
    and ceiling layers under 1e-4 m/s^2 (measured 1e-5; the boundary pressure takes eq. 6
    as part of the air's body force: with gravity alone the layers next to floor and
    ceiling rose at 2-3 m/s^2)."""
    sigma = 1000.0
    lifted, plain = _parcel(sigma=sigma), _parcel()
    t1, w1, m_p1, m_a1 = _parcel_run(lifted, 2)
    p = lifted.particles.to_numpy()
    ambient = (p["kind"] == KIND_AIR) & (p["obj"] != 0)
    a_ambient = p["v"][ambient, 2] / t1[-1]
    t0, w0, m_p0, m_a0 = _parcel_run(plain, 2)
    gain = w1[0] / t1[0] - w0[0] / t0[0]
    expected = _archimedes(m_p1, m_a1, sigma) - _archimedes(m_p0, m_a0)
    assert expected > 0.5
    assert abs(gain / expected - 1.0) < 2e-5, (gain, expected)
    z = p["x"][ambient, 2]
    edge = (z < lifted.params.spacing) | (z > 0.4 - lifted.params.spacing)
    assert abs(a_ambient[edge].mean()) < 1e-4, a_ambient[edge].mean()
    assert abs(a_ambient.mean()) < 0.02, a_ambient.mean()


def test_zero_gravity_with_eq6_stays_finite_and_still():
    """No gravity, eq. (6) on: 'up' is the zero vector (SPHParams.up), not a NaN from
    normalising it, and eq. (6) acts nowhere; air at rest stays at rest."""
    sim = _parcel(sigma=100.0, gravity=(0.0, 0.0, 0.0))
    assert sim.params.up == (0.0, 0.0, 0.0)
    for _ in range(20):
        sim.step()
    p = sim.particles.to_numpy()
    for key in ("x", "v", "T", "rho", "p"):
        assert np.isfinite(p[key]).all(), key
    assert np.abs(p["v"]).max() < 1e-3, np.abs(p["v"]).max()


# -- natural convection --------------------------------------------------------------
#
# The air's pair pressure is its deviation from the reference air's hydrostatic
# pressure (icemelt/sph/wcsph.py): with the absolute pressure in the pair term the
# lattice resisted shear with a stiffness ~ rho g z, 10-300 times the buoyant stresses
# of a few kelvin, and a warm parcel stalled at 0.05 m/s; a cold block made no downdraft
# (+0.8 % of sqrt(g beta dT H)) and a heater's plume rose 6 mm.

def _ice_block(s=0.025):
    """An ice cube (0 degC, H = 0.1 m) held in mid-air in air at 30 degC, at rest."""
    W, H = 0.25, 0.3
    sim = Simulation(scene_from_dict({
        "domain": {"lo": [0, 0, 0], "hi": [W, W, H]}, "spacing": s,
        "air": {"enabled": True, "temperature": 30.0},
        "objects": [{"kind": "ice", "temperature": 0.0, "primitive": {"type": "box", "size": [0.1, 0.1, 0.1]},
                     "position": [W / 2, W / 2, 0.16]}]}))
    return sim


def _side_distance(p, s):
    """Horizontal distance (m) of every particle from the block's side faces (0 inside
    or above/below them), the block's bounds (m) and its height H (m)."""
    x = p["x"]
    xi = x[p["kind"] == KIND_ICE]
    lo, hi = xi.min(0) - s / 2, xi.max(0) + s / 2
    dx = np.maximum(np.maximum(lo[0] - x[:, 0], x[:, 0] - hi[0]), 0.0)
    dy = np.maximum(np.maximum(lo[1] - x[:, 1], x[:, 1] - hi[1]), 0.0)
    return np.hypot(dx, dy), lo, hi, hi[2] - lo[2]


def _downdraft(s, t_end=1.5, t_start=0.5):
    """Mean vertical velocity over [t_start, t_end] (every 0.05 s) of the air beside the
    block's side faces, at its heights: within one spacing of them and within two; the
    buoyant velocity sqrt(g beta dT H) (beta = 1 / T_air in K); all m/s."""
    sim = _ice_block(s)
    near, band = [], []
    while sim.time < t_end - 1e-9:
        sim.run_until(sim.time + 0.05)
        if sim.time > t_start - 1e-9:
            p = sim.particles.to_numpy()
            d, lo, hi, H = _side_distance(p, s)
            z = p["x"][:, 2]
            beside = (p["kind"] == KIND_AIR) & (z > lo[2]) & (z < hi[2]) & (d > 0)
            near.append(float(p["v"][beside & (d < s), 2].mean()))
            band.append(float(p["v"][beside & (d < 2 * s), 2].mean()))
    return float(np.mean(near)), float(np.mean(band)), math.sqrt(G * 30.0 / 303.15 * H)


@pytest.mark.slow
def test_downdraft_reaches_the_laminar_layer_speed_at_1p25_cm():
    """A 0 degC block (H = 0.1 m) in 30 degC air: the laminar boundary layer beside a
    cold face has a peak downward speed of about 0.1-0.2 sqrt(g beta dT H) (0.31 m/s
    here). At s = 1.25 cm the air within one spacing of the side faces (the layer's
    first particles, 6.8 K below the room) flows down at 0.136 of it over 0.5 - 1.5 s,
    and the two-spacing band at 0.082 of it (the still air's noise is about 0.01 in
    such a mean). 16 128 particles, about 25 s."""
    near, band, u = _downdraft(0.0125)
    assert -0.2 * u < near < -0.1 * u, (near / u, near, u)
    assert band < -0.05 * u, (band / u, band, u)


@pytest.mark.xfail(strict=True, reason="at s = 2.5 cm the layer is under-resolved: the air "
                   "within one spacing of the faces flows down at 0.065 of sqrt(g beta dT H) "
                   "(measured), not the laminar layer's 0.1-0.2 (the band of two spacings "
                   "at 0.025); 1.25 cm reaches it (0.136)")
def test_downdraft_reaches_the_laminar_layer_speed_at_2p5_cm():
    """The same at s = 2.5 cm: strict xfail at the physical value, the measured figure in
    its reason. The downward sign holds (checked before the physical bound)."""
    near, band, u = _downdraft(0.025)
    assert near < -0.03 * u and band < -0.015 * u, (near / u, band / u)   # it does flow down
    assert near < -0.1 * u, (near / u, near, u)


def test_heater_plume_rises():
    """An emitter holding a 10 x 10 x 5 cm box of air at 60 degC in air at 30 degC, in
    mid-air: after 0.8 s the air just above it is far warmer than the air just below it
    (by conduction alone they would be equal; measured +20.4 K against +0.04 K) and the
    heat it gave has its centroid well above the heater's centre (measured +33 mm, 1.3
    spacings, rising at 0.09 m/s above the heater)."""
    s, W, H = 0.025, 0.25, 0.4
    sim = Simulation(scene_from_dict({
        "domain": {"lo": [0, 0, 0], "hi": [W, W, H]}, "spacing": s,
        "air": {"enabled": True, "temperature": 30.0},
        "emitters": [{"region": {"type": "box", "lo": [0.075, 0.075, 0.15], "hi": [0.175, 0.175, 0.2]},
                      "temperature": 60.0, "relax_time": 0.05}]}))
    sim.run_until(0.8)
    p = sim.particles.to_numpy()
    air, x = p["kind"] == KIND_AIR, p["x"]
    col = air & (np.abs(x[:, 0] - 0.125) < 0.05) & (np.abs(x[:, 1] - 0.125) < 0.05)
    above = col & (x[:, 2] > 0.2) & (x[:, 2] < 0.275)
    below = col & (x[:, 2] > 0.075) & (x[:, 2] < 0.15)
    warm_above, warm_below = p["T"][above].mean() - 30.0, p["T"][below].mean() - 30.0
    assert warm_above > 10.0 * warm_below + 5.0, (warm_above, warm_below)
    excess = p["m"][air] * (p["T"][air] - 30.0)
    z_heat = float((excess * x[air, 2]).sum() / excess.sum()) - 0.175
    assert z_heat > 0.6 * s, z_heat


# -- forced convection ----------------------------------------------------------------

def _sphere_h(U, windows, frozen=False, s=0.025, D=0.1, T_air=30.0, speedup=2000.0):
    """h (W/(m^2 K)) of an ice sphere (0 degC, D = 4 spacings) launched at U through still
    air in zero gravity (rigid ice; in its frame a uniform stream), from its melt over
    each window (t0, t1) (s): h = melted mass L / S / (pi D_eq^2 dT (t1 - t0))."""
    W = 0.25
    t_end = max(t1 for _, t1 in windows)
    sim = Simulation(scene_from_dict({
        "domain": {"lo": [0, 0, 0], "hi": [2.5 * D + U * t_end + D, W, W]}, "spacing": s,
        "gravity": [0, 0, 0], "sph": {"frozen": frozen},
        "air": {"enabled": True, "temperature": T_air},
        "heat": {"melt_speedup": speedup}, "rigid": {"enabled": not frozen},
        "objects": [{"kind": "ice", "temperature": 0.0, "primitive": {"type": "sphere", "radius": D / 2},
                     "position": [D, W / 2, W / 2], "velocity": [U, 0.0, 0.0]}]}))
    m0 = sim.initial_ice_mass
    ice, x_ice = {}, {}
    for t in sorted({t for w in windows for t in w}):
        sim.run_until(t)
        ice[t] = m0 * (1.0 - sim.diagnostics()["melted_fraction"])
        p = sim.particles.to_numpy()
        x_ice[t] = p["x"][p["kind"] == KIND_ICE, 0].mean()
    out = []
    for t0, t1 in windows:
        d_eq = (6.0 * 0.5 * (ice[t0] + ice[t1]) / (916.7 * math.pi)) ** (1.0 / 3.0)
        out.append((ice[t0] - ice[t1]) * 334000.0 / speedup
                   / (math.pi * d_eq ** 2 * T_air * (t1 - t0)))
        if not frozen and U > 0:   # the sphere keeps its speed (the air's drag is physical)
            assert abs((x_ice[t1] - x_ice[t0]) / (t1 - t0) / U - 1.0) < 0.02
    return out


#: Air at the film temperature 15 degC (REFERENCES.md; docs/validation.md): k (W/(m K)),
#: the physical nu (m^2/s), Pr
K_FILM, NU_FILM, PR_FILM = 0.0243, 1.39e-5, 0.70


@pytest.mark.slow
def test_stream_share_against_ranz_marshall_convective_term():
    """What the stream itself adds: h of the sphere at 0.5 m/s minus h of the same sphere
    in still air over the same window [D/U, 4 D/U], against Ranz-Marshall's convective
    term k / D 0.6 Re^1/2 Pr^1/3 (7.76 W/(m^2 K) at the physical Re = 3600), at two
    spacings (D/s = 5 and 8). Measured: 2.46 and 2.57 W/(m^2 K), 0.317 and 0.331 of it:
    the particles carry a third of the convective transfer Ranz-Marshall predicts, and
    refining from 5 to 8 spacings does not close the gap (+0.014). Most of the total h
    is the transient conduction both runs share (4.87, 4.45 of 7.33, 7.02); see
    docs/validation.md. Asserted: each ratio within 0.25-0.40 and the two within 0.05
    of each other."""
    window = (0.2, 0.8)
    D, U = 0.1, 0.5
    conv = K_FILM / D * 0.6 * math.sqrt(U * D / NU_FILM) * PR_FILM ** (1.0 / 3.0)
    ratios = []
    for s in (0.02, 0.0125):
        (h_stream,) = _sphere_h(U, [window], s=s)
        (h_still,) = _sphere_h(0.0, [window], s=s)
        ratios.append((h_stream - h_still) / conv)
    assert all(0.25 < r < 0.40 for r in ratios), ratios
    assert abs(ratios[1] - ratios[0]) < 0.05, ratios


def test_forced_convection_orders_still_slow_fast_and_motion_off():
    """An ice sphere in a stream melts faster than in still air, faster at 0.5 m/s than at
    0.25 m/s, and the 0.5 m/s case with every particle held still (sph.frozen: the air's
    motion switched off) melts measurably slower. Windows [D/U, 3 D/U]: the still sphere
    is measured over each speed's window, as its transient conduction
    k (1/R + 1/sqrt(pi alpha t)) falls with time. Measured h (W/(m^2 K)) at s = 2.5 cm:
    still 5.5 / 3.8 (the two windows), 0.25 m/s 5.3, 0.5 m/s 7.4, frozen 5.5
    (docs/validation.md has finer spacings and Ranz-Marshall)."""
    fast_w, slow_w = (0.2, 0.6), (0.4, 1.2)
    (h_fast,) = _sphere_h(0.5, [fast_w])
    (h_slow,) = _sphere_h(0.25, [slow_w])
    h_still_fast, h_still_slow = _sphere_h(0.0, [fast_w, slow_w])
    (h_off,) = _sphere_h(0.5, [fast_w], frozen=True)
    assert h_still_slow * 1.15 < h_slow, (h_still_slow, h_slow)
    assert h_still_fast * 1.15 < h_fast, (h_still_fast, h_fast)
    assert h_slow * 1.15 < h_fast, (h_slow, h_fast)
    assert h_off * 1.15 < h_fast, (h_off, h_fast)
    # held still, the sphere conducts into still air: the frozen run and the still one agree
    assert abs(h_off / h_still_fast - 1.0) < 0.05, (h_off, h_still_fast)
