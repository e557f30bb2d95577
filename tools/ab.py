"""Interleaved A/B timing of full substeps: two dam breaks of about N fluid particles (the bench's scene,
``warpsph.cli.bench.dam_break_scene``) built with different Scene.build keywords, their substeps alternated
(ABBA...) so that both see the same machine load. Prints the median and the minimum per substep of each (the
minimum resists load from other processes better) and their ratio. ``--cpu-clock wall`` for runs that split passes
over several host threads (``cpu_threads``): the thread clock sees only the calling thread's share.

    python tools/ab.py --n 1e5 --a reorder_every=0 --b reorder_every=10 [--shuffle] [--device cuda]
    python tools/ab.py --n 1e6 --device cuda --block-dims 128 256      # threads per block of every launch

--advance T runs T simulated seconds before timing. --shuffle permutes the particle arrays first (a mixed flow's
memory order; ids travel with the particles). On the CPU the clock is the thread's CPU time (see
warpsph.cli.bench.DeviceTimer), on CUDA device events.
"""
import argparse
import statistics

import numpy as np
import warp as wp

from warpsph import launches
from warpsph.cli.arguments import parse_assignments
from warpsph.cli.bench import DeviceTimer, dam_break_scene


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=float, default=1e4)
    ap.add_argument("--variant", default="default")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--warmup", type=int, default=12)
    ap.add_argument("--shuffle", action="store_true")
    ap.add_argument("--advance", type=float, default=0.0,
                    help="simulated seconds to run before timing (a developed flow: e.g. 0.1 for the dam break)")
    ap.add_argument("--a", nargs="*", default=[])
    ap.add_argument("--b", nargs="*", default=[])
    ap.add_argument("--cpu-clock", choices=("thread", "wall"), default="thread",
                    help="the CPU's clock: the calling thread's CPU time (resists load from other processes) or "
                         "the wall clock (what a run split over several threads, Numerics.cpu_threads, needs)")
    ap.add_argument("--block-dims", type=int, nargs=2, default=None, metavar=("A", "B"),
                    help="CUDA threads per block of the solvers' launches for A and for B (warpsph.launches."
                         "CUDA_BLOCK_DIM; default: Warp's 256 for both)")
    args = ap.parse_args()
    wp.config.quiet = True
    sims = []
    for kw in (parse_assignments(args.a, "--a"), parse_assignments(args.b, "--b")):
        sim = dam_break_scene(int(args.n), args.variant).build(device=args.device, **kw)
        if args.shuffle:
            perm = np.random.default_rng(0).permutation(sim.fluid_count)
            for name in ("positions", "velocities", "masses", "ids", "densities", "pressures"):
                arr = getattr(sim.state, name)
                arr.assign(arr.numpy()[perm])
        for _ in range(args.warmup):
            sim.substep()
        if args.advance > 0.0:
            sim.advance(args.advance)
        sims.append(sim)
    timer = DeviceTimer(sims[0].model.device, cpu_clock=args.cpu_clock)
    ts = [[], []]
    block_dims = args.block_dims or (None, None)
    for r in range(args.repeats):
        for k in ((0, 1) if r % 2 == 0 else (1, 0)):
            launches.CUDA_BLOCK_DIM = block_dims[k]
            ts[k] += timer.times(sims[k].substep, 1)
    launches.CUDA_BLOCK_DIM = None
    a, b = statistics.median(ts[0]), statistics.median(ts[1])
    print(f"n={sims[0].fluid_count} walls={sims[0].model.boundary_count} shuffle={args.shuffle} on {args.device}")
    ma, mb = statistics.fmean(ts[0]), statistics.fmean(ts[1])
    if args.block_dims:
        print(f"threads per block: A {block_dims[0]}, B {block_dims[1]}")
    print(f"A {args.a}: median {a:.3f} ms, mean {ma:.3f} ms, min {min(ts[0]):.3f} ms")
    print(f"B {args.b}: median {b:.3f} ms, mean {mb:.3f} ms, min {min(ts[1]):.3f} ms")
    print(f"B/A: median {b / a:.3f}, mean {mb / ma:.3f}, min {min(ts[1]) / min(ts[0]):.3f}")


if __name__ == "__main__":
    main()
