"""Rigid transforms between a body frame and the frame a shape came from (or the world)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import ShapeError


@dataclass(frozen=True, eq=False)
class Pose:
    """``x_outer = rotation @ x_body + translation``.

    Attributes
    ----------
    rotation : ndarray, shape (3, 3)
        Proper rotation matrix (det = +1).
    translation : ndarray, shape (3,)
        Position of the body origin (the centre of mass) in the outer frame (length).
    """

    rotation: np.ndarray
    translation: np.ndarray

    def __post_init__(self):
        r = np.array(self.rotation, dtype=np.float64)
        t = np.array(self.translation, dtype=np.float64)
        if r.shape != (3, 3) or t.shape != (3,) or not (np.all(np.isfinite(r)) and np.all(np.isfinite(t))):
            raise ShapeError("pose needs a finite (3, 3) rotation and (3,) translation")
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            raise ShapeError("pose rotation is not a proper rotation matrix")
        r.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation", t)

    @classmethod
    def identity(cls) -> Pose:
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_quaternion(cls, quaternion_wxyz, translation) -> Pose:
        """From a unit quaternion (w, x, y, z) and a translation."""
        q = np.asarray(quaternion_wxyz, dtype=np.float64)
        return cls(Rotation.from_quat(q[[1, 2, 3, 0]]).as_matrix(), translation)

    @property
    def quaternion(self) -> np.ndarray:
        """Unit quaternion (w, x, y, z) of the rotation, with w >= 0."""
        x, y, z, w = Rotation.from_matrix(self.rotation).as_quat()
        q = np.array([w, x, y, z])
        return q if w >= 0 else -q

    def apply(self, points_body: np.ndarray) -> np.ndarray:
        """Map body-frame points (n, 3) to the outer frame."""
        return np.asarray(points_body, dtype=np.float64) @ self.rotation.T + self.translation

    def inverse(self) -> Pose:
        return Pose(self.rotation.T, -self.rotation.T @ self.translation)

    def compose(self, inner: Pose) -> Pose:
        """The pose ``self o inner``: first ``inner``, then ``self``."""
        return Pose(self.rotation @ inner.rotation, self.rotation @ inner.translation + self.translation)
