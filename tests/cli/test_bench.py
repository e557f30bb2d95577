"""``warpsph bench`` runs end to end on a small dam break and writes consistent JSON and CSV (no timing is checked)."""

import csv
import json
import math

import pytest

from warpsph.cli import bench as benchmark
from warpsph.cli import main


@pytest.mark.parametrize("variant,dim", [("default", 3), ("2d", 2)])
def test_dam_break_scene_holds_about_n_particles(variant, dim):
    scene = benchmark.dam_break_scene(3000, variant)
    assert scene.dim == dim
    counts = [scene._block_counts(b.lower, b.upper) for b in scene.fluid_blocks]
    n = sum(math.prod(c) for c in counts)
    assert 0.7 * 3000 <= n <= 3000  # floor per axis loses at most one layer each way


def test_bench_cli_writes_results(tmp_path, capsys):
    rc = main(["bench", "--device", "cpu", "--n", "600", "--repeats", "2", "--warmup", "1",
               "--variants", "default,no_walls", "--support-ratios", "default,2", "--out", str(tmp_path)])
    assert rc == 0
    data = json.loads((tmp_path / "bench_cpu.json").read_text())
    rows = data["rows"]
    assert [r["variant"] for r in rows] == ["default", "no_walls"]  # default ratio is 2: measured once
    for r in rows:
        assert r["fluid"] > 0 and r["substep_median_ms"] > 0
        # throughput from the mean substep, so rebuild and reorder steps count (the median leaves them out)
        assert r["particle_steps_per_s"] == pytest.approx(r["fluid"] / (r["substep_mean_ms"] * 1e-3))
        assert r["example"] == "ran"
        assert r["ratio_substep_over_example"] == pytest.approx(r["substep_median_ms"] / r["example_total_ms"])
        assert r["ratio_mean_substep_over_example"] == pytest.approx(r["substep_mean_ms"] / r["example_total_ms"])
        assert r["ratio_interleaved"] > 0  # substeps and example steps alternated: total over total
        # the same work as the example's three passes: with continuity density (the default) our density sum is
        # in the continuity pass, which is timed and counted
        assert r["density_method"] == "continuity" and r["continuity_ms"] > 0
        assert r["ratio_grid_density_accel_over_example"] == pytest.approx(
            (r["grid_density_ms"] + r["accelerations_ms"] + r["continuity_ms"]) / r["example_total_ms"])
        assert 5 < r["mean_fluid_neighbours"] < 33  # h = 2 dx: 26 lattice points within h in the bulk
    assert rows[0]["walls"] > 0 and rows[0]["mean_wall_neighbours"] > 0
    assert rows[1]["walls"] == 0 and rows[1]["mean_wall_neighbours"] == 0
    with (tmp_path / "bench_cpu.csv").open() as f:
        assert len(list(csv.DictReader(f))) == 2
    assert "substep ms" in capsys.readouterr().out


def test_bench_advances_the_flow_before_timing(tmp_path):
    """--advance runs the dam break that many simulated seconds before the timed substeps (a developed flow)."""
    rc = main(["bench", "--device", "cpu", "--n", "300", "--repeats", "1", "--warmup", "1", "--variants", "2d",
               "--support-ratios", "default", "--no-example", "--advance", "0.02", "--out", str(tmp_path)])
    assert rc == 0
    row = json.loads((tmp_path / "bench_cpu.json").read_text())["rows"][0]
    assert row["timed_from_s"] >= 0.02


def test_bench_names_and_sets_the_list_build(tmp_path, monkeypatch):
    """--list-build both measures each row by particle and by row on CUDA (the CPU builds by cell either way), says
    which build ran, and leaves the library's threshold as it was."""
    from warpsph.neighbours import neighbour_list

    monkeypatch.setattr(neighbour_list, "ROW_BUILD_BELOW", 12345)
    rc = main(["bench", "--device", "cpu", "--n", "300", "--repeats", "1", "--warmup", "1", "--variants", "2d",
               "--support-ratios", "default", "--no-example", "--list-build", "both", "--out", str(tmp_path)])
    assert rc == 0 and neighbour_list.ROW_BUILD_BELOW == 12345
    rows = json.loads((tmp_path / "bench_cpu.json").read_text())["rows"]
    assert [r["list_build"] for r in rows] == ["cell", "cell"]
    with benchmark.row_build_below(0):
        assert neighbour_list.ROW_BUILD_BELOW == 0
    with benchmark.row_build_below(None):
        assert neighbour_list.ROW_BUILD_BELOW == 12345


def test_bench_rejects_bad_options(capsys):
    assert main(["bench", "--device", "cpu", "--variants", "wavy"]) == 2
    assert main(["bench", "--device", "cpu", "--support-ratios", "9"]) == 2
    assert "error" in capsys.readouterr().err



def test_bench_times_dfsph_with_its_iterations_and_kernels(tmp_path, capsys):
    """DFSPH's row carries its iterations per substep and, with --kernels, the per-kernel table (the Jacobi passes
    among them) and the time per iteration."""
    import json

    assert main(["bench", "--device", "cpu", "--n", "600", "--variants", "2d", "--support-ratios", "default",
                 "--repeats", "3", "--warmup", "2", "--no-example", "--kernels", "--numerics", "solver=dfsph",
                 "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "source_pass" in out and "correction_pass" in out and "build_neighbour_list" in out
    row = json.loads((tmp_path / "bench_cpu.json").read_text())["rows"][0]
    assert row["solver"] == "dfsph" and row["density_iterations_per_substep"] > 0
    assert row["ms_per_iteration"] > 0 and abs(sum(k["share"] for k in row["kernels"]) - 1.0) < 1e-6
