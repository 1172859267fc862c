"""wfs_ros: glenohumeral-constrained upper-limb Wrench Feasible Set for ROS 2."""

__version__ = "0.1.0"
