"""The README's pip-only colcon workspace, run as written: colcon from the venv (PyPI
colcon-common-extensions) builds wfs_msgs and wfs_ros in a temporary workspace, ``install/setup.bash``
puts the installed packages first, and the installed ``wfs_node`` answers one JointState over DDS.

The block's lines run once, in order: the build (with the lines before it) in one shell, then the
environment lines and ``source install/setup.bash`` again in the node's shell (not the build).
Before the node starts, the installed numba kernels get the clone's compiled cache
(``__pycache__/*.nbi, *.nbc``; colcon keeps the sources' times, so numba's own source check
decides whether an entry applies): the node then starts in seconds instead of compiling its
kernels for 30-50 s, which every first start of a fresh install does and which this test does
not need to prove.  Without a cache in the clone the node compiles, and the test still passes.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import domain_ids

pytestmark = [pytest.mark.dds, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
(DOMAIN,) = domain_ids(1, 86, "WFS_TEST_COLCON_DOMAIN_ID")
MARKER = "<!-- tests/ros/test_colcon.py runs this block"
BUILD_TIMEOUT = 900.0
ANSWER_TIMEOUT = 240.0  # a fresh install compiles its numba kernels at the first cycle

pytest.importorskip("rclpy")
try:
    import wfs_msgs.msg  # noqa: F401 - only checks that the messages are built
except ModuleNotFoundError:
    pytest.skip(f"wfs_msgs not built: run scripts/build_msgs.sh {sys.prefix}", allow_module_level=True)
if shutil.which("colcon", path=str(Path(sys.executable).parent)) is None:
    pytest.skip("colcon is not installed in this venv (pip install -r requirements.txt)", allow_module_level=True)

from wfs_ros.ros.spinning import SpinningNode, wait_until


def readme_block() -> list[str]:
    """The bash block that follows the marker in README.md, as lines (continuations joined)."""
    text = (REPO / "README.md").read_text()
    i = text.index(MARKER)
    m = re.search(r"```bash\n(.*?)\n```", text[i:], re.S)
    assert m, "no ```bash block after the colcon marker in README.md"
    return [ln for ln in m.group(1).replace("\\\n", " ").splitlines() if ln.strip() and not ln.startswith("#")]


def _env(ws: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("COLCON_", "AMENT_", "PYTHONPATH"))}
    env.update(REPO=str(REPO), WS=str(ws), ROS_DOMAIN_ID=str(DOMAIN), PYTHONUNBUFFERED="1")
    return env


def _repo_status() -> str:
    return subprocess.run(
        ["git", "status", "--porcelain", "--untracked-files=all"], cwd=REPO, capture_output=True, text=True
    ).stdout


def seed_numba_cache(prefix: Path) -> int:
    """Copy the clone's numba cache files of wfs_ros into the installed package under ``prefix``
    (times kept); returns how many."""
    pkgs = list(prefix.glob("lib/python*/site-packages/wfs_ros"))
    assert len(pkgs) == 1, pkgs
    n = 0
    for f in (REPO / "wfs_ros").rglob("__pycache__/*.nb[ic]"):
        dest = pkgs[0] / f.relative_to(REPO / "wfs_ros")
        if (dest.parent.parent / f.name.split(".")[0]).with_suffix(".py").is_file():
            dest.parent.mkdir(exist_ok=True)
            shutil.copy2(f, dest)
            n += 1
    return n


def test_readme_colcon_workspace_builds_and_answers(tmp_path):
    lines = readme_block()
    assert any(ln.startswith("colcon build --base-paths $REPO $REPO/msg_schemas") for ln in lines), lines
    assert lines[-1].startswith("install/wfs_ros/lib/wfs_ros/wfs_node "), lines
    ws = tmp_path / "ws"
    ws.mkdir()
    before = _repo_status()

    # build and source, then show where python imports the packages from, with the node's interpreter
    t0 = time.monotonic()
    probe = (
        'python=$(head -1 install/wfs_ros/lib/wfs_ros/wfs_node | cut -c3-); "$python" -c '
        '"import sys, wfs_ros, wfs_msgs.msg; print(sys.executable); print(wfs_ros.__file__); print(wfs_msgs.__file__)"'
    )
    script = "set -eo pipefail\n" + "\n".join(lines[:-1]) + "\n" + probe + "\n"
    p = subprocess.run(
        ["bash", "-c", script], env=_env(ws), capture_output=True, text=True, timeout=BUILD_TIMEOUT, cwd=tmp_path
    )
    build_s = time.monotonic() - t0
    assert p.returncode == 0, p.stdout[-4000:] + p.stderr[-4000:]
    assert "Summary: 2 packages finished" in p.stdout, p.stdout[-2000:]
    exe, ros_file, msgs_file = p.stdout.strip().splitlines()[-3:]
    assert Path(exe).resolve().parent == Path(sys.executable).resolve().parent  # the venv's python
    assert Path(ros_file).is_relative_to(ws / "install" / "wfs_ros")  # the installed copies, not the clone's
    assert Path(msgs_file).is_relative_to(ws / "install" / "wfs_msgs")
    assert (ws / "install" / "wfs_ros" / "share" / "wfs_ros" / "config" / "wfs.yaml").is_file()
    assert _repo_status() == before  # nothing written into the clone
    print(f"colcon build + source: {build_s:.1f} s")

    seeded = seed_numba_cache(ws / "install" / "wfs_ros")
    print(f"numba cache: {seeded} files from the clone")

    # the README's last line: the installed node, in the sourced workspace (built above)
    env_lines = [ln for ln in lines[:-1] if not ln.startswith("colcon ")]
    script = "set -eo pipefail\n" + "\n".join(env_lines) + "\nexec " + lines[-1] + " -p tol:=5.0\n"
    log_path = tmp_path / "node.log"
    with open(log_path, "w") as log:
        node = subprocess.Popen(
            ["bash", "-c", script], env=_env(ws), stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path
        )
    checker = _Checker()
    try:
        t1 = time.monotonic()
        wait_until(
            lambda: checker.pub.get_subscription_count() >= 1 and checker.sub.get_publisher_count() >= 1,
            120.0,
            "the installed node's endpoints",
            node,
        )
        stamp = time.time_ns()
        checker.send(stamp, np.radians([10, 20, 0, 70, 0, 0, 0]))
        wait_until(lambda: checker.answer(stamp) is not None, ANSWER_TIMEOUT, "its answer", node)
        a = checker.answer(stamp)
        print(f"installed node: first answer {time.monotonic() - t1:.1f} s after start")
        # OK, or a polytope cut by the node's time budget (a cold first cycle on a loaded machine)
        assert a.status in (a.STATUS_OK, a.STATUS_ITERATION_CAP), a.status_text
        assert len(a.named_capacities) == 6 and min(a.named_capacities) > 0
    finally:
        checker.close()
        if node.poll() is None:
            node.send_signal(signal.SIGINT)
            try:
                node.wait(30)
            except subprocess.TimeoutExpired:
                node.kill()
                node.wait(5)
    assert node.returncode == 0, log_path.read_text()[-3000:]


class _Checker(SpinningNode):
    def __init__(self):
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from wfs_msgs.msg import WrenchCapacity

        super().__init__("wfs_colcon_checker", DOMAIN)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.answers: dict[int, object] = {}
        self.pub = self.node.create_publisher(JointState, "/joint_states", qos)
        self.sub = self.node.create_subscription(WrenchCapacity, "/wfs_node/capacity", self._on, qos)
        self.start()

    def _on(self, m):
        with self.lock:
            self.answers[self.stamp_ns(m)] = m

    def answer(self, stamp):
        with self.lock:
            return self.answers.get(stamp)

    def send(self, stamp, q):
        from sensor_msgs.msg import JointState

        from wfs_ros.conventions import COORDINATES

        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp), 1_000_000_000)
        m.name = list(COORDINATES)
        m.position = [float(x) for x in q]
        self.pub.publish(m)
