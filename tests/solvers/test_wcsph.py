"""Numerical checks of the WCSPH core through the real solver kernels, on every device of the ``device`` fixture.

1. neighbour search (``wp.hash_grid_query`` on ``NeighbourGrid``) equals brute force, ids and counts exactly
2. pressure, viscosity and artificial viscosity conserve linear momentum: sum_i m_i a_i = 0
3. a linear pressure field p = G y gives a = -grad p / rho in the bulk (and half of it for the seed's force)
4. a resting lattice filling a tank sums to rho0 next to walls and in corners (summation density)
5. a hydrostatic tank stays at rest with the bottom pressure rho0 g H (2D and 3D)
6. the 2D dam break keeps every particle inside the tank without the safety clamp
7. CPU and CUDA agree on ten substeps
8. a frame's end time is hit exactly
"""

import math
import pathlib

import numpy as np
import pytest
import warp as wp

import warpsph as ws
from warpsph.cli.arguments import load_scene_module
from warpsph.neighbours.grid import NeighbourGrid, grid_dimensions

REPO = pathlib.Path(__file__).resolve().parents[2]
G = 9.81  # m/s^2


def zeros(dim):
    return (0.0,) * dim


def pad3(points, dim):
    out = np.zeros((len(points), 3), dtype=np.float32)
    out[:, :dim] = points[:, :dim]
    return out


# =============================================================================================================
# 1. neighbour search against brute force
# =============================================================================================================
MAX_NEIGHBOURS = 128


@wp.kernel(enable_backward=False)
def neighbour_lists(
    grid: wp.uint64,
    points: wp.array(dtype=wp.vec3),
    h: float,
    counts: wp.array(dtype=wp.int32),  # (N,) neighbours j != i with r < h
    id_sums: wp.array(dtype=wp.int64),  # (N,) sum of their ids
    lists: wp.array2d(dtype=wp.int32),  # (N, K) their ids, unordered, -1 padded
):
    i = wp.tid()
    x = points[i]
    for j in wp.hash_grid_query(grid, x, h):
        if j != i:
            if wp.length(x - points[j]) < h:
                slot = wp.atomic_add(counts, i, 1)
                if slot < lists.shape[1]:
                    lists[i, slot] = j
                wp.atomic_add(id_sums, i, wp.int64(j))


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("folded", [False, True], ids=["sized", "folded"])
def test_neighbour_search_equals_brute_force(device, dim, folded):
    rng = np.random.default_rng(1234 + dim)
    n = 400
    lower = np.array([-0.3, 0.1, -0.2])
    size = np.array([1.0, 0.6, 0.8]) if dim == 3 else np.array([1.0, 0.6, 0.0])
    h = 0.15 if dim == 3 else 0.08  # about 25 neighbours in 3D, 17 in 2D
    pts = pad3(lower + rng.random((n, 3)) * size, dim)
    if dim == 2:
        pts[:, 2] = 0.0
    # brute force in float64 on the float32 points
    p64 = pts.astype(np.float64)
    dist = np.linalg.norm(p64[:, None, :] - p64[None, :, :], axis=2)
    np.fill_diagonal(dist, np.inf)
    # no pair so close to r = h that float32 rounding could decide it (true for these seeds; checked)
    assert np.min(np.abs(dist - h)) > 1e-5 * h
    brute = dist < h

    if folded:
        dims = (3, 3, 1 if dim == 2 else 3)  # far smaller than the domain: cells fold onto each other
    else:
        dims = grid_dimensions(pts.min(0), pts.max(0), h, dim)
    grid = NeighbourGrid(dims, h, n, device)
    points = wp.array(pts, dtype=wp.vec3, device=device)
    grid.build(points)
    counts = wp.zeros(n, dtype=wp.int32, device=device)
    id_sums = wp.zeros(n, dtype=wp.int64, device=device)
    lists = wp.full((n, MAX_NEIGHBOURS), -1, dtype=wp.int32, device=device)
    wp.launch(neighbour_lists, dim=n, inputs=[grid.id, points, h, counts, id_sums, lists], device=device)

    counts = counts.numpy()
    expected_counts = brute.sum(1)
    assert expected_counts.max() < MAX_NEIGHBOURS
    assert expected_counts.min() >= 1 and expected_counts.mean() > 5  # a meaningful test
    np.testing.assert_array_equal(counts, expected_counts)
    ids = np.arange(n)
    np.testing.assert_array_equal(id_sums.numpy(), (brute * ids[None, :]).sum(1))
    found = np.sort(lists.numpy(), axis=1)
    expected = np.full((n, MAX_NEIGHBOURS), -1, dtype=np.int64)
    for i in range(n):
        js = np.flatnonzero(brute[i])
        expected[i, MAX_NEIGHBOURS - len(js):] = js  # -1 padding sorts first
    np.testing.assert_array_equal(found, expected)


