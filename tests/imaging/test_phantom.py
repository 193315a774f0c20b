"""Phantoms: partial volume against analytic volumes, shapes, poses, packing, imaging chain."""

import numpy as np
import pytest
from scipy import ndimage

from imaging.phantom import make_phantom, pack_grains, render_grains
from imaging.phantom_shapes import Blocky, Ellipsoid, Grain, Sphere, Superellipsoid, random_rotation
from lsdem.axes import image_index_to_physical
from lsdem.errors import ShapeError

SPACING = 1e-5  # metres


def _grain(shape, centre_xyz, rotation=np.eye(3)):
    return Grain(shape, rotation, centre_xyz, shape.bounding_radius, half_extents=shape.half_extents)


def _separate_grains():
    """A sphere, an ellipsoid and two superellipsoids, far apart, in voxel units."""
    rng = np.random.default_rng(5)
    shapes = [
        Sphere(7.3),
        Ellipsoid((11.0, 6.5, 4.2)),
        Superellipsoid((8.0, 6.0, 5.0), 0.5, 0.8),
        Superellipsoid((7.0, 7.0, 5.5), 1.4, 1.2),
    ]
    centres = [(12.3, 12.7, 12.1), (36.6, 13.2, 12.9), (12.4, 36.5, 36.2), (36.1, 36.8, 35.7)]
    return [_grain(s, c, random_rotation(rng)) for s, c in zip(shapes, centres)], shapes


def test_superellipsoid_volume_formula_limits():
    a, b, c = 3.0, 2.0, 1.5
    assert Superellipsoid((a, b, c), 1.0, 1.0).volume == pytest.approx(4 / 3 * np.pi * a * b * c, rel=1e-12)
    assert Ellipsoid((a, b, c)).volume == pytest.approx(4 / 3 * np.pi * a * b * c, rel=1e-12)
    # e -> 0 tends to the bounding box; e1 = e2 = 2 is the octahedron |x/a| + |y/b| + |z/c| <= 1.
    assert Superellipsoid((a, b, c), 0.05, 0.05).volume == pytest.approx(8 * a * b * c, rel=0.03)
    assert Superellipsoid((a, b, c), 2.0, 2.0).volume == pytest.approx(8 * a * b * c / 6, rel=1e-12)


def test_signed_distances_are_exact_on_axes_and_zero_on_the_surface():
    s = Sphere(2.0)
    assert s(np.array([[3.0, 0, 0], [0, 0, 0.5]])) == pytest.approx([1.0, -1.5])
    e = Ellipsoid((4.0, 2.0, 1.0))
    # On the axes the gauge estimate is exact: distance to the nearest vertex.
    assert e(np.array([[5.0, 0, 0], [0, 3.5, 0], [0, 0, 0.25]])) == pytest.approx([1.0, 1.5, -0.75])
    t = np.linspace(0, 2 * np.pi, 50)
    surface = np.c_[4 * np.cos(t) * 0.6, 2 * np.sin(t) * 0.6, np.full_like(t, 0.8)]
    assert np.abs(e(surface)).max() < 1e-12
    se = Superellipsoid((3.0, 2.0, 1.0), 0.4, 0.7)
    assert se(np.array([[3.5, 0, 0], [0, 0, -1.25]])) == pytest.approx([0.5, 0.25])


def test_blocky_cut_removes_material_beyond_the_plane():
    body = Superellipsoid((5.0, 5.0, 5.0), 0.2, 0.2)
    cut = Blocky(body, normals=[[1.0, 0, 0]], offsets=[3.0], rounding=0.0)
    assert cut(np.array([[4.0, 0, 0]]))[0] == pytest.approx(1.0)  # beyond the cut: plane distance
    assert cut(np.array([[-4.0, 0, 0]]))[0] < 0  # uncut side still inside
    assert cut(np.array([[0.0, 0, 0]]))[0] < 0


def test_supersampled_partial_volume_sum_equals_analytic_volumes():
    grains, shapes = _separate_grains()
    fraction, labels = render_grains(grains, (50, 50, 50), spacing=1.0, supersample=3)
    assert fraction.sum() == pytest.approx(sum(s.volume for s in shapes), rel=2e-3)
    assert fraction.min() >= 0.0 and fraction.max() <= 1.0
    # Labels: each grain's voxel count (centre inside) is its volume, within the staircase error.
    counts = np.bincount(labels.ravel(), minlength=5)[1:]
    assert counts == pytest.approx([s.volume for s in shapes], rel=0.03)


