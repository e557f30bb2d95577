"""From a scene description and numerics to a ``Model`` and its initial ``State``.

Every choice the scene leaves open is made here or in ``Numerics.resolve`` (which fills the numerics' defaults):
the support radius and lattice volume, the gradient correction, c0 and the stiffness, the fluid's lattice and its
hydrostatic start (each solver says how: ``Solver.initial_densities``), the wall particles (sampling, normals,
volumes), the non-pressure terms that are on (``warpsph.terms.active_terms``) and the compile key ``SolverConfig``.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from . import resources
from . import terms as _terms
from .boundary import mesh as _mesh_walls
from .boundary import sampling as _boundary
from .boundary.moving import SolidInfo
from .checks import MIN_TIME_STEP, check_scales
from .control import Coefficients
from .description import as_vec3
from .devices import resolve_device
from .flow import placement as _flow_placement
from .flow import setup as _flow_setup
from .flow import sinks as _flow_sinks
from .model import Model
from .neighbours.grid import grid_dimensions
from .neighbours.periodic import AXIS_NAMES
from .options import Numerics, speed_of_sound
from .solver_config import SolverConfig
from .solvers import solver_class
from .sph.smoothing_kernels import (
    lattice_gradient_moment,
    lattice_laplacian_moment,
    lattice_normalisation,
)
from .sph.state_equations import stiffness_from_speed_of_sound
from .state import State
from .terms import cohesion as _cohesion
from .terms import surface_tension as _surface_tension

#: smallest lattice gradient moment (``lattice_gradient_moment``) gradient_correction accepts: below it the
#: correction would more than double every gradient (h/dx below about 1.5 for the Wendland kernel)
MIN_GRADIENT_MOMENT = 0.5


def _check_scales(scene, num, solver_cls, h: float, c0: float, stiffness: float) -> None:
    """ValueError naming the parameter whose value overflows float32 or makes the first time step underflow
    (``warpsph.checks.check_scales``): the blocks' speeds, the free fall, c0, the stiffness, gravity; the CFL step
    (WCSPH cfl (h/2) / (c0 + |v|), DFSPH cfl dx / |v|) and the viscous step viscous_factor (h/2)^2 / nu."""
    speeds = {f"velocity of fluid block {k}": float(np.linalg.norm(b.velocity))
              for k, b in enumerate(scene.fluid_blocks)}
    g = float(np.linalg.norm(scene._gravity3()))
    speeds["gravity (the free-fall speed sqrt(2 |g| H))"] = scene.expected_max_speed() if g > 0.0 else 0.0
    speeds.update({f"speed of emitter {k}": e.speed for k, e in enumerate(scene.emitters)})
    v = max(speeds.values())
    half_h = 0.5 * h  # l, the CFL criteria's length
    steps = {}
    if solver_cls.name == "wcsph":
        dt = num.cfl * half_h / (c0 + v)
        if num.c0 is not None:
            steps["c0"] = (dt, "cfl (h/2) / (c0 + |v|)",
                           f"c0 must be at most {num.cfl * half_h / MIN_TIME_STEP - v:.3g} m/s here")
        else:
            steps["spacing"] = (dt, "cfl (h/2) / (c0 + |v|)", "use a larger spacing")
    elif v > 0.0:
        steps["spacing"] = (num.cfl * scene.spacing / v, "cfl dx / |v|", "use a larger spacing")
    nu = scene.kinematic_viscosity
    if nu > 0.0:
        largest = num.viscous_factor * half_h ** 2 / MIN_TIME_STEP
        steps["kinematic_viscosity"] = (num.viscous_factor * half_h ** 2 / nu, "viscous_factor (h/2)^2 / nu",
                                        f"kinematic_viscosity must be at most {largest:.3g} m^2/s at this spacing")
    check_scales(speeds=speeds, c0=c0, c0_given=num.c0 is not None, stiffness=stiffness,
                 stiffness_given=num.stiffness is not None, rest_density=scene.rest_density, support_radius=h,
                 gravity=g, time_steps=steps)


def _solid_speed(scene) -> float:
    """The largest speed (m/s) the moving solids' surfaces reach (``Motion.max_speed`` of their rest bounding
    boxes); 0 where nothing moves."""
    bodies = ([scene.tank] if scene.tank is not None else []) + list(scene.obstacles) + list(
        getattr(scene, "mesh_obstacles", ()))
    speed = 0.0
    for body in bodies:
        motion = getattr(body, "motion", None)
        if motion is not None:
            speed = max(speed, motion.max_speed(as_vec3(body.lower), as_vec3(body.upper)))
    return speed


def _solids(scene, chunks) -> tuple[tuple, np.ndarray]:
    """The scene's solids (``SolidInfo``: the tank, then the obstacles in their order) and each wall particle's solid
    index, int32 (Nb,), from ``chunks``: the wall particles sampled per solid, in that order ((n_s, 3) m each)."""
    bodies = ([("tank", "tank", -1, scene.tank)] if scene.tank is not None else []) + [
        (f"obstacle_{k}", "box" if type(ob).__name__ in ("Box", "Solid") else "mesh", k, ob)
        for k, ob in enumerate(scene.obstacles)] + [
        (f"mesh_obstacle_{k}", "mesh", k, ob) for k, ob in enumerate(scene.mesh_obstacles)]
    if len(bodies) != len(chunks):
        raise ValueError(f"builder: {len(chunks)} sets of wall particles for {len(bodies)} solids")
    solids, ids = [], [np.zeros(0, np.int32)]
    for index, ((name, kind, k, body), points) in enumerate(zip(bodies, chunks)):
        pts = np.asarray(points, np.float64).reshape(-1, 3)
        if kind == "mesh" or not len(pts):  # the centre and bounds of its wall particles
            lower, upper = (pts.min(0), pts.max(0)) if len(pts) else (np.zeros(3), np.zeros(3))
            centre = pts.mean(0) if len(pts) else np.zeros(3)
        else:
            lower, upper = as_vec3(body.lower), as_vec3(body.upper)
            centre = 0.5 * (lower + upper)
        solids.append(SolidInfo(name, kind, k, getattr(body, "motion", None), tuple(float(c) for c in centre),
                                tuple(float(c) for c in lower), tuple(float(c) for c in upper)))
        ids.append(np.full(len(points), index, np.int32))
    return tuple(solids), np.concatenate(ids)


def build(scene, device=None, solver: str = "wcsph", **numerics) -> tuple[Model, State]:
    """The ``Model`` and initial ``State`` of ``scene`` (a ``SceneDescription``) on ``device`` (None: Warp's current
    device) with the solver ``solver`` and the numerics keywords ``numerics`` (``warpsph.Numerics``; they override the
    scene's own, ``SceneDescription.set_numerics``)."""
    numerics = {**scene.numerics, **numerics}
    unknown = set(numerics) - set(Numerics.keywords())
    if unknown:
        raise ValueError(f"build: unknown keyword(s) {sorted(unknown)}; allowed: {sorted(Numerics.keywords())}")
    wp_device = resolve_device(device)
    numerics = _surface_tension.default_numerics(scene, numerics)  # h/dx = 3 with the CSF surface tension
    num = Numerics(solver=solver, **numerics).resolve(scene.dim, wp_device, scene.has_moving_solids)
    solver_cls = solver_class(num.solver)
    if not scene.fluid_blocks and not scene.fluid_meshes and not scene.emitters:
        raise ValueError("build: the scene has no fluid; add one with add_fluid_block(lower, upper) or "
                         "add_fluid_mesh(mesh), or an emitter with add_emitter(center, normal, size, speed)")
    # before anything is allocated per particle: counts and bytes from the geometry (SceneTooLarge, a ValueError)
    resources.check(scene, num, wp_device)

    dx = scene.spacing
    h = num.support_ratio * dx
    if scene.periodic:
        if scene.tank is None:
            raise ValueError(f"periodic axes {[AXIS_NAMES[a] for a in scene.periodic]} need a tank: add_tank(lower, "
                             f"upper) gives the periodic box")
        for a in scene.periodic:
            length = scene.tank.upper[a] - scene.tank.lower[a]
            if length < 2.0 * h * (1.0 - 1e-9):
                raise ValueError(f"periodic axis {AXIS_NAMES[a]}: the tank's length {length:.6g} m must be at least "
                                 f"2 h = {2.0 * h:.6g} m (twice the support radius) so no pair is found twice")
            cells = length / dx
            if abs(cells - round(cells)) > 1e-6 * max(1.0, cells):
                raise ValueError(f"periodic axis {AXIS_NAMES[a]}: the tank's length {length:.6g} m must be a whole "
                                 f"number of spacings ({cells:.4g} x {dx:g} m), or the lattice has a seam at the "
                                 f"periodic face")
    # The kernel normalised on the lattice (1 / (dx^dim sum_lattice W)): the resting lattice sums to rho0 with
    # m = rho0 dx^dim, so each particle stands for the volume dx^dim it fills and a block of volume V weighs rho0 V.
    kernel_scale = lattice_normalisation(num.kernel, scene.dim, h, dx)
    volume = dx ** scene.dim  # V0, m^dim
    gradient_scale = 1.0
    if num.gradient_correction:
        moment = lattice_gradient_moment(num.kernel, scene.dim, h, dx)
        if not moment >= MIN_GRADIENT_MOMENT:  # h/dx near 1: hardly a neighbour inside h
            effect = (f"the correction would scale gradients by {1.0 / moment:.3g}" if moment > 0.0 else
                      "no lattice neighbour lies inside h")
            raise ValueError(f"support_ratio = {num.support_ratio:g} is too small for gradient_correction with "
                             f"kernel {num.kernel!r} ({effect}); use support_ratio >= 1.5 or "
                             f"gradient_correction=False")
        gradient_scale = 1.0 / moment
    laplacian_moment = lattice_laplacian_moment(num.kernel, scene.dim, h, dx) if num.gradient_correction else None
    laplacian_scale = 1.0 / laplacian_moment if laplacian_moment else 1.0  # the seed viscosity's Laplacian
    rho0 = scene.rest_density
    # the flow's speed: free fall, the blocks' speeds, and with surface tension the capillary velocity
    graphics = num.surface_tension_model == "akinci2013"  # its cohesion holds the bulk with a larger pressure
    v_max = max(scene.expected_max_speed(), (_cohesion if graphics else _surface_tension).capillary_speed(scene, h))
    v_max = max(v_max, _solid_speed(scene))  # a moving solid drives the flow at its own speed
    if num.c0 is None and v_max <= 0.0:
        why = ("gravity only along periodic axes (it drives a flow whose speed is not known beforehand)"
               if scene.periodic and np.any(scene._gravity3()) else "no gravity, no surface tension")
        raise ValueError(f"c0: with {why} and fluid at rest {solver_cls.speed_of_sound_role} cannot be inferred; "
                         "pass c0 (m/s, > 0) to build()")
    c0 = speed_of_sound(num, v_max)  # DFSPH: only the divergence guard's reference speed (Simulation.speed_limit)
    stiffness = num.stiffness or stiffness_from_speed_of_sound(num.state_equation, c0, rho0)
    _check_scales(scene, num, solver_cls, h, c0, stiffness)

    positions, velocities, masses = [np.zeros((0, 3))], [np.zeros((0, 3))], [np.zeros(0)]
    g = scene._hydrostatic_gravity3()
    gn = float(np.linalg.norm(g))
    for index, block in enumerate(scene.fluid_blocks):
        pts = scene._block_positions(block)
        pressure = np.zeros(len(pts))
        if gn > 0.0:
            up = -g / gn
            surface = scene._surface_heights(pts, index, up)
            pressure = rho0 * gn * np.maximum(surface - pts @ up, 0.0)  # hydrostatic, Pa
        # the solver's start: WCSPH's lattice sits at the state equation's rho(p), DFSPH's at rho0
        masses.append(solver_cls.initial_densities(pressure, rho0, num.state_equation, stiffness) * volume)
        positions.append(pts)
        vel = np.zeros((len(pts), 3))
        vel[:, : scene.dim] = block.velocity
        velocities.append(vel)
    for fluid in scene.fluid_meshes:  # the lattice inside each mesh, hydrostatic below the mesh's top as a block
        pressure = np.zeros(len(fluid.points))
        if gn > 0.0:
            up = -g / gn
            pressure = rho0 * gn * np.maximum(fluid.top(up) - fluid.points @ up, 0.0)  # Pa
        masses.append(solver_cls.initial_densities(pressure, rho0, num.state_equation, stiffness) * volume)
        positions.append(fluid.points)
        vel = np.zeros((len(fluid.points), 3))
        vel[:, : scene.dim] = fluid.velocity
        velocities.append(vel)
    positions = np.concatenate(positions)
    velocities = np.concatenate(velocities)
    masses = np.concatenate(masses)
    n = len(positions)

    layers = _boundary.wall_layers(h, dx)
    walls = [np.zeros((0, 3))]
    normals = [np.zeros((0, 3))]
    volume_factors = [np.zeros(0)]  # each wall particle's volume over V0
    if scene.tank is not None:
        walls.append(_boundary.sample_tank(scene.tank.lower, scene.tank.upper, dx, layers, scene.dim, scene.periodic))
        faces = (scene.tank.lower, scene.tank.upper)
        if scene.open_sides:  # no wall particles on an open side; its edges face the other walls only
            walls[-1] = walls[-1][_flow_sinks.open_side_wall_mask(walls[-1], *faces, scene.open_sides, scene.dim)]
            faces = _flow_sinks.open_bounds(*faces, scene.open_sides)
        normals.append(_boundary.tank_normals(walls[-1], *faces, scene.dim))
        volume_factors.append(_boundary.tank_volume_factors(walls[-1], scene.tank.lower, scene.tank.upper, dx,
                                                            scene.dim))
    for ob in scene.obstacles:
        walls.append(_boundary.sample_solid_box(ob.lower, ob.upper, dx, layers, scene.dim))
        tank = None if scene.tank is None else (scene.tank.lower, scene.tank.upper)
        normals.append(_boundary.solid_box_normals(walls[-1], ob.lower, ob.upper, scene.dim, tank, scene.periodic))
        volume_factors.append(np.full(len(walls[-1]), _boundary.solid_box_volume_factor(ob.lower, ob.upper, dx,
                                                                                        scene.dim)))
    for ob in scene.mesh_obstacles:  # sampled as the boxes are, to the depth of the surface (boundary/mesh.py)
        tank = None if scene.tank is None else (scene.tank.lower, scene.tank.upper)
        points, outward, factor = _mesh_walls.sample_surface_solid(ob.surface, dx, layers, wp_device, tank,
                                                                   scene.periodic)
        walls.append(points)
        normals.append(outward)
        volume_factors.append(np.full(len(points), factor))
    boundary_positions = np.concatenate(walls)
    boundary_normals = np.concatenate(normals)
    boundary_volumes = volume * np.concatenate(volume_factors)  # m^dim
    solids, boundary_solids = _solids(scene, walls[1:])
    moving = any(solid.motion is not None for solid in solids)
    if moving and num.neighbour_skin > 0.0:
        raise ValueError(f"neighbour_skin must be 0 in a scene with moving solids (got {num.neighbour_skin:g}): the "
                         f"Verlet list keeps wall pairs from its last build, and moving walls leave them")

    if scene.tank is not None:
        lo, hi = as_vec3(scene.tank.lower), as_vec3(scene.tank.upper)
        # a moving tank has no safety clamp: the fluid would be clamped into the tank's rest place
        domain = None if getattr(scene.tank, "motion", None) is not None else (tuple(lo), tuple(hi))
        if scene.open_sides:  # the clamp holds nothing at an open side
            domain = tuple(tuple(float(v) for v in b) for b in _flow_sinks.open_bounds(lo, hi, scene.open_sides))
        extent_lo, extent_hi = lo - (layers + 1) * dx, hi + (layers + 1) * dx
    else:
        domain = None
        all_pts = np.concatenate([positions, boundary_positions, *[as_vec3(e.center)[None] for e in scene.emitters]])
        span = np.ptp(all_pts, axis=0)
        extent_lo, extent_hi = all_pts.min(0) - span, all_pts.max(0) + span
    for solid, points in zip(solids, walls[1:]):  # the grids cover where the moving solids go
        if solid.motion is not None and len(points):
            swept_lo, swept_hi = solid.motion.swept_bounds(points.min(0), points.max(0))
            extent_lo, extent_hi = np.minimum(extent_lo, swept_lo - dx), np.maximum(extent_hi, swept_hi + dx)
    has_boundary = len(boundary_positions) > 0
    config = SolverConfig(
        dim=scene.dim, kernel=num.kernel, density=num.density, state_equation=num.state_equation,
        clamp_negative_pressure=bool(num.clamp_negative_pressure), pressure_force=num.pressure_force,
        has_boundary=has_boundary, boundary_density=num.boundary_density,
        has_domain_clamp=domain is not None, periodic_axes=scene.periodic,
        periodic_lower=tuple(float(v) for v in domain[0]) if scene.periodic else (0.0, 0.0, 0.0),
        periodic_upper=tuple(float(v) for v in domain[1]) if scene.periodic else (0.0, 0.0, 0.0),
        neighbour_list=num.neighbour_list, wall_gather=num.wall_sums == "gather",
        wall_fixed_point=num.wall_sums == "fixed_point",
        gradient_cache=bool(num.gradient_cache) and solver_cls.caches_gradients,
        chebyshev=num.solver == "dfsph" and num.chebyshev_spectral_radius > 0.0,
        terms=_terms.active_terms(_terms.TermSetup(num, scene.kinematic_viscosity, has_boundary, laplacian_scale,
                                                   scene.surface_tension, scene.adhesion)),
        solver=num.solver, moving_walls=moving, kernel_scale=kernel_scale,
        fast_math=bool(num.fast_math))
    coefficients = Coefficients(
        stiffness=wp.array([stiffness], dtype=wp.float32, device=wp_device),
        kinematic_viscosity=wp.array([scene.kinematic_viscosity], dtype=wp.float32, device=wp_device),
        alpha=wp.array([num.alpha], dtype=wp.float32, device=wp_device),
        gravity=wp.array([wp.vec3(*scene._gravity3())], dtype=wp.vec3, device=wp_device))
    model = Model(dim=scene.dim, spacing=dx, support_radius=h, rest_density=rho0, speed_of_sound=c0,
                  particle_volume=volume, gradient_scale=gradient_scale, numerics=num, config=config,
                  coefficients=coefficients,
                  boundary_positions=boundary_positions, boundary_volumes=boundary_volumes,
                  boundary_normals=boundary_normals, domain=domain, solids=solids, boundary_solids=boundary_solids,
                  grid_dims=grid_dimensions(extent_lo, extent_hi, h, scene.dim), device=wp_device,
                  flow=_flow_setup.make_flow_setup(scene, num, float(solver_cls.initial_densities(
                      np.zeros(1), rho0, num.state_equation, stiffness)[0]), n, len(boundary_positions)))
    if model.flow is not None:
        _flow_placement.check_flow(scene)  # against the whole scene: the add_ calls' order does not matter
    state = State.from_numpy(positions, velocities, masses, np.arange(n), device=wp_device)
    state.densities.assign((masses / volume).astype(np.float32))  # hydrostatic start (continuity density)
    return model, state
