"""The only place that calls ``ti.init``.

Backends: ``cpu`` (x64/arm64), ``gpu`` (best available GPU, CPU fallback),
``cuda``, ``vulkan``, ``metal``. Default precision is f32.
"""
from __future__ import annotations

import contextlib
import io
import logging
import os
from dataclasses import dataclass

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
    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")
    import taichi as ti

    ti_arch = {"cpu": ti.cpu, "gpu": ti.gpu, "cuda": ti.cuda,
               "vulkan": ti.vulkan, "metal": ti.metal}[arch]
    kwargs = dict(arch=ti_arch, default_fp=ti.f32, default_ip=ti.i32,
                  log_level=ti.WARN, debug=debug, offline_cache=True,
                  random_seed=0)
    if threads is not None:
        kwargs["cpu_max_num_threads"] = int(threads)
    if device_memory_GB is not None:
        kwargs["device_memory_GB"] = float(device_memory_GB)
    # ti.init prints "Starting on arch=..." with print(); keep the library quiet.
    with contextlib.redirect_stdout(io.StringIO()):
        ti.init(**kwargs)
    got = ti.lang.impl.current_cfg().arch
    name = str(got).split(".")[-1]
    if arch in ("cuda", "vulkan", "metal") and name != arch:
        raise BackendUnavailable(f"backend {arch!r} is not available here (Taichi fell back to {name})")
    info = current()
    info = RuntimeInfo(arch=info.arch, requested=arch, threads=info.threads)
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
