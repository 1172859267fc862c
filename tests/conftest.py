"""Shared pytest fixtures."""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
# make the source tree importable when the package is not installed (pytest from the repo root)
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))
OSIM_NAME = "MOBL_ARMS_fixed_41.osim"

# `import opensim` replaces LD_LIBRARY_PATH by PATH (its __init__ on Linux), which breaks every ROS
# child process started later in the session.  Import it once here through the backend's wrapper,
# which restores the environment; later `import opensim` / importorskip are then cache hits.
try:
    from wfs_ros.models.opensim_model import _import_opensim

    _import_opensim()
except ImportError:
    pass


def find_osim() -> Path:
    """The reference model: env ``WFS_OSIM``, else ``<repo>/../shared/models/MOBL_ARMS_fixed_41.osim``."""
    env = os.environ.get("WFS_OSIM")
    if env:
        return Path(env)
    return REPO_ROOT.parent / "shared" / "models" / OSIM_NAME


@pytest.fixture(scope="session")
def osim_path() -> Path:
    """Path of the MoBL-ARMS .osim; skips the test with a clear message if it is absent."""
    p = find_osim()
    if not p.is_file():
        how = "WFS_OSIM" if os.environ.get("WFS_OSIM") else "the default location"
        pytest.skip(
            f"reference model {OSIM_NAME} not found at {p} ({how}); set WFS_OSIM=/path/to/model.osim "
            "or place it in ../shared/models/ to run the OpenSim tests"
        )
    return p
