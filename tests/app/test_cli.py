"""The command line, run in-process with ``main([...])`` on the CPU backend.

Scenes are tiny (a 0.3 x 0.2 x 0.3 m box at 3 cm spacing, 2 frames), so each run is
about a second once the kernels are compiled.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from icemelt.app import cli
from icemelt.io import read_log, read_ply
from icemelt.scene import load_scene

ROOT = Path(__file__).resolve().parents[2]

TINY = """\
name: tiny
domain: {lo: [0, 0, 0], hi: [0.3, 0.2, 0.3]}
spacing: 0.03
time: {frames: 5, fps: 30}
water_blocks:
  - {lo: [0, 0, 0], hi: [0.12, 0.2, 0.15]}
"""


def _scene(tmp_path, text=TINY, name="tiny.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("icemelt: error: "), err
    assert "Traceback" not in err
    return lines[0]


def test_run_writes_scene_log_and_frames(tmp_path, capsys):
    scene = _scene(tmp_path)
    rc = cli.main(["run", str(scene), "--frames", "2", "--out", str(tmp_path / "out"),
                   "--export", "npz,ply", "--quiet"])
    out = capsys.readouterr().out
    assert rc == 0
    run = tmp_path / "out" / "tiny"
    assert f"output: {run}" in out and "particle-steps/s" in out

    # scene.yaml: the resolved scene, with the command line's overrides in it
    again = load_scene(run / "scene.yaml").scene
    assert again.time.frames == 2 and again.output.export == ["npz", "ply"]

    log = read_log(run / "log.jsonl")
    assert [r["frame"] for r in log] == [1, 2]
    times = [r["time"] for r in log]
    assert times == sorted(times) and times[0] > 0
    assert times[-1] == pytest.approx(2 / 30)
    assert len({r["total_mass"] for r in log}) == 1  # exactly equal
    assert log[-1]["total_steps"] == sum(r["steps"] for r in log)
    assert all(r["steps"] >= 1 and r["wall_time"] > 0 and r["stages"] for r in log)

    names = sorted(p.name for p in (run / "particles").iterdir())
    assert names == [f"{i:05d}.{e}" for i in range(3) for e in ("npz", "ply")]
    n_water = log[0]["counts"]["water"]
    for i in range(3):
        with np.load(run / "particles" / f"{i:05d}.npz") as d:
            n = d["x"].shape[0]
            assert n == n_water
            assert d["x"].shape == d["v"].shape == (n, 3)
            assert d["kind"].shape == d["obj"].shape == d["rho"].shape == d["p"].shape == (n,)
            assert np.all(d["obj"] >= 0)  # no wall particles
            assert float(d["time"]) == pytest.approx(i / 30)
            x_npz = d["x"]
        raw = (run / "particles" / f"{i:05d}.ply").read_bytes()
        header = raw[:raw.index(b"end_header\n")].decode("ascii").splitlines()
        assert header[:2] == ["ply", "format binary_little_endian 1.0"]
        assert f"element vertex {n}" in header
        _, v = read_ply(run / "particles" / f"{i:05d}.ply")
        np.testing.assert_array_equal(np.stack([v["x"], v["y"], v["z"]], 1), x_npz)


def test_run_every_default_out_and_rerun(tmp_path, monkeypatch, capsys):
    """output.every thins the frame files; output.dir is taken from the working
    directory; a second run into the same folder (with --overwrite) replaces the
    first one's frames."""
    monkeypatch.chdir(tmp_path)
    scene = _scene(tmp_path, TINY + "output: {every: 2}\n")
    run = tmp_path / "out" / "tiny"
    (run / "particles").mkdir(parents=True)
    (run / "particles" / "00009.npz").write_text("stale")
    assert cli.main(["run", str(scene), "--frames", "3", "--overwrite"]) == 0
    assert sorted(p.name for p in (run / "particles").iterdir()) == ["00000.npz", "00002.npz"]
    assert len(read_log(run / "log.jsonl")) == 3


@pytest.mark.parametrize("case", [
    "missing_scene", "unknown_flag", "frames_zero", "frames_text", "malformed_yaml",
    "bad_key", "out_is_file", "export_unknown", "no_command", "bad_arch", "bad_mesh",
])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, case):
    scene = _scene(tmp_path)
    argv = {
        "missing_scene": ["run", str(tmp_path / "nope.yaml")],
        "unknown_flag": ["run", str(scene), "--fast"],
        "frames_zero": ["run", str(scene), "--frames", "0"],
        "frames_text": ["run", str(scene), "--frames", "two"],
        "malformed_yaml": ["run", str(_scene(tmp_path, "domain: {lo: [0, 0\n", "bad.yaml"))],
        "bad_key": ["check", str(_scene(tmp_path, TINY + "colour: red\n", "bad.yaml"))],
        "out_is_file": ["run", str(scene), "--out", str(_scene(tmp_path, "x", "file"))],
        "export_unknown": ["run", str(scene), "--export", "npz,fbx"],
        "no_command": [],
        "bad_arch": ["check", str(scene), "--arch", "tpu"],
        "bad_mesh": None,
    }[case]
    if case == "bad_mesh":  # an open mesh: found by the voxelizer, not the loader
        (tmp_path / "tri.obj").write_text("v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nf 1 2 3\n")
        argv = ["check", str(_scene(tmp_path, TINY + "objects:\n  - {kind: ice, mesh: tri.obj, "
                                    "position: [0.1, 0.1, 0.1]}\n", "mesh.yaml"))]
    assert cli.main(argv) == 2
    line = _one_error_line(capsys)
    if case == "missing_scene":
        assert "nope.yaml: file not found" in line
    if case == "out_is_file":
        assert "existing file" in line
    assert not (tmp_path / "out").exists()


