"""DFSPH's free-surface pressure (``free_surface_pressure``, warpsph.terms.free_surface): with it and the walls'
hydrostatic pressure a resting tank keeps its lattice; without it the top rows leave it."""

import numpy as np
import pytest

import warpsph as ws

G = 9.81
DX = 0.005  # m
DEPTH = 0.05  # m, water depth H
WIDTH = 0.1  # m
T_END = 1.0  # s


def resting_tank(device, **numerics):
    """A 2D tank of water H = 0.05 m deep and 0.1 m wide at dx = 5 mm (200 particles), DFSPH with the walls'
    hydrostatic pressure, after T_END. Returns (largest displacement in dx, largest speed in m/s, clamped)."""
    scene = ws.Scene(dim=2, spacing=DX, gravity=(0.0, -G))
    scene.add_tank(lower=(0.0, 0.0), upper=(WIDTH, 2.0 * DEPTH))
    scene.add_fluid_block(lower=(0.0, 0.0), upper=(WIDTH, DEPTH))
    sim = scene.build(device=device, solver="dfsph", wall_hydrostatic_pressure=True, **numerics)
    start = sim.positions().astype(np.float64)
    sim.advance_to(T_END)
    moved = np.linalg.norm(sim.positions() - start, axis=1).max() / DX
    return float(moved), float(np.linalg.norm(sim.velocities(), axis=1).max()), sim.clamped_count


def test_resting_tank_keeps_its_lattice_with_the_free_surface_pressure(device):
    """With the option no particle moves 0.1 dx in 1 s and the speed stays below 1 % of sqrt(g H) (measured on the
    CPU: 0.046 dx, 0.27 %). Without it the top row, below rest density and so without pressure, slides into the
    hollows of the row beneath (measured: 1.4 dx in the same second), which the first line checks the test sees."""
    moved_without, _, _ = resting_tank(device, free_surface_pressure=False)
    assert moved_without > 0.5, moved_without
    moved, speed, clamped = resting_tank(device, free_surface_pressure=True)
    assert moved < 0.1, moved
    assert speed < 0.01 * np.sqrt(G * DEPTH), speed
    assert clamped == 0


def test_free_surface_pressure_is_checked():
    with pytest.raises(ValueError, match="free_surface_pressure"):
        ws.Numerics(solver="dfsph", free_surface_pressure="yes").resolve(2, "cpu")


def test_a_checkpoint_from_before_the_option_resumes_without_it(tmp_path, checkpoint_without_field):
    """A file without ``free_surface_pressure`` in its numerics (written before it existed) resumes with it off, the
    form it ran with; a new file keeps the value it was built with."""
    scene = ws.Scene(dim=2, spacing=DX, gravity=(0.0, -G))
    scene.add_tank(lower=(0.0, 0.0), upper=(WIDTH, 2.0 * DEPTH))
    scene.add_fluid_block(lower=(0.0, 0.0), upper=(WIDTH, DEPTH))
    sim = scene.build(device="cpu", solver="dfsph", free_surface_pressure=True)
    sim.advance_to(0.01)
    path = sim.save(tmp_path / "run.npz")
    resumed = ws.Simulation.load(path, device="cpu")
    assert resumed.model.numerics.free_surface_pressure is True
    assert resumed.model.config.term("free_surface_pressure") is not None
    old = ws.Simulation.load(checkpoint_without_field(path, "free_surface_pressure", tmp_path / "old.npz"),
                             device="cpu")
    assert old.model.numerics.free_surface_pressure is False
    assert old.model.config.term("free_surface_pressure") is None
