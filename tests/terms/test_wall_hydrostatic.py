"""The walls' hydrostatic increment of DFSPH's mirrored wall pressure (``wall_hydrostatic_pressure``,
warpsph.terms.wall_hydrostatic): on fluid at rest beside a wall, faded out with the fluid's speed."""

import numpy as np
import pytest

import warpsph as ws
from warpsph.terms.wall_hydrostatic import REST_SPEED_FACTOR

G = 9.81
DX = 0.005  # m; h = 2 dx


def floor_accelerations(speed, **numerics):
    """The non-pressure accelerations (m/s^2, id order) of the first step of a 2D tank (0.1 m wide, water 0.03 m
    deep) whose water moves at ``speed`` (m/s) along the floor, and the mask of the floor row
    in the middle third of the tank (away from the side walls)."""
    scene = ws.Scene(dim=2, spacing=DX, gravity=(0.0, -G))
    scene.add_tank(lower=(0.0, 0.0), upper=(0.1, 0.06))
    scene.add_fluid_block(lower=(0.0, 0.0), upper=(0.1, 0.03), velocity=(speed, 0.0))
    sim = scene.build(device="cpu", solver="dfsph", **numerics)
    x = sim.positions()
    order = np.argsort(sim.state.ids.numpy(), kind="stable")
    sim.substep()
    a = sim.solver.accelerations.numpy()[order, :2].astype(np.float64)
    middle = (x[:, 0] > 0.035) & (x[:, 0] < 0.065) & (x[:, 1] < DX)
    return a, middle


@pytest.mark.parametrize("fraction", [0.0, 0.5, 2.0])
def test_the_increment_fades_with_the_fluids_speed(fraction):
    """Against the same step without the increment: at rest it pushes the floor row up (the weight the missing fluid
    below would carry); at half the rest speed u_rest = REST_SPEED_FACTOR sqrt(g h) it is 1 - 0.5^2 = 0.75 of that,
    and above u_rest nothing."""
    u_rest = REST_SPEED_FACTOR * np.sqrt(G * 2.0 * DX)
    with_, middle = floor_accelerations(fraction * u_rest, wall_hydrostatic_pressure=True)
    without, _ = floor_accelerations(fraction * u_rest, wall_hydrostatic_pressure=False)
    at_rest, _ = floor_accelerations(0.0, wall_hydrostatic_pressure=True)
    rest_without, _ = floor_accelerations(0.0, wall_hydrostatic_pressure=False)
    increment = (with_ - without)[middle]
    rest_increment = (at_rest - rest_without)[middle]
    assert np.all(rest_increment[:, 1] > 0.25 * G), rest_increment  # measured: g / 2
    weight = max(1.0 - fraction ** 2, 0.0)
    np.testing.assert_allclose(increment, weight * rest_increment, rtol=1e-3, atol=1e-4 * G)
