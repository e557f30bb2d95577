"""A box held fixed, submerged in water at rest: the force the fluid exerts on it (``Simulation.obstacle_forces``)
against Archimedes' principle.

Set-up (a = 0.1 m, the box's side): water D = 3a deep in a tank 4a wide (2D; 3a x 3a in 3D) and 4a high, the box
[1.5a, 2.5a] x [a, 2a] (3D: [a, 2a]^3), clear of the walls and a below the free surface. The fluid fills the tank
around the box (blocks around it, ``blocks_around``) and starts at the hydrostatic pressure of its depth below the
free surface, p = rho0 g (D - y) (every particle's mass and density from the solver's ``initial_densities``: the
blocks' own start would put the block under the box at the pressure of its own top). Then T_SETTLE = 2 sqrt(D/g)
at rest, and the force is read after every substep of the next AVERAGE_TIME and averaged over time, each substep
weighted by its dt; the window grows by AVERAGE_TIME until the average's standard error is at most
STANDARD_ERROR_TARGET of the tolerance (0.5 %), up to MAX_AVERAGE_TIME.

Result (the y component F_y of the force, its time average): ``buoyancy_<d>d``, |F_y / (rho0 g V) - 1|, target
TOLERANCE = 2 %.

Why a time average weighted by dt over a window of physical time: DFSPH's wall force is the impulse its pressure
solves gave in a step over that step's dt, and it jumps from step to step (the spread of one substep's force is
10-40 % of rho0 g V at levels 0-1 and up to 50x in the 240-row 2D tank at level 3, where steps shortened by a
fast particle carry the largest impulses per second); an unweighted mean of 20 substeps missed by 15 % there
(H100, the density solve's share of the force: 0.85 over 20 substeps; over 1000, 1.80 unweighted and 0.976 weighted).
WCSPH's force moves by under 0.2 % over the window.

The force the pairs give the box is the weight of the fluid it displaces at the fluid's mass per lattice cell,
rho_f = m / dx^dim (the walls carry the fluid's weight, Newton's third law). That is rho0 because the kernel is
normalised on the lattice (``SolverConfig.kernel_scale``): each particle carries m = rho dx^dim of the volume dx^dim
it fills (rho its starting density, above rho0 by WCSPH's hydrostatic compression, about 0.3 % here). With the
kernel normalised over the continuum instead, the same dynamics need m = rho0 V0, V0 = 1 / sum_lattice W = 0.964 dx^2
(0.967 dx^3) at h = 2 dx, and the box would feel 3-4 % less than rho0 g V. Measured on the CPU at level 0:
F_y / (rho0 g V) = 1.0037 (2D, a/10) and 1.0024 (3D, a/6); F_y / (rho_f g V) = 1.0012 and 1.0001
(docs/moving_boundaries.md#validation).

Details: the x force and the torque about the box's centre (zero by symmetry), the viscous part, the tank's force
and the sum of all walls' forces against the fluid's weight M g (Newton's third law), one substep's spread of the
force over the window and the standard error of its time average (``batch_standard_error``), rho_f and
F_y / (rho_f g V).

Levels: a / dx = 10, 20, 40, 80 (2D); 6, 8, 12, 16 (3D).
"""

from __future__ import annotations

import numpy as np

from ..scene import Scene
from ..solvers import solver_class
from ._common import Stopwatch, check_level, check_numerics, counting_clamps, figure_name, save_figure, tag_results
from .report import CaseResult

SIDE = 0.1  # a, m: the box's side
DEPTH = 3.0 * SIDE  # D, m: the water depth
G = 9.81
RHO0 = 1000.0
DIVISIONS = {2: (10, 20, 40, 80), 3: (6, 8, 12, 16)}  # a / dx per level
T_SETTLE = 2.0 * np.sqrt(DEPTH / G)  # s
AVERAGE_TIME = 0.25  # s: the shortest window the force is averaged over, and the step it is lengthened by
MAX_AVERAGE_TIME = 2.0  # s: the longest window
#: the window is lengthened until the time average's standard error is at most this fraction of TOLERANCE (or the
#: window is MAX_AVERAGE_TIME long): a figure whose noise is as large as its tolerance cannot tell a pass from a miss
STANDARD_ERROR_TARGET = 0.25
BATCHES = 10  # runs of the window whose means give the time average's standard error (details)
#: the target (the task's 2 %)
TOLERANCE = 0.02


