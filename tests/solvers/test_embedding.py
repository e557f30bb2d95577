"""Embedding contract: steps on user-owned arrays, no allocation or host sync in a step, graph capture and
capture_while frames, the public wp.funcs, and wp.Tape gradients checked against central finite differences."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest
import warp as wp
from warp._src import context as _wp_context
from warp._src import types as _wp_types

import warpsph as ws

DT = 2.0e-4  # s, below the CFL step of the small tanks here (~4e-4 s)


def small_tank(device, density="continuity", kinematic_viscosity=1.0e-6, tank=True, block=(0.08, 0.08), **numerics):
    """64 fluid particles (dx = 1 cm) in a closed 2D tank: a test problem that steps in milliseconds."""
    scene = ws.Scene(dim=2, spacing=0.01, kinematic_viscosity=kinematic_viscosity)
    if tank:
        scene.add_tank((0.0, 0.0), (0.12, 0.1))
    scene.add_fluid_block((0.0, 0.0), block)
    if not tank:
        numerics.setdefault("c0", 12.5)
    return scene.build(device=device, density=density, **numerics)


@contextlib.contextmanager
def forbid_allocation_and_host_sync():
    """Any wp.array allocation (wp.zeros/empty/array/clone...), device synchronisation or device-to-host read inside
    the block raises AssertionError."""
    def fail(what):
        def raiser(*args, **kwargs):
            raise AssertionError(f"{what} during a solver step")
        return raiser
    patches = [(_wp_types.array, "_init_new", fail("array allocation")),
               (_wp_types.array, "_init_from_data", fail("array allocation from data")),
               (_wp_types.array, "numpy", fail("host read (array.numpy)")),
               (wp, "synchronize", fail("wp.synchronize")), (wp, "synchronize_device", fail("wp.synchronize_device")),
               (wp, "synchronize_stream", fail("wp.synchronize_stream")),
               (_wp_context, "synchronize", fail("synchronize")),
               (_wp_context, "synchronize_device", fail("synchronize_device")),
               (_wp_context, "synchronize_stream", fail("synchronize_stream"))]
    saved = [(obj, name, getattr(obj, name)) for obj, name, _ in patches]
    try:
        for obj, name, new in patches:
            setattr(obj, name, new)
        yield
    finally:
        for obj, name, old in saved:
            setattr(obj, name, old)


# ---- 1-2: the low-level step on user-owned arrays -------------------------------------------------------------------
@pytest.mark.parametrize("density", ["continuity", "summation"])
def test_step_on_user_arrays_in_place_without_allocation_or_sync(device, density):
    """A State wrapping arrays the user allocated (one of them seen through DLPack) is stepped in place: the user's
    buffers hold the new state, identical to a step of the scene's own State; the step allocates no array, never
    synchronises and never reads back to the host, and every pointer stays the same."""
    sim = small_tank(device, density=density)
    ref_out = sim.state.clone()
    sim.solver.step(sim.state, ref_out, DT)

    user = small_tank(device, density=density)
    init = user.state
    pos_owner = wp.array(init.positions.numpy(), dtype=wp.vec3, device=device)  # "another library's" buffer
    positions = wp.from_dlpack(wp.to_dlpack(pos_owner), dtype=wp.vec3)  # zero-copy view, as of a torch tensor
    velocities = wp.array(init.velocities.numpy(), dtype=wp.float32, device=device)  # a plain (N, 3) float32 buffer
    state_in = ws.State(positions, velocities, wp.clone(init.masses), wp.clone(init.ids),
                        densities=wp.clone(init.densities))
    assert state_in.positions.ptr == pos_owner.ptr and state_in.velocities.ptr == velocities.ptr
    out_arrays = [wp.zeros_like(a) for a in (init.positions, init.velocities, init.masses, init.ids, init.densities)]
    state_out = ws.State(*out_arrays[:4], densities=out_arrays[4])
    assert state_out.positions is out_arrays[0]  # wrapped, not copied
    ptrs = [a.ptr for a in out_arrays] + [positions.ptr]
    user.solver.step(state_in, state_out, DT)  # compiles/loads kernels outside the guarded block
    dt = wp.array([DT], dtype=wp.float32, device=device)
    with forbid_allocation_and_host_sync():
        user.solver.step(state_in, state_out, dt)
        user.solver.step(state_in, state_out, DT)  # a Python float dt is fill_-ed into scratch, not allocated
    assert [a.ptr for a in out_arrays] + [positions.ptr] == ptrs
    np.testing.assert_array_equal(out_arrays[0].numpy(), ref_out.positions.numpy())
    np.testing.assert_array_equal(out_arrays[1].numpy(), ref_out.velocities.numpy())
    np.testing.assert_array_equal(out_arrays[3].numpy(), ref_out.ids.numpy())
    assert np.abs(out_arrays[1].numpy()).max() > 0.0  # the step did something (gravity at least)
    if density == "continuity":
        np.testing.assert_array_equal(out_arrays[4].numpy(), ref_out.densities.numpy())


def test_numpy_buffer_is_written_without_copy():
    """On the CPU a State can view numpy memory (wp.array(..., copy=False)): the step's result appears in the numpy
    arrays the user holds, with no copy back."""
    sim = small_tank("cpu")
    reference = sim.state.clone()
    sim.solver.step(sim.state, reference, DT)
    n = sim.fluid_count
    x_np = np.zeros((n, 3), dtype=np.float32)
    v_np = np.zeros((n, 3), dtype=np.float32)
    out = ws.State(wp.array(x_np, dtype=wp.vec3, device="cpu", copy=False),
                   wp.array(v_np, dtype=wp.vec3, device="cpu", copy=False),
                   wp.zeros(n, dtype=wp.float32, device="cpu"), wp.zeros(n, dtype=wp.int32, device="cpu"))
    sim.solver.step(sim.state, out, DT)
    np.testing.assert_array_equal(x_np, reference.positions.numpy())
    np.testing.assert_array_equal(v_np, reference.velocities.numpy())
    assert np.abs(v_np).max() > 0.0


def test_external_accelerations_from_a_user_kernel_enter_exactly(device):
    """A per-particle acceleration field filled by the user's own kernel changes v_{n+1} by exactly dt a_ext and
    x_{n+1} by dt^2 a_ext (symplectic Euler), relative to the same step without it."""
    sim = small_tank(device)
    n = sim.fluid_count

    @wp.kernel
    def swirl(x: wp.array(dtype=wp.vec3), a: wp.array(dtype=wp.vec3)):
        i = wp.tid()
        p = x[i]
        a[i] = wp.vec3(-3.0 * wp.sin(40.0 * p[1]), 2.0 * wp.cos(40.0 * p[0]), 0.0)  # m/s^2

    ext = wp.zeros(n, dtype=wp.vec3, device=device)
    wp.launch(swirl, dim=n, inputs=[sim.state.positions, ext], device=device)
    plain, forced = sim.state.clone(), sim.state.clone()
    sim.solver.step(sim.state, plain, DT)
    sim.solver.set_external_accelerations(ext)
    sim.solver.step(sim.state, forced, DT)
    a = ext.numpy().astype(np.float64)
    dv = forced.velocities.numpy().astype(np.float64) - plain.velocities.numpy()
    dx = forced.positions.numpy().astype(np.float64) - plain.positions.numpy()
    np.testing.assert_allclose(dv, DT * a, rtol=0, atol=2e-8)  # float32 v ~ 2e-3 m/s: ulp 2e-10
    np.testing.assert_allclose(dx, DT * DT * a, rtol=0, atol=1e-8)  # x < 0.12 m: float32 ulp <= 7.5e-9
    sim.solver.set_external_accelerations(None)
    off = sim.state.clone()
    sim.solver.step(sim.state, off, DT)
    np.testing.assert_array_equal(off.velocities.numpy(), plain.velocities.numpy())


def test_bad_embedding_inputs_name_the_parameter(device):
    sim = small_tank(device)
    with pytest.raises(ValueError, match="external_accelerations"):
        sim.solver.set_external_accelerations(wp.zeros(3, dtype=wp.vec3, device=device))
    with pytest.raises(ValueError, match="external_accelerations"):
        sim.solver.set_external_accelerations(wp.zeros(sim.fluid_count, dtype=wp.float32, device=device))
    other = small_tank(device, block=(0.05, 0.05)).state
    with pytest.raises(ValueError, match="state_in"):
        sim.solver.step(other, other.clone(), DT)
    with pytest.raises(ValueError, match="state_out"):
        sim.solver.step(sim.state, other, DT)
    with pytest.raises(ValueError, match="densities"):
        ws.State(sim.state.positions, sim.state.velocities, sim.state.masses, sim.state.ids,
                 densities=wp.zeros(2, dtype=wp.float32, device=device))


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_bad_step_arguments_are_refused_before_any_launch(solver):
    """Each of these is a ValueError naming the argument, raised before the kernels: in them an empty dt array, a
    scratch of another solver or a State of another size (DFSPH) would write out of bounds (the process dies), and
    two States over the same memory would give silently wrong densities."""
    density = "summation" if solver == "dfsph" else "continuity"
    sim = small_tank("cpu", solver=solver, density=density)
    s, other = sim.solver, small_tank("cpu", solver=solver, density=density, block=(0.05, 0.05)).state
    for bad in (wp.zeros(0, dtype=wp.float32), wp.zeros(2, dtype=wp.float32), wp.zeros(1, dtype=wp.float64),
                float("nan"), -1e-4, "1e-4"):
        with pytest.raises(ValueError, match="dt"):
            s.step(sim.state, sim.state.clone(), bad)
    with pytest.raises(ValueError, match="state_in"):
        s.step(other, other.clone(), DT)
    with pytest.raises(ValueError, match="state_out"):
        s.step(sim.state, other, DT)
    st = sim.state
    twin = ws.State(st.positions, st.velocities, st.masses, st.ids, st.densities, st.pressures)  # the same memory
    with pytest.raises(ValueError, match="state_out.positions is the same memory as state_in.positions"):
        s.step(st, twin, DT)
    with pytest.raises(ValueError, match="external_accelerations"):
        s.set_external_accelerations(wp.zeros((sim.fluid_count, 1), dtype=wp.vec3))
    with pytest.raises(ValueError, match="State.positions must be a wp.array"):
        ws.State(np.zeros((3, 3), np.float32), st.velocities, st.masses, st.ids)
    if solver == "wcsph":
        foreign = small_tank("cpu", block=(0.05, 0.05)).solver.new_scratch()
        with pytest.raises(ValueError, match="scratch must be a StepScratch of this solver"):
            s.step(st, st.clone(), DT, scratch=foreign)
    else:
        with wp.Tape(), pytest.raises(ValueError, match="under wp.Tape"):
            s.step(st, st.clone(), DT)


# ---- 3: graph capture ------------------------------------------------------------------------------------------------
def _capture_stream(device):
    """A non-default CUDA stream (launches on any other stream would escape the capture), or None on the CPU."""
    return wp.Stream(device) if wp.get_device(device).is_cuda else None


def test_captured_steps_replay_like_eager_steps(device):
    """Two ping-pong steps captured once (wp.ScopedCapture, on a side stream on CUDA) and replayed three times give
    bit-for-bit the six eager steps; dt in a device array is read at replay, so changing it needs no re-capture."""
    eager, graphed = small_tank(device), small_tank(device)
    dt = wp.array([DT], dtype=wp.float32, device=device)
    e0, e1 = eager.state, eager.state.clone()
    g0, g1 = graphed.state, graphed.state.clone()
    graphed.solver.step(g0, g1, dt)  # load the kernels before capturing (older CUDA drivers need it)
    g1.assign(g0)
    stream = _capture_stream(device)
    with wp.ScopedStream(stream) if stream is not None else contextlib.nullcontext():
        with wp.ScopedCapture(device=device) as capture:
            graphed.solver.step(g0, g1, dt)
            graphed.solver.step(g1, g0, dt)
    start = g0.positions.numpy().copy()
    for dt_value in (DT, DT, 0.5 * DT):
        dt.assign([dt_value])
        wp.capture_launch(capture.graph)
        eager.solver.step(e0, e1, dt)
        eager.solver.step(e1, e0, dt)
    assert np.abs(g0.positions.numpy() - start).max() > 1e-6  # the replays moved the fluid
    np.testing.assert_array_equal(g0.positions.numpy(), e0.positions.numpy())
    np.testing.assert_array_equal(g0.velocities.numpy(), e0.velocities.numpy())
    np.testing.assert_array_equal(g0.densities.numpy(), e0.densities.numpy())


def test_capture_while_frame_matches_simulation_advance(device):
    """One frame as a graph: Clock.advance_end_time, then wp.capture_while(clock.running, two clocked substeps)
    reaches the frame's end on the device with no host read, taking the same CFL substeps as Simulation.advance_to.
    On the CPU; on CUDA the graph does not instantiate (a Warp limitation, pinned below)."""
    if wp.get_device(device).is_cuda and not wp.is_conditional_graph_supported():
        pytest.skip("CUDA conditional graph nodes need CUDA 12.4+ (toolkit and driver)")
    frame = 0.01  # s
    reference, graphed = small_tank(device), small_tank(device)
    reference.advance_to(frame)
    reference.advance_to(2 * frame)
    solver, clock = graphed.solver, graphed.clock
    s0, s1 = graphed.state, graphed.state.clone()

    def two_substeps():
        solver.step(s0, s1, None, clock=clock)
        solver.step(s1, s0, None, clock=clock)  # a no-op copy if the first reached the end time

    clock.set_end_time(0.0)
    solver.step(s0, s1, None, clock=clock)  # end_time == time: dt = 0, loads the kernels
    stream = _capture_stream(device)
    with wp.ScopedStream(stream) if stream is not None else contextlib.nullcontext():
        with wp.ScopedCapture(device=device) as capture:
            clock.advance_end_time(frame)
            wp.capture_while(clock.running, two_substeps)
    if wp.get_device(device).is_cuda:
        # Measured on an H100 (Warp 1.19.0, driver 580): a wp.HashGrid.build inside a conditional (capture_while)
        # body makes the graph fail to instantiate. This pins the limitation (and fails once Warp lifts it);
        # Simulation.frame_graphs replays fixed-size graphs instead (test_graph_capture.py).
        with pytest.raises(RuntimeError, match="Graph creation error"):
            wp.capture_launch(capture.graph)
        return
    wp.capture_launch(capture.graph)
    wp.capture_launch(capture.graph)
    assert graphed.time == pytest.approx(2 * frame, abs=1e-15) and reference.time == pytest.approx(2 * frame, abs=1e-15)
    assert int(clock.running.numpy()[0]) == 0
    assert graphed.substeps == reference.substeps > 10
    # the Simulation reorders its arrays by cell every few substeps (Numerics.reorder_every): compare in id order
    order = np.argsort(s0.ids.numpy())
    np.testing.assert_array_equal(s0.positions.numpy()[order, :2], reference.positions())
    np.testing.assert_array_equal(s0.velocities.numpy()[order, :2], reference.velocities())


def test_clock_running_flag(device):
    clock = ws.Clock(device, time=1.0)
    clock.set_end_time(2.0)
    assert int(clock.running.numpy()[0]) == 1
    clock.set_end_time(1.0)
    assert int(clock.running.numpy()[0]) == 0
    clock.advance_end_time(0.5)
    assert clock.end_time.numpy()[0] == 1.5 and int(clock.running.numpy()[0]) == 1


# ---- 4: the public wp.funcs ------------------------------------------------------------------------------------------
def test_neighbour_functions_reproduce_the_solvers_density_and_interpolate_linear_fields(device):
    """A user kernel with warpsph.neighbour_functions on the solver's grid gives the solver's own summation density
    (no walls: the same sum, to float32 rounding), and the SPH interpolant of a linear field at an interior particle
    of the resting lattice returns the field within the lattice's kernel-sum error."""
    sim = small_tank(device, density="summation", tank=False, block=(0.12, 0.12))
    sim.solver.compute_density(sim.state)
    m, state = sim.model, sim.state
    fns = ws.neighbour_functions(m.config.kernel, m.dim, m.config.kernel_scale)
    assert fns.kernel is m.kernel_functions is ws.kernel_functions("wendland_c2", 2, m.config.kernel_scale)
    assert m.config.kernel_scale == ws.lattice_normalisation("wendland_c2", 2, m.support_radius, m.spacing)
    interpolate, density = fns.interpolate, fns.density

    @wp.kernel
    def probe(grid: wp.uint64, x: wp.array(dtype=wp.vec3), mass: wp.array(dtype=float), rho: wp.array(dtype=float),
              field: wp.array(dtype=float), h: float, rho_out: wp.array(dtype=float), f_out: wp.array(dtype=float)):
        i = wp.tid()
        rho_out[i] = density(grid, x, mass, x[i], h)
        f_out[i] = interpolate(grid, x, mass, rho, field, x[i], h)

    n = state.particle_count
    x = state.positions.numpy()
    field = wp.array((3.0 * x[:, 0] - 2.0 * x[:, 1] + 1.0).astype(np.float32), device=device)
    rho_out = wp.zeros(n, dtype=float, device=device)
    f_out = wp.zeros(n, dtype=float, device=device)
    wp.launch(probe, dim=n, device=device, inputs=[sim.solver.grid.id, state.positions, state.masses,
                                                   state.densities, field, m.support_radius, rho_out, f_out])
    np.testing.assert_allclose(rho_out.numpy(), state.densities.numpy(), rtol=2e-6)
    interior = np.all((x[:, :2] > 0.04) & (x[:, :2] < 0.08), axis=1)  # 2h from the block's edges: full supports
    assert interior.sum() == 16
    np.testing.assert_allclose(f_out.numpy()[interior], field.numpy()[interior], rtol=1e-5)


