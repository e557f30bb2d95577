import json, sys
for f in sys.argv[1:]:
    r = json.load(open(f))
    for x in (r['results'] if isinstance(r, dict) else r):
        d = x.get('details', {})
        extra = {k: (round(d[k], 3) if isinstance(d[k], float) else d[k]) for k in ('clamped', 'best_delay', 'error_with_best_delay', 'impact_T_sim', 'plateau_sim') if k in d and d[k] is not None}
        print(f"{x['case'][:45]:45s} {x['value']*100:7.2f} % (tol {x['tolerance']*100:.2f}) n={x['particles']} {'ok' if x['value']<=x['tolerance'] else 'FAIL'} {extra} wall {x['wall_time']:.0f}s")
