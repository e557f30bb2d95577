"""What the user drives between steps: the run-time coefficients and the device clock.

``Coefficients`` are one-element device arrays (stiffness, viscosity, artificial viscosity, gravity): changing one
never recompiles, a captured CUDA graph reads its current value and ``wp.Tape`` differentiates with respect to it.
``Clock`` keeps simulated time on the device, so that a frame's substeps run without a host read.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import warp as wp

from .checks import check_positive
from .errors import SimulationDiverged


@wp.struct
class CoefficientArrays:
    """``Coefficients`` as one kernel argument (the same arrays)."""

    stiffness: wp.array(dtype=wp.float32)
    kinematic_viscosity: wp.array(dtype=wp.float32)
    alpha: wp.array(dtype=wp.float32)
    gravity: wp.array(dtype=wp.vec3)


@dataclass(frozen=True)
class Coefficients:
    """Per-step coefficients held in one-element device arrays, so that changing them never recompiles, a
    captured CUDA graph reads their current value, and ``wp.Tape`` can differentiate with respect to them.

    Attributes:
        stiffness: wp.array(float32, (1,)): k in m^2/s^2 (``"mueller2003"`` state equation) or B in Pa (``"tait"``)
        kinematic_viscosity: wp.array(float32, (1,)), m^2/s (physical viscosity nu; mu = rho0 nu)
        alpha: wp.array(float32, (1,)), dimensionless Monaghan artificial viscosity
        gravity: wp.array(vec3, (1,)), m/s^2

    Change a value in place (``coefficients.alpha.fill_(0.05)``, or from a kernel); to swap arrays, assign a new
    ``Coefficients`` to ``model.coefficients`` (the fields of one cannot be reassigned: the kernels receive its
    arrays bundled once, ``device_struct``).
    """

    stiffness: wp.array
    kinematic_viscosity: wp.array
    alpha: wp.array
    gravity: wp.array

    def clone(self, requires_grad: bool = False) -> "Coefficients":
        """Copies of the four arrays (e.g. ``requires_grad=True`` ones for ``wp.Tape``; assign the result to
        ``model.coefficients``: the solver reads ``model.coefficients`` at every launch)."""
        return Coefficients(*(wp.clone(a, requires_grad=requires_grad)
                              for a in (self.stiffness, self.kinematic_viscosity, self.alpha, self.gravity)))

    @functools.cached_property
    def device_struct(self) -> CoefficientArrays:
        """The four arrays as one ``CoefficientArrays`` kernel argument (made once)."""
        arrays = CoefficientArrays()
        arrays.stiffness = self.stiffness
        arrays.kinematic_viscosity = self.kinematic_viscosity
        arrays.alpha = self.alpha
        arrays.gravity = self.gravity
        return arrays


class Clock:
    """Device-side time keeping.

    Attributes:
        time: wp.array(float64, (1,)), s, simulated time
        end_time: wp.array(float64, (1,)), s, the time the current advance stops at
        dt: wp.array(float32, (1,)), s, the last substep's time step (0 once end_time is reached)
        cfl_dt: wp.array(float32, (1,)), s, the last CFL time step before clipping
        substeps: wp.array(int32, (1,)), substeps taken with dt > 0
        running: wp.array(int32, (1,)), 1 while time < end_time, else 0: the device-side condition of
            ``wp.capture_while`` (kept current by every clocked step and by ``set_end_time``/``advance_end_time``)
    """

    def __init__(self, device, time: float = 0.0):
        self.device = wp.get_device(device)
        self.time = wp.array([time], dtype=wp.float64, device=device)
        self.end_time = wp.array([time], dtype=wp.float64, device=device)
        self.dt = wp.zeros(1, dtype=wp.float32, device=device)
        self.cfl_dt = wp.zeros(1, dtype=wp.float32, device=device)
        self.substeps = wp.zeros(1, dtype=wp.int32, device=device)
        self.running = wp.zeros(1, dtype=wp.int32, device=device)

    def set_end_time(self, end_time: float) -> None:
        """Sets the absolute end time (s) the clocked steps stop at, and ``running``. Asynchronous; inside a captured
        graph the value is the one given at capture."""
        wp.launch(_set_end_time, dim=1, device=self.device, inputs=[float(end_time), self.time, self.end_time,
                                                                    self.running])

    def advance_end_time(self, duration: float) -> None:
        """end_time += ``duration`` (s) on the device, and ``running``: one captured frame graph per frame length.
        (Repeated float64 additions; ``set_end_time(start + k / fps)`` hits frame times exactly.)"""
        wp.launch(_advance_end_time, dim=1, device=self.device, inputs=[float(duration), self.time, self.end_time,
                                                                        self.running])


class ClockReadings:
    """The host readings of a driver's ``clock`` (a ``Clock``) and ``advance`` by a duration: shared by
    ``Simulation`` and ``DistributedSimulation``, which define ``advance_to``."""

    clock: Clock

    @property
    def time(self) -> float:
        """Simulated time in s."""
        return float(self.clock.time.numpy()[0])

    @property
    def substeps(self) -> int:
        """Substeps taken so far."""
        return int(self.clock.substeps.numpy()[0])

    @property
    def last_dt(self) -> float:
        """The last CFL time step in s (before clipping to a frame's end)."""
        return float(self.clock.cfl_dt.numpy()[0])

    def advance(self, duration: float) -> None:
        """Advances ``duration`` s of physical time in CFL substeps, ending exactly at time + duration."""
        self.advance_to(self.time + check_positive("duration", duration, "s"))

    def advance_to(self, end_time: float) -> None:
        raise NotImplementedError

    def _check_time_step(self, now: float, dt: float, stepped: bool) -> None:
        """``SimulationDiverged`` if the clock's time ``now`` or CFL step ``dt`` (s) is not finite, or ``dt`` fell
        below ``self.min_dt`` (dt = 0 is the clock before its first substep; after one, ``stepped``, a collapse)."""
        if not (math.isfinite(now) and math.isfinite(dt)) or (0.0 < dt or stepped) and dt < self.min_dt:
            raise SimulationDiverged(f"simulation diverged at t = {now:.6g} s (frame {self.frame}): the time step "
                                     f"became {dt:.3g} s (limit {self.min_dt:.3g} s); try a smaller cfl, a larger c0 "
                                     f"or alpha", time=now, frame=self.frame, quantity="time step")


@wp.kernel
def _set_end_time(value: wp.float64, time: wp.array(dtype=wp.float64), end_time: wp.array(dtype=wp.float64),
                  running: wp.array(dtype=wp.int32)):
    end_time[0] = value
    running[0] = wp.where(time[0] < value, 1, 0)


@wp.kernel
def _advance_end_time(duration: wp.float64, time: wp.array(dtype=wp.float64), end_time: wp.array(dtype=wp.float64),
                      running: wp.array(dtype=wp.int32)):
    t_end = end_time[0] + duration
    end_time[0] = t_end
    running[0] = wp.where(time[0] < t_end, 1, 0)
