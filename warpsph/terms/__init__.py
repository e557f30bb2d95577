"""Non-pressure terms, one module each, behind one interface (``warpsph.terms.base``).

``TERMS`` registers them in the order their hooks are folded into a pass (the order of their floating-point
additions): artificial viscosity, physical viscosity, density diffusion, wall impact, the wall hydrostatic term, then
the surface terms (surface tension by CSF; cohesion, Akinci et al. 2013's graphics-style surface tension; adhesion),
then DFSPH's free-surface pressure.
``fold(terms, hook, kernel)`` composes the hooks of one kind of the terms of a ``SolverConfig`` into one ``wp.func``
(None if no term has it), so a pass calls one function per pair whatever terms are on, and none of an off term's code
is compiled.
"""

from __future__ import annotations

import functools
from typing import Any

import warp as wp

from .adhesion import Adhesion
from .artificial_viscosity import ArtificialViscosity
from .base import ALWAYS_FILLED, HOOK_NAMES, Term, TermContext, TermHooks, TermSetup
from .cohesion import Cohesion
from .density_diffusion import DensityDiffusion
from .free_surface import FreeSurfacePressure
from .surface_tension import SurfaceTension
from .viscosity import Viscosity
from .wall_hydrostatic import WallHydrostatic
from .wall_impact import WallImpact

#: name -> term class, in folding order
TERMS = {cls.name: cls for cls in (ArtificialViscosity, Viscosity, DensityDiffusion, WallImpact, WallHydrostatic,
                                   SurfaceTension, Cohesion, Adhesion, FreeSurfacePressure)}

__all__ = ["TERMS", "Term", "TermContext", "TermHooks", "TermSetup", "ALWAYS_FILLED", "ArtificialViscosity",
           "Viscosity", "DensityDiffusion", "WallImpact", "WallHydrostatic", "SurfaceTension",
           "Cohesion", "Adhesion", "FreeSurfacePressure", "active_terms", "fold", "find", "reads"]


def active_terms(setup: TermSetup, registry: dict | None = None) -> tuple:
    """The terms of ``registry`` (default ``TERMS``) that ``setup`` switches on, in the registry's order, each
    checked to have a place in the chosen solver's passes."""
    active = []
    for cls in (TERMS if registry is None else registry).values():
        term = cls.from_setup(setup)
        if term is None:
            continue
        solver = setup.numerics.solver
        if solver not in term.solvers:
            raise ValueError(f"{term.name}: the term has no place in solver {solver!r}'s passes (it works with "
                             f"{', '.join(term.solvers)})")
        active.append(term)
    return tuple(active)


def find(terms: tuple, name: str):
    """The term called ``name`` in ``terms``, or None."""
    for term in terms:
        if term.name == name:
            return term
    return None


def reads(terms: tuple, field: str) -> bool:
    """Whether any of ``terms`` reads the TermContext field ``field``."""
    return any(field in term.reads for term in terms)


@functools.cache
def _chain(first, second):
    """``second(first(acc, ...), ...)`` for two pair hooks of the same kind."""

    @wp.func(module="unique")
    def both(acc: Any, tc: TermContext, j: int, x_ij: wp.vec3, r: float, grad_w: wp.vec3, m_j: float,
             rho_j: float):
        return second(first(acc, tc, j, x_ij, r, grad_w, m_j, rho_j), tc, j, x_ij, r, grad_w, m_j, rho_j)

    return both


@functools.cache
def _chain_particle(first, second):
    """``second(first(value, tc, x), tc, x)`` for two per-particle hooks (``predicted_density``)."""

    @wp.func(module="unique")
    def both(value: float, tc: TermContext, x: float) -> float:
        return second(first(value, tc, x), tc, x)

    return both


def fold(terms: tuple, hook: str, kernel):
    """The hooks ``hook`` (one of ``HOOK_NAMES``) of ``terms``, composed in their order into one ``wp.func`` of the
    same signature; None if none of them has one. ``kernel``: the ``KernelFunctions`` of the pass."""
    if hook not in HOOK_NAMES:
        raise ValueError(f"hook must be one of {HOOK_NAMES}; got {hook!r}")
    funcs = [getattr(term.hooks(kernel), hook) for term in terms]
    funcs = [f for f in funcs if f is not None]
    if not funcs:
        return None
    chain = _chain_particle if hook == "predicted_density" else _chain
    folded = funcs[0]
    for f in funcs[1:]:
        folded = chain(folded, f)
    return folded
