"""``warpsph run SCENE.py``: build a scene script's scene and simulate it, writing a USD cache."""

from __future__ import annotations

import pathlib
import sys

from ..io import usd as _usd
from ..simulation import PARTICLE_FORMATS, USD_MODES, frame_count
from .arguments import (
    PROG,
    CliError,
    check_device,
    check_numerics_names,
    load_scene_module,
    make_scene_from,
    parse_assignments,
    parse_attributes,
    positive,
)


def add_arguments(parser) -> None:
    """The USD output flags of ``warpsph run``."""
    parser.add_argument("--usd-mode", choices=USD_MODES, default="auto",
                        help="USD layout: single (one file, re-saved each frame), clips (one file per frame in "
                             "<out stem>_frames/, stitched by value clips) or auto (clips above 2e7 particle-frames; "
                             "default)")
    parser.add_argument("--particles", choices=PARTICLE_FORMATS, default="instancer",
                        help="particle format: instancer (a point instancer of spheres; default) or points "
                             "(UsdGeomPoints with widths, lighter)")
    parser.add_argument("--surface", action="store_true",
                        help="also reconstruct the fluid's surface at every frame and write it as /World/FluidSurface "
                             "(3D scenes; docs/rendering.md)")
    parser.add_argument("--surface-out", default=None, metavar="PATH",
                        help="with --surface: write the surface into this separate USD file instead of --out")


def default_output(scene_path: str) -> pathlib.Path:
    return pathlib.Path.cwd() / f"{pathlib.Path(scene_path).stem}.usdc"

def format_summary(s: dict) -> str:
    wall = float(s.get("wall_time_s", 0.0))
    sim_s = float(s.get("simulated_s", 0.0))
    rate = f"{sim_s / wall:.4g}" if wall > 0 else "inf"
    rows = [
        ("particles", f"{s['particles']}"),
        ("boundary particles", f"{s['boundary_particles']}"),
        ("substeps", f"{s['substeps']}"),
        ("frames", f"{s['frames']}"),
        ("wall time", f"{wall:.3f} s"),
        ("simulated", f"{sim_s:g} s ({rate} simulated s per wall s)"),
        ("clamped particles", f"{s['clamped']}"),
        *([("peak speed", f"{s['peak_speed']:.3g} m/s (the divergence guard's limit {s['speed_limit']:.3g} m/s)")]
          if "peak_speed" in s else []),
        ("inside obstacles", f"{s.get('obstacle_penetrations', 0)} (most at one check)"),
    ]
    for name in ("density", "divergence"):
        if f"{name}_iterations" in s:
            text = f"{s[f'{name}_iterations']} ({s[f'{name}_iterations_per_substep']:.2f} per substep)"
            per_frame = s.get(f"frame_{name}_iterations") or []
            if per_frame:
                text += (f"; per frame {min(per_frame)} to {max(per_frame)} "
                         f"(mean {sum(per_frame) / len(per_frame):.1f})")
            rows.append((f"{name} solver iterations", text))
    rows += [
        ("output", f"{s['output']}" if s.get("output") else "none"),
        *([("surface", f"{s['surface_output']}")] if s.get("surface_output") else []),
        ("device", f"{s['device']}" + ("" if "frame_graphs" not in s else
                                        ", frame graphs" if s["frame_graphs"] else ", no frame graphs")),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k + ':':<{width + 1}} {v}" for k, v in rows)

def cmd_run(args) -> int:
    duration = positive("--duration", args.duration, "seconds")
    fps = positive("--fps", args.fps, "frames per second")
    params = parse_assignments(args.set, "--set")
    numerics = parse_assignments(args.numerics, "--numerics")
    attributes = parse_attributes(args.attributes)

    out = args.out
    if out is None:
        out = default_output(args.scene)
    elif out.strip().lower() == "none":
        out = None
    if attributes and out is None:
        raise CliError("--attributes: needs an output file; it cannot be used with --out none")
    if args.surface_out is not None and not args.surface:
        raise CliError("--surface-out: needs --surface")
    if args.surface and out is None and args.surface_out is None:
        raise CliError("--surface: needs an output file (--out or --surface-out); it cannot be used with --out none")

    import warp as wp

    if out is not None:
        out = _usd.check_output_path(out)  # before any simulation: extension, folder exists and is writable
    try:
        frame_count(duration, fps)  # before the scene is built
    except ValueError as e:
        raise CliError(f"--duration/--fps: {e}") from None

    device = check_device(wp, args.device)
    check_numerics_names(numerics)
    module = load_scene_module(args.scene)
    scene = make_scene_from(module, params, args.scene)
    world = _mpi_world()
    if world is not None:  # started by mpiexec with several ranks: one scene over all of them
        return _run_distributed(args, world, scene, numerics, duration, fps, out, attributes)
    try:
        sim = scene.build(device=device, **numerics)
    except ValueError as e:
        first = str(e).split(" ", 1)[0].rstrip(":")
        raise CliError(f"--numerics {first}: {e}" if first in numerics else str(e)) from None
    if not args.quiet:
        print(f"{PROG}: {args.scene}: {sim.fluid_count} particles, {sim.model.boundary_count} boundary particles "
              f"on {sim.model.device}; {duration:g} s at {fps:g} fps -> {out if out is not None else 'no output'}",
              file=sys.stderr)
    if args.frame_graphs is not None:  # else Simulation's default (on on CUDA)
        sim.frame_graphs = args.frame_graphs
    summary = sim.run(duration=duration, fps=fps, out=out, attributes=attributes, progress=not args.quiet,
                      usd_mode=args.usd_mode, particles=args.particles, surface=args.surface,
                      surface_out=args.surface_out)
    print(f"{PROG}: summary")
    print(format_summary(summary))
    return 0


def _mpi_world():
    """MPI's world communicator where ``warpsph run`` was started by an MPI launcher with more than one rank, else
    None (nothing is imported unless a launcher's variables are set)."""
    from ..distributed import comm

    if not comm.launched_by_mpi():
        return None
    try:
        world = comm.world()
    except ImportError as e:
        raise CliError(str(e)) from None
    return world if world.Get_size() > 1 else None


def _run_distributed(args, world, scene, numerics, duration, fps, out, attributes) -> int:
    """``warpsph run`` under ``mpiexec -n K`` (K > 1): a ``DistributedSimulation`` (docs/distributed.md); rank 0
    writes the cache and prints the summary."""
    from ..distributed import DistributedSimulation

    if args.surface:
        raise CliError("--surface: not supported in a distributed run (mpiexec with several ranks); run the scene in "
                       "one process")
    solver = numerics.pop("solver", "wcsph")
    try:
        sim = DistributedSimulation(scene, device=args.device, solver=solver, comm=world, **numerics)
    except ValueError as e:
        raise CliError(str(e)) from None
    rank0 = world.Get_rank() == 0
    if rank0 and not args.quiet:
        print(f"{PROG}: {args.scene}: {sim.fluid_count} particles over {sim.ranks} ranks (slabs along "
              f"{'xyz'[sim.axis]}) on {sim.device} (rank 0); {duration:g} s at {fps:g} fps -> "
              f"{out if out is not None else 'no output'}", file=sys.stderr)
    summary = sim.run(duration=duration, fps=fps, out=out, attributes=attributes, progress=rank0 and not args.quiet,
                      usd_mode=args.usd_mode, particles=args.particles)
    if rank0:
        print(f"{PROG}: summary")
        print(format_summary(summary))
        print(f"  ranks: {summary['ranks']} (migrations from rank 0: {summary['migrated']}, rebalances "
              f"{summary['rebalances']})")
    return 0
