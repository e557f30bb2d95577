"""Free-surface pressure (DFSPH): particles below rest density are held at their density by the density solve.

DFSPH's constant-density solve (Bender & Koschier 2017, Alg. 3, Eq. 12) pushes only compressed particles,
max(rho*_i - rho0, 0). At a free surface the summation density is deficient (the top row of a resting 2D lattice at
h = 2 dx sums to 0.87 rho0), so the surface particles never take part: their pressure is zero and nothing resists
their moving into the hollows between the particles beneath. Under gravity the resting lattice's top row is then no
equilibrium: in the 2D tank of ``scenes/hydrostatic.py`` (H = 0.1 m, dx = 5 mm, with ``wall_hydrostatic_pressure``)
the top row slides sideways by up to 2 dx and sinks 0.16 dx into the row below within 3 s, until its summation
density reaches rho0, and the top three rows keep drifting (1-2 dx after 10 s, speeds of 0.015 sqrt(g H)).

With this term a particle's density prediction starts from max(rho_start, rho0) (the ``predicted_density`` hook),
i.e. the solve keeps rho*_i <= max(rho_i, rho0): a particle at or above rest density is held at rho0 as before, one
below it may not be compressed further within the step. A surface particle then carries pressure as soon as its
neighbours approach it, and the resting lattice with the surface row at its deficient density is a state the solve
holds. It is the wall impact rule of ``warpsph.terms.wall_impact`` (max(rho_i, rho0) for a particle approaching a
wall) applied to every particle; Bender & Koschier's solve is unchanged for every particle at or above rho0.

What it costs: a particle below rest density is not pressed back to it, so expanded fluid stays expanded. In the 2D
dam break (``warpsph validate dam_break``, a/10 and a/20) it alone gives residual heights of 5.1 % and 7.53 %
against 6.5 % and 7.55 % without it; with the walls' increment at full weight (no rest weight) 10.5 % and 9.5 %
(docs/physics.md#fluid-at-rest).
This library's addition to DFSPH; on by default (docs/physics.md#fluid-at-rest).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import warp as wp

from .base import Term, TermContext, TermHooks


@dataclass(frozen=True)
class FreeSurfacePressure(Term):
    """Every particle's density prediction starts from max(rho_start, rho0) (DFSPH's constant-density solve)."""

    name = "free_surface_pressure"
    solvers = ("dfsph",)

    @classmethod
    def from_setup(cls, setup):
        """On for DFSPH with ``free_surface_pressure``."""
        n = setup.numerics
        return cls() if n.solver == "dfsph" and n.free_surface_pressure else None

    @property
    def reads(self) -> tuple[str, ...]:
        return ()

    def hooks(self, kernel) -> TermHooks:
        return _hooks()


@functools.cache
def _hooks() -> TermHooks:
    @wp.func(module="unique")
    def free_surface_predicted_density(rho_start: float, tc: TermContext, wall_rate: float) -> float:
        # rho_start (kg/m^3) after the hooks before this one; a particle below rest density is held at its density
        return wp.max(rho_start, tc.rest_density)

    return TermHooks(predicted_density=free_surface_predicted_density)
