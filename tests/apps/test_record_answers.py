"""``wfs_record --outputs`` with a real node: the bag holds the joint states and the node's
answers, reads back with ``rosbags`` and with ``mcap`` + ``mcap-ros2-support``, carries the model,
its hash and the node's parameters (before and after a runtime change made with ``wfs param set``)
in ``custom_data``, and exports to .npz and .parquet by field name.

Node, recorder and player processes over loopback DDS in their own domain.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.helpers import domain_ids
from wfs_ros.apps.playback.provenance import model_fingerprint, read_provenance, sha256_file
from wfs_ros.apps.playback.trajectory import paper_postures_trajectory, samples_as_records
from wfs_ros.bags.bag import read_custom_data, read_joint_states, write_joint_states
from wfs_ros.conventions import NAMED_DIRECTIONS
from wfs_ros.ros.spinning import SpinningNode, wait_until

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config" / "wfs.yaml"
(DOMAIN,) = domain_ids(1, 84, "WFS_TEST_RECORD_DOMAIN_ID")
TIMEOUT = 60.0
N = 60
WFS_TYPE = "wfs_msgs/msg/WrenchFeasibleSet"
CAP_TYPE = "wfs_msgs/msg/WrenchCapacity"
CAP, WFS = "/wfs_node/capacity", "/wfs_node/wfs"

pytestmark = pytest.mark.dds

pytest.importorskip("rclpy")
try:
    import wfs_msgs.msg  # noqa: F401 - only checks that the messages are built
except ModuleNotFoundError:
    pytest.skip(f"wfs_msgs not built: run scripts/build_msgs.sh {sys.prefix}", allow_module_level=True)


def _env() -> dict:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(DOMAIN), PYTHONUNBUFFERED="1")  # the session's loopback profile
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


class _Lines:
    """Reads a process' stdout on a thread; :meth:`wait_for` a line containing a text."""

    def __init__(self, proc):
        self.proc, self.lines, self._cv = proc, [], threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for ln in self.proc.stdout:
            with self._cv:
                self.lines.append(ln.rstrip())
                self._cv.notify_all()

    def wait_for(self, text, timeout=TIMEOUT):
        deadline = time.monotonic() + timeout
        with self._cv:
            while not any(text in ln for ln in self.lines):
                left = deadline - time.monotonic()
                if left <= 0 or self.proc.poll() is not None:
                    raise AssertionError(f"no line with {text!r}: {self.lines}")
                self._cv.wait(min(left, 0.2))


class _Answers(SpinningNode):
    """This process' subscriber to the answers: knows when every input was answered."""

    def __init__(self):
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from wfs_msgs.msg import WrenchCapacity

        super().__init__("wfs_record_checker", DOMAIN)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        self._got: set[int] = set()
        self.sub = self.node.create_subscription(WrenchCapacity, CAP, self._on, qos)
        self.start()

    def _on(self, m):
        with self.lock:
            self._got.add(self.stamp_ns(m))

    def stamps(self) -> set[int]:
        with self.lock:
            return set(self._got)


