"""Validation cases at their coarse level (warpsph.validation), the pressure probe, and `warpsph validate`.

Tolerances are each case's own (its CaseResult.tolerance, defined in the case module): the issue's 5 % target
for dam-break fronts and heights plus the half-spacing resolution allowance of that level, 1 % for the hydrostatic
tank. The Kleefsman case needs minutes on a CPU even at its coarsest level, so its probe machinery is tested here on
a small tank with a box obstacle instead, against the exact hydrostatic pressure on the box's faces.
"""

import functools
import sys
import types

import numpy as np
import pytest
import warp as wp

import warpsph as ws
from warpsph import cli
from warpsph.diagnostics import probes
from warpsph.validation import CASES, CaseUnavailable, dam_break, hydrostatic, kleefsman, koshizuka, load_case

G = 9.81
RHO0 = 1000.0


def by_case(results):
    return {r.case: r for r in results}


# ---- the pressure probe -----------------------------------------------------------------------------------------
def _probe_raw(positions, densities, pressures, points, h, gravity, dim, device, hydrostatic_correction=True):
    pos = wp.array(positions.astype(np.float32), dtype=wp.vec3, device=device)
    grid = wp.HashGrid(32, 32, 1 if dim == 2 else 32, device=device)
    grid.build(pos, h)
    return probes.probe_pressure(grid.id, pos, wp.array(densities.astype(np.float32), device=device),
                                 wp.array(pressures.astype(np.float32), device=device),
                                 probes.check_points(points, dim), h, gravity, "wendland_c2", dim, device,
                                 hydrostatic_correction=hydrostatic_correction)


@pytest.mark.parametrize("dim", [2, 3])
def test_probe_reproduces_hydrostatic_field_exactly(device, dim):
    """Disordered particles carrying p = rho0 g (H - y): the probe with the hydrostatic term (Adami 2012) returns it
    exactly (float32 rounding) at any point with fluid within h, on one side only (a wall point) or not."""
    rng = np.random.default_rng(1)
    n = 400 if dim == 2 else 2000
    pos = np.zeros((n, 3))
    pos[:, :dim] = rng.uniform(0.0, 0.1, size=(n, dim))
    H = 0.1
    p = RHO0 * G * (H - pos[:, 1])
    gravity = (0.0, -G, 0.0)
    h = 0.02
    pts = np.array([[0.05, 0.05, 0.05], [0.05, 0.0, 0.05], [0.0, 0.03, 0.05], [0.1, 0.1, 0.05]])[:, :dim]
    got = _probe_raw(pos, np.full(n, RHO0), p, pts, h, gravity, dim, device)
    np.testing.assert_allclose(got, RHO0 * G * (H - pts[:, 1]), rtol=0, atol=1e-4 * RHO0 * G * H)
    # without the term, a one-sided point (the floor) reads the pressure of the fluid above it: too low
    plain = _probe_raw(pos, np.full(n, RHO0), p, pts, h, gravity, dim, device, hydrostatic_correction=False)
    assert plain[1] < RHO0 * G * H - 0.2 * RHO0 * G * h
    # a constant field is exact without it (Shepard normalisation)
    const = _probe_raw(pos, np.full(n, RHO0), np.full(n, 500.0), pts, h, gravity, dim, device,
                       hydrostatic_correction=False)
    np.testing.assert_allclose(const, 500.0, rtol=1e-6)


def test_probe_without_fluid_nearby_is_nan(device):
    pos = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]])
    got = _probe_raw(pos, np.full(2, RHO0), np.full(2, 100.0), [[0.005, 0.0], [0.5, 0.5]], 0.02, (0, -G, 0), 2, device)
    assert got[0] == pytest.approx(100.0) and np.isnan(got[1])


