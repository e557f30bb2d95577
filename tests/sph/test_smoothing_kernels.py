"""Tests for warpsph.sph.smoothing_kernels.

The kernel functions are evaluated in float32 through small Warp kernels launched on
the ``device`` fixture (built with ``wp.static(func)`` exactly as the solver does);
quadratures are done in float64 numpy on the host from those float32 values.
"""

import dataclasses
import functools

import numpy as np
import pytest
import warp as wp

from warpsph.sph import smoothing_kernels as K
from warpsph.sph.smoothing_kernels import KERNEL_NAMES, KernelFunctions, kernel_functions, lattice_kernel_sum

DIMS = (2, 3)
CASES = [(name, dim) for name in KERNEL_NAMES for dim in DIMS]
CASE_IDS = [f"{name}-{dim}d" for name, dim in CASES]
SPIKY = {2: K.spiky_w_2d, 3: K.spiky_w_3d}

H = 0.1  # support radius used by most tests [m]


# --------------------------------------------------------------------------------------
# Warp evaluation kernels (all created at import, so the test module compiles once)
# --------------------------------------------------------------------------------------
def _make_scalar_kernel(func):
    @wp.kernel(enable_backward=False)
    def eval_scalar(r: wp.array(dtype=float), h: float, out: wp.array(dtype=float)):
        i = wp.tid()
        out[i] = wp.static(func)(r[i], h)

    return eval_scalar


def _make_grad_kernel(func):
    @wp.kernel(enable_backward=False)
    def eval_grad(
        x: wp.array(dtype=wp.vec3), r: wp.array(dtype=float), h: float, out: wp.array(dtype=wp.vec3)
    ):
        i = wp.tid()
        out[i] = wp.static(func)(x[i], r[i], h)

    return eval_grad


_SCALAR_KERNELS = {}
_GRAD_KERNELS = {}
for _name, _dim in CASES:
    _kf = kernel_functions(_name, _dim)
    _SCALAR_KERNELS[("w", _name, _dim)] = _make_scalar_kernel(_kf.w)
    _GRAD_KERNELS[(_name, _dim)] = _make_grad_kernel(_kf.grad_w)
    if _kf.lap_w is not None:
        _SCALAR_KERNELS[("lap", _name, _dim)] = _make_scalar_kernel(_kf.lap_w)
for _dim in DIMS:
    _SCALAR_KERNELS[("spiky", "mueller2003", _dim)] = _make_scalar_kernel(SPIKY[_dim])


def eval_scalar(which, name, dim, r, h, device):
    """Evaluate a scalar kernel function at radii r (float64 in, float32 out as float64)."""
    r_wp = wp.array(np.asarray(r, dtype=np.float32).ravel(), dtype=float, device=device)
    out = wp.zeros(r_wp.shape[0], dtype=float, device=device)
    wp.launch(_SCALAR_KERNELS[(which, name, dim)], dim=r_wp.shape[0], inputs=[r_wp, float(h), out], device=device)
    return out.numpy().astype(np.float64)


def eval_grad(name, dim, x, h, device):
    """Evaluate grad_w at points x (N, 3); r = |x| is computed in float64 on the host."""
    x = np.asarray(x, dtype=np.float64).reshape(-1, 3)
    r = np.linalg.norm(x, axis=1)
    x_wp = wp.array(x.astype(np.float32), dtype=wp.vec3, device=device)
    r_wp = wp.array(r.astype(np.float32), dtype=float, device=device)
    out = wp.zeros(x.shape[0], dtype=wp.vec3, device=device)
    wp.launch(_GRAD_KERNELS[(name, dim)], dim=x.shape[0], inputs=[x_wp, r_wp, float(h), out], device=device)
    return out.numpy().astype(np.float64)


