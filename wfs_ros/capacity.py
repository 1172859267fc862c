"""The arm's force capacity along any direction, from a ``wfs_msgs/WrenchCapacity`` answer.

For controllers: numpy only (no rclpy, no capacity core), a few microseconds per call.
``wfs_msgs/WrenchFeasibleSet`` answers work too (same ``status``, ``directions``, ``capacities``
and ``face_planes`` fields)::

    from wfs_ros.capacity import capacity_along, capacity_reading

    def on_capacity(msg):
        f_max = capacity_along(msg, [0.0, 0.0, 1.0])  # N upwards; NaN when the answer has none
        r = capacity_reading(msg, [0.0, 0.0, 1.0])  # the same value, and where it comes from

Along a configured direction of the answer (``directions``) the capacity is the exact LP value
the answer carries (``capacities``).  Along any other direction it is read from the answer's
polytope ``{F : n_i . F <= offset_i}``, the inner approximation of the feasible hand forces at
the posture of ``polytope_stamp`` (every vertex an exact LP optimum), so it is a lower bound of
the exact value there: along ``u`` the gap is at most ``tolerance_reached / (n . u)`` for the face
``n`` the ray leaves through, i.e. within ``tolerance_reached`` near the face normals.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .conventions import Status

#: status codes whose answers carry a capacity (``STATUS_OK``, ``STATUS_ITERATION_CAP``,
#: ``STATUS_INPUT_CLAMPED``)
CAPACITY_CODES = frozenset(s.code for s in Status if s.has_geometry)
#: a requested direction within this angle (rad) of a configured one gets the exact value
SAME_DIRECTION_RAD = 1e-6


class CapacityReading(NamedTuple):
    """A capacity and where it comes from."""

    value: float  # N (NaN: none)
    exact: bool  # an exact LP value at the answer's own posture
    polytope_stamp_ns: int  # the stamp of the polytope it was read from (0: exact or none)
    tolerance: float  # N, the polytope's tolerance_reached (0 when exact, NaN when none)


def face_planes(msg) -> tuple[np.ndarray, np.ndarray]:
    """``(normals (f, 3), offsets (f,))`` of an answer's ``face_planes``; empty when it has none."""
    p = np.asarray(msg.face_planes, dtype=float)
    if p.size % 4:
        raise ValueError(f"face_planes has {p.size} numbers, not 4 per face")
    p = p.reshape(-1, 4)
    return p[:, :3], p[:, 3]


def has_capacity(msg) -> bool:
    """Whether the answer carries capacities (a computed status)."""
    return int(msg.status) in CAPACITY_CODES


def has_polytope(msg) -> bool:
    """Whether the answer carries a polytope (a computed status and at least 4 faces)."""
    return has_capacity(msg) and len(msg.face_planes) >= 16


def polytope_stamp_ns(msg) -> int:
    """The stamp of the answer's polytope: ``polytope_stamp`` of a WrenchCapacity, the answer's own
    stamp for a WrenchFeasibleSet; 0 when it has none."""
    if not has_polytope(msg):
        return 0
    st = getattr(msg, "polytope_stamp", msg.header.stamp)
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def _unit_rows(directions) -> np.ndarray:
    U = np.atleast_2d(np.asarray(directions, dtype=float))
    if U.ndim != 2 or U.shape[1] != 3:
        raise ValueError(f"directions must have 3 components each, got shape {U.shape}")
    norms = np.linalg.norm(U, axis=1)
    if not np.all(np.isfinite(norms)) or np.any(norms <= 0.0):
        raise ValueError("directions must be finite and non-zero")
    return U / norms[:, None]


def _exact_index(msg, U: np.ndarray) -> np.ndarray:
    """Per row of ``U``, the index of the answer's configured direction it is (-1: none)."""
    D = np.asarray(getattr(msg, "directions", ()), dtype=float).reshape(-1, 3)
    caps = np.asarray(getattr(msg, "capacities", ()), dtype=float)
    if not len(D) or len(caps) != len(D) or not bool(getattr(msg, "capacities_exact", False)):
        return np.full(len(U), -1)
    Dn = D / np.maximum(np.linalg.norm(D, axis=1), 1e-300)[:, None]
    cos = U @ Dn.T
    best = np.argmax(cos, axis=1)
    hit = cos[np.arange(len(U)), best] >= math.cos(SAME_DIRECTION_RAD)
    return np.where(hit & np.isfinite(caps[best]), best, -1)


def capacities_along(msg, directions, origin=None) -> np.ndarray:
    """Capacity (N) along each row of ``directions`` (any non-zero length): the largest
    ``lam >= 0`` with ``origin + lam * u`` feasible.  ``origin`` is a hand force already applied
    (N, default zero).  The exact value along a configured direction (``origin`` zero), else read
    from the polytope; NaN when the answer has neither or ``origin`` lies outside the polytope;
    ``inf`` along a direction no face bounds."""
    U = _unit_rows(directions)
    if not has_capacity(msg):
        return np.full(len(U), math.nan)
    out = np.full(len(U), math.nan)
    if has_polytope(msg):
        N, d = face_planes(msg)
        slack = d if origin is None else d - N @ np.asarray(origin, dtype=float)
        if np.min(slack) >= -1e-6 * max(1.0, float(np.max(np.abs(d)))):
            NU = U @ N.T  # (k, f)
            with np.errstate(divide="ignore", invalid="ignore"):
                lam = np.where(NU > 1e-12, np.maximum(slack, 0.0)[None, :] / NU, np.inf)
            out = lam.min(axis=1)
    if origin is None:
        i = _exact_index(msg, U)
        caps = np.asarray(getattr(msg, "capacities", ()), dtype=float)
        out = np.where(i >= 0, caps[np.maximum(i, 0)] if len(caps) else math.nan, out)
    return out


def capacity_along(msg, direction, origin=None) -> float:
    """Capacity (N) along one ``direction`` (see :func:`capacities_along`)."""
    return float(capacities_along(msg, np.reshape(np.asarray(direction, dtype=float), (1, 3)), origin)[0])


def capacity_reading(msg, direction) -> CapacityReading:
    """The capacity along ``direction`` (as :func:`capacity_along`) with its source: exact, or
    read from the polytope of ``polytope_stamp`` within its ``tolerance_reached``."""
    U = _unit_rows(np.reshape(np.asarray(direction, dtype=float), (1, 3)))
    value = float(capacities_along(msg, U)[0])
    if has_capacity(msg) and _exact_index(msg, U)[0] >= 0:
        return CapacityReading(value, True, 0, 0.0)
    if math.isnan(value):
        return CapacityReading(value, False, 0, math.nan)
    return CapacityReading(value, False, polytope_stamp_ns(msg), float(msg.tolerance_reached))
