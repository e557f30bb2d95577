"""DFSPH (Bender & Koschier 2015/2017) through the real solver kernels, on every device of the ``device`` fixture.

1. the factor alpha_i (Eq. 8, walls included) on a tank lattice equals a float64 numpy evaluation
2. a resting 2D tank: the average compression, recomputed by summation in numpy from the particle positions (not the
   solver's residual), stays below the bound the density solver's tolerance implies, and every solve converges
   before its iteration limit
3. the 2D dam-break front stays within 5 % of Martin & Moyce (1952) at the coarse resolution a/25
4. a clocked step once the clock's end time is reached changes nothing; iteration counts in the run summary; input
   checks of the DFSPH keywords; per-solver defaults
5. a step captured in a graph (its ``wp.capture_while`` loops included) equals the launched step
"""

import math
import pathlib

import numpy as np
import pytest
from lattice import lattice_normalisation

import warpsph as ws
from warpsph.cli.arguments import load_scene_module
from warpsph.solvers.dfsph.solver import WALL_PRESSURE_FACTORS

REPO = pathlib.Path(__file__).resolve().parents[2]
G = 9.81  # m/s^2
RHO0 = 1000.0  # kg/m^3


def wendland_c2(r, h, dim, spacing=None):
    """W (1/m^dim) and dW/dr (1/m^(dim+1)) of the Wendland C2 kernel with support h, float64 (kernels.py); with
    ``spacing`` (m) normalised on that lattice as the solver's kernel is (``lattice.lattice_normalisation``)."""
    k = 7.0 / (math.pi * h * h) if dim == 2 else 21.0 / (2.0 * math.pi * h ** 3)
    if spacing is not None:
        k *= lattice_normalisation(lambda r_, h_, d_: wendland_c2(r_, h_, d_)[0], h, spacing, dim)
    q = np.clip(r / h, 0.0, 1.0)
    w = k * (1.0 - q) ** 4 * (1.0 + 4.0 * q)
    dw = -20.0 * k / h * q * (1.0 - q) ** 3
    return w, dw


def summation_density(model, positions, masses):
    """rho_i = sum_j m_j W_ij + sum_b rho0 V_b W_ib in float64 numpy, brute force (independent of the solver)."""
    m = model
    dim, h = m.dim, m.support_radius
    x = np.asarray(positions)[:, :dim].astype(np.float64)
    xb = m.boundary_positions.numpy()[:, :dim].astype(np.float64)
    mass = np.asarray(masses, dtype=np.float64)
    psi = RHO0 * m.boundary_volumes.numpy().astype(np.float64)
    r_ff = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    r_fb = np.linalg.norm(x[:, None, :] - xb[None, :, :], axis=2)
    dx = m.spacing
    return wendland_c2(r_ff, h, dim, dx)[0] @ mass + wendland_c2(r_fb, h, dim, dx)[0] @ psi


def tank(dim, spacing, fluid_upper, tank_upper, gravity=True):
    g = (0.0, -G) + (0.0,) * (dim - 2) if gravity else (0.0,) * dim
    scene = ws.Scene(dim=dim, spacing=spacing, gravity=g, rest_density=RHO0)
    scene.add_tank((0.0,) * dim, tank_upper)
    scene.add_fluid_block((0.0,) * dim, fluid_upper)
    return scene


