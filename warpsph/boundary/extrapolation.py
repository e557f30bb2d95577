"""Wall-particle values extrapolated from the fluid around them (Adami, Hu & Adams 2012), in two forms.

Wall particle k gets the Shepard averages, over the fluid particles f within the support radius h,
  p_k = max((sum_f p_f W_kf + g . sum_f rho_f (x_k - x_f) W_kf) / sum_f W_kf, 0)      (Adami et al. 2012, Eq. 27)
  v_k = -sum_f v_f W_kf / sum_f W_kf                                                 (Eqs. 22-23, walls at rest)
(0 with no fluid within h). Walls that move (``warpsph.boundary.moving``; wall particle k's own velocity v_w and
acceleration a_w) take the wall's acceleration into the hydrostatic term, g -> g - a_w (Adami et al. 2012, Eq. 27),
and the no-slip velocity 2 v_w - sum_f v_f W_kf / sum_f W_kf (Eq. 22), which is stored relative to v_w, as
v_w - sum_f v_f W_kf / sum_f W_kf: the pair terms see the fluid in the wall particle's frame. WCSPH uses both
(the wall pressure and, with physical viscosity and ``wall_velocity="adami2012"``, the no-slip velocity); DFSPH only
v_k. On periodic axes the walls see the fluid across the faces, and gravity's component along a periodic axis is
dropped (no hydrostatic gradient there).

* **scatter** (``make_scatter_kernel`` then ``make_finish_kernel``): launched over the fluid, each fluid particle
  adds its share to the sums of every wall particle within h with atomic adds, which the finish pass divides. It
  visits only walls that have fluid near them and reuses the fluid's neighbour list, so it is the cheaper form on the
  CPU, where walls outnumber the fluid (about 10:1 in a tank) and the threads of a launch run in order, so the sums
  are reproducible. On CUDA the order of the float atomic adds varies from run to run.
* **gather** (``make_gather_kernel``): launched over the wall particles, each sums its fluid neighbours from the
  fluid's hash grid in the grid's fixed order and divides, in one pass. No atomics: bitwise reproducible on every
  device, which a resumed run needs to reproduce the uninterrupted one on CUDA. With the neighbour list on, the
  wall particles that appear in no fluid particle's list (no fluid within h: p_k = 0, v_k = 0) are marked first
  (``NeighbourList.mark_listed_walls``) and skipped instead of walking their 27 cells for nothing.
  ``SolverConfig.wall_gather`` (``Numerics.wall_sums``) picks it.
* **fixed-point scatter** (``make_scatter_kernel(..., fixed_point=True)`` then ``make_fixed_point_finish_kernel``):
  the scatter with each share rounded to an integer number of steps (``FixedPointScales``: 2^-52 of 1/h^dim for
  the weight, 2^-48 of rho0 c0^2 / h^dim and 2^-50 of c0 / h^dim for the sums) and added to int64 sums. Integer
  adds give the same sum in any order, so it is bitwise reproducible on every device, as the gather is, with the
  scatter's short loops over the fluid's listed walls instead of a grid query per wall particle; the finish pass
  divides and zeroes the sums for the next step. Not differentiable: under a ``wp.Tape`` the gather runs in its place
  (``SolverConfig.wall_fixed_point``, ``Numerics.wall_sums="fixed_point"``).

The default is the fixed-point scatter on CUDA and the scatter on the CPU (docs/performance.md#wall-sums).

All forms sum the same pairs, so they agree to float32 rounding (tests/boundary/test_wall_extrapolation.py).
"""

from __future__ import annotations

import functools

import warp as wp

from ..launches import LaunchReplays, Split, recording_tape
from ..neighbours.engine import LoopForm, Neighbours, points_around, thread_index, thread_particle, wall_neighbours
from ..neighbours.periodic import PeriodicImages
from ..solver_config import SolverConfig


