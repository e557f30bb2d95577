"""The neighbour-list build one grid row at a time: CUDA's form of the list pass for small scenes.

The particle pass (``warpsph.neighbours.neighbour_list``) gives each fluid particle one thread that scans the 3 x 3
rows of 3 cells around it, fluid grid and wall grid, one after the other. Below about 1e5 particles a GPU has far
more thread slots than particles, so the pass takes as long as one thread's loop. Here one thread takes one row
(a "segment": query image s, row offsets dz, dy) of one particle, in two launches:

1. ``collect``: each thread scans its row, counts its fluid and wall neighbours into ``segment_counts[g, i]`` and
   keeps the first ``SEGMENT_SLOTS`` entries of each kind in its own slots of ``hits`` / ``wall_hits``;
2. ``write``: each thread adds up the counts of its particle's earlier segments (the offset of its first entry) and
   copies its kept entries there (a row with more neighbours than slots, or every row at ``SEGMENT_SLOTS`` = 0, is
   scanned again); segment 0 writes the particle's counts.

The segments are ordered as the particle pass visits them (images, then z, then y), so the lists are the particle
pass's entry for entry. Above the point where the GPU is full this costs more than the particle pass;
``NeighbourList`` uses it below ``ROW_BUILD_BELOW`` fluid particles on CUDA
(docs/performance.md#neighbour-list-build-for-small-scenes).
"""

from __future__ import annotations

import functools
import math

import warp as wp

from .hash_cells import near_walls, query_cells, scan_row, wrap_cell
from .periodic import PeriodicImages

#: entries of each kind a segment keeps from its scan for the write launch (0: the write scans every row again);
#: a row of 3 cells at h = 2 dx holds about 24 candidates, of which at most about 12 lie within h
SEGMENT_SLOTS = 16


def rows_per_axis(radius: float, cell_width: float) -> int:
    """Rows along y (and z) of a scan of ``radius`` (m) on a grid of ``cell_width`` (m): the cells [x - r, x + r]
    covers (3 at r = width). Where the float32 end cells of a particle's query span one more, its first segment
    scans all of its rows alone (``segment_scan``), so the order of the entries stays the particle pass's."""
    return int(math.ceil(2.0 * radius / cell_width - 1e-6)) + 1


def segment_layout(periodic_axis_count: int, dim: int, rows: int) -> tuple[int, int]:
    """(rows along z, segments per particle) for ``rows`` rows along y: query images (3 per periodic axis) x rows
    along z (1 in 2D) x rows along y."""
    rows_z = rows if dim == 3 else 1
    return rows_z, 3 ** int(periodic_axis_count) * rows_z * rows


@wp.func
def segment_scan(grid: wp.uint64, sorted_positions: wp.array(dtype=wp.vec3), nx: int, ny: int, nz: int,
                 x_q: wp.vec3, h: float, h_squared: float, dz: int, dy: int, rows_z: int, rows: int, skip: int,
                 entries: wp.array2d(dtype=wp.int32), i: int, offset: int, limit: int, from_back: int, images: int,
                 s: int) -> int:
    """The points of ``grid`` within h of ``x_q`` (m) in row (first z + ``dz``, first y + ``dy``) of the query's
    cells (none if the query has fewer rows; all rows for segment (0, 0) where it has more than ``rows_z`` x
    ``rows``), stored from slot ``offset`` while below ``limit`` (``scan_row``); returns how many were found."""
    first, last = query_cells(grid, x_q, h, nx, ny, nz)
    z0 = first[2] + dz
    z1 = z0
    y0 = first[1] + dy
    y1 = y0
    if last[2] - first[2] >= rows_z or last[1] - first[1] >= rows:  # more rows than segments: one thread, in order
        if dz > 0 or dy > 0:
            return 0
        z1 = last[2]
        y1 = last[1]
    elif z0 > last[2] or y0 > last[1]:
        return 0
    counts = wp.vec2i(offset, offset)
    for z in range(z0, z1 + 1):
        pz = wrap_cell(z, nz)
        for y in range(y0, y1 + 1):
            counts = scan_row(grid, sorted_positions, nx, ny, first[0], last[0] - first[0], pz, y, x_q, h_squared,
                              skip, entries, i, counts, limit, from_back, images, s)
    return counts[0] - offset


