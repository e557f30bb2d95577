"""Every scene file in scenes/ defines make_scene(**params) returning a warpsph.Scene that builds and steps with its
defaults (the contract `warpsph run` relies on)."""

import pathlib

import numpy as np
import pytest

import warpsph as ws
from warpsph.cli.arguments import load_scene_module

SCENES = sorted((pathlib.Path(__file__).resolve().parents[2] / "scenes").glob("*.py"))


@pytest.mark.parametrize("path", SCENES, ids=[p.stem for p in SCENES])
def test_scene_builds_and_steps(path):
    scene = load_scene_module(path).make_scene()  # what `warpsph run` calls
    assert isinstance(scene, ws.Scene)
    sim = scene.build(device="cpu")
    assert sim.fluid_count > 0
    sim.substep()
    assert np.all(np.isfinite(sim.positions())) and sim.clamped_count == 0


DIM_SCENES = [p for p in SCENES if "dim" in load_scene_module(p).make_scene.__code__.co_varnames]


@pytest.mark.parametrize("path", DIM_SCENES, ids=[p.stem for p in DIM_SCENES])
def test_scene_refuses_a_dimension_other_than_2_or_3(path):
    """`--set dim=4` ran the 3D scene and dim=2.5 the 2D one."""
    for bad in (4, 2.5, 1):
        with pytest.raises(ValueError, match="dim must be 2 or 3"):
            load_scene_module(path).make_scene(dim=bad)


def test_particles_inside_an_obstacle_are_counted(tmp_path):
    """The divergence guard counts fluid particles that crossed an obstacle's surface (Simulation.
    obstacle_penetrations: the most at one check); the count survives a checkpoint."""
    scene = ws.Scene(dim=2, spacing=0.01, gravity=(0.0, -9.81))
    scene.add_tank(lower=(0.0, 0.0), upper=(0.3, 0.2))
    scene.add_obstacle_box(lower=(0.2, 0.0), upper=(0.25, 0.05))
    scene.add_fluid_block(lower=(0.0, 0.0), upper=(0.1, 0.1))
    sim = scene.build(device="cpu")
    sim.check_divergence()
    assert sim.obstacle_penetrations == 0
    x = sim.state.positions.numpy()
    x[:3] = [(0.22, 0.02, 0.0), (0.24, 0.04, 0.0), (0.26, 0.02, 0.0)]  # two inside the box, one beside it
    sim.state.positions.assign(x)
    sim.check_divergence()  # not a divergence: counted only
    assert sim.obstacle_penetrations == 2
    x[:3] = [(0.05, 0.05, 0.0)] * 3
    sim.state.positions.assign(x)
    sim.check_divergence()
    assert sim.obstacle_penetrations == 2  # the most at one check
    sim.save(tmp_path / "c.npz")
    assert ws.Simulation.load(tmp_path / "c.npz").obstacle_penetrations == 2


@pytest.mark.parametrize("dim", [2, 3])
def test_resting_layer_without_side_walls(device, dim):
    """scenes/hydrostatic.py with side_walls=False: periodic across, so no wall particle lies beside the water
    (every wall particle is below the floor or above the tank's top), and a resting step keeps the layer in place."""
    module = load_scene_module(SCENES[0].parent / "hydrostatic.py")
    spacing = 0.025
    sim = module.make_scene(dim=dim, width=0.1, height=0.05, spacing=spacing, side_walls=False).build(device=device)
    assert sim.model.config.periodic_axes == ((0,) if dim == 2 else (0, 2))
    walls = sim.model.boundary_positions.numpy()
    assert len(walls) > 0 and np.all((walls[:, 1] < 0.0) | (walls[:, 1] > 0.1))
    start = sim.positions()
    sim.substep()
    assert np.abs(sim.positions() - start).max() < 0.01 * spacing
    with pytest.raises(ValueError, match="side_walls"):
        module.make_scene(side_walls="no")
