"""The dynamic state of N rigid particles, as a struct of arrays.

Rotations are unit quaternions ``(w, x, y, z)`` mapping body-frame vectors to the world frame.
The rotational variable integrated by :mod:`lsdem.engine.integrate` is the angular momentum expressed in
the body (principal) frame, ``L_body = I * omega_body``: the free-rotor splitting rotates it
exactly and it is what a checkpoint stores, so a restart continues bit for bit. The world-frame
angular velocity is derived from it (:func:`angular_velocity`).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numba as nb
import numpy as np

from ..errors import SceneError


@dataclass(frozen=True, eq=False)
class State:
    """Positions, orientations and momenta of N particles (SI units).

    Attributes
    ----------
    position : ndarray, shape (N, 3)
        Centre of mass, world frame (m).
    quaternion : ndarray, shape (N, 4)
        Unit quaternion (w, x, y, z), body to world.
    velocity : ndarray, shape (N, 3)
        Velocity of the centre of mass (m/s).
    angular_momentum : ndarray, shape (N, 3)
        Angular momentum about the centre of mass in the body frame (kg m^2/s).
    shape_id : ndarray, shape (N,), int64
        Index of the shape in the packed library.
    material_id : ndarray, shape (N,), int64
        Index of the material in the scene's material table.
    mass : ndarray, shape (N,)
        Mass (kg).
    inertia : ndarray, shape (N, 3)
        Principal moments of inertia about the body axes x, y, z (kg m^2).

    Notes
    -----
    The dataclass is frozen (the fields are never re-bound) but the arrays are updated in place
    by the integrator; :meth:`copy` gives an independent snapshot.
    """

    position: np.ndarray
    quaternion: np.ndarray
    velocity: np.ndarray
    angular_momentum: np.ndarray
    shape_id: np.ndarray
    material_id: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray

    def __post_init__(self):
        n = len(np.asarray(self.position))
        spec = {
            "position": (3, np.float64),
            "quaternion": (4, np.float64),
            "velocity": (3, np.float64),
            "angular_momentum": (3, np.float64),
            "shape_id": (None, np.int64),
            "material_id": (None, np.int64),
            "mass": (None, np.float64),
            "inertia": (3, np.float64),
        }
        for f in fields(self):
            width, dtype = spec[f.name]
            a = np.array(getattr(self, f.name), dtype=dtype, order="C")
            want = (n,) if width is None else (n, width)
            if a.shape != want:
                raise SceneError(f"state.{f.name} must have shape {want}; got {a.shape}")
            if dtype is np.float64 and not np.all(np.isfinite(a)):
                bad = np.unique(np.nonzero(~np.isfinite(a))[0])[:10].tolist()
                raise SceneError(f"state.{f.name} is not finite for particles {bad}")
            object.__setattr__(self, f.name, a)
        if np.any(self.mass <= 0) or np.any(self.inertia <= 0):
            raise SceneError("state.mass and state.inertia must be positive")
        norm = np.linalg.norm(self.quaternion, axis=1)
        if np.any(np.abs(norm - 1.0) > 1e-6):
            bad = np.nonzero(np.abs(norm - 1.0) > 1e-6)[0][:10].tolist()
            raise SceneError(f"state.quaternion is not a unit quaternion for particles {bad}")

    @property
    def n(self) -> int:
        """Number of particles."""
        return int(self.position.shape[0])

    def copy(self) -> State:
        """A deep copy."""
        return State(**{f.name: getattr(self, f.name).copy() for f in fields(self)})

    def angular_velocity(self) -> np.ndarray:
        """World-frame angular velocity, shape (N, 3) (rad/s)."""
        return angular_velocity(self.quaternion, self.angular_momentum, self.inertia)

    def rotation_matrices(self) -> np.ndarray:
        """Body-to-world rotation matrices, shape (N, 3, 3)."""
        out = np.empty((self.n, 3, 3))
        rotation_matrices(self.quaternion, out)
        return out


@nb.njit(cache=True, inline="always")
def quat_matrix(w, x, y, z):
    """Rotation matrix entries (row-major r00..r22) of the unit quaternion (w, x, y, z)."""
    return (
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    )


@nb.njit(cache=True)
def rotation_matrices(quaternion, out):
    """Fill ``out[N, 3, 3]`` with the body-to-world matrices of ``quaternion[N, 4]``."""
    for i in range(quaternion.shape[0]):
        r = quat_matrix(quaternion[i, 0], quaternion[i, 1], quaternion[i, 2], quaternion[i, 3])
        for a in range(3):
            for b in range(3):
                out[i, a, b] = r[3 * a + b]


@nb.njit(cache=True)
def _angular_velocity(quaternion, angmom, inertia, out):
    for i in range(quaternion.shape[0]):
        r = quat_matrix(quaternion[i, 0], quaternion[i, 1], quaternion[i, 2], quaternion[i, 3])
        wx = angmom[i, 0] / inertia[i, 0]
        wy = angmom[i, 1] / inertia[i, 1]
        wz = angmom[i, 2] / inertia[i, 2]
        for a in range(3):
            out[i, a] = r[3 * a] * wx + r[3 * a + 1] * wy + r[3 * a + 2] * wz


def angular_velocity(quaternion, angular_momentum, inertia) -> np.ndarray:
    """World-frame angular velocity (N, 3) from body-frame angular momentum and principal inertia."""
    out = np.empty((len(quaternion), 3))
    _angular_velocity(
        np.ascontiguousarray(quaternion, dtype=np.float64),
        np.ascontiguousarray(angular_momentum, dtype=np.float64),
        np.ascontiguousarray(inertia, dtype=np.float64),
        out,
    )
    return out


def body_angular_momentum(quaternion, omega_world, inertia) -> np.ndarray:
    """Body-frame angular momentum (N, 3) from world-frame angular velocity (N, 3)."""
    rot = np.empty((len(quaternion), 3, 3))
    rotation_matrices(np.ascontiguousarray(quaternion, dtype=np.float64), rot)
    omega_body = np.einsum("nba,nb->na", rot, np.asarray(omega_world, dtype=np.float64))
    return omega_body * np.asarray(inertia, dtype=np.float64)


def normalize_quaternions(q) -> np.ndarray:
    """Unit quaternions (N, 4) with non-negative w (rejects zero quaternions)."""
    q = np.array(q, dtype=np.float64).reshape(-1, 4)
    norm = np.linalg.norm(q, axis=1)
    if np.any(norm == 0) or not np.all(np.isfinite(norm)):
        raise SceneError("orientation quaternions must be finite and non-zero")
    return q / norm[:, None]


def quaternion_from_matrix(m) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (3, 3)."""
    m = np.asarray(m, dtype=np.float64)
    t = np.trace(m)
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    else:
        k = int(np.argmax(np.diag(m)))
        i, j = (k + 1) % 3, (k + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[k, k] - m[i, i] - m[j, j])
        q = np.empty(4)
        q[0] = (m[j, i] - m[i, j]) / s
        q[1 + k] = 0.25 * s
        q[1 + i] = (m[i, k] + m[k, i]) / s
        q[1 + j] = (m[j, k] + m[k, j]) / s
    q = np.asarray(q, dtype=np.float64)
    return q / np.linalg.norm(q)


