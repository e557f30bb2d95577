"""The neighbour-list build one grid cell at a time: the CPU's form of the list pass.

The list pass (``warpsph.neighbours.neighbour_list``) gives each fluid particle one thread that scans the 3^3 cells
around it, so the particles of one cell read the same candidates once each. Here one thread takes a cell and up to
``CELL_GROUP`` of its particles at a time, loads each candidate of the cells around them once and tests it against
all of them. Each particle keeps its own query range (the cells its own thread would scan) and its own counters, and
the candidates come in the same order (cells x fastest, then y, then z; within a cell in the grid's sorted order), so
the lists are those of the particle pass entry for entry, periodic images and wall entries included.

Measured (``docs/performance.md``, neighbour list): on the CPU the build takes 0.58x the particle pass's time for
the column at rest and 0.81-0.91x in the developed flow (cells less full, the skin's wider reach); on CUDA it is 2-7x
slower than the particle pass (one thread per cell leaves too few threads, each with a long serial loop), so CUDA
keeps the particle pass.
"""

from __future__ import annotations

import functools

import warp as wp

from .hash_cells import grid_cell_end, grid_cell_start, near_walls, query_cells, wrap_cell
from .periodic import PeriodicImages, image_count

#: particles of one cell handled together by one thread (more in a cell: the next group rescans the cells around).
#: CPU, 3D dam break of 8.2k particles after 0.15 s, build time over the particle pass's (medians of 6 interleaved
#: pairs): 4: 0.81 (list radius h) and 0.91 (1.1 h, the CPU's Verlet skin); 8: 0.82 and 0.94; 16: 0.94 and 1.22
CELL_GROUP = 4

_Group = wp.types.vector(length=CELL_GROUP, dtype=wp.int32)  # one int per particle of the group
_GroupPositions = wp.types.matrix(shape=(CELL_GROUP, 3), dtype=wp.float32)  # m, one row per particle
_GroupCounts = wp.types.matrix(shape=(2, CELL_GROUP), dtype=wp.int32)  # rows: found, stored


@wp.func
def group_position(xs: _GroupPositions, g: int) -> wp.vec3:
    """Row g of ``xs`` as a vec3 (m)."""
    return wp.vec3(xs[g, 0], xs[g, 1], xs[g, 2])


@wp.func
def scan_cells(grid: wp.uint64, sorted_positions: wp.array(dtype=wp.vec3), nx: int, ny: int, nz: int,
               xs: _GroupPositions, ids: _Group, active: _Group, first: int, count: int, h: float, h_squared: float,
               skip_self: int, entries: wp.array2d(dtype=wp.int32), counts: _GroupCounts, other: _Group,
               from_back: int, images: int, s: int) -> _GroupCounts:
    """For each active particle g < ``count`` of the group (sorted indices first + g, query points ``xs`` in m, ids
    ``ids``), appends every point of ``grid`` within h (m; r^2 < ``h_squared``) to its list exactly as ``scan_grid``
    does for one particle (its own query cells, the same order, the entry point_id * images + s, fluid slots counting
    up or walls from the back while stored + other < K, the particle itself left out where ``skip_self``).
    ``counts`` holds each particle's (found, stored) so far; returns them updated."""
    capacity = entries.shape[0]
    x0 = _Group()
    x1 = _Group()
    y0 = _Group()
    y1 = _Group()
    z0 = _Group()
    z1 = _Group()
    found = _Group()
    stored = _Group()
    big = int(1 << 30)
    ux0 = big
    ux1 = -big
    uy0 = big
    uy1 = -big
    uz0 = big
    uz1 = -big
    for g in range(wp.static(CELL_GROUP)):
        found[g] = counts[0, g]
        stored[g] = counts[1, g]
        if g < count and active[g] != 0:  # the cells the particle's own scan visits (virtual coordinates)
            first_cell, last_cell = query_cells(grid, group_position(xs, g), h, nx, ny, nz)
            x0[g] = first_cell[0]
            x1[g] = last_cell[0]
            y0[g] = first_cell[1]
            y1[g] = last_cell[1]
            z0[g] = first_cell[2]
            z1[g] = last_cell[2]
            ux0 = wp.min(ux0, x0[g])
            ux1 = wp.max(ux1, x1[g])
            uy0 = wp.min(uy0, y0[g])
            uy1 = wp.max(uy1, y1[g])
            uz0 = wp.min(uz0, z0[g])
            uz1 = wp.max(uz1, z1[g])
    for z in range(uz0, uz1 + 1):
        pz = wrap_cell(z, nz)
        for y in range(uy0, uy1 + 1):
            row = (pz * ny + wrap_cell(y, ny)) * nx
            for x in range(ux0, ux1 + 1):
                cell = row + wrap_cell(x, nx)
                lo = grid_cell_start(grid, cell)
                hi = grid_cell_end(grid, cell)
                if hi > lo:
                    use = _Group()  # the particles whose own scan visits this cell
                    for g in range(wp.static(CELL_GROUP)):
                        if g < count and active[g] != 0:
                            if x >= x0[g] and x <= x1[g] and y >= y0[g] and y <= y1[g] and z >= z0[g] and z <= z1[g]:
                                use[g] = 1
                    for k in range(lo, hi):
                        p = sorted_positions[k]  # loaded once for the whole group
                        for g in range(wp.static(CELL_GROUP)):
                            if use[g] != 0 and (skip_self == 0 or k != first + g):
                                d = group_position(xs, g) - p
                                if wp.dot(d, d) < h_squared:
                                    if stored[g] + other[g] < capacity:
                                        e = wp.hash_grid_point_id(grid, k) * images + s
                                        if from_back != 0:
                                            entries[capacity - 1 - stored[g], ids[g]] = e
                                        else:
                                            entries[stored[g], ids[g]] = e
                                        stored[g] = stored[g] + 1
                                    found[g] = found[g] + 1
    out = _GroupCounts()
    for g in range(wp.static(CELL_GROUP)):
        out[0, g] = found[g]
        out[1, g] = stored[g]
    return out