def test_distance_ramp_partial_volume_has_the_predicted_curvature_bias():
    # clip(0.5 - d/h) integrates a plane exactly; on a sphere of radius R it adds
    # (h^2 / 12) * integral of the mean curvature = pi R h^2 / 3, i.e. V * h^2 / (4 R^2).
    grains, shapes = _separate_grains()
    sphere = shapes[0]
    fraction, _ = render_grains(grains[:1], (50, 50, 50), spacing=1.0, supersample=0)
    assert fraction.sum() == pytest.approx(sphere.volume * (1 + 1 / (4 * sphere.radius**2)), rel=1e-3)
    fraction, _ = render_grains(grains, (50, 50, 50), spacing=1.0, supersample=0)
    assert fraction.sum() == pytest.approx(sum(s.volume for s in shapes), rel=1e-2)


def test_phantom_mean_grey_value_is_the_analytic_solid_fraction():
    grains, shapes = _separate_grains()
    grains = [_grain(g.phi.scaled(SPACING), g.translation * SPACING, g.rotation) for g in grains]
    ph = make_phantom(
        (50, 50, 50), spacing=SPACING, grains=grains, blur=0.8, noise=0.0, dtype=np.float32, supersample=3
    )
    meta = ph.volume.meta["phantom"]
    solid = (ph.volume.data.astype(np.float64).mean() - meta["pore_value"]) / (meta["grain_value"] - meta["pore_value"])
    # Blur preserves the mean (grains are away from the faces).
    assert solid == pytest.approx(sum(s.volume for s in shapes) / 50**3, rel=2e-3)


def test_pose_axis_order_and_translation():
    # Long axis along body x, rotated onto scan z; centre at physical (x, y, z) = (20, 14, 26).
    rotation = np.array([[0.0, 0, -1], [0, 1, 0], [1, 0, 0]])  # body x -> scan z
    grain = _grain(Ellipsoid((12.0, 5.0, 4.0)), (20.0, 14.0, 26.0), rotation)
    _, labels = render_grains([grain], (50, 40, 30), spacing=1.0)
    index = np.argwhere(labels == 1)
    centroid_xyz = image_index_to_physical(index.mean(axis=0), 1.0)
    assert centroid_xyz == pytest.approx([20.0, 14.0, 26.0], abs=0.05)
    extent_zyx = index.max(axis=0) - index.min(axis=0) + 1
    assert extent_zyx.tolist() == [23, 9, 7]  # 2 * (12, 4, 5) - 1 voxel centres inside


def test_overlapping_grains_are_cut_at_equal_distance():
    a = _grain(Sphere(8.0), (15.0, 20.0, 20.0))
    b = _grain(Sphere(8.0), (30.0, 20.0, 20.0))  # 1 voxel overlap; equal distance at x = 22.5
    _, labels = render_grains([a, b], (40, 40, 44), spacing=1.0)
    row = labels[20, 20]
    assert row[7] == 0 and row[38] == 0
    assert np.all(row[8:23] == 1) and np.all(row[23:38] == 2)
    assert np.count_nonzero(labels == 1) == np.count_nonzero(labels == 2)


@pytest.fixture(scope="module")
def packed():
    grains = pack_grains((160, 160, 160), n_grains=250, rng=11)
    fraction, labels = render_grains(grains, (160, 160, 160))
    return grains, labels


def test_packing_of_touching_irregular_grains(packed):
    grains, labels = packed
    assert len(grains) >= 150
    kinds = {g.kind for g in grains}
    assert kinds == {"sphere", "ellipsoid", "superellipsoid", "blocky"}
    ids = np.unique(labels)
    assert ids.tolist() == list(range(len(grains) + 1))
    # Sizes: thickness and length of each grain's voxel set, along its own principal axes.
    elongated = 0
    for i, _ in enumerate(ndimage.find_objects(labels), start=1):
        g = grains[i - 1]
        semi = np.asarray(g.half_extents)  # voxels (spacing 1)
        assert 2 * semi.min() >= 12.0 - 1e-9
        assert 2 * semi.max() <= 40.0 + 1e-9
        if g.kind == "ellipsoid" and semi.max() / semi.min() > 2.5:
            elongated += 1
    assert elongated >= 5
    # Touching: face-adjacent voxels of different grains.
    neighbours = [set() for _ in range(len(grains) + 1)]
    for axis in range(3):
        a = np.moveaxis(labels, axis, 0)
        x, y = a[:-1], a[1:]
        m = (x != y) & (x > 0) & (y > 0)
        for p, q in zip(x[m].tolist(), y[m].tolist()):
            neighbours[p].add(q)
            neighbours[q].add(p)
    degree = np.array([len(n) for n in neighbours[1:]])
    assert np.mean(degree > 0) >= 0.9
    assert degree.mean() >= 1.8
    # The grains form large clusters: connected components of the solid are far fewer than grains.
    _, n_clusters = ndimage.label(labels > 0)
    assert n_clusters < 0.2 * len(grains)


