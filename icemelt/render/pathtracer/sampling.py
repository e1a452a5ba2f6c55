"""Random numbers and direction sampling for the path tracer (Taichi funcs).

The sampler is a counter-based PCG hash (O'Neill 2014, the "PCG-RXS-M-XS" output
on a 32-bit LCG state), seeded per pixel and per sample. It does not depend on
which CPU thread or GPU lane runs a pixel, so a picture is the same on every run
and every backend with the same seed.
"""
import math

import taichi as ti

TWO_PI = 2.0 * math.pi
INV_PI = 1.0 / math.pi


@ti.func
def pcg_hash(v: ti.u32) -> ti.u32:
    """One PCG step of ``v`` followed by its output permutation (u32 -> u32)."""
    s = v * ti.u32(747796405) + ti.u32(2891336453)
    w = ((s >> ((s >> ti.u32(28)) + ti.u32(4))) ^ s) * ti.u32(277803737)
    return (w >> ti.u32(22)) ^ w


@ti.func
def seed_state(pixel: ti.i32, sample: ti.i32, seed: ti.i32) -> ti.u32:
    """Sampler state for one (pixel, sample, seed) triple."""
    return pcg_hash(ti.u32(pixel) ^ pcg_hash(ti.u32(sample) ^ pcg_hash(ti.u32(seed))))


@ti.func
def rand(state: ti.u32):
    """Next uniform number in [0, 1) with 24 random bits; returns (new_state, u)."""
    state = state * ti.u32(747796405) + ti.u32(2891336453)
    w = ((state >> ((state >> ti.u32(28)) + ti.u32(4))) ^ state) * ti.u32(277803737)
    w = (w >> ti.u32(22)) ^ w
    return state, ti.cast(w >> ti.u32(8), ti.f32) * (1.0 / 16777216.0)


@ti.func
def cos_sin_turn(u: ti.f32):
    """(cos, sin) of the angle 2 pi u, u in [0, 1), without libm calls: the nearest
    quarter turn q = round(4u) and a remainder a in [-pi/4, pi/4], Taylor polynomials
    of a to degree 10/11 (error below 1e-8, under f32 rounding), then a rotation by q
    quarter turns (selects)."""
    x = 4.0 * u
    q = ti.floor(x + 0.5)
    a = (x - q) * (0.5 * math.pi)
    a2 = a * a
    s = a * (1.0 + a2 * (-1.0 / 6.0 + a2 * (1.0 / 120.0 + a2 * (-1.0 / 5040.0 + a2 * (
        1.0 / 362880.0 - a2 / 39916800.0)))))
    c = 1.0 + a2 * (-0.5 + a2 * (1.0 / 24.0 + a2 * (-1.0 / 720.0 + a2 * (
        1.0 / 40320.0 - a2 / 3628800.0))))
    k = ti.cast(q, ti.i32) & 3
    cos_v = c
    sin_v = s
    if k == 1:
        cos_v, sin_v = -s, c
    elif k == 2:
        cos_v, sin_v = -c, -s
    elif k == 3:
        cos_v, sin_v = s, -c
    return cos_v, sin_v


@ti.func
def onb(n):
    """Two unit tangents (t, b) with (t, b, n) right-handed (Duff et al. 2017)."""
    sign = 1.0 if n.z >= 0.0 else -1.0
    a = -1.0 / (sign + n.z)
    b = n.x * n.y * a
    t = ti.Vector([1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x])
    bt = ti.Vector([b, sign + n.y * n.y * a, -n.y])
    return t, bt


@ti.func
def to_world(local, n):
    t, b = onb(n)
    return local.x * t + local.y * b + local.z * n


@ti.func
def cosine_hemisphere(u1: ti.f32, u2: ti.f32, n):
    """Direction about unit ``n`` with pdf cos(theta)/pi (per steradian)."""
    r = ti.sqrt(u1)
    cos_p, sin_p = cos_sin_turn(u2)
    z = ti.sqrt(ti.max(0.0, 1.0 - u1))
    return to_world(ti.Vector([r * cos_p, r * sin_p, z]), n)


@ti.func
def uniform_cone(u1: ti.f32, u2: ti.f32, axis, one_minus_cos: ti.f32):
    """Direction uniform in the cone about unit ``axis`` whose half-angle has cosine
    1 - one_minus_cos (given that way to keep precision for small cones); pdf
    1 / (2 pi one_minus_cos)."""
    x = u1 * one_minus_cos  # 1 - cos(theta)
    cos_t = 1.0 - x
    sin_t = ti.sqrt(ti.max(0.0, x * (2.0 - x)))
    cos_p, sin_p = cos_sin_turn(u2)
    return to_world(ti.Vector([sin_t * cos_p, sin_t * sin_p, cos_t]), axis)


@ti.func
def concentric_disk(u1: ti.f32, u2: ti.f32):
    """Point on the unit disk, uniform in area (Shirley & Chiu 1997)."""
    a = 2.0 * u1 - 1.0
    b = 2.0 * u2 - 1.0
    out = ti.Vector([0.0, 0.0])
    if a != 0.0 or b != 0.0:
        r = 0.0
        phi = 0.0
        if a * a > b * b:
            r = a
            phi = (math.pi / 4.0) * (b / a)
        else:
            r = b
            phi = (math.pi / 2.0) - (math.pi / 4.0) * (a / b)
        out = ti.Vector([r * ti.cos(phi), r * ti.sin(phi)])
    return out


@ti.func
def power_heuristic(pdf_a: ti.f32, pdf_b: ti.f32) -> ti.f32:
    """MIS weight of strategy a against b (Veach 1997, beta = 2)."""
    a2 = pdf_a * pdf_a
    return a2 / ti.max(a2 + pdf_b * pdf_b, 1e-30)
