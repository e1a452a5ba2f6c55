"""The USD stage of a run (``--export usd``, ``icemelt export --format usd``), read
back with ``usd-core``: every time sample against the run's meshes and particles."""
from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import trimesh

from icemelt.app import cli
from interop_scene import SCENE

pxr = pytest.importorskip("pxr", reason="usd-core is not installed (pip install 'icemelt[usd]')")
from pxr import Sdf, Usd, UsdGeom, UsdLux, UsdShade  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]



def _run(tmp_path, *extra, export="npz,usd,mesh-ply") -> Path:
    scene = tmp_path / "interop.yaml"
    scene.write_text(SCENE)
    rc = cli.main(["run", str(scene), "--out", str(tmp_path / "out"), "--export", export,
                   "--quiet", *extra])
    assert rc == 0
    return tmp_path / "out" / "interop"


def _fresh_stage(path) -> Usd.Stage:
    """The stage as it is on disk, not a layer this process still holds open."""
    return Usd.Stage.Open(Sdf.Layer.OpenAsAnonymous(str(path)))


def _npz(run, frame):
    with np.load(run / "particles" / f"{frame:05d}.npz") as d:
        return {k: d[k] for k in d.files}


def _check_frame(stage, run, frame):
    t = Usd.TimeCode(frame)
    for kind in ("ice", "water"):
        mesh = UsdGeom.Mesh.Get(stage, f"/interop/{kind}")
        ref = trimesh.load(run / "meshes" / f"{kind}_{frame:05d}.ply", process=False)
        pts = np.asarray(mesh.GetPointsAttr().Get(t))
        assert pts.shape == ref.vertices.shape and len(pts) > 0
        np.testing.assert_array_equal(pts, ref.vertices.astype(np.float32))
        np.testing.assert_array_equal(np.asarray(mesh.GetFaceVertexIndicesAttr().Get(t)),
                                      ref.faces.reshape(-1))
        assert set(np.asarray(mesh.GetFaceVertexCountsAttr().Get(t))) == {3}
        normals = np.asarray(mesh.GetNormalsAttr().Get(t))
        assert normals.shape == pts.shape
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
        ext = np.asarray(mesh.GetExtentAttr().Get(t))
        np.testing.assert_allclose(ext, [pts.min(0), pts.max(0)])
    d = _npz(run, frame)
    pts = UsdGeom.Points.Get(stage, "/interop/particles")
    np.testing.assert_array_equal(np.asarray(pts.GetPointsAttr().Get(t)), d["x"])
    pv = UsdGeom.PrimvarsAPI(pts)
    np.testing.assert_array_equal(np.asarray(pv.GetPrimvar("temperature").Get(t)), d["T"])
    np.testing.assert_array_equal(np.asarray(pv.GetPrimvar("kind").Get(t)), d["kind"])
    np.testing.assert_array_equal(np.asarray(pv.GetPrimvar("velocity").Get(t)), d["v"])


