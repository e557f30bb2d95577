"""Adaptive time step on the device (the clock it advances is ``warpsph.control.Clock``).

CFL criteria (Monaghan 1992; Morris et al. 1997, Eqs. 10-11), with l = h/2 the smoothing length:
    dt_v = cfl * l / (c0 + |v|max)          velocity (sound speed) criterion
    dt_f = force_factor * sqrt(l / |a|max)  force criterion
    dt_nu = viscous_factor * l^2 / nu       viscous criterion (only when physical viscosity is on)
dt = min(dt_v, dt_f, dt_nu, max_dt), then clipped so that the clock's end time is hit exactly (``advance_clock``,
shared with the DFSPH time step in ``warpsph.solvers.dfsph``). The pieces are functions so that a step may spread
them over the kernels it launches anyway: WCSPH with continuity density computes dt in every thread of its kick
(``cfl_step``, ``clipped_step``; thread 0 ``record_step``s it) and advances the time in thread 0 of its continuity
pass (``advance_clock_time``), which saves the one-thread launch.
"""

from __future__ import annotations

import functools

import warp as wp

#: the largest float32: what a non-finite speed or acceleration counts as in the time-step criteria
FLOAT32_MAX = 3.4028234663852886e38


@wp.func
def criterion_magnitude(value: float) -> float:
    """``value`` (a speed in m/s or an acceleration in m/s^2) for the time-step criteria's atomic max: a NaN or inf
    counts as the largest float32, so a particle that has gone non-finite collapses the step to 0 at once (an atomic
    max would drop a NaN) instead of the run going on until the divergence guard's next check."""
    if wp.isfinite(value):
        return value
    return FLOAT32_MAX


@wp.func
def clipped_step(dt: float, end_time: wp.float64, time: wp.float64) -> wp.float64:
    """The CFL step ``dt`` (s) clipped so that ``end_time`` is hit exactly from ``time`` (s): two even steps instead of
    a long one and a sliver; 0 once end_time is reached."""
    remaining = end_time - time
    step = wp.float64(dt)
    if remaining <= wp.float64(0.0):
        step = wp.float64(0.0)
    elif step >= remaining:
        step = remaining
    elif step > wp.float64(0.5) * remaining:
        step = wp.float64(0.5) * remaining
    return step


@wp.func
def record_step(dt: float, step: wp.float64, dt_out: wp.array(dtype=wp.float32),
                cfl_dt_out: wp.array(dtype=wp.float32), substeps: wp.array(dtype=wp.int32)):
    """Records the CFL step ``dt`` (s) in ``cfl_dt_out`` and the clipped ``step`` (s) in ``dt_out``, and counts the
    substep if it moves time on."""
    cfl_dt_out[0] = dt
    if step > wp.float64(0.0):
        substeps[0] = substeps[0] + 1
    dt_out[0] = wp.float32(step)


@wp.func
def advance_clock_time(step: wp.float64, end_time: wp.array(dtype=wp.float64), time: wp.array(dtype=wp.float64),
                       running: wp.array(dtype=wp.int32)):
    """time += ``step`` (s; landing on end_time exactly when the step is what remained) and ``running`` = 1 while
    time < end_time (the ``wp.capture_while`` condition)."""
    t = time[0]
    if step > wp.float64(0.0):
        if step == end_time[0] - t:
            time[0] = end_time[0]
        else:
            time[0] = t + step
    running[0] = wp.where(time[0] < end_time[0], 1, 0)


@wp.func
def advance_clock(dt: float, end_time: wp.array(dtype=wp.float64), time: wp.array(dtype=wp.float64),
                  dt_out: wp.array(dtype=wp.float32), cfl_dt_out: wp.array(dtype=wp.float32),
                  substeps: wp.array(dtype=wp.int32), running: wp.array(dtype=wp.int32)):
    """Records the CFL step ``dt`` (s) in ``cfl_dt_out``, clips it so that ``end_time`` is hit exactly
    (``clipped_step``), writes the clipped step to ``dt_out``, advances ``time``, counts the substep and sets
    ``running`` (1 while time < end_time: the ``wp.capture_while`` condition). One thread."""
    step = clipped_step(dt, end_time[0], time[0])
    record_step(dt, step, dt_out, cfl_dt_out, substeps)
    advance_clock_time(step, end_time, time, running)


@wp.struct
class CflInputs:
    """What the WCSPH time-step criteria read (one per step scratch and numerics: ``cfl_inputs``)."""

    max_speed: wp.array(dtype=wp.float32)  # (1,), m/s, the substep's largest
    max_acceleration: wp.array(dtype=wp.float32)  # (1,), m/s^2
    smoothing_length: float  # l = h/2, m
    c0: float  # m/s
    kinematic_viscosity: wp.array(dtype=wp.float32)  # (1,), m^2/s
    cfl: float
    force_factor: float
    viscous_factor: float
    max_dt: float  # s


def cfl_inputs(max_speed, max_acceleration, model) -> CflInputs:
    """The ``CflInputs`` of ``model`` (a ``Model``: smoothing length, speed of sound, kinematic viscosity and the
    numerics' factors) and the (1,) maxima arrays ``max_speed`` (m/s) and ``max_acceleration`` (m/s^2)."""
    n = model.numerics
    inputs = CflInputs()
    inputs.max_speed = max_speed
    inputs.max_acceleration = max_acceleration
    inputs.smoothing_length = float(model.smoothing_length)
    inputs.c0 = float(model.speed_of_sound)
    inputs.kinematic_viscosity = model.coefficients.kinematic_viscosity
    inputs.cfl = float(n.cfl)
    inputs.force_factor = float(n.force_factor)
    inputs.viscous_factor = float(n.viscous_factor)
    inputs.max_dt = float(n.max_dt)
    return inputs


