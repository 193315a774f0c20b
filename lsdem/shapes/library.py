"""A particle library: many shapes, their descriptor table and their provenance."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..errors import ShapeError
from .levelset import LevelSet
from .packed import PackedLibrary, pack
from .shape import Shape


@dataclass(frozen=True, eq=False)
class ParticleLibrary:
    """An ordered set of shapes; shape ids are positions in it.

    Parameters
    ----------
    shapes : sequence of Shape
    provenance : dict
        JSON-serialisable facts about where the library came from (scan file, voxel size,
        segmentation path, creation date, ...).
    columns : dict of str -> ndarray, optional
        Extra per-shape data (e.g. ``label_id`` of each grain in the scan), each of length
        ``len(shapes)``; they join the descriptor table.
    """

    shapes: tuple
    provenance: dict = field(default_factory=dict)
    columns: dict = field(default_factory=dict)

    def __post_init__(self):
        shapes = tuple(self.shapes)
        if not shapes:
            raise ShapeError("a particle library needs at least one shape")
        for i, s in enumerate(shapes):
            if not isinstance(s, Shape):
                raise ShapeError(f"library entry {i} is a {type(s).__name__}, not a Shape")
        columns = {}
        for name, values in dict(self.columns).items():
            values = np.asarray(values)
            if values.shape[:1] != (len(shapes),):
                raise ShapeError(f"library column {name!r} has {values.shape[:1]} rows; expected {len(shapes)}")
            columns[name] = values
        object.__setattr__(self, "shapes", shapes)
        object.__setattr__(self, "provenance", dict(self.provenance))
        object.__setattr__(self, "columns", columns)

    def __len__(self) -> int:
        return len(self.shapes)

    def __getitem__(self, index: int) -> Shape:
        return self.shapes[index]

    def __iter__(self):
        return iter(self.shapes)

    # ------------------------------------------------------------------ views
    def table(self) -> dict:
        """Descriptor table: dict of equal-length arrays, one row per shape (pandas-ready)."""
        n = len(self.shapes)
        table = {"shape_id": np.arange(n), "name": np.array([s.name for s in self.shapes], dtype=object)}
        for key in self.shapes[0].descriptors:
            values = [s.descriptors.get(key, np.nan) for s in self.shapes]
            table[key] = np.array(values, dtype=object if isinstance(values[0], str) else np.float64)
        inertia = np.array([s.inertia for s in self.shapes])
        for a, axis in enumerate("xyz"):
            table[f"inertia_{axis}"] = inertia[:, a]
        table["n_nodes"] = np.array([s.n_nodes for s in self.shapes])
        table["grid_spacing"] = np.array([s.level_set.spacing for s in self.shapes])
        table.update(self.columns)
        return table

    def to_pandas(self):
        """The descriptor table as a pandas DataFrame (needs pandas)."""
        try:
            import pandas as pd
        except ImportError as exc:  # pandas is optional
            raise ImportError("to_pandas() needs pandas: pip install pandas") from exc
        return pd.DataFrame(self.table())

    def subset(self, indices) -> ParticleLibrary:
        """A library of the shapes at ``indices`` (ints or a boolean mask), in that order."""
        selection = np.asarray(indices)
        if selection.size == 0:  # an empty list is float to numpy, not an index
            raise ShapeError("subset selects no shape")
        try:
            idx = np.arange(len(self.shapes))[selection]
        except IndexError as exc:
            raise ShapeError(f"subset of a library of {len(self.shapes)} shapes: {exc}") from exc
        if idx.size == 0:
            raise ShapeError("subset selects no shape")
        provenance = dict(self.provenance)
        provenance["subset_of"] = provenance.get("name", "library")
        return ParticleLibrary(
            tuple(self.shapes[i] for i in idx), provenance, {k: v[idx] for k, v in self.columns.items()}
        )

    def filter(self, predicate) -> ParticleLibrary:
        """Shapes whose table row satisfies ``predicate(table) -> bool array``,
        e.g. ``lib.filter(lambda t: t["elongation"] > 0.7)``."""
        return self.subset(np.asarray(predicate(self.table()), dtype=bool))

    @cached_property
    def packed(self) -> PackedLibrary:
        """Flat arrays of every shape for the kernels (built once)."""
        return pack(self.shapes)

    def stats(self, **options) -> dict:
        """Size distribution, descriptor statistics and shape polydispersity
        (see :func:`lsdem.shapes.stats.library_stats`)."""
        from .stats import library_stats

        return library_stats(self, **options)

    # ------------------------------------------------------------------ files
    def save(self, path) -> Path:
        """Write the library to an HDF5 file (atomically); see docs/library_schema.md."""
        from .library_io import save_library

        return save_library(self, path)

    @classmethod
    def load(cls, path) -> ParticleLibrary:
        """Read a library written by :meth:`save`."""
        from .library_io import load_library

        return load_library(path)

    def export_meshes(self, folder, frame: str = "body", file_type: str = "stl") -> list[Path]:
        """Write each shape's surface as ``shape_0000.<file_type>`` (STL, PLY, OBJ) in ``folder``.

        ``frame="source"`` places every grain at its pose in the frame it came from (the scan).
        """
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        paths = []
        for i, shape in enumerate(self.shapes):
            path = folder / f"shape_{i:04d}.{file_type}"
            with atomic_path(path) as tmp:
                shape.surface_mesh(frame).export(tmp, file_type=file_type)
            paths.append(path)
        return paths

    @classmethod
    def from_meshes(
        cls, paths, spacing: float, n_nodes: int | None = None, seed: int = 0, **shape_options
    ) -> ParticleLibrary:
        """Build a library from closed mesh files, one shape per file."""
        paths = [Path(p) for p in paths]
        shapes = tuple(
            Shape.from_level_set(LevelSet.from_mesh(p, spacing), n_nodes, seed=seed, name=p.stem, **shape_options)
            for p in paths
        )
        return cls(shapes, {"source": "meshes", "files": [str(p) for p in paths], "grid_spacing": spacing})
