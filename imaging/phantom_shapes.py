"""Grain shapes for phantoms: body-frame signed-distance callables and posed grains.

A phantom grain is any callable ``phi(points_xyz) -> (n,)`` that returns a signed distance
(negative inside) for points given in the grain's *body frame*, plus a pose. The analytic shapes
here (sphere, ellipsoid, superellipsoid, blocky grain) are such callables; a level-set particle
from a library can be rendered the same way by wrapping its trilinear interpolation.

Exact signed distances are only cheap for spheres. The other shapes use the first-order estimate
``(G - 1) / |grad G|`` of a gauge function ``G`` (homogeneous of degree 1, ``G = 1`` on the
surface). For a convex shape it never exceeds the true distance outside and is exact to first
order at the surface, which is what rendering (partial volume near the surface) and the
nearest-distance cut between touching grains need.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np
from scipy.spatial.transform import Rotation
from scipy.special import beta

from lsdem.errors import ShapeError

__all__ = ["Grain", "Sphere", "Ellipsoid", "Superellipsoid", "Blocky", "random_rotation"]

_TINY = 1e-30


def _points(points_xyz) -> np.ndarray:
    p = np.asarray(points_xyz, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ShapeError(f"points must have shape (n, 3) in (x, y, z); got {p.shape}")
    return p


def _positive_axes(semi_axes, name: str) -> np.ndarray:
    a = np.asarray(semi_axes, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise ShapeError(f"{name} semi_axes must be 3 finite positive lengths; got {semi_axes!r}")
    return a


@dataclass(frozen=True)
class Sphere:
    """Sphere of given radius centred on the body origin; exact signed distance.

    Parameters
    ----------
    radius : float
        Radius, in physical length units.
    """

    radius: float

    def __post_init__(self):
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ShapeError(f"Sphere radius must be finite and positive; got {self.radius!r}")

    def __call__(self, points_xyz) -> np.ndarray:
        """Signed distance (n,) of body-frame points (n, 3), negative inside."""
        return np.linalg.norm(_points(points_xyz), axis=1) - self.radius

    @property
    def bounding_radius(self) -> float:
        """Radius of a sphere about the body origin enclosing the shape."""
        return float(self.radius)

    @property
    def half_extents(self) -> np.ndarray:
        """Half sizes (3,) of a body-frame box enclosing the shape."""
        return np.full(3, float(self.radius))

    def scaled(self, factor: float) -> Sphere:
        """The same shape enlarged by `factor` about the body origin."""
        return Sphere(self.radius * factor)

    def distance_family(self, points_xyz) -> Callable[[float], np.ndarray]:
        """``f(s)``: signed distance (n,) of the points (n, 3) to the shape scaled by `s`."""
        r = np.linalg.norm(_points(points_xyz), axis=1)
        return lambda s: r - s * self.radius

    @property
    def volume(self) -> float:
        """Analytic volume, units**3."""
        return 4.0 / 3.0 * np.pi * self.radius**3


@dataclass(frozen=True)
class Superellipsoid:
    """Barr superellipsoid ``(|x/a|^(2/e2) + |y/b|^(2/e2))^(e2/e1) + |z/c|^(2/e1) <= 1``.

    Parameters
    ----------
    semi_axes : sequence of 3 floats
        Semi-axes (a, b, c) along body x, y, z, physical length units.
    e1, e2 : float
        Shape exponents in (0, 2] (convex range): 1 gives an ellipsoid, small values a box with
        rounded edges; `e1` acts along z, `e2` in the x-y plane.
    """

    semi_axes: tuple
    e1: float = 1.0
    e2: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "semi_axes", tuple(_positive_axes(self.semi_axes, "Superellipsoid")))
        for name in ("e1", "e2"):
            e = getattr(self, name)
            if not (np.isfinite(e) and 0.05 <= e <= 2.0):
                raise ShapeError(f"Superellipsoid {name} must lie in [0.05, 2] (convex); got {e!r}")

    def gauge(self, points_xyz) -> tuple[np.ndarray, np.ndarray]:
        """Gauge G (n,) (1 on the surface, degree-1 homogeneous) and |grad G| (n,) of body points."""
        a, b, c = self.semi_axes
        return _superellipsoid_gauge(_points(points_xyz), a, b, c, float(self.e1), float(self.e2))

    def __call__(self, points_xyz) -> np.ndarray:
        """First-order signed distance (n,) of body-frame points (n, 3), negative inside."""
        return self.distance_family(points_xyz)(1.0)

    def distance_family(self, points_xyz) -> Callable[[float], np.ndarray]:
        """``f(s)``: signed distance (n,) of the points (n, 3) to the shape scaled by `s`.

        The gauge is homogeneous of degree 1 and its gradient of degree 0, so the scaled shape's
        estimate is ``(G - s) / |grad G|``: one evaluation serves every scale.
        """
        G, gnorm = self.gauge(points_xyz)
        # |grad G| >= 1 / R_max for a convex gauge (grad G . x = G), which bounds the estimate
        # at the centre, where the gradient is undefined.
        gnorm = np.maximum(gnorm, 1.0 / self.bounding_radius)
        return lambda s: (G - s) / gnorm

    @property
    def half_extents(self) -> np.ndarray:
        """Half sizes (3,) of a body-frame box enclosing the shape (its semi-axes)."""
        return np.asarray(self.semi_axes, dtype=np.float64)

    @property
    def bounding_radius(self) -> float:
        """Radius of a sphere about the body origin enclosing the shape: the half diagonal of
        its bounding box (every superellipsoid with exponents in (0, 2] lies in that box)."""
        return float(np.linalg.norm(self.semi_axes))

    def scaled(self, factor: float) -> Superellipsoid:
        """The same shape enlarged by `factor` about the body origin."""
        return type(self)(tuple(np.asarray(self.semi_axes) * factor), self.e1, self.e2)

    @property
    def volume(self) -> float:
        """Analytic volume, units**3 (Jaklic et al. 2000, eq. 2.60)."""
        a, b, c = self.semi_axes
        e1, e2 = self.e1, self.e2
        return float(2.0 * a * b * c * e1 * e2 * beta(e1 / 2.0 + 1.0, e1) * beta(e2 / 2.0, e2 / 2.0))


@dataclass(frozen=True)
class Ellipsoid(Superellipsoid):
    """Ellipsoid with semi-axes (a, b, c) along body x, y, z (superellipsoid with e1 = e2 = 1).

    Its signed-distance estimate ``|p/a| (|p/a| - 1) / |p/a^2|`` is exact on the surface and at
    the centre only for spheres; it is first-order accurate near the surface.
    """

    def __post_init__(self):
        object.__setattr__(self, "e1", 1.0)
        object.__setattr__(self, "e2", 1.0)
        super().__post_init__()

    def gauge(self, points_xyz):
        p = _points(points_xyz)
        a = np.asarray(self.semi_axes)
        G = np.linalg.norm(p / a, axis=1)
        gnorm = np.linalg.norm(p / a**2, axis=1) / np.maximum(G, _TINY)
        return G, gnorm

    @property
    def bounding_radius(self) -> float:
        return float(max(self.semi_axes))

    @property
    def volume(self) -> float:
        a, b, c = self.semi_axes
        return float(4.0 / 3.0 * np.pi * a * b * c)


@dataclass(frozen=True, eq=False)
class Blocky:
    """A blocky grain: a box-like superellipsoid with flat cuts whose edges are rounded.

    ``phi = smooth_max(phi_superellipsoid, n_i . p - d_i)`` over the cutting planes, with a
    polynomial smooth maximum of width `rounding` (it rounds the new edges).

    Parameters
    ----------
    body : Superellipsoid
        The uncut grain (small exponents give a block).
    normals : array_like, shape (k, 3)
        Outward unit normals of the cutting planes, body frame.
    offsets : array_like, shape (k,)
        Distance of each plane from the body origin, physical units (positive).
    rounding : float
        Width of the smooth maximum, physical units (roughly the radius of the rounded edges).
    """

    body: Superellipsoid
    normals: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    offsets: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rounding: float = 1.0

    def __post_init__(self):
        n = np.asarray(self.normals, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(self.offsets, dtype=np.float64).reshape(-1)
        if n.shape[0] != d.shape[0]:
            raise ShapeError(f"Blocky needs one offset per normal; got {n.shape[0]} and {d.shape[0]}")
        norms = np.linalg.norm(n, axis=1)
        if np.any(norms <= 0) or np.any(d <= 0) or not np.all(np.isfinite(d)):
            raise ShapeError("Blocky cut normals must be non-zero and offsets finite and positive")
        if not (np.isfinite(self.rounding) and self.rounding >= 0):
            raise ShapeError(f"Blocky rounding must be finite and >= 0; got {self.rounding!r}")
        n = n / norms[:, None]
        n.flags.writeable = False
        d.flags.writeable = False
        object.__setattr__(self, "normals", n)
        object.__setattr__(self, "offsets", d)

    def __call__(self, points_xyz) -> np.ndarray:
        """Signed-distance estimate (n,) of body-frame points (n, 3), negative inside."""
        return self.distance_family(points_xyz)(1.0)

    def distance_family(self, points_xyz) -> Callable[[float], np.ndarray]:
        """``f(s)``: signed distance (n,) of the points (n, 3) to the shape scaled by `s`."""
        p = _points(points_xyz)
        body = self.body.distance_family(p)
        return lambda s: _smooth_cuts(p, body(s), self.normals, self.offsets * s, self.rounding * s)

    @property
    def half_extents(self) -> np.ndarray:
        """Half sizes (3,) of a body-frame box enclosing the shape (that of the uncut body)."""
        return self.body.half_extents

    @property
    def bounding_radius(self) -> float:
        """Radius of a sphere about the body origin enclosing the shape (that of the uncut body:
        cuts and the smooth maximum only remove material)."""
        return self.body.bounding_radius

    def scaled(self, factor: float) -> Blocky:
        """The same shape enlarged by `factor` about the body origin."""
        return Blocky(self.body.scaled(factor), self.normals, self.offsets * factor, self.rounding * factor)


@dataclass(frozen=True, eq=False)
class Grain:
    """A grain placed in a scan: body-frame signed distance plus pose.

    Scan-frame points are ``x = rotation @ x_body + translation`` (physical (x, y, z)).

    Parameters
    ----------
    phi : callable
        ``phi(points_xyz (n, 3)) -> (n,)`` signed distance in the body frame, negative inside,
        physical length units.
    rotation : array_like, shape (3, 3)
        Proper rotation matrix, body to scan frame.
    translation : array_like, shape (3,)
        Position of the body origin in the scan frame, physical (x, y, z).
    bounding_radius : float
        Radius of a sphere about the body origin enclosing the grain, physical units.
    kind : str
        Free label of the shape family ("sphere", "ellipsoid", ...).
    params : dict
        Shape parameters, for the record.
    half_extents : array_like, shape (3,), optional
        Half sizes of a body-frame box enclosing the grain, physical units; tightens the region
        evaluated when rendering. Default: the bounding sphere's.
    """

    phi: Callable[[np.ndarray], np.ndarray]
    rotation: np.ndarray
    translation: np.ndarray
    bounding_radius: float
    kind: str = "custom"
    params: dict[str, Any] = field(default_factory=dict)
    half_extents: np.ndarray | None = None

    def __post_init__(self):
        if not callable(self.phi):
            raise ShapeError(f"Grain phi must be callable; got {type(self.phi).__name__}")
        r = np.array(self.rotation, dtype=np.float64)
        if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-8) or np.linalg.det(r) < 0:
            raise ShapeError(f"Grain rotation must be a proper 3x3 rotation matrix; got {self.rotation!r}")
        t = np.array(self.translation, dtype=np.float64).reshape(-1)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise ShapeError(f"Grain translation must be 3 finite values (x, y, z); got {self.translation!r}")
        if not (np.isfinite(self.bounding_radius) and self.bounding_radius > 0):
            raise ShapeError(f"Grain bounding_radius must be finite and positive; got {self.bounding_radius!r}")
        if self.half_extents is None:
            h = np.full(3, float(self.bounding_radius))
        else:
            h = np.array(self.half_extents, dtype=np.float64).reshape(-1)
            if h.shape != (3,) or not np.all(np.isfinite(h)) or np.any(h <= 0):
                raise ShapeError(f"Grain half_extents must be 3 finite positive lengths; got {self.half_extents!r}")
        r.flags.writeable = False
        t.flags.writeable = False
        h.flags.writeable = False
        object.__setattr__(self, "half_extents", h)
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation", t)
        object.__setattr__(self, "bounding_radius", float(self.bounding_radius))

    @property
    def scan_half_extents(self) -> np.ndarray:
        """Half sizes (3,) along scan x, y, z of an axis-aligned box enclosing the grain."""
        return np.minimum(np.abs(self.rotation) @ self.half_extents, self.bounding_radius)

    def to_body(self, points_xyz) -> np.ndarray:
        """Body-frame coordinates (n, 3) of scan-frame points (n, 3)."""
        # Row vectors: x_body = R^T (x - t)  <=>  (x - t) @ R.
        return (_points(points_xyz) - self.translation) @ self.rotation

    def signed_distance(self, points_xyz) -> np.ndarray:
        """Signed distance (n,) of scan-frame points (n, 3), negative inside."""
        return np.asarray(self.phi(self.to_body(points_xyz)), dtype=np.float64).reshape(-1)


@numba.njit(cache=True, fastmath=True)
def _superellipsoid_gauge(p, a, b, c, e1, e2):
    # Powers as exp/log of shared logarithms: 4 exp + 4 log per point instead of 8 pow.
    n = p.shape[0]
    G = np.empty(n)
    gnorm = np.empty(n)
    r2 = 2.0 / e2
    r1 = 2.0 / e1
    q = e2 / e1
    for i in range(n):
        u = abs(p[i, 0]) / a
        v = abs(p[i, 1]) / b
        w = abs(p[i, 2]) / c
        ur = np.exp(r2 * np.log(u)) if u > 0.0 else 0.0
        vr = np.exp(r2 * np.log(v)) if v > 0.0 else 0.0
        wr = np.exp(r1 * np.log(w)) if w > 0.0 else 0.0
        A = ur + vr
        Aq = np.exp(q * np.log(A)) if A > 0.0 else 0.0
        F = Aq + wr
        if F <= _TINY:
            # The centre: the gradient is undefined; the caller bounds |grad G| from below.
            G[i] = 0.0
            gnorm[i] = 0.0
            continue
        g = np.exp(0.5 * e1 * np.log(F))
        G[i] = g
        outer = 0.5 * e1 * g / F
        # dF/du = (2/e1) A^(e2/e1 - 1) u^(2/e2 - 1); zero on the axes.
        gx = 0.0
        gy = 0.0
        if A > 0.0:
            inner = r1 * Aq / A
            if u > 0.0:
                gx = inner * ur / (u * a)
            if v > 0.0:
                gy = inner * vr / (v * b)
        gz = r1 * wr / (w * c) if w > 0.0 else 0.0
        gnorm[i] = outer * np.sqrt(gx * gx + gy * gy + gz * gz)
    return G, gnorm


@numba.njit(cache=True)
def _smooth_cuts(p, phi, normals, offsets, k):
    # Polynomial smooth maximum (C1) of phi and each plane n.p - d; it equals max() where the
    # two differ by more than k, and rounds the new edges with a radius of about k.
    out = phi.copy()
    for i in range(p.shape[0]):
        f = out[i]
        for j in range(normals.shape[0]):
            plane = p[i, 0] * normals[j, 0] + p[i, 1] * normals[j, 1] + p[i, 2] * normals[j, 2] - offsets[j]
            if k > 0.0:
                h = min(max(0.5 + 0.5 * (plane - f) / k, 0.0), 1.0)
                f = f * (1.0 - h) + plane * h + k * h * (1.0 - h)
            else:
                f = max(f, plane)
        out[i] = f
    return out


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A rotation matrix (3, 3) drawn uniformly from SO(3).

    A normalised 4-D Gaussian vector is a uniformly distributed unit quaternion.
    """
    return Rotation.from_quat(rng.normal(size=4)).as_matrix()
