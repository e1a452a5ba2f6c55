"""Thermal radiation between the surfaces of ice, water and solids and the room: a term
of the heat pass (docs/model.md, "Thermal radiation"; docs/architecture.md, "Terms").

Each surface particle i of a radiating kind exchanges grey-body radiation with the
room, an enclosure at the ambient temperature T_a (Stefan-Boltzmann; Incropera &
DeWitt, Fundamentals of Heat and Mass Transfer, 6th ed., eq. 1.7 and section 13.3):

    P_i = eps_i sigma A_i (T_seen^4 - T_i^4)      (W, temperatures in K)

with eps_i the kind's emissivity, A_i the particle's share of the surface area and
T_seen^4 the fourth power the particle sees: the room's T_a^4, except for the part of
its view that solid objects held at a set temperature fill (below).

Surface area from the particles. The particles of ice, water and solids sit on the
simulation lattice (spacing s), so a particle's surface is the faces of its lattice
cell with no condensed particle (ice, water, solid) beside it: a face of a block gets
s^2 per particle, exactly its area. A slanted or curved surface is a staircase of
such faces, whose count overstates the area by ||n||_1 = |n_x| + |n_y| + |n_z| for a
surface of unit normal n (1.5 x on a sphere); the particle's faces then count
1 / ||n||_1 each, with n the direction of the colour gradient -sum_j grad W_ij over its
condensed neighbours (the continuum-surface normal of Brackbill, Kothe & Zemach 1992).
A particle at the edge of a block (two open faces at right angles whose diagonal cells
are open too) keeps both faces whole: its normal is tilted, but its surface is two flat
faces, not a staircase (a particle with one open face is always read as part of a
surface, whose normal then says how much of a staircase it is). This gives a cube's
area exactly and a sphere's to -1.7 % / -0.3 % at 5 / 8 spacings of radius
(tests/thermal/test_radiation.py).
Neighbours are read in the frame of the lattice the particle was made on: the body
frame for particles of the same rigid body (their offsets r0), the world frame for
every other neighbour (water, other objects; melt water has no lattice of its own).

Objects held at a set temperature (a hot plate, a cold support) radiate to the
particles that face them. View factors are simple and unobstructed: object k is a
sphere of its mesh's area A_k at its centroid c_k, which fills the fraction
F = min(R_k^2 / d^2, 1) cos theta of the view of a surface element facing it at angle
theta (R_k = sqrt(A_k / 4 pi), d = |c_k - x_i|; exact for a sphere above the element's
horizon, Incropera & DeWitt, Table 13.1). A particle's area times view factor is the
sum of s^2 F over its open faces f, each seen from the face's centre half a spacing out
(for a staircase the faces' projections add up to the surface's own), or A_i F with its
world normal, seen from x_i, for a particle of a rigid body (whose faces are in the
body's frame). The object emits eps_k sigma T_k^4 and reflects the room, so the particle gains eps_i sigma A_i F eps_k (T_k^4 - T_a^4) on top
of the room's share; the objects fill at most the particle's whole view. No ray is
traced: other ice between the object and i does not shade it. The room (walls, air)
is the enclosure at T_a; air is transparent.

The exchange is explicit in the step; its stability limit dt <= 0.25 m c / (4 eps sigma
T^3 A) with the largest area a particle can have (6 s^2) and the hottest temperature
in the scene is the term's time-step limit, far above the acoustic step in any scene.
"""
import math
from dataclasses import dataclass
from typing import Tuple

import taichi as ti

from icemelt.core.state import KIND_AIR, KIND_ICE, KIND_NAMES, KIND_SOLID, KIND_WATER
from icemelt.core.terms import Term
from icemelt.sph.kernels import cubic_grad

