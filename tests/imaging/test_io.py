"""Reading every scan format, voxel size from files, malformed input, atomic writing."""

import json
import os

import h5py
import numpy as np
import pytest
import tifffile

from imaging.errors import ScanFormatError
from imaging.io import read_labels, read_volume, write_labels, write_volume
from imaging.volume import Volume
from lsdem.errors import LsdemError

DTYPES = [np.uint8, np.uint16, np.float32]


def _scan(dtype, shape=(5, 6, 7)):
    a = np.arange(np.prod(shape)).reshape(shape) % 251
    return a.astype(dtype)


# ---------------------------------------------------------------------------------------------
# Formats


@pytest.mark.parametrize("dtype", DTYPES + [np.int16])
def test_multipage_tiff_is_memory_mapped(tmp_path, dtype):
    data = _scan(dtype)
    tifffile.imwrite(tmp_path / "scan.tif", data)
    vol = read_volume(tmp_path / "scan.tif")
    assert np.array_equal(vol.data, data) and vol.data.dtype == dtype
    assert vol.meta["memory_mapped"] and isinstance(vol.data, np.memmap)
    assert vol.meta["spacing_source"] == "default" and vol.meta["units"] == "voxel"
    assert vol.spacing.tolist() == [1.0, 1.0, 1.0]
    assert vol.meta["source"] == str(tmp_path / "scan.tif")


def test_compressed_tiff_is_read_into_memory(tmp_path):
    data = _scan(np.uint16)
    tifffile.imwrite(tmp_path / "scan.tiff", data, compression="zlib")
    vol = read_volume(tmp_path / "scan.tiff")
    assert np.array_equal(vol.data, data) and not vol.meta["memory_mapped"]


def test_imagej_calibration_gives_the_spacing(tmp_path):
    data = _scan(np.uint16)
    # 2.5 um pixels, 4 um slice step.
    tifffile.imwrite(
        tmp_path / "ij.tif",
        data,
        imagej=True,
        resolution=(1 / 2.5, 1 / 2.5),
        metadata={"spacing": 4.0, "unit": "um", "axes": "ZYX"},
    )
    vol = read_volume(tmp_path / "ij.tif")
    assert vol.spacing == pytest.approx([4e-6, 2.5e-6, 2.5e-6])
    assert vol.meta["spacing_source"] == "file" and vol.meta["units"] == "m"


def test_tiff_resolution_tags_in_centimetres(tmp_path):
    data = _scan(np.uint8)
    tifffile.imwrite(tmp_path / "res.tif", data, resolution=(1000.0, 500.0), resolutionunit="CENTIMETER")
    vol = read_volume(tmp_path / "res.tif")
    # 1000 px/cm = 10 um in x, 500 px/cm = 20 um in y; z is not stored and taken equal to x.
    assert vol.spacing == pytest.approx([1e-5, 2e-5, 1e-5])


def test_folder_of_slices_in_natural_order(tmp_path):
    folder = tmp_path / "stack"
    folder.mkdir()
    for i in range(12):
        tifffile.imwrite(folder / f"slice{i}.tif", np.full((4, 5), i, np.uint16))
    (folder / "notes.txt").write_text("not a slice")
    vol = read_volume(folder)
    assert vol.shape == (12, 4, 5)
    assert vol.data[:, 0, 0].tolist() == list(range(12))  # slice10 after slice9
    assert vol.meta["format"] == "tiff-folder"


def test_folder_with_a_slice_of_another_size_names_it(tmp_path):
    folder = tmp_path / "stack"
    folder.mkdir()
    for i in range(3):
        tifffile.imwrite(folder / f"s{i}.tif", np.zeros((4, 5) if i != 2 else (4, 6), np.uint8))
    with pytest.raises(ScanFormatError, match="s2.tif"):
        read_volume(folder)


def test_empty_folder_raises(tmp_path):
    with pytest.raises(ScanFormatError, match="no .tif"):
        read_volume(tmp_path)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("byte_order", ["little", "big"])
