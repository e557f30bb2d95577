"""Divergence-free SPH (DFSPH): an implicit, incompressible pressure solver.

J. Bender, D. Koschier, "Divergence-Free Smoothed Particle Hydrodynamics", Proc. ACM SIGGRAPH/Eurographics SCA
(2015), and "Divergence-Free SPH for Incompressible and Viscous Fluids", IEEE TVCG 23(3) (2017), Algorithms 1-3
(equation and section numbers below are those of the TVCG paper as recalled, not re-checked against its text).
The step is arranged as in SPlisHSPlasH's TimeStepDFSPH (the authors' code; structure only): the divergence-free
solve of Alg. 1's end is done at the start of the next step, on the same neighbourhoods, density and factor, so one
grid build per step serves both solvers.

Notation: x_ij = x_i - x_j, grad W_ij = grad_i W(x_ij) (times the lattice gradient correction, Model.gradient_scale),
walls are Akinci et al. 2012 particles of mass Psi_b = rho0 V_b at rest. Per step, on x_n:
  0. moving solids (only where a solid has a ``warpsph.motion``): their wall particles' positions, normals,
     velocities v_b and accelerations at t_n from the device clock, and the walls' grid (``warpsph.boundary.moving``);
     the rates below then take the walls' velocity, v_i . grad W_ib -> (v_i - v_b) . grad W_ib
  1. neighbour grid (``wp.HashGrid``)
  2. summation density rho_i = sum_j m_j W_ij + sum_b Psi_b W_ib (Bender & Koschier 2017 Eq. 1; Akinci 2012 Eq. 6)
  3. DFSPH factor (2017 Eq. 8, derived as their Eq. 7 with the walls fixed and a wall pressure term w k_i):
        alpha_i = rho_i / ( (G_f + w G_b) . (G_f + G_b) + sum_j |m_j grad W_ij|^2 ),
        G_f = sum_j m_j grad W_ij, G_b = sum_b Psi_b grad W_ib; w = 1 is Eq. 8 with Akinci's wall force
        (``wall_pressure="akinci2012"``), w = 2 pressure mirroring (default ``"mirrored"``, see ``WALL_PRESSURE_FACTORS``)
  4. divergence-free solver (Alg. 2) on v_n, warm-started: D rho_i/Dt = sum_j m_j v_ij . grad W_ij
     + sum_b Psi_b v_i . grad W_ib (Eq. 5), kappa^v_i = (1/dt) max(D rho_i/Dt, 0) alpha_i (Eq. 9), and
     v_i -= dt [sum_j m_j (kappa^v_i/rho_i + kappa^v_j/rho_j) grad W_ij + w sum_b Psi_b kappa^v_i/rho_i grad W_ib]
     (Eq. 10 with the wall term), until mean_i max(D rho_i/Dt, 0) <= divergence_tolerance rho0 / dt
  5. non-pressure accelerations: gravity, external accelerations, the terms (``warpsph.terms``: Morris et al. 1997
     or Müller et al. 2003 physical viscosity, and Monaghan 1992 artificial viscosity with c0 the reference speed;
     the physical viscosity sees the walls' mirrored no-slip velocity of Adami et al. 2012, Eqs. 22-23, from a
     Shepard scatter of the fluid velocity onto the wall particles (``wall_velocity="adami2012"``, the default, as
     in WCSPH; ``"rest"``: walls at rest), the artificial viscosity walls at rest; the graphics-style surface
     tension and the adhesion, after the terms' pre-passes, ``Term.prepasses``)
  6. time step (``warpsph.sph.time_step.make_displacement_time_step_kernel``): dt <= cfl dx / |v|max (Sec. 6, cfl = 0.4), a force
     criterion dt <= force_factor sqrt(dx / |a|max), the viscous criterion, max_dt; no speed of sound
  7. predicted velocity v* = v + dt a_nonpressure (Alg. 1)
  8. constant-density solver (Alg. 3) on v*, warm-started: rho*_i = rho_i + dt D rho_i/Dt (Eq. 11),
     kappa_i = (1/dt^2) max(rho*_i - rho0, 0) alpha_i (Eq. 12), v* corrected as in 4 (Eq. 13), until
     mean_i max(rho*_i - rho0, 0) <= density_tolerance rho0 (and at least min_iterations; with
     ``rest_density_tolerance``, that tolerance and ``rest_max_iterations`` while the fluid is at rest: its velocities
     spanning at most twice the rest speed along every axis, bounded after phase 5)
     (dt here is the solve's horizon from 6: the step before the viscous criterion and before the clipping to the
     frame's end. A step clipped short to hit a frame's end, or limited by the viscous criterion far below the
     incompressible step, removes only its share dt_step / dt of the compression instead of all of it with a
     velocity ~ 1/dt_step; the warm start's rescaling dt_step / dt_prev is capped at 1)
  9. drift x_{n+1} = x_n + dt v*, v_{n+1} = v*, wrapped into the box on periodic axes, with the counted safety clamp
     into the tank (as WCSPH)

Periodic axes: every neighbour loop sees the images across the periodic faces (the loop engine's list and grid-query
forms alike) and the drift wraps positions into the box.

Both solvers are Jacobi iterations of two kernels, with the dt factors folded into a velocity-level stiffness
k_i = dt kappa_i / rho_i (m^(dim+2) kg^-1 s^-1), so one correction kernel serves both:
v_i -= sum_j m_j (k_i + k_j) grad W_ij + w k_i sum_b Psi_b grad W_ib. The loop runs under ``wp.capture_while`` on a device int flag that a kernel sets from the
residual and the iteration count (on CPU, and on CUDA outside graph capture, Warp reads the flag on the host each
iteration; inside a CUDA graph capture it becomes a conditional node). The residual sum_i e_i is accumulated in
fixed point (int64 steps of eta / 2^20, eta the solver's threshold on the mean) so that its
atomic adds give the same sum in any order: the iteration counts, and with them the run, repeat bitwise on CUDA
(``RESIDUAL_STEPS_PER_THRESHOLD``, ``residual_cap``); the adds go to RESIDUAL_PARTS partial sums, so that they do not
queue on one address.

Warm start (2017 Sec. 4.3; SPlisHSPlasH keeps half): each solver starts from 0.5 x the total stiffness it applied
in the previous step (the density solver's rescaled by min(dt / dt_prev, 1): its pressure, not its impulse, carries over),
on the particles that are compressed (rho*_i > rho0, resp. D rho_i/Dt > 0) at the start of the solve.

Surface particles: as SPlisHSPlasH, the divergence solve leaves out particles with fewer neighbours than 20/26 (3D)
or 7/8 (2D) of a full lattice neighbourhood (the summation density is deficient there).

WCSPH parts that do not apply: no state equation, stiffness or continuity density; c0 is only a reference speed
(divergence guard, artificial viscosity). The fluid starts as a lattice at rest with masses m = rho0 V0 (V0 = dx^dim = 1 / the lattice-normalised
kernel's lattice sum), so the resting lattice sums to rho0; no hydrostatic pre-compression is needed. ``State.pressures`` receive the pressure
p_i = kappa_i rho_i = rho_i^2 K_i / dt of the step's density solve (K_i the total k_i applied).
"""


