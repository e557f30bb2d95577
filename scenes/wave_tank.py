"""A wave tank: a piston wave maker at the left end, a beach at the right.

The piston, a wall 3 spacings thick from the floor to twice the water depth, moves as x = (S/2) sin(2 pi f t)
(``warpsph.motion.Oscillation``) and makes waves of k d = ``kd`` (f from omega^2 = g k tanh(k d)); the beach, a
staircase of obstacle boxes rising at ``slope`` above the still water, takes them apart. Linear theory puts the wave
height at S 2 (cosh 2kd - 1) / (sinh 2kd + 2kd) (``warpsph.validation.wavemaker``). 2D by default, 3D with
``--set dim=3`` (the tank ``width`` deep). The scene runs at h = 3 dx (``set_numerics(support_ratio=3)``: at the
default h = 2 dx the lattice turns the waves' energy into particle noise, docs/moving_boundaries.md); add
``--numerics alpha=0.02 density_diffusion=0`` for waves that keep their height further along the tank. With DFSPH
pass ``--numerics solver=dfsph support_ratio=2 alpha=0`` (at h = 3 dx DFSPH does not keep water at rest, and its
artificial viscosity damps the waves; docs/validation.md#what-still-misses). 1 s takes about 10 s on a 2-core CPU in
2D and 40 s in 3D.
"""

import math

import warpsph as ws


def make_scene(dim: int = 2, depth: float = 0.1, length: float = 2.0, width: float = 0.2, kd: float = 1.0,
               stroke: float = 0.02, slope: float = 0.25, beach_length: float = 0.6,
               spacing: float | None = None) -> ws.Scene:
    """dim: 2 or 3; depth: still water depth d in m; length: the tank's length in m; width: its extent along z in
    3D, m; kd: k d of the waves; stroke: the piston's full excursion S in m; slope: the beach's rise over run;
    beach_length: its length in m; spacing: particle spacing in m (default d/10 in 2D, d/5 in 3D)."""
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3; got {dim!r}")
    dim = int(dim)
    d = float(depth)
    dx = float(spacing) if spacing is not None else (d / 10.0 if dim == 2 else d / 5.0)
    g = 9.81
    k = float(kd) / d
    frequency = math.sqrt(g * k * math.tanh(k * d)) / (2.0 * math.pi)
    amplitude = 0.5 * float(stroke)
    back = 0.03 + amplitude  # the piston's back, clear of the tank's wall at its rearmost
    face = back + 3.0 * dx
    top = 2.5 * d

    def lower(x, y):  # (x, y) in 2D, (x, y, 0) in 3D
        return (x, y) if dim == 2 else (x, y, 0.0)

    def upper(x, y):  # (x, y) in 2D, (x, y, width) in 3D
        return (x, y) if dim == 2 else (x, y, float(width))

    scene = ws.Scene(dim=dim, spacing=dx)
    scene.add_tank(lower(0.0, 0.0), upper(length, top))
    scene.add_obstacle_box(lower(back, 0.0), upper(face, 2.0 * d),
                           motion=ws.motion.Oscillation("x", amplitude, frequency))
    # the beach: columns 2 spacings wide rising at ``slope`` from the floor to 1.3 d
    start = length - float(beach_length)
    step = 2.0 * dx
    columns = int(round((length - start) / step))
    scene.add_fluid_block(lower(face, 0.0), upper(start, d))
    for i in range(columns):
        h = min((i + 1) * step * slope, 1.3 * d)
        x0, x1 = start + i * step, min(start + (i + 1) * step, length)
        scene.add_obstacle_box(lower(x0, 0.0), upper(x1, h))
        if d - h >= dx:  # water over the step
            scene.add_fluid_block(lower(x0, h), upper(x1, d))
    scene.set_numerics(support_ratio=3.0)  # surface waves need h = 3 dx (docs/moving_boundaries.md)
    return scene
