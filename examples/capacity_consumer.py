"""A controller's side of wfs_node: the human's capacity upwards and the load of the measured force."""

import sys

import rclpy
from rclpy.node import Node
from wfs_msgs.msg import WrenchCapacity

from wfs_ros.capacity import capacity_reading, has_capacity


class CapacityConsumer(Node):
    def __init__(self, count: int):
        super().__init__("capacity_consumer")
        self.left = count  # answers to read (-1: forever)
        self.create_subscription(WrenchCapacity, "/wfs_node/capacity", self.on_capacity, 100)

    def on_capacity(self, msg: WrenchCapacity) -> None:
        if not has_capacity(msg):  # rejected input, infeasible posture, ...: status_text says why
            self.get_logger().warning(f"no capacity: {msg.status_text}")
            return
        up = capacity_reading(msg, [0.0, 0.0, 1.0])  # N, in msg.header.frame_id; exact along a configured direction
        source = "exact" if up.exact else f"polytope {up.polytope_stamp_ns} within {up.tolerance:.2f} N"
        t = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        print(f"{t} up {up.value:.3f} N {source}, utilization {msg.utilization:.3f} ({msg.force_status_text})")
        self.left -= 1


rclpy.init()
node = CapacityConsumer(int(sys.argv[1]) if len(sys.argv) > 1 else -1)
while rclpy.ok() and node.left != 0:
    rclpy.spin_once(node, timeout_sec=0.1)
node.destroy_node()
rclpy.try_shutdown()
