"""Exact distance from points to an ellipsoid (Eberly, "Distance from a point to an ellipse, an
ellipsoid, or a hyperellipsoid", 2013), as a Numba kernel. Robust bisection, so points on the
axes and on the medial surface are handled."""

from __future__ import annotations

import math

import numba as nb
import numpy as np


@nb.njit(cache=True)
def _root(r, z, g):
    """Root s of sum_i (r_i z_i / (s + r_i))^2 = 1 by bisection (r, z of length 2 or 3)."""
    n = r.shape[0]
    s0 = z[n - 1] - 1.0
    if g < 0.0:
        s1 = 0.0
    else:
        acc = 0.0
        for i in range(n):
            acc += (r[i] * z[i]) ** 2
        s1 = math.sqrt(acc) - 1.0
    s = 0.0
    for _ in range(200):
        s = 0.5 * (s0 + s1)
        if s == s0 or s == s1:  # noqa: SIM109 (jitted: no tuple membership)
            break
        f = -1.0
        for i in range(n):
            f += (r[i] * z[i] / (s + r[i])) ** 2
        if f > 0.0:
            s0 = s
        elif f < 0.0:
            s1 = s
        else:
            break
    return s


@nb.njit(cache=True)
def _ellipse_distance(e0, e1, y0, y1):
    """Distance from (y0, y1) >= 0 to the ellipse with semi-axes e0 >= e1 > 0."""
    if y1 > 0.0:
        if y0 > 0.0:
            z = np.array([y0 / e0, y1 / e1])
            g = z[0] ** 2 + z[1] ** 2 - 1.0
            if g != 0.0:
                r = np.array([(e0 / e1) ** 2, 1.0])
                sbar = _root(r, z, g)
                x0 = r[0] * y0 / (sbar + r[0])
                x1 = y1 / (sbar + 1.0)
                return math.sqrt((x0 - y0) ** 2 + (x1 - y1) ** 2)
            return 0.0
        return abs(y1 - e1)
    numer0 = e0 * y0
    denom0 = e0 * e0 - e1 * e1
    if numer0 < denom0:
        xde0 = numer0 / denom0
        x0 = e0 * xde0
        x1 = e1 * math.sqrt(max(1.0 - xde0 * xde0, 0.0))
        return math.sqrt((x0 - y0) ** 2 + x1 * x1)
    return abs(y0 - e0)


@nb.njit(cache=True)
def _ellipsoid_distance(e0, e1, e2, y0, y1, y2):
    """Distance from (y0, y1, y2) >= 0 to the ellipsoid with semi-axes e0 >= e1 >= e2 > 0."""
    if y2 > 0.0:
        if y1 > 0.0:
            if y0 > 0.0:
                z = np.array([y0 / e0, y1 / e1, y2 / e2])
                g = z[0] ** 2 + z[1] ** 2 + z[2] ** 2 - 1.0
                if g != 0.0:
                    r = np.array([(e0 / e2) ** 2, (e1 / e2) ** 2, 1.0])
                    sbar = _root(r, z, g)
                    x0 = r[0] * y0 / (sbar + r[0])
                    x1 = r[1] * y1 / (sbar + r[1])
                    x2 = y2 / (sbar + 1.0)
                    return math.sqrt((x0 - y0) ** 2 + (x1 - y1) ** 2 + (x2 - y2) ** 2)
                return 0.0
            return _ellipse_distance(e1, e2, y1, y2)
        if y0 > 0.0:
            return _ellipse_distance(e0, e2, y0, y2)
        return abs(y2 - e2)
    denom0 = e0 * e0 - e2 * e2
    denom1 = e1 * e1 - e2 * e2
    numer0 = e0 * y0
    numer1 = e1 * y1
    if numer0 < denom0 and numer1 < denom1:
        xde0 = numer0 / denom0
        xde1 = numer1 / denom1
        discr = 1.0 - xde0 * xde0 - xde1 * xde1
        if discr > 0.0:
            x0 = e0 * xde0
            x1 = e1 * xde1
            x2 = e2 * math.sqrt(discr)
            return math.sqrt((x0 - y0) ** 2 + (x1 - y1) ** 2 + x2 * x2)
    return _ellipse_distance(e0, e1, y0, y1) if e0 > e1 else _ellipse_distance_equal(e0, y0, y1)


@nb.njit(cache=True)
def _ellipse_distance_equal(e, y0, y1):
    return abs(math.sqrt(y0 * y0 + y1 * y1) - e)


@nb.njit(cache=True)
def _signed_distance_kernel(points, semi, out):
    order = np.argsort(-semi)
    e = semi[order]
    for n in range(points.shape[0]):
        y = np.abs(points[n][order])
        d = _ellipsoid_distance(e[0], e[1], e[2], y[0], y[1], y[2])
        inside = (y[0] / e[0]) ** 2 + (y[1] / e[1]) ** 2 + (y[2] / e[2]) ** 2 < 1.0
        out[n] = -d if inside else d


def ellipsoid_signed_distance(points: np.ndarray, semi_axes) -> np.ndarray:
    """Signed distance (negative inside) from ``points`` (n, 3) to the axis-aligned ellipsoid
    centred at the origin with ``semi_axes`` (a, b, c) along x, y, z."""
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.empty(points.shape[0])
    _signed_distance_kernel(points, np.asarray(semi_axes, dtype=np.float64), out)
    return out
