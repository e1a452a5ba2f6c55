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
analytic ground plane z = height. The kernel takes only ndarrays and small structs
(:data:`~.hits.Frame`, :data:`Launch`, :data:`Camera`), so it compiles once per process
for any triangle count or resolution; the host side is :class:`~.tracer.PathTracer`.
"""
import logging
import math
import taichi as ti

from icemelt.render.pathtracer.bvh import INF
from icemelt.render.pathtracer.hits import Frame, Geometry
from icemelt.render.pathtracer.hits import exp_vec as _exp_vec
from icemelt.render.pathtracer.hits import hit_scene as _hit_scene
from icemelt.render.pathtracer.hits import hit_scene_pair as _hit_scene_pair
from icemelt.render.pathtracer.hits import shadow as _shadow
from icemelt.render.pathtracer.traversal import walk_stack
from icemelt.render.pathtracer.camera import primary_ray
from icemelt.render.pathtracer.materials import (
    MAT_AIR, TYPE_DIELECTRIC, fresnel_dielectric, opaque_eval, opaque_sample, reflect,
    refract)
from icemelt.render.pathtracer.sampling import power_heuristic, rand, seed_state, uniform_cone
from icemelt.render.pathtracer.sky import sky_radiance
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


#: A path's state between vertices: ray (o, d), radiance so far, throughput beta, how the
#: sun counts at a miss (sun_state: 0 fully, 1 with the MIS weight of the last bounce's
#: pdf prev_pdf, 2 not at all), the media stack (m_top the medium the ray travels in,
#: air at the bottom), the denoiser's albedo and normal (aov_open until taken), the
#: depth, the sampler state and alive (0 once the path has ended).
Path = ti.types.struct(o=vec3, d=vec3, radiance=vec3, beta=vec3, sun_state=ti.i32,
                       prev_pdf=ti.f32, m_top=ti.i32, m_mid=ti.i32, m_low=ti.i32,
                       aov_open=ti.i32, albedo=vec3, normal=vec3, depth=ti.i32, state=ti.u32,
                       alive=ti.i32)
#: A launch's numbers (a kernel argument): the first sample's index, samples per pixel,
#: seed, the radiance clamp (0: none) and the row order step (:func:`row_order_step`).
Launch = ti.types.struct(first_sample=ti.i32, n_samples=ti.i32, seed=ti.i32, clamp=ti.f32,
                         row_step=ti.i32)
#: The camera (a kernel argument): eye, basis and film of :mod:`.camera`.
Camera = ti.types.struct(eye=vec3, basis=ti.math.mat3, film=ti.math.vec4)


@ti.func
def _new_path(cam, x: ti.i32, y: ti.i32, width: ti.i32, height: ti.i32, sample: ti.i32,
              seed: ti.i32, alive: ti.i32):
    """A fresh :data:`Path` for one sample of pixel (x, y), alive if ``alive``."""
    state, o, d = _camera_path(cam.eye, cam.basis, cam.film, x, y, width, height, sample, seed)
    zero = ti.Vector([0.0, 0.0, 0.0])
    return Path(o=o, d=d, radiance=zero, beta=ti.Vector([1.0, 1.0, 1.0]), sun_state=0,
                prev_pdf=0.0, m_top=MAT_AIR, m_mid=MAT_AIR, m_low=MAT_AIR, aov_open=1,
                albedo=zero, normal=zero, depth=0, state=state, alive=alive)


@ti.func
def _vertex(hit, path: ti.template(), geo: ti.template(), frame, skey: ti.template(),
            snode: ti.template()):
    """One vertex of ``path`` (a :data:`Path`, updated in place): the surface ``hit`` (a
    :data:`~.hits.Hit`; material -1 a miss) shaded, the next direction chosen."""
    mats = ti.static(geo.mats)
    mat = hit.mat
    o = path.o
    d = path.d
    beta = path.beta
    state = path.state
    eps = frame.eps
    sun = frame.sun
    sun_radiance = frame.sun_radiance
    sun_dir = ti.Vector([sun.x, sun.y, sun.z])
    sun_one_minus_cos = sun.w
    sun_on = sun_radiance.max() > 0.0
    sun_pdf = 1.0 / (2.0 * math.pi * sun_one_minus_cos)
    sun_cos = 1.0 - sun_one_minus_cos
    alive = 1
    if mat < 0:
        sky_l = sky_radiance(geo.sky, d, frame.sky_rot)
        path.radiance += beta * sky_l
        if path.aov_open != 0:  # the background is its own albedo, no normal
            path.albedo += ti.min(beta * sky_l, 1.0)
            path.aov_open = 0
        if sun_on and d.dot(sun_dir) >= sun_cos:
            w = 1.0
            if path.sun_state == 1:
                w = power_heuristic(path.prev_pdf, sun_pdf)
            elif path.sun_state == 2:
                w = 0.0
            path.radiance += beta * sun_radiance * w
        alive = 0
    else:
        m_top = path.m_top
        sigma = mats[m_top, 2]
        if sigma.max() > 0.0:  # absorbing medium (air has none)
            beta *= _exp_vec(-sigma * hit.t)
        p = o + hit.t * d
        front = d.dot(hit.ng) < 0.0
        ngf = hit.ng if front else -hit.ng
        nsf = hit.ns if front else -hit.ns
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
                eta_t = mats[path.m_mid, 3].z if m_top == mat else mats[m_top, 3].z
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
                    path.m_low = path.m_mid
                    path.m_mid = m_top
                    path.m_top = mat
                elif m_top == mat:
                    path.m_top = path.m_mid
                    path.m_mid = path.m_low
                    path.m_low = MAT_AIR
            if path.sun_state != 0 and frame.transparent_shadows != 0:
                path.sun_state = 2
        else:
            kd = mats[mat, 0]
            ks = mats[mat, 1]
            rough = props.y
            wo = -d
            o = p + ngf * eps
            if path.aov_open != 0:
                # First non-specular vertex: the denoiser's albedo and normal are
                # taken here, seen through any dielectric chain before it.
                path.albedo += ti.min(beta * (kd + ks), 1.0)
                path.normal += nsf
                path.aov_open = 0
            if sun_on:
                state, a = rand(state)
                state, b = rand(state)
                wl = uniform_cone(a, b, sun_dir, sun_one_minus_cos)
                if wl.dot(ngf) > 0.0:
                    f_cos, pdf_b = opaque_eval(kd, ks, rough, nsf, wo, wl)
                    if f_cos.max() > 0.0:
                        tr, through = _shadow(geo, frame, o, wl, m_top, skey, snode)
                        w = 1.0 if through != 0 else power_heuristic(sun_pdf, pdf_b)
                        path.radiance += beta * f_cos * tr * sun_radiance * (w / sun_pdf)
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
                path.prev_pdf = pdf
                path.sun_state = 1
        if alive != 0:
            path.depth += 1
            # Roulette only after diffuse/glossy bounces: a dielectric bounce keeps the
            # path weight, so ending paths there would only add noise.
            if path.depth >= RR_START and path.sun_state == 1:
                q = ti.min(beta.max(), RR_MAX_SURVIVAL)
                state, u = rand(state)
                if u >= q:
                    alive = 0
                else:
                    beta /= q
            if path.depth >= frame.max_depth:
                alive = 0
    path.o = o
    path.d = d
    path.beta = beta
    path.state = state
    path.alive = alive


#: A pixel's sums over its samples.
Totals = ti.types.struct(radiance=vec3, albedo=vec3, normal=vec3)


@ti.func
def _add(path, clamp: ti.f32, clamped: ti.template(), total: ti.template()):
    """Add a finished ``path``'s clamped radiance, albedo and normal to the pixel's
    ``total`` (:data:`Totals`)."""
    total.radiance += _clamped(path.radiance, clamp, clamped)
    total.albedo += path.albedo
    total.normal += path.normal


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
           tri_mat: ti.types.ndarray(dtype=ti.i32, ndim=1),
           mats: ti.types.ndarray(dtype=vec3, ndim=2),
           sky: ti.types.ndarray(dtype=vec3, ndim=2),
           frame: Frame, launch: Launch, cam: Camera, side_by_side: ti.template()):
    geo = ti.static(Geometry(nodes, blocks, tri, tri_nrm, tri_mat, mats, sky))
    height = accum.shape[0]
    width = accum.shape[1]
    n_samples = launch.n_samples
    for j, x in ti.ndrange(height, width):
        # Loop row j is image row j * row_step mod height (row_step coprime with it):
        # the CPU backend gives each thread one contiguous share of the loop, which
        # is then rows from all over the image instead of one band of it.
        y = (j * launch.row_step) % height
        ska, sna = walk_stack()
        skb, snb = walk_stack()
        total = Totals(radiance=ti.Vector([0.0, 0.0, 0.0]), albedo=ti.Vector([0.0, 0.0, 0.0]),
                       normal=ti.Vector([0.0, 0.0, 0.0]))
        first = 1 if frame.max_depth > 0 else 0
        if ti.static(side_by_side):
            # On the CPU, samples two at a time, paths a and b side by side: their closest
            # hits are walked together (hits.hit_scene_pair); each path keeps its own
            # sampler, so the picture is the one a path at a time gives.
            for pair in range((n_samples + 1) // 2):
                sample = launch.first_sample + 2 * pair
                has_b = 2 * pair + 1 < n_samples
                pa = _new_path(cam, x, y, width, height, sample, launch.seed, first)
                pb = _new_path(cam, x, y, width, height, sample + 1, launch.seed,
                               first if has_b else 0)
                while pa.alive + pb.alive != 0:
                    hit_a, hit_b = _hit_scene_pair(geo, frame, pa.o, pa.d, pa.alive, pb.o, pb.d,
                                                   pb.alive, ska, sna, skb, snb)
                    if pa.alive != 0:
                        _vertex(hit_a, pa, geo, frame, ska, sna)
                    if pb.alive != 0:
                        _vertex(hit_b, pb, geo, frame, skb, snb)
                _add(pa, launch.clamp, clamped, total)
                if has_b:
                    _add(pb, launch.clamp, clamped, total)
        else:
            # Elsewhere (GPUs, where a thread's state is what limits occupancy; Vulkan) one
            # path at a time.
            for s in range(n_samples):
                pa = _new_path(cam, x, y, width, height, launch.first_sample + s, launch.seed,
                               first)
                while pa.alive != 0:
                    hit = _hit_scene(geo, frame, pa.o, pa.d, INF, ska, sna)
                    _vertex(hit, pa, geo, frame, ska, sna)
                _add(pa, launch.clamp, clamped, total)
        # Plain stores (one thread per pixel): ``+=`` would compile to atomic adds.
        accum[y, x] = accum[y, x] + total.radiance
        albedo_acc[y, x] = albedo_acc[y, x] + total.albedo
        normal_acc[y, x] = normal_acc[y, x] + total.normal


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
