"""The surface-tension terms (warpsph.terms.surface_tension: CSF; warpsph.terms.cohesion: Akinci et al. 2013) against
a NumPy reference of their pre-passes and pair forces, on a perturbed block in a tank corner (fluid pairs, wall pairs,
a free surface, a corner); the free-surface delta on the lattice; what zero sigma compiles; the checks and defaults.
"""

import math

import numpy as np
import pytest
import warp as wp
from lattice import lattice_normalisation

import warpsph as ws
from warpsph.terms import cohesion, surface_tension

DX = 0.01  # m
SIGMA = 0.0728  # N/m


def wendland(dim, h, spacing=None):
    """W(r) and grad W(x) = dW/dr x / r of the Wendland C2 kernel of support h (NumPy); with ``spacing`` (m)
    normalised on that lattice as the solver's kernel is (``lattice.lattice_normalisation``)."""
    k = 7.0 / (math.pi * h * h) if dim == 2 else 21.0 / (2.0 * math.pi * h ** 3)
    if spacing is not None:
        k *= lattice_normalisation(lambda r, h_, d: wendland(d, h_)[0](r), h, spacing, dim)

    def w(r):
        q = r / h
        return np.where(q < 1.0, k * (1.0 - q) ** 4 * (1.0 + 4.0 * q), 0.0)

    def grad(x):
        q = np.linalg.norm(x, axis=-1) / h
        return np.where((q < 1.0)[..., None], (-20.0 * k / (h * h) * (1.0 - q) ** 3)[..., None] * x, 0.0)

    return w, grad


def corner_block(dim, sigma, seed=3, device="cpu", **numerics):
    """A 5 x 4 (x 3) block in the corner of a tank, positions perturbed by 0.15 dx: (sim, positions (N, 3) m)."""
    if dim == 2:
        scene = ws.Scene(dim=2, spacing=DX, gravity=(0.0, 0.0), kinematic_viscosity=0.0, surface_tension=sigma)
        scene.add_tank((0.0, 0.0), (0.12, 0.1))
        scene.add_fluid_block((0.0, 0.0), (0.05, 0.04))
    else:
        scene = ws.Scene(dim=3, spacing=DX, gravity=(0.0, 0.0, 0.0), kinematic_viscosity=0.0, surface_tension=sigma)
        scene.add_tank((0.0, 0.0, 0.0), (0.1, 0.08, 0.08))
        scene.add_fluid_block((0.0, 0.0, 0.0), (0.05, 0.04, 0.03))
    sim = scene.build(device=device, alpha=0.0, c0=1.0, support_ratio=3.0, **numerics)
    x = sim.state.positions.numpy().astype(np.float64)
    rng = np.random.default_rng(seed)
    x[:, :dim] += rng.uniform(-0.15, 0.15, (len(x), dim)) * DX
    x[:, :dim] = np.maximum(x[:, :dim], 0.3 * DX)  # stay inside the tank
    sim.state.positions.assign(wp.array(x.astype(np.float32), dtype=wp.vec3, device=device))
    return sim, x.astype(np.float32).astype(np.float64)


def accelerations(sim):
    sim.solver.compute_density(sim.state)
    sim.solver.compute_accelerations(sim.state)
    return sim.solver.accelerations.numpy().astype(np.float64)


