"""SPH smoothing kernels as Warp functions, in 2D and 3D.

Conventions
-----------
* ``h`` is the kernel **support radius**: every kernel here is exactly zero for
  ``r >= h``.  The corresponding *smoothing length* (the ``h`` of Monaghan 1992 and
  of most SPH textbooks, whose kernels extend to ``2 h``) is ``h / 2``.
* SI units throughout: ``r`` and ``h`` in m, kernel values in 1/m^dim, gradients in
  1/m^(dim+1), Laplacians in 1/m^(dim+2).
* Points are ``wp.vec3`` in both 2D and 3D; in 2D the z component is zero.  The
  dimension only enters through the normalisation constant, which is chosen so that
  the kernel integrates to one over the plane (2D) or over space (3D).
* Gradients are taken with respect to ``x_i`` of ``W(|x_i - x_j|)``, i.e. they are
  evaluated at ``x = x_i - x_j`` with ``r = |x|``; they return the zero vector for
  ``r >= h`` and for the self pair ``r < 1e-9 h``.

Kernels (``q = r / h`` in [0, 1])
---------------------------------
``"mueller2003"`` -- Müller, Charypar & Gross (2003):

* value, Poly6:  ``W = K (h^2 - r^2)^3``
  3D: ``4 pi K int_0^h (h^2-r^2)^3 r^2 dr = 4 pi K (16/315) h^9 = 1``  -> ``K = 315/(64 pi h^9)``
  2D: ``2 pi K int_0^h (h^2-r^2)^3 r dr = 2 pi K h^8 / 8 = 1``          -> ``K = 4/(pi h^8)``
* gradient, Spiky: ``W_s = K_s (h - r)^3``, ``grad W_s = -3 K_s (h - r)^2 x / r``
  3D: ``4 pi K_s int_0^h (h-r)^3 r^2 dr = 4 pi K_s h^6 / 60 = 1``  -> ``K_s = 15/(pi h^6)``
  2D: ``2 pi K_s int_0^h (h-r)^3 r dr = 2 pi K_s h^5 / 20 = 1``   -> ``K_s = 10/(pi h^5)``
* Laplacian, viscosity kernel: ``lap W_v = K_v (h - r)``.  Normalised by the moment
  condition ``int r^2 lap W dV = int W lap(r^2) dV = 2 dim`` (valid for any unit-mass
  kernel that vanishes smoothly enough at ``r = h``):
  3D: ``4 pi K_v int_0^h (h-r) r^4 dr = 4 pi K_v h^6 / 30 = 6``  -> ``K_v = 45/(pi h^6)``
  2D: ``2 pi K_v int_0^h (h-r) r^3 dr = 2 pi K_v h^5 / 20 = 4``  -> ``K_v = 40/(pi h^5)``

``"cubic"`` -- Monaghan (1992) M4 cubic B-spline, rescaled to support ``h``:
``W = k (6 q^3 - 6 q^2 + 1)`` for ``q <= 1/2``, ``W = 2 k (1 - q)^3`` for ``1/2 < q <= 1``.
The radial moments ``int_0^1 f(q) q^(d-1) dq`` are 1/32 (d = 3) and 7/80 (d = 2), so
3D: ``k = 1 / (4 pi h^3 / 32) = 8/(pi h^3)``, 2D: ``k = 1 / (2 pi h^2 * 7/80) = 40/(7 pi h^2)``.
``dW/dr = (k/h) (18 q^2 - 12 q)`` for ``q <= 1/2`` and ``-(6 k/h) (1 - q)^2`` beyond.

``"wendland_c2"`` -- Wendland (1995) C2 function, normalisations as in Dehnen & Aly (2012):
``W = k (1 - q)^4 (1 + 4 q)``; ``int_0^1 f q^2 dq = 2/21``, ``int_0^1 f q dq = 1/14``, so
3D: ``k = 21/(2 pi h^3)``, 2D: ``k = 7/(pi h^2)``.
``dW/dr = -20 (k/h) q (1 - q)^3``, hence ``grad W = -20 k (1 - q)^3 x / h^2``.

All constants above were also checked numerically (tests/sph/test_smoothing_kernels.py); none of the
constants in the original specification needed correcting.

References
----------
* M. Müller, D. Charypar, M. Gross, "Particle-based fluid simulation for interactive
  applications", Proc. ACM SIGGRAPH/Eurographics Symposium on Computer Animation (2003).
* J. J. Monaghan, "Smoothed particle hydrodynamics", Annual Review of Astronomy and
  Astrophysics 30, 543-574 (1992).
* H. Wendland, "Piecewise polynomial, positive definite and compactly supported radial
  functions of minimal degree", Advances in Computational Mathematics 4, 389-396 (1995).
* W. Dehnen, H. Aly, "Improving convergence in smoothed particle hydrodynamics
  simulations without pairing instability", MNRAS 425, 1068-1082 (2012).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import warp as wp

__all__ = [
    "KERNEL_NAMES",
    "KernelFunctions",
    "kernel_functions",
    "lattice_kernel_sum",
    "lattice_normalisation",
    "poly6_w_2d",
    "poly6_w_3d",
    "spiky_w_2d",
    "spiky_w_3d",
    "spiky_grad_w_2d",
    "spiky_grad_w_3d",
    "viscosity_lap_w_2d",
    "viscosity_lap_w_3d",
    "cubic_w_2d",
    "cubic_w_3d",
    "cubic_grad_w_2d",
    "cubic_grad_w_3d",
    "wendland_c2_w_2d",
    "wendland_c2_w_3d",
    "wendland_c2_grad_w_2d",
    "wendland_c2_grad_w_3d",
]

KERNEL_NAMES = ("mueller2003", "cubic", "wendland_c2")
DIMS = (2, 3)

# Dimensionless normalisation prefactors (multiply by h^-n as noted).
_POLY6_3D = wp.constant(315.0 / (64.0 * math.pi))  # / h^9
_POLY6_2D = wp.constant(4.0 / math.pi)  # / h^8
_SPIKY_3D = wp.constant(15.0 / math.pi)  # / h^6
_SPIKY_2D = wp.constant(10.0 / math.pi)  # / h^5
_VISC_3D = wp.constant(45.0 / math.pi)  # / h^6
_VISC_2D = wp.constant(40.0 / math.pi)  # / h^5
_CUBIC_3D = wp.constant(8.0 / math.pi)  # / h^3
_CUBIC_2D = wp.constant(40.0 / (7.0 * math.pi))  # / h^2
_WENDLAND_3D = wp.constant(21.0 / (2.0 * math.pi))  # / h^3
_WENDLAND_2D = wp.constant(7.0 / math.pi)  # / h^2

# Self-pair threshold for gradients, relative to h.
_SELF_EPS = wp.constant(1.0e-9)


# --------------------------------------------------------------------------------------
# Müller et al. 2003: Poly6 value
# --------------------------------------------------------------------------------------
@wp.func
def poly6_w_3d(r: float, h: float) -> float:
    """Poly6 kernel value, 3D: 315/(64 pi h^9) (h^2 - r^2)^3."""
    if r >= h:
        return float(0.0)
    h2 = h * h
    d = h2 - r * r
    return _POLY6_3D / (h2 * h2 * h2 * h2 * h) * d * d * d


@wp.func
def poly6_w_2d(r: float, h: float) -> float:
    """Poly6 kernel value, 2D: 4/(pi h^8) (h^2 - r^2)^3."""
    if r >= h:
        return float(0.0)
    h2 = h * h
    d = h2 - r * r
    return _POLY6_2D / (h2 * h2 * h2 * h2) * d * d * d


# --------------------------------------------------------------------------------------
# Müller et al. 2003: Spiky value and gradient
# --------------------------------------------------------------------------------------
@wp.func
def spiky_w_3d(r: float, h: float) -> float:
    """Spiky kernel value, 3D: 15/(pi h^6) (h - r)^3."""
    if r >= h:
        return float(0.0)
    h2 = h * h
    d = h - r
    return _SPIKY_3D / (h2 * h2 * h2) * d * d * d


@wp.func
def spiky_w_2d(r: float, h: float) -> float:
    """Spiky kernel value, 2D: 10/(pi h^5) (h - r)^3."""
    if r >= h:
        return float(0.0)
    h2 = h * h
    d = h - r
    return _SPIKY_2D / (h2 * h2 * h) * d * d * d


@wp.func
def spiky_grad_w_3d(x: wp.vec3, r: float, h: float) -> wp.vec3:
    """Spiky kernel gradient, 3D: -3 * 15/(pi h^6) (h - r)^2 x / r."""
    if r >= h or r < _SELF_EPS * h:
        return wp.vec3(0.0, 0.0, 0.0)
    h2 = h * h
    d = h - r
    return x * (float(-3.0) * _SPIKY_3D / (h2 * h2 * h2) * d * d / r)


@wp.func
def spiky_grad_w_2d(x: wp.vec3, r: float, h: float) -> wp.vec3:
    """Spiky kernel gradient, 2D: -3 * 10/(pi h^5) (h - r)^2 x / r."""
    if r >= h or r < _SELF_EPS * h:
        return wp.vec3(0.0, 0.0, 0.0)
    h2 = h * h
    d = h - r
    return x * (float(-3.0) * _SPIKY_2D / (h2 * h2 * h) * d * d / r)


# --------------------------------------------------------------------------------------
# Müller et al. 2003: viscosity kernel Laplacian
# --------------------------------------------------------------------------------------
@wp.func
def viscosity_lap_w_3d(r: float, h: float) -> float:
    """Viscosity kernel Laplacian, 3D: 45/(pi h^6) (h - r)."""
    if r >= h:
        return float(0.0)
    h2 = h * h
    return _VISC_3D / (h2 * h2 * h2) * (h - r)


@wp.func
def viscosity_lap_w_2d(r: float, h: float) -> float:
    """Viscosity kernel Laplacian, 2D: 40/(pi h^5) (h - r)."""
    if r >= h:
        return float(0.0)
    h2 = h * h
    return _VISC_2D / (h2 * h2 * h) * (h - r)


# --------------------------------------------------------------------------------------
# Cubic spline (Monaghan 1992, M4), support h
# --------------------------------------------------------------------------------------
@wp.func
def _cubic_shape(q: float) -> float:
    # 6q^3 - 6q^2 + 1 on [0, 1/2], 2 (1-q)^3 on (1/2, 1], 0 beyond.
    if q >= float(1.0):
        return float(0.0)
    if q <= float(0.5):
        return float(6.0) * q * q * (q - float(1.0)) + float(1.0)
    s = float(1.0) - q
    return float(2.0) * s * s * s


@wp.func
def _cubic_dshape(q: float) -> float:
    # d/dq of _cubic_shape
    if q >= float(1.0):
        return float(0.0)
    if q <= float(0.5):
        return q * (float(18.0) * q - float(12.0))
    s = float(1.0) - q
    return float(-6.0) * s * s


@wp.func
def cubic_w_3d(r: float, h: float) -> float:
    """Cubic spline value, 3D, k = 8/(pi h^3)."""
    if r >= h:
        return float(0.0)
    return _CUBIC_3D / (h * h * h) * _cubic_shape(r / h)


@wp.func
def cubic_w_2d(r: float, h: float) -> float:
    """Cubic spline value, 2D, k = 40/(7 pi h^2)."""
    if r >= h:
        return float(0.0)
    return _CUBIC_2D / (h * h) * _cubic_shape(r / h)


@wp.func
def cubic_grad_w_3d(x: wp.vec3, r: float, h: float) -> wp.vec3:
    """Cubic spline gradient, 3D: (k/h) f'(q) x / r."""
    if r >= h or r < _SELF_EPS * h:
        return wp.vec3(0.0, 0.0, 0.0)
    h2 = h * h
    return x * (_CUBIC_3D / (h2 * h2) * _cubic_dshape(r / h) / r)


