"""``wfs_managed_node`` over DDS: every lifecycle transition on one node process.

unconfigured -> configure -> inactive (no answers, diagnostics say why) -> activate -> active
(answers) -> deactivate -> inactive (inputs taken, not answered) -> activate -> cleanup is not
available from active -> deactivate -> cleanup -> unconfigured (endpoints gone) -> configure
with bad parameters -> ErrorProcessing -> unconfigured (diagnostics ERROR with the reason) ->
fixed -> configure -> activate -> shutdown -> finalized, and the process exits 0.  The
transitions go through :class:`wfs_ros.apps.lifecycle_client.LifecycleClient` (what ``wfs
lifecycle`` runs); the first state is read with the ``wfs lifecycle`` command.  The node and the
command get the loopback profile alone (no shared memory).  Transition times are printed
(``-s``), not asserted (scripts/benchmarks/bench_lifecycle.py).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import domain_ids
from tests.helpers.processes import process_env, stop_process

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config" / "wfs.yaml"
(DOMAIN,) = domain_ids(1, 95, "WFS_TEST_MANAGED_DOMAIN_ID")
TIMEOUT = 60.0
CONFIGURE_TIMEOUT = 300.0  # a first configure on a fresh checkout compiles the kernels (minutes under load)

pytest.importorskip("rclpy")
pytest.importorskip("lifecycle_msgs")
try:
    from wfs_msgs.msg import WrenchCapacity  # noqa: F401 - only checks that the messages are built
except ModuleNotFoundError:
    pytest.skip(f"wfs_msgs not built: run scripts/build_msgs.sh {sys.prefix}", allow_module_level=True)

from wfs_ros.conventions import COORDINATES
from wfs_ros.ros.spinning import SpinningNode, wait_until

pytestmark = pytest.mark.dds


class Checker(SpinningNode):
    """Joint states in; ~/capacity and /diagnostics out; the node's parameter service."""

    def __init__(self, domain: int):
        from diagnostic_msgs.msg import DiagnosticArray
        from rcl_interfaces.srv import SetParameters
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from wfs_msgs.msg import WrenchCapacity

        super().__init__("wfs_test_lifecycle_checker", domain)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.capacities: list = []
        self.diags: list = []
        self.sub_cap = self.node.create_subscription(WrenchCapacity, "/wfs_node/capacity", self._on_cap, qos)
        self.sub_diag = self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.pub = self.node.create_publisher(JointState, "/joint_states", qos)
        self.set_params = self.node.create_client(SetParameters, "/wfs_node/set_parameters")
        self.k = 0
        self.start()

    def _on_cap(self, msg):
        with self.lock:
            self.capacities.append(msg)

    def _on_diag(self, msg):
        with self.lock:
            self.diags.append(msg)

    def send(self) -> int:
        """One joint state (a posture inside the ranges), stamped now + k ms; returns its stamp."""
        import time

        from sensor_msgs.msg import JointState

        self.k += 1
        stamp = time.time_ns() + self.k * 1_000_000
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        m.name = list(COORDINATES)
        m.position = [0.1, 0.6, 0.0, 1.2, 0.0, 0.0, 0.0]
        self.pub.publish(m)
        return stamp

    def answered(self, stamp: int) -> bool:
        with self.lock:
            return any(self.stamp_ns(c) == stamp for c in self.capacities)

    def diag_after(self, n: int, text: str):
        """The first diagnostics status after the ``n``-th message whose text has ``text``, or None."""
        with self.lock:
            for arr in self.diags[n:]:
                for st in arr.status:
                    if st.name.startswith("/wfs_node") and text in st.message:
                        return st
        return None

    def unanswered(self) -> int:
        """The newest diagnostics' count of inputs taken unanswered (0 before any)."""
        with self.lock:
            for arr in reversed(self.diags):
                for st in arr.status:
                    for kv in st.values:
                        if kv.key == "count_inactive_not_answered":
                            return int(kv.value)
        return 0

    def set_param(self, name: str, value) -> bool:
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        fut = self.set_params.call_async(req)
        wait_until(fut.done, TIMEOUT, "set_parameters")
        return bool(fut.result().results[0].successful)


def _env(domain: int, tmp: Path) -> dict:
    """The children's environment: the loopback profile alone (UDP on 127.0.0.1, no shared memory)."""
    from wfs_ros.ros.dds import loopback_env

    return loopback_env(process_env(domain), tmp)


