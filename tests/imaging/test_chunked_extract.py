"""A particle library from chunked stores against :func:`imaging.extract_library` in memory."""

import numpy as np
import pytest

from imaging.chunked import to_zarr
from imaging.chunked_extract import extract_library_chunked
from imaging.chunked_segment import segment_chunked
from imaging.errors import ScanFormatError
from imaging.extract import extract_library, grey_levels
from imaging.phantom import make_phantom
from imaging.segment import segment


def _same_library(lib, ref):
    assert len(lib.shapes) == len(ref.shapes) > 0
    assert lib.provenance == ref.provenance
    a, b = ref.table(), lib.table()
    assert a.keys() == b.keys()
    for key in a:
        x, y = np.asarray(a[key]), np.asarray(b[key])
        if x.dtype.kind in "fiub":
            assert np.allclose(x, y, rtol=1e-12, atol=0), key
        else:
            assert x.tolist() == y.tolist(), key
    for x, y in zip(ref.shapes, lib.shapes):
        assert np.allclose(x.nodes, y.nodes, rtol=1e-12, atol=1e-18)
        assert np.allclose(x.pose.translation, y.pose.translation, rtol=1e-12, atol=1e-18)


@pytest.mark.parametrize("dtype", [np.uint16, np.float32])
def test_the_chunked_library_equals_the_in_memory_one(tmp_path, dtype):
    ph = make_phantom((48, 48, 48), n_grains=12, size_range=(12, 18), seed=2, dtype=dtype)
    labels = segment(ph.volume).labels
    ref = extract_library(ph.volume, labels, n_nodes=100, workers=1)
    assert ref.provenance["grey_levels"] == list(grey_levels(ph.volume.data, labels))
    scan = to_zarr(ph.volume, tmp_path / "scan.zarr", chunks=20)
    if dtype == np.uint16:  # the whole chain on stores: block-wise labels, then the library
        store = segment_chunked(scan, tmp_path / "labels.zarr", halo=16).store
    else:  # float grey values: the medians are narrowed down over three passes
        store = to_zarr(labels, tmp_path / "labels.zarr", chunks=20, kind="labels")
    lib = extract_library_chunked(scan, store, n_nodes=100)
    _same_library(lib, ref)


def test_mismatched_stores_are_refused(tmp_path):
    scan = to_zarr(np.zeros((8, 8, 8), np.uint16), tmp_path / "scan.zarr", chunks=4)
    labels = to_zarr(np.zeros((8, 8, 9), np.uint32), tmp_path / "labels.zarr", chunks=4, kind="labels")
    with pytest.raises(ScanFormatError, match="do not match"):
        extract_library_chunked(scan, labels)
