"""SolverConfig: what the solvers' kernels are compiled for.

Kernel factories are keyed on it (``functools.cache``), so two models with equal configs share their compiled
kernels and a term or loop form that is off is neither compiled nor launched. Coefficients that may change between
steps (stiffness, viscosity, alpha, gravity) are not in it: they live in device arrays (``warpsph.control``).
"""

from __future__ import annotations

from dataclasses import dataclass

import warp as wp

from . import terms as _terms
from .sph.smoothing_kernels import kernel_functions as _kernel_functions


@dataclass(frozen=True)
class SolverConfig:
    """Every field is a compile-time switch.

    Attributes:
        dim: 2 or 3
        kernel: smoothing kernel name (``warpsph.sph.smoothing_kernels.KERNEL_NAMES``)
        kernel_scale: the factor on the kernel's values and derivatives, 1 / (dx^dim sum_lattice W) (dimensionless;
            ``lattice_normalisation``): the resting lattice then sums to 1 / dx^dim and a particle's mass is
            rho0 dx^dim. ``kernel_functions()`` gives the scaled ``wp.func``s
        density: ``"continuity"`` (integrated) or ``"summation"``
        state_equation: ``"tait"`` or ``"mueller2003"`` (WCSPH)
        clamp_negative_pressure: p >= 0 after the state equation (WCSPH)
        pressure_force: ``"monaghan1992"`` or ``"mueller2003"`` (WCSPH)
        has_boundary: the scene has wall particles
        boundary_density: ``"mirrored"`` or ``"akinci2012"``: how wall particles enter the density and the wall
            particles' mass in the pressure force (WCSPH; DFSPH always ``"akinci2012"``)
        has_domain_clamp: the safety clamp into the tank is compiled (the scene has a tank)
        periodic_axes: periodic axes (0 = x, 1 = y, 2 = z), ascending; () for none
        periodic_lower, periodic_upper: the periodic box [lower, upper) in m (3 entries; periodic axes only)
        neighbour_list: the neighbour passes loop over a per-step list instead of querying the hash grid
        wall_gather: wall pressures and velocities by the reproducible gather over the walls (else the fluid's
            scatter; ``warpsph.boundary.extrapolation``)
        wall_fixed_point: the scatter adds into int64 fixed-point sums (reproducible on every device; not with
            ``wall_gather``)
        gradient_cache: DFSPH stores each list entry's kernel gradient for its Jacobi iterations
        chebyshev: DFSPH's constant-density solve is Chebyshev-accelerated (``Numerics.chebyshev_spectral_radius``
            > 0; the radius itself is a coefficient, not compiled in)
        terms: the non-pressure terms that are on (``warpsph.terms``), in folding order
        solver: the solver the kernels are for (``"wcsph"`` or ``"dfsph"``)
        moving_walls: some solid moves (``warpsph.motion``): the wall particles carry their own velocity and
            acceleration, which the fluid-wall pairs and the wall extrapolation read (``warpsph.boundary.moving``)
        fast_math: the neighbour passes (``pass_kernel``) compile for CUDA with nvcc's fast math
            (``Numerics.fast_math``; the CPU build ignores it)
    """

    dim: int
    kernel: str
    density: str
    state_equation: str
    clamp_negative_pressure: bool
    pressure_force: str
    has_boundary: bool
    boundary_density: str
    has_domain_clamp: bool
    periodic_axes: tuple[int, ...] = ()
    periodic_lower: tuple[float, float, float] = (0.0, 0.0, 0.0)
    periodic_upper: tuple[float, float, float] = (0.0, 0.0, 0.0)
    neighbour_list: bool = False
    wall_gather: bool = False
    wall_fixed_point: bool = False
    gradient_cache: bool = False
    chebyshev: bool = False
    terms: tuple = ()
    solver: str = "wcsph"
    moving_walls: bool = False
    kernel_scale: float = 1.0
    fast_math: bool = False

    def pass_kernel(self, **options):
        """The ``wp.kernel`` decorator of a neighbour pass built for this config: a module of its own
        (``module="unique"``), compiled for CUDA with nvcc's fast math where ``fast_math`` is on (approximate division
        and square root, denormals flushed; docs/performance.md#fast-math). ``options``: ``wp.kernel``'s others."""
        return wp.kernel(module="unique", module_options={"fast_math": bool(self.fast_math)}, **options)

    def kernel_functions(self):
        """The ``KernelFunctions`` the kernels compiled for this config use: ``kernel``'s in ``dim``, times
        ``kernel_scale``."""
        return _kernel_functions(self.kernel, self.dim, self.kernel_scale)

    @property
    def periodic_lengths(self) -> tuple[float, float, float]:
        """L_a = upper_a - lower_a in m on the periodic axes, 0 elsewhere."""
        return tuple(self.periodic_upper[a] - self.periodic_lower[a] if a in self.periodic_axes else 0.0
                     for a in range(3))

    def term(self, name: str):
        """The term ``name`` if it is on, else None."""
        return _terms.find(self.terms, name)

    # what the terms switch on, for readers of the config
    @property
    def physical_viscosity(self) -> bool:
        return self.term("viscosity") is not None

    @property
    def artificial_viscosity(self) -> bool:
        return self.term("artificial_viscosity") is not None

    @property
    def density_diffusion(self) -> bool:
        return self.term("density_diffusion") is not None

    @property
    def wall_impact_pressure(self) -> bool:
        return self.term("wall_impact") is not None

    @property
    def mirrored_wall_velocity(self) -> bool:
        """Whether the wall particles carry the no-slip velocity of Adami et al. 2012 (walls and a viscosity term
        that reads it)."""
        viscosity = self.term("viscosity")
        return self.has_boundary and viscosity is not None and viscosity.mirrored_walls

    def reads(self, field: str) -> bool:
        """Whether a term that is on reads the ``TermContext`` field ``field``."""
        return _terms.reads(self.terms, field)
