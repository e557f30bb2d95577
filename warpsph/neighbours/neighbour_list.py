"""Per-step neighbour lists: the fluid and wall neighbours of every fluid particle, found once per substep.

A substep's neighbour passes (WCSPH: wall-pressure scatter, accelerations, continuity; DFSPH: density and factor,
every Jacobi iteration of both solvers, non-pressure accelerations) all loop over the same pairs at x_n. Without a
list each pass queries the hash grid again and tests every candidate of the 3^dim cells around the particle (about
216 candidates in 3D at h = 2 dx for ~33 neighbours). With ``Numerics.neighbour_list`` one pass after the grid build
(``build``) stores the pairs within h, and the other passes loop over the stored pairs only.

Layout (one ``NeighbourList`` per StepScratch / solver; K = capacity, N fluid particles):
    entries: wp.array2d(int32, (K, N)), slot-major (entry n of particle i is entries[n, i], so consecutive particles
        read consecutive words: coalesced on a GPU). Fluid neighbours fill slots 0, 1, ... and wall neighbours slots
        K-1, K-2, ... (one array serves both: a particle near a wall has fewer fluid neighbours); each in the order the
        hash-grid query visits them, so every sum keeps the order (and, on the CPU, the bits) of the grid loop.
        An entry is j (fluid slot) or k (wall index); with periodic axes j * images + s, s the query image
        (``warpsph.neighbours.periodic.image_shift``).
    fluid_counts, wall_counts: wp.array(int32, (N,)): the neighbours stored (fluid j != i with r < h; walls r < h)
    overflow: wp.array(int32, (1,)): 0, or the largest fluid + wall neighbour count that did not fit K (the lists of
        that substep were cut short; the simulation's divergence guard raises ``SimulationDiverged`` naming it)
    sorted_positions: wp.array(vec3, (N,)), m: the fluid positions in the grid's cell order (the list pass's copy)
    sorted_boundary_positions: wp.array(vec3, (Nb,)), m: the wall positions in their grid's order: the Model's own
        array where the walls do not move (the Model sorts them into that order), else a copy gathered at each
        rebuild of the walls' grid
Memory: 4 (K + 2) + 12 bytes per fluid particle (and 12 per wall particle where walls move); the default K is
``default_capacity`` (about 1.5 x the lattice sites of a ball of radius h: 52 in 3D and 20 in 2D at h = 2 dx, i.e.
228 B and 100 B per particle). A Verlet list (``Numerics.neighbour_skin``, see ``NeighbourList``) adds its skin list:
4 (K_skin + 2) + 12 bytes.
On the CPU the (K, N) entries are a transposed view of particle-major memory (one particle's slots share cache lines);
on CUDA they are slot-major (coalesced).
"""

from __future__ import annotations

import functools
import math
from types import SimpleNamespace

import numpy as np
import warp as wp

from ..launches import LaunchReplays, Split
from .cell_build import make_cell_build_kernel
from .hash_cells import grid_cell_end, grid_cell_start, near_walls, query_cells, row_range, wrap_cell
from .periodic import PeriodicImages, image_count, image_shift
from .row_build import RowBuild

#: default capacity over the number of lattice sites in a ball of radius h (the mean neighbour count of a disordered
#: fluid at rest density, fluid and wall together): room for 50 % compression or clustering
CAPACITY_FACTOR = 1.5


def skin_list_capacity(neighbour_capacity: int | None, support_ratio: float, skin: float, dim: int) -> int:
    """Slots per particle of a Verlet list's skin list (pairs within (1 + ``skin``) h): ``default_capacity`` of that
    radius, or a given ``neighbour_capacity`` (the list within h) grown by the volume ratio (1 + skin)^dim, so that
    raising neighbour_capacity makes room in both lists."""
    if neighbour_capacity:
        return int(4 * math.ceil(neighbour_capacity * (1.0 + skin) ** dim / 4.0))
    return default_capacity(support_ratio * (1.0 + skin), dim)


def default_capacity(support_ratio: float, dim: int) -> int:
    """Slots per particle: ``CAPACITY_FACTOR`` x the volume of a ball of radius h in units of dx^dim (h/dx =
    ``support_ratio``), rounded up to a multiple of 4."""
    ball = math.pi * support_ratio ** 2 if dim == 2 else 4.0 / 3.0 * math.pi * support_ratio ** 3
    return int(4 * math.ceil(CAPACITY_FACTOR * ball / 4.0))


