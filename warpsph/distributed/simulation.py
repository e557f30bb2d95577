"""DistributedSimulation: one scene stepped by several MPI ranks, each owning a slab of the domain.

Every rank builds the whole scene (the build is deterministic, so all ranks hold the same particles and walls),
then keeps the fluid particles of its slab (``decomposition``) and the wall particles within its slab's halo, in a
local ``Model`` and a solver of the same numerics. A substep on every rank:

  1. (every ``rebalance_every`` substeps) new slab bounds at the particle-count quantiles (a histogram summed over
     the ranks), and the local walls refiltered;
  2. migration: owned particles whose coordinate left the slab go to the rank that holds it now (full records, ids
     permanent);
  3. ghosts: the particles within ``halo`` of another rank's slab are copied there; local arrays are then
     [owned | ghosts];
  4. the solver's step on the local arrays, with ``GhostExchange`` as its exchange hook: the passes whose results
     neighbours read run over the owned particles and the ghosts' values come from their owners before each pass
     that reads them; the time step's maxima are reduced over all ranks (every rank takes the same dt), and so is
     DFSPH's residual (every rank stops its Jacobi iterations at the same one);
  5. the divergence guard over the owned particles, its flags combined over all ranks: a rank that diverges stops
     every rank with ``SimulationDiverged``.

The halo is 2 h + dx: a wall particle within h of an owned particle gets its pressure and velocity from the fluid
within h of it (Adami et al. 2012), up to 2 h from the slab, and a term's pre-pass field of a ghost within h
(surface normals, curvature) reads that ghost's neighbours within h. docs/distributed.md has the design, the
exchange points and the limits.
"""

from __future__ import annotations

import functools
import json
import math
import operator
import os
import pathlib
import sys
import time as _time
import types

import numpy as np
import warp as wp

from .. import builder
from ..control import Clock, ClockReadings
from ..diagnostics import guard as _guard
from ..errors import CheckpointError, SimulationDiverged
from ..model import Model
from ..options import available_cpus, clamp_allowance, speed_allowance
from ..simulation import Simulation, check_frame_attributes, frame_count, iterations_done
from ..solvers import solver_class
from ..state import State
from ..version import __version__
from . import comm as _comm
from . import decomposition as _dec
from .exchange import GHOST_FIELDS, MIGRATION_FIELDS, GhostExchange, pack, read, unpack, write

#: the checkpoint manifest's format name and version
MANIFEST_FORMAT = "warpsph-distributed-checkpoint"
MANIFEST_VERSION = 1
#: local capacity over the most local particles seen when the arrays are (re)allocated: room for migration and
#: rebalancing before the next reallocation
CAPACITY_FACTOR = 1.25


