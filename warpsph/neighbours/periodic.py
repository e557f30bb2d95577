"""Periodic boundaries: images of a query point and wrapping positions back into the periodic box.

On a periodic axis a of length L_a the neighbours of particle i are found by querying the hash grid at the images
x_i + s, s in {-L_a, 0, +L_a} per periodic axis (3^k images for k periodic axes), with x_ij = x_i + s - x_j. The box
is a compile-time constant (``SolverConfig``): a scene without periodic axes compiles the single image s = 0 and no
shift or test. With L_a >= 2 h at most one image of a particle j lies within h of x_i, so no pair is counted twice.
Warp's hash grid folds cell coordinates modulo its dimensions, so an image outside the grid's box still finds the
particles of the cells it folds onto (the distance test r < h rejects the folded strangers).
"""

from __future__ import annotations

import functools
import itertools
from types import SimpleNamespace

import warp as wp

AXIS_NAMES = ("x", "y", "z")


def image_shifts(cfg) -> list[tuple[float, float, float]]:
    """The shifts (m) of the query images in the order of ``image_shift``, the zero shift first (host side)."""
    lengths = cfg.periodic_lengths
    per_axis = [(0.0, -lengths[a], lengths[a]) if a in cfg.periodic_axes else (0.0,) for a in range(3)]
    return [tuple(reversed(combo)) for combo in itertools.product(*reversed(per_axis))]


@wp.func
def image_count(count: int) -> int:
    """The number of query images, returned from a function so that the image loop stays a loop: Warp unrolls a
    constant-range loop whose body holds ``wp.static`` calls, which would compile the neighbour loops 3^k times."""
    return count


@wp.func
def image_shift(s: int, lengths: wp.vec3, mask: wp.vec3) -> wp.vec3:
    """The shift (m) of image ``s`` in [0, 3^k): base-3 digits over the periodic axes (``mask`` 1, ``lengths`` L_a),
    digit 0 -> 0, 1 -> -L_a, 2 -> +L_a; s = 0 is the zero shift."""
    out = wp.vec3(0.0)
    rest = s
    for a in range(3):
        if mask[a] > 0.0:
            digit = rest % 3
            rest = rest // 3
            if digit == 1:
                out[a] = -lengths[a]
            elif digit == 2:
                out[a] = lengths[a]
    return out


def periodic_mask(cfg) -> wp.vec3:
    """1 on periodic axes, 0 elsewhere."""
    return wp.vec3(*[1.0 if a in cfg.periodic_axes else 0.0 for a in range(3)])


def non_periodic_mask(cfg) -> wp.vec3:
    """0 on periodic axes, 1 elsewhere: multiplies gravity where a hydrostatic pressure gradient can exist (along a
    periodic axis the pressure is periodic, so a body force there is balanced by shear, not by a pressure gradient)."""
    return wp.vec3(*[0.0 if a in cfg.periodic_axes else 1.0 for a in range(3)])


class PeriodicImages:
    """Compile-time constants of the periodic images for one periodic box (of a ``SolverConfig`` or a
    ``warpsph.neighbours.engine.LoopForm``; ``PeriodicImages.of(box)`` shares them between equal boxes).

    Every neighbour loop runs ``for s in range(image_count(wp.static(images.count)))`` over the query images (a loop
    over the images, not unrolled, so the body is compiled once; s = 0 is the particle itself; a non-periodic scene
    has count 1 and compiles no shift or test), in the form

        x_q = wp.static(images.query)(x_i, s, 1.0)      # x_i + image_shift(s); -1.0: x_i - image_shift(s)
        if wp.static(images.reaches)(x_q, s, h):       # image_in_reach for s > 0, always True for s = 0
            for j in wp.hash_grid_query(grid, x_q, h): ...
    """

    def __init__(self, cfg):
        self.periodic = bool(cfg.periodic_axes)
        self.count = 3 ** len(cfg.periodic_axes)
        self.lengths = wp.vec3(*cfg.periodic_lengths)  # m, 0 on non-periodic axes
        self.lower = wp.vec3(*cfg.periodic_lower)  # m
        self.upper = wp.vec3(*cfg.periodic_upper)  # m
        self.mask = periodic_mask(cfg)  # 1 on periodic axes
        self.gravity_mask = non_periodic_mask(cfg)  # 0 on periodic axes: no hydrostatic gradient along them
        periodic, lengths, lower, upper, mask = self.periodic, self.lengths, self.lower, self.upper, self.mask

        @wp.func(module="unique")
        def query(x: wp.vec3, s: int, sign: float) -> wp.vec3:
            """The query point of image s (m): x + sign * image_shift(s) (sign +-1, so exact); x for s = 0."""
            x_q = x
            if wp.static(periodic):
                if s > 0:
                    x_q = x + sign * image_shift(s, wp.static(lengths), wp.static(mask))
            return x_q

        @wp.func(module="unique")
        def reaches(x_q: wp.vec3, s: int, h: float) -> bool:
            """Whether image s's query point can have neighbours within h (m) of the box (always for s = 0)."""
            reach = bool(True)
            if wp.static(periodic):
                if s > 0:
                    reach = image_in_reach(x_q, wp.static(lower), wp.static(upper), wp.static(mask), h)
            return reach

        self.query = query
        self.reaches = reaches

    @classmethod
    def of(cls, box) -> "PeriodicImages":
        """The images of ``box`` (anything with ``periodic_axes``, ``periodic_lower``, ``periodic_upper``), made once
        per distinct box."""
        return _images(tuple(box.periodic_axes), tuple(box.periodic_lower), tuple(box.periodic_upper))


