"""The path tracer checked against numbers: furnace tests, BVH vs brute force, tone
curves, a reference picture, and the render commands of the CLI.

Pictures are small (64 x 48 or 96 x 72 pixels); the sampler is a counter-based hash,
so every picture is the same on every run.
"""
import math
from pathlib import Path

import numpy as np
import pytest
import taichi as ti
import trimesh

from icemelt.app import cli
from icemelt.io import read_log
from icemelt.render.pathtracer import (
    BVH, PathTracer, aces, camera_frame, filmic, read_radiance_hdr, srgb_decode, srgb_encode,
    to_srgb8, tone_map)
from icemelt.scene import SceneError, scene_from_dict
from icemelt.scene.render_schema import Camera, Render
from tiny_scene import TINY_ICE

FURNACE = {
    "resolution": [64, 48], "max_depth": 256,
    "camera": {"position": [0.0, -3.0, 0.5], "look_at": [0.0, 0.0, 0.0]},
    "sky": {"type": "uniform", "color": [1.0, 1.0, 1.0]}, "sun": {"intensity": 0.0},
    "ground": {"enabled": False},
    "materials": {"solid": {"diffuse": [1.0, 1.0, 1.0], "glossy": [0.0, 0.0, 0.0]},
                  "ice": {"absorption": [0.0, 0.0, 0.0]}},
}
UNIT_BOX = ((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))


def _render(settings: dict, meshes, spp: int, bounds=UNIT_BOX) -> np.ndarray:
    pt = PathTracer(Render.model_validate(settings), bounds=bounds)
    pt.set_meshes(meshes)
    return pt.render(spp)


def _sphere(radius=1.0, subdivisions=3):
    return trimesh.creation.icosphere(subdivisions, radius=radius)


def _sphere_fraction(settings) -> float:
    """Fraction of pixels whose primary ray hits the unit sphere (pinhole camera)."""
    w, h = settings["resolution"]
    cam = camera_frame(Camera.model_validate(settings["camera"]), (w, h))
    ys, xs = np.mgrid[0:h, 0:w]
    sx = (2 * (xs + 0.5) / w - 1) * cam.tan_half * cam.aspect
    sy = (1 - 2 * (ys + 0.5) / h) * cam.tan_half
    d = cam.forward + sx[..., None] * cam.right + sy[..., None] * cam.up
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    b = d @ cam.eye
    disc = b * b - (cam.eye @ cam.eye - 1.0)
    return float((disc > 0).mean())


# ------------------------------------------------------------------- furnace


def test_white_furnace_diffuse_sphere_vanishes():
    assert _sphere_fraction(FURNACE) > 0.4  # the sphere really fills the picture
    img = _render(FURNACE, [(_sphere(), "solid")], spp=64)
    assert img.shape == (48, 64, 3)
    assert np.abs(img - 1.0).max() < 0.02


def test_white_furnace_with_white_ground_keeps_energy():
    # A white floor touching the sphere: many bounces, ended by Russian roulette.
    settings = dict(FURNACE, ground={"enabled": True, "height": -1.0, "albedo": [1, 1, 1],
                                     "glossy": 0.0})
    img = _render(settings, [(_sphere(), "solid")], spp=256)
    dev = np.abs(img - 1.0).max(axis=-1)
    assert abs(img.mean() - 1.0) < 0.005
    assert np.percentile(dev, 99) < 0.04


def test_dielectric_sphere_keeps_radiance():
    img = _render(FURNACE, [(_sphere(), "ice")], spp=256)
    assert abs(img.mean() - 1.0) < 0.005
    assert np.abs(img - 1.0).max() < 0.03
    assert img.max() <= 1.0 + 1e-5  # Fresnel choice keeps the weight: no path gains energy