# =============================================================================================================
# 2. momentum conservation of the pairwise forces
# =============================================================================================================
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kernel", ["wendland_c2", "cubic", "mueller2003"])
@pytest.mark.parametrize("pressure_force", ["monaghan1992", "mueller2003"])
def test_momentum_conservation(device, dim, kernel, pressure_force):
    dx = 0.01
    n_side = 12 if dim == 2 else 6
    scene = ws.Scene(dim=dim, spacing=dx, gravity=zeros(dim), kinematic_viscosity=1.0e-3)
    scene.add_fluid_block(zeros(dim), (n_side * dx,) * dim)
    sim = scene.build(device=device, c0=10.0, kernel=kernel, pressure_force=pressure_force, alpha=0.1)
    assert sim.model.config.physical_viscosity and sim.model.config.artificial_viscosity
    assert sim.model.boundary_count == 0
    state = sim.state
    n = state.particle_count
    rng = np.random.default_rng(7)
    pos = state.positions.numpy()
    pos[:, :dim] += rng.uniform(-0.25, 0.25, (n, dim)) * dx
    vel = np.zeros((n, 3), dtype=np.float32)
    vel[:, :dim] = rng.normal(0.0, 0.5, (n, dim))
    masses = state.masses.numpy() * rng.uniform(0.9, 1.1, n).astype(np.float32)
    densities = (1000.0 * rng.uniform(0.99, 1.01, n)).astype(np.float32)
    state.positions.assign(pos)
    state.velocities.assign(vel)
    state.masses.assign(masses)
    state.densities.assign(densities)

    sim.solver.compute_density(state)
    sim.solver.compute_accelerations(state)
    a = sim.solver.accelerations.numpy().astype(np.float64)
    assert np.all(np.isfinite(a))
    assert np.abs(state.pressures.numpy()).max() > 100.0  # pressures are really non-zero
    m = masses.astype(np.float64)[:, None]
    total = np.abs((m * a).sum(0)).max()
    scale = (m[:, 0] * np.linalg.norm(a, axis=1)).sum()
    assert scale > 0.0
    assert total / scale < 1e-4, f"|sum m a| / sum m |a| = {total / scale:.3e}"


# =============================================================================================================
# 3. linear pressure field
# =============================================================================================================
def wendland_c2_gradient_moment(dim, h, dx):
    """M = sum_j V (y_j - y_i) dW_ij/dy_i over the infinite lattice with V = 1 / sum_j W_ij (float64, numpy).

    For p = G y the Monaghan force at a lattice particle is a_y = -M G / rho (and M G / (2 rho) for the seed's
    force); M -> 1 as h/dx grows. Written here from the kernel formula, independently of warpsph."""
    n = int(math.ceil(h / dx)) + 1
    axis = np.arange(-n, n + 1) * dx
    offsets = np.stack([g.ravel() for g in np.meshgrid(*[axis] * dim, indexing="ij")], axis=1)  # x_j - x_i
    q = np.linalg.norm(offsets, axis=1) / h
    k = 7.0 / math.pi / h**2 if dim == 2 else 21.0 / (2.0 * math.pi) / h**3
    w = np.where(q < 1.0, k * (1.0 - q) ** 4 * (1.0 + 4.0 * q), 0.0)
    # grad_i W(x_i - x_j) = -20 k (1 - q)^3 (x_i - x_j) / h^2
    grad_y = np.where(q < 1.0, -20.0 * k * (1.0 - q) ** 3 * (-offsets[:, 1]) / h**2, 0.0)
    return float(np.sum(offsets[:, 1] * grad_y) / np.sum(w))


