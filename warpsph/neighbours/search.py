"""The neighbour structures one step builds and its passes read: the fluid's hash grid on x_n, the optional
per-step neighbour list, and the ``Neighbours`` struct the loop engine's loops take."""

from __future__ import annotations

from .engine import make_neighbours
from .grid import NeighbourGrid
from .neighbour_list import NeighbourList, default_capacity, skin_list_capacity


class NeighbourSearch:
    """Builds the neighbours of N fluid particles of ``model`` once per step (``build``).

    Attributes:
        grid: ``NeighbourGrid`` (``wp.HashGrid``, reserved for N points), rebuilt on every step's positions
        neighbour_list: the ``NeighbourList`` (``SolverConfig.neighbour_list``), or None
        loop_args: the ``Neighbours`` struct of the grid, the list and the model's walls (built once)
    """

    def __init__(self, model, particle_count: int):
        cfg = model.config
        self.grid = NeighbourGrid(model.grid_dims, model.support_radius, particle_count, model.device)
        self.neighbour_list = None
        if cfg.neighbour_list:
            n = model.numerics
            ratio = model.support_radius / model.spacing
            capacity = n.neighbour_capacity or default_capacity(ratio, model.dim)
            self.neighbour_list = NeighbourList(cfg, particle_count, capacity, model,
                                                skin=n.neighbour_skin * model.support_radius,
                                                skin_capacity=skin_list_capacity(n.neighbour_capacity, ratio,
                                                                                 n.neighbour_skin, model.dim))
        self.loop_args = make_neighbours(self.grid.id, model, self.neighbour_list)
        self._walls_move = model.moving is not None

    def build(self, positions, gather=None) -> None:
        """The grid (and the list) on ``positions`` (wp.array(vec3, (N,)), m); where solids move, the list rescans the
        walls' grid as the solids' last update left it (``warpsph.boundary.moving``). ``gather``: the list's
        ``NeighbourList.build`` argument (a per-particle pass fused into its first launch); only with the list."""
        if gather is not None and self.neighbour_list is None:
            raise ValueError("NeighbourSearch.build: gather needs the neighbour list")
        self.grid.build(positions)
        if self.neighbour_list is not None:
            if self._walls_move:
                self.neighbour_list.refresh_walls()
            self.neighbour_list.build(self.grid.id, positions, gather)