def midpoint_lattice(dim, h, cells_per_h):
    """Cell centres of a square/cubic lattice covering [-h, h]^dim, and the cell volume."""
    s = h / cells_per_h
    c = (np.arange(-cells_per_h, cells_per_h) + 0.5) * s
    if dim == 3:
        g = np.stack(np.meshgrid(c, c, c, indexing="ij"), axis=-1).reshape(-1, 3)
    else:
        g2 = np.stack(np.meshgrid(c, c, indexing="ij"), axis=-1).reshape(-1, 2)
        g = np.concatenate([g2, np.zeros((g2.shape[0], 1))], axis=1)
    return g, s**dim


# 2D: spacing h/40, 3D: spacing h/20 (midpoint rule; all kernels are at least C^0 with
# compact support, so the lattice sums converge fast -- measured errors are ~1e-5 or less).
CELLS = {2: 40, 3: 20}


def radial_gauss(dim, h, func_values_at, n=48):
    """int over R^dim of f(|x|) via Gauss-Legendre on [0, h/2] and [h/2, h] (the cubic
    spline's break point), so piecewise polynomials are integrated exactly."""
    xg, wg = np.polynomial.legendre.leggauss(n)
    total = 0.0
    surface = 2.0 * np.pi if dim == 2 else 4.0 * np.pi
    for a, b in ((0.0, 0.5 * h), (0.5 * h, h)):
        r = 0.5 * (b - a) * xg + 0.5 * (b + a)
        f = func_values_at(r)
        total += 0.5 * (b - a) * np.sum(wg * f * surface * r ** (dim - 1))
    return total


# --------------------------------------------------------------------------------------
# Interface
# --------------------------------------------------------------------------------------
def test_interface():
    assert KERNEL_NAMES == ("mueller2003", "cubic", "wendland_c2")
    for name, dim in CASES:
        kf = kernel_functions(name, dim)
        assert isinstance(kf, KernelFunctions)
        assert kf.name == name and kf.dim == dim
        assert isinstance(kf.w, wp.Function) and isinstance(kf.grad_w, wp.Function)
        if name == "mueller2003":
            assert isinstance(kf.lap_w, wp.Function)
        else:
            assert kf.lap_w is None
        with pytest.raises(dataclasses.FrozenInstanceError):
            kf.dim = 5
    assert kernel_functions("mueller2003", 3).w is K.poly6_w_3d
    assert kernel_functions("mueller2003", 2).grad_w is K.spiky_grad_w_2d


@pytest.mark.parametrize(
    "args, param",
    [
        (("poly6", 3), "kernel"),
        ((None, 2), "kernel"),
        (("cubic", 1), "dim"),
        (("cubic", 4), "dim"),
        (("wendland_c2", 3.0), "dim"),
    ],
)
def test_bad_arguments_raise(args, param):
    with pytest.raises(ValueError, match=param) as exc:
        kernel_functions(*args)
    allowed = str(KERNEL_NAMES) if param == "kernel" else "(2, 3)"
    assert allowed in str(exc.value)
    with pytest.raises(ValueError, match=param):
        lattice_kernel_sum(args[0], args[1], 0.1, 0.025)


@pytest.mark.parametrize(
    "h, spacing, param", [(0.0, 0.01, "h"), (-1.0, 0.01, "h"), (0.1, 0.0, "spacing"), (0.1, float("nan"), "spacing")]
)
def test_lattice_sum_bad_lengths_raise(h, spacing, param):
    with pytest.raises(ValueError, match=param):
        lattice_kernel_sum("cubic", 3, h, spacing)


# --------------------------------------------------------------------------------------
# Normalisation
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("h", [H, 2.5])
@pytest.mark.parametrize("name, dim", CASES, ids=CASE_IDS)
def test_integral_is_one(device, name, dim, h):
    pts, vol = midpoint_lattice(dim, h, CELLS[dim])
    r = np.linalg.norm(pts, axis=1)
    which = ["w"] + (["spiky"] if name == "mueller2003" else [])
    for q in which:
        lattice = np.sum(eval_scalar(q, name, dim, r, h, device)) * vol
        assert abs(lattice - 1.0) < 1e-3, (q, lattice)
        radial = radial_gauss(dim, h, lambda rr: eval_scalar(q, name, dim, rr, h, device))
        assert abs(radial - 1.0) < 1e-4, (q, radial)


