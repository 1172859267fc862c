"""The left arm: a right-arm model mirrored through the thorax's sagittal plane (``y -> -y``).

:class:`MirroredArmModel` wraps any :class:`~wfs_ros.models.base.ArmModel` of a right arm.  At the
same coordinates ``q`` (anatomical angles: elevation, flexion, rotation, ... mean the same on both
sides) the left arm is the mirror image of the right one in the thorax frame, so with
``M = diag(1, -1, 1)``:

* free vectors and matrices of vectors are reflected: ``J -> M J``, ``C_JRF -> M C_JRF``, the
  weight ``-> M w``; the feasible hand forces are ``{M F}`` (``(M J)^T (M F) = J^T F``);
* points are reflected through the plane ``y = plane_y`` (the thorax midline, default: the
  ``y`` of the model's ``thorax`` skeleton point), so both arms live in the one thorax frame
  (origin at the right SC joint) and a controller places both hands with one thorax pose;
* ``R_0_GF -> M R_0_GF``: each glenoid axis keeps its anatomical meaning (x_GF toward the humeral
  head, y_GF cranial, z_GF posterior), so the basis is left-handed in the thorax frame and every
  glenoid-frame quantity (GH constraints, ``jrf_gf``) of mirrored postures is identical;
* scalars are unchanged: muscle lengths and their Jacobian ``L``, tension bounds, the gravity
  torque ``tau_bias`` (gravity is along z, which the mirror keeps).

Pure numpy on top of the wrapped model (no simulator of its own).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .base import ArmModel, ArmState

SIDES = ("right", "left")
#: the reflection y -> -y (det -1)
MIRROR_Y = np.diag([1.0, -1.0, 1.0])

__all__ = ["MIRROR_Y", "MirroredArmModel", "SIDES", "for_side", "mirror_points", "mirror_state", "mirror_vectors"]


def mirror_vectors(v) -> np.ndarray:
    """Free vectors (rows of ``(..., 3)``) reflected through the sagittal plane: ``y -> -y``."""
    out = np.array(v, dtype=float, copy=True)
    out[..., 1] *= -1.0
    return out


def mirror_points(p, plane_y: float = 0.0) -> np.ndarray:
    """Points (rows of ``(..., 3)``) reflected through the plane ``y = plane_y``."""
    out = np.array(p, dtype=float, copy=True)
    out[..., 1] = 2.0 * plane_y - out[..., 1]
    return out


def mirror_state(s: ArmState, plane_y: float, model_name: str | None = None) -> ArmState:
    """The mirror image of a right arm's state (module doc)."""
    return ArmState(
        q=s.q.copy(),
        J=MIRROR_Y @ s.J,
        L=s.L,
        t_min=s.t_min,
        t_max=s.t_max,
        C_JRF=MIRROR_Y @ s.C_JRF,
        R_0_GF=MIRROR_Y @ s.R_0_GF,
        gh_center=mirror_points(s.gh_center, plane_y),
        hand=mirror_points(s.hand, plane_y),
        tau_bias=s.tau_bias,
        coordinates=s.coordinates,
        muscles=s.muscles,
        skeleton={k: mirror_points(v, plane_y) for k, v in s.skeleton.items()},
        model_name=s.model_name if model_name is None else model_name,
        weight_distal=mirror_vectors(s.weight_distal),
        lengths=s.lengths,
        guard_issues=s.guard_issues,
    )


class MirroredArmModel(ArmModel):
    """A left arm from a right-arm ``model`` (module doc).  ``plane_y`` (m, thorax frame): the
    sagittal plane; None = the ``y`` of the model's ``thorax`` skeleton point (0 without one)."""

    def __init__(self, model: ArmModel, plane_y: float | None = None):
        self.base = model
        self.coordinates = model.coordinates
        self.muscles = tuple(model.muscles)
        self.ranges = np.asarray(model.ranges, dtype=float).copy()
        self.name = f"{getattr(model, 'name', 'arm')} (left, mirrored)"
        if plane_y is None:
            q0 = np.clip(np.zeros(len(self.coordinates)), self.ranges[:, 0], self.ranges[:, 1])
            thorax = model.state(q0).skeleton.get("thorax")
            plane_y = 0.0 if thorax is None else float(np.asarray(thorax, dtype=float)[1])
        self.plane_y = float(plane_y)

    def state(self, q: Sequence[float]) -> ArmState:
        return mirror_state(self.base.state(q), self.plane_y, self.name)


def for_side(model: ArmModel, side: str) -> ArmModel:
    """``model`` for ``side`` ('right': itself, 'left': mirrored); ValueError for another side."""
    if side == "right":
        return model
    if side == "left":
        return MirroredArmModel(model)
    raise ValueError(f"side must be one of {list(SIDES)}, got {side!r}")
