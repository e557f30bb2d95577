"""The kernels of the DFSPH step (``warpsph.solvers.dfsph.solver``), one factory per pass, keyed on the
``SolverConfig``. Equation numbers are those of Bender & Koschier 2017 (IEEE TVCG 23(3)).

Notation: x_ij = x_i - x_j, grad W_ij = grad_i W(x_ij) times the lattice gradient correction (Model.gradient_scale),
walls are Akinci et al. 2012 particles of mass Psi_b = rho0 V_b at rest. Both Jacobi solvers work with the
velocity-level stiffness k_i = dt kappa_i / rho_i (m^(dim+2) kg^-1 s^-1), so one correction kernel serves both.
The neighbour passes write their pair contributions as ``wp.func``s and the loop engine
(``warpsph.neighbours.engine``) emits the loops.
"""

from __future__ import annotations

import functools

import warp as wp

from ... import terms as _terms
from ...boundary.moving import MovingWallPairContext
from ...boundary.walls import Walls
from ...control import CoefficientArrays
from ...launches import Split
from ...neighbours.engine import LoopForm, Neighbours, fluid_neighbours, thread_index, thread_particle, wall_neighbours
from ...solver_config import SolverConfig
from ...sph.time_step import criterion_magnitude
from ...terms.base import TermFields
from ...terms.context import PairContext, context_filler, pair_context, with_fields
from ...terms.wall_hydrostatic import REST_SPEED_FACTOR
from ..integration import make_drift

#: steps of the fixed-point residual per threshold eta (the mean error is resolved to eta / 2^20)
RESIDUAL_STEPS_PER_THRESHOLD = float(2 ** 20)

#: the residual's partial sums: thread i adds to part i mod RESIDUAL_PARTS, and the condition pass adds the parts in
#: order. One int64 that every thread adds to serialises the atomics on one address (on an H200, 1e6 particles: the
#: residual pass took 0.83 ms, four times the correction pass over the same neighbours); the sum is the same integer
RESIDUAL_PARTS = 1024

#: threads of the one block that adds the residual's parts (``solver_condition``): 4 parts per thread
CONDITION_THREADS = 256

#: how the neighbour passes split over CPU threads (``warpsph.launches.Split``, by the argument names of the
#: kernels below): the ``Neighbours`` first, the source pass's residual parts (int64 adds), the non-pressure pass's two
#: atomic maxima; the density-factor and correction passes write only their particle's values
FACTOR_SPLIT = Split(first="nb")
SOURCE_SPLIT = Split(first="nb", sums=("residual_parts",))
CORRECTION_SPLIT = Split(first="nb")
NONPRESSURE_SPLIT = Split(first="nb", maxima=("max_speed", "max_acceleration"))


def residual_cap(particle_count: int) -> float:
    """The largest e_i / eta one particle adds to the fixed-point residual: 2^42 / N, so that N particles at the
    cap sum to 2^62 steps, inside int64. Only a diverged particle reaches it (N = 1e8: 4.4e4 eta, 22 rho0 of
    compression at the default density tolerance); it then adds cap / N to the mean instead of e_i / N."""
    return float(2 ** 42) / float(max(int(particle_count), 1))


@wp.func
def residual_threshold(tolerance: float, dt_reference: float, per_time: int) -> float:
    """eta of the stop criterion: ``tolerance`` (kg/m^3), or tolerance / dt_reference (kg/m^3/s) for the divergence
    solve (``per_time`` != 0) once a previous step exists."""
    eta = tolerance
    if per_time != 0:
        if dt_reference > 0.0:
            eta = tolerance / dt_reference
    return eta


@wp.struct
class FactorContext:
    """What the density-and-factor pairs read and write."""

    i: int
    masses: wp.array(dtype=wp.float32)  # kg, (N,)
    wall_volumes: wp.array(dtype=wp.float32)  # m^dim, (Nb,)
    gradients: wp.array2d(dtype=wp.vec3)  # out, grad W per list entry (gradient cache), or (0, 0)
    h: float  # m
    grad_scale: float
    rest_density: float  # kg/m^3


@wp.struct
class FactorSums:
    """The density-and-factor pass's running sums."""

    rho: float  # kg/m^3, sum_j m_j W_ij + sum_b Psi_b W_ib with the self term
    grad_fluid: wp.vec3  # sum_j m_j grad W_ij, kg/m^(dim+1)
    grad_wall: wp.vec3  # sum_b Psi_b grad W_ib
    square_sum: float  # sum_j |m_j grad W_ij|^2
    count: int  # fluid and wall neighbours within h


@wp.struct
class SolverContext:
    """What the residual and correction pairs read."""

    i: int
    v_i: wp.vec3  # m/s (residual pass)
    k_i: float  # velocity-level stiffness of i (correction pass)
    velocities: wp.array(dtype=wp.vec3)  # m/s, (N,), the velocities being corrected
    masses: wp.array(dtype=wp.float32)  # kg, (N,)
    stiffness: wp.array(dtype=wp.float32)  # k_j, (N,)
    wall_volumes: wp.array(dtype=wp.float32)  # m^dim, (Nb,)
    gradients: wp.array2d(dtype=wp.vec3)  # grad W per list entry (gradient cache), or (0, 0)
    h: float
    grad_scale: float
    rest_density: float
    wall_factor: float  # the wall pressure term's factor (solver.WALL_PRESSURE_FACTORS)
    wall_velocities: wp.array(dtype=wp.vec3)  # m/s, (Nb,): the walls' own (moving walls), or empty


