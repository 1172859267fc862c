"""wfs_assist end to end over DDS: wfs_node and wfs_assist processes, a simulated F/T sensor and the checker here.

The task asks for a growing hand force ``R = k * c * u`` (``c`` the human's capacity along ``u``,
``k`` from 0.1 to 3).  The simulated sensor measures what the controller leaves to the human
(``R`` minus the last assistance), stamped like the joint state, so the node analyses it and the
controller sees its GH ellipse measure.  For every step the controller's answer equals
:func:`wfs_ros.apps.assist.assistance` on the node's answer of that stamp, and over the steps: the
assistance is zero well inside the utilization limit, grows monotonically beyond it, and the
human's share never exceeds the capacity.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import domain_ids
from tests.helpers.processes import process_env, stop_process

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config" / "wfs.yaml"
(DOMAIN,) = domain_ids(1, 88, "WFS_TEST_ASSIST_DOMAIN_ID")
TIMEOUT = 60.0
FT = "/ft_sensor/wrench"
REQUIRED = "/task/required_wrench"
U_LIM, E_LIM = 0.5, 0.8

rclpy = pytest.importorskip("rclpy")
try:
    from wfs_msgs.msg import WrenchCapacity  # noqa: F401 - only checks that the messages are built
except ModuleNotFoundError:
    pytest.skip(f"wfs_msgs not built: run scripts/build_msgs.sh {sys.prefix}", allow_module_level=True)

from wfs_ros.apps.assist import assistance
from wfs_ros.capacity import capacity_along
from wfs_ros.conventions import COORDINATES, NAMED_DIRECTIONS, PAPER_POSTURES_DEG
from wfs_ros.ros.spinning import SpinningNode, wait_until

pytestmark = pytest.mark.dds

# a posture and direction where the GH ellipse measure of the human's force stays below E_LIM,
# so the utilization limit sets the split (the ellipse term: tests/unit/test_assist.py)
Q = np.radians(PAPER_POSTURES_DEG["posture2"])
U = np.asarray(NAMED_DIRECTIONS["down"], float)
STEPS = (0.1, 0.2, 0.4, 0.6, 0.8, 1.0, 1.5, 2.0, 3.0)


def _env() -> dict:
    return process_env(DOMAIN)


def _start(cmd: list, log: Path) -> subprocess.Popen:
    return subprocess.Popen(cmd, env=_env(), stdout=open(log, "w"), stderr=subprocess.STDOUT, cwd=str(REPO))


def _stop(proc: subprocess.Popen) -> int:
    return stop_process(proc, 20.0)


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _wrench(stamp_ns: int, force, frame: str = "wfs_node/thorax"):
    from geometry_msgs.msg import WrenchStamped

    w = WrenchStamped()
    w.header.stamp.sec, w.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    w.header.frame_id = frame
    w.wrench.force.x, w.wrench.force.y, w.wrench.force.z = (float(v) for v in force)
    return w


class Checker(SpinningNode):
    """Joint states, the task's required force and the simulated F/T sensor out; answers and assistance in."""

    def __init__(self):
        from geometry_msgs.msg import WrenchStamped
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from wfs_msgs.msg import WrenchCapacity

        super().__init__("wfs_test_assist_checker", DOMAIN)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.caps: dict[int, object] = {}
        self.assist: dict[int, list] = {}
        self.sub_cap = self.node.create_subscription(WrenchCapacity, "/wfs_node/capacity", self._on_cap, qos)
        self.sub_assist = self.node.create_subscription(WrenchStamped, "/wfs_assist/assistance", self._on_assist, qos)
        self.pub_js = self.node.create_publisher(JointState, "/joint_states", qos)
        self.pub_required = self.node.create_publisher(WrenchStamped, REQUIRED, qos)
        self.ft_sensor = self.node.create_publisher(WrenchStamped, FT, qos)
        self.stamp = time.time_ns() - 5 * 1_000_000_000
        self.start()

    def _on_cap(self, msg):
        with self.lock:
            self.caps[_stamp(msg)] = msg

    def _on_assist(self, msg):
        f = msg.wrench.force
        with self.lock:
            self.assist.setdefault(_stamp(msg), []).append((np.array([f.x, f.y, f.z]), msg.header.frame_id))

    def matched(self) -> bool:
        return (
            self.sub_cap.get_publisher_count() >= 1
            and self.sub_assist.get_publisher_count() >= 1
            and self.pub_js.get_subscription_count() >= 1
            and self.pub_required.get_subscription_count() >= 1
            and self.ft_sensor.get_subscription_count() >= 2  # the node and the controller
        )

    def joint_state(self, stamp_ns: int) -> None:
        from sensor_msgs.msg import JointState

        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        m.name = list(COORDINATES)
        m.position = [float(x) for x in Q]
        self.pub_js.publish(m)

    def step(self, required, measured, procs, tries: int = 8):
        """One control step: the required force, the sensor's reading and the joint state; returns
        ``(answer, assistance)`` once the controller's output for a stamp is what the pure function
        gives on that answer with this required force (it may have seen the previous one: topics
        are not ordered with respect to each other, so the step is repeated with a new stamp)."""
        self.pub_required.publish(_wrench(0, required))
        for _ in range(tries):
            self.stamp += 10_000_000
            s = self.stamp
            self.ft_sensor.publish(_wrench(s, measured))
            self.joint_state(s)
            for p in procs:
                wait_until(lambda s=s: s in self.caps and s in self.assist, TIMEOUT, f"answers to {s}", p)
            cap, (a, frame) = self.caps[s], self.assist[s][0]
            assert frame == cap.header.frame_id
            c = capacity_along(cap, required) if np.linalg.norm(required) > 0 else math.nan
            # the controller's ellipse term needs a fresh measured wrench: with or without it
            expected = [
                assistance(required, c, e, U_LIM, E_LIM).robot for e in (cap.gh_ellipse_measure_at_force, math.nan)
            ]
            if any(np.allclose(a, x, rtol=1e-9, atol=1e-9) for x in expected):
                return cap, a
        raise AssertionError(f"the controller never answered with the required force {required} (last {a})")


