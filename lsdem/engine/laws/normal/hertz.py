"""Hertz-type normal law: ``F = kn delta^(3/2)`` on the depth of a patch's deepest node."""

import math

import numba as nb

from . import NormalLaw


@nb.njit(cache=True, inline="always")
def force(delta, k):
    """``f = k delta^1.5`` (k in N/m^1.5, e.g. (4/3) E* sqrt(R*))."""
    s = math.sqrt(delta)
    return k * delta * s, 1.5 * k * s, 0.4 * k * delta * delta * s


def reference_stiffness(s) -> float:
    """``1.5 kn sqrt(delta_ref)`` at the larger of the impact's peak overlap (``U = 0.4 kn
    delta^2.5`` equal to the energy) and the static overlap under the load, capped."""
    delta = min(max((2.5 * s.energy / s.kn) ** 0.4, (s.load / s.kn) ** (2.0 / 3.0)), s.cap)
    return 1.5 * s.kn * math.sqrt(max(delta, 1e-12 * s.radius))


LAW = NormalLaw(
    name="hertz",
    force=force,
    per_node=False,
    reference_stiffness=reference_stiffness,
    stiffness_units="N/m^1.5",
    description="F = kn delta^1.5 on the deepest node of each patch",
)
