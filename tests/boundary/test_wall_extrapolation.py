"""The three forms of the wall extrapolation (warpsph.boundary.extrapolation): the gather over the wall particles
and the fixed-point scatter give the scatter's wall pressures and no-slip velocities, and runs repeat bitwise on
every device (on CUDA that is what the gather, the fixed-point scatter and the fixed-point DFSPH residual are
for)."""

import dataclasses

import numpy as np
import pytest
import warp as wp

import warpsph as ws
from warpsph.boundary.extrapolation import WallExtrapolation, fixed_point_scales
from warpsph.validation import poiseuille

#: wall pressures of the two forms agree to this fraction of the largest wall pressure (float32 sums of ~50 terms
#: in another order; a missing term, e.g. the hydrostatic g . x_kf part, is rho0 g dx / p_max ~ 5 % here)
PRESSURE_RTOL = 1.0e-5

#: fluid particles a wall particle's sums take shares from, at most (h = 2 dx: about 33 lattice sites in 3D)
PAIRS = 64


def dam_break(dim, **numerics):
    """A column of 8 x 16 (x 4) particles, dx = 1.25 cm, with viscosity, so that both wall sums are live."""
    dx = 0.0125
    scene = ws.Scene(dim=dim, spacing=dx, kinematic_viscosity=1.0e-3)
    depth = (4 * dx,) if dim == 3 else ()
    scene.add_tank((0.0, 0.0) + (0.0,) * (dim - 2), (0.4, 0.3) + depth)
    scene.add_fluid_block((0.0, 0.0) + (0.0,) * (dim - 2), (0.1, 0.2) + depth)
    return scene, numerics


def channel(**numerics):
    """The Poiseuille channel, periodic along x: the walls near the periodic faces see fluid only through images."""
    return poiseuille.make_scene(10), {"alpha": 0.0, "c0": poiseuille.speed_of_sound(poiseuille.steady_max_speed()),
                                       **numerics}


CASES = {
    "wcsph-2d": lambda: dam_break(2),
    "wcsph-2d-grid": lambda: dam_break(2, neighbour_list=False),
    "wcsph-3d": lambda: dam_break(3),
    "wcsph-periodic": lambda: channel(),
    "dfsph-2d": lambda: dam_break(2, solver="dfsph"),
    "dfsph-periodic": lambda: channel(solver="dfsph"),
}


def wall_values(sim, form, repeats=1):
    """The wall pressures (Pa, (Nb,); None for DFSPH) and velocities (m/s, (Nb, 3)) that ``form`` computes from the
    simulation's current state, on the grid and neighbour list that the solver's density phase builds there;
    ``repeats`` launches, which must give the same bits."""
    solver, m, state = sim.solver, sim.model, sim.state
    cfg = dataclasses.replace(m.config, wall_gather=form == "gather", wall_fixed_point=form == "fixed_point")
    wcsph = isinstance(solver, ws.WCSPHSolver)
    solver.compute_density(state)
    nb = m.boundary_count
    sums = (wp.zeros(nb, dtype=wp.float32, device=m.device), wp.zeros(nb, dtype=wp.float32, device=m.device),
            wp.zeros(nb, dtype=wp.vec3, device=m.device))
    walls = WallExtrapolation(cfg, nb, m.device, pressures=wcsph, reference=m.wall_sum_reference)
    assert walls.gather == (form == "gather") and walls.fixed_point == (form == "fixed_point")
    results = []
    for _ in range(repeats):  # the fixed-point form zeroes its sums after reading them: a repeat gives the same
        pressures = wp.zeros(nb, dtype=wp.float32, device=m.device)
        velocities = wp.zeros(nb, dtype=wp.vec3, device=m.device)
        walls.launch(solver.search.loop_args, solver.neighbours, state.positions, state.densities, state.pressures,
                     state.velocities, m.coefficients.gravity, sums, pressures, velocities)
        results.append(((pressures.numpy() if wcsph else None), velocities.numpy()))
    for p, v in results[1:]:
        np.testing.assert_array_equal(v, results[0][1])
        if wcsph:
            np.testing.assert_array_equal(p, results[0][0])
    return results[0]


