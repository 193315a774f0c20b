"""Segmentation against phantoms with known labels; repairs; classifier path; errors."""

import numpy as np
import pytest
from scipy import ndimage

from imaging.errors import SegmentationError
from imaging.metrics import compare_labels
from imaging.phantom import make_phantom, render_grains
from imaging.phantom_shapes import Ellipsoid, Grain, Sphere
from imaging.segment import binarize, groove, merge_fragments, segment, solidity, split_nonconvex
from imaging.volume import Volume
from lsdem.errors import LsdemError


@pytest.fixture(scope="module")
def phantom():
    # 160^3 voxels, >= 150 touching grains of four kinds, blur 0.8 voxel, noise 5 % of contrast.
    return make_phantom((160, 160, 160), n_grains=250, blur=0.8, noise=0.05, seed=0)


@pytest.fixture(scope="module")
def classical(phantom):
    return segment(phantom.volume)


def test_phantom_is_a_hard_enough_packing(phantom):
    assert len(phantom.grains) >= 150
    assert {g.kind for g in phantom.grains} == {"sphere", "ellipsoid", "superellipsoid", "blocky"}
    # Touching grains: the solid phase falls apart into far fewer pieces than there are grains.
    _, n_clusters = ndimage.label(phantom.labels > 0)
    assert n_clusters < 0.1 * len(phantom.grains)


def test_classical_path_meets_the_accuracy_targets(phantom, classical):
    assert classical.path_used == "classical"
    scores = compare_labels(classical.labels, phantom.labels)
    assert scores["n_truth"] == len(phantom.grains)
    assert scores["f1"][0.75] >= 0.95
    wrong = scores["oversegmented"] + scores["undersegmented_truth"]
    assert wrong <= 0.02 * scores["n_truth"]
    assert abs(scores["d50"]["rel_error"]) <= 0.02
    assert scores["volume_rel_error_median"] < 0.02


def test_iso50_threshold_is_halfway_between_the_phases(phantom):
    meta = phantom.volume.meta["phantom"]
    _, t = binarize(phantom.volume.data.astype(np.float32), "iso50")
    half = 0.5 * (meta["pore_value"] + meta["grain_value"])
    assert abs(t - half) < 0.01 * (meta["grain_value"] - meta["pore_value"])


def test_border_flags_name_the_cut_grains(classical):
    labels = classical.labels
    faces = np.concatenate([np.unique(np.take(labels, end, axis=a)) for a in range(3) for end in (0, -1)])
    on_border = set(np.unique(faces).tolist()) - {0}
    assert set(classical.cut_ids.tolist()) == on_border
    assert classical.border_flags.shape == (labels.max() + 1,)
    assert classical.n_grains == labels.max() == len(np.unique(labels)) - 1
    assert labels.dtype == np.uint32


def test_remove_border_drops_exactly_the_cut_grains():
    ph = make_phantom((64, 64, 64), n_grains=40, size_range=(12, 20), noise=0.05, seed=3)
    kept = segment(ph.volume)
    cut = segment(ph.volume, remove_border=True)
    assert cut.n_grains == kept.n_grains - kept.border_flags.sum() > 0
    for axis in range(3):
        for end in (0, -1):
            assert not np.take(cut.labels, end, axis=axis).any()
    assert not cut.border_flags.any()


class TruthClassifier:
    """Test stub: probabilities of background / interior / boundary from ground-truth labels."""

    def __init__(self, labels, certainty=0.97):
        self.labels = labels
        self.certainty = certainty

    def predict_proba(self, volume):
        lab = self.labels
        same = np.ones(lab.shape, bool)
        for axis in range(3):
            for shift in (1, -1):
                same &= np.roll(lab, shift, axis=axis) == lab
        interior = (lab > 0) & same
        boundary = (lab > 0) & ~same
        proba = np.stack([lab == 0, interior, boundary]).astype(np.float32)
        return self.certainty * proba + (1 - self.certainty) / 3  # not one-hot: still sums to 1


def test_classifier_path_uses_interior_markers_and_boundary_watershed():
    ph = make_phantom((64, 64, 64), n_grains=40, size_range=(12, 20), noise=0.05, seed=3)
    seg = segment(ph.volume, classifier=TruthClassifier(ph.labels))
    assert seg.path_used == "classifier"
    assert "TruthClassifier" in seg.reason
    scores = compare_labels(seg.labels, ph.labels)
    assert scores["f1"][0.9] >= 0.97
    assert scores["oversegmented"] == 0 and scores["undersegmented"] == 0


def test_unconfident_classifier_falls_back_to_the_classical_path():
    from imaging.segment import classifier_entropy

    ph = make_phantom((48, 48, 48), n_grains=20, size_range=(12, 18), noise=0.05, seed=4)
    vague = TruthClassifier(ph.labels, certainty=0.5)
    p = vague.predict_proba(ph.volume)
    # entropy of (2/3, 1/6, 1/6) per voxel, normalised by log 3
    expected = -(2 / 3 * np.log(2 / 3) + 2 / 6 * np.log(1 / 6)) / np.log(3)
    assert classifier_entropy(p) == pytest.approx(expected, rel=1e-5)
    seg = segment(ph.volume, classifier=vague)
    assert seg.path_used == "classical"
    assert "not confident" in seg.reason and f"{expected:.3f}" in seg.reason
    assert seg.info["classifier_entropy"] == pytest.approx(expected, rel=1e-5)
    confident = segment(ph.volume, classifier=TruthClassifier(ph.labels), max_entropy=0.5)
    assert confident.path_used == "classifier"


def _spheres(centres_radii, shape=(40, 40, 60)):
    grains = [Grain(Sphere(r), np.eye(3), c, r) for c, r in centres_radii]
    return render_grains(grains, shape, supersample=1)[1]


