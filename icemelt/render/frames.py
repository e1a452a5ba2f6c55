"""Pictures and meshes of a run: frame PNGs, ``video.mp4``, per-kind surface meshes.

Files, in the run folder (docs/cli.md, "Run folder")::

    frames/00000.png        one picture per output frame (8-bit sRGB PNG)
    video.mp4               the frames at scene.time.fps / output.every, H.264 (imageio-ffmpeg),
                            written when there is more than one frame
    meshes/ice_00000.ply    marching-cubes surfaces per kind (ice, water) and frame,
    meshes/water_00000.obj  as PLY (``mesh-ply``) or Wavefront OBJ (``obj``)

:class:`FrameOutputs` (:mod:`icemelt.render.outputs`) is the per-frame hook of
``icemelt run``; :func:`icemelt.render.rerender.rerender_run` renders a finished run
again from ``particles/NNNNN.npz`` and its ``scene.yaml``. Both need a running Taichi
(:mod:`icemelt.runtime`).
"""
import logging
import os
import re
import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import imageio.v2 as iio2
import imageio.v3 as iio
import numpy as np

from icemelt import runtime
from icemelt.io.meshes import mesh_path, write_mesh
from icemelt.render.denoise import Denoiser, DenoiseUnavailable
from icemelt.render.pathtracer.sky import SkyError
from icemelt.render.pathtracer.tracer import PathTracer
from icemelt.render.raster import Rasterizer
from icemelt.scene.render_schema import Render
from icemelt.sim import limits
from icemelt.sim.builder import object_meshes
from icemelt.sim.limits import PATH_TRACER_BYTES, PIXEL_BYTES, gib
from icemelt.surface import surfaces_by_kind
from pydantic import ValidationError

log = logging.getLogger(__name__)

FRAMES_DIR = "frames"
MESHES_DIR = "meshes"
VIDEO_FILE = "video.mp4"
#: Values of ``--render`` / ``render.mode``.
RENDER_MODES = ("path", "raster", "none")
#: Mesh export names and the file suffix each writes.
MESH_FORMATS = {"mesh-ply": "ply", "obj": "obj"}
#: Kinds that get a surface mesh per frame.
SURFACE_KINDS = ("ice", "water")
_FRAME_PNG = re.compile(r"^\d{5,}\.png$")
_MESH_FILE = re.compile(r"^(ice|water)_\d{5,}\.(ply|obj)$")


class RenderError(ValueError):
    """Pictures or meshes cannot be made as asked (message is one line)."""


# ------------------------------------------------------------------------ files


def output_folder(run_root, name: str) -> Path:
    """``run_root/name`` (frames, meshes) made as a folder; raises RenderError when a
    file of that name is in the way (nothing is written then)."""
    folder = Path(run_root) / name
    if folder.exists() and not folder.is_dir():
        raise RenderError(f"{folder} is a file, but pictures and meshes go into a folder of "
                          f"that name; move or delete the file")
    return folder


def frame_png(run_root, frame: int) -> Path:
    return Path(run_root) / FRAMES_DIR / f"{int(frame):05d}.png"


def write_png(path, rgb8: np.ndarray) -> Path:
    """Write an (h, w, 3) uint8 picture as PNG, through a temporary file and a rename."""

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}.png")
    try:
        iio.imwrite(tmp, np.ascontiguousarray(rgb8, dtype=np.uint8))
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_video(pngs: Sequence[Path], path, fps: float) -> Path:
    """Encode the PNG files ``pngs`` (in order, same size) as H.264 MP4 at ``fps`` (1/s).

    Odd widths or heights are padded by one black pixel (yuv420p needs even sizes).
    """

    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}.mp4")
    try:
        writer = iio2.get_writer(str(tmp), format="FFMPEG", fps=float(fps), codec="libx264",
                                 pixelformat="yuv420p", macro_block_size=1,
                                 ffmpeg_log_level="error")
        try:
            for p in pngs:
                img = np.asarray(iio.imread(p))[..., :3]
                h, w = img.shape[:2]
                if h % 2 or w % 2:
                    img = np.pad(img, ((0, h % 2), (0, w % 2), (0, 0)))
                writer.append_data(img)
        finally:
            writer.close()
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def remove_stale_outputs(run_root) -> int:
    """Delete frames/NNNNN.png, video.mp4 and meshes/<kind>_NNNNN.* of an earlier run;
    returns how many files went. Other files are left alone (the run loop removes the
    USD / VTK files, :func:`icemelt.export.interop.remove_stale`)."""
    root = Path(run_root)
    gone = 0
    for folder, pattern in ((root / FRAMES_DIR, _FRAME_PNG), (root / MESHES_DIR, _MESH_FILE)):
        if folder.is_dir():
            for p in folder.iterdir():
                if pattern.match(p.name) and p.is_file():
                    p.unlink()
                    gone += 1
    video = root / VIDEO_FILE
    if video.is_file():
        video.unlink()
        gone += 1
    if gone:
        log.info("removed %d picture/mesh files of an earlier run in %s", gone, root)
    return gone


