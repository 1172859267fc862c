"""``-p rerun:=off`` on the command line: YAML reads ``off`` as false, the node takes it as 'off'."""

from __future__ import annotations

import pytest

from tests.helpers import domain_ids

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip("rclpy")
(DOMAIN,) = domain_ids(1, 87, "WFS_TEST_PARAMS_DOMAIN_ID")


@pytest.mark.parametrize("raw, want", [("off", "off"), ("false", "off"), ("file:/tmp/x.rrd", "file:/tmp/x.rrd")])
def test_rerun_off_on_the_command_line(raw, want):
    from wfs_ros.ros import params

    argv = ["wfs_node", "--ros-args", "-p", f"rerun:={raw}"]
    ctx = rclpy.Context()
    rclpy.init(args=argv, context=ctx, domain_id=DOMAIN)
    try:
        node = rclpy.create_node("wfs_node", context=ctx)
        params.declare(node)
        assert node.get_parameter("rerun").value == want
        params.check_command_line(node, argv, "wfs_node")
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
