"""Monaghan's artificial viscosity (Monaghan 1992, Eq. 4.2, beta = 0) as the WCSPH acceleration pass computes it,
against a NumPy evaluation of the same sums over the fluid and the wall pairs.

The pass is left with the artificial viscosity (and, where it is on, the wall impact term, evaluated here too): the
run-time coefficients of gravity and of the physical viscosity are set to zero and the lattice to exactly rho0, so
every pressure (the fluid's, by the state equation, and the walls', extrapolated from it) is zero. The particles get
random velocities, so that many pairs approach. The two set-ups are those of other tests (the WCSPH defaults; the
cubic kernel with the full wall term of a reference run), so no kernel is compiled for this test alone."""

import math

import numpy as np
import pytest
import warp as wp
from lattice import lattice_normalisation

import warpsph as ws

ALPHA = 0.1
C0 = 10.0


def _grad_w_2d(kernel, x, h):
    """grad W (1/m^3) of the 2D kernels of warpsph.sph.smoothing_kernels at offsets ``x`` ((P, 3) m)."""
    r = np.linalg.norm(x, axis=-1, keepdims=True)
    q = r / h
    if kernel == "wendland_c2":  # -20 k (1 - q)^3 x / h^2, k = 7/(pi h^2)
        return -20.0 * 7.0 / (math.pi * h ** 4) * np.clip(1.0 - q, 0.0, None) ** 3 * x
    k = 40.0 / (7.0 * math.pi * h * h)  # the M4 spline: dW/dr = (k/h)(18 q^2 - 12 q), q <= 1/2; -(6k/h)(1 - q)^2
    dw = np.where(q <= 0.5, k / h * (18.0 * q * q - 12.0 * q), -6.0 * k / h * np.clip(1.0 - q, 0.0, None) ** 2)
    return dw * x / r


def _w_2d(kernel, r, h, dim=2):
    """W (1/m^2) of the 2D kernels at distances ``r`` (m), for their lattice normalisation."""
    q = np.clip(r / h, 0.0, 1.0)
    if kernel == "wendland_c2":
        return 7.0 / (math.pi * h * h) * (1.0 - q) ** 4 * (1.0 + 4.0 * q)
    k = 40.0 / (7.0 * math.pi * h * h)
    return np.where(q <= 0.5, k * (6.0 * q ** 3 - 6.0 * q * q + 1.0), 2.0 * k * (1.0 - q) ** 3)


def _pi_term(m_j, rho_i, rho_j, x_ij, v_ij, grad_w, l):
    """-m_j Pi_ij grad W_ij for each pair (rows), zero for receding pairs."""
    r2 = np.sum(x_ij * x_ij, axis=-1)
    vx = np.sum(v_ij * x_ij, axis=-1)
    mu = l * vx / (r2 + 0.01 * l * l)
    pi = -ALPHA * C0 * mu / (0.5 * (rho_i + rho_j))
    return np.where((vx < 0.0)[:, None], -(m_j * pi)[:, None] * grad_w, 0.0)


def _impact(m_k, rho_i, x_ik, v_i, n_k, grad_w, h):
    """The WCSPH wall impact term's pair (warpsph.terms.wall_impact) at zero pressure: -m_k p*/rho_i^2 grad W with
    p* = rho_i dU min(3 dU, c0), dU = max(-2 (v_i . n_k)(n_k . x_ik) / r, 0)."""
    r = np.maximum(np.linalg.norm(x_ik, axis=-1), 1e-6 * h)
    d_u = np.maximum(-2.0 * (n_k @ v_i) * np.sum(n_k * x_ik, axis=-1) / r, 0.0)
    p = rho_i * d_u * np.minimum(3.0 * d_u, C0)
    return -(m_k * p / (rho_i * rho_i))[:, None] * grad_w


SETUPS = {"defaults (walls: normal, impact term)": {},
          "cubic, full wall term": {"kernel": "cubic", "wall_artificial_viscosity": True,
                                    "wall_impact_pressure": False, "boundary_density": "akinci2012"}}


