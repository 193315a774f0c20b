"""Grains from voxel masks keep the volume their grey values carry, and their moments follow.

Masks are made by supersampling the analytic inside-test of rotated ellipsoids and superellipsoids
(8^3 samples per voxel below 16 voxels across, 4^3 above) at random sub-voxel offsets, with cubic
and with 1.5 times longer z voxels. The level set from ``LevelSet.from_mask`` must hold the mask's
partial-volume sum as its volume, and match the closed-form volume (Beta functions,
tests/_naive_shapes.py) and principal moments; its surface error (RMS of the interpolated phi at
points of the true surface) must be no worse than that of the mask path without the corrections
(``correct_smoothing=False, preserve_volume=False, compensate=False``, how it was built before).
"""

import numpy as np
import pytest
from _naive_shapes import (
    ellipsoid_inertia,
    ellipsoid_volume,
    random_rotation,
    rotated_superellipsoid_mask,
    superellipsoid_function,
    superellipsoid_inertia,
    superellipsoid_surface,
    superellipsoid_volume,
)

from lsdem import LevelSet, Shape
from lsdem.shapes.mass import level_set_mass_properties

LEGACY = dict(correct_smoothing=False, preserve_volume=False, compensate=False)
ISO, LONG_Z = (1.0, 1.0, 1.0), (1.5, 1.0, 1.0)


def _grain(semi, exponents, spacing_zyx, seed, binary=False):
    rotation = random_rotation(100 + seed)
    mask, centre = rotated_superellipsoid_mask(
        semi, exponents, rotation, spacing_zyx, seed, supersample=8 if 2 * max(semi) < 16 else 4
    )
    return (mask >= 0.5 if binary else mask), centre, rotation


def _errors(ls, semi, exponents, centre, rotation, h):
    """Relative volume error, worst relative principal-moment error, RMS of phi on the true
    surface (in units of h)."""
    props = level_set_mass_properties(ls)
    moments = props.principal()[0]
    inertia = np.sort(superellipsoid_inertia(semi, exponents))
    points, _ = superellipsoid_surface(semi, exponents, 4000)
    phi = ls.evaluate(points @ rotation.T + centre)[0] / h
    return (
        props.volume / superellipsoid_volume(semi, exponents) - 1,
        np.abs(moments / inertia - 1).max(),
        float(np.sqrt(np.mean(phi**2))),
    )


# ----------------------------------------------------------------------------- the references
def test_superellipsoid_closed_forms():
    semi = (12.0, 8.0, 5.0)
    assert superellipsoid_volume(semi, (1.0, 1.0)) == pytest.approx(ellipsoid_volume(semi), rel=1e-12)
    np.testing.assert_allclose(superellipsoid_inertia(semi, (1.0, 1.0)), ellipsoid_inertia(semi), rtol=1e-12)
    assert superellipsoid_volume(semi, (1e-6, 1e-6)) == pytest.approx(8 * 12 * 8 * 5, rel=1e-4)  # the box
    # an independent midpoint quadrature over one octant (cells of 1/150 of the semi-axes)
    exponents = (0.5, 0.7)
    n = 150
    u = (np.arange(n) + 0.5) / n
    q = np.stack(np.meshgrid(u * semi[0], u * semi[1], u * semi[2], indexing="ij"), axis=-1)
    inside = superellipsoid_function(q, semi, exponents) < 1.0
    cell = np.prod(semi) / n**3
    volume = 8 * np.count_nonzero(inside) * cell
    second = 8 * np.array([np.sum(q[..., a][inside] ** 2) for a in range(3)]) * cell
    assert superellipsoid_volume(semi, exponents) == pytest.approx(volume, rel=2e-4)
    np.testing.assert_allclose(
        superellipsoid_inertia(semi, exponents),
        [second[1] + second[2], second[0] + second[2], second[0] + second[1]],
        rtol=5e-4,
    )


# ----------------------------------------------------------------------------- partial-volume masks
# (semi-axes in voxels of the smallest size, exponents, voxel size zyx, moment tolerance). The
# tolerances are the worst over seven random poses, rounded up. The 0.6 % holds for grains 10
# voxels thick (semi-axes 12, 8, 5), but for the pinched superellipsoid (1.5, 1.2) with the longer
# z voxels (0.65 %); smaller grains reach 0.5-1 % at 8-12 voxels across and 1.4 % (2.4 % with the
# longer z voxels) for a sphere 6 voxels across, where the marching-cubes surface of the grain no
# longer resolves its shape to that accuracy (the mask's own box-corrected second moments are
# still right to 0.3 %: the voxels carry the volume exactly, the shape only approximately).
CASES = [
    ((3.0, 3.0, 3.0), (1.0, 1.0), ISO, 0.015),
    ((4.5, 3.5, 3.0), (1.0, 1.0), ISO, 0.008),
    ((6.0, 4.0, 3.0), (1.0, 1.0), ISO, 0.010),
    ((4.0, 3.5, 3.0), (0.5, 0.5), ISO, 0.010),
    ((12.0, 8.0, 5.0), (1.0, 1.0), ISO, 0.006),
    ((12.0, 8.0, 5.0), (0.5, 0.5), ISO, 0.006),
    ((12.0, 8.0, 5.0), (1.5, 1.2), ISO, 0.006),
    ((20.0, 12.0, 8.0), (0.3, 0.8), ISO, 0.006),
    ((3.0, 3.0, 3.0), (1.0, 1.0), LONG_Z, 0.025),
    ((6.0, 4.0, 3.0), (1.0, 1.0), LONG_Z, 0.020),
    ((12.0, 8.0, 5.0), (1.0, 1.0), LONG_Z, 0.006),
    ((12.0, 8.0, 5.0), (0.5, 0.5), LONG_Z, 0.006),
    ((12.0, 8.0, 5.0), (1.5, 1.2), LONG_Z, 0.008),
    ((20.0, 12.0, 8.0), (0.3, 0.8), LONG_Z, 0.006),
]


