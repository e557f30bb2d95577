"""Divergence guard: a cheap on-device check of the particle state, read by the host once per batch of substeps.

Per particle (``check_particles``): a non-finite position or velocity (or density: the mark WCSPH's continuity drift
leaves on a particle whose position the safety clamp put back from NaN), a speed above SPEED_CEILING_FACTOR times the
limit, a position outside the tank grown by its walls; per check, more particles above the limit than the allowance
(``options.SPEED_ALLOWANCE`` of the fluid: an impact may throw a few particles beyond it in a sound run). Per run: a
neighbour list that overflowed (``check_neighbour_overflow``) and, with ``Numerics.clamp_policy="diverge"``, a
particle the safety clamp had to move back into the tank (``check_clamps``).
The host reads one word of flags; only when one is set does it copy the particles back to say which ones failed
(``describe_failures``).

The speed limit tracks the flow (``speed_limit``): ``SPEED_LIMIT_FACTOR`` times the largest speed the set-up can
give a particle, max(c0 / SPEED_OF_SOUND_FACTOR (the speed c0 was chosen for), sqrt(v0^2 + 2 |g| (top - floor))
(the fastest start plus the fall from the fluid's top to the tank's floor), the moving solids' largest speed), plus
``SPEED_LIMIT_FACTOR`` |g_free| t where gravity is not stopped by a floor (no tank; components along periodic axes).
``check_domain`` is the check of the particles' positions against the tank (at build, on load, before a run's first
frame).
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from .. import options
from ..options import SPEED_OF_SOUND_FACTOR

NON_FINITE = 1
RUNAWAY_SPEED = 2
ESCAPED = 4
NEIGHBOUR_OVERFLOW = 8
CLAMPED = 16

QUANTITY_NAMES = {NON_FINITE: "non-finite position or velocity", RUNAWAY_SPEED: "speed",
                  ESCAPED: "position outside the domain",
                  NEIGHBOUR_OVERFLOW: "neighbour list overflow (more neighbours than Numerics.neighbour_capacity)",
                  CLAMPED: "clamped into the tank"}

#: the speed limit over the largest speed the set-up can give a particle: the stability map's stable runs peak at
#: 3.2x it (2D colliding columns, the splash of their head-on impact), dam breaks and dropped columns at 1.0-2.3x,
#: its diverged runs up to 16x (docs/user_guide.md#errors-and-limits)
SPEED_LIMIT_FACTOR = 4.0
#: particles listed by a guard's or domain check's message
LISTED = 5


@wp.kernel
def check_neighbour_overflow(
    overflow: wp.array(dtype=wp.int32),  # (1,), NeighbourList.overflow: 0, or the largest count that did not fit
    flags: wp.array(dtype=wp.int32),  # (1,), bitwise OR of the failures found
):
    if overflow[0] > 0:
        wp.atomic_or(flags, 0, NEIGHBOUR_OVERFLOW)


@wp.kernel
def check_clamps(
    clamp_count: wp.array(dtype=wp.int32),  # (1,), Solver.clamp_count: particles the safety clamp moved so far
    allowance: int,  # clamps tolerated since the start (options.CLAMP_ALLOWANCE of the fluid particles)
    flags: wp.array(dtype=wp.int32),  # (1,), bitwise OR of the failures found
):
    if clamp_count[0] > allowance:
        wp.atomic_or(flags, 0, CLAMPED)


@wp.kernel
def check_particles(
    positions: wp.array(dtype=wp.vec3),  # m, (N,)
    velocities: wp.array(dtype=wp.vec3),  # m/s, (N,)
    densities: wp.array(dtype=wp.float32),  # kg/m^3, (N,)
    speed_limit: float,  # m/s, at t = 0
    speed_growth: float,  # m/s^2: the limit rises by this times the simulated time (gravity with no floor)
    ceiling_factor: float,  # the speed ceiling over the limit (options.SPEED_CEILING_FACTOR)
    time: wp.array(dtype=wp.float64),  # (1,), s, the clock's time
    domain_lower: wp.vec3,  # m (the tank's interior grown by the wall thickness)
    domain_upper: wp.vec3,  # m
    check_domain: int,
    flags: wp.array(dtype=wp.int32),  # (1,), bitwise OR of the failures found
    worst_speed: wp.array(dtype=wp.float32),  # (1,), m/s, atomic max
    fast_count: wp.array(dtype=wp.int32),  # (1,), particles above the limit (atomic add)
):
    i = wp.tid()
    x = positions[i]
    v = velocities[i]
    s = wp.length(v)
    if not (wp.isfinite(x) and wp.isfinite(v) and wp.isfinite(densities[i])):
        wp.atomic_or(flags, 0, NON_FINITE)
        return
    wp.atomic_max(worst_speed, 0, s)
    limit = speed_limit + speed_growth * float(time[0])
    if s > limit:
        wp.atomic_add(fast_count, 0, 1)
        if s > ceiling_factor * limit:
            wp.atomic_or(flags, 0, RUNAWAY_SPEED)
    if check_domain != 0:
        for a in range(3):
            if x[a] < domain_lower[a] or x[a] > domain_upper[a]:
                wp.atomic_or(flags, 0, ESCAPED)


@wp.kernel
def check_fast_count(
    fast_count: wp.array(dtype=wp.int32),  # (1,), particles above the speed limit at this check
    allowance: int,  # particles tolerated above it (options.SPEED_ALLOWANCE of the fluid particles)
    flags: wp.array(dtype=wp.int32),  # (1,), bitwise OR of the failures found
):
    if fast_count[0] > allowance:
        wp.atomic_or(flags, 0, RUNAWAY_SPEED)


@wp.kernel
def keep_peak_speed(
    worst_speed: wp.array(dtype=wp.float32),  # (1,), m/s, the largest speed of this check
    peak_speed: wp.array(dtype=wp.float32),  # (1,), m/s, the largest speed of the checks since it was zeroed
):
    peak_speed[0] = wp.max(peak_speed[0], worst_speed[0])


def launch_particle_checks(model, positions, velocities, densities, count: int, speed_limit: float,
                           speed_growth: float, time, neighbours, flags, worst_speed, fast_count, allowance=None,
                           peak_speed=None):
    """The guard's checks of ``count`` particles (``check_particles``: finite positions, velocities and densities,
    inside the tank grown by h + dx, no faster than SPEED_CEILING_FACTOR times the speed limit at ``time``, and,
    where ``allowance`` is given, at most that many above the limit) and of the neighbour list's overflow
    (``neighbours``: a ``NeighbourList`` or None), OR-ed into ``flags``, with the largest speed into ``worst_speed``
    and the count above the limit into ``fast_count`` (all three zeroed here) and, if given, into the running maximum
    ``peak_speed`` (not zeroed). A caller that passes no ``allowance`` compares ``fast_count`` itself (over all
    ranks). Returns the box checked ((lower, upper) wp.vec3 in m, or None without a tank)."""
    m = model
    flags.zero_()
    worst_speed.zero_()
    fast_count.zero_()
    box = None
    lo = hi = wp.vec3(0.0)
    if m.domain_lower is not None:
        pad = m.support_radius + m.spacing
        lo = wp.vec3(*[m.domain_lower[a] - (pad if a < m.dim else 1.0) for a in range(3)])
        hi = wp.vec3(*[m.domain_upper[a] + (pad if a < m.dim else 1.0) for a in range(3)])
        box = (lo, hi)
    wp.launch(check_particles, dim=count, device=m.device,
              inputs=[positions, velocities, densities, float(speed_limit), float(speed_growth),
                      float(options.SPEED_CEILING_FACTOR), time, lo, hi, int(box is not None), flags, worst_speed,
                      fast_count])
    if allowance is not None:
        wp.launch(check_fast_count, dim=1, device=m.device, inputs=[fast_count, int(allowance), flags])
    if peak_speed is not None:
        wp.launch(keep_peak_speed, dim=1, device=m.device, inputs=[worst_speed, peak_speed])
    if neighbours is not None:
        wp.launch(check_neighbour_overflow, dim=1, device=m.device, inputs=[neighbours.overflow, flags])
    return box


@wp.kernel
def count_outside(
    positions: wp.array(dtype=wp.vec3),  # m, (N,)
    lower: wp.vec3,  # m, the tank's interior
    upper: wp.vec3,  # m
    dim: int,
    count: wp.array(dtype=wp.int32),  # (1,), particles with a non-finite position or one outside [lower, upper]
):
    i = wp.tid()
    x = positions[i]
    outside = not wp.isfinite(x)
    for a in range(dim):
        if not (x[a] >= lower[a] and x[a] <= upper[a]):
            outside = True
    if outside:
        wp.atomic_add(count, 0, 1)


@wp.kernel
def extent_and_speed(
    positions: wp.array(dtype=wp.vec3),  # m, (N,)
    velocities: wp.array(dtype=wp.vec3),  # m/s, (N,)
    up: wp.vec3,  # unit vector against gravity
    out: wp.array(dtype=wp.float32),  # (3,): max x.up, -min x.up (m), max |v| (m/s); atomic max
):
    i = wp.tid()
    h = wp.dot(positions[i], up)
    wp.atomic_max(out, 0, h)
    wp.atomic_max(out, 1, -h)
    wp.atomic_max(out, 2, wp.length(velocities[i]))


@wp.kernel
def count_inside_boxes(
    positions: wp.array(dtype=wp.vec3),  # m, (N,)
    box_lower: wp.array(dtype=wp.vec3),  # m, (M,): the obstacles' lower corners
    box_upper: wp.array(dtype=wp.vec3),  # m, (M,)
    dim: int,
    count: wp.array(dtype=wp.int32),  # (1,), fluid particles strictly inside some obstacle box (atomic add)
):
    """Counts the fluid particles that have crossed an obstacle's surface (strictly inside its box on the first
    ``dim`` axes): the wall particles should keep the fluid about dx/2 outside it, so any is a boundary failure
    (``Simulation.obstacle_penetrations``). The tank's own equivalent is the counted safety clamp."""
    i = wp.tid()
    x = positions[i]
    for b in range(box_lower.shape[0]):
        lo = box_lower[b]
        hi = box_upper[b]
        inside = x[0] > lo[0] and x[0] < hi[0] and x[1] > lo[1] and x[1] < hi[1]
        if dim == 3:
            inside = inside and x[2] > lo[2] and x[2] < hi[2]
        if inside:
            wp.atomic_add(count, 0, 1)
            return


