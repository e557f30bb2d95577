"""Where and when do particles need the safety clamp in the coarse Kleefsman case? (diagnostic, not shipped)"""
import sys
import numpy as np
import warp as wp
wp.config.quiet = True
from warpsph.validation import kleefsman as K

level = int(sys.argv[1]) if len(sys.argv) > 1 else 0
numerics = dict(a.split("=") for a in sys.argv[2:])
for k, v in numerics.items():
    if v in ("True", "False"):
        numerics[k] = v == "True"
spacing = K.H / K.DIVISIONS[level]
sim = K.make_scene(spacing).build(device="cpu", **numerics)
lo, hi = np.zeros(3), np.array(K.TANK)
scale = np.sqrt(K.G / K.H)
last = 0
for T in np.arange(0.1, 6.01, 0.1):
    sim.advance_to(T / scale)
    c = sim.clamped_count
    if c != last:
        x = sim.positions()
        v = sim.velocities()
        on = [(name, int(np.sum(np.abs(x[:, a] - b) < 1e-6))) for a in range(3) for name, b in
              ((f"{'xyz'[a]}-", lo[a]), (f"{'xyz'[a]}+", hi[a]))]
        on = [o for o in on if o[1]]
        print(f"T={T:.1f} clamps +{c - last} (total {c}); on faces now: {on}; max |v| {np.abs(v).max():.2f} m/s",
              flush=True)
        last = c
print("total clamps", sim.clamped_count)
