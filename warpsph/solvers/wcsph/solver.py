"""Weakly compressible SPH (WCSPH): a state equation for the pressure, explicit symplectic Euler steps.

Phases of ``WCSPHSolver.step`` (each cites its source; the kernels are in ``warpsph.solvers.wcsph.kernels``):
  0. moving solids (only where a solid has a ``warpsph.motion``): their wall particles' positions, normals,
     velocities and accelerations at t_n from the device clock, and the walls' grid (``warpsph.boundary.moving``)
  1. neighbours on x_n: the fluid's ``wp.HashGrid`` and, with ``Numerics.neighbour_list``, the per-step list of every
     fluid particle's fluid and wall neighbours (``warpsph.neighbours``)
  2. density and pressure: continuity density is integrated in phase 5 and only the state equation is evaluated
     here (Tait: Becker & Teschner 2007 Eq. 6, or the seed's p = k (rho - rho0), Müller et al. 2003 Eq. 12; with the
     list in the launch of phase 1 that copies the positions into cell order); with
     summation density rho_i = sum_j m_j W_ij (Müller et al. 2003, Eq. 3; walls after Akinci et al. 2012, Eq. 6)
  3. accelerations: the walls' pressures and no-slip velocities extrapolated from the fluid (Adami et al. 2012,
     ``warpsph.boundary.extrapolation``), then gravity, the pressure force (Monaghan 1992 Eq. 3.3's symmetric form, or
     Müller et al. 2003 Eq. 10) and the non-pressure terms (``warpsph.terms``: viscosity, artificial viscosity, the
     wall impact term, surface tension, adhesion; the terms' pre-passes first, ``Term.prepasses``: the surface
     normals and curvature), walls as particles (Akinci et al. 2012, Eq. 10)
  4. time step (optional, on the device): the CFL criteria (``warpsph.sph.time_step``), clipped to the clock's end
     (on CUDA with continuity density computed by phase 5's kick, the time advanced by its continuity pass)
  5. symplectic Euler: v_{n+1} = v_n + dt a_n, x_{n+1} = x_n + dt v_{n+1}; with continuity density
     rho_{n+1} = rho_n + dt D rho/Dt (Monaghan 1992, Eq. 2.6, with the density diffusion term) in the same pass as
     the drift; the safety clamp into the tank counts the particles it moves (shipped scenes keep it at zero)
Periodic axes: every neighbour loop sees the images across the periodic faces and the drift wraps positions into the
box. Every kernel comes from a factory keyed on the frozen ``SolverConfig``: a term that is off is not compiled.
"""

from __future__ import annotations

import weakref

import numpy as np
import warp as wp

from ...boundary.clamp import domain_box
from ...boundary.extrapolation import WallExtrapolation
from ...boundary.moving import advance_time
from ...boundary.walls import make_walls
from ...control import Clock
from ...launches import recording_tape
from ...model import Model
from ...neighbours.search import NeighbourSearch
from ...sph.state_equations import density_at_pressure
from ...sph.time_step import CflInputs, cfl_inputs, make_time_step_kernel
from ...state import State
from ...terms.base import PREPASS_SPLIT
from ...terms.context import prepass_kernels, term_fields
from ..base import Solver
from ..step_checks import check_dt, check_states
from .kernels import (
    ACCELERATION_SPLIT,
    CONTINUITY_SPLIT,
    DENSITY_SPLIT,
    make_acceleration_kernel,
    make_continuity_kernel,
    make_density_kernel,
    make_integrate_kernel,
    make_pressure_kernel,
    make_sorted_positions_pressure_kernel,
)


