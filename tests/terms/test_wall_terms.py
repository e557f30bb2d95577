"""The default numerics of docs/physics.md (walls, density diffusion): density diffusion per density method, and
the switch that keeps the artificial viscosity off the wall particles."""

import numpy as np
import pytest

import warpsph as ws
from warpsph.options import DEFAULT_DENSITY_DIFFUSION, Numerics


def test_density_diffusion_default_follows_the_density_method():
    assert Numerics().validated(3).density_diffusion == DEFAULT_DENSITY_DIFFUSION == 0.1  # continuity (WCSPH)
    assert Numerics(density="summation").validated(2).density_diffusion == 0.0
    assert Numerics(solver="dfsph").validated(3).density_diffusion == 0.0
    assert Numerics(density_diffusion=0.0).validated(2).density_diffusion == 0.0  # explicit values are kept
    assert Numerics(density_diffusion=0.3).validated(2).density_diffusion == 0.3
    with pytest.raises(ValueError, match="density_diffusion"):
        Numerics(density="summation", density_diffusion=0.1).validated(2)


def test_wall_artificial_viscosity_must_be_a_bool():
    with pytest.raises(ValueError, match="wall_artificial_viscosity"):
        Numerics(wall_artificial_viscosity=1).validated(2)


def sliding_particle(device, **numerics):
    """One particle sliding along the floor of a 2D tank at 1 m/s, dx/2 above the floor's surface (no fluid
    neighbour, no gravity, no physical viscosity), after 0.002 s (CFL substeps); returns (velocity, model config)."""
    dx = 0.01
    scene = ws.Scene(dim=2, spacing=dx, gravity=(0.0, 0.0))
    scene.add_tank(lower=(0.0, 0.0), upper=(0.2, 0.1))
    scene.add_fluid_block(lower=(0.1, 0.0), upper=(0.1 + dx, dx), velocity=(1.0, 0.0))
    sim = scene.build(device=device, c0=10.0, reorder_every=0, **numerics)
    sim.advance(0.002)
    return sim.velocities()[0].astype(np.float64), sim.model.config


def test_wall_artificial_viscosity_off_removes_only_the_wall_term(device):
    """Alone next to a wall, a particle feels the artificial viscosity only through the wall particles: with the
    wall term off it must move exactly as with alpha = 0; with it on, the floor brakes its tangential speed."""
    v_on, cfg_on = sliding_particle(device, alpha=0.1, wall_artificial_viscosity=True)
    v_off, cfg_off = sliding_particle(device, alpha=0.1, wall_artificial_viscosity=False)
    v_none, cfg_none = sliding_particle(device, alpha=0.0)
    assert cfg_on.term("artificial_viscosity").walls == "full"
    assert cfg_off.term("artificial_viscosity").walls == "none"
    assert cfg_none.term("artificial_viscosity") is None  # alpha = 0 compiles the whole term out
    np.testing.assert_array_equal(v_off, v_none)
    assert v_on[0] < v_none[0] - 1e-4, (v_on, v_none)  # braked by the wall term


