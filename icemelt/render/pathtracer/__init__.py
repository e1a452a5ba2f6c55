"""A Taichi path tracer for ice and water (see docs/rendering.md).

:class:`PathTracer` renders one scene's frames: set the frame's meshes with
:meth:`PathTracer.set_meshes`, then :meth:`PathTracer.render` returns linear
radiance and :func:`to_srgb8` the display pixels. :class:`BVH` is the
acceleration structure (binned SAH), usable on its own for ray queries.
"""
from icemelt.render.pathtracer.bvh import BVH, BuildStats
from icemelt.render.pathtracer.camera import CameraFrame, camera_frame, default_view
from icemelt.render.pathtracer.tracer import PathTracer
from icemelt.render.pathtracer.materials import material_table
from icemelt.render.pathtracer.sky import SkyError, read_radiance_hdr, read_sky_image, sky_image
from icemelt.render.pathtracer.tonemap import aces, filmic, srgb_decode, srgb_encode, tone_map, to_srgb8

__all__ = ["BVH", "BuildStats", "CameraFrame", "PathTracer", "SkyError", "aces",
           "camera_frame", "default_view", "filmic", "material_table", "read_radiance_hdr",
           "read_sky_image", "sky_image", "srgb_decode", "srgb_encode", "to_srgb8", "tone_map"]
