"""Materials of the path tracer: a packed table (host) and the BSDFs (Taichi funcs).

Two surface models:

* **dielectric** (ice, water): a smooth interface with exact unpolarised Fresnel
  reflectance ``F = (r_s^2 + r_p^2) / 2`` and Snell refraction; the inside is a
  medium with Beer-Lambert absorption ``exp(-sigma t)`` per RGB channel. The path
  picks reflection with probability F and refraction with 1 - F, so the path
  weight is unchanged (no energy is made or lost at the interface);
* **opaque** (ground, solids): ``f = kd / pi + ks D G / (4 |n.wo| |n.wi|)`` -- a
  Lambert lobe plus a GGX microfacet lobe (Walter et al. 2007, Smith G with
  separable masking) scaled by the glossy albedo ``ks`` (no Fresnel term, so
  ``kd + ks <= 1`` keeps the surface from creating energy). Sampling picks a lobe
  in proportion to the luminance of ``kd`` and ``ks``.

Table layout, ``(N_MATERIALS, 4)`` vec3 float32 rows per material:
``[0]`` diffuse albedo kd (-), ``[1]`` glossy albedo ks (-), ``[2]`` absorption
sigma (1/m, dielectrics), ``[3]`` = (type, roughness (-), IOR (-)).
"""
import math

import numpy as np
import taichi as ti

from icemelt.render.pathtracer.sampling import INV_PI, cos_sin_turn, cosine_hemisphere, to_world

TYPE_OPAQUE = 0
TYPE_DIELECTRIC = 1
TYPE_MEDIUM = 2  # air: a medium only, never a surface

MAT_AIR = 0
MAT_GROUND = 1
MAT_ICE = 2
MAT_WATER = 3
MAT_SOLID = 4
N_MATERIALS = 5
#: Material index of each mesh kind the renderer knows.
MATERIAL_OF_KIND = {"ice": MAT_ICE, "water": MAT_WATER, "solid": MAT_SOLID}


def material_table(render) -> np.ndarray:
    """Pack ``scene.render`` (:class:`icemelt.scene.render_schema.Render`) into the
    (N_MATERIALS, 4, 3) float32 table described in the module docstring."""
    t = np.zeros((N_MATERIALS, 4, 3), np.float32)
    t[MAT_AIR, 3] = (TYPE_MEDIUM, 1.0, 1.0)
    g = render.ground
    t[MAT_GROUND, 0] = g.albedo
    t[MAT_GROUND, 1] = (g.glossy,) * 3
    t[MAT_GROUND, 3] = (TYPE_OPAQUE, g.roughness, 1.0)
    for mat, d in ((MAT_ICE, render.materials.ice), (MAT_WATER, render.materials.water)):
        t[mat, 2] = d.absorption
        t[mat, 3] = (TYPE_DIELECTRIC, 0.0, d.ior)
    s = render.materials.solid
    t[MAT_SOLID, 0] = s.diffuse
    t[MAT_SOLID, 1] = s.glossy
    t[MAT_SOLID, 3] = (TYPE_OPAQUE, s.roughness, 1.0)
    return t


# ------------------------------------------------------------------ dielectric


@ti.func
def fresnel_dielectric(cos_i: ti.f32, eta_i: ti.f32, eta_t: ti.f32):
    """Unpolarised Fresnel reflectance from medium eta_i into eta_t.

    cos_i: cosine of the incidence angle (> 0). Returns (F, cos_t); F = 1 and
    cos_t = 0 under total internal reflection.
    """
    eta = eta_i / eta_t
    sin2_t = eta * eta * ti.max(0.0, 1.0 - cos_i * cos_i)
    f = 1.0
    cos_t = 0.0
    if sin2_t < 1.0:
        cos_t = ti.sqrt(1.0 - sin2_t)
        rs = (eta_i * cos_i - eta_t * cos_t) / (eta_i * cos_i + eta_t * cos_t)
        rp = (eta_t * cos_i - eta_i * cos_t) / (eta_t * cos_i + eta_i * cos_t)
        f = 0.5 * (rs * rs + rp * rp)
    return f, cos_t