@wp.func
def solver_context(i: int, v_i: wp.vec3, k_i: float, velocities: wp.array(dtype=wp.vec3),
                   masses: wp.array(dtype=wp.float32), stiffness: wp.array(dtype=wp.float32), walls: Walls,
                   gradients: wp.array2d(dtype=wp.vec3), h: float, grad_scale: float, rest_density: float,
                   wall_factor: float) -> SolverContext:
    """Particle i's ``SolverContext`` (v_i m/s and k_i: what the residual and the correction pass read of i)."""
    ctx = SolverContext()
    ctx.i = i
    ctx.v_i = v_i
    ctx.k_i = k_i
    ctx.velocities = velocities
    ctx.masses = masses
    ctx.stiffness = stiffness
    ctx.wall_volumes = walls.volumes
    ctx.gradients = gradients
    ctx.h = h
    ctx.grad_scale = grad_scale
    ctx.rest_density = rest_density
    ctx.wall_factor = wall_factor
    ctx.wall_velocities = walls.motion_velocities
    return ctx


@wp.struct
class RateSums:
    """D rho_i / Dt and the walls' part of it, kg/m^3/s."""

    rate: float
    wall_rate: float


@functools.cache
def pair_gradient(cfg: SolverConfig):
    """``gradient(ctx, slot, x_ij, r) -> vec3``: grad W (1/m^(dim+1), uncorrected) of a pair in list row ``slot``:
    read from ``ctx.gradients`` where the density-factor pass stored it (``cfg.gradient_cache``), else computed from
    x_ij (m) and r (m) as that pass does."""
    kf = cfg.kernel_functions()

    @wp.func(module="unique")
    def gradient(ctx: SolverContext, slot: int, x_ij: wp.vec3, r: float) -> wp.vec3:
        if wp.static(cfg.gradient_cache):
            return ctx.gradients[slot, ctx.i]
        return wp.static(kf.grad_w)(x_ij, r, ctx.h)

    return gradient


@functools.cache
def make_density_factor_kernel(cfg: SolverConfig):
    """Summation density rho_i = sum_j m_j W_ij + sum_b Psi_b W_ib (Eq. 1; walls Akinci 2012 Eq. 6), the DFSPH factor
    alpha_i = rho_i / ((G_f + w G_b) . (G_f + G_b) + sum_j |m_j grad W_ij|^2) (Eq. 8 with the walls fixed and a wall
    pressure term w k_i; G_f = sum_j m_j grad W_ij, G_b = sum_b Psi_b grad W_ib) and the neighbour count."""
    kf = cfg.kernel_functions()
    form = LoopForm.of(cfg)

    @wp.func(module="unique")
    def fluid_pair(s: FactorSums, ctx: FactorContext, j: int, x_ij: wp.vec3, r: float, slot: int) -> FactorSums:
        m_j = ctx.masses[j]
        s.rho += m_j * wp.static(kf.w)(r, ctx.h)
        grad_ij = wp.static(kf.grad_w)(x_ij, r, ctx.h)
        if wp.static(cfg.gradient_cache):
            ctx.gradients[slot, ctx.i] = grad_ij
        g = (m_j * ctx.grad_scale) * grad_ij
        s.grad_fluid += g
        s.square_sum += wp.dot(g, g)
        s.count += 1
        return s

    @wp.func(module="unique")
    def wall_pair(s: FactorSums, ctx: FactorContext, k: int, x_ik: wp.vec3, r: float, slot: int) -> FactorSums:
        psi = ctx.rest_density * ctx.wall_volumes[k]
        s.rho += psi * wp.static(kf.w)(r, ctx.h)
        grad_ik = wp.static(kf.grad_w)(x_ik, r, ctx.h)
        if wp.static(cfg.gradient_cache):
            ctx.gradients[slot, ctx.i] = grad_ik
        s.grad_wall += (psi * ctx.grad_scale) * grad_ik
        s.count += 1
        return s

    fluid_sum = fluid_neighbours(form, fluid_pair)
    wall_sum = wall_neighbours(form, wall_pair)

    @cfg.pass_kernel()
    def density_factor(
        nb: Neighbours,
        positions: wp.array(dtype=wp.vec3),  # m, (N,)
        masses: wp.array(dtype=wp.float32),  # kg, (N,)
        walls: Walls,
        grad_scale: float,  # lattice gradient correction, dimensionless
        rest_density: float,  # kg/m^3
        wall_factor: float,
        densities: wp.array(dtype=wp.float32),  # out, kg/m^3, (N,)
        factors: wp.array(dtype=wp.float32),  # out, alpha_i (Eq. 8), m^(dim+2)/kg, (N,)
        neighbour_counts: wp.array(dtype=wp.int32),  # out, (N,)
        gradients: wp.array2d(dtype=wp.vec3),  # out, grad W_ij per list entry, 1/m^(dim+1), (K, N), or (0, 0)
    ):
        i = thread_particle(nb, wp.tid())
        x_i = positions[i]
        ctx = FactorContext()
        ctx.i = i
        ctx.masses = masses
        ctx.wall_volumes = walls.volumes
        ctx.gradients = gradients
        ctx.h = nb.h
        ctx.grad_scale = grad_scale
        ctx.rest_density = rest_density
        s = FactorSums()
        s.rho = masses[i] * wp.static(kf.w)(0.0, nb.h)
        s.grad_fluid = wp.vec3(0.0)
        s.grad_wall = wp.vec3(0.0)
        s.square_sum = 0.0
        s.count = 0
        s = fluid_sum(nb, positions, i, x_i, s, ctx)
        if wp.static(cfg.has_boundary):
            s = wall_sum(nb, i, x_i, s, ctx)
        grad_sum = s.grad_fluid + s.grad_wall
        denominator = wp.dot(grad_sum + (wall_factor - 1.0) * s.grad_wall, grad_sum) + s.square_sum
        alpha = float(0.0)
        if denominator > 0.0:
            alpha = s.rho / denominator
        densities[i] = s.rho
        factors[i] = alpha
        neighbour_counts[i] = s.count

    return density_factor


