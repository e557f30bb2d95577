"""``Numerics.fast_math``: the neighbour passes compile for CUDA with nvcc's fast math; the drifts, the time step and
the solids' motion do not; the CPU build ignores the option (bitwise the same run), and on CUDA a run with it stays
within rounding-sized differences of one without it."""

import pathlib

import numpy as np
import pytest

from warpsph.boundary.extrapolation import make_gather_kernel
from warpsph.cli.arguments import load_scene_module
from warpsph.neighbours.neighbour_list import make_build_kernel
from warpsph.solvers.dfsph import kernels as dfsph_kernels
from warpsph.solvers.wcsph import kernels as wcsph_kernels

SCENES = pathlib.Path(__file__).resolve().parents[2] / "scenes"


def dam_break():
    return load_scene_module(SCENES / "dam_break.py").make_scene(dim=2, spacing=0.1 / 8)


def pass_kernels(cfg):
    """The neighbour passes that fast math is for, by name."""
    return {"wcsph density": wcsph_kernels.make_density_kernel(cfg),
            "wcsph acceleration": wcsph_kernels.make_acceleration_kernel(cfg),
            "wcsph continuity and drift": wcsph_kernels.make_continuity_kernel(cfg),
            "dfsph density factor": dfsph_kernels.make_density_factor_kernel(cfg),
            "dfsph density source": dfsph_kernels.make_source_kernel(cfg, False),
            "dfsph correction": dfsph_kernels.make_correction_kernel(cfg),
            "dfsph non-pressure": dfsph_kernels.make_nonpressure_kernel(cfg),
            "neighbour list": make_build_kernel(cfg),
            "wall gather": make_gather_kernel(cfg)}


@pytest.mark.parametrize("fast", [True, False])
def test_the_neighbour_passes_carry_the_option_and_the_drift_does_not(fast):
    sim = dam_break().build(device="cpu", fast_math=fast)
    cfg = sim.model.config
    assert cfg.fast_math is fast
    for name, kernel in pass_kernels(cfg).items():
        assert kernel.module.options["fast_math"] is fast, name
    # compensated drift (TwoSum) and the integration stay IEEE on every device
    for kernel in (dfsph_kernels.make_drift_kernel(cfg), wcsph_kernels.make_integrate_kernel(cfg)):
        assert kernel.module.options["fast_math"] is False


def test_fast_math_is_on_by_default_and_must_be_a_bool():
    assert dam_break().build(device="cpu").model.config.fast_math is True
    with pytest.raises(ValueError, match="fast_math"):
        dam_break().build(device="cpu", fast_math="yes")


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_a_run_with_fast_math_ends_where_one_without_it_does(device, solver):
    ends = []
    for fast in (False, True):
        sim = dam_break().build(device=device, solver=solver, fast_math=fast)
        sim.advance_to(0.05)
        ends.append(sim.positions())
    if device == "cpu":  # the CPU build ignores the option
        np.testing.assert_array_equal(ends[0], ends[1])
    else:  # approximate division and square root: rounding-sized differences that the flow carries along
        assert np.abs(ends[0] - ends[1]).max() < 1e-3 * 0.1 / 8  # 0.1 % of dx after 0.05 s
