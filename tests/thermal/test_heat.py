"""Heat conduction, melting and the air model against numbers (REFERENCES.md)."""
import math

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.special import erf

from icemelt.scene import scene_from_dict
from icemelt.sim.solver import Simulation
from icemelt.core.state import KIND_AIR, KIND_WATER

WATER = {"density": 999.84, "viscosity": 1.79e-3, "conductivity": 0.561, "heat_capacity": 4218.0}


def _central(x, lo, hi, margin):
    """Mask of particles at least ``margin`` from the y and z walls."""
    return ((x[:, 1] > lo[1] + margin) & (x[:, 1] < hi[1] - margin)
            & (x[:, 2] > lo[2] + margin) & (x[:, 2] < hi[2] - margin))



def test_conduction_matches_erf_profile():
    """1-D conduction between water at 10 and 30 degC: L2 error <= 2% of the jump."""
    s, L, W = 0.01, 0.6, 0.12
    lo, hi = [0, 0, 0], [L, W, W]
    T1, T2 = 10.0, 30.0
    loaded = scene_from_dict({
        "domain": {"lo": lo, "hi": hi}, "spacing": s, "sph": {"frozen": True},
        "water_blocks": [{"lo": [0, 0, 0], "hi": [L / 2, W, W], "temperature": T1},
                         {"lo": [L / 2, 0, 0], "hi": [L, W, W], "temperature": T2}]})
    sim = Simulation(loaded)
    alpha = WATER["conductivity"] / (WATER["density"] * WATER["heat_capacity"])
    t_end = (4 * s) ** 2 / alpha  # profile half-width 2 sqrt(alpha t) = 8 spacings
    sim.run_until(t_end)
    p = sim.particles.to_numpy()
    m = (p["kind"] == KIND_WATER) & _central(p["x"], lo, hi, 2 * s)
    x = p["x"][m, 0] - L / 2
    exact = 0.5 * (T1 + T2) + 0.5 * (T2 - T1) * erf(x / (2 * np.sqrt(alpha * sim.time)))
    err = np.sqrt(np.mean((p["T"][m] - exact) ** 2)) / (T2 - T1)
    assert err < 0.02, err
    near = np.abs(x) < s
    assert np.abs(p["T"][m][near] - 0.5 * (T1 + T2)).max() < 0.25 * (T2 - T1)  # it did diffuse


def test_two_material_contact_temperature(L=0.4):
    """Water at 40 degC against a solid at 10 degC: contact temperature within 3% of the
    jump of the effusivity formula (T_c = (e1 T1 + e2 T2) / (e1 + e2)).

    The solid has water's diffusivity but 3.6 times its effusivity, so both sides stay
    semi-infinite over the run (diffusion length 0.1 m against 0.2 m of material)."""
    s, W = 0.01, 0.12
    lo, hi = [0, 0, 0], [L, W, W]
    T1, T2 = 40.0, 10.0
    solid = {"density": 5000.0, "conductivity": 2.0, "heat_capacity": 3000.0}
    loaded = scene_from_dict({
        "domain": {"lo": lo, "hi": hi}, "spacing": s, "sph": {"frozen": True},
        "materials": {"solid": solid},
        "objects": [{"kind": "solid", "temperature": T2, "primitive": {"type": "box", "size": [L / 2, W, W]},
                     "position": [3 * L / 4, W / 2, W / 2]}],
        "water_blocks": [{"lo": [0, 0, 0], "hi": [L / 2, W, W], "temperature": T1}]})
    sim = Simulation(loaded)
    a_w = WATER["conductivity"] / (WATER["density"] * WATER["heat_capacity"])
    a_s = solid["conductivity"] / (solid["density"] * solid["heat_capacity"])
    e_w = math.sqrt(WATER["conductivity"] * WATER["density"] * WATER["heat_capacity"])
    e_s = math.sqrt(solid["conductivity"] * solid["density"] * solid["heat_capacity"])
    t_c = (e_w * T1 + e_s * T2) / (e_w + e_s)
    t_end = (5 * s) ** 2 / a_w
    sim.run_until(t_end)
    p = sim.particles.to_numpy()
    m = _central(p["x"], lo, hi, 2 * s) & (p["obj"] >= 0)
    x = p["x"][m, 0] - L / 2
    T = p["T"][m].astype(np.float64)
    # both sides follow T = T_c + (T_side - T_c) erf(|x| / (2 sqrt(alpha t))): fit T_c
    t = sim.time
    f = np.where(x < 0, erf(-x / (2 * np.sqrt(a_w * t))), erf(x / (2 * np.sqrt(a_s * t))))
    t_side = np.where(x < 0, T1, T2)
    # T - t_side f = T_c (1 - f)  ->  least squares for T_c
    g = 1.0 - f
    fit = float(np.sum(g * (T - t_side * f)) / np.sum(g * g))
    assert abs(fit - t_c) < 0.03 * abs(T1 - T2), (fit, t_c)


