"""Block-wise segmentation of chunked scans against the in-memory classical path.

The reference is :func:`imaging.segment` on the whole phantom; the chunked path must give the
same labels voxel for voxel (ids included), the same repairs and the same border flags, with
chunks smaller than the scan on every axis, grains cut by chunk faces in every direction and
grains spanning three chunks.
"""

import re

import numpy as np
import pytest
from scipy import ndimage

from imaging.chunked import open_chunked, store_attrs, to_zarr
from imaging.chunked_segment import ChunkedSegmentation, segment_chunked
from imaging.errors import ScanFormatError, SegmentationError
from imaging.metrics import compare_labels
from imaging.phantom import make_phantom
from imaging.segment import segment


@pytest.fixture(scope="module")
def phantom():
    # 64^3, 40 touching grains 12-20 voxels across (the phantom of the in-memory repair tests)
    return make_phantom((64, 64, 64), n_grains=40, size_range=(12, 20), noise=0.05, seed=3)


def _spans(labels, chunks):
    """Per grain and axis, the number of chunks its bounding box covers."""
    boxes = [b for b in ndimage.find_objects(labels) if b is not None]
    return np.array([[(s.stop - 1) // c - s.start // c + 1 for s, c in zip(b, chunks)] for b in boxes])


def _same(result, reference):
    seg = result.to_segmentation()
    assert np.array_equal(seg.labels, reference.labels)
    assert np.array_equal(seg.border_flags, reference.border_flags)
    for key in ("threshold", "distance_quantum", "n_markers", "n_absorbed", "n_merged", "n_split", "n_grains"):
        assert seg.info[key] == reference.info[key], key
    assert seg.info["nonconvex_ids"] == reference.info["nonconvex_ids"]
    return seg


def test_chunked_labels_equal_the_in_memory_path(phantom, tmp_path):
    chunks = (16, 32, 32)
    reference = segment(phantom.volume)
    spans = _spans(reference.labels, chunks)
    assert (spans > 1).any(axis=0).all()  # grains cut by chunk faces along every axis
    assert spans.max() >= 3  # and grains spanning more than two chunks
    store = to_zarr(phantom.volume, tmp_path / "scan.zarr", chunks=chunks)
    result = segment_chunked(store, tmp_path / "labels.zarr", halo=16)
    seg = _same(result, reference)
    scores = compare_labels(seg.labels, reference.labels)
    assert scores["f1"][0.9] == 1.0 and scores["adapted_rand_error"] <= 1e-3
    # the label store describes itself and is complete
    attrs = store_attrs(result.store)
    assert attrs["kind"] == "labels" and attrs["complete"] is True
    assert np.allclose(attrs["spacing"], phantom.volume.spacing)
    assert attrs["segmentation"]["info"]["n_grains"] == reference.n_grains
    assert attrs["cut_ids"] == reference.cut_ids.tolist()
    assert result.labels.chunksize == chunks
    again = ChunkedSegmentation.from_store(result.store)
    assert np.array_equal(again.border_flags, reference.border_flags) and again.info["n_merged"] == 0
    assert not (tmp_path / "labels.zarr.work").exists()  # working stores removed


@pytest.mark.parametrize(
    "options",
    [
        {"h": 0.02, "remove_border": True},  # spurious markers: the merge repairs them
        {"h": 3.0},  # shared markers: the split repairs them
        {"smooth": 1.0, "threshold": "otsu"},
    ],
    ids=["merge-remove-border", "split", "smooth-otsu"],
)
def test_repairs_and_options_match_the_in_memory_path(phantom, tmp_path, options):
    reference = segment(phantom.volume, **options)
    if "h" in options:
        assert reference.info["n_merged"] + reference.info["n_split"] >= 1
    # a Volume given directly is written into the work store first
    result = segment_chunked(phantom.volume, tmp_path / "labels.zarr", chunks=32, halo=32, **options)
    _same(result, reference)


def test_anisotropic_voxels_match_the_in_memory_path(tmp_path):
    ph = make_phantom((40, 64, 64), n_grains=40, spacing=(2e-5, 1e-5, 1e-5), size_range=(12, 20), seed=3)
    reference = segment(ph.volume)
    result = segment_chunked(ph.volume, tmp_path / "labels.zarr", chunks=(16, 32, 32), halo=20)
    _same(result, reference)


def test_a_halo_too_small_for_the_distance_transform_says_which_suffices(phantom, tmp_path):
    store = to_zarr(phantom.volume, tmp_path / "scan.zarr", chunks=(16, 32, 32))
    with pytest.raises(SegmentationError, match=r"too small for the distance transform.*use halo >= \d+") as caught:
        segment_chunked(store, tmp_path / "labels.zarr", halo=4)
    # the run left no labels that could be taken for a result
    with pytest.raises(ScanFormatError, match="incomplete"):
        open_chunked(tmp_path / "labels.zarr")
    # the halo it names passes the distance transform
    suggested = int(re.search(r"use halo >= (\d+)", str(caught.value)).group(1))
    assert 4 < suggested < 32
    try:
        segment_chunked(store, tmp_path / "labels.zarr", halo=suggested)
    except SegmentationError as exc:
        assert "distance transform" not in str(exc)


def test_a_halo_too_small_for_the_markers_or_the_watershed_raises(phantom, tmp_path):
    store = to_zarr(phantom.volume, tmp_path / "scan.zarr", chunks=(16, 32, 32))
    # h = 3 joins grains under one marker: their tops (levels within h of the maximum) are wide
    with pytest.raises(SegmentationError, match="too small for the markers"):
        segment_chunked(store, tmp_path / "labels.zarr", halo=12, h=3.0, split=False)
    # ... and a region reaches 25 voxels from its marker: a box 24 voxels wider than its chunk
    # misses that marker, and floods its voxels from another one
    with pytest.raises(SegmentationError, match=r"too small for the watershed.*label their shared face differently"):
        segment_chunked(store, tmp_path / "labels.zarr", halo=24, h=3.0, split=False)
    reference = segment(phantom.volume, h=3.0, split=False)
    unchecked = segment_chunked(store, tmp_path / "labels.zarr", halo=24, h=3.0, split=False, check_faces=False)
    differ = unchecked.to_segmentation().labels != reference.labels
    assert unchecked.info["chunked_faces_differing"] >= 1 and 0 < differ.sum() < 100


def test_a_local_dask_distributed_cluster_gives_the_same_labels(tmp_path):
    from distributed import Client, LocalCluster

    ph = make_phantom((48, 48, 48), n_grains=12, size_range=(12, 18), seed=2)
    reference = segment(ph.volume)
    store = to_zarr(ph.volume, tmp_path / "scan.zarr", chunks=24)
    with (
        # loopback, and any free port for the scheduler's HTTP server (another cluster may hold dask's default)
        LocalCluster(
            n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1", dashboard_address=":0"
        ) as cluster,
        Client(cluster) as client,
    ):
        result = segment_chunked(store, tmp_path / "labels.zarr", halo=16, client=client)
    _same(result, reference)


class _Stopped(Exception):
    """A run stopped from outside."""


def test_an_interrupted_run_resumes_without_recomputing_the_blocks_done(phantom, tmp_path, monkeypatch):
    import imaging.chunked_segment as cs

    store = to_zarr(phantom.volume, tmp_path / "scan.zarr", chunks=32)  # 8 blocks
    reference = segment_chunked(store, tmp_path / "whole.zarr", halo=32, n_workers=1)
    calls = {"markers": 0, "mask": 0}
    real_markers, real_mask = cs._markers_task, cs._mask_task

    def markers_then_stop(*args):
        calls["markers"] += 1
        if calls["markers"] > 3:
            raise _Stopped  # the run is stopped in its fourth marker block
        return real_markers(*args)

    def counting_mask(*args):
        calls["mask"] += 1
        return real_mask(*args)

    monkeypatch.setattr(cs, "_markers_task", markers_then_stop)
    monkeypatch.setattr(cs, "_mask_task", counting_mask)
    out = tmp_path / "labels.zarr"
    with pytest.raises(_Stopped):
        segment_chunked(store, out, halo=32, n_workers=1)
    assert calls == {"markers": 4, "mask": 8}
    with pytest.raises(ScanFormatError, match="incomplete"):
        open_chunked(out)
    # the same inputs and options: the blocks written before are not computed again
    calls.update(markers=-100, mask=0)
    result = segment_chunked(store, out, halo=32, n_workers=1)
    assert calls["mask"] == 0 and calls["markers"] == -100 + 5
    info = result.info["chunked"]
    assert info["resumed_blocks"] == 8 + 8 + 8 + 3  # prepare, threshold, distance, 3 marker blocks
    assert info["computed_blocks"] == 5 + 8 + 8  # markers left, watershed, finish
    assert np.array_equal(result.to_segmentation().labels, reference.to_segmentation().labels)
    assert not (tmp_path / "labels.zarr.work").exists()
    # a finished run leaves no marks behind: a run with other options computes every block
    calls.update(markers=-100, mask=0)
    other = segment_chunked(store, out, halo=32, n_workers=1, min_size=20)
    assert calls["mask"] == 8 and calls["markers"] == -100 + 8 and other.info["chunked"]["resumed_blocks"] == 0
    assert np.array_equal(other.to_segmentation().labels, segment(phantom.volume, min_size=20).labels)


@pytest.mark.parametrize(
    ("change", "kept"),
    [({"threshold": "otsu"}, 8), ({"halo": 24}, 16)],  # kept: the prepare (and threshold) blocks
    ids=["threshold", "halo"],
)
def test_an_interrupted_run_rerun_with_other_options_recomputes_what_they_change(
    phantom, tmp_path, monkeypatch, change, kept
):
    import imaging.chunked_segment as cs

    store = to_zarr(phantom.volume, tmp_path / "scan.zarr", chunks=32)  # 8 blocks
    calls = {"markers": 0}
    real_markers = cs._markers_task

    def markers_then_stop(*args):
        calls["markers"] += 1
        if calls["markers"] > 3:
            raise _Stopped  # 3 marker blocks done, for the first options
        return real_markers(*args)

    monkeypatch.setattr(cs, "_markers_task", markers_then_stop)
    out = tmp_path / "labels.zarr"
    with pytest.raises(_Stopped):
        segment_chunked(store, out, halo=32, n_workers=1)
    assert len(list((tmp_path / "labels.zarr.work" / "done").glob("markers-*/*.pkl"))) == 3
    calls["markers"] = -100
    result = segment_chunked(store, out, n_workers=1, **{"halo": 32, **change})
    info = result.info["chunked"]
    # every marker block is computed again (none of the 3 stale ones reused), and every later block
    assert calls["markers"] == -100 + 8
    assert info["resumed_blocks"] == kept and info["computed_blocks"] == 8 * 6 - kept
    options = {k: v for k, v in change.items() if k != "halo"}
    assert np.array_equal(result.to_segmentation().labels, segment(phantom.volume, **options).labels)
