"""Simulation.obstacle_forces: the reaction of the fluid-wall pair forces, per solid, split in pressure and viscous
parts, with torques about a chosen point."""

import numpy as np
import pytest

import warpsph as ws
from warpsph import motion
from warpsph.validation import buoyancy


def _stirred(solver="wcsph"):
    """A 2D tank with a resting box on the floor and a spinning paddle, after a few substeps (the fluid moves)."""
    scene = ws.Scene(dim=2, spacing=0.01, kinematic_viscosity=1e-3)
    scene.add_tank((0.0, 0.0), (0.3, 0.3))
    scene.add_obstacle_box((0.25, 0.0), (0.3, 0.05))
    scene.add_obstacle_box((0.07, 0.13), (0.23, 0.17), motion=motion.Rotation("z", 8.0, (0.15, 0.15)))
    for lo, hi in buoyancy.blocks_around((0.0, 0.0), (0.25, 0.25), (0.07, 0.13), (0.23, 0.17)):
        scene.add_fluid_block(lo, hi)
    scene.add_fluid_block((0.25, 0.05), (0.3, 0.25))  # over the resting box
    sim = scene.build(device="cpu", solver=solver)
    for _ in range(20):
        sim.substep()
    return sim


def test_forces_balance_the_momentum_the_fluid_receives():
    """WCSPH: sum over all solids of what the fluid exerts = -sum_i m_i (a_i - g), with a_i the solver's accelerations
    at the same state (the fluid-fluid pairs cancel): Newton's third law, to float32 rounding of the sums."""
    sim = _stirred()
    forces = sim.obstacle_forces()
    assert [f.name for f in forces] == ["obstacle_0", "obstacle_1", "tank"]
    assert [f.index for f in forces] == [0, 1, -1]
    total = sum(f.force for f in forces)
    a = sim.solver.accelerations.numpy().astype(np.float64)
    m = sim.state.masses.numpy().astype(np.float64)
    g = np.array([0.0, -9.81, 0.0])
    received = (m[:, None] * (a - g)).sum(0)  # what the walls gave the fluid
    weight = m.sum() * 9.81
    np.testing.assert_allclose(total, -received, atol=2e-5 * weight)
    for f in forces:
        np.testing.assert_allclose(f.force, f.pressure_force + f.viscous_force)
        np.testing.assert_allclose(f.torque, f.pressure_torque + f.viscous_torque)
    paddle = forces[1]
    assert np.linalg.norm(paddle.viscous_force) > 0.0  # the viscous part is there, and the paddle is resisted
    assert paddle.torque[2] < 0.0  # against its counter-clockwise turn


def test_torque_about_another_point_moves_by_the_lever():
    """torque about p = torque about the centre c + (c - p) x F, for every solid (one point for all, or one each)."""
    sim = _stirred()
    at_centres = sim.obstacle_forces()
    p = np.array([0.05, 0.28])
    about_p = sim.obstacle_forces(about=p)
    for c, q in zip(at_centres, about_p):
        np.testing.assert_allclose(q.about[:2], p)
        lever = np.cross(c.about - q.about, c.force)
        np.testing.assert_allclose(q.torque, c.torque + lever, rtol=1e-5, atol=1e-9)
    each = sim.obstacle_forces(about=[(0.0, 0.0), (0.1, 0.1), (0.2, 0.2)])
    np.testing.assert_allclose(each[1].about, (0.1, 0.1, 0.0))
    np.testing.assert_allclose(each[1].force, at_centres[1].force)
    # the default centre follows the paddle's motion (its centre is on the axis: it stays)
    np.testing.assert_allclose(at_centres[1].about, (0.15, 0.15, 0.0), atol=1e-12)


@pytest.mark.parametrize("about", [(1.0, 2.0, 3.0, 4.0), (np.nan, 0.0), [(0.0, 0.0)] * 2, "centre"])
def test_bad_about_is_refused(about):
    sim = _stirred()
    with pytest.raises(ValueError, match="about"):
        sim.obstacle_forces(about=about)


@pytest.mark.parametrize("solver, tolerance", [("wcsph", 0.005), ("dfsph", 0.05)])
def test_submerged_box_feels_the_weight_of_the_displaced_fluid(solver, tolerance):
    """A box held in water at rest (the buoyancy case at a/10): the vertical force is the weight of the fluid it
    displaces at the fluid's mass per lattice cell, rho_f g V (WCSPH to 0.5 %; DFSPH's per-step pressure carries
    solver noise, 5 % over 20 substeps), and rho_f is rho0 (WCSPH: up to its hydrostatic compression, under 1 %);
    the walls together carry the fluid's weight."""
    scene, lo, hi = buoyancy.make_scene(2, buoyancy.SIDE / 10)
    sim = scene.build(device="cpu", solver=solver)
    buoyancy.hydrostatic_start(sim, buoyancy.DEPTH)
    sim.advance(0.1)
    samples = []
    for _ in range(20):
        sim.substep()
        samples.append(sim.obstacle_forces())
    box = np.mean([s[0].force for s in samples], axis=0)
    tank = np.mean([s[1].force for s in samples], axis=0)
    m = sim.state.masses.numpy().astype(np.float64)
    rho_f = m.mean() / sim.model.spacing**2
    volume = np.prod(np.asarray(hi) - np.asarray(lo))
    assert rho_f == pytest.approx(sim.model.rest_density, rel=0.01)
    assert box[1] == pytest.approx(rho_f * 9.81 * volume, rel=tolerance)
    assert abs(box[0]) < 0.01 * box[1]
    assert box[1] + tank[1] == pytest.approx(-m.sum() * 9.81, rel=tolerance)


def test_dfsph_walls_carry_the_fluid_weight_with_both_solves_pressure(device):
    """DFSPH's wall force counts the impulse of both pressure solves: averaged over 40 substeps, each weighted by its
    dt, the walls' forces carry the fluid's weight to 0.1 % (the density solve's share alone: 0.19 %)."""
    scene, _, _ = buoyancy.make_scene(2, buoyancy.SIDE / 10)
    sim = scene.build(device=device, solver="dfsph")
    buoyancy.hydrostatic_start(sim, buoyancy.DEPTH)
    sim.advance(0.1)
    totals, steps = [], []
    for _ in range(40):
        start = sim.time
        sim.substep()
        steps.append(sim.time - start)
        totals.append(sum(f.force for f in sim.obstacle_forces()))
    average = np.asarray(steps) @ np.asarray(totals) / np.sum(steps)
    weight = sim.state.masses.numpy().astype(np.float64).sum() * 9.81
    assert abs(average[1] / weight + 1.0) < 1e-3


def test_a_moving_tank_reports_its_force():
    """A tank accelerating sideways pushes its fluid: the fluid pushes back on the tank, against the acceleration."""
    scene = ws.Scene(dim=2, spacing=0.01)
    # x = A cos(omega t) - A: starts at rest where it was added, accelerating towards -x
    shake = motion.Oscillation("x", 0.01, 2.0, phase=np.pi / 2) + motion.Keyframes([0.0], [[-0.01, 0.0]])
    scene.add_tank((0.0, 0.0), (0.2, 0.2), motion=shake)
    scene.add_fluid_block((0.0, 0.0), (0.2, 0.1))
    sim = scene.build(device="cpu")
    for _ in range(30):
        sim.substep()
    (tank,) = sim.obstacle_forces()
    pose = sim.scene.tank.motion.pose(sim.time)
    assert tank.name == "tank" and tank.index == -1
    assert np.sign(tank.force[0]) == -np.sign(pose.acceleration[0])