@wp.func
def cubic_grad_w_2d(x: wp.vec3, r: float, h: float) -> wp.vec3:
    """Cubic spline gradient, 2D: (k/h) f'(q) x / r."""
    if r >= h or r < _SELF_EPS * h:
        return wp.vec3(0.0, 0.0, 0.0)
    return x * (_CUBIC_2D / (h * h * h) * _cubic_dshape(r / h) / r)


# --------------------------------------------------------------------------------------
# Wendland C2 (Wendland 1995; normalisation Dehnen & Aly 2012), support h
# --------------------------------------------------------------------------------------
@wp.func
def wendland_c2_w_3d(r: float, h: float) -> float:
    """Wendland C2 value, 3D: 21/(2 pi h^3) (1-q)^4 (1+4q)."""
    if r >= h:
        return float(0.0)
    q = r / h
    s = float(1.0) - q
    s2 = s * s
    return _WENDLAND_3D / (h * h * h) * s2 * s2 * (float(1.0) + float(4.0) * q)


@wp.func
def wendland_c2_w_2d(r: float, h: float) -> float:
    """Wendland C2 value, 2D: 7/(pi h^2) (1-q)^4 (1+4q)."""
    if r >= h:
        return float(0.0)
    q = r / h
    s = float(1.0) - q
    s2 = s * s
    return _WENDLAND_2D / (h * h) * s2 * s2 * (float(1.0) + float(4.0) * q)