def test_absorbing_dielectric_follows_beer_lambert():
    # Looking straight through a slab of thickness L (normal incidence): the radiance is
    # T^2 exp(-sigma L) over the multiple internal reflections, T = 1 - F.
    sigma, length, n = 4.0, 0.25, 1.31
    slab = trimesh.creation.box((4.0, length, 4.0))
    settings = dict(FURNACE, camera={"position": [0, -3, 0], "look_at": [0, 0, 0], "fov": 2.0},
                    materials={"ice": {"ior": n, "absorption": [sigma, 0.0, 2 * sigma]}})
    img = _render(settings, [(slab, "ice")], spp=256)
    f = ((n - 1) / (n + 1)) ** 2

    def expected(s):
        a = math.exp(-s * length)
        # sky behind (transmitted, with inner bounces) + sky in front (reflected paths)
        trans = (1 - f) ** 2 * a / (1 - (f * a) ** 2)
        refl = f + (1 - f) ** 2 * f * a * a / (1 - (f * a) ** 2)
        return trans + refl

    got = img.reshape(-1, 3).mean(axis=0)
    assert got == pytest.approx([expected(sigma), 1.0, expected(2 * sigma)], rel=0.01)


# ----------------------------------------------------------------------- BVH


def _check_bvh(bvh: BVH, corners, origins, dirs, min_hits: float):
    bvh.build(corners)
    ids, t = bvh.closest_hits(origins, dirs)
    ref_ids, ref_t = bvh.closest_hits_brute(origins, dirs)
    hit = ref_ids >= 0
    assert hit.mean() >= min_hits
    np.testing.assert_array_equal(ids, ref_ids)
    np.testing.assert_allclose(t[hit], ref_t[hit], rtol=1e-5)
    assert np.all(np.isinf(t[~hit]))
    # The hit point lies on the triangle reported (float64 check, independent of Taichi).
    tri = np.asarray(corners, np.float64)[ids[hit]]
    p = origins[hit] + t[hit, None] * dirs[hit]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    assert np.abs(np.einsum("ij,ij->i", p - tri[:, 0], n)).max() < 1e-4
    # The barycentrics (they interpolate the shading normals) are the hit's, in the
    # triangle, and the brute force's: a lane mix-up in the leaf test moves them.
    uv = bvh.barycentrics(origins, dirs)[hit].astype(np.float64)
    np.testing.assert_allclose(uv, bvh.barycentrics(origins, dirs, brute=True)[hit], atol=1e-4)
    assert uv.min() >= 0.0 and (uv.sum(axis=1) <= 1.0 + 1e-6).all()
    q = tri[:, 0] + uv[:, :1] * (tri[:, 1] - tri[:, 0]) + uv[:, 1:] * (tri[:, 2] - tri[:, 0])
    assert np.abs(q - p).max() < 1e-4


def test_bvh_matches_brute_force_on_triangle_soup():
    rng = np.random.default_rng(7)
    centres = rng.random((3000, 1, 3))
    corners = centres + 0.06 * rng.standard_normal((3000, 3, 3))
    origins = rng.random((2000, 3)) * 1.6 - 0.3
    dirs = rng.standard_normal((2000, 3))
    _check_bvh(BVH(capacity=16), corners, origins, dirs, min_hits=0.3)  # >= 600 hits


def test_bvh_matches_brute_force_on_sphere_mesh():
    rng = np.random.default_rng(3)
    mesh = _sphere(0.5, 4)
    o = rng.standard_normal((1500, 3))
    o *= 1.5 / np.linalg.norm(o, axis=1, keepdims=True)
    d = rng.uniform(-0.45, 0.45, (1500, 3)) - o
    bvh = BVH(capacity=4)
    _check_bvh(bvh, mesh.triangles, o, d, min_hits=0.8)
    # The same store shrinks and grows again: one triangle, then duplicates of one code.
    _check_bvh(bvh, mesh.triangles[:1], o, d, min_hits=0.0)
    _check_bvh(bvh, np.repeat(mesh.triangles[:1], 40, axis=0) + 1e-3 * rng.random((40, 3, 3)),
               o, d, min_hits=0.0)
    assert bvh.capacity >= len(mesh.faces)