@pytest.mark.parametrize("dim", [2, 3])
def test_sim_probe_on_obstacle_faces_reads_hydrostatic_pressure(device, dim):
    """Water at rest over a box on the floor (the Kleefsman set-up in small): probes on the box's front and top
    faces and on the floor read rho0 g (H - y). Tolerance 0.2 % of rho0 g H: the Tait density of the start state
    exceeds rho0 by up to 0.5 % (c0 = 10 sqrt(2 g H)), which enters the hydrostatic term as (rho_f - rho0) g h."""
    dx, H = 0.01, 0.1
    if dim == 2:
        scene = ws.Scene(dim=2, spacing=dx)
        scene.add_tank((0.0, 0.0), (0.2, 0.15))
        scene.add_obstacle_box((0.1, 0.0), (0.14, 0.04))
        scene.add_fluid_block((0.0, 0.0), (0.1, H))
        scene.add_fluid_block((0.1, 0.04), (0.14, H))
        scene.add_fluid_block((0.14, 0.0), (0.2, H))
        pts = np.array([[0.1, 0.01], [0.1, 0.03], [0.12, 0.04], [0.05, 0.0]])
    else:
        scene = ws.Scene(dim=3, spacing=dx)
        scene.add_tank((0.0, 0.0, 0.0), (0.1, 0.15, 0.05))
        scene.add_obstacle_box((0.05, 0.0, 0.0), (0.08, 0.03, 0.05))
        scene.add_fluid_block((0.0, 0.0, 0.0), (0.05, H, 0.05))
        scene.add_fluid_block((0.05, 0.03, 0.0), (0.08, H, 0.05))
        scene.add_fluid_block((0.08, 0.0, 0.0), (0.1, H, 0.05))
        pts = np.array([[0.05, 0.01, 0.025], [0.05, 0.02, 0.025], [0.065, 0.03, 0.025], [0.02, 0.0, 0.025]])
    sim = scene.build(device=device)
    got = sim.probe_pressure(pts)
    np.testing.assert_allclose(got, RHO0 * G * (H - pts[:, 1]), rtol=0, atol=2e-3 * RHO0 * G * H)
    assert np.isnan(sim.probe_pressure(pts[0] + np.eye(dim)[1] * 0.14)[0])  # above the water: no fluid


def test_probe_rejects_bad_points():
    sim = ws.Scene(dim=2, spacing=0.02).add_tank((0, 0), (0.1, 0.1)).add_fluid_block((0, 0), (0.1, 0.04)).build(
        device="cpu")
    for bad, word in (([[0.0, 0.0, 0.0, 0.0]], "shape"), ([[np.nan, 0.0]], "finite"), ("x", "points"),
                      ([[0.05, 0.02, 0.01]], "z must be 0")):
        with pytest.raises(ValueError, match=word):
            sim.probe_pressure(bad)


def test_probe_in_a_periodic_channel_sees_across_the_faces():
    """A channel periodic along x with gravity tilted along it: the fluid's pressure depends on y only (gravity's x
    part sets up no hydrostatic pressure along a periodic axis), and so must the probes, at the faces and at points
    outside the box that are images of points inside (they read the faces' one-sided sums and the full gravity, and
    NaN outside)."""
    dx = 0.01
    scene = ws.Scene(dim=2, spacing=dx, gravity=(2.0, -9.81), periodic=("x",))
    scene.add_tank((0.0, 0.0), (0.2, 0.1))
    scene.add_fluid_block((0.0, 0.0), (0.2, 0.06))
    sim = scene.build(device="cpu")
    y = 0.045
    row = sim.pressures()[np.isclose(sim.positions()[:, 1], y)]
    assert np.ptp(row) < 1e-3 * row.mean()
    probes = sim.probe_pressure([[0.1, y], [0.0, y], [0.005, y], [0.195, y], [0.25, y], [-0.05, y]])
    np.testing.assert_allclose(probes, probes[0], rtol=2e-5)  # the same wherever along x (before: 137-150 Pa, NaN outside)
    np.testing.assert_allclose(probes, row.mean(), rtol=1e-3)


# ---- the cases at level 0 ---------------------------------------------------------------------------------------
def test_dam_break_2d_level0():
    """Measured on CPU at a/10 with the default (frictionless) walls: front 3.8 % without a shift, 1.5 % with the
    gate's delay of 0.08 T; height 4.9 %."""
    res = by_case(dam_break.run(level=0, device="cpu", dims=(2,)))
    for name in ("dam_break_2d_front", "dam_break_2d_front_gate_delay", "dam_break_2d_height"):
        r = res[name]
        assert r.spacing == pytest.approx(dam_break.A / 10) and r.details["clamped"] == 0
        assert r.passed, (name, r.value, r.tolerance, r.details)
    gated, plain = res["dam_break_2d_front_gate_delay"], res["dam_break_2d_front"]
    assert gated.tolerance == plain.tolerance and gated.value <= plain.value
    # the frictionless wall runs ahead of the gated experiment: the best delay is positive, inside the bound
    assert 0.0 < gated.details["gate_delay_T"] <= dam_break.MAX_GATE_DELAY, gated.details


