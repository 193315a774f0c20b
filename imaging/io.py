"""Reading scans and writing volumes and label files.

Formats, chosen by the path:

========================  ==================================================================
path                      format
========================  ==================================================================
folder                    one 2-D TIFF per slice (``*.tif``, ``*.tiff``), in natural order
                          (``s2.tif`` before ``s10.tif``), slice index = z
``.tif``, ``.tiff``       multipage TIFF, pages = z (plain, ImageJ hyperstack, tifffile)
``.raw``, ``.bin``,       headerless binary, C order (z, y, x), described by the arguments
``.vol``                  `shape`, `dtype`, `byte_order` or by a JSON header beside it
``.json``                 a JSON header of a RAW file (see below)
``.h5``, ``.hdf5``,       HDF5; the dataset named by `dataset`, else the only 3-D dataset
``.hdf``
``.npy``                  NumPy array file
========================  ==================================================================

Supported voxel types: 8-, 16- and 32-bit integers (signed or not), float32 and float64.

RAW header
----------
For ``scan.raw`` the header is ``scan.json`` or ``scan.raw.json``; a header may also be read
directly, its data file being its ``"file"`` entry (relative to the header) or the ``.raw``
file of the same stem. Keys::

    {
      "shape": [nz, ny, nx],       required (unless given as an argument)
      "dtype": "uint16",           required (unless given): uint8, int8, uint16, int16,
                                   uint32, int32, float32, float64
      "byte_order": "little",      optional: "little" (default) or "big"
      "offset": 0,                 optional: bytes to skip before the data
      "spacing": [dz, dy, dx],     optional: voxel size (or one number for cubic voxels)
      "units": "m",                optional: unit of spacing and origin (m, mm, um, nm, ...)
      "origin": [z0, y0, x0],      optional: position of voxel (0, 0, 0)
      "file": "scan.raw"           optional: data file, relative to the header
    }

Arguments given to :func:`read_volume` take precedence over the header. Every value is checked
for its type: a dimension or offset must be a whole number (``64.5`` and ``"64"`` are refused), a
voxel size finite and positive; a header that breaks this raises :class:`ScanFormatError` naming
the file and the field.

Voxel size
----------
The returned spacing is always in metres (``meta["units"] == "m"``), except when nothing gives
it: then it is 1 with ``meta["units"] == "voxel"``. ``meta["spacing_source"]`` says where it
came from:

- ``"argument"``: the `spacing` given to :func:`read_volume` (in metres). It takes precedence
  over a voxel size stored in the file, because stored values are often placeholders (72 dpi);
  when the two disagree a warning is issued and the stored one kept in ``meta["spacing_in_file"]``.
- ``"file"``: stored in the file: TIFF written by this module (``spacing`` in the tifffile
  JSON description), ImageJ TIFF (``unit``, x/y resolution, ``spacing`` = z step), TIFF
  resolution tags in inch or centimetre (z taken equal to x), HDF5 attributes ``spacing``
  (with ``units``, default m) or ``element_size_um`` on the dataset or a parent group, or the
  RAW header.
- ``"default"``: none of the above: 1 voxel.

A voxel size stored in the file that is not a finite positive number (zero, negative, NaN, a
string) is refused: for a RAW header or an HDF5 attribute, which are written on purpose, this is
a :class:`ScanFormatError` naming the file and the field unless a `spacing` is given; for a TIFF,
whose resolution tags are often placeholders, the voxel size counts as not stored. Either way
``meta["spacing_refused"]`` says which value was refused and why.

Truncated TIFF
--------------
A TIFF whose pages or image data reach beyond the end of the file (an interrupted copy or write)
raises :class:`ScanFormatError` saying that the file is truncated, with what is missing.

Memory mapping
--------------
With ``mmap=True`` (default) NPY, RAW, uncompressed TIFF and contiguous uncompressed HDF5
datasets are memory-mapped read-only (``meta["memory_mapped"]``); other data are read into
memory.

Writing
-------
:func:`write_volume` and :func:`write_labels` choose the format by extension (``.npy``,
``.tif``/``.tiff``, ``.h5``/``.hdf5``) and write atomically: to a temporary file in the target
folder, then renamed over the target, so a reader never sees a half-written file. Their HDF5
files describe themselves (``docs/library_schema.md``): root attributes ``format``
(``"lsdem-volume"``, ``"lsdem-labels"``), ``format_version``, ``units`` (JSON) and ``axis_order``
``"(z, y, x)"``; the dataset carries ``spacing``, ``origin``, ``units`` (of the spacing) and
``axes``.

A TIFF with a voxel size is an ImageJ hyperstack where ImageJ has the voxel type (uint8,
uint16, int16, float32), so that Fiji and ImageJ show the calibration (Image > Properties): the
x and y resolution tags in pixels per micrometre, ``spacing`` (the z step) and ``unit=um`` in the
ImageJ description, and the origin, when not zero, as ``xorigin``, ``yorigin``, ``zorigin`` (in
voxels, ImageJ's convention: the voxel index of the physical zero). Label volumes are written in
the smallest type ImageJ reads as labels: uint16 up to 65535 grains, float32 (exact integers)
up to 2**24, uint32 with tifffile metadata beyond; :func:`read_labels` gives uint32 back in every
case. Other voxel types keep the voxel size in the tifffile JSON description.
"""