def shepard_weights(sim):
    """sum_f W_kf of every wall particle (1/m^dim, (Nb,)), by the float scatter, at the current state."""
    solver, m, state = sim.solver, sim.model, sim.state
    cfg = dataclasses.replace(m.config, wall_gather=False, wall_fixed_point=False)
    nb = m.boundary_count
    sums = (wp.zeros(nb, dtype=wp.float32, device=m.device), wp.zeros(nb, dtype=wp.float32, device=m.device),
            wp.zeros(nb, dtype=wp.vec3, device=m.device))
    walls = WallExtrapolation(cfg, nb, m.device, pressures=isinstance(solver, ws.WCSPHSolver))
    walls.launch(solver.search.loop_args, solver.neighbours, state.positions, state.densities, state.pressures,
                 state.velocities, m.coefficients.gravity, sums, wp.zeros(nb, dtype=wp.float32, device=m.device),
                 wp.zeros(nb, dtype=wp.vec3, device=m.device))
    return sums[0].numpy()


@pytest.mark.parametrize("case", list(CASES))
def test_gather_and_fixed_point_give_the_scatters_wall_values(device, case):
    """From one state (0.03 s into the run, so the fluid moves along the walls): the gather's and the fixed-point
    scatter's wall pressures (WCSPH) and no-slip velocities are the scatter's to float32 rounding, on the same grid
    and list, and a second launch gives the same bits (the fixed-point sums start from zero again); the walls carry
    real values (pressure, a live mirrored velocity)."""
    scene, numerics = CASES[case]()
    sim = scene.build(device=device, **numerics)
    if case.endswith("periodic"):  # start the channel flowing, unevenly along x: a wall particle that missed the
        # fluid's images across the periodic face would then average another velocity
        v = sim.state.velocities.numpy()
        x, y = sim.state.positions.numpy()[:, 0], sim.state.positions.numpy()[:, 1]
        # (peak 1.5 x the steady centre speed: within the speed the channel's c0 was chosen for)
        v[:, 0] = (4.0 * poiseuille.steady_max_speed() * y * (poiseuille.CHANNEL_WIDTH - y)
                   / poiseuille.CHANNEL_WIDTH ** 2 * (1.0 + 0.5 * np.sin(2.0 * np.pi * x / poiseuille.PERIODIC_LENGTH)))
        sim.state.velocities.assign(v)
    sim.advance_to(0.03)
    p_s, v_s = wall_values(sim, "scatter")
    speed = np.abs(v_s).max()
    assert speed > 0.05 * np.abs(sim.velocities()).max()  # the mirrored velocity is live
    if p_s is not None:
        assert p_s.max() > (0.0 if case.endswith("periodic") else 100.0)  # Pa: the walls hold the column up
    # the fixed-point form's own rounding: each of at most PAIRS shares of the sums is off by up to half a step
    # (FixedPointScales), which the Shepard quotient divides by the wall particle's weight; a wall particle whose
    # only fluid lies at the support's edge (lattice pairs at h less one float32 ulp) has a weight below one step
    # and reads 0, where the float forms divide two vanishing sums (its pair force, ~ grad W there, is nil)
    weight = shepard_weights(sim).astype(np.float64)
    scales = fixed_point_scales(*sim.model.wall_sum_reference)
    with np.errstate(divide="ignore"):
        share_error = 0.5 * PAIRS / weight
    for form in ("gather", "fixed_point"):
        p_g, v_g = wall_values(sim, form, repeats=2)
        fixed = form == "fixed_point"
        if p_s is not None:
            tolerance = PRESSURE_RTOL * p_s.max()
            bound = share_error * (1.0 / scales.pressure + np.abs(p_s) / scales.weight) if fixed else 0.0
            assert np.all(np.abs(p_g - p_s) <= tolerance + bound)
            if fixed:  # the bound is no wider than float32's tolerance for most wall particles next to the fluid
                assert (bound <= tolerance).sum() >= max(4, 0.5 * (weight > 0).sum())
        tolerance = 1.0e-5 * speed
        bound = (share_error * (1.0 / scales.velocity + np.abs(v_s).max(axis=1) / scales.weight))[:, None] if fixed \
            else 0.0
        assert np.all(np.abs(v_g - v_s) <= tolerance + bound)
        if fixed:
            assert (bound[:, 0] <= tolerance).sum() >= max(4, 0.5 * (weight > 0).sum())