def test_gate_delay_recovers_a_known_delay():
    """gate_delay_error on a made-up front Z(T) = 1 + T^2 / 2 read against the same curve delayed by 0.12 T finds
    the delay (to the 0.01 step) and an error near 0; a delay beyond the bound (or a lead, s < 0) is not taken."""
    T = np.linspace(0.0, 4.0, 401)
    Z = 1.0 + 0.5 * T ** 2
    T_exp = np.linspace(0.5, 3.0, 11)
    for true_delay, expect in ((0.12, 0.12), (0.4, dam_break.MAX_GATE_DELAY), (-0.1, 0.0)):
        Z_exp = 1.0 + 0.5 * np.clip(T_exp - true_delay, 0.0, None) ** 2
        delay, error = dam_break.gate_delay_error(T, Z, T_exp, Z_exp)
        assert delay == pytest.approx(expect, abs=1e-9), (true_delay, delay)
        assert (error < 1e-3) == (true_delay == 0.12), (true_delay, error)


def test_dam_break_3d_level0_front():
    """The 3D case is a slice a/2 deep, periodic across (measured on CPU at a/8: front 4.0 %, height 7.2 %; with
    the former side walls a/2 apart the height missed at 20.2 %, see test_dam_break_3d_side_walls_are_an_option)."""
    res = by_case(dam_break.run(level=0, device="cpu", dims=(3,)))
    for name in ("dam_break_3d_front", "dam_break_3d_front_gate_delay", "dam_break_3d_height"):
        r = res[name]
        assert r.details["across"] == "periodic" and r.details["clamped"] == 0, r.details
        assert r.passed, (name, r.value, r.tolerance)


def test_dam_break_3d_side_walls_are_an_option():
    """``side_walls=True`` builds a channel (walls at z = 0 and z = depth, no periodic axis); the default slice has
    no wall particle on those faces."""
    dx = dam_break.A / 8
    args = (3, dam_break.A, dx, dam_break.TANK_LENGTH * dam_break.A)
    periodic, walled = dam_break.collapse_scene(*args), dam_break.collapse_scene(*args, side_walls=True)
    assert periodic.periodic == (2,) and walled.periodic == ()
    depth = 0.5 * dam_break.A
    def side_wall_particles(scene):
        z = scene.build(device="cpu").model.boundary_positions.numpy()[:, 2]
        return int(np.sum((z < 0.0) | (z > depth)))
    assert side_wall_particles(periodic) == 0 and side_wall_particles(walled) > 0


def test_dam_break_3d_slice_is_deep_enough_for_larger_supports():
    """The periodic slice is a/2 deep unless 2 h is longer (a periodic axis must hold 2 h): at a/8 with h = 3 dx it
    is 6 dx deep, and the run goes."""
    dx = dam_break.A / 8
    assert dam_break.slice_depth(dam_break.A, dx) == 0.5 * dam_break.A
    assert dam_break.slice_depth(dam_break.A, dx, 3.0) == pytest.approx(6 * dx)
    run = dam_break.simulate_collapse(3, dam_break.A, dx, dam_break.TANK_LENGTH * dam_break.A, [0.002],
                                      device="cpu", support_ratio=3.0)
    assert run.across == "periodic" and run.depth == pytest.approx(6 * dx) and run.substeps > 0


def test_koshizuka_2d_level0():
    res = by_case(koshizuka.run(level=0, device="cpu"))
    for name in ("koshizuka_2d_front", "koshizuka_2d_front_gate_delay"):
        r = res[name]
        assert r.spacing == pytest.approx(koshizuka.L / 10)
        assert r.passed, (r.value, r.tolerance, r.details)
    assert 0.0 <= res["koshizuka_2d_front_gate_delay"].details["gate_delay_T"] <= dam_break.MAX_GATE_DELAY


@pytest.mark.parametrize("dim", [2, 3])
def test_hydrostatic_level0(dim):
    res = by_case(hydrostatic.run(level=0, device="cpu", dims=(dim,)))
    assert res[f"hydrostatic_{dim}d_density"].passed
    pressure = res[f"hydrostatic_{dim}d_pressure"]
    d = pressure.details
    assert abs(d["probe_floor_rel_error"]) < 0.01  # the probe on the floor against rho0 g H, the same 1 % target
    assert d["probe_line_l2"] < 0.01  # the probe profile on the centre line, the same target
    assert d["clamped"] == 0
    # the pressure holds still: over 60 more substeps every per-substep figure and the time average meet the target
    # (measured on CPU: 0.13-0.14 % in 2D, 0.19 % in 3D)
    assert d["average_substeps"] == hydrostatic.AVERAGE_SUBSTEPS and d["average_duration_s"] > 0.0
    assert d["l2_per_substep_max"] < 0.01 and d["l2_time_average"] < 0.01, (d["l2_per_substep_max"], d["l2_time_average"])
    # (3D at H/8 needs the default density diffusion, delta = 0.1: without it a layer-alternating (2 dx) pressure
    # mode leaves L2 = 1.86 %; docs/physics.md#density-diffusion-delta-sph)
    assert pressure.passed, (pressure.value, pressure.tolerance)


