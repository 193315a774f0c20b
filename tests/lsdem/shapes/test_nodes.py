"""Surface nodes: area weights against analytic areas (whole surfaces and parts of them), positions
against the analytic surfaces, spacing uniformity, node count from a spacing, reproducibility.

Shapes: a sphere of radius 10h, an ellipsoid (12h, 8h, 5h) and a torus (R = 10h, r = 4h), which is
neither convex nor star-shaped.
"""

import numpy as np
import pytest
from _naive_shapes import (
    ellipsoid_area,
    ellipsoid_area_carlson,
    ellipsoid_distance_bruteforce,
    nearest_neighbour_distances,
    sphere_signed_distance,
    torus_area,
    torus_signed_distance,
    torus_volume,
)

from lsdem import LevelSet, Shape, ShapeError
from lsdem.shapes.nodes import HEX_AREA, node_count_for_spacing, project_to_surface, surface_nodes

H = 1.0
SEMI = np.array([12.0, 8.0, 5.0])
R_TORUS, r_TORUS = 10.0 * H, 4.0 * H


@pytest.fixture(scope="module")
def sphere():
    return Shape.from_level_set(LevelSet.sphere(10 * H, H), 500)


@pytest.fixture(scope="module")
def ellipsoid():
    return Shape.from_level_set(LevelSet.ellipsoid(SEMI, H), 500)


@pytest.fixture(scope="module")
def torus():
    def f(p):
        return np.hypot(np.hypot(p[..., 0], p[..., 1]) - R_TORUS, p[..., 2]) - r_TORUS

    extent = np.array([R_TORUS + r_TORUS, R_TORUS + r_TORUS, r_TORUS])
    return Shape.from_level_set(LevelSet.from_implicit(f, -extent - H, extent + H, H), 600)


def _cv(values):
    return float(np.std(values) / np.mean(values))


# ----------------------------------------------------------------------------- area weights
def test_area_weights_sum_to_the_analytic_area(sphere, ellipsoid, torus):
    # the reference area: Legendre's and Carlson's forms agree (851.21 h^2)
    assert ellipsoid_area(SEMI) == pytest.approx(ellipsoid_area_carlson(SEMI), rel=1e-12)
    assert ellipsoid_area(SEMI) == pytest.approx(851.2099, abs=1e-3)
    assert sphere.node_areas.sum() == pytest.approx(4 * np.pi * 100 * H**2, rel=0.01)
    assert ellipsoid.node_areas.sum() == pytest.approx(ellipsoid_area(SEMI), rel=0.01)
    assert torus.node_areas.sum() == pytest.approx(torus_area(R_TORUS, r_TORUS), rel=0.01)
    assert torus.volume == pytest.approx(torus_volume(R_TORUS, r_TORUS), rel=0.005)
    for shape in (sphere, ellipsoid, torus):
        assert np.all(shape.node_areas > 0)
        assert shape.node_areas.sum() == pytest.approx(shape.surface_area, rel=1e-12)
        # Voronoi cells of evenly spread nodes have similar areas
        assert _cv(shape.node_areas) < 0.3


def test_area_weights_are_local(sphere, torus):
    # a spherical cap z > 5h has area 2 pi R (R - 5h); the partition is exact up to the cells
    # cut by the cap's rim
    cap = sphere.nodes[:, 2] > 5 * H
    assert sphere.node_areas[cap].sum() == pytest.approx(2 * np.pi * 10 * 5 * H**2, rel=0.05)
    # torus: the outer half of the tube (distance from the axis > R) has area 2 pi r (pi R + 2 r),
    # the inner half 2 pi r (pi R - 2 r); weights do not leak across the hole
    body_axis = np.argmax(torus.inertia)  # the symmetry axis has the largest moment
    other = [a for a in range(3) if a != body_axis]
    rho = np.linalg.norm(torus.nodes[:, other], axis=1)
    outer = rho > R_TORUS
    outer_area = 2 * np.pi * r_TORUS * (np.pi * R_TORUS + 2 * r_TORUS)
    inner_area = 2 * np.pi * r_TORUS * (np.pi * R_TORUS - 2 * r_TORUS)
    assert torus.node_areas[outer].sum() == pytest.approx(outer_area, rel=0.03)
    assert torus.node_areas[~outer].sum() == pytest.approx(inner_area, rel=0.03)


