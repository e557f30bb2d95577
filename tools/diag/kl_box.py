import sys
import numpy as np
import warp as wp
wp.config.quiet = True
from warpsph.validation import kleefsman as K
numerics = dict(a.split("=") for a in sys.argv[1:])
for k, v in numerics.items():
    if v in ("True", "False"):
        numerics[k] = v == "True"
sim = K.make_scene(K.H / 10).build(device="cpu", **numerics)
lo, hi = np.array(K.BOX_LOWER), np.array(K.BOX_UPPER)
scale = np.sqrt(K.G / K.H)
worst = 0
for T in np.arange(0.05, 6.01, 0.05):
    sim.advance_to(T / scale)
    x = sim.positions()
    inside = np.all((x > lo) & (x < hi), axis=1).sum()
    worst = max(worst, inside)
print("max particles inside the box at a sample:", worst, "clamps", sim.clamped_count)
