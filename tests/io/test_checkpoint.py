"""Checkpoints, --resume, Ctrl-C and the blow-up guard of ``icemelt run``.

The scene is tiny (a 0.2 m box at 4 cm spacing: water, an ice cube, air heated by an
emitter), so every stage of the solver runs and each run takes about a second.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from icemelt.app import cli
from icemelt.io import read_log
from icemelt.io.checkpoint import CheckpointError, read_checkpoint, write_checkpoint
from icemelt.scene import load_scene

ROOT = Path(__file__).resolve().parents[2]

WARM = """\
name: warm
domain: {lo: [0, 0, 0], hi: [0.2, 0.2, 0.2], wall_temperature: 30.0}
spacing: 0.04
time: {frames: 4, fps: 30}
heat: {melt_speedup: 10000.0}
air: {enabled: true, temperature: 30.0}
materials:
  air: {density: 1.293, viscosity: 1.7e-5, conductivity: 0.25, heat_capacity: 1.0e6}
objects:
  - {kind: ice, primitive: {type: box, size: [0.08, 0.08, 0.08]}, position: [0.1, 0.1, 0.06],
     temperature: -5.0}
water_blocks:
  - {lo: [0, 0, 0], hi: [0.2, 0.2, 0.04], temperature: 20}
emitters:
  - {region: {type: sphere, center: [0.1, 0.1, 0.16], radius: 0.04}, temperature: 80,
     velocity: [0, 0, -0.2]}
