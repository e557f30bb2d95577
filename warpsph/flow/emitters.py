"""Emitters: nozzles that inject fluid as lattice layers (the scene's description and the layer's geometry).

A nozzle of area A (a disc of diameter ``size`` or a square of side ``size``; in 2D a segment of length ``size``, area
per metre of depth) at ``center`` injects fluid of density rho0 at ``speed`` U along its unit ``normal`` during
[start, stop): the mass flow is rho0 A U (kg/s; kg/(s m) in 2D).

The fluid arrives as layers of particles, one every T seconds, each a lattice in the nozzle's plane. A particle
carries m = rho0 dx^dim, the mass of the volume dx^dim it fills (the kernel is normalised on the lattice,
``warpsph.builder``). The layer tiles the nozzle's area A exactly with ``count`` points of a lattice of step d_t
close to dx (count d_t^(dim-1) = A), and the layers are s = dx^dim / d_t^(dim-1) apart along the normal, so each
particle stands for the volume dx^dim of a block's particle (summation density rho0 up to the lattice's slight
anisotropy). Then one layer carries count rho0 dx^dim = rho0 A s and T = s / U gives the mass flow rho0 A U
exactly.

Layer k (k = 1, 2, ...) is the fluid that crossed the nozzle during [start + (k - 1) T, start + k T): it appears at
t_k = start + k T, its particles s/2 in front of the nozzle (the middle of the slab that fluid fills by then) with
velocity U n. An emitter with a ``stop`` emits floor((stop - start) / T) layers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..checks import check_choice, check_non_negative, check_positive, check_vector

SHAPES = ("disc", "square")


@dataclass(frozen=True)
class Emitter:
    """A nozzle as the scene describes it (SI units; checked by ``make_emitter``)."""

    center: tuple[float, ...]  # m, dim entries: the nozzle's centre
    normal: tuple[float, ...]  # dimensionless unit vector, dim entries: the direction of the jet
    size: float  # m: the disc's diameter or the square's side (2D: the segment's length)
    speed: float  # m/s, > 0
    shape: str  # "disc" or "square" (the same segment in 2D)
    start: float  # s, >= 0: the first fluid crosses the nozzle at start
    stop: float | None  # s, > start, or None (no end)

    def area(self, dim: int) -> float:
        """A in m^2 (2D: m, per metre of depth)."""
        if dim == 2:
            return self.size
        return math.pi * 0.25 * self.size ** 2 if self.shape == "disc" else self.size ** 2

    def mass_flow(self, dim: int, rest_density: float) -> float:
        """rho0 A U in kg/s (2D: kg/(s m))."""
        return rest_density * self.area(dim) * self.speed

    def to_dict(self) -> dict:
        return {"center": list(self.center), "normal": list(self.normal), "size": self.size, "speed": self.speed,
                "shape": self.shape, "start": self.start, "stop": self.stop}


def make_emitter(dim: int, spacing: float, center, normal, size, speed, shape="disc", start=0.0,
                 stop=None) -> Emitter:
    """The checked ``Emitter`` of ``SceneDescription.add_emitter``'s arguments (its placement in the scene is checked
    by ``warpsph.flow.placement``). ValueError naming the parameter otherwise."""
    center = check_vector("center", center, dim, "m")
    normal = np.asarray(check_vector("normal", normal, dim), dtype=np.float64)
    length = float(np.linalg.norm(normal))
    if not length > 0.0:
        raise ValueError(f"normal must be a non-zero vector of {dim} numbers (the jet's direction; it is "
                         f"normalised); got {tuple(normal)}")
    if abs(length - 1.0) > 1e-12:  # a unit normal is kept as given, so that a saved scene rebuilds bit for bit
        normal = normal / length
    normal = tuple(float(v) for v in normal)
    size = check_positive("size", size, "m")
    if size < spacing * (1.0 - 1e-9):
        raise ValueError(f"size must be at least the particle spacing {spacing:g} m (a nozzle narrower than one "
                         f"particle cannot be sampled); got {size:g} m")
    speed = check_positive("speed", speed, "m/s")
    check_choice("shape", shape, SHAPES)
    start = check_non_negative("start", start, "s")
    if stop is not None:
        stop = check_positive("stop", stop, "s")
        if not stop > start:
            raise ValueError(f"stop must be later than start = {start:g} s (the emitter runs in [start, stop)), or "
                             f"None (no end); got {stop:g} s")
    return Emitter(center, normal, size, speed, shape, start, stop)


def transverse_axes(normal: np.ndarray, dim: int) -> np.ndarray:
    """Unit vectors ((dim - 1, 3)) spanning the nozzle's plane: in 2D the normal turned by +90 degrees; in 3D u, the
    coordinate axis least aligned with the normal (the first of equals) with its normal part removed, and n x u (a
    square nozzle's sides lie along them)."""
    n = np.zeros(3)
    n[:dim] = normal
    if dim == 2:
        return np.array([[-n[1], n[0], 0.0]])
    axis = int(np.argmin(np.abs(n)))
    u = np.zeros(3)
    u[axis] = 1.0
    u -= (u @ n) * n
    u /= np.linalg.norm(u)
    return np.stack([u, np.cross(n, u)])


@dataclass(frozen=True)
class Layer:
    """One emitter's layer lattice.

    Attributes:
        points: (count, 3) float64, m: the particles' positions in the nozzle's plane
        spacing: s in m, the distance between consecutive layers along the normal
        period: T = s / U in s
        transverse_step: d_t in m, the lattice step in the nozzle's plane
    """

    points: np.ndarray
    spacing: float
    period: float
    transverse_step: float

    @property
    def count(self) -> int:
        return len(self.points)


def _segment_offsets(length: float, spacing: float) -> tuple[np.ndarray, float]:
    """Cell centres of n = round(length / spacing) (at least 1) equal cells tiling [-length/2, length/2]; their step."""
    n = max(1, math.floor(length / spacing + 0.5))
    step = length / n
    return (np.arange(n) + 0.5 - 0.5 * n) * step, step


def _disc_offsets(radius: float, spacing: float) -> tuple[np.ndarray, float]:
    """(count, 2) points of a square lattice of step d_t inside the disc of ``radius`` (m), with count d_t^2 = pi
    radius^2 exactly and d_t as close to ``spacing`` as that allows. The count of lattice points within rho steps of
    the centre, N(rho), is a step function: d_t = radius / rho* for a rho* = sqrt(N / pi) at which N(rho*) = N, the
    one nearest rho = radius / spacing, over the lattices with a point at the centre and with the centre between
    four points."""
    best = None
    reach = math.ceil(radius / spacing * 1.5) + 2
    for offset in (0.0, 0.5):
        axis = np.arange(-reach, reach + 1) + offset
        q = np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1).reshape(-1, 2)
        r = np.linalg.norm(q, axis=1)
        radii = np.unique(np.round(r, 9))
        counts = np.searchsorted(np.round(np.sort(r), 9), radii, side="right")  # points with |q| <= radii[k]
        for k in range(len(radii) - 1):
            rho = math.sqrt(counts[k] / math.pi)
            if radii[k] < rho < radii[k + 1]:
                step = radius / rho
                score = abs(math.log(step / spacing))
                if best is None or score < best[0]:
                    best = (score, q[np.round(r, 9) <= radii[k]] * step, step)
    return best[1], best[2]


