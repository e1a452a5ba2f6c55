"""Equations of state (Domaradzki et al. 2014, eq. 2 and 4; Mueller et al. 2003).

Water: p = k (rho - rho0), k = c0^2 (weakly compressible: c0 is a numerical sound
speed about ten times the fastest flow, so density varies by about 1%). At a free
surface the kernel sum is truncated and rho < rho0; the negative pressure would pull
surface particles into clumps (tensile instability), so it is clipped to zero when
``clamp`` is set -- the same remedy the paper applies to air at interfaces, eq. (4).
"""
import taichi as ti


@ti.func
def linear_eos(rho, rho0, k, clamp: ti.template()):
    """p = k (rho - rho0) in Pa; clipped at zero when ``clamp`` (eq. 2 / eq. 4)."""
    p = k * (rho - rho0)
    if ti.static(clamp):
        p = ti.max(p, 0.0)
    return p
