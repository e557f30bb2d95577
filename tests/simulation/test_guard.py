"""The divergence guard (warpsph.diagnostics.guard) by direct injection: a NaN, a speed above the limit, an escaped
particle or a clamp written into the State is named in SimulationDiverged's message, quantity and details (each
check switched off makes its test fail); the speed limit follows the flow; clamping is a divergence by default."""

import math
import warnings

import numpy as np
import pytest

import warpsph as ws
from warpsph.diagnostics import guard

G = 9.81


def dam_break(device="cpu", **numerics):
    scene = ws.Scene(dim=2, spacing=0.01, gravity=(0.0, -G))
    scene.add_tank((0.0, 0.0), (0.3, 0.2))
    scene.add_fluid_block((0.0, 0.0), (0.1, 0.2))
    return scene.build(device=device, **numerics)


def _inject(sim, slot, position=None, velocity=None):
    """Writes a position (m) and/or velocity (m/s) into storage slot ``slot`` of the State; returns its id."""
    if position is not None:
        x = sim.state.positions.numpy()
        x[slot] = position
        sim.state.positions.assign(x)
    if velocity is not None:
        v = sim.state.velocities.numpy()
        v[slot] = velocity
        sim.state.velocities.assign(v)
    return int(sim.state.ids.numpy()[slot])


def _diverged(sim) -> ws.SimulationDiverged:
    with pytest.raises(ws.SimulationDiverged) as info:
        sim.check_divergence()
    return info.value


@pytest.mark.parametrize("where", ["velocity", "position"])
def test_a_nan_is_named_with_its_particle(where):
    sim = dam_break()
    sim.check_divergence()  # the built state passes
    pid = _inject(sim, 11, **{where: (math.nan, 0.0, 0.0)})
    error = _diverged(sim)
    assert error.quantity == "non-finite position or velocity"
    assert error.details["non-finite position or velocity"] == {"count": 1, "ids": [pid]}
    assert f"1 non-finite (id {pid} " in str(error)


@pytest.mark.parametrize("solver", ["wcsph", "dfsph"])
def test_a_position_that_turns_nan_in_a_step_is_named_not_hidden_by_the_clamp(device, solver):
    sim = dam_break(device, solver=solver)
    pid = _inject(sim, 11, position=(0.05, math.nan, 0.0))
    sim.substep()  # the safety clamp puts the NaN on a face of the tank; the particle must still read as non-finite
    slot = int(np.flatnonzero(sim.state.ids.numpy() == pid)[0])
    assert np.isfinite(sim.state.positions.numpy()[slot]).all()  # the neighbour scans see a position in the tank
    error = _diverged(sim)
    assert error.quantity == "non-finite position or velocity"
    assert pid in error.details["non-finite position or velocity"]["ids"]


def test_a_speed_above_the_limit_is_named_and_one_below_it_passes():
    sim = dam_break()
    limit = sim.speed_limit
    _inject(sim, 3, velocity=(0.0, -0.99 * limit, 0.0))
    sim.check_divergence()  # just below: no divergence
    pid = _inject(sim, 5, velocity=(1.5 * limit, 0.0, 0.0))
    error = _diverged(sim)
    assert error.quantity == "speed"
    speed = error.details["speed"]
    assert speed["count"] == 1 and speed["ids"] == [pid]
    assert speed["worst"] == pytest.approx(1.5 * limit, rel=1e-6) and speed["limit"] == pytest.approx(limit)
    assert f"limit {limit:.3g} m/s" in str(error)


def test_a_few_fast_particles_of_a_large_fluid_pass_but_more_or_one_above_the_ceiling_stop_it(device):
    scene = ws.Scene(dim=2, spacing=0.001, gravity=(0.0, -G))
    scene.add_tank((0.0, 0.0), (0.4, 0.25))
    scene.add_fluid_block((0.0, 0.0), (0.2, 0.1))
    sim = scene.build(device=device)
    allowance = ws.options.speed_allowance(sim.fluid_count)
    assert sim.fluid_count == 20000 and allowance == 2
    limit = sim.speed_limit
    for slot in range(allowance):  # as many as allowed, below the ceiling: an impact's few
        _inject(sim, 10 + slot, velocity=(0.95 * ws.options.SPEED_CEILING_FACTOR * limit, 0.0, 0.0))
    sim.check_divergence()
    pid = _inject(sim, 100, velocity=(0.0, 1.5 * limit, 0.0))  # one more
    error = _diverged(sim)
    speed = error.details["speed"]
    assert speed["count"] == allowance + 1 and speed["allowance"] == allowance
    ceiling = ws.options.SPEED_CEILING_FACTOR * limit
    assert f"({allowance} allowed, none above {ceiling:.3g} m/s)" in str(error)
    _inject(sim, 100, velocity=(0.0, 0.5 * limit, 0.0))
    _inject(sim, 10, velocity=(0.0, 0.0, 0.0))
    sim.check_divergence()
    pid = _inject(sim, 200, velocity=(0.0, -1.05 * ceiling, 0.0))  # within the count, above the ceiling
    speed = _diverged(sim).details["speed"]
    assert speed["ids"][0] == pid and speed["ceiling"] == pytest.approx(ceiling)