# ---- the speed limit --------------------------------------------------------------------------------------------
def _moving_solid_speed(scene) -> float:
    """The largest speed (m/s) of the scene's moving solids, where their motion says (a ``max_speed(lower, upper)``
    method of the solid's ``motion``); 0 for static solids."""
    if scene is None:
        return 0.0
    speed = 0.0
    solids = ([scene.tank] if getattr(scene, "tank", None) is not None else []) + list(getattr(scene, "obstacles", []))
    for solid in solids:
        motion = getattr(solid, "motion", None)
        max_speed = getattr(motion, "max_speed", None)
        if callable(max_speed):
            speed = max(speed, float(max_speed(solid.lower, solid.upper)))
    return speed


def speed_limit(model, state, scene=None) -> tuple[float, float, float]:
    """(limit at t = 0 in m/s, its growth in m/s^2, the reference speed in m/s) of the guard for ``model`` starting
    from ``state`` (see the module docstring). Reads three numbers back from the device."""
    g = np.array(model.coefficients.gravity.numpy()[0], np.float64)
    periodic = list(model.config.periodic_axes)
    g_periodic = np.zeros(3)
    g_periodic[periodic] = g[periodic]
    g_bounded = g - g_periodic
    gn = float(np.linalg.norm(g_bounded))
    up = -g_bounded / gn if gn > 0.0 else np.array([0.0, 1.0, 0.0])
    out = wp.zeros(3, dtype=wp.float32, device=model.device)
    out.fill_(-math.inf)
    n = state.particle_count
    if n:
        wp.launch(extent_and_speed, dim=n, device=model.device,
                  inputs=[state.positions, state.velocities, wp.vec3(*up), out])
    top, minus_bottom, v0 = (float(v) for v in out.numpy())
    v0 = max(v0, 0.0) if math.isfinite(v0) else 0.0
    free = float(np.linalg.norm(g_periodic))
    fall = 0.0
    if gn > 0.0 and n and math.isfinite(top):
        if model.domain_lower is not None:  # the floor: the tank's lowest corner along gravity
            lo, hi = np.array(model.domain_lower, np.float64), np.array(model.domain_upper, np.float64)
            if scene is not None and getattr(scene, "open_sides", ()) and scene.tank is not None:
                # an open side's domain reaches far beyond the tank, but fluid is removed at the open face
                d = len(scene.tank.lower)
                lo[:d] = np.maximum(lo[:d], np.asarray(scene.tank.lower, np.float64))
                hi[:d] = np.minimum(hi[:d], np.asarray(scene.tank.upper, np.float64))
            corners = np.array(np.meshgrid(*[[lo[a], hi[a]] for a in range(3)], indexing="ij")).reshape(3, -1).T
            floor = float(np.min(corners @ up))
        else:  # no floor: the fluid's own height now, and the fall's speed grows with time
            floor = -minus_bottom
            free = math.hypot(free, gn)
        fall = math.sqrt(2.0 * gn * max(top - floor, 0.0))
    reference = max(model.speed_of_sound / SPEED_OF_SOUND_FACTOR, math.hypot(v0, fall), _moving_solid_speed(scene))
    return SPEED_LIMIT_FACTOR * reference, SPEED_LIMIT_FACTOR * free, reference


