"""A smooth, human-like arm motion through the three postures of the paper (Table 1).

The arm holds each posture of :data:`POSTURE_SEQUENCE` (posture1 -> posture2 -> posture3 ->
posture2 -> posture1) for a few seconds with a small physiological sway (a few slow
components of 0.15-0.8 Hz plus a faint 8-11 Hz tremor, at most a quarter of a degree), and
moves between postures along minimum-jerk profiles whose duration is set so the fastest
joint peaks at ``peak_speed_deg_s`` (human reaching: 30-60 deg/s).  Sway is faded in and
out with a C2-smooth window inside each hold, so the trajectory starts and ends exactly at
posture1 at rest and every transition starts and ends exactly at a posture.

Near a joint limit the sway becomes one-sided (it points away from the limit): posture3's
shoulder rotation, -90 deg, sits on MyoArm's lower bound (-1.571 rad).

Everything is deterministic for a given ``seed``.  Units: s, rad, rad/s.
"""

from __future__ import annotations

import numpy as np

from wfs_ros.conventions import COORDINATES, N_COORDS, PAPER_POSTURES_DEG

__all__ = [
    "POSTURE_SEQUENCE",
    "JOINT_LIMITS_RAD",
    "SWAY_AMPLITUDE_DEG",
    "posture_rad",
    "paper_postures_trajectory",
    "samples_as_records",
]

POSTURE_SEQUENCE: tuple[str, ...] = ("posture1", "posture2", "posture3", "posture2", "posture1")

#: MyoArm coordinate ranges (rad), order of :data:`COORDINATES`.
JOINT_LIMITS_RAD = np.array(
    [
        [-1.658, 2.269],  # elv_angle
        [0.0, 3.142],  # shoulder_elv
        [-1.571, 2.094],  # shoulder_rot
        [0.0, 2.269],  # elbow_flexion
        [-1.5708, 1.5708],  # pro_sup
        [-0.1745, 0.4363],  # deviation
        [-0.7854, 0.7854],  # flexion
    ]
)

#: Largest sway excursion per coordinate during a hold (deg).
SWAY_AMPLITUDE_DEG = np.array([0.25, 0.25, 0.25, 0.25, 0.15, 0.10, 0.10])


def posture_rad(name: str) -> np.ndarray:
    """One of the paper's postures as the 7-vector of :data:`COORDINATES`, rad."""
    try:
        return np.radians(np.asarray(PAPER_POSTURES_DEG[name], dtype=float))
    except KeyError:
        raise ValueError(f"unknown posture {name!r}; known: {sorted(PAPER_POSTURES_DEG)}") from None