def linear_pressure_response(device, dim, support_ratio=None, gradient_correction=True):
    """Bulk acceleration in the field p = G y (linear state equation, no viscosity, no walls, no gravity).

    Returns {pressure_force: (mean, min, max of a_y rho / (-G) over interior particles, max |a_lateral| rho0 / G)}
    and the model."""
    dx = 0.01
    half = 0.15 if dim == 2 else 0.07  # block [-half, half]^dim: 30^2 or 14^3 particles
    rho0, c0 = 1000.0, 10.0
    k = c0 * c0  # "mueller2003" state equation: p = k (rho - rho0)
    # G in Pa/m: p = G y, |p| <= 150 Pa; |rho - rho0| / rho0 <= 1.5e-3 keeps the density's float32 rounding
    # (6e-5 kg/m^3, 6e-3 Pa) far below G dx = 10 Pa and the O((rho - rho0)/rho) terms of the discrete force small
    grad_p = 1000.0
    results = {}
    for pressure_force in ("monaghan1992", "mueller2003"):
        scene = ws.Scene(dim=dim, spacing=dx, gravity=zeros(dim), rest_density=rho0, kinematic_viscosity=0.0)
        scene.add_fluid_block((-half,) * dim, (half,) * dim)
        sim = scene.build(device=device, c0=c0, state_equation="mueller2003", pressure_force=pressure_force,
                          alpha=0.0, support_ratio=support_ratio, gradient_correction=gradient_correction)
        cfg = sim.model.config
        assert not cfg.physical_viscosity and not cfg.artificial_viscosity and not cfg.has_boundary
        state = sim.state
        pos = state.positions.numpy().astype(np.float64)
        rho = (rho0 + grad_p * pos[:, 1] / k).astype(np.float32)
        state.densities.assign(rho)
        sim.solver.compute_density(state)
        sim.solver.compute_accelerations(state)
        np.testing.assert_allclose(state.pressures.numpy(), grad_p * pos[:, 1], atol=1e-3 * grad_p * half)
        a = sim.solver.accelerations.numpy().astype(np.float64)
        h = sim.model.support_radius
        interior = np.all(np.abs(pos[:, :dim]) < half - h, axis=1)
        assert interior.sum() >= 8**dim
        ratio = a[interior, 1] * rho[interior] / (-grad_p)  # 1 for a = -grad p / rho
        lateral = np.abs(a[interior][:, [0] + ([2] if dim == 3 else [])]).max() / (grad_p / rho0)
        results[pressure_force] = (ratio.mean(), ratio.min(), ratio.max(), lateral)
    return results, sim.model


def describe(results):
    return "; ".join(f"{pf}: a_y rho / (-G) mean {r[0]:.4f} [{r[1]:.4f}, {r[2]:.4f}], "
                     f"max |a_lateral| rho0 / G {r[3]:.2e}" for pf, r in results.items())


@pytest.mark.parametrize("dim", [2, 3])
def test_linear_pressure_field_matches_lattice_moment(device, dim):
    """Without the lattice gradient correction the solver's pressure forces are exactly the discrete sums:
    a_y rho / (-G) equals the lattice gradient moment M of the kernel (computed here independently), and the seed's
    force gives M / 2. With it (the default), the model's gradient scale is 1 / M."""
    results, model = linear_pressure_response(device, dim, gradient_correction=False)
    assert model.numerics.kernel == "wendland_c2" and model.gradient_scale == 1.0
    moment = wendland_c2_gradient_moment(dim, model.support_radius, model.spacing)
    _, corrected_model = linear_pressure_response(device, dim)
    assert abs(corrected_model.gradient_scale * moment - 1.0) < 1e-5, (corrected_model.gradient_scale, moment)
    msg = f"lattice moment M = {moment:.4f}; " + describe(results)
    mean_m, lo_m, hi_m, lateral_m = results["monaghan1992"]
    mean_s, lo_s, hi_s, lateral_s = results["mueller2003"]
    assert abs(mean_m / moment - 1.0) < 2e-3 and lo_m > 0.99 * moment and hi_m < 1.01 * moment, msg
    assert abs(mean_s / mean_m - 0.5) < 2.5e-3, msg
    assert lateral_m < 1e-3 and lateral_s < 1e-3, msg


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("support_ratio", [None, 3.0], ids=["default_h", "h3dx"])
def test_linear_pressure_field(device, dim, support_ratio):
    """a = -grad p / rho within 1 % in the bulk (Monaghan 1992 force) and half of it within 3 % (seed's force)."""
    results, model = linear_pressure_response(device, dim, support_ratio)
    msg = f"h/dx = {model.support_radius / model.spacing:g}; " + describe(results)
    mean_m, _, _, lateral_m = results["monaghan1992"]
    mean_s, _, _, lateral_s = results["mueller2003"]
    assert lateral_m < 0.01 and lateral_s < 0.01, msg
    assert abs(mean_m - 1.0) < 0.01, msg
    assert abs(mean_s - 0.5) < 0.03 * 0.5, msg  # the seed's force gives half of grad p / rho in the bulk


