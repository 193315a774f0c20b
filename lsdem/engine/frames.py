"""Numba kernels: points and vectors between the world frame and a body's frame.

``rot[b]`` maps body-frame vectors to the world frame and ``pos[b]`` is the body's centre, so a
world point ``x`` is ``rot[b]^T (x - pos[b])`` in the body frame and a body-frame vector ``g``
is ``rot[b] g`` in the world frame.
"""

from __future__ import annotations

import numba as nb


@nb.njit(cache=True, inline="always")
def body_point(rot, pos, b, x, y, z):
    """World point (x, y, z) in the frame of body ``b`` (rot (N, 3, 3), pos (N, 3))."""
    dx, dy, dz = x - pos[b, 0], y - pos[b, 1], z - pos[b, 2]
    return (
        rot[b, 0, 0] * dx + rot[b, 1, 0] * dy + rot[b, 2, 0] * dz,
        rot[b, 0, 1] * dx + rot[b, 1, 1] * dy + rot[b, 2, 1] * dz,
        rot[b, 0, 2] * dx + rot[b, 1, 2] * dy + rot[b, 2, 2] * dz,
    )


@nb.njit(cache=True, inline="always")
def world_vector(rot, b, gx, gy, gz):
    """Body-frame vector (gx, gy, gz) of body ``b`` in the world frame."""
    return (
        rot[b, 0, 0] * gx + rot[b, 0, 1] * gy + rot[b, 0, 2] * gz,
        rot[b, 1, 0] * gx + rot[b, 1, 1] * gy + rot[b, 1, 2] * gz,
        rot[b, 2, 0] * gx + rot[b, 2, 1] * gy + rot[b, 2, 2] * gz,
    )
