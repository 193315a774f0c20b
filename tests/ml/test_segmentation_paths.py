"""Classifier path against classical path, on held-out phantoms with known labels.

The hard condition: noise 20 % of the grain-pore contrast, ring artefacts of 10 %, point-spread
blur of 1.2 voxel. There the classical path merges touching grains (its F1 at IoU 0.75 falls
below 0.95) and the classifier path, which separates grains by the boundary class, does not.
Every phantom here is held out: its seed is none of the seeds the model was trained on.
"""

import numpy as np
import pytest
import torch

from imaging.features import FeatureConfig
from imaging.metrics import compare_labels
from imaging.phantom import make_phantom
from imaging.segment import MAX_ENTROPY, classifier_confident, classifier_entropy, segment
from ml.classifier import ModelError, VoxelClassifier, boundary_annotations, class_iou, train_classifier
from ml.train_default import TRAINING_PHANTOMS, load_default_model
from ml.train_matched import train_matched_classifier

HARD = {"noise": 0.20, "rings": 0.10, "blur": 1.2}
SIZES = (10, 24)
HELD_OUT_SEED = 11
#: Features of the models trained in these tests: two scales suffice on grains 10 to 24 voxels.
SMALL = FeatureConfig(scales=(1.0, 2.5))


def _hard_phantom(seed, shape=(80, 80, 80), n_grains=150):
    return make_phantom(shape, n_grains=n_grains, size_range=SIZES, seed=seed, **HARD)


class _Fixed:
    """A classifier whose probabilities were computed already (each model runs once per phantom)."""

    def __init__(self, proba):
        self.proba = proba

    def predict_proba(self, volume):
        return self.proba


def _scores(labels, truth):
    s = compare_labels(labels, truth)
    return {
        "f1": s["f1"][0.75],
        "are": s["adapted_rand_error"],
        "under": s["undersegmented_truth"],
        "over": s["oversegmented"],
        "n_truth": s["n_truth"],
    }


@pytest.fixture(scope="module")
def hard():
    """Held-out hard phantom, its classical segmentation and the default model's probabilities."""
    ph = _hard_phantom(HELD_OUT_SEED)
    clf = load_default_model()
    trained_on = {clf.meta["provenance"]["seed"] + i for i in range(len(TRAINING_PHANTOMS))}
    assert HELD_OUT_SEED not in trained_on
    classical = segment(ph.volume)
    return {"phantom": ph, "classical": _scores(classical.labels, ph.labels), "proba": clf.predict_proba(ph.volume)}


def _blended(labels, weight):
    """Probabilities of the true classes mixed with the uniform distribution: ``(1 - weight)`` on
    the true class of every voxel plus ``weight / 3`` on each class."""
    classes = boundary_annotations(labels) - 1
    onehot = np.stack([classes == c for c in range(3)]).astype(np.float32)
    return ((1.0 - weight) * onehot + weight / 3.0).astype(np.float32)


def test_the_classifier_path_is_taken_up_to_max_entropy_and_no_further():
    ph = make_phantom((48, 48, 48), n_grains=25, size_range=(8, 14), noise=0.05, seed=HELD_OUT_SEED)
    entropies = []
    for weight in (0.05, 0.08, 0.1, 0.12):  # entropies about 0.15, 0.22, 0.27, 0.30
        proba = _blended(ph.labels, weight)
        entropy = classifier_entropy(proba)
        seg = segment(ph.volume, _Fixed(proba))
        assert seg.info["classifier_entropy"] == pytest.approx(entropy)
        assert seg.path_used == ("classifier" if entropy <= MAX_ENTROPY else "classical"), entropy
        assert classifier_confident(entropy) == (seg.path_used == "classifier")
        entropies.append(entropy)
    # the blends straddle the threshold, so both paths were taken
    assert min(entropies) < MAX_ENTROPY < max(entropies)


def test_hard_condition_defeats_the_classical_path(hard):
    cl = hard["classical"]
    # measured F1 0.899, ARE 0.335, 6 true grains merged
    assert cl["n_truth"] >= 100
    assert cl["f1"] < 0.95
    assert cl["under"] >= 4


def test_default_model_beats_the_classical_path(hard):
    ph = hard["phantom"]
    seg = segment(ph.volume, _Fixed(hard["proba"]))
    assert seg.path_used == "classifier"
    ml, cl = _scores(seg.labels, ph.labels), hard["classical"]
    # measured F1 0.990, ARE 0.059, 4 true grains merged, none split
    assert ml["f1"] >= 0.95
    assert ml["f1"] > cl["f1"]
    assert ml["are"] < 0.5 * cl["are"]
    assert ml["under"] < cl["under"]
    assert ml["over"] <= 1


def test_voxel_classes_of_a_held_out_phantom(hard):
    truth = boundary_annotations(hard["phantom"].labels)
    iou = class_iou(hard["proba"].argmax(axis=0) + 1, truth)
    # measured 0.920 / 0.892 / 0.743 (at noise 5 %: 0.975 / 0.939 / 0.883, see the benchmark)
    assert iou["background"] > 0.90
    assert iou["interior"] > 0.87
    assert iou["boundary"] > 0.70


