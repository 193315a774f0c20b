"""Surface nodes: points spread evenly over the zero level set, each with an area weight.

Nodes are drawn by Poisson-disk sample elimination (open3d) on the marching-cubes surface, which
works for any closed surface (non-convex and non-star-shaped grains included), then projected onto
the zero level set of the trilinear field by Newton steps. Each node's area weight is the area of
the surface closer to it than to any other node (a geodesic-free Voronoi partition of a finely
subdivided surface, restricted to nodes facing the same way so that areas never leak across a
thin wall). The weights are finally scaled to the level set's own surface area, so they sum to it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
import trimesh
from scipy.spatial import cKDTree

from .errors import ShapeError

#: Area of a node in a hexagonal arrangement of spacing s is (sqrt(3)/2) s^2.
HEX_AREA = np.sqrt(3.0) / 2.0


@dataclass(frozen=True)
class SurfaceNodes:
    """Nodes on a surface.

    Attributes
    ----------
    points : ndarray, shape (n, 3)
        Node positions (length units).
    areas : ndarray, shape (n,)
        Area weights (length^2); they sum to the surface area.
    normals : ndarray, shape (n, 3)
        Unit outward normals (normalised grad phi).
    """

    points: np.ndarray
    areas: np.ndarray
    normals: np.ndarray


def node_count_for_spacing(area: float, node_spacing: float) -> int:
    """Number of nodes whose hexagonal arrangement at ``node_spacing`` covers ``area``."""
    return max(int(round(area / (HEX_AREA * node_spacing**2))), 4)


def surface_nodes(level_set, mesh: trimesh.Trimesh, n_nodes: int, area: float, seed: int = 0) -> SurfaceNodes:
    """Spread ``n_nodes`` nodes evenly over the zero level set.

    Parameters
    ----------
    level_set : LevelSet
        The field the nodes are projected onto.
    mesh : trimesh.Trimesh
        Its marching-cubes surface, in the same frame.
    n_nodes : int
        Number of nodes, at least 4.
    area : float
        Surface area the weights are scaled to.
    seed : int
        Seed of the random initial sampling, for reproducible nodes.
    """
    n_nodes = int(n_nodes)
    if n_nodes < 4:
        raise ShapeError(f"n_nodes must be at least 4; got {n_nodes}")
    o3d.utility.random.seed(int(seed))
    o3d_mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices),
                                         o3d.utility.Vector3iVector(mesh.faces))
    cloud = o3d_mesh.sample_points_poisson_disk(number_of_points=n_nodes, init_factor=5)
    points = np.asarray(cloud.points, dtype=np.float64)
    points, normals = project_to_surface(level_set, points)

    # Voronoi areas on a surface subdivided well below the node spacing
    spacing = np.sqrt(area / (HEX_AREA * n_nodes))
    fine = mesh
    while fine.edges_unique_length.max() > spacing / 3 and len(fine.faces) < 400_000:
        fine = fine.subdivide()
    centres = fine.triangles_center
    tri_normals = fine.face_normals
    k = min(8, n_nodes)
    _, idx = cKDTree(points).query(centres, k=k)
    facing = np.einsum("tkd,td->tk", normals[idx], tri_normals) > 0.0
    first = np.where(facing.any(axis=1), facing.argmax(axis=1), 0)
    owner = idx[np.arange(len(idx)), first]
    areas = np.bincount(owner, weights=fine.area_faces, minlength=n_nodes)
    areas *= area / areas.sum()
    return SurfaceNodes(points, areas, normals)


def project_to_surface(level_set, points: np.ndarray, iterations: int = 4):
    """Move points onto phi = 0 by Newton steps along the gradient; return points and normals."""
    p = np.array(points, dtype=np.float64)
    for _ in range(iterations):
        phi, grad = level_set.evaluate(p)
        g2 = np.maximum(np.einsum("ij,ij->i", grad, grad), 1e-12)
        p -= (phi / g2)[:, None] * grad
    _, grad = level_set.evaluate(p)
    normals = grad / np.maximum(np.linalg.norm(grad, axis=1, keepdims=True), 1e-12)
    return p, normals


def nearest_neighbour_spread(points: np.ndarray) -> tuple[float, float]:
    """Mean nearest-neighbour distance of the nodes and its coefficient of variation."""
    d, _ = cKDTree(points).query(points, k=2)
    nn = d[:, 1]
    return float(nn.mean()), float(nn.std() / nn.mean())
