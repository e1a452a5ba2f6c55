"""The path tracer's host side: materials, lights and camera of a scene fixed, geometry
per frame, samples added by the kernel of :mod:`.integrator` (docs/rendering.md)."""
import logging
import math
from typing import Iterable, Optional, Sequence, Tuple

import numpy as np
import taichi as ti

from icemelt.render.pathtracer.bvh import BVH, BuildStats, smooth_corner_normals
from icemelt.render.pathtracer.camera import camera_frame
from icemelt.render.pathtracer.hits import Frame
from icemelt.render.pathtracer import integrator as _kernels
from icemelt.render.pathtracer.integrator import PATHS_PER_LAUNCH, Camera, Launch, row_order_step
from icemelt.render.pathtracer.materials import MATERIAL_OF_KIND, material_table
from icemelt.render.pathtracer.sky import sky_image
from icemelt.render.pathtracer.tonemap import to_srgb8

log = logging.getLogger(__name__)

vec3 = ti.math.vec3


class PathTracer:
    """Frames of one scene: materials, lights and camera fixed, geometry per frame.

    ``render`` is the scene's :class:`~icemelt.scene.render_schema.Render`; ``bounds``
    the (lo, hi) box (m) used for the default camera, the default ground height
    (lo z) and the ray offset; ``resolve`` maps the sky image path of the scene to a
    file. Needs a running Taichi (``icemelt.runtime``).
    """

    def __init__(self, render, bounds: Optional[Tuple[Sequence[float], Sequence[float]]] = None,
                 resolve=None, resolution: Optional[Sequence[int]] = None):
        self.settings = render
        lo, hi = bounds if bounds is not None else ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
        self.lo = np.asarray(lo, np.float64)
        self.hi = np.asarray(hi, np.float64)
        self.resolution = tuple(int(v) for v in (resolution or render.resolution))
        w, h = self.resolution
        self.camera = camera_frame(render.camera, self.resolution, self.lo, self.hi)
        self.bvh = BVH()
        self._mats = ti.ndarray(vec3, material_table(render).shape[:2])
        self._mats.from_numpy(material_table(render))
        img = sky_image(render.sky, resolve)
        self._sky = ti.ndarray(vec3, img.shape[:2])
        self._sky.from_numpy(np.ascontiguousarray(img, np.float32))
        self._accum = ti.ndarray(vec3, (h, w))
        self._albedo = ti.ndarray(vec3, (h, w))
        self._normal = ti.ndarray(vec3, (h, w))
        self._clamped = ti.ndarray(ti.f32, (2,))
        self._row_step = row_order_step(h)
        self.samples = 0
        extent = float(np.max(self.hi - self.lo))
        self.eps = 2e-5 * max(extent, 1e-3)
        g = render.ground
        self.ground_z = float(self.lo[2] if g.height is None else g.height)
        self._ground_on = 1 if g.enabled else 0
        sun = render.sun
        sd = np.asarray(sun.direction, np.float64)
        sd /= np.linalg.norm(sd)
        half = math.radians(sun.angular_size) / 2
        one_minus_cos = 2.0 * math.sin(half / 2) ** 2  # 1 - cos(half), no cancellation
        solid_angle = 2 * math.pi * one_minus_cos
        self._sun = ti.math.vec4(*sd, one_minus_cos)
        self._sun_radiance = vec3(*(np.asarray(sun.color) * sun.intensity / solid_angle))
        self.set_meshes([])

    # -- geometry ------------------------------------------------------------------
    def set_meshes(self, meshes: Iterable[Tuple[object, str]]) -> BuildStats:
        """Replace the geometry by ``meshes``: (trimesh.Trimesh, kind) pairs with kind
        ``ice``, ``water`` or ``solid``; rebuilds the BVH and clears the samples."""
        corners, normals, mats = [], [], []
        for mesh, kind in meshes:
            if kind not in MATERIAL_OF_KIND:
                raise ValueError(f"unknown mesh kind {kind!r}; use one of {', '.join(MATERIAL_OF_KIND)}")
            faces = np.asarray(mesh.faces, np.int64)
            if len(faces) == 0:
                continue
            verts = np.asarray(mesh.vertices, np.float64)
            corners.append(verts[faces].astype(np.float32))
            normals.append(smooth_corner_normals(verts, faces, np.asarray(mesh.vertex_normals)))
            mats.append(np.full(len(faces), MATERIAL_OF_KIND[kind], np.int32))
        if corners:
            stats = self.bvh.build(np.concatenate(corners), np.concatenate(normals),
                                   np.concatenate(mats))
        else:
            stats = self.bvh.build(np.zeros((0, 3, 3), np.float32))
        self.reset()
        return stats

    @property
    def n_triangles(self) -> int:
        return self.bvh.n

    # -- sampling ------------------------------------------------------------------
    def reset(self) -> None:
        self._accum.fill(0.0)
        self._albedo.fill(0.0)
        self._normal.fill(0.0)
        self._clamped.fill(0.0)
        self.samples = 0

    def add_samples(self, spp: int) -> None:
        """Add ``spp`` samples per pixel to the running mean."""
        w, h = self.resolution
        per_launch = max(1, PATHS_PER_LAUNCH // (w * h))
        s = self.settings
        eye, basis, film = self.camera.kernel_args()
        b = self.bvh
        left = int(spp)
        while left > 0:
            n = min(per_launch, left)
            frame = Frame(n_tri=b.n, ground_on=self._ground_on, ground_z=self.ground_z,
                          sky_rot=math.radians(s.sky.rotation),
                          sun=self._sun, sun_radiance=self._sun_radiance,
                          max_depth=int(s.max_depth), eps=float(self.eps),
                          transparent_shadows=1 if s.transparent_shadows else 0)
            launch = Launch(first_sample=self.samples, n_samples=n, seed=int(s.seed),
                            clamp=0.0 if s.clamp is None else float(s.clamp),
                            row_step=self._row_step)
            _kernels._trace(self._accum, self._albedo, self._normal, self._clamped, b.wide, b.blocks,
                   b.tri, b.tri_nrm, b.tri_mat, self._mats, self._sky, frame, launch,
                   Camera(eye=eye, basis=basis, film=film), _kernels._side_by_side())
            self.samples += n
            left -= n

    def radiance(self) -> np.ndarray:
        """Mean radiance so far, (height, width, 3) float32 (ru), row 0 at the top."""
        if self.samples == 0:
            raise RuntimeError("no samples yet: call add_samples first")
        return self._accum.to_numpy() / np.float32(self.samples)

    def features(self) -> Tuple[np.ndarray, np.ndarray]:
        """Mean first-hit albedo and normal so far, each (height, width, 3) float32.

        Both are taken at the first diffuse/glossy vertex of each path, through the
        dielectric reflections and refractions before it (weighted by the path
        throughput up to there), as denoisers expect for specular surfaces; a path
        that leaves the scene gives the sky radiance (clipped to 1) as albedo and a
        zero normal. The normal is world space and faces the incoming ray.
        """
        if self.samples == 0:
            raise RuntimeError("no samples yet: call add_samples first")
        inv = np.float32(1.0 / self.samples)
        return self._albedo.to_numpy() * inv, self._normal.to_numpy() * inv

    def clamp_stats(self) -> Tuple[int, float]:
        """(samples clamped by ``render.clamp``, radiance they lost summed over pixels
        and channels in ru per sample) since the last :meth:`reset`."""
        n, lost = self._clamped.to_numpy()
        return int(n), float(lost)

    def render(self, spp: Optional[int] = None) -> np.ndarray:
        """Clear, trace ``spp`` (default ``settings.spp``) samples, return :meth:`radiance`.

        With ``render.clamp`` set, logs how many samples were clamped and the share
        of the picture's energy they lost."""
        self.reset()
        self.add_samples(self.settings.spp if spp is None else spp)
        hdr = self.radiance()
        if self.settings.clamp is not None:
            n, lost = self.clamp_stats()
            if n:
                kept = float(hdr.sum(dtype=np.float64)) * self.samples
                log.info("render.clamp %g: %d of %d samples clamped, %.3g %% of the energy "
                         "removed", self.settings.clamp, n, hdr.shape[0] * hdr.shape[1]
                         * self.samples, 100.0 * lost / max(kept + lost, 1e-30))
        return hdr

    def to_srgb8(self, hdr: np.ndarray) -> np.ndarray:
        """(h, w, 3) uint8 display pixels with the scene's tone curve and exposure."""
        return to_srgb8(hdr, self.settings.tone_mapping, self.settings.exposure)
