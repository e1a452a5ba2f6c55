"""GGUI offscreen previews and the path tracer on Vulkan (Mesa lavapipe without a GPU).

GGUI works with the CPU backend of the test session, so the pictures are made in
this process; whether a Vulkan device exists is asked first in a subprocess (a
missing driver can abort the process), and the tests skip with its reason. The
path tracer on the Vulkan backend runs in a subprocess, because switching
backends discards the test session's fields.
"""
import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from icemelt.app import cli
from icemelt.render.pathtracer import camera_frame
from icemelt.render.raster import KIND_COLORS, Rasterizer, vulkan_available
from icemelt.scene.render_schema import Camera
from icemelt.core.state import KIND_AIR, KIND_ICE, KIND_WATER
from optional import skip_unless_required

W, H = 160, 120
BACKGROUND = (0.1, 0.1, 0.12)
CAMERA = Camera(position=(0.5, -1.5, 0.5), look_at=(0.5, 0.5, 0.5))
BOUNDS = ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
RADIUS = 0.015


@pytest.fixture(scope="module")
def vulkan():
    ok, why = vulkan_available()
    if not ok:
        skip_unless_required("vulkan", why)


def _block(corner, n=8, spacing=0.03):
    g = np.stack(np.meshgrid(*[np.arange(n) * spacing] * 3, indexing="ij"), -1).reshape(-1, 3)
    return (g + np.asarray(corner)).astype(np.float32)


def _disc_masks(x, kind):
    """Reference coverage per kind: each particle as the disc of its projected sphere."""
    cam = camera_frame(CAMERA, (W, H), *BOUNDS)
    f = (H / 2) / cam.tan_half
    masks = {k: np.zeros((H, W), bool) for k in np.unique(kind)}
    ys, xs = np.mgrid[0:H, 0:W]
    for p, k in zip(x, kind):
        rel = p - cam.eye
        depth = rel @ cam.forward
        cx = W / 2 + f * (rel @ cam.right) / depth
        cy = H / 2 - f * (rel @ cam.up) / depth
        r = f * RADIUS / depth
        masks[k] |= (xs + 0.5 - cx) ** 2 + (ys + 0.5 - cy) ** 2 <= r * r
    return masks


def _unit(c):
    c = np.asarray(c, np.float64)
    return c / np.linalg.norm(c)


def test_particles_cover_the_expected_pixels_in_kind_colours(vulkan):
    water, ice = _block((0.15, 0.4, 0.65)), _block((0.6, 0.4, 0.15))
    air = _block((0.2, 0.2, 0.1), n=4)  # never drawn
    x = np.concatenate([water, ice, air])
    kind = np.concatenate([np.full(len(water), KIND_WATER), np.full(len(ice), KIND_ICE),
                           np.full(len(air), KIND_AIR)])
    obj = np.zeros(len(x), np.int32)
    ras = Rasterizer((W, H), CAMERA, BOUNDS, RADIUS, BACKGROUND)
    try:
        img = ras.render(x, kind, obj)
        # Walls (obj -1) are dropped: marking the water as walls leaves only the ice.
        only_ice = ras.render(x, kind, np.where(kind == KIND_WATER, -1, 0))
    finally:
        ras.close()
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    bg = np.round(np.asarray(BACKGROUND) * 255)
    drawn = np.any(np.abs(img.astype(np.int32) - bg) > 2, axis=-1)

    ref = _disc_masks(x[kind != KIND_AIR], kind[kind != KIND_AIR])
    expected = ref[KIND_WATER] | ref[KIND_ICE]
    assert 0.85 * expected.sum() <= drawn.sum() <= 1.25 * expected.sum()  # GGUI: ~+10 %
    assert (drawn & expected).sum() >= 0.9 * expected.sum()  # in the right place

    for k in (KIND_WATER, KIND_ICE):
        inner = ref[k] & drawn
        colour = np.median(img[inner].astype(np.float64), axis=0)
        assert _unit(colour) @ _unit(KIND_COLORS[k]) > 0.98, (k, colour)
    water_px = np.median(img[ref[KIND_WATER]].astype(np.float64), axis=0)
    ice_px = np.median(img[ref[KIND_ICE]].astype(np.float64), axis=0)
    assert water_px[2] > 2 * water_px[0] and ice_px.min() > 120

    drawn_ice = np.any(np.abs(only_ice.astype(np.int32) - bg) > 2, axis=-1)
    assert not (drawn_ice & ref[KIND_WATER] & ~ref[KIND_ICE]).any()
    assert (drawn_ice & ref[KIND_ICE]).sum() >= 0.9 * ref[KIND_ICE].sum()


