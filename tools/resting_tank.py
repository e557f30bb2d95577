"""How still a resting tank stays: the figures of docs/physics.md#fluid-at-rest, for any numerics.

The tank of scenes/hydrostatic.py (2D: H = 0.1 m deep, 0.2 m wide, dx = H / ``--divisions``; 3D with ``--dim 3``: H
by H, dx = H / 8 unless given), run ``--time`` s with the numerics given as ``key=value``. Figures:

* displacement: the largest distance of a particle from its start over the run, in dx (read every 20 substeps);
* speed: the largest particle speed after the first second (or after half the run, if shorter), in sqrt(g H),
  read every substep;
* L2: the relative L2 of the layer pressures averaged over every substep of the last second (or of the last half
  of a shorter run), as the hydrostatic validation case defines it (warpsph.validation.hydrostatic: rows
  floor(y / dx) of the positions at the start of the average, H = max y + dx/2, the layers 0.1 H <= y <= 0.9 H);
* iterations: density (and divergence) solve iterations per substep;
* ms/substep: the wall time of the substeps alone (host reads excluded), after a warm-up build and step.

``--no-side-walls``: the same layer periodic across (the floor its only wall, no corners where the surface meets a
wall). ``--map``: also prints, per row of the start lattice (top first), the mean displacement (x and y, in dx) at
the end of the run of the columns nearest the side walls and of the middle one.

    PYTHONPATH=. python tools/resting_tank.py [--time 10] [--divisions 20] [--dim 2] [--device cpu] [--no-side-walls]
        [--map] [key=value ...]

Prints one JSON line (after the map).
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
G = 9.81
DEPTH = 0.1  # m


def parse_value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def measure(dim: int, divisions: int, duration: float, device, numerics: dict, side_walls: bool = True,
            show_map: bool = False) -> dict:
    import warp as wp

    from warpsph.cli.arguments import load_scene_module
    from warpsph.validation.hydrostatic import layer_profile, relative_l2

    wp.config.quiet = True
    module = load_scene_module(ROOT / "scenes" / "hydrostatic.py")
    dx = DEPTH / divisions
    width = 2.0 * DEPTH if dim == 2 else DEPTH

    def build():
        return module.make_scene(dim=dim, width=width, height=DEPTH, spacing=dx, side_walls=side_walls).build(
            device=device, solver="dfsph", **numerics)

    warm = build()  # compiles the kernels
    warm.substep()
    sim = build()
    start = sim.positions().astype(np.float64)
    speed_from = 1.0 if duration >= 2.0 else 0.5 * duration
    average_from = duration - min(1.0, 0.5 * duration)
    moved = speed = 0.0
    wall = 0.0
    substeps = 0
    rows = total = None
    averaged = 0
    while sim.time < duration:
        t0 = time.perf_counter()
        sim.substep()
        wp.synchronize_device(sim.model.device)
        wall += time.perf_counter() - t0
        substeps += 1
        if substeps % 20 == 0:
            moved = max(moved, float(np.linalg.norm(sim.positions() - start, axis=1).max()) / dx)
        if sim.time > speed_from:
            speed = max(speed, float(np.linalg.norm(sim.velocities(), axis=1).max()) / math.sqrt(G * DEPTH))
        if sim.time > average_from:
            if rows is None:
                rows = sim.positions().astype(np.float64)
                total = np.zeros(len(rows))
            total += sim.pressures().astype(np.float64)
            averaged += 1
    moved = max(moved, float(np.linalg.norm(sim.positions() - start, axis=1).max()) / dx)
    if show_map:
        print_map(start, sim.positions().astype(np.float64), dx)
    surface = float(rows[:, 1].max() + 0.5 * dx)
    y_l, p_l = layer_profile(rows, total / averaged, dx)
    p_exact = 1000.0 * G * (surface - y_l)
    middle = (y_l >= 0.1 * surface) & (y_l <= 0.9 * surface)
    stats = sim.solver_iterations()
    return {"numerics": numerics, "dim": dim, "divisions": divisions, "time_s": duration, "substeps": substeps,
            "displacement_dx": moved, "speed_sqrt_gH": speed,
            "l2_average": relative_l2(p_l[middle], p_exact[middle]),
            "density_iterations": stats["density_iterations_total"] / substeps,
            "divergence_iterations": stats["divergence_iterations_total"] / substeps,
            "density_iterations_most": stats["density_iterations_most"],
            "ms_per_substep": 1e3 * wall / substeps, "clamped": sim.clamped_count}


def print_map(start: np.ndarray, end: np.ndarray, dx: float) -> None:
    """Per start row (top first): the mean displacement (x, y; in dx) of the columns 0-2 and the last three (next
    to the side walls) and of the middle column, from the start lattice ``start`` to ``end`` ((N, 3) m)."""
    column = np.floor((start[:, 0] - start[:, 0].min()) / dx + 0.5).astype(int)
    row = np.floor((start[:, 1] - start[:, 1].min()) / dx + 0.5).astype(int)
    last = column.max()
    columns = [0, 1, 2, last // 2, last - 2, last - 1, last]
    shift = (end - start) / dx
    print("row  " + "  ".join(f"col {c:>3} (x, y)" for c in columns))
    for r in range(row.max(), -1, -1):
        cells = []
        for c in columns:
            mine = (row == r) & (column == c)
            cells.append(f"{shift[mine, 0].mean():+6.2f} {shift[mine, 1].mean():+6.2f}" if mine.any() else " " * 13)
        print(f"{r:>3}  " + "  ".join(f"{cell:>15}" for cell in cells))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--time", type=float, default=10.0, help="simulated s")
    parser.add_argument("--divisions", type=int, default=None, help="H / dx (2D: 20, 3D: 8)")
    parser.add_argument("--dim", type=int, default=2, choices=(2, 3))
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--no-side-walls", action="store_true", help="the layer periodic across: the floor only")
    parser.add_argument("--map", action="store_true", help="print the displacement map by row")
    parser.add_argument("numerics", nargs="*", help="Scene.build keywords, key=value (JSON values)")
    args = parser.parse_args(argv)
    numerics = {}
    for item in args.numerics:
        key, _, value = item.partition("=")
        numerics[key] = parse_value(value)
    divisions = args.divisions or (20 if args.dim == 2 else 8)
    print(json.dumps(measure(args.dim, divisions, args.time, args.device, numerics,
                             side_walls=not args.no_side_walls, show_map=args.map)), flush=True)


if __name__ == "__main__":
    sys.exit(main())
