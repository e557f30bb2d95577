"""Numerics in groups (warpsph.options): flat keywords routed to their groups, every default resolved in one place,
the keyword set and the checkpoint form unchanged, checkpoints of the flat form still loading."""

import ast
import dataclasses
import pathlib

import numpy as np
import pytest
import warp as wp

import warpsph as ws
from warpsph import options

DATA = pathlib.Path(__file__).parent / "data"

#: the numerics keywords of Scene.build and of saved checkpoints (their names are public API)
KEYWORDS = {"kernel", "density", "support_ratio", "state_equation", "clamp_negative_pressure", "pressure_force", "c0",
            "stiffness", "alpha", "cfl", "force_factor", "viscous_factor", "max_dt", "boundary_density",
            "gradient_correction", "reorder_every", "density_tolerance", "divergence_tolerance", "min_iterations",
            "max_iterations", "divergence_min_iterations", "divergence_max_iterations", "divergence_solve",
            "warm_start", "wall_pressure", "wall_hydrostatic_pressure", "free_surface_pressure", "density_diffusion", "wall_velocity", "neighbour_list", "neighbour_capacity",
            "neighbour_skin", "wall_artificial_viscosity", "wall_impact_pressure", "wall_sums", "gradient_cache",
            "max_particles", "allow_unstable", "clamp_policy", "surface_tension_model", "cpu_threads",
            "chebyshev_spectral_radius", "fast_math", "rest_density_tolerance", "rest_max_iterations"}


def test_the_flat_keywords_are_those_users_and_checkpoints_name():
    assert set(ws.Numerics.keywords()) == KEYWORDS
    assert set(ws.Numerics().as_keywords()) == KEYWORDS | {"solver"}


def test_keywords_go_to_their_groups_and_read_back_flat():
    n = ws.Numerics(solver="dfsph", cfl=0.3, max_iterations=7, neighbour_skin=0.1, alpha=0.05, wall_sums="gather")
    assert n.dfsph.cfl == 0.3 and n.wcsph.cfl == options.WCSPHOptions().cfl  # the chosen solver's
    assert n.dfsph.max_iterations == 7 and n.neighbours.neighbour_skin == 0.1 and n.common.alpha == 0.05
    assert n.walls.wall_sums == "gather"
    assert (n.cfl, n.max_iterations, n.neighbour_skin, n.alpha) == (0.3, 7, 0.1, 0.05)
    assert n.solver_options is n.dfsph and n.density == "summation" and n.boundary_density == "akinci2012"
    w = ws.Numerics(cfl=0.3)
    assert w.wcsph.cfl == 0.3 and w.dfsph.cfl == options.DFSPHOptions().cfl and w.density == "continuity"


def test_the_other_solvers_keywords_are_kept_and_do_not_act():
    """A WCSPH keyword given for DFSPH stays in WCSPH's group (scripts and checkpoints carry one set of keywords for
    both solvers), but DFSPH's fixed choices are checked."""
    n = ws.Numerics(solver="dfsph", state_equation="mueller2003").resolve(2, "cpu")
    assert n.wcsph.state_equation == "mueller2003" and n.solver_options is n.dfsph
    assert ws.Numerics(solver="dfsph", density="summation").resolve(2).density == "summation"
    with pytest.raises(ValueError, match="density must be 'summation' with solver='dfsph'"):
        ws.Numerics(solver="dfsph", density="continuity").resolve(2)
    with pytest.raises(ValueError, match="boundary_density must be 'akinci2012' with solver='dfsph'"):
        ws.Numerics(solver="dfsph", boundary_density="mirrored").resolve(2)


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_resolve_fills_every_default_once(solver):
    n = ws.Numerics(solver=solver)
    assert n.support_ratio is None and n.wall_artificial_viscosity is None and n.neighbour_list is None
    cpu = n.resolve(3, "cpu")
    assert cpu.support_ratio == options.DEFAULT_SUPPORT_RATIO[3]
    assert cpu.wall_artificial_viscosity == options.DEFAULT_WALL_ARTIFICIAL_VISCOSITY[solver]
    assert cpu.neighbour_list is True and cpu.wall_impact_pressure is True and cpu.wall_sums == "scatter"
    assert cpu.gradient_cache is (solver == "dfsph")  # measured to pay on the CPU, DFSPH only
    assert cpu.density_diffusion == (options.DEFAULT_DENSITY_DIFFUSION if solver == "wcsph" else 0.0)
    assert cpu.neighbour_skin == options.DEFAULT_SKIN  # a Verlet list pays on the CPU
    unresolved_device = n.resolve(3)
    assert unresolved_device.wall_sums is None and unresolved_device.gradient_cache is None
    assert unresolved_device.neighbour_skin is None
    assert cpu.resolve(3, "cpu") == cpu  # resolving is idempotent


def test_the_default_skin_follows_the_device_the_list_and_the_solids():
    assert options.default_neighbour_skin(True, True, False) == options.DEFAULT_SKIN
    assert options.default_neighbour_skin(False, True, False) == 0.0  # CUDA: measured not to pay in a flow
    assert options.default_neighbour_skin(True, False, False) == 0.0  # no list, no skin
    assert options.default_neighbour_skin(True, True, True) == 0.0  # moving walls leave the skin list's pairs
    assert ws.Numerics(neighbour_list=False).resolve(2, "cpu").neighbour_skin == 0.0
    assert ws.Numerics().resolve(2, "cpu", moving_solids=True).neighbour_skin == 0.0
    assert ws.Numerics(neighbour_skin=0.0).resolve(2, "cpu").neighbour_skin == 0.0  # a given value stays
    assert ws.Numerics(neighbour_skin=0.3).resolve(2, "cpu", moving_solids=True).neighbour_skin == 0.3


