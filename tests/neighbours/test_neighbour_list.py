"""Per-step neighbour lists (``Numerics.neighbour_list``, ``warpsph/neighbours/neighbour_list.py``).

1. the list of every fluid particle holds exactly its fluid neighbours j != i and wall neighbours within h, found by
   a float64 brute force over all pairs (and periodic images); pairs within 1e-5 h of the support are not judged
2. runs with the list equal runs without it (WCSPH continuity and summation density, 2D and 3D, a periodic channel
   with walls; DFSPH): bitwise on the CPU, where the list keeps the order of the grid loops; to float32 rounding on
   CUDA (atomic adds in another order) and with a Verlet skin (pairs in the order of the last skin build); with a
   skin, the step's list is exact (brute force) several substeps after the skin list was built
3. a capacity too small for the neighbourhoods makes the divergence guard raise SimulationDiverged naming the
   overflow; bad keywords raise ValueError naming the parameter
4. ``warpsph bench --neighbour-list both`` measures each row with and without the list
(The graph capture and wp.Tape gradient tests run with the list too: test_graph_capture.py, test_embedding.py.)
"""

import json

import numpy as np
import pytest
import warp as wp

import warpsph as ws
from warpsph.cli import main
from warpsph.cli.bench import dam_break_scene
from warpsph.neighbours.cell_build import make_cell_build_kernel
from warpsph.neighbours.neighbour_list import (
    default_capacity,
    gather_sorted_positions,
    make_build_kernel,
    squared_radius_limit,
)
from warpsph.neighbours.periodic import image_shifts
from warpsph.neighbours.row_build import RowBuild


def channel(dim, dx=0.01):
    """A channel periodic along x with walls in y (and z in 3D), half filled: walls and images in one scene."""
    upper = (0.06, 0.05) if dim == 2 else (0.05, 0.04, 0.04)
    scene = ws.Scene(dim=dim, spacing=dx, periodic=("x",))
    scene.add_tank((0.0,) * dim, upper)
    scene.add_fluid_block((0.0,) * dim, (upper[0], 0.03) + upper[2:])
    return scene


def brute_force_sets(sim):
    """Per fluid particle: the sets of (j, image) and (k, image) within h, float64, and the pairs near the support
    (|r - h| < 1e-5 h) that are left unjudged."""
    m = sim.model
    h = m.support_radius
    x = sim.state.positions.numpy().astype(np.float64)
    xb = m.boundary_positions.numpy().astype(np.float64)
    shifts = np.array(image_shifts(m.config), dtype=np.float64)
    fluid, walls, unsure = [], [], []
    for i in range(len(x)):
        f, w, u = set(), set(), set()
        for s, shift in enumerate(shifts):
            q = x[i] + shift
            for name, pts, out in (("f", x, f), ("w", xb, w)):
                r = np.linalg.norm(q - pts, axis=1)
                for j in np.nonzero(r < h * (1 + 1e-5))[0]:
                    if name == "f" and j == i:
                        continue
                    (u if abs(r[j] - h) < 1e-5 * h else out).add((name, int(j), s))
        fluid.append(f)
        walls.append(w)
        unsure.append(u)
    return fluid, walls, unsure