def layer(emitter: Emitter, dim: int, spacing: float) -> Layer:
    """The layer lattice of ``emitter`` (module docstring) for particle spacing dx = ``spacing`` (m)."""
    area = emitter.area(dim)  # A, m^(dim-1)
    axes = transverse_axes(np.asarray(emitter.normal), dim)
    if dim == 2:
        offsets, step = _segment_offsets(area, spacing)
        local = offsets[:, None] * axes[0][None, :]
    elif emitter.shape == "square":
        offsets, step = _segment_offsets(math.sqrt(area), spacing)
        a, b = np.meshgrid(offsets, offsets, indexing="ij")
        local = a.reshape(-1, 1) * axes[0] + b.reshape(-1, 1) * axes[1]
    else:
        q, step = _disc_offsets(math.sqrt(area / math.pi), spacing)
        local = q[:, :1] * axes[0] + q[:, 1:] * axes[1]
    center = np.zeros(3)
    center[:dim] = emitter.center
    s = spacing ** dim / step ** (dim - 1)
    return Layer(points=center + local, spacing=s, period=s / emitter.speed, transverse_step=step)


def layer_time(emitter: Emitter, period: float, k: int) -> float:
    """t_k = start + k T (s): when layer k (k >= 1) appears."""
    return emitter.start + k * period


def layer_total(emitter: Emitter, period: float) -> int | None:
    """Layers the emitter emits over its whole run, floor((stop - start) / T); None without a stop."""
    if emitter.stop is None:
        return None
    return math.floor((emitter.stop - emitter.start) / period + 1e-9)


def max_speed(emitter: Emitter, gravity: np.ndarray, floor_height: float | None) -> float:
    """The largest speed (m/s) the jet's fluid reaches falling freely from the nozzle to ``floor_height`` (m, the
    lowest point of the tank along gravity; None: no tank, the speed at the nozzle): sqrt(U^2 + 2 |g| drop)."""
    g = float(np.linalg.norm(gravity))
    if g == 0.0 or floor_height is None:
        return emitter.speed
    up = -np.asarray(gravity, float) / g
    center = np.zeros(3)
    center[: len(emitter.center)] = emitter.center
    drop = max(float(center @ up) - floor_height, 0.0)
    return math.sqrt(emitter.speed ** 2 + 2.0 * g * drop)