@ti.func
def reflect(d, n):
    return d - 2.0 * d.dot(n) * n


@ti.func
def refract(d, n, eta: ti.f32, cos_i: ti.f32, cos_t: ti.f32):
    """Refracted direction of unit ``d`` through a surface with unit normal ``n`` facing
    the incident side (n.d = -cos_i); eta = eta_i / eta_t."""
    return (eta * d + (eta * cos_i - cos_t) * n).normalized()


# ---------------------------------------------------------------------- opaque


@ti.func
def luminance(c) -> ti.f32:
    return 0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z


@ti.func
def ggx_d(n_h: ti.f32, alpha: ti.f32) -> ti.f32:
    """GGX normal distribution D(h) (1/sr)."""
    a2 = alpha * alpha
    k = n_h * n_h * (a2 - 1.0) + 1.0
    return a2 / (math.pi * k * k)


@ti.func
def ggx_g1(n_v: ti.f32, alpha: ti.f32) -> ti.f32:
    a2 = alpha * alpha
    return 2.0 * n_v / (n_v + ti.sqrt(a2 + (1.0 - a2) * n_v * n_v))


@ti.func
def _lobe_probability(kd, ks) -> ti.f32:
    ld = luminance(kd)
    ls = luminance(ks)
    return ls / ti.max(ld + ls, 1e-12)


@ti.func
def opaque_eval(kd, ks, roughness: ti.f32, n, wo, wi):
    """BRDF times cosine and the sampling pdf for the pair (wo, wi).

    n: unit normal on the side of wo; wo, wi: unit, pointing away from the surface.
    Returns (f |n.wi| (vec3, 1/sr), pdf (1/sr)); both 0 below the surface.
    """
    f_cos = ti.Vector([0.0, 0.0, 0.0])
    pdf = 0.0
    n_l = n.dot(wi)
    n_v = n.dot(wo)
    p_spec = _lobe_probability(kd, ks)
    if n_l > 0.0 and n_v > 0.0 and p_spec <= 0.0:  # Lambert only: no microfacet terms
        f_cos = kd * (INV_PI * n_l)
        pdf = n_l * INV_PI
    elif n_l > 0.0 and n_v > 0.0:
        alpha = roughness * roughness
        h = (wo + wi).normalized()
        n_h = ti.max(n.dot(h), 0.0)
        v_h = ti.max(wo.dot(h), 1e-6)
        d = ggx_d(n_h, alpha)
        g = ggx_g1(n_v, alpha) * ggx_g1(n_l, alpha)
        f_cos = kd * (INV_PI * n_l) + ks * (d * g / (4.0 * n_v))
        pdf = (1.0 - p_spec) * n_l * INV_PI + p_spec * d * n_h / (4.0 * v_h)
    return f_cos, pdf


@ti.func
def opaque_sample(kd, ks, roughness: ti.f32, n, wo, u0: ti.f32, u1: ti.f32, u2: ti.f32):
    """Sample wi for the opaque BRDF. Returns (wi, weight = f cos / pdf, pdf); weight
    is zero when the sample falls below the surface."""
    p_spec = _lobe_probability(kd, ks)
    wi = ti.Vector([0.0, 0.0, 1.0])
    if u0 < p_spec:
        alpha = roughness * roughness
        # GGX half vector, pdf D(h) |n.h|.
        tan2 = alpha * alpha * u1 / ti.max(1.0 - u1, 1e-12)
        cos_t = 1.0 / ti.sqrt(1.0 + tan2)
        sin_t = ti.sqrt(ti.max(0.0, 1.0 - cos_t * cos_t))
        cos_p, sin_p = cos_sin_turn(u2)
        h = to_world(ti.Vector([sin_t * cos_p, sin_t * sin_p, cos_t]), n)
        wi = reflect(-wo, h)
    else:
        wi = cosine_hemisphere(u1, u2, n)
    f_cos, pdf = opaque_eval(kd, ks, roughness, n, wo, wi)
    weight = ti.Vector([0.0, 0.0, 0.0])
    if pdf > 0.0:
        weight = f_cos / pdf
    return wi, weight, pdf
