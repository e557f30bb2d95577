#!/usr/bin/env bash
# The GPU measurements owed since session 9 (no device machine could be started in sessions 10-12), in the order of
# the closing notes, each step writing under $OUT (default ./gpu_owed) so that what finished comes back even if the
# call runs out of time. Run from the repository root on a CUDA machine with Warp importable, e.g.
#     OUT=/tmp/out bash tools/gpu_owed.sh            # every step
#     OUT=/tmp/out bash tools/gpu_owed.sh suite pareto2d
# Steps:
#   suite      the CUDA test cases (pytest -k cuda; xdist and pytest-timeout if installed)
#   gradcache  DFSPH with and without Numerics.gradient_cache at 6.4e4 and 1e6 fluid particles (tools/speed/ab_numerics.py)
#   pareto2d   the 2D run-time-against-error sweep on the GPU (tools/pareto.py --device cuda, wall time)
#   pareto3d   the 3D sweep on the periodic slice (a/8 to a/32)
#   level3     the GPU-sized validation levels, both solvers (warpsph validate --level 3)
# Each step's stdout and stderr go to $OUT/<step>.txt; a step that fails does not stop the next.
set -u
OUT="${OUT:-gpu_owed}"
mkdir -p "$OUT"
steps=("$@")
[ ${#steps[@]} -eq 0 ] && steps=(suite gradcache pareto2d pareto3d level3)
python3 -c "import warp as wp; wp.init(); print('warp', wp.__version__, [d.name for d in wp.get_cuda_devices()])" \
    > "$OUT/device.txt" 2>&1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv >> "$OUT/device.txt" 2>&1
for step in "${steps[@]}"; do
    echo "== $step $(date -u +%H:%M:%S)"
    case "$step" in
        suite)
            extra=()
            python3 -c "import xdist" 2>/dev/null && extra+=(-n 8)
            python3 -c "import pytest_timeout" 2>/dev/null && extra+=(--timeout 300)
            python3 -m pytest -q -p no:cacheprovider -k cuda "${extra[@]}" --junitxml="$OUT/cuda_suite.xml" tests/ \
                > "$OUT/suite.txt" 2>&1 ;;
        gradcache)
            for n in 64000 1000000; do
                python3 tools/speed/ab_numerics.py --device cuda --n "$n" --repeats 20 --advance 0.02 \
                    --a solver=dfsph gradient_cache=False --b solver=dfsph gradient_cache=True
            done > "$OUT/gradcache.txt" 2>&1 ;;
        pareto2d)
            python3 tools/pareto.py --device cuda --out "$OUT/pareto2d" > "$OUT/pareto2d.txt" 2>&1 ;;
        pareto3d)
            python3 tools/pareto.py --dim 3 --levels 8 12 16 24 32 --device cuda --out "$OUT/pareto3d" \
                > "$OUT/pareto3d.txt" 2>&1 ;;
        level3)
            python3 -m warpsph validate --level 3 --device cuda --out "$OUT/level3_wcsph" > "$OUT/level3_wcsph.txt" 2>&1
            python3 -m warpsph validate --level 3 --device cuda --numerics solver=dfsph --out "$OUT/level3_dfsph" \
                > "$OUT/level3_dfsph.txt" 2>&1 ;;
        *)
            echo "unknown step '$step'; steps: suite gradcache pareto2d pareto3d level3" >&2 ;;
    esac
    tail -n 3 "$OUT/$step"*.txt 2>/dev/null
done