"""
#: log.jsonl keys that hold wall-clock times (differ between any two runs).
WALL_KEYS = ("stages", "wall_time")


def _scene(tmp_path, text=WARM, name="warm.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _sim_only(records):
    return [{k: v for k, v in r.items() if k not in WALL_KEYS} for r in records]


def test_checkpoint_file_roundtrip_and_atomic(tmp_path):
    state = {"x": np.arange(6, dtype=np.float32).reshape(2, 3), "frame": 3, "time": 0.1}
    state["v"] = np.zeros((2, 3), np.float32)
    for k in ("h", "T", "m"):
        state[k] = np.zeros(2)
    for k in ("kind", "obj", "flags"):
        state[k] = np.zeros(2, np.int32)
    state.update(steps=7, dt=1e-3, initial_ice_mass=0.5)
    path = write_checkpoint(tmp_path / "checkpoint.npz", state)
    back = read_checkpoint(path)
    assert back["frame"] == 3 and isinstance(back["frame"], int) and back["time"] == 0.1
    np.testing.assert_array_equal(back["x"], state["x"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.npz"]  # no temp file left
    (tmp_path / "bad.npz").write_bytes(b"\x00garbage")
    with pytest.raises(CheckpointError, match="bad.npz"):
        read_checkpoint(tmp_path / "bad.npz")


def test_resume_is_bit_for_bit(tmp_path, capsys):
    scene = _scene(tmp_path)
    straight, split = tmp_path / "a", tmp_path / "b"
    assert cli.main(["run", str(scene), "--frames", "4", "--out", str(straight), "-q"]) == 0
    assert cli.main(["run", str(scene), "--frames", "2", "--out", str(split), "-q",
                     "--checkpoint-every", "1"]) == 0
    run_b = split / "warm"
    assert read_checkpoint(run_b / "checkpoint.npz")["frame"] == 2
    # an abandoned tail after the checkpoint is cut away on resume
    with open(run_b / "log.jsonl", "a") as f:
        f.write('{"frame": 3, "time": 9}\n')
    assert cli.main(["run", "--resume", str(run_b), "--frames", "4", "-q"]) == 0
    assert "4" in capsys.readouterr().out

    a = read_checkpoint(straight / "warm" / "checkpoint.npz")
    b = read_checkpoint(run_b / "checkpoint.npz")
    assert a["frame"] == b["frame"] == 4 and a["steps"] == b["steps"]
    for key in ("x", "v", "h", "T", "kind", "obj"):
        assert np.array_equal(a[key], b[key]), key
    assert a["time"] == b["time"] and a["dt"] == b["dt"]

    log_a, log_b = read_log(straight / "warm" / "log.jsonl"), read_log(run_b / "log.jsonl")
    assert len(log_b) == 4 and [r["frame"] for r in log_b] == [1, 2, 3, 4]
    assert _sim_only(log_a) == _sim_only(log_b)
    names = sorted(p.name for p in (run_b / "particles").iterdir())
    assert names == [f"{i:05d}.npz" for i in range(5)]
    for i in range(5):
        with np.load(straight / "warm" / "particles" / f"{i:05d}.npz") as da, \
                np.load(run_b / "particles" / f"{i:05d}.npz") as db:
            assert np.array_equal(da["x"], db["x"])
    assert load_scene(run_b / "scene.yaml").scene.time.frames == 4


def test_checkpoint_every_and_nothing_to_do(tmp_path, capsys, monkeypatch):
    from icemelt.io import checkpoint as ck

    frames = []
    real = ck.write_checkpoint
    monkeypatch.setattr(ck, "write_checkpoint",
                        lambda path, state: frames.append(state["frame"]) or real(path, state))
    scene = _scene(tmp_path, WARM + "output: {checkpoint_every: 2}\n")
    assert cli.main(["run", str(scene), "--frames", "3", "--out", str(tmp_path), "-q"]) == 0
    assert frames == [0, 2, 3]  # start, every 2 frames, the end
    capsys.readouterr()
    assert cli.main(["run", "--resume", str(tmp_path / "warm"), "-q"]) == 0  # scene says 3
    assert "nothing to do" in capsys.readouterr().out


def _inject_nan_after(monkeypatch, frame: int):
    from icemelt.sim.solver import Simulation

    real = Simulation.advance_frame

    def advance(self):
        if self.frame == frame:  # poison one velocity before the next frame's steps
            v = self.particles.state.v.to_numpy()
            v[int(np.argmax(self.particles.attrs.kind.to_numpy() == 0))] = np.nan
            self.particles.state.v.from_numpy(v)
        return real(self)

    monkeypatch.setattr(Simulation, "advance_frame", advance)


def test_blow_up_keeps_last_good_checkpoint(tmp_path, capsys, monkeypatch):
    _inject_nan_after(monkeypatch, 3)
    scene = _scene(tmp_path)
    rc = cli.main(["run", str(scene), "--frames", "6", "--out", str(tmp_path / "o"), "-q",
                   "--checkpoint-every", "2"])
    err = capsys.readouterr().err
    assert rc == 3, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("icemelt: error: blow-up"), err
    assert "Traceback" not in err
    run = tmp_path / "o" / "warm"
    # the NaN spreads to the neighbours through density before integrate finds it
    m = re.search(r"\[stage integrate, frame 3, (\d+) bad particles\]", err)
    assert m and int(m.group(1)) >= 1, err
    assert f"{run / 'checkpoint.npz'} (frame 2)" in err
    ck = read_checkpoint(run / "checkpoint.npz")
    assert ck["frame"] == 2 and np.all(np.isfinite(ck["v"]))
    assert [r["frame"] for r in read_log(run / "log.jsonl")] == [1, 2, 3]
    assert sorted(p.name for p in (run / "particles").iterdir()) == [
        f"{i:05d}.npz" for i in range(4)]
    # the kept checkpoint resumes (the NaN was injected, not a property of the scene)
    monkeypatch.undo()
    assert cli.main(["run", "--resume", str(run), "--frames", "4", "-q"]) == 0
    assert read_checkpoint(run / "checkpoint.npz")["frame"] == 4


def test_blow_up_in_stage_dt(tmp_path, capsys):
    scene = _scene(tmp_path, WARM.replace("fps: 30}", "fps: 30, min_dt: 0.01, max_dt: 0.01}"))
    assert cli.main(["run", str(scene), "--out", str(tmp_path / "o"), "-q"]) == 3
    err = capsys.readouterr().err
    assert "stage dt" in err and "(frame 0)" in err and len(err.splitlines()) == 1
    assert read_checkpoint(tmp_path / "o" / "warm" / "checkpoint.npz")["frame"] == 0


def test_sigint_finishes_frame_saves_checkpoint_and_resumes(tmp_path):
    scene = _scene(tmp_path, WARM.replace("frames: 4", "frames: 400"))
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = tmp_path / "o"
    run = out / "warm"
    proc = subprocess.Popen([sys.executable, "-m", "icemelt", "run", str(scene), "--out", str(out),
                             "-q", "--arch", "cpu"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            log = run / "log.jsonl"
            if log.is_file() and log.read_text().count("\n") >= 1:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert stderr.strip().splitlines()[-1].endswith(f"icemelt run --resume {run}")
    ck = read_checkpoint(run / "checkpoint.npz")
    logged = read_log(run / "log.jsonl")
    assert 1 <= ck["frame"] < 400 and logged[-1]["frame"] == ck["frame"]
    assert cli.main(["run", "--resume", str(run), "--frames", str(ck["frame"] + 1), "-q"]) == 0
    assert [r["frame"] for r in read_log(run / "log.jsonl")] == list(range(1, ck["frame"] + 2))


def test_bad_body_orientations_are_refused(tmp_path):
    """A checkpoint whose rigid-body quaternions are not finite (M, 4) numbers is refused
    before use, like every other array."""
    from icemelt.io.checkpoint import CheckpointError, read_checkpoint, write_checkpoint

    good = {"x": np.zeros((2, 3), np.float32), "v": np.zeros((2, 3), np.float32),
            "h": np.zeros(2, np.float32), "T": np.zeros(2, np.float32),
            "m": np.ones(2, np.float32), "kind": np.array([2, 2], np.int32),
            "obj": np.zeros(2, np.int32), "flags": np.zeros(2, np.int32),
            "body": np.zeros(2, np.int32), "time": 0.0, "frame": 0, "steps": 0, "dt": 1e-4,
            "initial_ice_mass": 2.0, "next_body_id": 1, "body_q": np.tile([1.0, 0, 0, 0], (5, 1))}
    write_checkpoint(tmp_path / "ok.npz", good)
    assert read_checkpoint(tmp_path / "ok.npz")["body_q"].shape == (5, 4)
    for bad in (np.full((5, 4), np.nan), np.ones((5, 3)), np.ones(4)):
        write_checkpoint(tmp_path / "bad.npz", {**good, "body_q": bad})
        with pytest.raises(CheckpointError, match="body_q"):
            read_checkpoint(tmp_path / "bad.npz")