@pytest.mark.parametrize("name, dim", CASES, ids=CASE_IDS)
def test_gradient_moment_is_minus_identity(device, name, dim):
    # sum_j V x_ij (outer) grad_i W_ij over a fine lattice of neighbours x_j around x_i;
    # x_ij = x_i - x_j runs over the (symmetric) midpoint lattice.
    pts, vol = midpoint_lattice(dim, H, CELLS[dim])
    g = eval_grad(name, dim, pts, H, device)
    m = vol * np.einsum("ni,nj->ij", pts, g)
    expected = np.zeros((3, 3))
    expected[:dim, :dim] = -np.eye(dim)
    assert np.max(np.abs(m - expected)) < 1e-3, m
    if dim == 2:
        assert np.all(g[:, 2] == 0.0)


@pytest.mark.parametrize("name, dim", CASES, ids=CASE_IDS)
def test_gradient_matches_finite_differences(device, name, dim):
    rng = np.random.default_rng(1234)
    n = 96
    d = rng.normal(size=(n, 3))
    if dim == 2:
        d[:, 2] = 0.0
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    radii = np.concatenate([rng.uniform(0.03, 0.98, n - 4), [0.25, 0.5, 0.5001, 0.75]]) * H
    x = d * radii[:, None]
    g = eval_grad(name, dim, x, H, device)

    value = "spiky" if name == "mueller2003" else "w"  # mueller2003 gradient is the Spiky one
    eps = 1e-3 * H
    fd = np.zeros_like(g)
    for k in range(dim):
        e = np.zeros(3)
        e[k] = eps
        wp_ = eval_scalar(value, name, dim, np.linalg.norm(x + e, axis=1), H, device)
        wm_ = eval_scalar(value, name, dim, np.linalg.norm(x - e, axis=1), H, device)
        fd[:, k] = (wp_ - wm_) / (2.0 * eps)
    scale = np.max(np.linalg.norm(g, axis=1))
    assert scale > 0.0
    assert np.max(np.abs(g - fd)) < 1e-3 * scale, np.max(np.abs(g - fd)) / scale
    # the gradient points inward (toward decreasing W): x . grad W <= 0
    assert np.all(np.einsum("ni,ni->n", x, g) <= 0.0)


@pytest.mark.parametrize("dim", DIMS)
def test_viscosity_laplacian_moment(device, dim):
    # int r^2 lap W dV = int W lap(r^2) dV = 2 dim for a unit-mass kernel
    def f(rr):
        return rr**2 * eval_scalar("lap", "mueller2003", dim, rr, H, device)

    radial = radial_gauss(dim, H, f)
    assert abs(radial - 2.0 * dim) < 1e-3, radial
    # independent check on the fine midpoint lattice (kink at r = h limits it to ~5e-4)
    pts, vol = midpoint_lattice(dim, H, CELLS[dim])
    r = np.linalg.norm(pts, axis=1)
    lattice = vol * np.sum(f(r))
    assert abs(lattice - 2.0 * dim) < 1e-3, lattice
    # positive inside the support
    assert np.all(eval_scalar("lap", "mueller2003", dim, np.linspace(0.0, 0.999, 50) * H, H, device) > 0.0)