from __future__ import annotations

import math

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
from ...sph.time_step import make_displacement_time_step_kernel
from ...state import State
from ...terms.base import PREPASS_SPLIT
from ...terms.context import prepass_kernels, term_fields
from ..base import Solver
from ..step_checks import check_dt, check_states
from .kernels import (
    CONDITION_THREADS,
    CORRECTION_SPLIT,
    FACTOR_SPLIT,
    NO_VELOCITY_BOUND,
    NONPRESSURE_SPLIT,
    RESIDUAL_PARTS,
    SOURCE_SPLIT,
    bound_velocities,
    chebyshev_stiffness,
    chebyshev_weights,
    make_correction_kernel,
    make_density_factor_kernel,
    make_drift_kernel,
    make_nonpressure_kernel,
    make_source_kernel,
    predict_velocity,
    residual_cap,
    rest_limits,
    solver_condition,
    step_activity_clock,
    step_activity_fixed,
    warm_start_stiffness,
)

#: neighbours (fluid and wall, self excluded) below which a particle sits out the divergence solve, as a fraction of
#: the full lattice neighbourhood: SPlisHSPlasH's 20 (3D) and 7 (2D) at h = 2 dx, whose lattices have 26 and 8
DEFICIENT_NEIGHBOURHOOD = {3: 20.0 / 26.0, 2: 7.0 / 8.0}

#: fraction of the previous step's total stiffness the warm start applies (SPlisHSPlasH)
WARM_START_FRACTION = 0.5

#: plain Jacobi corrections before the Chebyshev acceleration of the density solve starts (Wang 2015's delay S),
#: and the under-relaxation gamma of its Jacobi update (docs/physics.md#chebyshev-acceleration)
CHEBYSHEV_DELAY = 1
CHEBYSHEV_RELAXATION = 0.5