@wp.func
def wendland_c2_grad_w_3d(x: wp.vec3, r: float, h: float) -> wp.vec3:
    """Wendland C2 gradient, 3D: -20 k (1-q)^3 x / h^2."""
    if r >= h or r < _SELF_EPS * h:
        return wp.vec3(0.0, 0.0, 0.0)
    s = float(1.0) - r / h
    h2 = h * h
    return x * (float(-20.0) * _WENDLAND_3D / (h2 * h2 * h) * s * s * s)


@wp.func
def wendland_c2_grad_w_2d(x: wp.vec3, r: float, h: float) -> wp.vec3:
    """Wendland C2 gradient, 2D: -20 k (1-q)^3 x / h^2."""
    if r >= h or r < _SELF_EPS * h:
        return wp.vec3(0.0, 0.0, 0.0)
    s = float(1.0) - r / h
    h2 = h * h
    return x * (float(-20.0) * _WENDLAND_2D / (h2 * h2) * s * s * s)


# --------------------------------------------------------------------------------------
# Public selection interface
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class KernelFunctions:
    """The Warp functions of one kernel family in one dimension.

    Attributes:
        name: kernel name, one of :data:`KERNEL_NAMES`.
        dim: spatial dimension, 2 or 3.
        w: ``w(r: float, h: float) -> float``, kernel value in 1/m^dim; 0 for ``r >= h``.
        grad_w: ``grad_w(x: wp.vec3, r: float, h: float) -> wp.vec3``, gradient with
            respect to ``x_i`` of ``W(|x_i - x_j|)`` with ``x = x_i - x_j``, ``r = |x|``,
            in 1/m^(dim+1); zero vector for ``r >= h`` and for ``r < 1e-9 h``.
            For ``"mueller2003"`` this is the Spiky gradient.
        lap_w: ``lap_w(r: float, h: float) -> float``, Laplacian kernel in 1/m^(dim+2)
            (``"mueller2003"``: viscosity kernel); ``None`` for the other kernels.
    """

    name: str
    dim: int
    w: "wp.func"
    grad_w: "wp.func"
    lap_w: "wp.func | None"