def _cli(domain: int, tmp: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "wfs_ros.apps.cli", "lifecycle", *args],
        env=_env(domain, tmp),
        capture_output=True,
        text=True,
        timeout=120,
        cwd=str(REPO),
    )


def test_every_transition_on_one_managed_node(tmp_path):
    from diagnostic_msgs.msg import DiagnosticStatus

    from wfs_ros.apps.lifecycle_client import LifecycleClient, LifecycleError

    log = open(tmp_path / "managed.log", "w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "wfs_ros.ros.managed", "--ros-args", "--params-file", str(CONFIG)],
        env=_env(DOMAIN, tmp_path),
        stdout=log,
        stderr=subprocess.STDOUT,
        cwd=str(REPO),
    )
    chk = Checker(DOMAIN)
    client = LifecycleClient("/wfs_node", timeout_s=CONFIGURE_TIMEOUT, domain=DOMAIN)
    times: dict[str, list[float]] = {}

    def go(target: str, expect_ok: bool, expect_state: str) -> None:
        ok, state, dt = client.set(target)
        times.setdefault(target, []).append(dt)
        assert (ok, state) == (expect_ok, expect_state), (target, (tmp_path / "managed.log").read_text()[-3000:])

    unanswered = [0]

    def answers(expect: bool) -> None:
        """A joint state gets its answer (expect), or none: the diagnostics count it as taken unanswered."""
        stamp = chk.send()
        if expect:
            wait_until(lambda: chk.answered(stamp), TIMEOUT, f"answer to {stamp}", proc)
        else:
            unanswered[0] += 1
            wait_until(lambda: chk.unanswered() >= unanswered[0], TIMEOUT, "the input counted unanswered", proc)
            assert not chk.answered(stamp)

    try:
        wait_until(lambda: chk.set_params.service_is_ready(), TIMEOUT, "the node's services", proc)
        cli = _cli(DOMAIN, tmp_path, "get", "/wfs_node")
        assert (cli.returncode, cli.stdout.strip()) == (0, "unconfigured"), cli.stderr[-2000:]
        n = len(chk.diags)
        wait_until(lambda: chk.diag_after(n, "unconfigured: inputs are not answered") is not None, TIMEOUT, "diag")

        go("configure", True, "inactive")
        wait_until(lambda: chk.sub_cap.get_publisher_count() == 1 and chk.pub.get_subscription_count() >= 1, TIMEOUT)
        answers(False)
        st = chk.diag_after(0, "inactive: inputs are not answered")
        assert st is not None and st.level == DiagnosticStatus.WARN

        go("activate", True, "active")
        answers(True)
        go("deactivate", True, "inactive")
        answers(False)
        go("active", True, "active")  # a goal state's label works as well
        answers(True)
        with pytest.raises(LifecycleError, match="no transition 'cleanup' from state 'active'"):
            client.set("cleanup")
        go("deactivate", True, "inactive")
        go("cleanup", True, "unconfigured")
        wait_until(lambda: chk.sub_cap.get_publisher_count() == 0, TIMEOUT, "~/capacity destroyed at cleanup", proc)

        # a configuration the build refuses (each value in range, the whole not): ErrorProcessing
        assert chk.set_param("output_directions", [1.0, 0.0, 0.0, 1.0])
        n = len(chk.diags)
        go("configure", False, "unconfigured")
        wait_until(lambda: chk.diag_after(n, "last transition failed") is not None, TIMEOUT, "error diagnostics")
        st = chk.diag_after(n, "last transition failed")
        assert st.level == DiagnosticStatus.ERROR and "output_directions needs 3 numbers" in st.message, st.message
        assert chk.sub_cap.get_publisher_count() == 0  # released
        assert chk.set_param("output_directions", [1.0, 0.0, 0.0])
        go("configure", True, "inactive")
        go("activate", True, "active")
        answers(True)
        go("shutdown", True, "finalized")
        assert proc.wait(TIMEOUT) == 0, (tmp_path / "managed.log").read_text()[-3000:]
        text = (tmp_path / "managed.log").read_text()
        assert "error processing: released everything, unconfigured" in text
        assert "Traceback" not in text, text[-3000:]
    finally:
        client.close()
        chk.close()
        stop_process(proc)
        log.close()
    print("transition times (s, client round trip):", {k: [round(t, 3) for t in v] for k, v in times.items()})