def test_raw_with_arguments(tmp_path, dtype, byte_order):
    data = _scan(dtype)
    data.astype(np.dtype(dtype).newbyteorder("<" if byte_order == "little" else ">")).tofile(tmp_path / "scan.raw")
    vol = read_volume(
        tmp_path / "scan.raw", shape=data.shape, dtype=np.dtype(dtype).name, byte_order=byte_order, spacing=2e-5
    )
    assert np.array_equal(vol.data, data)
    assert vol.meta["memory_mapped"] and vol.meta["spacing_source"] == "argument"
    assert vol.spacing.tolist() == [2e-5] * 3


def test_raw_with_json_header_beside_it(tmp_path):
    data = _scan(np.uint16)
    with open(tmp_path / "scan.raw", "wb") as f:
        f.write(b"\0" * 16)  # a 16-byte preamble
        f.write(data.astype(">u2").tobytes())
    header = {
        "shape": list(data.shape),
        "dtype": "uint16",
        "byte_order": "big",
        "offset": 16,
        "spacing": [3.0, 2.0, 1.0],
        "units": "um",
        "origin": [10.0, 0.0, 5.0],
    }
    (tmp_path / "scan.json").write_text(json.dumps(header))
    for path in (tmp_path / "scan.raw", tmp_path / "scan.json"):
        vol = read_volume(path, mmap=False)
        assert np.array_equal(vol.data, data) and vol.data.dtype == np.dtype("uint16")
        assert vol.spacing == pytest.approx([3e-6, 2e-6, 1e-6])
        assert vol.origin == pytest.approx([1e-5, 0.0, 5e-6])
        assert vol.meta["spacing_source"] == "file"


def test_json_header_naming_its_data_file(tmp_path):
    data = _scan(np.float32)
    (tmp_path / "data").mkdir()
    data.tofile(tmp_path / "data" / "recon.bin")
    header = {"shape": list(data.shape), "dtype": "float32", "file": "data/recon.bin", "spacing": 0.5, "units": "mm"}
    (tmp_path / "recon.json").write_text(json.dumps(header))
    vol = read_volume(tmp_path / "recon.json")
    assert np.array_equal(vol.data, data) and vol.spacing.tolist() == [5e-4] * 3
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(ScanFormatError, match="broken.json"):
        read_volume(tmp_path / "broken.json")


@pytest.mark.parametrize(
    "size, kwargs, match",
    [
        (5 * 6 * 7 * 2 - 10, {"shape": (5, 6, 7), "dtype": "uint16"}, "truncated"),
        (5 * 6 * 7 * 2 + 3, {"shape": (5, 6, 7), "dtype": "uint16"}, "more than"),
        (5 * 6 * 7, {"shape": (5, 6, 7), "dtype": "complex64"}, "unsupported voxel type"),
        (5 * 6 * 7, {"shape": (5, 6, 7), "dtype": "bogus"}, "unknown voxel type"),
        (5 * 6 * 7, {"shape": (5, 6, 7)}, "needs shape and dtype"),
        (5 * 6 * 7, {"shape": (5, 42), "dtype": "uint8"}, "not a 3-D volume"),
        (5 * 6 * 7, {"shape": (5, 6, 7), "dtype": "uint8", "byte_order": "middle"}, "byte_order"),
    ],
)
def test_malformed_raw_raises_naming_the_file(tmp_path, size, kwargs, match):
    (tmp_path / "bad.raw").write_bytes(b"\1" * size)
    with pytest.raises(ScanFormatError, match=match) as err:
        read_volume(tmp_path / "bad.raw", **kwargs)
    assert "bad.raw" in str(err.value)


