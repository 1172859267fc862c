"""``wfs_arm_pose`` (its node, in a context of its own) over DDS, the keypoint mode of the tf
contract: TF frames made from real trial
keypoints (the bundled real motion through the model's chain, wfs_ros.pose.synthetic) ->
``wfs_arm_pose`` -> ``joint_states`` equal to the library's solve of the same frames; bad frames
give a status and no joint state.  Frames go in lockstep (each answered before the next is sent),
so none is lost and the node's history is the library's."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

from tests.helpers import domain_ids

pytest.importorskip("rclpy")
pytest.importorskip("tf2_msgs")
pytestmark = [pytest.mark.dds, pytest.mark.slow]

(DOMAIN,) = domain_ids(1, 92, "WFS_TEST_ARM_POSE_DOMAIN_ID")
FRAMES = {"thorax": "T", "shoulder": "S", "elbow": "E", "wrist": "R", "hand": "H"}
#: the tf contract's parameters (docs/pose_input.md)
PARAMS = {"mode": "keypoints", "world_frame": "W", **{f"{k}_frame": v for k, v in FRAMES.items()}}
N = 120
START = 4100  # the punch trial


def _tf(stamp_ns, world, R_thorax, p_thorax, points):
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    from wfs_ros.pose.calibration import matrix_to_quat

    out = []
    for name, child in FRAMES.items():
        t = TransformStamped()
        t.header.frame_id = world
        t.header.stamp.sec, t.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        t.child_frame_id = child
        if name == "thorax":
            pos, quat = p_thorax, matrix_to_quat(R_thorax)
        else:
            pos, quat = points[name], np.array([0.0, 0.0, 0.0, 1.0])
        t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = (float(x) for x in pos)
        r = t.transform.rotation
        r.x, r.y, r.z, r.w = (float(x) for x in quat)
        out.append(t)
    return TFMessage(transforms=out)


@pytest.fixture(scope="module")
def frames():
    from wfs_ros.bags import BUNDLED_RECORDING
    from wfs_ros.bags.bag import read_joint_states
    from wfs_ros.models import load_model
    from wfs_ros.pose import synthetic
    from wfs_ros.pose.kinematics import ArmKinematics

    Q = np.array([r.positions for r in read_joint_states(BUNDLED_RECORDING.parent / "real_motion")])[START : START + N]
    kin = ArmKinematics.from_myoarm(load_model("myoarm"))
    world = (synthetic.rotvec_matrix([0.05, 0.1, 1.3]), np.array([0.5, 1.0, 1.2]))
    return kin, world, synthetic.keypoints_along(kin, Q, world_from_thorax=world, scale=0.95)


def test_tf_keypoints_to_joint_states_match_the_library(frames):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from tf2_msgs.msg import TFMessage

    from wfs_ros.conventions import COORDINATES
    from wfs_ros.pose.solve import ArmPoseSolver, PoseStatus, points_in_thorax
    from wfs_ros.ros.endpoints import reliable

    kin, world, kp = frames
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    node = rclpy.create_node("arm_pose_probe", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    joints: dict[int, JointState] = {}
    statuses: dict[int, dict] = {}

    def on_joints(m):
        joints[m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec] = m

    def on_status(m):
        d = json.loads(m.data)
        statuses[d["stamp_ns"]] = d

    pub = node.create_publisher(TFMessage, "/tf", reliable(100))
    node.create_subscription(JointState, "joint_states", on_joints, reliable(100))
    node.create_subscription(String, "/wfs_arm_pose/status", on_status, reliable(100))

    # wfs_arm_pose in its own context (its own DDS participant) and executor thread; started as
    # a child process from pytest its participant creation hung in most runs on this machine
    from rclpy.parameter import Parameter

    from wfs_ros.ros.arm_pose import ArmPoseNode

    ctx2 = rclpy.Context()
    rclpy.init(context=ctx2, domain_id=DOMAIN)
    overrides = [Parameter(k, value=v) for k, v in PARAMS.items()]
    arm = ArmPoseNode(context=ctx2, parameter_overrides=overrides)
    ex2 = SingleThreadedExecutor(context=ctx2)
    ex2.add_node(arm)
    stop = threading.Event()

    def spin_arm():
        while not stop.is_set():
            ex2.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=spin_arm, daemon=True)
    thread.start()

    def spin_until(cond, timeout=60.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            ex.spin_once(timeout_sec=0.05)
        return cond()

    try:
        assert spin_until(
            lambda: (
                pub.get_subscription_count() > 0
                and node.count_publishers("joint_states") > 0
                and node.count_publishers("/wfs_arm_pose/status") > 0
            ),
            timeout=120.0,
        ), "wfs_arm_pose never matched"
        stamp0 = 1_700_000_000 * 1_000_000_000
        solver = ArmPoseSolver(kin)
        for i, f in enumerate(kp):
            stamp = stamp0 + i * 10_000_000
            pts = {k: v for k, v in f.items() if k in FRAMES}
            pub.publish(_tf(stamp, "W", world[0], world[1], pts))
            assert spin_until(lambda s=stamp: s in statuses, timeout=30.0), f"no answer to frame {i}"
            expect = solver.solve_keypoints(stamp, points_in_thorax(world, pts))
            assert statuses[stamp]["status"] == str(expect.status) == "held"  # no index/pinky: pronation held
            m = joints[stamp]
            assert list(m.name) == list(COORDINATES)
            np.testing.assert_allclose(np.array(m.position), expect.q, atol=1e-9)
            assert statuses[stamp]["residual_deg"].keys() == {"upper_arm", "forearm", "hand"}
        # a bad frame: the elbow far off (segment lengths inconsistent) -> a status, no joint state
        stamp = stamp0 + N * 10_000_000
        bad = {k: v for k, v in kp[-1].items() if k in FRAMES}
        bad["elbow"] = bad["shoulder"] + 3.0 * (bad["elbow"] - bad["shoulder"])
        pub.publish(_tf(stamp, "W", world[0], world[1], bad))
        assert spin_until(lambda: stamp in statuses, timeout=30.0)
        assert statuses[stamp]["status"] == "inconsistent" and stamp not in joints
        # an old frame (out of order) -> nothing solved, nothing published
        old = stamp0 + 5 * 10_000_000
        pub.publish(_tf(old + 1, "W", world[0], world[1], bad))
        after = stamp0 + (N + 1) * 10_000_000
        pub.publish(_tf(after, "W", world[0], world[1], {k: v for k, v in kp[-1].items() if k in FRAMES}))
        assert spin_until(lambda: after in statuses, timeout=30.0)
        assert old + 1 not in joints and statuses[after]["status"] == "held"
    finally:
        stop.set()
        thread.join(10.0)
        ex2.shutdown()
        arm.destroy_node()
        rclpy.shutdown(context=ctx2)
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    assert arm.results[PoseStatus.HELD] == N + 1