def test_bvh_tree_is_consistent():
    rng = np.random.default_rng(11)
    corners = rng.random((500, 3, 3))
    bvh = BVH()
    stats = bvh.build(corners)
    tree = bvh.tree()
    m, ref, lo, hi = bvh.n_nodes, tree["ref"], tree["lo"], tree["hi"]
    # Every node but the root is the child of exactly one node, and comes after it
    # (depth first: child a right after its parent).
    counts = np.bincount(ref[ref >= 0], minlength=m)
    assert counts[0] == 0 and np.all(counts[1:] == 1)
    assert np.all(ref[:, 0][ref[:, 0] >= 0] == np.flatnonzero(ref[:, 0] >= 0) + 1)
    assert np.all(ref[ref >= 0] > np.nonzero(ref >= 0)[0])
    # The leaves cover every triangle once, with at most leaf_max each.
    leaf = ref < 0
    covered = np.concatenate([np.arange(f, f + c) for f, c in zip(tree["first"][leaf],
                                                                  tree["count"][leaf])])
    np.testing.assert_array_equal(np.sort(covered), np.arange(500))
    assert 1 <= tree["count"][leaf].min() and tree["count"][leaf].max() <= bvh.leaf_max
    # A child's box holds its triangles (leaf) or both boxes of its record (node).
    tri = np.asarray(corners, np.float32)[bvh.tri_id.to_numpy()[:500]]
    for k, side in zip(*np.nonzero(leaf)):
        f, c = tree["first"][k, side], tree["count"][k, side]
        pts = tri[f:f + c].reshape(-1, 3)
        assert np.all(pts >= lo[k, side]) and np.all(pts <= hi[k, side])
    for k, side in zip(*np.nonzero(~leaf)):
        r = ref[k, side]
        assert np.all(lo[r] >= lo[k, side]) and np.all(hi[r] <= hi[k, side])
    # The root's children together hold everything.
    np.testing.assert_allclose(lo[0].min(axis=0), corners.reshape(-1, 3).min(axis=0), atol=1e-6)
    np.testing.assert_allclose(hi[0].max(axis=0), corners.reshape(-1, 3).max(axis=0), atol=1e-6)
    assert stats.n_triangles == 500 and stats.total_ms > 0 and stats.n_nodes == m
    assert 6 <= bvh.depth < 64  # log2(500 / 8) <= levels < traversal stack size


@pytest.mark.parametrize("which", ["soup", "sphere"])
def test_bvh_wide_tree_is_a_collapse_of_the_binary_one(which):
    rng = np.random.default_rng(13)
    if which == "soup":
        corners = rng.random((700, 3, 3))
    else:
        corners = _sphere(0.5, 4).triangles
    bvh = BVH()
    bvh.build(corners)
    b, w = bvh.tree(), bvh.wide_tree()
    ref, used = w["ref"], w["used"]
    # Every wide node but the root is the child of exactly one lane, numbered after it.
    inner = used & (ref >= 0)
    counts = np.bincount(ref[inner], minlength=bvh.n_wide)
    assert counts[0] == 0 and np.all(counts[1:] == 1)
    assert np.all(ref[inner] > np.nonzero(inner)[0])
    # The leaves are exactly the binary tree's, each once as one block: its triangles
    # in the first lanes, the spare lanes repeating its first triangle; so every
    # triangle is reachable, and the block rows are the triangle store's numbers.
    leaf_lane = used & (ref < 0)
    blocks = ~ref[leaf_lane]
    np.testing.assert_array_equal(np.sort(blocks), np.arange(bvh.n_blocks))
    bl = b["ref"] < 0
    first, count = b["first"][bl], b["count"][bl]
    assert len(first) == bvh.n_blocks
    lanes = w["block_tri"][np.searchsorted(np.sort(first), first)]
    expect = first[:, None] + np.where(np.arange(8) < count[:, None], np.arange(8), 0)
    np.testing.assert_array_equal(lanes, expect)
    tri = bvh.tri.to_numpy()[:bvh.n]
    np.testing.assert_array_equal(w["block_rows"], tri[w["block_tri"]].transpose(0, 2, 3, 1)
                                  .reshape(-1, 9, 8))
    # A leaf lane's box holds its block's corners.
    for k, j in zip(*np.nonzero(leaf_lane)):
        t = tri[w["block_tri"][~ref[k, j]]]
        pts = np.concatenate([t[:, 0], t[:, 0] + t[:, 1], t[:, 0] + t[:, 2]])
        assert np.all(pts >= w["lo"][k, j] - 1e-6) and np.all(pts <= w["hi"][k, j] + 1e-6)
    # A lane's box holds every used box of the node it points at.
    for k, j in zip(*np.nonzero(inner)):
        r = ref[k, j]
        assert np.all(w["lo"][r][used[r]] >= w["lo"][k, j]) and np.all(w["hi"][r][used[r]] <= w["hi"][k, j])
    # Wide: at most half the binary nodes, over 3 lanes a node (no collapse: all of
    # them, 2 lanes; measured: soup 36 of 129 nodes, 4.6 lanes; sphere 396 of 863,
    # 3.2 lanes), the root full.
    assert bvh.n_wide <= bvh.n_nodes / 2
    assert used.sum(axis=1).mean() >= 3.0 and used[0].all()
    # The root's lanes together, and its own box (tested first by every walk), bound
    # every corner; each node's own box is the union of its lanes.
    for lo, hi in ((w["lo"][0][used[0]].min(axis=0), w["hi"][0][used[0]].max(axis=0)),
                   (w["own_lo"][0], w["own_hi"][0])):
        np.testing.assert_allclose(lo, corners.reshape(-1, 3).min(axis=0), atol=1e-6)
        np.testing.assert_allclose(hi, corners.reshape(-1, 3).max(axis=0), atol=1e-6)
    for k in range(bvh.n_wide):
        np.testing.assert_array_equal(w["own_lo"][k], w["lo"][k][used[k]].min(axis=0))
        np.testing.assert_array_equal(w["own_hi"][k], w["hi"][k][used[k]].max(axis=0))


