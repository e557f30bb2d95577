"""Fuzz: random small 2D scenes and numerics, within the documented ranges and just outside them (seeded).

Each case draws a tank, a fluid block (at rest or thrown), sometimes an obstacle, gravity, and numerics inside
their ranges (docs/user_guide.md#numerics, #errors-and-limits), then with some probability one value just outside
its range. A case with a value outside must raise a ValueError naming that parameter; every other case must either
be refused by a ValueError naming one of its parameters (a support ratio inside [1, 6] can still be too small for
the gradient correction) or build and run a few hundredths of a second without SimulationDiverged, without a clamp
and with every particle inside the tank. Both solvers keep their default switches and the support ratio, which sets
a compile-time constant (the kernel's lattice normalisation), is drawn from four values, so the cases share a few
compiled configurations (each ratio of its own would compile a dozen kernel modules, about 10 s on a cold cache)."""

import math

import numpy as np
import pytest

import warpsph as ws
from warpsph.options import STABILITY_LIMITS

SEED = 20240611
CASES = 40
#: simulated time of a valid case's run, s
DURATION = 0.02
#: h / dx values drawn (each compiles the solvers' kernels once: the ratio fixes the kernel's normalisation)
SUPPORT_RATIOS = (1.5, 2.0, 2.5, 3.0)


def _inside(rng, solver):
    """Numerics keywords drawn inside their ranges. support_ratio: one of SUPPORT_RATIOS, the ends and the middle of
    the stability map's range (1.5-3; the options accept [1, 6], but DFSPH's resting tank is not at rest from
    h/dx = 4: 0.25 m/s after 0.02 s, clamps from 5)."""
    limits = STABILITY_LIMITS[solver]
    draws = {"cfl": rng.uniform(0.05, limits["cfl"]), "force_factor": rng.uniform(0.02, limits["force_factor"]),
             "viscous_factor": rng.uniform(0.02, limits["viscous_factor"]), "alpha": rng.uniform(0.02, 0.5),
             "support_ratio": SUPPORT_RATIOS[rng.integers(len(SUPPORT_RATIOS))], "max_dt": 10 ** rng.uniform(-4, -2)}
    keep = rng.random(len(draws)) < 0.5  # leave about half at their defaults
    return {k: float(v) for (k, v), on in zip(draws.items(), keep) if on}


def _outside(rng, solver):
    """(keyword, value) just outside its documented range, or a value of the wrong kind."""
    limits = STABILITY_LIMITS[solver]
    choices = [
        ("cfl", limits["cfl"] * rng.uniform(1.01, 1.5)), ("cfl", 0.0), ("cfl", -rng.uniform(0.01, 1.0)),
        ("force_factor", limits["force_factor"] * rng.uniform(1.01, 2.0)),
        ("viscous_factor", limits["viscous_factor"] * rng.uniform(1.01, 2.0)),
        ("alpha", -rng.uniform(1e-3, 0.1)), ("support_ratio", rng.uniform(0.5, 0.99)),
        ("support_ratio", rng.uniform(6.01, 8.0)), ("max_dt", rng.uniform(1e-12, 9e-10)), ("max_dt", 0.0),
        ("c0", 0.0), ("c0", 1e30), ("neighbour_skin", rng.uniform(1.01, 1.5)), ("max_particles", 0),
        ("clamp_policy", "sometimes"), ("cfl", "0.5"), ("reorder_every", -1),
    ]
    if solver == "wcsph":
        choices.append(("density_diffusion", rng.uniform(1.01, 1.5)))
    name, value = choices[rng.integers(len(choices))]
    return name, (float(value) if isinstance(value, (float, np.floating)) else value)


def draw_case(rng):
    """(scene arguments, numerics keywords, the parameter expected to be refused or None)."""
    solver = ("wcsph", "dfsph")[rng.integers(2)]
    dx = (0.01, 0.02)[rng.integers(2)]
    width, height = rng.uniform(0.15, 0.3), rng.uniform(0.15, 0.3)
    bw, bh = rng.uniform(3 * dx, 0.4 * width), rng.uniform(3 * dx, 0.5 * height)
    x0 = rng.uniform(0.0, width - bw)
    lift = rng.uniform(0.0, height - bh) if rng.random() < 0.3 else 0.0
    speed = rng.uniform(0.0, 1.0) if rng.random() < 0.4 else 0.0
    angle = rng.uniform(0.0, 2 * math.pi)
    g = rng.uniform(0.0, 15.0) if rng.random() < 0.9 else 0.0
    scene = {"spacing": dx, "gravity": (0.0, -g), "kinematic_viscosity": 10 ** rng.uniform(-6, -4),
             "tank": ((0.0, 0.0), (width, height)), "block": ((x0, lift), (x0 + bw, lift + bh)),
             "velocity": (speed * math.cos(angle), speed * math.sin(angle)), "obstacle": None}
    if rng.random() < 0.3 and x0 + bw < width - 4 * dx:  # a box on the floor beside the block
        ox = rng.uniform(x0 + bw + dx, width - 3 * dx)
        scene["obstacle"] = ((ox, 0.0), (min(ox + rng.uniform(2 * dx, 5 * dx), width), rng.uniform(2 * dx, 5 * dx)))
    numerics = {"solver": solver, **_inside(rng, solver)}
    if g == 0.0 and speed == 0.0:
        numerics["c0"] = 10.0  # nothing to infer it from (tested as an error elsewhere)
    refused = None
    if rng.random() < 0.4:
        refused, value = _outside(rng, solver)
        numerics[refused] = value
    elif rng.random() < 0.1:
        refused = "velocity of fluid block 0"
        scene["velocity"] = (1e30, 0.0)
    return scene, numerics, refused


def build(scene, numerics):
    s = ws.Scene(dim=2, spacing=scene["spacing"], gravity=scene["gravity"],
                 kinematic_viscosity=scene["kinematic_viscosity"])
    s.add_tank(*scene["tank"])
    s.add_fluid_block(*scene["block"], velocity=scene["velocity"])
    if scene["obstacle"] is not None:
        s.add_obstacle_box(*scene["obstacle"])
    numerics = dict(numerics)
    return s.build(device="cpu", solver=numerics.pop("solver"), **numerics)


#: the names a refusal of the scene itself may give
SCENE_PARAMETERS = ("spacing", "gravity", "kinematic_viscosity", "velocity", "lower", "upper")


def _cases():
    rng = np.random.default_rng(SEED)
    return [draw_case(rng) for _ in range(CASES)]


@pytest.mark.parametrize("scene, numerics, refused", _cases(), ids=[f"case{k}" for k in range(CASES)])
def test_random_scene(scene, numerics, refused):
    if refused is not None:
        with pytest.raises(ValueError) as info:
            build(scene, numerics)
        assert refused in str(info.value), (refused, str(info.value))
        return
    try:
        sim = build(scene, numerics)
    except ValueError as error:  # refused for a combination: it must say which parameter
        assert any(name in str(error) for name in (*numerics, *SCENE_PARAMETERS)), str(error)
        return
    sim.advance(DURATION)  # SimulationDiverged (a clamp included) fails the case
    assert sim.clamped_count == 0
    x = sim.positions()
    lo, hi = np.array(scene["tank"][0]), np.array(scene["tank"][1])
    assert np.all(np.isfinite(x)) and np.all((x >= lo) & (x <= hi)), (x.min(0), x.max(0))