@functools.cache
def make_source_kernel(cfg: SolverConfig, divergence: bool):
    """The residual pass of one iteration: D rho_i/Dt = sum_j m_j v_ij . grad W_ij + sum_b Psi_b v_i . grad W_ib
    (Eq. 5) and the velocity-level stiffness k_i = dt kappa_i / rho_i, with
      divergence (Alg. 2, Eq. 9):  e_i = max(D rho_i/Dt, 0) (0 for deficient neighbourhoods), k_i = e_i alpha_i / rho_i
      density (Alg. 3, Eqs. 11-12): e_i = max(rho_start + dt D rho_i/Dt - rho0, 0),       k_i = e_i alpha_i / (dt rho_i)
    and sum_i e_i added to ``residual_parts`` in fixed point: int64 steps of eta / 2^20 with e_i / eta capped at
    ``residual_cap``, thread i into part i mod RESIDUAL_PARTS (integer adds, so the sum does not depend on their
    order). rho_start is rho_i, or what the
    terms' ``predicted_density`` hooks make of it from the walls' part of the rate (``warpsph.terms.wall_impact``:
    max(rho_i, rho0) for a particle approaching the walls)."""
    kf = cfg.kernel_functions()
    form = LoopForm.of(cfg)
    gradient = pair_gradient(cfg)
    start_terms = None if divergence else _terms.fold(cfg.terms, "predicted_density", kf)
    # the walls' part of the rate is summed apart only where a hook reads it (otherwise the single running sum is
    # kept, so its rounding is that of one sum)
    split_wall_rate = start_terms is not None
    # the Chebyshev-accelerated density solve takes the signed Jacobi update, which its projection onto K_i >= 0
    # (``chebyshev_stiffness``) turns into the projected Jacobi iteration of the compressed particles
    signed_update = cfg.chebyshev and not divergence
    fill = context_filler(cfg, ("predicted_density",))

    @wp.func(module="unique")
    def fluid_pair(s: RateSums, ctx: SolverContext, j: int, x_ij: wp.vec3, r: float, slot: int) -> RateSums:
        grad_ij = gradient(ctx, slot, x_ij, r)
        s.rate += ctx.masses[j] * wp.dot(ctx.v_i - ctx.velocities[j], ctx.grad_scale * grad_ij)
        return s

    @wp.func(module="unique")
    def wall_pair(s: RateSums, ctx: SolverContext, k: int, x_ik: wp.vec3, r: float, slot: int) -> RateSums:
        grad_ik = gradient(ctx, slot, x_ik, r)
        wall_term = ctx.rest_density * ctx.wall_volumes[k] * wp.dot(ctx.v_i, ctx.grad_scale * grad_ik)
        if wp.static(split_wall_rate):
            s.wall_rate += wall_term
        else:
            s.rate += wall_term
        return s

    @wp.func(module="unique")
    def moving_wall_pair(s: RateSums, ctx: SolverContext, k: int, x_ik: wp.vec3, r: float, slot: int) -> RateSums:
        """``wall_pair`` of a moving wall particle: Psi_k (v_i - v_k) . grad W_ik."""
        relative = ctx
        relative.v_i = ctx.v_i - ctx.wall_velocities[k]
        return wall_pair(s, relative, k, x_ik, r, slot)

    # two list entries at a time: these light Jacobi passes gain from it (docs/performance.md#other-measured-choices)
    fluid_sum = fluid_neighbours(form, fluid_pair, paired=True)
    wall_sum = wall_neighbours(form, moving_wall_pair if cfg.moving_walls else wall_pair, paired=True)

    @cfg.pass_kernel()
    def source_pass(
        nb: Neighbours,
        positions: wp.array(dtype=wp.vec3),  # m, (N,)
        velocities: wp.array(dtype=wp.vec3),  # m/s, (N,), the velocities being corrected
        masses: wp.array(dtype=wp.float32),  # kg, (N,)
        densities: wp.array(dtype=wp.float32),  # kg/m^3, (N,)
        factors: wp.array(dtype=wp.float32),  # alpha_i, (N,)
        neighbour_counts: wp.array(dtype=wp.int32),  # (N,)
        min_neighbours: int,
        walls: Walls,
        grad_scale: float,
        rest_density: float,  # kg/m^3
        dt: wp.array(dtype=wp.float32),  # (1,), s
        active: wp.array(dtype=wp.int32),  # (1,), 0: the step is a no-op
        stiffness: wp.array(dtype=wp.float32),  # out, k_i, (N,)
        residual_parts: wp.array(dtype=wp.int64),  # (RESIDUAL_PARTS,), atomic adds of e_i in steps of eta / 2^20
        tolerance: wp.array(dtype=wp.float32),  # (1,), kg/m^3: eta (density) or eta dt_reference (divergence)
        cap: float,  # the largest e_i / eta added (residual_cap)
        gradients: wp.array2d(dtype=wp.vec3),  # grad W_ij per list entry (gradient cache), 1/m^(dim+1), or (0, 0)
        coefficients: CoefficientArrays,  # read by the terms' predicted-density hooks
        c0: float,  # m/s, the reference speed
        counted: int,  # particles i < counted add to the residual: all (N), or a distributed run's owned ones
    ):
        i = thread_particle(nb, wp.tid())
        x_i = positions[i]
        v_i = velocities[i]
        ctx = solver_context(i, v_i, 0.0, velocities, masses, stiffness, walls, gradients, nb.h, grad_scale,
                             rest_density, 0.0)
        s = RateSums()
        s.rate = 0.0
        s.wall_rate = 0.0
        s = fluid_sum(nb, positions, i, x_i, s, ctx)
        if wp.static(cfg.has_boundary):
            s = wall_sum(nb, i, x_i, s, ctx)
        rate = s.rate
        if wp.static(split_wall_rate):
            rate += s.wall_rate
        rho_i = densities[i]
        rho_start = rho_i  # the density the predicted compression starts from
        if wp.static(split_wall_rate):
            tc = fill(v_i, rho_i, velocities, densities, walls, nb.h, c0, rest_density, coefficients, 0.0)
            rho_start = wp.static(start_terms)(rho_start, tc, s.wall_rate)
        step = dt[0]
        error = float(0.0)
        k_i = float(0.0)
        if active[0] != 0:
            if wp.static(divergence):
                if neighbour_counts[i] >= min_neighbours:
                    error = wp.max(rate, 0.0)
                k_i = error * factors[i] / rho_i
            else:
                if step > 0.0:
                    error = wp.max(rho_start + step * rate - rest_density, 0.0)
                    if wp.static(signed_update):
                        k_i = (rho_start + step * rate - rest_density) * factors[i] / (step * rho_i)
                    else:
                        k_i = error * factors[i] / (step * rho_i)
        stiffness[i] = k_i
        eta = residual_threshold(tolerance[0], step, wp.static(int(divergence)))  # the divergence pass's dt: dt_prev
        steps = wp.min(error / eta, cap) * RESIDUAL_STEPS_PER_THRESHOLD
        if i < counted:
            wp.atomic_add(residual_parts, thread_index(nb, wp.tid()) % RESIDUAL_PARTS, wp.int64(steps + 0.5))

    return source_pass


