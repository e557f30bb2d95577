"""The solver interface: what ``Simulation`` (and a user's own Warp loop) needs from a pressure solver.

A solver advances a ``State`` by one substep, ``step(state_in, state_out, dt, clock=None)``, reading and writing
only ``wp.array``s: it allocates nothing and synchronises nothing with the host, so the step can run inside a
user's Warp pipeline and be captured into a CUDA graph. Everything a solver carries from one step to the next is
listed by ``carried_arrays`` (checkpoints save it, frame retries restore it), and the per-particle ones among them
by ``per_particle_arrays`` (a reordering of the State permutes them alike). The class-level methods answer what the
builder and the simulation need to know before a solver exists: how the fluid starts (``initial_densities``) and
which length the time-step criterion scales with (``cfl_length``).

Solvers register by name in ``warpsph.solvers.SOLVERS``; ``solver="..."`` of ``Scene.build`` picks one.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import warp as wp

from ..launches import LaunchReplays
from .step_checks import checked_external_accelerations


class Solver:
    """Base of the pressure solvers (``WCSPHSolver``, ``DFSPHSolver``).

    Attributes:
        model: the ``Model`` stepped
        particle_count: N, the fluid particles of the States it steps (at most ``capacity``)
        capacity: the particles its arrays are allocated for (the N it was made with); a run with emitters or sinks
            steps the first N of them (``set_particle_count``)
        external_accelerations: wp.array(vec3, (N,)) in m/s^2 added to every particle each step, or empty (off)
        clamp_count: wp.array(int32, (1,)), particles moved by the safety clamp since the start
        exchange: None, or the ghost exchange of a distributed run (``warpsph.distributed.exchange.GhostExchange``):
            it refreshes the ghosts' values between the passes that read them, reduces the time step's maxima over
            the owned particles of every process and DFSPH's residual likewise (docs/distributed.md); None launches
            nothing extra
    """

    #: the name ``Scene.build(solver=...)`` selects it by
    name: ClassVar[str] = ""
    #: what c0 is to this solver (for messages): its speed of sound, or only a reference speed
    speed_of_sound_role: ClassVar[str] = "the speed of sound"
    #: whether the fluid stores elastic energy in a state equation (``warpsph.diagnostics.energies``)
    stores_elastic_energy: ClassVar[bool] = True
    #: whether ``Numerics.gradient_cache`` applies (the solver's iterations reread kernel gradients)
    caches_gradients: ClassVar[bool] = False

    def __init__(self, model, particle_count: int):
        self.model = model
        self.particle_count = int(particle_count)
        self.capacity = self.particle_count
        device = model.device
        self.external_accelerations = wp.zeros(0, dtype=wp.vec3, device=device)
        self.clamp_count = wp.zeros(1, dtype=wp.int32, device=device)
        #: host threads the CPU's neighbour passes split over (Numerics.cpu_threads; 1 on CUDA, where it does not act)
        self.cpu_threads = getattr(model.numerics, "cpu_threads", None) or 1
        # the step's launches, replayed from records on the CPU and split over cpu_threads (warpsph.launches)
        self._launches = LaunchReplays(device, threads=self.cpu_threads)
        self.exchange = None

    def _owned_count(self, state) -> int:
        """The particles of ``state`` (local slots [0, count)) that count in sums over the fluid: all of them, or
        in a distributed run the ones this process owns (the others are ghosts, copies of other processes' ones)."""
        return state.particle_count if self.exchange is None else self.exchange.owned_count

    # ---- what a step needs and leaves ------------------------------------------------------------------------
    def step(self, state_in, state_out, dt, clock=None) -> None:
        """Advances ``state_in`` by one substep into ``state_out`` (see the subclasses)."""
        raise NotImplementedError

    def compute_density(self, state) -> None:
        """Builds the neighbour grid on ``state.positions`` and fills ``state.densities`` (kg/m^3) and
        ``state.pressures`` (Pa) where the solver derives them from the positions."""
        raise NotImplementedError

    def carried_arrays(self) -> dict:
        """name -> wp.array of everything that carries over from one step to the next besides the State."""
        return {"clamp_count": self.clamp_count}

    def per_particle_arrays(self) -> tuple:
        """The carried arrays indexed by particle slot (float32, (N,)), which a reordering permutes."""
        return ()

    def particles_reordered(self) -> None:
        """Called after the State's particles were permuted (``Simulation``'s reordering into cell order): what the
        solver stores by particle slot across steps, besides ``per_particle_arrays``, is made invalid (the Verlet
        neighbour list rebuilds)."""
        neighbour_list = self.search.neighbour_list
        if neighbour_list is not None:
            neighbour_list.invalidate()

    def set_particle_count(self, particle_count: int) -> None:
        """Steps States of ``particle_count`` particles from now on (0 to ``capacity``): a run whose emitters and sinks
        change the count (``warpsph.flow``). The arrays stay; kernels launch over the first ``particle_count``
        slots."""
        n = int(particle_count)
        if not 0 <= n <= self.capacity:
            raise ValueError(f"particle_count must lie in [0, {self.capacity}] (the solver's capacity); got {n}")
        if self.external_accelerations.shape[0] and n != self.particle_count:
            raise ValueError("set_particle_count: external accelerations are set per particle slot, so the count "
                             "cannot change; clear them first (set_external_accelerations(None))")
        self.particle_count = n

    def iteration_stats(self) -> dict:
        """Pressure-solver iteration statistics (reads the device); empty for a solver that does not iterate."""
        return {}

    def set_external_accelerations(self, accelerations: wp.array | None) -> None:
        """A user-owned wp.array(vec3, (N,)) in m/s^2 added to every particle's acceleration each step (None: off).

        The array is read, not copied, at every step: fill it from your own kernel between steps (or inside a
        captured graph). Index i is particle i of the stepped ``State`` (storage order, not id order). Give it
        ``requires_grad=True`` to get d loss / d a_ext from a ``wp.Tape`` (WCSPH)."""
        self.external_accelerations = checked_external_accelerations(accelerations, self.particle_count,
                                                                     self.model.device)

    # ---- what the builder and the simulation ask before there is a solver --------------------------------------
    @classmethod
    def initial_densities(cls, hydrostatic_pressure: np.ndarray, rest_density: float, state_equation: str,
                          stiffness: float) -> np.ndarray:
        """The density (kg/m^3, (n,)) each lattice particle starts with, given the hydrostatic pressure (Pa, (n,))
        at its place: its mass is this times the lattice volume V0 = dx^dim."""
        raise NotImplementedError

    @classmethod
    def cfl_length(cls, model) -> float:
        """The length (m) the solver's CFL criterion scales with (the time-step floor of the divergence guard is
        1e-4 cfl * this / c0)."""
        raise NotImplementedError
