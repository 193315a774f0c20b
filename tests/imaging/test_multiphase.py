"""Scans of more than two phases: the grain phase and the specimen mask of imaging.segment.

Phantoms with ground truth (tests/_multiphase.py): grains in a matrix of a third grey level with
air around the specimen, and grains packed inside a cylinder wall with air outside. The default
segmentation takes the matrix or the wall for grain; the grain phase (`phase=`) or the specimen
mask (`mask="auto"`, a given mask) recovers the grains, scored against the truth with
imaging.metrics.
"""

import numpy as np
import pytest
from _multiphase import AIR, GRAIN, MATRIX, _radius, grains_in_cell, grains_in_matrix
from scipy import ndimage
from skimage.filters import threshold_multiotsu

import imaging
from imaging.errors import SegmentationError
from imaging.metrics import compare_labels
from imaging.segment import binarize, phase_range, specimen_mask

WALL = 6.0


@pytest.fixture(scope="module")
def matrix():
    return grains_in_matrix(seed=0)


@pytest.fixture(scope="module")
def cell():
    return grains_in_cell(seed=0, wall=WALL)


def _f1(seg, truth):
    return compare_labels(seg.labels, truth)["f1"][0.5]


def _largest_share(labels):
    counts = np.bincount(labels.ravel())[1:]
    return counts.max() / counts.sum()


def test_grains_in_a_matrix_are_one_grain_by_default_and_found_by_their_phase(matrix):
    vol, truth = matrix
    assert truth.max() >= 20
    default = imaging.segment(vol)
    assert default.n_grains == 1 and _largest_share(default.labels) == 1.0 and _f1(default, truth) == 0.0
    # the brightest of three multi-Otsu classes
    by_class = imaging.segment(vol, phase=2, classes=3)
    assert _f1(by_class, truth) >= 0.9 and by_class.info["options"]["phase"] == 2
    assert "grains are the phase 2 of 3 multi-Otsu classes" in by_class.reason
    # a grey range between the matrix and the grains (the phantom's levels, scaled by 4000)
    by_range = imaging.segment(vol, phase=(0.5 * (MATRIX + GRAIN) * 4000, 65535))
    assert _f1(by_range, truth) >= 0.9
    # the specimen without the air around it: matrix and grains are two phases inside it
    masked = imaging.segment(vol, mask="auto")
    assert _f1(masked, truth) >= 0.9 and masked.info["mask"]["margin"] == 0  # solid to its rim


def test_grains_in_a_cell_are_found_inside_the_wall(cell):
    vol, truth = cell
    r = np.broadcast_to(_radius(vol.shape), vol.shape)
    outer = 0.48 * vol.shape[1]
    wall = (r > outer - WALL + 0.5) & (r < outer - 0.5)
    default = imaging.segment(vol)
    assert np.mean(default.labels[wall] > 0) > 0.9  # the wall is taken for grain
    assert _f1(default, truth) < 0.9
    seg = imaging.segment(vol, mask="auto")
    info = seg.info["mask"]
    assert info["source"] == "auto" and WALL <= info["margin"] <= WALL + 2
    assert not np.any(seg.labels[r > outer - WALL + 0.5])  # nothing of the wall is left
    assert _f1(seg, truth) >= 0.9
    assert "only within the specimen found in the scan" in seg.reason


def test_a_given_mask_and_its_margin(cell):
    vol, truth = cell
    r = np.broadcast_to(_radius(vol.shape), vol.shape)
    inner = 0.48 * vol.shape[1] - WALL
    seg = imaging.segment(vol, mask=r <= inner)
    assert _f1(seg, truth) >= 0.9 and seg.info["mask"] == {
        "source": "given",
        "margin": 0,
        "voxels": int((r <= inner).sum()),
    }
    # a label volume (non-zero inside) is a mask too; the margin peels its rim (not the top and bottom)
    labels = np.where(r <= inner + 4, 7, 0).astype(np.uint16)
    peeled = imaging.segment(vol, mask=labels, mask_margin=4)
    assert _f1(peeled, truth) >= 0.9
    assert not np.any(peeled.labels[r > inner + 1.0])  # peeled to within a voxel of the inner wall
    assert abs(peeled.info["mask"]["voxels"] - int((r <= inner).sum())) < 0.05 * int((r <= inner).sum())
    with pytest.raises(SegmentationError, match=r"mask shape \(64, 64, 63\) differs from the volume's \(64, 64, 64\)"):
        imaging.segment(vol, mask=np.ones((64, 64, 63), bool))


