"""The README's controller example runs: examples/capacity_consumer.py against a node over DDS.

The README's block is the file (checked first); then the node and the example run as processes,
this process sends joint states and hand wrenches, and the example's printed capacity and
utilization are the node's answers for those stamps.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import domain_ids

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "capacity_consumer.py"
(DOMAIN,) = domain_ids(1, 89, "WFS_TEST_EXAMPLES_DOMAIN_ID")
TIMEOUT = 60.0
FT = "/ft_sensor/wrench"
N_ANSWERS = 3


def test_readme_block_is_the_example():
    text = (REPO / "README.md").read_text()
    marker = "<!-- tests/ros/test_examples.py: this block is examples/capacity_consumer.py -->"
    assert marker in text
    block = re.search(r"```python\n(.*?)```", text[text.index(marker) :], re.S)
    assert block is not None
    assert block.group(1) == EXAMPLE.read_text()
    assert len(block.group(1).splitlines()) <= 35


def _env() -> dict:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(DOMAIN), PYTHONUNBUFFERED="1")  # the session's loopback profile
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


@pytest.mark.dds
def test_capacity_consumer_runs(tmp_path):
    pytest.importorskip("rclpy")
    pytest.importorskip("wfs_msgs.msg", reason="wfs_msgs not built (scripts/build_msgs.sh)")
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from wfs_msgs.msg import WrenchCapacity

    from wfs_ros.capacity import capacity_along
    from wfs_ros.conventions import COORDINATES, PAPER_POSTURES_DEG
    from wfs_ros.ros.spinning import SpinningNode, wait_until

    node = subprocess.Popen(
        [sys.executable, "-m", "wfs_ros.ros.node", "--ros-args", "--params-file", str(REPO / "config" / "wfs.yaml")]
        + ["-p", "tol:=2.0", "-p", f"hand_wrench_topic:={FT}"],
        env=_env(),
        stdout=open(tmp_path / "node.log", "w"),
        stderr=subprocess.STDOUT,
        cwd=str(REPO),
    )
    example = subprocess.Popen(
        [sys.executable, str(EXAMPLE), str(N_ANSWERS)],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=open(tmp_path / "example.log", "w"),
        text=True,
        cwd=str(tmp_path),
    )
    chk = SpinningNode("wfs_test_example_checker", DOMAIN)
    answers: dict = {}
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)
    sub = chk.node.create_subscription(
        WrenchCapacity,
        "/wfs_node/capacity",
        lambda m: answers.__setitem__(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m),
        qos,
    )
    pub_js = chk.node.create_publisher(JointState, "/joint_states", qos)
    pub_ft = chk.node.create_publisher(WrenchStamped, FT, qos)
    chk.start()
    q = np.radians(PAPER_POSTURES_DEG["posture1"])
    try:
        wait_until(
            lambda: (
                sub.get_publisher_count() >= 1
                and pub_js.get_subscription_count() >= 1
                and pub_ft.get_subscription_count() >= 1
                and chk.node.count_subscribers("/wfs_node/capacity") >= 2
            ),  # this checker and the example
            TIMEOUT,
            "node and example endpoints",
            node,
        )
        stamp = time.time_ns() - 10**9
        for k in range(N_ANSWERS):
            stamp += 10_000_000
            w = WrenchStamped()
            w.header.stamp.sec, w.header.stamp.nanosec = divmod(stamp, 10**9)
            w.header.frame_id = "wfs_node/thorax"
            w.wrench.force.z = 10.0 + k
            pub_ft.publish(w)
            js = JointState()
            js.header.stamp = w.header.stamp
            js.name, js.position = list(COORDINATES), [float(x) for x in q]
            pub_js.publish(js)
            wait_until(lambda s=stamp: s in answers, TIMEOUT, f"answer {stamp}", node)
        out, _ = example.communicate(timeout=TIMEOUT)
    finally:
        if example.poll() is None:
            example.kill()
        if node.poll() is None:
            node.send_signal(signal.SIGINT)
            node.wait(20)
        chk.close()
    assert example.returncode == 0, (tmp_path / "example.log").read_text()
    lines = out.strip().splitlines()
    assert len(lines) == N_ANSWERS, out
    for line in lines:
        m = re.fullmatch(
            r"(\d+) up ([0-9.]+) N (exact|polytope \d+ within [0-9.]+ N), utilization ([0-9.na]+) \((.*)\)", line
        )
        assert m, line
        a = answers[int(m.group(1))]
        assert float(m.group(2)) == pytest.approx(capacity_along(a, [0.0, 0.0, 1.0]), abs=1e-3)
        assert float(m.group(2)) > 0.0
        # the wrench of that stamp may not have reached the node before its joint state
        assert (m.group(3) == "exact") == bool(a.capacities_exact)  # up is a configured direction
        if m.group(5) == "ok":
            assert float(m.group(4)) == pytest.approx(a.utilization, abs=1e-3)
            assert 0.0 < a.utilization < 1.0
