"""The scenes the distributed checks step: small 2D and 3D dam breaks and a 2D channel periodic along x."""

from __future__ import annotations

import warpsph as ws

#: simulated time of every equality check, s (tens of substeps)
DURATION = 0.02
SOLVERS = ("wcsph", "dfsph")


def dam_break_2d() -> ws.Scene:
    """200 particles: a 0.1 m x 0.2 m column in a 0.4 m x 0.3 m tank (the slab axis is x)."""
    scene = ws.Scene(dim=2, spacing=0.01, kinematic_viscosity=1e-6)
    scene.add_tank((0.0, 0.0), (0.4, 0.3))
    scene.add_fluid_block((0.0, 0.0), (0.1, 0.2))
    return scene


def dam_break_3d() -> ws.Scene:
    """600 particles: a 0.1 x 0.2 x 0.03 m column in a 0.4 x 0.3 x 0.03 m tank (the slab axis is x)."""
    scene = ws.Scene(dim=3, spacing=0.01, kinematic_viscosity=1e-6)
    scene.add_tank((0.0, 0.0, 0.0), (0.4, 0.3, 0.03))
    scene.add_fluid_block((0.0, 0.0, 0.0), (0.1, 0.2, 0.03))
    return scene


def channel_2d() -> ws.Scene:
    """192 particles filling a channel periodic along x, walls below and above, driven by gravity along x plus a
    shear start, so the particles cross the slab faces along y (the only non-periodic axis)."""
    scene = ws.Scene(dim=2, spacing=0.005, gravity=(2.0, -9.81), kinematic_viscosity=1e-3, periodic=("x",))
    scene.add_tank((0.0, 0.0), (0.08, 0.06))
    scene.add_fluid_block((0.0, 0.0), (0.08, 0.03), velocity=(0.0, 0.3))
    scene.add_fluid_block((0.0, 0.03), (0.08, 0.06), velocity=(0.0, -0.3))
    # without DFSPH's hydrostatic increment of the wall pressure (its default): with it no particle crosses a slab
    # face within the run (CPU, 2 and 4 ranks)
    scene.set_numerics(wall_hydrostatic_pressure=False)
    return scene


CASES = {"dam_break_2d": dam_break_2d, "dam_break_3d": dam_break_3d, "channel_2d": channel_2d}
