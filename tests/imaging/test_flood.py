"""The low-memory kernels of the classical segmentation against scikit-image and plain-Python
references."""

import heapq

import numpy as np
import pytest
from scipy import ndimage
from skimage.morphology import h_maxima as sk_h_maxima
from skimage.morphology import reconstruction as sk_reconstruction
from skimage.segmentation import watershed as sk_watershed

from imaging import flood
from imaging.errors import SegmentationError


def naive_watershed(levels, markers):
    """Priority flood with a heap keyed (-level, age): markers in raster order first, a voxel
    labelled when pushed, 6-neighbourhood, only voxels of level > 0 flooded."""
    out = markers.copy()
    heap = []
    age = 0
    for idx in zip(*np.nonzero(out)):
        heapq.heappush(heap, (-int(levels[idx]), age, idx))
        age += 1
    offsets = [(-1, 0, 0), (0, -1, 0), (0, 0, -1), (0, 0, 1), (0, 1, 0), (1, 0, 0)]
    while heap:
        _, _, p = heapq.heappop(heap)
        for d in offsets:
            q = tuple(int(a + b) for a, b in zip(p, d))
            if any(c < 0 or c >= n for c, n in zip(q, levels.shape)):
                continue
            if levels[q] == 0 or out[q] != 0:
                continue
            out[q] = out[p]
            heapq.heappush(heap, (-int(levels[q]), age, q))
            age += 1
    return out


def _blobs(shape, seed, sigma=2.0, scale=400):
    """Integer levels with many maxima, plateaus and ties: smoothed noise, rounded coarsely."""
    rng = np.random.default_rng(seed)
    f = ndimage.gaussian_filter(rng.random(shape), sigma)
    f = (f - f.min()) / (f.max() - f.min())
    return np.rint(f * scale).astype(np.uint16)


@pytest.mark.parametrize("seed, h", [(0, 1), (1, 5), (2, 20), (3, 60)])
def test_h_maxima_equals_skimage_on_integer_levels(seed, h):
    levels = _blobs((24, 30, 28), seed)
    levels[:, :, :4] = 0  # a background slab, as outside grains
    ours = flood.h_maxima(levels, h)
    ref = sk_h_maxima(levels, np.uint16(h)).astype(bool)
    assert ref.any()
    assert np.array_equal(ours, ref)


def test_h_maxima_of_two_peaks_keeps_the_lower_one_only_when_deep_enough():
    # two cones of heights 50 and 40 joined by a saddle at 25: the lower peak has dynamic 15
    z, y, x = np.mgrid[:9, :9, :30]
    a = 50 - 3 * np.sqrt((z - 4) ** 2 + (y - 4) ** 2 + (x - 7) ** 2)
    b = 40 - 3 * np.sqrt((z - 4) ** 2 + (y - 4) ** 2 + (x - 22) ** 2)
    levels = np.clip(np.maximum(np.maximum(a, b), 25 * (np.abs(y - 4) + np.abs(z - 4) == 0)), 0, None)
    levels = np.rint(levels).astype(np.uint16)
    for h, expected in ((15, 2), (16, 1)):
        _, n = ndimage.label(flood.h_maxima(levels, h), structure=np.ones((3, 3, 3)))
        assert n == expected
    assert not flood.h_maxima(levels, 60).any()  # h above the range: none, as skimage


def naive_markers(levels, h):
    """One seed per plateau of skimage's reconstruction R of levels - h under levels: the skimage
    h-maxima components grouped by the 26-connected component of {R == R(top)} they lie in."""
    tops, n = ndimage.label(sk_h_maxima(levels, np.uint16(h)).astype(bool), structure=np.ones((3, 3, 3)))
    rec = sk_reconstruction(np.clip(levels.astype(float) - h, 0, None), levels.astype(float), method="dilation")
    group = np.arange(n + 1)
    for a in range(1, n + 1):
        value = rec[tops == a][0]
        plateau, _ = ndimage.label(rec == value, structure=np.ones((3, 3, 3)))
        where = plateau[tops == a][0]
        for b in range(a + 1, n + 1):
            if plateau[tops == b][0] == where:
                group[b] = group[a]
    return group[tops] * (tops > 0)


def _same_partition(a, b):
    pairs = np.unique(np.stack([a.ravel(), b.ravel()]), axis=1)
    return (
        np.array_equal(a > 0, b > 0)
        and len(np.unique(pairs[0])) == pairs.shape[1]
        and len(np.unique(pairs[1])) == pairs.shape[1]
    )