@functools.cache
def make_cell_build_kernel(cfg):
    """The list pass one thread per cell of the fluid grid: the arguments of ``make_build_kernel``'s kernel, with
    ``first`` the launch's first cell and one thread per cell (nx ny nz)."""
    pim = PeriodicImages.of(cfg)
    images = pim.count

    @wp.kernel(module="unique", enable_backward=False)
    def build_neighbour_list_by_cell(
        fluid_grid: wp.uint64,
        sorted_positions: wp.array(dtype=wp.vec3),  # m, (N,), fluid positions in the grid's order
        boundary_grid: wp.uint64,
        sorted_boundary_positions: wp.array(dtype=wp.vec3),  # m, (Nb,), wall positions in their grid's order
        nx: int,
        ny: int,
        nz: int,  # cells per axis of both grids
        h: float,  # list radius, m
        h_squared: float,  # m^2, squared_radius_limit(h)
        wall_cells: wp.array(dtype=wp.uint8),  # (nx ny nz,): 1 where a scan can reach a wall (wall_cell_flags)
        entries: wp.array2d(dtype=wp.int32),  # out, (K, N)
        fluid_counts: wp.array(dtype=wp.int32),  # out, (N,)
        wall_counts: wp.array(dtype=wp.int32),  # out, (N,)
        overflow: wp.array(dtype=wp.int32),  # (1,), atomic max of the counts that did not fit
        gate: wp.array(dtype=wp.float32),  # (1,): the pass does nothing unless gate[0] > gate_limit (or is NaN)
        gate_limit: float,
        reference_positions: wp.array(dtype=wp.vec3),  # out, m, (N,) or empty: x at this build (Verlet list)
        builds: wp.array(dtype=wp.int32),  # (1,), counts the builds done
        first: int,  # the launch's first cell (0; a range's start in a split launch, warpsph.launches)
    ):
        if gate[0] <= gate_limit:
            return
        cell = first + wp.tid()
        if cell == 0:
            builds[0] = builds[0] + 1
        start = grid_cell_start(fluid_grid, cell)
        end = grid_cell_end(fluid_grid, cell)
        capacity = entries.shape[0]
        for group_start in range(start, end, wp.static(CELL_GROUP)):
            count = wp.min(wp.static(CELL_GROUP), end - group_start)
            xs = _GroupPositions()
            ids = _Group()
            for g in range(wp.static(CELL_GROUP)):
                if g < count:
                    x_g = sorted_positions[group_start + g]
                    xs[g] = x_g
                    ids[g] = wp.hash_grid_point_id(fluid_grid, group_start + g)
                    if reference_positions.shape[0] > 0:
                        reference_positions[ids[g]] = x_g
            nf = _GroupCounts()  # fluid (found, stored) per particle
            nw = _GroupCounts()  # walls
            for s in range(image_count(wp.static(images))):
                xq = _GroupPositions()
                reach = _Group()
                near = _Group()
                for g in range(wp.static(CELL_GROUP)):
                    if g < count:
                        x_q = wp.static(pim.query)(group_position(xs, g), s, 1.0)
                        xq[g] = x_q
                        if wp.static(pim.reaches)(x_q, s, h):
                            reach[g] = 1
                            if wp.static(cfg.has_boundary):
                                if near_walls(boundary_grid, wall_cells, x_q, nx, ny, nz):  # most fluid is not
                                    near[g] = 1
                wall_stored = _Group()
                for g in range(wp.static(CELL_GROUP)):
                    wall_stored[g] = nw[1, g]
                nf = scan_cells(fluid_grid, sorted_positions, nx, ny, nz, xq, ids, reach, group_start, count, h,
                                h_squared, 1, entries, nf, wall_stored, 0, wp.static(images), s)
                if wp.static(cfg.has_boundary):
                    fluid_stored = _Group()
                    for g in range(wp.static(CELL_GROUP)):
                        fluid_stored[g] = nf[1, g]
                    nw = scan_cells(boundary_grid, sorted_boundary_positions, nx, ny, nz, xq, ids, near, group_start,
                                    count, h, h_squared, 0, entries, nw, fluid_stored, 1, wp.static(images), s)
            for g in range(wp.static(CELL_GROUP)):
                if g < count:
                    total = nf[0, g] + nw[0, g]
                    if total > capacity:
                        wp.atomic_max(overflow, 0, total)
                    fluid_counts[ids[g]] = nf[1, g]
                    wall_counts[ids[g]] = nw[1, g]

    return build_neighbour_list_by_cell