# ---- what failed ------------------------------------------------------------------------------------------------
def _listing(ids: np.ndarray, positions: np.ndarray, picked: np.ndarray, dim: int) -> str:
    shown = ", ".join(f"id {int(ids[k])} at ({', '.join(f'{c:.4g}' for c in positions[k, :dim])})"
                      for k in picked[:LISTED])
    more = f" and {len(picked) - LISTED} more" if len(picked) > LISTED else ""
    return shown + more


def describe_failures(state, flags: int, limit: float, lower, upper, dim: int, allowance: int = 0) -> tuple[dict, str]:
    """(details, text) of the particles that failed the checks of ``flags``: by quantity their count, the first
    LISTED ids (permanent ``State.ids``) and positions (m), and for the speed the largest one, the limit and the
    ceiling (m/s) and the ``allowance`` (particles tolerated above the limit). Copies the State back to the host:
    only called once a check failed."""
    x = state.positions.numpy().astype(np.float64)
    v = state.velocities.numpy().astype(np.float64)
    ids = state.ids.numpy()
    finite = (np.all(np.isfinite(x), axis=1) & np.all(np.isfinite(v), axis=1)
              & np.isfinite(state.densities.numpy()))
    details, texts = {}, []
    if flags & NON_FINITE:
        bad = np.flatnonzero(~finite)
        details[QUANTITY_NAMES[NON_FINITE]] = {"count": len(bad), "ids": ids[bad[:LISTED]].tolist()}
        texts.append(f"{len(bad)} non-finite ({_listing(ids, x, bad, dim)})")
    speed = np.where(finite, np.linalg.norm(np.where(finite[:, None], v, 0.0), axis=1), 0.0)
    if flags & RUNAWAY_SPEED:
        fast = np.flatnonzero(speed > limit)
        fast = fast[np.argsort(-speed[fast], kind="stable")]
        ceiling = options.SPEED_CEILING_FACTOR * limit  # read now: a script may have changed it
        details[QUANTITY_NAMES[RUNAWAY_SPEED]] = {"count": len(fast), "ids": ids[fast[:LISTED]].tolist(),
                                                  "worst": float(speed.max()), "limit": float(limit),
                                                  "ceiling": float(ceiling), "allowance": int(allowance)}
        texts.append(f"{len(fast)} faster than {limit:.3g} m/s ({allowance} allowed, none above {ceiling:.3g} m/s), "
                     f"the fastest {speed.max():.3g} m/s ({_listing(ids, x, fast, dim)})")
    if flags & ESCAPED and lower is not None:
        lo, hi = np.asarray(lower, np.float64), np.asarray(upper, np.float64)
        out = np.flatnonzero(finite & np.any((x < lo) | (x > hi), axis=1))
        details[QUANTITY_NAMES[ESCAPED]] = {"count": len(out), "ids": ids[out[:LISTED]].tolist(),
                                            "positions": x[out[:LISTED], :dim].tolist()}
        texts.append(f"{len(out)} outside [{', '.join(f'{c:.4g}' for c in lo[:dim])}] - "
                     f"[{', '.join(f'{c:.4g}' for c in hi[:dim])}] m ({_listing(ids, x, out, dim)})")
    return details, "; ".join(texts)


