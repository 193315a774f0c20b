"""The packed form of a particle library, as the Numba kernels see it.

All grids of all shapes live in one flat float32 buffer; shape ``s`` occupies
``phi[grid_offset[s] : grid_offset[s] + prod(grid_dims[s])]`` in C order of (nx, ny, nz). Nodes are
in CSR form: shape ``s`` owns ``nodes[node_start[s] : node_start[s + 1]]``. Shapes are templates:
many particles share one grid and one node set.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..errors import ShapeError
from . import trilinear


@dataclass(frozen=True, eq=False)
class PackedLibrary:
    """Flat arrays of every shape of a library.

    Attributes
    ----------
    phi : ndarray, shape (total_grid_nodes,), float32
        All signed-distance grids, concatenated.
    grid_offset : ndarray, shape (n_shapes,), int64
        Start of each grid in ``phi``.
    grid_dims : ndarray, shape (n_shapes, 3), int64
        Nodes along x, y, z of each grid.
    grid_origin : ndarray, shape (n_shapes, 3), float64
        Body-frame position of node (0, 0, 0) of each grid.
    grid_spacing : ndarray, shape (n_shapes,), float64
        Grid spacing of each shape.
    node_start : ndarray, shape (n_shapes + 1,), int64
        CSR row pointer into ``nodes``.
    nodes : ndarray, shape (total_nodes, 3), float64
        Surface nodes, body frame.
    node_areas : ndarray, shape (total_nodes,), float64
        Area weight of each node; per shape they sum to the surface area.
    volume : ndarray, shape (n_shapes,), float64
        Volume of each shape (mass = density * volume).
    inertia : ndarray, shape (n_shapes, 3), float64
        Principal moments of inertia per unit density, about x, y, z of the body frame.
    bounding_radius : ndarray, shape (n_shapes,), float64
        Radius of the sphere about the centre of mass that contains the whole shape.
    sphere_radius : ndarray, shape (n_shapes,), float64
        Radius of each shape that is an analytic sphere (:meth:`lsdem.Shape.sphere`: its contacts
        use the exact geometry, not its nodes), 0 for level-set shapes; all zeros when omitted.
    """

    phi: np.ndarray
    grid_offset: np.ndarray
    grid_dims: np.ndarray
    grid_origin: np.ndarray
    grid_spacing: np.ndarray
    node_start: np.ndarray
    nodes: np.ndarray
    node_areas: np.ndarray
    volume: np.ndarray
    inertia: np.ndarray
    bounding_radius: np.ndarray
    sphere_radius: np.ndarray | None = None

    def __post_init__(self):
        if self.sphere_radius is None:
            object.__setattr__(self, "sphere_radius", np.zeros(len(self.grid_offset)))
        for f in fields(self):
            a = np.ascontiguousarray(getattr(self, f.name))
            a.setflags(write=False)
            object.__setattr__(self, f.name, a)
        n = self.n_shapes
        if self.node_start.shape != (n + 1,) or self.node_start[-1] != len(self.nodes):
            raise ShapeError("packed library: node_start does not match the node arrays")
        if np.any(np.diff(self.node_start) < 1):
            raise ShapeError("packed library: every shape needs at least one node")

    @property
    def n_shapes(self) -> int:
        return int(self.grid_offset.shape[0])

    @property
    def nbytes(self) -> int:
        """Total memory of all arrays in bytes."""
        return int(sum(getattr(self, f.name).nbytes for f in fields(self)))

    def nodes_of(self, shape_id: int) -> np.ndarray:
        """Body-frame nodes of one shape, shape (n, 3) (a read-only view)."""
        return self.nodes[self.node_start[shape_id] : self.node_start[shape_id + 1]]

    def evaluate(self, shape_id: int, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """phi and grad phi of shape ``shape_id`` at body-frame ``points`` (n, 3)."""
        if not 0 <= shape_id < self.n_shapes:
            raise ShapeError(f"shape id {shape_id} out of range [0, {self.n_shapes})")
        return trilinear.evaluate_flat(
            self.phi,
            self.grid_offset[shape_id],
            self.grid_dims[shape_id],
            self.grid_origin[shape_id],
            self.grid_spacing[shape_id],
            points,
        )


def pack(shapes) -> PackedLibrary:
    """Pack a sequence of :class:`lsdem.Shape` (anything with ``level_set``, ``nodes``,
    ``node_areas``, ``volume``, ``inertia`` and ``bounding_radius``) into flat arrays."""
    shapes = list(shapes)
    if not shapes:
        raise ShapeError("cannot pack an empty list of shapes")
    sizes = np.array([s.level_set.phi.size for s in shapes], dtype=np.int64)
    counts = np.array([len(s.nodes) for s in shapes], dtype=np.int64)
    return PackedLibrary(
        phi=np.concatenate([s.level_set.phi.reshape(-1) for s in shapes]).astype(np.float32),
        grid_offset=np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64),
        grid_dims=np.array([s.level_set.phi.shape for s in shapes], dtype=np.int64),
        grid_origin=np.array([s.level_set.origin for s in shapes], dtype=np.float64),
        grid_spacing=np.array([s.level_set.spacing for s in shapes], dtype=np.float64),
        node_start=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        nodes=np.concatenate([s.nodes for s in shapes]).astype(np.float64),
        node_areas=np.concatenate([s.node_areas for s in shapes]).astype(np.float64),
        volume=np.array([s.volume for s in shapes], dtype=np.float64),
        inertia=np.array([s.inertia for s in shapes], dtype=np.float64),
        bounding_radius=np.array([s.bounding_radius for s in shapes], dtype=np.float64),
        sphere_radius=np.array([getattr(s, "sphere_radius", 0.0) for s in shapes], dtype=np.float64),
    )