@functools.cache
def make_cfl_step(viscous_criterion: bool):
    """The wp.func ``cfl_step(inputs: CflInputs) -> dt`` (s) of the criteria above; the viscous criterion only with
    ``viscous_criterion``."""

    @wp.func
    def cfl_step(inputs: CflInputs) -> float:
        length = inputs.smoothing_length
        dt = wp.min(inputs.cfl * length / (inputs.c0 + inputs.max_speed[0]), inputs.max_dt)
        a = inputs.max_acceleration[0]
        if a > 0.0:
            dt = wp.min(dt, inputs.force_factor * wp.sqrt(length / a))
        if wp.static(viscous_criterion):
            nu = inputs.kinematic_viscosity[0]
            if nu > 0.0:
                dt = wp.min(dt, inputs.viscous_factor * length * length / nu)
        return dt

    return cfl_step


@functools.cache
def make_time_step_kernel(viscous_criterion: bool):
    """The WCSPH time step as a kernel of one thread: ``make_cfl_step``'s dt, then ``advance_clock``. (With
    continuity density the WCSPH step computes it in its kick instead: ``warpsph.solvers.wcsph.kernels``.)"""
    cfl_step = make_cfl_step(viscous_criterion)

    @wp.kernel(module="unique")
    def cfl_time_step(
        inputs: CflInputs,
        end_time: wp.array(dtype=wp.float64),  # (1,), s
        time: wp.array(dtype=wp.float64),  # (1,), s, advanced here
        dt_out: wp.array(dtype=wp.float32),  # (1,), s
        cfl_dt_out: wp.array(dtype=wp.float32),  # (1,), s
        substeps: wp.array(dtype=wp.int32),  # (1,)
        running: wp.array(dtype=wp.int32),  # (1,), out: 1 while time < end_time after this step
    ):
        advance_clock(wp.static(cfl_step)(inputs), end_time, time, dt_out, cfl_dt_out, substeps, running)

    return cfl_time_step


@functools.cache
def make_displacement_time_step_kernel(viscous_criterion: bool):
    """The DFSPH time step: the CFL condition of Bender & Koschier (2017, Sec. 6), dt <= cfl d / |v|max with d the
    particle diameter (spacing dx) and cfl = 0.4; no speed of sound. Near rest |v|max -> 0 and that alone would give
    max_dt, at which the Jacobi pressure solvers do not converge in a tank (measured: README), so a force criterion
    of Monaghan's form bounds it too, dt <= force_factor sqrt(d / |a|max) (|a|max of the non-pressure accelerations:
    the displacement |a| dt^2 that the density solver has to undo in one step stays below force_factor^2 d), as does
    the viscous criterion viscous_factor l^2 / nu (l = h/2) and max_dt; then clipped by ``advance_clock``.

    ``solve_dt_out`` receives the density solve's time horizon: the step before the viscous criterion and before the
    clipping to the clock's end time, i.e. min(max_dt, CFL, force criterion) >= dt. Over this horizon the constant-
    density solver removes the compression (``warpsph.solvers.dfsph``, phase 8): a step shortened by the clock or by
    a viscosity-limited dt << the incompressible step then removes the share dt / horizon of it instead of all of it
    with a velocity correction ~ (rho - rho0)/rho0 dx / dt."""

    @wp.kernel(module="unique")
    def displacement_time_step(
        max_speed: wp.array(dtype=wp.float32),  # (1,), m/s
        max_acceleration: wp.array(dtype=wp.float32),  # (1,), m/s^2
        diameter: float,  # particle diameter (spacing dx), m
        l: float,  # smoothing length, m
        kinematic_viscosity: wp.array(dtype=wp.float32),  # (1,), m^2/s
        cfl: float,
        force_factor: float,
        viscous_factor: float,
        max_dt: float,  # s
        end_time: wp.array(dtype=wp.float64),  # (1,), s
        time: wp.array(dtype=wp.float64),  # (1,), s, advanced here
        dt_out: wp.array(dtype=wp.float32),  # (1,), s
        cfl_dt_out: wp.array(dtype=wp.float32),  # (1,), s
        substeps: wp.array(dtype=wp.int32),  # (1,)
        running: wp.array(dtype=wp.int32),  # (1,), out: 1 while time < end_time after this step
        solve_dt_out: wp.array(dtype=wp.float32),  # (1,), s, the density solve's horizon (>= dt)
    ):
        v = max_speed[0]
        a = max_acceleration[0]
        dt = max_dt
        if v > 0.0:
            dt = wp.min(dt, cfl * diameter / v)
        if a > 0.0:
            dt = wp.min(dt, force_factor * wp.sqrt(diameter / a))
        solve_dt_out[0] = dt
        if wp.static(viscous_criterion):
            nu = kinematic_viscosity[0]
            if nu > 0.0:
                dt = wp.min(dt, viscous_factor * l * l / nu)
        advance_clock(dt, end_time, time, dt_out, cfl_dt_out, substeps, running)

    return displacement_time_step
