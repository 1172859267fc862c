"""Arm-model interface shared by every backend.

Conventions (the same for all backends, see docs in README "Frames"):

* ``q`` is the vector of the 7 independent coordinates, radians, in the order of
  :data:`COORDINATES`.
* Every vector and matrix of :class:`ArmState` is expressed in the **model world frame**:
  a thorax-fixed frame following REP-103 (x anterior, y left, z up) whose origin is the
  right sternoclavicular joint centre.  MoBL-ARMS' thorax (ground) frame and MyoArm's arm
  root frame both use the OpenSim convention (x anterior, y up, z right), so a vector ``v``
  of those frames maps to the model world frame as ``R_WORLD_FROM_OSIM @ v``.
* Forces in newtons, lengths in metres, torques in N m.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..conventions import COORDINATES, N_COORDS

#: OpenSim-convention frame (x anterior, y up, z right) -> REP-103 frame (x anterior, y left, z up)
R_WORLD_FROM_OSIM = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


class ModelError(ValueError):
    """A model could not be built or a posture is not valid for it."""


@dataclass(frozen=True)
class ArmState:
    """Everything the capacity core needs at one posture, SI units, model world frame."""

    q: np.ndarray  # (7,) rad
    J: np.ndarray  # (3, 7) translational Jacobian of the hand point
    L: np.ndarray  # (m, 7) muscle length Jacobian dl/dq (coupled joints included)
    t_min: np.ndarray  # (m,) N
    t_max: np.ndarray  # (m,) N
    C_JRF: np.ndarray  # (3, m): F_H/S = C_JRF t + F_EXT, N per N
    R_0_GF: np.ndarray  # (3, 3): columns x_GF, y_GF, z_GF in world; GF->world rotation
    gh_center: np.ndarray  # (3,) m
    hand: np.ndarray  # (3,) m
    tau_bias: np.ndarray  # (7,) N m, gravity torque of the arm segments (tau_b of the paper)
    coordinates: tuple[str, ...] = COORDINATES
    muscles: tuple[str, ...] = ()
    skeleton: Mapping[str, np.ndarray] = field(default_factory=dict)  # named points, m
    model_name: str = ""
    #: (3,) N: gravity force on the humerus-and-distal chain; it loads the GH joint
    #: (F_H/S = C_JRF t + F_EXT + weight_distal) when the gravity-aware WFS is on.
    weight_distal: np.ndarray = field(default_factory=lambda: np.zeros(3))
    #: (m,) m: musculotendon path lengths (empty if the backend does not give them)
    lengths: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: what :func:`~wfs_ros.models.guard.guard_state` found non-physical and how it was repaired
    guard_issues: tuple[str, ...] = ()

    @property
    def n_muscles(self) -> int:
        return self.L.shape[0]

    def to_json_dict(self) -> dict:
        """The CLI contract of ``wfs matrices --json``."""
        return {
            "model": self.model_name,
            "q": self.q.tolist(),
            "coordinates": list(self.coordinates),
            "muscles": list(self.muscles),
            "J": self.J.tolist(),
            "L": self.L.tolist(),
            "t_min": self.t_min.tolist(),
            "t_max": self.t_max.tolist(),
            "C_JRF": self.C_JRF.tolist(),
            "R_0_GF": self.R_0_GF.tolist(),
            "gh_center": self.gh_center.tolist(),
            "hand": self.hand.tolist(),
            "tau_bias": self.tau_bias.tolist(),
            "guard_issues": list(self.guard_issues),
        }


class ArmModel(abc.ABC):
    """One musculoskeletal arm model.  ``state(q)`` is the only call the core needs."""

    name: str = "arm"
    coordinates: tuple[str, ...] = COORDINATES
    muscles: tuple[str, ...] = ()
    #: (7, 2) coordinate ranges, rad
    ranges: np.ndarray

    @abc.abstractmethod
    def state(self, q: Sequence[float]) -> ArmState:
        """Matrices at posture ``q`` (7 independent coordinates, rad)."""

    def check_q(self, q: Sequence[float]) -> np.ndarray:
        """Validate a posture: 7 finite values within the model's coordinate ranges."""
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (N_COORDS,):
            raise ModelError(f"expected {N_COORDS} coordinates {list(COORDINATES)}, got {q.size}")
        if not np.all(np.isfinite(q)):
            raise ModelError("posture contains NaN or inf")
        lo, hi = self.ranges[:, 0], self.ranges[:, 1]
        bad = np.flatnonzero((q < lo - 1e-9) | (q > hi + 1e-9))
        if bad.size:
            i = int(bad[0])
            raise ModelError(
                f"{COORDINATES[i]} = {np.degrees(q[i]):.3f} deg outside the model range "
                f"[{np.degrees(lo[i]):.3f}, {np.degrees(hi[i]):.3f}] deg"
            )
        return q


def parse_hand_point(hand_point, body: str, point) -> tuple[str, np.ndarray]:
    """``(body, point)`` from a ``hand_point`` option: None (the defaults ``body``, ``point``), a
    mapping ``{"body": ..., "point": [x, y, z]}``, a pair ``(body, [x, y, z])`` or 3 numbers (m, in
    ``body``).  Raises ModelError for anything else or a non-finite point; the caller checks the body."""
    if hand_point is None:
        return body, np.asarray(point, dtype=float).reshape(3)
    if isinstance(hand_point, Mapping):
        body, point = hand_point.get("body", body), hand_point.get("point")
    elif isinstance(hand_point, (tuple, list)) and len(hand_point) == 2 and isinstance(hand_point[0], str):
        body, point = hand_point
    else:
        point = hand_point
    try:
        point = np.asarray(point, dtype=float).reshape(3)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"hand_point must be 3 numbers (m), got {hand_point!r}") from exc
    if not np.all(np.isfinite(point)):
        raise ModelError("hand_point contains NaN or inf")
    return body, point


def glenoid_frame(gf1: np.ndarray, gf2: np.ndarray, gf3: np.ndarray) -> np.ndarray:
    """Glenoid-fossa frame of paper eq. (gh_frame): returns ^0R_GF = [x_GF y_GF z_GF].

    The three landmarks are given in the world frame.  x_GF is the fossa normal, y_GF points
    from gf3 to the midpoint of gf1 and gf2, z_GF = x_GF x y_GF.  Because the landmarks are
    not exactly orthogonal, y_GF is re-orthogonalised against x_GF (a no-op for exact data).
    """
    gf1, gf2, gf3 = (np.asarray(p, dtype=float) for p in (gf1, gf2, gf3))
    x = _cross(gf2 - gf3, gf1 - gf3)
    x /= np.sqrt(x @ x)
    y = 0.5 * (gf1 + gf2) - gf3
    y -= x * (x @ y)
    y /= np.sqrt(y @ y)
    z = _cross(x, y)
    return np.column_stack([x, y, z])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross has a large per-call overhead)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])