def test_the_specimen_mask_peels_exactly_a_wall(cell):
    vol, _ = cell
    mask, info = specimen_mask(vol)
    r = np.broadcast_to(_radius(vol.shape), vol.shape)
    outer = 0.48 * vol.shape[1]
    # the region is the filled cylinder; peeled by the margin, it is the cylinder of outer - margin,
    # to within the voxel of the blurred edge
    for m, got in ((info["margin"], mask), (3, specimen_mask(vol, margin=3)[0])):
        assert np.all(got[r <= outer - m - 1.0]) and not np.any(got[r > outer - m + 1.5])
    assert info["rim_share"][: int(WALL)] == [1.0] * int(WALL)  # the wall's layers are solid


def test_phase_range_is_the_multi_otsu_class():
    rng = np.random.default_rng(0)
    levels = rng.choice([AIR, MATRIX, GRAIN], size=(20, 20, 20), p=[0.3, 0.4, 0.3])
    grey = ndimage.gaussian_filter(levels, 0.7) + rng.normal(0, 0.02, levels.shape)
    t = threshold_multiotsu(grey.astype(np.float32), classes=3)
    assert phase_range(grey, 0, 3) == (-np.inf, pytest.approx(t[0]))
    assert phase_range(grey, 1, 3) == (pytest.approx(t[0]), pytest.approx(t[1]))
    assert phase_range(grey, 2, 3) == (pytest.approx(t[1]), np.inf)
    binary, bounds = binarize(grey, phase=1, classes=3)
    assert np.array_equal(binary, (grey > bounds[0]) & (grey <= bounds[1]))
    binary, bounds = binarize(grey, phase=(0.3, 0.6))
    assert bounds == (0.3, 0.6) and np.array_equal(binary, (grey > 0.3) & (grey <= 0.6))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"phase": 3, "classes": 3}, r"phase 3 is not one of the 3 classes \(0 to 2; classes=\)"),
        ({"phase": 1, "classes": 1}, "classes must be >= 2; got 1"),
        ({"phase": 1.5}, "phase must be a whole number; got 1.5"),
        ({"phase": (0.6, 0.3)}, r"phase grey range must have lo < hi; got \(0.6, 0.3\)"),
        ({"phase": 2, "threshold": "otsu"}, "give threshold or phase, not both"),
        ({"mask": "specimen"}, "mask must be an array or 'auto'; got 'specimen'"),
        ({"mask_margin": 2}, "mask_margin peels a mask: give mask="),
        ({"mask": "auto", "mask_margin": -1}, "mask_margin must be >= 0; got -1"),
    ],
)
def test_bad_phase_and_mask_options_are_named(matrix, kwargs, match):
    with pytest.raises(SegmentationError, match=match):
        imaging.segment(matrix[0], **kwargs)


class _Oracle:
    """A classifier of four classes (air, matrix, grain interior, grain boundary) read off the truth."""

    def __init__(self, truth):
        self.truth = truth

    def predict_proba(self, volume):
        grain = self.truth > 0
        boundary = grain & (ndimage.maximum_filter(self.truth, 3) != ndimage.minimum_filter(self.truth, 3))
        air = np.broadcast_to(_radius(self.truth.shape) > 0.47 * self.truth.shape[1], self.truth.shape)
        classes = np.where(boundary, 3, np.where(grain, 2, np.where(air, 0, 1)))
        p = np.full((4,) + self.truth.shape, 0.02, np.float32)
        np.put_along_axis(p, classes[None], 0.94, axis=0)
        return p


def test_a_classifier_of_more_classes_names_its_grain_classes(matrix):
    vol, truth = matrix
    oracle = _Oracle(truth)
    seg = imaging.segment(vol, classifier=oracle, grain_classes=(2, 3))
    assert seg.path_used == "classifier" and _f1(seg, truth) >= 0.9
    with pytest.raises(SegmentationError, match=r"must return shape \(3, z, y, x\)"):
        imaging.segment(vol, classifier=oracle)
    with pytest.raises(SegmentationError, match=r"grain_classes \(2, 4\) must be two different classes of the"):
        imaging.segment(vol, classifier=oracle, grain_classes=(2, 4))
    with pytest.raises(SegmentationError, match="phase chooses the grey values of the classical path"):
        imaging.segment(vol, classifier=oracle, phase=2)
