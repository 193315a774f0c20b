"""Voxel classifier: accuracy on held-out phantoms from sparse annotations, files, errors."""

import numpy as np
import pytest
import torch

from imaging.features import FeatureConfig
from imaging.phantom import make_phantom
from imaging.volume import Volume
from ml.classifier import ModelError, VoxelClassifier, boundary_annotations, class_iou, mean_entropy, train_classifier

CONFIG = FeatureConfig(scales=(0.7, 1.6, 3.5))


def _phantom(seed):
    return make_phantom((56, 56, 56), n_grains=30, size_range=(10, 20), noise=0.10, rings=0.05, seed=seed)


@pytest.fixture(scope="module")
def trained():
    train = _phantom(1)
    dense = boundary_annotations(train.labels)
    sparse = np.zeros_like(dense)
    for z in (14, 28, 42):  # three painted slices, as a user would in a viewer
        sparse[z] = dense[z]
    clf = train_classifier(
        train.volume, sparse, CONFIG, epochs=12, per_class=4000, seed=0, provenance={"phantom_seed": 1}
    )
    return clf


@pytest.fixture(scope="module")
def held_out():
    return _phantom(2)


def test_boundary_annotations_by_hand():
    labels = np.zeros((1, 1, 7), np.uint32)
    labels[0, 0, 1:3] = 1
    labels[0, 0, 3:6] = 2
    # background 1, interior 2, boundary 3: every grain voxel next to a change is boundary
    np.testing.assert_array_equal(boundary_annotations(labels)[0, 0], [1, 3, 3, 3, 2, 3, 1])


def test_sparse_training_classifies_a_held_out_phantom(trained, held_out):
    proba = trained.predict_proba(held_out.volume)
    assert proba.shape == (3,) + held_out.labels.shape
    np.testing.assert_allclose(proba.sum(axis=0), 1.0, atol=1e-5)
    iou = class_iou(proba.argmax(axis=0) + 1, boundary_annotations(held_out.labels))
    # measured 0.97 / 0.91 / 0.79 at noise 10 % with ring artefacts
    assert iou["background"] > 0.93
    assert iou["interior"] > 0.85
    assert iou["boundary"] > 0.70
    assert mean_entropy(proba) < 0.15


def test_training_is_reproducible_from_the_seed(trained):
    train = _phantom(1)
    ann = boundary_annotations(train.labels)
    a = train_classifier(
        train.volume.data[:24], ann[:24], FeatureConfig(scales=(1.0,)), epochs=2, per_class=500, seed=3
    )
    b = train_classifier(
        train.volume.data[:24], ann[:24], FeatureConfig(scales=(1.0,)), epochs=2, per_class=500, seed=3
    )
    for pa, pb in zip(a.model.parameters(), b.model.parameters()):
        torch.testing.assert_close(pa, pb, rtol=0, atol=0)


def test_save_load_round_trip(trained, held_out, tmp_path):
    path = trained.save(tmp_path / "model.pt")
    loaded = VoxelClassifier.load(path)
    crop = held_out.volume.data[:32, :32, :32]
    np.testing.assert_array_equal(loaded.predict_proba(crop), trained.predict_proba(crop))
    assert loaded.meta["provenance"] == {"phantom_seed": 1}
    assert loaded.config == CONFIG


def test_model_file_errors(trained, tmp_path):
    with pytest.raises(ModelError, match="no such model file"):
        VoxelClassifier.load(tmp_path / "missing.pt")
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"not a model at all")
    with pytest.raises(ModelError, match="corrupt"):
        VoxelClassifier.load(corrupt)
    path = trained.save(tmp_path / "m.pt")
    payload = torch.load(path, weights_only=True)
    payload["format_version"] = 99
    torch.save(payload, tmp_path / "future.pt")
    with pytest.raises(ModelError, match="v99 is not supported"):
        VoxelClassifier.load(tmp_path / "future.pt")
    payload["format_version"] = 1
    payload["config"] = {"scales": [1.0], "kinds": ["gaussian"]}
    torch.save(payload, tmp_path / "mismatch.pt")
    with pytest.raises(ModelError, match="feature statistics"):
        VoxelClassifier.load(tmp_path / "mismatch.pt")


