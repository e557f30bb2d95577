"""The force and torque the fluid exerts on each solid (``Simulation.obstacle_forces``).

A solid feels the reaction of the fluid-wall pair forces of the acceleration pass: every fluid particle i and wall
particle k within h exchange m_i a_ik, a_ik the pair's acceleration of i as the solver's pass computes it, so the
solid of k receives -m_i a_ik at the wall particle's place x_k (Newton's third law: the sum over all solids is the
momentum the walls give the fluid, sum_i m_i (a_i - g) without external accelerations, since the fluid-fluid
pairs cancel). Split in two parts:

* pressure: WCSPH's wall pressure term -m_k (max(p_i, 0) + p_k [+ the wall impact term]) / rho_i^2 grad W_ik
  (Akinci et al. 2012 Eq. 10 with the wall pressure of Adami et al. 2012; the seed's form halves it); DFSPH's
  -w Psi_k p_i / rho_i^2 grad W_ik, the wall term of the pressure solves (Bender & Koschier 2017 with Akinci's
  walls) at p_i = p^rho_i + rho_i^2 K^v_i / dt: the last step's density-solve pressure (``State.pressures``) plus
  the divergence solve's share, its stiffness total K^v_i (the velocity change it applied, ``divergence_totals``)
  over the step's dt. Both solves push the fluid off the walls; with both, the walls' forces averaged over time
  (weighted by each step's dt: a DFSPH force is an impulse per step, noisy from step to step) carry the fluid's
  weight (2D tank at a/20: 0.9998 M g against 0.9984 without the divergence share; 3D at a/6: 0.9983 against
  0.9892; docs/moving_boundaries.md#forces-and-torques);
* viscous: the non-pressure terms' wall hooks (physical and artificial viscosity, ``warpsph.terms``; with surface
  tension or adhesion on, their wall forces too).

The pass runs only when called: it brings the walls to the clock's time, recomputes the density, the wall
pressures and velocities at the current state (as the next step's acceleration pass would see them) and sums the
pairs in float64. In 2D the forces are per metre of depth (N/m, torques N m/m).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import warp as wp

from .. import terms as _terms
from ..boundary.walls import Walls
from ..control import CoefficientArrays
from ..neighbours.engine import LoopForm, Neighbours, thread_particle, wall_neighbours
from ..solvers.dfsph.kernels import solve_pressure
from ..terms.base import TermContext, TermFields
from ..terms.context import context_filler, with_fields


@dataclass(frozen=True)
class ObstacleForce:
    """What the fluid exerts on one solid now (SI units; 2D: per metre of depth).

    Attributes:
        name: "obstacle_<k>" (the k-th obstacle the scene added) or "tank"
        index: k, the obstacle's index in the scene's obstacles (-1 for the tank)
        about: (3,) m, the point the torques are taken about
        pressure_force, viscous_force: (3,) N (2D: N/m)
        pressure_torque, viscous_torque: (3,) N m (2D: N m/m), about ``about``
    """

    name: str
    index: int
    about: np.ndarray
    pressure_force: np.ndarray
    viscous_force: np.ndarray
    pressure_torque: np.ndarray
    viscous_torque: np.ndarray

    @property
    def force(self) -> np.ndarray:
        """The total force, (3,) N: pressure + viscous."""
        return self.pressure_force + self.viscous_force

    @property
    def torque(self) -> np.ndarray:
        """The total torque about ``about``, (3,) N m."""
        return self.pressure_torque + self.viscous_torque


@wp.struct
class ForceContext:
    """What the force pairs read and where they add."""

    terms: TermContext
    walls: Walls
    wall_positions: wp.array(dtype=wp.vec3)  # m, (Nb,)
    solids: wp.array(dtype=wp.int32)  # (Nb,): each wall particle's solid
    about: wp.array(dtype=wp.vec3)  # m, (S,): the point each solid's torque is taken about
    sums: wp.array(dtype=wp.vec3d)  # out, (4 S,): per solid pressure force, viscous force (N), their torques (N m)
    m_i: float  # kg
    p_i: float  # Pa
    p_push_i: float  # max(p_i, 0), Pa
    rho_wall: float  # kg/m^3, the wall particles' density in WCSPH's pressure term
    grad_scale: float
    wall_factor: float  # DFSPH's wall pressure factor w


@functools.cache
def make_force_kernel(cfg):
    """The force pass of ``cfg`` (a ``SolverConfig``): one thread per fluid particle over its wall particles."""
    kf = cfg.kernel_functions()
    form = LoopForm.of(cfg)
    wcsph = cfg.solver == "wcsph"
    monaghan_pressure = cfg.pressure_force == "monaghan1992"
    mirrored = cfg.boundary_density == "mirrored"
    moving = bool(cfg.moving_walls)
    wall_terms = _terms.fold(cfg.terms, "wall_acceleration", kf)
    wall_pressure_terms = _terms.fold(cfg.terms, "wall_pressure", kf) if wcsph else None
    fill = context_filler(cfg, ("wall_acceleration", "wall_pressure"))
    attach = with_fields(cfg, ("wall_acceleration", "wall_pressure"))

    @wp.func(module="unique")
    def force_pair(unused: int, ctx: ForceContext, k: int, x_ik: wp.vec3, r: float, slot: int) -> int:
        """Wall particle k's share: the reaction -m_i a_ik of the pair's pressure and viscous accelerations."""
        tc = ctx.terms
        if wp.static(moving):  # the terms see the fluid in the wall particle's frame, as in the solvers' passes
            tc.v_i = ctx.terms.v_i - ctx.walls.motion_velocities[k]
        rho_i = tc.rho_i
        grad_w = ctx.grad_scale * wp.static(kf.grad_w)(x_ik, r, tc.h)
        a_p = wp.vec3(0.0)
        if wp.static(wcsph):
            m_k = ctx.rho_wall * ctx.walls.volumes[k]
            rho_k = rho_i
            p_pair = ctx.p_push_i + ctx.walls.pressures[k]
            if wp.static(wall_pressure_terms is not None):
                p_pair = wp.static(wall_pressure_terms)(p_pair, tc, k, x_ik, r, grad_w, m_k, rho_i)
            if wp.static(monaghan_pressure):
                a_p = -(m_k * p_pair / (rho_i * rho_i)) * grad_w
            else:
                a_p = -(m_k * p_pair / (2.0 * rho_i * rho_i)) * grad_w
        else:
            m_k = tc.rest_density * ctx.walls.volumes[k]
            rho_k = tc.rest_density
            a_p = -(ctx.wall_factor * m_k * ctx.p_push_i / (rho_i * rho_i)) * grad_w
        a_v = wp.vec3(0.0)
        if wp.static(wall_terms is not None):
            a_v = wp.static(wall_terms)(a_v, tc, k, x_ik, r, grad_w, m_k, rho_k)
        f_p = -ctx.m_i * a_p  # on the wall particle, N
        f_v = -ctx.m_i * a_v
        s = ctx.solids[k]
        arm = ctx.wall_positions[k] - ctx.about[s]
        wp.atomic_add(ctx.sums, 4 * s, wp.vec3d(f_p))
        wp.atomic_add(ctx.sums, 4 * s + 1, wp.vec3d(f_v))
        wp.atomic_add(ctx.sums, 4 * s + 2, wp.vec3d(wp.cross(arm, f_p)))
        wp.atomic_add(ctx.sums, 4 * s + 3, wp.vec3d(wp.cross(arm, f_v)))
        return unused

    walls_loop = wall_neighbours(form, force_pair)

    @wp.kernel(module="unique", enable_backward=False)
    def obstacle_force_pass(
        nb: Neighbours,
        positions: wp.array(dtype=wp.vec3),  # m, (N,)
        velocities: wp.array(dtype=wp.vec3),  # m/s, (N,)
        masses: wp.array(dtype=wp.float32),  # kg, (N,)
        densities: wp.array(dtype=wp.float32),  # kg/m^3, (N,)
        pressures: wp.array(dtype=wp.float32),  # Pa, (N,)
        walls: Walls,
        solids: wp.array(dtype=wp.int32),  # (Nb,)
        about: wp.array(dtype=wp.vec3),  # m, (S,)
        grad_scale: float,
        rest_density: float,  # kg/m^3
        c0: float,  # m/s
        coefficients: CoefficientArrays,
        wall_factor: float,  # DFSPH's w (unused by WCSPH)
        sums: wp.array(dtype=wp.vec3d),  # out, (4 S,), zero on entry
        fields: TermFields,  # the terms' pre-pass fields of the state (warpsph.terms.base)
    ):
        i = thread_particle(nb, wp.tid())
        rho_i = densities[i]
        p_i = pressures[i]
        ctx = ForceContext()
        ctx.terms = attach(fill(velocities[i], rho_i, velocities, densities, walls, nb.h, c0, rest_density,
                                coefficients, 0.0), i, fields)
        ctx.walls = walls
        ctx.wall_positions = nb.wall_positions
        ctx.solids = solids
        ctx.about = about
        ctx.sums = sums
        ctx.m_i = masses[i]
        ctx.p_i = p_i
        ctx.p_push_i = wp.max(p_i, 0.0)
        ctx.rho_wall = rho_i
        if wp.static(not mirrored):
            ctx.rho_wall = rest_density
        ctx.grad_scale = grad_scale
        ctx.wall_factor = wall_factor
        walls_loop(nb, i, positions[i], int(0), ctx)

    return obstacle_force_pass


@wp.kernel(enable_backward=False)
def add_divergence_pressure(
    pressures: wp.array(dtype=wp.float32),  # Pa, (N,): the density solve's (State.pressures)
    densities: wp.array(dtype=wp.float32),  # kg/m^3, (N,)
    divergence_totals: wp.array(dtype=wp.float32),  # K^v_i, m^(dim+2) / (kg s), (N,)
    dt: wp.array(dtype=wp.float32),  # (1,), s: the last step's
    out: wp.array(dtype=wp.float32),  # Pa, (N,): p_i + rho_i^2 K^v_i / dt
):
    i = wp.tid()
    out[i] = pressures[i] + solve_pressure(densities[i], divergence_totals[i], dt[0])


def _current_centres(model, time: float) -> np.ndarray:
    """(S, 3) m: each solid's centre now (its rest centre moved by its motion at ``time``)."""
    centres = []
    for solid in model.solids:
        c = np.asarray(solid.center, np.float64)
        if solid.motion is not None:
            c = solid.motion.pose(time).apply(c)
        centres.append(c)
    return np.array(centres).reshape(-1, 3)


