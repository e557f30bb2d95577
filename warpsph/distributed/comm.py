"""The MPI layer of a distributed run: mpi4py, imported only when a distributed run starts.

``import warpsph`` never imports mpi4py (tests/test_import_graph.py and a test of this package check it); the first
call of ``mpi()`` does, and says how to install it where it is missing. Every collective a distributed run makes goes
through the communicator it was given (``MPI.COMM_WORLD`` by default).
"""

from __future__ import annotations

import importlib
import os

#: what to install where mpi4py (or an MPI library under it) is missing
INSTALL_HINT = "pip install warpsph[mpi] (mpi4py and the mpich wheel), then launch with mpiexec -n K python ..."

#: environment variables an MPI launcher sets in every process it starts (MPICH / Hydra, Open MPI, Slurm, PMIx)
LAUNCHER_VARIABLES = ("PMI_RANK", "PMI_SIZE", "OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "MPI_LOCALNRANKS")


def mpi():
    """The ``mpi4py.MPI`` module; ImportError naming the extra to install where it cannot be imported."""
    try:
        return importlib.import_module("mpi4py.MPI")
    except ImportError as error:
        raise ImportError(f"warpsph.distributed needs mpi4py and an MPI library ({error}): {INSTALL_HINT}") from None


def launched_by_mpi() -> bool:
    """Whether this process was started by an MPI launcher (one of ``LAUNCHER_VARIABLES`` is set). Reads the
    environment only: nothing is imported."""
    return any(name in os.environ for name in LAUNCHER_VARIABLES)


def world():
    """``MPI.COMM_WORLD``."""
    return mpi().COMM_WORLD


def _node(comm) -> tuple[int, int]:
    """(rank, size) of this process among the processes of ``comm`` on the same node (shared memory)."""
    MPI = mpi()
    node = comm.Split_type(MPI.COMM_TYPE_SHARED)
    try:
        return int(node.Get_rank()), int(node.Get_size())
    finally:
        node.Free()


def local_rank(comm) -> int:
    """This process's rank among the processes of ``comm`` on the same node (shared memory): the GPU it takes."""
    return _node(comm)[0]


def local_size(comm) -> int:
    """The processes of ``comm`` on this node (they share its cores)."""
    return _node(comm)[1]


def rank_device(device, comm):
    """The Warp device of this rank for a requested ``device``: "cuda" (or None with CUDA present) takes GPU
    ``local_rank % GPUs``, one per rank on a node; "cuda:k" and "cpu" are taken as given. Returns a Warp device."""
    import warp as wp

    from ..devices import resolve_device

    if device is None:
        device = "cuda" if wp.get_cuda_device_count() > 0 else "cpu"
    if isinstance(device, str) and device == "cuda":
        count = wp.get_cuda_device_count()
        if count == 0:
            raise ValueError("device: 'cuda' was asked for but this node has no CUDA device; use device='cpu'")
        return resolve_device(f"cuda:{local_rank(comm) % count}")
    return resolve_device(device)


def _allreduce(comm, values, op_name: str):
    """``values`` (a numpy array) reduced elementwise over the ranks by MPI's ``op_name`` (a new array)."""
    import numpy as np

    send = np.ascontiguousarray(values)
    out = np.empty_like(send)
    comm.Allreduce(send, out, op=getattr(mpi(), op_name))
    return out


def allreduce_max(comm, values):
    """Elementwise maximum over the ranks of a float numpy array (returned as a new array)."""
    return _allreduce(comm, values, "MAX")


def allreduce_sum(comm, values):
    """Elementwise sum over the ranks of a numpy array (int64 sums are exact in any order)."""
    return _allreduce(comm, values, "SUM")


def alltoallv_rows(comm, rows, counts, received_counts=None):
    """Sends rows[offsets[r]:offsets[r] + counts[r]] of a C-contiguous float32 (n, F) array to rank r for every r
    (rows grouped by destination, in rank order) and returns the rows received, grouped by source rank in rank
    order, with their counts per source: (received (m, F) float32, (ranks,) int64). ``received_counts`` where the
    caller knows them already (else one Alltoall of the counts first)."""
    import numpy as np

    MPI = mpi()
    rows = np.ascontiguousarray(rows, dtype=np.float32)
    width = rows.shape[1]
    counts = np.asarray(counts, dtype=np.int64)
    if received_counts is None:
        received_counts = np.empty_like(counts)
        comm.Alltoall(counts, received_counts)
    received_counts = np.asarray(received_counts, dtype=np.int64)
    send_offsets = np.concatenate([[0], np.cumsum(counts)[:-1]]) * width
    recv_offsets = np.concatenate([[0], np.cumsum(received_counts)[:-1]]) * width
    received = np.empty((int(received_counts.sum()), width), dtype=np.float32)
    comm.Alltoallv([rows, (counts * width, send_offsets), MPI.FLOAT],
                   [received, (received_counts * width, recv_offsets), MPI.FLOAT])
    return received, received_counts


def gather_rows(comm, rows, root: int = 0):
    """The float32 (n_r, F) arrays of every rank stacked in rank order on ``root`` (None on the others)."""
    import numpy as np

    MPI = mpi()
    rows = np.ascontiguousarray(rows, dtype=np.float32)
    width = rows.shape[1]
    counts = np.array(comm.gather(rows.shape[0], root=root) or [], dtype=np.int64)
    if comm.Get_rank() != root:
        comm.Gatherv(rows, None, root=root)
        return None
    out = np.empty((int(counts.sum()), width), dtype=np.float32)
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]]) * width
    comm.Gatherv(rows, [out, (counts * width, offsets), MPI.FLOAT], root=root)
    return out
