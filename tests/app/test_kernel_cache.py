"""Compiled kernels are kept: a command leaves Taichi's offline cache written (also when
it ends by a signal or a blow-up), and the next process loads instead of compiling.

Each test runs ``icemelt`` in child processes with the cache in a temporary folder
(``TI_OFFLINE_CACHE_FILE_PATH``). Before the fix the command line wrote no cache at
all: Taichi writes it only in ``ti.reset()``, which nothing called at exit.
"""
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from tiny_scene import TINY_ICE as SCENE

ROOT = Path(__file__).resolve().parents[2]



def _env(cache: Path) -> dict:
    return dict(os.environ, TI_OFFLINE_CACHE_FILE_PATH=str(cache),
                PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _icemelt(cache: Path, *args, timeout=600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "icemelt", *args, "--arch", "cpu"],
                          capture_output=True, text=True, timeout=timeout, env=_env(cache))


def _kernel_files(cache: Path) -> dict:
    """Compiled kernel files of the cache: name -> modification time (ns)."""
    return {p.name: p.stat().st_mtime_ns for p in cache.glob("*.tic")}


def _compile_seconds(summary: str) -> float:
    """Seconds of compiling the run's summary line reports (0 when all were loaded)."""
    if "kernels loaded from the cache" in summary:
        return 0.0
    return float(re.search(r"compiling kernels ([\d.]+) s", summary).group(1))


def test_second_run_loads_every_kernel_from_the_cache(tmp_path):
    scene = tmp_path / "tiny.yaml"
    scene.write_text(SCENE)
    cache = tmp_path / "cache"
    first = _icemelt(cache, "run", str(scene), "--out", str(tmp_path / "o"), "-q")
    assert first.returncode == 0, first.stderr
    files = _kernel_files(cache)
    # the simulation's and the path tracer's kernels are all there
    assert len(files) >= 30, sorted(files)
    cold = _compile_seconds(first.stdout.splitlines()[0])
    assert cold > 1.0, first.stdout

    again = _icemelt(cache, "run", str(scene), "--out", str(tmp_path / "o"), "-q", "--overwrite")
    assert again.returncode == 0, again.stderr
    # nothing new compiled: no new or rewritten kernel file, and Taichi's own count of
    # compile seconds is what loading the cached LLVM modules costs, a small part of it
    assert _kernel_files(cache) == files
    warm = _compile_seconds(again.stdout.splitlines()[0])
    assert warm < 0.2 * cold, (first.stdout, again.stdout)
    assert f"kept in {cache}" in first.stdout


def test_every_command_keeps_its_kernels(tmp_path):
    """check, render and export write the cache too (each compiles kernels of its own)."""
    scene = tmp_path / "tiny.yaml"
    scene.write_text(SCENE.replace("mode: path", "mode: none"))
    cache = tmp_path / "cache"
    r = _icemelt(cache, "check", str(scene))
    assert r.returncode == 0, r.stderr
    after_check = _kernel_files(cache)
    assert after_check, "icemelt check left no compiled kernels"  # voxelizer and grid kernels
    r = _icemelt(cache, "run", str(scene), "--out", str(tmp_path / "o"), "-q")
    assert r.returncode == 0, r.stderr
    after_run = _kernel_files(cache)
    run = tmp_path / "o" / "tiny"
    r = _icemelt(cache, "render", str(run), "--resolution", "32", "24", "--spp", "2")
    assert r.returncode == 0, r.stderr
    after_render = _kernel_files(cache)
    assert set(after_render) > set(after_run) > set(after_check)  # the path tracer's kernels
    r = _icemelt(cache, "export", str(run), "--format", "usd")
    assert r.returncode == 0, r.stderr
    assert set(_kernel_files(cache)) >= set(after_render)