# ---- the cases at level 0 with DFSPH (numerics passthrough) -------------------------------------------------------
DFSPH = {"solver": "dfsph"}


def test_dam_break_2d_level0_dfsph():
    """The same case, definitions and tolerances with solver='dfsph' (measured on CPU: front 4.1 %, height 7.2 %)."""
    res = by_case(dam_break.run(level=0, device="cpu", dims=(2,), numerics=DFSPH))
    assert set(res) == {"dam_break_2d_front[dfsph]", "dam_break_2d_front_gate_delay[dfsph]",
                        "dam_break_2d_height[dfsph]"}
    for r in res.values():
        assert r.details["numerics"] == DFSPH and r.details["clamped"] == 0
        assert r.details["iterations_per_substep"]["density"] >= 1.0  # the density solve works (measured ~4)
        assert r.passed, (r.case, r.value, r.tolerance)


def test_dam_break_3d_level0_front_dfsph():
    """As test_dam_break_3d_level0_front with DFSPH (measured on CPU: front 4.0 %, height 9.0 %)."""
    res = by_case(dam_break.run(level=0, device="cpu", dims=(3,), numerics=DFSPH))
    for name in ("dam_break_3d_front[dfsph]", "dam_break_3d_height[dfsph]"):
        r = res[name]
        assert r.details["across"] == "periodic" and r.details["clamped"] == 0, r.details
        assert r.passed, (name, r.value, r.tolerance)


def test_koshizuka_2d_level0_dfsph():
    r = by_case(koshizuka.run(level=0, device="cpu", numerics=DFSPH))["koshizuka_2d_front[dfsph]"]
    assert r.passed and r.details["numerics"] == DFSPH, (r.value, r.tolerance)


@functools.cache
def _dfsph_hydrostatic(dim):
    """The DFSPH resting tank at level 0 (run once for the tests below)."""
    return by_case(hydrostatic.run(level=0, device="cpu", dims=(dim,), numerics=DFSPH))


#: DFSPH's layer-pressure L2 error in the resting tank at level 0 must not grow: measured on the CPU (Warp 1.20.1)
#: at 0.0743 (2D) and 0.0847 (3D), bounded here at those values plus 15 % (float rounding of another device or
#: Warp version moves them by far less)
DFSPH_HYDROSTATIC_L2_BOUND = {2: 0.0855, 3: 0.0975}


@pytest.mark.parametrize("dim", [2, 3])
def test_hydrostatic_level0_dfsph(dim):
    """DFSPH in the resting tank: the average compression (what its density solver bounds: mean max(rho - rho0, 0)
    <= density_tolerance rho0 = 0.05 %, plus 10 % for the drift after the solve, as in test_dfsph), the fluid at rest
    (largest speed below 10 % of sqrt(g H)), and the layer pressures' L2 error no larger than it was measured
    (DFSPH_HYDROSTATIC_L2_BOUND): the solver's pressure carries a 2 dx layer-alternating mode (+-6 % of rho0 g H in
    2D at H/10; docs/physics.md#known-limits-of-dfsphs-pressure), so the case's 1 % is the test below."""
    pressure = _dfsph_hydrostatic(dim)[f"hydrostatic_{dim}d_pressure[dfsph]"]
    d = pressure.details
    assert d["mean_compression"] <= 1.1 * 5e-4, d["mean_compression"]
    assert d["max_speed_m_s"] < 0.1 * np.sqrt(G * hydrostatic.DEPTH) and d["clamped"] == 0
    assert pressure.value <= DFSPH_HYDROSTATIC_L2_BOUND[dim], (pressure.value, d["l2_time_average"])


@pytest.mark.xfail(strict=True, reason="DFSPH's per-substep pressure noise and 2 dx layer mode keep its resting-tank "
                                       "pressures 3.6-8 % off the hydrostatic profile in one substep "
                                       "(docs/physics.md#known-limits-of-dfsphs-pressure)")
