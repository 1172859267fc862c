"""The MoBL-ARMS arm chain as a product of exponentials: segment directions and frames, with Jacobians.

Read once from the embedded MyoArm model (:class:`~wfs_ros.models.myoarm.MyoArmModel`, MoBL-ARMS'
joint axes and segment frames), then pure numpy: a frame costs eight small rotations, against three
MuJoCo passes for the model's own points.  All vectors are in the model world frame (thorax-fixed,
REP-103: x anterior, y left, z up) of the right arm; :func:`wfs_ros.models.mirror.mirror_vectors`
gives the left arm's.

The shoulder girdle's joints (clavicle, scapula) are undone by MoBL-ARMS' ``unrotscap`` and
``unrothum`` joints, so the humerus turns relative to the thorax by ``elv_angle`` about the
plane-of-elevation axis, ``shoulder_elv`` about the elevation axis, ``-elv_angle`` about the first
axis again (``shoulder1_r2``) and ``shoulder_rot`` about the humeral long axis; then the elbow
(ulna), pronation (radius) and the wrist's deviation and flexion (hand).  The construction checks
that against the model's own points (:meth:`ArmKinematics.check_against_model`).

Segments and their directions (the names of :data:`DIRECTIONS`):

* ``upper_arm``: GH centre -> elbow (humerus); ``forearm``: elbow -> wrist (radius and ulna);
* ``hand``: wrist -> the hand point (3rd MCP); ``knuckles``: 5th -> 2nd MCP (the hand's roll).
"""

from __future__ import annotations

import numpy as np

from ..conventions import N_COORDS
from ..models.base import ModelError

#: the directions fitted, in this order (rows of :meth:`ArmKinematics.directions`)
DIRECTIONS: tuple[str, ...] = ("upper_arm", "forearm", "hand", "knuckles")
#: the segments whose orientation the orientation mode fits (MyoArm bodies humerus, radius, lunate)
SEGMENTS: tuple[str, ...] = ("upper_arm", "forearm", "hand")
#: MyoArm joints of the eight rotations, in chain order (``shoulder1_r2_r`` turns by ``-elv_angle``)
CHAIN_JOINTS: tuple[str, ...] = (
    "elv_angle_r",
    "shoulder_elv_r",
    "shoulder1_r2_r",
    "shoulder_rot_r",
    "elbow_flexion_r",
    "pro_sup_r",
    "deviation_r",
    "flexion_r",
)
#: coordinate index and sign of each chain rotation
CHAIN_COORD = np.array([0, 1, 0, 2, 3, 4, 5, 6])
CHAIN_SIGN = np.array([1.0, 1.0, -1.0, 1.0, 1.0, 1.0, 1.0, 1.0])
#: the last chain rotation moving each direction (upper arm: 4 rotations, forearm: 6, hand: 8)
DIRECTION_DEPTH = {"upper_arm": 4, "forearm": 6, "hand": 8, "knuckles": 8}
SEGMENT_DEPTH = {"upper_arm": 4, "forearm": 6, "hand": 8}
_BODIES = {"upper_arm": "humerus_r", "forearm": "radius_r", "hand": "lunate_r"}
_POINTS = {  # MyoArm bodies whose origins are the keypoints
    "elbow": "ulna_r",
    "radius": "radius_r",
    "wrist": "lunate_r",
    "mcp3": "3proxph_r",
    "mcp2": "2proxph_r",
    "mcp5": "5proxph_r",
}


_EYE = np.eye(3)


def skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