@pytest.mark.parametrize("how", ["sigterm", "blowup"])
def test_kernels_are_kept_when_a_run_ends_early(tmp_path, how):
    scene = tmp_path / "tiny.yaml"
    cache = tmp_path / "cache"
    run = tmp_path / "o" / "tiny"
    if how == "blowup":  # time.min_dt above the first dt stops the run after its first step
        scene.write_text(SCENE.replace("fps: 30}", "fps: 30, min_dt: 0.01, max_dt: 0.01}")
                         .replace("mode: path", "mode: none"))
        r = _icemelt(cache, "run", str(scene), "--out", str(tmp_path / "o"), "-q")
        assert r.returncode == 3 and "blow-up" in r.stderr, r.stderr
    else:
        scene.write_text(SCENE.replace("frames: 2", "frames: 400").replace("mode: path",
                                                                            "mode: none"))
        proc = subprocess.Popen([sys.executable, "-m", "icemelt", "run", str(scene), "--out",
                                 str(tmp_path / "o"), "-q", "--arch", "cpu"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=_env(cache))
        try:
            log = run / "log.jsonl"
            deadline = time.monotonic() + 300
            while time.monotonic() < deadline and proc.poll() is None:
                if log.is_file() and log.read_text().count("\n") >= 1:
                    break
                time.sleep(0.05)
            assert proc.poll() is None, proc.communicate()
            proc.send_signal(signal.SIGTERM)
            _, err = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == 128 + signal.SIGTERM, err
    assert len(_kernel_files(cache)) >= 20


def test_unwritable_cache_folder_still_runs_and_says_so(tmp_path):
    """A read-only cache folder (a read-only HOME, say): the run works, one warning
    says the compiled kernels will not be kept, and the summary says so too."""
    scene = tmp_path / "tiny.yaml"
    scene.write_text(SCENE.replace("mode: path", "mode: none"))
    cache = tmp_path / "ro"
    cache.mkdir()
    cache.chmod(0o500)
    try:
        if os.access(cache, os.W_OK):  # root ignores permissions
            blocker = tmp_path / "file"
            blocker.write_text("")
            cache = blocker / "cache"  # a folder under a plain file cannot be made
        r = _icemelt(cache, "run", str(scene), "--out", str(tmp_path / "o"), "-q")
    finally:
        (tmp_path / "ro").chmod(0o700)
    assert r.returncode == 0, r.stderr
    warnings = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(warnings) == 1 and "will not be kept" in warnings[0], r.stderr
    assert "not kept" in r.stdout.splitlines()[0]


def _on_a_terminal(cache: Path, *args) -> str:
    """What ``icemelt ARGS`` writes to a pseudo-terminal of 200 columns (stdout and
    stderr together), every carriage return made a line break."""
    import fcntl
    import pty
    import struct
    import termios

    pid, fd = pty.fork()
    if pid == 0:  # the child: run icemelt on the terminal
        env = _env(cache)
        os.execve(sys.executable, [sys.executable, "-m", "icemelt", *args, "--arch", "cpu"], env)
    fcntl.ioctl(fd, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 200, 0, 0))
    chunks = []
    while True:
        try:
            data = os.read(fd, 65536)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0, b"".join(chunks).decode(errors="replace")
    return b"".join(chunks).decode(errors="replace").replace("\r", "\n")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="pseudo-terminal test")
def test_first_run_says_it_is_compiling_and_counts_the_seconds(tmp_path):
    scene = tmp_path / "tiny.yaml"
    scene.write_text(SCENE)
    cache = tmp_path / "cache"
    screen = _on_a_terminal(cache, "run", str(scene), "--out", str(tmp_path / "o"))
    shown = re.findall(r"compiling kernels \(first run on this machine\), (\d+) s", screen)
    assert len(shown) >= 3, screen  # redrawn while it compiles, not a frozen bar
    assert int(shown[-1]) > int(shown[0]), screen
    # the second run says nothing of a first run
    screen = _on_a_terminal(cache, "run", str(scene), "--out", str(tmp_path / "o"), "--overwrite")
    assert "first run on this machine" not in screen, screen
    assert "kernels loaded from the cache" in screen or "compiling kernels" in screen
