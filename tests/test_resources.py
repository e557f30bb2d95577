"""The size guard (warpsph.resources): particle counts from the geometry alone equal the build's, the byte estimate
follows the arrays the simulation allocates, and a scene that does not fit is refused before anything is allocated
(build, checkpoint load, command line), with max_particles as the override."""

import json
import tracemalloc

import numpy as np
import pytest
import warp as wp

import warpsph as ws
from warpsph import builder, cli, resources
from warpsph.errors import SceneTooLarge

GB = 10**9


def _scene(dim=2, spacing=0.01, periodic=(), obstacle=False, tank=True, length=0.305):
    s = ws.Scene(dim=dim, spacing=spacing, periodic=periodic)
    if dim == 2:
        if tank:
            s.add_tank((0.0, 0.0), (length, 0.2))
        s.add_fluid_block((0.0, 0.0), (0.1, 0.15))
        if obstacle:
            s.add_obstacle_box((0.2, 0.0), (0.245, 0.035))
    else:
        if tank:
            s.add_tank((0.0, 0.0, 0.0), (length, 0.2, 0.06))
        s.add_fluid_block((0.0, 0.0, 0.0), (0.1, 0.15, 0.06))
        if obstacle:
            s.add_obstacle_box((0.2, 0.0, 0.0), (0.245, 0.035, 0.06))
    return s


@pytest.mark.parametrize("dim, spacing, periodic, obstacle, tank, ratio", [
    (2, 0.01, (), True, True, 2.0), (2, 0.0075, (), True, True, 3.0), (2, 0.01, (), False, False, 2.0),
    (2, 0.01, ("x",), False, True, 1.5), (3, 0.02, (), True, True, 2.0), (3, 0.01, ("z",), True, True, 2.5)])
def test_counts_from_the_geometry_equal_the_build(dim, spacing, periodic, obstacle, tank, ratio):
    """Tank lengths that are not a multiple of the spacing, obstacles, periodic axes, several support ratios: the
    counts made without sampling anything are the builder's."""
    length = 0.3 if periodic == ("x",) else 0.305
    scene = _scene(dim, spacing, periodic, obstacle, tank, length)
    model, state = builder.build(scene, device="cpu", support_ratio=ratio)
    assert resources.particle_counts(scene, ratio) == (state.particle_count, model.boundary_count)
    assert model.boundary_count > 0 or not tank


def _array_bytes(*roots) -> int:
    """Bytes of the distinct wp.arrays reachable from ``roots`` through object attributes, lists, tuples and dicts."""
    seen_arrays, seen_objects, total = set(), set(), 0
    todo = list(roots)
    while todo:
        obj = todo.pop()
        if isinstance(obj, wp.array):
            if obj.ptr is not None and obj.ptr not in seen_arrays and obj.size:
                seen_arrays.add(obj.ptr)  # a view (the CPU list's transposed entries) counts its elements
                total += obj.size * wp.types.type_size_in_bytes(obj.dtype)
            continue
        if id(obj) in seen_objects or isinstance(obj, (int, float, str, bool, type(None), np.ndarray, type)):
            continue
        seen_objects.add(id(obj))
        if isinstance(obj, dict):
            todo.extend(obj.values())
        elif isinstance(obj, (list, tuple)):
            todo.extend(obj)
        elif type(obj).__module__.startswith("warpsph"):
            todo.extend(vars(obj).values() if hasattr(obj, "__dict__") else ())
    return total


@pytest.mark.parametrize("dim, solver, numerics", [(2, "wcsph", {}), (2, "dfsph", {}), (3, "wcsph", {}),
                                                   (3, "dfsph", {"neighbour_skin": 0.2}),
                                                   (2, "wcsph", {"neighbour_list": False})])
def test_the_estimate_follows_the_allocated_arrays(device, dim, solver, numerics):
    """The estimate's array parts (all but Warp's hash grids, whose memory is not a wp.array) against the bytes of
    every wp.array the Simulation holds after a step: within 10 %, so an array added per particle shows here (on
    CUDA the row build's segment counts too)."""
    scene = _scene(dim, 0.02 if dim == 3 else 0.005, obstacle=True)
    sim = scene.build(device=device, solver=solver, **numerics)
    sim.advance(1e-4)  # the first reordering allocates its scratch
    est = resources.estimate(scene, sim.model.numerics, device)
    arrays = sum(v for k, v in est.device_parts.items() if not k.endswith("grid"))
    held = _array_bytes(sim, sim.solver, sim.model)
    assert abs(arrays - held) <= 0.1 * held, (arrays, held, est.device_parts)


