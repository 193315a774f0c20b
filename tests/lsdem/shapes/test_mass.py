"""Mass properties of level sets against closed-form volumes, centroids and inertia tensors, and
the principal frame of a Shape built from an arbitrarily rotated and translated grain."""

import warnings

import numpy as np
import pytest
import trimesh
from _naive_shapes import (
    ellipsoid_area,
    ellipsoid_distance_bruteforce,
    ellipsoid_inertia,
    ellipsoid_volume,
    random_rotation,
)

from lsdem import LevelSet, Shape, ShapeError
from lsdem.shapes.mass import (
    MassProperties,
    level_set_mass_properties,
    level_set_surface_area,
    mesh_mass_properties,
    smoothed_delta,
    smoothed_heaviside,
)
from lsdem.shapes.shape import MASS_CHECK_TOLERANCE

H = 1.0
SEMI = np.array([12.0, 8.0, 5.0])
CENTRE = np.array([3.3, -2.1, 1.7]) * H  # off the grid nodes on purpose


def _implicit_ellipsoid(semi, rotation=np.eye(3), centre=CENTRE):
    semi = np.asarray(semi, dtype=np.float64)
    return LevelSet.from_implicit(
        lambda p: np.sqrt(np.sum((((p - centre) @ rotation) / semi) ** 2, axis=-1)) - 1.0,
        centre - semi.max() - H,
        centre + semi.max() + H,
        H,
    )


@pytest.fixture(scope="module")
def rotation():
    return random_rotation(2024)


@pytest.fixture(scope="module")
def rotated_ellipsoid(rotation):
    return _implicit_ellipsoid(SEMI, rotation)


@pytest.fixture(scope="module")
def rotated_shape(rotated_ellipsoid):
    return Shape.from_level_set(rotated_ellipsoid, 300)


def _check_mass(props, semi, centre, rotation=np.eye(3)):
    volume = ellipsoid_volume(semi)
    assert props.volume == pytest.approx(volume, rel=0.005)
    assert np.linalg.norm(props.centroid - centre) < 0.05 * H
    tensor = rotation @ np.diag(ellipsoid_inertia(semi)) @ rotation.T
    assert np.linalg.norm(props.inertia - tensor) / np.linalg.norm(tensor) < 0.01
    moments, _ = props.principal()
    np.testing.assert_allclose(moments, np.sort(ellipsoid_inertia(semi)), rtol=0.01)


# ----------------------------------------------------------------------------- volume integrals
@pytest.mark.parametrize(
    "level_set, semi, centre",
    [
        (LevelSet.sphere(10 * H, H), (10 * H,) * 3, np.zeros(3)),
        (_implicit_ellipsoid((10 * H,) * 3), (10 * H,) * 3, CENTRE),
        (LevelSet.ellipsoid(SEMI, H), SEMI, np.zeros(3)),
        (_implicit_ellipsoid(SEMI), SEMI, CENTRE),
    ],
    ids=["sphere", "sphere-off-grid", "ellipsoid", "ellipsoid-off-grid"],
)
def test_sphere_and_ellipsoid_mass_properties(level_set, semi, centre):
    _check_mass(level_set_mass_properties(level_set), np.asarray(semi), centre)


def test_rotated_ellipsoid_source_frame_tensor(rotated_ellipsoid, rotation):
    _check_mass(level_set_mass_properties(rotated_ellipsoid), SEMI, CENTRE, rotation)


def test_richardson_extrapolation_beats_a_single_smoothed_heaviside():
    ls = LevelSet.sphere(10 * H, H)
    exact = 4 / 3 * np.pi * 1000 * H**3
    single = float(smoothed_heaviside(-ls.phi.astype(np.float64), H).sum()) * H**3
    extrapolated = level_set_mass_properties(ls).volume
    assert abs(single / exact - 1) > 5 * abs(extrapolated / exact - 1)
    assert abs(extrapolated / exact - 1) < 1e-3


@pytest.mark.parametrize(
    "level_set, area",
    [
        (LevelSet.sphere(10 * H, H), 4 * np.pi * 100 * H**2),
        (LevelSet.ellipsoid(SEMI, H), ellipsoid_area(SEMI)),
    ],
    ids=["sphere", "ellipsoid"],
)
def test_level_set_surface_area(level_set, area):
    assert level_set_surface_area(level_set) == pytest.approx(area, rel=0.01)


def test_smoothed_heaviside_and_delta_by_hand():
    eps = 2.0
    s = np.array([-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 5.0])
    # H(s) = (1 + s/eps + sin(pi s / eps) / pi) / 2 inside the band
    expected = [0.0, 0.0, 0.5 * (0.5 - 1 / np.pi), 0.5, 0.5 * (1.5 + 1 / np.pi), 1.0, 1.0]
    np.testing.assert_allclose(smoothed_heaviside(s, eps), expected, atol=1e-15)
    np.testing.assert_allclose(smoothed_delta(s, eps), [0, 0, 0.25, 0.5, 0.25, 0, 0], atol=1e-15)
    x = np.linspace(-3, 3, 60001)
    assert np.trapezoid(smoothed_delta(x, eps), x) == pytest.approx(1.0, abs=1e-8)