def test_neighbour_functions_summed_over_periodic_images_match_the_solver(device):
    """In a fully periodic box the neighbour functions alone miss the neighbours across the faces (a corner
    particle's density 753 instead of 1000 kg/m^3); summed over ws.periodic_image_shifts they give the solver's
    own summation density everywhere."""
    scene = ws.Scene(dim=2, spacing=0.01, gravity=(0.0, 0.0), periodic=("x", "y"))
    scene.add_tank((0.0, 0.0), (0.08, 0.08))
    scene.add_fluid_block((0.0, 0.0), (0.08, 0.08))
    sim = scene.build(device=device, density="summation", c0=10.0)
    sim.solver.compute_density(sim.state)
    m, state = sim.model, sim.state
    density = ws.neighbour_functions(m.config.kernel, m.dim, m.config.kernel_scale).density
    shifts = ws.periodic_image_shifts(m.config, device)
    assert shifts.shape == (9,) and tuple(shifts.numpy()[0]) == (0.0, 0.0, 0.0)

    @wp.kernel
    def image_density(grid: wp.uint64, x: wp.array(dtype=wp.vec3), mass: wp.array(dtype=float),
                      shifts: wp.array(dtype=wp.vec3), h: float, images: int, out: wp.array(dtype=float)):
        i = wp.tid()
        total = float(0.0)
        for s in range(images):
            total += density(grid, x, mass, x[i] + shifts[s], h)
        out[i] = total

    n = state.particle_count
    out = wp.zeros(n, dtype=float, device=device)
    for images, check in ((1, "misses"), (shifts.shape[0], "matches")):
        wp.launch(image_density, dim=n, device=device,
                  inputs=[sim.solver.grid.id, state.positions, state.masses, shifts, m.support_radius, images, out])
        if check == "misses":
            assert out.numpy().min() < 0.8 * m.rest_density  # the corners see a quarter of their support missing
        else:
            np.testing.assert_allclose(out.numpy(), state.densities.numpy(), rtol=2e-6)
    with pytest.raises(ValueError, match="config must be a warpsph.SolverConfig"):
        ws.periodic_image_shifts(m)