_TABLE = {
    ("mueller2003", 2): KernelFunctions("mueller2003", 2, poly6_w_2d, spiky_grad_w_2d, viscosity_lap_w_2d),
    ("mueller2003", 3): KernelFunctions("mueller2003", 3, poly6_w_3d, spiky_grad_w_3d, viscosity_lap_w_3d),
    ("cubic", 2): KernelFunctions("cubic", 2, cubic_w_2d, cubic_grad_w_2d, None),
    ("cubic", 3): KernelFunctions("cubic", 3, cubic_w_3d, cubic_grad_w_3d, None),
    ("wendland_c2", 2): KernelFunctions("wendland_c2", 2, wendland_c2_w_2d, wendland_c2_grad_w_2d, None),
    ("wendland_c2", 3): KernelFunctions("wendland_c2", 3, wendland_c2_w_3d, wendland_c2_grad_w_3d, None),
}


def _check_name_dim(name, dim) -> tuple[str, int]:
    if not isinstance(name, str) or name not in KERNEL_NAMES:
        raise ValueError(f"kernel must be one of {KERNEL_NAMES}, got {name!r}")
    if isinstance(dim, (bool, np.bool_)) or not isinstance(dim, (int, np.integer)) or int(dim) not in DIMS:
        raise ValueError(f"dim must be one of {DIMS}, got {dim!r}")
    return name, int(dim)


