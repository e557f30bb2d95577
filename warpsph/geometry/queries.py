"""Distance and inside queries against a closed ``Surface`` on a Warp device (``wp.Mesh`` BVH queries).

Inside and outside come from the generalised winding number w(x) of the surface (Jacobson et al. 2013, "Robust
inside-outside segmentation using generalized winding numbers", ACM TOG 32(4), eq. 1; Warp evaluates it with the
fast dipole approximation of Barill et al. 2018, accuracy 2): w = 1 inside a closed outward surface, 0 outside,
2 where two parts of a self-intersecting or overlapping mesh enclose a point twice and -1 in a part wound inside
out. Distances are to the nearest point of the surface. The queries run in a frame centred on the surface's
bounding box (points are shifted in float64 before the float32 queries), so that their precision follows the
surface's size rather than its distance from the origin.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from ..devices import resolve_device
from ..errors import SceneTooLarge
from .surface import Surface

#: winding numbers beyond these mark a point enclosed twice (self-intersection) or inside out
_TWICE, _INVERTED = wp.constant(1.5), wp.constant(-0.5)
_ACCURACY = wp.constant(2.0)  # Warp's fast winding number accuracy (its default)
#: points per launch (bounds the device memory of one chunk of a large lattice)
CHUNK = 1 << 22


@wp.kernel
def _signed_distance_kernel(mesh: wp.uint64, points: wp.array(dtype=wp.vec3), max_dist: float,
                            classify: int,
                            distance: wp.array(dtype=float),  # m, (N,): negative inside (w > 0.5)
                            enclosure: wp.array(dtype=wp.int8)):  # (N,): 0 out, 1 in, 2 twice, -1 inside out
    i = wp.tid()
    x = points[i]
    q = wp.mesh_query_point_sign_winding_number(mesh, x, max_dist, _ACCURACY, 0.5)
    d = max_dist
    if q.result:
        d = wp.length(x - wp.mesh_eval_position(mesh, q.face, q.u, q.v))
    distance[i] = d * q.sign
    if classify != 0:
        c = wp.int8(0)
        if q.sign < 0.0:
            c = wp.int8(1)
            if wp.mesh_query_point_sign_winding_number(mesh, x, max_dist, _ACCURACY, _TWICE).sign < 0.0:
                c = wp.int8(2)
        elif wp.mesh_query_point_sign_winding_number(mesh, x, max_dist, _ACCURACY, _INVERTED).sign > 0.0:
            c = wp.int8(-1)
        enclosure[i] = c


@wp.func
def _unsigned_distance(mesh: wp.uint64, x: wp.vec3, max_dist: float) -> float:
    q = wp.mesh_query_point_no_sign(mesh, x, max_dist)
    d = max_dist
    if q.result:
        d = wp.length(x - wp.mesh_eval_position(mesh, q.face, q.u, q.v))
    return d


@wp.kernel
def _outward_normal_kernel(mesh: wp.uint64, points: wp.array(dtype=wp.vec3), max_dist: float, eps: float,
                           dim: int, normals: wp.array(dtype=wp.vec3)):  # (N,), unit
    i = wp.tid()
    x = points[i]
    # a point inside at depth d: the outward normal is -grad d, by central differences over eps; on a ridge of d
    # (equidistant from two faces: edges, corners) they average the faces' gradients, as the box sampling's
    # normalised sum of face normals does
    g = wp.vec3(0.0)
    for a in range(dim):
        e = wp.vec3(0.0)
        e[a] = eps
        g[a] = (_unsigned_distance(mesh, x + e, max_dist) - _unsigned_distance(mesh, x - e, max_dist)) / (2.0 * eps)
    n = -g
    q = wp.mesh_query_point_no_sign(mesh, x, max_dist)
    depth = max_dist
    if q.result:
        depth = wp.length(x - wp.mesh_eval_position(mesh, q.face, q.u, q.v))
    # on the surface (no one-sided difference) or midway between opposite faces (the gradients cancel): the
    # nearest face's normal
    if (depth < 2.0 * eps or wp.length(n) < 0.1) and q.result:
        n = wp.mesh_eval_face_normal(mesh, q.face)
        for a in range(dim, 3):
            n[a] = 0.0
    normals[i] = wp.normalize(n)


class SurfaceQuery:
    """Queries against ``surface`` (a ``Surface``) on ``device`` (None: Warp's current device): ``signed_distance``,
    ``enclosure``, ``inside``, ``outward_normals``; points are (N, 3) float64 m (2D: z = 0). ``keep``: a bool mask
    of ``surface.query_triangles()``'s triangles to query (None: all); without some of them the surface is open,
    so that only distances and ``outward_normals`` mean anything."""

    def __init__(self, surface: Surface, device=None, keep: np.ndarray | None = None):
        self.surface = surface
        self.device = resolve_device(device)
        points, triangles = surface.query_triangles()
        if keep is not None:
            triangles = triangles[keep]
        self.origin = 0.5 * (points.min(axis=0) + points.max(axis=0))  # m, (3,)
        self.reach = float(np.linalg.norm(np.ptp(points, axis=0)))  # m: the bounding box's diagonal
        self._points = wp.array((points - self.origin).astype(np.float32), dtype=wp.vec3, device=self.device)
        self._indices = wp.array(triangles.reshape(-1).astype(np.int32), dtype=wp.int32, device=self.device)
        self.mesh = wp.Mesh(points=self._points, indices=self._indices, support_winding_number=True)

    def _local(self, points: np.ndarray) -> tuple[wp.array, float]:
        local = np.asarray(points, dtype=np.float64).reshape(-1, 3) - self.origin
        far = float(np.max(np.abs(local))) if len(local) else 0.0
        max_dist = 2.0 * (far * np.sqrt(3.0) + self.reach) + 1.0  # m: beyond every face from every point
        return wp.array(local.astype(np.float32), dtype=wp.vec3, device=self.device), max_dist

    def _distance(self, points: np.ndarray, classify: bool) -> tuple[np.ndarray, np.ndarray | None]:
        n = len(points)
        distance = np.empty(n, dtype=np.float64)
        enclosure = np.empty(n, dtype=np.int8) if classify else None
        for start in range(0, n, CHUNK):
            part, max_dist = self._local(points[start:start + CHUNK])
            d = wp.empty(len(part), dtype=float, device=self.device)
            c = wp.empty(len(part) if classify else 1, dtype=wp.int8, device=self.device)
            wp.launch(_signed_distance_kernel, dim=len(part), inputs=[self.mesh.id, part, max_dist, int(classify)],
                      outputs=[d, c], device=self.device)
            distance[start:start + len(part)] = d.numpy()
            if classify:
                enclosure[start:start + len(part)] = c.numpy()
        return distance, enclosure

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Distance (N,) in m from each point to the surface, negative inside (winding number above 1/2)."""
        return self._distance(points, classify=False)[0]

    def enclosure(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(signed distance (N,) m, enclosure (N,) int8): 1 inside, 0 outside, 2 enclosed twice or more (the
        surface crosses itself or overlapping parts), -1 inside a part wound inside out."""
        return self._distance(points, classify=True)

    def inside(self, points: np.ndarray) -> np.ndarray:
        """Whether each point lies inside the surface, (N,) bool."""
        return self.signed_distance(points) < 0.0

    def outward_normals(self, points: np.ndarray, eps: float) -> np.ndarray:
        """Unit outward normals (N, 3) at points inside the surface: minus the gradient of the distance to the
        surface by central differences over ``eps`` m (module kernels: ridges average their faces, a point on
        the surface or midway between two opposite faces takes its nearest face's normal)."""
        out = np.empty((len(points), 3), dtype=np.float64)
        for start in range(0, len(points), CHUNK):
            part, max_dist = self._local(points[start:start + CHUNK])
            normals = wp.empty(len(part), dtype=wp.vec3, device=self.device)
            wp.launch(_outward_normal_kernel, dim=len(part),
                      inputs=[self.mesh.id, part, max_dist, float(eps), self.surface.dim], outputs=[normals],
                      device=self.device)
            out[start:start + len(part)] = normals.numpy()
        return out


def lattice_points(lower, upper, spacing, dim: int) -> list[np.ndarray]:
    """The coordinates along each of ``dim`` axes (a list of 1D float64 arrays, m) of a lattice of cell centres
    lower + (k + 1/2) spacing; ``spacing`` a number or one per axis; as many cells as cover [lower, upper]."""
    steps = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (dim,))
    axes = []
    for a in range(dim):
        count = max(1, int(np.ceil((upper[a] - lower[a]) / steps[a] - 1e-9)))
        axes.append(lower[a] + (np.arange(count) + 0.5) * steps[a])
    return axes


def lattice_slabs(axes: list[np.ndarray], dim: int, chunk: int = CHUNK):
    """The lattice of ``axes`` (``lattice_points``) as (N, 3) float64 point blocks (z = 0 in 2D) of at most about
    ``chunk`` points, slab by slab along the first axis, in the order of ``np.meshgrid(..., indexing="ij")``."""
    per_slab = int(np.prod([len(a) for a in axes[1:]]))
    slabs = max(1, chunk // max(per_slab, 1))
    for start in range(0, len(axes[0]), slabs):
        grids = np.meshgrid(axes[0][start:start + slabs], *axes[1:], indexing="ij")
        pts = np.zeros((grids[0].size, 3))
        for a in range(dim):
            pts[:, a] = grids[a].ravel()
        yield pts


def interior_points(surface: Surface, spacing: float, device=None, name: str = "mesh",
                    max_sites: int | None = None, max_bytes: float | None = None) -> np.ndarray:
    """The cell centres lower + (k + 1/2) dx of a lattice at ``spacing`` dx (m) over the surface's bounding box that
    lie inside it, (N, 3) float64 m (a fluid mesh's particles, an obstacle's interior). ``SceneTooLarge`` (a
    ValueError) if the box holds more than ``max_sites`` lattice sites, or the points inside would take more than
    ``max_bytes`` (None: no bound). ValueError naming ``name``
    where a lattice point is enclosed twice (a self-intersecting surface or overlapping parts) or lies in a part
    wound inside out (winding numbers 2 and -1; ``SurfaceQuery.enclosure``)."""
    axes = lattice_points(surface.lower, surface.upper, spacing, surface.dim)
    sites = math.prod(len(a) for a in axes)
    if max_sites is not None and sites > max_sites:  # before a single point is tested or stored
        raise SceneTooLarge(f"{name}: its bounding box holds {sites:,} lattice sites at spacing {spacing} m, more than "
                            f"the {max_sites:,} particles a scene can address; use a larger spacing or a smaller mesh")
    query = SurfaceQuery(surface, device)
    inside = []
    stored = 0
    for candidates in lattice_slabs(axes, surface.dim):
        _, enclosure = query.enclosure(candidates)
        bad = (enclosure == 2) | (enclosure == -1)
        if np.any(bad):
            where = candidates[int(np.argmax(bad)), :surface.dim].tolist()
            kind = "enclosed twice" if enclosure[np.argmax(bad)] == 2 else "inside a part wound inside out"
            raise ValueError(f"{name}: the surface crosses itself or has overlapping parts: the point {where} is "
                             f"{kind} (winding number {2 if kind == 'enclosed twice' else -1}); merge overlapping "
                             f"parts into one closed surface")
        inside.append(candidates[enclosure == 1])
        stored += len(inside[-1])
        if max_bytes is not None and stored * 24 > max_bytes:  # the (N, 3) float64 points
            raise SceneTooLarge(f"{name}: at least {stored:,} lattice points inside it at spacing {spacing} m, "
                                f"{stored * 24 / 2**30:.1f} GiB, more than the host memory allows "
                                f"({max_bytes / 2**30:.1f} GiB); use a larger spacing or a smaller mesh")
    return np.concatenate(inside)