def test_kernel_functions_are_public_wp_funcs():
    kf = ws.kernel_functions("cubic", 3)
    assert isinstance(kf, ws.KernelFunctions) and kf.dim == 3 and kf.lap_w is None
    assert set(ws.KERNEL_NAMES) == {"wendland_c2", "cubic", "mueller2003"}
    with pytest.raises(ValueError, match="kernel"):
        ws.neighbour_functions("gauss", 2)


# ---- 5: gradients ----------------------------------------------------------------------------------------------------
@wp.kernel
def _loss_kernel(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), w: wp.array(dtype=wp.vec3),
                 loss: wp.array(dtype=float)):
    i = wp.tid()
    wp.atomic_add(loss, 0, wp.dot(w[i], x[i]) + 10.0 * wp.dot(v[i], v[i]))


STEPS = 4
#: relative agreement required between the tape's directional derivative and central finite differences
FD_RTOL = 0.02


@pytest.mark.parametrize("density,neighbour_list,wall_sums", [("continuity", False, None), ("summation", False, None),
                                                              ("continuity", True, None), ("summation", True, None),
                                                              ("continuity", False, "gather"),
                                                              ("continuity", True, "gather"),
                                                              ("continuity", True, "fixed_point")])
def test_tape_gradients_match_finite_differences(device, density, neighbour_list, wall_sums):
    """wp.Tape through 4 steps (one StepScratch each, dt in a device array) of a 64-particle tank with walls, viscosity
    and artificial viscosity: the directional derivatives of L = sum_i w_i . x_i + 10 sum_i |v_i|^2 (after the steps)
    along a random direction, w.r.t. initial positions, velocities, (continuity) densities, the external
    acceleration field, stiffness, kinematic viscosity, alpha and gravity, agree with float64-accumulated central differences
    of the float32 solver to FD_RTOL, with and without the per-step neighbour list, with the device's wall sums and
    with the gather over the walls, with and without the list, and with the fixed-point scatter (the gather runs in
    its place under the tape; the finite differences see the scatter itself). eps per quantity below, chosen inside
    the plateau between truncation and float32 round-off; the largest disagreement measured on the CPU is 0.55 %,
    summation gravity."""
    sim = small_tank(device, density=density, kinematic_viscosity=1.0e-3, neighbour_list=neighbour_list,
                     wall_sums=wall_sums)
    model, solver = sim.model, sim.solver
    model.coefficients = model.coefficients.clone(requires_grad=True)
    c = model.coefficients
    n = sim.fluid_count
    rng = np.random.default_rng(0)
    v0 = rng.normal(0.0, 0.2, (n, 3)).astype(np.float32)
    v0[:, 2] = 0.0
    sim.state.velocities.assign(v0)
    states = [sim.state.clone(requires_grad=True)]
    states += [states[0].clone(requires_grad=True) for _ in range(STEPS)]
    scratch = [solver.new_scratch(requires_grad=True) for _ in range(STEPS)]
    a_ext = rng.normal(0.0, 1.0, (n, 3)).astype(np.float32)
    a_ext[:, 2] = 0.0
    ext = wp.array(a_ext, dtype=wp.vec3, device=device, requires_grad=True)
    solver.set_external_accelerations(ext)
    dt = wp.array([DT], dtype=wp.float32, device=device)
    w_np = rng.normal(0.0, 1.0, (n, 3)).astype(np.float32)
    w = wp.array(w_np, dtype=wp.vec3, device=device)
    loss = wp.zeros(1, dtype=wp.float32, device=device, requires_grad=True)

    tape = wp.Tape()
    with tape:
        for k in range(STEPS):
            solver.step(states[k], states[k + 1], dt, scratch=scratch[k])
        wp.launch(_loss_kernel, dim=n, device=device, inputs=[states[-1].positions, states[-1].velocities, w, loss])
    tape.backward(loss)
    assert sim.clamped_count == 0  # the clamp is a kink: keep the test away from it

    def host_loss():
        for k in range(STEPS):
            solver.step(states[k], states[k + 1], dt)
        return float(np.sum(w_np.astype(np.float64) * states[-1].positions.numpy())
                     + 10.0 * np.sum(states[-1].velocities.numpy().astype(np.float64) ** 2))

    inputs = {"positions": (states[0].positions, 1e-4), "velocities": (states[0].velocities, 1e-2),
              "external acceleration": (ext, 1.0), "stiffness": (c.stiffness, 1e-2 * float(c.stiffness.numpy()[0])),
              "kinematic viscosity": (c.kinematic_viscosity, 1e-5), "alpha": (c.alpha, 1e-3),
              "gravity": (c.gravity, 3.0)}  # L is nearly linear in g (3 m/s^2 moves particles ~1 um in 4 steps),
    # while dL/dg is small: a large eps keeps float32 round-off (worst in summation mode) below 1 %
    if density == "continuity":
        inputs["densities"] = (states[0].densities, 1.0)
    for name, (arr, eps) in inputs.items():
        ref = arr.numpy().copy()
        grad = arr.grad.numpy().astype(np.float64)
        d = rng.normal(0.0, 1.0, ref.shape)
        if d.ndim == 2:
            d[:, 2] = 0.0
        d /= np.linalg.norm(d)
        tape_derivative = float(np.sum(grad * d))
        values = []
        for sign in (1.0, -1.0):
            arr.assign((ref + sign * eps * d).astype(np.float32))
            values.append(host_loss())
        arr.assign(ref)
        fd = (values[0] - values[1]) / (2.0 * eps)
        print(f"FD check {density} {name}: tape {tape_derivative:.6g}, FD {fd:.6g}, "
              f"relative difference {abs(tape_derivative - fd) / abs(fd):.2e}")
        assert np.isfinite(grad).all(), name
        assert abs(tape_derivative - fd) <= FD_RTOL * abs(fd), f"{name}: tape {tape_derivative:.6g}, FD {fd:.6g}"
        assert abs(fd) > 0.0, name