from __future__ import annotations

import json
import logging
import math
import os
import struct
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import NamedTuple

import h5py
import numpy as np
import tifffile

from lsdem.atomic import atomic_hdf5, atomic_path
from lsdem.axes import check_spacing
from lsdem.errors import ShapeError
from lsdem.values import integer, number

from .errors import ScanFormatError
from .volume import Volume

__all__ = ["read_volume", "read_labels", "write_volume", "write_labels", "SUPPORTED_DTYPES", "DEFAULT_SPACING"]

SUPPORTED_DTYPES = tuple(
    np.dtype(t) for t in ("uint8", "int8", "uint16", "int16", "uint32", "int32", "float32", "float64")
)

#: Spacing used when neither the file nor the caller gives one (units "voxel").
DEFAULT_SPACING = 1.0

_TIFF = (".tif", ".tiff")
_RAW = (".raw", ".bin", ".vol")
_HDF5 = (".h5", ".hdf5", ".hdf")

# Metres per unit, for units found in TIFF, ImageJ, HDF5 and JSON metadata.
_UNIT_TO_M = {
    "m": 1.0,
    "meter": 1.0,
    "metre": 1.0,
    "meters": 1.0,
    "metres": 1.0,
    "cm": 1e-2,
    "centimeter": 1e-2,
    "mm": 1e-3,
    "millimeter": 1e-3,
    "millimetre": 1e-3,
    "um": 1e-6,
    "\u00b5m": 1e-6,
    "\u03bcm": 1e-6,
    "\\u00b5m": 1e-6,
    "micron": 1e-6,
    "microns": 1e-6,
    "micrometer": 1e-6,
    "micrometre": 1e-6,
    "nm": 1e-9,
    "nanometer": 1e-9,
    "inch": 0.0254,
    "in": 0.0254,
}


def _unit_factor(unit) -> float | None:
    if unit is None:
        return None
    if isinstance(unit, bytes):
        unit = unit.decode("utf-8", "replace")
    return _UNIT_TO_M.get(str(unit).strip().lower())


def _plain(value):
    """Python numbers and lists for NumPy scalars and arrays (HDF5 attributes, arguments), so that
    :mod:`lsdem.values` checks them as it checks JSON values."""
    return value.tolist() if isinstance(value, (np.ndarray, np.generic)) else value


class _Stored(NamedTuple):
    """A voxel size as the file stores it, before it is checked (:func:`_check_stored`)."""

    values: object  # a number or 3 numbers (z, y, x), in `unit`
    factor: float  # metres per unit
    field: str | tuple  # where the file keeps it, as messages name it (or one name per axis z, y, x)
    strict: bool  # refused values are an error (RAW header, HDF5) rather than "not stored" (TIFF)
    file: Path | None = None  # the file that holds it, when not the one read (a RAW header)


def _check_stored(stored: _Stored, where) -> np.ndarray:
    """The stored voxel size (z, y, x) in metres, or ScanFormatError naming `where` and the field."""
    values = _plain(stored.values)
    if not isinstance(values, (list, tuple)):
        values = [values] * 3
    if len(values) != 3:
        raise ScanFormatError(f"{where}: {stored.field} must be one number or 3 (z, y, x); got {values!r}")
    names = stored.field if isinstance(stored.field, tuple) else [f"{stored.field}[{k}]" for k in range(3)]
    checked = [number(v, f"{where}: {n}", positive=True, error=ScanFormatError) for v, n in zip(values, names)]
    return np.array(checked) * float(stored.factor)


def _check_dtype(dtype, path) -> np.dtype:
    try:
        dt = np.dtype(dtype)
    except (TypeError, ValueError) as exc:
        raise ScanFormatError(f"{path}: unknown voxel type {dtype!r}") from exc
    if dt.newbyteorder("=") not in SUPPORTED_DTYPES:
        names = ", ".join(str(t) for t in SUPPORTED_DTYPES)
        raise ScanFormatError(f"{path}: unsupported voxel type {dt}; supported: {names}")
    return dt


def _check_3d(shape, path, what="data"):
    if len(shape) != 3:
        raise ScanFormatError(f"{path}: {what} has shape {tuple(shape)}, not a 3-D volume (z, y, x)")
    if min(shape) < 1:
        raise ScanFormatError(f"{path}: {what} is empty (shape {tuple(shape)})")


# ---------------------------------------------------------------------------------------------
# Readers: each returns (data, stored spacing in metres or None, stored origin in metres or None, meta)