def squared_radius_limit(radius: float) -> float:
    """The float32 t (m^2) with sqrt(s) < r exactly when s < t, for every float32 s >= 0 and r = float32(radius) (m),
    with IEEE square roots (as the CPU's): the neighbour scans test r^2 < t instead of sqrt(r^2) < h, which keeps the
    same pairs and skips a square root per candidate (on an H100 at 1e6 the list build 0.61 against 0.63 ms). sqrt is
    monotonic, so t is the least float32 whose square root reaches r."""
    r = np.float32(radius)
    t = np.float32(r * r)
    while t > 0 and np.sqrt(np.nextafter(t, np.float32(0))) >= r:
        t = np.nextafter(t, np.float32(0))
    while np.sqrt(t) < r:
        t = np.nextafter(t, np.float32(np.inf))
    return float(t)


@wp.func
def scan_grid(grid: wp.uint64, sorted_positions: wp.array(dtype=wp.vec3), nx: int, ny: int, nz: int, x_q: wp.vec3,
              h: float, h_squared: float, skip: int, entries: wp.array2d(dtype=wp.int32), i: int, counts: wp.vec2i,
              other: int, from_back: int, images: int, s: int) -> wp.vec2i:
    """Appends to particle i's list every point of ``grid`` within h of ``x_q`` (r^2 < ``h_squared``, the
    ``squared_radius_limit`` of h: the same test as r < h, without a square root; sorted index ``skip`` excluded): the
    entry is point_id * images + s, in slot ``stored`` (counting up) or K-1-stored (``from_back``) while stored +
    other < K, ``other`` the entries the other kind has stored. ``counts`` = (found, stored) so far; returns them
    updated. Stored entries are always a dense run from their end of the list, the two kinds never overlap, and
    stored == found unless the list is full. The rows are scanned here rather than by ``hash_cells.scan_row``, which
    the row build shares: called per row it made this, the hottest pass at 1e6, 1 % slower on an H100
    (docs/performance.md#neighbour-list-build-for-small-scenes)."""
    capacity = entries.shape[0]
    first, last = query_cells(grid, x_q, h, nx, ny, nz)
    x0 = first[0]
    x1 = last[0]
    y0 = first[1]
    y1 = last[1]
    z0 = first[2]
    z1 = last[2]
    px0 = wrap_cell(x0, nx)
    span = x1 - x0
    found = counts[0]
    n = counts[1]  # stored
    for z in range(z0, z1 + 1):
        pz = wrap_cell(z, nz)
        for y in range(y0, y1 + 1):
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
                            if n + other < capacity:
                                e = wp.hash_grid_point_id(grid, k) * images + s
                                if from_back != 0:
                                    entries[capacity - 1 - n, i] = e
                                else:
                                    entries[n, i] = e
                                n += 1
                            found += 1
    return wp.vec2i(found, n)


def wall_cell_flags(boundary_positions: np.ndarray, cell_width: float, dims, radius: float) -> np.ndarray:
    """uint8 per cell of the grids (nx * ny * nz, Warp's cell order z, y, x): 1 where a scan for neighbours within
    ``radius`` (m) from a point in the cell can reach a wall particle, i.e. a wall particle lies within
    ceil(radius / cell_width) + 1 cells along every axis (one more than the scan's reach: its first and last cell
    come from float32 products, which may round one cell out), folded modulo the grid's dimensions as Warp folds
    its cells. A superset of what the scans find, so skipping the unflagged cells drops no pair."""
    nx, ny, nz = (int(d) for d in dims)
    flags = np.zeros((nz, ny, nx), dtype=bool)
    if len(boundary_positions):
        pts = np.asarray(boundary_positions, dtype=np.float32).reshape(-1, 3)
        inv = np.float32(1.0) / np.float32(cell_width)  # as Warp's HashGrid: floor(p * (1 / cell_width))
        cells = np.floor(pts * inv).astype(np.int64)
        flags[np.mod(cells[:, 2], nz), np.mod(cells[:, 1], ny), np.mod(cells[:, 0], nx)] = True
        reach = int(math.ceil(radius / cell_width)) + 1
        for axis, n in ((0, nz), (1, ny), (2, nx)):  # dilate by ``reach`` cells, wrapping as the grid folds
            if n == 1:
                continue
            grown = flags.copy()
            for shift in range(1, min(reach, n - 1) + 1):
                grown |= np.roll(flags, shift, axis=axis) | np.roll(flags, -shift, axis=axis)
            flags = grown
    return flags.reshape(-1).astype(np.uint8)


