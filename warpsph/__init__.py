"""warpsph: Smoothed Particle Hydrodynamics on NVIDIA Warp (SI units, 2D and 3D, CPU and CUDA, USD caches).

Public API (docs/API.md): everything else may change.
"""

from . import motion
from .control import Clock, Coefficients
from .diagnostics.forces import ObstacleForce
from .distributed import DistributedSimulation
from .errors import CheckpointError, SceneTooLarge, SimulationDiverged
from .flow.runtime import ParticleFlow
from .geometry.mesh_files import read_mesh, write_mesh
from .io.files import CacheWriteError
from .io.usd import SurfaceMesh, UsdCacheWriter
from .model import Model
from .neighbours.functions import NeighbourFunctions, neighbour_functions, periodic_image_shifts
from .options import Numerics
from .preview import preview_cache
from .resources import MemoryEstimate, estimate_memory
from .scene import Scene
from .simulation import Simulation
from .solver_config import SolverConfig
from .solvers.dfsph.solver import DFSPHSolver
from .solvers.wcsph.solver import StepScratch, WCSPHSolver
from .sph.smoothing_kernels import KERNEL_NAMES, KernelFunctions, kernel_functions, lattice_normalisation
from .state import State
from .surface import SurfaceOptions, SurfaceReconstructor, reconstruct_surface
from .version import __version__

__all__ = ["Scene", "Simulation", "Model", "State", "Coefficients", "WCSPHSolver", "DFSPHSolver", "StepScratch", "Clock", "Numerics",
           "SolverConfig", "SimulationDiverged", "CheckpointError", "kernel_functions", "lattice_normalisation", "KernelFunctions", "KERNEL_NAMES",
           "neighbour_functions", "NeighbourFunctions", "periodic_image_shifts", "__version__",
           "CacheWriteError", "SurfaceMesh", "UsdCacheWriter", "reconstruct_surface", "SurfaceOptions",
           "SurfaceReconstructor", "preview_cache", "read_mesh", "write_mesh", "SceneTooLarge", "MemoryEstimate",
           "estimate_memory", "motion", "ObstacleForce", "ParticleFlow", "DistributedSimulation"]
