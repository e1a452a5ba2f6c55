"""A real client: Blender (``bpy``, Blender as a Python module) imports a short run's
``run.usdc`` headless, as File > Import > USD does.

Blender runs in a child process (tests/export/blender/import_usd.py), with the Python
named by ``ICEMELT_BPY_PYTHON`` or else this one: bpy 4.5 wheels exist for Python 3.11
only and pin numpy 1.26, so CI keeps them in a separate environment (.ci/run).
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from icemelt.app import cli
from interop_scene import SCENE
from optional import skip_unless_required

pytest.importorskip("pxr", reason="usd-core is not installed (pip install 'icemelt[usd]')")

HERE = Path(__file__).resolve().parent


def _bpy_python() -> str:
    python = os.environ.get("ICEMELT_BPY_PYTHON") or sys.executable
    try:
        ok = subprocess.run([python, "-c", "import bpy"], capture_output=True,
                            timeout=300).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        ok = False
    if not ok:
        skip_unless_required("bpy", f"bpy (Blender as a Python module, wheels for Python 3.11) is not "
                    f"importable by {python}: pip install 'bpy>=4.5,<4.6', or set "
                    f"ICEMELT_BPY_PYTHON to a Python that has it")
    return python


def test_blender_imports_the_run_as_animated_objects(tmp_path):
    python = _bpy_python()
    scene = tmp_path / "interop.yaml"
    scene.write_text(SCENE)
    assert cli.main(["run", str(scene), "--out", str(tmp_path / "out"),
                     "--export", "usd,mesh-ply", "--quiet"]) == 0
    run = tmp_path / "out" / "interop"
    out = tmp_path / "blender.npz"
    proc = subprocess.run([python, str(HERE / "blender" / "import_usd.py"), str(run / "run.usdc"),
                           str(out), "1", "3"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    with np.load(out) as d:
        seen = dict(zip(d["names"].tolist(), d["types"].tolist()))
        assert {k: seen.get(k) for k in ("ice", "water", "particles", "block", "ground",
                                         "camera", "sun")} == {
            "ice": "MESH", "water": "MESH", "particles": "POINTCLOUD", "block": "MESH",
            "ground": "MESH", "camera": "CAMERA", "sun": "LIGHT"}
        assert (int(d["frame_start"]), int(d["frame_end"])) == (0, 3)
        assert "TEX_ENVIRONMENT" in d["world_nodes"].tolist()  # the sky, as a texture
        assert float(d["camera_fov_y"]) == pytest.approx(40.0, abs=1e-3)  # render.camera.fov
        for kind in ("ice", "water"):
            for f in (1, 3):
                ref = trimesh.load(run / "meshes" / f"{kind}_{f:05d}.ply", process=False)
                got = d[f"{kind}_{f}"]
                assert got.shape == ref.vertices.shape
                np.testing.assert_allclose(got, ref.vertices, atol=1e-6)
        # Blender follows the time samples: the water surface is another at frame 3
        assert d["water_1"].shape != d["water_3"].shape or not np.allclose(d["water_1"], d["water_3"])
