"""Size guard: how many particles a scene makes and how much memory its build and run take, before any is allocated.

``estimate_memory(scene, solver, device, **numerics)`` (public) and ``estimate(scene, numerics, device)`` count the
fluid particles (each block's lattice, as ``SceneDescription`` places it; with emitters the capacity of
``warpsph.flow.setup.fluid_capacity``, which the arrays are allocated for) and the wall particles (the tank's and
every obstacle's sampling, as ``warpsph.boundary.sampling`` places them) from the geometry alone, one coordinate
axis at a time, and add up the bytes of the arrays that are allocated per particle and per grid cell:

* on the simulation's device: the two ``State``s of ``Simulation`` (56 B per fluid particle each), the walls of the
  ``Model`` (28 B per wall particle), the fluid's and the walls' ``wp.HashGrid`` (24 B per point, Warp reserves 1.5x
  the points twice over for its radix sort; 8 B per cell), the neighbour list (4 B per slot, ``neighbour_capacity``
  slots per fluid particle, plus 20 B, and 12 B per wall particle where a solid moves; a Verlet skin list the same
  again at its own capacity), and each solver's
  scratch (WCSPH: accelerations 12 B per fluid particle; DFSPH: 32 B per fluid particle; both 16 B per wall
  particle and the wall sums' 20 B (scatter), 4 B (gather) or 32-40 B (fixed point); DFSPH 12 B per list slot
  with ``gradient_cache`` and 4 B per fluid particle with ``chebyshev_spectral_radius``);
* on the host while ``builder.build`` runs (NumPy, float64): the lattices, their hydrostatic start and their
  concatenation (``HOST_BYTES_PER_FLUID`` per fluid particle), the tank's sampling (the wall shell, built from one
  cross-section of the box's lattice: ``16 dim + 2`` B per wall particle and per site of that section) and the wall arrays
  with their normals, volumes and cell order (``HOST_BYTES_PER_WALL``).

On the CPU the device arrays are host memory too, so both shares count against the host's. ``check(...)`` compares
the estimate with ``MEMORY_FRACTION`` of the free memory (``wp.get_device().free_memory`` on CUDA; the host's
``MemAvailable``, and a cgroup's limit where one is set) and raises ``SceneTooLarge`` (a ``ValueError``) naming the particle counts, the
estimate, its largest parts and the free memory. ``max_particles`` (``Numerics``) replaces that comparison by a plain
limit on the particle count, for those who mean to build a scene the estimate refuses.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from .boundary.sampling import lattice_step, wall_layers
from .devices import resolve_device
from .errors import SceneTooLarge
from .flow.setup import fluid_capacity
from .launches import split_ranges
from .neighbours import neighbour_list
from .neighbours.grid import MAX_CELLS
from .neighbours.neighbour_list import default_capacity, skin_list_capacity
from .neighbours.row_build import RowBuild, rows_per_axis, segment_layout
from .options import Numerics
from .solvers.dfsph.kernels import RESIDUAL_PARTS

#: the most particles (fluid plus wall) any scene may have: ids, indices and list entries are int32
MAX_PARTICLE_INDEX = 2**31 - 1
#: bytes of one ``State`` per fluid particle: positions, velocities, position_carry (vec3, 12 B each), masses, ids,
#: densities, pressures, density_carry (4 B each)
STATE_BYTES = 3 * 12 + 5 * 4
#: bytes per point of a ``wp.HashGrid`` reserved for it: point_cells and point_ids (int32) for 1.5x the points, twice
#: (warp/native/hashgrid.cpp, the radix sort's double buffer)
GRID_BYTES_PER_POINT = 2 * 2 * 4 * 3 // 2
#: bytes per cell of a ``wp.HashGrid``: cell_starts and cell_ends (int32)
GRID_BYTES_PER_CELL = 8
#: share of the free memory a build may take by the estimate: the rest is left for what it does not count (the frame
#: writers' host copies, a retry's saved State, Warp's modules, other processes)
MEMORY_FRACTION = 0.8
#: NumPy bytes per fluid particle while the builder runs: the lattice and its meshgrid, the hydrostatic column and
#: pressure, masses and velocities (float64) in their parts and concatenated, and the float32 copies for the device
#: (the largest set alive at once, measured with tracemalloc: docs/user_guide.md#errors-and-limits)
HOST_BYTES_PER_FLUID = 200
#: NumPy bytes per wall particle while the builder runs: positions, normals and volumes (float64) in their parts and
#: concatenated, the cell order's keys and permuted copies, the float32 copies and the wall-cell flags of the list
HOST_BYTES_PER_WALL = 200


@dataclass
class MemoryEstimate:
    """What building and running a scene takes (``estimate``).

    Attributes:
        fluid_particles, wall_particles: the counts the build will make
        device: the Warp device's name
        device_bytes: bytes of the arrays allocated on the device (by ``Simulation``: two States, the Model's walls,
            the solver with its neighbour grid and list)
        host_bytes: bytes of the NumPy arrays the build holds at its peak on the host
        device_parts, host_parts: name -> bytes of each share (what the message lists, largest first)
        cells: cells of the neighbour grid
    """

    fluid_particles: int
    wall_particles: int
    device: str
    device_bytes: int
    host_bytes: int
    device_parts: dict = field(default_factory=dict)
    host_parts: dict = field(default_factory=dict)
    cells: int = 0

    @property
    def particles(self) -> int:
        return self.fluid_particles + self.wall_particles

    @property
    def is_cpu(self) -> bool:
        return self.device == "cpu"

    @property
    def host_total_bytes(self) -> int:
        """Bytes the host must hold: the build's NumPy arrays, plus the device's arrays on the CPU."""
        return self.host_bytes + (self.device_bytes if self.is_cpu else 0)

    def largest_parts(self, count: int = 3) -> str:
        parts = {**{f"{k} ({self.device})": v for k, v in self.device_parts.items()},
                 **{f"{k} (host, during the build)": v for k, v in self.host_parts.items()}}
        top = sorted(parts.items(), key=lambda kv: -kv[1])[:count]
        return ", ".join(f"{name} {format_bytes(b)}" for name, b in top)


def format_bytes(n: float) -> str:
    """``n`` bytes as '1.5 GB' (powers of 1000)."""
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if abs(n) >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{int(n)} B"


# ---- counts ---------------------------------------------------------------------------------------------------
def _axis_sites(lo: float, hi: float, spacing: float) -> np.ndarray:
    """The coordinates (m) ``sampling._axis_coordinates`` lays along [lo, hi] (one axis: a 1-D array)."""
    d = lattice_step(lo, hi, spacing)
    return lo + (np.arange(round((hi - lo) / d)) + 0.5) * d


def tank_wall_count(lower, upper, spacing: float, layers: int, dim: int, periodic_axes=()) -> tuple[int, int]:
    """(wall particles of ``sampling.sample_tank``, lattice sites of the cross-section it lays out to find them: the
    box's lattice across every axis but the first), from the axes' coordinates alone: the box's sites minus those
    strictly inside [lower, upper] on every axis."""
    sites, inside, section = 1, 1, 1
    for a in range(dim):
        coords = _axis_sites(lower[a], upper[a], spacing)
        n_in = int(np.count_nonzero((coords > lower[a]) & (coords < upper[a])))
        n_out = 0 if a in periodic_axes else 2 * layers  # outside layers: strictly below lower or above upper
        sites *= len(coords) + n_out
        section *= len(coords) + n_out if a > 0 else 1
        inside *= n_in
    return sites - inside, section


def obstacle_wall_count(lower, upper, spacing: float, layers: int, dim: int) -> int:
    """Particles of ``sampling.sample_solid_box``: the box's lattice minus its core, the sites deeper than ``layers``
    spacings on every axis (depth min(x - lower, upper - x), as the sampling computes it)."""
    total, core = 1, 1
    for a in range(dim):
        coords = _axis_sites(lower[a], upper[a], spacing)
        depth = np.minimum(coords - lower[a], upper[a] - coords)
        total *= len(coords)
        core *= int(np.count_nonzero(depth >= layers * spacing))
    return total - core


def fluid_count(scene) -> int:
    """Fluid particles of ``scene``'s blocks (``SceneDescription._block_counts``) and fluid meshes (their lattice,
    found when the mesh was added), as a Python int."""
    blocks = sum(math.prod(scene._block_counts(b.lower, b.upper)) for b in scene.fluid_blocks)
    return blocks + sum(len(f.points) for f in getattr(scene, "fluid_meshes", ()))


def particle_counts(scene, support_ratio: float) -> tuple[int, int]:
    """(fluid, wall) particles the build of ``scene`` makes with h = ``support_ratio`` x spacing (a mesh obstacle
    counted as the shell of its bounding box: at least as many as its sampling makes)."""
    dx = scene.spacing
    layers = wall_layers(support_ratio * dx, dx)
    walls = 0
    if scene.tank is not None:
        walls += tank_wall_count(scene.tank.lower, scene.tank.upper, dx, layers, scene.dim, scene.periodic)[0]
    for ob in scene.obstacles:
        walls += obstacle_wall_count(ob.lower, ob.upper, dx, layers, scene.dim)
    for ob in getattr(scene, "mesh_obstacles", ()):  # at most the shell of its bounding box
        walls += obstacle_wall_count(ob.lower, ob.upper, dx, layers, scene.dim)
    return fluid_count(scene), walls


def _grid_cells(scene, h: float, layers: int) -> int:
    """Cells of the neighbour grid (``grid_dimensions`` of the builder's extent; without a tank, that of the blocks'
    and obstacles' boxes grown by their span on every side, as the builder grows its points'), capped as the grid
    caps them."""
    dx = scene.spacing
    if scene.tank is not None:
        lo = np.asarray(scene.tank.lower, float) - (layers + 1) * dx
        hi = np.asarray(scene.tank.upper, float) + (layers + 1) * dx
    else:
        boxes = [*scene.fluid_blocks, *scene.obstacles, *getattr(scene, "fluid_meshes", ()),
                 *getattr(scene, "mesh_obstacles", ())]
        lo = np.min([b.lower for b in boxes], axis=0)
        hi = np.max([b.upper for b in boxes], axis=0)
        span = hi - lo
        lo, hi = lo - span, hi + span
    dims = [max(1, math.ceil((hi[a] - lo[a]) / h) + 2) for a in range(scene.dim)]
    cells = math.prod(dims)
    return min(cells, MAX_CELLS)


# ---- bytes ----------------------------------------------------------------------------------------------------
def estimate(scene, numerics, device) -> MemoryEstimate:
    """The ``MemoryEstimate`` of building ``scene`` (a ``SceneDescription``) with the resolved ``numerics``
    (``Numerics.resolve``) on ``device`` (a ``wp.Device`` or its name). Allocates nothing per particle."""
    dim, dx = scene.dim, scene.spacing
    ratio = float(numerics.support_ratio)
    h = ratio * dx
    layers = wall_layers(h, dx)
    n, nb = particle_counts(scene, ratio)
    if getattr(scene, "emitters", ()):  # the arrays hold the flow's capacity (warpsph.flow.setup)
        n = fluid_capacity(scene, numerics, n, nb)[0]
    cells = _grid_cells(scene, h, layers)
    dev = {"two States": 2 * STATE_BYTES * n, "fluid grid": GRID_BYTES_PER_POINT * n + GRID_BYTES_PER_CELL * cells}
    if nb:
        dev["walls (Model)"] = 28 * nb
        dev["wall grid"] = GRID_BYTES_PER_POINT * nb + GRID_BYTES_PER_CELL * cells
    capacity = 0
    moving_walls = bool(nb) and scene.has_moving_solids  # the list's own copy of the walls in their grid's order
    if numerics.neighbour_list:
        capacity = int(numerics.neighbour_capacity or default_capacity(ratio, dim))
        dev[f"neighbour list (neighbour_capacity = {capacity} slots per particle)"] = (
            4 * capacity * n + 20 * n + (12 * nb if moving_walls else 0) + cells)
        if numerics.neighbour_skin:  # None (unresolved, no device): no skin list
            skin = skin_list_capacity(numerics.neighbour_capacity, ratio, numerics.neighbour_skin, dim)
            dev[f"Verlet skin list ({skin} slots per particle)"] = 4 * skin * n + 20 * n
        if not str(_device_name(device)).startswith("cpu") and n < neighbour_list.ROW_BUILD_BELOW:
            rows = rows_per_axis(h * (1.0 + float(numerics.neighbour_skin or 0.0)), h)
            segments = segment_layout(len(scene.periodic), dim, rows)[1]
            dev[f"row build's scratch ({segments} segments per particle)"] = (
                RowBuild.bytes_per_particle(segments, bool(nb)) * n)
    # per wall particle: the solver's wall pressures and velocities (16 B) and the wall sums of its form: the float
    # scatter's (20 B), the gather's listed flags (4 B, with the list) or the fixed-point scatter's int64 sums
    # (8 B weight, 8 B pressure for WCSPH, 24 B velocity)
    sums = getattr(numerics, "wall_sums", None)
    if sums == "fixed_point":
        wall_sums = 8 + 24 + (8 if numerics.solver == "wcsph" else 0)
    elif sums == "gather":
        wall_sums = 4 if numerics.neighbour_list else 0
    else:
        wall_sums = 20
    if numerics.solver == "dfsph":
        dev["solver scratch"] = 32 * n + (16 + wall_sums) * nb
        ranges = split_ranges(getattr(numerics, "cpu_threads", None) or 1, n)
        if ranges > 1:  # the residual's int64 parts, a copy per range after the first (warpsph.launches.Split)
            dev[f"residual sums of {ranges} CPU thread ranges"] = 8 * RESIDUAL_PARTS * (ranges - 1)
        if numerics.gradient_cache and capacity:
            dev["gradient cache (12 B per list slot)"] = 12 * capacity * n
        if getattr(numerics, "chebyshev_spectral_radius", 0.0):  # the Chebyshev pass's previous increments
            dev["Chebyshev increments (4 B per fluid particle)"] = 4 * n
        dev["reordering scratch"] = 4 * n
    else:
        dev["solver scratch"] = 12 * n + (16 + wall_sums) * nb
    host = {"fluid lattice": HOST_BYTES_PER_FLUID * n}
    if scene.tank is not None:
        walls_of_tank, section = tank_wall_count(scene.tank.lower, scene.tank.upper, dx, layers, dim, scene.periodic)
        host["tank sampling"] = (16 * dim + 2) * (walls_of_tank + section)
    if nb:
        host["wall arrays"] = HOST_BYTES_PER_WALL * nb
    name = str(_device_name(device))
    return MemoryEstimate(fluid_particles=n, wall_particles=nb, device=name, device_bytes=sum(dev.values()),
                          host_bytes=sum(host.values()), device_parts=dev, host_parts=host, cells=cells)


def estimate_memory(scene, solver: str = "wcsph", device=None, **numerics) -> MemoryEstimate:
    """What ``scene.build(device, solver, **numerics)`` would take, without building anything: the particle counts
    and the device and host bytes by part (``MemoryEstimate``). ``scene``: a ``Scene`` or ``SceneDescription``;
    ``device``: None for Warp's current device; ``numerics``: ``Scene.build``'s keywords (checked as there)."""
    wp_device = resolve_device(device)
    resolved = Numerics(solver=solver, **numerics).resolve(scene.dim, wp_device, scene.has_moving_solids)
    return estimate(scene, resolved, wp_device)


def _device_name(device) -> str:
    import warp as wp

    return str(wp.get_device(device))


# ---- free memory ----------------------------------------------------------------------------------------------
def host_available_bytes() -> int | None:
    """Bytes the host can still give this process: /proc/meminfo's MemAvailable (else free pages by sysconf), capped
    by a cgroup's limit less its usage where one is set (a container's OOM killer counts that); None if unknown."""
    available = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    available = int(line.split()[1]) * 1024
                    break
    except OSError:
        pass
    if available is None:
        try:
            available = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (AttributeError, ValueError, OSError):
            return None
    for limit_file, usage_file in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                                   ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                                    "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        try:
            with open(limit_file) as f:
                limit = f.read().strip()
            with open(usage_file) as f:
                usage = int(f.read().strip())
        except (OSError, ValueError):
            continue
        if limit.isdigit() and int(limit) < 1 << 60:  # "max" or a huge number: no limit
            available = min(available, max(int(limit) - usage, 0))
    return available


def device_free_bytes(device) -> tuple[int | None, int | None]:
    """(free, total) bytes of a CUDA device (``wp.Device.free_memory``, ``total_memory``); (None, None) for the CPU,
    whose memory is the host's (``host_available_bytes``)."""
    import warp as wp

    d = wp.get_device(device)
    if not d.is_cuda:
        return None, None
    return int(d.free_memory), int(d.total_memory)