class DistributedSimulation(ClockReadings):
    """A scene stepped by the ranks of an MPI communicator (``mpiexec -n K python script.py``).

    Every rank calls every method (each one is collective); results that are arrays are returned on every rank
    (``positions``, ``velocities``, ``ids``) or on rank 0 (the frames ``run`` writes).

    Args:
        scene: a ``Scene`` (built identically on every rank)
        device: "cpu", "cuda" (one GPU per rank, by its rank on the node), "cuda:k", a Warp device, or None (CUDA
            where present, else the CPU)
        solver: "wcsph" or "dfsph"
        comm: the mpi4py communicator (default ``MPI.COMM_WORLD``)
        rebalance_every: substeps between two re-placements of the slab bounds at the particle-count quantiles
            (0: never; default 100)
        **numerics: the numerics keywords of ``Scene.build``

    Attributes:
        rank, ranks: this process's rank and the communicator's size
        axis: the slab axis (0 = x, 1 = y, 2 = z): the longest non-periodic axis of the domain
        bounds: (ranks + 1,) float64, m: slab r is [bounds[r], bounds[r + 1]) along ``axis``
        halo: the ghost layer's width in m (2 h + dx)
        model: this rank's local ``Model`` (its walls: those within ``halo`` of the slab); ``full_model`` the
            whole scene's (kept for the USD colliders)
        solver: the local solver (capacity-sized; it steps owned + ghost particles)
        clock: the ``Clock`` (the same values on every rank)
        migrated: particles that left this rank's slab for another since the start (int)
        rebalances: rebalances that moved the bounds since the start (int)
        bytes_exchanged: bytes this rank sent since the start (substep records, pass exchanges, reductions)
    """

    def __init__(self, scene, device=None, solver: str = "wcsph", *, comm=None, rebalance_every: int = 100,
                 **numerics):
        self.comm = comm if comm is not None else _comm.world()
        self.rank, self.ranks = int(self.comm.Get_rank()), int(self.comm.Get_size())
        if isinstance(rebalance_every, bool) or not isinstance(rebalance_every, (int, np.integer)) \
                or rebalance_every < 0:
            raise ValueError(f"rebalance_every must be an integer >= 0 (substeps; 0: never); got {rebalance_every!r}")
        self.rebalance_every = int(rebalance_every)
        wp_device = _comm.rank_device(device, self.comm)
        if wp.get_device(wp_device).is_cpu and numerics.get("cpu_threads") is None:
            # the node's cores shared by its ranks: more threads than cores only contend (Numerics.cpu_threads)
            numerics["cpu_threads"] = max(1, available_cpus() // _comm.local_size(self.comm))
        full_model, full_state = builder.build(scene, device=wp_device, solver=solver, **numerics)
        self._setup(scene, full_model, full_state)

    # ---- construction ------------------------------------------------------------------------------------------
    def _setup(self, scene, full_model, full_state, records=None) -> None:
        """Checks what a distributed run supports, places the slabs and keeps this rank's particles: those of
        ``full_state`` or, from a checkpoint, the ``records`` (all ranks' particles, MIGRATION_FIELDS + solver's)."""
        _check_supported(full_model, scene)
        self.scene = scene
        self.full_model = full_model
        m = full_model
        self.device = m.device
        self.dim = m.dim
        lower, upper = _extent(full_model, full_state)
        self.axis = _dec.slab_axis(lower, upper, m.config.periodic_axes, m.dim)
        self._extent = (float(lower[self.axis]), float(upper[self.axis]))
        self.halo = 2.0 * m.support_radius + m.spacing
        self._solver_cls = solver_class(m.config.solver)
        self._solver_fields = tuple((name, 1) for name in _per_particle_names(self._solver_cls))
        self._fields = MIGRATION_FIELDS + self._solver_fields
        if records is None:
            host = {name: read(getattr(full_state, name), full_state.particle_count)
                    for name, _ in MIGRATION_FIELDS}
            for name, _ in self._solver_fields:
                host[name] = np.zeros(full_state.particle_count, np.float32)
            records = pack(host, self._fields)
        self.global_count = len(records)
        if self.global_count < self.ranks:
            raise ValueError(f"ranks: {self.ranks} ranks for {self.global_count} fluid particles; use at most "
                             f"{self.global_count} ranks")
        coordinate = records[:, self.axis]
        self.bounds = _dec.quantile_bounds(coordinate, self.ranks)
        self._owned = records[_dec.owners(coordinate, self.bounds) == self.rank]
        self.speed_limit, self.speed_growth, _ = _guard.speed_limit(m, full_state, scene)
        self.min_dt = 1e-4 * m.numerics.cfl * self._solver_cls.cfl_length(m) / m.speed_of_sound
        self.clock = Clock(m.device)
        self.frame = 0
        self.migrated = 0
        self.rebalances = 0
        self._substeps_since_rebalance = 0
        self._exchange = GhostExchange(self.comm, m.device)
        self.solver = None
        self.model = None
        self._capacity = 0
        self._states = None
        self._loaded = False
        self._placed = False  # whether the local arrays hold this substep's owned and ghost particles
        self._flags = wp.zeros(1, dtype=wp.int32, device=m.device)
        self._worst_speed = wp.zeros(1, dtype=wp.float32, device=m.device)
        self._fast_count = wp.zeros(1, dtype=wp.int32, device=m.device)  # owned particles above the speed limit
        self._local_model()
        self._place_particles()
        self._placed = True

    def _local_model(self) -> None:
        """This rank's Model: the full model's walls within ``halo`` of the slab (their Akinci volumes and normals
        as the full set gave them), everything else shared."""
        m = self.full_model
        walls = m.boundary_positions.numpy()
        keep = _dec.wall_mask(walls[:, self.axis], self.bounds, self.halo, self.rank) if len(walls) else \
            np.zeros(0, bool)
        domain = None if m.domain_lower is None else (tuple(m.domain_lower), tuple(m.domain_upper))
        self.model = Model(dim=m.dim, spacing=m.spacing, support_radius=m.support_radius,
                           rest_density=m.rest_density, speed_of_sound=m.speed_of_sound,
                           particle_volume=m.particle_volume, gradient_scale=m.gradient_scale, numerics=m.numerics,
                           config=m.config, coefficients=m.coefficients, boundary_positions=walls[keep],
                           boundary_volumes=m.boundary_volumes.numpy()[keep],
                           boundary_normals=m.boundary_normals.numpy()[keep], domain=domain, grid_dims=m.grid_dims,
                           device=m.device, solids=m.solids, boundary_solids=m.boundary_solids.numpy()[keep])
        self._new_solver(max(self._capacity, 1))

    def _new_solver(self, capacity: int) -> None:
        """A local solver and two States for ``capacity`` local particles; the solver's scalars carry over."""
        old = self.solver
        solver = self._solver_cls(self.model, capacity)
        if old is not None:
            for name, array in old.carried_arrays().items():
                target = solver.carried_arrays().get(name)
                if target is not None and array.shape == target.shape and array.shape[0] == 1:
                    wp.copy(target, array)
        solver.exchange = self._exchange
        self.solver = solver
        if self._states is None or self._states[0].particle_count != capacity:
            zeros = np.zeros(capacity)
            self._states = [State.from_numpy(np.zeros((capacity, 3)), np.zeros((capacity, 3)), zeros + 1.0,
                                             np.zeros(capacity, np.int32), device=self.model.device)
                            for _ in range(2)]
        self._capacity = capacity

    def _ensure_capacity(self, local: int) -> None:
        """Room for ``local`` particles (owned + ghosts): new States and solver where the arrays are too small (their
        contents are rewritten by the placement that asked)."""
        if local > self._capacity:
            capacity = min(max(int(CAPACITY_FACTOR * local) + 16, local), max(self.global_count, local))
            self._states = None
            self._new_solver(capacity)

    # ---- the substep's exchanges ----------------------------------------------------------------------------
    def _download(self) -> np.ndarray:
        """This rank's owned particles' records (MIGRATION_FIELDS and the solver's per-particle arrays)."""
        if not self._loaded:
            return self._owned
        n = self._exchange.owned_count
        s = self._states[0]
        host = {name: read(getattr(s, name), n) for name, _ in MIGRATION_FIELDS}
        for name, _ in self._solver_fields:
            host[name] = read(getattr(self.solver, name), n)
        return pack(host, self._fields)

    def _migrate(self, records: np.ndarray) -> np.ndarray:
        """The owned records after sending those outside this rank's slab to their slab's rank (one Alltoallv)."""
        destination = _dec.owners(records[:, self.axis], self.bounds)
        leaving = destination != self.rank
        order = np.argsort(destination[leaving], kind="stable")
        sent = records[leaving][order]
        counts = np.bincount(destination[leaving], minlength=self.ranks)
        arrived, _ = _comm.alltoallv_rows(self.comm, sent, counts)
        self._exchange.bytes_sent += sent.nbytes
        self.migrated += int(leaving.sum())
        return np.concatenate([records[~leaving], arrived])

    def _place_particles(self) -> None:
        """Migration, the rebalance when due, and the ghosts: the local arrays [owned | ghosts] of this substep."""
        records = self._download()
        if self.rebalance_every and self._substeps_since_rebalance >= self.rebalance_every:
            self._substeps_since_rebalance = 0
            self._rebalance(records[:, self.axis])
        owned = self._migrate(records)
        if min(self.comm.allgather(len(owned))) == 0:  # every rank keeps a particle: rebalance now
            self._rebalance(owned[:, self.axis])
            owned = self._migrate(owned)
            counts = self.comm.allgather(len(owned))
            if min(counts) == 0:
                raise ValueError(f"ranks: a slab holds no fluid particle even after rebalancing (owned counts "
                                 f"{counts}); use fewer ranks")
        # ghosts: GHOST_FIELDS of the owned particles within the halo of each other rank's slab
        lists = _dec.ghost_destinations(owned[:, self.axis], self.bounds, self.halo, self.rank)
        send_slots = np.concatenate(lists)
        send_counts = np.array([len(x) for x in lists], dtype=np.int64)
        ghost_cols = _ghost_columns(self._fields)
        sent = owned[send_slots][:, ghost_cols]
        ghost_rows, received_counts = _comm.alltoallv_rows(self.comm, sent, send_counts)
        self._exchange.bytes_sent += sent.nbytes
        n_own, n_ghost = len(owned), len(ghost_rows)
        self._ensure_capacity(n_own + n_ghost)
        s = self._states[0]
        values = unpack(owned, self._fields)
        ghosts = unpack(ghost_rows, GHOST_FIELDS)
        for name, _ in MIGRATION_FIELDS:
            write(getattr(s, name), values[name])
            if name in ghosts:
                write(getattr(s, name), ghosts[name], n_own)
        for name, _ in self._solver_fields:
            write(getattr(self.solver, name), values[name])
        self._exchange.set_lists(n_own, self.global_count, send_slots, send_counts, received_counts)
        self.solver.set_particle_count(n_own + n_ghost)
        self.solver.particles_reordered()  # the slots hold other particles now: a Verlet list builds anew
        self._local_count = n_own + n_ghost
        self._loaded = True

    def _rebalance(self, coordinate: np.ndarray) -> None:
        """Slab bounds at the count quantiles of the ranks' summed histogram; the local walls follow."""
        lo, hi = self._extent
        lo = min(lo, float(self.comm.allreduce(float(coordinate.min()) if len(coordinate) else math.inf,
                                               op=_comm.mpi().MIN)))
        hi = max(hi, float(self.comm.allreduce(float(coordinate.max()) if len(coordinate) else -math.inf,
                                               op=_comm.mpi().MAX)))
        counts = _comm.allreduce_sum(self.comm, _dec.histogram(coordinate, lo, hi))
        bounds = _dec.histogram_bounds(counts, lo, hi, self.ranks)
        if not np.array_equal(bounds, self.bounds):
            self.bounds = bounds
            self.rebalances += 1
            self._local_model()

    # ---- time ------------------------------------------------------------------------------------------------
    @property
    def fluid_count(self) -> int:
        """The fluid particles of all ranks."""
        return self.global_count

    @property
    def owned_count(self) -> int:
        """The fluid particles this rank owns now."""
        return self._exchange.owned_count

    @property
    def bytes_exchanged(self) -> int:
        return int(self._exchange.bytes_sent)

    @property
    def clamped_count(self) -> int:
        """Particles the safety clamp moved back into the tank since the start, over all ranks."""
        return int(self.comm.allreduce(int(self.solver.clamp_count.numpy()[0])))

    def advance_to(self, end_time: float) -> None:
        """Advances every rank to the absolute time ``end_time`` (s), hit exactly (as ``Simulation.advance_to``)."""
        if not math.isfinite(end_time):
            raise ValueError(f"end_time must be a finite time in s; got {end_time!r}")
        if end_time < self.time:
            raise ValueError(f"end_time must not be before the simulation's time ({self.time!r} s); got "
                             f"{end_time!r} s")
        self.clock.set_end_time(end_time)
        stepped = False
        with wp.ScopedDevice(self.device):
            while True:
                now, dt = self.time, self.last_dt
                self._check_time_step(now, dt, stepped)
                if now >= end_time:
                    return
                self._substep()
                stepped = True

    def _substep(self) -> None:
        """One clocked substep on every rank: the particles' placement, the step, the guard."""
        if not self._placed:
            self._place_particles()
        s0, s1 = self._states
        n = self._local_count
        self.solver.step(s0.view(n), s1.view(n), None, clock=self.clock)
        self._states = [s1, s0]
        self._placed = False  # the ghost slots of the new State hold nothing current
        self._substeps_since_rebalance += 1
        self.check_divergence()

    def check_divergence(self) -> None:
        """The divergence guard over the owned particles, its flags combined over all ranks (as
        ``Simulation.check_divergence``): every rank raises ``SimulationDiverged`` if one found a failure."""
        m = self.model
        s = self._states[0]
        _guard.launch_particle_checks(m, s.positions, s.velocities, s.densities, self.owned_count,
                                      self.speed_limit, self.speed_growth, self.clock.time,
                                      getattr(self.solver, "neighbours", None), self._flags, self._worst_speed,
                                      self._fast_count)
        # one collective: every rank's (flags, largest speed, clamp count, count above the speed limit)
        rows = self.comm.allgather((int(self._flags.numpy()[0]), float(self._worst_speed.numpy()[0]),
                                    int(self.solver.clamp_count.numpy()[0]), int(self._fast_count.numpy()[0])))
        clamped = m.numerics.clamp_policy == "diverge" and \
            sum(row[2] for row in rows) > clamp_allowance(self.global_count)
        fast = sum(row[3] for row in rows) > speed_allowance(self.global_count)
        flags = [row[0] | (_guard.CLAMPED if clamped else 0) | (_guard.RUNAWAY_SPEED if fast and row[3] else 0)
                 for row in rows]
        every = functools.reduce(operator.or_, flags)
        speed = max(row[1] for row in rows)
        if not every:
            return
        failed = [name for bit, name in _guard.QUANTITY_NAMES.items() if every & bit]
        ranks = [r for r, f in enumerate(flags) if f]
        t = self.time
        limit = self.speed_limit + self.speed_growth * t
        raise SimulationDiverged(
            f"simulation diverged at t = {t:.6g} s (frame {self.frame}) on rank(s) {ranks} of {self.ranks}: "
            f"{', '.join(failed)} (largest finite speed {speed:.3g} m/s, limit {limit:.3g} m/s). Try a smaller cfl, "
            f"a larger c0 or alpha.", time=t, frame=self.frame, quantity=failed[0], details={"ranks": ranks})

    # ---- results (collective; every rank gets the arrays, in id order) ---------------------------------------
    def _gathered(self, fields, root=None):
        """Owned records of ``fields`` from every rank, in id order: on every rank (root None) or on ``root``."""
        n = self.owned_count
        s = self._states[0]
        host = {name: read(getattr(s, name), n) for name, _ in fields}
        rows = _comm.gather_rows(self.comm, pack(host, fields), root=0)
        if root is None:
            rows = self.comm.bcast(rows, root=0)
        elif self.rank != root:
            return None
        values = unpack(rows, fields)
        order = np.argsort(values["ids"], kind="stable")
        return {name: v[order] for name, v in values.items()}

    def ids(self) -> np.ndarray:
        """Permanent particle ids of all ranks, (N,) int64, ascending (collective)."""
        return self._gathered((("ids", 1),))["ids"].astype(np.int64)

    def positions(self) -> np.ndarray:
        """(N, dim) float32 in m of all ranks' particles, in id order (collective)."""
        return self._gathered((("positions", 3), ("ids", 1)))["positions"][:, : self.dim]

    def velocities(self) -> np.ndarray:
        """(N, dim) float32 in m/s of all ranks' particles, in id order (collective)."""
        return self._gathered((("velocities", 3), ("ids", 1)))["velocities"][:, : self.dim]

    def owners(self) -> np.ndarray:
        """The rank owning each particle now, (N,) int64 in id order (collective)."""
        ids = self.comm.allgather(read(self._states[0].ids, self.owned_count))
        out = np.empty(self.global_count, np.int64)
        for r, chunk in enumerate(ids):
            out[chunk] = r
        return out

    def solver_iterations(self) -> dict:
        """DFSPH's iteration statistics (the same on every rank: the stop decisions are global); {} for WCSPH."""
        return self.solver.iteration_stats()

    # ---- frames ------------------------------------------------------------------------------------------------
    def run(self, duration: float, fps: float = 30.0, out=None, *, attributes=(), progress: bool = True,
            usd_mode: str = "auto", particles: str = "instancer") -> dict:
        """Simulates ``duration`` s at ``fps`` frames per second (frame 0 is the start); each frame is gathered to
        rank 0, which writes it into the one USD cache ``out`` with ``warpsph.UsdCacheWriter`` (the same cache a
        single process writes: one instancer). ``attributes``: "density", "pressure", "speed". Returns the summary
        dict on every rank (``Simulation.run``'s keys that apply, plus ranks, migrated, rebalances and
        bytes_exchanged of this rank)."""
        from ..io import usd as _usd

        if not (math.isfinite(duration) and duration > 0.0):
            raise ValueError(f"duration must be a positive time in s; got {duration!r}")
        if not (math.isfinite(fps) and fps > 0.0):
            raise ValueError(f"fps must be a positive rate in 1/s; got {fps!r}")
        n_frames = frame_count(duration, fps)
        attributes = check_frame_attributes(attributes)
        writer, error = None, None
        if self.rank == 0 and out is not None:
            try:
                path = _usd.check_output_path(out)
                proxy = types.SimpleNamespace(model=self.full_model, scene=self.scene)
                writer = _usd.UsdCacheWriter(
                    path, fps=fps, particle_radius=0.5 * self.full_model.spacing,
                    up_axis=Simulation._up_axis(proxy), colliders=Simulation._colliders(proxy, _usd),
                    attributes=attributes, mode=usd_mode, expected_frames=n_frames + 1,
                    expected_particles=self.global_count, dim=self.dim, particles=particles)
            except Exception as e:  # noqa: BLE001 (any failure there must reach every rank, or they wait forever)
                error = e
        error = self.comm.bcast(error if error is None or self.rank == 0 else None, root=0)
        if error is not None:
            raise error if self.rank == 0 else ValueError(f"run: rank 0 could not open {out!r}: {error}")
        start, wall0, steps0, iterations0 = self.time, _time.perf_counter(), self.substeps, self.solver_iterations()
        frame_substeps = []
        try:
            for frame in range(n_frames + 1):
                self.frame = frame
                if frame > 0:
                    before = self.substeps
                    self.advance_to(start + frame / fps)
                    frame_substeps.append(self.substeps - before)
                if out is not None:
                    self._write_frame(writer, frame, attributes)
                if progress and self.rank == 0:
                    print(f"frame {frame}/{n_frames}  t = {self.time:.4g} s  substeps {self.substeps - steps0}",
                          file=sys.stderr)
        finally:
            if writer is not None:
                writer.close()
        summary = {"particles": self.global_count, "boundary_particles": self.full_model.boundary_count,
                   "substeps": self.substeps - steps0, "frames": n_frames + 1,
                   "wall_time_s": _time.perf_counter() - wall0, "simulated_s": self.time - start,
                   "output": str(out) if out is not None else None, "clamped": self.clamped_count,
                   "obstacle_penetrations": 0, "device": str(self.device), "frame_graphs": False,
                   "frame_substeps": frame_substeps, "ranks": self.ranks, "migrated": self.migrated,
                   "rebalances": self.rebalances, "bytes_exchanged": self.bytes_exchanged}
        substeps = max(summary["substeps"], 1)
        for name, done in iterations_done(iterations0, self.solver_iterations()).items():  # in this run, as Simulation
            summary[f"{name}_iterations"] = done
            summary[f"{name}_iterations_per_substep"] = done / substeps
        return summary

    def _write_frame(self, writer, frame: int, attributes) -> None:
        """Gathers the owned particles to rank 0, which writes the frame in id order; an error there stops all."""
        fields = [("positions", 3), ("velocities", 3), ("ids", 1)]
        if "density" in attributes or "pressure" in attributes:
            self._refresh_density()
            fields += [("densities", 1), ("pressures", 1)]
        values = self._gathered(tuple(fields), root=0)
        error = None
        if self.rank == 0:
            try:
                extra = {}
                if "density" in attributes:
                    extra["density"] = values["densities"]
                if "pressure" in attributes:
                    extra["pressure"] = values["pressures"]
                if "speed" in attributes:
                    extra["speed"] = np.linalg.norm(values["velocities"], axis=1).astype(np.float32)
                writer.write_frame(frame, values["positions"], values["velocities"],
                                   values["ids"].astype(np.int64), extra)
            except Exception as e:  # noqa: BLE001 (reported to every rank: the others would wait forever)
                error = e
        error = self.comm.bcast(error, root=0)
        if error is not None:
            raise error if self.rank == 0 else RuntimeError(f"run: rank 0 failed to write frame {frame}: {error}")

    def _refresh_density(self) -> None:
        """Summation density and pressures at the current positions (continuity density is current already)."""
        if not self._placed:
            self._place_particles()
            self._placed = True
        self.solver.compute_density(self._states[0].view(self._local_count))

    # ---- checkpoints -------------------------------------------------------------------------------------------
    def save(self, path) -> pathlib.Path:
        """Writes a checkpoint folder ``path``: one ``rank_<r>.npz`` per rank (its owned particles' records and its
        solver's carried scalars) and ``manifest.json`` (scene, numerics, clock, ranks). ``load`` resumes it on any
        number of ranks. Collective."""
        path = pathlib.Path(path)
        if self.rank == 0:
            path.mkdir(parents=True, exist_ok=True)
        self.comm.Barrier()
        records = self._download()
        # the solver's carried scalars (clamp counter, DFSPH's last step and iteration counters); a Verlet list
        # builds anew at every substep of a distributed run, so it is not saved
        carried = {f"solver.{k}": a.numpy() for k, a in self.solver.carried_arrays().items()
                   if a.ndim == 1 and a.shape[0] == 1 and not k.startswith("neighbours.")}
        file = path / f"rank_{self.rank}.npz"
        temporary = path / f".rank_{self.rank}.npz.tmp"
        with open(temporary, "wb") as f:
            np.savez(f, records=records, **carried)
        os.replace(temporary, file)
        counts = self.comm.gather(len(records), root=0)
        clamped = self.clamped_count
        if self.rank == 0:
            c = self.clock
            m = self.full_model
            manifest = {"format": MANIFEST_FORMAT, "version": MANIFEST_VERSION, "warpsph": __version__,
                        "scene": self.scene.to_dict(), "numerics": m.numerics.as_keywords(), "ranks": self.ranks,
                        "counts": [int(k) for k in counts], "fields": [list(f) for f in self._fields],
                        "time": float(c.time.numpy()[0]), "dt": float(c.dt.numpy()[0]),
                        "cfl_dt": float(c.cfl_dt.numpy()[0]), "substeps": int(c.substeps.numpy()[0]),
                        "frame": self.frame, "clamped": clamped, "axis": self.axis,
                        "bounds": [float(b) for b in self.bounds], "rebalance_every": self.rebalance_every,
                        "speed_limit": self.speed_limit, "speed_growth": self.speed_growth, "min_dt": self.min_dt,
                        "coefficients": {name: getattr(m.coefficients, name).numpy().tolist() for name in
                                         ("stiffness", "kinematic_viscosity", "alpha", "gravity")}}
            temporary = path / ".manifest.json.tmp"
            temporary.write_text(json.dumps(manifest, indent=1))
            os.replace(temporary, path / "manifest.json")
        self.comm.Barrier()
        return path

    @classmethod
    def load(cls, path, device=None, *, comm=None, rebalance_every: int | None = None) -> DistributedSimulation:
        """Resumes the checkpoint folder ``path`` (``save``) on this communicator's ranks, however many they are
        (its particles are split into new slabs at their count quantiles). Collective. Raises
        ``warpsph.CheckpointError`` for a missing or inconsistent folder."""
        from ..description import SceneDescription

        path = pathlib.Path(path)
        comm = comm if comm is not None else _comm.world()
        try:
            manifest = json.loads((path / "manifest.json").read_text())
        except (OSError, ValueError) as error:
            raise CheckpointError(f"checkpoint {str(path)!r}: no readable manifest.json ({error})") from None
        if manifest.get("format") != MANIFEST_FORMAT or manifest.get("version") != MANIFEST_VERSION:
            raise CheckpointError(f"checkpoint {str(path)!r}: manifest.json is not a {MANIFEST_FORMAT} of version "
                                  f"{MANIFEST_VERSION}")
        parts, carried = [], {}
        for r in range(int(manifest["ranks"])):
            try:
                with np.load(path / f"rank_{r}.npz", allow_pickle=False) as data:
                    parts.append(np.asarray(data["records"], np.float32))
                    if r == 0:
                        carried = {k[len("solver."):]: np.array(data[k]) for k in data.files if k.startswith("solver.")}
            except (OSError, KeyError, ValueError) as error:
                raise CheckpointError(f"checkpoint {str(path)!r}: rank_{r}.npz cannot be read ({error})") from None
            if len(parts[-1]) != manifest["counts"][r]:
                raise CheckpointError(f"checkpoint {str(path)!r}: rank_{r}.npz holds {len(parts[-1])} particles, the "
                                      f"manifest {manifest['counts'][r]}")
        records = np.concatenate(parts)
        records = records[np.argsort(unpack(records, tuple(map(tuple, manifest["fields"])))["ids"], kind="stable")]
        scene = SceneDescription.from_dict(manifest["scene"])
        numerics = dict(manifest["numerics"])
        solver = numerics.pop("solver")
        self = cls.__new__(cls)
        self.comm = comm
        self.rank, self.ranks = int(comm.Get_rank()), int(comm.Get_size())
        self.rebalance_every = int(manifest["rebalance_every"] if rebalance_every is None else rebalance_every)
        wp_device = _comm.rank_device(device, comm)
        full_model, full_state = builder.build(scene, device=wp_device, solver=solver, **numerics)
        if [list(f) for f in MIGRATION_FIELDS + tuple((n, 1) for n in _per_particle_names(solver_class(solver)))] \
                != manifest["fields"]:
            raise CheckpointError(f"checkpoint {str(path)!r}: its particle fields differ from this warpsph's")
        for name, values in manifest["coefficients"].items():
            getattr(full_model.coefficients, name).assign(np.asarray(values, np.float32))
        self._setup(scene, full_model, full_state, records=records)
        c = self.clock
        c.time.assign(np.array([manifest["time"]], np.float64))
        c.end_time.assign(np.array([manifest["time"]], np.float64))
        c.dt.assign(np.array([manifest["dt"]], np.float32))
        c.cfl_dt.assign(np.array([manifest["cfl_dt"]], np.float32))
        c.substeps.assign(np.array([manifest["substeps"]], np.int32))
        self.frame = int(manifest["frame"])
        self.speed_limit, self.speed_growth = float(manifest["speed_limit"]), float(manifest["speed_growth"])
        self.min_dt = float(manifest["min_dt"])
        for name, array in self.solver.carried_arrays().items():
            if name in carried and carried[name].shape == array.shape:
                array.assign(carried[name])
        # the clamp count is a total over the ranks: rank 0 carries it
        self.solver.clamp_count.assign(np.array([manifest["clamped"] if self.rank == 0 else 0], np.int32))
        return self


def _per_particle_names(solver_cls) -> tuple:
    """The solver's per-particle carried arrays (``Solver.per_particle_arrays``) by attribute name."""
    return ("density_totals", "divergence_totals") if solver_cls.name == "dfsph" else ()


def _ghost_columns(fields) -> list:
    """The record columns of GHOST_FIELDS within records of ``fields``."""
    starts, c = {}, 0
    for name, width in fields:
        starts[name] = (c, width)
        c += width
    return [k for name, _ in GHOST_FIELDS for k in range(starts[name][0], starts[name][0] + starts[name][1])]


def _extent(model, state):
    """The domain's box (m, 3 entries each): the tank's interior, else the periodic box, else the fluid's extent."""
    if model.domain_lower is not None:
        return np.array(model.domain_lower, np.float64), np.array(model.domain_upper, np.float64)
    x = state.positions.numpy().astype(np.float64)
    return x.min(0), x.max(0)


def _check_supported(model, scene) -> None:
    """ValueError naming a feature a distributed run does not support yet (never run silently wrong)."""
    if model.flow is not None:
        raise ValueError("emitters, sinks and open sides (warpsph.flow) are not supported by DistributedSimulation "
                         "yet; run the scene in one process (Scene.build)")
    if model.moving is not None:
        raise ValueError("moving solids (warpsph.motion) are not supported by DistributedSimulation yet; run the "
                         "scene in one process (Scene.build)")