class StepScratch:
    """The working arrays of one ``WCSPHSolver.step``: allocated once, overwritten by every step that uses them.

    A solver owns one (``solver.scratch``), used by every step that is not given another. A differentiable rollout of
    k steps under ``wp.Tape`` needs k of them (``solver.new_scratch(requires_grad=True)``), so that the backward pass
    finds each step's neighbour grid and intermediate arrays as that step left them.

    Attributes:
        search: the step's ``NeighbourSearch`` (its ``grid``, ``neighbour_list`` and the loops' ``Neighbours``)
        grid: ``NeighbourGrid`` (``wp.HashGrid``, reserved for N points) built on the step's x_n
        neighbours: the step's ``NeighbourList`` on x_n (``Numerics.neighbour_list``), or None; its ``overflow``
            stays nonzero after a step whose lists were cut short (the Simulation's divergence guard checks it)
        accelerations: wp.array(vec3, (N,)), m/s^2, a_n
        boundary_pressures: wp.array(float32, (Nb,)), Pa, wall particle pressures (Adami et al. 2012)
        wall_weight, wall_pressure_sum: wp.array(float32, (Nb,)), 1/m^dim and Pa/m^dim, the two sums the fluid
            scatters onto the walls before ``boundary_pressures`` = sum / weight (``wall_sums="scatter"`` only, else
            empty: the gather keeps its sums in registers, the fixed-point scatter its own int64 sums)
        wall_velocity_sum: wp.array(vec3, (Nb,)), m/s/m^dim, sum_f v_f W_kf (adami2012 wall velocity only)
        boundary_velocities: wp.array(vec3, (Nb,)), m/s, no-slip wall velocities -v_sum / weight (Adami et al. 2012,
            Eqs. 22-23; adami2012 wall velocity with physical viscosity only, else zero)
        walls: the ``Walls`` struct of the model's wall particles with this scratch's pressures and velocities
        max_speed, max_acceleration: wp.array(float32, (1,)), m/s and m/s^2, largest |v_n| and |a_n| (atomic max; not
            differentiated)
        dt_fixed: wp.array(float32, (1,)), s, where a Python-float ``dt`` is written (``fill_``) before use
        fields: the ``TermFields`` the terms' pre-passes write (arrays of N, or empty without a term that has one)
    """

    def __init__(self, model: Model, particle_count: int, requires_grad: bool = False):
        device = model.device
        nb = model.boundary_count
        self.requires_grad = bool(requires_grad)

        def zeros(shape, dtype):
            return wp.zeros(shape, dtype=dtype, device=device, requires_grad=requires_grad)

        self.search = NeighbourSearch(model, particle_count)
        self.accelerations = zeros(particle_count, wp.vec3)
        self.boundary_pressures = zeros(nb, wp.float32)
        cfg = model.config
        sums = 0 if cfg.wall_gather or cfg.wall_fixed_point else nb  # only the float scatter adds into these
        self.wall_weight = zeros(sums, wp.float32)
        self.wall_pressure_sum = zeros(sums, wp.float32)
        self.wall_velocity_sum = zeros(sums, wp.vec3)
        self.boundary_velocities = zeros(nb, wp.vec3)
        self.walls = make_walls(model, self.boundary_pressures, self.boundary_velocities)
        self.max_speed = wp.zeros(1, dtype=wp.float32, device=device)
        self.max_acceleration = wp.zeros(1, dtype=wp.float32, device=device)
        self.dt_fixed = wp.zeros(1, dtype=wp.float32, device=device)
        self.fields = term_fields(model.config, particle_count, device, requires_grad)

    grid = property(lambda self: self.search.grid)
    neighbours = property(lambda self: self.search.neighbour_list)

    def cfl_inputs(self, model: Model) -> CflInputs:
        """The time-step criteria's inputs for this scratch's maxima and ``model``'s numerics, made again only when
        the numerics are replaced (so that CPU launch records, keyed on their arguments, are reused)."""
        cached = getattr(self, "_cfl_inputs", None)
        if cached is None or cached[0] is not model.numerics:
            cached = self._cfl_inputs = (model.numerics, cfl_inputs(self.max_speed, self.max_acceleration, model))
        return cached[1]


