"""What the solvers' last phase shares: the drift x_{n+1} = x_n + dt v (compensated: ``warpsph.sph.compensated``),
wrapped into the box on periodic axes and clamped into the tank (the counted safety clamp,
``warpsph.boundary.clamp``: a particle put back on a wall face loses its velocity into the wall)."""

from __future__ import annotations

import functools

import warp as wp

from ..boundary.clamp import clamp_into_domain, no_velocity_into_wall
from ..neighbours.periodic import PeriodicImages, wrap_into_box
from ..sph.compensated import add_with_carry, carry_where_unmoved


@functools.cache
def make_drift(cfg):
    """``drift(x_n, displacement, carry, v, lower, upper, clamp_count) -> (x, carry, v)`` for ``cfg`` (a
    ``SolverConfig``): x_n + displacement + carry (m) rounded to float32 with what the rounding lost as the new carry,
    wrapped on the periodic axes, then clamped into [lower, upper] (m; compiled only with a tank), where the clamp
    removes v's (m/s) component into the wall and the carry of a moved coordinate; a non-finite x leaves the clamp on
    a face with a NaN velocity, which the divergence guard names."""
    images = PeriodicImages.of(cfg)

    @wp.func(module="unique")
    def drift(x_n: wp.vec3, displacement: wp.vec3, carry_in: wp.vec3, v: wp.vec3, lower: wp.vec3, upper: wp.vec3,
              clamp_count: wp.array(dtype=wp.int32)):
        x, carry = add_with_carry(x_n, displacement, carry_in)
        if wp.static(images.periodic):
            x = wrap_into_box(x, wp.static(images.lower), wp.static(images.upper), wp.static(images.mask))
        v_out = v
        if wp.static(cfg.has_domain_clamp):
            x_inside = clamp_into_domain(x, lower, upper, wp.static(cfg.dim), clamp_count)
            v_out = wp.vec3(no_velocity_into_wall(v[0], x[0], x_inside[0]),
                            no_velocity_into_wall(v[1], x[1], x_inside[1]),
                            no_velocity_into_wall(v[2], x[2], x_inside[2]))
            carry = carry_where_unmoved(carry, x, x_inside)
            if not wp.isfinite(x):  # the clamp puts a NaN on a face: keep the neighbour scans' positions finite,
                v_out = x - x  # and mark the particle non-finite for the divergence guard (NaN where x was)
            x = x_inside
        return x, carry, v_out

    return drift
