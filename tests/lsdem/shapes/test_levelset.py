"""Signed-distance grids: accuracy of every constructor against independent distances, the
trilinear kernel against a plain-numpy interpolation, outside-grid behaviour, and bad input.

Accuracy is measured in the band |d| < 2h around the surface, d the reference distance, as the RMS
of (phi - d) in units of the grid spacing h: at the grid nodes of grids built with
``compensate=False`` (the distance the constructors compute) and at random points through
:meth:`LevelSet.evaluate` of the default, compensated grids (what contact detection sees; plain
distance samples would add the trilinear interpolation bias, about h^2 kappa / 12 per direction of
curvature kappa, which the compensation removes: tests/lsdem/shapes/test_curvature.py).
"""

import numpy as np
import pytest
import trimesh
from _naive_shapes import (
    SampledSurface,
    box_signed_distance,
    edt_signed_distance,
    ellipsoid_distance_bruteforce,
    ellipsoid_point,
    fibonacci_sphere,
    partial_volume_mask,
    random_rotation,
    sphere_signed_distance,
    superellipsoid_function,
    superellipsoid_surface,
    trilinear,
    voxel_centres_xyz,
)

from lsdem import LevelSet, ShapeError

H = 1.0
SEMI = np.array([12.0, 8.0, 5.0])
BAND = 2.0 * H


def _rms(values):
    return float(np.sqrt(np.mean(np.square(values))))


def _band_nodes(ls, reference, band=BAND):
    """Grid nodes whose reference distance is inside the band, and phi - d there."""
    points = ls.grid_points()
    d = reference(points)
    inside = np.abs(d) < band
    return points[inside], ls.phi.reshape(-1)[inside] - d[inside]


def _subsample(points, n, seed=0):
    rng = np.random.default_rng(seed)
    return points[rng.choice(len(points), size=min(n, len(points)), replace=False)]


def _ellipsoid_band_points(semi, centre=np.zeros(3), rotation=np.eye(3), n=300, seed=1):
    """Random points within 2h of an ellipsoid: surface points pushed along the outward normal."""
    rng = np.random.default_rng(seed)
    lat, lon = np.arcsin(rng.uniform(-1, 1, n)), rng.uniform(-np.pi, np.pi, n)
    s = ellipsoid_point(semi, lat, lon)
    normal = s / semi**2
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    body = s + rng.uniform(-1.9, 1.9, n)[:, None] * H * normal
    return body @ rotation.T + centre, body


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def sphere():
    return LevelSet.sphere(10 * H, H)


@pytest.fixture(scope="module")
def ellipsoid():
    return LevelSet.ellipsoid(SEMI, H)


@pytest.fixture(scope="module")
def superellipsoid_half():
    return LevelSet.superellipsoid(SEMI, (0.5, 0.5), H)


@pytest.fixture(scope="module")
def superellipsoid_half_distance():
    return LevelSet.superellipsoid(SEMI, (0.5, 0.5), H, compensate=False)


@pytest.fixture(scope="module")
def superellipsoid_surface_sample():
    points, normals = superellipsoid_surface(SEMI, (0.5, 0.5), 600_000)
    return SampledSurface(points, normals)


# ----------------------------------------------------------------------------- analytic shapes
def test_sphere_nodes_are_exact_and_interpolation_is_within_tolerance(sphere):
    _, err = _band_nodes(LevelSet.sphere(10 * H, H, compensate=False), lambda p: sphere_signed_distance(p, 10 * H))
    assert _rms(err) < 1e-5 * H
    # the compensated grid stores d - h^2/12 laplacian(d), and the laplacian of |x| - R is 2/|x|
    # (2/|x| + O(h^2/|x|^3) for the discrete one): the nodes hold d - h^2 / (6 |x|)
    points, err = _band_nodes(sphere, lambda p: sphere_signed_distance(p, 10 * H))
    np.testing.assert_allclose(err, -(H**2) / (6 * np.linalg.norm(points, axis=1)), atol=2e-4 * H)
    points = 10 * H * fibonacci_sphere(2000) * (1 + np.random.default_rng(0).uniform(-0.19, 0.19, (2000, 1)))
    phi, grad = sphere.evaluate(points)
    assert _rms(phi - sphere_signed_distance(points, 10 * H)) < 0.01 * H  # 0.017 h with plain samples
    # the gradient is the unit normal up to the interpolation error of a piecewise-linear field
    cosine = np.einsum("ij,ij->i", grad, points) / np.linalg.norm(grad, axis=1) / np.linalg.norm(points, axis=1)
    assert np.degrees(np.arccos(np.clip(cosine, -1, 1))).max() < 5.0


