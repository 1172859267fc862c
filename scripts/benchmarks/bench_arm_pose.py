#!/usr/bin/env python3
"""Time and check the arm-pose solve (wfs_ros.pose) on the bundled real motion.

The bundled recording's coordinates (the offline fit of CMU motion capture, docs/motion_data.md)
give, through the model's chain, the keypoints and sensor orientations a camera tracker or an
IMU suit would report (wfs_ros.pose.synthetic); the solve must give the coordinates back.  Modes:

* ``keypoints``: GH, elbow, wrist, hand point and the 2nd / 5th MCP (pronation from the hand);
* ``keypoints_hand_point``: without the MCP pair (the tf contract's five frames): pronation held;
* ``orientations``: thorax, upper-arm, forearm and hand sensors with random mountings, calibrated
  from one second of N-pose;

each clean and with noise (``--kp-noise-mm`` per axis, ``--ori-noise-deg`` RMS angle).  Prints,
per mode, the solve time per frame (p50 / p99 / max, one process pinned to one core, one BLAS
thread) and the agreement with the recording (coordinates where the elevation is >= 25 deg, the
segment directions below it, where the plane of elevation is held).  Targets: p99 <= 0.5 ms
(orientations) and <= 1 ms (keypoints); within 2 deg RMS / 5 deg p99 clean, 4 deg RMS with noise.

Usage: .venv/bin/python scripts/benchmarks/bench_arm_pose.py [--frames 600] [--start 0] [--json PATH]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from wfs_ros import limit_blas_threads
from wfs_ros.models import load_model
from wfs_ros.pose import calibration, synthetic
from wfs_ros.pose.kinematics import ArmKinematics
from wfs_ros.pose.solve import FREE_ABOVE, ArmPoseSolver, points_in_thorax

from common import load_average, load_line, machine_info, motion_sets, percentiles, write_json

WORLD_FROM_THORAX = (synthetic.rotvec_matrix([0.1, -0.05, 0.8]), np.array([1.2, -0.4, 1.1]))


def run_keypoints(kin, Q, frames, with_roll: bool):
    solver = ArmPoseSolver(kin)
    out, times, statuses = [], [], {}
    for i, f in enumerate(frames):
        pts = dict(f) if with_roll else {k: v for k, v in f.items() if k not in ("index", "pinky")}
        t0 = time.perf_counter()
        r = solver.solve_keypoints(i * 10_000_000, points_in_thorax(WORLD_FROM_THORAX, pts))
        times.append(time.perf_counter() - t0)
        statuses[str(r.status)] = statuses.get(str(r.status), 0) + 1
        out.append(r.q if r.q is not None else np.full(7, np.nan))
    return np.array(out), np.array(times[1:]), statuses  # the first frame is a multi-start


def run_orientations(kin, Q, samples, cal):
    solver = ArmPoseSolver(kin)
    out, times, statuses = [], [], {}
    for i, s in enumerate(samples):
        t0 = time.perf_counter()
        frames, why = cal.segment_frames(s)
        r = solver.solve_frames(i * 10_000_000, frames)
        times.append(time.perf_counter() - t0)
        statuses[str(r.status)] = statuses.get(str(r.status), 0) + 1
        out.append(r.q if r.q is not None else np.full(7, np.nan))
    return np.array(out), np.array(times[1:]), statuses


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=600, help="consecutive samples of the recording (100 Hz)")
    ap.add_argument("--start", type=int, default=0, help="first sample")
    ap.add_argument("--kp-noise-mm", type=float, default=5.0)
    ap.add_argument("--ori-noise-deg", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    limit_blas_threads(1)
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[-1]})
    except (AttributeError, OSError):
        pass
    load0 = load_average()
    Q = motion_sets()["real_motion"][args.start : args.start + args.frames]
    kin = ArmKinematics.from_myoarm(load_model("myoarm"))
    rng = np.random.default_rng(args.seed)
    results = {}

    for noise_mm in (0.0, args.kp_noise_mm):
        frames = synthetic.keypoints_along(
            kin, Q, world_from_thorax=WORLD_FROM_THORAX, scale=1.08, noise_m=noise_mm * 1e-3, rng=rng
        )
        for with_roll, mode in ((True, "keypoints"), (False, "keypoints_hand_point")):
            Qs, t, st = run_keypoints(kin, Q, frames, with_roll)
            results[f"{mode}/noise_{noise_mm:g}mm"] = {
                "time_ms": percentiles(t, scale=1e3),
                "statuses": st,
                "agreement": synthetic.agreement(kin, Qs, Q, FREE_ABOVE),
            }

    mounts = {k: synthetic.random_rotation(rng, 2.0) for k in calibration.SENSORS}
    heading = synthetic.rotvec_matrix([0.0, 0.0, 0.7])
    forward = mounts["thorax"] @ np.array([1.0, 0.0, 0.0])  # the thorax's x axis in its sensor's axes
    for noise_deg in (0.0, args.ori_noise_deg):
        noise = np.radians(noise_deg)
        cal_samples = synthetic.sensor_quaternions_along(
            kin, np.zeros((100, 7)), mounts, world_from_thorax=heading, noise_rad=noise, rng=rng
        )
        cal = calibration.fit_calibration(cal_samples, kin, "n_pose", forward=forward)
        samples = synthetic.sensor_quaternions_along(
            kin, Q, mounts, world_from_thorax=heading, noise_rad=noise, rng=rng
        )
        Qs, t, st = run_orientations(kin, Q, samples, cal)
        results[f"orientations/noise_{noise_deg:g}deg"] = {
            "time_ms": percentiles(t, scale=1e3),
            "statuses": st,
            "calibration_spread_deg": dict(cal.spread_deg),
            "agreement": synthetic.agreement(kin, Qs, Q, FREE_ABOVE),
        }

    for name, r in results.items():
        a, tm = r["agreement"], r["time_ms"]
        print(
            f"{name:<34s} p50 {tm['p50']:.3f} ms  p99 {tm['p99']:.3f} ms  max {tm['max']:.2f} ms | "
            f"elev>=25: rms {a.get('rms_deg', float('nan')):.2f} p99 {a.get('p99_deg', float('nan')):.2f} deg "
            f"per coord {a.get('rms_per_coordinate_deg')} | gimbal dir p99 {a.get('gimbal_direction_p99_deg')} | {r['statuses']}"
        )
    info = machine_info(load0)
    print(load_line(info))
    if args.json:
        write_json(args.json, {"args": vars(args), "machine": info, "results": results})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
