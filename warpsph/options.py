"""Numerical options of a simulation: the keyword arguments of ``Scene.build``, in groups.

``Numerics`` holds the solver's name and one instance of each group:

- ``CommonOptions``: what every solver uses (kernel, support radius, c0, artificial viscosity, time-step bounds);
- ``WCSPHOptions`` and ``DFSPHOptions``: each solver's own (state equation, Courant factors; iteration limits);
- ``WallOptions``: how the walls act (no-slip velocity, wall viscosity, impact term, how wall sums are formed);
- ``NeighbourOptions``: the neighbour search (per-step list, its capacity and Verlet skin).

Keywords stay flat for users: ``Scene.build(solver="dfsph", cfl=0.3, neighbour_list=False)``, ``--numerics cfl=0.3``
and a checkpoint's saved options all name fields directly; ``Numerics(**keywords)`` routes each to its group (a
name both solver groups have, ``cfl``, ``force_factor``, ``density``, ``boundary_density``, to the chosen solver's), and
``numerics.cfl`` reads it back the same way. A keyword of the other solver's group is kept in that group and does
not act (as before, so that scripts and checkpoints carry one set of keywords for both solvers).

Every default is resolved in one place, ``Numerics.resolve(dim, device)``: a field left at ``None`` takes the value
its group documents (by dimension, solver or device), and every value is checked, so a bad one is a ``ValueError``
naming the keyword and what is allowed. Each field below says its unit and where its default is justified.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from dataclasses import dataclass

from .checks import check_bool, check_choice, check_non_negative, check_positive, check_positive_int, user_stacklevel

SOLVERS = ("wcsph", "dfsph")
KERNELS = ("wendland_c2", "cubic", "mueller2003")
STATE_EQUATIONS = ("tait", "mueller2003")
PRESSURE_FORCES = ("monaghan1992", "mueller2003")
BOUNDARY_DENSITIES = ("mirrored", "akinci2012")
DENSITY_METHODS = ("continuity", "summation")
WALL_PRESSURES = ("mirrored", "akinci2012")
WALL_VELOCITIES = ("adami2012", "rest")
WALL_SUMS = ("gather", "scatter", "fixed_point")
SURFACE_TENSION_MODELS = ("csf", "akinci2013")

#: default support radius over particle spacing, h/dx, per dimension (docs/physics.md#smoothing-kernels)
DEFAULT_SUPPORT_RATIO = {2: 2.0, 3: 2.0}
#: the largest h/dx at which DFSPH was measured to keep a resting tank at rest; above it building warns
DFSPH_REST_SUPPORT_RATIO = 2.0
#: default delta of the delta-SPH density diffusion with continuity density (docs/physics.md#density-diffusion)
DEFAULT_DENSITY_DIFFUSION = 0.1
#: c0 over the largest expected speed when c0 is not given (docs/physics.md#speed-of-sound)
SPEED_OF_SOUND_FACTOR = 10.0
#: smallest cfl, force_factor, viscous_factor (dimensionless) and max_dt (s) accepted: below it a float32 time step
#: could underflow to 0 and a run would never advance
MIN_TIME_STEP_FACTOR = 1.0e-9
#: the walls' artificial viscosity by solver when not given (docs/physics.md#walls)
DEFAULT_WALL_ARTIFICIAL_VISCOSITY = {"wcsph": "normal", "dfsph": True}
#: largest time-step factors accepted without ``allow_unstable`` (dimensionless), by solver, one factor at a time
#: with the others at their defaults (docs/user_guide.md#errors-and-limits): WCSPH cfl 1.0, where the stability map
#: (docs/validation.md#stability-map) has every set-up free of divergence, clamping and energy growth (1.5-2 diverge
#: or gain energy); DFSPH cfl 2.0, the map's largest (stable throughout); force_factor 1.0 for both (DFSPH: the
#: map's largest, stable at the default cfl; WCSPH: 0.25-4 stable at cfl 0.5, where the criterion does not bind,
#: and at cfl 1.0 the colliding columns diverge from 0.5); viscous_factor 0.25 (the Poiseuille channel at 20
#: across, h/dx 2 and 3, both solvers: stable at 0.25, growing or diverging from 0.375)
STABILITY_LIMITS = {"wcsph": {"cfl": 1.0, "force_factor": 1.0, "viscous_factor": 0.25},
                    "dfsph": {"cfl": 2.0, "force_factor": 1.0, "viscous_factor": 0.25}}
CLAMP_POLICIES = ("diverge", "count")
#: clamps tolerated since the start under clamp_policy="diverge", as a fraction of the fluid particles (floored: a
#: run of fewer than 1000 particles diverges at its first clamp). One simulated second of the 3D dam break at 1e6
#: particles (H200) clamps 3 particles with WCSPH and 327 with DFSPH at the impact on the far wall, a local defect of
#: the wall layers in a run that is otherwise sound; a run made unstable by its time step is stopped by the speed
#: limit before it clamps (the 3D dam break at cfl 2.5: at t = 0.21 s). docs/user_guide.md#errors-and-limits
CLAMP_ALLOWANCE = 1.0e-3
#: particles tolerated above the divergence guard's speed limit at one check, as a fraction of the fluid particles
#: (floored: a run of fewer than 10,000 particles diverges at its first); one particle above SPEED_CEILING_FACTOR times
#: the limit stops a run whatever the count. The 3D dam break at 1e6 particles (WCSPH, H100) throws single particles
#: and small clusters beyond the limit (4x the reference speed) where the overturning wave plunges back onto the
#: floor flow: one at 5.2x at t = 0.75 s, compressed 11 % (the water hammer of a 2 m/s collision at c0 = 20 m/s), and
#: 7 at up to 8.5x at t = 0.86 s; within a few ms they are below 3x again, the fluid's energy falls throughout and the
#: run reaches 1 s. An unstable run's first fast particles are followed by more within a few checks, but at 1e-3 the
#: 1000-particle dam break at cfl 2.5 (one particle at 1.1x the limit at t = 0.21 s) ran on to 31 of them and
#: 7500x the limit at 0.27 s. docs/user_guide.md#errors-and-limits
SPEED_ALLOWANCE = 1.0e-4
#: the speed ceiling over the speed limit: 10x the reference speed, the speed of sound where c0 takes its default of
#: 10x it (beyond c0 the weakly compressible model has no meaning). The stability map's stable runs peak at 3.2x the
#: reference speed, the 1e6 dam break at 8.5x, the map's diverged runs reach 16x
SPEED_CEILING_FACTOR = 2.5


#: the Verlet skin (fraction of h) a list takes by default on the CPU (docs/performance.md#verlet-skin): there it pays
#: in a developed flow (2 cores, 3D dam break after 0.15 s: 0.92x the mean substep time, 0.72x the median). On CUDA
#: it does not: one H100 ran 1 simulated second of the 1e6 dam break at 552 substeps/s without it and at 557 falling
#: to 425 with skin 0.1 (the list is rebuilt every few substeps once the flow is fast, and each substep filters the
#: longer list)
DEFAULT_SKIN = 0.1


def default_neighbour_skin(is_cpu: bool, neighbour_list: bool, moving_solids: bool) -> float:
    """``neighbour_skin``'s default: DEFAULT_SKIN on the CPU with the neighbour list, else 0; 0 where solids move
    (the Verlet list keeps wall pairs from its last build)."""
    return DEFAULT_SKIN if is_cpu and neighbour_list and not moving_solids else 0.0


#: the largest thread count ``default_cpu_threads`` picks: the split passes stream the particle arrays, and past a
#: few cores memory bandwidth, not the cores, bounds them (docs/performance.md#cpu-threads)
MAX_DEFAULT_CPU_THREADS = 8
#: the largest ``cpu_threads`` accepted
MAX_CPU_THREADS = 1024


def available_cpus() -> int:
    """The CPU cores this process may run on (its affinity mask where the platform has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # no affinity query (macOS, Windows)
        return os.cpu_count() or 1


def default_cpu_threads(is_cpu: bool) -> int:
    """``cpu_threads``'s default: on the CPU the cores this process may use, at most MAX_DEFAULT_CPU_THREADS; 1 on
    CUDA (where it does not act)."""
    return max(1, min(available_cpus(), MAX_DEFAULT_CPU_THREADS)) if is_cpu else 1


def clamp_allowance(fluid_count: int) -> int:
    """The clamps tolerated under clamp_policy="diverge" for ``fluid_count`` particles (CLAMP_ALLOWANCE, floored)."""
    return int(CLAMP_ALLOWANCE * int(fluid_count))


def speed_allowance(fluid_count: int) -> int:
    """The particles tolerated above the speed limit at one guard check for ``fluid_count`` particles
    (SPEED_ALLOWANCE, floored)."""
    return int(SPEED_ALLOWANCE * int(fluid_count))


@dataclass(frozen=True)
class CommonOptions:
    """Options every solver uses."""

    #: smoothing kernel: "wendland_c2", "cubic" (M4 spline) or "mueller2003" (the seed's Poly6 density, Spiky gradient
    #: and viscosity-kernel Laplacian) (docs/physics.md#smoothing-kernels)
    kernel: str = "wendland_c2"
    #: kernel support radius over particle spacing h/dx, dimensionless, in [1, 6]; None: DEFAULT_SUPPORT_RATIO
    #: (docs/physics.md#smoothing-kernels)
    support_ratio: float | None = None
    #: scale kernel gradients so the resting lattice reproduces linear fields exactly; False: the seed's formulas
    #: verbatim (docs/physics.md#gradient-correction)
    gradient_correction: bool = True
    #: speed of sound in m/s (DFSPH: the reference speed of the guard and the artificial viscosity); None:
    #: SPEED_OF_SOUND_FACTOR x the largest expected speed (docs/physics.md#speed-of-sound)
    c0: float | None = None
    #: Monaghan 1992 artificial viscosity coefficient, dimensionless, >= 0; 0 compiles it out (docs/physics.md#walls)
    alpha: float = 0.1
    #: factor of the viscous criterion dt <= viscous_factor l^2 / nu, dimensionless (docs/physics.md#time-step)
    viscous_factor: float = 0.125
    #: upper bound of the time step in s (docs/physics.md#time-step)
    max_dt: float = 1.0e-2
    #: substeps between two reorderings of the particle arrays into the grid's cell order; 0: never
    #: (docs/performance.md#memory-order)
    reorder_every: int = 10
    #: the most particles (fluid and wall) a build may make; None: as many as the memory estimate says fit the
    #: device's free memory (warpsph.resources; docs/user_guide.md#errors-and-limits)
    max_particles: int | None = None
    #: accept cfl, force_factor and viscous_factor above STABILITY_LIMITS with a RuntimeWarning instead of a
    #: ValueError (docs/user_guide.md#errors-and-limits)
    allow_unstable: bool = False
    #: what the divergence guard makes of the safety clamp moving particles back into the tank: "diverge" (a
    #: SimulationDiverged once more than CLAMP_ALLOWANCE of the fluid particles were clamped) or "count" (counted in
    #: Simulation.clamped_count only) (docs/user_guide.md#errors-and-limits)
    clamp_policy: str = "diverge"
    #: how ``Scene.surface_tension`` acts: "csf" (the physical continuum surface force of the fluid side,
    #: Brackbill et al. 1992 / Morris 2000 / Adami et al. 2010) or "akinci2013" (Akinci et al.'s cohesion and
    #: curvature forces, the graphics-style model) (docs/physics.md#surface-tension)
    surface_tension_model: str = "csf"
    #: host threads the CPU's neighbour passes are split over, an integer in [1, MAX_CPU_THREADS]; 1: every pass on
    #: the calling thread; the results have the same bits for every count; ignored on CUDA; None: by device
    #: (``default_cpu_threads``) (docs/performance.md#cpu-threads)
    cpu_threads: int | None = None
    #: compile the neighbour passes for CUDA with nvcc's fast math (approximate division and square root, denormals
    #: flushed to zero; the CPU build ignores it); False: IEEE division and square root on CUDA too
    #: (docs/performance.md#fast-math)
    fast_math: bool = True


@dataclass(frozen=True)
class WCSPHOptions:
    """Options of weakly compressible SPH (``solver="wcsph"``)."""

    #: Courant factor of dt <= cfl l / (c0 + |v|max), l = h/2 (docs/physics.md#time-step)
    cfl: float = 0.5
    #: factor of the force criterion dt <= force_factor sqrt(l / |a|max) (docs/physics.md#time-step)
    force_factor: float = 0.25
    #: "continuity" (d rho/dt integrated, Monaghan 1992 Eq. 2.6) or "summation" (rho = sum_j m_j W_ij, the seed's)
    #: (docs/physics.md#density)
    density: str = "continuity"
    #: "tait" (gamma = 7, Becker & Teschner 2007) or "mueller2003" (p = k (rho - rho0)) (docs/physics.md#pressure)
    state_equation: str = "tait"
    #: the state equation's stiffness: B in Pa (Tait) or k in m^2/s^2; None: from c0 (dp/drho = c0^2 at rho0)
    stiffness: float | None = None
    #: clamp p >= 0 after the state equation
    clamp_negative_pressure: bool = False
    #: "monaghan1992" (p_i/rho_i^2 + p_j/rho_j^2, consistent) or "mueller2003" (the seed's (p_i + p_j)/(2 rho_i rho_j),
    #: half of grad p / rho in the bulk) (docs/physics.md#pressure)
    pressure_force: str = "monaghan1992"
    #: how walls enter the density: "mirrored" (the fluid particle's own density) or "akinci2012" (rho0 V_b)
    #: (docs/physics.md#walls)
    boundary_density: str = "mirrored"
    #: delta of the delta-SPH density diffusion, in [0, 1], continuity density only; None: DEFAULT_DENSITY_DIFFUSION
    #: with continuity density, 0 (off) with summation (docs/physics.md#density-diffusion)
    density_diffusion: float | None = None


@dataclass(frozen=True)
class DFSPHOptions:
    """Options of divergence-free SPH (``solver="dfsph"``, Bender & Koschier 2017)."""

    #: Courant factor of dt <= cfl dx / |v|max (Bender & Koschier 2017, Sec. 6) (docs/physics.md#time-step)
    cfl: float = 0.4
    #: factor of the force criterion dt <= force_factor sqrt(dx / |a|max) (docs/physics.md#dfsph)
    force_factor: float = 0.08
    #: the constant-density solve stops at mean_i max(rho*_i - rho0, 0) <= this x rho0 (docs/physics.md#dfsph)
    density_tolerance: float = 5.0e-4
    #: the divergence-free solve stops at mean_i max(D rho_i/Dt, 0) <= this x rho0 / dt (fraction)
    divergence_tolerance: float = 1.0e-3
    #: least iterations of the constant-density solve (docs/physics.md#dfsph: none forced)
    min_iterations: int = 0
    #: most iterations of the constant-density solve
    max_iterations: int = 100
    #: the constant-density solve's tolerance (fraction of rho0; at most density_tolerance) while the fluid is at
    #: rest, i.e. while the fluid's velocities span at most twice the rest speed 0.04 sqrt(|g| h)
    #: (``REST_SPEED_FACTOR``) along every axis: there the solve's own corrections are the only motion. 5e-5 keeps a 2D
    #: resting tank within 0.05 dx and 1e-3 sqrt(g H); in 3D it makes the tank noisier. None (default):
    #: density_tolerance throughout (docs/physics.md#fluid-at-rest)
    rest_density_tolerance: float | None = None
    #: most iterations of the constant-density solve while the fluid is at rest (with ``rest_density_tolerance``;
    #: at least max_iterations)
    rest_max_iterations: int = 400
    #: least iterations of the divergence-free solve
    divergence_min_iterations: int = 1
    #: most iterations of the divergence-free solve
    divergence_max_iterations: int = 100
    #: run the divergence-free solve (False: only the constant-density solve, for comparison)
    divergence_solve: bool = True
    #: start both solves from half of the previous step's stiffness (Bender & Koschier 2017, Sec. 4.3)
    warm_start: bool = True
    #: the pressure solves' wall term: "mirrored" (p_b = p_i, twice the fluid particle's pressure) or "akinci2012"
    #: (once) (docs/physics.md#dfsph)
    wall_pressure: str = "mirrored"
    #: add the walls' hydrostatic pressure increment rho0 g . (x_b - x_i) to the mirrored wall pressure where the
    #: fluid beside the wall is at rest (warpsph.terms.wall_hydrostatic; docs/physics.md#fluid-at-rest)
    wall_hydrostatic_pressure: bool = True
    #: hold particles below rest density at their density in the constant-density solve, so the free surface
    #: carries its hydrostatic pressure (warpsph.terms.free_surface; docs/physics.md#fluid-at-rest)
    free_surface_pressure: bool = True
    #: store each neighbour-list entry's kernel gradient for the Jacobi iterations; None: on the CPU with the list
    #: (docs/performance.md#dfsph)
    gradient_cache: bool | None = None
    #: the constant-density solve's Chebyshev semi-iterative acceleration (Golub & Varga 1961; Wang 2015): the
    #: estimate rho of the Jacobi iteration's spectral radius, in [0, 1); 0: off, the plain Jacobi iteration
    #: (docs/physics.md#chebyshev-acceleration)
    chebyshev_spectral_radius: float = 0.0

    #: DFSPH corrects the summation density of walls of rest density: fixed, not options
    density = property(lambda self: "summation")
    boundary_density = property(lambda self: "akinci2012")


@dataclass(frozen=True)
class WallOptions:
    """How the walls act (docs/physics.md#walls)."""

    #: the wall velocity the physical viscosity sees: "adami2012" (the mirrored no-slip velocity) or "rest"
    wall_velocity: str = "adami2012"
    #: the artificial viscosity against walls: "normal" (wall-normal velocity only: no tangential friction), True
    #: (the full term: a no-slip-like wall) or False (none); None: DEFAULT_WALL_ARTIFICIAL_VISCOSITY by solver
    wall_artificial_viscosity: bool | str | None = None
    #: the wall impact term that stops thin fast splashes at walls (warpsph.terms.wall_impact)
    wall_impact_pressure: bool | None = None
    #: wall pressures and velocities by the reproducible "gather" over the walls, the fluid's atomic "scatter", or
    #: its reproducible "fixed_point" form (integer sums); None: fixed_point on CUDA, scatter on the CPU
    #: (docs/performance.md#wall-sums)
    wall_sums: str | None = None


@dataclass(frozen=True)
class NeighbourOptions:
    """The neighbour search (docs/performance.md#neighbour-list)."""

    #: find each fluid particle's neighbours once per substep and loop over that list; None: on
    neighbour_list: bool | None = None
    #: list slots per particle (fluid and wall together); None: 1.5 x the lattice sites in a ball of radius h
    neighbour_capacity: int | None = None
    #: Verlet skin as a fraction of h, in [0, 1]; 0: the list is found anew every substep; None: by device and
    #: whether solids move (``default_neighbour_skin``)
    neighbour_skin: float | None = None


#: group name -> class, in the order ``Numerics`` holds them
GROUPS = {"common": CommonOptions, "wcsph": WCSPHOptions, "dfsph": DFSPHOptions, "walls": WallOptions,
          "neighbours": NeighbourOptions}


def _group_fields(cls) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


#: the names both solver groups carry: read and set on the chosen solver's group
SOLVER_KEYWORDS = ("cfl", "force_factor", "density", "boundary_density")


def _keyword_groups() -> dict:
    """Flat keyword -> the group(s) it lives in (both solver groups for ``SOLVER_KEYWORDS``)."""
    where = {}
    for name, cls in GROUPS.items():
        for field in _group_fields(cls):
            where.setdefault(field, []).append(name)
    return where


_KEYWORDS = _keyword_groups()


class Numerics:
    """The numerical options: ``solver`` and the groups ``common``, ``wcsph``, ``dfsph``, ``walls``, ``neighbours``.

    ``Numerics(solver="wcsph", **keywords)`` takes the flat keywords (``Numerics.keywords()``); ``numerics.<keyword>``
    reads one (the chosen solver's for ``SOLVER_KEYWORDS``). Unresolved fields are ``None``; ``resolve(dim, device)``
    returns the resolved, checked options. Immutable: ``replace(**keywords)`` returns a changed copy.
    """

    __slots__ = ("solver", "common", "wcsph", "dfsph", "walls", "neighbours", "_fixed")

    def __init__(self, solver: str = "wcsph", **keywords):
        unknown = sorted(set(keywords) - set(_KEYWORDS))
        if unknown:
            raise ValueError(f"unknown numerics keyword(s) {unknown}; allowed: {sorted(_KEYWORDS)}")
        values = {name: {} for name in GROUPS}
        fixed = {}  # keywords given for what the chosen solver fixes (DFSPH's density): checked by resolve()
        for keyword, value in keywords.items():
            groups = _KEYWORDS[keyword]
            if keyword in SOLVER_KEYWORDS and solver in GROUPS:
                if keyword in _group_fields(GROUPS[solver]):
                    values[solver][keyword] = value
                else:
                    fixed[keyword] = value
            else:
                values[groups[0]][keyword] = value
        object.__setattr__(self, "solver", solver)
        for name, cls in GROUPS.items():
            object.__setattr__(self, name, cls(**values[name]))
        object.__setattr__(self, "_fixed", fixed)

    @classmethod
    def _of(cls, solver: str, groups: dict) -> "Numerics":
        numerics = object.__new__(cls)
        object.__setattr__(numerics, "solver", solver)
        for name in GROUPS:
            object.__setattr__(numerics, name, groups[name])
        object.__setattr__(numerics, "_fixed", {})
        return numerics

    def __setattr__(self, name, value):
        raise AttributeError(f"Numerics is immutable; use numerics.replace({name}=...)")

    @classmethod
    def keywords(cls) -> tuple[str, ...]:
        """Every flat keyword (``Scene.build``'s numerics, ``--numerics``), ``"solver"`` excluded."""
        return tuple(_KEYWORDS)

    @property
    def solver_options(self):
        """The chosen solver's group (``WCSPHOptions`` or ``DFSPHOptions``)."""
        return getattr(self, self.solver)

    def __getattr__(self, name):
        groups = _KEYWORDS.get(name)
        if groups is None:
            raise AttributeError(f"Numerics has no option {name!r}")
        if name in SOLVER_KEYWORDS:
            return getattr(self.solver_options, name)
        return getattr(getattr(self, groups[0]), name)

    def replace(self, **keywords) -> "Numerics":
        """A copy with ``keywords`` (flat names, as ``Numerics(...)``) changed."""
        groups = {name: getattr(self, name) for name in GROUPS}
        for keyword, value in keywords.items():
            where = _KEYWORDS.get(keyword)
            if where is None:
                raise ValueError(f"unknown numerics keyword {keyword!r}; allowed: {sorted(_KEYWORDS)}")
            group = self.solver if keyword in SOLVER_KEYWORDS else where[0]
            groups[group] = dataclasses.replace(groups[group], **{keyword: value})
        return Numerics._of(self.solver, groups)

    def as_keywords(self) -> dict:
        """Every option as a flat keyword dict, ``"solver"`` first (the form checkpoints save; ``Numerics(**d)``
        rebuilds it)."""
        out = {"solver": self.solver}
        for keyword in _KEYWORDS:
            out[keyword] = getattr(self, keyword)
        return out

    def __eq__(self, other):
        return isinstance(other, Numerics) and self.as_keywords() == other.as_keywords()

    def __hash__(self):
        return hash(tuple(self.as_keywords().items()))

    def __repr__(self):
        groups = ", ".join(f"{name}={getattr(self, name)!r}" for name in GROUPS)
        return f"Numerics(solver={self.solver!r}, {groups})"

    # ---- resolution: every default, once -------------------------------------------------------------------
    def validated(self, dim: int) -> "Numerics":
        """``resolve(dim)`` without a device: the device-dependent defaults (``wall_sums``, ``gradient_cache``,
        ``neighbour_skin``, ``cpu_threads``) stay ``None``."""
        return self.resolve(dim, None)

    def resolve(self, dim: int, device=None, moving_solids: bool = False) -> "Numerics":
        """The options with every ``None`` default filled in and every value checked (``ValueError`` naming the
        keyword). ``dim``: 2 or 3; ``device``: the Warp device the simulation runs on (None: leave the
        device-dependent defaults unresolved); ``moving_solids``: whether a solid of the scene moves
        (``neighbour_skin``'s default, ``default_neighbour_skin``)."""
        check_choice("solver", self.solver, SOLVERS)
        dfsph = self.solver == "dfsph"
        for keyword, value in self._fixed.items():
            fixed = getattr(self.solver_options, keyword)
            if value != fixed:
                why = {"density": "DFSPH corrects the summation density; continuity density is a WCSPH option",
                       "boundary_density": "walls of rest density rho0 V_b"}.get(keyword, "fixed by the solver")
                raise ValueError(f"{keyword} must be {fixed!r} with solver={self.solver!r} ({why}); got {value!r}")
        common = _resolve_common(self.common, dim)
        wcsph = _resolve_wcsph(self.wcsph, as_solver=not dfsph)
        dfsph_options = _resolve_dfsph(self.dfsph)
        walls = _resolve_walls(self.walls, self.solver, common.alpha)
        neighbours = _resolve_neighbours(self.neighbours)
        _check_stability(self.solver, common, dfsph_options if dfsph else wcsph)
        if dfsph and common.support_ratio > DFSPH_REST_SUPPORT_RATIO:
            warnings.warn(f"support_ratio = {common.support_ratio:g} with solver='dfsph': above "
                          f"{DFSPH_REST_SUPPORT_RATIO:g}, DFSPH does not keep a fluid at rest (a resting 2D tank at "
                          f"h = 3 dx moves at 40x the speeds of h = 2 dx, more in deep water; "
                          f"docs/physics.md#known-limits-of-dfsphs-pressure)", RuntimeWarning,
                          stacklevel=user_stacklevel())
        if not dfsph:
            check_choice("density", wcsph.density, DENSITY_METHODS)
        if device is not None:
            is_cpu = _is_cpu(device)
            if walls.wall_sums is None:  # reproducible integer scatter on CUDA, the float one on the (in-order) CPU
                walls = dataclasses.replace(walls, wall_sums="scatter" if is_cpu else "fixed_point")
            if dfsph_options.gradient_cache is None:  # measured to pay on the CPU (docs/performance.md#dfsph)
                dfsph_options = dataclasses.replace(dfsph_options,
                                                    gradient_cache=dfsph and neighbours.neighbour_list and is_cpu)
            if neighbours.neighbour_skin is None:
                neighbours = dataclasses.replace(neighbours, neighbour_skin=default_neighbour_skin(
                    is_cpu, neighbours.neighbour_list, moving_solids))
            if common.cpu_threads is None:
                common = dataclasses.replace(common, cpu_threads=default_cpu_threads(is_cpu))
        if dfsph_options.gradient_cache and not neighbours.neighbour_list:
            raise ValueError("gradient_cache=True needs neighbour_list=True (the gradients are stored per list "
                             "entry); leave gradient_cache unset or False")
        return Numerics._of(self.solver, {"common": common, "wcsph": wcsph, "dfsph": dfsph_options, "walls": walls,
                                          "neighbours": neighbours})


def _is_cpu(device) -> bool:
    import warp as wp

    return wp.get_device(device).is_cpu


def _check_time_step_factor(name: str, value) -> float:
    value = check_positive(name, value)
    if value < MIN_TIME_STEP_FACTOR:  # dt comes out of these in float32
        raise ValueError(f"{name} must be at least {MIN_TIME_STEP_FACTOR:g} (a smaller one makes the float32 time step "
                         f"underflow); got {value!r}")
    return value


def _resolve_common(o: CommonOptions, dim: int) -> CommonOptions:
    check_choice("kernel", o.kernel, KERNELS)
    ratio = DEFAULT_SUPPORT_RATIO[dim] if o.support_ratio is None else o.support_ratio
    ratio = check_positive("support_ratio", ratio)
    if not 1.0 <= ratio <= 6.0:
        raise ValueError(f"support_ratio (h/dx) must lie in [1, 6]; got {ratio}")
    c0 = None if o.c0 is None else check_positive("c0", o.c0, "m/s")
    if isinstance(o.reorder_every, bool) or not isinstance(o.reorder_every, int) or o.reorder_every < 0:
        raise ValueError(f"reorder_every must be an integer >= 0 (substeps; 0 = off); got {o.reorder_every!r}")
    max_particles = None if o.max_particles is None else check_positive_int("max_particles", o.max_particles)
    check_choice("clamp_policy", o.clamp_policy, CLAMP_POLICIES)
    check_choice("surface_tension_model", o.surface_tension_model, SURFACE_TENSION_MODELS)
    cpu_threads = o.cpu_threads
    if cpu_threads is not None:
        cpu_threads = check_positive_int("cpu_threads", cpu_threads)
        if cpu_threads > MAX_CPU_THREADS:
            raise ValueError(f"cpu_threads must be an integer in [1, {MAX_CPU_THREADS}] (host threads; None: by "
                             f"device); got {o.cpu_threads!r}")
    return CommonOptions(kernel=o.kernel, support_ratio=ratio, gradient_correction=check_bool(
        "gradient_correction", o.gradient_correction), c0=c0, alpha=check_non_negative("alpha", o.alpha),
        viscous_factor=_check_time_step_factor("viscous_factor", o.viscous_factor),
        max_dt=_check_time_step_factor("max_dt", o.max_dt), reorder_every=o.reorder_every,
        max_particles=max_particles, allow_unstable=check_bool("allow_unstable", o.allow_unstable),
        clamp_policy=o.clamp_policy, surface_tension_model=o.surface_tension_model, cpu_threads=cpu_threads,
        fast_math=check_bool("fast_math", o.fast_math))


def _check_stability(solver: str, common: CommonOptions, solver_options) -> None:
    """ValueError (RuntimeWarning with ``allow_unstable``) for a time-step factor above ``STABILITY_LIMITS``."""
    limits = STABILITY_LIMITS[solver]
    values = {"cfl": solver_options.cfl, "force_factor": solver_options.force_factor,
              "viscous_factor": common.viscous_factor}
    for name, value in values.items():
        if value <= limits[name]:
            continue
        why = (f"{name} = {value:g} is above {limits[name]:g}, the largest the stability map measured stable with "
               f"solver={solver!r} (docs/user_guide.md#errors-and-limits)")
        if not common.allow_unstable:
            raise ValueError(f"{name} must lie in [{MIN_TIME_STEP_FACTOR:g}, {limits[name]:g}] with solver="
                             f"{solver!r}: {why}; pass allow_unstable=True to run it anyway (with a warning)")
        warnings.warn(f"{why}; running it because allow_unstable=True", RuntimeWarning,
                      stacklevel=user_stacklevel())


def _resolve_wcsph(o: WCSPHOptions, as_solver: bool) -> WCSPHOptions:
    """WCSPH's group; ``as_solver``: it is the chosen solver's (else it is kept, checked, but does not act, and its
    density diffusion is off: the other solver's density is summation)."""
    check_choice("density", o.density, DENSITY_METHODS)
    check_choice("state_equation", o.state_equation, STATE_EQUATIONS)
    check_choice("pressure_force", o.pressure_force, PRESSURE_FORCES)
    check_choice("boundary_density", o.boundary_density, BOUNDARY_DENSITIES)
    stiffness = None if o.stiffness is None else check_positive("stiffness", o.stiffness)
    continuity = as_solver and o.density == "continuity"
    if o.density_diffusion is None:
        diffusion = DEFAULT_DENSITY_DIFFUSION if continuity else 0.0
    else:
        diffusion = check_non_negative("density_diffusion", o.density_diffusion)
    if not diffusion <= 1.0:
        raise ValueError(f"density_diffusion (delta) must lie in [0, 1] (typical 0.1); got {o.density_diffusion}")
    if diffusion > 0.0 and not continuity:
        density = o.density if as_solver else "summation"
        raise ValueError(f"density_diffusion > 0 needs density='continuity' (it diffuses the integrated density); "
                         f"got density={density!r}")
    return WCSPHOptions(cfl=_check_time_step_factor("cfl", o.cfl),
                        force_factor=_check_time_step_factor("force_factor", o.force_factor), density=o.density,
                        state_equation=o.state_equation, stiffness=stiffness,
                        clamp_negative_pressure=check_bool("clamp_negative_pressure", o.clamp_negative_pressure),
                        pressure_force=o.pressure_force, boundary_density=o.boundary_density,
                        density_diffusion=diffusion)


def _resolve_dfsph(o: DFSPHOptions) -> DFSPHOptions:
    check_choice("wall_pressure", o.wall_pressure, WALL_PRESSURES)
    tolerances = {}
    for name in ("density_tolerance", "divergence_tolerance"):
        value = tolerances[name] = check_positive(name, getattr(o, name), "(fraction of rho0)")
        if value >= 1.0:
            raise ValueError(f"{name} is a fraction of rho0 and must lie in (0, 1), e.g. 5e-4 for 0.05 %; got {value}")
    limits = {}
    for lo_name, hi_name in (("min_iterations", "max_iterations"),
                             ("divergence_min_iterations", "divergence_max_iterations")):
        lo = limits[lo_name] = check_positive_int(lo_name, getattr(o, lo_name), minimum=0)
        hi = limits[hi_name] = check_positive_int(hi_name, getattr(o, hi_name), minimum=1)
        if lo > hi:
            raise ValueError(f"{lo_name} must not exceed {hi_name}; got {lo_name}={lo}, {hi_name}={hi}")
    rest = o.rest_density_tolerance
    if rest is not None:
        rest = check_positive("rest_density_tolerance", rest, "(fraction of rho0)")
        if rest >= 1.0:
            raise ValueError(f"rest_density_tolerance is a fraction of rho0 and must lie in (0, 1), e.g. 5e-5; None: "
                             f"density_tolerance at rest too; got {rest}")
    rest_cap = check_positive_int("rest_max_iterations", o.rest_max_iterations, minimum=1)
    if o.gradient_cache is not None and not isinstance(o.gradient_cache, bool):
        raise ValueError(f"gradient_cache must be True, False or None (by device); got {o.gradient_cache!r}")
    radius = o.chebyshev_spectral_radius
    if isinstance(radius, bool) or not isinstance(radius, (int, float)) or not 0.0 <= radius < 1.0:
        raise ValueError(f"chebyshev_spectral_radius must be a number in [0, 1) (the Jacobi iteration's spectral "
                         f"radius, e.g. 0.9; 0: off); got {radius!r}")
    return DFSPHOptions(cfl=_check_time_step_factor("cfl", o.cfl),
                        force_factor=_check_time_step_factor("force_factor", o.force_factor), **tolerances, **limits,
                        rest_density_tolerance=rest, rest_max_iterations=rest_cap,
                        divergence_solve=check_bool("divergence_solve", o.divergence_solve),
                        warm_start=check_bool("warm_start", o.warm_start), wall_pressure=o.wall_pressure,
                        wall_hydrostatic_pressure=check_bool("wall_hydrostatic_pressure",
                                                             o.wall_hydrostatic_pressure),
                        free_surface_pressure=check_bool("free_surface_pressure", o.free_surface_pressure),
                        gradient_cache=o.gradient_cache, chebyshev_spectral_radius=float(radius))


def _resolve_walls(o: WallOptions, solver: str, alpha: float) -> WallOptions:
    check_choice("wall_velocity", o.wall_velocity, WALL_VELOCITIES)
    wall_av = DEFAULT_WALL_ARTIFICIAL_VISCOSITY[solver] if o.wall_artificial_viscosity is None \
        else o.wall_artificial_viscosity
    if not (isinstance(wall_av, bool) or wall_av == "normal"):
        raise ValueError(f"wall_artificial_viscosity must be True, False, 'normal' or None (by solver); got "
                         f"{o.wall_artificial_viscosity!r}")
    impact = True if o.wall_impact_pressure is None else o.wall_impact_pressure
    if not isinstance(impact, bool):
        raise ValueError(f"wall_impact_pressure must be True, False or None (by solver); got "
                         f"{o.wall_impact_pressure!r}")
    if o.wall_sums is not None and o.wall_sums not in WALL_SUMS:
        raise ValueError(f"wall_sums must be one of 'gather', 'scatter', 'fixed_point' or None (by device: fixed_point "
                         f"on CUDA, scatter on the CPU); got {o.wall_sums!r}")
    return WallOptions(wall_velocity=o.wall_velocity, wall_artificial_viscosity=wall_av,
                       wall_impact_pressure=impact, wall_sums=o.wall_sums)


def _resolve_neighbours(o: NeighbourOptions) -> NeighbourOptions:
    if o.neighbour_list is not None and not isinstance(o.neighbour_list, bool):
        raise ValueError(f"neighbour_list must be True, False or None (on); got {o.neighbour_list!r}")
    capacity = None if o.neighbour_capacity is None else check_positive_int("neighbour_capacity",
                                                                            o.neighbour_capacity, minimum=1)
    skin = None if o.neighbour_skin is None else check_non_negative("neighbour_skin", o.neighbour_skin,
                                                                      "(fraction of h)")
    if skin is not None and skin > 1.0:
        raise ValueError(f"neighbour_skin (fraction of h) must lie in [0, 1], e.g. 0.2; got {skin}")
    if skin and o.neighbour_list is False:
        raise ValueError("neighbour_skin > 0 needs neighbour_list=True (it is the skin of the neighbour list)")
    listed = True if o.neighbour_list is None else o.neighbour_list  # measured to pay (docs/performance.md)
    return NeighbourOptions(neighbour_list=listed, neighbour_capacity=capacity, neighbour_skin=skin)


def speed_of_sound(numerics: Numerics, expected_max_speed: float) -> float:
    """c0 in m/s: the given one, else SPEED_OF_SOUND_FACTOR x ``expected_max_speed`` (m/s, > 0)."""
    if numerics.c0 is not None:
        return float(numerics.c0)
    return SPEED_OF_SOUND_FACTOR * float(expected_max_speed)
