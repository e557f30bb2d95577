"""``Simulation.run(surface=True)`` and ``warpsph run --surface``: the surface of every frame in the cache or in a
separate file, as closed meshes around the fluid; the arguments checked before any file is written."""

import numpy as np
import pytest

import warpsph as ws
from warpsph.cli import main
from warpsph.io.usd import read_frames, read_surface

SCENE = '''
import warpsph as ws


def make_scene(dim=3):
    s = 0.02
    scene = ws.Scene(dim=dim, spacing=s, gravity=(0.0, -9.81, 0.0)[:dim])
    scene.add_tank(lower=(0.0,) * dim, upper=(0.2, 0.2, 0.1)[:dim])
    scene.add_fluid_block(lower=(0.0,) * dim, upper=(0.1, 0.12, 0.1)[:dim])
    return scene
'''


def small_scene(dim: int = 3) -> ws.Scene:
    namespace = {}
    exec(SCENE, namespace)
    return namespace["make_scene"](dim)


def closed(mesh) -> bool:
    f = mesh.faces
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    return len(f) > 0 and set(np.unique(edges, axis=0, return_counts=True)[1]) == {2}


def test_run_writes_the_surface_of_every_frame_into_the_cache(tmp_path):
    sim = small_scene().build(device="cpu")
    out = tmp_path / "run.usda"
    summary = sim.run(duration=2 / 30, fps=30, out=out, progress=False, surface=True,
                      surface_options={"smoothing": "none"})
    assert summary["surface_output"] == str(out)
    frames, surfaces = read_frames(out), read_surface(out)
    assert [t for t, _ in surfaces] == [f["time_code"] for f in frames] == [0.0, 1.0, 2.0]
    for (_, mesh), frame in zip(surfaces, frames):
        assert closed(mesh)
        # the mesh wraps the particles: within a particle spacing of their bounding box, around all of them
        lo, hi = frame["positions"].min(axis=0), frame["positions"].max(axis=0)
        assert np.all(mesh.vertices.min(axis=0) > lo - 0.02) and np.all(mesh.vertices.max(axis=0) < hi + 0.02)
        assert np.all(mesh.vertices.min(axis=0) < lo) and np.all(mesh.vertices.max(axis=0) > hi)


def test_run_writes_the_surface_into_a_separate_file(tmp_path):
    sim = small_scene().build(device="cpu")
    out, surface_out = tmp_path / "particles.usdc", tmp_path / "surface.usdc"
    summary = sim.run(duration=1 / 30, fps=30, out=out, progress=False, surface=True, surface_out=surface_out)
    assert summary["surface_output"] == str(surface_out)
    assert len(read_surface(surface_out)) == 2 and all(closed(m) for _, m in read_surface(surface_out))
    with pytest.raises(ValueError, match="no surface"):
        read_surface(out)
    assert len(read_frames(out)) == 2


def test_surface_arguments_are_checked_before_any_file_is_written(tmp_path):
    out = tmp_path / "x.usdc"
    sim2d = small_scene(dim=2).build(device="cpu")
    with pytest.raises(ValueError, match="dim = 3"):
        sim2d.run(duration=1 / 30, out=out, progress=False, surface=True)
    sim = small_scene().build(device="cpu")
    with pytest.raises(ValueError, match="surface_out, surface_options: they need surface=True"):
        sim.run(duration=1 / 30, out=out, progress=False, surface_out=tmp_path / "s.usdc")
    with pytest.raises(ValueError, match="surface: the surface is written into"):
        sim.run(duration=1 / 30, progress=False, surface=True)
    with pytest.raises(ValueError, match="surface_out: name a file other than out"):
        sim.run(duration=1 / 30, out=out, progress=False, surface=True, surface_out=out)
    with pytest.raises(ValueError, match="surface_out.*extension"):
        sim.run(duration=1 / 30, out=out, progress=False, surface=True, surface_out=tmp_path / "s.obj")
    with pytest.raises(ValueError, match="cell_size"):
        sim.run(duration=1 / 30, out=out, progress=False, surface=True, surface_options={"cell_size": -1.0})
    assert not out.exists() and sim.time == 0.0


def test_cli_run_surface(tmp_path, capsys):
    scene = tmp_path / "scene.py"
    scene.write_text(SCENE)
    out = tmp_path / "cli.usdc"
    assert main(["run", str(scene), "--duration", str(1 / 30), "--out", str(out), "--surface", "--quiet",
                 "--device", "cpu"]) == 0
    assert "surface:" in capsys.readouterr().out
    assert len(read_surface(out)) == 2
    assert main(["run", str(scene), "--out", "none", "--surface", "--device", "cpu"]) == 2
    assert "--surface: needs an output file" in capsys.readouterr().err
    assert main(["run", str(scene), "--surface-out", str(tmp_path / "s.usdc"), "--device", "cpu"]) == 2
    assert "--surface-out: needs --surface" in capsys.readouterr().err


def test_a_run_with_its_surface_ends_where_one_without_does(device, tmp_path):
    """The surface of each frame is built between the frames' substeps (on CUDA replayed from captured graphs) on a
    hash grid of its own; the run's particles end where a run without the surface leaves them (Warp replays each
    captured grid build with the descriptor the host built last, which the solver's grids restore:
    warpsph.neighbours.grid)."""
    ends = []
    for surface in (False, True):
        sim = small_scene().build(device=device)
        sim.run(duration=3 / 30, fps=30, out=tmp_path / f"run_{surface}.usdc", progress=False, surface=surface,
                **({"surface_options": {"smoothing": "none"}} if surface else {}))
        ends.append(sim.positions())
    np.testing.assert_array_equal(ends[0], ends[1])
