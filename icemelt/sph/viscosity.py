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


def effective_viscosity(mu: float, rho0: float, alpha: float, c0: float, spacing: float) -> float:
    """Dynamic viscosity (Pa s) with Monaghan's artificial term folded in."""
    return mu + rho0 * alpha * c0 * spacing / 10.0


@ti.func
def pair_mean_viscous_force(mu_i, mu_j, vol_i, vol_j, v_ij, r_vec, r2, grad, h: ti.template()):
    """Force on i from j (N), eq. (3) with the pair mean of the viscosities."""
    return (5.0 * (mu_i + mu_j) * vol_i * vol_j * v_ij.dot(r_vec)
            / (r2 + ti.static(0.01 * h * h))) * grad