@pytest.mark.parametrize("case", ["dam_break_3d", "channel_2d", "channel_3d"])
def test_list_holds_exactly_the_pairs_within_h(device, case):
    if case == "dam_break_3d":
        sim = dam_break_scene(600, "default").build(device=device, neighbour_list=True)
    else:
        sim = channel(int(case[-2])).build(device=device, neighbour_list=True)
    rng = np.random.default_rng(3)
    pos = sim.state.positions.numpy()
    dim = sim.model.dim
    pos[:, :dim] += rng.uniform(-0.2, 0.2, (len(pos), dim)) * sim.model.spacing  # off the lattice
    if sim.model.config.periodic_axes:
        lo, hi = sim.model.config.periodic_lower[0], sim.model.config.periodic_upper[0]
        pos[:, 0] = lo + np.mod(pos[:, 0] - lo, hi - lo)
    sim.state.positions.assign(pos)
    sim.solver.compute_density(sim.state)
    nl = sim.solver.neighbours
    assert int(nl.overflow.numpy()[0]) == 0
    images = 3 ** len(sim.model.config.periodic_axes)
    entries = nl.entries.numpy()
    nf, nw = nl.fluid_counts.numpy(), nl.wall_counts.numpy()
    K = nl.capacity
    fluid, walls, unsure = brute_force_sets(sim)
    for i in range(len(pos)):
        got_f = {("f", int(e) // images, int(e) % images) for e in entries[:nf[i], i]}
        got_w = {("w", int(e) // images, int(e) % images) for e in entries[K - nw[i]:, i]}
        assert len(got_f) == nf[i] and len(got_w) == nw[i]  # no pair twice
        assert got_f - unsure[i] == fluid[i], i
        assert got_w - unsure[i] == walls[i], i
    assert nw.sum() > 0 and nf.min() > 0


@pytest.mark.parametrize("case", ["dam_break_3d", "channel_2d"])
def test_verlet_list_is_exact_between_builds(device, case):
    """With a skin the step's list, filtered from the skin list built up to several substeps earlier, still holds
    exactly the pairs within h at the current positions (brute force), and the skin list is reused."""
    kw = {"neighbour_list": True, "neighbour_skin": 0.3, "reorder_every": 0}
    sim = (dam_break_scene(600, "default") if case == "dam_break_3d" else channel(2)).build(device=device, **kw)
    sim.clock.end_time.fill_(1.0e3)
    rng = np.random.default_rng(5)
    dim = sim.model.dim
    vel = np.zeros((sim.fluid_count, 3), np.float32)
    vel[:, :dim] = rng.normal(0.0, 0.3, (sim.fluid_count, dim))  # a stirred start: particles move between builds
    sim.state.velocities.assign(vel)
    for _ in range(15):
        sim.substep()
    nl = sim.solver.neighbours
    builds = int(nl.builds.numpy()[0])
    assert 1 <= builds < 15
    moved = np.linalg.norm(sim.state.positions.numpy() - nl.reference_positions.numpy(), axis=1).max()
    assert moved > 0.05 * sim.model.support_radius  # the list below is filtered from an older skin list
    sim.solver.compute_density(sim.state)  # the list of the current positions (no rebuild if within the skin)
    assert int(nl.builds.numpy()[0]) == builds
    images = 3 ** len(sim.model.config.periodic_axes)
    entries = nl.entries.numpy()
    nf, nw = nl.fluid_counts.numpy(), nl.wall_counts.numpy()
    K = nl.capacity
    fluid, walls, unsure = brute_force_sets(sim)
    for i in range(sim.fluid_count):
        got_f = {("f", int(e) // images, int(e) % images) for e in entries[:nf[i], i]}
        got_w = {("w", int(e) // images, int(e) % images) for e in entries[K - nw[i]:, i]}
        assert got_f - unsure[i] == fluid[i], i
        assert got_w - unsure[i] == walls[i], i
    assert int(nl.overflow.numpy()[0]) == 0


def run(scene_fn, device, steps, **kw):
    sim = scene_fn().build(device=device, **kw)
    sim.clock.end_time.fill_(1.0e3)
    for _ in range(steps):
        sim.substep()
    return sim


@pytest.mark.parametrize("case,kw", [
    ("dam_break_3d", {}),
    ("dam_break_2d", {"density": "summation"}),
    ("channel_2d", {"density_diffusion": 0.1}),
    ("dam_break_3d", {"solver": "dfsph"}),
    ("dam_break_3d", {"neighbour_skin": 0.1}),
    ("dam_break_3d", {"solver": "dfsph", "neighbour_skin": 0.1}),
], ids=["wcsph-3d", "wcsph-2d-summation", "wcsph-periodic", "dfsph-3d", "wcsph-3d-skin", "dfsph-3d-skin"])
def test_runs_with_and_without_the_list_agree(device, case, kw):
    scene_fn = {"dam_break_3d": lambda: dam_break_scene(500, "default"),
                "dam_break_2d": lambda: dam_break_scene(400, "2d"),
                "channel_2d": lambda: channel(2)}[case]
    steps = 12
    skin = kw.pop("neighbour_skin", 0.0)
    plain = run(scene_fn, device, steps, **kw)
    listed = run(scene_fn, device, steps, neighbour_list=True, neighbour_skin=skin, **kw)
    assert int(listed.solver.neighbours.overflow.numpy()[0]) == 0
    assert listed.substeps == plain.substeps == steps
    if device == "cpu" and skin == 0.0:  # the same pairs in the same order: the same bits
        assert listed.time == plain.time
        np.testing.assert_array_equal(listed.positions(), plain.positions())
        np.testing.assert_array_equal(listed.velocities(), plain.velocities())
        np.testing.assert_array_equal(listed.densities(), plain.densities())
    else:
        tol = 1e-5 * plain.model.spacing
        np.testing.assert_allclose(listed.positions(), plain.positions(), rtol=0.0, atol=tol)
        np.testing.assert_allclose(listed.velocities(), plain.velocities(), rtol=0.0, atol=tol * 1e3)
    assert float(np.abs(plain.velocities()).max()) > 0.0  # the flow moved: the comparison is not of rest states


def test_overflow_raises_simulation_diverged(device):
    sim = dam_break_scene(300, "default").build(device=device, neighbour_list=True, neighbour_capacity=8)
    with pytest.raises(ws.SimulationDiverged, match="neighbour list overflow") as info:
        sim.advance(0.002)
    assert "neighbour_capacity" in str(info.value)
    assert info.value.quantity.startswith("neighbour list overflow")


def test_default_capacity_and_bad_keywords():
    assert default_capacity(2.0, 3) == 52 and default_capacity(2.0, 2) == 20
    scene = dam_break_scene(200, "2d")
    with pytest.raises(ValueError, match="neighbour_list"):
        scene.build(device="cpu", neighbour_list="yes")
    with pytest.raises(ValueError, match="neighbour_capacity"):
        scene.build(device="cpu", neighbour_list=True, neighbour_capacity=0)
    with pytest.raises(ValueError, match="neighbour_skin"):
        scene.build(device="cpu", neighbour_list=True, neighbour_skin=1.5)
    with pytest.raises(ValueError, match="neighbour_skin"):
        scene.build(device="cpu", neighbour_list=False, neighbour_skin=0.1)
    # None (default): on, on every device (measured faster on the CPU and on an H100)
    assert scene.build(device="cpu").model.config.neighbour_list
    assert not scene.build(device="cpu", neighbour_list=False).model.config.neighbour_list


def test_bench_measures_both_list_settings(tmp_path):
    rc = main(["bench", "--device", "cpu", "--n", "300", "--repeats", "1", "--warmup", "1", "--variants", "2d",
               "--support-ratios", "default", "--no-example", "--neighbour-list", "both", "--numerics", "neighbour_skin=0",
               "--out", str(tmp_path)])
    assert rc == 0
    rows = json.loads((tmp_path / "bench_cpu.json").read_text())["rows"]
    assert [r["neighbour_list"] for r in rows] == ["off", "on"]
    assert rows[1]["bytes_per_fluid_particle"] > rows[0]["bytes_per_fluid_particle"]
    assert rows[1]["neighbour_list_bytes_per_fluid_particle"] == pytest.approx(4 * (20 + 2) + 12, rel=0.01)


def test_entries_that_would_overflow_int32_are_refused():
    """An entry is index * 3^k + image (k periodic axes) in an int32: with 3 periodic axes a fluid index from
    79.5 M up would wrap to a negative index (out-of-bounds reads on CUDA), so the list refuses such scenes."""
    from warpsph.neighbours.neighbour_list import MAX_ENTRY, check_entry_range

    for axes in range(4):
        cfg = axes
        images = 3 ** axes
        most = (MAX_ENTRY + 1) // images  # indices 0 .. most - 1: the last entry is (most - 1) * images + images - 1
        check_entry_range(cfg, most, 0)
        check_entry_range(cfg, 10, most)
        for fluid, wall in ((most + 1, 0), (10, most + 1)):
            with pytest.raises(ValueError, match="neighbour_list: .*neighbour_list=False"):
                check_entry_range(cfg, fluid, wall)


def test_a_full_list_holds_only_what_its_counts_say(device):
    """A periodic channel with walls and a list too small for its neighbourhoods: the fluid and wall entries the
    counts name are what was stored (each a true neighbour within h, fluid among fluid, walls among walls): across
    the periodic images the two kinds interleave, and counts that named unwritten or other-kind slots read a wall
    index as a fluid one (out of bounds where walls outnumber the fluid)."""
    sim = channel(2).build(device=device, neighbour_list=True, neighbour_capacity=6, c0=5.0)
    sim.solver.compute_density(sim.state)
    nl = sim.solver.neighbours
    assert int(nl.overflow.numpy()[0]) > 6  # the list was full
    images = 3 ** len(sim.model.config.periodic_axes)
    entries, K = nl.entries.numpy(), nl.capacity
    nf, nw = nl.fluid_counts.numpy(), nl.wall_counts.numpy()
    assert np.all(nf + nw <= K)
    fluid, walls, unsure = brute_force_sets(sim)
    for i in range(sim.fluid_count):
        got_f = {("f", int(e) // images, int(e) % images) for e in entries[:nf[i], i]}
        got_w = {("w", int(e) // images, int(e) % images) for e in entries[K - nw[i]:, i]}
        assert got_f <= fluid[i] | unsure[i], i
        assert got_w <= walls[i] | unsure[i], i
        assert len(got_f) == nf[i] and len(got_w) == nw[i], i


def test_a_reordering_rebuilds_the_verlet_list():
    """The skin list stores particle slots, which a reordering of the State permutes: the next substep builds it
    anew even when no particle has moved (here: a fluid at rest, which alone would reuse the list)."""
    scene = ws.Scene(dim=2, spacing=0.01, gravity=(0.0, 0.0))
    scene.add_tank((0.0, 0.0), (0.1, 0.1))
    scene.add_fluid_block((0.0, 0.0), (0.1, 0.1))
    sim = scene.build(device="cpu", neighbour_skin=0.2, reorder_every=0, c0=5.0)
    for _ in range(3):
        sim.substep()
    nl = sim.solver.neighbours
    builds = int(nl.builds.numpy()[0])
    sim.substep()
    assert int(nl.builds.numpy()[0]) == builds  # at rest: the skin list is reused
    sim._reorder()
    sim.substep()
    assert int(nl.builds.numpy()[0]) == builds + 1


def test_a_given_capacity_grows_the_verlet_lists_skin_list_too():
    """neighbour_capacity (the slots within h, which the overflow message tells users to raise) also sizes the skin
    list of a Verlet list, by the volume ratio (1 + skin)^dim; without it both take their defaults."""
    scene = dam_break_scene(600, "default")
    listed = scene.build(device="cpu", neighbour_skin=0.1, neighbour_capacity=100).solver.neighbours
    assert listed.capacity == 100 and listed.skin_capacity == 136  # 100 x 1.1^3 = 133.1, in fours
    default = scene.build(device="cpu", neighbour_skin=0.1).solver.neighbours
    assert default.skin_capacity == default_capacity(2.0 * 1.1, 3)


def row_build_lists(sim, grid, radius, rows=None, slots=None):
    """The list of the pairs within ``radius`` (m) by the row build's two launches: entries, fluid and wall counts,
    overflow, the build counter and the reference positions (numpy). ``rows`` (default ``rows_per_axis``) sets the
    segments per axis: fewer leave the particles whose query has more rows to one thread each; ``slots`` the entries
    each segment keeps for the write (0: it scans its row again; few: fuller rows are scanned again)."""
    nl = sim.solver.neighbours
    device, n = sim.model.device, sim.fluid_count
    build = RowBuild(sim.model.config, n, radius, nl.support_radius, device, rows=rows, slots=slots)
    out = [wp.zeros_like(nl.entries), wp.zeros_like(nl.fluid_counts), wp.zeros_like(nl.wall_counts),
           wp.zeros(1, dtype=wp.int32, device=device)]
    builds = wp.zeros(1, dtype=wp.int32, device=device)
    reference = wp.zeros(n, dtype=wp.vec3, device=device)
    gate = wp.ones(1, dtype=wp.float32, device=device)
    grids = [grid.id, nl.sorted_positions, nl._boundary_grid, nl.sorted_boundary_positions, *nl.grid_dims]

    def launch(kernel, threads, inputs, taped):
        wp.launch(kernel, dim=threads, device=device, inputs=inputs)

    build.launch(launch, grids, radius, squared_radius_limit(radius), nl.wall_cells, *out, gate, reference, builds, n)
    return [a.numpy() for a in out] + [builds.numpy(), reference.numpy()]


@pytest.mark.parametrize("case,capacity", [("dam_break_3d", None), ("channel_2d", None), ("channel_3d", None),
                                           ("dam_break_3d", 12)])
def test_cell_and_row_builds_write_the_particle_build_lists(device, case, capacity):
    """The CPU's build (one thread per grid cell, ``cell_build``), the small scenes' build (one thread per row of a
    particle's scan, ``row_build``) and the particle build give the same entries in every slot, the same counts and
    the same overflow, off the lattice, across periodic faces, at the Verlet skin's radius, with lists too short
    (capacity 12), with too few segments (2 rows, so that one thread scans a query's rows) and with the rows' entries
    kept for the write, none kept or too few slots to keep them all, on every device."""
    kw = {"neighbour_list": True}
    if capacity:
        kw["neighbour_capacity"] = capacity
    sim = (dam_break_scene(600, "default") if case == "dam_break_3d" else channel(int(case[-2]))).build(
        device=device, **kw)
    rng = np.random.default_rng(11)
    pos = sim.state.positions.numpy()
    dim = sim.model.dim
    pos[:, :dim] += rng.uniform(-0.3, 0.3, (len(pos), dim)) * sim.model.spacing
    if sim.model.config.periodic_axes:
        lo, hi = sim.model.config.periodic_lower[0], sim.model.config.periodic_upper[0]
        pos[:, 0] = lo + np.mod(pos[:, 0] - lo, hi - lo)
    sim.state.positions.assign(pos)
    grid = sim.solver.search.grid
    grid.build(sim.state.positions)
    nl = sim.solver.neighbours
    nl.build(grid.id, sim.state.positions)  # fills the sorted positions both kernels read
    cfg = sim.model.config
    cells = int(np.prod(nl.grid_dims))
    for radius in (nl.support_radius, 1.1 * nl.support_radius):
        results = []
        for kernel, threads in ((make_build_kernel(cfg), sim.fluid_count), (make_cell_build_kernel(cfg), cells)):
            out = [wp.zeros_like(nl.entries), wp.zeros_like(nl.fluid_counts), wp.zeros_like(nl.wall_counts),
                   wp.zeros(1, dtype=wp.int32, device=device)]
            builds = wp.zeros(1, dtype=wp.int32, device=device)
            reference = wp.zeros(sim.fluid_count, dtype=wp.vec3, device=device)
            wp.launch(kernel, dim=threads, device=device,
                      inputs=[grid.id, nl.sorted_positions, nl._boundary_grid, nl.sorted_boundary_positions,
                              *nl.grid_dims, radius, squared_radius_limit(radius), nl.wall_cells, *out,
                              wp.ones(1, dtype=wp.float32, device=device), 0.0, reference, builds, 0])
            results.append([a.numpy() for a in out] + [builds.numpy(), reference.numpy()])
        results.append(row_build_lists(sim, grid, radius))
        results.append(row_build_lists(sim, grid, radius, slots=0))  # every row scanned again by the write
        results.append(row_build_lists(sim, grid, radius, slots=3))  # the fuller rows scanned again
        results.append(row_build_lists(sim, grid, radius, rows=2))  # a query of 3 rows or more: one thread
        for other in results[1:]:
            for got, expected in zip(other, results[0]):
                np.testing.assert_array_equal(got, expected)
        entries, fluid_counts, wall_counts, overflow = results[0][:4]
        assert fluid_counts.sum() > 0 and (wall_counts.sum() > 0 or case != "dam_break_3d")
        assert (overflow[0] > 0) == bool(capacity)


@pytest.mark.parametrize("radius", [0.02, 2.0e-3, 1.0 / 3.0, 0.0125 * 2.5, 7.3e-5, 1.1 * 0.004])
def test_squared_radius_limit_keeps_the_pairs_of_the_square_root_test(radius):
    """s < squared_radius_limit(r) exactly when sqrt(s) < r in float32, for the squares around r^2 (the lattice puts
    pairs at exactly r = h)."""
    r = np.float32(radius)
    limit = np.float32(squared_radius_limit(radius))
    s = np.float32(r * r)
    around = [s]
    for direction in (0.0, np.inf):
        t = s
        for _ in range(8):
            t = np.nextafter(t, np.float32(direction))
            around.append(t)
    for s in around:
        assert (s < limit) == (np.sqrt(s) < r), (s, limit)


def test_small_scenes_build_their_lists_by_row_on_cuda(device, monkeypatch):
    """Below ``ROW_BUILD_BELOW`` fluid particles CUDA builds the list by row (the CPU by cell), and the run then
    repeats the particle build's run bit for bit: the same lists, positions and velocities after a few substeps."""
    import warpsph.neighbours.neighbour_list as nlist

    scene = dam_break_scene(600, "default")
    runs = []
    for below in (nlist.ROW_BUILD_BELOW, 0):
        monkeypatch.setattr(nlist, "ROW_BUILD_BELOW", below)
        sim = scene.build(device=device, neighbour_list=True)
        by_row = sim.solver.neighbours._by_row is not None
        assert by_row == (below > sim.fluid_count and wp.get_device(device).is_cuda)
        for _ in range(5):
            sim.substep()
        nl = sim.solver.neighbours
        runs.append([nl.entries.numpy(), nl.fluid_counts.numpy(), nl.wall_counts.numpy(),
                     sim.state.positions.numpy(), sim.state.velocities.numpy()])
    for got, expected in zip(*runs):
        np.testing.assert_array_equal(got, expected)


def test_a_gather_launch_needs_the_list(device):
    """NeighbourSearch.build's ``gather`` rides in the list's first launch: without the list it is refused, not
    dropped (the pressures it would write would be missing)."""
    scene = ws.Scene(dim=2, spacing=0.01)
    scene.add_tank((0.0, 0.0), (0.1, 0.1))
    scene.add_fluid_block((0.0, 0.0), (0.1, 0.05))
    sim = scene.build(device=device, neighbour_list=False)
    with pytest.raises(ValueError, match="gather needs the neighbour list"):
        sim.solver.search.build(sim.state.positions, gather=(None, ()))


@pytest.mark.parametrize("moving", (False, True))
def test_the_list_reads_resting_walls_in_place(device, moving):
    """The list scans the walls in their grid's order: where no solid moves that is the Model's own array (it sorted
    the walls into that order), with no copy; where a solid moves, a copy gathered after each rebuild of the walls'
    grid, which then holds the moved positions in the grid's order."""
    scene = ws.Scene(dim=2, spacing=0.01)
    scene.add_tank((0.0, 0.0), (0.3, 0.2))
    scene.add_fluid_block((0.0, 0.0), (0.1, 0.1))
    scene.add_obstacle_box((0.2, 0.0), (0.22, 0.05),
                           motion=ws.motion.Oscillation("x", 0.02, 2.0) if moving else None)
    sim = scene.build(device=device, neighbour_skin=0.0)
    nl = sim.solver.search.neighbour_list
    assert (nl.sorted_boundary_positions is sim.model.boundary_positions) == (not moving)
    sim.advance(0.05)
    walls = sim.model.boundary_positions
    in_grid_order = wp.zeros_like(walls)
    wp.launch(gather_sorted_positions, len(walls), inputs=[sim.model.boundary_grid.id, walls, in_grid_order],
              device=sim.model.device)
    np.testing.assert_array_equal(nl.sorted_boundary_positions.numpy(), in_grid_order.numpy())
