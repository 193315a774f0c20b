"""Outputs: HDF5 trajectories, checkpoints, surface export for ParaView, progress display.

Every file is written to a temporary name beside its destination and moved into place with
``os.replace``, so a crash never leaves a truncated file under the final name.

Trajectory layout (HDF5): ``/time`` (F,), ``/step`` (F,), one dataset ``/<field>`` (F, N, 3|4) per
recorded field, ``/energy/<term>`` (F,), attributes ``dt``, ``t_c``, ``n_particles`` and
``/shape_id``, ``/material_id`` (N,). With the field ``contacts``, the pairs in contact at each
frame are stored ragged: ``/contacts/start`` (F + 1,) row pointer into ``/contacts/pair_i``,
``/contacts/pair_j`` (M,) (``pair_j >= N``: wall plane ``pair_j - N``) and ``/contacts/force``
(M, 3), the total contact force on ``pair_i`` (N).
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import h5py
import numpy as np

from ..atomic import atomic_path
from ..errors import SimulationError

#: Version of the checkpoint layout.
CHECKPOINT_VERSION = 2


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
        self._ctx = atomic_path(self.path)
        self._tmp = self._ctx.__enter__()
        self.file = h5py.File(self._tmp, "w")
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
            f.create_dataset("contacts/force", shape=(0, 3), maxshape=(None, 3), dtype="f8")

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
            for name in ("pair_i", "pair_j", "force"):
                f[f"contacts/{name}"].resize(m0 + m, axis=0)
                f[f"contacts/{name}"][m0:] = c[name]

    def close(self):
        self.file.close()
        self._ctx.__exit__(None, None, None)

    def abort(self):
        self.file.close()
        with contextlib.suppress(Exception):
            self._ctx.__exit__(RuntimeError, RuntimeError("aborted"), None)


def read_trajectory(path) -> dict:
    """All datasets of a trajectory file as arrays (``energy`` as a dict of arrays)."""
    with h5py.File(path, "r") as f:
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
            self.writer.write(sim)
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
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["version"] = CHECKPOINT_VERSION
        for name, value in data.items():
            if np.ndim(value) == 0:
                f.attrs[name] = value
            else:
                f.create_dataset(name, data=value)
    return path


def load_checkpoint(path) -> dict:
    """Read a checkpoint written by :func:`save_checkpoint`: the dict for :meth:`Simulation.restore`."""
    path = Path(path)
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise SimulationError(f"{path}: cannot read checkpoint: {exc}") from None
    with f:
        if f.attrs.get("version") != CHECKPOINT_VERSION:
            raise SimulationError(f"{path}: not a checkpoint of version {CHECKPOINT_VERSION}")
        data = {k: v for k, v in f.attrs.items() if k != "version"}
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
