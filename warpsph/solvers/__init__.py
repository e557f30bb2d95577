"""Pressure solvers, one module each: ``wcsph`` (weakly compressible SPH)."""
