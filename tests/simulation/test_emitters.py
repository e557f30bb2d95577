"""Emitters (warpsph.flow): the layer lattice carries rho0 A U, the run injects it on time with new, increasing ids
into the active slots, a checkpoint taken mid-emission resumes bitwise, frame graphs give the plain loop's run, and a
scene without a flow is what it was (no flow object, no capacity beyond its particles)."""

import math
import warnings

import numpy as np
import pytest
import warp as wp

import warpsph as ws
from warpsph.flow.emitters import layer, make_emitter

DX = 0.01
RHO0 = 1000.0


def jet_scene(dim=2, speed=1.0, size=0.04, stop=0.3, shape="disc", gravity=True):
    """A jet shooting down from 0.2 m into an empty tank 0.3 m high."""
    if dim == 2:
        scene = ws.Scene(dim=2, spacing=DX, gravity=(0.0, -9.81) if gravity else (0.0, 0.0))
        scene.add_tank((0.0, 0.0), (0.2, 0.3))
        scene.add_emitter((0.1, 0.2), (0.0, -1.0), size, speed, shape=shape, stop=stop)
    else:
        scene = ws.Scene(dim=3, spacing=DX, gravity=(0.0, -9.81, 0.0) if gravity else (0.0, 0.0, 0.0))
        scene.add_tank((0.0, 0.0, 0.0), (0.12, 0.3, 0.12))
        scene.add_emitter((0.06, 0.2, 0.06), (0.0, -1.0, 0.0), size, speed, shape=shape, stop=stop)
    return scene


@pytest.mark.parametrize("dim,shape", [(2, "disc"), (3, "disc"), (3, "square")])
@pytest.mark.parametrize("size_over_dx", [1.0, 2.5, 4.0, 7.3, 12.0])
def test_a_layer_carries_rho0_area_times_its_spacing(dim, shape, size_over_dx):
    """count particles of rho0 dx^dim per layer, layers s apart: count dx^dim = A s (the mass flow rho0 A U exactly),
    the in-plane step within 25 % of dx (each particle stands for dx^dim: count d_t^(dim-1) s = count dx^dim), the
    points in the nozzle's plane and inside the nozzle."""
    volume = DX ** dim
    normal = np.array([0.3, -1.0, 0.2][:dim])
    e = make_emitter(dim, DX, (0.5,) * dim, normal, size_over_dx * DX, 1.5, shape)
    lay = layer(e, dim, DX)
    area = e.area(dim)
    assert lay.count * volume == pytest.approx(area * lay.spacing, rel=1e-12)
    assert 0.75 <= lay.transverse_step / DX <= 1.34 and lay.period == pytest.approx(lay.spacing / 1.5)
    n = np.zeros(3)
    n[:dim] = e.normal
    offsets = lay.points - np.pad(np.full(dim, 0.5), (0, 3 - dim))
    np.testing.assert_allclose(offsets @ n, 0.0, atol=1e-12)
    half = 0.5 * area ** (1.0 / (dim - 1)) if shape == "square" or dim == 2 else math.sqrt(area / math.pi)
    reach = np.abs(offsets).max(axis=1) if shape == "square" else np.linalg.norm(offsets, axis=1)
    if shape == "square" and dim == 3:  # along the square's own sides
        reach = np.abs(offsets @ np.linalg.svd(offsets, full_matrices=False)[2][:2].T).max(axis=1)
    assert reach.max() <= half + 1e-12
    assert len(np.unique(np.round(lay.points, 12), axis=0)) == lay.count


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_injected_mass_is_rho0_area_speed_time(solver):
    """The mass emitted by t lags rho0 A U t by less than one layer (whole layers appear at t_k = k T): within 2 %
    once 50 layers are out; the particles carry it (masses of the active ones, the removed mass is zero)."""
    scene = jet_scene(speed=2.0, stop=None, gravity=False)
    sim = scene.build(device="cpu", solver=solver, max_particles=20000)
    e = sim.flow.setup.emitters[0]
    period = e.layer.period
    t = 52.6 * period
    sim.advance_to(t)
    exact = RHO0 * 0.04 * 2.0 * t
    layers = math.floor(t / period)
    assert sim.flow.layers == [layers] and sim.flow.emitted_particles == layers * e.layer.count == sim.fluid_count
    assert sim.flow.emitted_mass == pytest.approx(layers * RHO0 * 0.04 * e.layer.spacing, rel=1e-6)
    assert exact - RHO0 * 0.04 * e.layer.spacing <= sim.flow.emitted_mass <= exact
    assert abs(sim.flow.emitted_mass / exact - 1.0) < 0.02
    assert float(np.sum(sim.state.masses.numpy(), dtype=np.float64)) == pytest.approx(sim.flow.emitted_mass, rel=1e-6)
    assert sim.flow.removed_mass_kg == 0.0


