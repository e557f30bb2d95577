"""SceneDescription: the physical set-up of a simulation as data (SI units).

Fluid blocks, a tank, obstacles, gravity, the fluid's properties and periodic axes, each checked as it is added
(a ``ValueError`` names the parameter and what is allowed), with what the builder needs to know of them (block
lattices, the hydrostatic column above each particle, the largest speed the flow can reach) and a plain-data form
for checkpoints (``to_dict``/``from_dict``). ``warpsph.Scene`` is this with ``build``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .checks import check_box, check_non_negative, check_positive, check_vector
from .flow import emitters as flow_emitters
from .flow import placement as flow_placement
from .flow import sinks as flow_sinks
from .geometry import placement as _placement
from .geometry.queries import interior_points
from .geometry.surface import Surface, make_surface
from .motion import Motion, check_motion
from .motion import from_dict as motion_from_dict
from .neighbours.periodic import AXIS_NAMES, parse_periodic
from .options import Numerics
from .resources import MAX_PARTICLE_INDEX, MEMORY_FRACTION, host_available_bytes


def as_vec3(values) -> np.ndarray:
    """A point or vector of dim entries as a (3,) float64 array, zero-padded (2D lives in the x-y plane)."""
    out = np.zeros(3)
    out[: len(values)] = values
    return out


@dataclass(frozen=True)
class Box:
    lower: tuple[float, ...]  # m, dim entries
    upper: tuple[float, ...]  # m, dim entries


@dataclass(frozen=True)
class FluidBlock(Box):
    velocity: tuple[float, ...]  # m/s, dim entries


@dataclass(frozen=True)
class Solid(Box):
    """A tank or an obstacle box, with its prescribed rigid motion (``warpsph.motion``; None: static)."""

    motion: Motion | None = None


@dataclass(frozen=True, eq=False)
class MeshObstacle:
    """An obstacle bounded by a closed triangle mesh (a polygon in 2D) as placed in the scene, with its prescribed
    rigid motion (``warpsph.motion``; None: static)."""

    surface: Surface  # the placed, checked surface, m
    motion: Motion | None = None

    @property
    def lower(self) -> tuple[float, ...]:  # m, dim entries: the bounding box
        return self.surface.lower

    @property
    def upper(self) -> tuple[float, ...]:
        return self.surface.upper


@dataclass(frozen=True, eq=False)
class FluidMesh:
    """Fluid filling a closed triangle mesh (a polygon in 2D) as placed in the scene."""

    surface: Surface  # the placed, checked surface, m
    velocity: tuple[float, ...]  # m/s, dim entries
    points: np.ndarray  # m, (N, 3) float64: its particles, the lattice cell centres inside the surface

    @property
    def lower(self) -> tuple[float, ...]:  # m, dim entries: the bounding box
        return self.surface.lower

    @property
    def upper(self) -> tuple[float, ...]:
        return self.surface.upper

    def top(self, up: np.ndarray) -> float:
        """The highest point of the surface along the unit vector ``up`` ((3,)), m: its free surface at rest."""
        return float(np.max(self.surface.vertices @ up[: self.surface.dim]))


class SceneDescription:
    """The physical set-up of a simulation, in SI units.

    Args:
        dim: 2 or 3 (2D runs in the x-y plane, points stored as vec3 with z = 0)
        spacing: particle spacing dx in m (> 0)
        gravity: gravitational acceleration, a vector of ``dim`` entries in m/s^2; default (0, -9.81[, 0])
        rest_density: rho0 in kg/m^3 (> 0), water 1000
        kinematic_viscosity: nu in m^2/s (>= 0), water 1e-6; the dynamic viscosity is mu = rho0 nu
        surface_tension: sigma in N/m (>= 0), water against air 0.0728; 0 (the default): none, and nothing of it is
            compiled. ``Numerics.surface_tension_model`` says how it acts (docs/physics.md#surface-tension)
        adhesion: the fluid-wall work of adhesion W_a in N/m (J/m^2, >= 0): the energy per wetted area that
            separating the fluid from the walls costs (Young-Dupre: W_a = sigma (1 + cos theta) for a contact angle
            theta); it sets the strength of Akinci et al. 2013's adhesion force between fluid and wall particles;
            0 (the default): none (docs/physics.md#adhesion)
        periodic: axes that are periodic over the tank's box (``add_tank``), e.g. ``("x",)``: axis names
            "x", "y"(, "z"), indices, or one bool per axis; default none. A periodic axis has no tank walls, a particle
            leaving through one face re-enters through the other, and neighbours are found across the faces. The
            tank's length L on a periodic axis must be at least twice the support radius h (checked at build). Fill
            the whole length with fluid (L a multiple of spacing) for a seamless lattice. Gravity along a periodic
            axis is a body force balanced by shear, so it adds no hydrostatic pressure (initial state, walls).
    """

    def __init__(self, dim: int = 3, spacing: float = 0.01, gravity=None, rest_density: float = 1000.0,
                 kinematic_viscosity: float = 1.0e-6, periodic=(), surface_tension: float = 0.0,
                 adhesion: float = 0.0):
        if dim not in (2, 3) or isinstance(dim, bool):
            raise ValueError(f"dim must be 2 or 3; got {dim!r}")
        self.dim = int(dim)
        self.spacing = check_positive("spacing", spacing, "m")
        if gravity is None:
            gravity = (0.0, -9.81) if dim == 2 else (0.0, -9.81, 0.0)
        self.gravity = check_vector("gravity", gravity, self.dim, "m/s^2")
        self.rest_density = check_positive("rest_density", rest_density, "kg/m^3")
        self.kinematic_viscosity = check_non_negative("kinematic_viscosity", kinematic_viscosity, "m^2/s")
        self.surface_tension = check_non_negative("surface_tension", surface_tension, "N/m")
        self.adhesion = check_non_negative("adhesion", adhesion, "N/m")
        self.periodic: tuple[int, ...] = parse_periodic(periodic, self.dim)  # axis indices, ascending
        self.tank: Box | None = None
        self.fluid_blocks: list[FluidBlock] = []
        self.obstacles: list[Box] = []
        self.mesh_obstacles: list[MeshObstacle] = []
        self.fluid_meshes: list[FluidMesh] = []
        self.emitters: list[flow_emitters.Emitter] = []  # warpsph.flow: inflow ...
        self.sinks: list[flow_sinks.Sink] = []  # ... and outflow
        self.open_sides: tuple[str, ...] = ()  # the tank's faces without walls, e.g. ("x+",)
        self.numerics: dict = {}  # the numerics keywords the scene is meant to run with (set_numerics)

    # ---- numerics -------------------------------------------------------------------------------------------
    def set_numerics(self, **keywords) -> "SceneDescription":
        """The numerics this scene is meant to run with (``Scene.build`` keywords, ``warpsph.Numerics``), e.g.
        ``support_ratio=3`` for surface waves (docs/moving_boundaries.md); ``build``'s own keywords and ``warpsph run
        --numerics`` override them. Each call replaces the set; the values are checked now (ValueError naming the
        keyword). Stored with the scene (``to_dict``)."""
        unknown = sorted(set(keywords) - set(Numerics.keywords()))
        if unknown:
            raise ValueError(f"set_numerics: unknown keyword(s) {unknown}; allowed: {sorted(Numerics.keywords())}")
        Numerics(**keywords).validated(self.dim)
        self.numerics = dict(keywords)
        return self

    # ---- geometry -------------------------------------------------------------------------------------------
    def add_tank(self, lower, upper, motion=None, open_sides=()) -> "SceneDescription":
        """A closed box of solid walls around the region [lower, upper] (m); fluid must lie inside it. ``motion``: a
        ``warpsph.motion.Motion`` that moves the whole tank (walls and what they hold as one rigid body; e.g. a
        sloshing tank), or None (static). A moving tank has no safety clamp (docs/moving_boundaries.md) and no
        periodic axes. ``open_sides``: faces without walls, e.g. ("x+",) ("x-", "x+", "y-", "y+", "z-", "z+"; not on
        a periodic axis, not with a motion): fluid leaves through them and is removed once beyond
        (docs/inflow_outflow.md#open-sides)."""
        if self.tank is not None:
            raise ValueError("add_tank: the scene already has a tank (one per scene)")
        lo, hi = check_box("lower", lower, "upper", upper, self.dim)
        motion = self._checked_motion("add_tank", motion)
        sides = flow_sinks.parse_open_sides(open_sides, self.dim, self.periodic)
        if sides and motion is not None:
            raise ValueError("add_tank: open_sides need a static tank (the removal regions beyond them do not move)")
        self.tank = Solid(lo, hi, motion)
        self.open_sides = sides
        for block in self.fluid_blocks:
            self._check_block_in_tank(block, caller="add_tank")
        for obstacle in self.obstacles:
            self._check_obstacle_in_tank(obstacle, caller="add_tank")
        for obstacle in self.mesh_obstacles:
            self._check_in_tank(obstacle, "add_tank", "mesh obstacle", "an obstacle must lie inside the tank")
        for fluid in self.fluid_meshes:
            self._check_in_tank(fluid, "add_tank", "fluid mesh", "fluid must lie inside the tank")
        return self

    def add_fluid_block(self, lower, upper, velocity=None) -> "SceneDescription":
        """Fluid particles at the cell centres of ``spacing`` in [lower, upper] (m): floor((upper - lower)/spacing)
        per axis, with initial ``velocity`` (m/s, dim entries; default at rest), starting at hydrostatic pressure."""
        lo, hi = check_box("lower", lower, "upper", upper, self.dim)
        vel = (0.0,) * self.dim if velocity is None else check_vector("velocity", velocity, self.dim, "m/s")
        counts = self._block_counts(lo, hi)
        if min(counts) < 1:
            raise ValueError(f"add_fluid_block: the block [lower, upper] = [{lo}, {hi}] is thinner than spacing "
                             f"{self.spacing} m on some axis, so it holds no particle")
        block = FluidBlock(lo, hi, vel)
        self._check_block_in_tank(block)
        for obstacle in self.obstacles:
            self._check_no_overlap(block, obstacle)
        for other in self.fluid_blocks:
            if self._overlap(block, other):
                raise ValueError(f"add_fluid_block: the fluid block [{lo}, {hi}] overlaps the fluid block "
                                 f"[{other.lower}, {other.upper}]; the particles there would be doubled (blocks may "
                                 f"touch, not overlap)")
        if self.mesh_obstacles or self.fluid_meshes:
            _placement.check_fluid_block(self, block, self._block_positions(block), "add_fluid_block")
        self.fluid_blocks.append(block)
        return self

    def add_obstacle_box(self, lower, upper, motion=None) -> "SceneDescription":
        """A solid box [lower, upper] (m) inside the tank, sampled with boundary particles. It may touch the
        tank's walls and other obstacles but not cross or overlap them (their wall particles would be doubled).
        ``motion``: a ``warpsph.motion.Motion`` of the box (a piston, a paddle), or None (static). The checks here
        are of the box at rest (t = 0); keeping a moving box inside the tank and clear of the other solids is the
        motion's job (docs/moving_boundaries.md)."""
        lo, hi = check_box("lower", lower, "upper", upper, self.dim)
        box = Solid(lo, hi, self._checked_motion("add_obstacle_box", motion))
        for block in self.fluid_blocks:
            self._check_no_overlap(block, box, caller="add_obstacle_box")
        self._check_obstacle_in_tank(box)
        for other in self.obstacles:
            if self._overlap(box, other):
                raise ValueError(f"add_obstacle_box: the obstacle [{lo}, {hi}] overlaps the obstacle "
                                 f"[{other.lower}, {other.upper}]; obstacles may touch, not overlap")
        _placement.check_obstacle_box(self, box, "add_obstacle_box")
        self.obstacles.append(box)
        return self

    def add_obstacle_mesh(self, mesh, *, position=None, rotation=None, scale=1.0, motion=None) -> "SceneDescription":
        """A solid bounded by a closed triangle mesh, sampled with boundary particles as an obstacle box is
        (docs/scenes.md#meshes). ``mesh``: a path to a .obj, .stl, .ply or .usd/.usda/.usdc file (every
        ``UsdGeom.Mesh`` prim of the stage) or ``(vertices, faces)``, vertices (V, 3) in m and faces (F, 3) vertex
        indices of triangles; in 2D (dim=2) a polygon, (V, 2) corners in m of a closed loop. Placed at
        ``x = position + R (scale * p)``: ``position`` in m (dim entries), ``rotation`` a unit quaternion (x, y, z, w)
        or a 3x3 rotation matrix (2D: an angle in radians, counter-clockwise, or a 2x2 matrix), ``scale`` a positive
        number or one per axis. The surface must be closed and consistently oriented (every edge shared by exactly
        two triangles) and not cross itself; the solid must lie inside the tank (it may touch its walls), keep the
        fluid at least spacing/2 outside and not overlap other obstacles. ``motion``: a ``warpsph.motion.Motion`` of
        the solid, or None (static)."""
        surface = make_surface(mesh, self.dim, position, rotation, scale, name="mesh")
        obstacle = MeshObstacle(surface, self._checked_motion("add_obstacle_mesh", motion))
        _placement.check_obstacle_mesh(self, obstacle, "add_obstacle_mesh")
        self.mesh_obstacles.append(obstacle)
        return self

    def add_fluid_mesh(self, mesh, *, velocity=None, position=None, rotation=None, scale=1.0) -> "SceneDescription":
        """Fluid filling a closed triangle mesh (2D: a polygon): particles at the cell centres lower + (k + 1/2)
        spacing of a lattice over the mesh's bounding box that lie inside it, with initial ``velocity`` (m/s, dim
        entries; default at rest), starting at hydrostatic pressure below the mesh's highest point. ``mesh``,
        ``position``, ``rotation`` and ``scale`` as for ``add_obstacle_mesh``. The fluid must lie inside the tank
        and not overlap obstacles or other fluid (docs/scenes.md#meshes)."""
        surface = make_surface(mesh, self.dim, position, rotation, scale, name="mesh")
        vel = (0.0,) * self.dim if velocity is None else check_vector("velocity", velocity, self.dim, "m/s")
        host = host_available_bytes()  # the lattice is laid out here, before build's size guard
        points = interior_points(surface, self.spacing, name="mesh", max_sites=MAX_PARTICLE_INDEX,
                                 max_bytes=None if host is None else MEMORY_FRACTION * host)
        if len(points) == 0:
            raise ValueError(f"add_fluid_mesh: the mesh (bounds [{surface.lower}, {surface.upper}]) holds no lattice "
                             f"point at spacing {self.spacing} m, so it holds no particle")
        fluid = FluidMesh(surface, vel, points)
        _placement.check_fluid_mesh(self, fluid, "add_fluid_mesh")
        self.fluid_meshes.append(fluid)
        return self

    def _checked_motion(self, caller: str, motion):
        """``motion`` checked for this scene (None, or a ``Motion`` that keeps to the plane in 2D, without periodic
        axes)."""
        motion = check_motion(caller, motion, self.dim)
        if motion is not None and self.periodic:
            raise ValueError(f"{caller}: a moving solid needs a scene without periodic axes (this one has "
                             f"{[AXIS_NAMES[a] for a in self.periodic]}): its wall particles would leave the "
                             f"periodic box")
        return motion

    @property
    def has_moving_solids(self) -> bool:
        """Whether the tank or an obstacle has a motion."""
        solids = ([self.tank] if self.tank is not None else []) + list(self.obstacles) + list(self.mesh_obstacles)
        return any(getattr(s, "motion", None) is not None for s in solids)

    def add_emitter(self, center, normal, size, speed, *, shape: str = "disc", start: float = 0.0,
                    stop: float | None = None) -> "SceneDescription":
        """A nozzle that injects fluid at ``speed`` (m/s, > 0) along ``normal`` (dim entries, normalised; not zero)
        through a disc of diameter ``size`` or a square of side ``size`` (``shape`` "disc" or "square"; in 2D a
        segment of length ``size``; m, at least ``spacing``) centred at ``center`` (m), during [``start``, ``stop``)
        (s; ``stop`` None: no end, which needs ``max_particles`` at build). The mass flow is rho0 A U, A the nozzle's
        area (2D: per metre of depth); the fluid arrives as lattice layers at zero pressure. The first layer must lie
        inside the tank, outside obstacles, fluid blocks and sinks (docs/inflow_outflow.md#emitters)."""
        emitter = flow_emitters.make_emitter(self.dim, self.spacing, center, normal, size, speed, shape, start, stop)
        flow_placement.check_emitter(self, emitter)
        self.emitters.append(emitter)
        return self

    def add_sink(self, lower, upper) -> "SceneDescription":
        """A box [lower, upper] (m) that removes every fluid particle entering it (docs/inflow_outflow.md#sinks). It
        must reach into the tank and hold no particle of a fluid block."""
        sink = flow_sinks.make_sink(self.dim, lower, upper)
        flow_placement.check_sink(self, sink)
        self.sinks.append(sink)
        return self

    def _overlap(self, a, b) -> bool:
        """Whether boxes ``a`` and ``b`` (lower/upper, m) share interior volume (touching faces do not count)."""
        tol = 1e-9 * max(1.0, *(abs(v) for v in (*a.upper, *b.upper)))
        return all(a.lower[k] < b.upper[k] - tol and b.lower[k] < a.upper[k] - tol for k in range(self.dim))

    def _check_obstacle_in_tank(self, box: Box, caller: str = "add_obstacle_box") -> None:
        self._check_in_tank(box, caller, "obstacle", "an obstacle must lie inside the tank (it may touch its walls)")

    @staticmethod
    def _span_along(block, up: np.ndarray) -> tuple[float, float]:
        """(bottom, top) of a box along the unit vector ``up``, m: the extremes over its corners."""
        corners = np.array(np.meshgrid(*[[as_vec3(block.lower)[a], as_vec3(block.upper)[a]] for a in range(3)],
                                       indexing="ij")).reshape(3, -1).T @ up
        return float(corners.min()), float(corners.max())

    def _surface_heights(self, pts: np.ndarray, index: int, up: np.ndarray) -> np.ndarray:
        """Height along ``up`` (unit (3,)) in m of the free surface above each of ``pts`` ((n, 3) m, particles of
        fluid block ``index``): its block's top, raised through every block stacked on it (touching or overlapping
        along ``up`` and covering the particle across it), so stacked blocks start with one hydrostatic column. With
        gravity off the coordinate axes, each block's own top."""
        span = functools.partial(self._span_along, up=up)
        surface = np.full(len(pts), span(self.fluid_blocks[index])[1])
        axis = int(np.argmax(np.abs(up)))
        if not math.isclose(abs(up[axis]), 1.0):
            return surface
        tol = 1e-9 * max(1.0, float(np.max(np.abs(pts)))) if len(pts) else 0.0
        columns = []  # (bottom, top, covers the particles across up) of every block
        for block in self.fluid_blocks:
            covers = np.ones(len(pts), dtype=bool)
            for a in range(self.dim):
                if a != axis:
                    covers &= (pts[:, a] >= block.lower[a] - tol) & (pts[:, a] <= block.upper[a] + tol)
            columns.append((*span(block), covers))
        raised = True
        while raised:  # at most one pass per block
            raised = False
            for bottom, top, covers in columns:
                lift = covers & (bottom <= surface + tol) & (top > surface + tol)
                if np.any(lift):
                    surface[lift] = top
                    raised = True
        return surface

    def _block_counts(self, lo, hi) -> list[int]:
        return [int(math.floor((hi[a] - lo[a]) / self.spacing + 1e-9)) for a in range(self.dim)]

    def _check_block_in_tank(self, block: FluidBlock, caller: str = "add_fluid_block") -> None:
        self._check_in_tank(block, caller, "fluid block", "fluid must lie inside the tank")

    def _check_in_tank(self, box, caller: str, what: str, rule: str) -> None:
        """ValueError from ``caller`` if ``box`` (lower/upper, m) reaches outside the tank (if there is one yet)."""
        if self.tank is None:
            return
        tol = 1e-9 * max(1.0, max(abs(v) for v in self.tank.upper))
        for a in range(self.dim):
            if box.lower[a] < self.tank.lower[a] - tol or box.upper[a] > self.tank.upper[a] + tol:
                raise ValueError(f"{caller}: the {what} [{box.lower}, {box.upper}] lies outside the tank "
                                 f"[{self.tank.lower}, {self.tank.upper}] on axis {a}; {rule}")

    def _check_no_overlap(self, block: FluidBlock, obstacle: Box, caller: str = "add_fluid_block") -> None:
        if self._overlap(block, obstacle):  # the same test (touching within round-off allowed) as between blocks
            raise ValueError(f"{caller}: the fluid block [{block.lower}, {block.upper}] overlaps the obstacle "
                             f"[{obstacle.lower}, {obstacle.upper}]; fluid may not start inside an obstacle")

    # ---- particles ------------------------------------------------------------------------------------------
    def _block_positions(self, block: FluidBlock) -> np.ndarray:
        counts = self._block_counts(block.lower, block.upper)
        axes = [block.lower[a] + (np.arange(counts[a]) + 0.5) * self.spacing for a in range(self.dim)]
        grids = np.meshgrid(*axes, indexing="ij")
        pts = np.zeros((grids[0].size, 3), dtype=np.float64)
        for a in range(self.dim):
            pts[:, a] = grids[a].ravel()
        return pts

    def _gravity3(self) -> np.ndarray:
        return as_vec3(self.gravity)

    def _hydrostatic_gravity3(self) -> np.ndarray:
        """Gravity without its components on periodic axes (those set up no hydrostatic pressure), m/s^2."""
        g = self._gravity3()
        g[list(self.periodic)] = 0.0
        return g

    def fluid_height(self) -> float:
        """The tallest fluid column's height along gravity (its non-periodic part) in m (0 without gravity): a
        block's height, or of blocks stacked on one another the column they make (``_surface_heights``)."""
        g = self._hydrostatic_gravity3()
        gn = np.linalg.norm(g)
        if gn == 0.0:
            return 0.0
        up = -g / gn
        heights = []
        for index, b in enumerate(self.fluid_blocks):
            bottom = self._span_along(b, up)[0]
            heights.append(float(np.max(self._surface_heights(self._block_positions(b), index, up))) - bottom)
        for fluid in self.fluid_meshes:  # a fluid mesh's column: its own height
            heights.append(float(np.ptp(fluid.surface.vertices @ up[: self.dim])))
        return max(heights, default=0.0)

    def expected_max_speed(self) -> float:
        """sqrt(2 g H) for the tallest column, or the largest initial block speed if larger, in m/s."""
        g = float(np.linalg.norm(self._hydrostatic_gravity3()))
        v = math.sqrt(2.0 * g * self.fluid_height()) if self.fluid_blocks or self.fluid_meshes else 0.0
        for b in (*self.fluid_blocks, *self.fluid_meshes):
            v = max(v, float(np.linalg.norm(b.velocity)))
        if self.emitters:  # a jet falls from its nozzle to the floor
            g = self._hydrostatic_gravity3()
            floor = None
            if self.tank is not None and np.any(g):
                floor = self._span_along(self.tank, -g / np.linalg.norm(g))[0]
            v = max([v, *(flow_emitters.max_speed(e, g, floor) for e in self.emitters)])
        return v

    # ---- plain data ------------------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """The set-up as JSON-ready plain data (SI units; tuples become lists): what a checkpoint stores."""
        def box(b):
            return {"lower": list(b.lower), "upper": list(b.upper)}

        def solid(b):  # a motion is written only where there is one (a static scene's dict is as it always was)
            motion = getattr(b, "motion", None)
            return box(b) if motion is None else {**box(b), "motion": motion.to_dict()}
        return {
            "dim": self.dim, "spacing": self.spacing, "gravity": list(self.gravity),
            "rest_density": self.rest_density, "kinematic_viscosity": self.kinematic_viscosity,
            "surface_tension": self.surface_tension, "adhesion": self.adhesion,
            "tank": solid(self.tank) if self.tank is not None else None,
            "fluid_blocks": [{**box(b), "velocity": list(b.velocity)} for b in self.fluid_blocks],
            "obstacles": [solid(b) for b in self.obstacles], "periodic": list(self.periodic),
            **self._mesh_data(), **self._flow_data(),
            **({"numerics": dict(self.numerics)} if self.numerics else {}),
        }

    def _mesh_data(self) -> dict:
        """The mesh obstacles and fluid meshes as plain data, under keys present only where there are some."""
        data = {}
        if self.mesh_obstacles:
            data["mesh_obstacles"] = [{**m.surface.to_data(), **({} if m.motion is None else
                                                                  {"motion": m.motion.to_dict()})}
                                      for m in self.mesh_obstacles]
        if self.fluid_meshes:
            data["fluid_meshes"] = [{**f.surface.to_data(), "velocity": list(f.velocity)} for f in self.fluid_meshes]
        return data

    def _flow_data(self) -> dict:
        """Emitters, sinks and open sides as plain data, under keys present only where there are some."""
        data = {}
        if self.emitters:
            data["emitters"] = [e.to_dict() for e in self.emitters]
        if self.sinks:
            data["sinks"] = [s.to_dict() for s in self.sinks]
        if self.open_sides:
            data["open_sides"] = list(self.open_sides)
        return data

    @classmethod
    def from_dict(cls, d: dict):
        """The set-up ``to_dict`` wrote, rebuilt through the checked methods (so a hostile or corrupt dict fails as
        the same calls would). Raises KeyError, TypeError or ValueError."""
        scene = cls(dim=d["dim"], spacing=d["spacing"], gravity=d["gravity"], rest_density=d["rest_density"],
                    kinematic_viscosity=d["kinematic_viscosity"], periodic=tuple(d["periodic"]),
                    surface_tension=d.get("surface_tension", 0.0), adhesion=d.get("adhesion", 0.0))
        def motion(b):
            return motion_from_dict(b["motion"]) if b.get("motion") is not None else None
        if d["tank"] is not None:
            scene.add_tank(d["tank"]["lower"], d["tank"]["upper"], motion=motion(d["tank"]),
                           open_sides=tuple(d.get("open_sides", ())))
        for b in d["fluid_blocks"]:
            scene.add_fluid_block(b["lower"], b["upper"], velocity=b["velocity"])
        for b in d["obstacles"]:
            scene.add_obstacle_box(b["lower"], b["upper"], motion=motion(b))
        for m in d.get("mesh_obstacles", ()):
            mesh = m["vertices"] if scene.dim == 2 else (m["vertices"], m["faces"])
            scene.add_obstacle_mesh(mesh, motion=motion(m))
        for m in d.get("fluid_meshes", ()):
            scene.add_fluid_mesh(m["vertices"] if scene.dim == 2 else (m["vertices"], m["faces"]),
                                 velocity=m["velocity"])
        for b in d.get("sinks", ()):
            scene.add_sink(b["lower"], b["upper"])
        for e in d.get("emitters", ()):
            scene.add_emitter(e["center"], e["normal"], e["size"], e["speed"], shape=e["shape"], start=e["start"],
                              stop=e["stop"])
        if d.get("numerics"):
            scene.set_numerics(**d["numerics"])
        return scene
