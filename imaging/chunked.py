"""Scans larger than memory: chunked zarr stores, dask arrays and the block grid of the
block-wise steps (:mod:`imaging.chunked_segment`, :mod:`imaging.chunked_extract`).

A *chunked store* is a zarr (format 3) array on disk, (z, y, x), cut into *blocks* of a few
million voxels (the unit of work and of dask's chunks; a block wider than 64 voxels is a zarr
shard of smaller chunks, so that a grain's crop or a halo is read without decoding whole
blocks), with attributes that describe it:

``format``
    ``"lsdem.chunked"``; ``format_version`` 1.
``kind``
    What the array holds: ``"grey"`` (a scan), ``"labels"`` (grains, 0 = background) or a
    working array of the block-wise segmentation (``"mask"``, ``"distance"``, ...).
``spacing``, ``origin``, ``units``, ``axis_order``
    Voxel size and position of voxel (0, 0, 0) along (z, y, x), their unit, and ``"(z, y, x)"``.
``provenance``
    Where the data came from (source file, dtype, the function that wrote it, its options).
``complete``
    Written last, once every chunk is on disk. A store whose write was interrupted lacks it (or
    has it false), and :func:`open_chunked` refuses it.

:func:`to_zarr` writes a scan (a :class:`~imaging.volume.Volume`, an array, a dask array or a
scan file, read memory-mapped where the format allows) chunk row by chunk row, so that no more
than one row of chunks is in memory; :func:`open_chunked` gives a dask array of a store;
:func:`store_attrs` its attributes.

The block-wise steps run one task per chunk: each task reads its chunk and a *halo* around it
(clipped at the faces of the scan, so a chunk at a face sees the face exactly as the whole
scan does) straight from the store, computes, writes its chunk and returns a small summary.
:class:`BlockGrid` gives the boxes; :func:`compute` runs the tasks on dask's threads, or on a
``dask.distributed`` cluster when a client or a scheduler address is given.

dask and zarr are imported where they are used, so ``import imaging`` stays light.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lsdem.errors import LsdemError

from .errors import ScanFormatError, SegmentationError
from .volume import Volume

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "to_zarr",
    "open_chunked",
    "store_attrs",
    "BlockGrid",
    "compute",
    "scheduler",
    "local_cluster",
    "WorkerLostError",
]

FORMAT = "lsdem.chunked"
FORMAT_VERSION = 1

#: Default chunk edge, voxels: 128^3 chunks are 4 MiB of a 16-bit scan.
DEFAULT_CHUNKS = 128

#: Largest edge of the zarr chunks inside a block (the block is then a zarr shard).
_INNER = 64


def _chunk_shape(chunks, shape) -> tuple[int, int, int]:
    """Chunk shape (cz, cy, cx) from an int or 3 ints, clipped to the volume shape."""
    c = _three(chunks)
    if any(v < 1 for v in c):
        raise SegmentationError(f"chunks must be positive; got {chunks!r}")
    return tuple(min(v, int(n)) for v, n in zip(c, shape))


def _three(value) -> list[int]:
    """Three ints (z, y, x) from an int or a sequence of 3."""
    v = np.atleast_1d(np.asarray(value)).astype(np.int64).reshape(-1)
    if v.size == 1:
        v = np.repeat(v, 3)
    if v.size != 3:
        raise SegmentationError(f"expected one value or 3 (z, y, x); got {value!r}")
    return [int(x) for x in v]


def _jsonable(value):
    """`value` with numpy scalars and arrays turned into plain Python (for zarr attributes)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def create(store, shape, dtype, chunks, *, kind: str, spacing=1.0, origin=(0.0, 0.0, 0.0), units="m", provenance=None):
    """Create an empty chunked store (``complete`` false) and return it (a ``zarr.Array``).

    Parameters
    ----------
    store : str or Path
        Directory of the zarr array; replaced if it exists.
    shape : 3 ints
    dtype : numpy dtype
    chunks : int or 3 ints
        Chunk edge(s), voxels.
    kind : str
        ``"grey"``, ``"labels"``, or the name of a working array.
    spacing, origin : float or 3 floats
        Voxel size and position of voxel (0, 0, 0), (z, y, x), in `units`.
    provenance : dict, optional
        JSON-able description of where the data came from.
    """
    import zarr

    shape = tuple(int(n) for n in shape)
    attrs = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "kind": kind,
        "axis_order": "(z, y, x)",
        "spacing": np.broadcast_to(np.asarray(spacing, dtype=np.float64), (3,)).tolist(),
        "origin": np.broadcast_to(np.asarray(origin, dtype=np.float64), (3,)).tolist(),
        "units": str(units),
        "provenance": _jsonable(provenance or {}),
        "complete": False,
    }
    block = _chunk_shape(chunks, shape)
    inner = _inner_chunks(block)
    array = zarr.create_array(
        store=str(store),
        shape=shape,
        chunks=inner,
        shards=None if inner == block else block,
        dtype=np.dtype(dtype),
        fill_value=0,
        overwrite=True,
        attributes=attrs,
    )
    return array