# =============================================================================================================
# 1. alpha_i against numpy
# =============================================================================================================
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("wall_pressure", ["mirrored", "akinci2012"])
def test_factor_alpha_matches_numpy(device, dim, wall_pressure):
    dx = 0.01
    fluid = (0.08, 0.05) if dim == 2 else (0.05, 0.04, 0.03)
    box = (0.1, 0.08) if dim == 2 else (0.06, 0.06, 0.04)
    sim = tank(dim, dx, fluid, box).build(device=device, solver="dfsph", wall_pressure=wall_pressure)
    solver, m = sim.solver, sim.model
    solver.compute_density(sim.state)
    alpha = solver.factors.numpy().astype(np.float64)
    rho = sim.state.densities.numpy().astype(np.float64)

    h, scale, w = m.support_radius, m.gradient_scale, WALL_PRESSURE_FACTORS[wall_pressure]
    x = sim.state.positions.numpy()[:, :dim].astype(np.float64)
    xb = m.boundary_positions.numpy()[:, :dim].astype(np.float64)
    mass = sim.state.masses.numpy().astype(np.float64)
    psi = RHO0 * m.boundary_volumes.numpy().astype(np.float64)

    def gradients(xa, xs, weights, skip_self):
        d = xa[:, None, :] - xs[None, :, :]
        r = np.linalg.norm(d, axis=2)
        _, dw = wendland_c2(r, h, dim, dx)
        with np.errstate(invalid="ignore", divide="ignore"):
            g = np.where((r > 1e-9 * h)[..., None] & (r < h)[..., None], (dw / r)[..., None] * d, 0.0)
        if skip_self:
            g[np.arange(len(xa)), np.arange(len(xa))] = 0.0
        return scale * g * weights[None, :, None]  # m_j grad W_ij, (N, M, dim)

    g_f = gradients(x, x, mass, True)
    g_b = gradients(x, xb, psi, False)
    sum_f, sum_b = g_f.sum(1), g_b.sum(1)
    squares = np.einsum("ijk,ijk->i", g_f, g_f)
    denominator = np.einsum("ik,ik->i", sum_f + w * sum_b, sum_f + sum_b) + squares
    alpha_ref = rho / denominator  # rho_i from the solver: its summation is tested in test_core (4) and below
    assert np.all(denominator > 0.0)
    rel = np.abs(alpha / alpha_ref - 1.0)
    assert rel.max() < 1e-4, f"largest relative difference {rel.max():.2e} at particle {int(np.argmax(rel))}"
    # the density the factor uses is the summation density (walls as rho0 V_b)
    rho_np = summation_density(m, x, mass)
    assert np.abs(rho / rho_np - 1.0).max() < 1e-5


# =============================================================================================================
# 2. resting tank: density error by independent summation, convergence within the limits
# =============================================================================================================
#: allowance for the gap between the solver's first-order prediction rho*_i = rho_i + dt D rho_i/Dt, which it drives
#: to the tolerance, and the density at the drifted positions (second order in dt)
PREDICTION_ALLOWANCE = 1.1


