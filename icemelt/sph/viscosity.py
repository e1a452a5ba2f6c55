"""Pair-mean viscosity of Domaradzki et al. 2014, eq. (3).

Eq. (3) sums (mu_i + mu_j)/2 m_j u_ji / rho lap W over neighbours: the pair mean of
the two viscosities times an SPH Laplacian of velocity. We keep the pair mean and
use the gradient-based Laplacian of Monaghan 2005 (the "(d+2)" form), which is
stable with the cubic spline and conserves linear and angular momentum:

f_i = sum_j (mu_i + mu_j)/2 * 2 (d + 2) V_i V_j (v_ij . r_ij) / (r^2 + 0.01 h^2) grad W_ij

with v_ij = v_i - v_j, r_ij = x_i - x_j, d = 3. Weakly compressible SPH also needs
numerical dissipation: Monaghan's artificial viscosity alpha enters as the equivalent
kinematic viscosity nu = alpha c0 s / (2 (d + 2)) (s the spacing = smoothing length),
added to each fluid's physical viscosity, see :func:`effective_viscosity`.
"""
import taichi as ti

from icemelt.core.state import KIND_ICE, KIND_SOLID
from icemelt.core.terms import Term


def effective_viscosity(mu: float, rho0: float, alpha: float, c0: float, spacing: float) -> float:
    """Dynamic viscosity (Pa s) with Monaghan's artificial term folded in."""
    return mu + rho0 * alpha * c0 * spacing / 10.0


@ti.func
def pair_mean_viscous_force(mu_i, mu_j, vol_i, vol_j, v_ij, r_vec, r2, grad, h: ti.template()):
    """Force on i from j (N), eq. (3) with the pair mean of the viscosities."""
    return (5.0 * (mu_i + mu_j) * vol_i * vol_j * v_ij.dot(r_vec)
            / (r2 + ti.static(0.01 * h * h))) * grad


@ti.data_oriented
class Viscosity(Term, name="viscosity", stage="forces", always=True,
                citation="Domaradzki et al. 2014, eq. (3); Monaghan 2005",
                docs="docs/model.md#viscosity-eq-3"):
    """Eq. (3) as :func:`pair_mean_viscous_force`, a term of the force pass. Against
    boundaries (solids, ice) the pair is no-slip with the fluid's own viscosity at the
    boundary's velocity: zero for solids and static ice, the stored rigid velocity for
    rigid ice (docs/model.md, "Boundaries")."""

    def __init__(self, sph, params):
        super().__init__(sph, params)
        self.mat = sph.mat
        self.h = sph.params.h
        self.rigid = sph.params.rigid

    @ti.func
    def pair(self, i, j, r_vec, r2, acc: ti.template()):
        # no branch (the force loop vectorises): selects on j's kind
        kind_j = acc.kind_j
        wall = kind_j == KIND_SOLID or kind_j == KIND_ICE
        mu_j = ti.select(wall, acc.mu, self.mat.mu[kind_j])   # no-slip: the fluid's own
        still = kind_j == KIND_SOLID
        if ti.static(not self.rigid):
            still = wall
        v_j = ti.select(still, 0.0, 1.0) * self.particles.state.v[j]
        acc.f += pair_mean_viscous_force(acc.mu, mu_j, acc.vol, acc.vol_j, acc.v - v_j,
                                         r_vec, r2, acc.grad, ti.static(self.h))

    @ti.func
    def ice_pair(self, i, j, r_vec, r2, acc: ti.template()):
        # the fluid -> ice half: the fluid's viscosity on both sides, as the fluid sees it
        mu_j = self.mat.mu[acc.kind_j]
        acc.f += pair_mean_viscous_force(mu_j, mu_j, acc.vol, acc.vol_j,
                                         acc.v - self.particles.state.v[j], r_vec, r2, acc.grad,
                                         ti.static(self.h))