def _inner_chunks(block) -> tuple[int, int, int]:
    """Chunks within a block (zarr shard) of more than 64 voxels a side: halved while even and
    above 64, so that reading a grain's crop or a halo decodes little beyond it."""
    out = []
    for c in block:
        while c > _INNER and c % 2 == 0:
            c //= 2
        out.append(int(c))
    return tuple(out)


def _blocks_of(array) -> tuple[int, int, int]:
    """The block shape of a zarr array: its shards when sharded, else its chunks."""
    shards = getattr(array, "shards", None)
    return tuple(int(n) for n in (shards or array.chunks))


def mark_complete(array, **extra) -> None:
    """Record that every chunk of `array` (a ``zarr.Array`` from :func:`create`) is written: the
    ``complete`` attribute, set last (with any `extra` attributes just before it)."""
    if extra:
        array.attrs.update(_jsonable(extra))
    array.attrs["complete"] = True


#: Arrays opened in this process, by (path, mode, modification time of the metadata): opening
#: costs milliseconds, and a task opens its inputs once per chunk.
_OPENED: dict = {}


def _open_zarr(store, mode: str = "r", *, require_complete: bool = True):
    import zarr

    path = Path(store)
    try:
        stamp = (path / "zarr.json").stat().st_mtime_ns
    except OSError:
        raise ScanFormatError(f"chunked store {path} does not exist or has no zarr metadata") from None
    key = (str(path.resolve()), mode, stamp)
    array = _OPENED.get(key)
    if array is None:
        try:
            array = zarr.open_array(str(path), mode=mode)
        except Exception as exc:  # zarr raises several kinds on a damaged store
            raise ScanFormatError(f"chunked store {path} cannot be opened as a zarr array: {exc}") from exc
        if len(_OPENED) > 64:
            _OPENED.clear()
        _OPENED[key] = array
    attrs = array.attrs.asdict() if hasattr(array.attrs, "asdict") else dict(array.attrs)
    if attrs.get("format") != FORMAT:
        raise ScanFormatError(f"chunked store {path} is not an {FORMAT} store (format {attrs.get('format')!r})")
    if int(attrs.get("format_version", 0)) > FORMAT_VERSION:
        raise ScanFormatError(
            f"chunked store {path} has format_version {attrs.get('format_version')}; this reads up to {FORMAT_VERSION}"
        )
    if require_complete and attrs.get("complete") is not True:
        raise ScanFormatError(
            f"chunked store {path} is incomplete: its write was interrupted (no 'complete' attribute)"
        )
    if array.ndim != 3:
        raise ScanFormatError(f"chunked store {path} must be 3-D (z, y, x); got shape {array.shape}")
    return array


def store_attrs(store) -> dict:
    """Attributes of a complete chunked store (see the module notes), with ``spacing`` and
    ``origin`` as float64 arrays (3,), ``shape`` and ``chunks``."""
    array = _open_zarr(store)
    attrs = dict(array.attrs)
    attrs["spacing"] = np.asarray(attrs["spacing"], dtype=np.float64)
    attrs["origin"] = np.asarray(attrs["origin"], dtype=np.float64)
    attrs["shape"] = tuple(int(n) for n in array.shape)
    attrs["chunks"] = _blocks_of(array)
    attrs["dtype"] = str(array.dtype)
    return attrs


def open_chunked(store):
    """A dask array of a complete chunked store, one dask chunk per zarr chunk.

    Parameters
    ----------
    store : str or Path
        A store written by :func:`to_zarr` or by the block-wise steps.

    Returns
    -------
    dask.array.Array, shape (nz, ny, nx)

    Raises
    ------
    ScanFormatError
        When the store does not exist, is not a chunked store, or its write was interrupted.
    """
    import dask.array as da

    array = _open_zarr(store)
    return da.from_zarr(array, chunks=_blocks_of(array))


