"""A square water column dropped from a height onto a shallow pool (2D or 3D): a violent impact for stress tests.

Note: the default speed of sound is 10 x the speed ``Scene.expected_max_speed`` infers from the tallest block's
own height, which ignores the fall; the impact speed sqrt(2 g drop) is larger, so the Mach number at impact is
above 0.1 unless ``c0`` is passed (``impact_speed`` below gives it).
"""

import math

import warpsph as ws


def make_scene(dim: int = 2, width: float = 0.2, pool_depth: float = 0.03, column: float = 0.04,
               drop: float = 0.12, spacing: float = 0.005) -> ws.Scene:
    """dim: 2 or 3; width: tank width (and depth in 3D) in m; pool_depth: water depth in m; column: side of the
    falling square (cube in 3D) in m; drop: gap between the pool surface and the column's bottom in m; spacing in m.
    The column starts at rest above the tank's centre; the tank is tall enough to hold it."""
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3; got {dim!r}")
    dim = int(dim)
    width, pool_depth, column, drop = float(width), float(pool_depth), float(column), float(drop)
    bottom = pool_depth + drop
    height = bottom + column + 2.0 * spacing
    lo_x, hi_x = 0.5 * (width - column), 0.5 * (width + column)
    g = (0.0, -9.81) if dim == 2 else (0.0, -9.81, 0.0)
    scene = ws.Scene(dim=dim, spacing=float(spacing), gravity=g)
    if dim == 2:
        scene.add_tank((0.0, 0.0), (width, height))
        scene.add_fluid_block((0.0, 0.0), (width, pool_depth))
        scene.add_fluid_block((lo_x, bottom), (hi_x, bottom + column))
        return scene
    scene.add_tank((0.0, 0.0, 0.0), (width, height, width))
    scene.add_fluid_block((0.0, 0.0, 0.0), (width, pool_depth, width))
    scene.add_fluid_block((lo_x, bottom, lo_x), (hi_x, bottom + column, hi_x))
    return scene


def impact_speed(drop: float = 0.12, g: float = 9.81) -> float:
    """sqrt(2 g drop) in m/s: the column's speed when it reaches the pool."""
    return math.sqrt(2.0 * g * drop)