def full_quality_args() -> str:
    """``icemelt render`` flags for final pictures: the render section's default
    resolution and samples (a scene's own values are often preview settings)."""

    fields = Render.model_fields
    w, h = fields["resolution"].default
    return f"--resolution {w} {h} --spp {fields['spp'].default}"


# ---------------------------------------------------------------- scene helpers


def _surfaces_api():
    """The marching cubes of :mod:`icemelt.surface` (surfaces of every kind)."""
    return surfaces_by_kind


def _mesh_io():
    """(mesh_path, write_mesh) of :mod:`icemelt.io.meshes`."""
    return mesh_path, write_mesh


def domain_bounds(scene) -> Tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of the scene's domain box (m)."""
    return np.asarray(scene.domain.lo, np.float64), np.asarray(scene.domain.hi, np.float64)


def static_meshes(loaded, meshes: Optional[Sequence] = None) -> List[Tuple[object, str]]:
    """(trimesh.Trimesh, "solid") for every solid object of the scene, in world
    coordinates (solids do not move, so they are built once per run). ``meshes``: the
    objects' world meshes as the model builder loaded them (loaded here if None)."""
    if meshes is None:

        meshes = object_meshes(loaded)
    return [(m, "solid") for obj, m in zip(loaded.scene.objects, meshes) if obj.kind == "solid"]


def with_overrides(render, spp: Optional[int] = None,
                   resolution: Optional[Sequence[int]] = None):
    """``scene.render`` with --spp / --resolution applied (validated)."""
    upd = {}
    if spp is not None:
        upd["spp"] = int(spp)
    if resolution is not None:
        upd["resolution"] = tuple(int(v) for v in resolution)
    if not upd:
        return render

    try:
        return type(render).model_validate({**render.model_dump(), **upd})
    except ValidationError as err:
        e = err.errors()[0]
        where = ".".join(str(p) for p in e["loc"])
        raise RenderError(f"render.{where}: {e['msg']}") from None


def check_picture_memory(resolution: Sequence[int], mode: str) -> int:
    """Host bytes the pictures of ``resolution`` (w, h) need in ``mode``; raises
    RenderError before anything is allocated when that is more than 90 % of the memory
    the system has available. Samples per pixel need no memory (they accumulate)."""

    w, h = (int(v) for v in resolution)
    need = (PIXEL_BYTES * w * h + PATH_TRACER_BYTES if mode == "path"
            else RASTER_PIXEL_BYTES * w * h)
    have = limits.available_memory_bytes()
    if have and need > 0.9 * have:
        raise RenderError(f"a {w} x {h} picture needs about {gib(need)} GiB to render ({mode}), "
                          f"but only {have / 2**30:.1f} GiB is available; use a smaller "
                          f"--resolution or render.resolution")
    return need


#: Host bytes per pixel of a raster preview: GGUI's image, its copy, the 8-bit picture.
RASTER_PIXEL_BYTES = 4 * 4 + 3


# ---------------------------------------------------------------------- frames


