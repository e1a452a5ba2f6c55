"""Hostile use, round 3: two runs in one folder, a symlink loop for a mesh, a Ray
address with nothing behind it, a denoiser that cannot be imported, overlapping
objects, emitter schedules out of order, durations past the cap, a NaN vertex, no
display for the viewer, ``frames/`` as a file, absurd resolutions, a cache folder
that cannot be written.

Each test names the failure it guards against; the contract is the command line's:
exit 2 (or the documented code), one line, nothing already written lost.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from icemelt.app import cli
from icemelt.io import read_log
from icemelt.io.checkpoint import read_checkpoint
from tiny_scene import TINY
from optional import skip_unless_required

ROOT = Path(__file__).resolve().parents[2]


def _env(**extra):
    return dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
                **extra)


def _icemelt(*args, timeout=300, **env) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "icemelt", *args], capture_output=True,
                          text=True, timeout=timeout, env=_env(**env))


def _one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("icemelt: error: ") and "Traceback" not in err, err
    return lines[0]


def _scene(tmp_path, text=TINY, name="tiny.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


# ------------------------------------------------------------- one run per folder


def _start_long_run(tmp_path):
    """A child ``icemelt run`` that would take hours, returned once it logged 2 frames."""
    scene = _scene(tmp_path, TINY.replace("frames: 2", "frames: 100000"))
    run = tmp_path / "o" / "tiny"
    proc = subprocess.Popen([sys.executable, "-m", "icemelt", "run", str(scene), "--out",
                             str(tmp_path / "o"), "-q", "--arch", "cpu"], env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        log = run / "log.jsonl"
        if log.is_file() and log.read_text().count("\n") >= 2:
            return proc, scene, run
        time.sleep(0.05)
    proc.kill()
    raise AssertionError(proc.communicate())


def test_second_writer_is_refused_and_a_killed_holder_frees_the_folder(tmp_path):
    """Bug: two ``run --resume`` on one folder both ran, each writing over the other;
    the log lost frames 6-25. Now the second writer exits 2 naming the folder and the
    first one's pid, changes nothing, and after ``kill -9`` of the holder the folder
    can be resumed (the kernel drops the lock with its process)."""
    proc, scene, run = _start_long_run(tmp_path)
    try:
        for argv in (["run", "--resume", str(run), "--frames", "40"],
                     ["run", str(scene), "--out", str(tmp_path / "o"), "--overwrite"]):
            r = _icemelt(*argv, "-q", "--arch", "cpu")
            line = _one_error_line(r.stderr)
            assert r.returncode == 2 and str(run) in line and f"pid {proc.pid}" in line, line
        # a reader goes on with what is there and says so in one warning
        r = _icemelt("plot", str(run))
        assert r.returncode == 0, r.stderr
        warnings = [line for line in r.stderr.splitlines() if line.strip()]
        assert len(warnings) == 1 and "still being written" in warnings[0], (r.stderr, r.stdout)
        assert f"pid {proc.pid}" in warnings[0]
        assert proc.poll() is None  # the first run was not disturbed
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=60)
    frame = int(read_checkpoint(run / "checkpoint.npz")["frame"])
    r = _icemelt("run", "--resume", str(run), "--frames", str(frame + 1), "-q", "--arch", "cpu")
    assert r.returncode == 0, r.stderr
    frames = [rec["frame"] for rec in read_log(run / "log.jsonl")]
    assert frames == list(range(1, frame + 2))  # no frame lost, none written twice


def test_a_reader_keeps_writers_out(tmp_path, capsys):
    from icemelt.io.lock import RunFolderBusy, RunLock

    scene = _scene(tmp_path)
    assert cli.main(["run", str(scene), "--out", str(tmp_path / "o"), "-q", "--frames", "1"]) == 0
    run = tmp_path / "o" / "tiny"
    with RunLock.reader(run, "icemelt render") as reading:
        assert reading.held
        with pytest.raises(RunFolderBusy, match="being read by another icemelt process"):
            RunLock.writer(run)
        assert cli.main(["run", str(scene), "--out", str(tmp_path / "o"), "-q", "--frames",
                         "1", "--overwrite"]) == 2
        assert "being read" in _one_error_line(capsys.readouterr().err)
        with RunLock.reader(run, "icemelt plot") as second:  # readers share it
            assert second.held
    with RunLock.writer(run) as writing:  # free again
        assert writing.held and f"pid {os.getpid()}" in (run / ".icemelt.lock").read_text()
    assert (run / ".icemelt.lock").read_text() == ""  # a clean end names nobody


# ------------------------------------------------------------- a mesh that is a link loop


def test_symlink_loop_as_mesh_is_one_line(tmp_path, capsys):
    """Bug: a mesh path that links to itself ended in a 48-line RuntimeError traceback
    from Path.resolve(), exit 1."""
    (tmp_path / "loop.obj").symlink_to(tmp_path / "loop.obj")
    scene = _scene(tmp_path, TINY + "objects:\n  - {kind: ice, mesh: loop.obj}\n")
    for cmd in (["check", str(scene)], ["run", str(scene), "--out", str(tmp_path / "o"), "-q"]):
        assert cli.main(cmd) == 2
        line = _one_error_line(capsys.readouterr().err)
        assert "objects[0].mesh" in line and "link loop" in line and "loop.obj" in line
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------- Ray addresses


@pytest.fixture()
def run_folder(tmp_path, capsys):
    scene = _scene(tmp_path)
    assert cli.main(["run", str(scene), "--out", str(tmp_path / "o"), "-q", "--frames", "1",
                     "--render", "none"]) == 0
    capsys.readouterr()
    return tmp_path / "o" / "tiny"


def test_ray_address_where_nothing_listens_fails_fast_in_one_line(run_folder, capsys):
    """Bug: --cluster ray://127.0.0.1:1 gave a 33-line ValueError traceback (no Ray
    Client), and with the client installed it waited 30 s before failing."""
    pytest.importorskip("ray")
    t0 = time.monotonic()
    assert cli.main(["render", str(run_folder), "--cluster", "ray://127.0.0.1:1"]) == 2
    assert time.monotonic() - t0 < 30
    line = _one_error_line(capsys.readouterr().err)
    assert "ray://127.0.0.1:1" in line and "nothing answers" in line
    assert not (run_folder / "frames").exists()


def test_ray_client_missing_names_the_extra(run_folder, capsys, monkeypatch):
    ray = pytest.importorskip("ray")
    import socket

    def no_client(**kw):
        raise ValueError("Ray Client requires pip package `ray[client]`. If you installed "
                         "the minimal Ray (e.g. `pip install ray`), please reinstall")

    monkeypatch.setattr(ray, "init", no_client)
    with socket.socket() as server:  # something listens, so the address is reachable
        server.bind(("127.0.0.1", 0))
        server.listen()
        address = f"ray://127.0.0.1:{server.getsockname()[1]}"
        assert cli.main(["render", str(run_folder), "--cluster", address]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "icemelt[cluster]" in line and address in line


# ------------------------------------------------------------- no denoiser


def test_run_without_pyoidn_renders_undenoised_with_one_warning(tmp_path, capsys, monkeypatch):
    """Bug: with pyoidn failing to import, a run with render.denoise on (the default)
    stopped with exit 2. Denoising is optional: the frames are rendered without it,
    one warning says how to install it, and log.jsonl says they are not denoised."""
    monkeypatch.setitem(sys.modules, "pyoidn", None)  # import pyoidn raises ImportError
    scene = _scene(tmp_path, TINY + "render: {mode: path, resolution: [32, 24], spp: 2}\n")
    assert cli.main(["run", str(scene), "--out", str(tmp_path / "o"), "-q"]) == 0
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("icemelt: WARNING: pictures are not denoised")
    assert "pip install pyoidn" in lines[0]
    run = tmp_path / "o" / "tiny"
    assert sorted(p.name for p in (run / "frames").iterdir()) == ["00000.png", "00001.png",
                                                                   "00002.png"]
    pictures = [r["picture"] for r in read_log(run / "log.jsonl")]
    assert pictures == [{"file": f"frames/0000{f}.png", "mode": "path", "denoised": False}
                        for f in (1, 2)]


# ------------------------------------------------------------- overlapping objects

# Lattice points of TINY at (i + 1/2) 0.04 m: the ice box covers x, y, z in
# {0.06, 0.10, 0.14} (27 points); the solid covers x in {0.06, 0.10} of them (18).
# Solids are laid first, so the cube keeps 27 - 18 = 9.
OVERLAP = TINY.replace("water_blocks:", """objects:
  - {name: cube, kind: ice, primitive: {type: box, size: [0.15, 0.15, 0.15]}, position: [0.1, 0.1, 0.1]}
  - {name: plate, kind: solid, primitive: {type: box, size: [0.07, 0.15, 0.15]}, position: [0.09, 0.1, 0.1]}