@pytest.mark.slow
@pytest.mark.parametrize("semi, exponents, spacing_zyx, moment_tolerance", CASES)
def test_partial_volume_grain_keeps_volume_and_moments(semi, exponents, spacing_zyx, moment_tolerance):
    seed = int(10 * sum(semi) + 100 * exponents[0] + 10 * spacing_zyx[0])
    mask, centre, rotation = _grain(semi, exponents, spacing_zyx, seed)
    carried = mask.sum() * np.prod(spacing_zyx)
    assert carried == pytest.approx(superellipsoid_volume(semi, exponents), rel=0.001)  # the mask itself
    h = min(spacing_zyx)
    ls = LevelSet.from_mask(mask, spacing_zyx)
    assert level_set_mass_properties(ls).volume == pytest.approx(carried, rel=1e-6)
    volume, moments, rms = _errors(ls, semi, exponents, centre, rotation, h)
    old_volume, old_moments, old_rms = _errors(
        LevelSet.from_mask(mask, spacing_zyx, **LEGACY), semi, exponents, centre, rotation, h
    )
    assert abs(volume) < 0.003
    assert moments < moment_tolerance
    assert moments < 0.25 * old_moments  # 0.7-25 % before
    assert rms <= old_rms
    assert rms < 0.08


def test_each_correction_does_its_part():
    """On a grain 10 voxels thick, with the interpolation compensated: the iso-surface of the
    smoothed mask holds 1 % too little volume; the smoothing correction alone removes three
    quarters of that (the rest is the part of the smoothing and marching-cubes shift its leading
    order misses), the volume offset the remainder, and without the smoothing correction the
    volume is right but the moments lag (the far ends, more curved, shrink more than the flat
    sides)."""
    semi, exponents = (12.0, 8.0, 5.0), (1.0, 1.0)
    mask, centre, rotation = _grain(semi, exponents, ISO, seed=3)
    iso_surface = LevelSet.from_mask(mask, ISO, correct_smoothing=False, preserve_volume=False)
    corrected = LevelSet.from_mask(mask, ISO, preserve_volume=False)
    shrunk = _errors(iso_surface, semi, exponents, centre, rotation, 1.0)[0]
    assert shrunk < -0.008
    assert abs(_errors(corrected, semi, exponents, centre, rotation, 1.0)[0]) < 0.35 * abs(shrunk)
    offset_only = LevelSet.from_mask(mask, ISO, correct_smoothing=False)
    assert level_set_mass_properties(offset_only).volume == pytest.approx(mask.sum(), rel=1e-6)
    default = LevelSet.from_mask(mask, ISO)
    assert (
        _errors(default, semi, exponents, centre, rotation, 1.0)[1]
        < 0.5 * _errors(offset_only, semi, exponents, centre, rotation, 1.0)[1]
    )


def test_a_coarser_grid_keeps_the_volume_too():
    semi, exponents = (12.0, 8.0, 5.0), (0.5, 0.5)
    mask, centre, rotation = _grain(semi, exponents, LONG_Z, seed=4)
    ls = LevelSet.from_mask(mask, LONG_Z, spacing=2.0)
    assert ls.spacing == 2.0
    assert level_set_mass_properties(ls).volume == pytest.approx(mask.sum() * 1.5, rel=1e-6)
    shape = Shape.from_level_set(ls, 200)
    assert shape.volume == pytest.approx(superellipsoid_volume(semi, exponents), rel=0.003)


# ----------------------------------------------------------------------------- binary masks
@pytest.mark.parametrize("spacing_zyx", [ISO, LONG_Z])
def test_binary_grain_keeps_the_voxel_count(spacing_zyx):
    semi, exponents = (12.0, 8.0, 5.0), (1.0, 1.0)
    mask, centre, rotation = _grain(semi, exponents, spacing_zyx, seed=5, binary=True)
    ls = LevelSet.from_mask(mask, spacing_zyx)
    count = np.count_nonzero(mask) * np.prod(spacing_zyx)
    assert level_set_mass_properties(ls).volume == pytest.approx(count, rel=1e-6)
    # the count itself is off by up to 1 % at this size; the moments improve on the old path's 6-10 %
    _, moments, rms = _errors(ls, semi, exponents, centre, rotation, 1.0)
    _, old_moments, old_rms = _errors(
        LevelSet.from_mask(mask, spacing_zyx, **LEGACY), semi, exponents, centre, rotation, 1.0
    )
    assert moments < 0.3 * old_moments
    assert rms < old_rms
