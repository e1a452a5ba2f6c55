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

    @property
    def dt_limit(self) -> float:
        return contact_dt(self.m_particle, self.stiffness)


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