@pytest.mark.parametrize("seed, h", [(0, 1), (1, 2), (2, 3), (3, 2)])
def test_markers_join_equal_maxima_within_their_depth(seed, h):
    levels = _blobs((20, 22, 24), seed, sigma=1.0, scale=30)  # coarse: many equal maxima
    markers, n = flood.h_maxima_markers(levels, h)
    expected = naive_markers(levels, h)
    _, n_plain = ndimage.label(sk_h_maxima(levels, np.uint16(h)), structure=np.ones((3, 3, 3)))
    assert n == len(np.unique(expected)) - 1 == markers.max() < n_plain  # some maxima joined
    assert np.array_equal(markers > 0, flood.h_maxima(levels, h))
    assert _same_partition(markers, expected)


def test_markers_without_ties_are_the_labelled_h_maxima():
    rng = np.random.default_rng(7)
    f = ndimage.gaussian_filter(rng.random((24, 30, 28)), 1.5)
    levels = (np.argsort(np.argsort(f.ravel())) + 1).reshape(f.shape).astype(np.uint16)  # all distinct
    for h in (50, 400, 3000):
        markers, n = flood.h_maxima_markers(levels, h)
        ref, n_ref = ndimage.label(sk_h_maxima(levels, np.uint16(h)), structure=np.ones((3, 3, 3)))
        assert n == n_ref >= 2 and _same_partition(markers, ref)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_watershed_equals_the_plain_priority_flood(seed):
    levels = _blobs((14, 16, 18), seed, scale=30)  # coarse levels: many ties
    levels[levels < 5] = 0  # holes in the flood region
    markers, _ = flood.h_maxima_markers(levels, 3)
    expected = naive_watershed(levels, markers)
    got = flood.watershed(levels, markers.copy())
    assert np.array_equal(got, expected)
    assert np.array_equal(got > 0, expected > 0) and len(np.unique(got)) > 3


def test_watershed_matches_skimage_without_ties():
    rng = np.random.default_rng(5)
    levels = rng.permutation(np.arange(1, 20 * 22 * 24 + 1)).reshape(20, 22, 24) % 65000 + 1
    levels = ndimage.grey_dilation(levels, size=2).astype(np.uint16)  # plateau-free enough
    levels = np.rint(ndimage.gaussian_filter(levels.astype(float), 2.0)).astype(np.uint16)
    region = ndimage.binary_opening(levels > np.percentile(levels, 30), iterations=1)
    levels = np.where(region, levels, 0).astype(np.uint16)
    markers = np.zeros(levels.shape, np.uint32)
    for k, idx in enumerate([(3, 3, 3), (15, 18, 20), (10, 4, 17), (17, 10, 5)], start=1):
        markers[idx] = k
    markers[levels == 0] = 0
    ours = flood.watershed(levels, markers.copy())
    ref = sk_watershed(-levels.astype(np.float64), markers, mask=levels > 0)
    # identical up to the tie order among equal levels, which both break first in, first out
    assert (ours == ref).mean() > 0.995


def test_quantise_rounds_within_half_a_quantum_and_keeps_the_mask():
    rng = np.random.default_rng(0)
    field = (rng.random((10, 12, 14)) * 30).astype(np.float32)
    mask = rng.random(field.shape) > 0.3
    q = flood.quantum_for(float(field.max()))
    assert q == 1 / 256
    levels = flood.quantise(field, mask, q)
    assert np.all(levels[~mask] == 0) and np.all(levels[mask] >= 1)
    big = mask & (field > q)
    assert np.abs(levels[big] * q - field[big]).max() <= q / 2 + 1e-6
    assert flood.quantum_for(1000.0) == 1 / 64  # 1000 voxels need a coarser step


def test_label_tables_count_and_relabel_in_place():
    rng = np.random.default_rng(1)
    labels = rng.integers(0, 7, size=(9, 8, 7)).astype(np.uint32)
    assert np.array_equal(flood.label_sizes(labels), np.bincount(labels.ravel()))
    table = np.array([0, 3, 3, 1, 0, 2, 4], np.uint32)
    expected = table[labels]
    assert flood.apply_table(labels, table) is labels and np.array_equal(labels, expected)
    mask = np.ones(labels.shape, bool)
    flood.clear_where(mask, labels, np.array([False, True, False, True, False]))
    assert np.array_equal(mask, ~np.isin(expected, [1, 3]))


def test_kernels_reject_wrong_types():
    with pytest.raises(SegmentationError, match="uint16"):
        flood.watershed(np.zeros((4, 4, 4), np.float32), np.zeros((4, 4, 4), np.uint32))
    with pytest.raises(SegmentationError, match="h must be"):
        flood.h_maxima(np.zeros((4, 4, 4), np.uint16), 0)