def _neumann_lambda(ste):
    return brentq(lambda l: l * np.exp(l * l) * erf(l) - ste / np.sqrt(np.pi), 1e-6, 5.0)


def _stefan_front(ice_density):
    """Melted thickness of ice (m, in the ice's frame: melted mass / (rho_ice A)) against
    the Neumann solution at two times, ice at 0 degC, a wall at 50 degC, particles held
    still; returns [(front, exact), ...]."""
    s, n_wall, n_ice, W = 0.005, 3, 16, 0.04
    L = (n_wall + n_ice) * s
    lo, hi = [0, 0, 0], [L, W, W]
    T_w, latent = 50.0, 334000.0
    # a wall that conducts so well that its temperature sits on its face
    ice = {"density": ice_density, "conductivity": 2.18, "heat_capacity": 2050.0}
    solid = {"density": 1e4, "conductivity": 1000.0, "heat_capacity": 1e6}
    loaded = scene_from_dict({
        "domain": {"lo": lo, "hi": hi}, "spacing": s, "sph": {"frozen": True},
        "materials": {"ice": ice, "solid": solid, "water": WATER},
        "objects": [
            {"kind": "solid", "temperature": T_w, "fixed_temperature": True,
             "primitive": {"type": "box", "size": [n_wall * s, W, W]},
             "position": [n_wall * s / 2, W / 2, W / 2]},
            {"kind": "ice", "temperature": 0.0, "primitive": {"type": "box", "size": [n_ice * s, W, W]},
             "position": [n_wall * s + n_ice * s / 2, W / 2, W / 2]}]})
    sim = Simulation(loaded)
    # Held still, melt water keeps the ice's lattice: its density is the ice's, and the
    # Stefan condition rho_ice L dX/dt = k dT/dx with rho_ice c_l dT/dt = k T'' gives
    # X = 2 lambda sqrt(k t / (rho_ice c_l)), lambda of St = c_l dT / L (docs/validation.md)
    alpha = WATER["conductivity"] / (ice_density * WATER["heat_capacity"])
    lam = _neumann_lambda(WATER["heat_capacity"] * T_w / latent)
    face = n_wall * s
    out = []
    for front_target in (6 * s, 12 * s):
        t = (front_target / (2 * lam)) ** 2 / alpha
        sim.run_until(t)
        p = sim.particles.to_numpy()
        m = _central(p["x"], lo, hi, 2 * s) & (p["x"][:, 0] > face) & (p["obj"] >= 0)
        n_cols = m.sum() / n_ice
        # melted volume per column: whole water particles plus the melted share of ice
        share = np.where(p["kind"][m] == KIND_WATER, 1.0, np.clip(p["h"][m] / latent, 0.0, 1.0))
        out.append((share.sum() / n_cols * s, 2 * lam * np.sqrt(alpha * sim.time)))
    return out


def test_stefan_melt_front():
    """One-phase Stefan problem at equal densities: the melt front within 5% of
    X = 2 lambda sqrt(alpha_l t) at two times."""
    for front, exact in _stefan_front(WATER["density"]):
        assert abs(front / exact - 1.0) < 0.05, (front, exact)


