"""Prescribed motion of solids (warpsph.motion, warpsph.boundary.moving): the device evaluation against the host's
and against finite differences of its own positions, serialisation, input checks, a tank in uniform translation,
a fast paddle that must keep the fluid out, checkpoints, and that static scenes launch none of it."""

import numpy as np
import pytest
import warp as wp

import warpsph as ws
from warpsph import motion
from warpsph.boundary import moving
from warpsph.launches import recording_launches

MOTION_KERNELS = {"evaluate_poses", "move_walls", "advance_time", "wall_speeds", "mark_wall_cells",
                  "dilate_wall_cells", "merge_wall_cells"}

MOTIONS = {
    "oscillation": motion.Oscillation((1.0, 2.0, 0.5), 0.05, 1.3, phase=0.4),
    "rotation": motion.Rotation((0.2, 1.0, -0.3), 2.5, (0.1, 0.2, 0.3)),
    "keyframes": motion.Keyframes([0.0, 0.4, 1.0], [[0.0, 0.0, 0.0], [0.1, 0.05, 0.0], [0.1, 0.2, -0.1]],
                                  [[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, np.sin(0.3), np.cos(0.3)],
                                   np.array([np.sin(0.2), 0.0, np.sin(0.3), np.cos(0.3)])
                                   / np.linalg.norm([np.sin(0.2), 0.0, np.sin(0.3), np.cos(0.3)])],
                                  center=(0.3, 0.1, 0.0)),
    "composed": motion.Rotation("y", -3.0, (0.2, 0.0, 0.2)) + motion.Oscillation("x", 0.02, 2.0)
    + motion.Rotation("z", 1.0, (0.0, 0.0, 0.0)),
}


def _device_points(m, times, points, normals, device):
    """Positions, velocities, accelerations (m, m/s, m/s^2) and normals of ``points`` under ``m`` at ``times`` (s),
    from the device kernels (float32), as (T, n, 3) float64 arrays."""
    table = moving.motion_table([m], device)
    n = len(points)
    poses = wp.zeros(1, dtype=moving.RigidPose, device=device)
    indices = wp.array(np.arange(n, dtype=np.int32), dtype=wp.int32, device=device)
    slots = wp.zeros(n, dtype=wp.int32, device=device)
    rest = wp.array(points.astype(np.float32), dtype=wp.vec3, device=device)
    rest_n = wp.array(normals.astype(np.float32), dtype=wp.vec3, device=device)
    out = [wp.zeros(n, dtype=wp.vec3, device=device) for _ in range(4)]
    time = wp.zeros(1, dtype=wp.float64, device=device)
    results = [[], [], [], []]
    for t in times:
        time.fill_(float(t))
        wp.launch(moving.evaluate_poses, dim=1, inputs=[table, time, poses], device=device)
        wp.launch(moving.move_walls, dim=n, inputs=[poses, indices, slots, rest, rest_n, out[0], out[1], out[2],
                                                    out[3]], device=device)
        for r, a in zip(results, (out[0], out[2], out[3], out[1])):
            r.append(a.numpy().astype(np.float64))
    return [np.array(r) for r in results]