def test_mesh_mass_properties_of_a_box():
    a, b, c = 4.0, 3.0, 2.0
    box = trimesh.creation.box(extents=(a, b, c))
    box.apply_translation([1.0, 2.0, 3.0])
    props = mesh_mass_properties(box)
    v = a * b * c
    assert props.volume == pytest.approx(v, rel=1e-12)
    np.testing.assert_allclose(props.centroid, [1.0, 2.0, 3.0], atol=1e-12)
    np.testing.assert_allclose(
        props.inertia, np.diag([b * b + c * c, a * a + c * c, a * a + b * b]) * v / 12, atol=1e-10
    )


def test_principal_frame_by_hand():
    # already diagonal: keep the axes, ascending order, ties keep their input order
    moments, axes = MassProperties(1.0, np.zeros(3), np.diag([3.0, 1.0, 3.0])).principal()
    np.testing.assert_allclose(moments, [1.0, 3.0, 3.0])
    np.testing.assert_allclose(axes, [[0, 1, 0], [1, 0, 0], [0, 0, -1]])  # columns e_y, e_x, -e_z
    assert np.linalg.det(axes) == pytest.approx(1.0)
    # a rotated tensor: the eigen-axes, each signed so that its largest component is positive
    r = random_rotation(5)
    moments, axes = MassProperties(1.0, np.zeros(3), r @ np.diag([1.0, 2.0, 4.0]) @ r.T).principal()
    np.testing.assert_allclose(moments, [1.0, 2.0, 4.0], rtol=1e-12)
    for i in range(3):
        assert abs(axes[:, i] @ r[:, i]) == pytest.approx(1.0, abs=1e-12)
    assert np.linalg.det(axes) == pytest.approx(1.0)
    assert all(axes[np.argmax(np.abs(axes[:, i])), i] > 0 for i in range(2))


# ----------------------------------------------------------------------------- principal frame of a Shape
def test_rotated_shape_recovers_axes_centre_and_moments(rotated_shape, rotation):
    pose = rotated_shape.pose
    assert np.linalg.det(pose.rotation) == pytest.approx(1.0)
    # body x, y, z are the ellipsoid's a, b, c axes (ascending moments); compare up to sign
    for i in range(3):
        angle = np.degrees(np.arccos(min(abs(pose.rotation[:, i] @ rotation[:, i]), 1.0)))
        assert angle < 0.5, f"axis {i} off by {angle:.3f} degrees"
    assert np.linalg.norm(pose.translation - CENTRE) < 0.05 * H
    assert rotated_shape.volume == pytest.approx(ellipsoid_volume(SEMI), rel=0.005)
    np.testing.assert_allclose(rotated_shape.inertia, ellipsoid_inertia(SEMI), rtol=0.01)


def test_rotated_shape_body_frame_level_set_is_the_ellipsoid(rotated_shape):
    body = rotated_shape.level_set
    props = level_set_mass_properties(body)
    # the body grid is a resampling of the source grid: it keeps the volume and the frame
    assert props.volume == pytest.approx(ellipsoid_volume(SEMI), rel=0.005)
    assert np.linalg.norm(props.centroid) < 1e-6 * H
    off_diagonal = props.inertia - np.diag(np.diag(props.inertia))
    assert np.abs(off_diagonal).max() < 1e-3 * np.abs(props.inertia).max()
    rng = np.random.default_rng(9)
    points = body.grid_points()[np.abs(body.phi.reshape(-1)) < 3 * H]
    points = points[rng.choice(len(points), 300, replace=False)]
    d = ellipsoid_distance_bruteforce(points, SEMI)
    band = np.abs(d) < 2 * H
    assert np.sqrt(np.mean((body.evaluate(points[band])[0] - d[band]) ** 2)) < 0.05 * H
    # source points map to body points through the pose
    source_points = rotated_shape.pose.apply(points)
    body_again = rotated_shape.pose.inverse().apply(source_points)
    np.testing.assert_allclose(body_again, points, atol=1e-12)


def test_body_frame_field_reproduces_the_source_field(rotated_shape, rotated_ellipsoid):
    # a rotated (non-permutation) frame is resampled: near the surface, phi_body(x) must equal
    # phi_source(pose(x)) up to the interpolation error of the source grid (random points, so
    # that both sides carry the same trilinear interpolation error)
    body = rotated_shape.level_set
    rng = np.random.default_rng(10)
    points = body.grid_points()[np.abs(body.phi.reshape(-1)) < 2 * H]
    points = points[rng.choice(len(points), 2000, replace=False)] + rng.uniform(-0.5, 0.5, (2000, 3)) * H
    phi_body = body.evaluate(points)[0]
    phi_source = rotated_ellipsoid.evaluate(rotated_shape.pose.apply(points))[0]
    assert np.sqrt(np.mean((phi_body - phi_source) ** 2)) < 0.02 * H
    assert abs(np.mean(phi_body - phi_source)) < 0.01 * H  # no systematic shrinking or growth