def test_bvh_inconsistent_records_are_a_backend_error():
    """A tree whose nodes were lost (as the Vulkan backend's build did on a 20 480-
    triangle sphere) stops with BackendUnavailable, not an IndexError or a picture
    without the objects."""
    from icemelt.runtime import BackendUnavailable

    bvh = BVH()
    leaf = lambda first, count: ~((first << 3) + count - 1)  # noqa: E731
    good_a = np.array([1, leaf(0, 2)])
    good_b = np.array([2, leaf(2, 1)])
    bvh._check_records(np.array([1, leaf(0, 2), leaf(3, 1)]), np.array([2, leaf(2, 1), leaf(4, 2)]), 6)
    for a, b, n in ((good_a, good_b, 3),                                   # a node lost
                    (np.array([1, 1]), np.array([leaf(0, 1), leaf(1, 1)]), 2),  # one twice
                    (np.array([1, leaf(0, 2)]), np.array([leaf(2, 1), leaf(3, 1)]), 5)):  # 4 of 5
        with pytest.raises(BackendUnavailable, match="inconsistent tree"):
            bvh._check_records(a, b, n)


def test_bvh_any_hit_matches_brute_force():
    rng = np.random.default_rng(5)
    corners = rng.random((800, 1, 3)) + 0.05 * rng.standard_normal((800, 3, 3))
    origins = rng.random((3000, 3)) * 1.6 - 0.3
    dirs = rng.standard_normal((3000, 3))
    bvh = BVH()
    bvh.build(corners)
    for t_max in (0.05, 0.3, np.inf):
        got = bvh.any_hits(origins, dirs, t_max)
        np.testing.assert_array_equal(got, bvh.any_hits(origins, dirs, t_max, brute=True))
        _, t = bvh.closest_hits_brute(origins, dirs)
        np.testing.assert_array_equal(got, t < t_max)
    assert 0.1 < bvh.any_hits(origins, dirs, 0.3).mean() < 0.9


def test_polynomial_cosine_and_sine_of_a_turn():
    """cos_sin_turn (the sampling routines' libm-free cos and sin of 2 pi u) against
    numpy over [0, 1), quarter-turn boundaries included: a wrong quadrant or a
    truncated polynomial would miss by far more than f32 rounding."""
    from icemelt.render.pathtracer.sampling import cos_sin_turn

    u = np.concatenate([np.linspace(0.0, 1.0, 4001, endpoint=False, dtype=np.float32),
                        np.float32([0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 0.999999])])
    out = np.zeros((len(u), 2), np.float32)

    @ti.kernel
    def k(u: ti.types.ndarray(), out: ti.types.ndarray()):
        for i in range(u.shape[0]):
            c, s = cos_sin_turn(u[i])
            out[i, 0] = c
            out[i, 1] = s

    k(u, out)
    phi = 2.0 * np.pi * u.astype(np.float64)
    assert np.abs(out[:, 0] - np.cos(phi)).max() < 1e-6
    assert np.abs(out[:, 1] - np.sin(phi)).max() < 1e-6


