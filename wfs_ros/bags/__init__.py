"""rosbag2/MCAP bags of ``sensor_msgs/msg/JointState`` and the node's answers, read and written
without a ROS install (PyPI ``rosbags``); apps and atlas use them.

* :mod:`wfs_ros.bags.bag` - read/write bags.
* :mod:`wfs_ros.bags.msgtypes` - the bags' message types and the JointState CDR codec.

The bundled recording :func:`bundled_recording` (``wfs_ros/data/recordings/paper_postures``)
was made by ``scripts/tools/make_recording.py`` through a real publisher -> ``wfs_record`` run.
"""

from __future__ import annotations

from pathlib import Path

from .msgtypes import BagError

BUNDLED_RECORDING = Path(__file__).resolve().parents[1] / "data" / "recordings" / "paper_postures"


def bundled_recording() -> Path:
    """Path of the bundled bag directory (raises :class:`BagError` if it is missing)."""
    if not (BUNDLED_RECORDING / "metadata.yaml").is_file():
        raise BagError(f"bundled recording missing at {BUNDLED_RECORDING}; run scripts/tools/make_recording.py")
    return BUNDLED_RECORDING


__all__ = ["BUNDLED_RECORDING", "bundled_recording"]
