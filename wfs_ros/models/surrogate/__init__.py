"""Fitted surrogate of an OpenSim arm model: the exact backend's matrices in well under a millisecond.

``load_surrogate(PATH.osim)`` returns a :class:`SurrogateArmModel` from the cache
(:mod:`.cache`), building it first if there is none: :mod:`.sampling` evaluates the exact
OpenSim backend on grids, :mod:`.fit` interpolates, :mod:`.model` evaluates.  The exact backend
stays the reference; ``scripts/tools/check_surrogate.py`` measures the difference (docs/surrogate.md).
"""

from __future__ import annotations

from pathlib import Path

from ..base import ModelError
from .build import FORMAT_VERSION, MapFn, Settings
from .model import SurrogateArmModel

__all__ = ["SurrogateArmModel", "Settings", "load_surrogate", "build_surrogate", "FORMAT_VERSION"]


def _read_coordinates(osim: Path):
    """(name, range min, range max) of every coordinate in the .osim file (XML, no OpenSim)."""
    import xml.etree.ElementTree as ET

    out = {}
    for c in ET.parse(osim).getroot().iter("Coordinate"):
        rng = (c.findtext("range") or "").split()
        if c.get("name") and len(rng) == 2:
            out[c.get("name")] = (float(rng[0]), float(rng[1]))
    return out


def _check_coordinates(osim: Path, meta: dict) -> None:
    """Refuse a cache whose coordinates (names, ranges) are not the model file's."""
    have = _read_coordinates(osim)
    for name, (lo, hi) in zip(meta.get("coordinates", []), meta.get("ranges", [])):
        r = have.get(name)
        if r is None or abs(r[0] - lo) > 1e-9 or abs(r[1] - hi) > 1e-9:
            found = "missing" if r is None else f"range [{r[0]:.6g}, {r[1]:.6g}]"
            raise ModelError(
                f"surrogate cache for {osim.name} does not match the model's coordinates: {name} is "
                f"{found} in the model, [{lo:.6g}, {hi:.6g}] in the cache; delete the cache file or run "
                f"'wfs surrogate build {osim} --force'"
            )


def build_surrogate(
    osim, *, settings: Settings | None = None, map: MapFn | None = None, progress: bool = True, cache_dir=None
) -> Path:
    """Sample and fit the surrogate of ``osim`` and write it to the cache; returns the cache file."""
    from . import cache
    from .build import build_arrays

    osim = Path(osim)
    if not osim.is_file():
        raise ModelError(f"model file not found: {osim}")
    settings = settings or Settings()
    sha = cache.file_sha256(osim)
    arrays, meta = build_arrays(str(osim), settings, map=map, progress=progress)
    meta["osim_sha256"] = sha
    meta["osim_name"] = osim.name
    path = cache.cache_path(sha, FORMAT_VERSION, settings.key(), cache_dir)
    cache.write(path, arrays, meta)
    return path


def load_surrogate(
    osim,
    *,
    forces: str = "constant",
    hand_point=None,
    landmarks=None,
    settings: Settings | None = None,
    map: MapFn | None = None,
    progress: bool = True,
    cache_dir=None,
    rebuild: bool = False,
) -> SurrogateArmModel:
    """The surrogate of ``osim`` from its cache, built (and cached) first when there is no valid
    cache file.  A damaged or mismatched cache file is rebuilt, never used."""
    from . import cache

    osim = Path(osim)
    if not osim.is_file():
        raise ModelError(f"model file not found: {osim}")
    if forces != "constant":
        raise ModelError(
            f"the surrogate supports forces 'constant' only, not {forces!r} (use the exact OpenSim backend)"
        )
    settings = settings or Settings()
    sha = cache.file_sha256(osim)
    path = cache.cache_path(sha, FORMAT_VERSION, settings.key(), cache_dir)
    got = None if rebuild else cache.read(path, sha, FORMAT_VERSION, settings.key())
    if got is not None:
        _check_coordinates(osim, got[1])
        try:
            return SurrogateArmModel(got[0], got[1], forces=forces, hand_point=hand_point, landmarks=landmarks)
        except (ValueError, KeyError, TypeError, IndexError) as exc:
            if isinstance(exc, ModelError):
                raise
            got = None  # inconsistent arrays: rebuild
    path = build_surrogate(osim, settings=settings, map=map, progress=progress, cache_dir=cache_dir)
    got = cache.read(path, sha, FORMAT_VERSION, settings.key())
    if got is None:
        raise ModelError(f"surrogate cache {path} could not be read back after building it")
    return SurrogateArmModel(got[0], got[1], forces=forces, hand_point=hand_point, landmarks=landmarks)