def test_voxel_size_mismatch_warns(trained, held_out):
    far = Volume(held_out.volume.data[:32, :32, :32], spacing=np.asarray(held_out.volume.spacing) * 4)
    with pytest.warns(UserWarning, match="voxel size"):
        trained.predict_proba(far)


def test_bad_annotations_raise():
    vol = np.random.default_rng(0).normal(size=(12, 12, 12)).astype(np.float32)
    with pytest.raises(ModelError, match="unknown class ids \\[7\\]"):
        train_classifier(vol, np.full((12, 12, 12), 7, np.uint8), FeatureConfig(scales=(1.0,)))
    with pytest.raises(ModelError, match="empty"):
        train_classifier(vol, np.zeros((12, 12, 12), np.uint8), FeatureConfig(scales=(1.0,)))
    with pytest.raises(ModelError, match="do not match"):
        train_classifier(vol, np.ones((12, 12, 11), np.uint8), FeatureConfig(scales=(1.0,)))
    with pytest.raises(ModelError, match="unknown class ids \\[-1\\]"):
        train_classifier(vol, np.full((12, 12, 12), -1, np.int16), FeatureConfig(scales=(1.0,)))
    with pytest.raises(ModelError, match="integer class ids"):
        train_classifier(vol, np.ones((12, 12, 12), np.float32), FeatureConfig(scales=(1.0,)))
    with pytest.raises(ModelError, match="label only background"):
        train_classifier(vol, np.ones((12, 12, 12), np.uint8), FeatureConfig(scales=(1.0,)))
    with pytest.raises(ModelError, match="one annotation volume per training volume"):
        train_classifier([vol, vol], [np.ones((12, 12, 12), np.uint8)], FeatureConfig(scales=(1.0,)))
    two = np.ones((12, 12, 12), np.uint8)
    two[6:] = 2
    with pytest.raises(ModelError, match="annotations 1 are empty"):
        train_classifier([vol, vol], [two, np.zeros_like(two)], FeatureConfig(scales=(1.0,)))
    with pytest.raises(ModelError, match="epochs must be a positive integer"):
        train_classifier(vol, two, FeatureConfig(scales=(1.0,)), epochs=0)


def test_volume_smaller_than_the_filter_support_raises(trained):
    # widest filter of scales up to 3.5: 2 * ceil(4 * 3.5) + 1 = 29 voxels
    with pytest.raises(ModelError, match=r"shape \(28, 40, 40\) is smaller than the filter support.*29"):
        trained.predict_proba(np.random.default_rng(0).normal(size=(28, 40, 40)))
    trained.predict_proba(np.random.default_rng(0).normal(size=(29, 29, 29)))  # just large enough
    ann = np.ones((8, 30, 30), np.uint8)
    ann[:, 15:] = 2
    with pytest.raises(ModelError, match="training volume of shape \\(8, 30, 30\\) is smaller"):
        train_classifier(np.zeros((8, 30, 30), np.float32), ann, CONFIG)
    with pytest.raises(ModelError, match="3-D"):
        trained.predict_proba(np.zeros((40, 40)))


def test_damaged_model_files_raise(trained, tmp_path):
    path = trained.save(tmp_path / "m.pt")
    raw = path.read_bytes()
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ModelError, match="truncated.pt: not a readable model file"):
        VoxelClassifier.load(truncated)
    payload = torch.load(path, weights_only=True)
    torch.save({"something": "else"}, tmp_path / "foreign.pt")
    with pytest.raises(ModelError, match="not a voxel classifier file"):
        VoxelClassifier.load(tmp_path / "foreign.pt")
    del payload["feature_std"]
    torch.save(payload, tmp_path / "partial.pt")
    with pytest.raises(ModelError, match="lacks feature_std"):
        VoxelClassifier.load(tmp_path / "partial.pt")
    payload = torch.load(path, weights_only=True)
    payload["config"] = {"scales": [-1.0], "kinds": ["gaussian"]}
    torch.save(payload, tmp_path / "badconfig.pt")
    with pytest.raises(ModelError, match="invalid feature configuration"):
        VoxelClassifier.load(tmp_path / "badconfig.pt")
    payload = torch.load(path, weights_only=True)
    payload["meta"]["hidden"] = 8  # weights of a wider network
    torch.save(payload, tmp_path / "layout.pt")
    with pytest.raises(ModelError, match="do not match the model layout"):
        VoxelClassifier.load(tmp_path / "layout.pt")
