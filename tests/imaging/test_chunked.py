"""Chunked zarr stores of scans: round trip, provenance, interrupted writes, the block grid."""

import numpy as np
import pytest

from imaging.chunked import BlockGrid, open_chunked, store_attrs, to_zarr
from imaging.errors import ScanFormatError
from imaging.io import write_volume
from imaging.volume import Volume


def _scan(shape=(20, 17, 13), seed=0):
    rng = np.random.default_rng(seed)
    return Volume(
        rng.integers(0, 60000, size=shape, dtype=np.uint16),
        spacing=(2e-5, 1e-5, 1e-5),
        origin=(1e-3, 0.0, -2e-4),
        meta={"source": "synthetic scan"},
    )


def test_a_volume_round_trips_with_its_voxel_size_and_provenance(tmp_path):
    vol = _scan()
    store = to_zarr(vol, tmp_path / "scan.zarr", chunks=8)
    arr = open_chunked(store)
    assert arr.shape == vol.shape and arr.dtype == vol.dtype
    assert arr.chunksize == (8, 8, 8)
    assert np.array_equal(arr.compute(), vol.data)
    attrs = store_attrs(store)
    assert np.allclose(attrs["spacing"], vol.spacing) and np.allclose(attrs["origin"], vol.origin)
    assert attrs["kind"] == "grey" and attrs["complete"] is True and attrs["axis_order"] == "(z, y, x)"
    assert attrs["provenance"]["source"] == "synthetic scan"
    assert attrs["provenance"]["dtype"] == "uint16"


def test_a_scan_file_and_a_dask_array_write_the_same_store(tmp_path):
    import dask.array as da

    vol = _scan()
    path = tmp_path / "scan.npy"
    write_volume(path, vol)
    from_file = open_chunked(to_zarr(path, tmp_path / "a.zarr", chunks=(5, 16, 16), spacing=3e-5))
    lazy = da.from_array(vol.data, chunks=(7, 7, 7))
    from_dask = open_chunked(to_zarr(lazy, tmp_path / "b.zarr", chunks=(5, 16, 16)))
    assert from_file.chunksize == (5, 16, 13)
    assert np.array_equal(from_file.compute(), vol.data)
    assert np.array_equal(from_dask.compute(), vol.data)
    assert np.allclose(store_attrs(tmp_path / "a.zarr")["spacing"], 3e-5)
    assert str(path) in store_attrs(tmp_path / "a.zarr")["provenance"]["source"]


def test_wide_blocks_are_shards_of_smaller_chunks(tmp_path):
    import zarr

    vol = _scan((130, 9, 6))
    store = to_zarr(vol, tmp_path / "scan.zarr", chunks=(128, 8, 8))
    raw = zarr.open_array(str(store), mode="r")
    assert raw.shards == (128, 8, 6) and raw.chunks == (64, 8, 6)
    assert store_attrs(store)["chunks"] == (128, 8, 6)
    arr = open_chunked(store)
    assert arr.chunksize == (128, 8, 6)
    assert np.array_equal(arr.compute(), vol.data)
    assert np.array_equal(raw[60:70, 2:9, 1:4], vol.data[60:70, 2:9, 1:4])


class _FailsAfter:
    """An array whose reads fail after `n` of them, like a scan on a disk that goes away."""

    def __init__(self, data, n):
        self.data, self.n = data, n
        self.shape, self.dtype = data.shape, data.dtype

    def __getitem__(self, box):
        self.n -= 1
        if self.n < 0:
            raise OSError("device went away")
        return self.data[box]


def test_an_interrupted_write_is_refused_on_reopening(tmp_path):
    vol = _scan()
    store = tmp_path / "scan.zarr"
    to_zarr(vol, store, chunks=8)  # a complete store from before ...
    with pytest.raises(OSError, match="went away"):
        to_zarr(_FailsAfter(vol.data, 2), store, chunks=8)  # ... overwritten, interrupted
    with pytest.raises(ScanFormatError, match="incomplete"):
        open_chunked(store)
    with pytest.raises(ScanFormatError, match="incomplete"):
        store_attrs(store)


def test_missing_and_foreign_stores_are_refused(tmp_path):
    import zarr

    with pytest.raises(ScanFormatError, match="does not exist"):
        open_chunked(tmp_path / "nothing.zarr")
    zarr.create_array(store=str(tmp_path / "other.zarr"), shape=(4, 4, 4), dtype="uint8")
    with pytest.raises(ScanFormatError, match="not an lsdem.chunked store"):
        open_chunked(tmp_path / "other.zarr")


def test_boxes_add_the_halo_inside_the_scan_only():
    grid = BlockGrid((10, 7, 5), (4, 4, 4))
    assert grid.grid == (3, 2, 2)
    assert list(grid.indices())[:3] == [(0, 0, 0), (0, 0, 1), (0, 1, 0)]
    box = grid.box((1, 0, 1), 2)
    assert box.chunk == (slice(4, 8), slice(0, 4), slice(4, 5))
    assert box.outer == (slice(2, 10), slice(0, 6), slice(2, 5))
    assert box.inner == (slice(2, 6), slice(0, 4), slice(2, 3))
    assert box.internal.tolist() == [[True, False], [False, True], [True, False]]
    data = np.arange(350).reshape(10, 7, 5)
    assert np.array_equal(data[box.outer][box.inner], data[box.chunk])
    assert grid.neighbour((1, 0, 1), 0) == (2, 0, 1) and grid.neighbour((2, 0, 1), 0) is None