@wp.struct
class FluidShare:
    """What fluid particle i's shares of its wall particles' sums are made of (both scatters)."""

    p_i: float  # Pa
    rho_g: wp.vec3  # rho_i g, kg/m^2/s^2 (Pa/m)
    v_i: wp.vec3  # m/s (zero unless the wall velocity is extrapolated)
    h: float  # m
    rho_i: float  # kg/m^3 (moving walls: the hydrostatic term's rho_i (g - a_k))
    wall_accelerations: wp.array(dtype=wp.vec3)  # m/s^2, (Nb,): the walls' own (moving walls), or empty


@wp.struct
class ScatterContext:
    """Fluid particle i's shares and the float sums they are added to, as the scatter's pair function reads them."""

    share: FluidShare
    weight: wp.array(dtype=wp.float32)  # in/out, sum_f W_kf, 1/m^dim, (Nb,)
    pressure_sum: wp.array(dtype=wp.float32)  # in/out, Pa/m^dim, (Nb,)
    velocity_sum: wp.array(dtype=wp.vec3)  # in/out, m/s/m^dim, (Nb,)


@wp.struct
class GatherContext:
    """The fluid arrays a wall particle's gather reads."""

    densities: wp.array(dtype=wp.float32)  # kg/m^3, (N,)
    pressures: wp.array(dtype=wp.float32)  # Pa, (N,)
    velocities: wp.array(dtype=wp.vec3)  # m/s, (N,)
    g: wp.vec3  # m/s^2, the hydrostatic gravity
    h: float  # m


@wp.struct
class GatherSums:
    """The gather's running sums: sum_f W_kf (1/m^dim), sum_f (p_f + rho_f g . x_kf) W_kf (Pa/m^dim),
    sum_f v_f W_kf (m/s/m^dim)."""

    weight: float
    pressure_sum: float
    velocity_sum: wp.vec3


def hydrostatic_gravity_mask(cfg) -> wp.vec3:
    """1 on the axes where gravity sets up a hydrostatic pressure, 0 on periodic axes."""
    return PeriodicImages.of(cfg).gravity_mask


@functools.cache
def make_share_functions(cfg: SolverConfig, pressures: bool):
    """The two wp.funcs both scatters build their shares with:
    ``fluid_share(i, h, densities, pressures, velocities, gravity, wall_accelerations) -> FluidShare`` (fluid
    particle i's p_i, rho_i g with g masked on periodic axes, v_i with the adami2012 wall velocity, h in m), and
    ``pair_shares(share, k, x_ik, r) -> vec2``: (W_kf, (p_f + rho_f (g - a_k) . (x_k - x_f)) W_kf) for wall particle
    k (x_ik = x_i - x_k in m, r = |x_ik| < h; the second 0 with ``pressures=False``; a_k for moving walls)."""
    kf = cfg.kernel_functions()
    periodic = bool(cfg.periodic_axes)
    gravity_mask = hydrostatic_gravity_mask(cfg)
    mirrored_velocity = cfg.mirrored_wall_velocity
    moving = bool(cfg.moving_walls)

    @wp.func(module="unique")
    def fluid_share(i: int, h: float, densities: wp.array(dtype=wp.float32), pressures: wp.array(dtype=wp.float32),
                    velocities: wp.array(dtype=wp.vec3), gravity: wp.array(dtype=wp.vec3),
                    wall_accelerations: wp.array(dtype=wp.vec3)) -> FluidShare:
        g = gravity[0]
        if wp.static(periodic):
            g = wp.cw_mul(g, wp.static(gravity_mask))
        share = FluidShare()
        share.p_i = pressures[i]
        share.rho_g = densities[i] * g
        share.v_i = wp.vec3(0.0)
        if wp.static(mirrored_velocity):
            share.v_i = velocities[i]
        share.h = h
        share.rho_i = densities[i]
        share.wall_accelerations = wall_accelerations
        return share

    @wp.func(module="unique")
    def pair_shares(share: FluidShare, k: int, x_ik: wp.vec3, r: float) -> wp.vec2:
        w = wp.static(kf.w)(r, share.h)
        pressure_share = float(0.0)
        if wp.static(pressures):
            rho_g = share.rho_g
            if wp.static(moving):  # rho_i (g - a_k): the wall's acceleration in the hydrostatic term
                rho_g = rho_g - share.rho_i * share.wall_accelerations[k]
            pressure_share = (share.p_i + wp.dot(rho_g, -x_ik)) * w  # -x_ik = x_k - x_i, exactly
        return wp.vec2(w, pressure_share)

    return fluid_share, pair_shares