def test_tape_needs_one_grad_scratch_per_step(device):
    sim = small_tank(device)
    s0 = sim.state.clone(requires_grad=True)
    s1, s2 = s0.clone(requires_grad=True), s0.clone(requires_grad=True)
    scratch = sim.solver.new_scratch(requires_grad=True)
    with wp.Tape():
        with pytest.raises(ValueError, match="new_scratch"):
            sim.solver.step(s0, s1, DT)
        sim.solver.step(s0, s1, DT, scratch=scratch)
        with pytest.raises(ValueError, match="already used"):
            sim.solver.step(s1, s2, DT, scratch=scratch)
    # a tape that is reset and recorded again may reuse the scratch, even after launches of its own (tape.reset()
    # starts a new launch list: the mark of the earlier recording does not count against the new one)
    tape = wp.Tape()
    with tape:
        sim.solver.step(s0, s1, DT, scratch=scratch)
    tape.reset()
    with tape:
        wp.copy(s2.velocities, s0.velocities)  # a recorded launch before the step
        sim.solver.step(s0, s1, DT, scratch=scratch)


# ---- 6: the examples run ---------------------------------------------------------------------------------------------
def _load_example(name):
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[2] / "examples" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"example_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_example_stirred_tank_spins_the_fluid_up(capsys):
    history = _load_example("stirred_tank").main(["--duration", "0.1"])
    assert history[0] == 0.0 and history[-1] > 0.0  # counter-clockwise stirrer: L_z grows from rest