def test_run_stage_holds_every_frame_as_written(tmp_path):
    run = _run(tmp_path)
    stage = _fresh_stage(run / "run.usdc")
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == 30.0
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0.0, 3.0)
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/interop")
    for prim in ("ice", "water", "particles"):
        attr = stage.GetPrimAtPath(f"/interop/{prim}").GetAttribute("points")
        assert attr.GetTimeSamples() == [0.0, 1.0, 2.0, 3.0]
    for frame in range(4):
        _check_frame(stage, run, frame)
    water = UsdGeom.Mesh.Get(stage, "/interop/water").GetPointsAttr()
    assert not np.array_equal(np.asarray(water.Get(0)), np.asarray(water.Get(3)))  # it moves

    # the solid is static, where the scene puts it
    block = UsdGeom.Mesh.Get(stage, "/interop/solids/block")
    assert block.GetPointsAttr().GetNumTimeSamples() == 0
    np.testing.assert_allclose(np.asarray(block.GetExtentAttr().Get()),
                               [[0.155, 0.04, 0.01], [0.245, 0.16, 0.07]], atol=1e-6)
    widths = UsdGeom.Points.Get(stage, "/interop/particles").GetWidthsAttr().Get()
    assert list(widths) == [pytest.approx(0.03)]

    # materials: transmissive ice and water with their IOR
    for kind, ior in (("ice", 1.31), ("water", 1.33)):
        mat, _ = UsdShade.MaterialBindingAPI(stage.GetPrimAtPath(f"/interop/{kind}")).ComputeBoundMaterial()
        shader = UsdShade.Shader(stage.GetPrimAtPath(f"{mat.GetPath()}/preview"))
        assert shader.GetInput("ior").Get() == pytest.approx(ior)
        assert shader.GetInput("opacity").Get() < 1

    # the camera's vertical field of view is render.camera.fov (40 degrees)
    cam = UsdGeom.Camera.Get(stage, "/interop/camera").GetCamera(Usd.TimeCode.Default())
    fov = math.degrees(2 * math.atan(0.5 * cam.verticalAperture / cam.focalLength))
    assert fov == pytest.approx(40.0, abs=1e-4)
    assert cam.verticalAperture == pytest.approx(0.24)  # tenths of a metre: 24 mm
    assert cam.horizontalAperture / cam.verticalAperture == pytest.approx(960 / 540)
    # the sun shines along -direction of render.sun.direction
    sun = UsdLux.DistantLight.Get(stage, "/interop/sun")
    m = np.asarray(UsdGeom.Xformable(sun).ComputeLocalToWorldTransform(Usd.TimeCode.Default()))
    toward = np.array([-0.60, 0.35, 0.72]) / np.linalg.norm([-0.60, 0.35, 0.72])
    np.testing.assert_allclose(m[2, :3], toward, atol=1e-9)  # local +z towards the sun
    dome = UsdLux.DomeLight.Get(stage, "/interop/sky")
    assert (run / dome.GetTextureFileAttr().Get().path).is_file()


def test_export_command_makes_the_same_stage(tmp_path, capsys):
    run = _run(tmp_path)
    ran = tmp_path / "ran.usdc"
    shutil.move(run / "run.usdc", ran)
    rc = cli.main(["export", str(run), "--format", "usd"])
    assert rc == 0, capsys.readouterr().err
    assert "exported 4 frames" in capsys.readouterr().out
    a, b = _fresh_stage(ran), _fresh_stage(run / "run.usdc")
    paths = [p.GetPath() for p in a.Traverse()]
    assert paths == [p.GetPath() for p in b.Traverse()]
    n_samples = 0
    for path in paths:
        for attr in a.GetPrimAtPath(path).GetAttributes():
            other = b.GetPrimAtPath(path).GetAttribute(attr.GetName())
            assert attr.GetTimeSamples() == other.GetTimeSamples(), attr.GetPath()
            for t in attr.GetTimeSamples():
                assert attr.Get(t) == other.Get(t), (attr.GetPath(), t)
                n_samples += 1
    assert n_samples >= 4 * 10


def test_resume_appends_after_the_checkpoint(tmp_path):
    run = _run(tmp_path, "--frames", "2")
    before = _fresh_stage(run / "run.usdc")
    ice_before = {t: np.asarray(UsdGeom.Mesh.Get(before, "/interop/ice").GetPointsAttr().Get(t))
                  for t in (0, 1, 2)}
    assert cli.main(["run", "--resume", str(run), "--frames", "4", "--quiet"]) == 0
    stage = _fresh_stage(run / "run.usdc")
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0.0, 4.0)
    ice = UsdGeom.Mesh.Get(stage, "/interop/ice").GetPointsAttr()
    assert ice.GetTimeSamples() == [0.0, 1.0, 2.0, 3.0, 4.0]
    for t, pts in ice_before.items():
        np.testing.assert_array_equal(np.asarray(ice.Get(t)), pts)
    for frame in range(5):
        _check_frame(stage, run, frame)