def test_missing_default_scene(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(cli, "default_scene", lambda: tmp_path / "scenes" / "dinosaur.yaml")
    assert cli.main(["run", "--frames", "1"]) == 2
    assert "default scene" in _one_error_line(capsys)


def test_default_scene_is_used(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(cli, "default_scene", lambda: _scene(tmp_path))
    assert cli.main(["run", "--frames", "1", "--out", str(tmp_path / "o"), "-q"]) == 0
    assert len(read_log(tmp_path / "o" / "tiny" / "log.jsonl")) == 1


def test_shipped_default_scene_location():
    assert cli.default_scene() == ROOT / "scenes" / "dinosaur.yaml"
    assert cli.default_scene().is_file()


def test_check_prints_plan_counts(tmp_path, capsys, monkeypatch):
    from icemelt import runtime
    from icemelt.sim.builder import build_model

    scene = _scene(tmp_path)
    p = build_model(load_scene(scene))

    # Taichi already runs on the CPU: check must reuse it, not restart it
    def no_restart(*a, **k):
        raise AssertionError("runtime.init called although the CPU backend is running")

    monkeypatch.setattr(runtime, "init", no_restart)
    assert cli.main(["check", str(scene), "--arch", "cpu"]) == 0
    out = capsys.readouterr().out
    printed = dict((m[0], int(m[1])) for m in re.findall(r"^  (\w+)\s+(\d+)$", out, re.M))
    assert printed.pop("total") == p.built.n
    assert printed == p.built.counts
    assert f"spacing: {p.params.spacing:.6g} m" in out
    assert f"sound speed: {p.params.sound_speed:.6g} m/s" in out
    assert re.search(r"^steps: about \d+", out, re.M) and re.search(r"^memory: [\d.]+ MB", out, re.M)


def test_blow_up_exits_3_and_keeps_files(tmp_path, capsys):
    # time.min_dt above the first dt stops the run after its first step
    scene = _scene(tmp_path, TINY.replace("fps: 30}", "fps: 30, min_dt: 0.01, max_dt: 0.01}"))
    assert cli.main(["run", str(scene), "--out", str(tmp_path / "out")]) == 3
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.startswith("icemelt: error: blow-up")
    run = tmp_path / "out" / "tiny"
    assert str(run) in err
    assert (run / "particles" / "00000.npz").is_file() and (run / "scene.yaml").is_file()
    assert read_log(run / "log.jsonl") == []


def test_interrupt_exits_130_and_keeps_log(tmp_path, capsys, monkeypatch):
    from icemelt.sim.solver import Simulation

    real = Simulation.advance_frame

    def advance(self):
        if self.frame == 1:
            raise KeyboardInterrupt
        return real(self)

    monkeypatch.setattr(Simulation, "advance_frame", advance)
    assert cli.main(["run", str(_scene(tmp_path)), "--out", str(tmp_path / "out")]) == 130
    err = capsys.readouterr().err
    assert "interrupted at frame 1" in err and "Traceback" not in err
    run = tmp_path / "out" / "tiny"
    assert [r["frame"] for r in read_log(run / "log.jsonl")] == [1]
    assert sorted(p.name for p in (run / "particles").iterdir()) == ["00000.npz", "00001.npz"]


def test_verbose_logs_info_to_stderr(tmp_path, capsys):
    import logging

    assert cli.main(["check", str(_scene(tmp_path)), "--verbose"]) == 0
    assert "icemelt: INFO:" in capsys.readouterr().err
    assert not logging.getLogger("icemelt").handlers  # nothing left behind


def test_help_and_version(capsys):
    assert cli.main(["--help"]) == 0
    assert "run" in capsys.readouterr().out
    assert cli.main(["--version"]) == 0
    assert "icemelt" in capsys.readouterr().out


def test_python_m_icemelt_subprocess(tmp_path):
    scene = _scene(tmp_path)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-m", "icemelt", "run", str(scene), "--frames", "1",
                        "--out", str(tmp_path / "out"), "--export", "ply"],
                       capture_output=True, text=True, env=env, timeout=180)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    run = tmp_path / "out" / "tiny"
    assert sorted(p.name for p in (run / "particles").iterdir()) == ["00000.ply", "00001.ply"]
    assert len((run / "log.jsonl").read_text().splitlines()) == 1
    assert json.loads((run / "log.jsonl").read_text())["frame"] == 1

    r = subprocess.run([sys.executable, "-m", "icemelt", "run", str(scene), "--frames", "-1"],
                       capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 2 and r.stderr.startswith("icemelt: error:")
    assert len(r.stderr.splitlines()) == 1


def test_bench_prints_a_throughput_line(capsys):
    from icemelt.app.cli import main

    assert main(["bench", "--particles", "1000", "--steps", "2", "--repeat", "1", "--arch", "cpu"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out[0].startswith("backend x64") or out[0].startswith("backend arm64")
    line = out[1]
    assert "water" in line and "M particle-steps/s" in line
    rate = float(line.split("wall:")[1].split("M particle-steps/s")[0])
    assert rate > 0
