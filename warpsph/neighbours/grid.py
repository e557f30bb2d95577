"""Neighbour search: a thin owner of ``wp.HashGrid`` with cells of the support radius.

Warp's hash grid folds cell coordinates modulo its dimensions, so the grid is sized to cover the domain at the
query radius (capped, see ``grid_dimensions``); in 2D it has depth 1.

Grids rebuilt inside captured CUDA graphs are built through ``CapturableGrid``. Warp 1.20.1's ``HashGrid.build``
ends by copying the grid's descriptor (its array pointers, cell width and counts) from one host buffer that every build
shares, so a graph replays that copy with whatever descriptor the host built last: with two grids rebuilt in one
substep (fluid and moving walls) the walls' grid replayed as the fluid's, and a graph replayed after another
simulation's build would take that one's. The descriptor does not change between builds of a grid of fixed
capacity, so ``CapturableGrid`` copies it to a device buffer after each build outside a capture and back after each
build inside one.
"""

from __future__ import annotations

import math

import warp as wp

#: largest number of cells we allocate (Warp's HashGrid keeps one start/end index pair per cell)
MAX_CELLS = 1 << 24

#: bytes kept for a snapshot of Warp's hash-grid descriptor (sizeof(wp::HashGrid) is 88 in Warp 1.20.1)
DESCRIPTOR_BYTES = 256


@wp.func_native("""
const unsigned char* from = (const unsigned char*)source;
unsigned char* to = (unsigned char*)target;
for (int k = 0; k < (int)sizeof(wp::HashGrid); ++k) to[k] = from[k];
""")
def copy_grid_descriptor(source: wp.uint64, target: wp.uint64): ...


@wp.func_native("return (int)sizeof(wp::HashGrid);")
def grid_descriptor_size() -> int: ...


@wp.kernel(enable_backward=False)
def copy_descriptor(source: wp.uint64, target: wp.uint64):
    """The descriptor bytes at ``source`` to ``target`` (device addresses: a ``wp.HashGrid.id`` or a snapshot's
    ``ptr``)."""
    copy_grid_descriptor(source, target)


@wp.kernel(enable_backward=False)
def descriptor_size(size: wp.array(dtype=wp.int32)):
    size[0] = grid_descriptor_size()


def descriptor_snapshot(device) -> wp.array:
    """A device buffer for ``CapturableGrid``'s snapshots (uint8, (DESCRIPTOR_BYTES,)), checked against this Warp's
    descriptor size."""
    size = wp.zeros(1, dtype=wp.int32, device=device)
    wp.launch(descriptor_size, 1, inputs=[size], device=device)
    nbytes = int(size.numpy()[0])
    if nbytes > DESCRIPTOR_BYTES:
        raise RuntimeError(f"Warp's hash-grid descriptor has {nbytes} bytes, more than the "
                           f"{DESCRIPTOR_BYTES} kept for it (warpsph.neighbours.grid.DESCRIPTOR_BYTES)")
    return wp.zeros(DESCRIPTOR_BYTES, dtype=wp.uint8, device=device)


class CapturableGrid:
    """Builds of one ``wp.HashGrid`` that captured CUDA graphs replay correctly (module docstring): on CUDA the
    grid's descriptor is snapshot on the device after every build outside a capture (and by ``save``) and restored
    after every build inside one, once a snapshot exists.

    Attributes:
        grid: the ``wp.HashGrid``
        snapshot: wp.array(uint8, (DESCRIPTOR_BYTES,)) on CUDA, else None
    """

    def __init__(self, grid: wp.HashGrid):
        self.grid = grid
        self.snapshot = descriptor_snapshot(grid.device) if grid.device.is_cuda else None
        self._saved = False

    def save(self) -> None:
        """Snapshots the descriptor as it is now (after a build outside a capture)."""
        if self.snapshot is not None:
            wp.launch(copy_descriptor, 1, inputs=[self.grid.id, self.snapshot.ptr], device=self.grid.device)
            self._saved = True

    def build(self, points: wp.array, radius: float) -> None:
        """``grid.build(points, radius)`` (points m, radius the cell width in m), then the snapshot's save or
        restore."""
        self.grid.build(points, radius)
        if self.snapshot is None:
            return
        if not self.grid.device.is_capturing:
            self.save()
        elif self._saved:
            wp.launch(copy_descriptor, 1, inputs=[self.snapshot.ptr, self.grid.id], device=self.grid.device)


def grid_dimensions(lower, upper, cell_size: float, dim: int) -> tuple[int, int, int]:
    """Cells per axis to cover the box [lower, upper] (m, 3 entries) with cubes of ``cell_size`` (m)."""
    dims = [max(1, int(math.ceil((upper[a] - lower[a]) / cell_size)) + 2) for a in range(3)]
    if dim == 2:
        dims[2] = 1
    while dims[0] * dims[1] * dims[2] > MAX_CELLS:
        dims = [max(1, d // 2) if d > 1 else 1 for d in dims]
    return tuple(dims)


class NeighbourGrid:
    """A hash grid rebuilt on the particle positions every substep.

    Attributes:
        grid: the ``wp.HashGrid``; pass ``grid.id`` to kernels and query it with ``wp.hash_grid_query``
        radius: cell size and query radius in m (the kernel support radius h)
    """

    def __init__(self, dims: tuple[int, int, int], radius: float, capacity: int, device):
        self.grid = wp.HashGrid(*dims, device=device)
        self.radius = float(radius)
        if capacity:
            self.grid.reserve(capacity)
        self._builds = CapturableGrid(self.grid)

    @property
    def id(self):
        return self.grid.id

    def build(self, positions: wp.array) -> None:
        self._builds.build(positions, self.radius)