# ---- the guard --------------------------------------------------------------------------------------------------
def check(scene, numerics, device, *, host_available=None, device_free=None) -> MemoryEstimate:
    """The ``MemoryEstimate`` of ``scene``, or ``SceneTooLarge`` if the build would not fit: more particles than
    ``numerics.max_particles`` when that is set, else more bytes than the free memory of the device (CUDA) or of the
    host (the build's arrays, and on the CPU the device's too). ``host_available`` and ``device_free`` (bytes)
    replace the measured free memory (tests)."""
    est = estimate(scene, numerics, device)
    total = est.particles
    if total > MAX_PARTICLE_INDEX:
        raise SceneTooLarge(f"the scene has {est.fluid_particles:,} fluid and {est.wall_particles:,} wall particles "
                            f"at spacing {scene.spacing:g} m, more than the {MAX_PARTICLE_INDEX:,} that int32 ids "
                            f"and indices can address; use a larger spacing", estimate=est)
    limit = numerics.max_particles
    what = (f"{est.fluid_particles:,} fluid and {est.wall_particles:,} wall particles at spacing {scene.spacing:g} m "
            f"(estimated {format_bytes(est.device_bytes)} on {est.device} and {format_bytes(est.host_bytes)} on the "
            f"host during the build; largest parts: {est.largest_parts()})")
    if limit is not None:
        if total > limit:
            raise SceneTooLarge(f"the scene has {what}: more than max_particles = {limit:,}; raise max_particles or "
                                f"use a larger spacing", estimate=est)
        return est
    if est.is_cpu:
        free, total_mem = (host_available_bytes() if host_available is None else host_available), None
    elif device_free is not None:
        free, total_mem = device_free, None
    else:
        free, total_mem = device_free_bytes(device)
    share = f"{MEMORY_FRACTION:.0%} of"
    need = est.host_total_bytes if est.is_cpu else est.device_bytes
    if free is not None and need > MEMORY_FRACTION * free:
        of = f" (of {format_bytes(total_mem)})" if total_mem else ""
        where = "the host (the CPU device's arrays and the build's)" if est.is_cpu else est.device
        raise SceneTooLarge(f"the scene has {what}: {format_bytes(need)} exceed {share} the {format_bytes(free)} "
                            f"free{of} on {where}. Use a larger spacing or a smaller neighbour_capacity, or pass "
                            f"max_particles (>= {total:,}) to build it anyway", estimate=est)
    if not est.is_cpu:
        host_free = host_available_bytes() if host_available is None else host_available
        if host_free is not None and est.host_bytes > MEMORY_FRACTION * host_free:
            raise SceneTooLarge(f"the scene has {what}: the build's {format_bytes(est.host_bytes)} of host arrays "
                                f"exceed {share} the host's {format_bytes(host_free)} free. Use a larger spacing, or "
                                f"pass max_particles (>= {total:,}) to build it anyway", estimate=est)
    return est
