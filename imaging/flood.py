"""Low-memory kernels of the classical segmentation, on integer grey levels.

The whole-volume steps of :func:`imaging.segment` in a few bytes per voxel, where scikit-image
works in float64 with several index arrays per voxel:

- :func:`quantise`: a non-negative float field (the smoothed distance transform, voxel units)
  to uint16 levels of a power-of-two quantum, 0 outside the grain mask and at least 1 inside it;
- :func:`h_maxima`: the h-maxima of integer levels by morphological reconstruction by dilation
  (iterated raster and anti-raster scans, 26-neighbourhood, no queue), the same set as
  ``skimage.morphology.h_maxima`` on the same integers;
- :func:`h_maxima_markers`: those h-maxima as watershed seeds, one label per maximum, where
  maxima of equal level joined above their depth `h` are one maximum (with integer levels such
  ties are common; scikit-image would seed each, and the grain they share would be cut);
- :func:`watershed`: marker-controlled flooding from the highest level down within the voxels of
  level > 0 (6-neighbourhood), a bucket queue that is first in, first out within a level and
  labels a voxel when it is queued, as ``skimage.segmentation.watershed`` does on the inverted
  levels (markers are queued in raster order);
- :func:`label_sizes`, :func:`apply_table`, :func:`clear_where`: voxel counts per label and
  in-place relabelling, without the int64 copy that ``np.bincount`` and fancy indexing make.

Each public function validates and allocates, then calls a ``@numba.njit`` kernel that allocates
nothing, so tracemalloc sees every array.
"""

from __future__ import annotations

import numba
import numpy as np
from scipy import ndimage

from .errors import SegmentationError

__all__ = [
    "quantum_for",
    "quantise",
    "h_maxima",
    "h_maxima_markers",
    "h_maxima_seeds",
    "reconstruct",
    "watershed",
    "label_sizes",
    "apply_table",
    "clear_where",
]

_MAX_LEVEL = 65535


# ---------------------------------------------------------------------------------------------
# Kernels


@numba.njit(cache=True)
def _quantise_kernel(field, mask, inv_q, out):
    for i in range(field.size):
        if mask[i]:
            v = np.rint(field[i] * inv_q)
            out[i] = 1 if v < 1.0 else (_MAX_LEVEL if v > _MAX_LEVEL else np.uint16(v))
        else:
            out[i] = 0


@numba.njit(cache=True)
def _shift_down(levels, h, out):
    for i in range(levels.size):
        v = levels[i]
        out[i] = v - h if v > h else 0


@numba.njit(cache=True)
def _reconstruct_scan(rec, mask, forward):
    """One raster (forward) or anti-raster scan of reconstruction by dilation, 26-neighbourhood:
    rec[p] = min(max(rec over p and its 13 already visited neighbours), mask[p]). In place;
    returns whether anything changed."""
    nz, ny, nx = rec.shape
    s = 1 if forward else -1
    changed = False
    for kz in range(nz):
        z = kz if forward else nz - 1 - kz
        for ky in range(ny):
            y = ky if forward else ny - 1 - ky
            for kx in range(nx):
                x = kx if forward else nx - 1 - kx
                top = mask[z, y, x]
                v = rec[z, y, x]
                if v >= top:
                    continue  # already at its ceiling
                best = v
                # the 13 neighbours before (z, y, x) in scan order: previous plane, row, column
                zp = z - s
                if 0 <= zp < nz:
                    for dy in (-1, 0, 1):
                        yy = y + dy
                        if yy < 0 or yy >= ny:
                            continue
                        for dx in (-1, 0, 1):
                            xx = x + dx
                            if 0 <= xx < nx and rec[zp, yy, xx] > best:
                                best = rec[zp, yy, xx]
                yp = y - s
                if 0 <= yp < ny:
                    for dx in (-1, 0, 1):
                        xx = x + dx
                        if 0 <= xx < nx and rec[z, yp, xx] > best:
                            best = rec[z, yp, xx]
                xp = x - s
                if 0 <= xp < nx and rec[z, y, xp] > best:
                    best = rec[z, y, xp]
                if best > top:
                    best = top
                if best > v:
                    rec[z, y, x] = best
                    changed = True
    return changed


@numba.njit(cache=True)
def _reconstruct(rec, mask):
    """Reconstruction by dilation of `rec` (the seed, <= mask) under `mask`, in place: scans in
    alternating directions until one changes nothing. Returns the number of scans.

    A scan leaves every voxel consistent with the neighbours it visits before it, so after the
    first scan one that changes nothing proves the other direction consistent too: stable."""
    n = 0
    forward = True
    while True:
        n += 1
        if not _reconstruct_scan(rec, mask, forward) and n > 1:
            return n
        forward = not forward


