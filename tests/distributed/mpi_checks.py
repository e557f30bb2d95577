"""Run under ``mpiexec -n 4 python mpi_checks.py REFERENCES.npz RESULTS.json SCRATCH_DIR`` (tests/distributed/
test_distributed.py does): the world's 4 ranks, two groups of 2 and four single ranks (``Comm.Split``) step every case
of ``cases.py`` with ``DistributedSimulation``; rank 0 writes what the test asserts: per case and rank count the
largest position and velocity differences from the single-process run of REFERENCES.npz, the particles that changed
rank, the rebalances, the bounds' change; whether a divergence on one rank stopped every rank; and the checkpoint
written by 2 ranks and resumed on 1 and on 4 against the run that went on without stopping."""

from __future__ import annotations

import json
import pathlib
import sys

import numpy as np
import warp as wp

wp.config.quiet = True
sys.path.insert(0, str(pathlib.Path(__file__).parent))

import cases
from mpi4py import MPI

import warpsph as ws
from warpsph.distributed import DistributedSimulation

world = MPI.COMM_WORLD
references = np.load(sys.argv[1])
results_path, scratch = pathlib.Path(sys.argv[2]), pathlib.Path(sys.argv[3])
results = {"equality": {}, "divergence": None, "checkpoint": {}}


def compare(d: DistributedSimulation, key: str) -> dict:
    p, v = d.positions(), d.velocities()
    return {"dx": float(np.abs(p - references[f"{key}.positions"]).max()),
            "dv": float(np.abs(v - references[f"{key}.velocities"]).max()),
            "speed": float(np.linalg.norm(references[f"{key}.velocities"], axis=1).max()),
            "ids_match": bool(np.array_equal(d.ids(), np.arange(d.fluid_count)))}


# 1, 2 and 4 ranks: every case and solver, rebalancing every 10 substeps
for size in (1, 2, 4):
    comm = world.Split(world.Get_rank() // size, world.Get_rank())
    for name, make in cases.CASES.items():
        for solver in cases.SOLVERS:
            d = DistributedSimulation(make(), device="cpu", solver=solver, comm=comm, rebalance_every=3)
            owners0, bounds0 = d.owners(), d.bounds.copy()
            d.advance_to(cases.DURATION)
            row = compare(d, f"{name}.{solver}")
            row.update(changed_rank=int(np.count_nonzero(d.owners() != owners0)),
                       rebalances=d.rebalances, bounds_moved=bool(not np.array_equal(bounds0, d.bounds)),
                       migrated=int(comm.allreduce(d.migrated)), substeps=d.substeps)
            results["equality"][f"{name}.{solver}.{size}"] = row
    comm.Free()

# a rank that diverges: a particle of rank 2 set above the speed limit; every rank must raise
d = DistributedSimulation(cases.dam_break_2d(), device="cpu", comm=world)
d.advance_to(0.002)
if world.Get_rank() == 2:
    v = d._states[0].velocities.numpy()
    v[0] = (0.0, 10.0 * d.speed_limit, 0.0)
raised = None
try:
    d.advance_to(0.004)
except ws.SimulationDiverged as error:
    raised = {"quantity": error.quantity, "message": str(error)}
results["divergence"] = world.allgather(raised)

# checkpoint: 2 ranks save at t1; resumed on 1 and 4 ranks, each goes on to t2 as the 2 ranks do
t1, t2 = 0.5 * cases.DURATION, cases.DURATION
folder = scratch / "checkpoint"
for solver in cases.SOLVERS:
    pair = world.Split(world.Get_rank() // 2, world.Get_rank())
    d = DistributedSimulation(cases.dam_break_2d(), device="cpu", solver=solver, comm=pair, rebalance_every=10)
    d.advance_to(t1)
    if world.Get_rank() // 2 == 0:
        d.save(folder / solver)
    world.Barrier()
    d.advance_to(t2)
    continued = d.positions(), d.velocities(), d.substeps
    pair.Free()
    row = {}
    for size, comm in ((1, MPI.COMM_SELF), (4, world)):
        e = DistributedSimulation.load(folder / solver, device="cpu", comm=comm)
        row[f"time_at_load.{size}"] = e.time
        e.advance_to(t2)
        p, v = e.positions(), e.velocities()
        row[f"dx.{size}"] = float(np.abs(p - continued[0]).max())
        row[f"dv.{size}"] = float(np.abs(v - continued[1]).max())
        row[f"substeps.{size}"] = e.substeps
    row["substeps.continued"] = continued[2]
    row["speed"] = float(np.linalg.norm(continued[1], axis=1).max())
    results["checkpoint"][solver] = row

# frames gathered to rank 0, which writes one USD cache
d = DistributedSimulation(cases.dam_break_2d(), device="cpu", comm=world)
summary = d.run(duration=0.01, fps=200.0, out=scratch / "run.usda", attributes=("density",), progress=False)
results["run"] = {"frames": summary["frames"], "particles": summary["particles"], "positions": d.positions().tolist()}
# a DFSPH run after an advance: its summary counts the iterations of the run alone
d = DistributedSimulation(cases.dam_break_2d(), device="cpu", solver="dfsph", comm=world)
d.advance_to(0.005)
before = d.solver_iterations()["density_iterations_total"]
summary = d.run(duration=0.01, fps=200.0, out=None, progress=False)
results["dfsph_run"] = {"summary": summary["density_iterations"],
                        "done": d.solver_iterations()["density_iterations_total"] - before, "before": before}

# the rest tolerance's decision (whether the fluid is at rest) is the whole fluid's: the sheared channel, whose
# ranks each see particles moving together, is in motion on four ranks as in one process
results["rest_decision"] = {}
for size, numerics in ((1, {}), (1, {"rest_density_tolerance": 5e-5}), (4, {"rest_density_tolerance": 5e-5})):
    comm = world.Split(world.Get_rank() // size, world.Get_rank())
    d = DistributedSimulation(cases.sheared_channel_2d(), device="cpu", solver="dfsph", comm=comm, **numerics)
    d.advance_to(0.25 * cases.DURATION)
    key = f"{size}.{'rest' if numerics else 'moving'}"
    results["rest_decision"][key] = {"iterations": d.solver_iterations()["density_iterations_total"],
                                     "substeps": d.substeps}
    comm.Free()

# the CPU threads of each of the world's ranks (this node's cores shared by its ranks)
results["cpu_threads"] = world.allgather(int(d.model.numerics.cpu_threads))

if world.Get_rank() == 0:
    results_path.write_text(json.dumps(results, indent=1))