@functools.cache
def make_row_build_kernels(cfg, slots: int = SEGMENT_SLOTS):
    """(collect, write): the two launches of the row build, each with one thread per (segment g, sorted index),
    thread g ``particles`` + sorted index; ``slots`` entries of each kind kept per segment (0: none, the write scans
    again)."""
    pim = PeriodicImages.of(cfg)
    images = pim.count
    kept = int(slots)

    @wp.func
    def segment(t: int, particles: int, rows_z: int, rows: int):
        """(sorted index, segment g, image s, dz, dy) of thread t."""
        g = t // particles
        tid = t - g * particles
        s = g // (rows_z * rows)
        rest = g - s * rows_z * rows
        dz = rest // rows
        return tid, g, s, dz, rest - dz * rows

    @cfg.pass_kernel(enable_backward=False)
    def collect_row_neighbours(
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
        segment_counts: wp.array2d(dtype=wp.vec2i),  # out, (G, N): fluid and wall neighbours of each segment
        hits: wp.array2d(dtype=wp.int32),  # out, (G slots, N): segment g's first fluid entries, rows g slots + n
        wall_hits: wp.array2d(dtype=wp.int32),  # out, (G slots, N) or (0, N): and its wall entries
        rows_z: int,  # rows along z per image (1 in 2D)
        rows: int,  # rows along y
        particles: int,  # the fluid particles of this build (N, or fewer under emitters and sinks)
        gate: wp.array(dtype=wp.float32),  # (1,): the pass does nothing unless gate[0] > gate_limit (or is NaN)
        gate_limit: float,
    ):
        if gate[0] <= gate_limit:
            return
        tid, g, s, dz, dy = segment(wp.tid(), particles, rows_z, rows)
        x_q = wp.static(pim.query)(sorted_positions[tid], s, 1.0)
        first = g * wp.static(kept)
        fluid = int(0)
        walls = int(0)
        if wp.static(pim.reaches)(x_q, s, h):
            fluid = segment_scan(fluid_grid, sorted_positions, nx, ny, nz, x_q, h, h_squared, dz, dy, rows_z, rows,
                                 tid, hits, tid, first, first + wp.static(kept), 0, wp.static(images), s)
            if wp.static(cfg.has_boundary):
                if near_walls(boundary_grid, wall_cells, x_q, nx, ny, nz):
                    walls = segment_scan(boundary_grid, sorted_boundary_positions, nx, ny, nz, x_q, h, h_squared,
                                         dz, dy, rows_z, rows, -1, wall_hits, tid, first, first + wp.static(kept), 0,
                                         wp.static(images), s)
        segment_counts[g, tid] = wp.vec2i(fluid, walls)

    @cfg.pass_kernel(enable_backward=False)
    def write_row_neighbours(
        fluid_grid: wp.uint64,
        sorted_positions: wp.array(dtype=wp.vec3),  # m, (N,)
        boundary_grid: wp.uint64,
        sorted_boundary_positions: wp.array(dtype=wp.vec3),  # m, (Nb,)
        nx: int,
        ny: int,
        nz: int,
        h: float,  # m
        h_squared: float,  # m^2
        entries: wp.array2d(dtype=wp.int32),  # out, (K, N)
        fluid_counts: wp.array(dtype=wp.int32),  # out, (N,)
        wall_counts: wp.array(dtype=wp.int32),  # out, (N,)
        overflow: wp.array(dtype=wp.int32),  # (1,), atomic max of the counts that did not fit
        segment_counts: wp.array2d(dtype=wp.vec2i),  # (G, N), from collect_row_neighbours
        hits: wp.array2d(dtype=wp.int32),  # (G slots, N), from collect_row_neighbours
        wall_hits: wp.array2d(dtype=wp.int32),  # (G slots, N) or (0, N)
        rows_z: int,
        rows: int,
        particles: int,
        gate: wp.array(dtype=wp.float32),  # (1,)
        gate_limit: float,
        reference_positions: wp.array(dtype=wp.vec3),  # out, m, (N,) or empty: x at this build (Verlet list)
        builds: wp.array(dtype=wp.int32),  # (1,), counts the builds done
    ):
        if gate[0] <= gate_limit:
            return
        tid, g, s, dz, dy = segment(wp.tid(), particles, rows_z, rows)
        own = segment_counts[g, tid]
        if g > 0 and own[0] == 0 and own[1] == 0:
            return
        fluid_before = int(0)  # entries of the earlier segments: where this segment's first entry goes
        walls_before = int(0)
        fluid_total = int(0)
        walls_total = int(0)
        for other in range(segment_counts.shape[0]):
            c = segment_counts[other, tid]
            if other < g:
                fluid_before += c[0]
                walls_before += c[1]
            fluid_total += c[0]
            walls_total += c[1]
        capacity = entries.shape[0]
        fluid_stored = wp.min(fluid_total, capacity)  # the fluid entries first, then the walls' up to the end
        walls_stored = wp.min(walls_total, capacity - fluid_stored)
        i = wp.hash_grid_point_id(fluid_grid, tid)
        x_i = sorted_positions[tid]
        if g == 0:
            if reference_positions.shape[0] > 0:
                reference_positions[i] = x_i
            if tid == 0:
                builds[0] = builds[0] + 1
            if fluid_total + walls_total > capacity:
                wp.atomic_max(overflow, 0, fluid_total + walls_total)
            fluid_counts[i] = fluid_stored
            wall_counts[i] = walls_stored
        x_q = wp.static(pim.query)(x_i, s, 1.0)
        first = g * wp.static(kept)
        if own[0] > 0 and fluid_before < fluid_stored:
            if own[0] <= wp.static(kept):  # all kept: copy them
                for n in range(wp.min(own[0], fluid_stored - fluid_before)):
                    entries[fluid_before + n, i] = hits[first + n, tid]
            else:
                segment_scan(fluid_grid, sorted_positions, nx, ny, nz, x_q, h, h_squared, dz, dy, rows_z, rows, tid,
                             entries, i, fluid_before, fluid_stored, 0, wp.static(images), s)
        if wp.static(cfg.has_boundary):
            if own[1] > 0 and walls_before < walls_stored:
                if own[1] <= wp.static(kept):  # the walls' entries fill the list from its end
                    for n in range(wp.min(own[1], walls_stored - walls_before)):
                        entries[capacity - 1 - walls_before - n, i] = wall_hits[first + n, tid]
                else:
                    segment_scan(boundary_grid, sorted_boundary_positions, nx, ny, nz, x_q, h, h_squared, dz, dy,
                                 rows_z, rows, -1, entries, i, walls_before, walls_stored, 1, wp.static(images), s)

    return collect_row_neighbours, write_row_neighbours