water_blocks:""")


def test_overlapping_objects_are_reported_with_what_each_lost(tmp_path, capsys):
    """Bug: an ice object overlapping a solid lost 48 of 64 particles without a word.
    Two objects overlapping is a warning (and an error with --strict); an object in a
    water block displaces its water, which is what water blocks are for: check lists
    it, run says nothing of it."""
    scene = _scene(tmp_path, OVERLAP)
    assert cli.main(["check", str(scene)]) == 0
    out, err = capsys.readouterr()
    warning = ("cube overlaps plate: cube loses 18 of its 27 particles there, plate none "
               "(solids win over ice, water objects, air objects and water blocks)")
    assert [line for line in err.splitlines() if line.strip()] == [f"icemelt: WARNING: {warning}"]
    # the water block's x, z in {0.02, 0.06}: 20 points, 3 of them in the plate (which
    # took them before the cube could)
    assert f"overlaps:\n  {warning}\n  plate displaces 3 of the 20 particles of water_block0\n" in out
    assert re.search(r"^  ice +9$", out, re.M), out
    assert cli.main(["run", str(scene), "--out", str(tmp_path / "o"), "-q", "--frames", "1"]) == 0
    assert capsys.readouterr().err == f"icemelt: WARNING: {warning}\n"
    for cmd in (["check", str(scene), "--strict"],
                ["run", str(scene), "--out", str(tmp_path / "strict"), "-q", "--strict"]):
        assert cli.main(cmd) == 2
        assert _one_error_line(capsys.readouterr().err).endswith(f"objects: {warning} (--strict)")
    assert not (tmp_path / "strict").exists()
    # an ice cube in a pool and nothing else: no warning, even with --strict
    pool = _scene(tmp_path, OVERLAP.replace(
        "  - {name: plate, kind: solid, primitive: {type: box, size: [0.07, 0.15, 0.15]}, "
        "position: [0.09, 0.1, 0.1]}\n", ""), "pool.yaml")
    assert cli.main(["check", str(pool), "--strict"]) == 0
    assert capsys.readouterr().err == ""


# ------------------------------------------------------------- emitter schedules

_EMITTER = ("air: {enabled: true}\nemitters:\n  - {region: {type: box, lo: [0, 0, 0], "
            "hi: [0.1, 0.1, 0.1]}, temperature: 50, schedule: SCHEDULE}\n")


@pytest.mark.parametrize("schedule, says", [
    ("[[1, 2], [0.5, 3]]", "interval 1 [0.5, 3] comes before interval 0 [1, 2]"),
    ("[[0, 2], [1, 3]]", "interval 1 [1, 3] overlaps interval 0 [0, 2]"),
    ("[[-1, 2]]", "interval 0 [-1, 2] starts before the run (t = 0)"),
    ("[[2, 1]]", "interval 0 [2, 1]: give [t_on, t_off] with t_off > t_on"),
])
def test_emitter_schedule_out_of_order_is_refused(tmp_path, capsys, schedule, says):
    """Bug: schedules out of order, overlapping or starting before 0 were accepted
    without a word. They are refused (not merged): the intent cannot be guessed."""
    scene = _scene(tmp_path, TINY + _EMITTER.replace("SCHEDULE", schedule))
    assert cli.main(["check", str(scene)]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "emitters[0].schedule" in line and says in line, line


def test_emitter_schedule_touching_intervals_are_fine(tmp_path, capsys):
    scene = _scene(tmp_path, TINY + _EMITTER.replace("SCHEDULE", "[[0, 1], [1, 2], [3, 4]]"))
    assert cli.main(["check", str(scene)]) == 0


# ------------------------------------------------------------- the duration cap


def test_duration_cap_holds_whichever_keys_set_it(tmp_path, capsys):
    """Bug: time.fps 1e-9 with frames 2 gave a 2e9 s run (3.5e12 steps), past the
    documented 1e6 s cap, which only checked time.duration."""
    from icemelt.scene import SceneError, load_scene, with_overrides

    scene = _scene(tmp_path, TINY.replace("time: {frames: 2, fps: 30}",
                                          "time: {frames: 2, fps: 1e-9}"))
    assert cli.main(["check", str(scene)]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "time: 2 frames at time.fps 1e-09 are 2e+09 s" in line and "at most 1e+06 s" in line
    # --frames at a slow fps (validated like the file): 1e6 frames at 0.5 fps, 2e6 s
    slow = load_scene(_scene(tmp_path, TINY.replace("fps: 30", "fps: 0.5"), "slow.yaml"))
    with pytest.raises(SceneError, match=r"time: 1000000 frames .* 2e\+06 s .* at most 1e\+06 s"):
        with_overrides(slow, {"time.frames": 1_000_000})


def test_duration_cap_lets_a_million_frames_at_30_fps_through(tmp_path):
    from icemelt.scene import load_scene, with_overrides

    loaded = with_overrides(load_scene(_scene(tmp_path)), {"time.frames": 1_000_000})
    assert loaded.scene.time.n_frames == 1_000_000  # 33 333 s: under the cap


# ------------------------------------------------------------- a NaN vertex


def test_nan_vertex_is_named_with_its_index(tmp_path, capsys):
    """Bug: an OBJ with a NaN vertex was reported as 'not watertight (4 open edges)'
    (trimesh drops the vertex and its faces while loading)."""
    (tmp_path / "nan.obj").write_text("v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv nan 0 0.05\n"
                                      "f 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n")
    scene = _scene(tmp_path, TINY + "objects:\n  - {kind: ice, mesh: nan.obj, "
                                    "position: [0.1, 0.1, 0.1]}\n")
    assert cli.main(["check", str(scene)]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "NaN or infinite coordinates" in line and "vertex 4" in line and "(nan, 0, 0.05)" in line
    assert "watertight" not in line


# ------------------------------------------------------------- no display, no Vulkan


def test_view_with_no_x_server_says_what_is_missing(tmp_path):
    """Bug: DISPLAY set with no X server behind it: Taichi printed 'cannot initialize
    GLFW' and the process exited 1; without Vulkan the one line carried the probe's
    flattened traceback."""
    scene = _scene(tmp_path)
    r = _icemelt("view", str(scene), DISPLAY=":97")  # no server at :97
    line = _one_error_line(r.stderr)
    assert r.returncode == 2 and "no X server answers at DISPLAY=:97" in line
    assert "--offscreen" in line and "GLFW" not in r.stdout + r.stderr


def test_view_without_vulkan_says_how_to_get_it(tmp_path):
    scene = _scene(tmp_path)
    r = _icemelt("view", str(scene), "--offscreen", "--out", str(tmp_path / "v"),
                 VK_ICD_FILENAMES=str(tmp_path / "none.json"),
                 VK_DRIVER_FILES=str(tmp_path / "none.json"))
    line = _one_error_line(r.stderr)
    assert r.returncode == 2 and "needs a Vulkan device" in line
    assert "mesa-vulkan-drivers" in line and "Traceback" not in line and 'File "' not in line


# ------------------------------------------------------------- frames/ as a file


@pytest.mark.parametrize("command", ["run", "render"])
def test_frames_file_in_the_way_is_exit_2(tmp_path, capsys, command):
    """Bug: frames/ a file when rendering: exit 1, 'I/O error ...: File exists'."""
    scene = _scene(tmp_path, TINY + "render: {resolution: [16, 12], spp: 1, denoise: false}\n")
    run = tmp_path / "o" / "tiny"
    if command == "render":
        assert cli.main(["run", str(scene), "--out", str(tmp_path / "o"), "-q"]) == 0
    run.mkdir(parents=True, exist_ok=True)
    (run / "frames").write_text("not a folder")
    argv = (["render", str(run)] if command == "render" else
            ["run", str(scene), "--out", str(tmp_path / "o"), "-q", "--render", "path",
             "--overwrite"])
    capsys.readouterr()
    assert cli.main(argv) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert f"{run / 'frames'} is a file" in line
    assert (run / "frames").read_text() == "not a folder"


# ------------------------------------------------------------- absurd resolutions


def test_resolution_is_bounded_by_the_parser_and_by_memory(tmp_path, capsys, monkeypatch):
    """Bug: --resolution 1000000 1000000 was accepted by the parser."""
    from icemelt.sim import limits

    scene = _scene(tmp_path)
    assert cli.main(["run", str(scene), "--out", str(tmp_path / "o"), "-q", "--render",
                     "none"]) == 0
    run = tmp_path / "o" / "tiny"
    capsys.readouterr()
    assert cli.main(["render", str(run), "--resolution", "1000000", "1000000"]) == 2
    assert "between 1 and 16384 pixels" in _one_error_line(capsys.readouterr().err)
    # 16384 x 16384 path-traced needs about 31 GiB: refused by memory, before allocating
    monkeypatch.setattr(limits, "available_memory_bytes", lambda: 8 * 2**30)
    assert cli.main(["render", str(run), "--resolution", "16384", "16384"]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "16384 x 16384 picture needs about 30.9 GiB" in line and "8.0 GiB" in line
    assert not (run / "frames").exists()


# ------------------------------------------------------------- a read-only home


def test_read_only_home_runs_renders_and_views_with_one_line(tmp_path):
    """A HOME where Taichi's cache cannot be written (here: under a plain file, which
    root cannot write into either): run, render and view work, and each says in one
    warning that the compiled kernels will not be kept."""
    (tmp_path / "file").write_text("")
    env = {"HOME": str(tmp_path / "file" / "home")}
    scene = _scene(tmp_path, TINY + "render: {resolution: [16, 12], spp: 1}\n")
    run = tmp_path / "o" / "tiny"
    for argv in (["run", str(scene), "--out", str(tmp_path / "o"), "-q", "--render", "path"],
                 ["render", str(run)],
                 ["view", str(scene), "--offscreen", "--frames", "1", "--out", str(tmp_path / "v"),
                  "--resolution", "16", "12"]):
        r = subprocess.run([sys.executable, "-m", "icemelt", *argv], capture_output=True,
                           text=True, timeout=300,
                           env={**_env(**env), "TI_OFFLINE_CACHE_FILE_PATH": ""})
        if argv[0] == "view" and "needs a Vulkan device" in r.stderr:
            skip_unless_required("vulkan", "no Vulkan device for the viewer")
        assert r.returncode == 0, r.stderr
        lines = [line for line in r.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and "compiled kernels will not be kept" in lines[0], r.stderr
