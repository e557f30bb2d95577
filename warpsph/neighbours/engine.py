"""The neighbour-loop engine: every SPH sum over neighbours is written once, as a pair function, and this module
emits the loops around it.

A pass (a solver kernel that sums over neighbours) writes only what one pair contributes:

    @wp.func
    def density_pair(rho: float, ctx: DensityContext, j: int, x_ij: wp.vec3, r: float, slot: int) -> float:
        return rho + ctx.masses[j] * W(r, h)

and calls the loop the engine makes for it, ``fluid_neighbours(form, density_pair)(nb, positions, i, x_i, rho, ctx)``.
The loop visits every fluid neighbour j != i with r = |x_ij| < h (x_ij = x_i - x_j in m, across the periodic faces
where the scene has periodic axes) and returns the accumulated value; ``slot`` is the pair's row in the per-step
neighbour list (for arrays stored per list entry, such as DFSPH's cached gradients), -1 for grid queries. The
accumulator ``acc`` and the context ``ctx`` may be of any Warp type (a float, a vector, a ``wp.struct``): the pair
function fixes them. So the loop forms below are written once for every pass of both solvers, and a later change of
how neighbours are found (another list layout, packed particle records, cell-block loops) is made here alone.

Loop forms, chosen at compile time by the ``LoopForm`` of a ``SolverConfig``:
- neighbour list (``SolverConfig.neighbour_list``): the step's stored pairs (``warpsph.neighbours.neighbour_list``),
  fluid entries in slots 0, 1, ... and wall entries in slots K-1, K-2, ...; an entry carries its periodic image;
- grid queries: ``wp.hash_grid_query`` at each periodic image x_i + s of the particle (``warpsph.neighbours.periodic``;
  one image without periodic axes), keeping the candidates within h.
Both visit the same pairs in the same order (the list is filled in the order the grid query visits), so every sum
gives the same bits in either form.

Three loops:
- ``fluid_neighbours``: fluid particle i's fluid neighbours;
- ``wall_neighbours``: fluid particle i's wall (boundary) particles;
- ``points_around``: the particles of a hash grid around any point x (a wall particle gathering from the fluid, a
  pressure probe), grid queries at the images x - s.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import warp as wp

from .neighbour_list import entry_functions, squared_radius_limit
from .periodic import PeriodicImages, image_count


@wp.struct
class Neighbours:
    """What the loops read besides the positions: the neighbour structures of one step.

    Attributes:
        fluid_grid: id of the ``wp.HashGrid`` built on the step's fluid positions (cell size >= h)
        wall_grid: id of the walls' ``wp.HashGrid`` (built once; 0 without walls)
        wall_positions: wp.array(vec3, (Nb,)), m, the wall particles (``Model.boundary_positions``)
        entries: wp.array2d(int32, (K, N)): the step's neighbour list, or (0, 0) without one
        fluid_counts: wp.array(int32, (N,)): fluid neighbours stored per particle, or empty
        wall_counts: wp.array(int32, (N,)): wall neighbours stored per particle, or empty
        h: float, m: the support radius (the loops keep r < h)
        h_squared: float, m^2: ``squared_radius_limit(h)``; the grid loops test r^2 < h_squared, the same pairs as
            r < h (and the same as the list's) without a square root for the candidates beyond h
        first: int, the launch's first thread: thread ``wp.tid()`` works on thread index ``first + wp.tid()`` (0
            but in the ranges of a launch split over CPU threads, ``warpsph.launches.Split``)
    """

    fluid_grid: wp.uint64
    wall_grid: wp.uint64
    wall_positions: wp.array(dtype=wp.vec3)
    entries: wp.array2d(dtype=wp.int32)
    fluid_counts: wp.array(dtype=wp.int32)
    wall_counts: wp.array(dtype=wp.int32)
    h: float
    h_squared: float
    first: int


@dataclass(frozen=True)
class LoopForm:
    """The compile-time choices of the loops: list or grid queries, walls or none, the periodic box."""

    listed: bool
    walls: bool
    periodic_axes: tuple[int, ...] = ()
    periodic_lower: tuple[float, float, float] = (0.0, 0.0, 0.0)
    periodic_upper: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @classmethod
    def of(cls, cfg) -> "LoopForm":
        """The form of ``cfg`` (a ``SolverConfig``)."""
        return cls(listed=bool(cfg.neighbour_list), walls=bool(cfg.has_boundary), periodic_axes=cfg.periodic_axes,
                   periodic_lower=cfg.periodic_lower, periodic_upper=cfg.periodic_upper)

    @property
    def periodic_lengths(self) -> tuple[float, float, float]:
        return tuple(self.periodic_upper[a] - self.periodic_lower[a] if a in self.periodic_axes else 0.0
                     for a in range(3))

    def grid_queries(self) -> "LoopForm":
        """The same form without the neighbour list (loops that always query the grids)."""
        return LoopForm(False, self.walls, self.periodic_axes, self.periodic_lower, self.periodic_upper)


def make_neighbours(fluid_grid, model, neighbour_list=None) -> Neighbours:
    """A ``Neighbours`` for ``model``'s walls, the fluid grid id ``fluid_grid`` and a ``NeighbourList`` (or None).
    Built once per grid and list and never changed afterwards (the CPU's replayed launches key it by identity)."""
    device = model.device
    nb = Neighbours()
    nb.fluid_grid = fluid_grid
    nb.wall_grid = model.boundary_grid.id if model.boundary_grid is not None else wp.uint64(0)
    nb.wall_positions = model.boundary_positions
    if neighbour_list is not None:
        nb.entries = neighbour_list.entries
        nb.fluid_counts = neighbour_list.fluid_counts
        nb.wall_counts = neighbour_list.wall_counts
    else:
        nb.entries = wp.zeros((0, 0), dtype=wp.int32, device=device)
        nb.fluid_counts = wp.zeros(0, dtype=wp.int32, device=device)
        nb.wall_counts = nb.fluid_counts
    nb.h = float(model.support_radius)
    nb.h_squared = squared_radius_limit(model.support_radius)
    nb.first = 0
    return nb


@wp.func
def thread_index(nb: Neighbours, tid: int) -> int:
    """The launch-wide index of thread ``tid`` (``wp.tid()``): ``nb.first + tid`` (a split launch's range starts at
    ``nb.first``)."""
    return nb.first + tid


@wp.func
def thread_particle(nb: Neighbours, tid: int) -> int:
    """The particle thread ``tid`` (``wp.tid()``) works on: threads run in the fluid grid's cell order, so that
    neighbouring threads read neighbouring particles (from ``nb.first`` on in a split launch's range)."""
    return wp.hash_grid_point_id(nb.fluid_grid, nb.first + tid)


@functools.cache
def fluid_neighbours(form: LoopForm, pair, paired: bool = False):
    """``loop(nb: Neighbours, positions: array(vec3), i: int, x_i: vec3, acc, ctx) -> acc``: ``acc = pair(acc, ctx, j,
    x_ij, r, slot)`` for every fluid neighbour j != i of particle i (at x_i, m; ``positions`` (N,) m are the points the
    fluid grid was built on) with r = |x_ij| < h.

    ``paired``: the list form loads two entries and their positions before it sums the first of them (the same
    pairs in the same order), so one pair's loads overlap the other's arithmetic. It pays for light pair functions
    (DFSPH's Jacobi passes: 10-15 % on an H200) and costs the heavy ones registers (WCSPH's passes: 13-15 % slower),
    docs/performance.md#other-measured-choices."""
    images = PeriodicImages.of(form)
    ef = entry_functions(form)

    @wp.func(module="unique")
    def for_each_fluid_neighbour(nb: Neighbours, positions: wp.array(dtype=wp.vec3), i: int, x_i: wp.vec3, acc: Any,
                                 ctx: Any):
        if wp.static(form.listed):
            count = nb.fluid_counts[i]
            done = int(0)  # entries summed two at a time; the rest (all, unless paired) one at a time below
            if wp.static(paired):
                for m in range(count // 2):
                    n = 2 * m
                    e = nb.entries[n, i]
                    e2 = nb.entries[n + 1, i]
                    j = wp.static(ef.index)(e)
                    j2 = wp.static(ef.index)(e2)
                    x_ij = wp.static(ef.query)(e, x_i) - positions[j]
                    x_ij2 = wp.static(ef.query)(e2, x_i) - positions[j2]
                    acc = pair(acc, ctx, j, x_ij, wp.length(x_ij), n)
                    acc = pair(acc, ctx, j2, x_ij2, wp.length(x_ij2), n + 1)
                done = count - count % 2
            for n in range(done, count):
                e = nb.entries[n, i]
                j = wp.static(ef.index)(e)
                x_ij = wp.static(ef.query)(e, x_i) - positions[j]
                acc = pair(acc, ctx, j, x_ij, wp.length(x_ij), n)
        else:
            for s in range(image_count(wp.static(images.count))):  # periodic images x_i + shift (one without)
                x_q = wp.static(images.query)(x_i, s, 1.0)
                if wp.static(images.reaches)(x_q, s, nb.h):
                    for j in wp.hash_grid_query(nb.fluid_grid, x_q, nb.h):
                        if j != i:
                            x_ij = x_q - positions[j]
                            r_squared = wp.dot(x_ij, x_ij)
                            if r_squared < nb.h_squared:
                                acc = pair(acc, ctx, j, x_ij, wp.sqrt(r_squared), -1)
        return acc

    return for_each_fluid_neighbour


@functools.cache
def wall_neighbours(form: LoopForm, pair, paired: bool = False):
    """``loop(nb: Neighbours, i: int, x_i: vec3, acc, ctx) -> acc``: ``acc = pair(acc, ctx, k, x_ik, r, slot)`` for
    every wall particle k within h of fluid particle i (x_ik = x_i - x_k in m, r = |x_ik| < h). Without walls in
    ``form`` the loop is empty (``acc`` unchanged). ``paired``: two list entries at a time, as ``fluid_neighbours``."""
    images = PeriodicImages.of(form)
    ef = entry_functions(form)

    @wp.func(module="unique")
    def for_each_wall_neighbour(nb: Neighbours, i: int, x_i: wp.vec3, acc: Any, ctx: Any):
        if wp.static(form.walls and form.listed):
            last = nb.entries.shape[0] - 1
            count = nb.wall_counts[i]
            done = int(0)  # as the fluid loop: pairs first where ``paired``, the rest one at a time
            if wp.static(paired):
                for m in range(count // 2):
                    n = last - 2 * m
                    e = nb.entries[n, i]
                    e2 = nb.entries[n - 1, i]
                    k = wp.static(ef.index)(e)
                    k2 = wp.static(ef.index)(e2)
                    x_ik = wp.static(ef.query)(e, x_i) - nb.wall_positions[k]
                    x_ik2 = wp.static(ef.query)(e2, x_i) - nb.wall_positions[k2]
                    acc = pair(acc, ctx, k, x_ik, wp.length(x_ik), n)
                    acc = pair(acc, ctx, k2, x_ik2, wp.length(x_ik2), n - 1)
                done = count - count % 2
            for n in range(done, count):
                e = nb.entries[last - n, i]
                k = wp.static(ef.index)(e)
                x_ik = wp.static(ef.query)(e, x_i) - nb.wall_positions[k]
                acc = pair(acc, ctx, k, x_ik, wp.length(x_ik), last - n)
        if wp.static(form.walls and not form.listed):
            for s in range(image_count(wp.static(images.count))):
                x_q = wp.static(images.query)(x_i, s, 1.0)
                if wp.static(images.reaches)(x_q, s, nb.h):
                    for k in wp.hash_grid_query(nb.wall_grid, x_q, nb.h):
                        x_ik = x_q - nb.wall_positions[k]
                        r_squared = wp.dot(x_ik, x_ik)
                        if r_squared < nb.h_squared:
                            acc = pair(acc, ctx, k, x_ik, wp.sqrt(r_squared), -1)
        return acc

    return for_each_wall_neighbour


@functools.cache
def points_around(form: LoopForm, pair):
    """``loop(grid: uint64, positions: array(vec3), x: vec3, h: float, acc, ctx) -> acc``: ``acc = pair(acc, ctx, f,
    x_xf, r, -1)`` for every point f of ``grid`` (built on ``positions``, m) within h (m) of the point x (m), across
    the periodic faces of ``form`` (queried at the images x - s): x_xf = x - x_f, r = |x_xf| < h. The form's list
    setting is ignored: this loop always queries the grid."""
    images = PeriodicImages.of(form)

    @wp.func(module="unique")
    def for_each_point_around(grid: wp.uint64, positions: wp.array(dtype=wp.vec3), x: wp.vec3, h: float, acc: Any,
                              ctx: Any):
        for s in range(image_count(wp.static(images.count))):
            x_q = wp.static(images.query)(x, s, -1.0)
            if wp.static(images.reaches)(x_q, s, h):
                for f in wp.hash_grid_query(grid, x_q, h):
                    x_xf = x_q - positions[f]  # x - x_f, the point's image where s != 0
                    r = wp.length(x_xf)
                    if r < h:
                        acc = pair(acc, ctx, f, x_xf, r, -1)
        return acc

    return for_each_point_around
