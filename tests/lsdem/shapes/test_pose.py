"""Rigid transforms: quaternions, application, inversion and composition against hand values."""

import numpy as np
import pytest
from _naive_shapes import random_rotation, rotation_about

from lsdem import Pose, ShapeError

S = np.sqrt(0.5)


def test_quarter_turn_about_z_by_hand():
    pose = Pose.from_quaternion([S, 0.0, 0.0, S], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(pose.rotation, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    # x -> y, y -> -x, then translate
    np.testing.assert_allclose(
        pose.apply([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]), [[1, 3, 3], [0, 2, 3], [1, 2, 4]], atol=1e-15
    )
    np.testing.assert_allclose(pose.quaternion, [S, 0, 0, S], atol=1e-15)


def test_quaternion_sign_and_round_trip():
    # q and -q are the same rotation; the property returns w >= 0
    pose = Pose.from_quaternion([-0.5, 0.5, -0.5, 0.5], np.zeros(3))
    q = pose.quaternion
    assert q[0] >= 0
    np.testing.assert_allclose(q, [0.5, -0.5, 0.5, -0.5], atol=1e-15)
    for seed in range(5):
        r = random_rotation(seed)
        pose = Pose(r, np.zeros(3))
        np.testing.assert_allclose(Pose.from_quaternion(pose.quaternion, np.zeros(3)).rotation, r, atol=1e-12)
        assert np.linalg.norm(pose.quaternion) == pytest.approx(1.0)


def test_rotation_about_an_axis_matches_its_quaternion():
    axis, angle = np.array([1.0, 2.0, 2.0]) / 3.0, 0.7
    q = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])
    np.testing.assert_allclose(Pose.from_quaternion(q, np.zeros(3)).rotation, rotation_about(axis, angle), atol=1e-14)


def test_inverse_and_composition():
    a = Pose(rotation_about([0, 0, 1], np.pi / 2), [1.0, 0.0, 0.0])
    b = Pose(rotation_about([1, 0, 0], np.pi / 2), [0.0, 0.0, 2.0])
    p = np.array([[0.0, 1.0, 0.0]])
    # b first: (0,1,0) -> (0,0,1) + (0,0,2) = (0,0,3); then a: (0,0,3) -> (0,0,3) + (1,0,0)
    np.testing.assert_allclose(a.compose(b).apply(p), [[1.0, 0.0, 3.0]], atol=1e-15)
    np.testing.assert_allclose(a.apply(b.apply(p)), a.compose(b).apply(p), atol=1e-15)
    for pose in (a, b, a.compose(b)):
        ident = pose.compose(pose.inverse())
        np.testing.assert_allclose(ident.rotation, np.eye(3), atol=1e-15)
        np.testing.assert_allclose(ident.translation, 0.0, atol=1e-15)
        np.testing.assert_allclose(pose.inverse().apply(pose.apply(p)), p, atol=1e-15)
    identity = Pose.identity()
    np.testing.assert_array_equal(identity.apply(p), p)
    np.testing.assert_array_equal(identity.quaternion, [1.0, 0.0, 0.0, 0.0])


def test_pose_is_immutable():
    pose = Pose(np.eye(3), np.zeros(3))
    with pytest.raises(ValueError):
        pose.rotation[0, 0] = 2.0
    with pytest.raises(ValueError):
        pose.translation[0] = 1.0


@pytest.mark.parametrize(
    "rotation, translation, message",
    [
        (np.diag([1.0, 1.0, -1.0]), np.zeros(3), "not a proper rotation matrix"),  # a reflection
        (np.diag([1.0, 1.0, 1.1]), np.zeros(3), "not a proper rotation matrix"),
        (np.eye(3), [0.0, np.nan, 0.0], r"finite \(3, 3\) rotation and \(3,\) translation"),
        (np.eye(2), np.zeros(3), r"finite \(3, 3\) rotation and \(3,\) translation"),
        (np.eye(3), np.zeros(2), r"finite \(3, 3\) rotation and \(3,\) translation"),
    ],
)
def test_bad_poses(rotation, translation, message):
    with pytest.raises(ShapeError, match=message):
        Pose(rotation, translation)
