"""Unidirectional path tracer with next-event estimation of the sun (Taichi kernel).

One kernel launch adds ``n`` samples to every pixel of an accumulation buffer
(progressive rendering: :meth:`PathTracer.add_samples` can be called again and
the mean keeps converging). On the CPU a thread traces its pixel's paths two at a
time and walks their closest hits together (latency hiding; the same picture as one
at a time, which GPU backends keep). Per path vertex:

* **miss**: add the sky radiance; add the sun's disc radiance when the direction is
  inside it -- fully after the camera or a chain of dielectric bounces, with the
  MIS weight (power heuristic) after a diffuse/glossy bounce, not at all after a
  diffuse/glossy bounce followed by dielectric ones when shadow rays go through
  dielectrics (that light is what those shadow rays already count);
* **dielectric** (ice, water): Fresnel-weighted choice of reflection or refraction
  (see :mod:`.materials`); a small stack of media (air at the bottom, three deep)
  gives the IORs on both sides and the absorption between hits;
* **opaque** (ground, solids): sample the sun cone (next-event estimation with a
  shadow ray), then sample the BRDF for the next direction;
* **Russian roulette** from the fifth bounce on, after diffuse/glossy bounces:
  survive with probability q = min(max(throughput), 0.95) and divide by q
  (unbiased); ``max_depth`` caps every path.

Shadow rays ignore refraction: with ``render.transparent_shadows`` they pass
straight through dielectrics, multiplied by the Fresnel transmittance 1 - F at
each interface and Beer-Lambert absorption inside -- an approximation that lets
the sun light the floor of a pool (exact caustics from a 0.5 degree sun would need
far more samples). Otherwise dielectrics block the sun.

Geometry lives in a :class:`~.bvh.BVH` of every triangle of the frame plus an
analytic ground plane z = height. Kernels take only ndarrays and scalars, so they
compile once per process for any triangle count or resolution.
"""
import logging
import math
from typing import Iterable, Optional, Sequence, Tuple

import numpy as np
import taichi as ti

from icemelt.render.pathtracer.bvh import BVH, INF, BuildStats, smooth_corner_normals
from icemelt.render.pathtracer.hits import exp_vec as _exp_vec
from icemelt.render.pathtracer.hits import hit_scene as _hit_scene
from icemelt.render.pathtracer.hits import hit_scene_pair as _hit_scene_pair
from icemelt.render.pathtracer.hits import shadow as _shadow
from icemelt.render.pathtracer.traversal import walk_stack
from icemelt.render.pathtracer.camera import camera_frame, primary_ray
from icemelt.render.pathtracer.materials import (
    MAT_AIR, MATERIAL_OF_KIND, TYPE_DIELECTRIC, fresnel_dielectric, material_table,
    opaque_eval, opaque_sample, reflect, refract)
from icemelt.render.pathtracer.sampling import power_heuristic, rand, seed_state, uniform_cone
from icemelt.render.pathtracer.sky import sky_image, sky_radiance
from icemelt.render.pathtracer.tonemap import to_srgb8
from icemelt.runtime import lean

log = logging.getLogger(__name__)

vec3 = ti.math.vec3
ivec4 = ti.math.ivec4
#: First bounce at which Russian roulette may end a path (as Mitsuba's rr_depth 5):
#: earlier, a survival of about 0.5 after the ground leaves speckle inside the ice.
RR_START = 5
RR_MAX_SURVIVAL = 0.95
#: Samples per pixel per launch are chosen so one launch covers about this many paths
#: (16 spp at 960 x 540). A thread traces a pixel's samples one after the other (two
#: side by side on the CPU), and those paths take nearly the same way through the
#: tree (warm caches and branch predictors): about 15 % faster on the CPU than one
#: sample per launch.
PATHS_PER_LAUNCH = 1 << 23


