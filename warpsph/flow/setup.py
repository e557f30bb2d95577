"""What the builder derives from a scene's emitters, sinks and open sides: the ``FlowSetup`` a ``Model`` carries.

Capacity. The State and solver arrays are allocated once, for C particles, and the active ones fill the first n
slots. C is the fluid at the start plus everything the emitters emit over their runs (each emitter with a stop emits
a known number of layers); ``Numerics.max_particles`` (fluid and wall particles together) caps it, and an emitter
without a stop needs that cap. A layer that finds no free slot (only possible under the cap) is not emitted:
``ParticleFlow.dropped_layers`` counts it and a RuntimeWarning says so once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .emitters import Emitter, Layer, layer, layer_total, transverse_axes
from .sinks import removal_boxes


@dataclass(frozen=True)
class EmitterSetup:
    """An emitter as the run needs it.

    Attributes:
        emitter: the scene's ``Emitter``
        layer: its ``Layer`` (points (count, 3) m in the nozzle's plane, spacing s m, period T s)
        normal: (3,) float64, the unit normal (z = 0 in 2D)
        mass: kg per particle (rho0 V0, as a block's particle at zero pressure)
        density: kg/m^3, the particles' starting density (rho0: the solver's density at zero pressure)
        total: layers over the whole run, or None (no stop)
        axes: (2, 3) float64: unit vectors spanning the nozzle's plane (the second zero in 2D)
        reach: m, the inflow buffer's lateral half width: the layer's outermost point plus half its step (a disc's
            radius in 3D, else half the side)
        depth: m, the buffer's extent along the normal: the support radius h (``warpsph.flow.kernels.hold_inflow``)
        until: s, when the buffer stops holding: the last layer's time plus the time it takes to cross it (inf
            without a stop)
        buffer_layers: how many of its latest layers may lie in the buffer: floor(depth / s) + 2 (a held layer is
            s/2 + a s in front of the nozzle a periods after it appeared; one more for margin)
    """

    emitter: Emitter
    layer: Layer
    normal: np.ndarray
    mass: float
    density: float
    total: int | None
    axes: np.ndarray
    reach: float
    depth: float
    until: float

    @property
    def buffer_layers(self) -> int:
        return int(np.floor(self.depth / self.layer.spacing)) + 2

    @property
    def velocity(self) -> np.ndarray:
        """(3,) m/s: U n."""
        return self.emitter.speed * self.normal


@dataclass(frozen=True)
class FlowSetup:
    """The flow of a model: emitters, removal regions and the particle capacity.

    Attributes:
        emitters: tuple of ``EmitterSetup``, in the scene's order
        removal_lower, removal_upper: (B, 3) float64, m: the sinks' boxes, then the half-spaces beyond the open sides
            (``warpsph.flow.sinks.removal_boxes``)
        capacity: C, the most fluid particles the run holds at once (the arrays' length)
        capped: whether ``max_particles`` set C below what the emitters could emit
    """

    emitters: tuple
    removal_lower: np.ndarray
    removal_upper: np.ndarray
    capacity: int
    capped: bool

    @property
    def removes(self) -> bool:
        return len(self.removal_lower) > 0


def fluid_capacity(scene, numerics, fluid_count: int, boundary_count: int) -> tuple[int, bool]:
    """(C, capped): the fluid particles the run's arrays hold (module docstring) for ``scene`` with ``fluid_count``
    particles at the start and ``boundary_count`` wall particles (counted
    against ``numerics.max_particles``). ValueError naming ``max_particles`` for an emitter without a stop and no
    cap, or a cap below the starting fluid."""
    dim, dx = scene.dim, scene.spacing
    totals = [(layer_total(e, lay.period), lay.count) for e in scene.emitters for lay in (layer(e, dim, dx),)]
    unbounded = [k for k, (total, _) in enumerate(totals) if total is None]
    needed = fluid_count + sum(total * count for total, count in totals if total is not None)
    limit = numerics.max_particles
    if unbounded and limit is None:
        raise ValueError(f"max_particles: emitter {unbounded[0]} has no stop, so it emits without end; give it a stop "
                         f"time (add_emitter(..., stop=...)) or build with max_particles (fluid and wall particles "
                         f"the run may hold at once)")
    if limit is None:
        return needed, False
    room = int(limit) - int(boundary_count)
    if room < fluid_count:
        raise ValueError(f"max_particles = {limit} leaves room for {room} fluid particles beside the "
                         f"{boundary_count} wall particles; the scene starts with {fluid_count}")
    if unbounded or room < needed:
        return room, True
    return needed, False


def make_flow_setup(scene, numerics, initial_density: float, fluid_count: int,
                    boundary_count: int) -> FlowSetup | None:
    """The ``FlowSetup`` of ``scene`` (None without emitters, sinks or open sides): ``initial_density`` the solver's
    density at zero pressure (kg/m^3), ``fluid_count`` the fluid particles at the start, ``boundary_count`` the wall
    particles (counted against ``max_particles``)."""
    if not (scene.emitters or scene.sinks or scene.open_sides):
        return None
    dim, dx = scene.dim, scene.spacing
    h = numerics.support_ratio * dx
    emitters = []
    for e in scene.emitters:
        lay = layer(e, dim, dx)
        normal = np.zeros(3)
        normal[:dim] = e.normal
        axes = np.zeros((2, 3))
        axes[: dim - 1] = transverse_axes(np.asarray(e.normal), dim)
        lateral = (lay.points - lay.points.mean(axis=0)) @ axes.T  # (count, 2), m
        disc = dim == 3 and e.shape == "disc"
        reach = float(np.max(np.linalg.norm(lateral, axis=1) if disc else np.abs(lateral))) + 0.5 * lay.transverse_step
        total = layer_total(e, lay.period)
        until = np.inf if total is None else e.start + (total + 1) * lay.period + h / e.speed
        emitters.append(EmitterSetup(e, lay, normal, initial_density * dx ** dim, initial_density, total, axes, reach,
                                     h, float(until)))
    capacity, capped = fluid_capacity(scene, numerics, fluid_count, boundary_count)
    lower, upper = removal_boxes(scene.sinks, scene.open_sides, scene.tank, dim)
    return FlowSetup(tuple(emitters), lower, upper, int(capacity), capped)
