"""The low-memory classical path (edt distance, uint16 levels, integer h-maxima and watershed)
against the float64 scipy / scikit-image steps it replaces, on a phantom with ground truth."""

import sys

import numpy as np
import pytest
from scipy import ndimage
from skimage.morphology import h_maxima
from skimage.segmentation import watershed

from imaging import flood
from imaging.metrics import compare_labels
from imaging.phantom import make_phantom

seg = sys.modules["imaging.segment"]


@pytest.fixture(scope="module")
def grains():
    ph = make_phantom((96, 96, 96), n_grains=110, blur=0.8, noise=0.05, seed=5)
    binary, _ = seg.binarize(ph.volume.data)
    return ph, seg._clean(binary, 30, 30)


def test_distance_levels_follow_the_float64_distance(grains):
    _, binary = grains
    spacing = np.array([1.5, 1.0, 1.0])  # anisotropic voxels: z 1.5 times coarser
    levels, q = seg._ridge_levels(binary, spacing)
    ref = ndimage.gaussian_filter(ndimage.distance_transform_edt(binary, sampling=spacing), 1.0 / spacing)
    assert q == 1 / 256 and np.array_equal(levels > 0, binary)
    inside = binary & (ref > q)
    assert np.abs(levels[inside] * q - ref[inside]).max() <= q / 2 + 1e-4  # rounding + float32


def test_markers_and_watershed_match_the_float_reference(grains):
    ph, binary = grains
    ones = np.ones(3)
    levels, q = seg._ridge_levels(binary, ones)
    markers, n = flood.h_maxima_markers(levels, seg._in_levels(1.0, q))
    ours = flood.watershed(levels, markers)

    ridge = ndimage.gaussian_filter(ndimage.distance_transform_edt(binary), 1.0) * binary
    ref_markers, n_ref = ndimage.label(h_maxima(ridge, 1.0) & binary, structure=np.ones((3, 3, 3)))
    ref = watershed(-ridge, ref_markers, mask=binary)

    assert abs(n - n_ref) <= 0.02 * n_ref
    agree = compare_labels(ours, ref)
    assert agree["f1"][0.9] >= 0.99 and agree["adapted_rand_error"] < 0.01
    # and against the truth, both are as good
    ours_truth, ref_truth = compare_labels(ours, ph.labels), compare_labels(ref, ph.labels)
    assert ours_truth["adapted_rand_error"] <= ref_truth["adapted_rand_error"] + 0.005


def test_segment_integer_and_float_scans_agree(grains):
    ph, _ = grains
    a = seg.segment(ph.volume.data)
    b = seg.segment(ph.volume.data.astype(np.float32))
    assert np.array_equal(a.labels, b.labels) and a.info["threshold"] == b.info["threshold"]
