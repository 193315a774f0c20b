"""The HDF5 file format of a particle library (schema documented in docs/library_schema.md)."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np

from .. import __version__
from ..atomic import atomic_hdf5, check_writable
from ..errors import LibraryFormatError, LsdemError
from .levelset import LevelSet
from .pose import Pose

FORMAT_NAME = "lsdem.particle_library"
SCHEMA_VERSION = 1

#: Unit of each dataset with one, as a power of the library's length unit ``L`` (substituted on
#: writing: ``m`` unless the provenance names another ``units``). Descriptors are added by name.
DATASET_UNITS = {
    "grids/phi": "L",
    "grids/origin": "L",
    "grids/spacing": "L",
    "nodes/points": "L",
    "nodes/areas": "L^2",
    "nodes/normals": "1",
    "shapes/volume": "L^3",
    "shapes/inertia": "L^5",
    "shapes/bounding_radius": "L",
    "shapes/sphere_radius": "L",
    "shapes/pose_rotation": "1",
    "shapes/pose_translation": "L",
}

#: Units of the standard descriptors (``docs/library_schema.md``), in the same notation.
DESCRIPTOR_UNITS = {
    "volume": "L^3",
    "surface_area": "L^2",
    "equivalent_diameter": "L",
    "sphericity": "1",
    "length_L": "L",
    "length_I": "L",
    "length_S": "L",
    "elongation": "1",
    "flatness": "1",
    "convexity": "1",
    "roundness": "1",
    "inscribed_radius": "L",
    "bounding_radius": "L",
    "mass_check": "1",
}


def length_unit(provenance) -> str:
    """The length unit of a library's shapes: the provenance's ``units`` entry, else ``"m"``."""
    unit = provenance.get("units") if isinstance(provenance, dict) else None
    return str(unit) if isinstance(unit, str) and unit else "m"


def _units(names, length: str) -> dict:
    """``DATASET_UNITS`` and the descriptors' units for the datasets ``names``, with ``L`` replaced."""
    table = {**DATASET_UNITS, **{f"descriptors/{k}": u for k, u in DESCRIPTOR_UNITS.items()}}
    return {k: u.replace("L", length) for k, u in table.items() if k in names}


#: Readers of older schema versions: version -> function(h5py.File) -> dict of arrays with the
#: keys that :func:`_read_v1` returns (what the current schema holds).
MIGRATIONS: dict = {}


def check_library_path(path) -> Path:
    """``path`` as a library file name, or LibraryFormatError (OutputError where it cannot be
    written there, :func:`lsdem.atomic.check_writable`): check it before the work that produces
    the library."""
    path = Path(path)
    if path.suffix.lower() not in (".h5", ".hdf5"):
        raise LibraryFormatError(f"{path}: a library file must end in .h5 or .hdf5")
    return check_writable(path)


def save_library(library, path) -> Path:
    """Write ``library`` to ``path`` (HDF5), atomically: a temporary file in the same folder is
    renamed over the target only once it is complete."""
    path = check_library_path(path)
    packed = library.packed
    shapes = library.shapes
    with atomic_hdf5(path, size_hint=packed.phi.nbytes) as f:  # the grids are most of the file
        f.attrs["format"] = FORMAT_NAME
        f.attrs["schema_version"] = SCHEMA_VERSION
        f.attrs["lsdem_version"] = __version__
        f.attrs["n_shapes"] = len(shapes)
        f.attrs["provenance"] = json.dumps(library.provenance, default=str)
        g = f.create_group("grids")
        g.create_dataset("phi", data=packed.phi, compression="gzip", shuffle=True)
        g["offset"], g["dims"], g["origin"], g["spacing"] = (
            packed.grid_offset,
            packed.grid_dims,
            packed.grid_origin,
            packed.grid_spacing,
        )
        n = f.create_group("nodes")
        n["start"], n["points"], n["areas"] = packed.node_start, packed.nodes, packed.node_areas
        n["normals"] = np.concatenate([s.node_normals for s in shapes])
        s = f.create_group("shapes")
        s["volume"], s["inertia"], s["bounding_radius"] = packed.volume, packed.inertia, packed.bounding_radius
        s["sphere_radius"] = packed.sphere_radius
        s["pose_rotation"] = np.array([sh.pose.rotation for sh in shapes])
        s["pose_translation"] = np.array([sh.pose.translation for sh in shapes])
        s.create_dataset("name", data=[sh.name for sh in shapes], dtype=h5py.string_dtype())
        _write_table(
            f.create_group("descriptors"), {k: [sh.descriptors[k] for sh in shapes] for k in shapes[0].descriptors}
        )
        _write_table(f.create_group("columns"), library.columns)
        names = set()
        f.visit(names.add)
        units = _units(names, length_unit(library.provenance))
        f.attrs["format_version"] = SCHEMA_VERSION
        f.attrs["units"] = json.dumps(units, sort_keys=True)
        f.attrs["axis_order"] = "x, y, z"
        for name, unit in units.items():
            f[name].attrs["units"] = unit
    return path


