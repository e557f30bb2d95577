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
    """128 particles in a channel periodic along x, walls below and above, driven by gravity along x, its two
    layers sheared against each other along x and thrown upwards together at 0.3 m/s (5 mm, one dx, in the checks'
    0.02 s), so the particles cross the slab faces along y (the only non-periodic axis) with either solver (an
    incompressible solver stops colliding layers within a step, so the whole column rises)."""
    scene = ws.Scene(dim=2, spacing=0.005, gravity=(2.0, -9.81), kinematic_viscosity=1e-3, periodic=("x",))
    scene.add_tank((0.0, 0.0), (0.08, 0.06))
    scene.add_fluid_block((0.0, 0.0), (0.08, 0.02), velocity=(0.1, 0.3))
    scene.add_fluid_block((0.0, 0.02), (0.08, 0.04), velocity=(-0.1, 0.3))
    return scene


def sheared_channel_2d() -> ws.Scene:
    """256 particles, 16 rows in a channel periodic along x, each row moving along x SHEAR_STEP faster than the one
    below: the whole fluid's velocities spread over 15 SHEAR_STEP (0.038 m/s), more than twice the rest speed 0.04
    sqrt(|g| h) (0.025 m/s), but the 8 rows one rank of four sees (its 4 and 2 of ghosts on either side) over at most
    7 SHEAR_STEP (0.018 m/s): the fluid moves, while each rank's particles alone would count as at rest."""
    scene = ws.Scene(dim=2, spacing=0.005, kinematic_viscosity=1e-6, periodic=("x",))
    scene.add_tank((0.0, 0.0), (0.08, 0.1))
    for row in range(16):
        scene.add_fluid_block((0.0, 0.005 * row), (0.08, 0.005 * (row + 1)), velocity=(SHEAR_STEP * row, 0.0))
    return scene


#: the velocity step between neighbouring rows of ``sheared_channel_2d``, m/s
SHEAR_STEP = 0.0025

CASES = {"dam_break_2d": dam_break_2d, "dam_break_3d": dam_break_3d, "channel_2d": channel_2d}