def _as_source(volume_or_path, spacing):
    """(data, spacing, origin, units, source) of what :func:`to_zarr` is given."""
    if isinstance(volume_or_path, (str, Path)):
        path = Path(volume_or_path)
        if path.is_dir() and (path / "zarr.json").exists():
            attrs = store_attrs(path)
            source = attrs["provenance"].get("source") or str(path)
            return open_chunked(path), attrs["spacing"], attrs["origin"], attrs["units"], source
        from .io import read_volume

        volume_or_path = read_volume(path, spacing)
        spacing = None
    if isinstance(volume_or_path, Volume):
        vol = volume_or_path
        sp = vol.spacing if spacing is None else spacing
        return vol.data, sp, vol.origin, vol.units, str(vol.meta.get("source", ""))
    data = volume_or_path
    if not hasattr(data, "shape") or not hasattr(data, "dtype"):
        data = np.asarray(data)
    return data, 1.0 if spacing is None else spacing, (0.0, 0.0, 0.0), "m", ""


def to_zarr(volume_or_path, store, chunks=DEFAULT_CHUNKS, *, spacing=None, kind: str = "grey", provenance=None) -> str:
    """Write a scan as a chunked zarr store.

    Parameters
    ----------
    volume_or_path : Volume, ndarray, dask array, str or Path
        The scan (z, y, x): a Volume (its spacing, origin and source are kept), an array
        (memory-mapped arrays are read one row of chunks at a time), a dask array, a scan file
        (read with :func:`imaging.read_volume`, memory-mapped where the format allows) or an
        existing chunked store (rechunked).
    store : str or Path
        Directory of the zarr array to write; replaced if it exists.
    chunks : int or 3 ints
        Chunk edge(s), voxels (default 128).
    spacing : float or 3 floats, optional
        Voxel size (z, y, x); default the Volume's or file's, else 1.
    kind : str
        ``"grey"`` for a scan (default), ``"labels"`` for a label volume.
    provenance : dict, optional
        Extra JSON-able provenance, merged into the stored one.

    Returns
    -------
    str
        The store path.

    Raises
    ------
    ScanFormatError
        When the data are not 3-D or empty.
    """
    data, sp, origin, units, source = _as_source(volume_or_path, spacing)
    if len(data.shape) != 3 or 0 in data.shape:
        raise ScanFormatError(f"a chunked store needs a non-empty 3-D (z, y, x) volume; got shape {data.shape}")
    prov = {"source": source, "dtype": str(np.dtype(data.dtype)), "written_by": "imaging.chunked.to_zarr"}
    prov.update(provenance or {})
    array = create(
        store, data.shape, data.dtype, chunks, kind=kind, spacing=sp, origin=origin, units=units, provenance=prov
    )
    if hasattr(data, "dask"):  # a dask array: dask writes it chunk by chunk
        import dask.array as da

        da.store(data.rechunk(_blocks_of(array)), array, lock=False)
    else:
        cz, cy, _ = _blocks_of(array)
        for z0 in range(0, data.shape[0], cz):
            for y0 in range(0, data.shape[1], cy):
                box = (slice(z0, z0 + cz), slice(y0, y0 + cy), slice(None))
                array[box] = np.asarray(data[box])
    mark_complete(array)
    return str(store)


# ---------------------------------------------------------------------------------------------
# The block grid


@dataclass(frozen=True)
class Box:
    """A chunk and the box read around it.

    Attributes
    ----------
    index : (int, int, int)
        Block index (z, y, x) in the chunk grid.
    chunk : tuple of 3 slices
        The chunk, global voxel indices.
    outer : tuple of 3 slices
        Chunk plus halo, clipped to the scan, global voxel indices.
    inner : tuple of 3 slices
        The chunk within the outer box (box-relative indices).
    internal : ndarray of bool, shape (3, 2)
        ``internal[axis, side]``: whether the outer box's low (side 0) or high (side 1) face along
        `axis` lies inside the scan (then data beyond it were not read).
    """

    index: tuple
    chunk: tuple
    outer: tuple
    inner: tuple
    internal: np.ndarray

    @property
    def shape(self) -> tuple[int, int, int]:
        """Shape of the outer box."""
        return tuple(s.stop - s.start for s in self.outer)

    @property
    def offset(self) -> np.ndarray:
        """Global index of the outer box's voxel (0, 0, 0), int64 (3,)."""
        return np.array([s.start for s in self.outer], dtype=np.int64)