def test_scenes_build_with_the_default_skin_where_it_applies():
    scene = ws.Scene(dim=2, spacing=0.02)
    scene.add_tank((0.0, 0.0), (0.4, 0.3))
    scene.add_fluid_block((0.0, 0.0), (0.1, 0.2))
    listed = scene.build(device="cpu").solver.neighbours
    assert listed.skin == pytest.approx(options.DEFAULT_SKIN * listed.support_radius)
    moving = ws.Scene(dim=2, spacing=0.02)
    moving.add_tank((0.0, 0.0), (0.4, 0.3), motion=ws.motion.Oscillation("x", 0.01, 1.5))
    moving.add_fluid_block((0.0, 0.0), (0.1, 0.2))
    sim = moving.build(device="cpu")  # the default gives way to moving walls instead of refusing them
    assert sim.model.numerics.neighbour_skin == 0.0 and sim.solver.neighbours.skin == 0.0


def test_the_checkpoint_form_rebuilds_the_same_options():
    n = ws.Numerics(solver="dfsph", cfl=0.2, neighbour_skin=0.1).resolve(2, "cpu")
    keywords = n.as_keywords()
    again = ws.Numerics(**keywords).resolve(2, "cpu")
    assert again == n and again.as_keywords() == keywords and hash(again) == hash(n)


def test_numerics_are_immutable_and_replace_returns_a_copy():
    n = ws.Numerics(cfl=0.4)
    with pytest.raises(AttributeError, match="immutable"):
        n.cfl = 0.1
    halved = n.replace(cfl=0.2, max_dt=1e-3)
    assert (n.cfl, halved.cfl, halved.max_dt, halved.solver) == (0.4, 0.2, 1e-3, "wcsph")
    with pytest.raises(ValueError, match="unknown numerics keyword 'cfll'"):
        n.replace(cfll=0.1)


def test_an_unknown_keyword_is_named():
    with pytest.raises(ValueError, match=r"unknown numerics keyword\(s\) \['cfll'\]"):
        ws.Numerics(cfll=0.1)


def test_every_option_is_documented_where_it_is_declared():
    """Each field of each group has a ``#:`` comment just above it (its meaning, unit and where its default is
    justified), so the one place that declares an option also explains it."""
    source = pathlib.Path(options.__file__).read_text()
    lines = source.splitlines()
    tree = ast.parse(source)
    groups = {cls.__name__ for cls in options.GROUPS.values()}
    for node in tree.body:
        if isinstance(node, ast.ClassDef) and node.name in groups:
            for stmt in node.body:
                if isinstance(stmt, ast.AnnAssign):
                    k = stmt.lineno - 2  # the comment block directly above the field
                    block = []
                    while k >= 0 and lines[k].strip().startswith("#"):
                        block.insert(0, lines[k].strip())
                        k -= 1
                    assert block and block[0].startswith("#:"), f"{node.name}.{stmt.target.id} has no #: comment"


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_a_checkpoint_of_the_flat_numerics_loads_and_continues_as_it_did(solver):
    """A version-4 checkpoint written by warpsph 0.1.0 with the flat Numerics (an obstacle; DFSPH with a Verlet
    skin) loads with the grouped options and continues as the code that wrote it did (its continuation by 0.02 s is
    stored beside it), within float32 rounding: its masses rho V0 are read as rho dx^dim for the lattice-normalised
    kernel (the same dynamics, other roundings), and WCSPH's continuity density is summed with a carry
    (``State.density_carry``); each moves results by a few ulps. Bounds: WCSPH 1e-5 dx and 1e-5 sqrt(2 g H); DFSPH,
    whose iterative solves amplify rounding (the stored file with its positions moved by one part in 1e7 continues
    1.4-2.2e-5 dx and 0.7-1.2e-4 m/s away from its stored continuation after these 23 substeps), 1e-4 dx and
    5e-4 sqrt(2 g H)."""
    sim = ws.Simulation.load(DATA / f"checkpoint_v4_{solver}.npz", device="cpu")
    assert sim.model.config.solver == solver and sim.scene.obstacles
    sim.advance(0.02)
    with np.load(DATA / "checkpoint_v4_continuations.npz") as stored:
        assert sim.substeps == int(stored[f"{solver}/substeps"])
        positions, velocities = stored[f"{solver}/positions"], stored[f"{solver}/velocities"]
    bound = 1e-5 if solver == "wcsph" else 1e-4
    np.testing.assert_allclose(sim.positions(), positions, rtol=0.0, atol=bound * sim.model.spacing)
    bound = 1e-5 if solver == "wcsph" else 5e-4
    np.testing.assert_allclose(sim.velocities(), velocities, rtol=0.0, atol=bound * 2.0)  # sqrt(2 g 0.2 m) ~ 2


def test_device_none_follows_warps_current_device():
    """``device=None`` builds on the device of the innermost ``wp.ScopedDevice`` (before picking CUDA)."""
    scene = ws.Scene(dim=2, spacing=0.02)
    scene.add_tank((0.0, 0.0), (0.2, 0.2))
    scene.add_fluid_block((0.0, 0.0), (0.1, 0.1))
    with wp.ScopedDevice("cpu"):
        assert scene.build().model.device.is_cpu
    assert scene.build().model.device == wp.get_device()
    assert ws.devices.resolve_device(None) == wp.get_device()
    with pytest.raises(ValueError, match="device must be None or one of"):
        scene.build(device="tpu")


def test_groups_are_frozen_dataclasses():
    for cls in options.GROUPS.values():
        assert dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen
