"""Synthetic CT scans of touching grains with known labels, to verify segmentation.

A phantom is built in three steps, each a function:

1. :func:`pack_grains` draws grains (spheres, ellipsoids up to 3:1, superellipsoids, blocky
   grains) at random orientations and places them one by one at random positions, shrinking
   each (down to the smallest allowed size) until it only just touches the grains already there:
   a slight overlap (at most `overlap` voxels deep and a few per cent of its volume) is allowed,
   so neighbours share small contact faces, as in a real packing.
2. :func:`render_grains` turns any list of :class:`~imaging.phantom_shapes.Grain` (a body-frame
   signed-distance callable plus a pose) into a partial-volume image (solid fraction of every
   voxel, by supersampling the inside test) and a ground-truth label volume, where each voxel
   belongs to the grain of most negative signed distance. Overlapping grains are thereby cut
   at the surface of equal distance.
3. :func:`make_phantom` adds the imaging chain: Gaussian point-spread blur, beam-hardening
   cupping, ring artefacts around the rotation axis (z) and Gaussian + Poisson noise, and
   quantises to the output dtype.

Everything is reproducible from the seed.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy import ndimage

from lsdem.axes import check_spacing, image_index_to_physical
from lsdem.errors import ShapeError

from .phantom_shapes import Blocky, Ellipsoid, Grain, Sphere, Superellipsoid, random_rotation
from .volume import Volume

__all__ = ["Phantom", "make_phantom", "pack_grains", "render_grains", "DEFAULT_KINDS"]

#: Default mix of grain kinds and their drawing probabilities.
DEFAULT_KINDS = {"sphere": 0.25, "ellipsoid": 0.25, "superellipsoid": 0.25, "blocky": 0.25}


class Phantom(NamedTuple):
    """Result of :func:`make_phantom`.

    Attributes
    ----------
    volume : Volume
        Grey-value scan (z, y, x), dtype as requested.
    labels : ndarray of uint32, shape (nz, ny, nx)
        Ground truth: 0 for pore space, ``i + 1`` for the voxels whose centre lies in
        ``grains[i]`` (and nearer its surface than any other grain's).
    grains : tuple of Grain
        Shape and pose of every grain, in physical units.
    fraction : ndarray of float32, shape (nz, ny, nx)
        Solid fraction of every voxel before blur and noise (partial-volume image).
    """

    volume: Volume
    labels: np.ndarray
    grains: tuple
    fraction: np.ndarray


# ---------------------------------------------------------------------------------------------
# Grid helpers


def _physical_to_index(point_xyz, spacing, origin) -> np.ndarray:
    """Fractional voxel index (z, y, x) of a physical point (x, y, z).

    The inverse of :func:`lsdem.axes.image_index_to_physical` (which has no inverse there).
    """
    return (np.asarray(point_xyz, dtype=np.float64)[::-1] - origin) / spacing


def _box(grain_centre_xyz, half_xyz, shape, spacing, origin, margin=1):
    """Index slices (z, y, x) of the voxels within `half_xyz` (physical half sizes along x, y, z)
    of a centre; None if the box misses the grid."""
    centre_zyx = _physical_to_index(grain_centre_xyz, spacing, origin)
    half = np.broadcast_to(np.asarray(half_xyz, dtype=np.float64), (3,))[::-1] / spacing + margin
    lo = np.maximum(np.floor(centre_zyx - half).astype(int), 0)
    hi = np.minimum(np.ceil(centre_zyx + half).astype(int) + 1, shape)
    if np.any(hi <= lo):
        return None
    return tuple(slice(int(a), int(b)) for a, b in zip(lo, hi))


def _box_points(box, spacing, origin, offset_zyx=(0.0, 0.0, 0.0)):
    """Physical (x, y, z) positions (n, 3) of the voxel centres (plus an index offset) of a box."""
    axes = [np.arange(s.start, s.stop, dtype=np.float64) + o for s, o in zip(box, offset_zyx)]
    index = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return image_index_to_physical(index, spacing, origin)


# ---------------------------------------------------------------------------------------------
# Rendering


def render_grains(grains: Sequence[Grain], shape, spacing=1.0, origin=(0.0, 0.0, 0.0), *, supersample: int = 0):
    """Partial-volume image and ground-truth labels of a set of grains.

    Parameters
    ----------
    grains : sequence of Grain
        Grains in physical units; ``grains[i]`` gets label ``i + 1``.
    shape : tuple of 3 ints
        Grid size (nz, ny, nx).
    spacing, origin : float or sequence of 3 floats
        Voxel size and position of voxel (0, 0, 0), (z, y, x) order, physical units.
    supersample : int, optional
        How the solid fraction of a voxel cut by a surface is computed. 0 (default): from the
        signed distance ``d`` at its centre, ``clip(0.5 - d / h, 0, 1)`` with ``h`` the voxel
        size (exact on average for a plane, error of order (h / radius)^2 for curved surfaces).
        n >= 2: the mean of n^3 inside tests at sub-voxel points (for voxels within 1.5 voxels of
        a surface). 1: a binary image.

    Returns
    -------
    fraction : ndarray of float32, shape `shape`
        Solid fraction in [0, 1] of every voxel (union of the grains).
    labels : ndarray of uint32, shape `shape`
        0 where the voxel centre is outside every grain, else the id of the grain with the most
        negative signed distance there. A grain entirely outside the grid has no voxel.

    Notes
    -----
    The union of the grains has signed distance ``min_i phi_i``; the signed distances need only
    be accurate within a voxel or two of the surfaces.
    """
    shape = tuple(int(n) for n in shape)
    if len(shape) != 3 or min(shape) < 1:
        raise ShapeError(f"shape must be 3 positive ints (z, y, x); got {shape!r}")
    spacing = check_spacing(spacing)
    origin = np.asarray(origin, dtype=np.float64).reshape(3)
    supersample = int(supersample)
    if supersample < 0:
        raise ShapeError(f"supersample must be >= 0; got {supersample}")
    grains = list(grains)
    if not all(isinstance(g, Grain) for g in grains):
        raise ShapeError("render_grains needs a sequence of imaging.phantom_shapes.Grain")

    phi = np.full(shape, np.inf, dtype=np.float32)
    owner = np.zeros(shape, dtype=np.uint32)
    boxes = []
    for gid, grain in enumerate(grains, start=1):
        box = _box(grain.translation, grain.scan_half_extents, shape, spacing, origin)
        boxes.append(box)
        if box is None:
            continue
        d = grain.signed_distance(_box_points(box, spacing, origin)).reshape(owner[box].shape)
        closer = d < phi[box]
        phi[box] = np.where(closer, d, phi[box])
        owner[box] = np.where(closer, gid, owner[box])

    labels = np.where(phi < 0, owner, 0).astype(np.uint32)
    if supersample == 0:
        # Voxel size along the surface normal is not known here; the geometric mean keeps the
        # ramp's integral right for isotropic voxels and close for mildly anisotropic ones.
        h = float(np.prod(spacing) ** (1.0 / 3.0))
        fraction = np.clip(0.5 - phi / np.float32(h), 0.0, 1.0).astype(np.float32)
        return fraction, labels
    fraction = (phi < 0).astype(np.float32)
    if supersample == 1:
        return fraction, labels

    band = np.abs(phi) < 1.5 * spacing.max()
    n_band = int(band.sum())
    if n_band == 0:
        return fraction, labels
    band_index = np.full(shape, -1, dtype=np.int64)
    band_index[band] = np.arange(n_band)
    steps = (np.arange(supersample) + 0.5) / supersample - 0.5
    offsets = np.stack(np.meshgrid(steps, steps, steps, indexing="ij"), axis=-1).reshape(-1, 3)
    sub_min = np.full((n_band, len(offsets)), np.inf, dtype=np.float32)
    for grain, box in zip(grains, boxes):
        if box is None:
            continue
        ids = band_index[box]
        in_band = ids >= 0
        if not in_band.any():
            continue
        ids = ids[in_band]
        local = np.argwhere(in_band) + np.array([s.start for s in box])
        sub_index = (local[:, None, :] + offsets[None, :, :]).reshape(-1, 3)
        d = grain.signed_distance(image_index_to_physical(sub_index, spacing, origin))
        sub_min[ids] = np.minimum(sub_min[ids], d.reshape(len(ids), -1))
    fraction[band] = (sub_min < 0).mean(axis=1)
    return fraction, labels


# ---------------------------------------------------------------------------------------------
# Packing


def _loguniform(rng, lo, hi):
    return float(np.exp(rng.uniform(np.log(lo), np.log(max(hi, lo)))))


def _draw_shape(rng, kind, lo, hi, max_aspect):
    """One grain shape in voxel units, its smallest allowed scale factor and its parameters.

    `lo` and `hi` bound the thickness (smallest extent) and the length (largest extent); a
    blocky grain's thickness is that of its uncut body, at least ``lo / 0.8``, unless
    ``hi < lo / 0.8``.
    """
    if kind == "sphere":
        d = _loguniform(rng, lo, 0.75 * hi)
        return Sphere(d / 2), lo / d, {"diameter": d}
    # Aspect ratios are capped by hi / lo so that a grain of the smallest thickness still fits.
    max_aspect = max(1.0, min(max_aspect, hi / lo))
    if kind == "ellipsoid":
        aspect = rng.uniform(min(1.5, max_aspect), max_aspect)
        family = rng.integers(3)  # prolate, oblate or triaxial
        mid = (1.0, aspect, rng.uniform(1.0, aspect))[family]
        t = _loguniform(rng, lo, hi / aspect)
        return Ellipsoid((aspect * t / 2, mid * t / 2, t / 2)), lo / t, {"aspect": aspect}
    if kind in ("superellipsoid", "blocky"):
        # Blocky grains lose up to a fifth of their thickness to the cuts.
        t_lo = lo if kind == "superellipsoid" else lo / 0.8
        aspect = rng.uniform(1.0, max(1.0, min(2.0, max_aspect, hi / t_lo)))
        mid = rng.uniform(1.0, aspect)
        if kind == "superellipsoid":
            e1, e2 = rng.uniform(0.4, 1.6, size=2)
        else:
            e1, e2 = rng.uniform(0.15, 0.35, size=2)
        t = _loguniform(rng, t_lo, hi / aspect)
        body = Superellipsoid((aspect * t / 2, mid * t / 2, t / 2), float(e1), float(e2))
        if kind == "superellipsoid":
            return body, t_lo / t, {"aspect": aspect, "e1": e1, "e2": e2}
        n_cuts = int(rng.integers(2, 5))
        normals = rng.normal(size=(n_cuts, 3))
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        support = np.abs(normals) @ np.asarray(body.semi_axes)
        offsets = rng.uniform(0.6, 0.85, size=n_cuts) * support
        shape = Blocky(body, normals, offsets, rounding=0.15 * t)
        return shape, t_lo / t, {"aspect": aspect, "e1": e1, "e2": e2, "n_cuts": n_cuts}
    raise ShapeError(f"unknown grain kind {kind!r}; expected one of {sorted(DEFAULT_KINDS)}")


def _distance_family(shape, points):
    """``f(s)``: signed distance of the points to `shape` scaled by s (one evaluation if the
    shape provides ``distance_family``)."""
    if hasattr(shape, "distance_family"):
        return shape.distance_family(points)
    return lambda s: s * np.asarray(shape(points / s), dtype=np.float64)


def pack_grains(
    shape=(160, 160, 160),
    spacing=1.0,
    origin=(0.0, 0.0, 0.0),
    *,
    n_grains: int = 200,
    kinds: dict | None = None,
    size_range=(12.0, 40.0),
    max_aspect: float = 3.0,
    overlap: float = 1.0,
    overlap_fraction: float = 0.03,
    growth: float = 1.3,
    rng: np.random.Generator | int | None = 0,
    patience: int = 300,
    trials: int = 8,
) -> list[Grain]:
    """Random packing of touching grains in a box.

    Grains are drawn one at a time (kind by `kinds` weights, thickness log-uniform within
    `size_range`, uniform random orientation) and tried at random centres inside the grid that lie
    close to the grains already placed (or anywhere, for one candidate in ten, which seeds new
    clusters). At each centre the grain is scaled by bisection to the largest size, between its
    smallest allowed and `growth` times its drawn size, at which its overlap with the grains
    already there stays within `overlap` voxels deep and `overlap_fraction` of its voxels. Grains
    therefore touch their neighbours through small contact faces unless they reached their
    largest size first.

    Parameters
    ----------
    shape : tuple of 3 ints
        Grid size (nz, ny, nx).
    spacing, origin : float or sequence of 3 floats
        Voxel size and origin, (z, y, x), physical units.
    n_grains : int
        Number of grains wanted; fewer are returned when `patience` runs out first.
    kinds : dict of str to float, optional
        Weights of "sphere", "ellipsoid", "superellipsoid", "blocky". Default equal weights.
    size_range : (float, float)
        Smallest thickness and largest length of a grain, in voxels (of the smallest spacing).
    max_aspect : float
        Largest ratio of length to thickness of ellipsoids (superellipsoids and blocky grains
        are drawn up to 2:1).
    overlap : float
        Largest overlap depth between two grains, voxels.
    overlap_fraction : float
        Largest fraction of a grain's voxels inside grains placed before it.
    growth : float
        Largest enlargement of a grain over its drawn size (the length stays within `size_range`).
    rng : numpy Generator or int seed
    patience : int
        Stop after this many grains in a row could not be placed.
    trials : int
        Candidate centres tried per grain.

    Returns
    -------
    list of Grain
        Grains in physical units, in the order placed; ``params`` holds the kind's parameters,
        ``"scale"`` (relative to the drawn size) and ``"shape"`` (the body-frame callable).
    """
    shape = tuple(int(n) for n in shape)
    spacing = check_spacing(spacing)
    origin = np.asarray(origin, dtype=np.float64).reshape(3)
    rng = np.random.default_rng(rng)
    kinds = dict(DEFAULT_KINDS if kinds is None else kinds)
    names = list(kinds)
    weights = np.asarray([kinds[k] for k in names], dtype=np.float64)
    if np.any(weights < 0) or weights.sum() <= 0:
        raise ShapeError(f"kinds weights must be non-negative with a positive sum; got {kinds!r}")
    weights = weights / weights.sum()
    lo, hi = (float(v) for v in size_range)
    if not (0 < lo <= hi):
        raise ShapeError(f"size_range must be 0 < smallest <= largest; got {size_range!r}")
    if growth < 1:
        raise ShapeError(f"growth must be >= 1; got {growth!r}")
    unit = float(spacing.min())
    depth_max = overlap * unit
    upper = np.asarray(shape) - 1

    union = np.full(shape, np.inf, dtype=np.float32)
    grains: list[Grain] = []
    failures = 0
    while len(grains) < n_grains and failures < patience:
        kind = names[rng.choice(len(names), p=weights)]
        proto, s_min, params = _draw_shape(rng, kind, lo, hi, max_aspect)
        s_min = min(s_min, 1.0)
        s_max = max(min(growth, hi / (2.0 * float(np.max(proto.half_extents)))), 1.0)
        rotation = random_rotation(rng)
        r_in = max(-float(proto(np.zeros((1, 3)))[0]), 0.0) * unit
        reach = s_max * float(np.max(proto.half_extents)) * unit
        centres = rng.uniform(0, 1, size=(trials * 16, 3)) * upper
        near = np.rint(centres).astype(int)
        u = union[near[:, 0], near[:, 1], near[:, 2]]
        # A centre inside (or next to) another grain cannot work at any scale; a centre farther
        # than the grain's reach from every grain cannot touch one, except to seed a cluster.
        seed = rng.uniform(size=len(u)) < 0.05
        usable = (u > s_min * r_in - depth_max) & ((u <= reach) | seed)
        placed = None
        for centre_zyx, free in zip(centres[usable][:trials], seed[usable][:trials]):
            placed = _fit(
                proto,
                s_min,
                s_max,
                rotation,
                centre_zyx,
                union,
                shape,
                spacing,
                origin,
                unit,
                depth_max,
                overlap_fraction,
                contact=not free and len(grains) > 0,
            )
            if placed is not None:
                break
        if placed is None:
            failures += 1
            continue
        failures = 0
        scale, translation, box, d = placed
        union[box] = np.minimum(union[box], d)
        body_shape = proto.scaled(scale * unit)
        grains.append(
            Grain(
                phi=body_shape,
                rotation=rotation,
                translation=translation,
                bounding_radius=body_shape.bounding_radius,
                kind=kind,
                params={**params, "scale": scale, "shape": body_shape},
                half_extents=body_shape.half_extents,
            )
        )
    return grains


def _fit(
    proto, s_min, s_max, rotation, centre_zyx, union, shape, spacing, origin, unit, depth_max, frac_max, contact=True
):
    """Largest scale in [s_min, s_max] at which the grain fits at this centre, or None.

    With `contact`, a grain that fits at its largest size must also touch a grain already placed
    (share at least one voxel centre with it).

    Returns (scale, translation_xyz, box, signed distance on the box) when it fits.
    """
    translation = image_index_to_physical(centre_zyx, spacing, origin)
    half = s_max * np.minimum(np.abs(rotation) @ proto.half_extents, proto.bounding_radius) * unit
    box = _box(translation, half, shape, spacing, origin)
    if box is None:
        return None
    u = union[box]
    body = ((_box_points(box, spacing, origin) - translation) @ rotation) / unit
    family = _distance_family(proto, body)

    def evaluate(s):
        d = (family(s) * unit).reshape(u.shape)
        inside = d < 0
        n_in = int(inside.sum())
        if n_in == 0:
            return False, d, 0
        both = inside & (u < 0)
        n_both = int(both.sum())
        # Penetration depth: twice the deepest point of the lens inside both grains. Measured
        # inside only, because outside the distance estimates of non-spheres run short.
        depth = 2.0 * float(np.max(np.minimum(-d[both], -u[both]))) if n_both else 0.0
        return depth <= depth_max and n_both <= frac_max * n_in, d, n_both

    ok, d, n_both = evaluate(s_max)
    if ok:
        if contact and n_both == 0:
            return None
        return s_max, translation, box, d
    ok, d, _ = evaluate(s_min)
    if not ok:
        return None
    s_ok, d_ok, s_bad = s_min, d, s_max
    for _ in range(6):
        s = 0.5 * (s_ok + s_bad)
        ok, d, _ = evaluate(s)
        if ok:
            s_ok, d_ok = s, d
        else:
            s_bad = s
    return s_ok, translation, box, d_ok


# ---------------------------------------------------------------------------------------------
# Imaging chain


def _radius_from_axis(shape, axis_yx=None):
    ny, nx = shape[1], shape[2]
    cy, cx = ((ny - 1) / 2, (nx - 1) / 2) if axis_yx is None else axis_yx
    y, x = np.ogrid[:ny, :nx]
    return np.hypot(y - cy, x - cx)


def _ring_pattern(shape, rng, amplitude, n_rings):
    """Concentric rings around the rotation axis (z through the grid centre), (ny, nx)."""
    r = _radius_from_axis(shape)
    radii = rng.uniform(0.05, 1.0, size=n_rings) * r.max()
    signs = rng.choice([-1.0, 1.0], size=n_rings)
    widths = rng.uniform(0.6, 1.5, size=n_rings)
    pattern = np.zeros_like(r)
    for r0, sgn, w in zip(radii, signs, widths):
        pattern += sgn * np.exp(-0.5 * ((r - r0) / w) ** 2)
    return amplitude * pattern


def make_phantom(
    shape=(160, 160, 160),
    *,
    n_grains: int = 200,
    spacing=1e-5,
    kinds: dict | None = None,
    size_range=(12.0, 40.0),
    max_aspect: float = 3.0,
    overlap: float = 1.0,
    blur: float = 0.8,
    noise: float = 0.05,
    poisson_share: float = 0.5,
    rings: float = 0.0,
    n_rings: int = 12,
    cupping: float = 0.0,
    pore_value: float | None = None,
    grain_value: float | None = None,
    dtype=np.uint16,
    supersample: int = 0,
    grains: Sequence[Grain] | None = None,
    seed: int = 0,
) -> Phantom:
    """Synthetic CT scan of touching grains, with its ground-truth labels.

    Parameters
    ----------
    shape : tuple of 3 ints
        Grid size (nz, ny, nx). Default 160^3.
    n_grains : int
        Number of grains to pack (fewer if they do not fit).
    spacing : float or sequence of 3 floats
        Voxel size (z, y, x) in metres. Default 10 micrometres.
    kinds, size_range, max_aspect, overlap
        Grain population and contacts, see :func:`pack_grains` (sizes and overlap in voxels).
    blur : float
        Standard deviation of the Gaussian point-spread function, voxels (0: none).
    noise : float
        Standard deviation of the noise at the grain grey value, as a fraction of the grain-pore
        contrast (0: none).
    poisson_share : float
        Share of the noise variance (at the grain grey value) that is Poisson (signal-dependent);
        the rest is Gaussian.
    rings : float
        Peak amplitude of the ring artefacts as a fraction of the contrast (0: none).
    n_rings : int
        Number of rings, at random radii around the z axis through the grid centre.
    cupping : float
        Beam-hardening cupping: the grain contrast at the rotation axis is reduced by this fraction
        relative to the edge of the field of view (quadratic in the distance from the axis).
    pore_value, grain_value : float, optional
        Noise-free grey values of pore space and grain. Default 20% and 60% of the dtype's range
        for integer dtypes, 0.2 and 0.6 for floats.
    dtype : numpy dtype
        Output dtype, uint8, uint16 (default) or float32. Integer values are rounded and clipped.
    supersample : int
        Partial-volume rendering, see :func:`render_grains` (0: from the signed distance).
    grains : sequence of Grain, optional
        Render these grains instead of packing new ones (e.g. library shapes); `n_grains`,
        `kinds`, `size_range`, `max_aspect` and `overlap` are then ignored.
    seed : int
        Seed of every random draw (packing, rings, noise).

    Returns
    -------
    Phantom
        ``(volume, labels, grains, fraction)``; ``volume.meta["phantom"]`` records the parameters.
    """
    shape = tuple(int(n) for n in shape)
    spacing = check_spacing(spacing)
    dtype = np.dtype(dtype)
    if dtype not in (np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32)):
        raise ShapeError(f"dtype must be uint8, uint16 or float32; got {dtype}")
    for name, value in (("blur", blur), ("noise", noise), ("rings", rings), ("cupping", cupping)):
        if not (np.isfinite(value) and value >= 0):
            raise ShapeError(f"{name} must be finite and >= 0; got {value!r}")
    if not 0 <= poisson_share <= 1:
        raise ShapeError(f"poisson_share must lie in [0, 1]; got {poisson_share!r}")
    if cupping >= 1:
        raise ShapeError(f"cupping must be < 1; got {cupping!r}")
    if dtype.kind == "u":
        full = float(np.iinfo(dtype).max)
        pore_value = 0.2 * full if pore_value is None else float(pore_value)
        grain_value = 0.6 * full if grain_value is None else float(grain_value)
    else:
        pore_value = 0.2 if pore_value is None else float(pore_value)
        grain_value = 0.6 if grain_value is None else float(grain_value)
    contrast = grain_value - pore_value
    if contrast == 0:
        raise ShapeError("grain_value and pore_value must differ")

    rng = np.random.default_rng(seed)
    origin = np.zeros(3)
    if grains is None:
        grains = pack_grains(
            shape,
            spacing,
            origin,
            n_grains=n_grains,
            kinds=kinds,
            size_range=size_range,
            max_aspect=max_aspect,
            overlap=overlap,
            rng=rng,
        )
    grains = tuple(grains)
    fraction, labels = render_grains(grains, shape, spacing, origin, supersample=supersample)

    image = fraction.astype(np.float64)
    if blur > 0:
        image = ndimage.gaussian_filter(image, sigma=blur, mode="nearest")
    if cupping > 0:
        r = _radius_from_axis(shape)
        image = image * (1.0 - cupping * (1.0 - (r / r.max()) ** 2))[None]
    image = pore_value + contrast * image
    if rings > 0:
        image = image + _ring_pattern(shape, rng, rings * abs(contrast), n_rings)[None]
    if noise > 0:
        var = (noise * abs(contrast)) ** 2
        if poisson_share > 0:
            # Counts of mean image / k have variance image * k; k sets the share at the grain value.
            k = poisson_share * var / max(abs(grain_value), 1e-12)
            image = k * rng.poisson(np.maximum(image, 0.0) / k)
        image = image + rng.normal(0.0, np.sqrt((1.0 - poisson_share) * var), size=shape)
    if dtype.kind == "u":
        image = np.clip(np.rint(image), 0, np.iinfo(dtype).max)
    volume = Volume(
        image.astype(dtype),
        spacing,
        origin,
        meta={
            "source": "imaging.phantom.make_phantom",
            "units": "m",
            "spacing_source": "argument",
            "phantom": {
                "seed": seed,
                "n_grains": len(grains),
                "blur": blur,
                "noise": noise,
                "poisson_share": poisson_share,
                "rings": rings,
                "cupping": cupping,
                "pore_value": pore_value,
                "grain_value": grain_value,
            },
        },
    )
    return Phantom(volume, labels, grains, fraction)