def test_example_fit_reduces_the_loss(capsys):
    losses = _load_example("fit_initial_velocity").main(["--time", "0.02", "--iterations", "3"])
    assert all(b < 0.5 * a for a, b in zip(losses, losses[1:]))  # each step at least halves the ballistic error^2


def test_model_by_hand_needs_a_domain_for_its_clamp():
    """A hand-built Model whose config clamps into the tank but that is given no domain clamped every particle into
    the box (0, 0, 0) - (0, 0, 0); the two must agree."""
    m = small_tank("cpu").model
    kw = dict(dim=m.dim, spacing=m.spacing, support_radius=m.support_radius, rest_density=m.rest_density,
              speed_of_sound=m.speed_of_sound, particle_volume=m.particle_volume, gradient_scale=m.gradient_scale,
              numerics=m.numerics, config=m.config, coefficients=m.coefficients,
              boundary_positions=m.boundary_positions.numpy(), boundary_volumes=m.boundary_volumes.numpy(),
              boundary_normals=m.boundary_normals.numpy(), grid_dims=m.grid_dims, device=m.device)
    assert m.config.has_domain_clamp
    with pytest.raises(ValueError, match="domain and config.has_domain_clamp must agree"):
        ws.Model(domain=None, **kw)
    ws.Model(domain=((0.0, 0.0, 0.0), (0.12, 0.1, 0.0)), **kw)


