"""A scene's own numerics (``Scene.set_numerics``): build uses them, build's keywords override them, bad ones are
refused at once, and they travel with the scene's dict and through a checkpoint."""

import pytest

import warpsph as ws


def _scene():
    scene = ws.Scene(dim=2, spacing=0.02)
    scene.add_tank((0.0, 0.0), (0.4, 0.3))
    scene.add_fluid_block((0.0, 0.0), (0.1, 0.2))
    return scene


def test_build_takes_the_scenes_numerics_and_its_own_keywords_win():
    scene = _scene().set_numerics(support_ratio=3.0, alpha=0.02)
    numerics = scene.build(device="cpu").model.numerics
    assert (numerics.support_ratio, numerics.alpha) == (3.0, 0.02)
    overridden = scene.build(device="cpu", support_ratio=2.5).model.numerics
    assert (overridden.support_ratio, overridden.alpha) == (2.5, 0.02)
    assert _scene().build(device="cpu").model.numerics.support_ratio == 2.0  # none set: the defaults


def test_set_numerics_replaces_the_set_and_refuses_bad_keywords_and_values():
    scene = _scene().set_numerics(alpha=0.02)
    scene.set_numerics(support_ratio=3.0)
    assert scene.numerics == {"support_ratio": 3.0}
    with pytest.raises(ValueError, match="unknown keyword.*suport_ratio"):
        scene.set_numerics(suport_ratio=3.0)
    with pytest.raises(ValueError, match="alpha"):
        scene.set_numerics(alpha=-1.0)
    assert scene.numerics == {"support_ratio": 3.0}  # a refused call leaves the set as it was


def test_the_scenes_numerics_travel_with_its_dict_and_checkpoint(tmp_path):
    scene = _scene().set_numerics(support_ratio=3.0)
    assert ws.Scene.from_dict(scene.to_dict()).numerics == {"support_ratio": 3.0}
    assert "numerics" not in _scene().to_dict()  # a scene without its own numerics writes the dict it always did
    sim = scene.build(device="cpu")
    sim.advance(0.005)
    loaded = ws.Simulation.load(sim.save(tmp_path / "c.npz"), device="cpu")
    assert loaded.model.numerics.support_ratio == 3.0 and loaded.scene.numerics == {"support_ratio": 3.0}
