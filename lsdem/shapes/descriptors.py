"""Shape descriptors of a particle in its principal frame.

Definitions (V volume, A surface area, all from the level set):

- ``equivalent_diameter`` D = (6 V / pi)^(1/3).
- ``sphericity`` (Wadell) = pi^(1/3) (6 V)^(2/3) / A; 1 for a sphere.
- ``length_L >= length_I >= length_S``: edge lengths of the box aligned with the principal axes of
  inertia that encloses the surface (for an ellipsoid, twice its semi-axes).
- ``elongation`` = I / L and ``flatness`` = S / I (1 for equant grains).
- ``zingg_class``: Zingg's four classes with thresholds 2/3: "equant" (I/L > 2/3, S/I > 2/3),
  "oblate" (I/L > 2/3, S/I <= 2/3), "prolate" (I/L <= 2/3, S/I > 2/3), "bladed" (both <= 2/3).
- ``convexity`` = V_surface / V_hull of the marching-cubes surface and its convex hull (<= 1).
- ``roundness``: a 3-D analogue of Wadell's roundness (mean radius of curvature of the corners over
  the radius of the largest inscribed sphere). The corners are the surface nodes whose largest
  principal curvature k_max exceeds 1 / R_ins (sharper than the inscribed sphere); roundness is
  the area-weighted mean of 1 / (k_max R_ins) over those nodes, and 1 when there are none. It is 1
  for a sphere and tends to 0 for sharp-edged grains; curvature is measured from the level set,
  so radii below about one grid spacing are not resolved.
- ``inscribed_radius`` R_ins = -min(phi); ``bounding_radius`` the radius of the sphere about the
  centre of mass that encloses the surface and the nodes.
"""

from __future__ import annotations

import numpy as np
import scipy.ndimage as ndi
from scipy.spatial import ConvexHull

#: Zingg's class boundary for I/L and S/I.
ZINGG_THRESHOLD = 2.0 / 3.0

#: Names of the dimensionless shape descriptors (used by the polydispersity measure).
SHAPE_DESCRIPTORS = ("sphericity", "elongation", "flatness", "convexity", "roundness")


def zingg_class(elongation: float, flatness: float) -> str:
    """Zingg class from I/L and S/I."""
    if elongation > ZINGG_THRESHOLD:
        return "equant" if flatness > ZINGG_THRESHOLD else "oblate"
    return "prolate" if flatness > ZINGG_THRESHOLD else "bladed"


def principal_curvatures_max(level_set, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Largest principal curvature (1/length, positive where convex) at surface points.

    The Hessian of phi is taken by central differences on the grid and interpolated trilinearly;
    its restriction to the tangent plane has the principal curvatures as eigenvalues.
    """
    h = level_set.spacing
    phi = level_set.phi.astype(np.float64)
    first = np.gradient(phi, h)
    coords = ((points - level_set.origin) / h).T
    hess = np.empty((len(points), 3, 3))
    for a in range(3):
        second = np.gradient(first[a], h)
        for b in range(a, 3):
            hess[:, a, b] = hess[:, b, a] = ndi.map_coordinates(second[b], coords, order=1, mode="nearest")
    proj = np.eye(3) - normals[:, :, None] * normals[:, None, :]
    tangent = proj @ hess @ proj
    return np.linalg.eigvalsh(tangent)[:, -1]


def compute_descriptors(volume: float, area: float, level_set, mesh, nodes) -> dict:
    """All descriptors of a shape in its principal frame.

    Parameters
    ----------
    volume, area : float
        From the level set (length^3, length^2).
    level_set : LevelSet
        Body-frame field.
    mesh : trimesh.Trimesh
        Its marching-cubes surface.
    nodes : SurfaceNodes
        Its surface nodes.

    Returns
    -------
    dict
        Float descriptors named as in the module docstring, plus ``zingg_class`` (str).
    """
    d_eq = (6.0 * volume / np.pi) ** (1.0 / 3.0)
    sphericity = np.pi ** (1.0 / 3.0) * (6.0 * volume) ** (2.0 / 3.0) / area
    extent = mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0)
    big, mid, small = np.sort(extent)[::-1]
    elongation, flatness = mid / big, small / mid
    hull_volume = ConvexHull(mesh.vertices).volume
    convexity = min(float(abs(mesh.volume)) / hull_volume, 1.0)
    r_ins = float(-level_set.phi.min())
    k_max = principal_curvatures_max(level_set, nodes.points, nodes.normals)
    corners = k_max * r_ins > 1.0
    if np.any(corners):
        roundness = float(np.sum(nodes.areas[corners] / (k_max[corners] * r_ins)) / np.sum(nodes.areas[corners]))
    else:
        roundness = 1.0
    radius = max(np.linalg.norm(mesh.vertices, axis=1).max(), np.linalg.norm(nodes.points, axis=1).max())
    return {
        "volume": float(volume),
        "surface_area": float(area),
        "equivalent_diameter": float(d_eq),
        "sphericity": float(sphericity),
        "length_L": float(big),
        "length_I": float(mid),
        "length_S": float(small),
        "elongation": float(elongation),
        "flatness": float(flatness),
        "zingg_class": zingg_class(elongation, flatness),
        "convexity": float(convexity),
        "roundness": roundness,
        "inscribed_radius": r_ins,
        # the trilinear surface bulges past the marching-cubes chords by far less than 0.1 h
        "bounding_radius": float(radius + 0.1 * level_set.spacing),
    }