def _tiff_spacing(tif: tifffile.TiffFile) -> _Stored | None:
    """Voxel size (z, y, x) stored in a TIFF, unchecked, or None."""
    shaped = tif.shaped_metadata
    if shaped and "spacing" in shaped[0]:
        factor = _unit_factor(shaped[0].get("units", "m"))
        if factor is not None:
            return _Stored(shaped[0]["spacing"], factor, "spacing of the tifffile description", False)
    page = tif.pages.first if hasattr(tif.pages, "first") else tif.pages[0]
    tags = page.tags
    xres, yres = tags.get("XResolution"), tags.get("YResolution")
    if xres is None or yres is None:
        return None

    def step(tag):
        num, den = tag.value
        return den / num if num else math.inf  # 0 pixels per unit: refused as infinite

    dx, dy = step(xres), step(yres)
    ij = tif.imagej_metadata
    if ij is not None:
        factor = _unit_factor(ij.get("unit"))
        if factor is None:
            return None
        names = ("ImageJ spacing (z step)", "YResolution", "XResolution")
        return _Stored([ij.get("spacing", dx), dy, dx], factor, names, False)
    unit = tags.get("ResolutionUnit")
    factor = {2: 0.0254, 3: 0.01}.get(int(unit.value) if unit is not None else 2)
    if factor is None:
        return None
    return _Stored([dx, dy, dx], factor, ("XResolution (z taken equal to x)", "YResolution", "XResolution"), False)


def _tiff_origin(tif: tifffile.TiffFile, spacing):
    """Position (z, y, x) in metres of voxel (0, 0, 0) stored in a TIFF, or None: the ``origin``
    of the tifffile JSON description, or ImageJ's ``xorigin``, ``yorigin``, ``zorigin`` (voxel
    index of the physical zero) with the voxel size `spacing` (metres)."""
    shaped = tif.shaped_metadata
    if shaped and "origin" in shaped[0]:
        factor = _unit_factor(shaped[0].get("units", "m"))
        if factor is not None:
            return np.asarray(shaped[0]["origin"], dtype=np.float64).reshape(3) * factor
    ij = tif.imagej_metadata
    if ij is not None and spacing is not None and any(f"{a}origin" in ij for a in "zyx"):
        index = np.array([float(ij.get(f"{a}origin", 0.0)) for a in "zyx"])
        return -index * np.asarray(spacing, dtype=np.float64)
    return None


class _Records(logging.Handler):
    """Keeps the records of a logger (tifffile reports a broken chain of pages by logging)."""

    def __init__(self):
        super().__init__()
        self.records: list[logging.LogRecord] = []

    def emit(self, record):
        self.records.append(record)


@contextmanager
def _tifffile_log():
    """Collect what tifffile logs while a file is read; the records are logged again afterwards
    unless the reading raised (then the error says what they said)."""
    logger = logging.getLogger("tifffile")
    handler, propagate = _Records(), logger.propagate
    logger.addHandler(handler)
    logger.propagate = False
    try:
        yield handler.records
    except BaseException:
        handler.records.clear()
        raise
    finally:
        logger.removeHandler(handler)
        logger.propagate = propagate
        for record in handler.records:
            logger.handle(record)


def _tiff_truncation(tif: tifffile.TiffFile, series, size: int, records) -> str | None:
    """What a TIFF of `size` bytes lacks, or None when its pages, their tags and their image data
    all lie within it. tifffile reports a chain of pages that points beyond the end of the file by
    logging (`records`), not by raising; the rest is measured here."""
    pages, index = [], 0
    while True:  # every page, as far as the chain goes
        try:
            page = tif.pages[index] if index < len(tif.pages) else None
        except (tifffile.TiffFileError, ValueError, IndexError, struct.error) as exc:
            return f"page {index} cannot be read ({exc})"
        if page is None:
            break
        pages.append(page)
        index += 1
    for record in records:
        if "invalid page offset" in record.getMessage():
            return f"its chain of pages breaks off after page {len(pages)} at an offset beyond its {size} bytes"
    fmt = tif.tiff
    for index, page in enumerate(pages):
        if not isinstance(page, tifffile.TiffPage):
            continue
        tags = list(page.tags.values())
        ifd_end = max((t.offset + fmt.tagsize for t in tags), default=page.offset) + fmt.offsetsize
        value_end = max((t.valueoffset + t.valuebytecount for t in tags), default=0)
        data_end = max((o + c for o, c in zip(page.dataoffsets, page.databytecounts)), default=0)
        for what, end in (("its directory of tags", ifd_end), ("its tag values", value_end), ("image data", data_end)):
            if end > size:
                return f"page {index} has {what} up to byte {end}, the file has {size}"
    offset = getattr(series, "dataoffset", None)
    if offset is not None and offset + series.nbytes > size:
        return f"its image data of {series.nbytes} bytes from byte {offset} end beyond its {size} bytes"
    ij = tif.imagej_metadata
    declared = ij.get("images") if ij else None
    if isinstance(declared, int) and offset is None and declared > len(pages):
        return f"its ImageJ description declares {declared} images, the file holds {len(pages)} pages"
    return None