# =============================================================================================================
# 4. a resting lattice filling a tank sums to rho0 everywhere (summation density)
# =============================================================================================================
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("boundary_density", ["mirrored", "akinci2012"])
def test_resting_lattice_sums_to_rest_density(device, dim, boundary_density):
    dx = 0.01
    size = (0.1, 0.08) if dim == 2 else (0.06, 0.05, 0.04)
    rho0 = 1000.0
    scene = ws.Scene(dim=dim, spacing=dx, gravity=zeros(dim), rest_density=rho0)
    scene.add_tank(zeros(dim), size)
    scene.add_fluid_block(zeros(dim), size)
    sim = scene.build(device=device, c0=10.0, density="summation", boundary_density=boundary_density)
    state = sim.state
    assert state.particle_count == int(np.prod(np.round(np.array(size) / dx)))
    sim.solver.compute_density(state)
    rho = state.densities.numpy().astype(np.float64)
    pos = state.positions.numpy()[:, :dim]
    err = rho / rho0 - 1.0
    worst = int(np.argmax(np.abs(err)))
    wall_distance = np.minimum(pos, np.array(size) - pos).min(1)
    assert np.abs(err).max() < 0.005, (
        f"max |rho/rho0 - 1| = {np.abs(err).max():.4%} at x = {pos[worst]} (distance to the nearest wall "
        f"{wall_distance[worst]:.4f} m); mean {err.mean():.4%}")


# =============================================================================================================
# 5. hydrostatic tank
# =============================================================================================================
HYDROSTATIC = {
    2: dict(spacing=0.005, tank=((0.0, 0.0), (0.2, 0.2)), block=((0.0, 0.0), (0.2, 0.1)), t_end=0.5),
    3: dict(spacing=0.01, tank=((0.0, 0.0, 0.0), (0.1, 0.2, 0.1)), block=((0.0, 0.0, 0.0), (0.1, 0.1, 0.1)),
            t_end=0.3),
}


@pytest.mark.parametrize("dim", [2, 3])
def test_hydrostatic_tank(device, dim):
    """A tank filled to H = 0.1 m stays at rest: sampled every 0.05 s, the bottom layer's mean pressure is within 5 %
    of hydrostatic, the largest speed below 1 % of sqrt(g H), every particle inside the tank, no clamp.

    The reference is rho0 g (H - y_b), the hydrostatic pressure at the bottom layer's depth (y_b = dx/2 is its mean
    height): against rho0 g H the exact initial state is already 2.5 % (2D) and 5.0 % (3D, dx = 1 cm) low, so a
    5 % band around rho0 g H would pass or fail the t = 0 sample on float rounding."""
    case = HYDROSTATIC[dim]
    dx = case["spacing"]
    rho0, height = 1000.0, 0.1
    gravity = (0.0, -G) + (0.0,) * (dim - 2)
    scene = ws.Scene(dim=dim, spacing=dx, gravity=gravity, rest_density=rho0)
    scene.add_tank(*case["tank"])
    scene.add_fluid_block(*case["block"])
    sim = scene.build(device=device)
    n0 = sim.fluid_count
    lo, hi = np.array(case["tank"][0]), np.array(case["tank"][1])
    bottom0 = sim.positions()[:, 1] < dx
    p_ref = rho0 * G * (height - float(sim.positions()[bottom0, 1].mean()))
    p_flat = rho0 * G * height
    v_ref = math.sqrt(G * height)
    samples = []
    n_samples = int(round(case["t_end"] / 0.05))
    for k in range(n_samples + 1):
        if k > 0:
            sim.advance(0.05)
        pos = sim.positions()
        bottom = pos[:, 1] < dx
        p_bottom = float(sim.pressures()[bottom].mean())
        v_max = float(np.linalg.norm(sim.velocities(), axis=1).max())
        inside = int(np.sum(np.all(np.isfinite(pos), axis=1) & np.all((pos >= lo) & (pos <= hi), axis=1)))
        samples.append((sim.time, p_bottom / p_ref, p_bottom / p_flat, v_max / v_ref, inside))
    report = "\n".join(f"t = {s[0]:.3f} s: p_bottom / (rho0 g (H - y_b)) = {s[1]:.4f} (/ (rho0 g H) = {s[2]:.4f}), "
                       f"v_max / sqrt(g H) = {s[3]:.4%}, inside {s[4]}/{n0}" for s in samples)
    report += f"\nclamped {sim.clamped_count}"
    assert abs(sim.time - case["t_end"]) < 1e-9
    assert sim.fluid_count == n0
    assert all(abs(s[1] - 1.0) < 0.05 for s in samples), report
    assert all(s[3] < 0.01 for s in samples), report
    assert all(s[4] == n0 for s in samples), report
    assert sim.clamped_count == 0, report