def kernel_functions(name: str, dim: int, scale: float = 1.0) -> KernelFunctions:
    """Return the :class:`KernelFunctions` of kernel ``name`` in dimension ``dim``, their values, gradients and
    Laplacians multiplied by ``scale`` (dimensionless, > 0).

    ``scale = 1`` gives the kernels normalised over the continuum (the functions above). A model's solver uses
    ``scale = lattice_normalisation(...)`` (``SolverConfig.kernel_scale``), with which the resting lattice of spacing
    dx sums to 1 / dx^dim: each particle then stands for the volume dx^dim it fills and carries m = rho0 dx^dim.

    Raises:
        ValueError: if ``name`` is not in :data:`KERNEL_NAMES` (message names ``kernel``),
            ``dim`` is not 2 or 3 (message names ``dim``) or ``scale`` is not positive and finite.
    """
    name, dim = _check_name_dim(name, dim)
    if isinstance(scale, (bool, np.bool_)) or not isinstance(scale, (int, float, np.integer, np.floating)) or not (
            math.isfinite(float(scale)) and float(scale) > 0.0):
        raise ValueError(f"scale must be a positive finite number (the kernel's normalisation factor), got {scale!r}")
    if float(scale) == 1.0:
        return _TABLE[(name, dim)]
    return _scaled_functions(name, dim, float(scale))


@functools.cache
def _scaled_functions(name: str, dim: int, scale: float) -> KernelFunctions:
    """The table's functions times ``scale`` (captured as a compile-time constant of the ``wp.func``s)."""
    base = _TABLE[(name, dim)]
    base_w, base_grad_w, base_lap_w = base.w, base.grad_w, base.lap_w

    @wp.func(module="unique")
    def w(r: float, h: float) -> float:
        return base_w(r, h) * scale

    @wp.func(module="unique")
    def grad_w(x: wp.vec3, r: float, h: float) -> wp.vec3:
        return base_grad_w(x, r, h) * scale

    lap_w = None
    if base_lap_w is not None:
        @wp.func(module="unique")
        def lap_w(r: float, h: float) -> float:
            return base_lap_w(r, h) * scale

    return KernelFunctions(name, dim, w, grad_w, lap_w)