@functools.cache
def make_scatter_kernel(cfg: SolverConfig, pressures: bool = True, fixed_point: bool = False):
    """The scatter's first half, launched over the fluid: each fluid particle f adds W_kf, (p_f + rho_f g .
    (x_k - x_f)) W_kf and (adami2012 wall velocity) v_f W_kf to the three sums of every wall particle k within h.
    ``pressures=False`` leaves the pressure sum out (DFSPH needs only the wall velocity). ``fixed_point``: the shares
    are rounded to steps of ``FixedPointScales`` and added to int64 sums, the same in any order. Both forms build
    their shares with ``make_share_functions``."""
    if fixed_point:
        return _make_fixed_point_scatter_kernel(cfg, pressures)
    form = LoopForm.of(cfg)
    mirrored_velocity = cfg.mirrored_wall_velocity
    fluid_share, pair_shares = make_share_functions(cfg, pressures)

    @wp.func(module="unique")
    def scatter_pair(unused: int, ctx: ScatterContext, k: int, x_ik: wp.vec3, r: float, slot: int) -> int:
        """Fluid particle i's share of wall particle k's sums (x_ik = x_i - x_k in m, r = |x_ik| < h)."""
        shares = pair_shares(ctx.share, k, x_ik, r)
        wp.atomic_add(ctx.weight, k, shares[0])
        if wp.static(pressures):
            wp.atomic_add(ctx.pressure_sum, k, shares[1])
        if wp.static(mirrored_velocity):
            wp.atomic_add(ctx.velocity_sum, k, shares[0] * ctx.share.v_i)
        return unused

    walls_loop = wall_neighbours(form, scatter_pair)

    @cfg.pass_kernel()
    def wall_scatter(
        nb: Neighbours,
        positions: wp.array(dtype=wp.vec3),  # m, (N,)
        densities: wp.array(dtype=wp.float32),  # kg/m^3, (N,)
        pressures: wp.array(dtype=wp.float32),  # Pa, (N,)
        velocities: wp.array(dtype=wp.vec3),  # m/s, (N,)
        gravity: wp.array(dtype=wp.vec3),  # (1,), m/s^2
        wall_weight: wp.array(dtype=wp.float32),  # in/out, sum_f W_kf, 1/m^dim, (Nb,), zero on entry
        wall_pressure_sum: wp.array(dtype=wp.float32),  # in/out, Pa/m^dim, (Nb,), zero on entry
        wall_velocity_sum: wp.array(dtype=wp.vec3),  # in/out, m/s/m^dim, (Nb,), zero on entry
        wall_accelerations: wp.array(dtype=wp.vec3),  # m/s^2, (Nb,), the walls' own (moving walls), or empty
    ):
        i = thread_particle(nb, wp.tid())
        ctx = ScatterContext()
        ctx.share = fluid_share(i, nb.h, densities, pressures, velocities, gravity, wall_accelerations)
        ctx.weight = wall_weight
        ctx.pressure_sum = wall_pressure_sum
        ctx.velocity_sum = wall_velocity_sum
        walls_loop(nb, i, positions[i], int(0), ctx)

    return wall_scatter


