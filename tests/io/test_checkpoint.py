"""Checkpoint/restart (bitwise resumption, clear errors) and the halve-the-CFL retry of diverged frames."""

import json
import warnings

import numpy as np
import pytest
import warp as wp

import warpsph as ws
from warpsph import CheckpointError

FPS = 50.0


def small_dam_break(device, obstacle=False, **numerics):
    scene = ws.Scene(dim=2, spacing=0.01, gravity=(0.0, -9.81))
    scene.add_tank((0.0, 0.0), (0.3, 0.2))
    scene.add_fluid_block((0.0, 0.0), (0.1, 0.2))
    if obstacle:
        scene.add_obstacle_box((0.2, 0.0), (0.22, 0.04))
    return scene.build(device=device, **numerics)


def run_frames(sim, first, last):
    for frame in range(first, last + 1):
        sim.frame = frame
        sim.advance_to(frame / FPS)


def assert_same_run(a, b):
    assert a.time == b.time and a.substeps == b.substeps and a.frame == b.frame
    assert a.clamped_count == b.clamped_count
    assert a.last_dt == b.last_dt
    np.testing.assert_array_equal(a.ids(), b.ids())
    np.testing.assert_array_equal(a.positions(), b.positions())
    np.testing.assert_array_equal(a.velocities(), b.velocities())
    np.testing.assert_array_equal(a.state.densities.numpy(), b.state.densities.numpy())  # the integrated density
    np.testing.assert_array_equal(a.densities(), b.densities())
    np.testing.assert_array_equal(a.pressures(), b.pressures())


VERLET = {"neighbour_list": True, "neighbour_skin": 0.2, "reorder_every": 0}  # no reordering: no forced rebuilds


@pytest.mark.parametrize("numerics", [{"density": "continuity"}, {"density": "summation"}, {"solver": "dfsph"},
                                      VERLET, {"solver": "dfsph", **VERLET}],
                         ids=["continuity", "summation", "dfsph", "verlet", "dfsph-verlet"])
def test_resumed_run_is_bitwise_identical(device, tmp_path, numerics):
    """WCSPH in both density modes, and DFSPH, whose warm starts (per particle, reordered with the particles) and
    last time step carry over between steps and must be in the checkpoint; with a Verlet neighbour list its skin
    list and reference positions carry over too (a rebuilt list sums the pairs in another order)."""
    n_frames, k = 8, 3
    straight = small_dam_break(device, obstacle=True, **numerics)
    run_frames(straight, 1, n_frames)

    first = small_dam_break(device, obstacle=True, **numerics)
    run_frames(first, 1, k)
    path = first.save(tmp_path / "dam.npz")
    stats = first.solver_iterations()  # DFSPH: iteration counters and last residuals
    del first
    resumed = ws.Simulation.load(path, device=device)
    assert resumed.frame == k and resumed.time == k / FPS and resumed.solver_iterations() == stats
    run_frames(resumed, k + 1, n_frames)
    assert straight.time == n_frames / FPS
    assert_same_run(straight, resumed)
    assert np.ptp(straight.positions()[:, 0]) > 0.15  # the column did collapse: the comparison is not of a still state


def test_periodic_run_resumes(tmp_path):
    """The periodic axes are part of the saved scene: a channel periodic along x resumes bitwise (without them the
    rebuilt scene would have walls on the periodic faces and the load would be refused)."""
    scene = ws.Scene(dim=2, spacing=0.01, gravity=(0.0, -9.81), periodic=("x",))
    scene.add_tank((0.0, 0.0), (0.2, 0.1))
    scene.add_fluid_block((0.0, 0.0), (0.2, 0.06), velocity=(0.1, 0.0))
    straight, first = scene.build(device="cpu"), scene.build(device="cpu")
    for sim in (straight, first):
        sim.advance_to(0.01)  # the same frame ends: a step clipped at 0.01 s is part of both runs
    straight.advance_to(0.03)
    resumed = ws.Simulation.load(first.save(tmp_path / "channel.npz"), device="cpu")
    assert resumed.scene.periodic == (0,) and resumed.model.boundary_count == straight.model.boundary_count
    resumed.advance_to(0.03)
    assert_same_run(straight, resumed)


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_checkpoint_keeps_reordering_settings(tmp_path, solver):
    """reorder_every and frame_graphs (graph replays reorder at batch ends) move the reordering points, so they are
    saved: a run with both changed from their defaults resumes bitwise."""
    def build():
        sim = small_dam_break("cpu", solver=solver)
        sim.reorder_every, sim.frame_graphs = 3, True
        return sim
    straight, first = build(), build()
    run_frames(straight, 1, 6)
    run_frames(first, 1, 2)
    resumed = ws.Simulation.load(first.save(tmp_path / "r.npz"), device="cpu")
    assert resumed.reorder_every == 3 and resumed.frame_graphs
    run_frames(resumed, 3, 6)
    assert_same_run(straight, resumed)