kernel_no_backward = wp.kernel(enable_backward=False)


# ---- the wall-cell flags of moving walls, on the device ---------------------------------------------------------
# Where solids move (warpsph.boundary.moving), the flags of ``wall_cell_flags`` are rebuilt every step: the static
# walls' part once on the host, the moving walls' cells marked and dilated here with the same float32 cell of a point,
# the same reach and the same folding, so the flags stay a superset of what the scans find.
@kernel_no_backward
def mark_wall_cells(positions: wp.array(dtype=wp.vec3), indices: wp.array(dtype=wp.int32), inv_width: float,
                    nx: int, ny: int, nz: int, occupied: wp.array(dtype=wp.uint8)):
    """occupied[cell of positions[indices[j]]] = 1 (m; cell floor(p / width), folded as Warp folds)."""
    p = positions[indices[wp.tid()]]
    x = wrap_cell(int(wp.floor(p[0] * inv_width)), nx)
    y = wrap_cell(int(wp.floor(p[1] * inv_width)), ny)
    z = wrap_cell(int(wp.floor(p[2] * inv_width)), nz)
    occupied[(z * ny + y) * nx + x] = wp.uint8(1)


@kernel_no_backward
def dilate_wall_cells(source: wp.array(dtype=wp.uint8), target: wp.array(dtype=wp.uint8), axis: int, reach: int,
                      nx: int, ny: int, nz: int):
    """target[c] = 1 where ``source`` has a 1 within ``reach`` cells of c along ``axis`` (wrapping around the grid)."""
    c = wp.tid()
    x = c % nx
    y = (c // nx) % ny
    z = c // (nx * ny)
    n = nx
    if axis == 1:
        n = ny
    if axis == 2:
        n = nz
    r = wp.min(reach, n - 1)
    found = wp.uint8(0)
    for s in range(-r, r + 1):
        xs = x
        ys = y
        zs = z
        if axis == 0:
            xs = wrap_cell(x + s, nx)
        if axis == 1:
            ys = wrap_cell(y + s, ny)
        if axis == 2:
            zs = wrap_cell(z + s, nz)
        if source[(zs * ny + ys) * nx + xs] != wp.uint8(0):
            found = wp.uint8(1)
    target[c] = found


@kernel_no_backward
def merge_wall_cells(resting: wp.array(dtype=wp.uint8), moving: wp.array(dtype=wp.uint8),
                     flags: wp.array(dtype=wp.uint8)):
    """flags = resting | moving (the static walls' flags and the moving walls' dilated cells)."""
    c = wp.tid()
    flags[c] = wp.where(resting[c] != wp.uint8(0) or moving[c] != wp.uint8(0), wp.uint8(1), wp.uint8(0))


@kernel_no_backward
def gather_sorted_positions(grid: wp.uint64, positions: wp.array(dtype=wp.vec3),
                            sorted_positions: wp.array(dtype=wp.vec3)):
    """sorted_positions[k] = positions[point_id(k)] (m): the grid's points in its cell order."""
    k = wp.tid()
    sorted_positions[k] = positions[wp.hash_grid_point_id(grid, k)]


@wp.func
def store_counts(i: int, found: int, n_fluid: int, n_wall: int, capacity: int,
                 overflow: wp.array(dtype=wp.int32), fluid_counts: wp.array(dtype=wp.int32),
                 wall_counts: wp.array(dtype=wp.int32)):
    """Writes particle i's stored fluid and wall entry counts (the passes read exactly these slots); if more than
    ``capacity`` neighbours were ``found``, records that total in ``overflow`` (atomic max: the list was cut short,
    which the divergence guard reports)."""
    if found > capacity:
        wp.atomic_max(overflow, 0, found)
    fluid_counts[i] = n_fluid
    wall_counts[i] = n_wall


#: how the build and the filter split over CPU threads (``warpsph.launches.Split``): the first sorted index is their
#: argument ``first``, ``overflow`` an atomic maximum; the build counter is written by thread 0 alone
BUILD_SPLIT = Split(first="first", maxima=("overflow",))
FILTER_SPLIT = Split(first="first", maxima=("overflow",))


@functools.cache
def make_build_kernel(cfg):
    """The list pass: per fluid particle, the grid scan of ``scan_grid`` (over the periodic images), keeping fluid
    j != i with r < h and walls with r < h."""
    pim = PeriodicImages.of(cfg)
    images = pim.count

    @cfg.pass_kernel(enable_backward=False)
    def build_neighbour_list(
        fluid_grid: wp.uint64,
        sorted_positions: wp.array(dtype=wp.vec3),  # m, (N,), fluid positions in the grid's order
        boundary_grid: wp.uint64,
        sorted_boundary_positions: wp.array(dtype=wp.vec3),  # m, (Nb,), wall positions in their grid's order
        nx: int,
        ny: int,
        nz: int,  # cells per axis of both grids
        h: float,  # list radius, m: the support radius (plus the skin for a Verlet list)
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
        first: int,  # the launch's first sorted index (0; a range's start in a split launch, warpsph.launches)
    ):
        if gate[0] <= gate_limit:
            return
        tid = first + wp.tid()
        i = wp.hash_grid_point_id(fluid_grid, tid)
        x_i = sorted_positions[tid]
        if reference_positions.shape[0] > 0:
            reference_positions[i] = x_i
        if tid == 0:
            builds[0] = builds[0] + 1
        capacity = entries.shape[0]
        nf = wp.vec2i(0, 0)  # fluid (found, stored)
        nw = wp.vec2i(0, 0)  # walls
        for s in range(image_count(wp.static(images))):
            x_q = wp.static(pim.query)(x_i, s, 1.0)
            if wp.static(pim.reaches)(x_q, s, h):
                nf = scan_grid(fluid_grid, sorted_positions, nx, ny, nz, x_q, h, h_squared, tid, entries, i, nf,
                               nw[1], 0, wp.static(images), s)
                if wp.static(cfg.has_boundary):
                    if near_walls(boundary_grid, wall_cells, x_q, nx, ny, nz):  # most of the fluid is not
                        nw = scan_grid(boundary_grid, sorted_boundary_positions, nx, ny, nz, x_q, h, h_squared, -1,
                                       entries, i, nw, nf[1], 1, wp.static(images), s)
        store_counts(i, nf[0] + nw[0], nf[1], nw[1], capacity, overflow, fluid_counts, wall_counts)

    return build_neighbour_list


@kernel_no_backward
def flag_displaced(positions: wp.array(dtype=wp.vec3), reference_positions: wp.array(dtype=wp.vec3),
                   limit_squared: float, flag: wp.array(dtype=wp.float32)):
    """flag[0] = 1 (onto the zeroed value) if some |x_i - x_ref,i|^2 exceeds ``limit_squared`` (m^2) or is NaN.
    Only the particles past the limit write, all the same value: no atomic on one address (at 1e6 particles on an
    H100 an atomic max per particle took 0.19 ms), and the result does not depend on the threads' order."""
    i = wp.tid()
    d = positions[i] - reference_positions[i]
    if not (wp.dot(d, d) <= limit_squared):
        flag[0] = 1.0


@functools.cache
def make_filter_kernel(cfg):
    """The Verlet list's per-step pass: the entries of the skin list within h at the current positions, in the skin
    list's order, fluid and walls, into the step's list."""
    ef = entry_functions(cfg)

    @cfg.pass_kernel(enable_backward=False)
    def filter_neighbour_list(
        fluid_grid: wp.uint64,
        positions: wp.array(dtype=wp.vec3),  # m, (N,)
        boundary_positions: wp.array(dtype=wp.vec3),  # m, (Nb,)
        h_squared: float,  # m^2, squared_radius_limit of the support radius (r^2 < h_squared: r < h)
        skin_entries: wp.array2d(dtype=wp.int32),  # (Ks, N): pairs within h + skin at the reference positions
        skin_fluid_counts: wp.array(dtype=wp.int32),  # (N,)
        skin_wall_counts: wp.array(dtype=wp.int32),  # (N,)
        entries: wp.array2d(dtype=wp.int32),  # out, (K, N)
        fluid_counts: wp.array(dtype=wp.int32),  # out, (N,)
        wall_counts: wp.array(dtype=wp.int32),  # out, (N,)
        overflow: wp.array(dtype=wp.int32),  # (1,)
        first: int,  # the launch's first sorted index (0; a range's start in a split launch, warpsph.launches)
    ):
        tid = first + wp.tid()
        i = wp.hash_grid_point_id(fluid_grid, tid)
        x_i = positions[i]
        capacity = entries.shape[0]
        nf = int(0)
        for n in range(skin_fluid_counts[i]):
            e = skin_entries[n, i]
            d = wp.static(ef.query)(e, x_i) - positions[wp.static(ef.index)(e)]
            if wp.dot(d, d) < h_squared:
                if nf < capacity:
                    entries[nf, i] = e
                nf += 1
        nw = int(0)
        if wp.static(cfg.has_boundary):
            last = skin_entries.shape[0] - 1
            for n in range(skin_wall_counts[i]):
                e = skin_entries[last - n, i]
                d = wp.static(ef.query)(e, x_i) - boundary_positions[wp.static(ef.index)(e)]
                if wp.dot(d, d) < h_squared:
                    if nf + nw < capacity:
                        entries[capacity - 1 - nw, i] = e
                    nw += 1
        n_fluid = wp.min(nf, capacity)  # the fluid entries stored, then the walls' up to the list's end
        store_counts(i, nf + nw, n_fluid, wp.min(nw, capacity - n_fluid), capacity, overflow, fluid_counts,
                     wall_counts)

    return filter_neighbour_list


@functools.cache
def make_mark_listed_walls_kernel(cfg):
    """listed[k] = 1 for every wall particle k in some fluid particle's list (walls within h of the fluid; ``listed``
    zeroed before). Every write stores the same 1, so the result does not depend on the threads' order."""
    ef = entry_functions(cfg)

    @cfg.pass_kernel(enable_backward=False)
    def mark_listed_walls(
        entries: wp.array2d(dtype=wp.int32),  # (K, N), the step's list
        wall_counts: wp.array(dtype=wp.int32),  # (N,)
        listed: wp.array(dtype=wp.int32),  # out, (Nb,): 1 where a fluid particle lists the wall particle
    ):
        i = wp.tid()
        last = entries.shape[0] - 1
        for n in range(wall_counts[i]):
            listed[wp.static(ef.index)(entries[last - n, i])] = 1

    return mark_listed_walls


def _list_arrays(capacity: int, particle_count: int, device):
    """(entries (K, N), fluid_counts (N,), wall_counts (N,)); entries slot-major on CUDA, particle-major on the CPU."""
    if wp.get_device(device).is_cuda:  # slot-major: consecutive threads read consecutive words (coalesced)
        entries = wp.zeros((capacity, particle_count), dtype=wp.int32, device=device)
    else:  # particle-major memory seen through a transposed view: one particle's slots share cache lines
        entries = wp.zeros((particle_count, capacity), dtype=wp.int32, device=device).transpose()
    return (entries, wp.zeros(particle_count, dtype=wp.int32, device=device),
            wp.zeros(particle_count, dtype=wp.int32, device=device))


#: fluid particles below which CUDA builds the list one row of a particle's scan per thread (``row_build``)
#: instead of one particle per thread (docs/performance.md#neighbour-list-build-for-small-scenes)
ROW_BUILD_BELOW = 50_000

#: the largest int32 entry: an entry is the neighbour's index times 3^(periodic axes) plus its image
MAX_ENTRY = 2**31 - 1


def check_entry_range(periodic_axis_count: int, fluid_count: int, wall_count: int) -> None:
    """ValueError unless every entry (fluid or wall index * 3^k + image, k periodic axes) fits an int32."""
    images = 3 ** int(periodic_axis_count)
    largest = max(int(fluid_count), int(wall_count))
    if largest > 0 and (largest - 1) * images + images - 1 > MAX_ENTRY:
        raise ValueError(f"neighbour_list: with {periodic_axis_count} periodic axes the list holds at most "
                         f"{(MAX_ENTRY + 1) // images} fluid and at most as many wall particles (int32 entries of "
                         f"index * {images} + image); this scene has {fluid_count} fluid and {wall_count} wall "
                         f"particles. Use neighbour_list=False (grid queries in every pass), fewer periodic axes or "
                         f"fewer particles")


class NeighbourList:
    """The per-step neighbour list of N fluid particles (see the module docstring for the arrays).

    ``build(fluid_grid, positions)`` fills it from the fluid grid built on ``positions`` (m) and the model's static
    wall grid. Everything is allocated here in the constructor, so a step that builds the list stays
    graph-capturable. Besides the list it keeps ``sorted_positions`` (vec3, (N,), m), the fluid positions in the
    grid's cell order (rewritten by every build), and the wall positions in theirs (once).

    With ``skin`` > 0 (m; ``Numerics.neighbour_skin`` h) it is a Verlet list (Verlet 1967): a second list of the
    pairs within h + skin (``skin_entries``, ``skin_fluid_counts``, ``skin_wall_counts``, capacity ``skin_capacity``)
    is built only when some particle has moved more than skin/2 from where it was at that build
    (``reference_positions``; the decision is taken on the device, so the step stays free of host syncs), and every
    step keeps its pairs within h. A pair within h now was within h + skin then, so the step's list is exact; its
    order is that of the last build rather than of the current grid. ``builds`` (int32, (1,)) counts the builds."""

    def __init__(self, cfg, particle_count: int, capacity: int, model, skin: float = 0.0,
                 skin_capacity: int | None = None):
        device = model.device
        check_entry_range(len(cfg.periodic_axes), particle_count, model.boundary_count if cfg.has_boundary else 0)
        self.capacity = int(capacity)
        self.support_radius = float(model.support_radius)
        self.skin = float(skin)
        # m^2: the scans' r^2 limits for the list radius, h (+ skin), and for the filter's, h
        self._squared_radius = squared_radius_limit(self.support_radius + self.skin)
        self._squared_support_radius = squared_radius_limit(self.support_radius)
        self.grid_dims = tuple(int(d) for d in model.grid_dims)
        self.entries, self.fluid_counts, self.wall_counts = _list_arrays(self.capacity, particle_count, device)
        self.overflow = wp.zeros(1, dtype=wp.int32, device=device)
        self.builds = wp.zeros(1, dtype=wp.int32, device=device)
        self.sorted_positions = wp.zeros(particle_count, dtype=wp.vec3, device=device)
        self._boundary_grid = wp.uint64(0)
        self.boundary_positions = model.boundary_positions
        self.sorted_boundary_positions = wp.zeros(0, dtype=wp.vec3, device=device)
        # m, (Nb, 3): the walls on the host, read once here for the in-place check and the wall-cell flags
        walls = model.boundary_positions.numpy() if cfg.has_boundary else np.zeros((0, 3), np.float32)
        if cfg.has_boundary:
            self._boundary_grid = model.boundary_grid.id
            self.sorted_boundary_positions = wp.zeros(model.boundary_count, dtype=wp.vec3, device=device)
            wp.launch(gather_sorted_positions, dim=model.boundary_count, device=device,
                      inputs=[self._boundary_grid, model.boundary_positions, self.sorted_boundary_positions])
            if model.moving is None and np.array_equal(self.sorted_boundary_positions.numpy(), walls):
                # the Model put its walls in their grid's order, so the copy is theirs: read them in place (12 B a
                # wall particle less; the scans read the same values)
                self.sorted_boundary_positions = model.boundary_positions
        # the list pass: on the CPU one thread per grid cell (``cell_build``: each candidate loaded once for the
        # particles of a cell), on CUDA one per particle (more threads, shorter loops), or for small scenes one per
        # row of a particle's scan (``row_build``, two launches); the lists are the same
        self._by_cell = wp.get_device(device).is_cpu
        self._kernel = make_cell_build_kernel(cfg) if self._by_cell else make_build_kernel(cfg)
        self._build_threads = int(np.prod(model.grid_dims)) if self._by_cell else None
        self._by_row = None  # the RowBuild, or None
        if not self._by_cell and particle_count < ROW_BUILD_BELOW:
            self._by_row = RowBuild(cfg, particle_count, self.support_radius + self.skin, self.support_radius, device)
        self._mark_walls = make_mark_listed_walls_kernel(cfg)
        list_radius = self.support_radius + self.skin
        self.wall_cells = wp.array(wall_cell_flags(walls, self.support_radius, self.grid_dims, list_radius),
                                   dtype=wp.uint8, device=device)
        self._moving = model.moving if cfg.has_boundary else None
        if self._moving is not None:  # the static walls' flags, once; the moving ones' at every refresh_walls
            cells = len(self.wall_cells)
            self._static_wall_cells = wp.array(
                wall_cell_flags(walls[self._moving.static], self.support_radius,
                                self.grid_dims, list_radius), dtype=wp.uint8, device=device)
            self._cell_scratch = (wp.zeros(cells, dtype=wp.uint8, device=device),
                                  wp.zeros(cells, dtype=wp.uint8, device=device))
            self._cell_reach = int(math.ceil(list_radius / self.support_radius)) + 1
        self._always = wp.ones(1, dtype=wp.float32, device=device)  # gate of the per-step build: 1 > 0
        self._no_reference = wp.zeros(0, dtype=wp.vec3, device=device)
        self.skin_capacity = 0
        if self.skin > 0.0:
            self.skin_capacity = int(skin_capacity or skin_list_capacity(
                None, self.support_radius / model.spacing, self.skin / self.support_radius, model.dim))
            self.skin_entries, self.skin_fluid_counts, self.skin_wall_counts = _list_arrays(
                self.skin_capacity, particle_count, device)
            self.reference_positions = wp.full(particle_count, wp.vec3(1.0e30), dtype=wp.vec3, device=device)
            #: (1,): 1 when some particle has moved more than skin/2 since the last build (``flag_displaced``):
            #: the build's gate
            self.rebuild = wp.zeros(1, dtype=wp.float32, device=device)
            self._host_device = wp.get_device(device)
            self._host_flag = self.rebuild.numpy() if self._host_device.is_cpu else None  # a view on the CPU
            self._filter = make_filter_kernel(cfg)
        self.device = device
        # the build's launches, replayed from records on the CPU, the scans split over Numerics.cpu_threads
        self._launches = LaunchReplays(device, threads=getattr(model.numerics, "cpu_threads", None) or 1)
        self._count = particle_count  # the fluid particles of the last build (fewer than N under emitters or sinks)

    @property
    def build_form(self) -> str:
        """How the list pass runs: "cell" (the CPU), "row" (small scenes on CUDA) or "particle"."""
        return "cell" if self._by_cell else "row" if self._by_row is not None else "particle"

    def carried_arrays(self) -> dict:
        """What a Verlet list carries from one step to the next (name -> wp.array): the skin list, the reference
        positions (vec3, (N,), m) it was built at and the build counter; empty without a skin (that list is rebuilt
        every step). Saved by checkpoints and restored by frame retries, so a resumed or retried run sums the
        pairs in the order the uninterrupted one does."""
        if self.skin <= 0.0:
            return {}
        return {"skin_entries": self.skin_entries, "skin_fluid_counts": self.skin_fluid_counts,
                "skin_wall_counts": self.skin_wall_counts, "reference_positions": self.reference_positions,
                "builds": self.builds}

    @property
    def nbytes(self) -> int:
        """Bytes held by the list's per-particle arrays (entries, counts, sorted positions; skin list and reference
        positions of a Verlet list)."""
        n = self.fluid_counts.size
        total = 4 * (self.capacity + 2) * n + 12 * n + 8
        if self._by_row is not None:
            total += self._by_row.nbytes
        if self.skin > 0.0:
            total += 4 * (self.skin_capacity + 2) * n + 12 * n + 4
        return total

    def build(self, fluid_grid: wp.uint64, positions: wp.array, gather: tuple | None = None) -> None:
        """Fills the list from ``fluid_grid`` (built on ``positions``, m) and the walls' grid.
        ``overflow`` is not reset here: it keeps the largest count that did not fit until ``overflow.zero_()``.
        ``gather``: (kernel, extra inputs) to launch instead of ``gather_sorted_positions``, a kernel taking its three
        arguments first and doing what it does, plus a per-particle pass of its own (so that a solver saves that
        pass's launch; off any tape, like the list's own launches); None: the plain gather."""
        n = self._count = positions.shape[0]
        # no launch here is recorded on a wp.Tape (taped=False): the list is integer data the backward pass reads as
        # the forward left it (one list per StepScratch)
        launch = self._launches.launch
        kernel, extra = gather or (gather_sorted_positions, ())
        launch(kernel, n, [fluid_grid, positions, self.sorted_positions, *extra], taped=False)
        grids = [fluid_grid, self.sorted_positions, self._boundary_grid, self.sorted_boundary_positions,
                 *self.grid_dims]
        if self.skin <= 0.0:
            self._scan(grids, self.support_radius, self.entries, self.fluid_counts, self.wall_counts, self._always,
                       self._no_reference)
            return
        self.rebuild.zero_()
        launch(flag_displaced, n, [positions, self.reference_positions, (0.5 * self.skin) ** 2, self.rebuild],
               taped=False)
        # on the CPU the flag is host memory: a substep without a rebuild skips the gated launch (its threads would all
        # return at the gate) unless a graph is being captured, which must hold the launch for the replays to come
        if not (self._host_flag is not None and not self._host_device.is_capturing
                and self._host_flag[0] <= 0.0):
            self._scan(grids, self.support_radius + self.skin, self.skin_entries, self.skin_fluid_counts,
                       self.skin_wall_counts, self.rebuild, self.reference_positions)
        launch(self._filter, n, [fluid_grid, positions, self.boundary_positions, self._squared_support_radius,
                                 self.skin_entries, self.skin_fluid_counts, self.skin_wall_counts, self.entries,
                                 self.fluid_counts, self.wall_counts, self.overflow, 0], taped=False,
               split=FILTER_SPLIT)

    def _scan(self, grids: list, radius: float, entries, fluid_counts, wall_counts, gate, reference) -> None:
        """The list pass into ``entries`` and the counts, of the pairs within ``radius`` (m), if ``gate[0]`` > 0:
        by cell (CPU), by row (small scenes on CUDA) or by particle."""
        launch = self._launches.launch
        n = self._count
        if self._by_row is not None:
            self._by_row.launch(launch, grids, radius, self._squared_radius, self.wall_cells, entries, fluid_counts,
                                wall_counts, self.overflow, gate, reference, self.builds, n)
            return
        launch(self._kernel, self._build_threads or n, [*grids, radius, self._squared_radius, self.wall_cells,
                                                         entries, fluid_counts, wall_counts, self.overflow, gate, 0.0,
                                                         reference, self.builds, 0], taped=False, split=BUILD_SPLIT)

    def refresh_walls(self) -> None:
        """After the moving solids' update (``MovingWalls.update``): the wall positions in their rebuilt grid's
        order and the wall-cell flags (the static walls' and the moving walls' dilated cells)."""
        moving = self._moving
        if moving is None:
            return
        launch = self._launches.launch
        launch(gather_sorted_positions, self.boundary_positions.shape[0],
               [self._boundary_grid, self.boundary_positions, self.sorted_boundary_positions], taped=False)
        occupied, grown = self._cell_scratch
        nx, ny, nz = self.grid_dims
        occupied.zero_()
        inv = float(np.float32(1.0) / np.float32(self.support_radius))  # as wall_cell_flags and Warp's HashGrid
        launch(mark_wall_cells, moving.particle_count, [self.boundary_positions, moving.indices, inv, nx, ny, nz,
                                                       occupied], taped=False)
        cells = occupied.shape[0]
        for axis, (source, target) in enumerate(((occupied, grown), (grown, occupied), (occupied, grown))):
            launch(dilate_wall_cells, cells, [source, target, axis, self._cell_reach, nx, ny, nz], taped=False)
        launch(merge_wall_cells, cells, [self._static_wall_cells, grown, self.wall_cells], taped=False)

    def invalidate(self) -> None:
        """The stored pairs no longer fit the particles' slots (a reordering permuted the State): a Verlet list
        builds anew at the next step (its reference positions are set far away); a list without a skin is built
        every step anyway."""
        if self.skin > 0.0:
            self.reference_positions.fill_(wp.vec3(1.0e30))

    def mark_listed_walls(self, listed: wp.array) -> None:
        """``listed`` (int32, (Nb,)) = 1 for the wall particles of some fluid particle's list this step, else 0."""
        listed.zero_()
        self._launches.launch(self._mark_walls, self._count, [self.entries, self.wall_counts, listed],
                              taped=False)


class EntryFunctions:
    """``wp.func``s decoding a list entry for one periodic box: ``index(e) -> int`` (the fluid slot j or wall index
    k) and ``query(e, x_i) -> vec3`` (the query image x_i + s in m; x_i itself without periodic axes)."""

    def __init__(self, index, query):
        self.index = index
        self.query = query


def entry_functions(box) -> EntryFunctions:
    """The ``EntryFunctions`` of ``box`` (a ``SolverConfig`` or ``LoopForm``), made once per distinct periodic box."""
    return _entry_functions(tuple(box.periodic_axes), tuple(box.periodic_lower), tuple(box.periodic_upper))


@functools.cache
def _entry_functions(axes: tuple, lower: tuple, upper: tuple) -> EntryFunctions:
    pim = PeriodicImages.of(SimpleNamespace(periodic_axes=axes, periodic_lower=lower, periodic_upper=upper))
    periodic, images, lengths, mask = pim.periodic, pim.count, pim.lengths, pim.mask

    @wp.func(module="unique")
    def index(e: int) -> int:
        if wp.static(periodic):
            return e // wp.static(images)
        return e

    @wp.func(module="unique")
    def query(e: int, x_i: wp.vec3) -> wp.vec3:
        if wp.static(periodic):
            return x_i + image_shift(e % wp.static(images), wp.static(lengths), wp.static(mask))
        return x_i

    return EntryFunctions(index, query)