@pytest.mark.parametrize("name", sorted(MOTIONS))
def test_device_motion_matches_host_and_finite_differences(device, name):
    """At times inside the keyframes' segments, the device's positions equal the host Pose's (float32), its
    velocities the central difference of its positions and its accelerations their second difference."""
    m = MOTIONS[name]
    rng = np.random.default_rng(3)
    points = rng.uniform(-0.3, 0.5, size=(16, 3))
    normals = rng.normal(size=(16, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    for t in (0.17, 0.63, 0.91):
        dv, da = 1e-3, 1e-2
        x, v, a, n = _device_points(m, [t, t - dv, t + dv, t - da, t + da], points, normals, device)
        pose = m.pose(t)
        np.testing.assert_allclose(x[0], pose.apply(points), atol=2e-6)
        np.testing.assert_allclose(v[0], pose.point_velocities(points), atol=2e-5)
        np.testing.assert_allclose(a[0], pose.point_accelerations(points), atol=2e-4)
        np.testing.assert_allclose(n[0], normals @ pose.rotation.T, atol=2e-6)
        scale_v = 1.0 + np.abs(v[0]).max()
        scale_a = 1.0 + np.abs(a[0]).max()
        np.testing.assert_allclose(v[0], (x[2] - x[1]) / (2 * dv), atol=2e-3 * scale_v)
        np.testing.assert_allclose(a[0], (x[4] - 2 * x[0] + x[3]) / da**2, atol=1e-2 * scale_a)


def test_oscillation_stops_after_its_duration_and_keyframes_hold_outside_their_times():
    osc = motion.Oscillation("x", 0.1, 2.0, duration=1.0)  # two whole periods: back at rest
    after = osc.pose(1.5)
    assert np.allclose(after.translation, 0.0, atol=1e-12) and not np.any(after.velocity)
    keys = motion.Keyframes([1.0, 2.0], [[0.0, 0.0], [1.0, 0.0]])
    assert np.allclose(keys.pose(0.5).translation, 0.0) and not np.any(keys.pose(0.5).velocity)
    assert np.allclose(keys.pose(1.0).velocity, (1.0, 0.0, 0.0))  # the segment's velocity from its first key
    assert np.allclose(keys.pose(3.0).translation, (1.0, 0.0, 0.0)) and not np.any(keys.pose(3.0).velocity)


def test_composition_order_is_first_then_second():
    """Rotation(z, 90 deg after 1 s) + translation by +x: a point at the origin's side (1, 0) turns to (0, 1) and
    is then shifted: (1, 1); the other order shifts first and turns the shifted point."""
    rot = motion.Rotation("z", np.pi / 2, (0.0, 0.0))
    shift = motion.Keyframes([0.0, 1.0], [[0.0, 0.0], [1.0, 0.0]])
    p = np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose((rot + shift).pose(1.0).apply(p), (1.0, 1.0, 0.0), atol=1e-12)
    np.testing.assert_allclose((shift + rot).pose(1.0).apply(p), (0.0, 2.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(motion.Compose(rot, shift).pose(1.0).apply(p), (rot + shift).pose(1.0).apply(p))


def test_motions_round_trip_through_the_scene_dict():
    scene = ws.Scene(dim=2, spacing=0.01)
    tank_motion = motion.Oscillation("x", 0.01, 1.5, duration=2.0)
    paddle = motion.Rotation("z", 3.0, (0.1, 0.1)) + motion.Keyframes([0.0, 1.0], [[0.0, 0.0], [0.0, 0.01]],
                                                                       [0.0, 0.2])
    scene.add_tank((0.0, 0.0), (0.3, 0.3), motion=tank_motion)
    scene.add_obstacle_box((0.05, 0.08), (0.15, 0.12), motion=paddle)
    scene.add_obstacle_box((0.2, 0.0), (0.25, 0.05))
    d = scene.to_dict()
    again = ws.Scene.from_dict(d)
    assert again.tank.motion == tank_motion and again.obstacles[0].motion == paddle
    assert again.obstacles[1].motion is None and "motion" not in d["obstacles"][1]
    assert again.to_dict() == d
    assert "motion" not in ws.Scene(dim=2).add_tank((0, 0), (1, 1)).to_dict()["tank"]  # static dicts unchanged


@pytest.mark.parametrize("make, match", [
    (lambda: motion.Oscillation("x", 0.1, 0.0), "frequency"),
    (lambda: motion.Oscillation("w", 0.1, 1.0), "axis"),
    (lambda: motion.Oscillation("x", -0.1, 1.0), "amplitude"),
    (lambda: motion.Rotation((0, 0, 0), 1.0, (0, 0)), "axis"),
    (lambda: motion.Rotation("z", float("nan"), (0, 0)), "angular_velocity"),
    (lambda: motion.Keyframes([0.0, 0.0], None), "times"),
    (lambda: motion.Keyframes([0.0, 1.0], [[0.0, 0.0]]), "translations"),
    (lambda: motion.Keyframes([0.0, 1.0], None, [[0, 0, 0, 2.0], [0, 0, 0, 1.0]]), "rotations"),
])
def test_bad_motions_are_refused(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_scene_checks_motions():
    scene = ws.Scene(dim=2, spacing=0.01)
    with pytest.raises(ValueError, match="motion"):
        scene.add_tank((0, 0), (1, 1), motion="oscillate")
    with pytest.raises(ValueError, match="2D"):
        scene.add_obstacle_box((0.1, 0.1), (0.2, 0.2), motion=motion.Rotation("x", 1.0, (0.15, 0.15)))
    periodic = ws.Scene(dim=2, spacing=0.01, periodic=("x",))
    with pytest.raises(ValueError, match="periodic"):
        periodic.add_tank((0, 0), (1, 1), motion=motion.Oscillation("x", 0.01, 1.0))
    scene.add_tank((0, 0), (0.2, 0.2))
    scene.add_obstacle_box((0.1, 0.1), (0.15, 0.15), motion=motion.Oscillation("y", 0.01, 1.0))
    scene.add_fluid_block((0, 0), (0.1, 0.1))
    with pytest.raises(ValueError, match="neighbour_skin"):
        scene.build(device="cpu", neighbour_skin=0.2)


def _tank(U, moving_tank: bool):
    scene = ws.Scene(dim=2, spacing=0.01)
    mot = motion.Keyframes([0.0, 100.0], [[0.0, 0.0], [100.0 * U, 0.0]]) if moving_tank else None
    scene.add_tank((0.0, 0.0), (0.2, 0.2), motion=mot)
    scene.add_fluid_block((0.0, 0.0), (0.2, 0.1), velocity=(U, 0.0) if moving_tank else None)
    return scene


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_tank_in_uniform_translation_keeps_its_fluid_at_rest_relative_to_it(solver):
    """Galilean invariance: a tank moving at U with its fluid moving along is the resting tank seen from a moving
    frame. The relative velocities and positions stay those of the resting tank (which has its own small start
    noise), and the tank did move. DFSPH's solve leaves velocities of order density_tolerance h / dt (4e-3 m/s here)
    whose realisation differs between the frames (their sums round differently), so they may add to the resting
    tank's noise: within 1 % of U on top of it (walls seen at rest while they move would give tenths of U)."""
    U = 0.5
    sim = _tank(U, True).build(device="cpu", solver=solver)
    ref = _tank(U, False).build(device="cpu", solver=solver)
    sim.advance(0.1)
    ref.advance(0.1)
    relative = sim.velocities() - np.array([U, 0.0])
    noise = np.abs(ref.velocities()).max()
    allowance = 1e-4 if solver == "wcsph" else 0.01 * U
    assert np.abs(relative).max() <= 1.5 * noise + allowance, (np.abs(relative).max(), noise)
    np.testing.assert_allclose(sim.positions() - np.array([U * sim.time, 0.0]), ref.positions(), atol=1e-4)
    sim.model.moving.update(sim.clock.time)  # a step places the walls at its start: bring them to the end
    walls = sim.model.boundary_positions.numpy()[:, 0].mean() - ref.model.boundary_positions.numpy()[:, 0].mean()
    assert walls == pytest.approx(U * sim.time, abs=1e-4)
    assert sim.clamped_count == 0


def _paddle_scene(spin: float):
    scene = ws.Scene(dim=2, spacing=0.01)
    scene.add_tank((0.0, 0.0), (0.3, 0.3))
    paddle = motion.Rotation("z", spin, (0.15, 0.15))
    scene.add_obstacle_box((0.07, 0.13), (0.23, 0.17), motion=paddle)
    for lo, hi in (((0.0, 0.0), (0.3, 0.13)), ((0.0, 0.17), (0.3, 0.27)), ((0.0, 0.13), (0.07, 0.17)),
                   ((0.23, 0.13), (0.3, 0.17))):
        scene.add_fluid_block(lo, hi)
    return scene, paddle


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_fast_paddle_keeps_every_fluid_particle_out(solver):
    """A paddle 16 cm long spinning at 20 rad/s (tip speed 1.6 m/s, about 4 times the fluid's free-fall speed):
    no fluid particle is ever inside its current box (checked every 4 substeps in its rest frame, and by the
    simulation's own count), while it turns by more than half a radian."""
    scene, paddle = _paddle_scene(20.0)
    sim = scene.build(device="cpu", solver=solver)
    lo, hi = np.array([0.07, 0.13]), np.array([0.23, 0.17])
    worst = 0
    while sim.time < 0.03:
        for _ in range(4):
            sim.substep()
        pose = paddle.pose(sim.time)
        x = np.zeros((sim.fluid_count, 3))
        x[:, :2] = sim.positions()
        rest = (x - pose.translation) @ pose.rotation  # R^T (x - d)
        worst = max(worst, int(np.all((rest[:, :2] > lo) & (rest[:, :2] < hi), axis=1).sum()))
        sim.check_divergence()
    assert 20.0 * sim.time > 0.5
    assert worst == 0 and sim.obstacle_penetrations == 0
    assert np.abs(sim.velocities()).max() > 0.5  # the paddle drives the fluid


def test_particles_inside_a_moving_box_are_counted():
    """The simulation's count tests a moving box where it is now (in its rest frame)."""
    scene, paddle = _paddle_scene(np.pi / 2)  # a quarter turn after 1 s
    sim = scene.build(device="cpu")
    sim.clock.time.fill_(1.0)  # the paddle now stands upright: x in [0.13, 0.17], y in [0.07, 0.23]
    x = sim.state.positions.numpy()
    x[:] = (0.02, 0.02, 0.0)  # all in a corner, but for
    x[:2] = [(0.15, 0.08, 0.0), (0.15, 0.22, 0.0)]  # inside the upright paddle, outside the lying one
    x[2] = (0.08, 0.15, 0.0)  # inside the lying paddle only
    sim.state.positions.assign(x)
    sim.check_divergence()
    assert sim.obstacle_penetrations == 2


def test_checkpoint_of_a_moving_scene_resumes_bitwise(tmp_path):
    scene, _ = _paddle_scene(5.0)
    sim = scene.build(device="cpu")
    for _ in range(10):
        sim.substep()
    sim.save(tmp_path / "c.npz")
    for _ in range(10):
        sim.substep()
    resumed = ws.Simulation.load(tmp_path / "c.npz", device="cpu")
    for _ in range(10):
        resumed.substep()
    assert resumed.scene.obstacles[0].motion == scene.obstacles[0].motion
    np.testing.assert_array_equal(resumed.positions(), sim.positions())
    np.testing.assert_array_equal(resumed.velocities(), sim.velocities())


def _box_scene(obstacle_motion):
    scene = ws.Scene(dim=2, spacing=0.02)
    scene.add_tank((0.0, 0.0), (0.2, 0.2))
    scene.add_obstacle_box((0.12, 0.0), (0.16, 0.06), motion=obstacle_motion)
    scene.add_fluid_block((0.0, 0.0), (0.1, 0.1))
    return scene


def _launched_motion_kernels(sim, substeps: int) -> set:
    with recording_launches() as log:
        for _ in range(substeps):
            sim.substep()
    assert log
    names = {r.kernel for r in log}
    return {k for k in MOTION_KERNELS if any(k in name for name in names)}


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_static_scene_launches_no_motion_kernel_and_a_moving_one_does(solver):
    sim = _box_scene(None).build(device="cpu", solver=solver)
    assert not sim.model.config.moving_walls and sim.model.moving is None
    assert _launched_motion_kernels(sim, 3) == set()
    sim = _box_scene(motion.Oscillation("x", 0.01, 1.0)).build(device="cpu", solver=solver)
    assert sim.model.config.moving_walls
    assert {"evaluate_poses", "move_walls", "wall_speeds", "mark_wall_cells", "dilate_wall_cells",
            "merge_wall_cells"} <= _launched_motion_kernels(sim, 1)


def test_step_without_a_clock_keeps_its_own_motion_time():
    scene, paddle = _paddle_scene(2.0)
    sim = scene.build(device="cpu")
    solver, state, nxt = sim.solver, sim.state, sim.state.clone()
    for _ in range(3):
        solver.step(state, nxt, 1e-4)
        state, nxt = nxt, state
    assert solver.motion_time.numpy()[0] == pytest.approx(3e-4)
    rest = sim.model.moving.rest_positions.numpy()
    rows = sim.model.moving.indices.numpy()
    expected = paddle.pose(2e-4).apply(rest.astype(np.float64))  # the last step placed the walls at its start
    np.testing.assert_allclose(sim.model.boundary_positions.numpy()[rows], expected, atol=1e-6)


def test_keyframes_from_usd_follow_the_prim(tmp_path):
    pytest.importorskip("pxr")
    from pxr import Gf, Usd, UsdGeom
    path = str(tmp_path / "anim.usda")
    stage = Usd.Stage.CreateNew(path)
    stage.SetTimeCodesPerSecond(10.0)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)  # centimetres
    xf = UsdGeom.Xform.Define(stage, "/World/Paddle")
    translate = xf.AddTranslateOp()
    rotate = xf.AddRotateZOp()
    for code, (tx, angle) in {0: (50.0, 0.0), 10: (60.0, 90.0), 20: (60.0, 180.0)}.items():
        translate.Set(Gf.Vec3d(tx, 20.0, 0.0), code)
        rotate.Set(angle, code)
    stage.GetRootLayer().Save()
    keys = motion.Keyframes.from_usd(path, "/World/Paddle")
    assert keys.times[0] == 0.0 and keys.times[-1] == pytest.approx(2.0)
    pivot = np.array([0.5, 0.2, 0.0])  # the prim's origin at the first sample, m
    np.testing.assert_allclose(keys.center, pivot)
    p = pivot + np.array([0.1, 0.0, 0.0])  # 10 cm along the paddle
    # at t = 1 s (time code 10): the pivot moved 10 cm in x, the paddle turned 90 degrees about it
    np.testing.assert_allclose(keys.pose(1.0).apply(p), (0.6, 0.3, 0.0), atol=1e-9)
    np.testing.assert_allclose(keys.pose(2.0).apply(p), (0.5, 0.2, 0.0), atol=1e-9)
    with pytest.raises(ValueError, match="no prim"):
        motion.Keyframes.from_usd(path, "/World/Nothing")


def test_usd_cache_carries_each_moving_colliders_transform(tmp_path):
    """Simulation.run writes a moving collider's pose as its prim's time-sampled xformOp:transform, one sample per
    frame: the rest geometry it authors, moved by the transform, is the solid where its motion has it then."""
    pytest.importorskip("pxr")
    from pxr import Usd, UsdGeom

    scene, paddle = _paddle_scene(3.0)
    sim = scene.build(device="cpu")
    sim.run(0.1, fps=20, out=tmp_path / "c.usda", progress=False)
    stage = Usd.Stage.Open(str(tmp_path / "c.usda"))
    prim = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Colliders/Obstacle_0"))
    (op,) = prim.GetOrderedXformOps()
    assert op.GetAttr().GetTimeSamples() == [0.0, 1.0, 2.0]
    tip = np.array([0.23, 0.17, 0.0])  # a corner of the paddle at rest
    for frame in (0, 1, 2):
        matrix = np.array(prim.ComputeLocalToWorldTransform(frame)).T  # USD's row vectors
        np.testing.assert_allclose((matrix @ np.append(tip, 1.0))[:3], paddle.pose(frame / 20).apply(tip), atol=1e-9)
    assert not UsdGeom.Xformable(stage.GetPrimAtPath("/World/Colliders/Tank")).GetOrderedXformOps()  # static


@pytest.mark.parametrize("wall_sums", ["gather", "fixed_point"])
def test_tank_in_uniform_translation_with_the_other_wall_sums(wall_sums):
    """The same Galilean check through the gather and the fixed-point forms of the wall extrapolation (WCSPH)."""
    U = 0.5
    sim = _tank(U, True).build(device="cpu", wall_sums=wall_sums)
    ref = _tank(U, False).build(device="cpu", wall_sums=wall_sums)
    sim.advance(0.05)
    ref.advance(0.05)
    noise = np.abs(ref.velocities()).max()
    assert np.abs(sim.velocities() - np.array([U, 0.0])).max() <= 1.5 * noise + 1e-4


@pytest.mark.parametrize("wall_sums", ["scatter", "gather", "fixed_point"])
def test_wall_pressure_takes_the_walls_acceleration(wall_sums):
    """Adami et al. 2012 Eq. 27 with g - a_w: a tank accelerating downwards at g (its floor in free fall) gives its
    wall particles the plain Shepard average of the fluid's pressure, as walls at rest without gravity do, and not
    the hydrostatic increment that walls at rest under gravity add."""
    f = 50.0
    amplitude = 9.81 / (2 * np.pi * f) ** 2  # a = -A omega^2 at phase pi/2: -g along y at t = 0 (A = 0.1 mm)
    falling = ws.Scene(dim=2, spacing=0.01)
    falling.add_tank((0.0, 0.0), (0.2, 0.2), motion=motion.Oscillation("y", amplitude, f, phase=np.pi / 2))
    falling.add_fluid_block((0.0, 0.0), (0.2, 0.1))
    weightless = ws.Scene(dim=2, spacing=0.01, gravity=(0.0, 0.0))
    weightless.add_tank((0.0, 0.0), (0.2, 0.2))
    weightless.add_fluid_block((0.0, 0.0), (0.2, 0.1))
    resting = ws.Scene(dim=2, spacing=0.01)
    resting.add_tank((0.0, 0.0), (0.2, 0.2))
    resting.add_fluid_block((0.0, 0.0), (0.2, 0.1))
    sims = [s.build(device="cpu", wall_sums=wall_sums, c0=14.0) for s in (falling, weightless, resting)]
    sims[0].model.moving.update(sims[0].clock.time)
    assert sims[0].model.moving.accelerations.numpy()[:, 1].min() == pytest.approx(-9.81, rel=1e-5)
    walls = []
    for sim in sims:
        sim.state.assign(sims[2].state)  # one fluid state for the three
        sim.solver.compute_density(sim.state)
        sim.solver.compute_accelerations(sim.state)
        rest = moving.rest_boundary_positions(sim.model)  # the models order their walls by their own grids
        order = np.lexsort((rest[:, 0], rest[:, 1]))
        walls.append(sim.solver.boundary_pressures.numpy()[order])
    rest = moving.rest_boundary_positions(sims[2].model)
    rest = rest[np.lexsort((rest[:, 0], rest[:, 1]))]
    floor = (np.abs(rest[:, 1] + 0.005) < 1e-4) & (rest[:, 0] > 0.0) & (rest[:, 0] < 0.2)  # the floor's first layer
    assert floor.sum() == 20
    scale = 1000 * 9.81 * 0.1
    np.testing.assert_allclose(walls[0][floor], walls[1][floor], atol=2e-3 * scale)
    assert np.abs(walls[2][floor] - walls[1][floor]).max() > 0.05 * scale


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_moving_solids_keep_their_wall_pairs_in_frame_graphs(device, solver):
    """A run replayed from captured graphs (``frame_graphs``) rebuilds the walls' grid in every substep, after the
    fluid's: every listed fluid-wall pair lies within h and the run ends where plain substeps do. (Warp's
    HashGrid.build replays a shared host copy of the descriptor, warpsph.neighbours.grid: without the restore the
    walls' grid replayed as the fluid's on CUDA, and a wave tank kept 212 of 6472 wall pairs.)"""
    sims = [_box_scene(motion.Oscillation("x", 0.01, 1.0)).build(device=device, solver=solver, reorder_every=0)
            for _ in range(2)]
    sims[0].frame_graphs, sims[1].frame_graphs = True, False
    for sim in sims:
        sim.advance_to(0.02)
    nl = sims[0].solver.search.neighbour_list
    # the list of the run's last substep, on that substep's positions (the State before it) and walls
    x_last, walls = sims[0]._next.positions.numpy(), sims[0].model.boundary_positions.numpy()
    entries, counts = nl.entries.numpy(), nl.wall_counts.numpy()
    slots = entries.shape[0]
    pairs = [(i, entries[slots - 1 - s, i]) for i in range(len(x_last)) for s in range(counts[i])]
    assert len(pairs) > 0
    assert all(0 <= k < len(walls) and np.linalg.norm(x_last[i] - walls[k]) < 1.0001 * sims[0].model.support_radius
               for i, k in pairs)
    np.testing.assert_array_equal(sims[0].positions(), sims[1].positions())


def test_interleaved_simulations_in_frame_graphs_end_where_each_alone_does(device):
    """Two simulations advanced in turn, each replaying its graphs after the other's grid builds, end where each
    does alone (each replay restores its own grids' descriptors)."""
    def scenes():
        return (_box_scene(motion.Oscillation("x", 0.01, 1.0)), _tank(0.0, False))

    times = (0.005, 0.01, 0.015, 0.02)
    alone = []
    for scene in scenes():
        sim = scene.build(device=device, reorder_every=0)
        sim.frame_graphs = True
        for t in times:
            sim.advance_to(t)
        alone.append(sim.positions())
    pair = [scene.build(device=device, reorder_every=0) for scene in scenes()]
    for sim in pair:
        sim.frame_graphs = True
    for t in times:
        for sim in pair:
            sim.advance_to(t)
    for sim, reference in zip(pair, alone):
        np.testing.assert_array_equal(sim.positions(), reference)
