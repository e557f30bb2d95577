"""Distributed runs against one process: 1, 2 and 4 MPI ranks (mpiexec, oversubscribed on CI's 2 cores) step the
2D and 3D dam breaks and a periodic channel with both solvers (tests/distributed/mpi_checks.py).

Tolerance: the ranks sum the same pairs in another order, so results agree to rounding, which the flow then grows.
How much it grows is measured here, not assumed: the single-process run is repeated from positions moved by one
float32 ulp along x, and the distributed runs must lie within 4x that spread (and within 4 ulps of the domain length
and the largest speed where the spread is smaller). DFSPH's Jacobi solves amplify rounding more than WCSPH does
(measured: a one-ulp start moves the 3D dam break's DFSPH positions by 2e-6 m after 9 substeps, WCSPH's by 2e-8 m).
A missing ghost exchange gives differences of order dx * 1e-2 and more."""

from __future__ import annotations

import importlib.util
import json
import os
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest

HERE = pathlib.Path(__file__).parent
sys.path.insert(0, str(HERE))

import cases

MPIEXEC = shutil.which("mpiexec", path=str(pathlib.Path(sys.executable).parent) + os.pathsep + os.environ["PATH"])
pytestmark = pytest.mark.skipif(importlib.util.find_spec("mpi4py") is None or MPIEXEC is None,
                                reason="needs mpi4py and mpiexec (pip install warpsph[mpi])")

#: the largest extent of each case's domain, m (a float32 ulp of it is the rounding of a coordinate)
DOMAIN_LENGTH = {"dam_break_2d": 0.4, "dam_break_3d": 0.4, "channel_2d": 0.08}


def ulp(value: float) -> float:
    return float(np.spacing(np.float32(value)))


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    import warp as wp

    tmp = tmp_path_factory.mktemp("distributed")
    references, spread = {}, {}
    for name, make in cases.CASES.items():
        for solver in cases.SOLVERS:
            # as the ranks run: no reordering into cell order, and a neighbour list built anew every substep (the
            # ranks' particles change slots at every exchange), else the sums' order differs from theirs
            sim = make().build(device="cpu", solver=solver, neighbour_skin=0.0)
            sim.reorder_every = 0
            sim.advance_to(cases.DURATION)
            moved = make().build(device="cpu", solver=solver, neighbour_skin=0.0)
            moved.reorder_every = 0
            x = moved.state.positions.numpy()
            x[:, 0] = np.nextafter(x[:, 0], np.float32(1.0))  # one ulp along x
            moved.advance_to(cases.DURATION)
            key = f"{name}.{solver}"
            references[f"{key}.positions"], references[f"{key}.velocities"] = sim.positions(), sim.velocities()
            spread[key] = (float(np.abs(moved.positions() - sim.positions()).max()),
                           float(np.abs(moved.velocities() - sim.velocities()).max()))
    np.savez(tmp / "references.npz", **references)
    del wp
    env = dict(os.environ, OMP_NUM_THREADS="1")
    command = [MPIEXEC, "-n", "4", sys.executable, str(HERE / "mpi_checks.py"), str(tmp / "references.npz"),
               str(tmp / "results.json"), str(tmp)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=240, env=env, check=False)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    out = json.loads((tmp / "results.json").read_text())
    out["spread"] = spread
    out["cache"] = str(tmp / "run.usda")
    return out


@pytest.mark.parametrize("ranks", (1, 2, 4))
@pytest.mark.parametrize("solver", cases.SOLVERS)
@pytest.mark.parametrize("case", tuple(cases.CASES))
def test_same_positions_as_one_process(results, case, solver, ranks):
    row = results["equality"][f"{case}.{solver}.{ranks}"]
    spread_x, spread_v = results["spread"][f"{case}.{solver}"]
    assert row["ids_match"]
    if ranks == 1:  # one rank runs the same launches in the same order as one process
        assert row["dx"] == 0.0 and row["dv"] == 0.0
        return
    assert row["dx"] <= max(4.0 * spread_x, 4.0 * ulp(DOMAIN_LENGTH[case])), (row, spread_x)
    assert row["dv"] <= max(4.0 * spread_v, 4.0 * ulp(row["speed"])), (row, spread_v)