def test_axis_permuted_grid_is_reindexed_exactly():
    # semi-axes not in descending order: the body frame must reorder them to (12, 8, 5)
    ls = LevelSet.ellipsoid([5.0, 12.0, 8.0], H).shifted([0.25, -0.5, 0.75])
    shape = Shape.from_level_set(ls, 100)
    perm = np.abs(shape.pose.rotation).argmax(axis=0)
    np.testing.assert_array_equal(perm, [1, 2, 0])
    np.testing.assert_allclose(np.abs(shape.pose.rotation), np.eye(3)[:, perm], atol=1e-12)
    np.testing.assert_allclose(shape.pose.translation, [0.25, -0.5, 0.75], atol=1e-6)
    # exact re-indexing: the body grid holds the same values, transposed
    np.testing.assert_array_equal(np.sort(shape.level_set.phi.ravel()), np.sort(ls.phi.ravel()))
    assert shape.level_set.dims == (ls.dims[1], ls.dims[2], ls.dims[0])
    points = np.array([[12.0, 0, 0], [0, 8.0, 0], [0, 0, 5.0], [-12.0, 0, 0], [0, 0, -6.5], [0.3, -2.2, 1.7]])
    np.testing.assert_allclose(shape.level_set.evaluate(points)[0], ls.evaluate(shape.pose.apply(points))[0], atol=1e-6)


def test_sphere_shape_keeps_the_input_axes():
    ls = LevelSet.sphere(10 * H, H).shifted([1.0, 2.0, 3.0])
    shape = Shape.from_level_set(ls, 100)
    np.testing.assert_array_equal(shape.pose.rotation, np.eye(3))
    np.testing.assert_allclose(shape.pose.translation, [1.0, 2.0, 3.0], atol=1e-9)
    np.testing.assert_array_equal(shape.level_set.phi, ls.phi)
    assert shape.volume == pytest.approx(4 / 3 * np.pi * 1000, rel=0.005)
    np.testing.assert_allclose(shape.inertia, 0.4 * shape.volume * 100, rtol=0.01)


def test_too_small_and_too_coarse_shapes():
    with pytest.raises(ShapeError, match="below 8 grid cells .*zero-volume or one-voxel shapes"):
        Shape.from_level_set(LevelSet.sphere(1.0 * H, H))
    # a sphere of radius 2h keeps its volume (the compensated trilinear body), and marching cubes
    # of its grid, whose vertices lie on that body, is within 3 % of it: no warning (with plain
    # distance samples the body is smaller by h^2 / (2 R^2) = 12.5 % of the volume)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # the warnings lsdem emits; not a dependency's deprecations
        warnings.simplefilter("error", RuntimeWarning)
        shape = Shape.from_level_set(LevelSet.sphere(2.0 * H, H), 50, name="tiny")
    assert shape.volume == pytest.approx(4 / 3 * np.pi * 8 * H**3, rel=0.01)
    assert Shape.from_level_set(LevelSet.sphere(2.0 * H, H, compensate=False), 50).volume == pytest.approx(
        0.875 * 4 / 3 * np.pi * 8 * H**3, rel=0.01
    )
    # mass_check is the relative difference of the grid's marching-cubes volume
    mesh_volume = abs(shape.surface_mesh(oversample=1).volume)
    assert shape.descriptors["mass_check"] == pytest.approx(mesh_volume / shape.volume - 1, abs=1e-9)
    assert -0.03 < shape.descriptors["mass_check"] < 0
    # a field that is not a distance (ten times too steep outside a sphere of radius 3h): its
    # smoothed-Heaviside volume and its marching-cubes volume disagree, which is reported
    ls = LevelSet.sphere(3.0 * H, H)
    broken = LevelSet(np.where(ls.phi > 0, 10 * ls.phi, ls.phi), ls.origin, H)
    with pytest.warns(UserWarning, match=r"shape broken: marching-cubes volume differs .* by -1\d\.\d%.*too coarse"):
        # pytest.warns records every warning and raises again those it does not match, from this
        # file: scikit-image's NumPy 2.5 deprecation would then escape the suite's filter
        warnings.filterwarnings("ignore", "Setting the shape on a NumPy array", DeprecationWarning)
        shape = Shape.from_level_set(broken, 50, name="broken")
    assert shape.descriptors["mass_check"] < -MASS_CHECK_TOLERANCE
    # a well-resolved grain does not warn, and its check is small
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # the warnings lsdem emits; not a dependency's deprecations
        warnings.simplefilter("error", RuntimeWarning)
        shape = Shape.from_level_set(LevelSet.sphere(10.0 * H, H), 50)
    assert -0.01 < shape.descriptors["mass_check"] < 0
    assert shape.surface_mesh().volume == pytest.approx(4 / 3 * np.pi * 1000 * H**3, rel=0.002)