def test_size_range_bounds_every_grain():
    ph = make_phantom((56, 56, 56), n_grains=30, size_range=(10, 20), seed=1)
    assert len(ph.grains) == 30
    for g in ph.grains:
        extents = 2 * np.asarray(g.half_extents) / 1e-5  # voxels
        assert extents.min() >= 10 - 1e-9 and extents.max() <= 20 + 1e-9


def test_phantom_is_reproducible_from_its_seed():
    a = make_phantom((40, 40, 40), n_grains=12, size_range=(10, 16), seed=3, rings=0.05)
    b = make_phantom((40, 40, 40), n_grains=12, size_range=(10, 16), seed=3, rings=0.05)
    c = make_phantom((40, 40, 40), n_grains=12, size_range=(10, 16), seed=4, rings=0.05)
    assert np.array_equal(a.volume.data, b.volume.data) and np.array_equal(a.labels, b.labels)
    assert not np.array_equal(a.labels, c.labels)
    assert a.volume.data.dtype == np.uint16 and a.labels.dtype == np.uint32
    assert a.volume.spacing.tolist() == [1e-5] * 3


def _filled():
    """A sphere of 1 m about the origin: every voxel of a small grid is grain."""
    big = Sphere(1.0)
    return [Grain(big, np.eye(3), (0.0, 0.0, 0.0), 1.0)]


@pytest.mark.parametrize("filled", [False, True])
def test_noise_standard_deviation_is_the_given_fraction_of_contrast(filled):
    grains = _filled() if filled else []
    ph = make_phantom((48, 48, 48), spacing=1e-5, grains=grains, noise=0.1, blur=0.0, dtype=np.float32, seed=1)
    meta = ph.volume.meta["phantom"]
    contrast = meta["grain_value"] - meta["pore_value"]
    std = ph.volume.data.std() / contrast
    # Half the variance is Poisson (signal-dependent, set at the grain value); pore = grain / 3.
    expected = 0.1 if filled else 0.1 * np.sqrt(0.5 + 0.5 * meta["pore_value"] / meta["grain_value"])
    assert std == pytest.approx(expected, rel=0.02)
    assert ph.volume.data.mean() == pytest.approx(meta["grain_value"] if filled else meta["pore_value"], rel=2e-3)


def test_rings_are_concentric_about_the_z_axis_and_constant_along_it():
    ph = make_phantom((8, 41, 41), grains=[], noise=0.0, blur=0.0, rings=0.1, dtype=np.float32, seed=2)
    data = ph.volume.data.astype(np.float64)
    meta = ph.volume.meta["phantom"]
    assert np.ptp(data, axis=0).max() == 0.0
    ring = data[0] - meta["pore_value"]
    # Symmetric under the 8 symmetries of the square about the centre (20, 20).
    for image in (ring[::-1], ring[:, ::-1], ring.T):
        assert np.allclose(image, ring, atol=1e-4 * meta["pore_value"])
    assert np.abs(ring).max() > 0.05 * (meta["grain_value"] - meta["pore_value"])


def test_cupping_darkens_grains_towards_the_axis():
    ph = make_phantom((4, 21, 21), grains=_filled(), noise=0.0, blur=0.0, cupping=0.2, dtype=np.float32)
    meta = ph.volume.meta["phantom"]
    contrast = meta["grain_value"] - meta["pore_value"]
    data = ph.volume.data
    assert data[0, 10, 10] == pytest.approx(meta["pore_value"] + 0.8 * contrast, rel=1e-6)
    assert data[0, 0, 0] == pytest.approx(meta["grain_value"], rel=1e-6)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"dtype": np.int64},
        {"noise": -0.1},
        {"blur": np.nan},
        {"cupping": 1.0},
        {"poisson_share": 2.0},
        {"pore_value": 5.0, "grain_value": 5.0},
        {"kinds": {"cube": 1.0}},
        {"size_range": (20, 10)},
    ],
)
def test_bad_phantom_parameters_raise(kwargs):
    with pytest.raises(ShapeError):
        make_phantom((24, 24, 24), n_grains=2, size_range=kwargs.pop("size_range", (8, 12)), **kwargs)


def test_bad_shapes_and_poses_raise():
    with pytest.raises(ShapeError):
        Sphere(-1.0)
    with pytest.raises(ShapeError):
        Superellipsoid((1, 2, 3), 2.5, 1.0)
    with pytest.raises(ShapeError):
        Grain(Sphere(1.0), np.diag([1.0, 1.0, -1.0]), (0, 0, 0), 1.0)  # a reflection
    with pytest.raises(ShapeError):
        Grain("not callable", np.eye(3), (0, 0, 0), 1.0)
