"""Wall and obstacle sampling with boundary particles (Akinci et al. 2012).

Walls are sampled on the fluid's lattice, ``layers = ceil(h/dx)`` particles thick, corners included, so that every
fluid particle near a wall sees a full lattice of fluid and wall particles. Akinci's volume V_b = 1 / sum_k W_bk is,
for a boundary particle whose neighbourhood is a full lattice, the lattice volume V0 = 1 / sum_lattice W (dx^dim
with the lattice-normalised kernel); each wall particle is given V0, so a resting fluid lattice sums to rho0 next to
every wall and in every corner (tested).
Where a wall's length is not a multiple of dx its particles along it are spaced a little closer or wider (the
nearest whole number of them); their volumes are scaled by that spacing over dx (``tank_volume_factors``,
``solid_box_volume_factor``), so the wall holds the same volume per area. The fluid lattice next to such a wall
is still offset from it by up to dx/2, which no volume removes (a 0.065 m obstacle at dx = 0.01 m: the fluid beside
it sums to 991 kg/m^3 instead of 981 without the scaling; 1000 at 0.06 m): sizes that are multiples of dx are exact.
"""

from __future__ import annotations

import math

import numpy as np


def _axis_coordinates(lo: float, hi: float, spacing: float) -> np.ndarray:
    """Cell centres of a lattice filling [lo, hi] with spacing as close to ``spacing`` as fits a whole number."""
    d = lattice_step(lo, hi, spacing)
    return lo + (np.arange(int(round((hi - lo) / d))) + 0.5) * d


def lattice_step(lo: float, hi: float, spacing: float) -> float:
    """The spacing ``_axis_coordinates`` uses along [lo, hi] (m): (hi - lo) / n with n the nearest whole number to
    (hi - lo) / spacing, a tie (n + 0.5) going up, so that a wall is never sampled coarser than it must be (Python's
    ``round`` sends ties to even: 2.5 spacings gave 2 particles at 1.25 dx rather than 3 at 0.83 dx)."""
    return (hi - lo) / max(1, int(math.floor((hi - lo) / spacing + 0.5)))


def tank_volume_factors(points: np.ndarray, lower, upper, spacing: float, dim: int) -> np.ndarray:
    """Per wall particle of ``sample_tank`` (``points`` (Nb, 3) m), its volume over the lattice volume V0
    (dimensionless, (Nb,)): along an axis where the particle lies within [lower, upper] the walls are sampled at
    ``lattice_step`` rather than ``spacing`` (a tank length that is not a multiple of dx), so it stands for that much
    more or less wall; the layers outside are at ``spacing``."""
    factors = np.ones(len(points))
    for a in range(dim):
        step = lattice_step(lower[a], upper[a], spacing)
        inside = (points[:, a] > lower[a]) & (points[:, a] < upper[a])
        factors[inside] *= step / spacing
    return factors


def solid_box_volume_factor(lower, upper, spacing: float, dim: int) -> float:
    """The volume of each particle of ``sample_solid_box`` over V0 (dimensionless): the product over the axes of
    ``lattice_step`` / ``spacing``."""
    return float(np.prod([lattice_step(lower[a], upper[a], spacing) / spacing for a in range(dim)]))


def wall_layers(support_radius: float, spacing: float) -> int:
    return max(1, int(math.ceil(support_radius / spacing - 1e-6)))


def sample_tank(lower, upper, spacing: float, layers: int, dim: int, periodic_axes=()) -> np.ndarray:
    """Particles of a closed box of walls around the region [lower, upper] (dim entries each), as (Nb, 3) m.

    On ``periodic_axes`` the box has no walls: the walls of the other axes span [lower, upper) there (cell centres),
    so that through the periodic images they continue without a seam. All axes periodic: no particles.

    The points are those of the lattice over the box grown by the wall layers that lie outside [lower, upper] on some
    axis, in the lattice's order (first axis slowest); only the wall shell is ever held in memory, so the host cost
    grows with the walls' area, not with the tank's volume."""
    axes = []
    for a in range(dim):
        inside = _axis_coordinates(lower[a], upper[a], spacing)
        if a in periodic_axes:
            axes.append(inside)
            continue
        outside_lo = lower[a] - (np.arange(layers) + 0.5) * spacing
        outside_hi = upper[a] + (np.arange(layers) + 0.5) * spacing
        axes.append(np.concatenate([outside_lo[::-1], inside, outside_hi]))
    pts = _lattice_shell(axes, lower, upper, 0)
    return _to_vec3(pts, dim)