def _about_points(about, model, time: float) -> np.ndarray:
    """(S, 3) m from ``obstacle_forces``' ``about`` (None, one point, or one point per solid in model order)."""
    count = len(model.solids)
    if about is None:
        return _current_centres(model, time)
    try:
        pts = np.asarray(about, np.float64)
    except (TypeError, ValueError):
        pts = None
    dim = model.dim
    if pts is not None and pts.shape in ((dim,), (3,)) and np.all(np.isfinite(pts)):
        out = np.zeros((count, 3))
        out[:, : pts.shape[0]] = pts
        return out
    if pts is not None and pts.ndim == 2 and pts.shape[0] == count and pts.shape[1] in (dim, 3) \
            and np.all(np.isfinite(pts)):
        out = np.zeros((count, 3))
        out[:, : pts.shape[1]] = pts
        return out
    raise ValueError(f"about must be None (each solid's centre), one point ({dim} finite numbers, m) or one point "
                     f"per entry of the result ({count} rows); got {about!r}")


def obstacle_forces(sim, about=None) -> list[ObstacleForce]:
    """The ``ObstacleForce`` of every solid of ``sim`` (a ``Simulation``) now: the obstacles in the order the scene
    added them, then the tank (if there is one). ``about``: None (each solid's current centre), one point (m, dim
    entries) for all, or one point per returned entry in that order."""
    m = sim.model
    solver = sim.solver
    state = sim.state
    solids = m.solids
    if not m.boundary_count:
        return []
    order = [i for i, s in enumerate(solids) if s.name != "tank"] + [i for i, s in enumerate(solids)
                                                                      if s.name == "tank"]
    if about is not None and np.ndim(about) == 2:  # given in the result's order: put into the model's
        pts = np.asarray(about, np.float64)
        if pts.shape[0] == len(order):
            pts_model = np.zeros_like(pts)
            pts_model[order] = pts
            about = pts_model
    points = _about_points(about, m, sim.time)
    if m.moving is not None:
        m.moving.update(sim.clock.time)
    cfg = m.config
    pressures = state.pressures
    if cfg.solver != "wcsph":  # both solves' pressure, from the densities the step computed them with
        pressures = wp.empty_like(state.pressures)
        wp.launch(add_divergence_pressure, dim=state.particle_count, device=m.device,
                  inputs=[state.pressures, state.densities, solver.divergence_totals, solver._dt_previous, pressures])
    solver.compute_density(state)  # the neighbours (and density) at the current positions
    if cfg.solver == "wcsph":
        # the wall pressures, no-slip velocities and the terms' pre-pass fields at the current state
        solver.compute_accelerations(state)
        walls, fields = solver.scratch.walls, solver.scratch.fields
        wall_factor = 0.0
    else:
        extrapolation = getattr(solver, "_walls", None)
        if extrapolation is not None:  # the walls' no-slip velocities at the current state
            c = m.coefficients
            extrapolation.launch(solver.search.loop_args, solver.neighbours, state.positions, state.densities,
                                 state.pressures, state.velocities, c.gravity,
                                 (solver._wall_weight, solver._wall_pressure_sum, solver._wall_velocity_sum),
                                 solver._wall_pressures, solver.boundary_velocities)
        for kernel in solver._prepass_kernels:  # the fields the terms' wall hooks read, as the step makes them
            wp.launch(kernel, dim=state.particle_count, device=m.device,
                      inputs=[solver.search.loop_args, state.positions, state.masses, state.densities, solver.walls,
                              m.gradient_scale, m.rest_density, solver.fields])
        walls, fields = solver.walls, solver.fields
        wall_factor = float(solver.wall_factor)
    sums = wp.zeros(4 * len(solids), dtype=wp.vec3d, device=m.device)
    about_array = wp.array(points.astype(np.float32), dtype=wp.vec3, device=m.device)
    wp.launch(make_force_kernel(cfg), dim=state.particle_count, device=m.device,
              inputs=[solver.search.loop_args, state.positions, state.velocities, state.masses, state.densities,
                      pressures, walls, m.boundary_solids, about_array, m.gradient_scale, m.rest_density,
                      m.speed_of_sound, m.coefficients.device_struct, wall_factor, sums, fields])
    values = sums.numpy().reshape(len(solids), 4, 3)
    return [ObstacleForce(name=solids[s].name, index=solids[s].index, about=points[s].copy(),
                          pressure_force=values[s, 0].copy(), viscous_force=values[s, 1].copy(),
                          pressure_torque=values[s, 2].copy(), viscous_torque=values[s, 3].copy()) for s in order]