# --------------------------------------------------------------------------------------
# Host helper: kernel sum over an infinite lattice
# --------------------------------------------------------------------------------------
@functools.cache
def _make_lattice_eval_kernel(name: str, dim: int):
    """Warp kernel: W, grad W and (seed kernels; else 0) the kernel's own Laplacian at each given lattice offset, with
    the solver's own ``wp.func``s."""
    kf = kernel_functions(name, dim)
    has_laplacian = kf.lap_w is not None

    @wp.kernel(enable_backward=False, module="unique")
    def lattice_eval(offsets: wp.array(dtype=wp.vec3), h: float, w_out: wp.array(dtype=float),
                     grad_out: wp.array(dtype=wp.vec3), lap_out: wp.array(dtype=float)):
        t = wp.tid()
        x = offsets[t]
        r = wp.length(x)
        w_out[t] = wp.static(kf.w)(r, h)
        grad_out[t] = wp.static(kf.grad_w)(x, r, h)
        if wp.static(has_laplacian):
            lap_out[t] = wp.static(kf.lap_w)(r, h)

    return lattice_eval


def _lattice_samples(name: str, dim: int, h: float, spacing: float):
    """Offsets x (M, dim) in m of the lattice points within [-h, h]^dim (self included) and, at each, W (M,),
    grad W (M, dim) and the kernel's own Laplacian (M,) (zeros for a kernel without one), evaluated in float32 on
    device "cpu" and returned as float64 arrays."""
    name, dim = _check_name_dim(name, dim)
    h = float(h)
    spacing = float(spacing)
    if not (math.isfinite(h) and h > 0.0):
        raise ValueError(f"h must be a positive finite support radius, got {h!r}")
    if not (math.isfinite(spacing) and spacing > 0.0):
        raise ValueError(f"spacing must be a positive finite lattice spacing, got {spacing!r}")
    n = int(math.floor(h / spacing))
    grids = np.meshgrid(*[np.arange(-n, n + 1) * spacing] * dim, indexing="ij")
    offsets = np.zeros((grids[0].size, 3), dtype=np.float32)
    for a in range(dim):
        offsets[:, a] = grids[a].ravel()
    # the CPU where Warp has its CPU compiler (a GPU-only Warp install has none), else the first GPU
    device = "cpu" if wp.is_cpu_available() else "cuda:0"
    w = wp.zeros(len(offsets), dtype=float, device=device)
    grad = wp.zeros(len(offsets), dtype=wp.vec3, device=device)
    lap = wp.zeros(len(offsets), dtype=float, device=device)
    wp.launch(_make_lattice_eval_kernel(name, dim), dim=len(offsets), device=device,
              inputs=[wp.array(offsets, dtype=wp.vec3, device=device), h, w, grad, lap])
    return (offsets[:, :dim].astype(np.float64), w.numpy().astype(np.float64),
            grad.numpy()[:, :dim].astype(np.float64), lap.numpy().astype(np.float64))


def lattice_kernel_sum(name: str, dim: int, h: float, spacing: float) -> float:
    """Sum of ``W(|x_j|, h)`` over the infinite cubic (3D) / square (2D) lattice of
    spacing ``spacing`` (self term ``x_j = 0`` included), in 1/m^dim.

    The sum is evaluated on device ``"cpu"`` with the same ``wp.func`` used by the solver
    (float32 values, float64 accumulation); only offsets within ``h`` contribute.
    Typical use: particle mass ``m = rho0 / lattice_kernel_sum(...)``.
    """
    _, w, _, _ = _lattice_samples(name, dim, h, spacing)
    return float(np.sum(w))


def lattice_normalisation(name: str, dim: int, h: float, spacing: float) -> float:
    """``1 / (spacing^dim sum_lattice W)``, dimensionless: the factor that makes the kernel's sum over the resting
    lattice exactly ``1 / spacing^dim``, so a lattice particle's volume is the ``spacing^dim`` it fills (0.964 in 2D
    and 0.967 in 3D for Wendland C2 at h = 2 dx; it tends to 1 as h / spacing grows). The model's
    ``SolverConfig.kernel_scale``."""
    name, dim = _check_name_dim(name, dim)
    return 1.0 / (float(spacing) ** dim * lattice_kernel_sum(name, dim, h, spacing))


