"""Wall hydrostatic pressure (DFSPH): the part of a wall particle's pressure that the pressure solve cannot see.

DFSPH's pressure solves give a wall particle k next to fluid particle i the fluid particle's own pressure
(``wall_pressure="mirrored"``: p_k = p_i, Akinci et al. 2012's boundary with pressure mirroring, Bender & Koschier
2017). A constant p_k over i's wall neighbours pushes i only along the wall's normal, so beside a vertical wall
nothing carries the weight of the fluid column that the missing fluid neighbours would carry, and the fluid along
the wall sinks while the interior rises (a slow convection cell in a resting tank). Extrapolating the wall pressure
with its hydrostatic increment, as Adami, Hu & Adams 2012 (Eq. 27) do for WCSPH and Band et al. 2018 ("MLS pressure
extrapolation for the boundary handling in divergence-free SPH", VRIPHYS) for DFSPH,

    p_k = p_i + rho0 g . (x_k - x_i),

adds to the mirrored pair force -Psi_k (p_i / rho_i^2 + p_k / rho_i^2) grad W_ik the part that does not depend on
the solve's unknowns,

    a_i += Psi_k rho0 (g . x_ik) / rho_i^2 grad W_ik        (x_ik = x_i - x_k),

which this term adds to the non-pressure accelerations (the prediction the solves start from). g is gravity without
its components along periodic axes.

The increment is the pressure gradient of fluid at rest beside the wall: Adami et al.'s extrapolation takes
grad p = rho0 (g - a_w) from the wall's acceleration a_w, across the wall; along the wall the fluid's own pressure
gradient is rho0 (g - Dv/Dt), which departs from rho0 g where the fluid flows along it. With DFSPH's frictional walls
(``wall_artificial_viscosity=True``) the full increment then holds up the water that drains down a wall: the 2D dam
break's residual height at a/20 misses Martin & Moyce by 10.5 % against 7.55 % without it (docs/physics.md#dfsph).
So the increment acts on the fluid at rest only, weighted by

    w_i = max(1 - |v_i - v_k|^2 / u_rest^2, 0),    u_rest = REST_SPEED_FACTOR sqrt(|g| h),

(v_k the wall particle's own velocity where solids move): w = 1 at rest, 0.8 at the resting tank's largest solver
noise (0.0055 m/s at h = 1 cm), 0 for the draining water (0.05-0.5 m/s).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import warp as wp

from .base import Term, TermContext, TermHooks

#: u_rest / sqrt(|g| h), the fluid speed at which the increment has faded out: above the resting tank's solver
#: noise (up to 0.0055 m/s at h = 1 cm, w = 0.8) and below the speed of water draining down a wall (0.05-0.5 m/s in
#: the 2D dam break); docs/physics.md#fluid-at-rest
REST_SPEED_FACTOR = 0.04


@dataclass(frozen=True)
class WallHydrostatic(Term):
    """The hydrostatic increment of the walls' mirrored pressure on fluid at rest (DFSPH with
    ``wall_pressure="mirrored"``)."""

    name = "wall_hydrostatic"
    solvers = ("dfsph",)

    @classmethod
    def from_setup(cls, setup):
        """On for DFSPH with mirrored wall pressure, walls and ``wall_hydrostatic_pressure``."""
        n = setup.numerics
        if n.solver != "dfsph" or not setup.has_boundary:
            return None
        return cls() if n.wall_pressure == "mirrored" and n.wall_hydrostatic_pressure else None

    @property
    def reads(self) -> tuple[str, ...]:
        return ("gravity",)

    def hooks(self, kernel) -> TermHooks:
        return _hooks()


@functools.cache
def _hooks() -> TermHooks:
    @wp.func(module="unique")
    def wall_hydrostatic_acceleration(a: wp.vec3, tc: TermContext, k: int, x_ik: wp.vec3, r: float,
                                      grad_w: wp.vec3, m_k: float, rho_k: float) -> wp.vec3:
        # m_k = Psi_k (kg); the increment rho0 g . (x_k - x_i) (Pa) over rho_i^2 as the mirrored term divides, times
        # the rest weight w_i (tc.v_i is the velocity relative to a moving wall particle)
        rest_speed2 = wp.static(REST_SPEED_FACTOR * REST_SPEED_FACTOR) * wp.length(tc.gravity) * tc.h
        weight = float(0.0)
        if rest_speed2 > 0.0:
            weight = wp.max(1.0 - wp.dot(tc.v_i, tc.v_i) / rest_speed2, 0.0)
        g = weight * tc.gravity
        return a + (m_k * tc.rest_density * wp.dot(g, x_ik) / (tc.rho_i * tc.rho_i)) * grad_w

    return TermHooks(wall_acceleration=wall_hydrostatic_acceleration)
