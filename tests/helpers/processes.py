"""Node and program processes of the DDS tests: their environment and a clean stop."""

from __future__ import annotations

import os
import signal
import subprocess
from collections.abc import Mapping
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def process_env(domain: int, base: Mapping[str, str] | None = None, discovery: str | None = None) -> dict:
    """``base`` (default: this process's environment, whose discovery range and loopback profile
    the conftest set: UDPv4 on 127.0.0.1, no shared memory) with ``ROS_DOMAIN_ID=domain``,
    unbuffered output, the repository first on PYTHONPATH and, unless ``discovery`` is None,
    ``ROS_AUTOMATIC_DISCOVERY_RANGE=discovery``."""
    env = dict(os.environ if base is None else base)
    env.update(ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    if discovery is not None:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def stop_process(proc: subprocess.Popen, timeout: float = 20.0) -> int:
    """SIGINT, then up to ``timeout`` s for a clean exit (its exit code), else SIGKILL (-9)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
            return -9
    return proc.returncode


#: ``python -c`` text of an ordinary rclpy process: a node "ordinary" with the environment's DDS
#: settings; prints "up" once it exists, leaves cleanly on SIGINT (or after 60 s)
ORDINARY_NODE_SCRIPT = """
import rclpy, time
rclpy.init()
n = rclpy.create_node("ordinary")
try:
    print("up", flush=True)
    time.sleep(60)
except KeyboardInterrupt:
    pass
n.destroy_node()
rclpy.try_shutdown()
"""
