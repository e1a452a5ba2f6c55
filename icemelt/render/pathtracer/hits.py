"""Scene queries of the path tracer (Taichi funcs): the closest surface along a ray
(triangles of the BVH plus the analytic ground plane) and the transmittance of a
shadow ray towards the sun: 0 or 1 by an any-hit walk when dielectrics block the
sun, else straight through dielectrics (Fresnel transmission 1 - F per interface,
Beer-Lambert absorption between them) by a chain of closest hits, ended by the
first opaque one.
"""
import taichi as ti

from icemelt.render.pathtracer.traversal import INF, any_hit, closest_hit, closest_hit_pair
from icemelt.render.pathtracer.materials import MAT_AIR, MAT_GROUND, TYPE_DIELECTRIC, fresnel_dielectric

MAX_SHADOW_CROSSINGS = 8


@ti.func
def hit_scene(nodes: ti.template(), blocks: ti.template(), tri: ti.template(),
              tri_nrm: ti.template(), tri_mat: ti.template(), n_tri: ti.i32, ground_on: ti.i32,
              ground_z: ti.f32, o, d, t_max: ti.f32, skey: ti.template(), snode: ti.template()):
    """Closest surface: (material, t, geometric normal, shading normal); material -1 on a
    miss. skey, snode: the walk stack (``traversal.walk_stack``)."""
    i, t, u, v = closest_hit(nodes, blocks, n_tri, o, d, t_max, skey, snode)
    return surface(tri, tri_nrm, tri_mat, ground_on, ground_z, o, d, i, t, u, v)


@ti.func
def hit_scene_pair(nodes: ti.template(), blocks: ti.template(), tri: ti.template(),
                   tri_nrm: ti.template(), tri_mat: ti.template(), n_tri: ti.i32,
                   ground_on: ti.i32, ground_z: ti.f32, oa, da, live_a: ti.i32, ob, db,
                   live_b: ti.i32, ska: ti.template(), sna: ti.template(), skb: ti.template(),
                   snb: ti.template()):
    """:func:`hit_scene` of two rays walked together (``traversal.closest_hit_pair``);
    a ray with live 0 is not traced (its material comes back -1)."""
    ia, ta, ua, va, ib, tb, ub, vb = closest_hit_pair(nodes, blocks, n_tri, oa, da, live_a, ob,
                                                      db, live_b, INF, ska, sna, skb, snb)
    mat_a, ta, nga, nsa = surface(tri, tri_nrm, tri_mat, ground_on if live_a != 0 else 0,
                                  ground_z, oa, da, ia, ta, ua, va)
    mat_b, tb, ngb, nsb = surface(tri, tri_nrm, tri_mat, ground_on if live_b != 0 else 0,
                                  ground_z, ob, db, ib, tb, ub, vb)
    return mat_a, ta, nga, nsa, mat_b, tb, ngb, nsb


@ti.func
def surface(tri: ti.template(), tri_nrm: ti.template(), tri_mat: ti.template(),
            ground_on: ti.i32, ground_z: ti.f32, o, d, i: ti.i32, t: ti.f32, u: ti.f32,
            v: ti.f32):
    """(material, t, geometric normal, shading normal) of triangle hit i at t (u, v its
    barycentrics; i < 0 none) or of the ground plane where that is nearer."""
    mat = -1
    t_hit = t
    ng = ti.Vector([0.0, 0.0, 1.0])
    ns = ng
    if i >= 0:
        mat = tri_mat[i]
        ng = tri[i, 1].cross(tri[i, 2]).normalized()
        ns = ((1.0 - u - v) * tri_nrm[i, 0] + u * tri_nrm[i, 1] + v * tri_nrm[i, 2]).normalized()
    if ground_on != 0 and d.z != 0.0:
        tg = (ground_z - o.z) / d.z
        if 0.0 < tg < t_hit:
            t_hit = tg
            mat = MAT_GROUND
            ng = ti.Vector([0.0, 0.0, 1.0])
            ns = ng
    return mat, t_hit, ng, ns


@ti.func
def exp_vec(v):
    return ti.Vector([ti.exp(v.x), ti.exp(v.y), ti.exp(v.z)])


@ti.func
def shadow(nodes: ti.template(), blocks: ti.template(), tri: ti.template(),
           tri_nrm: ti.template(), tri_mat: ti.template(), n_tri: ti.i32, ground_on: ti.i32,
           ground_z: ti.f32, mats: ti.template(), o, d, medium: ti.i32, eps: ti.f32,
           transparent: ti.i32, skey: ti.template(), snode: ti.template()):
    """Transmittance towards the sun along o + t d: (vec3, 1 if it crossed a dielectric)."""
    tr = ti.Vector([1.0, 1.0, 1.0])
    through = 0
    cur = medium
    k = 0
    if transparent == 0:  # blocked or not: the ground plane, then any triangle
        k = MAX_SHADOW_CROSSINGS + 1
        if ground_on != 0 and d.z != 0.0 and (ground_z - o.z) / d.z > 0.0:
            tr = ti.Vector([0.0, 0.0, 0.0])
        elif any_hit(nodes, blocks, n_tri, o, d, INF, skey, snode) != 0:
            tr = ti.Vector([0.0, 0.0, 0.0])
    while k <= MAX_SHADOW_CROSSINGS:
        mat, t, ng, _ns = hit_scene(nodes, blocks, tri, tri_nrm, tri_mat, n_tri, ground_on,
                                    ground_z, o, d, INF, skey, snode)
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