def _stop(proc, timeout=20):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    return proc.returncode


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A bag recorded from a node answering a short playback; the inputs' stamps."""
    tmp = tmp_path_factory.mktemp("rec")
    t, q, qd = paper_postures_trajectory()
    recs = samples_as_records(t[:N], q[:N], qd[:N], time.time_ns() - 30 * 10**9)
    stamps = {r.stamp_ns for r in recs}
    write_joint_states(tmp / "src", recs)
    env = _env()
    node_log = open(tmp / "node.log", "w")
    node = subprocess.Popen(
        [sys.executable, "-m", "wfs_ros.ros.node", "--ros-args", "--params-file", str(CONFIG), "-p", "tol:=5.0"],
        env=env,
        stdout=node_log,
        stderr=subprocess.STDOUT,
        cwd=str(REPO),
    )
    rec = subprocess.Popen(
        [sys.executable, "-m", "wfs_ros.apps.playback.recorder", "-o", str(tmp / "bag"), "--outputs", "capacity,wfs"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=str(REPO),
    )
    watcher = _Answers()
    try:
        out = _Lines(rec)
        out.wait_for("parameters of /wfs_node")  # the node is up and answered its parameter services
        out.wait_for(f"output {CAP}: matched 1 publisher(s)")
        out.wait_for(f"output {WFS}: matched 1 publisher(s)")
        play = subprocess.run(
            [sys.executable, "-m", "wfs_ros.apps.playback.player", str(tmp / "src"), "--rate", "2"]
            + ["--wait-subscribers", "3", "--json"],  # the node (two input subscriptions) and the recorder
            env=env,
            capture_output=True,
            text=True,
            timeout=TIMEOUT,
            cwd=str(REPO),
        )
        assert play.returncode == 0, play.stderr
        # a runtime parameter change during the recording, with the pip-only `ros2 param set`
        ps = subprocess.run(
            [sys.executable, "-m", "wfs_ros.apps.cli", "param", "set", "/wfs_node", "tol", "3"],
            env=env,
            capture_output=True,
            text=True,
            timeout=TIMEOUT,
            cwd=str(REPO),
        )
        assert ps.returncode == 0, ps.stdout + ps.stderr
        refused = subprocess.run(
            [sys.executable, "-m", "wfs_ros.apps.cli", "param", "set", "/wfs_node", "tol", "-1"],
            env=env,
            capture_output=True,
            text=True,
            timeout=TIMEOUT,
            cwd=str(REPO),
        )
        assert refused.returncode == 1 and "refused" in refused.stderr, refused.stderr
        got = subprocess.run(
            [sys.executable, "-m", "wfs_ros.apps.cli", "param", "get", "/wfs_node", "tol", "model", "--json"],
            env=env,
            capture_output=True,
            text=True,
            timeout=TIMEOUT,
            cwd=str(REPO),
        )
        assert got.returncode == 0 and json.loads(got.stdout) == {"tol": 3.0, "model": "myoarm"}, got.stdout
        # every input answered before the recorder stops (it drains what its reader holds)
        wait_until(lambda: watcher.stamps() >= stamps, TIMEOUT, "an answer to every input", node)
        assert _stop(rec) == 0, rec.stderr.read()
        out.wait_for('"counts"')
    finally:
        watcher.close()
        _stop(rec)
        _stop(node)
        node_log.close()
    summary = json.loads(next(ln for ln in out.lines if ln.startswith("{")))
    return tmp / "bag", stamps, summary


def test_bag_holds_inputs_and_one_answer_per_input(recorded):
    bag, stamps, summary = recorded
    assert summary["counts"] == {"/joint_states": N, CAP: N, WFS: N}
    assert {r.stamp_ns for r in read_joint_states(bag)} == stamps

    from wfs_ros.apps.playback.answers import read_topic

    cap = read_topic(bag)  # default: the node's compact answers
    assert cap.topic == CAP and cap.msgtype == CAP_TYPE and len(cap) == N
    assert sorted(cap.columns["stamp_ns"]) == sorted(stamps)  # exactly one answer per input stamp
    full = read_topic(bag, WFS)
    assert full.msgtype == WFS_TYPE and sorted(full.columns["stamp_ns"]) == sorted(stamps)
    by_stamp = {s: i for i, s in enumerate(full.columns["stamp_ns"])}
    computed = [i for i, s in enumerate(cap.columns["status"]) if s in (0, 1, 5)]
    assert computed, cap.columns["status"]
    for i in computed:
        c = {k: v[i] for k, v in cap.columns.items()}
        assert c["named_capacities"].shape == (len(NAMED_DIRECTIONS),) and np.all(c["named_capacities"] > 0)
        assert c["hand_position"].shape == (3,) and c["gh_jrf"].shape == (3,)
        assert c["directions"].shape == (3, 3) and c["face_planes"].shape[1] == 4 and c["capacities_exact"]
        w = {k: v[by_stamp[c["stamp_ns"]]] for k, v in full.columns.items()}
        # the two answers to one stamp carry the same exact capacities; the compact one the face
        # planes of the newest polytope finished before it, the full answer of polytope_stamp_ns
        np.testing.assert_array_equal(w["named_capacities"], c["named_capacities"])
        if len(c["face_planes"]):
            p = {k: v[by_stamp[c["polytope_stamp_ns"]]] for k, v in full.columns.items()}
            np.testing.assert_array_equal(p["face_planes"], c["face_planes"])
            assert p["stamp_ns"] != c["stamp_ns"] and c["polytope_status"] == p["status"]
        assert w["vertices"].shape[1] == 3 and len(w["vertices"]) >= 4 and w["jrf_gf"].shape == w["vertices"].shape
        assert w["triangles"].shape == (len(w["face_planes"]), 3) and w["triangles"].max() < len(w["vertices"])
    assert cap.columns["named_directions"][computed[0]] == list(NAMED_DIRECTIONS)


def test_bag_reads_with_mcap(recorded):
    """An independent reader decodes the answers from the schema stored in the file."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag, stamps, _ = recorded
    (mcap_file,) = bag.glob("*.mcap")
    with open(mcap_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        schemas = {s.name for s in reader.get_summary().schemas.values()}
        assert {WFS_TYPE, CAP_TYPE, "sensor_msgs/msg/JointState"} <= schemas
        got: dict[str, dict] = {CAP: {}, WFS: {}}
        for _, channel, _, m in reader.iter_decoded_messages(topics=[CAP, WFS]):
            got[channel.topic][m.header.stamp.sec * 10**9 + m.header.stamp.nanosec] = m
        meta = {r.name: r.metadata for r in reader.iter_metadata()}
    assert set(got[CAP]) == set(got[WFS]) == stamps
    s, m = next((s, m) for s, m in got[WFS].items() if m.status in (0, 1))  # OK or budget-cut
    assert list(m.named_directions) == list(NAMED_DIRECTIONS) and len(m.vertices) >= 12
    later = [c for c in got[CAP].values() if c.polytope_stamp.sec * 10**9 + c.polytope_stamp.nanosec == s]
    assert all(list(c.face_planes) == list(m.face_planes) for c in later)  # those that carry that polytope
    assert list(got[CAP][s].named_capacities) == list(m.named_capacities)
    # the rosbag2 metadata record in the MCAP file carries the same custom_data
    info = yaml.safe_load(meta["rosbag2"]["serialized_metadata"])
    assert info["custom_data"] == read_custom_data(bag)


def test_bag_metadata(recorded):
    bag, _, _ = recorded
    meta = read_provenance(read_custom_data(bag))
    assert meta["node"] == "/wfs_node"
    assert meta["outputs"] == [{"topic": CAP, "type": CAP_TYPE}, {"topic": WFS, "type": WFS_TYPE}]
    assert meta["recorded_by"].startswith("wfs_record (wfs_ros ")
    p = meta["parameters"]
    assert p["model"] == "myoarm" and p["tol"] == 5.0 and p["constraints"] == "disloc+comp"
    assert meta["parameters_at_stop"]["tol"] == 3.0  # changed during the recording
    assert {k: v for k, v in meta["parameters_at_stop"].items() if k != "tol"} == {
        k: v for k, v in p.items() if k != "tol"
    }
    from wfs_ros.apps.playback.provenance import MYOARM_SOURCE, myoarm_xml

    assert meta["model_file"] == MYOARM_SOURCE
    assert meta["model_sha256"] == hashlib.sha256(myoarm_xml().encode()).hexdigest()
    from importlib.metadata import version

    assert meta["model_package"] == f"myo-sim {version('myo-sim')}"
    # the type hash rosbag2 keeps per topic is the one rosidl generated for the installed message
    doc = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    hashes = {
        t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"]
        for t in doc["topics_with_message_count"]
    }
    from wfs_ros.bags.msgtypes import msg_definition_path

    for topic, msgtype in ((CAP, CAP_TYPE), (WFS, WFS_TYPE)):
        desc = json.loads(msg_definition_path(msgtype).with_suffix(".json").read_text())
        want = next(h["hash_string"] for h in desc["type_hashes"] if h["type_name"] == msgtype)
        assert hashes[topic] == want


def test_export_npz_and_parquet(recorded, tmp_path):
    import pyarrow.parquet as pq

    from wfs_ros.apps.playback.answers import read_topic

    bag, stamps, _ = recorded
    ans = read_topic(bag, WFS)
    res = subprocess.run(
        [sys.executable, "-m", "wfs_ros.apps.cli", "bag", "export", str(bag), "--topic", WFS]
        + ["--out", str(tmp_path / "a.npz")],
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
        cwd=str(REPO),
    )
    assert res.returncode == 0, res.stderr
    d = np.load(tmp_path / "a.npz")  # no pickle needed
    assert set(d["stamp_ns"].tolist()) == stamps and d["status"].shape == (N,)
    assert d["hand_position"].shape == (N, 3)
    off = d["vertices__offsets"]
    assert off.shape == (N + 1,) and off[-1] == len(d["vertices"]) and d["vertices"].shape[1] == 3
    for i in range(N):  # the ragged column splits back into each answer's vertices
        np.testing.assert_array_equal(d["vertices"][off[i] : off[i + 1]], ans.columns["vertices"][i].reshape(-1, 3))
        assert off[i + 1] - off[i] == len(ans.columns["jrf_gf"][i])
    assert read_provenance(json.loads(str(d["__custom_data__"])))["parameters"]["tol"] == 5.0
    assert str(d["__type__"]) == WFS_TYPE

    from wfs_ros.apps.playback.answers import export

    path, cap = export(bag, tmp_path / "c.parquet")  # default topic: the compact answers
    assert cap.topic == CAP
    t = pq.read_table(path)
    assert t.num_rows == N and set(t.column("stamp_ns").to_pylist()) == stamps
    caps = t.column("named_capacities").to_pylist()
    row = {s: i for i, s in enumerate(d["stamp_ns"].tolist())}
    for i, s in enumerate(t.column("stamp_ns").to_pylist()):
        np.testing.assert_array_equal(np.array(caps[i], float), d["named_capacities"][row[s]])
    planes = t.column("face_planes").to_pylist()
    assert all(len(p) == 0 or len(p[0]) == 4 for p in planes)
    assert t.schema.metadata[b"wfs_ros.type"].decode() == CAP_TYPE
    assert json.loads(t.schema.metadata[b"wfs_ros.custom_data"]) == read_custom_data(bag)


def test_model_fingerprint_of_a_file(tmp_path):
    f = tmp_path / "arm.osim"
    f.write_bytes(b"<OpenSimDocument/>\n")
    fp = model_fingerprint(str(f))
    assert fp == {"model": str(f), "model_file": str(f), "model_sha256": sha256_file(f)}
    assert fp["model_sha256"] == hashlib.sha256(b"<OpenSimDocument/>\n").hexdigest()
    missing = model_fingerprint(str(tmp_path / "nope.osim"))
    assert missing["model_sha256"].startswith("unavailable:")


@pytest.mark.parametrize("outputs, code", [("capacity,nonsense", 2)])
def test_recorder_refuses_unknown_output(tmp_path, outputs, code):
    res = subprocess.run(
        [sys.executable, "-m", "wfs_ros.apps.playback.recorder", "-o", str(tmp_path / "b"), "--outputs", outputs],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
        cwd=str(REPO),
    )
    assert res.returncode == code and "unknown output 'nonsense'" in res.stderr
    assert not (tmp_path / "b").exists()
