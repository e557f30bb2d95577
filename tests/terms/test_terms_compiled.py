"""Pay only for what the scene uses: the C++ that Warp generates for the CPU (read from the kernel cache after the
module is loaded, comments stripped) holds a term's code only when the scene switches the term on.

Viscosity off (nu = 0, alpha = 0) and no walls (no tank, no obstacles): the acceleration kernel calls no term's
function and holds no loop over wall particles, the continuity kernel holds none either, and no wall-pressure kernel
is built. The default dam break (water viscosity, alpha 0.1, a tank) has all of them."""

import pathlib
import re

import pytest
import warp as wp

import warpsph as ws
from warpsph.cli.arguments import load_scene_module

REPO = pathlib.Path(__file__).resolve().parents[2]
VISCOSITY_FUNCTIONS = ("artificial_viscosity_monaghan1992", "viscosity_morris1997", "viscosity_mueller2003")
#: the terms' hooks (warpsph.terms)
TERM_HOOKS = ("artificial_viscosity_fluid_pair", "artificial_viscosity_wall_pair", "viscosity_fluid_pair",
              "viscosity_wall_pair", "density_diffusion_fluid_pair", "wall_impact_pressure")


def generated_cpu_source(kernel) -> str:
    """The generated C++ of ``kernel``'s module, without comments (which repeat the Python source)."""
    module = kernel.module
    module.load(wp.get_device("cpu"))
    name = module.get_module_identifier()
    path = pathlib.Path(wp.config.kernel_cache_dir) / name / f"{name}.cpp"
    assert path.is_file(), f"generated source not found at {path} (Warp's kernel cache layout changed?)"
    return re.sub(r"//[^\n]*", "", path.read_text())


def calls(source: str, function: str) -> bool:
    """Whether the generated code defines or calls the wp.func ``function`` (emitted as ``function_<n>(``, a closure's
    name prefixed by its factory's: ``factory__locals__function_<n>(``)."""
    return re.search(rf"(?<![A-Za-z0-9]){function}_\d+\(", source) is not None


def loops_over_walls(source: str) -> bool:
    """Whether the code holds the loop engine's wall loop (``warpsph.neighbours.engine.wall_neighbours``)."""
    return calls(source, "for_each_wall_neighbour")


def dam_break(**kw):
    return load_scene_module(REPO / "scenes" / "dam_break.py").make_scene(**kw)


def bare_column(dim):
    """A dam-break column with no viscosity and no walls: the fluid falls freely."""
    scene = ws.Scene(dim=dim, spacing=0.02, kinematic_viscosity=0.0)
    scene.add_fluid_block((0.0,) * dim, (0.1, 0.2) + ((0.05,) if dim == 3 else ()))
    return scene


@pytest.mark.parametrize("listed", [False, True], ids=["grid-queries", "neighbour-list"])
@pytest.mark.parametrize("dim", [2, 3])
def test_terms_that_are_off_are_not_compiled(dim, listed):
    sim = bare_column(dim).build(device="cpu", alpha=0.0, neighbour_list=listed)
    cfg = sim.model.config
    assert not (cfg.physical_viscosity or cfg.artificial_viscosity or cfg.has_boundary)
    assert [t.name for t in cfg.terms] == ["density_diffusion"]  # continuity density's, in the continuity pass
    acc = generated_cpu_source(sim.solver._acceleration_kernel)
    for f in VISCOSITY_FUNCTIONS + TERM_HOOKS:
        assert not calls(acc, f), f
    assert not loops_over_walls(acc)
    assert calls(acc, "for_each_fluid_neighbour")  # the check itself finds what is there
    assert not loops_over_walls(generated_cpu_source(sim.solver._continuity_kernel))
    assert sim.solver._walls is None  # no wall extrapolation pass
    sim.substep()  # and the bare kernels run


@pytest.mark.parametrize("listed", [False, True], ids=["grid-queries", "neighbour-list"])
@pytest.mark.parametrize("dim", [2, 3])
def test_terms_that_are_on_are_compiled(dim, listed):
    sim = dam_break(dim=dim).build(device="cpu", neighbour_list=listed)
    cfg = sim.model.config
    assert cfg.physical_viscosity and cfg.artificial_viscosity and cfg.has_boundary
    acc = generated_cpu_source(sim.solver._acceleration_kernel)
    assert calls(acc, "artificial_viscosity_monaghan1992")
    assert calls(acc, "viscosity_morris1997")  # Wendland C2 has no Laplacian: Morris et al. 1997 form
    assert loops_over_walls(acc) and loops_over_walls(generated_cpu_source(sim.solver._continuity_kernel))
    assert ("wp::hash_grid_query(" in acc) != listed  # with the list, the pairs come from its entries
    assert sim.solver._walls is not None


def test_wall_impact_pressure_compiled_only_when_on():
    """The Riemann impact term of the wall pairs (Numerics.wall_impact_pressure, on by default) is compiled into the
    acceleration kernel only when it is on."""
    def compiles_impact(**numerics) -> bool:
        sim = dam_break(dim=2, spacing=0.02).build(device="cpu", **numerics)
        return calls(generated_cpu_source(sim.solver._acceleration_kernel), "wall_impact_pressure")

    assert compiles_impact()
    assert compiles_impact(wall_impact_pressure=True, wall_artificial_viscosity=True)
    assert not compiles_impact(wall_impact_pressure=False, wall_artificial_viscosity=True)


def test_dfsph_wall_impact_pressure_compiled_only_when_on():
    """DFSPH's counterpart (the density prediction of particles approaching a wall starts from max(rho_i, rho0)) is
    compiled into the constant-density residual pass only when it is on (the default), and never into the
    divergence solve's."""
    def compiled(**numerics):
        sim = dam_break(dim=2, spacing=0.02).build(device="cpu", solver="dfsph", **numerics)
        return [calls(generated_cpu_source(k), "wall_impact_predicted_density")
                for k in (sim.solver._density_source_kernel, sim.solver._divergence_source_kernel)]

    assert compiled() == compiled(wall_impact_pressure=True) == [True, False]
    assert compiled(wall_impact_pressure=False) == [False, False]


def test_dfsph_free_surface_pressure_compiled_only_when_on():
    """DFSPH's free-surface pressure (particles below rest density held at their density, on by default) is compiled
    into the constant-density residual pass only when it is on, and never into the divergence solve's."""
    def compiled(**numerics):
        sim = dam_break(dim=2, spacing=0.02).build(device="cpu", solver="dfsph", **numerics)
        return [calls(generated_cpu_source(k), "free_surface_predicted_density")
                for k in (sim.solver._density_source_kernel, sim.solver._divergence_source_kernel)]

    assert compiled() == compiled(free_surface_pressure=True) == [True, False]
    assert compiled(free_surface_pressure=False) == [False, False]