def random_quaternions(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` uniformly distributed random rotations (Shoemake), shape (n, 4)."""
    u1, u2, u3 = rng.random((3, n))
    a, b = np.sqrt(1.0 - u1), np.sqrt(u1)
    q = np.stack(
        [
            a * np.sin(2 * np.pi * u2),
            a * np.cos(2 * np.pi * u2),
            b * np.sin(2 * np.pi * u3),
            b * np.cos(2 * np.pi * u3),
        ],
        axis=1,
    )
    return q[:, [3, 0, 1, 2]] * np.where(q[:, [3]] < 0, -1.0, 1.0)


def build_state(scene, packed) -> State:
    """The initial state of a scene's particles with the shapes of ``packed``.

    Masses and principal inertias are the material density times the shape's volume and unit
    inertia; the body angular momentum follows from the initial world angular velocity.

    Parameters
    ----------
    scene : lsdem.Scene
    packed : lsdem.PackedLibrary

    Raises
    ------
    SceneError
        For an empty scene or a shape id outside the library.
    """
    parts = scene.particles
    if parts.n == 0:
        raise SceneError("scene.particles is empty")
    bad = np.nonzero(parts.shape_id >= packed.n_shapes)[0]
    if len(bad):
        raise SceneError(
            f"particles{bad[:10].tolist()}.shape: id {int(parts.shape_id[bad[0]])} out of range "
            f"[0, {packed.n_shapes}) of the library"
        )
    midx = scene.material_index
    mat_id = np.array([midx[m] for m in parts.material], dtype=np.int64)
    density = np.array([scene.materials[k].density for k in mat_id])
    inertia = density[:, None] * packed.inertia[parts.shape_id]
    return State(
        position=parts.position.copy(),
        quaternion=parts.orientation.copy(),
        velocity=parts.velocity.copy(),
        angular_momentum=body_angular_momentum(parts.orientation, parts.angular_velocity, inertia),
        shape_id=parts.shape_id.copy(),
        material_id=mat_id,
        mass=density * packed.volume[parts.shape_id],
        inertia=inertia,
    )