@pytest.mark.parametrize("numerics", [{"wall_artificial_viscosity": "normal", "wall_impact_pressure": False},
                                      {"wall_artificial_viscosity": True, "wall_impact_pressure": True}])
def test_model_by_hand_needs_wall_normals_where_a_term_reads_them(numerics):
    """A hand-built Model without boundary_normals is refused, naming the parameter, where a term reads the wall
    normals (the normal-only wall viscosity and WCSPH's impact pressure, both WCSPH's defaults): zero normals would
    silently switch those terms off. Without such a term the normals are not needed."""
    for needs in (True, False):
        sim = small_tank("cpu", **(numerics if needs else {"wall_artificial_viscosity": True,
                                                             "wall_impact_pressure": False}))
        m = sim.model
        kw = dict(dim=m.dim, spacing=m.spacing, support_radius=m.support_radius, rest_density=m.rest_density,
                  speed_of_sound=m.speed_of_sound, particle_volume=m.particle_volume,
                  gradient_scale=m.gradient_scale, numerics=m.numerics, config=m.config,
                  coefficients=m.coefficients, boundary_positions=m.boundary_positions.numpy(),
                  boundary_volumes=m.boundary_volumes.numpy(), grid_dims=m.grid_dims, device=m.device,
                  domain=((0.0, 0.0, 0.0), (0.12, 0.1, 0.0)))
        if needs:
            with pytest.raises(ValueError, match="boundary_normals: .*read the wall particles' unit normals"):
                ws.Model(**kw)
            ws.Model(boundary_normals=m.boundary_normals.numpy(), **kw)
        else:
            ws.Model(**kw)
