"""Air that moves and carries heat: buoyancy (eq. 5, 6), convection near ice and heaters,
forced convection past an ice sphere (docs/validation.md, "Air that moves and carries heat")."""
import math

import numpy as np
import pytest

from icemelt.scene import scene_from_dict
from icemelt.solver import Simulation
from icemelt.sph.kernels import lattice_kernel_sum
from icemelt.state import KIND_AIR, KIND_ICE

G = 9.81
THETA = 1.0 / 273.15


def _run_until(sim, t_end):
    while sim.time < t_end - 1e-9:
        sim.step(min(sim.dt, t_end - sim.time))


def _gradient_moment(ratio):
    """M = -sum_j s^3 z_j dW/dz(x_j) over the lattice (kappa included): SPH's gradient of
    a linear field on the lattice is M times the true one (1.0201 at h = 2 s)."""
    h = float(ratio)
    n = int(math.ceil(h))
    g = np.arange(-n, n + 1, dtype=np.float64)
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    r = np.sqrt(X * X + Y * Y + Z * Z)
    q = r / h
    k = 48.0 / (math.pi * h ** 3)
    dwdq = np.where(q <= 0.5, k * q * (3 * q - 2), -k * np.clip(1 - q, 0, None) ** 2) * (q < 1)
    dwdz = np.divide(dwdq / h * Z, r, out=np.zeros_like(r), where=r > 0)
    return float(-(Z * dwdz).sum()) / lattice_kernel_sum(1.0, h)


def _hydrostatic(sim):
    """Start the air at rest in the ambient air's hydrostatic pressure.

    A scene starts with every particle on the lattice at its rest density, p = 0, so a
    column of air falls and rings for seconds (+-0.2 m/s at 0.3 m), as large as the
    convection measured here. Keeping the lattice, each air particle's mass is set to
    m_i = (rho0(T_i) + p_a(z_i) / c0^2) s^3: its density at the ambient pressure p_a
    with the weakly compressible state (rho0(T) of eq. 5), where p_a solves
    dp/dz = -rho g_eff / M, rho = rho_a + p / c0^2, g_eff = g - sigma / (T_max - T_a)
    (eq. 6 lifts the ambient too) and M the lattice's gradient moment. Air at another
    temperature than the ambient starts at the ambient pressure, not in balance."""
    P, sc = sim.particles, sim.scene
    g = float(np.linalg.norm(sc.gravity))
    if g == 0.0:
        return
    up = -np.asarray(sc.gravity, np.float64) / g
    x, m, kind = P.state.x.to_numpy(), P.model.m.to_numpy(), P.model.kind.to_numpy()
    T = P.state.T.to_numpy().astype(np.float64)
    s, c2 = sim.params.spacing, sim.params.sound_speed ** 2
    if sc.air.buoyancy_sigma > 0:
        g -= sc.air.buoyancy_sigma / (sc.air.buoyancy_t_max - sc.air.temperature)
    air = kind == KIND_AIR
    z = x[air] @ up
    r0 = float(sim.model.materials.rest_density[KIND_AIR])   # mass_scale included
    rho_a = r0 / (1.0 + sc.air.temperature * sc.air.theta)
    M = _gradient_moment(sim.params.h / s)
    p_a = c2 * rho_a * np.expm1(g * (z.max() + 2 * s - z) / (M * c2))
    m[air] = ((r0 / (1.0 + T[air] * sc.air.theta) + p_a / c2) * s ** 3).astype(np.float32)
    P.model.m.from_numpy(m)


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
    _hydrostatic(sim)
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
    sigma / (T_max - T). rho_a / rho_p = m_a / m_p: eq. (5)'s rest densities at the
    ambient pressure (rho0(T) + p / c0^2, the same lattice volume)."""
    b_a, b_p = (sigma / (t_max - T_a), sigma / (t_max - T_p)) if sigma > 0 else (0.0, 0.0)
    return (m_a / m_p) * (G - b_a) - G + b_p


def test_warm_parcel_starts_rising_with_eq5_acceleration():
    """Air at 60 degC in air at 20 degC. Over its first two steps (t < R / c0: the
    pressure of the ambient has not yet felt the parcel) it accelerates with
    g (rho_a / rho_p - 1) to 10 % (measured -1.7 %; the first step alone +0.2 %); that
    is 4.5 % below eq. (5)'s g theta dT / (1 + theta T_a) = 1.34 m/s^2, the
    compressibility p / (rho c0^2) of the column at the parcel. Later (t ~ 1-3 R / c0)
    the pressure has adjusted and the surrounding air must move with it (added mass):
    the acceleration falls to about a sphere's g (rho_a - rho_p) / (rho_p + rho_a / 2)."""
    sim = _parcel()
    t, w, m_p, m_a = _parcel_run(sim, 25)
    a0 = _archimedes(m_p, m_a)
    eq5 = G * THETA * 40.0 / (1.0 + THETA * 20.0)
    assert abs(a0 / eq5 - 1.0) < 0.1, (a0, eq5)
    a_first = w[1] / t[1]
    assert abs(a_first / a0 - 1.0) < 0.1, (a_first, a0)
    # added mass: between R / c0 and 3 R / c0 the acceleration is below the first one
    # and near a sphere's (measured 0.63 m/s^2, 0.77 of it; the box walls add to the added mass)
    R_c0 = 3 * sim.params.spacing / sim.params.sound_speed
    late = (t > R_c0) & (t < 3 * R_c0)
    a_late = np.polyfit(t[late], w[late], 1)[0]
    a_am = G * (m_a - m_p) / (m_p + 0.5 * m_a)
    assert a_late < 0.9 * a_first, (a_late, a_first)
    assert 0.5 * a_am < a_late < 1.1 * a_am, (a_late, a_am)


