"""Mesh obstacles' boundary particles (warpsph.boundary.mesh): a box-shaped mesh gives the box obstacle's particles,
volumes and normals; a resting fluid sums to rho0 next to a mesh's flat faces, edges and corners; a sphere's wall
is layered parallel to its surface with normals out of it."""

import numpy as np
import pytest
from lattice import lattice_normalisation

import warpsph as ws
from warpsph import builder
from warpsph.boundary.mesh import sample_surface_solid
from warpsph.boundary.sampling import wall_layers
from warpsph.geometry import shapes
from warpsph.geometry.queries import SurfaceQuery
from warpsph.geometry.surface import make_surface

DX = 0.01


def box_mesh(lower, upper):
    """The box [lower, upper] as add_obstacle_mesh takes it: (vertices, faces) in 3D, its corners in 2D."""
    if len(lower) == 2:
        return [(lower[0], lower[1]), (upper[0], lower[1]), (upper[0], upper[1]), (lower[0], upper[1])]
    return shapes.box(lower, upper)


def obstacle_scene(dim, lower, upper, mesh, **placement):
    scene = ws.Scene(dim=dim, spacing=DX)
    scene.add_tank((0.0,) * dim, (0.2, 0.12, 0.1)[:dim])
    scene.add_fluid_block((0.0,) * dim, (0.05,) + (0.1, 0.1)[:dim - 1])
    if mesh:
        scene.add_obstacle_mesh(box_mesh(lower, upper) if mesh is True else mesh, **placement)
    else:
        scene.add_obstacle_box(lower, upper)
    return scene


def walls(scene, device="cpu"):
    model, _ = builder.build(scene, device=device)
    return (model.boundary_positions.numpy().astype(np.float64), model.boundary_volumes.numpy(),
            model.boundary_normals.numpy())


def in_order(points):
    return np.lexsort(np.round(points, 9).T)


@pytest.mark.parametrize("dim,lower,upper", [
    (3, (0.1, 0.0, 0.02), (0.16, 0.04, 0.1)),  # a multiple of dx on each axis, on the floor and a side wall
    (3, (0.1, 0.013, 0.02), (0.164, 0.056, 0.098)),  # not a multiple of dx: steps 1.07, 1.08, 0.975 dx
    (2, (0.1, 0.0), (0.16, 0.04)),
    (2, (0.1, 0.013), (0.164, 0.056)),
], ids=["3d", "3d-off-lattice", "2d", "2d-off-lattice"])
def test_box_shaped_mesh_gives_the_box_obstacles_particles(device, dim, lower, upper):
    """The same wall particles in the same order, bit for bit, with the same volumes, and normals equal within the
    central difference's float32 rounding (sizes with an even particle count per axis: no particle midway between
    two faces, where the box's normal takes the direction from its centre and the mesh's its nearest face's)."""
    box = walls(obstacle_scene(dim, lower, upper, mesh=False), device)
    mesh = walls(obstacle_scene(dim, lower, upper, mesh=True), device)
    assert len(mesh[0]) == len(box[0])
    np.testing.assert_array_equal(mesh[0], box[0])
    np.testing.assert_array_equal(mesh[1], box[1])
    np.testing.assert_allclose(mesh[2], box[2], atol=1e-3)  # float32 distances over a step of 1e-3 dx


def test_rotated_mesh_box_gives_the_same_wall():
    """A box mesh turned by a quaternion and placed gives the box's particles (float64 round-off of the rotation
    only): the rotation is applied as documented."""
    half = np.array([0.03, 0.02, 0.04])
    centre = np.array([0.13, 0.02, 0.06])
    # the rotation by 120 degrees about (1, 1, 1), x -> y -> z -> x, as a quaternion (x, y, z, w), maps the box of
    # half sizes (b, c, a) onto the box of half sizes (a, b, c)
    turned = shapes.box(-half[[1, 2, 0]], half[[1, 2, 0]])
    q = np.array([0.5, 0.5, 0.5, 0.5])
    box = walls(obstacle_scene(3, tuple(centre - half), tuple(centre + half), mesh=False))
    mesh = walls(obstacle_scene(3, None, None, mesh=turned, position=centre, rotation=q))
    order_b, order_m = in_order(box[0]), in_order(mesh[0])
    np.testing.assert_allclose(mesh[0][order_m], box[0][order_b], atol=1e-12)
    np.testing.assert_array_equal(mesh[1], box[1])


def wendland(r, h, dim):
    q = np.clip(r / h, 0.0, 1.0)
    norm = 7.0 / (np.pi * h * h) if dim == 2 else 21.0 / (2.0 * np.pi * h ** 3)
    return norm * (1.0 - q) ** 4 * (1.0 + 4.0 * q)