@pytest.mark.parametrize("dtype", DTYPES + [np.int16])
def test_hdf5_dataset_with_spacing_attributes_is_memory_mapped(tmp_path, dtype):
    data = _scan(dtype)
    with h5py.File(tmp_path / "scan.h5", "w") as f:
        ds = f.create_dataset("exp/recon", data=data)
        ds.attrs["spacing"] = [3.0, 2.0, 1.0]
        ds.attrs["units"] = "mm"
        f.create_dataset("exp/flat", data=np.zeros(4))
    vol = read_volume(tmp_path / "scan.h5", dataset="exp/recon")
    assert np.array_equal(vol.data, data) and vol.meta["memory_mapped"]
    assert vol.spacing == pytest.approx([3e-3, 2e-3, 1e-3])
    # The only 3-D dataset is found without naming it.
    assert read_volume(tmp_path / "scan.h5").meta["dataset"] == "exp/recon"


def test_hdf5_chunked_compressed_and_element_size_um(tmp_path):
    data = _scan(np.uint16)
    with h5py.File(tmp_path / "scan.hdf5", "w") as f:
        f.attrs["element_size_um"] = [2.0, 1.0, 1.0]
        f.create_dataset("data", data=data, chunks=(1, 6, 7), compression="gzip")
    vol = read_volume(tmp_path / "scan.hdf5")
    assert np.array_equal(vol.data, data) and not vol.meta["memory_mapped"]
    assert vol.spacing == pytest.approx([2e-6, 1e-6, 1e-6])


def test_hdf5_missing_or_ambiguous_dataset(tmp_path):
    with h5py.File(tmp_path / "two.h5", "w") as f:
        f.create_dataset("a", data=np.zeros((2, 2, 2)))
        f.create_dataset("b", data=np.zeros((2, 2, 2)))
    with pytest.raises(ScanFormatError, match="no dataset 'c'"):
        read_volume(tmp_path / "two.h5", dataset="c")
    with pytest.raises(ScanFormatError, match="several 3-D datasets"):
        read_volume(tmp_path / "two.h5")


@pytest.mark.parametrize("dtype", DTYPES + [np.int16, np.float64])
def test_npy_is_memory_mapped(tmp_path, dtype):
    data = _scan(dtype)
    np.save(tmp_path / "scan.npy", data)
    vol = read_volume(tmp_path / "scan.npy", spacing=(2e-5, 1e-5, 1e-5))
    assert np.array_equal(vol.data, data) and isinstance(vol.data, np.memmap)
    assert vol.spacing.tolist() == [2e-5, 1e-5, 1e-5]
    assert not isinstance(read_volume(tmp_path / "scan.npy", mmap=False).data, np.memmap)


@pytest.mark.parametrize(
    "name, content, match",
    [
        ("text.tif", b"hello, not an image", "not a readable TIFF"),
        ("text.h5", b"hello, not HDF5", "not a readable HDF5"),
        ("text.npy", b"hello, not numpy", "not a readable .npy"),
        ("scan.xyz", b"\0" * 8, "unknown scan format"),
    ],
)
def test_files_that_are_not_scans_raise(tmp_path, name, content, match):
    (tmp_path / name).write_bytes(content)
    with pytest.raises(ScanFormatError, match=match) as err:
        read_volume(tmp_path / name)
    assert name in str(err.value)
    assert isinstance(err.value, LsdemError) and isinstance(err.value, OSError)


def test_wrong_dimensions_and_types_raise(tmp_path):
    np.save(tmp_path / "flat.npy", np.zeros((4, 4)))
    np.save(tmp_path / "bool.npy", np.zeros((2, 2, 2), bool))
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    tifffile.imwrite(tmp_path / "single.tif", np.zeros((4, 4), np.uint8))
    with pytest.raises(ScanFormatError, match="not a 3-D volume"):
        read_volume(tmp_path / "flat.npy")
    with pytest.raises(ScanFormatError, match="unsupported voxel type bool"):
        read_volume(tmp_path / "bool.npy")
    with pytest.raises(ScanFormatError, match="obj.npy"):
        read_volume(tmp_path / "obj.npy")
    with pytest.raises(ScanFormatError, match="single 2-D image"):
        read_volume(tmp_path / "single.tif")
    with pytest.raises(ScanFormatError, match="no such file"):
        read_volume(tmp_path / "missing.tif")