def _read_tiff(path: Path, mmap: bool):
    size = path.stat().st_size
    try:
        with _tifffile_log() as records, tifffile.TiffFile(path) as tif:
            series = tif.series[0]
            truncated = _tiff_truncation(tif, series, size, records)
            if truncated is not None:
                raise ScanFormatError(f"{path}: truncated TIFF: {truncated} (an interrupted copy or write?)")
            shape = tuple(n for n in series.shape if n != 1) if len(series.shape) > 3 else tuple(series.shape)
            dtype = series.dtype
            stored = _tiff_spacing(tif)
            try:
                origin = _tiff_origin(tif, None if stored is None else _check_stored(stored, path))
            except ScanFormatError:
                origin = None  # the voxel size is refused below
            data = None
            if not mmap:
                data = series.asarray()
    except (tifffile.TiffFileError, ValueError, IndexError, struct.error) as exc:
        raise ScanFormatError(f"{path}: not a readable TIFF ({exc})") from exc
    if len(shape) == 2:
        raise ScanFormatError(f"{path}: holds a single 2-D image; pass the folder of slices to read a stack")
    _check_3d(shape, path)
    _check_dtype(dtype, path)
    mapped = False
    if mmap:
        try:
            data = tifffile.memmap(path, mode="r")
            mapped = True
        except (ValueError, OSError):
            # Compressed or non-contiguous pages cannot be mapped.
            data = tifffile.imread(path)
    data = data.reshape(shape)
    if origin is not None and not np.all(np.isfinite(origin)):
        origin = None
    return data, stored, origin, {"format": "tiff", "memory_mapped": mapped}


def _read_tiff_folder(path: Path, mmap: bool):
    files = tifffile.natural_sorted([f for f in os.listdir(path) if f.lower().endswith(_TIFF)])
    if not files:
        raise ScanFormatError(f"{path}: folder holds no .tif/.tiff slices")
    first = path / files[0]
    try:
        with tifffile.TiffFile(first) as tif:
            stored = _tiff_spacing(tif)
            page0 = tif.series[0]
            shape, dtype = tuple(page0.shape), page0.dtype
    except (tifffile.TiffFileError, ValueError, IndexError, struct.error) as exc:
        raise ScanFormatError(f"{first}: not a readable TIFF slice ({exc})") from exc
    if len(shape) != 2:
        raise ScanFormatError(f"{first}: a slice must be a 2-D image; got shape {shape}")
    _check_dtype(dtype, first)
    data = np.empty((len(files),) + shape, dtype=dtype)
    for i, name in enumerate(files):
        try:
            with _tifffile_log() as records, tifffile.TiffFile(path / name) as tif:
                truncated = _tiff_truncation(tif, tif.series[0], (path / name).stat().st_size, records)
                if truncated is not None:
                    raise ScanFormatError(f"{path / name}: truncated TIFF slice: {truncated}")
                image = tif.series[0].asarray()
        except (tifffile.TiffFileError, ValueError, IndexError, struct.error) as exc:
            raise ScanFormatError(f"{path / name}: not a readable TIFF slice ({exc})") from exc
        if image.shape != shape:
            raise ScanFormatError(f"{path / name}: slice shape {image.shape} differs from {shape} of {files[0]}")
        if image.dtype != dtype:
            raise ScanFormatError(f"{path / name}: slice type {image.dtype} differs from {dtype} of {files[0]}")
        data[i] = image
    return data, stored, None, {"format": "tiff-folder", "memory_mapped": False, "files": len(files)}


def _read_header(header: Path) -> dict:
    try:
        with open(header, encoding="utf-8") as f:
            values = json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ScanFormatError(f"{header}: not a readable JSON header ({exc})") from exc
    if not isinstance(values, dict):
        raise ScanFormatError(f"{header}: a RAW header must be a JSON object")
    return values


def _raw_paths(path: Path):
    """(data file, header file or None, header contents)."""
    if path.suffix.lower() == ".json":
        header = _read_header(path)
        if "file" in header and not isinstance(header["file"], str):
            raise ScanFormatError(f"{path}: file must be the data file's name; got {header['file']!r}")
        data = path.parent / header["file"] if "file" in header else path.with_suffix(".raw")
        return data, path, header
    for candidate in (path.with_suffix(".json"), path.with_name(path.name + ".json")):
        if candidate.is_file():
            return path, candidate, _read_header(candidate)
    return path, None, {}


def _raw_field(name, argument, header, header_path, data_path):
    """A RAW description value, the file its messages name, and whether the header gave it."""
    if argument is not None:
        return _plain(argument), data_path, f"{name} argument", False
    return header.get(name), header_path, name, True


