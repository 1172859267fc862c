"""Recorded joint-state playback: rosbag2/MCAP bags of ``sensor_msgs/msg/JointState``.

* :mod:`wfs_ros.apps.playback.bag` - read/write bags (no ROS install needed).
* :mod:`wfs_ros.apps.playback.msgtypes` - the bags' message types and the JointState CDR codec.
* :mod:`wfs_ros.apps.playback.trajectory` - the paper's posture1-2-3-2-1 human-arm motion.
* :mod:`wfs_ros.apps.playback.recorder` - ``wfs_record``: rclpy node that records a topic into a bag.
* :mod:`wfs_ros.apps.playback.player` - ``wfs_play``: publishes a bag with its recorded timing.

The bundled recording :func:`bundled_recording` (``wfs_ros/data/recordings/paper_postures``)
was made by ``scripts/tools/make_recording.py`` through a real publisher -> ``wfs_record`` run.
"""

from __future__ import annotations

from pathlib import Path

from wfs_ros.apps.playback.bag import (
    DEFAULT_TOPIC,
    JOINT_STATE_TYPE,
    BagError,
    BagInfo,
    BagWriter,
    JointStateRecord,
    bag_info,
    read_joint_states,
    read_serialized,
    write_joint_states,
)

BUNDLED_RECORDING = Path(__file__).resolve().parents[2] / "data" / "recordings" / "paper_postures"


def bundled_recording() -> Path:
    """Path of the bundled bag directory (raises :class:`BagError` if it is missing)."""
    if not (BUNDLED_RECORDING / "metadata.yaml").is_file():
        raise BagError(f"bundled recording missing at {BUNDLED_RECORDING}; run scripts/tools/make_recording.py")
    return BUNDLED_RECORDING


__all__ = [
    "DEFAULT_TOPIC",
    "JOINT_STATE_TYPE",
    "BUNDLED_RECORDING",
    "BagError",
    "BagInfo",
    "BagWriter",
    "JointStateRecord",
    "bag_info",
    "bundled_recording",
    "read_joint_states",
    "read_serialized",
    "write_joint_states",
]
