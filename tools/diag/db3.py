"""quick: 3D (or 2D) dam break front/height errors for numerics given as NAME=VALUE args; --level L --dim D"""
import sys, ast, time
from warpsph.validation import dam_break as db
args = sys.argv[1:]
level, dim = 0, 3
num = {}
i = 0
while i < len(args):
    if args[i] == "--level": level = int(args[i+1]); i += 2; continue
    if args[i] == "--dim": dim = int(args[i+1]); i += 2; continue
    k, v = args[i].split("=", 1)
    try: v = ast.literal_eval(v)
    except Exception: pass
    num[k] = v; i += 1
t = time.time()
run = db.run_dim(dim, level, "cpu", **num)
res = db.results_for(run, "x")
f, h = res[0], res[1]
print(f"{dim}D a/{db.DIVISIONS[dim][level]} {num}: front {f.value*100:.2f}% (shift {f.details['best_delay']:+.2f} -> {f.details['error_with_best_delay']*100:.2f}%) height {h.value*100:.2f}% clamps {run.clamped} substeps {run.substeps} {time.time()-t:.1f}s", flush=True)
