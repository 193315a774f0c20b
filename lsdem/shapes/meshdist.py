"""Signed distance from points to a closed triangle mesh (open3d's BVH ray-casting scene).

Used by every level-set constructor that has a surface: meshes from files, marching-cubes
surfaces of voxel masks, and fine tessellations of implicit shapes. The distance is exact to the
mesh; the sign comes from ray-parity inside tests, so the mesh must be watertight. open3d is
imported on the first call, not with :mod:`lsdem` (it is slow to load and needs system libraries).
"""

from __future__ import annotations

import numpy as np

from ..errors import ShapeError


def signed_distance_to_mesh(
    vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, scale: float = 1.0
) -> np.ndarray:
    """Signed distance (negative inside) from ``points`` to a closed triangle mesh.

    Parameters
    ----------
    vertices : ndarray, shape (nv, 3)
        Vertex positions (length units).
    faces : ndarray, shape (nf, 3)
        Triangle vertex indices.
    points : ndarray, shape (n, 3)
        Query points (length units).
    scale : float
        A typical length (e.g. the grid spacing). Coordinates are expressed in units of ``scale``
        relative to the mesh centre before the single-precision BVH query, so that metre-sized
        values of 1e-5 keep full relative precision.

    Returns
    -------
    ndarray, shape (n,), float64
    """
    import open3d as o3d

    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if len(faces) == 0:
        raise ShapeError("mesh has no triangles")
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    v = ((vertices - centre) / scale).astype(np.float32)
    p = ((np.asarray(points, dtype=np.float64).reshape(-1, 3) - centre) / scale).astype(np.float32)
    mesh = o3d.t.geometry.TriangleMesh(o3d.core.Tensor(v), o3d.core.Tensor(faces.astype(np.int32)))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(mesh)
    d = scene.compute_signed_distance(o3d.core.Tensor(p), nthreads=0).numpy()
    return d.astype(np.float64) * scale
