"""``CapturableGrid``: a hash grid's descriptor copied to a device buffer and back (the restore after builds inside
captured CUDA graphs, warpsph.neighbours.grid)."""

import numpy as np
import warp as wp

from warpsph.neighbours.grid import CapturableGrid, copy_descriptor, descriptor_snapshot
from warpsph.neighbours.hash_cells import grid_cell_width_inv


@wp.kernel
def cell_width_inverse(grid: wp.uint64, out: wp.array(dtype=float)):
    out[0] = grid_cell_width_inv(grid)


def inverse_width(grid, device) -> float:
    out = wp.zeros(1, dtype=float, device=device)
    wp.launch(cell_width_inverse, 1, inputs=[grid.id, out], device=device)
    return float(out.numpy()[0])


def test_a_descriptor_copied_out_and_back_restores_the_grid(device):
    points = wp.array(np.random.default_rng(0).random((200, 3)).astype(np.float32), dtype=wp.vec3, device=device)
    a, b = wp.HashGrid(8, 8, 8, device=device), wp.HashGrid(8, 8, 8, device=device)
    a.build(points, 0.25)
    b.build(points, 0.5)
    a_copy, b_copy = descriptor_snapshot(device), descriptor_snapshot(device)
    wp.launch(copy_descriptor, 1, inputs=[a.id, a_copy.ptr], device=device)
    wp.launch(copy_descriptor, 1, inputs=[b.id, b_copy.ptr], device=device)
    assert inverse_width(b, device) == np.float32(1.0) / np.float32(0.5)
    wp.launch(copy_descriptor, 1, inputs=[a_copy.ptr, b.id], device=device)  # b reads as a now
    assert inverse_width(b, device) == np.float32(1.0) / np.float32(0.25)
    wp.launch(copy_descriptor, 1, inputs=[b_copy.ptr, b.id], device=device)  # and as itself again (it owns its
    assert inverse_width(b, device) == np.float32(1.0) / np.float32(0.5)     # arrays when it is freed)


def test_builds_keep_a_snapshot_on_cuda_only(device):
    grid = CapturableGrid(wp.HashGrid(4, 4, 4, device=device))
    grid.build(wp.zeros(10, dtype=wp.vec3, device=device), 0.1)
    assert (grid.snapshot is not None) == wp.get_device(device).is_cuda
