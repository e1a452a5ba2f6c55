"""Denoising checked against numbers: at 8 samples per pixel, filtered by Open Image
Denoise with the path tracer's first-hit albedo and normal, a frame is closer to a
1024-spp render of itself (RMSE of linear radiance) than the raw 64-spp frame is.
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


def test_denoised_8spp_beats_raw_64spp():
    from icemelt.render.denoise import Denoiser, rmse

    # The reference scene cube_water: an ice cube on a water slab, sun, sky, 160 x 90.
    pt = _tracer("cube_water", (160, 90))
    truth = pt.render(1024)
    raw64 = pt.render(64)
    raw8 = pt.render(8)
    albedo, normal = pt.features()
    den8 = Denoiser()(raw8, albedo, normal)
    e64, e8, d8 = rmse(raw64, truth), rmse(raw8, truth), rmse(den8, truth)
    # Measured: raw 64 spp 0.0144, denoised 8 spp 0.0134 (without the albedo and
    # normal 0.032). On scenes with less noise (the ice cube or sphere on open ground,
    # 0.006 at 64 spp) the raw 64-spp frame is the closer one at this size.
    assert d8 < e64 < e8
    assert abs(den8.mean() / truth.mean() - 1.0) < 0.01  # the filter keeps the energy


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