# =============================================================================================================
# 6. 2D dam break
# =============================================================================================================
def load_dam_break():
    return load_scene_module(REPO / "scenes" / "dam_break.py")


def test_dam_break_2d_stays_in_tank(device):
    a = 0.1
    scene = load_dam_break().make_scene(dim=2, a=a, spacing=0.004)
    sim = scene.build(device=device)
    n0 = sim.fluid_count
    t_end = 3.0 / math.sqrt(2.0 * G / a)  # T = t sqrt(2 g / a) = 3
    sim.advance(t_end)
    pos = sim.positions()
    lo, hi = np.array(scene.tank.lower), np.array(scene.tank.upper)
    outside = ~(np.all(np.isfinite(pos), axis=1) & np.all((pos >= lo) & (pos <= hi), axis=1))
    front = float(pos[:, 0].max()) / a
    assert sim.time == pytest.approx(t_end, abs=1e-12)
    assert sim.fluid_count == n0
    assert outside.sum() == 0, f"{outside.sum()} particles outside the tank at T = 3, e.g. {pos[outside][:5]}"
    assert sim.clamped_count == 0, f"the safety clamp moved {sim.clamped_count} particles (front Z = {front:.3f})"
    assert front > 1.5  # the column did collapse


# =============================================================================================================
# 7. CPU and CUDA agree
# =============================================================================================================
def small_moving_scene(dim):
    scene = ws.Scene(dim=dim, spacing=0.01)
    scene.add_tank(zeros(dim), (0.1, 0.1) + (0.05,) * (dim - 2))
    scene.add_fluid_block(zeros(dim), (0.05, 0.06) + (0.05,) * (dim - 2),
                          velocity=(0.5, 0.0) + (0.2,) * (dim - 2))
    return scene


def run_substeps(sim, count):
    # Simulation.substep() is a no-op until the clock has an end time ahead (a fresh clock's is 0): set one far away
    sim.clock.end_time.fill_(sim.time + 1.0)
    for _ in range(count):
        sim.substep()


@pytest.mark.parametrize("dim", [2, 3])
def test_cpu_and_cuda_agree(device, dim):
    if wp.get_cuda_device_count() == 0:
        pytest.skip("no CUDA device: nothing to compare the CPU against")
    if device == "cpu":
        pytest.skip("the comparison runs under the cuda:0 parametrisation")
    if not wp.is_cpu_available():
        pytest.skip("this Warp install has no CPU compiler (a GPU-only build): no CPU run to compare with")
    sims = {d: small_moving_scene(dim).build(device=d) for d in ("cpu", device)}
    for sim in sims.values():
        run_substeps(sim, 10)
    cpu, gpu = sims["cpu"], sims[device]
    assert cpu.substeps == gpu.substeps == 10
    assert cpu.time == pytest.approx(gpu.time, rel=1e-5)
    moved = np.abs(cpu.positions() - small_moving_scene(dim).build(device="cpu").positions()).max()
    assert moved > 1e-4  # the particles did move
    np.testing.assert_allclose(gpu.positions(), cpu.positions(), rtol=0.0, atol=1e-5 * 0.1)
    np.testing.assert_allclose(gpu.velocities(), cpu.velocities(), rtol=0.0, atol=1e-3 * 0.5)


# =============================================================================================================
# 8. end times are hit exactly
# =============================================================================================================
def test_frame_end_time_is_exact(device):
    scene = ws.Scene(dim=2, spacing=0.005)
    scene.add_tank((0.0, 0.0), (0.05, 0.05))
    scene.add_fluid_block((0.0, 0.0), (0.05, 0.025))
    sim = scene.build(device=device)
    sim.advance(0.0123)
    assert sim.substeps > 1
    assert sim.time == 0.0123
    sim2 = scene.build(device=device)
    for _ in range(3):
        sim2.advance(1.0 / 30.0)
    assert abs(sim2.time - 3.0 / 30.0) < 1e-12
    sim2.advance_to(0.25)
    assert sim2.time == 0.25


