"""Substep benchmark: ``warpsph bench`` (and ``tools/bench.py``).

Times one full WCSPH substep (grid build, density/pressure, wall pressure, accelerations, CFL time step on the device,
integration) of a dam break holding about N fluid particles, and, on the same fluid positions with the same support
radius and grid, Warp's own SPH example (``warp/examples/core/example_sph.py``, shipped with warp-lang): its grid build
+ ``compute_density`` + ``get_acceleration`` (no walls, no integration). Method (see the project's device notes):
warm-up first (compilation and module load stay out), then the median of many repeats, each timed with CUDA events
on the device's stream (``wp.Event(enable_timing=True)``) or, on the CPU, with ``wp.synchronize_device`` around a
host clock. The dam break advances while it is timed, so repeats read fresh positions.

Scene: a column a x 2a x a/2 (3D; a x 2a in 2D) against the back wall of a tank 6a x 3a x a/2, a = 0.1 m, spacing
chosen so that the column holds about N particles; the tank's wall particles come on top (they are counted
separately). Variants: ``default`` (the scene as built, water viscosity, alpha 0.1), ``inviscid`` (nu = 0, alpha = 0:
no viscosity term compiled), ``no_walls`` (the same column without a tank: no wall loops compiled) and ``2d``.

Memory per fluid particle: on CUDA the growth of the device's memory pool (``wp.get_mempool_used_mem_current``)
from before the build to after the warm-up, which includes the hash grids and the wall particles; on the CPU (or
without a memory pool) the sum of the ``nbytes`` of the simulation's ``wp.array``s (hash-grid internals excluded).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import gc
import json
import math
import pathlib
import platform
import statistics
import sys
import time

import numpy as np
import warp as wp

from ..diagnostics.neighbourhood import neighbour_counts
from ..launches import recording_launches
from ..neighbours import neighbour_list
from ..options import DEFAULT_SUPPORT_RATIO
from ..scene import Scene
from .arguments import check_device, parse_assignments

COLUMN_WIDTH = 0.1  # a, m
VARIANTS = ("default", "inviscid", "no_walls", "2d")
CUDA_SIZES = (10_000, 100_000, 1_000_000, 10_000_000)
CPU_SIZES = (10_000, 100_000)
#: rough device bytes per fluid particle of a simulation (two States, scratch, hash grid with its sort buffers) and
#: per wall particle; used only to skip a size that cannot fit (measured sizes are reported separately)
EST_BYTES_PER_FLUID = 260
EST_BYTES_PER_WALL = 120
EST_BYTES_PER_EXAMPLE_PARTICLE = 120
#: the per-step neighbour list's bytes per fluid particle (Numerics.neighbour_list; 3D default capacity 52 + 2 counts)
EST_BYTES_PER_LIST = 4 * 54


# ---- scenes -----------------------------------------------------------------------------------------------------
def dam_break_scene(n: int, variant: str = "default"):
    """A dam break whose column holds about ``n`` fluid particles (see the module docstring)."""
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {', '.join(VARIANTS)}; got {variant!r}")
    if n < 1:
        raise ValueError(f"n (fluid particles) must be >= 1; got {n}")
    a = COLUMN_WIDTH
    nu = 0.0 if variant == "inviscid" else 1.0e-6
    if variant == "2d":
        spacing = math.sqrt(a * 2.0 * a / n)
        scene = Scene(dim=2, spacing=spacing, kinematic_viscosity=nu)
        scene.add_tank((0.0, 0.0), (6.0 * a, 3.0 * a))
        scene.add_fluid_block((0.0, 0.0), (a, 2.0 * a))
        return scene
    spacing = (a * 2.0 * a * 0.5 * a / n) ** (1.0 / 3.0)
    scene = Scene(dim=3, spacing=spacing, kinematic_viscosity=nu)
    if variant != "no_walls":
        scene.add_tank((0.0, 0.0, 0.0), (6.0 * a, 3.0 * a, 0.5 * a))
    scene.add_fluid_block((0.0, 0.0, 0.0), (a, 2.0 * a, 0.5 * a))
    return scene


def variant_numerics(variant: str) -> dict:
    return {"alpha": 0.0} if variant == "inviscid" else {}


# ---- timing -----------------------------------------------------------------------------------------------------
class DeviceTimer:
    """Times a callable on a Warp device: CUDA events on the device's current stream, else a synchronised host
    clock. ``times(fn, repeats)`` returns milliseconds per call, one entry per repeat.

    On the CPU, ``cpu_clock="thread"`` reads the calling thread's CPU time instead of the wall clock (Warp runs CPU
    kernels on the calling thread): time spent descheduled by other processes on a shared machine is left out, so
    A/B comparisons keep their meaning under load; the wall clock (default) is what a user waits."""

    def __init__(self, device, cpu_clock: str = "wall"):
        if cpu_clock not in ("wall", "thread"):
            raise ValueError(f"cpu_clock must be 'wall' or 'thread'; got {cpu_clock!r}")
        self.device = wp.get_device(device)
        self.cuda = self.device.is_cuda
        self._clock = time.perf_counter if cpu_clock == "wall" else time.thread_time
        if self.cuda:
            self._start = wp.Event(self.device, enable_timing=True)
            self._end = wp.Event(self.device, enable_timing=True)

    def times(self, fn, repeats: int) -> list[float]:
        out = []
        with wp.ScopedDevice(self.device):
            wp.synchronize_device(self.device)
            for _ in range(repeats):
                if self.cuda:
                    stream = wp.get_stream(self.device)
                    stream.record_event(self._start)
                    fn()
                    stream.record_event(self._end)
                    out.append(float(wp.get_event_elapsed_time(self._start, self._end, synchronize=True)))
                else:
                    t0 = self._clock()
                    fn()
                    wp.synchronize_device(self.device)
                    out.append((self._clock() - t0) * 1e3)
        return out


def summarise(ms: list[float]) -> dict:
    """Median, mean and spread (10th / 90th percentile) of per-repeat milliseconds. The mean counts the occasional
    expensive substep (a Verlet list rebuild, a reordering) that the median leaves out."""
    s = sorted(ms)

    def pct(q):
        return s[min(len(s) - 1, max(0, int(round(q * (len(s) - 1)))))]
    return {"median_ms": statistics.median(s), "mean_ms": statistics.fmean(s), "p10_ms": pct(0.1), "p90_ms": pct(0.9)}


# ---- Warp's example ---------------------------------------------------------------------------------------------
def load_warp_example():
    """Warp's SPH example module (kernels ``compute_density`` and ``get_acceleration``), or None if absent."""
    try:
        import warp.examples.core.example_sph as example
    except Exception:  # not shipped with this warp build, or its optional imports fail
        return None
    if not hasattr(example, "compute_density") or not hasattr(example, "get_acceleration"):
        return None
    return example


