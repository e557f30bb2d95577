"""DFSPH's resting tank read at the end and over 60 more substeps (docs/dfsph.md, "Hydrostatic pressure", session
12): settles the validation tank (warpsph/validation/hydrostatic.py) at levels given, then prints the layer-pressure
L2 (middle 80 % of the column, as the case defines it) at the end of the settling run, the mean, min and max of the
per-substep figure over 60 further substeps, the figure of the 60-substep time average, the largest speed (m/s),
the solver's iteration statistics and the time-averaged layer ratios p_l / (rho0 g (H - y_l)).

    PYTHONPATH=$PWD python tools/diag/dfsph_tank_boundary_rows.py '{"density_tolerance": 1e-4}' 0 1   # levels
    DIMS=2 ...                                          # only 2D (default 2,3)

Commit b821a26 holds the experiment it measured (two boundary-row conditions, reverted in cd6e243); CPU only.
"""
import sys, numpy as np, warp as wp
wp.config.quiet = True
from warpsph.validation.hydrostatic import simulate_tank, layer_profile, relative_l2, RHO0, G, DEPTH, DIVISIONS, MIDDLE
extra = eval(sys.argv[1]) if len(sys.argv) > 1 else {}
DIMS = [int(d) for d in __import__("os").environ.get("DIMS", "2,3").split(",")]
levels = [int(a) for a in sys.argv[2:]] or [0]
for dim in DIMS:
    for lev in levels:
        dx = DEPTH / DIVISIONS[dim][lev]
        sim, wall, _ = simulate_tank(dim, dx, "cpu", solver="dfsph", **extra)
        x = sim.positions(); p = sim.pressures()
        ys, ps = layer_profile(x, p, dx)
        H = x[:, 1].max() + dx / 2
        pe = RHO0 * G * (H - ys); sel = (ys >= MIDDLE[0] * H) & (ys <= MIDDLE[1] * H)
        end = relative_l2(ps[sel], pe[sel])
        acc = np.zeros_like(ps); per = []
        for k in range(60):
            sim.substep()
            x = sim.positions(); _, pk = layer_profile(x, sim.pressures(), dx)
            acc += pk; per.append(relative_l2(pk[sel], pe[sel]))
        avg = acc / 60
        v = np.abs(sim.velocities()).max()
        st = sim.solver.iteration_stats(); print("   iters", st, "substeps", sim.substeps)
        print(f"dim {dim} lev {lev}: end {100*end:.2f} %  per-step mean {100*np.mean(per):.2f} % (min {100*min(per):.2f} max {100*max(per):.2f})  60-step avg {100*relative_l2(avg[sel], pe[sel]):.2f} %  vmax {v:.4f} avg ratios", np.round(avg/pe, 3)[:14])
