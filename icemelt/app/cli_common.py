"""What the commands of :mod:`icemelt.app.cli` and :mod:`icemelt.app.run_command` share:
exit codes, starting Taichi, the command line's scene overrides, ``--strict``."""
from __future__ import annotations

from typing import List, Optional

from icemelt import runtime
from icemelt.scene import SceneError, with_overrides

EXIT_OK, EXIT_IO, EXIT_USAGE, EXIT_BLOWUP, EXIT_INTERRUPT = 0, 1, 2, 3, 130
_CPU_ARCHES = ("x64", "arm64")
_GPU_ARCHES = ("cuda", "vulkan", "metal", "opengl", "gles", "dx11", "dx12", "amdgpu")


def start_taichi(arch: str) -> runtime.RuntimeInfo:
    """Reuse a running Taichi if it is already on ``arch``; otherwise (re)start it."""
    want = runtime.default_arch() if arch == runtime.AUTO else arch
    cur = runtime.current()
    if cur is not None and (cur.arch == want or (want == "cpu" and cur.arch in _CPU_ARCHES)
                            or (want == "gpu" and cur.arch in _GPU_ARCHES)):
        return cur
    return runtime.init(arch)  # "auto" falls back to the CPU with a warning


def scene_with_overrides(loaded, frames: Optional[int], out: Optional[str],
                         export: Optional[List[str]], render: Optional[str] = None,
                         checkpoint_every: Optional[int] = None):
    """``loaded`` with the command line's --frames/--out/--export/--render/--checkpoint-every
    written into the scene and validated like the file, so scene.yaml records what was run."""
    return with_overrides(loaded, {
        "time.frames": frames, "output.dir": None if out is None else str(out),
        "output.export": None if export is None else list(export), "render.mode": render,
        "output.checkpoint_every": checkpoint_every}, source="command line")


def refuse_overlaps(loaded, built) -> None:
    """``--strict``: the first overlap of two objects as the one error line (objects
    in water blocks are what water blocks are for)."""
    bad = [ov for ov in built.overlaps if not ov.in_water_block]
    if bad:
        more = len(bad) - 1
        raise SceneError(str(loaded.path), "objects", bad[0].describe()
                         + (f"; and {more} more overlap{'s' if more > 1 else ''}" if more else "")
                         + " (--strict)")


def blowup_line(e) -> str:
    return (f"icemelt: error: {' '.join(str(e).split())} [stage {e.stage}, frame {e.frame}, "
            f"{e.n_bad} bad particles]")