def test_merge_joins_pieces_of_one_grain_but_not_touching_grains():
    grain = Grain(Ellipsoid((18.0, 7.0, 6.0)), np.eye(3), (30.0, 20.0, 20.0), 18.0)
    truth = render_grains([grain], (40, 40, 60), supersample=1)[1]
    pieces = truth.copy()
    pieces[:, :, 34:][truth[:, :, 34:] > 0] = 2  # cut across the long axis, off centre
    merged, n = merge_fragments(pieces)
    assert n == 1 and len(np.unique(merged)) == 2
    assert np.array_equal(merged > 0, truth > 0)
    pair = _spheres([((20.0, 20.0, 20.0), 9.0), ((37.5, 20.0, 20.0), 9.0)])  # 0.5 voxel overlap
    kept, n = merge_fragments(pair)
    assert n == 0 and np.array_equal(kept, pair)


def test_groove_and_solidity_tell_contacts_from_pieces():
    pair = _spheres([((20.0, 20.0, 20.0), 9.0), ((37.5, 20.0, 20.0), 9.0)])
    assert solidity(pair == 1) > 0.96
    assert solidity(pair > 0) < 0.85
    assert groove(pair == 1, pair == 2) > 0.25
    ball = pair == 1
    half = ball & (np.arange(40)[:, None, None] < 20)
    assert abs(groove(half, ball & ~half)) < 0.1


def test_split_separates_two_merged_grains_and_keeps_a_single_one():
    pair = _spheres([((20.0, 20.0, 20.0), 9.0), ((35.0, 20.0, 20.0), 7.0)])  # 1 voxel overlap
    merged = (pair > 0).astype(np.uint32)
    distance = ndimage.distance_transform_edt(merged)
    split, n, flagged = split_nonconvex(merged, distance, h=4.0)
    assert n == 1 and flagged == [1]
    scores = compare_labels(split, pair)
    assert scores["f1"][0.9] == 1.0
    single = _spheres([((20.0, 20.0, 20.0), 9.0)])
    same, n, flagged = split_nonconvex(single, ndimage.distance_transform_edt(single), h=4.0)
    assert n == 0 and flagged == [] and np.array_equal(same, single)


def test_repairs_fix_deliberately_bad_markers():
    ph = make_phantom((64, 64, 64), n_grains=40, size_range=(12, 20), noise=0.05, seed=3)
    n_truth = len(ph.grains)
    # Tiny h: spurious markers; merging repairs them.
    over = compare_labels(segment(ph.volume, h=0.02, merge=False, split=False).labels, ph.labels)
    fixed = compare_labels(segment(ph.volume, h=0.02).labels, ph.labels)
    assert over["n_pred"] > n_truth and over["oversegmented"] >= 1
    assert fixed["oversegmented"] == 0 and fixed["f1"][0.75] >= 0.95
    # Large h: touching grains share a marker; convexity splitting repairs them.
    under = compare_labels(segment(ph.volume, h=3.0, split=False).labels, ph.labels)
    fixed = compare_labels(segment(ph.volume, h=3.0).labels, ph.labels)
    assert under["undersegmented"] >= 5 and under["f1"][0.75] < 0.7
    assert fixed["undersegmented"] <= 1 and fixed["f1"][0.75] >= 0.95


def test_segment_does_not_modify_its_input():
    ph = make_phantom((48, 48, 48), n_grains=12, size_range=(12, 18), seed=2)
    before = ph.volume.data.copy()
    segment(ph.volume)
    segment(ph.volume.data, threshold="otsu")
    assert np.array_equal(before, ph.volume.data)


@pytest.mark.parametrize("method", ["otsu", "multiotsu"])
def test_other_threshold_methods_segment_the_phantom(method):
    ph = make_phantom((64, 64, 64), n_grains=40, size_range=(12, 20), noise=0.05, seed=3)
    scores = compare_labels(segment(ph.volume, threshold=method).labels, ph.labels)
    assert scores["f1"][0.5] >= 0.9


def _two_phase(shape=(16, 16, 16)):
    data = np.zeros(shape, np.float32)
    data[4:12, 4:12, 4:12] = 1.0
    return data


@pytest.mark.parametrize(
    "data, kwargs, match",
    [
        (np.zeros((0, 8, 8), np.uint16), {}, "empty"),
        (np.full((8, 8, 8), 7, np.uint16), {}, "constant"),
        (np.where(_two_phase() > 0, np.nan, 0.0).astype(np.float32), {}, "NaN"),
        (_two_phase(), {"threshold": 2.0}, "no grain"),
        (_two_phase(), {"threshold": -1.0}, "every voxel"),
        (_two_phase(), {"threshold": "bogus"}, "unknown threshold"),
        (np.zeros((8, 8)), {}, "3-D"),
    ],
)
def test_unusable_volumes_raise(data, kwargs, match):
    with pytest.raises(SegmentationError, match=match):
        segment(data, **kwargs)


class _BadShape:
    def predict_proba(self, volume):
        return np.zeros((2,) + volume.shape, np.float32)


class _OutOfRange:
    def predict_proba(self, volume):
        return np.full((3,) + volume.shape, 2.0, np.float32)


@pytest.mark.parametrize(
    "classifier, match", [(_BadShape(), "shape"), (_OutOfRange(), r"\[0, 1\]"), (object(), "predict_proba")]
)
def test_unusable_classifiers_raise(classifier, match):
    with pytest.raises(SegmentationError, match=match) as err:
        segment(Volume(_two_phase()), classifier=classifier)
    assert isinstance(err.value, LsdemError) and isinstance(err.value, ValueError)
