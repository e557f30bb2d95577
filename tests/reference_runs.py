"""Reference runs: small scenes over the solvers' configurations, stepped for a fixed simulated time on the CPU.

``tests/data/reference_runs.npz`` holds their final positions, velocities, densities and pressures (in id order),
their substep counts and clamp counts, as the solvers computed them when the file was written. The test
``test_reference_runs.py`` reruns each configuration and requires the same bits: a change to how the code is
organised must not change a result. Regenerate the file (``python tools/record_reference_runs.py``) only for a change
that is meant to change the physics, and say so in its commit.
"""

from __future__ import annotations

import numpy as np

import warpsph as ws

#: simulated time of every reference run, s
DURATION = 0.06


def dam_break(dim: int, obstacle: bool = False) -> ws.Scene:
    """A 0.1 m wide, 0.2 m high column in a 0.4 m tank (3D: 0.06 m deep; 2D spacing 0.01 m, 3D 0.02 m), optionally
    with a box on the floor next to it, which the toe of the flow reaches within DURATION."""
    if dim == 2:
        scene = ws.Scene(dim=2, spacing=0.01, kinematic_viscosity=1e-6)
        scene.add_tank((0.0, 0.0), (0.4, 0.3))
        scene.add_fluid_block((0.0, 0.0), (0.1, 0.2))
        if obstacle:
            scene.add_obstacle_box((0.11, 0.0), (0.15, 0.03))
        return scene
    scene = ws.Scene(dim=3, spacing=0.02, kinematic_viscosity=1e-6)
    scene.add_tank((0.0, 0.0, 0.0), (0.4, 0.3, 0.06))
    scene.add_fluid_block((0.0, 0.0, 0.0), (0.1, 0.2, 0.06))
    if obstacle:
        scene.add_obstacle_box((0.12, 0.0, 0.0), (0.16, 0.04, 0.06))
    return scene


def channel(dim: int, spacing: float = 0.01) -> ws.Scene:
    """A channel periodic along x (and z in 3D) with walls below and above, driven by gravity along x."""
    if dim == 2:
        scene = ws.Scene(dim=2, spacing=spacing, gravity=(2.0, 0.0), kinematic_viscosity=1e-3, periodic=("x",))
        scene.add_tank((0.0, 0.0), (0.08, 0.06))
        scene.add_fluid_block((0.0, 0.0), (0.08, 0.06))
        return scene
    scene = ws.Scene(dim=3, spacing=spacing, gravity=(2.0, -9.81, 0.0), kinematic_viscosity=1e-3,
                     periodic=("x", "z"))
    scene.add_tank((0.0, 0.0, 0.0), (0.06, 0.1, 0.06))
    scene.add_fluid_block((0.0, 0.0, 0.0), (0.06, 0.05, 0.06))
    return scene


def free_column(dim: int = 2) -> ws.Scene:
    """A column without walls or viscosity falling freely (no wall term, no viscous term compiled)."""
    scene = ws.Scene(dim=dim, spacing=0.02, kinematic_viscosity=0.0)
    scene.add_fluid_block((0.0,) * dim, (0.1, 0.2) + ((0.06,) if dim == 3 else ()))
    return scene


SEED = dict(kernel="mueller2003", state_equation="mueller2003", pressure_force="mueller2003", density="summation",
            gradient_correction=False, wall_artificial_viscosity=True, wall_impact_pressure=False)

