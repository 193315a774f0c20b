"""Typed values of scan headers: RAW JSON headers, HDF5 attributes, TIFF voxel sizes.

A value of the wrong type, a dimension with a fraction, a voxel size that is zero, negative or
NaN: each is refused with the file and the field named, or (TIFF, whose resolution tags are often
placeholders) counted as not stored, with the refusal said where the pipeline assumes a voxel size.
"""

import json

import h5py
import numpy as np
import pytest
import tifffile

from imaging.errors import ScanFormatError
from imaging.io import read_volume
from pipelines.scan import load_scan

SHAPE = (4, 5, 6)


def _raw(tmp_path, **header):
    """A uint8 RAW file of SHAPE with the JSON header `header` (shape and dtype by default)."""
    data = (np.arange(np.prod(SHAPE)) % 200).astype(np.uint8).reshape(SHAPE)
    data.tofile(tmp_path / "scan.raw")
    (tmp_path / "scan.json").write_text(json.dumps({"shape": list(SHAPE), "dtype": "uint8", **header}))
    return data


@pytest.mark.parametrize(
    "header, field, problem",
    [
        ({"shape": ["4", 5, 6]}, "shape z (entry 0)", "must be a whole number; got '4' (str)"),
        ({"shape": [4, 5.5, 6]}, "shape y (entry 1)", "must be a whole number; got 5.5"),
        ({"shape": [4, 5, True]}, "shape x (entry 2)", "must be a whole number; got True (bool)"),
        ({"shape": [0, 5, 6]}, "shape z (entry 0)", "must be >= 1; got 0"),
        ({"shape": "4x5x6"}, "shape", "must be 3 whole numbers (z, y, x); got '4x5x6'"),
        ({"dtype": 8}, "dtype", "must be a voxel type name such as 'uint16'; got 8"),
        ({"offset": "0"}, "offset", "must be a whole number; got '0' (str)"),
        ({"offset": 1.5}, "offset", "must be a whole number; got 1.5"),
        ({"spacing": "10um"}, "spacing[0]", "must be a number; got '10um' (str)"),
        ({"spacing": [1e-5, 1e-5]}, "spacing", "must be one number or 3 (z, y, x); got [1e-05, 1e-05]"),
        ({"spacing": 0}, "spacing[0]", "must be positive; got 0"),
        ({"spacing": [1e-5, -1e-5, 1e-5]}, "spacing[1]", "must be positive; got -1e-05"),
        ({"spacing": [1e-5, 1e-5, float("nan")]}, "spacing[2]", "must be finite; got nan"),
        ({"spacing": 1e-5, "units": 3}, "unknown units", "3"),
        ({"origin": [0, "a", 0]}, "origin[1]", "must be a number; got 'a' (str)"),
    ],
)
def test_a_bad_header_value_names_the_file_and_the_field(tmp_path, header, field, problem):
    _raw(tmp_path, **header)
    with pytest.raises(ScanFormatError) as err:
        read_volume(tmp_path / "scan.raw")
    message = str(err.value)
    assert message.startswith(f"{tmp_path / 'scan.json'}: {field}") and problem in message
    assert "\n" not in message


def test_a_good_header_is_read_as_written(tmp_path):
    data = _raw(tmp_path, spacing=[2, 3, 4], units="um", origin=[1, 2, 3], offset=0)
    vol = read_volume(tmp_path / "scan.raw")
    assert np.array_equal(vol.data, data)
    assert vol.spacing == pytest.approx([2e-6, 3e-6, 4e-6]) and vol.meta["spacing_source"] == "file"
    assert vol.origin == pytest.approx([1e-6, 2e-6, 3e-6])
    # a whole number written as a float is a whole number
    _raw(tmp_path, shape=[4.0, 5.0, 6.0])
    assert read_volume(tmp_path / "scan.raw").shape == SHAPE


