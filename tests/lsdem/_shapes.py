"""Test shapes with nodes placed for exact quadrature (the engine only needs the packed arrays).

``ring_sphere`` puts one node at the south pole and rings of nodes in equal-area zones around
it, so that a sphere pressed on a plane integrates the overlap exactly up to the zone crossing
the contact edge; its level set is the exact sphere distance.
"""

from dataclasses import dataclass
from functools import cache

import numpy as np

from lsdem import LevelSet, Shape, pack

GOLDEN = np.pi * (3.0 - np.sqrt(5.0))


@dataclass(frozen=True, eq=False)
class TestShape:
    level_set: LevelSet
    nodes: np.ndarray
    node_areas: np.ndarray
    volume: float
    inertia: np.ndarray
    bounding_radius: float


def ring_sphere(radius=0.01, spacing=None, du=2e-4, n_rings=100, per_ring=8, n_coarse=600):
    """Sphere with a pole node at (0, 0, -R) and ``n_rings`` rings of width ``du`` in cos(theta)."""
    R = float(radius)
    h = R / 10 if spacing is None else spacing
    ls = LevelSet.sphere(R, h, compensate=False)  # analytic nodes on the exact sphere
    pts, areas = [[0.0, 0.0, -R]], [2 * np.pi * R * R * du / 2]
    for k in range(1, n_rings + 1):
        u = -1.0 + k * du
        s = np.sqrt(1 - u * u)
        phi = 2 * np.pi * (np.arange(per_ring) + 0.5 * (k % 2)) / per_ring
        pts += list(np.column_stack([R * s * np.cos(phi), R * s * np.sin(phi), np.full(per_ring, R * u)]))
        areas += [2 * np.pi * R * R * du / per_ring] * per_ring
    u0 = -1.0 + (n_rings + 0.5) * du
    width = (1.0 - u0) / n_coarse
    u = u0 + width * (np.arange(n_coarse) + 0.5)
    s = np.sqrt(1 - u * u)
    phi = GOLDEN * np.arange(n_coarse)
    pts += list(np.column_stack([R * s * np.cos(phi), R * s * np.sin(phi), R * u]))
    areas += [2 * np.pi * R * R * width] * n_coarse
    return TestShape(
        ls, np.array(pts), np.array(areas), 4 / 3 * np.pi * R**3, np.full(3, 8 / 15 * np.pi * R**5), R * 1.0000001
    )


def fibonacci_sphere(radius=0.01, n=1000, spacing=None):
    """Sphere with ``n`` Fibonacci nodes of equal area (the first one at the south pole)."""
    R = float(radius)
    h = R / 10 if spacing is None else spacing
    k = np.arange(n)
    u = -1 + 2 * k / (n - 1)
    s = np.sqrt(np.clip(1 - u * u, 0, None))
    pts = np.column_stack([R * s * np.cos(GOLDEN * k), R * s * np.sin(GOLDEN * k), R * u])
    return TestShape(
        LevelSet.sphere(R, h, compensate=False),
        pts,
        np.full(n, 4 * np.pi * R * R / n),
        4 / 3 * np.pi * R**3,
        np.full(3, 8 / 15 * np.pi * R**5),
        R * 1.0000001,
    )


def box_shape(half=(0.01, 0.01, 0.004), spacing=0.001, nodes_per_face_side=12):
    """Axis-aligned box with nodes on a regular grid on every face (exact face-area weights).

    The level set is the exact box distance (inside: minus the distance to the nearest face).
    """
    a = np.asarray(half, dtype=float)
    pad = 3
    n = np.ceil(a / spacing).astype(int) + pad
    axes = [spacing * np.arange(-n[i], n[i] + 1) for i in range(3)]
    P = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
    q = np.abs(P) - a
    outside = np.linalg.norm(np.maximum(q, 0), axis=-1)
    inside = np.minimum(q.max(axis=-1), 0)
    ls = LevelSet(outside + inside, -n * spacing, spacing)
    pts, areas = [], []
    m = nodes_per_face_side
    for ax in range(3):
        b, c = [i for i in range(3) if i != ax]
        gb = (np.arange(m) + 0.5) / m * 2 * a[b] - a[b]
        gc = (np.arange(m) + 0.5) / m * 2 * a[c] - a[c]
        B, Cc = np.meshgrid(gb, gc, indexing="ij")
        for sgn in (-1, 1):
            p = np.zeros((m * m, 3))
            p[:, ax] = sgn * a[ax]
            p[:, b] = B.ravel()
            p[:, c] = Cc.ravel()
            pts.append(p)
            areas.append(np.full(m * m, 4 * a[b] * a[c] / (m * m)))
    V = 8 * a.prod()
    inertia = V / 3 * np.array([a[1] ** 2 + a[2] ** 2, a[0] ** 2 + a[2] ** 2, a[0] ** 2 + a[1] ** 2])
    return TestShape(ls, np.concatenate(pts), np.concatenate(areas), V, inertia, float(np.linalg.norm(a)) * 1.0000001)