def row_order_step(height: int) -> int:
    """The step that spreads consecutive loop rows over the image: the integer nearest
    height / golden ratio that is coprime with height (1 for 1 or 2 rows)."""
    if height <= 2:
        return 1
    target = height * (math.sqrt(5.0) - 1.0) / 2.0
    return min((k for k in range(1, height) if math.gcd(k, height) == 1),
               key=lambda k: abs(k - target))


def _side_by_side() -> bool:
    """Whether the kernel traces a pixel's paths two at a time: on the CPU backends."""
    return ti.lang.impl.current_cfg().arch in (ti.x64, ti.arm64)


@ti.func
def _camera_path(eye, basis, film, x: ti.i32, y: ti.i32, width: ti.i32, height: ti.i32,
                 sample: ti.i32, seed: ti.i32):
    """Sampler state and primary ray (o, d) of one sample of pixel (x, y)."""
    state = seed_state(y * width + x, sample, seed)
    state, jx = rand(state)
    state, jy = rand(state)
    state, l1 = rand(state)
    state, l2 = rand(state)
    o, d = primary_ray(eye, basis, film, (x + jx) / width, (y + jy) / height, l1, l2)
    return state, o, d


@ti.func
def _vertex(mat: ti.i32, t: ti.f32, ng, ns, o, d, radiance, beta, sun_state: ti.i32,
            prev_pdf: ti.f32, m_top: ti.i32, m_mid: ti.i32, m_low: ti.i32, aov_open: ti.i32,
            albedo, normal, depth: ti.i32, state: ti.u32,
            nodes: ti.template(), blocks: ti.template(), tri: ti.template(),
            tri_nrm: ti.template(), tri_mat: ti.template(), n_tri: ti.i32, ground_on: ti.i32,
            ground_z: ti.f32, mats: ti.template(), sky: ti.template(), sky_rot: ti.f32, sun,
            sun_radiance, max_depth: ti.i32, eps: ti.f32, transparent_shadows: ti.i32,
            skey: ti.template(), snode: ti.template()):
    """One vertex of a path: the surface hit (mat, t, ng, ns; mat -1 a miss) shaded,
    the next direction chosen. The path's state comes in and goes out (the same
    names, then alive: 0 once the path has ended)."""
    sun_dir = ti.Vector([sun.x, sun.y, sun.z])
    sun_one_minus_cos = sun.w
    sun_on = sun_radiance.max() > 0.0
    sun_pdf = 1.0 / (2.0 * math.pi * sun_one_minus_cos)
    sun_cos = 1.0 - sun_one_minus_cos
    alive = 1
    if mat < 0:
        sky_l = sky_radiance(sky, d, sky_rot)
        radiance += beta * sky_l
        if aov_open != 0:  # the background is its own albedo, no normal
            albedo += ti.min(beta * sky_l, 1.0)
            aov_open = 0
        if sun_on and d.dot(sun_dir) >= sun_cos:
            w = 1.0
            if sun_state == 1:
                w = power_heuristic(prev_pdf, sun_pdf)
            elif sun_state == 2:
                w = 0.0
            radiance += beta * sun_radiance * w
        alive = 0
    else:
        sigma = mats[m_top, 2]
        if sigma.max() > 0.0:  # absorbing medium (air has none)
            beta *= _exp_vec(-sigma * t)
        p = o + t * d
        front = d.dot(ng) < 0.0
        ngf = ng if front else -ng
        nsf = ns if front else -ns
        if nsf.dot(d) >= 0.0:
            nsf = ngf  # shading normal turned away from the viewer
        props = mats[mat, 3]
        if ti.cast(props.x, ti.i32) == TYPE_DIELECTRIC:
            eta_i = 1.0
            eta_t = 1.0
            if front:
                eta_i = mats[m_top, 3].z
                eta_t = props.z
            else:
                eta_i = props.z
                eta_t = mats[m_mid, 3].z if m_top == mat else mats[m_top, 3].z
            cos_i = -d.dot(nsf)
            f, cos_t = fresnel_dielectric(cos_i, eta_i, eta_t)
            state, u = rand(state)
            if u < f:
                d = reflect(d, nsf)
                o = p + ngf * eps
            else:
                d = refract(d, nsf, eta_i / eta_t, cos_i, cos_t)
                o = p - ngf * eps
                if front:
                    m_low = m_mid
                    m_mid = m_top
                    m_top = mat
                elif m_top == mat:
                    m_top = m_mid
                    m_mid = m_low
                    m_low = MAT_AIR
            if sun_state != 0 and transparent_shadows != 0:
                sun_state = 2
        else:
            kd = mats[mat, 0]
            ks = mats[mat, 1]
            rough = props.y
            wo = -d
            o = p + ngf * eps
            if aov_open != 0:
                # First non-specular vertex: the denoiser's albedo and normal are
                # taken here, seen through any dielectric chain before it.
                albedo += ti.min(beta * (kd + ks), 1.0)
                normal += nsf
                aov_open = 0
            if sun_on:
                state, a = rand(state)
                state, b = rand(state)
                wl = uniform_cone(a, b, sun_dir, sun_one_minus_cos)
                if wl.dot(ngf) > 0.0:
                    f_cos, pdf_b = opaque_eval(kd, ks, rough, nsf, wo, wl)
                    if f_cos.max() > 0.0:
                        tr, through = _shadow(nodes, blocks, tri, tri_nrm, tri_mat, n_tri,
                                              ground_on, ground_z, mats, o, wl, m_top,
                                              eps, transparent_shadows, skey, snode)
                        w = 1.0 if through != 0 else power_heuristic(sun_pdf, pdf_b)
                        radiance += beta * f_cos * tr * sun_radiance * (w / sun_pdf)
            state, u0 = rand(state)
            state, u1 = rand(state)
            state, u2 = rand(state)
            wi, weight, pdf = opaque_sample(kd, ks, rough, nsf, wo, u0, u1, u2)
            # A direction below the geometric surface (possible with shading
            # normals) is kept: it hits the surface again, which keeps energy.
            if weight.max() <= 0.0:
                alive = 0
            else:
                beta *= weight
                d = wi
                prev_pdf = pdf
                sun_state = 1
        if alive != 0:
            depth += 1
            # Roulette only after diffuse/glossy bounces: a dielectric bounce keeps the
            # path weight, so ending paths there would only add noise.
            if depth >= RR_START and sun_state == 1:
                q = ti.min(beta.max(), RR_MAX_SURVIVAL)
                state, u = rand(state)
                if u >= q:
                    alive = 0
                else:
                    beta /= q
            if depth >= max_depth:
                alive = 0
    return (o, d, radiance, beta, sun_state, prev_pdf, m_top, m_mid, m_low, aov_open, albedo,
            normal, depth, state, alive)