@functools.cache
def make_correction_kernel(cfg: SolverConfig):
    """The velocity pass of one iteration (Eqs. 10 and 13, walls after Akinci 2012 Eq. 10 with w times the fluid
    particle's own pressure): v_i -= sum_j m_j (k_i + k_j) grad W_ij + w k_i sum_b Psi_b grad W_ib; the total
    stiffness applied this step accumulates in ``totals`` (for the pressure output and the next step's warm start)."""
    form = LoopForm.of(cfg)
    gradient = pair_gradient(cfg)

    @wp.func(module="unique")
    def fluid_pair(dv: wp.vec3, ctx: SolverContext, j: int, x_ij: wp.vec3, r: float, slot: int) -> wp.vec3:
        k_sum = ctx.k_i + ctx.stiffness[j]
        if k_sum != 0.0:
            grad_ij = gradient(ctx, slot, x_ij, r)
            dv -= (ctx.masses[j] * k_sum * ctx.grad_scale) * grad_ij
        return dv

    @wp.func(module="unique")
    def wall_pair(dv: wp.vec3, ctx: SolverContext, k: int, x_ik: wp.vec3, r: float, slot: int) -> wp.vec3:
        grad_ik = gradient(ctx, slot, x_ik, r)
        return dv - (ctx.wall_factor * ctx.rest_density * ctx.wall_volumes[k] * ctx.k_i * ctx.grad_scale) * grad_ik

    fluid_sum = fluid_neighbours(form, fluid_pair, paired=True)  # as the source pass
    wall_sum = wall_neighbours(form, wall_pair, paired=True)

    @cfg.pass_kernel()
    def correction_pass(
        nb: Neighbours,
        positions: wp.array(dtype=wp.vec3),  # m, (N,)
        masses: wp.array(dtype=wp.float32),  # kg, (N,)
        stiffness: wp.array(dtype=wp.float32),  # k_i, (N,)
        walls: Walls,
        grad_scale: float,
        rest_density: float,  # kg/m^3
        wall_factor: float,
        velocities: wp.array(dtype=wp.vec3),  # in/out, m/s, (N,)
        totals: wp.array(dtype=wp.float32),  # in/out, sum of k_i over the iterations, (N,)
        gradients: wp.array2d(dtype=wp.vec3),  # grad W_ij per list entry (gradient cache), 1/m^(dim+1), or (0, 0)
    ):
        i = thread_particle(nb, wp.tid())
        k_i = stiffness[i]
        x_i = positions[i]
        ctx = solver_context(i, wp.vec3(0.0), k_i, velocities, masses, stiffness, walls, gradients, nb.h, grad_scale,
                             rest_density, wall_factor)
        dv = fluid_sum(nb, positions, i, x_i, wp.vec3(0.0), ctx)
        if wp.static(cfg.has_boundary):
            if k_i != 0.0:
                dv = wall_sum(nb, i, x_i, dv, ctx)
        velocities[i] = velocities[i] + dv
        totals[i] = totals[i] + k_i

    return correction_pass


