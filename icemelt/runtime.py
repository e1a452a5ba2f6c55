"""The only place that calls ``ti.init``.

Backends: ``cpu`` (x64/arm64), ``gpu`` (best available GPU, CPU fallback),
``cuda``, ``vulkan``, ``metal``. Default precision is f32.

A GPU backend is first started in a child process (:func:`probe`): on a machine
without a working driver ``ti.init`` can crash the process (a segmentation fault)
instead of raising, and a crashed child only means "not available here". Taichi's
own log lines (``[W] ...``, written by its C++ logger straight to the process's
stderr) are kept off the terminal: warnings only with INFO logging on, and what
``ti.init`` prints goes to this module's log.

Compiled kernels are kept in Taichi's offline cache (:func:`cache_dir`: the folder
``TI_OFFLINE_CACHE_FILE_PATH`` names, else ``~/.cache/taichi/ticache``). Taichi
writes that cache only when its program is finalized (``ti.reset()``), which it
never does by itself at exit: every ``@ti.kernel`` object holds the runtime, ours
live in module globals, so the runtime outlives the interpreter's teardown and the
kernels compiled in memory were dropped. :func:`init` therefore registers
:func:`shutdown` to run at exit (a normal end, an exception, ``sys.exit``, and the
stop signals, which the command line turns into exceptions). Where the cache folder
cannot be written, kernels compile in every process and one warning says so.

:func:`lean` marks kernels that Taichi's own IR optimisations make slow to compile
for nothing: LLVM still optimises them fully (docs/performance.md, "Cold start").
"""
from __future__ import annotations

import atexit
import contextlib
import functools
import io
import logging
import os
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Tuple
import ctypes.util
import platform
import taichi as ti
import shutil

log = logging.getLogger(__name__)

ARCHES = ("cpu", "gpu", "cuda", "vulkan", "metal")
#: What ``--arch auto`` may choose: a real GPU when one is found, else the CPU.
AUTO = "auto"


def default_arch() -> str:
    """``cuda`` when a CUDA driver is installed, ``metal`` on macOS, else ``cpu``.

    Vulkan is never chosen automatically: on a machine without a GPU the Vulkan
    device may be Mesa's software rasteriser (lavapipe), much slower than the CPU
    backend.
    """

    if platform.system() == "Darwin" and platform.machine() == "arm64":
        return "metal"
    if ctypes.util.find_library("cuda") is not None:
        return "cuda"
    return "cpu"


@dataclass(frozen=True)
class RuntimeInfo:
    """What :func:`init` started: backend name as Taichi reports it, CPU threads, and
    the offline cache folder (None when compiled kernels are not kept)."""

    arch: str
    requested: str
    threads: int
    cache: Optional[str] = None


_NO_CACHE_PREFIX = "icemelt-uncached-kernels-"
#: Environment variable that moves the offline cache (Taichi's own name for it).
CACHE_ENV = "TI_OFFLINE_CACHE_FILE_PATH"
#: The offline cache may grow to this many bytes before Taichi drops the least
#: recently used kernels (Taichi's default, 100 MB, is less than one process of ours
#: compiles for the CPU and a GPU backend together).
CACHE_MAX_BYTES = 1 << 30


class BackendUnavailable(RuntimeError):
    """Raised when the requested backend cannot be started."""


_GPU_REQUESTS = ("gpu", "cuda", "vulkan", "metal")
_CPU_NAMES = ("x64", "arm64")
#: What the probe runs in a child Python: start Taichi on argv[1], run one kernel,
#: print the backend it got.
PROBE_CODE = """\
import os, sys
os.environ["ENABLE_TAICHI_HEADER_PRINT"] = "False"
import taichi as ti
ti.init(arch=getattr(ti, sys.argv[1]), log_level=ti.ERROR, offline_cache=False)
f = ti.field(ti.f32, shape=4)
f.fill(1.0)
assert float(f.to_numpy().sum()) == 4.0
print("icemelt-probe-arch=" + str(ti.lang.impl.current_cfg().arch).split(".")[-1])
"""