@pytest.mark.parametrize("setup", SETUPS)
def test_acceleration_pass_matches_numpy(setup):
    numerics = SETUPS[setup]
    scene = ws.Scene(dim=2, spacing=0.01, kinematic_viscosity=1e-6)
    scene.add_tank((0.0, 0.0), (0.2, 0.1))
    scene.add_fluid_block((0.0, 0.0), (0.12, 0.08))
    sim = scene.build(device="cpu", c0=C0, alpha=ALPHA, reorder_every=0, **numerics)
    m = sim.model
    m.coefficients.gravity.assign([wp.vec3(0.0, 0.0, 0.0)])
    m.coefficients.kinematic_viscosity.zero_()
    n = sim.fluid_count
    rho0 = m.rest_density
    sim.state.masses.fill_(rho0 * m.particle_volume)
    sim.state.densities.fill_(rho0)
    rng = np.random.default_rng(7)
    v = np.zeros((n, 3), np.float32)
    v[:, :2] = rng.uniform(-0.5, 0.5, size=(n, 2))
    sim.state.velocities.assign(v)
    out = sim.state.clone()
    sim.solver.step(sim.state, out, 1e-5)
    assert np.all(sim.state.pressures.numpy() == 0.0)  # no pressure acts
    got = sim.solver.scratch.accelerations.numpy().astype(np.float64)

    cfg = m.config
    full_walls = numerics.get("wall_artificial_viscosity") is True
    impact = cfg.term("wall_impact") is not None
    x = sim.state.positions.numpy().astype(np.float64)
    rho = sim.state.densities.numpy().astype(np.float64)
    mass = sim.state.masses.numpy().astype(np.float64)
    xb = m.boundary_positions.numpy().astype(np.float64)
    vol = m.boundary_volumes.numpy().astype(np.float64)
    nrm = m.boundary_normals.numpy().astype(np.float64)
    h, l = m.support_radius, 0.5 * m.support_radius
    # the solver's gradient: the kernel's, normalised on the lattice, times the lattice gradient correction
    scale = m.gradient_scale * lattice_normalisation(lambda r, h_, d_: _w_2d(cfg.kernel, r, h_), h, m.spacing, 2)
    v64 = v.astype(np.float64)
    corner = int(np.argmin(x[:, 0] + x[:, 1]))
    picked = [corner, int(np.argmax(x[:, 0] - x[:, 1])),
              int(np.argmin(np.abs(x[:, 0] - 0.06) + np.abs(x[:, 1] - 0.04))), *rng.choice(n, 5, replace=False)]
    fluid_pairs = wall_pairs = 0
    for i in picked:
        d = x[i] - x
        near = (np.linalg.norm(d, axis=1) < h) & (np.arange(n) != i)
        grad = scale * _grad_w_2d(cfg.kernel, d[near], h)
        a = _pi_term(mass[near], rho[i], rho[near], d[near], v64[i] - v64[near], grad, l).sum(0)
        fluid_pairs += int(near.sum())
        db = x[i] - xb
        wall = np.linalg.norm(db, axis=1) < h
        nb = int(wall.sum())
        m_k = (rho0 if cfg.boundary_density == "akinci2012" else rho[i]) * vol[wall]
        grad_b = scale * _grad_w_2d(cfg.kernel, db[wall], h)
        v_wall = np.tile(v64[i], (nb, 1))
        if not full_walls:  # the wall-normal part of v_i only
            v_wall = np.sum(v_wall * nrm[wall], axis=1, keepdims=True) * nrm[wall]
        a += _pi_term(m_k, rho[i], np.full(nb, rho[i]), db[wall], v_wall, grad_b, l).sum(0)
        if impact:
            a += _impact(m_k, rho[i], db[wall], v64[i], nrm[wall], grad_b, h).sum(0)
        wall_pairs += nb
        np.testing.assert_allclose(got[i], a, rtol=2e-4, atol=1e-6 * np.abs(a).max())
    assert fluid_pairs > 50 and wall_pairs > 10  # the picked particles have both kinds of pair
    assert np.abs(got[corner]).max() > 0.1  # m/s^2: the term is not vanishingly small here
