"""Matching the measured hand wrench to a joint state (wfs_ros.ros.wrench, no ROS)."""

from __future__ import annotations

import math

import numpy as np

from wfs_ros.ros.wrench import WrenchBuffer

S = 1_000_000_000
FRAMES = {"wfs_model_world": np.eye(3)}


def _buf(*items, topic="/ft"):
    b = WrenchBuffer(topic)
    for stamp, frame, f in items:
        b.put(stamp, frame, f, recv_clock_ns=stamp)
    return b


def test_nearest_in_time_within_the_tolerance():
    b = _buf((10 * S, "wfs_model_world", (1, 0, 0)), (10 * S + 10_000_000, "wfs_model_world", (2, 0, 0)))
    m = b.match(10 * S + 6_000_000, 0.02, FRAMES)
    assert m.ok and np.allclose(m.force, [2, 0, 0]) and m.reason == ""
    m = b.match(10 * S + 4_000_000, 0.02, FRAMES)
    assert m.ok and np.allclose(m.force, [1, 0, 0])
    m = b.match(11 * S, 0.02, FRAMES)
    assert not m.ok and "no hand wrench within 0.02 s" in m.reason and "-0.990" in m.reason


def test_out_of_order_arrival_is_sorted():
    b = _buf((12 * S, "wfs_model_world", (3, 0, 0)), (10 * S, "wfs_model_world", (1, 0, 0)))
    assert np.allclose(b.match(10 * S, 0.01, FRAMES).force, [1, 0, 0])
    assert np.allclose(b.match(12 * S, 0.01, FRAMES).force, [3, 0, 0])


def test_reasons_for_every_bad_wrench():
    assert "no hand wrench received on /ft" in WrenchBuffer("/ft").match(S, 0.1, FRAMES).reason
    m = _buf((S, "wfs_model_world", (math.nan, 0, 0))).match(S, 0.1, FRAMES)
    assert m.force is None and "not finite" in m.reason
    m = _buf((S, "wfs_model_world", (math.inf, 0, 0))).match(S, 0.1, FRAMES)
    assert m.force is None and "not finite" in m.reason
    m = _buf((S, "camera", (1, 0, 0))).match(S, 0.1, FRAMES)
    assert m.force is None and "frame_id 'camera' is not a known frame ('wfs_model_world')" in m.reason
    m = _buf((S, "", (1, 0, 0))).match(S, 0.1, FRAMES)
    assert m.force is None and "frame_id ''" in m.reason
    fut = WrenchBuffer()
    fut.put(5 * S, "wfs_model_world", (1, 0, 0), recv_clock_ns=2 * S)  # 3 s ahead of the clock
    m = fut.match(5 * S, 0.1, FRAMES, future_tolerance_s=1.0)
    assert m.force is None and "from the future" in m.reason
    assert fut.match(5 * S, 0.1, FRAMES, future_tolerance_s=5.0).ok


def test_a_frame_given_by_a_callable_rotates_or_refuses():
    Rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    frames = {"base": lambda stamp: (Rz, ""), "stale": lambda stamp: (None, "pose older than 0.1 s")}
    b = _buf((S, "base", (1, 0, 0)), (2 * S, "stale", (1, 0, 0)))
    assert np.allclose(b.match(S, 0.01, frames).force, [0, 1, 0])
    m = b.match(2 * S, 0.01, frames)
    assert m.force is None and "pose older than 0.1 s" in m.reason


def test_memory_is_bounded():
    b = WrenchBuffer(capacity=10)
    for k in range(100):
        b.put((k + 1) * S, "wfs_model_world", (k, 0, 0), (k + 1) * S)
    assert len(b) == 10 and b.received == 100
    assert np.allclose(b.match(100 * S, 0.1, FRAMES).force, [99, 0, 0])
