"""Compensation of the curvature bias of trilinear interpolation (lsdem.shapes.curvature).

The trilinear interpolant of exact distance samples lies inside a convex surface by h^2/12 times the
Laplacian of the distance on average over a cell (h^2 / (6R) on a sphere of radius R). Every
constructor stores the distance pre-compensated for it; here, against closed-form distances: the
interpolated phi at points of the true surface (its mean is the bias) for every constructor of a
sphere and an ellipsoid at D/10 and D/20, with and without the compensation; the mass properties
of the compensated grids against closed forms, and against an independent count of the trilinear
body; and the plane-contact proxy of docs/resolution.md (deepest point and volume of the
interpolated body beyond a plane at 2 % D overlap).
"""

import numpy as np
import pytest
import trimesh
from _naive_shapes import (
    ellipsoid_cap_volume,
    ellipsoid_inertia,
    ellipsoid_support,
    ellipsoid_surface_points,
    ellipsoid_volume,
    fibonacci_sphere,
    partial_volume_mask,
    penetration_below_plane,
    random_rotation,
)

from lsdem import LevelSet, ShapeError
from lsdem.shapes.curvature import (
    BAND,
    TAPER,
    band_weight,
    compensate_interpolation,
    curvature_shift,
    second_differences,
    smooth_samples,
)
from lsdem.shapes.mass import level_set_mass_properties

SEMI = np.array([1.5, 1.0, 0.6])  # the ellipsoid; D is its equivalent diameter
D_ELLIPSOID = 2 * np.prod(SEMI) ** (1 / 3)
ROTATION = random_rotation(7)
CENTRE = np.array([0.033, -0.021, 0.017])


def _on_sphere(n=6000):
    return fibonacci_sphere(n)


def _on_ellipsoid(n=6000):
    return ellipsoid_surface_points(SEMI, n, seed=4)  # uniform by area


def _mask(inside, lower, upper, h):
    """Partial-volume mask (4^3 samples per voxel) of a region in a box, voxel size h, and the
    physical origin (z, y, x) of its voxel [0, 0, 0]."""
    n = np.ceil((upper - lower) / h).astype(int) + 7
    origin = 0.5 * (lower + upper) - 0.5 * (n - 1) * h
    mask = partial_volume_mask(lambda p: inside(p + origin), tuple(n[::-1]), (h, h, h), 4)
    return mask, origin[::-1]


def _sphere(kind, h, compensate):
    """A unit sphere centred at CENTRE (at the origin for the closed form) by one constructor."""
    if kind == "closed form":
        return LevelSet.sphere(1.0, h, compensate=compensate), np.zeros(3)
    if kind == "implicit":
        return LevelSet.from_implicit(
            lambda p: np.linalg.norm(p - CENTRE, axis=-1) - 1.0, CENTRE - 1.05, CENTRE + 1.05, h, compensate=compensate
        ), CENTRE
    if kind == "superellipsoid":
        return LevelSet.superellipsoid((1.0, 1.0, 1.0), (1.0, 1.0), h, compensate=compensate), np.zeros(3)
    if kind == "mesh":
        mesh = trimesh.creation.icosphere(subdivisions=6, radius=1.0)  # facets within 2e-4 of the sphere
        return LevelSet.from_mesh(mesh, h, compensate=compensate), np.zeros(3)
    mask, origin = _mask(lambda p: np.linalg.norm(p - CENTRE, axis=-1) < 1.0, CENTRE - 1, CENTRE + 1, h)
    # "before" is the mask path as it was: no smoothing correction, no volume offset, no compensation
    options = {} if compensate else dict(correct_smoothing=False, preserve_volume=False, compensate=False)
    return LevelSet.from_mask(mask, h, origin, **options), CENTRE


def _ellipsoid(kind, h, compensate):
    """The ellipsoid, rotated by ROTATION about CENTRE (axis-aligned at the origin for the closed
    form and the superellipsoid)."""
    identity = (np.zeros(3), np.eye(3))
    if kind == "closed form":
        return LevelSet.ellipsoid(SEMI, h, compensate=compensate), identity
    if kind == "superellipsoid":
        return LevelSet.superellipsoid(SEMI, (1.0, 1.0), h, compensate=compensate), identity
    if kind == "mesh":
        mesh = trimesh.creation.icosphere(subdivisions=6, radius=1.0)
        mesh.vertices = mesh.vertices * SEMI
        return LevelSet.from_mesh(mesh, h, compensate=compensate), identity

    def f(p):
        return np.sum((((p - CENTRE) @ ROTATION) / SEMI) ** 2, axis=-1)

    if kind == "implicit":
        ls = LevelSet.from_implicit(
            lambda p: np.sqrt(f(p)) - 1.0, CENTRE - SEMI.max() - h, CENTRE + SEMI.max() + h, h, compensate=compensate
        )
        return ls, (CENTRE, ROTATION)
    mask, origin = _mask(lambda p: f(p) < 1.0, CENTRE - SEMI.max(), CENTRE + SEMI.max(), h)
    options = {} if compensate else dict(correct_smoothing=False, preserve_volume=False, compensate=False)
    return LevelSet.from_mask(mask, h, origin, **options), (CENTRE, ROTATION)


