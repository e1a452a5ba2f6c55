"""Particle contact of rigid ice: spring-dashpot normal force with Coulomb friction
(the discrete-element model of Cundall & Strack 1979, as used for particle-based
rigid bodies by Tanaka, Sakai & Koshizuka 2007, and Harada et al. 2007).

Two particles of diameter d (the spacing) touch when r_ij < d. With n = r_ij / r,
overlap delta = d - r, relative velocity v_ij = v_i - v_j, v_n = v_ij . n:

    f_n = max(k delta - c_n v_n, 0)                  (no adhesion)
    c_n = 2 zeta sqrt(m_eff k),  zeta from e for the clipped force (clipped_restitution)
    f_t = -min(mu f_n, m_eff |v_t| / dt) v_t / |v_t|   (Coulomb, v_t = u_ij - (u_ij . n) n)

e is the restitution of one contact. m_eff is the body's share of its effective mass
at the contact, not one particle's mass: a body of many particles touching along a
patch moves as a whole, so the dashpot and the friction cap must see the body. For a
load spread over the contact patch of body b (weights w_i, W = sum w_i, moment arms
(r_i x n_i), all of the previous rigid sub-step),

    1 / M_b,patch = 1 / M_b + m_b . I_b^-1 m_b,   m_b = sum_i w_i (r_i x n_i) / W   (world I)
    m_eff,i = w_i M_b,patch / W                   (two bodies: 1/m_eff = 1/m_a + 1/m_b)

which is 1 / M + (r x n) . I^-1 (r x n) for a single contact and M / W for a body
resting flat, so that the sum of the dashpots, sum 2 zeta sqrt(m_eff,i k w_i) =
2 zeta sqrt(M k W), damps the whole body at zeta (its restitution is e), and the sum
of the friction caps, sum m_eff,i |v_t| / dt = M |v_t| / dt, stops a sliding body in
one step. The slip v_t is predicted over the step with the body's acceleration from
gravity and the fluid, so friction below the Coulomb limit holds a body still instead
of letting it creep by g sin(angle) dt a step. Departure from Cundall & Strack: no
tangential spring (it needs per-contact history, which the per-step reorder of the
particle arrays does not keep).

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


def clipped_restitution(zeta: float) -> float:
    """Restitution of a linear spring-dashpot contact whose force is clipped at zero
    (no adhesion): the contact ends when k delta + c d(delta)/dt reaches zero, before
    the spring is relaxed, so e is larger than the unclipped exp(-pi zeta / sqrt(1 -
    zeta^2)) and reaches 0 only as zeta grows past 1 (Schwager & Poeschel 2007). Closed
    forms of the damped oscillator in units omega = 1, delta(0) = 0, delta'(0) = 1."""
    if zeta <= 0.0:
        return 1.0
    if abs(zeta - 1.0) < 1e-6:
        zeta = 1.0 + 1e-6
    if zeta < 1.0:
        wd = math.sqrt(1.0 - zeta * zeta)
        t = math.atan2(2.0 * zeta * wd, 2.0 * zeta * zeta - 1.0) / wd
        return abs(math.exp(-zeta * t) * (math.cos(wd * t) - zeta / wd * math.sin(wd * t)))
    s = math.sqrt(zeta * zeta - 1.0)
    r1, r2 = -zeta + s, -zeta - s
    t = math.log((1.0 + 2.0 * zeta * r2) / (1.0 + 2.0 * zeta * r1)) / (2.0 * s)
    return abs((r1 * math.exp(r1 * t) - r2 * math.exp(r2 * t)) / (2.0 * s))


def damping_ratio(restitution: float) -> float:
    """zeta of a no-adhesion linear spring-dashpot with coefficient of restitution e (-):
    the root of clipped_restitution(zeta) = e (bisection; e falls with zeta)."""
    if restitution >= 1.0:
        return 0.0
    lo, hi = 0.0, 1.0
    while clipped_restitution(hi) > restitution:
        hi *= 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if clipped_restitution(mid) > restitution else (lo, mid)
    return 0.5 * (lo + hi)


def default_stiffness(m_particle: float, gravity: float, spacing: float) -> float:
    """1000 m_p g / s (N/m): a column of 10 particles compresses its contact by s / 100."""
    return 1000.0 * m_particle * max(gravity, 9.81) / spacing


