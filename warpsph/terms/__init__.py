"""Pairwise non-pressure terms (viscosity), as ``wp.func``s used by the solvers' kernels."""
