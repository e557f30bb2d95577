"""The wall-pressure pass (Adami, Hu & Adams 2012, Eq. 27, walls at rest), launched over the fluid and scattered to
the wall particles, equals a float64 brute-force evaluation of
    p_k = max((sum_f p_f W_kf + g . sum_f rho_f (x_k - x_f) W_kf) / sum_f W_kf, 0)   (0 with no fluid within h)
for every wall particle, on a dam break a few substeps after release (Wendland C2 kernel)."""

import math
import pathlib

import numpy as np
import pytest

import warpsph as ws
from warpsph.boundary.extrapolation import fixed_point_scales
from warpsph.cli.arguments import load_scene_module

REPO = pathlib.Path(__file__).resolve().parents[2]


def dam_break_scene(**kw):
    return load_scene_module(REPO / "scenes" / "dam_break.py").make_scene(**kw)


def wendland_c2(r, h, dim):
    q = np.minimum(r / h, 1.0)
    norm = 7.0 / (math.pi * h * h) if dim == 2 else 21.0 / (2.0 * math.pi * h ** 3)
    return np.where(r < h, norm * (1.0 - q) ** 4 * (1.0 + 4.0 * q), 0.0)


def reference_wall_pressures(x_wall, x_fluid, rho, p, g, h, dim):
    d = x_wall[:, None, :] - x_fluid[None, :, :]  # (Nb, N, 3), m
    w = wendland_c2(np.linalg.norm(d, axis=2), h, dim)  # (Nb, N)
    weight = w.sum(1)
    num = w @ p + ((d @ g) * rho[None, :] * w).sum(1)
    out = np.zeros(len(x_wall))
    near = weight > 0.0
    out[near] = np.maximum(num[near] / weight[near], 0.0)
    return out, near, weight


#: fluid particles a wall particle's sums take shares from, at most (h = 2 dx: about 33 lattice sites in 3D)
PAIRS = 64


@pytest.mark.parametrize("wall_sums", [None, "fixed_point"])
@pytest.mark.parametrize("dim,spacing", [(2, 0.1 / 12), (3, 0.1 / 6)])
def test_wall_pressures_equal_brute_force(device, dim, spacing, wall_sums):
    """The wall pressures of the device's default wall sums and of the fixed-point scatter against a float64 brute
    force: to float32 rounding, and for the fixed point within its own resolution besides (half a step of each
    share, divided by the wall particle's weight: only wall particles whose fluid all lies at the support's edge,
    where their pair forces vanish, read far off)."""
    sim = dam_break_scene(dim=dim, spacing=spacing).build(device=device, wall_sums=wall_sums)
    for _ in range(5):
        sim.substep()
    solver, model, state = sim.solver, sim.model, sim.state
    solver.boundary_pressures.fill_(-1.0)  # poison: every wall entry must be written
    solver.compute_density(state)
    solver.compute_accelerations(state)
    got = solver.boundary_pressures.numpy().astype(np.float64)
    ref, near, weight = reference_wall_pressures(
        model.boundary_positions.numpy().astype(np.float64), state.positions.numpy().astype(np.float64),
        state.densities.numpy().astype(np.float64), state.pressures.numpy().astype(np.float64),
        model.coefficients.gravity.numpy()[0].astype(np.float64), model.support_radius, dim)
    assert near.sum() > 0.05 * len(near)  # the tank's floor and back wall see the fluid
    assert not near.all()  # and most of the tank does not
    scale = ref.max()
    assert scale > 0.5 * 1000.0 * 9.81 * 0.2  # a fraction of the hydrostatic bottom pressure rho0 g H, Pa
    bound = 0.0
    if model.config.wall_fixed_point:
        scales = fixed_point_scales(*model.wall_sum_reference)
        with np.errstate(divide="ignore"):
            bound = 0.5 * PAIRS * (1.0 / scales.pressure + ref / scales.weight) / weight
        # no wider than float32's tolerance for most wall particles next to the fluid (the others: lattice pairs
        # at h less a rounding)
        assert (bound <= 1e-5 * scale).sum() > 0.5 * near.sum()
    assert np.all(np.abs(got - ref) <= 1e-5 * scale + bound)  # float32 sums against float64
    assert np.all(got[~near] == 0.0)
    # a second pass gives the same pressures: the scatter's sums were cleared by the finishing pass
    solver.compute_accelerations(state)
    np.testing.assert_allclose(solver.boundary_pressures.numpy(), got, rtol=0.0, atol=1e-6 * scale)


@pytest.mark.parametrize("length", [0.305, 0.295])
def test_wall_volumes_follow_a_resampled_wall(length):
    """A tank length that is not a multiple of dx is sampled with the nearest whole number of wall particles along
    it, a little closer or wider than dx; their volumes scale with that spacing, so the resting fluid on the floor
    still sums to rho0 (with every wall particle at V0 it would be 0.2 % off)."""
    dx = 0.01
    scene = ws.Scene(dim=2, spacing=dx, gravity=(0.0, 0.0))
    scene.add_tank((0.0, 0.0), (length, 0.2))
    scene.add_fluid_block((0.0, 0.0), (0.1, 0.2))
    sim = scene.build(device="cpu", c0=10.0, density="summation", boundary_density="akinci2012")
    p, rho = sim.positions(), sim.densities()
    bottom = (p[:, 1] < dx) & (p[:, 0] > 2 * dx) & (p[:, 0] < 0.08)
    np.testing.assert_allclose(rho[bottom], 1000.0, rtol=2e-4)


def test_a_wall_of_n_and_a_half_spacings_is_sampled_finer_not_coarser():
    """Ties go up, not to even as Python's round sends them: a 0.025 m face at dx = 0.01 m gets 3 particles 0.83 dx
    apart, not 2 at 1.25 dx (a gap wider than the lattice); other lengths keep the nearest count."""
    from warpsph.boundary.sampling import lattice_step

    assert lattice_step(0.0, 0.025, 0.01) == pytest.approx(0.025 / 3)
    assert lattice_step(0.0, 0.045, 0.01) == pytest.approx(0.045 / 5)  # round(4.5) was 4: 1.125 dx
    assert lattice_step(0.0, 0.034, 0.01) == pytest.approx(0.034 / 3)
    assert lattice_step(0.0, 0.036, 0.01) == pytest.approx(0.036 / 4)
    assert lattice_step(0.0, 0.004, 0.01) == pytest.approx(0.004)  # at least one particle
