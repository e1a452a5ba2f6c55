"""Malformed scenes, meshes, run folders and arguments through the command line.

Every case must end with exit code 2 and exactly one stderr line
``icemelt: error: ...`` that names the file (and the key, where there is one),
never a traceback. Most run in-process with ``cli.main``; a few through
``python -m icemelt`` to cover the real process exit.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from icemelt.app import cli
from tiny_scene import TINY

ROOT = Path(__file__).resolve().parents[2]



def _write(tmp_path, name, content) -> Path:
    p = tmp_path / name
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content)
    return p


def _mesh_scene(tmp_path, mesh: str) -> Path:
    return _write(tmp_path, "mesh.yaml", TINY + f"objects:\n  - {{kind: ice, mesh: {mesh}, "
                                                 f"position: [0.1, 0.1, 0.1]}}\n")


def _run_dir(tmp_path, *files) -> Path:
    """A folder that looks like part of a run: only ``files`` in it."""
    d = tmp_path / "run"
    d.mkdir()
    for f in files:
        (d / f).write_text(TINY if f == "scene.yaml" else "{}")
    return d


# (id, builder(tmp_path) -> argv, substrings the error line must hold)
SCENE_CASES = [
    ("empty_file", lambda t: ["check", str(_write(t, "s.yaml", ""))], ["s.yaml", "empty"]),
    ("yaml_syntax", lambda t: ["run", str(_write(t, "s.yaml", "domain: {lo: [0, 0\n"))], ["s.yaml"]),
    ("top_list", lambda t: ["check", str(_write(t, "s.yaml", "- 1\n- 2\n"))], ["s.yaml"]),
    ("binary_scene", lambda t: ["check", str(_write(t, "s.yaml", b"\x89PNG\x00\xff\xfe" * 20))],
     ["s.yaml"]),
    ("scene_is_dir", lambda t: ["check", str(t)], ["directory"]),
    ("spacing_string", lambda t: ["check", str(_write(t, "s.yaml", TINY.replace("0.04", "'fine'")))],
     ["s.yaml", "spacing"]),
    ("spacing_negative", lambda t: ["check", str(_write(t, "s.yaml", TINY.replace("0.04", "-0.04")))],
     ["s.yaml", "spacing"]),
    ("spacing_nan", lambda t: ["check", str(_write(t, "s.yaml", TINY.replace("0.04", ".nan")))],
     ["s.yaml", "spacing"]),
    ("frames_absurd", lambda t: ["check", str(_write(t, "s.yaml", TINY.replace("frames: 2", "frames: 1e99")))],
     ["s.yaml", "time.frames"]),
    ("fps_negative", lambda t: ["check", str(_write(t, "s.yaml", TINY.replace("fps: 30", "fps: -30")))],
     ["s.yaml", "fps"]),
    ("gravity_wrong_type", lambda t: ["check", str(_write(t, "s.yaml", TINY + "gravity: down\n"))],
     ["s.yaml", "gravity"]),
    ("checkpoint_every_zero", lambda t: ["check", str(_write(t, "s.yaml", TINY + "output: {checkpoint_every: 0}\n"))],
     ["s.yaml", "output.checkpoint_every"]),
    ("unknown_key", lambda t: ["check", str(_write(t, "s.yaml", TINY + "colour: red\n"))],
     ["s.yaml", "colour"]),
    ("too_large", lambda t: ["check", str(_write(t, "s.yaml", "domain: {lo: [0, 0, 0], hi: [10, 10, 10]}\n"
                                                "spacing: 0.001\nair: {enabled: true}\n"))],
     ["s.yaml", "spacing", "GiB"]),
    ("mesh_missing", lambda t: ["check", str(_mesh_scene(t, "nope.obj"))], ["mesh.yaml", "mesh"]),
    ("mesh_is_dir", lambda t: (t / "m.obj").mkdir() or ["check", str(_mesh_scene(t, "m.obj"))],
     ["mesh.yaml", "mesh", "directory"]),
    ("mesh_garbage", lambda t: _write(t, "g.obj", bytes(range(256)) * 4) and
     ["check", str(_mesh_scene(t, "g.obj"))], ["g.obj"]),
    ("mesh_open", lambda t: _write(t, "tri.obj", "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nf 1 2 3\n") and
     ["check", str(_mesh_scene(t, "tri.obj"))], ["tri.obj"]),
    # non-physical magnitudes and inconsistent times, refused by the schema
    ("radius_huge", lambda t: ["check", str(_write(t, "s.yaml", TINY + "objects:\n  - {kind: ice, "
                                                   "primitive: {type: sphere, radius: 1e300}}\n"))],
     ["s.yaml", "objects[0].primitive.radius"]),
    ("gravity_huge", lambda t: ["check", str(_write(t, "s.yaml", TINY + "gravity: [0, 0, 1e300]\n"))],
     ["s.yaml", "gravity"]),
    ("velocity_huge", lambda t: ["check", str(_write(t, "s.yaml", TINY.replace(
        "hi: [0.1, 0.2, 0.1]}", "hi: [0.1, 0.2, 0.1], velocity: [1e300, 0, 0]}")))],
     ["s.yaml", "water_blocks[0].velocity"]),
    ("duration_huge", lambda t: ["check", str(_write(t, "s.yaml", TINY.replace("frames: 2", "duration: 1e300")))],
     ["s.yaml", "time.duration"]),
    ("duration_too_many_frames", lambda t: ["check", str(_write(t, "s.yaml", TINY.replace(
        "frames: 2", "duration: 1e5")))], ["s.yaml", "time", "frames"]),
    ("frames_bool", lambda t: ["check", str(_write(t, "s.yaml", TINY.replace("frames: 2", "frames: true")))],
     ["s.yaml", "time.frames"]),
    ("min_dt_above_max_dt", lambda t: ["check", str(_write(t, "s.yaml", TINY.replace(
        "fps: 30}", "fps: 30, min_dt: 0.01, max_dt: 0.001}")))], ["s.yaml", "min_dt", "max_dt"]),
    ("name_surrogate", lambda t: ["check", str(_write(t, "s.yaml", TINY.replace("name: tiny", 'name: "\\ud800"')))],
     ["s.yaml", "name", "printable"]),
    ("name_300_chars", lambda t: ["check", str(_write(t, "s.yaml", TINY.replace("name: tiny", "name: " + "n" * 300)))],
     ["s.yaml", "name", "100"]),
    # sizes the memory guard must see before anything is allocated
    ("guard_no_int64_wrap", lambda t: ["check", str(_write(t, "s.yaml", "domain: {lo: [0, 0, 0], hi: "
                                                          "[3e6, 3e6, 3e6]}\nspacing: 1.0\nair: {enabled: true}\n"))],
     ["s.yaml", "spacing", "GiB", "27000108000144000064 particles"]),
    ("surface_grid_too_fine", lambda t: ["check", str(_write(t, "s.yaml", TINY + "surface: {grid_spacing: 1e-7}\n"
                                                            "output: {export: [obj]}\n"))],
     ["s.yaml", "surface.grid_spacing"]),
    ("object_too_large_to_voxelize", lambda t: ["check", str(_write(t, "s.yaml", TINY + "objects:\n  - {kind: ice, "
                                                                   "primitive: {type: sphere, radius: 1e5}}\n"))],
     ["s.yaml", "objects[0]", "voxelizer"]),
    ("mesh_is_png", lambda t: _write(t, "p.obj", b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4) and
     ["check", str(_mesh_scene(t, "p.obj"))], ["p.obj", "PNG image"]),
    ("mesh_binary_obj", lambda t: _write(t, "b.obj", bytes(range(128, 256)) * 8) and
     ["check", str(_mesh_scene(t, "b.obj"))], ["b.obj", "binary"]),
]

ARG_CASES = [
    ("unknown_flag", lambda t: ["run", str(_write(t, "s.yaml", TINY)), "--turbo"], ["--turbo"]),
    ("unknown_command", lambda t: ["melt"], ["melt"]),
    ("checkpoint_every_text", lambda t: ["run", str(_write(t, "s.yaml", TINY)), "--checkpoint-every", "often"],
     ["--checkpoint-every"]),
    ("resume_and_scene", lambda t: ["run", str(_write(t, "s.yaml", TINY)), "--resume", str(t)],
     ["--resume"]),
    ("resume_missing", lambda t: ["run", "--resume", str(t / "nope")], ["nope", "not found"]),
    ("resume_not_run_dir", lambda t: ["run", "--resume", str(t)], ["{tmp}", "scene.yaml"]),
    ("resume_no_checkpoint", lambda t: ["run", "--resume", str(_run_dir(t, "scene.yaml"))],
     ["checkpoint.npz"]),
    ("resume_garbage_checkpoint", lambda t: (_run_dir(t, "scene.yaml") / "checkpoint.npz").write_bytes(b"junk")
     and ["run", "--resume", str(t / "run")], ["checkpoint.npz", "not a checkpoint"]),
    ("resume_is_file", lambda t: ["run", "--resume", str(_write(t, "f.txt", "x"))], ["f.txt"]),
    ("render_not_run_dir", lambda t: ["render", str(t)], ["{tmp}"]),
    ("plot_not_run_dir", lambda t: ["plot", str(t)], ["{tmp}", "log.jsonl"]),
    ("plot_garbage_log", lambda t: (_run_dir(t) / "log.jsonl").write_bytes(b"\xff\xfe{\n{") and
     ["plot", str(t / "run")], ["log.jsonl"]),
    ("run_surface_grid_via_export", lambda t: ["run", str(_write(t, "s.yaml", TINY + "surface: {grid_spacing: 1e-7}\n")),
                                               "--export", "obj", "--out", str(t / "out")], ["surface.grid_spacing"]),
    ("overwrite_with_resume", lambda t: ["run", "--resume", str(_run_dir(t, "scene.yaml")), "--overwrite"],
     ["--overwrite"]),
    ("view_frames_without_offscreen", lambda t: ["view", str(_write(t, "s.yaml", TINY)), "--out", "x"],
     ["--offscreen"]),
]


@pytest.mark.parametrize("case,build,needles", SCENE_CASES + ARG_CASES,
                         ids=[c[0] for c in SCENE_CASES + ARG_CASES])
def test_bad_input_one_line_exit_2(tmp_path, capsys, case, build, needles):
    argv = build(tmp_path)
    rc = cli.main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("icemelt: error: ") and "Traceback" not in err
    for needle in needles:
        needle = needle.format(tmp=tmp_path)
        assert needle in lines[0], (needle, lines[0])


def test_resume_checkpoint_of_another_scene(tmp_path, capsys):
    """A checkpoint whose particle count does not fit the run's scene.yaml."""
    from icemelt.io.checkpoint import write_checkpoint

    run = _run_dir(tmp_path, "scene.yaml")
    z, zi = np.zeros(3), np.zeros(3, np.int32)
    write_checkpoint(run / "checkpoint.npz", dict(
        x=np.zeros((3, 3)), v=np.zeros((3, 3)), h=z, T=z, m=z, kind=zi, obj=zi, flags=zi,
        time=0.0, frame=0, steps=0, dt=1e-3, initial_ice_mass=0.0))
    assert cli.main(["run", "--resume", str(run), "-q"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "does not fit" in err and "checkpoint.npz" in err


@pytest.mark.parametrize("argv", [
    ["check", "{scene_dir}"],
    ["run", "--resume", "{tmp}/nope"],
    ["plot", "{tmp}"],
])
def test_subprocess_bad_input(tmp_path, argv):
    (tmp_path / "scene_dir").mkdir()
    argv = [a.format(scene_dir=tmp_path / "scene_dir", tmp=tmp_path) for a in argv]
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-m", "icemelt", *argv], capture_output=True, text=True,
                       env=env, timeout=120)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.splitlines()) == 1 and r.stderr.startswith("icemelt: error: ")
    assert "Traceback" not in r.stderr and r.stdout == ""
