"""Block-wise classical segmentation of a chunked scan, equal to :func:`imaging.segment`'s classical
path on scans that fit in memory.

:func:`segment_chunked` runs the steps of the classical path (see :mod:`imaging.segment`) one
chunk at a time: every task reads its chunk plus a *halo* from a zarr store
(:mod:`imaging.chunked`), computes on that box with the same functions and kernels as the
in-memory path, writes its chunk and returns a small summary; global quantities (the threshold,
the distance quantum, the markers' ids, the tables of the repairs) are reduced from the summaries.
The result is written as a chunked label store. Each step and the halo that makes it exact:

=====================  ===========================================================================
step                   halo rule
=====================  ===========================================================================
smoothing (`smooth`)   the Gaussian's radius, ``int(4 smooth / spacing + 0.5)`` voxels per axis:
                       exact by construction (a box face at the scan face is the scan face).
threshold              none: global. The in-memory path thresholds a strided sample of the
                       (smoothed) grey values, every k-th voxel in raster order with
                       ``k = N // 2e6`` (all when N <= 2e6); each chunk contributes exactly the
                       voxels of that sample, so Otsu, ISO-50 and multi-Otsu see the same values.
specks and holes       ``min_size + hole_size`` voxels: a speck of at most `min_size` voxels (face
                       connected) lies within ``min_size - 1`` steps of each of its voxels, and a
                       region that reaches the box edge from a voxel ``d`` steps inside has at least
                       ``d + 1`` voxels, so every region judged small inside the chunk is whole;
                       the holes, filled after the specks are removed, add ``hole_size``.
distance transform     `halo` plus the radius of its smoothing, ``int(4 / spacing + 0.5)`` (4 for
                       cubic voxels). *Checked*: every voxel within that radius of the chunk must
                       lie nearer the pore space (by its distance in the box) than the edge of the
                       box; then its nearest pore voxel is in the box and the distance is exact.
                       Otherwise :class:`SegmentationError` says which halo suffices: the halo must
                       exceed the largest grain's inscribed radius (+ 1).
quantisation           none: the quantum follows from the global maximum of the distance.
markers (h-maxima)     `halo`. *Checked*: a top voxel ``t`` of level ``L`` depends on the
                       26-connected component of levels ``>= max(L - h, 1)`` around it (the top's
                       test, its reconstruction value and the plateau that groups tops into one
                       seed all lie in it); for every seed meeting the chunk that component must
                       not reach the edge of the box, else :class:`SegmentationError`. A seed is
                       then whole in every box that sees it, and is identified globally by the
                       raster index of its first voxel, which is also the order of the in-memory
                       marker ids.
watershed              `halo`: every grain meeting the chunk must have its marker in the box.
                       *Verified*: the labels each box gives on the voxel planes on both sides of
                       every chunk face are compared with those of the neighbouring box (by hash);
                       a difference raises :class:`SegmentationError` (``check_faces``). This is
                       the one step without a proof of exactness: the flood breaks ties of equal
                       level first in, first out, and the queue order of a box can in principle
                       differ from the whole scan's where a grain of the halo is cut by the box
                       edge and floods otherwise; no phantom tried shows it (docs/large_scans.md).
absorb, merge, split   none: global tables (voxel counts, face counts of every label pair,
                       bounding boxes, border contact) are summed from the chunks, and each merge
                       test (groove of a pair) and split attempt (one region) runs on the crop of
                       its bounding box, read from the stores, in the in-memory order.
=====================  ===========================================================================

Memory per worker is that of one box, ``(c + 2 H)^3`` voxels for chunk edge ``c`` and the
step's halo ``H``, at about 22 bytes per voxel in the watershed step (17 in the marker step; 6 in
the speck and hole step, over its own halo), plus the crop of one grain pair or region in the
repairs; the scheduler holds tables of a few numbers per grain (docs/large_scans.md).

With a classifier, a first step classifies each chunk (its box reaches the features' halo,
``classifier.config.halo``: exact by construction, as the feature bank's blocks) into a store of
classes: pore, grain, grain core. The grey values are mapped to the classifier's range by the
percentiles of the same strided sample as the threshold's, which is what the in-memory classifier
reads too. The distance step then takes the distance of the cores and the levels of the grains,
the marker step the h-maxima on the cores, with the same halo rules and checks; the repairs are
the merge only, as in memory.

The probability-map path, a region of interest (`mask`) and the preprocessing functions are not
block-wise (yet).
"""

from __future__ import annotations

import hashlib
import os
import pickle
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import edt
import numpy as np
from scipy import ndimage

from . import flood
from .chunked import BlockGrid, _open_zarr, compute, create, mark_complete, scheduler, shared, store_attrs, to_zarr
from .errors import ScanFormatError, SegmentationError
from .segment import (
    MAX_ENTROPY,
    Segmentation,
    above,
    absorb_table,
    classical_options,
    classifier_confident,
    classifier_entropy,
    classifier_options,
    clean_mask,
    depth_in_levels,
    final_ids,
    groove,
    merge_candidates,
    merge_round,
    path_reason,
    sample_step,
    solidity,
    split_region,
    threshold_value,
)

__all__ = ["ChunkedSegmentation", "segment_chunked", "DEFAULT_HALO"]

#: Default halo, voxels: grains up to about 30 voxels in inscribed radius and 30 voxels from
#: their marker to their farthest voxel.
DEFAULT_HALO = 32

#: Working stores, in the work folder.
_WORK = ("scan", "smooth", "mask", "classes", "levels", "markers", "watershed")

#: Rounds of the fragment merge, as the in-memory classical path.
_MERGE_ROUNDS = 4


