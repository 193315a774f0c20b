"""Contact geometry between the nodes: the deepest point of a surface, refined on the level set.

A contact's depth taken at its deepest *node* jumps as a grain rolls over its nodes, like a
polygon over its corners: the node sampling acts as surface roughness (an artificial rolling
resistance, and restitution lost to spin). The surface is known between the nodes, as the zero
set of the grain's own level set. Starting from the deepest node, a few projected-gradient steps
move the point along that surface towards the partner's smallest phi (for a wall: the lowest
point along its normal):

1. the partner's gradient ``g`` (world frame) minus its component along the grain's own unit
   normal ``n`` gives the descent direction within the tangent plane, ``t = g - (g . n) n``;
2. the point moves by ``-step t`` (at most ``step``), then back onto the grain's zero set by one
   Newton step ``x -= phi x grad / |grad|^2``;
3. a move that does not lower the partner's phi is undone and the step halved.

The first step is ``r_i r_j / (r_i + r_j)`` from the two bounding radii (a wall counts as flat),
the Newton step of two touching spheres, capped at one node spacing, and the point stays within
that distance of its start: the deepest point lies within about a node spacing of the deepest
node, and a deep, non-convex overlap must not pull it into another patch. The result is never shallower than the
node it started from; for two spheres it is the exact overlap ``R_i + R_j - |x_i - x_j|`` of the
interpolated fields, whatever the orientation of their nodes.
"""

from __future__ import annotations

import math

import numba as nb

from ..shapes.trilinear import phi_grad_at

#: Candidate band of the refinement, in node spacings: nodes whose partner phi is below it start
#: a search (the surface between nodes reaches up to about ``s^2 / 8 r`` below them, ``s`` the
#: node spacing and ``r`` the radius of curvature; half a spacing covers ``r >= s / 4``).
BAND = 0.5


@nb.njit(cache=True, inline="always")
def _world_phi(phi, off, dims, origin, h, s, rot, pos, b, x, y, z):
    """phi of body ``b`` (shape ``s``) at world (x, y, z) and its world-frame gradient."""
    dx, dy, dz = x - pos[b, 0], y - pos[b, 1], z - pos[b, 2]
    bx = rot[b, 0, 0] * dx + rot[b, 1, 0] * dy + rot[b, 2, 0] * dz
    by = rot[b, 0, 1] * dx + rot[b, 1, 1] * dy + rot[b, 2, 1] * dz
    bz = rot[b, 0, 2] * dx + rot[b, 1, 2] * dy + rot[b, 2, 2] * dz
    v, gx, gy, gz = phi_grad_at(
        phi, off[s], dims[s, 0], dims[s, 1], dims[s, 2], origin[s, 0], origin[s, 1], origin[s, 2], h[s], bx, by, bz
    )
    return (
        v,
        rot[b, 0, 0] * gx + rot[b, 0, 1] * gy + rot[b, 0, 2] * gz,
        rot[b, 1, 0] * gx + rot[b, 1, 1] * gy + rot[b, 1, 2] * gz,
        rot[b, 2, 0] * gx + rot[b, 2, 1] * gy + rot[b, 2, 2] * gz,
    )


@nb.njit(cache=True)
def deepest_point(
    phi, off, dims, origin, h, rot, pos, s_a, a, s_b, b, wall, wnx, wny, wnz, woff, x, y, z, step, iterations
):
    """The point of grain ``a``'s surface deepest in ``b`` (or below a wall plane), near (x, y, z).

    Parameters
    ----------
    phi, off, dims, origin, h : packed grid arrays.
    rot (N, 3, 3), pos (N, 3) : body-to-world rotations and centres.
    s_a, a : shape and index of the grain whose surface is searched.
    s_b, b : shape and index of the partner (unused for a wall).
    wall : bool
        The partner is the plane ``wn . x = woff`` (unit normal ``wn`` into the domain).
    x, y, z : float
        Start, a node of ``a`` inside the partner (world frame).
    step : float
        First step length (m); the point stays within ``step`` of the start.
    iterations : int

    Returns
    -------
    x, y, z, depth : float
        The point and its depth in the partner (``-phi_b``, or the distance below the plane),
        at least the start's depth.
    """
    if wall:
        best = woff - (wnx * x + wny * y + wnz * z)
    else:
        vb, _, _, _ = _world_phi(phi, off, dims, origin, h, s_b, rot, pos, b, x, y, z)
        best = -vb
    x0, y0, z0 = x, y, z
    reach2 = step * step
    for _ in range(iterations):
        if wall:
            gx, gy, gz = wnx, wny, wnz  # the plane's phi is wn . x - woff
        else:
            _, gx, gy, gz = _world_phi(phi, off, dims, origin, h, s_b, rot, pos, b, x, y, z)
        _, ax, ay, az = _world_phi(phi, off, dims, origin, h, s_a, rot, pos, a, x, y, z)
        an = math.sqrt(ax * ax + ay * ay + az * az)
        if an <= 0.0:
            break
        ax, ay, az = ax / an, ay / an, az / an
        d = gx * ax + gy * ay + gz * az
        tx, ty, tz = gx - d * ax, gy - d * ay, gz - d * az
        tn = math.sqrt(tx * tx + ty * ty + tz * tz)
        if tn <= 1e-12:
            break
        move = min(step, step * tn) / tn
        px, py, pz = x - move * tx, y - move * ty, z - move * tz
        va, ax, ay, az = _world_phi(phi, off, dims, origin, h, s_a, rot, pos, a, px, py, pz)
        g2 = ax * ax + ay * ay + az * az
        if g2 <= 0.0:
            break
        px -= va * ax / g2
        py -= va * ay / g2
        pz -= va * az / g2
        if wall:
            depth = woff - (wnx * px + wny * py + wnz * pz)
        else:
            vb, _, _, _ = _world_phi(phi, off, dims, origin, h, s_b, rot, pos, b, px, py, pz)
            depth = -vb
        if depth > best and (px - x0) ** 2 + (py - y0) ** 2 + (pz - z0) ** 2 <= reach2:
            best = depth
            x, y, z = px, py, pz
        else:
            step *= 0.5
    return x, y, z, best
