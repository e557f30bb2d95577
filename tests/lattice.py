"""The kernel's lattice normalisation in float64 numpy, for tests that recompute the solver's sums independently."""

from __future__ import annotations

import numpy as np


def lattice_normalisation(kernel_value, h: float, spacing: float, dim: int) -> float:
    """1 / (spacing^dim sum_j W(|x_j|, h)) over the square (2D) / cubic (3D) lattice of ``spacing`` (self included),
    dimensionless: the factor the solver's kernel values and gradients carry (``SolverConfig.kernel_scale``), so that
    a resting lattice of particles of mass rho0 spacing^dim sums to rho0. ``kernel_value(r, h, dim)``: W in 1/m^dim
    of float64 distances r (m)."""
    n = int(np.floor(h / spacing))
    axes = np.meshgrid(*[np.arange(-n, n + 1) * spacing] * dim, indexing="ij")
    r = np.sqrt(sum(a * a for a in axes))
    return 1.0 / (spacing ** dim * float(np.sum(kernel_value(r, h, dim))))