def blocks_around(lower, upper, hole_lower, hole_upper) -> list[tuple[tuple, tuple]]:
    """The box [lower, upper] (m, dim entries) without the box [hole_lower, hole_upper] inside it, as at most 2 dim
    boxes (lower, upper) that touch but do not overlap: along each axis in turn the slabs below and above the hole,
    the rest narrowed to the hole's extent on that axis."""
    lo, hi = list(lower), list(upper)
    blocks = []
    for a in range(len(lo)):
        if hole_lower[a] > lo[a]:
            blocks.append((tuple(lo), tuple(hi[:a] + [hole_lower[a]] + hi[a + 1:])))
        if hole_upper[a] < hi[a]:
            blocks.append((tuple(lo[:a] + [hole_upper[a]] + lo[a + 1:]), tuple(hi)))
        lo[a], hi[a] = max(lo[a], hole_lower[a]), min(hi[a], hole_upper[a])
    return blocks


def batch_standard_error(values: np.ndarray, steps: np.ndarray, batches: int = BATCHES) -> float:
    """The standard error of the dt-weighted time average of ``values`` (one per substep, ``steps`` their dt in s),
    by batch means: the window cut into ``batches`` runs of consecutive substeps of about equal time, each run's
    weighted mean a sample (so the substeps' correlation within a run does not count as independence). NaN with
    fewer substeps than batches."""
    if len(values) < batches:
        return float("nan")
    ends = np.cumsum(steps) / np.sum(steps)
    labels = np.minimum((ends * batches - 1e-12).astype(int), batches - 1)
    means = np.array([np.average(values[labels == b], weights=steps[labels == b]) for b in range(batches)
                      if np.any(labels == b)])
    return float(np.std(means, ddof=1) / np.sqrt(len(means)))


def hydrostatic_start(sim, surface: float) -> None:
    """Puts every fluid particle of ``sim`` at the hydrostatic pressure rho0 |g| (surface - y) of its height y
    (gravity along -y; ``surface`` in m): its mass and density as the solver starts a lattice block at that
    pressure (``Solver.initial_densities``)."""
    m = sim.model
    y = sim.state.positions.numpy()[:, 1].astype(np.float64)
    g = float(np.linalg.norm(m.coefficients.gravity.numpy()[0]))
    pressure = m.rest_density * g * np.maximum(surface - y, 0.0)
    rho = solver_class(m.config.solver).initial_densities(pressure, m.rest_density, m.numerics.state_equation,
                                                          float(m.coefficients.stiffness.numpy()[0]))
    sim.state.masses.assign((rho * m.particle_volume).astype(np.float32))
    sim.state.densities.assign(rho.astype(np.float32))


def make_scene(dim: int, spacing: float) -> tuple[Scene, tuple, tuple]:
    """The scene at ``spacing`` (m) and its box (lower, upper)."""
    a = SIDE
    if dim == 2:
        tank = ((0.0, 0.0), (4 * a, 4 * a))
        box = ((1.5 * a, a), (2.5 * a, 2 * a))
        water = ((0.0, 0.0), (4 * a, DEPTH))
    else:
        tank = ((0.0, 0.0, 0.0), (3 * a, 4 * a, 3 * a))
        box = ((a, a, a), (2 * a, 2 * a, 2 * a))
        water = ((0.0, 0.0, 0.0), (3 * a, DEPTH, 3 * a))
    scene = Scene(dim=dim, spacing=spacing, rest_density=RHO0)
    scene.add_tank(*tank)
    scene.add_obstacle_box(*box)
    for lo, hi in blocks_around(*water, *box):
        scene.add_fluid_block(lo, hi)
    return scene, box[0], box[1]