class WarpExample:
    """Warp's example kernels on copies of a fluid's positions and velocities, with its own hash grid of the same
    dimensions as ours, query radius = our support radius h (its ``smoothing_length`` is the support radius)."""

    def __init__(self, example, positions, velocities, h: float, spacing: float, grid_dims, device):
        self.ex, self.device, self.h = example, device, float(h)
        n = positions.shape[0]
        self.x = wp.clone(positions)
        self.v = wp.clone(velocities)
        self.rho = wp.zeros(n, dtype=wp.float32, device=device)
        self.a = wp.zeros(n, dtype=wp.vec3, device=device)
        self.grid = wp.HashGrid(*grid_dims, device=device)
        self.grid.reserve(n)
        mass = 1000.0 * spacing ** 3  # kg: water at the lattice spacing (values do not change the work done)
        self.density_normalization = 315.0 * mass / (64.0 * np.pi * self.h ** 9)
        self.pressure_normalization = -45.0 * mass / (np.pi * self.h ** 6)
        self.viscous_normalization = 45.0 * 1.0e-3 * mass / (np.pi * self.h ** 6)
        self.n = n

    def build_grid(self):
        self.grid.build(self.x, self.h)

    def density(self):
        wp.launch(self.ex.compute_density, dim=self.n, device=self.device,
                       inputs=[self.grid.id, self.x, self.rho, self.density_normalization, self.h])

    def acceleration(self):
        wp.launch(self.ex.get_acceleration, dim=self.n, device=self.device,
                       inputs=[self.grid.id, self.x, self.v, self.rho, self.a, 20.0, 1000.0, -9.81,
                               self.pressure_normalization, self.viscous_normalization, self.h])

    def all(self):
        self.build_grid()
        self.density()
        self.acceleration()


