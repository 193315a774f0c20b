"""Shape descriptors against closed-form values: spheres, ellipsoids, a box, a torus, and
hand-checked Zingg classes."""

import numpy as np
import pytest
import trimesh
from _naive_shapes import (
    ellipsoid_area,
    ellipsoid_volume,
    random_rotation,
    torus_hull_volume,
    torus_volume,
)

from lsdem import LevelSet, Shape
from lsdem.shapes.descriptors import ZINGG_THRESHOLD, principal_curvatures_max, zingg_class
from lsdem.shapes.nodes import project_to_surface

H = 1.0
SEMI = np.array([12.0, 8.0, 5.0])


def _wadell(volume, area):
    """Wadell's sphericity: area of the sphere of the same volume over the actual area."""
    radius = (3 * volume / (4 * np.pi)) ** (1 / 3)
    return 4 * np.pi * radius**2 / area


def _rotated_ellipsoid(semi, seed):
    rotation, centre = random_rotation(seed), np.array([0.4, -0.3, 0.2])
    semi = np.asarray(semi, dtype=np.float64)
    return LevelSet.from_implicit(
        lambda p: np.sqrt(np.sum((((p - centre) @ rotation) / semi) ** 2, axis=-1)) - 1,
        centre - semi.max() - H,
        centre + semi.max() + H,
        H,
    )


@pytest.fixture(scope="module")
def sphere():
    return Shape.from_level_set(LevelSet.sphere(10 * H, H), 300)


@pytest.fixture(scope="module")
def ellipsoid():
    return Shape.from_level_set(LevelSet.ellipsoid(SEMI, H), 300)


# ----------------------------------------------------------------------------- sphere
@pytest.mark.parametrize("radius", [8.0, 10.0, 12.0])
def test_sphere_sphericity(radius):
    d = Shape.from_level_set(LevelSet.sphere(radius * H, H), 200).descriptors
    assert d["sphericity"] == pytest.approx(1.0, abs=0.02)
    assert d["equivalent_diameter"] == pytest.approx(2 * radius * H, rel=0.005)


def test_sphere_descriptors(sphere):
    d = sphere.descriptors
    assert d["roundness"] > 0.95
    assert d["elongation"] == pytest.approx(1.0, abs=0.01)
    assert d["flatness"] == pytest.approx(1.0, abs=0.01)
    assert d["zingg_class"] == "equant"
    assert d["convexity"] == pytest.approx(1.0, abs=0.005)
    assert d["inscribed_radius"] == pytest.approx(10 * H, abs=0.05 * H)
    for key in ("length_L", "length_I", "length_S"):
        assert d[key] == pytest.approx(20 * H, abs=0.1 * H)
    assert d["volume"] == pytest.approx(4 / 3 * np.pi * 1000 * H**3, rel=0.005)
    assert d["surface_area"] == pytest.approx(4 * np.pi * 100 * H**2, rel=0.01)
    # the bounding sphere encloses the surface and the nodes, without being loose
    assert d["bounding_radius"] >= np.linalg.norm(sphere.nodes, axis=1).max()
    assert 10 * H <= d["bounding_radius"] < 10.2 * H
    assert sphere.bounding_radius == d["bounding_radius"]


def test_curvature_of_sphere_and_ellipsoid_poles():
    ls = LevelSet.sphere(10 * H, H)
    directions = np.random.default_rng(0).normal(size=(100, 3))
    points, normals = project_to_surface(ls, 10 * H * directions / np.linalg.norm(directions, axis=1, keepdims=True))
    np.testing.assert_allclose(principal_curvatures_max(ls, points, normals), 0.1 / H, rtol=0.02)
    # at the pole (0, 0, c) of an ellipsoid the principal curvatures are c/a^2 and c/b^2
    ls = LevelSet.ellipsoid(SEMI, H)
    points, normals = project_to_surface(ls, np.array([[0, 0, 5.0], [0, 0, -5.0]]) * H)
    np.testing.assert_allclose(principal_curvatures_max(ls, points, normals), SEMI[2] / SEMI[1] ** 2, rtol=0.02)


# ----------------------------------------------------------------------------- ellipsoids
@pytest.mark.parametrize("build", ["axis-aligned", "rotated"])
def test_ellipsoid_lengths_and_zingg_class(build):
    semi = np.array([12.0, 6.0, 5.0])  # I/L = 0.5, S/I = 0.83: unambiguously prolate
    ls = LevelSet.ellipsoid(semi, H) if build == "axis-aligned" else _rotated_ellipsoid(semi, 17)
    d = Shape.from_level_set(ls, 200).descriptors
    assert d["length_L"] == pytest.approx(24 * H, rel=0.02)
    assert d["length_I"] == pytest.approx(12 * H, rel=0.02)
    assert d["length_S"] == pytest.approx(10 * H, rel=0.02)
    assert d["elongation"] == pytest.approx(0.5, rel=0.02)
    assert d["flatness"] == pytest.approx(10 / 12, rel=0.02)
    assert d["zingg_class"] == "prolate"