# --------------------------------------------------------------------------------------
# Support and self pair
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("name, dim", CASES, ids=CASE_IDS)
def test_compact_support_and_self_pair(device, name, dim):
    outside = np.array([1.0, 1.0 + 1e-6, 1.5, 2.0, 10.0]) * H
    which = ["w"] + (["spiky", "lap"] if name == "mueller2003" else [])
    for q in which:
        assert np.all(eval_scalar(q, name, dim, outside, H, device) == 0.0), q
        inside = eval_scalar(q, name, dim, np.linspace(0.0, 0.999, 200) * H, H, device)
        assert np.all(np.isfinite(inside)) and np.all(inside > 0.0), q

    # gradient: zero at/beyond h (r passed exactly) and for the self pair
    x_out = np.zeros((outside.size, 3))
    x_out[:, 0] = outside
    x_self = np.array([[0.0, 0.0, 0.0], [1e-10 * H, 0.0, 0.0], [0.0, 3e-11 * H, 0.0]])
    x = np.concatenate([x_out, x_self])
    r = np.linalg.norm(x, axis=1).astype(np.float32)
    out = wp.zeros(x.shape[0], dtype=wp.vec3, device=device)
    wp.launch(
        _GRAD_KERNELS[(name, dim)],
        dim=x.shape[0],
        inputs=[
            wp.array(x.astype(np.float32), dtype=wp.vec3, device=device),
            wp.array(r, dtype=float, device=device),
            H,
            out,
        ],
        device=device,
    )
    assert np.all(out.numpy() == 0.0)


# --------------------------------------------------------------------------------------
# Lattice kernel sum (host helper, always on "cpu")
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("name, dim", CASES, ids=CASE_IDS)
def test_lattice_kernel_sum(name, dim):
    for ratio in (4.0, 4.5, 6.0, 10.0):
        s = H / ratio
        total = lattice_kernel_sum(name, dim, H, s)
        assert isinstance(total, float)
        assert abs(total * s**dim - 1.0) < 0.02, (ratio, total * s**dim)
    # spacing larger than h: only the self term remains
    w0 = eval_scalar("w", name, dim, [0.0], H, "cpu")[0]
    assert lattice_kernel_sum(name, dim, H, 1.5 * H) == pytest.approx(w0, rel=1e-6)
    # matches a direct host-side sum over the lattice points (self term included)
    s = H / 3.0
    c = np.arange(-3, 4) * s
    grids = np.meshgrid(*([c] * dim), indexing="ij")
    r = np.sqrt(sum(gg.ravel() ** 2 for gg in grids))
    direct = np.sum(eval_scalar("w", name, dim, r, H, "cpu"))
    assert lattice_kernel_sum(name, dim, H, s) == pytest.approx(direct, rel=1e-5)


# --------------------------------------------------------------------------------------
# Lattice normalisation: the scaled functions
# --------------------------------------------------------------------------------------
@functools.cache
def _unique_eval_kernel(func, gradient: bool):
    """An evaluation kernel of ``func`` in a module of its own (this test module is not recompiled for it)."""
    if gradient:
        @wp.kernel(enable_backward=False, module="unique")
        def eval_grad_unique(x: wp.array(dtype=wp.vec3), r: wp.array(dtype=float), h: float,
                             out: wp.array(dtype=wp.vec3)):
            i = wp.tid()
            out[i] = wp.static(func)(x[i], r[i], h)

        return eval_grad_unique

    @wp.kernel(enable_backward=False, module="unique")
    def eval_scalar_unique(r: wp.array(dtype=float), h: float, out: wp.array(dtype=float)):
        i = wp.tid()
        out[i] = wp.static(func)(r[i], h)

    return eval_scalar_unique