def reference_csf(sim, x, sigma):
    """NumPy of the CSF term's three pre-passes and its acceleration (module docstring of
    warpsph.terms.surface_tension)."""
    m = sim.model
    dim, h, rho0, gs = m.dim, m.support_radius, m.rest_density, m.gradient_scale
    w, grad = wendland(dim, h, m.spacing)
    masses = sim.state.masses.numpy().astype(np.float64)
    v = masses / rho0  # rest volumes
    xb = m.boundary_positions.numpy().astype(np.float64)
    vb = m.boundary_volumes.numpy().astype(np.float64)
    xij = x[:, None, :] - x[None, :, :]
    rij = np.linalg.norm(xij, axis=2)
    near = (rij < h) & (rij > 0.0)
    g = gs * grad(xij) * near[..., None]
    xik = x[:, None, :] - xb[None, :, :]
    gk = gs * grad(xik) * (np.linalg.norm(xik, axis=2) < h)[..., None]
    normals = np.einsum("j,ijc->ic", v, g) + np.einsum("k,ikc->ic", vb, gk)
    mag = np.linalg.norm(normals, axis=1)
    reliable = mag * h >= surface_tension.RELIABLE_NORMAL
    unit = -normals / np.maximum(mag, 1e-30)[:, None]
    estimates = np.zeros((len(x), 2))
    depth = 0.5 * DX
    for i in np.flatnonzero(reliable):
        js = np.flatnonzero(near[i] & reliable)
        x_ji = -xij[i, js]
        wt = -v[js] * np.einsum("jc,jc->j", g[i, js], xij[i, js]) / rij[i, js] ** 2
        t = x_ji - np.einsum("jc,c->j", x_ji, unit[i])[:, None] * unit[i]
        num = np.sum(np.einsum("jc,jc->j", unit[js] - unit[i], x_ji) * wt)
        den = np.sum(np.einsum("jc,jc->j", t, t) * wt)
        if den >= surface_tension.MIN_TANGENTIAL_MOMENT:
            k = (dim - 1) * num / den
            estimates[i] = (k / max(1.0 + k * depth / (dim - 1), 0.5), 1.0)
    kappa = np.zeros(len(x))
    for i in np.flatnonzero(mag * h >= surface_tension.BULK_NORMAL):
        js = np.concatenate([[i], np.flatnonzero(near[i])])
        wt = estimates[js, 1] * v[js] * w(rij[i, js])
        if wt.sum() > 0.0:
            kappa[i] = np.sum(wt * estimates[js, 0]) / wt.sum()
    coefficient = surface_tension.FLUID_SIDE_FACTOR * sigma * kappa / rho0
    acc = coefficient[:, None] * (np.einsum("j,ijc->ic", v, g) + np.einsum("k,ikc->ic", vb, gk))
    return normals, estimates, kappa, acc, reliable, mag, h


@pytest.mark.parametrize("dim", [2, 3])
def test_csf_prepasses_and_force_match_numpy(dim, device):
    """Fluid and wall pairs: the colour gradient (walls count as fluid), the curvature estimates (reliable normals,
    tangential reproducing divergence, taken to the surface dx/2 out), the band curvature and the acceleration
    2 sigma kappa_i / rho0 sum V grad W. Pressure is zero everywhere (zero gravity, rho = rho0), so the solver's
    acceleration is the term's alone."""
    sim, x = corner_block(dim, SIGMA, device=device)
    a = accelerations(sim)
    f = sim.solver.scratch.fields
    normals, estimates, kappa, acc, reliable, mag, h = reference_csf(sim, x, SIGMA)
    # no particle sits on a threshold, where float32 and float64 could disagree
    assert np.min(np.abs(mag * h - surface_tension.RELIABLE_NORMAL)) > 1e-3
    assert reliable.sum() >= 6 and (~reliable).sum() >= 4  # a free surface and a bulk (the test can tell)
    scale = np.abs(normals).max()
    np.testing.assert_allclose(f.normals.numpy()[:, :dim], normals[:, :dim], rtol=0, atol=2e-5 * scale)
    got = f.curvature_estimates.numpy()
    np.testing.assert_array_equal(got[:, 1], estimates[:, 1])
    np.testing.assert_allclose(got[:, 0], estimates[:, 0], rtol=0, atol=2e-4 * np.abs(estimates[:, 0]).max())
    np.testing.assert_allclose(f.curvatures.numpy(), kappa, rtol=0, atol=2e-4 * np.abs(kappa).max())
    np.testing.assert_allclose(a[:, :dim], acc[:, :dim], rtol=0, atol=3e-4 * np.abs(acc).max())
    assert np.abs(acc).max() > 0.1  # m/s^2: the force is there to be compared