# ---- measurements -----------------------------------------------------------------------------------------------
def array_bytes(*objects) -> int:
    """Sum of nbytes of the distinct wp.arrays held (directly, or in tuples/lists/dataclass fields) by ``objects``."""
    seen, total = set(), 0

    def visit(v, depth=0):
        nonlocal total
        if isinstance(v, wp.array):
            if id(v) not in seen:
                seen.add(id(v))
                total += v.capacity if hasattr(v, "capacity") else v.size * wp.types.type_size_in_bytes(v.dtype)
        elif isinstance(v, (tuple, list)) and depth < 2:
            for x in v:
                visit(x, depth + 1)
        elif hasattr(v, "__dict__") and depth < 1 and not isinstance(v, type):
            for x in vars(v).values():
                visit(x, depth + 1)
    for o in objects:
        for v in vars(o).values():
            visit(v)
    return total


def mempool_used(device) -> int | None:
    if not device.is_cuda or not getattr(device, "is_mempool_supported", False):
        return None
    try:
        return int(wp.get_mempool_used_mem_current(device))
    except (RuntimeError, ValueError):
        return None


def free_memory(device) -> int | None:
    if device.is_cuda:
        return getattr(device, "free_memory", None)
    try:
        import os

        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def time_graph(sim, timer: DeviceTimer, repeats: int) -> dict:
    """Two clocked substeps captured in one graph (``wp.ScopedCapture``; the States ping-pong back to where they
    started) and timed by replay: launch overhead out, and proof that a substep holds no host synchronisation (a
    capture fails on one). The clock's end time is set once, outside the graph, as a run's frame graphs replay their
    substeps against the frame's end. Reordering is off while captured (its host-side counter would change the parity
    of the swaps)."""
    every = sim.reorder_every
    sim.reorder_every = 0
    try:
        sim.clock.set_end_time(math.inf)
        with wp.ScopedCapture(device=sim.model.device) as capture:
            sim._clocked_substep()
            sim._clocked_substep()
        graph = capture.graph
        wp.capture_launch(graph)  # warm replay
        ms = summarise(timer.times(lambda: wp.capture_launch(graph), repeats))
    except Exception as e:  # a capture may fail on old drivers or if something syncs: report, do not abort
        return {"graph": f"capture failed: {type(e).__name__}: {e}"[:200]}
    finally:
        sim.reorder_every = every
    return {"graph": "ran", "graph_substep_median_ms": ms["median_ms"] / 2.0}