def _frame_arrays(n, shift):
    x = np.zeros((n, 3), np.float32)
    x[:, 0] = np.arange(n) + shift
    return {"x": x, "v": np.full((n, 3), shift, np.float32), "T": np.full(n, shift, np.float32),
            "kind": np.zeros(n, np.int32), "obj": np.zeros(n, np.int32)}


def _surfaces(shift):
    box = trimesh.creation.box(extents=(1, 1, 1))
    box.apply_translation((shift, 0, 0))
    return {"ice": box, "water": trimesh.Trimesh()}


def _loaded(tmp_path):
    from icemelt.scene import load_scene

    scene = tmp_path / "interop.yaml"
    scene.write_text(SCENE)
    return load_scene(scene)


def test_writer_reopened_drops_later_samples_and_appends(tmp_path):
    from icemelt.export.usd import UsdStageWriter

    loaded = _loaded(tmp_path)
    w = UsdStageWriter(tmp_path / "run", loaded)
    for f in range(4):
        w.write_frame(f, _frame_arrays(5, f), _surfaces(f))
    del w
    w = UsdStageWriter(tmp_path / "run", loaded, resume_frame=1)
    stage = _fresh_stage(tmp_path / "run" / "run.usdc")  # reopened: frames 2, 3 are gone
    pts = stage.GetPrimAtPath("/interop/particles").GetAttribute("points")
    assert pts.GetTimeSamples() == [0.0, 1.0]
    assert stage.GetEndTimeCode() == 1.0
    w.write_frame(2, _frame_arrays(3, 20), _surfaces(20))
    stage = _fresh_stage(tmp_path / "run" / "run.usdc")
    pts = stage.GetPrimAtPath("/interop/particles").GetAttribute("points")
    assert pts.GetTimeSamples() == [0.0, 1.0, 2.0]
    assert np.asarray(pts.Get(1))[:, 0].tolist() == [1, 2, 3, 4, 5]
    assert np.asarray(pts.Get(2))[:, 0].tolist() == [20, 21, 22]
    water = UsdGeom.Mesh.Get(stage, "/interop/water").GetPointsAttr()
    assert len(water.Get(2)) == 0  # an empty surface is an empty mesh at that time