@wp.kernel
def warm_start_stiffness(
    stiffness: wp.array(dtype=wp.float32),  # in: k_i of the first residual pass (> 0: compressed); out: warm k_i
    totals: wp.array(dtype=wp.float32),  # in: previous step's total; out: 0 (the correction pass adds the warm k_i)
    fraction: float,  # WARM_START_FRACTION
    dt: wp.array(dtype=wp.float32),  # (1,), s, this step's (the divergence solve passes dt_previous: ratio 1)
    dt_previous: wp.array(dtype=wp.float32),  # (1,), s
    active: wp.array(dtype=wp.int32),  # (1,)
    neighbour_counts: wp.array(dtype=wp.int32),  # (N,), as for the divergence solve's deficient neighbourhoods
    min_neighbours: int,
    residual_parts: wp.array(dtype=wp.int64),  # (RESIDUAL_PARTS,), out: 0 (the marking source pass added to them)
    iterations: wp.array(dtype=wp.int32),  # (1,), out: 0 (the solve's correction counter)
):
    """Warm start (2017 Sec. 4.3): k_i = fraction * K_i^prev * min(dt / dt_prev, 1) where the particle is compressed.
    The ratio carries the pressure over (K ~ p dt); it is capped at 1 because after a step clipped short to a frame's
    end K^prev also holds that step's compression-removing impulse, which does not scale with its length (see
    ``DFSPHSolver.step``, phase 8), so the warm start never applies more than ``fraction`` of the last impulse.
    Not for particles with a deficient neighbourhood (fewer than ``min_neighbours``): a splash particle whose few
    neighbours sit near the edge of the support has a huge alpha_i (1 / |grad W|^2), so last step's K_i carried to
    a step where it is nearer them kicks it by K_i |grad W_now| ~ v |grad W_now| / |grad W_then| (an isolated
    particle at 1.6 m/s towards a wall left at 53 m/s in the 2D dam break at a/40); its own solve, a single Jacobi
    update, removes just its approach velocity. Thread 0 also resets the solve's two counters (one launch fewer each
    than separate fills: graph nodes that cost as much as a small kernel on a GPU)."""
    i = wp.tid()
    part = i
    while part < RESIDUAL_PARTS:  # every part zeroed, by as many threads as there are (N may be below the parts)
        residual_parts[part] = wp.int64(0)
        part += stiffness.shape[0]
    if i == 0:
        iterations[0] = 0
    if active[0] == 0:  # a no-op step keeps the previous totals for the next step
        stiffness[i] = 0.0
        return
    k = float(0.0)
    ratio = float(1.0)
    if dt_previous[0] > 0.0:
        ratio = wp.min(dt[0] / dt_previous[0], 1.0)
    if stiffness[i] > 0.0 and neighbour_counts[i] >= min_neighbours:
        k = fraction * totals[i] * ratio
    stiffness[i] = k
    totals[i] = 0.0


def chebyshev_weights(spectral_radius: float, delay: int, count: int) -> list[float]:
    """omega_k of the Chebyshev semi-iterative method (Golub & Varga 1961; Wang 2015), for the corrections
    k = 1 .. count of one solve: 1 for the first ``delay`` (>= 1) plain Jacobi corrections, then
    omega = 2 / (2 - rho^2) and omega_{k+1} = 4 / (4 - rho^2 omega_k), rho = ``spectral_radius`` (the Jacobi
    iteration's, estimated). Entry n is the weight of correction n + 1 (n corrections done). All lie in [1, 2)."""
    rho2 = float(spectral_radius) ** 2
    weights = []
    omega = 1.0
    for k in range(1, count + 1):
        if k <= delay:
            omega = 1.0
        elif k == delay + 1:
            omega = 2.0 / (2.0 - rho2)
        else:
            omega = 4.0 / (4.0 - rho2 * omega)
        weights.append(omega)
    return weights


@wp.kernel
def chebyshev_stiffness(
    stiffness: wp.array(dtype=wp.float32),  # in: the signed Jacobi k_i of the residual pass; out: the accelerated one
    previous: wp.array(dtype=wp.float32),  # in/out: the accelerated k_i of the last correction, (N,)
    totals: wp.array(dtype=wp.float32),  # K_i, the stiffness applied so far in this solve, (N,)
    weights: wp.array(dtype=wp.float32),  # (max_iterations + 1,): omega of correction n + 1 (chebyshev_weights)
    iterations: wp.array(dtype=wp.int32),  # (1,), corrections done in this solve
    relaxation: float,  # gamma, the under-relaxation of the Jacobi update (Wang 2015)
):
    """The Chebyshev semi-iterative update (Golub & Varga 1961; Wang 2015) of the density solve's iterate K (the
    total stiffness; v* is affine in it, so the same update holds for v*):
    K_{k+1} = omega_{k+1} (gamma (K_hat_{k+1} - K_k) + K_k - K_{k-1}) + K_{k-1}, K_hat_{k+1} = K_k + k_i the Jacobi
    iterate, applied as its increment k'_i = K_{k+1} - K_k = omega gamma k_i + (omega - 1) k'_i(previous), which the
    correction pass then applies as it applies k_i. k_i is signed (the residual pass's signed update) and K is
    projected onto K_i >= 0 (k'_i >= -K_i): the projected iteration of the compressed particles, which can take back
    what the extrapolation overshoots, where the plain solve's one-sided update (Eq. 12's max(., 0)) cannot."""
    i = wp.tid()
    n = wp.min(iterations[0], weights.shape[0] - 1)
    omega = weights[n]
    accelerated = omega * relaxation * stiffness[i] + (omega - 1.0) * previous[i]
    accelerated = wp.max(accelerated, -totals[i])
    stiffness[i] = accelerated
    previous[i] = accelerated


