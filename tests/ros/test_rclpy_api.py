"""The node's one non-public rclpy call (``Subscription.handle.take_message``, in
:func:`wfs_ros.ros.loop.take`) is pinned: requirements.txt installs the tested rclpy release, the
node checks the call exists when it starts (a clear error otherwise) and warns on another release."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.helpers import domain_ids

rclpy = pytest.importorskip("rclpy")

from wfs_ros.ros.loop import TESTED_RCLPY, check_take_api, rclpy_version, take

REPO = Path(__file__).resolve().parents[2]
(DOMAIN,) = domain_ids(1, 98, "WFS_TEST_RCLPY_API_DOMAIN_ID")


def test_the_tested_release_is_pinned_and_installed():
    pins = re.findall(r"^ros-jazzy-rclpy(?:\[[^\]]*\])?==(\S+)", (REPO / "requirements.txt").read_text(), re.M)
    assert pins == [TESTED_RCLPY]
    assert rclpy_version() == TESTED_RCLPY


@pytest.mark.dds
def test_take_api_on_a_real_subscription_and_a_clear_error_without_it():
    from sensor_msgs.msg import JointState

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    node = rclpy.create_node("wfs_test_take_api", context=ctx)
    try:
        sub = node.create_subscription(JointState, "/wfs_test_take_api", lambda _m: None, 10)
        assert check_take_api(sub) == ""
        got: list = []
        assert take(sub, lambda *a: got.append(a), node.get_logger()) == 0 and got == []  # nothing waiting

        class NoTake:
            handle = object()

        with pytest.raises(
            RuntimeError, match=f"no Subscription.handle.take_message.*tested with rclpy {TESTED_RCLPY}"
        ):
            check_take_api(NoTake())
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