# ----------------------------------------------------------------------------- positions and normals
def test_nodes_lie_on_the_analytic_surface(sphere, ellipsoid, torus):
    # The nodes sit on the zero set of the trilinear field. With plain distance samples it lies
    # inside a convex surface by h^2/12 times the laplacian on average (up to 0.025 h on the
    # sphere, 0.043 h on the torus, 0.073 h on the rim of the ellipsoid, whose radius of curvature
    # is 2.1 h); the grids are compensated for that, which leaves a residual of zero mean over each
    # cell. Measured: at most 0.014 h (sphere), 0.021 h (torus), 0.030 h (ellipsoid, 98 % of the
    # nodes within 0.02 h).
    d_sphere = sphere_signed_distance(sphere.nodes, 10 * H)
    assert np.abs(d_sphere).max() < 0.025 * H
    axis = np.argmax(torus.inertia)
    body = torus.nodes[:, [a for a in range(3) if a != axis] + [axis]]
    assert np.abs(torus_signed_distance(body, R_TORUS, r_TORUS)).max() < 0.035 * H
    d_ellipsoid = np.abs(ellipsoid_distance_bruteforce(ellipsoid.nodes, SEMI))
    assert np.mean(d_ellipsoid < 0.025 * H) > 0.95
    assert d_ellipsoid.max() < 0.05 * H
    # and they cover the whole surface: no direction is left far from a node
    assert np.abs(sphere.nodes).max(axis=0) == pytest.approx(10 * H, abs=0.5 * H)


def test_node_normals_are_the_analytic_normals(sphere, ellipsoid):
    # normals come from the central-difference gradient of the grid, interpolated (second order);
    # the gradient of the trilinear interpolant would be off by up to h kappa / 2 rad (3 degrees
    # on this sphere, 14 degrees on the rim of this ellipsoid, kappa = 0.48/h)
    radial = sphere.nodes / np.linalg.norm(sphere.nodes, axis=1, keepdims=True)
    angle = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", sphere.node_normals, radial), -1, 1)))
    assert angle.max() < 0.5
    normal = ellipsoid.nodes / SEMI**2
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    angle = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", ellipsoid.node_normals, normal), -1, 1)))
    assert angle.mean() < 1.0 and angle.max() < 3.0
    np.testing.assert_allclose(np.linalg.norm(ellipsoid.node_normals, axis=1), 1.0, atol=1e-12)


# ----------------------------------------------------------------------------- spacing
def test_node_spacing_is_uniform(sphere, ellipsoid, torus):
    # coefficient of variation of nearest-neighbour distances (brute force) below 0.15
    for shape in (sphere, ellipsoid, torus):
        nn = nearest_neighbour_distances(shape.nodes)
        assert _cv(nn) < 0.15
        assert nn.min() > 0.4 * nn.mean()  # no clusters


@pytest.mark.parametrize("node_spacing", [1.0 * H, 2.0 * H])
def test_node_spacing_option_gives_the_hexagonal_count(node_spacing):
    shape = Shape.from_level_set(LevelSet.sphere(10 * H, H), node_spacing=node_spacing)
    # a hexagonal arrangement of spacing s gives each node (sqrt(3) / 2) s^2 of the surface
    expected = 4 * np.pi * 100 * H**2 / (np.sqrt(3) / 2 * node_spacing**2)
    assert shape.n_nodes == pytest.approx(expected, rel=0.1)
    # Poisson-disk nodes are less regular than a hexagonal lattice: the mean gap is 0.7-0.9 s
    assert 0.7 < nearest_neighbour_distances(shape.nodes).mean() / node_spacing < 0.9


def test_node_count_for_spacing_by_hand():
    assert pytest.approx(0.8660254037844386) == HEX_AREA
    assert node_count_for_spacing(100.0, 1.0) == 115  # 100 / 0.866 = 115.47
    assert node_count_for_spacing(100.0, 2.0) == 29  # 100 / 3.464 = 28.87
    assert node_count_for_spacing(1.0, 1.0) == 4  # never fewer than 4


# ----------------------------------------------------------------------------- mechanics
def test_nodes_are_reproducible_and_seeded():
    ls = LevelSet.ellipsoid([6.0, 5.0, 4.0], H)
    a = Shape.from_level_set(ls, 120, seed=3)
    b = Shape.from_level_set(ls, 120, seed=3)
    c = Shape.from_level_set(ls, 120, seed=4)
    np.testing.assert_array_equal(a.nodes, b.nodes)
    np.testing.assert_array_equal(a.node_areas, b.node_areas)
    assert not np.allclose(a.nodes, c.nodes)
    assert a.n_nodes == c.n_nodes == 120


def test_project_to_surface_moves_points_onto_the_sphere():
    ls = LevelSet.sphere(10 * H, H)
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(200, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    points = directions * rng.uniform(8.5, 11.5, (200, 1)) * H
    projected, normals = project_to_surface(ls, points)
    assert np.abs(ls.evaluate(projected)[0]).max() < 1e-6 * H
    assert np.abs(np.linalg.norm(projected, axis=1) - 10 * H).max() < 0.05 * H
    # Newton steps along the gradient keep each point on its own ray
    np.testing.assert_allclose(np.einsum("ij,ij->i", normals, directions), 1.0, atol=2e-3)


def test_bad_node_requests():
    ls = LevelSet.sphere(5 * H, H)
    with pytest.raises(ShapeError, match="n_nodes must be at least 4; got 3"):
        surface_nodes(ls, ls.to_mesh(), 3, 100.0)
    with pytest.raises(ShapeError, match="give n_nodes or node_spacing, not both"):
        Shape.from_level_set(ls, 100, node_spacing=1.0)