@pytest.mark.parametrize("dim", [2, 3])
def test_hydrostatic_level0_dfsph_pressure_within_the_cases_1_percent(dim):
    pressure = _dfsph_hydrostatic(dim)[f"hydrostatic_{dim}d_pressure[dfsph]"]
    assert pressure.tolerance == 0.01 and pressure.value <= 0.01, pressure.value


def test_poiseuille_level0_dfsph():
    """DFSPH on the validation's Poiseuille channel (20 across, t <= 1 s) within the case's 1 %, and no transverse
    motion (|v_y| < 1 % of v_max at t = 1 s). Also with SPlisHSPlasH's 2 forced density iterations
    (min_iterations=2): with the viscosity-limited step as the density solve's horizon (dt = 3.1e-4 s here, 1/128 of
    the incompressible step) each forced correction of the sheared lattice's compression (Wendland C2 reads it as
    compressed) is a velocity kick ~ 128x too large: 4.05 % at t = 1 s and |v_y| 9.6 % of v_max. Over the
    incompressible horizon, the solver's (departure 4 in docs/physics.md#dfsph), it is 0.24 %."""
    from warpsph.validation import poiseuille

    (result,) = poiseuille.run(level=0, device="cpu", numerics=DFSPH)
    errors = result.details["rms_error_over_vmax"]
    assert all(e < 0.005 for e in errors[:4]), errors
    assert result.details["clamped"] == 0
    assert result.passed, (result.value, errors)
    run = poiseuille.simulate(20, device="cpu", solver="dfsph")
    assert run["samples"][-1]["max_abs_vy"] < 0.01
    forced = poiseuille.simulate(20, device="cpu", solver="dfsph", min_iterations=2)
    assert max(s["rms_error"] for s in forced["samples"]) < poiseuille.TOLERANCE, forced["samples"][-1]["rms_error"]
    assert forced["samples"][-1]["max_abs_vy"] < 0.01


def test_validation_numerics_are_checked():
    with pytest.raises(ValueError, match="numerics"):
        hydrostatic.run(level=0, device="cpu", numerics={"solverr": "dfsph"})
    with pytest.raises(ValueError, match="numerics"):
        dam_break.run(level=0, device="cpu", numerics="dfsph")
    from warpsph.validation._common import figure_name, numerics_tag

    assert numerics_tag({}) == "" and numerics_tag({"solver": "dfsph"}) == "[dfsph]"
    assert numerics_tag({"cfl": 0.6, "solver": "dfsph", "alpha": 0.0}) == "[dfsph,alpha=0.0,cfl=0.6]"
    assert figure_name("x", {}) == "x.png" and figure_name("x", {"solver": "dfsph", "cfl": 0.6}) == "x_dfsph_cfl-0.6.png"


def test_every_case_refuses_levels_outside_0_to_max_level():
    """Poiseuille took any level >= 0 (level 4 is 320 across: hours), unlike the other cases' 0..MAX_LEVEL."""
    from warpsph.validation import MAX_LEVEL, poiseuille

    for case in (dam_break, hydrostatic, kleefsman, koshizuka, poiseuille):
        for level in (-1, MAX_LEVEL + 1, True):
            with pytest.raises(ValueError, match=rf"level must be an integer in \[0, {MAX_LEVEL}\]"):
                case.run(level=level, device="cpu")


def test_time_shift_and_error_helpers():
    from warpsph.validation._common import best_time_shift, mean_relative_error

    t = np.linspace(0.0, 3.0, 301)
    v = 1.0 + t ** 2
    t_exp = np.array([1.0, 1.5, 2.0, 2.5])
    s, err = best_time_shift(t, v, t_exp, 1.0 + (t_exp - 0.2) ** 2, max_shift=0.5, step=0.01)
    assert s == pytest.approx(0.2, abs=1e-9) and err < 1e-3
    assert mean_relative_error([1.1, 1.8], [1.0, 2.0]) == pytest.approx(0.1)


