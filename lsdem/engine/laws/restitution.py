"""Restitution, damping ratio and collision time of a linear spring-dashpot contact (eqs. 2-6).

Python helpers that convert between restitution and damping ratio for each damping treatment.
"""

from __future__ import annotations

import math

from ...errors import SceneError
from .damping import DAMPING_TREATMENTS


def damping_ratio_from_restitution(e: float, treatment: str) -> float:
    """Damping ratio ``alpha`` of the linear law that gives restitution ``e`` in a binary collision.

    Parameters
    ----------
    e : float
        Normal restitution coefficient in (0, 1].
    treatment : {"eq1", "eq3", "eq5"}
        eq1: eq. 2 inverted; eq3 and eq5: the
        restitution of the clamped law; eq3 and eq5 are inverted numerically from the exact relations
        of :func:`restitution_from_damping_ratio`.
    """
    e = float(e)
    if not 0.0 < e <= 1.0:
        raise SceneError(f"restitution must lie in (0, 1]; got {e}")
    if e == 1.0:
        return 0.0
    if treatment == "eq1":
        return _alpha_eq2(e)
    from scipy.optimize import brentq  # here: it costs a third of a second to import

    if treatment == "eq3":
        return float(brentq(lambda a: restitution_from_damping_ratio(a, "eq3") - e, 0.0, 1e3, xtol=1e-14, rtol=1e-14))
    if treatment == "eq5":
        return float(brentq(lambda a: restitution_from_damping_ratio(a, "eq5") - e, 0.0, 50.0, xtol=1e-13, rtol=1e-13))
    raise SceneError(f"damping treatment must be one of {sorted(DAMPING_TREATMENTS)}; got {treatment!r}")


def _restitution_eq3(alpha):
    """Exact restitution when damping acts only while the contact closes (eq. 3)."""
    if alpha == 0.0:
        return 1.0
    if alpha < 1.0:
        s = math.sqrt(1.0 - alpha * alpha)
        return math.exp(-alpha / s * math.atan2(s, alpha))
    if alpha == 1.0:
        return math.exp(-1.0)
    # overdamped approach: x = (exp(r1 t) - exp(r2 t)) / (r1 - r2), largest at x' = 0
    q = math.sqrt(alpha * alpha - 1.0)
    r1, r2 = -alpha + q, -alpha - q
    t = math.log(r2 / r1) / (r1 - r2)
    return (math.exp(r1 * t) - math.exp(r2 * t)) / (r1 - r2)


def _alpha_eq2(e):
    le = math.log(e)
    return -le / math.sqrt(math.pi**2 + le * le)


def restitution_from_damping_ratio(alpha: float, treatment: str) -> float:
    """Restitution of a linear spring-dashpot binary collision with damping ratio ``alpha``.

    eq1: eq. 2. eq3: exact, ``exp(-alpha / sqrt(1 - alpha^2) atan(sqrt(1 - alpha^2) / alpha))`` (the
    elastic unloading returns the energy stored at the largest overlap of the damped approach);
    eq. 4 of the reference, ``sqrt((1 + e_n^2) / 2)``, is its first-order approximation in alpha
    (0.875 instead of 0.863 at alpha = 0.1). eq5: exact solution of the clamped law (the force vanishes from the
    instant ``k delta + c d(delta)/dt`` reaches zero; the bodies then separate at constant
    velocity), found by integrating the dimensionless equation of motion with rtol 1e-12.
    """
    alpha = float(alpha)
    if alpha < 0:
        raise SceneError(f"damping ratio must be >= 0; got {alpha}")
    if treatment == "eq1":
        if alpha >= 1.0:
            return 0.0
        return math.exp(-math.pi * alpha / math.sqrt(1.0 - alpha * alpha))
    if treatment == "eq3":
        return _restitution_eq3(alpha)
    if treatment != "eq5":
        raise SceneError(f"damping treatment must be one of {sorted(DAMPING_TREATMENTS)}; got {treatment!r}")
    if alpha == 0.0:
        return 1.0

    from scipy.integrate import solve_ivp  # here: it costs a third of a second to import

    # x = overlap / (v0 / omega0), tau = omega0 t: x'' = -x - 2 alpha x', x(0) = 0, x'(0) = 1
    def rhs(t, y):
        return [y[1], -y[0] - 2.0 * alpha * y[1]]

    def force_zero(t, y):
        return y[0] + 2.0 * alpha * y[1] if t > 0 else 1.0

    force_zero.terminal = True
    force_zero.direction = -1
    sol = solve_ivp(rhs, (0.0, 100.0), [0.0, 1.0], method="DOP853", rtol=1e-12, atol=1e-14, events=force_zero)
    if not sol.t_events[0].size:
        return 0.0
    return float(max(-sol.y_events[0][0][1], 0.0))


def collision_time(mass: float, stiffness: float, alpha: float) -> float:
    """Duration of a linear spring-dashpot collision, eq. 6: ``pi sqrt(m/k) / sqrt(1 - alpha^2)``."""
    if alpha >= 1.0:
        return math.inf
    return math.pi * math.sqrt(mass / stiffness) / math.sqrt(1.0 - alpha * alpha)
