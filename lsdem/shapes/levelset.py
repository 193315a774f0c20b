"""Signed-distance grids: the geometric representation of one particle.

A :class:`LevelSet` is a float32 grid ``phi[i, j, k]`` of signed distance (negative inside) on an
isotropic lattice ``origin + (i, j, k) * spacing``, axes in physical order (x, y, z). It is
evaluated between nodes by trilinear interpolation (kernel in :mod:`lsdem.shapes.trilinear`).

Every constructor that has a surface builds the distance exactly to a closed triangle mesh:
analytic implicit shapes are tessellated finely, voxel masks are lightly smoothed and their 0.5
iso-surface taken by marching cubes (sub-voxel accurate, also for partial-volume masks), files are
read by trimesh. The distance to that mesh is then evaluated at every grid node with open3d. The
sphere and ellipsoid use their closed-form distances instead.

All of them end in :meth:`LevelSet.from_distance`, which by default stores the distance
pre-compensated for the curvature bias of trilinear interpolation (:mod:`lsdem.shapes.curvature`),
so that the interpolated zero set, the surface contact detection sees, lies on the surface rather
than ``h**2 / 12`` times the Laplacian of the distance inside it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import scipy.ndimage as ndi
from skimage.measure import marching_cubes

from ..axes import check_spacing, image_to_physical
from ..errors import ShapeError
from . import trilinear
from .curvature import compensate_interpolation, curvature_shift, smooth_samples
from .ellipsoid import ellipsoid_signed_distance
from .mass import level_set_surface_area, level_set_volume
from .meshdist import signed_distance_to_mesh

if TYPE_CHECKING:
    import trimesh

#: Default number of grid nodes kept around the surface on every side of the grid.
DEFAULT_PADDING = 3

#: Per-axis variance, in squared voxel sizes, of a partial-volume voxel's footprint (a box).
VOXEL_VARIANCE = 1.0 / 12.0

#: Per-axis variance, in squared voxel sizes, of the smoothing equivalent to marching cubes on a
#: voxel grid: its vertices (linear interpolation along the cell edges) and facets (chords) lie
#: inside a convex iso-surface, by 0.2 h**2 / R on a sphere of radius R (0.6 % of the volume at
#: R = 10 h), which is the shift a smoothing of variance 0.2 h**2 per axis causes.
MARCHING_CUBES_VARIANCE = 0.2

#: Gaussian sigma, in grid nodes, applied to the smoothing correction of a mask-built grid, for
#: (partial-volume, binary) masks: the curvature read from the distance to an iso-surface is noisy
#: at the scale of its facets, and more so on the staircase of a binary mask.
CORRECTION_SMOOTHING = (1.0, 2.0)

#: A small grain's smoothed mask is refined this many times by cubic B-spline interpolation
#: before marching cubes, so that the facets are smaller than the grid cells (as in
#: ``from_implicit``): the distance to facets as large as the cells is that of a coarse
#: polyhedron, which costs a grain 6 voxels across 1.5 % of its moments of inertia.
MASK_OVERSAMPLE = 2

#: Equivalent diameter, in voxels of the smallest size, below which a mask is refined: above it
#: the refinement no longer improves the moments measurably and would triple the build time.
MASK_OVERSAMPLE_BELOW = 16.0


@dataclass(frozen=True, eq=False)
class LevelSet:
    """Signed-distance grid of one particle.

    Parameters
    ----------
    phi : ndarray, shape (nx, ny, nz), float32
        Grid values (length units), negative inside, whose trilinear interpolant is the signed
        distance to the particle surface. The constructors store the distance pre-compensated for
        the interpolation's curvature bias (:meth:`from_distance`); plain distance samples are
        valid too and describe a body smaller by ``h**2 / 12`` times the Laplacian of the
        distance. Must be finite and positive on the whole grid boundary (the body lies strictly
        inside its grid).
    origin : ndarray, shape (3,)
        Position (x, y, z) of node ``phi[0, 0, 0]``.
    spacing : float
        Grid spacing ``h`` (length units), the same along x, y and z.

    Notes
    -----
    Instances are immutable: the arrays are stored read-only. The body is the region where the
    trilinear interpolant is negative; its mass properties (:mod:`lsdem.shapes.mass`) are those of
    that region. Outside the grid box, :meth:`evaluate` returns a lower bound of the distance, up
    to the interpolation error on the grid faces (see :mod:`lsdem.shapes.trilinear`).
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
        boundary_min = min(float(phi[[0, -1]].min()), float(phi[:, [0, -1]].min()), float(phi[:, :, [0, -1]].min()))
        if boundary_min <= 0:
            raise ShapeError(
                f"phi is {boundary_min:.3g} <= 0 on the grid boundary: the shape is cut by its grid; "
                "build it with more padding"
            )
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
        phi, grad = trilinear.evaluate_flat(
            self.phi.reshape(-1), 0, self.phi.shape, self.origin, self.spacing, pts, parallel=parallel
        )
        return (phi[0], grad[0]) if single else (phi, grad)

    def to_mesh(self, level: float = 0.0, oversample: int = 1) -> trimesh.Trimesh:
        """Marching-cubes surface of ``phi = level``, outward-oriented, in the grid's frame.

        Parameters
        ----------
        level : float
            Iso-value (length units).
        oversample : int
            1 meshes the grid itself: fast, its vertices lie on the trilinear zero set (on a cell
            edge the interpolant is linear), but the facets are chords inside a convex surface.
            ``k > 1`` meshes a cubic B-spline interpolation at spacing ``h / k`` of the smooth
            field the grid represents (:func:`lsdem.shapes.curvature.smooth_samples`): the
            vertices then lie on the smooth surface and the chord error drops by about ``k**2``
            (for export and display).
        """
        phi, step = np.array(self.phi, dtype=np.float64), self.spacing
        oversample = int(oversample)
        if oversample < 1:
            raise ShapeError(f"oversample must be a positive integer; got {oversample}")
        if oversample > 1:
            fine = [np.arange((n - 1) * oversample + 1) / oversample for n in phi.shape]
            coords = np.stack(np.meshgrid(*fine, indexing="ij"), axis=0)
            coefficients = ndi.spline_filter(smooth_samples(phi, step), order=3, mode="nearest")
            phi = ndi.map_coordinates(coefficients, coords, order=3, mode="nearest", prefilter=False)
            step = self.spacing / oversample
        import trimesh  # on use: slow to load (networkx and more)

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
    def from_distance(cls, distance, origin, spacing: float, *, compensate: bool = True) -> LevelSet:
        """Level set from signed-distance samples at the nodes ``origin + (i, j, k) * spacing``.

        Every other constructor ends here.

        Parameters
        ----------
        distance : array_like, shape (nx, ny, nz)
            Signed distance to the surface at the nodes (length units), negative inside.
        origin : array_like, shape (3,)
            Position (x, y, z) of node ``[0, 0, 0]``.
        spacing : float
            Grid spacing ``h``.
        compensate : bool
            Store ``distance - h**2 / 12 * laplacian(distance)`` near the surface
            (:func:`lsdem.shapes.curvature.compensate_interpolation`), so that the trilinear zero
            set lies on the surface instead of about ``h**2 / (6 R)`` inside a sphere of radius
            R. False stores the samples as they are (the interpolated surface is then biased, the
            grid values are exact).
        """
        spacing = _positive(spacing, "spacing")
        values = compensate_interpolation(distance, spacing) if compensate else distance
        return cls(values, origin, spacing)

    @classmethod
    def sphere(
        cls, radius: float, spacing: float, padding: int = DEFAULT_PADDING, *, compensate: bool = True
    ) -> LevelSet:
        """Exact signed distance of a sphere of ``radius`` centred at the origin (``compensate``:
        see :meth:`from_distance`)."""
        radius = _positive(radius, "radius")
        spacing = _positive(spacing, "spacing")
        grid = _centred_grid(np.full(3, radius), spacing, padding)
        pts = _points(*grid)
        return cls.from_distance(np.linalg.norm(pts, axis=-1) - radius, grid[0], spacing, compensate=compensate)

    @classmethod
    def ellipsoid(
        cls, semi_axes, spacing: float, padding: int = DEFAULT_PADDING, *, compensate: bool = True
    ) -> LevelSet:
        """Exact signed distance of an axis-aligned ellipsoid with ``semi_axes`` (a, b, c)
        (``compensate``: see :meth:`from_distance`)."""
        semi = check_spacing(semi_axes, name="semi_axes")
        spacing = _positive(spacing, "spacing")
        grid = _centred_grid(semi, spacing, padding)
        pts = _points(*grid)
        phi = ellipsoid_signed_distance(pts.reshape(-1, 3), semi).reshape(pts.shape[:3])
        return cls.from_distance(phi, grid[0], spacing, compensate=compensate)

    @classmethod
    def superellipsoid(
        cls,
        semi_axes,
        exponents,
        spacing: float,
        padding: int = DEFAULT_PADDING,
        oversample: int = 3,
        *,
        compensate: bool = True,
    ) -> LevelSet:
        """Signed distance of a superellipsoid.

        The surface is ``(|x/a|^(2/e2) + |y/b|^(2/e2))^(e2/e1) + |z/c|^(2/e1) = 1`` with
        ``exponents = (e1, e2)``: 1 gives an ellipsoid, values towards 0 a box, 2 an octahedron.
        It is tessellated as in :meth:`from_implicit` and the grid holds the exact distance to
        that tessellation (``compensate``: see :meth:`from_distance`).
        """
        semi = check_spacing(semi_axes, name="semi_axes")
        e1, e2 = check_spacing(exponents, name="exponents", ndim=2)
        spacing = _positive(spacing, "spacing")

        def inside_outside(p):
            a = np.abs(p / semi)
            f = (a[..., 0] ** (2 / e2) + a[..., 1] ** (2 / e2)) ** (e2 / e1) + a[..., 2] ** (2 / e1)
            return f ** (e1 / 2) - 1.0  # homogeneous of degree one: roughly radial distance / size

        return cls.from_implicit(inside_outside, -semi, semi, spacing, padding, oversample, compensate=compensate)

    @classmethod
    def from_implicit(
        cls,
        func,
        lower,
        upper,
        spacing: float,
        padding: int = DEFAULT_PADDING,
        oversample: int = 3,
        *,
        compensate: bool = True,
    ) -> LevelSet:
        """Signed distance of the region ``func(points) < 0`` inside the box [lower, upper].

        Parameters
        ----------
        func : callable
            Maps points of shape (..., 3) to values of shape (...), negative inside. It need not
            be a distance; only its zero set is used.
        lower, upper : array_like, shape (3,)
            A box that contains the region.
        oversample : int
            The zero set is tessellated by marching cubes at ``spacing / oversample``; the
            vertices are then moved onto the zero set of ``func`` by Newton steps (marching cubes
            places them by linear interpolation along the cell edges, inside a convex surface).
        compensate : bool
            See :meth:`from_distance`.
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
        verts = _onto_zero_set(func, verts + fine_origin, fine)
        return cls.from_surface(verts, faces, spacing, padding, compensate=compensate)

    @classmethod
    def from_mesh(cls, mesh, spacing: float, padding: int = DEFAULT_PADDING, *, compensate: bool = True) -> LevelSet:
        """Signed distance of a closed triangle mesh.

        Parameters
        ----------
        mesh : str, Path or trimesh.Trimesh
            A watertight mesh, or a file trimesh reads (STL, OBJ, PLY, OFF, ...).
        spacing : float
            Grid spacing, in the mesh's length units.
        compensate : bool
            See :meth:`from_distance`.

        Raises
        ------
        ShapeError
            If the file cannot be read, holds no triangles, or the mesh is not watertight.
        """
        import trimesh  # on use: slow to load (networkx and more)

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
                "open edges); close its holes first (e.g. trimesh.repair.fill_holes)"
            )
        return cls.from_surface(mesh.vertices, mesh.faces, spacing, padding, compensate=compensate)

    @classmethod
    def from_surface(
        cls, vertices, faces, spacing: float, padding: int = DEFAULT_PADDING, *, compensate: bool = True
    ) -> LevelSet:
        """Signed distance to a closed triangle surface (vertices (nv, 3), faces (nf, 3))
        (``compensate``: see :meth:`from_distance`)."""
        spacing = _positive(spacing, "spacing")
        phi, origin = _surface_distance(vertices, faces, spacing, padding)
        return cls.from_distance(phi, origin, spacing, compensate=compensate)

    @classmethod
    def from_mask(
        cls,
        mask_zyx,
        spacing_zyx,
        origin_zyx=(0.0, 0.0, 0.0),
        *,
        spacing: float | None = None,
        smoothing: float | None = None,
        padding: int = DEFAULT_PADDING,
        correct_smoothing: bool = True,
        preserve_volume: bool = True,
        compensate: bool = True,
    ) -> LevelSet:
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
        correct_smoothing : bool
            Undo, to leading order, the inward shift of a convex surface by the smoothing, the
            voxel footprint of partial volumes and marching cubes: the distance ``d`` to the
            iso-surface becomes ``d - 1/2 sum_a v_a d2d/dx_a2`` near the surface
            (:func:`lsdem.shapes.curvature.curvature_shift`), with ``v_a`` the sum of their
            variances along axis ``a`` (the Gaussian's, ``VOXEL_VARIANCE`` for partial volumes,
            ``MARCHING_CUBES_VARIANCE`` over the square of the refinement, in squared voxel
            sizes); the correction is smoothed over ``CORRECTION_SMOOTHING`` grid nodes. This keeps
            the distribution of the volume, hence the moments of inertia.
        preserve_volume : bool
            Offset the level set by the constant that makes the volume of its body equal the
            volume the mask carries: the sum of the partial volumes, or the voxel count of a
            binary mask, times the voxel volume (a 1-D root solve on the offset).
        compensate : bool
            Compensate the trilinear interpolation bias (see :meth:`from_distance`).

        Returns
        -------
        LevelSet
            In the physical frame of the scan: positions are ``origin + index * spacing``
            re-ordered to (x, y, z).

        Notes
        -----
        The mask is smoothed, its 0.5 iso-surface is extracted by marching cubes with the true
        (possibly anisotropic) voxel size (on the smoothed mask refined ``MASK_OVERSAMPLE`` times
        by cubic interpolation for grains below ``MASK_OVERSAMPLE_BELOW`` voxels across), and the
        distance to it is taken at the grid nodes. That surface lies inside a convex grain by
        about the total variance times the mean curvature (1.6 % of the volume of an ellipsoid
        with semi-axes 12, 8 and 5 voxels, 10 % for a sphere 6 voxels across); the two
        corrections above remove the shift and the volume error, and the moments then follow
        (``docs/shapes.md``: volume as carried by the mask, moments within 0.6 % of the grain's
        from about 10 voxels across). A plain distance transform of a binary mask is off by about
        half a voxel (RMS within 2 voxels of the surface).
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
                raise ShapeError(
                    f"mask touches its crop border on axis {name}: the grain is cut; "
                    "crop with at least one voxel of background around it"
                )
        volume_voxels = float(m.sum()) if not binary else float(np.count_nonzero(m))
        if volume_voxels < 8:
            raise ShapeError(
                f"mask holds only {volume_voxels:.3g} voxels of material; at least 8 are needed to resolve a shape"
            )
        m_xyz, s_xyz = image_to_physical(m, spacing_zyx)
        o_xyz = np.asarray(origin_zyx, dtype=np.float64)[::-1]
        sigma = (0.7 if binary else 0.3) if smoothing is None else float(smoothing)
        pad = int(np.ceil(3 * sigma)) + 2
        m_xyz = np.pad(m_xyz, pad)
        if sigma > 0:
            m_xyz = ndi.gaussian_filter(m_xyz, sigma, mode="constant")
        if not np.any(m_xyz >= 0.5):
            raise ShapeError(
                "mask is too thin: nothing remains at or above 0.5 after smoothing "
                f"with sigma {sigma} voxel; use smoothing=0 or a finer scan"
            )
        across = (6.0 / np.pi * volume_voxels * np.prod(s_xyz) / s_xyz.min() ** 3) ** (1.0 / 3.0)
        k = MASK_OVERSAMPLE if across < MASK_OVERSAMPLE_BELOW else 1
        if k > 1:
            fine = np.meshgrid(*[np.arange((n - 1) * k + 1) / k for n in m_xyz.shape], indexing="ij")
            coefficients = ndi.spline_filter(m_xyz, order=3, mode="constant")
            m_xyz = ndi.map_coordinates(coefficients, np.stack(fine), order=3, mode="constant", prefilter=False)
        verts, faces, _, _ = marching_cubes(m_xyz, level=0.5, spacing=tuple(s_xyz / k))
        verts += o_xyz - pad * s_xyz
        h = float(s_xyz.min()) if spacing is None else _positive(spacing, "spacing")
        phi, origin = _surface_distance(verts, faces, h, padding)
        if correct_smoothing:
            footprint = 0.0 if binary else VOXEL_VARIANCE
            variances = s_xyz**2 * (_discrete_gaussian_variance(sigma) + footprint + MARCHING_CUBES_VARIANCE / k**2)
            phi = phi - ndi.gaussian_filter(curvature_shift(phi, h, variances), CORRECTION_SMOOTHING[int(binary)])
        if preserve_volume:
            phi = phi - _volume_offset(phi, origin, h, volume_voxels * float(np.prod(s_xyz)), compensate)
        return cls.from_distance(phi, origin, h, compensate=compensate)


def _discrete_gaussian_variance(sigma: float) -> float:
    """Variance (voxels^2) of the sampled, normalised kernel of ``scipy.ndimage.gaussian_filter``
    (radius ``int(4 sigma + 0.5)``): well below ``sigma**2`` for sigma under about 0.5 (0.0077
    for 0.3, whose kernel has one tap each side)."""
    if sigma <= 0:
        return 0.0
    x = np.arange(-int(4.0 * sigma + 0.5), int(4.0 * sigma + 0.5) + 1)
    w = np.exp(-0.5 * (x / sigma) ** 2)
    return float(np.sum(w * x**2) / np.sum(w))


def _volume_offset(distance, origin, spacing, target, compensate, tolerance=1e-9, max_iter=12):
    """Constant ``c`` such that the level set built from ``distance - c`` holds volume ``target``.

    The volume grows with ``c`` at the rate of the surface area; secant iterations from the
    Newton step with that rate.
    """

    def volume(c):
        stored = compensate_interpolation(distance - c, spacing) if compensate else distance - c
        return level_set_volume(LevelSet(stored, origin, spacing))

    v0 = volume(0.0)
    area = level_set_surface_area(LevelSet(distance, origin, spacing))
    c_prev, v_prev = 0.0, v0
    c = (target - v0) / area
    for _ in range(max_iter):
        v = volume(c)
        if abs(v - target) <= tolerance * target or v == v_prev:
            break
        c, c_prev, v_prev = c + (target - v) * (c - c_prev) / (v - v_prev), c, v
    return c


def _onto_zero_set(func, points, step, iterations=2):
    """``points`` (n, 3) moved onto the zero set of ``func`` by Newton steps along its gradient
    (central differences). A point whose total move would exceed half of ``step`` (the
    tessellation spacing), or where the function is not finite, is left where it was."""
    p = np.array(points, dtype=np.float64)
    e = 1e-3 * step
    for _ in range(iterations):
        value = func(p)
        grad = np.stack([(func(p + e * u) - func(p - e * u)) / (2 * e) for u in np.eye(3)], axis=1)
        norm2 = np.einsum("ij,ij->i", grad, grad)
        with np.errstate(divide="ignore", invalid="ignore"):
            move = (value / norm2)[:, None] * grad
        candidate = p - move
        ok = np.all(np.isfinite(candidate), axis=1) & (np.linalg.norm(candidate - points, axis=1) < 0.5 * step)
        p[ok] = candidate[ok]
    return p


def _surface_distance(vertices, faces, spacing, padding):
    """Exact signed distance to a closed surface at the nodes of a grid centred on its bounding
    box with ``padding`` nodes beyond it: (phi (nx, ny, nz), origin (3,))."""
    vertices = np.asarray(vertices, dtype=np.float64)
    lower, upper = vertices.min(axis=0), vertices.max(axis=0)
    grid = _centred_grid(0.5 * (upper - lower), spacing, padding, 0.5 * (lower + upper))
    pts = _points(*grid)
    phi = signed_distance_to_mesh(vertices, faces, pts.reshape(-1, 3), scale=spacing)
    return phi.reshape(pts.shape[:3]), grid[0]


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