def _lattice_shell(axes: list, lower, upper, a: int) -> np.ndarray:
    """The points of the lattice ``axes[0] x axes[1] x ...`` (coordinates in m along axes a, a + 1, ...) with at least
    one coordinate outside the open interval (lower[k], upper[k]) of its axis k, as (n, len(axes)) in the lattice's
    order (first axis slowest). A slice of the first axis outside its interval is a whole cross-section; one inside
    it is the shell of the remaining axes, the same for every such slice."""
    first = axes[0]
    outside = (first <= lower[a]) | (first >= upper[a])
    if len(axes) == 1:
        return first[outside].reshape(-1, 1)
    rest = axes[1:]
    section = np.stack([g.ravel() for g in np.meshgrid(*rest, indexing="ij")], axis=1) if outside.any() else None
    shell = _lattice_shell(rest, lower, upper, a + 1) if (~outside).any() else None
    parts = []
    for c, out in zip(first, outside):
        tail = section if out else shell
        if len(tail):
            parts.append(np.concatenate([np.full((len(tail), 1), c), tail], axis=1))
    return np.concatenate(parts) if parts else np.zeros((0, len(axes)))


def sample_solid_box(lower, upper, spacing: float, layers: int, dim: int) -> np.ndarray:
    """Particles filling the solid box [lower, upper], keeping only a shell ``layers`` particles deep, as (Nb, 3) m."""
    coords = [_axis_coordinates(lower[a], upper[a], spacing) for a in range(dim)]
    grids = np.meshgrid(*coords, indexing="ij")
    pts = np.stack([g.ravel() for g in grids], axis=1)
    depth = np.full(len(pts), np.inf)
    for a in range(dim):
        depth = np.minimum(depth, np.minimum(pts[:, a] - lower[a], upper[a] - pts[:, a]))
    pts = pts[depth < layers * spacing]
    return _to_vec3(pts, dim)


def tank_normals(points: np.ndarray, lower, upper, dim: int) -> np.ndarray:
    """Unit normals (Nb, 3), dimensionless, of tank wall particles ``points`` (Nb, 3) m, pointing into the fluid:
    +e_a for a particle below ``lower[a]``, -e_a above ``upper[a]``; in an edge or corner region the normalised sum
    of the normals of the faces it lies beyond (e.g. (1, 1)/sqrt(2) in a 2D corner, whatever the particle's depth in
    each layer; not exactly the direction towards the nearest interior point)."""
    n = np.zeros((len(points), 3))
    for a in range(dim):
        n[points[:, a] < lower[a], a] += 1.0
        n[points[:, a] > upper[a], a] -= 1.0
    return _normalised(n)


def solid_box_normals(points: np.ndarray, lower, upper, dim: int, tank=None, periodic_axes=()) -> np.ndarray:
    """Unit outward normals (Nb, 3), dimensionless, of an obstacle box's particles ``points`` (Nb, 3) m: the outward
    normal of the face nearest to the particle; where two or three faces are equally near (edges, corners: depths
    equal to 1e-6 of the box size), the normalised sum of their normals. ``tank`` = (lower, upper) m: faces on or
    beyond the tank's walls (a box standing on the floor) face no fluid and are left out, except on
    ``periodic_axes``, which have no walls: there the fluid sees the face through the periodic image."""
    pts = points[:, :dim]
    lo, hi = np.asarray(lower[:dim], float), np.asarray(upper[:dim], float)
    tol = 1e-6 * float(np.max(hi - lo))
    depth_lo, depth_hi = pts - lo, hi - pts
    if tank is not None:
        t_lo, t_hi = np.asarray(tank[0][:dim], float), np.asarray(tank[1][:dim], float)
        walled = np.array([a not in periodic_axes for a in range(dim)])
        depth_lo = np.where(walled & (lo <= t_lo + tol), np.inf, depth_lo)
        depth_hi = np.where(walled & (hi >= t_hi - tol), np.inf, depth_hi)
    nearest = np.minimum(depth_lo.min(1), depth_hi.min(1))[:, None]
    n = np.zeros((len(points), 3))
    n[:, :dim] = (depth_hi <= nearest + tol).astype(float) - (depth_lo <= nearest + tol).astype(float)
    # a box only a few particles thick has particles equally near two opposite faces (the sum cancels): they take
    # the direction from the box's centre, on the axes that have a fluid-side face (an exact centre: the first one)
    open_axes = np.isfinite(depth_lo).any(0) | np.isfinite(depth_hi).any(0)
    flat = np.linalg.norm(n, axis=1) == 0.0
    if flat.any():
        away = np.zeros((flat.sum(), 3))
        away[:, :dim] = np.where(open_axes, pts[flat] - 0.5 * (lo + hi), 0.0)
        still = np.linalg.norm(away, axis=1) < tol
        away[still, int(np.argmax(open_axes))] = 1.0
        n[flat] = away
    return _normalised(n)


def _normalised(n: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    if np.any(norm == 0.0):
        raise ValueError("a wall particle has no defined normal (it lies on no face's outer side)")
    return n / norm


def _to_vec3(pts: np.ndarray, dim: int) -> np.ndarray:
    out = np.zeros((len(pts), 3), dtype=np.float64)
    out[:, :dim] = pts
    return out