def _read_raw(path: Path, shape, dtype, byte_order, mmap: bool):
    data_path, header_path, header = _raw_paths(path)
    shape, shape_file, shape_name, _ = _raw_field("shape", shape, header, header_path, data_path)
    dtype, dtype_file, dtype_name, dtype_in_header = _raw_field("dtype", dtype, header, header_path, data_path)
    if shape is None or dtype is None:
        raise ScanFormatError(
            f"{data_path}: RAW needs shape and dtype, as arguments or in a JSON header "
            f"({data_path.with_suffix('.json').name})"
        )
    if not isinstance(shape, (list, tuple)):
        raise ScanFormatError(f"{shape_file}: {shape_name} must be 3 whole numbers (z, y, x); got {shape!r}")
    if len(shape) != 3:
        raise ScanFormatError(f"{shape_file}: {shape_name} is {tuple(shape)}, not a 3-D volume (z, y, x)")
    shape = tuple(
        integer(n, f"{shape_file}: {shape_name} {'zyx'[k]} (entry {k})", minimum=1, error=ScanFormatError)
        for k, n in enumerate(shape)
    )
    if dtype_in_header and not isinstance(dtype, str):
        raise ScanFormatError(f"{dtype_file}: {dtype_name} must be a voxel type name such as 'uint16'; got {dtype!r}")
    dt = _check_dtype(dtype, dtype_file)
    byte_order = byte_order if byte_order is not None else header.get("byte_order", "little")
    where = header_path or data_path
    order = {"little": "<", "<": "<", "big": ">", ">": ">", "native": "=", "=": "="}.get(str(byte_order).lower())
    if order is None:
        raise ScanFormatError(f"{where}: byte_order must be 'little' or 'big'; got {byte_order!r}")
    dt = dt.newbyteorder(order)
    offset = integer(header.get("offset", 0), f"{where}: offset", minimum=0, error=ScanFormatError)
    if not data_path.is_file():
        raise ScanFormatError(f"{data_path}: no such RAW data file")
    size = data_path.stat().st_size
    expected = offset + int(np.prod(shape)) * dt.itemsize
    if size < expected:
        raise ScanFormatError(
            f"{data_path}: truncated: {size} bytes, expected {expected} for shape {shape} "
            f"of {dt.name}"
            f"{f' after {offset} header bytes' if offset else ''}"
        )
    if size > expected:
        raise ScanFormatError(
            f"{data_path}: {size - expected} bytes more than shape {shape} of {dt.name} "
            f"(offset {offset}) account for; wrong shape or dtype?"
        )
    stored = origin = None
    if "spacing" in header or "origin" in header:
        units = header.get("units", "m")
        factor = _unit_factor(units) if isinstance(units, str) else None
        if factor is None:
            raise ScanFormatError(f"{where}: unknown units {units!r}; use m, mm, um or nm")
        if "spacing" in header:
            stored = _Stored(header["spacing"], factor, "spacing", True, where)
        if "origin" in header:
            values = header["origin"]
            if not isinstance(values, list) or len(values) != 3:
                raise ScanFormatError(f"{where}: origin must be 3 numbers (z, y, x); got {values!r}")
            origin = (
                np.array([number(v, f"{where}: origin[{k}]", error=ScanFormatError) for k, v in enumerate(values)])
                * factor
            )
    if mmap:
        data = np.memmap(data_path, dtype=dt, mode="r", offset=offset, shape=shape)
    else:
        data = np.fromfile(data_path, dtype=dt, count=int(np.prod(shape)), offset=offset).reshape(shape)
        data = data.astype(dt.newbyteorder("="), copy=False)
    meta = {
        "format": "raw",
        "memory_mapped": bool(mmap),
        "data_file": str(data_path),
        "byte_order": {"<": "little", ">": "big"}.get(order, "native"),
    }
    if header_path is not None:
        meta["header"] = str(header_path)
    return data, stored, origin, meta


def _hdf5_datasets(f: h5py.File) -> list[str]:
    names = []
    f.visititems(lambda name, obj: names.append(name) if isinstance(obj, h5py.Dataset) and obj.ndim == 3 else None)
    return names


def _hdf5_spacing(ds: h5py.Dataset, where: str):
    """Voxel size (unchecked, :class:`_Stored`) and origin (metres) from attributes of the dataset
    or a parent group."""
    node = ds
    while True:
        attrs = node.attrs
        factor = _unit_factor(attrs.get("units", attrs.get("unit", "m")))
        if "spacing" in attrs and factor is not None:
            spacing = _Stored(attrs["spacing"], factor, f"attribute 'spacing' of {node.name}", True)
            origin = None
            if "origin" in attrs:
                values = _plain(attrs["origin"])
                name = f"{where}: attribute 'origin' of {node.name}"
                if not isinstance(values, list) or len(values) != 3:
                    raise ScanFormatError(f"{name} must be 3 numbers (z, y, x); got {values!r}")
                origin = np.array([number(v, f"{name}[{k}]", error=ScanFormatError) for k, v in enumerate(values)])
                origin = origin * factor
            return spacing, origin
        if "element_size_um" in attrs:
            return _Stored(attrs["element_size_um"], 1e-6, f"attribute 'element_size_um' of {node.name}", True), None
        if node.name == "/":
            return None, None
        node = node.parent


