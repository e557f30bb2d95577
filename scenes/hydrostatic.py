"""Water at rest in a tank: the hydrostatic test. Pressure should be rho0 g (H - y) from the first frame."""

import warpsph as ws


def make_scene(dim: int = 2, width: float = 0.2, height: float = 0.1, spacing: float | None = None,
               side_walls: bool = True) -> ws.Scene:
    """dim: 2 or 3; width: tank width (and depth in 3D) in m; height: water depth H in m; spacing in m
    (default H/20 in 2D, H/10 in 3D). The tank is twice as high as the water. side_walls=False: the tank is
    periodic across (along x, and z in 3D; width a whole number of spacings), so the floor is the water's only wall:
    a resting layer without the corners where the surface meets a wall."""
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3; got {dim!r}")
    if not isinstance(side_walls, bool):
        raise ValueError(f"side_walls must be True or False; got {side_walls!r}")
    dim = int(dim)
    width, height = float(width), float(height)
    if spacing is None:
        spacing = height / 20.0 if dim == 2 else height / 10.0
    across = () if side_walls else (("x",) if dim == 2 else ("x", "z"))
    if dim == 2:
        scene = ws.Scene(dim=2, spacing=float(spacing), gravity=(0.0, -9.81), periodic=across)
        scene.add_tank(lower=(0.0, 0.0), upper=(width, 2.0 * height))
        scene.add_fluid_block(lower=(0.0, 0.0), upper=(width, height))
        return scene
    scene = ws.Scene(dim=3, spacing=float(spacing), gravity=(0.0, -9.81, 0.0), periodic=across)
    scene.add_tank(lower=(0.0, 0.0, 0.0), upper=(width, 2.0 * height, width))
    scene.add_fluid_block(lower=(0.0, 0.0, 0.0), upper=(width, height, width))
    return scene
