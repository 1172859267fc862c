"""SIGINT / SIGTERM end ``wfs_node`` through its own loop: :func:`wfs_ros.ros.node.spin`
returns while the ROS context is still valid (the signal only asks it to stop), then ``main``
shuts the node and the context down on its thread and exits 0.  (rclpy's signal handler
would shut the context down from its own thread while the loop is inside rcl.)"""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from tests.helpers import domain_ids
from tests.helpers.processes import process_env

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config" / "wfs.yaml"
(DOMAIN,) = domain_ids(1, 86, "WFS_TEST_SIGNAL_DOMAIN_ID")

pytest.importorskip("rclpy")
pytestmark = pytest.mark.dds

PROBE = textwrap.dedent(
    """
    import json, os, signal, sys, threading
    import wfs_ros.ros.node as wfs_node
    signum, config = int(sys.argv[1]), sys.argv[2]
    seen = {}
    inner = wfs_node.spin
    def spin(executor, *args, **kw):
        seen["spinning"] = True
        threading.Timer(0.3, os.kill, (os.getpid(), signum)).start()
        inner(executor, *args, **kw)
        seen["context_ok_after_spin"] = executor.context.ok()
    wfs_node.spin = spin
    rc = wfs_node.main(["wfs_node", "--ros-args", "--params-file", config])
    seen["rc"] = rc
    print(json.dumps(seen))
    """
)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_the_loop_before_the_context_shuts_down(signum):
    p = subprocess.run(
        [sys.executable, "-c", PROBE, str(int(signum)), str(CONFIG)],
        env=process_env(DOMAIN),
        capture_output=True,
        text=True,
        timeout=120,
        cwd=str(REPO),
    )
    assert p.returncode == 0, p.stderr[-3000:]
    last = p.stdout.strip().splitlines()[-1]
    assert last == '{"spinning": true, "context_ok_after_spin": true, "rc": 0}', (p.stdout[-2000:], p.stderr[-2000:])
    assert "Traceback" not in p.stderr, p.stderr[-3000:]
