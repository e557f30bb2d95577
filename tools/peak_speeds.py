"""Peak particle speeds of a run against the divergence guard's reference speed, frame by frame.

Runs a scene with the speed guard off (``sim.speed_limit = inf``) and clamps counted (``clamp_policy="count"``). For
each frame it takes the run summary's ``frame_peak_speeds`` (the largest speed the guard read at its checks within
the frame) over the guard's reference speed (the speed its limit is ``SPEED_LIMIT_FACTOR`` times,
``warpsph.diagnostics.guard.speed_limit``). Every ``--every`` frames, and on every frame whose end state has a
particle above ``--detail`` times the reference, it prints one JSON line: the time, the frame's peak, how many fluid
particles are above 2, 3 and 4 times the reference at the frame's end, the total energy (kinetic + potential +
internal, ``warpsph.diagnostics.energies``) over the start's and the clamp count, and for a fast particle its id,
position, velocity, density and neighbourhood (fluid particles within h, their mean speed, how many are above twice
the reference). A last line summarises the run: the frames above the guard's factor, when, and the largest energy.
It answers whether a speed above the guard's limit is a divergence (the energy grows, fast particles multiply) or a
few particles of a sound flow (the energy falls, the peak passes within a few frames).

    PYTHONPATH=. python tools/peak_speeds.py scenes/dam_break.py --device cuda --duration 1 --fps 1000 \
        --set spacing=0.001 [--numerics key=value ...]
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


def neighbourhood(x: np.ndarray, v: np.ndarray, i: int, h: float, reference: float) -> dict:
    """Fluid particles within h of particle i (itself excluded): count, mean speed (m/s), count above 2x reference."""
    d = np.linalg.norm(x - x[i], axis=1)
    near = (d < h) & (np.arange(len(x)) != i)
    speeds = np.linalg.norm(v[near], axis=1)
    return {"fluid_within_h": int(near.sum()), "their_mean_speed": float(speeds.mean()) if len(speeds) else 0.0,
            "their_count_above_2x": int((speeds > 2.0 * reference).sum())}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scene")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--duration", type=float, default=1.0)
    parser.add_argument("--fps", type=float, default=50.0)
    parser.add_argument("--every", type=int, default=10, help="print every this many frames")
    parser.add_argument("--detail", type=float, default=3.0,
                        help="describe the fastest particle of a frame above this many times the reference speed")
    parser.add_argument("--set", nargs="*", default=[], help="scene parameters key=value")
    parser.add_argument("--numerics", nargs="*", default=[], help="numerics key=value")
    args = parser.parse_args(argv)

    import warp as wp

    from warpsph.cli.arguments import load_scene_module, parse_assignments
    from warpsph.diagnostics.energies import energies
    from warpsph.diagnostics.guard import SPEED_LIMIT_FACTOR, speed_limit

    wp.config.quiet = True
    module = load_scene_module(pathlib.Path(args.scene))
    numerics = {"clamp_policy": "count", **parse_assignments(args.numerics, "--numerics")}
    sim = module.make_scene(**parse_assignments(args.set, "--set")).build(device=args.device, **numerics)
    _, _, reference = speed_limit(sim.model, sim.state)
    sim.speed_limit = math.inf
    start_energy = energies(sim)["total"]
    h = sim.model.support_radius
    rows = []

    def on_frame(s, frame):
        v = s.state.velocities.numpy().astype(np.float64)
        speeds = np.linalg.norm(v, axis=1)
        i = int(np.argmax(speeds))
        ratio = float(speeds[i]) / reference
        if frame % args.every and ratio <= args.detail:
            return
        row = {"frame": frame, "t": round(s.time, 5), "end_peak_over_reference": round(ratio, 3),
               "above_2x": int((speeds > 2 * reference).sum()), "above_3x": int((speeds > 3 * reference).sum()),
               "above_4x": int((speeds > 4 * reference).sum()),
               "energy_over_start": round(energies(s)["total"] / start_energy, 5), "clamped": s.clamped_count}
        if ratio > args.detail:
            x = s.state.positions.numpy().astype(np.float64)
            s._refresh_density()
            row.update(id=int(s.state.ids.numpy()[i]), position=[round(float(c), 5) for c in x[i, :s.model.dim]],
                       velocity=[round(float(c), 4) for c in v[i, :s.model.dim]],
                       density=float(s.state.densities.numpy()[i]), **neighbourhood(x, v, i, h, reference))
        rows.append(row)

    t0 = time.perf_counter()
    summary = sim.run(args.duration, fps=args.fps, out=None, progress=False, on_frame=on_frame)
    peaks = np.asarray(summary["frame_peak_speeds"]) / reference
    for row in rows:
        if row["frame"] > 0:
            row["frame_peak_over_reference"] = round(float(peaks[row["frame"] - 1]), 3)
        print(json.dumps(row), flush=True)
    above = np.flatnonzero(peaks > SPEED_LIMIT_FACTOR)
    print(json.dumps({"scene": args.scene, "set": args.set, "numerics": numerics, "device": str(sim.model.device),
                      "fluid_particles": sim.fluid_count, "reference_speed": reference,
                      "guard_factor": SPEED_LIMIT_FACTOR, "substeps": summary["substeps"],
                      "wall_s": round(time.perf_counter() - t0, 1), "clamped": summary["clamped"],
                      "peak_over_reference": round(float(peaks.max()), 3),
                      "peak_at_s": round(float((np.argmax(peaks) + 1) / args.fps), 5),
                      "frames_above_guard": len(above),
                      "times_above_guard_s": [round(float((k + 1) / args.fps), 5) for k in above[:20]],
                      "frames_above_3x": int((peaks > 3.0).sum()), "frames_above_2x": int((peaks > 2.0).sum()),
                      "largest_energy_over_start": max(r["energy_over_start"] for r in rows)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