@functools.cache
def _images(axes: tuple, lower: tuple, upper: tuple) -> PeriodicImages:
    lengths = tuple(upper[a] - lower[a] if a in axes else 0.0 for a in range(3))
    return PeriodicImages(SimpleNamespace(periodic_axes=axes, periodic_lower=lower, periodic_upper=upper,
                                          periodic_lengths=lengths))


@wp.func
def image_in_reach(x: wp.vec3, lower: wp.vec3, upper: wp.vec3, mask: wp.vec3, h: float) -> bool:
    """Whether the image point ``x`` (m) lies within ``h`` (m) of the periodic box [lower, upper) on every periodic
    axis (``mask`` 1): only then can it have neighbours, so the other images skip their grid query."""
    reach = True
    for a in range(3):
        if mask[a] > 0.0:
            if x[a] < lower[a] - h or x[a] >= upper[a] + h:
                reach = False
    return reach


@wp.func
def wrap_coordinate(x: float, lower: float, upper: float, periodic: float) -> float:
    """One coordinate (m) moved by +-L = upper - lower onto [lower, upper) if ``periodic`` > 0 (particles move less
    than L a step); a float32 rounding that lands a hair below ``lower`` is set to ``lower``, and one that lands on
    ``upper`` (x a hair below ``lower``, x + L rounded up) is set to ``lower`` too."""
    if periodic <= 0.0:
        return x
    out = x
    if x >= upper:
        out = x - (upper - lower)
    elif x < lower:
        out = x + (upper - lower)
    out = wp.max(out, lower)
    if out >= upper:
        out = lower
    return out


@wp.func
def wrap_into_box(x: wp.vec3, lower: wp.vec3, upper: wp.vec3, mask: wp.vec3) -> wp.vec3:
    """``x`` (m) wrapped onto [lower, upper) on the periodic axes (``mask`` 1). Built without per-component
    re-assignment, which wp.Tape's adjoint counts twice."""
    return wp.vec3(wrap_coordinate(x[0], lower[0], upper[0], mask[0]),
                   wrap_coordinate(x[1], lower[1], upper[1], mask[1]),
                   wrap_coordinate(x[2], lower[2], upper[2], mask[2]))


def parse_periodic(periodic, dim: int) -> tuple[int, ...]:
    """``periodic`` of ``Scene``: axis names ("x", "y", "z"), axis indices, or a bool per axis -> sorted indices."""
    if periodic is None:
        return ()
    if isinstance(periodic, str):
        periodic = (periodic,)
    try:
        items = list(periodic)
    except TypeError:
        raise ValueError(f"periodic must be a tuple of axis names ('x', 'y'{', z' if dim == 3 else ''}), axis indices "
                         f"or {dim} bools; got {periodic!r}") from None
    if items and all(isinstance(v, bool) for v in items):
        if len(items) != dim:
            raise ValueError(f"periodic as bools needs {dim} entries (one per axis); got {periodic!r}")
        return tuple(a for a, on in enumerate(items) if on)
    axes = set()
    for v in items:
        if isinstance(v, str) and v.lower() in AXIS_NAMES[:dim]:
            axes.add(AXIS_NAMES.index(v.lower()))
        elif isinstance(v, int) and not isinstance(v, bool) and 0 <= v < dim:
            axes.add(int(v))
        else:
            raise ValueError(f"periodic: {v!r} is not an axis of a {dim}D scene; use names "
                             f"{AXIS_NAMES[:dim]} or indices 0..{dim - 1}")
    return tuple(sorted(axes))
