"""Periodic cell: a parallelepiped of space repeated along its periodic axes, deforming with a
velocity gradient.

Conventions (said once here; YADE's ``Cell`` and LAMMPS' triclinic boxes are the models):

- The cell matrix ``h`` (3, 3) has the cell vectors as columns; with the origin ``o`` the cell is
  ``{o + h s : s in [0, 1)^3}``, ``s`` the reduced coordinates. The lattice of images of a point
  ``x`` is ``x + h n``, ``n`` integer (zero on the axes that are not periodic).
- The cell deforms with the velocity gradient ``L`` (1/s): ``dh/dt = L h``, advanced as
  ``h <- (I + L dt) h`` each step, the same map that carries a particle moving with the affine
  velocity ``L (x - o)``: such a particle keeps its reduced coordinates exactly.
- Velocities are absolute (lab frame). A particle at rest in the deforming material has
  ``v = L (x - o)``; the *fluctuating* velocity ``v - L (x - o)`` is what the kinetic stress and
  the granular temperature use. When ``L`` changes by ``dL`` (the servo, a new loading phase),
  every particle gets ``dL (x - o)`` added, so the sample follows the cell at once instead of
  waiting for the boundary to drag it; the kinetic energy this adds is booked as work of the
  cell. (YADE's ``homoDeform`` velocity mode.)
- The image ``j + h n`` of a particle moves with ``v_j + L h n``: a contact across the boundary
  sees that velocity, so relative velocities, damping and friction are those of the material's
  affine motion plus its fluctuations.
- A pair interacts through one image at most: the cell's perpendicular widths must exceed
  ``2 (2 R_max + skin)`` (:func:`check_size`).
- Positions are wrapped into the cell (and their velocities by ``-L h n``) when the neighbour
  list is rebuilt; between rebuilds a particle may leave the cell by less than the skin.
- A sheared cell is kept compact: at a rebuild, a cell vector whose projection on another exceeds
  half that vector's length is reduced by an integer multiple of it (``h -> h U``, ``U``
  unimodular: the same lattice, so the same physics; the flip of Lees-Edwards boundaries).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import SceneError, SimulationError

#: Names of the components of a 3 x 3 tensor, for the stress targets of the servo.
COMPONENTS = {"xx": (0, 0), "yy": (1, 1), "zz": (2, 2), "yz": (1, 2), "xz": (0, 2), "xy": (0, 1)}


@dataclass(frozen=True)
class Servo:
    """How the cell's stress-controlled components are driven (:mod:`lsdem.engine.servo`).

    Parameters
    ----------
    response : float
        Response time of the servo in elastic wave transits across the cell: the strain rate of a
        controlled axis is ``(sigma - target) / (E tau)`` with ``E`` the sample's stiffness along
        the axis, from its contacts, and ``tau = response * width / sqrt(E / rho)``. A few transits
        keep the loop well behind the sample's own response, so it is stable whatever the contact
        stiffness.
    max_inertial_number : float
        Cap on the strain rate of a controlled axis, as an inertial number
        ``I = rate d sqrt(rho_s / p)`` at the target pressure (d the mean equivalent diameter,
        ``rho_s`` the grain density).
    tolerance : float
        Relative error of a controlled stress counted as "on target".
    hold_window : float
        Strain (of the fastest strain-rate-controlled axis, or the servo's own) over which the mean
        relative error must stay below ``2 tolerance`` once the target has been reached; beyond
        that the run warns that the servo cannot hold the target.
    """

    response: float = 4.0
    max_inertial_number: float = 1e-3
    tolerance: float = 0.01
    hold_window: float = 0.01

    def validate(self, where: str = "cell.servo") -> Servo:
        for name in ("response", "max_inertial_number", "tolerance", "hold_window"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise SceneError(f"{where}.{name} must be a positive number; got {v!r}")
        return self


@dataclass(frozen=True)
class Cell:
    """A periodic cell as a scene declares it.

    Parameters
    ----------
    matrix : array_like, shape (3, 3)
        Cell vectors as columns (m). ``Cell.box(size)`` for an orthorhombic cell.
    origin : sequence of 3 floats
        The corner ``o`` (m).
    periodic : sequence of 3 bools
        Axes that repeat; a cell periodic on some axes only must be orthorhombic, and its other
        axes need walls (e.g. periodic in x and y above a floor).
    velocity_gradient : array_like, shape (3, 3)
        Prescribed ``L`` (1/s); its stress-controlled components are set by the servo instead.
    stress : mapping of str -> float
        Targets of the stress-controlled components (Pa, **compression positive**), by name:
        ``xx``, ``yy``, ``zz`` (the servo drives diagonal components only).
    servo : Servo
    """

    matrix: np.ndarray
    origin: tuple = (0.0, 0.0, 0.0)
    periodic: tuple = (True, True, True)
    velocity_gradient: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    stress: dict = field(default_factory=dict)
    servo: Servo = field(default_factory=Servo)

    @classmethod
    def box(cls, size, **kw) -> Cell:
        """An orthorhombic cell of edge lengths ``size`` (3,)."""
        return cls(np.diag(np.asarray(size, dtype=np.float64)), **kw)

    def __post_init__(self):
        h = np.array(self.matrix, dtype=np.float64)
        if h.shape != (3, 3) or not np.all(np.isfinite(h)):
            raise SceneError(f"cell.matrix must be 3 x 3 finite numbers (columns are the cell vectors); got {h.shape}")
        if not np.linalg.det(h) > 0:
            raise SceneError(
                f"cell.matrix must have a positive determinant (right-handed cell vectors); got {h.tolist()}"
            )
        object.__setattr__(self, "matrix", h)
        o = np.array(self.origin, dtype=np.float64)
        if o.shape != (3,) or not np.all(np.isfinite(o)):
            raise SceneError(f"cell.origin must be 3 finite numbers; got {self.origin!r}")
        object.__setattr__(self, "origin", tuple(o.tolist()))
        per = tuple(self.periodic)
        if len(per) != 3 or not all(isinstance(p, (bool, np.bool_)) for p in per) or not any(per):
            raise SceneError(f"cell.periodic must be 3 booleans, at least one true; got {self.periodic!r}")
        object.__setattr__(self, "periodic", tuple(bool(p) for p in per))
        if not all(per) and np.any(h != np.diag(np.diag(h))):
            raise SceneError("cell.matrix must be diagonal (orthorhombic) when only some axes are periodic")
        L = np.array(self.velocity_gradient, dtype=np.float64)
        if L.shape != (3, 3) or not np.all(np.isfinite(L)):
            raise SceneError(f"cell.velocity_gradient must be 3 x 3 finite numbers (1/s); got {L.shape}")
        for a in range(3):
            if not per[a] and (np.any(L[a] != 0) or np.any(L[:, a] != 0)):
                raise SceneError(f"cell.velocity_gradient: axis {'xyz'[a]} is not periodic and cannot deform")
        object.__setattr__(self, "velocity_gradient", L)
        stress = dict(self.stress)
        for name, value in stress.items():
            if name not in ("xx", "yy", "zz"):
                raise SceneError(f"cell.stress.{name}: the servo controls xx, yy or zz; got {name!r}")
            a = COMPONENTS[name][0]
            if not per[a]:
                raise SceneError(f"cell.stress.{name}: axis {'xyz'[a]} is not periodic")
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise SceneError(
                    f"cell.stress.{name} must be a positive pressure (Pa, compression positive); got {value!r}"
                )
        object.__setattr__(self, "stress", {k: float(v) for k, v in stress.items()})
        if not isinstance(self.servo, Servo):
            raise SceneError(f"cell.servo must be a Servo; got {type(self.servo).__name__}")
        self.servo.validate()

    @property
    def periodic_mask(self) -> np.ndarray:
        return np.array(self.periodic, dtype=np.bool_)

    @classmethod
    def from_dict(cls, d: dict) -> Cell:
        """From a scene file's ``[cell]`` table (``size`` or ``matrix``, ``origin``, ``periodic``,
        ``velocity_gradient``, ``[cell.stress]``, ``[cell.servo]``)."""
        allowed = {"size", "matrix", "origin", "periodic", "velocity_gradient", "stress", "servo"}
        if not isinstance(d, dict):
            raise SceneError(f"cell must be a table; got {type(d).__name__}")
        unknown = sorted(set(d) - allowed)
        if unknown:
            raise SceneError(f"cell: unknown keys {unknown} (allowed: {sorted(allowed)})")
        if ("size" in d) == ("matrix" in d):
            raise SceneError("cell: give size = [lx, ly, lz] or matrix = [[...], [...], [...]], one of them")
        if "size" in d:
            size = np.asarray(d["size"], dtype=np.float64) if _numbers(d["size"], 3) else None
            if size is None or not np.all(size > 0):
                raise SceneError(f"cell.size must be 3 positive numbers (m); got {d['size']!r}")
            h = np.diag(size)
        else:
            h = d["matrix"]
        servo = d.get("servo", {})
        if not isinstance(servo, dict):
            raise SceneError("cell.servo must be a table")
        unknown = sorted(set(servo) - {"response", "max_inertial_number", "tolerance", "hold_window"})
        if unknown:
            raise SceneError(f"cell.servo: unknown keys {unknown}")
        kw = {k: d[k] for k in ("origin", "periodic", "velocity_gradient", "stress") if k in d}
        return cls(h, servo=Servo(**servo), **kw)


def _numbers(v, n) -> bool:
    return (
        isinstance(v, (list, tuple))
        and len(v) == n
        and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
    )


# ---------------------------------------------------------------------------- lattice geometry


def widths(h) -> np.ndarray:
    """Perpendicular widths of the cell (3,): distance between the two faces normal to each
    reduced axis, ``1 / |row k of h^-1|`` (m)."""
    return 1.0 / np.linalg.norm(np.linalg.inv(h), axis=1)


def image_vectors(periodic) -> np.ndarray:
    """The 26 (or fewer) neighbouring image indices ``n`` in {-1, 0, 1}^3, zero on axes that are
    not periodic, without ``n = 0``; int64 (K, 3)."""
    ranges = [(-1, 0, 1) if p else (0,) for p in periodic]
    return np.array([n for n in itertools.product(*ranges) if any(n)], dtype=np.int64).reshape(-1, 3)


def check_size(h, periodic, reach: float, where: str = "cell") -> None:
    """Raise when a pair could meet two images of each other (or a grain its own image).

    ``reach``: the largest distance at which two particles are paired, ``2 R_max + skin`` (m).
    """
    w = widths(h)
    for a in range(3):
        if periodic[a] and w[a] <= 2.0 * reach:
            raise SimulationError(
                f"{where}: the periodic cell is {w[a]:.4g} m wide across axis {'xyz'[a]}, not more than "
                f"twice the pairing reach 2 R_max + skin = {reach:.4g} m: a grain would touch two images "
                "of another; enlarge the cell (more grains) or compress less"
            )


def reduced(pos, h, origin) -> np.ndarray:
    """Reduced coordinates ``s = h^-1 (x - o)`` (N, 3)."""
    return np.linalg.solve(h, (np.asarray(pos) - np.asarray(origin)).T).T


def wrap(pos, vel, h, origin, L, periodic) -> np.ndarray:
    """Move particles into the cell in place: ``x -= h n``, ``v -= L h n`` with ``n = floor(s)``
    on the periodic axes. Returns the image shifts ``h n`` taken off (N, 3)."""
    s = reduced(pos, h, origin)
    n = np.where(np.asarray(periodic)[None, :], np.floor(s), 0.0)
    shift = n @ h.T
    pos -= shift
    vel -= shift @ L.T
    return shift


def reduce_tilt(h, periodic) -> tuple[np.ndarray, bool]:
    """Shortest equivalent cell: each periodic cell vector minus the integer multiple of an
    earlier periodic one that brings its projection on it within half its length.

    Returns ``(h', changed)``; ``h'`` spans the same lattice as ``h``.
    """
    h = np.array(h, dtype=np.float64)
    changed = False
    for k in (1, 2):
        for j in range(k):
            if not (periodic[k] and periodic[j]):
                continue
            m = round(float(h[:, k] @ h[:, j]) / float(h[:, j] @ h[:, j]))
            if m != 0:
                h[:, k] -= m * h[:, j]
                changed = True
    return h, changed


def ghosts_for_pairing(pos, h, origin, periodic, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Images of the particles near the faces that may lie within ``reach`` of a particle of the
    cell: for a particle within ``reach`` of the lower face of axis k (``s_k w_k < reach``) its
    image ``n_k = +1`` beyond the upper face, and so on for every combination of axes.

    Returns ``owner`` (G,) int64 and ``image`` (G, 3) int64.
    """
    s = reduced(pos, h, origin)
    w = widths(h)
    frac = reach / w
    owners, images = [], []
    for n in image_vectors(periodic):
        ok = np.ones(len(s), dtype=np.bool_)
        for a in range(3):
            if n[a] == 1:
                ok &= s[:, a] < frac[a]
            elif n[a] == -1:
                ok &= s[:, a] > 1.0 - frac[a]
        idx = np.nonzero(ok)[0]
        owners.append(idx)
        images.append(np.broadcast_to(n, (len(idx), 3)))
    if not owners:
        return np.zeros(0, np.int64), np.zeros((0, 3), np.int64)
    return np.concatenate(owners).astype(np.int64), np.concatenate(images).astype(np.int64).reshape(-1, 3)


def lattice_change(h, h_reference, images) -> float:
    """Largest displacement of a neighbouring image since ``h_reference``: ``max_n |(h - h_ref) n|``
    over the image vectors ``images`` (K, 3), :func:`image_vectors` of the periodic axes (m)."""
    d = (h - h_reference) @ np.asarray(images, dtype=np.float64).T
    return math.sqrt(float((d * d).sum(axis=0).max())) if d.size else 0.0


class CellState:
    """The cell of a running simulation (mutable: ``h`` and ``L`` change every step).

    Attributes
    ----------
    h : ndarray, shape (3, 3)
        Cell vectors as columns now (m).
    h0 : ndarray, shape (3, 3)
        At the start of the simulation (strain reference).
    L : ndarray, shape (3, 3)
        Velocity gradient of the step being taken (1/s).
    origin : ndarray, shape (3,)
    periodic : ndarray, shape (3,), bool
    h_reference : ndarray, shape (3, 3)
        At the last neighbour-list build.
    path : float
        Running sum of the Frobenius norms ``|h_{k+1} - h_k|`` over the steps: an image
        ``j + h n`` moves relative to ``j`` by at most ``|n|`` times its growth (coherence proof).
    images : ndarray, shape (K, 3)
        :func:`image_vectors` of the periodic axes (float).
    flips : int
        Tilt reductions so far (:func:`reduce_tilt`).
    """

    def __init__(self, cell: Cell):
        self.cell = cell
        self.h = cell.matrix.copy()
        self.h0 = cell.matrix.copy()
        self.L = cell.velocity_gradient.copy()
        self.origin = np.asarray(cell.origin, dtype=np.float64)
        self.periodic = cell.periodic_mask
        self.h_reference = self.h.copy()
        self.path = 0.0
        self.flips = 0
        self.images = image_vectors(self.periodic).astype(np.float64)

    @property
    def volume(self) -> float:
        """Cell volume ``det h`` (m^3)."""
        return float(np.linalg.det(self.h))

    def advance(self, dt: float) -> None:
        """``h <- (I + L dt) h``; the path grows by the Frobenius norm of the change (a bound of
        its spectral norm, which bounds ``|dh n| / |n|``)."""
        if not self.L.any():
            return
        dh = (self.L @ self.h) * dt
        self.h += dh
        self.path += math.sqrt(float((dh * dh).sum()))

    def lattice_change(self) -> float:
        """:func:`lattice_change` since the last neighbour-list build (m)."""
        return lattice_change(self.h, self.h_reference, self.images)

    def affine_velocity(self, pos) -> np.ndarray:
        """``L (x - o)`` (N, 3)."""
        return (np.asarray(pos) - self.origin) @ self.L.T

    def to_arrays(self) -> dict:
        return {
            "h": self.h.copy(),
            "h0": self.h0.copy(),
            "L": self.L.copy(),
            "h_reference": self.h_reference.copy(),
            "path": self.path,
            "flips": self.flips,
        }

    def from_arrays(self, data: dict) -> None:
        self.h[:] = data["h"]
        self.h0[:] = data["h0"]
        self.L[:] = data["L"]
        self.h_reference[:] = data["h_reference"]
        self.path = float(data["path"])
        self.flips = int(data["flips"])


class PeriodicBodies:
    """The bodies the contact loop sees in a periodic cell: the N particles, then one row per image
    ``j + h n`` that some pair uses (G rows), so that the loop itself knows nothing of the cell.

    Built from the pair list at each neighbour-list build; :meth:`refresh` fills the rows of the
    images from their particles every step (position ``x_j + h n``, velocities ``+ L h n``, the
    same orientation, shape, material and mass).

    Parameters
    ----------
    pair_j : ndarray, shape (P,), int64
        Second body of each pair (``>= N``: a wall).
    image : ndarray, shape (P, 3), int64
    n : int
        Particles.

    Attributes
    ----------
    owner : ndarray, shape (G,), int64
        Particle of each image row.
    image : ndarray, shape (G, 3), int64
    kernel_j : ndarray, shape (P,), int64
        ``pair_j`` in the loop's numbering: an image is row ``N + g``, a wall ``N + G + w``.
    pair_image : ndarray, shape (P, 3), int64
    across : ndarray, shape (P,), bool
        Pairs that act through an image.
    image_norm : ndarray, shape (P,)
        ``|n|`` of each pair (the coherence proof's bound on the image's motion).
    """

    def __init__(self, pair_j, image, n: int):
        pair_j = np.asarray(pair_j, np.int64)
        image = np.asarray(image, np.int64).reshape(-1, 3)
        self.n = int(n)
        self.pair_image = image
        self.across = np.any(image != 0, axis=1)
        rows = np.column_stack([pair_j[self.across], image[self.across]])
        unique, inverse = (
            np.unique(rows, axis=0, return_inverse=True)
            if len(rows)
            else (np.zeros((0, 4), np.int64), np.zeros(0, np.int64))
        )
        self.owner = unique[:, 0].astype(np.int64)
        self.image = np.ascontiguousarray(unique[:, 1:4])
        g = len(self.owner)
        kernel_j = np.where(pair_j >= self.n, pair_j + g, pair_j)
        kernel_j[self.across] = self.n + np.asarray(inverse).reshape(-1)
        self.kernel_j = kernel_j.astype(np.int64)
        self.image_norm = np.sqrt((image.astype(np.float64) ** 2).sum(axis=1))
        m = self.n + g
        self.position = np.zeros((m, 3))
        self.rot = np.zeros((m, 3, 3))
        self.vel_h = np.zeros((m, 3))
        self.omega_h = np.zeros((m, 3))
        self.vel_p = np.zeros((m, 3))
        self.omega_p = np.zeros((m, 3))
        self.shape_id = np.zeros(m, np.int64)
        self.material_id = np.zeros(m, np.int64)
        self.mass = np.zeros(m)

    def set_constants(self, shape_id, material_id, mass) -> None:
        """Shape, material and mass of every row (once per build)."""
        for dst, src in ((self.shape_id, shape_id), (self.material_id, material_id), (self.mass, mass)):
            dst[: self.n] = src
            dst[self.n :] = src[self.owner]

    def refresh(self, h, L, position, rot, vel_h, omega_h, vel_p, omega_p) -> None:
        """Fill every row from the particles now."""
        n, o = self.n, self.owner
        shift = self.image @ h.T
        drift = shift @ L.T
        self.position[:n] = position
        self.position[n:] = position[o] + shift
        self.rot[:n] = rot
        self.rot[n:] = rot[o]
        for dst, src, add in (
            (self.vel_h, vel_h, drift),
            (self.vel_p, vel_p, drift),
            (self.omega_h, omega_h, None),
            (self.omega_p, omega_p, None),
        ):
            dst[:n] = src
            dst[n:] = src[o] if add is None else src[o] + add
