"""Phantoms of scans with more than two phases, with their ground truth.

- :func:`grains_in_matrix`: grains (bright) in a cylinder of matrix (a third, middle grey value),
  with air (dark) around the cylinder: aggregates in cement, sand in resin.
- :func:`grains_in_cell`: grains packed inside a cylinder wall (as bright as the grains), some
  pressed into it, with air in the pores and around the wall: sand in a membrane or a cell.

The grains come from :func:`imaging.phantom.pack_grains` and :func:`imaging.phantom.render_grains`;
only those lying wholly inside the cylinder are kept (the others are not drawn), so the truth is
the kept grains' labels, 1..n.
"""

import numpy as np
from scipy import ndimage

from imaging.phantom import pack_grains, render_grains
from imaging.volume import Volume

AIR, MATRIX, GRAIN = 0.1, 0.45, 0.8


def _radius(shape):
    """Distance (voxels) of every voxel centre of a slice from the axis through its centre."""
    ny, nx = shape[1:]
    y, x = np.ogrid[:ny, :nx]
    return np.hypot(y - (ny - 1) / 2.0, x - (nx - 1) / 2.0)


def _grains_within(shape, inner, seed, n_grains, size_range):
    """Partial-volume fraction and labels 1..n of packed grains whose voxels all lie within
    `inner` voxels of the axis."""
    grains = pack_grains(shape, 1.0, n_grains=n_grains, size_range=size_range, overlap=1.0, rng=seed)
    fraction, labels = render_grains(grains, shape, 1.0)
    r = np.broadcast_to(_radius(shape), shape)
    outside = np.unique(labels[(r > inner) & (labels > 0)])
    keep = np.ones(len(grains) + 1, bool)
    keep[outside] = False
    keep[0] = False
    # voxels of a dropped grain (and its partial-volume rim) become the surrounding phase
    dropped = ndimage.binary_dilation(~keep[labels] & (labels > 0), iterations=2)
    fraction = np.where(dropped & ~keep[labels], 0.0, fraction).astype(np.float64)
    table = np.zeros(len(grains) + 1, np.uint32)
    table[keep] = np.arange(1, int(keep.sum()) + 1)
    return fraction, table[labels]


def _scan(image, blur, noise, seed, source):
    rng = np.random.default_rng(seed + 1000)
    image = ndimage.gaussian_filter(image, blur, mode="nearest") + rng.normal(0.0, noise, image.shape)
    return Volume(
        np.clip(np.rint(image * 4000), 0, 65535).astype(np.uint16),
        spacing=1e-5,
        meta={"source": source, "units": "m", "spacing_source": "argument"},
    )


def grains_in_matrix(shape=(64, 64, 64), *, seed=0, blur=0.8, noise=0.02):
    """Grains in a cylinder of matrix, air around it: ``(volume, truth)``."""
    outer = 0.47 * min(shape[1:])
    fraction, truth = _grains_within(shape, outer - 2.0, seed, 60, (9.0, 16.0))
    cylinder = np.clip(outer - _radius(shape) + 0.5, 0.0, 1.0)[None]
    image = AIR + (MATRIX - AIR) * cylinder + (GRAIN - MATRIX) * fraction
    return _scan(image, blur, noise, seed, "grains in a matrix"), truth


def grains_in_cell(shape=(64, 64, 64), *, seed=0, wall=6.0, blur=0.8, noise=0.02):
    """Grains inside a cylinder wall of `wall` voxels, air in the pores and outside: ``(volume, truth)``."""
    outer = 0.48 * min(shape[1:])
    inner = outer - wall
    # grains pressed into the wall by up to 2 voxels, as against a membrane; their truth is the
    # part inside the wall
    fraction, truth = _grains_within(shape, inner + 2.0, seed, 80, (9.0, 16.0))
    truth[np.broadcast_to(_radius(shape) > inner, shape)] = 0
    r = _radius(shape)
    ring = (np.clip(outer - r + 0.5, 0.0, 1.0) - np.clip(inner - r + 0.5, 0.0, 1.0))[None]
    image = AIR + (GRAIN - AIR) * np.clip(ring + fraction, 0.0, 1.0)
    return _scan(image, blur, noise, seed, "grains in a cell"), truth
