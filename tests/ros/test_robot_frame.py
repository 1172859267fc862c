"""The node's answers in a robot's frame, and both arms at once, over real DDS (node processes).

* a fixed ``thorax_pose`` (thorax turned 90 deg about z in ``base_link``): the first (cold) answer is
  the thorax-frame polytope of the capacity core, rotated: vertices, face normals (offsets unchanged),
  hand position (transformed as a point), configured directions; named capacities unchanged;
* a streamed thorax pose (``geometry_msgs/PoseStamped``): the same, then a stale pose, a pose from the
  future and an invalid quaternion each give their named status with the reason, the node keeps
  running and every input stamp gets exactly one answer;
* a bad fixed ``thorax_pose`` stops the node at startup with the reason, and is refused at runtime;
* a left and a right node at once (``__ns`` remapping, relative input topics, ``_l`` / ``_r`` joint
  names) on the same posture: left and right capacities swap, diagnostics and frames are named
  after each node.

Waits are on matched endpoints and on answers, with timeouts.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import domain_ids
from tests.helpers.processes import process_env, stop_process

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config" / "wfs.yaml"
DOMAINS = domain_ids(4, 91, "WFS_TEST_FRAME_DOMAIN_ID")
TOL = 2.0
TIMEOUT = 60.0
S = math.sqrt(0.5)
POSE_Z90 = [1.0, 2.0, 0.5, 0.0, 0.0, S, S]  # thorax at (1, 2, 0.5) m, turned 90 deg about z
Q = np.radians([10.0, 20.0, 0.0, 70.0, 0.0, 0.0, 0.0])

rclpy = pytest.importorskip("rclpy")
try:
    from wfs_msgs.msg import WrenchCapacity  # noqa: F401 - only checks that the messages are built
except ModuleNotFoundError:
    pytest.skip(f"wfs_msgs not built: run scripts/build_msgs.sh {sys.prefix}", allow_module_level=True)

from wfs_ros.conventions import COORDINATES, NAMED_DIRECTIONS, Status
from wfs_ros.core.frames import RigidTransform
from wfs_ros.ros.spinning import SpinningNode, wait_until

pytestmark = pytest.mark.dds


def _env(domain: int) -> dict:
    return process_env(domain)


def _start(domain: int, tmp: Path, tag: str, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "wfs_ros.ros.node", "--ros-args", "--params-file", str(CONFIG)]
    # no time budget: answers are compared with the core without one
    cmd += ["-p", f"tol:={TOL}", "-p", "diagnostics_period:=0.2", "-p", "time_budget:=0.0", *extra]
    log = open(tmp / f"node_{tag}.log", "w")
    return subprocess.Popen(cmd, env=_env(domain), stdout=log, stderr=subprocess.STDOUT, cwd=str(REPO))


def _stop(proc: subprocess.Popen) -> int:
    return stop_process(proc, 20.0)


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class Client(SpinningNode):
    """Publishes joint states (and thorax poses) to the nodes of ``namespaces``, collects their answers."""

    def __init__(self, domain: int, namespaces=("",), pose_topic: str | None = None):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from wfs_msgs.msg import WrenchCapacity, WrenchFeasibleSet

        super().__init__("wfs_frame_test", domain)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.caps: dict[str, list] = {ns: [] for ns in namespaces}
        self.full: dict[str, list] = {ns: [] for ns in namespaces}
        self.subs, self.pubs = [], {}
        for ns in namespaces:
            self.subs.append(
                self.node.create_subscription(WrenchCapacity, f"{ns}/wfs_node/capacity", self._on(self.caps[ns]), qos)
            )
            self.subs.append(
                self.node.create_subscription(WrenchFeasibleSet, f"{ns}/wfs_node/wfs", self._on(self.full[ns]), qos)
            )
            self.pubs[ns] = self.node.create_publisher(JointState, f"{ns}/joint_states", qos)
        self.diags: list = []
        self.sub_diag = self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on(self.diags), 50)
        self.pose_pub = self.node.create_publisher(PoseStamped, pose_topic, qos) if pose_topic else None
        self.start()

    def _on(self, store):
        def cb(msg):
            with self.lock:
                store.append(msg)

        return cb

    def wait_matched(self, procs):
        def ready():
            subs_ok = all(s.get_publisher_count() >= 1 for s in self.subs)
            pubs_ok = all(p.get_subscription_count() >= 1 for p in self.pubs.values())
            pose_ok = self.pose_pub is None or self.pose_pub.get_subscription_count() >= 1
            return subs_ok and pubs_ok and pose_ok

        for p in procs:
            wait_until(ready, TIMEOUT, "node endpoints", p)

    def send(self, stamp_ns: int, q, ns: str = "", suffix: str = "_r"):
        from sensor_msgs.msg import JointState

        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        m.name = [c + suffix for c in COORDINATES]
        m.position = [float(x) for x in q]
        self.pubs[ns].publish(m)

    def pose(self, stamp_ns: int, pose7, frame_id: str = "base_link"):
        from geometry_msgs.msg import PoseStamped

        m = PoseStamped()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        m.header.frame_id = frame_id
        p, o = m.pose.position, m.pose.orientation
        p.x, p.y, p.z, o.x, o.y, o.z, o.w = (float(v) for v in pose7)
        self.pose_pub.publish(m)

    def answer(self, stamp_ns: int, proc, ns: str = "", full: bool = True):
        """The capacity answer (and the full one) of ``stamp_ns``, waited for."""

        def got():
            with self.lock:
                c = [a for a in self.caps[ns] if _ns(a.header.stamp) == stamp_ns]
                f = [a for a in self.full[ns] if _ns(a.header.stamp) == stamp_ns]
            return (c[0], f[0] if f else None) if c and (f or not full) else None

        wait_until(lambda: got() is not None, TIMEOUT, f"answer to {stamp_ns}", proc)
        return got()

    def until(self, status: int, stamps, q, proc, pose=None, text: str = "", tries: int = 200):
        """Send joint states (each after ``pose()``) until one is answered with ``status`` and
        ``text`` in its status text (the node may take a joint state before a pose sent just
        earlier: poses and joint states are two topics); returns that answer."""
        for _ in range(tries):
            if pose is not None:
                pose()
            s = stamps()
            self.send(s, q)
            cap, full = self.answer(s, proc)
            if cap.status == status and text in cap.status_text:
                return cap, full
        raise AssertionError(
            f"no answer with status {status} and {text!r} after {tries} joint states: {cap.status} {cap.status_text}"
        )


@pytest.fixture(scope="module")
def reference(myoarm):
    """The capacity core on the same model and options, cold: the thorax-frame truth."""
    from wfs_ros.core.problem import WFSOptions

    return myoarm, WFSOptions(tol=TOL)


def _cold(reference, q, directions, side="right"):
    from wfs_ros.core.engine import CapacityEngine
    from wfs_ros.models.mirror import for_side

    model, opts = reference
    return CapacityEngine(for_side(model, side), opts, directions=directions, warm=False).compute(q)


def _check_rotated(cap, full, ref, T: RigidTransform, directions_base):
    """An answer in base_link equals the thorax-frame result ``ref`` turned by ``T``: the exact
    capacities of the compact answer, the polytope of the full one (its stamp's, final)."""
    assert cap.header.frame_id == "base_link" and full.header.frame_id == "base_link"
    assert cap.status == Status.OK.code and cap.capacities_exact, cap.status_text
    assert full.status == Status.OK.code, full.status_text  # one input at a time: nothing cuts it
    res = ref.result
    V = np.array(full.vertices).reshape(-1, 3)
    P = np.array(full.face_planes).reshape(-1, 4)
    assert not full.warm_start and len(V) == len(res.vertices)  # first computed cycle: cold, deterministic
    np.testing.assert_allclose(V, T.rotate(res.vertices), atol=1e-6)
    np.testing.assert_allclose(P[:, :3], T.rotate(res.normals), atol=1e-9)
    np.testing.assert_allclose(P[:, 3], res.offsets, atol=1e-6)  # free vectors: offsets unchanged
    hp = cap.hand_position
    np.testing.assert_allclose([hp.x, hp.y, hp.z], T.apply(ref.state.hand), atol=1e-9)
    np.testing.assert_allclose(np.array(cap.directions).reshape(-1, 3), directions_base, atol=1e-12)
    # exact: the LP along each base-frame direction taken into the thorax frame
    exact = [res.capacity_exact(T.R.T @ d)[0] for d in directions_base]
    np.testing.assert_allclose(cap.capacities, exact, rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(full.capacities, cap.capacities)
    np.testing.assert_allclose(cap.named_capacities, [ref.named[k] for k in NAMED_DIRECTIONS], rtol=1e-7, atol=1e-6)
    # the GH JRF of the first direction's capacity, turned
    np.testing.assert_allclose([cap.gh_jrf.x, cap.gh_jrf.y, cap.gh_jrf.z], T.rotate(ref.jrf_world), atol=1e-4)
    np.testing.assert_allclose(np.array(full.jrf_gf).reshape(-1, 3), res.jrf_gf, atol=1e-4)  # glenoid frame


def test_fixed_thorax_pose(tmp_path, reference):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from wfs_msgs.srv import MaxForce

    domain = DOMAINS[0]
    T = RigidTransform.from_pose7(POSE_Z90)
    dirs = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])  # front, up, left of the config: base frame
    proc = _start(domain, tmp_path, "fixed", "-p", "base_frame:=base_link", "-p", f"thorax_pose:={POSE_Z90}")
    cli = Client(domain)
    setp = cli.node.create_client(SetParameters, "/wfs_node/set_parameters")
    maxf = cli.node.create_client(MaxForce, "/wfs_node/max_force")
    try:
        cli.wait_matched([proc])
        wait_until(lambda: setp.service_is_ready() and maxf.service_is_ready(), TIMEOUT, "services", proc)
        stamp = cli.node.get_clock().now().nanoseconds
        cli.send(stamp, Q)
        cap, full = cli.answer(stamp, proc)
        ref = _cold(reference, Q, dirs @ T.R)
        _check_rotated(cap, full, ref, T, dirs)
        # the service: direction and vectors in base_link (base +y is the subject's front here)
        req = MaxForce.Request()
        req.direction.y = 1.0
        fut = maxf.call_async(req)
        wait_until(fut.done, TIMEOUT, "max_force", proc)
        mf = fut.result()
        assert mf.success, mf.message
        assert ref.named["front"] <= mf.force + 1e-6 <= ref.named["front"] + TOL + 1e-6
        fv = [mf.force_vector.x, mf.force_vector.y, mf.force_vector.z]
        np.testing.assert_allclose(fv, [0.0, mf.force, 0.0], atol=1e-6 * max(1.0, mf.force))
        # a bad pose at runtime is refused with the reason; the pose in use stays
        bad = Parameter(name="thorax_pose", value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY))
        bad.value.double_array_value = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5]
        fut = setp.call_async(SetParameters.Request(parameters=[bad]))
        wait_until(fut.done, TIMEOUT, "set_parameters", proc)
        (r,) = fut.result().results
        assert not r.successful and "not a unit quaternion (norm 0.5" in r.reason, r.reason
        cli.send(stamp + 1_000_000, Q)
        cap2, _ = cli.answer(stamp + 1_000_000, proc)
        assert cap2.status == Status.OK.code and cap2.header.frame_id == "base_link"
        hp = cap2.hand_position
        np.testing.assert_allclose([hp.x, hp.y, hp.z], T.apply(_cold(reference, Q, dirs).state.hand), atol=1e-9)
    finally:
        rc = _stop(proc)
        cli.close()
    assert rc == 0, (tmp_path / "node_fixed.log").read_text()