@wp.kernel
def solver_condition(
    residual_parts: wp.array(dtype=wp.int64),  # (RESIDUAL_PARTS,), sum_i e_i in steps of eta / 2^20; read, zeroed
    particle_count: int,
    tolerance: wp.array(dtype=wp.float32),  # (1,), kg/m^3 (density; divergence: divided by dt_reference below)
    dt_reference: wp.array(dtype=wp.float32),  # (1,), s: eta = tolerance / dt_reference when per_time != 0
    per_time: int,
    increment: int,  # 1 after a correction pass, 0 for the check before the first
    min_iterations: int,
    max_iterations: wp.array(dtype=wp.int32),  # (1,)
    active: wp.array(dtype=wp.int32),  # (1,)
    iterations: wp.array(dtype=wp.int32),  # (1,), corrections done in this solve
    average_error: wp.array(dtype=wp.float32),  # (1,), out: mean_i e_i of the last residual pass (active steps)
    keep_going: wp.array(dtype=wp.int32),  # (1,), out: the loop condition
    last: wp.array(dtype=wp.int32),  # (1,), out when the solve ends: its corrections
    total: wp.array(dtype=wp.int32),  # (1,), accumulated since the start
    most: wp.array(dtype=wp.int32),  # (1,), the largest single solve since the start
):
    """Loop condition of Algs. 2-3: iterate while (mean error > eta or iterations < min) and iterations < max. When
    the solve ends on an active step, its iteration count goes into the statistics (a no-op step leaves them).
    Launched as one thread block: of ``CONDITION_THREADS`` threads on CUDA, of one on the CPU
    (``DFSPHSolver._solve``)."""
    _block, lane = wp.tid()
    # the block adds the parts (a tree in shared memory: the integer sum is exact in any order) and zeroes them; one
    # thread adding them 16 at a time took 0.023 ms per launch at 1e6 on an H100, the block 0.006 ms
    parts = wp.tile_load(residual_parts, shape=RESIDUAL_PARTS)
    residual_sum = wp.tile_extract(wp.tile_sum(parts), 0)
    wp.tile_store(residual_parts, wp.tile_zeros(shape=RESIDUAL_PARTS, dtype=wp.int64))
    if lane != 0:
        return
    n = iterations[0] + increment
    iterations[0] = n
    eta = residual_threshold(tolerance[0], dt_reference[0], per_time)
    average = float(wp.float64(residual_sum) * wp.float64(eta)
                    / (wp.float64(RESIDUAL_STEPS_PER_THRESHOLD) * wp.float64(particle_count)))
    if active[0] != 0:
        average_error[0] = average
    go = int(0)
    if active[0] != 0 and n < max_iterations[0]:
        if n < min_iterations or average > eta:
            go = 1
    keep_going[0] = go
    if active[0] != 0 and go == 0:
        last[0] = n
        total[0] = total[0] + n
        most[0] = wp.max(most[0], n)


#: the empty velocity bounds (``bound_velocities``' starting value): below every float32
NO_VELOCITY_BOUND = -3.0e38


@wp.kernel
def bound_velocities(
    velocities: wp.array(dtype=wp.vec3),  # m/s, (N,): v_n after the divergence solve
    bounds: wp.array(dtype=wp.float32),  # m/s, (6,), in/out: (max v_x, max v_y, max v_z, -min v_x, -min v_y, -min v_z)
):
    """Widens ``bounds`` to the box of the velocities: the largest component and the largest negated component on
    each axis. A maximum does not depend on the order of its terms, so the bounds are the same on every device, in
    any thread order and, reduced over the ranks (``GhostExchange.float_maxima``), whatever the ranks' layout. Most
    threads only read: one writes where its component exceeds the bound it read (a hot address serialises atomics)."""
    i = wp.tid()
    v = velocities[i]
    for c in range(3):
        if v[c] > bounds[c]:
            wp.atomic_max(bounds, c, v[c])
        if -v[c] > bounds[3 + c]:
            wp.atomic_max(bounds, 3 + c, -v[c])


