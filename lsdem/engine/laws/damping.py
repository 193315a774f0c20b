"""Normal damping: the three positivity treatments of the reference report, section 2.1.

``damping(f_elastic, u_n, c, code) -> f_total``, with ``u_n`` the normal relative velocity
(positive when the gap opens) and ``c = 2 alpha sqrt(K m*)``.
"""

from __future__ import annotations

import math

import numba as nb

#: Damping positivity treatments (reference report, section 2.1) and their codes.
DAMPING_TREATMENTS = {"eq1": 0, "eq3": 1, "eq5": 2}


@nb.njit(cache=True, inline="always")
def damping_eq1(fe, un, c, code):
    """Eq. 1: ``f = f_e - c u_n``; may pull (negative total) while the contact opens."""
    return fe - c * un


@nb.njit(cache=True, inline="always")
def damping_eq3(fe, un, c, code):
    """Eq. 3: damping only while the contact closes (Heaviside of ``-u_n``)."""
    if un < 0.0:
        return fe - c * un
    return fe


@nb.njit(cache=True, inline="always")
def damping_eq5(fe, un, c, code):
    """Eq. 5: the total force is set to zero wherever it would be attractive."""
    f = fe - c * un
    return f if f > 0.0 else 0.0


@nb.njit(cache=True, inline="always")
def damping_none(fe, un, c, code):
    """No normal damping (elastic contacts)."""
    return fe


@nb.njit(cache=True, inline="always")
def damping_select(fe, un, c, code):
    """Treatment chosen per material pair by ``code`` (:data:`DAMPING_TREATMENTS`); NaN for an
    unknown code (the pair table only holds known ones)."""
    if code == 0:
        return damping_eq1(fe, un, c, code)
    if code == 1:
        return damping_eq3(fe, un, c, code)
    if code == 2:
        return damping_eq5(fe, un, c, code)
    return math.nan
