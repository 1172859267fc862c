"""Human arm pose in: the seven model coordinates from measured segment orientations or 3-D keypoints.

Pure numpy on the model's kinematics (no rclpy); the live node is :mod:`wfs_ros.ros.arm_pose`.
"""
