"""Heat conduction between particles of every kind: eq. (1) of Domaradzki et al. 2014 in
the multi-material form of Cleary & Monaghan 1999.

Eq. (1), dT_i/dt = alpha sum_j m_j (T_j - T_i) / rho_j lap W_ij, assumes one material.
Between materials the flux needs the conductivities of both sides: Cleary & Monaghan
combine them by the harmonic mean and write the Laplacian with the kernel gradient,

    P_i = V_i sum_j V_j k_ij (T_i - T_j) F_ij,    k_ij = 2 k_i k_j / (k_i + k_j),
    F_ij = 2 (r_ij . grad W_ij) / (r_ij^2 + 0.01 h^2)   (negative),

P_i the heat flowing into particle i (W). The pair term is antisymmetric in i and j,
evaluated by the same operations from either side, so the heat one particle gains is
bit for bit the heat its neighbour loses: total energy changes only by the rounding of
each particle's sum. The harmonic mean is the series conductance of two half-spacings
of different materials, and it is zero when either side is insulated (k = 0).
"""
import taichi as ti


@ti.func
def harmonic_mean(k_i, k_j):
    """2 k_i k_j / (k_i + k_j) (W/(m K)); 0 when either is 0."""
    k = 0.0
    if k_i > 0.0 and k_j > 0.0:
        k = 2.0 * k_i * k_j / (k_i + k_j)
    return k


@ti.func
def pair_heat_flow(vol_i, vol_j, k_ij, T_i, T_j, lap_f):
    """Heat flowing into i from j (W): V_i V_j k_ij (T_i - T_j) F_ij."""
    return (vol_i * vol_j) * k_ij * (T_i - T_j) * lap_f
