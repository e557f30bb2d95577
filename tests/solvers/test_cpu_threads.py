"""Numerics.cpu_threads: the CPU's neighbour passes split over host threads give the bits of one thread.

Each configuration runs a few dozen substeps with 1, 2 and 3 threads (3 does not divide the particle count) and
compares everything a run leaves: positions, velocities, densities, pressures, substeps, the last time step, the
clamp count, the neighbour list's overflow and DFSPH's iteration counts. A race (two threads updating one reduction)
makes runs differ from one another, so the split runs are repeated. The tests also check that the passes did split
(a split that silently fell back to one thread would pass the comparisons without testing anything).
"""

from __future__ import annotations

import collections

import numpy as np
import pytest
import warp as wp

import warpsph as ws
from warpsph import launches
from warpsph.options import MAX_CPU_THREADS, Numerics, default_cpu_threads

SUBSTEPS = 30


def dam_break(dim: int) -> ws.Scene:
    """A small dam break with walls: 2D 200 fluid particles, 3D about 360 (enough for 3 ranges of
    ``TEST_MIN_SPLIT_THREADS``)."""
    if dim == 2:
        scene = ws.Scene(dim=2, spacing=0.01, kinematic_viscosity=1e-6)
        scene.add_tank((0.0, 0.0), (0.4, 0.3))
        scene.add_fluid_block((0.0, 0.0), (0.1, 0.2))
        return scene
    scene = ws.Scene(dim=3, spacing=0.015, kinematic_viscosity=1e-6)
    scene.add_tank((0.0, 0.0, 0.0), (0.4, 0.3, 0.06))
    scene.add_fluid_block((0.0, 0.0, 0.0), (0.1, 0.2, 0.06))
    return scene


def channel() -> ws.Scene:
    """A 2D channel periodic along x, walls below and above (48 x 6 = 288 fluid particles)."""
    scene = ws.Scene(dim=2, spacing=0.005, gravity=(2.0, 0.0), kinematic_viscosity=1e-3, periodic=("x",))
    scene.add_tank((0.0, 0.0), (0.24, 0.03))
    scene.add_fluid_block((0.0, 0.0), (0.24, 0.03))
    return scene


#: the fewest threads per range in these tests: the scenes are small (a few hundred particles, for speed), and the
#: split's bits, not its speed, are what is tested
TEST_MIN_SPLIT_THREADS = 64


@pytest.fixture(autouse=True)
def small_ranges(monkeypatch):
    """Lets the small scenes split into several ranges (``launches.MIN_SPLIT_THREADS`` is set for speed)."""
    monkeypatch.setattr(launches, "MIN_SPLIT_THREADS", TEST_MIN_SPLIT_THREADS)


@pytest.fixture
def split_counts(monkeypatch):
    """Counts the split launches by kernel, host threads and number of ranges."""
    counts = collections.Counter()
    original = launches.LaunchReplays._split_command

    def counted(self, kernel, dim, inputs, split, ranges):
        counts[(kernel.key, self.threads, ranges)] += 1
        return original(self, kernel, dim, inputs, split, ranges)

    monkeypatch.setattr(launches.LaunchReplays, "_split_command", counted)
    return counts


def run(make, solver: str, threads: int, **numerics) -> dict:
    sim = make().build(device="cpu", solver=solver, cpu_threads=threads, **numerics)
    assert sim.model.numerics.cpu_threads == threads
    for _ in range(SUBSTEPS):
        sim.substep()
    out = {"positions": sim.positions(), "velocities": sim.velocities(), "densities": sim.densities(),
           "pressures": sim.pressures(), "substeps": sim.substeps, "dt": sim.clock.dt.numpy().copy(),
           "clamped": sim.clamped_count}
    if sim.solver.neighbours is not None:
        out["overflow"] = sim.solver.neighbours.overflow.numpy().copy()
        out["builds"] = sim.solver.neighbours.builds.numpy().copy()
    if solver == "dfsph":
        out["iterations"] = sim.solver.iteration_stats()
        out["density_iterations_total"] = int(sim.solver.density_iterations_total.numpy()[0])
        out["divergence_iterations_total"] = int(sim.solver.divergence_iterations_total.numpy()[0])
    return out


def assert_same(a: dict, b: dict, label: str) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], np.ndarray):
            assert a[key].dtype == b[key].dtype and np.array_equal(a[key], b[key]), f"{label}: {key} differs"
        else:
            assert a[key] == b[key], f"{label}: {key} {a[key]!r} != {b[key]!r}"


