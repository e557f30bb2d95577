"""The kernels of the WCSPH step (``warpsph.solvers.wcsph.solver``), one factory per pass, keyed on the
``SolverConfig``.

Each neighbour pass writes its pair contributions as ``wp.func``s and lets the loop engine
(``warpsph.neighbours.engine``) emit the loops: fluid neighbours first, then wall particles, in one order for the
neighbour list and the grid queries. The non-pressure terms (``warpsph.terms``) are folded into the pair functions of
the acceleration and continuity passes; a term that is off adds nothing to the compiled code.
"""

from __future__ import annotations

import functools

import warp as wp

from ... import terms as _terms
from ...boundary.clamp import no_velocity_out_of_face
from ...boundary.moving import MovingWallPairContext
from ...boundary.walls import Walls
from ...control import CoefficientArrays
from ...launches import Split
from ...neighbours.engine import LoopForm, Neighbours, fluid_neighbours, thread_particle, wall_neighbours
from ...solver_config import SolverConfig
from ...sph.compensated import add_scalar_with_carry
from ...sph.state_equations import pressure_function
from ...sph.time_step import (
    CflInputs,
    advance_clock_time,
    clipped_step,
    criterion_magnitude,
    make_cfl_step,
    record_step,
)
from ...terms.base import TermContext, TermFields
from ...terms.context import PairContext, context_filler, pair_context, with_fields
from ..integration import make_drift

#: how the neighbour passes split over CPU threads (``warpsph.launches.Split``, by the argument names of the
#: kernels below): the ``Neighbours`` first, the acceleration pass's two atomic maxima, the drift's clamp counter
DENSITY_SPLIT = Split(first="nb")
ACCELERATION_SPLIT = Split(first="nb", maxima=("max_speed", "max_acceleration"))
CONTINUITY_SPLIT = Split(first="nb", sums=("clamp_count",))


@wp.struct
class DensityContext:
    """What the summation-density pairs read."""

    masses: wp.array(dtype=wp.float32)  # kg, (N,)
    wall_volumes: wp.array(dtype=wp.float32)  # m^dim, (Nb,)
    h: float  # m


@wp.struct
class AccelerationContext:
    """What the acceleration pass's pairs read besides the terms' context."""

    terms: TermContext
    masses: wp.array(dtype=wp.float32)  # kg, (N,)
    pressures: wp.array(dtype=wp.float32)  # Pa, (N,)
    walls: Walls
    p_i: float  # Pa
    p_over_rho2_i: float  # p_i / rho_i^2, Pa m^6/kg^2
    p_push_i: float  # max(p_i, 0), Pa: walls push, never pull
    rho_wall: float  # kg/m^3, the wall particles' density in the pressure force
    grad_scale: float  # the lattice gradient correction (Model.gradient_scale)


@functools.cache
def make_state_pressure(cfg: SolverConfig):
    """The wp.func ``state_pressure(rho, rho0, stiffness) -> p`` (kg/m^3, kg/m^3, k or B -> Pa): the config's state
    equation (Müller et al. 2003 Eq. 12, or Tait: Becker & Teschner 2007 Eq. 6), clamped at 0 with
    ``clamp_negative_pressure``; every pass that evaluates it calls this one."""
    eos = pressure_function(cfg.state_equation)

    @wp.func(module="unique")
    def state_pressure(rho: float, rest_density: float, stiffness: float) -> float:
        p = eos(rho, rest_density, stiffness)
        if wp.static(cfg.clamp_negative_pressure):
            p = wp.max(p, 0.0)
        return p

    return state_pressure


