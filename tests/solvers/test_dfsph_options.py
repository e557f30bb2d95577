"""What each DFSPH option changes, observably: the divergence-free solve switched off, the warm start switched off,
the pressure solves' wall term taken once (akinci2012), the divergence solve's tolerance (Bender & Koschier 2017)."""

import numpy as np
import pytest
import warp as wp

import warpsph as ws

G = 9.81
RHO0 = 1000.0


def tank(device="cpu", **numerics):
    """A 2D tank 0.2 m wide holding 0.1 m of water at rest (dx = 1 cm)."""
    s = ws.Scene(dim=2, spacing=0.01)
    s.add_tank((0.0, 0.0), (0.2, 0.2))
    s.add_fluid_block((0.0, 0.0), (0.2, 0.1))
    return s.build(device=device, solver="dfsph", **numerics)


def dam_break(device="cpu", **numerics):
    s = ws.Scene(dim=2, spacing=0.01)
    s.add_tank((0.0, 0.0), (0.4, 0.3))
    s.add_fluid_block((0.0, 0.0), (0.1, 0.2))
    return s.build(device=device, solver="dfsph", **numerics)


def test_without_the_divergence_solve_it_never_iterates():
    """divergence_solve=False leaves only the constant-density solve: no divergence iteration at all (the default
    makes at least divergence_min_iterations = 1 per substep)."""
    runs = {}
    for on in (True, False):
        sim = dam_break(divergence_solve=on)
        sim.advance(0.1)
        runs[on] = (sim.substeps, sim.solver_iterations())
    substeps, stats = runs[True]
    assert stats["divergence_iterations_total"] >= substeps
    substeps, stats = runs[False]
    assert stats["divergence_iterations_total"] == 0 and stats["divergence_error_kg_m3_s"] == 0.0
    assert stats["density_iterations_total"] > 0


def test_the_warm_start_saves_density_iterations():
    """Starting each solve from half the last step's stiffness (Sec. 4.3) converges the resting tank in fewer
    iterations (measured 489 against 821 over 0.1 s)."""
    iterations = {}
    for warm in (True, False):
        sim = tank(warm_start=warm)
        sim.advance(0.1)
        iterations[warm] = sim.solver_iterations()["density_iterations_total"]
    assert iterations[False] > 1.3 * iterations[True], iterations


def test_the_wall_term_taken_once_needs_twice_the_pressure():
    """"mirrored" (the default) counts the wall particles' pressure term twice (p_b = p_i in both halves of the
    symmetric form), "akinci2012" once: the bottom row then needs about twice the pressure to hold the water up.
    With "mirrored" it is the hydrostatic rho0 g (H - y) to 10 %. DFSPH's pressure is noisy from step to step (a
    few %), so the row's pressure is averaged over ten readings, 0.08-0.125 s."""
    bottom = {}
    for mode in ("mirrored", "akinci2012"):
        sim = tank(wall_pressure=mode)
        readings = []
        for t in np.arange(0.08, 0.1251, 0.005):
            sim.advance(float(t))
            pos, p = sim.positions(), sim.pressures()
            readings.append(float(p[pos[:, 1] < 0.01].mean()))
        bottom[mode] = float(np.mean(readings))
    hydrostatic = RHO0 * G * (0.1 - 0.005)
    assert bottom["mirrored"] == pytest.approx(hydrostatic, rel=0.1)
    assert 1.6 < bottom["akinci2012"] / bottom["mirrored"] < 2.4, bottom


def test_the_divergence_tolerance_sets_where_the_solve_stops():
    """One step of a flowing dam break: the divergence solve stops once mean max(D rho/Dt, 0) <= divergence_tolerance
    rho0 / dt (dt the last step's, which the solver carries), so a tighter tolerance takes more iterations to a
    smaller residual, each within its own bound."""
    found = {}
    for tolerance in (1e-3, 1e-4, 1e-5):
        sim = dam_break(divergence_tolerance=tolerance, divergence_max_iterations=1000)
        sim.advance(0.05)
        before = sim.solver_iterations()["divergence_iterations_total"]
        dt = float(sim.solver.carried_arrays()["dt_previous"].numpy()[0])  # s
        out = sim.state.clone()
        sim.solver.step(sim.state, out, 1e-3)
        stats = sim.solver_iterations()
        found[tolerance] = (stats["divergence_iterations_total"] - before, stats["divergence_error_kg_m3_s"])
        assert stats["divergence_error_kg_m3_s"] <= tolerance * RHO0 / dt * (1 + 1e-6), (tolerance, dt, stats)
    its = [found[t][0] for t in (1e-3, 1e-4, 1e-5)]
    errors = [found[t][1] for t in (1e-3, 1e-4, 1e-5)]
    assert its[0] <= its[1] <= its[2] and its[2] > its[0], found
    assert errors[2] < errors[0], found
    assert np.all(np.isfinite(errors))


