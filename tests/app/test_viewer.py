"""The GGUI viewer (icemelt.app.viewer) and ``icemelt view``.

Window tests draw offscreen through lavapipe and skip with the probe's reason where
no Vulkan device exists (icemelt.render.raster.vulkan_available, as test_raster).
"""
from __future__ import annotations


import imageio.v3 as iio
import numpy as np
import pytest

from icemelt.app import cli
from icemelt.app.viewer import COLOR_MODES, OrbitCamera, display_available, particle_colors
from icemelt.scene import load_scene
from icemelt.core.state import KIND_AIR, KIND_ICE, KIND_WATER
from optional import skip_unless_required

SCENE = """\
name: warm
domain: {lo: [0, 0, 0], hi: [0.2, 0.2, 0.2], wall_temperature: 30.0}
spacing: 0.04
time: {frames: 4, fps: 30}
heat: {melt_speedup: 10000.0}
air: {enabled: true, temperature: 30.0}
objects:
  - {kind: ice, primitive: {type: box, size: [0.08, 0.08, 0.08]}, position: [0.1, 0.1, 0.06],
     temperature: -5.0}
water_blocks:
  - {lo: [0, 0, 0], hi: [0.2, 0.2, 0.04], temperature: 20}
emitters:
  - {region: {type: sphere, center: [0.1, 0.1, 0.16], radius: 0.04}, temperature: 80}
"""


@pytest.fixture(scope="module")
def vulkan():
    from icemelt.render.raster import vulkan_available

    ok, why = vulkan_available()
    if not ok:
        skip_unless_required("vulkan", why)


def _scene(tmp_path):
    p = tmp_path / "warm.yaml"
    p.write_text(SCENE)
    return p


def test_display_detection():
    assert not display_available({}, "linux")
    assert display_available({"DISPLAY": ":0"}, "linux")
    assert display_available({"WAYLAND_DISPLAY": "wayland-0"}, "linux")
    assert display_available({}, "darwin")


def test_orbit_camera_keeps_distance_and_target():
    cam = OrbitCamera(eye=(1.0, 0.0, 0.0), target=(0.0, 0.0, 0.0), fov=40)
    np.testing.assert_allclose(cam.eye, (1, 0, 0), atol=1e-12)
    cam.orbit(0.5, 0.0)  # half a window = 90 degrees about z
    np.testing.assert_allclose(cam.eye, (0, -1, 0), atol=1e-12)
    cam.orbit(0.0, -10.0)  # pitch clamps short of the pole
    assert cam.eye[2] < 1.0 and abs(np.linalg.norm(cam.eye) - 1.0) < 1e-12
    cam.zoom(0.5)
    assert cam.distance == pytest.approx(0.5)
    before = cam.eye - cam.target
    cam.pan(0.1, 0.0)
    np.testing.assert_allclose(cam.eye - cam.target, before, atol=1e-12)  # pan keeps the view
    assert np.linalg.norm(cam.target) > 0


def test_particle_colours_per_mode():
    kind = np.array([KIND_WATER, KIND_ICE, KIND_AIR])
    T = np.array([-10.0, 15.0, 40.0])
    v = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], float)
    c = particle_colors("kind", kind, T, v)
    assert c.shape == (3, 3) and not np.allclose(c[0], c[1])
    t = particle_colors("temperature", kind, T, v)
    assert t[0, 2] > t[0, 0] and t[2, 0] > t[2, 2]  # cold blue, hot red
    s = particle_colors("speed", kind, T, v)
    np.testing.assert_allclose(s[2], t[2])  # fastest = top of the scale
    with pytest.raises(ValueError):
        particle_colors("pink", kind, T, v)


def test_keys_pause_step_reset_colour_emitters(tmp_path, vulkan):
    from icemelt.app.viewer import Viewer

    v = Viewer(load_scene(_scene(tmp_path)), (160, 90), show_window=False)
    try:
        x0 = v.sim.particles.state.x.to_numpy()
        v.press(" ")
        assert v.paused
        v.press("n")
        assert v.paused and v.sim.frame == 1 and v.steps_per_s > 0
        for mode in COLOR_MODES[1:] + COLOR_MODES[:1]:
            v.press("c")
            assert v.color_mode == mode
        p0 = v.emitter_position()
        v.press("Right")
        v.press("Up")
        np.testing.assert_allclose(v.emitter_position() - p0, (0.04, 0.04, 0), atol=1e-6)
        v.press("e")
        assert not v.emitters_on and not v.sim.emitters.enabled   # the stage skips them
        v.press("m")
        assert v.surfaces
        v.draw()  # surfaces drawn from marching cubes
        v.press("r")
        assert v.sim.frame == 0 and v.sim.time == 0 and v.emitters_on
        np.testing.assert_array_equal(v.sim.particles.state.x.to_numpy(), x0)
        np.testing.assert_allclose(v.emitter_position(), p0, atol=1e-7)
        lines = v.panel_lines()
        assert lines[0].startswith("t = 0.0000 s") and "melted" in lines[3]
    finally:
        v.close()


def test_view_offscreen_writes_pictures(tmp_path, capsys, vulkan):
    out = tmp_path / "pics"
    assert cli.main(["view", str(_scene(tmp_path)), "--offscreen", "--frames", "2", "--out",
                     str(out), "--resolution", "200", "120"]) == 0
    assert "3 pictures" in capsys.readouterr().out
    names = sorted(p.name for p in out.iterdir())
    assert names == ["view_00000.png", "view_00001.png", "view_00002.png"]
    img = iio.imread(out / names[-1])
    assert img.shape == (120, 200, 3)
    bg = np.array([26, 26, 31])  # (0.1, 0.1, 0.12) sRGB-ish background
    assert (np.abs(img.astype(int) - bg).sum(-1) > 60).mean() > 0.01  # something is drawn


def test_view_without_display_exits_2(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    assert cli.main(["view", str(_scene(tmp_path))]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and err.startswith("icemelt: error: icemelt view needs a "
                                                         "window and finds no display")
    assert "icemelt run --render raster" in err


def test_view_frames_need_offscreen(tmp_path, capsys):
    assert cli.main(["view", str(_scene(tmp_path)), "--frames", "2"]) == 2
    assert "--offscreen" in capsys.readouterr().err