def test_stefan_front_real_densities_held_still_is_model_consistent():
    """Ice at 916.7 kg/m^3 and water at 999.84, particles held still: the front of the
    model's own problem, not of the physical one. Melt water held on the ice's lattice
    conducts through the volume it fills (s^3) and holds the heat of its mass, so the
    front is sqrt(999.84 / 916.7) = 1.044 times the equal-density one; within 4% of that
    (+3.0% and +0.05% at the two times), and more than 2% ahead of the equal-density
    front (a melt particle given the water's rest volume m / rho_water, 0.917 s^3, fell
    3-5% behind it). The physical two-density front, melt water contracting to its own
    density with the ice following it, is 999.84 / 916.7 = 1.091 times the
    equal-density one: 4.3% ahead of this one, which a held-still run cannot show
    (docs/validation.md)."""
    rho_ice = 916.7
    lag = math.sqrt(rho_ice / WATER["density"])
    for front, exact in _stefan_front(rho_ice):
        assert abs(front / exact - 1.0) < 0.04, (front, exact)
        assert front > 1.02 * exact * lag, (front, exact * lag)


def test_isolated_box_conserves_energy_and_mass_while_melting():
    loaded = scene_from_dict({
        "domain": {"lo": [0, 0, 0], "hi": [0.2, 0.2, 0.2]}, "spacing": 0.02,
        "heat": {"melt_speedup": 20000.0},
        "objects": [{"kind": "ice", "temperature": -5.0, "primitive": {"type": "box", "size": [0.08, 0.08, 0.08]},
                     "position": [0.1, 0.1, 0.06]}],
        "water_blocks": [{"lo": [0, 0, 0], "hi": [0.2, 0.2, 0.12], "temperature": 30.0}]})
    sim = Simulation(loaded)
    d0 = sim.diagnostics()
    for _ in range(1000):
        sim.step()
    d1 = sim.diagnostics()
    assert d1["melted_fraction"] > 0.5           # melting did go on
    assert d1["counts"]["water"] > d0["counts"]["water"]
    assert d1["total_mass"] == d0["total_mass"]   # exactly
    assert abs(d1["thermal_energy"] / d0["thermal_energy"] - 1.0) < 1e-5


def _air_scene(objects, emitters=(), size=(0.3, 0.3, 0.5), spacing=0.02):
    return scene_from_dict({
        "domain": {"lo": [0, 0, 0], "hi": list(size)}, "spacing": spacing,
        "air": {"enabled": True, "temperature": 20.0}, "objects": list(objects),
        "emitters": list(emitters)})


@pytest.mark.parametrize("temperature,direction", [(80.0, 1), (-40.0, -1)])
def test_hot_air_rises_cold_air_sinks(temperature, direction):
    blob = {"name": "blob", "kind": "air", "temperature": temperature,
            "primitive": {"type": "sphere", "radius": 0.06}, "position": [0.15, 0.15, 0.25]}
    sim = Simulation(_air_scene([blob]))

    def heights(p):
        """Mean height (m) of the blob and of the ambient air around it."""
        ambient = (p["kind"] == KIND_AIR) & (p["obj"] != 0)
        return p["x"][p["obj"] == 0, 2].mean(), p["x"][ambient, 2].mean()

    z0, z0_amb = heights(sim.particles.to_numpy())
    sim.run_until(0.3)
    z, z_amb = heights(sim.particles.to_numpy())
    # against the ambient air, which settles a little under its own weight (the sound
    # speed is sized from what moves fast, not from the air column: docs/model.md)
    dz = (z - z0) - (z_amb - z0_amb)
    assert direction * dz > 0.01, dz  # more than half a spacing in 0.3 s
    # the ambient air hardly moves in the mean
    assert abs(z_amb - 0.25) < 0.02