@numba.njit(cache=True)
def _residue_at_least(levels, rec, h, out):
    for i in range(levels.size):
        out[i] = (levels[i] - rec[i]) >= h


@numba.njit(cache=True)
def _spread_scan(labels, rec, levels, forward):
    """One scan of label spreading over plateaus of `rec` (26-neighbourhood, 13 visited
    neighbours per voxel): a voxel takes the smallest label among itself and its labelled
    neighbours of equal `rec`. In place; returns whether anything changed."""
    nz, ny, nx = rec.shape
    s = 1 if forward else -1
    changed = False
    for kz in range(nz):
        z = kz if forward else nz - 1 - kz
        for ky in range(ny):
            y = ky if forward else ny - 1 - ky
            for kx in range(nx):
                x = kx if forward else nx - 1 - kx
                if levels[z, y, x] == 0:
                    continue
                r = rec[z, y, x]
                own = labels[z, y, x]
                best = own
                zp = z - s
                if 0 <= zp < nz:
                    for dy in (-1, 0, 1):
                        yy = y + dy
                        if yy < 0 or yy >= ny:
                            continue
                        for dx in (-1, 0, 1):
                            xx = x + dx
                            if 0 <= xx < nx:
                                m = labels[zp, yy, xx]
                                if m != 0 and (best == 0 or m < best) and rec[zp, yy, xx] == r:
                                    best = m
                yp = y - s
                if 0 <= yp < ny:
                    for dx in (-1, 0, 1):
                        xx = x + dx
                        if 0 <= xx < nx:
                            m = labels[z, yp, xx]
                            if m != 0 and (best == 0 or m < best) and rec[z, yp, xx] == r:
                                best = m
                xp = x - s
                if 0 <= xp < nx:
                    m = labels[z, y, xp]
                    if m != 0 and (best == 0 or m < best) and rec[z, y, xp] == r:
                        best = m
                if best != own:
                    labels[z, y, x] = best
                    changed = True
    return changed


@numba.njit(cache=True)
def _spread(labels, rec, levels):
    """Spread labels over the plateaus of `rec` until stable (as :func:`_reconstruct`); returns
    the number of scans."""
    n = 0
    forward = True
    while True:
        n += 1
        if not _spread_scan(labels, rec, levels, forward) and n > 1:
            return n
        forward = not forward


@numba.njit(cache=True)
def _keep_where(labels, keep):
    for i in range(labels.size):
        if not keep[i]:
            labels[i] = 0


@numba.njit(cache=True)
def _watershed_kernel(levels, labels, shape, nxt, head, tail):
    """Flood `labels` (flat, markers > 0) over the flat `levels` > 0, highest level first."""
    nz, ny, nx = shape
    plane = ny * nx
    top = -1
    for i in range(levels.size):  # markers, in raster order
        if labels[i] != 0:
            lv = levels[i]
            nxt[i] = -1
            if head[lv] < 0:
                head[lv] = i
            else:
                nxt[tail[lv]] = i
            tail[lv] = i
            if lv > top:
                top = lv
    cur = top
    while cur >= 0:
        i = head[cur]
        if i < 0:
            cur -= 1
            continue
        head[cur] = nxt[i]
        lab = labels[i]
        z = i // plane
        r = i - z * plane
        y = r // nx
        x = r - y * nx
        for k in range(6):  # -z, -y, -x, +x, +y, +z
            if k == 0:
                if z == 0:
                    continue
                j = i - plane
            elif k == 1:
                if y == 0:
                    continue
                j = i - nx
            elif k == 2:
                if x == 0:
                    continue
                j = i - 1
            elif k == 3:
                if x == nx - 1:
                    continue
                j = i + 1
            elif k == 4:
                if y == ny - 1:
                    continue
                j = i + nx
            else:
                if z == nz - 1:
                    continue
                j = i + plane
            lv = levels[j]
            if lv == 0 or labels[j] != 0:
                continue
            labels[j] = lab
            nxt[j] = -1
            if head[lv] < 0:
                head[lv] = j
            else:
                nxt[tail[lv]] = j
            tail[lv] = j
            if lv > cur:
                cur = lv  # a higher neighbour is flooded next, as a priority queue would


@numba.njit(cache=True)
def _count_kernel(labels, counts):
    for i in range(labels.size):
        counts[labels[i]] += 1


@numba.njit(cache=True)
def _table_kernel(labels, table):
    for i in range(labels.size):
        labels[i] = table[labels[i]]


@numba.njit(cache=True)
def _clear_kernel(mask, labels, table, value):
    for i in range(labels.size):
        if table[labels[i]]:
            mask[i] = value