def test_wall_normals_point_into_the_fluid():
    """Tank wall particles' normals point into the tank (edges/corners: the normalised sum of their faces), an
    obstacle box's out of it (not into the floor it stands on: its bottom row's normals point up or sideways,
    hence the box centre below the floor in the last check); every normal is a unit vector and follows its particle through the cell sort."""
    scene = ws.Scene(dim=3, spacing=0.1, gravity=(0.0, 0.0, -9.81))
    scene.add_tank(lower=(0.0, 0.0, 0.0), upper=(1.0, 0.6, 0.6))
    scene.add_fluid_block(lower=(0.0, 0.0, 0.0), upper=(0.3, 0.6, 0.3))
    scene.add_obstacle_box(lower=(0.4, 0.1, 0.0), upper=(0.8, 0.5, 0.3))
    model = scene.build(device="cpu").model
    x = model.boundary_positions.numpy().astype(np.float64)
    n = model.boundary_normals.numpy().astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-6)
    in_tank = np.all((x > 0.0) & (x < (1.0, 0.6, 0.6)), axis=1)  # obstacle particles
    floor = ~in_tank & (x[:, 2] < 0.0) & np.all((x[:, :2] > 0.0) & (x[:, :2] < (1.0, 0.6)), axis=1)
    np.testing.assert_allclose(n[floor], np.tile([0.0, 0.0, 1.0], (floor.sum(), 1)), atol=1e-6)
    corner = (x[:, 0] < 0.0) & (x[:, 1] < 0.0) & (x[:, 2] < 0.0)
    np.testing.assert_allclose(n[corner], np.tile(np.full(3, 3 ** -0.5), (corner.sum(), 1)), atol=1e-6)
    top_of_box = in_tank & (x[:, 2] > 0.2) & (np.abs(x[:, 0] - 0.6) < 0.06) & (np.abs(x[:, 1] - 0.3) < 0.06)
    assert top_of_box.sum() > 0
    np.testing.assert_allclose(n[top_of_box], np.tile([0.0, 0.0, 1.0], (top_of_box.sum(), 1)), atol=1e-6)
    # every tank wall particle's normal points towards the tank's interior, every obstacle's away from the box
    centre_tank, centre_box = np.array([0.5, 0.3, 0.3]), np.array([0.6, 0.3, -0.3])
    assert np.all(np.einsum("ij,ij->i", n[~in_tank], centre_tank - x[~in_tank]) > 0.0)
    assert np.all(np.einsum("ij,ij->i", n[in_tank], x[in_tank] - centre_box) > 0.0)


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_wall_artificial_viscosity_normal_only_resists_motion_into_the_wall(device, solver):
    """With wall_artificial_viscosity="normal" a particle sliding parallel to the floor feels no artificial
    viscosity from it (it moves exactly as with the wall term off), while one moving into the floor is braked
    by it (slower than with the term off), as with the full term. Both solvers compile the same wall term (terms/viscosity.py)."""
    v_normal, cfg = sliding_particle(device, solver=solver, alpha=0.1, wall_artificial_viscosity="normal")
    v_off, _ = sliding_particle(device, solver=solver, alpha=0.1, wall_artificial_viscosity=False)
    assert cfg.term("artificial_viscosity").walls == "normal"
    np.testing.assert_array_equal(v_normal, v_off)

    def falling(**numerics):
        dx = 0.01
        scene = ws.Scene(dim=2, spacing=dx, gravity=(0.0, 0.0))
        scene.add_tank(lower=(0.0, 0.0), upper=(0.2, 0.1))
        scene.add_fluid_block(lower=(0.1, 0.5 * dx), upper=(0.1 + dx, 1.5 * dx), velocity=(0.3, -0.3))
        # the impact term (DFSPH's default) would stop the approach whatever the viscosity: off, to see the latter,
        # and so DFSPH's free-surface pressure, which holds every deficient particle as the impact term does
        if solver == "dfsph":
            numerics["free_surface_pressure"] = False
        sim = scene.build(device=device, solver=solver, c0=10.0, reorder_every=0, wall_impact_pressure=False,
                          **numerics)
        sim.advance(0.002)
        return sim.velocities()[0].astype(np.float64)

    w_normal = falling(alpha=0.1, wall_artificial_viscosity="normal")
    w_off = falling(alpha=0.1, wall_artificial_viscosity=False)
    w_full = falling(alpha=0.1, wall_artificial_viscosity=True)
    assert w_normal[1] > w_off[1] + 1e-4, (w_normal, w_off)  # the normal speed is braked
    # the pair force acts along x_ik, so wall particles off to the side give a small tangential part even with the
    # normal velocity alone (measured ~0.12 of the full term's tangential braking, and of the opposite sign)
    assert abs(w_normal[0] - w_off[0]) < 0.25 * abs(w_full[0] - w_off[0]), (w_normal, w_off, w_full)


def test_default_wcsph_walls_exert_no_tangential_friction(device):
    """WCSPH's default walls: a particle sliding along the floor moves exactly as with the wall term off (neither
    the normal-only artificial viscosity nor the impact term acts along a wall), while DFSPH's default, the full
    term, brakes it."""
    v_default, cfg = sliding_particle(device, alpha=0.1)
    v_off, _ = sliding_particle(device, alpha=0.1, wall_artificial_viscosity=False, wall_impact_pressure=False)
    assert cfg.term("artificial_viscosity").walls == "normal" and cfg.wall_impact_pressure
    np.testing.assert_array_equal(v_default, v_off)
    v_dfsph, cfg_dfsph = sliding_particle(device, solver="dfsph", alpha=0.1)
    v_dfsph_off, _ = sliding_particle(device, solver="dfsph", alpha=0.1, wall_artificial_viscosity=False)
    assert cfg_dfsph.term("artificial_viscosity").walls == "full"
    assert v_dfsph[0] < v_dfsph_off[0] - 1e-4, (v_dfsph, v_dfsph_off)