def test_time_shift_never_reads_past_the_end_of_the_run():
    """A run that lags the experiment by 0.3 needs a negative delay, which reads the run after t_exp. A run that
    ends at the last measured time is not tried at such delays (read there as frozen at its last sample, it would
    give the search a biased error: 1.45 % for an exact copy 0.3 late), and a run that goes on finds 0."""
    from warpsph.validation._common import best_time_shift

    t_exp = np.linspace(0.5, 3.0, 11)
    exact = lambda t: 1.0 + t ** 2
    short = np.linspace(0.0, 3.0, 301)  # ends at the last measured time
    s, err = best_time_shift(short, exact(short - 0.3), t_exp, exact(t_exp), max_shift=0.6, step=0.01)
    assert s == pytest.approx(0.0, abs=1e-9)  # no in-range delay improves on no shift
    assert err == pytest.approx(np.mean(np.abs(exact(t_exp - 0.3) - exact(t_exp)) / exact(t_exp)))
    s, err = best_time_shift(short[:101], exact(short[:101]), t_exp, exact(t_exp), max_shift=0.6, step=0.01)
    assert np.isnan(s) and np.isnan(err)  # ends at 1.0 < 3.0 - 0.6: no delay reads inside the run, not even 0
    s, err = best_time_shift(short[:261], exact(short[:261]), t_exp, exact(t_exp), max_shift=0.6, step=0.01)
    assert s == pytest.approx(0.4, abs=1e-9)  # ends at 2.6: only delays >= 0.4 are allowed, the smallest is best
    long = np.linspace(0.0, 3.6, 361)  # runs MAX_SHIFT past it
    s, err = best_time_shift(long, exact(long - 0.3), t_exp, exact(t_exp), max_shift=0.6, step=0.01)
    assert s == pytest.approx(-0.3, abs=1e-9) and err < 1e-12


def test_kleefsman_trace_measures():
    T = np.linspace(0.0, 8.0, 801)
    P = np.where(T < 1.5, 0.0, np.where(T < 2.0, 2.0 * (T - 1.5) * 2, 0.6))
    assert kleefsman.impact_time(T, P) == pytest.approx(1.55, abs=1e-9)
    assert kleefsman.plateau(T, P) == pytest.approx(0.6)
    assert np.isnan(kleefsman.impact_time(T, np.zeros_like(T)))


def test_kleefsman_levels_report_self_convergence(monkeypatch):
    """With level >= 1 the case runs every coarser level too and reports each one's impact time and plateau against
    the finest run's (the simulation replaced by step traces: impact at T = 2.0 / 1.8, plateaus 0.5 / 0.6)."""
    from types import SimpleNamespace

    def fake_simulate(level, device=None, **numerics):
        T = np.linspace(0.0, kleefsman.T_END, 301)
        arrival, level_p = ((2.0, 0.5), (1.8, 0.6))[level]
        P = np.where(T < arrival, 0.0, level_p)
        model = SimpleNamespace(device="cpu", boundary_count=0, support_radius=0.1)
        sim = SimpleNamespace(fluid_count=100 * (level + 1), model=model, substeps=10, clamped_count=0,
                              solver_iterations=lambda: None)
        return sim, kleefsman.H / kleefsman.DIVISIONS[level], T, np.stack([P, P], axis=1), 1.0

    monkeypatch.setattr(kleefsman, "simulate", fake_simulate)
    res = by_case([r for r in kleefsman.run(level=1) if r.spacing == kleefsman.H / 10])
    t0 = res["kleefsman_P1_impact"].details["impact_T_sim"]
    t1 = res["kleefsman_P1_impact_selfconvergence"].details["value_finest"]
    assert 1.98 <= t0 <= 2.0 and 1.78 <= t1 <= 1.8  # the step, sampled every 0.02 T, interpolated
    assert res["kleefsman_P1_impact_selfconvergence"].value == pytest.approx(abs(t0 - t1) / t1)
    assert res["kleefsman_P3_plateau_selfconvergence"].value == pytest.approx(abs(0.5 - 0.6) / 0.6, rel=0.05)
    assert not res["kleefsman_P1_impact_selfconvergence"].passed  # 11 % > 5 %


def test_kleefsman_scene_builds_with_sensors_dry():
    sim = kleefsman.make_scene(kleefsman.H / 10).build(device="cpu")
    assert sim.fluid_count == 22 * 10 * 18
    # the column the case reports: whole spacings, so 1.21 x 0.55 x 0.99 m, 2.5 % less water than the benchmark's
    column, shortfall = kleefsman.simulated_column(kleefsman.H / 10)
    np.testing.assert_allclose(column, (22 * 0.055, 0.55, 18 * 0.055), rtol=1e-12)
    assert shortfall == pytest.approx(1.0 - 22 * 10 * 18 * 0.055**3 / (1.228 * 0.55 * 1.0), rel=1e-9)
    p = sim.probe_pressure(np.array(list(kleefsman.SENSORS.values())))
    assert np.all(np.isnan(p))  # the water has not arrived at the box