def test_resting_tank_holds_density_tolerance(device):
    """A 2D tank filled to H = 0.1 m at dx = 5 mm, sampled every 0.05 s to 0.2 s: the average compression
    mean_i max(rho_i - rho0, 0) / rho0 recomputed by float64 summation is at most 1.1 x density_tolerance, every
    density and divergence solve stopped before its iteration limit, and the fluid stays at rest (largest speed
    below 10 % of sqrt(g H)) without the safety clamp; the lower half's pressure is hydrostatic within 5 %."""
    tolerance = 5e-4
    sim = tank(2, 0.005, (0.1, 0.1), (0.1, 0.15)).build(device=device, solver="dfsph", density_tolerance=tolerance)
    n = sim.model.numerics
    assert (n.max_iterations, n.divergence_max_iterations) == (100, 100)
    order = np.argsort(sim.state.ids.numpy(), kind="stable")
    masses = sim.state.masses.numpy()[order]
    rows = []
    for _ in range(4):
        sim.advance(0.05)
        rho = summation_density(sim.model, sim.positions(), masses)
        compression = np.maximum(rho - RHO0, 0.0) / RHO0
        stats = sim.solver.iteration_stats()
        rows.append((sim.time, compression.mean(), compression.max(), stats["density_iterations_most"],
                     stats["divergence_iterations_most"], float(np.linalg.norm(sim.velocities(), axis=1).max())))
    report = "\n".join(f"t = {t:.2f} s: mean compression {c:.3e} (max {cm:.3e}), most iterations {d}/{v}, "
                       f"v_max {vm:.3f} m/s" for t, c, cm, d, v, vm in rows)
    assert all(c <= PREDICTION_ALLOWANCE * tolerance for _, c, _, _, _, _ in rows), report
    assert all(d < n.max_iterations and v < n.divergence_max_iterations for _, _, _, d, v, _ in rows), report
    assert all(vm < 0.1 * math.sqrt(G * 0.1) for *_, vm in rows), report
    assert sim.clamped_count == 0, report
    assert sim.solver.iteration_stats()["density_iterations_total"] >= n.min_iterations * sim.substeps
    # the solver's pressure p_i = rho_i^2 K_i / dt carries the column: averaged over 0.2-0.3 s (it is one-sided and
    # noisy per step) and over the layers of the lower half, within 5 % of rho0 g (H - y) at each layer's height
    dx, height = 0.005, 0.1
    layers = np.zeros(10)
    for _ in range(10):
        sim.advance(0.01)
        y, p = sim.positions()[:, 1], sim.pressures()
        for k in range(10):
            layer = (y >= k * dx) & (y < (k + 1) * dx)
            layers[k] += p[layer].mean() / (RHO0 * G * (height - (k + 0.5) * dx)) / 10
    assert abs(layers.mean() - 1.0) < 0.05, f"p / rho0 g (H - y) per layer, bottom first: {np.round(layers, 3)}"


def resting_tank_motion(device, **numerics):
    """A 2D tank of water H = 0.05 m deep and 0.1 m wide at dx = 5 mm (200 particles), DFSPH, sampled every 0.05 s
    to 1.5 s: (largest displacement from the start in dx, largest speed after 0.5 s in sqrt(g H), clamped)."""
    depth, dx = 0.05, 0.005
    sim = tank(2, dx, (0.1, depth), (0.1, 2.0 * depth)).build(device=device, solver="dfsph", **numerics)
    start = sim.positions().astype(np.float64)
    moved = speed = 0.0
    for _ in range(30):
        sim.advance(0.05)
        moved = max(moved, float(np.linalg.norm(sim.positions() - start, axis=1).max()) / dx)
        if sim.time > 0.5:
            speed = max(speed, float(np.linalg.norm(sim.velocities(), axis=1).max()) / math.sqrt(G * depth))
    return moved, speed, sim.clamped_count


def test_resting_tank_stays_on_its_lattice_with_the_defaults(device):
    """DFSPH's defaults (the walls' hydrostatic increment on fluid at rest and the free-surface pressure,
    docs/physics.md#fluid-at-rest) keep a resting tank on its lattice: no particle moves 0.1 dx in 1.5 s and the
    speed stays below 1 % of sqrt(g H) (CPU: 0.045 dx, 0.46 %). Without both (the first lines, which check that the
    test sees the motion) the fluid along the side walls sinks and the top row slides into the hollows of the row
    beneath (CPU: 1.45 dx, 3.7 %)."""
    moved, speed, _ = resting_tank_motion(device, wall_hydrostatic_pressure=False, free_surface_pressure=False)
    assert moved > 0.5 and speed > 0.01, (moved, speed)
    moved, speed, clamped = resting_tank_motion(device)
    assert moved < 0.1, moved
    assert speed < 0.01, speed
    assert clamped == 0


