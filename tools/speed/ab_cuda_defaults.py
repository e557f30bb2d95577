"""A/B of the CUDA defaults chosen in session 8: the neighbour list, frame graphs and the wall sums, each against its
alternative, on the 3D dam break (scenes/dam_break.py), both solvers; and whether two runs repeat bitwise.

    python tools/speed/ab_cuda_defaults.py                      # dx = 2.5 mm (64k fluid) and 1 mm (1M), cuda
    python tools/speed/ab_cuda_defaults.py --spacings 0.0025 --out results/ab_cuda.json

Method (steady state): each simulation first runs 3 frames (every graph batch size and parity captured, the
particles reordered into cell order, the kernels loaded), then 4 more frames of the same length are timed with a
synchronised host clock; each variant runs twice, interleaved, and both times are reported. The frame length is
4 x the spacing's ratio to 1 m in ms of simulated time (10 ms at 2.5 mm). ms/substep = wall time / substeps.
The repeat check runs the 3D dam break at dx = 5 mm (``--repeat-spacing``) to t = 0.1 s twice per wall-sum form
and compares positions. A CPU smoke run: ``--device cpu --spacings 0.02 --repeat-spacing 0.02``.
Session 8 (one NVIDIA H100 80GB HBM3, Warp 1.19.0): docs/speed_log.md.
"""
import argparse
import importlib.util
import json
import pathlib
import time

import numpy as np
import warp as wp

REPO = pathlib.Path(__file__).resolve().parents[2]

#: (setting, value of the default, value of the alternative)
SETTINGS = (("neighbour_list", True, False), ("frame_graphs", True, False), ("wall_sums", "gather", "scatter"))


def dam_break_module():
    spec = importlib.util.spec_from_file_location("dam_break", REPO / "scenes" / "dam_break.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def steady_state_run(sim, spacing):
    """(wall s, substeps) of 4 frames of ``sim`` after 3 untimed ones (every graph size and parity captured, the
    particles reordered, the kernels loaded); a frame is 4 x ``spacing`` (m) in ms of simulated time."""
    frame = 4.0 * spacing  # s of simulated time per frame (10 ms at 2.5 mm)
    for k in range(1, 4):
        sim.advance_to(k * frame)
    wp.synchronize()
    s0, t0 = sim.substeps, time.perf_counter()
    for k in range(4, 8):
        sim.advance_to(k * frame)
    wp.synchronize()
    return time.perf_counter() - t0, sim.substeps - s0


def timed_run(db, spacing, solver, setting, value, device):
    numerics = {} if setting == "frame_graphs" else {setting: value}
    scene = db.make_scene(dim=3, spacing=spacing)
    scene.kinematic_viscosity = 1.0e-6  # so that DFSPH's wall-velocity pass runs too
    sim = scene.build(device=device, solver=solver, **numerics)
    if setting == "frame_graphs":
        sim.frame_graphs = value
    seconds, substeps = steady_state_run(sim, spacing)
    return {"spacing_m": spacing, "fluid": sim.fluid_count, "walls": sim.model.boundary_count, "solver": solver,
            "setting": setting, "value": value, "substeps": substeps, "wall_s": seconds,
            "ms_per_substep": 1e3 * seconds / max(substeps, 1)}


def repeat_check(db, solver, form, device, spacing=0.005):
    runs = []
    for _ in range(2):
        scene = db.make_scene(dim=3, spacing=spacing)
        scene.kinematic_viscosity = 1.0e-6
        sim = scene.build(device=device, solver=solver, wall_sums=form)
        sim.advance_to(0.1)
        runs.append(sim.positions())
    return {"repeat": solver, "wall_sums": form, "bitwise": bool(np.array_equal(runs[0], runs[1])),
            "max_position_difference_m": float(np.abs(runs[0] - runs[1]).max())}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--spacings", type=float, nargs="+", default=[0.0025, 0.001])
    p.add_argument("--device", default="cuda")
    p.add_argument("--repeat-spacing", type=float, default=0.005, help="dx of the repeat check in m (default 5 mm)")
    p.add_argument("--out", default=None, help="JSON file for the rows")
    args = p.parse_args()
    wp.config.quiet = True
    db = dam_break_module()
    rows = []
    for spacing in args.spacings:
        for solver in ("wcsph", "dfsph"):
            for setting, default, alternative in SETTINGS:
                for value in (default, alternative, default, alternative):
                    rows.append(timed_run(db, spacing, solver, setting, value, args.device))
                    r = rows[-1]
                    print(f"{r['fluid']:>8} {solver:5} {setting:14} {str(value):8} {r['substeps']:5} substeps "
                          f"{r['ms_per_substep']:8.3f} ms/substep", flush=True)
    for solver in ("wcsph", "dfsph"):
        for form in ("gather", "scatter"):
            rows.append(repeat_check(db, solver, form, args.device, args.repeat_spacing))
            print(rows[-1], flush=True)
    if args.out:
        pathlib.Path(args.out).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