def test_ellipsoid_sphericity_against_exact_area(ellipsoid):
    d = ellipsoid.descriptors
    exact = _wadell(ellipsoid_volume(SEMI), ellipsoid_area(SEMI))
    assert exact == pytest.approx(0.905, abs=0.001)
    assert d["sphericity"] == pytest.approx(exact, rel=0.01)
    assert d["equivalent_diameter"] == pytest.approx(2 * np.prod(SEMI) ** (1 / 3), rel=0.005)
    assert d["inscribed_radius"] == pytest.approx(5 * H, abs=0.05 * H)
    assert 12 * H <= d["bounding_radius"] < 12.2 * H


def _rotated_box_shape(extents, spacing):
    box = trimesh.creation.box(extents=extents)
    transform = np.eye(4)
    transform[:3, :3], transform[:3, 3] = random_rotation(3), [1.2, -0.4, 2.5]
    box.apply_transform(transform)
    return Shape.from_level_set(LevelSet.from_mesh(box, spacing), 300)


def test_rotated_box_descriptors():
    extents = np.array([15.0, 8.0, 6.0]) * H
    d = _rotated_box_shape(extents, H).descriptors
    volume, area = np.prod(extents), 2 * (15 * 8 + 8 * 6 + 15 * 6) * H**2
    assert d["volume"] == pytest.approx(volume, rel=0.01)
    # a grid of spacing h cannot hold an edge sharper than h. The compensation of the trilinear
    # bias is right on average over a cell, but along an edge its residual makes the zero surface
    # alternate between inside the edge and up to about h/6 outside it: the extents, taken at the
    # edges, grow by about 0.35 h (0.2 h with plain distance samples, whose edges are cut inside),
    # and along edges oblique to the grid the surface is scalloped at the scale of the cells,
    # which costs some convexity (0.93; 0.96 with plain samples)
    for key, length in zip(("length_L", "length_I", "length_S"), extents):
        assert length < d[key] < length + 0.45 * H
    assert d["zingg_class"] == "prolate"  # I/L = 8/15 = 0.53, S/I = 6/8 = 0.75
    assert 0.9 < d["convexity"] <= 1.0
    # A grid of spacing h rounds sharp edges over about h, so the area of an angular grain is
    # underestimated to first order in h (here by 8 % at h, the smallest side being 6h) and its
    # sphericity overestimated by as much; halving h halves the error.
    exact = _wadell(volume, area)
    coarse = d["sphericity"] / exact - 1
    fine = _rotated_box_shape(extents, 0.5 * H).descriptors["sphericity"] / exact - 1
    assert 0 < coarse < 0.1
    assert 0 < fine < 0.6 * coarse


# ----------------------------------------------------------------------------- torus, roundness
def test_torus_convexity():
    big, small = 10.0 * H, 4.0 * H

    def f(p):
        return np.hypot(np.hypot(p[..., 0], p[..., 1]) - big, p[..., 2]) - small

    extent = np.array([big + small, big + small, small])
    d = Shape.from_level_set(LevelSet.from_implicit(f, -extent - H, extent + H, H), 300).descriptors
    exact = torus_volume(big, small) / torus_hull_volume(big, small)
    assert exact == pytest.approx(0.7243, abs=1e-4)
    assert d["convexity"] == pytest.approx(exact, rel=0.02)
    assert d["inscribed_radius"] == pytest.approx(small, abs=0.1 * H)


def test_roundness_orders_box_ellipsoid_sphere(sphere, ellipsoid):
    boxy = Shape.from_level_set(LevelSet.superellipsoid(SEMI, (0.2, 0.2), H), 300).descriptors["roundness"]
    smooth = ellipsoid.descriptors["roundness"]
    assert sphere.descriptors["roundness"] > 0.95
    assert boxy < smooth - 0.1
    assert smooth < sphere.descriptors["roundness"] - 0.1
    assert boxy > 0


def test_zingg_class_by_hand():
    assert pytest.approx(2 / 3) == ZINGG_THRESHOLD
    assert zingg_class(0.9, 0.9) == "equant"
    assert zingg_class(0.9, 0.5) == "oblate"
    assert zingg_class(0.5, 0.9) == "prolate"
    assert zingg_class(0.5, 0.5) == "bladed"
    # the boundaries belong to the lower class: I/L <= 2/3 is elongated, S/I <= 2/3 is flat
    assert zingg_class(2 / 3, 0.9) == "prolate"
    assert zingg_class(0.9, 2 / 3) == "oblate"
    assert zingg_class(2 / 3, 2 / 3) == "bladed"
    assert zingg_class(0.6667, 0.6667) == "equant"
