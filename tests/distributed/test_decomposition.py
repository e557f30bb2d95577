"""The distributed pieces that need no MPI: slab bounds, owners, ghost lists, record packing, the lazy import."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from warpsph.distributed import decomposition as dec
from warpsph.distributed.exchange import MIGRATION_FIELDS, pack, unpack


def test_quantile_bounds_split_counts_evenly():
    rng = np.random.default_rng(3)
    c = rng.exponential(0.1, 1001)  # a skewed distribution: equal counts, unequal widths
    for ranks in (1, 2, 3, 4, 7):
        bounds = dec.quantile_bounds(c, ranks)
        counts = np.bincount(dec.owners(c, bounds), minlength=ranks)
        assert counts.sum() == len(c) and counts.max() - counts.min() <= 1, (ranks, counts)
        assert bounds[0] == -np.inf and bounds[-1] == np.inf and np.all(np.diff(bounds) > 0)


def test_histogram_bounds_match_the_quantiles_within_a_bin():
    rng = np.random.default_rng(4)
    parts = [rng.normal(0.3, 0.05, 500), rng.uniform(0.0, 1.0, 700)]  # two "ranks'" particles
    lo, hi = 0.0, 1.0
    counts = sum(dec.histogram(p, lo, hi) for p in parts)
    bounds = dec.histogram_bounds(counts, lo, hi, 4)
    exact = dec.quantile_bounds(np.concatenate(parts), 4)
    assert np.all(np.abs(bounds[1:-1] - exact[1:-1]) <= 2.0 * (hi - lo) / dec.HISTOGRAM_BINS)
    owned = np.bincount(dec.owners(np.concatenate(parts), bounds), minlength=4)
    assert owned.min() > 0.2 * 1200


def test_ghost_lists_hold_exactly_the_particles_within_the_halo():
    c = np.linspace(0.0, 1.0, 101)
    bounds = np.array([-np.inf, 0.25, 0.5, np.inf])
    mine = c[dec.owners(c, bounds) == 1]
    lists = dec.ghost_destinations(mine, bounds, 0.1, rank=1)
    assert len(lists[1]) == 0
    np.testing.assert_array_equal(mine[lists[0]], mine[mine < 0.35])
    np.testing.assert_array_equal(mine[lists[2]], mine[mine >= 0.4])


def test_slab_axis_is_the_longest_non_periodic_one():
    assert dec.slab_axis((0, 0, 0), (0.4, 0.3, 0.06), (), 3) == 0
    assert dec.slab_axis((0, 0, 0), (0.4, 0.3, 0.06), (0,), 3) == 1
    with pytest.raises(ValueError, match="periodic"):
        dec.slab_axis((0, 0), (1, 1), (0, 1), 2)


def test_records_carry_every_field_exactly():
    rng = np.random.default_rng(5)
    n = 17
    arrays = {name: rng.normal(size=(n, width) if width > 1 else n).astype(np.float32)
              for name, width in MIGRATION_FIELDS}
    arrays["ids"] = rng.integers(0, 2**31 - 1, n).astype(np.int32)  # large ids survive the float32 bit-cast
    back = unpack(pack(arrays, MIGRATION_FIELDS), MIGRATION_FIELDS)
    for name, values in arrays.items():
        np.testing.assert_array_equal(back[name], values)
        assert back[name].dtype == values.dtype


def test_import_warpsph_does_not_import_mpi4py():
    code = "import sys, warpsph, warpsph.distributed; print('mpi4py' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().endswith("False")


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_a_slab_without_wall_particles_steps(device, solver):
    """A rank's local Model keeps the scene's wall kernels; where its slab holds no wall particle (the middle of a
    tall channel) it gets an empty wall grid, and its solver builds and steps the fluid as without walls nearby."""
    import warp as wp

    import warpsph as ws
    from warpsph.model import Model
    from warpsph.solvers import solver_class

    scene = ws.Scene(dim=2, spacing=0.01, periodic=("x",))
    scene.add_tank((0.0, 0.0), (0.1, 0.4))
    scene.add_fluid_block((0.0, 0.1), (0.1, 0.2))  # floating: its own accelerations, no walls near
    sim = scene.build(device=device, solver=solver)
    full = sim.model
    assert full.config.has_boundary and full.boundary_count > 0
    none = np.zeros(full.boundary_count, bool)  # the slab keeps none of the walls
    walls = full.boundary_positions.numpy()[none]
    domain = (tuple(full.domain_lower), tuple(full.domain_upper))
    local = Model(dim=full.dim, spacing=full.spacing, support_radius=full.support_radius,
                  rest_density=full.rest_density, speed_of_sound=full.speed_of_sound,
                  particle_volume=full.particle_volume, gradient_scale=full.gradient_scale, numerics=full.numerics,
                  config=full.config, coefficients=full.coefficients, boundary_positions=walls,
                  boundary_volumes=full.boundary_volumes.numpy()[none],
                  boundary_normals=full.boundary_normals.numpy()[none], domain=domain, grid_dims=full.grid_dims,
                  device=full.device, solids=full.solids, boundary_solids=full.boundary_solids.numpy()[none])
    assert local.boundary_count == 0 and local.boundary_grid is not None
    a = sim.state  # the fluid lies 0.1 m from the floor and 0.2 m from the lid: no wall within reach
    b = a.clone()
    solver_class(solver)(local, a.particle_count).step(a, b, wp.array([1e-4], dtype=wp.float32, device=full.device))
    moved = b.positions.numpy() - a.positions.numpy()
    assert np.all(np.isfinite(moved)) and np.abs(moved).max() < full.spacing
