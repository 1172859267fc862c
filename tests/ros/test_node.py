"""wfs_node end to end: player process -> node process -> checking subscriber (this process).

* every input stamp of a short bag gets exactly one answer with that stamp on ``~/capacity`` and
  on ``~/wfs``, and the computed answers equal what the capacity core computes for that posture;
* bad messages (NaN, wrong names, wrong lengths, zero / duplicate / out-of-order stamps,
  out-of-range angles) get status answers, and the node survives them;
* runtime parameter changes are validated (invalid ones refused with the reason);
* the MaxForce service answers at the latest posture;
* SIGINT ends the node with exit code 0 and a complete .rrd; bad startup parameters exit 2.

Each node process runs in its own ROS_DOMAIN_ID (tests.helpers.domain_ids)
with localhost-only discovery.  Waits are on matched endpoints and on answers, with timeouts.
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

# localhost discovery and the loopback DDS profile for this process and its children are set for
# the whole session by tests/conftest.py (before any participant exists)

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config" / "wfs.yaml"
DOMAINS = domain_ids(3, 73, "WFS_TEST_NODE_DOMAIN_ID")
TOL = 2.0  # N: the node's and the reference's ICHM tolerance
TIMEOUT = 60.0

rclpy = pytest.importorskip("rclpy")
try:
    from wfs_msgs.msg import WrenchFeasibleSet  # noqa: F401 - only checks that the messages are built
except ModuleNotFoundError:
    pytest.skip(f"wfs_msgs not built: run scripts/build_msgs.sh {sys.prefix}", allow_module_level=True)

from wfs_ros.conventions import COORDINATES, NAMED_DIRECTIONS


def _env(domain: int) -> dict:
    return process_env(domain)


def _start_node(domain: int, tmp: Path, *extra: str) -> subprocess.Popen:
    cmd = [
        sys.executable,
        "-m",
        "wfs_ros.ros.node",
        "--ros-args",
        "--params-file",
        str(CONFIG),
        "-p",
        f"tol:={TOL}",
        "-p",
        "time_budget:=0.0",  # answers are compared with the core without a budget
        *extra,
    ]
    log = open(tmp / f"node_{domain}.log", "w")
    return subprocess.Popen(cmd, env=_env(domain), stdout=log, stderr=subprocess.STDOUT, cwd=str(REPO))


def _stop(proc: subprocess.Popen) -> int:
    return stop_process(proc, 20.0)


from wfs_ros.ros.spinning import SpinningNode, wait_until

pytestmark = pytest.mark.dds


class Checker(SpinningNode):
    """This process's ROS side: own context (own domain), subscribers, clients, a spin thread."""

    def __init__(self, domain: int):
        from rcl_interfaces.srv import SetParameters
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from wfs_msgs.msg import WrenchCapacity, WrenchFeasibleSet
        from wfs_msgs.srv import MaxForce

        super().__init__("wfs_test_checker", domain)
        self.answers: list = []
        self.capacities: list = []
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        self.sub = self.node.create_subscription(WrenchFeasibleSet, "/wfs_node/wfs", self._on, qos)
        self.sub_cap = self.node.create_subscription(WrenchCapacity, "/wfs_node/capacity", self._on_cap, qos)
        from diagnostic_msgs.msg import DiagnosticArray

        self.diags: list = []
        self.sub_diag = self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diags.append, 10)
        self.pub = self.node.create_publisher(JointState, "/joint_states", qos)
        self.max_force = self.node.create_client(MaxForce, "/wfs_node/max_force")
        self.set_params = self.node.create_client(SetParameters, "/wfs_node/set_parameters")
        self.start()

    def _on(self, msg):
        with self.lock:
            self.answers.append(msg)

    def _on_cap(self, msg):
        with self.lock:
            self.capacities.append(msg)

    def wait(self, cond, timeout=TIMEOUT, what="condition", proc=None):
        wait_until(cond, timeout, what, proc)

    def wait_matched(self, proc):
        self.wait(
            lambda: (
                self.sub.get_publisher_count() >= 1
                and self.sub_cap.get_publisher_count() >= 1
                and self.pub.get_subscription_count() >= 1
                and self.max_force.service_is_ready()
                and self.set_params.service_is_ready()
            ),
            what="node endpoints",
            proc=proc,
        )

    def call(self, client, request, timeout=30.0):
        fut = client.call_async(request)
        self.wait(fut.done, timeout, what=f"service {client.srv_name}")
        return fut.result()

    def send(self, stamp_ns, names, positions):
        from sensor_msgs.msg import JointState

        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        m.name = list(names)
        m.position = [float(x) for x in positions]
        self.pub.publish(m)

    def answers_for(self, stamp_ns):
        with self.lock:
            return [a for a in self.answers if a.header.stamp.sec * 10**9 + a.header.stamp.nanosec == stamp_ns]

    def request(self, stamp_ns, names, positions, proc):
        """Send one message and wait for its answer."""
        self.send(stamp_ns, names, positions)
        self.wait(lambda: len(self.answers_for(stamp_ns)) >= 1, what=f"answer to stamp {stamp_ns}", proc=proc)
        return self.answers_for(stamp_ns)