@dataclass(frozen=True)
class BlockGrid:
    """The chunk grid of a volume.

    Parameters
    ----------
    shape : 3 ints
        Volume shape (nz, ny, nx).
    chunks : 3 ints
        Chunk shape.
    """

    shape: tuple
    chunks: tuple

    @property
    def grid(self) -> tuple[int, int, int]:
        """Number of chunks along each axis."""
        return tuple(-(-int(n) // int(c)) for n, c in zip(self.shape, self.chunks))

    def indices(self) -> Iterator[tuple[int, int, int]]:
        """Block indices in raster order."""
        return itertools.product(*(range(g) for g in self.grid))

    def chunk(self, index) -> tuple:
        """Slices of one chunk (global indices)."""
        return tuple(slice(i * c, min((i + 1) * c, n)) for i, c, n in zip(index, self.chunks, self.shape))

    def box(self, index, halo) -> Box:
        """The chunk `index` with `halo` voxels (an int or 3 ints) around it, clipped to the volume."""
        halo = _three(halo)
        chunk = self.chunk(index)
        outer, inner = [], []
        internal = np.zeros((3, 2), dtype=bool)
        for axis, (s, hw, n) in enumerate(zip(chunk, halo, self.shape)):
            lo, hi = max(s.start - int(hw), 0), min(s.stop + int(hw), int(n))
            outer.append(slice(lo, hi))
            inner.append(slice(s.start - lo, s.stop - lo))
            internal[axis] = (lo > 0, hi < n)
        return Box(tuple(index), chunk, tuple(outer), tuple(inner), internal)

    def neighbour(self, index, axis: int, step: int = 1):
        """Index of the neighbouring block along `axis` (None beyond the grid)."""
        j = list(index)
        j[axis] += step
        return tuple(j) if 0 <= j[axis] < self.grid[axis] else None


# ---------------------------------------------------------------------------------------------
# Running tasks


class WorkerLostError(LsdemError, RuntimeError):
    """The ``dask.distributed`` cluster lost the worker(s) running a task more often than its
    scheduler allows (``distributed.scheduler.allowed-failures``), or lost the connection to its
    scheduler. The blocks finished before are kept: a run of the same call resumes from them."""


def local_cluster(n_workers: int | None = None, processes: bool = True):
    """A ``dask.distributed.LocalCluster`` of `n_workers` workers of one thread each: processes
    on the loopback interface, or threads of this process (in-process transport); its HTTP server
    on any free port (dask's default port may be held by another cluster on the machine: a
    warning, and a bound socket left behind)."""
    from distributed import LocalCluster

    where = {"host": "127.0.0.1"} if processes else {}
    return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=processes, dashboard_address=":0", **where)


@contextmanager
def scheduler(client=None, *, n_workers: int | None = None):
    """The ``dask.distributed`` client to run on, or None for dask's threads.

    Parameters
    ----------
    client : None, "local", str or distributed.Client
        None: dask's threaded scheduler. ``"local"``: a ``LocalCluster`` of worker processes for
        the duration of the block (`n_workers`, one thread each; default one per core). Another
        string: the address of a running scheduler (``"tcp://host:8786"``), connected to and
        disconnected from. A ``distributed.Client``: used as is (not closed).
    """
    if client is None or not isinstance(client, str):
        yield client
        return
    from distributed import Client

    if client == "local":
        with local_cluster(n_workers) as cluster, Client(cluster) as c:
            yield c
    else:
        with Client(client) as c:
            yield c


def compute(tasks, client=None, *, n_workers: int | None = None) -> list:
    """Results of dask delayed `tasks`, in order: on dask's threads (`n_workers` of them,
    default one per core; 1 runs them in this thread) when `client` is None, else on the
    ``distributed.Client``."""
    import dask

    tasks = list(tasks)
    if not tasks:
        return []
    if client is None and n_workers == 1:
        return list(dask.compute(*tasks, scheduler="sync"))
    if client is None:
        return list(dask.compute(*tasks, scheduler="threads", num_workers=n_workers))
    from distributed import KilledWorker
    from distributed.comm import CommClosedError

    try:
        return list(client.compute(tasks, sync=True))
    except KilledWorker as exc:
        worker = getattr(exc.last_worker, "address", exc.last_worker)
        n = exc.allowed_failures + 1
        raise WorkerLostError(
            f"dask task {exc.task!r} failed: {n} worker{'s' if n > 1 else ''} died running it, the last {worker} "
            f"(distributed.scheduler.allowed-failures is {exc.allowed_failures}); the work done is kept: run again "
            "to resume"
        ) from None
    except CommClosedError as exc:
        raise WorkerLostError(
            f"the connection to the dask scheduler {client.scheduler.address} closed while tasks ran ({exc}); the "
            "work done is kept: run again to resume"
        ) from None


def shared(value):
    """`value` as one dask delayed object, so that many tasks share one copy of it (a table, an
    array) instead of each carrying its own in the task graph."""
    import dask

    return dask.delayed(value, pure=True, traverse=False)


def dumps(value) -> str:
    """JSON text of `value` with numpy values made plain (for attributes and reports)."""
    return json.dumps(_jsonable(value))