def probe(arch: str, *, timeout: float = 120.0, code: str = PROBE_CODE) -> Tuple[Optional[str], str]:
    """Start Taichi on ``arch`` in a child Python and run one kernel there.

    Returns (the backend Taichi chose, e.g. ``cuda`` or ``x64`` after a fallback, "")
    or (None, why) when the child crashed, failed or took longer than ``timeout`` (s).
    """
    try:
        r = subprocess.run([sys.executable, "-c", code, arch], capture_output=True, text=True,
                           timeout=timeout, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return None, f"it did not start within {timeout:g} s"
    except OSError as e:
        return None, f"the probe could not run ({e.strerror or e})"
    if r.returncode < 0:
        try:
            name = signal.Signals(-r.returncode).name
        except ValueError:
            name = f"signal {-r.returncode}"
        return None, f"starting it crashed the process ({name})"
    for line in reversed(r.stdout.splitlines()):
        if line.startswith("icemelt-probe-arch="):
            if r.returncode == 0:
                return line.split("=", 1)[1].strip(), ""
    tail = " ".join(r.stderr.split())[-200:]
    return None, f"starting it failed (exit {r.returncode}{': ' + tail if tail else ''})"


def _resolve_gpu(arch: str) -> str:
    """The backend to start in this process for a GPU request: the one the probe found,
    ``cpu`` for ``gpu`` when there is no usable GPU; raises BackendUnavailable for
    cuda, vulkan or metal when that backend does not work here."""
    got, why = probe(arch)
    if arch == "gpu":
        if got is None or got in _CPU_NAMES:
            log.warning("no usable GPU backend%s; using the CPU", f" ({why})" if why else "")
            return "cpu"
        return got if got in ARCHES else "gpu"
    if got is None:
        raise BackendUnavailable(f"backend {arch!r} is not available here: {why}")
    if got != arch:
        raise BackendUnavailable(f"backend {arch!r} is not available here (Taichi falls back "
                                 f"to {got})")
    return arch


@contextlib.contextmanager
def _native_output_logged():
    """Send what native code writes to file descriptors 1 and 2 meanwhile (Taichi's
    C++ logger, its banner) to this module's log at INFO, not to the terminal."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = (os.dup(1), os.dup(2))
    except (OSError, ValueError):
        yield
        return
    with tempfile.TemporaryFile() as tmp:
        try:
            os.dup2(tmp.fileno(), 1)
            os.dup2(tmp.fileno(), 2)
            yield
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
            tmp.seek(0)
            for line in tmp.read().decode("utf-8", "replace").splitlines():
                if line.strip():
                    log.info("taichi: %s", line.strip())


def init(arch: str = "cpu", *, threads: int | None = None, debug: bool = False,
         device_memory_GB: float | None = None) -> RuntimeInfo:
    """Start (or restart) Taichi on ``arch``.

    Calling it again with other settings restarts Taichi: all fields are lost.
    ``threads`` caps CPU threads (default: all cores).
    """
    if arch == AUTO:
        arch = default_arch()
        try:
            return init(arch, threads=threads, debug=debug, device_memory_GB=device_memory_GB)
        except BackendUnavailable:
            log.warning("%s backend unavailable, using the CPU", arch)
            return init("cpu", threads=threads, debug=debug)
    if arch not in ARCHES:
        raise ValueError(f"unknown arch {arch!r}; choose one of {AUTO}, {', '.join(ARCHES)}")
    requested = arch
    if arch in _GPU_REQUESTS:
        arch = _resolve_gpu(arch)
    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

    ti_arch = {"cpu": ti.cpu, "gpu": ti.gpu, "cuda": ti.cuda,
               "vulkan": ti.vulkan, "metal": ti.metal}[arch]
    cache = _writable_cache_dir()
    kwargs = dict(arch=ti_arch, default_fp=ti.f32, default_ip=ti.i32,
                  log_level=ti.WARN if log.isEnabledFor(logging.INFO) else ti.ERROR,
                  debug=debug, offline_cache=cache is not None,
                  offline_cache_max_size_of_files=CACHE_MAX_BYTES, random_seed=0)
    # Taichi makes its cache folder at exit even with the cache off: give it a
    # throw-away one then (removed by shutdown).
    kwargs["offline_cache_file_path"] = str(cache if cache is not None
                                            else tempfile.mkdtemp(prefix=_NO_CACHE_PREFIX))
    if threads is not None:
        kwargs["cpu_max_num_threads"] = int(threads)
    if device_memory_GB is not None:
        kwargs["device_memory_GB"] = float(device_memory_GB)
    # ti.init prints "Starting on arch=..." with print(); keep the library quiet.
    with contextlib.redirect_stdout(io.StringIO()), _native_output_logged():
        ti.init(**kwargs)
    got = ti.lang.impl.current_cfg().arch
    name = str(got).split(".")[-1]
    if arch in ("cuda", "vulkan", "metal") and name != arch:
        raise BackendUnavailable(f"backend {arch!r} is not available here (Taichi fell back to {name})")
    # Taichi writes the kernels compiled in memory to the cache only in ti.reset();
    # once per process (unregister first: init may run several times).
    atexit.unregister(shutdown)
    atexit.register(shutdown)
    info = current()
    info = RuntimeInfo(arch=info.arch, requested=requested, threads=info.threads,
                       cache=info.cache)
    log.info("taichi started on %s (%d CPU threads), compiled kernels in %s", info.arch,
             info.threads, info.cache or "memory only")
    return info


def cache_dir() -> Path:
    """The offline cache folder: ``$TI_OFFLINE_CACHE_FILE_PATH``, else Taichi's default
    (``~/.cache/taichi/ticache``)."""
    env = os.environ.get(CACHE_ENV, "").strip()
    if env:
        return Path(env).expanduser()
    return Path.home() / ".cache" / "taichi" / "ticache"


def _writable_cache_dir() -> Optional[Path]:
    """:func:`cache_dir` made and tested for writing; None (with one warning) when it
    cannot be written, so kernels are compiled but not kept."""
    path = cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".icemelt-write-test"):
            pass
    except OSError as e:
        log.warning("compiled kernels will not be kept: the kernel cache %s cannot be written "
                    "(%s); set %s to a writable folder", path, e.strerror or e, CACHE_ENV)
        return None
    return path


def shutdown() -> None:
    """Stop Taichi, writing the kernels compiled in this process to the offline cache
    (registered by :func:`init` to run at exit; harmless when nothing runs). All
    fields and ndarrays are gone afterwards."""

    if ti.lang.impl.get_runtime().prog is None:
        return
    cfg = ti.lang.impl.current_cfg()
    throw_away = None if cfg.offline_cache else Path(cfg.offline_cache_file_path)
    try:
        with contextlib.redirect_stdout(io.StringIO()), _native_output_logged():
            ti.reset()
    except Exception as e:  # at exit: never turn a finished run into a traceback
        log.warning("writing the compiled kernels to %s failed: %s", cache_dir(), e)
    if throw_away is not None and throw_away.name.startswith(_NO_CACHE_PREFIX):

        shutil.rmtree(throw_away, ignore_errors=True)


def compile_seconds() -> float:
    """Seconds this process has spent compiling kernels (Taichi's own count; kernels
    loaded from the offline cache add nothing), 0 before :func:`init`."""

    prog = ti.lang.impl.get_runtime().prog
    return 0.0 if prog is None else float(prog.get_total_compilation_time())


#: Taichi's IR passes that :func:`lean` kernels compile without.
LEAN_OPTIONS = {"advanced_optimization": False}


def lean(kernel: Callable) -> Callable:
    """``kernel`` (a ``@ti.kernel``) compiled without Taichi's advanced IR passes.

    Those passes (store forwarding and dead-store elimination over a control-flow
    graph) grow steeply with a kernel's size: the path tracer's trace kernel took
    14-18 minutes and 6.5 GB to compile with them, 9 s and 0.4 GB without, and ran no
    slower, since LLVM optimises the same code afterwards (docs/performance.md). The
    options are set around every call, since a kernel compiles at its first call
    with each new set of argument types; they are part of the offline cache's key,
    so a cached kernel is found again. The simulation's kernels keep the passes
    (10-15 % faster steps with them).
    """
    @functools.wraps(kernel)
    def call(*args, **kwargs):

        cfg = ti.lang.impl.current_cfg()
        old = {k: getattr(cfg, k) for k in LEAN_OPTIONS}
        for k, v in LEAN_OPTIONS.items():
            setattr(cfg, k, v)
        try:
            return kernel(*args, **kwargs)
        finally:
            for k, v in old.items():
                setattr(cfg, k, v)

    return call


def current() -> RuntimeInfo | None:
    """The running backend as Taichi reports it, or None before :func:`init`."""

    if ti.lang.impl.get_runtime().prog is None:
        return None
    cfg = ti.lang.impl.current_cfg()
    name = str(cfg.arch).split(".")[-1]
    threads = int(cfg.cpu_max_num_threads) if name in ("x64", "arm64") else 0
    cache = str(cfg.offline_cache_file_path) if cfg.offline_cache else None
    return RuntimeInfo(arch=name, requested=name, threads=threads, cache=cache)


def ensure(arch: str = "cpu") -> RuntimeInfo:
    """Start Taichi on ``arch`` unless it is already running (any arch)."""
    info = current()
    return info if info is not None else init(arch)


def has_f64_atomics() -> bool:
    """Whether the running backend adds f64 atomically (diagnostics sums use f64 there).

    Metal has no f64 at all; everywhere else Taichi provides f64 atomics (natively or
    by compare-and-swap). Before :func:`init` this answers for the CPU.
    """
    info = current()
    return info is None or info.arch != "metal"


def divergent_atomics_safe() -> bool:
    """Whether atomics inside a loop whose trip count differs between neighbouring
    threads are applied exactly on the running backend (where not, kernels that append
    to other particles' lists pull instead of push: no atomics in such loops).

    On Vulkan (Mesa lavapipe, Taichi 1.7.4) they are not: ``for k in range(m_i):
    c[i] += 1`` with m_i varying from thread to thread loses about 1 % of the adds, and
    appends to other threads' lists lost half, while the same loop with a plain local
    sum is exact. A loop of one length for all threads with the test inside was exact
    in one case and lost adds in another (with a field read in the loop), so it is no
    fix. The LLVM backends (CPU, CUDA) are exact. Before :func:`init` this answers for
    the CPU.
    """
    info = current()
    return info is None or info.arch in ("x64", "arm64", "cuda", "amdgpu")