@functools.cache
def make_finish_kernel(cfg: SolverConfig):
    """The scatter's second half: p_k = max(sum / weight, 0) and, with the adami2012 wall velocity, v_k = -v_sum /
    weight (moving walls: v_w,k - v_sum / weight, the no-slip velocity relative to the wall's own); 0 with no fluid
    within h. The sums are left as they are (the step zeroes them before the scatter), so that wp.Tape's backward
    replay of this kernel sees them."""
    mirrored_velocity = cfg.mirrored_wall_velocity
    moving = bool(cfg.moving_walls)

    @cfg.pass_kernel()
    def wall_finish(
        wall_weight: wp.array(dtype=wp.float32),  # in, sum_f W_kf, 1/m^dim, (Nb,)
        wall_pressure_sum: wp.array(dtype=wp.float32),  # in, Pa/m^dim, (Nb,)
        wall_velocity_sum: wp.array(dtype=wp.vec3),  # in, m/s/m^dim, (Nb,)
        boundary_pressures: wp.array(dtype=wp.float32),  # out, Pa, (Nb,)
        boundary_velocities: wp.array(dtype=wp.vec3),  # out, m/s, (Nb,) (adami2012 wall velocity only)
        wall_velocities: wp.array(dtype=wp.vec3),  # m/s, (Nb,), the walls' own (moving walls), or empty
    ):
        k = wp.tid()
        weight = wall_weight[k]
        p_k = float(0.0)
        v_k = wp.vec3(0.0)
        if weight > 0.0:
            p_k = wp.max(wall_pressure_sum[k] / weight, 0.0)
            if wp.static(mirrored_velocity):
                v_k = -wall_velocity_sum[k] / weight
                if wp.static(moving):
                    v_k = wall_velocities[k] + v_k
        boundary_pressures[k] = p_k
        if wp.static(mirrored_velocity):
            boundary_velocities[k] = v_k

    return wall_finish


#: the largest share (in steps) a fixed-point sum takes from one pair: 2^60, so that ~8 such shares still fit an int64
FIXED_POINT_SHARE_LIMIT = float(2**60)


@wp.struct
class FixedPointScales:
    """Steps per unit of the fixed-point wall sums: weight 2^52 h^dim (per 1/m^dim), pressure 2^48 h^dim / (rho0
    c0^2) (per Pa/m^dim), velocity 2^50 h^dim / c0 (per m/s/m^dim). A kernel value is at most a few / h^dim and a
    particle has at most ~100 neighbours, so the sums fit an int64 for pressures up to ~100 rho0 c0^2 and speeds up
    to ~25 c0 (beyond what the divergence guard lets a run reach); their resolution keeps the Shepard average of a
    wall particle at the edge of the fluid's support (weight ~1e-6 / h^dim) to about 1e-6 of its value (a pressure of
    0.005 rho0 c0^2, the hydrostatic one of a 1 m column at c0 = 20 m/s)."""

    weight: float
    pressure: float
    velocity: float


def fixed_point_scales(dim: int, h: float, rest_density: float, speed_of_sound: float) -> FixedPointScales:
    """The scales of a model: support radius h (m), rho0 (kg/m^3), c0 (m/s)."""
    scales = FixedPointScales()
    volume = float(h) ** int(dim)
    scales.weight = float(2**52) * volume
    scales.pressure = float(2**48) * volume / (float(rest_density) * float(speed_of_sound) ** 2)
    scales.velocity = float(2**50) * volume / float(speed_of_sound)
    return scales


@wp.func
def fixed_point_share(value: float, scale: float) -> wp.int64:
    """``value`` in steps of 1 / ``scale``, rounded to the nearest, within +-FIXED_POINT_SHARE_LIMIT."""
    steps = wp.clamp(value * scale, -FIXED_POINT_SHARE_LIMIT, FIXED_POINT_SHARE_LIMIT)
    return wp.int64(wp.round(steps))


@wp.struct
class FixedPointContext:
    """Fluid particle i's shares and the int64 sums they are added to, as the fixed-point scatter's pair function
    reads them."""

    share: FluidShare
    scales: FixedPointScales
    weight: wp.array(dtype=wp.int64)  # in/out, sum_f W_kf in steps, (Nb,)
    pressure_sum: wp.array(dtype=wp.int64)  # in/out, steps, (Nb,)
    velocity_sum: wp.array2d(dtype=wp.int64)  # in/out, steps, (Nb, 3)