def test_checkpoint_keeps_changed_coefficients_and_settings(tmp_path):
    sim = small_dam_break("cpu")
    sim.advance_to(0.02)
    sim.model.coefficients.alpha.fill_(0.3)
    sim.model.coefficients.gravity.fill_(wp.vec3(0.0, -5.0, 0.0))
    sim.speed_limit = 7.5
    sim.retry_diverged_frames = 2
    resumed = ws.Simulation.load(sim.save(tmp_path / "c.npz"), device="cpu")
    assert float(resumed.model.coefficients.alpha.numpy()[0]) == pytest.approx(0.3)
    np.testing.assert_array_equal(resumed.model.coefficients.gravity.numpy(), sim.model.coefficients.gravity.numpy())
    assert resumed.speed_limit == 7.5 and resumed.retry_diverged_frames == 2 and resumed.min_dt == sim.min_dt
    assert resumed.model.numerics == sim.model.numerics
    sim.advance_to(0.04)
    resumed.advance_to(0.04)
    np.testing.assert_array_equal(sim.positions(), resumed.positions())


def test_checkpoint_errors(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        ws.Simulation.load(tmp_path / "missing.npz")
    bad = tmp_path / "garbage.npz"
    bad.write_bytes(b"not a zip archive at all")
    with pytest.raises(CheckpointError, match="not a readable .npz"):
        ws.Simulation.load(bad)
    other = tmp_path / "other.npz"
    np.savez(other, positions=np.zeros((3, 3)))
    with pytest.raises(CheckpointError, match="no 'meta'"):
        ws.Simulation.load(other)

    sim = small_dam_break("cpu")
    good = sim.save(tmp_path / "good.npz")
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[:-200])
    with pytest.raises(CheckpointError):
        ws.Simulation.load(truncated)

    def rewrite(name, change):
        with np.load(good, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(str(arrays["meta"]))
        change(meta, arrays)
        arrays["meta"] = np.array(json.dumps(meta))
        out = tmp_path / name
        np.savez(out, **arrays)
        return out

    with pytest.raises(CheckpointError, match="format version 99"):
        ws.Simulation.load(rewrite("v99.npz", lambda m, a: m.update(version=99)))
    # versions 3 and 4 have the same layout and masses rho V0 of the continuum-normalised kernel, read as rho dx^dim;
    # version 3's WCSPH files mean the same, its DFSPH ones predate DFSPH's no-slip walls
    def legacy(meta, arrays, version):
        scale = sim.model.config.kernel_scale  # V0 / dx^dim
        meta.update(version=version)
        meta["model"]["particle_volume"] *= scale
        arrays["masses"] = (arrays["masses"].astype(np.float64) * scale).astype(np.float32)

    loaded = ws.Simulation.load(rewrite("v3.npz", lambda m, a: legacy(m, a, 3)))
    assert loaded.time == sim.time
    np.testing.assert_allclose(loaded.state.masses.numpy(), sim.state.masses.numpy(), rtol=1e-6)
    with pytest.raises(CheckpointError, match="particle volume .* is not this kernel's lattice volume"):
        ws.Simulation.load(rewrite("v4_volume.npz", lambda m, a: m.update(version=4)))  # dx^dim is no version-4 V0
    with pytest.raises(CheckpointError, match="version 4 and emitters"):
        ws.Simulation.load(rewrite("v4_flow.npz", lambda m, a: (legacy(m, a, 4), m.update(flow={}))))
    dfsph = small_dam_break("cpu", solver="dfsph")
    good = dfsph.save(tmp_path / "good_dfsph.npz")
    with pytest.raises(CheckpointError, match="format version 3.*predates DFSPH's mirrored no-slip walls"):
        ws.Simulation.load(rewrite("v3_dfsph.npz", lambda m, a: m.update(version=3)))
    good = sim.save(tmp_path / "good.npz")
    with pytest.raises(CheckpointError, match="cannot be rebuilt"):
        ws.Simulation.load(rewrite("kernel.npz", lambda m, a: m["numerics"].update(kernel="quintic")))
    with pytest.raises(CheckpointError, match="'velocities' has dtype float64"):
        ws.Simulation.load(rewrite("dtype.npz", lambda m, a: a.update(velocities=a["velocities"].astype(np.float64))))
    with pytest.raises(CheckpointError, match="wall particles differ"):
        ws.Simulation.load(rewrite("walls.npz", lambda m, a: a["boundary_positions"].__setitem__((0, 0), 9.0)))
    with pytest.raises(CheckpointError, match="lacks the array 'solver.clamp_count'"):
        ws.Simulation.load(rewrite("noclamp.npz", lambda m, a: a.pop("solver.clamp_count")))
    with pytest.raises(ValueError, match="device must be"):
        ws.Simulation.load(good, device="tpu")
    with pytest.raises(ValueError, match="must end in .npz"):
        sim.save(tmp_path / "x.bin")
    with pytest.raises(ValueError, match="not built from a Scene"):
        ws.Simulation(sim.model, sim.state).save(tmp_path / "noscene.npz")
    assert not list(tmp_path.glob("*.tmp"))  # the temp files of the saves never survive


# ---- halve-the-CFL retry ------------------------------------------------------------------------------------------
UNSTABLE = dict(cfl=2.0, force_factor=10.0, allow_unstable=True)  # force_factor large: the CFL criterion sets dt


def test_too_large_cfl_diverges_without_retry():
    sim = small_dam_break("cpu", **UNSTABLE)
    with pytest.raises(ws.SimulationDiverged):
        run_frames(sim, 1, 10)


def test_retry_restores_the_frame_start_and_halves_the_factors():
    sim = small_dam_break("cpu", **UNSTABLE)
    sim.retry_diverged_frames = 3
    with pytest.warns(RuntimeWarning, match="Retrying from t = 0 s with cfl = 1"):
        run_frames(sim, 1, 10)  # diverges in frame 1 at cfl 2 (see the test above), then completes
    assert sim.time == 10 / FPS
    k = sim.cfl_halvings
    assert 1 <= k <= 3
    n = sim.model.numerics
    assert (n.cfl, n.force_factor, n.viscous_factor) == (2.0 / 2**k, 10.0 / 2**k, 0.125 / 2**k)  # kept, not restored
    # frame 1 was restarted from the initial state, so the run equals one started at the halved factors
    fresh = small_dam_break("cpu", cfl=2.0 / 2**k, force_factor=10.0 / 2**k, viscous_factor=0.125 / 2**k,
                            allow_unstable=True)
    run_frames(fresh, 1, 10)
    assert_same_run(sim, fresh)


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_retried_frame_runs_at_the_halved_factors(solver):
    """One divergence (injected into the guard) in frame 1 of the obstacle scene: the retry restores the frame's
    start and runs it at halved factors, so the run equals a fresh one started at those factors, for both solvers
    (DFSPH's step included: it reads the halved factors, not the original ones), and the discarded attempt leaves
    no obstacle penetration count behind."""
    sim = small_dam_break("cpu", obstacle=True, solver=solver)
    sim.retry_diverged_frames = 1
    guard, fired = sim.check_divergence, []

    def diverge_once():
        guard()
        if not fired and sim.time > 0.01:
            fired.append(sim.time)
            sim.obstacle_penetrations = 5  # as a blown-up attempt would leave it
            raise ws.SimulationDiverged("injected", time=sim.time, frame=1, quantity="speed")

    sim.check_divergence = diverge_once
    with pytest.warns(RuntimeWarning, match="Retrying from t = 0 s"):
        run_frames(sim, 1, 3)
    assert fired and sim.cfl_halvings == 1
    n = sim.model.numerics
    fresh = small_dam_break("cpu", obstacle=True, solver=solver, cfl=n.cfl, force_factor=n.force_factor,
                            viscous_factor=n.viscous_factor)
    original = small_dam_break("cpu", obstacle=True, solver=solver)
    for run in (fresh, original):
        run_frames(run, 1, 3)
    assert sim.substeps > original.substeps  # the halved factors took effect
    assert_same_run(sim, fresh)
    assert sim.obstacle_penetrations == fresh.obstacle_penetrations == 0


def test_retry_gives_up_after_its_limit_and_is_off_by_default():
    assert small_dam_break("cpu").retry_diverged_frames == 0
    sim = small_dam_break("cpu", cfl=64.0, force_factor=100.0, allow_unstable=True)
    sim.retry_diverged_frames = 1  # 64 -> 32: still far beyond the stable factor (about 1 here)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        with pytest.raises(ws.SimulationDiverged):
            run_frames(sim, 1, 10)
    assert sim.cfl_halvings == 1 and sim.model.numerics.cfl == 32.0
    for bad in (-1, 1.5, True, 21):
        with pytest.raises(ValueError, match="retry_diverged_frames"):
            sim.retry_diverged_frames = bad


def test_healthy_run_is_unchanged_by_the_retry_option():
    plain = small_dam_break("cpu")
    guarded = small_dam_break("cpu")
    guarded.retry_diverged_frames = 2
    run_frames(plain, 1, 3)
    run_frames(guarded, 1, 3)
    assert guarded.cfl_halvings == 0
    assert_same_run(plain, guarded)