def _stamp(a) -> int:
    return a.header.stamp.sec * 1_000_000_000 + a.header.stamp.nanosec


@pytest.fixture(scope="module")
def reference():
    """Reference engine: same model and options as config/wfs.yaml with tol=TOL, cold."""
    from wfs_ros.core.engine import CapacityEngine
    from wfs_ros.core.problem import WFSOptions
    from wfs_ros.models import load_model

    model = load_model("myoarm")
    dirs = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, 1.0, 0]])
    return model, CapacityEngine(model, WFSOptions(tol=TOL), directions=dirs, warm=False)


# ------------------------------------------------------------------------------------------------
# 1. playback: one answer per stamp, content equals the capacity core
# ------------------------------------------------------------------------------------------------


def _make_bag(path: Path, n: int = 120):
    from wfs_ros.apps.playback.trajectory import paper_postures_trajectory
    from wfs_ros.bags.bag import JointStateRecord, write_joint_states

    t, q, qd = paper_postures_trajectory(rate_hz=100.0, duration_s=30.0)
    idx = np.linspace(0, len(t) - 1, n).round().astype(int)  # postures and transitions
    t0 = time.time_ns() - 60 * 10**9
    recs = [
        JointStateRecord(t0 + k * 10_000_000, t0 + k * 10_000_000, COORDINATES, q[i], qd[i]) for k, i in enumerate(idx)
    ]
    write_joint_states(path, recs)
    return {r.stamp_ns: np.asarray(r.positions) for r in recs}