# =============================================================================================================
# 3. dam break against Martin & Moyce (1952)
# =============================================================================================================
def test_dam_break_front_within_five_percent_of_martin_moyce(device):
    """The 2D column a = 0.1 m, n^2 = 2, at dx = a/25 (1250 particles): the surge front Z = x_front / a (99.5th
    percentile of x: the warpsph.validation.dam_break definition without its + dx/2) against T = t sqrt(2 g / a),
    mean |Z - Z_exp| / Z_exp over the measured points with T <= 3, is below 5 %, and no particle needs the safety
    clamp."""
    module = load_scene_module(REPO / "scenes" / "dam_break.py")
    a = 0.1
    sim = module.make_scene(dim=2, a=a).build(device=device, solver="dfsph")
    data = np.loadtxt(REPO / "warpsph" / "validation" / "data" / "martin_moyce_1952_n2_front.csv", delimiter=",",
                      skiprows=1)
    data = data[data[:, 0] <= 3.0]
    t_scale = math.sqrt(2.0 * G / a)
    rows = []
    for T, Z in data:
        sim.advance_to(T / t_scale)
        rows.append((T, Z, float(np.percentile(sim.positions()[:, 0], 99.5) / a)))
    error = float(np.mean([abs(z - Z) / Z for _, Z, z in rows]))
    report = " ".join(f"T={T:.2f}: {Z:.2f}/{z:.2f}" for T, Z, z in rows)
    assert error < 0.05, f"mean relative front error {error:.2%}: {report}"
    assert sim.clamped_count == 0, report


# =============================================================================================================
# 4. no-op steps, solver selection, inputs
# =============================================================================================================
def test_step_at_end_time_changes_nothing(device):
    sim = tank(2, 0.01, (0.05, 0.05), (0.1, 0.1)).build(device=device, solver="dfsph")
    assert isinstance(sim.solver, ws.DFSPHSolver)
    sim.advance(0.02)
    assert abs(sim.time - 0.02) < 1e-12
    before = (sim.positions().copy(), sim.velocities().copy(), sim.substeps, sim.solver.last_iterations,
              sim.solver_iterations()["density_iterations_total"])
    assert before[3]["density"] >= sim.model.numerics.min_iterations
    sim.solver.step(sim.state, sim._next, None, clock=sim.clock)  # the clock is at its end time: a no-op
    sim.state, sim._next = sim._next, sim.state
    np.testing.assert_array_equal(sim.positions(), before[0])
    np.testing.assert_array_equal(sim.velocities(), before[1])
    assert sim.substeps == before[2]
    assert sim.solver.last_iterations == before[3]  # statistics count real steps only
    assert sim.solver_iterations()["density_iterations_total"] == before[4]


def test_run_summary_reports_iterations(device):
    sim = tank(2, 0.01, (0.05, 0.05), (0.1, 0.1)).build(device=device, solver="dfsph")
    summary = sim.run(0.02, fps=100.0, progress=False)
    assert summary["density_iterations"] >= sim.model.numerics.min_iterations * summary["substeps"]
    assert summary["density_iterations_per_substep"] == pytest.approx(
        summary["density_iterations"] / summary["substeps"])
    assert summary["divergence_iterations"] >= summary["substeps"]
    # per frame: frames 1..n, adding up to the run's totals, each at least min_iterations per substep
    frames = summary["frames"] - 1
    assert len(summary["frame_substeps"]) == len(summary["frame_density_iterations"]) == frames == 2
    assert sum(summary["frame_substeps"]) == summary["substeps"]
    for name in ("density", "divergence"):
        assert sum(summary[f"frame_{name}_iterations"]) == summary[f"{name}_iterations"]
    assert all(d >= sim.model.numerics.min_iterations * n
               for d, n in zip(summary["frame_density_iterations"], summary["frame_substeps"]))
    from warpsph.cli.run import format_summary

    text = format_summary(summary)
    lo, hi = min(summary["frame_density_iterations"]), max(summary["frame_density_iterations"])
    assert f"per frame {lo} to {hi}" in text