@functools.cache
def make_density_kernel(cfg: SolverConfig):
    """Summation density rho_i = sum_j m_j W_ij (Müller et al. 2003, Eq. 3) with the walls (``"mirrored"``: the
    fluid particle's own density, rho_i = rho_f / (1 - sum_b V_b W_ib); ``"akinci2012"``: rho0 V_b, Akinci et al.
    2012 Eq. 6), and p_i from the state equation (Müller et al. 2003 Eq. 12, or Tait: Becker & Teschner 2007 Eq. 6)."""
    kf = cfg.kernel_functions()
    state_pressure = make_state_pressure(cfg)
    form = LoopForm.of(cfg)

    @wp.func(module="unique")
    def fluid_pair(rho: float, ctx: DensityContext, j: int, x_ij: wp.vec3, r: float, slot: int) -> float:
        return rho + ctx.masses[j] * wp.static(kf.w)(r, ctx.h)

    @wp.func(module="unique")
    def wall_pair(fraction: float, ctx: DensityContext, k: int, x_ik: wp.vec3, r: float, slot: int) -> float:
        return fraction + ctx.wall_volumes[k] * wp.static(kf.w)(r, ctx.h)

    fluid_sum = fluid_neighbours(form, fluid_pair)
    wall_sum = wall_neighbours(form, wall_pair)

    @cfg.pass_kernel()
    def density_pass(
        nb: Neighbours,
        positions: wp.array(dtype=wp.vec3),  # m, (N,)
        masses: wp.array(dtype=wp.float32),  # kg, (N,)
        walls: Walls,
        rest_density: float,  # kg/m^3
        stiffness: wp.array(dtype=wp.float32),  # (1,) k or B
        densities: wp.array(dtype=wp.float32),  # out, kg/m^3, (N,)
        pressures: wp.array(dtype=wp.float32),  # out, Pa, (N,)
    ):
        i = thread_particle(nb, wp.tid())
        x_i = positions[i]
        ctx = DensityContext()
        ctx.masses = masses
        ctx.wall_volumes = walls.volumes
        ctx.h = nb.h
        rho = fluid_sum(nb, positions, i, x_i, masses[i] * wp.static(kf.w)(0.0, nb.h), ctx)
        if wp.static(cfg.has_boundary):
            wall_fraction = wall_sum(nb, i, x_i, float(0.0), ctx)  # sum_b V_b W_ib, dimensionless
            if wp.static(cfg.boundary_density == "mirrored"):
                # walls carry the fluid particle's own density: rho = rho_f + rho * s  =>  rho = rho_f / (1 - s)
                rho = rho / wp.max(1.0 - wall_fraction, 0.05)
            else:
                rho += rest_density * wall_fraction
        densities[i] = rho
        pressures[i] = state_pressure(rho, rest_density, stiffness[0])

    return density_pass


@functools.cache
def make_pressure_kernel(cfg: SolverConfig):
    """For continuity density: p_i = EOS(rho_i) from the integrated density (no neighbour loop)."""
    state_pressure = make_state_pressure(cfg)

    @cfg.pass_kernel()
    def pressure_pass(
        densities: wp.array(dtype=wp.float32),  # kg/m^3, (N,)
        rest_density: float,  # kg/m^3
        stiffness: wp.array(dtype=wp.float32),  # (1,) k or B
        pressures: wp.array(dtype=wp.float32),  # out, Pa, (N,)
    ):
        i = wp.tid()
        pressures[i] = state_pressure(densities[i], rest_density, stiffness[0])

    return pressure_pass


@functools.cache
def make_sorted_positions_pressure_kernel(cfg: SolverConfig):
    """The neighbour list's gather of the grid's points in cell order (``NeighbourList.build``'s ``gather``) with
    ``make_pressure_kernel``'s p_i = EOS(rho_i) fused in: one launch for both, per particle."""
    state_pressure = make_state_pressure(cfg)

    @cfg.pass_kernel(enable_backward=False)
    def sorted_positions_and_pressures(
        grid: wp.uint64,  # the fluid grid, built on ``positions``
        positions: wp.array(dtype=wp.vec3),  # m, (N,)
        sorted_positions: wp.array(dtype=wp.vec3),  # out, m, (N,): positions in the grid's cell order
        densities: wp.array(dtype=wp.float32),  # kg/m^3, (N,)
        rest_density: float,  # kg/m^3
        stiffness: wp.array(dtype=wp.float32),  # (1,) k or B
        pressures: wp.array(dtype=wp.float32),  # out, Pa, (N,)
    ):
        k = wp.tid()
        i = wp.hash_grid_point_id(grid, k)
        sorted_positions[k] = positions[i]
        pressures[i] = state_pressure(densities[i], rest_density, stiffness[0])

    return sorted_positions_and_pressures