def test_eq6_lift_adds_sigma_over_tmax_minus_t():
    """With eq. (6) (sigma = 1000 m/s^2 degC, T_max = 200 degC) every air particle gets
    sigma / (T_max - T) upward; the ambient's is held by its pressure, so the parcel
    gains (rho_a / rho_p)(g - b_a) - g + b_p - g (rho_a / rho_p - 1): +0.88 m/s^2 over
    eq. (5)'s 1.28 here. The first-step gain within 10 % of that; the ambient, floor and
    ceiling layers included, at rest (the boundary pressure takes eq. 6 as part of the
    air's body force: with gravity alone the layers next to floor and ceiling rose at
    2-3 m/s^2)."""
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
    assert abs(gain / expected - 1.0) < 0.1, (gain, expected)
    z = p["x"][ambient, 2]
    edge = (z < lifted.params.spacing) | (z > 0.4 - lifted.params.spacing)
    assert abs(a_ambient[edge].mean()) < 0.1, a_ambient[edge].mean()
    assert abs(a_ambient.mean()) < 0.05, a_ambient.mean()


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
# Still air started at rest on the lattice holds buoyant motion back: a cubic lattice
# under pressure resists shear (the pair term -(p_i + p_j) V_i V_j grad W pushes a
# displaced particle back with a force ~ 2 p V_i sum_j V_j grad W_ij, docs/validation.md),
# and the hydrostatic pressure of a 0.3 m column (~ rho g z) is far above the buoyant
# stresses of a few kelvin (~ rho beta dT g s). A warm parcel that starts rising at the
# right acceleration (above) stalls at ~0.05 m/s within 0.15 s, independent of the
# viscosity and of c0; deeper in the column it stalls sooner. The convection
# tests below measure what the model does now; the goal (a downdraft of the
# order of sqrt(g beta dT H)) is the strict xfail.

def _ice_block(s=0.025):
    """An ice cube (0 degC, H = 0.1 m) held in mid-air in air at 30 degC, at rest."""
    W, H = 0.25, 0.3
    sim = Simulation(scene_from_dict({
        "domain": {"lo": [0, 0, 0], "hi": [W, W, H]}, "spacing": s,
        "air": {"enabled": True, "temperature": 30.0},
        "objects": [{"kind": "ice", "temperature": 0.0, "primitive": {"type": "box", "size": [0.1, 0.1, 0.1]},
                     "position": [W / 2, W / 2, 0.16]}]}))
    _hydrostatic(sim)
    return sim


