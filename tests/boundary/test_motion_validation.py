"""The moving-boundary validation cases (warpsph.validation.wavemaker, sloshing, buoyancy): their stated targets,
the theory and measurement helpers they rely on, and the buoyancy case at level 0 (the wave cases need minutes on
a CPU even at level 0: `warpsph validate wavemaker sloshing`)."""

import math

import numpy as np
import pytest

from warpsph.validation import CASES, buoyancy, load_case, sloshing, wavemaker


def test_cases_are_registered_with_the_stated_targets():
    for name in ("wavemaker", "sloshing", "buoyancy"):
        assert name in CASES and load_case(name).__name__ == CASES[name][0]
    assert wavemaker.HEIGHT_TOLERANCE == 0.10 and wavemaker.PERIOD_TOLERANCE == 0.02
    assert sloshing.TOLERANCE == 0.05
    assert buoyancy.TOLERANCE == 0.02


def test_dispersion_relation_and_biesel_transfer():
    """k solves omega^2 = g k tanh(k d); H/S tends to k d in shallow water and to 2 in deep water."""
    for kd in (0.1, 1.0, 3.0):
        k = kd / 0.1
        omega = math.sqrt(9.81 * k * math.tanh(kd))
        assert wavemaker.wavenumber(omega, 0.1) == pytest.approx(k, rel=1e-10)
    assert wavemaker.biesel_height_over_stroke(1e-3) == pytest.approx(1e-3, rel=1e-3)
    assert wavemaker.biesel_height_over_stroke(20.0) == pytest.approx(2.0, rel=1e-6)
    assert sloshing.first_mode(0.4, 0.1) == pytest.approx(math.sqrt(9.81 * math.pi / 0.4 * math.tanh(math.pi / 4)))


def test_fits_recover_a_known_signal():
    t = np.linspace(0.0, 6.0, 241)
    omega = 7.1
    signal = 0.004 * np.exp(-0.3 * t) * np.cos(1.04 * omega * t + 0.4) + 0.0006 * np.cos(2.13 * omega * t) + 0.1
    fitted, damping = sloshing.damped_sinusoid(t, signal, omega)
    assert fitted == pytest.approx(1.04 * omega, rel=2e-3) and damping == pytest.approx(0.3, abs=0.05)
    a = wavemaker.harmonics(t, 0.1 + 0.005 * np.cos(omega * t - 1.0) + 0.001 * np.sin(2 * omega * t), omega)
    assert a[0].real == pytest.approx(0.1) and abs(a[1]) == pytest.approx(0.005)
    assert -np.angle(a[1]) == pytest.approx(1.0) and abs(a[2]) == pytest.approx(0.001)
    crossings = sloshing.upward_crossings(t, np.sin(omega * t))
    np.testing.assert_allclose(np.diff(crossings), 2 * math.pi / omega, rtol=1e-3)


def test_column_heights_of_a_resting_lattice_are_its_depth():
    dx, depth = 0.01, 0.1
    x, y = np.meshgrid((np.arange(100) + 0.5) * dx, (np.arange(10) + 0.5) * dx, indexing="ij")
    pts = np.stack([x.ravel(), y.ravel()], 1)
    heights = wavemaker.column_heights(pts, np.full(len(pts), dx * dx), np.array([0.3, 0.5]), 1.5 * dx)
    np.testing.assert_allclose(heights, depth, rtol=1e-6)
    assert sloshing.surface_height(pts, 0.0, 1.5 * dx, dx) == pytest.approx(depth)


