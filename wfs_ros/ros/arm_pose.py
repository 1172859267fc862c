"""``wfs_arm_pose``: the arm's seven coordinates from keypoints or sensor orientations on ``/tf``.

Reads ``tf2_msgs/TFMessage`` on ``/tf`` and ``/tf_static``, gathers the frames of one instant
(:class:`wfs_ros.pose.sync.FrameSync`), solves them (:class:`wfs_ros.pose.solve.ArmPoseSolver`)
and publishes ``sensor_msgs/JointState`` on ``joint_states`` (the seven coordinate names, the
input's stamp) for ``wfs_node``, and every frame's outcome (status, residuals per segment, held
coordinates) as JSON on ``~/status`` (``std_msgs/String``).  A frame that is stale, missing,
invalid or inconsistent gives a status and no joint state.

Parameters (docs/pose_input.md):

* ``mode``: ``keypoints`` or ``orientations``; ``side``: ``right`` or ``left``;
* ``world_frame`` (W) and ``thorax_frame`` (T: a full pose whose axes are the model's thorax frame,
  REP-103: x anterior, y left, z up);
* keypoints: ``shoulder_frame`` (GH centre), ``elbow_frame``, ``wrist_frame``, ``hand_frame``
  (hand point, 3rd MCP; optional: without it the wrist and pronation are held), ``index_frame``
  and ``pinky_frame`` (2nd and 5th MCP, optional: without them pronation is held): positions in W;
* orientations: ``thorax_sensor_frame``, ``upper_arm_sensor_frame``, ``forearm_sensor_frame``,
  ``hand_sensor_frame`` (the sensors' orientations in W) and ``calibration_file`` (YAML of
  :class:`wfs_ros.pose.calibration.SensorCalibration`); ``~/calibrate`` (``std_msgs/String``,
  the pose name, empty for ``calibration_pose``) records ``calibration_seconds`` of frames, fits
  the offsets, reports them on ``~/status`` and saves them to ``calibration_file``;
* ``sync_tolerance`` (s, frames of one instant), ``stale_timeout`` (s), ``output_topic``.
"""

from __future__ import annotations

import json
import signal
import sys
import threading

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from .. import enable_crash_tracebacks, limit_blas_threads
from ..conventions import COORDINATES
from ..models import load_model
from ..models.mirror import SIDES
from ..pose.calibration import CalibrationError, SensorCalibration, fit_calibration
from ..pose.kinematics import ArmKinematics
from ..pose.solve import ArmPoseSolver, PoseResult, PoseStatus
from ..pose.sync import FrameSync, Transform, TransformTree
from ..rotations import matrix_quaternion, unit_quaternion_matrix
from .dds import loopback_profile
from .endpoints import reliable

MODES = ("keypoints", "orientations")
KEYPOINT_PARAMS = {
    "shoulder": "shoulder_frame",
    "elbow": "elbow_frame",
    "wrist": "wrist_frame",
    "hand": "hand_frame",
    "index": "index_frame",
    "pinky": "pinky_frame",
}
SENSOR_PARAMS = {
    "thorax": "thorax_sensor_frame",
    "upper_arm": "upper_arm_sensor_frame",
    "forearm": "forearm_sensor_frame",
    "hand": "hand_sensor_frame",
}
DEFAULTS: dict[str, object] = {
    "mode": "keypoints",
    "side": "right",
    "world_frame": "world",
    "thorax_frame": "thorax",
    "shoulder_frame": "shoulder",
    "elbow_frame": "elbow",
    "wrist_frame": "wrist",
    "hand_frame": "hand",
    "index_frame": "",
    "pinky_frame": "",
    "thorax_sensor_frame": "thorax_imu",
    "upper_arm_sensor_frame": "upper_arm_imu",
    "forearm_sensor_frame": "forearm_imu",
    "hand_sensor_frame": "hand_imu",
    "calibration_file": "",
    "calibration_pose": "n_pose",
    "calibration_seconds": 1.0,
    "sync_tolerance": 0.001,
    "stale_timeout": 0.1,
    "output_topic": "joint_states",
}


