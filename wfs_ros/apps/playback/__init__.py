"""Recorded joint-state playback programs over the bags of :mod:`wfs_ros.bags`.

* :mod:`wfs_ros.apps.playback.trajectory` - the paper's posture1-2-3-2-1 human-arm motion.
* :mod:`wfs_ros.apps.playback.recorder` - ``wfs_record``: rclpy node that records a topic into a bag.
* :mod:`wfs_ros.apps.playback.player` - ``wfs_play``: publishes a bag with its recorded timing.
* :mod:`wfs_ros.apps.playback.answers` - ``wfs bag``: the node's recorded answers, exported.
* :mod:`wfs_ros.apps.playback.provenance` - what a recording was made with.
"""