def check_domain(state, lower, upper, dim: int, where: str) -> str | None:
    """None if every particle of ``state`` has a finite position inside the box [lower, upper] (m, wp.vec3: the
    tank's interior) on the first ``dim`` axes; else the text of an error naming how many do not, where (``where``:
    at build, in a checkpoint, ...), and the first LISTED ids and positions. One launch and one word read back when
    all is well."""
    n = state.particle_count
    if n == 0 or lower is None:
        return None
    count = wp.zeros(1, dtype=wp.int32, device=state.device)
    wp.launch(count_outside, dim=n, device=state.device, inputs=[state.positions, lower, upper, dim, count])
    outside = int(count.numpy()[0])
    if outside == 0:
        return None
    x = state.positions.numpy().astype(np.float64)
    ids = state.ids.numpy()
    lo, hi = np.array(lower, np.float64)[:dim], np.array(upper, np.float64)[:dim]
    inside = np.all(np.isfinite(x), axis=1) & np.all((x[:, :dim] >= lo) & (x[:, :dim] <= hi), axis=1)
    bad = np.flatnonzero(~inside)
    box = f"[{', '.join(f'{c:.4g}' for c in lo)}] - [{', '.join(f'{c:.4g}' for c in hi)}] m"
    return (f"{outside} of {n} fluid particles {where} lie outside the tank {box} or are not finite: "
            f"{_listing(ids, x, bad, dim)}; every particle must start inside the tank (the safety clamp would move "
            f"it silently)")