def test_sphere_from_implicit_off_grid_centre():
    centre = np.array([0.31, -0.27, 0.44]) * H
    ls = LevelSet.from_implicit(
        lambda p: np.linalg.norm(p - centre, axis=-1) - 10 * H, centre - 10.5 * H, centre + 10.5 * H, H
    )
    _, err = _band_nodes(ls, lambda p: sphere_signed_distance(p, 10 * H, centre))
    assert _rms(err) < 0.05 * H


def test_ellipsoid_against_bruteforce_distance(ellipsoid):
    # candidates |phi| < 3h (a superset of the band), then the band of the reference itself
    exact = LevelSet.ellipsoid(SEMI, H, compensate=False)
    nodes = _subsample(exact.grid_points()[np.abs(exact.phi.reshape(-1)) < 3 * H], 300)
    phi_nodes = exact.evaluate(nodes)[0]  # at a node the trilinear value is the stored value
    d = ellipsoid_distance_bruteforce(nodes, SEMI)
    band = np.abs(d) < BAND
    assert band.sum() > 150
    assert _rms(phi_nodes[band] - d[band]) < 1e-4 * H
    random_points, _ = _ellipsoid_band_points(SEMI)
    reference = ellipsoid_distance_bruteforce(random_points, SEMI)
    assert _rms(exact.evaluate(random_points)[0] - reference) < 0.05 * H  # 0.031 h
    assert _rms(ellipsoid.evaluate(random_points)[0] - reference) < 0.02 * H  # compensated: 0.012 h


def test_rotated_translated_ellipsoid_from_implicit():
    rotation, centre = random_rotation(7), np.array([3.3, -2.1, 1.7]) * H
    ls = LevelSet.from_implicit(
        lambda p: np.sqrt(np.sum((((p - centre) @ rotation) / SEMI) ** 2, axis=-1)) - 1.0,
        centre - 13 * H,
        centre + 13 * H,
        H,
    )
    points, body = _ellipsoid_band_points(SEMI, centre, rotation, n=300, seed=3)
    phi = ls.evaluate(points)[0]
    assert _rms(phi - ellipsoid_distance_bruteforce(body, SEMI)) < 0.02 * H  # 0.014 h (0.038 h uncompensated)


def test_superellipsoid_with_unit_exponents_is_the_ellipsoid():
    ls = LevelSet.superellipsoid(SEMI, (1.0, 1.0), H)
    points, body = _ellipsoid_band_points(SEMI, n=300, seed=5)
    phi = ls.evaluate(points)[0]
    assert _rms(phi - ellipsoid_distance_bruteforce(body, SEMI)) < 0.02 * H  # 0.012 h (0.034 h uncompensated)


def test_superellipsoid_half_vanishes_on_the_analytic_surface(superellipsoid_half):
    # points of the analytic surface (radial projection, so exactly F = 1)
    points, _ = superellipsoid_surface(SEMI, (0.5, 0.5), 4000)
    np.testing.assert_allclose(superellipsoid_function(points, SEMI, (0.5, 0.5)), 1.0, rtol=1e-12)
    phi, _ = superellipsoid_half.evaluate(points)
    # compensated: 0.007 h RMS, at most 0.044 h on its rounded edges (radius ~2h), where plain
    # distance samples are off by up to 0.08 h (0.023 h RMS, mean 0.015 h)
    assert _rms(phi) < 0.015 * H
    assert abs(np.mean(phi)) < 0.003 * H
    assert np.abs(phi).max() < 0.06 * H


