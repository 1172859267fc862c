"""The bundled real-motion recording (CMU motion capture, scripts/tools/make_real_motion.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import wfs_ros
from wfs_ros.bags.bag import bag_info, read_joint_states
from wfs_ros.models.base import COORDINATES

BAG = Path(wfs_ros.__file__).resolve().parent / "data" / "recordings" / "real_motion"
EXPECTED_SAMPLES = 12553  # 9 trial pieces + 8 transitions of 50 samples (docs/motion_data.md)
#: the set must stay fast: its fastest coordinate reaches at least this (docs/motion_data.md)
PEAK_SPEED_FLOOR_DEG_S = 400.0


@pytest.fixture(scope="module")
def records():
    return read_joint_states(BAG)


def test_reads_back_with_expected_count(records):
    assert len(records) == EXPECTED_SAMPLES
    info = bag_info(BAG)
    assert info.message_count == EXPECTED_SAMPLES
    assert info.topic == "/human/joint_states"
    assert info.size_bytes < 2 * 1024 * 1024


def test_stamps_are_exact_10ms_steps(records):
    stamps = np.array([r.stamp_ns for r in records], dtype=np.int64)
    recv = np.array([r.recv_time_ns for r in records], dtype=np.int64)
    assert np.all(np.diff(stamps) == 10_000_000)
    assert np.array_equal(stamps, recv)


def test_names_and_values(records):
    assert all(r.names == COORDINATES for r in records)
    Q = np.array([r.positions for r in records])
    V = np.array([r.velocities for r in records])
    assert Q.shape == V.shape == (EXPECTED_SAMPLES, len(COORDINATES))
    assert np.all(np.isfinite(Q)) and np.all(np.isfinite(V))
    # velocities are the central differences of the positions
    np.testing.assert_allclose(V, np.gradient(Q, 0.01, axis=0), rtol=0, atol=1e-9)


@pytest.mark.myoarm
@pytest.mark.slow
def test_every_sample_within_model_ranges(records, myoarm):
    model = myoarm
    Q = np.array([r.positions for r in records])
    lo, hi = model.ranges[:, 0], model.ranges[:, 1]
    assert np.all(Q >= lo - 1e-9) and np.all(Q <= hi + 1e-9)
    model.check_q(Q[len(Q) // 2])  # the model's own validation accepts a sample


def test_no_jumps_and_fast_enough(records):
    Q = np.array([r.positions for r in records])
    step = np.abs(np.diff(Q, axis=0)).max()
    assert step < np.radians(20.0), f"largest 10 ms step {np.degrees(step):.1f} deg"
    peak = np.degrees(np.abs(np.array([r.velocities for r in records])).max())
    assert np.isfinite(peak) and peak >= PEAK_SPEED_FLOOR_DEG_S, f"peak speed {peak:.0f} deg/s"
    # not one coordinate alone: several move fast
    per_coord = np.degrees(np.abs(np.array([r.velocities for r in records])).max(axis=0))
    assert np.count_nonzero(per_coord >= 200.0) >= 3, per_coord.round(0).tolist()


def test_segments_in_metadata_cover_the_bag(records):
    import json

    import yaml

    meta = yaml.safe_load((BAG / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    segments = json.loads(meta["custom_data"]["wfs_ros.segments"])
    trials = [s for s in segments if s["kind"] == "trial"]
    # the everyday gestures: washing, reaching and lifting, striking, a throw, waving (direct
    # traffic), drinking, wiping a window
    assert {"02_10", "02_06", "02_05", "06_15", "13_26", "14_05", "14_04", "14_12"} <= {s["cmu_trial"] for s in trials}
    start = 0
    for s in segments:
        assert s["start"] == start
        start += s["samples"]
    assert start == len(records)
    # a trial's samples span its source frames at exactly 100 Hz
    for s in trials:
        duration = (s["source_frames"] - 1) * s["source_frame_time_s"]
        assert s["samples"] == int(np.floor(duration * 100.0 + 1e-9)) + 1