KINDS = ["closed form", "implicit", "superellipsoid", "mesh", "mask"]


# ----------------------------------------------------------------------------- the operators
def test_second_differences_and_band_by_hand():
    x = np.arange(7.0)
    phi = np.broadcast_to((0.5 * x**2)[:, None, None], (7, 5, 4)).copy()  # d2/dx2 = 1 everywhere
    d2 = second_differences(phi, 2.0)  # spacing 2: nodes at 0, 2, 4, ... so phi'' = 1/4 ... clipped at 1/2
    np.testing.assert_allclose(d2[0, 1:-1], 0.25)
    np.testing.assert_array_equal(d2[0, [0, -1]], 0.0)  # the faces normal to x have no neighbour
    np.testing.assert_array_equal(d2[1:], 0.0)
    np.testing.assert_allclose(second_differences(10 * phi, 2.0)[0, 1:-1], 0.5)  # clipped at 1 / h
    # the weight: 1 outside and down to BAND h below the surface, 0 from (BAND + TAPER) h down
    h = 0.5
    depth = np.array([5.0, 0.0, -BAND * h, -(BAND + 0.5 * TAPER) * h, -(BAND + TAPER) * h, -10.0])
    np.testing.assert_allclose(band_weight(depth, h), [1, 1, 1, 0.5, 0, 0])
    # a smoothing of per-axis variances v moves the level sets by 1/2 sum v_a phi_aa
    np.testing.assert_allclose(curvature_shift(phi, 2.0, (0.4, 7.0, 9.0))[1:-1], 0.5 * 0.4 * 0.25)
    with pytest.raises(ShapeError, match=r"phi must be a 3-D grid; got shape \(7,\)"):
        second_differences(x, 1.0)


def test_sphere_grid_values_and_inverse():
    # |x| - R has the Laplacian 2/|x|: the stored values are d - h^2 / (6 |x|) near the surface,
    # the deep interior (inscribed radius) keeps the distance, and smooth_samples inverts the
    # compensation to order h^4
    h = 0.1
    plain = LevelSet.sphere(1.0, h, compensate=False)
    stored = LevelSet.sphere(1.0, h)
    r = np.linalg.norm(plain.grid_points(), axis=1).reshape(plain.dims)
    near = np.abs(r - 1.0) < 2 * h
    d = plain.phi.astype(np.float64)
    np.testing.assert_allclose(stored.phi[near], d[near] - h**2 / (6 * r[near]), atol=2e-4 * h)
    deep = d < -(BAND + TAPER) * h
    np.testing.assert_array_equal(stored.phi[deep], plain.phi[deep])
    assert stored.phi.min() == plain.phi.min()
    near = np.abs(d) < 1.5 * h  # (to 1e-3 h down to the start of the taper)
    assert np.abs(smooth_samples(stored.phi, h) - d)[near].max() < 5e-4 * h
    np.testing.assert_allclose(compensate_interpolation(d, h), stored.phi, atol=1e-6)


# ----------------------------------------------------------------------------- the bias, every constructor
@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("cells", [10, 20])
def test_interpolated_sphere_surface_loses_its_bias(kind, cells):
    h = 2.0 / cells
    before, centre = _sphere(kind, h, compensate=False)
    after, _ = _sphere(kind, h, compensate=True)
    points = _on_sphere() + centre
    phi_before, phi_after = before.evaluate(points)[0], after.evaluate(points)[0]
    # the closed form of the bias with plain samples: h^2 / (6 R) (the laplacian 2/R times h^2/12)
    if kind == "closed form":
        assert np.mean(phi_before) == pytest.approx(h**2 / 6, rel=0.05)
    assert abs(np.mean(phi_after)) < 0.2 * abs(np.mean(phi_before))
    assert np.sqrt(np.mean(phi_after**2)) <= np.sqrt(np.mean(phi_before**2))


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("cells", [10, 20])
def test_interpolated_ellipsoid_surface_loses_its_bias(kind, cells):
    h = D_ELLIPSOID / cells
    before, (centre, rotation) = _ellipsoid(kind, h, compensate=False)
    after, _ = _ellipsoid(kind, h, compensate=True)
    points = _on_ellipsoid() @ rotation.T + centre
    phi_before, phi_after = before.evaluate(points)[0], after.evaluate(points)[0]
    assert abs(np.mean(phi_after)) < 0.2 * abs(np.mean(phi_before))
    assert np.sqrt(np.mean(phi_after**2)) <= np.sqrt(np.mean(phi_before**2))


