"""Limits on the numerics and scales: the time-step factors bounded by the stability map (an error above them, a
warning pointing at the caller with allow_unstable), values that overflow float32 or make the time step underflow
(a ValueError naming the parameter and its range), and the retry warning's location."""

import math
import warnings

import pytest

import warpsph as ws
from warpsph import options
from warpsph.checks import MIN_TIME_STEP


def tank(velocity=None, **scene_args):
    s = ws.Scene(dim=2, spacing=0.01, **scene_args)
    s.add_tank((0.0, 0.0), (0.3, 0.2))
    s.add_fluid_block((0.0, 0.0), (0.1, 0.2), velocity=velocity)
    return s


def test_the_bounds_are_the_measured_ones():
    """Pinned: loosening a bound must be a decision, made here too (docs/user_guide.md#errors-and-limits)."""
    assert options.STABILITY_LIMITS == {"wcsph": {"cfl": 1.0, "force_factor": 1.0, "viscous_factor": 0.25},
                                        "dfsph": {"cfl": 2.0, "force_factor": 1.0, "viscous_factor": 0.25}}


@pytest.mark.parametrize("solver, name, bound", [("wcsph", "cfl", 1.0), ("wcsph", "force_factor", 1.0),
                                                 ("wcsph", "viscous_factor", 0.25), ("dfsph", "cfl", 2.0),
                                                 ("dfsph", "force_factor", 1.0), ("dfsph", "viscous_factor", 0.25)])
def test_a_factor_above_its_bound_is_an_error_naming_it_and_the_range(solver, name, bound):
    ws.Numerics(solver=solver, **{name: bound}).validated(2)  # the bound itself is accepted
    with pytest.raises(ValueError, match=rf"{name} must lie in \[1e-09, {bound:g}\] with solver='{solver}'.*"
                                         r"allow_unstable=True"):
        ws.Numerics(solver=solver, **{name: 1.01 * bound}).validated(2)


def test_dfsph_above_the_measured_support_ratio_warns():
    """DFSPH keeps a resting tank at rest at h = 2 dx, not at 3 dx (docs/physics.md#known-limits-of-dfsphs-pressure):
    a larger support warns, naming it; the default and WCSPH's larger supports do not."""
    assert options.DFSPH_REST_SUPPORT_RATIO == 2.0
    with pytest.warns(RuntimeWarning, match=r"support_ratio = 3 with solver='dfsph'"):
        ws.Numerics(solver="dfsph", support_ratio=3.0).validated(2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ws.Numerics(solver="dfsph").validated(3)
        ws.Numerics(solver="wcsph", support_ratio=3.0).validated(2)


def test_allow_unstable_warns_at_the_callers_line():
    with pytest.warns(RuntimeWarning, match="cfl = 3 is above 1") as record:
        sim = tank().build(device="cpu", cfl=3.0, allow_unstable=True)
    assert record[0].filename == __file__
    assert sim.model.numerics.cfl == 3.0
    with pytest.raises(ValueError, match="allow_unstable must be True or False"):
        ws.Numerics(allow_unstable="yes").validated(2)


def test_the_other_solvers_factors_are_not_bounded():
    """A WCSPH cfl kept in the numerics of a DFSPH run (one set of keywords for both) does not act, so it is not
    held to WCSPH's bound."""
    ws.Numerics(solver="dfsph", cfl=1.5).validated(3)


@pytest.mark.parametrize("scene_args, numerics, parameter, allowed", [
    ({"velocity": (1e30, 0.0)}, {}, "velocity of fluid block 0", r"speeds must lie in \[0, 5.83e\+14\] m/s"),
    ({}, {"c0": 1e30}, "c0", r"c0 must lie in \(0, 5.83e\+14\] m/s"),
    ({"gravity": (0.0, -1e30)}, {}, "gravity", r"speeds must lie in \[0, 5.83e\+14\]"),
    ({}, {"stiffness": 1e40}, "stiffness", r"it must lie in \(0, 3.4e\+32\]"),
    ({}, {"c0": 1e11}, "c0", (r"the time step it allows, cfl \(h/2\) / \(c0 \+ \|v\|\) = 5e-14 s, is below 1e-12 "
                              r"s.*c0 must be at most 5e\+09 m/s")),
    ({"kinematic_viscosity": 1e9}, {}, "kinematic_viscosity", r"kinematic_viscosity must be at most 1.25e\+07"),
])
def test_overflow_and_underflow_are_refused_naming_the_parameter(scene_args, numerics, parameter, allowed):
    """A block at 1e30 m/s or c0 = 1e30 m/s would overflow float32 at the first step (a "non-finite" state naming
    neither); each is refused at build, naming the parameter and its range."""
    with pytest.raises(ValueError, match=allowed) as info:
        tank(**scene_args).build(device="cpu", **numerics)
    assert str(info.value).startswith(parameter)


def test_large_but_representable_values_are_accepted():
    tank(velocity=(50.0, 0.0)).build(device="cpu")
    tank().build(device="cpu", c0=1480.0)  # the real speed of sound in water
    assert MIN_TIME_STEP == 1e-12


def test_the_retry_warning_points_at_the_caller():
    """The halve-the-CFL retry's RuntimeWarning names the user's line, not the library's."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        sim = tank().build(device="cpu", cfl=2.0, force_factor=10.0, allow_unstable=True, clamp_policy="count")
    sim.retry_diverged_frames = 3
    with pytest.warns(RuntimeWarning, match="Retrying") as record:
        sim.advance_to(0.3)
    assert all(w.filename == __file__ for w in record if "Retrying" in str(w.message))
    assert math.isclose(sim.time, 0.3)
