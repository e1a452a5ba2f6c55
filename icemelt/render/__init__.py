"""Pictures of a run (docs/rendering.md).

* :mod:`icemelt.render.pathtracer` -- the Taichi path tracer: camera, BVH over the
  frame's triangles, dielectric ice and water, sky and sun, tone mapping;
* :mod:`icemelt.render.raster` -- GGUI offscreen previews of particles;
* :mod:`icemelt.render.frames` -- frame PNGs, video.mp4, surface meshes per frame;
* :mod:`icemelt.render.rerender` -- ``icemelt render`` (re-rendering a run);
* :mod:`icemelt.render.outputs` -- :class:`FrameOutputs`, the per-frame hook of the run loop.

Importing this package does not import Taichi; the submodules above that run
kernels do, and need :func:`icemelt.runtime.init` before use. See docs/rendering.md.
"""
from icemelt.render.frames import (
    FRAMES_DIR, MESH_FORMATS, RENDER_MODES, VIDEO_FILE, FrameRenderer, RenderError,
    remove_stale_outputs, write_png, write_video)
from icemelt.render.rerender import RerenderResult, rerender_run
from icemelt.render.outputs import FrameOutputs

__all__ = ["FRAMES_DIR", "MESH_FORMATS", "RENDER_MODES", "VIDEO_FILE", "FrameOutputs",
           "FrameRenderer", "RenderError", "RerenderResult", "remove_stale_outputs",
           "rerender_run", "write_png", "write_video"]
