"""Simulation: drives a solver through time (substeps with a CFL step, frames, export, progress)."""

from __future__ import annotations

import math
import pathlib
import sys
import time as _time
import warnings

import numpy as np
import warp as wp

from . import builder
from .boundary import moving as _moving
from .checks import check_choice, check_non_negative, check_positive, is_number, user_stacklevel
from .control import Clock, ClockReadings
from .description import SceneDescription, as_vec3
from .devices import resolve_device
from .diagnostics import forces as _forces
from .diagnostics import guard as _guard
from .diagnostics import probes as _probes
from .errors import CheckpointError, SimulationDiverged
from .geometry.colliders import mesh_collider
from .flow.runtime import ParticleFlow
from .io import checkpoint
from .io.files import check_path
from .io import usd as _usd
from .io import vtk as _vtk
from .model import Model
from .neighbours.cell_order import reorder_floats, reorder_state
from .options import CLAMP_ALLOWANCE, clamp_allowance, speed_allowance
from .solvers import solver_class
from .state import State
from .surface import SurfaceReconstructor

#: substeps launched between two host reads of the device clock (the last ones are no-ops once end_time is hit)
MAX_SUBSTEPS_PER_SYNC = 32
#: largest captured graph of substeps (a power of two): a batch of n replays n // MAX_GRAPH_SUBSTEPS of these, then
#: graphs of 1, 2, 4, ... for the rest. Each size is captured once per State parity, in the run's time.
MAX_GRAPH_SUBSTEPS = 32
#: per-particle attributes that ``Simulation.run`` can write with each frame
FRAME_ATTRIBUTES = ("density", "pressure", "speed")
USD_MODES = ("auto", "single", "clips")  # UsdCacheWriter's modes
PARTICLE_FORMATS = ("instancer", "points")  # UsdCacheWriter's particle formats that run writes
#: most frames one ``run`` writes (duration * fps), a bound against a typo in duration or fps
MAX_FRAMES = 10**7


def frame_count(duration: float, fps: float) -> int:
    """Frames after frame 0 for ``duration`` s at ``fps`` (duration * fps rounded half up); a ValueError if that is
    below one or above ``MAX_FRAMES``."""
    frames = duration * fps
    if not frames <= MAX_FRAMES:
        raise ValueError(f"duration * fps must be at most {MAX_FRAMES:.0e} frames; got duration = {duration:g} s at "
                         f"fps = {fps:g}")
    n = math.floor(frames + 0.5)
    if n < 1:
        raise ValueError(f"duration must cover at least one frame at fps = {fps:g} (duration >= {0.5 / fps:.4g} s, "
                         f"half a frame, rounds up to one); got {duration:g} s")
    return n


def iterations_done(before: dict, after: dict) -> dict:
    """"density"/"divergence" -> the pressure solves' iterations between two ``solver_iterations()`` readings
    (DFSPH); {} for a solver that does not iterate."""
    if not after:
        return {}
    return {name: after[f"{name}_iterations_total"] - before[f"{name}_iterations_total"]
            for name in ("density", "divergence")}


def check_frame_attributes(attributes) -> tuple:
    """``run``'s ``attributes``: a name or a sequence of names from ``FRAME_ATTRIBUTES``, each at most once."""
    names = (attributes,) if isinstance(attributes, str) else attributes
    try:
        names = tuple(names)
    except TypeError:
        raise ValueError(f"attributes must be a sequence of names from {FRAME_ATTRIBUTES}; got {attributes!r}") from None
    unknown = [a for a in names if a not in FRAME_ATTRIBUTES]
    if unknown or len(set(names)) != len(names):
        raise ValueError(f"attributes must name each of {', '.join(map(repr, FRAME_ATTRIBUTES))} at most once; got "
                         f"{attributes!r}")
    return names

