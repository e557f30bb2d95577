"""The interface of a non-pressure term: what it reads, what it adds, and the key it is compiled under.

A term is a frozen dataclass (its fields are its compile-time variant, e.g. how the artificial viscosity acts on
walls) whose ``hooks(kernel)`` returns the pair functions it adds to the solvers' passes:

==================== ============================================ ==========================================
hook                 where it is folded in                        adds
==================== ============================================ ==========================================
fluid_acceleration   every fluid pair of the acceleration pass    m/s^2 to a_i (WCSPH; DFSPH's non-pressure
                     (WCSPH) and of the non-pressure pass (DFSPH)  accelerations)
wall_acceleration    every fluid-wall pair of those passes         m/s^2 to a_i
wall_pressure        every fluid-wall pair's pressure (WCSPH)      Pa to the pair's p_i + p_k
fluid_continuity     every fluid pair of the continuity equation   kg/m^3/s to D rho_i / Dt (WCSPH)
predicted_density    DFSPH's constant-density residual, once per   the density (kg/m^3) the prediction
                     particle                                     rho*_i starts from
==================== ============================================ ==========================================

Every pair hook has one signature, ``hook(acc, tc: TermContext, j: int, x_ij: vec3, r: float, grad_w: vec3,
m_j: float, rho_j: float) -> acc`` (j the neighbour, fluid or wall; x_ij = x_i - x_j in m, r = |x_ij| < h, grad_w
the pass's (corrected) kernel gradient in 1/m^(dim+1), m_j in kg and rho_j in kg/m^3 the neighbour's mass and
density as the pass sees them); ``predicted_density(rho_start, tc, wall_rate) -> float``. A term reads particle i and
the arrays around it only through ``TermContext`` and lists the fields it reads in ``reads``, so a pass fills only
those (and a Model is refused without the wall normals that a term reads).

A term whose hooks need per-particle values that are themselves sums over neighbours (the surface terms: the
colour-field gradient and the curvature) computes them in pre-passes (``Term.prepasses``): kernels of one signature
(``PREPASS_ARGUMENTS``) that the solvers launch, in order, after the density and before the passes that fold the
hooks, and that write ``TermFields``; a hook reads them at ``tc.fields`` with particle i's index ``tc.i`` (a term
lists ``"fields"`` in ``reads`` for both to be filled).

A term that is off is not in ``SolverConfig.terms``: its code is neither compiled nor launched. Adding a term is one
module with its dataclass (``from_setup`` says when it is on) and hooks, plus its entry in ``warpsph.terms.TERMS``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import warp as wp

from ..launches import Split


@wp.struct
class TermFields:
    """Per-particle fields the terms' pre-passes write before the passes that read them (one set per solver scratch;
    empty arrays where no term has a pre-pass). Recomputed every step, so they need no carrying or reordering.

    Attributes:
        normals: wp.array(vec3, (N,)), 1/m: the colour-field gradient of the fluid (surface terms; points into the
            fluid, about 1/(2 dx) at a flat surface, 0 in the bulk)
        curvature_estimates: wp.array(vec2, (N,)): (curvature in 1/m, weight 1 where it was estimated, else 0)
        curvatures: wp.array(float32, (N,)), 1/m: the curvature a surface term applies
    """

    normals: wp.array(dtype=wp.vec3)
    curvature_estimates: wp.array(dtype=wp.vec2)
    curvatures: wp.array(dtype=wp.float32)


#: the arguments of every pre-pass kernel, in order (launched with one thread per fluid particle)
PREPASS_ARGUMENTS = (
    "nb",  # Neighbours of the step
    "positions",  # wp.array(vec3, (N,)), m
    "masses",  # wp.array(float32, (N,)), kg
    "densities",  # wp.array(float32, (N,)), kg/m^3, as the passes that follow read them
    "walls",  # Walls
    "grad_scale",  # float, Model.gradient_scale (dimensionless)
    "rest_density",  # float, kg/m^3
    "fields",  # TermFields, written
)

#: how a pre-pass splits over CPU threads (``warpsph.launches.Split``): by its ``Neighbours``; a pre-pass writes only
#: its particle's fields (no atomics), so its ranges need no reduction
PREPASS_SPLIT = Split(first="nb")


@wp.struct
class TermContext:
    """Particle i and what surrounds it, as every term hook sees it (filled once per particle by the pass).

    Attributes:
        v_i: m/s, particle i's velocity as the pass reads it
        rho_i: kg/m^3, particle i's density
        velocities: wp.array(vec3, (N,)), m/s, the fluid velocities the pass reads (v_j)
        densities: wp.array(float32, (N,)), kg/m^3, the fluid densities (rho_j)
        wall_normals: wp.array(vec3, (Nb,)), unit normals of the wall particles into the fluid
        wall_velocities: wp.array(vec3, (Nb,)), m/s, the walls' no-slip velocities (Adami et al. 2012), else zeros
        h: m, support radius; l: m, smoothing length h/2
        c0: m/s, speed of sound (DFSPH: the reference speed)
        rest_density: kg/m^3
        alpha: Monaghan's artificial viscosity coefficient (dimensionless)
        mu: Pa s, dynamic viscosity rho0 nu
        gravity: m/s^2, gravity without its components along periodic axes (the hydrostatic part)
        c2_i: m^2/s^2, dp/drho of the state equation at rho_i (WCSPH)
        stiffness: the state equation's k (m^2/s^2) or B (Pa) (WCSPH)
        diffusion: m^2/s, delta l c0 of the density diffusion
        i: particle i's index (into ``fields`` and the per-particle arrays)
        fields: the ``TermFields`` of the step (written by the terms' pre-passes)
    """

    v_i: wp.vec3
    rho_i: float
    velocities: wp.array(dtype=wp.vec3)
    densities: wp.array(dtype=wp.float32)
    wall_normals: wp.array(dtype=wp.vec3)
    wall_velocities: wp.array(dtype=wp.vec3)
    h: float
    l: float
    c0: float
    rest_density: float
    alpha: float
    mu: float
    gravity: wp.vec3
    c2_i: float
    stiffness: float
    diffusion: float
    i: int
    fields: TermFields


#: the TermContext fields a pass always fills (the others only when a term lists them in ``reads``)
ALWAYS_FILLED = ("v_i", "rho_i", "velocities", "densities", "h", "l", "c0", "rest_density")


class TermHooks(NamedTuple):
    """A term's hooks (``wp.func``s, or None where the term adds nothing); see the module docstring."""

    fluid_acceleration: object = None
    wall_acceleration: object = None
    wall_pressure: object = None
    fluid_continuity: object = None
    predicted_density: object = None


HOOK_NAMES = TermHooks._fields


@dataclass(frozen=True)
class TermSetup:
    """What decides whether a term is on and in which variant: the resolved numerics and the scene's facts.

    Attributes:
        numerics: the resolved ``warpsph.Numerics``
        kinematic_viscosity: the fluid's nu in m^2/s (``Scene.kinematic_viscosity``)
        has_boundary: whether the scene has wall particles
        laplacian_scale: the lattice correction of the seed kernel's Laplacian (1 without the gradient correction)
        surface_tension: the fluid's surface tension sigma in N/m (``Scene.surface_tension``)
        adhesion: the fluid-wall work of adhesion in N/m (``Scene.adhesion``)
    """

    numerics: Any
    kinematic_viscosity: float
    has_boundary: bool
    laplacian_scale: float = 1.0
    surface_tension: float = 0.0
    adhesion: float = 0.0


@dataclass(frozen=True)
class Term:
    """Base of the non-pressure terms. Subclasses set ``name`` and implement ``from_setup``, ``reads`` and
    ``hooks``."""

    #: the term's name (its key in ``warpsph.terms.TERMS``)
    name: ClassVar[str] = ""
    #: the solvers whose passes have a place for its hooks
    solvers: ClassVar[tuple[str, ...]] = ("wcsph", "dfsph")

    @property
    def reads(self) -> tuple[str, ...]:
        """The TermContext fields its hooks read besides ``ALWAYS_FILLED``."""
        return ()

    @classmethod
    def from_setup(cls, setup: TermSetup):
        """The term in the variant ``setup`` asks for, or None when it is off (then nothing of it is compiled)."""
        raise NotImplementedError

    def hooks(self, kernel) -> TermHooks:
        """The term's hooks for the smoothing kernel functions ``kernel`` (a ``KernelFunctions``)."""
        raise NotImplementedError

    def prepasses(self, cfg) -> tuple:
        """The kernels (arguments ``PREPASS_ARGUMENTS``) that fill the ``TermFields`` its hooks read, for the
        ``SolverConfig`` ``cfg``, in launch order; () for a term that reads none."""
        return ()