def test_wall_artificial_viscosity_choices():
    """Defaults by solver (docs/physics.md#walls): WCSPH's walls have no numerical tangential friction, with the
    impact term; DFSPH keeps the full wall term (with "normal" its splashes reach the walls)."""
    wcsph, dfsph = Numerics().validated(3), Numerics(solver="dfsph").validated(3)
    assert wcsph.wall_artificial_viscosity == "normal" and wcsph.wall_impact_pressure is True
    assert dfsph.wall_artificial_viscosity is True and dfsph.wall_impact_pressure is True
    assert Numerics(wall_artificial_viscosity=True).validated(3).wall_artificial_viscosity is True
    for solver in ("wcsph", "dfsph"):
        assert Numerics(solver=solver, wall_artificial_viscosity="normal").validated(3).wall_artificial_viscosity \
            == "normal"
    with pytest.raises(ValueError, match="wall_artificial_viscosity"):
        Numerics(wall_artificial_viscosity="tangential").validated(3)


def approaching_particle(device, velocity, **numerics):
    """One particle dx/2 above the floor of a 2D tank moving with ``velocity`` (m/s), no gravity, after 1 ms;
    returns its velocity (m/s)."""
    dx = 0.01
    scene = ws.Scene(dim=2, spacing=dx, gravity=(0.0, 0.0))
    scene.add_tank(lower=(0.0, 0.0), upper=(0.2, 0.1))
    scene.add_fluid_block(lower=(0.1, 0.0), upper=(0.1 + dx, dx), velocity=velocity)
    sim = scene.build(device=device, c0=10.0, reorder_every=0, **numerics)
    sim.advance(0.001)
    return sim.velocities()[0].astype(np.float64)


def test_wall_impact_pressure_acts_on_approach_only(device):
    """The Riemann impact term (Zhang, Hu & Adams 2017) pushes a particle that approaches the floor harder back (its
    downward speed falls more than without the term), and is exactly zero for a particle sliding along the floor."""
    common = dict(alpha=0.1, wall_artificial_viscosity="normal")
    slide_on = approaching_particle(device, (1.0, 0.0), wall_impact_pressure=True, **common)
    slide_off = approaching_particle(device, (1.0, 0.0), wall_impact_pressure=False, **common)
    np.testing.assert_array_equal(slide_on, slide_off)
    fall_on = approaching_particle(device, (0.0, -3.0), wall_impact_pressure=True, **common)
    fall_off = approaching_particle(device, (0.0, -3.0), wall_impact_pressure=False, **common)
    assert fall_off[1] < -1.0, fall_off  # without the term it is still moving down fast (measured -1.43 m/s)
    assert fall_on[1] > fall_off[1] + 0.5, (fall_on, fall_off)  # braked harder (measured -0.53 m/s)
    assert abs(fall_on[0]) < 1e-3  # symmetric: no sideways kick


def test_wall_impact_pressure_is_checked():
    assert Numerics().validated(2).wall_impact_pressure is True  # WCSPH's default
    assert Numerics(wall_impact_pressure=False).validated(2).wall_impact_pressure is False
    with pytest.raises(ValueError, match="wall_impact_pressure"):
        Numerics(wall_impact_pressure=1).validated(2)
    # DFSPH's default (departure 9 in docs/physics.md#dfsph)
    assert Numerics(solver="dfsph").validated(2).wall_impact_pressure is True
    assert Numerics(solver="dfsph", wall_impact_pressure=False).validated(2).wall_impact_pressure is False


def test_dfsph_wall_impact_pressure_stops_a_deficient_particle(device):
    """DFSPH's counterpart: a lone particle (summation density well below rho0, so the plain solve gives it no
    pressure) falling onto the floor is stopped when its density prediction starts from max(rho_i, rho0) while it
    approaches the wall, and one sliding along the floor is untouched (bitwise). Without the free-surface pressure
    (DFSPH's default), which holds every deficient particle at its density and so stops it as well."""
    common = dict(solver="dfsph", alpha=0.1, wall_artificial_viscosity="normal", free_surface_pressure=False)
    slide_on = approaching_particle(device, (1.0, 0.0), wall_impact_pressure=True, **common)
    slide_off = approaching_particle(device, (1.0, 0.0), wall_impact_pressure=False, **common)
    np.testing.assert_array_equal(slide_on, slide_off)
    fall_on = approaching_particle(device, (0.0, -3.0), wall_impact_pressure=True, **common)
    fall_off = approaching_particle(device, (0.0, -3.0), wall_impact_pressure=False, **common)
    assert fall_off[1] < -2.0, fall_off  # nothing resists the approach but the wall viscosity
    assert fall_on[1] > -0.5, (fall_on, fall_off)  # the approach is removed
    assert abs(fall_on[0]) < 1e-3