def test_killed_writer_leaves_a_stage_with_every_saved_frame(tmp_path):
    """A process killed (SIGKILL, no clean-up at all) after writing 3 frames."""
    scene = tmp_path / "interop.yaml"
    scene.write_text(SCENE)
    code = textwrap.dedent(f"""
        import os, signal, sys
        import numpy as np, trimesh
        sys.path.insert(0, {str(ROOT)!r})
        from icemelt.export.usd import UsdStageWriter
        from icemelt.scene import load_scene
        w = UsdStageWriter({str(tmp_path / 'run')!r}, load_scene({str(scene)!r}))
        for f in range(3):
            x = np.full((4, 3), f, np.float32)
            a = dict(x=x, v=x, T=x[:, 0], kind=np.zeros(4, np.int32), obj=np.zeros(4, np.int32))
            w.write_frame(f, a, dict(ice=trimesh.creation.icosphere(), water=trimesh.Trimesh()))
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == -9, proc.stderr
    stage = _fresh_stage(tmp_path / "run" / "run.usdc")
    pts = stage.GetPrimAtPath("/interop/particles").GetAttribute("points")
    assert pts.GetTimeSamples() == [0.0, 1.0, 2.0]
    assert np.asarray(pts.Get(2)).tolist() == [[2, 2, 2]] * 4
    assert stage.GetEndTimeCode() == 2.0


@pytest.mark.parametrize("stop", ["blow_up", "second_ctrl_c"])
def test_stopped_run_keeps_the_frames_written(tmp_path, monkeypatch, capsys, stop):
    from icemelt.sim.solver import Simulation, SimulationBlowUp

    real = Simulation.advance_frame

    def advance(self):
        if self.frame == 2:
            if stop == "blow_up":
                raise SimulationBlowUp("non-finite positions", "integrate", 3, 1)
            raise KeyboardInterrupt
        return real(self)

    monkeypatch.setattr(Simulation, "advance_frame", advance)
    scene = tmp_path / "interop.yaml"
    scene.write_text(SCENE)
    rc = cli.main(["run", str(scene), "--out", str(tmp_path / "out"), "--export", "npz,usd",
                   "--quiet"])
    assert rc == (cli.EXIT_BLOWUP if stop == "blow_up" else cli.EXIT_INTERRUPT)
    run = tmp_path / "out" / "interop"
    stage = _fresh_stage(run / "run.usdc")
    pts = stage.GetPrimAtPath("/interop/particles").GetAttribute("points")
    assert pts.GetTimeSamples() == [0.0, 1.0, 2.0]
    assert stage.GetEndTimeCode() == 2.0
    np.testing.assert_array_equal(np.asarray(pts.Get(2)), _npz(run, 2)["x"])


def test_missing_usd_core_is_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "pxr", None)  # import pxr raises ImportError
    scene = tmp_path / "interop.yaml"
    scene.write_text(SCENE)
    rc = cli.main(["run", str(scene), "--out", str(tmp_path / "out"), "--export", "usd",
                   "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == cli.EXIT_USAGE
    assert len(err) == 1 and "pip install 'icemelt[usd]'" in err[0]
    assert not (tmp_path / "out" / "interop" / "log.jsonl").exists()  # failed before simulating


def test_export_command_errors(tmp_path, capsys):
    assert cli.main(["export", str(tmp_path / "nope"), "--format", "usd"]) == cli.EXIT_USAGE
    assert "run folder" in capsys.readouterr().err
    assert cli.main(["export", str(tmp_path), "--format", "fbx"]) == cli.EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "usd, vtk" in err[0]


def _decode_hdr_with_ffmpeg(path) -> np.ndarray:
    """(H, W, 3) float32 of a Radiance .hdr decoded by ffmpeg (the binary imageio uses
    for video; imageio's own HDR readers need FreeImage or OpenCV, not installed), a
    reader independent of icemelt's."""
    import subprocess

    import imageio_ffmpeg

    h, w = _hdr_size(path)
    r = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(path),
                        "-f", "rawvideo", "-pix_fmt", "gbrpf32le", "-"],
                       capture_output=True, check=True)
    g, b, red = np.frombuffer(r.stdout, "<f4").reshape(3, h, w)
    return np.stack([red, g, b], axis=-1)


def _hdr_size(path):
    """(height, width) from a flat RGBE file's resolution line ``-Y H +X W``."""
    for line in open(path, "rb").read(4096).split(b"\n"):
        if line.startswith(b"-Y "):
            _, h, _, w = line.split()
            return int(h), int(w)
    raise AssertionError(f"no resolution line in {path}")


def test_sky_texture_reads_back_as_the_procedural_sky(tmp_path):
    """sky.hdr holds the path tracer's procedural sky to RGBE precision: one shared
    exponent per pixel, 8-bit mantissas truncated, so errors up to peak / 128. Read
    back by ffmpeg's decoder, not by icemelt's own reader."""
    from icemelt.export.usd import write_hdr
    from icemelt.render.pathtracer.sky import procedural_sky
    from icemelt.scene.render_schema import Sky

    img = procedural_sky(Sky())
    back = _decode_hdr_with_ffmpeg(write_hdr(tmp_path / "sky.hdr", img))
    assert back.shape == img.shape
    peak = img.max(axis=2, keepdims=True)
    assert np.all(np.abs(back - img) <= peak / 128)
    assert np.all(back <= img + 1e-7)  # truncated, never rounded up