@wp.kernel
def rest_limits(
    bounds: wp.array(dtype=wp.float32),  # m/s, (6,): from bound_velocities (over every rank); emptied here
    gravity: wp.array(dtype=wp.vec3),  # (1,), m/s^2
    h: float,  # m
    tolerance: float,  # kg/m^3, the solve's threshold in motion
    rest_tolerance: float,  # kg/m^3, at rest
    iterations: int,  # the iteration cap in motion
    rest_iterations: int,  # at rest
    threshold: wp.array(dtype=wp.float32),  # (1,), out: kg/m^3, this step's threshold
    cap: wp.array(dtype=wp.int32),  # (1,), out: this step's iteration cap
):
    """The constant-density solve's threshold and iteration cap of this step: the rest values while the fluid's
    velocities span at most twice the rest speed u_rest = REST_SPEED_FACTOR sqrt(|g| h) on every axis
    (``warpsph.terms.wall_hydrostatic``'s: particles each within u_rest of a common velocity), else the ones in
    motion. Relative velocities, so a fluid at rest in a uniformly moving frame is at rest. At rest the solve's own
    corrections, of order eta h / dt, are the only motion (docs/physics.md#fluid-at-rest)."""
    spread = 2.0 * REST_SPEED_FACTOR * wp.sqrt(wp.length(gravity[0]) * h)
    moving = int(0)
    for c in range(3):
        if bounds[c] + bounds[3 + c] > spread:
            moving = 1
        bounds[c] = NO_VELOCITY_BOUND
        bounds[3 + c] = NO_VELOCITY_BOUND
    if moving == 0:
        threshold[0] = rest_tolerance
        cap[0] = rest_iterations
    else:
        threshold[0] = tolerance
        cap[0] = iterations


@wp.kernel
def step_activity_clock(end_time: wp.array(dtype=wp.float64), time: wp.array(dtype=wp.float64),
                        active: wp.array(dtype=wp.int32)):
    """1 if the clocked step will advance time (the clock has not reached its end), else 0."""
    active[0] = wp.where(end_time[0] > time[0], 1, 0)


@wp.kernel
def step_activity_fixed(dt: wp.array(dtype=wp.float32), active: wp.array(dtype=wp.int32)):
    """1 if the fixed step dt (s) is positive, else 0."""
    active[0] = wp.where(dt[0] > 0.0, 1, 0)


@functools.cache
def make_nonpressure_kernel(cfg: SolverConfig):
    """a_i = g + external + the terms' accelerations (viscosity: Morris et al. 1997 Eq. 8 or Müller et al. 2003
    Eq. 14; Monaghan 1992 artificial viscosity with c0 the reference speed), walls as particles of density rho0 (the
    physical viscosity sees the walls' mirrored no-slip velocity of Adami et al. 2012 with ``wall_velocity=
    "adami2012"``); and |v|max, |a|max for the time step."""
    kf = cfg.kernel_functions()
    form = LoopForm.of(cfg)
    fluid_terms = _terms.fold(cfg.terms, "fluid_acceleration", kf)
    wall_terms = _terms.fold(cfg.terms, "wall_acceleration", kf)
    fill = context_filler(cfg, ("fluid_acceleration", "wall_acceleration"))
    attach = with_fields(cfg, ("fluid_acceleration", "wall_acceleration"))

    @wp.func(module="unique")
    def fluid_pair(a: wp.vec3, ctx: PairContext, j: int, x_ij: wp.vec3, r: float, slot: int) -> wp.vec3:
        """a (m/s^2) plus fluid neighbour j's terms (x_ij = x_i - x_j in m, r = |x_ij| < h)."""
        grad_w = ctx.grad_scale * wp.static(kf.grad_w)(x_ij, r, ctx.terms.h)
        return wp.static(fluid_terms)(a, ctx.terms, j, x_ij, r, grad_w, ctx.masses[j], ctx.terms.densities[j])

    @wp.func(module="unique")
    def wall_pair(a: wp.vec3, ctx: PairContext, k: int, x_ik: wp.vec3, r: float, slot: int) -> wp.vec3:
        """a (m/s^2) plus wall particle k's terms (mass Psi_k = rho0 V_k, density rho0; r = |x_ik| < h)."""
        grad_w = ctx.grad_scale * wp.static(kf.grad_w)(x_ik, r, ctx.terms.h)
        rest_density = ctx.terms.rest_density
        return wp.static(wall_terms)(a, ctx.terms, k, x_ik, r, grad_w, rest_density * ctx.wall_volumes[k],
                                     rest_density)

    @wp.func(module="unique")
    def moving_wall_pair(a: wp.vec3, ctx: MovingWallPairContext, k: int, x_ik: wp.vec3, r: float,
                         slot: int) -> wp.vec3:
        """``wall_pair`` of a moving wall particle: the terms see the fluid's velocity in its frame, v_i - v_k."""
        relative = ctx.pairs
        relative.terms.v_i = ctx.pairs.terms.v_i - ctx.wall_velocities[k]
        return wall_pair(a, relative, k, x_ik, r, slot)

    fluid_sum = fluid_neighbours(form, fluid_pair) if fluid_terms is not None else None
    wall_sum = (wall_neighbours(form, moving_wall_pair if cfg.moving_walls else wall_pair)
                if wall_terms is not None and cfg.has_boundary else None)

    @cfg.pass_kernel()
    def nonpressure_pass(
        nb: Neighbours,
        positions: wp.array(dtype=wp.vec3),  # m, (N,)
        velocities: wp.array(dtype=wp.vec3),  # m/s, (N,)
        masses: wp.array(dtype=wp.float32),  # kg, (N,)
        densities: wp.array(dtype=wp.float32),  # kg/m^3, (N,)
        walls: Walls,
        grad_scale: float,
        rest_density: float,  # kg/m^3
        coefficients: CoefficientArrays,  # (1,) arrays: gravity m/s^2, kinematic viscosity m^2/s, alpha, ...
        reference_speed: float,  # m/s, Model.speed_of_sound (the reference speed c0)
        external_accelerations: wp.array(dtype=wp.vec3),  # m/s^2, (N,) or empty
        accelerations: wp.array(dtype=wp.vec3),  # out, m/s^2, (N,)
        max_speed: wp.array(dtype=wp.float32),  # (1,), m/s, atomic max
        max_acceleration: wp.array(dtype=wp.float32),  # (1,), m/s^2, atomic max
        fields: TermFields,  # the terms' pre-pass fields (warpsph.terms.base)
    ):
        i = thread_particle(nb, wp.tid())
        x_i = positions[i]
        v_i = velocities[i]
        a = coefficients.gravity[0]
        if external_accelerations.shape[0] > 0:
            a += external_accelerations[i]
        if wp.static(fluid_sum is not None or wall_sum is not None):
            tc = attach(fill(v_i, densities[i], velocities, densities, walls, nb.h, reference_speed, rest_density,
                             coefficients, 0.0), i, fields)
            ctx = pair_context(tc, masses, walls, grad_scale)
            if wp.static(fluid_sum is not None):
                a = wp.static(fluid_sum)(nb, positions, i, x_i, a, ctx)
            if wp.static(wall_sum is not None and not cfg.moving_walls):
                a = wp.static(wall_sum)(nb, i, x_i, a, ctx)
            if wp.static(wall_sum is not None and cfg.moving_walls):
                moving = MovingWallPairContext()
                moving.pairs = ctx
                moving.wall_velocities = walls.motion_velocities
                a = wp.static(wall_sum)(nb, i, x_i, a, moving)
        accelerations[i] = a
        wp.atomic_max(max_speed, 0, criterion_magnitude(wp.length(v_i)))
        wp.atomic_max(max_acceleration, 0, criterion_magnitude(wp.length(a)))

    return nonpressure_pass