def test_an_escaped_particle_is_named_with_its_position():
    """The guard's domain is the tank grown by h + dx (the walls' thickness): a particle 0.5 m beyond the right wall
    has left it, one on the wall's outer layer has not."""
    sim = dam_break()
    pad = sim.model.support_radius + sim.model.spacing
    _inject(sim, 20, position=(0.3 + 0.9 * pad, 0.1, 0.0))
    sim.check_divergence()
    pid = _inject(sim, 21, position=(0.8, 0.1, 0.0))
    error = _diverged(sim)
    assert error.quantity == "position outside the domain"
    escaped = error.details["position outside the domain"]
    assert escaped["count"] == 1 and escaped["ids"] == [pid]
    np.testing.assert_allclose(escaped["positions"][0], (0.8, 0.1), rtol=1e-6)


def test_all_three_particle_checks_report_together():
    """One particle of each kind: the message names the three quantities, the first is the non-finite one, and the
    details hold each with its own particle."""
    sim = dam_break()
    ids = (_inject(sim, 1, velocity=(math.nan, 0.0, 0.0)), _inject(sim, 2, velocity=(0.0, 3 * sim.speed_limit, 0.0)),
           _inject(sim, 3, position=(-1.0, 0.1, 0.0)))
    error = _diverged(sim)
    assert error.quantity == "non-finite position or velocity"
    for name, pid in zip(("non-finite position or velocity", "speed", "position outside the domain"), ids):
        assert name in str(error) and error.details[name]["ids"] == [pid]


def test_a_clamped_particle_is_a_divergence_by_default_and_counted_on_request():
    """A particle thrown at the floor at 100 m/s with the wall impact term off: the safety clamp puts it back, which
    the guard reports as a divergence naming the count; with clamp_policy="count" the run goes on and counts it."""
    for policy in ("diverge", "count"):
        sim = dam_break(wall_impact_pressure=False, clamp_policy=policy, reorder_every=0)
        sim.speed_limit = 1e3  # m/s: so that it is the clamp, not the speed, that the guard sees
        pos = sim.state.positions.numpy()
        corner = int(np.argmin(pos[:, 0] + pos[:, 1]))
        _inject(sim, corner, velocity=(0.0, -100.0, 0.0))
        if policy == "diverge":
            with pytest.raises(ws.SimulationDiverged) as info:
                sim.advance(2e-4)
            assert info.value.quantity == "clamped into the tank"
            assert info.value.details["clamped into the tank"]["count"] == sim.clamped_count >= 1
            assert "clamp_policy='count'" in str(info.value)
        else:
            sim.advance(2e-4)
            assert sim.clamped_count >= 1


def test_the_speed_limit_follows_the_flow():
    """4 x the largest speed the set-up gives a particle: the fall from the fluid's top to the tank's floor (a column
    standing on the floor: sqrt(2 g H), which is also c0 / 10), a block held above the floor (its top's height), a
    block thrown faster than it can fall; a c0 given larger than that sets it; gravity that no floor stops (no tank,
    a periodic axis) makes it grow by 4 |g| per second."""
    sim = dam_break()
    assert sim.speed_limit == pytest.approx(4.0 * math.sqrt(2 * G * 0.2), rel=1e-6) and sim.speed_growth == 0.0

    raised = ws.Scene(dim=2, spacing=0.01)
    raised.add_tank((0.0, 0.0), (0.3, 0.5))
    raised.add_fluid_block((0.1, 0.3), (0.2, 0.4), velocity=(0.0, -1.0))
    expected = math.hypot(1.0, math.sqrt(2 * G * 0.395))  # its top particle (0.395 m) falls to the floor at 1 m/s
    assert raised.build(device="cpu").speed_limit == pytest.approx(4.0 * expected, rel=1e-5)
    assert raised.build(device="cpu", c0=100.0).speed_limit == pytest.approx(40.0, rel=1e-6)

    free = ws.Scene(dim=2, spacing=0.01)
    free.add_fluid_block((0.0, 0.0), (0.1, 0.1))
    sim = free.build(device="cpu")
    assert sim.speed_growth == pytest.approx(4.0 * G)
    sim.advance(0.05)  # falling freely: 0.5 m/s after 0.05 s, within the growing limit
    channel = ws.Scene(dim=2, spacing=0.01, gravity=(2.0, -G), periodic=("x",))
    channel.add_tank((0.0, 0.0), (0.1, 0.1))
    channel.add_fluid_block((0.0, 0.0), (0.1, 0.05))
    assert channel.build(device="cpu").speed_growth == pytest.approx(8.0)


