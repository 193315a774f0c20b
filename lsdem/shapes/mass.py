"""Mass properties (per unit density) of a level set, and of a surface mesh as a cross-check.

Volume integrals over the body are grid sums weighted by a smoothed Heaviside of -phi,
``H_eps(s) = 1/2 (1 + s/eps + sin(pi s/eps)/pi)`` for ``|s| < eps``. Smoothing over a band of
half-width eps is insensitive to where the surface cuts the cells, but on a curved surface it
overestimates every integral by a term proportional to ``eps**2 * curvature``. That term is
removed by Richardson extrapolation in the band width: the weight is
``(4 H_h - H_2h) / 3``, which leaves errors of order 1e-4 on a sphere of radius 10 h.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

#: Half-widths of the two smoothed Heavisides combined by Richardson extrapolation, in spacings.
HEAVISIDE_WIDTHS = (1.0, 2.0)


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


def level_set_mass_properties(level_set) -> MassProperties:
    """Mass properties of the region phi < 0 of a :class:`lsdem.LevelSet`, unit density."""
    h = level_set.spacing
    s = -level_set.phi.astype(np.float64)
    narrow, wide = HEAVISIDE_WIDTHS
    ratio = (wide / narrow) ** 2
    w = (ratio * smoothed_heaviside(s, narrow * h) - smoothed_heaviside(s, wide * h)) * (h**3 / (ratio - 1))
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
    props = trimesh.triangles.mass_properties(mesh.triangles, density=1.0)
    return MassProperties(float(props.volume), np.asarray(props.center_mass),
                          np.asarray(props.inertia))


def smoothed_delta(s: np.ndarray, eps: float) -> np.ndarray:
    """Smoothed Dirac delta, the derivative of :func:`smoothed_heaviside`."""
    return np.where(np.abs(s) < eps, (1.0 + np.cos(np.pi * s / eps)) / (2.0 * eps), 0.0)


def level_set_surface_area(level_set) -> float:
    """Area of the zero level set, ``integral delta(phi) |grad phi| dV``, with the same
    Richardson extrapolation in band width as the volume integrals (length^2)."""
    h = level_set.spacing
    phi = level_set.phi.astype(np.float64)
    grad = np.linalg.norm(np.stack(np.gradient(phi, h)), axis=0)
    narrow, wide = HEAVISIDE_WIDTHS
    ratio = (wide / narrow) ** 2
    w = (ratio * smoothed_delta(phi, narrow * h) - smoothed_delta(phi, wide * h)) / (ratio - 1)
    return float((w * grad).sum() * h**3)
