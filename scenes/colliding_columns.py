"""Two water columns thrown at each other (2D or 3D, no pool): a head-on collision for stress tests."""

import warpsph as ws


def make_scene(dim: int = 2, width: float = 0.3, column_width: float = 0.04, column_height: float = 0.06,
               speed: float = 1.5, spacing: float = 0.005) -> ws.Scene:
    """dim: 2 or 3; width: tank width in m (the tank is as high as wide, and 4 column widths deep in 3D);
    column_width, column_height: each column's size in m; speed: each column's initial speed towards the other in
    m/s (the closing speed is twice that); spacing in m. The columns stand on the floor, a quarter of the tank from
    either wall."""
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3; got {dim!r}")
    dim = int(dim)
    width, cw, ch, speed = float(width), float(column_width), float(column_height), float(speed)
    left = (0.25 * width - 0.5 * cw, 0.25 * width + 0.5 * cw)
    right = (0.75 * width - 0.5 * cw, 0.75 * width + 0.5 * cw)
    if dim == 2:
        scene = ws.Scene(dim=2, spacing=float(spacing), gravity=(0.0, -9.81))
        scene.add_tank((0.0, 0.0), (width, width))
        scene.add_fluid_block((left[0], 0.0), (left[1], ch), velocity=(speed, 0.0))
        scene.add_fluid_block((right[0], 0.0), (right[1], ch), velocity=(-speed, 0.0))
        return scene
    depth = 4.0 * cw
    scene = ws.Scene(dim=3, spacing=float(spacing), gravity=(0.0, -9.81, 0.0))
    scene.add_tank((0.0, 0.0, 0.0), (width, width, depth))
    scene.add_fluid_block((left[0], 0.0, 0.0), (left[1], ch, depth), velocity=(speed, 0.0, 0.0))
    scene.add_fluid_block((right[0], 0.0, 0.0), (right[1], ch, depth), velocity=(-speed, 0.0, 0.0))
    return scene
