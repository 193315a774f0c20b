"""Model files that are not what the classifier loader expects: one line naming the file (and the
parameter at fault), never a traceback of torch's."""

import h5py
import numpy as np
import pytest
import tifffile
import torch

from imaging.features import FeatureConfig
from ml.classifier import ModelError, VoxelClassifier, _mlp

CONFIG = FeatureConfig(scales=(1.0,))


@pytest.fixture
def model_file(tmp_path):
    """A small untrained classifier saved as a model file, and its payload."""
    torch.manual_seed(0)
    n = CONFIG.n_features
    clf = VoxelClassifier(CONFIG, _mlp(n, 8, 3), np.zeros(n, np.float32), np.ones(n, np.float32), {"hidden": 8})
    path = clf.save(tmp_path / "model.pt")
    return path, torch.load(path, weights_only=True)


def _refused(path, match):
    with pytest.raises(ModelError) as err:
        VoxelClassifier.load(path)
    message = str(err.value)
    assert message.startswith(f"{path}: ") and "\n" not in message, message
    assert match in message, message
    return message


def test_a_saved_model_loads_with_its_weights(model_file):
    path, payload = model_file
    clf = VoxelClassifier.load(path)
    for name, tensor in clf.model.state_dict().items():
        assert torch.equal(tensor, payload["state_dict"][name])


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_non_finite_weights_name_the_parameter(model_file, tmp_path, value):
    _, payload = model_file
    payload["state_dict"]["2.weight"][3, 1] = value
    torch.save(payload, tmp_path / "bad.pt")
    _refused(tmp_path / "bad.pt", "parameter 2.weight holds 1 NaN or infinite values")


def test_non_finite_or_zero_feature_statistics_name_the_channel(model_file, tmp_path):
    _, payload = model_file
    payload["feature_std"][2] = float("nan")
    torch.save(payload, tmp_path / "std.pt")
    _refused(tmp_path / "std.pt", "feature_std holds NaN or infinite values (channel 2)")
    payload["feature_std"][2] = 0.0
    torch.save(payload, tmp_path / "zero.pt")
    _refused(tmp_path / "zero.pt", "feature_std must be positive; channel 2")


def test_weights_of_another_network_say_how_they_differ(model_file, tmp_path):
    _, payload = model_file
    n = CONFIG.n_features
    payload["state_dict"] = _mlp(n + 1, 8, 3).state_dict()  # trained on other features
    torch.save(payload, tmp_path / "features.pt")
    _refused(tmp_path / "features.pt", f"0.weight is (8, {n + 1}) in the file, (8, {n}) here")
    payload["state_dict"] = torch.nn.Sequential(torch.nn.Linear(n, 3)).state_dict()  # another depth
    torch.save(payload, tmp_path / "depth.pt")
    _refused(tmp_path / "depth.pt", "lacks 2.weight, 2.bias, 4.weight, 4.bias; 0.weight is (3, ")
    payload["meta"]["hidden"] = 8.5
    torch.save(payload, tmp_path / "hidden.pt")
    _refused(tmp_path / "hidden.pt", "meta.hidden must be a whole number; got 8.5")


def test_a_bare_state_dict_is_named_as_one(model_file, tmp_path):
    _, payload = model_file
    torch.save(payload["state_dict"], tmp_path / "weights.pt")
    _refused(tmp_path / "weights.pt", "a bare state dict of 6 tensors, not a voxel classifier file")


def test_files_of_other_kinds_are_named_by_kind(tmp_path):
    with h5py.File(tmp_path / "library.h5", "w") as f:
        f["x"] = np.zeros(3)
    _refused(tmp_path / "library.h5", "an HDF5 file (a particle library or a scan?), not a voxel classifier model")
    tifffile.imwrite(tmp_path / "scan.tif", np.zeros((4, 5, 6), np.uint8), photometric="minisblack")
    _refused(tmp_path / "scan.tif", "a TIFF image, not a voxel classifier model")
    np.save(tmp_path / "weights.npy", np.zeros(3))
    _refused(tmp_path / "weights.npy", "a NumPy .npy array")
    np.savez(tmp_path / "weights.npz", a=np.zeros(3))
    _refused(tmp_path / "weights.npz", "a NumPy .npz archive")
    (tmp_path / "notes.pt").write_text("hidden = 64\n" * 50)
    _refused(tmp_path / "notes.pt", "not a readable model file (corrupt or foreign)")
