"""A bank of voxel features for pixel classification, in the spirit of ilastik.

Per scale sigma (in voxels): Gaussian smoothing, Laplacian of Gaussian, Gaussian gradient
magnitude, difference of Gaussians (sigma vs 1.6 sigma), the three eigenvalues of the Hessian
(Gaussian second derivatives at sigma) and of the structure tensor (Gaussian gradients at sigma,
their products smoothed at sigma), descending, all float32.
Features are computed blockwise with a halo wide enough for the largest filter, so a large volume
never needs all its features in memory at once, and blockwise results equal whole-volume results.
The filters are scipy's Gaussian derivative kernels applied in valid mode by
:mod:`imaging.separable`, so a block's halo is filtered only by the passes that need it and one
pass gives all the derivative orders the features of a scale use.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import SegmentationError
from .separable import JET_ORDERS, eigenvalues_sym3, gaussian_jet, gaussian_radius, gaussian_valid

FEATURE_KINDS = ("gaussian", "log", "gradient", "dog", "hessian", "structure")
_PER_KIND = {"gaussian": 1, "log": 1, "gradient": 1, "dog": 1, "hessian": 3, "structure": 3}
#: Ratio of the two scales of a difference of Gaussians.
DOG_RATIO = 1.6
#: Filters are truncated at this many sigmas (scipy's default).
TRUNCATE = 4.0


@dataclass(frozen=True)
class FeatureConfig:
    """Which features at which scales.

    Attributes
    ----------
    scales : tuple of float
        Gaussian sigmas in voxels.
    kinds : tuple of str
        Subset of :data:`FEATURE_KINDS`.
    """

    scales: tuple = (0.7, 1.6, 3.5)
    kinds: tuple = FEATURE_KINDS

    def __post_init__(self):
        scales = tuple(float(s) for s in self.scales)
        if not scales or min(scales) <= 0:
            raise SegmentationError(f"feature scales must be positive; got {self.scales!r}")
        unknown = set(self.kinds) - set(FEATURE_KINDS)
        if unknown:
            raise SegmentationError(f"unknown feature kinds {sorted(unknown)}; known: {FEATURE_KINDS}")
        object.__setattr__(self, "scales", scales)
        object.__setattr__(self, "kinds", tuple(self.kinds))

    @property
    def names(self) -> list[str]:
        """One name per feature channel, e.g. ``hessian_2@1.6``."""
        out = []
        for s in self.scales:
            for k in self.kinds:
                n = _PER_KIND[k]
                out += [f"{k}@{s:g}"] if n == 1 else [f"{k}_{i}@{s:g}" for i in range(n)]
        return out

    @property
    def n_features(self) -> int:
        return len(self.names)

    @property
    def halo(self) -> int:
        """Voxels of context a block needs on each side for exact results (:func:`scale_halo`)."""
        return max(scale_halo(s, self.kinds) for s in self.scales)

    def to_dict(self) -> dict:
        return {"scales": list(self.scales), "kinds": list(self.kinds)}


def symmetric_eigenvalues(a11, a22, a33, a12, a13, a23) -> np.ndarray:
    """Eigenvalues, descending, of fields of symmetric 3x3 matrices given by their six entries.

    Closed form (trigonometric solution of the characteristic cubic), vectorised: about a hundred
    times faster than a stacked ``numpy.linalg.eigvalsh`` on volumes.
    """
    q = (a11 + a22 + a33) / 3.0
    b11, b22, b33 = a11 - q, a22 - q, a33 - q
    p1 = a12 * a12 + a13 * a13 + a23 * a23
    p = np.sqrt((b11 * b11 + b22 * b22 + b33 * b33 + 2.0 * p1) / 6.0)
    safe = np.where(p > 0, p, 1.0)
    det = b11 * (b22 * b33 - a23 * a23) - a12 * (a12 * b33 - a23 * a13) + a13 * (a12 * a23 - b22 * a13)
    r = np.clip(det / (2.0 * safe**3), -1.0, 1.0)
    phi = np.arccos(r) / 3.0
    e1 = q + 2.0 * p * np.cos(phi)
    e3 = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    return np.stack([e1, 3.0 * q - e1 - e3, e3])


def _crop(piece: np.ndarray, halo: int, keep: int) -> np.ndarray:
    """`piece` (with `halo` voxels around its inner region) cut down to `keep` voxels of halo."""
    cut = halo - keep
    return piece if cut == 0 else piece[cut:-cut, cut:-cut, cut:-cut]


def scale_halo(sigma: float, kinds) -> int:
    """Voxels of context the features of `kinds` at one scale need on each side: the kernel radius
    (scipy's ``int(4 sigma + 0.5)``), that of the wider Gaussian of a difference of Gaussians, and
    twice the radius for the structure tensor (its gradients are smoothed again)."""
    r = gaussian_radius(sigma, TRUNCATE)
    need = r
    if "dog" in kinds:
        need = max(need, gaussian_radius(DOG_RATIO * sigma, TRUNCATE))
    if "structure" in kinds:
        need = 2 * r
    return need


def padded_features(piece: np.ndarray, config: FeatureConfig, halo: int) -> np.ndarray:
    """Features of the inner region of `piece` (float32, `halo` voxels of context on each side).

    Every filter runs in valid mode (:mod:`imaging.separable`), so each pass shrinks its input
    towards the inner region and no voxel of the halo is filtered more often than its pass needs.
    """
    inner = tuple(n - 2 * halo for n in piece.shape)
    out = np.empty((config.n_features, *inner), dtype=np.float32)
    kinds = set(config.kinds)
    c = 0
    for s in config.scales:
        r = gaussian_radius(s, TRUNCATE)
        jet = gaussian_jet(_crop(piece, halo, r), s, TRUNCATE) if kinds - {"structure"} else None
        for k in config.kinds:
            if k == "gaussian":
                out[c] = jet[0, 0, 0]
            elif k == "log":
                out[c] = jet[2, 0, 0] + jet[0, 2, 0] + jet[0, 0, 2]
            elif k == "gradient":
                out[c] = np.sqrt(jet[1, 0, 0] ** 2 + jet[0, 1, 0] ** 2 + jet[0, 0, 1] ** 2)
            elif k == "dog":
                wide = gaussian_radius(DOG_RATIO * s, TRUNCATE)
                out[c] = jet[0, 0, 0] - gaussian_valid(_crop(piece, halo, wide), DOG_RATIO * s, TRUNCATE)
            elif k == "hessian":
                out[c : c + 3] = eigenvalues_sym3(*(jet[o] for o in JET_ORDERS[4:]))
            elif k == "structure":
                g = gaussian_jet(_crop(piece, halo, 2 * r), s, TRUNCATE, max_order=1)
                gz, gy, gx = g[1, 0, 0], g[0, 1, 0], g[0, 0, 1]
                products = (gz * gz, gy * gy, gx * gx, gz * gy, gz * gx, gy * gx)
                out[c : c + 3] = eigenvalues_sym3(*(gaussian_valid(p, s, TRUNCATE) for p in products))
            c += _PER_KIND[k]
    return out


def iter_blocks(shape, block: int, halo: int):
    """Yield (inner slices, haloed slices, inner slices relative to the haloed block)."""
    for z in range(0, shape[0], block):
        for y in range(0, shape[1], block):
            for x in range(0, shape[2], block):
                starts = (z, y, x)
                inner = tuple(slice(a, min(a + block, n)) for a, n in zip(starts, shape))
                outer = tuple(slice(max(s.start - halo, 0), min(s.stop + halo, n)) for s, n in zip(inner, shape))
                local = tuple(slice(i.start - o.start, i.stop - o.start) for i, o in zip(inner, outer))
                yield inner, outer, local


def _check(data: np.ndarray, config: FeatureConfig) -> np.ndarray:
    data = np.asarray(data)
    if data.ndim != 3:
        raise SegmentationError(f"features need a 3-D volume (z, y, x); got shape {data.shape}")
    if min(data.shape) < 3:
        raise SegmentationError(f"volume of shape {data.shape} is smaller than the filter support")
    if data.dtype.kind == "f" and not np.all(np.isfinite(data)):
        raise SegmentationError("volume contains NaN or inf; fill or mask them before computing features")
    return data


def feature_blocks(data: np.ndarray, config: FeatureConfig = FeatureConfig(), block: int = 96):
    """Features block by block: yields ``(inner_slices, features[F, bz, by, bx])``.

    The volume is padded by reflection at its border (scipy's default), exactly as whole-volume
    filtering would do, so results do not depend on the block size.
    """
    data = _check(data, config)
    halo = config.halo
    for inner, outer, _ in iter_blocks(data.shape, int(block), halo):
        # reflect-pad blocks at the volume border so that they see what whole-volume filtering sees
        pad = [(halo - (i.start - o.start), halo - (o.stop - i.stop)) for i, o in zip(inner, outer)]
        piece = np.pad(np.asarray(data[outer], dtype=np.float32), pad, mode="symmetric")
        yield inner, padded_features(piece, config, halo)


def compute_features(data: np.ndarray, config: FeatureConfig = FeatureConfig(), block: int = 96) -> np.ndarray:
    """All features of a volume, shape (F, z, y, x), float32 (for small volumes and training)."""
    data = _check(data, config)
    out = np.empty((config.n_features,) + data.shape, dtype=np.float32)
    for inner, feats in feature_blocks(data, config, block):
        out[(slice(None),) + inner] = feats
    return out