class StartupError(RuntimeError):
    """A parameter makes the node unable to start (reason in the text)."""


class ArmPoseNode(Node):
    def __init__(self, node_name: str = "wfs_arm_pose", **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        v = {k: self.declare_parameter(k, d).value for k, d in DEFAULTS.items()}
        if v["mode"] not in MODES:
            raise StartupError(f"mode must be one of {MODES}, got {v['mode']!r}")
        if v["side"] not in SIDES:
            raise StartupError(f"side must be one of {SIDES}, got {v['side']!r}")
        self.mode = str(v["mode"])
        self.world = str(v["world_frame"])
        self.thorax = str(v["thorax_frame"])
        self.kin = ArmKinematics.from_myoarm(load_model("myoarm"))
        self.solver = ArmPoseSolver(self.kin, side=str(v["side"]))
        self.tree = TransformTree()
        tol_ns, stale_ns = int(float(v["sync_tolerance"]) * 1e9), int(float(v["stale_timeout"]) * 1e9)
        if self.mode == "keypoints":
            self.names = {k: str(v[p]) for k, p in KEYPOINT_PARAMS.items() if v[p]}
            required = [self.thorax] + [self.names[k] for k in ("shoulder", "elbow", "wrist")]
            optional = [self.names[k] for k in ("hand", "index", "pinky") if k in self.names]
        else:
            self.names = {k: str(v[p]) for k, p in SENSOR_PARAMS.items()}
            required = [self.names[k] for k in ("thorax", "upper_arm", "forearm")]
            optional = [self.names["hand"]]
        self.sync = FrameSync(self.world, required, optional, tol_ns, stale_ns)
        self.calibration: SensorCalibration | None = None
        self.calibration_file = str(v["calibration_file"])
        self.calibration_pose = str(v["calibration_pose"])
        self.calibration_seconds = float(v["calibration_seconds"])
        self._recording: list[dict] | None = None
        self._recording_pose = ""
        self._recording_start: int | None = None
        if self.mode == "orientations" and self.calibration_file:
            try:
                self.calibration = SensorCalibration.load(self.calibration_file)
            except CalibrationError as exc:
                self.get_logger().warning(f"{exc}: not calibrated (publish a pose name on ~/calibrate)")
        self.pub = self.create_publisher(JointState, str(v["output_topic"]), reliable(10))
        self.status_pub = self.create_publisher(String, "~/status", reliable(10))
        static_qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=100,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        # /tf as tf2_ros listens to it (reliable, keep last 100); a best-effort publisher does not match
        self.create_subscription(TFMessage, "/tf", lambda m: self.on_tf(m, static=False), reliable(100))
        self.create_subscription(TFMessage, "/tf_static", lambda m: self.on_tf(m, static=True), static_qos)
        self.create_subscription(String, "~/calibrate", self.on_calibrate, reliable(10))
        self.results = {s: 0 for s in PoseStatus}
        self.get_logger().info(
            f"mode {self.mode}, side {self.solver.side}: frames {sorted(set(required) | set(optional))} in "
            f"{self.world!r} -> {self.pub.topic_name}"
        )

    # ------------------------------------------------------------------------------------
    def on_tf(self, msg: TFMessage, static: bool) -> None:
        try:
            for t in msg.transforms:
                q = t.transform.rotation
                quat = np.array([q.x, q.y, q.z, q.w], dtype=float)
                n = float(np.linalg.norm(quat))
                if not np.isfinite(n) or n < 1e-9:
                    continue  # no rotation at all; the frame stays unknown or keeps its last value
                tr = t.transform.translation
                stamp = None if static else t.header.stamp.sec * 1_000_000_000 + t.header.stamp.nanosec
                self.tree.set(
                    t.child_frame_id,
                    Transform(t.header.frame_id, stamp, unit_quaternion_matrix(quat / n), np.array([tr.x, tr.y, tr.z])),
                )
            while (instant := self.sync.poll(self.tree)) is not None:
                self.solve_instant(instant)
        except Exception as exc:  # noqa: BLE001 - a message never ends the node
            self.get_logger().error(f"frame not solved: {type(exc).__name__}: {exc}")

    def solve_instant(self, instant) -> None:
        stamp = instant.stamp_ns
        if instant.missing or instant.stale:
            status = PoseStatus.MISSING if instant.missing else PoseStatus.STALE
            names = instant.missing or instant.stale
            self.report(
                PoseResult(
                    stamp, status, message=f"frames {'not known' if instant.missing else 'stale'}: {', '.join(names)}"
                )
            )
            return
        f = instant.frames
        if self.mode == "keypoints":
            Rt, pt = f[self.thorax]
            pts = {k: Rt.T @ (f[name][1] - pt) if name in f else None for k, name in self.names.items()}
            self.report(self.solver.solve_keypoints(stamp, pts))
            return
        quats = {k: matrix_quaternion(f[name][0]) if name in f else None for k, name in self.names.items()}
        if self._recording is not None:
            self._record(stamp, quats)
        if self.calibration is None:
            self.report(PoseResult(stamp, PoseStatus.NOT_CALIBRATED, message="publish a pose name on ~/calibrate"))
            return
        frames, why = self.calibration.segment_frames(quats)
        if why:
            self.report(PoseResult(stamp, PoseStatus.INVALID, message=why))
            return
        self.report(self.solver.solve_frames(stamp, frames))

    def report(self, r: PoseResult) -> None:
        self.results[r.status] += 1
        if r.status.has_joints and r.q is not None and np.all(np.isfinite(r.q)):
            msg = JointState()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(r.stamp_ns), 1_000_000_000)
            msg.name = list(COORDINATES)
            msg.position = [float(x) for x in r.q]
            self.pub.publish(msg)
        self.status_pub.publish(String(data=json.dumps(r.to_dict())))

    # ------------------------------------------------------------------------------------
    def on_calibrate(self, msg: String) -> None:
        if self.mode != "orientations":
            self.status_pub.publish(String(data=json.dumps({"calibration": "only in mode orientations"})))
            return
        self._recording = []
        self._recording_pose = msg.data.strip() or self.calibration_pose
        self._recording_start = None
        self.get_logger().info(f"calibration: hold {self._recording_pose} for {self.calibration_seconds:g} s")

    def _record(self, stamp: int, quats: dict) -> None:
        assert self._recording is not None
        if self._recording_start is None:
            self._recording_start = stamp
        self._recording.append(quats)
        if stamp - self._recording_start < self.calibration_seconds * 1e9:
            return
        samples, self._recording = self._recording, None
        try:
            cal = fit_calibration(samples, self.kin, self._recording_pose, self.solver.side)
        except CalibrationError as exc:
            report = {"calibration": "failed", "reason": str(exc)}
        else:
            self.calibration = cal
            self.solver.reset()
            report = {"calibration": "ok", **cal.to_dict()}
            if self.calibration_file:
                cal.save(self.calibration_file)
                report["saved"] = self.calibration_file
        self.get_logger().info(f"calibration: {report}")
        self.status_pub.publish(String(data=json.dumps(report)))


def _error(text: str) -> None:
    print(f"wfs_arm_pose: error: {text}", file=sys.stderr, flush=True)


def main(argv=None) -> int:
    """``wfs_arm_pose``: init, spin until SIGINT/SIGTERM, shut down.  Exit code 0, 2 on a startup error."""
    enable_crash_tracebacks()
    argv = list(sys.argv if argv is None else argv)
    limit_blas_threads()
    with loopback_profile() as net_note:
        try:
            rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        except Exception as exc:  # noqa: BLE001 - e.g. an unparsable --params-file
            lines = str(exc).strip().splitlines()
            _error(
                f"cannot initialise ROS (command line / parameter file): {lines[0] if lines else type(exc).__name__}"
            )
            return 2
        try:
            node = ArmPoseNode()
        except StartupError as exc:
            _error(str(exc))
            rclpy.try_shutdown()
            return 2
    node.get_logger().info(net_note)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda _signum, _frame: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
