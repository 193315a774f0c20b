"""Mass properties (per unit density) of a level set, and of a surface mesh as a cross-check.

The body of a level set is the region where the trilinear interpolant of its grid is negative,
the one contact detection sees. Its integrals are taken over the smooth field that interpolant
follows (:func:`lsdem.shapes.curvature.smooth_samples`: the signed distance itself for grids built
by the :class:`lsdem.LevelSet` constructors, which compensate the interpolation's curvature bias).

Volume integrals over the body are grid sums weighted by a smoothed Heaviside of -phi,
``H_eps(s) = 1/2 (1 + s/eps + sin(pi s/eps)/pi)`` for ``|s| < eps``. Smoothing over a band of
half-width eps is insensitive to where the surface cuts the cells, but on a curved surface it
changes an integral by a series in even powers of eps (odd moments of ``H_eps - H`` against the
integrand and the area of the parallel surfaces along the normal). The ``eps**2`` and ``eps**4``
terms are removed by Richardson extrapolation over three band widths, ``h``, ``2 h`` and ``3 h``, with the weights of the
Lagrange polynomial in ``eps**2`` evaluated at 0 (3/2, -3/5, 1/10). With the two widths ``h`` and
``2 h`` alone the ``eps**4`` term leaves the second moments of a sphere of radius ``R`` short by
``0.8 (h / R)**4`` (1 % at R = 3 h; measured 1.3 %); the third width brings that to 0.3 %.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .curvature import smooth_samples

if TYPE_CHECKING:
    import trimesh

#: Half-widths of the smoothed Heavisides combined by Richardson extrapolation, in spacings.
HEAVISIDE_WIDTHS = (1.0, 2.0, 3.0)

#: Half-widths of the two smoothed deltas of the surface area, in spacings. The area of parallel
#: surfaces is quadratic in the offset, so the eps**2 term is the only one to remove.
DELTA_WIDTHS = (1.0, 2.0)


def richardson_weights(widths) -> np.ndarray:
    """Weights that cancel every power ``eps**2, eps**4, ...`` below ``eps**(2 len(widths))``:
    the Lagrange basis polynomials in ``eps**2`` through the ``widths``, evaluated at 0."""
    x = np.asarray(widths, dtype=np.float64) ** 2
    return np.array([np.prod([x[j] / (x[j] - x[i]) for j in range(len(x)) if j != i]) for i in range(len(x))])


@dataclass(frozen=True)
class MassProperties:
    """Volume, centre of mass and inertia tensor of a body of unit density.

    Attributes
    ----------
    volume : float
        Volume (length^3).
    centroid : ndarray, shape (3,)
        Centre of mass (length).
    inertia : ndarray, shape (3, 3)
        Inertia tensor about the centre of mass, per unit density (length^5).
    """

    volume: float
    centroid: np.ndarray
    inertia: np.ndarray

    def principal(self) -> tuple[np.ndarray, np.ndarray]:
        """Principal moments, ascending, and the rotation whose columns are the principal axes.

        The rotation is proper (det = +1); each axis is signed so that its largest component is
        positive, which makes the frame reproducible.

        Returns
        -------
        moments : ndarray, shape (3,)
        axes : ndarray, shape (3, 3)
            ``axes[:, i]`` is the i-th principal axis; x_source = axes @ x_principal.
        """
        inertia = 0.5 * (self.inertia + self.inertia.T)
        diagonal = np.diag(inertia)
        if np.abs(inertia - np.diag(diagonal)).max() <= 1e-9 * np.abs(diagonal).max():
            # already principal: keep the input axes (eigh would pick arbitrary axes in a
            # degenerate subspace, e.g. for a sphere, and force a needless re-sampling)
            ties = np.round(diagonal / np.abs(diagonal).max(), 9)  # equal moments keep their order
            order = np.argsort(ties, kind="stable")
            moments, axes = diagonal[order], np.eye(3)[:, order]
        else:
            moments, axes = np.linalg.eigh(inertia)
        for i in range(3):
            if axes[np.argmax(np.abs(axes[:, i])), i] < 0:
                axes[:, i] = -axes[:, i]
        if np.linalg.det(axes) < 0:
            axes[:, 2] = -axes[:, 2]
        return moments, axes


def smoothed_heaviside(s: np.ndarray, eps: float) -> np.ndarray:
    """Smoothed step H_eps(s), 0 below -eps, 1 above eps."""
    t = np.clip(s / eps, -1.0, 1.0)
    return 0.5 * (1.0 + t + np.sin(np.pi * t) / np.pi)


def volume_weights(level_set) -> np.ndarray:
    """Volume of the body carried by each grid node, shape (nx, ny, nz) (length^3): the
    extrapolated smoothed Heaviside of the smooth field the grid represents, times ``h**3``."""
    h = level_set.spacing
    s = -smooth_samples(level_set.phi, h)
    w = sum(c * smoothed_heaviside(s, e * h) for c, e in zip(richardson_weights(HEAVISIDE_WIDTHS), HEAVISIDE_WIDTHS))
    return w * h**3


def level_set_volume(level_set) -> float:
    """Volume of the body of a :class:`lsdem.LevelSet` (length^3)."""
    return float(volume_weights(level_set).sum())


def level_set_mass_properties(level_set) -> MassProperties:
    """Mass properties of the body of a :class:`lsdem.LevelSet` (its trilinear interpolant
    negative), unit density."""
    w = volume_weights(level_set)
    x, y, z = level_set.node_coordinates()
    volume = float(w.sum())
    # separable sums: reduce over the other two axes first
    wx, wy, wz = w.sum(axis=(1, 2)), w.sum(axis=(0, 2)), w.sum(axis=(0, 1))
    c = np.array([wx @ x, wy @ y, wz @ z]) / volume
    xc, yc, zc = x - c[0], y - c[1], z - c[2]
    sxx = wx @ xc**2
    syy = wy @ yc**2
    szz = wz @ zc**2
    sxy = xc @ w.sum(axis=2) @ yc
    sxz = xc @ w.sum(axis=1) @ zc
    syz = yc @ w.sum(axis=0) @ zc
    second = np.array([[sxx, sxy, sxz], [sxy, syy, syz], [sxz, syz, szz]])
    inertia = np.trace(second) * np.eye(3) - second
    return MassProperties(volume, c, inertia)


def mesh_mass_properties(mesh: trimesh.Trimesh) -> MassProperties:
    """Mass properties of a closed, outward-oriented triangle mesh (divergence theorem)."""
    import trimesh

    props = trimesh.triangles.mass_properties(mesh.triangles, density=1.0)
    return MassProperties(float(props.volume), np.asarray(props.center_mass), np.asarray(props.inertia))


def smoothed_delta(s: np.ndarray, eps: float) -> np.ndarray:
    """Smoothed Dirac delta, the derivative of :func:`smoothed_heaviside`."""
    return np.where(np.abs(s) < eps, (1.0 + np.cos(np.pi * s / eps)) / (2.0 * eps), 0.0)


def level_set_surface_area(level_set) -> float:
    """Area of the surface of the body, ``integral delta(phi) |grad phi| dV`` over the same smooth
    field as the volume integrals, with Richardson extrapolation over the band widths
    ``DELTA_WIDTHS`` (length^2)."""
    h = level_set.spacing
    phi = smooth_samples(level_set.phi, h)
    grad = np.linalg.norm(np.stack(np.gradient(phi, h)), axis=0)
    w = sum(c * smoothed_delta(phi, e * h) for c, e in zip(richardson_weights(DELTA_WIDTHS), DELTA_WIDTHS))
    return float((w * grad).sum() * h**3)
