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
            assert np.allclose(x, y, rtol=1e-12, atol=0), (key, x, y)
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


class _Stopped(Exception):
    """A run stopped from outside."""


def test_an_interrupted_extraction_builds_only_the_grains_left(tmp_path, monkeypatch):
    import imaging.chunked_extract as ce
    import lsdem

    ph = make_phantom((48, 48, 48), n_grains=12, size_range=(12, 18), seed=2)
    labels = segment(ph.volume).labels
    scan = to_zarr(ph.volume, tmp_path / "scan.zarr", chunks=24)
    store = to_zarr(labels, tmp_path / "labels.zarr", chunks=24, kind="labels")
    whole = extract_library_chunked(scan, store, n_nodes=60, n_workers=1)
    n = len(whole.shapes)
    assert n > 5
    built, stop = [], {"after": 5}
    real = ce.build_grain

    def build_then_stop(job, *args):
        if len(built) == stop["after"]:
            raise _Stopped
        built.append(job.label)
        return real(job, *args)

    monkeypatch.setattr(ce, "build_grain", build_then_stop)
    out, partial = tmp_path / "library.h5", tmp_path / "library.h5.partial"
    with pytest.raises(_Stopped):
        extract_library_chunked(scan, store, n_nodes=60, n_workers=1, output=out)
    assert not out.exists() and len(list(partial.glob("*/*.pkl"))) == 5
    first = list(built)
    # the same stores and options: the 5 grains built are read back, the others built
    built.clear()
    stop["after"] = None
    seen = []
    lib = extract_library_chunked(
        scan, store, n_nodes=60, n_workers=1, output=out, on_grains=lambda kept, total: seen.append((kept, total))
    )
    assert seen == [(5, n)] and len(built) == n - 5 and not set(built) & set(first)
    _same_library(lib, whole)
    _same_library(lsdem.ParticleLibrary.load(out), whole)
    assert not partial.exists()  # removed once the library is written

    # interrupted again, then run with another node count: nothing of the first options is reused
    built.clear()
    stop["after"] = 4
    out.unlink()
    with pytest.raises(_Stopped):
        extract_library_chunked(scan, store, n_nodes=60, n_workers=1, output=out)
    built.clear()
    stop["after"] = None
    lib = extract_library_chunked(scan, store, n_nodes=40, n_workers=1, output=out)
    assert len(built) == n
    _same_library(lib, extract_library(ph.volume, labels, n_nodes=40, workers=1))
    assert len(lib.shapes[0].nodes) != len(whole.shapes[0].nodes)
    assert not partial.exists()
