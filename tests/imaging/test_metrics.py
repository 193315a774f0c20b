"""Label comparison metrics against hand-computed references on tiny label arrays."""

import numpy as np
import pytest

from imaging.metrics import compare_labels, equivalent_diameter, mass_percentiles, match_labels
from lsdem.errors import ShapeError


def _two_grains(left=3):
    """Truth (1, 4, 5): columns [0, left) are grain 1, the rest grain 2."""
    truth = np.zeros((1, 4, 5), np.uint32)
    truth[0, :, :left] = 1
    truth[0, :, left:] = 2
    return truth


def test_merged_prediction_of_two_grains():
    truth = _two_grains()  # 12 and 8 voxels
    pred = np.full(truth.shape, 7, np.int64)  # one grain of 20
    s = compare_labels(pred, truth, spacing=(1.0, 2.0, 3.0))
    # IoU with grain 1 = 12 / 20 = 0.6, with grain 2 = 8 / 20 = 0.4.
    assert (s["n_pred"], s["n_truth"]) == (1, 2)
    assert s["precision"][0.5] == 1.0 and s["recall"][0.5] == 0.5
    assert s["f1"][0.5] == pytest.approx(2 / 3)
    assert s["f1"][0.75] == 0.0 and s["precision"][0.9] == 0.0
    assert (s["undersegmented"], s["undersegmented_truth"], s["oversegmented"]) == (1, 2, 0)
    assert s["undersegmented_fraction"] == 1.0
    # H(truth | pred) = entropy of the split 12 / 8, in bits; nothing is split.
    assert s["vi_merge"] == pytest.approx(-(0.6 * np.log2(0.6) + 0.4 * np.log2(0.4)))
    assert s["vi_split"] == pytest.approx(0.0, abs=1e-12)
    # Adapted Rand on pairs of voxels: same-truth pairs 12*11 + 8*7 = 188 are all together in
    # the prediction (precision 1); same-pred pairs 20*19 = 380 (recall 188 / 380).
    p, r = 1.0, 188 / 380
    assert s["adapted_rand_error"] == pytest.approx(1 - 2 * p * r / (p + r))
    m = s["matched"]
    assert m["truth_id"].tolist() == [1] and m["pred_id"].tolist() == [7]
    # Voxel volume 6: volumes 72 and 120; centroid columns 1.0 and 2.0, x spacing 3.
    assert m["volume_truth"].tolist() == [72.0] and m["volume_pred"].tolist() == [120.0]
    assert m["volume_rel_error"] == pytest.approx([2 / 3])
    assert m["centroid_error"] == pytest.approx([3.0])


def test_split_prediction_of_one_grain():
    truth = np.ones((1, 4, 5), np.uint8)
    pred = _two_grains()
    s = compare_labels(pred, truth)
    assert s["precision"][0.5] == 0.5 and s["recall"][0.5] == 1.0
    assert s["f1"][0.5] == pytest.approx(2 / 3)
    assert (s["oversegmented"], s["undersegmented"]) == (1, 0)
    assert s["oversegmented_fraction"] == 1.0
    assert s["vi_split"] == pytest.approx(-(0.6 * np.log2(0.6) + 0.4 * np.log2(0.4)))
    assert s["vi_merge"] == pytest.approx(0.0, abs=1e-12)


def test_iou_of_exactly_one_half_is_not_a_match():
    truth = np.zeros((1, 4, 5), np.uint32)
    truth[0, :2] = 1
    truth[0, 2:] = 2  # 10 and 10 voxels
    pred = np.ones_like(truth)
    s = compare_labels(pred, truth)
    assert s["f1"][0.5] == 0.0 and s["precision"][0.5] == 0.0 and s["recall"][0.5] == 0.0
    assert match_labels(pred, truth)["pred_ids"].size == 0


def test_identical_labels_with_gaps_in_the_ids():
    truth = np.zeros((6, 6, 12), np.int32)
    truth[1:3, 1:3, 1:3] = 3
    truth[1:4, 1:4, 5:8] = 8
    truth[1:5, 1:5, 8:12] = 20
    pred = np.select([truth == 3, truth == 8, truth == 20], [1000, 5, 17], 0).astype(np.uint16)
    s = compare_labels(pred, truth)
    assert (s["n_pred"], s["n_truth"]) == (3, 3)
    assert all(v == 1.0 for v in s["f1"].values())
    assert s["adapted_rand_error"] == pytest.approx(0.0, abs=1e-12)
    assert s["vi_split"] == pytest.approx(0.0, abs=1e-12) and s["vi_merge"] == pytest.approx(0.0, abs=1e-12)
    assert s["oversegmented"] == s["undersegmented"] == 0
    assert s["d50"]["rel_error"] == 0.0 and s["size_area_metric"] == 0.0
    m = s["matched"]
    assert dict(zip(m["truth_id"].tolist(), m["pred_id"].tolist())) == {3: 1000, 8: 5, 20: 17}
    assert np.all(m["volume_rel_error"] == 0) and np.all(m["centroid_error"] == 0)
    assert truth[1, 1, 1] == 3 and pred[1, 1, 1] == 1000  # inputs unchanged