def test_kernels_compile_once_for_any_triangle_count_and_resolution():
    from icemelt.render.pathtracer import bvh as bvh_mod, integrator

    kernels = [integrator._trace, bvh_mod._prepare, bvh_mod._split_level, bvh_mod._gather]
    if not all(hasattr(getattr(k, "_primal", None), "compiled_kernels") for k in kernels):
        pytest.skip("this Taichi version does not expose compiled_kernels")
    for res, sub, kind in (((16, 12), 1, "ice"), ((20, 10), 4, "water"), ((8, 8), 2, "solid")):
        pt = PathTracer(Render.model_validate({"resolution": list(res)}), bounds=UNIT_BOX)
        pt.set_meshes([(_sphere(0.5, sub), kind)])
        pt.render(2)
    assert [len(k._primal.compiled_kernels) for k in kernels] == [1, 1, 1, 1]


def test_rows_spread_over_threads_give_the_same_picture():
    """The kernel loops over rows in the order j * step mod height (so each CPU thread's
    contiguous share of the loop covers the whole image); every pixel must still get
    its own samples: the picture equals the one traced in plain row order."""
    from icemelt.render.pathtracer.integrator import row_order_step

    for h in (1, 2, 3, 4, 9, 12, 270, 540, 1080):
        step = row_order_step(h)
        assert sorted((j * step) % h for j in range(h)) == list(range(h))
        assert h <= 2 or abs(step - 0.618 * h) < 0.05 * h + 2
    settings = {"resolution": [23, 12], "sun": {"intensity": 3.0}}
    pt = PathTracer(Render.model_validate(settings), bounds=UNIT_BOX)
    assert pt._row_step == 7
    pt.set_meshes([(_sphere(0.6, 2), "ice")])
    spread = pt.render(4)
    pt._row_step = 1
    plain = pt.render(4)
    assert spread.std() > 0.05
    np.testing.assert_array_equal(spread, plain)


def test_paths_side_by_side_give_the_picture_of_one_at_a_time(monkeypatch):
    """On the CPU the kernel traces a pixel's samples two at a time (their closest hits
    walked together); with an odd sample count the last path runs alone. Each path
    keeps its own sampler, so the picture, albedo and normal must be those of the
    one-path-at-a-time kernel the GPU backends use (to rounding)."""
    from icemelt.render.pathtracer import integrator

    settings = {"resolution": [24, 14], "sun": {"intensity": 3.0}, "max_depth": 6}
    pt = PathTracer(Render.model_validate(settings), bounds=UNIT_BOX)
    pt.set_meshes([(_sphere(0.6, 2), "ice"), (trimesh.creation.box((2.0, 2.0, 0.2)), "water")])
    assert integrator._side_by_side()
    pair = pt.render(5), *pt.features()
    monkeypatch.setattr(integrator, "_side_by_side", lambda: False)
    single = pt.render(5), *pt.features()
    assert pair[0].std() > 0.05 and np.abs(pair[2]).sum() > 0
    for a, b in zip(pair, single):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-5)


# --------------------------------------------------------------- tone mapping


