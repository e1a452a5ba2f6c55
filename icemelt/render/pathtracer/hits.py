"""Scene queries of the path tracer (Taichi funcs): the closest surface along a ray
(triangles of the BVH plus the analytic ground plane) and the transmittance of a
shadow ray towards the sun: 0 or 1 by an any-hit walk when dielectrics block the
sun, else straight through dielectrics (Fresnel transmission 1 - F per interface,
Beer-Lambert absorption between them) by a chain of closest hits, ended by the
first opaque one.
"""
from collections import namedtuple

import taichi as ti

from icemelt.render.pathtracer.traversal import INF, any_hit, closest_hit, closest_hit_pair
from icemelt.render.pathtracer.materials import MAT_AIR, MAT_GROUND, TYPE_DIELECTRIC, fresnel_dielectric

MAX_SHADOW_CROSSINGS = 8

#: The arrays a frame's queries read (Taichi ndarrays, the kernel's arguments): the
#: 8-wide tree and leaf blocks, the triangles (corner and edges), their corner normals
#: and materials, the material table and the sky image. Built in the kernel as
#: ``ti.static(Geometry(...))`` and passed to the funcs as one template argument.
Geometry = namedtuple("Geometry", "nodes blocks tri tri_nrm tri_mat mats sky")
#: What a frame's queries read besides the arrays (a kernel argument): the triangle
#: count, the ground plane (on 1 / off 0, height z), the sky's rotation (rad), the sun
#: (direction, 1 - cos of its half angle; radiance), the path depth cap, the ray offset
#: (m) and whether shadow rays pass through dielectrics.
Frame = ti.types.struct(n_tri=ti.i32, ground_on=ti.i32, ground_z=ti.f32, sky_rot=ti.f32,
                        sun=ti.math.vec4, sun_radiance=ti.math.vec3, max_depth=ti.i32,
                        eps=ti.f32, transparent_shadows=ti.i32)
#: A surface hit: material (-1 on a miss), distance, geometric and shading normal.
Hit = ti.types.struct(mat=ti.i32, t=ti.f32, ng=ti.math.vec3, ns=ti.math.vec3)


@ti.func
def hit_scene(geo: ti.template(), frame, o, d, t_max: ti.f32, skey: ti.template(),
              snode: ti.template()):
    """Closest surface (a :data:`Hit`; material -1 on a miss). skey, snode: the walk
    stack (``traversal.walk_stack``)."""
    i, t, u, v = closest_hit(geo.nodes, geo.blocks, frame.n_tri, o, d, t_max, skey, snode)
    return surface(geo, frame.ground_on, frame.ground_z, o, d, i, t, u, v)


@ti.func
def hit_scene_pair(geo: ti.template(), frame, oa, da, live_a: ti.i32, ob, db, live_b: ti.i32,
                   ska: ti.template(), sna: ti.template(), skb: ti.template(),
                   snb: ti.template()):
    """:func:`hit_scene` of two rays walked together (``traversal.closest_hit_pair``);
    a ray with live 0 is not traced (its material comes back -1)."""
    ia, ta, ua, va, ib, tb, ub, vb = closest_hit_pair(geo.nodes, geo.blocks, frame.n_tri, oa,
                                                      da, live_a, ob, db, live_b, INF, ska,
                                                      sna, skb, snb)
    hit_a = surface(geo, frame.ground_on if live_a != 0 else 0, frame.ground_z, oa, da, ia, ta,
                    ua, va)
    hit_b = surface(geo, frame.ground_on if live_b != 0 else 0, frame.ground_z, ob, db, ib, tb,
                    ub, vb)
    return hit_a, hit_b


@ti.func
def surface(geo: ti.template(), ground_on: ti.i32, ground_z: ti.f32, o, d, i: ti.i32,
            t: ti.f32, u: ti.f32, v: ti.f32):
    """The :data:`Hit` of triangle hit i at t (u, v its barycentrics; i < 0 none) or of
    the ground plane where that is nearer."""
    mat = -1
    t_hit = t
    ng = ti.Vector([0.0, 0.0, 1.0])
    ns = ng
    if i >= 0:
        mat = geo.tri_mat[i]
        ng = geo.tri[i, 1].cross(geo.tri[i, 2]).normalized()
        ns = ((1.0 - u - v) * geo.tri_nrm[i, 0] + u * geo.tri_nrm[i, 1]
              + v * geo.tri_nrm[i, 2]).normalized()
    if ground_on != 0 and d.z != 0.0:
        tg = (ground_z - o.z) / d.z
        if 0.0 < tg < t_hit:
            t_hit = tg
            mat = MAT_GROUND
            ng = ti.Vector([0.0, 0.0, 1.0])
            ns = ng
    return Hit(mat=mat, t=t_hit, ng=ng, ns=ns)


@ti.func
def exp_vec(v):
    return ti.Vector([ti.exp(v.x), ti.exp(v.y), ti.exp(v.z)])


@ti.func
def shadow(geo: ti.template(), frame, o, d, medium: ti.i32, skey: ti.template(),
           snode: ti.template()):
    """Transmittance towards the sun along o + t d: (vec3, 1 if it crossed a dielectric);
    ``medium`` the one the ray starts in."""
    mats = ti.static(geo.mats)
    eps = frame.eps
    tr = ti.Vector([1.0, 1.0, 1.0])
    through = 0
    cur = medium
    k = 0
    if frame.transparent_shadows == 0:  # blocked or not: the ground plane, then any triangle
        k = MAX_SHADOW_CROSSINGS + 1
        if frame.ground_on != 0 and d.z != 0.0 and (frame.ground_z - o.z) / d.z > 0.0:
            tr = ti.Vector([0.0, 0.0, 0.0])
        elif any_hit(geo.nodes, geo.blocks, frame.n_tri, o, d, INF, skey, snode) != 0:
            tr = ti.Vector([0.0, 0.0, 0.0])
    while k <= MAX_SHADOW_CROSSINGS:
        hit = hit_scene(geo, frame, o, d, INF, skey, snode)
        mat = hit.mat
        t = hit.t
        ng = hit.ng
        if mat < 0:
            break
        props = mats[mat, 3]
        if ti.cast(props.x, ti.i32) != TYPE_DIELECTRIC or k == MAX_SHADOW_CROSSINGS:
            tr = ti.Vector([0.0, 0.0, 0.0])
            break
        sigma = mats[cur, 2]
        if sigma.max() > 0.0:
            tr *= exp_vec(-sigma * t)
        cos_i = ti.abs(d.dot(ng))
        front = d.dot(ng) < 0.0
        f = 0.0
        if front:
            f, _c = fresnel_dielectric(cos_i, mats[cur, 3].z, props.z)
            cur = mat
        else:
            f, _c = fresnel_dielectric(cos_i, props.z, 1.0)
            cur = MAT_AIR
        tr *= 1.0 - f
        through = 1
        ngf = ng if front else -ng
        o = o + t * d - ngf * eps
        k += 1
    return tr, through
