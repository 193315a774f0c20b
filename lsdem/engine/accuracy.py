"""Expected errors of a resolution, from the accuracy-cost study shipped with the package.

The study (``benchmarks/study_resolution.py``, results in ``docs/resolution.md``) measured, for a
sphere, a 3:1 ellipsoid and CT-like grains, the error of the volume, the principal moments, the
signed distance, the normal force and torque on a plane and between two grains (linear law, at an
overlap of 2 % of D) and the restitution of a binary collision, against three numbers:

- ``cells``: grid cells across the grain, ``D / h`` (``D`` the volume-equivalent diameter);
- ``n_nodes``: surface nodes per grain;
- ``steps_per_tc``: steps per collision time, ``t_c / dt``.

Its table is ``lsdem/engine/data/accuracy_model.json``. :func:`expected_errors` interpolates it linearly
in the logarithms of the three numbers and of the error (errors follow power laws in each).
Outside the table it does not extrapolate: each coordinate is clamped to the table's range, so
a resolution coarser than the coarsest studied gets the coarsest's errors (a lower bound of its
error) and a finer one the finest's; the clamped coordinates are listed in
``ExpectedError.clamped``. Errors of the CT-like grains are relative to the finest studied
resolution, where they are zero by construction; they are floored at :data:`FLOOR`.

The table holds two studies: the contact at the deepest node (``kinds``, the engine's default)
and the refined contact (``refined``: ``options.contact_refinement`` of its ``refinement``, 4,
its CT-like grains measured against a refined reference); a run with the refinement on takes the
second. The refined one is measured at one refinement only, so every ``refinement > 0`` gets it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import LsdemError

#: The shipped table.
MODEL_PATH = Path(__file__).resolve().parent / "data" / "accuracy_model.json"
#: Errors that depend on the grid and the nodes.
GEOMETRY = ("volume", "inertia", "distance", "force_plane", "torque_plane", "force_pair", "torque_pair")
#: All quantities, in report order.
QUANTITIES = GEOMETRY + ("restitution",)
#: Smallest error the interpolation works with (log of zero).
FLOOR = 1e-6


@dataclass(frozen=True)
class ExpectedError:
    """Expected errors at one resolution.

    Attributes
    ----------
    kind : str
        Grains of the study the errors are for ("sphere", "ellipsoid", "ct").
    cells, n_nodes, steps_per_tc : float
        The resolution asked about.
    errors : dict
        Quantity -> relative error (fraction), see the module notes.
    clamped : tuple of str
        Coordinates outside the study's range (clamped to it).
    refinement : int
        ``options.contact_refinement`` of the study the errors come from (0: sampled contact).
    """

    kind: str
    cells: float
    n_nodes: float
    steps_per_tc: float
    errors: dict
    clamped: tuple
    refinement: int = 0

    def beyond(self, threshold: float) -> dict:
        """The quantities whose expected error exceeds ``threshold`` (fraction), largest first."""
        big = {q: float(e) for q, e in self.errors.items() if e > threshold}
        return dict(sorted(big.items(), key=lambda item: -item[1]))

    def summary(self) -> str:
        """One line: the resolution and its expected errors in per cent."""
        e = self.errors
        text = (
            f"resolution D/h = {self.cells:.3g}, {self.n_nodes:.0f} nodes per grain, "
            f"dt = t_c/{self.steps_per_tc:.3g}{', refined contact' if self.refinement else ''}; "
            f"expected error ({self.kind} grains, measured with the linear law): volume "
            f"{100 * e['volume']:.2g} %, distance {100 * e['distance']:.2g} % of D, normal force "
            f"{100 * e['force_pair']:.2g} % (pair) / {100 * e['force_plane']:.2g} % (plane), torque "
            f"{100 * e['torque_pair']:.2g} %, restitution {100 * e['restitution']:.2g} %"
        )
        if self.clamped:
            text += f" (outside the study for {', '.join(self.clamped)}: clamped to its range)"
        return text


@lru_cache(maxsize=4)
def _load(path: str) -> dict:
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise LsdemError(f"{path}: cannot read the accuracy model: {exc}") from None
    except json.JSONDecodeError as exc:
        raise LsdemError(f"{path}: the accuracy model is not valid JSON: {exc}") from None
    if not isinstance(data, dict) or "kinds" not in data:
        raise LsdemError(f"{path}: the accuracy model has no 'kinds' table")
    return data


def load_model(path=None) -> dict:
    """The accuracy table (a dict as written by the study), default the shipped one."""
    return _load(str(MODEL_PATH if path is None else Path(path)))


def _weights(axis: np.ndarray, value: float) -> tuple[int, int, float, bool]:
    """Bracketing indices and weight of ``value`` on a log-spaced ``axis``; clamped flag."""
    logs = np.log(axis)
    v = math.log(value)
    clamped = v < logs[0] - 1e-12 or v > logs[-1] + 1e-12
    v = min(max(v, logs[0]), logs[-1])
    if len(axis) == 1:
        return 0, 0, 0.0, clamped
    i = int(np.clip(np.searchsorted(logs, v, side="right") - 1, 0, len(axis) - 2))
    w = (v - logs[i]) / (logs[i + 1] - logs[i])
    return i, i + 1, float(w), clamped


def _interp(table: np.ndarray, brackets: list) -> float:
    """Multilinear interpolation of log(table) at the bracketed point."""
    logt = np.log(np.maximum(table, FLOOR))
    out = 0.0
    for corner in np.ndindex(*(2,) * len(brackets)):
        weight = 1.0
        index = []
        for (lo, hi, w, _), c in zip(brackets, corner):
            weight *= w if c else 1.0 - w
            index.append(hi if c else lo)
        if weight:
            out += weight * logt[tuple(index)]
    return float(math.exp(out))


def expected_errors(
    cells: float, n_nodes: float, steps_per_tc: float, kind: str = "ct", model=None, refinement: int = 0
) -> ExpectedError:
    """Expected errors of a resolution (module notes).

    Parameters
    ----------
    cells : float
        Grid cells across the grain, ``D / h``.
    n_nodes : float
        Surface nodes per grain.
    steps_per_tc : float
        ``t_c / dt``.
    kind : {"ct", "sphere", "ellipsoid"}
        Which grains of the study to take the errors from.
    model : dict or path, optional
        A table other than the shipped one.
    refinement : int
        ``options.contact_refinement``: above 0 the errors of the refined contact's study.

    Returns
    -------
    ExpectedError
    """
    data = model if isinstance(model, dict) else load_model(model)
    refined = int(refinement) > 0
    if refined and "refined" not in data:
        raise LsdemError("accuracy model: it has no 'refined' table, for a contact_refinement above 0")
    study = data["refined"] if refined else data
    kinds = study["kinds"]
    if kind not in kinds:
        raise LsdemError(f"accuracy model: kind {kind!r} not in the study (known: {sorted(kinds)})")
    for name, v in (("cells", cells), ("n_nodes", n_nodes), ("steps_per_tc", steps_per_tc)):
        if not (isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v) and v > 0):
            raise LsdemError(f"accuracy model: {name} must be a positive number; got {v!r}")
    k = kinds[kind]
    bc = _weights(np.asarray(k["cells"], dtype=np.float64), float(cells))
    bn = _weights(np.asarray(k["nodes"], dtype=np.float64), float(n_nodes))
    bs = _weights(np.asarray(k["steps_per_tc"], dtype=np.float64), float(steps_per_tc))
    errors = {q: _interp(np.asarray(k[q], dtype=np.float64), [bc, bn]) for q in GEOMETRY}
    errors["restitution"] = _interp(np.asarray(k["restitution"], dtype=np.float64), [bc, bn, bs])
    clamped = tuple(name for name, b in (("cells", bc), ("n_nodes", bn), ("steps_per_tc", bs)) if b[3])
    level = int(study["refinement"]) if refined else 0
    return ExpectedError(kind, float(cells), float(n_nodes), float(steps_per_tc), errors, clamped, level)


def library_resolution(packed, shape_ids=None) -> tuple[float, float]:
    """Median cells across the grain ``D / h`` and median nodes per grain of a packed library.

    Parameters
    ----------
    packed : PackedLibrary
    shape_ids : array_like of int, optional
        Shapes to consider (e.g. those a scene uses; default all).
    """
    ids = np.arange(packed.n_shapes) if shape_ids is None else np.unique(np.asarray(shape_ids, dtype=np.int64))
    d = (6.0 * packed.volume[ids] / math.pi) ** (1.0 / 3.0)
    nodes = np.diff(packed.node_start)[ids]
    return float(np.median(d / packed.grid_spacing[ids])), float(np.median(nodes))


def simulation_expected_error(sim, kind: str = "ct") -> ExpectedError:
    """Expected errors of a :class:`lsdem.Simulation`'s resolution: its shapes' median ``D / h``
    and node count, its ``t_c / dt`` and its contact refinement."""
    cells, nodes = library_resolution(sim.packed, sim.state.shape_id)
    return expected_errors(cells, nodes, sim.t_c / sim.dt, kind=kind, refinement=sim.refine)


def report(expected: ExpectedError, file=None) -> None:
    """Print the resolution and its expected errors (standard error by default)."""
    import sys

    print(expected.summary(), file=file or sys.stderr)
