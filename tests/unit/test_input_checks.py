"""The input stream checks (no ROS): silence since the newest input, joint speeds."""

from __future__ import annotations

import math

import numpy as np

from wfs_ros.ros.input_checks import InputWatch, JointSpeed


def test_input_watch_counts_silence_from_the_newest_input_or_the_restart():
    w = InputWatch(now=10.0)
    assert w.silent_for(now=10.2) == 10.2 - 10.0 and not w.stale(0.5, now=10.2) and w.stale(0.1, now=10.2)
    assert not w.stale(0.0, now=1e9)  # 0: off
    assert w.input_age(5_000_000_000) == math.inf  # no input yet
    w.on_input(4_000_000_000, now=11.0)
    assert not w.stale(0.5, now=11.4) and w.stale(0.5, now=11.6)
    assert w.input_age(5_500_000_000) == 1.5
    w.on_input(None, now=12.0)  # an unreadable stamp still counts as an input; the stamp stays
    assert w.stamp_ns == 4_000_000_000 and not w.stale(0.5, now=12.1)
    w.restart(now=20.0)
    assert w.silent_for(now=20.25) == 0.25


def test_joint_speed_is_the_largest_joint_rate_between_inputs():
    s = JointSpeed()
    q = np.zeros(7)
    assert math.isnan(s.update(1_000_000_000, q))  # first
    assert s.update(1_010_000_000, q + np.r_[0.01, -0.05, 0, 0, 0, 0, 0]) == 0.05 / 0.01
    assert math.isnan(s.update(1_010_000_000, q))  # same stamp: no rate
    assert math.isnan(s.update(1_000_000_000, q))  # backwards
    s.reset()
    assert math.isnan(s.update(2_000_000_000, q))