@functools.cache
def make_acceleration_kernel(cfg: SolverConfig):
    """a_i = g + external + pressure + the terms' accelerations, over fluid neighbours and walls; also the largest
    speed and acceleration for the CFL step.

    Pressure: Monaghan 1992 Eq. 3.3's symmetric form -sum_j m_j (p_i/rho_i^2 + p_j/rho_j^2) grad W_ij
    (``"monaghan1992"``), or the seed's -sum_j m_j (p_i + p_j)/(2 rho_i rho_j) grad W_ij (Müller et al. 2003 Eq. 10,
    ``"mueller2003"``). Walls (Akinci et al. 2012, Eq. 10): a wall particle k acts like a fluid particle of volume V_k
    and density rho_i (``"mirrored"``) or rho0 with the pressure p_k extrapolated from the fluid (Adami et al. 2012,
    ``warpsph.boundary.extrapolation``); the fluid particle's own pressure enters as max(p_i, 0): walls push, never
    pull. The terms' wall hooks see the wall particle with mass m_k and density rho_i."""
    kf = cfg.kernel_functions()
    form = LoopForm.of(cfg)
    monaghan_pressure = cfg.pressure_force == "monaghan1992"
    mirrored = cfg.boundary_density == "mirrored"
    fluid_terms = _terms.fold(cfg.terms, "fluid_acceleration", kf)
    wall_terms = _terms.fold(cfg.terms, "wall_acceleration", kf)
    wall_pressure_terms = _terms.fold(cfg.terms, "wall_pressure", kf)
    fill = context_filler(cfg, ("fluid_acceleration", "wall_acceleration", "wall_pressure"))
    attach = with_fields(cfg, ("fluid_acceleration", "wall_acceleration", "wall_pressure"))

    @wp.func(module="unique")
    def fluid_pair(a: wp.vec3, ctx: AccelerationContext, j: int, x_ij: wp.vec3, r: float, slot: int) -> wp.vec3:
        """a (m/s^2) plus fluid neighbour j's pressure and terms (x_ij = x_i - x_j in m, r = |x_ij| < h)."""
        grad_w = ctx.grad_scale * wp.static(kf.grad_w)(x_ij, r, ctx.terms.h)
        m_j = ctx.masses[j]
        rho_j = ctx.terms.densities[j]
        p_j = ctx.pressures[j]
        if wp.static(monaghan_pressure):
            a -= (m_j * (ctx.p_over_rho2_i + p_j / (rho_j * rho_j))) * grad_w
        else:
            a -= (m_j * (ctx.p_i + p_j) / (2.0 * ctx.terms.rho_i * rho_j)) * grad_w
        if wp.static(fluid_terms is not None):
            a = wp.static(fluid_terms)(a, ctx.terms, j, x_ij, r, grad_w, m_j, rho_j)
        return a

    @wp.func(module="unique")
    def wall_pair(a: wp.vec3, ctx: AccelerationContext, k: int, x_ik: wp.vec3, r: float, slot: int) -> wp.vec3:
        """a (m/s^2) plus wall particle k's pressure and terms (x_ik = x_i - x_k in m, r = |x_ik| < h)."""
        rho_i = ctx.terms.rho_i
        grad_w = ctx.grad_scale * wp.static(kf.grad_w)(x_ik, r, ctx.terms.h)
        m_k = ctx.rho_wall * ctx.walls.volumes[k]
        p_pair = ctx.p_push_i + ctx.walls.pressures[k]
        if wp.static(wall_pressure_terms is not None):
            p_pair = wp.static(wall_pressure_terms)(p_pair, ctx.terms, k, x_ik, r, grad_w, m_k, rho_i)
        if wp.static(monaghan_pressure):
            a -= (m_k * p_pair / (rho_i * rho_i)) * grad_w
        else:
            a -= (m_k * p_pair / (2.0 * rho_i * rho_i)) * grad_w
        if wp.static(wall_terms is not None):
            a = wp.static(wall_terms)(a, ctx.terms, k, x_ik, r, grad_w, m_k, rho_i)
        return a

    @wp.func(module="unique")
    def moving_wall_pair(a: wp.vec3, ctx: AccelerationContext, k: int, x_ik: wp.vec3, r: float,
                         slot: int) -> wp.vec3:
        """``wall_pair`` of a moving wall particle: its terms see the fluid's velocity in the wall particle's frame,
        v_i - v_k (the walls' no-slip velocities are stored in that frame: ``warpsph.boundary.extrapolation``)."""
        relative = ctx
        relative.terms.v_i = ctx.terms.v_i - ctx.walls.motion_velocities[k]
        return wall_pair(a, relative, k, x_ik, r, slot)

    fluid_sum = fluid_neighbours(form, fluid_pair)
    wall_sum = wall_neighbours(form, moving_wall_pair if cfg.moving_walls else wall_pair)

    @cfg.pass_kernel()
    def acceleration_pass(
        nb: Neighbours,
        positions: wp.array(dtype=wp.vec3),  # m, (N,)
        velocities: wp.array(dtype=wp.vec3),  # m/s, (N,)
        masses: wp.array(dtype=wp.float32),  # kg, (N,)
        densities: wp.array(dtype=wp.float32),  # kg/m^3, (N,)
        pressures: wp.array(dtype=wp.float32),  # Pa, (N,)
        walls: Walls,
        grad_scale: float,  # lattice gradient correction (Model.gradient_scale), dimensionless
        rest_density: float,  # kg/m^3
        c0: float,  # m/s
        coefficients: CoefficientArrays,  # (1,) arrays: stiffness, kinematic viscosity m^2/s, alpha, gravity m/s^2
        external_accelerations: wp.array(dtype=wp.vec3),  # m/s^2, (N,) or empty
        accelerations: wp.array(dtype=wp.vec3),  # out, m/s^2, (N,)
        max_speed: wp.array(dtype=wp.float32),  # (1,), m/s, atomic max
        max_acceleration: wp.array(dtype=wp.float32),  # (1,), m/s^2, atomic max
        fields: TermFields,  # the terms' pre-pass fields (warpsph.terms.base)
    ):
        i = thread_particle(nb, wp.tid())
        x_i = positions[i]
        v_i = velocities[i]
        rho_i = densities[i]
        p_i = pressures[i]
        a = coefficients.gravity[0]
        if external_accelerations.shape[0] > 0:
            a += external_accelerations[i]
        ctx = AccelerationContext()
        ctx.terms = attach(fill(v_i, rho_i, velocities, densities, walls, nb.h, c0, rest_density, coefficients, 0.0),
                           i, fields)
        ctx.masses = masses
        ctx.pressures = pressures
        ctx.walls = walls
        ctx.p_i = p_i
        ctx.p_over_rho2_i = p_i / (rho_i * rho_i)
        ctx.p_push_i = wp.max(p_i, 0.0)
        ctx.rho_wall = rho_i
        if wp.static(not mirrored):
            ctx.rho_wall = rest_density
        ctx.grad_scale = grad_scale
        a = fluid_sum(nb, positions, i, x_i, a, ctx)
        if wp.static(cfg.has_boundary):
            a = wall_sum(nb, i, x_i, a, ctx)
        accelerations[i] = a
        wp.atomic_max(max_speed, 0, criterion_magnitude(wp.length(v_i)))
        wp.atomic_max(max_acceleration, 0, criterion_magnitude(wp.length(a)))

    return acceleration_pass