def lattice_gradient_moment(name: str, dim: int, h: float, spacing: float) -> float:
    """``-(1/dim) trace sum_j V0 x_j (outer) grad W(x_j)`` over the infinite lattice of ``spacing`` (x_j = x_i - x_j
    offsets), with the particle volume V0 = 1 / ``lattice_kernel_sum`` (the same product V0 grad W as the solver's
    dx^dim times its lattice-normalised kernel); dimensionless. The continuous
    value is 1; at small h/spacing the lattice sum differs from it (0.94 for Wendland C2, 1.01 for the cubic spline at
    h = 2 dx in 2D), and a gradient scaled by its inverse reproduces a linear field's gradient exactly on the resting
    lattice, as the particle mass does for density."""
    offsets, w, grad, _ = _lattice_samples(name, dim, h, spacing)
    moment = np.einsum("ia,ia->", offsets, grad) / np.sum(w)  # V0 = 1 / sum_lattice W
    return float(-moment / dim)


def lattice_laplacian_moment(name: str, dim: int, h: float, spacing: float) -> float | None:
    """``sum_j V0 |x_j|^2 lap W(x_j) / (2 dim)`` over the infinite lattice of ``spacing``, with V0 = 1 /
    ``lattice_kernel_sum``; dimensionless, None for a kernel without its own Laplacian (only the seed's viscosity
    kernel has one). The continuous value is 1 (int r^2 lap W dV = 2 dim for a normalised W). At small h/spacing the
    lattice sum differs from 1 (0.85 for "mueller2003" at h = 2 dx in 2D, 0.98 in 3D; 1.18 in 2D at h = 1.5 dx),
    which scales the seed's viscosity force as much; its inverse is ``SolverConfig.laplacian_scale``."""
    if kernel_functions(*_check_name_dim(name, dim)).lap_w is None:
        return None
    offsets, w, _, lap = _lattice_samples(name, dim, h, spacing)
    return float(np.sum(np.sum(offsets**2, axis=1) * lap) / np.sum(w) / (2 * dim))


def lattice_jacobi_bound(name: str, dim: int, h: float, spacing: float, samples: int = 48) -> float:
    """The largest eigenvalue of DFSPH's Jacobi-scaled pressure operator on the infinite resting lattice, dimensionless.

    A stiffness field k_j = exp(i q . x_j) corrects the velocities by dv_i = -m k_i G(q), G(q) = sum_r grad W(r)
    exp(-i q . r) (r = x_i - x_j over the lattice; G is imaginary since grad W is odd), which changes the predicted
    density by -dt m^2 |S(q)|^2 k_i, S(q) = sum_r grad W(r) sin(q . r). DFSPH's Jacobi update divides by its factor's
    diagonal, dt m^2 sum_r |grad W(r)|^2 in the interior (Bender & Koschier 2017, Eq. 8, with sum_r grad W = 0), so
    each update multiplies the mode's residual by 1 - lambda(q), lambda(q) = |S(q)|^2 / sum_r |grad W(r)|^2. The plain
    update converges where lambda < 2 for every q; returns max_q lambda(q) over ``samples`` wavenumbers per axis in
    [-pi/dx, pi/dx] (a mode of q and of -q is the same). Wendland C2: 2.12 in 2D and 2.6 in 3D at h = 2 dx, 3.3 and 6.2
    at 3 dx (docs/physics.md#known-limits-of-dfsphs-pressure)."""
    offsets, _, grad, _ = _lattice_samples(name, dim, h, spacing)
    diagonal = float(np.sum(grad * grad))
    if not diagonal > 0.0:
        raise ValueError(f"no lattice neighbour within h = {h!r} of spacing {spacing!r}")
    q = np.linspace(-math.pi, math.pi, int(samples)) / float(spacing)
    waves = np.array(np.meshgrid(*[q] * dim, indexing="ij")).reshape(dim, -1).T  # (samples^dim, dim), 1/m
    s = np.sin(waves @ offsets.T) @ grad  # (samples^dim, dim), S(q) in the kernel gradient's units
    return float(np.max(np.sum(s * s, axis=1)) / diagonal)