def ellipsoid_shape(semi=(0.02, 0.012, 0.008), spacing=None, n_nodes=400, seed=0):
    """Ellipsoid built by the library's own Shape (principal frame)."""
    h = min(semi) / 8 if spacing is None else spacing
    return Shape.from_level_set(LevelSet.ellipsoid(semi, h), n_nodes, seed=seed)


def packed_of(*shapes):
    return pack(shapes)


def great_circle_sphere(radius=0.01, n_circle=4000, n_coarse=600, spacing=None):
    """Sphere with ``n_circle`` nodes on the great circle y = 0 and ``n_coarse`` Fibonacci nodes.

    A sphere rolling about the y axis on a plane always has a circle node within
    ``pi R / n_circle`` of the lowest point, so node-based contact sees an almost perfectly round
    rolling profile (height ripple ``R (pi / n_circle)^2 / 2``). Every node gets the mean area.
    """
    R = float(radius)
    h = R / 10 if spacing is None else spacing
    a = 2 * np.pi * (np.arange(n_circle) + 0.5) / n_circle
    circle = np.column_stack([R * np.sin(a), np.zeros(n_circle), -R * np.cos(a)])
    k = np.arange(n_coarse)
    u = -1 + 2 * (k + 0.5) / n_coarse
    s = np.sqrt(1 - u * u)
    coarse = np.column_stack([R * s * np.cos(GOLDEN * k), R * s * np.sin(GOLDEN * k), R * u])
    pts = np.concatenate([circle, coarse])
    return TestShape(
        LevelSet.sphere(R, h, compensate=False),
        pts,
        np.full(len(pts), 4 * np.pi * R * R / len(pts)),
        4 / 3 * np.pi * R**3,
        np.full(3, 8 / 15 * np.pi * R**5),
        R * 1.0000001,
    )


def u_shape(n_nodes=1500, spacing=0.0005, seed=0):
    """A U-shaped (non-convex) grain: a bar x in [-10, 10] mm, z in [4, 8] mm on two legs
    x in +-[6, 10] mm, z in [-8, 8] mm, y in [-4, 4] mm, built by the library's own Shape
    (principal frame; ``shape.pose`` maps it to the design frame above).
    """

    def boxes(p):
        def box(c, half):
            q = np.abs(p - np.asarray(c)) - np.asarray(half)
            return np.maximum(np.maximum(q[..., 0], q[..., 1]), q[..., 2])

        bar = box((0.0, 0.0, 0.006), (0.01, 0.004, 0.002))
        left = box((-0.008, 0.0, 0.0), (0.002, 0.004, 0.008))
        right = box((0.008, 0.0, 0.0), (0.002, 0.004, 0.008))
        return np.minimum(np.minimum(bar, left), right)

    ls = LevelSet.from_implicit(boxes, (-0.0105, -0.0045, -0.0085), (0.0105, 0.0045, 0.0085), spacing)
    return Shape.from_level_set(ls, n_nodes, seed=seed)


@cache
def two_ellipsoids():
    """Packed library of two ellipsoids (300 and 200 nodes), shared by the contact-loop tests."""
    return packed_of(
        ellipsoid_shape((0.02, 0.012, 0.008), n_nodes=300, seed=1),
        ellipsoid_shape((0.012, 0.01, 0.009), n_nodes=200, seed=2),
    )
