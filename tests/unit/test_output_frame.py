"""The node's output frame without ROS: the thorax-pose buffer, the one conversion and the parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.helpers.synthetic_arm import SyntheticArm
from wfs_ros.conventions import Status
from wfs_ros.core.engine import CapacityEngine
from wfs_ros.core.frames import RigidTransform
from wfs_ros.core.problem import WFSOptions
from wfs_ros.ros.frames import OutputFrame, PoseBuffer, express, resolve
from wfs_ros.ros.param_table import PARAMETERS, build_runtime_config, default_frame_id

S = math.sqrt(0.5)
ROT_Z90 = [0.0, 0.0, S, S]
MS = 1_000_000


def _values(**kw):
    v = {p.name: p.default for p in PARAMETERS}
    v.update(kw)
    return v


def test_buffer_newest_pose_at_or_before_the_stamp():
    b = PoseBuffer("base", "/thorax_pose")
    assert b.add(100 * MS, [1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], "base") == ""
    assert b.add(300 * MS, [3.0, 0.0, 0.0], ROT_Z90, "base") == ""
    assert b.add(200 * MS, [2.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], "base") == ""  # out of order: sorted in
    for stamp, x in ((100, 1.0), (250, 2.0), (300, 3.0), (350, 3.0)):
        hit = b.lookup(stamp * MS, timeout_s=0.1)
        assert hit.status is None and hit.frame.frame_id == "base", stamp
        assert hit.frame.thorax.t[0] == x, stamp
    early = b.lookup(50 * MS, 0.1)  # only later poses: stale, and the text says so
    assert early.status == Status.POSE_STALE and "no thorax pose on /thorax_pose" in early.reason
    assert "3 pose(s) stamped after the joint state" in early.reason
    old = b.lookup(500 * MS, 0.1)
    assert old.status == Status.POSE_STALE and "0.200 s older" in old.reason and "pose_timeout 0.1 s" in old.reason


@pytest.mark.parametrize(
    ("xyz", "quat", "frame", "words"),
    [
        ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 2.0], "base", "not a unit quaternion (norm 2"),
        ([0.0, 0.0, 0.0], [math.nan, 0.0, 0.0, 1.0], "base", "quaternion is not finite"),
        ([0.0, math.inf, 0.0], [0.0, 0.0, 0.0, 1.0], "base", "position is not finite"),
        ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], "world", "frame_id 'world' is not base_frame 'base'"),
    ],
)
def test_invalid_pose_is_answered_with_its_reason(xyz, quat, frame, words):
    b = PoseBuffer("base")
    b.add(100 * MS, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], "base")
    assert words in b.add(200 * MS, xyz, quat, frame)
    hit = b.lookup(210 * MS, 1.0)  # never falls back on the older valid pose
    assert hit.status == Status.POSE_INVALID and words in hit.reason and hit.frame is None
    assert b.lookup(150 * MS, 1.0).status is None and b.invalid == 1


def test_zero_stamp_refused_and_reported_and_retention():
    b = PoseBuffer("base", retain_s=1.0)
    assert "zero stamp" in b.add(0, [0.0] * 3, [0.0, 0.0, 0.0, 1.0], "base")
    assert len(b) == 0 and b.refused == 1
    assert "last refused pose: thorax pose with a zero stamp" in b.lookup(10 * MS, 1.0).reason
    for k in range(1, 40):
        b.add(k * 100 * MS, [0.0] * 3, [0.0, 0.0, 0.0, 1.0], "base")
    b.add(100_000 * MS, [0.0] * 3, [0.0, 0.0, 0.0, 1.0], "base")  # far ahead: evicts nothing
    assert len(b) == 40
    assert b.lookup(2000 * MS, 0.2).status is None
    assert len(b) == 40 - 9  # a lookup drops the poses more than 1 s before it, but the newest of them
    assert b.lookup(3950 * MS, 0.2).status is None and len(b) == 40 - 28
    small = PoseBuffer("base", max_poses=3)
    for k in range(1, 6):
        small.add(k * MS, [0.0] * 3, [0.0, 0.0, 0.0, 1.0], "base")
    assert len(small) == 3 and small.lookup(2 * MS, 1.0).status == Status.POSE_STALE


def test_resolve_modes():
    assert resolve(1, build_runtime_config(_values()), None).frame == OutputFrame("wfs_node/thorax")
    cfg = build_runtime_config(_values(base_frame="base", thorax_pose=[1.0, 2.0, 3.0, *ROT_Z90]))
    fixed = resolve(1, cfg, None).frame
    assert fixed.frame_id == "base" and cfg.frame_id == "base"
    np.testing.assert_allclose(fixed.thorax.apply([1.0, 0.0, 0.0]), [1.0, 3.0, 3.0], atol=1e-12)
    assert resolve(5, cfg, PoseBuffer("base")).status == Status.POSE_STALE


def test_parameters_validated():
    assert default_frame_id("/left/wfs_node") == "left/wfs_node/thorax"
    assert build_runtime_config(_values(), "/left/wfs_node").frame_id == "left/wfs_node/thorax"
    assert build_runtime_config(_values(frame_id="torso")).frame_id == "torso"
    with pytest.raises(ValueError, match="thorax_pose: quaternion .* is not a unit quaternion"):
        build_runtime_config(_values(base_frame="base", thorax_pose=[0.0] * 7))
    with pytest.raises(ValueError, match="thorax_pose: a pose has 7 numbers"):
        build_runtime_config(_values(thorax_pose=[0.0, 0.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="thorax_pose_topic needs base_frame"):
        build_runtime_config(_values(thorax_pose_topic="pose"))


def test_express_rotates_vectors_transforms_points_keeps_offsets():
    arm = SyntheticArm(seed=1, n_muscles=16)
    T = RigidTransform.from_pose7([0.5, -1.0, 0.2, 0.1, -0.3, 0.4, math.sqrt(1 - 0.26)])
    frame = OutputFrame("base", T)
    D = np.array([[1.0, 0.0, 0.0], [0.0, 0.6, 0.8]])  # output-frame directions
    eng = CapacityEngine(arm, WFSOptions(tol=0.5), warm=False)
    cyc = eng.compute(np.full(7, 0.2), directions=frame.to_model(D))
    out = express(cyc, frame)
    r, o = cyc.result, out.result
    np.testing.assert_allclose(o.vertices, r.vertices @ T.R.T)
    np.testing.assert_allclose(o.normals, r.normals @ T.R.T)
    np.testing.assert_array_equal(o.offsets, r.offsets)
    np.testing.assert_allclose(o.jrf_world, r.jrf_world @ T.R.T)
    np.testing.assert_array_equal(o.jrf_gf, r.jrf_gf)  # glenoid frame: unchanged
    np.testing.assert_allclose(out.state.hand, T.R @ cyc.state.hand + T.t)
    np.testing.assert_allclose(out.result.jrf_world @ out.state.R_0_GF, r.jrf_gf, atol=1e-9)
    np.testing.assert_allclose(out.jrf_world, T.rotate(cyc.jrf_world))
    # the rotated polytope along the output directions is the polytope along the model-frame ones,
    # inside the exact capacities (computed along the output directions taken into the model frame)
    np.testing.assert_allclose(o.capacities(D), r.capacities(frame.to_model(D)), rtol=1e-9)
    assert np.all(o.capacities(D) <= cyc.capacities + 1e-6)
    np.testing.assert_array_equal(out.capacities, cyc.capacities)
    assert out.named == cyc.named  # the subject's directions
    assert express(cyc, OutputFrame("thorax")) is cyc


def test_left_arm_joint_names():
    from wfs_ros.conventions import COORDINATES
    from wfs_ros.ros.joints import JointMapper, default_joint_map, parse_joint_map

    left = default_joint_map(side="left")
    assert left["elv_angle_l"] == "elv_angle" and left["elv_angle"] == "elv_angle" and "elv_angle_r" not in left
    assert parse_joint_map(["l_elbow=elbow_flexion"], side="left")["l_elbow"] == "elbow_flexion"
    with pytest.raises(ValueError, match="side must be one of"):
        default_joint_map(side="both")
    mapper = JointMapper(np.tile([-3.0, 3.0], (7, 1)), parse_joint_map([], side="left"))
    ok = mapper.map([c + "_l" for c in COORDINATES], [0.1] * 7)
    assert ok.ok and np.allclose(ok.q, 0.1)
    wrong = mapper.map([c + "_r" for c in COORDINATES], [0.1] * 7)  # a right arm's names on a left node
    assert not wrong.ok and "missing coordinate" in wrong.reason
