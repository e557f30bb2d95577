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
  ``SolverConfig.wall_gather`` (``Numerics.wall_sums``) picks it; the default is the gather on CUDA and the scatter
  on the CPU.

Both sum the same pairs, so they agree to float32 rounding (tests/boundary/test_wall_extrapolation.py).
"""

from __future__ import annotations

import functools

import warp as wp

from ..launches import LaunchReplays, Split, recording_tape
from ..neighbours.engine import LoopForm, Neighbours, points_around, thread_index, thread_particle, wall_neighbours
from ..neighbours.periodic import PeriodicImages
from ..solver_config import SolverConfig


@wp.struct
class ScatterContext:
    """Fluid particle i's shares, as the scatter's pair function reads them."""

    p_i: float  # Pa
    rho_g: wp.vec3  # rho_i g, kg/m^2/s^2 (Pa/m)
    v_i: wp.vec3  # m/s (zero unless the wall velocity is extrapolated)
    h: float  # m
    rho_i: float  # kg/m^3 (moving walls: the hydrostatic term's rho_i (g - a_k))
    wall_accelerations: wp.array(dtype=wp.vec3)  # m/s^2, (Nb,): the walls' own (moving walls), or empty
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
def make_scatter_kernel(cfg: SolverConfig, pressures: bool = True):
    """The scatter's first half, launched over the fluid: each fluid particle f adds W_kf, (p_f + rho_f g .
    (x_k - x_f)) W_kf and (adami2012 wall velocity) v_f W_kf to the three sums of every wall particle k within h.
    ``pressures=False`` leaves the pressure sum out (DFSPH needs only the wall velocity)."""
    kf = cfg.kernel_functions()
    form = LoopForm.of(cfg)
    periodic = bool(cfg.periodic_axes)
    gravity_mask = hydrostatic_gravity_mask(cfg)
    mirrored_velocity = cfg.mirrored_wall_velocity
    moving = bool(cfg.moving_walls)

    @wp.func(module="unique")
    def scatter_pair(unused: int, ctx: ScatterContext, k: int, x_ik: wp.vec3, r: float, slot: int) -> int:
        """Fluid particle i's share of wall particle k's sums (x_ik = x_i - x_k in m, r = |x_ik| < h)."""
        x_kq = -x_ik  # x_k - x_i, exactly
        w = wp.static(kf.w)(r, ctx.h)
        wp.atomic_add(ctx.weight, k, w)
        if wp.static(pressures):
            rho_g = ctx.rho_g
            if wp.static(moving):  # rho_i (g - a_k): the wall's acceleration in the hydrostatic term
                rho_g = rho_g - ctx.rho_i * ctx.wall_accelerations[k]
            wp.atomic_add(ctx.pressure_sum, k, (ctx.p_i + wp.dot(rho_g, x_kq)) * w)
        if wp.static(mirrored_velocity):
            wp.atomic_add(ctx.velocity_sum, k, w * ctx.v_i)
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
        g = gravity[0]
        if wp.static(periodic):
            g = wp.cw_mul(g, wp.static(gravity_mask))
        ctx = ScatterContext()
        ctx.p_i = pressures[i]
        ctx.rho_g = densities[i] * g
        ctx.v_i = wp.vec3(0.0)
        if wp.static(mirrored_velocity):
            ctx.v_i = velocities[i]
        ctx.h = nb.h
        ctx.rho_i = densities[i]
        ctx.wall_accelerations = wall_accelerations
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
    """Launches the wall extrapolation of one solver in the form its ``SolverConfig.wall_gather`` picks.

    ``pressures``: compute p_k (WCSPH) or only v_k (DFSPH). The scatter needs three sum arrays per wall particle
    (``weight``, ``pressure_sum``, ``velocity_sum``: 1/m^dim, Pa/m^dim, m/s/m^dim, (Nb,)), which it zeroes first; the
    gather ignores them. ``motion``: the model's ``MovingWalls`` (their velocities and accelerations enter), or None.
    ``threads``: the host threads the gather splits over on the CPU (``Numerics.cpu_threads``); the scatter runs on
    one."""

    def __init__(self, cfg: SolverConfig, boundary_count: int, device, pressures: bool = True, motion=None,
                 threads: int = 1):
        self.boundary_count = int(boundary_count)
        self.device = device
        if motion is not None:
            self._wall_velocities, self._wall_accelerations = motion.velocities, motion.accelerations
        else:
            self._wall_velocities = self._wall_accelerations = wp.zeros(0, dtype=wp.vec3, device=device)
        self.pressures = bool(pressures)
        self.mirrored_velocity = cfg.mirrored_wall_velocity
        self.gather = bool(cfg.wall_gather)
        self._launches = LaunchReplays(device, threads=threads)  # replayed from records on the CPU (warpsph.launches)
        if self.gather:
            self._gather_kernel = make_gather_kernel(cfg, self.pressures)
            # with the list: the wall particles some fluid particle lists (int32, (Nb,)); the others are skipped
            self._no_listed = wp.zeros(0, dtype=wp.int32, device=device)  # empty: gather every wall particle
            self._listed = self._no_listed
            if cfg.neighbour_list:
                self._listed = wp.zeros(self.boundary_count, dtype=wp.int32, device=device)
        else:
            self._scatter_kernel = make_scatter_kernel(cfg, self.pressures)
            self._finish_kernel = make_finish_kernel(cfg)

    def launch(self, nb: Neighbours, neighbour_list, positions, densities, pressures, velocities, gravity, sums,
               boundary_pressures, boundary_velocities) -> None:
        """Fills ``boundary_pressures`` (Pa, (Nb,); with ``pressures``) and ``boundary_velocities`` (m/s, (Nb,);
        mirrored wall velocity only) from the fluid state (positions m, densities kg/m^3, pressures Pa, velocities
        m/s, all (N,)) on the step's neighbours ``nb`` (and its ``NeighbourList``, or None). ``sums`` = (weight,
        pressure_sum, velocity_sum), the scatter's."""
        n = positions.shape[0]
        if self.gather:
            listed = self._listed
            if recording_tape() is not None:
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