class Simulation(ClockReadings):
    """A built scene: a ``Model``, two ``State``s stepped back and forth, a solver and a device clock.

    Attributes:
        model: the ``Model``
        solver: the ``WCSPHSolver`` or ``DFSPHSolver`` (by ``model.numerics.solver``)
        state: the current ``State``
        clock: the ``Clock`` (device arrays)
        retry_diverged_frames: how many times one ``advance_to`` call (one frame of ``run``) may be retried after
            ``SimulationDiverged`` (default 0: the error propagates at once). Each retry restores the state, clock and
            clamp counter saved at the start of the call, halves the time-step factors ``cfl``, ``force_factor`` and
            ``viscous_factor`` of ``model.numerics`` (and ``min_dt`` with them) and runs the call again. The smaller
            factors are KEPT for the rest of the run: a step that diverged once is evidence that the factors are too
            large for this flow, and restoring them would make every later violent frame fail and be recomputed
            again. ``cfl_halvings`` counts the halvings; each one issues a ``RuntimeWarning``. When the retries are
            used up the last ``SimulationDiverged`` propagates (the state is then the diverged one, as without retry).
        cfl_halvings: halvings done so far by the retry (0 in a run that never diverged)
        frame_graphs: if True, ``advance_to`` runs its batches of substeps (up to 32 between two host reads of the
            clock, as without) as replays of captured graphs of 1, 2, 4, ..., 32 clocked substeps (a batch of n is
            the binary decomposition of n), captured at first use for each size and State parity, so no kernel is
            launched from Python, even in a batch of one substep (frames not much longer than a substep, as in
            DFSPH runs sampled densely: its solver loops then run as conditional graph nodes rather than as host
            loops that read the stop flag after every iteration). The clock, the divergence guard and the
            reordering run as in the plain path (per batch); a retry's halved factors re-capture. Results equal the plain path's but
            for the reordering points (every reorder_every substeps, rounded to a batch). If a capture or launch
            fails the simulation warns and continues without graphs. Default: True on CUDA (H100, 3D dam break,
            steady state: WCSPH 0.89x at 64k fluid particles, DFSPH 0.95x, both 1.0x at 1M; DFSPH's Pareto runs
            0.7-0.8x at 4k-32k, where launches dominate); False on the CPU (measured no faster there).

    Checkpoints: ``save(path)`` and ``Simulation.load(path)``; see ``warpsph.io.checkpoint`` for what is and is not
    restored.
    """

    def __init__(self, model: Model, state: State, scene=None, *, retry_diverged_frames: int = 0):
        self.model = model
        self.scene = scene
        # emitters, sinks and open sides: States and solver of the flow's capacity, n slots active (warpsph.flow)
        self._flow = ParticleFlow(model, state) if model.flow is not None else None
        capacity = state.particle_count if self._flow is None else self._flow.capacity
        self.solver = solver_class(model.config.solver)(model, capacity)
        if self._flow is not None:
            self.solver.set_particle_count(state.particle_count)
        self.state, self._next = (state, state.clone()) if self._flow is None else self._flow.states()
        self.clock = Clock(model.device)
        self._guard_flags = wp.zeros(1, dtype=wp.int32, device=model.device)
        self._guard_speed = wp.zeros(1, dtype=wp.float32, device=model.device)
        self._guard_fast = wp.zeros(1, dtype=wp.int32, device=model.device)  # particles above the speed limit
        # m/s: the largest speed the guard read since a run's frame began (a run's "frame_peak_speeds")
        self._guard_peak = wp.zeros(1, dtype=wp.float32, device=model.device)
        self.frame = 0
        #: substeps between two reorderings of the particle arrays into cell order (0: never); see Numerics
        self.reorder_every = int(model.numerics.reorder_every)
        self._substeps_since_reorder = 0
        self._reorder_scratch = None  # (N,) float32, allocated at the first reordering of a solver's own arrays
        domain_error = _guard.check_domain(state, model.domain_lower, model.domain_upper, model.dim, "at build")
        if domain_error:
            raise ValueError(f"state: {domain_error}")
        #: speed in m/s above which the divergence guard counts a particle (at t = 0; it rises by speed_growth t):
        #: SPEED_LIMIT_FACTOR (4) times the largest speed the set-up can give a particle, max(c0 / 10, sqrt(v0^2 +
        #: 2 |g| (top - floor)), the moving solids' speed); more than options.SPEED_ALLOWANCE of the fluid above it,
        #: or one particle above SPEED_CEILING_FACTOR times it, stops the run (warpsph.diagnostics.guard)
        self.speed_limit, self.speed_growth, _ = _guard.speed_limit(model, state, scene)
        #: time step in s below which the run counts as diverged (a collapsing CFL step means exploding forces):
        #: 1e-4 of the CFL step at the speed c0 (length l = h/2 for WCSPH, the particle diameter dx for DFSPH)
        self.min_dt = 1e-4 * model.numerics.cfl * type(self.solver).cfl_length(model) / model.speed_of_sound
        self.retry_diverged_frames = retry_diverged_frames
        self.cfl_halvings = 0
        # on by default where graph replay of substeps was measured to pay: CUDA, both solvers (docs/performance.md)
        self.frame_graphs = wp.get_device(model.device).is_cuda
        self._frame_graphs = {}  # ids of what a capture bakes in -> (graph, those objects)
        #: the most fluid particles found inside obstacle boxes at one divergence-guard check (once per batch of
        #: substeps; 0 in a healthy run: the wall particles keep the fluid about dx/2 outside an obstacle)
        self.obstacle_penetrations = 0
        self._obstacle_boxes = None  # (lower, upper, count) device arrays when the scene has obstacles
        # static obstacles here; moving boxes are tested in their rest frame (warpsph.boundary.moving)
        obstacles = [b for b in getattr(scene, "obstacles", None) or [] if getattr(b, "motion", None) is None]
        self._moving_boxes = _moving_boxes(model)
        if obstacles:
            self._obstacle_boxes = (
                wp.array([wp.vec3(*as_vec3(b.lower)) for b in obstacles], dtype=wp.vec3, device=model.device),
                wp.array([wp.vec3(*as_vec3(b.upper)) for b in obstacles], dtype=wp.vec3, device=model.device),
                wp.zeros(1, dtype=wp.int32, device=model.device))

    @property
    def retry_diverged_frames(self) -> int:
        return self._retry_diverged_frames

    @retry_diverged_frames.setter
    def retry_diverged_frames(self, value: int) -> None:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value <= 20:
            raise ValueError(f"retry_diverged_frames must be an integer in [0, 20]; got {value!r}")
        self._retry_diverged_frames = int(value)

    # the guard's and the loop's settings are checked when set: a NaN limit would switch its check off unnoticed
    @property
    def speed_limit(self) -> float:
        return self._speed_limit

    @speed_limit.setter
    def speed_limit(self, value: float) -> None:
        if not is_number(value) or not float(value) > 0.0:
            raise ValueError(f"speed_limit must be a speed in m/s in (0, inf] (inf: no speed check); got {value!r}")
        self._speed_limit = float(value)

    @property
    def min_dt(self) -> float:
        return self._min_dt

    @min_dt.setter
    def min_dt(self, value: float) -> None:
        self._min_dt = check_non_negative("min_dt", value, "s")

    @property
    def reorder_every(self) -> int:
        return self._reorder_every

    @reorder_every.setter
    def reorder_every(self, value: int) -> None:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 0:
            raise ValueError(f"reorder_every must be an integer >= 0 (substeps; 0: never); got {value!r}")
        self._reorder_every = int(value)

    @property
    def frame_graphs(self) -> bool:
        return self._frame_graphs_on

    @frame_graphs.setter
    def frame_graphs(self, value: bool) -> None:
        if not isinstance(value, (bool, np.bool_)):
            raise ValueError(f"frame_graphs must be True or False; got {value!r}")
        self._frame_graphs_on = bool(value)

    # ---- checkpoints ----------------------------------------------------------------------------------------
    def save(self, path) -> "pathlib.Path":
        """Writes a checkpoint (``.npz``) from which ``Simulation.load`` resumes this run bitwise on the same device.
        See ``warpsph.io.checkpoint`` for the format and for what a restart does not restore (open writers of ``run``,
        external accelerations)."""
        return checkpoint.save(self, path)

    @classmethod
    def load(cls, path, device=None) -> "Simulation":
        """Rebuilds the Simulation saved by ``save(path)`` on ``device`` (None: Warp's current device). Raises
        ``warpsph.CheckpointError`` (a ``ValueError``) for a missing, corrupt or incompatible file. Its ``scene`` is
        the saved ``SceneDescription`` (``Scene.from_dict(sim.scene.to_dict())`` gives a buildable ``Scene``)."""
        def rebuild(scene_dict, solver, numerics, wp_device):
            scene = SceneDescription.from_dict(scene_dict)
            model, state = builder.build(scene, device=wp_device, solver=solver, **numerics)
            return cls(model, state, scene=scene)

        # a bad device is the caller's ValueError, not the file's
        sim = checkpoint.load(path, resolve_device(device), rebuild)
        m = sim.model
        domain_error = _guard.check_domain(sim.state, m.domain_lower, m.domain_upper, m.dim, "in the checkpoint")
        if domain_error:
            raise CheckpointError(f"checkpoint {str(path)!r}: {domain_error}")
        return sim

    # ---- time -----------------------------------------------------------------------------------------------
    @property
    def fluid_count(self) -> int:
        """The fluid particles now (with emitters, sinks or open sides it changes at batch boundaries)."""
        return self.state.particle_count

    @property
    def flow(self):
        """The ``warpsph.flow.ParticleFlow`` of the scene's emitters, sinks and open sides (the capacity, the particles
        and mass emitted and removed so far), or None without any (docs/inflow_outflow.md)."""
        return self._flow

    @property
    def clamped_count(self) -> int:
        """Particles the safety clamp moved back into the tank since the start (0 in a healthy run)."""
        return int(self.solver.clamp_count.numpy()[0])

    def solver_iterations(self) -> dict:
        """Pressure-solver iteration statistics (DFSPH: totals since the start, largest single solve, last residuals;
        see ``DFSPHSolver.iteration_stats``); an empty dict for WCSPH, which does not iterate."""
        stats = getattr(self.solver, "iteration_stats", None)
        return stats() if stats is not None else {}

    def advance_to(self, end_time: float) -> None:
        """Advances to the absolute time ``end_time`` (s), hit exactly; ``end_time`` equal to the current time is a
        no-op and an earlier one a ValueError (time runs forward only). With ``retry_diverged_frames`` > 0 a
        divergence restores the state of the call's start and retries with halved time-step factors."""
        if not math.isfinite(end_time):
            raise ValueError(f"end_time must be a finite time in s; got {end_time!r}")
        now = self.time
        if end_time < now:
            raise ValueError(f"end_time must not be before the simulation's time ({now!r} s); got {end_time!r} s "
                             f"(advance_to goes forward only; an earlier state comes from Simulation.load)")
        if self.retry_diverged_frames == 0:
            self._advance_to(end_time)
            return
        start = self._snapshot()
        for attempt in range(self.retry_diverged_frames + 1):
            try:
                self._advance_to(end_time)
                return
            except SimulationDiverged as error:
                if attempt == self.retry_diverged_frames:
                    raise
                self._restore(start)
                self._halve_time_step_factors()
                n = self.model.numerics
                warnings.warn(f"{error} Retrying from t = {self.time:.6g} s with cfl = {n.cfl:.4g}, force_factor = "
                              f"{n.force_factor:.4g}, viscous_factor = {n.viscous_factor:.4g} (retry "
                              f"{attempt + 1} of {self.retry_diverged_frames}).", RuntimeWarning,
                              stacklevel=user_stacklevel())

    def _snapshot(self) -> tuple:
        """Copies of what a substep changes: the state, the clock arrays, the solver's carried arrays (clamp
        counter, warm starts, neighbour lists) and the host-side counters (reordering, obstacle penetrations)."""
        c = self.clock
        return (self.state.clone(), [wp.clone(a) for a in (c.time, c.end_time, c.dt, c.cfl_dt, c.substeps)],
                {k: wp.clone(a) for k, a in self.solver.carried_arrays().items()}, self._substeps_since_reorder,
                self.obstacle_penetrations, None if self._flow is None else self._flow.snapshot())

    def _restore(self, snapshot: tuple) -> None:
        state, clock, carried, self._substeps_since_reorder, self.obstacle_penetrations, flow = snapshot
        if flow is not None:
            self._flow.restore(self, flow)  # the States become views of the saved count
        self.state.assign(state)
        c = self.clock
        for dst, src in zip((c.time, c.end_time, c.dt, c.cfl_dt, c.substeps), clock):
            wp.copy(dst, src)
        for name, array in self.solver.carried_arrays().items():
            wp.copy(array, carried[name])
        neighbours = getattr(self.solver, "neighbours", None)
        if neighbours is not None:
            neighbours.overflow.zero_()  # rebuilt by the next substep

    def _halve_time_step_factors(self) -> None:
        n = self.model.numerics
        self.model.numerics = n.replace(cfl=0.5 * n.cfl, force_factor=0.5 * n.force_factor,
                                        viscous_factor=0.5 * n.viscous_factor)
        self.min_dt *= 0.5
        self.cfl_halvings += 1
        self._frame_graphs.clear()  # the graphs hold the old factors

    def _advance_to(self, end_time: float) -> None:
        self.clock.set_end_time(end_time)
        flow = self._flow
        if flow is not None:
            flow.reset_end_time()
        graphs = self.frame_graphs
        with wp.ScopedDevice(self.model.device):
            stepped = False  # dt = 0 is the clock before its first substep; after one it is a collapse
            while True:
                now, dt = self.time, self.last_dt
                # checked before the end test too, so a step that collapsed in a frame's last batch stops that frame
                self._check_time_step(now, dt, stepped)
                stop = end_time
                if flow is not None:  # removal and emission at the boundary; a batch ends at the next emission
                    stop = flow.at_boundary(self, now, end_time)
                if now >= end_time:
                    return
                if stop is None:  # no fluid particle to step: the clock moved on to the next emission
                    continue
                batch = 1 if dt <= 0.0 else max(1, min(MAX_SUBSTEPS_PER_SYNC, math.ceil((stop - now) / dt)))
                if graphs:
                    graphs = self._graphed_substeps(batch, stop)
                    if graphs:
                        stepped = True
                        self.check_divergence()
                        continue
                for _ in range(batch):
                    self._clocked_substep()
                stepped = True
                self.check_divergence()  # on the device; the host reads one flag per batch of substeps

    def _graphed_substeps(self, count: int, end_time: float) -> bool:
        """``count`` clocked substeps as replays of captured graphs of MAX_GRAPH_SUBSTEPS substeps, then of 1, 2, 4,
        ... substeps (the binary decomposition of the rest), then the reordering if it is due. False (and
        ``frame_graphs`` off, with a warning) if a graph cannot be captured or launched here."""
        full, remaining = divmod(count, MAX_GRAPH_SUBSTEPS)
        for _ in range(full):
            if not self._launch_substep_graph(MAX_GRAPH_SUBSTEPS, end_time):
                return False
        size = 1
        while remaining:
            if remaining & 1:
                if not self._launch_substep_graph(size, end_time):
                    return False
            remaining >>= 1
            size *= 2
        self._count_substeps_for_reorder(count)
        return True

    def _launch_substep_graph(self, substeps: int, end_time: float) -> bool:
        """Replays (capturing at first use) a graph of ``substeps`` clocked substeps on the current States, towards
        the clock's ``end_time`` (s). An odd count leaves the result in the other State, so the two swap, as after
        a plain substep."""
        # what a capture bakes in: the State and acceleration arrays and the numerics' scalars
        key = (substeps, id(self.state), id(self._next), id(self.solver.external_accelerations),
               id(self.model.numerics))
        cached = self._frame_graphs.get(key)  # (graph, the objects of the key: kept alive so no id is reused)
        if cached is None and self._flow is not None and not self._flow.capture_now(key):
            self._flow.run_substeps(self, substeps)  # a graph's first request runs plainly (warpsph.flow.runtime)
            return True
        try:
            if cached is None:
                state, following, clock, solver = self.state, self._next, self.clock, self.solver
                # two no-op steps (end time = now: dt = 0) load the modules, so nothing compiles in the capture and
                # no substep is taken outside the batch (a resumed run then reorders where the original did)
                clock.set_end_time(self.time)
                solver.step(state, following, None, clock=clock)
                solver.step(following, state, None, clock=clock)
                clock.set_end_time(end_time)
                with wp.ScopedCapture(device=self.model.device) as capture:
                    source, target = state, following
                    for _ in range(substeps):
                        solver.step(source, target, None, clock=clock)
                        if self._flow is not None:
                            self._flow.after_substep(self, source, target)
                        source, target = target, source
                cached = self._frame_graphs[key] = (capture.graph, (state, following, solver.external_accelerations,
                                                                    self.model.numerics))
            wp.capture_launch(cached[0])
        except RuntimeError as error:
            self._frame_graphs.pop(key, None)
            warnings.warn(f"substep graph capture or launch failed ({error}); running substeps without graphs "
                          f"(Simulation.frame_graphs = False)", RuntimeWarning, stacklevel=4)
            self.frame_graphs = False
            return False
        if substeps % 2:
            self.state, self._next = self._next, self.state
        return True

    def substep(self) -> None:
        """One CFL substep, not clipped to any frame end."""
        self.clock.set_end_time(math.inf)
        self._clocked_substep()

    def _clocked_substep(self) -> None:
        """One CFL substep against the clock's end time (a no-op once it is reached)."""
        self.solver.step(self.state, self._next, None, clock=self.clock)
        if self._flow is not None:
            self._flow.after_substep(self, self.state, self._next)
        self.state, self._next = self._next, self.state
        self._count_substeps_for_reorder(1)

    def _count_substeps_for_reorder(self, substeps: int) -> None:
        """Counts ``substeps`` towards the next reordering and reorders once ``reorder_every`` are reached."""
        if self.reorder_every > 0:
            self._substeps_since_reorder += substeps
            if self._substeps_since_reorder >= self.reorder_every:
                self._reorder()

    def _reorder(self) -> None:
        """Puts the particle arrays into the neighbour grid's cell order now (ids travel with the particles; the grid
        was built on the positions of the last substep). Skipped while external accelerations are set, since they
        are indexed by array slot."""
        self._substeps_since_reorder = 0
        if self.solver.external_accelerations.shape[0] > 0:
            return
        n = self.fluid_count
        flow_arrays = self._flow.per_particle_arrays() if self._flow is not None else ()
        for values in (*self.solver.per_particle_arrays(), *flow_arrays):  # e.g. DFSPH's warm starts follow
            if self._reorder_scratch is None:
                self._reorder_scratch = wp.empty_like(values)
            scratch = self._reorder_scratch
            if n < values.shape[0]:  # arrays of a flow's capacity: their first n slots
                values, scratch = values[:n], scratch[:n]
            reorder_floats(self.solver.grid, values, scratch)
        reorder_state(self.solver.grid, self.state, self._next)
        self.state, self._next = self._next, self.state
        self.solver.particles_reordered()

    def check_divergence(self) -> None:
        """The divergence guard: raises ``SimulationDiverged`` naming the time, frame and quantity if any particle
        has a non-finite position or velocity, a speed above ``speed_limit`` (m/s) or left the tank and its walls."""
        m = self.model
        neighbours = getattr(self.solver, "neighbours", None)  # the per-step neighbour list (Numerics.neighbour_list)
        box = _guard.launch_particle_checks(m, self.state.positions, self.state.velocities, self.state.densities,
                                            self.fluid_count, self.speed_limit, self.speed_growth, self.clock.time,
                                            neighbours, self._guard_flags, self._guard_speed, self._guard_fast,
                                            speed_allowance(self.fluid_count), self._guard_peak)
        if m.numerics.clamp_policy == "diverge":
            wp.launch(_guard.check_clamps, dim=1, device=m.device,
                      inputs=[self.solver.clamp_count, clamp_allowance(self.fluid_count), self._guard_flags])
        if self._obstacle_boxes is not None:
            lower, upper, inside = self._obstacle_boxes
            inside.zero_()
            wp.launch(_guard.count_inside_boxes, dim=self.fluid_count, device=m.device,
                      inputs=[self.state.positions, lower, upper, m.dim, inside])
            self.obstacle_penetrations = max(self.obstacle_penetrations, int(inside.numpy()[0]))
        if self._moving_boxes is not None:
            slots, lower, upper, inside = self._moving_boxes
            inside.zero_()
            m.moving.evaluate(self.clock.time)  # the boxes where they are now
            wp.launch(_moving.count_inside_moving_boxes, dim=self.fluid_count, device=m.device,
                      inputs=[self.state.positions, m.moving.poses, slots, lower, upper, m.dim, inside])
            self.obstacle_penetrations = max(self.obstacle_penetrations, int(inside.numpy()[0]))
        flags = int(self._guard_flags.numpy()[0])
        if flags:
            failed = [name for bit, name in _guard.QUANTITY_NAMES.items() if flags & bit]
            quantity = failed[0]
            t = self.time
            limit = self.speed_limit + self.speed_growth * t
            details, which = _guard.describe_failures(self.state, flags, limit, *(box or (None, None)), m.dim,
                                                      speed_allowance(self.fluid_count))
            hint = f" Particles: {which}." if which else ""
            if flags & _guard.CLAMPED:
                clamped = self.clamped_count
                details[_guard.QUANTITY_NAMES[_guard.CLAMPED]] = {"count": clamped}
                hint += (f" The safety clamp moved {clamped} particle(s) back into the tank, more than the "
                         f"{clamp_allowance(self.fluid_count)} allowed ({CLAMP_ALLOWANCE:g} of the fluid): the walls "
                         f"did not hold them (build with clamp_policy='count' to count clamps instead).")
            if flags & _guard.NEIGHBOUR_OVERFLOW:
                skin = (f" (or {neighbours.skin_capacity} slots of its skin list within h + skin)"
                        if neighbours.skin > 0.0 else "")
                hint = (f" A particle had {int(neighbours.overflow.numpy()[0])} neighbours, more than the "
                        f"{neighbours.capacity} slots of the neighbour list within h{skin}: build with a larger "
                        f"neighbour_capacity, a smaller neighbour_skin or neighbour_list=False.")
            raise SimulationDiverged(
                f"simulation diverged at t = {t:.6g} s (frame {self.frame}): {', '.join(failed)} "
                f"(largest finite speed {float(self._guard_speed.numpy()[0]):.3g} m/s, limit {limit:.3g} m/s)."
                f" Try a smaller cfl, a larger c0 or alpha.{hint}", time=t, frame=self.frame, quantity=quantity,
                details=details)

    # ---- outputs (numpy, fluid particles, sorted by id) -----------------------------------------------------
    def _order(self) -> np.ndarray:
        return np.argsort(self.state.ids.numpy(), kind="stable")

    def ids(self) -> np.ndarray:
        """Permanent particle ids, (N,) int64, ascending."""
        return self.state.ids.numpy()[self._order()].astype(np.int64)

    def positions(self) -> np.ndarray:
        """(N, dim) float32 in m, in id order."""
        return self.state.positions.numpy()[self._order(), : self.model.dim]

    def velocities(self) -> np.ndarray:
        """(N, dim) float32 in m/s, in id order."""
        return self.state.velocities.numpy()[self._order(), : self.model.dim]

    def _refresh_density(self) -> None:
        """Summation density and pressures at the current positions (continuity density is already current), with
        the moving solids where they are now."""
        if self.model.moving is not None:
            self.model.moving.update(self.clock.time)
        self.solver.compute_density(self.state)

    def obstacle_forces(self, about=None) -> list:
        """The force (N) and torque (N m) the fluid exerts on each solid now, split in pressure and viscous parts:
        a list of ``warpsph.ObstacleForce``, one per obstacle in the order the scene added them, then the tank's
        (if the scene has one, moving or not). In 2D, per metre of depth (N/m, N m/m). ``about``: the point torques
        are taken about: None (each solid's centre, where its motion has taken it), one point (m, dim entries) for
        all, or one point per entry of the result. Computed on the device as the reaction of the fluid-wall pair
        forces of the solver's acceleration pass at the current state (``warpsph.diagnostics.forces``), in one
        extra pass that runs only when called."""
        return _forces.obstacle_forces(self, about)

    def densities(self) -> np.ndarray:
        """(N,) float32 density in kg/m^3, in id order: the solver's own, i.e. the integrated continuity density
        (WCSPH's default ``density="continuity"``) or the summation density at the current positions
        (``density="summation"``, and DFSPH)."""
        self._refresh_density()
        return self.state.densities.numpy()[self._order()]

    def pressures(self) -> np.ndarray:
        """(N,) float32 pressure in Pa, in id order: WCSPH's state equation at the current density; DFSPH's the
        pressure of the last step's constant-density solve (computed at that step's start positions)."""
        self._refresh_density()
        return self.state.pressures.numpy()[self._order()]

    def probe_pressure(self, points, hydrostatic_correction: bool = True) -> np.ndarray:
        """Pressure in Pa at ``points`` ((P, dim) or (P, 3) in m; one point may be given as (dim,)), interpolated
        from the fluid particles within h of each point by a Shepard-normalised kernel sum with the hydrostatic
        term of Adami et al. (2012), so points on a wall surface (sensors) read the wall pressure (see
        ``warpsph/diagnostics/probes.py``). Returns (P,) float64; NaN where no fluid particle is within h."""
        m = self.model
        pts = _probes.check_points(points, m.dim)
        self._refresh_density()  # pressures at the current positions; builds the neighbour grid on them
        gravity = np.array(m.coefficients.gravity.numpy()[0], np.float64)
        cfg = m.config
        gravity[list(cfg.periodic_axes)] = 0.0  # no hydrostatic pressure along a periodic axis (Scene)
        return _probes.probe_pressure(self.solver.grid.id, self.state.positions, self.state.densities,
                                      self.state.pressures, pts, m.support_radius, gravity, m.numerics.kernel,
                                      m.dim, m.device, hydrostatic_correction=hydrostatic_correction,
                                      periodic_lower=cfg.periodic_lower, periodic_lengths=cfg.periodic_lengths)

    # ---- frames ---------------------------------------------------------------------------------------------
    def run(self, duration: float, fps: float = 30.0, out=None, *, attributes=(), progress: bool = True,
            on_frame=None, usd_mode: str = "auto", vtk_out=None, particles: str = "instancer", color_by=None,
            color_range=None, surface: bool = False, surface_out=None, surface_options=None) -> dict:
        """Simulates ``duration`` s (rounded to whole frames), writing ``fps`` frames per second (frame 0 is the
        start) to the USD cache ``out`` (.usd/.usda/.usdc; None: no file). ``attributes`` picks per-particle
        primvars ("density", "pressure", "speed"). ``usd_mode``: "auto", "single" or "clips"; ``particles``:
        "instancer" (a point instancer of spheres) or "points" (UsdGeomPoints); ``color_by`` (one of ``attributes``)
        with ``color_range`` (low, high) colours the particles (docs/usd.md). ``vtk_out`` (a .pvd path) also writes
        the frames for ParaView. ``surface=True`` reconstructs the fluid's surface at every frame (warpsph.surface;
        ``surface_options`` a ``SurfaceOptions`` or a dict of its fields; dim = 3) and writes it as
        /World/FluidSurface into ``out``, or into ``surface_out`` (a separate USD file of the surface alone)
        (docs/rendering.md). ``on_frame(sim, frame)`` is called after each frame. Returns a summary dict:

            particles, boundary_particles, substeps, frames (written, frame 0 included), wall_time_s, simulated_s,
            output, surface_output (where the surface went, or None), clamped, device, frame_graphs (whether the
            frames ran as captured graphs);
            frame_substeps: list of int, the substeps of frames 1..n (entry k - 1 for frame k);
            frame_peak_speeds: list of float, m/s, the largest particle speed the divergence guard read in each of
            frames 1..n (at its checks, after every batch of substeps), peak_speed (m/s, their largest) and
            speed_limit (m/s, the guard's limit at t = 0);
            DFSPH only: density_iterations, divergence_iterations (totals of the run), *_iterations_per_substep, and
            frame_density_iterations, frame_divergence_iterations: lists of int, the iterations of frames 1..n
            (divide by frame_substeps for the per-substep mean of a frame).
        """
        duration = check_positive("duration", duration, "s")
        fps = check_positive("fps", fps, "1/s")
        n_frames = frame_count(duration, fps)
        attributes = check_frame_attributes(attributes)
        check_choice("usd_mode", usd_mode, USD_MODES)
        check_choice("particles", particles, PARTICLE_FORMATS)
        if color_by is not None and color_by not in attributes:
            raise ValueError(f"color_by must be one of the attributes written ({attributes}); got {color_by!r}")
        # every argument is checked before a writer opens: opening one replaces an existing cache of that name
        path = _usd.check_output_path(out) if out is not None else None
        if vtk_out is not None:
            vtk_path = _vtk.check_pvd_path(vtk_out, "vtk_out")
        surface_path, reconstructor = self._surface_output(surface, path, surface_out, surface_options)
        m = self.model  # frame 0 is the state as it is: a particle outside the tank would be clamped after it
        domain_error = _guard.check_domain(self.state, m.domain_lower, m.domain_upper, m.dim, "before frame 0")
        if domain_error:
            raise ValueError(f"run: {domain_error}")
        writers = []
        try:
            if path is not None:
                writers.append(_usd.UsdCacheWriter(
                    path, fps=fps, particle_radius=0.5 * self.model.spacing, up_axis=self._up_axis(),
                    colliders=self._colliders(_usd), attributes=attributes, mode=usd_mode,
                    expected_frames=n_frames + 1, expected_particles=self._most_particles(), dim=self.model.dim,
                    particles=particles, color_by=color_by, color_range=color_range,
                    surface=reconstructor is not None and surface_path is None,
                    collider_transforms=self._collider_transforms(n_frames, fps)))
            if vtk_out is not None:
                writers.append(_vtk.VtkSeriesWriter(vtk_path, fps=fps, attributes=attributes, dim=self.model.dim))
            if surface_path is not None:
                writers.append(_usd.UsdCacheWriter(
                    surface_path, fps=fps, up_axis=self._up_axis(), mode=usd_mode, expected_frames=n_frames + 1,
                    expected_particles=self._most_particles(), dim=self.model.dim, particles="none", surface=True))
        except BaseException:
            for w in writers:
                w.close()
            raise
        start_time = self.time
        wall0 = _time.perf_counter()
        steps0 = self.substeps
        iterations0 = self.solver_iterations()
        frame_substeps, frame_peak_speeds, frame_iterations = [], [], {"density": [], "divergence": []}
        bar = _Progress(n_frames) if progress else None
        self._surface_reconstructor = reconstructor  # read by _write_frame during this run
        try:
            for frame in range(n_frames + 1):
                self.frame = frame
                if frame > 0:
                    steps_before, before = self.substeps, self.solver_iterations()
                    self._guard_peak.zero_()
                    self.advance_to(start_time + frame / fps)  # checks for divergence after every batch
                    frame_substeps.append(self.substeps - steps_before)
                    frame_peak_speeds.append(float(self._guard_peak.numpy()[0]))
                    if before:
                        after = self.solver_iterations()
                        for name, values in frame_iterations.items():
                            key = f"{name}_iterations_total"
                            values.append(after[key] - before[key])
                if writers:
                    self._write_frame(writers, frame, attributes)
                if on_frame is not None:
                    on_frame(self, frame)
                if progress:
                    bar.update(frame, self.time, self.substeps - steps0, _time.perf_counter() - wall0,
                               self._iteration_note(iterations0, steps0))
        finally:
            self._surface_reconstructor = None
            for w in writers:
                w.close()
            if progress:
                bar.close()
        summary = {"particles": self.fluid_count, "boundary_particles": self.model.boundary_count,
                   "substeps": self.substeps - steps0, "frames": n_frames + 1,
                   "wall_time_s": _time.perf_counter() - wall0, "simulated_s": self.time - start_time,
                   "output": str(out) if out is not None else None, "clamped": self.clamped_count,
                   "obstacle_penetrations": self.obstacle_penetrations,
                   "device": str(self.model.device), "frame_substeps": frame_substeps,
                   "frame_graphs": bool(self.frame_graphs), "frame_peak_speeds": frame_peak_speeds,
                   "peak_speed": max(frame_peak_speeds, default=0.0), "speed_limit": self.speed_limit,
                   "surface_output": None if reconstructor is None else str(surface_path or path)}
        if self._flow is not None:  # totals since the build
            summary.update(emitted_particles=self._flow.emitted_particles,
                           removed_particles=self._flow.removed_particles)
        substeps = max(summary["substeps"], 1)
        for name, done in iterations_done(iterations0, self.solver_iterations()).items():
            summary[f"{name}_iterations"] = done
            summary[f"{name}_iterations_per_substep"] = done / substeps
            summary[f"frame_{name}_iterations"] = frame_iterations[name]
        return summary

    def _most_particles(self) -> int:
        """The most fluid particles a frame can hold: the count now, or a flow's capacity."""
        return self.fluid_count if self._flow is None else self._flow.capacity

    def _iteration_note(self, iterations0: dict, steps0: int) -> str:
        """For the progress line: the pressure solvers' iterations per substep so far in this run (DFSPH)."""
        done = iterations_done(iterations0, self.solver_iterations())
        if not done:
            return ""
        n = max(self.substeps - steps0, 1)
        return f"  iterations/substep {done['density'] / n:.1f} + {done['divergence'] / n:.1f}"

    def _write_frame(self, writers, frame: int, attributes) -> None:
        s = self.state
        extra = {}
        if "density" in attributes or "pressure" in attributes:
            self._refresh_density()
            if "density" in attributes:
                extra["density"] = s.densities.numpy()
            if "pressure" in attributes:
                extra["pressure"] = s.pressures.numpy()
        vel = s.velocities.numpy()
        if "speed" in attributes:
            extra["speed"] = np.linalg.norm(vel, axis=1).astype(np.float32)
        pos, ids = s.positions.numpy(), s.ids.numpy().astype(np.int64)
        # in id order, so that every frame lists the particles alike whatever reordering did to the arrays (readers
        # that match points by index rather than by the ids primvar see no particle jump)
        order = np.argsort(ids, kind="stable")
        pos, vel, ids = pos[order], vel[order], ids[order]
        extra = {name: values[order] for name, values in extra.items()}
        # the surface is reconstructed on the device from the positions in storage order (the order is irrelevant)
        reconstructor = getattr(self, "_surface_reconstructor", None)
        mesh = reconstructor(s.positions) if reconstructor is not None else None
        for w in writers:
            if not getattr(w, "has_surface", False):
                w.write_frame(frame, pos, vel, ids, extra)
            elif w.has_particles:
                w.write_frame(frame, pos, vel, ids, extra, surface=mesh)
            else:
                w.write_frame(frame, surface=mesh)

    def _surface_output(self, surface, path, surface_out, surface_options):
        """``run``'s surface arguments, checked before any writer opens: (the separate surface file or None, the
        ``SurfaceReconstructor`` or None)."""
        if not isinstance(surface, (bool, np.bool_)):
            raise ValueError(f"surface must be True or False; got {surface!r}")
        if not surface:
            if surface_out is not None or surface_options is not None:
                raise ValueError("surface_out, surface_options: they need surface=True")
            return None, None
        surface_path = None
        if surface_out is not None:
            surface_path = check_path(surface_out, _usd.USD_EXTENSIONS, "surface_out", "USD file")
            if surface_path == path:
                raise ValueError("surface_out: name a file other than out, or leave it None to write the surface "
                                 "into out")
        elif path is None:
            raise ValueError("surface: the surface is written into the USD cache out or into surface_out; give "
                             "one of them")
        reconstructor = SurfaceReconstructor(self.model.spacing, surface_options, device=self.model.device,
                                             dim=self.model.dim)
        return surface_path, reconstructor

    def _up_axis(self) -> str:
        g = self.model.coefficients.gravity.numpy()[0]
        return "Z" if abs(g[2]) > abs(g[1]) else "Y"

    def _collider_transforms(self, frames: int, fps: float) -> dict:
        """{collider name: {frame: 4 x 4 matrix (x = M x0)}} of the moving solids for frames 0 .. ``frames`` of a run
        from now at ``fps`` (their motions at each frame's time), for the USD cache's colliders."""
        if self.scene is None:
            return {}
        start = self.time
        out = {}
        for solid in self.model.solids:
            if solid.motion is None:
                continue
            name = {"tank": "Tank", "box": f"Obstacle_{solid.index}"}.get(solid.kind, f"ObstacleMesh_{solid.index}")
            out[name] = {frame: solid.motion.pose(start + frame / fps).matrix() for frame in range(frames + 1)}
        return out

    def _colliders(self, usd_module):
        sc = self.scene
        if sc is None:
            return ()

        def pad(v):
            return tuple(float(c) for c in as_vec3(v))
        out = []
        if sc.tank is not None:
            # open against gravity (the largest component's axis; +y without gravity) and on periodic axes
            g = np.asarray(as_vec3(sc.gravity), float)
            up = int(np.argmax(np.abs(g))) if np.any(g) else 1
            names = "xyz"
            open_faces = {("-" if g[up] > 0 else "+") + names[up]}
            open_faces |= {sign + names[a] for a in sc.periodic for sign in "-+"}
            open_faces |= {side[1] + side[0] for side in getattr(sc, "open_sides", ())}  # "x+" -> "+x"
            out.append(usd_module.ColliderBox("Tank", pad(sc.tank.lower), pad(sc.tank.upper), kind="tank",
                                              open_faces=tuple(sorted(open_faces))))
        for k, ob in enumerate(sc.obstacles):
            out.append(usd_module.ColliderBox(f"Obstacle_{k}", pad(ob.lower), pad(ob.upper), kind="box"))
        for k, ob in enumerate(sc.mesh_obstacles):  # 2D polygons extruded by a wall depth so that they can be seen
            out.append(mesh_collider(f"ObstacleMesh_{k}", ob.surface, 2.0 * self.model.spacing))
        return tuple(out)