@pytest.mark.parametrize("wall_sums", [None, "gather", "fixed_point"])
@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_runs_repeat_bitwise(device, solver, wall_sums):
    """The same run twice on one device gives the same bits, with the device's default wall sums (on CUDA the
    fixed-point scatter: float atomics would add in a varying order), the gather and the fixed-point scatter;
    DFSPH's residual is in fixed point."""
    runs = []
    for _ in range(2):
        scene, numerics = dam_break(2, solver=solver, wall_sums=wall_sums)
        sim = scene.build(device=device, **numerics)
        sim.advance_to(0.1)
        runs.append(sim)
    a, b = runs
    assert a.substeps == b.substeps and a.substeps > 10
    np.testing.assert_array_equal(a.positions(), b.positions())
    np.testing.assert_array_equal(a.velocities(), b.velocities())
    np.testing.assert_array_equal(a.pressures(), b.pressures())
    if solver == "dfsph":
        assert a.solver_iterations() == b.solver_iterations()


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_defaults_by_device(device, solver):
    """What Scene.build and Simulation pick per device (docs/performance.md#measured-decisions): the neighbour list
    everywhere; on CUDA the fixed-point wall scatter and frame graphs, on the CPU the scatter and plain launches."""
    scene, _ = dam_break(2)
    sim = scene.build(device=device, solver=solver)
    cuda = wp.get_device(device).is_cuda
    assert sim.model.config.neighbour_list and sim.model.numerics.neighbour_list is True
    assert sim.model.numerics.wall_sums == ("fixed_point" if cuda else "scatter")
    assert sim.model.config.wall_fixed_point == cuda and not sim.model.config.wall_gather
    assert sim.frame_graphs == cuda


def test_wall_sums_default_by_device_and_bad_value():
    scene, _ = dam_break(2)
    assert scene.build(device="cpu").model.numerics.wall_sums == "scatter"
    assert not scene.build(device="cpu").model.config.wall_gather
    assert scene.build(device="cpu", wall_sums="gather").model.config.wall_gather
    assert scene.build(device="cpu", wall_sums="fixed_point").model.config.wall_fixed_point
    with pytest.raises(ValueError, match="wall_sums must be one of 'gather', 'scatter', 'fixed_point' or None"):
        scene.build(device="cpu", wall_sums="atomic")


def test_checkpoint_from_before_wall_sums_resumes_with_the_scatter(tmp_path, checkpoint_without_field):
    """A file whose numerics lack the wall_sums field resumes with the scatter, the wall sums it was run with."""
    scene, _ = dam_break(2)
    sim = scene.build(device="cpu", wall_sums="scatter")
    sim.advance_to(0.02)
    path = sim.save(tmp_path / "new.npz")
    resumed = ws.Simulation.load(checkpoint_without_field(path, "wall_sums", tmp_path / "old.npz"), device="cpu")
    assert resumed.model.numerics.wall_sums == "scatter" and not resumed.model.config.wall_gather
    sim.advance_to(0.04)
    resumed.advance_to(0.04)
    np.testing.assert_array_equal(sim.positions(), resumed.positions())
