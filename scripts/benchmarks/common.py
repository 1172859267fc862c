"""What the benchmarks share: percentiles, the machine they ran on, the JSON they write.

A benchmark runs as ``.venv/bin/python scripts/benchmarks/NAME.py`` from the repository root;
Python puts the script's directory first on ``sys.path``, so ``import common`` finds this module.
"""

from __future__ import annotations

import json
import os
import platform
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike


def pct(a: ArrayLike, p: float) -> float:
    """The ``p``-th percentile of ``a``; NaN when ``a`` is empty."""
    x = np.asarray(a, dtype=float).ravel()
    return float(np.percentile(x, p)) if x.size else float("nan")


def percentiles(a: ArrayLike, ps: Sequence[float] = (50, 99), scale: float = 1.0) -> dict[str, float]:
    """``{"p50": ..., "p99": ..., "max": ...}`` of ``a`` times ``scale`` (1e3: seconds to ms); NaN when empty."""
    x = np.asarray(a, dtype=float).ravel()
    out = {f"p{p:g}": scale * pct(x, p) for p in ps}
    out["max"] = scale * float(x.max()) if x.size else float("nan")
    return out


def load_average() -> list[float]:
    """The 1, 5 and 15 minute load averages of the host."""
    return [float(v) for v in os.getloadavg()]


def machine_info(loadavg_at_start: Sequence[float] | None = None) -> dict[str, Any]:
    """The host a run measured: name, Python, cores (all, and those this process may use), load averages.

    ``loadavg`` is taken now; pass what :func:`load_average` gave at the start of the run to keep
    it beside (``loadavg_at_start``).  ``shared`` says that other users' load is in the figures.
    """
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count()
    info: dict[str, Any] = {
        "node": platform.node(),
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "cpus_usable": usable,
        "shared": True,
    }
    if loadavg_at_start is not None:
        info["loadavg_at_start"] = [float(v) for v in loadavg_at_start]
    info["loadavg"] = load_average()
    return info


def load_line(info: dict[str, Any]) -> str:
    """One line for the end of a run: the 1-minute load (start -> end) and the core count."""
    now = f"{info['loadavg'][0]:.1f}"
    if "loadavg_at_start" in info:
        now = f"{info['loadavg_at_start'][0]:.1f} -> {now}"
    return f"load average {now} on {info['cpus']} CPUs (shared machine)"


def _plain(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return str(o)


def write_json(path: str | Path, data: Any, indent: int = 1) -> Path:
    """Write ``data`` as JSON (numpy values as numbers and lists, anything else as its ``str``), creating
    the directory; print ``wrote PATH``; return the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(data, indent=indent, default=_plain) + "\n")
    print(f"wrote {out}")
    return out


def smooth_reach(step_deg: float = 0.05) -> np.ndarray:
    """``(n, 7)`` rad: a slow smooth reach through the paper's postures P1 -> P2 -> P3, no joint
    moving more than ``step_deg`` per sample (cosine-eased, so it starts and stops at rest)."""
    from wfs_ros.conventions import PAPER_POSTURES_DEG

    P = [np.radians(PAPER_POSTURES_DEG[k]) for k in ("posture1", "posture2", "posture3")]
    parts = []
    for a, b in zip(P[:-1], P[1:]):
        span = float(np.max(np.abs(np.degrees(b - a))))
        n = int(np.ceil(span * np.pi / 2 / step_deg))  # the eased speed peaks at pi/2 times the mean
        s = 0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, n, endpoint=False))
        parts.append(a + s[:, None] * (b - a))
    return np.vstack(parts + [P[-1][None, :]])


def motion_sets(extra: Sequence[str | Path] = (), reach_step_deg: float = 0.05) -> dict[str, np.ndarray]:
    """The postures (rad, ``(n, 7)``) of the motion the benchmarks replay: the bundled real-motion
    and paper-posture recordings, the smooth reach, and each recording of ``extra`` (paths to
    rosbag2 JointState recordings, e.g. a held-out set) under its folder name."""
    from wfs_ros.bags import BUNDLED_RECORDING
    from wfs_ros.bags.bag import read_joint_states

    out = {}
    for name in ("real_motion", "paper_postures"):
        out[name] = np.array([r.positions for r in read_joint_states(BUNDLED_RECORDING.parent / name)])
    out["smooth_reach"] = smooth_reach(reach_step_deg)
    for p in extra:
        out[Path(p).name] = np.array([r.positions for r in read_joint_states(p)])
    return out
