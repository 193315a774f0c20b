"""Signed-distance grids: the geometric representation of one particle.

A :class:`LevelSet` is a float32 grid ``phi[i, j, k]`` of signed distance (negative inside) on an
isotropic lattice ``origin + (i, j, k) * spacing``, axes in physical order (x, y, z). It is
evaluated between nodes by trilinear interpolation (kernel in :mod:`lsdem.shapes.trilinear`).

Every constructor that has a surface builds the distance exactly to a closed triangle mesh:
analytic implicit shapes are tessellated finely, voxel masks are lightly smoothed and their 0.5
iso-surface taken by marching cubes (sub-voxel accurate, also for partial-volume masks), files are
read by trimesh. The distance to that mesh is then evaluated at every grid node with open3d. The
sphere and ellipsoid use their closed-form distances instead.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.ndimage as ndi
import trimesh
from skimage.measure import marching_cubes

from ..axes import check_spacing, image_to_physical
from ..errors import ShapeError
from . import trilinear
from .ellipsoid import ellipsoid_signed_distance
from .meshdist import signed_distance_to_mesh

#: Default number of grid nodes kept around the surface on every side of the grid.
DEFAULT_PADDING = 3


@dataclass(frozen=True, eq=False)
class LevelSet:
    """Signed-distance grid of one particle.

    Parameters
    ----------
    phi : ndarray, shape (nx, ny, nz), float32
        Signed distance at the grid nodes (length units), negative inside. Must be finite and
        positive on the whole grid boundary (the body lies strictly inside its grid).
    origin : ndarray, shape (3,)
        Position (x, y, z) of node ``phi[0, 0, 0]``.
    spacing : float
        Grid spacing ``h`` (length units), the same along x, y and z.

    Notes
    -----
    Instances are immutable: the arrays are stored read-only. Outside the grid box,
    :meth:`evaluate` returns a lower bound of the distance, up to the interpolation error on the
    grid faces (see :mod:`lsdem.shapes.trilinear`).
    """

    phi: np.ndarray
    origin: np.ndarray
    spacing: float

    def __post_init__(self):
        phi = np.ascontiguousarray(self.phi, dtype=np.float32)
        if phi.ndim != 3 or min(phi.shape) < 2:
            raise ShapeError(f"phi must be a 3-D grid with at least 2 nodes per axis; got shape {phi.shape}")
        if not np.all(np.isfinite(phi)):
            bad = int(np.count_nonzero(~np.isfinite(phi)))
            raise ShapeError(f"phi contains {bad} non-finite values (NaN or inf)")
        spacing = float(check_spacing(self.spacing, name="spacing", ndim=1)[0])
        origin = np.asarray(self.origin, dtype=np.float64)
        if origin.shape != (3,) or not np.all(np.isfinite(origin)):
            raise ShapeError(f"origin must be 3 finite values; got {self.origin!r}")
        if not np.any(phi < 0):
            raise ShapeError("phi has no negative value: the level set encloses no volume")
        boundary_min = min(float(phi[[0, -1]].min()), float(phi[:, [0, -1]].min()),
                           float(phi[:, :, [0, -1]].min()))
        if boundary_min <= 0:
            raise ShapeError(
                f"phi is {boundary_min:.3g} <= 0 on the grid boundary: the shape is cut by its grid; "
                "build it with more padding")
        phi.setflags(write=False)
        origin.setflags(write=False)
        object.__setattr__(self, "phi", phi)
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "spacing", spacing)

    # ------------------------------------------------------------------ geometry of the grid
    @property
    def dims(self) -> tuple[int, int, int]:
        """Number of nodes along x, y, z."""
        return tuple(int(n) for n in self.phi.shape)

    @property
    def upper(self) -> np.ndarray:
        """Position of the last node ``phi[-1, -1, -1]``, shape (3,)."""
        return self.origin + (np.array(self.phi.shape) - 1) * self.spacing

    def node_coordinates(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """1-D node coordinates along x, y and z."""
        return tuple(self.origin[a] + self.spacing * np.arange(self.phi.shape[a]) for a in range(3))

    def grid_points(self) -> np.ndarray:
        """All node positions, shape (nx*ny*nz, 3), in the C order of ``phi``."""
        x, y, z = self.node_coordinates()
        return np.stack(np.meshgrid(x, y, z, indexing="ij"), axis=-1).reshape(-1, 3)

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, points: np.ndarray, parallel: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Trilinear phi and grad phi at arbitrary points.

        Parameters
        ----------
        points : array_like, shape (n, 3) or (3,)
            Positions (x, y, z) in the grid's frame (length units).
        parallel : bool
            Use all Numba threads.

        Returns
        -------
        phi : ndarray, shape (n,)
            Interpolated signed distance (length units).
        grad : ndarray, shape (n, 3)
            Gradient of the interpolant (dimensionless; close to unit length near the surface).
        """
        pts = np.asarray(points, dtype=np.float64)
        single = pts.ndim == 1
        pts = pts.reshape(-1, 3)
        if not np.all(np.isfinite(pts)):
            raise ShapeError("points to evaluate contain NaN or inf")
        phi, grad = trilinear.evaluate_flat(self.phi.reshape(-1), 0, self.phi.shape, self.origin,
                                             self.spacing, pts, parallel=parallel)
        return (phi[0], grad[0]) if single else (phi, grad)

    def to_mesh(self, level: float = 0.0, oversample: int = 1) -> trimesh.Trimesh:
        """Marching-cubes surface of ``phi = level``, outward-oriented, in the grid's frame.

        Parameters
        ----------
        level : float
            Iso-value (length units).
        oversample : int
            1 meshes the grid itself: fast, but the facets are chords inside a convex surface, so
            the mesh holds about 0.6 % x (10 h / R)^2 less volume than a sphere of radius R. ``k > 1``
            meshes a cubic B-spline interpolation of the grid at spacing ``h / k``: the vertices
            then lie on the smooth surface through the grid values and the volume error drops by
            about ``k**2`` (for export and display).
        """
        phi, step = np.array(self.phi, dtype=np.float64), self.spacing
        oversample = int(oversample)
        if oversample < 1:
            raise ShapeError(f"oversample must be a positive integer; got {oversample}")
        if oversample > 1:
            fine = [np.arange((n - 1) * oversample + 1) / oversample for n in phi.shape]
            coords = np.stack(np.meshgrid(*fine, indexing="ij"), axis=0)
            coefficients = ndi.spline_filter(phi, order=3, mode="nearest")
            phi = ndi.map_coordinates(coefficients, coords, order=3, mode="nearest", prefilter=False)
            step = self.spacing / oversample
        verts, faces, _, _ = marching_cubes(phi, level=level, spacing=(step,) * 3, allow_degenerate=False)
        mesh = trimesh.Trimesh(verts + self.origin, faces, process=True)
        if mesh.volume < 0:
            mesh.invert()
        return mesh

    def shifted(self, offset) -> LevelSet:
        """The same grid translated by ``offset`` (3,) (exact: only the origin moves)."""
        return LevelSet(self.phi, self.origin + np.asarray(offset, dtype=np.float64), self.spacing)

    @property
    def nbytes(self) -> int:
        """Memory of the grid in bytes."""
        return int(self.phi.nbytes)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def sphere(cls, radius: float, spacing: float, padding: int = DEFAULT_PADDING) -> LevelSet:
        """Exact signed distance of a sphere of ``radius`` centred at the origin."""
        radius = _positive(radius, "radius")
        spacing = _positive(spacing, "spacing")
        grid = _centred_grid(np.full(3, radius), spacing, padding)
        pts = _points(*grid)
        return cls(np.linalg.norm(pts, axis=-1) - radius, grid[0], spacing)

    @classmethod
    def ellipsoid(cls, semi_axes, spacing: float, padding: int = DEFAULT_PADDING) -> LevelSet:
        """Exact signed distance of an axis-aligned ellipsoid with ``semi_axes`` (a, b, c)."""
        semi = check_spacing(semi_axes, name="semi_axes")
        spacing = _positive(spacing, "spacing")
        grid = _centred_grid(semi, spacing, padding)
        pts = _points(*grid)
        phi = ellipsoid_signed_distance(pts.reshape(-1, 3), semi).reshape(pts.shape[:3])
        return cls(phi, grid[0], spacing)

    @classmethod
    def superellipsoid(cls, semi_axes, exponents, spacing: float, padding: int = DEFAULT_PADDING,
                       oversample: int = 3) -> LevelSet:
        """Signed distance of a superellipsoid.

        The surface is ``(|x/a|^(2/e2) + |y/b|^(2/e2))^(e2/e1) + |z/c|^(2/e1) = 1`` with
        ``exponents = (e1, e2)``: 1 gives an ellipsoid, values towards 0 a box, 2 an octahedron.
        It is tessellated by marching cubes at ``spacing / oversample`` and the grid holds the
        exact distance to that tessellation.
        """
        semi = check_spacing(semi_axes, name="semi_axes")
        e1, e2 = check_spacing(exponents, name="exponents", ndim=2)
        spacing = _positive(spacing, "spacing")

        def inside_outside(p):
            a = np.abs(p / semi)
            f = (a[..., 0] ** (2 / e2) + a[..., 1] ** (2 / e2)) ** (e2 / e1) + a[..., 2] ** (2 / e1)
            return f ** (e1 / 2) - 1.0  # homogeneous of degree one: roughly radial distance / size

        return cls.from_implicit(inside_outside, -semi, semi, spacing, padding, oversample)

    @classmethod
    def from_implicit(cls, func, lower, upper, spacing: float, padding: int = DEFAULT_PADDING,
                      oversample: int = 3) -> LevelSet:
        """Signed distance of the region ``func(points) < 0`` inside the box [lower, upper].

        Parameters
        ----------
        func : callable
            Maps points of shape (..., 3) to values of shape (...), negative inside. It need not
            be a distance; only its zero set is used.
        lower, upper : array_like, shape (3,)
            A box that contains the region.
        oversample : int
            The zero set is tessellated at ``spacing / oversample``.
        """
        spacing = _positive(spacing, "spacing")
        lower = np.asarray(lower, dtype=np.float64)
        upper = np.asarray(upper, dtype=np.float64)
        fine = spacing / int(oversample)
        n = np.ceil((upper - lower) / fine).astype(int) + 5
        fine_origin = 0.5 * (lower + upper) - 0.5 * (n - 1) * fine
        axes = [fine_origin[a] + fine * np.arange(n[a]) for a in range(3)]
        values = func(np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1))
        if not np.any(values < 0):
            raise ShapeError("implicit function is nowhere negative inside the given box")
        verts, faces, _, _ = marching_cubes(values.astype(np.float64), level=0.0, spacing=(fine,) * 3)
        return cls.from_surface(verts + fine_origin, faces, spacing, padding)

    @classmethod
    def from_mesh(cls, mesh, spacing: float, padding: int = DEFAULT_PADDING) -> LevelSet:
        """Signed distance of a closed triangle mesh.

        Parameters
        ----------
        mesh : str, Path or trimesh.Trimesh
            A watertight mesh, or a file trimesh reads (STL, OBJ, PLY, OFF, ...).
        spacing : float
            Grid spacing, in the mesh's length units.

        Raises
        ------
        ShapeError
            If the file cannot be read, holds no triangles, or the mesh is not watertight.
        """
        source = "mesh"
        if isinstance(mesh, (str, Path)):
            source = str(mesh)
            try:
                mesh = trimesh.load(mesh, force="mesh")
            except Exception as exc:  # trimesh raises many types for unreadable files
                raise ShapeError(f"cannot read mesh file {source}: {exc}") from exc
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise ShapeError(f"{source}: no triangles found")
        if not mesh.is_watertight:
            raise ShapeError(
                f"{source}: mesh is not watertight ({len(mesh.faces)} faces, "
                f"{int(np.count_nonzero(trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1)))} "
                "open edges); close its holes first (e.g. trimesh.repair.fill_holes)")
        return cls.from_surface(mesh.vertices, mesh.faces, spacing, padding)

    @classmethod
    def from_surface(cls, vertices, faces, spacing: float, padding: int = DEFAULT_PADDING) -> LevelSet:
        """Signed distance to a closed triangle surface (vertices (nv, 3), faces (nf, 3))."""
        spacing = _positive(spacing, "spacing")
        vertices = np.asarray(vertices, dtype=np.float64)
        lower, upper = vertices.min(axis=0), vertices.max(axis=0)
        centre = 0.5 * (lower + upper)
        grid = _centred_grid(0.5 * (upper - lower), spacing, padding, centre)
        pts = _points(*grid)
        phi = signed_distance_to_mesh(vertices, faces, pts.reshape(-1, 3), scale=spacing)
        return cls(phi.reshape(pts.shape[:3]), grid[0], spacing)

    @classmethod
    def from_mask(cls, mask_zyx, spacing_zyx, origin_zyx=(0.0, 0.0, 0.0), *, spacing: float | None = None,
                  smoothing: float | None = None, padding: int = DEFAULT_PADDING) -> LevelSet:
        """Sub-voxel signed distance of a grain given as a voxel mask.

        Parameters
        ----------
        mask_zyx : ndarray, shape (nz, ny, nx)
            Binary mask, or partial-volume fractions in [0, 1], in image order. It must not touch
            its own border (crop with at least one voxel of background around the grain).
        spacing_zyx : float or sequence of 3 floats
            Voxel size along z, y, x; anisotropic voxels are fine.
        origin_zyx : sequence of 3 floats
            Physical position of voxel [0, 0, 0] (image order), e.g. the crop corner in the scan.
        spacing : float, optional
            Spacing of the (isotropic) output grid; default the smallest voxel size.
        smoothing : float, optional
            Gaussian sigma in voxels applied before taking the 0.5 iso-surface; default 0.7 for
            binary masks (removes the staircase) and 0.3 for partial-volume masks (noise only).
            Smoothing moves a convex surface inward by about ``sigma**2 * mean curvature``.

        Returns
        -------
        LevelSet
            In the physical frame of the scan: positions are ``origin + index * spacing``
            re-ordered to (x, y, z).

        Notes
        -----
        The mask is smoothed, its 0.5 iso-surface is extracted by marching cubes with the true
        (possibly anisotropic) voxel size, and the grid holds the exact distance to it. A plain
        distance transform of a binary mask is off by about half a voxel (RMS within 2 voxels of
        the surface). Measured on spheres and ellipsoids 10-24 voxels across: 0.05-0.06 voxel RMS
        from partial-volume masks (0.1 with z voxels 1.5 times longer), 0.1-0.15 voxel from
        binary masks (0.22 with the longer z voxels).
        """
        mask = np.asarray(mask_zyx)
        if mask.ndim != 3:
            raise ShapeError(f"mask must be 3-D (z, y, x); got shape {mask.shape}")
        binary = mask.dtype == bool or np.issubdtype(mask.dtype, np.integer)
        m = mask.astype(np.float64)
        if not np.all(np.isfinite(m)):
            raise ShapeError("mask contains NaN or inf")
        if m.min() < 0 or m.max() > 1:
            raise ShapeError(f"mask values must lie in [0, 1]; got [{m.min():.3g}, {m.max():.3g}]")
        if not np.any(m >= 0.5):
            raise ShapeError(f"mask of shape {mask.shape} is empty (no voxel at or above 0.5)")
        for axis, name in enumerate("zyx"):
            faces = np.take(m, [0, -1], axis=axis)
            if np.any(faces > 0):
                raise ShapeError(f"mask touches its crop border on axis {name}: the grain is cut; "
                                 "crop with at least one voxel of background around it")
        volume_voxels = float(m.sum()) if not binary else float(np.count_nonzero(m))
        if volume_voxels < 8:
            raise ShapeError(f"mask holds only {volume_voxels:.3g} voxels of material; "
                             "at least 8 are needed to resolve a shape")
        m_xyz, s_xyz = image_to_physical(m, spacing_zyx)
        o_xyz = np.asarray(origin_zyx, dtype=np.float64)[::-1]
        sigma = (0.7 if binary else 0.3) if smoothing is None else float(smoothing)
        pad = int(np.ceil(3 * sigma)) + 2
        m_xyz = np.pad(m_xyz, pad)
        if sigma > 0:
            m_xyz = ndi.gaussian_filter(m_xyz, sigma, mode="constant")
        if not np.any(m_xyz >= 0.5):
            raise ShapeError("mask is too thin: nothing remains at or above 0.5 after smoothing "
                             f"with sigma {sigma} voxel; use smoothing=0 or a finer scan")
        verts, faces, _, _ = marching_cubes(m_xyz, level=0.5, spacing=tuple(s_xyz))
        verts += o_xyz - pad * s_xyz
        h = float(s_xyz.min()) if spacing is None else _positive(spacing, "spacing")
        return cls.from_surface(verts, faces, h, padding)


def _positive(value, name: str) -> float:
    return float(check_spacing(value, name=name, ndim=1)[0])


def _centred_grid(half_extent, spacing, padding, centre=(0.0, 0.0, 0.0)):
    """Origin and dims of a grid with a node at ``centre`` covering ``centre +- half_extent``
    plus ``padding`` nodes."""
    if int(padding) < 1:
        raise ShapeError(f"padding must be at least 1 node; got {padding}")
    half_nodes = np.ceil(np.asarray(half_extent) / spacing).astype(int) + int(padding)
    dims = 2 * half_nodes + 1
    origin = np.asarray(centre, dtype=np.float64) - half_nodes * spacing
    return origin, dims, spacing


def _points(origin, dims, spacing):
    axes = [origin[a] + spacing * np.arange(dims[a]) for a in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