def test_tone_curves_black_monotonic_and_saturating():
    x = np.concatenate([[0.0], np.logspace(-6, 4, 2000)])
    for curve in (aces, filmic):
        y = curve(x)
        assert y[0] == 0.0
        assert np.all(np.diff(y) >= 0)
        assert np.all(np.diff(y[x < 5.0]) > 0)  # strictly increasing below saturation
        assert y[-1] == pytest.approx(1.0, abs=1e-3)
    assert aces(np.array(1.0)) == pytest.approx(2.54 / 3.16)  # (2.51+0.03)/(2.43+0.59+0.14)
    assert filmic(np.array(11.2 / 2.0)) == pytest.approx(1.0)   # the white point
    # exposure in stops scales the input
    assert tone_map(np.array(0.3), "aces", exposure=1.0) == pytest.approx(aces(np.array(0.6)))
    assert np.all(to_srgb8(np.zeros((4, 4, 3))) == 0)
    assert np.all(to_srgb8(np.full((2, 2, 3), 1e6), "filmic") == 255)
    with pytest.raises(ValueError):
        tone_map(np.zeros(3), "reinhard")


def test_srgb_encoding_at_known_points():
    lin = np.array([0.0, 0.0031308, 0.18, 0.5, 1.0, 2.0])
    enc = srgb_encode(lin)
    np.testing.assert_allclose(enc, [0.0, 0.0404500, 0.4613561, 0.7353570, 1.0, 1.0], atol=2e-6)
    assert srgb_encode(np.array(0.001)) == pytest.approx(0.01292)
    np.testing.assert_allclose(srgb_decode(enc[:5]), lin[:5], atol=1e-6)
    assert srgb_decode(np.array(188 / 255)) == pytest.approx(0.5029, abs=1e-4)


# ------------------------------------------------------------- sky, camera, schema


def _write_rgbe(path: Path, img: np.ndarray) -> None:
    """Flat (not run-length encoded) Radiance file, written independently of the reader."""
    h, w, _ = img.shape
    m = img.max(axis=-1)
    mant, exp = np.frexp(m)
    scale = np.where(m > 1e-32, mant * 256.0 / np.maximum(m, 1e-32), 0.0)
    rgbe = np.zeros((h, w, 4), np.uint8)
    rgbe[..., :3] = np.floor(img * scale[..., None]).astype(np.uint8)
    rgbe[..., 3] = np.where(m > 1e-32, exp + 128, 0)
    path.write_bytes(b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n" +
                     f"-Y {h} +X {w}\n".encode() + rgbe.tobytes())


def test_radiance_hdr_reader_round_trip(tmp_path):
    img = np.array([[[1.0, 0.5, 0.25], [4.0, 2.0, 0.0]], [[0.0, 0.0, 0.0], [100.0, 10.0, 1.0]]])
    _write_rgbe(tmp_path / "sky.hdr", img)
    got = read_radiance_hdr(tmp_path / "sky.hdr")
    assert got.shape == (2, 2, 3)
    np.testing.assert_allclose(got, img, rtol=1 / 128, atol=1e-6)


def test_image_sky_lights_a_sphere_like_a_uniform_one(tmp_path):
    # A constant sky image must give the same furnace result as a uniform sky.
    _write_rgbe(tmp_path / "grey.hdr", np.full((8, 16, 3), 0.5))
    loaded = scene_from_dict({"render": dict(FURNACE, sky={"type": "image", "path": "grey.hdr",
                                                            "intensity": 2.0})},
                             base_dir=tmp_path)
    pt = PathTracer(loaded.scene.render, bounds=UNIT_BOX, resolve=loaded.resolve)
    pt.set_meshes([(_sphere(), "solid")])
    img = pt.render(16)
    assert np.abs(img - 1.0).max() < 0.02


def test_default_camera_frames_the_domain():
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([1.6, 0.6, 0.8])
    cam = camera_frame(Camera(), (96, 54), lo, hi)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    rel = corners - cam.eye
    depth = rel @ cam.forward
    assert np.all(depth > 0)
    sx = (rel @ cam.right) / depth / (cam.tan_half * cam.aspect)
    sy = (rel @ cam.up) / depth / cam.tan_half
    assert np.all(np.abs(sx) < 1) and np.all(np.abs(sy) < 1)
    assert max(np.abs(sx).max(), np.abs(sy).max()) > 0.5  # not a speck in the middle


