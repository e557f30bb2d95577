"""Warp's hash-grid cells read directly: the cell ranges of a ``wp.HashGrid`` and the cell arithmetic the list
passes scan with (``warpsph.neighbours.neighbour_list``, ``warpsph.neighbours.cell_build``).

Warp's HashGrid (native/hashgrid.h) keeps ``cell_starts``/``cell_ends`` per cell (0/0 for an empty one) with its
points sorted by cell; cell coordinates are folded modulo the grid's dimensions.
"""

from __future__ import annotations

import warp as wp


# ---- Warp's own hash-grid cells, read directly ------------------------------------------------------------------
# The list pass visits the same cells as ``wp.hash_grid_query`` in the same order (x fastest, then y, then z; within
# a cell in the grid's sorted order), so the lists hold the pairs of the grid loops in their order. It reads the
# cell ranges of Warp's HashGrid (native/hashgrid.h: ``cell_starts``/``cell_ends`` per cell, 0/0 for an empty one;
# points sorted by cell) and scans the 3 cells of a row of the 3x3x3 block as one index range where the row does
# not wrap around the grid, over a copy of the positions in the grid's sorted order: no per-candidate indirection.
@wp.func_native("return ((const wp::HashGrid*)grid)->cell_starts[cell];")
def grid_cell_start(grid: wp.uint64, cell: int) -> int: ...


@wp.func_native("return ((const wp::HashGrid*)grid)->cell_ends[cell];")
def grid_cell_end(grid: wp.uint64, cell: int) -> int: ...


@wp.func_native("return ((const wp::HashGrid*)grid)->cell_width_inv;")
def grid_cell_width_inv(grid: wp.uint64) -> float: ...


@wp.func_native("return wp::hash_grid_cell_coord(v);")
def grid_cell_coord(v: float) -> int: ...


@wp.func_native("return wp::hash_grid_query_end(start, end, dim);")
def grid_query_end(start: int, end: int, dim: int) -> int: ...


@wp.func
def wrap_cell(c: int, n: int) -> int:
    """The physical cell coordinate of virtual coordinate ``c`` on an axis of ``n`` cells (Warp folds modulo n)."""
    if c >= 0 and c < n:
        return c
    m = c % n
    if m < 0:
        m += n
    return m


@wp.func
def row_range(grid: wp.uint64, row: int, first: int, last: int) -> wp.vec2i:
    """[lo, hi) in the grid's sorted order of the points in cells row + first .. row + last (one row, not wrapping:
    its cells are consecutive in the sorted order, so their points form one index range); (0, 0) if all are empty."""
    lo = int(0)
    hi = int(0)
    found = bool(False)
    for px in range(first, last + 1):
        start = grid_cell_start(grid, row + px)
        end = grid_cell_end(grid, row + px)
        if end > start:
            if not found:
                lo = start
                found = True
            hi = end
    return wp.vec2i(lo, hi)


@wp.func
def near_walls(grid: wp.uint64, wall_cells: wp.array(dtype=wp.uint8), x_q: wp.vec3, nx: int, ny: int,
               nz: int) -> bool:
    """Whether the cell of ``x_q`` (m) in ``grid`` is flagged in ``wall_cells`` (``wall_cell_flags``): only then can a
    scan of the wall grid from ``x_q`` find a wall particle, so elsewhere the scan is skipped."""
    inv = grid_cell_width_inv(grid)
    x = wrap_cell(grid_cell_coord(x_q[0] * inv), nx)
    y = wrap_cell(grid_cell_coord(x_q[1] * inv), ny)
    z = wrap_cell(grid_cell_coord(x_q[2] * inv), nz)
    return wall_cells[(z * ny + y) * nx + x] != wp.uint8(0)


@wp.func
def query_cells(grid: wp.uint64, x_q: wp.vec3, h: float, nx: int, ny: int, nz: int):
    """The first and last cell (virtual coordinates, x, y, z; at most one grid's width apart) a scan for the points
    within h (m) of ``x_q`` (m) visits, as ``wp.hash_grid_query`` computes them."""
    inv = grid_cell_width_inv(grid)
    x0 = grid_cell_coord((x_q[0] - h) * inv)
    y0 = grid_cell_coord((x_q[1] - h) * inv)
    z0 = grid_cell_coord((x_q[2] - h) * inv)
    first = wp.vec3i(x0, y0, z0)
    last = wp.vec3i(grid_query_end(x0, grid_cell_coord((x_q[0] + h) * inv), nx),
                    grid_query_end(y0, grid_cell_coord((x_q[1] + h) * inv), ny),
                    grid_query_end(z0, grid_cell_coord((x_q[2] + h) * inv), nz))
    return first, last


@wp.func
def scan_row(grid: wp.uint64, sorted_positions: wp.array(dtype=wp.vec3), nx: int, ny: int, x0: int, span: int, pz: int,
             y: int, x_q: wp.vec3, h_squared: float, skip: int, entries: wp.array2d(dtype=wp.int32), i: int,
             counts: wp.vec2i, limit: int, from_back: int, images: int, s: int) -> wp.vec2i:
    """One row of a list scan: the points of ``grid`` in cells x0 .. x0 + ``span`` (virtual coordinates) of row
    (``pz``, y) within h of ``x_q`` (m; r^2 < ``h_squared``, sorted index ``skip`` left out), in the grid's order.
    ``counts`` = (found, stored) so far; each point found is stored as entry point_id * images + s in slot ``stored``
    (or K-1-stored ``from_back``) while stored < ``limit``; returns the counts updated (``limit`` 0: count only)."""
    capacity = entries.shape[0]
    found = counts[0]
    n = counts[1]
    px0 = wrap_cell(x0, nx)
    row = (pz * ny + wrap_cell(y, ny)) * nx
    for part in range(span + 1):
        # one range [lo, hi) for the whole row when it does not wrap, else one per cell
        lo = int(0)
        hi = int(0)
        if px0 + span < nx:
            if part > 0:
                break
            r = row_range(grid, row, px0, px0 + span)
            lo = r[0]
            hi = r[1]
        else:
            cell = row + wrap_cell(x0 + part, nx)
            lo = grid_cell_start(grid, cell)
            hi = grid_cell_end(grid, cell)
        for k in range(lo, hi):
            if k != skip:
                d = x_q - sorted_positions[k]
                if wp.dot(d, d) < h_squared:
                    if n < limit:
                        e = wp.hash_grid_point_id(grid, k) * images + s
                        if from_back != 0:
                            entries[capacity - 1 - n, i] = e
                        else:
                            entries[n, i] = e
                        n += 1
                    found += 1
    return wp.vec2i(found, n)