def test_akinci_cohesion_matches_numpy(device):
    """Akinci et al. 2013 (Eqs. 1-5) in acceleration form on the perturbed block with perturbed densities (so K_ij
    and the normals' V_j = m_j / rho_j matter), 2D: the solver's acceleration with the term minus without it."""
    on, x = corner_block(2, SIGMA, device=device, surface_tension_model="akinci2013")
    off, _ = corner_block(2, 0.0, device=device, surface_tension_model="akinci2013")
    rng = np.random.default_rng(5)
    rho = (1000.0 * (1.0 + rng.uniform(-0.01, 0.01, len(x)))).astype(np.float32)
    for sim in (on, off):
        sim.state.densities.assign(rho)
    assert [t.name for t in on.model.config.terms if t.name in ("cohesion", "surface_tension")] == ["cohesion"]
    da = accelerations(on) - accelerations(off)
    m = on.model
    h, rho0, gs = m.support_radius, m.rest_density, m.gradient_scale
    _, grad = wendland(2, h, m.spacing)
    masses = on.state.masses.numpy().astype(np.float64)
    rho = rho.astype(np.float64)
    xij = x[:, None, :2] - x[None, :, :2]
    r = np.linalg.norm(xij, axis=2)
    near = (r < h) & (r > 0.0)
    colour = np.einsum("j,ijc->ic", masses / rho, gs * grad(xij) * near[..., None])
    n = -h * colour  # Eq. 3, outward
    q = r / h
    c = (1.0 - q) ** 3 * q ** 3
    c = np.where(q > 0.5, c, 2.0 * c - 1.0 / 64.0) * (32.0 / math.pi) / h ** 3 * near
    gamma = cohesion.cohesion_coefficient(SIGMA, rho0, h, 2)
    k = 2.0 * rho0 / (rho[:, None] + rho[None, :]) * near
    unit = np.where(near[..., None], xij / np.maximum(r, 1e-30)[..., None], 0.0)
    acc = -gamma * (np.einsum("ij,j,ij,ijc->ic", k, masses, c, unit)
                    + cohesion.CURVATURE_DENSITY * np.einsum("ij,ijc->ic", k, n[:, None, :] - n[None, :, :]))
    np.testing.assert_allclose(da[:, :2], acc, rtol=0, atol=1e-3 * np.abs(acc).max())
    assert np.abs(acc).max() > 1.0


def test_cohesion_coefficient_gives_the_surface_energy():
    """gamma from sigma: the pair potential -gamma m^2 U(r) of a fine 2D lattice (h = 12 dx) cut by a plane costs
    sigma per unit length of the cut (the energy of the pairs across it), within the lattice's 1 %."""
    h, dx, rho0 = 1.0, 1.0 / 12.0, 1000.0
    gamma = cohesion.cohesion_coefficient(SIGMA, rho0, h, 2)
    q = np.linspace(0.0, 1.0, 20001)
    shape = cohesion.cohesion_shape(q)
    tail = np.concatenate([[0.0], np.cumsum(0.5 * (shape[1:] + shape[:-1]) * np.diff(q))])
    u = (tail[-1] - tail) * cohesion.COHESION_NORMALISATION / h ** 2  # U(r) = int_r^h C, C = (32/pi) h^-3 shape
    mass = rho0 * dx * dx
    n = int(h / dx) + 1
    ys = (np.arange(n) + 0.5) * dx  # one column of particles below the cut and every one above
    xs = np.arange(-n, n + 1) * dx
    energy = 0.0
    for y_below in ys:
        for y_above in ys:
            r = np.hypot(xs, y_below + y_above)
            energy += np.sum(np.interp(r / h, q, u, right=0.0))
    sigma = gamma * mass * mass * energy / dx / 2.0  # per unit length; the cut makes two surfaces
    assert sigma == pytest.approx(SIGMA, rel=0.01)


