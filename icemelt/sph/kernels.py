"""SPH smoothing kernel: the cubic B-spline of Monaghan & Lattanzio 1985 / Monaghan 1992,
written with its support radius h (W = 0 for r >= h).

    q = r / h,  k = 8 / (pi h^3)
    W(r) = k (6 q^3 - 6 q^2 + 1)   for q <= 1/2
         = 2 k (1 - q)^3           for 1/2 < q < 1

With h = 2 x spacing a particle has about 33 neighbours (smoothing length = spacing).

Why not the paper's kernels (Mueller et al. 2003: poly6 for density, spiky for
pressure, a viscosity kernel for the Laplacian): with a weakly compressible equation
of state and little viscosity, a hydrostatic tank built on poly6 + spiky grew kinetic
energy from rest (poly6 is flat at r = 0, so the density barely sees close pairs
while the spiky force does; the mismatch feeds an instability). One kernel for the
density and its own gradient for the forces is consistent and stable; the model's
equations (2)-(4) are unchanged. Laplacians (viscosity, heat) use the
gradient-based form of Brookshaw 1985 / Monaghan 2005, see :func:`lap_factor`.

Each ``@ti.func`` takes ``h`` as a template argument (a compile-time constant).
The numpy twins are for tests and set-up.
"""
import math

import numpy as np
import taichi as ti


def _k(h: float) -> float:
    return 8.0 / (math.pi * h ** 3)


def _l(h: float) -> float:
    return 48.0 / (math.pi * h ** 3)


@ti.func
def cubic(r2, h: ti.template()):
    """W(r) from r^2 (1/m^3)."""
    w = 0.0
    if r2 < h * h:
        q = ti.sqrt(r2) * ti.static(1.0 / h)
        if q <= 0.5:
            w = ti.static(_k(h)) * (6.0 * q * q * (q - 1.0) + 1.0)
        else:
            d = 1.0 - q
            w = ti.static(2.0 * _k(h)) * d * d * d
    return w


@ti.func
def cubic_masked(r2, h: ti.template()):
    """:func:`cubic` without branches (both pieces, then a select; zero for r >= h), for
    loops over candidates of which any may lie beyond h: whether a candidate is inside
    is a coin toss once the particles have left their lattice, and a branch on it
    mispredicts about every other time."""
    q = ti.sqrt(r2) * ti.static(1.0 / h)
    inner = ti.static(_k(h)) * (6.0 * q * q * (q - 1.0) + 1.0)
    d = ti.max(1.0 - q, 0.0)
    outer = ti.static(2.0 * _k(h)) * d * d * d
    return ti.select(q <= 0.5, inner, outer)


@ti.func
def cubic_grad(r_vec, r, h: ti.template()):
    """grad_i W at r_vec = x_i - x_j, |r_vec| = r (1/m^4); zero at r = 0 and r >= h."""
    g = ti.Vector([0.0, 0.0, 0.0])
    if r > 1e-9 * h and r < h:
        q = r * ti.static(1.0 / h)
        dwdq = 0.0
        if q <= 0.5:
            dwdq = ti.static(_l(h)) * q * (3.0 * q - 2.0)
        else:
            d = 1.0 - q
            dwdq = -ti.static(_l(h)) * d * d
        g = (dwdq * ti.static(1.0 / h) / r) * r_vec
    return g


@ti.func
def lap_factor(r_vec, r2, grad, h: ti.template()):
    """2 (r_ij . grad W_ij) / (r^2 + 0.01 h^2) (1/m^5), negative inside the support.

    sum_j V_j (A_i - A_j) lap_factor is the Laplacian of A at i (Brookshaw 1985);
    Cleary & Monaghan 1999 build their conduction on the same factor.
    """
    return 2.0 * r_vec.dot(grad) / (r2 + ti.static(0.01 * h * h))


@ti.func
def _dwdq_masked(r, h: ti.template()):
    """dW/dq at r (1/m^3) with both pieces computed and one selected (no branch);
    zero for r >= h."""
    q = r * ti.static(1.0 / h)
    inner = ti.static(_l(h)) * q * (3.0 * q - 2.0)
    d = ti.max(1.0 - q, 0.0)
    return ti.select(q <= 0.5, inner, -ti.static(_l(h)) * d * d)


@ti.func
def cubic_grad_masked(r_vec, r2, h: ti.template()):
    """:func:`cubic_grad` from r_vec and r^2, without branches (1/m^4): zero at
    r = 0 and r >= h, as there; for loops whose neighbours are a coin toss between the
    kernel's two pieces."""
    r = ti.sqrt(r2)
    scale = ti.select(r > ti.static(1e-9 * h), _dwdq_masked(r, h) * ti.static(1.0 / h) / r, 0.0)
    return scale * r_vec


@ti.func
def lap_factor_of(r2, h: ti.template()):
    """:func:`lap_factor` from r^2 alone, without branches (1/m^5): with grad W =
    (dW/dq / (h r)) r_vec, r_ij . grad W_ij = r dW/dq / h, so the factor is
    2 r (dW/dq) / (h (r^2 + 0.01 h^2)); zero at r = 0 and r >= h. For loops whose
    neighbours are a coin toss between the kernel's two pieces (no branch to
    mispredict, and the loop vectorises)."""
    r = ti.sqrt(r2)
    return (2.0 * ti.static(1.0 / h)) * r * _dwdq_masked(r, h) / (r2 + ti.static(0.01 * h * h))


def cubic_np(r, h: float) -> np.ndarray:
    q = np.asarray(r, dtype=np.float64) / h
    w = np.where(q <= 0.5, 6.0 * q ** 3 - 6.0 * q ** 2 + 1.0, 2.0 * np.clip(1.0 - q, 0.0, None) ** 3)
    return _k(h) * np.where(q < 1.0, w, 0.0)


def cubic_grad_np(r_vec, h: float) -> np.ndarray:
    """(..., 3) gradient for (..., 3) offsets r_vec = x_i - x_j."""
    r_vec = np.asarray(r_vec, dtype=np.float64)
    r = np.linalg.norm(r_vec, axis=-1, keepdims=True)
    q = r / h
    dwdq = np.where(q <= 0.5, _l(h) * q * (3.0 * q - 2.0), -_l(h) * np.clip(1.0 - q, 0.0, None) ** 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        g = dwdq / h / r * r_vec
    return np.where((r > 0) & (q < 1.0), g, 0.0)


def lattice_kernel_sum(spacing: float, h: float) -> float:
    """sum_j W(|x_i - x_j|) over an infinite cubic lattice, j = i included (1/m^3).

    The simulation normalises W by kappa = 1 / (spacing^3 * this sum), so a block of
    particles on the lattice has exactly its rest density.
    """
    n = int(math.ceil(h / spacing))
    g = np.arange(-n, n + 1) * spacing
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    return float(cubic_np(np.sqrt(X * X + Y * Y + Z * Z), h).sum())