def _side_band(p, s):
    """Air within two spacings of the block's side faces, at the heights of the block;
    the block's bounds (m) and height H (m)."""
    x = p["x"]
    xi = x[p["kind"] == KIND_ICE]
    lo, hi = xi.min(0) - s / 2, xi.max(0) + s / 2
    dx = np.maximum(np.maximum(lo[0] - x[:, 0], x[:, 0] - hi[0]), 0.0)
    dy = np.maximum(np.maximum(lo[1] - x[:, 1], x[:, 1] - hi[1]), 0.0)
    d = np.hypot(dx, dy)
    band = (p["kind"] == KIND_AIR) & (x[:, 2] > lo[2]) & (x[:, 2] < hi[2]) & (d > 0) & (d < 2 * s)
    return band, lo, hi, hi[2] - lo[2]


def _downdraft(t_end=1.5, t_start=0.5, s=0.025):
    """Mean vertical velocity of the side band over [t_start, t_end] (every 0.05 s), the
    buoyant velocity sqrt(g beta dT H) (beta = 1 / T_air in K), both m/s."""
    sim = _ice_block(s)
    ws = []
    while sim.time < t_end - 1e-9:
        _run_until(sim, sim.time + 0.05)
        if sim.time > t_start - 1e-9:
            p = sim.particles.to_numpy()
            band, _, _, H = _side_band(p, s)
            ws.append(float(p["v"][band, 2].mean()))
    return float(np.mean(ws)), math.sqrt(G * 30.0 / 303.15 * H)


@pytest.mark.xfail(strict=True, reason="buoyant flow pinned by the lattice's pressure stiffness: "
                   "the side band's mean w is +0.8 % of sqrt(g beta dT H), not -(its order) "
                   "(docs/validation.md)")
def test_downdraft_of_the_order_of_the_buoyant_velocity():
    """The goal: a downdraft beside the block of the order of sqrt(g beta dT H)
    (laminar boundary layers reach ~0.1 - 0.3 of it in the mean over a band this wide).
    Measured at s = 2.5 cm, mean over 0.5 - 1.5 s: w = +0.0025 m/s against 0.31 m/s, no
    sign to speak of (the air's noise is +-0.003 m/s in this mean); the first layer of
    air has cooled by 3-5 K, and the cold air does not leave the block."""
    w, u = _downdraft()
    assert w < -0.05 * u, (w, u)


def test_heater_plume_rises():
    """An emitter holding a 10 x 10 x 5 cm box of air at 60 degC in air at 30 degC, in
    mid-air: after 0.8 s the air just above it is warmer than the air just below it (by
    conduction alone they would be equal; measured +4.5 K against +0.8 K) and the
    heat it gave has its centroid above the heater's centre (measured +6 mm, a quarter
    spacing, reached by 0.5 s: the plume is pinned too, see above)."""
    s, W, H = 0.025, 0.25, 0.4
    sim = Simulation(scene_from_dict({
        "domain": {"lo": [0, 0, 0], "hi": [W, W, H]}, "spacing": s,
        "air": {"enabled": True, "temperature": 30.0},
        "emitters": [{"region": {"type": "box", "lo": [0.075, 0.075, 0.15], "hi": [0.175, 0.175, 0.2]},
                      "temperature": 60.0, "relax_time": 0.05}]}))
    _hydrostatic(sim)
    _run_until(sim, 0.8)
    p = sim.particles.to_numpy()
    air, x = p["kind"] == KIND_AIR, p["x"]
    col = air & (np.abs(x[:, 0] - 0.125) < 0.05) & (np.abs(x[:, 1] - 0.125) < 0.05)
    above = col & (x[:, 2] > 0.2) & (x[:, 2] < 0.275)
    below = col & (x[:, 2] > 0.075) & (x[:, 2] < 0.15)
    warm_above, warm_below = p["T"][above].mean() - 30.0, p["T"][below].mean() - 30.0
    assert warm_above > 2.0 * warm_below + 1.0, (warm_above, warm_below)
    excess = p["m"][air] * (p["T"][air] - 30.0)
    z_heat = float((excess * x[air, 2]).sum() / excess.sum()) - 0.175
    assert z_heat > 0.1 * s, z_heat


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
        _run_until(sim, t)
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