@pytest.mark.parametrize("solver", cases.SOLVERS)
@pytest.mark.parametrize("case", tuple(cases.CASES))
def test_migration_and_rebalancing_happened(results, case, solver):
    for ranks in (2, 4):
        row = results["equality"][f"{case}.{solver}.{ranks}"]
        assert row["migrated"] > 0, row
        assert row["rebalances"] > 0 and row["bounds_moved"], row
    assert any(results["equality"][f"{c}.{s}.4"]["changed_rank"] > 0 for c in cases.CASES for s in cases.SOLVERS)


def test_divergence_on_one_rank_stops_every_rank(results):
    raised = results["divergence"]
    assert len(raised) == 4 and all(r is not None for r in raised), raised
    assert {r["quantity"] for r in raised} == {"speed"}
    assert all("rank(s) [2] of 4" in r["message"] for r in raised)


@pytest.mark.parametrize("solver", cases.SOLVERS)
def test_checkpoint_of_two_ranks_resumes_on_one_and_four(results, solver):
    row = results["checkpoint"][solver]
    spread_x, spread_v = results["spread"][f"dam_break_2d.{solver}"]
    for ranks in (1, 4):
        assert row[f"time_at_load.{ranks}"] == pytest.approx(0.5 * cases.DURATION, abs=0.0)
        assert row[f"substeps.{ranks}"] == row["substeps.continued"]
        assert row[f"dx.{ranks}"] <= max(4.0 * spread_x, 4.0 * ulp(DOMAIN_LENGTH["dam_break_2d"])), row
        assert row[f"dv.{ranks}"] <= max(4.0 * spread_v, 4.0 * ulp(row["speed"])), row


def test_rank_zero_writes_one_instancer_with_every_particle(results):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(results["cache"])
    instancers = [p for p in stage.Traverse() if p.IsA(UsdGeom.PointInstancer)]
    assert len(instancers) == 1
    frames = results["run"]["frames"]
    assert frames == 3
    last = stage.GetEndTimeCode()
    points = np.array(UsdGeom.PointInstancer(instancers[0]).GetPositionsAttr().Get(last))
    final = np.array(results["run"]["positions"])
    assert points.shape[0] == results["run"]["particles"] == len(final)
    np.testing.assert_allclose(points[:, :2], final, atol=1e-6)


def test_cli_run_under_mpiexec_is_distributed(tmp_path):
    scene = HERE.parent.parent / "scenes" / "dam_break.py"
    command = [MPIEXEC, "-n", "2", sys.executable, "-m", "warpsph", "run", str(scene), "--set", "dim=2",
               "spacing=0.01", "--duration", "0.01", "--fps", "100", "--out", str(tmp_path / "cli.usdc"),
               "--device", "cpu", "--quiet"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120, cwd=tmp_path, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.count("summary") == 1  # rank 0 alone reports
    assert "ranks: 2" in done.stdout and (tmp_path / "cli.usdc").is_file()


def test_ranks_on_one_node_share_its_cores(results):
    from warpsph.options import available_cpus

    assert results["cpu_threads"] == [max(1, available_cpus() // 4)] * 4


def test_info_under_mpiexec_reports_each_rank_and_its_device(tmp_path):
    command = [MPIEXEC, "-n", "2", sys.executable, "-m", "warpsph", "info"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120, cwd=tmp_path, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    for rank in (0, 1):
        assert f"rank {rank} of 2" in done.stdout, done.stdout
    assert "--device cuda ->" in done.stdout


def test_a_runs_summary_counts_the_iterations_of_that_run(results):
    row = results["dfsph_run"]
    assert row["before"] > 0 and row["done"] > 0
    assert row["summary"] == row["done"]


def test_whether_the_fluid_is_at_rest_is_decided_over_every_rank(results):
    """rest_density_tolerance's tight solve runs only while no particle moves relative to the others: the sheared
    channel moves as a whole though each rank's particles move together, so four ranks take the ordinary tolerance
    as one process does (to rounding: at most one iteration a substep apart), not the tight one. Its two middle
    ranks hold no wall particle (their slabs are far from the floor and the lid): they run with an empty wall grid."""
    rows = results["rest_decision"]
    moving, one, four = rows["1.moving"], rows["1.rest"], rows["4.rest"]
    assert one == moving  # one process: in motion, the same solves as without the option
    assert four["substeps"] == one["substeps"]
    assert abs(four["iterations"] - one["iterations"]) <= one["substeps"], rows
