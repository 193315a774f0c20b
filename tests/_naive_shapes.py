"""Independent references for the shape tests: plain numpy and scipy, no lsdem.

Every function here computes a quantity the library also computes (a distance, an area, a mask, a
statistic) by a different and simpler route, so that a test compares two independent answers:
closed-form formulas, brute-force searches over parametric surfaces, dense surface samples,
supersampled voxelisation, and step-function integrals written out by hand.
"""

from __future__ import annotations

import numpy as np
import scipy.ndimage as ndi
from scipy import optimize, special
from scipy.spatial import cKDTree


# ----------------------------------------------------------------------------- sampling
def fibonacci_sphere(n: int) -> np.ndarray:
    """``n`` nearly uniform unit vectors (golden-angle spiral), shape (n, 3)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    theta = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.stack([r * np.cos(theta), r * np.sin(theta), z], axis=1)


def random_rotation(seed: int) -> np.ndarray:
    """A rotation matrix from the QR decomposition of a Gaussian matrix (det = +1)."""
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def rotation_about(axis, angle: float) -> np.ndarray:
    """Rodrigues' formula: rotation by ``angle`` (rad) about ``axis``."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


# ----------------------------------------------------------------------------- ellipsoid
def ellipsoid_point(semi, lat, lon) -> np.ndarray:
    """Point of the ellipsoid at parametric latitude ``lat`` and longitude ``lon``."""
    a, b, c = semi
    return np.stack([a * np.cos(lat) * np.cos(lon), b * np.cos(lat) * np.sin(lon), c * np.sin(lat)], axis=-1)


def ellipsoid_distance_bruteforce(points, semi, n_lat: int = 90, n_lon: int = 180) -> np.ndarray:
    """Signed distance to the axis-aligned ellipsoid by minimising over the parametric angles.

    Each point starts from the nearest of a coarse (n_lat x n_lon) parametric sample and is
    refined by BFGS on ``|p - s(lat, lon)|^2`` with its analytic gradient. Slow (a Python loop),
    so call it on a few hundred points.
    """
    semi = np.asarray(semi, dtype=np.float64)
    points = np.atleast_2d(np.asarray(points, dtype=np.float64))
    lat, lon = np.meshgrid(
        np.linspace(-np.pi / 2, np.pi / 2, n_lat), np.linspace(-np.pi, np.pi, n_lon, endpoint=False), indexing="ij"
    )
    seeds = np.stack([lat.ravel(), lon.ravel()], axis=1)
    seed_dist, seed_idx = cKDTree(ellipsoid_point(semi, seeds[:, 0], seeds[:, 1])).query(points)
    a, b, c = semi
    out = np.empty(len(points))
    for n, p in enumerate(points):

        def f(t, p=p):
            cl, sl, co, so = np.cos(t[0]), np.sin(t[0]), np.cos(t[1]), np.sin(t[1])
            s = np.array([a * cl * co, b * cl * so, c * sl])
            d = s - p
            ds_dlat = np.array([-a * sl * co, -b * sl * so, c * cl])
            ds_dlon = np.array([-a * cl * so, b * cl * co, 0.0])
            return d @ d, np.array([2 * d @ ds_dlat, 2 * d @ ds_dlon])

        res = optimize.minimize(f, seeds[seed_idx[n]], jac=True, method="BFGS", options={"gtol": 1e-12})
        dist = np.sqrt(min(res.fun, seed_dist[n] ** 2))
        out[n] = -dist if np.sum((p / semi) ** 2) < 1.0 else dist
    return out


def ellipsoid_surface_points(semi, n: int, seed: int = 0) -> np.ndarray:
    """About ``n`` points uniformly distributed by area on the axis-aligned ellipsoid, (m, 3).

    Uniform points u on the unit sphere mapped to ``semi * u`` are kept with probability
    ``|u / semi| min(semi)``: the area element of that map is proportional to ``|u / semi|``.
    """
    semi = np.asarray(semi, dtype=np.float64)
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(int(2 * n / (semi.min() * np.linalg.norm(1 / semi) / np.sqrt(3))), 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    keep = rng.uniform(size=len(u)) < np.linalg.norm(u / semi, axis=1) * semi.min()
    return (u[keep] * semi)[:n]


def ellipsoid_volume(semi) -> float:
    a, b, c = semi
    return 4.0 / 3.0 * np.pi * a * b * c


def ellipsoid_inertia(semi) -> np.ndarray:
    """Principal moments per unit density about x, y, z: V (b^2 + c^2) / 5, ..."""
    a, b, c = semi
    return ellipsoid_volume(semi) / 5.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])