# ----------------------------------------------------------------------------- mass properties
@pytest.mark.parametrize("kind", ["closed form", "implicit", "mesh", "mask"])
@pytest.mark.parametrize("cells", [10, 20])
def test_compensated_grids_keep_the_closed_form_mass_properties(kind, cells):
    h = D_ELLIPSOID / cells
    ls, (centre, rotation) = _ellipsoid(kind, h, compensate=True)
    props = level_set_mass_properties(ls)
    # measured: 0.01 % (closed form, mesh, mask), 0.27 % / 0.04 % (implicit at D/10 / D/20, whose
    # facets at h/3 are chords inside the surface)
    assert props.volume == pytest.approx(ellipsoid_volume(SEMI), rel=0.004 if kind == "implicit" else 0.001)
    assert np.linalg.norm(props.centroid - centre) < 0.01 * h
    tensor = rotation @ np.diag(ellipsoid_inertia(SEMI)) @ rotation.T
    assert np.abs(props.inertia - tensor).max() / np.abs(tensor).max() < (0.008 if cells == 10 else 0.002)


@pytest.mark.parametrize("compensate", [True, False])
def test_mass_is_that_of_the_trilinear_body(compensate):
    # an independent count of the region where the interpolant is negative, on a lattice of 6^3
    # points per cell at a random offset, against the mass properties of the same grid: the plain
    # grid's body is smaller than the ellipsoid by about h^2/12 times the laplacian (2.2 % here)
    h = D_ELLIPSOID / 10
    ls = LevelSet.ellipsoid(SEMI, h, compensate=compensate)
    rng = np.random.default_rng(2)
    k = 6
    axes = [ls.origin[a] + (np.arange((ls.dims[a] - 1) * k) + rng.uniform()) * h / k for a in range(3)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    inside = ls.evaluate(points)[0] < 0
    counted = np.count_nonzero(inside) * (h / k) ** 3
    props = level_set_mass_properties(ls)
    assert props.volume == pytest.approx(counted, rel=0.001)
    centroid = points[inside].mean(axis=0)
    assert np.linalg.norm(props.centroid - centroid) < 0.005 * h
    exact = ellipsoid_volume(SEMI)
    if compensate:
        assert counted == pytest.approx(exact, rel=0.001)
    else:
        assert 0.97 < counted / exact < 0.99


# ----------------------------------------------------------------------------- a plane pressed on the grain
@pytest.mark.slow
@pytest.mark.parametrize("body", ["sphere", "ellipsoid"])
@pytest.mark.parametrize("cells", [10, 20])
def test_plane_contact_proxy(body, cells):
    """The engine's contact with a plane at overlap delta = 0.02 D sees the interpolated body: the
    deepest point below the plane (the linear law's depth) and the volume below it (the volumetric
    law's force). Against the exact delta and cap volume, in 8 random directions."""
    semi = np.ones(3) if body == "sphere" else SEMI
    diameter = 2 * np.prod(semi) ** (1 / 3)
    h, delta = diameter / cells, 0.02 * diameter
    normals = np.random.default_rng(11).normal(size=(8, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    errors = {}
    for compensate in (False, True):
        ls = (
            LevelSet.sphere(1.0, h, compensate=compensate)
            if body == "sphere"
            else LevelSet.ellipsoid(semi, h, compensate=compensate)
        )
        rows = []
        for n in normals:
            support = ellipsoid_support(semi, n)
            radius = np.sqrt(2 * delta * semi.max() ** 2 / semi.min()) + 2 * h
            depth, volume = penetration_below_plane(ls.evaluate, n, semi**2 * n / support, delta, radius, 0.1 * h, h)
            rows.append((depth / delta - 1, volume / ellipsoid_cap_volume(semi, n, delta) - 1))
        errors[compensate] = np.array(rows)
    before, after = errors[False], errors[True]
    # plain samples: the body lies inside the surface, the cap loses 8 % (D/20) to 31 % (D/10)
    assert np.all(before[:, 1] < -0.04)
    assert np.abs(after[:, 1]).mean() < 0.2 * np.abs(before[:, 1]).mean()
    assert np.abs(after[:, 1]).max() < (0.06 if cells == 10 else 0.01)
    # the deepest point follows the largest excursion of the interpolant, which after the
    # compensation lies on both sides of the surface: smaller on average, not 5 times
    assert np.abs(after[:, 0]).mean() < np.abs(before[:, 0]).mean()