def test_elevations_take_the_lattice_volume_out_of_the_column_sums():
    """Particles of volume V0 = 0.964 dx^2 (h = 2 dx) on a lattice of dx: the column sums are 0.964 of the columns'
    heights, and the elevation calibrated on the resting column is the extra row's dx, not 0.964 dx."""
    dx, depth, fraction = 0.01, 0.1, 0.964
    probes = np.array([0.3, 0.5])

    def column(rows):
        x, y = np.meshgrid((np.arange(100) + 0.5) * dx, (np.arange(rows) + 0.5) * dx, indexing="ij")
        pts = np.stack([x.ravel(), y.ravel()], 1)
        return wavemaker.column_heights(pts, np.full(len(pts), fraction * dx * dx), probes, 1.5 * dx)

    heights = np.array([column(10), column(11)])
    np.testing.assert_allclose(heights[0], fraction * depth, rtol=1e-6)
    np.testing.assert_allclose(wavemaker.elevations(heights, 1.0, depth)[1], dx, rtol=1e-6)


def test_first_mode_elevation_of_a_cosine_surface():
    """Columns of depth d + a cos(pi x / L) filled at uniform density: the mass moment gives a; a resting lattice
    gives 0."""
    length, depth, n = 0.4, 0.1, 40
    xs = (np.arange(n) + 0.5) * length / n
    for a in (0.0, 0.002, 0.01):
        pts, masses = [], []
        for x in xs:
            top = depth + a * math.cos(math.pi * x / length)
            rows = 10
            pts += [(x, (j + 0.5) * top / rows) for j in range(rows)]
            masses += [top / rows] * rows
        value = sloshing.first_mode_elevation(np.array(pts), np.array(masses), length)
        assert value == pytest.approx(a, abs=1e-12)


def test_blocks_around_tile_the_region_without_overlap():
    rng = np.random.default_rng(0)
    blocks = buoyancy.blocks_around((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (0.2, 0.3, 0.4), (0.5, 0.6, 0.9))
    assert len(blocks) == 6
    points = rng.uniform(0.0, 1.0, size=(4000, 3))
    inside = [np.all((points > lo) & (points < hi), axis=1) for lo, hi in blocks]
    hole = np.all((points > (0.2, 0.3, 0.4)) & (points < (0.5, 0.6, 0.9)), axis=1)
    covered = np.sum(inside, axis=0)
    assert np.all(covered[~hole] == 1) and np.all(covered[hole] == 0)


def test_buoyancy_level0_2d():
    """The box feels rho0 g V (target 2 %): the weight of the fluid it displaces at the fluid's mass per lattice
    cell, rho_f = m / dx^2, which the lattice-normalised kernel makes rho0 (up to WCSPH's hydrostatic compression,
    under 1 %) (docs/moving_boundaries.md#validation)."""
    (result,) = buoyancy.run(level=0, device="cpu", dims=(2,))
    assert result.case == "buoyancy_2d" and result.tolerance == 0.02
    assert result.passed, (result.value, result.details)
    d = result.details
    assert d["rho_f_kg_m3"] == pytest.approx(buoyancy.RHO0, rel=0.01)
    assert d["force_over_rho_f_g_V"] == pytest.approx(1.0, abs=0.005)  # the displaced fluid's weight
    assert abs(d["walls_minus_weight_over_weight"]) < 1e-3  # the walls carry the fluid's weight
    assert abs(d["force_x_over_rho0_g_V"]) < 1e-3 and d["force_y_spread"] < 0.01


def test_batch_standard_error_of_the_time_average():
    """Batch means: independent noise of spread s over n substeps gives about s / sqrt(n); a constant gives 0; a
    window with fewer substeps than batches gives NaN."""
    rng = np.random.default_rng(3)
    steps = rng.uniform(0.5e-3, 1.5e-3, 4000)
    noise = rng.normal(1.0, 0.2, 4000)
    assert buoyancy.batch_standard_error(noise, steps) == pytest.approx(0.2 / np.sqrt(4000), rel=0.5)
    assert buoyancy.batch_standard_error(np.full(100, 3.0), np.full(100, 1e-3)) == pytest.approx(0.0, abs=1e-12)
    assert np.isnan(buoyancy.batch_standard_error(np.ones(5), np.ones(5)))