def test_iteration_statistics_count_every_solve_at_its_limits(device):
    """With min = max iterations every solve does exactly that many corrections (the loop stops at the limit, not at
    the tolerance), so the statistics are known in advance: last, most and total = limit x substeps, per solver."""
    sim = tank(2, 0.01, (0.05, 0.05), (0.1, 0.1)).build(device=device, solver="dfsph", min_iterations=3,
                                                        max_iterations=3, divergence_min_iterations=2,
                                                        divergence_max_iterations=2)
    sim.advance_to(0.02)
    stats = sim.solver.iteration_stats()
    assert sim.substeps > 3
    assert sim.solver.last_iterations == {"density": 3, "divergence": 2}
    assert stats["density_iterations_most"] == 3 and stats["divergence_iterations_most"] == 2
    assert stats["density_iterations_total"] == 3 * sim.substeps
    assert stats["divergence_iterations_total"] == 2 * sim.substeps


@pytest.mark.parametrize("keywords, name", [
    ({"density": "continuity"}, "density"),
    ({"boundary_density": "mirrored"}, "boundary_density"),
    ({"density_tolerance": 0.0}, "density_tolerance"),
    ({"density_tolerance": 1.5}, "density_tolerance"),
    ({"divergence_tolerance": -1e-3}, "divergence_tolerance"),
    ({"min_iterations": 5, "max_iterations": 4}, "min_iterations"),
    ({"max_iterations": 0}, "max_iterations"),
    ({"divergence_max_iterations": 2.5}, "divergence_max_iterations"),
    ({"wall_pressure": "none"}, "wall_pressure"),
])
def test_dfsph_keywords_are_checked(device, keywords, name):
    scene = tank(2, 0.01, (0.05, 0.05), (0.1, 0.1))
    with pytest.raises(ValueError, match=name):
        scene.build(device=device, solver="dfsph", **keywords)


def test_defaults_follow_the_solver():
    wc = ws.Numerics().validated(2)
    df = ws.Numerics(solver="dfsph").validated(2)
    assert (wc.density, wc.boundary_density, wc.cfl, wc.force_factor) == ("continuity", "mirrored", 0.5, 0.25)
    assert (df.density, df.boundary_density, df.cfl) == ("summation", "akinci2012", 0.4)
    assert (df.density_tolerance, df.divergence_tolerance) == (5e-4, 1e-3)


def test_captured_step_equals_launched_step(device):
    """``step`` launches device work only (no host read, no allocation): captured once in a graph
    (``wp.ScopedCapture``; the solvers' ``wp.capture_while`` loops become part of it) and replayed, three substeps
    give the particles of three launched substeps, with the same iteration counts."""
    import warp as wp

    def make():
        sim = tank(2, 0.01, (0.05, 0.05), (0.1, 0.1)).build(device=device, solver="dfsph")
        sim.clock.end_time.fill_(1.0e9)
        return sim

    launched, captured = make(), make()
    for _ in range(3):
        launched.solver.step(launched.state, launched._next, None, clock=launched.clock)
        launched.state, launched._next = launched._next, launched.state
    s = captured
    with wp.ScopedCapture(device=device) as capture:
        s.solver.step(s.state, s._next, None, clock=s.clock)
    for _ in range(3):
        wp.capture_launch(capture.graph)
        for name in ("positions", "velocities", "masses", "ids"):
            wp.copy(getattr(s.state, name), getattr(s._next, name))
    np.testing.assert_allclose(captured.positions(), launched.positions(), rtol=0.0, atol=1e-6)
    np.testing.assert_allclose(captured.velocities(), launched.velocities(), rtol=0.0, atol=1e-5)
    assert captured.substeps == launched.substeps == 3
    assert captured.solver.iteration_stats()["density_iterations_total"] == \
        launched.solver.iteration_stats()["density_iterations_total"]


