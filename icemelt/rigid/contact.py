"""Particle contact of rigid ice: spring-dashpot normal force with Coulomb friction
(the discrete-element model of Cundall & Strack 1979, as used for particle-based
rigid bodies by Tanaka, Sakai & Koshizuka 2007, and Harada et al. 2007).

Two particles of diameter d (the spacing) touch when r_ij < d. With n = r_ij / r,
overlap delta = d - r, relative velocity v_ij = v_i - v_j, v_n = v_ij . n:

    f_n = max(k delta - c_n v_n, 0)                  (no adhesion)
    c_n = 2 zeta sqrt(m_eff k),  zeta = -ln e / sqrt(pi^2 + ln^2 e)
    f_t = -min(mu f_n, m_eff |v_t| / dt) v_t / |v_t|   (Coulomb, v_t = v_ij - v_n n)

e is the restitution of one contact, m_eff the pair's reduced mass (the ice
particle's own mass against a solid). Departure from Cundall & Strack: no
tangential spring (it needs per-contact history, which the per-step reorder of the
particle arrays does not keep); the friction below the Coulomb limit is the force
that stops the relative sliding in one step, so a body held by friction creeps at
most about g sin(angle) dt per step instead of sliding.

Ice against solids and walls: the faces of a solid, not its particles. Spheres on a
lattice make an egg crate: a body's bottom particles drop between the floor's
particles and catch on the next row, so a block on an incline steeper than its
friction angle does not slide. Solid particles sit on the lattice, so each is a
cube of edge d whose faces without a solid neighbour are exposed (a 6-bit mask from
its lattice neighbours, :func:`face_bit`). An ice particle i at r = x_i - x_j
meets solid particle j on the exposed face a with the largest gap g = r . n_a
(n_a = +-e_x, e_y or e_z; the separating axis of the cube), with the tent weight

    w_ij = prod_b max(0, 1 - |t_b| / d),  t = r - g n_a   (the offset along the face)

so the overlap is delta = d - g and the spring and dashpot are k w_ij and c_n w_ij.
Over a flat lattice face the tents sum to exactly 1 wherever i is (a partition of
unity), so the face is flat: sliding along it meets no bumps, a particle directly
above an edge sees the top face only, and the force falls to zero linearly over one
spacing past an edge. A face acts only on ice particles less than half a spacing
behind it (g > -d/2).
"""
import math
from dataclasses import dataclass

import taichi as ti


def damping_ratio(restitution: float) -> float:
    """zeta of a linear spring-dashpot with coefficient of restitution e (-)."""
    ln_e = math.log(restitution)
    return -ln_e / math.sqrt(math.pi ** 2 + ln_e ** 2)


def default_stiffness(m_particle: float, gravity: float, spacing: float) -> float:
    """1000 m_p g / s (N/m): a column of 10 particles compresses its contact by s / 100."""
    return 1000.0 * m_particle * max(gravity, 9.81) / spacing


def contact_dt(m_particle: float, stiffness: float) -> float:
    """Step limit 0.1 sqrt(m_p / k) (s): about 60 steps per contact oscillation."""
    return 0.1 * math.sqrt(m_particle / stiffness)


@dataclass(frozen=True)
class RigidParams:
    """Constants of the rigid stage (SI units)."""

    diameter: float          # contact distance d = spacing (m)
    stiffness: float         # k (N/m)
    zeta: float              # damping ratio (-)
    mu_solid: float          # friction ice-solid (-)
    mu_ice: float            # friction ice-ice (-)
    split_every: int         # steps between connected-component checks
    m_particle: float        # ice particle mass (kg)
    box_lo: tuple            # inner faces of the domain walls (m); an ice particle
    box_hi: tuple            # a spacing beyond one has escaped

    @property
    def dt_limit(self) -> float:
        return contact_dt(self.m_particle, self.stiffness)


@ti.func
def face_bit(r_vec, d):
    """Bit of the face of solid particle i that its solid lattice neighbour j occupies
    (r_vec = x_i - x_j): 1 << (2 a) for +e_a, 1 << (2 a + 1) for -e_a; 0 when j is
    not a face neighbour."""
    bit = 0
    for a in ti.static(range(3)):
        off = 0.0
        for b in ti.static(range(3)):
            if b != a:
                off += ti.abs(r_vec[b])
        if ti.abs(r_vec[a]) > 0.75 * d and ti.abs(r_vec[a]) < 1.25 * d and off < 0.25 * d:
            if r_vec[a] < 0.0:
                bit = 1 << (2 * a)
            else:
                bit = 1 << (2 * a + 1)
    return bit


@ti.func
def face_normal(r_vec, exposed):
    """Outward normal of the exposed face (mask ``exposed``) of solid particle j with
    the largest gap to r_vec = x_i - x_j; zero when no face is exposed."""
    g = -1e30
    n = ti.Vector([0.0, 0.0, 0.0])
    for a in ti.static(range(3)):
        if ((exposed >> (2 * a)) & 1) == 1 and r_vec[a] > g:
            g = r_vec[a]
            n = ti.Vector([1.0 if b == a else 0.0 for b in range(3)])
        if ((exposed >> (2 * a + 1)) & 1) == 1 and -r_vec[a] > g:
            g = -r_vec[a]
            n = ti.Vector([-1.0 if b == a else 0.0 for b in range(3)])
    return n


@ti.func
def face_contact_force(r_vec, n, v, m_eff, dt, d, k, zeta, mu):
    """Force on ice particle i from the face of solid particle j with outward unit
    normal n (N; zero for n = 0): r_vec = x_i - x_j, v the velocity of i (the solid
    is still). Only for -d/2 < g < d: an ice particle more than half a spacing behind
    the face's particle is past it (a deeper particle holds it); without that bound
    the outer layer of a two-layer wall, whose only exposed face looks outwards, would
    pull a deeply pressed ice particle through the wall."""
    g = r_vec.dot(n)
    t = r_vec - g * n
    w = 1.0
    for a in ti.static(range(3)):
        w *= ti.max(1.0 - ti.abs(t[a]) / d, 0.0)
    f = ti.Vector([0.0, 0.0, 0.0])
    if g > -0.5 * d and g < d and w > 0.0 and n.dot(n) > 0.5:
        v_n = v.dot(n)
        f_n = w * ti.max(k * (d - g) - 2.0 * zeta * ti.sqrt(m_eff * k) * v_n, 0.0)
        v_t = v - v_n * n
        s_t = v_t.norm()
        f = f_n * n
        if s_t > 1e-12:
            f -= (ti.min(mu * f_n, w * m_eff * s_t / dt) / s_t) * v_t
    return f


@ti.func
def contact_force(r_vec, r, v_ij, m_eff, dt, d, k, zeta, mu):
    """Force on i from j (N) for r = |r_vec| < d, r_vec = x_i - x_j."""
    n = r_vec / r
    v_n = v_ij.dot(n)
    f_n = ti.max(k * (d - r) - 2.0 * zeta * ti.sqrt(m_eff * k) * v_n, 0.0)
    v_t = v_ij - v_n * n
    s_t = v_t.norm()
    f = f_n * n
    if s_t > 1e-12:
        f -= (ti.min(mu * f_n, m_eff * s_t / dt) / s_t) * v_t
    return f