class WCSPHSolver(Solver):
    """Weakly compressible SPH on a ``Model``.

    ``step`` reads and writes only ``wp.array``s, allocates nothing, never synchronises with the host and launches on
    the model's device on its current stream, so it can be called from a user's Warp loop, captured into a graph
    (``wp.ScopedCapture``; the neighbour grids are reserved up front) and differentiated with ``wp.Tape`` (with one
    ``StepScratch`` per step: see ``new_scratch``). docs/API.md has the full contract.

    Attributes:
        scratch: the default ``StepScratch`` (its arrays are also ``grid``, ``accelerations``, ``boundary_pressures``,
            ``boundary_velocities``, ``max_speed``, ``max_acceleration``, ``neighbours``)
        external_accelerations, clamp_count: see ``Solver``
    """

    name = "wcsph"

    def __init__(self, model: Model, particle_count: int):
        super().__init__(model, particle_count)
        device = model.device
        cfg = model.config
        self.scratch = StepScratch(model, self.particle_count)
        continuity = cfg.density == "continuity"
        self._density_kernel = make_density_kernel(cfg)
        self._pressure_kernel = make_pressure_kernel(cfg) if continuity else None
        self._pressure_gather_kernel = (make_sorted_positions_pressure_kernel(cfg)
                                        if continuity and cfg.neighbour_list else None)
        self._continuity_kernel = make_continuity_kernel(cfg) if continuity else None
        self._walls = (WallExtrapolation(cfg, model.boundary_count, device, motion=model.moving,
                                        threads=self.cpu_threads, reference=model.wall_sum_reference)
                       if model.boundary_count else None)
        #: s, wp.array(float64, (1,)): the time the moving solids are placed at in steps without a clock (advanced by
        #: each such step's dt); None where nothing moves
        self.motion_time = wp.zeros(1, dtype=wp.float64, device=device) if model.moving is not None else None
        self._acceleration_kernel = make_acceleration_kernel(cfg)
        self._prepass_kernels = prepass_kernels(cfg)  # the terms' pre-passes (warpsph.terms.base)
        self._integrate_kernel = make_integrate_kernel(cfg)
        self._time_step_kernel = make_time_step_kernel(cfg.physical_viscosity)
        #: the clock arrays the kick and the continuity pass are given when they do not keep the time (never read)
        self._unclocked = Clock(device)
        #: whether a clocked step with continuity density computes its time step in the kick (one launch fewer): on
        #: CUDA, where the extra arithmetic is free (H100: 7-8 % off a Python-launched substep below 1e5 particles,
        #: 0.5-1 % off a graph-replayed one at 9k); on the CPU every thread's copy of the criteria costs more than the
        #: one-thread launch it saves (docs/performance.md#launches-in-small-scenes)
        self.clock_in_kick = wp.get_device(device).is_cuda

    # ---- the solver interface ------------------------------------------------------------------------------------
    @classmethod
    def initial_densities(cls, hydrostatic_pressure, rest_density, state_equation, stiffness) -> np.ndarray:
        """The state equation's rho(p): a lattice block starts at hydrostatic pressure, its masses scaled so that the
        lattice sits at the density of its depth."""
        return density_at_pressure(state_equation, hydrostatic_pressure, rest_density, stiffness)

    @classmethod
    def cfl_length(cls, model) -> float:
        """The smoothing length l = h/2 (dt <= cfl l / (c0 + |v|max))."""
        return model.smoothing_length

    def carried_arrays(self) -> dict:
        """The clamp counter and a Verlet neighbour list's state (``neighbours.<name>``); name -> wp.array."""
        carried = super().carried_arrays()
        if self.scratch.neighbours is not None:
            carried.update({f"neighbours.{k}": a for k, a in self.scratch.neighbours.carried_arrays().items()})
        return carried

    # the default scratch's arrays
    search = property(lambda self: self.scratch.search)
    grid = property(lambda self: self.scratch.grid)
    neighbours = property(lambda self: self.scratch.neighbours)
    accelerations = property(lambda self: self.scratch.accelerations)
    boundary_pressures = property(lambda self: self.scratch.boundary_pressures)
    boundary_velocities = property(lambda self: self.scratch.boundary_velocities)
    max_speed = property(lambda self: self.scratch.max_speed)
    max_acceleration = property(lambda self: self.scratch.max_acceleration)

    def new_scratch(self, requires_grad: bool = False) -> StepScratch:
        """A fresh ``StepScratch`` for this solver's model and capacity (allocates; call it before stepping)."""
        return StepScratch(self.model, self.capacity, requires_grad=requires_grad)

    # ---- phases ---------------------------------------------------------------------------------------------------
    def compute_density(self, state: State, scratch: StepScratch | None = None) -> None:
        """Phases 1-2 on ``state``: builds the neighbours of ``scratch`` on state.positions and fills state.pressures
        (Pa) and, with summation density, state.densities (kg/m^3; continuity density is integrated)."""
        m = self.model
        s = scratch or self.scratch
        if self._pressure_kernel is not None:
            pressure_inputs = [state.densities, m.rest_density, m.coefficients.stiffness, state.pressures]
            # with the list, the state equation rides in the list's gather launch (off tapes: that launch is kept
            # off them, and the pressures are differentiable)
            if (s.search.neighbour_list is not None and recording_tape() is None
                    and state.positions.shape[0] == state.particle_count):
                s.search.build(state.positions, gather=(self._pressure_gather_kernel, pressure_inputs))
                return
            s.search.build(state.positions)
            self._launches.launch(self._pressure_kernel, state.particle_count, pressure_inputs)
            return
        s.search.build(state.positions)
        self._launches.launch(self._density_kernel, state.particle_count,
                              [s.search.loop_args, state.positions, state.masses, s.walls, m.rest_density,
                               m.coefficients.stiffness, state.densities, state.pressures], split=DENSITY_SPLIT)
        if self.exchange is not None:  # the ghosts' summation density and pressure, from their owners
            self.exchange.ghosts(state.densities, state.pressures)

    def compute_accelerations(self, state: State, scratch: StepScratch | None = None) -> None:
        """Phase 3 on ``state`` (after ``compute_density`` with the same scratch): fills ``scratch.accelerations``
        (m/s^2)."""
        m = self.model
        c = m.coefficients
        s = scratch or self.scratch
        if self._walls is not None:
            self._walls.launch(s.search.loop_args, s.neighbours, state.positions, state.densities, state.pressures,
                               state.velocities, c.gravity, (s.wall_weight, s.wall_pressure_sum, s.wall_velocity_sum),
                               s.boundary_pressures, s.boundary_velocities)
        for kernel in self._prepass_kernels:  # the fields the terms' hooks read (surface normals, curvature)
            self._launches.launch(kernel, state.particle_count,
                                  [s.search.loop_args, state.positions, state.masses, state.densities, s.walls,
                                   m.gradient_scale, m.rest_density, s.fields], split=PREPASS_SPLIT)
        s.max_speed.zero_()
        s.max_acceleration.zero_()
        self._launches.launch(self._acceleration_kernel, state.particle_count,
                              [s.search.loop_args, state.positions, state.velocities, state.masses, state.densities,
                               state.pressures, s.walls, m.gradient_scale, m.rest_density, m.speed_of_sound,
                               c.device_struct, self.external_accelerations, s.accelerations, s.max_speed,
                               s.max_acceleration, s.fields], split=ACCELERATION_SPLIT)

    def step(self, state_in: State, state_out: State, dt, clock: Clock | None = None,
             scratch: StepScratch | None = None) -> None:
        """Advances ``state_in`` by one substep into ``state_out``.

        Args:
            state_in: state at t_n; its densities (summation density) and pressures are filled at x_n
            state_out: receives x_{n+1}, v_{n+1}, rho_{n+1} (continuity density; masses and ids copied); may not be
                ``state_in``
            dt: time step in s: a wp.array(float32, (1,)) read on the device at launch (a captured graph reads its
                current value), or a Python float, written into ``scratch.dt_fixed`` with ``fill_`` (asynchronous; a
                captured graph keeps the value it was captured with)
            clock: if given, the time step is computed on the device by the CFL criteria, clipped to
                ``clock.end_time`` and written to ``clock.dt`` (``dt`` is then ignored), ``clock.time`` advances and
                ``clock.running`` is set to 1 while time < end_time, else 0
            scratch: the working arrays to use (default ``self.scratch``); one per step for ``wp.Tape``
        """
        m = self.model
        check_states(state_in, state_out, self.particle_count, m.device)
        if clock is None:
            check_dt(dt, m.device)
        s = scratch or self.scratch
        if not isinstance(s, StepScratch) or s.accelerations.shape[0] != self.capacity \
                or s.boundary_pressures.shape[0] != m.boundary_count or s.accelerations.device != m.device:
            raise ValueError(f"scratch must be a StepScratch of this solver ({self.capacity} particles, "
                             f"{m.boundary_count} wall particles on {m.device}): solver.new_scratch()")
        self._check_tape_scratch(s)
        # 0: moving solids at t_n (warpsph.boundary.moving)
        if m.moving is not None:
            m.moving.update(clock.time if clock is not None else self.motion_time)
        # 1-2: neighbours, density, pressure
        self.compute_density(state_in, s)
        # 3: wall extrapolation and accelerations
        self.compute_accelerations(state_in, s)
        # 4: time step: with continuity density (``clock_in_kick``) computed in the kick and the time advanced by
        # the continuity pass; a kernel of its own otherwise, under a tape (whose backward replay would count the
        # substep again) and with no particle to launch a thread for
        fused_clock = (self.clock_in_kick and clock is not None and self._continuity_kernel is not None
                       and recording_tape() is None and state_in.particle_count > 0)
        if clock is not None:
            if m.moving is not None:  # a moving wall's speed bounds the step as the fluid's does
                m.moving.add_speeds(s.max_speed)
            if self.exchange is not None:  # one time step for every process: the maxima over all owned particles
                self.exchange.maxima(s.max_speed, s.max_acceleration, state_in.velocities, s.accelerations)
            if not fused_clock:
                self._launches.launch(self._time_step_kernel, 1,
                                      [s.cfl_inputs(m), clock.end_time, clock.time, clock.dt, clock.cfl_dt,
                                       clock.substeps, clock.running])
            dt_array = clock.dt
        elif isinstance(dt, wp.array):
            dt_array = dt
        else:
            s.dt_fixed.fill_(float(dt))
            dt_array = s.dt_fixed
        step_clock = clock if fused_clock else self._unclocked
        # 5: kick (and drift with summation density), then continuity and drift
        lower, upper = domain_box(m)
        self._launches.launch(self._integrate_kernel, state_in.particle_count,
                              [state_in.positions, state_in.velocities, state_in.masses, state_in.ids, s.accelerations,
                               dt_array, lower, upper, state_out.positions, state_out.velocities, state_out.masses,
                               state_out.ids, self.clamp_count, state_in.position_carry, state_out.position_carry,
                               int(fused_clock), s.cfl_inputs(m), step_clock.end_time, step_clock.time,
                               step_clock.cfl_dt, step_clock.substeps])
        if self.exchange is not None and self._continuity_kernel is not None:  # the ghosts' v_{n+1}, which the
            self.exchange.ghosts(state_out.velocities)  # continuity pass reads
        self.continuity_pass(state_in, state_out, dt_array, s, clock if fused_clock else None)
        if m.moving is not None and clock is None:
            self._launches.launch(advance_time, 1, [self.motion_time, dt_array], taped=False)

    def continuity_pass(self, state_in: State, state_out: State, dt_array: wp.array, scratch: StepScratch,
                        clock: Clock | None = None) -> None:
        """With continuity density (the default), the last phase of ``step``: the drift x_{n+1} = x_n + dt v_{n+1}
        into state_out.positions and rho_{n+1} = rho_n + dt D rho/Dt (with density diffusion) into
        state_out.densities, over the neighbours of ``scratch`` (built on state_in.positions). Nothing with
        summation density (the integrate kernel drifts then). ``dt_array``: wp.array(float32, (1,)), s. ``clock``:
        the clock whose step the kick computed (its time is advanced here), or None."""
        if self._continuity_kernel is None:
            return
        m = self.model
        s = scratch
        advance = clock is not None
        clock = clock or self._unclocked
        lower, upper = domain_box(m)
        self._launches.launch(self._continuity_kernel, state_in.particle_count,
                              [s.search.loop_args, state_in.positions, state_out.velocities, state_in.masses,
                               state_in.densities, s.walls, m.gradient_scale, dt_array, lower, upper,
                               state_out.positions, state_out.densities, self.clamp_count, m.coefficients.device_struct,
                               m.rest_density, m.speed_of_sound,
                               m.numerics.density_diffusion * m.smoothing_length * m.speed_of_sound,
                               state_in.position_carry, state_out.position_carry, state_in.density_carry,
                               state_out.density_carry, int(advance), clock.cfl_dt, clock.end_time, clock.time,
                               clock.running], split=CONTINUITY_SPLIT)

    @staticmethod
    def _check_tape_scratch(s: StepScratch) -> None:
        """Under ``wp.Tape`` each step needs a scratch of its own with gradients (the default one is overwritten)."""
        tape = recording_tape()
        if tape is None:
            return
        if not s.requires_grad:
            raise ValueError("step under wp.Tape: pass scratch=solver.new_scratch(requires_grad=True), a new one "
                             "for every taped step (the default scratch is overwritten by each step)")
        # (tape, its launch list, launches recorded before the step that last used s); tape.reset() starts a new
        # list, so a scratch used before a reset is free again
        mark = getattr(s, "_tape_mark", None)
        if mark is not None and mark[0]() is tape and mark[1] is tape.launches and len(tape.launches) > mark[2]:
            raise ValueError("step under wp.Tape: this scratch was already used by a step on this tape; each taped "
                             "step needs its own (solver.new_scratch(requires_grad=True))")
        s._tape_mark = (weakref.ref(tape), tape.launches, len(tape.launches))
