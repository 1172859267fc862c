"""Measurements an arm's sensors would give along a joint-space motion: for tests, benchmarks, demos.

From the coordinates ``Q`` (N, 7) of a recording and the model's chain (:mod:`wfs_ros.pose.kinematics`):

* :func:`keypoints_along`: the keypoints of :data:`wfs_ros.pose.solve.KEYPOINTS` in a world frame,
  for a thorax at a given pose, an arm scaled from the model's size, with Gaussian noise;
* :func:`sensor_quaternions_along`: the quaternions (x, y, z, w) of sensors strapped to the thorax
  and each segment with arbitrary mounting rotations, with a random rotation as noise.

The left arm is the mirror image of the right one (``y -> -y`` in the thorax frame).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..models.mirror import MIRROR_Y
from ..rotations import matrix_quaternion
from .calibration import SENSORS
from .kinematics import SEGMENTS, ArmKinematics

#: GH centre of the model's right arm in the thorax frame at rest (m), roughly: keypoint origin
GH_IN_THORAX = np.array([-0.01, -0.17, 0.0])


def random_rotation(rng: np.random.Generator, angle_rms_rad: float) -> np.ndarray:
    """A random rotation whose rotation vector is isotropic Gaussian with an RMS angle ``angle_rms_rad``."""
    w = rng.normal(0.0, angle_rms_rad / np.sqrt(3.0), 3)
    return rotvec_matrix(w)


def rotvec_matrix(w) -> np.ndarray:
    w = np.asarray(w, dtype=float)
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3)
    k = w / th
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(th) * K + (1.0 - np.cos(th)) * (K @ K)


def keypoints_along(
    kin: ArmKinematics,
    Q: np.ndarray,
    *,
    side: str = "right",
    world_from_thorax: tuple[np.ndarray, np.ndarray] = (np.eye(3), np.zeros(3)),
    scale: float = 1.0,
    noise_m: float = 0.0,
    rng: np.random.Generator | None = None,
) -> list[dict[str, np.ndarray]]:
    """Keypoints (m, world) per sample: ``shoulder`` (GH), ``elbow``, ``wrist``, ``hand`` (3rd MCP),
    ``index`` and ``pinky`` (2nd and 5th MCP); ``noise_m``: standard deviation per axis."""
    R, p = (np.asarray(a, dtype=float) for a in world_from_thorax)
    rng = rng if rng is not None else np.random.default_rng(0)
    out = []
    for q in np.asarray(Q, dtype=float):
        pts = kin.points(q)
        local = {
            "shoulder": GH_IN_THORAX,
            "elbow": GH_IN_THORAX + scale * pts["elbow"],
            "wrist": GH_IN_THORAX + scale * pts["wrist"],
            "hand": GH_IN_THORAX + scale * pts["mcp3"],
            "index": GH_IN_THORAX + scale * pts["mcp2"],
            "pinky": GH_IN_THORAX + scale * pts["mcp5"],
        }
        frame = {}
        for k, v in local.items():
            x = MIRROR_Y @ v if side == "left" else v
            frame[k] = R @ x + p + (rng.normal(0.0, noise_m, 3) if noise_m > 0 else 0.0)
        out.append(frame)
    return out


def sensor_quaternions_along(
    kin: ArmKinematics,
    Q: np.ndarray,
    mounts: Mapping[str, np.ndarray],
    *,
    side: str = "right",
    world_from_thorax: np.ndarray | None = None,
    noise_rad: float = 0.0,
    rng: np.random.Generator | None = None,
) -> list[dict[str, np.ndarray]]:
    """Sensor quaternions per sample; ``mounts``: :data:`~wfs_ros.pose.calibration.SENSORS` -> the
    rotation from each sensor's axes to its segment's body frame (the thorax's: to the thorax frame);
    ``world_from_thorax``: the thorax frame's orientation, (3, 3) or (N, 3, 3); ``noise_rad``: RMS
    angle of a random rotation applied to each sensor."""
    rng = rng if rng is not None else np.random.default_rng(0)
    Q = np.asarray(Q, dtype=float)
    RT = np.eye(3) if world_from_thorax is None else np.asarray(world_from_thorax, dtype=float)
    out = []
    for i, q in enumerate(Q):
        Rt = RT[i] if RT.ndim == 3 else RT
        frames = kin.segment_frames(q)
        world = {"thorax": Rt @ mounts["thorax"].T}
        for seg in SEGMENTS:
            F = MIRROR_Y @ frames[seg] @ MIRROR_Y if side == "left" else frames[seg]
            world[seg] = Rt @ F @ mounts[seg].T
        sample = {}
        for k in SENSORS:
            R = world[k] if noise_rad <= 0 else random_rotation(rng, noise_rad) @ world[k]
            sample[k] = matrix_quaternion(R)
        out.append(sample)
    return out


def agreement(kin: ArmKinematics, Q_solved: np.ndarray, Q_reference: np.ndarray, free_above: float) -> dict:
    """How well solved coordinates reproduce reference ones (degrees).

    Where the reference elevation is at least ``free_above`` (rad) the coordinates are compared
    (frames without coordinates, NaN rows of ``Q_solved``, are left out and
    counted; ``rms_deg``, ``p99_deg``, ``max_deg`` over all seven, ``rms_per_coordinate_deg``); below it the
    plane of elevation is held, not measured, so there the postures are compared by the angle
    between their segment directions (``gimbal_direction_p99_deg`` per direction of
    :data:`~wfs_ros.pose.kinematics.DIRECTIONS`)."""
    from .kinematics import DIRECTIONS

    Qs, Qr = np.asarray(Q_solved, dtype=float), np.asarray(Q_reference, dtype=float)
    solved = np.all(np.isfinite(Qs), axis=1)  # frames without coordinates (NaN rows) are left out
    Qs, Qr = Qs[solved], Qr[solved]
    E = np.degrees(np.abs(Qs - Qr))
    free = Qr[:, 1] >= free_above
    out: dict = {"frames": int(len(Qr)), "unsolved_frames": int((~solved).sum()), "free_frames": int(free.sum())}
    if free.any():
        out.update(
            rms_deg=float(np.sqrt(np.mean(E[free] ** 2))),
            p99_deg=float(np.percentile(E[free], 99)),
            max_deg=float(E[free].max()),
            rms_per_coordinate_deg=np.sqrt(np.mean(E[free] ** 2, axis=0)).round(3).tolist(),
        )
    if (~free).any():
        Ds = np.array([kin.directions(q) for q in Qs[~free]])
        Dr = np.array([kin.directions(q) for q in Qr[~free]])
        ang = np.degrees(np.arccos(np.clip(np.einsum("nij,nij->ni", Ds, Dr), -1.0, 1.0)))
        out["gimbal_direction_p99_deg"] = dict(zip(DIRECTIONS, np.percentile(ang, 99, axis=0).round(3).tolist()))
    return out