def test_render_schema_defaults_and_errors():
    r = scene_from_dict({}).scene.render
    assert r.mode == "none" and tuple(r.resolution) == (960, 540) and r.spp == 64
    assert r.materials.ice.ior == 1.31 and r.materials.water.ior == 1.33
    bad = [{"ground": {"albedo": [0.99, 0.5, 0.5], "glossy": 0.1}},
           {"materials": {"solid": {"diffuse": [0.8, 0.8, 0.8], "glossy": [0.3, 0, 0]}}},
           {"sky": {"type": "image"}}, {"resolution": [0, 10]}, {"tone_mapping": "reinhard"},
           {"camera": {"position": [0, 0, 1], "look_at": [0, 0, 0]}},  # up parallel
           {"mode": "fast"}, {"sun": {"direction": [0, 0, 0]}}, {"spp": 1.5}]
    for render in bad:
        with pytest.raises(SceneError):
            scene_from_dict({"render": render})


# --------------------------------------------------------------- reference picture


REFERENCE = {
    "resolution": [96, 72], "spp": 32, "max_depth": 12,
    "camera": {"position": [0.7, -0.9, 0.55], "look_at": [0.0, 0.0, 0.06]},
    "ground": {"height": 0.0},
}
#: Computed once from the picture (checked by eye at 480 x 360: grey floor, a clear
#: water slab with blue edges, an ice cube standing in it, its shadow falling to the
#: front right). "bright" is the fraction of pixels with mean sRGB value above 180.
REFERENCE_STATS = {"mean": 175.0, "rgb": (168.3, 173.0, 183.6), "bright": 0.456}


def test_reference_scene_statistics(tmp_path):
    cube = trimesh.creation.box((0.16, 0.16, 0.16))
    cube.apply_translation((0.05, 0.0, 0.11))
    slab = trimesh.creation.box((0.6, 0.5, 0.06))
    slab.apply_translation((0.0, 0.0, 0.03))
    pt = PathTracer(Render.model_validate(REFERENCE), bounds=((-0.4, -0.4, 0.0), (0.4, 0.4, 0.4)))
    stats = pt.set_meshes([(cube, "ice"), (slab, "water")])
    assert stats.n_triangles == 24
    px = pt.to_srgb8(pt.render())
    from icemelt.render import write_png

    write_png(tmp_path / "reference.png", px)  # kept by pytest for a look
    lum = px.astype(np.float64).mean(axis=-1)
    got = {"mean": px.mean(), "rgb": px.reshape(-1, 3).mean(axis=0), "bright": (lum > 180).mean()}
    assert got["mean"] == pytest.approx(REFERENCE_STATS["mean"], abs=2.0)
    np.testing.assert_allclose(got["rgb"], REFERENCE_STATS["rgb"], atol=2.0)
    assert got["bright"] == pytest.approx(REFERENCE_STATS["bright"], abs=0.03)
    assert got["rgb"][2] > got["rgb"][0] + 8  # water and sky tint the picture blue
    # Seen through the water slab the floor is darker and bluer than the open floor.
    floor = px[60:70, 2:20].reshape(-1, 3).astype(np.float64).mean(axis=0)
    pool = px[38:46, 30:60].reshape(-1, 3).astype(np.float64).mean(axis=0)
    assert pool.mean() < floor.mean() - 50
    assert pool[2] - pool[0] > floor[2] - floor[0] + 8


# ---------------------------------------------------------------------- CLI

TINY = (TINY_ICE.replace("frames: 2", "frames: 5")
        .replace("render: {mode: path, resolution: [32, 24], spp: 2}",
                 "render: {resolution: [64, 48], spp: 4}"))


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("icemelt: error: "), err
    return lines[0]