def test_superellipsoid_half_grid_is_a_distance(superellipsoid_half_distance, superellipsoid_surface_sample):
    # the distance the constructor computes (compensate=False: the nodes hold it as it is)
    grid = superellipsoid_half_distance
    ref = superellipsoid_surface_sample
    assert ref.max_spacing < 0.07 * H  # so the reference is good to ~1e-3 h
    d = ref.signed_distance(grid.grid_points()).reshape(grid.dims)
    phi = grid.phi.astype(np.float64)
    band = np.abs(d) < BAND
    assert _rms(phi[band] - d[band]) < 0.05 * H

    # |grad phi| = 1 within 1 %. Criterion: the norm of the central-difference gradient at grid
    # nodes, compared with the same central differences of the reference distance d (this removes
    # the stencil's own truncation error, up to 3 % near this shape's edges), must agree within
    # 0.01 at every node with 0 < d < 3h and at 95 % of the nodes with -3h < d < 0 (inside, the
    # stencil may straddle the medial surface).
    norm_phi = np.linalg.norm(np.stack(np.gradient(phi, H)), axis=0)[1:-1, 1:-1, 1:-1]
    norm_ref = np.linalg.norm(np.stack(np.gradient(d, H)), axis=0)[1:-1, 1:-1, 1:-1]
    dc = d[1:-1, 1:-1, 1:-1]
    outside, inside = (dc > 0) & (dc < 3 * H), (dc < 0) & (dc > -3 * H)
    assert outside.sum() > 1000 and inside.sum() > 1000
    assert np.abs(norm_phi[outside] - norm_ref[outside]).max() < 0.01
    assert np.mean(np.abs(norm_phi[inside] - norm_ref[inside]) < 0.01) > 0.95
    # and the raw central differences themselves: the median is 1 within 0.5 %
    assert abs(np.median(norm_phi[outside]) - 1) < 0.005


# ----------------------------------------------------------------------------- voxel masks
def _voxelised(semi, spacing_zyx, seed, supersample=4):
    """Partial-volume mask of an ellipsoid at a random sub-voxel offset, and its centre (x, y, z)."""
    rng = np.random.default_rng(seed)
    spacing_xyz = np.asarray(spacing_zyx, dtype=np.float64)[::-1]
    n_xyz = np.ceil((2 * semi + 6 * H) / spacing_xyz).astype(int)
    centre = 0.5 * (n_xyz - 1) * spacing_xyz + rng.uniform(-0.5, 0.5, 3) * spacing_xyz
    mask = partial_volume_mask(
        lambda p: np.sum(((p - centre) / semi) ** 2, axis=-1) < 1.0, tuple(n_xyz[::-1]), spacing_zyx, supersample
    )
    return mask, centre


def _ellipsoid_reference(semi, centre):
    return lambda p: ellipsoid_distance_bruteforce(p - centre, semi)


@pytest.mark.parametrize(
    "semi, spacing_zyx, seed",
    [
        ((10.0, 10.0, 10.0), (1.0, 1.0, 1.0), 11),
        ((12.0, 8.0, 5.0), (1.0, 1.0, 1.0), 12),
        ((10.0, 10.0, 10.0), (1.5, 1.0, 1.0), 13),
        ((12.0, 8.0, 5.0), (1.5, 1.0, 1.0), 14),
    ],
)
def test_from_partial_volume_mask(semi, spacing_zyx, seed):
    semi = np.array(semi)
    mask, centre = _voxelised(semi, spacing_zyx, seed)
    assert np.count_nonzero((mask > 0) & (mask < 1)) > 0  # really partial volume
    ls = LevelSet.from_mask(mask, spacing_zyx)
    assert ls.spacing == pytest.approx(min(spacing_zyx))
    points = _subsample(ls.grid_points()[np.abs(ls.phi.reshape(-1)) < 3 * H], 300, seed)
    d = ellipsoid_distance_bruteforce(points - centre, semi)
    band = np.abs(d) < BAND
    # 0.03-0.05 voxel (0.04-0.08 without the corrections of volume and interpolation); the noise of
    # the iso-surface of a partial-volume field sampled at the voxels
    assert _rms(ls.evaluate(points[band])[0] - d[band]) < 0.08 * H


def test_binary_mask_distance_transform_is_worse_than_from_mask():
    semi = np.array([10.0, 10.0, 10.0])
    mask, centre = _voxelised(semi, (1.0, 1.0, 1.0), seed=21)
    binary = mask >= 0.5
    # plain signed distance transform, at the voxel centres
    edt = edt_signed_distance(binary, (1.0, 1.0, 1.0)).reshape(-1)
    centres = voxel_centres_xyz(binary.shape, (1.0, 1.0, 1.0)).reshape(-1, 3)
    d = sphere_signed_distance(centres, 10 * H, centre)
    band = np.abs(d) < BAND
    edt_error = edt[band] - d[band]
    assert 0.3 < _rms(edt_error) < 0.7  # about half a voxel: the staircase and the centre offset
    assert 0.3 < np.mean(np.abs(edt_error)) < 0.6

    ls = LevelSet.from_mask(binary, (1.0, 1.0, 1.0))
    phi = ls.evaluate(centres[band])[0]
    assert _rms(phi - d[band]) < 0.15 * H
    assert _rms(phi - d[band]) < 0.4 * _rms(edt_error)