@pytest.mark.parametrize("dim", [2, 3])
def test_the_fluid_side_carries_half_the_surface_delta(dim):
    """Step 1's claim: on a resting lattice the colour gradient's layers below a flat free surface sum to 1/2
    (|n_i| dx over the layers, the lattice gradient correction on), so the factor 2 gives the whole jump."""
    shape = (8,) * dim
    scene = ws.Scene(dim=dim, spacing=DX, gravity=(0.0,) * dim, kinematic_viscosity=0.0, surface_tension=SIGMA)
    scene.add_fluid_block((0.0,) * dim, tuple(s * DX for s in shape))
    sim = scene.build(device="cpu", alpha=0.0)
    accelerations(sim)
    x = sim.state.positions.numpy()
    n = sim.solver.scratch.fields.normals.numpy()
    across = [a for a in range(dim) if a != 1]  # the central columns (3.5 dx > h from the sides) along y
    central = np.all(np.abs(x[:, across] - 4.0 * DX) < 0.6 * DX, axis=1)
    column = central & (x[:, 1] > 4.0 * DX)  # their upper half: the layers below the top surface
    per_column = np.sum(-n[column, 1]) * DX / (2 ** (dim - 1))
    assert per_column == pytest.approx(0.5, rel=1e-4)
    assert np.all(n[column, 1] <= 1e-5 * np.abs(n).max())  # into the fluid


def test_zero_sigma_compiles_nothing():
    """surface_tension = 0 (the default): no surface term in the SolverConfig, no pre-pass kernel, empty fields."""
    scene = ws.Scene(dim=2, spacing=DX, kinematic_viscosity=0.0)
    scene.add_tank((0.0, 0.0), (0.1, 0.1))
    scene.add_fluid_block((0.0, 0.0), (0.05, 0.05))
    sim = scene.build(device="cpu")
    names = [t.name for t in sim.model.config.terms]
    assert not {"surface_tension", "cohesion", "adhesion"} & set(names)
    assert sim.solver._prepass_kernels == ()
    assert sim.solver.scratch.fields.normals.shape == (0,)
    assert sim.model.numerics.support_ratio == 2.0  # the default h, untouched
    on = ws.Scene(dim=2, spacing=DX, kinematic_viscosity=0.0, surface_tension=SIGMA)
    on.add_tank((0.0, 0.0), (0.1, 0.1))
    on.add_fluid_block((0.0, 0.0), (0.05, 0.05))
    sim = on.build(device="cpu")
    assert "surface_tension" in [t.name for t in sim.model.config.terms]
    assert len(sim.solver._prepass_kernels) == 3 and sim.model.numerics.support_ratio == 3.0


def test_c0_from_the_capillary_velocity():
    """No gravity, fluid at rest: c0 = 10 sqrt(sigma (d - 1) / (rho0 h)) with sigma; without it the build says to
    pass c0."""
    scene = ws.Scene(dim=3, spacing=DX, gravity=(0.0, 0.0, 0.0), surface_tension=SIGMA)
    scene.add_fluid_block((0.0, 0.0, 0.0), (0.05, 0.05, 0.05))
    sim = scene.build(device="cpu")
    h = sim.model.support_radius
    assert sim.model.speed_of_sound == pytest.approx(10.0 * math.sqrt(SIGMA * 2.0 / (1000.0 * h)), rel=1e-12)
    bare = ws.Scene(dim=3, spacing=DX, gravity=(0.0, 0.0, 0.0))
    bare.add_fluid_block((0.0, 0.0, 0.0), (0.05, 0.05, 0.05))
    with pytest.raises(ValueError, match="c0"):
        bare.build(device="cpu")


def test_checks_and_plain_data():
    with pytest.raises(ValueError, match="surface_tension"):
        ws.Scene(dim=2, surface_tension=-1.0)
    with pytest.raises(ValueError, match="adhesion"):
        ws.Scene(dim=2, adhesion=float("nan"))
    scene = ws.Scene(dim=2, spacing=DX, gravity=(0.0, 0.0), surface_tension=SIGMA, adhesion=0.05)
    scene.add_tank((0.0, 0.0), (0.1, 0.1))
    scene.add_fluid_block((0.0, 0.0), (0.05, 0.05))
    again = ws.Scene.from_dict(scene.to_dict())
    assert (again.surface_tension, again.adhesion) == (SIGMA, 0.05)
    with pytest.raises(ValueError, match="surface_tension_model"):
        scene.build(device="cpu", surface_tension_model="laplace")
    with pytest.raises(ValueError, match="solver='wcsph'"):
        scene.build(device="cpu", solver="dfsph")
    with pytest.raises(ValueError, match="support_ratio"):
        scene.build(device="cpu", support_ratio=2.0)