@pytest.mark.parametrize("name, dim", CASES, ids=CASE_IDS)
def test_lattice_normalised_functions_sum_to_one_over_the_lattice(device, name, dim):
    """kernel_functions(name, dim, s) with s = lattice_normalisation: W, grad W and lap W are the continuum kernel's
    times s (one float32 rounding), and the lattice of spacing dx sums s W to exactly 1 / dx^dim."""
    dx = H / 2.0
    s = K.lattice_normalisation(name, dim, H, dx)
    assert 0.9 < s < 1.1 and s != 1.0
    assert s == pytest.approx(1.0 / (dx ** dim * lattice_kernel_sum(name, dim, H, dx)), rel=1e-12)
    scaled = kernel_functions(name, dim, s)
    assert scaled is kernel_functions(name, dim, s)  # made once per scale
    base = kernel_functions(name, dim)
    n = int(np.floor(H / dx))
    grids = np.meshgrid(*([np.arange(-n, n + 1) * dx] * dim), indexing="ij")
    x = np.zeros((grids[0].size, 3))
    for a in range(dim):
        x[:, a] = grids[a].ravel()
    r = np.linalg.norm(x, axis=1)
    fields = [("w", scaled.w, base.w), ("grad", scaled.grad_w, base.grad_w)]
    if base.lap_w is not None:
        fields.append(("lap", scaled.lap_w, base.lap_w))
    for what, f_scaled, f_base in fields:
        values = []
        for func in (f_scaled, f_base):
            kernel = _unique_eval_kernel(func, what == "grad")
            if what == "grad":
                out = wp.zeros(len(x), dtype=wp.vec3, device=device)
                wp.launch(kernel, dim=len(x), device=device,
                          inputs=[wp.array(x.astype(np.float32), dtype=wp.vec3, device=device),
                                  wp.array(r.astype(np.float32), dtype=float, device=device), float(H), out])
            else:
                out = wp.zeros(len(r), dtype=float, device=device)
                wp.launch(kernel, dim=len(r), device=device,
                          inputs=[wp.array(r.astype(np.float32), dtype=float, device=device), float(H), out])
            values.append(out.numpy().astype(np.float64))
        np.testing.assert_allclose(values[0], s * values[1], rtol=2e-7, atol=1e-30, err_msg=what)
        if what == "w":
            assert np.sum(values[0]) * dx ** dim == pytest.approx(1.0, rel=1e-6)


@pytest.mark.parametrize("scale", [0.0, -1.0, float("nan"), float("inf"), True, "1"])
def test_bad_scale_is_refused(scale):
    with pytest.raises(ValueError, match="scale"):
        kernel_functions("wendland_c2", 2, scale)


@pytest.mark.parametrize("ratio", [2.0, 3.0])
def test_jacobi_bound_is_the_largest_eigenvalue_of_the_assembled_pressure_operator(ratio):
    # the DFSPH pressure operator assembled as a matrix on a periodic 12 x 12 lattice (dx = 1, m = 1): a stiffness
    # k corrects dv_i = -sum_j (k_i + k_j) grad W_ij and so the predicted density by sum_j (dv_i - dv_j) . grad W_ij
    n, h = 12, ratio
    offsets, _, grad, _ = K._lattice_samples("wendland_c2", 2, h, 1.0)
    near = np.sum(grad * grad, axis=1) > 0.0
    offsets, grad = np.rint(offsets[near]).astype(int), grad[near]
    cells = np.array([(a, b) for a in range(n) for b in range(n)])
    index = {tuple(c): k for k, c in enumerate(cells)}
    neighbour = np.array([[index[tuple((c - r) % n)] for r in offsets] for c in cells])  # x_j = x_i - r
    dv = np.zeros((n * n, n * n, 2))  # dv_i per unit k_l: (i, l, axis)
    for i in range(n * n):
        for j, g in zip(neighbour[i], grad):
            dv[i, i] -= g
            dv[i, j] -= g
    operator = np.zeros((n * n, n * n))  # minus the density change of i per unit k_l
    for i in range(n * n):
        for j, g in zip(neighbour[i], grad):
            operator[i] -= (dv[i] - dv[j]) @ g
    largest = np.linalg.eigvalsh(0.5 * (operator + operator.T)).max() / np.sum(grad * grad)
    # the lattice's wavenumbers 2 pi m / 12 are among 13 samples of [-pi, pi]
    assert K.lattice_jacobi_bound("wendland_c2", 2, h, 1.0, samples=13) == pytest.approx(largest, rel=1e-5)
    # the plain Jacobi update (relaxation 1) overshoots a mode at both supports, more at 3 dx
    assert largest > 2.0
