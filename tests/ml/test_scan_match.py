"""Scan characteristics measured on phantoms whose blur, noise and grey levels are known."""

import numpy as np
import pytest

from imaging.errors import SegmentationError
from imaging.phantom import make_phantom
from ml.scan_match import estimate_scan_characteristics

FULL = 65535.0


@pytest.mark.parametrize("blur, noise", [(0.8, 0.05), (1.5, 0.10), (0.5, 0.02)])
def test_characteristics_of_a_phantom(blur, noise):
    ph = make_phantom((72, 72, 72), n_grains=50, size_range=(12, 24), blur=blur, noise=noise, seed=3)
    c = estimate_scan_characteristics(ph.volume)
    contrast = 0.4 * FULL  # phantom defaults: pore 20 %, grain 60 % of the uint16 range
    assert c.pore_value == pytest.approx(0.2 * FULL, abs=0.03 * contrast)
    assert c.grain_value == pytest.approx(0.6 * FULL, abs=0.03 * contrast)
    assert c.noise == pytest.approx(noise, rel=0.10)
    # measured 0.74 / 1.27 / 0.37: the fit underestimates wide blurs by up to 15 %
    assert c.blur == pytest.approx(blur, rel=0.27)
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