def contact_dt(m_particle: float, stiffness: float) -> float:
    """Sub-step limit 0.1 sqrt(m_p / k) (s) of the rigid stage: about 60 sub-steps per
    contact oscillation of a one-particle body (a body of more particles on the same
    springs oscillates more slowly)."""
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
        """Longest rigid sub-step (s); the fluid step is not bound by it. Shorter by
        zeta above 1 (a low restitution), which keeps the explicit dashpot stable."""
        return contact_dt(self.m_particle, self.stiffness) / max(1.0, self.zeta)

    def substeps(self, dt: float) -> int:
        """Rigid sub-steps in a fluid step of ``dt`` (s)."""
        return max(1, int(math.ceil(dt / self.dt_limit - 1e-6)))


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
def face_weight(r_vec, n, d):
    """Tent weight w of the contact of ice particle i with the face (outward normal n,
    zero for none) of solid particle j, r_vec = x_i - x_j: zero unless -d/2 < g < d."""
    g = r_vec.dot(n)
    t = r_vec - g * n
    w = 1.0
    for a in ti.static(range(3)):
        w *= ti.max(1.0 - ti.abs(t[a]) / d, 0.0)
    if g <= -0.5 * d or g >= d or n.dot(n) < 0.5:
        w = 0.0
    return w


@ti.func
def face_contact_force(r_vec, n, v, u, m_eff, dt, d, k, zeta, mu):
    """Force on ice particle i from the face of solid particle j with outward unit
    normal n (N; zero for n = 0): r_vec = x_i - x_j, v the velocity of i (the solid
    is still), u its velocity predicted over dt without contacts (for the slip), m_eff
    the body's effective mass per unit contact weight (module docstring).
    Only for -d/2 < g < d: an ice particle more than half a spacing behind
    the face's particle is past it (a deeper particle holds it); without that bound
    the outer layer of a two-layer wall, whose only exposed face looks outwards, would
    pull a deeply pressed ice particle through the wall."""
    g = r_vec.dot(n)
    w = face_weight(r_vec, n, d)
    f = ti.Vector([0.0, 0.0, 0.0])
    if w > 0.0:
        v_n = v.dot(n)
        f_n = w * ti.max(k * (d - g) - 2.0 * zeta * ti.sqrt(m_eff * k) * v_n, 0.0)
        v_t = u - u.dot(n) * n
        s_t = v_t.norm()
        f = f_n * n
        if s_t > 1e-12:
            f -= (ti.min(mu * f_n, w * m_eff * s_t / dt) / s_t) * v_t
    return f


@ti.func
def contact_force(r_vec, r, v_ij, u_ij, m_eff, dt, d, k, zeta, mu):
    """Force on i from j (N) for r = |r_vec| < d, r_vec = x_i - x_j; v_ij the relative
    velocity, u_ij the same predicted over dt without contacts."""
    n = r_vec / r
    v_n = v_ij.dot(n)
    f_n = ti.max(k * (d - r) - 2.0 * zeta * ti.sqrt(m_eff * k) * v_n, 0.0)
    v_t = u_ij - u_ij.dot(n) * n
    s_t = v_t.norm()
    f = f_n * n
    if s_t > 1e-12:
        f -= (ti.min(mu * f_n, m_eff * s_t / dt) / s_t) * v_t
    return f


@ti.func
def patch_inverse_mass(mass, I_inv, W, arm):
    """1 / m_eff per unit contact weight of a body (1/kg): W (1 / M + m . I^-1 m) with
    m = arm / W, arm = sum_i w_i (r_i x n_i) (module docstring); 0 without contacts."""
    inv = 0.0
    if W > 0.0 and mass > 0.0:
        m = arm / W
        inv = W * (1.0 / mass + m.dot(I_inv @ m))
    return inv


@ti.func
def point_inverse_mass(mass, I_inv, r, n):
    """1 / M + (r x n) . I^-1 (r x n) (1/kg): a body's inverse effective mass at one
    contact at offset r from its centre with normal n."""
    c = r.cross(n)
    return 1.0 / mass + c.dot(I_inv @ c)
