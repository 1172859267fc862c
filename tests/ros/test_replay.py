"""Playing the same bag twice through the node: the second pass (recorded stamps, all answered
already) gets no answers but one clear warning in the node log and a WARN in /diagnostics, both
with the ``--restamp`` hint; played with ``--restamp`` it is answered again.

Node process and player processes over loopback DDS in their own domain; this process checks.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.helpers import domain_ids
from wfs_ros.apps.playback.trajectory import paper_postures_trajectory, samples_as_records
from wfs_ros.bags.bag import write_joint_states

pytestmark = pytest.mark.dds

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config" / "wfs.yaml"
(DOMAIN,) = domain_ids(1, 85, "WFS_TEST_REPLAY_DOMAIN_ID")
TIMEOUT = 60.0
N = 40

pytest.importorskip("rclpy")
try:
    import wfs_msgs.msg  # noqa: F401 - only checks that the messages are built
except ModuleNotFoundError:
    pytest.skip(f"wfs_msgs not built: run scripts/build_msgs.sh {sys.prefix}", allow_module_level=True)

from wfs_ros.ros.spinning import SpinningNode, wait_until


def _env() -> dict:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(DOMAIN), PYTHONUNBUFFERED="1")  # the session's loopback profile
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


class Watcher(SpinningNode):
    def __init__(self):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from wfs_msgs.msg import WrenchCapacity

        super().__init__("wfs_replay_checker", DOMAIN)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        self.answers: list = []
        self.diags: list = []
        self.sub = self.node.create_subscription(WrenchCapacity, "/wfs_node/capacity", self._on, qos)
        self.sub_diag = self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 100)
        self.start()

    def _on(self, m):
        with self.lock:
            self.answers.append(self.stamp_ns(m))

    def _on_diag(self, m):
        with self.lock:
            for st in m.status:
                if st.name.startswith("/wfs_node:"):
                    self.diags.append((st.level, st.message, {kv.key: kv.value for kv in st.values}))

    def latest_diag(self):
        with self.lock:
            return self.diags[-1] if self.diags else None


def _play(bag: Path, *extra: str) -> None:
    cmd = [sys.executable, "-m", "wfs_ros.apps.playback.player", str(bag), "--rate", "2", "--json"]
    cmd += ["--wait-subscribers", "1", *extra]
    p = subprocess.run(cmd, env=_env(), cwd=str(REPO), capture_output=True, text=True, timeout=TIMEOUT)
    assert p.returncode == 0, p.stderr
    assert '"acked": true' in p.stdout, p.stdout


def test_second_pass_warns_once_and_restamp_is_answered(tmp_path):
    t, q, qd = paper_postures_trajectory()
    recs = samples_as_records(t[:N], q[:N], qd[:N], time.time_ns() - 60 * 10**9)
    bag = tmp_path / "short"
    write_joint_states(bag, recs)
    stamps = {r.stamp_ns for r in recs}

    log_path = tmp_path / "node.log"
    cmd = [sys.executable, "-m", "wfs_ros.ros.node", "--ros-args", "--params-file", str(CONFIG)]
    cmd += ["-p", "tol:=5.0", "-p", "diagnostics_period:=0.3", "-p", "time_budget:=0.0"]
    with open(log_path, "w") as log:
        node = subprocess.Popen(cmd, env=_env(), stdout=log, stderr=subprocess.STDOUT, cwd=str(REPO))
    w = Watcher()
    try:
        wait_until(lambda: w.sub.get_publisher_count() >= 1, TIMEOUT, "the node", node)

        def counts():
            d = w.latest_diag()
            return (int(d[2]["received"]), int(d[2]["answered"]), int(d[2]["not_answered"])) if d else None

        # first pass: every stamp answered once
        _play(bag)
        wait_until(lambda: set(w.answers) >= stamps, TIMEOUT, "answers to the first pass", node)
        # second pass, the same recorded stamps: none answered, all counted as duplicates
        _play(bag)
        wait_until(lambda: counts() == (2 * N, N, N), TIMEOUT, "the node to count the second pass", node)
        assert len(w.answers) == N and set(w.answers) == stamps
        from diagnostic_msgs.msg import DiagnosticStatus

        warn = [d for d in list(w.diags) if d[0] == DiagnosticStatus.WARN and "--restamp" in d[1]]
        assert warn, w.diags[-3:]
        # the reports of the pass add up to every input of it
        new = [int(re.search(r"; (\d+) new input\(s\) not answered", d[1]).group(1)) for d in warn]
        assert sum(new) == N
        assert int(warn[-1][2]["count_duplicate_not_answered"]) == N
        # the node's log: one warning for the whole pass, naming the way out
        text = log_path.read_text()
        hits = [ln for ln in text.splitlines() if "already answered" in ln]
        assert len(hits) == 1, hits
        assert "WARN" in hits[0] and "wfs_play --restamp" in hits[0]
        # third pass, restamped: answered again (new stamps)
        _play(bag, "--restamp")
        wait_until(lambda: len(set(w.answers) - stamps) >= N, TIMEOUT, "answers to the restamped pass", node)
        assert len(w.answers) == 2 * N
    finally:
        w.close()
        if node.poll() is None:
            node.send_signal(signal.SIGINT)
            try:
                node.wait(20)
            except subprocess.TimeoutExpired:
                node.kill()
                node.wait(5)
    assert node.returncode == 0, log_path.read_text()[-2000:]
