"""Exact pair geometry: the minimum signed gap of two level-set particles, node-based both ways.

For particles A and B with poses ``(x, R)`` (body to world), the *minimum signed gap* is

    gap = min( min_{nodes a of A} phi_B(R_B^T (x_A + R_A a - x_B)),
               min_{nodes b of B} phi_A(R_A^T (x_B + R_B b - x_A)) )

with phi the trilinear interpolant of the grids, outside the grid box its lower-bound extension.
It is the engine's own contact loop run without its proven rejections
(:func:`lsdem.engine.records.patch_records` with ``exhaustive=True``): ``gap < 0`` exactly when
the engine's narrow phase finds a penetrating node, and then ``-gap`` is the engine's contact
depth (``E_DEPTH``, the deepest penetrating node either way). Every node is tested, so the value
is the exact minimum of the discrete field, the oracle the learned surrogate is trained on.

For a pair in contact the normal and the contact point are those of the engine's contact patch
that holds the deepest node (:mod:`lsdem.engine.records`): the mean of the partner's unit normals
(central differences of phi over one grid spacing) at the deepest node of that patch on each
side, pointing along the force on A, and the middle of the overlap at those nodes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ShapeError
from ..shapes.packed import PackedLibrary
from .records import patch_records


@dataclass(frozen=True, eq=False)
class PairGap:
    """Exact geometry of P pairs (A, B).

    Attributes
    ----------
    gap : ndarray, shape (P,)
        Minimum signed gap (m), negative when the bodies overlap.
    contact : ndarray, shape (P,), bool
        ``gap < 0``.
    overlap : ndarray, shape (P,)
        ``max(0, -gap)``: the engine's contact depth (m).
    normal : ndarray, shape (P, 3)
        Unit contact normal, world frame, along the force on A (from B towards A); NaN where
        not in contact.
    point : ndarray, shape (P, 3)
        Contact point, world frame (m); NaN where not in contact.
    """

    gap: np.ndarray
    contact: np.ndarray
    overlap: np.ndarray
    normal: np.ndarray
    point: np.ndarray


def _as(name, value, dtype, shape):
    a = np.ascontiguousarray(value, dtype=dtype)
    if a.shape != shape:
        raise ShapeError(f"pair_gap: {name} must have shape {shape}; got {a.shape}")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise ShapeError(f"pair_gap: {name} holds NaN or infinite values")
    return a


def pair_gap(packed: PackedLibrary, shape_a, pos_a, rot_a, shape_b, pos_b, rot_b) -> PairGap:
    """Exact minimum signed gap, overlap, normal and contact point of P pairs of particles.

    Parameters
    ----------
    packed : PackedLibrary
    shape_a, shape_b : array_like, shape (P,), int
        Shape ids in ``packed``.
    pos_a, pos_b : array_like, shape (P, 3)
        World positions of the centres of mass (m).
    rot_a, rot_b : array_like, shape (P, 3, 3)
        Body-to-world rotation matrices (as :meth:`lsdem.State.rotation_matrices`).

    Returns
    -------
    PairGap

    Raises
    ------
    ShapeError
        On arrays of the wrong shape, non-finite poses or shape ids outside the library.
    """
    if not isinstance(packed, PackedLibrary):
        raise ShapeError(f"pair_gap: packed must be a PackedLibrary; got {type(packed).__name__}")
    sa = np.ascontiguousarray(shape_a, dtype=np.int64).reshape(-1)
    n = sa.shape[0]
    sb = _as("shape_b", shape_b, np.int64, (n,))
    for name, s in (("shape_a", sa), ("shape_b", sb)):
        bad = np.nonzero((s < 0) | (s >= packed.n_shapes))[0]
        if len(bad):
            raise ShapeError(
                f"pair_gap: {name}[{int(bad[0])}] = {int(s[bad[0]])} is outside the library's "
                f"shape ids [0, {packed.n_shapes})"
            )
    xa = _as("pos_a", pos_a, np.float64, (n, 3))
    xb = _as("pos_b", pos_b, np.float64, (n, 3))
    ra = _as("rot_a", rot_a, np.float64, (n, 3, 3))
    rb = _as("rot_b", rot_b, np.float64, (n, 3, 3))
    # pair k is particles (2k, 2k + 1)
    records, gap = patch_records(
        packed,
        np.stack([xa, xb], axis=1).reshape(-1, 3),
        np.stack([ra, rb], axis=1).reshape(-1, 3, 3),
        np.stack([sa, sb], axis=1).reshape(-1),
        2 * np.arange(n),
        2 * np.arange(n) + 1,
        exhaustive=True,
        refinement=0,
    )
    normal = np.full((n, 3), np.nan)
    point = np.full((n, 3), np.nan)
    order = np.lexsort((-records["depth"], records["pair"]))  # deepest patch of each pair first
    pair = records["pair"][order]
    first = order[np.r_[True, pair[1:] != pair[:-1]]] if len(pair) else order
    normal[records["pair"][first]] = records["normal"][first]
    point[records["pair"][first]] = records["point"][first]
    contact = gap < 0.0
    return PairGap(gap=gap, contact=contact, overlap=np.maximum(-gap, 0.0), normal=normal, point=point)
