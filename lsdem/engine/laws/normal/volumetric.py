"""Volumetric normal law: every penetrating node adds ``s kn a d |grad phi|`` along its normal.

``a`` is the node's area weight, ``d = -phi`` its depth in the partner, ``s = 1/2`` between
particles (both surfaces are counted) and 1 on a wall: the exact negative gradient of the
potential ``sum s kn a d^2 / 2`` of the interpolated field, and in the limit of fine nodes kn
times the overlap volume, resolution-independent (a per-node penalty without area weights
diverges with refinement, Feldfogel et al. 2023).
"""

import numpy as np

from . import NormalLaw
from .linear import force


def reference_stiffness(s) -> float:
    """``kn A(delta_ref)``: the penetrating node area at the larger of the impact's peak overlap
    (work of the force equal to the energy) and the static overlap under the load."""
    stiff = s.kn * s.area
    grid = s.overlap
    f = np.concatenate([[0.0], np.cumsum(0.5 * (stiff[1:] + stiff[:-1]) * np.diff(grid))])
    work = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(grid))])
    i_v = int(np.searchsorted(work, s.energy))
    i_g = int(np.searchsorted(f, s.load))
    k = float(stiff[min(max(i_v, i_g), len(grid) - 1)])
    if k <= 0.0:
        k = float(stiff[stiff > 0][0]) if np.any(stiff > 0) else s.kn * s.min_node_area
    return k


LAW = NormalLaw(
    name="volumetric",
    force=force,
    per_node=True,
    reference_stiffness=reference_stiffness,
    stiffness_units="N/m^3",
    description="kn times the overlap volume, from the area-weighted depth of every node",
)