def _build_peak(scene) -> int:
    """Peak bytes of NumPy (and other Python) allocations while the builder makes ``scene``'s Model and State."""
    tracemalloc.start()
    builder.build(scene, device="cpu")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


def test_the_host_estimate_bounds_the_builds_peak_per_particle():
    """The host part is the builder's NumPy peak per particle and lattice site: between halving the spacing (4x the
    particles, tank sites and walls twice) the measured peak grows by at most the estimate's growth, and by at
    least half of it."""
    coarse, fine = _scene(2, 0.002, obstacle=True), _scene(2, 0.001, obstacle=True)
    grown = _build_peak(fine) - _build_peak(coarse)
    num = ws.Numerics().resolve(2, None)
    estimated = resources.estimate(fine, num, "cpu").host_bytes - resources.estimate(coarse, num, "cpu").host_bytes
    assert grown <= estimated <= 2 * grown, (grown, estimated)


def _refused(excinfo, *texts):
    message = str(excinfo.value)
    for text in texts:
        assert text in message, message


def test_a_fine_spacing_is_refused_before_anything_is_allocated(monkeypatch):
    """Scene(spacing=1e-4) with a 1 x 0.5 m block: 5e7 particles, refused by the estimate (host memory set to 8 GB)
    with the count, the estimate and the free memory, having allocated next to nothing."""
    monkeypatch.setattr(resources, "host_available_bytes", lambda: 8 * GB)
    scene = ws.Scene(dim=2, spacing=1e-4)
    scene.add_fluid_block((0.0, 0.0), (1.0, 0.5))
    tracemalloc.start()
    with pytest.raises(SceneTooLarge) as info:
        scene.build(device="cpu")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    _refused(info, "50,000,000 fluid and 0 wall particles", "spacing 0.0001 m", "8 GB free", "max_particles")
    assert isinstance(info.value, ValueError) and info.value.estimate.fluid_particles == 50_000_000
    assert peak < 10**7  # bytes: no lattice was laid out (5e7 particles are gigabytes)


def test_a_huge_neighbour_capacity_is_refused_naming_it():
    """neighbour_capacity=10**9 would ask Warp for 8e11 bytes; the estimate names the list as the largest part."""
    with pytest.raises(SceneTooLarge) as info:
        _scene().build(device="cpu", neighbour_capacity=10**9)
    _refused(info, "neighbour_capacity = 1000000000", "free")


def test_max_particles_overrides_the_memory_check_and_limits_the_count(monkeypatch):
    monkeypatch.setattr(resources, "host_available_bytes", lambda: 10**5)  # bytes: nothing fits
    scene = _scene()
    fluid, walls = resources.particle_counts(scene, 2.0)
    with pytest.raises(SceneTooLarge, match="free"):
        scene.build(device="cpu")
    sim = scene.build(device="cpu", max_particles=fluid + walls)  # the user means it
    assert sim.fluid_count == fluid and sim.model.numerics.max_particles == fluid + walls
    with pytest.raises(SceneTooLarge, match=f"more than max_particles = {fluid + walls - 1:,}"):
        scene.build(device="cpu", max_particles=fluid + walls - 1)
    for bad in (0, -5, 2.5, True, "many"):
        with pytest.raises(ValueError, match="max_particles"):
            scene.build(device="cpu", max_particles=bad)


def test_cuda_devices_are_checked_against_their_free_memory(monkeypatch):
    """On a CUDA device the device arrays go against its free memory and the build's arrays against the host's (the
    estimate of a CPU build relabelled, and the free memory given, so that this runs without a GPU)."""
    scene = _scene(spacing=0.001)
    num = ws.Numerics().resolve(2, None)
    est = resources.estimate(scene, num, "cpu")
    est.device = "cuda:0"
    monkeypatch.setattr(resources, "estimate", lambda *args: est)

    def check(device_free, host_available):
        return resources.check(scene, num, "cpu", device_free=device_free, host_available=host_available)

    with pytest.raises(SceneTooLarge, match="free on cuda:0"):
        check(est.device_bytes, 100 * est.host_bytes)
    with pytest.raises(SceneTooLarge, match="host's"):
        check(100 * est.device_bytes, est.host_bytes)
    assert check(2 * est.device_bytes, 2 * est.host_bytes) is est


