"""The single conversion between image axes (z, y, x) and physical axes (x, y, z)."""

import numpy as np
import pytest

from lsdem import ShapeError
from lsdem.axes import check_spacing, image_index_to_physical, image_to_physical


def test_image_to_physical_reverses_axes_and_spacing():
    image = np.arange(2 * 3 * 4).reshape(2, 3, 4)  # nz = 2, ny = 3, nx = 4
    array, spacing = image_to_physical(image, (3.0, 2.0, 1.0))
    assert array.shape == (4, 3, 2)
    np.testing.assert_array_equal(spacing, [1.0, 2.0, 3.0])
    for z, y, x in [(0, 0, 0), (1, 2, 3), (1, 0, 2), (0, 2, 1)]:
        assert array[x, y, z] == image[z, y, x]
    assert np.shares_memory(array, image)  # a view, the input is not copied or modified
    _, spacing = image_to_physical(image, 0.5)
    np.testing.assert_array_equal(spacing, [0.5, 0.5, 0.5])


def test_image_index_to_physical_by_hand():
    # voxel (z, y, x) = (1, 2, 3) with spacing (dz, dy, dx) = (0.5, 2, 1) and origin (10, 20, 30)
    p = image_index_to_physical([1, 2, 3], (0.5, 2.0, 1.0), (10.0, 20.0, 30.0))
    np.testing.assert_allclose(p, [30 + 3 * 1.0, 20 + 2 * 2.0, 10 + 1 * 0.5])
    many = image_index_to_physical(np.array([[0, 0, 0], [2.5, 1, 0]]), 2.0)
    np.testing.assert_allclose(many, [[0, 0, 0], [0, 2, 5]])


@pytest.mark.parametrize(
    "spacing, message",
    [
        (0.0, r"spacing must be finite and positive; got 0.0"),
        (-1.0, r"spacing must be finite and positive"),
        ((1.0, np.nan, 1.0), r"spacing must be finite and positive"),
        ((1.0, 2.0), r"spacing must be a scalar or 3 values; got \(1.0, 2.0\)"),
    ],
)
def test_check_spacing_rejects(spacing, message):
    with pytest.raises(ShapeError, match=message):
        check_spacing(spacing)


def test_check_spacing_and_bad_images():
    np.testing.assert_array_equal(check_spacing(2.0), [2.0, 2.0, 2.0])
    np.testing.assert_array_equal(check_spacing((1, 2, 3)), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(check_spacing(0.5, ndim=1), [0.5])
    with pytest.raises(ShapeError, match=r"image array must be 3-D \(z, y, x\); got shape \(4, 4\)"):
        image_to_physical(np.zeros((4, 4)), 1.0)
    with pytest.raises(ShapeError, match="spacing_zyx must be finite and positive"):
        image_to_physical(np.zeros((2, 2, 2)), (1.0, 0.0, 1.0))
    with pytest.raises(ShapeError, match="spacing_zyx must be finite and positive"):
        image_index_to_physical([0, 0, 0], -1.0)