@functools.cache
def _make_fixed_point_scatter_kernel(cfg: SolverConfig, pressures: bool):
    form = LoopForm.of(cfg)
    mirrored_velocity = cfg.mirrored_wall_velocity
    fluid_share, pair_shares = make_share_functions(cfg, pressures)

    @wp.func(module="unique")
    def scatter_pair(unused: int, ctx: FixedPointContext, k: int, x_ik: wp.vec3, r: float, slot: int) -> int:
        """Fluid particle i's share of wall particle k's sums, in steps (x_ik = x_i - x_k in m, r = |x_ik| < h)."""
        shares = pair_shares(ctx.share, k, x_ik, r)
        wp.atomic_add(ctx.weight, k, fixed_point_share(shares[0], ctx.scales.weight))
        if wp.static(pressures):
            wp.atomic_add(ctx.pressure_sum, k, fixed_point_share(shares[1], ctx.scales.pressure))
        if wp.static(mirrored_velocity):
            for axis in range(wp.static(3)):
                wp.atomic_add(ctx.velocity_sum, k, axis,
                              fixed_point_share(shares[0] * ctx.share.v_i[axis], ctx.scales.velocity))
        return unused

    walls_loop = wall_neighbours(form, scatter_pair)

    @cfg.pass_kernel(enable_backward=False)
    def wall_fixed_point_scatter(
        nb: Neighbours,
        positions: wp.array(dtype=wp.vec3),  # m, (N,)
        densities: wp.array(dtype=wp.float32),  # kg/m^3, (N,)
        pressures: wp.array(dtype=wp.float32),  # Pa, (N,)
        velocities: wp.array(dtype=wp.vec3),  # m/s, (N,)
        gravity: wp.array(dtype=wp.vec3),  # (1,), m/s^2
        scales: FixedPointScales,
        wall_weight: wp.array(dtype=wp.int64),  # in/out, steps, (Nb,), zero on entry
        wall_pressure_sum: wp.array(dtype=wp.int64),  # in/out, steps, (Nb,), zero on entry
        wall_velocity_sum: wp.array2d(dtype=wp.int64),  # in/out, steps, (Nb, 3), zero on entry
        wall_accelerations: wp.array(dtype=wp.vec3),  # m/s^2, (Nb,), the walls' own (moving walls), or empty
    ):
        i = thread_particle(nb, wp.tid())
        ctx = FixedPointContext()
        ctx.share = fluid_share(i, nb.h, densities, pressures, velocities, gravity, wall_accelerations)
        ctx.scales = scales
        ctx.weight = wall_weight
        ctx.pressure_sum = wall_pressure_sum
        ctx.velocity_sum = wall_velocity_sum
        walls_loop(nb, i, positions[i], int(0), ctx)

    return wall_fixed_point_scatter


