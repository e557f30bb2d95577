"""Domain decomposition over MPI: one scene stepped by several processes (docs/distributed.md).

``DistributedSimulation`` is the entry point. Importing this package does not import mpi4py; creating a
``DistributedSimulation`` does (``warpsph.distributed.comm``).
"""

from .simulation import DistributedSimulation

__all__ = ["DistributedSimulation"]
