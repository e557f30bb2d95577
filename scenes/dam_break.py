"""Dam break after Martin & Moyce (1952): a water column ``a`` wide and ``height_ratio * a`` high against the back
wall (x = 0) of a tank ``6 a`` long, released at t = 0.

Dimensionless front Z = x_front / a against T = t sqrt(2 g / a) (for n^2 = height_ratio = 2), see
warpsph/validation/data/README.md. Raise the resolution with ``--set spacing=...`` (m).
"""

import warpsph as ws


def make_scene(dim: int = 3, a: float = 0.1, height_ratio: float = 2.0, spacing: float | None = None,
               depth: float | None = None) -> ws.Scene:
    """dim: 2 or 3; a: column width in m; height_ratio: column height over width (n^2); spacing: particle spacing in
    m (default a/10 in 3D, a/25 in 2D: finishes on a 2-core CPU in under two minutes); depth: tank and column extent
    along z in 3D (default a/2)."""
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3; got {dim!r}")
    dim = int(dim)
    a = float(a)
    height = float(height_ratio) * a
    if spacing is None:
        spacing = a / 10.0 if dim == 3 else a / 25.0
    spacing = float(spacing)
    tank_height = 1.5 * height
    if dim == 2:
        scene = ws.Scene(dim=2, spacing=spacing, gravity=(0.0, -9.81), rest_density=1000.0, kinematic_viscosity=1e-6)
        scene.add_tank(lower=(0.0, 0.0), upper=(6.0 * a, tank_height))
        scene.add_fluid_block(lower=(0.0, 0.0), upper=(a, height))
        return scene
    depth = a / 2.0 if depth is None else float(depth)
    scene = ws.Scene(dim=3, spacing=spacing, gravity=(0.0, -9.81, 0.0), rest_density=1000.0, kinematic_viscosity=1e-6)
    scene.add_tank(lower=(0.0, 0.0, 0.0), upper=(6.0 * a, tank_height, depth))
    scene.add_fluid_block(lower=(0.0, 0.0, 0.0), upper=(a, height, depth))
    return scene