def ellipsoid_area(semi) -> float:
    """Exact surface area (Legendre's form with incomplete elliptic integrals F and E)."""
    a, b, c = sorted((float(s) for s in semi), reverse=True)
    if a == c:
        return 4.0 * np.pi * a * a
    phi = np.arccos(c / a)
    m = (a * a * (b * b - c * c)) / (b * b * (a * a - c * c))
    e_inc, f_inc = special.ellipeinc(phi, m), special.ellipkinc(phi, m)
    s = np.sin(phi)
    return float(2 * np.pi * c * c + 2 * np.pi * a * b / s * (e_inc * s**2 + f_inc * (1 - s**2)))


def ellipsoid_area_carlson(semi) -> float:
    """The same area from Carlson's symmetric integral, S = 4 pi a b c R_G(a^-2, b^-2, c^-2)."""
    a, b, c = semi
    return float(4 * np.pi * a * b * c * special.elliprg(a**-2.0, b**-2.0, c**-2.0))


# ----------------------------------------------------------------------------- superellipsoid
def superellipsoid_function(points, semi, exponents) -> np.ndarray:
    """Barr's inside-outside function F: < 1 inside, 1 on the surface. F(t p) = t^(2/e1) F(p)."""
    e1, e2 = exponents
    q = np.abs(np.asarray(points, dtype=np.float64) / np.asarray(semi, dtype=np.float64))
    return (q[..., 0] ** (2 / e2) + q[..., 1] ** (2 / e2)) ** (e2 / e1) + q[..., 2] ** (2 / e1)


