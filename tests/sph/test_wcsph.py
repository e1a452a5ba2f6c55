"""Water SPH against numbers: bulk density, hydrostatics, dam break, conservation."""
from pathlib import Path

import numpy as np
import pytest

from icemelt.scene import load_scene, scene_from_dict
from icemelt.sim.solver import Simulation
from icemelt.core.state import KIND_WATER

SCENES = Path(__file__).resolve().parents[2] / "scenes"
RHO0 = 999.84
G = 9.81


def _water(sim):
    p = sim.particles.to_numpy()
    return p, p["kind"] == KIND_WATER


def _densities(block_lo, block_hi, domain_hi):
    loaded = scene_from_dict({
        "domain": {"lo": [0, 0, 0], "hi": domain_hi}, "spacing": 0.02, "gravity": [0, 0, 0],
        "water_blocks": [{"lo": block_lo, "hi": block_hi}]})
    sim = Simulation(loaded)
    sim._neighbors()
    sim.sph.density_pressure(sim.n)
    return _water(sim)


def test_bulk_density_is_rest_density():
    """Kernel normalisation in the bulk: a lattice block has rho0 to 1e-4 away from edges."""
    # everything is bulk here: the domain walls continue the lattice
    p, w = _densities([0, 0, 0], [0.3, 0.3, 0.3], [0.3, 0.3, 0.3])
    assert np.abs(p["rho"][w] / RHO0 - 1.0).max() < 1e-4
    # the same block in open space: interior particles only
    p, w = _densities([0.1, 0.1, 0.1], [0.4, 0.4, 0.4], [0.5, 0.5, 0.5])
    inner = w & np.all((p["x"] > 0.1 + 0.04) & (p["x"] < 0.4 - 0.04), axis=1)
    assert inner.sum() > 500
    assert np.abs(p["rho"][inner] / RHO0 - 1.0).max() < 1e-4
    edge = w & ~inner
    assert p["rho"][edge].min() < 0.9 * RHO0  # the free surface is visible in the density


@pytest.fixture(scope="module")
def hydrostatic_run():
    loaded = load_scene(SCENES / "hydrostatic.yaml")
    sim = Simulation(loaded)
    ke, rho_mean, rho_max, p_bottom = [], [], [], []
    depth = None
    for _ in range(loaded.scene.time.n_frames):
        sim.advance_frame()
        p, w = _water(sim)
        z = p["x"][w, 2]
        if depth is None:
            depth = z.max() + 0.5 * loaded.scene.spacing
        bottom = w & (p["x"][:, 2] < loaded.scene.spacing)
        ke.append(sim.diagnostics()["kinetic_energy"])
        rho_mean.append(p["rho"][w].mean())
        rho_max.append(p["rho"][w].max())
        # pressure at the bottom layer's depth
        p_bottom.append(p["p"][bottom].mean() / (RHO0 * G * (depth - 0.5 * loaded.scene.spacing)))
    return sim, np.array(ke), np.array(rho_mean), np.array(rho_max), np.array(p_bottom)


def test_hydrostatic_density_within_one_percent(hydrostatic_run):
    sim, ke, rho_mean, rho_max, pb = hydrostatic_run
    assert abs(rho_mean[-5:].mean() / RHO0 - 1.0) < 0.01
    assert rho_max[-5:].max() / RHO0 < 1.01


def test_hydrostatic_bottom_pressure_is_rho_g_h(hydrostatic_run):
    sim, ke, rho_mean, rho_max, pb = hydrostatic_run
    # time-average over the last quarter second smooths the residual acoustic ringing
    assert abs(pb[-5:].mean() - 1.0) < 0.05, pb[-10:]


def test_hydrostatic_kinetic_energy_decays(hydrostatic_run):
    sim, ke, *_ = hydrostatic_run
    assert ke[-5:].mean() < 0.25 * ke[:5].mean()
    # residual speed: a few mm/s against a free-fall speed sqrt(2 g H) of 2.8 m/s
    p, w = _water(sim)
    assert np.sqrt(2 * ke[-1] / p["m"][w].sum()) < 0.05


@pytest.fixture(scope="module")
def dam_break_run():
    loaded = load_scene(SCENES / "dam_break.yaml")
    data = loaded.scene.model_dump()
    data.update(spacing=0.04, name="dam_break_coarse")
    data["time"].update(duration=1.0, fps=10)
    loaded = scene_from_dict(data, source="dam_break (coarse)")
    sim = Simulation(loaded)
    p0, w = _water(sim)
    e0 = _energy(p0, w)
    frames = []
    for _ in range(loaded.scene.time.n_frames):
        sim.advance_frame()
        p, w = _water(sim)
        frames.append((sim.time, p, w, _energy(p, w), sim.diagnostics()))
    return loaded, sim, p0, e0, frames


def _energy(p, w):
    m = p["m"][w].astype(np.float64)
    v = p["v"][w].astype(np.float64)
    return float((0.5 * m * (v * v).sum(1)).sum() + (m * G * p["x"][w, 2]).sum())


def test_dam_break_stays_finite_and_inside(dam_break_run):
    loaded, sim, p0, e0, frames = dam_break_run
    lo = np.array(loaded.scene.domain.lo)
    hi = np.array(loaded.scene.domain.hi)
    assert abs(sim.time - 1.0) < 1e-9
    for t, p, w, e, d in frames:
        x = p["x"][w]
        assert np.isfinite(x).all() and np.isfinite(p["v"][w]).all()
        assert (x >= lo - 1e-6).all() and (x <= hi + 1e-6).all()


def test_dam_break_conserves_mass_and_dissipates_energy(dam_break_run):
    loaded, sim, p0, e0, frames = dam_break_run
    m0 = frames[0][4]["total_mass"]
    assert all(f[4]["total_mass"] == m0 for f in frames)
    assert all(f[4]["counts"]["water"] == frames[0][4]["counts"]["water"] for f in frames)
    energies = np.array([f[3] for f in frames])
    # mechanical energy never exceeds the start (plus 1% for the elastic energy of
    # the weakly compressible water) and friction/viscosity must have taken some
    assert energies.max() < e0 + 0.01 * abs(e0)
    assert energies[-1] < e0


def test_dam_break_front_advances(dam_break_run):
    """The surge front moves out like Martin & Moyce 1952 (x_front / a > 2 at t sqrt(2g/a) = 2.5),
    slower than the frictionless Ritter solution."""
    loaded, sim, p0, e0, frames = dam_break_run
    a = 0.4  # initial column width (m)
    t_star = 2.5 * np.sqrt(a / (2 * G))
    t, p, w, e, d = min(frames, key=lambda f: abs(f[0] - t_star))
    front = np.percentile(p["x"][w, 0], 99.5)
    assert front / a > 2.0
    # and never faster than the ideal-fluid (Ritter) front a + 2 sqrt(g H) t
    height = 0.5
    assert front < a + 2.0 * np.sqrt(G * height) * t
