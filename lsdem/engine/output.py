"""Outputs: HDF5 trajectories, checkpoints, surface export for ParaView, progress display.

Every file is written to a temporary name beside its destination and moved into place with
``os.replace``, so a crash never leaves a truncated file under the final name.

Trajectory layout (HDF5): ``/time`` (F,), ``/step`` (F,), one dataset ``/<field>`` (F, N, 3|4) per
recorded field, ``/energy/<term>`` (F,), attributes ``dt``, ``t_c``, ``n_particles`` and
``/shape_id``, ``/material_id`` (N,). With the field ``contacts``, the pairs in contact at each
frame are stored ragged: ``/contacts/start`` (F + 1,) row pointer into ``/contacts/pair_i``,
``/contacts/pair_j`` (M,) (``pair_j >= N``: wall plane ``pair_j - N``), ``/contacts/force``
(M, 3), the total contact force on ``pair_i`` (N), and ``/contacts/branch`` (M, 3), the vector
from the centre of ``pair_i`` to the centre of ``pair_j`` (through the periodic image the pair
acts across) or, for a wall, to the foot of the centre on the wall plane (m); files written
before ``branch`` was recorded have none.

Both trajectories and checkpoints describe themselves in root attributes: ``format``
(:data:`TRAJECTORY_FORMAT`, :data:`CHECKPOINT_FORMAT`), ``format_version``, ``lsdem_version``,
``units`` (a JSON object: dataset path or attribute name -> unit), ``axis_order`` (``"x, y, z"``)
and ``quaternion_order`` (``"w, x, y, z"``, scalar first: scipy's ``Rotation`` wants
``q[:, [1, 2, 3, 0]]``); every dataset with a unit carries it in its own ``units`` attribute.
The readers accept files without these attributes. docs/library_schema.md documents each layout.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

import h5py
import numpy as np

from .. import __version__
from ..atomic import atomic_hdf5, atomic_path
from ..errors import SimulationError
from . import contact as C

#: ``format`` attribute of a trajectory file.
TRAJECTORY_FORMAT = "lsdem-trajectory"
#: ``format_version`` of the trajectory layout.
TRAJECTORY_VERSION = 1
#: ``format`` attribute of a checkpoint file.
CHECKPOINT_FORMAT = "lsdem-checkpoint"
#: Version of the checkpoint layout (its ``format_version``, also kept as ``version``).
CHECKPOINT_VERSION = 2
#: Order of the components of every stored quaternion: scalar first.
QUATERNION_ORDER = "w, x, y, z"
#: Order of the components of every stored physical vector.
AXIS_ORDER = "x, y, z"

#: Units of the trajectory's per-particle fields (the quaternion is dimensionless, "1").
FIELD_UNITS = {
    "position": "m",
    "quaternion": "1",
    "velocity": "m/s",
    "angular_velocity": "rad/s",
    "force": "N",
    "torque": "N m",
}

#: Units of the checkpoint's datasets and scalar attributes that have one; the other arrays are
#: the engine's internal state (pair memories, indices, counters, mixed-unit ledgers).
CHECKPOINT_UNITS = {
    "state/position": "m",
    "state/quaternion": "1",
    "state/velocity": "m/s",
    "state/angular_momentum": "kg m^2/s",
    "force": "N",
    "torque": "N m",
    "wall_offset": "m",
    "neighbour_reference": "m",
    "neighbour_wall_reference": "m",
    "time": "s",
    "dt": "s",
    "spring_dt": "s",
}

#: Root attributes that describe a file rather than hold data.
DESCRIPTIVE_ATTRIBUTES = ("format", "format_version", "lsdem_version", "units", "axis_order", "quaternion_order")


def describe(f, fmt: str, version: int, units: dict, quaternions: bool = True) -> None:
    """Write the descriptive root attributes of an lsdem HDF5 file and each dataset's ``units``.

    Parameters
    ----------
    f : h5py.File
        Open for writing.
    fmt : str
        ``format`` attribute (e.g. :data:`TRAJECTORY_FORMAT`).
    version : int
        ``format_version`` attribute.
    units : dict of str -> str
        Unit of each dataset path or root attribute name; stored as JSON in the root attribute
        ``units`` and, for the datasets present in the file, as their ``units`` attribute.
    quaternions : bool
        Write ``quaternion_order`` (the file holds quaternions).
    """
    f.attrs["format"] = fmt
    f.attrs["format_version"] = int(version)
    f.attrs["lsdem_version"] = __version__
    f.attrs["units"] = json.dumps(units, sort_keys=True)
    f.attrs["axis_order"] = AXIS_ORDER
    if quaternions:
        f.attrs["quaternion_order"] = QUATERNION_ORDER
    for name, unit in units.items():
        if name in f and isinstance(f[name], h5py.Dataset):
            f[name].attrs["units"] = unit


def _field(sim, name):
    st = sim.state
    if name == "angular_velocity":
        return sim.angular_velocity()
    if name == "force":
        return sim.force
    if name == "torque":
        return sim.torque
    return getattr(st, name)


class TrajectoryWriter:
    """Append frames of particle fields to an HDF5 file (atomically replaced on :meth:`close`)."""

    def __init__(self, path, fields, sim):
        self.path = Path(path)
        self._ctx = atomic_hdf5(self.path, stream=True)
        self.file = self._ctx.__enter__()
        n = sim.state.n
        self.contacts = "contacts" in fields
        self.fields = tuple(name for name in fields if name != "contacts")
        f = self.file
        f.attrs.update(dt=sim.dt, t_c=sim.t_c, n_particles=n)
        f.create_dataset("shape_id", data=sim.state.shape_id)
        f.create_dataset("material_id", data=sim.state.material_id)
        f.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8")
        f.create_dataset("step", shape=(0,), maxshape=(None,), dtype="i8")
        for name in self.fields:
            width = 4 if name == "quaternion" else 3
            f.create_dataset(name, shape=(0, n, width), maxshape=(None, n, width), dtype="f8", chunks=(1, n, width))
        self.energy_terms = tuple(sim.energy().as_dict())
        for term in self.energy_terms:
            f.create_dataset(f"energy/{term}", shape=(0,), maxshape=(None,), dtype="f8")
        if self.contacts:
            f.create_dataset("contacts/start", data=np.zeros(1, np.int64), maxshape=(None,))
            for name in ("pair_i", "pair_j"):
                f.create_dataset(f"contacts/{name}", shape=(0,), maxshape=(None,), dtype="i8")
            for name in ("force", "branch"):
                f.create_dataset(f"contacts/{name}", shape=(0, 3), maxshape=(None, 3), dtype="f8")
        units = {"time": "s", "dt": "s", "t_c": "s", **{k: FIELD_UNITS[k] for k in self.fields if k in FIELD_UNITS}}
        units.update({f"energy/{t}": "1" if t == "relative_error" else "J" for t in self.energy_terms})
        if self.contacts:
            units.update({"contacts/force": "N", "contacts/branch": "m"})
        describe(f, TRAJECTORY_FORMAT, TRAJECTORY_VERSION, units, quaternions="quaternion" in self.fields)

    def write(self, sim):
        f = self.file
        k = f["time"].shape[0]
        for name in ("time", "step", *self.fields, *(f"energy/{t}" for t in self.energy_terms)):
            f[name].resize(k + 1, axis=0)
        f["time"][k] = sim.time
        f["step"][k] = sim.step_count
        for name in self.fields:
            f[name][k] = _field(sim, name)
        for term, value in sim.energy().as_dict().items():
            f[f"energy/{term}"][k] = value
        if self.contacts:
            c = sim.contacts()
            start = f["contacts/start"]
            m0, m = int(start[-1]), len(c["pair_i"])
            start.resize(k + 2, axis=0)
            start[k + 1] = m0 + m
            c["branch"] = contact_branches(sim, c)
            for name in ("pair_i", "pair_j", "force", "branch"):
                f[f"contacts/{name}"].resize(m0 + m, axis=0)
                f[f"contacts/{name}"][m0:] = c[name]

    def close(self):
        self.file.close()
        self._ctx.__exit__(None, None, None)

    def abort(self):
        self.file.close()
        with contextlib.suppress(Exception):
            self._ctx.__exit__(RuntimeError, RuntimeError("aborted"), None)


def contact_branches(sim, contacts) -> np.ndarray:
    """Branch vectors of the pairs in contact now, in the order of :meth:`Simulation.contacts`.

    Parameters
    ----------
    sim : Simulation
    contacts : dict
        :meth:`Simulation.contacts` of ``sim`` now.

    Returns
    -------
    ndarray, shape (M, 3)
        From the centre of ``pair_i`` to the centre of ``pair_j`` (through the periodic image the
        pair acts across), or for a wall plane ``w`` to the foot of the centre on the plane,
        ``-(n_w . x_i - offset_w) n_w`` (m).
    """
    sel = sim.pairs.out_e[:, C.E_PATCHES] > 0  # the selection of Simulation.contacts
    branch = sim.branch_vectors()[sel]
    pair_i, pair_j = contacts["pair_i"], contacts["pair_j"]
    if len(branch) != len(pair_i):
        raise SimulationError("contact_branches: the contacts do not match the simulation's pairs now")
    wall = pair_j >= sim.state.n
    if np.any(wall):
        w = pair_j[wall] - sim.state.n
        normal = sim.walls.normal[w]
        x = sim.state.position[pair_i[wall]]
        height = np.einsum("ma,ma->m", normal, x) - sim.wall_offset[w]
        branch[wall] = -height[:, None] * normal
    return branch


def _open_to_read(path, what: str):
    """``h5py.File(path, "r")``, or SimulationError naming the file: no such file, or not HDF5."""
    path = Path(path)
    if not path.is_file():
        raise SimulationError(f"{path}: no such {what} file")
    try:
        return h5py.File(path, "r")
    except OSError as exc:  # HDF5's text runs over several lines: its first says what is wrong
        raise SimulationError(
            f"{path}: not a readable HDF5 file (truncated or foreign): {str(exc).splitlines()[0]}"
        ) from None


def read_trajectory(path) -> dict:
    """All datasets of a trajectory file as arrays (``energy`` as a dict of arrays)."""
    with _open_to_read(path, "trajectory") as f:
        out = {k: f[k][()] for k in f if isinstance(f[k], h5py.Dataset)}
        out["energy"] = {k: f["energy"][k][()] for k in f["energy"]} if "energy" in f else {}
        if "contacts" in f:
            out["contacts"] = {k: f["contacts"][k][()] for k in f["contacts"]}
        out["attrs"] = dict(f.attrs)
    return out


class Recorder:
    """Frames, checkpoints and the progress bar of one :meth:`Simulation.run` call."""

    def __init__(self, sim, duration):
        self.sim = sim
        out = sim.scene.output
        self.interval_steps = None
        self.writer = None
        if out.path is not None:
            interval = out.interval if out.interval is not None else max(duration / 100.0, sim.dt)
            self.interval_steps = max(1, int(round(interval / sim.dt)))
            self.writer = TrajectoryWriter(out.path, out.fields, sim)
            try:  # Simulation.run aborts the writer only once the recorder exists
                self.writer.write(sim)
            except BaseException:
                self.writer.abort()
                raise
        self.ckpt_steps = None
        if out.checkpoint_path is not None and out.checkpoint_interval is not None:
            self.ckpt_steps = max(1, int(round(out.checkpoint_interval / sim.dt)))

    def steps_to_next(self) -> int:
        s = self.sim.step_count
        nxt = []
        for every in (self.interval_steps, self.ckpt_steps):
            if every:
                nxt.append(every - s % every)
        return min(nxt) if nxt else 1 << 30

    def due(self) -> bool:
        s = self.sim.step_count
        return any(every and s % every == 0 for every in (self.interval_steps, self.ckpt_steps))

    def record(self):
        s = self.sim.step_count
        if self.interval_steps and s % self.interval_steps == 0:
            self.writer.write(self.sim)
        if self.ckpt_steps and s % self.ckpt_steps == 0:
            save_checkpoint(self.sim, self.sim.scene.output.checkpoint_path)

    def finish(self):
        if self.writer is not None:
            self.writer.close()
        if self.sim.scene.output.checkpoint_path is not None:
            save_checkpoint(self.sim, self.sim.scene.output.checkpoint_path)

    def abort(self):
        if self.writer is not None:
            self.writer.abort()

    @contextlib.contextmanager
    def progress(self, n_steps):
        if self.sim.quiet or n_steps == 0:
            yield lambda k: None
            return
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        with Progress(
            TextColumn("lsdem"),
            BarColumn(),
            TextColumn("{task.completed}/{task.total} steps"),
            TimeRemainingColumn(),
            transient=True,
        ) as bar:
            task = bar.add_task("run", total=n_steps)
            yield lambda k: bar.advance(task, k)


# ---------------------------------------------------------------------------- checkpoints


def save_checkpoint(sim, path):
    """Write :meth:`Simulation.checkpoint_arrays` to an HDF5 file (scalars as attributes)."""
    path = Path(path)
    data = sim.checkpoint_arrays()
    with atomic_hdf5(path) as f:
        f.attrs["version"] = CHECKPOINT_VERSION
        for name, value in data.items():
            if np.ndim(value) == 0:
                f.attrs[name] = value
            else:
                f.create_dataset(name, data=value)
        describe(f, CHECKPOINT_FORMAT, CHECKPOINT_VERSION, {k: u for k, u in CHECKPOINT_UNITS.items() if k in data})
    return path


def load_checkpoint(path) -> dict:
    """Read a checkpoint written by :func:`save_checkpoint`: the dict for :meth:`Simulation.restore`."""
    path = Path(path)
    with _open_to_read(path, "checkpoint") as f:
        fmt = f.attrs.get("format", CHECKPOINT_FORMAT)  # files written before the attribute have none
        if fmt != CHECKPOINT_FORMAT:
            raise SimulationError(f"{path}: not a checkpoint (format attribute {fmt!r})")
        if f.attrs.get("version") != CHECKPOINT_VERSION:
            raise SimulationError(f"{path}: not a checkpoint of version {CHECKPOINT_VERSION}")
        skip = ("version", *DESCRIPTIVE_ATTRIBUTES)
        data = {k: v for k, v in f.attrs.items() if k not in skip}
        f.visititems(lambda name, obj: data.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
    return data


# ---------------------------------------------------------------------------- surfaces


def _shape_meshes(packed, shape_ids):
    from skimage.measure import marching_cubes

    meshes = {}
    for s in np.unique(shape_ids):
        s = int(s)
        dims = packed.grid_dims[s]
        off = int(packed.grid_offset[s])
        phi = packed.phi[off : off + int(np.prod(dims))].reshape(dims)
        h = float(packed.grid_spacing[s])
        verts, faces, _, _ = marching_cubes(np.array(phi), level=0.0, spacing=(h, h, h))
        meshes[s] = (verts + packed.grid_origin[s], faces)
    return meshes


def export_surfaces(path, packed, state, file_format: str | None = None):
    """Write the particle surfaces at one instant as one mesh, for ParaView.

    Parameters
    ----------
    path : str or Path
        ``.vtk`` (legacy VTK polydata, with a ``particle`` cell field) or ``.ply`` (ASCII).
    packed : PackedLibrary
    state : State
        Poses of the particles (e.g. ``Simulation.state``).
    file_format : {"vtk", "ply"}, optional
        Default from the suffix.

    Returns
    -------
    Path
    """
    path = Path(path)
    fmt = (file_format or path.suffix.lstrip(".")).lower()
    if fmt not in ("vtk", "ply"):
        raise SimulationError(f"{path}: surface export supports .vtk and .ply; got {fmt!r}")
    meshes = _shape_meshes(packed, state.shape_id)
    rot = state.rotation_matrices()
    verts, faces, owner = [], [], []
    base = 0
    for i in range(state.n):
        v, f = meshes[int(state.shape_id[i])]
        verts.append(v @ rot[i].T + state.position[i])
        faces.append(f + base)
        owner.append(np.full(len(f), i))
        base += len(v)
    verts, faces, owner = np.concatenate(verts), np.concatenate(faces), np.concatenate(owner)
    with atomic_path(path) as tmp, open(tmp, "w") as fh:
        if fmt == "vtk":
            fh.write("# vtk DataFile Version 3.0\nlsdem particles\nASCII\nDATASET POLYDATA\n")
            fh.write(f"POINTS {len(verts)} double\n")
            np.savetxt(fh, verts, fmt="%.9g")
            fh.write(f"POLYGONS {len(faces)} {4 * len(faces)}\n")
            np.savetxt(fh, np.column_stack([np.full(len(faces), 3), faces]), fmt="%d")
            fh.write(f"CELL_DATA {len(faces)}\nSCALARS particle int 1\nLOOKUP_TABLE default\n")
            np.savetxt(fh, owner, fmt="%d")
        else:
            fh.write(
                f"ply\nformat ascii 1.0\nelement vertex {len(verts)}\nproperty float x\nproperty float y\n"
                f"property float z\nelement face {len(faces)}\nproperty list uchar int vertex_indices\n"
                "property int particle\nend_header\n"
            )
            np.savetxt(fh, verts, fmt="%.9g")
            np.savetxt(fh, np.column_stack([np.full(len(faces), 3), faces, owner]), fmt="%d")
    return path