#: wall pressure term, in units of k_i sum_b Psi_b grad W_ib: Akinci et al. 2012 Eq. 10 (as Bender & Koschier and
#: SPlisHSPlasH) has the fluid particle's own pressure once; pressure mirroring (p_b = p_i, rho_b = rho_i in the
#: symmetric form p_i/rho_i^2 + p_b/rho_b^2; Koschier et al. 2019, SPH tutorial, Sec. 5.1) has it twice
WALL_PRESSURE_FACTORS = {"akinci2012": 1.0, "mirrored": 2.0}


def lattice_neighbour_count(support_ratio: float, dim: int) -> int:
    """Lattice points 0 < |k| dx < h of a full neighbourhood, for h/dx = support_ratio."""
    n = int(math.ceil(support_ratio))
    axis = np.arange(-n, n + 1)
    grids = np.meshgrid(*([axis] * dim), indexing="ij")
    r2 = sum(g.astype(np.float64) ** 2 for g in grids)
    return int(np.count_nonzero((r2 > 0) & (r2 < support_ratio * support_ratio * (1.0 - 1e-9))))


class DFSPHSolver(Solver):
    """Divergence-free SPH on a ``Model`` (see the module docstring). ``step`` reads and writes device arrays only
    and allocates nothing.

    Scratch (owned here, allocated once; N fluid particles):
        search: the step's ``NeighbourSearch`` (``grid``, ``neighbours``: the list every pass of the step, the Jacobi
            iterations included, loops over, or None)
        factors: wp.array(float32, (N,)): alpha_i of Eq. 8 at the last step's x_n, m^(dim+2)/kg
        neighbour_counts: wp.array(int32, (N,)): fluid and wall neighbours within h
        stiffness: wp.array(float32, (N,)): k_i of the current iteration, m^(dim+2) / (kg s)
        density_totals, divergence_totals: wp.array(float32, (N,)): K_i, the sums of k_i the solvers applied in the
            last step (pressure output and warm start)
        accelerations: wp.array(vec3, (N,)), m/s^2: the last step's non-pressure accelerations
        boundary_velocities: wp.array(vec3, (Nb,)), m/s: the walls' no-slip velocities of the last step (Adami et al.
            2012; zeros unless the viscosity reads them)
        gradients: wp.array2d(vec3, (K, N)), 1/m^(dim+1): grad W_ij per list entry (``Numerics.gradient_cache``), or
            (0, 0)
        chebyshev_previous: wp.array(float32, (N,) or (0,)), m^(dim+2) / (kg s): the Chebyshev-accelerated k_i of the
            density solve's last correction (``Numerics.chebyshev_spectral_radius`` > 0; empty when off)
        chebyshev_weights: wp.array(float32, (density_iteration_cap + 1,) or (0,)), dimensionless: omega of each
            correction of a density solve (``kernels.chebyshev_weights``; empty when off)
        max_speed, max_acceleration: wp.array(float32, (1,)), m/s and m/s^2, for the time step
        fields: the ``TermFields`` the terms' pre-passes write before phase 5 (arrays of N, or empty)
    Iteration statistics (device int32 / float32 arrays of one element; host views below):
        density_iterations, divergence_iterations: corrections in the last step's solves (no-op steps, once the
            clock has reached its end time, are not counted)
        density_iterations_total, divergence_iterations_total: since the start; *_most: the largest single solve
        density_error: mean_i max(rho*_i - rho0, 0) after the last density solve, kg/m^3
        divergence_error: mean_i max(D rho_i/Dt, 0) after the last divergence solve, kg/m^3/s
    """

    name = "dfsph"
    speed_of_sound_role = "the divergence guard's reference speed (DFSPH has no speed of sound)"
    stores_elastic_energy = False  # its pressure is a Lagrange multiplier of incompressibility
    caches_gradients = True

    @property
    def numerics(self):
        """The model's current numerics (read at every step: a retry swaps in halved time-step factors)."""
        return self.model.numerics

    def __init__(self, model: Model, particle_count: int):
        super().__init__(model, particle_count)
        device = model.device
        cfg = model.config
        n = model.numerics
        if cfg.solver != "dfsph":
            raise ValueError(f"DFSPHSolver needs a model built with solver='dfsph'; got {cfg.solver!r}")
        N = self.particle_count
        self.wall_factor = WALL_PRESSURE_FACTORS[n.wall_pressure]

        def zeros(shape, dtype):
            return wp.zeros(shape, dtype=dtype, device=device)

        self.search = NeighbourSearch(model, N)
        self.factors = zeros(N, wp.float32)
        self.neighbour_counts = zeros(N, wp.int32)
        self.stiffness = zeros(N, wp.float32)
        self.density_totals = zeros(N, wp.float32)
        self.divergence_totals = zeros(N, wp.float32)
        self.accelerations = zeros(N, wp.vec3)
        self.max_speed = zeros(1, wp.float32)
        self.max_acceleration = zeros(1, wp.float32)
        self._dt_fixed = zeros(1, wp.float32)
        self._solve_dt = zeros(1, wp.float32)  # s, the density solve's horizon (phase 6), >= the step
        self._dt_previous = wp.array([n.max_dt], dtype=wp.float32, device=device)
        self._active = zeros(1, wp.int32)
        self._residual_parts = zeros(RESIDUAL_PARTS, wp.int64)  # fixed point: steps of eta / 2^20, partial sums
        self._residual_cap = residual_cap(N)
        self._keep_going = zeros(1, wp.int32)
        # each solve's stop threshold (kg/m^3) and iteration cap, read on the device: the density solve's change at
        # rest (Numerics.rest_density_tolerance)
        self._limits = {name: (zeros(1, wp.float32), zeros(1, wp.int32)) for name in ("density", "divergence")}
        self._limit_values = {}
        # filled here, outside any graph capture, so that every captured substep finds them set
        self._fixed_limits("divergence", n.divergence_tolerance * model.rest_density, n.divergence_max_iterations)
        self._fixed_limits("density", n.density_tolerance * model.rest_density, n.max_iterations)
        # m/s, (6,): the box of the fluid's velocities (kernels.bound_velocities), for the rest tolerance's decision
        self._velocity_bounds = wp.full(6, NO_VELOCITY_BOUND, dtype=wp.float32, device=device)
        self._iterations = zeros(1, wp.int32)  # corrections of the solve in progress
        for name in ("density", "divergence"):
            setattr(self, f"{name}_iterations", zeros(1, wp.int32))
            setattr(self, f"{name}_iterations_total", zeros(1, wp.int32))
            setattr(self, f"{name}_iterations_most", zeros(1, wp.int32))
            setattr(self, f"{name}_error", zeros(1, wp.float32))
        self.min_neighbours = int(math.ceil(DEFICIENT_NEIGHBOURHOOD[cfg.dim]
                                            * lattice_neighbour_count(model.support_radius / model.spacing, cfg.dim)
                                            - 1e-9))
        self._density_factor_kernel = make_density_factor_kernel(cfg)
        self._divergence_source_kernel = make_source_kernel(cfg, True)
        self._density_source_kernel = make_source_kernel(cfg, False)
        self._correction_kernel = make_correction_kernel(cfg)
        self._nonpressure_kernel = make_nonpressure_kernel(cfg)
        self._prepass_kernels = prepass_kernels(cfg)  # the terms' pre-passes (warpsph.terms.base)
        self.fields = term_fields(cfg, N, device)
        # 5a: the walls' mirrored no-slip velocity (Adami et al. 2012), the Shepard average of the fluid's velocities
        # around each wall particle (warpsph.boundary.extrapolation) without its pressure sums
        nb = model.boundary_count if cfg.mirrored_wall_velocity else 0
        self._walls = (WallExtrapolation(cfg, nb, device, pressures=False, motion=model.moving,
                                         threads=self.cpu_threads, reference=model.wall_sum_reference)
                       if nb else None)
        #: s, wp.array(float64, (1,)): the time the moving solids are placed at in steps without a clock (advanced by
        #: each such step's dt); None where nothing moves
        self.motion_time = wp.zeros(1, dtype=wp.float64, device=device) if model.moving is not None else None
        sums = 0 if cfg.wall_gather or cfg.wall_fixed_point else nb  # only the float scatter adds into these
        self._wall_weight, self._wall_pressure_sum = (zeros(sums, wp.float32) for _ in range(2))
        self._wall_pressures = zeros(nb, wp.float32)
        self._wall_velocity_sum = zeros(sums, wp.vec3)
        self.boundary_velocities = zeros(nb, wp.vec3)  # read only where the viscosity sees them
        self.walls = make_walls(model, zeros(0, wp.float32), self.boundary_velocities)
        self._drift_kernel = make_drift_kernel(cfg)
        self._time_step_kernel = make_displacement_time_step_kernel(cfg.physical_viscosity)
        # grad W_ij per list entry (Numerics.gradient_cache), written by the density-factor pass, read by the solves
        self.gradients = wp.zeros(self.neighbours.entries.shape if cfg.gradient_cache else (0, 0), dtype=wp.vec3,
                                  device=device)
        # the density solve's Chebyshev acceleration (Numerics.chebyshev_spectral_radius): the accelerated increment
        # of the last correction per particle, and the weights omega per correction of a solve
        self.chebyshev_previous = zeros(N if cfg.chebyshev else 0, wp.float32)
        self.chebyshev_weights = wp.array(
            chebyshev_weights(n.chebyshev_spectral_radius, CHEBYSHEV_DELAY, self.density_iteration_cap(n) + 1)
            if cfg.chebyshev
            else [], dtype=wp.float32, device=device)

    grid = property(lambda self: self.search.grid)
    neighbours = property(lambda self: self.search.neighbour_list)

    # ---- the solver interface ------------------------------------------------------------------------------------
    @classmethod
    def initial_densities(cls, hydrostatic_pressure, rest_density, state_equation, stiffness) -> np.ndarray:
        """rho0 everywhere: the lattice at rest with m = rho0 V0 sums to rho0, and the solver finds the pressure
        itself (no state equation, no pre-compression)."""
        return np.full(np.shape(hydrostatic_pressure), float(rest_density))

    @classmethod
    def cfl_length(cls, model) -> float:
        """The particle diameter dx (dt <= cfl dx / |v|max, Bender & Koschier 2017 Sec. 6)."""
        return model.spacing

    def carried_arrays(self) -> dict:
        """The clamp counter, the warm-start stiffness totals, the last time step, the iteration counters and
        residuals, and a Verlet list's state (``neighbours.<name>``); name -> wp.array."""
        names = ["density_totals", "divergence_totals", "_dt_previous", "density_error", "divergence_error"]
        names += [f"{k}_iterations{s}" for k in ("density", "divergence") for s in ("", "_total", "_most")]
        carried = super().carried_arrays()
        carried.update({name.lstrip("_"): getattr(self, name) for name in names})
        if self.neighbours is not None:
            carried.update({f"neighbours.{k}": a for k, a in self.neighbours.carried_arrays().items()})
        return carried

    def per_particle_arrays(self) -> tuple:
        """The warm starts follow their particles when a reordering permutes the State."""
        return (self.density_totals, self.divergence_totals)

    def set_particle_count(self, particle_count: int) -> None:
        """As ``Solver.set_particle_count``; the residual's per-particle cap follows the count."""
        super().set_particle_count(particle_count)
        self._residual_cap = residual_cap(self.particle_count)

    @property
    def last_iterations(self) -> dict:
        """Corrections in the last step's solves: {"density": int, "divergence": int} (reads the device)."""
        return {"density": int(self.density_iterations.numpy()[0]),
                "divergence": int(self.divergence_iterations.numpy()[0])}

    def iteration_stats(self) -> dict:
        """Totals since the start and the largest single solve, and the last residuals (reads the device)."""
        return {"density_iterations_total": int(self.density_iterations_total.numpy()[0]),
                "divergence_iterations_total": int(self.divergence_iterations_total.numpy()[0]),
                "density_iterations_most": int(self.density_iterations_most.numpy()[0]),
                "divergence_iterations_most": int(self.divergence_iterations_most.numpy()[0]),
                "density_error_kg_m3": float(self.density_error.numpy()[0]),
                "divergence_error_kg_m3_s": float(self.divergence_error.numpy()[0])}

    # ---- phases -------------------------------------------------------------------------------------------------
    def compute_density(self, state: State) -> None:
        """Phases 1-3 on ``state``: builds the neighbours, fills state.densities (kg/m^3, summation) and
        ``self.factors``/``self.neighbour_counts`` at state.positions. state.pressures keep the pressure of the step
        that produced the state (DFSPH pressure is not a function of density)."""
        m = self.model
        self.search.build(state.positions)
        self._launches.launch(self._density_factor_kernel, state.particle_count,
                              [self.search.loop_args, state.positions, state.masses, self.walls, m.gradient_scale,
                               m.rest_density, self.wall_factor, state.densities, self.factors, self.neighbour_counts,
                               self.gradients], split=FACTOR_SPLIT)
        if self.exchange is not None:  # the ghosts' summation density, from their owners
            self.exchange.ghosts(state.densities)

    @staticmethod
    def density_iteration_cap(n) -> int:
        """The most corrections a constant-density solve of numerics ``n`` can take: max_iterations, or with
        ``rest_density_tolerance`` the larger of it and rest_max_iterations."""
        if n.rest_density_tolerance is None:
            return int(n.max_iterations)
        return max(int(n.max_iterations), int(n.rest_max_iterations))

    def _fixed_limits(self, name: str, threshold: float, cap: int) -> tuple:
        """The device arrays (threshold kg/m^3 float32 (1,), iteration cap int32 (1,)) that solve ``name`` reads,
        filled at construction and again only when the numerics change them (inside a graph capture the fill becomes
        a node of that graph)."""
        arrays = self._limits[name]
        if self._limit_values.get(name) != (threshold, cap):
            arrays[0].fill_(threshold)
            arrays[1].fill_(cap)
            self._limit_values[name] = (threshold, cap)
        return arrays

    def _bound_velocities(self, n, velocities: wp.array, particle_count: int) -> None:
        """With ``rest_density_tolerance``: widens the velocity box by ``velocities`` (m/s, (N,): v_n after the
        divergence solve; ``kernels.bound_velocities``), from which ``_density_limits`` decides whether the fluid
        is at rest."""
        if n.rest_density_tolerance is not None and particle_count > 0:
            self._launches.launch(bound_velocities, particle_count, [velocities, self._velocity_bounds])

    def _density_limits(self, n) -> tuple:
        """The constant-density solve's (threshold, cap) arrays of this step: with ``rest_density_tolerance``, the
        rest values while the fluid is at rest (``_bound_velocities``, ``kernels.rest_limits``), else density_tolerance
        and max_iterations."""
        m = self.model
        if n.rest_density_tolerance is None:
            return self._fixed_limits("density", n.density_tolerance * m.rest_density, n.max_iterations)
        arrays = self._limits["density"]
        self._limit_values.pop("density", None)
        if self.exchange is not None:  # the box of every rank's velocities: one decision, that of one process
            self.exchange.float_maxima(self._velocity_bounds)
        self._launches.launch(rest_limits, 1, [self._velocity_bounds, m.coefficients.gravity, m.support_radius,
                                               n.density_tolerance * m.rest_density,
                                               min(n.rest_density_tolerance, n.density_tolerance) * m.rest_density,
                                               n.max_iterations, self.density_iteration_cap(n), *arrays])
        return arrays

    def _solve(self, state: State, velocities: wp.array, divergence: bool, dt_array: wp.array,
               step_dt: wp.array | None = None) -> None:
        """Algorithm 2 (divergence) or 3 (density) on ``velocities`` in place, on the grid/density/factor of
        ``state``; iterations under wp.capture_while on the device flag ``self._keep_going``."""
        m = self.model
        n = self.numerics
        N = state.particle_count
        exchange = self.exchange
        # in a distributed run the residual is the owned particles' summed over every process, its mean over all
        # of them (one stop decision for all)
        count, cap = (N, self._residual_cap) if exchange is None else (exchange.global_count,
                                                                      residual_cap(exchange.global_count))
        iterations = self._iterations
        if divergence:
            kernel, totals, last = self._divergence_source_kernel, self.divergence_totals, self.divergence_iterations
            per_time, lo = 1, n.divergence_min_iterations
            tolerance, hi = self._fixed_limits("divergence", n.divergence_tolerance * m.rest_density,
                                               n.divergence_max_iterations)
            error, total, most = self.divergence_error, self.divergence_iterations_total, self.divergence_iterations_most
            dt_source = self._dt_previous  # D rho/Dt needs no dt; eta = tol rho0 / dt uses the last step's
            warm_dt = dt_source  # ratio 1
        else:
            kernel, totals, last = self._density_source_kernel, self.density_totals, self.density_iterations
            per_time, lo = 0, n.min_iterations
            tolerance, hi = self._density_limits(n)
            error, total, most = self.density_error, self.density_iterations_total, self.density_iterations_most
            dt_source = dt_array  # the solve's time horizon
            warm_dt = step_dt if step_dt is not None else dt_array  # the step's length, for the warm-start ratio
        nb = self.search.loop_args
        source_inputs = [nb, state.positions, velocities, state.masses, state.densities, self.factors,
                         self.neighbour_counts, self.min_neighbours, self.walls, m.gradient_scale, m.rest_density,
                         dt_source, self._active, self.stiffness, self._residual_parts, tolerance, cap,
                         self.gradients, m.coefficients.device_struct, m.speed_of_sound, self._owned_count(state)]
        correction_inputs = [nb, state.positions, state.masses, self.stiffness, self.walls, m.gradient_scale,
                             m.rest_density, self.wall_factor, velocities, totals, self.gradients]
        condition_inputs = [[self._residual_parts, count, tolerance, self._dt_previous, per_time, increment, lo, hi,
                             self._active, iterations, error, self._keep_going, last, total, most]
                            for increment in (0, 1)]
        # on the CPU the loop body's launches are replayed from records (warpsph.launches): it runs from Python at
        # every iteration. On CUDA the frame graphs capture the loop once; there the plain launches stay
        launches = self._launches
        source = launches.command(kernel, N, source_inputs, split=SOURCE_SPLIT)
        correct = launches.command(self._correction_kernel, N, correction_inputs, split=CORRECTION_SPLIT)
        # one block adds the residual's parts: of CONDITION_THREADS threads on CUDA, of one on the CPU (which runs a
        # block's threads one after another)
        condition_threads = CONDITION_THREADS if m.device.is_cuda else 1
        conditions = [launches.command(solver_condition, condition_threads, inputs, block=True)
                      for inputs in condition_inputs]
        mark = source  # the warm start's marking pass: its k_i are read only by the particle's own warm start
        accelerate = None
        if not divergence and m.config.chebyshev:  # the Chebyshev increment from the Jacobi one, before each correction
            accelerate = launches.command(chebyshev_stiffness, N, [self.stiffness, self.chebyshev_previous, totals,
                                                                   self.chebyshev_weights, iterations,
                                                                   CHEBYSHEV_RELAXATION])
        if exchange is not None:  # each pass's ghost values from their owners, the residual summed over all
            local_source, local_correct = source, correct

            def source():
                local_source()
                exchange.ghosts(self.stiffness)
                exchange.residual(self._residual_parts)

            def correct():
                local_correct()
                exchange.ghosts(velocities)

            if accelerate is not None:
                local_accelerate = accelerate

                def accelerate():
                    local_accelerate()
                    exchange.ghosts(self.stiffness)

        if n.warm_start:  # the warm-start pass resets the counters (the marking pass adds to the residual sum)
            mark()  # k_i > 0 marks the compressed particles the warm start acts on
            launches.launch(warm_start_stiffness, N,
                            [self.stiffness, totals, WARM_START_FRACTION, warm_dt, self._dt_previous, self._active,
                             self.neighbour_counts, self.min_neighbours, self._residual_parts, iterations])
            if exchange is not None:
                exchange.ghosts(self.stiffness)
            correct()
        else:
            iterations.zero_()
            self._residual_parts.zero_()
            totals.zero_()
        source()
        conditions[0]()  # the statistics are recorded by the condition pass that ends the solve

        def iteration():
            if accelerate is not None:
                accelerate()
            correct()
            source()
            conditions[1]()

        wp.capture_while(self._keep_going, iteration)

    def step(self, state_in: State, state_out: State, dt, clock: Clock | None = None) -> None:
        """Advances ``state_in`` by one substep into ``state_out``.

        Args:
            state_in: state at t_n (x_n, v_n); its densities are filled at x_n (summation)
            state_out: receives x_{n+1}, v_{n+1} (masses, ids and the summation density at x_n copied) and the
                step's pressures; may not be ``state_in``
            dt: time step in s: a wp.array(float32, (1,)) read on the device, or a Python float
            clock: if given, the time step is computed on the device (phase 6), clipped to ``clock.end_time`` and
                written to ``clock.dt`` (``dt`` is then ignored), and ``clock.time`` advances; once the clock has
                reached its end time the step is a no-op (state_out = state_in)
        """
        m = self.model
        n = self.numerics
        check_states(state_in, state_out, self.particle_count, m.device)
        if clock is None:
            check_dt(dt, m.device)
        if recording_tape() is not None:
            raise ValueError("DFSPHSolver.step under wp.Tape: its iterative solves reuse their arrays within and "
                             "across steps, so no gradient can be taken through them; differentiate a WCSPH model")
        N = state_in.particle_count
        if clock is not None:
            self._launches.launch(step_activity_clock, 1, [clock.end_time, clock.time, self._active])
            dt_array = clock.dt
        else:
            if isinstance(dt, wp.array):
                dt_array = dt
            else:
                self._dt_fixed.fill_(float(dt))
                dt_array = self._dt_fixed
            self._launches.launch(step_activity_fixed, 1, [dt_array, self._active])
        # 0: moving solids at t_n (warpsph.boundary.moving)
        if m.moving is not None:
            m.moving.update(clock.time if clock is not None else self.motion_time)
        # 1-3: neighbours, density, factor on x_n
        self.compute_density(state_in)
        velocities = state_out.velocities  # v_n, corrected in place into v* and then v_{n+1}
        wp.copy(velocities, state_in.velocities)
        # 4: divergence-free velocity field on x_n
        if n.divergence_solve:
            self._solve(state_in, velocities, True, dt_array)
        # 5: non-pressure accelerations (5a: the mirrored wall velocity they see)
        c = m.coefficients
        if self._walls is not None:
            self._walls.launch(self.search.loop_args, self.neighbours, state_in.positions, state_in.densities,
                               state_in.pressures, velocities, c.gravity,
                               (self._wall_weight, self._wall_pressure_sum, self._wall_velocity_sum),
                               self._wall_pressures, self.boundary_velocities)
        for kernel in self._prepass_kernels:  # 5b: the fields the terms' hooks read (surface normals, curvature)
            self._launches.launch(kernel, N, [self.search.loop_args, state_in.positions, state_in.masses,
                                              state_in.densities, self.walls, m.gradient_scale, m.rest_density,
                                              self.fields], split=PREPASS_SPLIT)
        self.max_speed.zero_()
        self.max_acceleration.zero_()
        self._launches.launch(self._nonpressure_kernel, N,
                              [self.search.loop_args, state_in.positions, velocities, state_in.masses,
                               state_in.densities, self.walls, m.gradient_scale, m.rest_density, c.device_struct,
                               m.speed_of_sound, self.external_accelerations, self.accelerations, self.max_speed,
                               self.max_acceleration, self.fields], split=NONPRESSURE_SPLIT)
        self._bound_velocities(n, velocities, N)  # whether the fluid is at rest, for the density solve's tolerance
        # 6: time step
        if clock is not None:
            if m.moving is not None:  # a moving wall's speed bounds the step as the fluid's does
                m.moving.add_speeds(self.max_speed)
            if self.exchange is not None:  # one time step for every process: the maxima over all owned particles
                self.exchange.maxima(self.max_speed, self.max_acceleration, velocities, self.accelerations)
            self._launches.launch(self._time_step_kernel, 1,
                                  [self.max_speed, self.max_acceleration, m.spacing, m.smoothing_length,
                                   c.kinematic_viscosity, n.cfl, n.force_factor, n.viscous_factor, n.max_dt,
                                   clock.end_time, clock.time, clock.dt, clock.cfl_dt, clock.substeps, clock.running,
                                   self._solve_dt])
        # 7: predicted velocity
        self._launches.launch(predict_velocity, N, [velocities, self.accelerations, dt_array])
        if self.exchange is not None:  # the ghosts' v*, which the density solve reads
            self.exchange.ghosts(velocities)
        # 8: constant density, over the incompressible step (phase 6's horizon: CFL, force criterion, max_dt; not
        # the viscous criterion, not the clipping to the frame's end). A step shortened to hit a frame's end
        # (possibly to microseconds) would otherwise remove the whole compression in that short time, with a
        # velocity correction ~ (rho - rho0)/rho0 h / dt (3.5 m/s after a 5.5 us step in the 2D dam break at a/10,
        # then divergence), and so would every step of a viscosity-limited run (the Poiseuille channel at 20 across:
        # dt = 3.1e-4 s against a horizon of 0.04 s); over the horizon the short step removes the fraction
        # dt / horizon and the following steps the rest (docs/physics.md, DFSPH)
        solve_dt = self._solve_dt if clock is not None else dt_array
        self._solve(state_in, velocities, False, solve_dt, dt_array)
        # 9: drift
        lower, upper = domain_box(m)
        self._launches.launch(self._drift_kernel, N,
                              [state_in.positions, state_in.masses, state_in.ids, state_in.densities,
                               state_in.pressures, self.density_totals, dt_array, lower, upper, velocities,
                               state_out.positions, state_out.masses, state_out.ids, state_out.pressures,
                               self._dt_previous, self.clamp_count, state_out.densities, state_in.position_carry,
                               state_out.position_carry])
        if m.moving is not None and clock is None:
            self._launches.launch(advance_time, 1, [self.motion_time, dt_array], taped=False)
