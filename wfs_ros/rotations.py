"""Unit quaternions ``(qx, qy, qz, qw)`` (Hamilton, scalar last, as ``geometry_msgs``) and rotation
matrices.  Pure numpy, no validation: :func:`wfs_ros.core.frames.quaternion_matrix` and
:func:`wfs_ros.pose.calibration.check_quaternion` say what is refused where."""

from __future__ import annotations

import math

import numpy as np


def unit_quaternion_matrix(q) -> np.ndarray:
    """Rotation matrix of the unit quaternion ``q`` (its norm is taken as 1)."""
    x, y, z, w = (float(v) for v in q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_quaternion(R) -> np.ndarray:
    """Unit quaternion of the rotation matrix ``R``, ``qw >= 0``."""
    R = np.asarray(R, dtype=float)
    tr = float(np.trace(R))
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 0.0))
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
    out = np.asarray(q, dtype=float)
    return -out if out[3] < 0 else out
