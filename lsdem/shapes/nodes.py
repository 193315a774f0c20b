"""Surface nodes: points spread evenly over the zero level set, each with an area weight.

Nodes are drawn by Poisson-disk sample elimination (open3d) on the marching-cubes surface, which
works for any closed surface (non-convex and non-star-shaped grains included), then projected onto
the zero level set of the trilinear field by Newton steps. Each node's area weight is the area of
the surface closer to it than to any other node (a geodesic-free Voronoi partition of a finely
subdivided surface, restricted to nodes facing the same way so that areas never leak across a
thin wall). The weights are finally scaled to the level set's own surface area, so they sum to it.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.ndimage as ndi
from scipy.spatial import cKDTree

from ..errors import ShapeError

if TYPE_CHECKING:
    import trimesh

#: Area of a node in a hexagonal arrangement of spacing s is (sqrt(3)/2) s^2.
HEX_AREA = np.sqrt(3.0) / 2.0
#: open3d draws from one random generator per process: the seeding and the sampling of one grain
#: hold it, so that grains built at once on threads get the nodes of their own seed.
_OPEN3D_RANDOM = threading.Lock()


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
        Unit outward normals (:func:`surface_normals`).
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
    import open3d as o3d  # on use: slow to load, and it needs system libraries

    n_nodes = int(n_nodes)
    if n_nodes < 4:
        raise ShapeError(f"n_nodes must be at least 4; got {n_nodes}")
    o3d_mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(mesh.vertices), o3d.utility.Vector3iVector(mesh.faces)
    )
    with _OPEN3D_RANDOM:
        o3d.utility.random.seed(int(seed))
        cloud = o3d_mesh.sample_points_poisson_disk(number_of_points=n_nodes, init_factor=5)
    points = np.asarray(cloud.points, dtype=np.float64)
    points, normals = project_to_surface(level_set, points)

    # Voronoi areas on a surface subdivided well below the node spacing
    spacing = np.sqrt(area / (HEX_AREA * n_nodes))
    fine = mesh
    while _longest_edge(fine) > spacing / 3 and len(fine.faces) < 400_000:
        fine = fine.subdivide()
    triangles = fine.vertices[fine.faces]
    centres = triangles.mean(axis=1)
    cross = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    double_area = np.linalg.norm(cross, axis=1)
    tri_normals = cross / np.maximum(double_area, 1e-300)[:, None]
    # each triangle belongs to its nearest node facing the same way; the nearest node almost
    # always does, so the 8 nearest are searched only for the few triangles where it does not
    tree = cKDTree(points)
    _, owner = tree.query(centres)
    away = np.flatnonzero(np.einsum("td,td->t", normals[owner], tri_normals) <= 0.0)
    if away.size:
        _, idx = tree.query(centres[away], k=min(8, n_nodes))
        facing = np.einsum("tkd,td->tk", normals[idx], tri_normals[away]) > 0.0
        first = np.where(facing.any(axis=1), facing.argmax(axis=1), 0)
        owner[away] = idx[np.arange(len(away)), first]
    areas = np.bincount(owner, weights=0.5 * double_area, minlength=n_nodes)
    areas *= area / areas.sum()
    return SurfaceNodes(points, areas, normals)


def _longest_edge(mesh: trimesh.Trimesh) -> float:
    """Length of the longest edge (over the triangles' edges: cheaper than unique edges)."""
    t = mesh.vertices[mesh.faces]
    edges = np.concatenate([t[:, 1] - t[:, 0], t[:, 2] - t[:, 1], t[:, 0] - t[:, 2]])
    return float(np.sqrt(np.einsum("ij,ij->i", edges, edges).max()))


def project_to_surface(level_set, points: np.ndarray, iterations: int = 4):
    """Move points onto phi = 0 by Newton steps along the gradient; return points and normals
    (see :func:`surface_normals`)."""
    p = np.array(points, dtype=np.float64)
    for _ in range(iterations):
        phi, grad = level_set.evaluate(p)
        g2 = np.maximum(np.einsum("ij,ij->i", grad, grad), 1e-12)
        p -= (phi / g2)[:, None] * grad
    return p, surface_normals(level_set, p)


def surface_normals(level_set, points: np.ndarray) -> np.ndarray:
    """Unit normals at ``points`` (n, 3): the central-difference gradient of the grid, interpolated
    trilinearly.

    The gradient of the trilinear interpolant itself is discontinuous across cells, and its
    direction is off by up to about ``h * kappa / 2`` rad (3 degrees on a sphere of radius 10 h);
    the interpolated central differences are continuous and second-order accurate (0.1 degree).
    """
    h = level_set.spacing
    coords = ((np.asarray(points, dtype=np.float64) - level_set.origin) / h).T
    grad = np.stack(
        [
            ndi.map_coordinates(g, coords, order=1, mode="nearest")
            for g in np.gradient(level_set.phi.astype(np.float64), h)
        ],
        axis=1,
    )
    return grad / np.maximum(np.linalg.norm(grad, axis=1, keepdims=True), 1e-12)


def nearest_neighbour_spread(points: np.ndarray) -> tuple[float, float]:
    """Mean nearest-neighbour distance of the nodes and its coefficient of variation."""
    d, _ = cKDTree(points).query(points, k=2)
    nn = d[:, 1]
    return float(nn.mean()), float(nn.std() / nn.mean())