class ArmKinematics:
    """Directions and segment frames of the right arm at ``q``, and their Jacobians (module doc).

    ``axes`` (8, 3): the chain's rotation axes at ``q = 0`` (model world); ``u0``, ``a0``, ``b0``,
    ``h0``, ``k0``: GH -> elbow, elbow -> radius origin, radius origin -> wrist, wrist -> 3rd MCP and
    5th -> 2nd MCP at ``q = 0`` (m); ``frames0``: the segments' body frames at ``q = 0``.
    """

    def __init__(self, axes, u0, a0, b0, h0, k0, m2, m5, frames0: dict[str, np.ndarray], ranges) -> None:
        self.axes = np.asarray(axes, dtype=float)
        self._K = np.array([skew(w) for w in self.axes])
        self._K2 = self._K @ self._K
        #: _A[d] (8, 7): chain-rotation angle -> coordinate map of the first d rotations
        self._A = np.zeros((9, 8, N_COORDS))
        for d in range(9):
            for k in range(d):
                self._A[d, k, CHAIN_COORD[k]] = CHAIN_SIGN[k]
        self.u0, self.a0, self.b0 = (np.asarray(v, dtype=float) for v in (u0, a0, b0))
        self.h0, self.k0 = np.asarray(h0, dtype=float), np.asarray(k0, dtype=float)
        self.m2, self.m5 = np.asarray(m2, dtype=float), np.asarray(m5, dtype=float)
        self._hk = np.column_stack([self.h0, self.k0])
        self.frames0 = {k: np.asarray(v, dtype=float) for k, v in frames0.items()}
        #: (7, 2) coordinate ranges, rad
        self.ranges = np.asarray(ranges, dtype=float).reshape(N_COORDS, 2)
        #: segment lengths at the model's size (m): upper arm, forearm, hand (wrist -> 3rd MCP)
        self.lengths = {
            "upper_arm": float(np.linalg.norm(self.u0)),
            "forearm": float(np.linalg.norm(self.a0 + self.b0)),
            "hand": float(np.linalg.norm(self.h0)),
        }

    @classmethod
    def from_myoarm(cls, model) -> ArmKinematics:
        """Read the chain from a :class:`~wfs_ros.models.myoarm.MyoArmModel` (its shipped MjModel at
        ``q = 0``) and check it against the model's own points."""
        import mujoco

        m = model.mj_model
        d = mujoco.MjData(m)
        d.qpos[:] = model.q_full(np.zeros(N_COORDS))
        mujoco.mj_kinematics(m, d)
        Rm = model.R_model_from_mj

        def body(name: str) -> int:
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
            if b < 0:
                raise ModelError(f"body {name!r} not in the MyoArm model")
            return b

        def point(name: str) -> np.ndarray:
            return model.to_model_world(d.xpos[body(name)])

        axes = []
        for name in CHAIN_JOINTS:
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
            if j < 0:
                raise ModelError(f"joint {name!r} not in the MyoArm model")
            axes.append(Rm @ np.asarray(d.xaxis[j], dtype=float))
        gh = model.to_model_world(d.xanchor[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, CHAIN_JOINTS[0])])
        p = {k: point(v) for k, v in _POINTS.items()}
        frames0 = {k: Rm @ np.asarray(d.xmat[body(v)]).reshape(3, 3) for k, v in _BODIES.items()}
        kin = cls(
            axes=axes,
            u0=p["elbow"] - gh,
            a0=p["radius"] - p["elbow"],
            b0=p["wrist"] - p["radius"],
            h0=p["mcp3"] - p["wrist"],
            k0=p["mcp2"] - p["mcp5"],
            m2=p["mcp2"] - p["wrist"],
            m5=p["mcp5"] - p["wrist"],
            frames0=frames0,
            ranges=model.ranges,
        )
        kin.check_against_model(model)
        return kin

    # ---------------------------------------------------------------------------------------
    def _rotations(self, q) -> np.ndarray:
        """(9, 3, 3) prefix products P_0 = I, P_k = E_1 ... E_k of the chain rotations at q."""
        th = CHAIN_SIGN * np.asarray(q, dtype=float)[CHAIN_COORD]
        E = _EYE + np.sin(th)[:, None, None] * self._K + (1.0 - np.cos(th))[:, None, None] * self._K2
        P = [_EYE]
        for k in range(8):
            P.append(P[-1] @ E[k])
        return np.array(P)

    def points(self, q) -> dict[str, np.ndarray]:
        """Keypoints relative to the GH centre (m): elbow, wrist, mcp3 (hand point), mcp2, mcp5."""
        P = self._rotations(q)
        elbow = P[4] @ self.u0
        wrist = elbow + P[5] @ self.a0 + P[6] @ self.b0
        return {
            "elbow": elbow,
            "wrist": wrist,
            "mcp3": wrist + P[8] @ self.h0,
            "mcp2": wrist + P[8] @ self.m2,
            "mcp5": wrist + P[8] @ self.m5,
        }

    def directions(self, q) -> np.ndarray:
        """(4, 3) unit directions of :data:`DIRECTIONS` at q."""
        d, _ = self.directions_jacobian(q, need_jacobian=False)
        return d

    def segment_frames(self, q) -> dict[str, np.ndarray]:
        """Body frames (3x3, columns = body axes in the model world) of :data:`SEGMENTS` at q."""
        P = self._rotations(q)
        return {k: P[SEGMENT_DEPTH[k]] @ self.frames0[k] for k in SEGMENTS}

    def directions_jacobian(self, q, need_jacobian: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """(4, 3) unit directions and (4, 3, 7) their Jacobians d(direction)/dq."""
        P = self._rotations(q)
        ua = P[4] @ self.u0
        fa2 = P[6] @ self.b0
        fa = P[5] @ self.a0 + fa2
        hk = P[8] @ self._hk  # (3, 2): hand, knuckles
        raw = np.array([ua, fa, hk[:, 0], hk[:, 1]])
        norms = np.sqrt(np.einsum("ij,ij->i", raw, raw))
        dirs = raw / norms[:, None]
        if not need_jacobian:
            return dirs, None
        W = (P[:8] @ self.axes[:, :, None])[:, :, 0]  # (8, 3) world axes at q
        # d v / d angle_k = w_k x v = W @ skew(v) row k; then onto the coordinates
        Jv = np.empty((4, 3, N_COORDS))
        Jv[0] = (W @ skew(ua)).T @ self._A[4]
        Jv[1] = (W @ skew(fa)).T @ self._A[5] + np.outer(W[5] @ skew(fa2), self._A[6][5])
        Jv[2] = (W @ skew(raw[2])).T @ self._A[8]
        Jv[3] = (W @ skew(raw[3])).T @ self._A[8]
        # the unit vectors' Jacobians: (I - u u^T) Jv / |v|
        proj = np.einsum("ij,ijk->ik", dirs, Jv)
        J = (Jv - dirs[:, :, None] * proj[:, None, :]) / norms[:, None, None]
        return dirs, J

    def frames_jacobian(self, q) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Segment frames and the (3, 3, 7) world angular-velocity Jacobian of each."""
        P = self._rotations(q)
        W = (P[:8] @ self.axes[:, :, None])[:, :, 0]
        frames = {k: P[SEGMENT_DEPTH[k]] @ self.frames0[k] for k in SEGMENTS}
        Jw = np.array([W.T @ self._A[SEGMENT_DEPTH[k]] for k in SEGMENTS])
        return frames, Jw

    def kernel_arrays(self, kind: str) -> tuple:
        """The chain as the arrays of :func:`wfs_ros.pose.fit_kernel.fit`: coordinate index and sign
        per rotation, the depth of each direction (``kind`` "directions") or segment ("frames"),
        the axes' skew matrices and their squares, the axes, the vectors u0, a0, b0, h0, k0 (5, 3)
        and the segment frames at zero (3, 3, 3)."""
        depth = (
            [DIRECTION_DEPTH[k] for k in DIRECTIONS] if kind == "directions" else [SEGMENT_DEPTH[k] for k in SEGMENTS]
        )
        vecs = np.array([self.u0, self.a0, self.b0, self.h0, self.k0])
        frames0 = np.array([self.frames0[k] for k in SEGMENTS])
        return (
            CHAIN_COORD.astype(np.int64),
            CHAIN_SIGN.copy(),
            np.array(depth, dtype=np.int64),
            self._K.copy(),
            self._K2.copy(),
            self.axes.copy(),
            vecs,
            frames0,
        )

    def check_against_model(self, model, postures=None, tol: float = 1e-9) -> float:
        """Largest difference (m) between :meth:`points` and the model's own points at a few
        postures; raises ModelError beyond ``tol``."""
        lo, hi = self.ranges[:, 0], self.ranges[:, 1]
        if postures is None:
            postures = [lo + f * (hi - lo) for f in (0.2, 0.5, 0.8)] + [np.clip(np.zeros(N_COORDS), lo, hi)]
        worst = 0.0
        for q in postures:
            s = model.state(q)
            k = s.skeleton
            pts = self.points(q)
            worst = max(
                worst,
                float(np.max(np.abs(pts["elbow"] - (k["elbow"] - k["gh"])))),
                float(np.max(np.abs(pts["wrist"] - (k["wrist"] - k["gh"])))),
            )
            if model.hand_body_name == "3proxph_r" and not np.any(model.hand_offset):
                worst = max(worst, float(np.max(np.abs(pts["mcp3"] - (s.hand - k["gh"])))))
        if worst > tol:
            raise ModelError(f"the arm chain differs from the model's points by {worst:.3g} m")
        return worst


def rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle (rad) of the rotation between two frames."""
    c = 0.5 * (float(np.trace(Ra.T @ Rb)) - 1.0)
    return float(np.arccos(min(1.0, max(-1.0, c))))