def test_bad_fixed_pose_stops_the_node_with_the_reason(tmp_path):
    proc = _start(
        DOMAINS[1],
        tmp_path,
        "bad",
        "-p",
        "base_frame:=base_link",
        "-p",
        "thorax_pose:=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
    )
    assert proc.wait(TIMEOUT) == 2
    log = (tmp_path / "node_bad.log").read_text()
    assert "wfs_node: error:" in log and "thorax_pose" in log and "not a unit quaternion (norm 0" in log, log


def test_streamed_thorax_pose_stale_future_invalid(tmp_path, reference):
    domain = DOMAINS[2]
    T = RigidTransform.from_pose7(POSE_Z90)
    dirs = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    proc = _start(
        domain,
        tmp_path,
        "stream",
        *("-p", "base_frame:=base_link", "-p", "thorax_pose_topic:=/mocap/thorax", "-p", "pose_timeout:=0.5"),
    )
    cli = Client(domain, pose_topic="/mocap/thorax")
    t0 = cli.node.get_clock().now().nanoseconds
    sent: list[int] = [t0]

    def next_stamp():
        sent.append(sent[-1] + 1_000_000)
        return sent[-1]

    try:
        cli.wait_matched([proc])
        # no pose yet: stale, not computed, with the reason
        cli.send(t0, Q)
        cap, full = cli.answer(t0, proc)
        assert cap.status == Status.POSE_STALE.code and "no thorax pose on /mocap/thorax" in cap.status_text
        assert cap.header.frame_id == "base_link" and len(cap.face_planes) == 0 and math.isnan(cap.capacities[0])
        # a pose at t0: the first computed answer is the rotated thorax-frame result
        cap, full = cli.until(Status.OK.code, next_stamp, Q, proc, pose=lambda: cli.pose(t0, POSE_Z90))
        _check_rotated(cap, full, _cold(reference, Q, dirs @ T.R), T, dirs)
        # the same pose 0.8 s later is stale: named status, reason with the age
        sent.append(t0 + 800_000_000)
        cli.send(sent[-1], Q)
        cap, _ = cli.answer(sent[-1], proc)
        assert cap.status == Status.POSE_STALE.code, cap.status_text
        assert "0.800 s older than it (pose_timeout 0.5 s)" in cap.status_text
        # a pose from the future (stamped after the joint states) is not used for them, and said
        cli.until(
            Status.POSE_STALE.code,
            next_stamp,
            Q,
            proc,
            pose=lambda: cli.pose(t0 + 10 * 10**9, POSE_Z90),
            text="1 pose(s) stamped after the joint state",
        )
        # an invalid quaternion before the next joint states: invalid, with the reason (never the
        # older valid pose instead)
        t1 = sent[-1] + 1_000_000
        cap, _ = cli.until(Status.POSE_INVALID.code, next_stamp, Q, proc, pose=lambda: cli.pose(t1, [0.0] * 6 + [2.0]))
        assert "invalid thorax pose: quaternion" in cap.status_text and "norm 2" in cap.status_text
        # a valid pose again: computed again, in base_link
        t2 = sent[-1] + 1_000_000
        cap, full = cli.until(Status.OK.code, next_stamp, Q, proc, pose=lambda: cli.pose(t2, POSE_Z90))
        hp = cap.hand_position
        np.testing.assert_allclose([hp.x, hp.y, hp.z], T.apply(_cold(reference, Q, dirs).state.hand), atol=1e-9)
        assert proc.poll() is None
        # exactly one answer per input stamp
        wait_until(lambda: len(cli.caps[""]) >= len(sent), TIMEOUT, "every answer", proc)
        with cli.lock:
            got = sorted(_ns(a.header.stamp) for a in cli.caps[""])
        assert got == sorted(sent)
    finally:
        rc = _stop(proc)
        cli.close()
    assert rc == 0, (tmp_path / "node_stream.log").read_text()


