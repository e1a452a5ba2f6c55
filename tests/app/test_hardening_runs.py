"""Hostile runs: an existing run folder, scene files named ``..yaml``, stop signals
from start-up to the frame loop, bad checkpoints and particle files, GPU backends
that crash, a disk that fills up part-way through a write.

Each test names the failure it guards against. Scenes are tiny (a 0.2 m box at 4 cm
spacing); signal tests run ``python -m icemelt`` in a child process, because a
default SIGTERM would end the test session itself.
"""
from __future__ import annotations

import errno
import io
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from icemelt import runtime
from icemelt.app import cli
from tiny_scene import TINY
from icemelt.io import RunDir, RunDirError, read_log
from icemelt.io.checkpoint import CheckpointError, read_checkpoint, write_checkpoint

ROOT = Path(__file__).resolve().parents[2]



def _scene(tmp_path, text=TINY, name="tiny.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _env():
    return dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _one_error_line(err: str) -> str:
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("icemelt: error: ") and "Traceback" not in err, err
    return lines[0]


def _run(tmp_path, capsys, *extra, frames=2) -> Path:
    out = tmp_path / "out"
    assert cli.main(["run", str(_scene(tmp_path)), "--frames", str(frames), "--out", str(out),
                     "-q", *extra]) == 0, capsys.readouterr().err
    capsys.readouterr()
    return out / "tiny"


# ------------------------------------------------------------------ data loss


def test_existing_run_is_refused_unless_overwrite(tmp_path, capsys):
    """Bug: a second run into out/<name> deleted the first run's frames silently."""
    run = _run(tmp_path, capsys)
    before = {p.name: p.read_bytes() for p in (run / "particles").iterdir()}
    log_before = (run / "log.jsonl").read_text()
    rc = cli.main(["run", str(_scene(tmp_path)), "--frames", "1", "--out", str(tmp_path / "out"),
                   "-q"])
    line = _one_error_line(capsys.readouterr().err)
    assert rc == 2
    assert "already holds a run" in line and "--overwrite" in line and f"--resume {run}" in line
    assert {p.name: p.read_bytes() for p in (run / "particles").iterdir()} == before
    assert (run / "log.jsonl").read_text() == log_before

    assert cli.main(["run", str(_scene(tmp_path)), "--frames", "1", "--out",
                     str(tmp_path / "out"), "-q", "--overwrite"]) == 0
    assert [r["frame"] for r in read_log(run / "log.jsonl")] == [1]
    assert sorted(p.name for p in (run / "particles").iterdir()) == ["00000.npz", "00001.npz"]


@pytest.mark.parametrize("file_name", ["..yaml", "...yaml", ". .yaml"])
def test_dot_named_scene_writes_only_in_its_own_folder(tmp_path, capsys, file_name):
    """Bug: the stem of ``..yaml`` ('.') or ``...yaml`` ('..') made the run folder
    --out itself or its parent, whose frame files were then deleted."""
    text = TINY.replace("name: tiny\n", "")
    scene = _scene(tmp_path, text, file_name)
    out = tmp_path / "a" / "out"
    keep = [tmp_path / "a" / "particles" / "00001.npz", tmp_path / "a" / "video.mp4",
            out / "particles" / "00001.npz", out / "video.mp4", out / "frames" / "00000.png"]
    for p in keep:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("user data")
    assert cli.main(["run", str(scene), "--frames", "1", "--out", str(out), "-q"]) == 0
    assert all(p.read_text() == "user data" for p in keep)
    assert (out / "scene" / "checkpoint.npz").is_file()
    assert not (out / "log.jsonl").exists() and not (tmp_path / "a" / "log.jsonl").exists()


@pytest.mark.parametrize("name", ["", ".", "..", "a/b", "..\\x", " . "])
def test_run_dir_name_must_be_one_plain_folder(tmp_path, name):
    with pytest.raises(RunDirError, match="plain folder name"):
        RunDir.for_scene(tmp_path, name)


def test_plain_name_of_odd_file_stems():
    from icemelt.scene.load import plain_name

    assert plain_name(".") == "scene" and plain_name("..") == "scene"
    assert plain_name("a\udcffb") == "a_b"  # an undecodable byte in the file name
    assert len(plain_name("x" * 300)) == 100


def test_surface_grid_refused_before_the_run_folder(tmp_path, capsys):
    """Bug: surface.grid_spacing 1e-7 passed check, then run raised after creating
    the run folder."""
    scene = _scene(tmp_path, TINY + "surface: {grid_spacing: 1e-7}\n")
    rc = cli.main(["run", str(scene), "--export", "obj", "--out", str(tmp_path / "out"), "-q"])
    assert rc == 2 and "surface.grid_spacing" in _one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------ signals


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_signal_in_frame_loop_checkpoints_and_exits_128_plus(tmp_path, sig):
    """SIGTERM (batch schedulers, timeout) and SIGHUP are handled as Ctrl-C is: the
    frame finishes, a checkpoint is saved, one line, exit 143 / 129."""
    scene = _scene(tmp_path, TINY.replace("frames: 2", "frames: 400"))
    run = tmp_path / "o" / "tiny"
    proc = subprocess.Popen([sys.executable, "-m", "icemelt", "run", str(scene), "--out",
                             str(tmp_path / "o"), "-q", "--arch", "cpu"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=_env())
    try:
        deadline = time.monotonic() + 120
        log = run / "log.jsonl"
        while time.monotonic() < deadline and proc.poll() is None:
            if log.is_file() and log.read_text().count("\n") >= 1:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(sig)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + sig, stderr
    lines = stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    assert signal.Signals(sig).name in lines[0] and lines[0].endswith(f"--resume {run}")
    ck = read_checkpoint(run / "checkpoint.npz")
    assert 1 <= ck["frame"] < 400 and read_log(run / "log.jsonl")[-1]["frame"] == ck["frame"]


# A child that raises one signal at a chosen point of start-up: while icemelt.app.cli is
# imported, while the model is built, or while the run folder is opened.
_KICK = textwrap.dedent("""
    import importlib.abc, os, sys
    point, sig, scene, out = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
    kick = lambda: os.kill(os.getpid(), sig)

    class Kick(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path, target=None):
            if name == "icemelt.app.cli":
                sys.meta_path.remove(self)
                kick()
            return None

    if point == "import":
        sys.meta_path.insert(0, Kick())
    else:
        import icemelt.sim.builder, icemelt.io.run_dir
        cls, attr = {"build": (icemelt.sim.builder.ModelBuilder, "finalize"),
                     "open": (icemelt.io.run_dir.RunDir, "write_scene")}[point]
        real = getattr(cls, attr)
        def kicked(*a, **k):
            kick()
            return real(*a, **k)
        setattr(cls, attr, kicked)
    sys.argv = ["icemelt", "run", scene, "--out", out, "-q", "--arch", "cpu"]
    from icemelt.__main__ import main
    raise SystemExit(main())
""")


@pytest.mark.parametrize("point,sig,says", [
    ("import", signal.SIGINT, "while starting"),
    ("import", signal.SIGTERM, "while starting"),
    ("build", signal.SIGTERM, "before the run started"),
    ("build", signal.SIGHUP, "before the run started"),
    ("open", signal.SIGTERM, "after frame 0 of 2, checkpoint saved"),
])
def test_signal_during_start_up_is_one_line(tmp_path, point, sig, says):
    """Bug: Ctrl-C while importing printed a 36-line traceback; SIGTERM or SIGHUP
    before the frame loop ended the process with no message."""
    out = tmp_path / "o"
    r = subprocess.run([sys.executable, "-c", _KICK, point, str(int(sig)), str(_scene(tmp_path)),
                        str(out)], capture_output=True, text=True, env=_env(), timeout=180)
    assert r.returncode == 128 + sig, r.stderr
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert signal.Signals(sig).name in lines[0] and says in lines[0], lines[0]
    if point == "open":  # the folder was being set up: it is finished and resumable
        assert read_checkpoint(out / "tiny" / "checkpoint.npz")["frame"] == 0
    else:
        assert not (out / "tiny").exists()


# ------------------------------------------------------------------ checkpoints


def _good_state(n=3) -> dict:
    z, zi = np.zeros(n, np.float32), np.zeros(n, np.int32)
    return dict(x=np.zeros((n, 3), np.float32), v=np.zeros((n, 3), np.float32), h=z, T=z,
                m=z + 1, kind=zi, obj=zi, flags=zi, body=zi - 1, time=0.5, frame=3, steps=10,
                dt=1e-3, initial_ice_mass=0.0)


@pytest.mark.parametrize("key,value,says", [
    ("kind", np.array([0, 7, 0], np.int32), "kind"),
    ("kind", np.array([0, -1, 0], np.int32), "kind"),
    ("kind", np.zeros(3), "kind"),
    ("frame", -5, "frame"),
    ("frame", 1.5, "frame"),
    ("dt", 0.0, "dt"),
    ("dt", float("nan"), "dt"),
    ("time", float("inf"), "time"),
    ("steps", -1, "steps"),
    ("x", np.zeros((2, 3), np.float32), "shape"),
    ("T", np.array([0, np.nan, 0], np.float32), "T"),
    ("v", np.zeros((3, 2), np.float32), "shape"),
    ("m", np.array([1, -1, 1], np.float32), "m"),
])
def test_checkpoint_arrays_are_validated(tmp_path, key, value, says):
    """Bug: a checkpoint was used as read; an out-of-range kind crashed Taichi."""
    path = tmp_path / "checkpoint.npz"
    state = _good_state()
    write_checkpoint(path, state)
    assert read_checkpoint(path)["frame"] == 3
    state[key] = value
    write_checkpoint(path, state)
    with pytest.raises(CheckpointError, match=says):
        read_checkpoint(path)


def _resumable_run(tmp_path, capsys) -> Path:
    run = _run(tmp_path, capsys, "--checkpoint-every", "1")
    assert read_checkpoint(run / "checkpoint.npz")["frame"] == 2
    return run


def _rewrite_checkpoint(run: Path, **changes) -> None:
    with np.load(run / "checkpoint.npz") as d:
        state = {k: d[k] for k in d.files if k != "format_version"}
    state.update(changes)
    write_checkpoint(run / "checkpoint.npz", state)


def test_resume_from_negative_frame_is_refused(tmp_path, capsys):
    """Bug: a checkpoint of frame -5 wrote particles/-0001.npz and rewrote frames."""
    run = _resumable_run(tmp_path, capsys)
    before = {p.name: p.read_bytes() for p in (run / "particles").iterdir()}
    _rewrite_checkpoint(run, frame=np.asarray(-5))
    assert cli.main(["run", "--resume", str(run), "--frames", "4", "-q"]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "checkpoint.npz" in line and "frame" in line
    assert {p.name: p.read_bytes() for p in (run / "particles").iterdir()} == before


def test_resume_with_bad_kind_exits_2_not_139(tmp_path, capsys):
    """Bug: kind 99 in a checkpoint indexed the material table out of bounds (SIGSEGV)."""
    run = _resumable_run(tmp_path, capsys)
    with np.load(run / "checkpoint.npz") as d:
        kind = d["kind"].copy()
    kind[0] = 99
    _rewrite_checkpoint(run, kind=kind)
    r = subprocess.run([sys.executable, "-m", "icemelt", "run", "--resume", str(run), "--frames",
                        "4", "-q", "--arch", "cpu"], capture_output=True, text=True, env=_env(),
                       timeout=180)
    assert r.returncode == 2, r.stderr
    assert "kind" in _one_error_line(r.stderr)


# ------------------------------------------------------------------ render


@pytest.mark.parametrize("damage", ["truncated", "garbage", "no_x"])
def test_render_names_a_bad_particle_file_and_writes_nothing(tmp_path, capsys, damage):
    """Bug: a truncated or garbage particles/NNNNN.npz gave a traceback."""
    run = _run(tmp_path, capsys)
    bad = run / "particles" / "00001.npz"
    if damage == "truncated":
        bad.write_bytes(bad.read_bytes()[: bad.stat().st_size // 2])
    elif damage == "garbage":
        bad.write_bytes(os.urandom(2000))
    else:
        np.savez(bad, kind=np.zeros(2, np.int32), obj=np.zeros(2, np.int32))
    rc = cli.main(["render", str(run), "--spp", "1", "--resolution", "8", "8", "--mode", "path"])
    line = _one_error_line(capsys.readouterr().err)
    assert rc == 2 and "00001.npz" in line
    assert not (run / "frames").exists() or not any((run / "frames").iterdir())


# ------------------------------------------------------------------ backends


def test_probe_reports_a_crashing_backend():
    got, why = runtime.probe("cpu", code="import os, signal; os.kill(os.getpid(), signal.SIGSEGV)")
    assert got is None and "SIGSEGV" in why


def test_probe_starts_the_cpu_in_a_child():
    got, why = runtime.probe("cpu")
    assert got in ("x64", "arm64"), why


def test_crashing_gpu_backend_is_one_line_or_cpu(tmp_path, capsys, monkeypatch):
    """Bug: --arch gpu without a GPU segfaulted inside ti.init (exit 139)."""
    calls = []

    def crashed(arch, **kw):
        calls.append(arch)
        return None, "starting it crashed the process (SIGSEGV)"

    monkeypatch.setattr(runtime, "probe", crashed)
    scene = str(_scene(tmp_path))
    assert cli.main(["check", scene, "--arch", "cuda"]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "'cuda' is not available" in line and "SIGSEGV" in line
    try:
        assert cli.main(["check", scene, "--arch", "gpu"]) == 0
        err = capsys.readouterr().err
        assert err.startswith("icemelt: WARNING: no usable GPU backend") and len(err.splitlines()) == 1
        assert runtime.current().arch in ("x64", "arm64") and calls == ["cuda", "gpu"]
    finally:
        runtime.init("cpu")  # the session's backend, as conftest started it


def test_unavailable_backend_prints_no_taichi_lines(tmp_path, capfd):
    """Bug: Taichi's own ``[W ...]`` lines leaked onto stderr beside the error."""
    if runtime.default_arch() == "cuda":
        pytest.skip("CUDA is installed here")
    rc = cli.main(["check", str(_scene(tmp_path)), "--arch", "cuda"])
    err = capfd.readouterr().err
    assert rc == 2 and "[W" not in err
    assert "'cuda' is not available" in _one_error_line(err)


# ------------------------------------------------------------------ disk full


_FAIL_AT = {  # where the write fails: (the file the error line names, log lines left)
    "particles": ("00002.npz", [1]),
    "mesh": ("ice_00002.obj", [1]),
    "usd": ("run.usdc", [1]),
    "vtk": ("00002.vtp", [1]),
    "rename": ("00002.npz", [1]),
    "log": ("log.jsonl", [1]),
    "checkpoint": ("checkpoint.npz", [1, 2]),   # the log line comes first
    "fsync": ("checkpoint.npz", [1, 2]),
}


def _inject_disk_full(monkeypatch, fail_at: str) -> None:
    """Make the named write of frame 2 fail as a full disk does: ENOSPC with no file
    name, after part of the data for the npz writers."""
    import icemelt.io.particles as part_mod
    import icemelt.io.run_dir as run_dir_mod
    from icemelt.export import usd as usd_mod

    full = lambda: OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # noqa: E731
    if fail_at in ("particles", "checkpoint"):
        real_savez = np.savez
        # particle files hold kind_names, checkpoints do not: that tells them apart
        target = ((lambda a: "kind_names" in a) if fail_at == "particles"
                  else (lambda a: "kind_names" not in a))

        def savez_full(file, **arrays):
            buf = io.BytesIO()
            real_savez(buf, **arrays)
            if int(np.asarray(arrays["frame"])) == 2 and target(arrays):
                file.write(buf.getvalue()[: len(buf.getvalue()) // 3])
                raise full()
            file.write(buf.getvalue())

        monkeypatch.setattr(part_mod.np, "savez", savez_full)
    elif fail_at in ("mesh", "vtk", "rename"):
        real_replace = os.replace
        name = {"mesh": "ice_00002.obj", "vtk": "00002.vtp", "rename": "00002.npz"}[fail_at]

        def replace_full(src, dst):
            if Path(dst).name == name:
                raise full()
            return real_replace(src, dst)

        monkeypatch.setattr(os, "replace", replace_full)
    elif fail_at == "fsync":
        real_fsync, calls = os.fsync, []

        def fsync_full(fd):
            calls.append(fd)
            if len(calls) == 3:  # the checkpoints of frames 0 and 1, then frame 2's
                raise full()
            return real_fsync(fd)

        monkeypatch.setattr(os, "fsync", fsync_full)
    elif fail_at == "log":
        real_write = run_dir_mod.FrameLog.write

        class _Full:  # the log file as a full disk has it: part of the line, then ENOSPC
            def __init__(self, f):
                self.f = f

            def write(self, text):
                self.f.write(text[:40])
                self.f.flush()
                raise full()

        def write_full(self, record):
            if record["frame"] != 2:
                return real_write(self, record)
            f, self._f = self._f, _Full(self._f)
            try:
                return real_write(self, record)
            finally:
                self._f = f

        monkeypatch.setattr(run_dir_mod.FrameLog, "write", write_full)
    else:
        real_frame = usd_mod.UsdStageWriter.write_frame

        def frame_full(self, frame, arrays, surfaces):
            if frame == 2:
                raise full()
            return real_frame(self, frame, arrays, surfaces)

        monkeypatch.setattr(usd_mod.UsdStageWriter, "write_frame", frame_full)


@pytest.mark.parametrize("fail_at", list(_FAIL_AT))
def test_disk_full_mid_write_keeps_earlier_files(tmp_path, capsys, monkeypatch, fail_at):
    """A write that fails at frame 2, like a full disk (ENOSPC, naming no file): of a
    particle file, a mesh, the USD stage, a VTK frame, the log line, the checkpoint, or
    its fsync or rename. The run exits 1 with one line naming the file; frames 0 and 1,
    their log lines and the last good checkpoint stay intact and loadable, no temporary
    file is left, and the run resumes into a complete log and complete files."""
    pytest.importorskip("pxr")
    pytest.importorskip("vtk")
    from icemelt.export.usd import import_pxr
    from icemelt.export.vtk_series import series_files

    names, logged = _FAIL_AT[fail_at]
    _inject_disk_full(monkeypatch, fail_at)
    out = tmp_path / "out"
    rc = cli.main(["run", str(_scene(tmp_path)), "--frames", "3", "--out", str(out), "-q",
                   "--checkpoint-every", "1", "--export", "npz,obj,usd,vtk"])
    monkeypatch.undo()
    line = _one_error_line(capsys.readouterr().err)
    assert rc == 1 and "No space left on device" in line and names in line, line
    run = out / "tiny"
    assert read_checkpoint(run / "checkpoint.npz")["frame"] == 1
    for frame in (0, 1):
        with np.load(run / "particles" / f"{frame:05d}.npz") as d:
            assert int(d["frame"]) == frame and len(d["x"]) > 0
        assert (run / "meshes" / f"ice_{frame:05d}.obj").stat().st_size > 0
    assert [r["frame"] for r in read_log(run / "log.jsonl")] == logged
    assert not [p.name for p in run.rglob(".*") if "tmp" in p.name]
    assert fail_at != "particles" or not (run / "particles" / "00002.npz").exists()
    # the run goes on from its last good checkpoint, into complete files
    assert cli.main(["run", "--resume", str(run), "--frames", "3", "-q"]) == 0
    assert [r["frame"] for r in read_log(run / "log.jsonl")] == [1, 2, 3]
    assert sorted(p.name for p in (run / "particles").glob("*.npz")) == [
        f"{f:05d}.npz" for f in range(4)]
    assert sorted(p.name for p in (run / "meshes").glob("ice_*.obj")) == [
        f"ice_{f:05d}.obj" for f in range(4)]
    assert [f for f, _ in series_files(run)] == [0, 1, 2, 3]
    Usd = import_pxr()[0]
    stage = Usd.Stage.Open(str(run / "run.usdc"))
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0.0, 3.0)


# ------------------------------------------------------------------ warnings


def test_sources_that_add_nothing_are_warned_about(tmp_path, capsys):
    """Bug: a water block or emitter wholly outside the domain, and an emitter in a
    scene without air, were silent."""
    scene = _scene(tmp_path, TINY + textwrap.dedent("""\
          - {lo: [5, 5, 5], hi: [6, 6, 6]}
        emitters:
          - {name: lamp, region: {type: box, lo: [0, 0, 0], hi: [0.1, 0.1, 0.1]}, temperature: 50}
          - {name: far, region: {type: sphere, center: [9, 9, 9], radius: 0.1}, power: 5}
        """))
    assert cli.main(["check", str(scene)]) == 0
    warnings = capsys.readouterr().err.splitlines()
    assert all(w.startswith("icemelt: WARNING: ") for w in warnings), warnings
    text = "\n".join(warnings)
    assert "water_blocks[1] lies wholly outside the domain" in text
    assert "emitter far: its region lies wholly outside the domain" in text
    assert "emitter lamp acts on air, but air.enabled is false" in text
    assert "water_blocks[0]" not in text and len(warnings) == 3