@pytest.mark.parametrize("dim", [2, 3])
def test_resting_fluid_sums_to_rest_density_beside_a_mesh(dim):
    """A closed tank filled with fluid around an L-shaped mesh solid in a corner (a convex edge, a concave edge
    against the fluid, faces against the tank's walls): every fluid particle's lattice sum
    V0 sum_j W_ij + sum_k V_k W_ik (Wendland C2, h = 2 dx, normalised on the lattice: V0 = dx^dim) is 1, i.e. the
    density sums to rho0."""
    size = 0.1 if dim == 2 else 0.06
    scene = ws.Scene(dim=dim, spacing=DX)
    scene.add_tank((0.0,) * dim, (size,) * dim)
    ell = [(0.0, 0.0), (0.05, 0.0), (0.05, 0.02), (0.03, 0.02), (0.03, 0.04), (0.0, 0.04)]  # in the x-y plane
    if dim == 2:
        scene.add_obstacle_mesh(ell)
        blocks = [((0.05, 0.0), (size, size)), ((0.03, 0.02), (0.05, size)), ((0.0, 0.04), (0.03, size))]
    else:  # the L extruded across z, its two caps against the tank's side walls
        from warpsph.geometry.mesh_files import triangulate
        n = len(ell)
        v = np.array([(x, y, z) for z in (0.0, size) for x, y in ell])
        caps = [list(range(n))[::-1], list(range(n, 2 * n))]
        sides = [[k, (k + 1) % n, (k + 1) % n + n, k + n] for k in range(n)]
        scene.add_obstacle_mesh((v, triangulate(v, caps + sides)))
        blocks = [((0.05, 0.0, 0.0), (size, size, size)), ((0.03, 0.02, 0.0), (0.05, size, size)),
                  ((0.0, 0.04, 0.0), (0.03, size, size))]
    for lo, hi in blocks:
        scene.add_fluid_block(lo, hi)
    model, state = builder.build(scene, device="cpu")
    h = model.support_radius
    assert model.particle_volume == pytest.approx(DX ** dim, rel=1e-12)
    scale = lattice_normalisation(wendland, h, DX, dim)
    assert model.config.kernel_scale == pytest.approx(scale, rel=1e-6)
    fluid = state.positions.numpy().astype(np.float64)
    wall = model.boundary_positions.numpy().astype(np.float64)
    volumes = model.boundary_volumes.numpy().astype(np.float64)
    sums = scale * np.array([model.particle_volume * wendland(np.linalg.norm(fluid - x, axis=1), h, dim).sum()
                             + (volumes * wendland(np.linalg.norm(wall - x, axis=1), h, dim)).sum() for x in fluid])
    np.testing.assert_allclose(sums, 1.0, atol=1e-5)


def test_sphere_wall_is_layered_along_its_surface(device):
    """Every particle of a sphere's wall lies in the middle of its layer, depth (k + 1/2) dx for k < layers, with
    its normal pointing out of the sphere (within the facets' tilt); a wall three layers deep with h = 3 dx."""
    centre, radius = np.array([0.1, 0.1, 0.1]), 0.06
    surface = make_surface(shapes.sphere(centre, radius, subdivisions=3), 3)
    query = SurfaceQuery(surface, device)
    for ratio in (2.0, 3.0):
        layers = wall_layers(ratio * DX, DX)
        points, normals, factor = sample_surface_solid(surface, DX, layers, device)
        depth = -query.signed_distance(points) / DX
        k = np.floor(depth)
        np.testing.assert_allclose(depth - k, 0.5, atol=2e-3)
        assert k.min() == 0 and k.max() == layers - 1
        radial = (points - centre) / np.linalg.norm(points - centre, axis=1, keepdims=True)
        assert np.min(np.einsum("ij,ij->i", normals, radial)) > np.cos(np.radians(8.0))
        assert factor == pytest.approx(1.0, abs=0.1)
        # one particle per lattice cell of the shell: the shell's volume over dx^3, within the lattice's noise
        r_in, r_out = radius * np.cos(np.radians(3.0)) - layers * DX, radius * np.cos(np.radians(3.0))
        assert len(points) == pytest.approx(4.0 / 3.0 * np.pi * (r_out ** 3 - r_in ** 3) / DX ** 3, rel=0.1)


def test_normals_leave_out_faces_on_the_tank_walls():
    """A ramp on the floor: its bottom layer's normals come from the slope and the ends, not from the floor face
    (which faces no fluid), as for a box standing on the floor; away from a tank they do point down."""
    surface = make_surface(shapes.ramp((0.1, 0.0, 0.02), (0.2, 0.05, 0.08)), 3)
    tank = ((0.0, 0.0, 0.0), (0.3, 0.1, 0.1))
    points, normals, _ = sample_surface_solid(surface, DX, 2, "cpu", tank=tank)
    free_points, free_normals, _ = sample_surface_solid(surface, DX, 2, "cpu")
    np.testing.assert_array_equal(points[points[:, 1] > 0.02], free_points[free_points[:, 1] > 0.02])
    assert np.all(normals[:, 1] > -0.5)
    assert np.sum(free_normals[:, 1] < -0.5) > 10
    scene = ws.Scene(dim=3, spacing=DX)  # the builder passes the tank
    scene.add_tank(*tank)
    scene.add_fluid_block((0.0, 0.0, 0.0), (0.05, 0.05, 0.1))
    scene.add_obstacle_mesh(shapes.ramp((0.1, 0.0, 0.02), (0.2, 0.05, 0.08)))
    positions, _, model_normals = walls(scene)  # the model holds the walls in cell order: match by position
    index = {tuple(p): k for k, p in enumerate(np.round(positions, 6))}
    rows = [index[tuple(p)] for p in np.round(points, 6)]
    np.testing.assert_allclose(model_normals[rows], normals, atol=1e-6)
