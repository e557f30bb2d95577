"""What-if: the DFSPH Pareto points and stress set-ups with wall_impact_pressure=True (CPU)."""
import sys, time, csv
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1]))
import warp as wp
wp.config.quiet = True
import pareto, stress
which = sys.argv[1]
if which == "pareto":
    pts = pareto.sweep_2d()
    for name, (solver, n, changes) in pts.items():
        if solver != "dfsph":
            continue
        for extra in ({"wall_impact_pressure": True},):
            r = pareto.run_point(name, solver, n, {**changes, **extra}, 2, "cpu", None)
            print(f"{name:28s} impact: front {r['front_error']:.4f} height {r['height_error']:.4f} cpu {r['process_cpu_time_s']:.1f} clamped {r['clamped']} {r['status']}", flush=True)
else:
    for name, key, changes in stress.default_setups():
        if changes["solver"] != "dfsph" or "3d" in key:
            continue
        for cfl in stress.CFL_FACTORS["dfsph"]:
            sim, scene, duration = stress.build(key, cfl, {**changes, "wall_impact_pressure": True})
            r = stress.classify(sim, scene, duration)
            print(f"{name:36s} cfl {cfl:4.2f}: {r['class']:8s} clamped {r['clamped']} dens {r['max_density_error']:.3f}", flush=True)
