"""``icemelt render``: a finished run rendered again from its ``particles/NNNNN.npz``
and ``scene.yaml`` into ``frames/NNNNN.png`` and ``video.mp4``, without simulating; the
particle files read back with one clear error each (:func:`read_particle_file`)."""
import logging
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from icemelt.render.frames import (FRAMES_DIR, VIDEO_FILE, FrameRenderer, RenderError,
                                   frame_png, output_folder, write_png, write_video)
from icemelt.io import RunDirError
from icemelt.scene import SceneError, load_scene
from icemelt.core.state import KIND_NAMES

log = logging.getLogger(__name__)

_NPZ = re.compile(r"^(\d{5,})\.npz$")


@dataclass(frozen=True)
class RerenderResult:
    """What :func:`rerender_run` wrote: the PNGs, the video (or None), the mode."""

    frames: Tuple[Path, ...]
    video: Optional[Path]
    mode: str


def run_frames(run_root) -> List[Tuple[int, Path]]:
    """(frame, particles/NNNNN.npz) of a run folder, in frame order."""
    folder = Path(run_root) / "particles"
    if not folder.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _NPZ.match(p.name))]
    return sorted(found)


def load_run(run_root):
    """The run's LoadedScene and its (frame, npz path) list; raises RunDirError when
    ``run_root`` is not a run folder (no scene.yaml, or no particles/NNNNN.npz)."""

    root = Path(run_root)
    if not root.is_dir():
        raise RunDirError(f"{str(root)!r} is not a run folder (no such folder)")
    scene_file = root / "scene.yaml"
    if not scene_file.is_file():
        raise RunDirError(f"{str(root)!r} is not a run folder (no scene.yaml)")
    frames = run_frames(root)
    if not frames:
        raise RunDirError(f"{str(root)!r} holds no particles/NNNNN.npz to render "
                          "(run with --export npz)")
    try:
        loaded = load_scene(scene_file)
    except SceneError as err:
        raise RunDirError(f"{str(root)!r}: its scene.yaml is not valid: {err}") from None
    return loaded, frames


def read_particle_file(path) -> Dict[str, np.ndarray]:
    """x (N, 3), kind (N,) and obj (N,) of a particle file; raises RenderError naming
    the file when it is truncated, not an npz archive or holds other arrays."""

    try:
        with np.load(path, allow_pickle=False) as d:
            out = {k: np.asarray(d[k]) for k in ("x", "kind", "obj")}
    except KeyError as e:
        raise RenderError(f"{path}: not a particle file of icemelt run (no {e.args[0]!r})") from None
    except Exception as e:  # zipfile.BadZipFile, ValueError, OSError, EOFError ...
        raise RenderError(f"{path}: not a readable particle file ({type(e).__name__}: "
                          f"{' '.join(str(e).split())[:160]})") from None
    x, kind, obj = out["x"], out["kind"], out["obj"]
    n = x.shape[0] if x.ndim == 2 else -1
    if (x.shape != (n, 3) or kind.shape != (n,) or obj.shape != (n,)
            or not np.issubdtype(x.dtype, np.floating) or not np.issubdtype(kind.dtype, np.integer)):
        raise RenderError(f"{path}: not a particle file of icemelt run (arrays x {x.shape}, "
                          f"kind {kind.shape}, obj {obj.shape})")
    if not np.isfinite(x).all():
        raise RenderError(f"{path}: particle positions are not finite")
    if n and (kind.min() < 0 or kind.max() >= len(KIND_NAMES)):
        raise RenderError(f"{path}: kind holds values outside 0..{len(KIND_NAMES) - 1}")
    return out


def rerender_run(run_root, *, mode: Optional[str] = None, spp: Optional[int] = None,
                 resolution: Optional[Sequence[int]] = None) -> RerenderResult:
    """Render every particles/NNNNN.npz of a finished run again into frames/NNNNN.png
    (and video.mp4 when more than one), without simulating.

    mode: path or raster (default: the run's render.mode, path when that is none).
    """
    loaded, frames = load_run(run_root)
    scene = loaded.scene
    if mode is None:
        mode = scene.render.mode if scene.render.mode != "none" else "path"
    for _, npz in frames:  # every file readable before any picture is replaced
        read_particle_file(npz)
    root = Path(run_root)
    output_folder(root, FRAMES_DIR)
    renderer = FrameRenderer(loaded, mode, spp=spp, resolution=resolution)
    (root / FRAMES_DIR).mkdir(parents=True, exist_ok=True)
    pngs = []
    for frame, npz in frames:
        pngs.append(write_png(frame_png(root, frame), renderer.picture(read_particle_file(npz))))
        log.info("rendered frame %d (%s) -> %s%s", frame, mode, pngs[-1], "".join(
            f", {k} {v:.2f} s" for k, v in renderer.last_times.items()))
    return RerenderResult(frames=tuple(pngs), video=run_video(pngs, root, scene), mode=mode)


def run_video(pngs: Sequence[Path], root: Path, scene) -> Optional[Path]:
    """video.mp4 of a re-rendered run from its PNGs (two or more), at the scene's output
    rate; with fewer pictures an old video.mp4 is removed. Returns the video or None."""
    if len(pngs) > 1:
        return write_video(pngs, root / VIDEO_FILE, scene.time.fps / scene.output.every)
    if (root / VIDEO_FILE).is_file():
        (root / VIDEO_FILE).unlink()
    return None