def _write_table(group, table):
    for key, values in table.items():
        values = np.asarray(values)
        if values.dtype.kind in "OUS":
            group.create_dataset(key, data=[str(v) for v in values], dtype=h5py.string_dtype())
        else:
            group[key] = values


def _read_table(group) -> dict:
    out = {}
    for key, ds in group.items():
        values = ds[()]
        if values.dtype.kind in "OS":
            values = np.array([v.decode() if isinstance(v, bytes) else v for v in values], dtype=object)
        out[key] = values
    return out


def _read_v1(f) -> dict:
    """Every array of a schema-v1 file, by name (the form every migration also returns)."""
    g, n, s = f["grids"], f["nodes"], f["shapes"]
    return {
        "phi": g["phi"][()],
        "offset": g["offset"][()],
        "dims": g["dims"][()],
        "origin": g["origin"][()],
        "spacing": g["spacing"][()],
        "start": n["start"][()],
        "points": n["points"][()],
        "areas": n["areas"][()],
        "normals": n["normals"][()],
        "volume": s["volume"][()],
        "inertia": s["inertia"][()],
        "radius": s["bounding_radius"][()],
        # analytic spheres (Shape.sphere); files written before them have none
        "sphere_radius": s["sphere_radius"][()] if "sphere_radius" in s else np.zeros(len(s["volume"])),
        "rotation": s["pose_rotation"][()],
        "translation": s["pose_translation"][()],
        "names": [v.decode() if isinstance(v, bytes) else str(v) for v in s["name"][()]],
        "descriptors": _read_table(f["descriptors"]),
        "columns": _read_table(f["columns"]),
        "provenance": json.loads(f.attrs["provenance"]),
    }


