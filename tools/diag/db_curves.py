import sys, ast
import numpy as np
from warpsph.validation import dam_break as db
front, height = db.measured_points()
rows = {}
for label, num in (("wcsph", {}), ("dfsph", {"solver": "dfsph"}), ("dfsph a.05", {"solver": "dfsph", "alpha": 0.05}),
                   ("dfsph normal+imp", {"solver": "dfsph", "wall_artificial_viscosity": "normal", "wall_impact_pressure": True}),
                   ("wcsph normal+imp", {"wall_artificial_viscosity": "normal", "wall_impact_pressure": True})):
    run = db.run_dim(3, 0, "cpu", **num)
    T = run.t * np.sqrt(2 * db.G / run.a)
    rows[label] = np.interp(front[:, 0], T, run.front / run.a)
print("T     exp   " + " ".join(f"{k:>16s}" for k in rows))
for i, (t, z) in enumerate(front):
    print(f"{t:5.2f} {z:5.2f} " + " ".join(f"{rows[k][i]:16.2f}" for k in rows))