def _read_hdf5(path: Path, dataset, mmap: bool):
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise ScanFormatError(f"{path}: not a readable HDF5 file ({exc})") from exc
    with f:
        if dataset is None:
            names = _hdf5_datasets(f)
            if not names:
                raise ScanFormatError(f"{path}: holds no 3-D dataset")
            if len(names) > 1:
                raise ScanFormatError(f"{path}: holds several 3-D datasets {names}; choose one with dataset=")
            dataset = names[0]
        if dataset not in f or not isinstance(f[dataset], h5py.Dataset):
            raise ScanFormatError(f"{path}: no dataset {dataset!r}; 3-D datasets: {_hdf5_datasets(f)}")
        ds = f[dataset]
        _check_3d(ds.shape, f"{path}:{dataset}")
        dt = _check_dtype(ds.dtype, f"{path}:{dataset}")
        stored, origin = _hdf5_spacing(ds, str(path))
        offset = ds.id.get_offset() if (ds.chunks is None and ds.compression is None) else None
        mapped = bool(mmap and offset is not None)
        data = np.memmap(path, dtype=dt, mode="r", offset=offset, shape=ds.shape) if mapped else ds[...]
    return data, stored, origin, {"format": "hdf5", "dataset": dataset, "memory_mapped": mapped}


def _read_npy(path: Path, mmap: bool):
    try:
        data = np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise ScanFormatError(f"{path}: not a readable .npy array ({exc})") from exc
    if not isinstance(data, np.ndarray):
        raise ScanFormatError(f"{path}: holds no single array")
    _check_3d(data.shape, path)
    _check_dtype(data.dtype, path)
    return data, None, None, {"format": "npy", "memory_mapped": isinstance(data, np.memmap)}


# ---------------------------------------------------------------------------------------------
# Public readers


def read_volume(
    path, spacing=None, *, dataset=None, shape=None, dtype=None, byte_order=None, mmap: bool = True
) -> Volume:
    """Read a 3-D scan.

    Parameters
    ----------
    path : str or Path
        File or folder of slices; the format follows from it (see the module notes).
    spacing : float or sequence of 3 floats, optional
        Voxel size (z, y, x) in metres; takes precedence over a stored one.
    dataset : str, optional
        HDF5 dataset path; default the file's only 3-D dataset.
    shape : sequence of 3 ints, optional
        RAW: grid size (nz, ny, nx).
    dtype : str or numpy dtype, optional
        RAW: voxel type.
    byte_order : {"little", "big"}, optional
        RAW: byte order (default little).
    mmap : bool
        Memory-map the data where the format allows (default True).

    Returns
    -------
    Volume
        ``data`` (z, y, x) in the file's voxel type; ``meta`` with ``source``, ``format``,
        ``units``, ``spacing_source``, ``memory_mapped`` and format details.

    Raises
    ------
    ScanFormatError
        Missing path, unknown format, malformed or truncated data, unsupported voxel type,
        missing HDF5 dataset, slices of different sizes; the message names the file.
    """
    path = Path(path)
    if not path.exists():
        raise ScanFormatError(f"{path}: no such file or folder")
    suffix = path.suffix.lower()
    if path.is_dir():
        data, stored, origin, meta = _read_tiff_folder(path, mmap)
    elif suffix in _TIFF:
        data, stored, origin, meta = _read_tiff(path, mmap)
    elif suffix in _RAW or suffix == ".json":
        data, stored, origin, meta = _read_raw(path, shape, dtype, byte_order, mmap)
    elif suffix in _HDF5:
        data, stored, origin, meta = _read_hdf5(path, dataset, mmap)
    elif suffix == ".npy":
        data, stored, origin, meta = _read_npy(path, mmap)
    else:
        known = ", ".join(_TIFF + _RAW + _HDF5 + (".npy", ".json"))
        raise ScanFormatError(f"{path}: unknown scan format {suffix!r}; expected a folder of TIFF slices or {known}")

    meta = {"source": str(path), **meta}
    if stored is not None:
        try:
            stored = _check_stored(stored, stored.file or path)
        except ScanFormatError as exc:
            if stored.strict and spacing is None:
                raise ScanFormatError(f"{exc}; correct the file or give the voxel size (spacing=)") from None
            meta["spacing_refused"] = str(exc)
            stored = None
    if spacing is not None:
        try:
            voxel = check_spacing(spacing)
        except ShapeError as exc:
            raise ScanFormatError(f"{path}: {exc}") from exc
        meta.update(units="m", spacing_source="argument")
        if stored is not None:
            meta["spacing_in_file"] = stored.tolist()
            if not np.allclose(stored, voxel, rtol=1e-3):
                warnings.warn(
                    f"{path}: spacing {voxel.tolist()} m given, file says {stored.tolist()} m; using the given one",
                    stacklevel=2,
                )
    elif stored is not None:
        voxel = stored
        meta.update(units="m", spacing_source="file")
    else:
        voxel = DEFAULT_SPACING
        meta.update(units="voxel", spacing_source="default")
    if origin is None or meta["units"] == "voxel":
        origin = np.zeros(3)
    return Volume(data, voxel, origin, meta)