def test_assistance_over_dds(tmp_path):
    node = _start(
        [sys.executable, "-m", "wfs_ros.ros.node", "--ros-args", "--params-file", str(CONFIG)]
        + ["-p", "tol:=2.0", "-p", f"hand_wrench_topic:={FT}"],
        tmp_path / "node.log",
    )
    ctrl = _start(
        [sys.executable, "-m", "wfs_ros.apps.assist", "--ros-args"]
        + ["-p", "capacity_topic:=/wfs_node/capacity", "-p", f"hand_wrench_topic:={FT}"]
        + ["-p", f"required_wrench_topic:={REQUIRED}", "-p", f"utilization_limit:={U_LIM}"]
        + ["-p", f"ellipse_limit:={E_LIM}", "-p", "wrench_timeout:=30.0"],
        tmp_path / "assist.log",
    )
    chk = Checker()
    try:
        for p in (node, ctrl):
            wait_until(chk.matched, TIMEOUT, "node, controller and checker endpoints", p)
        # the capacity along U at this posture (not a configured direction: read from the polytope the
        # answers carry, the newest finished one; the first answers may come before any polytope is)
        c = math.nan
        for _ in range(20):
            cap0, _ = chk.step(np.zeros(3), np.zeros(3), (node, ctrl))
            c = capacity_along(cap0, U)
            if not math.isnan(c):
                break
        assert 10.0 < c < 1e4
        rows, assist_prev = [], np.zeros(3)
        for k in STEPS:
            R = k * c * U
            cap, a = chk.step(R, R - assist_prev, (node, ctrl))
            assist_prev = a
            human = R - a
            rows.append((k, float(np.linalg.norm(a)), float(np.linalg.norm(human)), capacity_along(cap, U), cap))
    finally:
        rc_ctrl, rc_node = _stop(ctrl), _stop(node)
        chk.close()
    assert rc_node == 0, (tmp_path / "node.log").read_text()
    assert rc_ctrl == 0, (tmp_path / "assist.log").read_text()
    for k, a, h, cap_u, ans in rows:
        assert h <= cap_u * (1 + 1e-9), (k, h, cap_u)  # never more than the capacity
        assert h <= U_LIM * cap_u * (1 + 1e-9) + 1e-9 or math.isclose(h, k * c, rel_tol=1e-9)
        # the posture's premise: the utilization term sets the split (the sensor reads the human's
        # share under the previous step's assistance, which may be outside the set: NaN measure)
        e = ans.gh_ellipse_measure_at_force
        assert e < E_LIM or (math.isnan(e) and ans.force_status_text.startswith("outside")), ans.force_status_text
        if k * c < 0.9 * U_LIM * cap_u:  # well inside the limits
            assert a == 0.0, (k, a)
        if k * c > 1.01 * U_LIM * cap_u:
            assert a > 0.0
    mags = [a for _, a, _, _, _ in rows]
    assert all(b >= a - 1e-6 for a, b in zip(mags, mags[1:])), mags  # monotonic in the required force
    assert mags[-1] == pytest.approx(STEPS[-1] * c - U_LIM * rows[-1][3], rel=1e-6)
