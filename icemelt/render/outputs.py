"""The per-frame outputs of a run: the frame's picture, surface meshes per kind and the
files for other tools (handed in by the run loop), in the run folder's layout
(:mod:`icemelt.render.frames`)."""
from pathlib import Path
from typing import Iterable, List, Optional, Sequence

from icemelt.render.frames import (FRAMES_DIR, MESH_FORMATS, MESHES_DIR, RENDER_MODES,
                                   SURFACE_KINDS, VIDEO_FILE, FrameRenderer, RenderError,
                                   _mesh_io, _surfaces_api, frame_png, output_folder, write_png,
                                   write_video)


class _NoInterop:
    """No files for other tools."""

    needs_surfaces = False
    active = False

    def write(self, frame, arrays, surfaces) -> List[Path]:
        return []


class FrameOutputs:
    """The per-frame hook of ``icemelt run``: a picture per frame (``render`` path or
    raster; none for no pictures), surface meshes per kind in ``mesh_formats``
    (``mesh-ply``, ``obj``) and the files for other tools through ``interop`` (an
    :class:`icemelt.export.interop.InteropExports` the run loop makes, or None: it is
    handed the frame's particles and surfaces). Checks up front that what is asked can be made, so a run
    fails before simulating, not at its first frame."""

    def __init__(self, loaded, run_root, *, render: str = "none",
                 mesh_formats: Iterable[str] = (), spp: Optional[int] = None,
                 resolution: Optional[Sequence[int]] = None, model=None, interop=None):
        if render not in RENDER_MODES:
            raise RenderError(f"unknown render mode {render!r}; choose {', '.join(RENDER_MODES)}")
        self.root = Path(run_root)
        if render != "none":
            output_folder(self.root, FRAMES_DIR)
        self.mesh_formats = list(dict.fromkeys(mesh_formats))
        bad = [f for f in self.mesh_formats if f not in MESH_FORMATS]
        if bad:
            raise RenderError(f"unknown mesh format {bad[0]!r}; choose {', '.join(MESH_FORMATS)}")
        self.loaded = loaded
        self.renderer = None if render == "none" else FrameRenderer(
            loaded, render, spp=spp, resolution=resolution,
            meshes=model.object_meshes if model is not None else None)
        self.interop = interop if interop is not None else _NoInterop()
        if self.mesh_formats:
            output_folder(self.root, MESHES_DIR)
            self._mesh_path, self._write_mesh = _mesh_io()
        if self.mesh_formats or self.interop.needs_surfaces:
            self._surfaces_by_kind = _surfaces_api()
        self.pngs: List[Path] = []

    @property
    def active(self) -> bool:
        return self.renderer is not None or bool(self.mesh_formats) or self.interop.active

    def _surfaces(self, arrays):
        if self.renderer is not None and self.renderer.mode == "path":
            return self.renderer.surfaces(arrays)
        scene = self.loaded.scene
        return self._surfaces_by_kind(arrays, scene.spacing, scene.surface.grid_spacing,
                                      kinds=SURFACE_KINDS)

    def write(self, frame: int, arrays) -> List[Path]:
        """Write frame ``frame``'s meshes and picture; returns the files written."""
        written: List[Path] = []
        need_surfaces = (self.mesh_formats or self.interop.needs_surfaces
                         or (self.renderer is not None and self.renderer.mode == "path"))
        surfaces = self._surfaces(arrays) if need_surfaces else None
        for fmt in self.mesh_formats:
            for kind, mesh in surfaces.items():
                path = Path(self._mesh_path(self.root, kind, frame, MESH_FORMATS[fmt]))
                path.parent.mkdir(parents=True, exist_ok=True)
                self._write_mesh(path, mesh)
                written.append(path)
        written += self.interop.write(frame, arrays, surfaces)
        if self.renderer is not None:
            png = write_png(frame_png(self.root, frame), self.renderer.picture(arrays, surfaces))
            self.pngs.append(png)
            written.append(png)
        return written

    def finish(self, fps: float) -> Optional[Path]:
        """Write video.mp4 from the frames when there are two or more; returns its path."""
        if len(self.pngs) < 2:
            return None
        return write_video(self.pngs, self.root / VIDEO_FILE, fps)