def test_layers_appear_on_time_with_new_increasing_ids():
    """Each layer appears at t_k = start + k T, s/2 in front of the nozzle, moving at U n, with the next ids; the
    batch ends exactly there (the clock is at t_k); the fluid at the start keeps its ids 0..n0-1."""
    scene = ws.Scene(dim=2, spacing=DX, gravity=(0.0, 0.0))
    scene.add_tank((0.0, 0.0), (0.3, 0.3))
    scene.add_fluid_block((0.0, 0.0), (0.05, 0.05))
    scene.add_emitter((0.2, 0.15), (1.0, 1.0), 0.03, 1.0, start=0.01, stop=0.08)
    sim = scene.build(device="cpu", solver="dfsph", c0=10.0)
    n0 = sim.fluid_count
    e = sim.flow.setup.emitters[0]
    period, count = e.layer.period, e.layer.count
    assert sim.flow.next_emission() == pytest.approx(0.01 + period)
    sim.advance_to(0.01 + period)  # exactly the first layer's time
    assert sim.fluid_count == n0 + count and sim.time == 0.01 + period
    ids = sim.ids()
    np.testing.assert_array_equal(ids, np.arange(n0 + count))
    new = sim.positions()[n0:]
    n = np.array([1.0, 1.0]) / math.sqrt(2.0)
    np.testing.assert_allclose((new - np.array([0.2, 0.15])) @ n, 0.5 * e.layer.spacing, atol=1e-6)
    np.testing.assert_allclose(sim.velocities()[n0:], np.tile(n, (count, 1)), atol=1e-6)
    previous = ids
    for k in range(2, 6):
        sim.advance_to(0.01 + k * period + 0.3 * period)
        ids = sim.ids()
        assert len(np.unique(ids)) == len(ids) == n0 + k * count
        np.testing.assert_array_equal(ids[: len(previous)], previous)  # nothing removed, nothing renumbered
        assert ids.max() == sim.flow.next_id - 1
        previous = ids
    sim.advance_to(0.1)  # past the stop: floor((stop - start) / T) layers in all
    assert sim.flow.layers == [math.floor(0.07 / period + 1e-9)] and sim.flow.next_emission() == math.inf


def test_the_inflow_buffer_moves_at_the_nozzle_velocity():
    """The layers within the support radius in front of the nozzle move at exactly U n (gravity and pressure do not
    act there) and keep the layer spacing s; beyond it the jet is free (gravity slows a rising jet)."""
    scene = ws.Scene(dim=2, spacing=DX, gravity=(0.0, -9.81))
    scene.add_tank((0.0, 0.0), (0.3, 0.4))
    scene.add_emitter((0.15, 0.05), (0.0, 1.0), 0.04, 1.0, stop=0.2)
    for solver in ("wcsph", "dfsph"):
        sim = scene.build(device="cpu", solver=solver)
        e = sim.flow.setup.emitters[0]
        sim.advance_to(12 * e.layer.period)
        x, v = sim.positions(), sim.velocities()
        height = x[:, 1] - 0.05
        held = height < e.depth
        assert held.sum() == 2 * e.layer.count  # the layers at s/2 and 3s/2
        np.testing.assert_array_equal(v[held], np.tile([0.0, 1.0], (held.sum(), 1)).astype(np.float32))
        np.testing.assert_allclose(np.unique(np.round(height[held], 6)), [0.5 * e.layer.spacing,
                                                                          1.5 * e.layer.spacing], atol=1e-6)
        assert np.all(v[~held, 1] < 1.0 - 1e-3)  # the free jet decelerates


