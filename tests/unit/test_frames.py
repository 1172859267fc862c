"""The rigid transforms of wfs_ros.core.frames."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wfs_ros.core.frames import (
    FrameError,
    RigidTransform,
    quaternion_matrix,
)

RNG = np.random.default_rng(7)


def _random_quaternion():
    q = RNG.normal(size=4)
    return q / np.linalg.norm(q)


def test_quaternion_90_about_z_maps_x_to_y():
    s = math.sqrt(0.5)
    T = RigidTransform.from_pose7([1.0, 2.0, 3.0, 0.0, 0.0, s, s])
    np.testing.assert_allclose(T.rotate([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(T.rotate([0.0, 1.0, 0.0]), [-1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(T.apply([1.0, 0.0, 0.0]), [1.0, 3.0, 3.0], atol=1e-12)
    assert not T.is_identity and RigidTransform.identity().is_identity


@pytest.mark.parametrize("k", range(20))
def test_rotation_proper_inverse_and_roundtrip(k):
    q = _random_quaternion()
    T = RigidTransform.from_pose(RNG.normal(size=3), q)
    assert np.linalg.det(T.R) == pytest.approx(1.0)
    np.testing.assert_allclose(T.R @ T.R.T, np.eye(3), atol=1e-12)
    p = RNG.normal(size=(5, 3))
    np.testing.assert_allclose(T.inverse().apply(T.apply(p)), p, atol=1e-12)
    np.testing.assert_allclose((T.inverse() @ T).apply(p), p, atol=1e-12)
    # q and -q are the same rotation; the stored quaternion has qw >= 0
    back = T.quaternion
    assert np.allclose(back, q, atol=1e-9) or np.allclose(back, -q, atol=1e-9)
    np.testing.assert_allclose(RigidTransform.from_pose7(T.as_pose7()).R, T.R, atol=1e-12)


def test_planes_rotate_with_unchanged_offsets():
    """A half-space n . F <= d of forces becomes (R n) . F' <= d: the same set, rotated."""
    T = RigidTransform.from_pose([5.0, -3.0, 1.0], _random_quaternion())
    n = RNG.normal(size=(30, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    d = RNG.uniform(10, 100, size=30)
    F = RNG.normal(scale=40, size=(200, 3))
    inside = np.all(F @ n.T <= d, axis=1)
    inside_rot = np.all(T.rotate(F) @ T.rotate(n).T <= d + 1e-9, axis=1)
    assert np.array_equal(inside, inside_rot) and inside.any()


@pytest.mark.parametrize(
    ("quat", "words"),
    [
        ([0.0, 0.0, 0.0, 0.0], "not a unit quaternion (norm 0"),
        ([0.0, 0.0, 0.0, 2.0], "norm 2"),
        ([0.0, 0.0, math.nan, 1.0], "not finite"),
        ([0.0, math.inf, 0.0, 1.0], "not finite"),
        ([0.0, 0.0, 1.0], "4 numbers"),
    ],
)
def test_bad_quaternions_refused_with_the_reason(quat, words):
    with pytest.raises(FrameError, match=None) as err:
        quaternion_matrix(quat)
    assert words in str(err.value)


def test_nearly_unit_quaternion_is_normalised_and_bad_positions_refused():
    R = quaternion_matrix([0.0, 0.0, 0.0, 1.0005])
    np.testing.assert_allclose(R, np.eye(3), atol=1e-12)
    with pytest.raises(FrameError, match="position is not finite"):
        RigidTransform.from_pose7([0.0, math.nan, 0.0, 0.0, 0.0, 0.0, 1.0])
    with pytest.raises(FrameError, match="7 numbers"):
        RigidTransform.from_pose7([0.0] * 6)