@dataclass(frozen=True, eq=False)
class ChunkedSegmentation:
    """Result of :func:`segment_chunked`.

    Attributes
    ----------
    store : str
        The chunked label store (uint32, 0 = background, 1..n = grains).
    path_used : str
        ``"classical"``.
    reason : str
    border_flags : ndarray of bool, shape (n + 1,)
        As :attr:`imaging.segment.Segmentation.border_flags`.
    info : dict
        As the in-memory ``Segmentation.info``, plus ``chunked`` (chunks, halos, work store).
    """

    store: str
    path_used: str
    reason: str
    border_flags: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def labels(self):
        """The labels as a dask array (:func:`imaging.chunked.open_chunked`)."""
        from .chunked import open_chunked

        return open_chunked(self.store)

    @property
    def n_grains(self) -> int:
        """Number of grains (highest label)."""
        return int(self.border_flags.size - 1)

    @property
    def cut_ids(self) -> np.ndarray:
        """Ids (uint32) of the grains cut by the volume border."""
        return np.flatnonzero(self.border_flags).astype(np.uint32)

    @classmethod
    def from_store(cls, store) -> ChunkedSegmentation:
        """The result that :func:`segment_chunked` wrote to a (complete) label store."""
        attrs = store_attrs(store)
        record = attrs.get("segmentation")
        if record is None:
            raise ScanFormatError(f"chunked store {store} holds no segmentation record")
        flags = np.zeros(int(record["info"]["n_grains"]) + 1, dtype=bool)
        flags[np.asarray(attrs.get("cut_ids", []), dtype=np.int64)] = True
        return cls(str(store), record["path_used"], record["reason"], flags, record["info"])

    def to_segmentation(self) -> Segmentation:
        """The same result with the labels read into memory (for scans that fit)."""
        labels = np.asarray(_open_zarr(self.store)[...], dtype=np.uint32)
        return Segmentation(labels, self.path_used, self.reason, self.border_flags.copy(), dict(self.info))


# ---------------------------------------------------------------------------------------------
# Helpers


def _radius(sigma) -> np.ndarray:
    """Per-axis radius (voxels) of ``ndimage.gaussian_filter`` with the default truncate of 4."""
    return np.array([int(4.0 * float(s) + 0.5) for s in np.broadcast_to(sigma, (3,))], dtype=np.int64)


def _open(store, mode="r"):
    return _open_zarr(store, mode, require_complete=mode == "r")


def _read(store, box):
    return np.ascontiguousarray(_open(store)[box])


def _digest(plane: np.ndarray) -> str:
    return hashlib.blake2b(np.ascontiguousarray(plane).tobytes(), digest_size=16).hexdigest()


def _plane(a: np.ndarray, axis: int, index: int) -> np.ndarray:
    return np.take(a, index, axis=axis)


def _flat_index(chunk, shape) -> np.ndarray:
    """Raster (flat) index, int64, of every voxel of a chunk of a volume of `shape`."""
    z, y, x = (np.arange(s.start, s.stop, dtype=np.int64) for s in chunk)
    ny, nx = int(shape[1]), int(shape[2])
    return (z[:, None, None] * ny + y[None, :, None]) * nx + x[None, None, :]