def kernel_table(sim, substeps: int) -> list[dict]:
    """Per-kernel times of ``substeps`` plain substeps of ``sim`` (after the caller's warm-up), per substep: one row
    per kernel (its name without Warp's decorations), in launch order, with its launches, threads, the bytes of the
    arrays it was given (``warpsph.launches.launch_bytes``: what one streaming pass would move) and its time, plus
    the hash grid's own build (Warp's native sort and cell kernels). CUDA: every kernel timed on the device with
    ``wp.timing_begin`` (CUDA events per activity); CPU: host time around each launch (CPU launches run to
    completion), the grid build timed apart."""
    device = wp.get_device(sim.model.device)
    grid = sim.solver.search.grid
    sim.clock.set_end_time(math.inf)  # once, as a run's frame does: the rows are the substeps' own launches
    if device.is_cuda:
        wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
    try:
        with recording_launches() as log:
            for _ in range(substeps):
                sim._clocked_substep()
    finally:
        results = wp.timing_end() if device.is_cuda else []
    rows = {}
    for record in log:
        row = rows.setdefault(record.kernel, {"kernel": _short_kernel_name(record.kernel), "launches": 0,
                                              "threads": record.threads, "array_bytes": record.array_bytes,
                                              "ms": 0.0})
        row["launches"] += 1
        row["ms"] += 1e3 * record.host_seconds
    if device.is_cuda:  # device times by name: ours by their key, the rest (the grid's sorts) by their own name
        for row in rows.values():
            row["ms"] = 0.0
        native = {}
        for r in results:
            key = next((k for k in rows if k in r.name), None)
            if key is not None:
                rows[key]["ms"] += r.elapsed
            else:
                entry = native.setdefault(r.name, {"kernel": r.name[:60], "launches": 0, "threads": 0,
                                                   "array_bytes": 0, "ms": 0.0})
                entry["launches"] += 1
                entry["ms"] += r.elapsed
        table = list(rows.values()) + list(native.values())
    else:
        timer = DeviceTimer(device)
        grid_ms = statistics.median(timer.times(lambda: grid.build(sim.state.positions), max(substeps, 3)))
        table = [{"kernel": "hash grid build (native)", "launches": substeps, "threads": sim.fluid_count,
                  "array_bytes": 0, "ms": grid_ms * substeps}] + list(rows.values())
    total = sum(r["ms"] for r in table) or 1.0
    for r in table:
        r["launches"] = r["launches"] / substeps
        r["ms"] = r["ms"] / substeps
        r["share"] = r["ms"] * substeps / total
    return table


def _short_kernel_name(key: str) -> str:
    """A kernel key without the factory's decoration: ``make_x__locals__name_hash`` -> ``name``."""
    name = key.rsplit("__locals__", 1)[-1]
    head, _, tail = name.rpartition("_")
    return head if head and len(tail) == 8 and all(c in "0123456789abcdef" for c in tail) else name


def format_kernel_table(table: list[dict]) -> str:
    lines = [f"  {'kernel':<34} {'launches':>8} {'threads':>9} {'MB':>8} {'ms/substep':>11} {'share':>6}"]
    for r in table:
        lines.append(f"  {r['kernel'][:34]:<34} {r['launches']:>8.2f} {r['threads']:>9} {r['array_bytes'] / 1e6:>8.1f} "
                     f"{r['ms']:>11.4f} {100 * r['share']:>5.1f}%")
    lines.append(f"  {'total':<34} {'':>8} {'':>9} {'':>8} {sum(r['ms'] for r in table):>11.4f}")
    return "\n".join(lines)