def test_from_mask_places_the_grain_in_the_scan_frame():
    # origin_zyx is in image order; the level set is in physical (x, y, z) order
    semi = np.array([9.0, 7.0, 5.0]) * 1e-4
    spacing_zyx = (1.5e-4, 1e-4, 1e-4)
    scaled_mask, centre = _voxelised(semi / 1e-4, (1.5, 1.0, 1.0), seed=31, supersample=3)
    origin_zyx = np.array([3e-3, 2e-3, 1e-3])
    ls = LevelSet.from_mask(scaled_mask, spacing_zyx, origin_zyx)
    centre_m = centre * 1e-4 + origin_zyx[::-1]
    points = _subsample(ls.grid_points()[np.abs(ls.phi.reshape(-1)) < 3e-4], 200, 2)
    d = ellipsoid_distance_bruteforce(points - centre_m, semi)
    band = np.abs(d) < BAND * 1e-4
    assert _rms(ls.evaluate(points[band])[0] - d[band]) < 0.15 * 1e-4


# ----------------------------------------------------------------------------- meshes
def test_from_mesh_icosphere():
    ls = LevelSet.from_mesh(trimesh.creation.icosphere(subdivisions=4, radius=10 * H), H, compensate=False)
    _, err = _band_nodes(ls, lambda p: sphere_signed_distance(p, 10 * H))
    assert _rms(err) < 0.2 * H
    assert _rms(err) < 0.02 * H  # the facets lie within 0.01 h of the sphere


def _rotated_box(extents, rotation, centre):
    box = trimesh.creation.box(extents=extents)
    transform = np.eye(4)
    transform[:3, :3], transform[:3, 3] = rotation, centre
    box.apply_transform(transform)
    return box


def test_from_mesh_rotated_box_and_stl_file(tmp_path):
    extents, rotation, centre = np.array([14.0, 9.0, 6.0]) * H, random_rotation(3), np.array([1.2, -0.4, 2.5]) * H
    box = _rotated_box(extents, rotation, centre)
    path = tmp_path / "box.stl"
    box.export(path)
    reference = lambda p: box_signed_distance(p, extents, rotation, centre)  # noqa: E731
    for source in (box, path, str(path)):
        ls = LevelSet.from_mesh(source, H, compensate=False)
        _, err = _band_nodes(ls, reference)
        assert np.abs(err).max() < 1e-3 * H  # a box mesh is the box itself
    # at points of the box surface, plain distance samples put the interpolated surface 0.04 h
    # inside on average (0.07 h within 1.5 h of an edge, nothing on the faces); compensated, the
    # mean is 0.004 h, and the trilinear surface of an edge, sharper than the grid can hold,
    # alternates between inside and up to about h/6 outside it
    points, _ = trimesh.sample.sample_surface(box, 20000, seed=1)
    plain = LevelSet.from_mesh(box, H, compensate=False).evaluate(points)[0]
    compensated = LevelSet.from_mesh(box, H).evaluate(points)[0]
    assert abs(np.mean(compensated)) < 0.2 * np.mean(plain)
    assert _rms(compensated) < _rms(plain)
    assert compensated.min() > -0.2 * H


# ----------------------------------------------------------------------------- trilinear kernel
def test_evaluate_matches_plain_numpy_trilinear(ellipsoid):
    rng = np.random.default_rng(4)
    points = ellipsoid.origin + rng.uniform(0, 1, (5000, 3)) * (ellipsoid.upper - ellipsoid.origin)
    phi, grad = ellipsoid.evaluate(points)
    phi_ref, grad_ref = trilinear(ellipsoid.phi, ellipsoid.origin, ellipsoid.spacing, points)
    np.testing.assert_allclose(phi, phi_ref, rtol=0, atol=1e-5 * H)
    np.testing.assert_allclose(grad, grad_ref, rtol=0, atol=1e-5)
    # at the nodes the interpolant reproduces the stored values
    nodes = ellipsoid.grid_points()[::37]
    np.testing.assert_allclose(ellipsoid.evaluate(nodes)[0], ellipsoid.phi.reshape(-1)[::37], atol=1e-6)
    # one point, and the threaded kernel
    p0, g0 = ellipsoid.evaluate(points[0])
    assert np.shape(p0) == () and g0.shape == (3,) and p0 == phi[0]
    phi_par, grad_par = ellipsoid.evaluate(points, parallel=True)
    np.testing.assert_array_equal(phi_par, phi)
    np.testing.assert_array_equal(grad_par, grad)


