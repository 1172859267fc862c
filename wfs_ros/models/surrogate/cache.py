"""Where fitted surrogates are kept: one ``.npz`` per model file, outside the repository.

The file name is the .osim file's sha256 plus the surrogate format version and a digest of the
build settings, under :func:`cache_dir` (``$WFS_SURROGATE_CACHE``, else ``$XDG_CACHE_HOME/wfs_ros/
surrogates``, else ``~/.cache/wfs_ros/surrogates``).  The metadata inside (JSON) repeats the hash,
version and settings; a file that cannot be read, or whose metadata do not match, is not used
(:func:`read` returns None and the caller rebuilds it).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

ENV_VAR = "WFS_SURROGATE_CACHE"


def cache_dir() -> Path:
    env = os.environ.get(ENV_VAR)
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "wfs_ros" / "surrogates"


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def settings_digest(settings_key: dict) -> str:
    return hashlib.sha256(json.dumps(settings_key, sort_keys=True).encode()).hexdigest()[:12]


def cache_path(sha256: str, version: int, settings_key: dict, directory=None) -> Path:
    d = Path(directory) if directory is not None else cache_dir()
    return d / f"{sha256}-v{version}-{settings_digest(settings_key)}.npz"


def write(path: Path, arrays: dict, meta: dict) -> None:
    """Write atomically (a temporary file renamed), so a killed build leaves no half file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
    os.close(fd)
    try:
        with open(tmp, "wb") as f:
            np.savez(f, meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8), **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def read(path: Path, sha256: str, version: int, settings_key: dict):
    """``(arrays, meta)`` of a cache file that matches, else None (absent, unreadable, other
    model file, other version or other settings)."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(arrays.pop("meta").tobytes().decode())
    except Exception:  # noqa: BLE001 - any damage means: rebuild
        return None
    if (
        not isinstance(meta, dict)
        or meta.get("osim_sha256") != sha256
        or meta.get("format") != version
        or meta.get("settings") != settings_key
    ):
        return None
    return arrays, meta