def test_mass_weighted_percentiles_by_hand():
    # Mass CDF at sorted diameters 1, 2, 3 with masses 1, 1, 2: 0.25, 0.5, 1.0.
    d10, d50, d60 = mass_percentiles([3.0, 1.0, 2.0], [2.0, 1.0, 1.0], (10, 50, 60))
    assert (d10, d50, d60) == (1.0, 2.0, pytest.approx(2.2))
    assert equivalent_diameter(np.pi / 6) == pytest.approx(1.0)


def test_size_distribution_errors_by_hand():
    truth = np.zeros((4, 4, 16), np.uint8)
    truth[:2, :2, 0:2] = 1  # 8 voxels
    truth[:3, :3, 4:7] = 2  # 27
    truth[:4, :4, 9:13] = 3  # 64
    pred = truth.copy()
    pred[3, :, 9:13] = 0  # grain 3 loses a layer: 48 voxels
    s = compare_labels(pred, truth)

    def d50(volumes):
        d = (6 * np.asarray(volumes, float) / np.pi) ** (1 / 3)
        cdf = np.cumsum(volumes) / np.sum(volumes)
        k = np.searchsorted(cdf, 0.5)
        return d[k - 1] + (0.5 - cdf[k - 1]) / (cdf[k] - cdf[k - 1]) * (d[k] - d[k - 1])

    assert s["d50"]["truth"] == pytest.approx(d50([8, 27, 64]))
    assert s["d50"]["pred"] == pytest.approx(d50([8, 27, 48]))
    assert s["d50"]["rel_error"] == pytest.approx(d50([8, 27, 48]) / d50([8, 27, 64]) - 1)
    # One grain each: the area between the two step CDFs is the diameter difference.
    one_t = (truth == 1).astype(np.uint8)
    one_p = (truth == 2).astype(np.uint8)
    area = compare_labels(one_p, one_t)["size_area_metric"]
    assert area == pytest.approx((6 * 27 / np.pi) ** (1 / 3) - (6 * 8 / np.pi) ** (1 / 3))


def test_spacing_scales_diameters():
    truth = np.zeros((4, 4, 4), np.uint8)
    truth[:2, :2, :2] = 1
    s = compare_labels(truth, truth, spacing=1e-5)
    assert s["d50"]["truth"] == pytest.approx((6 * 8e-15 / np.pi) ** (1 / 3))


@pytest.mark.parametrize(
    "pred, truth",
    [
        (np.zeros((2, 2, 2), int), np.zeros((2, 2, 3), int)),
        (np.zeros((2, 2, 2), float), np.zeros((2, 2, 2), int)),
        (-np.ones((2, 2, 2), int), np.zeros((2, 2, 2), int)),
        (np.zeros((2, 2), int), np.zeros((2, 2), int)),
    ],
)
def test_bad_label_arrays_raise(pred, truth):
    with pytest.raises(ShapeError):
        compare_labels(pred, truth)


def test_thresholds_below_one_half_are_refused():
    with pytest.raises(ShapeError, match="0.5"):
        compare_labels(np.ones((2, 2, 2), int), np.ones((2, 2, 2), int), thresholds=(0.3,))


def _ellipsoid_labels(semi, n=48):
    z, y, x = np.meshgrid(*[np.arange(n) - n / 2 + 0.3] * 3, indexing="ij")
    return ((x / semi[0]) ** 2 + (y / semi[1]) ** 2 + (z / semi[2]) ** 2 < 1).astype(np.uint32)


def test_grain_shape_measures_of_voxelised_ellipsoids():
    from imaging.metrics import grain_shape_measures

    m = grain_shape_measures(_ellipsoid_labels((16.0, 8.0, 5.0)), [1])
    assert m["elongation"][0] == pytest.approx(0.5, rel=0.03)
    assert m["flatness"][0] == pytest.approx(5 / 8, rel=0.03)
    sphere = grain_shape_measures(_ellipsoid_labels((12.0, 12.0, 12.0)), [1])
    assert sphere["sphericity"][0] == pytest.approx(1.0, abs=0.05)
    assert sphere["elongation"][0] == pytest.approx(1.0, abs=0.02)


def test_shape_errors_of_matched_grains():
    truth = _ellipsoid_labels((16.0, 8.0, 5.0))
    same = compare_labels(truth, truth)
    assert same["elongation_error_median"] == 0.0 and same["sphericity_error_median"] == 0.0
    shorter = _ellipsoid_labels((14.0, 8.0, 5.0))  # still IoU > 0.5 with the truth
    scores = compare_labels(shorter, truth)
    expected = np.sqrt(1 - 0) * (8 / 14 - 8 / 16)  # elongation rises from 0.5 to 0.571
    assert scores["matched"]["elongation_error"][0] == pytest.approx(expected, abs=0.02)
