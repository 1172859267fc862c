"""Arm-model backends behind one interface (:class:`~wfs_ros.models.base.ArmModel`)."""

from __future__ import annotations

from pathlib import Path

from ..conventions import FORCE_MODELS
from .base import ArmModel, ArmState, ModelError

__all__ = ["ArmModel", "ArmState", "ModelError", "load_model", "default_osim_path", "OSIM_NAME", "SURROGATE_PREFIX"]

#: file name of the MoBL-ARMS reference model (not shipped: see README)
OSIM_NAME = "MOBL_ARMS_fixed_41.osim"


def default_osim_path() -> Path:
    """Where the reference model is looked for: env ``WFS_OSIM``, else
    ``<repository root>/../shared/models/MOBL_ARMS_fixed_41.osim``.  The file may be absent."""
    import os

    env = os.environ.get("WFS_OSIM")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2].parent / "shared" / "models" / OSIM_NAME


#: prefix of a model spec that asks for the fitted surrogate of an .osim file
SURROGATE_PREFIX = "surrogate:"


def load_model(
    spec: str, *, forces: str = "constant", hand_point=None, landmarks=None, surrogate: bool = False, progress=True
) -> ArmModel:
    """Build a model from ``"myoarm"`` (embedded default) or a path to an ``.osim`` file.

    ``surrogate=True`` (or a spec ``"surrogate:PATH.osim"``) gives the fitted surrogate of the
    .osim model (:mod:`wfs_ros.models.surrogate`), from its cache or built on first use
    (``progress``: its progress bar on stderr)."""
    if forces not in FORCE_MODELS:
        raise ModelError(f"unknown force model {forces!r}; choose one of {list(FORCE_MODELS)}")
    if spec.startswith(SURROGATE_PREFIX):
        spec, surrogate = spec[len(SURROGATE_PREFIX) :], True
    if surrogate:
        if not spec.endswith(".osim"):
            raise ModelError(f"a surrogate needs an .osim model, got {spec!r}")
        from .surrogate import load_surrogate

        return load_surrogate(spec, forces=forces, hand_point=hand_point, landmarks=landmarks, progress=progress)
    if spec == "myoarm":
        from .myoarm import MyoArmModel

        return MyoArmModel(forces=forces, hand_point=hand_point, landmarks=landmarks)
    if spec.endswith(".osim"):
        path = Path(spec)
        if not path.is_file():
            raise ModelError(f"model file not found: {spec}")
        from .opensim_model import OpenSimArmModel

        return OpenSimArmModel(path, forces=forces, hand_point=hand_point, landmarks=landmarks)
    raise ModelError(f"unknown model {spec!r}: use 'myoarm' or a path to an .osim file")