def test_playback_one_answer_per_stamp_and_content(tmp_path, reference):
    from wfs_msgs.msg import WrenchFeasibleSet as W

    from wfs_ros.core.exact import ray_lp, support_lp
    from wfs_ros.core.problem import build_lp
    from wfs_ros.ros.convert import GEOMETRY_CODES

    domain = DOMAINS[0]
    bag = tmp_path / "bag"
    inputs = _make_bag(bag)
    rrd = tmp_path / "node.rrd"
    proc = _start_node(domain, tmp_path, "-p", f"rerun:=file:{rrd}")
    chk = Checker(domain)
    try:
        chk.wait_matched(proc)
        player = subprocess.run(
            [
                sys.executable,
                "-m",
                "wfs_ros.apps.playback.player",
                str(bag),
                "--topic",
                "/joint_states",
                "--rate",
                "1",
                "--wait-subscribers",
                "1",
                "--wait-timeout",
                "30",
            ],
            env=_env(domain),
            cwd=str(REPO),
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert player.returncode == 0, player.stderr
        chk.wait(
            lambda: len(chk.answers) >= len(inputs) and len(chk.capacities) >= len(inputs),
            what="one answer per input",
            proc=proc,
        )
    finally:
        rc = _stop(proc)
        chk.close()
    log = (tmp_path / f"node_{domain}.log").read_text()
    assert rc == 0, log

    answers = list(chk.answers)
    stamps = [_stamp(a) for a in answers]
    assert sorted(stamps) == sorted(inputs), "each input stamp must get exactly one answer"
    computed = [a for a in answers if a.status in GEOMETRY_CODES]
    superseded = [a for a in answers if a.status == W.STATUS_SUPERSEDED]
    assert computed, "no computed answer"
    assert len(computed) + len(superseded) == len(answers), {a.status for a in answers}
    # answers are published in stamp order (the newest-only worker never reorders)
    assert stamps == sorted(stamps)
    for a in superseded:  # a status answer carries no polytope
        assert len(a.vertices) == 0 and len(a.triangles) == 0 and len(a.jrf_gf) == 0
        assert all(math.isnan(c) for c in a.named_capacities)
    # the compact answers: the same stamps, in the same order; a computed one carries the same exact
    # capacities as the polytope answer of its stamp, and the face planes of an earlier stamp's polytope
    caps = list(chk.capacities)
    assert [_stamp(c) for c in caps] == stamps
    by_stamp = {_stamp(a): a for a in answers}
    with_planes = 0
    for c in caps:
        a = by_stamp[_stamp(c)]
        if a.status in GEOMETRY_CODES:
            assert c.status in (W.STATUS_OK, W.STATUS_INPUT_CLAMPED) and c.capacities_exact
            assert list(c.capacities) == list(a.capacities) and list(c.named_capacities) == list(a.named_capacities)
            assert all(math.isfinite(x) for x in (c.gh_jrf.x, c.gh_jrf.y, c.gh_jrf.z))
            p = c.polytope_stamp.sec * 1_000_000_000 + c.polytope_stamp.nanosec
            if p:  # the newest polytope finished before this answer: an earlier computed stamp's
                assert p < _stamp(c) and by_stamp[p].status in GEOMETRY_CODES
                assert list(c.face_planes) == list(by_stamp[p].face_planes)
                assert c.tolerance_reached == by_stamp[p].tolerance_reached
                assert c.polytope_status == by_stamp[p].status
                with_planes += 1
            else:
                assert len(c.face_planes) == 0
        else:
            assert c.status == a.status and c.status_text == a.status_text
            assert len(c.face_planes) == 0 and all(math.isnan(x) for x in c.capacities)
            assert math.isnan(c.gh_jrf.x) and not c.capacities_exact
    # the first answers may come before any polytope is finished; from the first one on, every
    # computed answer carries one (no polytope fails in this playback)
    flags = [len(c.face_planes) > 0 for c in caps if by_stamp[_stamp(c)].status in GEOMETRY_CODES]
    assert with_planes and all(flags[flags.index(True) :]), flags

    model, eng = reference
    names = list(NAMED_DIRECTIONS)
    for a in computed:
        q_in = inputs[_stamp(a)]
        assert np.array_equal(np.array(a.coordinates), q_in)  # the posture used is the input's
        assert a.header.frame_id == "wfs_node/thorax" and a.constraints == "disloc+comp"
        ref = eng.compute(q_in)
        res = ref.result
        V = np.array(a.vertices).reshape(-1, 3)
        assert len(a.triangles) == 3 * (len(a.face_planes) // 4) and len(a.face_planes) % 4 == 0
        assert len(a.jrf_gf) == 3 * len(V) and len(V) == len(a.shear_compression_ratio)
        # the capacities are exact: a cold LP at the same posture, whatever the polytope's state
        lp = build_lp(ref.state, eng.options)
        cold = [ray_lp(lp, u)[0] for u in NAMED_DIRECTIONS.values()]
        np.testing.assert_allclose(a.named_capacities, cold, rtol=1e-7, atol=1e-6)
        np.testing.assert_allclose(a.named_capacities, [ref.named[k] for k in names], rtol=1e-7, atol=1e-6)
        np.testing.assert_allclose(a.capacities, ref.capacities, rtol=1e-7, atol=1e-6)
        final = a.status in (W.STATUS_OK, W.STATUS_INPUT_CLAMPED) and a.tolerance_reached <= TOL
        assert final or a.status == W.STATUS_ITERATION_CAP  # a polytope cut by a newer input says so
        assert final or a.tolerance_reached > TOL  # inf when cut before its first bound
        for c in list(NAMED_DIRECTIONS.values()) + [np.array([1.0, 1.0, 1.0]) / math.sqrt(3)]:
            h_msg, h_ref = float(np.max(V @ c)), res.support_value(c)
            h_exact, _ = support_lp(lp, c)
            assert h_msg <= h_exact + 1e-6  # message vertices are feasible forces
            if final:
                assert h_exact - h_msg <= 2 * TOL
                assert abs(h_msg - h_ref) <= TOL + 1e-6
        # as tight as it says: along its face normals the exact set is within tolerance_reached
        P = np.array(a.face_planes).reshape(-1, 4)
        for row in P[:: max(1, len(P) // 12)]:
            h_exact, _ = support_lp(lp, row[:3])
            assert h_exact - row[3] <= a.tolerance_reached + 1e-6 * max(1.0, abs(h_exact))
        if final and not a.warm_start:  # a cold cycle run to the end is deterministic: same polytope
            assert len(V) == len(res.vertices)
            np.testing.assert_allclose(V, res.vertices, atol=1e-6)
            np.testing.assert_allclose(np.array(a.jrf_gf).reshape(-1, 3), res.jrf_gf, atol=1e-4)

    # the node's rerun file is complete (footer written at SIGINT)
    from rerun.chunk import RrdReader

    ents = set(RrdReader(rrd).store().schema().entity_paths())
    assert {"/world/polytope", "/capacity/front"} <= ents


# ------------------------------------------------------------------------------------------------
# 2. one node process for bad input, parameters and the service
# ------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    domain = DOMAINS[1]
    tmp = tmp_path_factory.mktemp("live")
    proc = _start_node(domain, tmp)
    chk = Checker(domain)
    try:
        chk.wait_matched(proc)
        yield proc, chk
    finally:
        rc = _stop(proc)
        chk.close()
        assert rc == 0, (tmp / f"node_{domain}.log").read_text()


_T0 = time.time_ns() - 30 * 10**9
_k = [0]


def _next_stamp() -> int:
    _k[0] += 1
    return _T0 + _k[0] * 10_000_000


Q1 = np.radians([10.0, 20.0, 0.0, 70.0, 0.0, 0.0, 0.0])


def test_bad_messages_get_status_answers(live):
    from wfs_msgs.msg import WrenchFeasibleSet as W

    proc, chk = live
    names = list(COORDINATES)

    def one(names_, pos):
        s = _next_stamp()
        a = chk.request(s, names_, pos, proc)
        assert len(a) == 1, [x.status_text for x in a]
        return a[0]

    cases = {
        "nan": (names, [math.nan] + list(Q1[1:])),
        "inf": (names, list(Q1[:6]) + [math.inf]),
        "renamed": (["shoulder_elevation"] + names[1:], list(Q1)),
        "missing": (names[:6], list(Q1[:6])),
        "length": (names, list(Q1[:5])),
        "empty_name": (names[:6] + [""], list(Q1)),
        "duplicate_name": (names + ["elbow_flexion"], list(Q1) + [1.0]),
        "no_names": ([], []),
    }
    for label, (n, p) in cases.items():
        a = one(n, p)
        assert a.status == W.STATUS_INPUT_REJECTED, (label, a.status, a.status_text)
        assert a.status_text and len(a.vertices) == 0 and all(math.isnan(c) for c in a.named_capacities)
    # extra joints and the _r suffix are fine
    a = one([n + "_r" for n in names] + ["thumb"], list(Q1) + [math.nan])
    assert a.status in (W.STATUS_OK, W.STATUS_ITERATION_CAP) and len(a.vertices) >= 12, a.status_text
    # out of range: clamped (default policy), reported, computed at the clamped posture
    q = Q1.copy()
    q[3] = 3.0  # elbow_flexion above 2.269 rad
    a = one(names, q)
    assert a.status == W.STATUS_INPUT_CLAMPED and "elbow_flexion" in a.status_text
    assert a.coordinates[3] == pytest.approx(2.269) and len(a.vertices) >= 12
    # stamps: zero -> rejected; duplicate -> not answered twice; out of order -> dropped, answered once
    a = chk.request(0, names, Q1, proc)
    assert a[-1].status == W.STATUS_INPUT_REJECTED and "zero" in a[-1].status_text
    s_old = _next_stamp()
    s_new = _next_stamp()
    a = chk.request(s_new, names, Q1, proc)
    assert a[0].status == W.STATUS_OK or a[0].status == W.STATUS_ITERATION_CAP
    a = chk.request(s_old, names, Q1, proc)
    assert len(a) == 1 and a[0].status == W.STATUS_STAMP_DROPPED and "out of order" in a[0].status_text
    chk.send(s_new, names, Q1)  # duplicate: no second answer; the next valid one is answered
    s_next = _next_stamp()
    a = chk.request(s_next, names, Q1, proc)
    assert len(a) == 1 and a[0].status in (W.STATUS_OK, W.STATUS_ITERATION_CAP)
    assert len(chk.answers_for(s_new)) == 1
    assert proc.poll() is None  # still alive


def test_parameter_changes_validated(live):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    proc, chk = live

    def set_(name, **value):
        req = SetParameters.Request()
        pv = ParameterValue(**value)
        req.parameters = [Parameter(name=name, value=pv)]
        return chk.call(chk.set_params, req).results[0]

    D, S = ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_STRING
    r = set_("tol", type=D, double_value=-1.0)
    assert not r.successful and r.reason
    r = set_("constraints", type=S, string_value="bogus")
    assert not r.successful and "constraints" in r.reason
    r = set_("output_directions", type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[1.0, 0.0])
    assert not r.successful and "3 numbers" in r.reason
    r = set_("model", type=S, string_value="/tmp/other.osim")
    assert not r.successful and r.reason  # read-only at runtime
    r = set_("out_of_range", type=S, string_value="ignore")
    assert not r.successful
    # a valid change takes effect on the next cycle
    r = set_("out_of_range", type=S, string_value="reject")
    assert r.successful, r.reason
    q = Q1.copy()
    q[3] = 3.0
    from wfs_msgs.msg import WrenchFeasibleSet as W

    a = chk.request(_next_stamp(), list(COORDINATES), q, proc)[0]
    assert a.status == W.STATUS_INPUT_REJECTED and "out of range" in a.status_text
    r = set_("tol", type=D, double_value=3.0)
    assert r.successful, r.reason
    a = chk.request(_next_stamp(), list(COORDINATES), Q1, proc)[0]
    assert a.tolerance == 3.0 and len(a.vertices) >= 12
    assert set_("tol", type=D, double_value=TOL).successful
    assert set_("out_of_range", type=S, string_value="clamp").successful
    assert proc.poll() is None


def test_max_force_service(live, reference):
    from wfs_msgs.srv import MaxForce

    from wfs_ros.core.exact import ray_lp
    from wfs_ros.core.problem import build_lp

    proc, chk = live
    a = chk.request(_next_stamp(), list(COORDINATES), Q1, proc)[0]
    assert len(a.vertices) >= 12
    model, eng = reference
    state = model.state(Q1)
    for mode in ("", "none"):
        req = MaxForce.Request(constraints=mode)
        req.direction.x, req.direction.y, req.direction.z = 2.0, 0.0, 0.5  # any length
        res = chk.call(chk.max_force, req)
        assert res.success and res.status == MaxForce.Response.STATUS_OK, res.message
        assert res.stamp.sec * 10**9 + res.stamp.nanosec == _stamp(a)
        assert np.array_equal(res.coordinates, Q1)
        lp = build_lp(state, eng.options.with_(constraints=mode or "disloc+comp"))
        u = np.array([2.0, 0.0, 0.5]) / np.linalg.norm([2.0, 0.0, 0.5])
        lam, t = ray_lp(lp, u)
        assert res.force == pytest.approx(lam, rel=1e-6, abs=1e-6)
        F = np.array([res.force_vector.x, res.force_vector.y, res.force_vector.z])
        np.testing.assert_allclose(F, lam * u, atol=1e-4)
        assert list(res.muscle_names) == list(state.muscles) and len(res.tensions) == len(state.muscles)
        tt = np.array(res.tensions)
        assert np.all(tt >= state.t_min - 1e-6) and np.all(tt <= state.t_max + 1e-6)
        jw = np.array([res.jrf_world.x, res.jrf_world.y, res.jrf_world.z])
        jg = np.array([res.jrf_gf.x, res.jrf_gf.y, res.jrf_gf.z])
        np.testing.assert_allclose(jw, lp.jrf_world(tt), atol=1e-4)
        np.testing.assert_allclose(jg, jw @ state.R_0_GF, atol=1e-4)
        if mode == "":  # constrained: the compression limit holds, and the polytope is an inner bound
            assert -jg[0] <= 1500.0 + 1e-3
            from wfs_ros.core.geometry import ray_through_halfspaces

            P = np.array(a.face_planes).reshape(-1, 4)
            inner = ray_through_halfspaces(P[:, :3], P[:, 3], u)
            assert inner <= res.force + 1e-6 and res.force - inner <= 3 * TOL  # inner bound, close
    bad = MaxForce.Request()
    res = chk.call(chk.max_force, bad)  # zero direction
    assert not res.success and res.status == MaxForce.Response.STATUS_INPUT_REJECTED
    assert proc.poll() is None


def test_bad_startup_exits_nonzero(tmp_path):
    env = _env(DOMAINS[2])
    for extra, needle in (
        (["-p", "model:=/nonexistent/model.osim"], "model"),
        (["-p", "tol:=-1.0"], "tol"),
        (["-p", "constraints:=bogus"], "constraints"),
        (["-p", "no_such_parameter:=1.0"], "unknown parameter"),
    ):
        p = subprocess.run(
            [sys.executable, "-m", "wfs_ros.ros.node", "--ros-args", "--params-file", str(CONFIG), *extra],
            env=env,
            cwd=str(REPO),
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert p.returncode == 2, (extra, p.stdout, p.stderr)
        assert "wfs_node: error:" in p.stderr and needle in p.stderr


def test_diagnostics(live):
    """1 Hz DiagnosticArray with rates, latency percentiles and counts by status."""
    proc, chk = live
    chk.request(_next_stamp(), list(COORDINATES), Q1, proc)
    n0 = len(chk.diags)
    chk.wait(lambda: len(chk.diags) >= n0 + 2, timeout=10.0, what="two diagnostics messages", proc=proc)
    st = chk.diags[-1].status[0]
    kv = {k.key: k.value for k in st.values}
    for key in ("input_rate_hz", "output_rate_hz", "latency_p50_ms", "latency_p99_ms", "received", "answered"):
        assert key in kv, key
    assert int(kv["received"]) >= 1 and int(kv["answered"]) >= 1
    assert int(kv.get("count_ok", 0)) + int(kv.get("count_iteration_cap", 0)) >= 1
    assert float(kv["latency_p99_ms"]) >= float(kv["latency_p50_ms"]) > 0