def test_cli_run_render_path_then_render_again(tmp_path, capsys):
    import imageio.v3 as iio

    scene = tmp_path / "tiny.yaml"
    scene.write_text(TINY)
    out = tmp_path / "out"
    rc = cli.main(["run", str(scene), "--frames", "2", "--out", str(out), "--render", "path",
                   "--export", "npz,obj,mesh-ply", "--quiet"])
    assert rc == 0, capsys.readouterr().err
    run = out / "tiny"
    pngs = sorted(p.name for p in (run / "frames").iterdir())
    assert pngs == ["00000.png", "00001.png", "00002.png"]
    first = iio.imread(run / "frames" / "00000.png")
    assert first.shape == (48, 64, 3) and first.dtype == np.uint8
    assert (run / "video.mp4").stat().st_size > 0
    assert "mode: path" in (run / "scene.yaml").read_text()
    assert [r["picture"] for r in read_log(run / "log.jsonl")] == [
        {"file": f"frames/0000{f}.png", "mode": "path", "denoised": True} for f in (1, 2)]
    for kind in ("ice", "water"):
        for fmt in ("ply", "obj"):
            mesh = trimesh.load(run / "meshes" / f"{kind}_00002.{fmt}", force="mesh")
            assert len(mesh.faces) > 0
    capsys.readouterr()

    rc = cli.main(["render", str(run), "--spp", "2", "--resolution", "32", "24"])
    assert rc == 0, capsys.readouterr().err
    assert "rendered 3 frames (path)" in capsys.readouterr().out
    again = iio.imread(run / "frames" / "00002.png")
    assert again.shape == (24, 32, 3)

    # A new run (--overwrite) without pictures removes the old ones, so the folder never
    # mixes runs.
    rc = cli.main(["run", str(scene), "--frames", "1", "--out", str(out), "--quiet", "--overwrite"])
    assert rc == 0
    assert not (run / "video.mp4").exists()
    assert not any((run / "frames").iterdir()) and not any((run / "meshes").iterdir())


def test_cli_render_bad_run_dir_exits_2(tmp_path, capsys):
    assert cli.main(["render", str(tmp_path / "missing")]) == 2
    assert "not a run folder" in _one_error_line(capsys)
    (tmp_path / "empty").mkdir()
    assert cli.main(["render", str(tmp_path / "empty")]) == 2
    assert "no scene.yaml" in _one_error_line(capsys)
    (tmp_path / "noframes").mkdir()
    (tmp_path / "noframes" / "scene.yaml").write_text("name: x\n")
    assert cli.main(["render", str(tmp_path / "noframes")]) == 2
    assert "particles/NNNNN.npz" in _one_error_line(capsys)
    assert cli.main(["render", str(tmp_path), "--mode", "fast"]) == 2
    _one_error_line(capsys)
    assert cli.main(["run", "x.yaml", "--export", "stl"]) == 2
    assert "unknown format 'stl'" in _one_error_line(capsys)
    # A sky image that is not there stops the run before it simulates or writes anything.
    scene = tmp_path / "sky.yaml"
    scene.write_text(TINY.replace("render: {resolution: [64, 48], spp: 4}",
                                  "render: {sky: {type: image, path: nope.hdr}}"))
    assert cli.main(["run", str(scene), "--render", "path", "--out", str(tmp_path / "o"), "-q"]) == 2
    assert "nope.hdr" in _one_error_line(capsys) and not (tmp_path / "o").exists()


def test_cli_run_ends_with_the_video_and_how_to_render_again(tmp_path, capsys):
    scene = tmp_path / "tiny.yaml"
    scene.write_text(TINY.replace("render: {resolution: [64, 48], spp: 4}",
                                  "render: {mode: path, resolution: [32, 24], spp: 2}"))
    out = tmp_path / "out"
    assert cli.main(["run", str(scene), "--frames", "2", "--out", str(out), "-q"]) == 0
    lines = capsys.readouterr().out.splitlines()
    run = out / "tiny"
    assert "simulate" in lines[0] and "pictures and files" in lines[0]
    assert lines[-1] == (f"video: {run / 'video.mp4'}; full quality: icemelt render {run} "
                         "--resolution 960 540 --spp 64")
    assert (run / "video.mp4").stat().st_size > 0
    assert cli.main(["run", str(scene), "--frames", "1", "--out", str(out), "-q",
                     "--render", "none", "--overwrite"]) == 0
    assert capsys.readouterr().out.splitlines()[-1].startswith(
        f"no pictures (--render none); make them with: icemelt render {run} ")


def test_default_scene_renders_a_denoised_preview():
    from icemelt.scene import load_scene

    r = load_scene(cli.default_scene()).scene.render
    assert r.mode == "path" and r.denoise and r.spp <= 8
    assert r.resolution[0] * r.resolution[1] <= 640 * 360