CASES = {
    "wcsph_2d_continuity": (lambda: dam_break(2), "wcsph", {"neighbour_skin": 0.0}),
    "wcsph_2d_verlet_skin": (lambda: dam_break(2), "wcsph", {"neighbour_skin": 0.2}),
    "wcsph_2d_summation_gather": (lambda: dam_break(2), "wcsph", {"density": "summation", "wall_sums": "gather",
                                                                  "neighbour_skin": 0.0}),
    "wcsph_2d_grid_queries": (lambda: dam_break(2), "wcsph", {"neighbour_list": False, "wall_sums": "gather"}),
    "wcsph_2d_periodic": (channel, "wcsph", {"c0": 5.0}),
    "wcsph_3d": (lambda: dam_break(3), "wcsph", {"wall_sums": "gather"}),
    "dfsph_2d": (lambda: dam_break(2), "dfsph", {"neighbour_skin": 0.0}),
    "dfsph_2d_verlet_gather": (lambda: dam_break(2), "dfsph", {"neighbour_skin": 0.2, "wall_sums": "gather"}),
    "dfsph_3d": (lambda: dam_break(3), "dfsph", {}),
}


@pytest.mark.parametrize("name", list(CASES))
def test_threads_give_the_bits_of_one_thread(name, split_counts):
    make, solver, numerics = CASES[name]
    one = run(make, solver, 1, **numerics)
    assert not split_counts, "one thread must not split"
    for threads, repeats in ((2, 2), (3, 1)):
        for repeat in range(repeats):
            assert_same(one, run(make, solver, threads, **numerics), f"{name}, {threads} threads, run {repeat}")
    threads = {t for _, t, _ in split_counts}
    assert threads == {2, 3}, f"the passes did not split as asked: {dict(split_counts)}"
    assert all(r >= t for _, t, r in split_counts)
    split_kernels = " ".join(key for key, _, _ in split_counts)
    expected = ["acceleration_pass"] if solver == "wcsph" else ["density_factor", "source_pass", "correction_pass",
                                                                  "nonpressure_pass"]
    if numerics.get("neighbour_list", True):
        expected.append("build_neighbour_list")
        if numerics.get("neighbour_skin", 0.1):  # the CPU's default skin is 0.1
            expected.append("filter_neighbour_list")
    if numerics.get("wall_sums") == "gather":
        expected.append("wall_gather")
    for kernel in expected:
        assert kernel in split_kernels, f"{kernel} was not split: {dict(split_counts)}"


def test_overflow_and_clamp_counts_are_folded(split_counts):
    """A list too short for the neighbourhoods overflows in every range, and the folded maximum is that of one
    thread."""

    def overflowed(threads):
        sim = dam_break(2).build(device="cpu", cpu_threads=threads, neighbour_capacity=6, neighbour_skin=0.0)
        solver = sim.solver
        solver.compute_density(sim.state)
        return solver.neighbours.overflow.numpy().copy(), solver.neighbours.fluid_counts.numpy().copy()

    overflow, counts = overflowed(1)
    assert overflow[0] > 6
    for threads in (2, 3, 2):
        other_overflow, other_counts = overflowed(threads)
        assert np.array_equal(overflow, other_overflow) and np.array_equal(counts, other_counts)
    assert split_counts


@wp.kernel
def _reduce(first: int, values: wp.array(dtype=wp.float32), largest: wp.array(dtype=wp.float32),
            count: wp.array(dtype=wp.int32), total: wp.array(dtype=wp.int64)):
    i = first + wp.tid()
    wp.atomic_max(largest, 0, values[i])
    wp.atomic_add(count, 0, 1)
    wp.atomic_add(total, i % 7, wp.int64(i))


