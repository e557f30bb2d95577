"""A tank shaken sideways at the first sloshing mode: the water rocks from wall to wall.

The whole tank (walls and water as one rigid body) moves as x = A sin(omega_1 t) (``warpsph.motion.Oscillation`` on
``add_tank``), omega_1^2 = g k tanh(k d) with k = pi / L, so each period adds to the wave. ``periods`` > 0 stops the
shaking after that many periods and the water sloshes freely (``warpsph.validation.sloshing`` measures that
period). 2D by default, 3D with ``--set dim=3``. The scene runs at h = 3 dx (``set_numerics(support_ratio=3)``: at
the default h = 2 dx the waves decay into particle noise, docs/moving_boundaries.md), which puts the free period
within 2.5 % of linear theory. 1 s takes about 5 s on a 2-core CPU in 2D.
"""

import math

import warpsph as ws
from warpsph.validation.sloshing import first_mode


def make_scene(dim: int = 2, length: float = 0.4, depth: float = 0.1, width: float = 0.2, amplitude: float = 0.005,
               periods: float = 0.0, spacing: float | None = None) -> ws.Scene:
    """dim: 2 or 3; length: the tank's length L in m; depth: the water depth d in m; width: the tank's extent along
    z in 3D, m; amplitude: the shaking's A in m; periods: shake this many periods of the first mode and stop (0:
    forever); spacing: particle spacing in m (default d/10 in 2D, d/6 in 3D)."""
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3; got {dim!r}")
    dim = int(dim)
    L, d = float(length), float(depth)
    dx = float(spacing) if spacing is not None else (d / 10.0 if dim == 2 else d / 6.0)
    omega = first_mode(L, d)
    duration = float(periods) * 2.0 * math.pi / omega if periods else None
    shake = ws.motion.Oscillation("x", float(amplitude), omega / (2.0 * math.pi), duration=duration)
    scene = ws.Scene(dim=dim, spacing=dx)
    if dim == 2:
        scene.add_tank((0.0, 0.0), (L, 2.5 * d), motion=shake)
        scene.add_fluid_block((0.0, 0.0), (L, d))
    else:
        scene.add_tank((0.0, 0.0, 0.0), (L, 2.5 * d, float(width)), motion=shake)
        scene.add_fluid_block((0.0, 0.0, 0.0), (L, d, float(width)))
    scene.set_numerics(support_ratio=3.0)  # surface waves need h = 3 dx (docs/moving_boundaries.md)
    return scene
