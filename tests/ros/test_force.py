"""The measured hand force over DDS: node process <- joint states and a simulated F/T sensor (this process).

* a small force along front: ``utilization`` = |F| / the answer's front capacity within 1 %, a
  positive margin, and the GH load / activation of the minimum-effort tensions equal to what the
  capacity core gives for that posture and force (whose tensions reproduce F and meet every
  bound and GH row: checked here too);
* twice the capacity: utilization >= 1.9, a negative margin, NaN tension fields and the reason;
* no wrench, a NaN wrench, a wrench from the future, an unknown frame_id: NaN fields and the
  reason; the status codes are the capacity's;
* with a robot base frame (thorax turned 90 deg about z in it), a wrench in the base frame and one
  in the thorax frame give the same analysis, ``applied_force`` in the base frame.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import domain_ids
from tests.helpers.processes import process_env, stop_process

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config" / "wfs.yaml"
DOMAIN, BASE_DOMAIN = domain_ids(2, 87, "WFS_TEST_FORCE_DOMAIN_ID")
TOL = 2.0
TIMEOUT = 60.0
WRENCH_TOPIC = "/ft_sensor/wrench"
FRAME = "wfs_node/thorax"

rclpy = pytest.importorskip("rclpy")
try:
    from wfs_msgs.msg import WrenchCapacity  # noqa: F401 - only checks that the messages are built
except ModuleNotFoundError:
    pytest.skip(f"wfs_msgs not built: run scripts/build_msgs.sh {sys.prefix}", allow_module_level=True)

from wfs_ros.capacity import capacity_along
from wfs_ros.conventions import COORDINATES, NAMED_DIRECTIONS, PAPER_POSTURES_DEG, Status
from wfs_ros.ros.spinning import SpinningNode, wait_until

pytestmark = pytest.mark.dds

Q = np.radians(PAPER_POSTURES_DEG[next(iter(PAPER_POSTURES_DEG))])
FRONT = np.asarray(NAMED_DIRECTIONS["front"], float)
FIELDS = ("utilization", "force_margin", "gh_ellipse_measure_at_force", "gh_compression_at_force", "max_activation")


def _env(domain: int = DOMAIN) -> dict:
    return process_env(domain)


def start_node(log_path: Path, *extra: str, domain: int = DOMAIN) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "wfs_ros.ros.node", "--ros-args", "--params-file", str(CONFIG)]
    cmd += ["-p", f"tol:={TOL}", "-p", f"hand_wrench_topic:={WRENCH_TOPIC}", *extra]
    out = open(log_path, "w")
    return subprocess.Popen(cmd, env=_env(domain), stdout=out, stderr=subprocess.STDOUT, cwd=str(REPO))


def stop(proc: subprocess.Popen) -> int:
    return stop_process(proc, 20.0)


def stamp_of(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class Sensor(SpinningNode):
    """Joint states and a simulated F/T sensor in; the node's answers out."""

    def __init__(self, domain: int):
        from geometry_msgs.msg import WrenchStamped
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from wfs_msgs.msg import WrenchCapacity

        super().__init__("wfs_test_ft_sensor", domain)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.answers: dict[int, object] = {}
        self.sub = self.node.create_subscription(WrenchCapacity, "/wfs_node/capacity", self._on, qos)
        self.pub_js = self.node.create_publisher(JointState, "/joint_states", qos)
        self.pub_ft = self.node.create_publisher(WrenchStamped, WRENCH_TOPIC, qos)
        self.stamp = time.time_ns() - 10 * 1_000_000_000
        self.start()

    def _on(self, msg):
        with self.lock:
            self.answers[stamp_of(msg)] = msg

    def matched(self) -> bool:
        return (
            self.sub.get_publisher_count() >= 1
            and self.pub_js.get_subscription_count() >= 1
            and self.pub_ft.get_subscription_count() >= 1
        )

    def wrench(self, stamp_ns: int, force, frame: str = FRAME) -> None:
        from geometry_msgs.msg import WrenchStamped

        w = WrenchStamped()
        w.header.stamp.sec, w.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        w.header.frame_id = frame
        w.wrench.force.x, w.wrench.force.y, w.wrench.force.z = (float(v) for v in force)
        self.pub_ft.publish(w)

    def joint_state(self, stamp_ns: int) -> None:
        from sensor_msgs.msg import JointState

        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        m.name = list(COORDINATES)
        m.position = [float(x) for x in Q]
        self.pub_js.publish(m)

    def ask(self, proc, force=None, frame: str = FRAME, stamp_ns: int | None = None, tries: int = 5):
        """A wrench (unless None) and a joint state with one stamp; the answer to it.  The two topics
        are not ordered with respect to each other: an answer that found no wrench yet is asked again."""
        for k in range(tries):
            self.stamp += 10_000_000
            s = self.stamp if stamp_ns is None else stamp_ns + k * 10_000_000
            if force is not None:
                self.wrench(s, force, frame)
            self.joint_state(s)
            wait_until(lambda s=s: s in self.answers, TIMEOUT, f"answer to {s}", proc)
            a = self.answers[s]
            if force is None or "no hand wrench" not in a.force_status_text:
                return a
        return a


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("force")
    log = tmp / "node.log"
    proc = start_node(log)
    chk = Sensor(DOMAIN)
    try:
        wait_until(chk.matched, TIMEOUT, "node endpoints", proc)
        yield chk, proc
    finally:
        rc = stop(proc)
        chk.close()
        assert rc == 0, log.read_text()


