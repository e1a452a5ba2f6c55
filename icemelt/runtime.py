"""The only place that calls ``ti.init``.

Backends: ``cpu`` (x64/arm64), ``gpu`` (best available GPU, CPU fallback),
``cuda``, ``vulkan``, ``metal``. Default precision is f32.

A GPU backend is first started in a child process (:func:`probe`): on a machine
without a working driver ``ti.init`` can crash the process (a segmentation fault)
instead of raising, and a crashed child only means "not available here". Taichi's
own log lines (``[W] ...``, written by its C++ logger straight to the process's
stderr) are kept off the terminal: warnings only with INFO logging on, and what
``ti.init`` prints goes to this module's log.
"""
from __future__ import annotations

import contextlib
import io
import logging
import os
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from typing import Optional, Tuple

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
    import ctypes.util
    import platform

    if platform.system() == "Darwin" and platform.machine() == "arm64":
        return "metal"
    if ctypes.util.find_library("cuda") is not None:
        return "cuda"
    return "cpu"


@dataclass(frozen=True)
class RuntimeInfo:
    """What :func:`init` started: backend name as Taichi reports it and CPU threads."""

    arch: str
    requested: str
    threads: int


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
    import taichi as ti

    ti_arch = {"cpu": ti.cpu, "gpu": ti.gpu, "cuda": ti.cuda,
               "vulkan": ti.vulkan, "metal": ti.metal}[arch]
    kwargs = dict(arch=ti_arch, default_fp=ti.f32, default_ip=ti.i32,
                  log_level=ti.WARN if log.isEnabledFor(logging.INFO) else ti.ERROR,
                  debug=debug, offline_cache=True,
                  random_seed=0)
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
    info = current()
    info = RuntimeInfo(arch=info.arch, requested=requested, threads=info.threads)
    log.info("taichi started on %s (%d CPU threads)", info.arch, info.threads)
    return info


def current() -> RuntimeInfo | None:
    """The running backend as Taichi reports it, or None before :func:`init`."""
    import taichi as ti

    if ti.lang.impl.get_runtime().prog is None:
        return None
    cfg = ti.lang.impl.current_cfg()
    name = str(cfg.arch).split(".")[-1]
    threads = int(cfg.cpu_max_num_threads) if name in ("x64", "arm64") else 0
    return RuntimeInfo(arch=name, requested=name, threads=threads)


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