# ---------------------------------------------------------------------------------------------
# Wrappers


def _flat(a: np.ndarray, name: str) -> np.ndarray:
    if not a.flags.c_contiguous:
        raise SegmentationError(f"{name} must be C-contiguous")
    return a.reshape(-1)


def quantum_for(max_value: float, finest: float = 1.0 / 256.0) -> float:
    """Power-of-two quantum (voxels) that represents values up to `max_value` in uint16 levels:
    `finest` (1/256 voxel) unless the range needs a coarser one. Powers of two keep h in whole
    levels for the usual h of 1 voxel."""
    q = float(finest)
    while max_value / q > _MAX_LEVEL - 1:
        q *= 2.0
    return q


def quantise(field: np.ndarray, mask: np.ndarray, quantum: float) -> np.ndarray:
    """uint16 levels ``max(1, rint(field / quantum))`` on `mask`, 0 elsewhere.

    Parameters
    ----------
    field : ndarray of float32, shape (nz, ny, nx)
        Non-negative values (voxel units), at most 65535 quanta.
    mask : ndarray of bool, same shape
    quantum : float
        Level step, same unit as `field`; the rounding error is at most ``quantum / 2``.

    Returns
    -------
    ndarray of uint16, same shape
    """
    if field.shape != mask.shape:
        raise SegmentationError(f"field shape {field.shape} differs from the mask's {mask.shape}")
    out = np.empty(field.shape, dtype=np.uint16)
    _quantise_kernel(_flat(field, "field"), _flat(mask, "mask"), 1.0 / float(quantum), out.reshape(-1))
    return out


def _tops(levels: np.ndarray, h: int):
    """h-maxima voxels (bool) and the reconstruction of ``levels - h`` under `levels` (uint16),
    or None for both when no maximum rises `h` above anything (skimage's convention)."""
    if h < 1:
        raise SegmentationError(f"h must be at least 1 level; got {h}")
    if levels.size == 0 or h > int(levels.max()) - int(levels.min()):
        return None, None
    return _tops_of(levels, h)


def _tops_of(levels: np.ndarray, h: int):
    """:func:`_tops` without the test of the range (for crops of a larger volume, whose own range
    may be below `h`)."""
    rec = np.empty_like(levels)
    _shift_down(levels.reshape(-1), np.uint16(h), rec.reshape(-1))
    _reconstruct(rec, levels)
    tops = np.empty(levels.shape, dtype=bool)
    _residue_at_least(levels.reshape(-1), rec.reshape(-1), np.uint16(h), tops.reshape(-1))
    return tops, rec