def test_three_annotated_slices_beat_the_classical_path_on_the_rest():
    ph = _hard_phantom(31, shape=(112, 80, 80), n_grains=200)
    dense = boundary_annotations(ph.labels)
    sparse = np.zeros_like(dense)
    slices = (8, 20, 32)
    for z in slices:  # three painted slices, as a user would in a viewer
        sparse[z] = dense[z]
    clf = train_classifier(ph.volume, sparse, SMALL, epochs=15, per_class=6000, seed=0)
    # Scored on z >= 57 only: no grain there (at most 24 voxels long) reaches an annotated slice.
    rest = slice(max(slices) + SIZES[1] + 1, None)
    truth = ph.labels[rest]
    with_clf = segment(ph.volume, clf)
    assert with_clf.path_used == "classifier"
    ml = _scores(with_clf.labels[rest], truth)
    cl = _scores(segment(ph.volume).labels[rest], truth)
    # measured: classifier F1 0.927, ARE 0.074, 10 merged; classical 0.757, 0.389, 14 of 119 grains
    assert ml["f1"] > cl["f1"]
    assert ml["are"] < cl["are"]
    assert ml["under"] < cl["under"]


def test_matched_model_recovers_the_scan_and_beats_the_classical_path(hard):
    target = _hard_phantom(21)
    clf = train_matched_classifier(
        target.volume, n_phantoms=2, shape=(64, 64, 64), config=SMALL, epochs=15, per_class=6000, seed=0
    )
    prov = clf.meta["provenance"]
    c = prov["characteristics"]
    contrast = c["grain_value"] - c["pore_value"]
    meta = target.volume.meta["phantom"]
    assert c["pore_value"] == pytest.approx(meta["pore_value"], abs=0.03 * contrast)
    assert c["grain_value"] == pytest.approx(meta["grain_value"], abs=0.03 * contrast)
    assert c["noise"] == pytest.approx(HARD["noise"], rel=0.10)
    assert c["blur"] == pytest.approx(HARD["blur"], rel=0.15)
    lo, hi = prov["size_range"]
    assert 0.7 * SIZES[0] <= lo <= 1.3 * SIZES[0]
    assert 0.8 * SIZES[1] <= hi <= 1.3 * SIZES[1]
    assert prov["target"]["source"] == "imaging.phantom.make_phantom"
    assert len(prov["phantoms"]) == 2
    assert HELD_OUT_SEED not in {p["seed"] for p in prov["phantoms"]}
    assert prov["phantoms"][0]["noise"] == c["noise"] and prov["phantoms"][0]["blur"] == c["blur"]

    ph = hard["phantom"]
    seg = segment(ph.volume, clf)
    assert seg.path_used == "classifier"
    ml, cl = _scores(seg.labels, ph.labels), hard["classical"]
    # measured F1 0.993, ARE 0.055, 4 merged (estimated noise 0.205, blur 1.25, sizes 10.2 to 26.6);
    # the merges of this small model vary with the processor's float kernels (4 on one, 6 on
    # another against the classical 6), so they are held to no more than the classical path's
    assert ml["f1"] >= 0.95
    assert ml["are"] < 0.5 * cl["are"]
    assert ml["under"] <= cl["under"]


def test_matched_training_is_reproducible_and_checks_its_input(tmp_path):
    target = make_phantom((40, 40, 40), n_grains=30, size_range=(8, 14), noise=0.1, seed=5)
    tiny = {
        "n_phantoms": 1,
        "shape": (32, 32, 32),
        "size_range": (8, 14),
        "config": FeatureConfig(scales=(1.0,)),
        "epochs": 2,
        "per_class": 300,
    }
    a = train_matched_classifier(target.volume, seed=4, **tiny)
    b = train_matched_classifier(target.volume, seed=4, progress=True, **tiny)
    for pa, pb in zip(a.model.parameters(), b.model.parameters()):
        torch.testing.assert_close(pa, pb, rtol=0, atol=0)
    assert a.meta["provenance"] == b.meta["provenance"]
    assert a.meta["provenance"]["size_source"] == "given"
    assert a.meta["voxel_size"] == [float(v) for v in target.volume.spacing]
    assert VoxelClassifier.load(a.save(tmp_path / "matched.pt")).meta["provenance"] == a.meta["provenance"]
    with pytest.raises(ModelError, match="n_phantoms must be a positive integer"):
        train_matched_classifier(target.volume, **{**tiny, "n_phantoms": 0})
    with pytest.raises(ModelError, match="too small for grains up to 40"):
        train_matched_classifier(target.volume, **{**tiny, "size_range": (8, 40)})
    with pytest.raises(ModelError, match="size_range must be"):
        train_matched_classifier(target.volume, **{**tiny, "size_range": (14, 8)})
    with pytest.raises(ModelError, match="must not set 'seed'"):
        train_matched_classifier(target.volume, phantom_options={"seed": 3}, **tiny)
    with pytest.raises(ModelError, match="'provenance' is set by train_matched_classifier"):
        train_matched_classifier(target.volume, provenance={}, **tiny)