def test_empty_frame_is_background(vulkan):
    ras = Rasterizer((64, 48), CAMERA, BOUNDS, RADIUS, BACKGROUND)
    try:
        img = ras.render(np.zeros((0, 3)), np.zeros(0, np.int32))
    finally:
        ras.close()
    assert np.all(img == np.round(np.asarray(BACKGROUND) * 255).astype(np.uint8))


def test_cli_run_with_raster_preview(vulkan, tmp_path, capsys):
    import imageio.v3 as iio

    scene = tmp_path / "tiny.yaml"
    scene.write_text("""\
name: tiny
domain: {lo: [0, 0, 0], hi: [0.3, 0.2, 0.3]}
spacing: 0.03
time: {frames: 2, fps: 30}
water_blocks:
  - {lo: [0, 0, 0], hi: [0.12, 0.2, 0.15]}
render: {resolution: [64, 48]}
""")
    rc = cli.main(["run", str(scene), "--out", str(tmp_path / "out"), "--render", "raster",
                   "--quiet"])
    assert rc == 0, capsys.readouterr().err
    run = tmp_path / "out" / "tiny"
    assert sorted(p.name for p in (run / "frames").iterdir()) == ["00000.png", "00001.png",
                                                                    "00002.png"]
    img = iio.imread(run / "frames" / "00001.png")
    assert img.shape == (48, 64, 3)
    bg = np.round(np.asarray((0.1, 0.1, 0.12)) * 255)
    drawn = np.any(np.abs(img.astype(np.int32) - bg) > 2, axis=-1)
    assert 0.02 < drawn.mean() < 0.6
    assert np.median(img[drawn], axis=0)[2] > np.median(img[drawn], axis=0)[0]  # blue water
    assert (run / "video.mp4").is_file()


VULKAN_SCRIPT = textwrap.dedent("""
    import json, sys
    import numpy as np
    import trimesh
    from icemelt import runtime
    runtime.init(sys.argv[1])
    from icemelt.render.pathtracer import BVH, PathTracer
    from icemelt.scene.render_schema import Render
    rng = np.random.default_rng(7)
    corners = rng.random((3000, 1, 3)) + 0.06 * rng.standard_normal((3000, 3, 3))
    bvh = BVH()
    bvh.build(corners)
    o, d = rng.random((2000, 3)) * 1.6 - 0.3, rng.standard_normal((2000, 3))
    ids, _ = bvh.closest_hits(o, d)
    ref, _ = bvh.closest_hits_brute(o, d)
    pt = PathTracer(Render.model_validate(json.loads(sys.argv[2])),
                    bounds=((-0.4, -0.4, 0.0), (0.4, 0.4, 0.4)))
    cube = trimesh.creation.box((0.16, 0.16, 0.16)); cube.apply_translation((0.05, 0.0, 0.11))
    slab = trimesh.creation.box((0.6, 0.5, 0.06)); slab.apply_translation((0.0, 0.0, 0.03))
    pt.set_meshes([(cube, "ice"), (slab, "water")])
    px = pt.to_srgb8(pt.render())
    print(json.dumps({"arch": runtime.current().arch, "same_hits": float((ids == ref).mean()),
                      "hits": float((ref >= 0).mean()), "mean": float(px.mean()),
                      "rgb": px.reshape(-1, 3).mean(axis=0).tolist()}))
""")


def test_path_tracer_on_vulkan_matches_the_reference(vulkan, tmp_path):
    from test_render import REFERENCE, REFERENCE_STATS

    script = tmp_path / "vk_render.py"  # Taichi needs kernel source in a file
    script.write_text(VULKAN_SCRIPT)
    r = subprocess.run([sys.executable, str(script), "vulkan", json.dumps(REFERENCE)],
                       capture_output=True, text=True, timeout=600)
    if r.returncode != 0 and "not available" in r.stderr:
        skip_unless_required("vulkan", "Taichi has no Vulkan backend here")
    assert r.returncode == 0, r.stderr[-3000:]
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["arch"] == "vulkan"
    assert got["same_hits"] == 1.0 and got["hits"] > 0.3
    assert got["mean"] == pytest.approx(REFERENCE_STATS["mean"], abs=2.0)
    np.testing.assert_allclose(got["rgb"], REFERENCE_STATS["rgb"], atol=2.0)