def test_far_points_are_a_lower_bound_of_the_distance(sphere, ellipsoid):
    rng = np.random.default_rng(5)
    directions = fibonacci_sphere(3000)
    for ls, reference in (
        (sphere, lambda p: sphere_signed_distance(p, 10 * H)),
        (ellipsoid, lambda p: ellipsoid_distance_bruteforce(p, SEMI)),
    ):
        radius = np.linalg.norm(ls.upper - ls.origin)
        points = directions * radius * rng.uniform(0.6, 10.0, (3000, 1))
        outside = np.any((points < ls.origin) | (points > ls.upper), axis=1)
        points = points[outside][:400]
        phi, grad = ls.evaluate(points)
        d = reference(points)
        assert np.all(phi >= 0)
        assert np.all(phi <= d + 1e-9)
        assert np.all(phi >= 0.5 * d)  # and not uselessly loose
        # the gradient is that of the returned value (central differences), of length <= 1,
        # and points away from the grid box
        step = 1e-4 * H
        fd = np.stack(
            [(ls.evaluate(points + step * e)[0] - ls.evaluate(points - step * e)[0]) / (2 * step) for e in np.eye(3)],
            axis=1,
        )
        np.testing.assert_allclose(grad, fd, atol=1e-5)
        norm = np.linalg.norm(grad, axis=1)
        assert np.all(norm < 1.0 + 1e-6) and np.median(norm) > 0.99
        box_centre = 0.5 * (ls.origin + ls.upper)
        assert np.all(np.einsum("ij,ij->i", grad, points - box_centre) > 0)


def test_near_the_grid_box_the_bound_holds_up_to_the_interpolation_error(ellipsoid):
    # sqrt(phi_c^2 + d^2) bounds the distance when phi_c is exact; the trilinear phi_c on the box
    # face overestimates a convex distance by up to h^2 kappa / 8, so close to the box (d small)
    # the bound may be exceeded by that much, never more
    rng = np.random.default_rng(8)
    lo, hi = ellipsoid.origin, ellipsoid.upper
    points = rng.uniform(lo - 3 * H, hi + 3 * H, (20000, 3))
    points = points[np.any((points < lo) | (points > hi), axis=1)][:400]
    phi = ellipsoid.evaluate(points)[0]
    d = ellipsoid_distance_bruteforce(points, SEMI)
    assert np.all(phi >= 0)
    assert np.max(phi - d) < 0.03 * H


def test_outside_grid_value_is_continuous_at_the_grid_boundary(ellipsoid):
    rng = np.random.default_rng(6)
    lo, hi = ellipsoid.origin, ellipsoid.upper
    points = lo + rng.uniform(0, 1, (500, 3)) * (hi - lo)
    axis = rng.integers(0, 3, 500)
    side = rng.integers(0, 2, 500)
    points[np.arange(500), axis] = np.where(side == 1, hi[axis], lo[axis])  # on a face
    normal = np.zeros((500, 3))
    normal[np.arange(500), axis] = np.where(side == 1, 1.0, -1.0)
    on_face = ellipsoid.evaluate(points)[0]
    for eps in (1e-6 * H, 1e-3 * H):
        just_in = ellipsoid.evaluate(points - eps * normal)[0]
        just_out = ellipsoid.evaluate(points + eps * normal)[0]
        # both sides move by at most eps: phi is 1-Lipschitz across the face
        assert np.abs(just_out - on_face).max() <= 1.01 * eps + 1e-6
        assert np.abs(just_in - on_face).max() <= 1.01 * eps + 1e-6
    # and the outside value is exactly sqrt(phi_c^2 + d^2) from the face value
    out = ellipsoid.evaluate(points + 2.0 * H * normal)[0]
    np.testing.assert_allclose(out, np.sqrt(on_face**2 + (2.0 * H) ** 2), rtol=1e-6)