def test_arguments_are_checked_as_header_values_are(tmp_path):
    data = (np.arange(np.prod(SHAPE)) % 200).astype(np.uint8).reshape(SHAPE)
    data.tofile(tmp_path / "bare.raw")
    # NumPy integers (an array's shape) are whole numbers
    vol = read_volume(tmp_path / "bare.raw", shape=np.array(SHAPE), dtype="uint8")
    assert np.array_equal(vol.data, data)
    with pytest.raises(
        ScanFormatError, match=r"bare.raw: shape argument y \(entry 1\) must be a whole number; got 5.5"
    ):
        read_volume(tmp_path / "bare.raw", shape=(4, 5.5, 6), dtype="uint8")


@pytest.mark.parametrize("spacing", [0, -1e-5, float("nan")])
def test_a_refused_header_voxel_size_is_not_replaced_silently(tmp_path, spacing):
    data = _raw(tmp_path, spacing=spacing)
    with pytest.raises(
        ScanFormatError, match=r"scan.json: spacing\[0\] must be (positive|finite).*give the voxel size"
    ):
        read_volume(tmp_path / "scan.raw")
    with pytest.raises(ScanFormatError, match="spacing"):
        load_scan(tmp_path / "scan.raw")  # the pipelines assume no voxel size in its place
    # a voxel size given overrides it, and the refusal is kept
    vol = read_volume(tmp_path / "scan.raw", spacing=2e-5)
    assert np.array_equal(vol.data, data) and vol.spacing.tolist() == [2e-5] * 3
    assert "spacing[0] must be" in vol.meta["spacing_refused"]


def test_hdf5_voxel_size_attributes_are_checked(tmp_path):
    data = np.ones(SHAPE, np.uint16)
    with h5py.File(tmp_path / "scan.h5", "w") as f:
        ds = f.create_dataset("volume", data=data)
        ds.attrs["spacing"] = [1e-5, 0.0, 1e-5]
    with pytest.raises(ScanFormatError) as err:
        read_volume(tmp_path / "scan.h5")
    assert str(err.value).startswith(f"{tmp_path / 'scan.h5'}: attribute 'spacing' of /volume[1] must be positive")
    with h5py.File(tmp_path / "um.h5", "w") as f:
        f.create_dataset("volume", data=data).attrs["element_size_um"] = [np.nan, 2.0, 2.0]
    with pytest.raises(ScanFormatError, match=r"attribute 'element_size_um' of /volume\[0\] must be finite"):
        read_volume(tmp_path / "um.h5")
    with h5py.File(tmp_path / "origin.h5", "w") as f:
        ds = f.create_dataset("volume", data=data)
        ds.attrs["spacing"], ds.attrs["origin"] = [1e-5] * 3, [0.0, np.inf, 0.0]
    with pytest.raises(ScanFormatError, match=r"attribute 'origin' of /volume\[1\] must be finite"):
        read_volume(tmp_path / "origin.h5")


def test_a_refused_tiff_voxel_size_is_said_where_one_is_assumed(tmp_path):
    data = np.ones((5, 6, 7), np.uint16)
    # a negative ImageJ z step
    tifffile.imwrite(
        tmp_path / "ij.tif",
        data,
        imagej=True,
        resolution=(1 / 2.5, 1 / 2.5),
        metadata={"spacing": -4.0, "unit": "um", "axes": "ZYX"},
    )
    vol = read_volume(tmp_path / "ij.tif")
    assert vol.meta["spacing_source"] == "default"
    assert vol.meta["spacing_refused"] == f"{tmp_path / 'ij.tif'}: ImageJ spacing (z step) must be positive; got -4.0"
    vol, note = load_scan(tmp_path / "ij.tif")
    assert note.startswith("the file gives a voxel size that was refused (") and "got -4.0" in note
    assert "assuming 10 um" in note and vol.spacing.tolist() == [1e-5] * 3
    # a resolution of zero pixels per unit
    tifffile.imwrite(tmp_path / "zero.tif", data, resolution=((0, 1), (0, 1)), resolutionunit="CENTIMETER")
    vol = read_volume(tmp_path / "zero.tif")
    assert vol.meta["spacing_source"] == "default" and "XResolution" in vol.meta["spacing_refused"]
    # a file without any stays as before: no refusal
    tifffile.imwrite(tmp_path / "plain.tif", data)
    assert "spacing_refused" not in read_volume(tmp_path / "plain.tif").meta
    assert load_scan(tmp_path / "plain.tif")[1].startswith("the file gives no voxel size")