@functools.cache
def make_fixed_point_finish_kernel(cfg: SolverConfig, pressures: bool = True):
    """The fixed-point scatter's second half, over the wall particles: p_k = max(sum / weight, 0) and v_k as
    ``make_finish_kernel``'s, from the int64 sums, which it then zeroes for the next step's scatter. A wall particle
    with no fluid within h (weight 0) gets 0 and leaves its zero sums unwritten."""
    mirrored_velocity = cfg.mirrored_wall_velocity
    moving = bool(cfg.moving_walls)
    with_pressures = bool(pressures)

    @wp.kernel(module="unique", enable_backward=False)
    def wall_fixed_point_finish(
        scales: FixedPointScales,
        wall_weight: wp.array(dtype=wp.int64),  # in/out (zeroed), steps, (Nb,)
        wall_pressure_sum: wp.array(dtype=wp.int64),  # in/out (zeroed), steps, (Nb,)
        wall_velocity_sum: wp.array2d(dtype=wp.int64),  # in/out (zeroed), steps, (Nb, 3)
        boundary_pressures: wp.array(dtype=wp.float32),  # out, Pa, (Nb,) (with pressures only)
        boundary_velocities: wp.array(dtype=wp.vec3),  # out, m/s, (Nb,) (adami2012 wall velocity only)
        wall_velocities: wp.array(dtype=wp.vec3),  # m/s, (Nb,), the walls' own (moving walls), or empty
    ):
        k = wp.tid()
        steps = wall_weight[k]
        p_k = float(0.0)
        v_k = wp.vec3(0.0)
        if steps > wp.int64(0):
            # the quotients in float64: the sums hold up to ~56 significant bits
            weight = wp.float64(steps) / wp.float64(scales.weight)
            if wp.static(with_pressures):
                p_k = wp.max(float(wp.float64(wall_pressure_sum[k]) / wp.float64(scales.pressure) / weight), 0.0)
                wall_pressure_sum[k] = wp.int64(0)
            if wp.static(mirrored_velocity):
                for axis in range(wp.static(3)):
                    v_k[axis] = -float(wp.float64(wall_velocity_sum[k, axis]) / wp.float64(scales.velocity) / weight)
                    wall_velocity_sum[k, axis] = wp.int64(0)
                if wp.static(moving):
                    v_k = wall_velocities[k] + v_k
            wall_weight[k] = wp.int64(0)
        if wp.static(with_pressures):
            boundary_pressures[k] = p_k
        if wp.static(mirrored_velocity):
            boundary_velocities[k] = v_k

    return wall_fixed_point_finish


@functools.cache
def make_gather_kernel(cfg: SolverConfig, pressures: bool = True):
    """The gather form (module docstring): one thread per wall particle k sums W_kf, (p_f + rho_f g . (x_k - x_f))
    W_kf and v_f W_kf over the fluid particles f within h, and writes p_k and v_k. No atomics, so every device
    reproduces it bitwise; differentiable under wp.Tape (it only reads the fluid arrays). ``pressures=False`` (DFSPH)
    leaves ``boundary_pressures`` untouched."""
    kf = cfg.kernel_functions()
    form = LoopForm.of(cfg)
    periodic = bool(cfg.periodic_axes)
    gravity_mask = hydrostatic_gravity_mask(cfg)
    mirrored_velocity = cfg.mirrored_wall_velocity
    moving = bool(cfg.moving_walls)
    with_pressures = bool(pressures)  # the kernel's argument ``pressures`` shadows the name inside it

    @wp.func(module="unique")
    def gather_pair(sums: GatherSums, ctx: GatherContext, f: int, x_kf: wp.vec3, r: float, slot: int) -> GatherSums:
        """Fluid particle f's share (x_kf = x_k - x_f, its image where periodic; r = |x_kf| < h)."""
        w = wp.static(kf.w)(r, ctx.h)
        sums.weight += w
        if wp.static(with_pressures):
            sums.pressure_sum += (ctx.pressures[f] + wp.dot(ctx.densities[f] * ctx.g, x_kf)) * w
        if wp.static(mirrored_velocity):
            sums.velocity_sum += w * ctx.velocities[f]
        return sums

    fluid_around = points_around(form, gather_pair)

    @cfg.pass_kernel()
    def wall_gather(
        nb: Neighbours,
        positions: wp.array(dtype=wp.vec3),  # m, (N,), the points the fluid grid was built on
        densities: wp.array(dtype=wp.float32),  # kg/m^3, (N,)
        pressures: wp.array(dtype=wp.float32),  # Pa, (N,)
        velocities: wp.array(dtype=wp.vec3),  # m/s, (N,)
        gravity: wp.array(dtype=wp.vec3),  # (1,), m/s^2
        boundary_pressures: wp.array(dtype=wp.float32),  # out, Pa, (Nb,) (with pressures only)
        boundary_velocities: wp.array(dtype=wp.vec3),  # out, m/s, (Nb,) (mirrored wall velocity only)
        listed: wp.array(dtype=wp.int32),  # (Nb,): 1 where the fluid's neighbour list has the wall; or empty (all)
        wall_velocities: wp.array(dtype=wp.vec3),  # m/s, (Nb,), the walls' own (moving walls), or empty
        wall_accelerations: wp.array(dtype=wp.vec3),  # m/s^2, (Nb,), the walls' own (moving walls), or empty
    ):
        k = thread_index(nb, wp.tid())  # the wall particle (nb.first: a split launch's range)
        if listed.shape[0] > 0:
            if listed[k] == 0:  # no fluid within h: the sums below would be zero
                if wp.static(with_pressures):
                    boundary_pressures[k] = 0.0
                if wp.static(mirrored_velocity):
                    boundary_velocities[k] = wp.vec3(0.0)
                return
        g = gravity[0]
        if wp.static(periodic):
            g = wp.cw_mul(g, wp.static(gravity_mask))
        if wp.static(moving):  # the wall's acceleration in the hydrostatic term: g - a_k
            g = g - wall_accelerations[k]
        ctx = GatherContext()
        ctx.densities = densities
        ctx.pressures = pressures
        ctx.velocities = velocities
        ctx.g = g
        ctx.h = nb.h
        sums = GatherSums()
        sums.weight = 0.0
        sums.pressure_sum = 0.0
        sums.velocity_sum = wp.vec3(0.0)
        sums = fluid_around(nb.fluid_grid, positions, nb.wall_positions[k], nb.h, sums, ctx)
        weight = sums.weight
        p_k = float(0.0)
        v_k = wp.vec3(0.0)
        if weight > 0.0:
            p_k = wp.max(sums.pressure_sum / weight, 0.0)
            v_k = -sums.velocity_sum / weight
            if wp.static(moving):  # relative to the wall's own velocity
                v_k = wall_velocities[k] + v_k
        if wp.static(with_pressures):
            boundary_pressures[k] = p_k
        if wp.static(mirrored_velocity):
            boundary_velocities[k] = v_k

    return wall_gather