def test_fluid_entering_a_nozzle_from_outside_is_removed():
    """Fluid that enters a nozzle's buffer from outside (here a block driven sideways into it) is removed, so that no
    layer appears on top of it; the jet's own particles are not."""
    scene = ws.Scene(dim=2, spacing=DX, gravity=(0.0, 0.0))
    scene.add_tank((0.0, 0.0), (0.3, 0.3))
    scene.add_emitter((0.15, 0.02), (0.0, 1.0), 0.04, 0.5, stop=0.2)  # its buffer: 0.02 <= y < 0.04 over the nozzle
    scene.add_fluid_block((0.2, 0.02), (0.26, 0.04), velocity=(-1.0, 0.0))  # two rows at the buffer's height
    # without DFSPH's free-surface pressure: with it the two deficient rows pass the jet outside the buffer's band
    # (none removed), so that nothing enters the buffer to be removed
    sim = scene.build(device="cpu", solver="dfsph", free_surface_pressure=False)
    n0 = sim.fluid_count
    e = sim.flow.setup.emitters[0]
    for k in range(1, 9):
        sim.advance_to(0.01 * k)
        x, ids = sim.positions(), sim.ids()
        lateral, height = np.abs(x[:, 0] - 0.15), x[:, 1] - 0.02
        in_buffer = (lateral <= e.reach) & (height >= 0.0) & (height < e.depth)
        assert not (in_buffer & (ids < n0)).any()  # no block particle in the buffer at a boundary
    emitted = set(range(n0, sim.flow.next_id))
    assert 0 < sim.flow.removed_particles <= n0
    assert emitted <= set(sim.ids().tolist())  # every jet particle is still there
    assert sim.fluid_count == n0 + sim.flow.emitted_particles - sim.flow.removed_particles


def test_an_emitter_only_scene_starts_empty_and_fills():
    """No fluid block: the run starts with no particle, the clock moves to the first layer, then the jet steps."""
    sim = jet_scene(stop=0.05).build(device="cpu", solver="dfsph")
    assert sim.fluid_count == 0 and sim.positions().shape == (0, 2)
    sim.advance_to(0.03)
    assert sim.time == pytest.approx(0.03) and sim.fluid_count == sim.flow.emitted_particles > 0
    assert np.all(np.isfinite(sim.positions())) and sim.clamped_count == 0


def test_capacity_and_max_particles():
    """Capacity: the start plus every layer of emitters with a stop; an emitter without one needs max_particles,
    which caps the capacity; a layer that finds no room is dropped with one RuntimeWarning."""
    sim = jet_scene(stop=0.1).build(device="cpu", solver="dfsph")
    e = sim.flow.setup.emitters[0]
    assert sim.flow.capacity == math.floor(0.1 / e.layer.period + 1e-9) * e.layer.count
    assert sim.solver.capacity == sim.flow.capacity and sim.flow.setup.capped is False
    with pytest.raises(ValueError, match="max_particles"):
        jet_scene(stop=None).build(device="cpu")
    sim = jet_scene(stop=None).build(device="cpu", solver="dfsph", max_particles=10**6)
    walls = sim.model.boundary_count
    assert sim.flow.capacity == 10**6 - walls
    room = 3 * e.layer.count + 1  # three layers fit
    sim = jet_scene(stop=None).build(device="cpu", solver="dfsph", max_particles=walls + room)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sim.advance_to(5.5 * e.layer.period)
    assert sim.fluid_count == 3 * e.layer.count and sim.flow.dropped_layers == 2 and sim.flow.layers == [5]
    assert len([w for w in caught if "no room" in str(w.message)]) == 1