def test_a_too_large_cfl_is_refused_or_stops_at_its_first_clamp():
    """DFSPH at cfl = 10 with the force criterion relaxed (force_factor = 1) runs this dam break to its end only with
    the safety clamp moving particles back into the tank. The build refuses the factors; with allow_unstable the run
    stops at the first clamp; counting the clamps (clamp_policy="count") lets it run to the end."""
    unstable = {"solver": "dfsph", "cfl": 10.0, "force_factor": 1.0}
    with pytest.raises(ValueError, match=r"cfl must lie in \[1e-09, 2\] with solver='dfsph'"):
        dam_break(**unstable)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        sim = dam_break(**unstable, allow_unstable=True)
        counted = dam_break(**unstable, allow_unstable=True, clamp_policy="count")
    with pytest.raises(ws.SimulationDiverged) as info:
        sim.run(duration=1.0, fps=30, progress=False)
    assert info.value.quantity == "clamped into the tank"
    summary = counted.run(duration=1.0, fps=30, progress=False)
    assert summary["clamped"] > 0 and counted.time == pytest.approx(1.0)


def test_guard_kernel_flags_are_distinct_bits():
    bits = list(guard.QUANTITY_NAMES)
    assert all(b & (b - 1) == 0 for b in bits) and len(set(bits)) == len(bits)


def test_clamps_up_to_the_allowance_are_counted_then_diverge():
    """Under clamp_policy="diverge" a run tolerates CLAMP_ALLOWANCE (0.1 %, floored) of its fluid particles clamped
    since the start: 2400 particles tolerate 2 and diverge at the third; below 1000 particles the first diverges."""
    from warpsph.options import CLAMP_ALLOWANCE, clamp_allowance

    assert CLAMP_ALLOWANCE == 1.0e-3
    assert (clamp_allowance(999), clamp_allowance(1000), clamp_allowance(2400)) == (0, 1, 2)
    scene = ws.Scene(dim=2, spacing=0.005, gravity=(0.0, -G))
    scene.add_tank((0.0, 0.0), (0.4, 0.3))
    scene.add_fluid_block((0.0, 0.0), (0.3, 0.2))
    sim = scene.build(device="cpu")
    assert sim.fluid_count == 2400
    sim.solver.clamp_count.assign(np.array([2], dtype=np.int32))
    sim.check_divergence()
    sim.solver.clamp_count.assign(np.array([3], dtype=np.int32))
    error = _diverged(sim)
    assert error.quantity == "clamped into the tank" and "more than the 2 allowed" in str(error)


def test_an_open_floor_keeps_the_speed_limit_of_the_tank():
    """Fluid leaving through an open side is removed at its face, so an open floor bounds the fall as a closed one
    does: the speed limit is that of the closed tank, not of the open side's far-reaching removal region."""
    limits = []
    for sides in ((), ("y-",)):
        scene = ws.Scene(dim=2, spacing=0.01, gravity=(0.0, -G))
        scene.add_tank((0.0, 0.0), (0.3, 0.2), open_sides=sides)
        scene.add_fluid_block((0.0, 0.05), (0.1, 0.15))
        limits.append(scene.build(device="cpu").speed_limit)
    assert limits[1] == pytest.approx(limits[0], rel=1e-6)
    assert limits[0] == pytest.approx(4.0 * math.sqrt(2 * G * 0.145), rel=1e-4)  # top particle 0.145 m to the floor


def test_a_runs_peak_speeds_are_the_guards_largest_speeds_of_each_frame(device):
    scene = ws.Scene(dim=2, spacing=0.01, gravity=(0.0, -G))
    scene.add_tank((0.0, 0.0), (0.3, 0.2))
    scene.add_fluid_block((0.0, 0.0), (0.1, 0.2))
    sim = scene.build(device=device)
    frame_end_speeds = []

    def on_frame(s, frame):
        if frame > 0:
            frame_end_speeds.append(float(np.linalg.norm(s.velocities(), axis=1).max()))

    summary = sim.run(0.1, fps=50, progress=False, on_frame=on_frame)
    peaks = summary["frame_peak_speeds"]
    assert len(peaks) == len(frame_end_speeds) == 5
    # the guard's last check of a frame reads the frame's end state; earlier batches may read more
    assert all(p >= s for p, s in zip(peaks, frame_end_speeds))
    # the column falls and spreads: each frame's peak is above the last frame's end speed, and well below the limit
    assert all(p > s for p, s in zip(peaks[1:], frame_end_speeds[:-1]))
    assert summary["peak_speed"] == max(peaks) < summary["speed_limit"] == sim.speed_limit
    assert summary["peak_speed"] > 0.5 * G * 0.1  # half the free fall's speed after 0.1 s