def load_library(path):
    """Read a library file; raise LibraryFormatError naming the file and what is wrong.

    Files of the current schema are read directly; files of an older schema version ``v`` are
    read by ``MIGRATIONS[v]``, which returns the same arrays as the current reader.
    """
    from .library import ParticleLibrary
    from .shape import Shape

    path = Path(path)
    if not path.is_file():
        raise LibraryFormatError(f"{path}: no such library file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise LibraryFormatError(f"{path}: not a readable HDF5 file (truncated or foreign): {exc}") from exc
    with f:
        fmt = f.attrs.get("format")
        if fmt != FORMAT_NAME:
            raise LibraryFormatError(f"{path}: not a particle library (format attribute {fmt!r})")
        try:
            version = int(f.attrs.get("schema_version", -1))
        except (TypeError, ValueError) as exc:
            raise LibraryFormatError(
                f"{path}: schema_version attribute {f.attrs.get('schema_version')!r} is not an integer"
            ) from exc
        if version > SCHEMA_VERSION:
            raise LibraryFormatError(
                f"{path}: written with library schema v{version} by lsdem {f.attrs.get('lsdem_version')}; "
                f"this lsdem {__version__} reads up to v{SCHEMA_VERSION}: upgrade lsdem"
            )
        if version != SCHEMA_VERSION and version not in MIGRATIONS:
            raise LibraryFormatError(f"{path}: library schema v{version} is not supported")
        reader = _read_v1 if version == SCHEMA_VERSION else MIGRATIONS[version]
        try:
            data = reader(f)
        except KeyError as exc:
            raise LibraryFormatError(f"{path}: missing dataset or attribute ({exc.args[0]})") from exc
        except OSError as exc:
            raise LibraryFormatError(f"{path}: data cannot be read (truncated file?): {exc}") from exc
    phi, offset, dims, start = data["phi"], data["offset"], data["dims"], data["start"]
    count = int(len(offset))
    for name, arr in (
        ("grids/dims", dims),
        ("nodes/start", start[:-1]),
        ("shapes/volume", data["volume"]),
        ("shapes/name", data["names"]),
    ):
        if len(arr) != count:
            raise LibraryFormatError(f"{path}: {name} has {len(arr)} rows for {count} shapes")
    shapes = []
    for i in range(count):
        size = int(np.prod(dims[i]))
        if offset[i] + size > len(phi):
            raise LibraryFormatError(f"{path}: grid of shape {i} runs past the end of grids/phi")
        sl = slice(start[i], start[i + 1])
        _check_physical(path, i, data, sl)
        try:
            ls = LevelSet(phi[offset[i] : offset[i] + size].reshape(dims[i]), data["origin"][i], data["spacing"][i])
            pose = Pose(data["rotation"][i], data["translation"][i])
        except LsdemError as exc:
            raise LibraryFormatError(f"{path}: shape {i} is invalid: {exc}") from exc
        shapes.append(
            Shape(
                level_set=ls,
                nodes=data["points"][sl],
                node_areas=data["areas"][sl],
                node_normals=data["normals"][sl],
                volume=float(data["volume"][i]),
                inertia=data["inertia"][i],
                bounding_radius=float(data["radius"][i]),
                descriptors={k: _scalar(v[i]) for k, v in data["descriptors"].items()},
                pose=pose,
                name=data["names"][i],
                sphere_radius=float(data["sphere_radius"][i]) if "sphere_radius" in data else 0.0,
            )
        )
    return ParticleLibrary(tuple(shapes), data["provenance"], data["columns"])


def _check_physical(path, i: int, data: dict, nodes: slice) -> None:
    """Refuse a shape whose stored data make no physical sense, naming the file, shape and field:
    a non-positive or non-finite volume or moment of inertia, non-finite node data, negative node
    areas, or a bounding radius that does not enclose the nodes of a level-set grain (the grid's
    own values are checked by :class:`lsdem.LevelSet`)."""
    name = data["names"][i]
    where = f"{path}: shape {i}" + (f" ({name})" if name else "")
    volume = float(data["volume"][i])
    if not (np.isfinite(volume) and volume > 0):
        raise LibraryFormatError(f"{where}: shapes/volume must be positive; got {volume!r}")
    inertia = np.asarray(data["inertia"][i], dtype=np.float64)
    if not (
        np.all(np.isfinite(inertia)) and np.all(np.linalg.eigvalsh(inertia) > 0 if inertia.ndim == 2 else inertia > 0)
    ):
        raise LibraryFormatError(f"{where}: shapes/inertia must be positive definite; got {inertia.tolist()!r}")
    points, areas = np.asarray(data["points"][nodes]), np.asarray(data["areas"][nodes])
    for field, arr in (("nodes/points", points), ("nodes/areas", areas), ("nodes/normals", data["normals"][nodes])):
        if not np.all(np.isfinite(arr)):
            raise LibraryFormatError(f"{where}: {field} holds non-finite values")
    if np.any(areas < 0):
        raise LibraryFormatError(f"{where}: nodes/areas must be >= 0; the smallest is {float(areas.min())!r}")
    radius = float(data["radius"][i])
    reach = float(np.linalg.norm(points, axis=1).max()) if len(points) else 0.0
    if "sphere_radius" in data and data["sphere_radius"][i] > 0:
        reach = 0.0  # an analytic sphere: its nodes only draw it, the contacts use its radius
    if not (np.isfinite(radius) and radius > 0) or reach > radius * (1 + 1e-9):
        raise LibraryFormatError(
            f"{where}: shapes/bounding_radius {radius!r} m does not enclose the nodes (the farthest lies {reach:.6g} m from "
            "the centre): contacts would be missed"
        )


def _scalar(value):
    return value if isinstance(value, str) else float(value)
