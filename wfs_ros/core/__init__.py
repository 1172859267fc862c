"""Pure capacity core: numpy/scipy/numba and the LP backends only (no rclpy, no rerun)."""