# ---- registry and command line ----------------------------------------------------------------------------------
def test_registry_reports_missing_module(monkeypatch):
    monkeypatch.setitem(CASES, "ghost", ("warpsph.validation.ghost_case", "a case whose module is not there"))
    with pytest.raises(CaseUnavailable, match="warpsph.validation.ghost_case"):
        load_case("ghost")
    with pytest.raises(ValueError, match="unknown validation case"):
        load_case("nonsense")
    assert "poiseuille" in CASES


def _fake_case(monkeypatch, passed: bool):
    from warpsph.validation.report import CaseResult

    mod = types.ModuleType("fake_validation_case")

    def run(level=0, device=None, out_dir=None):
        return [CaseResult(case="fake", metric="m", value=0.01 if passed else 0.5, tolerance=0.05, definition="d",
                           spacing=0.01, particles=10, wall_time=0.1, device=str(device))]
    mod.run = run
    monkeypatch.setitem(sys.modules, "fake_validation_case", mod)
    monkeypatch.setitem(CASES, "fake", ("fake_validation_case", "fake"))


def test_cli_validate_writes_report(tmp_path, capsys, monkeypatch):
    _fake_case(monkeypatch, passed=True)
    assert cli.main(["validate", "fake", "--device", "cpu", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "report.md").is_file() and (tmp_path / "report.json").is_file()
    assert "1/1 within tolerance" in capsys.readouterr().out
    _fake_case(monkeypatch, passed=False)
    assert cli.main(["validate", "fake", "--device", "cpu", "--out", str(tmp_path)]) == 1
    assert "FAIL" in capsys.readouterr().out


def test_cli_validate_numerics(tmp_path, capsys, monkeypatch):
    """--numerics reaches the case's run(numerics=...); a case without that keyword, unknown keywords and numerics a
    case cannot take (DFSPH with continuity density) are usage errors (exit code 2) when named."""
    import json

    from warpsph.validation.report import CaseResult

    seen = {}
    mod = types.ModuleType("fake_numerics_case")

    def run(level=0, device=None, out_dir=None, numerics=None):
        seen["numerics"] = numerics
        return [CaseResult(case="fake[dfsph]", metric="m", value=0.01, tolerance=0.05, definition="d", spacing=0.01,
                           particles=10, wall_time=0.1, device=str(device), details={"numerics": numerics})]
    mod.run = run
    monkeypatch.setitem(sys.modules, "fake_numerics_case", mod)
    monkeypatch.setitem(CASES, "fakenum", ("fake_numerics_case", "fake"))
    assert cli.main(["validate", "fakenum", "--numerics", "solver=dfsph", "--numerics", "cfl=0.6", "--device", "cpu",
                     "--out", str(tmp_path)]) == 0
    assert seen["numerics"] == {"solver": "dfsph", "cfl": 0.6}
    assert json.loads((tmp_path / "report.json").read_text())[0]["case"] == "fake[dfsph]"
    capsys.readouterr()
    _fake_case(monkeypatch, passed=True)  # its run() takes no numerics
    assert cli.main(["validate", "fake", "--numerics", "solver=dfsph", "--out", str(tmp_path)]) == 2
    assert "takes no --numerics" in capsys.readouterr().err
    assert cli.main(["validate", "fakenum", "--numerics", "solverr=dfsph", "--out", str(tmp_path)]) == 2
    assert "unknown keyword" in capsys.readouterr().err
    assert cli.main(["validate", "hydrostatic", "--numerics", "solver=dfsph", "--numerics", "density=continuity",
                     "--device", "cpu", "--out", str(tmp_path)]) == 2
    assert "density must be 'summation' with solver='dfsph'" in capsys.readouterr().err


def test_cli_validate_all_cases_skips_what_numerics_do_not_fit(tmp_path, capsys, monkeypatch):
    """Without case names every registered case runs; one whose build rejects the numerics (ValueError) or whose run()
    takes none is skipped with a message, and the others are reported."""
    from warpsph.validation.report import CaseResult

    for name in list(CASES):
        monkeypatch.delitem(CASES, name)
    good, bad = types.ModuleType("fake_good_case"), types.ModuleType("fake_bad_case")

    def good_run(level=0, device=None, out_dir=None, numerics=None):
        return [CaseResult(case="good[dfsph]", metric="m", value=0.01, tolerance=0.05, definition="d",
                           spacing=0.01, particles=10, wall_time=0.1, device=str(device))]

    def bad_run(level=0, device=None, out_dir=None, numerics=None):
        raise ValueError("density must be 'summation' with solver='dfsph'")
    good.run, bad.run = good_run, bad_run
    for name, mod in (("good", good), ("bad", bad)):
        monkeypatch.setitem(sys.modules, mod.__name__, mod)
        monkeypatch.setitem(CASES, name, (mod.__name__, name))
    _fake_case(monkeypatch, passed=True)  # "fake": run() without numerics
    assert cli.main(["validate", "--numerics", "solver=dfsph", "--device", "cpu", "--out", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    assert "skipped: validate: bad[dfsph]: density must be" in captured.err and "takes no --numerics" in captured.err
    assert "1/1 within tolerance" in captured.out


def test_cli_validate_errors(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(CASES, "ghost", ("warpsph.validation.ghost_case", "missing"))
    assert cli.main(["validate", "ghost", "--out", str(tmp_path)]) == 2
    assert "not installed" in capsys.readouterr().err
    assert cli.main(["validate", "nonsense", "--out", str(tmp_path)]) == 2
    assert "unknown case" in capsys.readouterr().err
    assert cli.main(["validate", "hydrostatic", "--level", "7", "--out", str(tmp_path)]) == 2
    assert "--level" in capsys.readouterr().err


def test_figures_png_or_note(tmp_path, monkeypatch):
    import importlib.util

    from warpsph.validation._common import save_figure

    if importlib.util.find_spec("matplotlib") is not None:  # optional extra: warpsph[plot]
        path, note = save_figure(tmp_path, "x.png", lambda fig: fig.subplots(1, 1).plot([0, 1], [0, 1]))
        assert note is None and (tmp_path / "x.png").stat().st_size > 0
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # `import matplotlib` raises ImportError
    path, note = save_figure(tmp_path, "y.png", lambda fig: None)
    assert path is None and "matplotlib" in note and not (tmp_path / "y.png").exists()
    assert save_figure(None, "z.png", lambda fig: None) == (None, None)


def test_tools_validate_script_is_the_cli():
    import pathlib
    import subprocess

    root = pathlib.Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, str(root / "tools" / "validate.py"), "--help"], capture_output=True,
                         text=True, cwd=root, env={"PYTHONPATH": str(root), "PATH": ""})
    assert out.returncode == 0 and "--level" in out.stdout and "kleefsman" in out.stdout


def test_report_json_is_strict_json_for_a_diverged_case(tmp_path):
    """A diverged run (error inf, wall time nan) or an impact that never came (inf in details) is written with
    those numbers as null, not as Infinity / NaN, which strict JSON parsers (jq, JSON.parse) refuse."""
    import json

    from warpsph.validation.report import CaseResult, write_report

    r = CaseResult(case="diverged", metric="m", value=float("inf"), tolerance=0.05, definition="d", spacing=0.01,
                   particles=10, wall_time=float("nan"), device="cpu",
                   details={"impact": np.float64(np.inf), "series": np.array([1.0, np.nan]), "ok": (1, 2.5)})
    _, js = write_report([r], tmp_path)
    text = js.read_text()
    record = json.loads(text, parse_constant=lambda name: pytest.fail(f"non-strict JSON constant {name}"))[0]
    assert record["value"] is None and record["wall_time"] is None and record["passed"] is False
    assert record["details"] == {"impact": None, "series": [1.0, None], "ok": [1, 2.5]}
    assert "| diverged |" in (tmp_path / "report.md").read_text()


def test_report_links_its_figures_and_says_why_one_is_missing(tmp_path):
    """report.md's Figures section shows every figure written (linked relative to the report, once per file) and,
    for cases whose figure was not drawn, the reason the case recorded (matplotlib missing)."""
    from warpsph.validation.report import CaseResult, write_report

    png = tmp_path / "dam_break_2d.png"
    png.write_bytes(b"")
    common = dict(metric="m", value=0.01, tolerance=0.05, definition="d", spacing=0.01, particles=10, wall_time=1.0,
                  device="cpu")
    results = [CaseResult(case="dam_break_2d_front", figure=str(png), **common),
               CaseResult(case="dam_break_2d_height", figure=str(png), **common),
               CaseResult(case="hydrostatic_2d", details={"figure_note": "figure skipped: matplotlib is not "
                                                                         "installed (pip install warpsph[plot])"},
                          **common)]
    md, _ = write_report(results, tmp_path)
    text = md.read_text()
    assert "## Figures" in text and text.count("![dam_break_2d_front](dam_break_2d.png)") == 1
    assert "dam_break_2d_height](" not in text  # the same file is linked once
    assert "- hydrostatic_2d: figure skipped: matplotlib is not installed" in text
