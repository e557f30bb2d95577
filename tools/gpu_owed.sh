#!/usr/bin/env bash
# GPU measurements, each step writing under $OUT (default ./gpu_owed) so that what finished comes back even if the
# call runs out of time. Run from the repository root on a CUDA machine with Warp importable, e.g.
#     OUT=/tmp/out bash tools/gpu_owed.sh framegraphs dfsph_mi2      # what is still owed after session 13
#     OUT=/tmp/out bash tools/gpu_owed.sh suite pareto2d               # any subset
# Steps (suite, gradcache, pareto2d, pareto3d, level3 ran on one H200 in session 13: docs/figures/gpu_s13/):
#   suite        the CUDA test cases (pytest -k cuda; xdist and pytest-timeout if installed)
#   gradcache    DFSPH with and without Numerics.gradient_cache at 6.4e4 and 1e6 fluid particles (tools/speed/ab_numerics.py)
#   pareto2d     the 2D run-time-against-error sweep on the GPU (tools/pareto.py --device cuda, wall time)
#   pareto3d     the 3D sweep on the periodic slice (a/8 to a/32)
#   level3       the GPU-sized validation levels, both solvers (warpsph validate --level 3)
#   framegraphs  [owed] frame graphs off / largest graph 32 / 4, short runs and steady state (tools/speed/ab_frame_graphs.py)
#   dfsph_mi2    [owed] DFSPH with 2 forced density iterations at level 3: Poiseuille (160 across) and Kleefsman, what
#                blocks min_iterations=2 as DFSPH's default (docs/dfsph.md)
# Each step's stdout and stderr go to $OUT/<step>.txt; a step that fails does not stop the next. Keep the number of
# files under $OUT small: the device returns only a limited count (session 13 lost the report.json files that way).
set -u
OUT="${OUT:-gpu_owed}"
mkdir -p "$OUT"
steps=("$@")
[ ${#steps[@]} -eq 0 ] && steps=(framegraphs dfsph_mi2)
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
        framegraphs)
            for mode in short steady; do
                for variant in plain 32 4 plain 32 4; do
                    python3 tools/speed/ab_frame_graphs.py "$variant" "$mode" cuda
                done
            done > "$OUT/framegraphs.txt" 2>&1 ;;
        dfsph_mi2)
            for case in poiseuille kleefsman; do
                python3 -m warpsph validate "$case" --level 3 --device cuda --numerics solver=dfsph \
                    --numerics min_iterations=2
            done > "$OUT/dfsph_mi2.txt" 2>&1 ;;
        *)
            echo "unknown step '$step'; steps: suite gradcache pareto2d pareto3d level3 framegraphs dfsph_mi2" >&2 ;;
    esac
    tail -n 3 "$OUT/$step"*.txt 2>/dev/null
done
