"""Slabs: the domain cut along one axis into one interval per rank, at particle-count quantiles.

Rank r owns the fluid particles whose coordinate c along ``axis`` lies in [bounds[r], bounds[r + 1]) (bounds[0] =
-inf, bounds[ranks] = +inf), and holds ghost copies of the other ranks' particles with c in [bounds[r] - width,
bounds[r + 1] + width). The axis is the longest non-periodic one of the domain (a periodic slab axis would make the
first and last ranks neighbours across the periodic face; docs/distributed.md says how to lift this).

Pure numpy: no MPI here (tests/distributed/test_decomposition.py runs it without mpiexec).
"""

from __future__ import annotations

import numpy as np

#: bins of the count histogram that places the slab boundaries when the ranks rebalance (each rank bins its own
#: particles, the bins are summed over the ranks): the boundaries land within 1 / HISTOGRAM_BINS of the extent
#: of the exact quantiles
HISTOGRAM_BINS = 4096


def slab_axis(lower, upper, periodic_axes, dim: int) -> int:
    """The longest axis of the box [lower, upper] (m) that is not periodic; ValueError where every axis is."""
    candidates = [a for a in range(dim) if a not in tuple(periodic_axes)]
    if not candidates:
        raise ValueError(f"periodic: a distributed run cuts the domain along a non-periodic axis, and every axis of "
                         f"this {dim}D scene is periodic ({tuple(periodic_axes)}); run it in one process")
    extents = [float(upper[a]) - float(lower[a]) for a in candidates]
    return candidates[int(np.argmax(extents))]


def quantile_bounds(coordinates, ranks: int) -> np.ndarray:
    """Slab bounds ((ranks + 1,) float64, -inf and +inf at the ends) that give each of ``ranks`` ranks an equal
    share of ``coordinates`` ((N,) m): the inner bounds are midpoints between neighbouring sorted coordinates at
    the k N / ranks quantiles, so no particle sits on a boundary."""
    if ranks < 1:
        raise ValueError(f"ranks must be at least 1; got {ranks}")
    c = np.sort(np.asarray(coordinates, dtype=np.float64).ravel())
    bounds = np.full(ranks + 1, np.inf)
    bounds[0] = -np.inf
    n = len(c)
    for k in range(1, ranks):
        i = (k * n) // ranks
        if n == 0:
            bounds[k] = 0.0
        elif i <= 0:
            bounds[k] = c[0]
        elif i >= n:
            bounds[k] = np.nextafter(c[-1], np.inf)
        else:
            bounds[k] = 0.5 * (c[i - 1] + c[i])
    return bounds


def histogram(coordinates, lower: float, upper: float, bins: int = HISTOGRAM_BINS) -> np.ndarray:
    """Counts ((bins,) int64) of ``coordinates`` (m) in ``bins`` equal bins over [lower, upper] (values outside go
    to the end bins): one rank's share of the histogram ``histogram_bounds`` cuts."""
    c = np.asarray(coordinates, dtype=np.float64).ravel()
    width = (upper - lower) / bins if upper > lower else 1.0
    index = np.clip(np.floor((c - lower) / width), 0, bins - 1).astype(np.int64)
    return np.bincount(index, minlength=bins).astype(np.int64)


def histogram_bounds(counts, lower: float, upper: float, ranks: int) -> np.ndarray:
    """Slab bounds ((ranks + 1,) float64) at the count quantiles of a histogram ((bins,) over [lower, upper], m):
    inner bound k lies at the bin edge where the cumulative count first reaches k N / ranks."""
    counts = np.asarray(counts, dtype=np.int64)
    bins = len(counts)
    total = int(counts.sum())
    cumulative = np.cumsum(counts)
    edges = np.linspace(lower, upper, bins + 1)
    bounds = np.full(ranks + 1, np.inf)
    bounds[0] = -np.inf
    for k in range(1, ranks):
        target = (k * total) / ranks
        b = int(np.searchsorted(cumulative, target, side="left"))
        bounds[k] = edges[min(b + 1, bins)]
    return np.maximum.accumulate(bounds)


def owners(coordinates, bounds) -> np.ndarray:
    """The rank ((N,) int64) whose slab holds each coordinate (m): r with bounds[r] <= c < bounds[r + 1]."""
    inner = np.asarray(bounds, dtype=np.float64)[1:-1]
    return np.searchsorted(inner, np.asarray(coordinates, dtype=np.float64), side="right").astype(np.int64)


def ghost_destinations(coordinates, bounds, width: float, rank: int) -> list:
    """For the particles a rank ``rank`` owns (coordinates (N,) m): per rank r, the indices ((k,) int64, ascending)
    of those within ``width`` (m) of r's slab, [bounds[r] - width, bounds[r + 1] + width); empty for r = rank."""
    c = np.asarray(coordinates, dtype=np.float64)
    out = []
    for r in range(len(bounds) - 1):
        if r == rank:
            out.append(np.zeros(0, dtype=np.int64))
            continue
        inside = (c >= bounds[r] - width) & (c < bounds[r + 1] + width)
        out.append(np.flatnonzero(inside).astype(np.int64))
    return out


def wall_mask(coordinates, bounds, width: float, rank: int) -> np.ndarray:
    """Which wall particles ((Nb,) coordinates, m) rank ``rank`` keeps: those within ``width`` of its slab."""
    c = np.asarray(coordinates, dtype=np.float64)
    return (c >= bounds[rank] - width) & (c < bounds[rank + 1] + width)
