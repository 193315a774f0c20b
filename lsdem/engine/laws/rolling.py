"""Rolling resistance: ``rolling(w_rel, n, f_n, r_eff, mu_r, w_reg) -> (torque on i, power)``."""

from __future__ import annotations

import math

import numba as nb


@nb.njit(cache=True, inline="always")
def rolling_none(wx, wy, wz, nx, ny, nz, fn, r_eff, mu_r, w_reg):
    """No rolling resistance."""
    return 0.0, 0.0, 0.0, 0.0


@nb.njit(cache=True, inline="always")
def rolling_constant(wx, wy, wz, nx, ny, nz, fn, r_eff, mu_r, w_reg):
    """Constant rolling-resistance torque ``mu_r r_eff f_n`` against the rolling velocity.

    The rolling velocity is the part of the relative angular velocity normal to ``n``; below
    ``w_reg`` the torque is proportional to it (viscous regularisation, no chatter at rest).
    """
    d = wx * nx + wy * ny + wz * nz
    rx = wx - d * nx
    ry = wy - d * ny
    rz = wz - d * nz
    w = math.sqrt(rx * rx + ry * ry + rz * rz)
    if w <= 0.0 or fn <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    m = mu_r * r_eff * fn / max(w, w_reg)
    tx, ty, tz = -m * rx, -m * ry, -m * rz
    return tx, ty, tz, m * w * w
