"""Importing the PyPI ``opensim`` package without its side effects on the process."""

from __future__ import annotations


def import_opensim():
    """``import opensim`` without its side effect on the process environment: on Linux its
    ``__init__`` replaces ``LD_LIBRARY_PATH`` by ``PATH``, which breaks every child process
    started afterwards that needs the venv's shared libraries (rclpy's, for one)."""
    import os

    saved = {k: os.environ.get(k) for k in ("LD_LIBRARY_PATH", "PATH", "DYLD_LIBRARY_PATH")}
    try:
        import opensim as osim
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return osim


def quiet_opensim():
    """:func:`import_opensim` with OpenSim's log at "error" level and no ./opensim.log (it logs
    every missing geometry mesh at "warn" level)."""
    osim = import_opensim()
    try:
        osim.Logger.setLevelString("error")
        osim.Logger.removeFileSink()
    except Exception:  # noqa: BLE001  # pragma: no cover - very old OpenSim without Logger
        pass
    return osim
