"""The Volume type: validation, read-only geometry, derived quantities."""

import numpy as np
import pytest

from imaging.volume import Volume
from lsdem.errors import ShapeError


def test_volume_geometry_and_defaults():
    data = np.zeros((4, 5, 6), np.uint16)
    vol = Volume(data, spacing=(2.0, 1.0, 0.5), origin=(1.0, 2.0, 3.0), meta={"source": "a.tif"})
    assert vol.data is data  # not copied
    assert vol.shape == (4, 5, 6) and vol.dtype == np.uint16
    assert vol.spacing.tolist() == [2.0, 1.0, 0.5] and vol.spacing.dtype == np.float64
    assert vol.extent.tolist() == [8.0, 5.0, 3.0]
    assert vol.voxel_volume == 1.0
    assert vol.units == "m" and vol.meta["source"] == "a.tif"
    iso = Volume(data, spacing=3.0)
    assert iso.spacing.tolist() == [3.0] * 3 and iso.origin.tolist() == [0.0] * 3
    with pytest.raises(ValueError):
        vol.spacing[0] = 1.0  # read-only
    moved = vol.replace(origin=(0.0, 0.0, 0.0))
    assert moved.origin.tolist() == [0.0] * 3 and vol.origin.tolist() == [1.0, 2.0, 3.0]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"data": np.zeros((4, 4))},
        {"data": np.zeros((2, 2, 2, 2))},
        {"spacing": 0.0},
        {"spacing": (1.0, -1.0, 1.0)},
        {"spacing": (1.0, np.nan, 1.0)},
        {"spacing": (1.0, 1.0)},
        {"origin": (0.0, np.inf, 0.0)},
    ],
)
def test_invalid_volumes_raise(kwargs):
    args = {"data": np.zeros((2, 2, 2)), **kwargs}
    with pytest.raises(ShapeError):
        Volume(**args)
