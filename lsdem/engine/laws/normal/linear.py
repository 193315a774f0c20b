"""Linear normal law: ``F = kn delta`` on the depth of a patch's deepest node.

Level-set spheres then reproduce classical linear DEM, so restitution and collision duration
follow the reference report's eqs. 2, 4 and 6.
"""

import numba as nb

from . import NormalLaw


@nb.njit(cache=True, inline="always")
def force(delta, k):
    """``f = k delta``, stiffness ``k``, energy ``k delta^2 / 2`` (k in N/m)."""
    return k * delta, k, 0.5 * k * delta * delta


def reference_stiffness(s) -> float:
    """The stiffness is ``kn`` at any overlap."""
    return s.kn


LAW = NormalLaw(
    name="linear",
    force=force,
    per_node=False,
    reference_stiffness=reference_stiffness,
    stiffness_units="N/m",
    description="F = kn delta on the deepest node of each patch",
)