@functools.cache
def make_integrate_kernel(cfg: SolverConfig):
    """Symplectic Euler: v_{n+1} = v_n + dt a_n, x_{n+1} = x_n + dt v_{n+1} (compensated: ``warpsph.sph.compensated``),
    wrapped into the box on periodic axes, with the counted safety clamp into the tank's interior (a no-op on periodic
    axes, where the wrapped position already lies in the box). With continuity density the drift (and so the clamp)
    happens in the continuity pass, which cannot change a particle's velocity (its neighbours read it there); the
    velocity out of the tank of a particle the clamp put on a wall face is removed here at the next kick instead
    (without that it kept driving into the wall and was clamped again at every step).

    ``clocked`` = 1 (continuity density, a clocked step off any tape): the kick computes the time step itself,
    every thread the same dt from the largest speed and acceleration (``warpsph.sph.time_step.cfl_step``) clipped to
    the clock's end time, and thread 0 records it in ``dt``, ``cfl_dt`` and ``substeps``; the continuity pass then
    advances the time (one launch fewer than the one-thread time-step kernel). 0: dt is ``dt[0]``."""
    move = make_drift(cfg)
    walled = wp.vec3(*[1.0 if a < cfg.dim and a not in cfg.periodic_axes else 0.0 for a in range(3)])
    cfl_step = make_cfl_step(cfg.physical_viscosity)

    @wp.kernel(module="unique")
    def integrate(
        positions_in: wp.array(dtype=wp.vec3),  # m, (N,)
        velocities_in: wp.array(dtype=wp.vec3),  # m/s, (N,)
        masses_in: wp.array(dtype=wp.float32),  # kg, (N,)
        ids_in: wp.array(dtype=wp.int32),  # (N,)
        accelerations: wp.array(dtype=wp.vec3),  # m/s^2, (N,)
        dt: wp.array(dtype=wp.float32),  # (1,), s
        domain_lower: wp.vec3,  # m
        domain_upper: wp.vec3,  # m
        positions_out: wp.array(dtype=wp.vec3),
        velocities_out: wp.array(dtype=wp.vec3),
        masses_out: wp.array(dtype=wp.float32),
        ids_out: wp.array(dtype=wp.int32),
        clamp_count: wp.array(dtype=wp.int32),  # (1,), particles moved by the safety clamp, accumulated
        carries_in: wp.array(dtype=wp.vec3),  # m, (N,), State.position_carry of x_n (warpsph.sph.compensated)
        carries_out: wp.array(dtype=wp.vec3),  # m, (N,), that of x_{n+1} (written only here without continuity)
        clocked: int,  # 1: the time step is computed here from the arguments below, 0: it is dt[0]
        criteria: CflInputs,
        end_time: wp.array(dtype=wp.float64),  # (1,), s
        time: wp.array(dtype=wp.float64),  # (1,), s, read here (the continuity pass advances it)
        cfl_dt: wp.array(dtype=wp.float32),  # (1,), s, out (thread 0)
        substeps: wp.array(dtype=wp.int32),  # (1,), counted (thread 0)
    ):
        i = wp.tid()
        step = float(0.0)
        if clocked != 0:  # every thread computes the same step from the same values; only thread 0 writes it
            criteria_dt = wp.static(cfl_step)(criteria)
            clipped = clipped_step(criteria_dt, end_time[0], time[0])
            step = wp.float32(clipped)
            if i == 0:
                record_step(criteria_dt, clipped, dt, cfl_dt, substeps)
        else:
            step = dt[0]
        v = velocities_in[i] + step * accelerations[i]
        masses_out[i] = masses_in[i]
        ids_out[i] = ids_in[i]
        if wp.static(cfg.density == "continuity"):
            if wp.static(cfg.has_domain_clamp):  # a particle the last drift clamped onto a wall face
                x_n = positions_in[i]
                w = wp.static(walled)
                v = wp.vec3(no_velocity_out_of_face(v[0], x_n[0], domain_lower[0], domain_upper[0], w[0]),
                            no_velocity_out_of_face(v[1], x_n[1], domain_lower[1], domain_upper[1], w[1]),
                            no_velocity_out_of_face(v[2], x_n[2], domain_lower[2], domain_upper[2], w[2]))
            velocities_out[i] = v  # kick only: the continuity pass drifts (it needs every v_{n+1})
            return
        x, carry, v = move(positions_in[i], step * v, carries_in[i], v, domain_lower, domain_upper, clamp_count)
        positions_out[i] = x
        carries_out[i] = carry
        velocities_out[i] = v

    return integrate


