"""Label volumes of different shapes are refused naming both, with both shapes."""

import numpy as np
import pytest

from imaging.metrics import compare_labels, match_labels
from lsdem.errors import ShapeError


def test_a_shape_mismatch_names_both_volumes_and_shapes():
    pred, truth = np.zeros((4, 5, 6), np.uint32), np.zeros((4, 5, 7), np.uint32)
    message = "label volumes of different shapes: seg.h5 is (4, 5, 6), truth.tif is (4, 5, 7)"
    for compare in (compare_labels, match_labels):
        with pytest.raises(ShapeError) as err:
            compare(pred, truth, names=("seg.h5", "truth.tif"))
        assert str(err.value) == message
    with pytest.raises(ShapeError, match=r"pred is \(4, 5, 6\), truth is \(4, 5, 7\)"):
        compare_labels(pred, truth)