def test_the_rest_tolerance_holds_while_the_fluid_rests_and_only_then(device):
    """rest_density_tolerance: in the resting tank every constant-density solve stops at mean max(rho* - rho0, 0)
    <= rest_density_tolerance rho0, with more iterations than without it (None: density_tolerance throughout); in a
    flowing dam break a step takes density_tolerance, the same iterations and velocities as without it; on every
    device."""
    rest, moving = 5e-5, 5e-4
    runs = {}
    for option in (rest, None):
        sim = tank(device, density_tolerance=moving, rest_density_tolerance=option)
        sim.advance(0.1)
        stats = sim.solver_iterations()
        runs[option] = (stats["density_iterations_total"] / sim.substeps, stats["density_error_kg_m3"])
    assert runs[rest][1] <= rest * RHO0 * (1 + 1e-6) < runs[None][1], runs
    assert runs[rest][0] > 2.0 * runs[None][0], runs
    flowing = dam_break(device, density_tolerance=moving, rest_density_tolerance=None)
    flowing.advance(0.05)
    steps = []
    carried = {k: a.numpy().copy() for k, a in flowing.solver.carried_arrays().items()}  # the warm starts
    for option in (rest, None):
        for k, a in flowing.solver.carried_arrays().items():
            a.assign(carried[k])
        flowing.model.numerics = flowing.model.numerics.replace(rest_density_tolerance=option)
        out = flowing.state.clone()
        before = flowing.solver_iterations()["density_iterations_total"]
        flowing.solver.step(flowing.state.clone(), out, flowing.last_dt)  # the run's own step: it iterates
        steps.append((flowing.solver_iterations()["density_iterations_total"] - before, out.velocities.numpy()))
    assert steps[0][0] == steps[1][0] > 0
    np.testing.assert_array_equal(steps[0][1], steps[1][1])


@pytest.mark.parametrize("fluid", ("translating", "sheared"))
def test_whether_the_fluid_rests_does_not_depend_on_the_particle_order(device, fluid):
    """The rest tolerance's decision reads the box of the fluid's velocities: a fluid moving as one rests, one whose
    velocities span more than twice the rest speed u_rest does not, whichever particle comes first (a decision made
    relative to particle 0 would count the sheared fluid at rest when its middle particle came first)."""
    from warpsph.solvers.dfsph.kernels import NO_VELOCITY_BOUND, bound_velocities, rest_limits
    from warpsph.terms.wall_hydrostatic import REST_SPEED_FACTOR

    h = 0.02
    u_rest = REST_SPEED_FACTOR * np.sqrt(G * h)
    along = np.array([0.0, 0.75, 1.5]) if fluid == "sheared" else np.array([0.9, 1.35, 1.8])
    velocities = np.zeros((3, 3), np.float32)
    velocities[:, 0] = along * 2.0 * u_rest  # sheared: spans 1.5 x 2 u_rest; translating: 0.9 x 2 u_rest
    velocities[:, 2] = 0.3  # a common drift along z
    gravity = wp.array([(0.0, -G, 0.0)], dtype=wp.vec3, device=device)
    decided = set()
    for order in ((0, 1, 2), (1, 0, 2), (2, 1, 0)):
        bounds = wp.full(6, NO_VELOCITY_BOUND, dtype=wp.float32, device=device)
        threshold = wp.zeros(1, dtype=wp.float32, device=device)
        cap = wp.zeros(1, dtype=wp.int32, device=device)
        wp.launch(bound_velocities, 3, inputs=[wp.array(velocities[list(order)], dtype=wp.vec3, device=device),
                                               bounds], device=device)
        wp.launch(rest_limits, 1, inputs=[bounds, gravity, h, 0.5, 0.05, 10, 400, threshold, cap], device=device)
        decided.add((float(threshold.numpy()[0]), int(cap.numpy()[0])))
        assert np.all(bounds.numpy() == np.float32(NO_VELOCITY_BOUND))  # emptied for the next step
    expected = (0.5, 10) if fluid == "sheared" else (np.float32(0.05), 400)
    assert decided == {expected}


def test_rest_tolerance_values_are_checked():
    """A rest tolerance outside (0, 1) or a cap below 1 is refused naming the keyword; one above density_tolerance
    is used as density_tolerance."""
    for bad in (0.0, -1e-5, 1.0, float("nan")):
        with pytest.raises(ValueError, match="rest_density_tolerance"):
            ws.Numerics(solver="dfsph", rest_density_tolerance=bad).resolve(2)
    with pytest.raises(ValueError, match="rest_max_iterations"):
        ws.Numerics(solver="dfsph", rest_max_iterations=0).resolve(2)
    loose = tank(density_tolerance=2e-5, rest_density_tolerance=5e-5)  # the tighter of the two holds at rest
    loose.advance(0.02)
    assert loose.solver_iterations()["density_error_kg_m3"] <= 2e-5 * RHO0 * (1 + 1e-6)
