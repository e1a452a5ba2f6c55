"""Equations of state (Domaradzki et al. 2014, eq. 2 and 4; Mueller et al. 2003).

Water: p = k (rho - rho0), k = c0^2 (weakly compressible: c0 is a numerical sound
speed about ten times the fastest flow, so density varies by about 1%). At a free
surface the kernel sum is truncated and rho < rho0; the negative pressure would pull
surface particles into clumps (tensile instability), so it is clipped to zero when
``clamp`` is set -- the same remedy the paper applies to air at interfaces, eq. (4).

Pressure force. Eq. (2) of the paper (after Mueller et al. 2003) is
f_i = -sum_j (p_i + p_j)/2 (m_j/rho_j) grad W_ij. In the bulk sum_j V_j grad W_ij
vanishes and sum_j V_j p_j grad W_ij is the SPH estimate of grad p, so the printed
form yields grad p / 2: a hydrostatic column then settles at twice rho g H. We use
the pair sum without the 1/2, f_i = -sum_j V_i V_j (p_i + p_j) grad W_ij, which is
the consistent estimate and stays antisymmetric in i, j (momentum conserving).
"""
import taichi as ti

from icemelt.core.terms import Term


@ti.func
def linear_eos(rho, rho0, k, clamp: ti.template()):
    """p = k (rho - rho0) in Pa; clipped at zero when ``clamp`` (eq. 2 / eq. 4)."""
    p = k * (rho - rho0)
    if ti.static(clamp):
        p = ti.max(p, 0.0)
    return p


@ti.data_oriented
class Pressure(Term, name="pressure", stage="forces", always=True,
               citation="Domaradzki et al. 2014, eq. (2); Mueller et al. 2003",
               docs="docs/model.md#pressure-eq-2"):
    """The pressure pair force, eq. (2) without its 1/2 (docs/model.md, "Pressure"):
    f_i += -(p_i + p_j) V_i V_j grad W_ij, a term of the force pass
    (:class:`icemelt.sph.wcsph.WCSPH`); antisymmetric in i and j."""

    @ti.func
    def pair(self, i, j, r_vec, r2, acc: ti.template()):
        acc.f += -(acc.p + self.particles.p[j]) * acc.vol * acc.vol_j * acc.grad

    @ti.func
    def ice_pair(self, i, j, r_vec, r2, acc: ti.template()):
        # the fluid -> ice half of the same pair: the same expression from the ice's side
        acc.f += -(acc.p + self.particles.p[j]) * acc.vol * acc.vol_j * acc.grad