@pytest.mark.parametrize("kwargs,name", [
    ({"normal": (0.0, 0.0)}, "normal"), ({"speed": 0.0}, "speed"), ({"speed": -1.0}, "speed"),
    ({"size": 0.005}, "size"), ({"shape": "hexagon"}, "shape"), ({"start": -1.0}, "start"),
    ({"stop": 0.0}, "stop"), ({"start": 0.2, "stop": 0.1}, "stop"), ({"center": (0.1,)}, "center"),
    ({"normal": (float("nan"), 1.0)}, "normal"),
])
def test_emitter_arguments_are_checked(kwargs, name):
    scene = ws.Scene(dim=2, spacing=DX)
    scene.add_tank((0.0, 0.0), (0.2, 0.3))
    args = {"center": (0.1, 0.2), "normal": (0.0, -1.0), "size": 0.04, "speed": 1.0, **kwargs}
    center, normal, size, speed = (args.pop(k) for k in ("center", "normal", "size", "speed"))
    with pytest.raises(ValueError, match=name):
        scene.add_emitter(center, normal, size, speed, **args)
    assert scene.emitters == []


def test_emitter_placement_is_checked():
    """The first layer inside the tank (dx/4 from its walls), outside obstacles, fluid blocks and sinks; the build
    checks again, so the order of the calls does not matter."""
    scene = ws.Scene(dim=2, spacing=DX)
    scene.add_tank((0.0, 0.0), (0.2, 0.3))
    scene.add_obstacle_box((0.0, 0.0), (0.06, 0.1))
    scene.add_fluid_block((0.14, 0.0), (0.2, 0.05))
    scene.add_sink((0.08, 0.0), (0.12, 0.02))
    for center, normal, what in [((0.1, 0.31), (0.0, -1.0), "outside the tank"),
                                 ((0.01, 0.15), (0.0, -1.0), "outside the tank"),
                                 ((0.03, 0.09), (0.0, 1.0), "inside the obstacle"),
                                 ((0.17, 0.04), (0.0, 1.0), "inside the fluid block"),
                                 ((0.1, 0.01), (0.0, 1.0), "inside the sink")]:
        with pytest.raises(ValueError, match=what):
            scene.add_emitter(center, normal, 0.03, 1.0, stop=0.1)
    scene.add_emitter((0.03, 0.1), (0.0, 1.0), 0.03, 1.0, stop=0.1)  # on the obstacle's top face, pointing away
    late = ws.Scene(dim=2, spacing=DX)
    late.add_tank((0.0, 0.0), (0.2, 0.3))
    late.add_emitter((0.1, 0.15), (0.0, 1.0), 0.04, 1.0, stop=0.1)
    late.add_obstacle_box((0.08, 0.14), (0.12, 0.2))  # added after the emitter, over its nozzle
    with pytest.raises(ValueError, match="inside the obstacle"):
        late.build(device="cpu")


def test_scene_dict_round_trip():
    scene = jet_scene(dim=3, shape="square", stop=0.2)
    scene.add_sink((0.0, 0.0, 0.0), (0.12, 0.02, 0.12))
    d = scene.to_dict()
    again = ws.Scene.from_dict(d)
    assert again.to_dict() == d and again.emitters == scene.emitters and again.sinks == scene.sinks
    plain = ws.Scene(dim=2, spacing=DX)
    plain.add_tank((0.0, 0.0), (0.2, 0.3))
    assert not {"emitters", "sinks", "open_sides"} & set(plain.to_dict())  # a scene without them: as it was