def superellipsoid_gradient(points, semi, exponents) -> np.ndarray:
    """Analytic gradient of :func:`superellipsoid_function` (direction of the outward normal)."""
    e1, e2 = exponents
    semi = np.asarray(semi, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    q, s = np.abs(p / semi), np.sign(p)
    xy = q[..., 0] ** (2 / e2) + q[..., 1] ** (2 / e2)
    common = (2 / e1) * xy ** (e2 / e1 - 1)
    gx = common * q[..., 0] ** (2 / e2 - 1) * s[..., 0] / semi[0]
    gy = common * q[..., 1] ** (2 / e2 - 1) * s[..., 1] / semi[1]
    gz = (2 / e1) * q[..., 2] ** (2 / e1 - 1) * s[..., 2] / semi[2]
    return np.stack([gx, gy, gz], axis=-1)


def superellipsoid_surface(semi, exponents, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points of the analytic surface with unit outward normals.

    Radial projection of Fibonacci directions: F is homogeneous, so the surface point along
    direction d is ``d / F(d)^(e1/2)`` exactly.
    """
    d = fibonacci_sphere(n)
    points = d / superellipsoid_function(d, semi, exponents)[:, None] ** (exponents[0] / 2)
    normals = superellipsoid_gradient(points, semi, exponents)
    return points, normals / np.linalg.norm(normals, axis=1, keepdims=True)


def superellipsoid_volume(semi, exponents) -> float:
    """Closed-form volume by Beta functions: a cross-section at height z is the superellipse
    ``|u|^p + |v|^p <= r(z)^p`` (p = 2/e2) of area ``a b r^2 A_p``, ``A_p = (4/p) B(1/p, 1/p + 1)``,
    with ``r(z)^2 = (1 - |z/c|^(2/e1))^e1``; the z-integral is ``2 c (e1/2) B(e1/2, e1 + 1)``."""
    return float(superellipsoid_second_moments(semi, exponents)[0])


def superellipsoid_second_moments(semi, exponents):
    """Volume and ``(integral x^2, integral y^2, integral z^2)`` over the body, in closed form.

    With ``p = 2/e2``, ``q = 2/e1`` and the superellipse integrals of the unit cross-section
    ``A = (4/p) B(1/p, 1/p + 1)`` (area) and ``U = (4/p) B(3/p, 1/p + 1)`` (``integral u^2``):
    ``V = a b c A (2/q) B(1/q, e1 + 1)``, ``integral x^2 = a^3 b c U (2/q) B(1/q, 2 e1 + 1)`` (the
    section scales by ``r^2`` in area and ``r^2`` in ``x^2``), ``integral z^2 = a b c^3 A (2/q)
    B(3/q, e1 + 1)``.
    """
    a, b, c = (float(v) for v in semi)
    e1, e2 = (float(v) for v in exponents)
    p, q = 2.0 / e2, 2.0 / e1
    area = 4.0 / p * special.beta(1.0 / p, 1.0 / p + 1.0)
    u2 = 4.0 / p * special.beta(3.0 / p, 1.0 / p + 1.0)
    volume = a * b * c * area * 2.0 / q * special.beta(1.0 / q, e1 + 1.0)
    r4 = 2.0 / q * special.beta(1.0 / q, 2.0 * e1 + 1.0)
    second = np.array(
        [
            a**3 * b * c * u2 * r4,
            a * b**3 * c * u2 * r4,
            a * b * c**3 * area * 2.0 / q * special.beta(3.0 / q, e1 + 1.0),
        ]
    )
    return volume, second


def superellipsoid_inertia(semi, exponents) -> np.ndarray:
    """Principal moments per unit density about x, y, z (not sorted)."""
    _, (sx, sy, sz) = superellipsoid_second_moments(semi, exponents)
    return np.array([sy + sz, sx + sz, sx + sy])


class SampledSurface:
    """Brute-force signed distance to a densely sampled closed surface with known normals.

    The distance from q is ``(q - s) . n(s)`` with s the nearest sample: exact when s is the foot
    point, and off by about ``delta^2 * curvature / 2`` for a sample spacing delta.
    """

    def __init__(self, points: np.ndarray, normals: np.ndarray):
        self.points, self.normals = points, normals
        self.tree = cKDTree(points)
        nn, _ = self.tree.query(points, k=2)
        self.max_spacing = float(nn[:, 1].max())

    def signed_distance(self, queries: np.ndarray) -> np.ndarray:
        _, idx = self.tree.query(queries)
        return np.einsum("ij,ij->i", queries - self.points[idx], self.normals[idx])


# ----------------------------------------------------------------------------- torus, box, sphere
def torus_signed_distance(points, major: float, minor: float) -> np.ndarray:
    """Exact signed distance to the torus about z with radii R (major) and r (minor)."""
    p = np.asarray(points, dtype=np.float64)
    rho = np.hypot(p[..., 0], p[..., 1])
    return np.hypot(rho - major, p[..., 2]) - minor


def torus_area(major, minor) -> float:
    return 4.0 * np.pi**2 * major * minor


def torus_volume(major, minor) -> float:
    return 2.0 * np.pi**2 * major * minor**2


def torus_hull_volume(major, minor) -> float:
    """Volume of the convex hull of a torus: the torus plus the capped cylinder in its hole,
    pi (2 r R^2 + pi R r^2 + 4 r^3 / 3) (Pappus for the outer half of the tube)."""
    return float(np.pi * (2 * minor * major**2 + np.pi * major * minor**2 + 4 * minor**3 / 3))


def box_signed_distance(points, extents, rotation=np.eye(3), centre=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Exact signed distance to a box with edge lengths ``extents`` along the columns of
    ``rotation``, centred at ``centre``."""
    q = np.abs((np.asarray(points, dtype=np.float64) - centre) @ rotation) - 0.5 * np.asarray(extents)
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def sphere_signed_distance(points, radius, centre=(0.0, 0.0, 0.0)) -> np.ndarray:
    return np.linalg.norm(np.asarray(points, dtype=np.float64) - centre, axis=-1) - radius


# ----------------------------------------------------------------------------- voxel masks
def voxel_centres_xyz(shape_zyx, spacing_zyx, origin_zyx=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Physical (x, y, z) centres of every voxel of an image, shape (nz, ny, nx, 3)."""
    axes = [o + s * np.arange(n) for n, s, o in zip(shape_zyx, spacing_zyx, origin_zyx)]
    z, y, x = np.meshgrid(*axes, indexing="ij")
    return np.stack([x, y, z], axis=-1)


def partial_volume_mask(inside, shape_zyx, spacing_zyx, supersample: int = 4) -> np.ndarray:
    """Fraction of each voxel inside a region, by ``supersample**3`` sub-voxel samples.

    ``inside`` maps physical points (..., 3) in (x, y, z) order to booleans; voxel [k, j, i] is
    centred at (i sx, j sy, k sz).
    """
    centres = voxel_centres_xyz(shape_zyx, spacing_zyx)
    spacing_xyz = np.asarray(spacing_zyx, dtype=np.float64)[::-1]
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    fraction = np.zeros(shape_zyx)
    for ox in offsets:
        for oy in offsets:
            for oz in offsets:
                fraction += inside(centres + np.array([ox, oy, oz]) * spacing_xyz)
    return fraction / supersample**3


def rotated_superellipsoid_mask(semi, exponents, rotation, spacing_zyx, seed, supersample=4, margin=3):
    """Partial-volume mask (z, y, x) of a superellipsoid rotated by ``rotation`` (body to image
    frame) at a random sub-voxel offset, with ``margin`` voxels of background; and its centre
    (x, y, z)."""
    rng = np.random.default_rng(seed)
    semi = np.asarray(semi, dtype=np.float64)
    spacing_xyz = np.asarray(spacing_zyx, dtype=np.float64)[::-1]
    half_extent = np.abs(superellipsoid_surface(semi, exponents, 20000)[0] @ rotation.T).max(axis=0)
    n_xyz = np.ceil(2 * half_extent / spacing_xyz).astype(int) + 2 * margin + 1
    centre = 0.5 * (n_xyz - 1) * spacing_xyz + rng.uniform(-0.5, 0.5, 3) * spacing_xyz
    mask = partial_volume_mask(
        lambda p: superellipsoid_function((p - centre) @ rotation, semi, exponents) < 1.0,
        tuple(n_xyz[::-1]),
        spacing_zyx,
        supersample,
    )
    return mask, centre


def edt_signed_distance(mask_zyx, spacing_zyx) -> np.ndarray:
    """The plain signed distance of a binary mask: distance to the nearest background voxel centre
    inside (negative), to the nearest foreground voxel centre outside."""
    mask = np.asarray(mask_zyx, dtype=bool)
    return ndi.distance_transform_edt(~mask, sampling=spacing_zyx) - ndi.distance_transform_edt(
        mask, sampling=spacing_zyx
    )


# ----------------------------------------------------------------------------- contact with a plane
def ellipsoid_support(semi, normal) -> float:
    """Support function ``max_{x in E} x . n`` of the axis-aligned ellipsoid: ``|diag(semi) n|``."""
    return float(np.linalg.norm(np.asarray(semi, dtype=np.float64) * np.asarray(normal, dtype=np.float64)))


def ellipsoid_cap_volume(semi, normal, depth) -> float:
    """Volume of the ellipsoid beyond the plane ``x . n = support - depth``: the affine image of a
    unit-sphere cap of height ``depth / support``, ``a b c pi t^2 (1 - t/3)``."""
    t = depth / ellipsoid_support(semi, normal)
    return float(np.prod(semi) * np.pi * t * t * (1.0 - t / 3.0))


def penetration_below_plane(evaluate, normal, foot, depth, radius, column, spacing):
    """Depth of the deepest point, and volume, of a body beyond the plane through
    ``foot - depth * normal`` with outward normal ``-normal`` (the body presses on it along
    ``normal``).

    The body is ``evaluate(points)[0] < 0``. Columns along ``normal`` on a square lattice of
    pitch ``column`` within ``radius`` of ``foot`` (the body's extreme point in that direction) are
    searched, by bisection, for the outermost zero of ``evaluate`` between ``1.5 spacing`` beyond
    the foot and ``1.5 spacing`` below the plane; the heights above the plane give the deepest
    point (their maximum) and the volume (their positive part times the column area).
    """
    normal = np.asarray(normal, dtype=np.float64)
    e1 = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    g = np.arange(-radius, radius + 1e-12, column)
    u, v = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
    base = np.asarray(foot, dtype=np.float64) + u[:, None] * e1 + v[:, None] * e2
    lo = np.full(len(u), -depth - 1.5 * spacing)
    hi = np.full(len(u), 1.5 * spacing)
    hit = evaluate(base + lo[:, None] * normal)[0] < 0
    lo, hi, base = lo[hit], hi[hit], base[hit]
    if np.any(evaluate(base + hi[:, None] * normal)[0] <= 0):
        raise ValueError("the body reaches past the search range beyond the foot point")
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        inside = evaluate(base + mid[:, None] * normal)[0] < 0
        lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
    height = 0.5 * (lo + hi) + depth
    return float(height.max()), float(np.sum(np.maximum(height, 0.0)) * column**2)


# ----------------------------------------------------------------------------- statistics
def ecdf(sample, x, weights=None) -> np.ndarray:
    """Right-continuous empirical CDF of ``sample`` (optionally weighted) evaluated at ``x``."""
    sample = np.asarray(sample, dtype=np.float64)
    w = np.ones_like(sample) if weights is None else np.asarray(weights, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    return np.array([w[sample <= xi].sum() for xi in x]) / w.sum()


def area_between_ecdfs(a, b, weights_a=None, weights_b=None) -> float:
    """``integral |F_a - F_b| dx`` as a sum of rectangles between consecutive jump points."""
    knots = np.unique(np.concatenate([np.asarray(a, float), np.asarray(b, float)]))
    fa, fb = ecdf(a, knots[:-1], weights_a), ecdf(b, knots[:-1], weights_b)
    return float(np.sum(np.abs(fa - fb) * np.diff(knots)))


def ks_statistic(a, b) -> float:
    """``sup |F_a - F_b|``: both ECDFs are steps, so the supremum is taken at a sample point."""
    knots = np.unique(np.concatenate([np.asarray(a, float), np.asarray(b, float)]))
    return float(np.max(np.abs(ecdf(a, knots) - ecdf(b, knots))))


def nearest_neighbour_distances(points) -> np.ndarray:
    """Distance from each point to its nearest other point, by the full distance matrix."""
    p = np.asarray(points, dtype=np.float64)
    d2 = np.sum((p[:, None, :] - p[None, :, :]) ** 2, axis=-1)
    np.fill_diagonal(d2, np.inf)
    return np.sqrt(d2.min(axis=1))


# ----------------------------------------------------------------------------- trilinear interpolation
def trilinear(phi, origin, spacing, points) -> tuple[np.ndarray, np.ndarray]:
    """Trilinear value and gradient of a grid ``phi[i, j, k]`` at ``origin + (i, j, k) h``, for
    points inside the grid box, written out as the sum over the 8 cell corners."""
    phi = np.asarray(phi, dtype=np.float64)
    u = (np.asarray(points, dtype=np.float64) - origin) / spacing
    dims = np.array(phi.shape)
    i0 = np.clip(np.floor(u).astype(int), 0, dims - 2)
    t = u - i0
    value = np.zeros(len(u))
    grad = np.zeros((len(u), 3))
    for cx in (0, 1):
        for cy in (0, 1):
            for cz in (0, 1):
                c = phi[i0[:, 0] + cx, i0[:, 1] + cy, i0[:, 2] + cz]
                w = [t[:, a] if bit else 1.0 - t[:, a] for a, bit in enumerate((cx, cy, cz))]
                dw = [np.ones(len(u)) if bit else -np.ones(len(u)) for bit in (cx, cy, cz)]
                value += c * w[0] * w[1] * w[2]
                grad[:, 0] += c * dw[0] * w[1] * w[2]
                grad[:, 1] += c * w[0] * dw[1] * w[2]
                grad[:, 2] += c * w[0] * w[1] * dw[2]
    return value, grad / spacing