@pytest.mark.parametrize("threads", [1, 2, 3, 4])
def test_split_reductions_equal_one_thread(threads):
    """A kernel whose every thread reduces into the same slots: the split launch's maxima and integer sums, folded
    after the join, are those of the whole launch, and they start from the arrays' values (a launch adds to them)."""
    n = 20011  # prime: no thread count divides it
    values = wp.array(np.random.default_rng(1).random(n, dtype=np.float32), dtype=wp.float32, device="cpu")
    split = launches.Split(first="first", maxima=("largest",), sums=("count", "total"))

    def reduce(t):
        replays = launches.LaunchReplays("cpu", threads=t)
        largest = wp.zeros(1, dtype=wp.float32, device="cpu")
        count = wp.array([5], dtype=wp.int32, device="cpu")
        total = wp.zeros(7, dtype=wp.int64, device="cpu")
        for _ in range(3):
            replays.launch(_reduce, n, [0, values, largest, count, total], split=split)
        return largest.numpy(), count.numpy(), total.numpy()

    largest, count, total = reduce(threads)
    assert largest[0] == values.numpy().max()
    assert count[0] == 5 + 3 * n
    expected = np.zeros(7, dtype=np.int64)
    np.add.at(expected, np.arange(n) % 7, np.arange(n, dtype=np.int64))
    assert np.array_equal(total, 3 * expected)


def test_tape_keeps_one_thread(split_counts):
    """Under a recording wp.Tape the taped passes run as one launch each (the tape records launches), and the taped
    step gives the bits of the untaped one."""
    sim = dam_break(2).build(device="cpu", cpu_threads=2, neighbour_skin=0.0)
    solver = sim.solver
    start = sim.state.clone(requires_grad=True)
    taped, plain = start.clone(requires_grad=True), start.clone(requires_grad=True)
    dt = wp.array([1e-4], dtype=wp.float32, device="cpu")
    tape = wp.Tape()
    with tape:
        solver.step(start, taped, dt, scratch=solver.new_scratch(requires_grad=True))
    assert not any("acceleration_pass" in key or "continuity_drift" in key for key, _, _ in split_counts)
    assert any("acceleration_pass" in launch[0].key for launch in tape.launches)  # taped as one launch
    solver.step(start, plain, dt)
    assert any("acceleration_pass" in key for key, _, _ in split_counts)
    assert np.array_equal(taped.positions.numpy(), plain.positions.numpy())
    assert np.array_equal(taped.densities.numpy(), plain.densities.numpy())


@pytest.mark.parametrize("bad", [0, -1, 2.5, "2", True, MAX_CPU_THREADS + 1])
def test_bad_thread_counts(bad):
    with pytest.raises(ValueError, match="cpu_threads"):
        Numerics(cpu_threads=bad).resolve(2, "cpu")


def test_default_by_device():
    assert Numerics().resolve(2, "cpu").cpu_threads == default_cpu_threads(True)
    assert Numerics().resolve(2).cpu_threads is None  # no device: left unresolved
    assert default_cpu_threads(False) == 1
    assert Numerics(cpu_threads=3).resolve(3, "cpu").cpu_threads == 3


def test_checkpoint_keeps_the_count(tmp_path):
    sim = dam_break(2).build(device="cpu", cpu_threads=3, neighbour_skin=0.0)
    for _ in range(3):
        sim.substep()
    path = sim.save(tmp_path / "run.npz")
    loaded = ws.Simulation.load(path, device="cpu")
    assert loaded.model.numerics.cpu_threads == 3
    for _ in range(5):
        sim.substep()
        loaded.substep()
    assert np.array_equal(sim.positions(), loaded.positions())


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_frame_graphs_keep_the_bits(solver):
    """A CPU graph capture (Simulation.frame_graphs) records launches, not the folds of split reductions: captured
    substeps run their launches whole and give the bits of one thread."""
    def advanced(threads):
        sim = dam_break(2).build(device="cpu", solver=solver, cpu_threads=threads, neighbour_skin=0.0)
        sim.frame_graphs = True
        sim.advance(0.01)
        assert sim.frame_graphs
        return sim.positions(), sim.velocities(), sim.substeps

    one, two = advanced(1), advanced(2)
    assert np.array_equal(one[0], two[0]) and np.array_equal(one[1], two[1]) and one[2] == two[2]


def test_a_split_naming_a_missing_argument_is_refused():
    values = wp.zeros(4096, dtype=wp.float32, device="cpu")
    replays = launches.LaunchReplays("cpu", threads=2)
    counters = [wp.zeros(1, dtype=wp.float32, device="cpu"), wp.zeros(1, dtype=wp.int32, device="cpu"),
                wp.zeros(7, dtype=wp.int64, device="cpu")]
    with pytest.raises(ValueError, match="no argument 'largest_speed'"):
        replays.launch(_reduce, 4096, [0, values, *counters], split=launches.Split(first="first",
                                                                                  maxima=("largest_speed",)))