#: how the gather splits over CPU threads (``warpsph.launches.Split``): by its ``Neighbours``, over the wall particles;
#: it has no atomics. The scatter's float atomic adds are not split: their order sets the sums' rounding
GATHER_SPLIT = Split(first="nb")


class WallExtrapolation:
    """Launches the wall extrapolation of one solver in the form its ``SolverConfig`` picks (``wall_gather``,
    ``wall_fixed_point``, else the scatter).

    ``pressures``: compute p_k (WCSPH) or only v_k (DFSPH). The scatter needs three sum arrays per wall particle
    (``weight``, ``pressure_sum``, ``velocity_sum``: 1/m^dim, Pa/m^dim, m/s/m^dim, (Nb,)), which it zeroes first; the
    gather and the fixed-point scatter ignore them (the latter keeps its own int64 sums, in steps of
    ``fixed_point_scales(reference)``: ``reference`` = (dim, h in m, rho0 in kg/m^3, c0 in m/s), needed for that
    form). ``motion``: the model's ``MovingWalls`` (their velocities and accelerations enter), or None.
    ``threads``: the host threads the gather splits over on the CPU (``Numerics.cpu_threads``); the scatters run on
    one."""

    def __init__(self, cfg: SolverConfig, boundary_count: int, device, pressures: bool = True, motion=None,
                 threads: int = 1, reference: tuple | None = None):
        self.boundary_count = int(boundary_count)
        self.device = device
        if motion is not None:
            self._wall_velocities, self._wall_accelerations = motion.velocities, motion.accelerations
        else:
            self._wall_velocities = self._wall_accelerations = wp.zeros(0, dtype=wp.vec3, device=device)
        self.pressures = bool(pressures)
        self.mirrored_velocity = cfg.mirrored_wall_velocity
        self.gather = bool(cfg.wall_gather)
        self.fixed_point = bool(cfg.wall_fixed_point) and not self.gather
        self._launches = LaunchReplays(device, threads=threads)  # replayed from records on the CPU (warpsph.launches)
        # the gather: the form itself, or the fixed-point scatter's stand-in under a tape
        self._gather_kernel = make_gather_kernel(cfg, self.pressures) if self.gather or self.fixed_point else None
        # with the list: the wall particles some fluid particle lists (int32, (Nb,)); the others are skipped
        self._no_listed = wp.zeros(0, dtype=wp.int32, device=device)  # empty: gather every wall particle
        self._listed = self._no_listed
        if self.gather and cfg.neighbour_list:
            self._listed = wp.zeros(self.boundary_count, dtype=wp.int32, device=device)
        if self.fixed_point:
            if reference is None:
                raise ValueError("WallExtrapolation: the fixed-point scatter needs reference=(dim, h, rho0, c0)")
            self._scales = fixed_point_scales(*reference)
            nb = self.boundary_count
            self._fixed_sums = (wp.zeros(nb, dtype=wp.int64, device=device),
                                wp.zeros(nb if self.pressures else 0, dtype=wp.int64, device=device),
                                wp.zeros((nb if self.mirrored_velocity else 0, 3), dtype=wp.int64, device=device))
            self._scatter_kernel = make_scatter_kernel(cfg, self.pressures, fixed_point=True)
            self._finish_kernel = make_fixed_point_finish_kernel(cfg, self.pressures)
        elif not self.gather:
            self._scatter_kernel = make_scatter_kernel(cfg, self.pressures)
            self._finish_kernel = make_finish_kernel(cfg)

    def launch(self, nb: Neighbours, neighbour_list, positions, densities, pressures, velocities, gravity, sums,
               boundary_pressures, boundary_velocities) -> None:
        """Fills ``boundary_pressures`` (Pa, (Nb,); with ``pressures``) and ``boundary_velocities`` (m/s, (Nb,);
        mirrored wall velocity only) from the fluid state (positions m, densities kg/m^3, pressures Pa, velocities
        m/s, all (N,)) on the step's neighbours ``nb`` (and its ``NeighbourList``, or None). ``sums`` = (weight,
        pressure_sum, velocity_sum), the scatter's."""
        n = positions.shape[0]
        taped = recording_tape() is not None
        if self.gather or (self.fixed_point and taped):
            listed = self._listed
            if taped:
                # one marking array serves every step, so a tape's backward pass would read the last step's
                # marks: under a tape every wall particle is gathered (the same values: unlisted ones sum nothing)
                listed = self._no_listed
            elif listed.shape[0] > 0:
                neighbour_list.mark_listed_walls(listed)
            self._launches.launch(self._gather_kernel, self.boundary_count,
                                  [nb, positions, densities, pressures, velocities, gravity, boundary_pressures,
                                   boundary_velocities, listed, self._wall_velocities, self._wall_accelerations],
                                  split=GATHER_SPLIT)
            return
        if self.fixed_point:  # the sums are zero here: the finish pass zeroes what it read
            weight, pressure_sum, velocity_sum = self._fixed_sums
            self._launches.launch(self._scatter_kernel, n,
                                  [nb, positions, densities, pressures, velocities, gravity, self._scales, weight,
                                   pressure_sum, velocity_sum, self._wall_accelerations], taped=False)
            self._launches.launch(self._finish_kernel, self.boundary_count,
                                  [self._scales, weight, pressure_sum, velocity_sum, boundary_pressures,
                                   boundary_velocities, self._wall_velocities], taped=False)
            return
        weight, pressure_sum, velocity_sum = sums
        weight.zero_()
        if self.pressures:
            pressure_sum.zero_()
        if self.mirrored_velocity:
            velocity_sum.zero_()
        self._launches.launch(self._scatter_kernel, n,
                              [nb, positions, densities, pressures, velocities, gravity, weight, pressure_sum,
                               velocity_sum, self._wall_accelerations])
        self._launches.launch(self._finish_kernel, self.boundary_count,
                              [weight, pressure_sum, velocity_sum, boundary_pressures, boundary_velocities,
                               self._wall_velocities])
