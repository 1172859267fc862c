"""The wfs_msgs interfaces (msg_schemas/): schema, and a round trip across two processes over DDS.

A child process (this file run as a script) publishes a fully populated WrenchFeasibleSet and
WrenchCapacity and serves MaxForce; the test process subscribes / calls and checks every field
survived the CDR serialisation.  The compact message's serialised size is pinned down (a fixed
part plus 32 bytes per face).  Skips only when wfs_msgs has not been built (scripts/build_msgs.sh).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

pytestmark = pytest.mark.dds

if __name__ != "__main__":  # the child process gets its domain on the command line
    from tests.helpers import domain_ids

    #: Own DDS domain of this test file
    (DOMAIN_ID,) = domain_ids(1, 71, "WFS_TEST_MSGS_DOMAIN_ID")
TIMEOUT = 20.0  # s, for discovery and for each round trip
TOPIC = f"/wfs_test_msgs_{os.getpid()}/wfs"
CAP_TOPIC = f"/wfs_test_msgs_{os.getpid()}/capacity"
SERVICE = f"/wfs_test_msgs_{os.getpid()}/max_force"

HERE = os.path.dirname(os.path.abspath(__file__))
BUILD_CMD = f"scripts/build_msgs.sh {sys.prefix}   (or scripts/setup_env.sh)"


def _ros_env() -> None:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # under pytest: the conftest's
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)


def _import_msgs():
    """(WrenchFeasibleSet, MaxForce, WrenchCapacity) or None if the package is not built."""
    try:
        from wfs_msgs.msg import WrenchCapacity, WrenchFeasibleSet
        from wfs_msgs.srv import MaxForce
    except ModuleNotFoundError as exc:
        if exc.name is not None and exc.name.split(".")[0] == "wfs_msgs":
            return None
        raise
    return WrenchFeasibleSet, MaxForce, WrenchCapacity


# ----------------------------------------------------------------------------------------------
# test data (shared by the publishing child and the checking test)
# ----------------------------------------------------------------------------------------------
COORDS = ("elv_angle", "shoulder_elv", "shoulder_rot", "elbow_flexion", "pro_sup", "deviation", "flexion")
Q = (0.1745, 0.3491, 0.0, 1.2217, 0.0, 0.0, 0.0)
STAMP = (1_700_000_123, 456_789_012)


def _octahedron():
    """A small force polytope: vertices (N), triangles, outward unit normals and offsets."""
    r = (210.0, 180.0, 150.0, 120.0, 95.0, 60.0)  # front, back, left, right, up, down
    v = [(r[0], 0, 0), (-r[1], 0, 0), (0, r[2], 0), (0, -r[3], 0), (0, 0, r[4]), (0, 0, -r[5])]
    tris = []
    for a in (0, 1):
        for b in (2, 3):
            for c in (4, 5):
                tris.append((a, b, c))
    normals, offsets, faces = [], [], []
    for a, b, c in tris:
        pa, pb, pc = v[a], v[b], v[c]
        u = [pb[i] - pa[i] for i in range(3)]
        w = [pc[i] - pa[i] for i in range(3)]
        n = [u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]]
        norm = math.sqrt(sum(x * x for x in n))
        n = [x / norm for x in n]
        off = sum(n[i] * pa[i] for i in range(3))
        if off < 0:  # orient outward (origin is inside), keep winding consistent with the normal
            n, off, (b, c) = [-x for x in n], -off, (c, b)
        faces.extend((a, b, c))
        normals.append(tuple(n))
        offsets.append(off)
    return v, faces, normals, offsets


def _planes(normals, offsets) -> list:
    return [x for n, off in zip(normals, offsets) for x in (*n, off)]


def make_wfs(WrenchFeasibleSet):
    from geometry_msgs.msg import Point

    v, faces, normals, offsets = _octahedron()
    m = WrenchFeasibleSet()
    m.header.stamp.sec, m.header.stamp.nanosec = STAMP
    m.header.frame_id = "thorax"
    m.status = WrenchFeasibleSet.STATUS_ITERATION_CAP
    m.status_text = "tolerance 2.5 N not reached after 40 LPs (caf\u00e9 \u2713 utf-8)"
    m.model = "mobl_arms_41"
    m.coordinate_names = list(COORDS)
    m.coordinates = list(Q)
    m.constraints = "disloc+comp"
    m.f_max = 1200.5
    m.tolerance = 1.0
    m.tolerance_reached = 2.5
    m.lp_count = 40
    m.compute_time = 0.0123
    m.warm_start = True
    m.hand_position = Point(x=0.21, y=-0.35, z=-0.28)
    m.vertices = [float(x) for p in v for x in p]
    m.triangles = faces
    m.face_planes = _planes(normals, offsets)
    jrf = [(-300.0 - 10 * i, 20.0 + i, -15.0 + 2 * i) for i in range(len(v))]
    m.jrf_gf = [x for j in jrf for x in j]
    m.shear_compression_ratio = [math.hypot(j[1], j[2]) / abs(j[0]) for j in jrf]
    m.directions = [1.0, 0.0, 0.0, 0.0, 0.6, 0.8]
    m.capacities = [210.0, 101.25]
    m.named_directions = ["front", "back", "up", "down", "left", "right"]
    m.named_capacities = [210.0, 180.0, 95.0, 60.0, 150.0, 120.0]
    return m


def make_capacity(WrenchCapacity):
    _, _, normals, offsets = _octahedron()
    m = WrenchCapacity()
    m.header.stamp.sec, m.header.stamp.nanosec = STAMP
    m.header.frame_id = "thorax"
    m.status = WrenchCapacity.STATUS_INPUT_CLAMPED
    m.status_text = "clamped: elbow_flexion; ok (caf\u00e9 \u2713 utf-8)"
    m.capacities_exact = True
    m.polytope_stamp.sec, m.polytope_stamp.nanosec = STAMP[0], STAMP[1] - 10_000_000
    m.polytope_status = WrenchCapacity.STATUS_ITERATION_CAP
    m.tolerance_reached = 2.5
    m.compute_time = 0.0123
    m.warm_start = True
    m.hand_position.x, m.hand_position.y, m.hand_position.z = (0.21, -0.35, -0.28)
    m.named_directions = ["front", "back", "up", "down", "left", "right"]
    m.named_capacities = [210.0, 180.0, 95.0, 60.0, 150.0, 120.0]
    m.directions = [1.0, 0.0, 0.0, 0.0, 0.6, 0.8]
    m.capacities = [210.0, 101.25]
    m.gh_jrf.x, m.gh_jrf.y, m.gh_jrf.z = (-310.0, 21.0, -13.0)
    m.face_planes = _planes(normals, offsets)
    m.applied_force = [12.0, -3.0, 4.5]
    m.utilization = 0.057
    m.force_margin = 140.25
    m.gh_jrf_at_force = [-95.0, 11.0, -7.5]
    m.gh_ellipse_measure_at_force = 0.61
    m.gh_compression_at_force = 95.0
    m.max_activation = 0.083
    m.force_status_text = "ok"
    m.fresh_named_capacities = [230.0, 190.0, 101.0, 66.0, 161.0, 128.0]
    m.most_fatigued_group = "shoulder"
    m.most_fatigued_residual = 0.83
    m.endurance_time = 42.5
    m.input_age = 0.0031
    m.joint_speed = 1.25
    m.joint_speed_implausible = True
    return m


def serve_max_force(request, response):
    """Deterministic MaxForce server used by the child: echoes the request into the response."""
    d = request.direction
    n = math.sqrt(d.x * d.x + d.y * d.y + d.z * d.z)
    response.stamp.sec, response.stamp.nanosec = STAMP
    response.coordinates = list(Q)
    if n == 0.0:
        response.success = False
        response.message = "direction must be non-zero"
        response.status = response.STATUS_INPUT_REJECTED
        return response
    force = 100.0 * n  # a value the client can predict from its request
    response.success = True
    response.message = f"constraints={request.constraints or 'current'}"
    response.force = force
    response.force_vector.x, response.force_vector.y, response.force_vector.z = (
        force * d.x / n,
        force * d.y / n,
        force * d.z / n,
    )
    response.muscle_names = ["DELT1", "SUPSP", "INFSP"]
    response.tensions = [12.5, 300.0, 0.0]
    response.jrf_world.x, response.jrf_world.y, response.jrf_world.z = (-1.0, 2.0, -3.0)
    response.jrf_gf.x, response.jrf_gf.y, response.jrf_gf.z = (-3.5, 0.25, 0.5)
    response.status = response.STATUS_OK
    return response


def _child_main(topic: str, cap_topic: str, service: str, domain_id: int) -> None:
    """Publisher + service process.  Prints READY, runs until a line arrives on stdin."""
    _ros_env()
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    WrenchFeasibleSet, MaxForce, WrenchCapacity = _import_msgs()
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = rclpy.create_node("wfs_msgs_test_child", context=ctx)
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub = node.create_publisher(WrenchFeasibleSet, topic, qos)
    pub_cap = node.create_publisher(WrenchCapacity, cap_topic, qos)
    node.create_service(MaxForce, service, serve_max_force)
    sent = set()

    def maybe_publish():  # publish once a subscriber has matched
        if "wfs" not in sent and pub.get_subscription_count() > 0:
            pub.publish(make_wfs(WrenchFeasibleSet))
            sent.add("wfs")
        if "cap" not in sent and pub_cap.get_subscription_count() > 0:
            pub_cap.publish(make_capacity(WrenchCapacity))
            sent.add("cap")

    node.create_timer(0.02, maybe_publish)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    th = threading.Thread(target=ex.spin, daemon=True)
    th.start()
    print("READY", flush=True)
    sys.stdin.readline()  # parent says quit (or closes the pipe)
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)


# ----------------------------------------------------------------------------------------------
# fixtures
# ----------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def msgs():
    _ros_env()
    got = _import_msgs()
    if got is None:
        pytest.skip(f"wfs_msgs is not built (import wfs_msgs failed); build it with: {BUILD_CMD}")
    return got


@pytest.fixture(scope="module")
def child(msgs):
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID))  # the session's loopback profile
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    proc = subprocess.Popen(
        [sys.executable, os.path.abspath(__file__), "--child", TOPIC, CAP_TOPIC, SERVICE, str(DOMAIN_ID)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    line = proc.stdout.readline()  # blocks until READY or the child dies
    if line.strip() != "READY":
        proc.kill()
        out, err = proc.communicate(timeout=10)
        pytest.fail(f"child process failed to start: {line}{out}\n{err}")
    yield proc
    try:
        proc.stdin.write("quit\n")
        proc.stdin.flush()
        proc.wait(timeout=10)
    except Exception:  # noqa: BLE001 - the child did not quit: kill it
        proc.kill()
        proc.wait()


@pytest.fixture(scope="module")
def ros(msgs):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    node = rclpy.create_node("wfs_msgs_test", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    yield node, ex
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)


def _spin_until(ex, cond, timeout=TIMEOUT):
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            return False
        ex.spin_once(timeout_sec=0.05)
    return True


# ----------------------------------------------------------------------------------------------
# tests
# ----------------------------------------------------------------------------------------------
EXPECTED_WFS_FIELDS = {
    "header": "std_msgs/Header",
    "status": "uint8",
    "status_text": "string",
    "model": "string",
    "coordinate_names": "sequence<string>",
    "coordinates": "sequence<double>",
    "constraints": "string",
    "f_max": "double",
    "tolerance": "double",
    "tolerance_reached": "double",
    "lp_count": "uint32",
    "compute_time": "double",
    "warm_start": "boolean",
    "hand_position": "geometry_msgs/Point",
    "vertices": "sequence<double>",
    "triangles": "sequence<uint32>",
    "face_planes": "sequence<double>",
    "jrf_gf": "sequence<double>",
    "shear_compression_ratio": "sequence<double>",
    "directions": "sequence<double>",
    "capacities": "sequence<double>",
    "named_directions": "sequence<string>",
    "named_capacities": "sequence<double>",
}
EXPECTED_CAPACITY_FIELDS = {
    "header": "std_msgs/Header",
    "status": "uint8",
    "status_text": "string",
    "capacities_exact": "boolean",
    "compute_time": "double",
    "warm_start": "boolean",
    "input_age": "double",
    "joint_speed": "double",
    "joint_speed_implausible": "boolean",
    "polytope_stamp": "builtin_interfaces/Time",
    "polytope_status": "uint8",
    "tolerance_reached": "double",
    "hand_position": "geometry_msgs/Point",
    "named_directions": "sequence<string>",
    "named_capacities": "sequence<double>",
    "directions": "sequence<double>",
    "capacities": "sequence<double>",
    "gh_jrf": "geometry_msgs/Vector3",
    "face_planes": "sequence<double>",
    "applied_force": "double[3]",
    "utilization": "double",
    "force_margin": "double",
    "gh_jrf_at_force": "double[3]",
    "gh_ellipse_measure_at_force": "double",
    "gh_compression_at_force": "double",
    "max_activation": "double",
    "force_status_text": "string",
    "fresh_named_capacities": "sequence<double>",
    "most_fatigued_group": "string",
    "most_fatigued_residual": "double",
    "endurance_time": "double",
}
EXPECTED_STATUS = {
    "STATUS_OK": 0,
    "STATUS_ITERATION_CAP": 1,
    "STATUS_GH_INFEASIBLE": 2,
    "STATUS_SOLVER_FAILURE": 3,
    "STATUS_INPUT_REJECTED": 4,
    "STATUS_INPUT_CLAMPED": 5,
    "STATUS_INPUT_STALE": 13,
}


def test_schema(msgs):
    WrenchFeasibleSet, MaxForce, WrenchCapacity = msgs
    assert WrenchFeasibleSet.get_fields_and_field_types() == EXPECTED_WFS_FIELDS
    assert WrenchCapacity.get_fields_and_field_types() == EXPECTED_CAPACITY_FIELDS
    assert MaxForce.Request.get_fields_and_field_types() == {
        "direction": "geometry_msgs/Vector3",
        "constraints": "string",
    }
    assert MaxForce.Response.get_fields_and_field_types() == {
        "success": "boolean",
        "message": "string",
        "stamp": "builtin_interfaces/Time",
        "coordinates": "sequence<double>",
        "force": "double",
        "force_vector": "geometry_msgs/Vector3",
        "muscle_names": "sequence<string>",
        "tensions": "sequence<double>",
        "jrf_world": "geometry_msgs/Vector3",
        "jrf_gf": "geometry_msgs/Vector3",
        "status": "uint8",
    }
    for name, value in EXPECTED_STATUS.items():
        assert getattr(WrenchFeasibleSet, name) == value, name
        assert getattr(MaxForce.Response, name) == value, name  # the srv repeats the msg's codes
        assert getattr(WrenchCapacity, name) == value, name


def test_every_status_is_in_both_messages(msgs):
    """Each conventions.Status is the STATUS_<NAME> constant of both messages, same value."""
    from wfs_ros.conventions import Status

    WrenchFeasibleSet, _, WrenchCapacity = msgs
    for s in Status:
        for cls in (WrenchFeasibleSet, WrenchCapacity):
            assert getattr(cls, f"STATUS_{s.name}") == s.code, (cls.__name__, s)
    assert Status.POSE_STALE.code == 11 and Status.POSE_INVALID.code == 12
    assert not Status.POSE_STALE.has_geometry and not Status.POSE_INVALID.has_geometry


def test_serialization_roundtrip(msgs):
    """In-process CDR round trip: loads the generated C type support of wfs_msgs."""
    from rclpy.serialization import deserialize_message, serialize_message

    WrenchFeasibleSet, MaxForce, WrenchCapacity = msgs
    m = make_wfs(WrenchFeasibleSet)
    assert deserialize_message(serialize_message(m), WrenchFeasibleSet) == m
    c = make_capacity(WrenchCapacity)
    assert deserialize_message(serialize_message(c), WrenchCapacity) == c
    req = MaxForce.Request(constraints="disloc")
    req.direction.x = 2.0
    assert deserialize_message(serialize_message(req), MaxForce.Request) == req


def test_test_data_covers_every_field(msgs):
    """Guard for the DDS test: every field of the test message differs from its default."""
    WrenchFeasibleSet, _, WrenchCapacity = msgs
    m, default = make_wfs(WrenchFeasibleSet), WrenchFeasibleSet()
    same = [f for f in EXPECTED_WFS_FIELDS if getattr(m, f) == getattr(default, f)]
    assert not same, f"test data leaves fields at their defaults: {same}"
    c, default = make_capacity(WrenchCapacity), WrenchCapacity()
    same = [f for f in EXPECTED_CAPACITY_FIELDS if np.array_equal(getattr(c, f), getattr(default, f))]
    assert not same, f"test data leaves capacity fields at their defaults: {same}"
    assert len(m.triangles) == 3 * (len(m.face_planes) // 4) and len(m.face_planes) % 4 == 0
    assert len(m.vertices) == len(m.jrf_gf) == 3 * len(m.shear_compression_ratio)
    # the octahedron is a valid H-representation: every vertex satisfies n . F <= offset
    P = [m.face_planes[i : i + 4] for i in range(0, len(m.face_planes), 4)]
    for k in range(0, len(m.vertices), 3):
        x, y, z = m.vertices[k : k + 3]
        for nx, ny, nz, off in P:
            assert nx * x + ny * y + nz * z <= off + 1e-9


def test_capacity_serialized_size(msgs):
    """WrenchCapacity on the wire: a fixed part (header, status, 6 named and k configured
    directions) plus exactly 32 bytes per face; a status-only answer is a few hundred bytes."""
    from rclpy.serialization import serialize_message

    _, _, WrenchCapacity = msgs

    def size(n_faces, text="ok", frame="wfs_model_world", k=3):
        m = WrenchCapacity(status_text=text, named_directions=["front", "back", "up", "down", "left", "right"])
        m.header.frame_id = frame
        m.named_capacities = [1.0] * 6
        m.directions = [0.0] * (3 * k)
        m.capacities = [0.0] * k
        m.face_planes = [0.5] * (4 * n_faces)
        return len(serialize_message(m))

    base = size(0)
    assert base < 540, base  # 500, + the (empty) fatigue fields and the input's age and speed
    for n in (1, 100, 500, 1000):
        assert size(n) - base == 32 * n
    assert size(500) < 17_000  # a typical real-motion polytope (~500 faces): ~16 KB


def test_wfs_publish_subscribe_across_processes(msgs, child, ros):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    WrenchFeasibleSet, _, _ = msgs
    node, ex = ros
    got = []
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sub = node.create_subscription(WrenchFeasibleSet, TOPIC, got.append, qos)
    try:
        assert _spin_until(ex, lambda: node.count_publishers(TOPIC) > 0), "publisher never matched"
        assert _spin_until(ex, lambda: len(got) > 0), "no WrenchFeasibleSet received"
    finally:
        node.destroy_subscription(sub)
    r, expected = got[0], make_wfs(WrenchFeasibleSet)
    assert (r.header.stamp.sec, r.header.stamp.nanosec) == STAMP
    assert r.header.frame_id == "thorax"
    assert r.status == WrenchFeasibleSet.STATUS_ITERATION_CAP
    assert r.status_text == expected.status_text
    assert list(r.coordinate_names) == list(COORDS) and list(r.coordinates) == list(Q)
    assert r.lp_count == 40 and r.warm_start is True and r.constraints == "disloc+comp"
    assert list(r.vertices) == list(expected.vertices)
    assert list(r.triangles) == list(expected.triangles)
    assert list(r.face_planes) == list(expected.face_planes)
    assert list(r.jrf_gf) == list(expected.jrf_gf)
    assert list(r.named_directions) == ["front", "back", "up", "down", "left", "right"]
    assert r == expected  # every field, bit for bit


def test_capacity_publish_subscribe_across_processes(msgs, child, ros):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from wfs_ros.capacity import capacity_along

    _, _, WrenchCapacity = msgs
    node, ex = ros
    got = []
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sub = node.create_subscription(WrenchCapacity, CAP_TOPIC, got.append, qos)
    try:
        assert _spin_until(ex, lambda: node.count_publishers(CAP_TOPIC) > 0), "publisher never matched"
        assert _spin_until(ex, lambda: len(got) > 0), "no WrenchCapacity received"
    finally:
        node.destroy_subscription(sub)
    r, expected = got[0], make_capacity(WrenchCapacity)
    assert r == expected  # every field, bit for bit
    assert (r.gh_jrf.x, r.gh_jrf.y, r.gh_jrf.z) == (-310.0, 21.0, -13.0)
    # the octahedron's half-spaces give its vertex distances along the axes
    for u, want in (([1, 0, 0], 210.0), ([-1, 0, 0], 180.0), ([0, 1, 0], 150.0), ([0, 0, -2], 60.0)):
        assert capacity_along(r, u) == pytest.approx(want, rel=1e-12)


def test_max_force_service_roundtrip(msgs, child, ros):
    _, MaxForce, _ = msgs
    node, ex = ros
    cli = node.create_client(MaxForce, SERVICE)
    try:
        assert _spin_until(ex, cli.service_is_ready), "MaxForce service never matched"
        req = MaxForce.Request(constraints="disloc")
        req.direction.x, req.direction.y, req.direction.z = 0.0, 3.0, 4.0  # |d| = 5
        fut = cli.call_async(req)
        assert _spin_until(ex, fut.done), "no MaxForce response"
        res = fut.result()
        assert res.success and res.status == MaxForce.Response.STATUS_OK
        assert res.message == "constraints=disloc"
        assert res.force == pytest.approx(500.0)
        assert (res.force_vector.x, res.force_vector.y, res.force_vector.z) == pytest.approx((0.0, 300.0, 400.0))
        assert (res.stamp.sec, res.stamp.nanosec) == STAMP
        assert list(res.coordinates) == list(Q)
        assert list(res.muscle_names) == ["DELT1", "SUPSP", "INFSP"]
        assert list(res.tensions) == [12.5, 300.0, 0.0]
        assert (res.jrf_world.x, res.jrf_world.y, res.jrf_world.z) == (-1.0, 2.0, -3.0)
        assert (res.jrf_gf.x, res.jrf_gf.y, res.jrf_gf.z) == (-3.5, 0.25, 0.5)

        fut = cli.call_async(MaxForce.Request())  # zero direction: rejected by the server
        assert _spin_until(ex, fut.done), "no MaxForce response"
        res = fut.result()
        assert not res.success and res.status == MaxForce.Response.STATUS_INPUT_REJECTED
    finally:
        node.destroy_client(cli)


if __name__ == "__main__":
    if len(sys.argv) == 6 and sys.argv[1] == "--child":
        _child_main(sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5]))
    else:
        sys.exit(f"usage: {sys.argv[0]} --child TOPIC CAPACITY_TOPIC SERVICE DOMAIN_ID  (run the tests with pytest)")