# =============================================================================================================
# 6. steps clipped short to a frame's end, periodic axes
# =============================================================================================================
def test_microsecond_frame_steps_give_no_velocity_kick(device):
    """Frames microseconds apart force steps of microseconds. From the 2D dam break at a/10 (200 particles) at
    t = 0.1 s, 10 steps of 1 us may change no particle's velocity by more than 4 times the largest change of one full
    (unclipped) step from the same state (measured on CPU: 2.4 times, 0.155 against 0.065 m/s; the tiny steps still
    remove the compression left at the frame's end, over the full step's horizon). With the density solve over the
    clipped step itself, it removed that compression within the microsecond: 34 times, then divergence."""
    a = 0.05715

    def build():
        scene = ws.Scene(dim=2, spacing=a / 10, gravity=(0.0, -G))
        scene.add_tank((0.0, 0.0), (6 * a, 3 * a))
        scene.add_fluid_block((0.0, 0.0), (a, 2 * a))
        sim = scene.build(device=device, solver="dfsph")
        sim.advance_to(0.1)
        return sim, sim.velocities().copy()

    full, v0 = build()
    full.substep()
    full_change = np.linalg.norm(full.velocities() - v0, axis=1).max()
    tiny, v0 = build()
    for _ in range(10):
        tiny.advance(1e-6)
    tiny_change = np.linalg.norm(tiny.velocities() - v0, axis=1).max()
    assert tiny_change < 4.0 * full_change, f"10 x 1 us: {tiny_change:.3f} m/s; one full step: {full_change:.3f} m/s"
    tiny.advance(0.02)  # and the run goes on below twice the free-fall speed of the column
    assert np.linalg.norm(tiny.velocities(), axis=1).max() < 2.0 * math.sqrt(2.0 * G * 2 * a)


def test_periodic_channel_at_rest_stays_at_rest(device):
    """A pool periodic along x: the neighbours across the periodic faces come from the
    neighbour list, so the particles at x = 0 and x = L are as supported as those in the middle; the pool holds
    its lattice, and its compression (recomputed by summation) stays within the solver's tolerance."""
    scene = ws.Scene(dim=2, spacing=0.01, gravity=(0.0, -G), periodic=("x",))
    scene.add_tank((0.0, 0.0), (0.1, 0.1))
    scene.add_fluid_block((0.0, 0.0), (0.1, 0.05))
    sim = scene.build(device=device, solver="dfsph")
    assert sim.model.config.neighbour_list and sim.model.config.periodic_axes == (0,)
    x0 = sim.positions()
    sim.advance(0.1)
    assert np.abs(sim.positions() - x0).max() < 0.05 * 0.01  # a twentieth of a spacing
    assert np.linalg.norm(sim.velocities(), axis=1).max() < 0.01 * math.sqrt(G * 0.05)
    rho = sim.densities().astype(np.float64)
    assert np.mean(np.maximum(rho / 1000.0 - 1.0, 0.0)) < 1.1 * sim.model.numerics.density_tolerance


def test_step_leaves_no_stale_density_in_the_output_state(device):
    """DFSPH computes the summation density at the start of a step, at x_n; state_out.densities receives that
    density (not whatever it held two steps before), which the next step recomputes at x_{n+1}."""
    scene = ws.Scene(dim=2, spacing=0.01, gravity=(0.0, -G))
    scene.add_tank((0.0, 0.0), (0.2, 0.2))
    scene.add_fluid_block((0.0, 0.0), (0.1, 0.15))
    sim = scene.build(device=device, solver="dfsph")
    solver, a = sim.solver, sim.state
    b = a.clone()
    b.densities.fill_(-1.0)
    solver.step(a, b, 1.0e-4)
    np.testing.assert_array_equal(b.densities.numpy(), a.densities.numpy())
    assert np.all(b.densities.numpy() > 500.0)


