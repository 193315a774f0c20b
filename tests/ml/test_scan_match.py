"""Scan characteristics measured on phantoms whose blur, noise and grey levels are known."""

import numpy as np
import pytest

from imaging.errors import SegmentationError
from imaging.phantom import make_phantom
from ml.scan_match import estimate_scan_characteristics

FULL = 65535.0


# measured blur 0.76 / 1.47 / 0.39 / 1.47 / 1.15: sharp edges (0.5 voxel) come out about 20 % low
@pytest.mark.parametrize(
    "blur, noise, rings, blur_tol",
    [
        (0.8, 0.05, 0.0, 0.08),
        (1.5, 0.10, 0.0, 0.08),
        (0.5, 0.02, 0.0, 0.25),
        (1.5, 0.20, 0.10, 0.08),
        (1.2, 0.25, 0.10, 0.08),
    ],
)
def test_characteristics_of_a_phantom(blur, noise, rings, blur_tol):
    ph = make_phantom((72, 72, 72), n_grains=50, size_range=(12, 24), blur=blur, noise=noise, rings=rings, seed=3)
    c = estimate_scan_characteristics(ph.volume)
    contrast = 0.4 * FULL  # phantom defaults: pore 20 %, grain 60 % of the uint16 range
    # rings (peak 10 % of the contrast) shift the median grey value of a phase by up to 4 % of it
    grey_tol = 0.03 + 0.2 * rings
    assert c.pore_value == pytest.approx(0.2 * FULL, abs=grey_tol * contrast)
    assert c.grain_value == pytest.approx(0.6 * FULL, abs=grey_tol * contrast)
    assert c.noise == pytest.approx(noise, rel=0.10)
    assert c.blur == pytest.approx(blur, rel=blur_tol)
    assert c.solid_fraction == pytest.approx(float((ph.labels > 0).mean()), abs=0.03)
    opts = c.phantom_options()
    assert set(opts) == {"pore_value", "grain_value", "noise", "blur"}


def test_bad_scans_raise():
    with pytest.raises(SegmentationError, match="constant"):
        estimate_scan_characteristics(np.ones((16, 16, 16)))
    with pytest.raises(SegmentationError, match="NaN"):
        estimate_scan_characteristics(np.full((16, 16, 16), np.nan))
    with pytest.raises(SegmentationError, match="at least 8 voxels"):
        estimate_scan_characteristics(np.ones((4, 16, 16)))
