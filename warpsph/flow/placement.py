"""Where emitters and sinks may go: the checks ``add_emitter``, ``add_sink`` and the build run against the scene.

An emitter's first layer (its particles s/2 in front of the nozzle, s within a third of dx) must lie inside the
tank and outside every obstacle, at least a quarter spacing from their faces (so a nozzle may sit on a wall or an
obstacle's face, pointing away, as a fluid block may touch them), outside every fluid block and outside every sink
(it would be removed as it appears); from mesh obstacles and fluid meshes it keeps half a spacing (the checks of
``warpsph.geometry.placement``). Every fluid block's particles must lie outside every sink. ``add_emitter`` and
``add_sink`` check against what the scene holds when they are called; the build checks everything again against the
whole scene, so the order of the ``add_`` calls does not matter.
"""

from __future__ import annotations

import numpy as np

from ..geometry import placement as mesh_placement
from .emitters import layer


def first_layer_points(emitter, dim: int, spacing: float) -> np.ndarray:
    """(count, 3) m: where the first layer's particles appear (s/2 along the normal from the nozzle's lattice)."""
    lay = layer(emitter, dim, spacing)
    n = np.zeros(3)
    n[:dim] = emitter.normal
    return lay.points + 0.5 * lay.spacing * n


def _inside(points: np.ndarray, lower, upper, dim: int, grow: float) -> np.ndarray:
    """Whether each point ((P, 3) m) lies strictly inside the box [lower - grow, upper + grow] on the first dim axes."""
    inside = np.ones(len(points), dtype=bool)
    for a in range(dim):
        inside &= (points[:, a] > lower[a] - grow) & (points[:, a] < upper[a] + grow)
    return inside


def check_emitter(scene, emitter, caller: str = "add_emitter") -> None:
    """ValueError naming the emitter's parameters if its first layer is misplaced in ``scene`` (module docstring)."""
    dim, dx = scene.dim, scene.spacing
    pts = first_layer_points(emitter, dim, dx)
    where = f"the emitter at center = {emitter.center} (normal {tuple(round(v, 6) for v in emitter.normal)}, size " \
            f"{emitter.size:g} m)"
    tol = 1e-9 * max(1.0, float(np.max(np.abs(pts))))
    margin = 0.25 * dx - tol  # from solid faces
    if scene.tank is not None:
        outside = ~_inside(pts, scene.tank.lower, scene.tank.upper, dim, -margin)
        if outside.any():
            p = pts[np.argmax(outside), :dim]
            raise ValueError(f"{caller}: {where} places particles outside the tank [{scene.tank.lower}, "
                             f"{scene.tank.upper}] or closer than spacing/4 to its walls (e.g. at {tuple(p)}); move "
                             f"center inside or make size smaller")
    for ob in scene.obstacles:
        if _inside(pts, ob.lower, ob.upper, dim, margin).any():
            raise ValueError(f"{caller}: {where} places particles inside the obstacle [{ob.lower}, {ob.upper}] or "
                             f"closer than spacing/4 to it; move center out of it (a nozzle on an obstacle's face sits "
                             f"on the face, its normal pointing away)")
    if getattr(scene, "mesh_obstacles", ()) or getattr(scene, "fluid_meshes", ()):  # their surfaces' distances
        mesh_placement.check_fluid_clear_of_solids(scene, pts, f"the first layer of {where}", caller, boxes=False)
        mesh_placement.check_fluid_clear_of_fluid_meshes(scene, pts, f"the first layer of {where}", caller)
    for block in scene.fluid_blocks:
        if _inside(pts, block.lower, block.upper, dim, -tol).any():
            raise ValueError(f"{caller}: {where} places particles inside the fluid block [{block.lower}, "
                             f"{block.upper}]; they would overlap its particles")
    for sink in scene.sinks:
        if _inside(pts, sink.lower, sink.upper, dim, tol).any():
            raise ValueError(f"{caller}: {where} places particles inside the sink [{sink.lower}, {sink.upper}], which "
                             f"would remove them as they appear")


def check_sink(scene, sink, caller: str = "add_sink") -> None:
    """ValueError if ``sink`` misses the tank's interior or holds particles of a fluid block."""
    dim = scene.dim
    if scene.tank is not None:
        lo, hi = scene.tank.lower, scene.tank.upper
        if not all(sink.lower[a] < hi[a] and sink.upper[a] > lo[a] for a in range(dim)):
            raise ValueError(f"{caller}: the sink [lower, upper] = [{sink.lower}, {sink.upper}] does not reach into "
                             f"the tank [{lo}, {hi}]; no fluid would enter it")
    for block in scene.fluid_blocks:
        pts = scene._block_positions(block)
        if _inside(pts, sink.lower, sink.upper, dim, 1e-9 * max(1.0, float(np.max(np.abs(pts))))).any():
            raise ValueError(f"{caller}: the sink [{sink.lower}, {sink.upper}] holds particles of the fluid block "
                             f"[{block.lower}, {block.upper}], which would be removed at once; make them apart")


def check_flow(scene, caller: str = "build") -> None:
    """Every emitter and sink of ``scene`` against the whole scene."""
    for sink in scene.sinks:
        check_sink(scene, sink, caller)
    for emitter in scene.emitters:
        check_emitter(scene, emitter, caller)