def test_viscosity_limited_steps_solve_over_the_incompressible_horizon(device):
    """With a viscosity that makes the viscous criterion (0.125 l^2 / nu) bind, the density solve's horizon is still
    the incompressible step min(max_dt, cfl dx / |v|, force_factor sqrt(dx / |a|)), here the force criterion at rest,
    and the step itself is the viscous one: the horizon is far longer than the step (departure 4 in
    docs/physics.md#dfsph; the behaviour this buys is tested by tests/validation/test_validation.py's Poiseuille case
    with forced iterations)."""
    dx = 0.01
    scene = tank(2, dx, (0.1, 0.05), (0.1, 0.1))
    scene.kinematic_viscosity = 1.0e-2  # m^2/s: 0.125 (dx)^2 / nu = 1.25e-3 s, against 0.08 sqrt(dx / g) = 2.6e-3 s
    sim = scene.build(device=device, solver="dfsph")
    sim.substep()
    n = sim.model.numerics
    l = sim.model.smoothing_length
    dt = float(sim.clock.dt.numpy()[0])
    horizon = float(sim.solver._solve_dt.numpy()[0])
    assert dt == pytest.approx(n.viscous_factor * l * l / 1.0e-2, rel=1e-5)
    assert horizon == pytest.approx(min(n.max_dt, n.force_factor * math.sqrt(dx / G)), rel=1e-3)
    assert horizon > 2.0 * dt


def test_splash_particle_approaching_a_wall_gets_no_warm_start_kick(device):
    """A lone particle (a splash: no fluid neighbour, one or two wall particles near the edge of its support)
    moving at 1 m/s towards the floor. Its alpha_i is ~1 / |grad W|^2, huge where grad W -> 0 at the support's edge,
    so the stiffness K_i that stopped it at one step, warm-started at the next, nearer the wall, where grad W is
    larger, kicked it back at several times its speed (the 2D dam break at a/40 diverged that way: 1.6 -> 53 m/s in
    one step). Here the wall stops it in one step, and the warm start of the next step threw it back at 0.49 m/s.
    Deficient neighbourhoods are not warm-started, so the wall only removes its approach speed: it stays."""
    dx = 0.01
    scene = ws.Scene(dim=2, spacing=dx, gravity=(0.0, 0.0), rest_density=RHO0)
    scene.add_tank((0.0, 0.0), (0.1, 0.1))
    scene.add_fluid_block((0.05, 0.9 * dx), (0.05 + dx, 1.9 * dx), velocity=(0.0, -1.0))  # one particle, 1.9 dx
    sim = scene.build(device=device, solver="dfsph")  # from the top wall layer, inside h = 2 dx
    assert sim.fluid_count == 1
    speeds, away = [], []
    for _ in range(12):
        sim.substep()
        v = sim.velocities()[0]
        speeds.append(float(np.linalg.norm(v)))
        away.append(float(v[1]))  # m/s away from the floor
    assert max(speeds) <= 1.0 + 1e-3, speeds
    assert min(speeds) < 0.01  # the wall stopped it
    assert max(away) < 0.01, away  # and did not throw it back


def test_fresh_states_every_step_give_the_alternating_run(device):
    """A caller that steps into a new State every step (embedding) gets what the Simulation's two alternating
    States get: the solver's recorded loop launches (CPU) are cached per set of arrays, so a State created where an
    old one was freed must not find the old one's entry (it would run on the old arrays)."""
    import gc

    def make():
        scene = ws.Scene(dim=2, spacing=0.01, gravity=(0.0, -G))
        scene.add_tank((0.0, 0.0), (0.3, 0.2))
        scene.add_fluid_block((0.0, 0.0), (0.1, 0.15))
        sim = scene.build(device=device, solver="dfsph")
        sim.clock.end_time.fill_(1.0e9)
        return sim

    alternating, fresh = make(), make()
    state = fresh.state.clone()
    for _ in range(8):
        alternating.solver.step(alternating.state, alternating._next, None, clock=alternating.clock)
        alternating.state, alternating._next = alternating._next, alternating.state
        following = state.clone()
        fresh.solver.step(state, following, None, clock=fresh.clock)
        del state
        gc.collect()  # frees the old State, so that the next clone may take its id
        state = following
    np.testing.assert_array_equal(state.positions.numpy(), alternating.state.positions.numpy())
    np.testing.assert_array_equal(state.velocities.numpy(), alternating.state.velocities.numpy())
