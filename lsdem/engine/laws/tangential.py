"""Tangential laws: Coulomb friction with an elastic (spring with history) or viscous
regularisation (reference report, section 2.2).

``tangential(xi, n, u_t, u_t_half, f_n, k_t, mu, eta, dt) -> (f_t, xi_new, energy)``.
"""

from __future__ import annotations

import math

import numba as nb

#: Tangential laws and their codes.
TANGENTIAL_LAWS = {"none": 0, "elastic": 1, "viscous": 2}


@nb.njit(cache=True, inline="always")
def tangential_none(xx, xy, xz, nx, ny, nz, ux, uy, uz, hx, hy, hz, fn, kt, mu, eta, dt):
    """Frictionless."""
    return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0


@nb.njit(cache=True, inline="always")
def tangential_elastic(xx, xy, xz, nx, ny, nz, ux, uy, uz, hx, hy, hz, fn, kt, mu, eta, dt):
    """Elastic regularisation with a Coulomb cap.

    The spring ``xi`` of the previous step is rotated into the current tangent plane (keeping its
    length), extended by the relative tangential displacement ``u_t_half dt`` over the step, and
    gives ``f_t = -k_t xi - eta u_t``. If ``|f_t| > mu f_n`` the contact slides: the force is
    scaled onto the cone and the spring shortened to hold the elastic part of it.
    """
    # rotate the old spring into the tangent plane of the current normal
    old = math.sqrt(xx * xx + xy * xy + xz * xz)
    d = xx * nx + xy * ny + xz * nz
    xx -= d * nx
    xy -= d * ny
    xz -= d * nz
    now = math.sqrt(xx * xx + xy * xy + xz * xz)
    if now > 0.0:
        s = old / now
        xx *= s
        xy *= s
        xz *= s
    # tangential part of the half-step relative velocity
    dh = hx * nx + hy * ny + hz * nz
    xx += (hx - dh * nx) * dt
    xy += (hy - dh * ny) * dt
    xz += (hz - dh * nz) * dt
    fx = -kt * xx - eta * ux
    fy = -kt * xy - eta * uy
    fz = -kt * xz - eta * uz
    f = math.sqrt(fx * fx + fy * fy + fz * fz)
    cap = mu * fn if fn > 0.0 else 0.0
    if f > cap:
        if f > 0.0:
            s = cap / f
            fx *= s
            fy *= s
            fz *= s
        if kt > 0.0:
            xx = -fx / kt
            xy = -fy / kt
            xz = -fz / kt
    energy = 0.5 * kt * (xx * xx + xy * xy + xz * xz)
    return fx, fy, fz, xx, xy, xz, energy


@nb.njit(cache=True, inline="always")
def tangential_viscous(xx, xy, xz, nx, ny, nz, ux, uy, uz, hx, hy, hz, fn, kt, mu, eta, dt):
    """Viscous regularisation ``f_t = -eta u_t`` with a Coulomb cap (no history)."""
    fx = -eta * ux
    fy = -eta * uy
    fz = -eta * uz
    f = math.sqrt(fx * fx + fy * fy + fz * fz)
    cap = mu * fn if fn > 0.0 else 0.0
    if f > cap and f > 0.0:
        s = cap / f
        fx *= s
        fy *= s
        fz *= s
    return fx, fy, fz, 0.0, 0.0, 0.0, 0.0


@nb.njit(cache=True, inline="always")
def tangential_select(code, xx, xy, xz, nx, ny, nz, ux, uy, uz, hx, hy, hz, fn, kt, mu, eta, dt):
    """Tangential law by code (:data:`TANGENTIAL_LAWS`): 1 elastic, 2 viscous, 0 none."""
    if code == 1:
        return tangential_elastic(xx, xy, xz, nx, ny, nz, ux, uy, uz, hx, hy, hz, fn, kt, mu, eta, dt)
    if code == 2:
        return tangential_viscous(xx, xy, xz, nx, ny, nz, ux, uy, uz, hx, hy, hz, fn, kt, mu, eta, dt)
    return 0.0, 0.0, 0.0, xx, xy, xz, 0.0
