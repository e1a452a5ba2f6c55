"""Denoising checked against numbers: at 8 samples per pixel, filtered by Open Image
Denoise with the path tracer's first-hit albedo and normal, a frame with water is
closer to a 1024-spp render (another seed; RMSE of linear radiance) than the raw
64-spp frame is; on open ground the raw 64 spp are closer (every reference scene).
Also the feature buffers themselves and the opt-in sample clamp."""
import numpy as np
import pytest
import trimesh

from icemelt.render.pathtracer import PathTracer
from icemelt.render.pathtracer import reference as ref
from icemelt.scene.render_schema import Render

pytest.importorskip("pyoidn")


def _tracer(name, resolution, **extra):
    settings = {**ref.render_settings(name, resolution, 8), "transparent_shadows": True, **extra}
    pt = PathTracer(Render.model_validate(settings), bounds=ref.bounds(name))
    pt.set_meshes(ref.meshes(name))
    return pt


#: Where OIDN's 8 spp beat the raw 64 spp at 160 x 90 (RMSE to a 1024-spp render with
#: another seed). Measured, denoised 8 / raw 64 / raw 8: sphere 0.0074 / 0.0039 / 0.0113,
#: cube 0.0073 / 0.0063 / 0.0171, sphere_water 0.0140 / 0.0143 / 0.0381, cube_water
#: 0.0135 / 0.0155 / 0.0426; furnace (no noise to remove) 0.0039 / 0.00013 / 0.00003.
DENOISED_WINS = {"sphere": False, "cube": False, "sphere_water": True, "cube_water": True}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(DENOISED_WINS) + ["furnace"])
def test_denoised_8spp_against_raw_64spp(name):
    """Every reference scene: the denoised 8-spp frame against the raw 64-spp one, both
    measured against a 1024-spp render with another seed (so the reference holds none
    of the tested samples). With water (more noise) the denoised 8 spp are closer;
    on open ground the raw 64 spp are (docs/validation.md). Denoising 8 spp always
    beats the raw 8 spp it starts from, except in the white furnace, where nothing
    is noisy and the filter can only add its own error (under 0.5 %)."""
    from icemelt.render.denoise import Denoiser, rmse

    truth = _tracer(name, (160, 90), seed=1).render(1024)
    pt = _tracer(name, (160, 90))
    raw64 = pt.render(64)
    raw8 = pt.render(8)
    albedo, normal = pt.features()
    den8 = Denoiser()(raw8, albedo, normal)
    e64, e8, d8 = rmse(raw64, truth), rmse(raw8, truth), rmse(den8, truth)
    assert abs(den8.mean() / truth.mean() - 1.0) < 0.002  # energy kept (measured < 0.08 %)
    if name == "furnace":
        assert e8 < 1e-4 and d8 < 0.005, (e8, d8)
    elif DENOISED_WINS[name]:
        assert d8 < e64 < e8, (d8, e64, e8)
    else:
        assert e64 < d8 < e8, (e64, d8, e8)


def test_feature_buffers_see_through_ice():
    pt = _tracer("sphere", (48, 27))
    pt.render(4)
    albedo, normal = pt.features()
    assert albedo.shape == normal.shape == (27, 48, 3)
    assert albedo.min() >= 0.0 and albedo.max() <= 1.0 + 1e-6
    # Open ground: albedo 0.5 and the normal straight up (z).
    np.testing.assert_allclose(albedo[-2:, :6], 0.5, atol=1e-5)
    np.testing.assert_allclose(normal[-2:, :6], np.broadcast_to([0.0, 0.0, 1.0], (2, 6, 3)), atol=1e-5)
    # The centre pixel sees the ground through the sphere: a diffuse albedo, not zero.
    assert 0.2 < albedo[13, 24].mean() <= 0.5 + 1e-6
    # Sky above the horizon: its own radiance (1) as albedo, no normal.
    np.testing.assert_allclose(albedo[0, 0], 1.0, atol=1e-6)
    np.testing.assert_allclose(normal[0, 0], 0.0, atol=1e-6)


def test_clamp_is_opt_in_and_counted():
    # Light-blocking off and a camera that sees the sun through the ice sphere.
    sphere = trimesh.creation.icosphere(4, radius=0.5)
    sun = (0.0, 1.0, 0.1)
    base = {"resolution": [32, 32], "max_depth": 8, "ground": {"enabled": False},
            "sky": {"type": "uniform", "color": [0.1, 0.1, 0.1]},
            "sun": {"direction": list(sun), "intensity": 3.0, "angular_size": 5.0},
            "camera": {"position": [0.0, -3.0, 0.3], "look_at": [0.0, 0.0, 0.0], "fov": 25.0},
            "materials": {"ice": {"absorption": [0.0, 0.0, 0.0]}}}
    pt = PathTracer(Render.model_validate(base), bounds=((-1, -1, -1), (1, 1, 1)))
    pt.set_meshes([(sphere, "ice")])
    free = pt.render(16)
    assert pt.clamp_stats() == (0, 0.0)  # no clamp unless asked
    assert free.max() > 20.0  # the sun disc through two interfaces
    pt = PathTracer(Render.model_validate({**base, "clamp": 5.0}), bounds=((-1, -1, -1), (1, 1, 1)))
    pt.set_meshes([(sphere, "ice")])
    cut = pt.render(16)
    n, lost = pt.clamp_stats()
    assert n > 0 and lost > 0.0
    assert cut.max() <= 5.0 + 1e-4
    # What was removed is exactly what is missing from the picture.
    assert (free.sum(dtype=np.float64) - cut.sum(dtype=np.float64)) * 16 == pytest.approx(lost, rel=1e-3)
