"""A particle shape: a body-frame level set, surface nodes, mass properties and descriptors."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.ndimage as ndi

from ..errors import ShapeError
from .descriptors import compute_descriptors
from .levelset import DEFAULT_PADDING, LevelSet, _centred_grid, _points
from .mass import level_set_mass_properties, level_set_surface_area, mesh_mass_properties
from .nodes import node_count_for_spacing, surface_nodes
from .pose import Pose

#: Default number of surface nodes per shape.
DEFAULT_NODES = 500

#: Smallest volume, in grid cells, that still resolves a shape.
MIN_VOLUME_CELLS = 8.0

#: Relative disagreement between level-set and marching-cubes volumes that triggers a warning.
#: Marching cubes of a compensated grid underestimates a convex volume by about
#: 0.1 % x (10 h / R)^2 (0.6 % x (10 h / R)^2 on plain distance samples), so only a gross
#: disagreement (a broken field, a grid far too coarse) is reported.
MASS_CHECK_TOLERANCE = 0.10


@dataclass(frozen=True, eq=False)
class Shape:
    """A rigid particle shape in its principal frame.

    The body frame has the centre of mass at the origin and the principal axes of inertia along
    x, y, z, in ascending order of principal moment (x is the long axis).

    Attributes
    ----------
    level_set : LevelSet
        Signed distance in the body frame.
    nodes : ndarray, shape (n, 3)
        Surface nodes, body frame (length).
    node_areas : ndarray, shape (n,)
        Area weight of each node (length^2); they sum to the surface area.
    node_normals : ndarray, shape (n, 3)
        Unit outward normals at the nodes.
    volume : float
        Volume (length^3); mass is density times volume.
    inertia : ndarray, shape (3,)
        Principal moments of inertia per unit density (length^5), ascending.
    bounding_radius : float
        Radius of a sphere about the centre of mass enclosing the shape (length).
    descriptors : dict
        Shape descriptors (:mod:`lsdem.shapes.descriptors`), plus ``mass_check``: relative difference of
        the marching-cubes volume from the level-set volume.
    pose : Pose
        Body frame to the frame the shape came from (for a scanned grain: the scan).
    name : str
        Free label (e.g. "grain 17").
    sphere_radius : float
        Radius of an analytic sphere (:meth:`sphere`), 0 for a level-set shape. The contacts of
        a sphere use its exact geometry (no nodes); its level set and nodes serve the other tools
        (rendering, packing fraction).
    """

    level_set: LevelSet
    nodes: np.ndarray
    node_areas: np.ndarray
    node_normals: np.ndarray
    volume: float
    inertia: np.ndarray
    bounding_radius: float
    descriptors: dict = field(repr=False)
    pose: Pose = field(default_factory=Pose.identity)
    name: str = ""
    sphere_radius: float = 0.0

    def __post_init__(self):
        for name in ("nodes", "node_areas", "node_normals", "inertia"):
            a = np.array(getattr(self, name), dtype=np.float64)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def n_nodes(self) -> int:
        return int(len(self.nodes))

    @property
    def surface_area(self) -> float:
        return float(self.descriptors["surface_area"])

    @classmethod
    def sphere(cls, radius: float, spacing: float | None = None, n_nodes: int = 100, name: str = "") -> Shape:
        """An analytic sphere: exact volume, inertia and contacts (the engine uses its radius,
        not its nodes); a coarse level set (``spacing``, default a fifth of the radius) and
        ``n_nodes`` nodes for the tools that draw or sample shapes.

        Raises
        ------
        ShapeError
            For a radius that is not a positive finite number.
        """
        from dataclasses import replace

        r = float(radius)
        if not (math.isfinite(r) and r > 0):
            raise ShapeError(f"Shape.sphere: radius must be a positive finite number; got {radius!r}")
        base = cls.from_level_set(LevelSet.sphere(r, 0.2 * r if spacing is None else float(spacing)), n_nodes)
        volume = 4.0 / 3.0 * math.pi * r**3
        return replace(
            base,
            volume=volume,
            inertia=np.full(3, 0.4 * volume * r * r),
            bounding_radius=r,
            sphere_radius=r,
            name=name or "sphere",
        )

    @classmethod
    def from_level_set(
        cls,
        level_set: LevelSet,
        n_nodes: int | None = None,
        *,
        node_spacing: float | None = None,
        seed: int = 0,
        name: str = "",
        padding: int = DEFAULT_PADDING,
    ) -> Shape:
        """Build a shape from a level set in any frame.

        Parameters
        ----------
        level_set : LevelSet
            The particle, in the frame it came from (e.g. scan coordinates).
        n_nodes : int, optional
            Number of surface nodes (default 500 unless ``node_spacing`` is given).
        node_spacing : float, optional
            Target distance between neighbouring nodes (length), instead of ``n_nodes``.
        seed : int
            Seed of the node sampling.
        name : str
            Label kept with the shape.
        padding : int
            Grid padding, in nodes, of a re-sampled body-frame grid.

        Returns
        -------
        Shape
            In the principal frame; ``pose`` maps it back to the input frame.

        Notes
        -----
        The principal frame comes from the level set's mass properties. When it differs from the
        input frame by a permutation and sign flip of axes (as for the analytic constructors), the
        grid is re-indexed exactly; otherwise the field is resampled on a new body-aligned grid of
        the same spacing by cubic B-spline interpolation of the source grid.
        """
        h = level_set.spacing
        source = level_set_mass_properties(level_set)
        if source.volume < MIN_VOLUME_CELLS * h**3:
            raise ShapeError(
                f"shape volume {source.volume:.3g} is below {MIN_VOLUME_CELLS:g} grid cells "
                f"(spacing {h:.3g}): zero-volume or one-voxel shapes cannot be resolved"
            )
        moments, axes = source.principal()
        body_ls = _to_body_frame(level_set, axes, source.centroid, padding)
        # remove the residual offset of a re-sampled grid exactly, by moving its origin
        residual = level_set_mass_properties(body_ls).centroid
        body_ls = body_ls.shifted(-residual)
        pose = Pose(axes, source.centroid + axes @ residual)

        mesh = body_ls.to_mesh()
        area = level_set_surface_area(body_ls)
        if n_nodes is None:
            n_nodes = DEFAULT_NODES if node_spacing is None else node_count_for_spacing(area, node_spacing)
        elif node_spacing is not None:
            raise ShapeError("give n_nodes or node_spacing, not both")
        nodes = surface_nodes(body_ls, mesh, n_nodes, area, seed=seed)
        descriptors = compute_descriptors(source.volume, area, body_ls, mesh, nodes)
        mesh_volume = mesh_mass_properties(mesh).volume
        descriptors["mass_check"] = float(mesh_volume / source.volume - 1.0)
        if abs(descriptors["mass_check"]) > MASS_CHECK_TOLERANCE:
            warnings.warn(
                f"shape {name or '(unnamed)'}: marching-cubes volume differs from the level-set "
                f"volume by {100 * descriptors['mass_check']:.1f}%: the grid is too coarse for "
                "this shape",
                stacklevel=2,
            )
        return cls(
            level_set=body_ls,
            nodes=nodes.points,
            node_areas=nodes.areas,
            node_normals=nodes.normals,
            volume=source.volume,
            inertia=moments,
            bounding_radius=descriptors["bounding_radius"],
            descriptors=descriptors,
            pose=pose,
            name=name,
        )

    def surface_mesh(self, frame: str = "body", oversample: int = 2):
        """Surface (trimesh) in the ``"body"`` frame or the ``"source"`` frame.

        Marching cubes of the level set refined ``oversample`` times by cubic interpolation (see
        :meth:`LevelSet.to_mesh`): with the default 2, the mesh volume is within about 0.6 % of
        :attr:`volume` for a grain 10 h across and 0.15 % for one 20 h across.
        """
        if frame not in ("body", "source"):
            raise ShapeError(f"frame must be 'body' or 'source'; got {frame!r}")
        mesh = self.level_set.to_mesh(oversample=oversample)
        if frame == "source":
            mesh.apply_transform(_homogeneous(self.pose))
        return mesh


def _homogeneous(pose: Pose) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = pose.rotation
    m[:3, 3] = pose.translation
    return m


def _to_body_frame(level_set: LevelSet, axes: np.ndarray, centroid: np.ndarray, padding: int) -> LevelSet:
    """The level set expressed in the frame x_body = axes.T @ (x - centroid)."""
    perm = np.abs(axes).argmax(axis=0)
    if np.allclose(np.abs(axes), np.eye(3)[:, perm], atol=1e-9) and len(set(perm)) == 3:
        signs = axes[perm, [0, 1, 2]]
        phi = np.transpose(level_set.phi, perm)
        origin = np.empty(3)
        for b, (a, sgn) in enumerate(zip(perm, signs)):
            if sgn < 0:
                phi = np.flip(phi, axis=b)
                origin[b] = -(level_set.upper[a] - centroid[a])
            else:
                origin[b] = level_set.origin[a] - centroid[a]
        return LevelSet(np.ascontiguousarray(phi), origin, level_set.spacing)
    # General rotation: resample the field on a body-aligned grid. Cubic B-spline interpolation
    # of the distance samples keeps the surface within about 0.005 h of the source; re-meshing
    # (marching-cubes chords lie inside a convex surface) or trilinear resampling would shrink
    # the body by about 0.03 h each time (1 % of the volume of a grain 20 h across).
    h = level_set.spacing
    verts = (level_set.to_mesh().vertices - centroid) @ axes
    lower, upper = verts.min(axis=0), verts.max(axis=0)
    origin, dims, _ = _centred_grid(0.5 * (upper - lower), h, padding, 0.5 * (lower + upper))
    source_points = _points(origin, dims, h).reshape(-1, 3) @ axes.T + centroid
    # outside the source grid (only padding corners of the new grid): the lower bound of evaluate()
    phi, _ = level_set.evaluate(source_points)
    index = (source_points - level_set.origin) / h
    inside = np.all((index >= 0) & (index <= np.array(level_set.dims) - 1), axis=1)
    coefficients = ndi.spline_filter(level_set.phi.astype(np.float64), order=3, mode="nearest")
    phi[inside] = ndi.map_coordinates(coefficients, index[inside].T, order=3, mode="nearest", prefilter=False)
    return LevelSet(phi.reshape(dims), origin, h)