def _whole_labels(data: np.ndarray) -> bool:
    """Whether float values are all whole numbers in [0, 2**24] (exact in float32)."""
    return bool(data.size) and all(
        np.all((plane >= 0) & (plane <= 2**24) & (plane == np.floor(plane))) for plane in data
    )


def read_labels(path, *, dataset=None) -> np.ndarray:
    """Read a label volume written by :func:`write_labels` (or any integer volume).

    Parameters
    ----------
    path : str or Path
        ``.npy``, ``.tif``/``.tiff`` or ``.h5``/``.hdf5`` (dataset `dataset`, default
        ``"labels"`` when present). A float32 TIFF of whole numbers (an ImageJ label image)
        is read as labels too.

    Returns
    -------
    ndarray of uint32, shape (nz, ny, nx)

    Raises
    ------
    ScanFormatError
        Unreadable file, or values that are not non-negative integers.
    """
    path = Path(path)
    if dataset is None and path.suffix.lower() in _HDF5 and path.is_file():
        try:
            with h5py.File(path, "r") as f:
                dataset = "labels" if "labels" in f else None
        except OSError as exc:
            raise ScanFormatError(f"{path}: not a readable HDF5 file ({exc})") from exc
    data = read_volume(path, dataset=dataset, mmap=False).data
    if data.dtype == np.float32 and path.suffix.lower() in _TIFF and _whole_labels(data):
        return data.astype(np.uint32)  # an ImageJ label TIFF of more than 65535 grains
    if data.dtype.kind not in "iu":
        raise ScanFormatError(f"{path}: labels must be integers; got {data.dtype}")
    if data.dtype.kind == "i" and data.min() < 0:
        raise ScanFormatError(f"{path}: labels must be non-negative; min {data.min()}")
    return data.astype(np.uint32, copy=False)


# ---------------------------------------------------------------------------------------------
# Writers


def _atomic_write(path: Path, write):
    """Call ``write(tmp_path)`` on a temporary file beside `path`, then rename it to `path`."""
    with atomic_path(path) as tmp:
        write(tmp)


def _write_npy(tmp, data):
    with open(tmp, "wb") as f:
        np.save(f, np.ascontiguousarray(data))
        f.flush()
        os.fsync(f.fileno())


#: Voxel types of ImageJ hyperstacks (8- and 16-bit, signed 16-bit, 32-bit float).
_IMAGEJ_DTYPES = tuple(np.dtype(t) for t in ("uint8", "uint16", "int16", "float32"))


def _tiff_labels(labels: np.ndarray) -> np.ndarray:
    """Labels in the smallest voxel type ImageJ reads: uint16, float32 (exact up to 2**24) or,
    beyond, uint32 (not an ImageJ type)."""
    top = int(labels.max()) if labels.size else 0
    if top <= np.iinfo(np.uint16).max:
        return labels.astype(np.uint16)
    if top <= 2**24:
        return labels.astype(np.float32)
    return labels


def _write_tiff(tmp, data, spacing, units, origin):
    factor = _unit_factor(units)
    if factor is not None and data.dtype in _IMAGEJ_DTYPES:
        # ImageJ hyperstack: Fiji and ImageJ then show the calibration (micrometres).
        um = np.asarray(spacing, dtype=np.float64) * factor * 1e6
        metadata = {"spacing": float(um[0]), "unit": "um", "axes": "ZYX"}
        o = np.asarray(origin, dtype=np.float64) * factor * 1e6
        if np.any(o != 0):
            # ImageJ's origin is the voxel index of the physical zero, per axis.
            metadata.update({f"{a}origin": float(-o[k] / um[k]) for k, a in enumerate("zyx")})
        tifffile.imwrite(
            tmp,
            data,
            imagej=True,
            resolution=(1.0 / um[2], 1.0 / um[1]),
            photometric="minisblack",
            metadata=metadata,
        )
    else:
        metadata = {"axes": "ZYX"}
        if factor is not None:
            metadata.update(spacing=[float(s) for s in spacing], units=units, origin=[float(o) for o in origin])
        # minisblack: a last axis of 3 or 4 would otherwise be taken for RGB(A) samples.
        tifffile.imwrite(tmp, data, metadata=metadata, photometric="minisblack")


#: ``format`` attribute of the HDF5 files of :func:`write_volume` and :func:`write_labels`.
HDF5_FORMATS = {"volume": "lsdem-volume", "labels": "lsdem-labels"}
#: ``format_version`` of those files.
HDF5_FORMAT_VERSION = 1