def test_scene_without_a_flow_has_none():
    """No emitter, sink or open side: no FlowSetup, no ParticleFlow, the solver's capacity is the fluid itself."""
    scene = ws.Scene(dim=2, spacing=DX)
    scene.add_tank((0.0, 0.0), (0.2, 0.3))
    scene.add_fluid_block((0.0, 0.0), (0.05, 0.05))
    sim = scene.build(device="cpu")
    assert sim.model.flow is None and sim.flow is None
    assert sim.solver.capacity == sim.solver.particle_count == sim.fluid_count == 25
    assert sim.state.positions.shape[0] == sim._next.positions.shape[0] == 25


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_checkpoint_mid_emission_resumes_bitwise(tmp_path, solver):
    """Saved between two layers (with particles already removed by a sink), loaded and continued: the same run as
    one that never stopped (ids, positions, velocities, counts, the flow's counters)."""
    def make():
        scene = jet_scene(speed=1.5, stop=0.12)
        scene.add_sink((0.0, 0.0), (0.2, 0.08))
        return scene.build(device="cpu", solver=solver)

    straight = make()
    for t in (0.06, 0.1, 0.16):
        straight.advance_to(t)
    first = make()
    for t in (0.06, 0.1):
        first.advance_to(t)
    assert first.flow.removed_particles > 0 and 0 < first.flow.layers[0] < first.flow.setup.emitters[0].total
    path = first.save(tmp_path / "jet.npz")
    resumed = ws.Simulation.load(path, device="cpu")
    assert resumed.fluid_count == first.fluid_count and resumed.flow.next_id == first.flow.next_id
    resumed.advance_to(0.16)
    assert resumed.substeps == straight.substeps and resumed.time == straight.time
    for name in ("count", "next_id", "layers", "emitted_particles", "removed_particles"):
        assert getattr(resumed.flow, name) == getattr(straight.flow, name), name
    np.testing.assert_array_equal(resumed.ids(), straight.ids())
    np.testing.assert_array_equal(resumed.positions(), straight.positions())
    np.testing.assert_array_equal(resumed.velocities(), straight.velocities())


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_frame_graphs_replay_the_plain_loop(device, solver):
    """With frame graphs (the CUDA default; Warp captures CPU graphs too) a run whose count changes at every layer
    and every removal takes the plain loop's substeps and, on the CPU, its positions bitwise (reorder_every=0: the
    reordering points are the only documented difference); a count seen again replays its captured graphs."""
    if wp.get_device(device).is_cuda and not wp.is_conditional_graph_supported():
        pytest.skip("CUDA conditional graph nodes need CUDA 12.4+ (toolkit and driver)")
    sims = []
    for graphs in (False, True):
        scene = jet_scene(speed=1.5, stop=0.05)
        scene.add_sink((0.07, 0.0), (0.13, 0.1))
        scene.add_fluid_block((0.0, 0.0), (0.05, 0.04))  # a pool at rest: counts that repeat once the jet is gone
        sim = scene.build(device=device, solver=solver, reorder_every=0)
        sim.frame_graphs = graphs
        for k in range(1, 19):
            sim.advance_to(0.02 * k)
        sims.append(sim)
    plain, graphed = sims
    assert graphed.frame_graphs and graphed.substeps == plain.substeps and graphed.time == plain.time
    assert graphed.fluid_count == plain.fluid_count and graphed.flow.removed_particles > 0
    assert len(graphed._frame_graphs) >= 1  # captured at the second request (the pool after the jet)
    np.testing.assert_array_equal(graphed.ids(), plain.ids())
    tol = 0.0 if device == "cpu" else (1e-5 if solver == "wcsph" else 1e-3) * DX
    np.testing.assert_allclose(graphed.positions(), plain.positions(), rtol=0.0, atol=tol)


def test_validation_case_emitter_at_its_coarse_level():
    """`warpsph validate` case "emitter" (warpsph.validation.emitter), 2D at level 0 with DFSPH (its WCSPH run takes
    five times as long; the run with the defaults is `warpsph validate emitter`): the injected mass, the flux
    through the plane 0.1 m below the nozzle and the jet's speed there within the case's tolerances, pinned here at
    2 % each."""
    from warpsph.validation import CASES, emitter

    assert CASES["emitter"][0] == "warpsph.validation.emitter"
    assert (emitter.TOLERANCE_MASS, emitter.TOLERANCE_FLUX, emitter.TOLERANCE_SPEED) == (0.02, 0.02, 0.02)
    results = {r.case: r for r in emitter.run(0, device="cpu", dims=(2,), numerics={"solver": "dfsph"})}
    assert set(results) == {"emitter_2d_mass[dfsph]", "emitter_2d_flux[dfsph]", "emitter_2d_speed[dfsph]"}
    for r in results.values():
        assert r.tolerance == 0.02 and r.passed, (r.case, r.value)
    assert results["emitter_2d_flux[dfsph]"].details["exact_flux"] == pytest.approx(RHO0 * 0.02 * 1.0)
