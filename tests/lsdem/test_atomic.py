"""Atomic output: complete files or none under the target's name, and a full disk as one
OutputError naming the file (lsdem.atomic). The disk here is a stand-in that refuses writes past
a number of bytes with ENOSPC; tests/faults/ runs the real commands against a real limit."""

import errno
import os
import types

import h5py
import numpy as np
import pytest

import lsdem.atomic as atomic
from lsdem.atomic import atomic_hdf5, atomic_path, check_writable
from lsdem.errors import OutputError


@pytest.fixture
def small_disk(monkeypatch):
    """``set(n)``: from now on the disk takes ``n`` more bytes through lsdem.atomic's writes,
    then refuses with ENOSPC."""
    room = {"left": None}

    def take(n):
        if room["left"] is None:
            return n
        if room["left"] <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        n = min(n, room["left"])
        room["left"] -= n
        return n

    def write(fd, data):
        return os.write(fd, bytes(memoryview(data)[: take(len(data))]))

    def pwrite(fd, data, offset):
        return os.pwrite(fd, bytes(memoryview(data)[: take(len(data))]), offset)

    proxy = types.SimpleNamespace(**{k: getattr(os, k) for k in dir(os) if not k.startswith("__")})
    proxy.write, proxy.pwrite = write, pwrite
    monkeypatch.setattr(atomic, "os", proxy)
    return lambda n: room.__setitem__("left", n)


def _contents(path) -> dict:
    with h5py.File(path, "r") as f:
        out = {"attrs": dict(f.attrs)}
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
    return out


@pytest.mark.parametrize("stream", [False, True], ids=["in memory", "streamed"])
def test_an_hdf5_file_appears_complete_at_the_end_of_the_block_and_reads_back_as_written(tmp_path, stream):
    path = tmp_path / "out.h5"
    phi = np.random.default_rng(0).random((40, 30, 20), dtype=np.float32)
    with atomic_hdf5(path, stream=stream) as f:
        f.attrs["format"] = "test"
        f.create_dataset("grids/phi", data=phi, compression="gzip", shuffle=True)
        d = f.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8")
        for k in range(50):
            d.resize(k + 1, axis=0)
            d[k] = 0.5 * k
        assert not path.exists()  # nothing under the name before the file is complete
    got = _contents(path)
    assert got["attrs"]["format"] == "test"
    np.testing.assert_array_equal(got["grids/phi"], phi)
    np.testing.assert_array_equal(got["time"], 0.5 * np.arange(50))
    assert [p.name for p in tmp_path.iterdir()] == ["out.h5"]
    assert oct(path.stat().st_mode & 0o777) == oct(0o666 & ~atomic._umask())


@pytest.mark.parametrize("stream", [False, True], ids=["in memory", "streamed"])
def test_an_error_in_the_block_keeps_the_earlier_file_and_leaves_no_temporary(tmp_path, stream):
    path = tmp_path / "out.h5"
    path.write_bytes(b"earlier")
    with pytest.raises(KeyError), atomic_hdf5(path, stream=stream) as f:
        f["x"] = np.arange(10)
        raise KeyError("stop")
    assert path.read_bytes() == b"earlier" and [p.name for p in tmp_path.iterdir()] == ["out.h5"]


def test_a_file_of_more_data_than_the_in_memory_limit_streams(tmp_path, monkeypatch):
    monkeypatch.setattr(atomic, "IN_MEMORY_LIMIT", 10_000)
    for hint, streams in ((9_000, False), (11_000, True)):
        path = tmp_path / f"volume_{hint}.h5"
        with atomic_hdf5(path, size_hint=hint) as f:
            f["volume"] = np.ones(hint // 8)
            f.flush()
            (tmp,) = tmp_path.glob(f".{path.name}.*.tmp")
            assert (tmp.stat().st_size >= hint) is streams  # on the disk already, or still in memory
        np.testing.assert_array_equal(_contents(path)["volume"], np.ones(hint // 8))


def test_a_full_disk_under_a_file_built_in_memory_is_one_output_error_naming_it(tmp_path, small_disk):
    path = tmp_path / "library.h5"
    path.write_bytes(b"earlier")
    small_disk(5000)
    with pytest.raises(OutputError) as caught, atomic_hdf5(path) as f:
        f["phi"] = np.zeros(100_000)
    assert str(caught.value) == (
        f"{path}: cannot write it: the disk is full (No space left on device); the earlier library.h5 is kept unchanged"
    )
    assert caught.value.errno == errno.ENOSPC
    assert path.read_bytes() == b"earlier" and [p.name for p in tmp_path.iterdir()] == ["library.h5"]


def test_a_streamed_file_whose_disk_fills_refuses_the_next_frame_and_leaves_nothing(tmp_path, small_disk):
    path = tmp_path / "trajectory.h5"
    frame = np.arange(3000.0)
    small_disk(60_000)  # room for a few frames of 24 kB
    frames = 0
    with pytest.raises(OutputError) as caught, atomic_hdf5(path, stream=True) as f:
        f.create_dataset("x", shape=(0, frame.size), maxshape=(None, frame.size), chunks=(1, frame.size), dtype="f8")
        for k in range(100):
            d = f["x"]  # refused once a write has failed
            d.resize(k + 1, axis=0)
            d[k] = frame + k
            f.flush()
            frames += 1
    assert 1 <= frames < 4
    assert "trajectory.h5: cannot write it: the disk is full (No space left on device)" in str(caught.value)
    assert "nothing was written under this name" in str(caught.value)
    assert list(tmp_path.iterdir()) == []


def test_a_full_disk_met_only_when_a_streamed_file_closes_is_an_output_error(tmp_path, small_disk):
    path = tmp_path / "trajectory.h5"
    with pytest.raises(OutputError, match="the disk is full"), atomic_hdf5(path, stream=True) as f:
        f["x"] = np.arange(1000.0)
        small_disk(100)  # HDF5 writes the data and its metadata when the file closes
    assert list(tmp_path.iterdir()) == []


def test_a_full_disk_under_a_plain_writer_is_an_output_error_naming_the_target(tmp_path, small_disk):
    path = tmp_path / "series.json"
    small_disk(10)
    with pytest.raises(OutputError, match=r"series\.json: cannot write it: the disk is full"), atomic_path(path) as tmp:
        fd = os.open(tmp, os.O_WRONLY)
        try:
            atomic.os.write(fd, b"x" * 100)
            atomic.os.write(fd, b"x" * 100)
        finally:
            os.close(fd)
    assert list(tmp_path.iterdir()) == []


def test_an_output_that_cannot_be_written_there_is_found_before_the_work(tmp_path):
    (tmp_path / "folder.h5").mkdir()
    with pytest.raises(OutputError, match=r"folder\.h5: cannot write it: it is a folder"):
        check_writable(tmp_path / "folder.h5")
    (tmp_path / "a_file").write_text("x")
    with pytest.raises(
        OutputError, match=rf"a_file/lib\.h5: cannot write it: {tmp_path / 'a_file'} is a file, not a folder"
    ):
        check_writable(tmp_path / "a_file" / "lib.h5")
    assert check_writable(tmp_path / "new" / "lib.h5") == tmp_path / "new" / "lib.h5"
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a_file", "folder.h5", "new"]
