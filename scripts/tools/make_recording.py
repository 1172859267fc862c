#!/usr/bin/env python3
"""Make the bundled recording ``wfs_ros/data/recordings/paper_postures`` through real DDS.

1. starts ``python -m wfs_ros.apps.playback.recorder`` (the ``wfs_record`` tool) as a subprocess,
   recording ``/human/joint_states`` until it has the expected number of messages;
2. creates a publisher in this process, waits until it has matched the recorder's
   subscription, then publishes the samples of
   :func:`wfs_ros.apps.playback.trajectory.paper_postures_trajectory` at 100 Hz, each send
   scheduled against an absolute time (header.stamp = start + t_i, exact 10 ms steps);
3. waits for the recorder to close its bag, checks that the bag holds every published message
   (same count, bytes-identical positions/velocities/stamps, in order) and prints its timing
   statistics; only then replaces the bundled bag.

Discovery is localhost-only on its own domain id (``--domain-id``, default 57).
Run:  .venv/bin/python scripts/tools/make_recording.py
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from wfs_ros.bags import BUNDLED_RECORDING

DEFAULT_OUTPUT = BUNDLED_RECORDING


def _ros_env(domain_id: int) -> dict:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    return env


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--output", type=Path, default=DEFAULT_OUTPUT, help="bag directory to (re)create")
    ap.add_argument("--topic", default="/human/joint_states")
    ap.add_argument("--domain-id", type=int, default=57)
    ap.add_argument("--rate-hz", type=float, default=100.0)
    ap.add_argument("--duration", type=float, default=30.0, help="trajectory length, s")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--match-timeout", type=float, default=30.0)
    args = ap.parse_args()

    env = _ros_env(args.domain_id)
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID", "AMENT_PREFIX_PATH")})

    from wfs_ros.apps.playback.trajectory import paper_postures_trajectory
    from wfs_ros.bags.bag import bag_info, read_joint_states
    from wfs_ros.conventions import COORDINATES

    t, q, qd = paper_postures_trajectory(rate_hz=args.rate_hz, duration_s=args.duration, seed=args.seed)
    n = len(t)

    tmp_root = Path(tempfile.mkdtemp(prefix="wfs_rec_"))
    tmp_bag = tmp_root / args.output.name
    rec_cmd = [
        sys.executable,
        "-m",
        "wfs_ros.apps.playback.recorder",
        "-o",
        str(tmp_bag),
        "--topic",
        args.topic,
        "--count",
        str(n),
        "--outputs",
        "none",
        "--no-node",
    ]
    print("starting recorder:", " ".join(rec_cmd), flush=True)
    recorder = subprocess.Popen(rec_cmd, env=env, cwd=str(tmp_root), stdout=subprocess.PIPE, text=True, bufsize=1)
    rec_matched = threading.Event()

    def _forward_recorder_output() -> None:
        for line in recorder.stdout:
            print("  [recorder]", line.rstrip(), flush=True)
            if "matched" in line and "matched 0 " not in line:
                rec_matched.set()

    threading.Thread(target=_forward_recorder_output, daemon=True).start()

    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("wfs_make_recording")
    try:
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        pub = node.create_publisher(JointState, args.topic, qos)
        deadline = time.monotonic() + args.match_timeout
        # both ends must have matched: our writer the recorder's reader, and the reader our writer
        while pub.get_subscription_count() < 1 or not rec_matched.is_set():
            if recorder.poll() is not None:
                raise SystemExit(f"recorder exited early with code {recorder.returncode}")
            if time.monotonic() > deadline:
                raise SystemExit("recorder subscription did not match in time")
            time.sleep(0.01)
        print(
            f"matched after {args.match_timeout - (deadline - time.monotonic()):.2f} s; publishing {n} "
            f"messages at {args.rate_hz:g} Hz",
            flush=True,
        )

        names = list(COORDINATES)
        stamp0 = node.get_clock().now().nanoseconds
        base = time.perf_counter_ns()
        late = []
        for i in range(n):
            target = base + int(round(t[i] * 1e9))
            while True:
                rem = target - time.perf_counter_ns()
                if rem <= 0:
                    break
                if rem > 500_000:
                    time.sleep((rem - 500_000) * 1e-9)
            late.append(time.perf_counter_ns() - target)
            msg = JointState()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp0 + int(round(t[i] * 1e9)), 1_000_000_000)
            msg.name = names
            msg.position = q[i].tolist()
            msg.velocity = qd[i].tolist()
            pub.publish(msg)
        pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
        late = np.array(late) * 1e-3
        print(
            f"published {n}; send lateness mean {late.mean():.1f} us, p99 {np.percentile(late, 99):.1f} us, "
            f"max {late.max():.1f} us",
            flush=True,
        )
    finally:
        node.destroy_node()
        rclpy.shutdown()

    try:
        rc = recorder.wait(timeout=30)
    except subprocess.TimeoutExpired:
        recorder.terminate()
        rc = recorder.wait(timeout=10)
        raise SystemExit(f"recorder did not finish on its own (code after SIGTERM {rc}); messages lost?") from None
    if rc != 0:
        raise SystemExit(f"recorder failed with code {rc}")

    # ---- verify before installing
    recs = read_joint_states(tmp_bag)
    if len(recs) != n:
        raise SystemExit(f"bag has {len(recs)} messages, published {n}")
    stamps = np.array([r.stamp_ns for r in recs])
    want_stamps = stamp0 + np.round(t * 1e9).astype(np.int64)
    pos = np.array([r.positions for r in recs])
    vel = np.array([r.velocities for r in recs])
    ok = (
        np.array_equal(stamps, want_stamps)
        and np.array_equal(pos, q)
        and np.array_equal(vel, qd)
        and all(r.names == COORDINATES for r in recs)
    )
    if not ok:
        raise SystemExit("recorded messages differ from the published ones")
    recv = np.array([r.recv_time_ns for r in recs])
    dt = np.diff(recv) * 1e-6
    lag = (recv - stamps) * 1e-6
    info = bag_info(tmp_bag)
    print(f"bag OK: {info.message_count} messages, {info.duration_s:.3f} s, {info.size_bytes / 1024:.1f} KiB")
    print(
        f"receive intervals: mean {dt.mean():.4f} ms (= {1000 / dt.mean():.3f} Hz), std {dt.std():.4f} ms, "
        f"min {dt.min():.3f} ms, max {dt.max():.3f} ms; receive - stamp: median {np.median(lag):.3f} ms, "
        f"max {lag.max():.3f} ms"
    )

    if args.output.exists():
        if not (args.output / "metadata.yaml").is_file():
            raise SystemExit(f"{args.output} exists and is not a bag; not replacing it")
        shutil.rmtree(args.output)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    shutil.move(str(tmp_bag), str(args.output))
    shutil.rmtree(tmp_root, ignore_errors=True)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
