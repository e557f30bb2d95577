"""SPH sums over neighbours as ``wp.func``s for users' own kernels (the solver's smoothing kernels and hash-grid query).

A user kernel can call these with a ``wp.HashGrid`` built on the same positions with cell size >= h, e.g. the
solver's own (``solver.grid.id`` after ``solver.compute_density(state)``, built on ``state.positions``; after
``solver.step(state_in, state_out, ...)`` it is still built on ``state_in.positions``, i.e. x_n).

    fns = warpsph.neighbour_functions(model.config.kernel, model.dim, model.config.kernel_scale)

    @wp.kernel
    def probe(grid: wp.uint64, x: wp.array(dtype=wp.vec3), m: wp.array(dtype=float), rho: wp.array(dtype=float),
              p: wp.array(dtype=float), points: wp.array(dtype=wp.vec3), h: float, out: wp.array(dtype=float)):
        t = wp.tid()
        out[t] = fns.interpolate(grid, x, m, rho, p, points[t], h)   # pressure at a probe point, Pa

(``fns.interpolate`` is a module-level ``wp.func`` object; a kernel refers to it like any other Warp function, or
as ``wp.static(fns.interpolate)`` when it is a local variable of a factory.)

The functions query one point: in a scene with periodic axes they see no neighbour across a periodic face. Sum them
over the images instead, ``for s in range(shifts.shape[0]): total += fns.density(grid, x, m, p + shifts[s], h)``
with ``shifts = periodic_image_shifts(model.config, device)`` (3^k shifts for k periodic axes, the zero shift
first; with the periodic length >= 2 h each neighbour is counted once), as the solvers do.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import warp as wp

from ..solver_config import SolverConfig
from ..sph.smoothing_kernels import kernel_functions
from .engine import LoopForm, points_around
from .periodic import image_shifts


@dataclass(frozen=True)
class NeighbourFunctions:
    """``wp.func``s of one kernel family and dimension (h: support radius, m; points vec3, z = 0 in 2D).

    Attributes:
        interpolate: ``interpolate(grid: uint64, positions: array(vec3), masses: array(float32),
            densities: array(float32), values: array(float32), x: vec3, h: float) -> float``: the SPH interpolant
            sum_j (m_j / rho_j) A_j W(|x - x_j|, h) of the per-particle field ``values`` at the point ``x``
            (Monaghan 1992, Eq. 2.3); units of ``values``. Includes j at x itself.
        density: ``density(grid, positions, masses, x, h) -> float``: the summation density sum_j m_j W(|x - x_j|, h)
            in kg/m^3 at ``x`` (Monaghan 1992, Eq. 2.7; fluid only, no wall contribution).
        kernel: the ``KernelFunctions`` (w, grad_w, lap_w) used
    """

    interpolate: "wp.func"
    density: "wp.func"
    kernel: object


@wp.struct
class _SumContext:
    masses: wp.array(dtype=wp.float32)  # kg, (N,)
    densities: wp.array(dtype=wp.float32)  # kg/m^3, (N,)
    values: wp.array(dtype=wp.float32)  # the field interpolated, (N,)
    h: float  # m


@functools.cache
def neighbour_functions(kernel: str, dim: int, scale: float = 1.0) -> NeighbourFunctions:
    """The ``NeighbourFunctions`` for kernel ``kernel`` (one of ``KERNEL_NAMES``) in ``dim`` (2 or 3) dimensions,
    times ``scale`` (``kernel_functions``; a model's ``config.kernel_scale``, with which its masses sum to rho0).

    Raises:
        ValueError: unknown ``kernel`` or ``dim``, or a ``scale`` that is not positive (message names the parameter).
    """
    kf = kernel_functions(kernel, dim, scale)
    form = LoopForm(listed=False, walls=False)  # one grid, no periodic images: see the module docstring

    @wp.func(module="unique")
    def interpolate_pair(total: float, ctx: _SumContext, j: int, x_j: wp.vec3, r: float, slot: int) -> float:
        return total + ctx.masses[j] / ctx.densities[j] * ctx.values[j] * wp.static(kf.w)(r, ctx.h)

    @wp.func(module="unique")
    def density_pair(total: float, ctx: _SumContext, j: int, x_j: wp.vec3, r: float, slot: int) -> float:
        return total + ctx.masses[j] * wp.static(kf.w)(r, ctx.h)

    interpolate_sum = points_around(form, interpolate_pair)
    density_sum = points_around(form, density_pair)

    @wp.func(module="unique")
    def interpolate(grid: wp.uint64, positions: wp.array(dtype=wp.vec3), masses: wp.array(dtype=wp.float32),
                    densities: wp.array(dtype=wp.float32), values: wp.array(dtype=wp.float32), x: wp.vec3,
                    h: float) -> float:
        ctx = _SumContext()
        ctx.masses = masses
        ctx.densities = densities
        ctx.values = values
        ctx.h = h
        return interpolate_sum(grid, positions, x, h, float(0.0), ctx)

    @wp.func(module="unique")
    def density(grid: wp.uint64, positions: wp.array(dtype=wp.vec3), masses: wp.array(dtype=wp.float32), x: wp.vec3,
                h: float) -> float:
        ctx = _SumContext()
        ctx.masses = masses
        ctx.densities = masses
        ctx.values = masses
        ctx.h = h
        return density_sum(grid, positions, x, h, float(0.0), ctx)

    return NeighbourFunctions(interpolate=interpolate, density=density, kernel=kf)


def periodic_image_shifts(config: SolverConfig, device=None) -> wp.array:
    """The shifts s (m) at whose images x + s a neighbour sum must also query to see across the periodic faces of
    ``config`` (``model.config``): wp.array(dtype=vec3, shape (3^k,)) for k periodic axes, s = 0 first, each
    component 0 or +-L on a periodic axis of length L; just (0, 0, 0) without periodic axes."""
    if not isinstance(config, SolverConfig):
        raise ValueError(f"config must be a warpsph.SolverConfig (model.config); got {type(config).__name__}")
    return wp.array(image_shifts(config), dtype=wp.vec3, device=device)