# ----------------------------------------------------------------------------- the grid object
def test_grid_geometry_and_immutability(ellipsoid):
    nx, ny, nz = ellipsoid.dims
    assert ellipsoid.phi.shape == (nx, ny, nz) and ellipsoid.phi.dtype == np.float32
    np.testing.assert_allclose(ellipsoid.upper, ellipsoid.origin + (np.array([nx, ny, nz]) - 1) * H)
    points = ellipsoid.grid_points()
    i, j, k = 3, 5, 7
    np.testing.assert_allclose(points[(i * ny + j) * nz + k], ellipsoid.origin + np.array([i, j, k]) * H)
    assert ellipsoid.nbytes == 4 * nx * ny * nz
    # the analytic ellipsoid grid is centred on a node, padded by 3 nodes past the semi-axes
    np.testing.assert_allclose(ellipsoid.origin, -(SEMI + 3 * H))
    with pytest.raises(ValueError):
        ellipsoid.phi[0, 0, 0] = 1.0
    moved = ellipsoid.shifted([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(moved.phi, ellipsoid.phi)
    np.testing.assert_allclose(moved.origin, ellipsoid.origin + [1.0, 2.0, 3.0])
    p = np.array([[0.3, 0.2, 0.1], [11.0, 0.5, 0.5]])
    np.testing.assert_array_equal(moved.evaluate(p + [1.0, 2.0, 3.0])[0], ellipsoid.evaluate(p)[0])


def test_to_mesh_is_the_closed_zero_surface(sphere):
    volume = 4 / 3 * np.pi * 1000 * H**3
    # on a grid of plain distance samples the vertices (linear interpolation along the cell edges)
    # lie inside the sphere and the chords inside them: 0.6 % of the volume
    plain = LevelSet.sphere(10 * H, H, compensate=False).to_mesh()
    assert plain.volume == pytest.approx(0.994 * volume, rel=0.001)
    # on the compensated grid the vertices lie on the trilinear zero set, which follows the sphere
    mesh = sphere.to_mesh()
    assert mesh.is_watertight and mesh.volume > 0
    np.testing.assert_allclose(np.linalg.norm(mesh.vertices, axis=1), 10 * H, atol=0.03 * H)
    assert mesh.volume == pytest.approx(volume, rel=0.003)
    # refined by cubic interpolation of the smooth field: vertices on the sphere, chords 4x closer
    fine = sphere.to_mesh(oversample=2)
    assert fine.is_watertight and len(fine.faces) > 3 * len(mesh.faces)
    np.testing.assert_allclose(np.linalg.norm(fine.vertices, axis=1), 10 * H, atol=0.01 * H)
    assert abs(fine.volume / volume - 1) < 0.3 * abs(plain.volume / volume - 1)
    with pytest.raises(ShapeError, match="oversample must be a positive integer; got 0"):
        sphere.to_mesh(oversample=0)


# ----------------------------------------------------------------------------- bad input
def _grid(value=1.0, shape=(6, 6, 6)):
    phi = np.full(shape, value, dtype=np.float32)
    phi[2:4, 2:4, 2:4] = -0.5
    return phi


@pytest.mark.parametrize(
    "bad, message", [(np.nan, r"2 non-finite values \(NaN or inf\)"), (np.inf, r"2 non-finite values \(NaN or inf\)")]
)
def test_non_finite_grid(bad, message):
    phi = _grid()
    phi[0, 0, 0] = phi[1, 2, 3] = bad
    with pytest.raises(ShapeError, match=message):
        LevelSet(phi, np.zeros(3), 1.0)


def test_invalid_grids():
    with pytest.raises(ShapeError, match="no negative value"):
        LevelSet(np.ones((4, 4, 4)), np.zeros(3), 1.0)
    phi = _grid()
    phi[0, 3, 3] = -0.1
    with pytest.raises(ShapeError, match="on the grid boundary"):
        LevelSet(phi, np.zeros(3), 1.0)
    with pytest.raises(ShapeError, match="3-D grid"):
        LevelSet(np.ones((4, 4)), np.zeros(3), 1.0)
    with pytest.raises(ShapeError, match="origin must be 3 finite values"):
        LevelSet(_grid(), [0.0, np.nan, 0.0], 1.0)
    with pytest.raises(ShapeError, match="NaN or inf"):
        LevelSet.sphere(3.0, 1.0).evaluate([[0.0, np.nan, 0.0]])


@pytest.mark.parametrize("spacing", [0.0, -1.0, np.nan, np.inf])
def test_bad_spacing_everywhere(spacing):
    message = "spacing must be finite and positive"
    with pytest.raises(ShapeError, match=message):
        LevelSet(_grid(), np.zeros(3), spacing)
    with pytest.raises(ShapeError, match=message):
        LevelSet.sphere(5.0, spacing)
    with pytest.raises(ShapeError, match=message):
        LevelSet.ellipsoid(SEMI, spacing)
    mask = np.zeros((6, 6, 6), bool)
    mask[1:5, 1:5, 1:5] = True
    with pytest.raises(ShapeError, match="spacing_zyx must be finite and positive"):
        LevelSet.from_mask(mask, (1.0, spacing, 1.0))
    with pytest.raises(ShapeError, match=message):
        LevelSet.from_mesh(trimesh.creation.icosphere(radius=3.0), spacing)
    with pytest.raises(ShapeError, match="radius must be finite and positive"):
        LevelSet.sphere(spacing, 1.0)
    with pytest.raises(ShapeError, match="semi_axes must be finite and positive"):
        LevelSet.ellipsoid([3.0, spacing, 2.0], 1.0)


def test_bad_masks():
    with pytest.raises(ShapeError, match=r"mask of shape \(8, 8, 8\) is empty"):
        LevelSet.from_mask(np.zeros((8, 8, 8), bool), 1.0)
    with pytest.raises(ShapeError, match=r"mask of shape \(8, 8, 8\) is empty"):
        LevelSet.from_mask(np.full((8, 8, 8), 0.2), 1.0)  # partial volume, nothing >= 0.5
    for axis, name in enumerate("zyx"):
        mask = np.zeros((8, 8, 8), bool)
        mask[2:6, 2:6, 2:6] = True
        index = [slice(2, 6)] * 3
        index[axis] = slice(5, 8)  # reaches the last plane along this axis
        mask[tuple(index)] = True
        with pytest.raises(ShapeError, match=f"touches its crop border on axis {name}"):
            LevelSet.from_mask(mask, 1.0)
    one = np.zeros((5, 5, 5), bool)
    one[2, 2, 2] = True
    with pytest.raises(ShapeError, match="only 1 voxels of material; at least 8"):
        LevelSet.from_mask(one, 1.0)
    with pytest.raises(ShapeError, match="mask contains NaN or inf"):
        LevelSet.from_mask(np.where(np.arange(125).reshape(5, 5, 5) == 62, np.nan, 0.0), 1.0)
    with pytest.raises(ShapeError, match=r"mask values must lie in \[0, 1\]"):
        LevelSet.from_mask(np.full((5, 5, 5), 2.0), 1.0)
    with pytest.raises(ShapeError, match=r"mask must be 3-D \(z, y, x\)"):
        LevelSet.from_mask(np.ones((5, 5)), 1.0)


def test_bad_meshes_and_implicit_functions(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=5.0)
    open_mesh = trimesh.Trimesh(sphere.vertices, sphere.faces[:-3], process=False)
    edges = np.sort(open_mesh.faces[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)
    _, count = np.unique(edges, axis=0, return_counts=True)
    n_open = int(np.sum(count == 1))
    assert len(open_mesh.faces) == 317 and n_open > 0
    with pytest.raises(ShapeError, match=rf"mesh is not watertight \(317 faces, {n_open} open edges\)"):
        LevelSet.from_mesh(open_mesh, 1.0)
    path = tmp_path / "open.stl"
    open_mesh.export(path)
    with pytest.raises(ShapeError, match=f"{path.name}: mesh is not watertight"):
        LevelSet.from_mesh(path, 1.0)
    with pytest.raises(ShapeError, match="cannot read mesh file .*missing.stl"):
        LevelSet.from_mesh(tmp_path / "missing.stl", 1.0)
    with pytest.raises(ShapeError, match="nowhere negative"):
        LevelSet.from_implicit(lambda p: np.ones(p.shape[:-1]), [-1, -1, -1], [1, 1, 1], 1.0)