class RowBuild:
    """The row build's kernels and scratch for ``particle_count`` fluid particles and a list ``radius`` (m) on a grid
    of cells of ``cell_width`` (m): ``segment_counts`` (vec2i, (G, N)) and ``hits``, ``wall_hits`` (int32,
    (G slots, N); no rows for ``wall_hits`` without walls), 8 + 8 slots B per segment and fluid particle.
    ``rows`` overrides the rows per axis (tests: fewer, so that one thread scans a query's rows); ``slots`` the
    entries kept per segment (default ``SEGMENT_SLOTS``)."""

    def __init__(self, cfg, particle_count: int, radius: float, cell_width: float, device, rows: int | None = None,
                 slots: int | None = None):
        slots = SEGMENT_SLOTS if slots is None else int(slots)
        self.rows = int(rows or rows_per_axis(radius, cell_width))
        self.rows_z, segments = segment_layout(len(cfg.periodic_axes), cfg.dim, self.rows)
        self.collect, self.write = make_row_build_kernels(cfg, slots)
        n = int(particle_count)
        self.segment_counts = wp.zeros((segments, n), dtype=wp.vec2i, device=device)
        self.hits = wp.zeros((segments * slots, n), dtype=wp.int32, device=device)
        self.wall_hits = wp.zeros((segments * slots if cfg.has_boundary else 0, n), dtype=wp.int32, device=device)

    @staticmethod
    def bytes_per_particle(segments: int, has_boundary: bool, slots: int | None = None) -> int:
        """Scratch bytes per fluid particle of ``segments`` segments (``segment_layout``)."""
        slots = SEGMENT_SLOTS if slots is None else int(slots)
        return segments * (8 + 4 * slots * (2 if has_boundary else 1))

    @property
    def nbytes(self) -> int:
        return self.segment_counts.size * 8 + (self.hits.size + self.wall_hits.size) * 4

    def launch(self, launch, grids: list, radius: float, h_squared: float, wall_cells, entries, fluid_counts,
               wall_counts, overflow, gate, reference, builds, particles: int) -> None:
        """The two launches through ``launch`` (``LaunchReplays.launch``, or a function taking the same arguments):
        ``grids`` = (fluid grid, sorted positions, wall grid, sorted wall positions, nx, ny, nz), the list radius
        (m) and its ``squared_radius_limit``, then the list's arrays as the particle pass takes them."""
        threads = self.segment_counts.shape[0] * particles
        launch(self.collect, threads, [*grids, radius, h_squared, wall_cells, self.segment_counts, self.hits,
                                       self.wall_hits, self.rows_z, self.rows, particles, gate, 0.0], taped=False)
        launch(self.write, threads, [*grids, radius, h_squared, entries, fluid_counts, wall_counts, overflow,
                                     self.segment_counts, self.hits, self.wall_hits, self.rows_z, self.rows,
                                     particles, gate, 0.0, reference, builds], taped=False)
