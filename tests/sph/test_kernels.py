"""Kernel moments (after SPlisHSPlasH's KernelTests) and Taichi vs numpy agreement."""
import math

import numpy as np
import pytest
import taichi as ti

from icemelt.sph.kernels import (cubic, cubic_grad, cubic_grad_masked, cubic_grad_np, cubic_np,
                                 lap_factor, lap_factor_of, lattice_kernel_sum)


def _lattice(spacing, h):
    n = int(math.ceil(h / spacing))
    g = np.arange(-n, n + 1) * spacing
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)


def test_cubic_integrates_to_one():
    h = 1.0
    s = h / 40
    r = np.linalg.norm(_lattice(s, h), axis=1)
    assert abs(cubic_np(r, h).sum() * s ** 3 - 1.0) < 1e-4


@pytest.mark.parametrize("ratio", [2.0, 2.5, 3.0])
def test_lattice_sum_within_one_percent(ratio):
    s = 0.01
    assert abs(lattice_kernel_sum(s, ratio * s) * s ** 3 - 1.0) < 0.01


def test_gradient_moments_on_lattice():
    s, h = 0.01, 0.02
    r = _lattice(s, h)
    g = cubic_grad_np(r, h)  # gradient at i of W(x_i - x_j) with r = x_i - x_j
    # zeroth moment vanishes, first moment -sum V r (x) gradW = identity (within 3%)
    assert np.abs(g.sum(axis=0)).max() * s ** 3 < 1e-9
    m1 = -(r[:, :, None] * g[:, None, :]).sum(axis=0) * s ** 3
    assert np.allclose(m1, np.eye(3), atol=0.03)


def test_laplacian_of_quadratic():
    # sum_j V (A_i - A_j) lap_factor = lap A for A = |x|^2 (lap = 6), within 5%
    s, h = 0.01, 0.02
    r = _lattice(s, h)  # r = x_i - x_j with x_i = 0  ->  x_j = -r
    a_j = (r ** 2).sum(axis=1)
    g = cubic_grad_np(r, h)
    r2 = (r ** 2).sum(axis=1)
    f = 2.0 * (r * g).sum(axis=1) / (r2 + 0.01 * h * h)
    lap = (s ** 3 * (0.0 - a_j) * f).sum()
    assert abs(lap / 6.0 - 1.0) < 0.05


def test_taichi_matches_numpy():
    h = 0.05
    rng = np.random.default_rng(1)
    r_vec = rng.uniform(-h, h, size=(512, 3)).astype(np.float32)
    r_in = ti.Vector.field(3, ti.f32, 512)
    w_out = ti.field(ti.f32, 512)
    g_out = ti.Vector.field(3, ti.f32, 512)
    r_in.from_numpy(r_vec)

    @ti.kernel
    def eval_k():
        for i in range(512):
            rv = r_in[i]
            r2 = rv.dot(rv)
            w_out[i] = cubic(r2, h)
            g_out[i] = cubic_grad(rv, ti.sqrt(r2), h)

    eval_k()
    r = np.linalg.norm(r_vec.astype(np.float64), axis=1)
    w_ref = cubic_np(r, h)
    g_ref = cubic_grad_np(r_vec.astype(np.float64), h)
    assert np.allclose(w_out.to_numpy(), w_ref, rtol=1e-4, atol=1e-4 * w_ref.max())
    assert np.allclose(g_out.to_numpy(), g_ref, rtol=1e-3, atol=1e-4 * np.abs(g_ref).max())
    assert (w_ref[r >= h] == 0).all()


def test_branch_free_forms_match_the_branching_ones():
    """The branch-free gradient and Laplacian factor of the force and heat walks equal
    cubic_grad and lap_factor (and the float64 twin) on both pieces of the kernel, at
    r = 0 (zero, no NaN) and beyond h (zero). A wrong piece (q <= 0.5 swapped), a
    missing 1/h or a lost guard at r = 0 each fail."""
    h = 0.026
    rng = np.random.default_rng(7)
    r_vec = rng.uniform(-1.2 * h, 1.2 * h, size=(1024, 3)).astype(np.float32)
    r_vec[0] = 0.0
    r_vec[1] = (0.5 * h, 0.0, 0.0)
    m = len(r_vec)
    r_in = ti.Vector.field(3, ti.f32, m)
    out = ti.Vector.field(3, ti.f32, (2, m))
    lap = ti.field(ti.f32, (2, m))
    r_in.from_numpy(r_vec)

    @ti.kernel
    def eval_k():
        for i in range(m):
            rv = r_in[i]
            r2 = rv.dot(rv)
            g = cubic_grad(rv, ti.sqrt(r2), h)
            out[0, i] = g
            out[1, i] = cubic_grad_masked(rv, r2, h)
            lap[0, i] = lap_factor(rv, r2, g, h)
            lap[1, i] = lap_factor_of(r2, h)

    eval_k()
    g, lf = out.to_numpy(), lap.to_numpy()
    r = np.linalg.norm(r_vec.astype(np.float64), axis=1)
    g_ref = cubic_grad_np(r_vec.astype(np.float64), h)
    lap_ref = 2.0 * (r_vec * g_ref).sum(1) / (r * r + 0.01 * h * h)
    scale = np.abs(g_ref).max()
    assert np.isfinite(g).all() and np.isfinite(lf).all()
    assert np.allclose(g[1], g[0], rtol=1e-5, atol=1e-6 * scale)
    assert np.allclose(g[1], g_ref, rtol=1e-4, atol=1e-5 * scale)
    assert np.allclose(lf[1], lf[0], rtol=1e-5, atol=1e-6 * np.abs(lap_ref).max())
    assert np.allclose(lf[1], lap_ref, rtol=1e-4, atol=1e-5 * np.abs(lap_ref).max())
    outside = r >= h
    assert outside.sum() > 100 and (g[1][outside] == 0).all() and (lf[1][outside] == 0).all()
    assert (g[1][0] == 0).all() and lf[1][0] == 0
    inner = (r > 0) & (r <= 0.5 * h)
    assert inner.sum() > 20 and (lf[1][inner] < 0).all()