def measure(n: int, variant: str, support_ratio, device, repeats: int, warmup: int, example, numerics: dict,
            graph: bool = False, kernels: bool = False, advance: float = 0.0) -> dict:
    """One row: our substep and phases, Warp's example on the same fluid, neighbour counts, memory. ``advance``:
    simulated seconds run after the warm-up and before timing (a developed flow instead of the column just
    released)."""
    dev = wp.get_device(device)
    row = {"variant": variant, "n_target": n, "device": str(dev), "device_name": getattr(dev, "name", str(dev))}
    free = free_memory(dev)
    est = EST_BYTES_PER_FLUID + (EST_BYTES_PER_LIST if numerics.get("neighbour_list") else 0)
    if free is not None and n * est > 0.8 * free:
        row["skipped"] = f"estimated {n * est / 2**30:.1f} GiB > 80% of {free / 2**30:.1f} GiB free"
        return row
    kw = {**variant_numerics(variant), **numerics}
    if support_ratio is not None:
        kw["support_ratio"] = support_ratio
    gc.collect()  # the previous row's simulation and example give their device memory back first
    wp.synchronize_device(dev)
    pool0 = mempool_used(dev)
    t0 = time.perf_counter()
    sim = dam_break_scene(n, variant).build(device=dev, **kw)
    row["build_s"] = time.perf_counter() - t0
    m, s = sim.model, sim.solver
    row["neighbour_list"] = ("off" if not m.config.neighbour_list else
                             f"skin {m.numerics.neighbour_skin:g}" if m.numerics.neighbour_skin > 0 else "on")
    if s.neighbours is not None:
        row["neighbour_list_bytes_per_fluid_particle"] = s.neighbours.nbytes / sim.fluid_count
        row["list_build"] = s.neighbours.build_form
    row.update({"dim": m.dim, "fluid": sim.fluid_count, "walls": m.boundary_count,
                "support_ratio": m.support_radius / m.spacing, "spacing_m": m.spacing,
                "grid_dims": "x".join(str(d) for d in m.grid_dims)})
    timer = DeviceTimer(dev)
    timer.times(sim.substep, warmup)  # compiles and loads every kernel
    pool1 = mempool_used(dev)
    if pool0 is not None and pool1 is not None:
        row["bytes_per_fluid_particle"] = (pool1 - pool0) / sim.fluid_count
        row["memory_method"] = "mempool growth (all device memory of the simulation)"
    else:
        held = [sim.state, sim._next, s, m, m.coefficients] + ([s.neighbours] if s.neighbours is not None else [])
        row["bytes_per_fluid_particle"] = array_bytes(*held) / sim.fluid_count
        row["memory_method"] = "sum of wp.array nbytes (hash grids excluded)"
    if advance > 0.0:
        sim.advance(advance)
    row["timed_from_s"] = float(sim.time)  # simulated time at the first timed substep
    sim.clock.set_end_time(math.inf)  # once, as a run's frame does: the timed substeps are its clocked substeps
    step = summarise(timer.times(sim._clocked_substep, repeats))
    row.update({f"substep_{k}": v for k, v in step.items()})
    row["particle_steps_per_s"] = sim.fluid_count / (step["mean_ms"] * 1e-3)  # the mean: rebuild steps included
    phase_repeats = max(3, repeats // 2)
    st = sim.state
    row["solver"] = m.config.solver
    row["grid_ms"] = summarise(timer.times(lambda: s.search.grid.build(st.positions), phase_repeats))["median_ms"]
    row["grid_density_ms"] = summarise(timer.times(lambda: s.compute_density(st), phase_repeats))["median_ms"]
    if hasattr(s, "compute_accelerations"):  # WCSPH's phases
        row["accelerations_ms"] = summarise(timer.times(lambda: s.compute_accelerations(st),
                                                        phase_repeats))["median_ms"]
    row["density_method"] = m.config.density
    if hasattr(s, "continuity_pass") and m.config.density == "continuity":  # the density sum is in the drift pass
        dt = wp.full(1, 1.0e-5, dtype=wp.float32, device=dev)
        row["continuity_ms"] = summarise(timer.times(lambda: s.continuity_pass(st, sim._next, dt, s.scratch),
                                                     phase_repeats))["median_ms"]
    before = sim.solver_iterations()
    steps_before = sim.substeps
    if kernels:
        row["kernels"] = kernel_table(sim, max(3, repeats // 5))
    if before:  # an iterating solver: iterations per substep, and the time per iteration from the kernel table
        after, done = sim.solver_iterations(), max(sim.substeps - steps_before, 1)
        for name in ("density", "divergence"):
            row[f"{name}_iterations_per_substep"] = (after[f"{name}_iterations_total"]
                                                     - before[f"{name}_iterations_total"]) / done
        if kernels:
            per_iteration = {"source_pass", "correction_pass", "solver_condition"}
            iterating = sum(r["ms"] for r in row["kernels"] if r["kernel"] in per_iteration)
            iterations = row["density_iterations_per_substep"] + row["divergence_iterations_per_substep"]
            row["ms_per_iteration"] = iterating / max(iterations + 4.0, 1.0)  # + the warm starts' passes
    if graph:
        row.update(time_graph(sim, timer, repeats))
    row["mean_fluid_neighbours"], row["mean_wall_neighbours"] = neighbour_counts(sim)
    if example is None or m.dim != 3:
        row["example"] = "not run (2D)" if m.dim != 3 else "not available in this warp"
        return row
    free = free_memory(dev)
    need = sim.fluid_count * EST_BYTES_PER_EXAMPLE_PARTICLE
    if free is not None and need > 0.8 * free:
        row["example"] = f"skipped: needs about {need / 2**30:.1f} GiB, {free / 2**30:.1f} GiB free"
        return row
    ex = WarpExample(example, st.positions, st.velocities, m.support_radius, m.spacing, m.grid_dims, dev)
    timer.times(ex.all, warmup)
    row["example"] = "ran"
    row["example_grid_ms"] = summarise(timer.times(ex.build_grid, phase_repeats))["median_ms"]
    row["example_density_ms"] = summarise(timer.times(ex.density, phase_repeats))["median_ms"]
    row["example_accelerations_ms"] = summarise(timer.times(ex.acceleration, phase_repeats))["median_ms"]
    total = summarise(timer.times(ex.all, repeats))["median_ms"]
    row["example_total_ms"] = total
    row["ratio_substep_over_example"] = step["median_ms"] / total
    row["ratio_mean_substep_over_example"] = step["mean_ms"] / total  # a Verlet list's rebuild steps included
    # one of ours, then one of the example's, repeated: both see the same load from other processes (a shared CPU's
    # timings drift by tens of per cent between runs; neighbours in time do not). Total over total, so a Verlet
    # list's rebuild steps count
    ours, theirs = [], []
    sim.clock.set_end_time(math.inf)
    for _ in range(repeats):
        ours += timer.times(sim._clocked_substep, 1)
        theirs += timer.times(ex.all, 1)
    row["ratio_interleaved"] = sum(ours) / sum(theirs)
    # the example's grid + density + accelerations against ours: grid + (summation density or the state equation)
    # + accelerations, plus the continuity pass where the density sum lives there (it also drifts the positions)
    if "accelerations_ms" in row:
        ours_same_work = row["grid_density_ms"] + row["accelerations_ms"] + row.get("continuity_ms", 0.0)
        row["ratio_grid_density_accel_over_example"] = ours_same_work / total
    del ex
    return row


# ---- output -----------------------------------------------------------------------------------------------------
COLUMNS = [("variant", "variant", "{}"), ("neighbour_list", "list", "{}"), ("list_build", "build", "{}"),
           ("fluid", "fluid", "{}"), ("walls", "walls", "{}"),
           ("support_ratio", "h/dx", "{:.2f}"), ("substep_median_ms", "substep ms", "{:.3f}"),
           ("substep_mean_ms", "mean ms", "{:.3f}"),
           ("particle_steps_per_s", "part-steps/s", "{:.3e}"), ("graph_substep_median_ms", "graph ms", "{:.3f}"),
           ("grid_ms", "grid", "{:.3f}"),
           ("grid_density_ms", "grid+dens", "{:.3f}"), ("accelerations_ms", "accel", "{:.3f}"),
           ("continuity_ms", "continuity", "{:.3f}"),
           ("example_total_ms", "warp ex ms", "{:.3f}"), ("ratio_substep_over_example", "ratio", "{:.2f}"),
           ("ratio_mean_substep_over_example", "mean ratio", "{:.2f}"),
           ("ratio_interleaved", "interleaved", "{:.2f}"),
           ("mean_fluid_neighbours", "nbrs", "{:.1f}"), ("mean_wall_neighbours", "wall nbrs", "{:.1f}"),
           ("bytes_per_fluid_particle", "B/particle", "{:.0f}")]


def format_table(rows: list[dict]) -> str:
    header = [c[1] for c in COLUMNS]
    body = []
    for r in rows:
        cells = []
        for key, _, fmt in COLUMNS:
            v = r.get(key)
            cells.append("-" if v is None else fmt.format(v))
        if "skipped" in r:
            cells = [r["variant"], str(r["n_target"]), "skipped: " + r["skipped"]] + [""] * (len(COLUMNS) - 3)
        body.append(cells)
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(header)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(header, widths))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(b, widths)) for b in body]
    return "\n".join(lines)