def test_estimate_memory_is_the_builds_estimate_without_building():
    scene = _scene(obstacle=True)
    est = ws.estimate_memory(scene, solver="dfsph", device="cpu", neighbour_skin=0.1)
    sim = scene.build(device="cpu", solver="dfsph", neighbour_skin=0.1)
    assert isinstance(est, ws.MemoryEstimate) and est.particles == sim.fluid_count + sim.model.boundary_count
    assert est.device == "cpu" and est.device_bytes == sum(est.device_parts.values()) > 0
    assert "Verlet skin list" in est.largest_parts(10)
    with pytest.raises(ValueError, match="cfl"):
        ws.estimate_memory(scene, cfl=-1.0)


def test_host_memory_is_read_from_the_system():
    free = resources.host_available_bytes()
    assert free is None or free > 0


def test_a_checkpoint_whose_spacing_was_edited_is_refused_on_load(tmp_path):
    """A checkpoint whose saved spacing is edited to 1e-5 m (1.5e8 particles) would take gigabytes to rebuild; it is
    a CheckpointError naming the count, before any lattice is laid out."""
    sim = _scene().build(device="cpu")
    path = sim.save(tmp_path / "c.npz")
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta"]))
    meta["scene"]["spacing"] = 1e-5
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "edited.npz", **arrays)
    tracemalloc.start()
    with pytest.raises(ws.CheckpointError) as info:
        ws.Simulation.load(tmp_path / "edited.npz", device="cpu")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    _refused(info, "edited.npz", "150,000,000 fluid", "spacing 1e-05 m")
    assert peak < 5 * 10**7


def test_the_command_line_refuses_a_scene_too_fine(capsys):
    assert cli.main(["run", "scenes/dam_break.py", "--set", "spacing=1e-4", "--out", "none", "--device", "cpu"]) == 2
    err = capsys.readouterr().err
    assert "1,000,000,000 fluid" in err and "max_particles" in err and "Traceback" not in err


def test_too_many_particles_for_int32_are_refused_even_with_max_particles():
    scene = ws.Scene(dim=3, spacing=1e-4)
    scene.add_fluid_block((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))  # 1e12
    with pytest.raises(SceneTooLarge, match="int32"):
        scene.build(device="cpu", max_particles=10**13)


def _tetrahedron(size=0.9, offset=0.05):
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) * size + offset
    return vertices, np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def test_a_fluid_mesh_too_fine_to_address_is_refused_before_its_lattice_is_laid_out(monkeypatch):
    """add_fluid_mesh lays its lattice out when it is added, before build's guard: at 1e-5 m a 0.9 m mesh's box holds
    7e14 sites, refused (SceneTooLarge, a ValueError) before a single one is tested against the mesh."""
    from warpsph.geometry import queries

    def no_query(*args, **kwargs):
        raise AssertionError("the lattice was tested against the mesh")

    monkeypatch.setattr(queries, "SurfaceQuery", no_query)
    scene = ws.Scene(dim=3, spacing=1e-5)
    scene.add_tank((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    with pytest.raises(ws.SceneTooLarge, match="lattice sites at spacing 1e-05 m"):
        scene.add_fluid_mesh(_tetrahedron())
    assert not scene.fluid_meshes


def test_the_points_inside_a_mesh_are_bounded_by_the_memory_given():
    from warpsph.geometry.queries import interior_points
    from warpsph.geometry.surface import make_surface

    surface = make_surface(_tetrahedron(), 3, None, None, 1.0, name="mesh")
    points = interior_points(surface, 0.05, name="mesh")
    assert len(points) > 100
    assert len(interior_points(surface, 0.05, name="mesh", max_bytes=24 * len(points))) == len(points)
    with pytest.raises(ws.SceneTooLarge, match="more than the host memory allows"):
        interior_points(surface, 0.05, name="mesh", max_bytes=24 * len(points) - 1)
