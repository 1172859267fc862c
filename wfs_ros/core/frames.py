"""Rigid transforms between the thorax (model world) frame and a robot's frame.

Pure numpy.  Conventions of REP-103 and ``geometry_msgs``: a pose is a position ``x y z`` (m) and a
unit quaternion ``qx qy qz qw`` (Hamilton, scalar last); the pose of frame A in frame B is the
transform ``B <- A``: ``p_B = R p_A + t``.

* :class:`RigidTransform` - built from a position and a quaternion (validated: non-finite numbers or
  a quaternion whose norm is not 1 are refused with the reason, :class:`FrameError`); ``rotate``
  (free vectors: forces, directions, plane normals), ``apply`` (points), ``inverse``, composition.
  A force polytope ``{F : n . F <= d}`` maps to ``{F' : (R n) . F' <= d}``: forces are free
  vectors, so the plane offsets do not change.

The left arm's mirror through the sagittal plane is a reflection, not a rigid transform:
:mod:`wfs_ros.models.mirror`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..rotations import matrix_quaternion, unit_quaternion_matrix

__all__ = [
    "FrameError",
    "RigidTransform",
    "UNIT_QUATERNION_TOL",
    "quaternion_matrix",
]

#: a quaternion whose norm differs from 1 by more than this is refused (within it, it is normalised)
UNIT_QUATERNION_TOL = 1e-3


class FrameError(ValueError):
    """A pose that cannot be a rigid transform (the message says why)."""


def _finite(name: str, a: np.ndarray) -> None:
    if not np.all(np.isfinite(a)):
        raise FrameError(f"{name} is not finite: {np.array2string(a, precision=6)}")


def quaternion_matrix(quaternion: ArrayLike, unit_tol: float = UNIT_QUATERNION_TOL) -> np.ndarray:
    """Rotation matrix of a quaternion ``(qx, qy, qz, qw)``; raises :class:`FrameError` for a
    non-finite one or one whose norm is not 1 within ``unit_tol``."""
    q = np.asarray(quaternion, dtype=float).reshape(-1)
    if q.shape != (4,):
        raise FrameError(f"a quaternion has 4 numbers (qx qy qz qw), got {q.size}")
    _finite("quaternion", q)
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > unit_tol:
        raise FrameError(
            f"quaternion {np.array2string(q, precision=6)} is not a unit quaternion (norm {n:.6g}, "
            f"allowed 1 +- {unit_tol:g}; qx qy qz qw order, identity = 0 0 0 1)"
        )
    return unit_quaternion_matrix(q / n)


@dataclass(frozen=True)
class RigidTransform:
    """``p_out = R p_in + t`` (R a rotation, det +1).  Build with :meth:`from_pose` /
    :meth:`from_pose7`, or :meth:`identity`."""

    R: np.ndarray  # (3, 3)
    t: np.ndarray  # (3,) m

    @classmethod
    def identity(cls) -> RigidTransform:
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_pose(cls, xyz: ArrayLike, quaternion: ArrayLike, unit_tol: float = UNIT_QUATERNION_TOL) -> RigidTransform:
        """From a position (m) and a quaternion ``qx qy qz qw``; raises :class:`FrameError`."""
        t = np.asarray(xyz, dtype=float).reshape(-1)
        if t.shape != (3,):
            raise FrameError(f"a position has 3 numbers (x y z), got {t.size}")
        _finite("position", t)
        return cls(quaternion_matrix(quaternion, unit_tol), t.copy())

    @classmethod
    def from_pose7(cls, pose: ArrayLike, unit_tol: float = UNIT_QUATERNION_TOL) -> RigidTransform:
        """From ``[x, y, z, qx, qy, qz, qw]``; raises :class:`FrameError`."""
        p = np.asarray(pose, dtype=float).reshape(-1)
        if p.shape != (7,):
            raise FrameError(f"a pose has 7 numbers (x y z qx qy qz qw), got {p.size}")
        return cls.from_pose(p[:3], p[3:], unit_tol)

    @property
    def quaternion(self) -> np.ndarray:
        """``(qx, qy, qz, qw)``, ``qw >= 0``."""
        return matrix_quaternion(self.R)

    def as_pose7(self) -> list[float]:
        return [*map(float, self.t), *map(float, self.quaternion)]

    @property
    def is_identity(self) -> bool:
        return bool(np.array_equal(self.R, np.eye(3)) and not np.any(self.t))

    def rotate(self, v) -> np.ndarray:
        """Free vectors (forces, directions, normals): rows of an ``(..., 3)`` array."""
        return np.asarray(v, dtype=float) @ self.R.T

    def apply(self, p) -> np.ndarray:
        """Points: rows of an ``(..., 3)`` array."""
        return np.asarray(p, dtype=float) @ self.R.T + self.t

    def rotate_matrix(self, M) -> np.ndarray:
        """A matrix whose columns are vectors of the input frame (a Jacobian, ``R_0_GF``, ...)."""
        return self.R @ np.asarray(M, dtype=float)

    def inverse(self) -> RigidTransform:
        Rt = self.R.T
        return RigidTransform(Rt, -(Rt @ self.t))

    def __matmul__(self, other: RigidTransform) -> RigidTransform:
        """``(self @ other).apply(p) == self.apply(other.apply(p))``."""
        return RigidTransform(self.R @ other.R, self.R @ other.t + self.t)
