"""Model: what does not change during a step (after newton's Model)."""

from __future__ import annotations

import numpy as np
import warp as wp

from .boundary.moving import MovingWalls, SolidInfo
from .control import Coefficients
from .neighbours.cell_order import cell_order
from .options import Numerics
from .solver_config import SolverConfig


class Model:
    """Static description of a simulation.

    Attributes:
        dim: 2 or 3
        spacing: particle spacing dx in m
        support_radius: kernel support radius h in m (smoothing length h/2)
        rest_density: rho0 in kg/m^3
        speed_of_sound: c0 in m/s
        particle_volume: V0 = dx^dim in m^dim: the volume of one lattice particle (the kernel is normalised on the
            lattice, ``config.kernel_scale``, so that sum_lattice W = 1 / V0)
        gradient_scale: 1 / lattice_gradient_moment (dimensionless; 1 with ``gradient_correction=False``): every
            kernel gradient is multiplied by it, so the resting lattice reproduces a linear field's gradient exactly
        numerics: the validated ``Numerics``
        config: the ``SolverConfig`` kernels are compiled for
        coefficients: ``Coefficients`` (device arrays)
        boundary_positions: wp.array(vec3, (Nb,)), m: wall and obstacle particles (Akinci et al. 2012), in the order
            of their grid cells (sorted once at construction)
        boundary_volumes: wp.array(float32, (Nb,)), m^dim
        boundary_normals: wp.array(vec3, (Nb,)), dimensionless unit normals of the wall particles pointing into the
            fluid (tank walls inward, obstacles outward; edges and corners the normalised sum of their faces'), in
            the order of boundary_positions; read by ``Numerics.wall_artificial_viscosity="normal"`` and WCSPH's
            ``wall_impact_pressure`` (required then: a Model built without them raises ValueError; otherwise zeros)
        boundary_grid: wp.HashGrid over boundary_positions (built once; rebuilt every step where a solid moves; empty
            where the config has walls and Nb = 0), or None where the config has none
        solids: tuple of ``warpsph.boundary.moving.SolidInfo``: the rigid bodies the wall particles belong to (the
            tank, then the obstacles in the scene's order; one solid "walls" for a Model made without them)
        boundary_solids: wp.array(int32, (Nb,)): each wall particle's solid (its index in ``solids``)
        moving: the ``MovingWalls`` of the solids with a motion (``warpsph.motion``), or None where nothing moves;
            then boundary_positions and boundary_normals are the solids' current ones, rewritten at every step
        domain_lower, domain_upper: wp.vec3, m: the tank's interior (fluid is clamped into it, counted), or None
        grid_dims: (nx, ny, nz) cells of the neighbour grid (nz = 1 in 2D)
        device: the Warp device
        flow: the ``warpsph.flow.FlowSetup`` of the scene's emitters, sinks and open sides (layer lattices, removal
            regions, the particle capacity), or None without any (docs/inflow_outflow.md)
    """

    def __init__(self, *, dim, spacing, support_radius, rest_density, speed_of_sound, particle_volume, gradient_scale,
                 numerics: Numerics,
                 config: SolverConfig, coefficients: Coefficients, boundary_positions: np.ndarray,
                 boundary_volumes: np.ndarray, domain, grid_dims, device, boundary_normals: np.ndarray | None = None,
                 solids=None, boundary_solids: np.ndarray | None = None, flow=None):
        self.dim = dim
        self.flow = flow
        self.spacing = float(spacing)
        self.support_radius = float(support_radius)
        self.rest_density = float(rest_density)
        self.speed_of_sound = float(speed_of_sound)
        self.particle_volume = float(particle_volume)
        self.gradient_scale = float(gradient_scale)
        self.numerics = numerics
        self.config = config
        self.coefficients = coefficients
        self.device = device
        self.grid_dims = tuple(int(g) for g in grid_dims)
        nb = len(boundary_positions)
        self.boundary_count = nb
        if boundary_normals is None:
            readers = [term.name for term in config.terms if "wall_normals" in term.reads]
            if nb and readers:  # zero normals would switch those terms off without a word
                raise ValueError(f"boundary_normals: {' and '.join(readers)} read the wall particles' unit normals; "
                                 f"pass boundary_normals ((Nb, 3), pointing into the fluid) to Model, or build "
                                 f"the model with Scene.build, which computes them")
            boundary_normals = np.zeros((nb, 3))
        boundary_normals = np.asarray(boundary_normals, np.float64).reshape(nb, 3)
        if solids is None:
            centre = np.asarray(boundary_positions, np.float64).reshape(nb, 3).mean(0) if nb else np.zeros(3)
            solids = (SolidInfo("walls", "walls", -1, None, tuple(float(c) for c in centre)),)
        self.solids = tuple(solids)
        boundary_solids = (np.zeros(nb, np.int32) if boundary_solids is None else
                           np.asarray(boundary_solids, np.int32).reshape(nb))
        moving = any(s.motion is not None for s in self.solids)
        if moving != bool(config.moving_walls):
            raise ValueError(f"config.moving_walls must say whether a solid moves; got moving_walls="
                             f"{config.moving_walls} for solids {[s.name for s in self.solids if s.motion]} with a "
                             f"motion")
        if nb:  # put the walls in their grid cells' order once (at rest), so a cell's wall particles are adjacent
            order = cell_order(boundary_positions, self.support_radius, self.grid_dims)
            boundary_positions = np.asarray(boundary_positions).reshape(nb, 3)[order]
            boundary_volumes = np.asarray(boundary_volumes)[order]
            boundary_normals = boundary_normals[order]
            boundary_solids = boundary_solids[order]
        self.boundary_solids = wp.array(boundary_solids, dtype=wp.int32, device=device)
        self.boundary_positions = wp.array(np.asarray(boundary_positions, np.float32).reshape(nb, 3), dtype=wp.vec3,
                                           device=device)
        self.boundary_volumes = wp.array(np.asarray(boundary_volumes, np.float32), dtype=wp.float32, device=device)
        self.boundary_normals = wp.array(boundary_normals.astype(np.float32), dtype=wp.vec3, device=device)
        self.boundary_grid = None
        if nb or config.has_boundary:  # empty where the config has walls but none are here (a distributed rank's slab)
            self.boundary_grid = wp.HashGrid(*self.grid_dims, device=device)
            self.boundary_grid.build(self.boundary_positions, self.support_radius)
        if (domain is not None) != bool(config.has_domain_clamp):
            raise ValueError(f"domain and config.has_domain_clamp must agree (a clamp needs the box to clamp into); got "
                             f"domain={domain!r}, has_domain_clamp={config.has_domain_clamp}")
        if domain is None:
            self.domain_lower = self.domain_upper = None
        else:
            self.domain_lower, self.domain_upper = wp.vec3(*domain[0]), wp.vec3(*domain[1])
        self.moving = None
        if moving:
            self.moving = MovingWalls(self, self.solids, boundary_solids, boundary_positions, boundary_normals)

    @property
    def kernel_functions(self):
        """The ``KernelFunctions`` (W, grad W, lap W ``wp.func``s) this model's solver uses: ``kernel_functions(
        config.kernel, dim, config.kernel_scale)``."""
        return self.config.kernel_functions()

    @property
    def wall_sum_reference(self) -> tuple:
        """(dim, h in m, rho0 in kg/m^3, c0 in m/s): what the fixed-point wall sums are scaled by
        (``warpsph.boundary.extrapolation.fixed_point_scales``)."""
        return (self.dim, self.support_radius, self.rest_density, self.speed_of_sound)

    @property
    def smoothing_length(self) -> float:
        """l = h/2 in m: the length used by the CFL criteria and the viscosity regularisation."""
        return 0.5 * self.support_radius