def test_given_spacing_wins_over_the_file_with_a_warning(tmp_path):
    data = _scan(np.uint16)
    tifffile.imwrite(
        tmp_path / "ij.tif",
        data,
        imagej=True,
        resolution=(1.0, 1.0),
        metadata={"spacing": 1.0, "unit": "um", "axes": "ZYX"},
    )
    with pytest.warns(UserWarning, match="file says"):
        vol = read_volume(tmp_path / "ij.tif", spacing=5e-6)
    assert vol.spacing.tolist() == [5e-6] * 3 and vol.meta["spacing_source"] == "argument"
    assert vol.meta["spacing_in_file"] == pytest.approx([1e-6] * 3)
    with pytest.raises(ScanFormatError, match="positive"):
        read_volume(tmp_path / "ij.tif", spacing=-1.0)


# ---------------------------------------------------------------------------------------------
# Writing


@pytest.mark.parametrize("name", ["labels.npy", "labels.tif", "labels.h5"])
def test_labels_round_trip(tmp_path, name):
    labels = np.zeros((6, 7, 8), np.int64)
    labels[1:3, 2:5, 1:4] = 70000  # needs more than 16 bits
    labels[4:, :, 5:] = 2
    write_labels(tmp_path / name, labels, spacing=1e-5)
    back = read_labels(tmp_path / name)
    assert back.dtype == np.uint32 and np.array_equal(back, labels)
    if not name.endswith(".npy"):
        assert read_volume(tmp_path / name).spacing == pytest.approx([1e-5] * 3)
    assert os.listdir(tmp_path) == [name]  # no temporary file left


@pytest.mark.parametrize("dtype", DTYPES + [np.int16])
@pytest.mark.parametrize("name", ["vol.npy", "vol.tif", "vol.h5"])
def test_volume_round_trip_keeps_spacing(tmp_path, dtype, name):
    vol = Volume(_scan(dtype), spacing=(3e-6, 2e-6, 1e-6), origin=(1e-3, 0, 0))
    write_volume(tmp_path / name, vol)
    back = read_volume(tmp_path / name)
    assert np.array_equal(back.data, vol.data) and back.data.dtype == dtype
    if not name.endswith(".npy"):
        assert back.spacing == pytest.approx(vol.spacing, rel=1e-6)
        assert back.meta["spacing_source"] == "file"


def test_write_replaces_atomically_and_a_failed_write_keeps_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "labels.tif"
    write_labels(target, np.ones((2, 3, 4), np.uint8))
    write_labels(target, np.full((2, 3, 4), 5, np.uint8))
    assert read_labels(target).max() == 5

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(tifffile, "imwrite", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        write_labels(target, np.full((2, 3, 4), 9, np.uint8))
    monkeypatch.undo()
    assert read_labels(target).max() == 5
    assert os.listdir(tmp_path) == ["labels.tif"]


def test_bad_writes_raise(tmp_path):
    with pytest.raises(ScanFormatError, match="cannot write"):
        write_labels(tmp_path / "labels.png", np.zeros((2, 2, 2), np.uint8))
    with pytest.raises(LsdemError, match="integers"):
        write_labels(tmp_path / "labels.npy", np.zeros((2, 2, 2), np.float32))
    with pytest.raises(LsdemError, match="non-negative|\\[0, 2\\*\\*32"):
        write_labels(tmp_path / "labels.npy", -np.ones((2, 2, 2), np.int32))
    assert os.listdir(tmp_path) == []
    np.save(tmp_path / "grey.npy", np.zeros((2, 2, 2), np.float32))
    with pytest.raises(ScanFormatError, match="labels must be integers"):
        read_labels(tmp_path / "grey.npy")