#: name -> (scene factory, solver, numerics keywords)
RUNS = {
    "wcsph_2d": (lambda: dam_break(2), "wcsph", {}),
    "wcsph_2d_grid_queries": (lambda: dam_break(2), "wcsph", {"neighbour_list": False}),
    "wcsph_2d_wall_gather": (lambda: dam_break(2), "wcsph", {"wall_sums": "gather"}),
    "wcsph_2d_summation": (lambda: dam_break(2), "wcsph", {"density": "summation"}),
    "wcsph_2d_seed": (lambda: dam_break(2), "wcsph", SEED),
    "wcsph_2d_seed_grid_queries": (lambda: dam_break(2), "wcsph", {**SEED, "neighbour_list": False}),
    "wcsph_2d_cubic_full_wall_term": (lambda: dam_break(2), "wcsph",
                                      {"kernel": "cubic", "wall_artificial_viscosity": True,
                                       "wall_impact_pressure": False, "boundary_density": "akinci2012"}),
    "wcsph_2d_walls_at_rest": (lambda: dam_break(2), "wcsph", {"wall_velocity": "rest", "alpha": 0.0}),
    "wcsph_2d_verlet_skin": (lambda: dam_break(2), "wcsph", {"neighbour_skin": 0.2}),
    "wcsph_2d_obstacle": (lambda: dam_break(2, obstacle=True), "wcsph", {}),
    "wcsph_2d_periodic": (lambda: channel(2), "wcsph", {"c0": 5.0}),
    "wcsph_2d_periodic_grid_queries": (lambda: channel(2), "wcsph", {"c0": 5.0, "neighbour_list": False,
                                                                     "wall_sums": "gather"}),
    "wcsph_2d_free_column": (lambda: free_column(2), "wcsph", {"alpha": 0.0, "c0": 20.0}),
    "wcsph_3d": (lambda: dam_break(3), "wcsph", {}),
    "wcsph_3d_grid_queries": (lambda: dam_break(3), "wcsph", {"neighbour_list": False, "wall_sums": "gather"}),
    "wcsph_3d_obstacle": (lambda: dam_break(3, obstacle=True), "wcsph", {"clamp_negative_pressure": True}),
    "wcsph_3d_periodic": (lambda: channel(3), "wcsph", {}),
    "dfsph_2d": (lambda: dam_break(2), "dfsph", {}),
    "dfsph_2d_grid_queries": (lambda: dam_break(2), "dfsph", {"neighbour_list": False}),
    "dfsph_2d_recomputed_gradients": (lambda: dam_break(2), "dfsph", {"gradient_cache": False}),
    "dfsph_2d_options": (lambda: dam_break(2), "dfsph", {"wall_pressure": "akinci2012", "warm_start": False,
                                                         "divergence_solve": False, "min_iterations": 2,
                                                         "wall_impact_pressure": False,
                                                         "wall_artificial_viscosity": "normal"}),
    "dfsph_2d_seed_kernel": (lambda: dam_break(2), "dfsph", {"kernel": "mueller2003", "gradient_correction": False}),
    "dfsph_2d_verlet_skin": (lambda: dam_break(2), "dfsph", {"neighbour_skin": 0.2, "wall_sums": "gather"}),
    "dfsph_2d_obstacle": (lambda: dam_break(2, obstacle=True), "dfsph", {}),
    "dfsph_2d_periodic": (lambda: channel(2), "dfsph", {"c0": 5.0}),
    "dfsph_3d": (lambda: dam_break(3), "dfsph", {}),
    "dfsph_3d_grid_queries": (lambda: dam_break(3), "dfsph", {"neighbour_list": False}),
    "dfsph_3d_periodic": (lambda: channel(3), "dfsph", {}),
}

#: the runs left unmarked (the others are marked slow: ``-m "not slow"`` leaves them out): both solvers, 2D and 3D, the
#: neighbour list and grid queries, periodic images, an obstacle and the seed's formulas
QUICK_RUNS = ("wcsph_2d", "wcsph_2d_grid_queries", "wcsph_2d_seed", "wcsph_2d_periodic", "wcsph_3d",
              "wcsph_2d_obstacle", "dfsph_2d", "dfsph_2d_grid_queries", "dfsph_2d_periodic", "dfsph_3d")

FIELDS = ("positions", "velocities", "densities", "pressures")


def run(name: str, device: str = "cpu") -> dict:
    """Builds and runs reference run ``name`` for DURATION s; returns its fields (id order) and counters."""
    make, solver, numerics = RUNS[name]
    # the per-substep list unless a run names its skin: the stored results pin the list built anew every substep
    sim = make().build(device=device, solver=solver, **{"neighbour_skin": 0.0, **numerics})
    sim.advance(DURATION)
    out = {field: getattr(sim, field)() for field in FIELDS}
    out["substeps"] = np.array(sim.substeps)
    out["clamped"] = np.array(sim.clamped_count)
    return out
