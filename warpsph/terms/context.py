"""Filling a pass's ``TermContext``: particle i's values for the terms of one pass, computed once per particle.

A pass asks for the filler of the hooks it folds (``context_filler(cfg, hooks)``): the filler sets the fields every
term may read (``ALWAYS_FILLED``) and, of the others, only those that a term with one of these hooks reads
(``Term.reads``), so a pass computes nothing for a term that is off or has no hook in it. ``with_fields`` adds
particle i's index and the step's ``TermFields`` for the terms that read them (``"fields"``); ``term_fields`` and
``prepass_kernels`` are the arrays and the kernels of the terms' pre-passes.
"""

from __future__ import annotations

import functools

import warp as wp

from ..boundary.walls import Walls
from ..control import CoefficientArrays
from ..neighbours.periodic import PeriodicImages
from ..sph.state_equations import sound_speed_squared_function
from .base import TermContext, TermFields


@wp.struct
class PairContext:
    """What the pairs of a pass that only folds terms read (WCSPH's continuity, DFSPH's non-pressure
    accelerations): the terms' context, the fluid masses, the wall volumes and the lattice gradient correction."""

    terms: TermContext
    masses: wp.array(dtype=wp.float32)  # kg, (N,)
    wall_volumes: wp.array(dtype=wp.float32)  # m^dim, (Nb,)
    grad_scale: float  # Model.gradient_scale, dimensionless


@wp.func
def pair_context(terms: TermContext, masses: wp.array(dtype=wp.float32), walls: Walls, grad_scale: float) -> PairContext:
    """A ``PairContext`` of the terms' context ``terms``, the fluid ``masses`` (kg), ``walls`` and ``grad_scale``."""
    ctx = PairContext()
    ctx.terms = terms
    ctx.masses = masses
    ctx.wall_volumes = walls.volumes
    ctx.grad_scale = grad_scale
    return ctx


def fields_read(cfg, hooks: tuple[str, ...]) -> frozenset:
    """The TermContext fields read by the terms of ``cfg`` that have one of ``hooks``."""
    kf = cfg.kernel_functions()
    fields = set()
    for term in cfg.terms:
        if any(getattr(term.hooks(kf), hook) is not None for hook in hooks):
            fields.update(term.reads)
    return frozenset(fields)


@functools.cache
def context_filler(cfg, hooks: tuple[str, ...]):
    """``fill(v_i, rho_i, velocities, densities, walls, h, c0, rest_density, coefficients, diffusion) -> TermContext``
    for the terms of ``cfg`` with one of ``hooks``. Arguments: v_i m/s, rho_i kg/m^3, velocities (N,) m/s, densities
    (N,) kg/m^3, walls (``Walls``), h m, c0 m/s, rest_density kg/m^3, coefficients (``CoefficientArrays``), diffusion
    m^2/s (delta l c0)."""
    reads = {field: field in fields_read(cfg, hooks) for field in TermContext.vars}
    images = PeriodicImages.of(cfg)
    periodic = bool(cfg.periodic_axes)
    sound_speed_squared = sound_speed_squared_function(cfg.state_equation)

    @wp.func(module="unique")
    def fill(v_i: wp.vec3, rho_i: float, velocities: wp.array(dtype=wp.vec3), densities: wp.array(dtype=wp.float32),
             walls: Walls, h: float, c0: float, rest_density: float, coefficients: CoefficientArrays,
             diffusion: float) -> TermContext:
        tc = TermContext()
        tc.v_i = v_i
        tc.rho_i = rho_i
        tc.velocities = velocities
        tc.densities = densities
        tc.h = h
        tc.l = 0.5 * h
        tc.c0 = c0
        tc.rest_density = rest_density
        if wp.static(reads["wall_normals"]):
            tc.wall_normals = walls.normals
        if wp.static(reads["wall_velocities"]):
            tc.wall_velocities = walls.velocities
        if wp.static(reads["alpha"]):
            tc.alpha = coefficients.alpha[0]
        if wp.static(reads["mu"]):
            tc.mu = rest_density * coefficients.kinematic_viscosity[0]  # dynamic viscosity, Pa s
        if wp.static(reads["gravity"]):
            g = coefficients.gravity[0]
            if wp.static(periodic):  # no hydrostatic gradient along a periodic axis
                g = wp.cw_mul(g, wp.static(images.gravity_mask))
            tc.gravity = g
        if wp.static(reads["stiffness"]):
            tc.stiffness = coefficients.stiffness[0]
        if wp.static(reads["c2_i"]):
            tc.c2_i = sound_speed_squared(rho_i, rest_density, coefficients.stiffness[0])
        if wp.static(reads["diffusion"]):
            tc.diffusion = diffusion
        return tc

    return fill


@functools.cache
def with_fields(cfg, hooks: tuple[str, ...]):
    """``attach(tc, i, fields) -> TermContext``: ``tc`` with particle i's index and the step's ``TermFields`` where a
    term of ``cfg`` with one of ``hooks`` reads them (``"fields"`` in its ``reads``), else ``tc`` unchanged."""
    on = "fields" in fields_read(cfg, hooks)

    @wp.func(module="unique")
    def attach(tc: TermContext, i: int, fields: TermFields) -> TermContext:
        out = tc
        if wp.static(on):
            out.i = i
            out.fields = fields
        return out

    return attach


def prepass_kernels(cfg) -> tuple:
    """The pre-pass kernels of the terms of ``cfg`` (``Term.prepasses``), in the terms' order."""
    return tuple(kernel for term in cfg.terms for kernel in term.prepasses(cfg))


def term_fields(cfg, particle_count: int, device, requires_grad: bool = False) -> TermFields:
    """The ``TermFields`` of ``particle_count`` particles for the terms of ``cfg`` (arrays of length 0 when no term
    has a pre-pass)."""
    n = particle_count if prepass_kernels(cfg) else 0
    fields = TermFields()
    fields.normals = wp.zeros(n, dtype=wp.vec3, device=device, requires_grad=requires_grad)
    fields.curvature_estimates = wp.zeros(n, dtype=wp.vec2, device=device, requires_grad=requires_grad)
    fields.curvatures = wp.zeros(n, dtype=wp.float32, device=device, requires_grad=requires_grad)
    return fields