def _pairs(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Codes ``a << 32 | b`` (a < b) of the voxel faces between aligned label arrays `x`, `y`
    (different, both non-zero), one per face."""
    m = (x != y) & (x > 0) & (y > 0)
    a, b = x[m].astype(np.uint64), y[m].astype(np.uint64)
    return (np.minimum(a, b) << np.uint64(32)) | np.maximum(a, b)


# ---------------------------------------------------------------------------------------------
# Tasks: one per chunk, top-level functions (they travel to distributed workers)


def _prepare_task(scan, smoothed, grid, index, sigma, k):
    """Statistics of the chunk, its smoothed grey values (written to `smoothed` when `sigma`
    is given) and its share of the threshold's sample."""
    box = grid.box(index, _radius(sigma) if sigma is not None else 0)
    data = _read(scan, box.outer)
    raw = data[box.inner]
    out = {"min": float(raw.min()), "max": float(raw.max()), "nonfinite": 0}
    if raw.dtype.kind == "f":
        out["nonfinite"] = int(np.count_nonzero(~np.isfinite(raw)))
    if sigma is not None:
        grey = ndimage.gaussian_filter(np.asarray(data, dtype=np.float32), sigma=sigma)[box.inner]
        _open(smoothed, "r+")[box.chunk] = grey
    else:
        grey = raw
    out["grey_min"], out["grey_max"] = float(grey.min()), float(grey.max())
    out["sample"] = grey.ravel() if k == 1 else grey[_flat_index(box.chunk, grid.shape) % k == 0]
    return out


def _mask_task(grey, mask, grid, index, halo, t, min_size, hole_size):
    """Grain mask of the chunk: grey > t, specks and holes removed as in the whole scan."""
    box = grid.box(index, halo)
    binary = above(_read(grey, box.outer), t)
    n_above = int(np.count_nonzero(binary[box.inner]))
    clean_mask(binary, min_size, hole_size)
    inner = binary[box.inner]
    _open(mask, "r+")[box.chunk] = inner
    return n_above, int(np.count_nonzero(inner))


def _classify_task(scan, classes, grid, index, halo, classifier, intensity_range):
    """Classes of the chunk from the classifier's probabilities, as the in-memory classifier path
    reads them: 0 pore (background most likely), 1 grain, 2 grain core (interior more likely than
    boundary); written to `classes`. Returns the chunk's summed class entropy and counts."""
    box = grid.box(index, halo)
    data = _read(scan, box.outer)
    # beyond the scan's faces the features see its reflection, as on the whole scan
    pad = [(halo - i.start, halo - (n - i.stop)) for i, n in zip(box.inner, data.shape)]
    piece = np.pad(np.asarray(data, dtype=np.float32), pad, mode="symmetric")
    p = classifier.predict_proba_padded(piece, halo, intensity_range)
    background, interior, boundary = p
    grain = ~((background >= interior) & (background >= boundary))
    core = grain & (interior > boundary)
    _open(classes, "r+")[box.chunk] = grain.view(np.uint8) + core.view(np.uint8)
    return {
        "entropy": classifier_entropy(p) * grain.size,
        "grain": int(np.count_nonzero(grain)),
        "core": int(np.count_nonzero(core)),
    }


def _reach(box, region, spacing) -> np.ndarray:
    """Physical distance (units of the smallest spacing) from each voxel of `region` (slices of
    the box) to the nearest box face that lies inside the scan; inf where there is none."""
    rho = np.full(tuple(s.stop - s.start for s in region), np.inf, dtype=np.float32)
    for axis in range(3):
        i = np.arange(region[axis].start, region[axis].stop, dtype=np.float64)
        n = box.shape[axis]
        d = np.full(i.shape, np.inf)
        if box.internal[axis, 0]:
            d = np.minimum(d, i)
        if box.internal[axis, 1]:
            d = np.minimum(d, n - 1 - i)
        shape = [1, 1, 1]
        shape[axis] = -1
        # float32 rounds the reach down by at most an ulp: the check errs on the safe side
        reach = np.maximum(np.nextafter((d * spacing[axis]).astype(np.float32), np.float32(0)), 0)
        rho = np.minimum(rho, reach.reshape(shape))
    return rho


def _distance_task(mask, levels, grid, index, halo, radius, spacing, quantum, classes=False):
    """Smoothed distance transform of the chunk, after checking that the box holds the nearest
    pore voxel of every voxel the smoothing reads, as levels of `quantum` (written) and its
    maximum (returned). With `classes`, `mask` holds the classes of :func:`_classify_task`: the
    distance is that of the cores, kept on them, and the levels cover the grains (level 1 outside
    the cores), as the in-memory classifier path."""
    box = grid.box(index, np.asarray(halo) + radius)
    binary = _read(mask, box.outer)
    if classes:
        grain = np.ascontiguousarray(binary[box.inner] >= 1)
        binary = binary == 2
    d = edt.edt(binary, anisotropy=tuple(float(s) for s in spacing), black_border=False, parallel=1)
    region = tuple(
        slice(max(s.start - int(r), 0), min(s.stop + int(r), n)) for s, r, n in zip(box.inner, radius, box.shape)
    )
    if box.internal.any():
        local = d[region]
        bad = local > _reach(box, region, spacing)
        if bad.any():
            worst = float(np.max(np.where(bad, local, 0.0)))
            where = np.unravel_index(int(np.argmax(np.where(bad, local, -1.0))), local.shape)
            at = tuple(int(w + s.start + o) for w, s, o in zip(where, region, box.offset))
            return {"error": (index, at, worst)}
    ndimage.gaussian_filter(d, sigma=1.0 / np.asarray(spacing), output=d)
    inner = np.ascontiguousarray(d[box.inner])
    if classes:
        inner *= binary[box.inner]
    top = float(inner.max())
    if flood.quantum_for(top) > quantum:
        return {"max": top}  # the levels need a coarser quantum: the driver runs the step again
    lv = flood.quantise(inner, grain if classes else np.ascontiguousarray(binary[box.inner]), quantum)
    _open(levels, "r+")[box.chunk] = lv
    return {"max": top, "levels": (int(lv.min()), int(lv.max()))}


def _markers_task(levels, markers, grid, index, halo, h_levels, classes=None):
    """Seeds of the h-maxima meeting the chunk, each as 1 + the raster index of its first voxel,
    after checking that the component deciding each of them lies inside the box. With `classes`
    (the store of :func:`_classify_task`), the h-maxima of the levels on the grain cores only."""
    box = grid.box(index, halo)
    lv = _read(levels, box.outer)
    if classes is not None:
        lv = np.where(_read(classes, box.outer) == 2, lv, 0).astype(np.uint16)
    seeds, tops, rec = flood.h_maxima_seeds(lv, h_levels)
    inner = seeds[box.inner]
    ids = np.unique(inner)
    ids = ids[ids > 0]
    out = np.zeros(inner.shape, dtype=np.uint64)
    if ids.size == 0:
        _open(markers, "r+")[box.chunk] = out
        return {"keys": np.zeros(0, dtype=np.uint64)}
    if box.internal.any():
        # reach[v]: the highest level at which v connects (26-neighbourhood) to a box face inside
        # the scan; a seed whose component of levels >= max(rec, 1) reaches a face is uncertain
        reach = np.zeros_like(lv)
        for axis in range(3):
            for side, at in ((0, 0), (1, lv.shape[axis] - 1)):
                if box.internal[axis, side]:
                    sl = [slice(None)] * 3
                    sl[axis] = at
                    reach[tuple(sl)] = lv[tuple(sl)]
        flood.reconstruct(reach, lv)
        mine = np.zeros(int(seeds.max()) + 1, dtype=bool)
        mine[ids] = True
        bad = mine[seeds] & tops & (reach >= np.maximum(rec, 1))
        if bad.any():
            at = tuple(int(v) for v in np.argwhere(bad)[0] + box.offset)
            return {"error": (index, at)}
    del rec, tops
    z, y, x = np.nonzero(seeds)
    lab = seeds[z, y, x]
    o = box.offset
    ny, nx = grid.shape[1], grid.shape[2]
    flat = ((z.astype(np.int64) + o[0]) * ny + (y + o[1])) * nx + (x + o[2])
    first = np.full(int(lab.max()) + 1, np.iinfo(np.int64).max, dtype=np.int64)
    np.minimum.at(first, lab, flat)
    table = np.zeros(first.size, dtype=np.uint64)
    table[ids] = first[ids].astype(np.uint64) + np.uint64(1)
    out = table[inner]
    _open(markers, "r+")[box.chunk] = out
    return {"keys": table[ids] - np.uint64(1)}


def _watershed_task(levels, markers, labels, grid, index, halo, keys):
    """Watershed of the box from the global markers in it; the chunk's labels (marker ids) and
    the tables of the repairs."""
    box = grid.box(index, halo)
    lv = _read(levels, box.outer)
    seeds = np.zeros(lv.shape, dtype=np.uint32)
    source = _open(markers)
    step = int(source.chunks[0])
    for z0 in range(0, lv.shape[0], step):  # the uint64 keys a slab at a time, as marker ids
        z = slice(box.outer[0].start + z0, min(box.outer[0].start + z0 + step, box.outer[0].stop))
        mk = np.asarray(source[(z,) + box.outer[1:]])
        nz = mk != 0
        seeds[z0 : z0 + mk.shape[0]][nz] = (np.searchsorted(keys, mk[nz] - np.uint64(1)) + 1).astype(np.uint32)
    del mk, nz
    flood.watershed(lv, seeds)
    del lv
    lab = np.ascontiguousarray(seeds[box.inner])
    _open(labels, "r+")[box.chunk] = lab
    faces = {}
    codes = [_pairs(lab[tuple(_shift(a, 0))], lab[tuple(_shift(a, 1))]) for a in range(3)]
    for axis in range(3):
        for side in (0, 1):
            if (box.chunk[axis].start == 0) if side == 0 else (box.chunk[axis].stop == grid.shape[axis]):
                continue  # no neighbouring chunk on this side
            edge = 0 if side == 0 else lab.shape[axis] - 1
            beyond = box.inner[axis].start - 1 if side == 0 else box.inner[axis].stop
            outside = _plane(seeds, axis, beyond)[_across(box, axis)]
            faces[(axis, side)] = (_digest(_plane(lab, axis, edge)), _digest(outside))
            if side == 1:
                codes.append(_pairs(_plane(lab, axis, edge), outside))
    codes = np.concatenate(codes)
    pair_codes, pair_counts = np.unique(codes, return_counts=True)
    ids, local, counts = np.unique(lab, return_inverse=True, return_counts=True)
    local = local.reshape(lab.shape)
    if ids[0] != 0:
        local = local + 1
        ids = np.concatenate([[0], ids]).astype(ids.dtype)
        counts = np.concatenate([[0], counts])
    objects = ndimage.find_objects(local)
    start = np.array([s.start for s in box.chunk], dtype=np.int64)
    lo = np.array([[s.start for s in o] for o in objects], dtype=np.int64).reshape(-1, 3) + start
    hi = np.array([[s.stop for s in o] for o in objects], dtype=np.int64).reshape(-1, 3) + start
    border = []
    for axis in range(3):
        if box.chunk[axis].start == 0:
            border.append(np.unique(_plane(lab, axis, 0)))
        if box.chunk[axis].stop == grid.shape[axis]:
            border.append(np.unique(_plane(lab, axis, lab.shape[axis] - 1)))
    return {
        "faces": faces,
        "ids": ids,
        "counts": counts,
        "lo": lo,
        "hi": hi,
        "pair_codes": pair_codes,
        "pair_counts": pair_counts,
        "border": np.unique(np.concatenate(border)) if border else np.zeros(0, dtype=np.uint32),
    }


def _shift(axis, side):
    sl = [slice(None)] * 3
    sl[axis] = slice(None, -1) if side == 0 else slice(1, None)
    return sl


def _across(box, axis):
    """Slices (2-D) of the chunk's extent across `axis`, within the outer box."""
    return tuple(s for a, s in enumerate(box.inner) if a != axis)


def _groove_task(labels, box, members_a, members_b, spacing):
    sub = _read(labels, box)
    return groove(np.isin(sub, members_a), np.isin(sub, members_b), spacing)


def _split_task(labels, levels, box, members, quantum, spacing, max_solidity, h, min_size, min_groove, shape):
    """One region of :func:`imaging.segment.split_nonconvex`: None when it is convex enough,
    else (pieces or None, border flags of the remainder and of every piece)."""
    region = np.isin(_read(labels, box), members)
    if solidity(region, spacing) >= max_solidity:
        return None
    lv = np.where(region, _read(levels, box), 0).astype(np.uint16)
    pieces, n = split_region(lv, quantum, spacing, h, min_size, min_groove)
    if pieces is None:
        return None, 0, None
    part = np.where(region, np.maximum(pieces, 1), 0)
    return pieces, n, _touches_border(part, box, shape, n)


def _touches_border(part, box, shape, n) -> np.ndarray:
    """flags[k]: whether value k of `part` (a crop at `box` of a volume of `shape`) lies on a face
    of the volume."""
    flags = np.zeros(n + 1, dtype=bool)
    for axis in range(3):
        if box[axis].start == 0:
            flags[np.unique(_plane(part, axis, 0))] = True
        if box[axis].stop == shape[axis]:
            flags[np.unique(_plane(part, axis, part.shape[axis] - 1))] = True
    flags[0] = False
    return flags


def _finish_task(labels, out, grid, index, table, splits):
    """Final ids of the chunk: `table` (marker id -> final id), then the split pieces."""
    chunk = grid.chunk(index)
    lab = table[_read(labels, chunk)]
    for box, pieces, ids in splits:
        inter = tuple(slice(max(c.start, b.start), min(c.stop, b.stop)) for c, b in zip(chunk, box))
        if any(s.start >= s.stop for s in inter):
            continue
        p = pieces[tuple(slice(s.start - b.start, s.stop - b.start) for s, b in zip(inter, box))]
        sub = lab[tuple(slice(s.start - c.start, s.stop - c.start) for s, c in zip(inter, chunk))]
        np.copyto(sub, ids[np.maximum(p.astype(np.int64) - 2, 0)], where=p >= 2)
    _open(out, "r+")[chunk] = lab
    return int(lab.max())


# ---------------------------------------------------------------------------------------------
# Tables of the repairs


@dataclass
class _Tables:
    """Per-marker-id tables summed over the chunks: voxel counts, bounding boxes, border contact
    and the face counts of every pair of touching ids."""

    sizes: np.ndarray  # (n + 1,) int64, index 0 = background
    lo: np.ndarray  # (n + 1, 3) int64
    hi: np.ndarray  # (n + 1, 3) int64
    border: np.ndarray  # (n + 1,) bool
    a: np.ndarray  # pairs a < b, int64
    b: np.ndarray
    area: np.ndarray  # int64

    def current(self, table: np.ndarray):
        """The tables of the labels ``table[marker id]``: sizes (max + 1,), pairs (a, b, area)
        sorted as ``imaging.segment._adjacency`` gives them, and boxes (lo, hi)."""
        top = int(table.max())
        sizes = np.bincount(table, weights=self.sizes, minlength=top + 1).astype(np.int64)
        ta, tb = table[self.a], table[self.b]
        keep = (ta != tb) & (ta > 0) & (tb > 0)
        ca, cb = np.minimum(ta[keep], tb[keep]), np.maximum(ta[keep], tb[keep])
        code = ca * (top + 1) + cb
        pairs, inverse = np.unique(code, return_inverse=True)
        area = np.bincount(inverse, weights=self.area[keep], minlength=pairs.size).astype(np.int64)
        lo = np.full((top + 1, 3), np.iinfo(np.int64).max, dtype=np.int64)
        hi = np.full((top + 1, 3), -1, dtype=np.int64)
        present = self.sizes > 0
        present[0] = False
        np.minimum.at(lo, table[present], self.lo[present])
        np.maximum.at(hi, table[present], self.hi[present])
        return sizes, (pairs // (top + 1), pairs % (top + 1), area), (lo, hi)


def _box_of(lo, hi, ids) -> tuple:
    """Union bounding box (slices) of several ids."""
    ids = list(ids)
    return tuple(slice(int(lo[ids, k].min()), int(hi[ids, k].max())) for k in range(3))


# ---------------------------------------------------------------------------------------------
# The driver


def _input_store(scan, work: Path, chunks):
    """Path of a complete chunked grey store for `scan` (written into `work` unless it is one,
    or unless an earlier run wrote it there from the same data) and the identity of its data."""
    if isinstance(scan, (str, Path)) and Path(scan).is_dir() and (Path(scan) / "zarr.json").exists():
        store_attrs(scan)  # complete and of our format, or ScanFormatError
        path = Path(scan)
        return str(scan), f"store {path.resolve()} {(path / 'zarr.json').stat().st_mtime_ns}"
    if isinstance(scan, (str, Path)):
        st = Path(scan).stat() if Path(scan).exists() else None
        identity = f"file {Path(scan).resolve()} {st.st_size if st else 0} {st.st_mtime_ns if st else 0}"
    else:
        data = scan.data if hasattr(scan, "data") and hasattr(scan, "spacing") else scan
        digest = hashlib.blake2b(digest_size=16)
        digest.update(str((np.shape(data), str(np.asarray(data).dtype))).encode())
        digest.update(np.ascontiguousarray(data).tobytes())
        if hasattr(scan, "spacing"):
            digest.update(np.asarray(scan.spacing, dtype=np.float64).tobytes())
        identity = f"data {digest.hexdigest()}"
    identity += f" chunks {chunks!r}"
    store = work / "scan"
    try:
        if store_attrs(store)["provenance"].get("identity") == identity:
            return str(store), identity
    except ScanFormatError:
        pass
    return to_zarr(scan, store, chunks if chunks is not None else 128, provenance={"identity": identity}), identity


def _key(*parts) -> str:
    """A short digest of the inputs of a step (the data and the options it depends on)."""
    return hashlib.blake2b(repr(parts).encode(), digest_size=8).hexdigest()


def _marked(func, mark, *args):
    """`func(*args)` (a block task, which writes its block), then its summary saved at `mark`
    (after the block's data: a mark means the block is on disk). Errors are not marked."""
    result = func(*args)
    if not (isinstance(result, dict) and "error" in result):
        mark = Path(mark)
        tmp = mark.with_name(f".{mark.name}.tmp")
        with open(tmp, "wb") as fh:
            pickle.dump(result, fh, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, mark)
    return result


class _Resume:
    """The blocks done by earlier runs: one summary file per block and step under
    ``<work>/done/<step>-<key>/``, the key a digest of the step's inputs."""

    def __init__(self, work: Path):
        self.root = work / "done"
        self.resumed = 0
        self.computed = 0

    def store(self, path, key, shape, dtype, chunks, **kw):
        """The working store of a step: reused when an earlier run made it for the same key, else
        created afresh (and the step's marks dropped)."""
        try:
            array = _open_zarr(path, "r+", require_complete=False)
            if array.attrs.get("run_key") == key:
                return array
        except ScanFormatError:
            pass
        array = create(path, shape, dtype, chunks, **kw)
        array.attrs["run_key"] = key
        for folder in self.root.glob(f"*-{key}"):
            shutil.rmtree(folder, ignore_errors=True)
        return array

    def run(self, run, step, key, func, blocks, args_of):
        """Results of ``func(*args_of(block))`` for every block, those marked done read back."""
        folder = self.root / f"{step}-{key}"
        folder.mkdir(parents=True, exist_ok=True)
        results, todo = {}, []
        for b in blocks:
            mark = folder / ("_".join(map(str, b)) + ".pkl")
            if mark.exists():
                with open(mark, "rb") as fh:
                    results[b] = pickle.load(fh)
                self.resumed += 1
            else:
                todo.append((b, mark))
        for (b, _), r in zip(todo, run([task(_marked)(func, str(m), *args_of(b)) for b, m in todo])):
            results[b] = r
        self.computed += len(todo)
        return [results[b] for b in blocks]


def task(func):
    """`func` as a dask delayed function (each call a new task)."""
    import dask

    return dask.delayed(func, pure=False)


def _errors(results):
    return [r["error"] for r in results if isinstance(r, dict) and "error" in r]


def segment_chunked(
    scan,
    out,
    *,
    halo: int = DEFAULT_HALO,
    threshold="iso50",
    smooth: float = 0.0,
    h: float = 1.0,
    min_size: int = 30,
    hole_size: int = 30,
    merge: bool = True,
    interface_ratio: float = 0.5,
    max_groove: float = 0.15,
    split: bool = True,
    split_solidity: float = 0.9,
    remove_border: bool = False,
    chunks=None,
    client=None,
    n_workers: int | None = None,
    work=None,
    keep_work: bool = False,
    check_faces: bool = True,
    on_step=None,
    classifier=None,
    max_entropy: float = MAX_ENTROPY,
) -> ChunkedSegmentation:
    """Segment a chunked scan block by block, as the classical path of :func:`imaging.segment`.

    Parameters
    ----------
    scan : str or Path, Volume, ndarray or dask array
        A chunked grey store (:func:`imaging.chunked.to_zarr`), or anything ``to_zarr`` takes
        (written into the work store first, in chunks of `chunks`).
    out : str or Path
        The chunked label store to write (uint32, replaced if it exists); its ``complete``
        attribute is written last.
    halo : int
        Voxels read around each chunk by the distance, marker and watershed steps (the other
        steps' halos follow from their parameters; see the module notes). It must exceed the
        largest grain's inscribed radius and its extent from its marker; a halo too small for
        the distance or the markers is reported with :class:`SegmentationError`.
    threshold, smooth, h, min_size, hole_size, merge, interface_ratio, max_groove, split, split_solidity, remove_border
        As :func:`imaging.segment`.
    chunks : int or 3 ints, optional
        Chunk edge(s) when `scan` is not yet a store (default 128); a store keeps its own.
    client : None, "local", str or distributed.Client
        Where the tasks run: dask's threads (None), a ``LocalCluster`` for this call
        (``"local"``, `n_workers` processes), a scheduler address, or a client
        (:func:`imaging.chunked.scheduler`). Workers must see the stores' file system.
    n_workers : int, optional
        Threads (or processes of ``"local"``); default one per core.
    work : str or Path, optional
        Folder of the working stores (mask, levels, markers, watershed); default
        ``<out>.work`` beside `out`. Removed at the end unless `keep_work`.
    check_faces : bool
        Compare the watershed labels of neighbouring boxes on both sides of every chunk face and
        raise on a difference (default). False skips the check (for measuring the difference).
    on_step : callable, optional
        ``on_step(name)`` after each step: "prepare", "classify" (with a classifier),
        "threshold" (on the classical path), "distance", "markers", "watershed", "repairs",
        "finish".
    classifier : object, optional
        A voxel classifier (:class:`ml.classifier.VoxelClassifier`: ``config.halo``,
        ``intensity_range``, ``predict_proba_padded``, ``fingerprint``). Each chunk is classified
        with the features' own halo (read around the chunk, so no voxel is classified twice),
        and its classes stored; where the classifier is confident on the whole scan (mean class
        entropy at most `max_entropy`) the classifier path of :func:`imaging.segment` follows
        block by block (cores, their distance, markers, watershed within the grains, merge), the
        classical path otherwise. The labels equal the in-memory path's either way.
    max_entropy : float
        As :func:`imaging.segment`.

    Returns
    -------
    ChunkedSegmentation

    Raises
    ------
    SegmentationError
        As :func:`imaging.segment` (empty, constant or non-finite scan, no grain, no pore), and
        when the halo is too small for the distance transform, the markers or the watershed.
    ScanFormatError
        When `scan` is an incomplete or foreign store.
    imaging.chunked.WorkerLostError
        When a ``dask.distributed`` task lost more workers than its scheduler allows (or the
        scheduler was lost); the label store stays incomplete and a rerun resumes from the blocks
        done. A lost worker within the allowance is replaced, its task run again.
    """
    step = on_step if on_step is not None else (lambda name: None)
    if min_size < 0 or hole_size < 0 or h <= 0:
        raise SegmentationError(f"min_size and hole_size must be >= 0 and h > 0; got {min_size}, {hole_size}, {h}")
    if int(halo) < 1:
        raise SegmentationError(f"halo must be at least 1 voxel; got {halo!r}")
    halo = int(halo)
    if isinstance(threshold, str) and threshold.lower() not in ("iso50", "otsu", "multiotsu"):
        raise SegmentationError(f"unknown threshold method {threshold!r}; use iso50, otsu, multiotsu or a number")
    out = Path(out)
    work = Path(work) if work is not None else out.with_name(out.name + ".work")
    work.mkdir(parents=True, exist_ok=True)
    # a run that fails keeps its work folder: a rerun resumes from the blocks it finished
    result = _segment(
        scan, out, work, halo, threshold, smooth, h, min_size, hole_size, merge, interface_ratio, max_groove,
        split, split_solidity, remove_border, chunks, client, n_workers, check_faces, step, classifier, max_entropy,
    )  # fmt: skip
    if not keep_work:
        for name in (*_WORK, "done"):  # only what this function wrote
            shutil.rmtree(work / name, ignore_errors=True)
        if not any(work.iterdir()):
            work.rmdir()
    return result


def _segment(
    scan, out, work, halo, threshold, smooth, h, min_size, hole_size, merge, interface_ratio, max_groove,
    split, split_solidity, remove_border, chunks, client, n_workers, check_faces, step, classifier, max_entropy,
):  # fmt: skip
    src, identity = _input_store(scan, work, chunks)
    resume = _Resume(work)
    attrs = store_attrs(src)
    shape, chunk_shape = attrs["shape"], attrs["chunks"]
    if np.dtype(attrs["dtype"]).kind not in "uif":
        raise SegmentationError(f"volume ({src}) must hold numbers; got dtype {attrs['dtype']}")
    spacing = attrs["spacing"] / attrs["spacing"].min()
    grid = BlockGrid(shape, chunk_shape)
    blocks = list(grid.indices())
    n_voxels = int(np.prod(shape))
    k = sample_step(n_voxels)
    sigma = smooth / spacing if smooth > 0 else None
    geometry = {"spacing": attrs["spacing"], "origin": attrs["origin"], "units": attrs["units"]}

    def finish(path):
        mark_complete(_open(path, "r+"))

    paths = {name: str(work / name) for name in _WORK}
    # the key of each step: a digest of the data and of the options it depends on
    keys = {"prepare": _key(identity, chunk_shape, smooth)}
    keys["threshold"] = _key(keys["prepare"], threshold, min_size, hole_size)
    keys["distance"] = _key(keys["threshold"], halo)
    keys["markers"] = _key(keys["distance"], h)
    keys["finish"] = _key(keys["markers"], merge, interface_ratio, max_groove, split, split_solidity, remove_border)
    if classifier is not None:
        if smooth > 0:
            raise SegmentationError("smooth applies to the classical path's grey values; not with a classifier")
        keys["classify"] = _key(keys["prepare"], classifier.fingerprint())
        keys["finish"] = _key(keys["finish"], keys["classify"], max_entropy)
    # the result store first, incomplete: a run that stops early leaves no stale labels behind
    result_array = resume.store(
        out, keys["finish"], shape, np.uint32, chunk_shape, kind="labels", **geometry,
        provenance={"source": attrs["provenance"].get("source", ""), "scan_store": src,
                    "written_by": "imaging.chunked_segment.segment_chunked"},
    )  # fmt: skip
    result_array.attrs["complete"] = False
    with scheduler(client, n_workers=n_workers) as c:

        def run(tasks):
            return compute(tasks, c, n_workers=n_workers)

        # 1. statistics, smoothing, the threshold's sample
        if sigma is not None:
            resume.store(paths["smooth"], keys["prepare"], shape, np.float32, chunk_shape, kind="smooth", **geometry)
        res = resume.run(
            run, "prepare", keys["prepare"], _prepare_task, blocks, lambda b: (src, paths["smooth"], grid, b, sigma, k)
        )
        where = f" ({attrs['provenance'].get('source') or src})"
        n_bad = sum(r["nonfinite"] for r in res)
        if n_bad:
            raise SegmentationError(f"volume{where} holds {n_bad} NaN or infinite voxels")
        lo, hi = min(r["min"] for r in res), max(r["max"] for r in res)
        if lo == hi:
            raise SegmentationError(f"volume{where} is constant (every voxel {lo}); nothing to segment")
        grey = src
        if sigma is not None:
            finish(paths["smooth"])
            grey = paths["smooth"]
        t = threshold_value(np.concatenate([r["sample"] for r in res]), threshold)
        if classifier is not None:  # the grey values the classifier maps to 0 and 1, from the same sample
            value_range = classifier.intensity_range(np.concatenate([r["sample"] for r in res]))
        grey_min, grey_max = min(r["grey_min"] for r in res), max(r["grey_max"] for r in res)
        del res
        step("prepare")

        # 2. the classifier's classes, if it is confident on the whole scan, or the grain mask
        entropy = None
        if classifier is not None:
            feature_halo = int(classifier.config.halo)
            resume.store(paths["classes"], keys["classify"], shape, np.uint8, chunk_shape, kind="classes", **geometry)
            shared_classifier = shared(classifier)
            res = resume.run(
                run, "classify", keys["classify"], _classify_task, blocks,
                lambda b: (src, paths["classes"], grid, b, feature_halo, shared_classifier, value_range),
            )  # fmt: skip
            finish(paths["classes"])
            entropy = sum(r["entropy"] for r in res) / n_voxels
            step("classify")
        use_classes = entropy is not None and classifier_confident(entropy, max_entropy)
        if use_classes:
            n_grain, n_core = sum(r["grain"] for r in res), sum(r["core"] for r in res)
            if n_grain == 0:
                raise SegmentationError("no grain found: the classifier gives background as most likely everywhere")
            if n_grain == n_voxels:
                raise SegmentationError("every voxel is grain according to the classifier; no pore space")
            if n_core == 0:
                raise SegmentationError(
                    "no grain found: no voxel where the classifier finds interior more likely than boundary"
                )
            keys["distance"] = _key(keys["classify"], halo)
            keys["markers"] = _key(keys["distance"], h)
            distance_source = paths["classes"]
        else:
            # 2. grain mask: threshold, specks, holes
            clean_halo = int(min_size) + int(hole_size)
            resume.store(paths["mask"], keys["threshold"], shape, bool, chunk_shape, kind="mask", **geometry)
            res = resume.run(
                run, "threshold", keys["threshold"], _mask_task, blocks,
                lambda b: (grey, paths["mask"], grid, b, clean_halo, t, min_size, hole_size),
            )  # fmt: skip
            n_above = sum(r[0] for r in res)
            if n_above == 0:
                raise SegmentationError(f"no grain found: no voxel above the threshold {t:g} (max {grey_max:g})")
            if n_above == n_voxels:
                raise SegmentationError(
                    f"every voxel is grain: all above the threshold {t:g} (min {grey_min:g}); no pore space"
                )
            if sum(r[1] for r in res) == 0:
                raise SegmentationError(
                    f"no grain found: every region above the threshold {t:g} has at most {min_size} voxels"
                )
            finish(paths["mask"])
            step("threshold")

            distance_source = paths["mask"]

        # 3. distance transform, smoothed, checked, as levels of the finest quantum (of a coarser one,
        # in a second pass, where a grain is more than 256 voxels thick)
        radius = _radius(1.0 / spacing)
        resume.store(paths["levels"], keys["distance"], shape, np.uint16, chunk_shape, kind="levels", **geometry)
        quantum = flood.quantum_for(0.0)
        for _ in range(2):
            res = resume.run(
                run, f"distance{quantum:g}", keys["distance"], _distance_task, blocks,
                lambda b, q=quantum: (distance_source, paths["levels"], grid, b, halo, radius, spacing, q, use_classes),
            )  # fmt: skip
            bad = _errors(res)
            if bad:
                index, at, worst = max(bad, key=lambda e: e[2])
                need = "a larger halo" if not np.isfinite(worst) else f"halo >= {int(np.ceil(worst)) + 1}"
                raise SegmentationError(
                    f"halo of {halo} voxels is too small for the distance transform: voxel {at} (chunk {index}) lies "
                    f"{worst:.1f} voxels from the pore space seen in its box, farther than the box edge; use {need}"
                )
            needed = flood.quantum_for(max(r["max"] for r in res))
            if needed == quantum:
                break
            quantum = needed
        finish(paths["levels"])
        level_min = min(r["levels"][0] for r in res)
        level_max = max(r["levels"][1] for r in res)
        info: dict[str, Any] = (
            {"distance_quantum": quantum} if use_classes else {"threshold": t, "distance_quantum": quantum}
        )
        step("distance")

        # 4. markers: the h-maxima, each identified by its first voxel
        h_levels = depth_in_levels(h, quantum)
        if h_levels > level_max - level_min:
            raise SegmentationError("no grain left after removing the grains cut by the border")
        resume.store(paths["markers"], keys["markers"], shape, np.uint64, chunk_shape, kind="markers", **geometry)
        res = resume.run(
            run, "markers", keys["markers"], _markers_task, blocks,
            lambda b: (paths["levels"], paths["markers"], grid, b, halo, h_levels, paths["classes"] if use_classes else None),
        )  # fmt: skip
        bad = _errors(res)
        if bad:
            index, at = bad[0]
            raise SegmentationError(
                f"halo of {halo} voxels is too small for the markers: the top of a grain's distance transform at voxel "
                f"{at} (chunk {index}) reaches the edge of its box (a flat or elongated grain); use a larger halo"
            )
        finish(paths["markers"])
        marker_keys = np.unique(np.concatenate([r["keys"] for r in res]))
        n = int(marker_keys.size)
        info["n_markers"] = n
        step("markers")

        # 5. watershed from the global markers, the face check, the tables
        resume.store(paths["watershed"], keys["markers"], shape, np.uint32, chunk_shape, kind="watershed", **geometry)
        shared_keys = shared(marker_keys)
        res = resume.run(
            run, "watershed", keys["markers"], _watershed_task, blocks,
            lambda b: (paths["levels"], paths["markers"], paths["watershed"], grid, b, halo, shared_keys),
        )  # fmt: skip
        finish(paths["watershed"])
        summary = dict(zip(blocks, res))
        n_faces, differ = 0, []
        for b in blocks:
            for axis in range(3):
                nb = grid.neighbour(b, axis)
                if nb is None:
                    continue
                n_faces += 1
                mine, theirs = summary[b]["faces"][(axis, 1)], summary[nb]["faces"][(axis, 0)]
                if mine[0] != theirs[1] or mine[1] != theirs[0]:
                    differ.append((b, nb))
        info["chunked_faces_differing"] = len(differ)
        if differ and check_faces:
            raise SegmentationError(
                f"halo of {halo} voxels is too small for the watershed: chunks {differ[0][0]} and {differ[0][1]} "
                f"label their shared face differently ({len(differ)} of {n_faces} faces); use a larger halo"
            )
        tables = _tables(res, n)
        del res, summary
        step("watershed")

        # 6. repairs: absorb, merge, split (global tables; per-pair and per-region crops)
        table, info["n_absorbed"] = absorb_table(tables.sizes, min_size, lambda: (tables.a, tables.b, tables.area))
        info["n_merged"] = 0
        if merge:
            table, info["n_merged"] = _merge(
                tables, table, paths["watershed"], spacing, interface_ratio, max_groove, run
            )
        info["n_split"], info["nonconvex_ids"] = 0, []
        splits = []
        sizes_cur, _, (lo_c, hi_c) = tables.current(table)
        next_id = int(table.max()) + 1
        border_cur = np.zeros(next_id, dtype=bool)
        border_cur[table[np.flatnonzero(tables.border)]] = True
        if split and not use_classes:  # the classifier path repairs by merging only, as in memory
            ids = [i for i in range(1, sizes_cur.size) if sizes_cur[i] > 2 * min_size]
            jobs = []
            for i in ids:
                box = tuple(slice(int(lo_c[i, a]), int(hi_c[i, a])) for a in range(3))
                members = np.flatnonzero(table == i)
                jobs.append(
                    task(_split_task)(
                        paths["watershed"],
                        paths["levels"],
                        box,
                        members,
                        quantum,
                        spacing,
                        split_solidity,
                        h,
                        min_size,
                        max_groove,
                        shape,
                    )  # fmt: skip
                )
            for i, r in zip(ids, run(jobs)):
                if r is None:
                    continue
                info["nonconvex_ids"].append(i)
                pieces, n_pieces, flags = r
                if pieces is None:
                    continue
                box = tuple(slice(int(lo_c[i, a]), int(hi_c[i, a])) for a in range(3))
                new = np.arange(next_id, next_id + n_pieces - 1, dtype=np.int64)
                counts = np.bincount(pieces.ravel(), minlength=n_pieces + 1)
                sizes_cur = np.concatenate([sizes_cur, counts[2:]])
                sizes_cur[i] -= int(counts[2:].sum())
                border_cur = np.concatenate([border_cur, flags[2:]])
                border_cur[i] = flags[1]
                splits.append((box, pieces, new))
                next_id += n_pieces - 1
                info["n_split"] += 1
        step("repairs")

        # 7. consecutive ids, border flags, removal of cut grains; the final store
        final, flags, removed = final_ids(sizes_cur, border_cur, remove_border)
        rank_table = final[table].astype(np.uint32)
        splits = [(box, pieces, final[new].astype(np.uint32)) for box, pieces, new in splits]
        rank_table, splits = shared(rank_table), shared(splits)
        resume.run(
            run, "finish", keys["finish"], _finish_task, blocks,
            lambda b: (paths["watershed"], str(out), grid, b, rank_table, splits),
        )  # fmt: skip
    if int(flags.size) - 1 == 0:
        raise SegmentationError("no grain left after removing the grains cut by the border")
    path, reason = path_reason(classifier, entropy, max_entropy)
    if use_classes:
        options = classifier_options(h, min_size, merge, interface_ratio, max_groove, remove_border, max_entropy)
    else:
        options = classical_options(
            threshold, smooth, h, min_size, hole_size, merge, interface_ratio, max_groove, split, split_solidity,
            remove_border,
        )  # fmt: skip
    if entropy is not None:
        info["classifier_entropy"] = entropy
    info.update(
        {
            "n_grains": int(flags.size - 1),
            "n_border": int(flags.sum()),
            "n_border_removed": removed,
            "options": options,
            "chunked": {"chunks": list(chunk_shape), "halo": halo, "clean_halo": int(min_size) + int(hole_size),
                        "distance_halo": (halo + _radius(1.0 / spacing)).tolist(), "work": str(work),
                        "faces": n_faces, "resumed_blocks": resume.resumed, "computed_blocks": resume.computed},
        }
    )  # fmt: skip
    reason += " (block-wise)"
    if use_classes:
        info["chunked"]["feature_halo"] = feature_halo
    mark_complete(
        result_array,
        segmentation={"path_used": path, "reason": reason, "info": info},
        cut_ids=np.flatnonzero(flags),
    )
    step("finish")
    return ChunkedSegmentation(str(out), path, reason, flags, info)


def _tables(res, n) -> _Tables:
    sizes = np.zeros(n + 1, dtype=np.int64)
    lo = np.full((n + 1, 3), np.iinfo(np.int64).max, dtype=np.int64)
    hi = np.full((n + 1, 3), -1, dtype=np.int64)
    border = np.zeros(n + 1, dtype=bool)
    codes, counts = [], []
    for r in res:
        np.add.at(sizes, r["ids"], r["counts"])
        ids = r["ids"][1:].astype(np.int64)
        np.minimum.at(lo, ids, r["lo"])
        np.maximum.at(hi, ids, r["hi"])
        border[r["border"]] = True
        codes.append(r["pair_codes"])
        counts.append(r["pair_counts"])
    border[0] = False
    pairs, inverse = np.unique(np.concatenate(codes), return_inverse=True)
    area = np.bincount(inverse, weights=np.concatenate(counts), minlength=pairs.size).astype(np.int64)
    a = (pairs >> np.uint64(32)).astype(np.int64)
    b = (pairs & np.uint64(0xFFFFFFFF)).astype(np.int64)
    return _Tables(sizes, lo, hi, border, a, b, area)


def _merge(tables, table, labels, spacing, interface_ratio, max_groove, run):
    """:func:`imaging.segment.merge_fragments` on the tables: the grooves of a round's candidate
    pairs are computed in parallel on their crops (`run` runs tasks), then accepted in the
    in-memory order."""
    merged = 0
    table = table.copy()
    for _ in range(_MERGE_ROUNDS):
        sizes, (a, b, area), (lo, hi) = tables.current(table)
        if a.size == 0:
            break
        candidates = merge_candidates(a, b, area, sizes, interface_ratio)
        jobs = [
            task(_groove_task)(
                labels,
                _box_of(lo, hi, (a[k], b[k])),
                np.flatnonzero(table == a[k]),
                np.flatnonzero(table == b[k]),
                spacing,
            )
            for k in candidates
        ]
        grooves = dict(zip(candidates, run(jobs)))
        merges = merge_round(a, b, candidates, grooves.__getitem__, max_groove)
        for i, j in merges:
            table[table == j] = i
        merged += len(merges)
        if not merges:
            break
    return table, merged