def _write_hdf5(path, data, name, spacing, units, origin, compress):
    with atomic_hdf5(path, size_hint=data.nbytes) as f:
        kwargs = {"compression": "gzip", "compression_opts": 4, "shuffle": True} if compress else {}
        ds = f.create_dataset(name, data=data, **kwargs)
        if units != "voxel":
            ds.attrs["spacing"] = np.asarray(spacing, dtype=np.float64)
            ds.attrs["origin"] = np.asarray(origin, dtype=np.float64)
            ds.attrs["units"] = units  # the unit of spacing and origin; the voxel values have none
        ds.attrs["axes"] = "zyx"
        # self-description (the readers need none of it): no root attribute is called "spacing",
        # so the search for a voxel size stops at the dataset
        f.attrs["format"] = HDF5_FORMATS[name]
        f.attrs["format_version"] = HDF5_FORMAT_VERSION
        f.attrs["units"] = json.dumps({} if units == "voxel" else {f"{name}.spacing": units, f"{name}.origin": units})
        f.attrs["axis_order"] = "(z, y, x)"


#: The file names :func:`write_volume` and :func:`write_labels` can write.
WRITABLE = ".npy, .tif, .tiff, .h5 or .hdf5"


def check_writable(path) -> Path:
    """``path`` if a volume or label file can be written under its name, else ScanFormatError
    (a suffix no writer takes) or :class:`lsdem.errors.OutputError` (a folder that cannot be
    made or written, a folder in the way): check it before the work that produces the file."""
    from lsdem.atomic import check_writable as check_folder

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix != ".npy" and suffix not in _TIFF and suffix not in (".h5", ".hdf5"):
        raise ScanFormatError(f"{path}: cannot write {suffix!r}; use {WRITABLE}")
    return check_folder(path)


def _write(path, data, spacing, units, origin, h5_name, compress, labels=False):
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        _atomic_write(path, lambda tmp: _write_npy(tmp, data))
    elif suffix in _TIFF:
        if labels:
            data = _tiff_labels(data)
        _atomic_write(path, lambda tmp: _write_tiff(tmp, data, spacing, units, origin))
    elif suffix in (".h5", ".hdf5"):
        _write_hdf5(path, data, h5_name, spacing, units, origin, compress)
    else:
        raise ScanFormatError(f"{path}: cannot write {suffix!r}; use {WRITABLE}")
    return path


def write_volume(path, volume) -> Path:
    """Write a Volume (or a 3-D array) atomically; format by extension.

    Parameters
    ----------
    path : str or Path
        ``.npy`` (data only), ``.tif``/``.tiff`` (spacing and origin kept: ImageJ calibration for
        uint8, uint16, int16 and float32, tifffile metadata otherwise) or ``.h5``/``.hdf5`` (dataset
        ``volume`` with ``spacing``, ``origin``, ``units`` attributes, uncompressed so that it
        can be memory-mapped).
    volume : Volume or ndarray, shape (nz, ny, nx)

    Returns
    -------
    Path
    """
    if not isinstance(volume, Volume):
        volume = Volume(np.asarray(volume), meta={"units": "voxel"})
    _check_dtype(volume.dtype, path)
    return _write(path, volume.data, volume.spacing, volume.units, volume.origin, "volume", compress=False)


def write_labels(path, labels, spacing=None) -> Path:
    """Write a label volume atomically, as uint32 (TIFF: see `path`); format by extension.

    Parameters
    ----------
    path : str or Path
        ``.npy``, ``.tif``/``.tiff`` or ``.h5``/``.hdf5`` (dataset ``labels``, gzip-compressed).
        A TIFF is of voxel type uint16 (up to 65535 grains) or float32 (up to 2**24, exact),
        which ImageJ reads, and with a `spacing` an ImageJ hyperstack calibrated in micrometres,
        so that Fiji shows the voxel size; beyond 2**24, uint32 with tifffile metadata (module
        notes).
    labels : ndarray of int, shape (nz, ny, nx)
        Non-negative ids, 0 = background. Not modified.
    spacing : float or sequence of 3 floats, optional
        Voxel size (z, y, x) in metres, stored with TIFF and HDF5.

    Returns
    -------
    Path
    """
    a = np.asarray(labels)
    if a.ndim != 3:
        raise ShapeError(f"labels must be 3-D (z, y, x); got shape {a.shape}")
    if a.dtype.kind not in "iub":
        raise ShapeError(f"labels must be integers; got dtype {a.dtype}")
    if a.size and (a.min() < 0 or a.max() > np.iinfo(np.uint32).max):
        raise ShapeError(f"labels must lie in [0, 2**32 - 1]; got [{a.min()}, {a.max()}]")
    units = "voxel" if spacing is None else "m"
    spacing = np.ones(3) if spacing is None else check_spacing(spacing)
    return _write(
        path, a.astype(np.uint32, copy=False), spacing, units, np.zeros(3), "labels", compress=True, labels=True
    )
