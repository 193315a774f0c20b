"""The classifier path block by block: the same probabilities, classes and labels as in memory."""

import numpy as np
import pytest

from imaging.chunked import to_zarr
from imaging.chunked_segment import segment_chunked
from imaging.errors import SegmentationError
from imaging.phantom import make_phantom
from imaging.segment import segment
from ml.classifier import ModelError, normalise_intensity
from ml.train_default import load_default_model


@pytest.fixture(scope="module")
def model():
    return load_default_model()


@pytest.fixture(scope="module")
def phantom():
    # 72^3, noisy and ringed: grains 12-20 voxels across, cut by chunk faces of 24 and 36
    return make_phantom((72, 72, 72), n_grains=60, size_range=(12, 20), noise=0.10, rings=0.10, blur=0.8, seed=5)


def test_probabilities_of_a_padded_block_equal_the_whole_volume_ones(model, phantom):
    data = phantom.volume.data
    whole = model.predict_proba(data)
    _, value_range = normalise_intensity(data)
    halo = model.config.halo
    block = (slice(10, 40), slice(0, 30), slice(50, 72))  # inside, and at two faces of the scan
    outer = tuple(slice(max(s.start - halo, 0), min(s.stop + halo, n)) for s, n in zip(block, data.shape))
    pad = [(halo - (s.start - o.start), halo - (o.stop - s.stop)) for s, o in zip(block, outer)]
    piece = np.pad(data[outer], pad, mode="symmetric")
    part = model.predict_proba_padded(piece, halo, value_range)
    np.testing.assert_allclose(part, whole[(slice(None),) + block], atol=1e-5)
    # classified in sub-blocks of 16 (edges of 16, 14 and 6), each from its own context
    np.testing.assert_allclose(model.predict_proba_padded(piece, halo, value_range, block=16), part, atol=1e-6)
    with pytest.raises(ModelError, match="too small for the features"):
        model.predict_proba_padded(piece, halo - 1, value_range)


@pytest.mark.parametrize("chunks", [(24, 36, 36), 36], ids=["24x36x36", "36"])
def test_chunked_classifier_labels_equal_the_in_memory_path(model, phantom, tmp_path, chunks):
    reference = segment(phantom.volume, classifier=model)
    assert reference.path_used == "classifier"
    store = to_zarr(phantom.volume, tmp_path / "scan.zarr", chunks=chunks)
    result = segment_chunked(store, tmp_path / "labels.zarr", halo=24, classifier=model)
    assert result.path_used == "classifier" and result.reason.startswith(reference.reason)
    seg = result.to_segmentation()
    assert np.array_equal(seg.labels, reference.labels)  # ids included
    assert np.array_equal(seg.border_flags, reference.border_flags)
    for key in ("distance_quantum", "n_markers", "n_absorbed", "n_merged", "n_grains"):
        assert seg.info[key] == reference.info[key], key
    assert seg.info["classifier_entropy"] == pytest.approx(reference.info["classifier_entropy"], rel=1e-5)
    assert seg.info["options"] == reference.info["options"]
    assert seg.info["chunked"]["feature_halo"] == model.config.halo


def test_an_unsure_classifier_falls_back_to_the_classical_path_as_in_memory(model, phantom, tmp_path):
    reference = segment(phantom.volume, classifier=model, max_entropy=0.01)
    assert reference.path_used == "classical"
    result = segment_chunked(
        phantom.volume, tmp_path / "labels.zarr", chunks=36, halo=24, classifier=model, max_entropy=0.01
    )
    assert result.path_used == "classical" and result.reason.startswith(reference.reason)
    assert np.array_equal(result.to_segmentation().labels, reference.labels)


def test_an_interrupted_classifier_run_resumes_from_its_classes(model, phantom, tmp_path, monkeypatch):
    import imaging.chunked_segment as cs

    class Stop(Exception):
        pass

    calls = {"classify": 0, "markers": 0}
    real_classify, real_markers = cs._classify_task, cs._markers_task

    def counting_classify(*args):
        calls["classify"] += 1
        return real_classify(*args)

    def markers_then_stop(*args):
        calls["markers"] += 1
        if calls["markers"] > 2:
            raise Stop
        return real_markers(*args)

    monkeypatch.setattr(cs, "_classify_task", counting_classify)
    monkeypatch.setattr(cs, "_markers_task", markers_then_stop)
    store = to_zarr(phantom.volume, tmp_path / "scan.zarr", chunks=36)  # 8 blocks
    out = tmp_path / "labels.zarr"
    with pytest.raises(Stop):
        segment_chunked(store, out, halo=24, classifier=model, n_workers=1)
    assert calls["classify"] == 8
    calls.update(classify=0, markers=-100)
    result = segment_chunked(store, out, halo=24, classifier=model, n_workers=1)
    assert calls["classify"] == 0 and calls["markers"] == -100 + 6  # the classes are not computed again
    assert np.array_equal(result.to_segmentation().labels, segment(phantom.volume, classifier=model).labels)


def test_smoothing_is_refused_with_a_classifier(model, phantom, tmp_path):
    with pytest.raises(SegmentationError, match="not with a classifier"):
        segment_chunked(phantom.volume, tmp_path / "labels.zarr", chunks=36, smooth=1.0, classifier=model)