@pytest.fixture(scope="module")
def reference(myoarm):
    """The capacity core on the same posture and options (cold)."""
    from wfs_ros.core.engine import CapacityEngine
    from wfs_ros.core.problem import WFSOptions

    return CapacityEngine(myoarm, WFSOptions(tol=TOL), warm=False).compute(Q)


def _nan_force_fields(a) -> bool:
    return all(math.isnan(getattr(a, f)) for f in FIELDS) and all(
        math.isnan(v) for v in (*a.applied_force, *a.gh_jrf_at_force)
    )


def test_no_wrench_gives_nan_and_the_reason(session):
    chk, proc = session
    a = chk.ask(proc, None)
    assert a.status in (Status.OK.code, Status.ITERATION_CAP.code), a.status_text
    assert _nan_force_fields(a)
    assert f"no hand wrench received on {WRENCH_TOPIC}" in a.force_status_text, a.force_status_text


def test_small_force_along_front(session, reference):
    from wfs_ros.core.force_analysis import ForceAnalyzer

    chk, proc = session
    first = chk.ask(proc, None)
    cap = first.named_capacities[list(first.named_directions).index("front")]
    F = 0.1 * cap * FRONT
    a = chk.ask(proc, F)
    assert a.status in (Status.OK.code, Status.ITERATION_CAP.code), a.status_text
    assert a.force_status_text == "ok", a.force_status_text
    front = a.named_capacities[list(a.named_directions).index("front")]
    assert a.utilization == pytest.approx(np.linalg.norm(F) / front, rel=0.01)
    assert np.allclose(a.applied_force, F)
    assert a.force_margin > 0.0
    assert 0.0 < a.max_activation <= 1.0
    assert a.gh_compression_at_force > 0.0
    assert 0.0 <= a.gh_ellipse_measure_at_force <= 1.0 + 1e-6  # disloc+comp holds for the tensions
    # the same as the core's minimum-effort tensions for this posture and force
    res = reference.result
    fa = ForceAnalyzer().analyse(res, F)
    assert fa.ok, fa.text
    lp, t = res.lp, fa.tensions
    scale = float(np.max(lp.ub))
    assert np.linalg.norm(lp.force(t) - F) < 1e-3
    assert np.all(t >= lp.lb - 1e-9 * scale) and np.all(t <= lp.ub + 1e-9 * scale)
    assert np.max(np.abs(lp.A_eq @ t - lp.b_eq)) < 1e-6 * scale
    assert np.max(lp.G @ t - lp.h) < 1e-6 * scale
    assert np.allclose(a.gh_jrf_at_force, fa.gh_jrf_gf, rtol=1e-3, atol=1e-2)
    assert a.max_activation == pytest.approx(fa.max_activation, rel=1e-3, abs=1e-6)
    assert a.gh_ellipse_measure_at_force == pytest.approx(fa.gh_ellipse_measure, rel=1e-3, abs=1e-6)