def _min_jerk(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-jerk blend 10s^3-15s^4+6s^5 on s in [0, 1] and its derivative d/ds."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2), 30.0 * s**2 * (1.0 - s) ** 2


def _hold_window(tau: np.ndarray, length: float, ramp: float) -> tuple[np.ndarray, np.ndarray]:
    """C2 window on [0, length]: 0 outside, min-jerk ramps of ``ramp`` s at both ends, 1 inside."""
    up, dup = _min_jerk(tau / ramp)
    down, ddown = _min_jerk((length - tau) / ramp)
    inside = (tau >= 0.0) & (tau <= length)
    w = np.where(inside, up * down, 0.0)
    dw = np.where(inside, dup / ramp * down - up * ddown / ramp, 0.0)
    return w, dw


def paper_postures_trajectory(
    rate_hz: float = 100.0,
    duration_s: float = 30.0,
    peak_speed_deg_s: float = 45.0,
    sway: bool = True,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample the posture1-2-3-2-1 motion.

    Returns ``(t, q, qd)``: ``t`` (N,) s from 0 to ``duration_s`` inclusive, ``q`` (N, 7) rad
    and ``qd`` (N, 7) rad/s (the analytic time derivative of ``q``), columns in the order of
    :data:`COORDINATES`.  ``N = round(duration_s * rate_hz) + 1``.
    """
    if rate_hz <= 0 or duration_s <= 0 or peak_speed_deg_s <= 0:
        raise ValueError("rate_hz, duration_s and peak_speed_deg_s must be positive")
    postures = [posture_rad(n) for n in POSTURE_SEQUENCE]
    peak = np.radians(peak_speed_deg_s)
    # min-jerk peak speed = 1.875 * distance / T  ->  T for the fastest joint
    moves = [(a, b, max(1.875 * np.max(np.abs(b - a)) / peak, 0.5)) for a, b in zip(postures[:-1], postures[1:])]
    n_holds = len(postures)
    hold = (duration_s - sum(T for *_, T in moves)) / n_holds
    if hold < 1.0:
        raise ValueError(
            f"duration_s={duration_s} too short for peak speed {peak_speed_deg_s} deg/s "
            f"(transitions need {sum(T for *_, T in moves):.2f} s plus >= 1 s per hold)"
        )

    n = int(round(duration_s * rate_hz)) + 1
    t = np.arange(n) / float(rate_hz)
    q = np.tile(postures[0], (n, 1))
    qd = np.zeros((n, N_COORDS))

    # segment start times: hold0, move0, hold1, move1, ...
    holds: list[tuple[float, np.ndarray]] = []
    t0 = 0.0
    for k, p in enumerate(postures):
        holds.append((t0, p))
        t0 += hold
        if k < len(moves):
            a, b, T = moves[k]
            s, ds = _min_jerk((t - t0) / T)
            q += np.outer(s, b - a)
            qd += np.outer(ds / T, b - a)
            t0 += T

    if sway:
        rng = np.random.default_rng(seed)
        amp = np.radians(SWAY_AMPLITUDE_DEG)
        ramp = min(0.75, hold / 4.0)
        for h0, p in holds:
            tau = t - h0
            w, dw = _hold_window(tau, hold, ramp)
            lo_margin = p - JOINT_LIMITS_RAD[:, 0]
            hi_margin = JOINT_LIMITS_RAD[:, 1] - p
            for j in range(N_COORDS):
                freqs = np.concatenate([rng.uniform(0.15, 0.8, 3), rng.uniform(8.0, 11.0, 1)])
                weights = np.concatenate([rng.uniform(0.5, 1.0, 3), [0.06]])
                weights /= weights.sum()
                phases = rng.uniform(0.0, 2.0 * np.pi, freqs.size)
                arg = 2.0 * np.pi * np.outer(tau, freqs) + phases
                z = np.sin(arg) @ weights  # in [-1, 1]
                dz = (np.cos(arg) * (2.0 * np.pi * freqs)) @ weights
                a = amp[j]
                if lo_margin[j] < 2.0 * a or hi_margin[j] < 2.0 * a:
                    # one-sided sway in [0, a], away from the nearer limit
                    sign = 1.0 if lo_margin[j] <= hi_margin[j] else -1.0
                    a_eff = min(a, 0.9 * max(lo_margin[j], hi_margin[j]))
                    s, ds = sign * 0.5 * a_eff * (1.0 + z), sign * 0.5 * a_eff * dz
                else:
                    s, ds = a * z, a * dz
                q[:, j] += w * s
                qd[:, j] += dw * s + w * ds
    return t, q, qd


def samples_as_records(t: np.ndarray, q: np.ndarray, qd: np.ndarray, t0_ns: int = 1_700_000_000_000_000_000):
    """Trajectory samples as bag records (receive time = header stamp = ``t0_ns + t``)."""
    from wfs_ros.bags.bag import JointStateRecord

    out = []
    for ti, qi, qdi in zip(t, q, qd):
        ns = int(t0_ns) + int(round(float(ti) * 1e9))
        out.append(JointStateRecord(ns, ns, COORDINATES, np.array(qi), np.array(qdi)))
    return out