def _moving_boxes(model):
    """(slots, lower, upper, count) device arrays of the model's moving obstacle boxes (their rest boxes, m, and
    their slots in ``MovingWalls``), or None without one."""
    moving = model.moving
    if moving is None:
        return None
    boxes = [(slot, solid) for index, slot in moving.solid_slots.items()
             for solid in (model.solids[index],) if solid.kind == "box" and solid.index >= 0]
    if not boxes:
        return None
    return (wp.array([slot for slot, _ in boxes], dtype=wp.int32, device=model.device),
            wp.array([wp.vec3(*solid.lower) for _, solid in boxes], dtype=wp.vec3, device=model.device),
            wp.array([wp.vec3(*solid.upper) for _, solid in boxes], dtype=wp.vec3, device=model.device),
            wp.zeros(1, dtype=wp.int32, device=model.device))


def _clock(seconds: float) -> str:
    """``seconds`` as h:mm:ss (or m:ss under an hour)."""
    seconds = max(int(round(seconds)), 0)
    hours, rest = divmod(seconds, 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


class _Progress:
    """The progress line of ``Simulation.run`` on stderr: frame, simulated time, substeps per second, elapsed wall
    time and the estimated time left. On a terminal one line is redrawn in place; into a file or pipe (a log) a new
    line is written for every tenth of the run and the last frame, without carriage returns."""

    def __init__(self, n_frames: int, stream=None):
        self.n_frames = max(int(n_frames), 1)
        self.stream = stream if stream is not None else sys.stderr
        self.interactive = bool(getattr(self.stream, "isatty", lambda: False)())
        self.written = False
        self._next_logged = 0

    def line(self, frame: int, sim_time: float, substeps: int, wall: float, note: str = "") -> str:
        done = int(30 * frame / self.n_frames)
        rate = substeps / wall if wall > 0 else 0.0
        eta = wall / frame * (self.n_frames - frame) if frame > 0 else float("nan")
        left = _clock(eta) if math.isfinite(eta) else "?"
        return (f"[{'#' * done}{'.' * (30 - done)}] frame {frame}/{self.n_frames}  t = {sim_time:.4f} s  "
                f"{substeps} substeps  {rate:.0f} substeps/s  elapsed {_clock(wall)}  left {left}{note}")

    def update(self, frame: int, sim_time: float, substeps: int, wall: float, note: str = "") -> None:
        if self.interactive:
            self.stream.write("\r" + self.line(frame, sim_time, substeps, wall, note))
        elif frame >= self._next_logged or frame == self.n_frames:
            self.stream.write(self.line(frame, sim_time, substeps, wall, note) + "\n")
            self._next_logged = frame + max(self.n_frames // 10, 1)
        else:
            return
        self.written = True
        self.stream.flush()

    def close(self) -> None:
        if self.interactive and self.written:
            self.stream.write("\n")
            self.stream.flush()