#: Stefan-Boltzmann constant (W/(m^2 K^4)), CODATA 2018.
SIGMA = 5.670374419e-8
#: 0 degC in K.
KELVIN = 273.15
#: Neighbour distances (spacings) that classify a neighbour as across a face of the
#: particle's cell (1) or across an edge (sqrt 2); (sqrt 3, a corner) is not read.
FACE_REACH = 1.2
EDGE_REACH = 1.6
#: axis pairs (a, b), a < b, in the order of the edge bits
_AXIS_PAIRS = ((0, 1), (0, 2), (1, 2))
#: outward direction of face f = 2 axis + (1 on the negative side)
_FACE_DIRS = tuple(tuple((1.0 if f % 2 == 0 else -1.0) if a == f // 2 else 0.0 for a in range(3))
                   for f in range(6))


@dataclass(frozen=True)
class RadiationParams:
    """The term's constants (SI units, K), from the scene's ``radiation`` keys."""

    ambient: float                              # T_a (K)
    emissivity: Tuple[float, float, float, float]   # per kind (KIND_*), air 0
    spacing: float                              # s (m)
    h: float                                    # kernel support radius (m)
    rigid: bool = False                         # body particles read their body frame
    # objects held at a set temperature: (centre x, y, z (m), R_k (m), T_k (K), eps_k)
    objects: Tuple[Tuple[float, float, float, float, float, float], ...] = ()
    dt_max: float = math.inf                    # the term's time-step limit (s)

    @classmethod
    def of_scene(cls, scene, h: float, meshes, materials, rigid: bool) -> "RadiationParams":
        """The term's constants for ``scene`` (its ``radiation`` section), kernel radius
        ``h`` (m), the objects' world ``meshes`` (trimesh, scene order) and the
        materials table (for the time-step limit)."""
        keys = scene.radiation
        ambient = (scene.air.temperature if keys.ambient_temperature is None
                   else keys.ambient_temperature) + KELVIN
        eps = keys.emissivity
        emissivity = tuple(0.0 if name == "air" else float(getattr(eps, name))
                           for name in KIND_NAMES)
        objects = []
        hottest = ambient
        for obj, mesh in zip(scene.objects, meshes):
            if obj.kind == "solid" and obj.fixed_temperature and not obj.insulated:
                radius = math.sqrt(float(mesh.area) / (4.0 * math.pi))
                centre = tuple(float(c) for c in mesh.centroid)
                objects.append(centre + (radius, obj.temperature + KELVIN, float(eps.solid)))
                hottest = max(hottest, obj.temperature + KELVIN)
        for obj in scene.objects:
            if obj.kind != "air":
                hottest = max(hottest, obj.temperature + KELVIN)
        s = float(scene.spacing)
        # the smallest m c of a radiating particle: m = rho0 s^3 (the lattice's mass)
        mc = min(materials.rest_density[k] * materials.thermal_mass_factor[k]
                 * materials.heat_capacity[k] for k in (KIND_WATER, KIND_ICE, KIND_SOLID)) * s ** 3
        worst = 4.0 * max(emissivity) * SIGMA * hottest ** 3 * 6.0 * s * s
        dt_max = 0.25 * mc / worst if worst > 0 else math.inf
        return cls(ambient=float(ambient), emissivity=emissivity, spacing=s, h=float(h),
                   rigid=bool(rigid), objects=tuple(objects), dt_max=float(dt_max))


@ti.func
def _edge_bit(a: ti.template(), b: ti.template(), neg_a, neg_b):
    """Bit of the edge cell of axes a < b (static) on the sides neg_a, neg_b (0 or 1)."""
    return 1 << (6 + ti.static(_AXIS_PAIRS.index((a, b))) * 4 + neg_a * 2 + neg_b)


@ti.data_oriented
class Radiation(Term, name="radiation", stage="heat",
                citation="Stefan-Boltzmann grey-body exchange (Incropera & DeWitt, eq. 1.7, 13.3)",
                docs="docs/model.md#thermal-radiation"):
    """The term of the module docstring, for :class:`icemelt.thermal.heat.HeatSolver`.

    ``area`` holds each particle's surface area of the last step (m^2; 0 inside a body,
    for air and for particles held at a set temperature), ``power`` the radiation each took
    in (W, P_i; :meth:`total_power` sums them)."""

    air_pairs = False   # the pair acts between other kinds only

    @classmethod
    def params_of(cls, scene, ctx):
        if not scene.radiation.enabled:
            return None
        return RadiationParams.of_scene(scene, ctx.h, ctx.meshes, ctx.materials, ctx.rigid)

    def __init__(self, heat, params: RadiationParams):
        super().__init__(heat, params)
        particles = heat.particles
        self.area = ti.field(ti.f32, particles.n)
        self.power = ti.field(ti.f32, particles.n)
        self._total = ti.field(ti.f64, ())
        self.eps = ti.field(ti.f32, len(KIND_NAMES))
        for k, e in enumerate(params.emissivity):
            self.eps[k] = e
        fields = {"rad_n": ti.math.vec3, "rad_cells": ti.i32}
        if params.rigid:
            fields.update(rad_b=ti.i32, rad_r0=ti.math.vec3)
            if params.objects:
                fields["rad_nw"] = ti.math.vec3   # world-frame normal for the view factors
        self.fields = fields

    def dt_limit(self) -> float:
        return self.params.dt_max

    @ti.kernel
    def _sum_power(self, n: ti.i32):
        self._total[None] = 0.0
        for i in range(n):
            self._total[None] += ti.cast(self.power[i], ti.f64)

    def total_power(self, n: int) -> float:
        """The radiation the first ``n`` particles took in last step (W): a reduction for
        diagnostics and tests, never run by the step."""
        self._sum_power(n)
        return float(self._total[None])

    @ti.func
    def start(self, i, acc: ti.template()):
        if ti.static(self.params.rigid):
            acc.rad_b = self.particles.attrs.body[i]
            acc.rad_r0 = self.particles.attrs.r0[i]

    @ti.func
    def pair(self, i, j, r_vec, r2, acc: ti.template()):
        kind_j = self.particles.attrs.kind[j]
        if acc.kind != KIND_AIR and kind_j != KIND_AIR and r2 > 0.0:
            rr = r_vec
            if ti.static(self.params.rigid):
                if acc.rad_b >= 0 and self.particles.attrs.body[j] == acc.rad_b:
                    rr = acc.rad_r0 - self.particles.attrs.r0[j]    # the body's own lattice
                if ti.static(bool(self.params.objects)):
                    acc.rad_nw -= cubic_grad(r_vec, ti.sqrt(r2), ti.static(self.params.h))
            d2 = rr.dot(rr)
            acc.rad_n -= cubic_grad(rr, ti.sqrt(d2), ti.static(self.params.h))
            s2 = ti.static(self.params.spacing ** 2)
            if d2 < ti.static(EDGE_REACH ** 2) * s2:
                u = -rr                     # from i toward the neighbour
                mag = ti.abs(u)
                if d2 < ti.static(FACE_REACH ** 2) * s2:
                    axis = 0
                    if mag[1] > mag[axis]:
                        axis = 1
                    if mag[2] > mag[axis]:
                        axis = 2
                    acc.rad_cells |= 1 << (2 * axis + ti.select(u[axis] < 0.0, 1, 0))
                else:                       # across an edge: the two largest components
                    low = 0
                    if mag[1] < mag[low]:
                        low = 1
                    if mag[2] < mag[low]:
                        low = 2
                    n0 = ti.select(u[0] < 0.0, 1, 0)
                    n1 = ti.select(u[1] < 0.0, 1, 0)
                    n2 = ti.select(u[2] < 0.0, 1, 0)
                    if low == 2:
                        acc.rad_cells |= _edge_bit(0, 1, n0, n1)
                    elif low == 1:
                        acc.rad_cells |= _edge_bit(0, 2, n0, n2)
                    else:
                        acc.rad_cells |= _edge_bit(1, 2, n1, n2)

    @ti.func
    def surface_area(self, cells, n):
        """Surface area (m^2) of a particle whose face and edge cells ``cells`` (bits)
        hold condensed neighbours, of colour-gradient normal ``n`` (module docstring)."""
        open_faces = 0
        for f in ti.static(range(6)):
            if cells & (1 << f) == 0:
                open_faces += 1
        area = 0.0
        if open_faces > 0:
            # an edge of a block: two or more open faces, every right angle of them convex
            whole = open_faces >= 2
            for ab in ti.static(_AXIS_PAIRS):
                for sa, sb in ti.static(((0, 0), (0, 1), (1, 0), (1, 1))):
                    fa = ti.static(2 * ab[0] + sa)
                    fb = ti.static(2 * ab[1] + sb)
                    if cells & (1 << fa) == 0 and cells & (1 << fb) == 0:
                        # the cells across the two other edges of the right angle
                        if cells & (_edge_bit(ab[0], ab[1], sa, 1 - sb)
                                    | _edge_bit(ab[0], ab[1], 1 - sa, sb)) != 0:
                            whole = False
            share = 1.0
            norm = n.norm()
            if not whole and norm > 1e-6 * ti.static(1.0 / self.params.h ** 4):
                share = norm / (ti.abs(n[0]) + ti.abs(n[1]) + ti.abs(n[2]))
            area = open_faces * share * ti.static(self.params.spacing ** 2)
        return area

    @ti.func
    def view(self, cells, n, area, x, centre, r2, in_body):
        """Area times view factor (m^2) of a particle at ``x`` toward a sphere of radius^2
        ``r2`` at ``centre`` (module docstring): over its open faces, each seen from the
        face's centre, half a spacing out; for a particle of a rigid body read in its
        body frame, ``area`` seen from ``x`` along its world normal ``n``."""
        seen = 0.0
        if in_body == 0:
            half = ti.static(0.5 * self.params.spacing)
            for f in ti.static(range(6)):
                if cells & (1 << f) == 0:
                    e = ti.Vector(ti.static(_FACE_DIRS[f]))
                    d = centre - (x + half * e)
                    d2 = ti.max(d.dot(d), 1e-12)
                    cos_f = d.dot(e) / ti.sqrt(d2)
                    seen += ti.min(r2 / d2, 1.0) * ti.max(cos_f, 0.0)
            seen *= ti.static(self.params.spacing ** 2)
        else:
            d = centre - x
            d2 = ti.max(d.dot(d), 1e-12)
            seen = area * ti.min(r2 / d2, 1.0) * ti.max(n.normalized(1e-30).dot(d) / ti.sqrt(d2), 0.0)
        return seen

    @ti.func
    def finish(self, i, acc: ti.template()):
        power = 0.0
        area = 0.0
        if acc.kind != KIND_AIR:
            area = self.surface_area(acc.rad_cells, acc.rad_n)
            if area > 0.0:
                t_a4 = ti.static(self.params.ambient ** 4)
                t = acc.T + KELVIN
                flux = area * (t_a4 - (t * t) * (t * t))   # the room (W / (eps sigma))
                if ti.static(bool(self.params.objects)):
                    n = acc.rad_n
                    if ti.static(self.params.rigid):
                        n = acc.rad_nw
                    x = self.particles.state.x[i]
                    in_body = 0
                    if ti.static(self.params.rigid):
                        in_body = ti.select(acc.rad_b >= 0, 1, 0)
                    filled = 0.0
                    gain = 0.0
                    for k in ti.static(range(len(self.params.objects))):
                        cx, cy, cz, radius, t_k, eps_k = ti.static(self.params.objects[k])
                        view = self.view(acc.rad_cells, n, area, x, ti.Vector([cx, cy, cz]),
                                         ti.static(radius * radius), in_body)
                        filled += view
                        gain += view * ti.static(eps_k * (t_k ** 4 - self.params.ambient ** 4))
                    if filled > area:   # the objects fill at most the whole view
                        gain *= area / filled
                    flux += gain
                power = self.eps[acc.kind] * ti.static(SIGMA) * flux
        self.area[i] = area
        self.power[i] = power
        return power

    @ti.func
    def idle(self, i):
        self.area[i] = 0.0
        self.power[i] = 0.0