def test_left_and_right_nodes_at_once(tmp_path, reference):
    domain = DOMAINS[3]
    right = _start(domain, tmp_path, "right", "-r", "__ns:=/right")
    left = _start(domain, tmp_path, "left", "-r", "__ns:=/left", "-p", "side:=left")
    cli = Client(domain, namespaces=("/right", "/left"))
    try:
        cli.wait_matched([right, left])
        stamp = cli.node.get_clock().now().nanoseconds
        cli.send(stamp, Q, "/right", "_r")
        cli.send(stamp, Q, "/left", "_l")
        r, rf = cli.answer(stamp, right, "/right")
        lc, lf = cli.answer(stamp, left, "/left")
        assert r.status == Status.OK.code and lc.status == Status.OK.code, (r.status_text, lc.status_text)
        assert r.header.frame_id == "right/wfs_node/thorax" and lc.header.frame_id == "left/wfs_node/thorax"
        names = list(NAMED_DIRECTIONS)
        swap = {"left": "right", "right": "left"}
        for k, name in enumerate(names):
            mirrored = lc.named_capacities[names.index(swap.get(name, name))]
            assert mirrored == pytest.approx(r.named_capacities[k], rel=0.01, abs=TOL), name
        # the left polytope is the mirror of the right one within the tolerance (both cold)
        Vl = np.array(lf.vertices).reshape(-1, 3) * [1.0, -1.0, 1.0]
        P = np.array(rf.face_planes).reshape(-1, 4)  # the right polytope of this stamp
        assert len(P) and np.max(Vl @ P[:, :3].T - P[:, 3]) <= TOL + 1e-6
        hr, hl = r.hand_position, lc.hand_position
        assert hr.y < 0 < hl.y and hl.x == pytest.approx(hr.x) and hl.z == pytest.approx(hr.z)
        # right-arm joint names do not drive the left node
        cli.send(stamp + 1_000_000, Q, "/left", "_r")
        bad, _ = cli.answer(stamp + 1_000_000, left, "/left", full=False)
        assert bad.status == Status.INPUT_REJECTED.code and "missing coordinate" in bad.status_text

        def diag_names():
            with cli.lock:
                return {st.name for arr in cli.diags for st in arr.status}

        want = {"/right/wfs_node: wrench feasible set (right arm)", "/left/wfs_node: wrench feasible set (left arm)"}
        wait_until(lambda: want <= diag_names(), TIMEOUT, "both nodes' diagnostics", left)
    finally:
        rcs = [_stop(right), _stop(left)]
        cli.close()
    assert rcs == [0, 0], (tmp_path / "node_left.log").read_text()