@lean
@ti.kernel
def _trace(accum: ti.types.ndarray(dtype=vec3, ndim=2),
           albedo_acc: ti.types.ndarray(dtype=vec3, ndim=2),
           normal_acc: ti.types.ndarray(dtype=vec3, ndim=2),
           clamped: ti.types.ndarray(dtype=ti.f32, ndim=1),
           nodes: ti.types.ndarray(dtype=ti.types.vector(8, ti.f32), ndim=1),
           blocks: ti.types.ndarray(dtype=ti.types.vector(8, ti.f32), ndim=1),
           tri: ti.types.ndarray(dtype=vec3, ndim=2),
           tri_nrm: ti.types.ndarray(dtype=vec3, ndim=2),
           tri_mat: ti.types.ndarray(dtype=ti.i32, ndim=1), n_tri: ti.i32,
           mats: ti.types.ndarray(dtype=vec3, ndim=2),
           sky: ti.types.ndarray(dtype=vec3, ndim=2), sky_rot: ti.f32,
           eye: vec3, basis: ti.math.mat3, film: ti.math.vec4,
           sun: ti.math.vec4, sun_radiance: vec3, ground: ti.math.vec2,
           max_depth: ti.i32, first_sample: ti.i32, n_samples: ti.i32, seed: ti.i32,
           eps: ti.f32, transparent_shadows: ti.i32, clamp: ti.f32, row_step: ti.i32,
           side_by_side: ti.template()):
    height = accum.shape[0]
    width = accum.shape[1]
    ground_on = 1 if ground.x > 0.0 else 0
    ground_z = ground.y
    for j, x in ti.ndrange(height, width):
        # Loop row j is image row j * row_step mod height (row_step coprime with it):
        # the CPU backend gives each thread one contiguous share of the loop, which
        # is then rows from all over the image instead of one band of it.
        y = (j * row_step) % height
        ska, sna = walk_stack()
        skb, snb = walk_stack()
        total = ti.Vector([0.0, 0.0, 0.0])
        total_albedo = ti.Vector([0.0, 0.0, 0.0])
        total_normal = ti.Vector([0.0, 0.0, 0.0])
        if ti.static(side_by_side):
            # On the CPU, samples two at a time, paths a and b side by side: their closest
            # hits are walked together (hits.hit_scene_pair); each path keeps its own
            # sampler, so the picture is the one a path at a time gives.
            for pair in range((n_samples + 1) // 2):
                sample = first_sample + 2 * pair
                state_a, o_a, d_a = _camera_path(eye, basis, film, x, y, width, height, sample, seed)
                state_b, o_b, d_b = _camera_path(eye, basis, film, x, y, width, height, sample + 1,
                                                 seed)
                zero = ti.Vector([0.0, 0.0, 0.0])
                one = ti.Vector([1.0, 1.0, 1.0])
                rad_a, beta_a, alb_a, nrm_a = zero, one, zero, zero
                rad_b, beta_b, alb_b, nrm_b = zero, one, zero, zero
                # sun_state: 0 count the sun fully, 1 with the MIS weight, 2 not at all;
                # media stacks (top = the medium the ray travels in), air at the bottom.
                sun_a, pdf_a, top_a, mid_a, low_a, aov_a, depth_a = 0, 0.0, MAT_AIR, MAT_AIR, MAT_AIR, 1, 0
                sun_b, pdf_b, top_b, mid_b, low_b, aov_b, depth_b = 0, 0.0, MAT_AIR, MAT_AIR, MAT_AIR, 1, 0
                alive_a = 1 if max_depth > 0 else 0
                alive_b = alive_a if 2 * pair + 1 < n_samples else 0
                while alive_a + alive_b != 0:
                    mat_a, t_a, ng_a, ns_a, mat_b, t_b, ng_b, ns_b = _hit_scene_pair(
                        nodes, blocks, tri, tri_nrm, tri_mat, n_tri, ground_on, ground_z,
                        o_a, d_a, alive_a, o_b, d_b, alive_b, ska, sna, skb, snb)
                    if alive_a != 0:
                        (o_a, d_a, rad_a, beta_a, sun_a, pdf_a, top_a, mid_a, low_a, aov_a, alb_a,
                         nrm_a, depth_a, state_a, alive_a) = _vertex(
                            mat_a, t_a, ng_a, ns_a, o_a, d_a, rad_a, beta_a, sun_a, pdf_a, top_a,
                            mid_a, low_a, aov_a, alb_a, nrm_a, depth_a, state_a, nodes, blocks, tri,
                            tri_nrm, tri_mat, n_tri, ground_on, ground_z, mats, sky, sky_rot, sun,
                            sun_radiance, max_depth, eps, transparent_shadows, ska, sna)
                    if alive_b != 0:
                        (o_b, d_b, rad_b, beta_b, sun_b, pdf_b, top_b, mid_b, low_b, aov_b, alb_b,
                         nrm_b, depth_b, state_b, alive_b) = _vertex(
                            mat_b, t_b, ng_b, ns_b, o_b, d_b, rad_b, beta_b, sun_b, pdf_b, top_b,
                            mid_b, low_b, aov_b, alb_b, nrm_b, depth_b, state_b, nodes, blocks, tri,
                            tri_nrm, tri_mat, n_tri, ground_on, ground_z, mats, sky, sky_rot, sun,
                            sun_radiance, max_depth, eps, transparent_shadows, skb, snb)
                total += _clamped(rad_a, clamp, clamped)
                total_albedo += alb_a
                total_normal += nrm_a
                if 2 * pair + 1 < n_samples:
                    total += _clamped(rad_b, clamp, clamped)
                    total_albedo += alb_b
                    total_normal += nrm_b
        else:
            # Elsewhere (GPUs, where a thread's state is what limits occupancy; Vulkan) one
            # path at a time.
            for s in range(n_samples):
                state_a, o_a, d_a = _camera_path(eye, basis, film, x, y, width, height,
                                                 first_sample + s, seed)
                zero = ti.Vector([0.0, 0.0, 0.0])
                rad_a, beta_a, alb_a, nrm_a = zero, ti.Vector([1.0, 1.0, 1.0]), zero, zero
                sun_a, pdf_a, top_a, mid_a, low_a, aov_a, depth_a = 0, 0.0, MAT_AIR, MAT_AIR, MAT_AIR, 1, 0
                alive_a = 1 if max_depth > 0 else 0
                while alive_a != 0:
                    mat_a, t_a, ng_a, ns_a = _hit_scene(nodes, blocks, tri, tri_nrm, tri_mat, n_tri,
                                                        ground_on, ground_z, o_a, d_a, INF, ska, sna)
                    (o_a, d_a, rad_a, beta_a, sun_a, pdf_a, top_a, mid_a, low_a, aov_a, alb_a,
                     nrm_a, depth_a, state_a, alive_a) = _vertex(
                        mat_a, t_a, ng_a, ns_a, o_a, d_a, rad_a, beta_a, sun_a, pdf_a, top_a,
                        mid_a, low_a, aov_a, alb_a, nrm_a, depth_a, state_a, nodes, blocks, tri,
                        tri_nrm, tri_mat, n_tri, ground_on, ground_z, mats, sky, sky_rot, sun,
                        sun_radiance, max_depth, eps, transparent_shadows, ska, sna)
                total += _clamped(rad_a, clamp, clamped)
                total_albedo += alb_a
                total_normal += nrm_a
        # Plain stores (one thread per pixel): ``+=`` would compile to atomic adds.
        accum[y, x] = accum[y, x] + total
        albedo_acc[y, x] = albedo_acc[y, x] + total_albedo
        normal_acc[y, x] = normal_acc[y, x] + total_normal


@ti.func
def _clamped(radiance, clamp: ti.f32, clamped: ti.template()):
    """``radiance`` scaled down to a peak of ``clamp`` (> 0; counted in ``clamped``)."""
    peak = radiance.max()
    out = radiance
    if clamp > 0.0 and peak > clamp:
        ti.atomic_add(clamped[0], 1.0)
        ti.atomic_add(clamped[1], (radiance * (1.0 - clamp / peak)).sum())
        out = radiance * (clamp / peak)
    return out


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
        self._ground = ti.math.vec2(1.0 if g.enabled else 0.0, self.ground_z)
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
            _trace(self._accum, self._albedo, self._normal, self._clamped, b.wide, b.blocks,
                   b.tri, b.tri_nrm, b.tri_mat, b.n,
                   self._mats, self._sky, math.radians(s.sky.rotation), eye, basis, film,
                   self._sun, self._sun_radiance, self._ground, int(s.max_depth),
                   self.samples, n, int(s.seed), float(self.eps),
                   1 if s.transparent_shadows else 0,
                   0.0 if s.clamp is None else float(s.clamp), self._row_step,
                   _side_by_side())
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