@wp.kernel
def predict_velocity(
    velocities: wp.array(dtype=wp.vec3),  # in/out, m/s, (N,)
    accelerations: wp.array(dtype=wp.vec3),  # m/s^2, (N,)
    dt: wp.array(dtype=wp.float32),  # (1,), s
):
    """Alg. 1: v* = v + dt a_nonpressure."""
    i = wp.tid()
    velocities[i] = velocities[i] + dt[0] * accelerations[i]


@wp.func
def solve_pressure(rho: float, total: float, dt: float) -> float:
    """p = rho^2 K / dt (Pa): the pressure whose wall and pair impulses over a step of ``dt`` (s) are those of a
    solve's stiffness total K (m^(dim+2) / (kg s), the velocity-level k_i summed), at density ``rho`` (kg/m^3)."""
    return rho * rho * total / dt


@functools.cache
def make_drift_kernel(cfg: SolverConfig):
    """x_{n+1} = x_n + dt v* (compensated, wrapped into the box on periodic axes), the counted safety clamp (the
    velocity into the wall is removed; a no-op on periodic axes, where the wrapped position already lies in the box),
    masses, ids and the summation density at x_n copied (so state_out holds no older value), p_i = rho_i^2 K_i / dt,
    and the step remembered for the warm start."""
    move = make_drift(cfg)

    @wp.kernel(module="unique")
    def drift(
        positions_in: wp.array(dtype=wp.vec3),  # m, (N,)
        masses_in: wp.array(dtype=wp.float32),  # kg, (N,)
        ids_in: wp.array(dtype=wp.int32),  # (N,)
        densities: wp.array(dtype=wp.float32),  # kg/m^3 at x_n, (N,)
        pressures_in: wp.array(dtype=wp.float32),  # Pa, (N,), kept on a no-op step
        totals: wp.array(dtype=wp.float32),  # K_i of the density solve, (N,)
        dt: wp.array(dtype=wp.float32),  # (1,), s
        domain_lower: wp.vec3,  # m
        domain_upper: wp.vec3,  # m
        velocities_out: wp.array(dtype=wp.vec3),  # in: v*, out: v_{n+1}, m/s, (N,)
        positions_out: wp.array(dtype=wp.vec3),
        masses_out: wp.array(dtype=wp.float32),
        ids_out: wp.array(dtype=wp.int32),
        pressures_out: wp.array(dtype=wp.float32),  # Pa
        dt_previous: wp.array(dtype=wp.float32),  # (1,), s, set to dt when dt > 0
        clamp_count: wp.array(dtype=wp.int32),  # (1,)
        densities_out: wp.array(dtype=wp.float32),  # kg/m^3, (N,): the summation density at x_n (x_{n+1}'s is
                                                    # computed at the next step's start)
        carries_in: wp.array(dtype=wp.vec3),  # m, (N,), State.position_carry of x_n (warpsph.sph.compensated)
        carries_out: wp.array(dtype=wp.vec3),  # m, (N,), that of x_{n+1}
    ):
        i = wp.tid()
        step = dt[0]
        v = velocities_out[i]
        x, carry, v = move(positions_in[i], step * v, carries_in[i], v, domain_lower, domain_upper, clamp_count)
        positions_out[i] = x
        carries_out[i] = carry
        velocities_out[i] = v
        masses_out[i] = masses_in[i]
        ids_out[i] = ids_in[i]
        densities_out[i] = densities[i]
        if step > 0.0:
            rho = densities[i]
            pressures_out[i] = solve_pressure(rho, totals[i], step)
            if i == 0:
                dt_previous[0] = step
        else:
            pressures_out[i] = pressures_in[i]

    return drift
