"""Bulk measures of a packing: packing fraction and mean coordination number.

Packing fraction of a bed in an axis-aligned box: the solid volume below a cut height over the
volume of the box below it. The cut lies at 80 % of the bed height (the highest grain top above
the floor), which leaves out the loose top layer. The solid below the cut is counted grain by
grain with the grain's volume-equivalent sphere (the spherical-cap fraction below the cut), which
is exact for grains wholly below and within a fraction of a grain's volume for those it cuts.

Mean coordination number: twice the number of grain pairs in contact over the number of grains
(rattlers included, walls excluded).
"""

from __future__ import annotations

import math

import numpy as np

#: Height of the cut as a fraction of the bed height.
CUT_FRACTION = 0.8


def _cap_fraction(depth, radius):
    """Fraction of a sphere's volume below a plane at ``depth`` above its lowest point."""
    h = np.clip(depth, 0.0, 2.0 * radius)
    return h * h * (3.0 * radius - h) / (4.0 * radius**3)


def packing_fraction(position, volume, lower, upper) -> float:
    """Packing fraction of the bed in the box ``[lower, upper]`` (see the module notes).

    Parameters
    ----------
    position : ndarray, shape (N, 3)
        Centres of mass (m).
    volume : ndarray, shape (N,)
        Grain volumes (m^3).
    lower, upper : sequence of 3 floats
        The box (m); only its lateral extent and floor are used.
    """
    position = np.asarray(position, dtype=np.float64)
    volume = np.asarray(volume, dtype=np.float64)
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    radius = (3.0 * volume / (4.0 * math.pi)) ** (1.0 / 3.0)
    top = float(np.max(position[:, 2] + radius))
    height = CUT_FRACTION * (top - lower[2])
    if height <= 0:
        return 0.0
    cut = lower[2] + height
    solid = float(np.sum(volume * _cap_fraction(cut - (position[:, 2] - radius), radius)))
    area = float((upper[0] - lower[0]) * (upper[1] - lower[1]))
    return solid / (area * height)


def coordination_number(contacts: dict, n_particles: int) -> float:
    """Mean number of grain-grain contacts per grain from ``Simulation.contacts()``."""
    i, j = np.asarray(contacts["pair_i"]), np.asarray(contacts["pair_j"])
    between_grains = j < n_particles
    pairs = np.unique(np.stack([np.minimum(i, j), np.maximum(i, j)])[:, between_grains], axis=1)
    return 2.0 * pairs.shape[1] / max(n_particles, 1)


def wall_force(contacts: dict, wall_planes, wall_index: int, n_particles: int) -> np.ndarray:
    """Total force (N) exerted by the grains on scene wall ``wall_index`` (all its planes)."""
    j = np.asarray(contacts["pair_j"])
    planes = np.nonzero(np.asarray(wall_planes.owner) == wall_index)[0] + n_particles
    sel = np.isin(j, planes)
    return -np.asarray(contacts["force"])[sel].sum(axis=0) if sel.any() else np.zeros(3)
