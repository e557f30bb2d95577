"""The Chebyshev acceleration of DFSPH's constant-density solve (``chebyshev_spectral_radius``,
docs/physics.md#chebyshev-acceleration), on every device of the ``device`` fixture: on a small resting 2D tank it
meets the same tolerance in fewer iterations than the plain Jacobi iteration and stays physical; off, nothing of it
is built; a bad value is refused naming the option."""

import math

import numpy as np
import pytest

import warpsph as ws
from warpsph.solvers.dfsph.kernels import chebyshev_weights

G = 9.81  # m/s^2
RHO0 = 1000.0  # kg/m^3
DEPTH, DX = 0.05, 0.005  # m: 200 particles
RADIUS = 0.97  # the spectral radius the test runs with


def resting_tank(device, duration=0.3, **numerics):
    """The tank 0.1 m wide, DEPTH deep, at DX, DFSPH, run ``duration`` s: (density iterations per substep, the largest
    single solve, the solver's max_iterations, the largest compression max(rho_i - rho0, 0) / rho0 seen, the largest
    speed in sqrt(g H), whether every state read was finite)."""
    scene = ws.Scene(dim=2, spacing=DX, gravity=(0.0, -G), rest_density=RHO0)
    scene.add_tank((0.0, 0.0), (0.1, 2.0 * DEPTH))
    scene.add_fluid_block((0.0, 0.0), (0.1, DEPTH))
    sim = scene.build(device=device, solver="dfsph", **numerics)
    compression = speed = 0.0
    finite = True
    for _ in range(6):
        sim.advance(duration / 6)
        x, v, rho = sim.positions(), sim.velocities(), sim.densities()
        finite &= bool(np.isfinite(x).all() and np.isfinite(v).all() and np.isfinite(rho).all())
        compression = max(compression, float(np.max(rho - RHO0)) / RHO0)
        speed = max(speed, float(np.linalg.norm(v, axis=1).max()) / math.sqrt(G * DEPTH))
    stats = sim.solver_iterations()
    return (stats["density_iterations_total"] / sim.substeps, stats["density_iterations_most"],
            sim.model.numerics.max_iterations, compression, speed, finite)


def test_accelerated_solve_meets_the_tolerance_in_fewer_iterations(device):
    """Same tank, same tolerance: the accelerated solve needs fewer iterations per substep than the Jacobi iteration
    (CPU: see the docstring's figures in docs/physics.md), every solve of both ends below max_iterations (it met the
    tolerance), and the accelerated run stays physical: finite, compressed by less than 1 % anywhere, slower than
    2 % of sqrt(g H)."""
    plain, plain_most, limit, _, _, plain_finite = resting_tank(device, density_tolerance=1e-4)
    fast, fast_most, limit, compression, speed, finite = resting_tank(device, density_tolerance=1e-4,
                                                                       chebyshev_spectral_radius=RADIUS)
    assert plain_finite and finite
    assert plain_most < limit and fast_most < limit, (plain_most, fast_most)
    assert fast < 0.8 * plain, (fast, plain)
    assert compression < 0.01, compression
    assert speed < 0.02, speed


def test_off_builds_nothing_and_on_compiles_it(device):
    scene = ws.Scene(dim=2, spacing=DX, gravity=(0.0, -G))
    scene.add_tank((0.0, 0.0), (0.05, 0.05))
    scene.add_fluid_block((0.0, 0.0), (0.05, 0.02))
    off = scene.build(device=device, solver="dfsph")
    assert off.model.config.chebyshev is False
    assert off.solver.chebyshev_previous.shape == (0,) and off.solver.chebyshev_weights.shape == (0,)
    on = scene.build(device=device, solver="dfsph", chebyshev_spectral_radius=RADIUS)
    assert on.model.config.chebyshev is True
    assert on.solver.chebyshev_previous.shape == (on.fluid_count,)
    assert on.solver.chebyshev_weights.shape == (on.model.numerics.max_iterations + 1,)
    rest = scene.build(device=device, solver="dfsph", chebyshev_spectral_radius=RADIUS, rest_density_tolerance=5e-5)
    assert rest.solver.chebyshev_weights.shape == (rest.model.numerics.rest_max_iterations + 1,)  # 400 at rest
    wcsph = scene.build(device=device, chebyshev_spectral_radius=RADIUS)
    assert wcsph.model.config.chebyshev is False  # WCSPH has no density solve to accelerate


def test_weights_follow_the_chebyshev_recursion():
    """omega = 1 for the delay, then 2 / (2 - rho^2) and 4 / (4 - rho^2 omega), falling towards
    2 / (1 + sqrt(1 - rho^2)) (Golub & Varga 1961)."""
    rho = 0.9
    w = chebyshev_weights(rho, 3, 40)
    assert w[:3] == [1.0, 1.0, 1.0]
    assert w[3] == pytest.approx(2.0 / (2.0 - rho * rho))
    assert w[4] == pytest.approx(4.0 / (4.0 - rho * rho * w[3]))
    assert all(a >= b > 1.0 for a, b in zip(w[3:], w[4:]))
    assert w[-1] == pytest.approx(2.0 / (1.0 + math.sqrt(1.0 - rho * rho)), rel=1e-6)
    assert chebyshev_weights(0.0, 1, 5) == [1.0] * 5


@pytest.mark.parametrize("value", [-0.1, 1.0, 1.5, float("nan"), "0.9", True, None])
def test_bad_spectral_radius_is_refused_naming_it(value):
    with pytest.raises(ValueError, match=r"chebyshev_spectral_radius must be a number in \[0, 1\)"):
        ws.Numerics(solver="dfsph", chebyshev_spectral_radius=value).resolve(2, "cpu")


def test_a_checkpoint_without_the_option_resumes_with_it_off(tmp_path, checkpoint_without_field):
    """A file whose numerics lack ``chebyshev_spectral_radius`` (written before it existed) resumes with the plain
    Jacobi iteration; one with it resumes accelerated."""
    scene = ws.Scene(dim=2, spacing=DX, gravity=(0.0, -G))
    scene.add_tank((0.0, 0.0), (0.05, 0.05))
    scene.add_fluid_block((0.0, 0.0), (0.05, 0.02))
    sim = scene.build(device="cpu", solver="dfsph", chebyshev_spectral_radius=RADIUS)
    sim.advance(0.01)
    path = sim.save(tmp_path / "on.npz")
    resumed = ws.Simulation.load(path, device="cpu")
    assert resumed.model.numerics.chebyshev_spectral_radius == RADIUS and resumed.model.config.chebyshev
    old = ws.Simulation.load(checkpoint_without_field(path, "chebyshev_spectral_radius", tmp_path / "old.npz"),
                             device="cpu")
    assert old.model.numerics.chebyshev_spectral_radius == 0.0 and not old.model.config.chebyshev