def tank_simulation(device, **numerics):
    scene = ws.Scene(dim=2, spacing=0.005)
    scene.add_tank((0.0, 0.0), (0.05, 0.05))
    scene.add_fluid_block((0.0, 0.0), (0.05, 0.025), velocity=(0.3, 0.0))
    return scene.build(device=device, **numerics)


@pytest.mark.parametrize("clock_in_kick", [True, False])
def test_clocked_step_takes_the_cfl_step_and_lands_on_the_end_time(device, clock_in_kick):
    """Whether the kick computes the CFL step and the continuity pass advances the clock or a kernel of its own does
    both: the recorded step is the criteria's (Monaghan 1992) from this substep's largest speed and acceleration, the
    kick moves the particles by it as a fixed step of that size does, and a step clipped to the end time lands on it
    exactly."""
    sim = tank_simulation(device)
    solver, m, n = sim.solver, sim.model, sim.model.numerics
    solver.clock_in_kick = clock_in_kick
    clock = ws.Clock(device)
    clock.set_end_time(1.0)
    start = sim.state
    clocked, fixed = start.clone(), start.clone()
    solver.step(start, clocked, None, clock=clock)
    v_max = float(solver.max_speed.numpy()[0])
    a_max = float(solver.max_acceleration.numpy()[0])
    length, c0 = m.smoothing_length, m.speed_of_sound
    expected = min(n.cfl * length / (c0 + v_max), n.max_dt, n.force_factor * math.sqrt(length / a_max))
    dt = float(clock.dt.numpy()[0])
    assert float(clock.cfl_dt.numpy()[0]) == dt == pytest.approx(expected, rel=1e-6)
    assert int(clock.substeps.numpy()[0]) == 1 and int(clock.running.numpy()[0]) == 1
    assert clock.time.numpy()[0] == np.float64(np.float32(dt))
    solver.step(start, fixed, dt)
    np.testing.assert_array_equal(fixed.positions.numpy(), clocked.positions.numpy())
    np.testing.assert_array_equal(fixed.densities.numpy(), clocked.densities.numpy())
    # 1.5 steps before the end: half of what remains (two even steps, not a step and a sliver), then the rest
    t = float(clock.time.numpy()[0])
    end = t + 1.5 * dt
    clock.set_end_time(end)
    solver.step(clocked, fixed, None, clock=clock)
    assert float(clock.dt.numpy()[0]) == pytest.approx(0.75 * dt, rel=1e-6)
    solver.step(fixed, clocked, None, clock=clock)
    assert clock.time.numpy()[0] == end and int(clock.running.numpy()[0]) == 0
    assert int(clock.substeps.numpy()[0]) == 3
    solver.step(clocked, fixed, None, clock=clock)  # at the end time: no step
    assert float(clock.dt.numpy()[0]) == 0.0 and int(clock.substeps.numpy()[0]) == 3
    np.testing.assert_array_equal(fixed.positions.numpy(), clocked.positions.numpy())


def test_time_step_in_the_kick_gives_the_same_run(device):
    """The clock kept by the kick and the continuity pass, and by the one-thread kernel: the same bits."""
    runs = []
    for clock_in_kick in (True, False):
        sim = tank_simulation(device)
        sim.solver.clock_in_kick = clock_in_kick
        sim.advance(0.02)
        runs.append((sim.time, sim.substeps, sim.positions(), sim.velocities(), sim.state.densities.numpy()))
    fused, separate = runs
    assert fused[0] == separate[0] == 0.02 and fused[1] == separate[1] > 5
    for a, b in zip(fused[2:], separate[2:]):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("neighbour_list", [True, False])
def test_continuity_density_pressures_follow_the_state_equation(device, neighbour_list):
    """p_i = B ((rho_i / rho0)^7 - 1) (Becker & Teschner 2007, Eq. 6) of the integrated densities, whether the state
    equation runs in the neighbour list's gather launch or in a pass of its own."""
    sim = tank_simulation(device, neighbour_list=neighbour_list)
    sim.advance(0.01)
    state, m = sim.state, sim.model
    state.pressures.zero_()
    sim.solver.compute_density(state)
    rho = state.densities.numpy().astype(np.float64)
    b = float(m.coefficients.stiffness.numpy()[0])
    expected = b * ((rho / m.rest_density) ** 7 - 1.0)
    assert np.abs(rho - m.rest_density).max() > 0.1  # the column is compressed: the pressures are not all zero
    np.testing.assert_allclose(state.pressures.numpy(), expected, rtol=1e-4, atol=1e-4 * np.abs(expected).max())