def write_results(rows: list[dict], meta: dict, out: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
    out.mkdir(parents=True, exist_ok=True)
    stem = f"bench_{meta['device'].replace(':', '')}"
    jpath, cpath = out / f"{stem}.json", out / f"{stem}.csv"
    jpath.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    keys = []
    for r in rows:
        keys += [k for k in r if k not in keys and k != "kernels"]  # the kernel tables are in the JSON
    with cpath.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    return jpath, cpath


# ---- command line -----------------------------------------------------------------------------------------------
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", default=None, help="Warp device (default: CUDA if present, else CPU)")
    p.add_argument("--n", type=float, nargs="+", default=None,
                   help="fluid particle counts (default: CUDA 1e4 1e5 1e6 1e7, CPU 1e4 1e5)")
    p.add_argument("--repeats", type=int, default=None, help="timed repeats per measurement (default CUDA 50, CPU 10)")
    p.add_argument("--warmup", type=int, default=20,
                   help="untimed substeps before timing (default 20: past the first reordering into cell order, "
                        "without which the neighbour list's writes scatter: 1e6 on an H100, list 4.1 ms after 3 "
                        "substeps, 1.8 ms after 25)")
    p.add_argument("--advance", type=float, default=0.0,
                   help="simulated seconds to run after the warm-up, before timing (default 0: the column just "
                        "released; e.g. 0.15 for the dam break's developed flow, where a Verlet list rebuilds often)")
    p.add_argument("--support-ratios", default="default,2",
                   help="comma-separated h/dx values; 'default' is Numerics' default (default: default,2)")
    p.add_argument("--variants", default=",".join(VARIANTS), help=f"comma-separated, of {', '.join(VARIANTS)}")
    p.add_argument("--numerics", action="extend", nargs="+", default=[], metavar="NAME=VALUE",
                   help="extra Scene.build keywords for every run (see warpsph.Numerics)")
    p.add_argument("--neighbour-list", default="default", choices=("default", "off", "on", "both"),
                   help="Numerics.neighbour_list for every row: default (Numerics' choice: on), off (grid queries "
                        "in every pass), on (one per-step neighbour list), or both (each row twice, list off then "
                        "on); a Verlet skin comes with --numerics neighbour_skin=0.1 (list rows only)")
    p.add_argument("--list-build", default="default", choices=("default", "particle", "row", "both"),
                   help="CUDA's neighbour-list build for every row: default (by row below "
                        "neighbour_list.ROW_BUILD_BELOW fluid particles, else by particle), particle, row, or both "
                        "(each row twice, by particle then by row); the CPU builds by cell whatever is given")
    p.add_argument("--no-example", action="store_true", help="do not time Warp's example")
    p.add_argument("--kernels", action="store_true",
                   help="also time every kernel of a substep (CUDA: device events per kernel; CPU: host time per "
                        "launch) and print the table")
    p.add_argument("--graph", action="store_true",
                   help="also time two substeps captured in a graph (wp.ScopedCapture) by replay")
    p.add_argument("--quick", action="store_true", help="one small size, default variant and ratio, 5 repeats")
    p.add_argument("--out", default="results/bench", help="folder for the JSON and CSV results (default results/bench)")


def parse_support_ratios(text: str) -> list:
    out = []
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        if item == "default":
            out.append(None)
            continue
        try:
            v = float(item)
        except ValueError:
            raise ValueError(f"--support-ratios: expected numbers or 'default'; got {item!r}") from None
        if not 1.0 <= v <= 6.0:
            raise ValueError(f"--support-ratios: h/dx must lie in [1, 6]; got {v}")
        out.append(v)
    if not out:
        raise ValueError("--support-ratios: give at least one value")
    return out


def run(args) -> int:
    wp.init()
    device = check_device(wp, args.device)
    dev = wp.get_device(device if device is not None else ("cuda" if wp.get_cuda_device_count() else "cpu"))
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    bad = [v for v in variants if v not in VARIANTS]
    if bad or not variants:
        raise ValueError(f"--variants: unknown {bad}; allowed: {', '.join(VARIANTS)}")
    ratios = parse_support_ratios(args.support_ratios)
    sizes = [int(x) for x in (args.n or (CUDA_SIZES if dev.is_cuda else CPU_SIZES))]
    if any(n < 1 for n in sizes):
        raise ValueError(f"--n: particle counts must be >= 1; got {sizes}")
    repeats = args.repeats or (50 if dev.is_cuda else 10)
    if args.quick:
        sizes = [int(args.n[0])] if args.n else [10_000 if dev.is_cuda else 2_000]
        variants, ratios, repeats = ["default"], [None], min(repeats, 5)
    if repeats < 1:
        raise ValueError(f"--repeats must be >= 1; got {repeats}")
    numerics = parse_assignments(args.numerics, "--numerics")
    if "neighbour_list" in numerics and args.neighbour_list != "default":
        raise ValueError("give the neighbour list either as --neighbour-list or as --numerics neighbour_list=..., "
                         "not both")
    # "default": Numerics' own choice (None: on)
    list_settings = {"default": [None], "off": [False], "on": [True], "both": [False, True]}[args.neighbour_list]
    # ROW_BUILD_BELOW for each measurement: None keeps the library's threshold
    build_settings = {"default": [None], "particle": [0], "row": [2**31 - 1], "both": [0, 2**31 - 1]}[args.list_build]
    example = None if args.no_example else load_warp_example()
    rows = []
    for variant in variants:
        dim = 2 if variant == "2d" else 3
        seen = set()
        for ratio in ratios:
            key = DEFAULT_SUPPORT_RATIO[dim] if ratio is None else ratio
            if key in seen:
                continue  # 'default' and its value given twice: measure once
            seen.add(key)
            for n in sizes:
                for listed in list_settings:
                    kw = numerics
                    if listed is not None:
                        kw = {**numerics, "neighbour_list": listed}
                        if not listed:
                            kw.pop("neighbour_skin", None)  # a skin belongs to the list's row only
                    for below in build_settings:
                        with row_build_below(below):
                            row = measure(n, variant, ratio, dev, repeats, args.warmup, example, kw,
                                          graph=args.graph, kernels=args.kernels, advance=args.advance)
                        row["support_ratio_requested"] = "default" if ratio is None else ratio
                        rows.append(row)
                        print(format_table([row]).splitlines()[-1], flush=True)
                        if "kernels" in row:
                            print(format_kernel_table(row["kernels"]), flush=True)
    meta = {"device": str(dev), "device_name": getattr(dev, "name", str(dev)), "warp": wp.__version__,
            "python": platform.python_version(), "repeats": repeats, "warmup": args.warmup, "numerics": numerics,
            "timing": "CUDA events, median of repeats" if dev.is_cuda else "synchronised host clock, median",
            "example": getattr(example, "__file__", None), "argv": sys.argv[1:]}
    jpath, cpath = write_results(rows, meta, pathlib.Path(args.out))
    print()
    print(f"warpsph bench on {meta['device_name']} ({meta['device']}), warp {meta['warp']}, median of {repeats}")
    print(format_table(rows))
    print(f"results: {jpath} {cpath}")
    return 0


@contextlib.contextmanager
def row_build_below(particles):
    """``warpsph.neighbours.neighbour_list.ROW_BUILD_BELOW`` set to ``particles`` (fluid particles; None: left as it
    is) while the block builds its simulation, then restored."""
    saved = neighbour_list.ROW_BUILD_BELOW
    if particles is not None:
        neighbour_list.ROW_BUILD_BELOW = int(particles)
    try:
        yield
    finally:
        neighbour_list.ROW_BUILD_BELOW = saved


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="warpsph bench", description=__doc__.splitlines()[0])
    add_arguments(p)
    args = p.parse_args(argv)
    try:
        return run(args)
    except ValueError as e:
        print(f"warpsph bench: error: {e}", file=sys.stderr)
        return 2