def test_emitter_heats_where_it_points():
    gun = {"region": {"type": "box", "lo": [0.02, 0.1, 0.1], "hi": [0.08, 0.2, 0.2]},
           "temperature": 90.0, "velocity": [1.5, 0.0, 0.0], "relax_time": 0.02}
    sim = Simulation(_air_scene([], [gun], size=(0.5, 0.3, 0.3)))
    sim.run_until(0.4)
    p = sim.particles.to_numpy()
    air = p["kind"] == KIND_AIR
    x = p["x"]
    band = air & (np.abs(x[:, 1] - 0.15) < 0.06) & (np.abs(x[:, 2] - 0.15) < 0.06)
    ahead = band & (x[:, 0] > 0.12) & (x[:, 0] < 0.3)
    behind = air & (x[:, 0] > 0.35) & ((np.abs(x[:, 1] - 0.15) > 0.1) | (np.abs(x[:, 2] - 0.15) > 0.1))
    assert p["T"][ahead].mean() > 25.0, p["T"][ahead].mean()
    assert p["T"][ahead].mean() > p["T"][behind].mean() + 3.0


def test_ice_cube_in_warm_air_melts_monotonically():
    """Air at 60 degC around an ice cube at 0 degC that needs 10^4 times less energy to
    melt (heat.melt_speedup). The air pays for it: what it loses (its physical mass
    times its physical heat capacity times its mean cooling) is the latent heat of the
    melt, L / melt_speedup per kilogram (the melt water, fresh at 0 degC, has hardly
    warmed)."""
    cube = {"kind": "ice", "temperature": 0.0, "primitive": {"type": "box", "size": [0.08, 0.08, 0.08]},
            "position": [0.15, 0.15, 0.06]}
    loaded = _air_scene([cube], size=(0.3, 0.3, 0.3))
    data = loaded.scene.model_dump()
    data["air"]["temperature"] = 60.0
    data["heat"]["melt_speedup"] = 1e4
    sim = Simulation(scene_from_dict(data))
    d0 = sim.diagnostics()
    melted, t_air = [], []
    for _ in range(5):
        sim.run_until(sim.time + 0.03)
        d = sim.diagnostics()
        melted.append(d["melted_fraction"])
        t_air.append(d["mean_temperature"]["air"])
    assert all(b > a for a, b in zip(melted, melted[1:])), melted
    assert melted[-1] > 0.05, melted
    air = data["materials"]["air"]
    paid = d["mass"]["air"] * air["heat_capacity"] * (60.0 - t_air[-1])
    latent = melted[-1] * d0["mass"]["ice"] * data["heat"]["latent_heat"] / 1e4
    assert abs(paid / latent - 1.0) < 0.01, (paid, latent)
    # energy bookkeeping: the heat the air lost went into the ice
    d1 = sim.diagnostics()
    assert abs(d1["thermal_energy"] / d0["thermal_energy"] - 1.0) < 1e-4


def test_power_emitter_energy_budget_and_schedule():
    """A 50 W emitter inside air, on for the first 0.05 s of 0.1 s: the thermal energy
    grows by P t (the region holds only air), and not after it switches off."""
    P = 50.0
    gun = {"region": {"type": "sphere", "center": [0.1, 0.1, 0.1], "radius": 0.05},
           "power": P, "schedule": [[0.0, 0.05]]}
    loaded = scene_from_dict({
        "domain": {"lo": [0, 0, 0], "hi": [0.2, 0.2, 0.2]}, "spacing": 0.02, "gravity": [0, 0, 0],
        "air": {"enabled": True, "temperature": 20.0},
        "emitters": [gun]})
    sim = Simulation(loaded)
    e0 = sim.diagnostics()["thermal_energy"]
    sim.run_until(0.05)
    e1 = sim.diagnostics()["thermal_energy"]
    sim.run_until(0.1)
    e2 = sim.diagnostics()["thermal_energy"]
    assert (e1 - e0) == pytest.approx(P * 0.05, rel=1e-3)
    assert abs(e2 - e1) < 1e-4 * abs(e1 - e0)
