"""Run-folder layout, log.jsonl and particle files (npz, PLY); no simulation needed."""
from __future__ import annotations

import json

import numpy as np
import pytest

from icemelt.io import (FrameLog, RunDir, RunDirError, frame_record, read_log, read_ply,
                        without_walls, write_npz, write_ply)
from icemelt.io.particles import NPZ_FIELDS, PLY_DTYPE
from icemelt.core.state import KIND_NAMES


def _arrays(n=7, walls=3, seed=0):
    rng = np.random.default_rng(seed)
    total = n + walls
    return {
        "x": rng.random((total, 3), dtype=np.float32),
        "v": rng.standard_normal((total, 3)).astype(np.float32),
        "m": np.ones(total, np.float32),
        "kind": np.r_[rng.integers(0, 3, n), np.full(walls, 3)].astype(np.int32),
        "obj": np.r_[rng.integers(0, 2, n), np.full(walls, -1)].astype(np.int32),
        "rho": rng.random(total, dtype=np.float32) * 1000,
        "p": rng.random(total, dtype=np.float32),
        "T": rng.random(total, dtype=np.float32) * 30,
        "h": rng.random(total, dtype=np.float32) * 4e5,
    }


def test_without_walls_drops_obj_minus_one_and_keeps_order():
    a = _arrays(n=5, walls=4)
    kept = without_walls(a)
    assert set(kept) == set(NPZ_FIELDS)
    assert all(len(v) == 5 for v in kept.values())
    assert np.all(kept["obj"] >= 0)
    np.testing.assert_array_equal(kept["x"], a["x"][:5])


def test_npz_round_trip(tmp_path):
    kept = without_walls(_arrays())
    path = write_npz(tmp_path / "00003.npz", kept, time=0.125, frame=3)
    assert path.name == "00003.npz"  # numpy must not append a second suffix
    with np.load(path) as d:
        for k in NPZ_FIELDS:
            np.testing.assert_array_equal(d[k], kept[k])
        assert float(d["time"]) == 0.125 and int(d["frame"]) == 3
        assert tuple(d["kind_names"]) == KIND_NAMES
    assert [p.name for p in tmp_path.iterdir()] == ["00003.npz"]  # no temporary left


def _parse_ply_header(raw: bytes):
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    lines = raw[:end].decode("ascii").splitlines()
    return lines, end


def test_ply_header_and_body(tmp_path):
    kept = without_walls(_arrays(n=11))
    path = write_ply(tmp_path / "f.ply", kept, time=0.5, frame=2)
    raw = path.read_bytes()
    lines, end = _parse_ply_header(raw)
    assert lines[:2] == ["ply", "format binary_little_endian 1.0"]
    assert "element vertex 11" in lines
    props = [ln.split()[1:] for ln in lines if ln.startswith("property")]
    assert props == [["float", "x"], ["float", "y"], ["float", "z"], ["float", "vx"],
                     ["float", "vy"], ["float", "vz"], ["uchar", "kind"], ["int", "obj"]]
    assert lines[-1] == "end_header"
    assert len(raw) - end == 11 * PLY_DTYPE.itemsize == 11 * (6 * 4 + 1 + 4)
    comments, v = read_ply(path)
    assert float(comments["time"]) == 0.5 and comments["frame"] == "2"
    np.testing.assert_array_equal(np.stack([v["x"], v["y"], v["z"]], 1), kept["x"])
    np.testing.assert_array_equal(np.stack([v["vx"], v["vy"], v["vz"]], 1), kept["v"])
    np.testing.assert_array_equal(v["kind"], kept["kind"])
    np.testing.assert_array_equal(v["obj"], kept["obj"])


def test_ply_readable_by_trimesh(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    kept = without_walls(_arrays(n=9))
    cloud = trimesh.load(write_ply(tmp_path / "f.ply", kept, 0.0, 0))
    np.testing.assert_allclose(np.asarray(cloud.vertices), kept["x"], rtol=0, atol=0)


def test_empty_ply_is_valid(tmp_path):
    kept = without_walls(_arrays(n=0, walls=2))
    _, v = read_ply(write_ply(tmp_path / "e.ply", kept, 0.0, 0))
    assert v.shape == (0,)


def test_run_dir_layout_and_stale_frames(tmp_path):
    rd = RunDir.for_scene(tmp_path / "out", "tank")
    assert not rd.root.exists()  # for_scene creates nothing
    rd.create()
    assert rd.particles.is_dir() and rd.root == tmp_path / "out" / "tank"
    assert rd.particle_file(12, "ply") == rd.particles / "00012.ply"
    for name in ("00000.npz", "00007.ply", "notes.txt"):
        (rd.particles / name).write_text("old")
    RunDir.for_scene(tmp_path / "out", "tank").create()
    assert sorted(p.name for p in rd.particles.iterdir()) == ["notes.txt"]
    paths = rd.write_particles(0, _arrays(), 0.0, ["npz", "ply"])
    assert [p.name for p in paths] == ["00000.npz", "00000.ply"]
    assert rd.write_particles(1, _arrays(), 0.1, []) == []


@pytest.mark.parametrize("blocker", ["out", "out/tank", "out/tank/particles"])
def test_run_dir_blocked_by_file(tmp_path, blocker):
    target = tmp_path / blocker
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text("x")
    with pytest.raises(RunDirError) as e:
        RunDir.for_scene(tmp_path / "out", "tank")
    assert "existing file" in str(e.value) and "\n" not in str(e.value)


def test_frame_log_lines_are_flushed_and_strict_json(tmp_path):
    diag = {"counts": {"water": 3}, "mass": {"water": 1.5}, "total_mass": 1.5,
            "kinetic_energy": float("nan")}
    rec = frame_record(frame=1, time=0.1, dt=1e-3, steps=np.int64(4), total_steps=4,
                       diagnostics=diag, stages={"density": 0.01}, wall_time=0.2)
    with FrameLog(tmp_path / "log.jsonl") as lg:
        lg.write(rec)
        # readable while the run is still going (flushed per line)
        assert read_log(tmp_path / "log.jsonl") == [json.loads(json.dumps(rec))]
        lg.write(dict(rec, frame=2))
    text = (tmp_path / "log.jsonl").read_text()
    assert "NaN" not in text and text.count("\n") == 2
    first = json.loads(text.splitlines()[0])
    assert first["kinetic_energy"] is None and first["steps"] == 4
    assert set(first) >= {"frame", "time", "dt", "steps", "total_steps", "counts",
                          "total_mass", "kinetic_energy", "stages", "wall_time"}


def test_read_log_skips_cut_off_last_line(tmp_path):
    p = tmp_path / "log.jsonl"
    p.write_text('{"frame": 1}\n{"frame": 2}\n{"fra')
    assert [r["frame"] for r in read_log(p)] == [1, 2]