def test_twice_the_capacity(session):
    chk, proc = session
    first = chk.ask(proc, None)
    cap = first.named_capacities[list(first.named_directions).index("front")]
    a = chk.ask(proc, 2.0 * cap * FRONT)
    assert a.status in (Status.OK.code, Status.ITERATION_CAP.code), a.status_text
    assert a.utilization >= 1.9
    assert a.force_margin < 0.0
    assert np.allclose(a.applied_force, 2.0 * cap * FRONT)
    for v in (a.gh_ellipse_measure_at_force, a.gh_compression_at_force, a.max_activation, *a.gh_jrf_at_force):
        assert math.isnan(v)
    assert a.force_status_text.startswith("outside"), a.force_status_text


@pytest.mark.parametrize(
    "force, frame, stamp_offset_s, reason",
    [
        ((math.nan, 0.0, 0.0), FRAME, 0.0, "not finite"),
        ((math.inf, 1.0, 0.0), FRAME, 0.0, "not finite"),
        ((5.0, 0.0, 0.0), "ft_sensor_link", 0.0, "frame_id 'ft_sensor_link' is not a known frame"),
        ((5.0, 0.0, 0.0), FRAME, 30.0, "from the future"),
    ],
)
def test_bad_wrenches_give_nan_and_the_reason(session, force, frame, stamp_offset_s, reason):
    chk, proc = session
    stamp = time.time_ns() + int(stamp_offset_s * 1e9) if stamp_offset_s else None
    a = chk.ask(proc, force, frame, stamp_ns=stamp)
    assert a.status in (Status.OK.code, Status.ITERATION_CAP.code), a.status_text
    assert _nan_force_fields(a), a.force_status_text
    assert reason in a.force_status_text, a.force_status_text
    assert proc.poll() is None
    if stamp_offset_s:  # the future joint state re-bases the gate; later stamps are accepted again
        chk.stamp = time.time_ns()


BASE = "base_link"
RZ = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # the thorax turned 90 deg about z


@pytest.fixture(scope="module")
def base_session(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("force_base")
    log = tmp / "node.log"
    h = math.sqrt(0.5)
    pose = f"[0.1,0.2,0.3,0.0,0.0,{h!r},{h!r}]"
    proc = start_node(log, "-p", f"base_frame:={BASE}", "-p", f"thorax_pose:={pose}", domain=BASE_DOMAIN)
    chk = Sensor(BASE_DOMAIN)
    try:
        wait_until(chk.matched, TIMEOUT, "node endpoints", proc)
        yield chk, proc
    finally:
        rc = stop(proc)
        chk.close()
        assert rc == 0, log.read_text()


def test_wrench_in_the_base_frame(session, base_session):
    thorax_chk, thorax_proc = session
    chk, proc = base_session
    first = thorax_chk.ask(thorax_proc, None)
    cap = first.named_capacities[list(first.named_directions).index("front")]
    F = 0.2 * cap * FRONT  # thorax frame
    ref = thorax_chk.ask(thorax_proc, F)
    assert ref.force_status_text == "ok", ref.force_status_text
    for force, frame in ((RZ @ F, BASE), (F, FRAME)):
        a = chk.ask(proc, force, frame)
        assert a.header.frame_id == BASE
        assert a.force_status_text == "ok", a.force_status_text
        assert np.allclose(a.applied_force, RZ @ F, atol=1e-9)  # in the output (base) frame
        # against the answer's own polytope (in the base frame): the two nodes' polytopes agree
        # only to their ICHM tolerance
        assert a.utilization == pytest.approx(np.linalg.norm(F) / capacity_along(a, RZ @ F), rel=1e-6)
        assert a.force_margin > 0.0
        # the minimum-effort tensions do not depend on the polytope: the thorax node's values
        assert a.max_activation == pytest.approx(ref.max_activation, rel=1e-3)
        assert np.allclose(a.gh_jrf_at_force, ref.gh_jrf_at_force, rtol=1e-3, atol=1e-2)  # glenoid frame
    a = chk.ask(proc, RZ @ F, "camera")
    assert _nan_force_fields(a)
    assert f"frame_id 'camera' is not a known frame ('{FRAME}', '{BASE}')" in a.force_status_text