class FrameRenderer:
    """One frame's particles to one picture, ``mode`` path (surfaces, path tracer) or
    raster (GGUI particles). Settings come from ``loaded.scene.render`` with
    ``spp``/``resolution`` overriding it."""

    def __init__(self, loaded, mode: str, *, spp: Optional[int] = None,
                 resolution: Optional[Sequence[int]] = None, meshes: Optional[Sequence] = None):
        if mode not in ("path", "raster"):
            raise RenderError(f"unknown render mode {mode!r}; choose path or raster")
        self.loaded = loaded
        self.scene = loaded.scene
        self.mode = mode
        self.settings = with_overrides(self.scene.render, spp, resolution)
        check_picture_memory(self.settings.resolution, mode)
        bounds = domain_bounds(self.scene)
        self._surfaces_by_kind = None
        self._oidn = None
        self.last_times: Dict[str, float] = {}
        if mode == "path":

            self._surfaces_by_kind = _surfaces_api()
            try:
                self.tracer = PathTracer(self.settings, bounds=bounds, resolve=loaded.resolve)
            except SkyError as err:
                raise RenderError(str(err)) from None
            self._static = static_meshes(loaded, meshes)
            self.last_build = None
            self.denoised = bool(self.settings.denoise)
            if self.denoised:
                self._start_denoiser()
        else:

            r = self.settings.raster
            radius = r.particle_radius if r.particle_radius is not None else 0.5 * self.scene.spacing
            try:
                self.raster = Rasterizer(self.settings.resolution, self.settings.camera, bounds,
                                         radius, r.background)
            except RuntimeError as err:  # Taichi's error when GGUI finds no Vulkan device
                raise RenderError(f"raster preview needs a Vulkan device for GGUI "
                                  f"(Mesa lavapipe on CPUs): {' '.join(str(err).split())}") from None

    def surfaces(self, arrays) -> Dict[str, object]:
        """Surface mesh per kind (ice, water) of one frame, as trimesh.Trimesh (m)."""
        if self._surfaces_by_kind is None:
            self._surfaces_by_kind = _surfaces_api()
        return self._surfaces_by_kind(arrays, self.scene.spacing, self.scene.surface.grid_spacing,
                                      kinds=SURFACE_KINDS)

    def picture(self, arrays, surfaces: Optional[Dict[str, object]] = None) -> np.ndarray:
        """(h, w, 3) uint8 sRGB picture of one frame; ``arrays`` as from
        ``Particles.to_numpy()`` or a particles/NNNNN.npz file."""
        if self.mode == "raster":
            return self.raster.render(arrays["x"], arrays["kind"], arrays.get("obj"))
        return self.tracer.to_srgb8(self.radiance(arrays, surfaces))

    def radiance(self, arrays, surfaces: Optional[Dict[str, object]] = None) -> np.ndarray:
        """(h, w, 3) float32 linear radiance of one path-traced frame, denoised when
        ``render.denoise`` is on (:mod:`icemelt.render.denoise`)."""
        t0 = time.perf_counter()
        if surfaces is None:
            surfaces = self.surfaces(arrays)
        t1 = time.perf_counter()
        meshes = [(m, k) for k, m in surfaces.items()] + self._static
        self.last_build = self.tracer.set_meshes(meshes)
        t2 = time.perf_counter()
        hdr = self.tracer.render()
        t3 = time.perf_counter()
        if self.denoised:

            try:
                hdr = self._oidn(hdr, *self.tracer.features())
            except DenoiseUnavailable as err:  # the filter failed on this device
                self.denoised = False
                log.warning("pictures from here on are not denoised: %s",
                            " ".join(str(err).split()))
        t4 = time.perf_counter()
        self.last_times = {"surfaces": t1 - t0, "bvh": t2 - t1, "trace": t3 - t2,
                           "denoise": t4 - t3}
        return hdr

    def _start_denoiser(self) -> None:
        """The OIDN filters for ``render.denoise``; when OIDN cannot be had (pyoidn
        fails to import, no device), the pictures are made without denoising
        (``denoised`` False, recorded in log.jsonl) after one warning."""

        info = runtime.current()
        try:
            self._oidn = Denoiser(info.arch if info is not None else None,
                                  quality=self.settings.denoise_quality)
        except DenoiseUnavailable as err:
            self.denoised = False
            log.warning("pictures are not denoised: %s (render.denoise: false silences this)",
                        " ".join(str(err).split()))