def reconstruct(seed: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Reconstruction by dilation (26-neighbourhood) of `seed` under `mask`, in place.

    Parameters
    ----------
    seed : ndarray of uint16, shape (nz, ny, nx), C-contiguous
        The seed, at most `mask` everywhere; replaced by the reconstruction.
    mask : ndarray of uint16, same shape

    Returns
    -------
    ndarray
        `seed`, reconstructed.
    """
    _reconstruct(seed, mask)
    return seed


def _seeds_of_tops(tops: np.ndarray, rec: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """The seeds of :func:`h_maxima_markers` before they are numbered 1..n: the 26-connected
    groups of `tops`, joined where they share a plateau of `rec`, each with the smallest of its
    groups' ``ndimage.label`` ids (uint32, 0 off the tops)."""
    seeds = np.zeros(levels.shape, dtype=np.uint32)
    ndimage.label(tops, structure=np.ones((3, 3, 3)), output=seeds)
    _spread(seeds, rec, levels)  # labels of the tops over their plateau of R: the smallest wins
    _keep_where(seeds.reshape(-1), tops.reshape(-1))
    return seeds


def h_maxima_seeds(levels: np.ndarray, h: int):
    """The h-maxima of `levels` as seeds, whatever the range of `levels` (a crop of a volume).

    Parameters
    ----------
    levels : ndarray of uint16, shape (nz, ny, nx), C-contiguous
    h : int
        Depth in levels, >= 1.

    Returns
    -------
    seeds : ndarray of uint32
        As :func:`h_maxima_markers` gives them before numbering them 1..n (ids not consecutive).
    tops : ndarray of bool
        The h-maxima voxels.
    rec : ndarray of uint16
        The reconstruction of ``levels - h`` under `levels`.
    """
    if h < 1:
        raise SegmentationError(f"h must be at least 1 level; got {h}")
    tops, rec = _tops_of(levels, int(h))
    return _seeds_of_tops(tops, rec, levels), tops, rec


def h_maxima(levels: np.ndarray, h: int) -> np.ndarray:
    """Voxels of the maxima of `levels` that rise at least `h` above the saddle joining them to a
    higher maximum (and the global maxima), as ``skimage.morphology.h_maxima(levels, h)``.

    Parameters
    ----------
    levels : ndarray of uint16, shape (nz, ny, nx)
    h : int
        Height in levels, >= 1.

    Returns
    -------
    ndarray of bool, same shape
        True on the h-maxima (26-connected plateaus).
    """
    levels = np.ascontiguousarray(levels, dtype=np.uint16)
    tops, _ = _tops(levels, int(h))
    return np.zeros(levels.shape, dtype=bool) if tops is None else tops


def h_maxima_markers(levels: np.ndarray, h: int) -> tuple[np.ndarray, int]:
    """Watershed seeds at the h-maxima of integer levels.

    The voxels are those of :func:`h_maxima`; they are grouped into one seed per plateau of the
    reconstruction ``R`` of ``levels - h`` under `levels` (the part of a maximum that lies within
    `h` of its top). Distinct maxima differ in height or are separated by a saddle deeper than
    `h`, so on data without ties every 26-connected h-maximum is its own seed, as with
    ``ndimage.label(skimage.morphology.h_maxima(levels, h))``; maxima of equal level joined above
    their depth `h` are one seed (one label on several voxel groups).

    Parameters
    ----------
    levels : ndarray of uint16, shape (nz, ny, nx)
    h : int
        Depth in levels, >= 1.

    Returns
    -------
    markers : ndarray of uint32, same shape
        Seeds 1..n, 0 elsewhere.
    n : int
    """
    levels = np.ascontiguousarray(levels, dtype=np.uint16)
    tops, rec = _tops(levels, int(h))
    if tops is None:
        return np.zeros(levels.shape, dtype=np.uint32), 0
    markers = _seeds_of_tops(tops, rec, levels)
    del rec, tops
    present = label_sizes(markers) > 0
    present[0] = False
    table = np.zeros(present.size, dtype=np.uint32)
    n = int(present.sum())
    table[present] = np.arange(1, n + 1, dtype=np.uint32)
    apply_table(markers, table)
    return markers, n


def watershed(levels: np.ndarray, markers: np.ndarray) -> np.ndarray:
    """Marker-controlled watershed of integer levels, flooding from the highest level down.

    Parameters
    ----------
    levels : ndarray of uint16, shape (nz, ny, nx)
        Flood priority (high first); voxels of level 0 are not flooded.
    markers : ndarray of uint32, same shape
        Seeds (> 0). Flooded **in place** and returned: every voxel of level > 0 connected
        (6-neighbourhood, through level > 0) to a seed gets the label of the seed that reaches it
        first; others keep 0.

    Returns
    -------
    ndarray of uint32
        `markers`, flooded.
    """
    if levels.dtype != np.uint16 or markers.dtype != np.uint32:
        raise SegmentationError(
            f"watershed needs uint16 levels and uint32 markers; got {levels.dtype}, {markers.dtype}"
        )
    if levels.shape != markers.shape or levels.ndim != 3:
        raise SegmentationError(f"levels {levels.shape} and markers {markers.shape} must be one 3-D shape")
    index = np.int32 if levels.size < 2**31 else np.int64
    nxt = np.empty(levels.size, dtype=index)  # FIFO links: each voxel is queued at most once
    head = np.full(_MAX_LEVEL + 1, -1, dtype=np.int64)
    tail = np.full(_MAX_LEVEL + 1, -1, dtype=np.int64)
    _watershed_kernel(_flat(levels, "levels"), _flat(markers, "markers"), levels.shape, nxt, head, tail)
    return markers


def label_sizes(labels: np.ndarray, n: int | None = None) -> np.ndarray:
    """Voxel count (int64, length max + 1 or `n` + 1) of every label of a uint32 label volume."""
    flat = _flat(labels, "labels")
    top = int(flat.max()) if n is None else int(n)
    counts = np.zeros(top + 1, dtype=np.int64)
    _count_kernel(flat, counts)
    return counts


def apply_table(labels: np.ndarray, table: np.ndarray) -> np.ndarray:
    """``labels[...] = table[labels]`` in place (uint32 labels, table of length > max label)."""
    _table_kernel(_flat(labels, "labels"), np.asarray(table, dtype=labels.dtype))
    return labels


def clear_where(mask: np.ndarray, labels: np.ndarray, table: np.ndarray, value: bool = False) -> np.ndarray:
    """``mask[table[labels]] = value`` in place (bool mask, integer labels, bool table)."""
    _clear_kernel(_flat(mask, "mask"), _flat(labels, "labels"), np.asarray(table, dtype=bool), bool(value))
    return mask