@functools.cache
def make_continuity_kernel(cfg: SolverConfig):
    """For continuity density: rho_{n+1} = rho_n + dt (sum_j m_j (v_i - v_j)_{n+1} . grad W_ij(x_n) + the terms'
    density rates) (Monaghan 1992, Eq. 2.6; walls as particles at rest with the fluid's density) and the drift
    x_{n+1} = x_n + dt v_{n+1} (wrapped into the box on periodic axes, with the counted safety clamp). Using v_{n+1}
    keeps the (rho, v) acoustic pair symplectic: with v_n the scheme is forward Euler and unstable. The density
    diffusion (``warpsph.terms.density_diffusion``) is the term that adds a rate here."""
    kf = cfg.kernel_functions()
    form = LoopForm.of(cfg)
    move = make_drift(cfg)
    continuity_terms = _terms.fold(cfg.terms, "fluid_continuity", kf)
    fill = context_filler(cfg, ("fluid_continuity",))

    @wp.func(module="unique")
    def fluid_pair(drho: float, ctx: PairContext, j: int, x_ij: wp.vec3, r: float, slot: int) -> float:
        """drho (kg/m^3/s) plus fluid neighbour j's divergence term and the terms' (x_ij = x_i - x_j, r < h)."""
        grad_w = ctx.grad_scale * wp.static(kf.grad_w)(x_ij, r, ctx.terms.h)
        drho += ctx.masses[j] * wp.dot(ctx.terms.v_i - ctx.terms.velocities[j], grad_w)
        if wp.static(continuity_terms is not None):
            drho = wp.static(continuity_terms)(drho, ctx.terms, j, x_ij, r, grad_w, ctx.masses[j],
                                               ctx.terms.densities[j])
        return drho

    @wp.func(module="unique")
    def wall_pair(drho: float, ctx: PairContext, k: int, x_ik: wp.vec3, r: float, slot: int) -> float:
        """drho plus wall particle k's divergence term (a wall at rest with the fluid particle's density)."""
        return drho + ctx.terms.rho_i * ctx.wall_volumes[k] * wp.dot(
            ctx.terms.v_i, ctx.grad_scale * wp.static(kf.grad_w)(x_ik, r, ctx.terms.h))

    @wp.func(module="unique")
    def moving_wall_pair(drho: float, ctx: MovingWallPairContext, k: int, x_ik: wp.vec3, r: float,
                         slot: int) -> float:
        """drho plus a moving wall particle k's divergence term, rho_i V_k (v_i - v_k) . grad W_ik."""
        c = ctx.pairs
        return drho + c.terms.rho_i * c.wall_volumes[k] * wp.dot(
            c.terms.v_i - ctx.wall_velocities[k], c.grad_scale * wp.static(kf.grad_w)(x_ik, r, c.terms.h))

    fluid_sum = fluid_neighbours(form, fluid_pair)
    wall_sum = wall_neighbours(form, moving_wall_pair if cfg.moving_walls else wall_pair)

    @cfg.pass_kernel()
    def continuity_drift(
        nb: Neighbours,
        positions_in: wp.array(dtype=wp.vec3),  # x_n, m, (N,)
        velocities_out: wp.array(dtype=wp.vec3),  # v_{n+1}, m/s, (N,)
        masses: wp.array(dtype=wp.float32),  # kg, (N,)
        densities_in: wp.array(dtype=wp.float32),  # rho_n, kg/m^3, (N,)
        walls: Walls,
        grad_scale: float,  # lattice gradient correction, dimensionless
        dt: wp.array(dtype=wp.float32),  # (1,), s
        domain_lower: wp.vec3,  # m
        domain_upper: wp.vec3,  # m
        positions_out: wp.array(dtype=wp.vec3),  # x_{n+1}
        densities_out: wp.array(dtype=wp.float32),  # rho_{n+1}
        clamp_count: wp.array(dtype=wp.int32),  # (1,)
        coefficients: CoefficientArrays,  # (1,) arrays (the density diffusion reads gravity and the stiffness)
        rest_density: float,  # kg/m^3
        c0: float,  # m/s
        diffusion: float,  # delta l c0 in m^2/s (density diffusion; unused when it is off)
        carries_in: wp.array(dtype=wp.vec3),  # m, (N,), State.position_carry of x_n (warpsph.sph.compensated)
        carries_out: wp.array(dtype=wp.vec3),  # m, (N,), that of x_{n+1}
        density_carries_in: wp.array(dtype=wp.float32),  # kg/m^3, (N,), State.density_carry of rho_n
        density_carries_out: wp.array(dtype=wp.float32),  # kg/m^3, (N,), that of rho_{n+1}
        advance: int,  # 1 after a clocked kick (integrate's ``clocked``): the first thread advances the time
        cfl_dt: wp.array(dtype=wp.float32),  # (1,), s, the kick's CFL step (clipped again here, as the kick did)
        end_time: wp.array(dtype=wp.float64),  # (1,), s
        time: wp.array(dtype=wp.float64),  # (1,), s, advanced by dt
        running: wp.array(dtype=wp.int32),  # (1,), out: 1 while time < end_time
    ):
        if advance != 0:
            if nb.first + wp.tid() == 0:  # no thread of this pass reads the time
                advance_clock_time(clipped_step(cfl_dt[0], end_time[0], time[0]), end_time, time, running)
        i = thread_particle(nb, wp.tid())
        x_i = positions_in[i]
        v_i = velocities_out[i]
        rho_i = densities_in[i]
        tc = fill(v_i, rho_i, velocities_out, densities_in, walls, nb.h, c0, rest_density, coefficients, diffusion)
        ctx = pair_context(tc, masses, walls, grad_scale)
        drho = fluid_sum(nb, positions_in, i, x_i, float(0.0), ctx)
        if wp.static(cfg.has_boundary and not cfg.moving_walls):
            drho = wall_sum(nb, i, x_i, drho, ctx)
        if wp.static(cfg.moving_walls):
            moving = MovingWallPairContext()
            moving.pairs = ctx
            moving.wall_velocities = walls.motion_velocities
            drho = wall_sum(nb, i, x_i, drho, moving)
        step = dt[0]
        rho, rho_carry = add_scalar_with_carry(rho_i, step * drho, density_carries_in[i])  # compensated
        densities_out[i] = rho
        density_carries_out[i] = rho_carry
        # x_{n+1} = x_n + dt v_{n+1}; v_{n+1} stays (the clamp's velocity fix comes at the next kick, see integrate)
        x, carry, v_kept = move(x_i, step * v_i, carries_in[i], v_i, domain_lower, domain_upper, clamp_count)
        if wp.static(cfg.has_domain_clamp):
            if not wp.isfinite(v_kept):  # the drift's mark of a position the clamp put back from NaN (make_drift):
                densities_out[i] = v_kept[0] + v_kept[1] + v_kept[2]  # a NaN density, which the guard names
        positions_out[i] = x
        carries_out[i] = carry

    return continuity_drift