def run_dim(dim: int, level: int, device=None, out_dir=None, numerics: dict | None = None) -> list[CaseResult]:
    numerics = numerics or {}
    spacing = SIDE / DIVISIONS[dim][level]
    scene, lo, hi = make_scene(dim, spacing)
    sim = scene.build(device=device, **counting_clamps(numerics))
    hydrostatic_start(sim, DEPTH)
    clock = Stopwatch()
    sim.advance_to(T_SETTLE)
    samples, steps = [], []
    volume = float(np.prod(np.asarray(hi) - np.asarray(lo)))  # m^dim
    archimedes = RHO0 * G * volume  # N (N/m in 2D)
    window = AVERAGE_TIME
    while True:
        while sim.time < T_SETTLE + window:
            start = sim.time
            sim.substep()
            steps.append(sim.time - start)
            box_force, *_, tank_force = sim.obstacle_forces()
            samples.append((box_force.force, box_force.viscous_force, box_force.torque, tank_force.force))
        error = batch_standard_error(np.array([f[1] for f, *_ in samples]), np.array(steps)) / archimedes
        if error <= STANDARD_ERROR_TARGET * TOLERANCE or window >= MAX_AVERAGE_TIME - 1e-9:
            break
        window += AVERAGE_TIME
    wall = clock.elapsed
    steps = np.array(steps)  # s, each substep's dt
    weights = steps / steps.sum()  # each substep's share of the window's time
    force, viscous, torque, tank = (np.array([s[k] for s in samples]) for k in range(4))
    masses = sim.state.masses.numpy().astype(np.float64)
    rho_f = float(masses.mean()) / spacing**dim  # kg/m^3, the fluid's mass per lattice cell
    f_y = float(weights @ force[:, 1])
    weight = float(masses.sum()) * G
    walls = float(weights @ (force[:, 1] + tank[:, 1]))  # what the fluid exerts on all walls: -M g at rest
    common = dict(spacing=spacing, particles=sim.fluid_count, wall_time=wall, device=str(sim.model.device))
    details = {"side_over_dx": DIVISIONS[dim][level], "settle_time_s": T_SETTLE, "average_time_s": window,
               "average_substeps": len(steps),
               "force_y_N": f_y, "rho0_g_V_N": archimedes, "rho_f_kg_m3": rho_f,
               "force_over_rho0_g_V": f_y / archimedes, "force_over_rho_f_g_V": f_y / (rho_f * G * volume),
               "force_y_spread": float(np.std(force[:, 1]) / archimedes),  # one substep's, unweighted
               "force_y_standard_error": error,
               "force_y_unweighted_mean_over_rho0_g_V": float(force[:, 1].mean()) / archimedes,
               "force_x_over_rho0_g_V": float(weights @ force[:, 0]) / archimedes,
               "viscous_y_over_rho0_g_V": float(weights @ viscous[:, 1]) / archimedes,
               "torque_about_centre_N_m": (weights @ torque).tolist(),
               "tank_force_y_N": float(weights @ tank[:, 1]), "fluid_weight_N": weight,
               "walls_minus_weight_over_weight": (walls + weight) / weight,
               "max_speed_m_s": float(np.linalg.norm(sim.velocities(), axis=1).max()),
               "substeps": sim.substeps, "clamped": sim.clamped_count, "unit": "N" if dim == 3 else "N/m"}

    def draw(fig):
        ax = fig.subplots(1, 1)
        ax.plot(np.cumsum(steps), force[:, 1] / archimedes, "-", lw=0.7, label="F_y / (rho0 g V), each substep")
        ax.axhline(f_y / archimedes, color="C1", label="time average")
        ax.axhline(1.0, color="k", ls="--", label="rho0 g V")
        ax.axhline(rho_f / RHO0, color="0.5", ls=":", label="rho_f g V")
        ax.set_xlabel("t - T_settle (s)")
        ax.legend()
        ax.set_title(f"buoyancy {dim}D, a/dx = "
                                                                            f"{DIVISIONS[dim][level]}")
    path, note = save_figure(out_dir, figure_name(f"buoyancy_{dim}d", numerics), draw)
    if note:
        details["figure_note"] = note
    return [
        CaseResult(case=f"buoyancy_{dim}d", metric="|F_y / (rho0 g V) - 1|", value=abs(f_y / archimedes - 1.0),
                   tolerance=TOLERANCE, **common, details=details, figure=path,
                   definition=f"Box {SIDE} m submerged in water at rest: the time-averaged vertical force of "
                              "Simulation.obstacle_forces against rho0 g V."),
    ]


def run(level: int = 0, device=None, out_dir=None, dims=(2, 3), numerics: dict | None = None) -> list[CaseResult]:
    """The submerged box at ``level`` for each of ``dims``; ``numerics``: Scene.build keywords (None: the defaults),
    recorded in the details and marked in the case name (``buoyancy_2d[dfsph]``)."""
    level = check_level(level, len(DIVISIONS[2]) - 1)
    numerics = check_numerics(numerics)
    results = []
    for dim in dims:
        results += run_dim(dim, level, device, out_dir, numerics)
    return tag_results(results, numerics)
